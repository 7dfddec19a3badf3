//! The graphical model: a surface triangle mesh embedded in the physical
//! model's cubes, deformed from the nodal displacement field; the node
//! spheres and the fixed nodes for the overlay.

use glam::Vec3;
use hapticell_core::{Cnn, Real};

/// One physical node, for the node-sphere overlay.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NodeMark {
    /// Index in the padded lattice (the index of the displacement field).
    pub padded: u32,
    /// Rest position (m).
    pub rest_m: Vec3,
    /// Whether any component is fixed.
    pub fixed: bool,
}

/// A surface triangle mesh linked to the physical model: each vertex is a
/// fixed trilinear combination of the 8 corner nodes of a cube.
#[derive(Debug, Clone, PartialEq)]
pub struct VisualModel {
    /// Rest positions of the surface vertices (m).
    pub rest_m: Vec<Vec3>,
    /// Triangles, three vertex indices each, counter-clockwise seen from
    /// outside.
    pub triangles: Vec<u32>,
    /// Per vertex: the padded indices of the 8 corner nodes of its cube.
    pub corners: Vec<[u32; 8]>,
    /// Per vertex: the trilinear weights of those corners (sum 1).
    pub weights: Vec<[f32; 8]>,
    /// The physical nodes (cells).
    pub nodes: Vec<NodeMark>,
    /// Cube edge (m).
    pub spacing_m: f32,
    /// Bounding box of the rest surface (m).
    pub bounds_m: ([f32; 3], [f32; 3]),
}

impl VisualModel {
    /// Embeds the surface `rest_m` / `triangles` in the cubes of `cnn`'s
    /// grid. A vertex outside every active cube is tied to the nearest
    /// active cube within two cubes (weights from its clamped local
    /// coordinates); `None` if one has no active cube that close.
    pub fn embed<T: Real>(cnn: &Cnn<T>, rest_m: Vec<Vec3>, triangles: Vec<u32>) -> Option<Self> {
        let grid = cnn.grid();
        let h = grid.spacing_m();
        let o = grid.origin_m();
        let cubes = grid.cubes();
        let lattice = cnn.lattice();
        let mut corners = Vec::with_capacity(rest_m.len());
        let mut weights = Vec::with_capacity(rest_m.len());
        for p in &rest_m {
            let f = [
                (p.x as f64 - o[0]) / h,
                (p.y as f64 - o[1]) / h,
                (p.z as f64 - o[2]) / h,
            ];
            let base: [isize; 3] =
                std::array::from_fn(|a| (f[a].floor() as isize).clamp(0, cubes[a] as isize - 1));
            // The nearest active cube (by centre distance) around `base`.
            let mut best: Option<([isize; 3], f64)> = None;
            for dk in -2..=2isize {
                for dj in -2..=2isize {
                    for di in -2..=2isize {
                        let c = [base[0] + di, base[1] + dj, base[2] + dk];
                        if !grid.is_active(c[0], c[1], c[2]) {
                            continue;
                        }
                        let d2: f64 = (0..3).map(|a| (f[a] - (c[a] as f64 + 0.5)).powi(2)).sum();
                        if best.is_none_or(|(_, b)| d2 < b) {
                            best = Some((c, d2));
                        }
                    }
                }
            }
            let (c, _) = best?;
            // Distance (in cubes) from the vertex to the chosen cube's box.
            let out2: f64 = (0..3)
                .map(|a| {
                    let lo = c[a] as f64;
                    (lo - f[a]).max(f[a] - (lo + 1.0)).max(0.0).powi(2)
                })
                .sum();
            if out2 > 4.0 {
                return None;
            }
            let t: [f64; 3] = std::array::from_fn(|a| (f[a] - c[a] as f64).clamp(0.0, 1.0));
            let mut cs = [0u32; 8];
            let mut ws = [0f32; 8];
            for corner in 0..8 {
                let (di, dj, dk) = (corner & 1, (corner >> 1) & 1, (corner >> 2) & 1);
                let (i, j, k) = (c[0] as usize + di, c[1] as usize + dj, c[2] as usize + dk);
                cs[corner] = lattice.padded_ijk(i, j, k) as u32;
                let w = |d: usize, t: f64| if d == 1 { t } else { 1.0 - t };
                ws[corner] = (w(di, t[0]) * w(dj, t[1]) * w(dk, t[2])) as f32;
            }
            corners.push(cs);
            weights.push(ws);
        }
        let nodes = cnn
            .cells()
            .map(|n| {
                let p = cnn.position(n);
                NodeMark {
                    padded: n.index() as u32,
                    rest_m: Vec3::new(p[0] as f32, p[1] as f32, p[2] as f32),
                    fixed: cnn.fixed(n).0 != 0,
                }
            })
            .collect();
        let (lo, hi) = bounds(&rest_m);
        Some(Self {
            rest_m,
            triangles,
            corners,
            weights,
            nodes,
            spacing_m: h as f32,
            bounds_m: (lo, hi),
        })
    }

