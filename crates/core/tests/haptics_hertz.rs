//! Indentation against Hertz: a rigid sphere of radius R pressed
//! quasi-statically to depth d into a block 6R wide and 3R deep.
//!
//! A quarter of the block (x, y >= 0, 3R x 3R x 3R) with the symmetry planes
//! x = 0 and y = 0 as rollers and a roller bottom; the sphere's axis is the
//! block's edge x = y = 0. The contacted cells are pushed onto the sphere
//! (node radius 0, so the cells' centres lie on the sphere's surface) by
//! the haptic scene itself in quasi-static mode; each depth is iterated
//! until the contact set settles. The total force is four times the
//! quarter's.
//!
//! Hertz: F = 4/3 E* sqrt(R) d^(3/2), E* = E / (1 - nu^2).

use hapticell_core::haptics::{HapticScene, HoldMode, SceneConfig, StepMode};
use hapticell_core::{Cnn, CnnParams, Components, Grid, Material, Method, Region, SolveOptions};

const E: f64 = 1800.0;
const NU: f64 = 0.45;

/// Relative errors `(F - F_hertz) / F_hertz` at each `d/R` of `ratios`, for
/// a sphere of `cells_per_radius` cells.
fn indent(cells_per_radius: usize, ratios: &[f64], hold: HoldMode) -> Vec<(f64, f64, f64)> {
    let h = 1e-3;
    let r = cells_per_radius as f64 * h;
    let n = 3 * cells_per_radius;
    let top = n as f64 * h;
    let mat = Material::from_young_poisson(E, NU, 1000.0, 0.0).unwrap();
    let grid = Grid::new_box([0.0; 3], h, [n, n, n], mat).unwrap();
    let mut cnn = Cnn::<f64>::new(grid, CnnParams::default()).unwrap();
    let big = 10.0;
    let plane = |axis: usize| {
        let mut min = [-big; 3];
        let mut max = [big; 3];
        min[axis] = -0.1 * h;
        max[axis] = 0.1 * h;
        Region::Box { min, max }
    };
    for (axis, comp) in [(0, Components::X), (1, Components::Y), (2, Components::Z)] {
        for c in cnn.cells_in(&plane(axis)) {
            cnn.fix(c, comp, [0.0; 3]);
        }
    }
    let mut cfg = SceneConfig::new(r);
    cfg.node_radius_m = Some(0.0);
    cfg.mode = StepMode::QuasiStatic;
    cfg.hold = hold;
    cfg.solve = SolveOptions {
        tolerance: 1e-5,
        max_iterations: 5000,
        method: Method::Cg,
    };
    let mut scene = HapticScene::new(cnn, cfg).unwrap();
    let e_star = E / (1.0 - NU * NU);
    let mut out = Vec::new();
    // Depth increments of R / (10 m) with m = ceil(R / 8h), so at most
    // 0.8 h each (larger steps catch whole rings of cells deep inside the
    // sphere at once, and the active set can cycle); the ratios among them.
    let m = cells_per_radius.div_ceil(8);
    let per = 10.0 * m as f64;
    let increments = (ratios.iter().cloned().fold(0.0, f64::max) * per).round() as usize;
    let (mut solves, mut iterations, mut unsettled) = (0, 0, 0);
    for k in 1..=increments {
        let d = k as f64 * r / per;
        let center = [0.0, 0.0, top + r - d];
        let mut force: f64 = 0.0;
        let mut settled = false;
        // Iterate the active set at this depth until no cell is engaged or
        // released, or it repeats itself: at the contact's edge a few cells
        // can penetrate when free yet pull when held (the hold is no-slip);
        // they are engaged and released on every pass, the rest of the set
        // and the force staying the same.
        for _ in 0..30 {
            let before = force;
            let t = scene.tick(center, 1e-3);
            assert!(t.fault.is_none(), "{t:?}");
            solves += 1;
            iterations += t.solve.iterations;
            force = 4.0 * t.raw_force_n[2];
            if std::env::var_os("HERTZ_TRACE").is_some() {
                println!(
                    "d = {:.3} R: +{} -{} held {} F = {force:.4e}",
                    d / r,
                    t.engaged,
                    t.released,
                    t.contacts
                );
            }
            let repeats = t.engaged == t.released && (force - before).abs() <= 1e-9 * force.abs();
            if (t.engaged == 0 && t.released == 0) || repeats {
                settled = true;
                break;
            }
        }
        unsettled += !settled as usize;
        if ratios.iter().any(|&q| (q * per - k as f64).abs() < 1e-9) {
            let hertz = 4.0 / 3.0 * e_star * r.sqrt() * d.powf(1.5);
            out.push((d / r, force, (force - hertz) / hertz));
        }
    }
    assert_eq!(
        unsettled, 0,
        "the contact set did not settle at {unsettled} depths"
    );
    println!(
        "R = {cells_per_radius} h: {} cells, {solves} solves, {iterations} CG iterations",
        scene.cnn().cell_count()
    );
    for &(ratio, f, err) in &out {
        println!(
            "{hold:?} hold, R = {cells_per_radius} h: d/R = {ratio:.2}: F = {f:.4e} N, Hertz {:.4e} N, error {:+.1}%",
            f / (1.0 + err),
            100.0 * err
        );
    }
    out
}

#[test]
#[ignore = "about two minutes: R = 12 h on 50,653 cells; run with --ignored for the report"]
fn hertz_indentation_finer() {
    for &(ratio, _, err) in &indent(12, &[0.1, 0.2, 0.3], HoldMode::NoSlip) {
        assert!(err.abs() < 0.2, "R = 12h, d/R = {ratio}: error {err}");
    }
}

#[test]
fn hertz_indentation_within_20_percent_and_converging() {
    let ratios = [0.1, 0.2, 0.3];
    let coarse = indent(4, &ratios, HoldMode::NoSlip);
    let fine = indent(8, &ratios, HoldMode::NoSlip);
    let worst = |v: &[(f64, f64, f64)]| v.iter().map(|x| x.2.abs()).fold(0.0, f64::max);
    for &(ratio, _, err) in &fine {
        assert!(err.abs() < 0.2, "R = 8h, d/R = {ratio}: error {err}");
    }
    assert!(
        worst(&fine) < worst(&coarse),
        "error does not shrink with h: {} (R = 8h) vs {} (R = 4h)",
        worst(&fine),
        worst(&coarse)
    );
}

#[test]
#[ignore = "about three minutes: the frictionless hold at R = 4, 8, 12 h; run with --ignored"]
fn hertz_indentation_normal_axis_hold() {
    let ratios = [0.1, 0.2, 0.3];
    let runs: Vec<_> = [4, 8, 12]
        .iter()
        .map(|&c| indent(c, &ratios, HoldMode::NormalAxis))
        .collect();
    for run in &runs {
        for &(ratio, _, err) in run {
            assert!(err.abs() < 0.2, "d/R = {ratio}: error {err}");
        }
    }
    // Converged in h: R = 8 h and R = 12 h agree to 2% of Hertz.
    for (a, b) in runs[1].iter().zip(&runs[2]) {
        assert!((a.2 - b.2).abs() < 0.02, "{a:?} vs {b:?}");
    }
}
