//! `hapticell run SCENARIO.toml [--device scripted:FILE | udp:ADDR] [--rate HZ]
//! [--duration S] [--out DIR]`: the real-time haptic loop without a window.
//!
//! The scenario's network and tool become a haptic scene stepped by the
//! runtime's haptic thread (`hapticell_rt`); `stats.json` (with the
//! per-stage percentiles of the tick, `stages_us`) and `force.csv` go to
//! the output folder, and the summary prints each stage's p50/p99/max.
//! See `docs/runtime.md`.

use std::io::IsTerminal;
use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use anyhow::{Context, Result, bail};
use clap::Args;
use hapticell_core::haptics::{self, HapticScene, REALTIME_PHYSICS_SOLVE, SceneConfig, Stage};
use hapticell_core::{Cnn, Real};
use hapticell_rt::clock::{PinPolicy, RtPolicy};
use hapticell_rt::device::{Device, ScriptedDevice, Trajectory, UdpConfig, UdpDevice};
use hapticell_rt::record::{self, Recording};
use hapticell_rt::runtime::{self, RunConfig, RunReport};
use hapticell_rt::scene::SceneSim;
use hapticell_rt::two_loop::{TwoLoopConfig, TwoLoopSim};
use hapticell_rt::{SafetyConfig, Simulation, protocol};
use serde_json::{Value, json};

use crate::scenario::Scenario;
use crate::scenario::build::Model;

/// Options of `hapticell run`.
#[derive(Debug, Args)]
#[command(
    long_about = "The real-time haptic loop without a window: the scenario's tissue and tool, \
stepped by a haptic thread at a fixed rate on absolute deadlines. The device is the scenario's \
[tool] path unless --device says otherwise: `scripted:FILE` (a CSV of t,x,y,z keyframes, linear \
in between) or `udp:ADDR` (a device bridge speaking the hapticell device protocol, see \
docs/device-protocol.md; `udp` alone binds 127.0.0.1:47800). Writes stats.json (rate, period and \
compute percentiles, the percentiles of each stage of the tick: read, collide, step, react, \
render; overruns by cause, watchdog events) and force.csv (t,x,y,z,fx,fy,fz,contact) to the \
output folder. Ctrl-C stops the run cleanly.",
    after_help = "Exit status: 0 on success; 1 with a one-line reason on bad input or a failure; 2 with one line for a usage error (an unknown option, a missing argument)."
)]
pub struct RunArgs {
    /// The scenario file (TOML, SI units).
    pub scenario: PathBuf,

    /// The device: `scripted:FILE` or `udp:ADDR` (default: the scenario's `[tool]` path).
    #[arg(long, value_name = "SPEC")]
    pub device: Option<String>,

