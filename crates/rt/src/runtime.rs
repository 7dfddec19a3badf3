//! The haptic loop: a thread ticking at a fixed rate on absolute deadlines,
//! a writer thread doing all file I/O, and lock-free channels between them
//! and to whoever watches (the CLI's status line, the viewer).
//!
//! One tick: read the device, decide the watchdog flags, step the
//! simulation and the safety stage ([`TickLogic`]), write the force to the
//! device, push the tick's record to the writer's ring, publish the tool
//! snapshot (and, every few ticks if asked, the displacement field). A
//! simulation that times its own stages ([`Simulation::stage_times`], the
//! haptic scene) has them added to per-stage histograms after the tick,
//! reported as [`RunReport::stages_us`]. No
//! locks, allocations, file or log writes happen inside a tick (tested with
//! a counting allocator in `tests/alloc.rs`).
//!
//! # Timing
//!
//! Tick `k` is scheduled at `t0 + k * period` (absolute, so there is no
//! drift). The thread sleeps until `spin_us` before the deadline and spins
//! the rest. A tick that ends after the next deadline is an overrun,
//! classified by its cause:
//!
//! * **compute**: the tick's own CPU time (`CLOCK_THREAD_CPUTIME_ID`)
//!   exceeded the period: the work is too much for the rate;
//! * **scheduler**: it did not, so the time was lost outside the process
//!   (the thread started late or was preempted by other processes).
//!
//! Late ticks run at once to catch up; if the loop falls more than
//! `resync_periods` behind (the machine stalled), the missed slots are
//! skipped and counted instead of being run in a burst.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::thread::JoinHandle;

use serde::Serialize;
use thiserror::Error;

use crate::clock::{self, RtPolicy, RtReport};
use crate::device::{Device, DeviceOutput, TickClock};
use crate::record::{ForceCsv, RecordError, RecordHeader, RecordWriter};
use crate::ring::{self, Consumer, Producer};
use crate::safety::{
    EventKind, FLAG_DEVICE_OK, FLAG_NO_DATA, FLAG_RESET, FLAG_TIMING_FAULT, SafetyConfig,
    TickInput, TickLogic, TickOutcome,
};
use crate::sim::Simulation;
use crate::stats::{Histogram, Percentiles, StageHistograms, StagePercentiles};
use crate::triple::{self, Reader, Writer};

/// Errors of the runtime.
#[derive(Debug, Error)]
pub enum RtError {
    /// A setting out of range.
    #[error("{0}")]
    Config(String),
    /// File system error.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// Recording error.
    #[error(transparent)]
    Record(#[from] RecordError),
    /// A runtime thread died.
    #[error("the {0} thread panicked")]
    Thread(&'static str),
}

/// Moments in the haptic thread's life, for [`RunConfig::thread_hook`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ThreadEvent {
    /// The thread is set up, before the first tick.
    Started,
    /// `warmup_ticks` ticks are done: the steady state begins.
    WarmedUp,
    /// The last tick is done.
    Stopping,
}

/// Settings of a run.
#[derive(Debug, Clone)]
pub struct RunConfig {
    /// Tick rate (Hz), 100 to 10,000.
    pub rate_hz: f64,
    /// Stop after this long (s); `None` runs until [`Control::stop`].
    pub duration_s: Option<f64>,
    /// Spin this long before each deadline instead of sleeping (us).
    pub spin_us: f64,
    /// The safety stage and watchdog.
    pub safety: SafetyConfig,
    /// Priority and pinning of the haptic thread.
    pub rt: RtPolicy,
    /// Write the force history here (`force.csv` format). Written to
    /// `NAME.tmp` during the run and renamed at the end.
    pub force_csv: Option<PathBuf>,
    /// Record every tick's input here (must not exist).
    pub record: Option<PathBuf>,
    /// Publish the displacement field every this many ticks (0 = never).
    pub field_every: u32,
    /// Ticks after which [`ThreadEvent::WarmedUp`] is reported.
    pub warmup_ticks: u64,
    /// Called by the haptic thread at the [`ThreadEvent`]s (tests use it).
    pub thread_hook: Option<fn(ThreadEvent)>,
    /// Capacity of the ring to the writer thread (records).
    pub ring_capacity: usize,
    /// How far behind (in periods) the loop may fall before it skips slots.
    pub resync_periods: u64,
}

impl Default for RunConfig {
    fn default() -> Self {
        Self {
            rate_hz: 1000.0,
            duration_s: None,
            spin_us: 150.0,
            safety: SafetyConfig::default(),
            rt: RtPolicy::default(),
            force_csv: None,
            record: None,
            field_every: 0,
            warmup_ticks: 100,
            thread_hook: None,
            ring_capacity: 1 << 15,
            resync_periods: 50,
        }
    }
}

/// The latest state of the loop, published every tick.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ToolSnapshot {
    /// Ticks done.
    pub ticks: u64,
    /// Nominal time (s).
    pub t_s: f64,
    /// Tool position (m).
    pub tool_m: [f64; 3],
    /// Force sent (N).
    pub force_n: [f64; 3],
    /// Contact.
    pub contact: bool,
    /// Safety gain.
    pub gain: f64,
    /// `protocol::STATUS_*` bits.
    pub status: u32,
    /// Compute time of the last tick (us).
    pub compute_us: f64,
    /// Overruns so far (both causes).
    pub overruns: u64,
}

