//! Rate dependence of Kelvin-Voigt tissue: a faster press to the same depth
//! gives a larger peak force, and during a hold the force relaxes from that
//! peak; with eta = 0 it does not.
//!
//! The paper's viscous tensor is the elastic one times the retardation time
//! `tau = eta / E`, so in the quasi-static limit the viscous stress vanishes
//! the moment the tool stops; with the tissue's inertia (liver density) the
//! force settles over a few tens of milliseconds. The hold force is the mean
//! over the last 100 ms of a 250 ms hold.

mod haptics_common;

use hapticell_core::Material;
use hapticell_core::haptics::{HapticScene, SceneConfig};
use haptics_common::{dome, path_z};

struct Press {
    /// Largest force during the press (N).
    peak: f64,
    /// Mean force over the last 100 ms of the hold (N).
    hold: f64,
}

/// Presses 6 mm at `speed` (m/s) into a liver dome and holds 0.25 s.
fn press(eta: f64, speed: f64) -> Press {
    let h = 0.005;
    let mat = Material::from_young_poisson(1800.0, 0.45, 1000.0, eta).unwrap();
    let (cnn, top) = dome::<f64>(0.05, 0.035, 0.025, h, mat);
    let mut cfg = SceneConfig::new(0.01);
    cfg.solve.max_iterations = 30;
    let mut scene = HapticScene::new(cnn, cfg).unwrap();
    let z_touch = top[2] + scene.contact_radius_m();
    let depth = 0.006;
    let z0 = z_touch + 0.001;
    let t_in = (z0 - (z_touch - depth)) / speed;
    let hold = 0.25;
    let keys = [
        (0.0, z0),
        (t_in, z_touch - depth),
        (t_in + hold, z_touch - depth),
    ];
    let dt = 1e-3;
    let ticks = ((t_in + hold) / dt).round() as usize;
    let (mut peak, mut sum, mut count) = (0.0f64, 0.0, 0);
    for i in 0..ticks {
        let t = (i + 1) as f64 * dt;
        let out = scene.tick([0.0, 0.0, path_z(&keys, t)], dt);
        assert!(out.fault.is_none());
        let fz = out.raw_force_n[2];
        peak = peak.max(fz);
        if t > t_in + hold - 0.1 {
            sum += fz;
            count += 1;
        }
    }
    Press {
        peak,
        hold: sum / count as f64,
    }
}

#[test]
fn kelvin_voigt_is_rate_dependent_and_relaxes_elastic_does_not() {
    let kv_slow = press(100.0, 0.01);
    let kv_fast = press(100.0, 0.05);
    let el_slow = press(0.0, 0.01);
    let el_fast = press(0.0, 0.05);
    for (name, p) in [
        ("eta = 100 Pa s, 1 cm/s", &kv_slow),
        ("eta = 100 Pa s, 5 cm/s", &kv_fast),
        ("eta = 0,        1 cm/s", &el_slow),
        ("eta = 0,        5 cm/s", &el_fast),
    ] {
        println!(
            "{name}: peak {:.4} N, hold {:.4} N, relaxed by {:.1}%",
            p.peak,
            p.hold,
            100.0 * (1.0 - p.hold / p.peak)
        );
    }
    // Faster press, larger peak.
    assert!(kv_fast.peak > 1.2 * kv_slow.peak);
    // The hold relaxes from the peak, more after the faster press...
    assert!(kv_fast.hold < 0.8 * kv_fast.peak);
    assert!(kv_slow.hold < 0.95 * kv_slow.peak);
    // ...towards the elastic force, whatever the speed.
    assert!((kv_fast.hold - kv_slow.hold).abs() < 0.05 * kv_slow.hold);
    // Elastic tissue: slowly pressed, the hold keeps the peak.
    assert!(el_slow.hold > 0.97 * el_slow.peak, "elastic relaxed");
    // And the rate matters far less without viscosity.
    assert!(el_fast.peak / el_slow.peak < 0.5 * (kv_fast.peak / kv_slow.peak) + 0.5);
}
