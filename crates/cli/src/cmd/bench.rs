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

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::Arc;
use std::time::Instant;

use anyhow::{Context, Result, bail};
use clap::{Args, ValueEnum};
use hapticell_core::exec::{ExecHandle, Executor, Serial};
use hapticell_core::haptics::timing::Stage;
use hapticell_core::haptics::{HapticScene, SceneConfig};
use hapticell_core::kernel::fast::Level;
use hapticell_core::kernel::{self, Sweep};
use hapticell_core::multigrid::{TickMethod, TickOptions, TickSolver, residual_ticks};
use hapticell_core::{
    Cnn, CnnParams, Components, Field3, Grid, Material, Method, NodeId, Real, Region, SolveOptions,
};
use hapticell_rt::Simulation;
use hapticell_rt::device::{DeviceInput, Trajectory};
use hapticell_rt::scene::SceneSim;
use hapticell_rt::workers::Pool;
use serde::Serialize;
use serde_json::{Value, json};

use crate::scenario::Scenario;
use crate::scenario::build::Model;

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

/// Runs `hapticell bench`.
pub fn run(args: BenchArgs) -> Result<()> {
    if args.memory_child {
        return memory_child(args.memory_nodes.unwrap_or(1_000_000));
    }
    let Settings {
        quick: q,
        repeats,
        ticks,
        scaling_max,
        memory_nodes,
        scenario,
        cases,
    } = settings(&args)?;
    let has = |c: Case| cases.contains(&c);

    let mut out = serde_json::Map::new();
    out.insert("machine".into(), machine());
    out.insert("quick".into(), json!(q));
    // The roof: the machine's multiply-add peak, measured in this run.
    let peak = (has(Case::Sweep) || has(Case::Liver)).then(|| {
        progress("peak: register-only multiply-adds on 1 and 2 threads");
        FmaPeak::measure(q)
    });
    if let Some(p) = &peak {
        out.insert("fma_peak".into(), p.json());
    }
    if has(Case::Sweep) {
        progress("sweep: the 64 x 64 x 32-node box");
        let box_nodes = if q { [16, 16, 8] } else { [64, 64, 32] };
        let rows = sweep_case(box_nodes, repeats, peak.as_ref())?;
        out.insert("sweep".into(), serde_json::to_value(rows)?);
    }
    if has(Case::Liver) {
        let l = LiverOptions {
            scenario: scenario.clone(),
            quick: q,
            ticks,
            iterations: args.iterations,
            threads: args.threads,
            residual_limit: args.residual_limit.unwrap_or(if q {
                200
            } else {
                RESIDUAL_TICK_LIMIT
            }),
            fma_peak_per_s: peak.as_ref().map(|p| p.per_s(args.threads)),
        };
        let v = match args.precision {
            Precision::F32 => liver_case::<f32>(&l)?,
            Precision::F64 => liver_case::<f64>(&l)?,
        };
        out.insert("liver".into(), v);
    }
    if has(Case::Scaling) {
        let budget = args.iterations.unwrap_or(25);
        let rows = scaling_case(scaling_max, budget, q)?;
        if let Some(p) = &args.plot {
            plot_scaling(p, &rows, budget)?;
            progress(&format!("scaling: wrote {}", p.display()));
        }
        out.insert("scaling".into(), serde_json::to_value(&rows)?);
    }
    if has(Case::Memory) {
        progress(&format!(
            "memory: a {memory_nodes}-node phantom in a child process"
        ));
        let m = memory_case(memory_nodes)?;
        out.insert(
            "peak_rss_mb".into(),
            m.get("vm_hwm_mb").cloned().unwrap_or(Value::Null),
        );
        out.insert("memory".into(), m);
    }
    out.insert("bench_process_peak_rss_mb".into(), json!(vm_hwm_mb()));
    out.insert(
        "machine_end".into(),
        json!({"load_average": load_average()}),
    );
    let v = Value::Object(out);
    let stdout = std::io::stdout();
    let mut w = stdout.lock();
    if args.json {
        serde_json::to_writer(&mut w, &v)?;
        writeln!(w)?;
    } else if args.markdown {
        write!(w, "{}", markdown(&v, args.plot.as_deref()))?;
    } else {
        write!(w, "{}", table(&v))?;
    }
    Ok(())
}

/// The checked settings of a run.
struct Settings {
    quick: bool,
    repeats: usize,
    ticks: usize,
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
        scaling_max,
        memory_nodes,
        scenario,
        cases,
    })
}

/// BENCHMARKS.md: how it is made, what each case measures, the table of
/// this run, and the scaling plot when one was drawn.
fn markdown(v: &Value, plot: Option<&Path>) -> String {
    let plot_arg = plot.map_or(String::new(), |p| format!(" --plot {}", p.display()));
    let mut s = format!(
        "# Benchmarks\n\n\
         This page is the output of one command, run on the machine its table\n\
         names (CPUs, model, load average at the start and end):\n\n\
         ```sh\n\
         cargo build --release -p hapticell\n\
         target/release/hapticell bench --markdown{plot_arg} > BENCHMARKS.md\n\
         ```\n\n\
         What the cases measure (`hapticell bench --help` has the details):\n\n\
         - **fma_peak**: the machine's multiply-add peak, register-only vector\n  \
           loops on 1 and 2 threads, for every SIMD level the CPU has.\n\
         - **sweep**: one CNN sweep (node-sweeps/s) of the reference and the fast\n  \
           kernel on a 64 x 64 x 32-node box, on 1 and 2 threads, and the\n  \
           fraction of the peak that is.\n\
         - **liver**: the haptic tick on the >= 50,000-node liver of\n  \
           `scenarios/bench/liver-smooth-1khz.toml` (compute p50/p99/max over\n  \
           its press, as `hapticell run --single-rate` steps it), the least time\n  \
           its operator passes can take here, and the ticks until the residual\n  \
           of a step load is below 1e-3.\n\
         - **scaling**: one tick's physics on phantom livers of 1e3 to 1e6 nodes.\n\
         - **memory**: the peak resident memory of a 1,000,000-node model.\n\n\
         The real-time loop itself (the two loops at 1 kHz on these livers) is\n\
         measured by `hapticell run scenarios/bench/liver-smooth-1khz.toml\n\
         --threads 2 --duration 10`, whose stats.json has the rates.\n\n\
         ```text\n"
    );
    s.push_str(&table(v));
    s.push_str("```\n");
    if let Some(p) = plot {
        s.push_str(&format!(
            "\n![tick cost against model size]({})\n",
            p.display()
        ));
    }
    s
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

// ----- machine --------------------------------------------------------

fn load_average() -> Option<[f64; 3]> {
    let s = std::fs::read_to_string("/proc/loadavg").ok()?;
    let v: Vec<f64> = s
        .split_whitespace()
        .take(3)
        .filter_map(|x| x.parse().ok())
        .collect();
    (v.len() == 3).then(|| [v[0], v[1], v[2]])
}

fn cpu_model() -> Option<String> {
    let s = std::fs::read_to_string("/proc/cpuinfo").ok()?;
    s.lines()
        .find(|l| l.starts_with("model name"))
        .and_then(|l| l.split_once(':'))
        .map(|(_, v)| v.trim().to_string())
}

fn machine() -> Value {
    json!({
        "cpus": std::thread::available_parallelism().map_or(0, |n| n.get()),
        "cpu_model": cpu_model(),
        "load_average": load_average(),
        "os": std::env::consts::OS,
        "arch": std::env::consts::ARCH,
    })
}

/// A `/proc/self/status` entry in MB (`VmHWM`, `VmRSS`), if readable.
fn status_mb(key: &str) -> Option<f64> {
    let s = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = s.lines().find(|l| l.starts_with(key))?;
    let kb: f64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb / 1024.0)
}

fn vm_hwm_mb() -> Option<f64> {
    status_mb("VmHWM:")
}

