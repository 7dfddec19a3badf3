//! The f32 fast path: the reference kernels' operations vectorised across
//! the nodes of a run, dispatched to the machine's SIMD level at run time,
//! and cut into fixed chunks that an [`Executor`] shares between workers.
//!
//! # Runs
//!
//! Cells are listed in increasing padded index (x fastest). A **run** is a
//! maximal sequence of consecutive padded indices that are all cells with
//! the same template id: in a box, the interior of each x-row is one run
//! (62 cells in a 64-node row), and so is each row of a face. Inside a run
//! the template's coefficients are the same for every node, and neighbour
//! `o` of nodes `p .. p + W` is the contiguous range `p + off_o ..
//! p + off_o + W` of each component array. So `W` nodes at once cost, per
//! nonzero coefficient `T_t[9 o + 3 a + b]`, one broadcast of the
//! coefficient, one (unaligned) vector load of `u_b` at the offset and one
//! fused multiply-add into the accumulator of row `a`:
//!
//! ```text
//! acc_a[p .. p+W] += T_t[9 o + 3 a + b] * u_b[p+off_o .. p+off_o+W]
//! ```
//!
//! # Structural zeros
//!
//! A [`Plan`] lists, per template and per `(row a, column b)`, the
//! neighbours whose coefficient is nonzero in any table the plan serves
//! (for a [`crate::Cnn`]: elastic, viscous and the mass diagonal), and only
//! those are visited. An interior hex template has 153 nonzero
//! coefficients of 243 (face neighbours couple only like components,
//! edge neighbours only within their plane), so the skip saves 37% of the
//! multiply-adds. The coefficient itself is read from the table at run
//! time, so a plan stays valid when the coefficients change (a new time
//! step) as long as its zeros stay zero.
//!
//! # Blocks, tails and constraints
//!
//! A run is processed in groups of up to 4 vectors of `W` lanes (4 `W`
//! nodes share each broadcast coefficient). The last group of a run is
//! shifted back so that its last vector ends at the run's end: lanes
//! computed twice write the same value twice, and are excluded from the
//! reductions. Runs shorter than `W` go through the same code at `W / 2`
//! and `W / 4` lanes (16, 8, 4 at AVX-512; the narrower vectors are part
//! of the same registers), and only runs shorter than 4 take a per-cell
//! path: the reference formula over the template's nonzero neighbour
//! blocks, vectorised over the 9 entries of each block. On the 20 cm liver
//! at 2.9 mm, 34% of the cells are in runs shorter than 16 and 18% are
//! runs of one cell (a cell between two others of other templates, on the
//! surface).
//!
//! # Reductions
//!
//! Norms and dot products are summed in f64 per lane across a chunk (no
//! horizontal sum per vector, which compiled to scalar code and cost a
//! quarter of a sweep), then the 16 lane sums in a fixed pairwise tree.
//! Constraint masks are applied per lane with selects (the fixed rows of
//! [`apply_masked`](Plan::apply_masked), the scalar diagonal of partly fixed
//! cells in the sweep), so a contact patch inside a run stays on the vector
//! path.
//!
//! # Dispatch
//!
//! The build targets baseline x86-64, so the vector code is compiled three
//! times from one body: with `#[target_feature(enable = "avx512f,...")]`
//! (W = 16, fused multiply-add), `"avx2,fma"` (W = 8) and for the baseline
//! (SSE2, W = 4, multiply then add). [`Level::detect`] picks the best the
//! CPU supports (`is_x86_feature_detected!`); a plan can be pinned to any
//! supported level ([`Plan::set_level`]), which the tests use to check every
//! level against the reference. Other architectures get the baseline body.
//!
//! # Chunks and determinism
//!
//! The runs are cut into at most [`MAX_CHUNKS`] chunks of about
//! [`MIN_CHUNK_CELLS`] cells or more, at run boundaries, fixed when the plan
//! is built. A whole-field call hands the chunks to an [`Executor`]; each
//! chunk writes only its own (disjoint) node range and reduces its norms in
//! a fixed order, and the chunk sums are added in chunk order, so the
//! result does not depend on the number of workers.
//!
//! ```
//! use hapticell_core::exec::Serial;
//! use hapticell_core::field::Field3;
//! use hapticell_core::{Cnn, CnnParams, Components, Grid, Material, Region};
//! let grid = Grid::new_box([0.0; 3], 0.01, [12, 6, 4], Material::liver()).unwrap();
//! let mut cnn = Cnn::<f32>::new(grid, CnnParams::default()).unwrap();
//! for n in cnn.cells_in(&Region::Box { min: [-1.0; 3], max: [1.0, 1.0, 0.0] }) {
//!     cnn.fix(n, Components::ALL, [0.0; 3]);
//! }
//! let top = cnn.nearest_cell([0.06, 0.03, 0.04]).unwrap();
//! cnn.set_force(top, [0.0, 0.0, -1.0]);
//! let len = cnn.lattice().len();
//! let (mut u, mut out) = (Field3::<f32>::zeros(len), Field3::<f32>::zeros(len));
//! let fast = cnn.fast_sweep();
//! let rr = fast.run(&u, &mut out, &Serial);
//! // The same sweep by the reference kernel:
//! let mut out_ref = Field3::<f32>::zeros(len);
//! let rr_ref = hapticell_core::kernel::sweep_range(&fast.sweep, &u, out_ref.slice_mut());
//! assert!((rr - rr_ref).abs() <= 1e-5 * rr_ref);
//! std::mem::swap(&mut u, &mut out);
//! ```

// Component loops (`for a in 0..3`) index several arrays at once, as the
// formulas do.
#![allow(clippy::needless_range_loop)]

use std::ops::Range;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};

use super::reference::{Mask, Operator, Sweep, TEMPLATE_LEN};
#[cfg(target_arch = "x86_64")]
use super::simd::Fused;
use super::simd::{Madd, Split, V};
use crate::exec::Executor;
use crate::field::{Field3, FieldShare, FieldSliceMut};
use crate::real::Real;
use crate::template::NEIGHBOURS;

/// Most chunks a plan cuts its cells into (the reductions keep one partial
/// sum per chunk on the stack).
pub const MAX_CHUNKS: usize = 256;

/// Fewest cells in a chunk (but the last): small enough that two workers
/// balance on a 50,000-node model, large enough that a chunk is tens of
/// microseconds of work.
pub const MIN_CHUNK_CELLS: usize = 1024;

/// Vectors per group: nodes of one run computed together share each
/// broadcast coefficient.
const GROUP: usize = 4;

/// A SIMD level of the fast kernels.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Level {
    /// The baseline build (SSE2 on x86-64): 4 lanes, multiply then add.
    Baseline,
    /// AVX2 with FMA: 8 lanes, fused multiply-add.
    Avx2,
    /// AVX-512F: 16 lanes, fused multiply-add.
    Avx512,
}

impl Level {
    /// Every level, lowest first.
    pub const ALL: [Level; 3] = [Level::Baseline, Level::Avx2, Level::Avx512];

    /// The best level this CPU supports.
    pub fn detect() -> Self {
        if Level::Avx512.is_supported() {
            Level::Avx512
        } else if Level::Avx2.is_supported() {
            Level::Avx2
        } else {
            Level::Baseline
        }
    }

    /// Whether this CPU can run the level.
    pub fn is_supported(self) -> bool {
        match self {
            Level::Baseline => true,
            #[cfg(target_arch = "x86_64")]
            Level::Avx2 => is_x86_feature_detected!("avx2") && is_x86_feature_detected!("fma"),
            #[cfg(target_arch = "x86_64")]
            Level::Avx512 => {
                is_x86_feature_detected!("avx512f")
                    && is_x86_feature_detected!("avx2")
                    && is_x86_feature_detected!("fma")
            }
            #[cfg(not(target_arch = "x86_64"))]
            _ => false,
        }
    }

    /// The levels this CPU supports, lowest first.
    pub fn supported() -> impl Iterator<Item = Level> {
        Self::ALL.into_iter().filter(|l| l.is_supported())
    }

    /// Lanes (f32 values per vector).
    pub fn lanes(self) -> usize {
        match self {
            Level::Baseline => 4,
            Level::Avx2 => 8,
            Level::Avx512 => 16,
        }
    }

    /// A short name: `"baseline"`, `"avx2"`, `"avx512"`.
    pub fn name(self) -> &'static str {
        match self {
            Level::Baseline => "baseline",
            Level::Avx2 => "avx2",
            Level::Avx512 => "avx512",
        }
    }
}

/// Consecutive cells with one template.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct Run {
    start: u32,
    len: u32,
}

/// A fixed slice of the runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct Chunk {
    runs: [u32; 2],
    /// Padded nodes `first cell .. last cell + 1`.
    nodes: [u32; 2],
}

/// A neighbour block with a nonzero coefficient (the per-cell path):
/// neighbour offset (padded nodes) and neighbour index `o` (its 9
/// coefficients are `9 o .. 9 o + 9` of the template).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct Block {
    off: i32,
    o: u32,
}