    /// Tick rate (Hz), 100 to 10000.
    #[arg(
        long,
        default_value_t = 1000.0,
        value_name = "HZ",
        allow_negative_numbers = true
    )]
    pub rate: f64,

    /// Run time (s). Default: to the end of a scripted path; until Ctrl-C for udp.
    #[arg(long, value_name = "S", allow_negative_numbers = true)]
    pub duration: Option<f64>,

    /// Output folder (default `hapticell-out/<scenario name>-run`). Refused if
    /// it exists and is not empty, unless --force.
    #[arg(long, short, value_name = "DIR")]
    pub out: Option<PathBuf>,

    /// Write into a non-empty output folder (replacing files of the same names).
    #[arg(long)]
    pub force: bool,

    /// Also record every tick's device input to `DIR/session.hcrec`, for replay.
    #[arg(long)]
    pub record: bool,

    /// Instead of running in real time, replay this recording through the
    /// scenario as fast as possible (at the recorded rate; --rate is
    /// ignored) and write force.csv.
    #[arg(long, value_name = "FILE", conflicts_with_all = ["device", "record"])]
    pub replay: Option<PathBuf>,

    /// Relaxation iterations per physics step at most (default: the
    /// scenario's `max_iterations`, capped at 4 multigrid-preconditioned CG
    /// iterations with two loops, at 25 CG iterations per tick with
    /// --single-rate). At least 2: one iteration per tick lets a fine model
    /// run away (`hapticell_core::haptics::MIN_TICK_ITERATIONS`).
    #[arg(long, value_name = "N")]
    pub iterations: Option<usize>,

    /// Scene position of the device origin for a udp device (m), as X,Y,Z
    /// (default: the first point of the scenario's tool path, or just above
    /// the top centre of the model).
    #[arg(long, value_name = "X,Y,Z", allow_hyphen_values = true)]
    pub offset: Option<String>,

    /// Spin this long before each deadline instead of sleeping (us).
    #[arg(long, default_value_t = 150.0, value_name = "US")]
    pub spin_us: f64,

    /// Threads of the network's step: with two loops the physics thread
    /// and N-1 persistent workers; with --single-rate the haptic thread and
    /// N-1 workers (1 to 64; default 1).
    #[arg(long, default_value_t = 1, value_name = "N")]
    pub threads: usize,

    /// Step the whole network inside every haptic tick, as before the two
    /// loops: the loop's rate is then the physics' rate (a large model
    /// cannot keep 1 kHz). Default: two loops, a physics thread at its own
    /// rate and the haptic tick rendering its contact model.
    #[arg(long)]
    pub single_rate: bool,

    /// Two loops: no new contact model from the physics thread for this
    /// long (s) ramps the force to zero, as a silent device does.
    #[arg(
        long,
        default_value_t = 0.1,
        value_name = "S",
        allow_negative_numbers = true
    )]
    pub physics_timeout: f64,

    /// Two loops: the physics thread's time step and period at the start
    /// and at least (s); it grows when a step takes longer (up to 0.02 s).
    #[arg(
        long,
        default_value_t = 0.01,
        value_name = "S",
        allow_negative_numbers = true
    )]
    pub physics_period: f64,

    /// Working precision of the network: `f32` (default; the fast SIMD
    /// kernels) or `f64` (the reference kernels).
    #[arg(long, default_value = "f32", value_name = "P")]
    pub precision: String,

    /// Do not ask for real-time priority (SCHED_FIFO) or lock memory.
    #[arg(long)]
    pub no_rt: bool,

    /// Pin the haptic thread: `auto` (only with 4+ cores), `off`, or a core number.
    #[arg(long, default_value = "auto", value_name = "CORE")]
    pub pin: String,

    /// No live status line, no summary.
    #[arg(long, short)]
    pub quiet: bool,
}

/// What a scenario gives the runtime.
pub struct Prepared {
    /// The simulation.
    pub sim: Box<dyn Simulation>,
    /// The scripted path of the scenario's tool, if any.
    pub path: Option<Trajectory>,
    /// Device limits.
    pub spec: hapticell_rt::device::DeviceSpec,
    /// A default scene offset for device frames centred on zero (m).
    pub offset_m: [f64; 3],
    /// Short name.
    pub label: String,
}

/// How the network is stepped against the haptic tick.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Loops {
    /// Inside every tick, on `threads` threads (the haptic thread's pool).
    SingleRate {
        /// Threads of the tick's solve.
        threads: usize,
    },
    /// On a physics thread of its own (`hapticell_rt::two_loop`).
    Two {
        /// The physics thread's settings.
        config: TwoLoopConfig,
        /// The haptic tick's period (s).
        tick_s: f64,
    },
}

impl Loops {
    /// Relaxation iterations per step: a single-rate tick gets the
    /// scenario's budget capped at 25 (it must fit the tick), a physics
    /// step the scenario's budget capped at
    /// [`REALTIME_PHYSICS_SOLVE`]'s (so that a step of a large model stays
    /// near its period; warm-started from the last step).
    pub fn iterations(&self, scenario_max: usize) -> usize {
        match self {
            Loops::SingleRate { .. } => scenario_max.min(25),
            Loops::Two { .. } => scenario_max.min(REALTIME_PHYSICS_SOLVE.max_iterations),
        }
    }
}

