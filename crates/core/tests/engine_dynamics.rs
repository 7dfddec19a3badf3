//! Dynamic validation of the engine: Kelvin-Voigt
//! creep and recovery, the first longitudinal frequency of a fixed-free
//! bar, energy decay with viscosity, and a 10 s liver run at dt = 1 ms
//! that must not grow.
//!
//! The numbers these tests print are collected in `docs/validation.md`
//! (run with `--nocapture` to see them).

// Index loops over components and Voigt rows mirror the formulas.
#![allow(clippy::needless_range_loop)]

use hapticell_core::{
    Cnn, CnnParams, Components, Grid, Material, NodeId, Real, Region, SolveOptions,
};

fn plane(axis: usize, value: f64) -> Region {
    let mut min = [-1e3; 3];
    let mut max = [1e3; 3];
    min[axis] = value - 1e-9;
    max[axis] = value + 1e-9;
    Region::Box { min, max }
}

/// The 0.1 x 0.1 x 1 bar along z at spacing `h`: end z = 0 held axially
/// only, rigid motion removed at two corner nodes without restraining the
/// Poisson contraction (see `engine_statics.rs`).
fn axial_bar<T: Real>(h: f64, m: Material) -> Cnn<T> {
    let n = (0.1 / h).round() as usize;
    let nl = (1.0 / h).round() as usize;
    let grid = Grid::new_box([0.0; 3], h, [n, n, nl], m).unwrap();
    let mut cnn = Cnn::<T>::new(grid, CnnParams::default()).unwrap();
    for c in cnn.cells_in(&plane(2, 0.0)) {
        cnn.fix(c, Components::Z, [0.0; 3]);
    }
    let o = cnn.node(0, 0, 0).unwrap();
    cnn.fix(o, Components::X.with(Components::Y), [0.0; 3]);
    let a = cnn.node(0, n, 0).unwrap();
    cnn.fix(a, Components::X, [0.0; 3]);
    cnn
}

fn end_nodes<T: Real>(cnn: &Cnn<T>) -> Vec<NodeId> {
    cnn.cells_in(&plane(2, 1.0))
}

/// Mean axial strain of the bar: mean end displacement over L = 1 m.
fn strain<T: Real>(cnn: &Cnn<T>, end: &[NodeId]) -> f64 {
    end.iter().map(|&n| cnn.displacement(n)[2]).sum::<f64>() / end.len() as f64
}

fn set_end_traction<T: Real>(cnn: &mut Cnn<T>, sigma_pa: f64) {
    cnn.clear_forces();
    let (forces, _) = cnn.traction_forces(&plane(2, 1.0), [0.0, 0.0, sigma_pa]);
    for (n, f) in forces {
        cnn.add_force(n, f);
    }
}

/// Creep for `10 tau` under `sigma`, then recovery for `10 tau` at
/// `dt = tau / steps_per_tau`; returns the worst deviation from the
/// Kelvin-Voigt law over final strain, for creep and for recovery.
fn creep_run(steps_per_tau: usize, restart_on_unload: bool) -> (f64, f64, usize) {
    // Liver elasticity and viscosity; density small enough that inertia is
    // negligible (rho L^2 / (E tau) = 1e-5).
    let m = Material::from_young_poisson(1800.0, 0.45, 1e-3, 100.0).unwrap();
    let tau = m.retardation_time_s();
    let sigma = 10.0;
    let eps_final = sigma / m.young();
    let dt = tau / steps_per_tau as f64;
    let mut cnn = axial_bar::<f64>(0.05, m);
    let end = end_nodes(&cnn);
    let opts = SolveOptions {
        tolerance: 1e-9,
        ..SolveOptions::default()
    };
    set_end_traction(&mut cnn, sigma);
    let n = 10 * steps_per_tau;
    let (mut creep_err, mut rec_err, mut iterations) = (0.0f64, 0.0f64, 0);
    for s in 1..=n {
        let r = cnn.step(dt, &opts);
        assert!(r.converged, "{r:?}");
        iterations += r.iterations;
        let t = s as f64 * dt;
        let want = eps_final * (1.0 - (-t / tau).exp());
        creep_err = creep_err.max((strain(&cnn, &end) - want).abs() / eps_final);
    }
    let eps_unload = strain(&cnn, &end);
    set_end_traction(&mut cnn, 0.0);
    if restart_on_unload {
        cnn.restart_history();
    }
    for s in 1..=n {
        let r = cnn.step(dt, &opts);
        assert!(r.converged, "{r:?}");
        iterations += r.iterations;
        let t = s as f64 * dt;
        let want = eps_unload * (-t / tau).exp();
        rec_err = rec_err.max((strain(&cnn, &end) - want).abs() / eps_final);
    }
    (creep_err, rec_err, iterations / (2 * n))
}