/// CPU time of the whole process (all threads), in seconds.
fn process_cpu_s() -> f64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `ts` is a valid, writable timespec; the clock id is a
    // constant Linux supports.
    unsafe {
        libc::clock_gettime(libc::CLOCK_PROCESS_CPUTIME_ID, &mut ts);
    }
    ts.tv_sec as f64 + ts.tv_nsec as f64 * 1e-9
}

// ----- statistics -----------------------------------------------------

fn median(v: &mut [f64]) -> f64 {
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n == 0 {
        f64::NAN
    } else if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}

/// Nearest-rank quantile of sorted values.
fn quantile(sorted: &[f64], q: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    let rank = ((q * sorted.len() as f64).ceil() as usize).clamp(1, sorted.len());
    sorted[rank - 1]
}

// ----- sweep ----------------------------------------------------------

/// One row of the sweep table.
#[derive(Debug, Clone, Serialize)]
pub struct SweepRow {
    /// Which kernel: `reference` (the straightforward loops) or `fast`.
    pub kernel: String,
    /// The fast kernel's SIMD level (`avx512`, `avx2`, `baseline`), or
    /// `scalar` for the reference.
    pub simd: String,
    /// Cells swept.
    pub nodes: usize,
    /// Threads.
    pub threads: usize,
    /// Cells times sweeps per second (median sweep time).
    pub node_sweeps_per_s: f64,
    /// Median time of one sweep (ms).
    pub median_ms: f64,
    /// Fastest sweep (ms).
    pub min_ms: f64,
    /// Median CPU time of one sweep, all threads together (ms): about
    /// `threads * median_ms` on an idle machine, less when other processes
    /// took the cores.
    pub cpu_ms: f64,
    /// Timed sweeps.
    pub repeats: usize,
    /// Largest difference to the reference kernel's output over one
    /// sweep from the same state (m); 0 for the reference itself.
    pub max_diff_to_reference_m: f64,
    /// Useful multiply-adds per node-sweep: the operator's nonzero
    /// coefficients per cell ([`Plan::multiply_adds`](hapticell_core::kernel::fast::Plan::multiply_adds)
    /// over the cells; the same count for both kernels).
    pub multiply_adds_per_node: f64,
    /// `node_sweeps_per_s * multiply_adds_per_node` over the machine's
    /// multiply-add peak on as many threads, measured in the same run
    /// (`fma_peak`); 0 if it was not measured.
    pub fraction_of_fma_peak: f64,
}

/// The benchmark box: `nodes` grid nodes per axis, 5 mm spacing, liver
/// tissue, bottom fixed, a load on the top face.
fn sweep_box(nodes: [usize; 3]) -> Result<Cnn<f32>> {
    let h = 0.005;
    let cubes = nodes.map(|n| n - 1);
    let grid = Grid::new_box([0.0; 3], h, cubes, Material::liver()).context("benchmark box")?;
    let mut cnn = Cnn::<f32>::new(grid, CnnParams::default()).context("benchmark network")?;
    let top_z = cubes[2] as f64 * h;
    for n in cnn.cells().collect::<Vec<_>>() {
        let p = cnn.position(n);
        if p[2] <= 1e-9 {
            cnn.fix(n, Components::ALL, [0.0; 3]);
        } else if p[2] >= top_z - 1e-9 {
            cnn.set_force(n, [0.0, 0.0, -1e-4]);
        }
    }
    Ok(cnn)
}

/// A small deterministic pseudo-random state (m) at the free cells, so the
/// sweep works on non-trivial numbers.
fn seeded_state(cells: &[u32], len: usize) -> Field3<f32> {
    let mut f = Field3::<f32>::zeros(len);
    let mut s: u64 = 0x9e37_79b9_7f4a_7c15;
    for &p in cells {
        for a in 0..3 {
            s ^= s << 13;
            s ^= s >> 7;
            s ^= s << 17;
            f.c[a][p as usize] = ((s >> 40) as f32 / (1u64 << 24) as f32 - 0.5) * 1e-4;
        }
    }
    f
}

/// One reference sweep of `s` from `u` into `out` on `threads` threads
/// (scoped threads over contiguous halves of the cell list).
fn reference_sweep(s: &Sweep<'_, f32>, u: &Field3<f32>, out: &mut Field3<f32>, threads: usize) {
    if threads <= 1 {
        kernel::sweep_range(s, u, out.slice_mut());
        return;
    }
    let cells = s.op.cells;
    let chunks: Vec<&[u32]> = cells.chunks(cells.len().div_ceil(threads).max(1)).collect();
    std::thread::scope(|sc| {
        let mut rest = Some(out.slice_mut());
        for (i, part) in chunks.iter().enumerate() {
            let r = rest.take().expect("the rest of the field");
            let slice = match chunks.get(i + 1) {
                Some(next) => {
                    let (a, b) = r.split_at(next[0] as usize);
                    rest = Some(b);
                    a
                }
                None => r,
            };
            let sw = s.with_cells(part);
            sc.spawn(move || kernel::sweep_range(&sw, u, slice));
        }
    });
}

fn sweep_case(
    box_nodes: [usize; 3],
    repeats: usize,
    peak: Option<&FmaPeak>,
) -> Result<Vec<SweepRow>> {
    let mut cnn = sweep_box(box_nodes)?;
    let len = cnn.lattice().len();
    let cells: Vec<u32> = cnn.lattice().cells.clone();
    let u0 = seeded_state(&cells, len);
    let mut rows = Vec::new();
    // The reference answer of one sweep from u0 (the oracle of every row).
    let mut want = u0.clone();
    {
        let s = cnn.static_sweep();
        kernel::sweep_range(&s, &u0, want.slice_mut());
        for threads in [1usize, 2] {
            let mut a = u0.clone();
            let mut b = u0.clone();
            reference_sweep(&s, &a, &mut b, threads);
            let diff = max_diff(&cells, &b, &want);
            // Timed sweeps ping-ponging between two buffers.
            let mut times = Vec::with_capacity(repeats);
            let mut cpu = Vec::with_capacity(repeats);
            for _ in 0..repeats {
                let (t, c) = (Instant::now(), process_cpu_s());
                reference_sweep(&s, &a, &mut b, threads);
                times.push(t.elapsed().as_secs_f64());
                cpu.push(process_cpu_s() - c);
                std::mem::swap(&mut a, &mut b);
            }
            rows.push(sweep_row(
                "reference",
                "scalar",
                cells.len(),
                threads,
                times,
                cpu,
                diff,
            ));
        }
    }
    // The fast kernel: the best SIMD level on 1 and 2 threads (the rt
    // worker pool), the lower levels this CPU has on 1 thread.
    let pool = Pool::new(2).context("worker pool")?;
    let best = Level::detect();
    let mut levels: Vec<Level> = vec![best];
    levels.extend(Level::supported().filter(|&l| l != best));
    for level in levels {
        if !cnn.plan_mut().set_level(level) {
            continue;
        }
        let fs = cnn.fast_sweep();
        let thread_counts: &[usize] = if level == best { &[1, 2] } else { &[1] };
        for &threads in thread_counts {
            let exec: &dyn Executor = if threads == 1 { &Serial } else { &pool };
            let mut a = u0.clone();
            let mut b = u0.clone();
            fs.run(&a, &mut b, exec);
            let diff = max_diff(&cells, &b, &want);
            let mut times = Vec::with_capacity(repeats);
            let mut cpu = Vec::with_capacity(repeats);
            for _ in 0..repeats {
                let (t, c) = (Instant::now(), process_cpu_s());
                fs.run(&a, &mut b, exec);
                times.push(t.elapsed().as_secs_f64());
                cpu.push(process_cpu_s() - c);
                std::mem::swap(&mut a, &mut b);
            }
            rows.push(sweep_row(
                "fast",
                level.name(),
                cells.len(),
                threads,
                times,
                cpu,
                diff,
            ));
        }
    }
    cnn.plan_mut().set_level(best);
    let per_node = cnn.plan().multiply_adds() as f64 / cells.len().max(1) as f64;
    for r in &mut rows {
        r.multiply_adds_per_node = per_node;
        r.fraction_of_fma_peak =
            peak.map_or(0.0, |p| r.node_sweeps_per_s * per_node / p.per_s(r.threads));
    }
    Ok(rows)
}

