//! The report of a run: one typed value ([`Report`]) that is the JSON of
//! `--json`, and the one writer of its table (and of BENCHMARKS.md around
//! it).

use std::fmt::Write as _;
use std::path::Path;

use hapticell_core::haptics::timing::Stage;
use serde::Serialize;

use super::liver::{LiverReport, RUN_LENGTH_BINS};
use super::machine::Machine;
use super::memory::MemoryReport;
use super::peak::FmaPeakReport;
use super::scaling::ScalingRow;
use super::sweep::SweepRow;

/// Everything one run measured, in the order the cases ran; a case not run
/// is absent from the JSON.
#[derive(Debug, Clone, Default, Serialize)]
pub struct Report {
    /// The machine at the start.
    pub machine: Machine,
    /// Whether this was a `--quick` run (its numbers mean nothing).
    pub quick: bool,
    /// The machine's multiply-add peak.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub fma_peak: Option<FmaPeakReport>,
    /// The sweep case's rows.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub sweep: Option<Vec<SweepRow>>,
    /// The liver case.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub liver: Option<LiverReport>,
    /// The scaling case's rows.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub scaling: Option<Vec<ScalingRow>>,
    /// The memory case.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub memory: Option<MemoryReport>,
    /// The memory case's peak resident memory (MB).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub peak_rss_mb: Option<Option<f64>>,
    /// This process's own peak resident memory (MB).
    pub bench_process_peak_rss_mb: Option<f64>,
    /// The machine at the end.
    pub machine_end: MachineEnd,
}

/// The machine at the end of a run.
#[derive(Debug, Clone, Default, Serialize)]
pub struct MachineEnd {
    /// The 1, 5 and 15-minute load averages.
    pub load_average: Option<[f64; 3]>,
}

/// The 1, 5 and 15-minute load averages as text.
fn load_text(l: Option<[f64; 3]>) -> String {
    l.map_or_else(
        || "unknown".into(),
        |l| format!("{:.2} {:.2} {:.2}", l[0], l[1], l[2]),
    )
}

/// An optional figure as text: `-` when absent.
fn opt<T: std::fmt::Display>(v: Option<T>) -> String {
    v.map_or_else(|| "-".into(), |v| v.to_string())
}

impl Report {
    /// BENCHMARKS.md: how it is made, what each case measures, the table of
    /// this run, and the scaling plot when one was drawn.
    pub fn markdown(&self, plot: Option<&Path>) -> String {
        let plot_arg = plot.map_or(String::new(), |p| format!(" --plot {}", p.display()));
        let mut s = format!(
            "# Benchmarks\n\n\
             This page is the output of one command, run on the machine its table\n\
             names (CPUs, model, load average at the start and end):\n\n\
             ```sh\n\
             cargo build --release -p hapticell\n\
             target/release/hapticell bench --markdown{plot_arg} > BENCHMARKS.md\n\
             ```\n\n\
             What the cases measure (`hapticell bench --help` has the details):\n\n\
             - **fma_peak**: the machine's multiply-add peak, register-only vector\n  \
               loops on 1 and 2 threads, for every SIMD level the CPU has.\n\
             - **sweep**: one CNN sweep (node-sweeps/s) of the reference and the fast\n  \
               kernel on a 64 x 64 x 32-node box, on 1 and 2 threads, and the\n  \
               fraction of the peak that is.\n\
             - **liver**: the haptic tick on the >= 50,000-node liver of\n  \
               `scenarios/bench/liver-smooth-1khz.toml` (compute p50/p99/max over\n  \
               its press, as `hapticell run --single-rate` steps it), the least time\n  \
               its operator passes can take here, and the ticks until the residual\n  \
               of a step load is below 1e-3.\n\
             - **scaling**: one tick's physics on phantom livers of 1e3 to 1e6 nodes.\n\
             - **memory**: the peak resident memory of a 1,000,000-node model.\n\n\
             The real-time loop itself (the two loops at 1 kHz on these livers) is\n\
             measured by `hapticell run scenarios/bench/liver-smooth-1khz.toml\n\
             --threads 2 --duration 10`, whose stats.json has the rates.\n\n\
             ```text\n"
        );
        s.push_str(&self.table());
        s.push_str("```\n");
        if let Some(p) = plot {
            s.push_str(&format!(
                "\n![tick cost against model size]({})\n",
                p.display()
            ));
        }
        s
    }

