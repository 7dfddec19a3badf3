//! Wavefront OBJ: `v` and `f` lines (any line ending, negative indices,
//! polygons fan-triangulated, `v/vt/vn` and `v//vn` corners). Everything else
//! (normals, texture coordinates, groups, materials) is ignored.

use super::cursor::clip;
use crate::{Mesh, MeshError, TriMesh};

fn err(line: usize, message: String) -> MeshError {
    MeshError::Format {
        format: "obj",
        at: format!("line {line}"),
        message,
    }
}

/// The lines of `text` ended by LF, CRLF or a lone CR (old Mac files), as
/// `str::lines` but for the last.
fn any_lines(text: &str) -> impl Iterator<Item = &str> {
    let mut rest = text;
    std::iter::from_fn(move || {
        if rest.is_empty() {
            return None;
        }
        match rest.find(['\r', '\n']) {
            None => Some(std::mem::take(&mut rest)),
            Some(i) => {
                let line = &rest[..i];
                let end = if rest[i..].starts_with("\r\n") { 2 } else { 1 };
                rest = &rest[i + end..];
                Some(line)
            }
        }
    })
}

/// Reads an OBJ file held in memory.
pub fn read_obj(data: &[u8]) -> Result<Mesh, MeshError> {
    let text = std::str::from_utf8(data).map_err(|e| {
        let line = data[..e.valid_up_to()]
            .iter()
            .filter(|&&b| b == b'\n')
            .count()
            + 1;
        err(line, "not UTF-8 text (is this a binary file?)".into())
    })?;
    let mut positions: Vec<[f64; 3]> = Vec::new();
    let mut triangles: Vec<[u32; 3]> = Vec::new();
    let mut corners: Vec<u32> = Vec::new();
    for (ln, raw) in any_lines(text).enumerate() {
        let ln = ln + 1;
        let line = raw.split('#').next().unwrap_or("").trim();
        let mut toks = line.split_whitespace();
        match toks.next() {
            Some("v") => {
                let mut p = [0.0; 3];
                for (a, x) in p.iter_mut().enumerate() {
                    let t = toks
                        .next()
                        .ok_or_else(|| err(ln, format!("vertex has {a} coordinates, needs 3")))?;
                    *x = t
                        .parse()
                        .map_err(|_| err(ln, format!("bad coordinate `{}`", clip(t))))?;
                }
                positions.push(p);
            }
            Some("f") => {
                corners.clear();
                for t in toks {
                    let idx = t.split('/').next().unwrap_or("");
                    let v: i64 = idx
                        .parse()
                        .map_err(|_| err(ln, format!("bad face corner `{}`", clip(t))))?;
                    let n = positions.len() as i64;
                    let abs = if v > 0 {
                        v - 1
                    } else if v < 0 {
                        n + v
                    } else {
                        return Err(err(ln, "face index 0 (OBJ indices start at 1)".into()));
                    };
                    if abs < 0 || abs >= n {
                        return Err(err(
                            ln,
                            format!(
                                "face refers to vertex {v}, but {n} vertices are defined so far"
                            ),
                        ));
                    }
                    corners.push(abs as u32);
                }
                if corners.len() < 3 {
                    return Err(err(ln, format!("face with {} corners", corners.len())));
                }
                for k in 1..corners.len() - 1 {
                    triangles.push([corners[0], corners[k], corners[k + 1]]);
                }
            }
            _ => {}
        }
    }
    let m = TriMesh {
        positions,
        triangles,
    };
    m.validate()?;
    Ok(Mesh::Surface(m))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_line_ending_reads_the_same() {
        let lf = "v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\nf 1 2 3\nf 1 2 4\n";
        let want = read_obj(lf.as_bytes()).unwrap();
        for (name, text) in [
            ("CRLF", lf.replace('\n', "\r\n")),
            ("CR", lf.replace('\n', "\r")),
            ("no final break", lf.trim_end().to_string()),
        ] {
            let got = read_obj(text.as_bytes()).unwrap_or_else(|e| panic!("{name}: {e}"));
            assert_eq!(got, want, "{name}");
        }
        // Line numbers in errors count CR-only lines too.
        let e = read_obj(b"v 0 0 0\rv 1 0\r").unwrap_err().to_string();
        assert!(e.contains("line 2"), "{e}");
    }
}
