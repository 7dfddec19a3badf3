//! The hierarchy of coarser CNN grids: Galerkin coarse operators
//! `A_(l+1) = R A_l P` on 2:1 vertex-coarsened lattices.
//!
//! # Why the coarse operator is again a CNN
//!
//! With trilinear `P` (see [`super::transfer`]) coarse node `C` is
//! interpolated to fine nodes within one fine spacing of `2 C`; the fine
//! operator couples a fine node to fine nodes one spacing away; and a fine
//! node takes values from coarse nodes within one coarse spacing. So the
//! entry `(R A P)_(C, C')` is non-zero only for `|C' - C| <= 1` per axis: the
//! coarse operator is again a 27-point stencil of 3x3 blocks,
//!
//! ```text
//! A_c(C, C') = sum_f sum_f' w(f - 2C) [A(f, f') masked] w(f' - 2C')
//! ```
//!
//! (`[A(f, f') masked]`: rows of fixed components of `f` and columns of fixed
//! components of `f'` set to zero). It is stored exactly like the fine level:
//! one template table entry per distinct coarse stencil and a template id per
//! padded coarse node, so the same kernels ([`crate::kernel`]) run on every
//! level. Two coarse nodes whose 5x5x5 fine neighbourhoods (template ids and
//! constraint masks) agree have the same stencil, so each distinct
//! neighbourhood is computed once: in the interior of an organ the coarse
//! levels share their templates as the fine level does.
//!
//! `A_c` is symmetric when `A` is (`P^T A P`), and positive definite on the
//! coarse components that reach a free fine component. A coarse component
//! whose whole support is fixed has a zero row and column: it is a fixed
//! (dead) component of the coarse level.
//!
//! # Constraints
//!
//! The hierarchy is built for the constraints at build time (the supports).
//! Components fixed later (a tool contact) are handled on the fine level
//! only: the transfers mask the fine components fixed at the moment (see
//! [`super::transfer`]), the smoother never moves them, and the coarse
//! operators stay those of the supports. The V-cycle then remains a
//! symmetric, convergent preconditioner, a little weaker near the new
//! constraints; rebuild with [`Hierarchy::build`] when the supports change.

// Component loops (`for a in 0..3`) index several arrays at once.
#![allow(clippy::needless_range_loop)]

use std::collections::HashMap;

use crate::cnn::{Cnn, invert3};
use crate::exec::{Executor, Serial};
use crate::field::Field3;
use crate::kernel::fast::Plan;
use crate::kernel::{Mask, Operator, TEMPLATE_LEN};
use crate::lattice::Lattice;
use crate::real::Real;
use crate::template::{CENTER, NEIGHBOURS, index_offset, offset_index};

use super::dense::DenseCholesky;
use super::elementwise::Layout;
use super::error::MgError;
use super::transfer::{coarse_count, weight_1d};
use super::view::{View, fine_view};

/// How to build a [`Hierarchy`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HierarchyOptions {
    /// Stop coarsening once a level has at most this many cells; that level
    /// is solved directly (dense Cholesky).
    pub max_coarse_cells: usize,
    /// Levels at most, the fine one included.
    pub max_levels: usize,
    /// The smoother of every level but the coarsest.
    pub smoother: Smoother,
    /// Smoothing steps before the coarse correction.
    pub pre_smooth: usize,
    /// Smoothing steps after the coarse correction.
    pub post_smooth: usize,
}

impl Default for HierarchyOptions {
    fn default() -> Self {
        Self {
            max_coarse_cells: 64,
            max_levels: 12,
            smoother: Smoother::default(),
            pre_smooth: 1,
            post_smooth: 1,
        }
    }
}

/// The operator and constraints of one coarse level.
#[derive(Debug, Clone)]
pub(crate) struct LevelOps<T> {
    pub lattice: Lattice,
    pub tpl: Vec<u32>,
    pub table: Vec<[T; TEMPLATE_LEN]>,
    pub block_inv: Vec<[T; 9]>,
    pub diag_inv: Vec<[T; 3]>,
    pub fixed: Vec<Mask>,
    /// Largest eigenvalue estimate of `D^-1 A` (for the smoother).
    pub lambda_max: f64,
    /// The fast kernels' plan of this level (used for f32).
    pub plan: Plan,
    /// Spans and runs of the level's cells, for the element-wise loops.
    pub layout: Layout,
}

