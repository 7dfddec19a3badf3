//! Cost of one haptic-scene tick on boxes of growing size (f64 and f32),
//! outside the loop: `cargo run --release -p hapticell-rt --example tick_cost`.

use std::time::Instant;

use hapticell_core::haptics::{HapticScene, SceneConfig};
use hapticell_core::{Cnn, CnnParams, Components, Grid, Material, Real, Region};

fn cost<T: Real>(n: usize) -> (usize, f64, f64) {
    let h = 0.01;
    let grid = Grid::new_box([0.0; 3], h, [n, n, n / 2], Material::liver()).unwrap();
    let mut cnn = Cnn::<T>::new(grid, CnnParams::default()).unwrap();
    for c in cnn.cells_in(&Region::Box {
        min: [-1.0; 3],
        max: [1.0, 1.0, 0.0],
    }) {
        cnn.fix(c, Components::ALL, [0.0; 3]);
    }
    let nodes = cnn.cell_count();
    let mut s = HapticScene::new(cnn, SceneConfig::new(0.01)).unwrap();
    let mid = n as f64 * h / 2.0;
    let top = (n / 2) as f64 * h + 0.015;
    let mut ts = Vec::new();
    for k in 0..600 {
        let z = top - 0.004 * (k as f64 / 300.0).min(1.0);
        let t0 = Instant::now();
        std::hint::black_box(s.tick([mid, mid, z], 1e-3));
        ts.push(t0.elapsed().as_secs_f64() * 1e6);
    }
    ts.sort_by(f64::total_cmp);
    (nodes, ts[ts.len() / 2], ts[ts.len() * 99 / 100])
}

fn main() {
    for n in [8, 10, 14, 20, 28] {
        let (nodes, p50, p99) = cost::<f64>(n);
        let (_, q50, q99) = cost::<f32>(n);
        println!(
            "{nodes:>7} nodes  f64 p50 {p50:>8.1} us p99 {p99:>8.1} us   f32 p50 {q50:>8.1} us p99 {q99:>8.1} us"
        );
    }
}
