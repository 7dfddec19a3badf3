//! The paper's viscoelastic rate experiment (Fig. 7) through the built
//! binary: the same 0.05 m displacement applied at three velocities.
//! Kelvin-Voigt with inertia says the slower the loading, the closer the
//! response stays to the elastic (static) answer at the same applied
//! displacement; the test checks that on the sweep's own outputs, with the
//! elastic answer computed here through the engine's API.

use std::path::{Path, PathBuf};
use std::process::Command;

use hapticell_core::{
    Cnn, CnnParams, Components, Grid, Material, Method, Region, SolveOptions, TemplateKind,
};
use serde_json::Value;
use vtkio::model::{Attribute, DataSet};

const BIN: &str = env!("CARGO_BIN_EXE_hapticell");
const FULL_M: f64 = 0.05;

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn json(p: &Path) -> Value {
    serde_json::from_str(&std::fs::read_to_string(p).unwrap()).unwrap()
}

/// `(t, uz)` rows of a probes.csv with one probe.
fn probe_uz(p: &Path) -> Vec<(f64, f64)> {
    let text = std::fs::read_to_string(p).unwrap();
    let mut lines = text.lines();
    assert_eq!(lines.next(), Some("t,name,ux,uy,uz"));
    lines
        .map(|l| {
            let c: Vec<&str> = l.split(',').collect();
            (c[0].parse().unwrap(), c[4].parse().unwrap())
        })
        .collect()
}

/// The elastic answer at the full displacement, from the engine directly.
fn elastic_probe_uz() -> f64 {
    let m = Material::from_young_poisson(1800.0, 0.45, 1000.0, 100.0).unwrap();
    let grid = Grid::new_box([0.0; 3], 0.1, [10, 10, 5], m).unwrap();
    let mut cnn = Cnn::<f64>::new(
        grid,
        CnnParams {
            templates: TemplateKind::Fd,
            ..CnnParams::default()
        },
    )
    .unwrap();
    for n in cnn.cells_in(&Region::Box {
        min: [-1.0, -1.0, -0.01],
        max: [2.0, 2.0, 0.01],
    }) {
        cnn.fix(n, Components::ALL, [0.0; 3]);
    }
    let patch = cnn.cells_in(&Region::Box {
        min: [0.39, 0.39, 0.49],
        max: [0.61, 0.61, 0.51],
    });
    assert_eq!(patch.len(), 9);
    for n in patch {
        cnn.fix(n, Components::ALL, [0.0, 0.0, -FULL_M]);
    }
    let rep = cnn.solve_static(&SolveOptions {
        tolerance: 1e-8,
        method: Method::Jacobi,
        ..SolveOptions::default()
    });
    assert!(rep.converged);
    cnn.displacement(cnn.nearest_cell([0.4, 0.3, 0.5]).unwrap())[2]
}

/// uz at applied displacement `a` by linear interpolation along the ramp.
fn at_applied(series: &[(f64, f64)], v: f64, a: f64) -> f64 {
    let pts: Vec<(f64, f64)> = series
        .iter()
        .map(|&(t, u)| ((v * t).min(FULL_M), u))
        .collect();
    for w in pts.windows(2) {
        let ((a0, u0), (a1, u1)) = (w[0], w[1]);
        if a0 <= a && a <= a1 && a1 > a0 {
            return u0 + (a - a0) / (a1 - a0) * (u1 - u0);
        }
    }
    panic!("applied displacement {a} outside the ramp")
}