// ----- roofline -------------------------------------------------------

/// The machine's multiply-add peak at the fast kernels' SIMD level
/// ([`hapticell_core::kernel::peak`]): register-only loops on 1 and 2
/// threads at once, and on 1 thread at every level this CPU has.
///
/// A peak is the most the machine did: each figure is the best of
/// [`FmaPeak::RUNS`] runs (other load and frequency changes only slow a
/// run down), after a warm-up that brings the core to its vector clock,
/// each run calibrated to last at least [`FmaPeak::run_s`] (far above the
/// clock's resolution).
struct FmaPeak {
    level: Level,
    /// Multiply-adds per second on 1 and on 2 threads at `level`.
    per_s: [f64; 2],
    /// Multiply-adds per second on 1 thread at each supported level.
    per_level: Vec<(Level, f64)>,
}

impl FmaPeak {
    /// Timed runs per figure.
    const RUNS: usize = 5;

    /// Least duration of one timed run (s).
    fn run_s(quick: bool) -> f64 {
        if quick { 0.005 } else { 0.05 }
    }

    fn measure(quick: bool) -> Self {
        let level = Level::detect();
        let min_s = Self::run_s(quick);
        // Warm-up: a few times the run length, untimed.
        let rounds = Self::calibrate(level, min_s);
        Self::rate(level, rounds, 1);
        let per_s = [1usize, 2].map(|threads| {
            (0..Self::RUNS)
                .map(|_| Self::rate(level, rounds, threads))
                .fold(0.0, f64::max)
        });
        let per_level = Level::supported()
            .map(|l| {
                let rounds = Self::calibrate(l, min_s);
                let best = (0..Self::RUNS)
                    .map(|_| Self::rate(l, rounds, 1))
                    .fold(0.0, f64::max);
                (l, best)
            })
            .collect();
        Self {
            level,
            per_s,
            per_level,
        }
    }

    /// Rounds of the loop at `level` that take at least `min_s` on one
    /// thread (doubling from a short run).
    fn calibrate(level: Level, min_s: f64) -> u64 {
        use hapticell_core::kernel::peak;
        let mut rounds = 1u64 << 12;
        loop {
            let t = Instant::now();
            std::hint::black_box(peak::multiply_add_loop(level, rounds));
            if t.elapsed().as_secs_f64() >= min_s || rounds >= 1 << 40 {
                return rounds;
            }
            rounds *= 2;
        }
    }

    /// Multiply-adds per second of `threads` threads each running `rounds`
    /// rounds at `level` at once (the sum of the threads' rates).
    fn rate(level: Level, rounds: u64, threads: usize) -> f64 {
        use hapticell_core::kernel::peak;
        let per_round = peak::multiply_adds_per_round(level) as f64;
        let barrier = std::sync::Barrier::new(threads);
        std::thread::scope(|sc| {
            let handles: Vec<_> = (0..threads)
                .map(|_| {
                    sc.spawn(|| {
                        barrier.wait();
                        let t = Instant::now();
                        let x = peak::multiply_add_loop(level, rounds);
                        let s = t.elapsed().as_secs_f64();
                        std::hint::black_box(x);
                        rounds as f64 * per_round / s.max(1e-9)
                    })
                })
                .collect();
            handles.into_iter().map(|h| h.join().unwrap_or(0.0)).sum()
        })
    }

    /// The peak on `threads` threads (2 and more: the 2-thread figure).
    fn per_s(&self, threads: usize) -> f64 {
        self.per_s[usize::from(threads > 1)]
    }

    fn json(&self) -> Value {
        let levels: serde_json::Map<String, Value> = self
            .per_level
            .iter()
            .map(|(l, r)| (l.name().to_string(), json!(r)))
            .collect();
        json!({
            "simd": self.level.name(),
            "lanes": self.level.lanes(),
            "multiply_adds_per_s_1_thread": self.per_s[0],
            "multiply_adds_per_s_2_threads": self.per_s[1],
            "multiply_adds_per_s_1_thread_by_level": levels,
            "runs": Self::RUNS,
            "note": "register-only vector multiply-add loops (hapticell_core::kernel::peak), f32 lanes, the best of the runs after a warm-up: no kernel of multiply-adds can exceed this on this machine",
        })
    }
}

/// The share of a plan's cells in runs of length 1, 2-3, 4-7, 8-15, 16-31
/// and 32 or more (the fast kernels' vector widths and per-cell path).
fn run_length_shares(plan: &hapticell_core::kernel::fast::Plan) -> Value {
    const BINS: [(&str, usize); 6] = [
        ("1", 1),
        ("2-3", 3),
        ("4-7", 7),
        ("8-15", 15),
        ("16-31", 31),
        ("32+", usize::MAX),
    ];
    let mut cells = [0usize; 6];
    for r in plan.node_runs() {
        let k = BINS.iter().position(|&(_, hi)| r.len() <= hi).unwrap_or(5);
        cells[k] += r.len();
    }
    let total = plan.cells().max(1) as f64;
    let mut m = serde_json::Map::new();
    for ((name, _), c) in BINS.iter().zip(cells) {
        m.insert((*name).into(), json!(c as f64 / total));
    }
    Value::Object(m)
}

fn max_diff(cells: &[u32], a: &Field3<f32>, b: &Field3<f32>) -> f64 {
    let mut d = 0.0f64;
    for &p in cells {
        for c in 0..3 {
            d = d.max((a.c[c][p as usize] as f64 - b.c[c][p as usize] as f64).abs());
        }
    }
    d
}

fn sweep_row(
    kernel: &str,
    level: &str,
    nodes: usize,
    threads: usize,
    mut times: Vec<f64>,
    mut cpu: Vec<f64>,
    diff: f64,
) -> SweepRow {
    let repeats = times.len();
    let min = times.iter().copied().fold(f64::INFINITY, f64::min);
    let med = median(&mut times);
    let cpu_med = median(&mut cpu);
    progress(&format!(
        "sweep: {kernel} kernel ({level}), {threads} thread(s): {:.1} M node-sweeps/s",
        nodes as f64 / med / 1e6
    ));
    SweepRow {
        kernel: kernel.into(),
        simd: level.into(),
        nodes,
        threads,
        node_sweeps_per_s: nodes as f64 / med,
        median_ms: med * 1e3,
        min_ms: min * 1e3,
        cpu_ms: cpu_med * 1e3,
        repeats,
        max_diff_to_reference_m: diff,
        multiply_adds_per_node: 0.0,
        fraction_of_fma_peak: 0.0,
    }
}

// ----- models ---------------------------------------------------------

/// The phantom liver network at `h` (m), lowest layer of cells fixed (on a
/// table, as in `hapticell demo`).
fn phantom_network<T: Real>(h: f64) -> Result<Cnn<T>> {
    Ok(hapticell_mesh::phantom::on_table::<T>(h)
        .map_err(|e| anyhow::anyhow!("liver phantom at spacing {h} m: {e}"))?
        .cnn)
}

/// The highest cell within a spacing of the model's x-y centre, and the
/// centre `(x, y)` (m).
fn top_centre<T: Real>(cnn: &Cnn<T>) -> Option<(NodeId, f64, f64)> {
    let h = cnn.grid().spacing_m();
    let (mut lo, mut hi) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
    for n in cnn.cells() {
        let p = cnn.position(n);
        for a in 0..2 {
            lo[a] = lo[a].min(p[a]);
            hi[a] = hi[a].max(p[a]);
        }
    }
    let (cx, cy) = (0.5 * (lo[0] + hi[0]), 0.5 * (lo[1] + hi[1]));
    cnn.cells()
        .filter(|&n| {
            let p = cnn.position(n);
            (p[0] - cx).abs() <= h && (p[1] - cy).abs() <= h
        })
        .max_by(|&a, &b| cnn.position(a)[2].total_cmp(&cnn.position(b)[2]))
        .map(|n| (n, cx, cy))
}

