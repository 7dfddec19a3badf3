//! One haptic tick: collide, constrain, step the network, react, render.
//!
//! [`HapticScene::tick`] does, in order:
//!
//! 1. **Read**: the device position (m, device frame) is mapped to the
//!    scene (pipeline stage 1) and, with virtual coupling, to the proxy
//!    (stage 2): that is the tool centre `c`.
//! 2. **Collide** ([`crate::haptics::collision`]): held cells are carried
//!    onto the contact sphere around `c`; the surface cells whose rest
//!    positions lie within `r_c + margin` of `c` are tested with eq. 19 on
//!    their deformed positions, and the touching ones are engaged
//!    ([`crate::haptics::contact`]). The margin is the largest displacement
//!    seen among the cells the last query visited and the held cells, plus
//!    `h / 2`, capped at [`SceneConfig::max_tracked_displacement_m`]: a
//!    surface cell displaced more than that (by something other than the
//!    tool) and far from the tool's rest neighbourhood is not seen.
//! 3. **Step** the network: one implicit dynamic step of `dt`
//!    ([`Cnn::step`]) or, in [`StepMode::QuasiStatic`], a static solve, with
//!    at most [`SceneConfig::solve`]`.max_iterations` relaxation iterations:
//!    bounded work per tick, warm-started from the last tick.
//! 4. **React**: the no-sticking release rule, and the tissue's force on the
//!    tool = minus the sum of the held cells' reactions.
//! 5. **Render** through the force pipeline ([`crate::haptics::force`]).
//!
//! Each stage runs inside its own timer ([`crate::haptics::timing`]), so
//! [`TickOutput::stage_times`] says where the tick's time went; a tick
//! without physics ([`HapticScene::tick_without_physics`]) has no step
//! stage (it reads zero) and counts moving the held cells onto the tool as
//! collision. The clock is [`StageClock::Monotonic`] unless
//! [`HapticScene::set_stage_clock`] says otherwise.
//!
//! # Faults
//!
//! A non-finite device position or time step, a non-finite residual of the
//! step (a NaN or infinity anywhere in the state, loads or prescribed
//! values reaches the residual norm, a sum over every cell, on the tick it
//! appears), or a non-finite force gives **exactly zero force on that
//! tick** and a [`Fault`] in the output. Faults of the model state latch:
//! the scene renders zero (and stops stepping) until [`HapticScene::reset`],
//! or resets itself at once if [`SceneConfig::reset_on_fault`] is set. A bad
//! input does not latch. [`HapticScene::inject_fault`] plants faults for
//! tests. A faulted tick reports the times of the stages that ran before
//! the fault, the others zero.
//!
//! # Real time
//!
//! Everything a tick touches is allocated in [`HapticScene::new`]: the
//! surface index, the contact set (capacity
//! [`SceneConfig::max_contacts`]), the network's state and scratch vectors.
//! A tick allocates nothing, its stage timers included.
//!
//! ```
//! use hapticell_core::{Cnn, CnnParams, Components, Grid, Material, Region};
//! use hapticell_core::haptics::{HapticScene, SceneConfig};
//! let grid = Grid::new_box([0.0; 3], 0.01, [8, 8, 4], Material::liver()).unwrap();
//! let mut cnn = Cnn::<f64>::new(grid, CnnParams::default()).unwrap();
//! for n in cnn.cells_in(&Region::Box { min: [-1.0; 3], max: [1.0, 1.0, 0.0] }) {
//!     cnn.fix(n, Components::ALL, [0.0; 3]);
//! }
//! let mut scene = HapticScene::new(cnn, SceneConfig::new(0.015)).unwrap();
//! // Far above the tissue: no contact, exactly zero force.
//! let out = scene.tick([0.04, 0.04, 0.1], 1e-3);
//! assert!(!out.contact && out.force_n == [0.0; 3]);
//! // Pressing 3 mm into the top (z = 0.04 m, node radius 5 mm):
//! let mut out = out;
//! for _ in 0..200 {
//!     out = scene.tick([0.04, 0.04, 0.04 + 0.015 + 0.005 - 0.003], 1e-3);
//! }
//! assert!(out.contact && out.force_n[2] > 0.0, "{out:?}");
//! ```

