//! Solvers: the quasi-static equilibrium and the implicit dynamic step, both
//! by relaxing the CNN.
//!
//! * [`Method::Jacobi`] is the plain network: synchronous damped
//!   block-Jacobi sweeps of the cell equation (see [`crate::cnn`]), with the
//!   output saturation applied every sweep.
//! * [`Method::Cg`] (default) accelerates the same relaxation with conjugate
//!   gradients, using the cell update `D^-1 r` as the preconditioner. It has
//!   the same fixed point and converges in about the square root of the
//!   sweeps; outputs are saturated at the end and the count is reported.
//! * [`Method::MgCg`] preconditions conjugate gradients with one multigrid
//!   V-cycle of the solve's own operator ([`crate::multigrid`]), built on
//!   its first use and kept: iterations that do not grow with the grid, for
//!   steps of large organs (the two-loop haptics' physics thread). Where no
//!   hierarchy can be built (`fd` templates) it relaxes as [`Method::Cg`].
//!
//! # The dynamic step
//!
//! `M u'' + C u' + K u = F` (lumped mass `M`, Kelvin-Voigt viscous template
//! `C`, elastic template `K`) is integrated with BDF2, which is L-stable
//! (unconditionally stable, damps the unresolved stiff modes) and second
//! order. With `ubar = (4 u_n - u_(n-1)) / 3` and `vbar = (4 v_n - v_(n-1)) / 3`:
//!
//! ```text
//! (K + 3/(2 dt) C + 9/(4 dt^2) M) u_(n+1) = F + 3/(2 dt) C ubar + M (9/(4 dt^2) ubar + 3/(2 dt) vbar)
//! v_(n+1) = 3/(2 dt) (u_(n+1) - ubar)
//! ```
//!
//! The matrix on the left is the feedback template of the step's network;
//! the history terms on the right are its control template `B` applied to
//! the inputs `(u_n, u_(n-1), v_n, v_(n-1))`, plus the external force: the
//! bias. The first step (after [`Cnn::new`], [`Cnn::reset`] or
//! [`Cnn::restart_history`]) is a backward Euler step, the same system with
//! `(1/dt, 1/dt^2)` for `(3/(2 dt), 9/(4 dt^2))` and `u_n`, `v_n` for the
//! bars. Each step relaxes warm-started from the extrapolation
//! `u_n + dt (3 v_n - v_(n-1)) / 2`.
//!
//! For the `fd` templates the operator is not symmetric (central-difference
//! rows meet element rows near the surface), so [`Method::Cg`] runs
//! BiCGStab with the same preconditioner there.

// Component loops (`for a in 0..3`) index several arrays at once, as the
// formulas do.
#![allow(clippy::needless_range_loop)]

mod krylov;

use std::any::Any;

use crate::cnn::{Cnn, Work};
use crate::exec::Executor;
use crate::field::Field3;
use crate::kernel::fast::FastSweep;
use crate::kernel::fast::Plan;
use crate::kernel::{self, Operator};
use crate::real::Real;
use crate::template::TemplateKind;

/// The relaxation scheme.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Method {
    /// Conjugate gradients preconditioned by the cell update (default).
    #[default]
    Cg,
    /// Plain synchronous damped block-Jacobi sweeps of the cell equation.
    Jacobi,
    /// Conjugate gradients preconditioned by a multigrid V-cycle.
    MgCg,
}

impl Method {
    /// Every method.
    pub const ALL: [Method; 3] = [Method::Cg, Method::Jacobi, Method::MgCg];

    /// The name scenarios and reports use: `cg`, `jacobi`, `mgcg`.
    pub fn name(self) -> &'static str {
        match self {
            Method::Cg => "cg",
            Method::Jacobi => "jacobi",
            Method::MgCg => "mgcg",
        }
    }
}

/// Options of a solve.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SolveOptions {
    /// Relative residual to reach: `||b - K u|| / ||b - K u_D||` over the
    /// free components, `u_D` the prescribed values alone.
    pub tolerance: f64,
    /// Iterations (sweeps) at most.
    pub max_iterations: usize,
    /// The scheme.
    pub method: Method,
}

impl Default for SolveOptions {
    fn default() -> Self {
        Self {
            tolerance: 1e-8,
            max_iterations: 100_000,
            method: Method::Cg,
        }
    }
}

/// What a solve did.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct SolveReport {
    /// Iterations (sweeps) done.
    pub iterations: usize,
    /// Final relative residual.
    pub relative_residual: f64,
    /// Whether the tolerance was reached.
    pub converged: bool,
    /// Components clamped by the output saturation.
    pub saturated: usize,
}

/// The right-hand-side norm (N) below which a solve flushes the free
/// components to zero: `min_positive / epsilon^2` of `T` (about 8e-25 N in
/// f32, 5e-277 N in f64), so that a residual resolved to the working
/// precision is still a normal number. A decaying state (a released organ
/// returning to rest) would otherwise reach the subnormal range, where the
/// relative residual cannot be resolved and arithmetic is up to two orders of
/// magnitude slower.
pub fn flush_floor<T: Real>() -> f64 {
    let eps = T::epsilon().to_f64x();
    T::min_positive_value().to_f64x() / (eps * eps)
}

