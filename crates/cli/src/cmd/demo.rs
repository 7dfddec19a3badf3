//! `hapticell demo [--headless] [--duration S] [--out DIR]`: the main job on
//! a built-in default. The phantom liver (`hapticell_mesh::phantom`), resting
//! on a table (its lowest layer of cells fixed), is pressed by a 1 cm
//! spherical tool on a scripted press-hold-release path, in the real-time
//! loop; the outputs (stats.json, force.csv) go to DIR and the stats are
//! printed.

use std::path::PathBuf;

use anyhow::{Context, Result, bail};
use clap::Args;
use hapticell_rt::clock::{PinPolicy, RtPolicy};
use hapticell_rt::device::{ScriptedDevice, Trajectory};
use hapticell_rt::two_loop::TwoLoopConfig;
use serde_json::json;

use crate::live::{LiveRun, Stop, live, prepare_out_dir};
use hapticell_rt::session::{self, Loops, SceneSpec};

/// Options of `hapticell demo`.
#[derive(Debug, Args)]
#[command(
    long_about = "The main job on a built-in default: the phantom liver (22 x 16 x 9 cm) resting \
on a table, pressed 6 mm deep by a 1 cm spherical tool and released, in the real-time haptic loop \
(1000 Hz). Opens the viewer unless --headless (falling back to headless where no display is \
available); headless, writes stats.json and force.csv to the output folder and prints the stats. \
Works on a fresh checkout with no files of its own.",
    after_help = "Exit status: 0 on success; 1 with a one-line reason on bad input or a failure; 2 with one line for a usage error (an unknown option, a missing argument)."
)]
pub struct DemoArgs {
    /// Run without the viewer. Without this flag the viewer opens on the
    /// built-in demo; where no display is available (or the build has no
    /// viewer) the demo says so and runs headless.
    #[arg(long)]
    pub headless: bool,

    /// Run time (s); the press-hold-release path is stretched to fit.
    #[arg(
        long,
        default_value_t = 5.0,
        value_name = "S",
        allow_negative_numbers = true
    )]
    pub duration: f64,

    /// Output folder. Refused if it exists and is not empty, unless --force.
    #[arg(long, short, default_value = "hapticell-out", value_name = "DIR")]
    pub out: PathBuf,

    /// Write into a non-empty output folder (replacing files of the same names).
    #[arg(long)]
    pub force: bool,

    /// Cube edge of the phantom (m); the default 4 mm gives about 24,000
    /// nodes, for the two loops (with --single-rate use 0.02).
    #[arg(
        long,
        default_value_t = 0.004,
        value_name = "H",
        allow_negative_numbers = true
    )]
    pub spacing: f64,

    /// Tick rate (Hz), 100 to 10000.
    #[arg(
        long,
        default_value_t = 1000.0,
        value_name = "HZ",
        allow_negative_numbers = true
    )]
    pub rate: f64,

    /// Relaxation iterations per step at most (default: 4
    /// multigrid-preconditioned CG iterations per physics step with two
    /// loops, 25 CG iterations per tick with --single-rate).
    #[arg(long, value_name = "N")]
    pub iterations: Option<usize>,

    /// Step the whole network inside every haptic tick (the loop's rate is
    /// the physics' rate: use a coarse --spacing such as 0.02). Default: two
    /// loops, a physics thread and the haptic tick rendering its contact
    /// model.
    #[arg(long)]
    pub single_rate: bool,

    /// Also record every tick's device input to `DIR/session.hcrec`.
    #[arg(long)]
    pub record: bool,

    /// Do not ask for real-time priority (SCHED_FIFO) or lock memory.
    #[arg(long)]
    pub no_rt: bool,

    /// Print only errors.
    #[arg(long, short)]
    pub quiet: bool,
}

/// Opens the viewer on the built-in demo; `Ok(Some(why))` when it cannot
/// be opened here (then the demo runs headless).
#[cfg(feature = "viewer")]
fn open_viewer(args: &DemoArgs) -> Result<Option<String>> {
    if !hapticell_viewer::has_display() {
        return Ok(Some(
            "no display: DISPLAY and WAYLAND_DISPLAY are unset".into(),
        ));
    }
    let opts = hapticell_viewer::ViewerOptions {
        rate_hz: args.rate,
        ..Default::default()
    };
    match hapticell_viewer::run(opts) {
        Ok(()) => Ok(None),
        Err(hapticell_viewer::ViewerError::Window(why)) => Ok(Some(why)),
        Err(e) => Err(e.into()),
    }
}

