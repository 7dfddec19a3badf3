//! Gmsh `.msh`: the legacy v1 format (`$NOD`/`$ELM`), 2.x and 4.1, each in
//! ASCII or binary. Linear and higher-order tetrahedra (their corner nodes)
//! and triangles are kept; every other element is skipped.

use std::collections::HashMap;

use super::cursor::{Cursor, capped, clip};
use crate::{Mesh, MeshError, TetMesh, TriMesh};

/// Nodes per element for Gmsh's element types (those a mesh may hold).
fn nodes_per_type(t: i64) -> Option<usize> {
    Some(match t {
        1 => 2,
        2 => 3,
        3 => 4,
        4 => 4,
        5 => 8,
        6 => 6,
        7 => 5,
        8 => 3,
        9 => 6,
        10 => 9,
        11 => 10,
        12 => 27,
        13 => 18,
        14 => 14,
        15 => 1,
        16 => 8,
        17 => 20,
        18 => 15,
        19 => 13,
        20 => 9,
        21 => 10,
        22 => 12,
        23 => 15,
        24 => 15,
        25 => 21,
        26 => 4,
        27 => 5,
        28 => 6,
        29 => 20,
        30 => 35,
        31 => 56,
        92 => 64,
        93 => 125,
        _ => return None,
    })
}

fn is_tet(t: i64) -> bool {
    matches!(t, 4 | 11 | 29 | 30 | 31)
}
fn is_tri(t: i64) -> bool {
    matches!(t, 2 | 9 | 20 | 21 | 22 | 23 | 24 | 25)
}

#[derive(Default)]
struct Acc {
    positions: Vec<[f64; 3]>,
    tag_index: HashMap<u64, u32>,
    tets: Vec<[u64; 4]>,
    tris: Vec<[u64; 3]>,
}

impl Acc {
    fn node(&mut self, c: &Cursor, tag: u64, p: [f64; 3]) -> Result<(), MeshError> {
        let idx = self.positions.len() as u32;
        if self.tag_index.insert(tag, idx).is_some() {
            return Err(c.err(format!("node tag {tag} appears twice")));
        }
        self.positions.push(p);
        Ok(())
    }
    fn element(&mut self, c: &Cursor, ty: i64, nodes: &[u64]) -> Result<(), MeshError> {
        if let Some(n) = nodes_per_type(ty)
            && nodes.len() < n
        {
            return Err(c.err(format!(
                "element of type {ty} needs {n} nodes, found {}",
                nodes.len()
            )));
        }
        if is_tet(ty) {
            if nodes.len() < 4 {
                return Err(c.err("tetrahedron with fewer than 4 nodes"));
            }
            self.tets.push([nodes[0], nodes[1], nodes[2], nodes[3]]);
        } else if is_tri(ty) {
            if nodes.len() < 3 {
                return Err(c.err("triangle with fewer than 3 nodes"));
            }
            self.tris.push([nodes[0], nodes[1], nodes[2]]);
        }
        Ok(())
    }
    fn finish(self) -> Result<Mesh, MeshError> {
        let map = |tag: u64, element: &'static str, index: usize| -> Result<u32, MeshError> {
            self.tag_index.get(&tag).copied().ok_or(MeshError::Format {
                format: "gmsh",
                at: format!("{element} {}", index + 1),
                message: format!("refers to node {tag}, which is not in the node list"),
            })
        };
        if !self.tets.is_empty() {
            let mut tets = Vec::with_capacity(self.tets.len());
            for (i, t) in self.tets.iter().enumerate() {
                tets.push([
                    map(t[0], "tetrahedron", i)?,
                    map(t[1], "tetrahedron", i)?,
                    map(t[2], "tetrahedron", i)?,
                    map(t[3], "tetrahedron", i)?,
                ]);
            }
            let m = TetMesh {
                positions: self.positions,
                tets,
            };
            m.validate()?;
            Ok(Mesh::Tet(m))
        } else if !self.tris.is_empty() {
            let mut triangles = Vec::with_capacity(self.tris.len());
            for (i, t) in self.tris.iter().enumerate() {
                triangles.push([
                    map(t[0], "triangle", i)?,
                    map(t[1], "triangle", i)?,
                    map(t[2], "triangle", i)?,
                ]);
            }
            let m = TriMesh {
                positions: self.positions,
                triangles,
            };
            m.validate()?;
            Ok(Mesh::Surface(m))
        } else {
            Err(MeshError::NoElements("tetrahedra or triangles"))
        }
    }
}

