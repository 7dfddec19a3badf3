//! The fast f32 kernels against the reference kernels (the oracle), at every
//! SIMD level this CPU supports (the baseline always), on random templates,
//! masks and states: model boundaries, partly fixed cells, mixed materials,
//! tiny grids, runs of every length modulo the vector width, one template
//! per node (multigrid's coarse levels: runs of length 1).

use hapticell_core::exec::{Executor, Serial};
use hapticell_core::field::Field3;
use hapticell_core::kernel::fast::{Level, Plan};
use hapticell_core::kernel::{self, Operator, Sweep, TEMPLATE_LEN};
use hapticell_core::{Cnn, CnnParams, Components, Grid, Material, Region};
use proptest::prelude::*;

/// A small deterministic generator (xorshift).
struct Rng(u64);
impl Rng {
    fn next(&mut self) -> u64 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        self.0
    }
    /// Uniform in [-1, 1).
    fn f(&mut self) -> f32 {
        ((self.next() >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0) as f32
    }
    fn below(&mut self, n: u64) -> u64 {
        self.next() % n
    }
}

/// Two threads sharing tasks through a scoped spawn per batch: a second
/// executor, to check that the chunked results do not depend on it.
struct Scoped;
impl Executor for Scoped {
    fn for_each(&self, tasks: usize, f: &(dyn Fn(usize) + Sync)) {
        std::thread::scope(|s| {
            s.spawn(|| (0..tasks).filter(|i| i % 2 == 1).for_each(f));
            (0..tasks).filter(|i| i % 2 == 0).for_each(f);
        });
    }
    fn workers(&self) -> usize {
        2
    }
}

/// A random operator problem on a padded lattice of `dims` nodes: cells in
/// runs of random lengths (with gaps), random template ids from `templates`
/// random tables with structural zeros, random masks.
struct Problem {
    dims: [usize; 3],
    offsets: [isize; 27],
    cells: Vec<u32>,
    tpl: Vec<u32>,
    table: Vec<[f32; TEMPLATE_LEN]>,
    block_inv: Vec<[f32; 9]>,
    diag_inv: Vec<[f32; 3]>,
    fixed: Vec<u8>,
    x: Field3<f32>,
    b: Field3<f32>,
}

impl Problem {
    fn new(seed: u64, dims: [usize; 3], templates: usize, cell_prob: u64, fix_prob: u64) -> Self {
        let mut g = Rng(seed | 1);
        let n = dims[0] * dims[1] * dims[2];
        let mut offsets = [0isize; 27];
        for (o, off) in offsets.iter_mut().enumerate() {
            let d = [
                (o % 3) as isize - 1,
                ((o / 3) % 3) as isize - 1,
                (o / 9) as isize - 1,
            ];
            *off = d[0] + dims[0] as isize * (d[1] + dims[1] as isize * d[2]);
        }
        let mut tpl = vec![0u32; n];
        let mut cells = Vec::new();
        let mut cur = 1 + g.below(templates as u64) as u32;
        for k in 1..dims[2] - 1 {
            for j in 1..dims[1] - 1 {
                for i in 1..dims[0] - 1 {
                    // Switch template now and then: runs of random length.
                    if g.below(9) == 0 {
                        cur = 1 + g.below(templates as u64) as u32;
                    }
                    if g.below(100) < cell_prob {
                        let p = i + dims[0] * (j + dims[1] * k);
                        tpl[p] = cur;
                        cells.push(p as u32);
                    }
                }
            }
        }
        let mut table = vec![[0.0f32; TEMPLATE_LEN]; templates + 1];
        for t in table.iter_mut().skip(1) {
            for o in 0..27 {
                // Whole zero blocks, zero off-diagonals, and full blocks.
                let kind = g.below(4);
                for q in 0..9 {
                    let diag = q % 4 == 0;
                    t[9 * o + q] = match kind {
                        0 => 0.0,
                        1 if !diag => 0.0,
                        _ => g.f(),
                    };
                }
            }
        }
        let block_inv = (0..=templates)
            .map(|_| std::array::from_fn(|_| g.f()))
            .collect();
        let diag_inv = (0..=templates)
            .map(|_| std::array::from_fn(|_| g.f()))
            .collect();
        let mut fixed = vec![0u8; n];
        for &p in &cells {
            if g.below(100) < fix_prob {
                fixed[p as usize] = 1 + g.below(7) as u8;
            }
        }
        let mut x = Field3::zeros(n);
        let mut b = Field3::zeros(n);
        for &p in &cells {
            for a in 0..3 {
                x.c[a][p as usize] = g.f();
                b.c[a][p as usize] = g.f();
            }
        }
        Self {
            dims,
            offsets,
            cells,
            tpl,
            table,
            block_inv,
            diag_inv,
            fixed,
            x,
            b,
        }
    }

