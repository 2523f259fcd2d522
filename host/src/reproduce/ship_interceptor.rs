//! Seed 4 study.

use super::Study;

/// Run the Seed 4 study into `study`.
pub fn reproduce(study: &mut Study) -> anyhow::Result<()> {
    study.note("ship_interceptor");
    anyhow::bail!("the Seed 4 study is not available in this build")
}