impl<T: Real> LevelOps<T> {
    /// The level's view; with `fast`, f32 runs the fast kernels on `exec`.
    pub(crate) fn view<'a>(&'a self, fast: bool, exec: &'a dyn Executor) -> View<'a, T> {
        View {
            op: Operator::new(&self.table, &self.tpl, &self.lattice),
            table: &self.table,
            lattice: &self.lattice,
            fixed: &self.fixed,
            block_inv: &self.block_inv,
            diag_inv: &self.diag_inv,
            plan: fast.then_some(&self.plan),
            exec,
        }
    }
}

/// Scratch vectors of one coarse level.
#[derive(Debug, Clone)]
pub(crate) struct LevelWork<T> {
    /// Right-hand side (the restricted residual).
    pub b: Field3<T>,
    /// Correction.
    pub x: Field3<T>,
    /// Residual / scratch.
    pub t: Field3<T>,
    /// Scratch (Chebyshev direction).
    pub d: Field3<T>,
}

/// One coarse level: operator and scratch.
#[derive(Debug, Clone)]
pub(crate) struct Level<T> {
    pub ops: LevelOps<T>,
    pub work: LevelWork<T>,
}

/// A multigrid hierarchy for a network: the coarse levels of its static
/// operator (Galerkin `R A P`), their smoothers and the direct solver of the
/// coarsest level. The fine level is the network itself and is borrowed at
/// every use, so one hierarchy serves the network it was built from as its
/// state, loads and (fine-level) constraints change.
///
/// ```
/// use hapticell_core::{Cnn, CnnParams, Components, Grid, Material, Region};
/// use hapticell_core::multigrid::{Hierarchy, HierarchyOptions};
/// let grid = Grid::new_box([0.0; 3], 0.01, [8, 8, 8], Material::liver()).unwrap();
/// let mut cnn = Cnn::<f32>::new(grid, CnnParams::default()).unwrap();
/// let bottom = Region::Box { min: [-1.0; 3], max: [1.0, 1.0, 0.0] };
/// for n in cnn.cells_in(&bottom) {
///     cnn.fix(n, Components::ALL, [0.0; 3]);
/// }
/// let h = Hierarchy::build(&mut cnn, &HierarchyOptions::default()).unwrap();
/// assert_eq!(h.level_cells(), vec![729, 125, 27]);
/// ```
#[derive(Debug, Clone)]
pub struct Hierarchy<T: Real> {
    pub(crate) levels: Vec<Level<T>>,
    pub(crate) fine_lambda_max: f64,
    /// Spans and runs of the fine level's cells.
    pub(crate) fine_layout: Layout,
    pub(crate) coarse: DenseCholesky,
    pub(crate) opts: HierarchyOptions,
    pub(crate) fine_cells: usize,
    /// `(cv, cm)` of the fine operator the hierarchy was built for.
    pub(crate) coeffs: (f64, f64),
    /// `fine_lambda_max` bounds the fine spectrum for the coefficients from
    /// these up to `coeffs` (see `multigrid::step`).
    pub(crate) tuned_down_to: (f64, f64),
}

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

pub use super::dense::MAX_DENSE_UNKNOWNS;

impl<T: Real> Hierarchy<T> {
    /// Builds the hierarchy of the static operator `K` of `cnn` for its
    /// current constraints (the supports). Sets the network's coefficients
    /// to the static ones.
    pub fn build(cnn: &mut Cnn<T>, opts: &HierarchyOptions) -> Result<Self, MgError> {
        cnn.set_coefficients(0.0, 0.0);
        Self::build_current(cnn, opts)
    }