/// The displacement field, published every [`RunConfig::field_every`] ticks.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct FieldSnapshot {
    /// The tick it was taken at.
    pub tick: u64,
    /// Displacements (m), xyz interleaved per node.
    pub displacement_m: Vec<f32>,
}

/// A watchdog event as reported.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Event {
    /// The tick it happened at.
    pub tick: u64,
    /// Nominal time (s).
    pub t_s: f64,
    /// What happened.
    pub kind: EventKind,
}

#[derive(Clone, Copy)]
enum Msg {
    Tick {
        input: TickInput,
        tool_m: [f64; 3],
        force_n: [f64; 3],
        contact: bool,
    },
    Event(Event),
}

/// Remote control of a running loop; cloneable, usable from any thread.
#[derive(Debug, Clone)]
pub struct Control {
    inner: Arc<ControlInner>,
}

#[derive(Debug, Default)]
struct ControlInner {
    stop: AtomicBool,
    reset: AtomicBool,
    ticks: AtomicU64,
    t0_ns: AtomicU64,
}

impl Control {
    /// Asks the loop to stop after the current tick.
    pub fn stop(&self) {
        self.inner.stop.store(true, Ordering::Relaxed);
    }
    /// Asks for a reset at the next tick: the model returns to rest, the
    /// watchdog is cleared and the force ramps in again. No restart needed.
    pub fn reset(&self) {
        self.inner.reset.store(true, Ordering::Relaxed);
    }
    /// Ticks done so far.
    pub fn ticks(&self) -> u64 {
        self.inner.ticks.load(Ordering::Relaxed)
    }
    /// `CLOCK_MONOTONIC` time (ns) of tick 0's deadline: tick `k` is
    /// scheduled at `t0 + k * period` (skipped slots aside). `None` until
    /// the haptic thread has started.
    pub fn schedule_origin_ns(&self) -> Option<u64> {
        match self.inner.t0_ns.load(Ordering::Acquire) {
            0 => None,
            t => Some(t),
        }
    }
}

/// Overrun counts.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct Overruns {
    /// Ticks that ended after the next deadline.
    pub total: u64,
    /// Of those, ticks whose own CPU time exceeded the period.
    pub compute: u64,
    /// Of those, ticks delayed from outside the process (late start or
    /// preemption) with CPU time within the period.
    pub scheduler: u64,
}

/// Watchdog summary.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct WatchdogReport {
    /// Count per kind of event.
    pub counts: BTreeMap<&'static str, u64>,
    /// The first events (at most 256), in order.
    pub events: Vec<Event>,
    /// Whether the watchdog was latched off at the end.
    pub tripped_at_end: bool,
    /// Why the force was off at the end, if it was.
    pub reason_at_end: Option<String>,
}