use thiserror::Error;

use crate::cnn::{Cnn, NodeId};
use crate::real::Real;
use crate::solver::{Method, SolveOptions, SolveReport};

use super::collision::{DEFAULT_BUCKET_NODES, SurfaceIndex, dist2};
use super::contact::{ContactSet, DEFAULT_MIN_HOLD_TICKS, Held, HoldMode};
use super::device::{DeviceError, DeviceSpec};
use super::force::{ForcePipeline, PipelineConfig, Stages};
use super::metrics::SessionMetrics;
use super::timing::{Stage, StageClock, StageTimer, StageTimes};

/// How the network advances each tick.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum StepMode {
    /// One implicit dynamic step of `dt` (mass, Kelvin-Voigt viscosity).
    #[default]
    Dynamic,
    /// A static solve: the equilibrium under the current contact (for
    /// quasi-static indentation; `dt` only advances the clocks).
    QuasiStatic,
}

/// Fewest relaxation iterations per dynamic tick that a scene accepts,
/// per method: `(conjugate gradients, Jacobi)`.
///
/// A dynamic tick is warm-started from the extrapolation of the last two
/// levels (see [`Cnn::step`]), which puts back into the next start about
/// `9/4` of the error a budget-limited solve left in the velocities; the
/// tick's iterations must contract the error by more than that, or it
/// grows from tick to tick. Measured (`hapticell bench --only liver`, the
/// 56,289-node 20 cm liver at 2.9 mm, f32): with **one** CG iteration per
/// tick the largest displacement grew during the static hold from the
/// tool's 3.5 mm to 17 cm within 1,500 ticks while the relative residual
/// crept from 1e-4 to 1e-2, and the rendered force reached 7.5 N (a
/// Falcon's 8 N cap) before the runaway check (the output saturation at
/// the model's extent) fired; with two or three it stayed at 3.5 mm,
/// the residual near 1e-5 and the force at 0.03 N. On the 11,976-node
/// liver at 5 mm, one Jacobi sweep per tick ran away within 2.5 s (0.34 m),
/// three tracked the converged force within 6.4% of its peak. A finer
/// model or another method may need more: this is a floor, not a
/// guarantee.
pub const MIN_TICK_ITERATIONS: (usize, usize) = (2, 3);

/// How a scene is set up.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SceneConfig {
    /// Tool sphere radius (m).
    pub tool_radius_m: f64,
    /// Node sphere radius (m); `None` takes `h / 2`.
    pub node_radius_m: Option<f64>,
    /// The device whose limits the pipeline respects.
    pub device: DeviceSpec,
    /// The force pipeline.
    pub pipeline: PipelineConfig,
    /// The per-tick solve: `max_iterations` is the tick's relaxation budget.
    pub solve: SolveOptions,
    /// Dynamic step or static solve per tick.
    pub mode: StepMode,
    /// Threshold of [`SessionMetrics::time_above_safe_s`] (N).
    pub safe_force_n: f64,
    /// `f_release` of the no-sticking rule (N), see
    /// [`crate::haptics::contact`].
    pub release_threshold_n: f64,
    /// Which components of a touched cell the contact holds.
    pub hold: HoldMode,
    /// Ticks a newly engaged cell is held whatever its reaction, its
    /// pulling reaction left out of the force (default
    /// [`DEFAULT_MIN_HOLD_TICKS`], 5; 0 = off): the cure for contact
    /// chatter on coarse grids, see [`crate::haptics::contact`]. Not applied
    /// in [`StepMode::QuasiStatic`] (no inertia, no chatter).
    pub min_hold_ticks: u32,
    /// Largest number of held cells; `None` takes
    /// `8 pi (r_c / h + 1)^2 + 64` (a sphere's surface in cells, four times
    /// over), at most the number of surface cells.
    pub max_contacts: Option<usize>,
    /// Cap of the collision margin (m); `None` takes `3 r_t + 2 h`.
    pub max_tracked_displacement_m: Option<f64>,
    /// Reset the physics at once after a latching fault instead of
    /// rendering zero until [`HapticScene::reset`].
    pub reset_on_fault: bool,
}

