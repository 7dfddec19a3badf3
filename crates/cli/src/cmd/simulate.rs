//! `hapticell simulate SCENARIO.toml [--out DIR]`: a scenario run headless,
//! as fast as it goes, with its outputs written to a folder.

use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};
use clap::Args;
use hapticell_core::haptics::{DeviceSpec, HapticScene, SceneConfig, TwoRateScene};
use hapticell_core::{Cnn, NodeId, SolveReport};
use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use serde_json::{Value, json};

use crate::output::history::{ForceSample, force_plot};
use crate::output::plot::{Annotations, Labels, Series, line_plot, plot};
use crate::output::vtk::{VtkMesh, pvd};
use crate::output::{Csv, OutDir, num};
use crate::scenario::build::Model;
use crate::scenario::{Scenario, Solve, memory};

/// Options of `hapticell simulate`.
#[derive(Debug, Args)]
#[command(
    long_about = "Runs a scenario headless, as fast as it can (not in real time), and writes \
its outputs: summary.json, probes.csv, reaction.csv (with [[displacement]]), tool.csv (with \
[tool]), VTK files (result.vtu; for dynamic runs also frames/*.vtu and result.pvd) and PNG \
plots. Scenario files are TOML in SI units (m, s, N, Pa, kg/m^3); see docs/scenario-format.md.",
    after_help = "Exit status: 0 on success; 1 with one line on standard error for bad input or a \
failure, for a bad scenario: error: FILE:LINE: `KEY`: reason; 2 with one line for a usage error."
)]
pub struct SimulateArgs {
    /// The scenario file (TOML; lengths in m, times in s, forces in N,
    /// moduli and tractions in Pa, densities in kg/m^3, viscosity in Pa s).
    pub scenario: PathBuf,

    /// Output folder. Default: `hapticell-out/<scenario file name without
    /// .toml>` in the current folder. Created if missing; refused if it
    /// exists and is not empty, unless --force.
    #[arg(long, short, value_name = "DIR")]
    pub out: Option<PathBuf>,

    /// Write into a non-empty output folder, replacing the files of the same
    /// names (other files are left alone).
    #[arg(long)]
    pub force: bool,

    /// Only load and check the scenario (and build its model); write nothing.
    #[arg(long)]
    pub check: bool,

    /// Skip the VTK files (.vtu, .pvd).
    #[arg(long)]
    pub no_vtk: bool,

    /// Skip the PNG plots.
    #[arg(long)]
    pub no_plots: bool,

    /// Print nothing on success (errors still go to standard error).
    #[arg(long, short)]
    pub quiet: bool,
}

/// Runs `hapticell simulate`.
pub fn run(args: SimulateArgs) -> Result<()> {
    let sc = Scenario::load(&args.scenario)?;
    // Build once before touching the output folder, so that a bad
    // scenario writes nothing.
    let model = Model::build(&sc)?;
    // What the run will take at its peak, against what the machine has.
    let runs = sc.sweep_velocities.as_ref().map_or(1, |v| v.len().max(1)) as u128;
    let need = runs.min(2)
        * memory::run_bytes(
            model.cnn.lattice().len() as u128,
            model.cnn.cell_count() as u128,
            !args.no_vtk,
        );
    if let Some(avail) = memory::available_bytes().map_err(anyhow::Error::msg)?
        && need > avail
    {
        bail!(
            "{}: the run needs about {} MB at its peak, more than the {} MB available (or {}); use a larger spacing{}",
            args.scenario.display(),
            need / 1_000_000,
            avail / 1_000_000,
            memory::MEMORY_LIMIT_ENV,
            if args.no_vtk { "" } else { ", or --no-vtk" }
        );
    }
    if args.check {
        if !args.quiet {
            println!(
                "{}: ok ({} nodes, {} cells, about {} MB at the peak of the run)",
                args.scenario.display(),
                model.cnn.cell_count(),
                model.cnn.grid().active_cube_count(),
                need.div_ceil(1_000_000)
            );
        }
        return Ok(());
    }
    let dir = args
        .out
        .clone()
        .unwrap_or_else(|| default_out(&args.scenario));
    let out = OutDir::prepare(&dir, args.force)?;
    let opts = Outputs {
        vtk: !args.no_vtk,
        plots: !args.no_plots,
    };
    let r = simulate_into(&sc, model, &out, &opts, None)?;
    if !args.quiet {
        print_summary(&out.root, &r.summary);
    }
    Ok(())
}

/// Runs the scenario `sc` (built as `model`) into `out`: every file of
/// `hapticell simulate`, summary.json last. With `stop`, the run ends with
/// an error at the next step after it is set (an interrupt from Python).
pub fn simulate_into(
    sc: &Scenario,
    model: Model,
    out: &OutDir,
    opts: &Outputs,
    stop: Option<&AtomicBool>,
) -> Result<RunResult> {
    match &sc.sweep_velocities {
        None => {
            let mut progress = Progress::new(total_steps(sc), stop);
            // A run that fails leaves no frames of its own behind.
            let frames = out.path("frames");
            let had_frames = frames.exists();
            let r = simulate(sc, model, out, opts, &mut progress).inspect_err(|_| {
                if !had_frames {
                    let _ = std::fs::remove_dir_all(&frames);
                }
            })?;
            progress.finish();
            check_summary(&r.summary, "summary")?;
            out.write("summary.json", pretty(&r.summary).as_bytes())?;
            if let Some(why) = &r.failure {
                bail!("{why} (the unconverged state is in {})", out.root.display());
            }
            Ok(r)
        }
        Some(vs) => sweep(sc, vs, out, opts, stop),
    }
}

/// `hapticell-out/<stem>`.
pub fn default_out(scenario: &Path) -> PathBuf {
    let stem = scenario
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "scenario".into());
    Path::new("hapticell-out").join(stem)
}

