//! Conjugate gradients preconditioned by a multigrid V-cycle, as the
//! relaxation of a solve or a dynamic step ([`crate::Method::MgCg`]).
//!
//! The cell-update preconditioner of [`crate::Method::Cg`] removes the
//! error of wavelength `lambda` in about `lambda / h` iterations, so on a
//! fine organ the smooth modes of a step (the whole organ giving way under
//! the tool) need hundreds of iterations; one V-cycle of the step's own
//! operator `A = K + cv C + cm M` ([`Hierarchy::build_current`]) takes out
//! every wavelength at once, and CG on top of it reaches a tolerance in a
//! number of iterations that does not grow with the grid.
//!
//! The hierarchy is built on the first relaxation with a given `(cv, cm)`
//! and kept ([`StepCache`]: the last two, a BDF1 start and the BDF2 steps
//! after it); a new material drops it. Its coarse levels keep the
//! constraints of the moment it was built as supports; later constraints
//! (the cells a tool holds) are masked out of every CG direction, so the
//! preconditioner stays symmetric positive definite on the free components
//! and only its strength near a changed constraint differs.
//!
//! The network's own relaxation (the cell update) is used instead where the
//! hierarchy cannot be built: non-symmetric (`fd`) templates, or a
//! coarsest level too large for its dense solve.

// Component loops (`for a in 0..3`) index several arrays at once.
#![allow(clippy::needless_range_loop)]

use crate::cnn::Cnn;
use crate::field::Field3;
use crate::real::Real;
use crate::solver::{MAX_CG_RESTARTS, SolveOptions, SolveReport, flush_floor};
use crate::template::TemplateKind;

use super::cycle::vcycle_fine;
use super::elementwise;
use super::hierarchy::{Hierarchy, HierarchyOptions};
use super::view::{View, WorkCount, fine_parts, fine_view};

/// Hierarchies kept per network: a BDF1 start and the BDF2 steps after it,
/// or the three that cover a range of time steps ([`Cnn::prepare_mgcg`]:
/// the two loops' 5 to 80 ms, a `cv` range of 24).
const CACHED: usize = 3;

/// A hierarchy built for `(cv, cm)` preconditions the steps with `cv` down
/// to this factor smaller (time steps up to this factor longer)...
pub const COVER_CV: f64 = 4.0;
/// ... and `cm` down to this factor smaller.
pub const COVER_CM: f64 = 16.0;

/// The hierarchies and the CG vectors of [`crate::Method::MgCg`], kept in
/// the network between relaxations.
#[derive(Debug, Clone)]
pub(crate) struct StepCache<T: Real> {
    /// Most recently used last, each with the `(cv, cm)` it was built for.
    hierarchies: Vec<Hierarchy<T>>,
    vectors: Option<MgCgVectors<T>>,
    /// Set when the hierarchy cannot be built for this network.
    unavailable: bool,
    /// Hierarchies built and smoother bounds estimated so far.
    builds: u64,
}

impl<T: Real> Default for StepCache<T> {
    fn default() -> Self {
        Self {
            hierarchies: Vec::new(),
            vectors: None,
            unavailable: false,
            builds: 0,
        }
    }
}

impl<T: Real> StepCache<T> {
    /// Forgets the hierarchies (the templates changed).
    pub(crate) fn clear(&mut self) {
        self.hierarchies.clear();
        self.unavailable = false;
    }
}

/// Scratch of one MG-CG iteration.
#[derive(Debug, Clone)]
pub(crate) struct MgCgVectors<T: Real> {
    pub r: Field3<T>,
    pub r_old: Field3<T>,
    pub x: Field3<T>,
    pub t: Field3<T>,
    pub d: Field3<T>,
    pub p: Field3<T>,
    pub q: Field3<T>,
}

impl<T: Real> MgCgVectors<T> {
    pub(crate) fn new(n: usize) -> Self {
        let z = || Field3::zeros(n);
        Self {
            r: z(),
            r_old: z(),
            x: z(),
            t: z(),
            d: z(),
            p: z(),
            q: z(),
        }
    }
}

/// Why an MG-CG iteration stopped.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Iteration {
    /// It took its step.
    Stepped,
    /// The direction's curvature was not positive or not finite: converged
    /// to round-off, or broken down (start afresh from the true residual).
    BrokeDown,
}

