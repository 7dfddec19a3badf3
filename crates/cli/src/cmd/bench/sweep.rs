//! The sweep case: one CNN sweep of the reference and the fast kernels on
//! the benchmark box, on 1 and 2 threads, against the machine's peak.

use std::time::Instant;

use anyhow::{Context, Result};
use hapticell_core::exec::{Executor, Serial};
use hapticell_core::kernel::fast::Level;
use hapticell_core::kernel::{self, Sweep};
use hapticell_core::{Cnn, CnnParams, Components, Field3, Grid, Material};
use hapticell_rt::stats::median;
use hapticell_rt::workers::Pool;
use serde::Serialize;

use super::machine::process_cpu_s;
use super::peak::FmaPeak;
use super::progress;

/// One row of the sweep table.
#[derive(Debug, Clone, Serialize)]
pub struct SweepRow {
    /// Which kernel: `reference` (the straightforward loops) or `fast`.
    pub kernel: String,
    /// The fast kernel's SIMD level (`avx512`, `avx2`, `baseline`), or
    /// `scalar` for the reference.
    pub simd: String,
    /// Cells swept.
    pub nodes: usize,
    /// Threads.
    pub threads: usize,
    /// Cells times sweeps per second (median sweep time).
    pub node_sweeps_per_s: f64,
    /// Median time of one sweep (ms).
    pub median_ms: f64,
    /// Fastest sweep (ms).
    pub min_ms: f64,
    /// Median CPU time of one sweep, all threads together (ms): about
    /// `threads * median_ms` on an idle machine, less when other processes
    /// took the cores.
    pub cpu_ms: f64,
    /// Timed sweeps.
    pub repeats: usize,
    /// Largest difference to the reference kernel's output over one
    /// sweep from the same state (m); 0 for the reference itself.
    pub max_diff_to_reference_m: f64,
    /// Useful multiply-adds per node-sweep: the operator's nonzero
    /// coefficients per cell ([`Plan::multiply_adds`](hapticell_core::kernel::fast::Plan::multiply_adds)
    /// over the cells; the same count for both kernels).
    pub multiply_adds_per_node: f64,
    /// `node_sweeps_per_s * multiply_adds_per_node` over the machine's
    /// multiply-add peak on as many threads, measured in the same run
    /// (`fma_peak`); 0 if it was not measured.
    pub fraction_of_fma_peak: f64,
}

/// The benchmark box: `nodes` grid nodes per axis, 5 mm spacing, liver
/// tissue, bottom fixed, a load on the top face.
fn sweep_box(nodes: [usize; 3]) -> Result<Cnn<f32>> {
    let h = 0.005;
    let cubes = nodes.map(|n| n - 1);
    let grid = Grid::new_box([0.0; 3], h, cubes, Material::liver()).context("benchmark box")?;
    let mut cnn = Cnn::<f32>::new(grid, CnnParams::default()).context("benchmark network")?;
    let top_z = cubes[2] as f64 * h;
    for n in cnn.cells().collect::<Vec<_>>() {
        let p = cnn.position(n);
        if p[2] <= 1e-9 {
            cnn.fix(n, Components::ALL, [0.0; 3]);
        } else if p[2] >= top_z - 1e-9 {
            cnn.set_force(n, [0.0, 0.0, -1e-4]);
        }
    }
    Ok(cnn)
}

/// A small deterministic pseudo-random state (m) at the free cells, so the
/// sweep works on non-trivial numbers.
fn seeded_state(cells: &[u32], len: usize) -> Field3<f32> {
    let mut f = Field3::<f32>::zeros(len);
    let mut s: u64 = 0x9e37_79b9_7f4a_7c15;
    for &p in cells {
        for a in 0..3 {
            s ^= s << 13;
            s ^= s >> 7;
            s ^= s << 17;
            f.c[a][p as usize] = ((s >> 40) as f32 / (1u64 << 24) as f32 - 0.5) * 1e-4;
        }
    }
    f
}

/// One reference sweep of `s` from `u` into `out` on `threads` threads
/// (scoped threads over contiguous halves of the cell list).
fn reference_sweep(s: &Sweep<'_, f32>, u: &Field3<f32>, out: &mut Field3<f32>, threads: usize) {
    if threads <= 1 {
        kernel::sweep_range(s, u, out.slice_mut());
        return;
    }
    let cells = s.op.cells;
    let chunks: Vec<&[u32]> = cells.chunks(cells.len().div_ceil(threads).max(1)).collect();
    std::thread::scope(|sc| {
        let mut rest = Some(out.slice_mut());
        for (i, part) in chunks.iter().enumerate() {
            let r = rest.take().expect("the rest of the field");
            let slice = match chunks.get(i + 1) {
                Some(next) => {
                    let (a, b) = r.split_at(next[0] as usize);
                    rest = Some(b);
                    a
                }
                None => r,
            };
            let sw = s.with_cells(part);
            sc.spawn(move || kernel::sweep_range(&sw, u, slice));
        }
    });
}

