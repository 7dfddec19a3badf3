//! `hapticell bench [--json] [--quick] [--only CASES] [--scenario FILE]
//! [--plot FILE.png]`: the performance benchmarks, measured in
//! one run on this machine.
//!
//! * `sweep`: CNN sweep throughput (node-sweeps per second) on the
//!   64 x 64 x 32-node box with hex templates in f32, for each kernel
//!   (the straightforward reference kernel, and the fast kernel where this
//!   build has one) on 1 and 2 threads; medians of repeated sweeps.
//! * `liver`: the haptic tick on a >= 50,000-node liver (the scenario of
//!   `hapticell run`, or the built-in phantom): tick compute percentiles
//!   over the scenario's press, and `residual_ticks`, the ticks after a
//!   step load until the static relative residual is below 1e-3 with the
//!   tick's work budget.
//! * `scaling`: one tick's physics (a dynamic step with the loop's
//!   relaxation budget) on phantoms of 1e3 to 1e6 nodes; `--plot` draws it.
//! * `memory`: peak resident memory (VmHWM) of building and stepping a
//!   1,000,000-node phantom, measured in a child process (`hapticell bench
//!   --memory-child`, hidden) so that no other case inflates it.
//!
//! Nothing here asserts a speed: the numbers are printed (a table, or one
//! JSON object with `--json`) and judged in BENCHMARKS.md.

mod liver;
mod machine;
mod memory;
mod models;
mod peak;
mod report;
mod scaling;
mod sweep;

use std::io::Write;
use std::path::PathBuf;

use anyhow::{Result, bail};
use clap::{Args, ValueEnum};
use serde::Serialize;

use liver::{LiverOptions, liver_case};
use machine::{Machine, load_average, vm_hwm_mb};
use memory::{memory_case, memory_child};
use peak::FmaPeak;
use report::{MachineEnd, Report};
use scaling::{plot_scaling, scaling_case};
use sweep::sweep_case;

/// The benchmark cases.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Case {
    /// Sweep throughput of each kernel on the 64 x 64 x 32-node box.
    Sweep,
    /// The haptic tick on the >= 50,000-node liver, and its residual ticks.
    Liver,
    /// Tick cost against model size, 1e3 to 1e6 nodes.
    Scaling,
    /// Peak resident memory of a 1,000,000-node model (child process).
    Memory,
}

/// The working precision of the liver and scaling cases.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Precision {
    /// 32-bit floats.
    F32,
    /// 64-bit floats (reference kernels only).
    F64,
}

/// Options of `hapticell bench`.
#[derive(Debug, Args)]
#[command(
    long_about = "The performance benchmarks, all measured in this run on this machine:

  sweep    CNN sweep throughput (node-sweeps/s) on the 64 x 64 x 32-node box, hex templates,
           f32: the reference kernel and the fast kernel, on 1 and 2 threads (median of
           repeated sweeps).
  liver    the haptic tick on the >= 50,000-node liver of --scenario (default
           scenarios/bench/liver-smooth-1khz.toml, else the built-in phantom): tick compute
           p50/p99/max over the scenario's press, timed tick by tick as `hapticell run`
           steps it (not in real time), and residual_ticks: after a step load, the ticks
           until the static relative residual is below 1e-3 with the tick's work budget.
  scaling  one tick's physics (a dynamic step with the loop's relaxation budget) on phantom
           livers of 1e3 to 1e6 nodes; --plot writes the curve as a PNG.
  memory   peak resident memory (VmHWM) of building and stepping a 1,000,000-node phantom,
           in a child process of its own.

With sweep or liver, the run first times the machine's multiply-add peak (register-only
vector loops on 1 and 2 threads, fma_peak) and measures the kernels against it: each
sweep row's fraction_of_fma_peak, and the liver tick's operator_bound_us, the least time
its operator passes (operator_passes_per_tick x multiply_adds_per_pass) can take here.

Prints a table, or with --json exactly one JSON object on standard output:
{\"sweep\": [{\"kernel\", \"nodes\", \"threads\", \"node_sweeps_per_s\", ...}], \"liver\": {\"nodes\",
\"residual_ticks\", \"compute_us\": {\"p50\", \"p99\", \"max\"}, ...}, \"scaling\": [...],
\"memory\": {...}, \"peak_rss_mb\", \"fma_peak\": {...}, \"machine\": {...}}. Progress goes to
standard error.
The full run takes a few minutes; --quick runs small versions of every case in seconds
(for CI: the numbers mean nothing there).",
    after_help = "Examples:
  hapticell bench                                  all cases, a table
  hapticell bench --json > bench.json              the same as one JSON object
  hapticell bench --only sweep,memory              some cases
  hapticell bench --only scaling --plot docs/img/scaling.png
  hapticell bench --quick --json                   seconds; for CI
  hapticell bench --markdown --plot docs/img/scaling.png > BENCHMARKS.md   this page

Exit status: 0 on success; 1 with a one-line reason on bad input or a failure; 2 with one line for a usage error (an unknown option, a missing argument)."
)]
pub struct BenchArgs {
    /// Print one JSON object on standard output instead of the table.
    #[arg(long)]
    pub json: bool,

