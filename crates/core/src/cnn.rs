//! The cellular neural network: cells, their state, the templates that
//! couple them, and the Chua-Yang cell equation whose relaxation is the
//! solver.
//!
//! # The cell equation (paper eq. 1-2)
//!
//! Each cell `i` (a grid node of an active cube) has a three-layer state
//! `x_i` (the x, y, z displacement normalised by the displacement scale
//! `s`, see [`CnnParams::displacement_scale_m`]) and an output
//! `y_i = sat(x_i) = 0.5 (|x_i + 1| - |x_i - 1|)`, so the displacement
//! `u_i = s y_i` is limited to `|u| <= s` per component: a deliberate
//! displacement limit, far beyond any tissue deformation by default.
//!
//! With `C = R = 1` and a pseudo-time step `omega`, forward Euler on
//!
//! ```text
//! dx_i/dtau = -x_i + sum_j A(i, j) y_j + sum_j B(i, j) u_j + I_i
//! ```
//!
//! with the **feedback template** `A(i,i) = (1 - omega) 1`,
//! `A(i, j) = -omega D_i^-1 K_ij` (j != i), the **control template** `B`
//! acting on the inputs (the previous time levels, see the dynamic step),
//! and the **bias** `I_i = omega D_i^-1 f_i / s`, is the damped block-Jacobi
//! sweep
//!
//! ```text
//! u_i <- sat( u_i + omega D_i^-1 (b_i - (K u)_i) )
//! ```
//!
//! where `K` is the (effective) stiffness template and `D_i` its 3x3 centre
//! block. Its fixed point is the equilibrium `K u = b`: relaxing the network
//! is solving the discretised Navier-Cauchy (or Kelvin-Voigt) equations. The
//! solvers in [`crate::solver`] accelerate this relaxation (conjugate
//! gradients with the cell update as preconditioner) without changing the
//! fixed point.

// Component loops (`for a in 0..3`) index several arrays at once, as the
// formulas do.
#![allow(clippy::needless_range_loop)]

use thiserror::Error;

use crate::exec::ExecHandle;
use crate::field::Field3;
use crate::grid::Grid;
use crate::kernel::fast::Plan;
use crate::kernel::{self, Mask, Operator, TEMPLATE_LEN};
use crate::lattice::Lattice;
use crate::real::Real;
use crate::region::Region;
use crate::template::{CENTER, NO_CUBE, TemplateKind, TemplateSet};

/// A cell of the network: a padded lattice index. Get one from
/// [`Cnn::node`], [`Cnn::nearest_cell`] or [`Cnn::cells_in`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct NodeId(pub u32);

impl NodeId {
    /// The padded lattice index.
    #[inline]
    pub fn index(self) -> usize {
        self.0 as usize
    }
}

/// Which displacement components a constraint holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Components(pub Mask);

impl Components {
    /// x only.
    pub const X: Self = Self(1);
    /// y only.
    pub const Y: Self = Self(2);
    /// z only.
    pub const Z: Self = Self(4);
    /// All three.
    pub const ALL: Self = Self(7);
    /// None.
    pub const NONE: Self = Self(0);
    /// Whether component `a` (0, 1, 2) is included.
    pub fn has(self, a: usize) -> bool {
        self.0 & (1 << a) != 0
    }
    /// Union.
    pub fn with(self, other: Self) -> Self {
        Self(self.0 | other.0)
    }
    /// From component names `"x"`, `"y"`, `"z"`.
    pub fn parse(names: &[&str]) -> Option<Self> {
        let mut m = 0;
        for n in names {
            m |= match *n {
                "x" => 1,
                "y" => 2,
                "z" => 4,
                _ => return None,
            };
        }
        Some(Self(m))
    }
}

/// Why a network could not be built.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum CnnError {
    /// The displacement scale is not a positive finite number.
    #[error("displacement scale {0} m must be a positive finite number")]
    Scale(f64),
}