/// Everything a run measured: `stats.json`.
#[derive(Debug, Clone, Serialize)]
pub struct RunReport {
    /// Target rate (Hz).
    pub rate_hz: f64,
    /// Ticks run.
    pub ticks: u64,
    /// `(ticks - 1)` over the time from the first tick's deadline to the
    /// last tick's start (or deadline, if later).
    pub achieved_hz: f64,
    /// Wall time of the loop (s).
    pub elapsed_s: f64,
    /// Time between consecutive tick starts (us).
    pub period_us: Percentiles,
    /// Wall time of a tick's work, device read to snapshot (us).
    pub compute_us: Percentiles,
    /// CPU time of a tick's work (us).
    pub compute_cpu_us: Percentiles,
    /// The simulation's own stages inside `compute_us` (us): read,
    /// collide, step, react and render of the haptic scene, each over
    /// every tick (zero where the stage did not run). Absent (`None`, left
    /// out of the JSON) for a simulation that does not time its stages.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub stages_us: Option<StagePercentiles>,
    /// How late ticks started after their deadline (us).
    pub start_lateness_us: Percentiles,
    /// All overruns (`compute` + `scheduler`).
    pub overruns: u64,
    /// Overruns by cause.
    pub overrun_causes: Overruns,
    /// Ticks that started more than 10% of a period late.
    pub late_starts: u64,
    /// Scheduled slots skipped after a stall of more than `resync_periods`.
    pub skipped_slots: u64,
    /// Simulation nodes.
    pub nodes: usize,
    /// The simulation's name.
    pub simulation: String,
    /// The device.
    pub device: String,
    /// The device's counters.
    pub device_counters: BTreeMap<&'static str, u64>,
    /// The watchdog.
    pub watchdog: WatchdogReport,
    /// What the real-time set-up got.
    pub realtime: RtReport,
    /// Records the writer ring refused (0 unless the disk stalled).
    pub records_dropped: u64,
    /// Ticks recorded to the recording file.
    pub recorded_ticks: u64,
    /// The settings of the safety stage.
    pub safety: SafetyConfig,
    /// Largest force sent (N).
    pub max_force_n: f64,
    /// The device fault that ended the run, if one did.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub device_fault: Option<String>,
}

/// A running loop.
pub struct Running {
    control: Control,
    tool: Reader<ToolSnapshot>,
    field: Option<Reader<FieldSnapshot>>,
    haptic: JoinHandle<HapticResult>,
    writer: JoinHandle<Result<WriterResult, RtError>>,
    force_csv: Option<(PathBuf, PathBuf)>,
    rate_hz: f64,
    safety: SafetyConfig,
}

struct HapticResult {
    ticks: u64,
    t0_ns: u64,
    last_start_ns: u64,
    last_scheduled_ns: u64,
    stats: LoopStats,
    rt: RtReport,
    device: Box<dyn Device>,
    logic: TickLogic,
}

/// The haptic loop's account of its ticks: the histograms of the report,
/// its counters, and the overrun watch that trips the watchdog.
struct LoopStats {
    period: Histogram,
    compute: Histogram,
    compute_cpu: Histogram,
    stages: StageHistograms,
    lateness: Histogram,
    overruns: Overruns,
    late_starts: u64,
    /// Slots skipped after a stall.
    skipped: u64,
    /// Messages the writer's ring refused.
    dropped: u64,
    /// Largest force sent (N).
    max_force_n: f64,
    /// Consecutive compute overruns.
    consecutive: u32,
    /// The next tick reports a timing fault to the safety stage.
    pending_fault: bool,
}

/// When one tick ran (ns on `CLOCK_MONOTONIC`, and its thread's CPU time).
#[derive(Debug, Clone, Copy)]
struct TickTimes {
    scheduled_ns: u64,
    start_ns: u64,
    end_ns: u64,
    cpu_ns: u64,
    /// The previous tick's start (`None` on the first tick).
    prev_start_ns: Option<u64>,
}