    /// Print BENCHMARKS.md: the table in a page that says what each case
    /// measures and the command that made it.
    #[arg(long, conflicts_with = "json")]
    pub markdown: bool,

    /// Small versions of every case (seconds, for CI; the numbers mean nothing).
    #[arg(long)]
    pub quick: bool,

    /// Run only these cases (comma-separated; default all).
    #[arg(long, value_enum, value_delimiter = ',', value_name = "CASES")]
    pub only: Vec<Case>,

    /// Timed repetitions per sweep measurement (the median is reported;
    /// default 15, 3 with --quick).
    #[arg(long, value_name = "N")]
    pub repeats: Option<usize>,

    /// The liver case's scenario: its model, supports and tool path, as
    /// `hapticell run` builds them (default
    /// scenarios/bench/liver-smooth-1khz.toml when it exists, else the
    /// built-in phantom at 2.9 mm, about 52,000 nodes).
    #[arg(long, value_name = "FILE")]
    pub scenario: Option<PathBuf>,

    /// Ticks timed in the liver case (default 1000, 20 with --quick); the
    /// scenario's tool path is compressed into them. The case stops early
    /// after 60 s of ticks.
    #[arg(long, value_name = "N")]
    pub ticks: Option<usize>,

    /// Ticks at most after the step load in the residual-ticks measurement
    /// (default 1000, 200 with --quick; it also stops after 120 s).
    #[arg(long, value_name = "N")]
    pub residual_limit: Option<usize>,

    /// Relaxation iterations per tick (the work budget; default: the
    /// scenario's, capped at 25, as `hapticell run` does; at least 2, as
    /// the haptic scene requires).
    #[arg(long, value_name = "N")]
    pub iterations: Option<usize>,

    /// Working precision of the liver case (default f32, as `hapticell run`;
    /// only f32 has the fast kernels).
    #[arg(long, value_enum, default_value_t = Precision::F32)]
    pub precision: Precision,

    /// Threads of the liver case's tick (the haptic thread and persistent
    /// workers; default 2).
    #[arg(long, default_value_t = 2, value_name = "N")]
    pub threads: usize,

    /// Largest model of the scaling case, in nodes (default 1000000, 3000
    /// with --quick).
    #[arg(long, value_name = "NODES")]
    pub scaling_max: Option<usize>,

    /// Write the scaling curve to this PNG (e.g. docs/img/scaling.png).
    #[arg(long, value_name = "FILE.png")]
    pub plot: Option<PathBuf>,

    /// Nodes of the memory case's model (default 1000000, 10000 with --quick).
    #[arg(long, value_name = "NODES")]
    pub memory_nodes: Option<usize>,

    /// Internal: build and step a model of --memory-nodes nodes and print its
    /// peak memory as JSON (the memory case runs this in a child process).
    #[arg(long, hide = true)]
    pub memory_child: bool,
}

/// Runs `hapticell bench`: the cases asked for, in order, into one
/// report, printed as JSON, as BENCHMARKS.md or as a table.
pub fn run(args: BenchArgs) -> Result<()> {
    if args.memory_child {
        return memory_child(args.memory_nodes.unwrap_or(1_000_000));
    }
    let s = settings(&args)?;
    let has = |c: Case| s.cases.contains(&c);
    let mut report = Report {
        machine: Machine::now(),
        quick: s.quick,
        ..Report::default()
    };
    // The roof: the machine's multiply-add peak, measured in this run.
    let peak = (has(Case::Sweep) || has(Case::Liver)).then(|| {
        progress("peak: register-only multiply-adds on 1 and 2 threads");
        FmaPeak::measure(s.quick)
    });
    report.fma_peak = peak.as_ref().map(FmaPeak::report);
    if has(Case::Sweep) {
        progress("sweep: the 64 x 64 x 32-node box");
        let box_nodes = if s.quick { [16, 16, 8] } else { [64, 64, 32] };
        report.sweep = Some(sweep_case(box_nodes, s.repeats, peak.as_ref())?);
    }
    if has(Case::Liver) {
        let l = LiverOptions {
            scenario: s.scenario.clone(),
            quick: s.quick,
            ticks: s.ticks,
            iterations: args.iterations,
            threads: args.threads,
            residual_limit: s.residual_limit,
            fma_peak_per_s: peak.as_ref().map(|p| p.per_s(args.threads)),
        };
        report.liver = Some(match args.precision {
            Precision::F32 => liver_case::<f32>(&l)?,
            Precision::F64 => liver_case::<f64>(&l)?,
        });
    }
    if has(Case::Scaling) {
        let budget = args.iterations.unwrap_or(25);
        let rows = scaling_case(s.scaling_max, budget, s.quick)?;
        if let Some(p) = &args.plot {
            plot_scaling(p, &rows, budget)?;
            progress(&format!("scaling: wrote {}", p.display()));
        }
        report.scaling = Some(rows);
    }
    if has(Case::Memory) {
        progress(&format!(
            "memory: a {}-node phantom in a child process",
            s.memory_nodes
        ));
        let m = memory_case(s.memory_nodes)?;
        report.peak_rss_mb = Some(m.vm_hwm_mb);
        report.memory = Some(m);
    }
    report.bench_process_peak_rss_mb = vm_hwm_mb();
    report.machine_end = MachineEnd {
        load_average: load_average(),
    };
    let stdout = std::io::stdout();
    let mut w = stdout.lock();
    if args.json {
        serde_json::to_writer(&mut w, &report)?;
        writeln!(w)?;
    } else if args.markdown {
        write!(w, "{}", report.markdown(args.plot.as_deref()))?;
    } else {
        write!(w, "{}", report.table())?;
    }
    Ok(())
}

