//! Malformed inputs, table-driven: each gives a clear one-line error, never
//! a panic, and never a huge allocation (a counting allocator watches the
//! largest single request).

#![allow(clippy::needless_range_loop)]

mod common;

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::Mutex;
use std::sync::atomic::{AtomicUsize, Ordering};

use hapticell_mesh::read::{Format, read_bytes};
use hapticell_mesh::write::{MshVersion, msh_bytes, stl_bytes, vtk_bytes};
use hapticell_mesh::*;

struct Counting;
static LARGEST: AtomicUsize = AtomicUsize::new(0);

// SAFETY: forwards to the system allocator; only records sizes.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        LARGEST.fetch_max(l.size(), Ordering::Relaxed);
        // SAFETY: same layout contract as the caller's.
        unsafe { System.alloc(l) }
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        // SAFETY: `p` came from `alloc` with this layout.
        unsafe { System.dealloc(p, l) }
    }
    unsafe fn realloc(&self, p: *mut u8, l: Layout, new: usize) -> *mut u8 {
        LARGEST.fetch_max(new, Ordering::Relaxed);
        // SAFETY: as for `realloc` on the system allocator.
        unsafe { System.realloc(p, l, new) }
    }
}

#[global_allocator]
static ALLOC: Counting = Counting;

/// Tests in this file run one at a time so that the allocation record is theirs.
static SERIAL: Mutex<()> = Mutex::new(());

const LIMIT: usize = 64 << 20;

/// Reads `bytes` (and voxelizes them if they read); returns the error text.
fn must_fail(name: &str, bytes: &[u8], format: Format) -> String {
    LARGEST.store(0, Ordering::Relaxed);
    let result = read_bytes(bytes, format)
        .and_then(|m| voxelize_mesh(&m, 0.05, &VoxelizeOptions::default()));
    let largest = LARGEST.load(Ordering::Relaxed);
    assert!(largest < LIMIT, "{name}: allocated {largest} bytes at once");
    match result {
        Ok(_) => panic!("{name}: accepted"),
        Err(e) => {
            let s = e.to_string();
            assert!(!s.contains('\n'), "{name}: message spans lines: {s}");
            assert!(s.len() > 10, "{name}: message too short: {s}");
            s
        }
    }
}

fn tet_cube() -> Mesh {
    let p: Vec<[f64; 3]> = (0..8)
        .map(|c| [(c & 1) as f64, ((c >> 1) & 1) as f64, (c >> 2) as f64])
        .collect();
    let tets = vec![
        [0, 1, 3, 7],
        [0, 3, 2, 7],
        [0, 2, 6, 7],
        [0, 6, 4, 7],
        [0, 4, 5, 7],
        [0, 5, 1, 7],
    ];
    Mesh::Tet(TetMesh { positions: p, tets })
}

fn surf_cube() -> TriMesh {
    tet_cube().surface()
}

