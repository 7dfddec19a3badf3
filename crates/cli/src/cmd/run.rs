//! `hapticell run`.

use clap::Args;

/// Options of `hapticell run`.
#[derive(Debug, Args)]
pub struct RunArgs {}

/// Runs `hapticell run`.
pub fn run(_args: RunArgs) -> anyhow::Result<()> {
    anyhow::bail!("`hapticell run` is not available in this build yet (issue 6)")
}
