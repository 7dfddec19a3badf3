//! The two-loop haptics on two threads: a physics thread steps the whole
//! network as fast as it goes and publishes a contact model after each
//! step; the haptic thread renders the latest model every tick
//! (`hapticell_core::haptics::two_rate`).
//!
//! ```text
//!  physics thread (its own rate, the worker pool)      haptic thread (1 kHz)
//!  ------------------------------------------------    ---------------------------
//!  latest tool centre  <------- triple buffer -------  read device -> tool centre
//!  collide, step(dt = last period), react              latest model (triple buffer)
//!  contact model  ------------- triple buffer ------>  evaluate, blend, pipeline
//!  displacements  ------------- triple buffer ------>  (viewer snapshots)
//! ```
//!
//! [`TwoLoopSim`] is the haptic side as the runtime's [`Simulation`]: its
//! tick reads a triple buffer, evaluates a fixed-size model and runs the
//! force pipeline: no lock, no allocation, no work that grows with the
//! model. The physics thread owns the network.
//!
//! # Faults and the watchdog
//!
//! * A model made from a faulted step (a non-finite state or force, or a
//!   runaway clamped by the output saturation) makes the tick report a
//!   fault: the runtime zeroes the force and resets the simulation, which
//!   asks the physics thread to reset the network; models made before the
//!   reset is done are ignored (each carries the reset epoch it was made
//!   in).
//! * No new model for [`TwoLoopConfig::stall_timeout_s`]: the tick reports
//!   its force as stalled and the safety stage ramps it to zero, as for a
//!   silent device, until models come again.
//!
//! # Time
//!
//! The physics paces itself to its period: a step that ends early waits
//! for its period's end and then steps with the tool where it is at that
//! moment. Each step covers the time since the last one started, so the
//! tissue keeps real time: its period, or after a step that ended late
//! (counted as [`PhysicsReport::late_steps`]) the longer time that one
//! took, up to [`TwoLoopConfig::longest_step_s`]; a step stepped over less
//! time than the tool moved in would feel a faster tool (larger viscous
//! and inertial reactions). The period adapts to [`PERIOD_MARGIN`] times
//! the longest of the last 16 steps' wall times, within
//! [`TwoLoopConfig::period_s`] and [`TwoLoopConfig::max_period_s`],
//! changing when a step runs late or the target moves by a fifth; BDF2
//! takes the changes of its time step with its variable-step weights
//! ([`hapticell_core::Cnn::step`]), and the solver is prepared for the
//! whole range before the loop starts. A run is not
//! bit-reproducible (the threads meet where the scheduler puts them);
//! `simulate` with `[haptics] physics_period` runs the same algorithm in
//! simulated time, deterministically.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::mpsc::{Receiver, Sender, channel};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use hapticell_core::exec::ExecHandle;
use hapticell_core::haptics::timing::StageTimes;
use hapticell_core::haptics::{
    ContactModel, Fault, ForceRenderer, HapticScene, PhysicsSide, TickOutput, ToolSample,
};
use hapticell_core::{Material, Method, Real};
use serde::Serialize;

use crate::device::DeviceInput;
use crate::scene::RestLoads;
use crate::sim::{SimOutput, Simulation, TissueState};
use crate::stats::{Histogram, Percentiles};
use crate::triple::{self, Reader, Writer};
use crate::workers::{Pool, PoolError};

/// Settings of the two loops.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TwoLoopConfig {
    /// Threads of the physics step: the physics thread and `threads - 1`
    /// persistent workers.
    pub threads: usize,
    /// No new contact model for this long (s): the force ramps to zero.
    pub stall_timeout_s: f64,
    /// The physics' time step and period at the start, and its least
    /// value (s).
    pub period_s: f64,
    /// The largest period the physics adapts to (s).
    pub max_period_s: f64,
}

impl Default for TwoLoopConfig {
    fn default() -> Self {
        Self {
            threads: 1,
            stall_timeout_s: 0.1,
            period_s: 0.005,
            max_period_s: 0.04,
        }
    }
}

impl TwoLoopConfig {
    /// The longest time step a physics step takes (s): one that follows a
    /// late step covers the time since that one started, up to twice the
    /// longest period (and its solver is prepared for that range).
    pub fn longest_step_s(&self) -> f64 {
        2.0 * self.max_period_s
    }