    fn op(&self) -> Operator<'_, f32> {
        Operator {
            table: &self.table,
            tpl: &self.tpl,
            offsets: &self.offsets,
            cells: &self.cells,
        }
    }

    fn len(&self) -> usize {
        self.dims.iter().product()
    }

    fn sweep(&self, scale: f32) -> Sweep<'_, f32> {
        Sweep {
            op: self.op(),
            block_inv: &self.block_inv,
            diag_inv: &self.diag_inv,
            fixed: &self.fixed,
            bias: &self.b,
            omega: 0.7,
            scale,
        }
    }
}

/// Largest |a - b| over the cells, relative to the largest |b| (or 1).
fn field_err(cells: &[u32], a: &Field3<f32>, b: &Field3<f32>) -> f64 {
    let (mut e, mut m) = (0.0f64, 1e-30f64);
    for &p in cells {
        for c in 0..3 {
            let (x, y) = (a.c[c][p as usize] as f64, b.c[c][p as usize] as f64);
            e = e.max((x - y).abs());
            m = m.max(y.abs());
        }
    }
    e / m.max(1.0)
}

/// Every fast kernel against the reference on `pb`, at every supported
/// level, on the serial and the two-thread executor.
fn check_all(pb: &Problem, tol: f64) {
    let op = pb.op();
    let mut plan = Plan::for_operator(&op, &[]);
    let n = pb.len();
    for level in Level::supported() {
        assert!(plan.set_level(level));
        for exec in [&Serial as &dyn Executor, &Scoped] {
            let ctx = format!("level {} on {} worker(s)", level.name(), exec.workers());
            // apply_masked / apply_dot
            let mut r_out = Field3::zeros(n);
            kernel::apply_masked(&op, &pb.fixed, &pb.x, &mut r_out);
            let r_dot = kernel::dot(&pb.cells, &pb.x, &r_out);
            let mut f_out = Field3::zeros(n);
            let f_dot = plan.apply_dot(&op, &pb.fixed, &pb.x, &mut f_out, exec);
            assert!(field_err(&pb.cells, &f_out, &r_out) < tol, "apply, {ctx}");
            assert!(
                (f_dot - r_dot).abs() <= tol * (1.0 + r_dot.abs()) * 100.0,
                "apply dot {f_dot} vs {r_dot}, {ctx}"
            );
            // Non-cell nodes untouched.
            assert_eq!(f_out, {
                let mut z = f_out.clone();
                for &p in &pb.cells {
                    for a in 0..3 {
                        z.c[a][p as usize] = f_out.c[a][p as usize];
                    }
                }
                z
            });
            // residual
            let mut r_r = Field3::zeros(n);
            let r_rr = kernel::residual(&op, &pb.fixed, &pb.b, &pb.x, &mut r_r);
            let mut f_r = Field3::zeros(n);
            let f_rr = plan.residual(&op, &pb.fixed, &pb.b, &pb.x, &mut f_r, exec);
            assert!(field_err(&pb.cells, &f_r, &r_r) < tol, "residual, {ctx}");
            assert!(
                (f_rr - r_rr).abs() <= tol * 100.0 * (1.0 + r_rr),
                "rr {f_rr} vs {r_rr}, {ctx}"
            );
            // residual + precondition + copy + r . z in one pass
            let mut r_zr = Field3::zeros(n);
            kernel::precondition(
                &pb.cells,
                &pb.tpl,
                &pb.block_inv,
                &pb.diag_inv,
                &pb.fixed,
                &r_r,
                &mut r_zr,
            );
            let r_rz = kernel::dot(&pb.cells, &r_r, &r_zr);
            let (mut f_r2, mut f_z2, mut f_p2) =
                (Field3::zeros(n), Field3::zeros(n), Field3::zeros(n));
            let (f_rr2, f_rz2) = plan.residual_precondition(
                &op,
                &pb.fixed,
                &pb.block_inv,
                &pb.diag_inv,
                &pb.b,
                &pb.x,
                &mut f_r2,
                &mut f_z2,
                &mut f_p2,
                exec,
            );
            assert!(
                field_err(&pb.cells, &f_r2, &r_r) < tol,
                "fused residual, {ctx}"
            );
            assert!(field_err(&pb.cells, &f_z2, &r_zr) < tol, "fused z, {ctx}");
            assert_eq!(f_p2, f_z2, "fused p = z, {ctx}");
            assert!(
                (f_rr2 - r_rr).abs() <= tol * 100.0 * (1.0 + r_rr)
                    && (f_rz2 - r_rz).abs() <= tol * 100.0 * (1.0 + r_rz.abs()),
                "fused sums {f_rr2} {f_rz2} vs {r_rr} {r_rz}, {ctx}"
            );
            // sweep, with a saturation that bites on some cells
            for scale in [1e6f32, 0.8] {
                let s = pb.sweep(scale);
                let mut r_o = Field3::zeros(n);
                let r_rr = kernel::sweep_range(&s, &pb.x, r_o.slice_mut());
                let mut f_o = Field3::zeros(n);
                let f_rr = plan.sweep(&s, &pb.x, &mut f_o, exec);
                assert!(
                    field_err(&pb.cells, &f_o, &r_o) < tol,
                    "sweep scale {scale}, {ctx}"
                );
                assert!(
                    (f_rr - r_rr).abs() <= tol * 100.0 * (1.0 + r_rr),
                    "sweep rr, {ctx}"
                );
            }
            // precondition, dot, cg_update, xpby
            let mut r_z = Field3::zeros(n);
            kernel::precondition(
                &pb.cells,
                &pb.tpl,
                &pb.block_inv,
                &pb.diag_inv,
                &pb.fixed,
                &pb.b,
                &mut r_z,
            );
            let mut f_z = Field3::zeros(n);
            plan.precondition(
                &pb.tpl,
                &pb.block_inv,
                &pb.diag_inv,
                &pb.fixed,
                &pb.b,
                &mut f_z,
                exec,
            );
            assert_eq!(f_z, r_z, "precondition, {ctx}");
            let (rd, fd) = (
                kernel::dot(&pb.cells, &pb.x, &pb.b),
                plan.dot(&pb.x, &pb.b, exec),
            );
            assert!((rd - fd).abs() <= 1e-9 * (1.0 + rd.abs()), "dot, {ctx}");
            let alpha = 0.3f32;
            let (mut ru, mut rr_, mut rz_) = (pb.x.clone(), pb.b.clone(), Field3::zeros(n));
            kernel::axpy(&pb.cells, alpha, &pb.x, &mut ru);
            kernel::axpy(&pb.cells, -alpha, &r_out, &mut rr_);
            let r_rr = kernel::dot(&pb.cells, &rr_, &rr_);
            kernel::precondition(
                &pb.cells,
                &pb.tpl,
                &pb.block_inv,
                &pb.diag_inv,
                &pb.fixed,
                &rr_,
                &mut rz_,
            );
            let r_rz = kernel::dot(&pb.cells, &rr_, &rz_);
            let (mut fu, mut fr, mut fz) = (pb.x.clone(), pb.b.clone(), Field3::zeros(n));
            let (f_rr, f_rz) = plan.cg_update(
                &pb.tpl,
                &pb.block_inv,
                &pb.diag_inv,
                &pb.fixed,
                alpha,
                &pb.x,
                &r_out,
                &mut fu,
                &mut fr,
                &mut fz,
                exec,
            );
            assert_eq!(
                (fu.clone(), fr.clone(), fz.clone()),
                (ru, rr_, rz_),
                "cg_update fields, {ctx}"
            );
            assert!(
                (f_rr - r_rr).abs() <= 1e-9 * (1.0 + r_rr)
                    && (f_rz - r_rz).abs() <= 1e-9 * (1.0 + r_rz.abs()),
                "cg_update sums, {ctx}"
            );
            let mut rp = pb.b.clone();
            kernel::xpby(&pb.cells, &pb.x, 0.6, &mut rp);
            let mut fp = pb.b.clone();
            plan.xpby(&pb.x, 0.6, &mut fp, exec);
            assert_eq!(fp, rp, "xpby, {ctx}");
        }
    }
}