impl LoopStats {
    fn new() -> Self {
        Self {
            period: Histogram::new(),
            compute: Histogram::new(),
            compute_cpu: Histogram::new(),
            stages: StageHistograms::new(),
            lateness: Histogram::new(),
            overruns: Overruns::default(),
            late_starts: 0,
            skipped: 0,
            dropped: 0,
            max_force_n: 0.0,
            consecutive: 0,
            pending_fault: false,
        }
    }

    /// Records a tick's times against its period (ns): its compute time,
    /// lateness and period, and whether it overran its deadline; a run of
    /// `overrun_limit` compute overruns sets the timing fault for the next
    /// tick.
    fn account(&mut self, t: &TickTimes, period_ns: u64, overrun_limit: u32) {
        let compute_ns = t.end_ns - t.start_ns;
        self.compute.record(compute_ns);
        self.compute_cpu.record(t.cpu_ns);
        let late = t.start_ns - t.scheduled_ns;
        self.lateness.record(late);
        if late > period_ns / 10 {
            self.late_starts += 1;
        }
        if let Some(prev) = t.prev_start_ns {
            self.period.record(t.start_ns - prev);
        }
        if t.end_ns <= t.scheduled_ns + period_ns {
            self.consecutive = 0;
            return;
        }
        self.overruns.total += 1;
        if t.cpu_ns > period_ns {
            self.overruns.compute += 1;
            self.consecutive += 1;
            if self.consecutive == overrun_limit {
                self.pending_fault = true;
            }
        } else {
            self.overruns.scheduler += 1;
            self.consecutive = 0;
        }
    }
}

/// The ends of the haptic tick: the device, the writer's ring, and the
/// snapshots for viewers.
struct TickIo {
    device: Box<dyn Device>,
    /// A sample older than this (ns) is a silent device's.
    silent_ns: u64,
    tx: Producer<Msg>,
    tool_w: Writer<ToolSnapshot>,
    field_w: Option<Writer<FieldSnapshot>>,
}

struct WriterResult {
    events: Vec<Event>,
    counts: [u64; EventKind::ALL.len()],
    recorded: u64,
}

fn io_err(path: &Path) -> impl FnOnce(std::io::Error) -> RtError + '_ {
    move |source| RtError::Io {
        path: path.to_path_buf(),
        source,
    }
}