/// Reads a Gmsh file held in memory.
pub fn read_msh(data: &[u8]) -> Result<Mesh, MeshError> {
    let mut c = Cursor::new(data, "gmsh");
    let first = c.text_line("a `$MeshFormat` or `$NOD` header")?;
    match first {
        "$NOD" | "$NOE" => read_v1(&mut c),
        "$MeshFormat" => {
            let l = c.text_line("the format line")?;
            let mut it = l.split_whitespace();
            let version: f64 = it
                .next()
                .and_then(|v| v.parse().ok())
                .ok_or_else(|| c.err(format!("bad format line `{}`", clip(l))))?;
            let file_type: u32 = it
                .next()
                .and_then(|v| v.parse().ok())
                .ok_or_else(|| c.err(format!("bad format line `{}`", clip(l))))?;
            let data_size: usize = it
                .next()
                .and_then(|v| v.parse().ok())
                .ok_or_else(|| c.err(format!("bad format line `{}`", clip(l))))?;
            let binary = file_type == 1;
            let mut le = true;
            if binary {
                let one = c.array::<4>("the endianness marker")?;
                if i32::from_le_bytes(one) == 1 {
                    le = true;
                } else if i32::from_be_bytes(one) == 1 {
                    le = false;
                } else {
                    return Err(c.err("binary endianness marker is not 1"));
                }
            }
            expect_end(&mut c, "MeshFormat", binary)?;
            if (2.0..3.0).contains(&version) {
                if binary && data_size != 8 {
                    return Err(c.err(format!(
                        "binary data size {data_size} is not supported (need 8)"
                    )));
                }
                read_v2(&mut c, binary, le)
            } else if (version - 4.1).abs() < 1e-9 {
                if binary && data_size != 8 && data_size != 4 {
                    return Err(c.err(format!(
                        "binary data size {data_size} is not supported (need 4 or 8)"
                    )));
                }
                read_v41(&mut c, binary, le, data_size)
            } else {
                Err(c.err(format!(
                    "Gmsh format version {version} is not supported (v1, 2.x and 4.1 are); save the mesh as 4.1 or 2.2"
                )))
            }
        }
        other => Err(c.err(format!(
            "not a Gmsh file: expected `$MeshFormat` or `$NOD`, found `{}`",
            clip(other)
        ))),
    }
}

/// Moves past the `$End<name>` line (skipping a line break after binary data).
fn expect_end(c: &mut Cursor, name: &str, _binary: bool) -> Result<(), MeshError> {
    c.skip_ws();
    let l = c.text_line(&format!("`$End{name}`"))?;
    if l != format!("$End{name}") && !l.eq_ignore_ascii_case(&format!("$End{name}")) {
        return Err(c.err(format!("expected `$End{name}`, found `{}`", clip(l))));
    }
    Ok(())
}

/// Skips a section we do not use, to its `$End` line.
fn skip_section(c: &mut Cursor, name: &str, binary: bool) -> Result<(), MeshError> {
    let end = format!("$End{name}");
    if binary {
        // Binary payloads: search for the end marker.
        let rest_start = c.pos();
        let hay = c.take(c.remaining(), "section")?;
        let needle = end.as_bytes();
        match hay.windows(needle.len()).position(|w| w == needle) {
            Some(off) => {
                // Re-position after the marker line.
                let mut c2 = Cursor::new(&hay[off..], "gmsh");
                c2.skip_line();
                let consumed = off + c2.pos();
                *c = reposition(c, rest_start + consumed);
                Ok(())
            }
            None => Err(c.err(format!("section `${name}` has no `{end}`"))),
        }
    } else {
        loop {
            let l = c.text_line(&format!("`{end}`"))?;
            if l == end {
                return Ok(());
            }
        }
    }
}

/// A cursor over the same data at `pos` (used after a byte search).
fn reposition<'a>(c: &Cursor<'a>, pos: usize) -> Cursor<'a> {
    c.clone_at(pos)
}

