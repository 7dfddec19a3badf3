//! `hapticell`: real-time haptic simulation of soft tissue with a cellular
//! neural network. A thin binary over the hapticell libraries: each
//! subcommand lives in its own module under `cmd/`.

use std::process::ExitCode;

use clap::{Parser, Subcommand};
use hapticell::{cmd, one_line};

/// Real-time haptic simulation of soft tissue (a cellular neural network on
/// a cubic grid, after Sabouri-Manesh et al.).
///
/// Start with `hapticell demo`. Scenario files are TOML in SI units; see
/// docs/scenario-format.md.
#[derive(Debug, Parser)]
#[command(name = "hapticell", version, about, long_about = None, propagate_version = true)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// The main job: a built-in liver pressed and released by a tool.
    Demo(cmd::demo::DemoArgs),
    /// Offline mesher: a tetrahedral or closed surface mesh in, a cubic-cell model out.
    Mesh(cmd::mesh::MeshArgs),
    /// Runs a scenario headless, as fast as it can, and writes its outputs.
    Simulate(cmd::simulate::SimulateArgs),
    /// The real-time haptic loop without a window.
    Run(cmd::run::RunArgs),
    /// The viewer.
    View(cmd::view::ViewArgs),
    /// The performance benchmarks.
    Bench(cmd::bench::BenchArgs),
    /// The haptic devices this machine can see, and what each needs.
    Devices(cmd::devices::DevicesArgs),
}

/// Exit status of a command-line usage error (an unknown option, a
/// missing argument), as clap and most command-line tools use it; other
/// failures exit with 1.
const USAGE_ERROR: u8 = 2;

fn main() -> ExitCode {
    let cli = match Cli::try_parse() {
        Ok(cli) => cli,
        Err(e) => return usage_error(&e),
    };
    let result = match cli.command {
        Command::Demo(a) => cmd::demo::run(a),
        Command::Mesh(a) => cmd::mesh::run(a),
        Command::Simulate(a) => cmd::simulate::run(a),
        Command::Run(a) => cmd::run::run(a),
        Command::View(a) => cmd::view::run(a),
        Command::Bench(a) => cmd::bench::run(a),
        Command::Devices(a) => cmd::devices::run(a),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            // One line: the error and its causes, outermost first, with
            // control bytes from the input (a terminal's escape sequences)
            // shown escaped rather than sent to the terminal.
            eprintln!("error: {}", one_line(&format!("{e:#}")));
            ExitCode::FAILURE
        }
    }
}

/// `--help` and `--version` print as clap has them; a usage error prints
/// one line (clap's message up to its usage block, and where to look) and
/// exits with [`USAGE_ERROR`].
fn usage_error(e: &clap::Error) -> ExitCode {
    use clap::error::ErrorKind;
    if matches!(e.kind(), ErrorKind::DisplayHelp | ErrorKind::DisplayVersion) {
        let _ = e.print();
        return ExitCode::SUCCESS;
    }
    if e.kind() == ErrorKind::DisplayHelpOnMissingArgumentOrSubcommand {
        // `hapticell` alone: the help, as a usage error.
        let _ = e.print();
        return ExitCode::from(USAGE_ERROR);
    }
    let text = e.render().to_string();
    let message: Vec<&str> = text
        .lines()
        .map(str::trim)
        .take_while(|l| !l.starts_with("Usage:"))
        .filter(|l| !l.is_empty() && !l.starts_with("For more information"))
        .collect();
    let message = message.join(" ");
    let message = message.strip_prefix("error: ").unwrap_or(&message);
    eprintln!("error: {message} (see `hapticell --help`)");
    ExitCode::from(USAGE_ERROR)
}
