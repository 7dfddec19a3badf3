//! Tick cost of the haptic scene on a ~50,000-node f32 box: the reference
//! kernels, the fast kernels on one thread and on the worker pool with two.
//!
//! `cargo run --release -p hapticell-rt --example tick_threads [TICKS [CASE]]`
//! (`CASE`: `reference`, `fast1` or `fast2`; all three by default)
//!
//! Prints the median, p99 and max wall time of a tick (collision, contact,
//! one implicit step with up to 25 CG iterations, force) for each case,
//! measured one after the other in the same run, and the machine's load
//! average before and after (the numbers are only as quiet as the machine).

use std::time::Instant;

use hapticell_core::haptics::{HapticScene, SceneConfig};
use hapticell_core::{Cnn, CnnParams, Components, Grid, Material, Region};
use hapticell_rt::device::DeviceInput;
use hapticell_rt::scene::SceneSim;
use hapticell_rt::sim::Simulation;

fn scene(threads: usize, fast: bool) -> SceneSim<f32> {
    // 46 x 46 x 22 cubes of 4 mm: 47 * 47 * 23 = 50,807 nodes.
    let grid = Grid::new_box([0.0; 3], 0.004, [46, 46, 22], Material::liver()).unwrap();
    let mut cnn = Cnn::<f32>::new(grid, CnnParams::default()).unwrap();
    for n in cnn.cells_in(&Region::Box {
        min: [-1.0; 3],
        max: [1.0, 1.0, 0.0],
    }) {
        cnn.fix(n, Components::ALL, [0.0; 3]);
    }
    cnn.set_fast(fast);
    let scene = HapticScene::new(cnn, SceneConfig::new(0.01)).unwrap();
    SceneSim::with_threads(scene, "box", threads).unwrap()
}

fn load() -> String {
    std::fs::read_to_string("/proc/loadavg").unwrap_or_default()
}

fn main() {
    let ticks: usize = std::env::args()
        .nth(1)
        .and_then(|s| s.parse().ok())
        .unwrap_or(300);
    let only = std::env::args().nth(2);
    println!("load before: {}", load().trim());
    for (key, name, threads, fast) in [
        ("reference", "reference, 1 thread", 1, false),
        ("fast1", "fast, 1 thread", 1, true),
        ("fast2", "fast, 2 threads", 2, true),
    ] {
        if only.as_deref().is_some_and(|o| o != key) {
            continue;
        }
        let mut s = scene(threads, fast);
        let top = 0.088;
        let mut us = Vec::with_capacity(ticks);
        let mut force = 0.0;
        for k in 0..ticks {
            let depth = 0.004 * (k.min(ticks / 2) as f64 / (ticks / 2) as f64);
            let input = DeviceInput {
                position_m: [0.092, 0.092, top + 0.01 + 0.002 - depth],
                ..DeviceInput::default()
            };
            let t0 = Instant::now();
            let o = s.tick(&input, 1e-3);
            us.push(t0.elapsed().as_secs_f64() * 1e6);
            force = o.force_n[2];
        }
        us.sort_by(f64::total_cmp);
        let q = |p: f64| us[((us.len() - 1) as f64 * p) as usize];
        println!(
            "{name}: {} nodes, tick median {:.0} us, p99 {:.0} us, max {:.0} us (force {force:.3} N)",
            s.nodes(),
            q(0.5),
            q(0.99),
            q(1.0)
        );
    }
    println!("load after: {}", load().trim());
}