#[test]
fn kelvin_voigt_creep_and_recovery() {
    for spt in [10, 20] {
        let (c, r, it) = creep_run(spt, true);
        println!(
            "creep dt = tau/{spt}: max |eps - eps_KV| / eps_final: creep {c:.2e}, recovery {r:.2e} (restart on unload); {it} CG it/step"
        );
        assert!(
            c < 0.02 && r < 0.02,
            "dt = tau/{spt}: creep {c}, recovery {r}"
        );
    }
    // Without the restart the first BDF2 step after unloading sees the load
    // jump as if it were smooth: reported, and still bounded.
    let (c, r, _) = creep_run(10, false);
    println!("creep dt = tau/10 without restart on unload: creep {c:.2e}, recovery {r:.2e}");
    assert!(r < 0.05);
}

/// Creep for `10 tau` under `sigma` with uneven steps: `dt` cycles
/// through `tau / 10` times `scale` times the factors below (ratios of
/// one step to the last from 0.5 to 1.875); returns the worst deviation
/// from the Kelvin-Voigt law over final strain.
fn creep_uneven(scale: f64) -> f64 {
    let m = Material::from_young_poisson(1800.0, 0.45, 1e-3, 100.0).unwrap();
    let tau = m.retardation_time_s();
    let eps_final = 10.0 / m.young();
    let mut cnn = axial_bar::<f64>(0.05, m);
    let end = end_nodes(&cnn);
    let opts = SolveOptions {
        tolerance: 1e-9,
        ..SolveOptions::default()
    };
    set_end_traction(&mut cnn, 10.0);
    let factors = [1.0, 1.6, 0.8, 1.5, 1.2];
    let (mut t, mut err, mut k) = (0.0, 0.0f64, 0);
    while t < 10.0 * tau {
        let dt = tau / 10.0 * scale * factors[k % factors.len()];
        k += 1;
        let r = cnn.step(dt, &opts);
        assert!(r.converged, "{r:?}");
        t += dt;
        let want = eps_final * (1.0 - (-t / tau).exp());
        err = err.max((strain(&cnn, &end) - want).abs() / eps_final);
    }
    err
}

/// Uneven steps keep BDF2 second order (its variable-step weights): the
/// creep error is as small as with even steps and falls about fourfold
/// when every step is halved. Constant-step weights on these steps would
/// make the derivative wrong by a fraction of itself, an error that does
/// not fall with the step.
#[test]
fn uneven_steps_keep_creep_second_order() {
    let (coarse, fine) = (creep_uneven(1.0), creep_uneven(0.5));
    println!(
        "creep with uneven steps: max |eps - eps_KV| / eps_final {coarse:.2e}, halved {fine:.2e}"
    );
    assert!(coarse < 0.02, "uneven steps: creep error {coarse}");
    assert!(
        fine < coarse / 3.0,
        "halving the steps: {coarse:.3e} -> {fine:.3e}, not second order"
    );
}

/// Linear-interpolated times where `x` changes sign.
fn zero_crossings(t: &[f64], x: &[f64]) -> Vec<f64> {
    let mut out = Vec::new();
    for i in 1..x.len() {
        if (x[i - 1] < 0.0) != (x[i] < 0.0) {
            let f = x[i - 1] / (x[i - 1] - x[i]);
            out.push(t[i - 1] + f * (t[i] - t[i - 1]));
        }
    }
    out
}