/// A scene from a network: tool of `radius_m`, device preset `device`,
/// at most `iterations` relaxation iterations per step, stepped as
/// `loops` says.
pub fn make_scene_on<T: Real>(
    cnn: Cnn<T>,
    radius_m: f64,
    device: &str,
    iterations: usize,
    offset_m: [f64; 3],
    label: &str,
    loops: Loops,
) -> Result<(Box<dyn Simulation>, hapticell_rt::device::DeviceSpec)> {
    let mut cfg = SceneConfig::new(radius_m);
    cfg.device = haptics::DeviceSpec::preset(device).unwrap_or_else(haptics::DeviceSpec::falcon);
    if let Loops::Two { .. } = loops {
        cfg.solve = REALTIME_PHYSICS_SOLVE;
    }
    cfg.solve.max_iterations = iterations.max(1);
    cfg.pipeline.scene_offset_m = offset_m;
    let spec = cfg.device;
    let scene = HapticScene::new(cnn, cfg).context("cannot set up the haptic scene")?;
    let sim: Box<dyn Simulation> = match loops {
        Loops::SingleRate { threads } => Box::new(
            SceneSim::with_threads(scene, label, threads).map_err(|e| anyhow::anyhow!("{e}"))?,
        ),
        Loops::Two { config, tick_s } => Box::new(
            TwoLoopSim::start(scene, label, config, tick_s).map_err(|e| anyhow::anyhow!("{e}"))?,
        ),
    };
    Ok((sim, spec))
}

fn parse_vec3(s: &str) -> Result<[f64; 3]> {
    let v: Vec<f64> = s
        .split(',')
        .map(|x| x.trim().parse::<f64>())
        .collect::<Result<_, _>>()
        .with_context(|| format!("--offset {s:?}: expected X,Y,Z in metres"))?;
    if v.len() != 3 || !v.iter().all(|x| x.is_finite()) {
        bail!("--offset {s:?}: expected three finite numbers X,Y,Z in metres");
    }
    Ok([v[0], v[1], v[2]])
}

fn prepare(args: &RunArgs, udp: bool) -> Result<Prepared> {
    let sc = Scenario::load(&args.scenario).map_err(|e| anyhow::anyhow!("{e}"))?;
    let model = Model::build(&sc).map_err(|e| anyhow::anyhow!("{e}"))?;
    let cnn = model.cnn;
    let (radius, device, path) = match &sc.tool {
        Some(t) => (
            t.item.radius_m,
            t.item.device.clone(),
            Some(Trajectory::from_keyframes(&t.item.path).context("the scenario's tool path")?),
        ),
        None => (0.01, "falcon".to_string(), None),
    };
    let h = cnn.grid().spacing_m();
    let offset_m = match (&args.offset, &path) {
        (Some(s), _) => parse_vec3(s)?,
        (None, Some(p)) => p.sample(0.0).0,
        (None, None) => top_centre(&cnn, radius + 0.5 * h),
    };
    // A recording replays bit for bit only when each tick computes its
    // force from its own inputs: --record (and replay) run single-rate.
    let loops = if args.single_rate || args.record || args.replay.is_some() {
        Loops::SingleRate {
            threads: args.threads,
        }
    } else {
        Loops::Two {
            config: TwoLoopConfig {
                threads: args.threads,
                stall_timeout_s: args.physics_timeout,
                period_s: args.physics_period,
                ..TwoLoopConfig::default()
            },
            tick_s: 1.0 / args.rate,
        }
    };
    let iterations = args
        .iterations
        .unwrap_or(loops.iterations(model.options.max_iterations));
    let label = args
        .scenario
        .file_stem()
        .map_or("scenario".into(), |s| s.to_string_lossy().into_owned());
    let offset = if udp { offset_m } else { [0.0; 3] };
    let (sim, spec) = match args.precision.as_str() {
        "f32" => make_scene_on(
            cnn.converted::<f32>().context("network")?,
            radius,
            &device,
            iterations,
            offset,
            &label,
            loops,
        )?,
        "f64" => make_scene_on(cnn, radius, &device, iterations, offset, &label, loops)?,
        p => bail!("--precision {p:?}: use f32 or f64"),
    };
    Ok(Prepared {
        sim,
        path,
        spec,
        offset_m,
        label,
    })
}

