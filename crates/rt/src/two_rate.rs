//! The two-loop algorithm in simulated time as the runtime's
//! [`Simulation`]: `hapticell_core::haptics::TwoRateScene` steps the whole
//! network every `period_ticks` haptic ticks on the calling thread and
//! renders the force from the contact model on every tick, as the physics
//! and haptic threads of [`crate::two_loop`] do, on one thread and a fixed
//! schedule. `simulate` with `[haptics] physics_period` runs the same
//! algorithm; the web viewer, which has no threads, steps its liver with it.
//!
//! ```
//! use hapticell_core::{Cnn, CnnParams, Components, Grid, Material, Region};
//! use hapticell_core::haptics::{HapticScene, SceneConfig};
//! use hapticell_rt::device::DeviceInput;
//! use hapticell_rt::two_rate::TwoRateSim;
//! use hapticell_rt::Simulation;
//! let grid = Grid::new_box([0.0; 3], 0.01, [6, 6, 3], Material::liver()).unwrap();
//! let mut cnn = Cnn::<f32>::new(grid, CnnParams::default()).unwrap();
//! for n in cnn.cells_in(&Region::Box { min: [-1.0; 3], max: [1.0, 1.0, 1e-9] }) {
//!     cnn.fix(n, Components::ALL, [0.0; 3]);
//! }
//! let scene = HapticScene::new(cnn, SceneConfig::new(0.01)).unwrap();
//! let mut sim = TwoRateSim::new(scene, 10, "block");
//! // The tool 2 mm into the top face (z = 3 cm) for 0.2 s of simulated time.
//! let input = DeviceInput { position_m: [0.025, 0.025, 0.038], ..DeviceInput::default() };
//! let mut out = sim.tick(&input, 1e-3);
//! for _ in 1..200 {
//!     out = sim.tick(&input, 1e-3);
//! }
//! assert!(out.contact && out.force_n[2] > 0.0);
//! assert_eq!(sim.physics_steps(), 20);
//! ```

use hapticell_core::haptics::timing::StageTimes;
use hapticell_core::haptics::{HapticScene, TwoRateScene};
use hapticell_core::{Material, Method, Real};

use crate::device::DeviceInput;
use crate::scene::{RestLoads, copy_field};
use crate::sim::{SimOutput, Simulation, TissueState};

/// A [`TwoRateScene`] as the runtime's simulation: physics every
/// `period_ticks` ticks, the contact model's force every tick.
#[derive(Debug, Clone)]
pub struct TwoRateSim<T: Real> {
    scene: TwoRateScene<T>,
    label: String,
    /// The scenario's non-zero external loads (N), restored by a reset.
    rest_loads: RestLoads,
    last_stage_times: StageTimes,
    last: (usize, f64, Option<hapticell_core::haptics::Fault>),
    dt_s: f64,
}

impl<T: Real> TwoRateSim<T> {
    /// `scene` (its constraints and loads set: a reset restores the loads
    /// it holds now) stepped every `period_ticks` haptic ticks (at least
    /// 1); `label` names it in reports.
    pub fn new(scene: HapticScene<T>, period_ticks: u32, label: impl Into<String>) -> Self {
        let rest_loads = RestLoads::of(scene.cnn());
        Self {
            scene: TwoRateScene::new(scene, period_ticks),
            label: label.into(),
            rest_loads,
            last_stage_times: StageTimes::default(),
            last: (0, 0.0, None),
            dt_s: 0.0,
        }
    }

    /// Haptic ticks per physics step.
    pub fn period_ticks(&self) -> u32 {
        self.scene.period_ticks()
    }

    /// Physics steps done since the start or the last reset.
    pub fn physics_steps(&self) -> u64 {
        self.scene.physics().steps()
    }

    /// The two halves.
    pub fn scene(&self) -> &TwoRateScene<T> {
        &self.scene
    }

    /// Builds what the physics' solver needs for steps of the period at
    /// haptic ticks of `dt_s` (the multigrid hierarchy), so that the first
    /// steps do not pay for it.
    fn prepare(&mut self, dt_s: f64) {
        let period_s = f64::from(self.scene.period_ticks()) * dt_s;
        let scene = self.scene.physics_mut().scene_mut();
        if scene.config().solve.method == Method::MgCg {
            scene.cnn_mut().prepare_mgcg(period_s, period_s);
        }
        self.dt_s = dt_s;
    }
}

impl<T: Real> Simulation for TwoRateSim<T> {
    fn tick(&mut self, input: &DeviceInput, dt_s: f64) -> SimOutput {
        if dt_s != self.dt_s && dt_s.is_finite() && dt_s > 0.0 {
            self.prepare(dt_s);
        }
        let o = self.scene.tick(input.position_m, dt_s);
        self.last_stage_times = o.stage_times;
        self.last = (o.contacts, o.indentation_m, o.fault);
        SimOutput {
            force_n: o.force_n,
            contact: o.contact,
            tool_m: o.tool_center_m,
            fault: o.fault.is_some(),
            stalled: false,
        }
    }

    fn reset(&mut self) {
        self.scene.reset();
        self.rest_loads
            .restore(self.scene.physics_mut().scene_mut().cnn_mut());
    }

    fn nodes(&self) -> usize {
        self.scene.physics().cnn().cell_count()
    }

    fn name(&self) -> String {
        self.label.clone()
    }

    fn field_len(&self) -> usize {
        3 * self.nodes()
    }

    /// The displacements of the last physics step.
    fn write_field(&self, out: &mut [f32]) {
        copy_field(self.scene.physics().cnn(), out);
    }

    fn stage_times(&self) -> Option<StageTimes> {
        Some(self.last_stage_times)
    }

    fn tissue(&self) -> Option<TissueState> {
        let (contacts, indentation_m, fault) = self.last;
        Some(TissueState {
            contacts,
            indentation_m,
            metrics: *self.scene.renderer().metrics(),
            fault,
        })
    }

    /// Applied before the next physics step; the solver's hierarchy is
    /// built again at once (this tick takes that long).
    fn set_material(&mut self, id: u16, material: Material) -> bool {
        let ok = self
            .scene
            .physics_mut()
            .scene_mut()
            .cnn_mut()
            .set_material(id, material)
            .is_ok();
        if ok && self.dt_s > 0.0 {
            self.prepare(self.dt_s);
        }
        ok
    }

    fn reset_metrics(&mut self) {
        self.scene.reset_metrics();
    }
}
