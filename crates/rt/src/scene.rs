//! The adapter from `hapticell_core`'s haptic scene (collision, contact,
//! the CNN step and the force pipeline of one tick) to the runtime's
//! [`Simulation`].
//!
//! Faults it reports to the runtime's safety stage (which then zeroes the
//! force on that tick, counts a `non_finite` event and resets the model):
//!
//! * any [`hapticell_core::haptics::Fault`] of the scene (NaN or infinity
//!   in the device input, the state, the loads or the force);
//! * a **runaway** state: the network's output saturation clamped a
//!   displacement on this tick. With the default displacement scale (the
//!   organ's own extent) that happens only to an exploding state, long
//!   before it overflows to infinity. [`SceneSim::with_runaway_check`]
//!   turns it off for a model whose scale is set small on purpose.
//!
//! Each tick's stage times (`hapticell_core::haptics::timing`) are kept
//! for [`Simulation::stage_times`], from which the runtime builds the
//! per-stage percentiles of its report.
//!
//! # Threads
//!
//! [`SceneSim::with_threads`] gives the scene's network a persistent
//! [`Pool`] of `threads` (the haptic thread included): the f32 fast kernels
//! of every solve and step inside the tick share their fixed chunks between
//! the threads, with bit-identical results whatever the count (so a
//! recording replays with any thread count). The default, [`SceneSim::new`],
//! is one thread: the tick runs on the haptic thread alone, as before.
//! With two threads the worker spins between the kernels of a tick and for
//! [`Pool::spin`] after the last one, then parks; the adapter wakes it at
//! the start of each tick, so at 1 kHz it mostly spins: it costs a second
//! core.

use std::sync::Arc;

use hapticell_core::exec::ExecHandle;
use hapticell_core::haptics::HapticScene;
use hapticell_core::haptics::timing::StageTimes;
use hapticell_core::{Cnn, Material, Real};

use crate::device::DeviceInput;
use crate::sim::{SimOutput, Simulation, TissueState};
use crate::workers::{Pool, PoolError};
/// The external loads a reset restores: a scenario's loads, kept when the
/// simulation is built, so that a reset also clears what a fault (a NaN
/// written into a load) or a client left in them.
#[derive(Debug, Clone, Default)]
pub struct RestLoads {
    loads_n: Vec<(hapticell_core::NodeId, [f64; 3])>,
}

impl RestLoads {
    /// The nonzero nodal forces (N) of `cnn` now.
    pub fn of<T: Real>(cnn: &Cnn<T>) -> Self {
        Self {
            loads_n: cnn
                .cells()
                .map(|n| (n, cnn.force(n)))
                .filter(|(_, f)| *f != [0.0; 3])
                .collect(),
        }
    }

    /// Puts them back: every other force cleared.
    pub fn restore<T: Real>(&self, cnn: &mut Cnn<T>) {
        cnn.clear_forces();
        for &(n, f) in &self.loads_n {
            cnn.set_force(n, f);
        }
    }
}

/// A [`HapticScene`] as the runtime's simulation.
#[derive(Debug, Clone)]
pub struct SceneSim<T: Real> {
    scene: HapticScene<T>,
    label: String,
    pool: Option<Arc<Pool>>,
    runaway_check: bool,
    /// The scenario's non-zero external loads (N), restored by a reset.
    rest_loads: RestLoads,
    /// The stage times of the last tick (ns).
    last_stage_times: StageTimes,
    /// Held cells and indentation (m) of the last tick.
    last_contact: (usize, f64),
}

impl<T: Real> SceneSim<T> {
    /// Wraps a scene; `label` names it in reports.
    ///
    /// The loads the scene holds now are its scenario's: a reset
    /// restores them (a fault may have written NaN into one).
    pub fn new(scene: HapticScene<T>, label: impl Into<String>) -> Self {
        let mut s = Self {
            scene,
            label: label.into(),
            pool: None,
            runaway_check: true,
            rest_loads: RestLoads::default(),
            last_stage_times: StageTimes::default(),
            last_contact: (0, 0.0),
        };
        s.keep_current_loads();
        s
    }