/// How to build a network.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CnnParams {
    /// The template builder.
    pub templates: TemplateKind,
    /// The displacement scale `s` (m): outputs saturate at `|u| = s` per
    /// component. `None` takes the grid's largest extent: a displacement as
    /// large as the organ itself is outside linear elasticity anyway, so the
    /// saturation only catches runaway states.
    pub displacement_scale_m: Option<f64>,
}

impl Default for CnnParams {
    fn default() -> Self {
        Self {
            templates: TemplateKind::Hex,
            displacement_scale_m: None,
        }
    }
}

/// The network's state and its history for the time integrator.
#[derive(Debug, Clone)]
pub(crate) struct State<T> {
    /// Displacement at the current time level (m).
    pub u: Field3<T>,
    /// Displacement one level back (m).
    pub u_prev: Field3<T>,
    /// Velocity at the current level (m/s).
    pub v: Field3<T>,
    /// Velocity one level back (m/s).
    pub v_prev: Field3<T>,
    /// The BDF2 history displacement `(4 u_n - u_(n-1)) / 3` of the last step.
    pub ubar: Field3<T>,
}

/// Scratch vectors of the solvers (allocated once).
#[derive(Debug, Clone)]
pub(crate) struct Work<T> {
    pub r: Field3<T>,
    pub z: Field3<T>,
    pub p: Field3<T>,
    pub q: Field3<T>,
    /// BiCGStab only (non-symmetric `fd` operators); empty otherwise.
    pub rhat: Field3<T>,
    /// BiCGStab only.
    pub v: Field3<T>,
    /// BiCGStab only.
    pub y: Field3<T>,
    /// Scratch of the fast reference norm, one flag per padded node: the
    /// nodes within one stencil offset of a prescribed nonzero value (all
    /// false between uses; allocated here so that ticks allocate nothing).
    pub near_mark: Vec<bool>,
}

/// The cellular neural network of a grid: templates, state, constraints
/// and loads, in structs of arrays over the padded lattice.
#[derive(Debug, Clone)]
pub struct Cnn<T: Real> {
    pub(crate) grid: Grid,
    pub(crate) lattice: Lattice,
    pub(crate) templates: TemplateSet,
    /// Template id per padded node.
    pub(crate) tpl: Vec<u32>,
    pub(crate) elastic: Vec<[T; TEMPLATE_LEN]>,
    pub(crate) viscous: Vec<[T; TEMPLATE_LEN]>,
    pub(crate) mass: Vec<T>,
    /// Effective template `K + cv C + cm M` for the current coefficients.
    pub(crate) effective: Vec<[T; TEMPLATE_LEN]>,
    pub(crate) block_inv: Vec<[T; 9]>,
    pub(crate) diag_inv: Vec<[T; 3]>,
    /// `(cv, cm)` of `effective`.
    pub(crate) coeffs: (f64, f64),
    pub(crate) fixed: Vec<Mask>,
    pub(crate) target: Field3<T>,
    pub(crate) force: Field3<T>,
    pub(crate) bias: Field3<T>,
    pub(crate) state: State<T>,
    pub(crate) work: Work<T>,
    pub(crate) scale: T,
    pub(crate) time_s: f64,
    pub(crate) steps: u64,
    pub(crate) omega: Option<f64>,
    /// Whether the next dynamic step starts the history afresh (BDF1).
    pub(crate) restart: bool,
    /// The last dynamic step's `dt` (s): the next step's BDF2 weights
    /// follow the ratio of the two.
    pub(crate) last_dt_s: f64,
    /// Whether [`Cnn::step`] warm-starts from the extrapolated state.
    pub(crate) extrapolate_warm_start: bool,
    /// Least iterations of a multigrid-CG relaxation
    /// ([`Cnn::set_min_mgcg_iterations`]).
    pub(crate) min_mgcg_iterations: usize,
    /// The fast kernels' plan (runs, chunks, nonzero coefficients).
    pub(crate) plan: Plan,
    /// Whether f32 solves use the fast kernels (default) or the reference.
    pub(crate) fast: bool,
    /// Who runs the fast kernels' chunks.
    pub(crate) exec: ExecHandle,
    /// The multigrid hierarchies of [`crate::Method::MgCg`].
    pub(crate) mg: crate::multigrid::step::StepCache<T>,
}

