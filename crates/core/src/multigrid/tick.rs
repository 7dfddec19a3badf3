//! The tick-budgeted quasi-static solver: a fixed amount of relaxation per
//! tick of the haptic loop, warm-started from the last tick.
//!
//! Every method below is started from the displacement the last tick left
//! and recomputes the true residual `r = f - K u` of the current loads and
//! constraints at the start of its work, so a load or a contact that
//! changes between ticks is picked up at once. Per tick, with `k` the
//! steps per tick ([`TickOptions::steps_per_tick`]):
//!
//! | method | one step | fine-grid applications per step |
//! |---|---|---|
//! | [`TickMethod::Jacobi`] | the CNN sweep `u += omega D^-1 r`, `omega = 2 / (lmin + lmax)` | 1 |
//! | [`TickMethod::Chebyshev`] | the Chebyshev-accelerated sweep ([`super::chebyshev`]) | 1 |
//! | [`TickMethod::VCycle`] | `u += V(r)`, one V-cycle on the residual | 1 + the cycle's |
//! | [`TickMethod::MgCg`] | one CG step preconditioned by a V-cycle | 1 + the cycle's (+1 per tick) |
//!
//! **MG-CG across ticks.** The conjugate direction is kept from tick to
//! tick. The first step of a tick uses the true residual (which may belong
//! to new loads or constraints), the direction is updated with the
//! Polak-Ribiere (flexible) coefficient `beta = max(0, z.(r - r_old) /
//! z_old.r_old)`, masked to the current free components, and the step
//! length is the exact line minimum `alpha = r.p / p.K p`. So every step
//! lowers the energy of the current problem whatever changed, and with
//! unchanged loads it is plain preconditioned CG with residual replacement
//! at each tick.

// Component loops (`for a in 0..3`) index several arrays at once.
#![allow(clippy::needless_range_loop)]

use crate::cnn::Cnn;
use crate::kernel;
use crate::real::Real;
use crate::template::TemplateKind;

use super::chebyshev::{ChebyshevState, lanczos_bounds};
use super::cycle::vcycle_fine;
use super::elementwise::{self, Layout};
use super::error::MgError;
use super::hierarchy::{Hierarchy, HierarchyOptions};
use super::step::{Iteration, MgCgVectors, mgcg_iteration};
use super::view::{WorkCount, fine_parts, fine_view};

/// The relaxation a [`TickSolver`] runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TickMethod {
    /// Damped block-Jacobi CNN sweeps.
    Jacobi,
    /// Chebyshev-accelerated CNN sweeps.
    Chebyshev,
    /// Multigrid V-cycles on the residual.
    VCycle,
    /// Conjugate gradients preconditioned by one V-cycle.
    MgCg,
}

impl TickMethod {
    /// Every method, for comparisons.
    pub const ALL: [TickMethod; 4] = [
        TickMethod::Jacobi,
        TickMethod::Chebyshev,
        TickMethod::VCycle,
        TickMethod::MgCg,
    ];
    /// A short name (`jacobi`, `chebyshev`, `vcycle`, `mgcg`).
    pub fn name(self) -> &'static str {
        match self {
            TickMethod::Jacobi => "jacobi",
            TickMethod::Chebyshev => "chebyshev",
            TickMethod::VCycle => "vcycle",
            TickMethod::MgCg => "mgcg",
        }
    }
    /// Parses [`TickMethod::name`].
    pub fn parse(s: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|m| m.name() == s)
    }
}

/// How to build a [`TickSolver`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TickOptions {
    /// The method.
    pub method: TickMethod,
    /// Steps per tick: sweeps (Jacobi, Chebyshev), V-cycles, or CG steps.
    pub steps_per_tick: usize,
    /// The multigrid hierarchy (V-cycle and MG-CG).
    pub hierarchy: HierarchyOptions,
    /// Lanczos steps for the spectral bounds of Jacobi and Chebyshev.
    pub lanczos_steps: usize,
    /// MG-CG: recompute the true residual `f - K u` at the start of every
    /// tick (`true`, the default: loads and constraints may change between
    /// ticks). With `false` the recursive residual of the last step is
    /// carried over, which saves one fine application per tick; the caller
    /// must then call [`TickSolver::restart`] whenever a load or a
    /// constraint changes (the next tick recomputes the residual).
    pub recompute_residual: bool,
}