#[test]
fn random_operators_every_level() {
    // Dense cells (long runs), sparse cells (short runs), few and many
    // templates, no / some / many constraints, tiny and odd grids.
    let cases: &[([usize; 3], usize, u64, u64)] = &[
        ([40, 7, 6], 2, 100, 0),
        ([40, 7, 6], 2, 100, 10),
        ([37, 6, 5], 5, 95, 30),
        ([21, 5, 5], 30, 70, 5),
        ([3, 3, 3], 1, 100, 0),
        ([4, 3, 3], 1, 100, 100),
        ([19, 4, 4], 1, 100, 0),
        ([70, 4, 4], 3, 100, 2),
    ];
    for (i, &(dims, t, cp, fp)) in cases.iter().enumerate() {
        let pb = Problem::new(0x1234_5678 + i as u64, dims, t, cp, fp);
        check_all(&pb, 1e-5);
    }
}

#[test]
fn runs_of_every_length_mod_the_vector_width() {
    // One row of each length 1..=70 (every residue mod 4, 8, 16, and more
    // than a group of 4 vectors), one template, a few fixed cells.
    for len in 1..=70usize {
        let dims = [len + 2, 3, 3];
        let pb = Problem::new(
            len as u64 * 7919,
            dims,
            1,
            100,
            if len % 3 == 0 { 20 } else { 0 },
        );
        assert_eq!(pb.cells.len(), len);
        check_all(&pb, 1e-5);
    }
}

