//! `Scenario` and `SimulationResult`: the scenario format of
//! `hapticell simulate`, loaded from a file or built from a dict, run
//! through the command line's own code.

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};

use hapticell::cmd::simulate::{Outputs, RunResult, simulate_into};
use hapticell::output::{OutDir, atomic_write};
use hapticell::scenario::build::Model;
use hapticell::scenario::{MAX_SCENARIO_BYTES, Scenario as Sc, read_text};
use numpy::ndarray::{Array1, Array3};
use numpy::{IntoPyArray, PyArray1, PyArray2, PyArray3};
use pyo3::prelude::*;
use pyo3::types::PyList;

use crate::model::rows;
use crate::{RunError, ScenarioError, interruptible, json_to_py, py_err};

/// A checked scenario (the format of `hapticell simulate`, see
/// docs/scenario-format.md): `Scenario.load(path)`, or
/// `Scenario.from_dict(d)` with the file's sections as keys.
#[pyclass(module = "hapticell", frozen)]
pub struct Scenario {
    inner: Sc,
    text: String,
}

fn scenario_err(e: hapticell::scenario::ScenarioError) -> PyErr {
    ScenarioError::new_err(hapticell::one_line(&e.to_string()))
}

#[pymethods]
impl Scenario {
    /// Reads and checks a scenario file (TOML, SI units).
    #[staticmethod]
    fn load(path: PathBuf) -> PyResult<Self> {
        let text = read_text(&path, MAX_SCENARIO_BYTES).map_err(|e| {
            ScenarioError::new_err(hapticell::one_line(&format!(
                "{}: cannot read the scenario file: {e}",
                path.display()
            )))
        })?;
        let inner = Sc::parse(&path, text.clone()).map_err(scenario_err)?;
        Ok(Self { inner, text })
    }

    /// Checks a scenario given as TOML text; `name` names it in errors and
    /// in summary.json, and relative file names are resolved against
    /// `base_dir`.
    #[staticmethod]
    #[pyo3(signature = (text, name="scenario", base_dir=PathBuf::from(".")))]
    fn from_toml(text: String, name: &str, base_dir: PathBuf) -> PyResult<Self> {
        let path = base_dir.join(format!("{name}.toml"));
        let inner = Sc::parse(&path, text.clone()).map_err(scenario_err)?;
        Ok(Self { inner, text })
    }

    /// A scenario from a dict with the file's sections as keys (see
    /// docs/scenario-format.md): `{"material": {...}, "domain": {...},
    /// "fixed": [{...}], "tool": {"radius": 0.005, "path": array_n_by_4}}`.
    /// numpy arrays are accepted wherever a list is; relative file names
    /// are resolved against `base_dir`; `name` names it in errors and in
    /// summary.json.
    #[staticmethod]
    #[pyo3(signature = (data, name="scenario", base_dir=PathBuf::from(".")))]
    fn from_dict(data: &Bound<'_, PyAny>, name: &str, base_dir: PathBuf) -> PyResult<Self> {
        let value = to_toml(data, name)?;
        if !value.is_table() {
            return Err(ScenarioError::new_err(format!(
                "{name}: a scenario is a dict of sections"
            )));
        }
        let text =
            toml::to_string(&value).map_err(|e| ScenarioError::new_err(format!("{name}: {e}")))?;
        Self::from_toml(text, name, base_dir)
    }

    /// The scenario's TOML text (as read, or as built from a dict).
    #[getter]
    fn toml(&self) -> &str {
        &self.text
    }

    /// Runs the scenario headless, as fast as it goes (`hapticell
    /// simulate`), and returns its result; `vtk` and `plots` say whether
    /// the VTK files and PNG plots are made for `SimulationResult.write`.
    /// Releases the GIL; Ctrl-C stops it.
    #[pyo3(signature = (*, vtk=true, plots=true))]
    fn simulate(&self, py: Python<'_>, vtk: bool, plots: bool) -> PyResult<SimulationResult> {
        let model = Model::build(&self.inner).map_err(scenario_err)?;
        let staging = Arc::new(Staging::new().map_err(py_err)?);
        let out = OutDir {
            root: staging.root.clone(),
        };
        let sc = &self.inner;
        let r = interruptible(py, move |stop| {
            simulate_into(sc, model, &out, &Outputs { vtk, plots }, Some(&stop))
        })?
        .map_err(py_err)?;
        Ok(SimulationResult::new(r, staging, String::new()))
    }

    fn __repr__(&self) -> String {
        format!("Scenario({})", self.inner.source.file.display())
    }
}