/// A step load: 0.5 N downward spread over the cells within 1 cm (at least
/// two spacings) of the top centre. Returns the loaded cells.
fn apply_step_load<T: Real>(cnn: &mut Cnn<T>) -> Result<usize> {
    let (top, _, _) = top_centre(cnn).context("the model has no top cell")?;
    let r = (2.0 * cnn.grid().spacing_m()).max(0.01);
    let nodes: Vec<NodeId> = cnn
        .cells_in(&Region::Sphere {
            center: cnn.position(top),
            radius: r,
        })
        .into_iter()
        .filter(|&n| cnn.fixed(n) == Components::NONE)
        .collect();
    if nodes.is_empty() {
        bail!("no free cell under the step load");
    }
    let f = -0.5 / nodes.len() as f64;
    for &n in &nodes {
        cnn.set_force(n, [0.0, 0.0, f]);
    }
    Ok(nodes.len())
}

/// The phantom spacing (m) for at least about `nodes` nodes: the node
/// count `N(h) = a / h^3 + b / h^2` (volume and surface terms) fitted at
/// two calibration spacings, solved by bisection, 1% to spare.
fn phantom_spacing_for(nodes: usize) -> Result<f64> {
    let count = |h: f64| -> Result<f64> {
        let m = hapticell_mesh::phantom::try_liver(h)
            .map_err(|e| anyhow::anyhow!("liver phantom at spacing {h} m: {e}"))?;
        Ok(m.cell_count() as f64)
    };
    let (h1, h2) = (0.008, 0.004);
    let (n1, n2) = (count(h1)?, count(h2)?);
    // n = a x^3 + b x^2 with x = 1/h: two linear equations in (a, b).
    let (x1, x2) = (1.0 / h1, 1.0 / h2);
    let det = x1.powi(3) * x2.powi(2) - x2.powi(3) * x1.powi(2);
    let a = (n1 * x2.powi(2) - n2 * x1.powi(2)) / det;
    let b = (x1.powi(3) * n2 - x2.powi(3) * n1) / det;
    let want = 1.01 * nodes as f64;
    let n_of = |h: f64| a / h.powi(3) + b / h.powi(2);
    let (mut lo, mut hi) = (1e-4_f64, 0.05_f64);
    for _ in 0..100 {
        let mid = (lo * hi).sqrt();
        if n_of(mid) > want {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    Ok(lo)
}

// ----- liver ----------------------------------------------------------

struct LiverOptions {
    scenario: Option<PathBuf>,
    quick: bool,
    ticks: usize,
    iterations: Option<usize>,
    threads: usize,
    residual_limit: usize,
    /// The machine's multiply-add peak on `threads` threads, if measured.
    fma_peak_per_s: Option<f64>,
}

/// The liver case's model: network, tool and path.
struct LiverSetup<T: Real> {
    cnn: Cnn<T>,
    source: String,
    tool_radius_m: f64,
    device: String,
    path: Trajectory,
    iterations: usize,
}

fn liver_setup<T: Real>(o: &LiverOptions) -> Result<LiverSetup<T>> {
    if let Some(p) = &o.scenario {
        let sc = Scenario::load(p).map_err(|e| anyhow::anyhow!("{e}"))?;
        let model = Model::build(&sc).map_err(|e| anyhow::anyhow!("{e}"))?;
        let Some(tool) = &sc.tool else {
            bail!("--scenario {}: needs a [tool] path", p.display());
        };
        let path =
            Trajectory::from_keyframes(&tool.item.path).context("the scenario's tool path")?;
        let cnn = model.cnn.converted::<T>().context("network")?;
        return Ok(LiverSetup {
            cnn,
            source: p.display().to_string(),
            tool_radius_m: tool.item.radius_m,
            device: tool.item.device.clone(),
            path,
            iterations: o.iterations.unwrap_or(model.options.max_iterations.min(25)),
        });
    }
    let h = if o.quick { 0.02 } else { PHANTOM_SPACING_M };
    let cnn = phantom_network::<T>(h)?;
    let (top, cx, cy) = top_centre(&cnn).context("the phantom has no top cell")?;
    let radius = 0.01;
    let z_contact = cnn.position(top)[2] + radius + 0.5 * h;
    let keys = super::demo::press_path(10.0, cx, cy, z_contact, 0.006);
    Ok(LiverSetup {
        cnn,
        source: format!("built-in phantom, h = {h} m"),
        tool_radius_m: radius,
        device: "falcon".into(),
        path: Trajectory::from_keyframes(&keys).context("press path")?,
        iterations: o.iterations.unwrap_or(25),
    })
}

/// The liver case: the residual after a step load (cell-update CG and the
/// multigrid tick solver, ticks to the target), then the tick's compute
/// over the scenario's press.
fn liver_case<T: Real>(o: &LiverOptions) -> Result<Value> {
    progress("liver: building the model");
    let t_build = Instant::now();
    let setup = liver_setup::<T>(o)?;
    let press_point_m = top_centre(&setup.cnn).map(|(n, _, _)| setup.cnn.position(n));
    let build_s = t_build.elapsed().as_secs_f64();
    let nodes = setup.cnn.cell_count();
    progress(&format!(
        "liver: {} nodes ({}), {} iterations per tick",
        nodes, setup.source, setup.iterations
    ));
    let limit = o.residual_limit;
    let (cg_ticks, history, loaded) = cg_residual_ticks(&setup.cnn, setup.iterations, limit)?;
    let (multigrid, mg_residual_ticks) = multigrid_ticks(&setup.cnn, o)?;
    let source = setup.source.clone();
    let (iterations, tool_start_m) = (setup.iterations, setup.path.sample(0.0).0);
    let press = press_ticks(setup, o)?;
    let PressTicks {
        mut times,
        mut cpu,
        mut stage_times,
        contact_ticks,
        fault_ticks,
        max_force,
        passes_per_tick,
        multiply_adds_per_pass,
        run_lengths,
        fast,
        spacing_m,
    } = press;
    let count_ticks = mg_residual_ticks;
    // The least time these passes can take at the machine's peak.
    let operator_bound_us = o
        .fma_peak_per_s
        .filter(|_| fast)
        .map(|peak| passes_per_tick * multiply_adds_per_pass as f64 / peak * 1e6);
    let mean = times.iter().sum::<f64>() / times.len() as f64;
    times.sort_by(f64::total_cmp);
    let p50 = quantile(&times, 0.5);
    let p99 = quantile(&times, 0.99);
    let max = *times.last().unwrap_or(&f64::NAN);
    cpu.sort_by(f64::total_cmp);
    let cpu_us = json!({
        "p50": quantile(&cpu, 0.5),
        "p99": quantile(&cpu, 0.99),
        "max": cpu.last().copied(),
    });
    progress(&format!(
        "liver: tick compute p50 {p50:.0} us, p99 {p99:.0} us, max {max:.0} us over {} ticks",
        times.len()
    ));
    let stages_us = stage_percentiles(&mut stage_times);
    let step_p50 = Stage::ALL
        .iter()
        .position(|&s| s == Stage::Step)
        .map(|i| quantile(&stage_times[i], 0.5));
    Ok(json!({
        "source": source,
        "nodes": nodes,
        "spacing_m": spacing_m,
        "precision": std::any::type_name::<T>(),
        "threads": o.threads,
        "solver": if fast { "cg, fast kernels" } else { "cg, reference kernels" },
        "iterations_per_tick": iterations,
        "residual_ticks": count_ticks,
        "residual_ticks_solver": "multigrid mg-cg (hapticell_core::multigrid::residual_ticks)",
        "residual_target": RESIDUAL_TARGET,
        "residual_tick_limit": limit,
        "multigrid": multigrid,
        "residual_ticks_cg": cg_ticks,
        "residual_after_ticks_cg": history,
        "top_centre_m": press_point_m,
        "tool_start_m": tool_start_m,
        "step_load": {"force_n": [0.0, 0.0, -0.5], "cells": loaded},
        "compute_us": {"p50": p50, "p99": p99, "max": max, "mean": mean},
        "compute_cpu_us": cpu_us,
        "compute_cpu_note": "CPU time of the whole process per tick (all threads, workers' spinning included)",
        "stages_us": stages_us,
        "stages_note": "each stage of the tick from the scene's own stage timers (hapticell_core::haptics::timing), percentiles over the same ticks as compute_us; the stages sum to a little less than the tick (the glue between them, waking the workers)",
        "ticks": times.len(),
        "contact_ticks": contact_ticks,
        "fault_ticks": fault_ticks,
        "fault_note": "ticks whose physics faulted (non-finite state, or a runaway clamped by the output saturation); the model is reset after each, as the runtime's safety stage does",
        "max_force_n": max_force,
        "operator_passes_per_tick": fast.then_some(passes_per_tick),
        "multiply_adds_per_pass": multiply_adds_per_pass,
        "cells_by_run_length": run_lengths,
        "operator_bound_us": operator_bound_us,
        "operator_bound_fraction_of_step_p50": operator_bound_us.zip(step_p50).map(|(b, s)| b / s),
        "operator_bound_note": "the least time the tick's operator passes can take at the machine's multiply-add peak on these threads (fma_peak), with no memory traffic and no element-wise work: operator_passes_per_tick * multiply_adds_per_pass / peak",
        "cells_by_run_length_note": "the share of the cells in runs (consecutive cells of one template) of each length: runs of 1-3 take the fast kernels' per-cell path, 4-7 their 4-lane vectors",
        "build_s": build_s,
        "note": "ticks timed one after another as fast as they run (not in real time), the tool path compressed into them",
    }))
}

/// Ticks of the cell-update CG (the tick's budget of iterations each)
/// until the residual after a step load is below [`RESIDUAL_TARGET`]: the
/// count (`None`: more than `limit`), the residual after each tick, and
/// the loaded cells.
fn cg_residual_ticks<T: Real>(
    cnn: &Cnn<T>,
    iterations: usize,
    limit: usize,
) -> Result<(Option<usize>, Vec<f64>, usize)> {
    let mut rcnn = cnn.clone();
    let loaded = apply_step_load(&mut rcnn)?;
    let opts = SolveOptions {
        tolerance: RESIDUAL_TARGET,
        max_iterations: iterations,
        method: Method::Cg,
    };
    let mut cg_ticks = None;
    let mut history = Vec::new();
    let t_res = Instant::now();
    for tick in 1..=limit {
        let r = rcnn.solve_static(&opts);
        history.push(r.relative_residual);
        if r.relative_residual < RESIDUAL_TARGET {
            cg_ticks = Some(tick);
            break;
        }
        if t_res.elapsed().as_secs_f64() > 120.0 {
            break;
        }
    }
    progress(&format!(
        "liver: residual below {RESIDUAL_TARGET:e} after {} ticks",
        cg_ticks.map_or(format!("more than {}", history.len()), |t| t.to_string())
    ));
    Ok((cg_ticks, history, loaded))
}

/// The same with the tick-budgeted multigrid solver (conjugate gradients
/// preconditioned by one V-cycle per tick), and its tick time on one
/// thread and on the case's threads: the report's `multigrid` object and
/// the residual's tick count.
fn multigrid_ticks<T: Real>(cnn: &Cnn<T>, o: &LiverOptions) -> Result<(Value, Option<usize>)> {
    let limit = o.residual_limit;
    let mut mcnn = cnn.clone();
    mcnn.reset();
    mcnn.clear_forces();
    let mut mg = TickSolver::new(&mut mcnn, TickOptions::method(TickMethod::MgCg))
        .map_err(|e| anyhow::anyhow!("multigrid: {e}"))?;
    apply_step_load(&mut mcnn)?;
    let count = residual_ticks(&mut mcnn, &mut mg, RESIDUAL_TARGET, limit);
    progress(&format!(
        "liver: multigrid (mg-cg): residual below {RESIDUAL_TARGET:e} after {} ticks",
        count
            .ticks
            .map_or(format!("more than {limit}"), |t| t.to_string())
    ));
    let mg_ticks = if o.quick { 20 } else { 200 };
    let time_ticks = |mcnn: &mut Cnn<T>, mg: &mut TickSolver<T>| {
        mcnn.reset();
        mg.restart();
        let mut times = Vec::with_capacity(mg_ticks);
        for _ in 0..mg_ticks {
            let t = Instant::now();
            let r = mg.tick(mcnn);
            times.push(t.elapsed().as_secs_f64() * 1e6);
            std::hint::black_box(r);
        }
        times.sort_by(f64::total_cmp);
        times
    };
    let mg_times = time_ticks(&mut mcnn, &mut mg);
    // The same ticks with the liver case's threads (the kernels' chunks on
    // the worker pool; the multigrid's element-wise loops stay on the
    // calling thread).
    let mut mg_times_t = Vec::new();
    if o.threads > 1 {
        let pool = Pool::new(o.threads).context("worker pool")?;
        mcnn.set_executor(ExecHandle(std::sync::Arc::new(pool)));
        mg_times_t = time_ticks(&mut mcnn, &mut mg);
    }
    let multigrid = json!({
        "method": "mg-cg (CG preconditioned by one V-cycle, 1 step per tick)",
        "residual_ticks": count.ticks,
        "residual_history": count.history,
        "work_per_tick_sweeps": count.work_per_tick,
        "levels_cells": mg.hierarchy().map(|h| h.level_cells()),
        "tick_us": {
            "p50": quantile(&mg_times, 0.5),
            "p99": quantile(&mg_times, 0.99),
            "max": mg_times.last().copied(),
        },
        "ticks_timed": mg_ticks,
        "threads": 1,
        "tick_us_threads": (o.threads > 1).then(|| json!({
            "threads": o.threads,
            "p50": quantile(&mg_times_t, 0.5),
            "p99": quantile(&mg_times_t, 0.99),
            "max": mg_times_t.last().copied(),
        })),
    });
    Ok((multigrid, count.ticks))
}

/// What the press's ticks measured.
struct PressTicks {
    /// Wall time of each tick (us).
    times: Vec<f64>,
    /// The process's CPU time of each tick (us).
    cpu: Vec<f64>,
    /// Each stage's time of each tick (us), in [`Stage::ALL`]'s order.
    stage_times: [Vec<f64>; 5],
    contact_ticks: usize,
    fault_ticks: usize,
    max_force: f64,
    passes_per_tick: f64,
    multiply_adds_per_pass: u64,
    run_lengths: Value,
    fast: bool,
    spacing_m: f64,
}

/// The tick's compute over the scenario's press, compressed into
/// `o.ticks` ticks, timed one after another.
fn press_ticks<T: Real>(setup: LiverSetup<T>, o: &LiverOptions) -> Result<PressTicks> {
    let mut cfg = SceneConfig::new(setup.tool_radius_m);
    cfg.device = hapticell_core::haptics::DeviceSpec::preset(&setup.device)
        .unwrap_or_else(hapticell_core::haptics::DeviceSpec::falcon);
    cfg.solve.max_iterations = setup.iterations.max(1);
    let scene = HapticScene::new(setup.cnn, cfg).context("cannot set up the haptic scene")?;
    let mut sim = SceneSim::with_threads(scene, "bench liver", o.threads)
        .map_err(|e| anyhow::anyhow!("{e}"))?;
    let fast = sim.scene().cnn().is_fast() && std::any::type_name::<T>() == "f32";
    let dt = 1e-3;
    let end = setup.path.end_s();
    let mut times = Vec::with_capacity(o.ticks);
    let mut cpu = Vec::with_capacity(o.ticks);
    // Per stage of the tick (read, collide, step, react, render), from the
    // scene's own stage timers (us).
    let mut stage_times: [Vec<f64>; 5] = std::array::from_fn(|_| Vec::with_capacity(o.ticks));
    let mut contact_ticks = 0usize;
    // Ticks whose physics faulted (non-finite, or a runaway clamped by the
    // output saturation); the model is reset after each, as the runtime's
    // safety stage does.
    let mut fault_ticks = 0usize;
    let mut max_force: f64 = 0.0;
    let passes_before = sim.scene().cnn().plan().operator_passes();
    let t_all = Instant::now();
    for k in 0..o.ticks {
        let t_path = end * (k as f64 + 0.5) / o.ticks as f64;
        let (pos, vel) = setup.path.sample(t_path);
        let input = DeviceInput {
            position_m: pos,
            velocity_m_s: vel,
            buttons: 0,
        };
        let (t, c) = (Instant::now(), process_cpu_s());
        let out = sim.tick(&input, dt);
        times.push(t.elapsed().as_secs_f64() * 1e6);
        cpu.push((process_cpu_s() - c) * 1e6);
        if let Some(st) = sim.stage_times() {
            for (v, s) in stage_times.iter_mut().zip(Stage::ALL) {
                v.push(st.get(s) as f64 / 1e3);
            }
        }
        contact_ticks += usize::from(out.contact);
        if out.fault {
            fault_ticks += 1;
            sim.reset();
        }
        let f = out.force_n;
        max_force = max_force.max((f[0] * f[0] + f[1] * f[1] + f[2] * f[2]).sqrt());
        if t_all.elapsed().as_secs_f64() > 60.0 && k >= 10 {
            progress(&format!("liver: stopped after {} ticks (60 s)", k + 1));
            break;
        }
    }
    let passes_per_tick = (sim.scene().cnn().plan().operator_passes() - passes_before) as f64
        / times.len().max(1) as f64;
    let multiply_adds_per_pass = sim.scene().cnn().plan().multiply_adds();
    let run_lengths = run_length_shares(sim.scene().cnn().plan());
    Ok(PressTicks {
        times,
        cpu,
        stage_times,
        contact_ticks,
        fault_ticks,
        max_force,
        passes_per_tick,
        multiply_adds_per_pass,
        run_lengths,
        fast,
        spacing_m: sim.scene().cnn().grid().spacing_m(),
    })
}

/// Each stage's percentiles (us) over the ticks, by stage name.
fn stage_percentiles(stage_times: &mut [Vec<f64>; 5]) -> serde_json::Map<String, Value> {
    let mut stages_us = serde_json::Map::new();
    for (v, s) in stage_times.iter_mut().zip(Stage::ALL) {
        v.sort_by(f64::total_cmp);
        stages_us.insert(
            s.name().into(),
            json!({
                "p50": quantile(v, 0.5),
                "p99": quantile(v, 0.99),
                "max": v.last().copied(),
                "mean": v.iter().sum::<f64>() / v.len().max(1) as f64,
            }),
        );
    }
    stages_us
}

// ----- scaling --------------------------------------------------------

/// One row of the scaling table.
#[derive(Debug, Clone, Serialize)]
pub struct ScalingRow {
    /// `fast` or `reference` kernels.
    pub kernel: String,
    /// Threads.
    pub threads: usize,
    /// Cells of the model.
    pub nodes: usize,
    /// Padded lattice nodes (what the per-node arrays span).
    pub lattice_nodes: usize,
    /// Phantom spacing (m).
    pub spacing_m: f64,
    /// Median time of one tick's physics (ms).
    pub tick_ms: f64,
    /// `tick_ms` per node (ns).
    pub ns_per_node: f64,
    /// Median CPU time of the process over one tick (ms, all threads):
    /// below `threads * tick_ms` when other processes took the cores.
    pub cpu_ms: f64,
    /// Timed ticks.
    pub repeats: usize,
}

/// The largest model the reference kernels are timed on in the scaling
/// case (they take seconds per tick beyond).
const SCALING_REFERENCE_MAX: usize = 100_000;

fn scaling_case(max_nodes: usize, budget: usize, quick: bool) -> Result<Vec<ScalingRow>> {
    let mut targets: Vec<usize> = [
        1_000, 3_000, 10_000, 30_000, 100_000, 300_000, 1_000_000, 3_000_000, 10_000_000,
    ]
    .into_iter()
    .filter(|&n| n <= max_nodes)
    .collect();
    if targets.last() != Some(&max_nodes) && !targets.is_empty() && max_nodes > targets[0] {
        targets.push(max_nodes);
    }
    let opts = SolveOptions {
        tolerance: 0.0,
        max_iterations: budget,
        method: Method::Cg,
    };
    let pool = Arc::new(Pool::new(2).context("worker pool")?);
    let mut rows = Vec::new();
    for n in targets {
        let h = phantom_spacing_for(n)?;
        let mut cnn = phantom_network::<f32>(h)?;
        apply_step_load(&mut cnn)?;
        let nodes = cnn.cell_count();
        let dt = 1e-3;
        let mut variants = vec![("fast", 1usize), ("fast", 2)];
        if quick || nodes <= SCALING_REFERENCE_MAX {
            variants.push(("reference", 1));
        }
        for (kernel, threads) in variants {
            cnn.set_fast(kernel == "fast");
            cnn.set_executor(if threads == 1 {
                ExecHandle::serial()
            } else {
                ExecHandle(pool.clone())
            });
            cnn.reset();
            // One untimed step, then the median of timed steps (fewer on
            // large models, at least 3).
            cnn.step(dt, &opts);
            let repeats = if quick {
                2
            } else {
                (2_000_000 / nodes).clamp(3, 50)
            };
            let mut times = Vec::with_capacity(repeats);
            let mut cpu = Vec::with_capacity(repeats);
            for _ in 0..repeats {
                let (t, c) = (Instant::now(), process_cpu_s());
                let r = cnn.step(dt, &opts);
                times.push(t.elapsed().as_secs_f64());
                cpu.push(process_cpu_s() - c);
                std::hint::black_box(r);
            }
            let med = median(&mut times);
            let cpu_med = median(&mut cpu);
            progress(&format!(
                "scaling: {nodes} nodes (h = {:.2} mm), {kernel} kernels, {threads} thread(s): {:.2} ms per tick, {:.0} ns per node",
                h * 1e3,
                med * 1e3,
                med * 1e9 / nodes as f64
            ));
            rows.push(ScalingRow {
                kernel: kernel.into(),
                threads,
                nodes,
                lattice_nodes: cnn.lattice().len(),
                spacing_m: h,
                tick_ms: med * 1e3,
                ns_per_node: med * 1e9 / nodes as f64,
                cpu_ms: cpu_med * 1e3,
                repeats,
            });
        }
    }
    Ok(rows)
}

/// The scaling plot's axes: nodes and tick time (ms), with room around
/// the data on the log scales.
fn scaling_ranges(rows: &[ScalingRow]) -> ((f64, f64), (f64, f64)) {
    let xs = rows.iter().map(|r| r.nodes as f64);
    let x = (
        xs.clone().fold(f64::INFINITY, f64::min) / 1.5,
        xs.fold(0.0, f64::max) * 1.5,
    );
    let ys = rows.iter().map(|r| r.tick_ms);
    let y = (
        ys.clone().fold(f64::INFINITY, f64::min).min(1.0) / 2.0,
        ys.fold(0.0, f64::max).max(1.0) * 2.0,
    );
    (x, y)
}

fn plot_scaling(path: &Path, rows: &[ScalingRow], budget: usize) -> Result<()> {
    use plotters::prelude::*;
    if rows.is_empty() {
        bail!("--plot: the scaling case measured no model");
    }
    let _ = plotters::style::register_font(
        "sans-serif",
        FontStyle::Normal,
        epaint_default_fonts::UBUNTU_LIGHT,
    );
    if let Some(dir) = path.parent()
        && !dir.as_os_str().is_empty()
    {
        std::fs::create_dir_all(dir)
            .with_context(|| format!("cannot create folder {}", dir.display()))?;
    }
    let ((x0, x1), (y0, y1)) = scaling_ranges(rows);
    let e = |x: &dyn std::fmt::Display| anyhow::anyhow!("plotting failed: {x}");
    {
        let root = BitMapBackend::new(path, (900, 600)).into_drawing_area();
        root.fill(&WHITE).map_err(|x| e(&x))?;
        let title = format!(
            "One tick's physics against model size (dynamic step, {budget} CG iterations, f32)"
        );
        let mut chart = ChartBuilder::on(&root)
            .caption(title, ("sans-serif", 20))
            .margin(14)
            .x_label_area_size(48)
            .y_label_area_size(80)
            .build_cartesian_2d((x0..x1).log_scale(), (y0..y1).log_scale())
            .map_err(|x| e(&x))?;
        chart
            .configure_mesh()
            .x_desc("nodes (phantom liver)")
            .y_desc("tick (ms, median)")
            .label_style(("sans-serif", 15))
            .axis_desc_style(("sans-serif", 17))
            .x_label_formatter(&|v| format!("{v:.0e}"))
            .y_label_formatter(&|v| {
                if *v >= 1.0 {
                    format!("{v:.0}")
                } else {
                    format!("{v:.2}")
                }
            })
            .draw()
            .map_err(|x| e(&x))?;
        let series = [
            ("fast", 2usize, RGBColor(31, 119, 180)),
            ("fast", 1, RGBColor(44, 160, 44)),
            ("reference", 1, RGBColor(255, 127, 14)),
        ];
        for (kernel, threads, color) in series {
            let pts: Vec<(f64, f64)> = rows
                .iter()
                .filter(|r| r.kernel == kernel && r.threads == threads)
                .map(|r| (r.nodes as f64, r.tick_ms))
                .collect();
            if pts.is_empty() {
                continue;
            }
            let label = format!(
                "{kernel} kernels, {threads} thread{}",
                if threads == 1 { "" } else { "s" }
            );
            chart
                .draw_series(LineSeries::new(pts.iter().copied(), color.stroke_width(2)))
                .map_err(|x| e(&x))?
                .label(label)
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 20, y)], color.stroke_width(3))
                });
            chart
                .draw_series(pts.iter().map(|&p| Circle::new(p, 4, color.filled())))
                .map_err(|x| e(&x))?;
            if kernel == "fast" && threads == 2 {
                // Linear reference through the largest model: cost = c * nodes.
                let &(xl, yl) = pts.last().expect("non-empty");
                let c = yl / xl;
                let grey = RGBColor(127, 127, 127);
                chart
                    .draw_series(DashedLineSeries::new(
                        [(x0, c * x0), (x1, c * x1)],
                        8,
                        6,
                        grey.stroke_width(2),
                    ))
                    .map_err(|x| e(&x))?
                    .label("linear in nodes (through the largest, 2 threads)")
                    .legend(move |(x, y)| {
                        PathElement::new(vec![(x, y), (x + 20, y)], grey.stroke_width(3))
                    });
            }
        }
        let red = RGBColor(214, 39, 40);
        chart
            .draw_series(LineSeries::new([(x0, 1.0), (x1, 1.0)], red.stroke_width(1)))
            .map_err(|x| e(&x))?
            .label("the 1 kHz tick (1 ms)")
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], red.stroke_width(3)));
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .label_font(("sans-serif", 15))
            .position(SeriesLabelPosition::UpperLeft)
            .draw()
            .map_err(|x| e(&x))?;
        root.present().map_err(|x| e(&x))?;
    }
    Ok(())
}