/// The Krylov iteration of a [`Method::Cg`] relaxation.
#[derive(Debug, Clone, Copy)]
enum Krylov {
    Cg,
    BiCgStab,
}

impl Krylov {
    fn run<T: Real, K: krylov::Kernels<T>>(
        self,
        k: &K,
        u: &mut Field3<T>,
        work: &mut Work<T>,
        reference: f64,
        opts: &SolveOptions,
    ) -> krylov::Outcome {
        match self {
            Krylov::Cg => krylov::cg(k, u, work, reference, opts),
            Krylov::BiCgStab => krylov::bicgstab(k, u, work, reference, opts),
        }
    }
}

/// How many times conjugate gradients restarts from the true residual when
/// the recursive one has drifted (f32) and the true one misses the
/// tolerance.
pub const MAX_CG_RESTARTS: usize = 3;

/// The largest ratio of a dynamic step to the last that BDF2 takes with
/// its variable-step weights ([`Cnn::step`]); a longer step starts the
/// history afresh.
pub const MAX_BDF2_STEP_RATIO: f64 = 2.0;

/// The weights `[a0, a1, a2]` of the variable-step BDF2 derivative of
/// [`Cnn::step`] for a step `w` times the last,
///
/// ```text
/// u'_(n+1) = (a0 u_(n+1) - a1 u_n + a2 u_(n-1)) / dt,
/// a0 = (1 + 2 w) / (1 + w),  a1 = 1 + w,  a2 = w^2 / (1 + w)
/// ```
///
/// (equal steps: `3/2, 2, 1/2`); `None` where the step starts the history
/// afresh instead (`w` not in `(0, MAX_BDF2_STEP_RATIO]`).
///
/// ```
/// use hapticell_core::solver::bdf2_weights;
/// assert_eq!(bdf2_weights(1.0), Some([1.5, 2.0, 0.5]));
/// assert_eq!(bdf2_weights(3.0), None);
/// ```
pub fn bdf2_weights(w: f64) -> Option<[f64; 3]> {
    if w.is_finite() && w > 0.0 && w <= MAX_BDF2_STEP_RATIO {
        Some([(1.0 + 2.0 * w) / (1.0 + w), 1.0 + w, w * w / (1.0 + w)])
    } else {
        None
    }
}

impl<T: Real> Cnn<T> {
    /// Solves the quasi-static equilibrium `K u = f` with the current
    /// constraints and forces, warm-started from the current displacement.
    pub fn solve_static(&mut self, opts: &SolveOptions) -> SolveReport {
        self.set_coefficients(0.0, 0.0);
        self.bias.copy_from(&self.force);
        self.apply_targets();
        self.relax(opts)
    }