impl SceneConfig {
    /// Defaults for a tool of `tool_radius_m`: a Falcon, default pipeline,
    /// 25 CG iterations per tick to a relative residual of 1e-6, dynamic
    /// steps, safe force 4 N.
    pub fn new(tool_radius_m: f64) -> Self {
        Self {
            tool_radius_m,
            node_radius_m: None,
            device: DeviceSpec::falcon(),
            pipeline: PipelineConfig::default(),
            solve: SolveOptions {
                tolerance: 1e-6,
                max_iterations: 25,
                method: Method::Cg,
            },
            mode: StepMode::Dynamic,
            safe_force_n: 4.0,
            release_threshold_n: 0.0,
            hold: HoldMode::NoSlip,
            min_hold_ticks: DEFAULT_MIN_HOLD_TICKS,
            max_contacts: None,
            max_tracked_displacement_m: None,
            reset_on_fault: false,
        }
    }
}

impl SceneConfig {
    /// The node sphere radius on a grid of spacing `spacing_m` (m):
    /// [`SceneConfig::node_radius_m`], or half a spacing.
    pub fn node_radius_or_default(&self, spacing_m: f64) -> f64 {
        self.node_radius_m.unwrap_or(0.5 * spacing_m)
    }

    /// The contact radius `r_t + r_n` (m) on a grid of spacing `spacing_m`:
    /// a cell is touched when its centre comes this close to the tool's
    /// (eq. 19). A view draws the tool at this radius so that it touches
    /// the drawn surface when the tissue feels it.
    pub fn contact_radius_m(&self, spacing_m: f64) -> f64 {
        self.tool_radius_m + self.node_radius_or_default(spacing_m)
    }
}

impl Default for SceneConfig {
    /// [`SceneConfig::new`] with a 1 cm tool.
    fn default() -> Self {
        Self::new(0.01)
    }
}

/// Why a scene could not be made.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum SceneError {
    /// A length, threshold or budget is out of range.
    #[error("scene: `{field}` = {value} {why}")]
    Config {
        /// Which setting.
        field: &'static str,
        /// Its value.
        value: f64,
        /// What it must be.
        why: &'static str,
    },
    /// A pipeline setting is out of range.
    #[error("scene: force pipeline setting `{0}` must be a positive finite number")]
    Pipeline(&'static str),
    /// The device specification is invalid.
    #[error("scene: {0}")]
    Device(#[from] DeviceError),
    /// The tissue has no surface cell to touch.
    #[error("scene: the model has no surface cell")]
    NoSurface,
}

/// Why a tick rendered zero force.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Error)]
pub enum Fault {
    /// The device position or the time step was not finite (or `dt <= 0`).
    #[error("non-finite device position or time step")]
    NonFiniteInput,
    /// The network's step produced a non-finite residual: NaN or infinity in
    /// the state, loads or constraints.
    #[error("non-finite value in the tissue model")]
    NonFiniteState,
    /// The force on the tool was not finite.
    #[error("non-finite contact force")]
    NonFiniteForce,
}

impl Fault {
    /// Whether the fault latches until a reset (faults of the model).
    pub fn latches(self) -> bool {
        !matches!(self, Fault::NonFiniteInput)
    }
}

/// A fault to plant on the next tick, for tests of the safety path.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum InjectedFault {
    /// Writes NaN into the displacement of a cell before the step.
    NanDisplacement(NodeId),
    /// Writes NaN into the external force of a cell before the step.
    NanLoad(NodeId),
    /// Replaces the tissue force of the tick by NaN.
    NanForce,
}

