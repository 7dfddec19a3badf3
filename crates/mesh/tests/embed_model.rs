//! Surface embedding, the saved model file, materials per region and the
//! built-in phantom.

#![allow(clippy::needless_range_loop)]

mod common;

use hapticell_core::{Material, Region};
use hapticell_mesh::model_file::{MODEL_VERSION, model_from_bytes, model_to_bytes};
use hapticell_mesh::*;

fn smooth_liver_model(div: f64) -> Option<(VoxelModel, TriMesh)> {
    let p = common::data("liver-smooth.obj")?;
    let Mesh::Surface(s) = read_path(&p, Units::M).unwrap() else {
        panic!("surface expected")
    };
    let l = s.bbox().unwrap().longest_side();
    let m = voxelize_path(&p, l / div, Units::M, &VoxelizeOptions::default()).unwrap();
    Some((m, s))
}

#[test]
fn every_vertex_embedded_and_fields_reproduced() {
    let Some((m, s)) = smooth_liver_model(40.0) else {
        return;
    };
    let e = m
        .embedding
        .as_ref()
        .expect("voxelize_path embeds the surface");
    assert_eq!(e.vertex_count(), 2194);
    assert_eq!(e.vertex_count(), s.positions.len());
    let diag = s.bbox().unwrap().diagonal();
    let mut outside = 0;
    for v in 0..e.vertex_count() {
        // Tied to an active cube, weights summing to one.
        let c = e.cubes()[v];
        assert!(
            m.is_active(c[0] as isize, c[1] as isize, c[2] as isize),
            "vertex {v}"
        );
        let w = e.weights(v);
        assert!((w.iter().sum::<f64>() - 1.0).abs() < 1e-12);
        if e.local_coords()[v]
            .iter()
            .any(|&t| !(0.0..=1.0).contains(&t))
        {
            outside += 1;
        }
        // The weights reproduce the vertex from the cube's node positions.
        let r = e.reconstruct_rest(m.origin_m, m.spacing_m, v);
        for a in 0..3 {
            assert!((r[a] - s.positions[v][a]).abs() < 1e-9 * diag);
        }
    }
    eprintln!(
        "{outside} of {} vertices lie outside their (nearest active) cube",
        e.vertex_count()
    );
    let mut out = Vec::new();
    // Zero displacement: the input vertices, to 1e-6 of the bounding box.
    e.deform(|_| [0.0; 3], &mut out);
    for (p, q) in out.iter().zip(&s.positions) {
        for a in 0..3 {
            assert!((p[a] as f64 - q[a]).abs() <= 1e-6 * diag);
        }
    }
    // A uniform translation moves every vertex by it.
    let t = [0.3, -0.2, 0.1];
    e.deform(|_| t, &mut out);
    for (p, q) in out.iter().zip(&s.positions) {
        for a in 0..3 {
            assert!((p[a] as f64 - (q[a] + t[a])).abs() <= 1e-6 * diag);
        }
    }
    // A linear field u = A x + b (evaluated at the nodes) moves every vertex
    // to A x + b exactly (trilinear interpolation and extrapolation
    // reproduce linear fields).
    let a_mat = [[0.01, 0.02, -0.03], [0.0, -0.02, 0.01], [0.03, 0.01, 0.02]];
    let b = [0.01, 0.0, -0.02];
    let field = |x: [f64; 3]| -> [f64; 3] {
        std::array::from_fn(|r| (0..3).map(|c| a_mat[r][c] * x[c]).sum::<f64>() + b[r])
    };
    let node_pos = |n: [usize; 3]| -> [f64; 3] {
        std::array::from_fn(|a| m.origin_m[a] + m.spacing_m * n[a] as f64)
    };
    e.deform(|n| field(node_pos(n)), &mut out);
    for (p, q) in out.iter().zip(&s.positions) {
        let u = field(*q);
        for a in 0..3 {
            assert!((p[a] as f64 - (q[a] + u[a])).abs() <= 1e-6 * diag);
        }
    }
    // The lattice-array form gives the same.
    let nn = [m.cubes[0] + 1, m.cubes[1] + 1, m.cubes[2] + 1];
    let mut u = vec![[0.0; 3]; nn[0] * nn[1] * nn[2]];
    for k in 0..nn[2] {
        for j in 0..nn[1] {
            for i in 0..nn[0] {
                u[i + nn[0] * (j + nn[1] * k)] = field(node_pos([i, j, k]));
            }
        }
    }
    let mut out2 = Vec::new();
    e.deform_lattice(m.cubes, &u, &mut out2);
    assert_eq!(out, out2);
}

