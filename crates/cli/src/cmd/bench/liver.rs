//! The liver case: the haptic tick on a large liver (the scenario of
//! `hapticell run`, or the built-in phantom) timed tick by tick over its
//! press, its stages and operator bound, and the ticks a step load takes to
//! relax.

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::time::Instant;

use anyhow::{Context, Result, bail};
use hapticell_core::exec::ExecHandle;
use hapticell_core::haptics::timing::Stage;
use hapticell_core::haptics::{HapticScene, SceneConfig};
use hapticell_core::multigrid::{TickMethod, TickOptions, TickSolver, residual_ticks};
use hapticell_core::{Cnn, Method, Real, SolveOptions};
use hapticell_rt::Simulation;
use hapticell_rt::device::{DeviceInput, Trajectory};
use hapticell_rt::scene::SceneSim;
use hapticell_rt::stats::{Percentiles, StagePercentiles};
use hapticell_rt::workers::Pool;
use serde::Serialize;

use super::machine::process_cpu_s;
use super::models::{apply_step_load, phantom_network, top_centre};
use super::{PHANTOM_SPACING_M, RESIDUAL_TARGET, progress};
use crate::scenario::Scenario;
use crate::scenario::build::Model;

/// What the liver case measures and on what.
pub struct LiverOptions {
    /// The scenario of the model, supports and tool path (else the
    /// built-in phantom).
    pub scenario: Option<PathBuf>,
    /// Small versions (seconds).
    pub quick: bool,
    /// Ticks timed over the press.
    pub ticks: usize,
    /// Relaxation iterations per tick (else the scenario's, capped at 25).
    pub iterations: Option<usize>,
    /// Threads of the tick.
    pub threads: usize,
    /// Ticks at most after the step load.
    pub residual_limit: usize,
    /// The machine's multiply-add peak on `threads` threads, if measured.
    pub fma_peak_per_s: Option<f64>,
}

/// The liver case's report (`liver` in the JSON).
#[derive(Debug, Clone, Serialize)]
pub struct LiverReport {
    pub source: String,
    pub nodes: usize,
    pub spacing_m: f64,
    pub precision: &'static str,
    pub threads: usize,
    pub solver: &'static str,
    pub iterations_per_tick: usize,
    /// Ticks of the multigrid tick solver until the step load's residual
    /// is below the target; `None` past the limit.
    pub residual_ticks: Option<usize>,
    pub residual_ticks_solver: &'static str,
    pub residual_target: f64,
    pub residual_tick_limit: usize,
    pub multigrid: MultigridReport,
    /// The same for the cell-update CG with the tick's budget.
    pub residual_ticks_cg: Option<usize>,
    pub residual_after_ticks_cg: Vec<f64>,
    pub top_centre_m: Option<[f64; 3]>,
    pub tool_start_m: [f64; 3],
    pub step_load: StepLoad,
    /// The tick's wall time (us) over the press.
    pub compute_us: Percentiles,
    /// The process's CPU time per tick (us).
    pub compute_cpu_us: Percentiles,
    pub compute_cpu_note: &'static str,
    /// Each stage of the tick (us).
    pub stages_us: StagePercentiles,
    pub stages_note: &'static str,
    pub ticks: usize,
    pub contact_ticks: usize,
    pub fault_ticks: usize,
    pub fault_note: &'static str,
    pub max_force_n: f64,
    pub operator_passes_per_tick: Option<f64>,
    pub multiply_adds_per_pass: u64,
    pub cells_by_run_length: BTreeMap<&'static str, f64>,
    /// The least time the tick's operator passes take at the machine's
    /// peak (us).
    pub operator_bound_us: Option<f64>,
    pub operator_bound_fraction_of_step_p50: Option<f64>,
    pub operator_bound_note: &'static str,
    pub cells_by_run_length_note: &'static str,
    /// Time to build the model (s).
    pub build_s: f64,
    pub note: &'static str,
}

/// The step load of the residual measurements.
#[derive(Debug, Clone, Serialize)]
pub struct StepLoad {
    /// The total force (N).
    pub force_n: [f64; 3],
    /// The cells it is spread over.
    pub cells: usize,
}