fn read_v1(c: &mut Cursor) -> Result<Mesh, MeshError> {
    let mut acc = Acc::default();
    let n: u64 = c.parse("the node count")?;
    acc.positions.reserve(capped(n, c.remaining(), 8));
    for k in 0..n {
        let tag: u64 = c.parse(&format!("node {} of {n}", k + 1))?;
        let p = [c.f64("x")?, c.f64("y")?, c.f64("z")?];
        acc.node(c, tag, p)?;
    }
    let l = c.text_line("`$ENDNOD`")?;
    if l != "$ENDNOD" && l != "$ENDNOE" {
        return Err(c.err(format!("expected `$ENDNOD`, found `{}`", clip(l))));
    }
    let l = c.text_line("`$ELM`")?;
    if l != "$ELM" {
        return Err(c.err(format!("expected `$ELM`, found `{}`", clip(l))));
    }
    let m: u64 = c.parse("the element count")?;
    let mut nodes = Vec::new();
    for k in 0..m {
        let what = format!("element {} of {m}", k + 1);
        let _id: u64 = c.parse(&what)?;
        let ty: i64 = c.parse(&format!("the type of {what}"))?;
        let _phys: i64 = c.parse(&format!("the physical region of {what}"))?;
        let _elem: i64 = c.parse(&format!("the elementary region of {what}"))?;
        let nn: u64 = c.parse(&format!("the node count of {what}"))?;
        if nn > 1000 {
            return Err(c.err(format!("{what} has {nn} nodes")));
        }
        nodes.clear();
        for _ in 0..nn {
            nodes.push(c.parse::<u64>(&format!("a node of {what}"))?);
        }
        acc.element(c, ty, &nodes)?;
    }
    let l = c.text_line("`$ENDELM`")?;
    if l != "$ENDELM" {
        return Err(c.err(format!("expected `$ENDELM`, found `{}`", clip(l))));
    }
    acc.finish()
}

fn read_v2(c: &mut Cursor, binary: bool, le: bool) -> Result<Mesh, MeshError> {
    read_sections(c, binary, |c, name, acc| {
        Ok(match name {
            "Nodes" => {
                v2_nodes(c, acc, binary, le)?;
                true
            }
            "Elements" => {
                v2_elements(c, acc, binary, le)?;
                true
            }
            _ => false,
        })
    })
}

/// The `$Section`s of a format 2.2 or 4.1 file to its end: `section`
/// reads the ones it knows (returning `true`), the others are skipped.
/// A file without `$Nodes` is an error.
fn read_sections(
    c: &mut Cursor,
    binary: bool,
    mut section: impl FnMut(&mut Cursor, &str, &mut Acc) -> Result<bool, MeshError>,
) -> Result<Mesh, MeshError> {
    let mut acc = Acc::default();
    let mut seen_nodes = false;
    loop {
        c.skip_ws();
        if c.at_end() {
            break;
        }
        let head = c.text_line("a section")?;
        let Some(name) = head.strip_prefix('$') else {
            return Err(c.err(format!("expected a `$Section`, found `{}`", clip(head))));
        };
        let name = name.to_string();
        seen_nodes |= name == "Nodes";
        if !section(c, &name, &mut acc)? {
            skip_section(c, &name, binary && name != "PhysicalNames")?;
        }
    }
    if !seen_nodes {
        return Err(c.err("no `$Nodes` section"));
    }
    acc.finish()
}

/// Format 2.2's `$Nodes`: a count, then tagged coordinates.
fn v2_nodes(c: &mut Cursor, acc: &mut Acc, binary: bool, le: bool) -> Result<(), MeshError> {
    let n: u64 = c
        .text_line("the node count")?
        .parse()
        .map_err(|_| c.err("bad node count"))?;
    if binary {
        c.set_binary(true);
        let n = c.check_room(n, 28, "nodes")?;
        acc.positions.reserve(n);
        for _ in 0..n {
            let tag = c.i32(le, "a node tag")?;
            let p = [
                c.f64_bin(le, "x")?,
                c.f64_bin(le, "y")?,
                c.f64_bin(le, "z")?,
            ];
            acc.node(c, tag as u64, p)?;
        }
        c.set_binary(false);
    } else {
        acc.positions.reserve(capped(n, c.remaining(), 8));
        for k in 0..n {
            let tag: u64 = c.parse(&format!("node {} of {n}", k + 1))?;
            let p = [c.f64("x")?, c.f64("y")?, c.f64("z")?];
            acc.node(c, tag, p)?;
        }
    }
    expect_end(c, "Nodes", binary)?;
    Ok(())
}