impl TickOptions {
    /// One step per tick of `method`, default hierarchy.
    pub fn method(method: TickMethod) -> Self {
        Self {
            method,
            steps_per_tick: 1,
            hierarchy: HierarchyOptions::default(),
            lanczos_steps: 80,
            recompute_residual: true,
        }
    }
    /// The same options with `k` steps per tick.
    pub fn with_steps(self, k: usize) -> Self {
        Self {
            steps_per_tick: k,
            ..self
        }
    }
}

/// What one tick did.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct TickReport {
    /// `||f - K u||` (N) over the free components at the start of the
    /// tick's work: the residual the previous tick left, for the loads and
    /// constraints of this one.
    pub start_residual_n: f64,
    /// The work done, in fine-grid operator applications (fine sweep
    /// equivalents; see [`Hierarchy::vcycle_work`]).
    pub work_sweeps: f64,
}

/// A quasi-static solver that spends a fixed amount of work per tick.
///
/// It solves the static equilibrium `K u = f` of the network (the external
/// forces of [`Cnn::set_force`] as the right-hand side, the constraints of
/// [`Cnn::fix`]) in place in the network's displacement, a budget of steps
/// at a time. [`Cnn::reaction`] reads the network's bias, which
/// [`TickSolver::sync_reaction`] sets to the force.
#[derive(Debug, Clone)]
pub struct TickSolver<T: Real> {
    opts: TickOptions,
    hierarchy: Option<Hierarchy<T>>,
    cheb: ChebyshevState,
    omega: f64,
    s: MgCgVectors<T>,
    /// `z_old . r_old` of the last CG step; `None` starts a new direction.
    rz_old: Option<f64>,
    fine_cells: usize,
    /// Spans and runs of the network's cells, for the element-wise loops.
    layout: Layout,
}

impl<T: Real> TickSolver<T> {
    /// Prepares the static problem of `cnn` (coefficients, constraints at
    /// this moment as the supports of the hierarchy) and the method's data:
    /// the hierarchy for V-cycles and MG-CG, the spectral bounds for Jacobi
    /// and Chebyshev.
    pub fn new(cnn: &mut Cnn<T>, opts: TickOptions) -> Result<Self, MgError> {
        if opts.steps_per_tick == 0 {
            return Err(MgError::Options("steps_per_tick must be at least 1"));
        }
        if opts.method == TickMethod::MgCg && cnn.templates.kind == TemplateKind::Fd {
            return Err(MgError::NotSymmetric);
        }
        cnn.set_coefficients(0.0, 0.0);
        let n = cnn.lattice.len();
        let mut s = Self {
            opts,
            hierarchy: None,
            cheb: ChebyshevState {
                lmin: 0.0,
                lmax: 1.0,
                rho: None,
            },
            omega: 1.0,
            s: MgCgVectors::new(n),
            rz_old: None,
            fine_cells: cnn.cell_count(),
            layout: Layout::new(&cnn.plan, &cnn.tpl),
        };
        match opts.method {
            TickMethod::Jacobi | TickMethod::Chebyshev => {
                let v = fine_view(cnn);
                let w = &mut s.s;
                let (lmin, lmax) = lanczos_bounds(
                    &v,
                    opts.lanczos_steps,
                    &mut w.r,
                    &mut w.x,
                    &mut w.p,
                    &mut w.q,
                );
                // Ritz values lie inside the spectrum: widen the top.
                let lmax = 1.05 * lmax;
                s.cheb.lmin = lmin;
                s.cheb.lmax = lmax;
                s.omega = 2.0 / (lmin + lmax);
            }
            TickMethod::VCycle | TickMethod::MgCg => {
                s.hierarchy = Some(Hierarchy::build(cnn, &opts.hierarchy)?);
            }
        }
        Ok(s)
    }

