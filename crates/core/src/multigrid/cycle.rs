//! Smoothers, the V-cycle and the coarsest-level direct solve.
//!
//! # The V-cycle
//!
//! On level `l` with operator `A_l`, right-hand side `b_l` and a zero
//! initial correction, one V(nu1, nu2)-cycle is
//!
//! ```text
//! x  <- S^nu1 (b)                       pre-smoothing from x = 0
//! r  <- b - A_l x
//! b_(l+1) <- R r,  x_(l+1) <- V_(l+1)(b_(l+1))   (direct solve on the coarsest)
//! x  <- x + P x_(l+1)
//! x  <- S^nu2 (x; b)                    post-smoothing
//! ```
//!
//! The smoother `S` is either the network's own cell update, damped
//! block Jacobi `x <- x + omega D^-1 (b - A x)` with `omega = w / lambda_max`
//! (`lambda_max` the largest eigenvalue of `D^-1 A`, estimated per level),
//! or the same update accelerated by Chebyshev polynomials on the upper part
//! `[alpha lambda_max, beta lambda_max]` of the spectrum, where the
//! smoother has to act. Both are polynomials in `D^-1 A` with fixed
//! coefficients, so the cycle is a fixed symmetric linear operator when
//! `nu1 = nu2`: a valid preconditioner for conjugate gradients.

// Component loops (`for a in 0..3`) index several arrays at once.
#![allow(clippy::needless_range_loop)]

use std::any::Any;

use crate::exec::Executor;
use crate::field::Field3;
use crate::kernel::fast::Plan;
use crate::kernel::{self, Mask, Operator, TEMPLATE_LEN};
use crate::lattice::Lattice;
use crate::real::Real;

use super::MgError;
use super::elementwise::{self, Layout};
use super::hierarchy::{Level, MAX_DENSE_UNKNOWNS};
use super::transfer::{prolong_add_rows, restrict_rows};

/// The smoother of the multigrid levels.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Smoother {
    /// Damped block Jacobi (the CNN cell update) with
    /// `omega = omega_factor / lambda_max(D^-1 A)`.
    Jacobi {
        /// The damping relative to `1 / lambda_max`; below 2 for
        /// convergence, about 4/3 for the best smoothing.
        omega_factor: f64,
    },
    /// Chebyshev-accelerated block Jacobi on the interval
    /// `[lower * lambda_max, upper * lambda_max]`; each smoothing step is
    /// one Chebyshev step (one operator application).
    Chebyshev {
        /// Lower end of the smoothed interval relative to `lambda_max`.
        lower: f64,
        /// Upper end relative to `lambda_max` (a margin over the estimate).
        upper: f64,
    },
}

impl Default for Smoother {
    fn default() -> Self {
        Smoother::Chebyshev {
            lower: 0.1,
            upper: 1.1,
        }
    }
}

/// What the kernels need of one level: operator, constraints, the inverse
/// centre blocks of the cell update; and, for f32, the fast kernels' plan
/// and executor ([`crate::kernel::fast`]), used when `plan` is given.
#[derive(Clone, Copy)]
pub(crate) struct View<'a, T> {
    pub op: Operator<'a, T>,
    /// The same table as `op.table`, as its `Vec` (for the f32 fast path).
    pub table: &'a Vec<[T; TEMPLATE_LEN]>,
    pub lattice: &'a Lattice,
    pub fixed: &'a [Mask],
    pub block_inv: &'a Vec<[T; 9]>,
    pub diag_inv: &'a Vec<[T; 3]>,
    /// The fast kernels' plan of this level, if they are to be used.
    pub plan: Option<&'a Plan>,
    /// Who runs the fast kernels' chunks.
    pub exec: &'a dyn Executor,
}

/// The f32 view of a field when `T` is f32.
#[inline]
fn f32_ref<T: Real>(x: &Field3<T>) -> Option<&Field3<f32>> {
    (x as &dyn Any).downcast_ref::<Field3<f32>>()
}