    /// Takes the scene's current external loads as the ones a reset
    /// restores (call it after changing loads through
    /// [`SceneSim::scene_mut`] between runs).
    pub fn keep_current_loads(&mut self) {
        self.rest_loads = RestLoads::of(self.scene.cnn());
    }

    /// Whether a saturated output (a runaway state) counts as a fault (on
    /// by default).
    pub fn with_runaway_check(mut self, on: bool) -> Self {
        self.runaway_check = on;
        self
    }

    /// Wraps a scene whose solves share `threads` threads (the haptic
    /// thread and `threads - 1` persistent workers, see the module docs);
    /// `threads = 1` is [`SceneSim::new`].
    pub fn with_threads(
        scene: HapticScene<T>,
        label: impl Into<String>,
        threads: usize,
    ) -> Result<Self, PoolError> {
        let mut s = Self::new(scene, label);
        s.set_threads(threads)?;
        Ok(s)
    }

    /// Changes the number of threads of the scene's solves (between runs).
    pub fn set_threads(&mut self, threads: usize) -> Result<(), PoolError> {
        if threads == 1 {
            self.pool = None;
            self.scene.cnn_mut().set_executor(ExecHandle::serial());
            return Ok(());
        }
        let pool = Arc::new(Pool::new(threads)?);
        self.scene.cnn_mut().set_executor(ExecHandle(pool.clone()));
        self.pool = Some(pool);
        Ok(())
    }

    /// Threads the scene's solves share (1: the haptic thread alone).
    pub fn threads(&self) -> usize {
        self.pool.as_ref().map_or(1, |p| p.threads())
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
        if let Some(p) = &self.pool {
            p.wake();
        }
        let o = self.scene.tick(input.position_m, dt_s);
        self.last_stage_times = o.stage_times;
        self.last_contact = (o.contacts, o.indentation_m);
        SimOutput {
            force_n: o.force_n,
            contact: o.contact,
            tool_m: o.tool_center_m,
            fault: o.fault.is_some() || (self.runaway_check && o.solve.saturated > 0),
            stalled: false,
        }
    }

    fn reset(&mut self) {
        // The scene's reset keeps the loads (they are the scenario's), so
        // a NaN written into one would survive it: put them back too.
        self.scene.reset();
        self.rest_loads.restore(self.scene.cnn_mut());
    }

    fn nodes(&self) -> usize {
        self.scene.cnn().cell_count()
    }

    fn tissue(&self) -> Option<TissueState> {
        Some(TissueState {
            contacts: self.last_contact.0,
            indentation_m: self.last_contact.1,
            metrics: *self.scene.metrics(),
            fault: self.scene.fault(),
        })
    }

    fn set_material(&mut self, id: u16, material: Material) -> bool {
        self.scene.cnn_mut().set_material(id, material).is_ok()
    }

    fn reset_metrics(&mut self) {
        self.scene.reset_metrics();
    }

    /// The scene's stage times of the last tick (kept through a reset, so
    /// the tick that faulted still reports the stages it ran).
    fn stage_times(&self) -> Option<StageTimes> {
        Some(self.last_stage_times)
    }

    fn name(&self) -> String {
        self.label.clone()
    }

    fn field_len(&self) -> usize {
        3 * self.scene.cnn().cell_count()
    }

    fn write_field(&self, out: &mut [f32]) {
        copy_field(self.scene.cnn(), out);
    }
}

/// The displacements of `cnn`'s cells (m, xyz interleaved, f32) into
/// `out` (`3 * cells` long). Allocates nothing.
pub fn copy_field<T: Real>(cnn: &hapticell_core::Cnn<T>, out: &mut [f32]) {
    for (chunk, n) in out.chunks_exact_mut(3).zip(cnn.cells()) {
        let u = cnn.displacement(n);
        chunk[0] = u[0] as f32;
        chunk[1] = u[1] as f32;
        chunk[2] = u[2] as f32;
    }
}