    /// Threads of the physics step by default: two (the physics thread and
    /// a worker; the haptic thread mostly sleeps between its ticks), one on
    /// a one-core machine. `hapticell run scenarios/bench/liver-smooth-1khz.toml
    /// --threads N` reports the physics' rate for each.
    pub fn default_threads() -> usize {
        std::thread::available_parallelism().map_or(1, |n| n.get().min(2))
    }
}

/// The adaptive physics period over the longest recent step time.
pub const PERIOD_MARGIN: f64 = 1.25;

/// A model and the reset epoch it was made in.
#[derive(Debug, Clone, Copy, Default)]
struct Published {
    epoch: u64,
    model: ContactModel,
}

/// What the two threads share besides the buffers.
#[derive(Debug, Default)]
struct Shared {
    stop: AtomicBool,
    /// Resets asked for by the haptic side.
    reset_epoch: AtomicU64,
    /// The physics thread holds still while set.
    paused: AtomicBool,
}

/// The physics thread's account of itself.
#[derive(Debug, Clone, Serialize)]
pub struct PhysicsReport {
    /// Physics steps done.
    pub steps: u64,
    /// Steps per second of wall time.
    pub rate_hz: f64,
    /// Wall time of a step (us).
    pub step_us: Percentiles,
    /// Steps whose solve stopped short of its tolerance.
    pub unconverged_steps: u64,
    /// Steps that ended after their period (the tissue fell behind real
    /// time).
    pub late_steps: u64,
    /// The physics' period (s): p50 and max over the steps.
    pub period_s: PeriodStats,
    /// Threads of the step.
    pub threads: usize,
}

/// The adaptive period's record (s).
#[derive(Debug, Clone, Copy, Serialize, Default)]
pub struct PeriodStats {
    /// The period at the start.
    pub start: f64,
    /// The period at the end.
    pub end: f64,
    /// The largest period used.
    pub max: f64,
    /// Times the period changed.
    pub changes: u64,
}

/// A handle on the physics thread ([`TwoLoopSim::control`]).
#[derive(Debug, Clone)]
pub struct PhysicsControl {
    shared: Arc<Shared>,
}

impl PhysicsControl {
    /// Holds the physics thread still (after the step it is in) while
    /// `paused`: a stalled physics, for tests and demonstrations of the
    /// watchdog.
    pub fn pause(&self, paused: bool) {
        self.shared.paused.store(paused, Ordering::Release);
    }
}

/// The haptic side of the two loops, as the runtime's simulation.
pub struct TwoLoopSim {
    renderer: ForceRenderer,
    models: Reader<Published>,
    tool: Writer<ToolSample>,
    field: std::cell::RefCell<Reader<Vec<f32>>>,
    shared: Arc<Shared>,
    thread: Option<JoinHandle<PhysicsReport>>,
    epoch: u64,
    stall_ticks: u64,
    ever_model: bool,
    age: Histogram,
    nodes: usize,
    label: String,
    last_stage_times: StageTimes,
    report: Option<PhysicsReport>,
    config: TwoLoopConfig,
    /// Material changes for the physics thread.
    materials: Sender<(u16, Material)>,
    /// Held cells, indentation (m) and fault of the last tick.
    last_contact: (usize, f64, Option<Fault>),
}

impl std::fmt::Debug for TwoLoopSim {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("TwoLoopSim")
            .field("label", &self.label)
            .field("nodes", &self.nodes)
            .field("config", &self.config)
            .finish_non_exhaustive()
    }
}