/// A nonzero coefficient: neighbour offset (padded nodes) and index in the
/// template's 243 values.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct Entry {
    off: i32,
    q: u32,
}

/// The precomputed structure of an operator for the fast kernels: the runs
/// of its cells, their fixed chunks and each template's nonzero
/// coefficients, plus the SIMD level to run at. Build it once per model
/// (it depends on the cells, the template ids and the zero pattern of the
/// tables, not on the constraints, the coefficient values or the state).
#[derive(Debug, Clone)]
pub struct Plan {
    level: Level,
    runs: Vec<Run>,
    chunks: Vec<Chunk>,
    /// Per template: start of each `(a, b)` group in `entries`, and the end.
    starts: Vec<[u32; 10]>,
    entries: Vec<Entry>,
    /// Per template: start of its nonzero neighbour blocks in `blocks`
    /// (and the end, at `templates`).
    block_starts: Vec<u32>,
    blocks: Vec<Block>,
    /// Maximal ranges of consecutive cells (runs of any templates that
    /// touch), for element-wise loops.
    spans: Vec<[u32; 2]>,
    cells: usize,
    /// Smallest and largest padded cell index + 1 (0, 0 if no cell).
    node_lo: usize,
    node_hi: usize,
    off_min: isize,
    off_max: isize,
    /// Multiply-adds of one operator pass (nonzero coefficients summed
    /// over the cells).
    multiply_adds: u64,
    /// Whole-field operator passes run so far.
    passes: PassCount,
}

/// A counter of operator passes that a shared plan bumps (a clone starts
/// from the original's count).
#[derive(Debug, Default)]
struct PassCount(AtomicU64);

impl Clone for PassCount {
    fn clone(&self) -> Self {
        Self(AtomicU64::new(self.0.load(Ordering::Relaxed)))
    }
}

impl PassCount {
    fn bump(&self) {
        self.0.fetch_add(1, Ordering::Relaxed);
    }
}

impl Plan {
    /// Builds the plan of `cells` (strictly increasing padded indices) with
    /// template ids `tpl` (per padded node, each `< templates`) and the
    /// neighbour `offsets`; `nonzero(t, q)` says whether coefficient `q`
    /// (`9 o + 3 a + b`) of template `t` may be nonzero. Runs at
    /// [`Level::detect`].
    ///
    /// # Panics
    /// If the cells are not strictly increasing, a cell is outside `tpl`,
    /// or a cell's template id is `>= templates`.
    pub fn new(
        cells: &[u32],
        tpl: &[u32],
        offsets: &[isize; NEIGHBOURS],
        templates: usize,
        nonzero: impl Fn(usize, usize) -> bool,
    ) -> Self {
        assert!(
            cells.windows(2).all(|w| w[0] < w[1]),
            "plan: cells must be strictly increasing"
        );
        let runs = runs_of(cells, tpl, templates);
        let (runs, chunks) = chunked(runs, cells.len());
        let (starts, entries) = coefficient_entries(templates, offsets, &nonzero);
        let (block_starts, blocks) = neighbour_blocks(templates, offsets, &nonzero);
        let mut spans: Vec<[u32; 2]> = Vec::new();
        for &p in cells {
            match spans.last_mut() {
                Some(s) if s[1] == p => s[1] += 1,
                _ => spans.push([p, p + 1]),
            }
        }
        let (node_lo, node_hi) = match (cells.first(), cells.last()) {
            (Some(&a), Some(&b)) => (a as usize, b as usize + 1),
            _ => (0, 0),
        };
        let multiply_adds = runs
            .iter()
            .map(|r| {
                let t = tpl[r.start as usize] as usize;
                r.len as u64 * u64::from(starts[t][9] - starts[t][0])
            })
            .sum();
        Self {
            level: Level::detect(),
            runs,
            chunks,
            starts,
            entries,
            block_starts,
            blocks,
            spans,
            cells: cells.len(),
            node_lo,
            node_hi,
            off_min: offsets.iter().copied().min().unwrap_or(0),
            off_max: offsets.iter().copied().max().unwrap_or(0),
            multiply_adds,
            passes: PassCount::default(),
        }
    }

    /// The plan of an operator: its cells, template ids and offsets, with
    /// the zero pattern of its table and of `also` (other tables the same
    /// plan will be used with, e.g. a viscous table; same length).
    pub fn for_operator<T: Real>(op: &Operator<'_, T>, also: &[&[[T; TEMPLATE_LEN]]]) -> Self {
        Self::new(op.cells, op.tpl, op.offsets, op.table.len(), |t, q| {
            op.table[t][q] != T::zero() || also.iter().any(|tab| tab[t][q] != T::zero())
        })
    }

    /// The SIMD level the kernels run at.
    pub fn level(&self) -> Level {
        self.level
    }

    /// Runs the kernels at `level` if this CPU supports it (tests, and
    /// comparing levels); returns whether it was set.
    pub fn set_level(&mut self, level: Level) -> bool {
        let ok = level.is_supported();
        if ok {
            self.level = level;
        }
        ok
    }

    /// Number of cells.
    pub fn cells(&self) -> usize {
        self.cells
    }

    /// Number of runs (after splitting runs longer than a chunk).
    pub fn runs(&self) -> usize {
        self.runs.len()
    }

    /// Number of chunks (the tasks of a whole-field call).
    pub fn chunks(&self) -> usize {
        self.chunks.len()
    }

    /// The padded node range chunk `i` writes (first cell .. last cell + 1).
    pub fn chunk_nodes(&self, i: usize) -> Range<usize> {
        let c = &self.chunks[i];
        c.nodes[0] as usize..c.nodes[1] as usize
    }

    /// Nonzero coefficients visited per node of template `t`.
    pub fn nonzeros(&self, t: usize) -> usize {
        (self.starts[t][9] - self.starts[t][0]) as usize
    }

    /// Multiply-adds of one pass of the operator over the plan's cells: the
    /// nonzero coefficients of each cell's template, summed (the useful
    /// arithmetic of [`Plan::apply_masked`], [`Plan::residual`],
    /// [`Plan::sweep`] and the other whole-field operator calls, without
    /// their element-wise epilogues). With
    /// [`peak`](super::peak) it bounds a pass's time from below.
    pub fn multiply_adds(&self) -> u64 {
        self.multiply_adds
    }

    /// Whole-field operator passes this plan has run (each call of
    /// [`Plan::sweep`], [`Plan::apply_dot`] / [`Plan::apply_masked`],
    /// [`Plan::residual`], [`Plan::residual_precondition`] and
    /// [`Plan::step_bias`] counts one, whatever the executor); the
    /// benchmarks read it to count a tick's operator work.
    pub fn operator_passes(&self) -> u64 {
        self.passes.0.load(Ordering::Relaxed)
    }

    /// Checks that fields of `len` nodes cover every neighbour of every
    /// cell, so the unchecked loads of the vector path stay in bounds.
    fn check_len(&self, len: usize) {
        if self.cells == 0 {
            return;
        }
        assert!(
            self.node_lo as isize + self.off_min >= 0
                && (self.node_hi - 1) as isize + self.off_max < len as isize,
            "fast kernel: a field of {len} nodes does not cover the plan's cells and their neighbours"
        );
    }

