//! Legacy VTK `.vtk` (versions 2 to 5.1): `UNSTRUCTURED_GRID` with
//! tetrahedra (or triangles) and `POLYDATA` with polygons or triangle strips,
//! ASCII or binary (big-endian, as the format prescribes).

use super::cursor::{Cursor, capped, clip};
use crate::{Mesh, MeshError, TetMesh, TriMesh};

fn type_size(ty: &str) -> Option<usize> {
    Some(match ty {
        "bit" | "char" | "unsigned_char" => 1,
        "short" | "unsigned_short" => 2,
        "int" | "unsigned_int" | "vtktypeint32" | "vtktypeuint32" | "float" => 4,
        "long" | "unsigned_long" | "vtktypeint64" | "vtktypeuint64" | "double" | "vtkidtype" => 8,
        _ => return None,
    })
}

fn read_values(
    c: &mut Cursor,
    count: u64,
    ty: &str,
    binary: bool,
    what: &str,
) -> Result<Vec<f64>, MeshError> {
    let ty = ty.to_ascii_lowercase();
    let size = type_size(&ty).ok_or_else(|| c.err(format!("unknown data type `{}`", clip(&ty))))?;
    if binary {
        c.set_binary(true);
        let n = c.check_room(count, size, what)?;
        let mut out = Vec::with_capacity(n);
        for _ in 0..n {
            let b = c.take(size, what)?;
            let v = match (ty.as_str(), size) {
                ("float", _) => f32::from_be_bytes([b[0], b[1], b[2], b[3]]) as f64,
                ("double", _) => f64::from_be_bytes(b.try_into().expect("8 bytes")),
                ("char", 1) => b[0] as i8 as f64,
                (_, 1) => b[0] as f64,
                (t, 2) if t.starts_with('u') => u16::from_be_bytes([b[0], b[1]]) as f64,
                (_, 2) => i16::from_be_bytes([b[0], b[1]]) as f64,
                (t, 4) if t.contains("unsigned") || t.contains("uint") => {
                    u32::from_be_bytes([b[0], b[1], b[2], b[3]]) as f64
                }
                (_, 4) => i32::from_be_bytes([b[0], b[1], b[2], b[3]]) as f64,
                (t, _) if t.contains("unsigned") || t.contains("uint") => {
                    u64::from_be_bytes(b.try_into().expect("8 bytes")) as f64
                }
                _ => i64::from_be_bytes(b.try_into().expect("8 bytes")) as f64,
            };
            out.push(v);
        }
        c.eat_newline();
        c.set_binary(false);
        Ok(out)
    } else {
        let mut out = Vec::with_capacity(capped(count, c.remaining(), 2));
        for k in 0..count {
            out.push(c.f64(&format!("{what} value {} of {count}", k + 1))?);
        }
        Ok(out)
    }
}

fn read_indices(
    c: &mut Cursor,
    count: u64,
    ty: &str,
    binary: bool,
    what: &str,
) -> Result<Vec<i64>, MeshError> {
    let v = read_values(c, count, ty, binary, what)?;
    let mut out = Vec::with_capacity(v.len());
    for x in v {
        if x.fract() != 0.0 || !x.is_finite() || x.abs() > 9.0e15 {
            return Err(c.err(format!("{what}: `{x}` is not an integer")));
        }
        out.push(x as i64);
    }
    Ok(out)
}

fn count_arg(c: &mut Cursor, what: &str) -> Result<u64, MeshError> {
    c.parse::<u64>(what)
}