fn pretty(v: &Value) -> String {
    let mut s = serde_json::to_string_pretty(v).expect("JSON of plain values");
    s.push('\n');
    s
}

fn print_summary(dir: &Path, s: &Value) {
    let solve = &s["solve"];
    let what = match solve["kind"].as_str() {
        Some("static") => format!(
            "static solve, {} iterations, residual {:.2e}",
            solve["iterations"],
            solve["relative_residual"].as_f64().unwrap_or(f64::NAN)
        ),
        Some("dynamic") => format!(
            "dynamic, {} steps, {} iterations",
            solve["steps"], solve["iterations"]
        ),
        _ => format!(
            "sweep of {} runs",
            s["runs"].as_array().map_or(0, |r| r.len())
        ),
    };
    let when = match s["max_displacement_at"]["t"].as_f64() {
        Some(t) if solve["kind"] == "dynamic" => format!(
            " at t = {t:.4} s (final {:.4e} m)",
            s["final_max_displacement"].as_f64().unwrap_or(f64::NAN)
        ),
        _ => String::new(),
    };
    println!(
        "{}: {} nodes, {} cells; {}; max displacement {:.4e} m{when}; {:.2} s",
        dir.display(),
        s["nodes"],
        s["cells"],
        what,
        s["max_displacement"].as_f64().unwrap_or(f64::NAN),
        solve["wall_time_s"].as_f64().unwrap_or(f64::NAN)
    );
}

/// Which optional outputs to write.
#[derive(Debug, Clone, Copy)]
pub struct Outputs {
    /// VTK files.
    pub vtk: bool,
    /// PNG plots.
    pub plots: bool,
}

/// Progress on standard error once the run has taken more than a second:
/// a bar on a terminal, otherwise (a log, a pipe) a line every 10% or
/// 10 s; and the check of a stop request.
struct Progress<'a> {
    bar: ProgressBar,
    start: Instant,
    shown: bool,
    enabled: bool,
    stop: Option<&'a AtomicBool>,
    /// Without a terminal: steps done, of `total`, the last line's tenth
    /// and time.
    done: u64,
    total: u64,
    line_tenth: u64,
    line_at: Duration,
}

impl<'a> Progress<'a> {
    fn new(total: u64, stop: Option<&'a AtomicBool>) -> Self {
        let bar = ProgressBar::with_draw_target(Some(total.max(1)), ProgressDrawTarget::hidden());
        bar.set_style(
            ProgressStyle::with_template(
                "{elapsed_precise} [{bar:40}] {pos}/{len} steps, eta {eta}",
            )
            .expect("a valid template")
            .progress_chars("=> "),
        );
        Self {
            bar,
            start: Instant::now(),
            shown: false,
            enabled: std::io::stderr().is_terminal(),
            stop,
            done: 0,
            total: total.max(1),
            line_tenth: 0,
            line_at: Duration::ZERO,
        }
    }
    /// One step done; an error if a stop was asked for.
    fn inc(&mut self) -> Result<()> {
        if self.stop.is_some_and(|s| s.load(Ordering::Relaxed)) {
            self.finish();
            bail!("interrupted");
        }
        self.bar.inc(1);
        self.done += 1;
        let elapsed = self.start.elapsed();
        if elapsed <= Duration::from_secs(1) {
            return Ok(());
        }
        if self.enabled {
            if !self.shown {
                self.bar.set_draw_target(ProgressDrawTarget::stderr());
                self.shown = true;
            }
        } else {
            let tenth = self.done * 10 / self.total;
            if tenth > self.line_tenth || elapsed >= self.line_at + Duration::from_secs(10) {
                self.line_tenth = tenth;
                self.line_at = elapsed;
                eprintln!(
                    "progress: {}% ({} of {} steps, {:.1} s)",
                    self.done * 100 / self.total,
                    self.done,
                    self.total,
                    elapsed.as_secs_f64()
                );
            }
        }
        Ok(())
    }
    fn finish(&self) {
        if self.shown {
            self.bar.finish_and_clear();
        }
    }
}

fn total_steps(sc: &Scenario) -> u64 {
    match sc.solve {
        Solve::Static => 1,
        Solve::Dynamic {
            dt_s, duration_s, ..
        } => steps(dt_s, duration_s),
    }
}

fn steps(dt_s: f64, duration_s: f64) -> u64 {
    ((duration_s / dt_s).round() as u64).max(1)
}

/// A probe's name and its `(t, u)` samples (s, m).
pub type ProbeSeries = (String, Vec<(f64, [f64; 3])>);

/// One row of tool.csv: time (s), tool centre (m), force on the tool
/// after the pipeline (N), contact.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ToolSample {
    /// Time (s).
    pub t_s: f64,
    /// The tool centre (m).
    pub center_m: [f64; 3],
    /// The force a device would render (N).
    pub force_n: [f64; 3],
    /// In contact.
    pub contact: bool,
}

/// The result of a run, besides its files: the series behind probes.csv,
/// reaction.csv and tool.csv, as numbers.
#[derive(Clone)]
pub struct RunResult {
    /// summary.json.
    pub summary: Value,
    /// Per probe: `(t, u)` (s, m).
    pub probes: Vec<ProbeSeries>,
    /// `(t, fraction of the first [[displacement]] reached)`.
    pub applied: Vec<(f64, f64)>,
    /// `(t, total reaction on the driven nodes)` (s, N), with
    /// `[[displacement]]`.
    pub reaction: Vec<(f64, [f64; 3])>,
    /// The tool's rows, with `[tool]`.
    pub tool: Vec<ToolSample>,
    /// A velocity sweep's runs, `(velocity m/s, result)`, in order;
    /// empty otherwise.
    pub runs: Vec<(f64, RunResult)>,
    /// Why the run's answer is not one (a static solve that did not
    /// converge), in words; its files are still written.
    pub failure: Option<String>,
}