/// The point `above_m` over the centre of the model's top (m).
pub fn top_centre<T: Real>(cnn: &Cnn<T>, above_m: f64) -> [f64; 3] {
    let (mut lo, mut hi) = ([f64::INFINITY; 3], [f64::NEG_INFINITY; 3]);
    for n in cnn.cells() {
        let p = cnn.position(n);
        for a in 0..3 {
            lo[a] = lo[a].min(p[a]);
            hi[a] = hi[a].max(p[a]);
        }
    }
    [
        0.5 * (lo[0] + hi[0]),
        0.5 * (lo[1] + hi[1]),
        hi[2] + above_m,
    ]
}

/// Creates `dir` or checks it is empty (unless `force`).
pub fn prepare_out_dir(dir: &Path, force: bool) -> Result<OutLock> {
    if dir.exists() {
        if !dir.is_dir() {
            bail!("output {} exists and is not a folder", dir.display());
        }
    } else {
        std::fs::create_dir_all(dir)
            .with_context(|| format!("cannot create output folder {}", dir.display()))?;
    }
    let lock = OutLock::take(dir)?;
    let non_empty = std::fs::read_dir(dir)
        .with_context(|| format!("cannot read output folder {}", dir.display()))?
        .filter_map(|e| e.ok())
        .any(|e| e.file_name() != OutLock::NAME);
    if non_empty && !force {
        bail!(
            "output folder {} is not empty: pass --force to write into it, or choose another with --out",
            dir.display()
        );
    }
    Ok(lock)
}

/// An exclusive lock on an output folder for the length of a run: a
/// second run into the same folder is refused instead of leaving files of
/// two runs side by side. An advisory `flock` on `DIR/.hapticell.lock`,
/// released by the system if the process dies; the file is removed when
/// the lock is dropped.
#[derive(Debug)]
pub struct OutLock {
    /// Held, not read: the lock lives as long as the open file.
    _file: std::fs::File,
    path: PathBuf,
}

impl OutLock {
    /// The lock file's name in the folder.
    pub const NAME: &'static str = ".hapticell.lock";

    fn take(dir: &Path) -> Result<Self> {
        use std::os::fd::AsRawFd;
        let path = dir.join(Self::NAME);
        let file = std::fs::OpenOptions::new()
            .create(true)
            .truncate(false)
            .write(true)
            .open(&path)
            .with_context(|| format!("cannot create {}", path.display()))?;
        // SAFETY: flock on a file descriptor this process owns; no memory
        // is passed.
        let rc = unsafe { libc::flock(file.as_raw_fd(), libc::LOCK_EX | libc::LOCK_NB) };
        if rc != 0 {
            bail!(
                "another hapticell run is writing into {}: wait for it to end, or choose another folder with --out",
                dir.display()
            );
        }
        Ok(Self { _file: file, path })
    }
}

impl Drop for OutLock {
    fn drop(&mut self) {
        // The lock itself goes with `_file`, closed after this.
        let _ = std::fs::remove_file(&self.path);
    }
}

static INTERRUPTED: AtomicBool = AtomicBool::new(false);

extern "C" fn on_sigint(_: libc::c_int) {
    INTERRUPTED.store(true, Ordering::Relaxed);
}

fn install_sigint() {
    let handler: extern "C" fn(libc::c_int) = on_sigint;
    // SAFETY: the handler only stores to an atomic, which is
    // async-signal-safe; `signal` is given a valid function pointer.
    unsafe {
        libc::signal(libc::SIGINT, handler as libc::sighandler_t);
    }
}

/// How a real-time run is set up, shared with `demo`.
pub struct LiveRun {
    /// The simulation.
    pub sim: Box<dyn Simulation>,
    /// The device.
    pub device: Box<dyn Device>,
    /// Rate (Hz).
    pub rate_hz: f64,
    /// Duration (s), `None` until Ctrl-C.
    pub duration_s: Option<f64>,
    /// Output folder (prepared).
    pub out: PathBuf,
    /// Record to `out/session.hcrec`.
    pub record: bool,
    /// Device limits.
    pub spec: hapticell_rt::device::DeviceSpec,
    /// Spin before each deadline (us).
    pub spin_us: f64,
    /// Real-time priority and pinning.
    pub rt: RtPolicy,
    /// Show the status line.
    pub quiet: bool,
    /// Extra entries for stats.json.
    pub extra: Vec<(String, Value)>,
    /// What ends the run early: Ctrl-C (a SIGINT handler is installed)
    /// or a flag the caller sets (an embedding, like Python, that keeps
    /// its own handler).
    pub stop: Stop,
}

