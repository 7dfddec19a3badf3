//! STL, ASCII or binary. Corners with bit-identical coordinates are merged
//! into one vertex, so that a closed STL surface is a closed indexed mesh.

use std::collections::HashMap;

use super::cursor::{Cursor, clip};
use crate::{Mesh, MeshError, TriMesh};

struct Merge {
    map: HashMap<[u64; 3], u32>,
    positions: Vec<[f64; 3]>,
}

impl Merge {
    fn vertex(&mut self, p: [f64; 3]) -> u32 {
        // +0.0 and -0.0 are the same point.
        let key = p.map(|x| if x == 0.0 { 0 } else { x.to_bits() });
        let n = self.positions.len() as u32;
        *self.map.entry(key).or_insert_with(|| {
            self.positions.push(p);
            n
        })
    }
}

/// Reads an STL file held in memory.
pub fn read_stl(data: &[u8]) -> Result<Mesh, MeshError> {
    let mut m = Merge {
        map: HashMap::new(),
        positions: Vec::new(),
    };
    let binary_count = (data.len() >= 84)
        .then(|| u32::from_le_bytes([data[80], data[81], data[82], data[83]]) as u64);
    let looks_ascii = {
        let start = data
            .iter()
            .position(|b| !b.is_ascii_whitespace())
            .unwrap_or(0);
        data[start..].starts_with(b"solid")
    };
    let is_binary = match binary_count {
        Some(n) if 84 + 50 * n == data.len() as u64 => true,
        Some(n) if !looks_ascii => {
            return Err(MeshError::Format {
                format: "stl",
                at: "byte 80".into(),
                message: format!(
                    "binary STL header promises {n} triangles ({} bytes), but the file has {} bytes: truncated or corrupt",
                    84 + 50 * n,
                    data.len()
                ),
            });
        }
        _ => false,
    };
    let triangles = if is_binary {
        read_binary(data, &mut m)?
    } else {
        if !looks_ascii {
            return Err(MeshError::Format {
                format: "stl",
                at: "line 1".into(),
                message: "neither an ASCII STL (`solid ...`) nor a binary one".into(),
            });
        }
        read_ascii(data, &mut m)?
    };
    let mesh = TriMesh {
        positions: m.positions,
        triangles,
    };
    mesh.validate()?;
    Ok(Mesh::Surface(mesh))
}

/// The triangles of a binary STL, their corners merged into `m`.
fn read_binary(data: &[u8], m: &mut Merge) -> Result<Vec<[u32; 3]>, MeshError> {
    let mut triangles = Vec::new();
    let mut c = Cursor::new(data, "stl");
    c.set_binary(true);
    c.take(80, "the header")?;
    let n = c.i32(true, "the triangle count")? as u32 as u64;
    let n = c.check_room(n, 50, "triangles")?;
    m.map.reserve(n / 2);
    triangles.reserve(n);
    for _ in 0..n {
        c.take(12, "a normal")?;
        let mut t = [0u32; 3];
        for v in &mut t {
            let p = [
                c.f32_bin(true, "x")? as f64,
                c.f32_bin(true, "y")? as f64,
                c.f32_bin(true, "z")? as f64,
            ];
            check_finite(&c, p)?;
            *v = m.vertex(p);
        }
        c.take(2, "the attribute")?;
        triangles.push(t);
    }
    Ok(triangles)
}

/// The triangles of an ASCII STL (facets fanned), their corners merged
/// into `m`.
fn read_ascii(data: &[u8], m: &mut Merge) -> Result<Vec<[u32; 3]>, MeshError> {
    let mut triangles = Vec::new();
    let mut c = Cursor::new(data, "stl");
    c.skip_line(); // solid name
    loop {
        let w = match c.token() {
            Some(w) => w,
            None => return Err(c.err("file ends before `endsolid`")),
        };
        match w {
            b"endsolid" => break,
            b"facet" => {
                // normal nx ny nz
                let kw = c.word("`normal`")?;
                if kw != "normal" {
                    return Err(c.err(format!("expected `normal`, found `{}`", clip(kw))));
                }
                for _ in 0..3 {
                    c.f64("a normal component")?;
                }
                expect(&mut c, "outer")?;
                expect(&mut c, "loop")?;
                let mut corners = Vec::with_capacity(3);
                loop {
                    let w = c.word("`vertex` or `endloop`")?;
                    match w {
                        "vertex" => {
                            let p = [c.f64("x")?, c.f64("y")?, c.f64("z")?];
                            check_finite(&c, p)?;
                            if corners.len() >= 64 {
                                return Err(c.err("facet with more than 64 vertices"));
                            }
                            corners.push(m.vertex(p));
                        }
                        "endloop" => break,
                        other => {
                            return Err(
                                c.err(format!("expected `vertex`, found `{}`", clip(other)))
                            );
                        }
                    }
                }
                expect(&mut c, "endfacet")?;
                if corners.len() < 3 {
                    return Err(c.err(format!("facet with {} vertices", corners.len())));
                }
                for k in 1..corners.len() - 1 {
                    triangles.push([corners[0], corners[k], corners[k + 1]]);
                }
            }
            other => {
                return Err(c.err(format!(
                    "expected `facet` or `endsolid`, found `{}`",
                    clip(&String::from_utf8_lossy(other))
                )));
            }
        }
    }
    Ok(triangles)
}

fn expect(c: &mut Cursor, kw: &str) -> Result<(), MeshError> {
    let w = c.word(&format!("`{kw}`"))?;
    if w != kw {
        return Err(c.err(format!("expected `{kw}`, found `{}`", clip(w))));
    }
    Ok(())
}

fn check_finite(c: &Cursor, p: [f64; 3]) -> Result<(), MeshError> {
    if p.iter().all(|x| x.is_finite()) {
        Ok(())
    } else {
        Err(c.err("a vertex coordinate is not a finite number"))
    }
}