/// One flexible MG-CG iteration from the residual in `s.r` (`b - A u` of
/// the current right-hand side): `z = V(r)`, the Polak-Ribiere direction
/// `p = z + beta p` masked to the current free components (`beta = max(0,
/// z.(r - r_old) / z_old.r_old)`, zero when `rz_old` is `None`), and the
/// exact line minimum `alpha = r.p / p.A p`; updates `u`, `s.r`, `s.r_old`
/// and `rz_old`. Shared by the step's relaxation and the
/// [`super::TickSolver`].
pub(crate) fn mgcg_iteration<T: Real>(
    h: &mut Hierarchy<T>,
    v: &View<'_, T>,
    u: &mut Field3<T>,
    s: &mut MgCgVectors<T>,
    rz_old: &mut Option<f64>,
    count: &mut WorkCount,
) -> Iteration {
    vcycle_fine(h, v, &s.r, &mut s.x, &mut s.t, &mut s.d, count);
    let lay = &h.fine_layout;
    let z = &s.x;
    let (rz, zr_old) = elementwise::dot2(lay, z, &s.r, &s.r_old);
    let beta = match *rz_old {
        Some(old) if old > 0.0 => ((rz - zr_old) / old).max(0.0),
        _ => 0.0,
    };
    let rp = elementwise::xpby_masked_dot(lay, v.fixed, z, T::of(beta), &mut s.p, &s.r);
    let pq = v.apply_dot(&s.p, &mut s.q);
    count.cell_applies += v.cells() as f64;
    if !(pq > 0.0 && pq.is_finite() && rp.is_finite()) {
        *rz_old = None;
        return Iteration::BrokeDown;
    }
    let alpha = rp / pq;
    // u += alpha p; r_old = r, r = r_old - alpha q
    std::mem::swap(&mut s.r, &mut s.r_old);
    elementwise::cg_update(lay, T::of(alpha), &s.p, &s.q, u, &s.r_old, &mut s.r);
    *rz_old = Some(rz);
    Iteration::Stepped
}

impl<T: Real> Cnn<T> {
    /// The relaxation of [`crate::Method::MgCg`] (module docs): the bias as
    /// the right-hand side, the current effective operator and constraints,
    /// warm-started from the current displacement. `None` when no
    /// hierarchy can be built for this network (the caller relaxes with
    /// the cell update instead).
    pub(crate) fn relax_mgcg(&mut self, opts: &SolveOptions) -> Option<SolveReport> {
        let slot = self.step_hierarchy()?;
        let min_it = self.min_mgcg_iterations.min(opts.max_iterations);
        let reference = self.reference_norm_any();
        if reference <= flush_floor::<T>() || !reference.is_finite() {
            return Some(self.zero_free(reference));
        }
        let n = self.lattice.len();
        let mut cache = std::mem::take(&mut self.mg);
        let s = cache.vectors.get_or_insert_with(|| MgCgVectors::new(n));
        let h = &mut cache.hierarchies[slot];
        let (v, b, u) = fine_parts(self, true);
        let mut count = WorkCount::default();
        let mut rel = v.residual(b, u, &mut s.r).sqrt() / reference;
        let mut it = 0;
        // As in the cell-update CG: the recursive residual drifts from the
        // true one in low precision, so a miss of the true residual
        // restarts from it (a few times at most).
        let mut restarts = 0;
        while (rel > opts.tolerance || it < min_it)
            && it < opts.max_iterations
            && restarts <= MAX_CG_RESTARTS
        {
            restarts += 1;
            let mut rz_old = None;
            while it < opts.max_iterations {
                it += 1;
                if mgcg_iteration(h, &v, u, s, &mut rz_old, &mut count) == Iteration::BrokeDown {
                    break;
                }
                rel = v.dot(&s.r, &s.r).sqrt() / reference;
                if (rel <= opts.tolerance && it >= min_it) || !rel.is_finite() {
                    break;
                }
            }
            rel = v.residual(b, u, &mut s.r).sqrt() / reference;
            if !rel.is_finite() {
                break;
            }
        }
        self.mg = cache;
        let saturated = self.saturate();
        Some(SolveReport {
            iterations: it,
            relative_residual: rel,
            converged: rel <= opts.tolerance,
            saturated,
        })
    }