    /// The table: the machine, then each case run.
    pub fn table(&self) -> String {
        let mut s = String::new();
        self.table_machine(&mut s);
        if let Some(rows) = &self.sweep {
            table_sweep(&mut s, rows);
        }
        if let Some(l) = &self.liver {
            table_liver(&mut s, l);
            table_liver_residual(&mut s, l);
        }
        if let Some(rows) = &self.scaling {
            table_scaling(&mut s, rows);
        }
        if let Some(m) = &self.memory {
            table_memory(&mut s, m);
        }
        let _ = writeln!(
            s,
            "\nload average at the end: {}",
            load_text(self.machine_end.load_average)
        );
        s
    }

    /// The machine line and the multiply-add peak.
    fn table_machine(&self, s: &mut String) {
        let m = &self.machine;
        let _ = writeln!(
            s,
            "machine: {} cpus, {}, load average {}",
            m.cpus,
            m.cpu_model.as_deref().unwrap_or("unknown cpu"),
            load_text(m.load_average)
        );
        if self.quick {
            let _ = writeln!(s, "(--quick: small cases, the numbers mean nothing)");
        }
        if let Some(pk) = &self.fma_peak {
            let _ = writeln!(
                s,
                "multiply-add peak ({}, registers only): {:.1} G/s on 1 thread, {:.1} G/s on 2",
                pk.simd,
                pk.multiply_adds_per_s_1_thread / 1e9,
                pk.multiply_adds_per_s_2_threads / 1e9
            );
        }
    }
}

/// The sweep case's rows.
fn table_sweep(s: &mut String, rows: &[SweepRow]) {
    let _ = writeln!(s, "\nsweep (hex templates, f32, median of repeated sweeps)");
    let _ = writeln!(
        s,
        "  {:<10} {:<9} {:>8} {:>7} {:>16} {:>10} {:>8} {:>12} {:>7}",
        "kernel",
        "simd",
        "nodes",
        "threads",
        "M node-sweeps/s",
        "median ms",
        "cpu ms",
        "diff to ref",
        "% peak"
    );
    for r in rows {
        let _ = writeln!(
            s,
            "  {:<10} {:<9} {:>8} {:>7} {:>16.1} {:>10.3} {:>8.3} {:>12.1e} {:>7.1}",
            r.kernel,
            r.simd,
            r.nodes,
            r.threads,
            r.node_sweeps_per_s / 1e6,
            r.median_ms,
            r.cpu_ms,
            r.max_diff_to_reference_m,
            100.0 * r.fraction_of_fma_peak
        );
    }
}