// ----- memory ---------------------------------------------------------

fn memory_case(nodes: usize) -> Result<Value> {
    let exe = std::env::current_exe().context("cannot find the hapticell executable")?;
    let out = Command::new(&exe)
        .args([
            "bench",
            "--memory-child",
            "--memory-nodes",
            &nodes.to_string(),
        ])
        .output()
        .with_context(|| format!("cannot run {}", exe.display()))?;
    if !out.status.success() {
        bail!(
            "the memory child failed: {}",
            String::from_utf8_lossy(&out.stderr).trim()
        );
    }
    let v: Value = serde_json::from_slice(&out.stdout).context("the memory child's report")?;
    progress(&format!(
        "memory: {} nodes, peak resident {:.1} MB",
        v["nodes"],
        v["vm_hwm_mb"].as_f64().unwrap_or(f64::NAN)
    ));
    Ok(v)
}

/// The memory child: builds the phantom of about `nodes` nodes in f32,
/// steps it, prints `{"nodes", "vm_hwm_mb", "phases": [...]}`.
fn memory_child(nodes: usize) -> Result<()> {
    let mut phases = Vec::new();
    let mut mark = |name: &str| {
        phases.push(json!({
            "phase": name,
            "vm_hwm_mb": vm_hwm_mb(),
            "vm_rss_mb": status_mb("VmRSS:"),
        }));
    };
    mark("start");
    let h = phantom_spacing_for(nodes)?;
    mark("calibrated");
    let model = hapticell_mesh::phantom::try_liver(h)
        .map_err(|e| anyhow::anyhow!("liver phantom at spacing {h} m: {e}"))?;
    mark("voxelized");
    let grid = model
        .to_grid(vec![Material::liver()])
        .context("liver phantom grid")?;
    drop(model);
    mark("grid");
    let mut cnn = Cnn::<f32>::new(grid, CnnParams::default()).context("liver network")?;
    mark("network");
    let z_min = cnn
        .cells()
        .map(|n| cnn.position(n)[2])
        .fold(f64::INFINITY, f64::min);
    let base: Vec<NodeId> = cnn
        .cells()
        .filter(|&n| cnn.position(n)[2] <= z_min + 0.5 * h)
        .collect();
    for n in base {
        cnn.fix(n, Components::ALL, [0.0; 3]);
    }
    apply_step_load(&mut cnn)?;
    let opts = SolveOptions {
        tolerance: 0.0,
        max_iterations: 5,
        method: Method::Cg,
    };
    for _ in 0..3 {
        cnn.step(1e-3, &opts);
    }
    mark("stepped");
    let lattice = cnn.lattice().len();
    let v = json!({
        "model": "built-in phantom, f32",
        "nodes": cnn.cell_count(),
        "lattice_nodes": lattice,
        "spacing_m": h,
        "templates": cnn.templates().keys.len(),
        "vm_hwm_mb": vm_hwm_mb(),
        "bytes_per_node": vm_hwm_mb().map(|m| m * 1024.0 * 1024.0 / cnn.cell_count() as f64),
        "target_mb": 250.0,
        "phases": phases,
    });
    println!("{v}");
    Ok(())
}