    /// The options.
    pub fn options(&self) -> &TickOptions {
        &self.opts
    }

    /// The multigrid hierarchy, for V-cycles and MG-CG.
    pub fn hierarchy(&self) -> Option<&Hierarchy<T>> {
        self.hierarchy.as_ref()
    }

    /// The spectral bounds `(lmin, lmax)` of `D^-1 K` used by Jacobi and
    /// Chebyshev (zero and one for the multigrid methods).
    pub fn bounds(&self) -> (f64, f64) {
        (self.cheb.lmin, self.cheb.lmax)
    }

    /// Forgets the momentum of Chebyshev and the conjugate direction of
    /// MG-CG (the next tick starts afresh from the current displacement and
    /// recomputes the residual).
    pub fn restart(&mut self) {
        self.cheb.rho = None;
        self.rz_old = None;
    }

    /// The nominal work of one tick in fine sweep equivalents.
    pub fn work_per_tick(&self) -> f64 {
        let k = self.opts.steps_per_tick as f64;
        let v = self.hierarchy.as_ref().map_or(0.0, |h| h.vcycle_work());
        match self.opts.method {
            TickMethod::Jacobi | TickMethod::Chebyshev => k,
            TickMethod::VCycle => k * (1.0 + v),
            TickMethod::MgCg if self.opts.recompute_residual => 1.0 + k * (1.0 + v),
            TickMethod::MgCg => k * (1.0 + v),
        }
    }

    /// Sets the network's bias to the external force, so that
    /// [`Cnn::reaction`] reports the static reactions of the current state.
    pub fn sync_reaction(&self, cnn: &mut Cnn<T>) {
        cnn.bias.copy_from(&cnn.force);
    }

    /// One tick: the budgeted steps on the current loads and constraints,
    /// from the current displacement. Prescribed values are applied first.
    pub fn tick(&mut self, cnn: &mut Cnn<T>) -> TickReport {
        cnn.set_coefficients(0.0, 0.0);
        cnn.apply_targets();
        let fine_cells = self.fine_cells as f64;
        let mut count = WorkCount::default();
        let k = self.opts.steps_per_tick;
        let (v, f, u) = fine_parts(cnn, false);
        let cells = v.op.cells;
        let mut start = f64::NAN;
        match self.opts.method {
            TickMethod::Jacobi => {
                let omega = T::of(self.omega);
                for s in 0..k {
                    let rr = v.residual(f, u, &mut self.s.r);
                    count.cell_applies += fine_cells;
                    if s == 0 {
                        start = rr.sqrt();
                    }
                    v.precondition_in_place(&mut self.s.r);
                    kernel::axpy(cells, omega, &self.s.r, u);
                }
            }
            TickMethod::Chebyshev => {
                for s in 0..k {
                    let rr = self.cheb.step(&v, f, u, &mut self.s.r, &mut self.s.d);
                    count.cell_applies += fine_cells;
                    if s == 0 {
                        start = rr.sqrt();
                    }
                }
            }
            TickMethod::VCycle => {
                let h = self.hierarchy.as_mut().expect("built in new");
                for s in 0..k {
                    let rr = v.residual(f, u, &mut self.s.r);
                    count.cell_applies += fine_cells;
                    if s == 0 {
                        start = rr.sqrt();
                    }
                    vcycle_fine(
                        h,
                        &v,
                        &self.s.r,
                        &mut self.s.x,
                        &mut self.s.t,
                        &mut self.s.d,
                        &mut count,
                    );
                    elementwise::axpy(&self.layout, T::one(), &self.s.x, u);
                }
            }
            TickMethod::MgCg => {
                let h = self.hierarchy.as_mut().expect("built in new");
                if self.opts.recompute_residual || self.rz_old.is_none() {
                    let rr = v.residual(f, u, &mut self.s.r);
                    count.cell_applies += fine_cells;
                    start = rr.sqrt();
                } else {
                    start = v.dot(&self.s.r, &self.s.r).sqrt();
                }
                for _ in 0..k {
                    let it = mgcg_iteration(h, &v, u, &mut self.s, &mut self.rz_old, &mut count);
                    if it == Iteration::BrokeDown {
                        break;
                    }
                }
            }
        }
        let dense = self.hierarchy.as_ref().map_or(0.0, |h| {
            let n = h.coarse.n as f64;
            2.0 * n * n / (2.0 * 27.0 * 9.0 * fine_cells)
        });
        TickReport {
            start_residual_n: start,
            work_sweeps: count.cell_applies / fine_cells + count.dense_solves as f64 * dense,
        }
    }