    /// Advances the dynamic system by `dt` (s) with BDF2; forces and
    /// prescribed values are those at the end of the step.
    ///
    /// The first step after [`Cnn::new`], [`Cnn::reset`] or
    /// [`Cnn::restart_history`] is a backward Euler (BDF1) step, which needs
    /// no history: BDF2 assumes the solution is smooth across the last two
    /// levels, and a step load breaks that: at `dt = tau / 10` the first
    /// BDF2 step of a creep test from rest is 3.3% of the final strain off
    /// (by hand), a BE step 0.4%; the measured creep curve with the BE
    /// start stays within 0.52% (`docs/validation.md`).
    ///
    /// Steps need not be equal: with `w = dt_(n+1) / dt_n` the ratio of
    /// this step to the last, the derivative is the variable-step BDF2
    ///
    /// ```text
    /// u'_(n+1) = (a0 u_(n+1) - (1 + w) u_n + w^2 / (1 + w) u_(n-1)) / dt,
    /// a0 = (1 + 2 w) / (1 + w)
    /// ```
    ///
    /// (the same for `v'`), second order for any sequence of ratios; equal
    /// steps (`w = 1`) give the constant-step weights `3/2, 2, 1/2`
    /// exactly. A step more than [`MAX_BDF2_STEP_RATIO`] times the last
    /// starts the history afresh instead (variable-step BDF2 is
    /// zero-stable only below `1 + sqrt 2`). `tests/engine_dynamics.rs`
    /// checks creep with uneven steps against the Kelvin-Voigt law.
    ///
    /// Each step is relaxed warm-started from an extrapolation of the last
    /// levels, `u_n + dt (3 v_n - v_(n-1)) / 2`, at the free components, or
    /// from `u_n` after [`Cnn::set_warm_start_extrapolation`]`(false)`.
    pub fn step(&mut self, dt: f64, opts: &SolveOptions) -> SolveReport {
        let w = dt / self.last_dt_s;
        let weights = if self.restart { None } else { bdf2_weights(w) };
        let bdf1 = weights.is_none();
        self.restart = false;
        self.last_dt_s = dt;
        // cv = a0 / dt, cm = cv^2 and ubar = (p u_n - u_(n-1)) q (docs
        // above): p = (1 + w)^2 / w^2, q = w^2 / ((1 + w) a0); equal steps
        // give exactly 3/2, 4 and 1/3, a backward Euler step a0 = 1 (p and
        // q unused).
        let w = if bdf1 { 1.0 } else { w };
        let a0 = weights.map_or(1.0, |[a0, _, _]| a0);
        let (cv, cm) = (a0 / dt, a0 * a0 / (dt * dt));
        let p = (1.0 + w) * (1.0 + w) / (w * w);
        let q = w * w / ((1.0 + w) * a0);
        self.set_coefficients(cv, cm);
        let (tcv, tcm) = (T::of(cv), T::of(cm));
        let (tdt, half, three) = (T::of(dt), T::of(0.5), T::of(3.0));
        // One pass over the cells (the plan's runs of consecutive cells:
        // contiguous slices, vectorised), per node and component:
        //   ubar, vbar (into state.ubar, work.p) from u_n, u_(n-1), v_n, v_(n-1);
        //   the history shift u_prev <- u_n, v_prev <- v_n;
        //   the warm start u <- u_n + dt (3 v_n - v_(n-1)) / 2 (v_n after
        //   a restart), then the prescribed values at fixed components.
        // Then B * inputs + F into bias (needs ubar at the neighbours).
        {
            let coef = BdfCoef {
                warm_dt: if self.extrapolate_warm_start {
                    tdt
                } else {
                    T::of(0.0)
                },
                p: T::of(p),
                q: T::of(q),
                half,
                three,
            };
            let plan = &self.plan;
            let (fixed, target) = (&self.fixed, &self.target);
            let crate::cnn::State {
                u,
                u_prev,
                v,
                v_prev,
                ubar,
                ..
            } = &mut self.state;
            let v = &*v;
            // The chunks' node ranges are disjoint: the workers share it.
            plan.for_each_chunk(
                [ubar, &mut self.work.p, u, u_prev, v_prev],
                self.exec.get(),
                &|i, [ub, vb, u, up, vp]| {
                    let base = ub.base;
                    for a in 0..3 {
                        bdf_prepass(
                            plan.chunk_spans(i),
                            base,
                            bdf1,
                            coef,
                            1u8 << a,
                            (fixed, &target.c[a], &v.c[a]),
                            (
                                &mut *ub.c[a],
                                &mut *vb.c[a],
                                &mut *u.c[a],
                                &mut *up.c[a],
                                &mut *vp.c[a],
                            ),
                        );
                    }
                    0.0
                },
            );
        }
        let vop = Operator::new(&self.viscous, &self.tpl, &self.lattice);
        let fast = self.fast;
        let done = fast
            && step_bias_fast(
                &vop,
                &self.viscous,
                &self.plan,
                &self.mass,
                &self.force,
                &self.state.ubar,
                &self.work.p,
                (tcv, tcm),
                &mut self.bias,
                self.exec.get(),
            );
        if !done {
            for &p in &self.lattice.cells {
                let p = p as usize;
                let cu = kernel::apply_at(&vop, &self.state.ubar, p);
                let m = self.mass[self.tpl[p] as usize];
                for a in 0..3 {
                    self.bias.c[a][p] = self.force.c[a][p]
                        + tcv * cu[a]
                        + m * (tcm * self.state.ubar.c[a][p] + tcv * self.work.p.c[a][p]);
                }
            }
        }
        let report = self.relax(opts);
        let plan = &self.plan;
        let crate::cnn::State { v, u, ubar, .. } = &mut self.state;
        let (u, ubar) = (&*u, &*ubar);
        plan.for_each_chunk([v], self.exec.get(), &|i, [v]| {
            let base = v.base;
            for a in 0..3 {
                bdf_velocity(plan.chunk_spans(i), base, tcv, v.c[a], &u.c[a], &ubar.c[a]);
            }
            0.0
        });
        self.time_s += dt;
        self.steps += 1;
        report
    }

