//! The two loops on their threads: the haptic side renders the physics
//! thread's contact models; a stalled physics ramps the force to zero
//! within the configured timeout; a reset reaches the physics.

mod common;

use hapticell_rt::device::DeviceInput;
use hapticell_rt::safety::{EventKind, FLAG_DEVICE_OK, SafetyConfig, TickInput, TickLogic};
use hapticell_rt::sim::Simulation;
use hapticell_rt::two_loop::{TwoLoopConfig, TwoLoopSim};

const DT: f64 = 1e-3;

fn input(tick: u64, p: [f64; 3]) -> TickInput {
    TickInput {
        tick,
        device: DeviceInput {
            position_m: p,
            ..DeviceInput::default()
        },
        flags: FLAG_DEVICE_OK,
    }
}

/// Ticks the safety stage over the two loops, a millisecond of wall time
/// per tick so the physics thread runs beside it, with the tool `depth`
/// below first contact, until `until` says stop (or `limit` ticks).
fn drive(
    logic: &mut TickLogic,
    at: [f64; 3],
    from: u64,
    limit: u64,
    mut until: impl FnMut(u64, [f64; 3], u32) -> bool,
) -> u64 {
    for k in from..from + limit {
        let o = logic.step(&input(k, at));
        if until(k, o.force_n, o.events) {
            return k;
        }
        std::thread::sleep(std::time::Duration::from_millis(1));
    }
    panic!("no end after {limit} ticks from {from}");
}

#[test]
fn a_stalled_physics_ramps_the_force_to_zero_within_its_timeout() {
    let (scene, top) = common::pressed_block();
    let config = TwoLoopConfig {
        stall_timeout_s: 0.05,
        ..TwoLoopConfig::default()
    };
    let sim = TwoLoopSim::start(scene, "block", config, DT).unwrap();
    let control = sim.control();
    let safety = SafetyConfig::default();
    let mut logic = TickLogic::new(Box::new(sim), safety, DT);
    let press = [top[0], top[1], top[2] - 0.003];
    // Pressed 3 mm: a force builds up and the ramp-in completes.
    let k0 = drive(&mut logic, press, 0, 20_000, |k, f, _| {
        f[2] > 0.01 && k as f64 * DT > safety.ramp_in_s
    });
    // Stall the physics: the pause takes hold after the step in flight,
    // so the last model may come up to one period late.
    control.pause(true);
    let period_ticks = (config.max_period_s / DT).ceil() as u64;
    let stall_ticks = (config.stall_timeout_s / DT).ceil() as u64;
    let ramp_ticks = (safety.ramp_out_s / DT).ceil() as u64;
    let mut stalled_at = None;
    let zero_by = k0 + period_ticks + stall_ticks + ramp_ticks + 2;
    let mut last = [0.0; 3];
    drive(
        &mut logic,
        press,
        k0 + 1,
        zero_by - k0 + 200,
        |k, f, events| {
            if events & EventKind::PhysicsStalled.bit() != 0 {
                stalled_at = Some(k);
            }
            if k >= zero_by {
                assert_eq!(f, [0.0; 3], "force at tick {k}, {} after the stall", k - k0);
            }
            last = f;
            k >= zero_by + 100
        },
    );
    let s = stalled_at.expect("a physics_stalled event");
    assert!(s > k0 + stall_ticks, "stalled at {s}, paused at {k0}");
    assert_eq!(last, [0.0; 3]);
    // The physics resumes: the force comes back (ramping in).
    control.pause(false);
    let mut back = false;
    drive(&mut logic, press, zero_by + 201, 20_000, |_, f, events| {
        back |= events & EventKind::PhysicsBack.bit() != 0;
        back && f[2] > 0.005
    });
}

#[test]
fn the_physics_steps_beside_the_ticks_and_a_reset_reaches_it() {
    let (scene, top) = common::pressed_block();
    let mut sim = TwoLoopSim::start(scene, "block", TwoLoopConfig::default(), DT).unwrap();
    let press = [top[0], top[1], top[2] - 0.003];
    let mut f = [0.0; 3];
    let mut k = 0u64;
    while f[2] <= 0.01 {
        f = sim.tick(&input(k, press).device, DT).force_n;
        k += 1;
        assert!(k < 20_000, "no force after {k} ticks");
        std::thread::sleep(std::time::Duration::from_millis(1));
    }
    // The field the physics published is the pressed state.
    let mut field = vec![0.0f32; sim.field_len()];
    sim.write_field(&mut field);
    assert!(field.iter().any(|u| u.abs() > 1e-4), "a deformed field");
    // A reset: zero force at once, and models of the old epoch ignored.
    sim.reset();
    let o = sim.tick(&input(k, press).device, DT);
    assert_eq!(o.force_n, [0.0; 3]);
    let ages = sim.model_age_ticks().expect("model ages");
    assert!(ages.max >= ages.p50);
    let report = sim.physics_report().expect("a physics report");
    assert!(report.steps > 0 && report.rate_hz > 0.0, "{report:?}");
}
