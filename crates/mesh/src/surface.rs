//! Closed surfaces: inside/outside by ray parity, the triangle-cube overlap
//! test of the surface voxelizer, and [`ClosedSurface`] for regions.
//!
//! Parity is counted along vertical rays through cube-centre columns. The
//! point-in-triangle test in the xy plane is made watertight: each edge's
//! sign is computed from its two vertices in a fixed (index) order, so the
//! two triangles sharing an edge always disagree about a point exactly on it,
//! and a point exactly on an edge or vertex is treated as moved by an
//! infinitesimal `(eps, eps^2)` (simulation of simplicity). A ray through a
//! shared edge or vertex is therefore counted exactly once.

use std::path::Path;

use crate::geom::{Aabb, cross, dot, sub};
use crate::{Mesh, MeshError, TriMesh, Units};

/// Sign of the (perturbed) edge function of edge `(ia, ib)` at `q`, and its
/// value. Computed in index order so that `(a, b)` and `(b, a)` give exactly
/// opposite results.
#[inline]
fn edge(pos: &[[f64; 3]], ia: u32, ib: u32, q: [f64; 2]) -> (f64, i8) {
    let (u, v, flip) = if ia < ib {
        (ia, ib, false)
    } else {
        (ib, ia, true)
    };
    let pu = pos[u as usize];
    let pv = pos[v as usize];
    let dx = pv[0] - pu[0];
    let dy = pv[1] - pu[1];
    let e = dx * (q[1] - pu[1]) - dy * (q[0] - pu[0]);
    let s: i8 = if e > 0.0 {
        1
    } else if e < 0.0 {
        -1
    } else if dy != 0.0 {
        // q' = q + (eps, eps^2): dE = -dy eps + dx eps^2.
        if dy < 0.0 { 1 } else { -1 }
    } else if dx > 0.0 {
        1
    } else if dx < 0.0 {
        -1
    } else {
        0
    };
    if flip { (-e, -s) } else { (e, s) }
}

/// Where the vertical line through `q` crosses triangle `t`, if it does.
#[inline]
pub(crate) fn vertical_crossing(pos: &[[f64; 3]], t: [u32; 3], q: [f64; 2]) -> Option<f64> {
    let (eab, sab) = edge(pos, t[0], t[1], q);
    let (ebc, sbc) = edge(pos, t[1], t[2], q);
    let (eca, sca) = edge(pos, t[2], t[0], q);
    if sab == 0 || sab != sbc || sbc != sca {
        return None;
    }
    let total = eab + ebc + eca;
    let za = pos[t[0] as usize][2];
    let zb = pos[t[1] as usize][2];
    let zc = pos[t[2] as usize][2];
    if total == 0.0 || !total.is_finite() {
        return Some((za + zb + zc) / 3.0);
    }
    Some((ebc * za + eca * zb + eab * zc) / total)
}

/// The column ranges `(i0, i1), (j0, j1)` a triangle covers.
type ColumnSpan = ((usize, usize), (usize, usize));

/// Triangles binned by the cube-centre columns their xy bounding box covers.
pub(crate) struct Columns<'a> {
    pos: &'a [[f64; 3]],
    tris: &'a [[u32; 3]],
    origin: [f64; 2],
    h: f64,
    nx: usize,
    ny: usize,
    start: Vec<u32>,
    items: Vec<u32>,
}

impl<'a> Columns<'a> {
    /// Columns at `x = origin[0] + (i + 0.5) h`, `y = origin[1] + (j + 0.5) h`.
    pub(crate) fn new(mesh: &'a TriMesh, origin: [f64; 2], h: f64, nx: usize, ny: usize) -> Self {
        let range = |lo: f64, hi: f64, o: f64, n: usize| -> Option<(usize, usize)> {
            let a = ((lo - o) / h - 0.5).ceil();
            let b = ((hi - o) / h - 0.5).floor();
            if b < 0.0 || a > (n as f64 - 1.0) || a > b {
                return None;
            }
            Some((a.max(0.0) as usize, (b as usize).min(n - 1)))
        };
        let spans: Vec<Option<ColumnSpan>> = mesh
            .triangles
            .iter()
            .map(|t| {
                let p = t.map(|v| mesh.positions[v as usize]);
                let (x0, x1) = (
                    p[0][0].min(p[1][0]).min(p[2][0]),
                    p[0][0].max(p[1][0]).max(p[2][0]),
                );
                let (y0, y1) = (
                    p[0][1].min(p[1][1]).min(p[2][1]),
                    p[0][1].max(p[1][1]).max(p[2][1]),
                );
                Some((range(x0, x1, origin[0], nx)?, range(y0, y1, origin[1], ny)?))
            })
            .collect();
        let mut count = vec![0u32; nx * ny + 1];
        for s in spans.iter().flatten() {
            for j in s.1.0..=s.1.1 {
                for i in s.0.0..=s.0.1 {
                    count[i + nx * j + 1] += 1;
                }
            }
        }
        for k in 1..count.len() {
            count[k] += count[k - 1];
        }
        let mut items = vec![0u32; count[nx * ny] as usize];
        let mut fill = count.clone();
        for (ti, s) in spans.iter().enumerate() {
            if let Some(((i0, i1), (j0, j1))) = *s {
                for j in j0..=j1 {
                    for i in i0..=i1 {
                        let c = i + nx * j;
                        items[fill[c] as usize] = ti as u32;
                        fill[c] += 1;
                    }
                }
            }
        }
        Self {
            pos: &mesh.positions,
            tris: &mesh.triangles,
            origin,
            h,
            nx,
            ny,
            start: count,
            items,
        }
    }