/// The multigrid tick solver on the same step load and its tick time.
#[derive(Debug, Clone, Serialize)]
pub struct MultigridReport {
    pub method: &'static str,
    pub residual_ticks: Option<usize>,
    pub residual_history: Vec<f64>,
    /// Mean work per tick (fine sweep equivalents).
    pub work_per_tick_sweeps: f64,
    /// Cells of each level, finest first.
    pub levels_cells: Option<Vec<usize>>,
    /// Tick time on one thread (us).
    pub tick_us: Percentiles,
    pub ticks_timed: usize,
    pub threads: usize,
    /// Tick time on the case's threads, when more than one.
    pub tick_us_threads: Option<ThreadedTicks>,
}

/// Tick times (us) on some threads.
#[derive(Debug, Clone, Serialize)]
pub struct ThreadedTicks {
    pub threads: usize,
    #[serde(flatten)]
    pub us: Percentiles,
}

/// The liver case's model: network, tool and path.
struct LiverSetup<T: Real> {
    cnn: Cnn<T>,
    source: String,
    tool_radius_m: f64,
    device: String,
    path: Trajectory,
    iterations: usize,
}

/// The model, tool and path of the case.
fn liver_setup<T: Real>(o: &LiverOptions) -> Result<LiverSetup<T>> {
    if let Some(p) = &o.scenario {
        let sc = Scenario::load(p).map_err(|e| anyhow::anyhow!("{e}"))?;
        let model = Model::build(&sc).map_err(|e| anyhow::anyhow!("{e}"))?;
        let Some(tool) = &sc.tool else {
            bail!("--scenario {}: needs a [tool] path", p.display());
        };
        let path =
            Trajectory::from_keyframes(&tool.item.path).context("the scenario's tool path")?;
        let cnn = model.cnn.converted::<T>().context("network")?;
        return Ok(LiverSetup {
            cnn,
            source: p.display().to_string(),
            tool_radius_m: tool.item.radius_m,
            device: tool.item.device.clone(),
            path,
            iterations: o.iterations.unwrap_or(model.options.max_iterations.min(25)),
        });
    }
    let h = if o.quick { 0.02 } else { PHANTOM_SPACING_M };
    let cnn = phantom_network::<T>(h)?;
    let (top, cx, cy) = top_centre(&cnn).context("the phantom has no top cell")?;
    let radius = 0.01;
    let z_contact = cnn.position(top)[2] + radius + 0.5 * h;
    Ok(LiverSetup {
        cnn,
        source: format!("built-in phantom, h = {h} m"),
        tool_radius_m: radius,
        device: "falcon".into(),
        path: Trajectory::press(10.0, [cx, cy], z_contact, 0.006).context("press path")?,
        iterations: o.iterations.unwrap_or(25),
    })
}

