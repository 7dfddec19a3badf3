//! Continuity: a tool moving at 5 cm/s into and out of a liver at 1 kHz.
//!
//! The rendered force must be exactly zero before contact and after release,
//! and never change by more than the pipeline's documented per-tick bound
//! (`max_force_rate_n_per_s * dt`), contact onset and release included.

mod haptics_common;

use hapticell_core::Material;
use hapticell_core::haptics::{HapticScene, SceneConfig};
use haptics_common::{dome, len, path_z};

#[test]
fn press_and_release_at_5_cm_per_s_is_continuous() {
    let h = 0.005;
    let (cnn, top) = dome::<f64>(0.05, 0.035, 0.025, h, Material::liver());
    let tool_r = 0.01;
    let mut cfg = SceneConfig::new(tool_r);
    cfg.pipeline.ramp_in_s = 0.05;
    cfg.solve.max_iterations = 20;
    let mut scene = HapticScene::new(cnn, cfg).unwrap();
    let r_c = scene.contact_radius_m();
    let dt = 1e-3;
    let v = 0.05;
    let z_touch = top[2] + r_c;
    let z0 = z_touch + 0.005;
    let depth = 0.01;
    let t_in = (z0 - (z_touch - depth)) / v;
    let keys = [
        (0.0, z0),
        (t_in, z_touch - depth),
        (t_in + 0.1, z_touch - depth),
        (2.0 * t_in + 0.1, z0),
    ];
    let bound = scene
        .config()
        .pipeline
        .max_step_n(&scene.config().device, dt);
    let ticks = ((2.0 * t_in + 0.2) / dt).round() as usize;
    let mut last = [0.0; 3];
    let mut max_jump: f64 = 0.0;
    let mut max_raw_jump: f64 = 0.0;
    let mut last_raw = [0.0; 3];
    let mut first_contact = None;
    let mut last_contact = None;
    let mut peak: f64 = 0.0;
    let mut jump_at = 0;
    let mut release_step = 0.0;
    for i in 0..ticks {
        let t = (i + 1) as f64 * dt;
        let z = path_z(&keys, t);
        let out = scene.tick([0.0, 0.0, z], dt);
        assert!(out.fault.is_none());
        // No sticking: the tissue only ever pushes the tool up.
        assert!(
            out.raw_force_n[2] >= 0.0,
            "tick {i}: the tool pulls: {out:?}"
        );
        if out.contact {
            first_contact.get_or_insert(i);
            last_contact = Some(i);
        } else {
            assert_eq!(out.force_n, [0.0; 3], "tick {i}: no contact but force");
        }
        if first_contact.is_none() {
            assert_eq!(out.force_n, [0.0; 3]);
        }
        let jump = len(std::array::from_fn(|a| out.force_n[a] - last[a]));
        if jump > max_jump {
            max_jump = jump;
            jump_at = i;
        }
        if !out.contact && last != [0.0; 3] {
            release_step = jump;
        }
        let raw_jump = len(std::array::from_fn(|a| out.raw_force_n[a] - last_raw[a]));
        max_raw_jump = max_raw_jump.max(raw_jump);
        assert!(
            jump <= bound + 1e-12,
            "tick {i} (t = {t:.3} s): jump {jump} N > {bound} N"
        );
        peak = peak.max(len(out.force_n));
        last = out.force_n;
        last_raw = out.raw_force_n;
    }
    let (first, lastc) = (first_contact.unwrap(), last_contact.unwrap());
    println!(
        "contact ticks {first}..{lastc} of {ticks}; peak {peak:.4} N; largest rendered jump {max_jump:.2e} N per tick \
         at tick {jump_at} (bound {bound} N; the press stops at tick {}); largest raw jump {max_raw_jump:.2e} N; \
         step to zero at release {release_step:.2e} N",
        (t_in / dt).round()
    );
    assert!(peak > 0.05, "the press should be felt: peak {peak} N");
    assert!(lastc < ticks - 10, "the tool must have left the tissue");
    assert_eq!(last, [0.0; 3]);
}
