//! `hapticell mesh`.

use clap::Args;

/// Options of `hapticell mesh`.
#[derive(Debug, Args)]
pub struct MeshArgs {}

/// Runs `hapticell mesh`.
pub fn run(_args: MeshArgs) -> anyhow::Result<()> {
    anyhow::bail!("`hapticell mesh` is not available in this build yet (issue 4)")
}
