//! Bounded fuzzing of every mesh reader and of the saved model file, inside
//! `cargo test` (the deeper runs are the `cargo fuzz` targets in `fuzz/`,
//! see `docs/fuzzing.md`). Inputs are arbitrary bytes and mutations of
//! valid files (bytes flipped, ranges cut or repeated, hostile tokens such
//! as `nan`, `1e309`, `-1`, `4294967296` spliced in). Every input must read
//! or fail with a one-line error, never panic, and what reads must go on
//! through the voxelizer (on a small grid) and the model file's round trip.
//!
//! Findings of the fuzzers are kept as regression cases at the end.

use hapticell_mesh::model_file::{model_from_bytes, model_to_bytes};
use hapticell_mesh::read::{Format, read_bytes};
use hapticell_mesh::write::{MshVersion, msh_bytes, stl_bytes, vtk_bytes};
use hapticell_mesh::*;
use proptest::prelude::*;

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

fn obj_bytes(s: &TriMesh) -> Vec<u8> {
    let mut t = String::from("# cube\no cube\n");
    for p in &s.positions {
        t += &format!("v {} {} {}\n", p[0], p[1], p[2]);
    }
    for f in &s.triangles {
        t += &format!("f {} {} {}\n", f[0] + 1, f[1] + 1, f[2] + 1);
    }
    t.into_bytes()
}

/// Valid files of every format, version and encoding the readers know.
fn seeds() -> Vec<(Format, Vec<u8>)> {
    let tet = tet_cube();
    let surf = tet.surface();
    let s = Mesh::Surface(surf.clone());
    let mut v = vec![
        (Format::Gmsh, msh_bytes(&tet, MshVersion::V22, false)),
        (Format::Gmsh, msh_bytes(&tet, MshVersion::V22, true)),
        (Format::Gmsh, msh_bytes(&tet, MshVersion::V41, false)),
        (Format::Gmsh, msh_bytes(&tet, MshVersion::V41, true)),
        (Format::Gmsh, msh_bytes(&s, MshVersion::V41, false)),
        (Format::Gmsh, b"$NOD\n4\n1 0 0 0\n2 1 0 0\n3 0 1 0\n4 0 0 1\n$ENDNOD\n$ELM\n1\n1 4 1 1 4 1 2 3 4\n$ENDELM\n".to_vec()),
        (Format::Vtk, vtk_bytes(&tet, false)),
        (Format::Vtk, vtk_bytes(&tet, true)),
        (Format::Vtk, vtk_bytes(&s, false)),
        (Format::Vtk, vtk_bytes(&s, true)),
        (Format::Obj, obj_bytes(&surf)),
        // Old Mac line endings: CR only.
        (
            Format::Obj,
            obj_bytes(&surf)
                .into_iter()
                .map(|b| if b == b'\n' { b'\r' } else { b })
                .collect(),
        ),
        (Format::Stl, stl_bytes(&surf, false)),
        (Format::Stl, stl_bytes(&surf, true)),
    ];
    v.push((
        Format::Vtk,
        b"# vtk DataFile Version 3.0\nt\nASCII\nDATASET POLYDATA\nPOINTS 4 float\n0 0 0 1 0 0 0 1 0 0 0 1\nPOLYGONS 4 16\n3 0 2 1\n3 0 1 3\n3 0 3 2\n3 1 2 3\n".to_vec(),
    ));
    v
}

const TOKENS: &[&str] = &[
    "nan",
    "NaN",
    "inf",
    "-inf",
    "1e309",
    "-1",
    "0",
    "4294967296",
    "18446744073709551616",
    "999999999",
    "-2147483649",
    "\n",
    " ",
    "$EndNodes",
    "$Elements",
    "CELLS",
    "POINTS",
    "facet",
    "endloop",
    "f",
    "v",
    "\r",
    "\x00",
    "1.5",
    "4",
];

