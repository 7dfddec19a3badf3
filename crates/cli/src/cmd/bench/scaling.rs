//! The scaling case: one tick's physics on phantom livers of 1e3 to 1e6
//! nodes, and its plot.

use std::path::Path;
use std::sync::Arc;
use std::time::Instant;

use anyhow::{Context, Result, bail};
use hapticell_core::exec::ExecHandle;
use hapticell_core::{Method, SolveOptions};
use hapticell_rt::stats::median;
use hapticell_rt::workers::Pool;
use serde::Serialize;

use super::machine::process_cpu_s;
use super::models::{apply_step_load, phantom_network, phantom_spacing_for};
use super::progress;

/// One row of the scaling table.
#[derive(Debug, Clone, Serialize)]
pub struct ScalingRow {
    /// `fast` or `reference` kernels.
    pub kernel: String,
    /// Threads.
    pub threads: usize,
    /// Cells of the model.
    pub nodes: usize,
    /// Padded lattice nodes (what the per-node arrays span).
    pub lattice_nodes: usize,
    /// Phantom spacing (m).
    pub spacing_m: f64,
    /// Median time of one tick's physics (ms).
    pub tick_ms: f64,
    /// `tick_ms` per node (ns).
    pub ns_per_node: f64,
    /// Median CPU time of the process over one tick (ms, all threads):
    /// below `threads * tick_ms` when other processes took the cores.
    pub cpu_ms: f64,
    /// Timed ticks.
    pub repeats: usize,
}

/// The largest model the reference kernels are timed on in the scaling
/// case (they take seconds per tick beyond).
const SCALING_REFERENCE_MAX: usize = 100_000;

/// The scaling case: phantoms of 1e3 nodes up to `max_nodes`, one tick's
/// physics with `budget` iterations each, fast kernels on 1 and 2 threads
/// and the reference kernels where they take less than seconds.
pub fn scaling_case(max_nodes: usize, budget: usize, quick: bool) -> Result<Vec<ScalingRow>> {
    let mut targets: Vec<usize> = [
        1_000, 3_000, 10_000, 30_000, 100_000, 300_000, 1_000_000, 3_000_000, 10_000_000,
    ]
    .into_iter()
    .filter(|&n| n <= max_nodes)
    .collect();
    if targets.last() != Some(&max_nodes) && !targets.is_empty() && max_nodes > targets[0] {
        targets.push(max_nodes);
    }
    let opts = SolveOptions {
        tolerance: 0.0,
        max_iterations: budget,
        method: Method::Cg,
    };
    let pool = Arc::new(Pool::new(2).context("worker pool")?);
    let mut rows = Vec::new();
    for n in targets {
        let h = phantom_spacing_for(n)?;
        let mut cnn = phantom_network::<f32>(h)?;
        apply_step_load(&mut cnn)?;
        let nodes = cnn.cell_count();
        let dt = 1e-3;
        let mut variants = vec![("fast", 1usize), ("fast", 2)];
        if quick || nodes <= SCALING_REFERENCE_MAX {
            variants.push(("reference", 1));
        }
        for (kernel, threads) in variants {
            cnn.set_fast(kernel == "fast");
            cnn.set_executor(if threads == 1 {
                ExecHandle::serial()
            } else {
                ExecHandle(pool.clone())
            });
            cnn.reset();
            // One untimed step, then the median of timed steps (fewer on
            // large models, at least 3).
            cnn.step(dt, &opts);
            let repeats = if quick {
                2
            } else {
                (2_000_000 / nodes).clamp(3, 50)
            };
            let mut times = Vec::with_capacity(repeats);
            let mut cpu = Vec::with_capacity(repeats);
            for _ in 0..repeats {
                let (t, c) = (Instant::now(), process_cpu_s());
                let r = cnn.step(dt, &opts);
                times.push(t.elapsed().as_secs_f64());
                cpu.push(process_cpu_s() - c);
                std::hint::black_box(r);
            }
            let med = median(&mut times);
            let cpu_med = median(&mut cpu);
            progress(&format!(
                "scaling: {nodes} nodes (h = {:.2} mm), {kernel} kernels, {threads} thread(s): {:.2} ms per tick, {:.0} ns per node",
                h * 1e3,
                med * 1e3,
                med * 1e9 / nodes as f64
            ));
            rows.push(ScalingRow {
                kernel: kernel.into(),
                threads,
                nodes,
                lattice_nodes: cnn.lattice().len(),
                spacing_m: h,
                tick_ms: med * 1e3,
                ns_per_node: med * 1e9 / nodes as f64,
                cpu_ms: cpu_med * 1e3,
                repeats,
            });
        }
    }
    Ok(rows)
}

