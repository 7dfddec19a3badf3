//! In-memory meshes: tetrahedral volumes and triangle surfaces, in metres
//! once read (file units are scaled by [`crate::Units`]).

use std::collections::HashMap;

use crate::MeshError;

/// A triangle surface: vertex positions and triangles (0-based indices).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct TriMesh {
    /// Vertex positions (m once scaled).
    pub positions: Vec<[f64; 3]>,
    /// Triangles as vertex indices; counter-clockwise seen from outside for
    /// a consistently oriented closed surface.
    pub triangles: Vec<[u32; 3]>,
}

/// A tetrahedral volume mesh: vertex positions and linear tetrahedra.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct TetMesh {
    /// Vertex positions (m once scaled).
    pub positions: Vec<[f64; 3]>,
    /// Tetrahedra as vertex indices (either orientation).
    pub tets: Vec<[u32; 4]>,
}

/// What a mesh file held: a volume or a surface.
#[derive(Debug, Clone, PartialEq)]
pub enum Mesh {
    /// Tetrahedra (voxelized by the tet rule).
    Tet(TetMesh),
    /// A closed triangle surface (voxelized by overlap and flood fill).
    Surface(TriMesh),
}

/// An axis-aligned bounding box (m).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Aabb {
    /// Lower corner.
    pub min: [f64; 3],
    /// Upper corner.
    pub max: [f64; 3],
}

impl Aabb {
    /// The box of a point set; `None` when empty.
    pub fn of(points: &[[f64; 3]]) -> Option<Aabb> {
        let first = *points.first()?;
        let mut b = Aabb {
            min: first,
            max: first,
        };
        for p in points {
            for a in 0..3 {
                b.min[a] = b.min[a].min(p[a]);
                b.max[a] = b.max[a].max(p[a]);
            }
        }
        Some(b)
    }
    /// Edge lengths.
    pub fn extent(&self) -> [f64; 3] {
        [
            self.max[0] - self.min[0],
            self.max[1] - self.min[1],
            self.max[2] - self.min[2],
        ]
    }
    /// Length of the longest edge.
    pub fn longest_side(&self) -> f64 {
        let e = self.extent();
        e[0].max(e[1]).max(e[2])
    }
    /// Length of the diagonal.
    pub fn diagonal(&self) -> f64 {
        let e = self.extent();
        (e[0] * e[0] + e[1] * e[1] + e[2] * e[2]).sqrt()
    }
}

pub(crate) fn sub(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}
pub(crate) fn cross(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}
pub(crate) fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

fn check_positions(positions: &[[f64; 3]]) -> Result<(), MeshError> {
    if let Some(index) = positions
        .iter()
        .position(|p| !p.iter().all(|x| x.is_finite()))
    {
        return Err(MeshError::NonFinite { index });
    }
    Ok(())
}

/// One mesh's check: finite coordinates, at least one element, every
/// element's vertices in range; `names` is the element's name, singular
/// and plural, for the errors.
fn validate_elements<const N: usize>(
    positions: &[[f64; 3]],
    elements: &[[u32; N]],
    names: (&'static str, &'static str),
) -> Result<(), MeshError> {
    check_positions(positions)?;
    if elements.is_empty() {
        return Err(MeshError::NoElements(names.1));
    }
    let n = positions.len();
    for (index, t) in elements.iter().enumerate() {
        if let Some(&v) = t.iter().find(|&&v| v as usize >= n) {
            return Err(MeshError::IndexOutOfRange {
                element: names.0,
                index,
                vertex: v as i64,
                count: n,
            });
        }
    }
    Ok(())
}

/// The bounding box of the vertices that `elements` use (`None` if none).
fn used_bbox<const N: usize>(positions: &[[f64; 3]], elements: &[[u32; N]]) -> Option<Aabb> {
    let mut used = vec![false; positions.len()];
    for t in elements {
        for &v in t {
            if let Some(u) = used.get_mut(v as usize) {
                *u = true;
            }
        }
    }
    let pts: Vec<[f64; 3]> = positions
        .iter()
        .zip(&used)
        .filter(|(_, u)| **u)
        .map(|(p, _)| *p)
        .collect();
    Aabb::of(&pts)
}