/// Cells as vertex lists, from either the classic `n id id ...` layout or the
/// 5.1 `OFFSETS` / `CONNECTIVITY` one.
fn read_cells(c: &mut Cursor, binary: bool, keyword: &str) -> Result<Vec<Vec<i64>>, MeshError> {
    let a = count_arg(c, &format!("the {keyword} count"))?;
    let b = count_arg(c, &format!("the {keyword} size"))?;
    c.skip_line();
    // Peek for the 5.1 layout.
    let save = c.pos();
    let peek = c.token().map(|t| t.to_ascii_uppercase());
    if peek.as_deref() == Some(b"OFFSETS") {
        let ty = c.word("the offsets type")?.to_string();
        c.skip_line();
        let offsets = read_indices(c, a, &ty, binary, "offsets")?;
        let kw = c.word("`CONNECTIVITY`")?;
        if !kw.eq_ignore_ascii_case("CONNECTIVITY") {
            return Err(c.err(format!("expected `CONNECTIVITY`, found `{}`", clip(kw))));
        }
        let ty = c.word("the connectivity type")?.to_string();
        c.skip_line();
        let conn = read_indices(c, b, &ty, binary, "connectivity")?;
        let mut cells = Vec::with_capacity(offsets.len().saturating_sub(1));
        for w in offsets.windows(2) {
            let (s, e) = (w[0], w[1]);
            if s < 0 || e < s || e as usize > conn.len() {
                return Err(c.err(format!("bad cell offsets {s}..{e}")));
            }
            cells.push(conn[s as usize..e as usize].to_vec());
        }
        return Ok(cells);
    }
    *c = c.clone_at(save);
    let data = read_indices(c, b, "int", binary, keyword)?;
    let mut cells = Vec::with_capacity(capped(a, data.len(), 2));
    let mut i = 0usize;
    for k in 0..a {
        let n = *data
            .get(i)
            .ok_or_else(|| c.err(format!("{keyword}: list ends before cell {} of {a}", k + 1)))?;
        if n < 0 || i + 1 + n as usize > data.len() {
            return Err(c.err(format!(
                "{keyword}: cell {} has a bad vertex count {n}",
                k + 1
            )));
        }
        cells.push(data[i + 1..i + 1 + n as usize].to_vec());
        i += 1 + n as usize;
    }
    Ok(cells)
}

fn to_u32(
    c: &Cursor,
    v: i64,
    npoints: usize,
    element: &'static str,
    index: usize,
) -> Result<u32, MeshError> {
    if v < 0 || v as u64 >= npoints as u64 {
        let _ = c;
        return Err(MeshError::IndexOutOfRange {
            element,
            index,
            vertex: v,
            count: npoints,
        });
    }
    Ok(v as u32)
}

/// Reads a legacy VTK file held in memory.
pub fn read_vtk(data: &[u8]) -> Result<Mesh, MeshError> {
    let mut c = Cursor::new(data, "vtk");
    let (binary, kind) = header(&mut c)?;
    let mut s = read_sections(&mut c, binary)?;
    let positions = s.points.take().ok_or_else(|| c.err("no POINTS section"))?;
    let np = positions.len();
    if kind == "UNSTRUCTURED_GRID" {
        let types = s
            .cell_types
            .take()
            .ok_or_else(|| c.err("CELLS without CELL_TYPES"))?;
        let (tets, tris) = grid_cells(&c, &s.cells, &types, np)?;
        if !tets.is_empty() {
            let m = TetMesh { positions, tets };
            m.validate()?;
            return Ok(Mesh::Tet(m));
        }
        s.polys = tris
            .into_iter()
            .map(|t| t.iter().map(|&v| v as i64).collect())
            .collect();
    }
    let triangles = triangulate(&c, &s.polys, &s.strips, np)?;
    if triangles.is_empty() {
        return Err(MeshError::NoElements("tetrahedra or triangles"));
    }
    let m = TriMesh {
        positions,
        triangles,
    };
    m.validate()?;
    Ok(Mesh::Surface(m))
}

/// The header: the magic line, the title, the encoding (`true`: binary)
/// and the dataset type (upper case).
fn header(c: &mut Cursor) -> Result<(bool, String), MeshError> {
    let head = c.text_line("the `# vtk DataFile` header")?;
    if !head.to_ascii_lowercase().starts_with("# vtk datafile") {
        return Err(c.err(format!(
            "not a legacy VTK file: first line is `{}`",
            clip(head)
        )));
    }
    c.skip_line(); // title
    let enc = c.text_line("`ASCII` or `BINARY`")?.to_ascii_uppercase();
    let binary = match enc.as_str() {
        "ASCII" => false,
        "BINARY" => true,
        other => {
            return Err(c.err(format!(
                "expected `ASCII` or `BINARY`, found `{}`",
                clip(other)
            )));
        }
    };
    let kw = c.word("`DATASET`")?;
    if !kw.eq_ignore_ascii_case("DATASET") {
        return Err(c.err(format!("expected `DATASET`, found `{}`", clip(kw))));
    }
    let kind = c.word("the dataset type")?.to_ascii_uppercase();
    if kind != "UNSTRUCTURED_GRID" && kind != "POLYDATA" {
        return Err(c.err(format!(
            "dataset `{kind}` is not supported (UNSTRUCTURED_GRID and POLYDATA are)"
        )));
    }
    c.skip_line();
    Ok((binary, kind))
}

/// A legacy VTK file's sections as read.
#[derive(Default)]
struct Sections {
    points: Option<Vec<[f64; 3]>>,
    cells: Vec<Vec<i64>>,
    cell_types: Option<Vec<i64>>,
    polys: Vec<Vec<i64>>,
    strips: Vec<Vec<i64>>,
}