/// The liver case: the residual after a step load (cell-update CG and the
/// multigrid tick solver, ticks to the target), then the tick's compute
/// over the scenario's press.
pub fn liver_case<T: Real>(o: &LiverOptions) -> Result<LiverReport> {
    progress("liver: building the model");
    let t_build = Instant::now();
    let setup = liver_setup::<T>(o)?;
    let press_point_m = top_centre(&setup.cnn).map(|(n, _, _)| setup.cnn.position(n));
    let build_s = t_build.elapsed().as_secs_f64();
    let nodes = setup.cnn.cell_count();
    progress(&format!(
        "liver: {} nodes ({}), {} iterations per tick",
        nodes, setup.source, setup.iterations
    ));
    let limit = o.residual_limit;
    let (cg_ticks, history, loaded) = cg_residual_ticks(&setup.cnn, setup.iterations, limit)?;
    let (multigrid, mg_residual_ticks) = multigrid_ticks(&setup.cnn, o)?;
    let source = setup.source.clone();
    let (iterations, tool_start_m) = (setup.iterations, setup.path.sample(0.0).0);
    let press = press_ticks(setup, o)?;
    let PressTicks {
        mut times,
        mut cpu,
        mut stage_times,
        contact_ticks,
        fault_ticks,
        max_force,
        passes_per_tick,
        multiply_adds_per_pass,
        run_lengths,
        fast,
        spacing_m,
    } = press;
    // The least time these passes can take at the machine's peak.
    let operator_bound_us = o
        .fma_peak_per_s
        .filter(|_| fast)
        .map(|peak| passes_per_tick * multiply_adds_per_pass as f64 / peak * 1e6);
    let ticks = times.len();
    let compute_us = Percentiles::of(&mut times);
    let compute_cpu_us = Percentiles::of(&mut cpu);
    progress(&format!(
        "liver: tick compute p50 {:.0} us, p99 {:.0} us, max {:.0} us over {ticks} ticks",
        compute_us.p50, compute_us.p99, compute_us.max
    ));
    let stages_us = StagePercentiles::of(&mut stage_times);
    let step_p50 = stages_us.step.p50;
    Ok(LiverReport {
        source,
        nodes,
        spacing_m,
        precision: std::any::type_name::<T>(),
        threads: o.threads,
        solver: if fast {
            "cg, fast kernels"
        } else {
            "cg, reference kernels"
        },
        iterations_per_tick: iterations,
        residual_ticks: mg_residual_ticks,
        residual_ticks_solver: "multigrid mg-cg (hapticell_core::multigrid::residual_ticks)",
        residual_target: RESIDUAL_TARGET,
        residual_tick_limit: limit,
        multigrid,
        residual_ticks_cg: cg_ticks,
        residual_after_ticks_cg: history,
        top_centre_m: press_point_m,
        tool_start_m,
        step_load: StepLoad {
            force_n: [0.0, 0.0, -0.5],
            cells: loaded,
        },
        compute_us,
        compute_cpu_us,
        compute_cpu_note: "CPU time of the whole process per tick (all threads, workers' spinning included)",
        stages_us,
        stages_note: "each stage of the tick from the scene's own stage timers (hapticell_core::haptics::timing), percentiles over the same ticks as compute_us; the stages sum to a little less than the tick (the glue between them, waking the workers)",
        ticks,
        contact_ticks,
        fault_ticks,
        fault_note: "ticks whose physics faulted (non-finite state, or a runaway clamped by the output saturation); the model is reset after each, as the runtime's safety stage does",
        max_force_n: max_force,
        operator_passes_per_tick: fast.then_some(passes_per_tick),
        multiply_adds_per_pass,
        cells_by_run_length: run_lengths,
        operator_bound_us,
        operator_bound_fraction_of_step_p50: operator_bound_us.map(|b| b / step_p50),
        operator_bound_note: "the least time the tick's operator passes can take at the machine's multiply-add peak on these threads (fma_peak), with no memory traffic and no element-wise work: operator_passes_per_tick * multiply_adds_per_pass / peak",
        cells_by_run_length_note: "the share of the cells in runs (consecutive cells of one template) of each length: runs of 1-3 take the fast kernels' per-cell path, 4-7 their 4-lane vectors",
        build_s,
        note: "ticks timed one after another as fast as they run (not in real time), the tool path compressed into them",
    })
}

/// Ticks of the cell-update CG (the tick's budget of iterations each)
/// until the residual after a step load is below [`RESIDUAL_TARGET`]: the
/// count (`None`: more than `limit`), the residual after each tick, and
/// the loaded cells.
fn cg_residual_ticks<T: Real>(
    cnn: &Cnn<T>,
    iterations: usize,
    limit: usize,
) -> Result<(Option<usize>, Vec<f64>, usize)> {
    let mut rcnn = cnn.clone();
    let loaded = apply_step_load(&mut rcnn)?;
    let opts = SolveOptions {
        tolerance: RESIDUAL_TARGET,
        max_iterations: iterations,
        method: Method::Cg,
    };
    let mut cg_ticks = None;
    let mut history = Vec::new();
    let t_res = Instant::now();
    for tick in 1..=limit {
        let r = rcnn.solve_static(&opts);
        history.push(r.relative_residual);
        if r.relative_residual < RESIDUAL_TARGET {
            cg_ticks = Some(tick);
            break;
        }
        if t_res.elapsed().as_secs_f64() > 120.0 {
            break;
        }
    }
    progress(&format!(
        "liver: residual below {RESIDUAL_TARGET:e} after {} ticks",
        cg_ticks.map_or(format!("more than {}", history.len()), |t| t.to_string())
    ));
    Ok((cg_ticks, history, loaded))
}

