//! The reference kernels: the straightforward loops over cells, neighbours
//! and 3x3 blocks that every faster kernel is tested against (the oracle of
//! [`super::fast`]).
//!
//! A template table entry is 243 values: 27 neighbour blocks of 3x3, block
//! `o` at `9 o`, row-major. All kernels touch only the listed cells; padding
//! and non-cell nodes read as zero and are never written.

// Component loops (`for a in 0..3`) index several arrays at once, as the
// formulas do.
#![allow(clippy::needless_range_loop)]

use crate::field::{Field3, FieldSliceMut};
use crate::real::Real;
use crate::template::NEIGHBOURS;

/// Values in one template table entry (27 blocks of 3x3).
pub const TEMPLATE_LEN: usize = NEIGHBOURS * 9;

/// Component bits of a constraint mask: x = 1, y = 2, z = 4.
pub type Mask = u8;

/// What the kernels need to know about the operator.
#[derive(Clone, Copy)]
pub struct Operator<'a, T> {
    /// Template table.
    pub table: &'a [[T; TEMPLATE_LEN]],
    /// Template id per padded node.
    pub tpl: &'a [u32],
    /// Neighbour offsets.
    pub offsets: &'a [isize; NEIGHBOURS],
    /// Cells to compute.
    pub cells: &'a [u32],
}

impl<'a, T> Operator<'a, T> {
    /// The operator of `table` with template ids `tpl` over `lattice`'s
    /// cells and neighbour offsets.
    pub fn new(
        table: &'a [[T; TEMPLATE_LEN]],
        tpl: &'a [u32],
        lattice: &'a crate::lattice::Lattice,
    ) -> Self {
        Self {
            table,
            tpl,
            offsets: &lattice.offsets,
            cells: &lattice.cells,
        }
    }

    /// The same cells, ids and offsets with another template table (of
    /// another precision, or the elastic part alone).
    pub fn with_table<'b, U>(&self, table: &'b [[U; TEMPLATE_LEN]]) -> Operator<'b, U>
    where
        'a: 'b,
    {
        Operator {
            table,
            tpl: self.tpl,
            offsets: self.offsets,
            cells: self.cells,
        }
    }
}

/// `(A x)_p` at one cell.
#[inline(always)]
pub fn apply_at<T: Real>(op: &Operator<'_, T>, x: &Field3<T>, p: usize) -> [T; 3] {
    let t = &op.table[op.tpl[p] as usize];
    let (xs, ys, zs) = (&x.c[0], &x.c[1], &x.c[2]);
    let mut acc = [T::zero(); 3];
    for (o, &off) in op.offsets.iter().enumerate() {
        let j = (p as isize + off) as usize;
        let (a, b, c) = (xs[j], ys[j], zs[j]);
        let blk = &t[9 * o..9 * o + 9];
        acc[0] += blk[0] * a + blk[1] * b + blk[2] * c;
        acc[1] += blk[3] * a + blk[4] * b + blk[5] * c;
        acc[2] += blk[6] * a + blk[7] * b + blk[8] * c;
    }
    acc
}

/// `out = A x` on the cells, with rows of fixed components set to zero.
pub fn apply_masked<T: Real>(
    op: &Operator<'_, T>,
    fixed: &[Mask],
    x: &Field3<T>,
    out: &mut Field3<T>,
) {
    for &p in op.cells {
        let p = p as usize;
        let v = apply_at(op, x, p);
        let m = fixed[p];
        for a in 0..3 {
            out.c[a][p] = if m & (1 << a) != 0 { T::zero() } else { v[a] };
        }
    }
}

/// `r = b - A x` on the cells, zero at fixed components; returns
/// `||r||^2` accumulated in f64.
pub fn residual<T: Real>(
    op: &Operator<'_, T>,
    fixed: &[Mask],
    b: &Field3<T>,
    x: &Field3<T>,
    r: &mut Field3<T>,
) -> f64 {
    let mut s = 0.0;
    for &p in op.cells {
        let p = p as usize;
        let v = apply_at(op, x, p);
        let m = fixed[p];
        for a in 0..3 {
            let ra = if m & (1 << a) != 0 {
                T::zero()
            } else {
                b.c[a][p] - v[a]
            };
            r.c[a][p] = ra;
            s += ra.to_f64x() * ra.to_f64x();
        }
    }
    s
}

