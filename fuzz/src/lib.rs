//! Shared checks of the fuzz targets: each reader gets arbitrary bytes;
//! what it accepts goes on through the next stage (the voxelizer at a
//! spacing that keeps the grid small, the model file's round trip), so a
//! panic anywhere downstream of a reader is found too.

use hapticell_mesh::model_file::{model_from_bytes, model_to_bytes};
use hapticell_mesh::read::{Format, read_bytes};
use hapticell_mesh::{Mesh, VoxelizeOptions, voxelize_mesh};

/// Reads `data` as `format`; if it reads, voxelizes it on a grid of at most
/// about 16 cubes along its longest side and round-trips the model.
pub fn mesh(data: &[u8], format: Format) {
    let Ok(mesh) = read_bytes(data, format) else {
        return;
    };
    voxelize_small(&mesh);
}

/// Voxelizes `mesh` at a spacing of a sixteenth of its longest extent (a
/// bounded grid whatever the coordinates) and round-trips the result.
pub fn voxelize_small(mesh: &Mesh) {
    let verts = match mesh {
        Mesh::Tet(t) => t.positions.len(),
        Mesh::Surface(s) => s.positions.len(),
    };
    if verts > 20_000 {
        return;
    }
    let Some(bbox) = mesh.bbox() else {
        return;
    };
    let e = bbox.extent();
    let longest = e[0].max(e[1]).max(e[2]);
    if !(longest.is_finite() && longest > 0.0) {
        return;
    }
    let spacing = longest / 16.0;
    if let Ok(model) = voxelize_mesh(mesh, spacing, &VoxelizeOptions::default()) {
        let bytes = model_to_bytes(&model);
        let back = model_from_bytes(&bytes).expect("a saved model reads back");
        assert_eq!(back, model, "model file round trip");
    }
}

/// Parses `data` as a model file, first as it is, then with a valid header
/// (magic, version, length, CRC) put in front of it, so the payload parser
/// is reached.
pub fn model_file(data: &[u8]) {
    let _ = model_from_bytes(data);
    let mut b = Vec::with_capacity(24 + data.len());
    b.extend_from_slice(b"HCMODEL\0");
    b.extend_from_slice(&1u32.to_le_bytes());
    b.extend_from_slice(&crc32(data).to_le_bytes());
    b.extend_from_slice(&(data.len() as u64).to_le_bytes());
    b.extend_from_slice(data);
    if let Ok(m) = model_from_bytes(&b) {
        assert_eq!(model_from_bytes(&model_to_bytes(&m)).ok(), Some(m));
    }
}

/// CRC-32 (IEEE), bitwise: the fuzz crate needs no extra dependency.
fn crc32(d: &[u8]) -> u32 {
    let mut c = !0u32;
    for &b in d {
        c ^= u32::from(b);
        for _ in 0..8 {
            c = if c & 1 != 0 {
                (c >> 1) ^ 0xEDB8_8320
            } else {
                c >> 1
            };
        }
    }
    !c
}