impl<T: Real> Cnn<T> {
    /// Builds the network of `grid`: templates, zero state, no constraints.
    pub fn new(grid: Grid, params: CnnParams) -> Result<Self, CnnError> {
        let lattice = Lattice::new(&grid);
        let templates = TemplateSet::build(&grid, params.templates);
        let n = lattice.len();
        let mut tpl = vec![0u32; n];
        for (g, &t) in templates.node_template.iter().enumerate() {
            tpl[lattice.padded(g)] = t;
        }
        let extent = grid
            .cubes()
            .iter()
            .map(|&c| c as f64 * grid.spacing_m())
            .fold(0.0, f64::max);
        let scale = params.displacement_scale_m.unwrap_or(extent);
        if !(scale.is_finite() && scale > 0.0) {
            return Err(CnnError::Scale(scale));
        }
        let fd = params.templates == TemplateKind::Fd;
        let mut cnn = Self {
            grid,
            lattice,
            tpl,
            elastic: Vec::new(),
            viscous: Vec::new(),
            mass: Vec::new(),
            effective: Vec::new(),
            block_inv: Vec::new(),
            diag_inv: Vec::new(),
            coeffs: (f64::NAN, f64::NAN),
            fixed: vec![0; n],
            target: Field3::zeros(n),
            force: Field3::zeros(n),
            bias: Field3::zeros(n),
            state: State {
                u: Field3::zeros(n),
                u_prev: Field3::zeros(n),
                v: Field3::zeros(n),
                v_prev: Field3::zeros(n),
                ubar: Field3::zeros(n),
            },
            work: Work {
                r: Field3::zeros(n),
                z: Field3::zeros(n),
                p: Field3::zeros(n),
                q: Field3::zeros(n),
                rhat: Field3::zeros(if fd { n } else { 0 }),
                v: Field3::zeros(if fd { n } else { 0 }),
                y: Field3::zeros(if fd { n } else { 0 }),
                near_mark: vec![false; n],
            },
            scale: T::of(scale),
            time_s: 0.0,
            steps: 0,
            omega: None,
            restart: true,
            last_dt_s: 0.0,
            extrapolate_warm_start: true,
            min_mgcg_iterations: 0,
            plan: Plan::new(&[], &[], &[0; crate::template::NEIGHBOURS], 0, |_, _| false),
            fast: true,
            exec: ExecHandle::default(),
            mg: Default::default(),
            templates,
        };
        cnn.load_tables();
        cnn.set_coefficients(0.0, 0.0);
        Ok(cnn)
    }

    /// Converts the f64 templates to the working precision.
    fn load_tables(&mut self) {
        let conv = |t: &crate::template::Template| {
            let mut out = [T::zero(); TEMPLATE_LEN];
            for (o, blk) in t.iter().enumerate() {
                for q in 0..9 {
                    out[9 * o + q] = T::of(blk[q]);
                }
            }
            out
        };
        self.elastic = self.templates.elastic.iter().map(conv).collect();
        self.viscous = self.templates.viscous.iter().map(conv).collect();
        self.mass = self.templates.mass_kg.iter().map(|&m| T::of(m)).collect();
        self.coeffs = (f64::NAN, f64::NAN);
        self.omega = None;
        let level = self.plan.level();
        let ts = &self.templates;
        self.plan = Plan::new(
            &self.lattice.cells,
            &self.tpl,
            &self.lattice.offsets,
            ts.elastic.len(),
            |t, q| {
                let (o, k) = (q / 9, q % 9);
                ts.elastic[t][o][k] != 0.0
                    || ts.viscous[t][o][k] != 0.0
                    || (o == CENTER && k % 4 == 0 && ts.mass_kg[t] != 0.0)
            },
        );
        // A rebuilt plan (new materials) keeps a pinned level.
        self.plan.set_level(level);
    }

