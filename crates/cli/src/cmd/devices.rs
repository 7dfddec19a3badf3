//! `hapticell devices`: the haptic devices this machine can see, and what
//! each needs before it works.

use anyhow::Result;
use clap::Args;

use crate::devices;

/// Options of `hapticell devices`.
#[derive(Debug, Args)]
#[command(
    long_about = "Lists the haptic devices this machine can see, one line per kind: Novint \
Falcons on USB, the Falcon emulator, a reachable Haply Inverse Service, the UDP bridge; and what \
each needs (Novint's firmware file, a udev rule, a running service). The first column is what to \
give `run --device` or `view --device`. See docs/devices.md."
)]
pub struct DevicesArgs {}

/// Runs `hapticell devices`.
pub fn run(_args: DevicesArgs) -> Result<()> {
    let lines = devices::list();
    let w = lines.iter().map(|l| l.spec.len()).max().unwrap_or(0);
    for l in &lines {
        println!("{:w$}  {}; needs: {}", l.spec, l.state, l.needs);
    }
    Ok(())
}
