//! `hapticell demo`.

use clap::Args;

/// Options of `hapticell demo`.
#[derive(Debug, Args)]
pub struct DemoArgs {}

/// Runs `hapticell demo`.
pub fn run(_args: DemoArgs) -> anyhow::Result<()> {
    anyhow::bail!("`hapticell demo` is not available in this build yet (issue 6)")
}