/// Format 2.2's `$Elements`: a count, then blocks (binary) or lines (text)
/// of tagged elements.
fn v2_elements(c: &mut Cursor, acc: &mut Acc, binary: bool, le: bool) -> Result<(), MeshError> {
    let m: u64 = c
        .text_line("the element count")?
        .parse()
        .map_err(|_| c.err("bad element count"))?;
    let mut nodes = Vec::new();
    if binary {
        c.set_binary(true);
        let mut read = 0u64;
        while read < m {
            let ty = c.i32(le, "an element type")? as i64;
            let count = c.i32(le, "an element count")?;
            let ntags = c.i32(le, "a tag count")?;
            if count <= 0 || !(0..=1000).contains(&ntags) {
                return Err(c.err(format!("bad element block header ({ty}, {count}, {ntags})")));
            }
            let nn =
                nodes_per_type(ty).ok_or_else(|| c.err(format!("unknown element type {ty}")))?;
            let per = 4 * (1 + ntags as usize + nn);
            c.check_room(count as u64, per, "elements")?;
            for _ in 0..count {
                let _id = c.i32(le, "an element id")?;
                for _ in 0..ntags {
                    c.i32(le, "a tag")?;
                }
                nodes.clear();
                for _ in 0..nn {
                    nodes.push(c.i32(le, "a node")? as i64 as u64);
                }
                acc.element(c, ty, &nodes)?;
            }
            read += count as u64;
        }
        c.set_binary(false);
    } else {
        for k in 0..m {
            let l = c.text_line(&format!("element {} of {m}", k + 1))?;
            let mut toks = l.split_whitespace().map(|t| t.parse::<i64>());
            let mut next = |what: &str| -> Result<i64, MeshError> {
                match toks.next() {
                    Some(Ok(v)) => Ok(v),
                    _ => Err(c.err(format!("element line lacks {what}: `{}`", clip(l)))),
                }
            };
            let _id = next("an id")?;
            let ty = next("a type")?;
            let ntags = next("a tag count")?;
            if !(0..=1000).contains(&ntags) {
                return Err(c.err(format!("bad tag count {ntags}")));
            }
            for _ in 0..ntags {
                next("a tag")?;
            }
            nodes.clear();
            for t in toks.by_ref() {
                match t {
                    Ok(v) if v > 0 => nodes.push(v as u64),
                    _ => return Err(c.err(format!("bad node number in `{}`", clip(l)))),
                }
            }
            acc.element(c, ty, &nodes)?;
        }
    }
    expect_end(c, "Elements", binary)?;
    Ok(())
}

fn read_v41(c: &mut Cursor, binary: bool, le: bool, size_t: usize) -> Result<Mesh, MeshError> {
    let f = V41 { binary, le, size_t };
    read_sections(c, binary, |c, name, acc| {
        Ok(match name {
            "Entities" if binary => {
                f.entities(c)?;
                true
            }
            "Nodes" => {
                f.nodes(c, acc)?;
                true
            }
            "Elements" => {
                f.elements(c, acc)?;
                true
            }
            _ => false,
        })
    })
}

/// The encoding of a format 4.1 file: its sections' readers.
#[derive(Debug, Clone, Copy)]
struct V41 {
    binary: bool,
    /// Little-endian (binary files).
    le: bool,
    /// Bytes of a `size_t` (binary files).
    size_t: usize,
}

impl V41 {
    /// A count (`size_t`).
    fn size(&self, c: &mut Cursor) -> Result<u64, MeshError> {
        if self.binary {
            if self.size_t == 8 {
                c.u64(self.le, "a count")
            } else {
                Ok(c.i32(self.le, "a count")? as u32 as u64)
            }
        } else {
            c.parse::<u64>("a count")
        }
    }

    /// An `int`.
    fn int(&self, c: &mut Cursor) -> Result<i64, MeshError> {
        if self.binary {
            Ok(c.i32(self.le, "an integer")? as i64)
        } else {
            c.parse::<i64>("an integer")
        }
    }

    /// A coordinate (`double`).
    fn float(&self, c: &mut Cursor) -> Result<f64, MeshError> {
        if self.binary {
            c.f64_bin(self.le, "a coordinate")
        } else {
            c.f64("a coordinate")
        }
    }