#[test]
fn malformed_inputs_give_clear_errors() {
    let _g = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let tet = tet_cube();
    let surf = surf_cube();
    let msh22 = String::from_utf8(msh_bytes(&tet, MshVersion::V22, false)).unwrap();
    let vtk = String::from_utf8(vtk_bytes(&tet, false)).unwrap();
    let mut msh41b = msh_bytes(&tet, MshVersion::V41, true);
    let mut stlb = stl_bytes(&surf, true);
    let mut open = surf.clone();
    open.triangles.pop();
    let cases: Vec<(&str, Format, Vec<u8>, &str)> = vec![
        ("empty msh", Format::Gmsh, vec![], "ends"),
        ("empty vtk", Format::Vtk, vec![], "ends"),
        ("empty obj", Format::Obj, vec![], "no triangles"),
        ("empty stl", Format::Stl, vec![], "neither"),
        ("garbage msh", Format::Gmsh, b"\x00\x01garbage\xff".to_vec(), "not text"),
        ("text msh", Format::Gmsh, b"solid cube\n".to_vec(), "not a Gmsh file"),
        ("garbage vtk", Format::Vtk, b"hello\nworld\n".to_vec(), "not a legacy VTK"),
        ("binary obj", Format::Obj, vec![0xff, 0xfe, 0x00, 0x13], "UTF-8"),
        ("v1 billion nodes", Format::Gmsh, b"$NOD\n1000000000\n1 0 0 0\n2 1 0 0\n".to_vec(), "node 3 of 1000000000"),
        ("v1 truncated", Format::Gmsh, b"$NOD\n3\n1 0 0 0\n2 1 0".to_vec(), "ends"),
        ("v1 bad number", Format::Gmsh, b"$NOD\n1\n1 0 zero 0\n$ENDNOD\n".to_vec(), "zero"),
        (
            "v1 missing node",
            Format::Gmsh,
            b"$NOD\n4\n1 0 0 0\n2 1 0 0\n3 0 1 0\n4 0 0 1\n$ENDNOD\n$ELM\n1\n1 4 1 1 4 1 2 3 9\n$ENDELM\n".to_vec(),
            "node 9",
        ),
        (
            "v1 NaN",
            Format::Gmsh,
            b"$NOD\n4\n1 0 0 0\n2 nan 0 0\n3 0 1 0\n4 0 0 1\n$ENDNOD\n$ELM\n1\n1 4 1 1 4 1 2 3 4\n$ENDELM\n".to_vec(),
            "finite",
        ),
        ("v1 no elements", Format::Gmsh, b"$NOD\n1\n1 0 0 0\n$ENDNOD\n$ELM\n0\n$ENDELM\n".to_vec(), "no tetrahedra"),
        ("2.2 truncated", Format::Gmsh, msh22.as_bytes()[..msh22.len() / 2].to_vec(), "ends"),
        ("2.2 NaN", Format::Gmsh, msh22.replacen("1 0e0 0e0 0e0", "1 NaN 0e0 0e0", 1).into_bytes(), "finite"),
        ("2.2 inf", Format::Gmsh, msh22.replacen("1 0e0 0e0 0e0", "1 inf 0e0 0e0", 1).into_bytes(), "finite"),
        ("2.2 billion nodes", Format::Gmsh, msh22.replacen("$Nodes\n8\n", "$Nodes\n1000000000\n", 1).into_bytes(), "of 1000000000"),
        ("2.2 index out of range", Format::Gmsh, msh22.replacen(" 1 1 1 2 4 8\n", " 1 1 1 2 4 99\n", 1).into_bytes(), "node 99"),
        ("4.1 unsupported 4.0", Format::Gmsh, b"$MeshFormat\n4 0 8\n$EndMeshFormat\n".to_vec(), "not supported"),
        ("4.1 binary truncated", Format::Gmsh, msh41b[..msh41b.len() - 60].to_vec(), "truncated"),
        ("vtk truncated", Format::Vtk, vtk.as_bytes()[..vtk.len() / 2].to_vec(), "ends"),
        ("vtk cut in a keyword", Format::Vtk, vtk.as_bytes()[..vtk.find("CELL_TYPES").unwrap() + 4].to_vec(), "truncated"),
        ("vtk billion points", Format::Vtk, vtk.replacen("POINTS 8 double", "POINTS 1000000000 double", 1).into_bytes(), "of 3000000000"),
        ("vtk NaN", Format::Vtk, vtk.replacen("0e0 0e0 0e0", "nan 0e0 0e0", 1).into_bytes(), "finite"),
        ("vtk index out of range", Format::Vtk, vtk.replacen("4 0 1 3 7", "4 0 1 3 70", 1).into_bytes(), "vertex 70"),
        ("vtk negative index", Format::Vtk, vtk.replacen("4 0 1 3 7", "4 0 1 3 -7", 1).into_bytes(), "vertex -7"),
        ("vtk bad cell count", Format::Vtk, vtk.replacen("4 0 1 3 7", "400 0 1 3 7", 1).into_bytes(), "bad vertex count"),
        ("vtk structured", Format::Vtk, b"# vtk DataFile Version 3.0\nx\nASCII\nDATASET STRUCTURED_POINTS\n".to_vec(), "not supported"),
        ("obj NaN", Format::Obj, b"v 0 0 0\nv nan 0 0\nv 0 1 0\nf 1 2 3\n".to_vec(), "finite"),
        ("obj index out of range", Format::Obj, b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 9\n".to_vec(), "vertex 9"),
        ("obj negative out of range", Format::Obj, b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf -1 -2 -4\n".to_vec(), "vertex -4"),
        ("obj index zero", Format::Obj, b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 0 1 2\n".to_vec(), "index 0"),
        ("obj short vertex", Format::Obj, b"v 0 0\n".to_vec(), "2 coordinates"),
        ("obj open surface", Format::Obj, b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n".to_vec(), "not closed"),
        ("stl binary billion triangles", Format::Stl, {
            stlb[80..84].copy_from_slice(&1_000_000_000u32.to_le_bytes());
            stlb.clone()
        }, "promises 1000000000"),
        ("stl ascii truncated", Format::Stl, {
            let s = stl_bytes(&surf, false);
            s[..s.len() / 2].to_vec()
        }, "ends"),
        ("stl NaN", Format::Stl, b"solid x\nfacet normal 0 0 1\nouter loop\nvertex 0 0 0\nvertex NaN 0 0\nvertex 0 1 0\nendloop\nendfacet\nendsolid\n".to_vec(), "finite"),
        ("stl open surface", Format::Stl, b"solid x\nfacet normal 0 0 1\nouter loop\nvertex 0 0 0\nvertex 1 0 0\nvertex 0 1 0\nendloop\nendfacet\nendsolid\n".to_vec(), "not closed"),
        ("vtk open surface", Format::Vtk, vtk_bytes(&Mesh::Surface(open.clone()), true), "not closed"),
    ];
    // 4.1 binary with a node count of a billion in its block header.
    let mut big = msh41b.clone();
    let at = big.windows(7).position(|w| w == b"$Nodes\n").unwrap() + 7;
    // numEntityBlocks(8) numNodes(8) min(8) max(8) dim(4) tag(4) param(4) numNodesInBlock(8)
    big[at + 44..at + 52].copy_from_slice(&1_000_000_000u64.to_le_bytes());
    msh41b = big;
    let mut all = cases;
    all.push((
        "4.1 binary billion nodes",
        Format::Gmsh,
        msh41b,
        "promises 1000000000",
    ));
    let mut stlb = stl_bytes(&surf, true);
    stlb.truncate(300);
    all.push(("stl binary truncated", Format::Stl, stlb, "truncated"));
    for (name, format, bytes, expect) in &all {
        let msg = must_fail(name, bytes, *format);
        eprintln!("{name}: {msg}");
        assert!(
            msg.contains(expect),
            "{name}: `{msg}` does not mention `{expect}`"
        );
    }
}

/// Every prefix of valid files, in every format, reads or fails cleanly.
#[test]
fn truncation_at_any_point_never_panics() {
    let _g = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let tet = tet_cube();
    let surf = Mesh::Surface(surf_cube());
    let files: Vec<(Format, Vec<u8>)> = vec![
        (Format::Gmsh, msh_bytes(&tet, MshVersion::V22, false)),
        (Format::Gmsh, msh_bytes(&tet, MshVersion::V22, true)),
        (Format::Gmsh, msh_bytes(&tet, MshVersion::V41, false)),
        (Format::Gmsh, msh_bytes(&tet, MshVersion::V41, true)),
        (Format::Gmsh, msh_bytes(&surf, MshVersion::V41, true)),
        (Format::Vtk, vtk_bytes(&tet, false)),
        (Format::Vtk, vtk_bytes(&tet, true)),
        (Format::Vtk, vtk_bytes(&surf, true)),
        (Format::Stl, stl_bytes(&surf_cube(), true)),
        (Format::Stl, stl_bytes(&surf_cube(), false)),
    ];
    for (format, bytes) in &files {
        let mut ok = 0;
        for cut in 0..bytes.len() {
            LARGEST.store(0, Ordering::Relaxed);
            if read_bytes(&bytes[..cut], *format).is_ok() {
                ok += 1;
            }
            assert!(LARGEST.load(Ordering::Relaxed) < LIMIT);
        }
        // Flipped bytes too (one at a time, every 7th position).
        for pos in (0..bytes.len()).step_by(7) {
            let mut b = bytes.clone();
            b[pos] ^= 0xa5;
            let _ = read_bytes(&b, *format);
        }
        assert!(read_bytes(bytes, *format).is_ok());
        // Only a cut in the trailing whitespace or markers may still read.
        assert!(ok < 40, "{format:?}: {ok} truncations accepted");
    }
}

#[test]
fn real_files_with_defects() {
    let _g = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let Some(p) = common::data("liver-smooth.obj") else {
        return;
    };
    let text = std::fs::read_to_string(&p).unwrap();
    // Drop the last three faces: an open surface.
    let mut lines: Vec<&str> = text.lines().collect();
    for _ in 0..3 {
        let i = lines.iter().rposition(|l| l.starts_with("f ")).unwrap();
        lines.remove(i);
    }
    let open = lines.join("\n");
    let msg = must_fail("liver-smooth open", open.as_bytes(), Format::Obj);
    assert!(msg.contains("not closed"), "{msg}");
    // The real liver.msh cut in half.
    let Some(p) = common::data("liver.msh") else {
        return;
    };
    let b = std::fs::read(&p).unwrap();
    let msg = must_fail("liver.msh truncated", &b[..b.len() / 2], Format::Gmsh);
    assert!(msg.contains("element"), "{msg}");
    // Unknown extension and missing file, through the path API.
    let e = read_path(std::path::Path::new("organ.ply"), Units::M).unwrap_err();
    assert!(e.to_string().contains("unknown mesh format"), "{e}");
    let e = voxelize_path(
        std::path::Path::new("/nonexistent/liver.msh"),
        0.1,
        Units::M,
        &VoxelizeOptions::default(),
    )
    .unwrap_err();
    assert!(e.to_string().contains("/nonexistent/liver.msh"), "{e}");
    // A spacing that would need a grid beyond the engine's limit is refused
    // before anything is allocated.
    LARGEST.store(0, Ordering::Relaxed);
    let e = voxelize_path(&p, 1e-5, Units::M, &VoxelizeOptions::default()).unwrap_err();
    assert!(LARGEST.load(Ordering::Relaxed) < LIMIT);
    // The refusal carries the estimate (cubes, nodes and megabytes).
    let e = e.to_string();
    assert!(
        e.contains("larger spacing") && e.contains(" MB of state"),
        "{e}"
    );
    let e = voxelize_path(&p, -1.0, Units::M, &VoxelizeOptions::default()).unwrap_err();
    assert!(e.to_string().contains("spacing"), "{e}");
}

/// Degenerate and inverted tetrahedra, self-intersecting surfaces, and
/// damaged model files: each is refused with its error or handled by a
/// stated rule.
#[test]
fn degenerate_inverted_self_intersecting_and_damaged_models() {
    let _g = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let opts = VoxelizeOptions::default();
    let Mesh::Tet(good) = tet_cube() else {
        unreachable!()
    };
    let reference = voxelize_mesh(&Mesh::Tet(good.clone()), 0.1, &opts).unwrap();
    assert!(reference.active_count() > 900);

    // Inverted tets (negative orientation) cover the same space: handled,
    // the same cubes are kept.
    let mut inverted = good.clone();
    for t in &mut inverted.tets {
        t.swap(1, 2);
    }
    let m = voxelize_mesh(&Mesh::Tet(inverted), 0.1, &opts).unwrap();
    assert_eq!(m.active, reference.active, "inverted tets change the model");

    // Degenerate tets (a repeated vertex, four coplanar vertices) cover
    // nothing: beside good ones they change nothing ...
    let mut mixed = good.clone();
    mixed.tets.push([0, 0, 1, 2]);
    mixed.tets.push([0, 1, 2, 3]); // the face z = 0: coplanar
    let m = voxelize_mesh(&Mesh::Tet(mixed), 0.1, &opts).unwrap();
    assert_eq!(
        m.active, reference.active,
        "degenerate tets change the model"
    );
    // ... and a mesh of degenerate tets only is refused with a clear error.
    let flat = Mesh::Tet(TetMesh {
        positions: good.positions.clone(),
        tets: vec![[0, 1, 2, 3], [4, 5, 6, 7], [0, 0, 0, 0]],
    });
    LARGEST.store(0, Ordering::Relaxed);
    let e = voxelize_mesh(&flat, 0.1, &opts).unwrap_err().to_string();
    assert!(LARGEST.load(Ordering::Relaxed) < LIMIT);
    assert!(e.contains("no cube is kept"), "{e}");
    // The same through the reader (a Gmsh file of one flat tet).
    let msg = must_fail(
        "gmsh flat tet",
        b"$NOD\n4\n1 0 0 0\n2 1 0 0\n3 0 1 0\n4 1 1 0\n$ENDNOD\n$ELM\n1\n1 4 1 1 4 1 2 3 4\n$ENDELM\n",
        Format::Gmsh,
    );
    assert!(msg.contains("no cube is kept"), "{msg}");

    // A self-intersecting closed surface (two overlapping cubes in one
    // mesh): handled by ray parity, the rule the voxelizer states: space
    // inside both counts as outside. Never a panic, never an error.
    let a = surf_cube();
    let mut both = a.clone();
    let off = both.positions.len() as u32;
    both.positions.extend(
        a.positions
            .iter()
            .map(|p| [p[0] + 0.5, p[1] + 0.5, p[2] + 0.5]),
    );
    both.triangles
        .extend(a.triangles.iter().map(|t| t.map(|v| v + off)));
    both.check_closed().unwrap();
    let m = voxelize_mesh(&Mesh::Surface(both), 0.05, &opts).unwrap();
    let v = m.model_volume_m3();
    // Parity keeps the two L-shaped pieces (7/8 m^3 each), which touch
    // only along edges: the smaller-or-equal one is reported as an island
    // and dropped (the voxelizer's default), one piece is kept.
    assert!(
        (v - 0.875).abs() < 0.05,
        "self-intersecting surface: {v} m^3"
    );
    assert_eq!(m.islands.islands, 1, "{:?}", m.islands);
    assert!(m.islands.dropped);

    // Damaged model files.
    let model = hapticell_mesh::phantom::liver(0.02);
    let bytes = hapticell_mesh::model_file::model_to_bytes(&model);
    let from = hapticell_mesh::model_file::model_from_bytes;
    let cases: Vec<(&str, Vec<u8>, &str)> = vec![
        ("empty model", vec![], "bad magic"),
        (
            "wrong magic",
            [b"HCMODEX\0", &bytes[8..]].concat(),
            "bad magic",
        ),
        (
            "a mesh as a model",
            b"$MeshFormat\n2.2 0 8\n".to_vec(),
            "bad magic",
        ),
        ("header only", bytes[..24].to_vec(), "truncated"),
        ("truncated", bytes[..bytes.len() / 2].to_vec(), "truncated"),
        (
            "one byte short",
            bytes[..bytes.len() - 1].to_vec(),
            "truncated",
        ),
        (
            "another version",
            {
                let mut b = bytes.clone();
                b[8..12].copy_from_slice(&2u32.to_le_bytes());
                b
            },
            "format version 2",
        ),
        (
            "a flipped bit",
            {
                let mut b = bytes.clone();
                let i = b.len() / 3;
                b[i] ^= 4;
                b
            },
            "checksum",
        ),
    ];
    for (name, b, expect) in cases {
        LARGEST.store(0, Ordering::Relaxed);
        let e = from(&b).unwrap_err().to_string();
        assert!(LARGEST.load(Ordering::Relaxed) < LIMIT, "{name}");
        assert!(!e.contains('\n'), "{name}: {e}");
        assert!(
            e.contains(expect),
            "{name}: `{e}` does not mention `{expect}`"
        );
    }
}