// ----- table ----------------------------------------------------------

fn f(v: &Value) -> f64 {
    v.as_f64().unwrap_or(f64::NAN)
}

/// A JSON value as plain text (strings without quotes), for padding.
fn t(v: &Value) -> String {
    match v {
        Value::String(s) => s.clone(),
        Value::Null => "-".into(),
        v => v.to_string(),
    }
}

fn table(v: &Value) -> String {
    let mut s = String::new();
    table_machine(&mut s, v);
    table_sweep(&mut s, v);
    table_liver(&mut s, v);
    table_liver_residual(&mut s, v);
    table_scaling(&mut s, v);
    table_memory(&mut s, v);
    s
}

/// The machine line and the multiply-add peak.
fn table_machine(s: &mut String, v: &Value) {
    use std::fmt::Write as _;
    let m = &v["machine"];
    let _ = writeln!(
        s,
        "machine: {} cpus, {}, load average {}",
        m["cpus"],
        m["cpu_model"].as_str().unwrap_or("unknown cpu"),
        m["load_average"]
    );
    if v["quick"].as_bool() == Some(true) {
        let _ = writeln!(s, "(--quick: small cases, the numbers mean nothing)");
    }
    let pk = &v["fma_peak"];
    if pk.is_object() {
        let _ = writeln!(
            s,
            "multiply-add peak ({}, registers only): {:.1} G/s on 1 thread, {:.1} G/s on 2",
            t(&pk["simd"]),
            f(&pk["multiply_adds_per_s_1_thread"]) / 1e9,
            f(&pk["multiply_adds_per_s_2_threads"]) / 1e9
        );
    }
}