#[test]
fn one_template_per_node_runs_of_length_one() {
    // Coarse multigrid levels: every node its own template.
    let dims = [12, 6, 5];
    let n: usize = dims.iter().product();
    let mut pb = Problem::new(99, dims, 1, 100, 10);
    let cells = pb.cells.clone();
    let mut table = vec![[0.0f32; TEMPLATE_LEN]; cells.len() + 1];
    let mut g = Rng(4242);
    for (i, &p) in cells.iter().enumerate() {
        pb.tpl[p as usize] = i as u32 + 1;
        for v in table[i + 1].iter_mut() {
            *v = g.f();
        }
    }
    pb.table = table;
    pb.block_inv = (0..=cells.len())
        .map(|_| std::array::from_fn(|_| g.f()))
        .collect();
    pb.diag_inv = (0..=cells.len())
        .map(|_| std::array::from_fn(|_| g.f()))
        .collect();
    let plan = Plan::for_operator(&pb.op(), &[]);
    assert_eq!(plan.runs(), cells.len());
    assert_eq!(plan.cells(), cells.len());
    assert!(n > cells.len());
    check_all(&pb, 1e-5);
}

#[test]
fn chunks_are_fixed_and_disjoint() {
    let pb = Problem::new(5, [60, 30, 20], 3, 90, 5);
    let plan = Plan::for_operator(&pb.op(), &[]);
    assert!(plan.chunks() > 1, "{} chunks", plan.chunks());
    let mut all = Vec::new();
    let mut prev_end = 0;
    for i in 0..plan.chunks() {
        let r = plan.chunk_nodes(i);
        assert!(r.start >= prev_end);
        prev_end = r.end;
        all.extend(plan.chunk_cells(i).map(|p| p as u32));
    }
    assert_eq!(all, pb.cells);
    // Bit-identical reductions on one or two workers.
    let s = pb.sweep(1e6);
    let (mut o1, mut o2) = (Field3::zeros(pb.len()), Field3::zeros(pb.len()));
    let a = plan.sweep(&s, &pb.x, &mut o1, &Serial);
    let b = plan.sweep(&s, &pb.x, &mut o2, &Scoped);
    assert_eq!(a.to_bits(), b.to_bits());
    assert_eq!(o1, o2);
}

/// A liver-and-tumour box: surfaces, two materials, a fixed bottom and a
/// partly fixed (roller) side, a contact patch.
fn model() -> Cnn<f32> {
    let (n, h) = ([21usize, 9, 7], 0.005);
    let mut cnn = hapticell_testkit::block_on_table::<f32>(h, n, Material::liver());
    for c in cnn.cells_in(&Region::Box {
        min: [-1.0; 3],
        max: [1e-9, 1.0, 1.0],
    }) {
        cnn.fix(c, Components::X, [0.0; 3]);
    }
    let top = n[2] as f64 * h;
    let patch = Region::Box {
        min: [0.04, 0.01, top - 1e-9],
        max: [0.07, 0.03, top + 1e-9],
    };
    for c in cnn.cells_in(&patch) {
        cnn.fix(c, Components::Z.with(Components::Y), [0.0, 0.0, -0.001]);
    }
    let (forces, _) = cnn.traction_forces(
        &Region::Box {
            min: [-1.0; 3],
            max: [1.0; 3],
        },
        [10.0, -20.0, -100.0],
    );
    for (c, f) in forces {
        cnn.add_force(c, f);
    }
    cnn
}