/// The preconditioner of the CNN cell update: `z = D^-1 r`, with `D` the 3x3
/// centre block (`block_inv` per template) at unconstrained cells, and the
/// scalar diagonal on the free components of partly fixed cells.
pub fn precondition<T: Real>(
    cells: &[u32],
    tpl: &[u32],
    block_inv: &[[T; 9]],
    diag_inv: &[[T; 3]],
    fixed: &[Mask],
    r: &Field3<T>,
    z: &mut Field3<T>,
) {
    for &p in cells {
        let p = p as usize;
        let t = tpl[p] as usize;
        let m = fixed[p];
        let rv = [r.c[0][p], r.c[1][p], r.c[2][p]];
        if m == 0 {
            let bi = &block_inv[t];
            for a in 0..3 {
                z.c[a][p] = bi[3 * a] * rv[0] + bi[3 * a + 1] * rv[1] + bi[3 * a + 2] * rv[2];
            }
        } else {
            for a in 0..3 {
                z.c[a][p] = if m & (1 << a) != 0 {
                    T::zero()
                } else {
                    diag_inv[t][a] * rv[a]
                };
            }
        }
    }
}

/// `sum x . y` over the cells, in f64.
pub fn dot<T: Real>(cells: &[u32], x: &Field3<T>, y: &Field3<T>) -> f64 {
    let mut s = 0.0;
    for &p in cells {
        let p = p as usize;
        for a in 0..3 {
            s += x.c[a][p].to_f64x() * y.c[a][p].to_f64x();
        }
    }
    s
}

/// `y += alpha x` over the cells.
pub fn axpy<T: Real>(cells: &[u32], alpha: T, x: &Field3<T>, y: &mut Field3<T>) {
    for &p in cells {
        let p = p as usize;
        for a in 0..3 {
            y.c[a][p] += alpha * x.c[a][p];
        }
    }
}

/// `p = z + beta p` over the cells.
pub fn xpby<T: Real>(cells: &[u32], z: &Field3<T>, beta: T, p: &mut Field3<T>) {
    for &q in cells {
        let q = q as usize;
        for a in 0..3 {
            p.c[a][q] = z.c[a][q] + beta * p.c[a][q];
        }
    }
}

/// Everything one plain CNN sweep reads besides the state: the operator
/// (its `cells` are the cells to update), the cell-update preconditioner,
/// the constraint masks, the bias, the damping `omega` and the saturation
/// scale `s` (m). Get the static one from [`crate::Cnn::static_sweep`].
#[derive(Clone, Copy)]
pub struct Sweep<'a, T> {
    /// Operator; its `cells` are the cells this sweep updates.
    pub op: Operator<'a, T>,
    /// Inverse centre block per template.
    pub block_inv: &'a [[T; 9]],
    /// Inverse scalar diagonal per template (partly fixed cells).
    pub diag_inv: &'a [[T; 3]],
    /// Constraint mask per padded node.
    pub fixed: &'a [Mask],
    /// Right-hand side (N) per padded node.
    pub bias: &'a Field3<T>,
    /// Pseudo-time step of the cell equation.
    pub omega: T,
    /// Output saturation: `|u| <= scale` per component (m).
    pub scale: T,
}

impl<'a, T: Copy> Sweep<'a, T> {
    /// The same sweep restricted to `cells` (a contiguous run of the full
    /// cell list, e.g. one worker's half).
    pub fn with_cells(&self, cells: &'a [u32]) -> Self {
        Self {
            op: Operator { cells, ..self.op },
            ..*self
        }
    }
}

/// One synchronous CNN sweep over the cells of `s.op`: the residual
/// `r = b - K u` and the cell update with output saturation,
/// `out_p = sat(u_p + omega D_p^-1 r_p)`, written to `out` (which must
/// cover the padded range of those cells). Reads `u` only, so disjoint
/// ranges can run concurrently into disjoint parts of `out` (double
/// buffering). Fixed components are copied from `u`. Returns `||r||^2`
/// over these cells, in f64.
///
/// # Panics
/// If `out` does not cover a listed cell.
pub fn sweep_range<T: Real>(s: &Sweep<'_, T>, u: &Field3<T>, out: FieldSliceMut<'_, T>) -> f64 {
    let FieldSliceMut {
        c: [ox, oy, oz],
        base,
    } = out;
    let mut rr = 0.0;
    for &p in s.op.cells {
        let p = p as usize;
        let v = apply_at(&s.op, u, p);
        let m = s.fixed[p];
        let t = s.op.tpl[p] as usize;
        let mut r = [T::zero(); 3];
        for a in 0..3 {
            if m & (1 << a) == 0 {
                r[a] = s.bias.c[a][p] - v[a];
                rr += r[a].to_f64x() * r[a].to_f64x();
            }
        }
        let z = if m == 0 {
            let bi = &s.block_inv[t];
            std::array::from_fn(|a| bi[3 * a] * r[0] + bi[3 * a + 1] * r[1] + bi[3 * a + 2] * r[2])
        } else {
            let d = &s.diag_inv[t];
            [d[0] * r[0], d[1] * r[1], d[2] * r[2]]
        };
        let q = p - base;
        let out = [&mut ox[q], &mut oy[q], &mut oz[q]];
        for (a, o) in out.into_iter().enumerate() {
            let x = u.c[a][p] + s.omega * z[a];
            *o = x.max(-s.scale).min(s.scale);
        }
    }
    rr
}