/// Starts a run: checks the settings, creates the output files, starts
/// the writer and haptic threads. The device and simulation move into the
/// haptic thread.
pub fn start(
    sim: Box<dyn Simulation>,
    device: Box<dyn Device>,
    cfg: RunConfig,
) -> Result<Running, RtError> {
    if !(cfg.rate_hz.is_finite() && (100.0..=10_000.0).contains(&cfg.rate_hz)) {
        return Err(RtError::Config(format!(
            "rate {} Hz is out of range: use 100 to 10000 Hz",
            cfg.rate_hz
        )));
    }
    if let Some(d) = cfg.duration_s
        && !(d.is_finite() && d > 0.0 && d <= 1e7)
    {
        return Err(RtError::Config(format!(
            "duration {d} s must be a positive number of seconds"
        )));
    }
    let s = &cfg.safety;
    if !(s.ramp_in_s > 0.0 && s.ramp_out_s > 0.0 && s.max_force_n > 0.0 && s.silent_timeout_s > 0.0)
        || !(s.ramp_in_s.is_finite() && s.ramp_out_s.is_finite() && s.silent_timeout_s.is_finite())
    {
        return Err(RtError::Config(
            "safety ramps, force cap and silent timeout must be positive".into(),
        ));
    }
    let dt_s = 1.0 / cfg.rate_hz;
    let nodes = sim.nodes();

    // Files first, so a bad path fails before any thread starts.
    let force_csv = match &cfg.force_csv {
        Some(p) => {
            let mut tmp = p.clone().into_os_string();
            tmp.push(".tmp");
            let tmp = PathBuf::from(tmp);
            let f = File::create(&tmp).map_err(io_err(&tmp))?;
            let csv = ForceCsv::new(BufWriter::with_capacity(256 * 1024, f), dt_s)
                .map_err(io_err(&tmp))?;
            Some((csv, tmp, p.clone()))
        }
        None => None,
    };
    let recorder = match &cfg.record {
        Some(p) => Some(RecordWriter::create(
            p,
            &RecordHeader {
                rate_hz: cfg.rate_hz,
                dt_s,
                nodes: nodes as u64,
                created_unix_ms: std::time::SystemTime::now()
                    .duration_since(std::time::UNIX_EPOCH)
                    .map_or(0, |d| d.as_millis() as u64),
                ramp_in_s: cfg.safety.ramp_in_s,
                ramp_out_s: cfg.safety.ramp_out_s,
                max_force_n: cfg.safety.max_force_n,
            },
        )?),
        None => None,
    };

    let (tx, rx) = ring::ring::<Msg>(cfg.ring_capacity);
    let (tool_w, tool_r) = triple::triple_buffer(ToolSnapshot::default());
    let field_len = sim.field_len();
    let (field_w, field_r) = if cfg.field_every > 0 && field_len > 0 {
        let (w, r) = triple::triple_buffer(FieldSnapshot {
            tick: 0,
            displacement_m: vec![0.0; field_len],
        });
        (Some(w), Some(r))
    } else {
        (None, None)
    };
    let control = Control {
        inner: Arc::new(ControlInner::default()),
    };
    let paths = force_csv
        .as_ref()
        .map(|(_, tmp, p)| (tmp.clone(), p.clone()));
    let csv = force_csv.map(|(c, tmp, _)| (c, tmp));
    let writer = std::thread::Builder::new()
        .name("hapticell-writer".into())
        .spawn(move || writer_loop(rx, csv, recorder))
        .map_err(|e| RtError::Config(format!("cannot start the writer thread: {e}")))?;

    let logic = TickLogic::new(sim, cfg.safety, dt_s);
    let ctl = control.clone();
    let safety = cfg.safety;
    let rate_hz = cfg.rate_hz;
    let haptic = std::thread::Builder::new()
        .name("hapticell-haptic".into())
        .spawn(move || {
            let io = TickIo {
                device,
                silent_ns: (cfg.safety.silent_timeout_s * 1e9) as u64,
                tx,
                tool_w,
                field_w,
            };
            haptic_loop(logic, io, cfg, ctl)
        })
        .map_err(|e| RtError::Config(format!("cannot start the haptic thread: {e}")))?;
    Ok(Running {
        control,
        tool: tool_r,
        field: field_r,
        haptic,
        writer,
        force_csv: paths,
        rate_hz,
        safety,
    })
}

impl Running {
    /// The remote control.
    pub fn control(&self) -> Control {
        self.control.clone()
    }

    /// The latest tool snapshot.
    pub fn tool(&mut self) -> ToolSnapshot {
        *self.tool.read()
    }

    /// Takes the reader of the displacement field (once; `None` if the
    /// field is not published).
    pub fn take_field_reader(&mut self) -> Option<Reader<FieldSnapshot>> {
        self.field.take()
    }

    /// Whether the haptic thread has finished.
    pub fn is_finished(&self) -> bool {
        self.haptic.is_finished()
    }

