//! The padded node lattice the kernels run on.
//!
//! The grid's nodes are embedded in a lattice with one extra layer of
//! (never active) nodes on every side, so that every cell has all 26
//! neighbours in memory and a neighbour is a constant offset away: kernels
//! need no bounds checks and no special cases at the model's edge.

use crate::grid::Grid;
use crate::template::{NEIGHBOURS, index_offset};

/// Padded lattice layout and the list of cells.
#[derive(Debug, Clone)]
pub struct Lattice {
    /// Grid node counts (unpadded).
    pub grid_nodes: [usize; 3],
    /// Padded node counts (`grid_nodes + 2`).
    pub dims: [usize; 3],
    /// Linear offset of each of the 27 template neighbours.
    pub offsets: [isize; NEIGHBOURS],
    /// Padded index of every cell, in lattice (x-fastest) order.
    pub cells: Vec<u32>,
}

impl Lattice {
    /// The layout of `grid`.
    pub fn new(grid: &Grid) -> Self {
        let g = grid.nodes();
        let dims = [g[0] + 2, g[1] + 2, g[2] + 2];
        let mut offsets = [0isize; NEIGHBOURS];
        for (o, off) in offsets.iter_mut().enumerate() {
            let d = index_offset(o);
            *off = d[0] as isize
                + dims[0] as isize * (d[1] as isize + dims[1] as isize * d[2] as isize);
        }
        let mut lat = Self {
            grid_nodes: g,
            dims,
            offsets,
            cells: Vec::new(),
        };
        let mut cells = Vec::with_capacity(grid.node_count());
        for k in 0..g[2] {
            for j in 0..g[1] {
                for i in 0..g[0] {
                    if grid.is_cell(i, j, k) {
                        cells.push(lat.padded_ijk(i, j, k) as u32);
                    }
                }
            }
        }
        lat.cells = cells;
        lat
    }

    /// Number of padded nodes.
    pub fn len(&self) -> usize {
        self.dims.iter().product()
    }

    /// Whether the lattice is empty (never, for a valid grid).
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Padded index of grid node `(i, j, k)`.
    #[inline]
    pub fn padded_ijk(&self, i: usize, j: usize, k: usize) -> usize {
        (i + 1) + self.dims[0] * ((j + 1) + self.dims[1] * (k + 1))
    }

    /// Padded index of a grid node's linear index.
    #[inline]
    pub fn padded(&self, grid_node: usize) -> usize {
        let g = self.grid_nodes;
        let (i, j, k) = (
            grid_node % g[0],
            (grid_node / g[0]) % g[1],
            grid_node / (g[0] * g[1]),
        );
        self.padded_ijk(i, j, k)
    }

    /// Grid node `(i, j, k)` of a padded index (which must not be padding).
    #[inline]
    pub fn grid_ijk(&self, padded: usize) -> [usize; 3] {
        let d = self.dims;
        [
            padded % d[0] - 1,
            (padded / d[0]) % d[1] - 1,
            padded / (d[0] * d[1]) - 1,
        ]
    }
}