    /// The sorted heights where the column `(i, j)` crosses the surface.
    pub(crate) fn crossings(&self, i: usize, j: usize, out: &mut Vec<f64>) {
        out.clear();
        if i >= self.nx || j >= self.ny {
            return;
        }
        let q = [
            self.origin[0] + (i as f64 + 0.5) * self.h,
            self.origin[1] + (j as f64 + 0.5) * self.h,
        ];
        let c = i + self.nx * j;
        for &ti in &self.items[self.start[c] as usize..self.start[c + 1] as usize] {
            if let Some(z) = vertical_crossing(self.pos, self.tris[ti as usize], q) {
                out.push(z);
            }
        }
        out.sort_unstable_by(f64::total_cmp);
    }
}

/// Whether height `z` is inside, given a column's sorted crossings.
#[inline]
pub(crate) fn inside_by_parity(crossings: &[f64], z: f64) -> bool {
    crossings.partition_point(|&c| c < z) % 2 == 1
}

/// Whether triangle `(a, b, c)` overlaps the closed box of centre `centre`
/// and half-edge `half` (separating axis test, Akenine-Moller).
pub(crate) fn triangle_box_overlap(
    centre: [f64; 3],
    half: f64,
    a: [f64; 3],
    b: [f64; 3],
    c: [f64; 3],
) -> bool {
    let v0 = sub(a, centre);
    let v1 = sub(b, centre);
    let v2 = sub(c, centre);
    // Box face normals: the triangle's bounding box.
    for ax in 0..3 {
        let lo = v0[ax].min(v1[ax]).min(v2[ax]);
        let hi = v0[ax].max(v1[ax]).max(v2[ax]);
        if lo > half || hi < -half {
            return false;
        }
    }
    let e = [sub(v1, v0), sub(v2, v1), sub(v0, v2)];
    // The nine edge x axis cross products.
    for ed in &e {
        for ax in 0..3 {
            let mut axis = [0.0; 3];
            axis[ax] = 1.0;
            let n = cross(axis, *ed);
            let p0 = dot(n, v0);
            let p1 = dot(n, v1);
            let p2 = dot(n, v2);
            let r = half * (n[0].abs() + n[1].abs() + n[2].abs());
            let lo = p0.min(p1).min(p2);
            let hi = p0.max(p1).max(p2);
            if lo > r || hi < -r {
                return false;
            }
        }
    }
    // The triangle's plane.
    let n = cross(e[0], e[1]);
    let d = dot(n, v0);
    let r = half * (n[0].abs() + n[1].abs() + n[2].abs());
    d.abs() <= r
}

/// A closed triangle surface used as a solid: a region for materials, or a
/// shape to voxelize. Inside is decided by ray parity, so orientation does
/// not matter and inner shells (cavities) are outside.
///
/// ```
/// use hapticell_mesh::{ClosedSurface, phantom};
/// let s = ClosedSurface::new(phantom::liver_surface()).unwrap();
/// assert!(s.contains([0.0, 0.0, 0.0]));
/// assert!(!s.contains([1.0, 0.0, 0.0]));
/// ```
#[derive(Debug, Clone, PartialEq)]
pub struct ClosedSurface {
    mesh: TriMesh,
    bbox: Aabb,
    index: XyBins,
}

/// Triangles binned by the xy cells their xy bounding box overlaps, so that
/// a point query tests only the triangles above and below it.
#[derive(Debug, Clone, PartialEq)]
struct XyBins {
    min: [f64; 2],
    cell: [f64; 2],
    n: [usize; 2],
    start: Vec<u32>,
    items: Vec<u32>,
}