    /// Builds the hierarchy of the network's current effective operator
    /// (`K + cv C + cm M` of the last solve or step) and constraints.
    pub fn build_current(cnn: &mut Cnn<T>, opts: &HierarchyOptions) -> Result<Self, MgError> {
        if opts.max_levels == 0 || opts.max_coarse_cells == 0 {
            return Err(MgError::Options(
                "max_levels and max_coarse_cells must be at least 1",
            ));
        }
        let fine_cells = cnn.cell_count();
        let coeffs = cnn.coeffs;
        let fine_table: Vec<[f64; TEMPLATE_LEN]> = cnn
            .effective
            .iter()
            .map(|t| std::array::from_fn(|q| t[q].to_f64x()))
            .collect();
        let mut levels: Vec<Level<T>> = Vec::new();
        // The current finest description, as owned f64 data.
        let mut cur_lat = cnn.lattice.clone();
        let mut cur_tpl = cnn.tpl.clone();
        let mut cur_table = fine_table;
        let mut cur_fixed = cnn.fixed.clone();
        let mut count = 1;
        loop {
            let cells = cur_lat.cells.len();
            let n = cur_lat.grid_nodes;
            let shrinks = n.iter().any(|&x| coarse_count(x) < x);
            if cells <= opts.max_coarse_cells || count >= opts.max_levels || !shrinks {
                break;
            }
            let (lat, tpl, table, fixed) = coarsen(&cur_lat, &cur_tpl, &cur_table, &cur_fixed);
            if lat.cells.is_empty() {
                break;
            }
            let ops = to_ops::<T>(&lat, &tpl, &table, &fixed);
            let len = lat.len();
            levels.push(Level {
                ops,
                work: LevelWork {
                    b: Field3::zeros(len),
                    x: Field3::zeros(len),
                    t: Field3::zeros(len),
                    d: Field3::zeros(len),
                },
            });
            cur_lat = lat;
            cur_tpl = tpl;
            cur_table = table;
            cur_fixed = fixed;
            count += 1;
        }
        let coarse = DenseCholesky::new(&cur_lat, &cur_tpl, &cur_table, &cur_fixed)?;
        // Smoother bounds of every level but the coarsest.
        let n_smoothed = levels.len();
        for l in 0..n_smoothed.saturating_sub(0) {
            if l + 1 == levels.len() {
                // The coarsest level is solved directly; no smoother needed.
                break;
            }
            let Level { ops, work } = &mut levels[l];
            let lm = super::chebyshev::lambda_max(
                &ops.view(false, &Serial),
                &mut work.x,
                &mut work.t,
                20,
            );
            ops.lambda_max = lm;
        }
        let mut h = Self {
            levels,
            fine_lambda_max: 1.0,
            fine_layout: Layout::new(&cnn.plan, &cnn.tpl),
            coarse,
            opts: *opts,
            fine_cells,
            coeffs,
            tuned_down_to: coeffs,
        };
        h.fine_lambda_max = {
            let n = cnn.lattice.len();
            let (mut a, mut b) = (Field3::zeros(n), Field3::zeros(n));
            super::chebyshev::lambda_max(&fine_view(cnn), &mut a, &mut b, 20)
        };
        Ok(h)
    }

    /// Cells per level, fine first (the coarsest is solved directly).
    pub fn level_cells(&self) -> Vec<usize> {
        std::iter::once(self.fine_cells)
            .chain(self.levels.iter().map(|l| l.ops.lattice.cells.len()))
            .collect()
    }

    /// Distinct templates per coarse level (the zero template included).
    pub fn level_templates(&self) -> Vec<usize> {
        self.levels.iter().map(|l| l.ops.table.len()).collect()
    }

    /// Number of levels, the fine one included.
    pub fn depth(&self) -> usize {
        self.levels.len() + 1
    }

    /// The options the hierarchy was built with.
    pub fn options(&self) -> &HierarchyOptions {
        &self.opts
    }

    /// The coefficients `(cv, cm)` (1/s, 1/s^2) of the fine operator
    /// `K + cv C + cm M` the hierarchy was built for: `(0, 0)` for the
    /// static one.
    pub fn coefficients(&self) -> (f64, f64) {
        self.coeffs
    }

    /// Unknowns of the coarsest level's direct solve.
    pub fn coarse_unknowns(&self) -> usize {
        self.coarse.n
    }

    /// Work of one V-cycle in fine-grid operator applications (fine sweep
    /// equivalents): the smoothing and residual applications of every level
    /// weighted by its cell count relative to the fine level, plus the dense
    /// solve counted by its multiply-adds against a fine application's
    /// (`27 * 9` per cell). Transfers are not counted (about a tenth of an
    /// application each).
    pub fn vcycle_work(&self) -> f64 {
        let per_level = (self.opts.pre_smooth + self.opts.post_smooth) as f64;
        // Pre-smoothing from zero saves one application on every level.
        let applies = per_level.max(1.0);
        let fine = self.fine_cells as f64;
        let mut w = applies;
        let nl = self.levels.len();
        for (i, l) in self.levels.iter().enumerate() {
            if i + 1 == nl {
                break;
            }
            w += applies * l.ops.lattice.cells.len() as f64 / fine;
        }
        let n = self.coarse.n as f64;
        w + 2.0 * n * n / (2.0 * 27.0 * 9.0 * fine)
    }

    /// The coarse level `l` (1-based: 1 is the first coarse level) as
    /// `(padded coarse index of every cell, template id per padded node,
    /// template table, fixed mask per padded node)`, for tests.
    #[doc(hidden)]
    #[allow(clippy::type_complexity)]
    pub fn coarse_level(&self, l: usize) -> (&[u32], &[u32], &[[T; TEMPLATE_LEN]], &[Mask]) {
        let o = &self.levels[l - 1].ops;
        (&o.lattice.cells, &o.tpl, &o.table, &o.fixed)
    }