/// Why the two loops could not start.
#[derive(Debug, thiserror::Error)]
pub enum TwoLoopError {
    /// The worker pool.
    #[error(transparent)]
    Pool(#[from] PoolError),
    /// A setting out of range.
    #[error("two loops: {0}")]
    Config(&'static str),
    /// The physics thread could not be spawned.
    #[error("two loops: cannot start the physics thread: {0}")]
    Spawn(std::io::Error),
}

impl TwoLoopSim {
    /// Starts the physics thread on `scene` (its scenario's constraints
    /// and loads set; a reset restores the loads it holds now) and returns
    /// the haptic side. `tick_s` is the haptic period (s), for the stall
    /// timeout in ticks.
    pub fn start<T: Real>(
        mut scene: HapticScene<T>,
        label: impl Into<String>,
        config: TwoLoopConfig,
        tick_s: f64,
    ) -> Result<Self, TwoLoopError> {
        if !(config.stall_timeout_s.is_finite() && config.stall_timeout_s > 0.0) {
            return Err(TwoLoopError::Config(
                "the stall timeout must be a positive number of seconds",
            ));
        }
        if !(config.period_s.is_finite()
            && config.period_s > 0.0
            && config.max_period_s >= config.period_s
            && config.max_period_s.is_finite())
        {
            return Err(TwoLoopError::Config(
                "the physics period must be a positive number of seconds",
            ));
        }
        if !(tick_s.is_finite() && tick_s > 0.0) {
            return Err(TwoLoopError::Config("the haptic period must be positive"));
        }
        let pool = if config.threads > 1 {
            let pool = Arc::new(Pool::new(config.threads)?);
            scene.cnn_mut().set_executor(ExecHandle(pool.clone()));
            Some(pool)
        } else {
            None
        };
        prepare(&mut scene, &config);
        let renderer = ForceRenderer::for_scene(&scene);
        let nodes = scene.cnn().cell_count();
        let rest_loads = RestLoads::of(scene.cnn());
        let (model_w, models) = triple::triple_buffer(Published::default());
        let (tool, tool_r) = triple::triple_buffer(ToolSample::NONE);
        let (field_w, field) = triple::triple_buffer(vec![0.0f32; 3 * nodes]);
        let shared = Arc::new(Shared::default());
        let physics = PhysicsSide::new(scene);
        let (materials, materials_r) = channel();
        let sh = shared.clone();
        let threads = config.threads;
        let thread = std::thread::Builder::new()
            .name("hapticell-physics".into())
            .spawn(move || {
                physics_loop(PhysicsLoop {
                    physics,
                    pool,
                    models: model_w,
                    tool: tool_r,
                    field: field_w,
                    shared: sh,
                    rest_loads,
                    materials: materials_r,
                    config,
                    threads,
                })
            })
            .map_err(TwoLoopError::Spawn)?;
        Ok(Self {
            renderer,
            models,
            tool,
            field: std::cell::RefCell::new(field),
            shared,
            thread: Some(thread),
            epoch: 0,
            stall_ticks: (config.stall_timeout_s / tick_s).ceil().max(1.0) as u64,
            ever_model: false,
            age: Histogram::new(),
            nodes,
            label: label.into(),
            last_stage_times: StageTimes::default(),
            report: None,
            config,
            materials,
            last_contact: (0, 0.0, None),
        })
    }

    /// A handle on the physics thread that stays valid after the
    /// simulation is handed to the runtime.
    pub fn control(&self) -> PhysicsControl {
        PhysicsControl {
            shared: self.shared.clone(),
        }
    }

    /// Stops the physics thread (if running) and returns its report.
    pub fn stop_physics(&mut self) -> Option<PhysicsReport> {
        if let Some(t) = self.thread.take() {
            self.shared.stop.store(true, Ordering::Release);
            if let Ok(report) = t.join() {
                self.report = Some(report);
            }
        }
        self.report.clone()
    }
}

impl Drop for TwoLoopSim {
    fn drop(&mut self) {
        self.stop_physics();
    }
}

impl Simulation for TwoLoopSim {
    fn tick(&mut self, input: &DeviceInput, dt_s: f64) -> SimOutput {
        let p = *self.models.read();
        if p.epoch == self.epoch && p.model.step != 0 {
            self.renderer.set_model(&p.model);
            self.ever_model = true;
        }
        let out: TickOutput = self.renderer.tick(input.position_m, dt_s);
        // The tool centre for the physics' next step.
        *self.tool.write() = self.renderer.tool_sample();
        self.tool.publish();
        let age = self.renderer.model_age_ticks();
        // In thousandths of a tick, so that the histogram's microsecond
        // summary reads in ticks.
        self.age.record(age.saturating_mul(1000));
        let stalled = self.ever_model && age > self.stall_ticks;
        self.last_stage_times = out.stage_times;
        self.last_contact = (out.contacts, out.indentation_m, out.fault);
        SimOutput {
            force_n: out.force_n,
            contact: out.contact,
            tool_m: out.tool_center_m,
            fault: out.fault.is_some(),
            stalled,
        }
    }

    fn reset(&mut self) {
        self.renderer.reset();
        self.epoch += 1;
        self.ever_model = false;
        self.shared.reset_epoch.store(self.epoch, Ordering::Release);
    }

    fn nodes(&self) -> usize {
        self.nodes
    }

    fn name(&self) -> String {
        self.label.clone()
    }

    fn field_len(&self) -> usize {
        3 * self.nodes
    }

    /// The displacements of the physics' last step (published by it after
    /// every step).
    fn write_field(&self, out: &mut [f32]) {
        let mut r = self.field.borrow_mut();
        let f = r.read();
        if f.len() == out.len() {
            out.copy_from_slice(f);
        }
    }

    fn stage_times(&self) -> Option<StageTimes> {
        Some(self.last_stage_times)
    }

    fn physics_report(&mut self) -> Option<PhysicsReport> {
        self.stop_physics()
    }

    fn model_age_ticks(&self) -> Option<Percentiles> {
        Some(self.age.summary_us())
    }

    fn tissue(&self) -> Option<TissueState> {
        let (contacts, indentation_m, fault) = self.last_contact;
        Some(TissueState {
            contacts,
            indentation_m,
            metrics: *self.renderer.metrics(),
            fault,
        })
    }

    /// Queued for the physics thread, which applies it before its next
    /// step (and builds the solver's hierarchy again: the stall timeout
    /// may ramp the force out meanwhile on a large model).
    fn set_material(&mut self, id: u16, material: Material) -> bool {
        self.materials.send((id, material)).is_ok()
    }

    fn reset_metrics(&mut self) {
        self.renderer.reset_metrics();
    }
}

/// Readies `scene`'s solver for the physics steps of `config`: the
/// multigrid hierarchy takes many operator applications to build, so it
/// is built here, not in the steps the stall timeout watches.
fn prepare<T: Real>(scene: &mut HapticScene<T>, config: &TwoLoopConfig) {
    if scene.config().solve.method == Method::MgCg {
        scene
            .cnn_mut()
            .prepare_mgcg(config.period_s, config.longest_step_s());
    }
}

/// What the physics thread owns.
struct PhysicsLoop<T: Real> {
    physics: PhysicsSide<T>,
    pool: Option<Arc<Pool>>,
    models: Writer<Published>,
    tool: Reader<ToolSample>,
    field: Writer<Vec<f32>>,
    shared: Arc<Shared>,
    rest_loads: RestLoads,
    materials: Receiver<(u16, Material)>,
    config: TwoLoopConfig,
    threads: usize,
}

fn physics_loop<T: Real>(mut p: PhysicsLoop<T>) -> PhysicsReport {
    let mut hist = Histogram::new();
    let (mut steps, mut unconverged, mut late, mut epoch) = (0u64, 0u64, 0u64, 0u64);
    let started = Instant::now();
    let mut period = AdaptivePeriod::new(p.config.period_s);
    let mut next_start: Option<Instant> = None;
    let mut last_t0 = started;
    let mut out = TickOutput::default();
    while !p.shared.stop.load(Ordering::Acquire) {
        if apply_requests(&mut p, &mut epoch) {
            next_start = None;
        }
        if p.shared.paused.load(Ordering::Acquire) {
            std::thread::sleep(Duration::from_micros(200));
            next_start = None;
            continue;
        }
        if let Some(at) = next_start {
            // Early: wait for the period's end (short sleeps, so a stop or
            // reset is seen).
            loop {
                let now = Instant::now();
                if now >= at || p.shared.stop.load(Ordering::Acquire) {
                    break;
                }
                std::thread::sleep((at - now).min(Duration::from_millis(2)));
            }
        }
        // The tool where it is now, after the wait.
        let c = *p.tool.read();
        if !c.center_m.iter().all(|x| x.is_finite()) {
            // No haptic tick yet.
            std::thread::sleep(Duration::from_micros(200));
            continue;
        }
        let t0 = Instant::now();
        // The tissue's clock keeps real time: a step covers the time since
        // the last one started, its period or, after a late step, longer
        // (module docs, "Time").
        let planned = period.period_s;
        let dt = match next_start {
            Some(_) => (t0 - last_t0)
                .as_secs_f64()
                .clamp(p.config.period_s, p.config.longest_step_s()),
            None => planned,
        };
        last_t0 = t0;
        if let Some(pool) = &p.pool {
            pool.wake();
        }
        let mut model = p.physics.step(c, dt, &mut out);
        if out.solve.saturated > 0 && model.fault.is_none() {
            // A runaway clamped by the output saturation.
            model.fault = Some(Fault::NonFiniteState);
        }
        if !out.solve.converged {
            unconverged += 1;
        }
        *p.models.write() = Published { epoch, model };
        p.models.publish();
        crate::scene::copy_field(p.physics.cnn(), p.field.write());
        p.field.publish();
        steps += 1;
        let end = Instant::now();
        let took = (end - t0).as_secs_f64();
        hist.record((end - t0).as_nanos() as u64);
        if took > planned {
            late += 1;
        }
        period.after_step(took, &p.config);
        // This step's period ends at t0 + dt (the wait above put t0 at or
        // after the last period's end); a late step starts the next at once.
        next_start = Some((t0 + Duration::from_secs_f64(planned)).max(end));
        if model.fault.is_some() {
            // Wait for the haptic side's reset before stepping a latched
            // scene again.
            while !p.shared.stop.load(Ordering::Acquire)
                && p.shared.reset_epoch.load(Ordering::Acquire) == epoch
            {
                std::thread::sleep(Duration::from_micros(200));
            }
        }
    }
    let wall = started.elapsed().as_secs_f64();
    PhysicsReport {
        steps,
        rate_hz: steps as f64 / wall.max(1e-9),
        step_us: hist.summary_us(),
        unconverged_steps: unconverged,
        late_steps: late,
        period_s: PeriodStats {
            end: period.period_s,
            ..period.stats
        },
        threads: p.threads,
    }
}

/// The haptic side's requests, before a step: a reset (the network back
/// to rest with its loads; returns `true`) and new materials.
fn apply_requests<T: Real>(p: &mut PhysicsLoop<T>, epoch: &mut u64) -> bool {
    let want = p.shared.reset_epoch.load(Ordering::Acquire);
    let reset = want != *epoch;
    if reset {
        *epoch = want;
        p.physics.reset();
        p.rest_loads.restore(p.physics.scene_mut().cnn_mut());
    }
    let mut changed = false;
    while let Ok((id, m)) = p.materials.try_recv() {
        changed |= p.physics.scene_mut().cnn_mut().set_material(id, m).is_ok();
    }
    if changed {
        prepare(p.physics.scene_mut(), &p.config);
    }
    reset
}

/// The physics' period and its record (module docs, "Time").
struct AdaptivePeriod {
    /// The period of the next step (s).
    period_s: f64,
    stats: PeriodStats,
    /// The last steps' wall times (s), a ring.
    recent: [f64; 16],
    steps: usize,
}

impl AdaptivePeriod {
    fn new(period_s: f64) -> Self {
        Self {
            period_s,
            stats: PeriodStats {
                start: period_s,
                end: period_s,
                max: period_s,
                changes: 0,
            },
            recent: [0.0; 16],
            steps: 0,
        }
    }

    /// Takes a step's wall time `took` (s) and sets the next period:
    /// [`PERIOD_MARGIN`] times the longest recent step, within the
    /// configured range, changed when the step ran late or the target
    /// moved by a fifth.
    fn after_step(&mut self, took: f64, config: &TwoLoopConfig) {
        self.steps += 1;
        let n = self.recent.len();
        self.recent[self.steps % n] = took;
        let longest = self.recent.iter().copied().fold(0.0, f64::max);
        let period_s = self.period_s;
        let target = (PERIOD_MARGIN * longest).clamp(config.period_s, config.max_period_s);
        let next = if took > period_s || (target - period_s).abs() > 0.2 * period_s {
            target.max(took.min(config.max_period_s))
        } else {
            period_s
        };
        if next != period_s {
            self.period_s = next;
            self.stats.changes += 1;
            self.stats.max = self.stats.max.max(next);
        }
    }
}