#[test]
fn cnn_fast_sweep_matches_reference_every_level() {
    let mut cnn = model();
    let len = cnn.lattice().len();
    let mut u = Field3::<f32>::zeros(len);
    let mut g = Rng(77);
    for n in cnn.cells().collect::<Vec<_>>() {
        for a in 0..3 {
            u.c[a][n.index()] = g.f() * 1e-3;
        }
    }
    for level in Level::supported() {
        cnn.plan_mut().set_level(level);
        let fs = cnn.fast_sweep();
        let mut r = Field3::zeros(len);
        let rr_ref = kernel::sweep_range(&fs.sweep, &u, r.slice_mut());
        let mut f = Field3::zeros(len);
        let rr = fs.run(&u, &mut f, &Scoped);
        assert!(
            (rr - rr_ref).abs() <= 1e-4 * rr_ref,
            "{} {rr} {rr_ref}",
            level.name()
        );
        assert!(
            field_err(fs.sweep.op.cells, &f, &r) < 1e-6,
            "{}",
            level.name()
        );
    }
}

#[test]
fn hex_interior_template_skips_structural_zeros() {
    let grid = Grid::new_box([0.0; 3], 0.01, [6, 6, 6], Material::liver()).unwrap();
    let cnn = Cnn::<f32>::new(grid, CnnParams::default()).unwrap();
    let t = cnn.templates().node_template[cnn.grid().node_index(3, 3, 3)] as usize;
    let nz = cnn.plan().nonzeros(t);
    assert!(nz < 243, "interior template visits {nz} coefficients");
    assert!(nz >= 153, "interior template visits {nz} coefficients");
}

#[test]
fn multiply_adds_and_operator_passes_are_counted() {
    let pb = Problem::new(0x5eed_0042, [19, 9, 7], 4, 80, 20);
    let op = pb.op();
    let plan = Plan::for_operator(&op, &[]);
    // The multiply-adds of a pass: each cell's nonzero coefficients.
    let want: u64 = pb
        .cells
        .iter()
        .map(|&p| {
            let t = &pb.table[pb.tpl[p as usize] as usize];
            t.iter().filter(|&&c| c != 0.0).count() as u64
        })
        .sum();
    assert!(want > 0);
    assert_eq!(plan.multiply_adds(), want);
    // One pass per whole-field operator call, whatever the executor; the
    // element-wise calls count none.
    let len = pb.len();
    let (mut out, mut r, mut z, mut p) = (
        Field3::<f32>::zeros(len),
        Field3::<f32>::zeros(len),
        Field3::<f32>::zeros(len),
        Field3::<f32>::zeros(len),
    );
    assert_eq!(plan.operator_passes(), 0);
    let execs: [&dyn Executor; 2] = [&Serial, &Scoped];
    for (k, exec) in execs.into_iter().enumerate() {
        let base = 4 * k as u64;
        plan.apply_masked(&op, &pb.fixed, &pb.x, &mut out, exec);
        assert_eq!(plan.operator_passes(), base + 1);
        plan.residual(&op, &pb.fixed, &pb.b, &pb.x, &mut r, exec);
        plan.residual_precondition(
            &op,
            &pb.fixed,
            &pb.block_inv,
            &pb.diag_inv,
            &pb.b,
            &pb.x,
            &mut r,
            &mut z,
            &mut p,
            exec,
        );
        plan.sweep(&pb.sweep(1.0), &pb.x, &mut out, exec);
        plan.dot(&pb.x, &pb.b, exec);
        plan.axpy(0.5, &pb.x, &mut out, exec);
        assert_eq!(plan.operator_passes(), base + 4);
    }
    // A clone carries the count on and counts on its own.
    let copy = plan.clone();
    copy.apply_masked(&op, &pb.fixed, &pb.x, &mut out, &Serial);
    assert_eq!((plan.operator_passes(), copy.operator_passes()), (8, 9));
}

