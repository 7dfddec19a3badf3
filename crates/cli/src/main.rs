//! `hapticell`: real-time haptic simulation of soft tissue with a cellular
//! neural network. A thin binary over the hapticell libraries: each
//! subcommand lives in its own module under `cmd/`.

use std::process::ExitCode;

use clap::{Parser, Subcommand};

mod cmd;
mod output;
mod scenario;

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
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Demo(a) => cmd::demo::run(a),
        Command::Mesh(a) => cmd::mesh::run(a),
        Command::Simulate(a) => cmd::simulate::run(a),
        Command::Run(a) => cmd::run::run(a),
        Command::View(a) => cmd::view::run(a),
        Command::Bench(a) => cmd::bench::run(a),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            // One line: the error and its causes, outermost first.
            eprintln!("error: {}", format!("{e:#}").replace('\n', " "));
            ExitCode::FAILURE
        }
    }
}
