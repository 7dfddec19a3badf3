//! Multigrid hierarchy, V-cycles, MG-CG and the tick-budgeted solver on
//! small boxes (fast; the liver is in crates/mesh/tests/liver_convergence.rs).

// Component loops (`for a in 0..3`) index several arrays at once.
#![allow(clippy::needless_range_loop)]

use hapticell_core::kernel::{Operator, apply_masked};
use hapticell_core::multigrid::{
    Hierarchy, HierarchyOptions, Smoother, TickMethod, TickOptions, TickSolver, residual_ticks,
};
use hapticell_core::template::{CENTER, NEIGHBOURS};
use hapticell_core::{
    Cnn, CnnParams, Components, Field3, Grid, Material, Method, NodeId, Real, Region, SolveOptions,
};

/// A box of `n` cubes (h = 1 cm), bottom fixed, a roller (x held) on the
/// face x = 0, pressed on a top patch.
fn model<T: Real>(n: [usize; 3]) -> Cnn<T> {
    let h = 0.01;
    let mut cnn = hapticell_testkit::block_on_table::<T>(h, n, Material::liver());
    let side = Region::Box {
        min: [-1.0; 3],
        max: [1e-9, 1.0, 1.0],
    };
    for c in cnn.cells_in(&side) {
        cnn.fix(c, Components::X, [0.0; 3]);
    }
    let top = n[2] as f64 * h;
    let (lx, ly) = (n[0] as f64 * h, n[1] as f64 * h);
    let patch = Region::Box {
        min: [0.3 * lx, 0.3 * ly, top - 1e-9],
        max: [0.7 * lx, 0.7 * ly, top + 1e-9],
    };
    let (forces, _) = cnn.traction_forces(&patch, [0.0, 0.0, -50.0]);
    for (c, f) in forces {
        cnn.add_force(c, f);
    }
    cnn
}

/// Independent trilinear prolongation weights: fine node `f` from coarse
/// node `c` (grid indices).
fn weight(f: [usize; 3], c: [usize; 3]) -> f64 {
    (0..3)
        .map(|a| {
            let d = f[a] as i64 - 2 * c[a] as i64;
            match d {
                0 => 1.0,
                -1 | 1 => 0.5,
                _ => 0.0,
            }
        })
        .product()
}

