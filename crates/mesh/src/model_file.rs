//! The saved model file: a small binary format that loads in milliseconds.
//!
//! Layout (little-endian):
//!
//! | bytes | field |
//! |---|---|
//! | 8 | magic `HCMODEL\0` |
//! | 4 | format version (u32, currently 1) |
//! | 4 | CRC-32 (IEEE) of the payload |
//! | 8 | payload length (u64) |
//! | ... | payload |
//!
//! Payload: origin (3 f64, m), spacing (f64, m), cube counts (3 u64), input
//! volume (f64, m^3), island report (u64 islands, u64 cubes, u8 dropped),
//! active mask (one bit per cube, x-fastest, LSB first), material ids (u16
//! per cube), then an embedding flag (u8) and, if 1: vertex count (u64),
//! triangle count (u64), rest positions (3 f64 each), triangles (3 u32),
//! cubes (3 u32), local coordinates (3 f64). Floats are stored bit-exact.
//!
//! Files are written to a temporary name beside the target and renamed, so
//! a crash never leaves a half-written model under the real name.

use std::io::Write;
use std::path::Path;

use hapticell_core::grid::check_size;

use crate::MeshError;
use crate::embed::SurfaceEmbedding;
use crate::voxel::{IslandReport, VoxelModel};

const MAGIC: &[u8; 8] = b"HCMODEL\0";
/// The model file format version this build writes and reads.
pub const MODEL_VERSION: u32 = 1;
const HEADER: usize = 24;

/// Serializes a model to bytes (see the module docs for the layout).
pub fn model_to_bytes(m: &VoxelModel) -> Vec<u8> {
    let n = m.active.len();
    let mut p: Vec<u8> = Vec::with_capacity(128 + n / 8 + 2 * n);
    for x in m.origin_m {
        p.extend_from_slice(&x.to_le_bytes());
    }
    p.extend_from_slice(&m.spacing_m.to_le_bytes());
    for c in m.cubes {
        p.extend_from_slice(&(c as u64).to_le_bytes());
    }
    p.extend_from_slice(&m.input_volume_m3.to_le_bytes());
    p.extend_from_slice(&(m.islands.islands as u64).to_le_bytes());
    p.extend_from_slice(&(m.islands.island_cubes as u64).to_le_bytes());
    p.push(m.islands.dropped as u8);
    let mut bits = vec![0u8; n.div_ceil(8)];
    for (i, &a) in m.active.iter().enumerate() {
        if a {
            bits[i / 8] |= 1 << (i % 8);
        }
    }
    p.extend_from_slice(&bits);
    for &id in &m.material_ids {
        p.extend_from_slice(&id.to_le_bytes());
    }
    match &m.embedding {
        None => p.push(0),
        Some(e) => {
            p.push(1);
            p.extend_from_slice(&(e.vertex_count() as u64).to_le_bytes());
            p.extend_from_slice(&(e.triangles().len() as u64).to_le_bytes());
            for v in e.rest_positions() {
                for x in v {
                    p.extend_from_slice(&x.to_le_bytes());
                }
            }
            for t in e.triangles() {
                for x in t {
                    p.extend_from_slice(&x.to_le_bytes());
                }
            }
            for c in e.cubes() {
                for x in c {
                    p.extend_from_slice(&x.to_le_bytes());
                }
            }
            for l in e.local_coords() {
                for x in l {
                    p.extend_from_slice(&x.to_le_bytes());
                }
            }
        }
    }
    let mut out = Vec::with_capacity(HEADER + p.len());
    out.extend_from_slice(MAGIC);
    out.extend_from_slice(&MODEL_VERSION.to_le_bytes());
    out.extend_from_slice(&crc32fast::hash(&p).to_le_bytes());
    out.extend_from_slice(&(p.len() as u64).to_le_bytes());
    out.extend_from_slice(&p);
    out
}

struct Reader<'a> {
    d: &'a [u8],
    pos: usize,
}

