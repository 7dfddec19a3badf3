//! Collision detection between the tool sphere and the node spheres
//! (paper section 5.1, eq. 19), with a spatial index over the tissue's
//! surface layer.
//!
//! # Eq. 19
//!
//! Every cell carries a sphere of radius `r_n` (by default `h / 2`) centred
//! on its *deformed* position `p + u`; the tool is a sphere of radius `r_t`
//! centred at `c`. They touch when
//!
//! ```text
//! || c - (p + u) || < r_t + r_n
//! ```
//!
//! The test is orientation invariant and needs only the two centres and
//! radii ([`spheres_touch`]).
//!
//! # The index
//!
//! Only cells of the **surface layer** (cells with an inactive cube around
//! them, [`Cnn::is_surface`]) can be touched first: the interior follows
//! through the network. [`SurfaceIndex`] buckets the surface cells by rest
//! position into cubes of `B x B x B` lattice nodes (compressed row storage:
//! one offset per bucket, the cells sorted by bucket). A query for the box
//! around the tool visits the buckets the box overlaps and the surface
//! cells in them, so its cost depends on the tool's size and the local
//! surface, never on the number of cells in the model. Nodes move, so a
//! query box is the tool's reach `r_t + r_n` widened by a margin no smaller
//! than the displacement of any surface cell that might be touched (see
//! [`crate::haptics::scene`]).

use crate::cnn::{Cnn, NodeId};
use crate::real::Real;

/// Eq. 19: whether spheres at `c1` (radius `r1`) and `c2` (radius `r2`)
/// overlap, `||c1 - c2|| < r1 + r2` (touching exactly is not contact).
///
/// ```
/// use hapticell_core::haptics::spheres_touch;
/// assert!(spheres_touch([0.0; 3], 1.0, [1.5, 0.0, 0.0], 0.6));
/// assert!(!spheres_touch([0.0; 3], 1.0, [1.6, 0.0, 0.0], 0.6));
/// ```
#[inline]
pub fn spheres_touch(c1: [f64; 3], r1: f64, c2: [f64; 3], r2: f64) -> bool {
    let r = r1 + r2;
    dist2(c1, c2) < r * r
}

#[inline]
pub(crate) fn dist2(a: [f64; 3], b: [f64; 3]) -> f64 {
    let d = [a[0] - b[0], a[1] - b[1], a[2] - b[2]];
    d[0] * d[0] + d[1] * d[1] + d[2] * d[2]
}

/// Lattice nodes per bucket edge of a [`SurfaceIndex`] by default.
pub const DEFAULT_BUCKET_NODES: usize = 4;

/// A uniform bucket grid over the surface cells of a network, by rest
/// position.
#[derive(Debug, Clone)]
pub struct SurfaceIndex {
    origin_m: [f64; 3],
    spacing_m: f64,
    grid_nodes: [usize; 3],
    bucket_nodes: usize,
    buckets: [usize; 3],
    /// `start[b]..start[b + 1]` are the entries of bucket `b`.
    start: Vec<u32>,
    node: Vec<NodeId>,
    rest_m: Vec<[f64; 3]>,
}

impl SurfaceIndex {
    /// Indexes the surface cells of `cnn` into buckets of `bucket_nodes`
    /// (at least 1) lattice nodes per edge.
    pub fn build<T: Real>(cnn: &Cnn<T>, bucket_nodes: usize) -> Self {
        let grid = cnn.grid();
        let bucket_nodes = bucket_nodes.max(1);
        let grid_nodes = grid.nodes();
        let buckets = grid_nodes.map(|n| n.div_ceil(bucket_nodes));
        let nb = buckets[0] * buckets[1] * buckets[2];
        let bucket_of = |ijk: [usize; 3]| {
            let b = ijk.map(|x| x / bucket_nodes);
            b[0] + buckets[0] * (b[1] + buckets[1] * b[2])
        };
        let surface: Vec<NodeId> = cnn.cells().filter(|&n| cnn.is_surface(n)).collect();
        let mut count = vec![0u32; nb + 1];
        for &n in &surface {
            count[bucket_of(cnn.ijk(n)) + 1] += 1;
        }
        for b in 0..nb {
            count[b + 1] += count[b];
        }
        let start = count.clone();
        let mut fill = count;
        let mut node = vec![NodeId(0); surface.len()];
        let mut rest_m = vec![[0.0; 3]; surface.len()];
        for &n in &surface {
            let b = bucket_of(cnn.ijk(n));
            let slot = fill[b] as usize;
            fill[b] += 1;
            node[slot] = n;
            rest_m[slot] = cnn.position(n);
        }
        Self {
            origin_m: grid.origin_m(),
            spacing_m: grid.spacing_m(),
            grid_nodes,
            bucket_nodes,
            buckets,
            start,
            node,
            rest_m,
        }
    }