#[test]
fn galerkin_coarse_operator_is_symmetric_and_exact() {
    let mut cnn = model::<f64>([7, 6, 5]);
    // An extra single-component constraint in the interior.
    let n = cnn.node(3, 3, 2).unwrap();
    cnn.fix(n, Components::Y, [0.0; 3]);
    let h = Hierarchy::build(&mut cnn, &HierarchyOptions::default()).unwrap();
    assert!(h.depth() >= 2, "levels {:?}", h.level_cells());
    let (ccells, ctpl, ctable, cfixed) = h.coarse_level(1);
    let clat = h.coarse_lattice(1).clone();
    // Symmetry: block (C, C+o) is the transpose of block (C+o, C).
    let mut max_asym = 0.0f64;
    let mut max_entry = 0.0f64;
    for &pc in ccells {
        let pc = pc as usize;
        let t = &ctable[ctpl[pc] as usize];
        for o in 0..NEIGHBOURS {
            let q = (pc as isize + clat.offsets[o]) as usize;
            let tq = &ctable[ctpl[q] as usize];
            let back = NEIGHBOURS - 1 - o;
            for a in 0..3 {
                for b in 0..3 {
                    let x = t[9 * o + 3 * a + b];
                    max_entry = max_entry.max(x.abs());
                    if ctpl[q] == 0 {
                        assert_eq!(x, 0.0, "coupling to a non-cell");
                        continue;
                    }
                    max_asym = max_asym.max((x - tq[9 * back + 3 * b + a]).abs());
                }
            }
        }
    }
    eprintln!(
        "coarse level 1: {} cells, asymmetry {max_asym:.2e} of {max_entry:.2e}",
        ccells.len()
    );
    assert!(max_asym <= 1e-12 * max_entry);
    // Galerkin: A_c x_c == P^T A P x_c, with P built here from the weights.
    let lat = cnn.lattice().clone();
    let len = lat.len();
    let mut seed = 12345u64;
    let mut rnd = || {
        seed = seed
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (seed >> 11) as f64 / (1u64 << 53) as f64 - 0.5
    };
    let mut xc = Field3::<f64>::zeros(clat.len());
    for &pc in ccells {
        for a in 0..3 {
            if cfixed[pc as usize] & (1 << a) == 0 {
                xc.c[a][pc as usize] = rnd();
            }
        }
    }
    let mut yc = Field3::<f64>::zeros(clat.len());
    let cop = Operator {
        table: ctable,
        tpl: ctpl,
        offsets: &clat.offsets,
        cells: ccells,
    };
    apply_masked(&cop, cfixed, &xc, &mut yc);
    // Fine: x_f = P x_c on free components.
    let cells: Vec<NodeId> = cnn.cells().collect();
    let mut xf = Field3::<f64>::zeros(len);
    for &n in &cells {
        let f = cnn.ijk(n);
        let fixed = cnn.fixed(n);
        for &pc in ccells {
            let c = clat.grid_ijk(pc as usize);
            let w = weight(f, c);
            if w == 0.0 {
                continue;
            }
            for a in 0..3 {
                if !fixed.has(a) {
                    xf.c[a][n.index()] += w * xc.c[a][pc as usize];
                }
            }
        }
    }
    // A x_f on free rows, from the f64 templates.
    let ts = cnn.templates();
    let mut af = Field3::<f64>::zeros(len);
    for &n in &cells {
        let [i, j, k] = cnn.ijk(n);
        let t = &ts.elastic[ts.node_template[cnn.grid().node_index(i, j, k)] as usize];
        let fixed = cnn.fixed(n);
        for o in 0..NEIGHBOURS {
            let q = (n.index() as isize + lat.offsets[o]) as usize;
            for a in 0..3 {
                if fixed.has(a) {
                    continue;
                }
                for b in 0..3 {
                    af.c[a][n.index()] += t[o][3 * a + b] * xf.c[b][q];
                }
            }
        }
    }
    // R = P^T.
    let mut max_err = 0.0f64;
    let mut max_y = 0.0f64;
    for &pc in ccells {
        let c = clat.grid_ijk(pc as usize);
        for a in 0..3 {
            let mut s = 0.0;
            for &n in &cells {
                s += weight(cnn.ijk(n), c) * af.c[a][n.index()];
            }
            if cfixed[pc as usize] & (1 << a) != 0 {
                assert_eq!(yc.c[a][pc as usize], 0.0);
                continue;
            }
            max_err = max_err.max((s - yc.c[a][pc as usize]).abs());
            max_y = max_y.max(s.abs());
        }
    }
    eprintln!("Galerkin check: max |A_c x - R A P x| = {max_err:.2e} of {max_y:.2e}");
    assert!(max_y > 0.0);
    assert!(max_err <= 1e-11 * max_y);
    // Coarse components whose whole support is fixed are dead (fixed).
    let dead = ccells.iter().filter(|&&p| cfixed[p as usize] == 7).count();
    assert_eq!(dead, 0, "fully dead coarse nodes are not cells");
    let z_dead = ccells
        .iter()
        .filter(|&&p| clat.grid_ijk(p as usize)[2] == 0)
        .all(|&p| {
            cfixed[p as usize] & 4 != 0 || ctable[ctpl[p as usize] as usize][9 * CENTER + 8] > 0.0
        });
    assert!(z_dead);
}

/// The asymptotic residual reduction per V(nu, nu)-cycle (geometric mean
/// over the cycles after the first) on a cube of `n^3` cubes, f64.
fn vcycle_factor(n: usize, smoother: Smoother, nu: usize) -> (f64, Vec<usize>) {
    let mut cnn = model::<f64>([n, n, n]);
    let mut opts = TickOptions::method(TickMethod::VCycle);
    opts.hierarchy.smoother = smoother;
    opts.hierarchy.pre_smooth = nu;
    opts.hierarchy.post_smooth = nu;
    let mut s = TickSolver::new(&mut cnn, opts).unwrap();
    let levels = s.hierarchy().unwrap().level_cells();
    let count = residual_ticks(&mut cnn, &mut s, 1e-30, 8);
    let h = &count.history;
    let k = h.len() - 1;
    ((h[k] / h[1]).powf(1.0 / (k - 1) as f64), levels)
}