impl<'a> Reader<'a> {
    fn take(&mut self, n: usize, what: &str) -> Result<&'a [u8], MeshError> {
        if n > self.d.len() - self.pos {
            return Err(MeshError::ModelFile(format!("truncated inside {what}")));
        }
        let s = &self.d[self.pos..self.pos + n];
        self.pos += n;
        Ok(s)
    }
    fn u64(&mut self, what: &str) -> Result<u64, MeshError> {
        Ok(u64::from_le_bytes(
            self.take(8, what)?.try_into().expect("8 bytes"),
        ))
    }
    fn u32(&mut self, what: &str) -> Result<u32, MeshError> {
        Ok(u32::from_le_bytes(
            self.take(4, what)?.try_into().expect("4 bytes"),
        ))
    }
    fn f64(&mut self, what: &str) -> Result<f64, MeshError> {
        Ok(f64::from_le_bytes(
            self.take(8, what)?.try_into().expect("8 bytes"),
        ))
    }
    fn u8(&mut self, what: &str) -> Result<u8, MeshError> {
        Ok(self.take(1, what)?[0])
    }
    /// `count` items of `size` bytes must fit in what is left.
    fn room(&self, count: u64, size: usize, what: &str) -> Result<usize, MeshError> {
        if count as u128 * size as u128 > (self.d.len() - self.pos) as u128 {
            return Err(MeshError::ModelFile(format!(
                "{what}: count {count} exceeds the file"
            )));
        }
        Ok(count as usize)
    }
}

/// Parses a model from bytes: checks magic, version, length and checksum
/// before reading anything else.
pub fn model_from_bytes(d: &[u8]) -> Result<VoxelModel, MeshError> {
    if d.len() < HEADER || &d[..8] != MAGIC {
        return Err(MeshError::ModelFile(
            "not a hapticell model file (bad magic); make one with `hapticell mesh ... --out FILE`"
                .into(),
        ));
    }
    let version = u32::from_le_bytes(d[8..12].try_into().expect("4 bytes"));
    if version != MODEL_VERSION {
        return Err(MeshError::ModelVersion {
            found: version,
            supported: MODEL_VERSION,
        });
    }
    let stored = u32::from_le_bytes(d[12..16].try_into().expect("4 bytes"));
    let len = u64::from_le_bytes(d[16..24].try_into().expect("8 bytes"));
    if len != (d.len() - HEADER) as u64 {
        return Err(MeshError::ModelFile(format!(
            "length {} in the header, but {} bytes follow it: truncated or damaged",
            len,
            d.len() - HEADER
        )));
    }
    let payload = &d[HEADER..];
    let computed = crc32fast::hash(payload);
    if computed != stored {
        return Err(MeshError::ModelChecksum { stored, computed });
    }
    let mut r = Reader { d: payload, pos: 0 };
    let origin_m = [r.f64("origin")?, r.f64("origin")?, r.f64("origin")?];
    let spacing_m = r.f64("spacing")?;
    let mut cubes = [0usize; 3];
    for c in &mut cubes {
        *c = usize::try_from(r.u64("cube counts")?)
            .map_err(|_| MeshError::ModelFile("cube count too large".into()))?;
    }
    let n = check_size(cubes)?;
    if !(spacing_m.is_finite() && spacing_m > 0.0 && origin_m.iter().all(|x| x.is_finite())) {
        return Err(MeshError::ModelFile(
            "grid origin or spacing is not finite".into(),
        ));
    }
    let input_volume_m3 = r.f64("input volume")?;
    if !input_volume_m3.is_finite() {
        // Found by the `model_file` fuzz target: a NaN volume was accepted.
        // (The island report is not bounded by the grid: the grid is
        // cropped to the main body after islands are dropped.)
        return Err(MeshError::ModelFile(format!(
            "input volume {input_volume_m3} m^3 is not a finite number"
        )));
    }
    let islands = IslandReport {
        islands: r.u64("island report")? as usize,
        island_cubes: r.u64("island report")? as usize,
        dropped: r.u8("island report")? != 0,
    };
    r.room(n as u64, 2, "cubes")?;
    let bits = r.take(n.div_ceil(8), "the mask")?;
    let active: Vec<bool> = (0..n).map(|i| bits[i / 8] >> (i % 8) & 1 == 1).collect();
    let ids = r.take(2 * n, "material ids")?;
    let material_ids: Vec<u16> = ids
        .chunks_exact(2)
        .map(|c| u16::from_le_bytes([c[0], c[1]]))
        .collect();
    let embedding = read_embedding(&mut r, cubes)?;
    if r.pos != payload.len() {
        return Err(MeshError::ModelFile(format!(
            "{} unexpected bytes at the end",
            payload.len() - r.pos
        )));
    }
    Ok(VoxelModel {
        origin_m,
        spacing_m,
        cubes,
        active,
        material_ids,
        embedding,
        input_volume_m3,
        islands,
    })
}