#[test]
fn normals_follow_the_deformation() {
    let Some((m, s)) = smooth_liver_model(20.0) else {
        return;
    };
    let e = m.embedding.as_ref().unwrap();
    let mut pos = Vec::new();
    let mut n0 = Vec::new();
    e.deform(|_| [0.0; 3], &mut pos);
    e.normals(&pos, &mut n0);
    // Outward: the normals point away from the centroid on average.
    let c: [f64; 3] = std::array::from_fn(|a| {
        s.positions.iter().map(|p| p[a]).sum::<f64>() / s.positions.len() as f64
    });
    let outward = pos
        .iter()
        .zip(&n0)
        .filter(|(p, n)| {
            (0..3)
                .map(|a| (p[a] as f64 - c[a]) * n[a] as f64)
                .sum::<f64>()
                > 0.0
        })
        .count();
    // Normals follow the triangles' orientation: away from the centroid for
    // an outward-oriented file (positive signed volume), towards it otherwise.
    let frac = outward as f64 / pos.len() as f64;
    eprintln!(
        "signed volume {}, {frac} of normals point away from the centroid",
        s.signed_volume()
    );
    if s.signed_volume() > 0.0 {
        assert!(frac > 0.8, "{frac}");
    } else {
        assert!(frac < 0.2, "{frac}");
    }
    // A rotation by 90 degrees about z, as a displacement field u = R x - x:
    // the new normals are the rotated old ones.
    let node_pos = |n: [usize; 3]| -> [f64; 3] {
        std::array::from_fn(|a| m.origin_m[a] + m.spacing_m * n[a] as f64)
    };
    let mut n1 = Vec::new();
    e.deform(
        |n| {
            let x = node_pos(n);
            [-x[1] - x[0], x[0] - x[1], 0.0]
        },
        &mut pos,
    );
    let cap = (pos.capacity(), n1.capacity());
    e.normals(&pos, &mut n1);
    for (a, b) in n0.iter().zip(&n1) {
        assert!(
            (b[0] + a[1]).abs() < 1e-4 && (b[1] - a[0]).abs() < 1e-4 && (b[2] - a[2]).abs() < 1e-4
        );
    }
    // Buffers are reused: a second frame does not grow them.
    let cap2 = (pos.capacity(), n1.capacity());
    e.deform(|_| [0.0; 3], &mut pos);
    e.normals(&pos, &mut n1);
    assert_eq!(cap.0, cap2.0);
    assert_eq!((pos.capacity(), n1.capacity()), cap2);
}

#[test]
fn a_second_visual_surface_embeds_into_a_tet_model() {
    let (Some(tet), Some(obj)) = (common::data("liver.msh"), common::data("liver-smooth.obj"))
    else {
        return;
    };
    let mut m = voxelize_path(&tet, 0.16, Units::M, &VoxelizeOptions::default()).unwrap();
    let Mesh::Surface(s) = read_path(&obj, Units::M).unwrap() else {
        panic!()
    };
    m.embed_surface(&s).unwrap();
    assert_eq!(m.embedding.as_ref().unwrap().vertex_count(), 2194);
    // A surface in the wrong units is refused, not silently stretched.
    let Mesh::Surface(far) = read_path(&obj, Units::Cm).unwrap() else {
        panic!()
    };
    let far = TriMesh {
        positions: far
            .positions
            .iter()
            .map(|p| [p[0] + 100.0, p[1], p[2]])
            .collect(),
        ..far
    };
    let e = m.embed_surface(&far).unwrap_err();
    assert!(e.to_string().contains("farther than"), "{e}");
}