    /// The cells of chunk `i`, in order (for tests and drivers).
    pub fn chunk_cells(&self, i: usize) -> impl Iterator<Item = usize> + '_ {
        let c = &self.chunks[i];
        self.runs[c.runs[0] as usize..c.runs[1] as usize]
            .iter()
            .flat_map(|r| r.start as usize..(r.start + r.len) as usize)
    }

    /// Every run as a range of padded nodes (consecutive cells with one
    /// template), in cell order: element-wise loops over these slices
    /// visit exactly the cells, contiguously.
    pub fn node_runs(&self) -> impl Iterator<Item = Range<usize>> + '_ {
        self.runs
            .iter()
            .map(|r| r.start as usize..(r.start + r.len) as usize)
    }

    /// Every maximal range of consecutive cells (whatever their
    /// templates), in cell order: element-wise loops over these slices
    /// visit exactly the cells, in fewer and longer pieces than
    /// [`Plan::node_runs`] (on the 20 cm liver about five times fewer), so
    /// that more of each loop runs in its vectorised body.
    pub fn node_spans(&self) -> impl Iterator<Item = Range<usize>> + '_ {
        self.spans.iter().map(|s| s[0] as usize..s[1] as usize)
    }

    /// The maximal ranges of consecutive cells of chunk `i` (its runs,
    /// merged where they touch), in order.
    pub fn chunk_spans(&self, i: usize) -> impl Iterator<Item = Range<usize>> + '_ {
        let mut runs = self.chunk_runs(i).iter().peekable();
        std::iter::from_fn(move || {
            let r = runs.next()?;
            let (lo, mut hi) = (r.start as usize, (r.start + r.len) as usize);
            while let Some(n) = runs.next_if(|n| n.start as usize == hi) {
                hi += n.len as usize;
            }
            Some(lo..hi)
        })
    }

    /// Element-wise work on every chunk through `exec`: `f(i, views)` gets
    /// chunk `i` and the chunk's node range ([`Plan::chunk_nodes`]) of each
    /// of the `outs` fields (disjoint between chunks, so the tasks may run
    /// on any workers); the values `f` returns are summed in chunk order
    /// (deterministic whatever the executor). Loops inside `f` should run
    /// over [`Plan::chunk_spans`].
    ///
    /// # Panics
    /// If a field is shorter than the plan's cells, or the executor runs a
    /// task twice.
    pub fn for_each_chunk<T: Send, const N: usize>(
        &self,
        outs: [&mut Field3<T>; N],
        exec: &dyn Executor,
        f: &(dyn Fn(usize, [FieldSliceMut<'_, T>; N]) -> f64 + Sync),
    ) -> f64 {
        for o in &outs {
            assert!(o.c[0].len() >= self.node_hi, "field shorter than the plan");
        }
        let shares = outs.map(FieldShare::new);
        reduce(self, exec, &|i| {
            let nr = self.chunk_nodes(i);
            // SAFETY: chunks cover disjoint node ranges, and `reduce` runs
            // each chunk's task once.
            let views = std::array::from_fn(|k| unsafe { shares[k].range(nr.start, nr.end) });
            f(i, views)
        })
    }

    /// The nonzero neighbour blocks of template `t`.
    fn blocks_of(&self, t: usize) -> &[Block] {
        &self.blocks[self.block_starts[t] as usize..self.block_starts[t + 1] as usize]
    }

    fn chunk_runs(&self, i: usize) -> &[Run] {
        let c = &self.chunks[i];
        &self.runs[c.runs[0] as usize..c.runs[1] as usize]
    }
}

// ---------------------------------------------------------------------
// The vector engine: one body, three instantiations.

/// What a kernel does with the operator rows of a vector of nodes.
trait Epi {
    /// Nodes `p .. p + W` of a run with template `t`; `kv[a]` holds row
    /// `a` of `T x` for them. Lanes `< skip` were already done by an
    /// earlier vector (write them again, do not count them in sums).
    fn vector<const W: usize>(&mut self, t: usize, p: usize, kv: &[V<W>; 3], skip: usize);
    /// Cell `p` of template `t` outside the vectors (runs shorter than the
    /// narrowest vector), `v` its row values of `A x`.
    fn cell(&mut self, p: usize, t: usize, v: [f32; 3]);
}

/// The operator rows of up to [`GROUP`] vectors of one run.
///
/// # Safety
/// For every `pos[v] .. pos[v] + W` and every entry offset `off`, the
/// values `x[b][pos[v] + off ..][..W]` must be readable.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
unsafe fn group<const W: usize, const B: usize, M: Madd, E: Epi>(
    coef: &[f32; TEMPLATE_LEN],
    ent: &[Entry],
    st: &[u32; 10],
    x: [*const f32; 3],
    pos: [usize; B],
    skip: [usize; B],
    t: usize,
    e: &mut E,
) {
    let mut kv = [[V::<W>::zero(); 3]; B];
    for a in 0..3 {
        // Two accumulator sets (even and odd entries): the multiply-adds
        // of one row are a dependency chain, two chains hide the latency.
        let mut acc = [V::<W>::zero(); B];
        let mut acc2 = [V::<W>::zero(); B];
        for b in 0..3 {
            let ab = 3 * a + b;
            // One pointer per vector; an entry adds its offset to each.
            let pv: [*const f32; B] = std::array::from_fn(|v| x[b].wrapping_add(pos[v]));
            let list = &ent[st[ab] as usize..st[ab + 1] as usize];
            let pairs = list.chunks_exact(2);
            let rest = pairs.remainder();
            for pr in pairs {
                // SAFETY: `q < TEMPLATE_LEN` for every entry (Plan::new
                // builds them so).
                let (c0, c1) = unsafe {
                    (
                        V::<W>::splat(*coef.get_unchecked(pr[0].q as usize)),
                        V::<W>::splat(*coef.get_unchecked(pr[1].q as usize)),
                    )
                };
                let (o0, o1) = (pr[0].off as isize, pr[1].off as isize);
                for v in 0..B {
                    // SAFETY: the caller guarantees these W values are
                    // readable (cells of the run and their neighbours).
                    let (n0, n1) = unsafe {
                        (
                            V::<W>::load(pv[v].wrapping_offset(o0)),
                            V::<W>::load(pv[v].wrapping_offset(o1)),
                        )
                    };
                    acc[v] = acc[v].madd::<M>(c0, n0);
                    acc2[v] = acc2[v].madd::<M>(c1, n1);
                }
            }
            for en in rest {
                // SAFETY: as above.
                let c = V::<W>::splat(unsafe { *coef.get_unchecked(en.q as usize) });
                let o = en.off as isize;
                for v in 0..B {
                    // SAFETY: as above.
                    let n = unsafe { V::<W>::load(pv[v].wrapping_offset(o)) };
                    acc[v] = acc[v].madd::<M>(c, n);
                }
            }
        }
        for v in 0..B {
            let mut k = acc[v];
            for l in 0..W {
                k.0[l] += acc2[v].0[l];
            }
            kv[v][a] = k;
        }
    }
    for v in 0..B {
        e.vector::<W>(t, pos[v], &kv[v], skip[v]);
    }
}

/// Runs `e` over the cells of chunk `ci` with the operator `(table, tpl)`
/// applied to `x`: runs of at least `W` cells in vectors of `W` lanes,
/// shorter runs in vectors of `H` lanes (at least `H` cells) or `Q` lanes
/// (at least `Q`), with `Q <= H <= W` (an equal width turns a step off),
/// the rest one cell at a time. The narrower vectors use the same
/// registers, part filled; on a liver surface a third of the cells are in
/// runs shorter than 16 (`docs/architecture.md`, "Kernels").
///
/// # Safety
/// `x` must cover every cell of the plan and its neighbours
/// ([`Plan::check_len`]).
#[inline(always)]
unsafe fn chunk_body<const W: usize, const H: usize, const Q: usize, M: Madd, E: Epi>(
    plan: &Plan,
    table: &[[f32; TEMPLATE_LEN]],
    tpl: &[u32],
    x: &Field3<f32>,
    ci: usize,
    e: &mut E,
) {
    let xp = [x.c[0].as_ptr(), x.c[1].as_ptr(), x.c[2].as_ptr()];
    for run in plan.chunk_runs(ci) {
        let p0 = run.start as usize;
        let len = run.len as usize;
        let end = p0 + len;
        // SAFETY (all three): every lane is a cell of this run, which has
        // at least the vector's width of cells; the caller guarantees the
        // field covers cells and neighbours.
        if len >= W {
            unsafe { run_vectors::<W, M, E>(plan, table, tpl, xp, p0, end, e) };
        } else if H < W && len >= H {
            unsafe { run_vectors::<H, M, E>(plan, table, tpl, xp, p0, end, e) };
        } else if Q < H && len >= Q {
            unsafe { run_vectors::<Q, M, E>(plan, table, tpl, xp, p0, end, e) };
        } else {
            let t = tpl[p0] as usize;
            let blocks = plan.blocks_of(t);
            for p in p0..end {
                // SAFETY: the caller guarantees the field covers the cells
                // and their neighbours; the blocks are the cell's template's.
                let v = unsafe { apply_cell(&table[t], blocks, x, p) };
                e.cell(p, t, v);
            }
        }
    }
}

/// One run `p0 .. end` of at least `W` cells in groups of vectors of `W`
/// lanes (the last vector shifted back to end at the run's end where the
/// length is not a multiple of `W`).
///
/// # Safety
/// `end - p0 >= W`, all of `p0 .. end` cells of one run of the plan, and
/// `x` covering every cell of the plan and its neighbours.
#[inline(always)]
unsafe fn run_vectors<const W: usize, M: Madd, E: Epi>(
    plan: &Plan,
    table: &[[f32; TEMPLATE_LEN]],
    tpl: &[u32],
    xp: [*const f32; 3],
    p0: usize,
    end: usize,
    e: &mut E,
) {
    debug_assert!(end - p0 >= W);
    let t = tpl[p0] as usize;
    let coef = &table[t];
    let st = &plan.starts[t];
    let ent = &plan.entries[..];
    let mut s = p0;
    while s + GROUP * W <= end {
        let pos = std::array::from_fn(|v| s + v * W);
        // SAFETY: every lane is a cell of this run; the caller guarantees
        // the field covers cells and neighbours.
        unsafe { group::<W, GROUP, M, E>(coef, ent, st, xp, pos, [0; GROUP], t, e) };
        s += GROUP * W;
    }
    if s < end {
        macro_rules! tail {
            ($nb:literal) => {{
                let pos: [usize; $nb] = std::array::from_fn(|v| (s + v * W).min(end - W));
                let skip: [usize; $nb] = std::array::from_fn(|v| (s + v * W).min(end) - pos[v]);
                // SAFETY: as above: pos[v] >= p0 and pos[v] + W <= end.
                unsafe { group::<W, $nb, M, E>(coef, ent, st, xp, pos, skip, t, e) }
            }};
        }
        match (end - s).div_ceil(W) {
            1 => tail!(1),
            2 => tail!(2),
            3 => tail!(3),
            _ => tail!(4),
        }
    }
}

/// Runs chunk `ci` at the plan's level.
fn run_chunk<E: Epi>(
    plan: &Plan,
    table: &[[f32; TEMPLATE_LEN]],
    tpl: &[u32],
    x: &Field3<f32>,
    ci: usize,
    e: &mut E,
) {
    plan.check_len(x.len());
    assert!(x.c[1].len() == x.len() && x.c[2].len() == x.len());
    match plan.level {
        #[cfg(target_arch = "x86_64")]
        Level::Avx512 => {
            #[target_feature(enable = "avx512f,avx2,fma")]
            unsafe fn go<E: Epi>(
                plan: &Plan,
                table: &[[f32; TEMPLATE_LEN]],
                tpl: &[u32],
                x: &Field3<f32>,
                ci: usize,
                e: &mut E,
            ) {
                // SAFETY: the field length was checked by the caller.
                unsafe { chunk_body::<16, 8, 4, Fused, E>(plan, table, tpl, x, ci, e) }
            }
            // SAFETY: a plan only holds a supported level (set_level and
            // detect check the CPU); the field length was checked above.
            unsafe { go(plan, table, tpl, x, ci, e) }
        }
        #[cfg(target_arch = "x86_64")]
        Level::Avx2 => {
            #[target_feature(enable = "avx2,fma")]
            unsafe fn go<E: Epi>(
                plan: &Plan,
                table: &[[f32; TEMPLATE_LEN]],
                tpl: &[u32],
                x: &Field3<f32>,
                ci: usize,
                e: &mut E,
            ) {
                // SAFETY: the field length was checked by the caller.
                unsafe { chunk_body::<8, 4, 4, Fused, E>(plan, table, tpl, x, ci, e) }
            }
            // SAFETY: as above.
            unsafe { go(plan, table, tpl, x, ci, e) }
        }
        _ => {
            // SAFETY: the field length was checked above.
            unsafe { chunk_body::<4, 4, 4, Split, E>(plan, table, tpl, x, ci, e) }
        }
    }
}

/// Runs `f` on every chunk through `exec` and sums its results in chunk
/// order (deterministic whatever the executor).
///
/// Each task takes its chunk's output range: a task index that comes twice
/// (a faulty [`Executor`]) panics before it touches the output, so no two
/// live views of one range can exist whatever the executor does.
fn reduce(plan: &Plan, exec: &dyn Executor, f: &(dyn Fn(usize) -> f64 + Sync)) -> f64 {
    let n = plan.chunks.len();
    let parts = [const { AtomicU64::new(0) }; MAX_CHUNKS];
    let taken = [const { AtomicBool::new(false) }; MAX_CHUNKS];
    exec.for_each(n, &|i| {
        take(&taken, n, i);
        parts[i].store(f(i).to_bits(), Ordering::Relaxed)
    });
    parts[..n]
        .iter()
        .map(|p| f64::from_bits(p.load(Ordering::Relaxed)))
        .fold(0.0, |s, x| s + x)
}

/// Marks task `i` of `n` as run; panics if it is out of range or ran
/// before.
fn take(taken: &[AtomicBool; MAX_CHUNKS], n: usize, i: usize) {
    assert!(
        i < n && !taken[i].swap(true, Ordering::AcqRel),
        "executor ran task {i} of {n} twice or out of range"
    );
}

/// As [`reduce`] with two sums.
fn reduce2(
    plan: &Plan,
    exec: &dyn Executor,
    f: &(dyn Fn(usize) -> (f64, f64) + Sync),
) -> (f64, f64) {
    let n = plan.chunks.len();
    let p0 = [const { AtomicU64::new(0) }; MAX_CHUNKS];
    let p1 = [const { AtomicU64::new(0) }; MAX_CHUNKS];
    let taken = [const { AtomicBool::new(false) }; MAX_CHUNKS];
    exec.for_each(n, &|i| {
        take(&taken, n, i);
        let (a, b) = f(i);
        p0[i].store(a.to_bits(), Ordering::Relaxed);
        p1[i].store(b.to_bits(), Ordering::Relaxed);
    });
    let mut s = (0.0, 0.0);
    for i in 0..n {
        s.0 += f64::from_bits(p0[i].load(Ordering::Relaxed));
        s.1 += f64::from_bits(p1[i].load(Ordering::Relaxed));
    }
    s
}

/// The f64 partial sums of one chunk's reduction: one per lane (vectors of
/// up to 16 lanes add into the first `W`) and one for the per-cell path.
/// Nothing is summed across lanes until [`Acc::total`], which adds the
/// lanes in a fixed pairwise tree, so the result depends only on the
/// plan, not on the number of workers.
#[derive(Clone, Copy)]
struct Acc {
    lanes: [f64; 16],
    one: f64,
}

impl Acc {
    const ZERO: Acc = Acc {
        lanes: [0.0; 16],
        one: 0.0,
    };

    /// The first `W` lane sums.
    #[inline(always)]
    fn first<const W: usize>(&mut self) -> &mut [f64; W] {
        (&mut self.lanes[..W]).try_into().expect("at most 16 lanes")
    }

    /// Adds `x_l^2 + y_l^2 + z_l^2` of the lanes `l >= skip`.
    #[inline(always)]
    fn sq<const W: usize>(&mut self, r: &[[f32; W]; 3], skip: usize) {
        let acc = self.first::<W>();
        let sq = |l: usize| {
            let (x, y, z) = (r[0][l] as f64, r[1][l] as f64, r[2][l] as f64);
            x * x + y * y + z * z
        };
        // Whole vectors (all but a run's last) take the branch-free loop.
        if skip == 0 {
            for l in 0..W {
                acc[l] += sq(l);
            }
        } else {
            for l in skip..W {
                acc[l] += sq(l);
            }
        }
    }

    /// Adds `x_l . y_l` of the lanes `l >= skip`.
    #[inline(always)]
    fn dot<const W: usize>(&mut self, x: &[[f32; W]; 3], y: &[[f32; W]; 3], skip: usize) {
        let acc = self.first::<W>();
        let d = |l: usize| {
            x[0][l] as f64 * y[0][l] as f64
                + x[1][l] as f64 * y[1][l] as f64
                + x[2][l] as f64 * y[2][l] as f64
        };
        if skip == 0 {
            for l in 0..W {
                acc[l] += d(l);
            }
        } else {
            for l in skip..W {
                acc[l] += d(l);
            }
        }
    }

    /// Adds a value of the per-cell path.
    #[inline(always)]
    fn add(&mut self, x: f64) {
        self.one += x;
    }

    /// The sum: the lanes in a fixed pairwise tree, then the per-cell sum.
    fn total(&self) -> f64 {
        tree_sum(self.lanes) + self.one
    }
}

/// Pairwise sum of the lanes in a fixed order (`W` a power of two).
#[inline(always)]
fn tree_sum<const W: usize>(mut v: [f64; W]) -> f64 {
    let mut w = W;
    while w > 1 {
        w /= 2;
        for l in 0..w {
            v[l] += v[l + w];
        }
    }
    v[0]
}

#[inline(always)]
fn lanes<const W: usize>(s: &[f32], p: usize) -> [f32; W] {
    V::<W>::from_slice(&s[p..p + W]).0
}

/// Lane masks of the constraints at nodes `p .. p + W`: `free[a][l]` is
/// all ones where component `a` of node `l` is free, zero where fixed;
/// `none[l]` all ones where the node has no constraint. Bit masks (not
/// branches), so the epilogues compile to vector ands and blends.
#[inline(always)]
fn masks<const W: usize>(fixed: &[Mask], p: usize) -> ([[u32; W]; 3], [u32; W]) {
    let m = &fixed[p..p + W];
    let mut free = [[0u32; W]; 3];
    let mut none = [0u32; W];
    for l in 0..W {
        let ml = m[l] as u32;
        for a in 0..3 {
            free[a][l] = ((ml >> a) & 1).wrapping_sub(1);
        }
        none[l] = ((ml != 0) as u32).wrapping_sub(1);
    }
    (free, none)
}

/// `x` where `mask` is all ones, `+0.0` where it is zero.
#[inline(always)]
fn keep(x: f32, mask: u32) -> f32 {
    f32::from_bits(x.to_bits() & mask)
}

/// `a` where `mask` is all ones, `b` where it is zero.
#[inline(always)]
fn pick(a: f32, b: f32, mask: u32) -> f32 {
    f32::from_bits((a.to_bits() & mask) | (b.to_bits() & !mask))
}

/// `(A x)_p` at one cell (runs shorter than the narrowest vector): the
/// reference formula over the template's nonzero neighbour `blocks`,
/// vectorised over the 9 entries of each block (the neighbour's `(x, y,
/// z)` repeated three times against the row-major block), in two
/// accumulators (even and odd blocks) so that consecutive blocks do not
/// wait for each other; the three row sums at the end. Same value as
/// [`reference::apply_at`](super::reference::apply_at) up to round-off.
///
/// # Safety
/// `x` must cover `p` and its neighbours ([`Plan::check_len`]), and the
/// blocks must be those of `p`'s template.
#[inline(always)]
unsafe fn apply_cell(
    t: &[f32; TEMPLATE_LEN],
    blocks: &[Block],
    x: &Field3<f32>,
    p: usize,
) -> [f32; 3] {
    let (xs, ys, zs) = (x.c[0].as_ptr(), x.c[1].as_ptr(), x.c[2].as_ptr());
    let block = |b: &Block| -> ([f32; 9], [f32; 9]) {
        let j = p as isize + b.off as isize;
        // SAFETY: the caller guarantees the neighbour `j` is inside the
        // field; `9 o + 9 <= TEMPLATE_LEN` as `o < NEIGHBOURS`.
        let (u, blk) = unsafe {
            let (a, bb, c) = (*xs.offset(j), *ys.offset(j), *zs.offset(j));
            let blk: [f32; 9] = t
                .as_ptr()
                .add(9 * b.o as usize)
                .cast::<[f32; 9]>()
                .read_unaligned();
            ([a, bb, c, a, bb, c, a, bb, c], blk)
        };
        (u, blk)
    };
    let mut acc = [0.0f32; 9];
    let mut acc2 = [0.0f32; 9];
    let pairs = blocks.chunks_exact(2);
    let rest = pairs.remainder();
    for pr in pairs {
        let (u0, b0) = block(&pr[0]);
        let (u1, b1) = block(&pr[1]);
        for k in 0..9 {
            acc[k] += b0[k] * u0[k];
            acc2[k] += b1[k] * u1[k];
        }
    }
    for b in rest {
        let (u0, b0) = block(b);
        for k in 0..9 {
            acc[k] += b0[k] * u0[k];
        }
    }
    for k in 0..9 {
        acc[k] += acc2[k];
    }
    [
        acc[0] + acc[1] + acc[2],
        acc[3] + acc[4] + acc[5],
        acc[6] + acc[7] + acc[8],
    ]
}

// ----- epilogues -------------------------------------------------------

/// `out = A x`, zero at fixed components; optionally `sum x . out`.
struct ApplyEpi<'a, 'b> {
    fixed: &'a [Mask],
    x: &'a Field3<f32>,
    out: FieldSliceMut<'b, f32>,
    dot: Acc,
}

impl Epi for ApplyEpi<'_, '_> {
    #[inline(always)]
    fn vector<const W: usize>(&mut self, _t: usize, p: usize, kv: &[V<W>; 3], skip: usize) {
        let (free, _) = masks::<W>(self.fixed, p);
        let q = p - self.out.base;
        let mut o = [[0.0f32; W]; 3];
        for a in 0..3 {
            for l in 0..W {
                o[a][l] = keep(kv[a].0[l], free[a][l]);
            }
            self.out.c[a][q..q + W].copy_from_slice(&o[a]);
        }
        let xs = [0, 1, 2].map(|a| lanes::<W>(&self.x.c[a], p));
        self.dot.dot(&xs, &o, skip);
    }

    #[inline(always)]
    fn cell(&mut self, p: usize, _t: usize, v: [f32; 3]) {
        let m = self.fixed[p];
        let q = p - self.out.base;
        for a in 0..3 {
            let o = if m & (1 << a) != 0 { 0.0 } else { v[a] };
            self.out.c[a][q] = o;
            self.dot.add(self.x.c[a][p] as f64 * o as f64);
        }
    }
}

/// `r = b - A x`, `z = D^-1 r`, `p = z`, zero at fixed components;
/// `(||r||^2, r . z)`: the start of a conjugate-gradient solve in one pass.
struct ResidualPrecEpi<'a, 'b> {
    fixed: &'a [Mask],
    block_inv: &'a [[f32; 9]],
    diag_inv: &'a [[f32; 3]],
    b: &'a Field3<f32>,
    r: FieldSliceMut<'b, f32>,
    z: FieldSliceMut<'b, f32>,
    p: FieldSliceMut<'b, f32>,
    rr: Acc,
    rz: Acc,
}

impl Epi for ResidualPrecEpi<'_, '_> {
    #[inline(always)]
    fn vector<const W: usize>(&mut self, t: usize, p: usize, kv: &[V<W>; 3], skip: usize) {
        let (free, none) = masks::<W>(self.fixed, p);
        let q = p - self.r.base;
        let mut rv = [[0.0f32; W]; 3];
        for a in 0..3 {
            let b = lanes::<W>(&self.b.c[a], p);
            for l in 0..W {
                rv[a][l] = keep(b[l] - kv[a].0[l], free[a][l]);
            }
            self.r.c[a][q..q + W].copy_from_slice(&rv[a]);
        }
        let (bi, d) = (&self.block_inv[t], &self.diag_inv[t]);
        let mut zv = [[0.0f32; W]; 3];
        for a in 0..3 {
            for l in 0..W {
                let full =
                    bi[3 * a] * rv[0][l] + bi[3 * a + 1] * rv[1][l] + bi[3 * a + 2] * rv[2][l];
                zv[a][l] = pick(full, keep(d[a] * rv[a][l], free[a][l]), none[l]);
            }
            self.z.c[a][q..q + W].copy_from_slice(&zv[a]);
            self.p.c[a][q..q + W].copy_from_slice(&zv[a]);
        }
        self.rr.sq(&rv, skip);
        self.rz.dot(&rv, &zv, skip);
    }

    #[inline(always)]
    fn cell(&mut self, p: usize, t: usize, v: [f32; 3]) {
        let m = self.fixed[p];
        let q = p - self.r.base;
        let rv: [f32; 3] = std::array::from_fn(|a| {
            if m & (1 << a) != 0 {
                0.0
            } else {
                self.b.c[a][p] - v[a]
            }
        });
        let zv = precondition_one(m, &self.block_inv[t], &self.diag_inv[t], rv);
        for a in 0..3 {
            self.r.c[a][q] = rv[a];
            self.z.c[a][q] = zv[a];
            self.p.c[a][q] = zv[a];
            self.rr.add(rv[a] as f64 * rv[a] as f64);
            self.rz.add(rv[a] as f64 * zv[a] as f64);
        }
    }
}

/// `r = b - A x`, zero at fixed components; `||r||^2`.
struct ResidualEpi<'a, 'b> {
    fixed: &'a [Mask],
    b: &'a Field3<f32>,
    r: FieldSliceMut<'b, f32>,
    rr: Acc,
}

impl Epi for ResidualEpi<'_, '_> {
    #[inline(always)]
    fn vector<const W: usize>(&mut self, _t: usize, p: usize, kv: &[V<W>; 3], skip: usize) {
        let (free, _) = masks::<W>(self.fixed, p);
        let q = p - self.r.base;
        let mut o = [[0.0f32; W]; 3];
        for a in 0..3 {
            let b = lanes::<W>(&self.b.c[a], p);
            for l in 0..W {
                o[a][l] = keep(b[l] - kv[a].0[l], free[a][l]);
            }
            self.r.c[a][q..q + W].copy_from_slice(&o[a]);
        }
        self.rr.sq(&o, skip);
    }

    #[inline(always)]
    fn cell(&mut self, p: usize, _t: usize, v: [f32; 3]) {
        let m = self.fixed[p];
        let q = p - self.r.base;
        for a in 0..3 {
            let ra = if m & (1 << a) != 0 {
                0.0
            } else {
                self.b.c[a][p] - v[a]
            };
            self.r.c[a][q] = ra;
            self.rr.add(ra as f64 * ra as f64);
        }
    }
}

/// The CNN sweep `out = sat(u + omega D^-1 (b - K u))`; `||r||^2`.
struct SweepEpi<'a, 'b> {
    s: &'a Sweep<'a, f32>,
    u: &'a Field3<f32>,
    out: FieldSliceMut<'b, f32>,
    rr: Acc,
}

impl Epi for SweepEpi<'_, '_> {
    #[inline(always)]
    fn vector<const W: usize>(&mut self, t: usize, p: usize, kv: &[V<W>; 3], skip: usize) {
        let s = self.s;
        let (free, none) = masks::<W>(s.fixed, p);
        let mut r = [[0.0f32; W]; 3];
        for a in 0..3 {
            let b = lanes::<W>(&s.bias.c[a], p);
            for l in 0..W {
                r[a][l] = keep(b[l] - kv[a].0[l], free[a][l]);
            }
        }
        self.rr.sq(&r, skip);
        let bi = &s.block_inv[t];
        let d = &s.diag_inv[t];
        let q = p - self.out.base;
        let (omega, scale) = (s.omega, s.scale);
        for a in 0..3 {
            let u = lanes::<W>(&self.u.c[a], p);
            let mut o = [0.0f32; W];
            for l in 0..W {
                let full = bi[3 * a] * r[0][l] + bi[3 * a + 1] * r[1][l] + bi[3 * a + 2] * r[2][l];
                let z = pick(full, d[a] * r[a][l], none[l]);
                let x = u[l] + omega * z;
                // `x.max(-scale).min(scale)` (a NaN becomes -scale), as
                // compare-and-select so it maps to maxps / minps.
                let y = if x > -scale { x } else { -scale };
                o[l] = if y < scale { y } else { scale };
            }
            self.out.c[a][q..q + W].copy_from_slice(&o);
        }
    }

    #[inline(always)]
    fn cell(&mut self, p: usize, t: usize, v: [f32; 3]) {
        // The reference code of `sweep_range` at one cell.
        let s = self.s;
        let m = s.fixed[p];
        let mut r = [0.0f32; 3];
        for a in 0..3 {
            if m & (1 << a) == 0 {
                r[a] = s.bias.c[a][p] - v[a];
                self.rr.add(r[a] as f64 * r[a] as f64);
            }
        }
        let z = if m == 0 {
            let bi = &s.block_inv[t];
            std::array::from_fn(|a| bi[3 * a] * r[0] + bi[3 * a + 1] * r[1] + bi[3 * a + 2] * r[2])
        } else {
            let d = &s.diag_inv[t];
            [d[0] * r[0], d[1] * r[1], d[2] * r[2]]
        };
        let q = p - self.out.base;
        for a in 0..3 {
            let x = self.u.c[a][p] + s.omega * z[a];
            self.out.c[a][q] = x.max(-s.scale).min(s.scale);
        }
    }
}

/// The right-hand side of a dynamic step:
/// `bias = f + cv C ubar + m (cm ubar + cv vbar)`.
struct StepBiasEpi<'a, 'b> {
    mass: &'a [f32],
    force: &'a Field3<f32>,
    ubar: &'a Field3<f32>,
    vbar: &'a Field3<f32>,
    cv: f32,
    cm: f32,
    out: FieldSliceMut<'b, f32>,
}

impl Epi for StepBiasEpi<'_, '_> {
    #[inline(always)]
    fn vector<const W: usize>(&mut self, t: usize, p: usize, kv: &[V<W>; 3], _skip: usize) {
        let m = self.mass[t];
        let q = p - self.out.base;
        for a in 0..3 {
            let f = lanes::<W>(&self.force.c[a], p);
            let ub = lanes::<W>(&self.ubar.c[a], p);
            let vb = lanes::<W>(&self.vbar.c[a], p);
            let mut o = [0.0f32; W];
            for l in 0..W {
                o[l] = f[l] + self.cv * kv[a].0[l] + m * (self.cm * ub[l] + self.cv * vb[l]);
            }
            self.out.c[a][q..q + W].copy_from_slice(&o);
        }
    }

    #[inline(always)]
    fn cell(&mut self, p: usize, t: usize, cu: [f32; 3]) {
        let m = self.mass[t];
        let q = p - self.out.base;
        for a in 0..3 {
            self.out.c[a][q] = self.force.c[a][p]
                + self.cv * cu[a]
                + m * (self.cm * self.ubar.c[a][p] + self.cv * self.vbar.c[a][p]);
        }
    }
}

// ----- element-wise chunk kernels (memory bound; plain loops) -----------

/// `sum x . y` over the runs of a chunk, 8 partial sums per run.
fn dot_runs(runs: &[Run], x: &Field3<f32>, y: &Field3<f32>) -> f64 {
    let mut s = 0.0;
    for r in runs {
        let (lo, hi) = (r.start as usize, (r.start + r.len) as usize);
        let mut acc = [0.0f64; 8];
        for a in 0..3 {
            let (xs, ys) = (&x.c[a][lo..hi], &y.c[a][lo..hi]);
            let (xc, yc) = (xs.chunks_exact(8), ys.chunks_exact(8));
            let (xr, yr) = (xc.remainder(), yc.remainder());
            for (xv, yv) in xc.zip(yc) {
                for l in 0..8 {
                    acc[l] += xv[l] as f64 * yv[l] as f64;
                }
            }
            for (xv, yv) in xr.iter().zip(yr) {
                acc[0] += *xv as f64 * *yv as f64;
            }
        }
        s += acc.iter().sum::<f64>();
    }
    s
}

impl Plan {
    /// The chunk kernel of [`Plan::sweep`]: chunk `i` of the sweep `s`
    /// (whose `op.cells` are ignored: the plan's cells are swept), written
    /// to `out`, which must cover [`Plan::chunk_nodes`]`(i)`. Returns
    /// `||r||^2` over the chunk's cells.
    ///
    /// # Panics
    /// If `out` does not cover the chunk, or `u` / the sweep's tables are
    /// too short for the plan.
    pub fn sweep_chunk(
        &self,
        s: &Sweep<'_, f32>,
        i: usize,
        u: &Field3<f32>,
        out: FieldSliceMut<'_, f32>,
    ) -> f64 {
        let mut e = SweepEpi {
            s,
            u,
            out,
            rr: Acc::ZERO,
        };
        run_chunk(self, s.op.table, s.op.tpl, u, i, &mut e);
        e.rr.total()
    }

    /// One synchronous CNN sweep over the plan's cells, as
    /// [`reference::sweep_range`](super::reference::sweep_range) (same arithmetic up to round-off: fused
    /// multiply-adds, another summation order), the chunks run by `exec`.
    /// `out` must be a whole field (padded lattice size). Returns
    /// `||r||^2`, summed in chunk order.
    pub fn sweep(
        &self,
        s: &Sweep<'_, f32>,
        u: &Field3<f32>,
        out: &mut Field3<f32>,
        exec: &dyn Executor,
    ) -> f64 {
        self.passes.bump();
        let share = FieldShare::new(out);
        reduce(self, exec, &|i| {
            let r = self.chunk_nodes(i);
            // SAFETY: chunks cover disjoint node ranges, one task each.
            let o = unsafe { share.range(r.start, r.end) };
            self.sweep_chunk(s, i, u, o)
        })
    }

    /// `out = A x` on the plan's cells, zero at fixed components (as
    /// [`reference::apply_masked`](super::reference::apply_masked)).
    pub fn apply_masked(
        &self,
        op: &Operator<'_, f32>,
        fixed: &[Mask],
        x: &Field3<f32>,
        out: &mut Field3<f32>,
        exec: &dyn Executor,
    ) {
        self.apply_dot(op, fixed, x, out, exec);
    }

    /// [`Plan::apply_masked`] and `sum x . out` in one pass (the
    /// `p . A p` of conjugate gradients).
    pub fn apply_dot(
        &self,
        op: &Operator<'_, f32>,
        fixed: &[Mask],
        x: &Field3<f32>,
        out: &mut Field3<f32>,
        exec: &dyn Executor,
    ) -> f64 {
        self.passes.bump();
        let share = FieldShare::new(out);
        reduce(self, exec, &|i| {
            let r = self.chunk_nodes(i);
            // SAFETY: chunks cover disjoint node ranges, one task each.
            let o = unsafe { share.range(r.start, r.end) };
            let mut e = ApplyEpi {
                fixed,
                x,
                out: o,
                dot: Acc::ZERO,
            };
            run_chunk(self, op.table, op.tpl, x, i, &mut e);
            e.dot.total()
        })
    }

    /// `r = b - A x` on the plan's cells, zero at fixed components;
    /// returns `||r||^2` (as [`reference::residual`](super::reference::residual)).
    pub fn residual(
        &self,
        op: &Operator<'_, f32>,
        fixed: &[Mask],
        b: &Field3<f32>,
        x: &Field3<f32>,
        r: &mut Field3<f32>,
        exec: &dyn Executor,
    ) -> f64 {
        self.passes.bump();
        let share = FieldShare::new(r);
        reduce(self, exec, &|i| {
            let nr = self.chunk_nodes(i);
            // SAFETY: chunks cover disjoint node ranges, one task each.
            let o = unsafe { share.range(nr.start, nr.end) };
            let mut e = ResidualEpi {
                fixed,
                b,
                r: o,
                rr: Acc::ZERO,
            };
            run_chunk(self, op.table, op.tpl, x, i, &mut e);
            e.rr.total()
        })
    }

    /// The start of a preconditioned conjugate-gradient solve in one pass:
    /// `r = b - A x`, `z = D^-1 r`, `p = z` on the plan's cells (zero at
    /// fixed components); returns `(r . r, r . z)`. Equal to
    /// [`Plan::residual`], [`Plan::precondition`], a copy and
    /// [`Plan::dot`], up to summation order.
    #[allow(clippy::too_many_arguments)]
    pub fn residual_precondition(
        &self,
        op: &Operator<'_, f32>,
        fixed: &[Mask],
        block_inv: &[[f32; 9]],
        diag_inv: &[[f32; 3]],
        b: &Field3<f32>,
        x: &Field3<f32>,
        r: &mut Field3<f32>,
        z: &mut Field3<f32>,
        p: &mut Field3<f32>,
        exec: &dyn Executor,
    ) -> (f64, f64) {
        self.passes.bump();
        let (rs, zs, ps) = (FieldShare::new(r), FieldShare::new(z), FieldShare::new(p));
        reduce2(self, exec, &|i| {
            let nr = self.chunk_nodes(i);
            // SAFETY: chunks cover disjoint node ranges, one task each.
            let (ro, zo, po) = unsafe {
                (
                    rs.range(nr.start, nr.end),
                    zs.range(nr.start, nr.end),
                    ps.range(nr.start, nr.end),
                )
            };
            let mut e = ResidualPrecEpi {
                fixed,
                block_inv,
                diag_inv,
                b,
                r: ro,
                z: zo,
                p: po,
                rr: Acc::ZERO,
                rz: Acc::ZERO,
            };
            run_chunk(self, op.table, op.tpl, x, i, &mut e);
            (e.rr.total(), e.rz.total())
        })
    }

    /// The right-hand side of a dynamic step on the plan's cells:
    /// `out = force + cv (C ubar) + m_t (cm ubar + cv vbar)`, with `op` the
    /// viscous operator `C` and `mass` the lumped mass per template (kg).
    #[allow(clippy::too_many_arguments)]
    pub fn step_bias(
        &self,
        op: &Operator<'_, f32>,
        mass: &[f32],
        force: &Field3<f32>,
        ubar: &Field3<f32>,
        vbar: &Field3<f32>,
        cv: f32,
        cm: f32,
        out: &mut Field3<f32>,
        exec: &dyn Executor,
    ) {
        self.passes.bump();
        let share = FieldShare::new(out);
        reduce(self, exec, &|i| {
            let nr = self.chunk_nodes(i);
            // SAFETY: chunks cover disjoint node ranges, one task each.
            let o = unsafe { share.range(nr.start, nr.end) };
            let mut e = StepBiasEpi {
                mass,
                force,
                ubar,
                vbar,
                cv,
                cm,
                out: o,
            };
            run_chunk(self, op.table, op.tpl, ubar, i, &mut e);
            0.0
        });
    }

    /// `sum x . y` over the plan's cells, in f64 (as [`reference::dot`](super::reference::dot)),
    /// summed per chunk then in chunk order.
    pub fn dot(&self, x: &Field3<f32>, y: &Field3<f32>, exec: &dyn Executor) -> f64 {
        self.check_len(x.len().min(y.len()));
        reduce(self, exec, &|i| dot_runs(self.chunk_runs(i), x, y))
    }

    /// `z = D^-1 r` on the plan's cells (as [`reference::precondition`](super::reference::precondition)).
    #[allow(clippy::too_many_arguments)]
    pub fn precondition(
        &self,
        tpl: &[u32],
        block_inv: &[[f32; 9]],
        diag_inv: &[[f32; 3]],
        fixed: &[Mask],
        r: &Field3<f32>,
        z: &mut Field3<f32>,
        exec: &dyn Executor,
    ) {
        let share = FieldShare::new(z);
        reduce(self, exec, &|i| {
            let nr = self.chunk_nodes(i);
            // SAFETY: chunks cover disjoint node ranges, one task each.
            let mut zo = unsafe { share.range(nr.start, nr.end) };
            for run in self.chunk_runs(i) {
                let p0 = run.start as usize;
                let t = tpl[p0] as usize;
                precondition_run(
                    p0..p0 + run.len as usize,
                    &block_inv[t],
                    &diag_inv[t],
                    fixed,
                    r,
                    &mut zo,
                );
            }
            0.0
        });
    }

    /// The fused update of a conjugate-gradient iteration: `u += alpha p`,
    /// `r -= alpha q`, `z = D^-1 r`; returns `(r . r, r . z)`. Equal to
    /// [`reference::axpy`](super::reference::axpy) twice, [`reference::dot`](super::reference::dot), then
    /// [`reference::precondition`](super::reference::precondition) and [`reference::dot`](super::reference::dot).
    #[allow(clippy::too_many_arguments)]
    pub fn cg_update(
        &self,
        tpl: &[u32],
        block_inv: &[[f32; 9]],
        diag_inv: &[[f32; 3]],
        fixed: &[Mask],
        alpha: f32,
        p: &Field3<f32>,
        q: &Field3<f32>,
        u: &mut Field3<f32>,
        r: &mut Field3<f32>,
        z: &mut Field3<f32>,
        exec: &dyn Executor,
    ) -> (f64, f64) {
        let (us, rs, zs) = (FieldShare::new(u), FieldShare::new(r), FieldShare::new(z));
        reduce2(self, exec, &|i| {
            let nr = self.chunk_nodes(i);
            // SAFETY: chunks cover disjoint node ranges, one task each.
            let (uo, ro, zo) = unsafe {
                (
                    us.range(nr.start, nr.end),
                    rs.range(nr.start, nr.end),
                    zs.range(nr.start, nr.end),
                )
            };
            let mut c = CgChunk {
                runs: self.chunk_runs(i),
                base: nr.start,
                tpl,
                block_inv,
                diag_inv,
                fixed,
                alpha,
                p,
                q,
                u: uo,
                r: ro,
                z: zo,
            };
            cg_chunk(self.level, &mut c)
        })
    }

    /// `y += alpha x` on the plan's cells (as
    /// [`reference::axpy`](super::reference::axpy)).
    pub fn axpy(&self, alpha: f32, x: &Field3<f32>, y: &mut Field3<f32>, exec: &dyn Executor) {
        let share = FieldShare::new(y);
        reduce(self, exec, &|i| {
            let nr = self.chunk_nodes(i);
            // SAFETY: chunks cover disjoint node ranges, one task each.
            let yo = unsafe { share.range(nr.start, nr.end) };
            for run in self.chunk_runs(i) {
                let (lo, hi) = (run.start as usize, (run.start + run.len) as usize);
                for a in 0..3 {
                    let ys = &mut yo.c[a][lo - nr.start..hi - nr.start];
                    for (yv, xv) in ys.iter_mut().zip(&x.c[a][lo..hi]) {
                        *yv += alpha * *xv;
                    }
                }
            }
            0.0
        });
    }

    /// `p = z + beta p` on the plan's cells (as [`reference::xpby`](super::reference::xpby)).
    pub fn xpby(&self, z: &Field3<f32>, beta: f32, p: &mut Field3<f32>, exec: &dyn Executor) {
        let share = FieldShare::new(p);
        reduce(self, exec, &|i| {
            let nr = self.chunk_nodes(i);
            // SAFETY: chunks cover disjoint node ranges, one task each.
            let po = unsafe { share.range(nr.start, nr.end) };
            for run in self.chunk_runs(i) {
                let (lo, hi) = (run.start as usize, (run.start + run.len) as usize);
                for a in 0..3 {
                    let ps = &mut po.c[a][lo - nr.start..hi - nr.start];
                    for (pv, zv) in ps.iter_mut().zip(&z.c[a][lo..hi]) {
                        *pv = *zv + beta * *pv;
                    }
                }
            }
            0.0
        });
    }
}

/// The arguments of one chunk of [`Plan::cg_update`].
struct CgChunk<'a, 'b> {
    runs: &'a [Run],
    base: usize,
    tpl: &'a [u32],
    block_inv: &'a [[f32; 9]],
    diag_inv: &'a [[f32; 3]],
    fixed: &'a [Mask],
    alpha: f32,
    p: &'a Field3<f32>,
    q: &'a Field3<f32>,
    u: FieldSliceMut<'b, f32>,
    r: FieldSliceMut<'b, f32>,
    z: FieldSliceMut<'b, f32>,
}

/// One chunk of [`Plan::cg_update`] at `level`.
fn cg_chunk(level: Level, c: &mut CgChunk<'_, '_>) -> (f64, f64) {
    match level {
        #[cfg(target_arch = "x86_64")]
        Level::Avx512 => {
            #[target_feature(enable = "avx512f,avx2,fma")]
            fn go(c: &mut CgChunk<'_, '_>) -> (f64, f64) {
                cg_body::<16>(c)
            }
            // SAFETY: a plan only holds a level this CPU supports.
            unsafe { go(c) }
        }
        #[cfg(target_arch = "x86_64")]
        Level::Avx2 => {
            #[target_feature(enable = "avx2,fma")]
            fn go(c: &mut CgChunk<'_, '_>) -> (f64, f64) {
                cg_body::<8>(c)
            }
            // SAFETY: as above.
            unsafe { go(c) }
        }
        _ => cg_body::<4>(c),
    }
}

/// The CG update over a chunk's runs, `W` nodes at a time (the
/// element-wise arithmetic of the reference, the masks as bit masks), the
/// rest of each run node by node.
#[inline(always)]
fn cg_body<const W: usize>(c: &mut CgChunk<'_, '_>) -> (f64, f64) {
    let (mut rr, mut rz) = (Acc::ZERO, Acc::ZERO);
    for run in c.runs {
        let (lo, hi) = (run.start as usize, (run.start + run.len) as usize);
        // W lanes, then 4 (the run's tail), then node by node.
        let mut k = lo;
        while k + W <= hi {
            cg_lanes::<W>(c, k, &mut rr, &mut rz);
            k += W;
        }
        while k + 4 <= hi {
            cg_lanes::<4>(c, k, &mut rr, &mut rz);
            k += 4;
        }
        let t = c.tpl[lo] as usize;
        let (bi, d) = (&c.block_inv[t], &c.diag_inv[t]);
        let alpha = c.alpha;
        for k in k..hi {
            let q0 = k - c.base;
            let mut rv = [0.0f32; 3];
            for a in 0..3 {
                c.u.c[a][q0] += alpha * c.p.c[a][k];
                c.r.c[a][q0] -= alpha * c.q.c[a][k];
                rv[a] = c.r.c[a][q0];
            }
            let zv = precondition_one(c.fixed[k], bi, d, rv);
            for a in 0..3 {
                c.z.c[a][q0] = zv[a];
                rr.add(rv[a] as f64 * rv[a] as f64);
                rz.add(rv[a] as f64 * zv[a] as f64);
            }
        }
    }
    (rr.total(), rz.total())
}

/// The CG update at nodes `k .. k + W` (one run, so one template).
#[inline(always)]
fn cg_lanes<const W: usize>(c: &mut CgChunk<'_, '_>, k: usize, rr: &mut Acc, rz: &mut Acc) {
    let alpha = c.alpha;
    let t = c.tpl[k] as usize;
    let (bi, d) = (&c.block_inv[t], &c.diag_inv[t]);
    let q0 = k - c.base;
    let mut rv = [[0.0f32; W]; 3];
    for a in 0..3 {
        let us = &mut c.u.c[a][q0..q0 + W];
        let ps = &c.p.c[a][k..k + W];
        for l in 0..W {
            us[l] += alpha * ps[l];
        }
        let rs = &mut c.r.c[a][q0..q0 + W];
        let qs = &c.q.c[a][k..k + W];
        for l in 0..W {
            rs[l] -= alpha * qs[l];
        }
        rv[a].copy_from_slice(rs);
    }
    let (free, none) = masks::<W>(c.fixed, k);
    let mut zv = [[0.0f32; W]; 3];
    for a in 0..3 {
        for l in 0..W {
            let full = bi[3 * a] * rv[0][l] + bi[3 * a + 1] * rv[1][l] + bi[3 * a + 2] * rv[2][l];
            zv[a][l] = pick(full, keep(d[a] * rv[a][l], free[a][l]), none[l]);
        }
        c.z.c[a][q0..q0 + W].copy_from_slice(&zv[a]);
    }
    rr.sq(&rv, 0);
    rz.dot(&rv, &zv, 0);
}

/// `z = D^-1 r` on one run (one template), reading `r` from a whole field.
fn precondition_run(
    nodes: Range<usize>,
    bi: &[f32; 9],
    d: &[f32; 3],
    fixed: &[Mask],
    r: &Field3<f32>,
    z: &mut FieldSliceMut<'_, f32>,
) {
    let base = z.base;
    for p in nodes {
        let rv = [r.c[0][p], r.c[1][p], r.c[2][p]];
        let zv = precondition_one(fixed[p], bi, d, rv);
        for a in 0..3 {
            z.c[a][p - base] = zv[a];
        }
    }
}

/// The cell update of [`reference::precondition`](super::reference::precondition) at one cell.
#[inline(always)]
fn precondition_one(m: Mask, bi: &[f32; 9], d: &[f32; 3], rv: [f32; 3]) -> [f32; 3] {
    if m == 0 {
        std::array::from_fn(|a| bi[3 * a] * rv[0] + bi[3 * a + 1] * rv[1] + bi[3 * a + 2] * rv[2])
    } else {
        std::array::from_fn(|a| if m & (1 << a) != 0 { 0.0 } else { d[a] * rv[a] })
    }
}

/// A CNN sweep with its plan, from [`crate::Cnn::fast_sweep`]: the static
/// sweep of the network (current forces and constraints) on the fast path.
#[derive(Clone, Copy)]
pub struct FastSweep<'a> {
    /// The sweep (as [`crate::Cnn::static_sweep`] gives it: the reference
    /// kernel takes it too).
    pub sweep: Sweep<'a, f32>,
    /// The network's plan.
    pub plan: &'a Plan,
}

impl FastSweep<'_> {
    /// One sweep from `u` into `out` (whole fields of the padded lattice
    /// size, prescribed values in both), the chunks run by `exec`; returns
    /// `||r||^2` of `u`.
    pub fn run(&self, u: &Field3<f32>, out: &mut Field3<f32>, exec: &dyn Executor) -> f64 {
        self.plan.sweep(&self.sweep, u, out, exec)
    }
}

