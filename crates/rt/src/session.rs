//! One place that assembles a haptic session's simulation: the haptic
//! scene of a network (tool, device limits, the step's relaxation) behind
//! the runtime's adapter for the way it is stepped, [`Loops`]. `hapticell
//! run`, `demo` and the viewer build their simulations here.
//!
//! ```
//! use hapticell_core::{Cnn, CnnParams, Components, Grid, Material, Region};
//! use hapticell_core::haptics::DeviceSpec;
//! use hapticell_rt::session::{self, Loops, SceneSpec};
//! let grid = Grid::new_box([0.0; 3], 0.01, [6, 6, 3], Material::liver()).unwrap();
//! let mut cnn = Cnn::<f32>::new(grid, CnnParams::default()).unwrap();
//! for n in cnn.cells_in(&Region::Box { min: [-1.0; 3], max: [1.0, 1.0, 1e-9] }) {
//!     cnn.fix(n, Components::ALL, [0.0; 3]);
//! }
//! let loops = Loops::SingleRate { threads: 1 };
//! let spec = SceneSpec::new(0.01, DeviceSpec::falcon(), loops.iterations(25));
//! let sim = session::simulation(cnn, &spec, "block", loops).unwrap();
//! assert_eq!(sim.name(), "block");
//! ```

use hapticell_core::Real;
use hapticell_core::haptics::{
    DeviceSpec, HapticScene, REALTIME_PHYSICS_SOLVE, SceneConfig, SceneError,
};

use crate::scene::SceneSim;
use crate::sim::Simulation;
use crate::two_loop::{TwoLoopConfig, TwoLoopError, TwoLoopSim};
use crate::two_rate::TwoRateSim;
use crate::workers::PoolError;

/// How the network is stepped against the haptic tick.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Loops {
    /// Inside every tick, on `threads` threads (the haptic thread's pool).
    SingleRate {
        /// Threads of the tick's solve.
        threads: usize,
    },
    /// On a physics thread of its own ([`crate::two_loop`]).
    Two {
        /// The physics thread's settings.
        config: TwoLoopConfig,
        /// The haptic tick's period (s).
        tick_s: f64,
    },
    /// The two loops' algorithm in simulated time on the calling thread
    /// ([`crate::two_rate`]): a physics step every `period_ticks` ticks.
    /// For a caller without threads (the web viewer) and for replays.
    Simulated {
        /// Haptic ticks per physics step.
        period_ticks: u32,
    },
}

impl Loops {
    /// Relaxation iterations per step: a single-rate tick gets the
    /// scenario's budget capped at 25 (it must fit the tick), a physics
    /// step the scenario's budget capped at [`REALTIME_PHYSICS_SOLVE`]'s
    /// (so that a step of a large model stays near its period;
    /// warm-started from the last step).
    pub fn iterations(&self, scenario_max: usize) -> usize {
        match self {
            Loops::SingleRate { .. } => scenario_max.min(25),
            Loops::Two { .. } | Loops::Simulated { .. } => {
                scenario_max.min(REALTIME_PHYSICS_SOLVE.max_iterations)
            }
        }
    }
}

/// The scene of a session besides its network.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SceneSpec {
    /// The tool sphere's radius (m).
    pub tool_radius_m: f64,
    /// The device whose limits the force pipeline keeps.
    pub device: DeviceSpec,
    /// Relaxation iterations per step at most ([`Loops::iterations`]).
    pub iterations: usize,
    /// Where the device frame's origin sits in the scene (m).
    pub scene_offset_m: [f64; 3],
}

impl SceneSpec {
    /// A tool of `tool_radius_m` on `device`, `iterations` per step, the
    /// device frame at the scene's origin.
    pub fn new(tool_radius_m: f64, device: DeviceSpec, iterations: usize) -> Self {
        Self {
            tool_radius_m,
            device,
            iterations,
            scene_offset_m: [0.0; 3],
        }
    }

    /// The haptic scene's configuration for stepping as `loops` says: the
    /// physics step's relaxation of the two loops
    /// ([`REALTIME_PHYSICS_SOLVE`]) or the tick's CG, with the budget of
    /// [`SceneSpec::iterations`].
    pub fn scene_config(&self, loops: &Loops) -> SceneConfig {
        let mut cfg = SceneConfig::new(self.tool_radius_m);
        cfg.device = self.device;
        if let Loops::Two { .. } | Loops::Simulated { .. } = loops {
            cfg.solve = REALTIME_PHYSICS_SOLVE;
        }
        cfg.solve.max_iterations = self.iterations.max(1);
        cfg.pipeline.scene_offset_m = self.scene_offset_m;
        cfg
    }
}

/// Why a session could not be assembled.
#[derive(Debug, thiserror::Error)]
pub enum SessionError {
    /// The haptic scene's settings.
    #[error("cannot set up the haptic scene: {0}")]
    Scene(#[from] SceneError),
    /// The single-rate tick's worker pool.
    #[error(transparent)]
    Pool(#[from] PoolError),
    /// The two loops.
    #[error(transparent)]
    TwoLoops(#[from] TwoLoopError),
}

/// The simulation of `cnn` (its constraints and loads set) with `spec`'s
/// tool and device, stepped as `loops` says: a [`SceneSim`] single-rate,
/// a [`TwoLoopSim`] (which starts its physics thread) on two loops, a
/// [`TwoRateSim`] in simulated time; `label` names it in reports.
pub fn simulation<T: Real>(
    cnn: hapticell_core::Cnn<T>,
    spec: &SceneSpec,
    label: &str,
    loops: Loops,
) -> Result<Box<dyn Simulation>, SessionError> {
    let scene = HapticScene::new(cnn, spec.scene_config(&loops))?;
    Ok(match loops {
        Loops::SingleRate { threads } => Box::new(SceneSim::with_threads(scene, label, threads)?),
        Loops::Two { config, tick_s } => Box::new(TwoLoopSim::start(scene, label, config, tick_s)?),
        Loops::Simulated { period_ticks } => Box::new(TwoRateSim::new(scene, period_ticks, label)),
    })
}