    /// The static relative residual `||f - K u|| / ||f - K u_D||` over the
    /// free components (`u_D`: the prescribed values alone), as
    /// [`crate::SolveOptions::tolerance`] defines it, of the state as
    /// stored: the products and sums are done in f64 from the working
    /// precision's templates and displacements, so the measurement adds no
    /// round-off of its own (in f32 arithmetic the residual of a 50,000-node
    /// liver cannot be resolved much below 1e-3, see `docs/solver.md`).
    /// Costs about two operator applications, not counted in any tick. Zero
    /// when nothing loads the free components.
    pub fn relative_residual(&mut self, cnn: &mut Cnn<T>) -> f64 {
        cnn.set_coefficients(0.0, 0.0);
        cnn.apply_targets();
        let (v, f, u) = fine_parts(cnn, false);
        let (mut rr, mut reference) = (0.0f64, 0.0f64);
        for &p in v.op.cells {
            let p = p as usize;
            let t = &v.op.table[v.op.tpl[p] as usize];
            let m = v.fixed[p];
            let mut ku = [0.0f64; 3];
            let mut kd = [0.0f64; 3];
            for (o, &off) in v.op.offsets.iter().enumerate() {
                let j = (p as isize + off) as usize;
                let mj = v.fixed[j];
                for a in 0..3 {
                    for b in 0..3 {
                        let k = t[9 * o + 3 * a + b].to_f64x();
                        let x = u.c[b][j].to_f64x();
                        ku[a] += k * x;
                        if mj & (1 << b) != 0 {
                            kd[a] += k * x;
                        }
                    }
                }
            }
            for a in 0..3 {
                if m & (1 << a) == 0 {
                    let fa = f.c[a][p].to_f64x();
                    rr += (fa - ku[a]).powi(2);
                    reference += (fa - kd[a]).powi(2);
                }
            }
        }
        if reference > 0.0 {
            (rr / reference).sqrt()
        } else {
            0.0
        }
    }
}

/// The outcome of [`residual_ticks`].
#[derive(Debug, Clone, PartialEq)]
pub struct ResidualTicks {
    /// Ticks until the relative residual fell to the tolerance; `None` if
    /// it did not within the limit.
    pub ticks: Option<usize>,
    /// The relative residual after every tick (entry 0: before the first).
    pub history: Vec<f64>,
    /// Mean work per tick (fine sweep equivalents, counted).
    pub work_per_tick: f64,
}

/// Counts the ticks of `solver` until the static relative residual of the
/// network's current loads and constraints is at most `tolerance`, at most
/// `max_ticks`. Call it right after the step load (a new force or
/// displacement), with the displacement of before the step as the warm
/// start. The residual is measured after every tick, outside the tick's
/// budget.
pub fn residual_ticks<T: Real>(
    cnn: &mut Cnn<T>,
    solver: &mut TickSolver<T>,
    tolerance: f64,
    max_ticks: usize,
) -> ResidualTicks {
    let mut history = vec![solver.relative_residual(cnn)];
    let mut work = 0.0;
    let mut ticks = None;
    if history[0] <= tolerance {
        ticks = Some(0);
    }
    let mut done = 0;
    while ticks.is_none() && done < max_ticks {
        work += solver.tick(cnn).work_sweeps;
        done += 1;
        let rel = solver.relative_residual(cnn);
        history.push(rel);
        if rel <= tolerance {
            ticks = Some(done);
        }
    }
    ResidualTicks {
        ticks,
        history,
        work_per_tick: if done > 0 { work / done as f64 } else { 0.0 },
    }
}