    /// Prepares the static problem (current forces and constraints, like
    /// [`Cnn::solve_static`]) and returns its plain CNN sweep, for
    /// benchmarks and for drivers that split the cells between workers
    /// (see [`kernel::sweep_range`]). The state is not touched: the caller
    /// owns the two buffers it sweeps between (padded lattice size,
    /// [`crate::lattice::Lattice::len`]); prescribed values must be in them.
    pub fn static_sweep(&mut self) -> kernel::Sweep<'_, T> {
        self.set_coefficients(0.0, 0.0);
        self.bias.copy_from(&self.force);
        let omega = T::of(self.jacobi_omega());
        kernel::Sweep {
            op: self.operator(),
            block_inv: &self.block_inv,
            diag_inv: &self.diag_inv,
            fixed: &self.fixed,
            bias: &self.bias,
            omega,
            scale: self.scale,
        }
    }

    /// [`Cnn::reference_norm`] by the fast kernels' sparse form where the
    /// network runs them.
    pub(crate) fn reference_norm_any(&mut self) -> f64 {
        match self.fast_f32() {
            Some(c) => c.reference_norm_fast(),
            None => self.reference_norm(),
        }
    }

    /// This network as `Cnn<f32>` when it is one and uses the fast kernels.
    fn fast_f32(&mut self) -> Option<&mut Cnn<f32>> {
        (self as &mut dyn Any)
            .downcast_mut::<Cnn<f32>>()
            .filter(|c| c.fast)
    }

    /// Relaxes the network on the current bias and constraints.
    fn relax(&mut self, opts: &SolveOptions) -> SolveReport {
        match opts.method {
            Method::Cg if self.templates.kind == TemplateKind::Fd => self.relax_bicgstab(opts),
            Method::Cg => self.relax_cg(opts),
            Method::Jacobi => self.relax_jacobi(opts),
            Method::MgCg => match self.relax_mgcg(opts) {
                Some(report) => report,
                None => self.relax(&SolveOptions {
                    method: Method::Cg,
                    ..*opts
                }),
            },
        }
    }

    /// The answer when nothing (resolvable) drives the free components
    /// (`reference`, the norm of the right-hand side over them, is below
    /// [`flush_floor`] or not finite): zero there.
    pub(crate) fn zero_free(&mut self, reference: f64) -> SolveReport {
        let u = &mut self.state.u;
        for &p in &self.lattice.cells {
            let p = p as usize;
            for a in 0..3 {
                if self.fixed[p] & (1 << a) == 0 {
                    u.c[a][p] = T::zero();
                }
            }
        }
        SolveReport {
            iterations: 0,
            relative_residual: if reference.is_finite() { 0.0 } else { f64::NAN },
            converged: reference.is_finite(),
            saturated: 0,
        }
    }

    /// `||b - K u_D||` over the free components: the reference of the
    /// relative residual.
    pub(crate) fn reference_norm(&mut self) -> f64 {
        let cells = &self.lattice.cells;
        let z = &mut self.work.z;
        for &p in cells {
            let p = p as usize;
            let m = self.fixed[p];
            for a in 0..3 {
                z.c[a][p] = if m & (1 << a) != 0 {
                    self.state.u.c[a][p]
                } else {
                    T::zero()
                };
            }
        }
        let op = Operator::new(&self.effective, &self.tpl, &self.lattice);
        kernel::residual(&op, &self.fixed, &self.bias, &self.work.z, &mut self.work.q).sqrt()
    }

    fn relax_cg(&mut self, opts: &SolveOptions) -> SolveReport {
        self.relax_krylov(Krylov::Cg, opts)
    }

    /// BiCGStab ([`krylov::bicgstab`]) for the `fd` templates, whose
    /// operator is not symmetric. Same fixed point, same report.
    fn relax_bicgstab(&mut self, opts: &SolveOptions) -> SolveReport {
        self.relax_krylov(Krylov::BiCgStab, opts)
    }

    /// One Krylov relaxation on the fast kernels where the network runs
    /// them (f32), else on the reference loops: the reference norm, the
    /// answer when nothing drives the free components, the iteration, the
    /// output saturation.
    fn relax_krylov(&mut self, which: Krylov, opts: &SolveOptions) -> SolveReport {
        let reference = self.reference_norm_any();
        if reference <= flush_floor::<T>() || !reference.is_finite() {
            // Nothing (resolvable) drives the free components.
            return self.zero_free(reference);
        }
        let out = match self.fast_f32() {
            Some(c) => {
                let (k, u, work) = c.fast_kernels();
                which.run(&k, u, work, reference, opts)
            }
            None => {
                let (k, u, work) = self.reference_kernels();
                which.run(&k, u, work, reference, opts)
            }
        };
        let saturated = self.saturate();
        SolveReport {
            iterations: out.iterations,
            relative_residual: out.relative_residual,
            converged: out.relative_residual <= opts.tolerance,
            saturated,
        }
    }

    /// The reference kernels over this network, its displacement and its
    /// Krylov vectors, borrowed apart.
    fn reference_kernels(&mut self) -> (krylov::Reference<'_, T>, &mut Field3<T>, &mut Work<T>) {
        let (k, _, u, work) = self.krylov_parts();
        (k, u, work)
    }

    /// The reference kernels, the fast plan with its executor, the
    /// displacement and the Krylov vectors, borrowed apart.
    #[allow(clippy::type_complexity)]
    fn krylov_parts(
        &mut self,
    ) -> (
        krylov::Reference<'_, T>,
        (&Plan, &dyn Executor),
        &mut Field3<T>,
        &mut Work<T>,
    ) {
        let Self {
            work,
            state,
            fixed,
            bias,
            block_inv,
            diag_inv,
            tpl,
            effective,
            lattice,
            plan,
            exec,
            ..
        } = self;
        let k = krylov::Reference {
            op: Operator::new(effective, tpl, lattice),
            fixed,
            bias,
            block_inv,
            diag_inv,
        };
        (k, (plan, exec.get()), &mut state.u, work)
    }

    /// Largest eigenvalue of `D^-1 K` by power iteration (for the Jacobi
    /// damping), cached until the coefficients change.
    fn jacobi_omega(&mut self) -> f64 {
        if let Some(w) = self.omega {
            return w;
        }
        let op = Operator::new(&self.effective, &self.tpl, &self.lattice);
        let cells = &self.lattice.cells;
        let work = &mut self.work;
        // Deterministic pseudo-random start.
        let mut seed = 0x9e37_79b9_7f4a_7c15u64;
        for &p in cells {
            for a in 0..3 {
                seed ^= seed << 13;
                seed ^= seed >> 7;
                seed ^= seed << 17;
                work.p.c[a][p as usize] = T::of((seed >> 11) as f64 / (1u64 << 53) as f64 - 0.5);
            }
        }
        let mut lambda = 1.0;
        for _ in 0..30 {
            if !apply_precondition_fast(
                self.fast,
                &op,
                &self.effective,
                &self.plan,
                &self.fixed,
                &self.block_inv,
                &self.diag_inv,
                &work.p,
                &mut work.q,
                &mut work.z,
                self.exec.get(),
            ) {
                kernel::apply_masked(&op, &self.fixed, &work.p, &mut work.q);
                kernel::precondition(
                    cells,
                    &self.tpl,
                    &self.block_inv,
                    &self.diag_inv,
                    &self.fixed,
                    &work.q,
                    &mut work.z,
                );
            }
            let num = kernel::dot(cells, &work.p, &work.q);
            let den = kernel::dot(cells, &work.z, &work.q);
            let norm = kernel::dot(cells, &work.z, &work.z).sqrt();
            if den > 0.0 && num > 0.0 {
                // Rayleigh quotient of D^-1 K in the D-inner product.
                lambda = kernel::dot(cells, &work.z, &work.q) / num.max(f64::MIN_POSITIVE);
            }
            if norm == 0.0 || !norm.is_finite() {
                break;
            }
            let inv = T::of(1.0 / norm);
            for &p in cells {
                for a in 0..3 {
                    work.p.c[a][p as usize] = work.z.c[a][p as usize] * inv;
                }
            }
        }
        // Damping that keeps every mode contracting: omega < 2 / lambda_max.
        let w = 1.8 / (1.1 * lambda.max(1e-12));
        self.omega = Some(w);
        w
    }

    fn relax_jacobi(&mut self, opts: &SolveOptions) -> SolveReport {
        let reference = match self.fast_f32() {
            Some(c) => c.reference_norm_fast(),
            None => self.reference_norm(),
        };
        if reference <= flush_floor::<T>() {
            for &p in &self.lattice.cells {
                let p = p as usize;
                for a in 0..3 {
                    if self.fixed[p] & (1 << a) == 0 {
                        self.state.u.c[a][p] = T::zero();
                    }
                }
            }
            return SolveReport {
                iterations: 0,
                relative_residual: 0.0,
                converged: true,
                saturated: 0,
            };
        }
        let omega = T::of(self.jacobi_omega());
        let scale = self.scale;
        let mut rel;
        let mut it = 0;
        let mut saturated = 0;
        loop {
            let rr = if let Some(c) = self.fast_f32() {
                c.residual_fast()
            } else {
                let op = Operator::new(&self.effective, &self.tpl, &self.lattice);
                kernel::residual(
                    &op,
                    &self.fixed,
                    &self.bias,
                    &self.state.u,
                    &mut self.work.r,
                )
            };
            rel = if reference > 0.0 {
                rr.sqrt() / reference
            } else {
                0.0
            };
            if rel <= opts.tolerance || it >= opts.max_iterations || !rel.is_finite() {
                break;
            }
            it += 1;
            if let Some(c) = self.fast_f32() {
                c.precondition_fast();
            } else {
                kernel::precondition(
                    &self.lattice.cells,
                    &self.tpl,
                    &self.block_inv,
                    &self.diag_inv,
                    &self.fixed,
                    &self.work.r,
                    &mut self.work.z,
                );
            }
            saturated = 0;
            for &p in &self.lattice.cells {
                let p = p as usize;
                for a in 0..3 {
                    // y = sat(x): the output nonlinearity of eq. 2.
                    let x = self.state.u.c[a][p] + omega * self.work.z.c[a][p];
                    let y = x.max(-scale).min(scale);
                    if y != x {
                        saturated += 1;
                    }
                    self.state.u.c[a][p] = y;
                }
            }
        }
        SolveReport {
            iterations: it,
            relative_residual: rel,
            converged: rel <= opts.tolerance,
            saturated,
        }
    }
}