/// The scaling plot's axes: nodes and tick time (ms), with room around
/// the data on the log scales.
fn scaling_ranges(rows: &[ScalingRow]) -> ((f64, f64), (f64, f64)) {
    let xs = rows.iter().map(|r| r.nodes as f64);
    let x = (
        xs.clone().fold(f64::INFINITY, f64::min) / 1.5,
        xs.fold(0.0, f64::max) * 1.5,
    );
    let ys = rows.iter().map(|r| r.tick_ms);
    let y = (
        ys.clone().fold(f64::INFINITY, f64::min).min(1.0) / 2.0,
        ys.fold(0.0, f64::max).max(1.0) * 2.0,
    );
    (x, y)
}

/// The scaling rows as a PNG at `path`: tick time against nodes.
pub fn plot_scaling(path: &Path, rows: &[ScalingRow], budget: usize) -> Result<()> {
    use plotters::prelude::*;
    if rows.is_empty() {
        bail!("--plot: the scaling case measured no model");
    }
    let _ = plotters::style::register_font(
        "sans-serif",
        FontStyle::Normal,
        epaint_default_fonts::UBUNTU_LIGHT,
    );
    if let Some(dir) = path.parent()
        && !dir.as_os_str().is_empty()
    {
        std::fs::create_dir_all(dir)
            .with_context(|| format!("cannot create folder {}", dir.display()))?;
    }
    let ((x0, x1), (y0, y1)) = scaling_ranges(rows);
    let e = |x: &dyn std::fmt::Display| anyhow::anyhow!("plotting failed: {x}");
    {
        let root = BitMapBackend::new(path, (900, 600)).into_drawing_area();
        root.fill(&WHITE).map_err(|x| e(&x))?;
        let title = format!(
            "One tick's physics against model size (dynamic step, {budget} CG iterations, f32)"
        );
        let mut chart = ChartBuilder::on(&root)
            .caption(title, ("sans-serif", 20))
            .margin(14)
            .x_label_area_size(48)
            .y_label_area_size(80)
            .build_cartesian_2d((x0..x1).log_scale(), (y0..y1).log_scale())
            .map_err(|x| e(&x))?;
        chart
            .configure_mesh()
            .x_desc("nodes (phantom liver)")
            .y_desc("tick (ms, median)")
            .label_style(("sans-serif", 15))
            .axis_desc_style(("sans-serif", 17))
            .x_label_formatter(&|v| format!("{v:.0e}"))
            .y_label_formatter(&|v| {
                if *v >= 1.0 {
                    format!("{v:.0}")
                } else {
                    format!("{v:.2}")
                }
            })
            .draw()
            .map_err(|x| e(&x))?;
        let series = [
            ("fast", 2usize, RGBColor(31, 119, 180)),
            ("fast", 1, RGBColor(44, 160, 44)),
            ("reference", 1, RGBColor(255, 127, 14)),
        ];
        for (kernel, threads, color) in series {
            let pts: Vec<(f64, f64)> = rows
                .iter()
                .filter(|r| r.kernel == kernel && r.threads == threads)
                .map(|r| (r.nodes as f64, r.tick_ms))
                .collect();
            if pts.is_empty() {
                continue;
            }
            let label = format!(
                "{kernel} kernels, {threads} thread{}",
                if threads == 1 { "" } else { "s" }
            );
            chart
                .draw_series(LineSeries::new(pts.iter().copied(), color.stroke_width(2)))
                .map_err(|x| e(&x))?
                .label(label)
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 20, y)], color.stroke_width(3))
                });
            chart
                .draw_series(pts.iter().map(|&p| Circle::new(p, 4, color.filled())))
                .map_err(|x| e(&x))?;
            if kernel == "fast" && threads == 2 {
                // Linear reference through the largest model: cost = c * nodes.
                let &(xl, yl) = pts.last().expect("non-empty");
                let c = yl / xl;
                let grey = RGBColor(127, 127, 127);
                chart
                    .draw_series(DashedLineSeries::new(
                        [(x0, c * x0), (x1, c * x1)],
                        8,
                        6,
                        grey.stroke_width(2),
                    ))
                    .map_err(|x| e(&x))?
                    .label("linear in nodes (through the largest, 2 threads)")
                    .legend(move |(x, y)| {
                        PathElement::new(vec![(x, y), (x + 20, y)], grey.stroke_width(3))
                    });
            }
        }
        let red = RGBColor(214, 39, 40);
        chart
            .draw_series(LineSeries::new([(x0, 1.0), (x1, 1.0)], red.stroke_width(1)))
            .map_err(|x| e(&x))?
            .label("the 1 kHz tick (1 ms)")
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], red.stroke_width(3)));
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .label_font(("sans-serif", 15))
            .position(SeriesLabelPosition::UpperLeft)
            .draw()
            .map_err(|x| e(&x))?;
        root.present().map_err(|x| e(&x))?;
    }
    Ok(())
}
