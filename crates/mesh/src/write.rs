//! Mesh writers: STL (ASCII, binary), legacy VTK (ASCII, binary) and Gmsh
//! (2.2 and 4.1, ASCII and binary). They convert between the formats the
//! readers accept, and let tests make binary files from ASCII ones.

use crate::{Mesh, TriMesh};

/// STL bytes of a surface; binary or ASCII.
pub fn stl_bytes(m: &TriMesh, binary: bool) -> Vec<u8> {
    let normal = |t: &[u32; 3]| -> [f64; 3] {
        let p = t.map(|v| m.positions[v as usize]);
        let n = crate::geom::cross(crate::geom::sub(p[1], p[0]), crate::geom::sub(p[2], p[0]));
        let l = crate::geom::dot(n, n).sqrt();
        if l > 0.0 { n.map(|x| x / l) } else { [0.0; 3] }
    };
    if binary {
        let mut out = Vec::with_capacity(84 + 50 * m.triangles.len());
        let mut header = [b' '; 80];
        header[..16].copy_from_slice(b"hapticell binary");
        out.extend_from_slice(&header);
        out.extend_from_slice(&(m.triangles.len() as u32).to_le_bytes());
        for t in &m.triangles {
            for x in normal(t) {
                out.extend_from_slice(&(x as f32).to_le_bytes());
            }
            for &v in t {
                for x in m.positions[v as usize] {
                    out.extend_from_slice(&(x as f32).to_le_bytes());
                }
            }
            out.extend_from_slice(&[0, 0]);
        }
        out
    } else {
        let mut s = String::from("solid hapticell\n");
        for t in &m.triangles {
            let n = normal(t);
            s += &format!(
                "  facet normal {:e} {:e} {:e}\n    outer loop\n",
                n[0], n[1], n[2]
            );
            for &v in t {
                let p = m.positions[v as usize];
                s += &format!("      vertex {:e} {:e} {:e}\n", p[0], p[1], p[2]);
            }
            s += "    endloop\n  endfacet\n";
        }
        s += "endsolid hapticell\n";
        s.into_bytes()
    }
}

/// Legacy VTK bytes: `UNSTRUCTURED_GRID` of tets or `POLYDATA` triangles;
/// binary (big-endian doubles and int32) or ASCII.
pub fn vtk_bytes(m: &Mesh, binary: bool) -> Vec<u8> {
    let (positions, cells, polydata): (&[[f64; 3]], Vec<Vec<u32>>, bool) = match m {
        Mesh::Tet(t) => (
            &t.positions,
            t.tets.iter().map(|c| c.to_vec()).collect(),
            false,
        ),
        Mesh::Surface(s) => (
            &s.positions,
            s.triangles.iter().map(|c| c.to_vec()).collect(),
            true,
        ),
    };
    let mut out = Vec::new();
    out.extend_from_slice(b"# vtk DataFile Version 3.0\nwritten by hapticell\n");
    out.extend_from_slice(if binary { b"BINARY\n" } else { b"ASCII\n" });
    out.extend_from_slice(if polydata {
        b"DATASET POLYDATA\n"
    } else {
        b"DATASET UNSTRUCTURED_GRID\n"
    });
    out.extend_from_slice(format!("POINTS {} double\n", positions.len()).as_bytes());
    for p in positions {
        if binary {
            for x in p {
                out.extend_from_slice(&x.to_be_bytes());
            }
        } else {
            out.extend_from_slice(format!("{:e} {:e} {:e}\n", p[0], p[1], p[2]).as_bytes());
        }
    }
    if binary {
        out.push(b'\n');
    }
    let size: usize = cells.iter().map(|c| c.len() + 1).sum();
    let kw = if polydata { "POLYGONS" } else { "CELLS" };
    out.extend_from_slice(format!("{kw} {} {size}\n", cells.len()).as_bytes());
    for c in &cells {
        if binary {
            out.extend_from_slice(&(c.len() as i32).to_be_bytes());
            for &v in c {
                out.extend_from_slice(&(v as i32).to_be_bytes());
            }
        } else {
            let s: Vec<String> = c.iter().map(|v| v.to_string()).collect();
            out.extend_from_slice(format!("{} {}\n", c.len(), s.join(" ")).as_bytes());
        }
    }
    if binary {
        out.push(b'\n');
    }
    if !polydata {
        out.extend_from_slice(format!("CELL_TYPES {}\n", cells.len()).as_bytes());
        for _ in &cells {
            if binary {
                out.extend_from_slice(&10i32.to_be_bytes());
            } else {
                out.extend_from_slice(b"10\n");
            }
        }
        if binary {
            out.push(b'\n');
        }
    }
    out
}

/// Gmsh version to write.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MshVersion {
    /// Format 2.2.
    V22,
    /// Format 4.1.
    V41,
}

/// Gmsh bytes of a mesh (tets as type 4, triangles as type 2; node tags are
/// 1-based indices; one entity).
pub fn msh_bytes(m: &Mesh, version: MshVersion, binary: bool) -> Vec<u8> {
    let (positions, elems, ty, dim): (&[[f64; 3]], Vec<Vec<u32>>, i32, i32) = match m {
        Mesh::Tet(t) => (
            &t.positions,
            t.tets.iter().map(|c| c.to_vec()).collect(),
            4,
            3,
        ),
        Mesh::Surface(s) => (
            &s.positions,
            s.triangles.iter().map(|c| c.to_vec()).collect(),
            2,
            2,
        ),
    };
    let mut o = Vec::new();
    let vs = match version {
        MshVersion::V22 => "2.2",
        MshVersion::V41 => "4.1",
    };
    o.extend_from_slice(format!("$MeshFormat\n{vs} {} 8\n", binary as u8).as_bytes());
    if binary {
        o.extend_from_slice(&1i32.to_le_bytes());
        o.push(b'\n');
    }
    o.extend_from_slice(b"$EndMeshFormat\n");
    match version {
        MshVersion::V22 => msh_v22_body(&mut o, positions, &elems, ty, binary),
        MshVersion::V41 => msh_v41_body(&mut o, positions, &elems, ty, dim, binary),
    }
    o
}

