//! The contiguous element-wise loops and row transfers of the multigrid
//! levels against the per-index reference formulas, on a ball (rows with
//! gaps, runs of many templates) with partly fixed cells, on every level of
//! its hierarchy.

// Component loops (`for a in 0..3`) index several arrays at once.
#![allow(clippy::needless_range_loop)]

use super::elementwise::{self, Layout};
use super::transfer::{prolong_add, prolong_add_rows, restrict, restrict_rows};
use super::view::fine_view;
use super::{Hierarchy, HierarchyOptions};
use crate::field::Field3;
use crate::kernel::{self, Mask};
use crate::lattice::Lattice;
use crate::{Cnn, CnnParams, Components, Grid, Material, Region};

/// A ball of active cubes in a box of `cubes`, bottom fixed, a band of
/// cells with x held.
fn ball(cubes: [usize; 3]) -> Cnn<f64> {
    let h = 0.01;
    let c = cubes.map(|n| 0.5 * n as f64);
    let r = 0.5 * *cubes.iter().min().unwrap() as f64 + 0.5;
    let mut active = Vec::new();
    for k in 0..cubes[2] {
        for j in 0..cubes[1] {
            for i in 0..cubes[0] {
                let p = [i as f64 + 0.5, j as f64 + 0.5, k as f64 + 0.5];
                let d2: f64 = (0..3).map(|a| (p[a] - c[a]).powi(2)).sum();
                active.push(d2 <= r * r);
            }
        }
    }
    let n = active.len();
    let grid = Grid::from_parts(
        [0.0; 3],
        h,
        cubes,
        active,
        vec![0; n],
        vec![Material::liver()],
    )
    .unwrap();
    let mut cnn = Cnn::<f64>::new(grid, CnnParams::default()).unwrap();
    let bottom = Region::Box {
        min: [-1.0; 3],
        max: [1.0, 1.0, 0.25 * cubes[2] as f64 * h],
    };
    for n in cnn.cells_in(&bottom) {
        cnn.fix(n, Components::ALL, [0.0; 3]);
    }
    let band = Region::Box {
        min: [-1.0, -1.0, 0.5 * cubes[2] as f64 * h],
        max: [0.4 * cubes[0] as f64 * h, 1.0, 0.6 * cubes[2] as f64 * h],
    };
    for n in cnn.cells_in(&band) {
        cnn.fix(n, Components::X, [0.0; 3]);
    }
    cnn
}

/// A deterministic pseudo-random value in `[-1, 1)`.
fn noise(i: usize, a: usize, seed: u64) -> f64 {
    let mut x = (i as u64 * 3 + a as u64 + 1).wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ seed;
    x ^= x >> 31;
    x = x.wrapping_mul(0xBF58_476D_1CE4_E5B9);
    x ^= x >> 29;
    (x >> 11) as f64 / (1u64 << 52) as f64 - 1.0
}

/// A random field on the cells of `lat`, zero elsewhere and at the
/// components `fixed` holds.
fn field(lat: &Lattice, fixed: &[Mask], seed: u64) -> Field3<f64> {
    let mut f = Field3::zeros(lat.len());
    for &p in &lat.cells {
        let p = p as usize;
        for a in 0..3 {
            if fixed[p] & (1 << a) == 0 {
                f.c[a][p] = noise(p, a, seed);
            }
        }
    }
    f
}

fn max_diff(cells: &[u32], x: &Field3<f64>, y: &Field3<f64>) -> f64 {
    let mut m = 0.0f64;
    for &p in cells {
        for a in 0..3 {
            m = m.max((x.c[a][p as usize] - y.c[a][p as usize]).abs());
        }
    }
    m
}

/// Every (fine, coarse) pair of levels of the ball's hierarchy: lattices,
/// template ids, masks and layouts.
fn level_pairs(cnn: &Cnn<f64>, h: &Hierarchy<f64>) -> Vec<(Lattice, Vec<u32>, Vec<Mask>, Layout)> {
    let mut v = vec![(
        cnn.lattice.clone(),
        cnn.tpl.clone(),
        cnn.fixed.clone(),
        h.fine_layout.clone(),
    )];
    for l in &h.levels {
        v.push((
            l.ops.lattice.clone(),
            l.ops.tpl.clone(),
            l.ops.fixed.clone(),
            l.ops.layout.clone(),
        ));
    }
    v
}

