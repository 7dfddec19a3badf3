//! The two-rate haptics against the single-rate reference: a Kelvin-Voigt
//! block pressed, held and released by a sphere, the force rendered every
//! 1 ms tick from contact models made every 5 and 10 ms, against every
//! tick stepping the whole network (converged solves in both).
//!
//! Checked: rms error <= 1% and largest error <= 5% of the peak force,
//! largest tick-to-tick change of the two-rate force <= 3% of the peak,
//! and a passive cycle (the tool's net work on the tissue is not negative
//! beyond 1% of peak force times press depth).

use hapticell_core::haptics::two_rate::{PhysicsSide, SHORT_PERIOD_MAX_S, ToolSample, Unloading};
use hapticell_core::haptics::{
    HapticScene, REALTIME_PHYSICS_SOLVE, SceneConfig, TickOutput, TwoRateScene,
};
use hapticell_core::{Material, SolveOptions};

const H: f64 = 0.005;
const DT: f64 = 1e-3;
const TOOL_R: f64 = 0.01;
const DEPTH: f64 = 0.005;

fn scene() -> HapticScene<f64> {
    scene_with(SolveOptions {
        tolerance: 1e-9,
        max_iterations: 400,
        ..SolveOptions::default()
    })
}

/// The scene with its steps relaxed as `solve` says.
fn scene_with(solve: SolveOptions) -> HapticScene<f64> {
    // 5 x 5 x 2.5 cm of soft Kelvin-Voigt tissue, its bottom fixed.
    let mat = Material::from_young_poisson(3000.0, 0.45, 1000.0, 30.0).unwrap();
    let cnn = hapticell_testkit::block_on_table::<f64>(H, [10, 10, 5], mat);
    let mut cfg = SceneConfig::new(TOOL_R);
    cfg.solve = solve;
    HapticScene::new(cnn, cfg).unwrap()
}

/// The tool centre at `t` (s): from 1 mm above the top down to `DEPTH`
/// below first contact at 1 cm/s, held, back up. Smooth knots (a cosine
/// blend of 50 ms), as a hand moves.
fn path(t: f64, top_contact_z: f64) -> [f64; 3] {
    let v = 0.01;
    let start = top_contact_z + 0.001;
    let press = (0.001 + DEPTH) / v;
    let hold = 0.3;
    // Distance travelled: the integral of a velocity profile with smooth
    // 50 ms ramps at each knot.
    let ramp = 0.05;
    let vel = |t: f64| -> f64 {
        let s = |x: f64| {
            if x <= 0.0 {
                0.0
            } else if x >= ramp {
                1.0
            } else {
                0.5 - 0.5 * (std::f64::consts::PI * x / ramp).cos()
            }
        };
        let down = s(t) - s(t - press);
        let up = s(t - press - hold) - s(t - 2.0 * press - hold);
        -v * down + v * up
    };
    // Integrate with the trapezoid rule at 0.1 ms (exact enough, and the
    // same for both runs).
    let n = (t / 1e-4).round() as usize;
    let mut z = start;
    for i in 0..n {
        let (a, b) = (i as f64 * 1e-4, (i + 1) as f64 * 1e-4);
        z += 0.5 * (vel(a) + vel(b)) * 1e-4;
    }
    [0.025, 0.025, z]
}

fn duration() -> f64 {
    2.0 * (0.001 + DEPTH) / 0.01 + 0.3 + 0.2
}

fn run(mut tick: impl FnMut([f64; 3]) -> TickOutput, top: f64) -> Vec<([f64; 3], [f64; 3])> {
    let n = (duration() / DT).round() as usize;
    let mut z = 0.0f64;
    let mut out = Vec::with_capacity(n);
    for k in 1..=n {
        let t = k as f64 * DT;
        let c = path(t, top);
        let o = tick(c);
        assert!(o.fault.is_none(), "fault at t = {t}: {o:?}");
        z = z.max(o.force_n[2]);
        out.push((c, o.force_n));
    }
    assert!(z > 0.05, "the press made a force: peak {z} N");
    out
}

fn norm(a: [f64; 3]) -> f64 {
    (a[0] * a[0] + a[1] * a[1] + a[2] * a[2]).sqrt()
}

