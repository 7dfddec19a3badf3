//! `hapticell bench`.

use clap::Args;

/// Options of `hapticell bench`.
#[derive(Debug, Args)]
pub struct BenchArgs {}

/// Runs `hapticell bench`.
pub fn run(_args: BenchArgs) -> anyhow::Result<()> {
    anyhow::bail!("`hapticell bench` is not available in this build yet (issue 8)")
}
