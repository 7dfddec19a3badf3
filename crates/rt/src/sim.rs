//! What the haptic tick steps: anything implementing [`Simulation`]. The
//! runtime knows nothing of the CNN itself; the adapter for
//! `hapticell_core`'s haptic scene lives in [`crate::scene`], and
//! [`SpringWall`] is a tiny stand-in for tests and timing the runtime alone.

use hapticell_core::Material;
use hapticell_core::haptics::timing::StageTimes;
use hapticell_core::haptics::{Fault, SessionMetrics};

use crate::device::DeviceInput;
use crate::stats::Percentiles;
use crate::two_loop::PhysicsReport;

/// What one step of the simulation produced.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct SimOutput {
    /// Force on the tool (N), after the simulation's own force pipeline.
    pub force_n: [f64; 3],
    /// Whether the tool touches the tissue.
    pub contact: bool,
    /// The tool position the force refers to (m); usually the device's.
    pub tool_m: [f64; 3],
    /// Set when the simulation detected a fault of its own (e.g. a
    /// non-finite state); the runtime then zeroes the force and resets it.
    pub fault: bool,
    /// Set when the force is computed from data older than the
    /// simulation's own timeout (a stalled physics thread of the two-loop
    /// haptics): the safety stage ramps the force to zero, as for a silent
    /// device, until fresh data comes again.
    pub stalled: bool,
}

/// The tissue as the last tick left it, for displays (the viewer).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TissueState {
    /// Cells held by the tool.
    pub contacts: usize,
    /// Indentation depth (m).
    pub indentation_m: f64,
    /// The session metrics of the rendered force.
    pub metrics: SessionMetrics,
    /// A fault latched by the scene.
    pub fault: Option<Fault>,
}

/// A simulation the haptic thread can step. `tick` runs inside the haptic
/// tick: it must not block, allocate, lock or log. A simulation computed
/// in the tick itself is deterministic (the same inputs give bit-identical
/// outputs), so a recorded run replays exactly; the two loops
/// (`crate::two_loop`) are not, since their physics runs on a thread of
/// its own, and `hapticell run` records only single-rate runs.
pub trait Simulation: Send {
    /// Advances by `dt_s` with the tool at `input` and returns the force.
    fn tick(&mut self, input: &DeviceInput, dt_s: f64) -> SimOutput;
    /// Returns to the rest state (called by the watchdog and on request).
    fn reset(&mut self);
    /// Grid nodes (cells) simulated, for reports.
    fn nodes(&self) -> usize;
    /// A short name for reports.
    fn name(&self) -> String {
        "simulation".into()
    }
    /// Length of a displacement snapshot (`3 * nodes` f32, or 0 if the
    /// simulation has none to share).
    fn field_len(&self) -> usize {
        0
    }
    /// Copies the displacements (m, xyz interleaved) into `out`, of length
    /// [`Simulation::field_len`]. Must not allocate.
    fn write_field(&self, out: &mut [f32]) {
        let _ = out;
    }
    /// How long each stage of the last [`Simulation::tick`] took (ns), for
    /// simulations that time their stages (the haptic scene does, see
    /// `hapticell_core::haptics::timing`); `None` (the default) if it does
    /// not. Called by the haptic thread after every tick: must not
    /// allocate.
    fn stage_times(&self) -> Option<StageTimes> {
        None
    }
    /// For a simulation with a physics loop of its own (the two-loop
    /// haptics): stops it and returns its report. `None` (the default)
    /// for a simulation stepped inside the tick.
    fn physics_report(&mut self) -> Option<PhysicsReport> {
        None
    }
    /// The age of the data each tick's force was computed from, in ticks
    /// (p50, p99, max), for a simulation with a physics loop of its own.
    fn model_age_ticks(&self) -> Option<Percentiles> {
        None
    }
    /// The tissue after the last tick, for a simulation of one (`None`,
    /// the default, for others). Called on the haptic thread: must not
    /// allocate.
    fn tissue(&self) -> Option<TissueState> {
        None
    }
    /// Replaces material `id` of the tissue (live material controls):
    /// inside this call for a network stepped in the tick (which may then
    /// overrun once: the templates are rebuilt), before the next step for
    /// a physics thread. `false` (the default) when the simulation has no
    /// such material.
    fn set_material(&mut self, id: u16, material: Material) -> bool {
        let _ = (id, material);
        false
    }
    /// Starts the session metrics afresh (the default does nothing).
    fn reset_metrics(&mut self) {}
}

/// A flat elastic wall `z < wall_z_m` with stiffness and damping: force
/// `k (wall - z) - b v_z` upward while the tool is below the wall. A stand-in
/// for the tissue when testing the runtime. It can be told to produce a NaN
/// at one tick, to test the watchdog.
#[derive(Debug, Clone, PartialEq)]
pub struct SpringWall {
    /// Height of the wall (m).
    pub wall_z_m: f64,
    /// Stiffness (N/m).
    pub stiffness_n_per_m: f64,
    /// Damping (N s/m).
    pub damping_n_s_per_m: f64,
    /// Busy work per tick (iterations of a small loop), to emulate a
    /// heavier model when timing the runtime.
    pub work_per_tick: u32,
    /// Tick (counted since the last reset) at which `tick` returns NaN.
    pub nan_at_tick: Option<u64>,
    ticks: u64,
    acc: f64,
}

impl SpringWall {
    /// A wall at height `wall_z_m` (m) of stiffness `k` (N/m).
    pub fn new(wall_z_m: f64, k: f64) -> Self {
        Self {
            wall_z_m,
            stiffness_n_per_m: k,
            damping_n_s_per_m: 0.0,
            work_per_tick: 0,
            nan_at_tick: None,
            ticks: 0,
            acc: 0.0,
        }
    }
}

impl Simulation for SpringWall {
    fn tick(&mut self, input: &DeviceInput, _dt_s: f64) -> SimOutput {
        let t = self.ticks;
        self.ticks += 1;
        for i in 0..self.work_per_tick {
            self.acc = (self.acc + f64::from(i)).sin();
        }
        std::hint::black_box(self.acc);
        let z = input.position_m[2];
        let depth = self.wall_z_m - z;
        let mut f = if depth > 0.0 {
            self.stiffness_n_per_m * depth - self.damping_n_s_per_m * input.velocity_m_s[2]
        } else {
            0.0
        };
        if self.nan_at_tick == Some(t) {
            f = f64::NAN;
        }
        SimOutput {
            force_n: [0.0, 0.0, f],
            contact: depth > 0.0,
            tool_m: input.position_m,
            fault: false,
            stalled: false,
        }
    }
    fn reset(&mut self) {
        self.ticks = 0;
        self.nan_at_tick = None;
    }
    fn nodes(&self) -> usize {
        0
    }
    fn name(&self) -> String {
        "spring wall".into()
    }
}