#[test]
fn two_rate_force_follows_the_single_rate_reference() {
    let s = scene();
    let top = 0.025 + s.contact_radius_m();
    let mut single = s.clone();
    let reference = run(|c| single.tick(c, DT), top);
    let peak = reference.iter().map(|r| norm(r.1)).fold(0.0, f64::max);
    let mut table = Vec::new();
    // The physics converged, and relaxed as in real time (multigrid CG to
    // 1e-3, at most 4 iterations).
    let realtime = scene_with(REALTIME_PHYSICS_SOLVE);
    for (physics, period) in [(&s, 5u32), (&s, 10), (&realtime, 5), (&realtime, 10)] {
        let solver = physics.config().solve.method.name();
        let mut two = TwoRateScene::new(physics.clone(), period);
        let got = run(|c| two.tick(c, DT), top);
        let (mut sq, mut max_err, mut max_step) = (0.0, 0.0f64, 0.0f64);
        let mut work = 0.0;
        for k in 0..got.len() {
            let e = norm(std::array::from_fn(|a| got[k].1[a] - reference[k].1[a]));
            sq += e * e;
            max_err = max_err.max(e);
            if k > 0 {
                let d = std::array::from_fn(|a| got[k].1[a] - got[k - 1].1[a]);
                max_step = max_step.max(norm(d));
                // The tool's work on the tissue: minus the tissue's force
                // on the tool along the tool's motion.
                let dc: [f64; 3] = std::array::from_fn(|a| got[k].0[a] - got[k - 1].0[a]);
                let f = got[k].1;
                work -= f[0] * dc[0] + f[1] * dc[1] + f[2] * dc[2];
            }
        }
        let rms = (sq / got.len() as f64).sqrt();
        table.push(format!(
            "{solver} physics, period {period} ms: rms {:.3}% max {:.3}% of peak {peak:.4} N, largest tick change {:.3}%, net work {:.3e} J ({:.3}% of peak x depth)",
            100.0 * rms / peak,
            100.0 * max_err / peak,
            100.0 * max_step / peak,
            work,
            100.0 * work / (peak * DEPTH)
        ));
        eprintln!("{}", table.last().unwrap());
        assert!(rms <= 0.01 * peak, "{table:?}");
        assert!(max_err <= 0.05 * peak, "{table:?}");
        assert!(max_step <= 0.03 * peak, "{table:?}");
        assert!(work >= -0.01 * peak * DEPTH, "{table:?}");
    }
}

/// The cells expected to let go, the tilt and the Hertzian unloading are
/// extrapolated per cell from the last two steps, at short periods only:
/// the block's release at 5 ms carries cells about to let go, a 30 ms
/// step's model none, no tilt, and the exponential unloading.
#[test]
fn per_cell_extrapolation_is_made_at_short_periods_only() {
    let s = scene_with(REALTIME_PHYSICS_SOLVE);
    let top = 0.025 + s.contact_radius_m();
    let mut p = PhysicsSide::new(s);
    let mut out = TickOutput::default();
    let sample = |c: [f64; 3]| ToolSample {
        center_m: c,
        velocity_m_s: [0.0; 3],
    };
    let steps = (duration() / 0.005).round() as usize;
    let models: Vec<_> = (1..=steps)
        .map(|k| p.step(sample(path(k as f64 * 0.005, top)), 0.005, &mut out))
        .collect();
    let held: Vec<_> = models.iter().filter(|m| m.held > 0).collect();
    assert!(!held.is_empty());
    assert!(held.iter().all(|m| m.unloading == Unloading::Hertzian));
    let releasing = held.iter().filter(|m| m.release_len > 0).count();
    assert!(
        releasing > 0,
        "no cell expected to let go in {} steps",
        held.len()
    );
    // Pressed again, at twice the longest short period.
    let long_dt = 2.0 * SHORT_PERIOD_MAX_S;
    for k in 1..=20 {
        let m = p.step(sample(path(k as f64 * long_dt, top)), long_dt, &mut out);
        assert_eq!(m.unloading, Unloading::Exponential);
        assert_eq!(m.release_len, 0);
        assert_eq!(m.tilt_n_per_m, [[0.0; 3]; 3]);
    }
}
