//! Contact chatter on a coarse grid: a press-hold-release on a liver dome of
//! 2 cm cells (as coarse as `hapticell demo`'s default phantom) with a 1 cm
//! tool, 1 kHz dynamic ticks, counting touches (contact episodes) and
//! engagements.
//!
//! Without the minimum hold ([`SceneConfig::min_hold_ticks`] = 0) a cell
//! the tool stops is released by its own inertia, pushed back into the tool
//! by the tissue, engaged with a new kick, released again: hundreds of
//! touches in one press, the rendered force switching between 0 and the
//! rate limit. With the default hold the cycle cannot start (see
//! `hapticell_core::haptics::contact`, "Minimum hold").

mod haptics_common;

use hapticell_core::Material;
use hapticell_core::haptics::{HapticScene, SceneConfig};
use haptics_common::{dome, path_z};

struct Counts {
    touches: u64,
    engaged: usize,
    released: usize,
    /// Ticks of the hold (after its first 10 ms) without contact.
    hold_ticks_lost: usize,
    peak_raw_n: f64,
}

/// A press `depth_m` past first contact at `speed_m_s`, a 1 s hold and the
/// way back, with `min_hold_ticks`.
fn press(depth_m: f64, speed_m_s: f64, min_hold_ticks: u32) -> Counts {
    let h = 0.02;
    let (cnn, top) = dome::<f64>(0.1, 0.07, 0.06, h, Material::liver());
    let mut cfg = SceneConfig::new(0.01);
    // `hapticell demo`'s budget.
    cfg.solve.max_iterations = 10;
    cfg.min_hold_ticks = min_hold_ticks;
    let mut scene = HapticScene::new(cnn, cfg).unwrap();
    let z_touch = top[2] + scene.contact_radius_m();
    let start = 0.01;
    let z0 = z_touch + start;
    let t_in = (start + depth_m) / speed_m_s;
    let hold_s = 1.0;
    let keys = [
        (0.0, z0),
        (t_in, z_touch - depth_m),
        (t_in + hold_s, z_touch - depth_m),
        (2.0 * t_in + hold_s, z0),
    ];
    let dt = 1e-3;
    let ticks = ((2.0 * t_in + hold_s + 0.2) / dt).round() as usize;
    let (mut engaged, mut released, mut lost, mut peak) = (0, 0, 0, 0.0f64);
    let mut last_contact = 0;
    for i in 0..ticks {
        let t = (i + 1) as f64 * dt;
        let out = scene.tick([0.0, 0.0, path_z(&keys, t)], dt);
        assert!(out.fault.is_none(), "tick {i}: {out:?}");
        // The tool never pulls, the minimum hold included.
        assert!(
            out.raw_force_n[2] >= 0.0,
            "tick {i}: the tool pulls: {out:?}"
        );
        if !out.contact {
            assert_eq!(out.force_n, [0.0; 3], "tick {i}: no contact but force");
        } else {
            last_contact = i;
        }
        engaged += out.engaged;
        released += out.released;
        peak = peak.max(out.raw_force_n[2]);
        if t > t_in + 0.01 && t < t_in + hold_s && !out.contact {
            lost += 1;
        }
    }
    assert!(
        last_contact + 50 < ticks,
        "the tool must have left the tissue"
    );
    Counts {
        touches: scene.metrics().contacts_started,
        engaged,
        released,
        hold_ticks_lost: lost,
        peak_raw_n: peak,
    }
}

fn report(what: &str, c: &Counts) {
    println!(
        "{what}: {} touches, {} engagements, {} releases, {} hold ticks without contact, raw peak {:.3} N",
        c.touches, c.engaged, c.released, c.hold_ticks_lost, c.peak_raw_n
    );
}

#[test]
fn slow_press_hold_release_touches_once_or_twice() {
    // 1 cm/s, as `hapticell demo` (16 mm in 1.5 s), 6 mm and 12 mm deep.
    for depth in [0.006, 0.012] {
        let c = press(depth, 0.01, SceneConfig::new(0.01).min_hold_ticks);
        report(&format!("1 cm/s, {} mm", depth * 1e3), &c);
        assert!(c.touches >= 1 && c.touches <= 2, "{} touches", c.touches);
        assert!(c.engaged <= 4, "{} engagements", c.engaged);
        assert_eq!(c.hold_ticks_lost, 0, "contact lost during the hold");
        assert!(c.peak_raw_n > 0.05, "the press should be felt");
    }
}

#[test]
fn fast_press_does_not_chatter_and_did_without_the_minimum_hold() {
    // 5 cm/s, 12 mm: the heavy cell that the stopping tool decelerates in
    // one tick separates once (a bounce) and comes back; no cycle.
    let ticks = SceneConfig::new(0.01).min_hold_ticks;
    let with = press(0.012, 0.05, ticks);
    report(&format!("5 cm/s, 12 mm, minimum hold {ticks} ticks"), &with);
    assert!(with.touches <= 4, "{} touches", with.touches);
    assert!(with.engaged <= 8, "{} engagements", with.engaged);
    assert!(
        with.hold_ticks_lost <= 5,
        "{} hold ticks without contact",
        with.hold_ticks_lost
    );
    // The same press with the plain release rule: the cycle this test is
    // here to catch (it must be seen, else the test tests nothing).
    let without = press(0.012, 0.05, 0);
    report("5 cm/s, 12 mm, no minimum hold", &without);
    assert!(
        without.touches > 10,
        "the plain rule no longer chatters ({} touches): revisit the minimum hold",
        without.touches
    );
}
