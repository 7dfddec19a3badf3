//! Element-wise loops of the multigrid levels over contiguous slices.
//!
//! A level's cells are listed in increasing padded index; a **span** is a
//! maximal range of consecutive cells and a **run** a range of consecutive
//! cells with one template (as in [`crate::kernel::fast`]). Loops over the
//! spans visit exactly the cells, as plain slice loops that the compiler
//! vectorises, instead of a gather through the cell index list; the
//! centre-block updates loop over the runs, where the inverse block is the
//! same for every node. Padding separates the x-rows of a lattice, so a
//! span never leaves its row: the transfers ([`super::transfer`]) use
//! that to walk the rows of both levels.

// Component loops (`for a in 0..3`) index several arrays at once.
#![allow(clippy::needless_range_loop)]

use crate::field::Field3;
use crate::kernel::Mask;
use crate::kernel::fast::Plan;
use crate::real::Real;

/// The spans and runs of a level's cells.
#[derive(Debug, Clone, Default)]
pub(crate) struct Layout {
    /// `[first, last + 1]` padded node of every span, in cell order.
    pub spans: Vec<[u32; 2]>,
    /// `[first, last + 1, template]` of every run, in cell order.
    pub runs: Vec<[u32; 3]>,
}

impl Layout {
    /// The layout of the cells of `plan` (the level's fast-kernel plan,
    /// which finds the spans and runs once), with template ids `tpl`.
    pub(crate) fn new(plan: &Plan, tpl: &[u32]) -> Self {
        let spans = plan
            .node_spans()
            .map(|r| [r.start as u32, r.end as u32])
            .collect();
        let runs = plan
            .node_runs()
            .map(|r| [r.start as u32, r.end as u32, tpl[r.start]])
            .collect();
        Self { spans, runs }
    }

    /// The spans as ranges.
    #[inline]
    pub(crate) fn spans(&self) -> impl Iterator<Item = std::ops::Range<usize>> + '_ {
        self.spans.iter().map(|s| s[0] as usize..s[1] as usize)
    }
}

/// `y = x` on the cells.
pub(crate) fn copy<T: Real>(lay: &Layout, x: &Field3<T>, y: &mut Field3<T>) {
    for r in lay.spans() {
        for a in 0..3 {
            y.c[a][r.clone()].copy_from_slice(&x.c[a][r.clone()]);
        }
    }
}

/// `x = 0` on the cells.
pub(crate) fn zero<T: Real>(lay: &Layout, x: &mut Field3<T>) {
    for r in lay.spans() {
        for a in 0..3 {
            x.c[a][r.clone()].fill(T::zero());
        }
    }
}

/// `y += alpha x` on the cells.
pub(crate) fn axpy<T: Real>(lay: &Layout, alpha: T, x: &Field3<T>, y: &mut Field3<T>) {
    for r in lay.spans() {
        for a in 0..3 {
            for (yv, &xv) in y.c[a][r.clone()].iter_mut().zip(&x.c[a][r.clone()]) {
                *yv += alpha * xv;
            }
        }
    }
}

/// The conjugate-gradient update on the cells, in one pass:
/// `u += alpha p` and `r = r_old - alpha q`.
pub(crate) fn cg_update<T: Real>(
    lay: &Layout,
    alpha: T,
    p: &Field3<T>,
    q: &Field3<T>,
    u: &mut Field3<T>,
    r_old: &Field3<T>,
    r: &mut Field3<T>,
) {
    for s in lay.spans() {
        for a in 0..3 {
            let us = &mut u.c[a][s.clone()];
            for (uv, &pv) in us.iter_mut().zip(&p.c[a][s.clone()]) {
                *uv += alpha * pv;
            }
            let rs = &mut r.c[a][s.clone()];
            for ((rv, &ov), &qv) in rs
                .iter_mut()
                .zip(&r_old.c[a][s.clone()])
                .zip(&q.c[a][s.clone()])
            {
                *rv = ov - alpha * qv;
            }
        }
    }
}

/// `sum x . y` and `sum x . z` over the cells in one pass, in f64.
pub(crate) fn dot2<T: Real>(
    lay: &Layout,
    x: &Field3<T>,
    y: &Field3<T>,
    z: &Field3<T>,
) -> (f64, f64) {
    let (mut xy, mut xz) = (0.0f64, 0.0f64);
    for r in lay.spans() {
        for a in 0..3 {
            let xs = &x.c[a][r.clone()];
            let ys = &y.c[a][r.clone()];
            let zs = &z.c[a][r.clone()];
            let (mut sy, mut sz) = ([0.0f64; 4], [0.0f64; 4]);
            let mut i = 0;
            while i + 4 <= xs.len() {
                for l in 0..4 {
                    let xv = xs[i + l].to_f64x();
                    sy[l] += xv * ys[i + l].to_f64x();
                    sz[l] += xv * zs[i + l].to_f64x();
                }
                i += 4;
            }
            for j in i..xs.len() {
                let xv = xs[j].to_f64x();
                sy[0] += xv * ys[j].to_f64x();
                sz[0] += xv * zs[j].to_f64x();
            }
            xy += (sy[0] + sy[1]) + (sy[2] + sy[3]);
            xz += (sz[0] + sz[1]) + (sz[2] + sz[3]);
        }
    }
    (xy, xz)
}

