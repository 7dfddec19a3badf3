//! Read and voxelize `liver-smooth.obj` at spacings giving about 1e4, 1e5
//! and 1e6 active cubes (`cargo bench -p hapticell-mesh`); with and without
//! the surface embedding, and the phantom.

use std::hint::black_box;
use std::path::PathBuf;
use std::time::Duration;

use criterion::{BenchmarkId, Criterion, criterion_group, criterion_main};
use hapticell_mesh::{Units, VoxelizeOptions, read_path, voxelize_mesh, voxelize_path};

fn bench(c: &mut Criterion) {
    let path =
        PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../../shared/data/liver-smooth.obj");
    if !path.exists() {
        eprintln!("note: {} is absent; benchmark skipped", path.display());
        return;
    }
    let volume = read_path(&path, Units::M).unwrap().volume();
    let opts = VoxelizeOptions::default();
    let mut g = c.benchmark_group("liver-smooth.obj");
    g.sample_size(10)
        .measurement_time(Duration::from_secs(4))
        .warm_up_time(Duration::from_millis(500));
    for target in [1e4, 1e5, 1e6] {
        let h = (volume / target).cbrt();
        let m = voxelize_path(&path, h, Units::M, &opts).unwrap();
        eprintln!(
            "target {target:.0e}: h = {h:.5} -> {} active cubes, grid {:?}, {} cells",
            m.active_count(),
            m.cubes,
            m.cell_count()
        );
        g.bench_with_input(
            BenchmarkId::new("read+voxelize", format!("{target:.0e}")),
            &h,
            |b, &h| {
                b.iter(|| {
                    let mesh = read_path(&path, Units::M).unwrap();
                    black_box(voxelize_mesh(&mesh, h, &opts).unwrap())
                })
            },
        );
        g.bench_with_input(
            BenchmarkId::new("read+voxelize+embed", format!("{target:.0e}")),
            &h,
            |b, &h| b.iter(|| black_box(voxelize_path(&path, h, Units::M, &opts).unwrap())),
        );
    }
    g.finish();
    let mut g = c.benchmark_group("phantom");
    g.sample_size(10);
    g.bench_function("liver(5 mm)", |b| {
        b.iter(|| black_box(hapticell_mesh::phantom::liver(0.005)))
    });
    g.finish();
    let m = hapticell_mesh::phantom::liver(0.005);
    let bytes = hapticell_mesh::model_file::model_to_bytes(&m);
    let mut g = c.benchmark_group("model file");
    g.bench_function("parse (phantom, 5 mm)", |b| {
        b.iter(|| black_box(hapticell_mesh::model_file::model_from_bytes(&bytes).unwrap()))
    });
    let e = m.embedding.clone().unwrap();
    let mut out = Vec::new();
    let mut normals = Vec::new();
    g.bench_function("deform+normals (2562 vertices)", |b| {
        b.iter(|| {
            e.deform(|n| [1e-3 * n[0] as f64, 0.0, 0.0], &mut out);
            e.normals(&out, &mut normals);
            black_box(normals.len())
        })
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
