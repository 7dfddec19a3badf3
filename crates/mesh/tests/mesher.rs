//! The mesher on the real organ meshes in `../shared/data/`: volumes,
//! convergence, tet path against surface path, the paper's box, binary
//! variants and units.

#![allow(clippy::needless_range_loop)]

mod common;

use hapticell_mesh::read::{Format, read_bytes};
use hapticell_mesh::write::{MshVersion, msh_bytes, stl_bytes, vtk_bytes};
use hapticell_mesh::*;

fn rel_err(m: &VoxelModel) -> f64 {
    (m.model_volume_m3() / m.input_volume_m3 - 1.0).abs()
}

/// Model volume within 3 % at h = L/40, and the error shrinks as h halves.
fn check_volume_convergence(name: &str, expected_volume: f64) {
    let Some(p) = common::data(name) else { return };
    let mesh = read_path(&p, Units::M).unwrap();
    let v = mesh.volume();
    assert!(
        (v - expected_volume).abs() < 0.01 * expected_volume,
        "{name}: input volume {v}, expected about {expected_volume}"
    );
    let l = mesh.bbox().unwrap().longest_side();
    let mut errs = Vec::new();
    for div in [20.0, 40.0, 80.0] {
        let m = voxelize_path(&p, l / div, Units::M, &VoxelizeOptions::default()).unwrap();
        assert_eq!(m.input_volume_m3, v);
        errs.push(rel_err(&m));
    }
    eprintln!("{name}: relative volume error at L/20, L/40, L/80: {errs:?}");
    assert!(errs[1] < 0.03, "{name}: {:.2}% at L/40", 100.0 * errs[1]);
    assert!(
        errs[1] < errs[0] && errs[2] < errs[1],
        "{name}: errors {errs:?} do not shrink as h halves"
    );
}

#[test]
fn liver_msh_volume_converges() {
    check_volume_convergence("liver.msh", 36.561);
}

#[test]
fn liver_smooth_obj_volume_converges() {
    check_volume_convergence("liver-smooth.obj", 39.27);
}

/// liver.obj is the boundary of liver.msh: both paths give nearly the same
/// cubes.
#[test]
fn tet_path_and_surface_path_agree() {
    let (Some(tet), Some(surf)) = (common::data("liver.msh"), common::data("liver.obj")) else {
        return;
    };
    let l = read_path(&tet, Units::M)
        .unwrap()
        .bbox()
        .unwrap()
        .longest_side();
    for div in [20.0, 40.0] {
        let a = voxelize_path(&tet, l / div, Units::M, &VoxelizeOptions::default()).unwrap();
        let b = voxelize_path(&surf, l / div, Units::M, &VoxelizeOptions::default()).unwrap();
        assert!((a.input_volume_m3 - b.input_volume_m3).abs() < 1e-3 * a.input_volume_m3);
        assert_eq!(a.cubes, b.cubes, "same grid");
        assert_eq!(a.origin_m, b.origin_m, "same grid");
        let differ = a
            .active
            .iter()
            .zip(&b.active)
            .filter(|(x, y)| x != y)
            .count();
        eprintln!(
            "h = L/{div}: {} and {} cubes, {differ} differ",
            a.active_count(),
            b.active_count()
        );
        assert!(
            (differ as f64) < 0.01 * a.active_count() as f64,
            "{differ} of {} cubes differ",
            a.active_count()
        );
    }
}

/// The paper's cube: 1 x 1 x 0.5 at h = 0.1 is exactly 10 x 10 x 5 cubes.
#[test]
fn box_meshes_give_the_paper_cube() {
    for name in ["box.msh", "box_v22.msh"] {
        let Some(p) = common::data(name) else { return };
        let m = voxelize_path(&p, 0.1, Units::M, &VoxelizeOptions::default()).unwrap();
        assert_eq!(m.cubes, [10, 10, 5], "{name}");
        assert_eq!(m.active_count(), 500, "{name}");
        assert_eq!(m.cell_count(), 11 * 11 * 6, "{name}");
        for a in 0..3 {
            assert!(
                m.origin_m[a].abs() < 1e-12,
                "{name}: origin {:?}",
                m.origin_m
            );
        }
        assert!((m.input_volume_m3 - 0.5).abs() < 1e-9);
        let grid = m.to_grid(vec![hapticell_core::Material::liver()]).unwrap();
        assert_eq!(grid.cell_count(), 726);
        // The fraction rule agrees on a mesh that fills its cubes.
        let opts = VoxelizeOptions {
            tet_rule: TetRule::VolumeFraction {
                threshold: 0.5,
                samples: 4,
            },
            ..Default::default()
        };
        let f = voxelize_path(&p, 0.1, Units::M, &opts).unwrap();
        assert_eq!(f.active, m.active);
        // The surface path on the box's boundary, whose faces lie exactly
        // on grid planes, keeps the same cubes.
        let surface = read_path(&p, Units::M).unwrap().surface();
        surface.check_closed().unwrap();
        assert!((surface.enclosed_volume() - 0.5).abs() < 1e-9);
        let s = voxelize_mesh(&Mesh::Surface(surface), 0.1, &VoxelizeOptions::default()).unwrap();
        assert_eq!(s.cubes, [10, 10, 5], "{name} surface");
        assert_eq!(s.active, m.active, "{name} surface");
    }
}

