//! The regular cubic grid: cubes of edge `h`, an active-cube mask and a
//! material per cube.
//!
//! Cubes are indexed `(i, j, k)` with `0 <= i < cubes[0]` and so on; cube
//! `(i, j, k)` spans `origin + h [i, i+1] x [j, j+1] x [k, k+1]`. Nodes sit at
//! the cube corners, `(cubes[0] + 1) x (cubes[1] + 1) x (cubes[2] + 1)` of
//! them, indexed `(i, j, k)` at `origin + h (i, j, k)`. The **cells** of the
//! CNN are the nodes that are a corner of at least one active cube.
//!
//! Linear indices are x-fastest: `cube = i + cx (j + cy k)`,
//! `node = i + nx (j + ny k)` with `nx = cx + 1`, `ny = cy + 1`.
//!
//! ```
//! use hapticell_core::{Grid, Material};
//! // The paper's cube: 1 x 1 x 0.5 m at h = 0.1 m.
//! let g = Grid::new_box([0.0; 3], 0.1, [10, 10, 5], Material::liver()).unwrap();
//! assert_eq!(g.cube_count(), 500);
//! assert_eq!(g.cell_count(), 726);
//! ```

use thiserror::Error;

use crate::material::{Material, MaterialError};

/// Largest number of lattice nodes a grid may have (about 1.1e8): beyond
/// this the engine's state alone would not fit a workstation's memory.
pub const MAX_LATTICE_NODES: usize = 1 << 27;

/// Bytes of solver state per lattice node, used for up-front memory
/// estimates (f32 state, templates ids, masks and scratch vectors).
pub const STATE_BYTES_PER_NODE_F32: usize = 160;

/// Why a grid could not be made.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum GridError {
    /// Spacing is zero, negative or not finite.
    #[error("grid spacing {0} m must be a positive finite number")]
    Spacing(f64),
    /// The origin has a NaN or infinite coordinate.
    #[error("grid origin is not finite")]
    Origin,
    /// A dimension is zero.
    #[error("grid has no cubes along an axis ({0:?})")]
    Empty([usize; 3]),
    /// More lattice nodes than the engine can hold; the estimate is given.
    #[error(
        "grid of {cubes:?} cubes needs {nodes} lattice nodes (about {estimate_mb} MB of state), more than the limit of {limit} nodes; use a larger spacing"
    )]
    TooLarge {
        /// Requested cube counts.
        cubes: [usize; 3],
        /// Lattice nodes that would be needed.
        nodes: u128,
        /// Estimated memory in MB.
        estimate_mb: u128,
        /// The limit.
        limit: usize,
    },
    /// Mask or material array of the wrong length.
    #[error("per-cube array `{name}` has {got} entries, expected {expected}")]
    Length {
        /// Which array.
        name: &'static str,
        /// Its length.
        got: usize,
        /// The cube count.
        expected: usize,
    },
    /// A cube refers to a material that does not exist.
    #[error("cube {cube} uses material {id}, but only {count} materials are defined")]
    MaterialId {
        /// The cube index.
        cube: usize,
        /// The material id used.
        id: u16,
        /// The number of materials.
        count: usize,
    },
    /// No material at all.
    #[error("a grid needs at least one material")]
    NoMaterial,
    /// A material is invalid.
    #[error("material {index}: {source}")]
    Material {
        /// Index of the material.
        index: usize,
        /// The reason.
        source: MaterialError,
    },
    /// No cube is active.
    #[error("grid has no active cube")]
    NoActiveCube,
}

/// A regular cubic grid with an active mask and per-cube materials.
#[derive(Debug, Clone, PartialEq)]
pub struct Grid {
    origin_m: [f64; 3],
    spacing_m: f64,
    cubes: [usize; 3],
    active: Vec<bool>,
    material_id: Vec<u16>,
    materials: Vec<Material>,
}

/// Checks that a lattice of `cubes` is within [`MAX_LATTICE_NODES`], without
/// allocating. Meshers call this before they allocate a mask.
pub fn check_size(cubes: [usize; 3]) -> Result<usize, GridError> {
    if cubes.contains(&0) {
        return Err(GridError::Empty(cubes));
    }
    let nodes: u128 = cubes.iter().map(|&c| c as u128 + 1).product();
    if nodes > MAX_LATTICE_NODES as u128 {
        return Err(GridError::TooLarge {
            cubes,
            nodes,
            estimate_mb: nodes * STATE_BYTES_PER_NODE_F32 as u128 / 1_000_000,
            limit: MAX_LATTICE_NODES,
        });
    }
    Ok(cubes.iter().product())
}

