//! `hapticell simulate`.

use clap::Args;

/// Options of `hapticell simulate`.
#[derive(Debug, Args)]
pub struct SimulateArgs {}

/// Runs `hapticell simulate`.
pub fn run(_args: SimulateArgs) -> anyhow::Result<()> {
    anyhow::bail!("`hapticell simulate` is not available in this build yet (issue 3)")
}