/// A Python value as TOML: dicts, lists, tuples, numpy arrays and
/// scalars, strings, booleans; `None` has no TOML form.
fn to_toml(obj: &Bound<'_, PyAny>, at: &str) -> PyResult<toml::Value> {
    use pyo3::types::{PyBool, PyDict, PyFloat, PyInt, PyString, PyTuple};
    let bad = |why: &str| ScenarioError::new_err(format!("{at}: {why}"));
    if obj.is_instance_of::<PyBool>() {
        return Ok(toml::Value::Boolean(obj.extract()?));
    }
    if obj.is_instance_of::<PyInt>() {
        return Ok(toml::Value::Integer(
            obj.extract().map_err(|_| bad("an integer out of range"))?,
        ));
    }
    if obj.is_instance_of::<PyFloat>() {
        let x: f64 = obj.extract()?;
        return Ok(toml::Value::Float(x));
    }
    if obj.is_instance_of::<PyString>() {
        return Ok(toml::Value::String(obj.extract()?));
    }
    if let Ok(d) = obj.cast::<PyDict>() {
        let mut t = toml::map::Map::new();
        for (k, v) in d.iter() {
            let key: String = k.extract().map_err(|_| bad("a key that is not a string"))?;
            if v.is_none() {
                continue;
            }
            let here = format!("{at}.{key}");
            t.insert(key, to_toml(&v, &here)?);
        }
        return Ok(toml::Value::Table(t));
    }
    if obj.is_instance_of::<PyList>() || obj.is_instance_of::<PyTuple>() {
        let mut a = Vec::new();
        for (i, v) in obj.try_iter()?.enumerate() {
            a.push(to_toml(&v?, &format!("{at}[{i}]"))?);
        }
        return Ok(toml::Value::Array(a));
    }
    if obj.hasattr("tolist")? {
        // numpy arrays and scalars.
        return to_toml(&obj.call_method0("tolist")?, at);
    }
    if obj.is_none() {
        return Err(bad("None has no value in a scenario; leave the key out"));
    }
    Err(bad(&format!(
        "a {} is not a scenario value",
        obj.get_type().name()?
    )))
}

/// A private folder the files of one `simulate()` are made in, removed
/// with the last result that refers to it.
struct Staging {
    root: PathBuf,
}

impl Staging {
    fn new() -> anyhow::Result<Self> {
        static NEXT: AtomicU64 = AtomicU64::new(0);
        let root = std::env::temp_dir().join(format!(
            "hapticell-py-{}-{}",
            std::process::id(),
            NEXT.fetch_add(1, Ordering::Relaxed)
        ));
        let _ = std::fs::remove_dir_all(&root);
        std::fs::create_dir_all(&root)
            .map_err(|e| anyhow::anyhow!("cannot create {}: {e}", root.display()))?;
        Ok(Self { root })
    }
}

impl Drop for Staging {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.root);
    }
}

/// What `Scenario.simulate()` gave: the series of probes.csv,
/// reaction.csv and tool.csv as numpy arrays, `summary` (summary.json as
/// a dict) and `write(out_dir)` for the files `hapticell simulate` writes.
#[pyclass(module = "hapticell", frozen)]
pub struct SimulationResult {
    result: RunResult,
    staging: Arc<Staging>,
    /// The sub-folder of a sweep's run (`v0.05/`), empty at the top.
    prefix: String,
}

impl SimulationResult {
    fn new(result: RunResult, staging: Arc<Staging>, prefix: String) -> Self {
        Self {
            result,
            staging,
            prefix,
        }
    }
}

fn copy_tree(from: &Path, to: &Path, files: &mut Vec<String>, rel: &str) -> anyhow::Result<()> {
    let mut entries: Vec<_> = std::fs::read_dir(from)?.collect::<Result<_, _>>()?;
    entries.sort_by_key(|e| e.file_name());
    for e in entries {
        let name = e.file_name().to_string_lossy().into_owned();
        let r = format!("{rel}{name}");
        if e.file_type()?.is_dir() {
            copy_tree(&e.path(), &to.join(&name), files, &format!("{r}/"))?;
        } else {
            atomic_write(&to.join(&name), &std::fs::read(e.path())?)?;
            files.push(r);
        }
    }
    Ok(())
}

