//! The stage timers of the haptic tick: each stage that runs is timed once
//! (checked exactly with a fake clock), the stages fit inside the tick's
//! own time, a tick without physics has no step, and a faulted tick
//! reports the stages that ran. No speed is asserted.

use std::cell::Cell;
use std::time::Instant;

use hapticell_core::Material;
use hapticell_core::haptics::{
    Fault, HapticScene, InjectedFault, SceneConfig, Stage, StageClock, StageTimes,
};

/// An 8 x 8 x 4 cm box of liver (1 cm cubes), bottom fixed, 1 cm tool.
fn scene() -> HapticScene<f64> {
    let cnn = hapticell_testkit::block_on_table::<f64>(0.01, [8, 8, 4], Material::liver());
    HapticScene::new(cnn, SceneConfig::new(0.01)).unwrap()
}

/// Tool centre 3 mm into the top (z = 4 cm, contact at 4 + 1 + 0.5 cm),
/// reached over the first 100 ticks.
fn press(i: usize) -> [f64; 3] {
    let depth = 0.003 * (i as f64 / 100.0).min(1.0);
    [0.04, 0.04, 0.055 - depth]
}

thread_local! {
    static FAKE_NS: Cell<u64> = const { Cell::new(0) };
}

/// A fake clock: every read advances it by 1 ns, so every stage that runs
/// reads exactly 1 ns per timer around it (thread-local: tests run in
/// parallel).
fn fake_now() -> u64 {
    FAKE_NS.with(|c| {
        let t = c.get();
        c.set(t + 1);
        t
    })
}

fn times(read: u64, collide: u64, step: u64, react: u64, render: u64) -> StageTimes {
    StageTimes {
        read_ns: read,
        collide_ns: collide,
        step_ns: step,
        react_ns: react,
        render_ns: render,
    }
}

#[test]
fn each_stage_that_runs_is_timed_once() {
    let mut s = scene();
    s.set_stage_clock(StageClock::Custom(fake_now));
    let mut touched = false;
    for i in 0..150 {
        let out = s.tick(press(i), 1e-3);
        touched |= out.contact;
        assert_eq!(out.stage_times, times(1, 1, 1, 1, 1), "tick {i}");
    }
    assert!(touched, "the press must touch");
    // Without physics: no step; moving the held cells is a second collide
    // timer.
    let out = s.tick_without_physics(press(150), 1e-3);
    assert!(out.contact);
    assert_eq!(out.stage_times, times(1, 2, 0, 1, 1));

    // A NaN force: read, collide, step and react ran, no render.
    s.inject_fault(InjectedFault::NanForce);
    let out = s.tick(press(151), 1e-3);
    assert_eq!(out.fault, Some(Fault::NonFiniteForce));
    assert_eq!(out.stage_times, times(1, 1, 1, 1, 0));
    // Latched: nothing ran.
    let out = s.tick(press(152), 1e-3);
    assert_eq!(out.fault, Some(Fault::NonFiniteForce));
    assert_eq!(out.stage_times, StageTimes::default());
    s.reset();

    // A NaN state: the step ran and faulted, react and render did not.
    let first = s.cnn().cells().next().unwrap();
    s.inject_fault(InjectedFault::NanDisplacement(first));
    let out = s.tick(press(0), 1e-3);
    assert_eq!(out.fault, Some(Fault::NonFiniteState));
    assert_eq!(out.stage_times, times(1, 1, 1, 0, 0));
    s.reset();

    // Bad input: refused before any stage.
    let out = s.tick([f64::NAN; 3], 1e-3);
    assert_eq!(out.fault, Some(Fault::NonFiniteInput));
    assert_eq!(out.stage_times, StageTimes::default());
}

#[test]
fn stages_fit_inside_the_tick() {
    let mut s = scene();
    let mut sum = StageTimes::default();
    let mut contact_ticks = 0;
    for i in 0..200 {
        let t = Instant::now();
        let out = s.tick(press(i), 1e-3);
        let tick_ns = t.elapsed().as_nanos() as u64;
        contact_ticks += usize::from(out.contact);
        let st = out.stage_times;
        // Every stage lies inside the outer measurement and they do not
        // overlap; 1 us of slack for rounding.
        assert!(
            st.total_ns() <= tick_ns + 1_000,
            "tick {i}: stages {st:?} sum to {} ns, the tick took {tick_ns} ns",
            st.total_ns()
        );
        for stage in Stage::ALL {
            *sum.get_mut(stage) += st.get(stage);
        }
    }
    assert!(contact_ticks > 50, "{contact_ticks}");
    // The step ran on every tick: time was measured.
    assert!(sum.step_ns > 0, "{sum:?}");
    assert!(sum.collide_ns > 0, "{sum:?}");

    // The clock can be switched off: zeros, same physics.
    let mut a = scene();
    let mut b = scene();
    b.set_stage_clock(StageClock::Off);
    for i in 0..120 {
        let (oa, ob) = (a.tick(press(i), 1e-3), b.tick(press(i), 1e-3));
        assert_eq!(ob.stage_times, StageTimes::default());
        assert_eq!(oa.force_n, ob.force_n, "tick {i}: timing changed the force");
    }
}

#[test]
fn a_tick_without_physics_has_no_step() {
    let mut s = scene();
    let mut collide_ns = 0;
    let mut contact_ticks = 0;
    for i in 0..150 {
        let t = Instant::now();
        let out = s.tick_without_physics(press(i), 1e-3);
        let tick_ns = t.elapsed().as_nanos() as u64;
        contact_ticks += usize::from(out.contact);
        assert_eq!(out.stage_times.step_ns, 0, "tick {i}");
        assert!(out.stage_times.total_ns() <= tick_ns + 1_000, "tick {i}");
        collide_ns += out.stage_times.collide_ns;
    }
    assert!(contact_ticks > 50, "{contact_ticks}");
    assert!(collide_ns > 0);
}