/// The runs of `cells` (consecutive cells of one template).
fn runs_of(cells: &[u32], tpl: &[u32], templates: usize) -> Vec<Run> {
    let mut runs: Vec<Run> = Vec::new();
    for &p in cells {
        let t = tpl[p as usize];
        assert!(
            (t as usize) < templates,
            "plan: template id {t} of cell {p}"
        );
        match runs.last_mut() {
            Some(r) if r.start + r.len == p && tpl[r.start as usize] == t => r.len += 1,
            _ => runs.push(Run { start: p, len: 1 }),
        }
    }
    runs
}

/// Chunks at run boundaries, at least a target of cells each (but the
/// last), so that there are at most [`MAX_CHUNKS`]; runs longer than the
/// target are split first. Returns the split runs and the chunks.
fn chunked(runs: Vec<Run>, cells: usize) -> (Vec<Run>, Vec<Chunk>) {
    let target = MIN_CHUNK_CELLS.max(cells.div_ceil(MAX_CHUNKS - 1));
    let mut split = Vec::with_capacity(runs.len());
    for r in runs {
        let mut s = 0;
        while s < r.len {
            let len = (r.len - s).min(target as u32);
            split.push(Run {
                start: r.start + s,
                len,
            });
            s += len;
        }
    }
    let runs = split;
    let mut chunks = Vec::new();
    let (mut first, mut count) = (0usize, 0usize);
    for (i, r) in runs.iter().enumerate() {
        count += r.len as usize;
        if count >= target || i + 1 == runs.len() {
            let last = &runs[i];
            chunks.push(Chunk {
                runs: [first as u32, i as u32 + 1],
                nodes: [runs[first].start, last.start + last.len],
            });
            first = i + 1;
            count = 0;
        }
    }
    debug_assert!(chunks.len() <= MAX_CHUNKS);
    (runs, chunks)
}