/// The sweep case's rows.
fn table_sweep(s: &mut String, v: &Value) {
    use std::fmt::Write as _;
    if let Some(rows) = v["sweep"].as_array() {
        let _ = writeln!(s, "\nsweep (hex templates, f32, median of repeated sweeps)");
        let _ = writeln!(
            s,
            "  {:<10} {:<9} {:>8} {:>7} {:>16} {:>10} {:>8} {:>12} {:>7}",
            "kernel",
            "simd",
            "nodes",
            "threads",
            "M node-sweeps/s",
            "median ms",
            "cpu ms",
            "diff to ref",
            "% peak"
        );
        for r in rows {
            let _ = writeln!(
                s,
                "  {:<10} {:<9} {:>8} {:>7} {:>16.1} {:>10.3} {:>8.3} {:>12.1e} {:>7.1}",
                t(&r["kernel"]),
                t(&r["simd"]),
                t(&r["nodes"]),
                t(&r["threads"]),
                f(&r["node_sweeps_per_s"]) / 1e6,
                f(&r["median_ms"]),
                f(&r["cpu_ms"]),
                f(&r["max_diff_to_reference_m"]),
                100.0 * f(&r["fraction_of_fma_peak"])
            );
        }
    }
}

/// The liver case: its tick compute, stages and operator bound.
fn table_liver(s: &mut String, v: &Value) {
    use std::fmt::Write as _;
    let l = &v["liver"];
    if !l.is_object() {
        return;
    }
    let c = &l["compute_us"];
    let _ = writeln!(
        s,
        "\nliver: {} nodes ({}), {}, {}, {} thread(s), {} iterations per tick",
        l["nodes"],
        t(&l["source"]),
        t(&l["precision"]),
        t(&l["solver"]),
        l["threads"],
        l["iterations_per_tick"]
    );
    let _ = writeln!(
        s,
        "  tick compute us: p50 {:.0}  p99 {:.0}  max {:.0}  (over {} ticks, {} in contact, {} faulted)",
        f(&c["p50"]),
        f(&c["p99"]),
        f(&c["max"]),
        l["ticks"],
        l["contact_ticks"],
        l["fault_ticks"]
    );
    let cc = &l["compute_cpu_us"];
    let _ = writeln!(
        s,
        "  tick cpu us:     p50 {:.0}  p99 {:.0}  max {:.0}",
        f(&cc["p50"]),
        f(&cc["p99"]),
        f(&cc["max"])
    );
    if let (Some(passes), Some(bound)) = (
        l["operator_passes_per_tick"].as_f64(),
        l["operator_bound_us"].as_f64(),
    ) {
        let _ = writeln!(
            s,
            "  operator: {passes:.2} passes per tick of {:.1} M multiply-adds; at the machine's peak at least {bound:.0} us ({:.0}% of the step's p50)",
            f(&l["multiply_adds_per_pass"]) / 1e6,
            100.0 * f(&l["operator_bound_fraction_of_step_p50"])
        );
    }
    let runs = &l["cells_by_run_length"];
    if runs.is_object() {
        let _ = write!(s, "  cells by run length:");
        for k in ["1", "2-3", "4-7", "8-15", "16-31", "32+"] {
            let _ = write!(s, "  {k}: {:.1}%", 100.0 * f(&runs[k]));
        }
        let _ = writeln!(s);
    }
    let st = &l["stages_us"];
    if st.is_object() {
        let _ = write!(s, "  tick stages us (p50 / p99):");
        for stage in hapticell_core::haptics::timing::Stage::ALL {
            let p = &st[stage.name()];
            let _ = write!(
                s,
                "  {} {:.1} / {:.1}",
                stage.name(),
                f(&p["p50"]),
                f(&p["p99"])
            );
        }
        let _ = writeln!(s);
    }
}

