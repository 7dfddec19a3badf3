//! Spectral bounds of the cell-update-preconditioned operator `D^-1 A`, and
//! the Chebyshev acceleration of the CNN relaxation.
//!
//! # Bounds
//!
//! Conjugate gradients preconditioned by `D^-1` builds, in its step sizes
//! `alpha_j` and `beta_j`, the Lanczos tridiagonal matrix of `D^-1 A`:
//!
//! ```text
//! T_jj = 1/alpha_j + beta_(j-1)/alpha_(j-1),   T_(j,j+1) = sqrt(beta_j)/alpha_j
//! ```
//!
//! whose extreme eigenvalues (found by bisection on Sturm sequences) converge
//! to those of `D^-1 A` from inside the spectrum: after a few tens of steps
//! the largest is within a few percent, the smallest within a factor of
//! about two for the stiff problems here.
//!
//! # Chebyshev relaxation
//!
//! With `D^-1 A` in `[lmin, lmax]`, `theta = (lmax + lmin) / 2`,
//! `delta = (lmax - lmin) / 2`, `sigma = theta / delta`, the Chebyshev
//! semi-iteration (Saad, *Iterative Methods for Sparse Linear Systems*,
//! Alg. 12.1) is the CNN sweep with a momentum term:
//!
//! ```text
//! d_0 = D^-1 r_0 / theta,  rho_0 = 1 / sigma
//! u_(k+1) = u_k + d_k,  r_(k+1) = b - A u_(k+1)
//! rho_(k+1) = 1 / (2 sigma - rho_k)
//! d_(k+1) = rho_(k+1) rho_k d_k + 2 rho_(k+1) / delta  D^-1 r_(k+1)
//! ```
//!
//! It reduces the error by `2 / (c^k + c^-k)`, `c = (sqrt(kappa) + 1) /
//! (sqrt(kappa) - 1)`, `kappa = lmax / lmin`: about `sqrt(kappa)` sweeps per
//! factor `e^2`, against `kappa` for the damped Jacobi sweep. Each step
//! recomputes the true residual, so a load or a constraint that changes
//! between steps is picked up; `rho_k` tends to a constant and the method
//! becomes the stationary second-order Richardson iteration.

// Component loops (`for a in 0..3`) index several arrays at once.
#![allow(clippy::needless_range_loop)]

use crate::field::Field3;
use crate::kernel;
use crate::real::Real;

use super::view::View;

/// Fills the free components of the cells with deterministic pseudo-random
/// values in `[-0.5, 0.5)`, zero at fixed components.
pub(crate) fn random_fill<T: Real>(v: &View<'_, T>, x: &mut Field3<T>, seed: u64) {
    let mut s = seed | 1;
    for &p in v.op.cells {
        let p = p as usize;
        for a in 0..3 {
            s ^= s << 13;
            s ^= s >> 7;
            s ^= s << 17;
            let val = (s >> 11) as f64 / (1u64 << 53) as f64 - 0.5;
            x.c[a][p] = if v.fixed[p] & (1 << a) != 0 {
                T::zero()
            } else {
                T::of(val)
            };
        }
    }
}

/// Extreme eigenvalues `(lmin, lmax)` of `D^-1 A` estimated by `iters`
/// steps of Lanczos (via preconditioned CG from a pseudo-random start).
/// Both lie inside the true spectrum. The four fields are scratch of the
/// level's padded size.
pub(crate) fn lanczos_bounds<T: Real>(
    v: &View<'_, T>,
    iters: usize,
    r: &mut Field3<T>,
    z: &mut Field3<T>,
    p: &mut Field3<T>,
    q: &mut Field3<T>,
) -> (f64, f64) {
    let cells = v.op.cells;
    random_fill(v, r, 0x9e37_79b9_7f4a_7c15);
    v.precondition(r, z);
    p.copy_from(z);
    let mut rz = kernel::dot(cells, r, z);
    let mut alphas = Vec::new();
    let mut betas = Vec::new();
    for _ in 0..iters {
        if rz <= 0.0 || !rz.is_finite() {
            break;
        }
        v.apply(p, q);
        let pq = kernel::dot(cells, p, q);
        if pq <= 0.0 || !pq.is_finite() {
            break;
        }
        let alpha = rz / pq;
        kernel::axpy(cells, T::of(-alpha), q, r);
        v.precondition(r, z);
        let rz_new = kernel::dot(cells, r, z);
        let beta = rz_new / rz;
        alphas.push(alpha);
        betas.push(beta);
        kernel::xpby(cells, z, T::of(beta), p);
        rz = rz_new;
    }
    let m = alphas.len();
    if m == 0 {
        return (1.0, 1.0);
    }
    let mut diag = vec![0.0; m];
    let mut off = vec![0.0; m.saturating_sub(1)];
    for j in 0..m {
        diag[j] = 1.0 / alphas[j]
            + if j > 0 {
                betas[j - 1] / alphas[j - 1]
            } else {
                0.0
            };
        if j + 1 < m {
            off[j] = betas[j].sqrt() / alphas[j];
        }
    }
    tridiagonal_extremes(&diag, &off)
}