/// What ends a real-time run before its duration.
#[derive(Debug, Clone, Default)]
pub enum Stop {
    /// Ctrl-C: the run installs a SIGINT handler.
    #[default]
    CtrlC,
    /// The caller sets this flag; no handler is installed.
    Flag(Arc<AtomicBool>),
}

impl Stop {
    fn arm(&self) {
        if matches!(self, Stop::CtrlC) {
            install_sigint();
        }
    }
    fn requested(&self) -> bool {
        match self {
            Stop::CtrlC => INTERRUPTED.load(Ordering::Relaxed),
            Stop::Flag(f) => f.load(Ordering::Relaxed),
        }
    }
}

fn load_average() -> Option<f64> {
    std::fs::read_to_string("/proc/loadavg")
        .ok()?
        .split_whitespace()
        .next()?
        .parse()
        .ok()
}

/// Runs the loop, shows the status line, writes stats.json (force.csv is
/// written by the runtime) and returns the report and stats.json's value.
pub fn live(run: LiveRun) -> Result<(RunReport, Value)> {
    let cfg = RunConfig {
        rate_hz: run.rate_hz,
        duration_s: run.duration_s,
        spin_us: run.spin_us,
        safety: SafetyConfig {
            max_force_n: run.spec.max_force_n,
            ..SafetyConfig::default()
        },
        rt: run.rt,
        force_csv: Some(run.out.join("force.csv")),
        record: run.record.then(|| run.out.join("session.hcrec")),
        ..RunConfig::default()
    };
    if cfg.record.as_ref().is_some_and(|p| p.exists()) {
        std::fs::remove_file(cfg.record.as_ref().expect("some"))
            .context("cannot replace the old session.hcrec")?;
    }
    let load_start = load_average();
    run.stop.arm();
    let mut running =
        runtime::start(run.sim, run.device, cfg).map_err(|e| anyhow::anyhow!("{e}"))?;
    let ctl = running.control();
    let tty = !run.quiet && std::io::stderr().is_terminal();
    // Without a terminal (a log, a pipe): the status as a line every 10 s.
    let log = !run.quiet && !tty;
    let started = std::time::Instant::now();
    let mut last_line = Duration::ZERO;
    while !running.is_finished() {
        std::thread::sleep(Duration::from_millis(100));
        if run.stop.requested() {
            ctl.stop();
        }
        if log && started.elapsed() >= last_line + Duration::from_secs(10) {
            last_line = started.elapsed();
            let s = running.tool();
            let f = s.force_n;
            eprintln!(
                "progress: t {:.1} s, {} ticks, |f| {:.3} N, overruns {}",
                s.t_s,
                s.ticks,
                (f[0] * f[0] + f[1] * f[1] + f[2] * f[2]).sqrt(),
                s.overruns
            );
        }
        if tty {
            let s = running.tool();
            let f = s.force_n;
            let fm = (f[0] * f[0] + f[1] * f[1] + f[2] * f[2]).sqrt();
            let state = if s.status & protocol::STATUS_TRIPPED != 0 {
                "TRIPPED"
            } else if s.status & protocol::STATUS_SILENT != 0 {
                "silent"
            } else if s.contact {
                "contact"
            } else {
                "free"
            };
            eprint!(
                "\r t {:7.2} s  ticks {:8}  |f| {:6.3} N  {:7}  gain {:4.2}  tick {:7.1} us  overruns {:5}   ",
                s.t_s, s.ticks, fm, state, s.gain, s.compute_us, s.overruns
            );
        }
    }
    if tty {
        eprintln!();
    }
    let (report, mut sim) = running.join().map_err(|e| anyhow::anyhow!("{e}"))?;
    let model_age = sim.model_age_ticks();
    let physics = sim.physics_report();
    let mut v = serde_json::to_value(&report).context("cannot encode stats")?;
    if let Value::Object(m) = &mut v {
        m.insert(
            "loops".into(),
            json!(if physics.is_some() {
                "two"
            } else {
                "single-rate"
            }),
        );
        if let Some(p) = &physics {
            m.insert(
                "physics".into(),
                json!({
                    "rate_hz": p.rate_hz,
                    "steps": p.steps,
                    "step_us": p.step_us,
                    "unconverged_steps": p.unconverged_steps,
                    "late_steps": p.late_steps,
                    "period_s": p.period_s,
                    "threads": p.threads,
                    "model_age_ticks": model_age,
                }),
            );
        }
        m.insert(
            "machine".into(),
            json!({
                "cpus": std::thread::available_parallelism().map_or(0, |n| n.get()),
                "load_average_1m_start": load_start,
                "load_average_1m_end": load_average(),
            }),
        );
        for (k, x) in run.extra {
            m.insert(k, x);
        }
    }
    // The pictures of what the hand felt, from force.csv; a run whose
    // plots fail still has its numbers.
    let events: Vec<(f64, &str)> = report
        .watchdog
        .events
        .iter()
        .map(|e| (e.t_s, e.kind.name()))
        .collect();
    let label = ["label", "scenario"]
        .iter()
        .find_map(|k| v[*k].as_str())
        .unwrap_or(if v["demo"].is_null() { "run" } else { "demo" })
        .to_string();
    match crate::output::history::run_plots(
        &run.out.join("force.csv"),
        report.ticks,
        &events,
        &label,
    ) {
        Ok(files) => {
            if let Value::Object(m) = &mut v {
                m.insert("plots".into(), json!(files));
            }
        }
        Err(e) => eprintln!("warning: no plots: {}", crate::one_line(&format!("{e:#}"))),
    }
    runtime::write_json_atomic(&run.out.join("stats.json"), &v)
        .map_err(|e| anyhow::anyhow!("{e}"))?;
    if !run.quiet {
        print_summary(&report, &run.out);
        if let (Some(p), Some(a)) = (&physics, &model_age) {
            println!(
                "physics thread: {} steps at {:.1} Hz on {} thread(s), period {:.1}-{:.1} ms ({} late steps, {} changes), step p50 {:.0} us p99 {:.0} us; contact model age p50 {:.0} p99 {:.0} max {:.0} ticks",
                p.steps,
                p.rate_hz,
                p.threads,
                p.period_s.start * 1e3,
                p.period_s.max * 1e3,
                p.late_steps,
                p.period_s.changes,
                p.step_us.p50,
                p.step_us.p99,
                a.p50,
                a.p99,
                a.max
            );
        }
    }
    Ok((report, v))
}

