//! The graphical surface embedded in the cubic model (paper section 5.3):
//! every vertex of a surface mesh is tied to one active cube with trilinear
//! weights of that cube's eight corner nodes, so the drawn surface follows
//! the CNN's displacement field.
//!
//! A vertex inside an active cube uses that cube. A vertex in an inactive
//! cube (just outside the kept cubes, as surface vertices often are) uses
//! the nearest active cube, and its local coordinates lie a little outside
//! `[0, 1]`: trilinear extrapolation, which still reproduces any linear
//! displacement field exactly. The deformed position of a vertex is its rest
//! position plus the weighted displacements of the cube's nodes.

use crate::voxel::VoxelModel;
use crate::{MeshError, TriMesh};

/// A surface tied to the cubes of a [`VoxelModel`].
#[derive(Debug, Clone, PartialEq)]
pub struct SurfaceEmbedding {
    rest: Vec<[f64; 3]>,
    triangles: Vec<[u32; 3]>,
    cube: Vec<[u32; 3]>,
    local: Vec<[f64; 3]>,
    weights: Vec<[f64; 8]>,
}

fn weights_of(t: [f64; 3]) -> [f64; 8] {
    let mut w = [0.0; 8];
    for (c, wc) in w.iter_mut().enumerate() {
        let fx = if c & 1 == 1 { t[0] } else { 1.0 - t[0] };
        let fy = if c & 2 == 2 { t[1] } else { 1.0 - t[1] };
        let fz = if c & 4 == 4 { t[2] } else { 1.0 - t[2] };
        *wc = fx * fy * fz;
    }
    w
}

impl SurfaceEmbedding {
    /// Embeds `surface` (m) in `model`. A vertex farther than `max_distance_m`
    /// (default: 3 cube edges) from every active cube is an error: the
    /// surface is then in other units or another place than the model.
    pub fn new(
        model: &VoxelModel,
        surface: &TriMesh,
        max_distance_m: Option<f64>,
    ) -> Result<Self, MeshError> {
        surface.validate()?;
        let h = model.spacing_m;
        let limit = max_distance_m.unwrap_or(3.0 * h);
        let n = surface.positions.len();
        let mut cube = Vec::with_capacity(n);
        let mut local = Vec::with_capacity(n);
        for (index, &p) in surface.positions.iter().enumerate() {
            let too_far = MeshError::EmbedTooFar {
                index,
                limit_m: limit,
            };
            let (c, d) = nearest_active_cube(model, p, limit).ok_or(too_far)?;
            if d > limit {
                return Err(MeshError::EmbedTooFar {
                    index,
                    limit_m: limit,
                });
            }
            let mut t = [0.0; 3];
            for a in 0..3 {
                t[a] = (p[a] - model.origin_m[a]) / h - c[a] as f64;
            }
            cube.push([c[0] as u32, c[1] as u32, c[2] as u32]);
            local.push(t);
        }
        Ok(Self::from_parts(
            surface.positions.clone(),
            surface.triangles.clone(),
            cube,
            local,
        ))
    }

    /// From stored parts (used by the model file; no checks beyond lengths,
    /// which the loader makes).
    pub(crate) fn from_parts(
        rest: Vec<[f64; 3]>,
        triangles: Vec<[u32; 3]>,
        cube: Vec<[u32; 3]>,
        local: Vec<[f64; 3]>,
    ) -> Self {
        let weights = local.iter().map(|&t| weights_of(t)).collect();
        Self {
            rest,
            triangles,
            cube,
            local,
            weights,
        }
    }

    /// Number of surface vertices.
    pub fn vertex_count(&self) -> usize {
        self.rest.len()
    }
    /// The surface's triangles.
    pub fn triangles(&self) -> &[[u32; 3]] {
        &self.triangles
    }
    /// The undeformed vertex positions (m).
    pub fn rest_positions(&self) -> &[[f64; 3]] {
        &self.rest
    }
    /// The cube `(i, j, k)` each vertex is tied to.
    pub fn cubes(&self) -> &[[u32; 3]] {
        &self.cube
    }
    /// Each vertex's coordinates in its cube's frame (0..1 inside the cube).
    pub fn local_coords(&self) -> &[[f64; 3]] {
        &self.local
    }
    /// Trilinear weights of vertex `v`'s cube corners; corner `c` is node
    /// `cube + (c & 1, (c >> 1) & 1, c >> 2)`. They sum to 1.
    pub fn weights(&self, v: usize) -> [f64; 8] {
        self.weights[v]
    }
    /// The lattice nodes `(i, j, k)` of vertex `v`'s eight weights.
    pub fn corner_nodes(&self, v: usize) -> [[usize; 3]; 8] {
        let c = self.cube[v];
        std::array::from_fn(|d| {
            [
                c[0] as usize + (d & 1),
                c[1] as usize + ((d >> 1) & 1),
                c[2] as usize + (d >> 2),
            ]
        })
    }

    /// Deformed vertex positions (m) for a nodal displacement field given as
    /// a function of the lattice node `(i, j, k)` (m). Writes into `out`
    /// (resized, so a reused buffer does not allocate after the first frame).
    pub fn deform(&self, displacement: impl Fn([usize; 3]) -> [f64; 3], out: &mut Vec<[f32; 3]>) {
        out.resize(self.rest.len(), [0.0; 3]);
        for (v, o) in out.iter_mut().enumerate() {
            let w = &self.weights[v];
            let nodes = self.corner_nodes(v);
            let mut p = self.rest[v];
            for d in 0..8 {
                let u = displacement(nodes[d]);
                for a in 0..3 {
                    p[a] += w[d] * u[a];
                }
            }
            *o = [p[0] as f32, p[1] as f32, p[2] as f32];
        }
    }

