//! Safety: no force ever exceeds the device maximum, whatever the tissue
//! and pipeline parameters; a NaN anywhere in the model gives zero force on
//! that tick.

mod haptics_common;

use hapticell_core::haptics::{
    CouplingConfig, DeviceSpec, Fault, HapticScene, HoldMode, InjectedFault, MIN_TICK_ITERATIONS,
    SceneConfig, SceneError, StepMode,
};
use hapticell_core::{Cnn, Components, Material, Method, NodeId, Region};
use haptics_common::len;
use proptest::prelude::*;

fn block(mat: Material, h: f64) -> Cnn<f32> {
    hapticell_testkit::block_on_table(h, [6, 6, 3], mat)
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 48, failure_persistence: None, ..ProptestConfig::default() })]

    #[test]
    fn force_never_exceeds_device_maximum(
        log_e in 1.0f64..8.0,
        nu in 0.0f64..0.49,
        log_eta in -1.0f64..4.0,
        viscous in any::<bool>(),
        log_rho in 2.0f64..4.0,
        tool_cells in 1.0f64..3.0,
        depth_cells in 0.0f64..4.0,
        speed_cells_per_tick in 0.01f64..2.0,
        lateral in -1.0f64..1.0,
        touch in any::<bool>(),
        coupled in any::<bool>(),
        log_rate in 0.0f64..6.0,
        ramp in 0.0f64..0.05,
        budget in 1usize..40,
        quasi in any::<bool>(),
        log_dt in -4.0f64..-2.0,
        axis_hold in any::<bool>(),
    ) {
        let h = 0.01;
        let eta = if viscous { 10f64.powf(log_eta) } else { 0.0 };
        let mat = Material::from_young_poisson(10f64.powf(log_e), nu, 10f64.powf(log_rho), eta).unwrap();
        let device = if touch { DeviceSpec::touch() } else { DeviceSpec::falcon() };
        let mut cfg = SceneConfig::new(tool_cells * h);
        cfg.device = device;
        // (A dynamic tick needs MIN_TICK_ITERATIONS; a quasi-static one
        // takes any budget.)
        cfg.solve.max_iterations = if quasi { budget } else { budget.max(MIN_TICK_ITERATIONS.0) };
        cfg.mode = if quasi { StepMode::QuasiStatic } else { StepMode::Dynamic };
        cfg.pipeline.ramp_in_s = ramp;
        cfg.pipeline.max_force_rate_n_per_s = Some(10f64.powf(log_rate));
        cfg.pipeline.coupling = coupled.then(|| CouplingConfig::for_device(&device));
        cfg.hold = if axis_hold { HoldMode::NormalAxis } else { HoldMode::NoSlip };
        let mut scene = HapticScene::new(block(mat, h), cfg).unwrap();
        let dt = 10f64.powf(log_dt);
        let top = 0.03 + scene.contact_radius_m();
        let x = 0.03 + lateral * h;
        let mut z = top + 0.5 * h;
        let bottom = top - depth_cells * h;
        let mut down = true;
        for _ in 0..40 {
            if down {
                z -= speed_cells_per_tick * h;
                if z < bottom { down = false; }
            } else {
                z += speed_cells_per_tick * h;
            }
            let out = scene.tick([x, 0.03, z], dt);
            prop_assert!(out.fault.is_none());
            prop_assert!(len(out.force_n) <= device.max_force_n, "{:?}", out);
            prop_assert!(out.force_n.iter().all(|f| f.is_finite()));
        }
        prop_assert!(scene.metrics().peak_force_n <= device.max_force_n);
    }
}

/// A dynamic tick's budget below the floor that keeps the extrapolated warm
/// start from growing the error is refused (per method), one at the floor
/// is taken, and a quasi-static scene takes a budget of one.
#[test]
fn dynamic_tick_budgets_below_the_floor_are_refused() {
    let (cg, jacobi) = MIN_TICK_ITERATIONS;
    for (method, least) in [(Method::Cg, cg), (Method::Jacobi, jacobi)] {
        for budget in [0, 1, least - 1, least, least + 1] {
            let mut cfg = SceneConfig::new(0.02);
            cfg.solve.method = method;
            cfg.solve.max_iterations = budget;
            let r = HapticScene::new(block(Material::liver(), 0.01), cfg);
            if budget < least {
                match r {
                    Err(SceneError::Config { field, value, .. }) => {
                        assert_eq!(field, "solve.max_iterations");
                        assert_eq!(value, budget as f64);
                    }
                    Err(e) => panic!("{method:?} budget {budget}: wrong error {e}"),
                    Ok(_) => panic!("{method:?} budget {budget} was accepted"),
                }
            } else {
                assert!(r.is_ok(), "{method:?} budget {budget} was refused");
            }
        }
    }
    let mut cfg = SceneConfig::new(0.02);
    cfg.mode = StepMode::QuasiStatic;
    cfg.solve.max_iterations = 1;
    assert!(HapticScene::new(block(Material::liver(), 0.01), cfg).is_ok());
}