/// What one tick did.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct TickOutput {
    /// The force to render (N, device frame): after the pipeline.
    pub force_n: [f64; 3],
    /// The tissue's force on the tool (N, scene frame), before the pipeline.
    pub raw_force_n: [f64; 3],
    /// The force after each pipeline stage.
    pub stages: Stages,
    /// Whether any cell is held after the tick.
    pub contact: bool,
    /// Number of held cells.
    pub contacts: usize,
    /// Cells engaged (newly touched) on this tick.
    pub engaged: usize,
    /// Cells released by the no-sticking rule on this tick.
    pub released: usize,
    /// Held cells whose reaction pulled on this tick but which the minimum
    /// hold kept (their reaction left out of the force).
    pub kept: usize,
    /// The tool centre in the scene (m): the proxy when coupled.
    pub tool_center_m: [f64; 3],
    /// The indentation: largest displacement of a held cell (m).
    pub indentation_m: f64,
    /// Surface cells the collision query visited.
    pub visited: usize,
    /// The step's solve report.
    pub solve: SolveReport,
    /// Why the force is zero, if it was forced to zero.
    pub fault: Option<Fault>,
    /// How long each stage of the tick took (ns): zero for a stage that
    /// did not run (the step of a tick without physics, the stages after a
    /// fault, every stage of a tick refused for bad input or a latched
    /// fault) and for every stage under [`StageClock::Off`].
    pub stage_times: StageTimes,
}

/// A tissue, a tool and a device: the haptic simulation of one tick.
#[derive(Debug, Clone)]
pub struct HapticScene<T: Real> {
    cnn: Cnn<T>,
    config: SceneConfig,
    index: SurfaceIndex,
    contacts: ContactSet,
    pipeline: ForcePipeline,
    metrics: SessionMetrics,
    contact_radius_m: f64,
    margin_cap_m: f64,
    margin_m: f64,
    last_raw_n: [f64; 3],
    in_contact: bool,
    latched: Option<Fault>,
    injected: Option<InjectedFault>,
    stage_clock: StageClock,
}