/// Plucks the bar (static end traction, then released) and steps it for
/// `periods` periods of c / (4 L); returns (times, end displacements,
/// energies).
fn pluck(
    m: Material,
    h: f64,
    steps_per_period: usize,
    periods: usize,
) -> (Vec<f64>, Vec<f64>, Vec<f64>) {
    let f0 = (m.young() / m.density_kg_m3).sqrt() / 4.0;
    let dt = 1.0 / (f0 * steps_per_period as f64);
    let mut cnn = axial_bar::<f64>(h, m);
    let end = end_nodes(&cnn);
    set_end_traction(&mut cnn, 10.0);
    let r = cnn.solve_static(&SolveOptions {
        tolerance: 1e-10,
        ..SolveOptions::default()
    });
    assert!(r.converged);
    cnn.clear_forces();
    cnn.restart_history();
    let opts = SolveOptions {
        tolerance: 1e-9,
        ..SolveOptions::default()
    };
    let (mut t, mut x, mut e) = (vec![0.0], vec![strain(&cnn, &end)], vec![cnn.energy_j()]);
    for s in 1..=steps_per_period * periods {
        let r = cnn.step(dt, &opts);
        assert!(r.converged, "{r:?}");
        assert!(cnn.is_finite());
        t.push(s as f64 * dt);
        x.push(strain(&cnn, &end));
        e.push(cnn.energy_j());
    }
    (t, x, e)
}

#[test]
fn fixed_free_bar_first_frequency() {
    // eta = 0; h = 0.05 m: 2 x 2 cubes across, 20 along; dt = T / 200.
    let m = Material::from_young_poisson(1800.0, 0.45, 1000.0, 0.0).unwrap();
    let f0 = (m.young() / m.density_kg_m3).sqrt() / 4.0;
    let (t, x, e) = pluck(m, 0.05, 200, 4);
    let zc = zero_crossings(&t, &x);
    assert!(zc.len() >= 6, "{} zero crossings", zc.len());
    let period = 2.0 * (zc[zc.len() - 1] - zc[0]) / (zc.len() - 1) as f64;
    let f = 1.0 / period;
    let err = (f - f0).abs() / f0;
    let kept = e[e.len() - 1] / e[0];
    println!(
        "fixed-free bar (h = 0.05, 20 cubes along, dt = T/200, eta = 0): f = {f:.5} Hz vs c/(4L) = {f0:.5} Hz, \
         rel error {err:.2e} ({} zero crossings); energy after 4 periods {kept:.3} of initial (BDF2 numerical damping)",
        zc.len()
    );
    assert!(err < 0.03, "frequency error {err}");
}

#[test]
fn viscosity_makes_energy_decay() {
    let m = Material::from_young_poisson(1800.0, 0.45, 1000.0, 100.0).unwrap();
    let (_, _, e0) = pluck(
        Material::from_young_poisson(1800.0, 0.45, 1000.0, 0.0).unwrap(),
        0.05,
        100,
        3,
    );
    let (_, _, e) = pluck(m, 0.05, 100, 3);
    // The total energy (strain + kinetic) never grows with eta > 0.
    let mut worst_rise = 0.0f64;
    for w in e.windows(2) {
        worst_rise = worst_rise.max((w[1] - w[0]) / e[0]);
    }
    let kept = e[e.len() - 1] / e[0];
    let kept0 = e0[e0.len() - 1] / e0[0];
    println!(
        "energy, bar plucked, 3 periods at dt = T/100: eta = 100 Pa s keeps {kept:.3e} of E0, eta = 0 keeps {kept0:.3}; \
         largest step-to-step rise with eta > 0: {worst_rise:.1e} E0"
    );
    assert!(worst_rise <= 1e-9, "energy rose by {worst_rise} E0");
    assert!(kept < 0.5 * kept0, "viscous {kept} vs elastic {kept0}");
}