/// Format 2.2's `$Nodes` and `$Elements` (element type `ty`, one-based
/// numbers).
fn msh_v22_body(
    o: &mut Vec<u8>,
    positions: &[[f64; 3]],
    elems: &[Vec<u32>],
    ty: i32,
    binary: bool,
) {
    let (np, ne) = (positions.len(), elems.len());
    o.extend_from_slice(format!("$Nodes\n{np}\n").as_bytes());
    for (i, p) in positions.iter().enumerate() {
        if binary {
            o.extend_from_slice(&(i as i32 + 1).to_le_bytes());
            for x in p {
                o.extend_from_slice(&x.to_le_bytes());
            }
        } else {
            o.extend_from_slice(format!("{} {:e} {:e} {:e}\n", i + 1, p[0], p[1], p[2]).as_bytes());
        }
    }
    if binary {
        o.push(b'\n');
    }
    o.extend_from_slice(format!("$EndNodes\n$Elements\n{ne}\n").as_bytes());
    if binary {
        for x in [ty, ne as i32, 2] {
            o.extend_from_slice(&x.to_le_bytes());
        }
    }
    for (i, e) in elems.iter().enumerate() {
        if binary {
            for x in [i as i32 + 1, 1, 1] {
                o.extend_from_slice(&x.to_le_bytes());
            }
            for &v in e {
                o.extend_from_slice(&(v as i32 + 1).to_le_bytes());
            }
        } else {
            let s: Vec<String> = e.iter().map(|v| (v + 1).to_string()).collect();
            o.extend_from_slice(format!("{} {ty} 2 1 1 {}\n", i + 1, s.join(" ")).as_bytes());
        }
    }
    if binary {
        o.push(b'\n');
    }
    o.extend_from_slice(b"$EndElements\n");
}

/// Format 4.1's `$Entities` (one entity of dimension `dim`), `$Nodes` and
/// `$Elements` (one block each).
fn msh_v41_body(
    o: &mut Vec<u8>,
    positions: &[[f64; 3]],
    elems: &[Vec<u32>],
    ty: i32,
    dim: i32,
    binary: bool,
) {
    let (np, ne) = (positions.len(), elems.len());
    let size = |o: &mut Vec<u8>, x: u64| o.extend_from_slice(&x.to_le_bytes());
    let int = |o: &mut Vec<u8>, x: i32| o.extend_from_slice(&x.to_le_bytes());
    // $Entities: one entity of dimension `dim`, no bounding entities.
    o.extend_from_slice(b"$Entities\n");
    let counts: [u64; 4] = std::array::from_fn(|d| (d as i32 == dim) as u64);
    if binary {
        for c in counts {
            size(o, c);
        }
        int(o, 1);
        for _ in 0..6 {
            o.extend_from_slice(&0f64.to_le_bytes());
        }
        size(o, 0);
        size(o, 0);
        o.push(b'\n');
    } else {
        o.extend_from_slice(
            format!(
                "{} {} {} {}\n1 0 0 0 0 0 0 0 0\n",
                counts[0], counts[1], counts[2], counts[3]
            )
            .as_bytes(),
        );
    }
    o.extend_from_slice(b"$EndEntities\n$Nodes\n");
    if binary {
        for x in [1, np as u64, 1, np as u64] {
            size(o, x);
        }
        for x in [dim, 1, 0] {
            int(o, x);
        }
        size(o, np as u64);
        for i in 0..np {
            size(o, i as u64 + 1);
        }
        for p in positions {
            for x in p {
                o.extend_from_slice(&x.to_le_bytes());
            }
        }
        o.push(b'\n');
    } else {
        o.extend_from_slice(format!("1 {np} 1 {np}\n{dim} 1 0 {np}\n").as_bytes());
        for i in 0..np {
            o.extend_from_slice(format!("{}\n", i + 1).as_bytes());
        }
        for p in positions {
            o.extend_from_slice(format!("{:e} {:e} {:e}\n", p[0], p[1], p[2]).as_bytes());
        }
    }
    o.extend_from_slice(b"$EndNodes\n$Elements\n");
    if binary {
        for x in [1, ne as u64, 1, ne as u64] {
            size(o, x);
        }
        for x in [dim, 1, ty] {
            int(o, x);
        }
        size(o, ne as u64);
        for (i, e) in elems.iter().enumerate() {
            size(o, i as u64 + 1);
            for &v in e {
                size(o, v as u64 + 1);
            }
        }
        o.push(b'\n');
    } else {
        o.extend_from_slice(format!("1 {ne} 1 {ne}\n{dim} 1 {ty} {ne}\n").as_bytes());
        for (i, e) in elems.iter().enumerate() {
            let s: Vec<String> = e.iter().map(|v| (v + 1).to_string()).collect();
            o.extend_from_slice(format!("{} {}\n", i + 1, s.join(" ")).as_bytes());
        }
    }
    o.extend_from_slice(b"$EndElements\n");
}
