//! Seed 3 study.

use super::Study;

/// Run the Seed 3 study into `study`.
pub fn reproduce(study: &mut Study) -> anyhow::Result<()> {
    study.note("inner_outer");
    anyhow::bail!("the Seed 3 study is not available in this build")
}