/// The largest eigenvalue estimate of `D^-1 A` from `iters` Lanczos steps.
pub(crate) fn lambda_max<T: Real>(
    v: &View<'_, T>,
    a: &mut Field3<T>,
    b: &mut Field3<T>,
    iters: usize,
) -> f64 {
    let n = a.len();
    let (mut c, mut d) = (Field3::zeros(n), Field3::zeros(n));
    lanczos_bounds(v, iters, a, b, &mut c, &mut d).1
}

/// Number of eigenvalues of the symmetric tridiagonal `(diag, off)` below
/// `x` (Sturm sequence).
fn count_below(diag: &[f64], off: &[f64], x: f64) -> usize {
    let mut count = 0;
    let mut d = 1.0;
    for j in 0..diag.len() {
        let o2 = if j > 0 { off[j - 1] * off[j - 1] } else { 0.0 };
        d = diag[j] - x - if j > 0 { o2 / d } else { 0.0 };
        if d == 0.0 {
            d = -1e-300;
        }
        if d < 0.0 {
            count += 1;
        }
    }
    count
}

/// Smallest and largest eigenvalue of a symmetric tridiagonal matrix, by
/// bisection inside its Gershgorin interval.
pub(crate) fn tridiagonal_extremes(diag: &[f64], off: &[f64]) -> (f64, f64) {
    let m = diag.len();
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for j in 0..m {
        let r =
            if j > 0 { off[j - 1].abs() } else { 0.0 } + if j < m - 1 { off[j].abs() } else { 0.0 };
        lo = lo.min(diag[j] - r);
        hi = hi.max(diag[j] + r);
    }
    let bisect = |k: usize| -> f64 {
        // The k-th smallest eigenvalue (0-based).
        let (mut a, mut b) = (lo, hi);
        for _ in 0..200 {
            let mid = 0.5 * (a + b);
            if count_below(diag, off, mid) > k {
                b = mid;
            } else {
                a = mid;
            }
            if b - a <= 1e-14 * b.abs().max(a.abs()) {
                break;
            }
        }
        0.5 * (a + b)
    };
    (bisect(0), bisect(m - 1))
}

/// The state of a Chebyshev relaxation that runs across ticks.
#[derive(Debug, Clone)]
pub(crate) struct ChebyshevState {
    pub lmin: f64,
    pub lmax: f64,
    /// `rho_k`; `None` before the first step (or after a restart).
    pub rho: Option<f64>,
}

impl ChebyshevState {
    /// One Chebyshev step on `A u = b`: uses `r` and `z` as scratch and `d`
    /// as the persistent direction. Returns `||b - A u||^2` before the step.
    pub(crate) fn step<T: Real>(
        &mut self,
        v: &View<'_, T>,
        b: &Field3<T>,
        u: &mut Field3<T>,
        r: &mut Field3<T>,
        d: &mut Field3<T>,
    ) -> f64 {
        let cells = v.op.cells;
        let theta = 0.5 * (self.lmax + self.lmin);
        let delta = 0.5 * (self.lmax - self.lmin);
        let sigma = theta / delta;
        let rr = v.residual(b, u, r);
        v.precondition_in_place(r);
        match self.rho {
            None => {
                let c = T::of(1.0 / theta);
                for &p in cells {
                    let p = p as usize;
                    for a in 0..3 {
                        d.c[a][p] = c * r.c[a][p];
                    }
                }
                self.rho = Some(1.0 / sigma);
            }
            Some(rho) => {
                let rho_new = 1.0 / (2.0 * sigma - rho);
                let c1 = T::of(rho_new * rho);
                let c2 = T::of(2.0 * rho_new / delta);
                for &p in cells {
                    let p = p as usize;
                    let m = v.fixed[p];
                    for a in 0..3 {
                        // A component fixed since the last step stays put.
                        d.c[a][p] = if m & (1 << a) != 0 {
                            T::zero()
                        } else {
                            c1 * d.c[a][p] + c2 * r.c[a][p]
                        };
                    }
                }
                self.rho = Some(rho_new);
            }
        }
        kernel::axpy(cells, T::one(), d, u);
        rr
    }
}