/// The sweep case on a box of `box_nodes` nodes: `repeats` timed sweeps per
/// row, each row measured against `peak`.
pub fn sweep_case(
    box_nodes: [usize; 3],
    repeats: usize,
    peak: Option<&FmaPeak>,
) -> Result<Vec<SweepRow>> {
    let mut cnn = sweep_box(box_nodes)?;
    let len = cnn.lattice().len();
    let cells: Vec<u32> = cnn.lattice().cells.clone();
    let u0 = seeded_state(&cells, len);
    let mut rows = Vec::new();
    // The reference answer of one sweep from u0 (the oracle of every row).
    let mut want = u0.clone();
    {
        let s = cnn.static_sweep();
        kernel::sweep_range(&s, &u0, want.slice_mut());
        for threads in [1usize, 2] {
            let mut a = u0.clone();
            let mut b = u0.clone();
            reference_sweep(&s, &a, &mut b, threads);
            let diff = max_diff(&cells, &b, &want);
            // Timed sweeps ping-ponging between two buffers.
            let mut times = Vec::with_capacity(repeats);
            let mut cpu = Vec::with_capacity(repeats);
            for _ in 0..repeats {
                let (t, c) = (Instant::now(), process_cpu_s());
                reference_sweep(&s, &a, &mut b, threads);
                times.push(t.elapsed().as_secs_f64());
                cpu.push(process_cpu_s() - c);
                std::mem::swap(&mut a, &mut b);
            }
            rows.push(sweep_row(
                "reference",
                "scalar",
                cells.len(),
                threads,
                times,
                cpu,
                diff,
            ));
        }
    }
    // The fast kernel: the best SIMD level on 1 and 2 threads (the rt
    // worker pool), the lower levels this CPU has on 1 thread.
    let pool = Pool::new(2).context("worker pool")?;
    let best = Level::detect();
    let mut levels: Vec<Level> = vec![best];
    levels.extend(Level::supported().filter(|&l| l != best));
    for level in levels {
        if !cnn.plan_mut().set_level(level) {
            continue;
        }
        let fs = cnn.fast_sweep();
        let thread_counts: &[usize] = if level == best { &[1, 2] } else { &[1] };
        for &threads in thread_counts {
            let exec: &dyn Executor = if threads == 1 { &Serial } else { &pool };
            let mut a = u0.clone();
            let mut b = u0.clone();
            fs.run(&a, &mut b, exec);
            let diff = max_diff(&cells, &b, &want);
            let mut times = Vec::with_capacity(repeats);
            let mut cpu = Vec::with_capacity(repeats);
            for _ in 0..repeats {
                let (t, c) = (Instant::now(), process_cpu_s());
                fs.run(&a, &mut b, exec);
                times.push(t.elapsed().as_secs_f64());
                cpu.push(process_cpu_s() - c);
                std::mem::swap(&mut a, &mut b);
            }
            rows.push(sweep_row(
                "fast",
                level.name(),
                cells.len(),
                threads,
                times,
                cpu,
                diff,
            ));
        }
    }
    cnn.plan_mut().set_level(best);
    let per_node = cnn.plan().multiply_adds() as f64 / cells.len().max(1) as f64;
    for r in &mut rows {
        r.multiply_adds_per_node = per_node;
        r.fraction_of_fma_peak =
            peak.map_or(0.0, |p| r.node_sweeps_per_s * per_node / p.per_s(r.threads));
    }
    Ok(rows)
}

fn max_diff(cells: &[u32], a: &Field3<f32>, b: &Field3<f32>) -> f64 {
    let mut d = 0.0f64;
    for &p in cells {
        for c in 0..3 {
            d = d.max((a.c[c][p as usize] as f64 - b.c[c][p as usize] as f64).abs());
        }
    }
    d
}

fn sweep_row(
    kernel: &str,
    level: &str,
    nodes: usize,
    threads: usize,
    mut times: Vec<f64>,
    mut cpu: Vec<f64>,
    diff: f64,
) -> SweepRow {
    let repeats = times.len();
    let min = times.iter().copied().fold(f64::INFINITY, f64::min);
    let med = median(&mut times);
    let cpu_med = median(&mut cpu);
    progress(&format!(
        "sweep: {kernel} kernel ({level}), {threads} thread(s): {:.1} M node-sweeps/s",
        nodes as f64 / med / 1e6
    ));
    SweepRow {
        kernel: kernel.into(),
        simd: level.into(),
        nodes,
        threads,
        node_sweeps_per_s: nodes as f64 / med,
        median_ms: med * 1e3,
        min_ms: min * 1e3,
        cpu_ms: cpu_med * 1e3,
        repeats,
        max_diff_to_reference_m: diff,
        multiply_adds_per_node: 0.0,
        fraction_of_fma_peak: 0.0,
    }
}