/// The largest displacement of a run so far: its magnitude (m), when (s)
/// and where.
#[derive(Debug, Clone, Copy)]
struct Peak {
    u_m: f64,
    t_s: f64,
    node: Option<NodeId>,
}

impl Peak {
    fn new() -> Self {
        Self {
            u_m: 0.0,
            t_s: 0.0,
            node: None,
        }
    }
    /// Takes the state at `t_s` into account.
    fn see(&mut self, cnn: &Cnn<f64>, t_s: f64) {
        for n in cnn.cells() {
            let u = cnn.displacement(n);
            let m = (u[0] * u[0] + u[1] * u[1] + u[2] * u[2]).sqrt();
            if m > self.u_m {
                *self = Self {
                    u_m: m,
                    t_s,
                    node: Some(n),
                };
            }
        }
    }
    fn json(&self, cnn: &Cnn<f64>) -> Value {
        match self.node {
            Some(n) => json!({"t": self.t_s, "node": cnn.position(n), "node_index": cnn.ijk(n)}),
            None => Value::Null,
        }
    }
}

/// Why a static solve did not converge, in words, with what to do.
fn static_failure(model: &Model, sc: &Scenario, rep: &SolveReport) -> String {
    let cnn = &model.cnn;
    let mut held = [false; 3];
    for &n in model.fixed_nodes.iter().chain(&model.driven) {
        let c = cnn.fixed(n);
        for (a, h) in held.iter_mut().enumerate() {
            *h |= c.has(a);
        }
    }
    let free: Vec<&str> = ["x", "y", "z"]
        .iter()
        .zip(held)
        .filter(|(_, h)| !h)
        .map(|(a, _)| *a)
        .collect();
    let cause = if model.fixed_nodes.is_empty() && model.driven.is_empty() {
        "the body is not held: nothing stops it moving as a whole under the loads; add a [[fixed]] support (or a [[displacement]])".to_string()
    } else if !free.is_empty() {
        format!(
            "the body is free to move along {}: no support or displacement holds that component; add a [[fixed]] region with it",
            free.join(" and ")
        )
    } else if sc.tolerance < 100.0 * f64::EPSILON {
        format!(
            "the tolerance {:.1e} is below what double precision can reach; use 1e-12 or more",
            sc.tolerance
        )
    } else if rep.iterations >= model.options.max_iterations {
        format!(
            "it needs more than max_iterations = {} iterations; raise [solve] max_iterations or the tolerance",
            model.options.max_iterations
        )
    } else {
        "the solver stalled; check that the loads and supports are balanced and the material is sound".into()
    };
    format!(
        "the static solve did not converge (relative residual {:.3e} after {} iterations, tolerance {:.1e}): {cause}",
        rep.relative_residual, rep.iterations, sc.tolerance
    )
}

/// The network a run steps: plain, owned by a haptic scene (`[tool]`),
/// or by the two-loop haptics in simulated time (`[haptics]
/// physics_period`).
enum Engine {
    Plain(Box<Cnn<f64>>),
    Scene(Box<HapticScene<f64>>),
    TwoRate(Box<TwoRateScene<f64>>),
}

impl Engine {
    fn cnn(&self) -> &Cnn<f64> {
        match self {
            Engine::Plain(c) => c,
            Engine::Scene(s) => s.cnn(),
            Engine::TwoRate(s) => s.physics().cnn(),
        }
    }
    fn cnn_mut(&mut self) -> &mut Cnn<f64> {
        match self {
            Engine::Plain(c) => c,
            Engine::Scene(s) => s.cnn_mut(),
            Engine::TwoRate(s) => s.physics_mut().scene_mut().cnn_mut(),
        }
    }
}

/// Runs one scenario into `out`: the solve (static, or the time steps of
/// a dynamic run), then the series and the summary.
fn simulate(
    sc: &Scenario,
    mut model: Model,
    out: &OutDir,
    opts: &Outputs,
    progress: &mut Progress,
) -> Result<RunResult> {
    let mut run = Run {
        sc,
        out,
        started: Instant::now(),
        mesh: opts.vtk.then(|| VtkMesh::new(&model.cnn)),
        rec: Recorder::new(&model, sc.tool.is_some()),
        files: Vec::new(),
        peak: Peak::new(),
    };
    let solved = match sc.solve {
        Solve::Static => run.solve_static(&mut model, progress)?,
        Solve::Dynamic {
            dt_s,
            duration_s,
            output_every_s,
        } => run.dynamic(&mut model, progress, dt_s, duration_s, output_every_s)?,
    };
    run.write_series(&model, opts)?;
    let summary = run.summary(&model, &solved);
    Ok(RunResult {
        summary,
        probes: run.rec.series,
        applied: run.rec.applied,
        reaction: run.rec.reaction,
        tool: run.rec.tool,
        runs: Vec::new(),
        failure: solved.failure,
    })
}

/// What a run keeps while it solves: where it writes, what it records.
struct Run<'a> {
    sc: &'a Scenario,
    out: &'a OutDir,
    started: Instant,
    mesh: Option<VtkMesh>,
    rec: Recorder,
    files: Vec<String>,
    peak: Peak,
}

/// What a solve leaves for the summary.
struct Solved {
    engine: Engine,
    solve_json: Value,
    tool_json: Option<Value>,
    failure: Option<String>,
}

/// The times of a dynamic run, in steps.
#[derive(Debug, Clone, Copy)]
struct Schedule {
    dt_s: f64,
    steps: u64,
    output_every: u64,
    vtk_every: u64,
}