#[test]
fn vcycle_factor_does_not_grow_with_the_grid() {
    let jacobi = Smoother::Jacobi {
        omega_factor: 4.0 / 3.0,
    };
    // (smoother, nu, bound on the factor)
    for (smoother, nu, bound) in [
        (Smoother::default(), 1, 0.8),
        (Smoother::default(), 2, 0.6),
        (jacobi, 1, 0.85),
    ] {
        let mut factors = Vec::new();
        for n in [8, 16, 32] {
            let (f, levels) = vcycle_factor(n, smoother, nu);
            eprintln!("{smoother:?} V({nu},{nu}): {n}^3 cubes, levels {levels:?}: factor {f:.3}");
            factors.push(f);
        }
        assert!(factors.iter().all(|&f| f < bound), "{factors:?}");
        // Grid-size independence: 64 times the cells, at most +0.05.
        assert!(factors[2] < factors[0] + 0.05, "{factors:?}");
    }
}

/// The reference: the existing CG solve, f64, tight.
fn reference(cnn: &Cnn<f64>) -> Cnn<f64> {
    let mut c = cnn.clone();
    c.reset();
    let r = c.solve_static(&SolveOptions {
        tolerance: 1e-11,
        max_iterations: 100_000,
        method: Method::Cg,
    });
    assert!(r.converged, "{r:?}");
    c
}

/// Largest displacement difference over the cells relative to the largest
/// displacement.
fn rel_diff(a: &Cnn<f64>, b: &Cnn<f64>) -> f64 {
    let (mut d, mut m) = (0.0f64, 0.0f64);
    for n in a.cells() {
        let (x, y) = (a.displacement(n), b.displacement(n));
        for k in 0..3 {
            d = d.max((x[k] - y[k]).abs());
            m = m.max(x[k].abs());
        }
    }
    d / m
}

#[test]
fn mgcg_reaches_the_cg_solution() {
    let mut cnn = model::<f64>([12, 10, 6]);
    let want = reference(&cnn);
    for method in [TickMethod::MgCg, TickMethod::VCycle] {
        let mut c = cnn.clone();
        let mut s = TickSolver::new(&mut c, TickOptions::method(method)).unwrap();
        let count = residual_ticks(&mut c, &mut s, 1e-10, 200);
        eprintln!(
            "{method:?}: {:?} ticks to 1e-10, {:.2} sweeps/tick",
            count.ticks, count.work_per_tick
        );
        assert!(count.ticks.is_some(), "{:?}", count.history);
        let d = rel_diff(&want, &c);
        eprintln!("  max |u - u_cg| / max |u_cg| = {d:.2e}");
        assert!(d < 1e-7);
    }
    // The hierarchy needs no support at all either (a floating body pressed
    // from two sides is singular; here the supports are all removed but
    // one node, which leaves rotations free: CG still finds a solution).
    cnn.clear_constraints();
    let n = cnn.node(0, 0, 0).unwrap();
    cnn.fix(n, Components::ALL, [0.0; 3]);
    assert!(Hierarchy::build(&mut cnn, &HierarchyOptions::default()).is_ok());
}

#[test]
fn constraints_are_respected_and_contacts_are_handled_on_the_fine_level() {
    let mut cnn = model::<f64>([10, 8, 6]);
    // A prescribed, non-zero value on part of the bottom (a tilted bed).
    let corner = cnn.node(0, 0, 0).unwrap();
    cnn.fix(corner, Components::ALL, [0.0, 0.0, 1e-4]);
    let mut s = TickSolver::new(&mut cnn, TickOptions::method(TickMethod::MgCg)).unwrap();
    let count = residual_ticks(&mut cnn, &mut s, 1e-9, 200);
    assert!(count.ticks.is_some());
    assert_eq!(cnn.displacement(corner), [0.0, 0.0, 1e-4]);
    let want = reference(&cnn);
    assert!(rel_diff(&want, &cnn) < 1e-6);
    for n in cnn.cells() {
        let f = cnn.fixed(n);
        let u = cnn.displacement(n);
        for a in 0..3 {
            if f.has(a) && n != corner {
                assert_eq!(u[a], 0.0, "fixed component moved at {:?}", cnn.ijk(n));
            }
        }
    }
    // A contact after the hierarchy was built: the tool holds a top node
    // 1 mm down. The hierarchy keeps the supports' coarse operators; the
    // new constraint lives on the fine level only.
    let tool = cnn.node(5, 4, 6).unwrap();
    cnn.fix(tool, Components::ALL, [0.0, 0.0, -1e-3]);
    let count = residual_ticks(&mut cnn, &mut s, 1e-9, 200);
    eprintln!("after a new contact: {:?} ticks to 1e-9", count.ticks);
    assert!(count.ticks.is_some());
    assert_eq!(cnn.displacement(tool), [0.0, 0.0, -1e-3]);
    let want = reference(&cnn);
    assert!(rel_diff(&want, &cnn) < 1e-6);
    // Released again.
    cnn.release(tool);
    let count = residual_ticks(&mut cnn, &mut s, 1e-9, 200);
    assert!(count.ticks.is_some());
    assert!(rel_diff(&reference(&cnn), &cnn) < 1e-6);
}

