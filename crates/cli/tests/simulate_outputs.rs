//! `hapticell simulate` (the built binary) on the interface example, the
//! paper's elastic cube and a small dynamic traction scenario: the outputs
//! are read back as data (CSV, JSON, and the .vtu through the vtkio VTK
//! reader) and checked against the engine's own API.

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::process::Command;

use hapticell_core::{
    Cnn, CnnParams, Components, Grid, Material, Method, Region, SolveOptions, TemplateKind,
};
use serde_json::Value;
use vtkio::model::{Attribute, DataSet, VertexNumbers};

const BIN: &str = env!("CARGO_BIN_EXE_hapticell");

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn tmp(name: &str) -> PathBuf {
    let d = Path::new(env!("CARGO_TARGET_TMPDIR"))
        .join("simulate_outputs")
        .join(name);
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(d.parent().unwrap()).unwrap();
    d
}

fn simulate(scenario: &Path, out: &Path, extra: &[&str]) -> std::process::Output {
    Command::new(BIN)
        .arg("simulate")
        .arg(scenario)
        .arg("--out")
        .arg(out)
        .args(extra)
        .output()
        .unwrap()
}

fn ok(o: &std::process::Output) {
    assert!(
        o.status.success(),
        "simulate failed: {}\n{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
}

fn json(p: &Path) -> Value {
    serde_json::from_str(&std::fs::read_to_string(p).unwrap()).unwrap()
}

fn v3(v: &Value) -> [f64; 3] {
    let a = v.as_array().expect("an array of three numbers");
    assert_eq!(a.len(), 3);
    [0, 1, 2].map(|i| a[i].as_f64().unwrap())
}

/// A CSV file as its header and rows of fields.
fn csv(p: &Path) -> (String, Vec<Vec<String>>) {
    let text = std::fs::read_to_string(p).unwrap();
    let mut lines = text.lines();
    let header = lines.next().unwrap().to_string();
    let rows = lines
        .map(|l| l.split(',').map(str::to_string).collect())
        .collect();
    (header, rows)
}

fn f(s: &str) -> f64 {
    s.parse().unwrap_or_else(|_| panic!("not a number: {s}"))
}

/// A `.vtu` read with vtkio.
struct Vtu {
    points: Vec<[f64; 3]>,
    connectivity: Vec<u64>,
    offsets: Vec<u64>,
    types: usize,
    point: HashMap<String, (usize, Vec<f64>)>,
    cell: HashMap<String, (usize, Vec<f64>)>,
}

fn read_vtu(p: &Path) -> Vtu {
    let vtk = vtkio::Vtk::import(p).unwrap_or_else(|e| panic!("vtkio cannot read {p:?}: {e:?}"));
    let DataSet::UnstructuredGrid { pieces, .. } = vtk.data else {
        panic!("not an unstructured grid")
    };
    let piece = pieces
        .into_iter()
        .next()
        .unwrap()
        .into_loaded_piece_data(None)
        .unwrap();
    let pts: Vec<f64> = piece.points.cast_into().unwrap();
    let VertexNumbers::XML {
        connectivity,
        offsets,
    } = piece.cells.cell_verts
    else {
        panic!("XML cell numbering expected")
    };
    let arrays = |attrs: Vec<Attribute>| {
        attrs
            .into_iter()
            .filter_map(|a| match a {
                Attribute::DataArray(d) => {
                    let n = d.num_comp();
                    Some((d.name.clone(), (n, d.data.cast_into::<f64>().unwrap())))
                }
                _ => None,
            })
            .collect()
    };
    Vtu {
        points: pts.chunks(3).map(|c| [c[0], c[1], c[2]]).collect(),
        connectivity,
        offsets,
        types: piece.cells.types.len(),
        point: arrays(piece.data.point),
        cell: arrays(piece.data.cell),
    }
}

/// The example of interface.md, built with the engine's API directly.
fn example_engine() -> (Cnn<f64>, hapticell_core::SolveReport) {
    let m = Material::from_lame(5586.0, 620.0, 1000.0, 100.0).unwrap();
    let grid = Grid::new_box([0.0; 3], 0.1, [10, 10, 5], m).unwrap();
    let mut cnn = Cnn::<f64>::new(grid, CnnParams::default()).unwrap();
    let bottom = Region::Box {
        min: [-1.0; 3],
        max: [2.0, 2.0, 0.0],
    };
    for n in cnn.cells_in(&bottom) {
        cnn.fix(n, Components::ALL, [0.0; 3]);
    }
    let loaded = cnn.cells_in(&Region::Sphere {
        center: [0.5, 0.5, 0.5],
        radius: 0.1,
    });
    for &n in &loaded {
        cnn.add_force(n, [0.0, 0.0, -0.05 / loaded.len() as f64]);
    }
    let rep = cnn.solve_static(&SolveOptions {
        tolerance: 1e-8,
        ..SolveOptions::default()
    });
    (cnn, rep)
}

fn close(a: f64, b: f64, rel: f64, abs: f64) -> bool {
    (a - b).abs() <= rel * a.abs().max(b.abs()) + abs
}

#[test]
fn example_outputs_match_the_engine() {
    let out = tmp("example");
    let o = simulate(&repo().join("scenarios/example.toml"), &out, &[]);
    ok(&o);
    let (cnn, rep) = example_engine();
    assert!(rep.converged);

    // summary.json
    let s = json(&out.join("summary.json"));
    assert_eq!(s["nodes"], 726);
    assert_eq!(s["cells"], 500);
    assert_eq!(s["solve"]["kind"], "static");
    assert_eq!(s["solve"]["converged"], true);
    assert!(s["solve"]["relative_residual"].as_f64().unwrap() <= 1e-8);
    assert!(s["solve"]["wall_time_s"].as_f64().unwrap() >= 0.0);
    assert_eq!(
        s["solve"]["iterations"].as_u64().unwrap(),
        rep.iterations as u64
    );
    let probes = s["probes"].as_array().unwrap();
    assert_eq!(probes.len(), 1);
    assert_eq!(probes[0]["name"], "p1");
    assert_eq!(v3(&probes[0]["at"]), [0.4, 0.3, 0.5]);
    let node = cnn.nearest_cell([0.4, 0.3, 0.5]).unwrap();
    let pos = cnn.position(node);
    let u = cnn.displacement(node);
    let su = v3(&probes[0]["u"]);
    for a in 0..3 {
        assert!(close(v3(&probes[0]["node"])[a], pos[a], 0.0, 1e-12));
        assert!(close(su[a], u[a], 1e-9, 1e-15), "u {su:?} vs engine {u:?}");
    }
    assert!(u[2] < 0.0, "the probe moves down under the load");
    assert!(close(
        s["max_displacement"].as_f64().unwrap(),
        cnn.max_displacement_m(),
        1e-9,
        0.0
    ));

    // probes.csv: one row per probe, t = 0.
    let (header, rows) = csv(&out.join("probes.csv"));
    assert_eq!(header, "t,name,ux,uy,uz");
    assert_eq!(rows.len(), 1);
    assert_eq!(rows[0][0], "0");
    assert_eq!(rows[0][1], "p1");
    for a in 0..3 {
        assert!(close(f(&rows[0][2 + a]), u[a], 1e-12, 1e-18));
    }
    // No [[displacement]], no [tool]: no reaction.csv, no tool.csv.
    assert!(!out.join("reaction.csv").exists());
    assert!(!out.join("tool.csv").exists());

    // result.vtu through vtkio: the grid and the displacement field.
    let vtu = read_vtu(&out.join("result.vtu"));
    assert_eq!(vtu.points.len(), 726);
    assert_eq!(vtu.types, 500);
    assert_eq!(vtu.offsets.len(), 500);
    assert_eq!(vtu.connectivity.len(), 8 * 500);
    let (nc, disp) = &vtu.point["displacement"];
    assert_eq!(*nc, 3);
    let mut worst = 0.0f64;
    for (i, p) in vtu.points.iter().enumerate() {
        let n = cnn.nearest_cell(*p).unwrap();
        assert!((0..3).all(|a| (cnn.position(n)[a] - p[a]).abs() < 1e-12));
        let ue = cnn.displacement(n);
        for a in 0..3 {
            worst = worst.max((disp[3 * i + a] - ue[a]).abs());
        }
    }
    assert!(
        worst < 1e-15,
        "vtu displacement differs from the engine by {worst}"
    );
    // Every hexahedron is a cube of edge h with its corners in VTK order.
    for c in 0..500 {
        let q: Vec<[f64; 3]> = (0..8)
            .map(|k| vtu.points[vtu.connectivity[8 * c + k] as usize])
            .collect();
        let e = [
            (0, 1, 0),
            (0, 3, 1),
            (0, 4, 2),
            (1, 2, 1),
            (4, 5, 0),
            (6, 7, 0),
        ];
        for (a, b, axis) in e {
            let d: f64 = (0..3).map(|i| (q[b][i] - q[a][i]).abs()).sum();
            assert!(
                (d - 0.1).abs() < 1e-9 && (q[b][axis] - q[a][axis] - 0.1).abs() < 1e-9
                    || (q[a][axis] - q[b][axis] - 0.1).abs() < 1e-9,
                "cube {c}: {q:?}"
            );
        }
    }
    // Strain and stress cell data: the centre gradient of the trilinear
    // interpolation, recomputed here from the engine's displacements.
    let (sc, strain) = &vtu.cell["strain"];
    let (_, stress) = &vtu.cell["stress"];
    assert_eq!(*sc, 9);
    let m = Material::from_lame(5586.0, 620.0, 1000.0, 100.0).unwrap();
    let mut max_vm = 0.0f64;
    for c in 0..500 {
        let ids: Vec<usize> = (0..8)
            .map(|k| vtu.connectivity[8 * c + k] as usize)
            .collect();
        let lo = vtu.points[ids[0]];
        let mut grad = [[0.0; 3]; 3];
        for &pi in &ids {
            let p = vtu.points[pi];
            let ue = cnn.displacement(cnn.nearest_cell(p).unwrap());
            for j in 0..3 {
                let sign = if p[j] > lo[j] + 0.05 { 1.0 } else { -1.0 };
                for i in 0..3 {
                    grad[i][j] += sign * ue[i] / (4.0 * 0.1);
                }
            }
        }
        let tr = grad[0][0] + grad[1][1] + grad[2][2];
        for i in 0..3 {
            for j in 0..3 {
                let e = 0.5 * (grad[i][j] + grad[j][i]);
                assert!(close(strain[9 * c + 3 * i + j], e, 1e-9, 1e-15));
                let sig = 2.0 * m.mu_pa * e + if i == j { m.lambda_pa * tr } else { 0.0 };
                assert!(close(stress[9 * c + 3 * i + j], sig, 1e-9, 1e-12));
            }
        }
        max_vm = max_vm.max(vtu.cell["von_mises_stress"].1[c]);
    }
    assert!(max_vm > 0.0);
    assert_eq!(
        vtu.point["fixed"].1.iter().filter(|&&x| x == 7.0).count(),
        121
    );

    // A PNG plot of the probes.
    let png = std::fs::read(out.join("probes.png")).unwrap();
    assert!(png.starts_with(b"\x89PNG\r\n\x1a\n") && png.len() > 10_000);

    // The folder is not empty now: refused without --force, fine with it.
    let again = simulate(&repo().join("scenarios/example.toml"), &out, &[]);
    assert_eq!(again.status.code(), Some(1));
    let err = String::from_utf8_lossy(&again.stderr);
    assert!(
        err.contains("not empty") && err.contains("--force"),
        "{err}"
    );
    ok(&simulate(
        &repo().join("scenarios/example.toml"),
        &out,
        &["--force", "-q"],
    ));
    // No temporary files left behind by the atomic writes.
    for e in std::fs::read_dir(&out).unwrap() {
        let name = e.unwrap().file_name().to_string_lossy().into_owned();
        assert!(!name.starts_with('.'), "left over: {name}");
    }
}

#[test]
fn elastic_cube_matches_the_engine() {
    let out = tmp("elastic-cube");
    ok(&simulate(
        &repo().join("scenarios/paper/elastic-cube.toml"),
        &out,
        &["--no-plots"],
    ));
    let s = json(&out.join("summary.json"));
    assert_eq!(s["templates"], "fd");
    assert_eq!(s["solve"]["method"], "jacobi");
    assert_eq!(s["solve"]["converged"], true);

    let m = Material::from_young_poisson(1800.0, 0.45, 1000.0, 0.0).unwrap();
    let grid = Grid::new_box([0.0; 3], 0.1, [10, 10, 5], m).unwrap();
    let mut cnn = Cnn::<f64>::new(
        grid,
        CnnParams {
            templates: TemplateKind::Fd,
            ..CnnParams::default()
        },
    )
    .unwrap();
    let bottom = Region::Box {
        min: [-1.0, -1.0, -0.01],
        max: [2.0, 2.0, 0.01],
    };
    for n in cnn.cells_in(&bottom) {
        cnn.fix(n, Components::ALL, [0.0; 3]);
    }
    let top = cnn.nearest_cell([0.5, 0.5, 0.5]).unwrap();
    cnn.set_force(top, [0.0, 0.0, -1.0]);
    let rep = cnn.solve_static(&SolveOptions {
        tolerance: 1e-10,
        method: Method::Jacobi,
        ..SolveOptions::default()
    });
    assert!(rep.converged);

    let by_name: HashMap<String, [f64; 3]> = s["probes"]
        .as_array()
        .unwrap()
        .iter()
        .map(|p| (p["name"].as_str().unwrap().to_string(), v3(&p["u"])))
        .collect();
    assert_eq!(by_name.len(), 12);
    for i in 0..=10 {
        let x = i as f64 / 10.0;
        let u = by_name[&format!("x{x:.1}")];
        let ue = cnn.displacement(cnn.nearest_cell([x, 0.5, 0.5]).unwrap());
        for a in 0..3 {
            assert!(close(u[a], ue[a], 1e-8, 1e-14), "x = {x}: {u:?} vs {ue:?}");
        }
    }
    // The deflection profile: deepest under the load, symmetric about it.
    let uz = |x: f64| by_name[&format!("x{x:.1}")][2];
    assert!(uz(0.5) < uz(0.4) && uz(0.4) < uz(0.2) && uz(0.5) < 0.0);
    assert!(close(uz(0.4), uz(0.6), 1e-6, 1e-12) && close(uz(0.1), uz(0.9), 1e-6, 1e-12));
    // The supports carry the load, to within the fd operator's lack of
    // conservation: its interior rows (central differences) and surface
    // rows (element rows) do not make a symmetric matrix, so the column
    // sums are not zero and the reactions add up to about 1.05 N, not 1 N.
    let r = cnn.total_reaction(&cnn.cells_in(&bottom));
    assert!((r[2] - 1.0).abs() < 0.1, "{r:?}");
    let vtu = read_vtu(&out.join("result.vtu"));
    let n = vtu
        .points
        .iter()
        .position(|p| {
            (p[0] - 0.5).abs() < 1e-9 && (p[1] - 0.5).abs() < 1e-9 && (p[2] - 0.5).abs() < 1e-9
        })
        .unwrap();
    assert!(close(
        vtu.point["displacement"].1[3 * n + 2],
        cnn.displacement(top)[2],
        1e-8,
        0.0
    ));
}

/// A dynamic run: a traction on the top switched on at 0.05 s and off at
/// 0.15 s, frames every 0.05 s; the .pvd series, the frames and probes.csv
/// agree with the engine stepped by hand.
#[test]
fn dynamic_traction_frames_match_the_engine() {
    let dir = tmp("dynamic");
    std::fs::create_dir_all(&dir).unwrap();
    let file = dir.join("press.toml");
    std::fs::write(
        &file,
        r#"
[material]
young = 1800.0
poisson = 0.45
density = 1000.0
viscosity = 100.0

[domain]
box = { min = [0.0, 0.0, 0.0], max = [0.4, 0.4, 0.2] }
spacing = 0.1

[[fixed]]
box = { min = [-1.0, -1.0, -1.0], max = [2.0, 2.0, 0.0] }
components = ["z"]
[[fixed]]
box = { min = [-1.0, -1.0, -1.0], max = [0.0, 0.0, 0.0] }

[[fixed]]                 # a roller line, so nothing slides
box = { min = [-1.0, -1.0, -1.0], max = [2.0, 0.0, 0.0] }
components = ["y"]
[[fixed]]
box = { min = [-1.0, -1.0, -1.0], max = [0.0, 2.0, 0.0] }
components = ["x"]

[[load]]
traction = [0.0, 0.0, -20.0]
box = { min = [-1.0, -1.0, 0.19], max = [2.0, 2.0, 0.21] }
start = 0.05
end = 0.15

[solve]
kind = "dynamic"
dt = 0.01
duration = 0.2
output_every = 0.05

[[probe]]
name = "top"
at = [0.2, 0.2, 0.2]
"#,
    )
    .unwrap();
    let out = dir.join("out");
    ok(&simulate(&file, &out, &[]));

    let m = Material::from_young_poisson(1800.0, 0.45, 1000.0, 100.0).unwrap();
    let grid = Grid::new_box([0.0; 3], 0.1, [4, 4, 2], m).unwrap();
    let mut cnn = Cnn::<f64>::new(grid, CnnParams::default()).unwrap();
    let fixes = [
        ([2.0, 2.0, 0.0], Components::Z),
        ([0.0, 0.0, 0.0], Components::ALL),
        ([2.0, 0.0, 0.0], Components::Y),
        ([0.0, 2.0, 0.0], Components::X),
    ];
    for (max, c) in fixes {
        for n in cnn.cells_in(&Region::Box {
            min: [-1.0; 3],
            max,
        }) {
            cnn.fix(n, c, [0.0; 3]);
        }
    }
    let (pairs, faces) = cnn.traction_forces(
        &Region::Box {
            min: [-1.0, -1.0, 0.19],
            max: [2.0, 2.0, 0.21],
        },
        [0.0, 0.0, -20.0],
    );
    assert_eq!(faces, 16);
    let probe = cnn.nearest_cell([0.2, 0.2, 0.2]).unwrap();
    let opts = SolveOptions {
        tolerance: 1e-8,
        ..SolveOptions::default()
    };
    let mut expect = vec![(0.0, cnn.displacement(probe))];
    for s in 1..=20 {
        let t = s as f64 * 0.01;
        cnn.clear_forces();
        if (0.05 - 1e-12..=0.15 + 1e-12).contains(&t) {
            for &(n, f) in &pairs {
                cnn.add_force(n, f);
            }
        }
        cnn.step(0.01, &opts);
        if s % 5 == 0 {
            expect.push((t, cnn.displacement(probe)));
        }
    }

    let (header, rows) = csv(&out.join("probes.csv"));
    assert_eq!(header, "t,name,ux,uy,uz");
    assert_eq!(rows.len(), 5);
    for (row, (t, u)) in rows.iter().zip(&expect) {
        assert!(close(f(&row[0]), *t, 1e-12, 1e-12));
        for a in 0..3 {
            assert!(
                close(f(&row[2 + a]), u[a], 1e-8, 1e-14),
                "t = {t}: {row:?} vs {u:?}"
            );
        }
    }
    // Pushed down while the traction acts.
    assert!(expect[2].1[2] < 0.0 && expect[0].1[2] == 0.0);

    // The .pvd lists five frames; each frame holds the probe's displacement.
    let pvd = std::fs::read_to_string(out.join("result.pvd")).unwrap();
    let files: Vec<&str> = pvd
        .lines()
        .filter_map(|l| l.split("file=\"").nth(1))
        .map(|r| r.split('"').next().unwrap())
        .collect();
    assert_eq!(files.len(), 5, "{pvd}");
    for (k, file) in files.iter().enumerate() {
        let vtu = read_vtu(&out.join(file));
        let i = vtu
            .points
            .iter()
            .position(|p| (0..3).all(|a| (p[a] - [0.2, 0.2, 0.2][a]).abs() < 1e-9))
            .unwrap();
        let d = &vtu.point["displacement"].1;
        for a in 0..3 {
            assert!(close(d[3 * i + a], expect[k].1[a], 1e-8, 1e-14));
        }
    }
    let s = json(&out.join("summary.json"));
    assert_eq!(s["solve"]["kind"], "dynamic");
    assert_eq!(s["solve"]["steps"], 20);
    assert!(out.join("probes.png").exists());
}

/// A stiffer tumour: `[[region_material]]` gives the cubes inside a sphere
/// another material; the model is stiffer, and the VTK material ids say
/// which cubes.
#[test]
fn region_material_makes_a_stiffer_inclusion() {
    let dir = tmp("tumour");
    std::fs::create_dir_all(&dir).unwrap();
    let base = std::fs::read_to_string(repo().join("scenarios/example.toml")).unwrap();
    let soft = dir.join("soft.toml");
    std::fs::write(&soft, &base).unwrap();
    let hard = dir.join("hard.toml");
    std::fs::write(
        &hard,
        format!(
            "{base}\n[[region_material]]\nsphere = {{ center = [0.5, 0.5, 0.3], radius = 0.2 }}\nyoung = 18000.0\npoisson = 0.45\n"
        ),
    )
    .unwrap();
    ok(&simulate(&soft, &dir.join("soft"), &["--no-plots", "-q"]));
    ok(&simulate(&hard, &dir.join("hard"), &["--no-plots", "-q"]));
    let us = json(&dir.join("soft/summary.json"))["max_displacement"]
        .as_f64()
        .unwrap();
    let uh = json(&dir.join("hard/summary.json"))["max_displacement"]
        .as_f64()
        .unwrap();
    assert!(
        uh < 0.9 * us,
        "a stiff inclusion under the load: {uh} vs {us}"
    );
    let vtu = read_vtu(&dir.join("hard/result.vtu"));
    let ids = &vtu.cell["material"].1;
    let inside = ids.iter().filter(|&&x| x == 1.0).count();
    // Cube centres within 0.2 m of (0.5, 0.5, 0.3): 4 x 4 x 4 minus corners.
    assert!(inside > 20 && inside < 64, "{inside}");
}

/// `[domain] mesh = ...` with units and a tumour: the SOFA liver from the
/// shared data, voxelized by hapticell-mesh, checked against the same model
/// built through the libraries' APIs. Skipped when the data is absent.
#[test]
fn liver_mesh_with_tumour_matches_the_engine() {
    let Some(data) = hapticell_testkit::shared_data("liver.msh") else {
        return;
    };
    let out = tmp("liver-tumour");
    ok(&simulate(
        &repo().join("scenarios/liver-tumour.toml"),
        &out,
        &["--no-plots"],
    ));
    let s = json(&out.join("summary.json"));

    let model = hapticell_mesh::voxelize_path(
        &data,
        0.004,
        hapticell_mesh::Units::Cm,
        &hapticell_mesh::VoxelizeOptions::default(),
    )
    .unwrap();
    let soft = Material::from_young_poisson(1800.0, 0.45, 1000.0, 100.0).unwrap();
    let hard = Material::from_young_poisson(18000.0, 0.45, 1000.0, 100.0).unwrap();
    let g0 = model.to_grid(vec![soft]).unwrap();
    let tumour = Region::Sphere {
        center: [-0.015, 0.027, 0.005],
        radius: 0.01,
    };
    let ids: Vec<u16> = (0..g0.cube_count())
        .map(|c| {
            let [i, j, k] = g0.cube_ijk(c);
            u16::from(g0.active()[c] && tumour.contains(g0.cube_center(i, j, k)))
        })
        .collect();
    let grid = Grid::from_parts(
        g0.origin_m(),
        0.004,
        g0.cubes(),
        g0.active().to_vec(),
        ids,
        vec![soft, hard],
    )
    .unwrap();
    let mut cnn = Cnn::<f64>::new(grid, CnnParams::default()).unwrap();
    assert_eq!(s["nodes"].as_u64().unwrap() as usize, cnn.cell_count());
    assert_eq!(s["materials"], 2);
    for n in cnn.cells_in(&Region::Box {
        min: [-1.0; 3],
        max: [1.0, 1.0, -0.008],
    }) {
        cnn.fix(n, Components::ALL, [0.0; 3]);
    }
    let (pairs, faces) = cnn.traction_forces(
        &Region::Box {
            min: [-0.03, 0.015, 0.012],
            max: [0.0, 0.04, 1.0],
        },
        [0.0, 0.0, -20.0],
    );
    assert!(faces > 0);
    for (n, f) in pairs {
        cnn.add_force(n, f);
    }
    assert!(cnn.solve_static(&SolveOptions::default()).converged);
    for p in s["probes"].as_array().unwrap() {
        let n = cnn.nearest_cell(v3(&p["at"])).unwrap();
        let (u, ue) = (v3(&p["u"]), cnn.displacement(n));
        for a in 0..3 {
            assert!(
                close(u[a], ue[a], 1e-7, 1e-13),
                "{}: {u:?} vs {ue:?}",
                p["name"]
            );
        }
    }
}

/// `[tool]` with a `path_file`: tool.csv against the core's haptic scene
/// ticked by hand with the same settings.
#[test]
fn tool_press_matches_the_haptic_scene() {
    use hapticell_core::haptics::{DeviceSpec, HapticScene, SceneConfig};
    let dir = tmp("tool");
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::write(
        dir.join("press.csv"),
        "t,x,y,z\n0.0,0.02,0.02,0.03\n0.1,0.02,0.02,0.025\n0.2,0.02,0.02,0.025\n0.3,0.02,0.02,0.03\n",
    )
    .unwrap();
    let file = dir.join("tool.toml");
    std::fs::write(
        &file,
        r#"
[material]
young = 1800.0
poisson = 0.45
viscosity = 100.0

[domain]
box = { min = [0.0, 0.0, 0.0], max = [0.04, 0.04, 0.02] }
spacing = 0.005

[[fixed]]
box = { min = [-1.0, -1.0, -1.0], max = [1.0, 1.0, 0.0] }

[tool]
radius = 0.005
path_file = "press.csv"
device = "falcon"

[solve]
kind = "dynamic"
dt = 0.001
duration = 0.3
output_every = 0.01
"#,
    )
    .unwrap();
    let out = dir.join("out");
    ok(&simulate(&file, &out, &["--no-vtk"]));

    let m = Material::from_young_poisson(1800.0, 0.45, 1000.0, 100.0).unwrap();
    let cnn = hapticell_testkit::block_on_table::<f64>(0.005, [8, 8, 4], m);
    let mut cfg = SceneConfig::new(0.005);
    cfg.device = DeviceSpec::falcon();
    cfg.solve = SolveOptions {
        tolerance: 1e-8,
        ..SolveOptions::default()
    };
    let mut scene = HapticScene::new(cnn, cfg).unwrap();
    // The keyframes, interpolated as the docs say: linear in between.
    let keys = [(0.0, 0.03), (0.1, 0.025), (0.2, 0.025), (0.3, 0.03)];
    let z = |t: f64| {
        let w = keys.windows(2).find(|w| t <= w[1].0).unwrap_or(&keys[2..]);
        let (a, b) = (w[0], w[1]);
        a.1 + (t - a.0) / (b.0 - a.0) * (b.1 - a.1)
    };
    let mut expect = vec![(0.0, [0.0; 3], false)];
    for s in 1..=300 {
        let t = s as f64 * 0.001;
        let o = scene.tick([0.02, 0.02, z(t)], 0.001);
        if s % 10 == 0 {
            expect.push((t, o.force_n, o.contact));
        }
    }

    let (header, rows) = csv(&out.join("tool.csv"));
    assert_eq!(header, "t,x,y,z,fx,fy,fz,contact");
    assert_eq!(rows.len(), expect.len());
    let mut touched = 0;
    for (row, (t, fe, ce)) in rows.iter().zip(&expect) {
        assert!(close(f(&row[0]), *t, 1e-12, 1e-12));
        assert!(close(f(&row[3]), z(*t), 1e-9, 1e-12), "{row:?}");
        let contact = row[7] == "1";
        assert_eq!(contact, *ce, "t = {t}");
        let fr = [f(&row[4]), f(&row[5]), f(&row[6])];
        for a in 0..3 {
            assert!(
                close(fr[a], fe[a], 1e-7, 1e-12),
                "t = {t}: {fr:?} vs {fe:?}"
            );
        }
        if !contact {
            assert_eq!(fr, [0.0; 3], "no contact, no force");
        } else {
            touched += 1;
            assert!(fr[2] > 0.0, "the tissue pushes the tool up: {fr:?}");
        }
        assert!(fr.iter().map(|x| x * x).sum::<f64>().sqrt() <= 8.0 + 1e-12);
    }
    assert!(touched > 5, "{touched} rows in contact");
    let s = json(&out.join("summary.json"));
    assert!(s["tool"]["peak_force_n"].as_f64().unwrap() > 0.0);
    assert!(out.join("tool.png").is_file());
}

/// `[haptics] physics_period`: the two loops in simulated time. tool.csv
/// against the core's two-rate scene ticked by hand with the same
/// settings (physics every 5 ticks, relaxed with `mgcg`), and the summary
/// names the loops, the period and the physics' method.
#[test]
fn two_rate_press_matches_the_two_rate_scene() {
    use hapticell_core::Method;
    use hapticell_core::haptics::{DeviceSpec, HapticScene, SceneConfig, TwoRateScene};
    let dir = tmp("two-rate");
    std::fs::create_dir_all(&dir).unwrap();
    let file = dir.join("two-rate.toml");
    std::fs::write(
        &file,
        r#"
[material]
young = 1800.0
poisson = 0.45
viscosity = 100.0

[domain]
box = { min = [0.0, 0.0, 0.0], max = [0.04, 0.04, 0.02] }
spacing = 0.005

[[fixed]]
box = { min = [-1.0, -1.0, -1.0], max = [1.0, 1.0, 0.0] }

[tool]
radius = 0.005
path = [[0.0, 0.02, 0.02, 0.03], [0.1, 0.02, 0.02, 0.025], [0.2, 0.02, 0.02, 0.025]]
device = "falcon"

[solve]
kind = "dynamic"
dt = 0.001
duration = 0.2
output_every = 0.001

[haptics]
physics_period = 0.005
"#,
    )
    .unwrap();
    let out = dir.join("out");
    ok(&simulate(&file, &out, &["--no-vtk", "--no-plots"]));
    let s = json(&out.join("summary.json"));
    assert_eq!(s["tool"]["loops"], "two");
    assert!(close(
        s["tool"]["physics_period"].as_f64().unwrap(),
        0.005,
        1e-12,
        0.0
    ));
    assert_eq!(s["solve"]["method"], "mgcg");

    let m = Material::from_young_poisson(1800.0, 0.45, 1000.0, 100.0).unwrap();
    let cnn = hapticell_testkit::block_on_table::<f64>(0.005, [8, 8, 4], m);
    let mut cfg = SceneConfig::new(0.005);
    cfg.device = DeviceSpec::falcon();
    cfg.solve = SolveOptions {
        tolerance: 1e-8,
        max_iterations: 100_000,
        method: Method::MgCg,
    };
    let mut scene = TwoRateScene::new(HapticScene::new(cnn, cfg).unwrap(), 5);
    let z = |t: f64| 0.03 - 0.005 * (t / 0.1).min(1.0);
    let (_, rows) = csv(&out.join("tool.csv"));
    assert_eq!(rows.len(), 201);
    let mut touched = 0;
    for (k, row) in rows.iter().enumerate().skip(1) {
        let t = k as f64 * 0.001;
        let o = scene.tick([0.02, 0.02, z(t)], 0.001);
        let fr = [f(&row[4]), f(&row[5]), f(&row[6])];
        for a in 0..3 {
            // (The lateral components are round-off, about 1e-12 N.)
            assert!(
                close(fr[a], o.force_n[a], 1e-7, 1e-9),
                "t = {t}: {fr:?} vs {:?}",
                o.force_n
            );
        }
        touched += usize::from(o.contact);
    }
    assert!(touched > 50, "{touched} ticks in contact");
    assert!(s["tool"]["peak_force_n"].as_f64().unwrap() > 0.0);
}

/// A mesh-shaped `[[region_material]]`: the cubes of a box whose centres lie
/// inside the SOFA liver's closed surface get the second material, the same
/// cubes as hapticell-mesh's `ClosedSurface::contains` says. Skipped when
/// the shared data is absent.
#[test]
fn mesh_shaped_region_material_follows_the_surface() {
    let Some(data) = hapticell_testkit::shared_data("liver.obj") else {
        return;
    };
    let dir = tmp("mesh-material");
    std::fs::create_dir_all(&dir).unwrap();
    let file = dir.join("inclusion.toml");
    std::fs::write(
        &file,
        format!(
            r#"
[material]
young = 1800.0
poisson = 0.45

[domain]
box = {{ min = [-0.05, 0.0, -0.02], max = [0.02, 0.055, 0.03] }}
spacing = 0.005

[[region_material]]
mesh = "{}"
units = "cm"
young = 18000.0
poisson = 0.45

[[fixed]]
box = {{ min = [-1.0, -1.0, -1.0], max = [1.0, 1.0, -0.02] }}

[[load]]
force = [0.0, 0.0, -0.01]
box = {{ min = [-1.0, -1.0, 0.03], max = [1.0, 1.0, 0.03] }}
"#,
            data.display()
        ),
    )
    .unwrap();
    let out = dir.join("out");
    ok(&simulate(&file, &out, &["--no-plots", "-q"]));
    let surface =
        hapticell_mesh::ClosedSurface::from_path(&data, hapticell_mesh::Units::Cm).unwrap();
    let vtu = read_vtu(&out.join("result.vtu"));
    let ids = &vtu.cell["material"].1;
    assert_eq!(ids.len(), 14 * 11 * 10);
    let mut inside = 0;
    for (c, &id) in ids.iter().enumerate() {
        let q: Vec<[f64; 3]> = (0..8)
            .map(|k| vtu.points[vtu.connectivity[8 * c + k] as usize])
            .collect();
        let centre: [f64; 3] = std::array::from_fn(|a| q.iter().map(|p| p[a]).sum::<f64>() / 8.0);
        let expect = surface.contains(centre);
        assert_eq!(id == 1.0, expect, "cube {c} at {centre:?}");
        inside += usize::from(expect);
    }
    assert!(inside > 50, "{inside} cubes inside the liver");
    assert_eq!(json(&out.join("summary.json"))["materials"], 2);
}