#[test]
fn slower_loading_stays_closer_to_the_elastic_answer() {
    let out = Path::new(env!("CARGO_TARGET_TMPDIR")).join("simulate_rates");
    let _ = std::fs::remove_dir_all(&out);
    let o = Command::new(BIN)
        .arg("simulate")
        .arg(repo().join("scenarios/paper/viscoelastic-rates.toml"))
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));

    let s = json(&out.join("summary.json"));
    let velocities: Vec<f64> = s["sweep"]["velocity"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_f64().unwrap())
        .collect();
    assert_eq!(velocities, [0.02, 0.05, 0.2]);
    assert_eq!(s["runs"].as_array().unwrap().len(), 3);

    // The elastic reference of the sweep is the engine's static answer.
    let ue = elastic_probe_uz();
    let ue_sweep = s["sweep"]["elastic"]["probes"][0]["u"][2].as_f64().unwrap();
    assert!(
        (ue - ue_sweep).abs() <= 1e-6 * ue.abs(),
        "{ue} vs {ue_sweep}"
    );
    assert!(
        ue < -0.005,
        "the probe next to the pressed patch goes down: {ue}"
    );

    let mut series = Vec::new();
    for (k, &v) in velocities.iter().enumerate() {
        let dir = out.join(s["runs"][k]["dir"].as_str().unwrap());
        let p = probe_uz(&dir.join("probes.csv"));
        // reaction.csv: the pressed patch pushes down on the tissue.
        let r = std::fs::read_to_string(dir.join("reaction.csv")).unwrap();
        assert!(r.starts_with("t,fx,fy,fz\n"));
        let last: Vec<f64> = r
            .lines()
            .last()
            .unwrap()
            .split(',')
            .map(|x| x.parse().unwrap())
            .collect();
        assert!(last[3] < 0.0, "{last:?}");
        // The run's final state in its result.vtu agrees with probes.csv.
        let vtk = vtkio::Vtk::import(dir.join("result.vtu")).unwrap();
        let DataSet::UnstructuredGrid { pieces, .. } = vtk.data else {
            panic!()
        };
        let piece = pieces
            .into_iter()
            .next()
            .unwrap()
            .into_loaded_piece_data(None)
            .unwrap();
        let pts: Vec<f64> = piece.points.cast_into().unwrap();
        let i = pts
            .chunks(3)
            .position(|c| {
                (c[0] - 0.4).abs() < 1e-9 && (c[1] - 0.3).abs() < 1e-9 && (c[2] - 0.5).abs() < 1e-9
            })
            .unwrap();
        let disp: Vec<f64> = piece
            .data
            .point
            .into_iter()
            .find_map(|a| match a {
                Attribute::DataArray(d) if d.name == "displacement" => d.data.cast_into(),
                _ => None,
            })
            .unwrap();
        assert!((disp[3 * i + 2] - p.last().unwrap().1).abs() < 1e-15);
        series.push((v, p));
    }

    // At every applied displacement along the stroke (every 1 % of it), the
    // slower run is at least as close to the elastic answer as the faster
    // one. Tolerance: 1 % of the full elastic answer, for the first steps,
    // where no run has yet felt the load (each lags by ~100 % of a tiny
    // value), and where a run's oscillation about the elastic answer
    // crosses it.
    let tol = 0.01 * ue.abs();
    let mut max_err = vec![0.0f64; 3];
    for i in 1..100 {
        let a = FULL_M * i as f64 / 100.0;
        let elastic = ue * a / FULL_M;
        let errs: Vec<f64> = series
            .iter()
            .map(|(v, p)| (at_applied(p, *v, a) - elastic).abs())
            .collect();
        for k in 0..2 {
            assert!(
                errs[k] <= errs[k + 1] + tol,
                "at {a} m: |error| {:.3e} at {} m/s > {:.3e} at {} m/s",
                errs[k],
                series[k].0,
                errs[k + 1],
                series[k + 1].0
            );
        }
        for k in 0..3 {
            max_err[k] = max_err[k].max(errs[k]);
        }
    }
    // The largest lag over the stroke grows with the velocity, strictly,
    // and the fastest run lags by a large fraction.
    assert!(
        max_err[0] < max_err[1] && max_err[1] < max_err[2],
        "{max_err:?}"
    );
    assert!(max_err[2] > 0.3 * ue.abs(), "{max_err:?}");
    // At the end of each ramp, the slower, the closer.
    let end: Vec<f64> = series
        .iter()
        .map(|(v, p)| (at_applied(p, *v, FULL_M) - ue).abs())
        .collect();
    assert!(end[0] < end[1] && end[1] < end[2], "{end:?}");
    // The combined plots.
    for f in [
        "sweep_n0.4_0.3_0.5.png",
        "sweep_n0.4_0.3_0.5_vs_applied.png",
        "sweep.csv",
    ] {
        assert!(out.join(f).is_file(), "{f}");
    }
}