/// Prints the stats in a few lines.
pub fn print_summary(r: &RunReport, out: &Path) {
    println!(
        "{} ticks at {:.3} Hz (target {} Hz) on {} nodes, device {}",
        r.ticks, r.achieved_hz, r.rate_hz, r.nodes, r.device
    );
    println!(
        "period  us: p50 {:8.1}  p99 {:8.1}  max {:8.1}",
        r.period_us.p50, r.period_us.p99, r.period_us.max
    );
    println!(
        "compute us: p50 {:8.1}  p99 {:8.1}  max {:8.1}",
        r.compute_us.p50, r.compute_us.p99, r.compute_us.max
    );
    if let Some(st) = &r.stages_us {
        for stage in Stage::ALL {
            let p = st.get(stage);
            println!(
                "  {:<7} us: p50 {:8.1}  p99 {:8.1}  max {:8.1}",
                stage.name(),
                p.p50,
                p.p99,
                p.max
            );
        }
    }
    println!(
        "overruns: {} ({} compute, {} scheduler stalls); late starts {}; skipped slots {}",
        r.overruns,
        r.overrun_causes.compute,
        r.overrun_causes.scheduler,
        r.late_starts,
        r.skipped_slots
    );
    println!(
        "max force {:.3} N; scheduler {}{}",
        r.max_force_n,
        r.realtime.scheduler,
        r.realtime
            .pinned_core
            .map_or(String::new(), |c| format!(", pinned to core {c}"))
    );
    for note in &r.realtime.notes {
        println!("note: {note}");
    }
    if let Some(why) = &r.watchdog.reason_at_end {
        println!("force off at the end: {why}");
    }
    for e in r.watchdog.events.iter().take(10) {
        println!("watchdog at t = {:.3} s: {}", e.t_s, e.kind.describe());
    }
    if let Some(h) = too_slow_hint(r) {
        println!("hint: {h}");
    }
    println!("wrote {}", out.display());
}

