//! The Krylov iterations of a relaxation, written once over a kernel
//! backend: [`cg`] (conjugate gradients) and [`bicgstab`] (for the
//! non-symmetric `fd` operators), each preconditioned by the cell update
//! `z = D^-1 r`, each restarting from the true residual when the recursive
//! one has drifted (f32) and the true one misses the tolerance.
//!
//! A backend ([`Kernels`]) is the network's operator, constraints, bias and
//! preconditioner with the vector operations over its cells: [`Reference`]
//! runs the portable loops of [`crate::kernel::reference`] in any
//! precision, [`Fast`] the chunked, vectorised passes of
//! [`crate::kernel::fast::Plan`] in f32 on the network's executor. The fused
//! passes of conjugate gradients ([`Kernels::apply_dot`],
//! [`Kernels::cg_update`], [`Kernels::residual_precondition`]) default to
//! their unfused steps; the fast backend fuses them, so that one iteration
//! reads each vector as few times as the algorithm allows.

use crate::exec::Executor;
use crate::field::Field3;
use crate::kernel::fast::Plan;
use crate::kernel::{self, Mask, Operator};
use crate::real::Real;

use super::{MAX_CG_RESTARTS, SolveOptions};
use crate::cnn::Work;

/// The operations of a preconditioned Krylov iteration over the cells of
/// one network. Every vector is zero at the fixed components after an
/// operation that writes it (`residual`, `apply`, `precondition`), so the
/// iterations move only the free ones.
pub(crate) trait Kernels<T: Real> {
    /// `r = b - K u` (zero at fixed components); returns `r . r`.
    fn residual(&self, u: &Field3<T>, r: &mut Field3<T>) -> f64;
    /// `z = D^-1 r`, the cell update.
    fn precondition(&self, r: &Field3<T>, z: &mut Field3<T>);
    /// `q = K p` (zero at fixed components).
    fn apply(&self, p: &Field3<T>, q: &mut Field3<T>);
    /// `x . y` over the cells.
    fn dot(&self, x: &Field3<T>, y: &Field3<T>) -> f64;
    /// `y += alpha x`.
    fn axpy(&self, alpha: f64, x: &Field3<T>, y: &mut Field3<T>);
    /// `p = z + beta p`.
    fn xpby(&self, z: &Field3<T>, beta: f64, p: &mut Field3<T>);

    /// `q = K p`; returns `p . q`.
    fn apply_dot(&self, p: &Field3<T>, q: &mut Field3<T>) -> f64 {
        self.apply(p, q);
        self.dot(p, q)
    }

    /// `r = b - K u`, `z = D^-1 r`, `p = z`; returns `(r . r, r . z)`.
    fn residual_precondition(
        &self,
        u: &Field3<T>,
        r: &mut Field3<T>,
        z: &mut Field3<T>,
        p: &mut Field3<T>,
    ) -> (f64, f64) {
        let rr = self.residual(u, r);
        self.precondition(r, z);
        p.copy_from(z);
        (rr, self.dot(r, z))
    }

    /// `u += alpha p`, `r -= alpha q`, `z = D^-1 r`; returns
    /// `(r . r, r . z)`.
    #[allow(clippy::too_many_arguments)]
    fn cg_update(
        &self,
        alpha: f64,
        p: &Field3<T>,
        q: &Field3<T>,
        u: &mut Field3<T>,
        r: &mut Field3<T>,
        z: &mut Field3<T>,
    ) -> (f64, f64) {
        self.axpy(alpha, p, u);
        self.axpy(-alpha, q, r);
        let rr = self.dot(r, r);
        self.precondition(r, z);
        (rr, self.dot(r, z))
    }
}

/// What an iteration ended with: the iterations run and the relative
/// residual `||b - K u|| / reference` last computed.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Outcome {
    pub iterations: usize,
    pub relative_residual: f64,
}