fn scale_positions(positions: &mut [[f64; 3]], s: f64) {
    if s != 1.0 {
        for p in positions {
            for x in p.iter_mut() {
                *x *= s;
            }
        }
    }
}

impl TriMesh {
    /// Checks finite coordinates, indices in range, at least one triangle.
    pub fn validate(&self) -> Result<(), MeshError> {
        validate_elements(&self.positions, &self.triangles, ("triangle", "triangles"))
    }

    /// Multiplies every coordinate by `s` (e.g. [`crate::Units::scale_to_m`]).
    pub fn scale(&mut self, s: f64) {
        scale_positions(&mut self.positions, s);
    }

    /// Bounding box of the vertices that triangles use (`None` if none).
    pub fn bbox(&self) -> Option<Aabb> {
        used_bbox(&self.positions, &self.triangles)
    }

    /// Checks that the surface is closed: every edge is shared by an even
    /// number of (non-degenerate) triangles. Inside/outside is then
    /// well defined by ray parity.
    pub fn check_closed(&self) -> Result<(), MeshError> {
        let mut edges: HashMap<(u32, u32), u32> = HashMap::with_capacity(self.triangles.len() * 2);
        for t in &self.triangles {
            if t[0] == t[1] || t[1] == t[2] || t[0] == t[2] {
                continue;
            }
            for e in 0..3 {
                let (a, b) = (t[e], t[(e + 1) % 3]);
                *edges.entry((a.min(b), a.max(b))).or_insert(0) += 1;
            }
        }
        let mut odd: Vec<(u32, u32)> = edges
            .iter()
            .filter(|(_, c)| **c % 2 == 1)
            .map(|(e, _)| *e)
            .collect();
        if odd.is_empty() {
            return Ok(());
        }
        odd.sort_unstable();
        Err(MeshError::OpenSurface {
            boundary_edges: odd.len(),
            a: odd[0].0,
            b: odd[0].1,
        })
    }

    /// The surface's area (units squared).
    pub fn area(&self) -> f64 {
        self.triangles
            .iter()
            .map(|t| {
                let [a, b, c] = t.map(|i| self.positions[i as usize]);
                let n = cross(
                    [b[0] - a[0], b[1] - a[1], b[2] - a[2]],
                    [c[0] - a[0], c[1] - a[1], c[2] - a[2]],
                );
                0.5 * dot(n, n).sqrt()
            })
            .sum()
    }

    /// Signed enclosed volume by the divergence theorem (positive for an
    /// outward-oriented closed surface), in the mesh's units cubed.
    pub fn signed_volume(&self) -> f64 {
        let mut v = 0.0;
        for t in &self.triangles {
            let a = self.positions[t[0] as usize];
            let b = self.positions[t[1] as usize];
            let c = self.positions[t[2] as usize];
            v += dot(a, cross(b, c));
        }
        v / 6.0
    }

    /// Enclosed volume of a closed surface (units cubed). Triangles whose
    /// orientation disagrees with their neighbours' are turned around first
    /// (per connected piece), so an inconsistently oriented file still gives
    /// its true volume; each piece counts positive.
    pub fn enclosed_volume(&self) -> f64 {
        let oriented = self.consistently_oriented();
        let mut comp_vol: HashMap<u32, f64> = HashMap::new();
        for (t, comp) in oriented.triangles.iter().zip(component_of(&oriented)) {
            let a = oriented.positions[t[0] as usize];
            let b = oriented.positions[t[1] as usize];
            let c = oriented.positions[t[2] as usize];
            *comp_vol.entry(comp).or_insert(0.0) += dot(a, cross(b, c)) / 6.0;
        }
        comp_vol.values().map(|v| v.abs()).sum()
    }

