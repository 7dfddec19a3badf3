//! The viewer's side of the haptic loop, on `hapticell_rt`: the runtime's
//! haptic thread steps a [`ViewerSim`] (the haptic scene on the two loops
//! of `hapticell run`, or single-rate, behind the tool's motion limiter
//! and a mailbox for live material changes) with the `virtual` device that
//! the mouse moves. The viewer only reads the runtime's lock-free
//! snapshots (tool, displacement field) and the sim's own triple buffer
//! (contacts, session metrics, tick times); it never blocks the haptic
//! thread.

use std::sync::mpsc::{Receiver, Sender, channel};

use web_time::Instant;

use hapticell_core::haptics::timing::StageTimes;
use hapticell_core::haptics::{Fault, SessionMetrics};
use hapticell_core::{Material, NodeId};
use hapticell_rt::device::{Device, DeviceInput};
#[cfg(not(target_arch = "wasm32"))]
use hapticell_rt::device::{DeviceSpec, VirtualDevice, VirtualHandle};
#[cfg(not(target_arch = "wasm32"))]
use hapticell_rt::runtime::{FieldSnapshot, RunConfig, Running};
use hapticell_rt::safety::{FLAG_DEVICE_OK, SafetyConfig, TickInput, TickLogic, TickOutcome};
use hapticell_rt::session;
use hapticell_rt::stats::Percentiles;
use hapticell_rt::triple::{Reader, Writer, triple_buffer};
use hapticell_rt::two_loop::{PhysicsReport, TwoLoopConfig};
use hapticell_rt::{SimOutput, Simulation, TissueState};

use crate::Setup;

/// How the viewer's haptic scene is stepped against the haptic tick.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Loops {
    /// A physics thread steps the network (f32, multigrid-preconditioned
    /// CG) and the tick renders its contact model (`hapticell_rt::two_loop`).
    #[default]
    Two,
    /// Every tick steps the whole network (f64, [`crate::SOLVE_ITERATIONS`]
    /// CG iterations): only coarse models keep 1 kHz.
    SingleRate,
    /// The two loops' algorithm in simulated time, stepped in the viewer's
    /// own frames (no threads: the web build): a physics step every
    /// `period_ticks` ticks (`hapticell_rt::two_rate`).
    Stepped {
        /// Haptic ticks per physics step.
        period_ticks: u32,
    },
}

/// Tick times kept for the rolling compute percentile (about 1 s at 1 kHz).
pub const TICK_RING: usize = 1024;

/// Loop rates as the viewer sees them.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct LoopStats {
    /// Target rate (Hz).
    pub rate_hz: f64,
    /// Ticks per second of wall time over the last second or so (Hz).
    pub achieved_hz: f64,
    /// 99th percentile of the scene's tick compute time over the last
    /// [`TICK_RING`] ticks (us).
    pub compute_p99_us: f64,
    /// Largest of those (us).
    pub compute_max_us: f64,
    /// Overrun ticks the runtime counted since the start.
    pub overruns: u64,
    /// Ticks since the start.
    pub ticks: u64,
    /// Physics steps per second of wall time, where the viewer steps the
    /// scene in its frames (Hz; 0 otherwise).
    pub physics_hz: f64,
    /// Simulated time over wall time, where the viewer steps the scene in
    /// its frames (1: real time; 0 otherwise).
    pub sim_time_ratio: f64,
}

/// The latest state of the haptic loop, assembled by [`HapticSession::latest`].
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Frame {
    /// Simulated time (s).
    pub t_s: f64,
    /// Tool centre as the haptic thread has it (m).
    pub tool_m: [f64; 3],
    /// Force sent to the device (N), after the runtime's safety stage.
    pub force_n: [f64; 3],
    /// Whether the tool touches the tissue.
    pub contact: bool,
    /// Held cells.
    pub contacts: usize,
    /// Indentation depth (m).
    pub indentation_m: f64,
    /// Displacement of the probe node (m).
    pub probe_u_m: [f64; 3],
    /// Displacements over the padded lattice (m).
    pub u_m: Vec<[f32; 3]>,
    /// The scene's session metrics.
    pub metrics: Option<SessionMetrics>,
    /// Loop rates.
    pub stats: LoopStats,
    /// A fault latched by the scene.
    pub fault: Option<Fault>,
}

/// A request to the haptic thread, applied at the start of its next tick.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Command {
    /// Replace material `id` (live material controls). Rebuilding the
    /// templates allocates: this tick may overrun, once.
    SetMaterial(u16, Material),
    /// Back to rest: displacements, contacts, faults and metrics.
    Reset,
}