#[test]
fn f32_methods_compared_on_a_box() {
    // The same model and step load for every method; f32 as in the loop.
    let mut ticks = Vec::new();
    for (method, steps) in [
        (TickMethod::Jacobi, 4),
        (TickMethod::Chebyshev, 4),
        (TickMethod::VCycle, 1),
        (TickMethod::MgCg, 1),
    ] {
        let mut cnn = model::<f32>([16, 16, 8]);
        let mut s =
            TickSolver::new(&mut cnn, TickOptions::method(method).with_steps(steps)).unwrap();
        let count = residual_ticks(&mut cnn, &mut s, 1e-3, 2000);
        eprintln!(
            "{method:?} x{steps}: {:?} ticks, {:.2} sweeps/tick",
            count.ticks, count.work_per_tick
        );
        let t = count.ticks.expect("converges");
        // Warm start: the next tick of an unchanged load stays converged.
        s.tick(&mut cnn);
        assert!(s.relative_residual(&mut cnn) < 1e-3);
        ticks.push(t);
    }
    // MG-CG with the recursive residual carried between ticks (one
    // application less per tick) on the same step load.
    let mut cnn = model::<f32>([16, 16, 8]);
    let opts = TickOptions {
        recompute_residual: false,
        ..TickOptions::method(TickMethod::MgCg)
    };
    let mut s = TickSolver::new(&mut cnn, opts).unwrap();
    let lean = residual_ticks(&mut cnn, &mut s, 1e-3, 100);
    eprintln!(
        "MgCg, recursive residual: {:?} ticks, {:.2} sweeps/tick",
        lean.ticks, lean.work_per_tick
    );
    assert!(lean.ticks.unwrap() <= ticks[3] + 1);
    assert!(lean.work_per_tick < 4.0);
    // Chebyshev beats Jacobi, multigrid beats both, MG-CG beats V-cycles.
    assert!(ticks[1] * 4 < ticks[0], "{ticks:?}");
    assert!(ticks[2] < ticks[1], "{ticks:?}");
    assert!(ticks[3] <= ticks[2], "{ticks:?}");
    assert!(ticks[3] <= 15, "{ticks:?}");
}

#[test]
fn bad_options_are_refused() {
    let mut cnn = model::<f32>([4, 4, 4]);
    let bad = TickOptions::method(TickMethod::MgCg).with_steps(0);
    assert!(TickSolver::new(&mut cnn, bad).is_err());
    let o = HierarchyOptions {
        max_levels: 0,
        ..HierarchyOptions::default()
    };
    assert!(Hierarchy::build(&mut cnn, &o).is_err());
    let grid = Grid::new_box([0.0; 3], 0.01, [4, 4, 4], Material::liver()).unwrap();
    let params = CnnParams {
        templates: hapticell_core::TemplateKind::Fd,
        ..CnnParams::default()
    };
    let mut fd = Cnn::<f32>::new(grid, params).unwrap();
    let e = TickSolver::new(&mut fd, TickOptions::method(TickMethod::MgCg)).unwrap_err();
    assert!(e.to_string().contains("symmetric"), "{e}");
}

/// `Method::MgCg` as the relaxation of dynamic steps: the same states as
/// the cell-update CG to the tolerance, in fewer iterations on a grid where
/// the smooth modes dominate, and the same when the time step changes
/// (a hierarchy built for a shorter step covers the longer ones).
#[test]
fn mgcg_dynamic_steps_match_cg_in_fewer_iterations() {
    let solve = |method| SolveOptions {
        tolerance: 1e-9,
        max_iterations: 5000,
        method,
    };
    let mut cg = model::<f64>([24, 24, 12]);
    let mut mg = cg.clone();
    mg.prepare_mgcg(0.01, 0.02);
    let (mut it_cg, mut it_mg) = (0, 0);
    for dt in [0.01, 0.01, 0.01, 0.02, 0.02, 0.015] {
        if dt != 0.01 {
            cg.restart_history();
            mg.restart_history();
        }
        let a = cg.step(dt, &solve(Method::Cg));
        let b = mg.step(dt, &solve(Method::MgCg));
        assert!(a.converged && b.converged, "{a:?} {b:?}");
        it_cg += a.iterations;
        it_mg += b.iterations;
        let scale = cg.max_displacement_m();
        assert!(scale > 1e-6, "the load deforms the box");
        let worst = cg
            .cells()
            .map(|n| {
                let (u, w) = (cg.displacement(n), mg.displacement(n));
                (0..3).map(|a| (u[a] - w[a]).abs()).fold(0.0, f64::max)
            })
            .fold(0.0, f64::max);
        assert!(
            worst <= 1e-6 * scale,
            "dt {dt}: differs by {worst} of {scale}"
        );
    }
    assert!(
        3 * it_mg < it_cg,
        "MG-CG {it_mg} iterations, cell-update CG {it_cg}"
    );
}

