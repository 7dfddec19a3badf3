//! `hapticell view`.

use clap::Args;

/// Options of `hapticell view`.
#[derive(Debug, Args)]
pub struct ViewArgs {}

/// Runs `hapticell view`.
pub fn run(_args: ViewArgs) -> anyhow::Result<()> {
    anyhow::bail!("`hapticell view` is not available in this build yet (issue 7)")
}