/// What the sim publishes after each tick besides the runtime's snapshots.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Extras {
    /// The tissue after the tick (contacts, indentation, session metrics,
    /// a latched fault).
    pub tissue: Option<TissueState>,
    /// Ticks done.
    pub ticks: u64,
    /// Compute time of the last [`TICK_RING`] ticks (us), ring indexed by
    /// tick number.
    pub tick_us: [f32; TICK_RING],
}

/// Fastest the tool follows the device in the viewer (m/s): a hand moves
/// a haptic stylus at up to about this speed.
pub const TOOL_MAX_SPEED_M_S: f64 = 0.3;

/// Largest acceleration of the tool following the device (m/s^2).
pub const TOOL_MAX_ACCEL_M_S2: f64 = 6.0;

/// The tool's motion on the haptic thread: it follows the device position
/// at a bounded speed and acceleration, stopping on the device position
/// without overshoot.
///
/// The mouse (or a replay, or a scripted press) sets the virtual device
/// once per drawn frame, so at a few frames per second the device position
/// jumps by centimetres from one haptic tick to the next. A held cell is
/// carried with the tool within one tick, and the dynamic step gives it the
/// whole jump as one tick's velocity (metres per second on a coarse model's
/// kilogram nodes); when the jump stops, its inertia pulls away from the
/// tool, the no-sticking rule released it, and the tool lost contact even
/// though it was pressed in (the haptic scene's minimum hold of newly
/// engaged cells now also prevents that). `simulate` moves the tool along
/// its path at the path's speed every tick. The limiter gives the haptic
/// scene that kind of motion whatever the frame rate: a bounded tool speed
/// and no step in the tool position, hence in the force.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ToolLimiter {
    /// Speed limit (m/s).
    pub max_speed_m_s: f64,
    /// Acceleration limit (m/s^2).
    pub max_accel_m_s2: f64,
    position_m: [f64; 3],
    velocity_m_s: [f64; 3],
}

impl ToolLimiter {
    /// A limiter at rest at `position_m` with the default limits
    /// ([`TOOL_MAX_SPEED_M_S`], [`TOOL_MAX_ACCEL_M_S2`]).
    pub fn new(position_m: [f64; 3]) -> Self {
        Self::with_limits(position_m, TOOL_MAX_SPEED_M_S, TOOL_MAX_ACCEL_M_S2)
    }

    /// A limiter at rest at `position_m` with the given limits (m/s, m/s^2;
    /// non-positive or non-finite limits disable the limiter: the tool is
    /// the device).
    pub fn with_limits(position_m: [f64; 3], max_speed_m_s: f64, max_accel_m_s2: f64) -> Self {
        Self {
            max_speed_m_s,
            max_accel_m_s2,
            position_m,
            velocity_m_s: [0.0; 3],
        }
    }

    /// The tool position (m).
    pub fn position_m(&self) -> [f64; 3] {
        self.position_m
    }

    /// The tool velocity (m/s).
    pub fn velocity_m_s(&self) -> [f64; 3] {
        self.velocity_m_s
    }

    /// Moves `dt_s` towards `target_m` and returns the new position (m). A
    /// non-finite target or time step is passed through unchanged (the
    /// scene turns it into a fault and zero force) and leaves the state.
    pub fn step(&mut self, target_m: [f64; 3], dt_s: f64) -> [f64; 3] {
        let (vmax, amax) = (self.max_speed_m_s, self.max_accel_m_s2);
        if !(target_m.iter().all(|x| x.is_finite()) && dt_s.is_finite() && dt_s > 0.0) {
            return target_m;
        }
        if !(vmax.is_finite() && vmax > 0.0 && amax.is_finite() && amax > 0.0) {
            self.position_m = target_m;
            self.velocity_m_s = [0.0; 3];
            return target_m;
        }
        let d: [f64; 3] = std::array::from_fn(|a| target_m[a] - self.position_m[a]);
        let dist = norm(d);
        let speed = norm(self.velocity_m_s);
        if dist <= amax * dt_s * dt_s && speed <= amax * dt_s {
            // Within one tick's reach of stopping on the target.
            self.position_m = target_m;
            self.velocity_m_s = [0.0; 3];
            return target_m;
        }
        // The speed to have towards the target: the limit, the speed from
        // which the tool can still stop on it (v^2 = 2 a s, less half a
        // tick of braking for the discrete steps), and no more than reaches
        // it within this tick.
        let brake = ((2.0 * amax * dist).sqrt() - 0.5 * amax * dt_s).max(0.0);
        let want = vmax.min(brake).min(dist / dt_s);
        let v_des: [f64; 3] = std::array::from_fn(|a| d[a] / dist.max(f64::MIN_POSITIVE) * want);
        let dv: [f64; 3] = std::array::from_fn(|a| v_des[a] - self.velocity_m_s[a]);
        let dv_len = norm(dv);
        let k = if dv_len > amax * dt_s {
            amax * dt_s / dv_len
        } else {
            1.0
        };
        for ((v, p), dv) in self
            .velocity_m_s
            .iter_mut()
            .zip(self.position_m.iter_mut())
            .zip(dv)
        {
            *v += dv * k;
            *p += *v * dt_s;
        }
        self.position_m
    }
}