    /// The index in the cache of the hierarchy for the current `(cv, cm)`:
    /// one built for them, else one that covers them (built for at most
    /// [`COVER_CV`] times `cv` and [`COVER_CM`] times `cm`, and not less),
    /// else a new one; `None` when none can be built.
    fn step_hierarchy(&mut self) -> Option<usize> {
        if self.mg.unavailable || self.templates.kind == TemplateKind::Fd {
            return None;
        }
        let (cv, cm) = self.coeffs;
        let covers = |h: &Hierarchy<T>| {
            let (bv, bm) = h.coefficients();
            bv >= cv && bv <= COVER_CV * cv && bm >= cm && bm <= COVER_CM * cm
        };
        let hs = &self.mg.hierarchies;
        let found = hs
            .iter()
            .position(|h| h.coefficients() == (cv, cm))
            .or_else(|| hs.iter().position(covers));
        let mut h = match found {
            Some(i) => self.mg.hierarchies.remove(i),
            None => match Hierarchy::build_current(self, &HierarchyOptions::default()) {
                Ok(h) => {
                    self.mg.builds += 1;
                    h
                }
                Err(_) => {
                    self.mg.unavailable = true;
                    return None;
                }
            },
        };
        let (lv, lm) = h.tuned_down_to;
        if cv < lv || cm < lm {
            // The fine smoother's bound must hold for this operator too: a
            // stiffer hierarchy's coarse levels under-correct (safe), but
            // the Chebyshev smoother must not underestimate the fine
            // spectrum. The bound is the largest of its estimates at the
            // coefficients it has seen, taken to hold between them.
            let n = self.lattice.len();
            let (mut a, mut b) = (Field3::zeros(n), Field3::zeros(n));
            let lmax = super::chebyshev::lambda_max(&fine_view(self), &mut a, &mut b, 20);
            h.fine_lambda_max = h.fine_lambda_max.max(lmax);
            h.tuned_down_to = (lv.min(cv), lm.min(cm));
            self.mg.builds += 1;
        }
        if self.mg.hierarchies.len() == CACHED {
            self.mg.hierarchies.remove(0);
        }
        self.mg.hierarchies.push(h);
        Some(self.mg.hierarchies.len() - 1)
    }

    /// Builds the multigrid hierarchies [`crate::Method::MgCg`] needs for
    /// dynamic steps of `min_dt_s` to `max_dt_s` (s), BDF2 steps and their
    /// backward Euler starts, so that no step in the range builds or
    /// estimates anything. A step's operator has `cm = cv^2` (`cv = a0 /
    /// dt`, `1 <= a0 <= 3/2` within the range), from `cv = 1.5 / min_dt_s`
    /// (a BDF2 step of `min_dt_s`) down to `1 / max_dt_s` (a backward
    /// Euler step of `max_dt_s`); a hierarchy covers a factor [`COVER_CV`]
    /// of it, so the first is built for the stiffest step and each next
    /// one just below the last one's reach, each with its smoother bound
    /// estimated for the softest step it covers. A range wider than the
    /// cache holds (three hierarchies, a `cv` range of `COVER_CV^3`)
    /// is prepared from its stiff end. Building takes many operator
    /// applications (`hapticell bench`'s liver case times one): a
    /// real-time caller does it before its loop starts instead of in its
    /// first steps.
    pub fn prepare_mgcg(&mut self, min_dt_s: f64, max_dt_s: f64) {
        // `tests/engine_multigrid.rs` (`prepared_range`) checks that no step in
        // the range builds anything after this.
        if !(min_dt_s.is_finite() && min_dt_s > 0.0 && max_dt_s.is_finite()) {
            return;
        }
        let softest = 1.0 / max_dt_s.max(min_dt_s);
        let saved = self.coeffs;
        let mut cv = 1.5 / min_dt_s;
        for _ in 0..CACHED {
            // Built for `cv`, then its bound for the softest it covers.
            let low = (cv / COVER_CV).max(softest);
            let built = [cv, low].into_iter().all(|c| {
                self.set_coefficients(c, c * c);
                self.step_hierarchy().is_some()
            });
            if !built || low <= softest {
                break;
            }
            // The next hierarchy starts just below this one's reach.
            cv = low * (1.0 - 1e-9);
        }
        if saved.0.is_finite() {
            self.set_coefficients(saved.0, saved.1);
        }
    }

    /// How many multigrid hierarchies [`crate::Method::MgCg`] has built and
    /// how many smoother bounds it has estimated for this network: work of
    /// many operator applications each, which a real-time caller does up
    /// front ([`Cnn::prepare_mgcg`]).
    pub fn mgcg_preparations(&self) -> u64 {
        self.mg.builds
    }
}