    /// A copy whose triangles are turned so that neighbours across each
    /// two-triangle edge traverse it in opposite directions (breadth-first
    /// over each connected piece). Already consistent meshes come back as is.
    pub fn consistently_oriented(&self) -> TriMesh {
        let n = self.triangles.len();
        // Directed edge -> triangles.
        let mut by_edge: HashMap<(u32, u32), Vec<u32>> = HashMap::with_capacity(n * 2);
        for (ti, t) in self.triangles.iter().enumerate() {
            for e in 0..3 {
                let (a, b) = (t[e], t[(e + 1) % 3]);
                by_edge
                    .entry((a.min(b), a.max(b)))
                    .or_default()
                    .push(ti as u32);
            }
        }
        let mut tris = self.triangles.clone();
        let mut done = vec![false; n];
        let mut stack = Vec::new();
        for seed in 0..n {
            if done[seed] {
                continue;
            }
            done[seed] = true;
            stack.push(seed as u32);
            while let Some(ti) = stack.pop() {
                let t = tris[ti as usize];
                for e in 0..3 {
                    let (a, b) = (t[e], t[(e + 1) % 3]);
                    let key = (a.min(b), a.max(b));
                    let nbrs = &by_edge[&key];
                    if nbrs.len() != 2 {
                        continue;
                    }
                    for &o in nbrs {
                        if o == ti || done[o as usize] {
                            continue;
                        }
                        let ot = tris[o as usize];
                        // Consistent when `o` traverses (b, a).
                        let same_dir = (0..3).any(|f| ot[f] == a && ot[(f + 1) % 3] == b);
                        if same_dir {
                            tris[o as usize] = [ot[0], ot[2], ot[1]];
                        }
                        done[o as usize] = true;
                        stack.push(o);
                    }
                }
            }
        }
        TriMesh {
            positions: self.positions.clone(),
            triangles: tris,
        }
    }

    /// A copy without the vertices that no triangle uses (the others keep
    /// their order).
    pub fn compacted(&self) -> TriMesh {
        let mut map = vec![u32::MAX; self.positions.len()];
        for t in &self.triangles {
            for &v in t {
                if let Some(m) = map.get_mut(v as usize) {
                    *m = 0;
                }
            }
        }
        let mut positions = Vec::new();
        for (i, m) in map.iter_mut().enumerate() {
            if *m == 0 {
                *m = positions.len() as u32;
                positions.push(self.positions[i]);
            }
        }
        let triangles = self
            .triangles
            .iter()
            .map(|t| t.map(|v| map.get(v as usize).copied().unwrap_or(u32::MAX)))
            .collect();
        TriMesh {
            positions,
            triangles,
        }
    }

    /// Area-weighted vertex normals (unit length; zero for unused vertices).
    pub fn vertex_normals(&self) -> Vec<[f32; 3]> {
        let pos: Vec<[f32; 3]> = self
            .positions
            .iter()
            .map(|p| [p[0] as f32, p[1] as f32, p[2] as f32])
            .collect();
        let mut out = Vec::new();
        crate::embed::vertex_normals_into(&pos, &self.triangles, &mut out);
        out
    }
}

/// Connected piece (by shared vertices) of each triangle.
fn component_of(m: &TriMesh) -> Vec<u32> {
    let mut parent: Vec<u32> = (0..m.positions.len() as u32).collect();
    fn find(p: &mut [u32], mut x: u32) -> u32 {
        while p[x as usize] != x {
            p[x as usize] = p[p[x as usize] as usize];
            x = p[x as usize];
        }
        x
    }
    for t in &m.triangles {
        let r0 = find(&mut parent, t[0]);
        for &v in &t[1..] {
            let r = find(&mut parent, v);
            if r != r0 {
                parent[r as usize] = r0;
            }
        }
    }
    m.triangles
        .iter()
        .map(|t| find(&mut parent, t[0]))
        .collect()
}

/// Signed volume of a tetrahedron (positive when `d` lies on the side of
/// `(a, b, c)` that their counter-clockwise order points to).
pub fn tet_signed_volume(a: [f64; 3], b: [f64; 3], c: [f64; 3], d: [f64; 3]) -> f64 {
    dot(sub(b, a), cross(sub(c, a), sub(d, a))) / 6.0
}

