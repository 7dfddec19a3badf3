//! `hapticell._native`: the Python extension of hapticell (PyO3).
//!
//! The package `hapticell` (python/hapticell/__init__.py) re-exports what
//! is here; `_native.pyi` is its typed surface. Every quantity is SI and a
//! name carries its unit where the command line's does (`spacing_m`,
//! `force_n`). Errors are Python exceptions carrying the command line's
//! one-line messages; long calls (`simulate`, `run`, meshing) release the
//! GIL and stop on Ctrl-C.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Mutex, mpsc};
use std::time::Duration;

use pyo3::create_exception;
use pyo3::exceptions::PyException;
use pyo3::prelude::*;

mod live;
mod model;
mod scenario;
mod scene;

create_exception!(
    _native,
    HapticellError,
    PyException,
    "Base of every hapticell error; the message is the command line's one line."
);
create_exception!(
    _native,
    ScenarioError,
    HapticellError,
    "A scenario that cannot be read, checked or built: FILE:LINE: `KEY`: reason."
);
create_exception!(
    _native,
    MeshError,
    HapticellError,
    "A mesh that cannot be read or voxelized."
);
create_exception!(
    _native,
    SceneError,
    HapticellError,
    "A haptic scene that cannot be set up (a tool or device out of range)."
);
create_exception!(
    _native,
    RunError,
    HapticellError,
    "A simulation or real-time run that failed."
);

/// An error of the hapticell libraries as the Python exception of its kind,
/// with the message the command line prints (one line, causes after `: `).
pub(crate) fn py_err(e: anyhow::Error) -> PyErr {
    let msg = hapticell::one_line(&format!("{e:#}"));
    if e.downcast_ref::<hapticell::scenario::ScenarioError>()
        .is_some()
    {
        ScenarioError::new_err(msg)
    } else if e.downcast_ref::<hapticell_mesh::MeshError>().is_some() {
        MeshError::new_err(msg)
    } else {
        RunError::new_err(msg)
    }
}

/// Runs `work` on a worker thread with the GIL released, checking for
/// Ctrl-C (Python's signals) every 50 ms; on an interrupt it sets the stop
/// flag `work` watches, waits for it to finish, and raises the interrupt.
pub(crate) fn interruptible<T: Send>(
    py: Python<'_>,
    work: impl FnOnce(Arc<AtomicBool>) -> T + Send,
) -> PyResult<T> {
    let stop = Arc::new(AtomicBool::new(false));
    std::thread::scope(|s| {
        let (tx, rx) = mpsc::channel();
        let flag = Arc::clone(&stop);
        s.spawn(move || {
            let _ = tx.send(work(flag));
        });
        // A receiver is not shared between threads; the lock lends it to
        // the GIL-free closure.
        let rx = Mutex::new(rx);
        let wait = |d: Duration| py.detach(|| rx.lock().expect("never poisoned").recv_timeout(d));
        loop {
            match wait(Duration::from_millis(50)) {
                Ok(r) => return Ok(r),
                Err(mpsc::RecvTimeoutError::Timeout) => {
                    if let Err(interrupt) = py.check_signals() {
                        stop.store(true, Ordering::Relaxed);
                        let _ = wait(Duration::MAX);
                        return Err(interrupt);
                    }
                }
                Err(mpsc::RecvTimeoutError::Disconnected) => {
                    return Err(RunError::new_err(
                        "the worker thread ended without a result",
                    ));
                }
            }
        }
    })
}

/// Three numbers from a sequence or a numpy array (a point or a vector).
pub(crate) fn vec3(obj: &Bound<'_, PyAny>, what: &str) -> PyResult<[f64; 3]> {
    let v: Vec<f64> = match obj.extract::<numpy::PyReadonlyArrayDyn<'_, f64>>() {
        Ok(a) => a.as_array().iter().copied().collect(),
        Err(_) => obj.extract().map_err(|_| {
            pyo3::exceptions::PyTypeError::new_err(format!("{what}: expected three numbers"))
        })?,
    };
    match <[f64; 3]>::try_from(v.as_slice()) {
        Ok(p) if p.iter().all(|x| x.is_finite()) => Ok(p),
        Ok(_) => Err(pyo3::exceptions::PyValueError::new_err(format!(
            "{what}: must be finite"
        ))),
        Err(_) => Err(pyo3::exceptions::PyValueError::new_err(format!(
            "{what}: expected three numbers, got {}",
            v.len()
        ))),
    }
}

/// A JSON value as the Python object `json.loads` gives.
pub(crate) fn json_to_py<'py>(
    py: Python<'py>,
    v: &serde_json::Value,
) -> PyResult<Bound<'py, PyAny>> {
    py.import("json")?.call_method1("loads", (v.to_string(),))
}

#[pymodule]
fn _native(m: &Bound<'_, PyModule>) -> PyResult<()> {
    let py = m.py();
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    m.add("HapticellError", py.get_type::<HapticellError>())?;
    m.add("ScenarioError", py.get_type::<ScenarioError>())?;
    m.add("MeshError", py.get_type::<MeshError>())?;
    m.add("SceneError", py.get_type::<SceneError>())?;
    m.add("RunError", py.get_type::<RunError>())?;
    m.add_class::<model::Material>()?;
    m.add_class::<model::Model>()?;
    m.add_class::<scene::HapticScene>()?;
    m.add_class::<scenario::Scenario>()?;
    m.add_class::<scenario::SimulationResult>()?;
    m.add_function(wrap_pyfunction!(live::run, m)?)?;
    m.add_function(wrap_pyfunction!(scene::time_ticks, m)?)?;
    Ok(())
}