    /// The graphical model of the mesher's surface embedding, for `cnn`
    /// built on the same grid as the embedding's voxel model.
    pub fn from_embedding<T: Real>(
        cnn: &Cnn<T>,
        emb: &hapticell_mesh::SurfaceEmbedding,
    ) -> Option<Self> {
        let lattice = cnn.lattice();
        let nodes = cnn.grid().nodes();
        let mut corners = Vec::with_capacity(emb.vertex_count());
        let mut weights = Vec::with_capacity(emb.vertex_count());
        for v in 0..emb.vertex_count() {
            let c = emb.corner_nodes(v);
            if c.iter().any(|n| (0..3).any(|a| n[a] >= nodes[a])) {
                return None;
            }
            corners.push(c.map(|n| lattice.padded_ijk(n[0], n[1], n[2]) as u32));
            weights.push(emb.weights(v).map(|w| w as f32));
        }
        let rest_m: Vec<Vec3> = emb
            .rest_positions()
            .iter()
            .map(|p| Vec3::new(p[0] as f32, p[1] as f32, p[2] as f32))
            .collect();
        let triangles = emb.triangles().iter().flatten().copied().collect();
        let mut m = Self::embed(cnn, Vec::new(), Vec::new())?;
        let (lo, hi) = bounds(&rest_m);
        m.rest_m = rest_m;
        m.triangles = triangles;
        m.corners = corners;
        m.weights = weights;
        m.bounds_m = (lo, hi);
        Some(m)
    }

    /// The deformed surface for the padded displacement field `u_m` (m):
    /// positions into `pos`, displacement magnitudes into `mag` (m). A
    /// field of the wrong length leaves the surface at rest.
    pub fn deform(&self, u_m: &[[f32; 3]], pos: &mut Vec<Vec3>, mag: &mut Vec<f32>) {
        pos.clear();
        mag.clear();
        for (v, p) in self.rest_m.iter().enumerate() {
            let mut d = Vec3::ZERO;
            for c in 0..8 {
                if let Some(u) = u_m.get(self.corners[v][c] as usize) {
                    d += Vec3::from(*u) * self.weights[v][c];
                }
            }
            if !d.is_finite() {
                d = Vec3::ZERO;
            }
            pos.push(*p + d);
            mag.push(d.length());
        }
    }
}

fn bounds(p: &[Vec3]) -> ([f32; 3], [f32; 3]) {
    let mut lo = [f32::INFINITY; 3];
    let mut hi = [f32::NEG_INFINITY; 3];
    for p in p {
        for a in 0..3 {
            lo[a] = lo[a].min(p[a]);
            hi[a] = hi[a].max(p[a]);
        }
    }
    (lo, hi)
}