/// Preconditioned conjugate gradients on `K u = b` from the current `u`,
/// to `opts.tolerance` relative to `reference` or `opts.max_iterations`.
///
/// Each iteration is three passes: `q = K p` with `p . q`; the updates of
/// `u`, `r`, `z` with `r . r` and `r . z`; `p = z + beta p`. When the
/// recurrence says converged (or the iteration breaks down), the true
/// residual confirms and, if it misses, the iteration restarts from it (at
/// most [`MAX_CG_RESTARTS`] times). When the budget is spent (a haptic
/// tick's usual end) the recurrence's residual is reported: computing the
/// true one would cost an operator apply that nothing uses
/// (`solver::tests::budget_end_residual_is_the_true_residual` checks they
/// agree).
pub(crate) fn cg<T: Real, K: Kernels<T>>(
    k: &K,
    u: &mut Field3<T>,
    work: &mut Work<T>,
    reference: f64,
    opts: &SolveOptions,
) -> Outcome {
    let Work { r, z, p, q, .. } = work;
    let (rr, mut rz) = k.residual_precondition(u, r, z, p);
    let mut rel = rr.sqrt() / reference;
    let mut it = 0;
    let mut restarts = 0;
    while rel > opts.tolerance && it < opts.max_iterations && restarts <= MAX_CG_RESTARTS {
        restarts += 1;
        let mut broke_down = false;
        while it < opts.max_iterations {
            it += 1;
            let pq = k.apply_dot(p, q);
            if pq <= 0.0 || !pq.is_finite() {
                broke_down = true;
                break;
            }
            let alpha = rz / pq;
            let (rr, rz_new) = k.cg_update(alpha, p, q, u, r, z);
            rel = rr.sqrt() / reference;
            if rel <= opts.tolerance || !rel.is_finite() || it >= opts.max_iterations {
                // (No new direction after the budget's last step.)
                break;
            }
            let beta = rz_new / rz;
            rz = rz_new;
            k.xpby(z, beta, p);
        }
        if !broke_down && rel.is_finite() && rel > opts.tolerance {
            // The budget is spent: the recurrence's residual stands.
            break;
        }
        // Converged by the recurrence, or broke down: the true residual
        // confirms (and restarts from it, with z and p).
        let (rr, rz0) = k.residual_precondition(u, r, z, p);
        rz = rz0;
        rel = rr.sqrt() / reference;
        if broke_down || !rel.is_finite() {
            break;
        }
    }
    Outcome {
        iterations: it,
        relative_residual: rel,
    }
}

/// BiCGStab preconditioned by the cell update, for the `fd` templates:
/// their rows are central differences in the interior and element rows at
/// the surface, so the operator is not symmetric where the two meet and
/// conjugate gradients does not apply. One iteration costs two operator
/// applications; each pass of iterations ends with the true residual, from
/// which a breakdown restarts.
pub(crate) fn bicgstab<T: Real, K: Kernels<T>>(
    k: &K,
    u: &mut Field3<T>,
    work: &mut Work<T>,
    reference: f64,
    opts: &SolveOptions,
) -> Outcome {
    let Work {
        r,
        z,
        p,
        q,
        rhat,
        v,
        y,
        ..
    } = work;
    let mut rel = k.residual(u, r).sqrt() / reference;
    let mut it = 0;
    let mut restarts = 0;
    while rel > opts.tolerance && it < opts.max_iterations && restarts <= MAX_CG_RESTARTS {
        restarts += 1;
        rhat.copy_from(r);
        p.fill_zero();
        v.fill_zero();
        let (mut rho, mut alpha, mut omega) = (1.0f64, 1.0f64, 1.0f64);
        while it < opts.max_iterations {
            it += 1;
            let rho_new = k.dot(rhat, r);
            if rho_new == 0.0 || !rho_new.is_finite() {
                break;
            }
            let beta = (rho_new / rho) * (alpha / omega);
            rho = rho_new;
            // p = r + beta (p - omega v)
            k.axpy(-omega, v, p);
            k.xpby(r, beta, p);
            k.precondition(p, y);
            k.apply(y, v);
            let rv = k.dot(rhat, v);
            if rv == 0.0 || !rv.is_finite() {
                break;
            }
            alpha = rho / rv;
            k.axpy(alpha, y, u);
            k.axpy(-alpha, v, r);
            rel = k.dot(r, r).sqrt() / reference;
            if rel <= opts.tolerance || !rel.is_finite() {
                break;
            }
            k.precondition(r, z);
            k.apply(z, q);
            let tt = k.dot(q, q);
            if tt == 0.0 || !tt.is_finite() {
                break;
            }
            omega = k.dot(q, r) / tt;
            k.axpy(omega, z, u);
            k.axpy(-omega, q, r);
            rel = k.dot(r, r).sqrt() / reference;
            if rel <= opts.tolerance || !rel.is_finite() || omega == 0.0 {
                break;
            }
        }
        rel = k.residual(u, r).sqrt() / reference;
        if !rel.is_finite() {
            break;
        }
    }
    Outcome {
        iterations: it,
        relative_residual: rel,
    }
}

