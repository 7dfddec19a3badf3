//! `hapticell mesh` as users script it (docs/interface.md): the summary,
//! `--json` with exactly one object on stdout, `--units`, `--out` (no
//! silent overwrite), `--vtk`, and one-line errors for bad input.

use std::path::PathBuf;
use std::process::{Command, Output};

fn data(name: &str) -> Option<PathBuf> {
    hapticell_testkit::shared_data(name)
}

fn hapticell(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_hapticell"))
        .args(args)
        .output()
        .expect("run hapticell")
}

fn tmp_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("hapticell-mesh-cli-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn json(out: &Output) -> serde_json::Value {
    assert!(
        out.status.success(),
        "stderr: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let stdout = String::from_utf8(out.stdout.clone()).unwrap();
    // Exactly one JSON object and nothing else.
    let mut it = serde_json::Deserializer::from_str(&stdout).into_iter::<serde_json::Value>();
    let v = it.next().expect("a JSON value").expect("valid JSON");
    assert!(it.next().is_none(), "more than one JSON value: {stdout}");
    assert!(v.is_object());
    v
}

#[test]
fn json_summary_of_the_box_and_the_liver() {
    let (Some(b), Some(liver)) = (data("box.msh"), data("liver.msh")) else {
        return;
    };
    let v = json(&hapticell(&[
        "mesh",
        b.to_str().unwrap(),
        "--spacing",
        "0.1",
        "--json",
    ]));
    let keys: Vec<&str> = v.as_object().unwrap().keys().map(|k| k.as_str()).collect();
    for k in ["cells", "nodes", "model_volume", "input_volume", "spacing"] {
        assert!(keys.contains(&k), "missing {k}: {v}");
    }
    assert_eq!(v["cells"], 500);
    assert_eq!(v["nodes"], 726);
    assert!((v["model_volume"].as_f64().unwrap() - 0.5).abs() < 1e-9);
    assert!((v["input_volume"].as_f64().unwrap() - 0.5).abs() < 1e-9);
    assert_eq!(v["spacing"], 0.1);

    // The liver in centimetres: volumes in m^3 after --units; H in metres.
    let v = json(&hapticell(&[
        "mesh",
        liver.to_str().unwrap(),
        "--spacing",
        "0.0016",
        "--units",
        "cm",
        "--json",
    ]));
    let input = v["input_volume"].as_f64().unwrap();
    assert!((input - 36.561e-6).abs() < 1e-9, "{v}");
    let model = v["model_volume"].as_f64().unwrap();
    assert!((model / input - 1.0).abs() < 0.03, "{v}");
    let cells = v["cells"].as_u64().unwrap();
    assert!((model - cells as f64 * 0.0016f64.powi(3)).abs() < 1e-12);
    assert!(v["nodes"].as_u64().unwrap() > cells);
}

#[test]
fn human_summary_out_and_vtk() {
    let Some(obj) = data("liver-smooth.obj") else {
        return;
    };
    let dir = tmp_dir("out");
    let model = dir.join("liver.hcm");
    let vtu = dir.join("liver.vtu");
    let args = [
        "mesh",
        obj.to_str().unwrap(),
        "--spacing",
        "0.002",
        "--units",
        "cm",
        "--out",
        model.to_str().unwrap(),
        "--vtk",
        vtu.to_str().unwrap(),
    ];
    let out = hapticell(&args);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = String::from_utf8(out.stdout).unwrap();
    for word in [
        "cells:",
        "nodes:",
        "model volume:",
        "input volume:",
        "2194 vertices embedded",
    ] {
        assert!(text.contains(word), "summary lacks `{word}`:\n{text}");
    }
    let m = hapticell_mesh::load_model(&model).unwrap();
    assert_eq!(m.embedding.as_ref().unwrap().vertex_count(), 2194);
    assert!((m.input_volume_m3 - 39.27e-6).abs() < 0.01e-6);
    // ParaView's format, read back with vtkio: one hexahedron per active
    // cube, corners in VTK order, a material id per cell.
    let vtk =
        vtkio::Vtk::import(&vtu).unwrap_or_else(|e| panic!("vtkio cannot read the .vtu: {e:?}"));
    let vtkio::model::DataSet::UnstructuredGrid { pieces, .. } = vtk.data else {
        panic!("not an unstructured grid")
    };
    let piece = pieces
        .into_iter()
        .next()
        .unwrap()
        .into_loaded_piece_data(None)
        .unwrap();
    let pts: Vec<f64> = piece.points.cast_into().unwrap();
    assert_eq!(pts.len() / 3, m.cell_count());
    let vtkio::model::VertexNumbers::XML {
        connectivity,
        offsets,
    } = piece.cells.cell_verts
    else {
        panic!("XML cell numbering expected")
    };
    assert_eq!(offsets.len(), m.active_count());
    assert_eq!(connectivity.len(), 8 * m.active_count());
    let h = m.spacing_m;
    for cell in connectivity.chunks(8) {
        let p = |q: usize| -> [f64; 3] { std::array::from_fn(|a| pts[3 * cell[q] as usize + a]) };
        // Corner 6 is corner 0 + (h, h, h); corner 1 is + x, 3 is + y, 4 is + z.
        for (q, d) in [
            (1, [h, 0.0, 0.0]),
            (3, [0.0, h, 0.0]),
            (4, [0.0, 0.0, h]),
            (6, [h, h, h]),
        ] {
            for (a, da) in d.iter().enumerate() {
                assert!((p(q)[a] - p(0)[a] - da).abs() < 1e-9, "corner {q}");
            }
        }
    }
    assert_eq!(piece.cells.types.len(), m.active_count());
    assert!(
        piece
            .data
            .cell
            .iter()
            .any(|a| matches!(a, vtkio::model::Attribute::DataArray(d) if d.name == "material"))
    );

    // An existing --out is not overwritten without --force.
    let before = std::fs::read(&model).unwrap();
    let mut again: Vec<&str> = args.to_vec();
    again[3] = "0.004";
    let out = hapticell(&again);
    assert!(!out.status.success());
    let err = String::from_utf8(out.stderr).unwrap();
    assert!(
        err.contains("already exists") && err.contains("--force"),
        "{err}"
    );
    assert_eq!(std::fs::read(&model).unwrap(), before);
    again.push("--force");
    let out = hapticell(&again);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let m2 = hapticell_mesh::load_model(&model).unwrap();
    assert_eq!(m2.spacing_m, 0.004);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn bad_input_is_a_one_line_error() {
    let dir = tmp_dir("bad");
    let open = dir.join("open.obj");
    std::fs::write(&open, "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n").unwrap();
    let huge = dir.join("huge.msh");
    std::fs::write(&huge, "$NOD\n1000000000\n1 0 0 0\n").unwrap();
    let nan = dir.join("nan.stl");
    std::fs::write(&nan, "solid x\nfacet normal 0 0 1\nouter loop\nvertex 0 0 0\nvertex nan 0 0\nvertex 0 1 0\nendloop\nendfacet\nendsolid\n").unwrap();
    let open_s = open.to_str().unwrap().to_string();
    let cases: Vec<(Vec<&str>, &str)> = vec![
        (vec!["mesh", &open_s, "--spacing", "0.1"], "not closed"),
        (
            vec!["mesh", huge.to_str().unwrap(), "--spacing", "0.1"],
            "1000000000",
        ),
        (
            vec!["mesh", nan.to_str().unwrap(), "--spacing", "0.1"],
            "finite",
        ),
        (
            vec!["mesh", "/nonexistent/organ.msh", "--spacing", "0.1"],
            "/nonexistent/organ.msh",
        ),
        (
            vec!["mesh", "organ.ply", "--spacing", "0.1"],
            "unknown mesh format",
        ),
        (vec!["mesh", &open_s, "--spacing", "-1"], "spacing"),
        (
            vec!["mesh", &open_s, "--spacing", "0.1", "--units", "inch"],
            "inch",
        ),
    ];
    for (args, expect) in cases {
        let out = hapticell(&args);
        assert!(!out.status.success(), "{args:?} succeeded");
        let err = String::from_utf8(out.stderr).unwrap();
        assert!(!err.contains("panicked"), "{args:?}: {err}");
        assert!(err.contains(expect), "{args:?}: `{err}` lacks `{expect}`");
        assert!(out.stdout.is_empty(), "{args:?}: wrote to stdout");
        // Argument errors are clap's (the reason, then a hint to --help);
        // every other error is one line.
        if err.contains("try '--help'") {
            assert!(
                err.lines().next().unwrap().contains(expect),
                "{args:?}: {err}"
            );
        } else {
            assert_eq!(err.trim_end().lines().count(), 1, "{args:?}: {err}");
        }
    }
    if let Some(liver) = data("liver.msh") {
        // A spacing far too fine for the engine: refused up front.
        let out = hapticell(&["mesh", liver.to_str().unwrap(), "--spacing", "1e-5"]);
        assert!(!out.status.success());
        let err = String::from_utf8(out.stderr).unwrap();
        assert!(err.contains("larger spacing"), "{err}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}