    /// The lattice of coarse level `l` (1-based), for tests.
    #[doc(hidden)]
    pub fn coarse_lattice(&self, l: usize) -> &Lattice {
        &self.levels[l - 1].ops.lattice
    }
}

/// Converts an f64 level to the working precision, with its centre-block
/// inverses.
fn to_ops<T: Real>(
    lat: &Lattice,
    tpl: &[u32],
    table: &[[f64; TEMPLATE_LEN]],
    fixed: &[Mask],
) -> LevelOps<T> {
    let mut block_inv = Vec::with_capacity(table.len());
    let mut diag_inv = Vec::with_capacity(table.len());
    for t in table {
        let c: [f64; 9] = std::array::from_fn(|q| t[9 * CENTER + q]);
        block_inv.push(invert3(&c).unwrap_or([0.0; 9]).map(T::of));
        diag_inv.push(std::array::from_fn(|a| {
            let d = c[4 * a];
            if d > 0.0 { T::of(1.0 / d) } else { T::zero() }
        }));
    }
    let table: Vec<[T; TEMPLATE_LEN]> = table.iter().map(|t| t.map(T::of)).collect();
    let plan = Plan::for_operator(&Operator::new(&table, tpl, lat), &[]);
    LevelOps {
        lattice: lat.clone(),
        tpl: tpl.to_vec(),
        table,
        block_inv,
        diag_inv,
        fixed: fixed.to_vec(),
        lambda_max: 1.0,
        layout: Layout::new(&plan, tpl),
        plan,
    }
}

/// A padded lattice of `nodes` grid nodes with no cells yet.
fn empty_lattice(nodes: [usize; 3]) -> Lattice {
    let dims = [nodes[0] + 2, nodes[1] + 2, nodes[2] + 2];
    let mut offsets = [0isize; NEIGHBOURS];
    for (o, off) in offsets.iter_mut().enumerate() {
        let d = index_offset(o);
        *off =
            d[0] as isize + dims[0] as isize * (d[1] as isize + dims[1] as isize * d[2] as isize);
    }
    Lattice {
        grid_nodes: nodes,
        dims,
        offsets,
        cells: Vec::new(),
    }
}

type Coarsened = (Lattice, Vec<u32>, Vec<[f64; TEMPLATE_LEN]>, Vec<Mask>);

/// One Galerkin coarsening step: the coarse lattice, its template ids, its
/// template table (entry 0 is the zero template) and its fixed masks.
pub(crate) fn coarsen(
    fl: &Lattice,
    ftpl: &[u32],
    ftable: &[[f64; TEMPLATE_LEN]],
    ffixed: &[Mask],
) -> Coarsened {
    let nf = fl.grid_nodes;
    let nc = nf.map(coarse_count);
    let mut lat = empty_lattice(nc);
    let len = lat.len();
    let mut tpl = vec![0u32; len];
    let mut fixed = vec![0 as Mask; len];
    let mut table: Vec<[f64; TEMPLATE_LEN]> = vec![[0.0; TEMPLATE_LEN]];
    let mut tmask: Vec<Mask> = vec![0];
    // Neighbourhood key -> template id (u32::MAX: not a coarse cell).
    let mut map: HashMap<Vec<u32>, u32> = HashMap::new();
    let fine_key = |i: i64, j: i64, k: i64| -> u32 {
        if i < 0 || j < 0 || k < 0 || i >= nf[0] as i64 || j >= nf[1] as i64 || k >= nf[2] as i64 {
            return 0;
        }
        let p = fl.padded_ijk(i as usize, j as usize, k as usize);
        (ftpl[p] << 3) | ffixed[p] as u32
    };
    let mut key = Vec::with_capacity(125);
    let mut cells = Vec::new();
    for ck in 0..nc[2] {
        for cj in 0..nc[1] {
            for ci in 0..nc[0] {
                let (fi, fj, fk) = (2 * ci as i64, 2 * cj as i64, 2 * ck as i64);
                // Quick reject: no fine cell in the support.
                let mut any = false;
                'q: for dk in -1..=1 {
                    for dj in -1..=1 {
                        for di in -1..=1 {
                            if fine_key(fi + di, fj + dj, fk + dk) >> 3 != 0 {
                                any = true;
                                break 'q;
                            }
                        }
                    }
                }
                if !any {
                    continue;
                }
                key.clear();
                for dk in -2..=2 {
                    for dj in -2..=2 {
                        for di in -2..=2 {
                            key.push(fine_key(fi + di, fj + dj, fk + dk));
                        }
                    }
                }
                let id = match map.get(&key) {
                    Some(&id) => id,
                    None => {
                        let t = galerkin_stencil(fl, ftpl, ftable, ffixed, [ci, cj, ck]);
                        let mut dead = 0;
                        for a in 0..3 {
                            if t[9 * CENTER + 4 * a] == 0.0 {
                                dead |= 1 << a;
                            }
                        }
                        let id = if dead == 7 {
                            u32::MAX
                        } else {
                            table.push(t);
                            tmask.push(dead);
                            (table.len() - 1) as u32
                        };
                        map.insert(key.clone(), id);
                        id
                    }
                };
                if id == u32::MAX {
                    continue;
                }
                let pc = lat.padded_ijk(ci, cj, ck);
                tpl[pc] = id;
                fixed[pc] = tmask[id as usize];
                cells.push(pc as u32);
            }
        }
    }
    lat.cells = cells;
    (lat, tpl, table, fixed)
}