/// The same with the tick-budgeted multigrid solver (conjugate gradients
/// preconditioned by one V-cycle per tick), and its tick time on one
/// thread and on the case's threads: the report's `multigrid` object and
/// the residual's tick count.
fn multigrid_ticks<T: Real>(
    cnn: &Cnn<T>,
    o: &LiverOptions,
) -> Result<(MultigridReport, Option<usize>)> {
    let limit = o.residual_limit;
    let mut mcnn = cnn.clone();
    mcnn.reset();
    mcnn.clear_forces();
    let mut mg = TickSolver::new(&mut mcnn, TickOptions::method(TickMethod::MgCg))
        .map_err(|e| anyhow::anyhow!("multigrid: {e}"))?;
    apply_step_load(&mut mcnn)?;
    let count = residual_ticks(&mut mcnn, &mut mg, RESIDUAL_TARGET, limit);
    progress(&format!(
        "liver: multigrid (mg-cg): residual below {RESIDUAL_TARGET:e} after {} ticks",
        count
            .ticks
            .map_or(format!("more than {limit}"), |t| t.to_string())
    ));
    let mg_ticks = if o.quick { 20 } else { 200 };
    let time_ticks = |mcnn: &mut Cnn<T>, mg: &mut TickSolver<T>| {
        mcnn.reset();
        mg.restart();
        let mut times = Vec::with_capacity(mg_ticks);
        for _ in 0..mg_ticks {
            let t = Instant::now();
            let r = mg.tick(mcnn);
            times.push(t.elapsed().as_secs_f64() * 1e6);
            std::hint::black_box(r);
        }
        Percentiles::of(&mut times)
    };
    let mg_times = time_ticks(&mut mcnn, &mut mg);
    // The same ticks with the liver case's threads (the kernels' chunks on
    // the worker pool; the multigrid's element-wise loops stay on the
    // calling thread).
    let mut mg_times_t = None;
    if o.threads > 1 {
        let pool = Pool::new(o.threads).context("worker pool")?;
        mcnn.set_executor(ExecHandle(std::sync::Arc::new(pool)));
        mg_times_t = Some(ThreadedTicks {
            threads: o.threads,
            us: time_ticks(&mut mcnn, &mut mg),
        });
    }
    let multigrid = MultigridReport {
        method: "mg-cg (CG preconditioned by one V-cycle, 1 step per tick)",
        residual_ticks: count.ticks,
        residual_history: count.history,
        work_per_tick_sweeps: count.work_per_tick,
        levels_cells: mg.hierarchy().map(|h| h.level_cells()),
        tick_us: mg_times,
        ticks_timed: mg_ticks,
        threads: 1,
        tick_us_threads: mg_times_t,
    };
    Ok((multigrid, count.ticks))
}

/// What the press's ticks measured.
struct PressTicks {
    /// Wall time of each tick (us).
    times: Vec<f64>,
    /// The process's CPU time of each tick (us).
    cpu: Vec<f64>,
    /// Each stage's time of each tick (us), in [`Stage::ALL`]'s order.
    stage_times: [Vec<f64>; 5],
    contact_ticks: usize,
    fault_ticks: usize,
    max_force: f64,
    passes_per_tick: f64,
    multiply_adds_per_pass: u64,
    run_lengths: BTreeMap<&'static str, f64>,
    fast: bool,
    spacing_m: f64,
}