fn pressing_scene() -> (HapticScene<f32>, [f64; 3]) {
    let h = 0.01;
    let mut cfg = SceneConfig::new(0.02);
    cfg.pipeline.ramp_in_s = 0.0;
    cfg.pipeline.max_force_rate_n_per_s = Some(1e6);
    let scene = HapticScene::new(block(Material::liver(), h), cfg).unwrap();
    let pos = [0.03, 0.03, 0.03 + scene.contact_radius_m() - 0.008];
    (scene, pos)
}

#[test]
fn nan_anywhere_gives_zero_force_on_that_tick() {
    let cells: Vec<NodeId> = pressing_scene().0.cnn().cells().collect();
    // Every 7th cell, interior, surface and support cells alike, and the
    // three kinds of fault.
    for (k, &node) in cells.iter().enumerate().step_by(7) {
        let (mut scene, pos) = pressing_scene();
        for _ in 0..30 {
            let out = scene.tick(pos, 1e-3);
            assert!(out.fault.is_none());
        }
        assert!(len(scene.tick(pos, 1e-3).force_n) > 0.0);
        // A load on a fully fixed cell is overridden by its constraint and
        // never reaches the model: NaN loads go to cells with a free
        // component.
        let supported = scene.cnn().fixed(node) == Components::ALL;
        let fault = match k % 3 {
            0 => InjectedFault::NanDisplacement(node),
            1 if !supported => InjectedFault::NanLoad(node),
            _ => InjectedFault::NanForce,
        };
        scene.inject_fault(fault);
        let out = scene.tick(pos, 1e-3);
        assert_eq!(out.force_n, [0.0; 3], "{fault:?}: {out:?}");
        assert!(out.fault.is_some(), "{fault:?}");
        // Latched until reset.
        let out = scene.tick(pos, 1e-3);
        assert_eq!(out.force_n, [0.0; 3]);
        assert!(matches!(
            out.fault,
            Some(Fault::NonFiniteState | Fault::NonFiniteForce)
        ));
        if matches!(fault, InjectedFault::NanLoad(_)) {
            scene.cnn_mut().set_force(node, [0.0; 3]);
        }
        scene.reset();
        let mut f = 0.0;
        for _ in 0..30 {
            let out = scene.tick(pos, 1e-3);
            assert!(out.fault.is_none(), "after reset: {out:?}");
            f = len(out.force_n);
        }
        assert!(f > 0.0 && f.is_finite(), "force resumes after reset");
        assert!(scene.cnn().is_finite());
    }
}

#[test]
fn bad_input_gives_zero_force_without_latching() {
    let (mut scene, pos) = pressing_scene();
    for _ in 0..20 {
        scene.tick(pos, 1e-3);
    }
    let out = scene.tick([f64::NAN, 0.0, 0.0], 1e-3);
    assert_eq!(
        (out.force_n, out.fault),
        ([0.0; 3], Some(Fault::NonFiniteInput))
    );
    let out = scene.tick(pos, 0.0);
    assert_eq!(
        (out.force_n, out.fault),
        ([0.0; 3], Some(Fault::NonFiniteInput))
    );
    let out = scene.tick(pos, 1e-3);
    assert!(out.fault.is_none() && len(out.force_n) > 0.0);
}

#[test]
fn scenario_supports_survive_contact() {
    // The tool pushes right down to the fixed base and back: the base keeps
    // all its components fixed at zero, rollers keep theirs.
    let h = 0.01;
    let mut cnn = block(Material::liver(), h);
    let side = Region::Box {
        min: [-1.0, -1.0, 0.005],
        max: [1e-9, 1.0, 1.0],
    };
    let rollers = cnn.cells_in(&side);
    for &n in &rollers {
        cnn.fix(n, Components::X, [0.0; 3]);
    }
    let mut scene = HapticScene::new(cnn, SceneConfig::new(0.015)).unwrap();
    let r_c = scene.contact_radius_m();
    for i in 0..300 {
        let t = i as f64 / 300.0;
        let z = 0.03 + r_c - 0.035 * (std::f64::consts::PI * t).sin();
        let out = scene.tick([0.005, 0.03, z], 1e-3);
        assert!(out.fault.is_none());
    }
    let cnn = scene.cnn();
    for n in cnn.cells() {
        let p = cnn.position(n);
        if p[2] < 1e-9 {
            assert_eq!(cnn.fixed(n), Components::ALL);
            assert_eq!(cnn.displacement(n), [0.0; 3]);
        }
    }
    for &n in &rollers {
        assert!(cnn.fixed(n).has(0), "roller lost");
        assert_eq!(cnn.displacement(n)[0], 0.0);
    }
}
