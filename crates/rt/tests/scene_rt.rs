//! The real haptic scene (a CNN box pressed by a sphere) inside the real
//! loop: force comes back, steady-state ticks allocate nothing, a
//! recorded run replays bit for bit, and the stage times are reported.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::atomic::{AtomicU64, Ordering};

use hapticell_core::Material;
use hapticell_core::haptics::{HapticScene, SceneConfig, Stage};
use hapticell_rt::clock::{PinPolicy, RtPolicy};
use hapticell_rt::device::{ScriptedDevice, Trajectory};
use hapticell_rt::record::{Recording, replay};
use hapticell_rt::runtime::{self, RunConfig, ThreadEvent};
use hapticell_rt::scene::SceneSim;

struct Counting;
static BYTES: AtomicU64 = AtomicU64::new(0);
thread_local! {
    static ON: Cell<bool> = const { Cell::new(false) };
}
// SAFETY: forwards to the system allocator; counting touches only an
// atomic and a const thread-local.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        if ON.with(|c| c.get()) {
            BYTES.fetch_add(l.size() as u64, Ordering::Relaxed);
        }
        // SAFETY: same contract.
        unsafe { System.alloc(l) }
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        // SAFETY: same contract.
        unsafe { System.dealloc(p, l) }
    }
    unsafe fn realloc(&self, p: *mut u8, l: Layout, n: usize) -> *mut u8 {
        if ON.with(|c| c.get()) {
            BYTES.fetch_add(n as u64, Ordering::Relaxed);
        }
        // SAFETY: same contract.
        unsafe { System.realloc(p, l, n) }
    }
}
#[global_allocator]
static GLOBAL: Counting = Counting;

fn hook(e: ThreadEvent) {
    match e {
        ThreadEvent::WarmedUp => ON.with(|c| c.set(true)),
        ThreadEvent::Stopping => ON.with(|c| c.set(false)),
        ThreadEvent::Started => {}
    }
}

/// An 8 x 8 x 4 cm box of liver (1 cm cubes), bottom fixed.
fn scene() -> SceneSim<f64> {
    let cnn = hapticell_testkit::block_on_table::<f64>(0.01, [8, 8, 4], Material::liver());
    SceneSim::new(
        HapticScene::new(cnn, SceneConfig::new(0.01)).unwrap(),
        "box",
    )
}

fn device() -> ScriptedDevice {
    // Above the top (z = 4 cm; contact at 4 + 1 + 0.5 cm), down 6 mm, back.
    let t = Trajectory::parse(
        "0,0.04,0.04,0.06\n0.3,0.04,0.04,0.049\n0.5,0.04,0.04,0.049\n0.8,0.04,0.04,0.06\n",
    )
    .unwrap();
    let spec = SceneConfig::new(0.01).device;
    ScriptedDevice::new(t, spec, "press")
}

#[test]
fn scene_in_the_loop_allocates_nothing_and_replays_exactly() {
    let dir = std::env::temp_dir().join(format!("hc-scene-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let sc = scene();
    let nodes = 9 * 9 * 5;
    assert_eq!(hapticell_rt::Simulation::nodes(&sc), nodes);
    let cfg = RunConfig {
        rate_hz: 1000.0,
        duration_s: Some(0.8),
        force_csv: Some(dir.join("force.csv")),
        record: Some(dir.join("s.hcrec")),
        field_every: 20,
        thread_hook: Some(hook),
        rt: RtPolicy {
            lock_memory: false,
            pin: PinPolicy::Off,
            ..RtPolicy::default()
        },
        ..RunConfig::default()
    };
    let run = runtime::start(Box::new(sc), Box::new(device()), cfg).unwrap();
    let (report, _) = run.join().unwrap();
    assert_eq!(
        BYTES.load(Ordering::Relaxed),
        0,
        "steady-state ticks allocated"
    );
    assert_eq!(report.nodes, nodes);
    assert!(
        report.max_force_n > 0.02,
        "the press was felt: {}",
        report.max_force_n
    );
    let rec = Recording::read(&dir.join("s.hcrec")).unwrap();
    let (_, replayed) = replay(Box::new(scene()), &rec, Vec::new()).unwrap();
    let original = std::fs::read(dir.join("force.csv")).unwrap();
    assert!(original == replayed, "replay differs");
    std::fs::remove_dir_all(&dir).unwrap();
}

/// The scene's stage timers reach the run report: per-stage percentiles
/// inside the tick's compute time, in `stats.json` as `stages_us`; a
/// simulation without stage timers has none.
#[test]
fn stage_times_are_reported_inside_the_compute_time() {
    let cfg = || RunConfig {
        rate_hz: 1000.0,
        duration_s: Some(0.4),
        rt: RtPolicy {
            fifo_priority: None,
            lock_memory: false,
            pin: PinPolicy::Off,
        },
        ..RunConfig::default()
    };
    let run = runtime::start(Box::new(scene()), Box::new(device()), cfg()).unwrap();
    let (report, _) = run.join().unwrap();
    let st = report.stages_us.expect("the scene times its stages");
    let c = report.compute_us;
    let mut mean_sum = 0.0;
    for stage in Stage::ALL {
        let p = st.get(stage);
        assert!(
            0.0 <= p.p50 && p.p50 <= p.p99 && p.p99 <= p.max,
            "{stage:?}: {p:?}"
        );
        // Each stage of a tick lies inside that tick's compute window
        // (same monotonic clock; maxima are exact).
        assert!(
            p.max <= c.max,
            "{stage:?} max {} > compute max {}",
            p.max,
            c.max
        );
        mean_sum += p.mean;
    }
    // Means are exact and add up: the stages fit in the tick on average.
    assert!(mean_sum <= c.mean * (1.0 + 1e-9), "{mean_sum} > {}", c.mean);
    assert!(st.step.max > 0.0, "{st:?}");
    let v = serde_json::to_value(&report).unwrap();
    for name in ["read", "collide", "step", "react", "render"] {
        for k in ["p50", "p99", "max"] {
            assert!(v["stages_us"][name][k].is_number(), "{name}.{k}: {v}");
        }
    }

    let wall = hapticell_rt::sim::SpringWall::new(0.0, 500.0);
    let run = runtime::start(Box::new(wall), Box::new(device()), cfg()).unwrap();
    let (report, _) = run.join().unwrap();
    assert!(report.stages_us.is_none());
    let v = serde_json::to_value(&report).unwrap();
    assert!(v.get("stages_us").is_none(), "{v}");
}