    /// Sets the effective template `K + cv C + cm M` (cv in 1/s, cm in
    /// 1/s^2) and its centre-block inverses; a no-op if unchanged.
    pub(crate) fn set_coefficients(&mut self, cv: f64, cm: f64) {
        if self.coeffs == (cv, cm) {
            return;
        }
        self.coeffs = (cv, cm);
        self.omega = None;
        let (tcv, tcm) = (T::of(cv), T::of(cm));
        let nt = self.elastic.len();
        self.effective.resize(nt, [T::zero(); TEMPLATE_LEN]);
        self.block_inv.resize(nt, [T::zero(); 9]);
        self.diag_inv.resize(nt, [T::zero(); 3]);
        for t in 0..nt {
            let e = &mut self.effective[t];
            for q in 0..TEMPLATE_LEN {
                e[q] = self.elastic[t][q] + tcv * self.viscous[t][q];
            }
            for a in 0..3 {
                e[9 * CENTER + 4 * a] += tcm * self.mass[t];
            }
            let c: [f64; 9] = std::array::from_fn(|q| e[9 * CENTER + q].to_f64x());
            let inv = invert3(&c).unwrap_or([0.0; 9]);
            self.block_inv[t] = inv.map(T::of);
            self.diag_inv[t] = std::array::from_fn(|a| {
                let d = c[4 * a];
                if d > 0.0 { T::of(1.0 / d) } else { T::zero() }
            });
        }
    }