impl Run<'_> {
    /// One static solve.
    fn solve_static(&mut self, model: &mut Model, progress: &mut Progress) -> Result<Solved> {
        let sc = self.sc;
        model.apply(None);
        let rep = model.cnn.solve_static(&model.options);
        check_state(&model.cnn, 0.0)?;
        check_residual(&rep, 0.0)?;
        progress.inc()?;
        self.peak.see(&model.cnn, 0.0);
        let failure = (!rep.converged).then(|| static_failure(model, sc, &rep));
        if rep.saturated > 0 {
            warn_saturated(&model.cnn, rep.saturated as u64, "the solve");
        }
        self.rec.record(model, &model.cnn, 0.0, 1.0);
        if let Some(m) = &self.mesh {
            self.out
                .write("result.vtu", m.render(&model.cnn, None, true).as_bytes())?;
            self.files.push("result.vtu".into());
        }
        let solve_json = json!({
            "kind": "static",
            "iterations": rep.iterations,
            "relative_residual": rep.relative_residual,
            "converged": rep.converged,
            "saturated": rep.saturated,
            "tolerance": sc.tolerance,
            "method": method_name(sc),
            "wall_time_s": self.started.elapsed().as_secs_f64(),
        });
        Ok(Solved {
            engine: Engine::Plain(Box::new(model.cnn.clone())),
            solve_json,
            tool_json: None,
            failure,
        })
    }

    /// The time steps of a dynamic run, then its last frame and warnings.
    fn dynamic(
        &mut self,
        model: &mut Model,
        progress: &mut Progress,
        dt_s: f64,
        duration_s: f64,
        output_every_s: f64,
    ) -> Result<Solved> {
        let sc = self.sc;
        let mut engine = engine(sc, model)?;
        let steps = self::steps(dt_s, duration_s);
        let output_every = ((output_every_s / dt_s).round() as u64).max(1);
        // VTK frames: every `vtk_every`, or at the output times but at
        // most about 50 of them (an ASCII frame of a large model is
        // megabytes).
        let vtk_every = match sc.vtk_every_s {
            Some(v) => ((v / dt_s).round() as u64).max(1),
            None => output_every.max(steps.div_ceil(50)),
        };
        let when = Schedule {
            dt_s,
            steps,
            output_every,
            vtk_every,
        };
        let mut frames: Vec<(f64, String)> = Vec::new();
        self.rec
            .record(model, engine.cnn(), 0.0, first_fraction(model, 0.0));
        if let Some(t) = &sc.tool {
            self.rec
                .tool_row(0.0, t.item.position_at(0.0), [0.0; 3], false);
        }
        self.frame(engine.cnn(), 0.0, &mut frames)?;
        let mut stats = StepStats::default();
        for s in 1..=steps {
            self.step(model, &mut engine, &mut stats, s, &when)?;
            progress.inc()?;
            if s.is_multiple_of(when.vtk_every) || s == steps {
                self.frame(engine.cnn(), s as f64 * dt_s, &mut frames)?;
            }
        }
        self.write_result(engine.cnn(), steps as f64 * dt_s, &frames)?;
        if stats.saturated > 0 {
            warn_saturated(engine.cnn(), stats.saturated, "the run");
        }
        if stats.unconverged > 0 {
            eprintln!(
                "warning: {} of {} steps stopped short of the tolerance {:.1e} (worst relative residual {:.3e})",
                stats.unconverged, steps, sc.tolerance, stats.max_residual
            );
        }
        let solve_json = json!({
            "kind": "dynamic",
            "steps": steps,
            "dt": dt_s,
            "duration": steps as f64 * dt_s,
            "output_every": output_every as f64 * dt_s,
            "vtk_every": vtk_every as f64 * dt_s,
            "iterations": stats.iterations,
            "relative_residual": stats.last_residual,
            "max_relative_residual": stats.max_residual,
            "unconverged_steps": stats.unconverged,
            "saturated": stats.saturated,
            "tolerance": sc.tolerance,
            "method": method_name(sc),
            "wall_time_s": self.started.elapsed().as_secs_f64(),
        });
        let tool_json = tool_json(sc, &engine, dt_s);
        Ok(Solved {
            engine,
            solve_json,
            tool_json,
            failure: None,
        })
    }

    /// Time step `s` (from 1): the scenario's loads and drives at its
    /// time, the step (through the tool's scene where there is one), the
    /// checks, and the recorded rows.
    fn step(
        &mut self,
        model: &mut Model,
        engine: &mut Engine,
        stats: &mut StepStats,
        s: u64,
        when: &Schedule,
    ) -> Result<()> {
        let (dt_s, t) = (when.dt_s, s as f64 * when.dt_s);
        let output = s.is_multiple_of(when.output_every) || s == when.steps;
        model.apply_on(engine.cnn_mut(), Some(t));
        let rep = match (&mut *engine, &self.sc.tool) {
            (Engine::Scene(scene), Some(tool)) => {
                let o = scene.tick(tool.item.position_at(t), dt_s);
                if let Some(f) = o.fault {
                    bail!("the haptic scene reported a fault at t = {t} s: {f}");
                }
                if output {
                    self.rec.tool_row(t, o.tool_center_m, o.force_n, o.contact);
                }
                Some(o.solve)
            }
            (Engine::TwoRate(scene), Some(tool)) => {
                let stepped = (s - 1).is_multiple_of(u64::from(scene.period_ticks()));
                let o = scene.tick(tool.item.position_at(t), dt_s);
                if let Some(f) = o.fault {
                    bail!("the haptic scene reported a fault at t = {t} s: {f}");
                }
                if output {
                    self.rec.tool_row(t, o.tool_center_m, o.force_n, o.contact);
                }
                stepped.then_some(o.solve)
            }
            (e, _) => Some(e.cnn_mut().step(dt_s, &model.options)),
        };
        if let Some(rep) = &rep {
            check_residual(rep, t)?;
            stats.add(rep);
        }
        check_state(engine.cnn(), t)?;
        self.peak.see(engine.cnn(), t);
        if output {
            self.rec
                .record(model, engine.cnn(), t, first_fraction(model, t));
        }
        Ok(())
    }

    /// A VTK frame at `t` (s), if the run writes frames.
    fn frame(&self, cnn: &Cnn<f64>, t: f64, frames: &mut Vec<(f64, String)>) -> Result<()> {
        if let Some(m) = self.mesh.as_ref().filter(|_| self.sc.vtk_frames) {
            let name = format!("frames/frame_{:06}.vtu", frames.len());
            self.out
                .write(&name, m.render(cnn, Some(t), false).as_bytes())?;
            frames.push((t, name));
        }
        Ok(())
    }

    /// The last state as result.vtu, and the frames' index (result.pvd).
    fn write_result(&mut self, cnn: &Cnn<f64>, t: f64, frames: &[(f64, String)]) -> Result<()> {
        if let Some(m) = &self.mesh {
            self.out
                .write("result.vtu", m.render(cnn, Some(t), true).as_bytes())?;
            self.files.push("result.vtu".into());
            if self.sc.vtk_frames {
                self.out.write("result.pvd", pvd(frames).as_bytes())?;
                self.files.push("result.pvd".into());
                self.files.extend(frames.iter().map(|f| f.1.clone()));
            }
        }
        Ok(())
    }

    /// The recorded series (probes, reaction, tool) and the plots.
    fn write_series(&mut self, model: &Model, opts: &Outputs) -> Result<()> {
        let (out, rec) = (self.out, &self.rec);
        out.write("probes.csv", rec.probes_csv.as_str().as_bytes())?;
        self.files.push("probes.csv".into());
        if let Some(r) = &rec.reaction_csv {
            out.write("reaction.csv", r.as_str().as_bytes())?;
            self.files.push("reaction.csv".into());
        }
        if let Some(r) = &rec.tool_csv {
            out.write("tool.csv", r.as_str().as_bytes())?;
            self.files.push("tool.csv".into());
        }
        if opts.plots {
            let plots = rec.plots(out, model, self.sc)?;
            self.files.extend(plots);
        }
        Ok(())
    }

    /// summary.json's content.
    fn summary(&self, model: &Model, solved: &Solved) -> Value {
        let sc = self.sc;
        let cnn = solved.engine.cnn();
        let mut files_sorted = vec!["summary.json".to_string()];
        files_sorted.extend(self.files.iter().cloned());
        let probes: Vec<Value> = model
            .probes
            .iter()
            .map(|p| {
                json!({
                    "name": p.name,
                    "at": p.at,
                    "node": p.node_m,
                    "node_index": cnn.ijk(p.node),
                    "u": cnn.displacement(p.node),
                })
            })
            .collect();
        let m = &sc.material;
        let mut summary = json!({
            "scenario": sc.source.file.display().to_string(),
            "hapticell_version": env!("CARGO_PKG_VERSION"),
            "nodes": cnn.cell_count(),
            "cells": cnn.grid().active_cube_count(),
            "spacing": cnn.grid().spacing_m(),
            "templates": sc.templates.name(),
            "material": {
                "lambda": m.lambda_pa, "mu": m.mu_pa, "young": m.young(), "poisson": m.poisson(),
                "density": m.density_kg_m3, "viscosity": m.viscosity_pa_s,
            },
            "materials": cnn.grid().materials().len(),
            "solve": solved.solve_json,
            "probes": probes,
            "max_displacement": self.peak.u_m,
            "max_displacement_at": self.peak.json(cnn),
            "final_max_displacement": cnn.max_displacement_m(),
            "fixed_nodes": model.fixed_nodes.len(),
            "driven_nodes": model.driven.len(),
            "files": files_sorted,
        });
        if !model.drives.is_empty() {
            summary["reaction"] = json!(model.drive_reaction(cnn));
        }
        if let Some(t) = &solved.tool_json {
            summary["tool"] = t.clone();
        }
        summary
    }
}