#[pymethods]
impl SimulationResult {
    /// summary.json as a dict.
    #[getter]
    fn summary<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        json_to_py(py, &self.result.summary)
    }

    /// The output times of probes.csv `(T,)` (s).
    #[getter]
    fn times_s<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        let t: Vec<f64> = match self.result.probes.first() {
            Some((_, pts)) => pts.iter().map(|p| p.0).collect(),
            None => self.result.applied.iter().map(|p| p.0).collect(),
        };
        Array1::from(t).into_pyarray(py)
    }

    /// The probes' names, in the scenario's order.
    #[getter]
    fn probe_names(&self) -> Vec<String> {
        self.result.probes.iter().map(|p| p.0.clone()).collect()
    }

    /// The probes' displacements `(P, T, 3)` (m) at `times_s`.
    #[getter]
    fn probe_displacements_m<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray3<f64>> {
        let p = self.result.probes.len();
        let t = self.result.probes.first().map_or(0, |s| s.1.len());
        let mut a = Array3::zeros((p, t, 3));
        for (i, (_, pts)) in self.result.probes.iter().enumerate() {
            for (j, &(_, u)) in pts.iter().enumerate() {
                for c in 0..3 {
                    a[[i, j, c]] = u[c];
                }
            }
        }
        a.into_pyarray(py)
    }

    /// The total reaction on the driven nodes `(T, 3)` (N) at `times_s`
    /// (reaction.csv), or `None` without a `[[displacement]]`.
    #[getter]
    fn reaction_n<'py>(&self, py: Python<'py>) -> Option<Bound<'py, PyArray2<f64>>> {
        if self.result.reaction.is_empty() {
            return None;
        }
        Some(rows(self.result.reaction.iter().map(|r| r.1).collect()).into_pyarray(py))
    }

    /// The times of tool.csv `(N,)` (s), or `None` without a `[tool]`.
    #[getter]
    fn tool_times_s<'py>(&self, py: Python<'py>) -> Option<Bound<'py, PyArray1<f64>>> {
        (!self.result.tool.is_empty())
            .then(|| Array1::from_iter(self.result.tool.iter().map(|s| s.t_s)).into_pyarray(py))
    }

    /// The tool centre `(N, 3)` (m), or `None` without a `[tool]`.
    #[getter]
    fn tool_position_m<'py>(&self, py: Python<'py>) -> Option<Bound<'py, PyArray2<f64>>> {
        (!self.result.tool.is_empty())
            .then(|| rows(self.result.tool.iter().map(|s| s.center_m).collect()).into_pyarray(py))
    }

    /// The force on the tool after the safety pipeline `(N, 3)` (N): what a
    /// device would render; `None` without a `[tool]`.
    #[getter]
    fn tool_force_n<'py>(&self, py: Python<'py>) -> Option<Bound<'py, PyArray2<f64>>> {
        (!self.result.tool.is_empty())
            .then(|| rows(self.result.tool.iter().map(|s| s.force_n).collect()).into_pyarray(py))
    }

    /// Contact at each row of tool.csv `(N,)`, or `None` without a `[tool]`.
    #[getter]
    fn tool_contact<'py>(&self, py: Python<'py>) -> Option<Bound<'py, PyArray1<bool>>> {
        (!self.result.tool.is_empty())
            .then(|| Array1::from_iter(self.result.tool.iter().map(|s| s.contact)).into_pyarray(py))
    }

    /// A velocity sweep's runs as `[(velocity_m_s, SimulationResult)]`;
    /// empty for a single run.
    #[getter]
    fn runs<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyList>> {
        let list = PyList::empty(py);
        for (v, r) in &self.result.runs {
            let label = r.summary["dir"]
                .as_str()
                .map_or_else(|| format!("v{v}/"), |d| format!("{d}/"));
            let sub = SimulationResult::new(r.clone(), Arc::clone(&self.staging), label);
            list.append((*v, Py::new(py, sub)?))?;
        }
        Ok(list)
    }

    /// Writes the files `hapticell simulate` writes for this scenario into
    /// `out_dir` (created; a non-empty folder is refused unless `force`),
    /// each atomically; returns their names.
    #[pyo3(signature = (out_dir, *, force=false))]
    fn write(&self, out_dir: PathBuf, force: bool) -> PyResult<Vec<String>> {
        let out = OutDir::prepare(&out_dir, force).map_err(py_err)?;
        let from = self.staging.root.join(&self.prefix);
        let mut files = Vec::new();
        copy_tree(&from, &out.root, &mut files, "")
            .map_err(|e| RunError::new_err(hapticell::one_line(&format!("{e:#}"))))?;
        Ok(files)
    }

    fn __repr__(&self) -> String {
        let s = &self.result.summary;
        format!(
            "SimulationResult({} nodes, {} output times, max displacement {} m)",
            s["nodes"],
            self.result
                .probes
                .first()
                .map_or(self.result.applied.len(), |p| p.1.len()),
            s["max_displacement"]
        )
    }
}