/// The liver case's residual ticks and multigrid tick times.
fn table_liver_residual(s: &mut String, v: &Value) {
    use std::fmt::Write as _;
    let l = &v["liver"];
    if !l.is_object() {
        return;
    }
    let ticks = |k: &Value| match k.as_u64() {
        Some(t) => t.to_string(),
        None => format!("not within {} ticks", l["residual_tick_limit"]),
    };
    let mg = &l["multigrid"];
    let _ = writeln!(
        s,
        "  residual ticks (static relative residual < 1e-3 after a step load): multigrid {}, cg ({} iterations per tick) {}",
        ticks(&l["residual_ticks"]),
        l["iterations_per_tick"],
        ticks(&l["residual_ticks_cg"])
    );
    let _ = writeln!(
        s,
        "  multigrid tick us (1 thread): p50 {:.0}  p99 {:.0}  max {:.0}  ({:.1} sweep equivalents per tick)",
        f(&mg["tick_us"]["p50"]),
        f(&mg["tick_us"]["p99"]),
        f(&mg["tick_us"]["max"]),
        f(&mg["work_per_tick_sweeps"])
    );
    let t = &mg["tick_us_threads"];
    if !t.is_null() {
        let _ = writeln!(
            s,
            "  multigrid tick us ({} threads): p50 {:.0}  p99 {:.0}  max {:.0}",
            t["threads"],
            f(&t["p50"]),
            f(&t["p99"]),
            f(&t["max"])
        );
    }
}

/// The scaling case's rows.
fn table_scaling(s: &mut String, v: &Value) {
    use std::fmt::Write as _;
    if let Some(rows) = v["scaling"].as_array() {
        let _ = writeln!(
            s,
            "\nscaling (one tick's physics: a dynamic step with the loop's CG budget, f32, median)"
        );
        let _ = writeln!(
            s,
            "  {:<10} {:>7} {:>9} {:>10} {:>12} {:>12} {:>10}",
            "kernel", "threads", "nodes", "h (mm)", "tick ms", "ns per node", "cpu ms"
        );
        for r in rows {
            let _ = writeln!(
                s,
                "  {:<10} {:>7} {:>9} {:>10.2} {:>12.2} {:>12.0} {:>10.2}",
                t(&r["kernel"]),
                t(&r["threads"]),
                t(&r["nodes"]),
                f(&r["spacing_m"]) * 1e3,
                f(&r["tick_ms"]),
                f(&r["ns_per_node"]),
                f(&r["cpu_ms"])
            );
        }
    }
}

/// The memory case's peaks.
fn table_memory(s: &mut String, v: &Value) {
    use std::fmt::Write as _;
    let mem = &v["memory"];
    if mem.is_object() {
        let _ = writeln!(
            s,
            "\nmemory: {} nodes ({}): peak resident {:.1} MB",
            mem["nodes"],
            mem["model"].as_str().unwrap_or(""),
            f(&mem["vm_hwm_mb"])
        );
        if let Some(ph) = mem["phases"].as_array() {
            for p in ph {
                let _ = writeln!(
                    s,
                    "  after {:<11} peak {:7.1} MB, resident {:7.1} MB",
                    p["phase"].as_str().unwrap_or(""),
                    f(&p["vm_hwm_mb"]),
                    f(&p["vm_rss_mb"])
                );
            }
        }
    }
}