/// `p = z + beta p` on the free components of the cells, zero at the fixed
/// ones (`fixed` the constraint masks of the moment); returns `sum r . p`
/// of the new `p`, in f64, from the same pass.
pub(crate) fn xpby_masked_dot<T: Real>(
    lay: &Layout,
    fixed: &[Mask],
    z: &Field3<T>,
    beta: T,
    p: &mut Field3<T>,
    r: &Field3<T>,
) -> f64 {
    let mut rp = 0.0f64;
    for s in lay.spans() {
        let m = &fixed[s.clone()];
        for a in 0..3 {
            let bit = 1 << a;
            let mut acc = [0.0f64; 4];
            let ps = &mut p.c[a][s.clone()];
            let zs = &z.c[a][s.clone()];
            let rs = &r.c[a][s.clone()];
            for (i, ((pv, &zv), &mv)) in ps.iter_mut().zip(zs).zip(m).enumerate() {
                let v = zv + beta * *pv;
                let v = if mv & bit != 0 { T::zero() } else { v };
                *pv = v;
                acc[i % 4] += v.to_f64x() * rs[i].to_f64x();
            }
            rp += (acc[0] + acc[1]) + (acc[2] + acc[3]);
        }
    }
    rp
}

/// The fused smoothing update on the cells, with `s = D^-1 t` (masked: the
/// inverse centre block of a free cell, the scalar inverse diagonal of the
/// free components of a partly fixed one, zero at fixed components):
/// `d = c1 d + c2 s` (`d` is not read when `c1` is zero, and not written
/// unless `store`: the last step of a smoother needs no direction), then
/// `x = d` if `assign`, else `x += d`.
#[allow(clippy::too_many_arguments)]
pub(crate) fn smooth_update<T: Real>(
    lay: &Layout,
    block_inv: &[[T; 9]],
    diag_inv: &[[T; 3]],
    fixed: &[Mask],
    c1: T,
    c2: T,
    t: &Field3<T>,
    d: &mut Field3<T>,
    x: &mut Field3<T>,
    assign: bool,
    store: bool,
) {
    let a = (lay, block_inv, diag_inv, fixed, c1, c2, t, d, x);
    match (c1 != T::zero(), assign, store) {
        (false, false, false) => update_runs::<T, false, false, false>(a),
        (false, false, true) => update_runs::<T, false, false, true>(a),
        (false, true, false) => update_runs::<T, false, true, false>(a),
        (false, true, true) => update_runs::<T, false, true, true>(a),
        (true, false, false) => update_runs::<T, true, false, false>(a),
        (true, false, true) => update_runs::<T, true, false, true>(a),
        (true, true, false) => update_runs::<T, true, true, false>(a),
        (true, true, true) => update_runs::<T, true, true, true>(a),
    }
}

/// The arguments of [`update_runs`].
type UpdateArgs<'a, 'b, T> = (
    &'a Layout,
    &'a [[T; 9]],
    &'a [[T; 3]],
    &'a [Mask],
    T,
    T,
    &'a Field3<T>,
    &'b mut Field3<T>,
    &'b mut Field3<T>,
);

/// [`smooth_update`] with its three switches as constants: runs without a
/// fixed component take the block as three slice loops (vectorised), the
/// others the masked per-cell formula.
#[inline(always)]
fn update_runs<T: Real, const KEEP: bool, const ASSIGN: bool, const STORE: bool>(
    args: UpdateArgs<'_, '_, T>,
) {
    let (lay, block_inv, diag_inv, fixed, c1, c2, t, d, x) = args;
    let step = |dv: &mut T, xv: &mut T, s: T| {
        let v = if KEEP { c1 * *dv + c2 * s } else { c2 * s };
        if STORE {
            *dv = v;
        }
        *xv = if ASSIGN { v } else { *xv + v };
    };
    for run in &lay.runs {
        let (lo, hi, tp) = (run[0] as usize, run[1] as usize, run[2] as usize);
        let bi = &block_inv[tp];
        if fixed[lo..hi].iter().all(|&m| m == 0) {
            let (t0, t1, t2) = (&t.c[0][lo..hi], &t.c[1][lo..hi], &t.c[2][lo..hi]);
            for a in 0..3 {
                let (b0, b1, b2) = (bi[3 * a], bi[3 * a + 1], bi[3 * a + 2]);
                let ds = &mut d.c[a][lo..hi];
                let xs = &mut x.c[a][lo..hi];
                for i in 0..ds.len() {
                    let s = b0 * t0[i] + b1 * t1[i] + b2 * t2[i];
                    step(&mut ds[i], &mut xs[i], s);
                }
            }
            continue;
        }
        let di = &diag_inv[tp];
        for p in lo..hi {
            let m = fixed[p];
            let rv = [t.c[0][p], t.c[1][p], t.c[2][p]];
            for a in 0..3 {
                let s = if m == 0 {
                    bi[3 * a] * rv[0] + bi[3 * a + 1] * rv[1] + bi[3 * a + 2] * rv[2]
                } else if m & (1 << a) != 0 {
                    T::zero()
                } else {
                    di[a] * rv[a]
                };
                let (dv, xv) = (&mut d.c[a][p], &mut x.c[a][p]);
                step(dv, xv, s);
            }
        }
    }
}