/// The engine of a dynamic run: the plain network, the tool's haptic
/// scene, or the two loops in simulated time.
fn engine(sc: &Scenario, model: &Model) -> Result<Engine> {
    let Some(t) = &sc.tool else {
        return Ok(Engine::Plain(Box::new(model.cnn.clone())));
    };
    let tool = &t.item;
    let mut cfg = SceneConfig::new(tool.radius_m);
    cfg.device = DeviceSpec::preset(&tool.device).expect("the device name was checked at load");
    cfg.solve = model.options;
    if sc.physics_period_steps.is_some() {
        cfg.solve.method = sc.physics_method;
    }
    let scene = HapticScene::new(model.cnn.clone(), cfg).map_err(|e| {
        sc.source
            .error(&t.key, format!("cannot set up the tool: {e}"))
    })?;
    Ok(match sc.physics_period_steps {
        None => Engine::Scene(Box::new(scene)),
        Some(m) => Engine::TwoRate(Box::new(TwoRateScene::new(scene, m))),
    })
}

/// The summary's `tool` object: the session metrics of the tool's force.
fn tool_json(sc: &Scenario, engine: &Engine, dt_s: f64) -> Option<Value> {
    let metrics = match engine {
        Engine::Scene(scene) => Some(scene.metrics()),
        Engine::TwoRate(scene) => Some(scene.renderer().metrics()),
        Engine::Plain(_) => None,
    };
    let (m, t) = (metrics?, sc.tool.as_ref()?);
    Some(json!({
        "radius": t.item.radius_m,
        "device": t.item.device,
        "peak_force_n": m.peak_force_n,
        "peak_raw_force_n": m.peak_raw_force_n,
        "contact_time_s": m.contact_time_s,
        "contacts_started": m.contacts_started,
        "max_indentation_m": m.max_indentation_m,
        "time_above_safe_s": m.time_above_safe_s,
        "safe_force_n": m.safe_force_n,
        "fault_ticks": m.fault_ticks,
        "loops": if sc.physics_period_steps.is_some() { "two" } else { "single-rate" },
        "physics_period": sc.physics_period_steps.map(|m| f64::from(m) * dt_s),
    }))
}