    /// Waits for the end of the run (stop it first with [`Control::stop`]
    /// if it has no duration) and returns the report; the simulation comes
    /// back too.
    pub fn join(self) -> Result<(RunReport, Box<dyn Simulation>), RtError> {
        let h = self.haptic.join().map_err(|_| RtError::Thread("haptic"))?;
        let w = self
            .writer
            .join()
            .map_err(|_| RtError::Thread("writer"))??;
        if let Some((tmp, fin)) = &self.force_csv {
            std::fs::rename(tmp, fin).map_err(io_err(fin))?;
        }
        // From the first tick's deadline to the later of the last tick's
        // start and deadline: a late first tick does not flatter the rate,
        // skipped slots count against it.
        let elapsed_s = h
            .last_start_ns
            .max(h.last_scheduled_ns)
            .saturating_sub(h.t0_ns) as f64
            * 1e-9;
        let achieved_hz = if h.ticks > 1 && elapsed_s > 0.0 {
            (h.ticks - 1) as f64 / elapsed_s
        } else {
            0.0
        };
        let tripped = h.logic.tripped();
        let gain = h.logic.gain();
        let last_kind = w.events.last().map(|e| e.kind);
        let reason_at_end = if tripped {
            Some(EventKind::Overrun.describe().to_string())
        } else if gain == 0.0 {
            match last_kind {
                Some(k @ (EventKind::DeviceSilent | EventKind::NonFinite)) => {
                    Some(k.describe().to_string())
                }
                _ => Some("force gain at zero".into()),
            }
        } else {
            None
        };
        let report = RunReport {
            rate_hz: self.rate_hz,
            ticks: h.ticks,
            achieved_hz,
            elapsed_s,
            period_us: h.stats.period.summary_us(),
            compute_us: h.stats.compute.summary_us(),
            compute_cpu_us: h.stats.compute_cpu.summary_us(),
            stages_us: (h.stats.stages.count() > 0).then(|| h.stats.stages.summary_us()),
            start_lateness_us: h.stats.lateness.summary_us(),
            overruns: h.stats.overruns.total,
            overrun_causes: h.stats.overruns,
            late_starts: h.stats.late_starts,
            skipped_slots: h.stats.skipped,
            nodes: h.logic.sim().nodes(),
            simulation: h.logic.sim().name(),
            device: h.device.describe(),
            device_counters: h.device.counters().into_iter().collect(),
            watchdog: WatchdogReport {
                counts: EventKind::ALL
                    .iter()
                    .zip(w.counts)
                    .map(|(&k, n)| (k.name(), n))
                    .collect(),
                events: w.events,
                tripped_at_end: tripped,
                reason_at_end,
            },
            realtime: h.rt,
            records_dropped: h.stats.dropped,
            recorded_ticks: w.recorded,
            safety: self.safety,
            max_force_n: h.stats.max_force_n,
            device_fault: h.device.fault().map(str::to_owned),
        };
        Ok((report, h.logic.into_sim()))
    }
}