    /// Number of indexed (surface) cells.
    pub fn len(&self) -> usize {
        self.node.len()
    }

    /// Whether no cell is indexed.
    pub fn is_empty(&self) -> bool {
        self.node.is_empty()
    }

    /// Bucket counts along x, y, z.
    pub fn buckets(&self) -> [usize; 3] {
        self.buckets
    }

    /// Calls `f(cell, rest position)` for every surface cell whose rest
    /// position lies in the box `[min, max]` (m). Allocates nothing; visits
    /// only the buckets the box overlaps. Returns the number of cells
    /// visited (tested against the box), a measure of the query's work.
    pub fn query(
        &self,
        min: [f64; 3],
        max: [f64; 3],
        mut f: impl FnMut(NodeId, [f64; 3]),
    ) -> usize {
        let mut lo = [0usize; 3];
        let mut hi = [0usize; 3];
        for a in 0..3 {
            if !(min[a].is_finite() && max[a].is_finite()) || min[a] > max[a] {
                return 0;
            }
            // Rounded outwards (one layer too many at worst): the exact box
            // test below decides, so round-off never loses a cell.
            let t0 = ((min[a] - self.origin_m[a]) / self.spacing_m).floor();
            let t1 = ((max[a] - self.origin_m[a]) / self.spacing_m).ceil();
            let last = (self.grid_nodes[a] - 1) as f64;
            if t1 < 0.0 || t0 > last {
                return 0;
            }
            lo[a] = t0.max(0.0) as usize / self.bucket_nodes;
            hi[a] = t1.min(last) as usize / self.bucket_nodes;
        }
        let mut visited = 0;
        for bz in lo[2]..=hi[2] {
            for by in lo[1]..=hi[1] {
                let row = self.buckets[0] * (by + self.buckets[1] * bz);
                let s = self.start[row + lo[0]] as usize;
                let e = self.start[row + hi[0] + 1] as usize;
                visited += e - s;
                for slot in s..e {
                    let p = self.rest_m[slot];
                    if (0..3).all(|a| p[a] >= min[a] && p[a] <= max[a]) {
                        f(self.node[slot], p);
                    }
                }
            }
        }
        visited
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{CnnParams, Grid, Material};

    #[test]
    fn query_matches_brute_force() {
        let grid = Grid::new_box([0.1, -0.2, 0.0], 0.01, [13, 7, 9], Material::liver()).unwrap();
        let cnn = Cnn::<f64>::new(grid, CnnParams::default()).unwrap();
        for b in [1, 3, 4, 16] {
            let idx = SurfaceIndex::build(&cnn, b);
            let surface = cnn.cells().filter(|&n| cnn.is_surface(n)).count();
            assert_eq!(idx.len(), surface);
            for (min, max) in [
                ([0.12, -0.19, 0.02], [0.17, -0.15, 0.09]),
                ([-1.0; 3], [1.0; 3]),
                ([0.5, 0.5, 0.5], [0.6, 0.6, 0.6]),
                ([0.15, -0.2, 0.0], [0.15, -0.2, 0.0]),
            ] {
                let mut got = Vec::new();
                idx.query(min, max, |n, _| got.push(n));
                got.sort();
                let mut want: Vec<NodeId> = cnn
                    .cells()
                    .filter(|&n| cnn.is_surface(n))
                    .filter(|&n| {
                        let p = cnn.position(n);
                        (0..3).all(|a| p[a] >= min[a] && p[a] <= max[a])
                    })
                    .collect();
                want.sort();
                assert_eq!(got, want, "bucket {b}, box {min:?}..{max:?}");
            }
        }
    }

    #[test]
    fn eq19() {
        assert!(spheres_touch([0.0; 3], 0.5, [0.0, 0.0, 0.99], 0.5));
        assert!(!spheres_touch([0.0; 3], 0.5, [0.0, 0.0, 1.0], 0.5));
        assert!(!spheres_touch([f64::NAN; 3], 0.5, [0.0; 3], 0.5));
    }
}
