//! `hapticell.run`: the real-time loop of `hapticell run`, from Python.

use std::path::PathBuf;

use clap::Parser;
use hapticell::cmd::run::{RunArgs, run_with};
use hapticell::live::Stop;
use pyo3::prelude::*;

use crate::{interruptible, json_to_py, py_err};

#[derive(Parser)]
#[command(name = "run", no_binary_name = true)]
struct RunCli {
    #[command(flatten)]
    args: RunArgs,
}

/// Runs the real-time haptic loop on a scenario, as `hapticell run` does,
/// and returns stats.json as a dict. `device` is `None` (the scenario's
/// `[tool]` path), `"scripted:FILE"` or `"udp:HOST:PORT"`; `duration_s`
/// ends it (default: the path's end; for a UDP device, Ctrl-C); `args`
/// are more of `hapticell run`'s options as strings (`["--threads", "2"]`).
/// Writes force.csv and stats.json into `out_dir`. Releases the GIL;
/// Ctrl-C stops the loop cleanly and raises KeyboardInterrupt.
#[pyfunction]
#[pyo3(signature = (scenario, out_dir, *, device=None, rate_hz=1000.0, duration_s=None, single_rate=false, force=false, args=Vec::new()))]
#[allow(clippy::too_many_arguments)]
pub fn run<'py>(
    py: Python<'py>,
    scenario: PathBuf,
    out_dir: PathBuf,
    device: Option<String>,
    rate_hz: f64,
    duration_s: Option<f64>,
    single_rate: bool,
    force: bool,
    args: Vec<String>,
) -> PyResult<Bound<'py, PyAny>> {
    let mut argv: Vec<String> = vec![
        scenario.to_string_lossy().into_owned(),
        "--out".into(),
        out_dir.to_string_lossy().into_owned(),
        "--rate".into(),
        rate_hz.to_string(),
        "--quiet".into(),
    ];
    if let Some(d) = device {
        argv.extend(["--device".into(), d]);
    }
    if let Some(d) = duration_s {
        argv.extend(["--duration".into(), d.to_string()]);
    }
    if single_rate {
        argv.push("--single-rate".into());
    }
    if force {
        argv.push("--force".into());
    }
    argv.extend(args);
    let parsed = RunCli::try_parse_from(&argv).map_err(|e| {
        let text = e.render().to_string();
        let first = text.lines().next().unwrap_or("bad arguments").to_string();
        pyo3::exceptions::PyValueError::new_err(hapticell::one_line(&first))
    })?;
    let stats =
        interruptible(py, move |stop| run_with(parsed.args, Stop::Flag(stop)))?.map_err(py_err)?;
    json_to_py(py, &stats)
}