/// The haptic thread: on each period's deadline, wait, tick, account.
fn haptic_loop(mut logic: TickLogic, mut io: TickIo, cfg: RunConfig, ctl: Control) -> HapticResult {
    let rt = clock::apply_rt_policy(&cfg.rt);
    let period_ns = (1e9 / cfg.rate_hz).round() as u64;
    let dt_s = 1.0 / cfg.rate_hz;
    let spin_ns = (cfg.spin_us.max(0.0) * 1e3) as u64;
    let max_ticks = cfg
        .duration_s
        .map_or(u64::MAX, |d| (d * cfg.rate_hz).round().max(1.0) as u64);
    let mut stats = LoopStats::new();
    // After a device fault the loop runs on until the watchdog has called
    // the device silent and ramped the force out, then ends.
    let fault_ticks =
        ((cfg.safety.silent_timeout_s + cfg.safety.ramp_out_s) * cfg.rate_hz).ceil() as u64 + 1;
    let mut fault_tick: Option<u64> = None;
    if let Some(h) = cfg.thread_hook {
        h(ThreadEvent::Started);
    }

    let t0 = clock::mono_ns() + period_ns;
    ctl.inner.t0_ns.store(t0, Ordering::Release);
    let mut slot: u64 = 0;
    let mut tick: u64 = 0;
    let (mut prev_start, mut last_scheduled) = (None, t0);
    while tick < max_ticks
        && !ctl.inner.stop.load(Ordering::Relaxed)
        && fault_tick.is_none_or(|f| tick < f + fault_ticks)
    {
        // Wait.
        let scheduled = t0 + slot * period_ns;
        let start = clock::wait_until_ns(scheduled, spin_ns);
        let cpu0 = clock::thread_cpu_ns();
        // Tick.
        let tc = TickClock {
            tick,
            t_s: tick as f64 * dt_s,
            now_ns: start,
        };
        let out = run_tick(&mut logic, &mut io, &mut stats, &ctl, &cfg, &tc);
        if fault_tick.is_none() && io.device.fault().is_some() {
            fault_tick = Some(tick);
        }
        let stage_times = logic.sim().stage_times();
        let end = clock::mono_ns();
        let cpu_ns = clock::thread_cpu_ns().saturating_sub(cpu0);
        publish_tool(&mut io.tool_w, &tc, &out, end - start, stats.overruns.total);
        // Account.
        if let Some(t) = stage_times {
            stats.stages.record(&t);
        }
        let times = TickTimes {
            scheduled_ns: scheduled,
            start_ns: start,
            end_ns: end,
            cpu_ns,
            prev_start_ns: prev_start,
        };
        stats.account(&times, period_ns, cfg.safety.overrun_limit);
        prev_start = Some(start);
        last_scheduled = scheduled;
        tick += 1;
        ctl.inner.ticks.store(tick, Ordering::Relaxed);
        if tick == cfg.warmup_ticks
            && let Some(h) = cfg.thread_hook
        {
            h(ThreadEvent::WarmedUp);
        }
        slot += 1;
        let now = clock::mono_ns();
        let behind = now.saturating_sub(t0 + slot * period_ns) / period_ns;
        if behind > cfg.resync_periods {
            // The machine stalled: skip the missed slots rather than burst.
            slot += behind;
            stats.skipped += behind;
        }
    }
    if let Some(h) = cfg.thread_hook {
        h(ThreadEvent::Stopping);
    }
    if rt.memory_locked {
        clock::unlock_memory();
    }
    HapticResult {
        ticks: tick,
        t0_ns: t0,
        last_start_ns: prev_start.unwrap_or(0),
        last_scheduled_ns: last_scheduled,
        stats,
        rt,
        device: io.device,
        logic,
    }
}

/// One tick: read the device, the simulation and the safety stage, write
/// the device, then hand the tick and its events to the writer and the
/// field to viewers. Allocates nothing.
fn run_tick(
    logic: &mut TickLogic,
    io: &mut TickIo,
    stats: &mut LoopStats,
    ctl: &Control,
    cfg: &RunConfig,
    tc: &TickClock,
) -> TickOutcome {
    let sample = io.device.read(tc);
    let mut flags = 0;
    if sample.age_ns <= io.silent_ns {
        flags |= FLAG_DEVICE_OK;
    }
    if sample.age_ns == u64::MAX {
        flags |= FLAG_NO_DATA;
    }
    if stats.pending_fault {
        flags |= FLAG_TIMING_FAULT;
        stats.pending_fault = false;
    }
    if ctl.inner.reset.swap(false, Ordering::Relaxed) {
        flags |= FLAG_RESET;
        stats.consecutive = 0;
    }
    let input = TickInput {
        tick: tc.tick,
        device: sample.input,
        flags,
    };
    let out = logic.step(&input);
    io.device.write(
        tc,
        &DeviceOutput {
            force_n: out.force_n,
            status: out.status,
        },
    );
    let fmag = (out.force_n[0].powi(2) + out.force_n[1].powi(2) + out.force_n[2].powi(2)).sqrt();
    stats.max_force_n = stats.max_force_n.max(fmag);
    let tick_msg = Msg::Tick {
        input,
        tool_m: out.tool_m,
        force_n: out.force_n,
        contact: out.contact,
    };
    if io.tx.push(tick_msg).is_err() {
        stats.dropped += 1;
    }
    for k in EventKind::ALL {
        if out.events & k.bit() != 0 {
            let e = Event {
                tick: tc.tick,
                t_s: tc.t_s,
                kind: k,
            };
            if io.tx.push(Msg::Event(e)).is_err() {
                stats.dropped += 1;
            }
        }
    }
    if let Some(fw) = io.field_w.as_mut()
        && tc.tick.is_multiple_of(u64::from(cfg.field_every))
    {
        let f = fw.write();
        f.tick = tc.tick;
        logic.sim().write_field(&mut f.displacement_m);
        fw.publish();
    }
    out
}

