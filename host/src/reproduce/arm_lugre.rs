//! Seed 2 study.

use super::Study;

/// Run the Seed 2 study into `study`.
pub fn reproduce(study: &mut Study) -> anyhow::Result<()> {
    study.note("arm_lugre");
    anyhow::bail!("the Seed 2 study is not available in this build")
}
