//! The coarsest level's direct solve: a dense Cholesky factor.

// Component loops (`for a in 0..3`) index several arrays at once.
#![allow(clippy::needless_range_loop)]

use crate::field::Field3;
use crate::kernel::{Mask, TEMPLATE_LEN};
use crate::lattice::Lattice;
use crate::real::Real;

use super::error::MgError;

/// Largest number of coarsest-level unknowns solved densely.
pub const MAX_DENSE_UNKNOWNS: usize = 4096;

/// Dense Cholesky factor of the coarsest level (f64), for its direct
/// solve. Pivots below `1e-10` of the largest diagonal entry (components of
/// the null space of a semidefinite coarse operator) are skipped: the
/// solve sets them to zero, which solves the consistent systems multigrid
/// hands down.
#[derive(Debug, Clone)]
pub(crate) struct DenseCholesky {
    /// Unknowns.
    pub n: usize,
    /// `(padded coarse node, component)` of every unknown.
    dofs: Vec<(u32, u8)>,
    /// Lower factor, row-major `n x n`.
    l: Vec<f64>,
    /// Whether the pivot of an unknown was skipped.
    null: Vec<bool>,
    /// Scratch of the solve (`n`), so that a solve does not allocate.
    y: Vec<f64>,
}

impl DenseCholesky {
    pub(crate) fn new(
        lat: &Lattice,
        tpl: &[u32],
        table: &[[f64; TEMPLATE_LEN]],
        fixed: &[Mask],
    ) -> Result<Self, MgError> {
        let mut index = vec![u32::MAX; lat.len() * 3];
        let mut dofs = Vec::new();
        for &p in &lat.cells {
            for a in 0..3 {
                if fixed[p as usize] & (1 << a) == 0 {
                    index[3 * p as usize + a] = dofs.len() as u32;
                    dofs.push((p, a as u8));
                }
            }
        }
        let n = dofs.len();
        if n > MAX_DENSE_UNKNOWNS {
            return Err(MgError::CoarseTooLarge {
                unknowns: n,
                limit: MAX_DENSE_UNKNOWNS,
            });
        }
        let mut m = vec![0.0f64; n * n];
        for (i, &(p, a)) in dofs.iter().enumerate() {
            let p = p as usize;
            let t = &table[tpl[p] as usize];
            for (o, &off) in lat.offsets.iter().enumerate() {
                let q = (p as isize + off) as usize;
                for b in 0..3 {
                    let j = index[3 * q + b];
                    if j != u32::MAX {
                        m[i * n + j as usize] += t[9 * o + 3 * a as usize + b];
                    }
                }
            }
        }
        let maxd = (0..n).map(|i| m[i * n + i]).fold(0.0f64, f64::max);
        let mut null = vec![false; n];
        for j in 0..n {
            let mut d = m[j * n + j];
            for k in 0..j {
                d -= m[j * n + k] * m[j * n + k];
            }
            if d <= 1e-10 * maxd {
                null[j] = true;
                for i in j..n {
                    m[i * n + j] = 0.0;
                }
                continue;
            }
            let d = d.sqrt();
            m[j * n + j] = d;
            for i in j + 1..n {
                let mut s = m[i * n + j];
                for k in 0..j {
                    s -= m[i * n + k] * m[j * n + k];
                }
                m[i * n + j] = s / d;
            }
        }
        // Keep the lower triangle only (the upper holds the input).
        for i in 0..n {
            for j in i + 1..n {
                m[i * n + j] = 0.0;
            }
        }
        Ok(Self {
            n,
            dofs,
            l: m,
            null,
            y: vec![0.0; n],
        })
    }

    /// `x = A^-1 b` on the coarsest level.
    pub(crate) fn solve<T: Real>(&mut self, b: &Field3<T>, x: &mut Field3<T>) {
        let n = self.n;
        let y = &mut self.y;
        for i in 0..n {
            if self.null[i] {
                continue;
            }
            let (p, a) = self.dofs[i];
            let mut s = b.c[a as usize][p as usize].to_f64x();
            let row = &self.l[i * n..i * n + i];
            for k in 0..i {
                s -= row[k] * y[k];
            }
            y[i] = s / self.l[i * n + i];
        }
        for i in (0..n).rev() {
            if self.null[i] {
                y[i] = 0.0;
                continue;
            }
            let mut s = y[i];
            for k in i + 1..n {
                s -= self.l[k * n + i] * y[k];
            }
            y[i] = s / self.l[i * n + i];
        }
        for (i, &(p, a)) in self.dofs.iter().enumerate() {
            x.c[a as usize][p as usize] = T::of(y[i]);
        }
    }
}