    /// [`SurfaceEmbedding::deform`] for a displacement array indexed by the
    /// linear lattice node index `i + nx (j + ny k)` of a grid of
    /// `cubes` cubes (`nx = cubes[0] + 1`, ...), as the engine stores it.
    pub fn deform_lattice(&self, cubes: [usize; 3], u: &[[f64; 3]], out: &mut Vec<[f32; 3]>) {
        let (nx, ny) = (cubes[0] + 1, cubes[1] + 1);
        self.deform(
            |[i, j, k]| u.get(i + nx * (j + ny * k)).copied().unwrap_or([0.0; 3]),
            out,
        );
    }

    /// The position reproduced by the weights from the cube's node positions
    /// (m): equals the rest position up to rounding. A check of the weights.
    pub fn reconstruct_rest(&self, model_origin_m: [f64; 3], spacing_m: f64, v: usize) -> [f64; 3] {
        let w = self.weights[v];
        let mut p = [0.0; 3];
        for (d, n) in self.corner_nodes(v).iter().enumerate() {
            for a in 0..3 {
                p[a] += w[d] * (model_origin_m[a] + spacing_m * n[a] as f64);
            }
        }
        p
    }

    /// Area-weighted unit vertex normals of `positions` (e.g. from
    /// [`SurfaceEmbedding::deform`]) over this surface's triangles.
    pub fn normals(&self, positions: &[[f32; 3]], out: &mut Vec<[f32; 3]>) {
        vertex_normals_into(positions, &self.triangles, out);
    }
}

/// Area-weighted unit vertex normals; `out` is resized to `positions.len()`.
/// A vertex no triangle uses gets a zero normal.
pub fn vertex_normals_into(
    positions: &[[f32; 3]],
    triangles: &[[u32; 3]],
    out: &mut Vec<[f32; 3]>,
) {
    out.clear();
    out.resize(positions.len(), [0.0; 3]);
    for t in triangles {
        let (Some(a), Some(b), Some(c)) = (
            positions.get(t[0] as usize),
            positions.get(t[1] as usize),
            positions.get(t[2] as usize),
        ) else {
            continue;
        };
        let e1 = [b[0] - a[0], b[1] - a[1], b[2] - a[2]];
        let e2 = [c[0] - a[0], c[1] - a[1], c[2] - a[2]];
        let n = [
            e1[1] * e2[2] - e1[2] * e2[1],
            e1[2] * e2[0] - e1[0] * e2[2],
            e1[0] * e2[1] - e1[1] * e2[0],
        ];
        for &v in t {
            let o = &mut out[v as usize];
            for a in 0..3 {
                o[a] += n[a];
            }
        }
    }
    for o in out.iter_mut() {
        let l = (o[0] * o[0] + o[1] * o[1] + o[2] * o[2]).sqrt();
        if l > 0.0 {
            for x in o.iter_mut() {
                *x /= l;
            }
        }
    }
}

/// The active cube nearest `p` and the distance from `p` to it (0 inside).
fn nearest_active_cube(model: &VoxelModel, p: [f64; 3], limit_m: f64) -> Option<([usize; 3], f64)> {
    let h = model.spacing_m;
    let n = model.cubes;
    let mut c = [0i64; 3];
    for a in 0..3 {
        let t = ((p[a] - model.origin_m[a]) / h).floor();
        c[a] = if t.is_nan() {
            0
        } else {
            t.clamp(0.0, (n[a] - 1) as f64) as i64
        };
    }
    let dist = |q: [i64; 3]| -> f64 {
        let mut d2 = 0.0;
        for a in 0..3 {
            let lo = model.origin_m[a] + q[a] as f64 * h;
            let hi = lo + h;
            let d = if p[a] < lo {
                lo - p[a]
            } else if p[a] > hi {
                p[a] - hi
            } else {
                0.0
            };
            d2 += d * d;
        }
        d2.sqrt()
    };
    let mut best: Option<([usize; 3], f64)> = None;
    if !p.iter().all(|x| x.is_finite()) {
        return None;
    }
    let rmax = n.iter().copied().max().unwrap_or(0) as i64;
    for r in 0..=rmax {
        let lower = (r - 1).max(0) as f64 * h;
        if let Some((_, d)) = best
            && lower > d
        {
            break;
        }
        if lower > limit_m {
            break;
        }
        // The shell of Chebyshev radius r.
        for dk in -r..=r {
            for dj in -r..=r {
                for di in -r..=r {
                    if di.abs().max(dj.abs()).max(dk.abs()) != r {
                        continue;
                    }
                    let q = [c[0] + di, c[1] + dj, c[2] + dk];
                    if !model.is_active(q[0] as isize, q[1] as isize, q[2] as isize) {
                        continue;
                    }
                    let d = dist(q);
                    if best.is_none_or(|(_, b)| d < b) {
                        best = Some(([q[0] as usize, q[1] as usize, q[2] as usize], d));
                    }
                }
            }
        }
    }
    best
}