/// What to change when the tick's compute does not fit the period: most
/// ticks overran for compute, so the rate the model can hold and the knobs
/// that lower the work are named.
fn too_slow_hint(r: &RunReport) -> Option<String> {
    let compute = r.overrun_causes.compute;
    let p99_ok = r.compute_us.p99.is_finite() && r.compute_us.p99 > 0.0;
    if r.ticks == 0 || compute * 2 < r.ticks || !p99_ok {
        return None;
    }
    let period_us = 1e6 / r.rate_hz;
    // The rate whose period holds the p99 tick with a 10% margin.
    let holds_hz = (1e6 / (1.1 * r.compute_us.p99)).floor();
    Some(format!(
        "the tick's compute (p99 {:.0} us) does not fit the {:.0} us period of {} Hz; this model holds about {} Hz (--rate), or lower the work per tick with --iterations N (at least 2) or a coarser spacing, or leave out --single-rate (the two loops step the model on a physics thread of its own)",
        r.compute_us.p99, period_us, r.rate_hz, holds_hz
    ))
}

fn rt_policy(args_no_rt: bool, pin: &str) -> Result<RtPolicy> {
    let pin = match pin {
        "auto" => PinPolicy::Auto,
        "off" | "none" => PinPolicy::Off,
        s => PinPolicy::Core(
            s.parse()
                .with_context(|| format!("--pin {s:?}: expected auto, off or a core number"))?,
        ),
    };
    Ok(RtPolicy {
        fifo_priority: (!args_no_rt).then_some(80),
        pin,
        lock_memory: !args_no_rt,
    })
}

/// Runs `hapticell run`.
pub fn run(args: RunArgs) -> Result<()> {
    run_with(args, Stop::CtrlC).map(|_| ())
}