impl<T: Real> HapticScene<T> {
    /// A scene of `cnn` (with its scenario's constraints and loads already
    /// set) touched by the tool of `config`.
    pub fn new(cnn: Cnn<T>, config: SceneConfig) -> Result<Self, SceneError> {
        let h = cnn.grid().spacing_m();
        let positive = |field, value: f64| {
            if value.is_finite() && value > 0.0 {
                Ok(value)
            } else {
                Err(SceneError::Config {
                    field,
                    value,
                    why: "must be a positive finite number",
                })
            }
        };
        let r_t = positive("tool_radius_m", config.tool_radius_m)?;
        let r_n = match config.node_radius_m {
            Some(r) if r.is_finite() && r >= 0.0 => r,
            Some(r) => {
                return Err(SceneError::Config {
                    field: "node_radius_m",
                    value: r,
                    why: "must be a non-negative finite number",
                });
            }
            None => config.node_radius_or_default(h),
        };
        config.device.validate()?;
        config.pipeline.validate().map_err(SceneError::Pipeline)?;
        positive("safe_force_n", config.safe_force_n)?;
        if !(config.release_threshold_n.is_finite() && config.release_threshold_n >= 0.0) {
            return Err(SceneError::Config {
                field: "release_threshold_n",
                value: config.release_threshold_n,
                why: "must be a non-negative finite number",
            });
        }
        if !(config.solve.tolerance.is_finite() && config.solve.tolerance >= 0.0) {
            return Err(SceneError::Config {
                field: "solve.tolerance",
                value: config.solve.tolerance,
                why: "must be a non-negative finite number",
            });
        }
        if config.mode == StepMode::Dynamic {
            // The messages spell the floors out (`why` is a static string):
            // this fails to compile if the constant moves without them.
            const _: () = assert!(MIN_TICK_ITERATIONS.0 == 2 && MIN_TICK_ITERATIONS.1 == 3);
            let (least, why) = match config.solve.method {
                Method::Cg | Method::MgCg => (
                    MIN_TICK_ITERATIONS.0,
                    "must be at least 2 for dynamic CG ticks: one iteration per tick lets the extrapolated warm start grow the error until the tissue runs away (see MIN_TICK_ITERATIONS)",
                ),
                Method::Jacobi => (
                    MIN_TICK_ITERATIONS.1,
                    "must be at least 3 for dynamic Jacobi ticks: fewer sweeps per tick let the extrapolated warm start grow the error until the tissue runs away (see MIN_TICK_ITERATIONS)",
                ),
            };
            if config.solve.max_iterations < least {
                return Err(SceneError::Config {
                    field: "solve.max_iterations",
                    value: config.solve.max_iterations as f64,
                    why,
                });
            }
        }
        let margin_cap_m = match config.max_tracked_displacement_m {
            Some(m) => positive("max_tracked_displacement_m", m)?,
            None => 3.0 * r_t + 2.0 * h,
        };
        let index = SurfaceIndex::build(&cnn, DEFAULT_BUCKET_NODES);
        if index.is_empty() {
            return Err(SceneError::NoSurface);
        }
        let r_c = r_t + r_n;
        let capacity = match config.max_contacts {
            Some(c) => c,
            None => {
                let k = r_c / h + 1.0;
                (8.0 * std::f64::consts::PI * k * k) as usize + 64
            }
        }
        .min(index.len())
        .max(1);
        let mut contacts = ContactSet::new(capacity, cnn.lattice().len());
        contacts.release_threshold_n = config.release_threshold_n;
        contacts.hold = config.hold;
        contacts.min_hold_ticks = match config.mode {
            StepMode::Dynamic => config.min_hold_ticks,
            StepMode::QuasiStatic => 0,
        };
        Ok(Self {
            pipeline: ForcePipeline::new(config.pipeline, config.device),
            metrics: SessionMetrics::new(config.safe_force_n),
            contact_radius_m: r_c,
            margin_cap_m,
            margin_m: 0.5 * h,
            last_raw_n: [0.0; 3],
            in_contact: false,
            latched: None,
            injected: None,
            stage_clock: StageClock::default(),
            cnn,
            config,
            index,
            contacts,
        })
    }

    /// The network.
    pub fn cnn(&self) -> &Cnn<T> {
        &self.cnn
    }

    /// The network, to change loads, constraints or state between ticks.
    /// Do not fix or release cells the tool holds ([`HapticScene::held`]).
    pub fn cnn_mut(&mut self) -> &mut Cnn<T> {
        &mut self.cnn
    }

    /// The configuration.
    pub fn config(&self) -> &SceneConfig {
        &self.config
    }

    /// The session metrics.
    pub fn metrics(&self) -> &SessionMetrics {
        &self.metrics
    }

    /// Clears the session metrics (keeps the threshold).
    pub fn reset_metrics(&mut self) {
        self.metrics = SessionMetrics::new(self.config.safe_force_n);
    }

