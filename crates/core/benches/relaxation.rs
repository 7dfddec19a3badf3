//! Relaxation throughput of the plain CNN: node-sweeps per second, the
//! reference kernel against the fast one, measured in the same run.
//!
//! One sweep is one residual `b - K u` plus the cell update with output
//! saturation over every cell, double-buffered
//! ([`hapticell_core::kernel::sweep_range`] for the reference,
//! [`hapticell_core::kernel::fast::Plan::sweep`] for the fast path).
//! Criterion's "elements" are cells, so its throughput is node-sweeps per
//! second.
//!
//! The model: a 64 x 64 x 32-node box (63 x 63 x 31 cubes, 131,072 nodes),
//! hex templates (full 27-neighbour 3x3 coupling), liver, f32, bottom layer
//! fixed, top face pressed. Cases:
//!
//! * `reference/1t`: the reference kernel on one thread;
//! * `fast-<level>/1t`: the fast kernel pinned to each SIMD level this CPU
//!   supports (baseline SSE2, AVX2+FMA, AVX-512);
//! * `fast/1t`, `fast/2t`: the fast kernel at the detected level, on the
//!   calling thread alone and on the runtime's persistent worker pool with
//!   two threads (`hapticell_rt::workers::Pool`, the same source file,
//!   included here), the caller taking a share;
//! * `reference/2t`: the reference kernel chunked the same way on the pool.
//!
//! Run: `cargo bench -p hapticell-core --bench relaxation`. The ratio
//! fast/reference printed at the end is from this run.

use std::hint::black_box;
use std::time::Duration;

use criterion::{BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};
use hapticell_core::exec::{Executor, Serial};
use hapticell_core::field::Field3;
use hapticell_core::kernel::fast::Level;
use hapticell_core::kernel::sweep_range;
use hapticell_core::{Cnn, CnnParams, Components, Grid, Material, Region};

#[allow(dead_code)]
#[path = "../../rt/src/workers.rs"]
mod workers;