impl Grid {
    /// A box of `cubes` cubes, all active, of one material.
    pub fn new_box(
        origin_m: [f64; 3],
        spacing_m: f64,
        cubes: [usize; 3],
        material: Material,
    ) -> Result<Self, GridError> {
        let n = check_size(cubes)?;
        Self::from_parts(
            origin_m,
            spacing_m,
            cubes,
            vec![true; n],
            vec![0; n],
            vec![material],
        )
    }

    /// A grid from its parts, checked.
    pub fn from_parts(
        origin_m: [f64; 3],
        spacing_m: f64,
        cubes: [usize; 3],
        active: Vec<bool>,
        material_id: Vec<u16>,
        materials: Vec<Material>,
    ) -> Result<Self, GridError> {
        if !(spacing_m.is_finite() && spacing_m > 0.0) {
            return Err(GridError::Spacing(spacing_m));
        }
        if !origin_m.iter().all(|x| x.is_finite()) {
            return Err(GridError::Origin);
        }
        let n = check_size(cubes)?;
        if active.len() != n {
            return Err(GridError::Length {
                name: "active",
                got: active.len(),
                expected: n,
            });
        }
        if material_id.len() != n {
            return Err(GridError::Length {
                name: "material_id",
                got: material_id.len(),
                expected: n,
            });
        }
        if materials.is_empty() {
            return Err(GridError::NoMaterial);
        }
        for (index, m) in materials.iter().enumerate() {
            m.validate()
                .map_err(|source| GridError::Material { index, source })?;
        }
        if let Some((cube, &id)) = material_id
            .iter()
            .enumerate()
            .find(|(_, id)| **id as usize >= materials.len())
        {
            return Err(GridError::MaterialId {
                cube,
                id,
                count: materials.len(),
            });
        }
        if !active.iter().any(|&a| a) {
            return Err(GridError::NoActiveCube);
        }
        Ok(Self {
            origin_m,
            spacing_m,
            cubes,
            active,
            material_id,
            materials,
        })
    }

    /// Position of node `(0, 0, 0)` (m).
    pub fn origin_m(&self) -> [f64; 3] {
        self.origin_m
    }
    /// Cube edge h (m).
    pub fn spacing_m(&self) -> f64 {
        self.spacing_m
    }
    /// Cube counts along x, y, z.
    pub fn cubes(&self) -> [usize; 3] {
        self.cubes
    }
    /// Node counts along x, y, z (`cubes + 1`).
    pub fn nodes(&self) -> [usize; 3] {
        [self.cubes[0] + 1, self.cubes[1] + 1, self.cubes[2] + 1]
    }
    /// Number of cubes, active or not.
    pub fn cube_count(&self) -> usize {
        self.active.len()
    }
    /// Number of lattice nodes, cells or not.
    pub fn node_count(&self) -> usize {
        self.nodes().iter().product()
    }
    /// The active-cube mask.
    pub fn active(&self) -> &[bool] {
        &self.active
    }
    /// Material id of every cube.
    pub fn material_ids(&self) -> &[u16] {
        &self.material_id
    }
    /// The material table.
    pub fn materials(&self) -> &[Material] {
        &self.materials
    }
    /// Number of active cubes.
    pub fn active_cube_count(&self) -> usize {
        self.active.iter().filter(|&&a| a).count()
    }
    /// Volume of the active cubes (m^3).
    pub fn active_volume_m3(&self) -> f64 {
        self.active_cube_count() as f64 * self.spacing_m.powi(3)
    }

    /// Replaces every material (same count); templates must be rebuilt.
    pub fn set_material(&mut self, id: u16, material: Material) -> Result<(), GridError> {
        material.validate().map_err(|source| GridError::Material {
            index: id as usize,
            source,
        })?;
        let count = self.materials.len();
        let slot = self
            .materials
            .get_mut(id as usize)
            .ok_or(GridError::MaterialId { cube: 0, id, count })?;
        *slot = material;
        Ok(())
    }