/// A network prepared for steps of 5 to 80 ms (the two loops' range: the
/// shortest period to twice the longest)
/// takes BDF2 steps and backward Euler restarts anywhere in it without
/// building a hierarchy or estimating a smoother bound in a step: on a
/// large organ either takes longer than the physics thread's stall timeout.
#[test]
fn prepared_range_builds_nothing_in_a_step() {
    let mut mg = model::<f64>([12, 12, 6]);
    mg.prepare_mgcg(0.005, 0.08);
    let prepared = mg.mgcg_preparations();
    // A cv range of 24 (1.5 / 5 ms down to 1 / 80 ms): three hierarchies.
    assert!(prepared >= 3, "{prepared} preparations");
    let opts = SolveOptions {
        tolerance: 1e-6,
        max_iterations: 200,
        method: Method::MgCg,
    };
    for (dt, restart) in [
        (0.005, false),
        (0.008, false),
        (0.013, false),
        (0.02, false),
        (0.04, false),
        (0.08, false),
        (0.08, true),
        (0.06, true),
        (0.03, false),
        (0.005, true),
        (0.01, false),
    ] {
        if restart {
            mg.restart_history();
        }
        let r = mg.step(dt, &opts);
        assert!(r.converged, "dt {dt}: {r:?}");
    }
    assert_eq!(mg.mgcg_preparations(), prepared, "built in a step");
}

/// Where no hierarchy can be built (`fd` templates are not symmetric),
/// `Method::MgCg` relaxes as `Method::Cg` does (BiCGStab there).
#[test]
fn mgcg_falls_back_to_the_cell_update_where_multigrid_cannot_go() {
    use hapticell_core::template::TemplateKind;
    let grid = Grid::new_box([0.0; 3], 0.01, [8, 8, 4], Material::liver()).unwrap();
    let params = CnnParams {
        templates: TemplateKind::Fd,
        ..CnnParams::default()
    };
    let mut a = Cnn::<f64>::new(grid, params).unwrap();
    for c in a.cells_in(&Region::Box {
        min: [-1.0; 3],
        max: [1.0, 1.0, 1e-9],
    }) {
        a.fix(c, Components::ALL, [0.0; 3]);
    }
    let top = a.nearest_cell([0.04, 0.04, 0.04]).unwrap();
    a.set_force(top, [0.0, 0.0, -0.01]);
    let mut b = a.clone();
    let opts = |method| SolveOptions {
        tolerance: 1e-8,
        max_iterations: 10_000,
        method,
    };
    let ra = a.step(0.01, &opts(Method::Cg));
    let rb = b.step(0.01, &opts(Method::MgCg));
    assert!(ra.converged && rb.converged);
    assert_eq!(ra.iterations, rb.iterations);
    assert_eq!(a.displacement(top), b.displacement(top));
}

/// A step that starts within its tolerance keeps its state by default;
/// with a least iteration count it goes on towards the solution.
#[test]
fn a_least_iteration_count_takes_a_step_on_past_its_tolerance() {
    let loose = SolveOptions {
        tolerance: 1e-2,
        max_iterations: 4,
        method: Method::MgCg,
    };
    let mut a = model::<f64>([12, 12, 6]);
    a.prepare_mgcg(0.01, 0.01);
    // Near the static solution: the next step starts within 1e-2.
    for _ in 0..30 {
        a.step(0.01, &loose);
    }
    let mut b = a.clone();
    b.set_min_mgcg_iterations(1);
    let ra = a.step(0.01, &loose);
    let rb = b.step(0.01, &loose);
    assert_eq!(ra.iterations, 0, "{ra:?}");
    assert_eq!(rb.iterations, 1, "{rb:?}");
    assert!(
        rb.relative_residual < 0.5 * ra.relative_residual,
        "one more iteration: {rb:?} against {ra:?}"
    );
}
