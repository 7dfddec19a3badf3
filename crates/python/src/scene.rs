//! `HapticScene`: a tissue, a tool and a device, stepped one haptic tick
//! at a time from Python.

use std::time::Instant;

use hapticell_core::haptics::{self, DeviceSpec, SceneConfig, TickOutput, TwoRateScene};
use hapticell_core::{Components, Method, Region};
use numpy::ndarray::Array1;
use numpy::{IntoPyArray, PyArray1, PyArray2, PyReadonlyArray2};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;

use crate::model::{Material, Model, rows};
use crate::{SceneError, vec3};

/// The scene's network: every tick steps it (single-rate), or a physics
/// step every `period` ticks with the force rendered from its contact model
/// in between (the two loops of `hapticell run`, in simulated time).
enum Engine {
    Single(Box<haptics::HapticScene<f64>>),
    TwoRate(Box<TwoRateScene<f64>>),
}

impl Engine {
    fn tick(&mut self, p: [f64; 3], dt_s: f64) -> TickOutput {
        match self {
            Engine::Single(s) => s.tick(p, dt_s),
            Engine::TwoRate(s) => s.tick(p, dt_s),
        }
    }
    fn scene(&self) -> &haptics::HapticScene<f64> {
        match self {
            Engine::Single(s) => s,
            Engine::TwoRate(s) => s.physics().scene(),
        }
    }
    fn reset(&mut self) {
        match self {
            Engine::Single(s) => s.reset(),
            Engine::TwoRate(s) => s.reset(),
        }
    }
}

/// A tissue, a spherical tool and a device's limits: `tick(p)` moves the
/// tool centre to `p` (m, scene frame), steps the tissue by `dt_s` and
/// returns the force to render (N, after the safety pipeline: bounded by
/// the device, rate-limited, zero on a fault).
///
/// `support` holds the tissue: `"bottom"` (default: the nodes of the lowest
/// layer fixed, an organ on a table), `None`, or a box `(min_m, max_m)`
/// whose nodes are fixed. `physics_period_ticks` (default 1, single-rate)
/// steps the network every that many ticks and renders the force in
/// between from its contact model, as `hapticell run`'s two loops do.
#[pyclass(module = "hapticell")]
pub struct HapticScene {
    engine: Engine,
    last: TickOutput,
    ticks: u64,
    surface: Option<hapticell_mesh::SurfaceEmbedding>,
}

/// How the tissue is held: `"bottom"` or a box `(min_m, max_m)`.
#[derive(FromPyObject)]
pub enum Support {
    /// `"bottom"`.
    Name(String),
    /// `(min_m, max_m)`.
    Box(Vec<f64>, Vec<f64>),
}

fn support_region(support: &Support, model: &Model) -> PyResult<Region> {
    match support {
        Support::Name(s) if s == "bottom" => {
            // The lowest layer of nodes: a box a quarter spacing around
            // it (finite: a region's tolerance scales with its size).
            let (lo, hi) = model.bounds();
            let q = 0.25 * model.cnn.grid().spacing_m();
            Ok(Region::Box {
                min: [lo[0] - q, lo[1] - q, lo[2] - q],
                max: [hi[0] + q, hi[1] + q, lo[2] + q],
            })
        }
        Support::Name(s) => Err(PyValueError::new_err(format!(
            "support = {s:?}: use \"bottom\", None or a box (min_m, max_m)"
        ))),
        Support::Box(lo, hi) => {
            let three = |v: &[f64], what: &str| -> PyResult<[f64; 3]> {
                <[f64; 3]>::try_from(v)
                    .ok()
                    .filter(|p| p.iter().all(|x| !x.is_nan()))
                    .ok_or_else(|| {
                        PyValueError::new_err(format!("support {what}: expected three numbers"))
                    })
            };
            Ok(Region::Box {
                min: three(lo, "min_m")?,
                max: three(hi, "max_m")?,
            })
        }
    }
}