/// The surface embedding after its flag (0: none, 1: one follows), each
/// vertex tied to a cube of the grid of `cubes`.
fn read_embedding(
    r: &mut Reader,
    cubes: [usize; 3],
) -> Result<Option<SurfaceEmbedding>, MeshError> {
    Ok(match r.u8("the embedding flag")? {
        0 => None,
        1 => {
            let nv = r.u64("vertex count")?;
            let nt = r.u64("triangle count")?;
            let nv = r.room(nv, 24 + 12 + 24, "vertices")?;
            let nt = r.room(nt, 12, "triangles")?;
            let mut rest = Vec::with_capacity(nv);
            for _ in 0..nv {
                rest.push([r.f64("rest")?, r.f64("rest")?, r.f64("rest")?]);
            }
            let mut tris = Vec::with_capacity(nt);
            for _ in 0..nt {
                let t = [
                    r.u32("triangles")?,
                    r.u32("triangles")?,
                    r.u32("triangles")?,
                ];
                if t.iter().any(|&v| v as usize >= nv) {
                    return Err(MeshError::ModelFile(
                        "embedded triangle refers to a missing vertex".into(),
                    ));
                }
                tris.push(t);
            }
            let mut cube = Vec::with_capacity(nv);
            for _ in 0..nv {
                let c = [r.u32("cubes")?, r.u32("cubes")?, r.u32("cubes")?];
                if (0..3).any(|a| c[a] as usize >= cubes[a]) {
                    return Err(MeshError::ModelFile(
                        "embedded vertex tied to a cube outside the grid".into(),
                    ));
                }
                cube.push(c);
            }
            let mut local = Vec::with_capacity(nv);
            for _ in 0..nv {
                local.push([r.f64("local")?, r.f64("local")?, r.f64("local")?]);
            }
            if !rest.iter().chain(&local).flatten().all(|x| x.is_finite()) {
                return Err(MeshError::ModelFile(
                    "embedded surface has a coordinate that is not a finite number".into(),
                ));
            }
            Some(SurfaceEmbedding::from_parts(rest, tris, cube, local))
        }
        f => return Err(MeshError::ModelFile(format!("bad embedding flag {f}"))),
    })
}

/// Writes `bytes` to `path` through a temporary file in the same folder and
/// a rename.
pub(crate) fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), MeshError> {
    let io = |err| MeshError::Io {
        path: path.to_path_buf(),
        err,
    };
    let name = path
        .file_name()
        .ok_or_else(|| MeshError::Invalid(format!("{} is not a file name", path.display())))?;
    let mut tmp_name = std::ffi::OsString::from(".");
    tmp_name.push(name);
    tmp_name.push(format!(".tmp{}", std::process::id()));
    let tmp = path.with_file_name(tmp_name);
    let result = (|| {
        let mut f = std::fs::File::create(&tmp)?;
        f.write_all(bytes)?;
        f.sync_all()?;
        std::fs::rename(&tmp, path)
    })();
    if let Err(e) = result {
        let _ = std::fs::remove_file(&tmp);
        return Err(io(e));
    }
    Ok(())
}

/// Saves a model (see the module docs), atomically.
pub fn save_model(path: &Path, model: &VoxelModel) -> Result<(), MeshError> {
    write_atomic(path, &model_to_bytes(model))
}

/// Loads a model saved by [`save_model`]; a damaged file, another version or
/// another kind of file is refused with a clear message.
pub fn load_model(path: &Path) -> Result<VoxelModel, MeshError> {
    let d =
        crate::read::read_input_file(path, crate::read::MAX_MESH_FILE_BYTES).map_err(|err| {
            MeshError::Io {
                path: path.to_path_buf(),
                err,
            }
        })?;
    model_from_bytes(&d).map_err(|e| e.in_file(path))
}
