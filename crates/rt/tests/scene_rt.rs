//! The real haptic scene (a CNN box pressed by a sphere) inside the real
//! loop: force comes back, steady-state ticks allocate nothing, and a
//! recorded run replays bit for bit.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::atomic::{AtomicU64, Ordering};

use hapticell_core::haptics::{HapticScene, SceneConfig};
use hapticell_core::{Cnn, CnnParams, Components, Grid, Material, Region};
use hapticell_rt::clock::{PinPolicy, RtPolicy};
use hapticell_rt::device::{ScriptedDevice, Trajectory};
use hapticell_rt::record::{Recording, replay};
use hapticell_rt::runtime::{self, RunConfig, ThreadEvent};
use hapticell_rt::scene::{SceneSim, spec_from_core};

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
    let grid = Grid::new_box([0.0; 3], 0.01, [8, 8, 4], Material::liver()).unwrap();
    let mut cnn = Cnn::<f64>::new(grid, CnnParams::default()).unwrap();
    for n in cnn.cells_in(&Region::Box {
        min: [-1.0; 3],
        max: [1.0, 1.0, 0.0],
    }) {
        cnn.fix(n, Components::ALL, [0.0; 3]);
    }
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
    let spec = spec_from_core(&SceneConfig::new(0.01).device);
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
