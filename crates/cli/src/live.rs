//! The real-time run shared by `run` and `demo`: the output folder and its
//! lock, what ends a run early, the loop itself with its status line, and
//! `stats.json` and the printed summary.

use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use anyhow::{Context, Result, bail};
use hapticell_core::haptics::Stage;
use hapticell_rt::clock::RtPolicy;
use hapticell_rt::device::Device;
use hapticell_rt::runtime::{self, RunConfig, RunReport};
use hapticell_rt::{SafetyConfig, Simulation, protocol};
use serde_json::{Value, json};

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
    let running = runtime::start(run.sim, run.device, cfg).map_err(|e| anyhow::anyhow!("{e}"))?;
    let running = watch(running, run.quiet, &run.stop);
    let (report, mut sim) = running.join().map_err(|e| anyhow::anyhow!("{e}"))?;
    let model_age = sim.model_age_ticks();
    let physics = sim.physics_report();
    let mut v = stats_json(
        &report,
        physics.as_ref(),
        model_age.as_ref(),
        load_start,
        run.extra,
    )?;
    add_plots(&mut v, &report, &run.out);
    runtime::write_json_atomic(&run.out.join("stats.json"), &v)
        .map_err(|e| anyhow::anyhow!("{e}"))?;
    if !run.quiet {
        print_summary(&report, &run.out);
        if let (Some(p), Some(a)) = (physics.as_ref(), model_age.as_ref()) {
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
    if let Some(fault) = &report.device_fault {
        bail!(
            "the device failed: {fault}; the force was ramped to zero and the run stopped after {:.2} s (its outputs are in {})",
            report.ticks as f64 / report.rate_hz,
            run.out.display()
        );
    }
    Ok((report, v))
}

/// Waits for the loop to end (or a stop request), with a status line on
/// a terminal and a progress line every 10 s in a log.
fn watch(mut running: runtime::Running, quiet: bool, stop: &Stop) -> runtime::Running {
    let ctl = running.control();
    let tty = !quiet && std::io::stderr().is_terminal();
    // Without a terminal (a log, a pipe): the status as a line every 10 s.
    let log = !quiet && !tty;
    let started = std::time::Instant::now();
    let mut last_line = Duration::ZERO;
    while !running.is_finished() {
        std::thread::sleep(Duration::from_millis(100));
        if stop.requested() {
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
    running
}

/// stats.json's value: the run's report, the loops and the physics' own
/// account, the machine, and the caller's extra keys.
fn stats_json(
    report: &RunReport,
    physics: Option<&hapticell_rt::two_loop::PhysicsReport>,
    model_age: Option<&hapticell_rt::stats::Percentiles>,
    load_start: Option<f64>,
    extra: Vec<(String, Value)>,
) -> Result<Value> {
    let mut v = serde_json::to_value(report).context("cannot encode stats")?;
    if let Value::Object(m) = &mut v {
        m.insert(
            "loops".into(),
            json!(if physics.is_some() {
                "two"
            } else {
                "single-rate"
            }),
        );
        if let Some(p) = physics {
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
        for (k, x) in extra {
            m.insert(k, x);
        }
    }
    Ok(v)
}

/// The pictures of what the hand felt, from force.csv, into `v`'s
/// `plots`; a run whose plots fail still has its numbers.
fn add_plots(v: &mut Value, report: &RunReport, out: &Path) {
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
    match crate::output::history::run_plots(&out.join("force.csv"), report.ticks, &events, &label) {
        Ok(files) => {
            if let Value::Object(m) = v {
                m.insert("plots".into(), json!(files));
            }
        }
        Err(e) => eprintln!("warning: no plots: {}", crate::one_line(&format!("{e:#}"))),
    }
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