/// The checked settings of a run.
struct Settings {
    quick: bool,
    repeats: usize,
    ticks: usize,
    residual_limit: usize,
    scaling_max: usize,
    memory_nodes: usize,
    scenario: Option<PathBuf>,
    cases: Vec<Case>,
}

/// The run's settings from the command line, each range checked.
fn settings(args: &BenchArgs) -> Result<Settings> {
    let q = args.quick;
    let repeats = args.repeats.unwrap_or(if q { 3 } else { 15 });
    if !(1..=1000).contains(&repeats) {
        bail!("--repeats {repeats}: use 1 to 1000");
    }
    let ticks = args.ticks.unwrap_or(if q { 20 } else { 1000 });
    if let Some(n) = args.residual_limit
        && !(1..=1_000_000).contains(&n)
    {
        bail!("--residual-limit {n}: use 1 to 1000000");
    }
    if !(1..=1_000_000).contains(&ticks) {
        bail!("--ticks {ticks}: use 1 to 1000000");
    }
    let least = hapticell_core::haptics::MIN_TICK_ITERATIONS.0;
    if let Some(n) = args.iterations
        && !(least..=100_000).contains(&n)
    {
        bail!(
            "--iterations {n}: use {least} to 100000 (a dynamic haptic tick needs at least {least} CG iterations)"
        );
    }
    if !(1..=64).contains(&args.threads) {
        bail!("--threads {}: use 1 to 64", args.threads);
    }
    let scaling_max = args
        .scaling_max
        .unwrap_or(if q { 3_000 } else { 1_000_000 });
    if !(1_000..=20_000_000).contains(&scaling_max) {
        bail!("--scaling-max {scaling_max}: use 1000 to 20000000 nodes");
    }
    let memory_nodes = args
        .memory_nodes
        .unwrap_or(if q { 10_000 } else { 1_000_000 });
    if !(1_000..=20_000_000).contains(&memory_nodes) {
        bail!("--memory-nodes {memory_nodes}: use 1000 to 20000000");
    }
    if let Some(p) = &args.plot
        && p.extension().and_then(|e| e.to_str()) != Some("png")
    {
        bail!("--plot {}: the file name must end in .png", p.display());
    }
    let scenario = match &args.scenario {
        Some(p) => {
            if !p.exists() {
                bail!("--scenario {}: file not found", p.display());
            }
            Some(p.clone())
        }
        None if !q => {
            let p = PathBuf::from(DEFAULT_SCENARIO);
            p.exists().then_some(p)
        }
        None => None,
    };
    let cases: Vec<Case> = if args.only.is_empty() {
        vec![Case::Sweep, Case::Liver, Case::Scaling, Case::Memory]
    } else {
        args.only.clone()
    };
    Ok(Settings {
        quick: q,
        repeats,
        ticks,
        residual_limit: args
            .residual_limit
            .unwrap_or(if q { 200 } else { RESIDUAL_TICK_LIMIT }),
        scaling_max,
        memory_nodes,
        scenario,
        cases,
    })
}

/// The liver scenario the full bench uses when it exists.
pub const DEFAULT_SCENARIO: &str = "scenarios/bench/liver-smooth-1khz.toml";

/// The phantom spacing (m) of the liver case without a scenario: about
/// 50,000 nodes.
const PHANTOM_SPACING_M: f64 = 0.0029;

/// The relative static residual of the residual-ticks measurement.
const RESIDUAL_TARGET: f64 = 1e-3;

/// Ticks at most in the residual-ticks measurement.
const RESIDUAL_TICK_LIMIT: usize = 1000;

fn progress(msg: &str) {
    eprintln!("bench: {msg}");
}