    /// `$Entities` of a binary file, read past (a text one is skipped by
    /// lines).
    fn entities(&self, c: &mut Cursor) -> Result<(), MeshError> {
        c.set_binary(true);
        let counts = [self.size(c)?, self.size(c)?, self.size(c)?, self.size(c)?];
        for (dim, &n) in counts.iter().enumerate() {
            c.check_room(n, 4 + 8 * 3 + self.size_t, "entities")?;
            for _ in 0..n {
                self.int(c)?;
                let nf = if dim == 0 { 3 } else { 6 };
                for _ in 0..nf {
                    self.float(c)?;
                }
                let np = self.size(c)?;
                c.check_room(np, 4, "physical tags")?;
                for _ in 0..np {
                    self.int(c)?;
                }
                if dim > 0 {
                    let nb = self.size(c)?;
                    c.check_room(nb, 4, "bounding entities")?;
                    for _ in 0..nb {
                        self.int(c)?;
                    }
                }
            }
        }
        c.set_binary(false);
        expect_end(c, "Entities", self.binary)?;
        Ok(())
    }

    /// `$Nodes`: blocks of tags, then coordinates (m, before units).
    fn nodes(&self, c: &mut Cursor, acc: &mut Acc) -> Result<(), MeshError> {
        c.set_binary(self.binary);
        let blocks = self.size(c)?;
        let total = self.size(c)?;
        let _min = self.size(c)?;
        let _max = self.size(c)?;
        acc.positions.reserve(capped(
            total,
            c.remaining(),
            if self.binary { 32 } else { 8 },
        ));
        let mut tags: Vec<u64> = Vec::new();
        for _ in 0..blocks {
            let dim = self.int(c)?;
            let _ent = self.int(c)?;
            let parametric = self.int(c)?;
            let n = self.size(c)?;
            if !(0..=3).contains(&dim) {
                return Err(c.err(format!("bad entity dimension {dim}")));
            }
            let extra = if parametric != 0 { dim as usize } else { 0 };
            if self.binary {
                c.check_room(n, self.size_t + 8 * (3 + extra), "nodes")?;
            }
            tags.clear();
            tags.reserve(capped(n, c.remaining(), 2));
            for _ in 0..n {
                tags.push(self.size(c)?);
            }
            for &tag in &tags {
                let p = [self.float(c)?, self.float(c)?, self.float(c)?];
                for _ in 0..extra {
                    self.float(c)?;
                }
                acc.node(c, tag, p)?;
            }
        }
        c.set_binary(false);
        expect_end(c, "Nodes", self.binary)?;
        Ok(())
    }

    /// `$Elements`: blocks of one element type each.
    fn elements(&self, c: &mut Cursor, acc: &mut Acc) -> Result<(), MeshError> {
        c.set_binary(self.binary);
        let blocks = self.size(c)?;
        let _total = self.size(c)?;
        let _min = self.size(c)?;
        let _max = self.size(c)?;
        let mut nodes = Vec::new();
        for _ in 0..blocks {
            let _dim = self.int(c)?;
            let _ent = self.int(c)?;
            let ty = self.int(c)?;
            let n = self.size(c)?;
            let nn = nodes_per_type(ty);
            if self.binary {
                let nn = nn.ok_or_else(|| c.err(format!("unknown element type {ty}")))?;
                c.check_room(n, self.size_t * (1 + nn), "elements")?;
                for _ in 0..n {
                    let _tag = self.size(c)?;
                    nodes.clear();
                    for _ in 0..nn {
                        nodes.push(self.size(c)?);
                    }
                    acc.element(c, ty, &nodes)?;
                }
            } else {
                for k in 0..n {
                    let l = c.text_line(&format!("element {} of block", k + 1))?;
                    let mut toks = l.split_whitespace();
                    let _tag = toks.next();
                    nodes.clear();
                    for t in toks {
                        nodes.push(
                            t.parse::<u64>()
                                .map_err(|_| c.err(format!("bad node number in `{}`", clip(l))))?,
                        );
                    }
                    acc.element(c, ty, &nodes)?;
                }
            }
        }
        c.set_binary(false);
        expect_end(c, "Elements", self.binary)?;
        Ok(())
    }
}
