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
//!
//! Hertz is the half-space; this block is finite (3R deep on rollers) and
//! itself 6-12% stiffer than Hertz, as an independent finite-element
//! computation of it shows (`validation/hertz_reference.py`). The
//! frictionless hold is checked against that reference, where its error is
//! the grid's alone; see docs/validation.md for the study and its numbers.

use hapticell_core::haptics::{HapticScene, HoldMode, SceneConfig, StepMode};
use hapticell_core::{Cnn, CnnParams, Components, Grid, Material, Method, Region, SolveOptions};

const E: f64 = 1800.0;
const NU: f64 = 0.45;

/// Relative errors `(F - F_hertz) / F_hertz` at each `d/R` of `ratios`, for
/// a sphere of `cells_per_radius` cells, on the test's block (6R x 6R x 3R).
fn indent(cells_per_radius: usize, ratios: &[f64], hold: HoldMode) -> Vec<(f64, f64, f64)> {
    indent_block(cells_per_radius, 3, ratios, hold, None)
}

/// As [`indent`] on a block `2 k R` wide and `k R` deep (the quarter
/// `k R` on a side), in depth increments of `R / increments_per_r`
/// (default `10 ceil(R / 8h)`).
fn indent_block(
    cells_per_radius: usize,
    k: usize,
    ratios: &[f64],
    hold: HoldMode,
    increments_per_r: Option<usize>,
) -> Vec<(f64, f64, f64)> {
    let h = 1e-3;
    let r = cells_per_radius as f64 * h;
    let n = k * cells_per_radius;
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
    let per = increments_per_r.unwrap_or(10 * m) as f64;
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
        "R = {cells_per_radius} h: {} cells, increments R/{per}, {solves} solves, {iterations} CG iterations",
        scene.cnn().cell_count()
    );
    for &(ratio, f, err) in &out {
        println!(
            "{hold:?} hold, R = {cells_per_radius} h, block {}R x {}R x {k}R: d/R = {ratio:.2}: F = {f:.4e} N, \
             Hertz {:.4e} N, error {:+.1}%",
            2 * k,
            2 * k,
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

/// The finite block's own force, `F / F_Hertz - 1` at d/R = 0.1, 0.2, 0.3,
/// from an independent computation: `validation/hertz_reference.py`
/// (axisymmetric quadratic finite elements, scikit-fem, frictionless
/// contact met at the deformed radius as the grid does, elements of R/40
/// at the contact; R/20 and R/80 give the same within 0.35% and 0.03%).
/// The square block (half-width 3R) lies between the cylinders inscribed in
/// it (`LOW`, radius 3R) and circumscribed about it (`HIGH`, radius 4.24R):
/// a larger body held the same way is stiffer. All 3R deep on rollers,
/// sides free. (The cylinder of the square's area, radius 3.39R, gives
/// +6.9%, +9.2%, +10.6%.)
const BLOCK_REFERENCE_LOW: [f64; 3] = [0.0640, 0.0841, 0.0965];
const BLOCK_REFERENCE_HIGH: [f64; 3] = [0.0764, 0.1026, 0.1195];

/// How far the grid's force is outside the reference band (fraction of
/// Hertz; 0 inside it).
fn outside_band(err: f64, i: usize) -> f64 {
    if err < BLOCK_REFERENCE_LOW[i] {
        err - BLOCK_REFERENCE_LOW[i]
    } else if err > BLOCK_REFERENCE_HIGH[i] {
        err - BLOCK_REFERENCE_HIGH[i]
    } else {
        0.0
    }
}

#[test]
fn frictionless_hold_converges_to_the_finite_block_reference() {
    // The frictionless hold is the contact Hertz assumes; against the
    // reference of the same finite block (not the half-space) its error is
    // the grid's discretisation alone, and it must shrink with h.
    let ratios = [0.1, 0.2, 0.3];
    let coarse = indent(4, &ratios, HoldMode::NormalAxis);
    let fine = indent(8, &ratios, HoldMode::NormalAxis);
    let worst = |v: &[(f64, f64, f64)]| {
        v.iter()
            .enumerate()
            .map(|(i, x)| outside_band(x.2, i).abs())
            .fold(0.0, f64::max)
    };
    for (i, &(ratio, _, err)) in fine.iter().enumerate() {
        assert!(err.abs() < 0.2, "R = 8h, d/R = {ratio}: error {err}");
        println!(
            "R = 8 h, d/R = {ratio:.1}: {:+.1}% of Hertz, {:+.1}% outside the block's band",
            100.0 * err,
            100.0 * outside_band(err, i)
        );
    }
    println!(
        "worst distance to the block's band: R = 4 h {:.1}%, R = 8 h {:.1}%",
        100.0 * worst(&coarse),
        100.0 * worst(&fine)
    );
    assert!(
        worst(&fine) < 0.5 * worst(&coarse),
        "discretisation error does not shrink: {} (8h) vs {} (4h)",
        worst(&fine),
        worst(&coarse)
    );
    assert!(
        worst(&fine) < 0.02,
        "R = 8h: {} from the band",
        worst(&fine)
    );
}

#[test]
#[ignore = "several minutes: the convergence study of docs/validation.md (frictionless hold, R = 4, 8, 12 h; a block twice as large at R = 4 h)"]
fn hertz_convergence_study() {
    let ratios = [0.1, 0.2, 0.3];
    let mut worst = Vec::new();
    for c in [4, 8, 12] {
        let run = indent(c, &ratios, HoldMode::NormalAxis);
        let w = run
            .iter()
            .enumerate()
            .map(|(i, x)| outside_band(x.2, i).abs())
            .fold(0.0, f64::max);
        println!(
            "R = {c} h: worst distance to the block's band {:.2}%",
            100.0 * w
        );
        worst.push(w);
    }
    assert!(worst[2] < 0.02, "R = 12 h: {}", worst[2]);
    // The finite block: a block twice as wide and deep (12R x 12R x 6R) at
    // the same R = 4 h is softer by what the reference says (its cylinder
    // W = T = 6R: +3.3%, +4.1%, +4.4% of Hertz).
    let big = indent_block(4, 6, &ratios, HoldMode::NormalAxis, None);
    let small = indent(4, &ratios, HoldMode::NormalAxis);
    for (a, b) in small.iter().zip(&big) {
        println!(
            "R = 4 h, d/R = {:.1}: block 6R x 6R x 3R {:+.1}%, 12R x 12R x 6R {:+.1}%",
            a.0,
            100.0 * a.2,
            100.0 * b.2
        );
        assert!(b.2 < a.2, "the larger block must be softer: {a:?} {b:?}");
    }
}

/// `HoldMode::NoSlip` in the continuum (`validation/hertz_reference.py
/// --radial`: the same radial re-projection on quadratic axisymmetric
/// elements of R/20, cylinder W = T = 3R) in increments of R/40,
/// `F / F_Hertz - 1` at d/R = 0.1, 0.2, 0.3. Printed for comparison only:
/// the rule depends on the increment and the mesh in the continuum too
/// (docs/validation.md), so it is no converged reference.
const NO_SLIP_CONTINUUM_R40: [f64; 3] = [0.0093, -0.0246, -0.0688];

#[test]
#[ignore = "about 90 s: the no-slip hold at R = 4, 8, 12 h in increments of R/40"]
fn no_slip_hold_at_a_fixed_increment() {
    // At a fixed depth increment the no-slip hold's force changes
    // monotonically with h at every depth; with the default increments
    // (R/10 at 8 h, R/20 at 12 h) it does not: the path, not the grid.
    let ratios = [0.1, 0.2, 0.3];
    let runs: Vec<_> = [4, 8, 12]
        .iter()
        .map(|&c| indent_block(c, 3, &ratios, HoldMode::NoSlip, Some(40)))
        .collect();
    for (c, run) in [4, 8, 12].iter().zip(&runs) {
        for (i, x) in run.iter().enumerate() {
            println!(
                "NoSlip, R = {c} h, increments R/40, d/R = {:.1}: {:+.1}% of Hertz \
                 ({:+.1}% from the continuum rule at elements of R/20)",
                x.0,
                100.0 * x.2,
                100.0 * (x.2 - NO_SLIP_CONTINUUM_R40[i])
            );
            assert!(x.2.abs() < 0.2, "R = {c} h, d/R = {}: {}", x.0, x.2);
        }
    }
    for i in 0..ratios.len() {
        let (a, b, c) = (runs[0][i].2, runs[1][i].2, runs[2][i].2);
        assert!(
            (b - a) * (c - b) > 0.0,
            "d/R = {}: not monotone in h: {a} {b} {c}",
            ratios[i]
        );
    }
}