/// Runs `hapticell run` with `stop` ending it early; returns stats.json's
/// value (a replay's is `null`: it writes force.csv only).
pub fn run_with(args: RunArgs, stop: Stop) -> Result<Value> {
    let out = args.out.clone().unwrap_or_else(|| {
        let stem = args
            .scenario
            .file_stem()
            .map_or("scenario".into(), |s| s.to_string_lossy().into_owned());
        PathBuf::from("hapticell-out").join(format!("{stem}-run"))
    });
    if !(args.rate.is_finite() && (100.0..=10_000.0).contains(&args.rate)) {
        bail!("--rate {} Hz is out of range: use 100 to 10000", args.rate);
    }
    let least = hapticell_core::haptics::MIN_TICK_ITERATIONS.0;
    if let Some(n) = args.iterations
        && n < least
    {
        bail!(
            "--iterations {n} is too few: a dynamic tick needs at least {least} CG iterations (with one, a fine model runs away; see docs/safety.md)"
        );
    }
    if let Some(d) = args.duration
        && !(d.is_finite() && d > 0.0)
    {
        bail!("--duration {d}: must be a positive number of seconds");
    }
    if !(args.physics_timeout.is_finite() && args.physics_timeout > 0.0) {
        bail!(
            "--physics-timeout {}: must be a positive number of seconds",
            args.physics_timeout
        );
    }
    if !(args.physics_period.is_finite()
        && args.physics_period >= 1.0 / args.rate
        && args.physics_period <= 0.02)
    {
        bail!(
            "--physics-period {}: must be from one tick (1/--rate) to 0.02 s",
            args.physics_period
        );
    }
    if !(1..=64).contains(&args.threads) {
        bail!("--threads {}: use 1 to 64", args.threads);
    }
    if let Some(rec) = &args.replay {
        return replay_run(&args, rec, &out).map(|()| Value::Null);
    }
    let (kind, rest) = match &args.device {
        None => ("tool", ""),
        Some(s) => match s.split_once(':') {
            Some((k, r)) => (k, r),
            None => (s.as_str(), ""),
        },
    };
    let udp = kind == "udp";
    if !matches!(kind, "tool" | "scripted" | "udp") {
        bail!(
            "--device {:?}: unknown device; use scripted:FILE or udp:ADDR",
            args.device.as_deref().unwrap_or("")
        );
    }
    let rt = rt_policy(args.no_rt, &args.pin)?;
    let prep = prepare(&args, udp)?;
    let (device, duration): (Box<dyn Device>, Option<f64>) = match kind {
        "tool" => {
            let Some(path) = prep.path.clone() else {
                bail!(
                    "{} has no [tool] path: give --device scripted:FILE or --device udp:ADDR",
                    args.scenario.display()
                );
            };
            let d = args.duration.unwrap_or(path.end_s().max(1.0 / args.rate));
            (
                Box::new(ScriptedDevice::new(path, prep.spec, "[tool].path")),
                Some(d),
            )
        }
        "scripted" => {
            if rest.is_empty() {
                bail!("--device scripted: give the trajectory file, scripted:FILE");
            }
            let path = Trajectory::load(Path::new(rest)).map_err(|e| anyhow::anyhow!("{e}"))?;
            let d = args.duration.unwrap_or(path.end_s().max(1.0 / args.rate));
            (
                Box::new(ScriptedDevice::new(path, prep.spec, rest)),
                Some(d),
            )
        }
        _ => {
            let bind: SocketAddr = if rest.is_empty() {
                SocketAddr::from(([127, 0, 0, 1], protocol::DEFAULT_PORT))
            } else {
                rest.parse().with_context(|| {
                    format!("--device udp:{rest}: expected an address HOST:PORT")
                })?
            };
            let dev = UdpDevice::bind(UdpConfig {
                bind,
                spec: prep.spec,
                ..UdpConfig::default()
            })
            .with_context(|| format!("cannot bind udp:{bind}"))?;
            if !args.quiet {
                eprintln!(
                    "listening on udp:{} (device origin at scene {:?} m); Ctrl-C to stop",
                    dev.local_addr().map_or(bind, |a| a),
                    prep.offset_m
                );
            }
            (Box::new(dev), args.duration)
        }
    };
    let _lock = prepare_out_dir(&out, args.force)?;
    live(LiveRun {
        sim: prep.sim,
        device,
        rate_hz: args.rate,
        duration_s: duration,
        out,
        record: args.record,
        spec: prep.spec,
        spin_us: args.spin_us,
        rt,
        quiet: args.quiet,
        extra: vec![
            (
                "scenario".into(),
                json!(args.scenario.display().to_string()),
            ),
            ("label".into(), json!(prep.label)),
        ],
        stop,
    })
    .map(|(_, stats)| stats)
}

fn replay_run(args: &RunArgs, rec_path: &Path, out: &Path) -> Result<()> {
    let rec = Recording::read(rec_path).map_err(|e| anyhow::anyhow!("{e}"))?;
    let prep = prepare(args, false)?;
    if prep.sim.nodes() as u64 != rec.header.nodes {
        bail!(
            "{} was recorded on {} nodes but {} builds {}: replay needs the same scenario",
            rec_path.display(),
            rec.header.nodes,
            args.scenario.display(),
            prep.sim.nodes()
        );
    }
    let _lock = prepare_out_dir(out, args.force)?;
    let fin = out.join("force.csv");
    let tmp = out.join("force.csv.tmp");
    let f =
        std::fs::File::create(&tmp).with_context(|| format!("cannot create {}", tmp.display()))?;
    let (summary, w) = record::replay(prep.sim, &rec, std::io::BufWriter::new(f))
        .with_context(|| format!("cannot write {}", tmp.display()))?;
    let f = w
        .into_inner()
        .map_err(|e| anyhow::anyhow!("cannot write {}: {e}", tmp.display()))?;
    f.sync_all().ok();
    std::fs::rename(&tmp, &fin).with_context(|| format!("cannot write {}", fin.display()))?;
    if !args.quiet {
        println!(
            "replayed {} ticks of {} ({} bytes after the last complete record ignored); max force {:.3} N; wrote {}",
            summary.ticks,
            rec_path.display(),
            rec.ignored_bytes,
            summary.max_force_n,
            fin.display()
        );
    }
    Ok(())
}