impl XyBins {
    fn new(mesh: &TriMesh, bbox: &Aabb) -> Self {
        // About four triangles per bin on a closed surface.
        let side = ((mesh.triangles.len() as f64 / 4.0).sqrt().ceil() as usize).clamp(1, 256);
        let n = [side, side];
        let min = [bbox.min[0], bbox.min[1]];
        let ext = bbox.extent();
        let cell = [
            (ext[0] / side as f64).max(1e-300),
            (ext[1] / side as f64).max(1e-300),
        ];
        let bin = |x: f64, a: usize| -> usize {
            (((x - min[a]) / cell[a]).floor().max(0.0) as usize).min(n[a] - 1)
        };
        let spans: Vec<[usize; 4]> = mesh
            .triangles
            .iter()
            .map(|t| {
                let p = t.map(|v| mesh.positions[v as usize]);
                let lo = |a: usize| p[0][a].min(p[1][a]).min(p[2][a]);
                let hi = |a: usize| p[0][a].max(p[1][a]).max(p[2][a]);
                [bin(lo(0), 0), bin(hi(0), 0), bin(lo(1), 1), bin(hi(1), 1)]
            })
            .collect();
        let mut start = vec![0u32; n[0] * n[1] + 1];
        for s in &spans {
            for j in s[2]..=s[3] {
                for i in s[0]..=s[1] {
                    start[i + n[0] * j + 1] += 1;
                }
            }
        }
        for k in 1..start.len() {
            start[k] += start[k - 1];
        }
        let mut items = vec![0u32; start[n[0] * n[1]] as usize];
        let mut fill = start.clone();
        for (ti, s) in spans.iter().enumerate() {
            for j in s[2]..=s[3] {
                for i in s[0]..=s[1] {
                    let c = i + n[0] * j;
                    items[fill[c] as usize] = ti as u32;
                    fill[c] += 1;
                }
            }
        }
        Self {
            min,
            cell,
            n,
            start,
            items,
        }
    }

    /// The triangles whose xy bounding box may contain `(x, y)`.
    fn at(&self, x: f64, y: f64) -> &[u32] {
        let i = (((x - self.min[0]) / self.cell[0]).floor().max(0.0) as usize).min(self.n[0] - 1);
        let j = (((y - self.min[1]) / self.cell[1]).floor().max(0.0) as usize).min(self.n[1] - 1);
        let c = i + self.n[0] * j;
        &self.items[self.start[c] as usize..self.start[c + 1] as usize]
    }
}

impl ClosedSurface {
    /// Checks that `mesh` is valid and closed.
    pub fn new(mesh: TriMesh) -> Result<Self, MeshError> {
        mesh.validate()?;
        mesh.check_closed()?;
        let bbox = mesh.bbox().ok_or(MeshError::NoElements("triangles"))?;
        let index = XyBins::new(&mesh, &bbox);
        Ok(Self { mesh, bbox, index })
    }

    /// Reads a closed surface (or the boundary of a tet mesh) from a file.
    pub fn from_path(path: &Path, units: Units) -> Result<Self, MeshError> {
        let mesh = match crate::read::read_path(path, units)? {
            Mesh::Surface(m) => m,
            Mesh::Tet(t) => t.boundary_surface(),
        };
        Self::new(mesh).map_err(|e| e.in_file(path))
    }

    /// The triangles.
    pub fn mesh(&self) -> &TriMesh {
        &self.mesh
    }

    /// Bounding box (m).
    pub fn bbox(&self) -> Aabb {
        self.bbox
    }

    /// Enclosed volume (m^3).
    pub fn volume_m3(&self) -> f64 {
        self.mesh.enclosed_volume()
    }

    /// Whether `p` lies inside (ray parity; a point on the surface may go
    /// either way). Tests only the triangles binned over `p`'s xy cell; for
    /// every cube centre of a grid [`ClosedSurface::cube_centres_inside`] is
    /// faster still.
    pub fn contains(&self, p: [f64; 3]) -> bool {
        let b = &self.bbox;
        if (0..3).any(|a| !(p[a] >= b.min[a] && p[a] <= b.max[a])) {
            return false;
        }
        let q = [p[0], p[1]];
        let mut n = 0usize;
        for &t in self.index.at(p[0], p[1]) {
            let t = self.mesh.triangles[t as usize];
            if let Some(z) = vertical_crossing(&self.mesh.positions, t, q)
                && z < p[2]
            {
                n += 1;
            }
        }
        n % 2 == 1
    }

    /// For every cube of a grid (`origin_m`, `spacing_m`, `cubes`, x-fastest),
    /// whether its centre lies inside. One sorted list of crossings per
    /// column of cubes.
    pub fn cube_centres_inside(
        &self,
        origin_m: [f64; 3],
        spacing_m: f64,
        cubes: [usize; 3],
    ) -> Vec<bool> {
        let [nx, ny, nz] = cubes;
        let mut out = vec![false; nx * ny * nz];
        let cols = Columns::new(&self.mesh, [origin_m[0], origin_m[1]], spacing_m, nx, ny);
        let mut zs = Vec::new();
        for j in 0..ny {
            for i in 0..nx {
                cols.crossings(i, j, &mut zs);
                if zs.is_empty() {
                    continue;
                }
                for k in 0..nz {
                    let z = origin_m[2] + (k as f64 + 0.5) * spacing_m;
                    if inside_by_parity(&zs, z) {
                        out[i + nx * (j + ny * k)] = true;
                    }
                }
            }
        }
        out
    }
}