/// The Galerkin stencil `(P^T A P)(C, .)` of coarse node `c`.
fn galerkin_stencil(
    fl: &Lattice,
    ftpl: &[u32],
    ftable: &[[f64; TEMPLATE_LEN]],
    ffixed: &[Mask],
    c: [usize; 3],
) -> [f64; TEMPLATE_LEN] {
    let nf = fl.grid_nodes;
    let inside = |g: [i64; 3]| (0..3).all(|a| g[a] >= 0 && g[a] < nf[a] as i64);
    let mut acc = [0.0f64; TEMPLATE_LEN];
    let c2 = [2 * c[0] as i64, 2 * c[1] as i64, 2 * c[2] as i64];
    for o1 in 0..NEIGHBOURS {
        let d1 = index_offset(o1);
        let f = [
            c2[0] + d1[0] as i64,
            c2[1] + d1[1] as i64,
            c2[2] + d1[2] as i64,
        ];
        if !inside(f) {
            continue;
        }
        let pf = fl.padded_ijk(f[0] as usize, f[1] as usize, f[2] as usize);
        let t = ftpl[pf] as usize;
        if t == 0 {
            continue;
        }
        let w1 = weight_1d(d1[0]) * weight_1d(d1[1]) * weight_1d(d1[2]);
        let m1 = ffixed[pf];
        let tab = &ftable[t];
        for o in 0..NEIGHBOURS {
            let off = index_offset(o);
            let g = [
                f[0] + off[0] as i64,
                f[1] + off[1] as i64,
                f[2] + off[2] as i64,
            ];
            if !inside(g) {
                continue;
            }
            let pg = (pf as isize + fl.offsets[o]) as usize;
            if ftpl[pg] == 0 {
                continue;
            }
            let blk = &tab[9 * o..9 * o + 9];
            if blk.iter().all(|&x| x == 0.0) {
                continue;
            }
            let m2 = ffixed[pg];
            // Masked block: rows of f's fixed components, columns of g's.
            let mut b = [0.0f64; 9];
            for a in 0..3 {
                if m1 & (1 << a) != 0 {
                    continue;
                }
                for bb in 0..3 {
                    if m2 & (1 << bb) == 0 {
                        b[3 * a + bb] = w1 * blk[3 * a + bb];
                    }
                }
            }
            // Coarse parents of g, per axis: (offset from c, weight).
            let par = |a: usize| -> ([(i32, f64); 2], usize) {
                let x = g[a];
                if x % 2 == 0 {
                    ([((x / 2 - c[a] as i64) as i32, 1.0), (0, 0.0)], 1)
                } else {
                    (
                        [
                            (((x - 1) / 2 - c[a] as i64) as i32, 0.5),
                            (((x + 1) / 2 - c[a] as i64) as i32, 0.5),
                        ],
                        2,
                    )
                }
            };
            let (px, nx) = par(0);
            let (py, ny) = par(1);
            let (pz, nz) = par(2);
            for &(oz, wz) in &pz[..nz] {
                for &(oy, wy) in &py[..ny] {
                    for &(ox, wx) in &px[..nx] {
                        let w2 = wx * wy * wz;
                        let oc = offset_index(ox, oy, oz);
                        let dst = &mut acc[9 * oc..9 * oc + 9];
                        for q in 0..9 {
                            dst[q] += w2 * b[q];
                        }
                    }
                }
            }
        }
    }
    acc
}