/// Units scale the geometry: the same file in cm gives the same cubes at a
/// spacing 100 times smaller, and volumes 1e6 times smaller.
#[test]
fn units_scale_to_metres() {
    let Some(p) = common::data("liver.msh") else {
        return;
    };
    let m = voxelize_path(&p, 0.2, Units::M, &VoxelizeOptions::default()).unwrap();
    let cm = voxelize_path(&p, 0.002, Units::Cm, &VoxelizeOptions::default()).unwrap();
    assert_eq!(m.active, cm.active);
    assert!((cm.input_volume_m3 - m.input_volume_m3 * 1e-6).abs() < 1e-12);
    assert!((cm.input_volume_m3 - 36.561e-6).abs() < 1e-9);
    let mm = read_path(&p, Units::Mm).unwrap();
    assert!((mm.volume() - 36.561e-9).abs() < 1e-12);
}

fn same_mesh(a: &Mesh, b: &Mesh, tol: f64) {
    match (a, b) {
        (Mesh::Tet(x), Mesh::Tet(y)) => {
            assert_eq!(x.tets, y.tets);
            assert_eq!(x.positions.len(), y.positions.len());
            for (p, q) in x.positions.iter().zip(&y.positions) {
                for k in 0..3 {
                    assert!(
                        (p[k] - q[k]).abs() <= tol * (1.0 + p[k].abs()),
                        "{p:?} vs {q:?}"
                    );
                }
            }
        }
        (Mesh::Surface(x), Mesh::Surface(y)) => {
            assert_eq!(x.triangles.len(), y.triangles.len());
            // STL re-indexes vertices: compare corner positions.
            for (s, t) in x.triangles.iter().zip(&y.triangles) {
                for k in 0..3 {
                    let p = x.positions[s[k] as usize];
                    let q = y.positions[t[k] as usize];
                    for a in 0..3 {
                        assert!(
                            (p[a] - q[a]).abs() <= tol * (1.0 + p[a].abs()),
                            "{p:?} vs {q:?}"
                        );
                    }
                }
            }
        }
        _ => panic!("kind changed: {} vs {}", a.kind(), b.kind()),
    }
}

/// Binary (and ASCII) files written from an ASCII-read mesh read back to the
/// same mesh and the same cubes.
#[test]
fn binary_variants_round_trip() {
    let (Some(tet), Some(surf)) = (common::data("liver.msh"), common::data("liver-smooth.obj"))
    else {
        return;
    };
    let tet = read_path(&tet, Units::M).unwrap();
    let surf = read_path(&surf, Units::M).unwrap();
    let h = 0.2;
    for mesh in [&tet, &surf] {
        let reference = voxelize_mesh(mesh, h, &VoxelizeOptions::default()).unwrap();
        let mut variants: Vec<(&str, Format, Vec<u8>, f64)> = vec![
            ("vtk ascii", Format::Vtk, vtk_bytes(mesh, false), 0.0),
            ("vtk binary", Format::Vtk, vtk_bytes(mesh, true), 0.0),
            (
                "msh 2.2 ascii",
                Format::Gmsh,
                msh_bytes(mesh, MshVersion::V22, false),
                0.0,
            ),
            (
                "msh 2.2 binary",
                Format::Gmsh,
                msh_bytes(mesh, MshVersion::V22, true),
                0.0,
            ),
            (
                "msh 4.1 ascii",
                Format::Gmsh,
                msh_bytes(mesh, MshVersion::V41, false),
                0.0,
            ),
            (
                "msh 4.1 binary",
                Format::Gmsh,
                msh_bytes(mesh, MshVersion::V41, true),
                0.0,
            ),
        ];
        if let Mesh::Surface(s) = mesh {
            // STL stores f32.
            variants.push(("stl ascii", Format::Stl, stl_bytes(s, false), 0.0));
            variants.push(("stl binary", Format::Stl, stl_bytes(s, true), 1e-6));
        }
        for (name, format, bytes, tol) in variants {
            let back = read_bytes(&bytes, format).unwrap_or_else(|e| panic!("{name}: {e}"));
            same_mesh(mesh, &back, tol);
            let model = voxelize_mesh(&back, h, &VoxelizeOptions::default()).unwrap();
            if tol == 0.0 {
                assert_eq!(model.active, reference.active, "{name}");
            } else {
                let differ = model
                    .active
                    .iter()
                    .zip(&reference.active)
                    .filter(|(a, b)| a != b)
                    .count();
                assert!(differ <= 2, "{name}: {differ} cubes differ");
            }
            if let Mesh::Surface(s) = &back {
                s.check_closed().unwrap_or_else(|e| panic!("{name}: {e}"));
            }
        }
    }
}

