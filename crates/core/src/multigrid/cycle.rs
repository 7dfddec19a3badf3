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

use crate::exec::Executor;
use crate::field::Field3;
use crate::real::Real;

use super::dense::DenseCholesky;
use super::elementwise::{self, Layout};
use super::hierarchy::{Hierarchy, Level, Smoother};
use super::transfer::{prolong_add_rows, restrict_rows};
use super::view::{View, WorkCount};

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

/// One V-cycle from the fine level `fine` (borrowed from the network):
/// `x ~ A^-1 b` from a zero correction, with the coarse levels of `h`.
/// `t`, `d` are fine scratch. Counts its applications in `count`.
#[allow(clippy::too_many_arguments)]
pub(crate) fn vcycle_fine<T: Real>(
    h: &mut Hierarchy<T>,
    fine: &View<'_, T>,
    b: &Field3<T>,
    x: &mut Field3<T>,
    t: &mut Field3<T>,
    d: &mut Field3<T>,
    count: &mut WorkCount,
) {
    let Hierarchy {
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
