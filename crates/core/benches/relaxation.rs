//! Relaxation throughput of the plain CNN: node-sweeps per second.
//!
//! One sweep is one residual `b - K u` plus the cell update with output
//! saturation over every cell ([`hapticell_core::kernel::sweep_range`]),
//! double-buffered. Criterion's "elements" are cells, so its throughput is
//! node-sweeps per second.
//!
//! Boxes of about 1e3, 1e4, 1e5 and 1e6 nodes (hex templates, liver,
//! bottom fixed, top pressed), f32 (the real-time precision) and f64, on
//! one thread and on two. Two threads split the cell list into contiguous
//! halves; since cells are sorted by padded index, each half writes a
//! contiguous range of the output (`split_at_mut`, no `unsafe`). The two
//! workers are spawned per sweep with `std::thread::scope`, so the
//! two-thread numbers include a spawn and join (tens of microseconds) per
//! sweep: that dominates small boxes and is an upper bound on the cost a
//! persistent worker pool would pay.
//!
//! Run: `cargo bench -p hapticell-core --bench relaxation`.

use std::hint::black_box;
use std::time::Duration;

use criterion::{
    BenchmarkId, Criterion, SamplingMode, Throughput, criterion_group, criterion_main,
};
use hapticell_core::field::Field3;
use hapticell_core::kernel::{Sweep, sweep_range};
use hapticell_core::{Cnn, CnnParams, Components, Grid, Material, Real, Region};

/// A box of `n^3` cubes, `(n + 1)^3` nodes, bottom fixed, top pressed.
fn model<T: Real>(n: usize) -> Cnn<T> {
    let h = 0.002;
    let grid = Grid::new_box([0.0; 3], h, [n, n, n], Material::liver()).unwrap();
    let mut cnn = Cnn::<T>::new(grid, CnnParams::default()).unwrap();
    let top = n as f64 * h;
    let bottom = Region::Box {
        min: [-1.0; 3],
        max: [1.0, 1.0, 1e-9],
    };
    for c in cnn.cells_in(&bottom) {
        cnn.fix(c, Components::ALL, [0.0; 3]);
    }
    let face = Region::Box {
        min: [-1.0, -1.0, top - 1e-9],
        max: [1.0, 1.0, top + 1e-9],
    };
    let (forces, _) = cnn.traction_forces(&face, [0.0, 0.0, -100.0]);
    for (c, f) in forces {
        cnn.add_force(c, f);
    }
    cnn
}

fn one_thread<T: Real>(s: &Sweep<'_, T>, u: &Field3<T>, out: &mut Field3<T>) -> f64 {
    sweep_range(s, u, out.slice_mut())
}

fn two_threads<T: Real>(
    s: &Sweep<'_, T>,
    cells: &[u32],
    u: &Field3<T>,
    out: &mut Field3<T>,
) -> f64 {
    let mid = cells.len() / 2;
    let (lo, hi) = out.slice_mut().split_at(cells[mid] as usize);
    let (c0, c1) = cells.split_at(mid);
    let (s0, s1) = (s.with_cells(c0), s.with_cells(c1));
    std::thread::scope(|scope| {
        let h = scope.spawn(move || sweep_range(&s1, u, hi));
        let r0 = sweep_range(&s0, u, lo);
        r0 + h.join().expect("worker panicked")
    })
}

fn bench_precision<T: Real>(c: &mut Criterion, name: &str) {
    // 9^3 = 729 .. 10^3 cubes: about 1e3, 1e4, 1e5, 1e6 nodes.
    for n in [10usize, 21, 46, 99] {
        let mut cnn = model::<T>(n);
        let nodes = cnn.cell_count();
        let len = cnn.lattice().len();
        let cells = cnn.lattice().cells.clone();
        let sweep = cnn.static_sweep();
        let mut group = c.benchmark_group(format!("relaxation/{name}"));
        group.throughput(Throughput::Elements(nodes as u64));
        if nodes > 200_000 {
            group
                .sample_size(10)
                .sampling_mode(SamplingMode::Flat)
                .warm_up_time(Duration::from_millis(500))
                .measurement_time(Duration::from_secs(3));
        } else {
            group
                .sample_size(10)
                .warm_up_time(Duration::from_millis(300))
                .measurement_time(Duration::from_secs(1));
        }
        for threads in [1usize, 2] {
            let (mut u, mut out) = (Field3::<T>::zeros(len), Field3::<T>::zeros(len));
            group.bench_with_input(
                BenchmarkId::new(format!("{threads}t"), nodes),
                &threads,
                |b, &threads| {
                    b.iter(|| {
                        let rr = if threads == 1 {
                            one_thread(&sweep, &u, &mut out)
                        } else {
                            two_threads(&sweep, &cells, &u, &mut out)
                        };
                        std::mem::swap(&mut u, &mut out);
                        black_box(rr)
                    })
                },
            );
        }
        group.finish();
    }
}

fn relaxation(c: &mut Criterion) {
    bench_precision::<f32>(c, "f32");
    bench_precision::<f64>(c, "f64");
}

criterion_group!(benches, relaxation);
criterion_main!(benches);