/// The constants of [`bdf_prepass`].
#[derive(Clone, Copy)]
struct BdfCoef<T> {
    /// The warm start's step: `dt`, or zero to start from `u_n`.
    warm_dt: T,
    /// `ubar = (p u_n - u_(n-1)) q` (and `vbar` alike): 4 and 1/3 for
    /// equal steps ([`Cnn::step`]).
    p: T,
    q: T,
    half: T,
    three: T,
}

/// The element-wise start of a dynamic step on the cells of `spans` (of
/// one chunk), one component (see [`Cnn::step`]): `ubar`, `vbar`, the
/// history shift, the warm start, the prescribed values where
/// `fixed & bit`. `fixed`, `target` and `v` are whole fields; the five
/// outputs are the chunk's views, node `p` at `p - base`. A function of its
/// own so that the slices are known not to alias (the loop over each span
/// of consecutive cells vectorises).
#[inline(never)]
#[allow(clippy::type_complexity, clippy::too_many_arguments)]
fn bdf_prepass<T: Real>(
    spans: impl Iterator<Item = std::ops::Range<usize>>,
    base: usize,
    bdf1: bool,
    c: BdfCoef<T>,
    bit: u8,
    (fixed, target, v): (&[u8], &[T], &[T]),
    (ubar, vbar, u, u_prev, v_prev): (&mut [T], &mut [T], &mut [T], &mut [T], &mut [T]),
) {
    for r in spans {
        let (lo, hi) = (r.start - base, r.end - base);
        let n = hi - lo;
        let (ub, vb, u, up, vp) = (
            &mut ubar[lo..hi],
            &mut vbar[lo..lo + n],
            &mut u[lo..lo + n],
            &mut u_prev[lo..lo + n],
            &mut v_prev[lo..lo + n],
        );
        let (v, fx, tg) = (&v[r.clone()], &fixed[r.clone()], &target[r]);
        let (v, fx, tg) = (&v[..n], &fx[..n], &tg[..n]);
        // (Two loops, so that neither has a branch on bdf1.)
        if bdf1 {
            for k in 0..n {
                let (un, vn) = (u[k], v[k]);
                ub[k] = un;
                vb[k] = vn;
                up[k] = un;
                vp[k] = vn;
                let (warm, t) = (un + c.warm_dt * vn, tg[k]);
                u[k] = if fx[k] & bit != 0 { t } else { warm };
            }
        } else {
            for k in 0..n {
                let (un, vn, upk, vpk) = (u[k], v[k], up[k], vp[k]);
                ub[k] = (c.p * un - upk) * c.q;
                vb[k] = (c.p * vn - vpk) * c.q;
                up[k] = un;
                vp[k] = vn;
                let (warm, t) = (un + c.warm_dt * (c.half * (c.three * vn - vpk)), tg[k]);
                u[k] = if fx[k] & bit != 0 { t } else { warm };
            }
        }
    }
}

