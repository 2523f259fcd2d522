//! Seed 5 study.

use super::Study;

/// Run the Seed 5 study into `study`.
pub fn reproduce(study: &mut Study) -> anyhow::Result<()> {
    study.note("piezo_actuator");
    anyhow::bail!("the Seed 5 study is not available in this build")
}