#[test]
fn solves_agree_with_the_reference_path() {
    use hapticell_core::{Method, SolveOptions};
    for method in [Method::Cg, Method::Jacobi] {
        let tol = if method == Method::Cg { 1e-5 } else { 1e-4 };
        let opts = SolveOptions {
            tolerance: tol,
            max_iterations: 20000,
            method,
        };
        let mut a = model();
        let mut b = a.clone();
        b.set_fast(false);
        let ra = a.solve_static(&opts);
        let rb = b.solve_static(&opts);
        assert!(ra.converged && rb.converged, "{method:?} {ra:?} {rb:?}");
        let mut err = 0.0f64;
        let mut big = 0.0f64;
        for n in a.cells().collect::<Vec<_>>() {
            let (x, y) = (a.displacement(n), b.displacement(n));
            for c in 0..3 {
                err = err.max((x[c] - y[c]).abs());
                big = big.max(y[c].abs());
            }
        }
        assert!(err <= 1e-3 * big, "{method:?}: {err} of {big}");
        // Dynamic steps too.
        let (mut a2, mut b2) = (a.clone(), b.clone());
        a2.reset();
        b2.reset();
        let opts = SolveOptions {
            tolerance: 1e-6,
            max_iterations: 200,
            method,
        };
        for _ in 0..5 {
            a2.step(1e-3, &opts);
            b2.step(1e-3, &opts);
        }
        let n = a2.nearest_cell([0.05, 0.02, 0.035]).unwrap();
        let (x, y) = (a2.displacement(n), b2.displacement(n));
        for c in 0..3 {
            assert!(
                (x[c] - y[c]).abs() <= 1e-3 * y.iter().fold(1e-12f64, |m, v| m.max(v.abs())),
                "{method:?} step {x:?} {y:?}"
            );
        }
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 24, failure_persistence: None, ..ProptestConfig::default() })]
    #[test]
    fn prop_fast_equals_reference(seed in 1u64.., nx in 3usize..40, ny in 3usize..6, nz in 3usize..5,
                                  templates in 1usize..6, cell_prob in 40u64..=100, fix_prob in 0u64..50) {
        let pb = Problem::new(seed, [nx, ny, nz], templates, cell_prob, fix_prob);
        check_all(&pb, 1e-5);
    }
}

/// An executor that runs task 0 twice (a faulty implementation).
struct Twice;
impl Executor for Twice {
    fn for_each(&self, tasks: usize, f: &(dyn Fn(usize) + Sync)) {
        for i in 0..tasks {
            f(i);
        }
        f(0);
    }
}

#[test]
fn a_faulty_executor_panics_instead_of_aliasing_outputs() {
    let pb = Problem::new(3, [20, 5, 5], 2, 100, 0);
    let plan = Plan::for_operator(&pb.op(), &[]);
    let mut out = Field3::zeros(pb.len());
    let r = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
        plan.apply_masked(&pb.op(), &pb.fixed, &pb.x, &mut out, &Twice)
    }));
    assert!(r.is_err());
}

#[test]
fn bicgstab_on_fd_templates_agrees_with_the_reference_path() {
    use hapticell_core::{SolveOptions, TemplateKind};
    let grid = Grid::new_box([0.0; 3], 0.005, [14, 8, 6], Material::liver()).unwrap();
    let params = CnnParams {
        templates: TemplateKind::Fd,
        ..CnnParams::default()
    };
    let mut a = Cnn::<f32>::new(grid, params).unwrap();
    for c in a.cells_in(&Region::Box {
        min: [-1.0; 3],
        max: [1.0, 1.0, 1e-9],
    }) {
        a.fix(c, Components::ALL, [0.0; 3]);
    }
    let top = a.nearest_cell([0.035, 0.02, 0.03]).unwrap();
    a.set_force(top, [0.0, 0.0, -1.0]);
    let mut b = a.clone();
    b.set_fast(false);
    let opts = SolveOptions {
        tolerance: 1e-5,
        max_iterations: 2000,
        ..SolveOptions::default()
    };
    let (ra, rb) = (a.solve_static(&opts), b.solve_static(&opts));
    assert!(ra.converged && rb.converged, "{ra:?} {rb:?}");
    let (x, y) = (a.displacement(top), b.displacement(top));
    assert!(y[2] < 0.0);
    for c in 0..3 {
        assert!((x[c] - y[c]).abs() <= 1e-3 * y[2].abs(), "{x:?} vs {y:?}");
    }
}