/// `v = cv (u - ubar)` on the cells of `spans` (of one chunk), one
/// component: `v` is the chunk's view (node `p` at `p - base`), `u` and
/// `ubar` whole fields (its own function, as [`bdf_prepass`]).
#[inline(never)]
fn bdf_velocity<T: Real>(
    spans: impl Iterator<Item = std::ops::Range<usize>>,
    base: usize,
    cv: T,
    v: &mut [T],
    u: &[T],
    ubar: &[T],
) {
    for r in spans {
        let v = &mut v[r.start - base..r.end - base];
        for (v, (u, ub)) in v.iter_mut().zip(u[r.clone()].iter().zip(&ubar[r])) {
            *v = cv * (*u - *ub);
        }
    }
}

impl Cnn<f32> {
    /// [`Cnn::static_sweep`] on the fast path: the same sweep with the
    /// network's [`crate::kernel::fast::Plan`]; run it with
    /// [`FastSweep::run`] on any [`crate::exec::Executor`].
    pub fn fast_sweep(&mut self) -> FastSweep<'_> {
        self.static_sweep();
        let Self {
            effective,
            tpl,
            lattice,
            block_inv,
            diag_inv,
            fixed,
            bias,
            scale,
            omega,
            plan,
            ..
        } = self;
        FastSweep {
            sweep: kernel::Sweep {
                op: Operator::new(effective, tpl, lattice),
                block_inv,
                diag_inv,
                fixed,
                bias,
                omega: omega.expect("static_sweep sets omega") as f32,
                scale: *scale,
            },
            plan,
        }
    }
}

/// `q = K p` and `z = D^-1 q` on the fast path when `fast` and `T` is f32;
/// returns whether it ran.
#[allow(clippy::too_many_arguments, clippy::ptr_arg)]
fn apply_precondition_fast<T: Real>(
    fast: bool,
    op: &Operator<'_, T>,
    effective: &Vec<[T; crate::kernel::TEMPLATE_LEN]>,
    plan: &Plan,
    fixed: &[kernel::Mask],
    block_inv: &Vec<[T; 9]>,
    diag_inv: &Vec<[T; 3]>,
    p: &Field3<T>,
    q: &mut Field3<T>,
    z: &mut Field3<T>,
    exec: &dyn Executor,
) -> bool {
    if !fast {
        return false;
    }
    let (Some(p), Some(q), Some(z)) = (
        (p as &dyn Any).downcast_ref::<Field3<f32>>(),
        (q as &mut dyn Any).downcast_mut::<Field3<f32>>(),
        (z as &mut dyn Any).downcast_mut::<Field3<f32>>(),
    ) else {
        return false;
    };
    let (Some(table), Some(bi), Some(di)) = (
        (effective as &dyn Any).downcast_ref::<Vec<[f32; crate::kernel::TEMPLATE_LEN]>>(),
        (block_inv as &dyn Any).downcast_ref::<Vec<[f32; 9]>>(),
        (diag_inv as &dyn Any).downcast_ref::<Vec<[f32; 3]>>(),
    ) else {
        return false;
    };
    let fop = op.with_table(table);
    plan.apply_masked(&fop, fixed, p, q, exec);
    plan.precondition(op.tpl, bi, di, fixed, q, z, exec);
    true
}