/// The f32 view of a field when `T` is f32.
#[inline]
fn f32_mut<T: Real>(x: &mut Field3<T>) -> Option<&mut Field3<f32>> {
    (x as &mut dyn Any).downcast_mut::<Field3<f32>>()
}

impl<'a, T: Real> View<'a, T> {
    /// The plan and the f32 operator when the fast path applies.
    #[inline]
    fn fast(&self) -> Option<(&'a Plan, Operator<'a, f32>)> {
        let plan = self.plan?;
        let table = (self.table as &dyn Any).downcast_ref::<Vec<[f32; TEMPLATE_LEN]>>()?;
        Some((plan, self.op.with_table(table)))
    }

    /// `z = D^-1 r` (masked).
    #[inline]
    pub(crate) fn precondition(&self, r: &Field3<T>, z: &mut Field3<T>) {
        if let Some((plan, _)) = self.fast() {
            let bi = (self.block_inv as &dyn Any).downcast_ref::<Vec<[f32; 9]>>();
            let di = (self.diag_inv as &dyn Any).downcast_ref::<Vec<[f32; 3]>>();
            if let (Some(bi), Some(di), Some(r)) = (bi, di, f32_ref(r)) {
                let z = f32_mut(z).expect("same type as r");
                plan.precondition(self.op.tpl, bi, di, self.fixed, r, z, self.exec);
                return;
            }
        }
        kernel::precondition(
            self.op.cells,
            self.op.tpl,
            self.block_inv,
            self.diag_inv,
            self.fixed,
            r,
            z,
        );
    }
    /// `t <- D^-1 t` (masked), in place: the same cell update as
    /// [`View::precondition`].
    pub(crate) fn precondition_in_place(&self, t: &mut Field3<T>) {
        for &p in self.op.cells {
            let p = p as usize;
            let tp = self.op.tpl[p] as usize;
            let m = self.fixed[p];
            let rv = [t.c[0][p], t.c[1][p], t.c[2][p]];
            if m == 0 {
                let bi = &self.block_inv[tp];
                for a in 0..3 {
                    t.c[a][p] = bi[3 * a] * rv[0] + bi[3 * a + 1] * rv[1] + bi[3 * a + 2] * rv[2];
                }
            } else {
                for a in 0..3 {
                    t.c[a][p] = if m & (1 << a) != 0 {
                        T::zero()
                    } else {
                        self.diag_inv[tp][a] * rv[a]
                    };
                }
            }
        }
    }
    /// `r = b - A x` (masked), returns `||r||^2`.
    #[inline]
    pub(crate) fn residual(&self, b: &Field3<T>, x: &Field3<T>, r: &mut Field3<T>) -> f64 {
        if let (Some((plan, op)), Some(b), Some(x)) = (self.fast(), f32_ref(b), f32_ref(x)) {
            let r = f32_mut(r).expect("same type as b");
            return plan.residual(&op, self.fixed, b, x, r, self.exec);
        }
        kernel::residual(&self.op, self.fixed, b, x, r)
    }
    /// `out = A x` (masked rows).
    #[inline]
    pub(crate) fn apply(&self, x: &Field3<T>, out: &mut Field3<T>) {
        if let (Some((plan, op)), Some(x)) = (self.fast(), f32_ref(x)) {
            let out = f32_mut(out).expect("same type as x");
            plan.apply_masked(&op, self.fixed, x, out, self.exec);
            return;
        }
        kernel::apply_masked(&self.op, self.fixed, x, out);
    }
    /// `sum x . y` over the cells, in f64 (the fast kernels' chunked
    /// reduction for f32).
    #[inline]
    pub(crate) fn dot(&self, x: &Field3<T>, y: &Field3<T>) -> f64 {
        if let (Some((plan, _)), Some(x), Some(y)) = (self.fast(), f32_ref(x), f32_ref(y)) {
            return plan.dot(x, y, self.exec);
        }
        kernel::dot(self.op.cells, x, y)
    }
    /// `out = A x` (masked rows) and `x . out`, in one pass on the fast
    /// path.
    #[inline]
    pub(crate) fn apply_dot(&self, x: &Field3<T>, out: &mut Field3<T>) -> f64 {
        if let (Some((plan, op)), Some(x)) = (self.fast(), f32_ref(x)) {
            let out = f32_mut(out).expect("same type as x");
            return plan.apply_dot(&op, self.fixed, x, out, self.exec);
        }
        kernel::apply_masked(&self.op, self.fixed, x, out);
        kernel::dot(self.op.cells, x, out)
    }
    /// Number of cells.
    pub(crate) fn cells(&self) -> usize {
        self.op.cells.len()
    }
}