impl TetMesh {
    /// Checks finite coordinates, indices in range, at least one tet.
    pub fn validate(&self) -> Result<(), MeshError> {
        validate_elements(&self.positions, &self.tets, ("tetrahedron", "tetrahedra"))
    }

    /// Multiplies every coordinate by `s`.
    pub fn scale(&mut self, s: f64) {
        scale_positions(&mut self.positions, s);
    }

    /// Total volume: the sum of the tets' absolute volumes (units cubed).
    pub fn volume(&self) -> f64 {
        self.tets
            .iter()
            .map(|t| {
                let p = t.map(|v| self.positions[v as usize]);
                tet_signed_volume(p[0], p[1], p[2], p[3]).abs()
            })
            .sum()
    }

    /// Bounding box of the vertices that tets use.
    pub fn bbox(&self) -> Option<Aabb> {
        used_bbox(&self.positions, &self.tets)
    }

    /// The boundary surface: the triangle faces that belong to exactly one
    /// tet, turned to face away from their tet, over only the vertices they
    /// use.
    pub fn boundary_surface(&self) -> TriMesh {
        let mut count: HashMap<[u32; 3], (u32, [u32; 3])> =
            HashMap::with_capacity(self.tets.len() * 2);
        for t in &self.tets {
            for skip in 0..4 {
                let mut f = [0u32; 3];
                let mut k = 0;
                for (i, &v) in t.iter().enumerate() {
                    if i != skip {
                        f[k] = v;
                        k += 1;
                    }
                }
                // Outward: the opposite vertex lies behind the face.
                let p = f.map(|v| self.positions[v as usize]);
                let q = self.positions[t[skip] as usize];
                let oriented = if tet_signed_volume(p[0], p[1], p[2], q) > 0.0 {
                    [f[0], f[2], f[1]]
                } else {
                    f
                };
                let mut key = f;
                key.sort_unstable();
                count.entry(key).or_insert((0, oriented)).0 += 1;
            }
        }
        let mut triangles: Vec<[u32; 3]> = count
            .into_values()
            .filter(|(c, _)| *c == 1)
            .map(|(_, f)| f)
            .collect();
        triangles.sort_unstable();
        TriMesh {
            positions: self.positions.clone(),
            triangles,
        }
        .compacted()
    }
}

impl Mesh {
    /// Checks the mesh (see [`TriMesh::validate`], [`TetMesh::validate`]).
    pub fn validate(&self) -> Result<(), MeshError> {
        match self {
            Mesh::Tet(m) => m.validate(),
            Mesh::Surface(m) => m.validate(),
        }
    }
    /// Multiplies every coordinate by `s`.
    pub fn scale(&mut self, s: f64) {
        match self {
            Mesh::Tet(m) => m.scale(s),
            Mesh::Surface(m) => m.scale(s),
        }
    }
    /// Bounding box of the used vertices.
    pub fn bbox(&self) -> Option<Aabb> {
        match self {
            Mesh::Tet(m) => m.bbox(),
            Mesh::Surface(m) => m.bbox(),
        }
    }
    /// The mesh's volume: tet volume, or the volume a closed surface encloses.
    pub fn volume(&self) -> f64 {
        match self {
            Mesh::Tet(m) => m.volume(),
            Mesh::Surface(m) => m.enclosed_volume(),
        }
    }
    /// The surface: the triangles, or the boundary of the tets.
    pub fn surface(&self) -> TriMesh {
        match self {
            Mesh::Tet(m) => m.boundary_surface(),
            Mesh::Surface(m) => m.clone(),
        }
    }
    /// `"tetrahedral"` or `"surface"`.
    pub fn kind(&self) -> &'static str {
        match self {
            Mesh::Tet(_) => "tetrahedral",
            Mesh::Surface(_) => "surface",
        }
    }
}

/// The volume of a mesh (units cubed): see [`Mesh::volume`].
pub fn mesh_volume(mesh: &Mesh) -> f64 {
    mesh.volume()
}