    /// Linear cube index.
    #[inline]
    pub fn cube_index(&self, i: usize, j: usize, k: usize) -> usize {
        i + self.cubes[0] * (j + self.cubes[1] * k)
    }
    /// Linear node index.
    #[inline]
    pub fn node_index(&self, i: usize, j: usize, k: usize) -> usize {
        let n = self.nodes();
        i + n[0] * (j + n[1] * k)
    }
    /// `(i, j, k)` of a linear node index.
    #[inline]
    pub fn node_ijk(&self, node: usize) -> [usize; 3] {
        let n = self.nodes();
        [node % n[0], (node / n[0]) % n[1], node / (n[0] * n[1])]
    }
    /// `(i, j, k)` of a linear cube index.
    #[inline]
    pub fn cube_ijk(&self, cube: usize) -> [usize; 3] {
        let c = self.cubes;
        [cube % c[0], (cube / c[0]) % c[1], cube / (c[0] * c[1])]
    }
    /// Whether cube `(i, j, k)` exists and is active; out-of-range or
    /// negative indices are inactive.
    #[inline]
    pub fn is_active(&self, i: isize, j: isize, k: isize) -> bool {
        if i < 0 || j < 0 || k < 0 {
            return false;
        }
        let (i, j, k) = (i as usize, j as usize, k as usize);
        if i >= self.cubes[0] || j >= self.cubes[1] || k >= self.cubes[2] {
            return false;
        }
        self.active[self.cube_index(i, j, k)]
    }
    /// Material id of cube `(i, j, k)` if it is active.
    #[inline]
    pub fn cube_material(&self, i: isize, j: isize, k: isize) -> Option<u16> {
        if self.is_active(i, j, k) {
            Some(self.material_id[self.cube_index(i as usize, j as usize, k as usize)])
        } else {
            None
        }
    }
    /// Position of node `(i, j, k)` (m).
    #[inline]
    pub fn node_position(&self, i: usize, j: usize, k: usize) -> [f64; 3] {
        let h = self.spacing_m;
        [
            self.origin_m[0] + h * i as f64,
            self.origin_m[1] + h * j as f64,
            self.origin_m[2] + h * k as f64,
        ]
    }
    /// Centre of cube `(i, j, k)` (m).
    #[inline]
    pub fn cube_center(&self, i: usize, j: usize, k: usize) -> [f64; 3] {
        let h = self.spacing_m;
        [
            self.origin_m[0] + h * (i as f64 + 0.5),
            self.origin_m[1] + h * (j as f64 + 0.5),
            self.origin_m[2] + h * (k as f64 + 0.5),
        ]
    }

    /// The eight cubes around node `(i, j, k)`, as the bit pattern of which
    /// are active: bit `dx + 2 dy + 4 dz` is cube `(i - 1 + dx, j - 1 + dy,
    /// k - 1 + dz)`.
    pub fn node_cube_pattern(&self, i: usize, j: usize, k: usize) -> u8 {
        let mut bits = 0u8;
        for dz in 0..2 {
            for dy in 0..2 {
                for dx in 0..2 {
                    if self.is_active(
                        i as isize - 1 + dx,
                        j as isize - 1 + dy,
                        k as isize - 1 + dz,
                    ) {
                        bits |= 1 << (dx + 2 * dy + 4 * dz);
                    }
                }
            }
        }
        bits
    }

    /// Whether node `(i, j, k)` is a cell: a corner of an active cube.
    pub fn is_cell(&self, i: usize, j: usize, k: usize) -> bool {
        self.node_cube_pattern(i, j, k) != 0
    }

    /// Whether node `(i, j, k)` lies on the free surface: a cell with at least
    /// one inactive cube around it.
    pub fn is_surface(&self, i: usize, j: usize, k: usize) -> bool {
        let p = self.node_cube_pattern(i, j, k);
        p != 0 && p != 0xff
    }