/// The network's output saturated (`|u| = s` on some component): the
/// answer is clipped there.
fn warn_saturated(cnn: &Cnn<f64>, count: u64, what: &str) {
    eprintln!(
        "warning: {what} reached the network's displacement limit ({} m, [model] displacement_scale) {count} time(s): the displacement is clipped there; raise displacement_scale",
        cnn.displacement_scale_m()
    );
}

/// The method the run's solves use: with `[haptics] physics_period` the
/// physics steps' (`mgcg` unless `[solve]` names one), else the
/// scenario's.
fn method_name(sc: &Scenario) -> &'static str {
    if sc.physics_period_steps.is_some() {
        sc.physics_method.name()
    } else {
        sc.method.name()
    }
}

/// The fraction of the first `[[displacement]]` reached at `t_s` (1 if none).
fn first_fraction(model: &Model, t_s: f64) -> f64 {
    model
        .drives
        .first()
        .map_or(1.0, |d| d.disp.fraction_at(t_s))
}

/// A solve whose residual is not a number is no answer (and would read as
/// converged after 0 iterations, or vanish from a maximum).
fn check_residual(rep: &SolveReport, t_s: f64) -> Result<()> {
    if !rep.relative_residual.is_finite() {
        bail!(
            "the solve at t = {t_s} s gave a non-finite residual ({}): a load, displacement or material overflowed",
            rep.relative_residual
        );
    }
    Ok(())
}

/// Every number of summary.json is finite: `serde_json` writes a NaN or an
/// infinity as `null`, so a `null` where no absence is meant is one.
fn check_summary(v: &Value, at: &str) -> Result<()> {
    /// Keys whose `null` means "none".
    const MAY_BE_NULL: [&str; 3] = ["physics_period", "max_displacement_at", "node_index"];
    match v {
        Value::Null if !MAY_BE_NULL.iter().any(|k| at.ends_with(k)) => {
            bail!("a non-finite value in summary.json at `{at}`: the run overflowed")
        }
        Value::Object(m) => m
            .iter()
            .try_for_each(|(k, x)| check_summary(x, &format!("{at}.{k}"))),
        Value::Array(a) => a
            .iter()
            .enumerate()
            .try_for_each(|(i, x)| check_summary(x, &format!("{at}[{i}]"))),
        _ => Ok(()),
    }
}

fn check_state(cnn: &Cnn<f64>, t_s: f64) -> Result<()> {
    if !cnn.is_finite() {
        bail!(
            "the displacement became non-finite at t = {t_s} s (an unstable or ill-posed scenario: check the supports and the material)"
        );
    }
    Ok(())
}

#[derive(Debug, Default)]
struct StepStats {
    iterations: u64,
    last_residual: f64,
    max_residual: f64,
    unconverged: u64,
    saturated: u64,
}

impl StepStats {
    fn add(&mut self, r: &SolveReport) {
        self.iterations += r.iterations as u64;
        self.last_residual = r.relative_residual;
        self.max_residual = self.max_residual.max(r.relative_residual);
        self.unconverged += u64::from(!r.converged);
        self.saturated += r.saturated as u64;
    }
}

/// Rows of probes.csv and reaction.csv, and the series for the plots.
struct Recorder {
    probes_csv: Csv,
    reaction_csv: Option<Csv>,
    tool_csv: Option<Csv>,
    tool: Vec<ToolSample>,
    series: Vec<ProbeSeries>,
    reaction: Vec<(f64, [f64; 3])>,
    applied: Vec<(f64, f64)>,
}

impl Recorder {
    fn new(model: &Model, tool: bool) -> Self {
        Self {
            probes_csv: Csv::new("t,name,ux,uy,uz"),
            reaction_csv: (!model.drives.is_empty()).then(|| Csv::new("t,fx,fy,fz")),
            tool_csv: tool.then(|| Csv::new("t,x,y,z,fx,fy,fz,contact")),
            tool: Vec::new(),
            series: model
                .probes
                .iter()
                .map(|p| (p.name.clone(), Vec::new()))
                .collect(),
            reaction: Vec::new(),
            applied: Vec::new(),
        }
    }

    fn tool_row(&mut self, t: f64, x: [f64; 3], f: [f64; 3], contact: bool) {
        if let Some(csv) = &mut self.tool_csv {
            csv.row(&[
                num(t),
                num(x[0]),
                num(x[1]),
                num(x[2]),
                num(f[0]),
                num(f[1]),
                num(f[2]),
                u8::from(contact).to_string(),
            ]);
            self.tool.push(ToolSample {
                t_s: t,
                center_m: x,
                force_n: f,
                contact,
            });
        }
    }

    fn record(&mut self, model: &Model, cnn: &Cnn<f64>, t: f64, fraction: f64) {
        for (p, s) in model.probes.iter().zip(&mut self.series) {
            let u = cnn.displacement(p.node);
            self.probes_csv
                .row(&[num(t), p.name.clone(), num(u[0]), num(u[1]), num(u[2])]);
            s.1.push((t, u));
        }
        if let Some(csv) = &mut self.reaction_csv {
            let f = model.drive_reaction(cnn);
            csv.row(&[num(t), num(f[0]), num(f[1]), num(f[2])]);
            self.reaction.push((t, f));
        }
        self.applied.push((t, fraction));
    }