/// The binary legacy VTK liver (millimetres) reads and voxelizes.
#[test]
fn binary_vtk_liver_in_millimetres() {
    let Some(p) = common::data("liver.vtk") else {
        return;
    };
    let m = voxelize_path(&p, 0.005, Units::Mm, &VoxelizeOptions::default()).unwrap();
    // About 1.48 litres (PROVENANCE.md).
    assert!(
        (m.input_volume_m3 - 1.48e-3).abs() < 0.02e-3,
        "{}",
        m.input_volume_m3
    );
    assert!(rel_err(&m) < 0.03);
}

/// A tet mesh with a non-contiguous node numbering and extra line and
/// triangle elements (liver2.msh) reads its tets.
#[test]
fn gmsh_v1_with_sparse_ids_and_mixed_elements() {
    let Some(p) = common::data("liver2.msh") else {
        return;
    };
    let Mesh::Tet(t) = read_path(&p, Units::M).unwrap() else {
        panic!("expected tets")
    };
    assert_eq!(t.positions.len(), 507);
    assert_eq!(t.tets.len(), 1493);
    assert!((t.volume() - 1.1251).abs() < 1e-3);
}

/// VTK unstructured grids of tets (ASCII).
#[test]
fn vtk_tetrahedra() {
    let Some(p) = common::data("heart.vtk") else {
        return;
    };
    let Mesh::Tet(t) = read_path(&p, Units::M).unwrap() else {
        panic!("expected tets")
    };
    assert_eq!((t.positions.len(), t.tets.len()), (1051, 3421));
    assert!((t.volume() - 116.005).abs() < 0.01);
}

/// OBJ with CRLF line endings, and the OBJ features a small file exercises:
/// negative indices, polygons, `v//vn` and `v/vt/vn` corners.
#[test]
fn obj_features() {
    if let Some(p) = common::data("liver.obj") {
        let Mesh::Surface(s) = read_path(&p, Units::M).unwrap() else {
            panic!()
        };
        assert_eq!((s.positions.len(), s.triangles.len()), (181, 274));
        s.check_closed().unwrap();
    }
    // A unit cube: quads, negative indices, normals and texture coordinates.
    let obj = "v 0 0 0\r\nv 1 0 0\r\nv 1 1 0\r\nv 0 1 0\r\nv 0 0 1\r\nv 1 0 1\r\nv 1 1 1\r\nv 0 1 1\r\n\
               vn 0 0 1\r\nvt 0 0\r\n\
               f 1 4 3 2\r\nf 5//1 6//1 7//1 8//1\r\nf -8/1/1 -7/1/1 -3/1/1 -4/1/1\r\n\
               f 2 3 7 6\r\nf 3 4 8 7\r\nf 4 1 5 8\r\n";
    let Mesh::Surface(s) = read_bytes(obj.as_bytes(), Format::Obj).unwrap() else {
        panic!()
    };
    assert_eq!(s.triangles.len(), 12);
    s.check_closed().unwrap();
    assert!((s.enclosed_volume() - 1.0).abs() < 1e-12);
    // Columns through the faces' diagonals hit shared edges exactly: the
    // parity test must still count each crossing once.
    let m = voxelize_mesh(&Mesh::Surface(s), 0.1, &VoxelizeOptions::default()).unwrap();
    assert_eq!(m.cubes, [10, 10, 10]);
    assert_eq!(m.active_count(), 1000);
}

