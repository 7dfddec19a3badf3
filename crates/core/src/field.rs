//! Vector fields over the node lattice, stored as a struct of arrays.
//!
//! One contiguous array per component (`x`, `y`, `z`) so that kernels can
//! stream a component with unit stride (SIMD across consecutive nodes).

use crate::real::Real;

/// A 3-component field, one value per padded lattice node.
#[derive(Debug, Clone, PartialEq)]
pub struct Field3<T> {
    /// The components: `c[0]` is x, `c[1]` is y, `c[2]` is z.
    pub c: [Vec<T>; 3],
}

impl<T: Real> Field3<T> {
    /// A zero field of `n` nodes.
    pub fn zeros(n: usize) -> Self {
        Self {
            c: [vec![T::zero(); n], vec![T::zero(); n], vec![T::zero(); n]],
        }
    }
    /// Number of nodes.
    pub fn len(&self) -> usize {
        self.c[0].len()
    }
    /// Whether the field has no node.
    pub fn is_empty(&self) -> bool {
        self.c[0].is_empty()
    }
    /// The vector at node `i`.
    #[inline]
    pub fn get(&self, i: usize) -> [T; 3] {
        [self.c[0][i], self.c[1][i], self.c[2][i]]
    }
    /// Sets the vector at node `i`.
    #[inline]
    pub fn set(&mut self, i: usize, v: [T; 3]) {
        self.c[0][i] = v[0];
        self.c[1][i] = v[1];
        self.c[2][i] = v[2];
    }
    /// Sets every value to zero (no allocation).
    pub fn fill_zero(&mut self) {
        for c in &mut self.c {
            c.iter_mut().for_each(|x| *x = T::zero());
        }
    }
    /// Copies `other` into `self` (same length, no allocation).
    pub fn copy_from(&mut self, other: &Self) {
        for a in 0..3 {
            self.c[a].copy_from_slice(&other.c[a]);
        }
    }
    /// Whether every value is finite.
    pub fn all_finite(&self) -> bool {
        self.c.iter().all(|c| c.iter().all(|x| x.is_finite()))
    }
}
