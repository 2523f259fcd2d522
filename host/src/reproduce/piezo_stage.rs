//! Seed 1 study.

use super::Study;

/// Run the Seed 1 study into `study`.
pub fn reproduce(study: &mut Study) -> anyhow::Result<()> {
    study.note("piezo_stage");
    anyhow::bail!("the Seed 1 study is not available in this build")
}