    /// The boundary faces of the active cubes: each face of an active cube
    /// whose neighbour across it is inactive, as its four corner nodes
    /// `(i, j, k)`, counter-clockwise seen from outside (so the normal
    /// `(c1 - c0) x (c2 - c0)` points out of the body).
    ///
    /// ```
    /// use hapticell_core::{Grid, Material};
    /// let g = Grid::new_box([0.0; 3], 0.1, [2, 2, 1], Material::liver()).unwrap();
    /// // 2 x 2 on top and bottom, 2 on each of the 4 sides.
    /// assert_eq!(g.boundary_faces().len(), 16);
    /// ```
    pub fn boundary_faces(&self) -> Vec<[[usize; 3]; 4]> {
        // (neighbour offset, the face's corners as offsets from the cube's
        // lowest node), counter-clockwise seen from outside.
        const FACES: [([isize; 3], [[usize; 3]; 4]); 6] = [
            ([-1, 0, 0], [[0, 0, 0], [0, 0, 1], [0, 1, 1], [0, 1, 0]]),
            ([1, 0, 0], [[1, 0, 0], [1, 1, 0], [1, 1, 1], [1, 0, 1]]),
            ([0, -1, 0], [[0, 0, 0], [1, 0, 0], [1, 0, 1], [0, 0, 1]]),
            ([0, 1, 0], [[0, 1, 0], [0, 1, 1], [1, 1, 1], [1, 1, 0]]),
            ([0, 0, -1], [[0, 0, 0], [0, 1, 0], [1, 1, 0], [1, 0, 0]]),
            ([0, 0, 1], [[0, 0, 1], [1, 0, 1], [1, 1, 1], [0, 1, 1]]),
        ];
        let mut out = Vec::new();
        for (c, &on) in self.active.iter().enumerate() {
            if !on {
                continue;
            }
            let [i, j, k] = self.cube_ijk(c);
            let (ii, jj, kk) = (i as isize, j as isize, k as isize);
            for (d, corners) in FACES {
                if !self.is_active(ii + d[0], jj + d[1], kk + d[2]) {
                    out.push(corners.map(|o| [i + o[0], j + o[1], k + o[2]]));
                }
            }
        }
        out
    }

    /// Number of cells (nodes of active cubes).
    pub fn cell_count(&self) -> usize {
        let n = self.nodes();
        let mut count = 0;
        for k in 0..n[2] {
            for j in 0..n[1] {
                for i in 0..n[0] {
                    if self.is_cell(i, j, k) {
                        count += 1;
                    }
                }
            }
        }
        count
    }

    /// The node nearest to a point (clamped to the lattice), as `(i, j, k)`.
    pub fn nearest_node(&self, p: [f64; 3]) -> [usize; 3] {
        let n = self.nodes();
        let mut out = [0; 3];
        for a in 0..3 {
            let t = ((p[a] - self.origin_m[a]) / self.spacing_m).round();
            out[a] = if t.is_nan() || t < 0.0 {
                0
            } else {
                (t as usize).min(n[a] - 1)
            };
        }
        out
    }

    /// The cell nearest to a point (Euclidean), if any.
    pub fn nearest_cell(&self, p: [f64; 3]) -> Option<[usize; 3]> {
        let near = self.nearest_node(p);
        if self.is_cell(near[0], near[1], near[2]) {
            return Some(near);
        }
        let n = self.nodes();
        let mut best: Option<([usize; 3], f64)> = None;
        for k in 0..n[2] {
            for j in 0..n[1] {
                for i in 0..n[0] {
                    if self.is_cell(i, j, k) {
                        let q = self.node_position(i, j, k);
                        let d = (0..3).map(|a| (q[a] - p[a]).powi(2)).sum::<f64>();
                        if best.is_none_or(|(_, b)| d < b) {
                            best = Some(([i, j, k], d));
                        }
                    }
                }
            }
        }
        best.map(|(ijk, _)| ijk)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn counts_and_patterns() {
        let g = Grid::new_box([0.0; 3], 0.5, [2, 1, 1], Material::liver()).unwrap();
        assert_eq!(g.node_count(), 12);
        assert_eq!(g.cell_count(), 12);
        assert_eq!(g.node_cube_pattern(1, 0, 0), 0b1100_0000);
        assert!(g.is_surface(1, 0, 0));
    }

    #[test]
    fn refuses_bad_grids() {
        let m = Material::liver();
        assert!(matches!(
            Grid::new_box([0.0; 3], 0.0, [1, 1, 1], m),
            Err(GridError::Spacing(_))
        ));
        assert!(matches!(
            Grid::new_box([f64::NAN, 0.0, 0.0], 1.0, [1, 1, 1], m),
            Err(GridError::Origin)
        ));
        assert!(matches!(
            Grid::new_box([0.0; 3], 1.0, [100_000, 100_000, 100_000], m),
            Err(GridError::TooLarge { .. })
        ));
        assert!(matches!(
            Grid::from_parts([0.0; 3], 1.0, [1, 1, 1], vec![false], vec![0], vec![m]),
            Err(GridError::NoActiveCube)
        ));
        assert!(matches!(
            Grid::from_parts([0.0; 3], 1.0, [1, 1, 1], vec![true], vec![3], vec![m]),
            Err(GridError::MaterialId { .. })
        ));
    }
}