#[test]
fn model_file_round_trip_is_exact() {
    let Some((mut m, _)) = smooth_liver_model(40.0) else {
        return;
    };
    // A second material in part of it, so ids are not all zero.
    let b = m.embedding.as_ref().unwrap().rest_positions()[0];
    let n = m.assign_material(
        &MaterialRegion::Simple(Region::Sphere {
            center: b,
            radius: 1.0,
        }),
        1,
    );
    assert!(n > 0);
    let dir = std::env::temp_dir().join(format!("hapticell-mesh-test-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("liver.hcm");
    save_model(&path, &m).unwrap();
    let t = std::time::Instant::now();
    let back = load_model(&path).unwrap();
    eprintln!("load: {:?} for {} cubes", t.elapsed(), back.active.len());
    assert_eq!(back, m);
    // No temporary file is left behind.
    let names: Vec<_> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().file_name())
        .collect();
    assert_eq!(names.len(), 1, "{names:?}");

    let bytes = model_to_bytes(&m);
    // One flipped bit anywhere in the payload: refused by the checksum.
    for pos in [30, bytes.len() / 2, bytes.len() - 1] {
        let mut bad = bytes.clone();
        bad[pos] ^= 0x10;
        let e = model_from_bytes(&bad).unwrap_err();
        assert!(matches!(e, MeshError::ModelChecksum { .. }), "{e}");
        assert!(e.to_string().contains("checksum"), "{e}");
    }
    // Another version: refused with a message that says so.
    let mut bad = bytes.clone();
    bad[8..12].copy_from_slice(&(MODEL_VERSION + 1).to_le_bytes());
    let e = model_from_bytes(&bad).unwrap_err();
    assert!(
        matches!(e, MeshError::ModelVersion { found, .. } if found == MODEL_VERSION + 1),
        "{e}"
    );
    assert!(e.to_string().contains("version"));
    // Truncated, not a model, empty.
    for bad in [
        &bytes[..bytes.len() - 7],
        b"HCMODEL\0".as_slice(),
        b"",
        b"# vtk DataFile",
    ] {
        assert!(model_from_bytes(bad).is_err());
    }
    std::fs::write(&path, &bytes[..100]).unwrap();
    let e = load_model(&path).unwrap_err();
    assert!(e.to_string().contains("liver.hcm"), "{e}");
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn materials_per_region() {
    let model = phantom::liver(0.005);
    let mut m = model.clone();
    // A sphere region: a stiffer tumour.
    let n = m.assign_material(&MaterialRegion::Simple(phantom::tumour()), 1);
    let expect = (4.0 / 3.0 * std::f64::consts::PI * 0.02f64.powi(3)) / 0.005f64.powi(3);
    assert!(
        (n as f64 - expect).abs() < 0.15 * expect,
        "{n} cubes, expected about {expect}"
    );
    let tumour = Material::from_young_poisson(20_000.0, 0.45, 1000.0, 100.0).unwrap();
    let g = m.to_grid(vec![Material::liver(), tumour]).unwrap();
    assert_eq!(g.material_ids().iter().filter(|&&i| i == 1).count(), n);
    // Too few materials for the ids: the core refuses.
    assert!(m.to_grid(vec![Material::liver()]).is_err());
    // A closed mesh as region: a small copy of the phantom itself.
    let mut small = phantom::liver_surface();
    for p in &mut small.positions {
        for x in p.iter_mut() {
            *x *= 0.5;
        }
    }
    let region = ClosedSurface::new(small).unwrap();
    assert!(region.contains([0.0, 0.0, 0.0]));
    assert!(!region.contains([0.09, 0.0, 0.0]));
    let mut m2 = model.clone();
    let n2 = m2.assign_material(&MaterialRegion::Surface(region.clone()), 2);
    // An eighth of the volume, give or take the boundary cubes.
    let ratio = n2 as f64 / model.active_count() as f64;
    assert!((ratio - 0.125).abs() < 0.02, "{ratio}");
    // The grid classification agrees with the point query.
    for (c, &id) in m2.material_ids.iter().enumerate() {
        if m2.active[c] {
            let [cx, cy, _] = m2.cubes;
            let (i, j, k) = (c % cx, (c / cx) % cy, c / (cx * cy));
            assert_eq!(id == 2, region.contains(m2.cube_center(i, j, k)));
        }
    }
    // An open mesh is no region.
    let mut open = phantom::liver_surface();
    open.triangles.pop();
    assert!(matches!(
        ClosedSurface::new(open),
        Err(MeshError::OpenSurface { .. })
    ));
}

#[test]
fn phantom_is_a_realistic_closed_liver() {
    let s = phantom::liver_surface();
    s.check_closed().unwrap();
    let b = s.bbox().unwrap();
    for a in 0..3 {
        assert!((b.extent()[a] - phantom::LIVER_SIZE_M[a]).abs() < 1e-9);
    }
    let v = s.signed_volume();
    eprintln!("phantom volume {:.3} L", v * 1e3);
    assert!(v > 0.0, "outward orientation");
    assert!(
        (0.6e-3..1.8e-3).contains(&v),
        "volume {v} m^3 is not liver-like"
    );
    assert!((s.enclosed_volume() - v).abs() < 1e-12);
    let normals = s.vertex_normals();
    assert_eq!(normals.len(), s.positions.len());
    assert!(
        normals
            .iter()
            .all(|n| ((n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt() - 1.0).abs() < 1e-5)
    );
    // Voxelized at 1 cm: within a few percent, one body, surface embedded.
    let m = phantom::liver(0.01);
    assert!(m.islands.islands == 0 || m.islands.dropped);
    let err = (m.model_volume_m3() / v - 1.0).abs();
    assert!(err < 0.05, "{err}");
    assert_eq!(
        m.embedding.as_ref().unwrap().vertex_count(),
        s.positions.len()
    );
    assert!(m.to_grid(vec![Material::liver()]).is_ok());
    // Deterministic.
    assert_eq!(phantom::liver_surface(), s);
    // Bad spacings are errors from try_liver.
    assert!(phantom::try_liver(0.0).is_err());
    assert!(phantom::try_liver(1e-6).is_err());
    assert!(matches!(
        phantom::try_liver(10.0),
        Ok(_) | Err(MeshError::NoActiveCube { .. })
    ));
}

/// The phantom's anatomy, measured through point queries: a thin left
/// lobe and a thick right one, a sharp front edge and a rounded back, the
/// notch between the lobes in the front edge, a flatter underside.
#[test]
fn phantom_has_a_livers_lobes_edges_and_notch() {
    let solid = ClosedSurface::new(phantom::liver_surface()).unwrap();
    let [_, sy, sz] = phantom::LIVER_SIZE_M;
    let dz = 2.5e-4;
    // The thickness (m) at (x, y) and its top and bottom.
    let column = |x: f64, y: f64| {
        let zs: Vec<f64> = (0..=(sz / dz) as usize * 2)
            .map(|i| -sz + i as f64 * dz)
            .filter(|&z| solid.contains([x, y, z]))
            .collect();
        match (zs.first(), zs.last()) {
            (Some(lo), Some(hi)) => (zs.len() as f64 * dz, *lo, *hi),
            _ => (0.0, 0.0, 0.0),
        }
    };
    // The front (-y) and back edges at x: the first and last y with tissue.
    let edges = |x: f64| {
        let ys: Vec<f64> = (0..=600)
            .map(|i| -sy + i as f64 * sy / 300.0)
            .filter(|&y| column(x, y).0 > 0.0)
            .collect();
        (ys[0], ys[ys.len() - 1])
    };
    let thickest = |x: f64| {
        let (f, b) = edges(x);
        (0..=40)
            .map(|i| column(x, f + (b - f) * i as f64 / 40.0).0)
            .fold(0.0, f64::max)
    };
    let (right, left) = (thickest(0.03), thickest(-0.07));
    assert!(
        right > 0.06 && left < 0.5 * right,
        "right lobe {right} m, left lobe {left} m thick"
    );
    // A sharp front edge and a rounded back: 8 mm in from each edge.
    let (front, back) = edges(0.03);
    let (at_front, at_back) = (column(0.03, front + 0.008).0, column(0.03, back - 0.008).0);
    assert!(
        at_front < 0.6 * at_back,
        "8 mm from the front edge {at_front} m, from the back {at_back} m"
    );
    // The notch: the front edge lies further back between the lobes.
    let notch = edges(-0.02).0;
    assert!(
        notch > edges(-0.045).0 + 0.005 && notch > edges(0.01).0 + 0.005,
        "front edge at x = -0.045, -0.02, 0.01: {}, {notch}, {}",
        edges(-0.045).0,
        edges(0.01).0
    );
    // A convex dome above a flatter underside: the top rises more above
    // the outline's plane than the bottom falls below it.
    let y_mid = 0.5 * (front + back) + 0.1 * (back - front);
    let (_, lo, hi) = column(0.03, y_mid);
    let (_, lo_edge, hi_edge) = column(0.03, front + 0.004);
    assert!(
        hi - hi_edge > 1.5 * (lo_edge - lo),
        "dome rises {} m, underside falls {} m",
        hi - hi_edge,
        lo_edge - lo
    );
}

/// The binned point query agrees with the column-by-column grid
/// classification (two different indexes over the same parity rule), and
/// with the volume.
#[test]
fn point_query_agrees_with_grid_classification() {
    let region = ClosedSurface::new(phantom::liver_surface()).unwrap();
    let (origin, h, cubes) = ([-0.1206, -0.0903, -0.0411], 0.004, [61, 46, 21]);
    let grid = region.cube_centres_inside(origin, h, cubes);
    let mut inside = 0;
    for k in 0..cubes[2] {
        for j in 0..cubes[1] {
            for i in 0..cubes[0] {
                let p = [
                    origin[0] + (i as f64 + 0.5) * h,
                    origin[1] + (j as f64 + 0.5) * h,
                    origin[2] + (k as f64 + 0.5) * h,
                ];
                let c = i + cubes[0] * (j + cubes[1] * k);
                assert_eq!(region.contains(p), grid[c], "{p:?}");
                inside += grid[c] as usize;
            }
        }
    }
    let v = inside as f64 * h * h * h;
    assert!(
        (v / region.volume_m3() - 1.0).abs() < 0.05,
        "{v} vs {}",
        region.volume_m3()
    );
}