/// This build has no viewer.
#[cfg(not(feature = "viewer"))]
fn open_viewer(_args: &DemoArgs) -> Result<Option<String>> {
    Ok(Some(
        "this build has no viewer: cargo feature `viewer` off".into(),
    ))
}

/// Runs `hapticell demo`.
pub fn run(args: DemoArgs) -> Result<()> {
    if !(args.duration.is_finite() && args.duration > 0.0 && args.duration <= 86_400.0) {
        bail!(
            "--duration {}: must be a positive number of seconds",
            args.duration
        );
    }
    if !(args.spacing.is_finite() && (0.002..=0.04).contains(&args.spacing)) {
        bail!("--spacing {} m: use 0.002 to 0.04 m", args.spacing);
    }
    if !(args.rate.is_finite() && (100.0..=10_000.0).contains(&args.rate)) {
        bail!("--rate {} Hz is out of range: use 100 to 10000", args.rate);
    }
    if !args.headless {
        if let Some(why) = open_viewer(&args)? {
            if !args.quiet {
                eprintln!("the viewer is not available ({why}): running headless");
            }
        } else {
            return Ok(());
        }
    }
    let _lock = prepare_out_dir(&args.out, args.force)?;

    let h = args.spacing;
    // On a table (the lowest layer of cells fixed); the tool presses the
    // top of the right lobe's dome.
    let hapticell_mesh::phantom::OnTable {
        cnn, fixed, dome_m, ..
    } = hapticell_mesh::phantom::on_table::<f64>(h)
        .map_err(|e| anyhow::anyhow!("liver phantom at spacing {h} m: {e}"))?;
    let [cx, cy, z_top] = dome_m;
    let nodes = cnn.cell_count();
    let radius = 0.01;
    let z_contact = z_top + radius + 0.5 * h;
    let path =
        Trajectory::press(args.duration, [cx, cy], z_contact, 0.006).context("press path")?;
    // A recording replays bit for bit only single-rate (see `run`).
    let loops = if args.single_rate || args.record {
        Loops::SingleRate { threads: 1 }
    } else {
        Loops::Two {
            config: TwoLoopConfig {
                threads: TwoLoopConfig::default_threads(),
                ..TwoLoopConfig::default()
            },
            tick_s: 1.0 / args.rate,
        }
    };
    let iterations = args.iterations.unwrap_or(loops.iterations(25));
    let scene = SceneSpec::new(
        radius,
        hapticell_rt::device::DeviceSpec::falcon(),
        iterations,
    );
    // The physics thread steps in f32 (the fast kernels); a single-rate
    // tick in f64, as before.
    let sim = match loops {
        Loops::Two { .. } | Loops::Simulated { .. } => {
            session::simulation(cnn.converted::<f32>()?, &scene, "demo liver", loops)?
        }
        Loops::SingleRate { .. } => session::simulation(cnn, &scene, "demo liver", loops)?,
    };
    let spec = scene.device;
    let keys = path.keyframes();
    let device = ScriptedDevice::new(path, spec, "press-hold-release");
    if !args.quiet {
        println!(
            "demo: phantom liver, {nodes} nodes (h = {h} m, {} fixed on the table), tool r = {radius} m \
             pressing 6 mm at ({cx:.3}, {cy:.3}), {} Hz for {} s",
            fixed, args.rate, args.duration
        );
    }
    live(LiveRun {
        sim,
        device: Box::new(device),
        rate_hz: args.rate,
        duration_s: Some(args.duration),
        out: args.out.clone(),
        record: args.record,
        spec,
        spin_us: 150.0,
        rt: RtPolicy {
            fifo_priority: (!args.no_rt).then_some(80),
            pin: PinPolicy::Auto,
            lock_memory: !args.no_rt,
        },
        quiet: args.quiet,
        extra: vec![(
            "demo".into(),
            json!({"spacing_m": h, "nodes": nodes, "tool_radius_m": radius, "press_depth_m": 0.006,
                   "iterations_per_tick": iterations, "path": keys}),
        )],
        stop: Stop::CtrlC,
    })?;
    Ok(())
}