/// The geometry sections, up to the first data section (`POINT_DATA`,
/// `CELL_DATA`, `FIELD`) or the end.
fn read_sections(c: &mut Cursor, binary: bool) -> Result<Sections, MeshError> {
    let mut s = Sections::default();
    while let Some(tok) = c.token() {
        let kw = String::from_utf8_lossy(tok).to_ascii_uppercase();
        match kw.as_str() {
            "POINTS" => {
                let n = count_arg(c, "the point count")?;
                let ty = c.word("the point type")?.to_string();
                c.skip_line();
                let v = read_values(c, n.saturating_mul(3), &ty, binary, "points")?;
                s.points = Some(v.chunks_exact(3).map(|p| [p[0], p[1], p[2]]).collect());
            }
            "CELLS" => s.cells = read_cells(c, binary, "CELLS")?,
            "POLYGONS" => s.polys = read_cells(c, binary, "POLYGONS")?,
            "TRIANGLE_STRIPS" => s.strips = read_cells(c, binary, "TRIANGLE_STRIPS")?,
            "VERTICES" | "LINES" => {
                let _ = read_cells(c, binary, &kw)?;
            }
            "CELL_TYPES" => {
                let n = count_arg(c, "the cell type count")?;
                c.skip_line();
                s.cell_types = Some(read_indices(c, n, "int", binary, "cell types")?);
            }
            "METADATA" => {
                // Until an empty line.
                c.skip_line();
                while let Some(l) = c.line() {
                    if l.iter().all(|b| b.is_ascii_whitespace()) {
                        break;
                    }
                }
            }
            "POINT_DATA" | "CELL_DATA" | "FIELD" => break,
            other => {
                return Err(c.err(format!(
                    "unexpected keyword `{}` (a truncated file, or a section this reader does not know)",
                    clip(other)
                )));
            }
        }
    }
    Ok(s)
}

/// An unstructured grid's tetrahedra and triangles (of VTK cell types 10
/// and 24, 5 and 22); other cell types are left out.
#[allow(clippy::type_complexity)]
fn grid_cells(
    c: &Cursor,
    cells: &[Vec<i64>],
    types: &[i64],
    np: usize,
) -> Result<(Vec<[u32; 4]>, Vec<[u32; 3]>), MeshError> {
    if types.len() != cells.len() {
        return Err(c.err(format!(
            "{} cells but {} cell types",
            cells.len(),
            types.len()
        )));
    }
    let mut tets = Vec::new();
    let mut tris = Vec::new();
    for (i, (cell, &ty)) in cells.iter().zip(types).enumerate() {
        match ty {
            10 | 24 if cell.len() >= 4 => {
                let mut t = [0u32; 4];
                for k in 0..4 {
                    t[k] = to_u32(c, cell[k], np, "tetrahedron", i)?;
                }
                tets.push(t);
            }
            5 | 22 if cell.len() >= 3 => {
                let mut t = [0u32; 3];
                for k in 0..3 {
                    t[k] = to_u32(c, cell[k], np, "triangle", i)?;
                }
                tris.push(t);
            }
            10 | 24 | 5 | 22 => {
                return Err(c.err(format!(
                    "cell {i} of type {ty} has only {} vertices",
                    cell.len()
                )));
            }
            _ => {}
        }
    }
    Ok((tets, tris))
}

/// Polygons (fans) and triangle strips as triangles.
fn triangulate(
    c: &Cursor,
    polys: &[Vec<i64>],
    strips: &[Vec<i64>],
    np: usize,
) -> Result<Vec<[u32; 3]>, MeshError> {
    let mut triangles = Vec::new();
    for (i, p) in polys.iter().enumerate() {
        if p.len() < 3 {
            continue;
        }
        let a = to_u32(c, p[0], np, "polygon", i)?;
        for k in 1..p.len() - 1 {
            triangles.push([
                a,
                to_u32(c, p[k], np, "polygon", i)?,
                to_u32(c, p[k + 1], np, "polygon", i)?,
            ]);
        }
    }
    for (i, s) in strips.iter().enumerate() {
        for k in 0..s.len().saturating_sub(2) {
            let v = [
                to_u32(c, s[k], np, "triangle strip", i)?,
                to_u32(c, s[k + 1], np, "triangle strip", i)?,
                to_u32(c, s[k + 2], np, "triangle strip", i)?,
            ];
            triangles.push(if k % 2 == 0 { v } else { [v[1], v[0], v[2]] });
        }
    }
    Ok(triangles)
}