#[test]
fn row_transfers_agree_with_the_per_cell_transfers() {
    // Odd and even node counts along each axis.
    for cubes in [[13, 11, 10], [12, 14, 9]] {
        let mut cnn = ball(cubes);
        let h = Hierarchy::build(&mut cnn, &HierarchyOptions::default()).unwrap();
        assert!(h.levels.len() >= 2, "{:?}", h.level_cells());
        let lv = level_pairs(&cnn, &h);
        for w in lv.windows(2) {
            let ((fl, ftpl, ffix, flay), (cl, _, cfix, clay)) = (&w[0], &w[1]);
            // Spans and runs cover exactly the cells, in order.
            let from_spans: Vec<u32> = flay.spans().flat_map(|r| r.map(|p| p as u32)).collect();
            assert_eq!(&from_spans, &fl.cells);
            let from_runs: Vec<u32> = flay.runs.iter().flat_map(|r| r[0]..r[1]).collect();
            assert_eq!(&from_runs, &fl.cells);
            assert!(
                flay.runs
                    .iter()
                    .all(|r| (r[0]..r[1]).all(|p| ftpl[p as usize] == r[2]))
            );
            // Restriction.
            let rf = field(fl, ffix, 1);
            let (mut a, mut b) = (Field3::zeros(cl.len()), Field3::zeros(cl.len()));
            // Stale values where the result is written: overwritten.
            for p in 0..cl.len() {
                b.set(p, [7.0; 3]);
            }
            restrict(fl, cl, cfix, &rf, &mut a);
            restrict_rows(fl, cl, clay, cfix, &rf, &mut b);
            let scale = max_diff(&cl.cells, &a, &Field3::zeros(cl.len()));
            assert!(scale > 0.1);
            assert!(
                max_diff(&cl.cells, &a, &b) <= 1e-12 * scale,
                "restrict {cubes:?}"
            );
            // Prolongation onto a nonzero fine field.
            let xc = field(cl, cfix, 2);
            let mut a = field(fl, &vec![0; fl.len()], 3);
            let mut b = a.clone();
            prolong_add(fl, ftpl, ffix, cl, &xc, &mut a);
            prolong_add_rows(fl, flay, ffix, cl, &xc, &mut b);
            assert!(max_diff(&fl.cells, &a, &b) <= 1e-12, "prolong {cubes:?}");
            // Non-cells untouched (still the field's zeros).
            let mut is_cell = vec![false; fl.len()];
            for &p in &fl.cells {
                is_cell[p as usize] = true;
            }
            let touched = (0..fl.len())
                .filter(|&p| !is_cell[p])
                .any(|p| (0..3).any(|a| b.c[a][p] != 0.0));
            assert!(!touched, "prolong writes only the cells {cubes:?}");
        }
    }
}

#[test]
fn element_wise_loops_agree_with_the_reference_kernels() {
    let mut cnn = ball([12, 11, 10]);
    cnn.set_coefficients(0.0, 0.0);
    let lay = Layout::new(&cnn.plan, &cnn.tpl);
    let cells = cnn.lattice.cells.clone();
    let fixed = cnn.fixed.clone();
    let none = vec![0 as Mask; cnn.lattice.len()];
    let lat = cnn.lattice.clone();
    let (x, y, z) = (
        field(&lat, &none, 4),
        field(&lat, &none, 5),
        field(&lat, &none, 6),
    );
    // dot2
    let (xy, xz) = elementwise::dot2(&lay, &x, &y, &z);
    let (rxy, rxz) = (kernel::dot(&cells, &x, &y), kernel::dot(&cells, &x, &z));
    assert!((xy - rxy).abs() <= 1e-12 * rxy.abs().max(1.0));
    assert!((xz - rxz).abs() <= 1e-12 * rxz.abs().max(1.0));
    // axpy, the CG update, copy, zero
    let mut a = y.clone();
    kernel::axpy(&cells, 0.3, &x, &mut a);
    let mut b = y.clone();
    elementwise::axpy(&lay, 0.3, &x, &mut b);
    assert!(max_diff(&cells, &a, &b) <= 1e-15);
    // u += alpha p, r = r_old - alpha q
    let (mut u, mut r) = (y.clone(), Field3::zeros(lat.len()));
    elementwise::cg_update(&lay, 0.3, &x, &z, &mut u, &y, &mut r);
    assert!(max_diff(&cells, &a, &u) <= 1e-15);
    let mut r_ref = y.clone();
    kernel::axpy(&cells, -0.3, &z, &mut r_ref);
    assert!(max_diff(&cells, &r, &r_ref) <= 1e-15);
    let mut e = Field3::zeros(lat.len());
    elementwise::copy(&lay, &x, &mut e);
    assert_eq!(e, x);
    elementwise::zero(&lay, &mut e);
    assert_eq!(e, Field3::zeros(lat.len()));
    // p = z + beta p masked, and r . p
    let mut p_ref = y.clone();
    kernel::xpby(&cells, &z, -0.7, &mut p_ref);
    for &q in &cells {
        for a in 0..3 {
            if fixed[q as usize] & (1 << a) != 0 {
                p_ref.c[a][q as usize] = 0.0;
            }
        }
    }
    let mut p = y.clone();
    let rp = elementwise::xpby_masked_dot(&lay, &fixed, &z, -0.7, &mut p, &x);
    assert!(max_diff(&cells, &p, &p_ref) <= 1e-15);
    let rp_ref = kernel::dot(&cells, &x, &p_ref);
    assert!((rp - rp_ref).abs() <= 1e-12 * rp_ref.abs().max(1.0));
    assert!(fixed.contains(&1) && fixed.contains(&7));
    // The fused smoothing update against precondition + the formulas.
    let v = fine_view(&cnn);
    let mut s = Field3::zeros(lat.len());
    v.precondition(&x, &mut s);
    for (c1, assign, store) in [
        (0.0, true, true),
        (0.0, false, false),
        (0.4, true, false),
        (0.4, false, true),
    ] {
        let (mut d, mut u) = (y.clone(), z.clone());
        elementwise::smooth_update(
            &lay,
            v.block_inv,
            v.diag_inv,
            v.fixed,
            c1,
            1.3,
            &x,
            &mut d,
            &mut u,
            assign,
            store,
        );
        let (mut d_ref, mut u_ref) = (y.clone(), z.clone());
        for &q in &cells {
            let q = q as usize;
            for a in 0..3 {
                let dv = c1 * y.c[a][q] + 1.3 * s.c[a][q];
                if store {
                    d_ref.c[a][q] = dv;
                }
                u_ref.c[a][q] = if assign { dv } else { z.c[a][q] + dv };
            }
        }
        let ctx = format!("c1 {c1}, assign {assign}, store {store}");
        assert!(max_diff(&cells, &d, &d_ref) <= 1e-12, "{ctx}");
        assert!(max_diff(&cells, &u, &u_ref) <= 1e-12, "{ctx}");
    }
}