fn norm(v: [f64; 3]) -> f64 {
    (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt()
}

/// The simulation the runtime steps for the viewer: a haptic scene's
/// simulation (the two loops or single-rate) with the device position
/// passed through the tool's [`ToolLimiter`], commands from the viewer
/// applied at the start of a tick, and [`Extras`] published after it.
pub struct ViewerSim {
    inner: Box<dyn Simulation>,
    commands: Receiver<Command>,
    extras: Writer<Extras>,
    limiter: ToolLimiter,
    ring: [f32; TICK_RING],
    ticks: u64,
}

impl ViewerSim {
    /// The viewer's sim over `inner`, the tool following the device
    /// through `limiter`; with the sender of its commands and the reader
    /// of its extras.
    pub fn new(
        inner: Box<dyn Simulation>,
        limiter: ToolLimiter,
    ) -> (Self, Sender<Command>, Reader<Extras>) {
        let (tx, rx) = channel();
        let init = Extras {
            tissue: inner.tissue(),
            ticks: 0,
            tick_us: [0.0; TICK_RING],
        };
        let (extras_w, extras_r) = triple_buffer(init);
        (
            Self {
                inner,
                commands: rx,
                extras: extras_w,
                limiter,
                ring: [0.0; TICK_RING],
                ticks: 0,
            },
            tx,
            extras_r,
        )
    }

    /// The tool's motion limiter.
    pub fn limiter(&self) -> &ToolLimiter {
        &self.limiter
    }
}

impl Simulation for ViewerSim {
    fn tick(&mut self, input: &DeviceInput, dt_s: f64) -> SimOutput {
        let t0 = Instant::now();
        while let Ok(c) = self.commands.try_recv() {
            match c {
                Command::SetMaterial(id, m) => {
                    self.inner.set_material(id, m);
                }
                Command::Reset => {
                    self.inner.reset();
                    self.inner.reset_metrics();
                }
            }
        }
        let tool = DeviceInput {
            position_m: self.limiter.step(input.position_m, dt_s),
            velocity_m_s: self.limiter.velocity_m_s(),
            ..*input
        };
        let out = self.inner.tick(&tool, dt_s);
        self.ring[(self.ticks % TICK_RING as u64) as usize] = t0.elapsed().as_secs_f32() * 1e6;
        self.ticks += 1;
        let e = self.extras.write();
        e.tissue = self.inner.tissue();
        e.ticks = self.ticks;
        e.tick_us = self.ring;
        self.extras.publish();
        out
    }

    fn reset(&mut self) {
        self.inner.reset();
    }

    fn nodes(&self) -> usize {
        self.inner.nodes()
    }

    fn name(&self) -> String {
        format!("viewer: {}", self.inner.name())
    }

    fn field_len(&self) -> usize {
        self.inner.field_len()
    }

    fn write_field(&self, out: &mut [f32]) {
        self.inner.write_field(out);
    }

    fn stage_times(&self) -> Option<StageTimes> {
        self.inner.stage_times()
    }

    fn physics_report(&mut self) -> Option<PhysicsReport> {
        self.inner.physics_report()
    }

    fn model_age_ticks(&self) -> Option<Percentiles> {
        self.inner.model_age_ticks()
    }

    fn tissue(&self) -> Option<TissueState> {
        self.inner.tissue()
    }
}

/// The simulation of `setup`'s haptic scene on `loops`, for a haptic tick
/// of `tick_s` (s), assembled as `hapticell run` assembles its own
/// (`hapticell_rt::session`): the two loops on an f32 copy of the network,
/// single-rate in f64 with [`crate::SOLVE_ITERATIONS`] per tick.
pub fn scene_sim(
    setup: &Setup,
    loops: Loops,
    tick_s: f64,
    scene_offset_m: [f64; 3],
) -> Result<Box<dyn Simulation>, String> {
    let err = |e: &dyn std::fmt::Display| e.to_string();
    let label = setup.label.as_str();
    let spec = |iterations| {
        let mut spec = setup.scene_spec(iterations);
        spec.scene_offset_m = scene_offset_m;
        spec
    };
    match loops {
        Loops::Two => {
            let loops = session::Loops::Two {
                config: TwoLoopConfig::default(),
                tick_s,
            };
            let spec = spec(loops.iterations(crate::SOLVE_ITERATIONS));
            let cnn = setup.cnn.converted::<f32>().map_err(|e| err(&e))?;
            session::simulation(cnn, &spec, label, loops).map_err(|e| err(&e))
        }
        Loops::SingleRate => {
            let loops = session::Loops::SingleRate { threads: 1 };
            let spec = spec(loops.iterations(crate::SOLVE_ITERATIONS));
            session::simulation(setup.cnn.clone(), &spec, label, loops).map_err(|e| err(&e))
        }
        Loops::Stepped { period_ticks } => {
            let loops = session::Loops::Simulated { period_ticks };
            let spec = spec(loops.iterations(crate::SOLVE_ITERATIONS));
            let cnn = setup.cnn.converted::<f32>().map_err(|e| err(&e))?;
            session::simulation(cnn, &spec, label, loops).map_err(|e| err(&e))
        }
    }
}

/// Ticks the frame-stepped loop runs at most per drawn frame: a frame
/// that came late (a hidden browser tab, a stall) does not make the next
/// one try to catch up with more than this much simulated time.
pub const MAX_TICKS_PER_FRAME: u32 = 100;

/// Wall time the frame-stepped loop spends stepping per drawn frame at
/// most (ms); what does not fit is dropped and the tissue's clock falls
/// behind the wall clock ([`SteppedLoop::sim_time_ratio`]).
pub const STEP_BUDGET_MS: f64 = 40.0;

/// The haptic loop stepped in the viewer's own frames, for a viewer
/// without threads (the web build): each frame runs the ticks of the wall
/// time since the last frame (at most [`MAX_TICKS_PER_FRAME`] and
/// [`STEP_BUDGET_MS`]), each one the runtime's tick without the device's
/// I/O: the simulation and the safety stage ([`TickLogic`]).
pub struct SteppedLoop {
    logic: TickLogic,
    dt_s: f64,
    tick: u64,
    target_m: [f64; 3],
    last: TickOutcome,
    field: Vec<f32>,
    last_wall: Option<Instant>,
    /// Wall time not yet turned into ticks (s).
    carry_s: f64,
    /// Simulated and wall time since the start (s).
    sim_s: f64,
    wall_s: f64,
    /// Ticks dropped because a frame's budget ran out.
    dropped: u64,
    period_ticks: u32,
}

impl SteppedLoop {
    fn new(sim: ViewerSim, rate_hz: f64, tool_start_m: [f64; 3], period_ticks: u32) -> Self {
        let field = vec![0.0; sim.field_len()];
        let dt_s = 1.0 / rate_hz;
        Self {
            logic: TickLogic::new(Box::new(sim), SafetyConfig::default(), dt_s),
            dt_s,
            tick: 0,
            target_m: tool_start_m,
            last: TickOutcome {
                tool_m: tool_start_m,
                ..TickOutcome::default()
            },
            field,
            last_wall: None,
            carry_s: 0.0,
            sim_s: 0.0,
            wall_s: 0.0,
            dropped: 0,
            period_ticks,
        }
    }

    /// Runs the ticks of the wall time since the last call.
    fn advance(&mut self) {
        let now = Instant::now();
        let wall = self
            .last_wall
            .replace(now)
            .map_or(0.0, |t| (now - t).as_secs_f64());
        self.wall_s += wall;
        self.carry_s += wall;
        let mut n = (self.carry_s / self.dt_s).floor();
        self.carry_s -= n * self.dt_s;
        if n > f64::from(MAX_TICKS_PER_FRAME) {
            self.dropped += (n as u64).saturating_sub(u64::from(MAX_TICKS_PER_FRAME));
            n = f64::from(MAX_TICKS_PER_FRAME);
        }
        for i in 0..n as u32 {
            if now.elapsed().as_secs_f64() * 1e3 > STEP_BUDGET_MS {
                self.dropped += u64::from(n as u32 - i);
                break;
            }
            let input = TickInput {
                tick: self.tick,
                device: DeviceInput {
                    position_m: self.target_m,
                    ..DeviceInput::default()
                },
                flags: FLAG_DEVICE_OK,
            };
            self.last = self.logic.step(&input);
            self.tick += 1;
            self.sim_s += self.dt_s;
        }
        self.logic.sim().write_field(&mut self.field);
    }

    /// Simulated time over wall time since the start (1: the tissue keeps
    /// real time).
    pub fn sim_time_ratio(&self) -> f64 {
        if self.wall_s > 0.0 {
            self.sim_s / self.wall_s
        } else {
            1.0
        }
    }

    /// Physics steps per second of wall time (Hz): one every
    /// `period_ticks` ticks of simulated time.
    pub fn physics_hz(&self) -> f64 {
        if self.wall_s > 0.0 {
            (self.tick / u64::from(self.period_ticks.max(1))) as f64 / self.wall_s
        } else {
            0.0
        }
    }
}

/// How the viewer's haptic loop runs (one per viewer: its size does not
/// matter).
#[allow(clippy::large_enum_variant)]
enum Backend {
    /// The runtime's haptic thread.
    #[cfg(not(target_arch = "wasm32"))]
    Thread {
        running: Option<Running>,
        field: Option<Reader<FieldSnapshot>>,
        device: VirtualHandle,
    },
    /// In the viewer's frames.
    Stepped(Box<SteppedLoop>),
}

/// The running haptic loop, as the viewer sees it.
pub struct HapticSession {
    backend: Backend,
    extras: Reader<Extras>,
    commands: Sender<Command>,
    latest: Frame,
    rate_hz: f64,
    window: (Instant, u64),
    achieved_hz: f64,
    scratch: Vec<f32>,
    /// The padded index of each cell, in the order of the field snapshot.
    cells: Vec<u32>,
    probe: NodeId,
}

impl HapticSession {
    /// Starts the runtime's haptic thread at `rate_hz` on `setup`'s haptic
    /// scene stepped as `loops` says, with a virtual device at the setup's
    /// tool start, recording its probe's displacement.
    pub fn start(setup: &Setup, loops: Loops, rate_hz: f64) -> Result<Self, String> {
        Self::start_with(setup, loops, rate_hz, None)
    }

    /// [`Self::start`] with `external` driving the tool instead of the
    /// virtual device: its positions (around zero) are offset to the
    /// setup's tool start and reach the scene as they come (no speed
    /// limit: the hand is the limit).
    pub fn start_with(
        setup: &Setup,
        loops: Loops,
        rate_hz: f64,
        external: Option<Box<dyn Device>>,
    ) -> Result<Self, String> {
        let tool_start_m = setup.tool_start_m;
        let offset = if external.is_some() {
            tool_start_m
        } else {
            [0.0; 3]
        };
        let inner = scene_sim(setup, loops, 1.0 / rate_hz, offset)?;
        let limiter = if external.is_some() {
            ToolLimiter::with_limits(tool_start_m, 0.0, 0.0)
        } else {
            ToolLimiter::new(tool_start_m)
        };
        let (sim, tx, extras_r) = ViewerSim::new(inner, limiter);
        let backend = match loops {
            Loops::Stepped { period_ticks } => {
                if external.is_some() {
                    return Err("a device needs the haptic thread: use the two loops".into());
                }
                Backend::Stepped(Box::new(SteppedLoop::new(
                    sim,
                    rate_hz,
                    tool_start_m,
                    period_ticks,
                )))
            }
            #[cfg(not(target_arch = "wasm32"))]
            Loops::Two | Loops::SingleRate => {
                let (virtual_device, handle) =
                    VirtualDevice::new(DeviceSpec::falcon(), tool_start_m);
                let device = external.unwrap_or_else(|| Box::new(virtual_device));
                let cfg = RunConfig {
                    rate_hz,
                    // 200 field snapshots a second at 1 kHz: enough for 60 fps.
                    field_every: ((rate_hz / 200.0).round() as u32).max(1),
                    ..RunConfig::default()
                };
                let mut running = hapticell_rt::start(Box::new(sim), device, cfg)
                    .map_err(|e| format!("cannot start the haptic thread: {e}"))?;
                let field = running.take_field_reader();
                Backend::Thread {
                    running: Some(running),
                    field,
                    device: handle,
                }
            }
            #[cfg(target_arch = "wasm32")]
            Loops::Two | Loops::SingleRate => {
                return Err("no threads here: the viewer steps the scene in its frames".into());
            }
        };
        let cnn = &setup.cnn;
        Ok(Self {
            backend,
            extras: extras_r,
            commands: tx,
            latest: Frame {
                u_m: vec![[0.0; 3]; cnn.lattice().len()],
                tool_m: tool_start_m,
                ..Frame::default()
            },
            rate_hz,
            window: (Instant::now(), 0),
            achieved_hz: 0.0,
            scratch: Vec::with_capacity(TICK_RING),
            cells: cnn.cells().map(|n| n.0).collect(),
            probe: setup.probe,
        })
    }

    /// Reads the latest snapshots (never waits) and returns them; a
    /// frame-stepped loop runs its ticks first.
    pub fn latest(&mut self) -> &Frame {
        let f = &mut self.latest;
        let field: Option<&[f32]> = match &mut self.backend {
            #[cfg(not(target_arch = "wasm32"))]
            Backend::Thread { running, field, .. } => {
                if let Some(r) = running.as_mut() {
                    let t = r.tool();
                    f.t_s = t.t_s;
                    f.tool_m = t.tool_m;
                    f.force_n = t.force_n;
                    f.contact = t.contact;
                    f.stats.overruns = t.overruns;
                    f.stats.ticks = t.ticks;
                }
                field.as_mut().map(|r| &r.read().displacement_m[..])
            }
            Backend::Stepped(s) => {
                s.advance();
                f.t_s = s.sim_s;
                f.tool_m = s.last.tool_m;
                f.force_n = s.last.force_n;
                f.contact = s.last.contact;
                f.stats.overruns = s.dropped;
                f.stats.ticks = s.tick;
                f.stats.physics_hz = s.physics_hz();
                f.stats.sim_time_ratio = s.sim_time_ratio();
                Some(&s.field[..])
            }
        };
        if let Some(field) = field {
            // Cells in order, onto the padded lattice the drawing indexes.
            for (&p, src) in self.cells.iter().zip(field.chunks_exact(3)) {
                if let Some(dst) = f.u_m.get_mut(p as usize) {
                    *dst = [src[0], src[1], src[2]];
                }
            }
        }
        let u = f.u_m.get(self.probe.index()).copied().unwrap_or([0.0; 3]);
        f.probe_u_m = u.map(f64::from);
        let e = self.extras.read();
        if let Some(t) = e.tissue {
            f.contacts = t.contacts;
            f.indentation_m = t.indentation_m;
            f.metrics = Some(t.metrics);
            f.fault = t.fault;
        }
        // The compute percentile over the ring's valid part.
        let n = (e.ticks as usize).min(TICK_RING);
        self.scratch.clear();
        self.scratch.extend_from_slice(&e.tick_us[..n]);
        if !self.scratch.is_empty() {
            let k = ((n as f64 * 0.99).ceil() as usize).clamp(1, n) - 1;
            let (_, p99, _) = self.scratch.select_nth_unstable_by(k, f32::total_cmp);
            f.stats.compute_p99_us = *p99 as f64;
            f.stats.compute_max_us = e.tick_us[..n].iter().copied().fold(0.0, f32::max) as f64;
        }
        // The achieved rate over windows of at least a second.
        let (t0, ticks0) = self.window;
        let dt = t0.elapsed().as_secs_f64();
        if dt >= 1.0 {
            self.achieved_hz = (f.stats.ticks.saturating_sub(ticks0)) as f64 / dt;
            self.window = (Instant::now(), f.stats.ticks);
        }
        f.stats.achieved_hz = self.achieved_hz;
        f.stats.rate_hz = self.rate_hz;
        &self.latest
    }

    /// Moves the virtual device (m).
    pub fn set_tool(&mut self, position_m: [f64; 3]) {
        match &mut self.backend {
            #[cfg(not(target_arch = "wasm32"))]
            Backend::Thread { device, .. } => device.set(position_m, [0.0; 3], 0),
            Backend::Stepped(s) => s.target_m = position_m,
        }
    }

    /// Sends a command to the haptic thread.
    pub fn send(&self, c: Command) {
        let _ = self.commands.send(c);
    }

    /// Stops the haptic loop (and the physics thread of the two loops).
    pub fn halt(&mut self) {
        match &mut self.backend {
            #[cfg(not(target_arch = "wasm32"))]
            Backend::Thread { .. } => {
                let _ = self.stop();
            }
            Backend::Stepped(_) => {}
        }
    }

    /// Stops the haptic thread (and the physics thread of the two loops)
    /// and returns the runtime's report and the physics' (`None` if it was
    /// stopped before, its thread failed, or the loop runs in the frames).
    #[cfg(not(target_arch = "wasm32"))]
    pub fn stop(&mut self) -> Option<(hapticell_rt::RunReport, Option<PhysicsReport>)> {
        let Backend::Thread { running, .. } = &mut self.backend else {
            return None;
        };
        let r = running.take()?;
        r.control().stop();
        let (report, mut sim) = r.join().ok()?;
        Some((report, sim.physics_report()))
    }
}

#[cfg(not(target_arch = "wasm32"))]
impl Drop for HapticSession {
    fn drop(&mut self) {
        if let Backend::Thread { running, .. } = &mut self.backend
            && let Some(r) = running.take()
        {
            r.control().stop();
            let _ = r.join();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use hapticell_core::haptics::{DeviceSpec as CoreDevice, HapticScene, SceneConfig};
    use hapticell_core::{Cnn, CnnParams, Components, Grid};
    use hapticell_rt::scene::SceneSim;

    #[test]
    fn limiter_reaches_the_target_within_its_limits_without_overshoot() {
        let dt = 1e-3;
        let mut l = ToolLimiter::new([0.0; 3]);
        let target = [0.05, 0.0, -0.02];
        let dist0 = norm(target);
        let (mut v_prev, mut reached) = ([0.0; 3], None);
        for tick in 0..2000 {
            let p = l.step(target, dt);
            let v = l.velocity_m_s();
            assert!(norm(v) <= TOOL_MAX_SPEED_M_S * (1.0 + 1e-9));
            let dv: [f64; 3] = std::array::from_fn(|a| v[a] - v_prev[a]);
            // The last tick snaps onto the target from below a tick's reach.
            if p != target {
                assert!(norm(dv) <= TOOL_MAX_ACCEL_M_S2 * dt * (1.0 + 1e-9));
            }
            v_prev = v;
            // Never past the target along the way to it.
            let along: f64 = (0..3).map(|a| p[a] * target[a]).sum::<f64>() / dist0;
            assert!(along <= dist0 + 1e-9, "overshoot at tick {tick}: {p:?}");
            if p == target && reached.is_none() {
                reached = Some(tick);
            }
        }
        // 5.4 cm at 0.3 m/s and 6 m/s^2: 0.23 s, plus ramps.
        let t = reached.expect("reached the target") as f64 * dt;
        assert!((0.18..0.5).contains(&t), "reached after {t} s");
        assert_eq!(l.velocity_m_s(), [0.0; 3]);
        // A non-finite target is passed through and leaves the state.
        let nan = [f64::NAN, 0.0, 0.0];
        assert!(l.step(nan, dt)[0].is_nan());
        assert_eq!(l.position_m(), target);
        // Disabled limits: the tool is the device.
        let mut off = ToolLimiter::with_limits([0.0; 3], 0.0, 0.0);
        assert_eq!(off.step([1.0, 2.0, 3.0], dt), [1.0, 2.0, 3.0]);
    }

    /// The example scenario's cube (1 x 1 x 0.5 m at h = 10 cm, Table 1
    /// Lame constants, bottom fixed) with a 3 cm Touch tool.
    fn coarse_cube_sim(limiter: ToolLimiter) -> (ViewerSim, Reader<Extras>) {
        let m = Material::from_lame(5586.0, 620.0, 1000.0, 100.0).unwrap();
        let grid = Grid::new_box([0.0; 3], 0.1, [10, 10, 5], m).unwrap();
        let mut cnn = Cnn::<f64>::new(grid, CnnParams::default()).unwrap();
        let cells: Vec<_> = cnn.cells().collect();
        for n in cells {
            if cnn.position(n)[2] <= 1e-9 {
                cnn.fix(n, Components::ALL, [0.0; 3]);
            }
        }
        let mut cfg = SceneConfig::new(0.03);
        cfg.device = CoreDevice::touch();
        cfg.solve.max_iterations = crate::SOLVE_ITERATIONS;
        let scene = HapticScene::new(cnn, cfg).unwrap();
        let (sim, _commands, extras) =
            ViewerSim::new(Box::new(SceneSim::new(scene, "cube")), limiter);
        (sim, extras)
    }

    /// A deep press driven as the viewer drives it at 2 fps: the device
    /// target jumps 1.5 cm every 500 ticks. With the limiter the tool stays
    /// in contact and renders the Touch's force cap, as `simulate` does on
    /// the same press. (Without it the held cell used to be flung off the
    /// tool and the contact lost; since the haptic scene's minimum hold of
    /// newly engaged cells the scene keeps contact either way, see
    /// `examples/coarse_press.rs`.)
    #[test]
    fn a_deep_press_at_two_frames_per_second_keeps_contact() {
        let start = [0.5, 0.5, 0.6];
        let (mut sim, mut extras) = coarse_cube_sim(ToolLimiter::new(start));
        let (frames, press_frames, ticks_per_frame) = (16, 10, 500);
        let mut last = None;
        for frame in 0..frames {
            let s = (frame as f64 / press_frames as f64).min(1.0);
            let input = DeviceInput {
                position_m: [start[0], start[1], start[2] - 0.15 * s],
                ..DeviceInput::default()
            };
            for _ in 0..ticks_per_frame {
                last = Some(sim.tick(&input, 1e-3));
            }
        }
        let out = last.unwrap();
        assert!(out.contact, "{out:?}");
        assert!(!out.fault);
        let f = norm(out.force_n);
        assert!(f > 1.0, "force {f} N");
        let tissue = extras.read().tissue.expect("a tissue");
        assert!(tissue.contacts >= 1, "{tissue:?}");
        // The tool is where the device is once it has caught up.
        assert!((sim.limiter().position_m()[2] - (start[2] - 0.15)).abs() < 1e-9);
    }

    /// The viewer's haptic thread on the demo with the tool at its start,
    /// on either loops: the published displacement field, the probe and
    /// the force stay exactly zero.
    #[test]
    fn the_demo_stays_at_rest_on_the_haptic_thread() {
        for (loops, h) in [
            (Loops::Two, crate::setup::DEMO_SPACING_M),
            (Loops::SingleRate, 0.015),
        ] {
            demo_at_rest(loops, h);
        }
    }

    /// A press of the demo through the viewer's session on the two loops:
    /// the tool touches, the force rises, the probe under it moves down,
    /// and a material ten times stiffer sent while it holds raises the
    /// force.
    #[test]
    fn the_demo_pressed_on_two_loops_pushes_back_and_takes_a_new_material() {
        let setup = crate::Setup::demo_with(0.01).unwrap();
        let mut s = HapticSession::start(&setup, Loops::Two, 1000.0).unwrap();
        let [x, y, z0] = setup.tool_start_m;
        let z1 = setup.press_to_m[2];
        let t0 = Instant::now();
        let force_at = |s: &mut HapticSession, until_s: f64| {
            while t0.elapsed().as_secs_f64() < until_s {
                let t = t0.elapsed().as_secs_f64();
                let k = (t / 1.0).min(1.0);
                s.set_tool([x, y, z0 + (z1 - z0) * k]);
                std::thread::sleep(std::time::Duration::from_millis(10));
            }
            s.latest().clone()
        };
        let pressed = force_at(&mut s, 1.6);
        assert!(pressed.contact, "{pressed:?}");
        let f1 = norm(pressed.force_n);
        assert!(f1 > 0.05, "force {f1} N");
        assert!(
            pressed.probe_u_m[2] < -1e-4,
            "probe {:?}",
            pressed.probe_u_m
        );
        assert!(pressed.contacts >= 1);
        let m = setup.cnn.grid().materials()[0];
        let stiff = Material::from_lame(
            10.0 * m.lambda_pa,
            10.0 * m.mu_pa,
            m.density_kg_m3,
            m.viscosity_pa_s,
        )
        .unwrap();
        s.send(Command::SetMaterial(0, stiff));
        let stiffer = force_at(&mut s, 3.0);
        let f2 = norm(stiffer.force_n);
        assert!(f2 > 1.5 * f1, "{f1} N then {f2} N");
        let (_, physics) = s.stop().expect("report");
        let physics = physics.expect("the two loops' physics report");
        assert!(physics.steps > 20, "{physics:?}");
    }

    /// The demo pressed by an emulated Falcon instead of the mouse: its
    /// hand moves the grip down by the press depth, the tool follows, the
    /// tissue pushes back, and the Falcon's motors push the grip up.
    #[test]
    fn an_emulated_falcon_drives_the_viewer_scene() {
        use hapticell_rt::device::falcon::driver::device_from_scene;
        use hapticell_rt::device::falcon::kinematics::WORKSPACE_CENTRE_M;
        use hapticell_rt::device::falcon::{
            EmulatorConfig, FalconConfig, FalconDevice, FalconEmulator,
        };
        let setup = crate::Setup::demo_with(0.01).unwrap();
        let depth = [0, 1, 2].map(|i| setup.press_to_m[i] - setup.tool_start_m[i]);
        let d = device_from_scene(depth);
        let hand = move |t: f64| {
            let k = t.min(1.0);
            [0, 1, 2].map(|i| WORKSPACE_CENTRE_M[i] + k * d[i])
        };
        let (emu, handle) = FalconEmulator::new(EmulatorConfig {
            hand: Some(Box::new(hand)),
            ..EmulatorConfig::default()
        });
        let dev = FalconDevice::open(emu, FalconConfig::default()).unwrap();
        let mut s =
            HapticSession::start_with(&setup, Loops::Two, 1000.0, Some(Box::new(dev))).unwrap();
        std::thread::sleep(std::time::Duration::from_millis(1600));
        let f = s.latest().clone();
        assert!(f.contact, "{f:?}");
        assert!(norm(f.force_n) > 0.05, "force {:?}", f.force_n);
        assert!(f.probe_u_m[2] < -1e-4, "probe {:?}", f.probe_u_m);
        // Scene +z is the Falcon's +y: the motors push the grip up.
        assert!(
            handle.motor_force_n()[1] > 0.05,
            "{:?}",
            handle.motor_force_n()
        );
        let (report, _) = s.stop().expect("report");
        assert!(
            report.device.contains("falcon-emulator"),
            "{}",
            report.device
        );
        assert!(report.device_fault.is_none());
    }

    fn demo_at_rest(loops: Loops, h: f64) {
        let setup = crate::Setup::demo_with(h).unwrap();
        let mut s = HapticSession::start(&setup, loops, 1000.0).unwrap();
        let t0 = Instant::now();
        let mut frames = 0;
        while t0.elapsed().as_secs_f64() < 0.4 {
            std::thread::sleep(std::time::Duration::from_millis(20));
            let f = s.latest();
            assert!(f.u_m.iter().all(|u| *u == [0.0; 3]), "moved at rest");
            assert_eq!(f.probe_u_m, [0.0; 3]);
            assert_eq!(f.force_n, [0.0; 3]);
            assert!(!f.contact);
            frames += 1;
        }
        let ticks = s.latest().stats.ticks;
        let (report, _) = s.stop().expect("report");
        assert!(
            frames > 5 && ticks > 100,
            "{loops:?}: {frames} frames, {ticks} ticks"
        );
        assert!(report.ticks >= ticks);
    }
}
