//! The adapter from `hapticell_core`'s haptic scene (collision, contact,
//! the CNN step and the force pipeline of one tick) to the runtime's
//! [`Simulation`].

use hapticell_core::Real;
use hapticell_core::haptics::{self, HapticScene};

use crate::device::{DeviceInput, DeviceSpec};
use crate::sim::{SimOutput, Simulation};

/// A [`HapticScene`] as the runtime's simulation.
#[derive(Debug, Clone)]
pub struct SceneSim<T: Real> {
    scene: HapticScene<T>,
    label: String,
}

impl<T: Real> SceneSim<T> {
    /// Wraps a scene; `label` names it in reports.
    pub fn new(scene: HapticScene<T>, label: impl Into<String>) -> Self {
        Self {
            scene,
            label: label.into(),
        }
    }

    /// The scene.
    pub fn scene(&self) -> &HapticScene<T> {
        &self.scene
    }

    /// The scene, mutably (between runs, or for fault injection in tests).
    pub fn scene_mut(&mut self) -> &mut HapticScene<T> {
        &mut self.scene
    }
}

impl<T: Real> Simulation for SceneSim<T> {
    fn tick(&mut self, input: &DeviceInput, dt_s: f64) -> SimOutput {
        let o = self.scene.tick(input.position_m, dt_s);
        SimOutput {
            force_n: o.force_n,
            contact: o.contact,
            tool_m: o.tool_center_m,
            fault: o.fault.is_some(),
        }
    }

    fn reset(&mut self) {
        self.scene.reset();
    }

    fn nodes(&self) -> usize {
        self.scene.cnn().cell_count()
    }

    fn name(&self) -> String {
        self.label.clone()
    }

    fn field_len(&self) -> usize {
        3 * self.scene.cnn().cell_count()
    }

    fn write_field(&self, out: &mut [f32]) {
        let cnn = self.scene.cnn();
        for (chunk, n) in out.chunks_exact_mut(3).zip(cnn.cells()) {
            let u = cnn.displacement(n);
            chunk[0] = u[0] as f32;
            chunk[1] = u[1] as f32;
            chunk[2] = u[2] as f32;
        }
    }
}

/// The runtime's device limits from the engine's device specification.
pub fn spec_from_core(d: &haptics::DeviceSpec) -> DeviceSpec {
    DeviceSpec {
        name: d.name.to_string(),
        max_force_n: d.max_force_n,
        max_stiffness_n_per_m: d.max_stiffness_n_per_m,
        max_damping_n_s_per_m: d.max_damping_n_s_per_m,
        workspace_radius_m: d.workspace_radius_m,
    }
}