/// One mutation of `b`, chosen by `op` and placed by `at` (both from the
/// strategy, so a failing case shrinks to a short list of edits).
fn mutate(b: &mut Vec<u8>, op: u8, at: usize, arg: u8) {
    if b.is_empty() {
        b.push(arg);
        return;
    }
    let i = at % b.len();
    match op % 6 {
        0 => b[i] ^= arg | 1,
        1 => b[i] = arg,
        2 => {
            let end = (i + 1 + arg as usize % 16).min(b.len());
            b.drain(i..end);
        }
        3 => {
            let end = (i + 1 + arg as usize % 32).min(b.len());
            let piece = b[i..end].to_vec();
            b.splice(i..i, piece);
        }
        4 => {
            let t = TOKENS[arg as usize % TOKENS.len()].as_bytes();
            b.splice(i..i, t.iter().copied());
        }
        _ => {
            // Replace a whole token (text formats): the run of
            // non-space bytes around `i`.
            let is_sp = |c: u8| c.is_ascii_whitespace();
            let mut s = i;
            while s > 0 && !is_sp(b[s - 1]) {
                s -= 1;
            }
            let mut e = i;
            while e < b.len() && !is_sp(b[e]) {
                e += 1;
            }
            let t = TOKENS[arg as usize % TOKENS.len()].as_bytes();
            b.splice(s..e, t.iter().copied());
        }
    }
}

/// Reads, and if it reads, voxelizes on a grid of about 16 cubes along the
/// longest side and round-trips the model through the model file.
fn check(data: &[u8], format: Format) -> Result<(), TestCaseError> {
    match read_bytes(data, format) {
        Err(e) => {
            let s = e.to_string();
            prop_assert!(!s.contains('\n') && !s.is_empty(), "message: {s:?}");
        }
        Ok(mesh) => {
            let Some(bbox) = mesh.bbox() else {
                return Ok(());
            };
            let e = bbox.extent();
            let longest = e[0].max(e[1]).max(e[2]);
            if !(longest.is_finite() && longest > 0.0) {
                return Ok(());
            }
            match voxelize_mesh(&mesh, longest / 16.0, &VoxelizeOptions::default()) {
                Ok(model) => {
                    let back = model_from_bytes(&model_to_bytes(&model));
                    prop_assert!(back.as_ref().is_ok_and(|b| *b == model), "round trip");
                }
                Err(e) => prop_assert!(!e.to_string().contains('\n')),
            }
        }
    }
    Ok(())
}

fn format_of(i: usize) -> Format {
    [Format::Gmsh, Format::Vtk, Format::Obj, Format::Stl][i % 4]
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 2048, failure_persistence: None, ..ProptestConfig::default() })]

    #[test]
    fn arbitrary_bytes_never_panic(f in 0usize..4, b in proptest::collection::vec(any::<u8>(), 0..600)) {
        check(&b, format_of(f))?;
    }

    #[test]
    fn arbitrary_text_with_format_words_never_panics(
        f in 0usize..4,
        text in "(\\$MeshFormat|\\$Nodes|\\$EndNodes|\\$Elements|\\$NOD|\\$ELM|# vtk DataFile Version 3.0|ASCII|BINARY|DATASET UNSTRUCTURED_GRID|POINTS|CELLS|CELL_TYPES|solid|facet normal|outer loop|vertex|endloop|endfacet|v|f|[0-9]{1,3}|-1|nan|1e308|\\.|\n| ){0,80}",
    ) {
        check(text.as_bytes(), format_of(f))?;
    }

    #[test]
    fn mutated_valid_files_never_panic(
        seed in 0usize..14,
        edits in proptest::collection::vec((any::<u8>(), any::<usize>(), any::<u8>()), 1..6),
    ) {
        let all = seeds();
        let (format, mut b) = all[seed % all.len()].clone();
        for (op, at, arg) in edits {
            mutate(&mut b, op, at, arg);
        }
        check(&b, format)?;
    }

    #[test]
    fn mutated_model_files_never_panic(
        edits in proptest::collection::vec((any::<u8>(), any::<usize>(), any::<u8>()), 1..4),
        fix_crc in any::<bool>(),
    ) {
        static MODEL: std::sync::OnceLock<Vec<u8>> = std::sync::OnceLock::new();
        // The phantom liver with its embedded surface, made once.
        let mut b = MODEL
            .get_or_init(|| model_to_bytes(&hapticell_mesh::phantom::liver(0.03)))
            .clone();
        // Mutate the payload only; optionally fix the header up so the
        // payload parser (not just the checksum) is exercised.
        let mut payload = b.split_off(24);
        for (op, at, arg) in edits {
            mutate(&mut payload, op, at, arg);
        }
        if fix_crc {
            b[12..16].copy_from_slice(&crc32fast::hash(&payload).to_le_bytes());
            b[16..24].copy_from_slice(&(payload.len() as u64).to_le_bytes());
        }
        b.extend_from_slice(&payload);
        match model_from_bytes(&b) {
            Ok(back) => {
                let again = model_from_bytes(&model_to_bytes(&back));
                prop_assert!(again.is_ok_and(|a| a == back));
            }
            Err(e) => prop_assert!(!e.to_string().contains('\n')),
        }
    }
}