/// Islands not face-connected to the main body are reported and dropped,
/// or kept on request.
#[test]
fn islands_are_reported_and_dropped() {
    // Two cubes of 1 m, 3 m apart, and a 0.4 m cube.
    let cube = |o: [f64; 3], s: f64| -> TetMesh {
        let p: Vec<[f64; 3]> = (0..8)
            .map(|c| {
                [
                    o[0] + s * (c & 1) as f64,
                    o[1] + s * ((c >> 1) & 1) as f64,
                    o[2] + s * (c >> 2) as f64,
                ]
            })
            .collect();
        // Six tets around the main diagonal 0-7.
        let tets = vec![
            [0, 1, 3, 7],
            [0, 3, 2, 7],
            [0, 2, 6, 7],
            [0, 6, 4, 7],
            [0, 4, 5, 7],
            [0, 5, 1, 7],
        ];
        TetMesh { positions: p, tets }
    };
    let a = cube([0.0; 3], 1.0);
    let b = cube([3.0, 0.0, 0.0], 0.4);
    let mut m = a.clone();
    let off = m.positions.len() as u32;
    m.positions.extend(&b.positions);
    m.tets.extend(b.tets.iter().map(|t| t.map(|v| v + off)));
    assert!((m.volume() - (1.0 + 0.064)).abs() < 1e-12);
    let mesh = Mesh::Tet(m);
    let dropped = voxelize_mesh(&mesh, 0.1, &VoxelizeOptions::default()).unwrap();
    assert_eq!(dropped.islands.islands, 1);
    assert_eq!(dropped.islands.island_cubes, 64);
    assert!(dropped.islands.dropped);
    assert_eq!(dropped.active_count(), 1000);
    assert_eq!(dropped.cubes, [10, 10, 10]);
    let kept = voxelize_mesh(
        &mesh,
        0.1,
        &VoxelizeOptions {
            keep_islands: true,
            ..Default::default()
        },
    )
    .unwrap();
    assert_eq!(kept.active_count(), 1064);
    assert!(!kept.islands.dropped);
}

/// A surface with an inner shell (a cavity): the cavity is not tissue.
#[test]
fn surface_cavity_is_outside() {
    let cube = |o: f64, s: f64, flip: bool| -> (Vec<[f64; 3]>, Vec<[u32; 3]>) {
        let p: Vec<[f64; 3]> = (0..8)
            .map(|c| {
                [
                    o + s * (c & 1) as f64,
                    o + s * ((c >> 1) & 1) as f64,
                    o + s * (c >> 2) as f64,
                ]
            })
            .collect();
        let quads = [
            [0, 2, 3, 1],
            [4, 5, 7, 6],
            [0, 1, 5, 4],
            [2, 6, 7, 3],
            [0, 4, 6, 2],
            [1, 3, 7, 5],
        ];
        let mut t = Vec::new();
        for q in quads {
            let (a, b) = if flip {
                ([q[0], q[2], q[1]], [q[0], q[3], q[2]])
            } else {
                ([q[0], q[1], q[2]], [q[0], q[2], q[3]])
            };
            t.push(a);
            t.push(b);
        }
        (p, t)
    };
    let (mut p, mut t) = cube(0.0, 1.0, false);
    let (p2, t2) = cube(0.3, 0.4, true);
    t.extend(t2.iter().map(|x| x.map(|v| v + 8)));
    p.extend(p2);
    let s = TriMesh {
        positions: p,
        triangles: t,
    };
    assert!((s.signed_volume() - (1.0 - 0.064)).abs() < 1e-12);
    let m = voxelize_mesh(&Mesh::Surface(s), 0.1, &VoxelizeOptions::default()).unwrap();
    assert_eq!(m.active_count(), 1000 - 64);
}

/// VTK 5.1's `OFFSETS` / `CONNECTIVITY` cell layout.
#[test]
fn vtk_51_offsets_layout() {
    let text = "# vtk DataFile Version 5.1\nvtk output\nASCII\nDATASET UNSTRUCTURED_GRID\n\
                POINTS 4 float\n0 0 0 1 0 0 0 1 0 0 0 1\n\
                CELLS 2 4\nOFFSETS vtktypeint64\n0 4\nCONNECTIVITY vtktypeint64\n0 1 2 3\n\
                CELL_TYPES 1\n10\n\nCELL_DATA 1\nSCALARS x float\n";
    let Mesh::Tet(t) = read_bytes(text.as_bytes(), Format::Vtk).unwrap() else {
        panic!()
    };
    assert_eq!(t.tets, vec![[0, 1, 2, 3]]);
    assert!((t.volume() - 1.0 / 6.0).abs() < 1e-12);
}
