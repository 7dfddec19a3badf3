//! The haptic scene on the worker pool: two threads give bit-identical
//! ticks to one (fixed chunks, reductions in chunk order), and steady-state
//! ticks on the pool allocate nothing on any thread.
//!
//! One test function: the counting allocator counts every thread while it
//! is on, so nothing else may run in this binary meanwhile.

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};

use hapticell_core::Material;
use hapticell_core::haptics::{HapticScene, SceneConfig};
use hapticell_rt::device::DeviceInput;
use hapticell_rt::scene::SceneSim;
use hapticell_rt::sim::{SimOutput, Simulation};

struct Counting;

static ON: AtomicBool = AtomicBool::new(false);
static COUNT: AtomicU64 = AtomicU64::new(0);

// SAFETY: forwards to the system allocator unchanged; counting touches only
// atomics.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        if ON.load(Ordering::Relaxed) {
            COUNT.fetch_add(1, Ordering::Relaxed);
        }
        // SAFETY: same contract as ours.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: same contract as ours.
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        if ON.load(Ordering::Relaxed) {
            COUNT.fetch_add(1, Ordering::Relaxed);
        }
        // SAFETY: same contract as ours.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

/// A 12 x 10 x 5 cm box of liver (5 mm cubes: 4,000+ nodes, several
/// chunks), f32, bottom fixed.
fn scene(threads: usize) -> SceneSim<f32> {
    let cnn = hapticell_testkit::block_on_table::<f32>(0.005, [24, 20, 10], Material::liver());
    assert!(cnn.plan().chunks() > 2, "{} chunks", cnn.plan().chunks());
    let scene = HapticScene::new(cnn, SceneConfig::new(0.01)).unwrap();
    SceneSim::with_threads(scene, "box", threads).unwrap()
}

/// The tool above the top (z = 5 cm), pressing 4 mm in over the first 150
/// ticks, then holding.
fn input(k: usize) -> DeviceInput {
    let depth = 0.004 * (k.min(150) as f64 / 150.0);
    DeviceInput {
        position_m: [0.06, 0.05, 0.05 + 0.01 + 0.0025 - depth],
        ..DeviceInput::default()
    }
}

#[test]
fn two_threads_tick_like_one_and_allocate_nothing() {
    let mut one = scene(1);
    let mut two = scene(2);
    assert_eq!((one.threads(), two.threads()), (1, 2));
    let mut outs: Vec<(SimOutput, SimOutput)> = Vec::with_capacity(400);
    for k in 0..300 {
        if k == 100 {
            ON.store(true, Ordering::SeqCst);
        }
        let a = one.tick(&input(k), 1e-3);
        let b = two.tick(&input(k), 1e-3);
        outs.push((a, b));
    }
    ON.store(false, Ordering::SeqCst);
    let allocs = COUNT.load(Ordering::SeqCst);
    assert!(outs.iter().any(|(a, _)| a.contact && a.force_n[2] > 0.0));
    for (k, (a, b)) in outs.iter().enumerate() {
        assert_eq!(
            a.force_n.map(f64::to_bits),
            b.force_n.map(f64::to_bits),
            "tick {k}: {a:?} vs {b:?}"
        );
        assert_eq!(a.contact, b.contact);
    }
    assert_eq!(allocs, 0, "steady-state ticks allocated {allocs} times");
}