/// Counts operator applications per level during a cycle.
#[derive(Debug, Clone, Default)]
pub(crate) struct WorkCount {
    /// Cells times applications, summed over levels.
    pub cell_applies: f64,
    /// Dense solves done.
    pub dense_solves: usize,
}

/// `steps` smoothing steps on `A x = b` starting from `x` (or from zero if
/// `from_zero`, which saves the first residual). `t`, `d` are scratch.
/// The element-wise work runs over the spans and runs of `lay` (the
/// level's cells): each step is one residual (the fast kernels where the
/// view has a plan) and one fused pass `d = c1 d + c2 D^-1 r; x += d`.
#[allow(clippy::too_many_arguments)]
pub(crate) fn smooth<T: Real>(
    v: &View<'_, T>,
    lay: &Layout,
    smoother: Smoother,
    lambda_max: f64,
    steps: usize,
    from_zero: bool,
    b: &Field3<T>,
    x: &mut Field3<T>,
    t: &mut Field3<T>,
    d: &mut Field3<T>,
    count: &mut WorkCount,
) {
    if steps == 0 {
        return;
    }
    // Step `s` of `steps`: the last one leaves no direction for a next.
    let update = |s: usize,
                  c1: f64,
                  c2: f64,
                  t: &Field3<T>,
                  d: &mut Field3<T>,
                  x: &mut Field3<T>,
                  assign| {
        elementwise::smooth_update(
            lay,
            v.block_inv,
            v.diag_inv,
            v.fixed,
            T::of(c1),
            T::of(c2),
            t,
            d,
            x,
            assign,
            s + 1 < steps,
        );
    };
    match smoother {
        Smoother::Jacobi { omega_factor } => {
            let omega = omega_factor / lambda_max;
            for s in 0..steps {
                if s == 0 && from_zero {
                    // x = omega D^-1 b
                    update(s, 0.0, omega, b, d, x, true);
                    continue;
                }
                v.residual(b, x, t);
                count.cell_applies += v.cells() as f64;
                update(s, 0.0, omega, t, d, x, false);
            }
        }
        Smoother::Chebyshev { lower, upper } => {
            // Saad, Iterative Methods, Alg. 12.1 with the preconditioner
            // D^-1: eigenvalues of D^-1 A in [lmin, lmax].
            let (lmin, lmax) = (lower * lambda_max, upper * lambda_max);
            let theta = 0.5 * (lmax + lmin);
            let delta = 0.5 * (lmax - lmin);
            let sigma = theta / delta;
            let mut rho = 1.0 / sigma;
            // d0 = D^-1 r0 / theta, x += d0
            if from_zero {
                update(0, 0.0, 1.0 / theta, b, d, x, true);
            } else {
                v.residual(b, x, t);
                count.cell_applies += v.cells() as f64;
                update(0, 0.0, 1.0 / theta, t, d, x, false);
            }
            for s in 1..steps {
                v.residual(b, x, t);
                count.cell_applies += v.cells() as f64;
                let rho_new = 1.0 / (2.0 * sigma - rho);
                // d = rho_new rho d + 2 rho_new / delta D^-1 r, x += d
                update(s, rho_new * rho, 2.0 * rho_new / delta, t, d, x, false);
                rho = rho_new;
            }
        }
    }
}