/// The nonzero coefficients of each template, grouped by (row, column):
/// the start of each of its nine groups (and the end) in the entries.
#[allow(clippy::type_complexity)]
fn coefficient_entries(
    templates: usize,
    offsets: &[isize; NEIGHBOURS],
    nonzero: &impl Fn(usize, usize) -> bool,
) -> (Vec<[u32; 10]>, Vec<Entry>) {
    let mut starts = Vec::with_capacity(templates);
    let mut entries = Vec::new();
    for t in 0..templates {
        let mut s = [0u32; 10];
        for ab in 0..9 {
            s[ab] = entries.len() as u32;
            for o in 0..NEIGHBOURS {
                let q = 9 * o + ab;
                if nonzero(t, q) {
                    entries.push(Entry {
                        off: offsets[o] as i32,
                        q: q as u32,
                    });
                }
            }
        }
        s[9] = entries.len() as u32;
        starts.push(s);
    }
    (starts, entries)
}

/// The nonzero neighbour blocks of each template (the per-cell path): the
/// start of each template's blocks (and the end).
fn neighbour_blocks(
    templates: usize,
    offsets: &[isize; NEIGHBOURS],
    nonzero: &impl Fn(usize, usize) -> bool,
) -> (Vec<u32>, Vec<Block>) {
    let mut block_starts = Vec::with_capacity(templates + 1);
    let mut blocks = Vec::new();
    for t in 0..templates {
        block_starts.push(blocks.len() as u32);
        for o in 0..NEIGHBOURS {
            if (0..9).any(|ab| nonzero(t, 9 * o + ab)) {
                blocks.push(Block {
                    off: offsets[o] as i32,
                    o: o as u32,
                });
            }
        }
    }
    block_starts.push(blocks.len() as u32);
    (block_starts, blocks)
}