/// The liver case: its tick compute, stages and operator bound.
fn table_liver(s: &mut String, l: &LiverReport) {
    let _ = writeln!(
        s,
        "\nliver: {} nodes ({}), {}, {}, {} thread(s), {} iterations per tick",
        l.nodes, l.source, l.precision, l.solver, l.threads, l.iterations_per_tick
    );
    let c = &l.compute_us;
    let _ = writeln!(
        s,
        "  tick compute us: p50 {:.0}  p99 {:.0}  max {:.0}  (over {} ticks, {} in contact, {} faulted)",
        c.p50, c.p99, c.max, l.ticks, l.contact_ticks, l.fault_ticks
    );
    let cc = &l.compute_cpu_us;
    let _ = writeln!(
        s,
        "  tick cpu us:     p50 {:.0}  p99 {:.0}  max {:.0}",
        cc.p50, cc.p99, cc.max
    );
    if let (Some(passes), Some(bound)) = (l.operator_passes_per_tick, l.operator_bound_us) {
        let _ = writeln!(
            s,
            "  operator: {passes:.2} passes per tick of {:.1} M multiply-adds; at the machine's peak at least {bound:.0} us ({:.0}% of the step's p50)",
            l.multiply_adds_per_pass as f64 / 1e6,
            100.0 * l.operator_bound_fraction_of_step_p50.unwrap_or(f64::NAN)
        );
    }
    let _ = write!(s, "  cells by run length:");
    for (k, _) in RUN_LENGTH_BINS {
        let share = l.cells_by_run_length.get(k).copied().unwrap_or(f64::NAN);
        let _ = write!(s, "  {k}: {:.1}%", 100.0 * share);
    }
    let _ = writeln!(s);
    let _ = write!(s, "  tick stages us (p50 / p99):");
    for stage in Stage::ALL {
        let p = l.stages_us.get(stage);
        let _ = write!(s, "  {} {:.1} / {:.1}", stage.name(), p.p50, p.p99);
    }
    let _ = writeln!(s);
}

/// The liver case's residual ticks and multigrid tick times.
fn table_liver_residual(s: &mut String, l: &LiverReport) {
    let ticks = |k: Option<usize>| match k {
        Some(t) => t.to_string(),
        None => format!("not within {} ticks", l.residual_tick_limit),
    };
    let mg = &l.multigrid;
    let _ = writeln!(
        s,
        "  residual ticks (static relative residual < 1e-3 after a step load): multigrid {}, cg ({} iterations per tick) {}",
        ticks(l.residual_ticks),
        l.iterations_per_tick,
        ticks(l.residual_ticks_cg)
    );
    let t = &mg.tick_us;
    let _ = writeln!(
        s,
        "  multigrid tick us (1 thread): p50 {:.0}  p99 {:.0}  max {:.0}  ({:.1} sweep equivalents per tick)",
        t.p50, t.p99, t.max, mg.work_per_tick_sweeps
    );
    if let Some(t) = &mg.tick_us_threads {
        let _ = writeln!(
            s,
            "  multigrid tick us ({} threads): p50 {:.0}  p99 {:.0}  max {:.0}",
            t.threads, t.us.p50, t.us.p99, t.us.max
        );
    }
}

/// The scaling case's rows.
fn table_scaling(s: &mut String, rows: &[ScalingRow]) {
    let _ = writeln!(
        s,
        "\nscaling (one tick's physics: a dynamic step with the loop's CG budget, f32, median)"
    );
    let _ = writeln!(
        s,
        "  {:<10} {:>7} {:>9} {:>10} {:>12} {:>12} {:>10}",
        "kernel", "threads", "nodes", "h (mm)", "tick ms", "ns per node", "cpu ms"
    );
    for r in rows {
        let _ = writeln!(
            s,
            "  {:<10} {:>7} {:>9} {:>10.2} {:>12.2} {:>12.0} {:>10.2}",
            r.kernel,
            r.threads,
            r.nodes,
            r.spacing_m * 1e3,
            r.tick_ms,
            r.ns_per_node,
            r.cpu_ms
        );
    }
}

/// The memory case's peaks.
fn table_memory(s: &mut String, m: &MemoryReport) {
    let _ = writeln!(
        s,
        "\nmemory: {} nodes ({}): peak resident {} MB",
        m.nodes,
        m.model,
        opt(m.vm_hwm_mb.map(|v| format!("{v:.1}")))
    );
    for p in &m.phases {
        let _ = writeln!(
            s,
            "  after {:<11} peak {:>7} MB, resident {:>7} MB",
            p.phase,
            opt(p.vm_hwm_mb.map(|v| format!("{v:.1}"))),
            opt(p.vm_rss_mb.map(|v| format!("{v:.1}")))
        );
    }
}