/// The tick's compute over the scenario's press, compressed into
/// `o.ticks` ticks, timed one after another.
fn press_ticks<T: Real>(setup: LiverSetup<T>, o: &LiverOptions) -> Result<PressTicks> {
    let mut cfg = SceneConfig::new(setup.tool_radius_m);
    cfg.device = hapticell_core::haptics::DeviceSpec::preset(&setup.device)
        .unwrap_or_else(hapticell_core::haptics::DeviceSpec::falcon);
    cfg.solve.max_iterations = setup.iterations.max(1);
    let scene = HapticScene::new(setup.cnn, cfg).context("cannot set up the haptic scene")?;
    let mut sim = SceneSim::with_threads(scene, "bench liver", o.threads)
        .map_err(|e| anyhow::anyhow!("{e}"))?;
    let fast = sim.scene().cnn().is_fast() && std::any::type_name::<T>() == "f32";
    let dt = 1e-3;
    let end = setup.path.end_s();
    let mut times = Vec::with_capacity(o.ticks);
    let mut cpu = Vec::with_capacity(o.ticks);
    // Per stage of the tick (read, collide, step, react, render), from the
    // scene's own stage timers (us).
    let mut stage_times: [Vec<f64>; 5] = std::array::from_fn(|_| Vec::with_capacity(o.ticks));
    let mut contact_ticks = 0usize;
    // Ticks whose physics faulted (non-finite, or a runaway clamped by the
    // output saturation); the model is reset after each, as the runtime's
    // safety stage does.
    let mut fault_ticks = 0usize;
    let mut max_force: f64 = 0.0;
    let passes_before = sim.scene().cnn().plan().operator_passes();
    let t_all = Instant::now();
    for k in 0..o.ticks {
        let t_path = end * (k as f64 + 0.5) / o.ticks as f64;
        let (pos, vel) = setup.path.sample(t_path);
        let input = DeviceInput {
            position_m: pos,
            velocity_m_s: vel,
            buttons: 0,
        };
        let (t, c) = (Instant::now(), process_cpu_s());
        let out = sim.tick(&input, dt);
        times.push(t.elapsed().as_secs_f64() * 1e6);
        cpu.push((process_cpu_s() - c) * 1e6);
        if let Some(st) = sim.stage_times() {
            for (v, s) in stage_times.iter_mut().zip(Stage::ALL) {
                v.push(st.get(s) as f64 / 1e3);
            }
        }
        contact_ticks += usize::from(out.contact);
        if out.fault {
            fault_ticks += 1;
            sim.reset();
        }
        let f = out.force_n;
        max_force = max_force.max((f[0] * f[0] + f[1] * f[1] + f[2] * f[2]).sqrt());
        if t_all.elapsed().as_secs_f64() > 60.0 && k >= 10 {
            progress(&format!("liver: stopped after {} ticks (60 s)", k + 1));
            break;
        }
    }
    let passes_per_tick = (sim.scene().cnn().plan().operator_passes() - passes_before) as f64
        / times.len().max(1) as f64;
    let multiply_adds_per_pass = sim.scene().cnn().plan().multiply_adds();
    let run_lengths = run_length_shares(sim.scene().cnn().plan());
    Ok(PressTicks {
        times,
        cpu,
        stage_times,
        contact_ticks,
        fault_ticks,
        max_force,
        passes_per_tick,
        multiply_adds_per_pass,
        run_lengths,
        fast,
        spacing_m: sim.scene().cnn().grid().spacing_m(),
    })
}

/// The share of a plan's cells in runs of length 1, 2-3, 4-7, 8-15, 16-31
/// and 32 or more (the fast kernels' vector widths and per-cell path), by
/// the names of [`RUN_LENGTH_BINS`].
fn run_length_shares(plan: &hapticell_core::kernel::fast::Plan) -> BTreeMap<&'static str, f64> {
    let mut cells = [0usize; 6];
    for r in plan.node_runs() {
        let k = RUN_LENGTH_BINS
            .iter()
            .position(|&(_, hi)| r.len() <= hi)
            .unwrap_or(5);
        cells[k] += r.len();
    }
    let total = plan.cells().max(1) as f64;
    RUN_LENGTH_BINS
        .iter()
        .zip(cells)
        .map(|(&(name, _), c)| (name, c as f64 / total))
        .collect()
}

/// The run-length bins of [`run_length_shares`]: name and longest run.
pub const RUN_LENGTH_BINS: [(&str, usize); 6] = [
    ("1", 1),
    ("2-3", 3),
    ("4-7", 7),
    ("8-15", 15),
    ("16-31", 31),
    ("32+", usize::MAX),
];