/// The step's right-hand side on the fast path when `T` is f32; returns
/// whether it ran (else the caller runs the reference loop).
#[allow(clippy::too_many_arguments, clippy::ptr_arg)]
fn step_bias_fast<T: Real>(
    vop: &Operator<'_, T>,
    vtable: &Vec<[T; crate::kernel::TEMPLATE_LEN]>,
    plan: &Plan,
    mass: &Vec<T>,
    force: &Field3<T>,
    ubar: &Field3<T>,
    vbar: &Field3<T>,
    (cv, cm): (T, T),
    bias: &mut Field3<T>,
    exec: &dyn Executor,
) -> bool {
    fn any<T: Real>(x: &Field3<T>) -> Option<&Field3<f32>> {
        (x as &dyn Any).downcast_ref::<Field3<f32>>()
    }
    let (Some(force), Some(ubar), Some(vbar)) = (any(force), any(ubar), any(vbar)) else {
        return false;
    };
    let Some(bias) = (bias as &mut dyn Any).downcast_mut::<Field3<f32>>() else {
        return false;
    };
    let (Some(table), Some(mass)) = (
        (vtable as &dyn Any).downcast_ref::<Vec<[f32; crate::kernel::TEMPLATE_LEN]>>(),
        (mass as &dyn Any).downcast_ref::<Vec<f32>>(),
    ) else {
        return false;
    };
    let op = vop.with_table(table);
    plan.step_bias(
        &op,
        mass,
        force,
        ubar,
        vbar,
        cv.to_f64x() as f32,
        cm.to_f64x() as f32,
        bias,
        exec,
    );
    true
}

impl Cnn<f32> {
    /// `r = b - K u` on the fast path; `||r||^2`.
    fn residual_fast(&mut self) -> f64 {
        let op = Operator::new(&self.effective, &self.tpl, &self.lattice);
        self.plan.residual(
            &op,
            &self.fixed,
            &self.bias,
            &self.state.u,
            &mut self.work.r,
            self.exec.get(),
        )
    }

    /// `z = D^-1 r` on the fast path.
    fn precondition_fast(&mut self) {
        self.plan.precondition(
            &self.tpl,
            &self.block_inv,
            &self.diag_inv,
            &self.fixed,
            &self.work.r,
            &mut self.work.z,
            self.exec.get(),
        );
    }

    /// The fast kernels over this network, its displacement and its Krylov
    /// vectors, borrowed apart.
    fn fast_kernels(&mut self) -> (krylov::Fast<'_>, &mut Field3<f32>, &mut Work<f32>) {
        let (kernels, (plan, exec), u, work) = self.krylov_parts();
        (
            krylov::Fast {
                kernels,
                plan,
                exec,
            },
            u,
            work,
        )
    }