#[pymethods]
impl HapticScene {
    #[new]
    #[pyo3(signature = (model, material, tool_radius_m, *, support=Some(Support::Name("bottom".into())), device="falcon", physics_period_ticks=1, iterations=25, tolerance=1e-6, method=None))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        model: &Model,
        material: Material,
        tool_radius_m: f64,
        support: Option<Support>,
        device: &str,
        physics_period_ticks: u32,
        iterations: usize,
        tolerance: f64,
        method: Option<&str>,
    ) -> PyResult<Self> {
        let mut cnn = model.cnn.clone();
        cnn.set_material(0, material.inner)
            .map_err(|e| SceneError::new_err(format!("material: {e}")))?;
        let region = support.map(|s| support_region(&s, model)).transpose()?;
        if let Some(r) = &region {
            let nodes = cnn.cells_in(r);
            if nodes.is_empty() {
                return Err(SceneError::new_err("support: the box holds no node"));
            }
            for n in nodes {
                cnn.fix(n, Components::ALL, [0.0; 3]);
            }
        }
        let mut cfg = SceneConfig::new(tool_radius_m);
        cfg.device = DeviceSpec::preset(device).ok_or_else(|| {
            SceneError::new_err(format!(
                "device = {device:?}: use one of {:?}",
                DeviceSpec::PRESET_NAMES
            ))
        })?;
        if iterations == 0 {
            return Err(SceneError::new_err("iterations: at least 1 per tick"));
        }
        if !(tolerance.is_finite() && tolerance > 0.0) {
            return Err(SceneError::new_err(format!(
                "tolerance = {tolerance}: must be positive"
            )));
        }
        cfg.solve.max_iterations = iterations;
        cfg.solve.tolerance = tolerance;
        // The physics steps of two rates relax as `hapticell run`'s do.
        cfg.solve.method = match method {
            None if physics_period_ticks > 1 => Method::MgCg,
            None => Method::Cg,
            Some(name) => Method::ALL
                .into_iter()
                .find(|m| m.name() == name)
                .ok_or_else(|| {
                    PyValueError::new_err(format!(
                        "method = {name:?}: use \"cg\", \"mgcg\" or \"jacobi\""
                    ))
                })?,
        };
        let scene =
            haptics::HapticScene::new(cnn, cfg).map_err(|e| SceneError::new_err(e.to_string()))?;
        let engine = match physics_period_ticks {
            0 => return Err(SceneError::new_err("physics_period_ticks: at least 1")),
            1 => Engine::Single(Box::new(scene)),
            m if m <= 1000 => Engine::TwoRate(Box::new(TwoRateScene::new(scene, m))),
            m => {
                return Err(SceneError::new_err(format!(
                    "physics_period_ticks = {m}: at most 1000"
                )));
            }
        };
        Ok(Self {
            engine,
            last: TickOutput::default(),
            ticks: 0,
            surface: model.surface.clone(),
        })
    }

    /// Moves the tool centre to `tool_position_m` (m), steps the tissue by
    /// `dt_s` (s) and returns the force to render, shape `(3,)` (N).
    #[pyo3(signature = (tool_position_m, dt_s=0.001))]
    fn tick<'py>(
        &mut self,
        py: Python<'py>,
        tool_position_m: &Bound<'py, PyAny>,
        dt_s: f64,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let p = vec3(tool_position_m, "tool_position_m")?;
        if !(dt_s.is_finite() && dt_s > 0.0) {
            return Err(PyValueError::new_err(format!(
                "dt_s = {dt_s}: must be a positive number of seconds"
            )));
        }
        self.last = self.engine.tick(p, dt_s);
        self.ticks += 1;
        Ok(PyArray1::from_slice(py, &self.last.force_n))
    }

    /// Ticks along a path: `positions_m` `(n, 3)` (m), one tick of `dt_s`
    /// each; returns the forces `(n, 3)` (N). The loop runs in Rust.
    #[pyo3(signature = (positions_m, dt_s=0.001))]
    fn tick_path<'py>(
        &mut self,
        py: Python<'py>,
        positions_m: PyReadonlyArray2<'py, f64>,
        dt_s: f64,
    ) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let a = positions_m.as_array();
        if a.ncols() != 3 {
            return Err(PyValueError::new_err(format!(
                "positions_m: expected shape (n, 3), got {:?}",
                a.shape()
            )));
        }
        if !(dt_s.is_finite() && dt_s > 0.0) {
            return Err(PyValueError::new_err(format!(
                "dt_s = {dt_s}: must be a positive number of seconds"
            )));
        }
        let mut out = Vec::with_capacity(a.nrows());
        for r in a.rows() {
            self.last = self.engine.tick([r[0], r[1], r[2]], dt_s);
            self.ticks += 1;
            out.push(self.last.force_n);
        }
        Ok(rows(out).into_pyarray(py))
    }

    /// The nodes' displacements `(node_count, 3)` (m), in the order of
    /// `Model.node_positions_m`: a copy (the engine stores x, y and z
    /// apart, and steps them in place on the next tick).
    fn displacements<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        let cnn = self.engine.scene().cnn();
        rows(cnn.cells().map(|n| cnn.displacement(n)).collect()).into_pyarray(py)
    }

    /// The deformed surface's vertices `(V, 3)` (m), triangles as in
    /// `Model.surface`; `None` for a model without an embedded surface.
    fn surface_positions<'py>(&self, py: Python<'py>) -> Option<Bound<'py, PyArray2<f64>>> {
        let s = self.surface.as_ref()?;
        let cnn = self.engine.scene().cnn();
        let mut out = Vec::new();
        s.deform(
            |[i, j, k]| cnn.node(i, j, k).map_or([0.0; 3], |n| cnn.displacement(n)),
            &mut out,
        );
        Some(
            rows(
                out.into_iter()
                    .map(|p| p.map(f64::from))
                    .collect::<Vec<_>>(),
            )
            .into_pyarray(py),
        )
    }

    /// Back to rest: displacements, contacts, the force pipeline and the
    /// tick count.
    fn reset(&mut self) {
        self.engine.reset();
        self.last = TickOutput::default();
        self.ticks = 0;
    }

    /// Whether the tool touched the tissue on the last tick.
    #[getter]
    fn contact(&self) -> bool {
        self.last.contact
    }
    /// The tissue's force on the tool on the last tick before the safety
    /// pipeline, `(3,)` (N).
    #[getter]
    fn raw_force_n<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        PyArray1::from_slice(py, &self.last.raw_force_n)
    }
    /// The indentation of the last tick: the largest displacement of a
    /// held node (m).
    #[getter]
    fn indentation_m(&self) -> f64 {
        self.last.indentation_m
    }
    /// Why the last tick's force was forced to zero, or `None`.
    #[getter]
    fn fault(&self) -> Option<String> {
        self.last.fault.map(|f| f.to_string())
    }
    /// Ticks since construction or `reset()`.
    #[getter]
    fn ticks(&self) -> u64 {
        self.ticks
    }
    /// Number of nodes.
    #[getter]
    fn node_count(&self) -> usize {
        self.engine.scene().cnn().cell_count()
    }
    /// Ticks per physics step (1: single-rate).
    #[getter]
    fn physics_period_ticks(&self) -> u32 {
        match &self.engine {
            Engine::Single(_) => 1,
            Engine::TwoRate(s) => s.period_ticks(),
        }
    }
}

/// Times each tick of `scene` along `positions_m` `(n, 3)` in Rust (no
/// Python between ticks): the seconds of every tick, shape `(n,)`. For
/// comparing a tick from Python with the same tick from Rust.
#[pyfunction]
#[pyo3(signature = (scene, positions_m, dt_s=0.001))]
pub fn time_ticks<'py>(
    py: Python<'py>,
    scene: &mut HapticScene,
    positions_m: PyReadonlyArray2<'py, f64>,
    dt_s: f64,
) -> PyResult<Bound<'py, PyArray1<f64>>> {
    let a = positions_m.as_array();
    if a.ncols() != 3 {
        return Err(PyValueError::new_err("positions_m: expected shape (n, 3)"));
    }
    let mut times = Vec::with_capacity(a.nrows());
    for r in a.rows() {
        let t0 = Instant::now();
        let o = scene.engine.tick([r[0], r[1], r[2]], dt_s);
        times.push(t0.elapsed().as_secs_f64());
        scene.last = o;
        scene.ticks += 1;
    }
    Ok(Array1::from(times).into_pyarray(py))
}