/// The 4 x 4 x 2 cm liver block at h = 2 mm (20 x 20 x 10 cubes, 4851
/// cells), bottom fixed, 200 Pa pressed on a 2 x 2 cm patch of the top for
/// `load_s`, then released; stepped at dt = 1 ms to `total_s`. Returns the
/// worst rise of energy and of max displacement after the release, relative
/// to their values at the release, and the mean CG iterations per step.
fn liver_block_run(total_s: f64, load_s: f64) -> (f64, f64, f64, f64) {
    let grid = Grid::new_box([0.0; 3], 0.002, [20, 20, 10], Material::liver()).unwrap();
    let mut cnn = Cnn::<f32>::new(grid, CnnParams::default()).unwrap();
    for n in cnn.cells_in(&plane(2, 0.0)) {
        cnn.fix(n, Components::ALL, [0.0; 3]);
    }
    let patch = Region::Box {
        min: [0.01, 0.01, 0.0199],
        max: [0.03, 0.03, 0.0201],
    };
    let (forces, _) = cnn.traction_forces(&patch, [0.0, 0.0, -200.0]);
    for (n, f) in forces {
        cnn.add_force(n, f);
    }
    let opts = SolveOptions {
        tolerance: 1e-5,
        ..SolveOptions::default()
    };
    let dt = 1e-3;
    let steps = (total_s / dt).round() as usize;
    let release = (load_s / dt).round() as usize;
    let (mut e_rel, mut u_rel) = (0.0, 0.0);
    let (mut e_last, mut u_last) = (0.0, 0.0);
    let (mut rise_e, mut rise_u) = (0.0f64, 0.0f64);
    let mut its = 0usize;
    let mut peak = 0.0f64;
    for s in 0..steps {
        if s == release {
            cnn.clear_forces();
            cnn.restart_history();
        }
        let r = cnn.step(dt, &opts);
        its += r.iterations;
        if r.iterations > 100 {
            println!("  step {s}: {r:?} umax {:.3e}", cnn.max_displacement_m());
        }
        assert!(cnn.is_finite(), "non-finite state at step {s}");
        assert!(r.converged, "step {s}: {r:?}");
        assert_eq!(r.saturated, 0);
        let (e, u) = (cnn.energy_j(), cnn.max_displacement_m());
        assert!(e.is_finite() && u.is_finite());
        peak = peak.max(u);
        if s == release {
            (e_rel, u_rel) = (e, u);
        } else if s > release {
            rise_e = rise_e.max((e - e_last) / e_rel);
            rise_u = rise_u.max((u - u_last) / u_rel);
        }
        (e_last, u_last) = (e, u);
        if s % 1000 == 0 {
            println!(
                "  liver block t = {:.1} s: {} CG it, max |u| {u:.3e} m, energy {e:.3e} J",
                s as f64 * dt,
                r.iterations
            );
        }
    }
    (rise_e, rise_u, its as f64 / steps as f64, peak)
}

#[test]
fn liver_block_half_s_at_1_ms_does_not_grow() {
    // The always-on variant of the 10 s run below: 0.15 s pressed, 0.35 s
    // after the release.
    let (re, ru, it, peak) = liver_block_run(0.5, 0.15);
    println!(
        "liver block 0.5 s at dt = 1 ms (f32, tol 1e-5): peak max |u| {peak:.3e} m; after release the largest \
         step-to-step rise of energy {re:.1e}, of max |u| {ru:.1e} (relative to the release values); {it:.2} CG it/step"
    );
    assert!(
        re <= 1e-3 && ru <= 1e-3,
        "growth: energy {re}, displacement {ru}"
    );
}

/// The full 10 s at dt = 1 ms (10 000 steps). About 3.5 minutes on a
/// shared 2-core machine, so not part of the default suite: run it with
/// `cargo test -p hapticell-core --test engine_dynamics -- --ignored`.
#[test]
#[ignore = "long: 10 000 steps (minutes); the 0.5 s variant always runs"]
fn liver_block_10_s_at_1_ms_does_not_grow() {
    let (re, ru, it, peak) = liver_block_run(10.0, 0.5);
    println!(
        "liver block 10 s at dt = 1 ms (f32, tol 1e-5): peak max |u| {peak:.3e} m; after release the largest \
         step-to-step rise of energy {re:.1e}, of max |u| {ru:.1e} (relative to the release values); {it:.2} CG it/step"
    );
    assert!(
        re <= 1e-3 && ru <= 1e-3,
        "growth: energy {re}, displacement {ru}"
    );
}