    /// [`Cnn::reference_norm`] on the fast path, without an operator
    /// apply: `u_D` (the prescribed values, zero at free components) is
    /// zero outside the fixed cells, so `(K u_D)_p` is exactly zero (a sum
    /// of zero products) at every cell with no nonzero prescribed value
    /// among its 27 neighbours, and there `b - K u_D = b`. Only the cells
    /// next to a prescribed nonzero value (a contact's held cells; a fixed
    /// support at zero has none) are applied, one at a time; the rest sum
    /// `b^2` over their free components. The value equals the full
    /// residual's up to round-off (summation order); `work.z` and `work.q`
    /// are not touched (they are scratch, overwritten before use).
    fn reference_norm_fast(&mut self) -> f64 {
        let cells = &self.lattice.cells;
        let offsets = &self.lattice.offsets;
        let fixed = &self.fixed;
        let (u, b) = (&self.state.u, &self.bias);
        let Work { near_mark, .. } = &mut self.work;
        if near_mark.len() != fixed.len() {
            *near_mark = vec![false; fixed.len()];
        }
        // A fixed cell with a nonzero prescribed value (`!= 0.0` is also
        // true for a NaN, which must reach the sum).
        let hot = |p: usize| {
            let m = fixed[p];
            m != 0 && (0..3).any(|a| m & (1 << a) != 0 && u.c[a][p] != 0.0)
        };
        let mut any_hot = false;
        for &p in cells {
            let pu = p as usize;
            if hot(pu) {
                any_hot = true;
                for &off in offsets {
                    near_mark[(pu as isize + off) as usize] = true;
                }
            }
        }
        let table = &self.effective;
        let tpl = &self.tpl;
        let near_mark = &*near_mark;
        let plan = &self.plan;
        // The sum over the cells, chunk by chunk (the executor's workers
        // share them; the chunk sums are added in chunk order).
        let sum = plan.for_each_chunk::<f32, 0>([], self.exec.get(), &|i, []| {
            let mut sum = 0.0f64;
            for r in plan.chunk_spans(i) {
                for pu in r {
                    let m = fixed[pu];
                    if near_mark[pu] {
                        // (K u_D)_p as `reference::apply_at` with u_D masked in.
                        let t = &table[tpl[pu] as usize];
                        let mut acc = [0.0f32; 3];
                        for (o, &off) in offsets.iter().enumerate() {
                            let j = (pu as isize + off) as usize;
                            let mj = fixed[j];
                            if mj == 0 {
                                continue;
                            }
                            let x: [f32; 3] = std::array::from_fn(|a| {
                                if mj & (1 << a) != 0 { u.c[a][j] } else { 0.0 }
                            });
                            let blk = &t[9 * o..9 * o + 9];
                            for (a, acc) in acc.iter_mut().enumerate() {
                                *acc += blk[3 * a] * x[0]
                                    + blk[3 * a + 1] * x[1]
                                    + blk[3 * a + 2] * x[2];
                            }
                        }
                        for a in 0..3 {
                            if m & (1 << a) == 0 {
                                let r = b.c[a][pu] - acc[a];
                                sum += r as f64 * r as f64;
                            }
                        }
                    } else {
                        for a in 0..3 {
                            if m & (1 << a) == 0 {
                                let r = b.c[a][pu];
                                sum += r as f64 * r as f64;
                            }
                        }
                    }
                }
            }
            sum
        });
        let Work { near_mark, .. } = &mut self.work;
        if any_hot {
            for &p in cells {
                let pu = p as usize;
                if hot(pu) {
                    for &off in offsets {
                        near_mark[(pu as isize + off) as usize] = false;
                    }
                }
            }
        }
        sum.sqrt()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{CnnParams, Components, Grid, Material, Region};

    /// A box, its lowest layer fixed at zero, a few cells held at nonzero
    /// values (as a contact does), random-ish loads; after a step's right-
    /// hand side, the fast reference norm matches the full residual's.
    #[test]
    fn fast_reference_norm_matches_the_full_residual() {
        let grid = Grid::new_box([0.0; 3], 0.01, [9, 7, 6], Material::liver()).unwrap();
        let mut cnn = Cnn::<f32>::new(grid, CnnParams::default()).unwrap();
        for c in cnn.cells_in(&Region::Box {
            min: [-1.0; 3],
            max: [1.0, 1.0, 0.0],
        }) {
            cnn.fix(c, Components::ALL, [0.0; 3]);
        }
        let cells: Vec<_> = cnn.cells().collect();
        for (k, &n) in cells.iter().enumerate() {
            let s = ((k * 7919) % 101) as f64 / 101.0 - 0.5;
            cnn.set_force(n, [s, -0.5 * s, 0.25]);
        }
        let check = |cnn: &mut Cnn<f32>| {
            cnn.set_coefficients(1500.0, 2.25e6);
            cnn.bias.copy_from(&cnn.force);
            cnn.apply_targets();
            let full = cnn.reference_norm();
            let fast = cnn.reference_norm_fast();
            assert!(full > 0.0 && full.is_finite());
            assert!(
                (fast - full).abs() <= 1e-5 * full,
                "fast {fast} vs full {full}"
            );
            full
        };
        // No nonzero prescribed value: the norm of the free loads.
        let rest = check(&mut cnn);
        // Held cells (one near an edge, one inside, one partial): the
        // prescribed values change the norm, and the fast one follows.
        let held = [cells[cells.len() - 1], cells[cells.len() / 2], cells[60]];
        cnn.fix(held[0], Components::ALL, [1e-3, -2e-3, -4e-3]);
        cnn.fix(held[1], Components::ALL, [0.0, 0.0, -3e-3]);
        cnn.fix(held[2], Components::Z, [0.0, 0.0, 5e-3]);
        let pressed = check(&mut cnn);
        assert!((pressed - rest).abs() > 1e-3 * rest, "{pressed} vs {rest}");
        // Again (the scratch marks are cleared between uses), then a NaN
        // prescribed value reaches the norm.
        check(&mut cnn);
        cnn.fix(held[1], Components::ALL, [f64::NAN, 0.0, 0.0]);
        cnn.set_coefficients(1500.0, 2.25e6);
        cnn.bias.copy_from(&cnn.force);
        cnn.apply_targets();
        assert!(cnn.reference_norm().is_nan());
        assert!(cnn.reference_norm_fast().is_nan());
    }

    /// When a step spends its whole iteration budget (a haptic tick's
    /// usual end), the reported residual is CG's recurrence residual, not
    /// a recomputed one: it must match the true `||b - K u|| / ||b - K u_D||`
    /// of the state left, step after step, to within f32 round-off.
    #[test]
    fn budget_end_residual_is_the_true_residual() {
        let grid = Grid::new_box([0.0; 3], 0.01, [10, 8, 6], Material::liver()).unwrap();
        let mut cnn = Cnn::<f32>::new(grid, CnnParams::default()).unwrap();
        for c in cnn.cells_in(&Region::Box {
            min: [-1.0; 3],
            max: [1.0, 1.0, 0.0],
        }) {
            cnn.fix(c, Components::ALL, [0.0; 3]);
        }
        let top = cnn.nearest_cell([0.05, 0.04, 0.06]).unwrap();
        cnn.fix(top, Components::ALL, [0.0, 0.0, -2e-3]);
        let side = cnn.nearest_cell([0.1, 0.04, 0.03]).unwrap();
        cnn.set_force(side, [-0.05, 0.0, 0.0]);
        for budget in [1usize, 3] {
            let opts = SolveOptions {
                max_iterations: budget,
                tolerance: 1e-9,
                ..SolveOptions::default()
            };
            for _ in 0..20 {
                let rep = cnn.step(1e-3, &opts);
                assert_eq!(rep.iterations, budget);
                assert!(!rep.converged);
                let reference = cnn.reference_norm();
                let true_rel = cnn.residual_fast().sqrt() / reference;
                assert!(
                    (rep.relative_residual - true_rel).abs() <= 1e-3 * true_rel + 1e-6,
                    "budget {budget}: reported {} vs true {true_rel}",
                    rep.relative_residual
                );
            }
        }
    }
}