    pub(crate) fn operator(&self) -> Operator<'_, T> {
        Operator::new(&self.effective, &self.tpl, &self.lattice)
    }

    /// The fast kernels' plan of this network (its runs, chunks and
    /// nonzero coefficients; see [`crate::kernel::fast`]).
    pub fn plan(&self) -> &Plan {
        &self.plan
    }

    /// The plan, mutably: e.g. to pin its SIMD level
    /// ([`Plan::set_level`]) for a comparison.
    pub fn plan_mut(&mut self) -> &mut Plan {
        &mut self.plan
    }

    /// Makes f32 solves and steps use the fast kernels (`true`, the
    /// default) or the reference kernels (`false`, the oracle; f64 always
    /// uses the reference kernels).
    pub fn set_fast(&mut self, fast: bool) {
        self.fast = fast;
    }

    /// Whether f32 solves use the fast kernels.
    pub fn is_fast(&self) -> bool {
        self.fast
    }

    /// Sets who runs the fast kernels' chunks (default
    /// [`crate::exec::Serial`]; the runtime's worker pool shares them
    /// between threads). The results do not depend on it (fixed chunks,
    /// reductions in chunk order). Clones of the network share it.
    pub fn set_executor(&mut self, exec: ExecHandle) {
        self.exec = exec;
    }

    /// Who runs the fast kernels' chunks.
    pub fn executor(&self) -> &ExecHandle {
        &self.exec
    }

    /// The grid the network was built from.
    pub fn grid(&self) -> &Grid {
        &self.grid
    }
    /// The padded lattice layout.
    pub fn lattice(&self) -> &Lattice {
        &self.lattice
    }
    /// The templates (f64, as built).
    pub fn templates(&self) -> &TemplateSet {
        &self.templates
    }
    /// Number of cells.
    pub fn cell_count(&self) -> usize {
        self.lattice.cells.len()
    }
    /// Every cell.
    pub fn cells(&self) -> impl ExactSizeIterator<Item = NodeId> + '_ {
        self.lattice.cells.iter().map(|&p| NodeId(p))
    }
    /// Simulated time (s) advanced by [`Cnn::step`].
    pub fn time_s(&self) -> f64 {
        self.time_s
    }
    /// Number of dynamic steps taken.
    pub fn steps(&self) -> u64 {
        self.steps
    }
    /// The displacement scale `s` (m) at which outputs saturate.
    pub fn displacement_scale_m(&self) -> f64 {
        self.scale.to_f64x()
    }

    /// The cell at grid node `(i, j, k)`, if that node is a cell.
    pub fn node(&self, i: usize, j: usize, k: usize) -> Option<NodeId> {
        let g = self.lattice.grid_nodes;
        if i >= g[0] || j >= g[1] || k >= g[2] {
            return None;
        }
        let p = self.lattice.padded_ijk(i, j, k);
        (self.tpl[p] != 0).then_some(NodeId(p as u32))
    }

    /// Grid node `(i, j, k)` of a cell.
    pub fn ijk(&self, n: NodeId) -> [usize; 3] {
        self.lattice.grid_ijk(n.index())
    }

    /// Rest position of a cell (m).
    pub fn position(&self, n: NodeId) -> [f64; 3] {
        let [i, j, k] = self.ijk(n);
        self.grid.node_position(i, j, k)
    }

    /// Whether a cell lies on the free surface (some of its cubes inactive).
    pub fn is_surface(&self, n: NodeId) -> bool {
        let key = &self.templates.keys[self.tpl[n.index()] as usize];
        key.contains(&NO_CUBE)
    }

    /// The cell nearest to a point (m).
    pub fn nearest_cell(&self, p: [f64; 3]) -> Option<NodeId> {
        let [i, j, k] = self.grid.nearest_cell(p)?;
        self.node(i, j, k)
    }

    /// Every cell whose rest position lies in `region`.
    pub fn cells_in(&self, region: &Region) -> Vec<NodeId> {
        self.cells()
            .filter(|&n| region.contains(self.position(n)))
            .collect()
    }

    /// Lumped mass of a cell (kg).
    pub fn mass_kg(&self, n: NodeId) -> f64 {
        self.templates.mass_kg[self.tpl[n.index()] as usize]
    }

    // ----- constraints -------------------------------------------------

    /// Holds components `comps` of cell `n` at `value` (m). Components not
    /// in `comps` keep their previous constraint state.
    pub fn fix(&mut self, n: NodeId, comps: Components, value: [f64; 3]) {
        let p = n.index();
        self.fixed[p] |= comps.0;
        for a in 0..3 {
            if comps.has(a) {
                self.target.c[a][p] = T::of(value[a]);
            }
        }
    }

    /// Changes the prescribed value of the fixed components of `n` (m); the
    /// value is applied at the next solve or step.
    pub fn set_prescribed(&mut self, n: NodeId, value: [f64; 3]) {
        let p = n.index();
        for a in 0..3 {
            self.target.c[a][p] = T::of(value[a]);
        }
    }

    /// Frees every component of `n`.
    pub fn release(&mut self, n: NodeId) {
        self.fixed[n.index()] = 0;
    }

    /// Frees components `comps` of `n`; its other components keep their
    /// constraint and prescribed value (e.g. a contact releasing the
    /// components it held without touching a scenario's roller support).
    pub fn release_components(&mut self, n: NodeId, comps: Components) {
        self.fixed[n.index()] &= !comps.0;
    }

    /// Frees every cell.
    pub fn clear_constraints(&mut self) {
        self.fixed.iter_mut().for_each(|m| *m = 0);
    }

    /// The fixed components of `n`.
    pub fn fixed(&self, n: NodeId) -> Components {
        Components(self.fixed[n.index()])
    }

    // ----- loads ------------------------------------------------------

    /// Sets the external nodal force on `n` (N).
    pub fn set_force(&mut self, n: NodeId, f: [f64; 3]) {
        self.force.set(n.index(), f.map(T::of));
    }

    /// Adds to the external nodal force on `n` (N).
    pub fn add_force(&mut self, n: NodeId, f: [f64; 3]) {
        let p = n.index();
        for a in 0..3 {
            self.force.c[a][p] += T::of(f[a]);
        }
    }

    /// The external nodal force on `n` (N).
    pub fn force(&self, n: NodeId) -> [f64; 3] {
        self.force.get(n.index()).map(|x| x.to_f64x())
    }

    /// Removes every external force.
    pub fn clear_forces(&mut self) {
        self.force.fill_zero();
    }

    /// The nodal forces of a traction `t` (Pa) on the free boundary faces
    /// whose centres lie in `region`: each face gives a quarter of
    /// `t * h^2` to each of its four nodes. Returns `(node, force in N)`
    /// pairs (one per face corner; a node may repeat) and the face count.
    pub fn traction_forces(
        &self,
        region: &Region,
        t: [f64; 3],
    ) -> (Vec<(NodeId, [f64; 3])>, usize) {
        let g = &self.grid;
        let h = g.spacing_m();
        let c = g.cubes();
        let quarter = t.map(|x| x * h * h / 4.0);
        let mut out = Vec::new();
        let mut faces = 0;
        for k in 0..c[2] {
            for j in 0..c[1] {
                for i in 0..c[0] {
                    let (ii, jj, kk) = (i as isize, j as isize, k as isize);
                    if !g.is_active(ii, jj, kk) {
                        continue;
                    }
                    for axis in 0..3 {
                        for side in [-1isize, 1] {
                            let mut nb = [ii, jj, kk];
                            nb[axis] += side;
                            if g.is_active(nb[0], nb[1], nb[2]) {
                                continue;
                            }
                            let mut centre = g.cube_center(i, j, k);
                            centre[axis] += side as f64 * h / 2.0;
                            if !region.contains(centre) {
                                continue;
                            }
                            faces += 1;
                            let fixed_layer = if side > 0 { 1 } else { 0 };
                            for corner in 0..4 {
                                let mut ijk = [i, j, k];
                                ijk[axis] += fixed_layer;
                                let (a1, a2) = ((axis + 1) % 3, (axis + 2) % 3);
                                ijk[a1] += corner & 1;
                                ijk[a2] += corner >> 1;
                                if let Some(n) = self.node(ijk[0], ijk[1], ijk[2]) {
                                    out.push((n, quarter));
                                }
                            }
                        }
                    }
                }
            }
        }
        (out, faces)
    }

    // ----- state ------------------------------------------------------

    /// Displacement of a cell (m).
    pub fn displacement(&self, n: NodeId) -> [f64; 3] {
        self.state.u.get(n.index()).map(|x| x.to_f64x())
    }
    /// Velocity of a cell (m/s), from the last dynamic step.
    pub fn velocity(&self, n: NodeId) -> [f64; 3] {
        self.state.v.get(n.index()).map(|x| x.to_f64x())
    }
    /// The displacement field over the padded lattice (m).
    pub fn displacements(&self) -> &Field3<T> {
        &self.state.u
    }
    /// Sets the displacement of a free cell (m), e.g. an initial condition.
    /// The velocity history is left as it is.
    pub fn set_displacement(&mut self, n: NodeId, u: [f64; 3]) {
        let p = n.index();
        let v = u.map(T::of);
        self.state.u.set(p, v);
        self.state.u_prev.set(p, v);
    }
    /// Largest displacement magnitude over the cells (m).
    pub fn max_displacement_m(&self) -> f64 {
        self.cells()
            .map(|n| {
                let u = self.displacement(n);
                (u[0] * u[0] + u[1] * u[1] + u[2] * u[2]).sqrt()
            })
            .fold(0.0, f64::max)
    }
    /// Whether the state holds only finite numbers.
    pub fn is_finite(&self) -> bool {
        self.state.u.all_finite() && self.state.v.all_finite()
    }
    /// Returns to rest: zero displacement, velocity and history, time 0.
    /// Constraints and loads stay.
    pub fn reset(&mut self) {
        self.state.u.fill_zero();
        self.state.u_prev.fill_zero();
        self.state.v.fill_zero();
        self.state.v_prev.fill_zero();
        self.state.ubar.fill_zero();
        self.time_s = 0.0;
        self.steps = 0;
        self.restart = true;
    }

    /// Makes the next [`Cnn::step`] a backward Euler step that needs no
    /// history (BDF2 resumes after it). Call it after a discontinuous
    /// change of the loads (a step load, a release) when the transient
    /// matters; without it the first BDF2 step after the jump is about as
    /// accurate as a backward Euler step of `2 dt / 3` (a recovery error of
    /// 4.1% of the creep strain at `dt = tau / 10` against 0.52% with the
    /// restart, see `docs/validation.md`).
    pub fn restart_history(&mut self) {
        self.restart = true;
    }

    /// Whether [`Cnn::step`] starts its relaxation from the extrapolation
    /// `u_n + dt (3 v_n - v_(n-1)) / 2` (`true`, the default: the best
    /// start for small steps) or from `u_n`. A budget-limited solve puts
    /// part of its error back into the next start through the
    /// extrapolation's velocities, and the longer the step the more: the
    /// two-rate physics (steps of 5-20 ms, a few iterations each) starts
    /// from `u_n`, where the error of one step is not amplified by the next
    /// (`tests/haptics_two_rate.rs`).
    pub fn set_warm_start_extrapolation(&mut self, on: bool) {
        self.extrapolate_warm_start = on;
    }

    /// The least iterations a [`crate::Method::MgCg`] relaxation does, also
    /// when its start already meets the tolerance (0, the default: none
    /// then). A budget-limited step of a large model that starts within
    /// the tolerance would otherwise keep its state: under a tool held
    /// still the state stops where the residual first fell below the
    /// tolerance, with the contact force a few percent off the
    /// equilibrium's in f32 at 1e-3; one iteration per step takes it on
    /// towards the equilibrium (the two-rate physics sets 1, see
    /// `hapticell_core::haptics::two_rate`).
    pub fn set_min_mgcg_iterations(&mut self, n: usize) {
        self.min_mgcg_iterations = n;
    }

    /// Elastic strain energy `u^T K u / 2` plus kinetic energy
    /// `v^T M v / 2` (J).
    pub fn energy_j(&self) -> f64 {
        let op = self.operator().with_table(&self.elastic);
        let mut e = 0.0;
        for &p in &self.lattice.cells {
            let p = p as usize;
            let ku = kernel::apply_at(&op, &self.state.u, p);
            let m = self.mass[self.tpl[p] as usize].to_f64x();
            for a in 0..3 {
                let u = self.state.u.c[a][p].to_f64x();
                let v = self.state.v.c[a][p].to_f64x();
                e += 0.5 * u * ku[a].to_f64x() + 0.5 * m * v * v;
            }
        }
        e
    }

    /// The reaction at a cell (N): what its constraint must supply,
    /// `(K u + C v + M a - f)` for the last solve or step (the effective
    /// operator against its right-hand side). At a free cell it is the
    /// residual, near zero after a converged solve.
    pub fn reaction(&self, n: NodeId) -> [f64; 3] {
        let p = n.index();
        let v = kernel::apply_at(&self.operator(), &self.state.u, p);
        std::array::from_fn(|a| (v[a] - self.bias.c[a][p]).to_f64x())
    }

    /// Sum of the reactions over `nodes` (N).
    pub fn total_reaction(&self, nodes: &[NodeId]) -> [f64; 3] {
        let mut s = [0.0; 3];
        for &n in nodes {
            let r = self.reaction(n);
            for a in 0..3 {
                s[a] += r[a];
            }
        }
        s
    }

    /// Rebuilds the templates after a material change (live material
    /// controls); the state is kept.
    pub fn set_material(&mut self, id: u16, m: crate::Material) -> Result<(), crate::GridError> {
        self.grid.set_material(id, m)?;
        self.templates = TemplateSet::build(&self.grid, self.templates.kind);
        self.load_tables();
        self.mg.clear();
        Ok(())
    }

    /// The same network in precision `U`: rebuilt from its grid with the
    /// same templates, displacement scale, constraints, prescribed values
    /// and external forces, at rest (the state is not copied).
    ///
    /// ```
    /// use hapticell_core::{Cnn, CnnParams, Components, Grid, Material};
    /// let grid = Grid::new_box([0.0; 3], 0.01, [4, 4, 4], Material::liver()).unwrap();
    /// let mut cnn = Cnn::<f64>::new(grid, CnnParams::default()).unwrap();
    /// let n = cnn.nearest_cell([0.0; 3]).unwrap();
    /// cnn.fix(n, Components::ALL, [0.0; 3]);
    /// let fast = cnn.converted::<f32>().unwrap();
    /// assert_eq!(fast.fixed(n), Components::ALL);
    /// ```
    pub fn converted<U: Real>(&self) -> Result<Cnn<U>, CnnError> {
        let mut cnn = Cnn::<U>::new(
            self.grid.clone(),
            CnnParams {
                templates: self.templates.kind,
                displacement_scale_m: Some(self.displacement_scale_m()),
            },
        )?;
        for n in self.cells() {
            let c = self.fixed(n);
            if c != Components::NONE {
                cnn.fix(n, c, self.displacement(n));
            }
            let f = self.force(n);
            if f != [0.0; 3] {
                cnn.set_force(n, f);
            }
        }
        Ok(cnn)
    }

    /// Applies the prescribed values to the fixed components of `u`.
    pub(crate) fn apply_targets(&mut self) {
        for &p in &self.lattice.cells {
            let p = p as usize;
            let m = self.fixed[p];
            if m != 0 {
                for a in 0..3 {
                    if m & (1 << a) != 0 {
                        self.state.u.c[a][p] = self.target.c[a][p];
                    }
                }
            }
        }
    }

    /// Saturates the outputs: clamps free components to `|u| <= s`, returns
    /// how many were clamped.
    pub(crate) fn saturate(&mut self) -> usize {
        let s = self.scale;
        let plan = &self.plan;
        // Over each chunk's spans (contiguous slices of exactly the cells),
        // the chunks shared by the executor's workers.
        let n = plan.for_each_chunk([&mut self.state.u], self.exec.get(), &|i, [u]| {
            let mut n = 0usize;
            for r in plan.chunk_spans(i) {
                for a in 0..3 {
                    // Branch-free (a clamp and a count), so it vectorises.
                    for x in &mut u.c[a][r.start - u.base..r.end - u.base] {
                        n += (*x > s) as usize + (*x < -s) as usize;
                        *x = if *x > s {
                            s
                        } else if *x < -s {
                            -s
                        } else {
                            *x
                        };
                    }
                }
            }
            n as f64
        });
        n as usize
    }
}

/// Inverse of a row-major 3x3 matrix, `None` if singular.
pub(crate) fn invert3(m: &[f64; 9]) -> Option<[f64; 9]> {
    let [a, b, c, d, e, f, g, h, i] = *m;
    let co = [e * i - f * h, -(d * i - f * g), d * h - e * g];
    let det = a * co[0] + b * co[1] + c * co[2];
    if det == 0.0 || !det.is_finite() {
        return None;
    }
    let inv = 1.0 / det;
    Some([
        co[0] * inv,
        -(b * i - c * h) * inv,
        (b * f - c * e) * inv,
        co[1] * inv,
        (a * i - c * g) * inv,
        -(a * f - c * d) * inv,
        co[2] * inv,
        -(a * h - b * g) * inv,
        (a * e - b * d) * inv,
    ])
}