/// A box of `n` cubes, bottom fixed, top pressed.
fn model(n: [usize; 3]) -> Cnn<f32> {
    let h = 0.002;
    let grid = Grid::new_box([0.0; 3], h, n, Material::liver()).unwrap();
    let mut cnn = Cnn::<f32>::new(grid, CnnParams::default()).unwrap();
    let top = n[2] as f64 * h;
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

fn relaxation(c: &mut Criterion) {
    let mut cnn = model([63, 63, 31]);
    let nodes = cnn.cell_count();
    let len = cnn.lattice().len();
    let pool = workers::Pool::new(2).expect("two threads");
    let mut group = c.benchmark_group("relaxation/f32-hex-64x64x32");
    group.throughput(Throughput::Elements(nodes as u64));
    group
        .sample_size(20)
        .warm_up_time(Duration::from_millis(500))
        .measurement_time(Duration::from_secs(2));
    let (mut u, mut out) = (Field3::<f32>::zeros(len), Field3::<f32>::zeros(len));
    // Reference, one thread.
    {
        let fs = cnn.fast_sweep();
        group.bench_function(BenchmarkId::new("reference", "1t"), |b| {
            b.iter(|| {
                let rr = sweep_range(&fs.sweep, &u, out.slice_mut());
                std::mem::swap(&mut u, &mut out);
                black_box(rr)
            })
        });
    }
    // Fast, each supported level, one thread.
    let detected = cnn.plan().level();
    for level in Level::supported() {
        cnn.plan_mut().set_level(level);
        let fs = cnn.fast_sweep();
        group.bench_function(
            BenchmarkId::new(format!("fast-{}", level.name()), "1t"),
            |b| {
                b.iter(|| {
                    let rr = fs.run(&u, &mut out, &Serial);
                    std::mem::swap(&mut u, &mut out);
                    black_box(rr)
                })
            },
        );
    }
    cnn.plan_mut().set_level(detected);
    // Fast at the detected level, 1 and 2 threads.
    for (threads, exec) in [(1usize, &Serial as &dyn Executor), (2, &pool)] {
        let fs = cnn.fast_sweep();
        group.bench_function(BenchmarkId::new("fast", format!("{threads}t")), |b| {
            b.iter(|| {
                let rr = fs.run(&u, &mut out, exec);
                std::mem::swap(&mut u, &mut out);
                black_box(rr)
            })
        });
    }
    // Reference, chunked on the pool (two threads).
    {
        let fs = cnn.fast_sweep();
        let plan = fs.plan;
        let chunks: Vec<(Vec<u32>, std::ops::Range<usize>)> = (0..plan.chunks())
            .map(|i| {
                (
                    plan.chunk_cells(i).map(|p| p as u32).collect(),
                    plan.chunk_nodes(i),
                )
            })
            .collect();
        group.bench_function(BenchmarkId::new("reference", "2t"), |b| {
            b.iter(|| {
                let parts: Vec<
                    std::sync::Mutex<Option<hapticell_core::field::FieldSliceMut<'_, f32>>>,
                > = {
                    let mut rest = out.slice_mut();
                    let mut v = Vec::with_capacity(chunks.len());
                    for (_, r) in &chunks {
                        let (_, tail) = rest.split_at(r.start);
                        let (mine, tail) = tail.split_at(r.end);
                        v.push(std::sync::Mutex::new(Some(mine)));
                        rest = tail;
                    }
                    v
                };
                let sums: Vec<std::sync::Mutex<f64>> = (0..chunks.len())
                    .map(|_| std::sync::Mutex::new(0.0))
                    .collect();
                pool.for_each(chunks.len(), &|i| {
                    let o = parts[i].lock().unwrap().take().unwrap();
                    let s = fs.sweep.with_cells(&chunks[i].0);
                    *sums[i].lock().unwrap() = sweep_range(&s, &u, o);
                });
                drop(parts);
                std::mem::swap(&mut u, &mut out);
                black_box(sums.iter().map(|s| *s.lock().unwrap()).sum::<f64>())
            })
        });
    }
    group.finish();
    cpu_time_throughput(&mut cnn, &mut u, &mut out, detected);
}

/// CPU-time throughput of the calling thread (one-thread cases), less
/// sensitive to a loaded machine than wall time (skipped when criterion
/// is given a filter).
fn cpu_time_throughput(
    cnn: &mut Cnn<f32>,
    u: &mut Field3<f32>,
    out: &mut Field3<f32>,
    detected: Level,
) {
    let nodes = cnn.cell_count();
    if std::env::args().skip(1).any(|a| !a.starts_with('-')) {
        return;
    }
    let cpu = |name: &str, f: &mut dyn FnMut()| {
        f();
        let (w0, c0) = (std::time::Instant::now(), thread_cpu_ns());
        let reps = 30;
        for _ in 0..reps {
            f();
        }
        let (w, c) = (
            w0.elapsed().as_nanos() as f64,
            (thread_cpu_ns() - c0) as f64,
        );
        println!(
            "cpu-time {name}: {:.1} M node-sweeps per CPU-second ({:.1} M per wall-second, this thread had {:.0}% of a core)",
            (reps * nodes) as f64 / c * 1e3,
            (reps * nodes) as f64 / w * 1e3,
            100.0 * c / w
        );
    };
    {
        let fs = cnn.fast_sweep();
        cpu("reference/1t", &mut || {
            black_box(sweep_range(&fs.sweep, u, out.slice_mut()));
        });
    }
    for level in Level::supported() {
        cnn.plan_mut().set_level(level);
        let fs = cnn.fast_sweep();
        cpu(&format!("fast-{}/1t", level.name()), &mut || {
            black_box(fs.run(u, out, &Serial));
        });
    }
    cnn.plan_mut().set_level(detected);
    println!(
        "relaxation: {nodes} nodes, plan: {} runs, {} chunks, {} nonzeros per interior node, level {}",
        cnn.plan().runs(),
        cnn.plan().chunks(),
        cnn.plan()
            .nonzeros(cnn.templates().node_template[cnn.grid().node_index(32, 32, 16)] as usize),
        detected.name()
    );
}

/// CPU time of this thread (ns), from `/proc/thread-self/schedstat` (0
/// where it is missing).
fn thread_cpu_ns() -> u64 {
    std::fs::read_to_string("/proc/thread-self/schedstat")
        .ok()
        .and_then(|s| s.split_whitespace().next()?.parse().ok())
        .unwrap_or(0)
}

criterion_group!(benches, relaxation);
criterion_main!(benches);
