//! A steady-state haptic tick allocates nothing (a counting allocator).

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicUsize, Ordering};

use hapticell_core::Material;
use hapticell_core::haptics::{HapticScene, InjectedFault, SceneConfig};

struct Counting;

static ALLOCS: AtomicUsize = AtomicUsize::new(0);

// SAFETY: forwards to the system allocator unchanged; only counts calls.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        ALLOCS.fetch_add(1, Ordering::Relaxed);
        // SAFETY: same layout contract as the caller's.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: `ptr` came from `System.alloc` with this layout.
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        ALLOCS.fetch_add(1, Ordering::Relaxed);
        // SAFETY: same contract as the caller's.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

#[test]
fn ticks_allocate_nothing() {
    let h = 0.006;
    let cnn = hapticell_testkit::block_on_table::<f32>(h, [10, 10, 5], Material::liver());
    let mut cfg = SceneConfig::new(0.01);
    cfg.solve.max_iterations = 10;
    let mut scene = HapticScene::new(cnn, cfg).unwrap();
    let top = 0.03 + scene.contact_radius_m();
    let path = |i: usize| {
        let t = i as f64 * 1e-3;
        [
            0.03 + 0.005 * (20.0 * t).sin(),
            0.03,
            top + 0.004 - 0.01 * (12.0 * t).sin().abs(),
        ]
    };
    // Warm up: first contact, first release, the solver's first steps.
    for i in 0..400 {
        scene.tick(path(i), 1e-3);
    }
    let before = ALLOCS.load(Ordering::Relaxed);
    let mut contact_ticks = 0;
    for i in 400..800 {
        let out = scene.tick(path(i), 1e-3);
        contact_ticks += out.contact as usize;
    }
    // A fault and a reset, also without allocating.
    let first = scene.cnn().cells().next().unwrap();
    scene.inject_fault(InjectedFault::NanDisplacement(first));
    scene.tick(path(800), 1e-3);
    scene.reset();
    scene.tick(path(801), 1e-3);
    let after = ALLOCS.load(Ordering::Relaxed);
    assert!(contact_ticks > 50, "the path must touch: {contact_ticks}");
    assert_eq!(after - before, 0, "allocations in steady-state ticks");
}