/// The portable backend: [`crate::kernel::reference`]'s loops over the
/// network's cells, in the network's precision.
pub(crate) struct Reference<'a, T: Real> {
    pub op: Operator<'a, T>,
    pub fixed: &'a [Mask],
    pub bias: &'a Field3<T>,
    pub block_inv: &'a [[T; 9]],
    pub diag_inv: &'a [[T; 3]],
}

impl<T: Real> Kernels<T> for Reference<'_, T> {
    fn residual(&self, u: &Field3<T>, r: &mut Field3<T>) -> f64 {
        kernel::residual(&self.op, self.fixed, self.bias, u, r)
    }
    fn precondition(&self, r: &Field3<T>, z: &mut Field3<T>) {
        let op = &self.op;
        kernel::precondition(
            op.cells,
            op.tpl,
            self.block_inv,
            self.diag_inv,
            self.fixed,
            r,
            z,
        )
    }
    fn apply(&self, p: &Field3<T>, q: &mut Field3<T>) {
        kernel::apply_masked(&self.op, self.fixed, p, q)
    }
    fn dot(&self, x: &Field3<T>, y: &Field3<T>) -> f64 {
        kernel::dot(self.op.cells, x, y)
    }
    fn axpy(&self, alpha: f64, x: &Field3<T>, y: &mut Field3<T>) {
        kernel::axpy(self.op.cells, T::of(alpha), x, y)
    }
    fn xpby(&self, z: &Field3<T>, beta: f64, p: &mut Field3<T>) {
        kernel::xpby(self.op.cells, z, T::of(beta), p)
    }
}

/// The fast backend: the network's [`Plan`] in f32, each pass chunked on
/// the executor, the conjugate-gradient passes fused.
pub(crate) struct Fast<'a> {
    pub kernels: Reference<'a, f32>,
    pub plan: &'a Plan,
    pub exec: &'a dyn Executor,
}

impl Kernels<f32> for Fast<'_> {
    fn residual(&self, u: &Field3<f32>, r: &mut Field3<f32>) -> f64 {
        let k = &self.kernels;
        self.plan.residual(&k.op, k.fixed, k.bias, u, r, self.exec)
    }
    fn precondition(&self, r: &Field3<f32>, z: &mut Field3<f32>) {
        let k = &self.kernels;
        self.plan
            .precondition(k.op.tpl, k.block_inv, k.diag_inv, k.fixed, r, z, self.exec)
    }
    fn apply(&self, p: &Field3<f32>, q: &mut Field3<f32>) {
        let k = &self.kernels;
        self.plan.apply_masked(&k.op, k.fixed, p, q, self.exec)
    }
    fn dot(&self, x: &Field3<f32>, y: &Field3<f32>) -> f64 {
        self.plan.dot(x, y, self.exec)
    }
    fn axpy(&self, alpha: f64, x: &Field3<f32>, y: &mut Field3<f32>) {
        self.plan.axpy(alpha as f32, x, y, self.exec)
    }
    fn xpby(&self, z: &Field3<f32>, beta: f64, p: &mut Field3<f32>) {
        self.plan.xpby(z, beta as f32, p, self.exec)
    }
    fn apply_dot(&self, p: &Field3<f32>, q: &mut Field3<f32>) -> f64 {
        let k = &self.kernels;
        self.plan.apply_dot(&k.op, k.fixed, p, q, self.exec)
    }
    fn residual_precondition(
        &self,
        u: &Field3<f32>,
        r: &mut Field3<f32>,
        z: &mut Field3<f32>,
        p: &mut Field3<f32>,
    ) -> (f64, f64) {
        let k = &self.kernels;
        self.plan.residual_precondition(
            &k.op,
            k.fixed,
            k.block_inv,
            k.diag_inv,
            k.bias,
            u,
            r,
            z,
            p,
            self.exec,
        )
    }
    fn cg_update(
        &self,
        alpha: f64,
        p: &Field3<f32>,
        q: &Field3<f32>,
        u: &mut Field3<f32>,
        r: &mut Field3<f32>,
        z: &mut Field3<f32>,
    ) -> (f64, f64) {
        let k = &self.kernels;
        self.plan.cg_update(
            k.op.tpl,
            k.block_inv,
            k.diag_inv,
            k.fixed,
            alpha as f32,
            p,
            q,
            u,
            r,
            z,
            self.exec,
        )
    }
}