/// Every seed reads as it is (so the mutations start from valid files).
#[test]
fn seeds_are_valid() {
    for (i, (format, b)) in seeds().iter().enumerate() {
        let m = read_bytes(b, *format).unwrap_or_else(|e| panic!("seed {i} ({format:?}): {e}"));
        voxelize_mesh(&m, 0.25, &VoxelizeOptions::default())
            .unwrap_or_else(|e| panic!("seed {i} ({format:?}): {e}"));
    }
}

/// Regression (found by `cargo fuzz run model_file`, 60 s): a payload with
/// a NaN input volume and an island count beyond the grid was accepted
/// (and its NaN broke the model's round trip). Now refused.
#[test]
fn fuzz_finding_model_file_nan_volume() {
    let payload: [u8; 99] = [
        0x48, 0x43, 0x4d, 0x4f, 0x44, 0x45, 0x4c, 0x00, 0x01, 0x00, 0x00, 0x00, 0x31, 0xae, 0x31,
        0x18, 0x63, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00,
        0xe0, 0x3f, 0x02, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x02, 0x00, 0x00, 0x00, 0x00,
        0x00, 0x00, 0x00, 0x02, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00,
        0x00, 0xff, 0xff, 0xff, 0xff, 0xff, 0xff, 0xff, 0xff, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00,
        0x00, 0x00, 0x00, 0x00, 0x00, 0x01, 0x2f, 0xff, 0xff, 0xfc, 0x00, 0x00, 0x00, 0x00, 0x00,
        0x00, 0x00, 0x00, 0x00, 0x28, 0x00, 0x00, 0x00, 0x00,
    ];
    let mut b = b"HCMODEL\0".to_vec();
    b.extend_from_slice(&1u32.to_le_bytes());
    b.extend_from_slice(&crc32fast::hash(&payload).to_le_bytes());
    b.extend_from_slice(&(payload.len() as u64).to_le_bytes());
    b.extend_from_slice(&payload);
    let e = model_from_bytes(&b).unwrap_err().to_string();
    assert!(e.contains("input volume NaN"), "{e}");
}

/// Regression (found by `cargo fuzz run gmsh` after the fix above): a
/// thin tet voxelized with islands dropped saves an island report larger
/// than the cropped grid; a first version of that fix refused the saved
/// model. A model the voxelizer made must always read back.
#[test]
fn fuzz_finding_island_report_of_a_cropped_grid_reads_back() {
    let msh = b"$MeshFormat\n2.2 0 8\n$EndMeshFormat\n$Nodes\n4\n1 0 0 0\n2 1 0 0\n3 0 1 1\n4 5 0 1\n$EndNodes\n$Elements\n2\n1 4 2 1 1 1 2 3 4\n2 2 2 1 1 1 2 3\n$EndElements\n";
    let mesh = read_bytes(msh, Format::Gmsh).unwrap();
    let model = voxelize_mesh(&mesh, 5.0 / 16.0, &VoxelizeOptions::default()).unwrap();
    let back = model_from_bytes(&model_to_bytes(&model)).unwrap();
    assert_eq!(back, model);
}

/// Found in CI (proptest, seed 9 = binary VTK polydata with two edits): one
/// coordinate became about 3e234, finite, so the mesh read; its volume sum
/// overflowed to NaN and the voxelizer stored it, so the saved model did not
/// read back. The voxelizer now refuses a mesh whose volume is not finite.
#[test]
fn fuzz_finding_overflowing_volume_is_refused() {
    let all = seeds();
    let (format, mut b) = all[9].clone();
    for (op, at, arg) in [
        (166u8, 7721353410696883294usize, 44u8),
        (32, 8607469194348139798, 97),
    ] {
        mutate(&mut b, op, at, arg);
    }
    let mesh = read_bytes(&b, format).expect("the mutated file still reads");
    let e = mesh.bbox().unwrap().extent();
    let longest = e[0].max(e[1]).max(e[2]);
    assert!(longest.is_finite() && longest > 1e200);
    let err = voxelize_mesh(&mesh, longest / 16.0, &VoxelizeOptions::default()).unwrap_err();
    let msg = err.to_string();
    assert!(msg.contains("volume") && !msg.contains('\n'), "{msg}");
    check(&b, format).unwrap();
}
