//! Collision + contact + force per tick (the network not stepped), for
//! tools of radius 2, 5 and 10 h on boxes of about 1e4 and 1e6 nodes: the
//! cost should depend on the tool, not on the model's size.
//!
//! `cargo bench -p hapticell-core --bench haptics`

use std::hint::black_box;

use criterion::{Criterion, criterion_group, criterion_main};
use hapticell_core::haptics::{HapticScene, SceneConfig};
use hapticell_core::{Cnn, CnnParams, Components, Grid, Material, Region};

fn scene(cubes: usize, tool_cells: f64) -> (HapticScene<f32>, [f64; 3], f64) {
    let h = 0.002;
    let grid = Grid::new_box([0.0; 3], h, [cubes, cubes, cubes], Material::liver()).unwrap();
    let mut cnn = Cnn::<f32>::new(grid, CnnParams::default()).unwrap();
    for n in cnn.cells_in(&Region::Box {
        min: [-1.0; 3],
        max: [1.0, 1.0, 1e-9],
    }) {
        cnn.fix(n, Components::ALL, [0.0; 3]);
    }
    let r = tool_cells * h;
    let scene = HapticScene::new(cnn, SceneConfig::new(r)).unwrap();
    let side = cubes as f64 * h;
    let top = [side / 2.0, side / 2.0, side + scene.contact_radius_m()];
    (scene, top, r)
}

fn bench(c: &mut Criterion) {
    let mut group = c.benchmark_group("haptics_contact_tick");
    group.sample_size(30);
    // 21^3 cubes = 10,648 nodes; 99^3 cubes = 1,000,000 nodes.
    for cubes in [21usize, 99] {
        let nodes = (cubes + 1).pow(3);
        for tool in [2.0, 5.0, 10.0] {
            let (mut s, top, r) = scene(cubes, tool);
            let mut i = 0u64;
            group.bench_function(format!("nodes={nodes}/tool={tool}h"), |b| {
                b.iter(|| {
                    // Oscillate between 0 and r/2 deep and sideways by r/4,
                    // so cells are engaged, carried and released.
                    i += 1;
                    let ph = (i % 64) as f64 / 64.0 * std::f64::consts::TAU;
                    let p = [
                        top[0] + 0.25 * r * ph.cos(),
                        top[1],
                        top[2] - 0.25 * r * (1.0 - ph.sin()),
                    ];
                    black_box(s.tick_without_physics(black_box(p), 1e-3))
                })
            });
            let out = s.tick_without_physics([top[0], top[1], top[2] - 0.25 * r], 1e-3);
            println!(
                "nodes {nodes}, tool {tool} h: {} held, {} surface cells visited",
                out.contacts, out.visited
            );
        }
    }
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