    fn plots(&self, out: &OutDir, model: &Model, sc: &Scenario) -> Result<Vec<String>> {
        let is_static = matches!(sc.solve, Solve::Static);
        let run = run_name(sc);
        let mut files = Vec::new();
        if !self.series.is_empty() {
            let mut series = Vec::new();
            if is_static {
                // A profile: the probes in file order along their arc
                // length, each component a line through the named points.
                let mut arc = vec![0.0];
                for w in model.probes.windows(2) {
                    let d = crate::scenario::norm(std::array::from_fn(|a| {
                        w[1].node_m[a] - w[0].node_m[a]
                    }));
                    arc.push(arc.last().copied().unwrap_or(0.0) + d);
                }
                let mm = 1e3;
                for (a, name) in ["ux", "uy", "uz"].iter().enumerate() {
                    series.push(Series {
                        label: (*name).into(),
                        points: self
                            .series
                            .iter()
                            .zip(&arc)
                            .map(|(s, &x)| (x * mm, s.1[0].1[a] * mm))
                            .collect(),
                        markers: true,
                        point_names: if a == 2 {
                            self.series.iter().map(|s| s.0.clone()).collect()
                        } else {
                            Vec::new()
                        },
                        ..Series::default()
                    });
                }
                let title = format!("probe displacements, static: {run}");
                line_plot(
                    &out.path("probes.png"),
                    &Labels {
                        title: &title,
                        x: "distance along the probes, in file order (mm)",
                        y: "displacement (mm)",
                    },
                    &series,
                )?;
            } else {
                for (name, pts) in &self.series {
                    for (a, c) in ["ux", "uy", "uz"].iter().enumerate() {
                        series.push(Series::line(
                            format!("{name} {c}"),
                            pts.iter().map(|&(t, u)| (t, u[a] * 1e3)).collect(),
                        ));
                    }
                }
                let title = format!("probe displacements: {run}");
                line_plot(
                    &out.path("probes.png"),
                    &Labels {
                        title: &title,
                        x: "time (s)",
                        y: "displacement (mm)",
                    },
                    &series,
                )?;
            }
            files.push("probes.png".into());
        }
        if !self.reaction.is_empty() && !is_static {
            let series: Vec<Series> = ["fx", "fy", "fz"]
                .iter()
                .enumerate()
                .map(|(a, c)| {
                    Series::line(*c, self.reaction.iter().map(|&(t, f)| (t, f[a])).collect())
                })
                .collect();
            // A drive's speed changes at once where it starts and stops:
            // the nodes' inertia answers with a one-step spike there.
            let mut notes = Annotations::default();
            for d in &model.drives {
                if let Some(v) = d.disp.velocity_m_s.filter(|v| *v > 0.0) {
                    let stop = d.disp.start_s + crate::scenario::norm(d.disp.value_m) / v;
                    notes.marks.push((d.disp.start_s, "speed step".into()));
                    notes.marks.push((stop, "speed step".into()));
                }
            }
            let title = if notes.marks.is_empty() {
                format!("reaction on the driven nodes: {run}")
            } else {
                format!("reaction on the driven nodes (spikes: inertia at the speed steps): {run}")
            };
            plot(
                &out.path("reaction.png"),
                &Labels {
                    title: &title,
                    x: "time (s)",
                    y: "force (N)",
                },
                &series,
                &notes,
            )?;
            files.push("reaction.png".into());
        }
        if !self.tool.is_empty() {
            let samples: Vec<ForceSample> = self
                .tool
                .iter()
                .map(|s| (s.t_s, s.force_n, s.contact))
                .collect();
            let title = format!("force on the tool after the force pipeline: {run}");
            force_plot(&out.path("tool.png"), &title, &samples, Vec::new())?;
            files.push("tool.png".into());
        }
        Ok(files)
    }
}

/// Which run a plot is of: the scenario's file name, and the drive's
/// velocity when it has one.
fn run_name(sc: &Scenario) -> String {
    let file = sc
        .source
        .file
        .file_name()
        .map_or_else(|| "scenario".into(), |f| f.to_string_lossy().into_owned());
    match sc.displacements.first().and_then(|d| d.item.velocity_m_s) {
        Some(v) => format!("{file}, v = {v} m/s"),
        None => file,
    }
}