/// A closed ellipsoid surface with semi-axes `radii_m` about `center_m`:
/// `rings` latitude rings of `segments` vertices plus two poles.
pub fn ellipsoid_surface(
    center_m: Vec3,
    radii_m: Vec3,
    rings: u32,
    segments: u32,
) -> (Vec<Vec3>, Vec<u32>) {
    let mut pos = vec![center_m + Vec3::new(0.0, 0.0, radii_m.z)];
    for r in 1..rings + 1 {
        let th = std::f32::consts::PI * r as f32 / (rings + 1) as f32;
        for s in 0..segments {
            let ph = std::f32::consts::TAU * s as f32 / segments as f32;
            let d = Vec3::new(th.sin() * ph.cos(), th.sin() * ph.sin(), th.cos());
            pos.push(center_m + d * radii_m);
        }
    }
    pos.push(center_m - Vec3::new(0.0, 0.0, radii_m.z));
    let south = pos.len() as u32 - 1;
    let ring = |r: u32, s: u32| 1 + r * segments + s % segments;
    let mut tri = Vec::new();
    for s in 0..segments {
        tri.extend([0, ring(0, s), ring(0, s + 1)]);
        tri.extend([south, ring(rings - 1, s + 1), ring(rings - 1, s)]);
    }
    for r in 0..rings - 1 {
        for s in 0..segments {
            let (a, b, c, d) = (
                ring(r, s),
                ring(r, s + 1),
                ring(r + 1, s),
                ring(r + 1, s + 1),
            );
            tri.extend([a, c, b, b, c, d]);
        }
    }
    (pos, tri)
}

#[cfg(test)]
mod tests {
    use super::*;
    use hapticell_core::{CnnParams, Grid, Material};

    fn cube_cnn() -> Cnn<f64> {
        let grid = Grid::new_box([0.0; 3], 0.01, [4, 4, 2], Material::liver()).unwrap();
        Cnn::new(grid, CnnParams::default()).unwrap()
    }

    #[test]
    fn embedding_reproduces_rest_and_follows_a_uniform_shift() {
        let mut cnn = cube_cnn();
        let rest = vec![Vec3::new(0.013, 0.027, 0.004), Vec3::new(0.04, 0.04, 0.02)];
        let m = VisualModel::embed(&cnn, rest.clone(), vec![0, 1, 0]).unwrap();
        for w in &m.weights {
            assert!((w.iter().sum::<f32>() - 1.0).abs() < 1e-5);
        }
        let nodes: Vec<_> = cnn.cells().collect();
        for &n in &nodes {
            cnn.set_displacement(n, [0.001, -0.002, 0.003]);
        }
        let u: Vec<[f32; 3]> = (0..cnn.lattice().len())
            .map(|p| {
                let v = cnn.displacements().get(p);
                [v[0] as f32, v[1] as f32, v[2] as f32]
            })
            .collect();
        let (mut pos, mut mag) = (Vec::new(), Vec::new());
        m.deform(&u, &mut pos, &mut mag);
        for (p, r) in pos.iter().zip(&rest) {
            assert!((*p - *r - Vec3::new(0.001, -0.002, 0.003)).length() < 1e-6);
        }
        assert!((mag[0] - 0.003_741_6).abs() < 1e-6);
        // At rest the surface is where it was built.
        m.deform(&vec![[0.0; 3]; u.len()], &mut pos, &mut mag);
        assert_eq!(pos, rest);
    }

    #[test]
    fn a_vertex_far_from_the_model_is_refused() {
        let cnn = cube_cnn();
        assert!(VisualModel::embed(&cnn, vec![Vec3::splat(1.0)], vec![]).is_none());
    }

    #[test]
    fn ellipsoid_is_closed() {
        let (p, t) = ellipsoid_surface(Vec3::ZERO, Vec3::new(2.0, 1.0, 0.5), 8, 12);
        assert_eq!(p.len(), 2 + 8 * 12);
        // Every edge is shared by exactly two triangles.
        let mut edges = std::collections::HashMap::new();
        for tri in t.chunks_exact(3) {
            for e in 0..3 {
                let (a, b) = (tri[e], tri[(e + 1) % 3]);
                *edges.entry((a.min(b), a.max(b))).or_insert(0) += 1;
            }
        }
        assert!(edges.values().all(|&c| c == 2));
    }
}