/// One V-cycle below the fine level: solves approximately
/// `A_l x_l = b_l` on `levels[0]` (its work `b` holds the right-hand
/// side, the correction is left in its work `x`), recursing on
/// `levels[1..]`; the last level is solved by `coarse`.
#[allow(clippy::too_many_arguments)]
pub(crate) fn vcycle_coarse<T: Real>(
    levels: &mut [Level<T>],
    coarse: &mut DenseCholesky,
    smoother: Smoother,
    pre: usize,
    post: usize,
    fast: bool,
    exec: &dyn Executor,
    count: &mut WorkCount,
) {
    let (first, rest) = levels.split_first_mut().expect("a level");
    let Level { ops, work } = first;
    if rest.is_empty() {
        coarse.solve(&work.b, &mut work.x);
        count.dense_solves += 1;
        return;
    }
    let v = ops.view(fast, exec);
    let lay = &ops.layout;
    smooth(
        &v,
        lay,
        smoother,
        ops.lambda_max,
        pre,
        true,
        &work.b,
        &mut work.x,
        &mut work.t,
        &mut work.d,
        count,
    );
    if pre == 0 {
        elementwise::zero(lay, &mut work.x);
        // r = b
        elementwise::copy(lay, &work.b, &mut work.t);
    } else {
        v.residual(&work.b, &work.x, &mut work.t);
        count.cell_applies += v.cells() as f64;
    }
    let next = &mut rest[0];
    restrict_rows(
        &ops.lattice,
        &next.ops.lattice,
        &next.ops.layout,
        &next.ops.fixed,
        &work.t,
        &mut next.work.b,
    );
    vcycle_coarse(rest, coarse, smoother, pre, post, fast, exec, count);
    let next = &rest[0];
    prolong_add_rows(
        &ops.lattice,
        lay,
        &ops.fixed,
        &next.ops.lattice,
        &next.work.x,
        &mut work.x,
    );
    smooth(
        &v,
        lay,
        smoother,
        ops.lambda_max,
        post,
        false,
        &work.b,
        &mut work.x,
        &mut work.t,
        &mut work.d,
        count,
    );
}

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

/// One V-cycle from the fine level `fine` (borrowed from the network):
/// `x ~ A^-1 b` from a zero correction, with the coarse levels of `h`.
/// `t`, `d` are fine scratch. Counts its applications in `count`.
#[allow(clippy::too_many_arguments)]
pub(crate) fn vcycle_fine<T: Real>(
    h: &mut super::Hierarchy<T>,
    fine: &View<'_, T>,
    b: &Field3<T>,
    x: &mut Field3<T>,
    t: &mut Field3<T>,
    d: &mut Field3<T>,
    count: &mut WorkCount,
) {
    let super::Hierarchy {
        levels,
        fine_lambda_max,
        fine_layout,
        coarse,
        opts,
        ..
    } = h;
    if levels.is_empty() {
        coarse.solve(b, x);
        count.dense_solves += 1;
        return;
    }
    let lay = &*fine_layout;
    let (pre, post, smoother) = (opts.pre_smooth, opts.post_smooth, opts.smoother);
    smooth(
        fine,
        lay,
        smoother,
        *fine_lambda_max,
        pre,
        true,
        b,
        x,
        t,
        d,
        count,
    );
    if pre == 0 {
        elementwise::zero(lay, x);
        elementwise::copy(lay, b, t);
    } else {
        fine.residual(b, x, t);
        count.cell_applies += fine.cells() as f64;
    }
    let next = &mut levels[0];
    restrict_rows(
        fine.lattice,
        &next.ops.lattice,
        &next.ops.layout,
        &next.ops.fixed,
        t,
        &mut next.work.b,
    );
    vcycle_coarse(
        levels,
        coarse,
        smoother,
        pre,
        post,
        fine.plan.is_some(),
        fine.exec,
        count,
    );
    prolong_add_rows(
        fine.lattice,
        lay,
        fine.fixed,
        &levels[0].ops.lattice,
        &levels[0].work.x,
        x,
    );
    smooth(
        fine,
        lay,
        smoother,
        *fine_lambda_max,
        post,
        false,
        b,
        x,
        t,
        d,
        count,
    );
}