/// A velocity sweep: one run per velocity in `DIR/v<velocity>/`, and the
/// combined `sweep.csv`, plots and summary in `DIR`.
fn sweep(
    sc: &Scenario,
    velocities: &[f64],
    out: &OutDir,
    opts: &Outputs,
    stop: Option<&AtomicBool>,
) -> Result<RunResult> {
    let started = Instant::now();
    // The elastic answer at the full displacement: a static solve.
    let mut elastic = Model::build(sc)?;
    elastic.apply(None);
    let rep = elastic.cnn.solve_static(&elastic.options);
    check_state(&elastic.cnn, 0.0)?;
    let elastic_u: Vec<[f64; 3]> = elastic
        .probes
        .iter()
        .map(|p| elastic.cnn.displacement(p.node))
        .collect();
    let full_m = crate::scenario::norm(sc.displacements[0].item.value_m);

    let total: u64 = total_steps(sc) * velocities.len() as u64;
    let mut progress = Progress::new(total, stop);
    let mut runs = Vec::new();
    let mut results = Vec::new();
    let mut csv = Csv::new("velocity,t,applied,name,ux,uy,uz");
    for &v in velocities {
        let scv = sc.with_velocity(v);
        let model = Model::build(&scv)?;
        let label = format!("v{}", num_label(v));
        let sub = out.sub(&label)?;
        let r = simulate(&scv, model, &sub, opts, &mut progress)
            .with_context(|| format!("the run at velocity {v} m/s"))?;
        sub.write("summary.json", pretty(&r.summary).as_bytes())?;
        for (name, pts) in &r.probes {
            for (&(t, u), &(_, f)) in pts.iter().zip(&r.applied) {
                csv.row(&[
                    num(v),
                    num(t),
                    num(f * full_m),
                    name.clone(),
                    num(u[0]),
                    num(u[1]),
                    num(u[2]),
                ]);
            }
        }
        let mut s = r.summary.clone();
        s["velocity"] = json!(v);
        s["dir"] = json!(label);
        runs.push(s);
        results.push((v, r));
    }
    progress.finish();
    out.write("sweep.csv", csv.as_str().as_bytes())?;
    let mut files = vec!["summary.json".to_string(), "sweep.csv".into()];
    if opts.plots {
        files.extend(sweep_plots(out, &results, &elastic_u, full_m)?);
    }
    let first = &results[0].1.summary;
    let elastic_probes: Vec<Value> = elastic
        .probes
        .iter()
        .zip(&elastic_u)
        .map(|(p, u)| json!({"name": p.name, "node": p.node_m, "u": u}))
        .collect();
    let max_disp = runs
        .iter()
        .filter_map(|r| r["max_displacement"].as_f64())
        .fold(0.0, f64::max);
    let mut solve = first["solve"].clone();
    solve["wall_time_s"] = json!(started.elapsed().as_secs_f64());
    let summary = json!({
        "scenario": sc.source.file.display().to_string(),
        "hapticell_version": env!("CARGO_PKG_VERSION"),
        "nodes": first["nodes"],
        "cells": first["cells"],
        "spacing": first["spacing"],
        "templates": first["templates"],
        "material": first["material"],
        "solve": solve,
        "probes": first["probes"],
        "max_displacement": max_disp,
        "sweep": {
            "velocity": velocities,
            "applied_displacement": full_m,
            "elastic": {
                "relative_residual": rep.relative_residual,
                "converged": rep.converged,
                "probes": elastic_probes,
            },
        },
        "runs": runs,
        "files": files,
    });
    check_summary(&summary, "summary")?;
    out.write("summary.json", pretty(&summary).as_bytes())?;
    Ok(RunResult {
        summary,
        probes: Vec::new(),
        applied: Vec::new(),
        reaction: Vec::new(),
        tool: Vec::new(),
        runs: results,
        failure: None,
    })
}

/// The sweep's plots per probe: uz against time and against the applied
/// displacement (m) at each velocity, with the static elastic answer.
fn sweep_plots(
    out: &OutDir,
    results: &[(f64, RunResult)],
    elastic_u: &[[f64; 3]],
    full_m: f64,
) -> Result<Vec<String>> {
    let mut files = Vec::new();
    for (pi, (name, _)) in results[0].1.probes.iter().enumerate() {
        let vs_t: Vec<Series> = results
            .iter()
            .map(|(v, r)| {
                Series::line(
                    format!("v = {v} m/s"),
                    r.probes[pi].1.iter().map(|&(t, u)| (t, u[2])).collect(),
                )
            })
            .collect();
        let title = format!("probe {name}: uz under the same displacement at several velocities");
        let f1 = format!("sweep_{name}.png");
        line_plot(
            &out.path(&f1),
            &Labels {
                title: &title,
                x: "time (s)",
                y: "uz (m)",
            },
            &vs_t,
        )?;
        let mut vs_d: Vec<Series> = results
            .iter()
            .map(|(v, r)| {
                Series::line(
                    format!("v = {v} m/s"),
                    r.probes[pi]
                        .1
                        .iter()
                        .zip(&r.applied)
                        .map(|(&(_, u), &(_, f))| (f * full_m, u[2]))
                        .collect(),
                )
            })
            .collect();
        vs_d.push(Series::dashed(
            "elastic (static)",
            vec![(0.0, 0.0), (full_m, elastic_u[pi][2])],
        ));
        let title = format!("probe {name}: uz against the applied displacement");
        let f2 = format!("sweep_{name}_vs_applied.png");
        line_plot(
            &out.path(&f2),
            &Labels {
                title: &title,
                x: "applied displacement (m, along the first [[displacement]])",
                y: "uz (m)",
            },
            &vs_d,
        )?;
        files.extend([f1, f2]);
    }
    Ok(files)
}

/// A velocity as a folder name: `0.05` -> `0.05`, no exponent, no slash.
fn num_label(v: f64) -> String {
    let s = format!("{v}");
    s.replace(['/', '\\'], "_")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_run_that_fails_leaves_no_frames_behind() {
        let text = r#"
[material]
young = 1800.0
poisson = 0.45
[domain]
box = { min = [0.0, 0.0, 0.0], max = [0.02, 0.02, 0.01] }
spacing = 0.005
[[fixed]]
box = { min = [-1.0, -1.0, -0.001], max = [1.0, 1.0, 0.001] }
[solve]
kind = "dynamic"
dt = 0.001
duration = 0.05
"#;
        let dir = std::env::temp_dir().join(format!("hapticell-frames-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let sc = Scenario::parse(&dir.join("s.toml"), text.into()).unwrap();
        let out = OutDir::prepare(&dir, false).unwrap();
        let opts = Outputs {
            vtk: true,
            plots: false,
        };
        // Stopped at once: the frame at t = 0 is written, then the first
        // step fails.
        let stop = AtomicBool::new(true);
        let r = simulate_into(&sc, Model::build(&sc).unwrap(), &out, &opts, Some(&stop));
        assert!(r.is_err());
        assert!(!dir.join("frames").exists(), "frames left behind");
        assert!(!dir.join("summary.json").exists());
        // Run to the end, the frames are there.
        let done = simulate_into(&sc, Model::build(&sc).unwrap(), &out, &opts, None).unwrap();
        assert!(dir.join("frames/frame_000000.vtu").exists());
        assert_eq!(done.summary["solve"]["steps"], 50);
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