/// The tool snapshot of the tick just run, for viewers.
fn publish_tool(
    tool_w: &mut Writer<ToolSnapshot>,
    tc: &TickClock,
    out: &TickOutcome,
    compute_ns: u64,
    overruns: u64,
) {
    *tool_w.write() = ToolSnapshot {
        ticks: tc.tick + 1,
        t_s: tc.t_s,
        tool_m: out.tool_m,
        force_n: out.force_n,
        contact: out.contact,
        gain: out.gain,
        status: out.status,
        compute_us: compute_ns as f64 / 1e3,
        overruns,
    };
    tool_w.publish();
}

fn writer_loop(
    mut rx: Consumer<Msg>,
    mut csv: Option<(ForceCsv<BufWriter<File>>, PathBuf)>,
    mut rec: Option<RecordWriter>,
) -> Result<WriterResult, RtError> {
    let mut events = Vec::new();
    let mut counts = [0u64; EventKind::ALL.len()];
    let mut first_err: Option<RtError> = None;
    loop {
        let mut any = false;
        // Checked before draining: once the producer is gone, one more
        // drain gets everything it pushed.
        let abandoned = rx.is_abandoned();
        while let Some(m) = rx.pop() {
            any = true;
            match m {
                Msg::Tick {
                    input,
                    tool_m,
                    force_n,
                    contact,
                } => {
                    if let Some((c, tmp)) = csv.as_mut()
                        && let Err(e) = c.row(input.tick, tool_m, force_n, contact)
                        && first_err.is_none()
                    {
                        first_err = Some(RtError::Io {
                            path: tmp.clone(),
                            source: e,
                        });
                    }
                    if let Some(r) = rec.as_mut()
                        && let Err(e) = r.append(&input)
                        && first_err.is_none()
                    {
                        first_err = Some(e.into());
                    }
                }
                Msg::Event(e) => {
                    counts[e.kind as usize] += 1;
                    if events.len() < 256 {
                        events.push(e);
                    }
                }
            }
        }
        if any {
            // Hand the recording to the OS as we go: after a kill the file
            // holds everything up to the last complete record written here.
            if let Some(r) = rec.as_mut()
                && let Err(e) = r.flush()
                && first_err.is_none()
            {
                first_err = Some(e.into());
            }
        }
        if abandoned && !any {
            break;
        }
        if !any {
            std::thread::sleep(std::time::Duration::from_millis(2));
        }
    }
    if let Some((c, tmp)) = csv {
        c.finish().map_err(io_err(&tmp))?;
    }
    let mut recorded_ticks = 0;
    if let Some(mut r) = rec.take() {
        r.flush()?;
        recorded_ticks = r.records();
    }
    if let Some(e) = first_err {
        return Err(e);
    }
    Ok(WriterResult {
        events,
        counts,
        recorded: recorded_ticks,
    })
}

/// Writes `report` as pretty JSON to `path` through a temporary file and a
/// rename (a crash never leaves a half-written file under the final name).
pub fn write_json_atomic<T: Serialize>(path: &Path, value: &T) -> Result<(), RtError> {
    let mut tmp = path.to_path_buf().into_os_string();
    tmp.push(".tmp");
    let tmp = PathBuf::from(tmp);
    let text = serde_json::to_string_pretty(value)
        .map_err(|e| RtError::Config(format!("cannot encode {}: {e}", path.display())))?;
    let mut f = File::create(&tmp).map_err(io_err(&tmp))?;
    f.write_all(text.as_bytes()).map_err(io_err(&tmp))?;
    f.sync_all().map_err(io_err(&tmp))?;
    std::fs::rename(&tmp, path).map_err(io_err(path))?;
    Ok(())
}