    /// The cells the tool holds.
    pub fn held(&self) -> impl ExactSizeIterator<Item = NodeId> + '_ {
        self.contacts.held().iter().map(|h| h.node)
    }

    /// The held cells with their state (age, held components).
    pub fn held_cells(&self) -> &[Held] {
        self.contacts.held()
    }

    /// The most cells the tool can hold at once.
    pub fn contact_capacity(&self) -> usize {
        self.contacts.capacity()
    }

    /// Whether the tool holds cell `n`.
    pub fn is_held(&self, n: NodeId) -> bool {
        self.contacts.contains(n)
    }

    /// The contact radius `r_c = r_t + r_n` (m).
    pub fn contact_radius_m(&self) -> f64 {
        self.contact_radius_m
    }

    /// The surface index.
    pub fn surface_index(&self) -> &SurfaceIndex {
        &self.index
    }

    /// The latched fault, if any.
    pub fn fault(&self) -> Option<Fault> {
        self.latched
    }

    /// The clock of the stage timers ([`StageClock::Monotonic`] unless
    /// set).
    pub fn stage_clock(&self) -> StageClock {
        self.stage_clock
    }

    /// Sets the clock of the stage timers: [`StageClock::Off`] reads no
    /// clock (every [`TickOutput::stage_times`] is zero),
    /// [`StageClock::Custom`] a caller's nanosecond counter.
    pub fn set_stage_clock(&mut self, clock: StageClock) {
        self.stage_clock = clock;
    }

    /// Plants a fault that acts on the next tick.
    pub fn inject_fault(&mut self, fault: InjectedFault) {
        self.injected = Some(fault);
    }

    /// The minimum hold in steps from now on ([`SceneConfig::min_hold_ticks`];
    /// a two-rate physics step sets its own,
    /// [`crate::haptics::two_rate::PhysicsSide`]). Not applied in
    /// [`StepMode::QuasiStatic`].
    pub fn set_min_hold_steps(&mut self, steps: u32) {
        if self.config.mode == StepMode::Dynamic {
            self.contacts.min_hold_ticks = steps;
        }
    }

    /// The minimum hold in use (steps; 0 in [`StepMode::QuasiStatic`]).
    pub fn min_hold_steps(&self) -> u32 {
        self.contacts.min_hold_ticks
    }

    /// Back to rest: contacts released (the scenario's constraints stay),
    /// the network at rest, the pipeline at zero with a fresh ramp-in, the
    /// fault cleared. Metrics are kept ([`HapticScene::reset_metrics`]).
    /// Allocates nothing.
    pub fn reset(&mut self) {
        self.contacts.release_all(&mut self.cnn);
        self.cnn.reset();
        self.pipeline.reset();
        self.margin_m = 0.5 * self.cnn.grid().spacing_m();
        self.last_raw_n = [0.0; 3];
        self.in_contact = false;
        self.latched = None;
        self.injected = None;
    }

    /// One haptic tick with the device at `device_position_m` (m, device
    /// frame), `dt_s` after the last.
    pub fn tick(&mut self, device_position_m: [f64; 3], dt_s: f64) -> TickOutput {
        self.run_tick(device_position_m, dt_s, true)
    }

    /// A tick without stepping the network: collision, contact and force
    /// only. The held cells are moved onto the tool at once (kinematically,
    /// [`ContactSet::apply_targets`]) and the reactions are those of that
    /// state. For benchmarks of the contact path.
    pub fn tick_without_physics(&mut self, device_position_m: [f64; 3], dt_s: f64) -> TickOutput {
        self.run_tick(device_position_m, dt_s, false)
    }

    /// The physics half of a tick, for the two-rate haptics
    /// ([`crate::haptics::two_rate`]): collide, step and react with the
    /// tool centre `tool_center_m` (m, scene frame) given by the haptic
    /// side, and no force pipeline. The output's `raw_force_n` is the
    /// tissue's force on the tool; `force_n` and `stages` stay zero. Faults
    /// as in [`HapticScene::tick`].
    pub fn physics_step(&mut self, tool_center_m: [f64; 3], dt_s: f64) -> TickOutput {
        let mut out = TickOutput::default();
        if let Some(f) = self.latched {
            return self.faulted(out, f, dt_s);
        }
        let c = tool_center_m;
        if !(c.iter().all(|x| x.is_finite()) && dt_s.is_finite() && dt_s > 0.0) {
            return self.faulted(out, Fault::NonFiniteInput, dt_s);
        }
        let mut timer = StageTimer::new(self.stage_clock);
        out.tool_center_m = c;
        let max_u2 = timer.time(Stage::Collide, || self.collide(c, &mut out));
        self.plant_injected_fault();
        out.solve = timer.time(Stage::Step, || self.step(dt_s));
        if !out.solve.relative_residual.is_finite() {
            out.stage_times = timer.times();
            return self.faulted(out, Fault::NonFiniteState, dt_s);
        }
        let raw = timer.time(Stage::React, || self.react(c, max_u2, &mut out));
        out.stage_times = timer.times();
        let Some(raw) = raw else {
            return self.faulted(out, Fault::NonFiniteForce, dt_s);
        };
        self.last_raw_n = raw;
        self.in_contact = out.contact;
        out
    }

    /// The tick as its ordered stages, each inside its [`StageTimer`]:
    /// read, collide, step, react, render (see the module docs). A fault
    /// returns at once with the times of the stages that ran.
    fn run_tick(&mut self, device_m: [f64; 3], dt_s: f64, physics: bool) -> TickOutput {
        let mut out = TickOutput::default();
        if let Some(f) = self.latched {
            return self.faulted(out, f, dt_s);
        }
        if !(device_m.iter().all(|x| x.is_finite()) && dt_s.is_finite() && dt_s > 0.0) {
            return self.faulted(out, Fault::NonFiniteInput, dt_s);
        }
        let mut timer = StageTimer::new(self.stage_clock);
        let (device_scene, c) = timer.time(Stage::Read, || self.read(device_m, dt_s));
        out.tool_center_m = c;
        let max_u2 = timer.time(Stage::Collide, || self.collide(c, &mut out));
        self.plant_injected_fault();
        if physics {
            out.solve = timer.time(Stage::Step, || self.step(dt_s));
            if !out.solve.relative_residual.is_finite() {
                out.stage_times = timer.times();
                return self.faulted(out, Fault::NonFiniteState, dt_s);
            }
        } else {
            // No step: the held cells are put onto the tool kinematically,
            // the end of the collision.
            timer.time(Stage::Collide, || {
                self.contacts.apply_targets(&mut self.cnn);
            });
        }
        let raw = timer.time(Stage::React, || self.react(c, max_u2, &mut out));
        let Some(raw) = raw else {
            out.stage_times = timer.times();
            return self.faulted(out, Fault::NonFiniteForce, dt_s);
        };
        timer.time(Stage::Render, || {
            self.render(raw, c, device_scene, dt_s, &mut out);
        });
        out.stage_times = timer.times();
        out
    }

    /// Stage 1, read: the device position in the scene and the tool
    /// centre (the proxy when coupled).
    fn read(&mut self, device_m: [f64; 3], dt_s: f64) -> ([f64; 3], [f64; 3]) {
        let device_scene = self.pipeline.to_scene(device_m);
        let c = self
            .pipeline
            .tool_center(device_scene, self.last_raw_n, self.in_contact, dt_s);
        (device_scene, c)
    }

    /// Stage 2, collide: held cells carried onto the contact sphere around
    /// `c`, the surface query, touching cells engaged. Returns the largest
    /// squared displacement seen among the visited cells (m^2).
    fn collide(&mut self, c: [f64; 3], out: &mut TickOutput) -> f64 {
        let r_c = self.contact_radius_m;
        self.contacts.carry(&mut self.cnn, c, r_c);
        let reach = r_c + self.margin_m;
        let min = c.map(|x| x - reach);
        let max = c.map(|x| x + reach);
        let mut max_u2 = 0.0f64;
        let mut engaged = 0;
        {
            let Self {
                cnn,
                contacts,
                index,
                ..
            } = self;
            let r2 = r_c * r_c;
            out.visited = index.query(min, max, |n, rest| {
                if contacts.contains(n) {
                    return;
                }
                let u = cnn.displacement(n);
                let u2 = u[0] * u[0] + u[1] * u[1] + u[2] * u[2];
                if u2 > max_u2 {
                    max_u2 = u2;
                }
                let q = [rest[0] + u[0], rest[1] + u[1], rest[2] + u[2]];
                // Eq. 19: ||c - q|| < r_t + r_n.
                if dist2(c, q) < r2 && contacts.engage(cnn, n, rest, q, c, r_c) {
                    engaged += 1;
                }
            });
        }
        out.engaged = engaged;
        self.metrics.contact_overflow = self.contacts.overflow;
        max_u2
    }

    /// Plants the model faults of [`HapticScene::inject_fault`] before the
    /// step (a planted [`InjectedFault::NanForce`] waits for the reaction).
    fn plant_injected_fault(&mut self) {
        match self.injected.take() {
            Some(InjectedFault::NanDisplacement(n)) => {
                self.cnn.set_displacement(n, [f64::NAN; 3]);
            }
            Some(InjectedFault::NanLoad(n)) => self.cnn.set_force(n, [f64::NAN; 3]),
            Some(InjectedFault::NanForce) => self.injected = Some(InjectedFault::NanForce),
            None => {}
        }
    }

    /// Stage 3, step: one dynamic step of `dt_s` or a static solve, within
    /// the tick's iteration budget.
    fn step(&mut self, dt_s: f64) -> SolveReport {
        match self.config.mode {
            StepMode::Dynamic => self.cnn.step(dt_s, &self.config.solve),
            StepMode::QuasiStatic => self.cnn.solve_static(&self.config.solve),
        }
    }

    /// Stage 4, react: the release rule and the tissue's force on the tool
    /// (N, scene frame); `None` when it is not finite. Updates the
    /// collision margin from `max_u2` (m^2) and the held cells.
    fn react(&mut self, c: [f64; 3], max_u2: f64, out: &mut TickOutput) -> Option<[f64; 3]> {
        let res = self.contacts.resolve(&mut self.cnn, c);
        let mut raw = res.force_n;
        if self.injected.take() == Some(InjectedFault::NanForce) {
            raw = [f64::NAN; 3];
        }
        out.raw_force_n = raw;
        out.contacts = res.held;
        out.contact = res.held > 0;
        out.released = res.released;
        out.kept = res.kept;
        out.indentation_m = res.indentation_m;
        if !(raw.iter().all(|x| x.is_finite()) && res.indentation_m.is_finite()) {
            return None;
        }
        let h = self.cnn.grid().spacing_m();
        let seen = max_u2.sqrt().max(res.indentation_m);
        self.margin_m = seen.min(self.margin_cap_m) + 0.5 * h;
        Some(raw)
    }

    /// Stage 5, render: the force pipeline from the raw force `raw` (N) to
    /// the device's force, and the session metrics.
    fn render(
        &mut self,
        raw: [f64; 3],
        c: [f64; 3],
        device_scene: [f64; 3],
        dt_s: f64,
        out: &mut TickOutput,
    ) {
        out.stages = self
            .pipeline
            .render(raw, c, device_scene, out.contact, dt_s);
        out.force_n = out.stages.output_n;
        self.last_raw_n = raw;
        self.in_contact = out.contact;
        self.metrics.record(
            out.force_n,
            out.raw_force_n,
            out.contact,
            out.indentation_m,
            false,
            dt_s,
        );
    }

    /// Zero force for a faulted tick; latches model faults.
    fn faulted(&mut self, mut out: TickOutput, fault: Fault, dt_s: f64) -> TickOutput {
        self.pipeline.zero();
        self.last_raw_n = [0.0; 3];
        out.force_n = [0.0; 3];
        out.stages = Stages::default();
        out.fault = Some(fault);
        self.metrics
            .record([0.0; 3], [0.0; 3], false, 0.0, true, dt_s);
        if fault.latches() {
            if self.config.reset_on_fault {
                self.reset();
            } else {
                self.latched = Some(fault);
            }
        }
        out.contact = false;
        out.contacts = 0;
        out
    }
}
