//! `hapticell run SCENARIO.toml [--device scripted:FILE | udp:ADDR] [--rate HZ]
//! [--duration S] [--out DIR]`: the real-time haptic loop without a window.
//!
//! The scenario's network and tool become a haptic scene stepped by the
//! runtime's haptic thread (`hapticell_rt`); `stats.json` (with the
//! per-stage percentiles of the tick, `stages_us`) and `force.csv` go to
//! the output folder, and the summary prints each stage's p50/p99/max.
//! See `docs/runtime.md`.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use clap::Args;
use hapticell_core::haptics::{self};
use hapticell_core::{Cnn, Real};
use hapticell_rt::Simulation;
use hapticell_rt::clock::{PinPolicy, RtPolicy};
use hapticell_rt::device::Trajectory;
use hapticell_rt::record::{self, Recording};
use hapticell_rt::session::{self, Loops, SceneSpec};
use hapticell_rt::two_loop::TwoLoopConfig;
use serde_json::{Value, json};

use crate::devices::{self, DeviceChoice, DeviceContext};
use crate::live::{LiveRun, Stop, live, prepare_out_dir};
use crate::scenario::Scenario;
use crate::scenario::build::Model;

/// Options of `hapticell run`.
#[derive(Debug, Args)]
#[command(
    long_about = "The real-time haptic loop without a window: the scenario's tissue and tool, \
stepped by a haptic thread at a fixed rate on absolute deadlines. The device is the scenario's \
[tool] path unless --device says otherwise: `scripted:FILE` (a CSV of t,x,y,z keyframes, linear \
in between), `udp:ADDR` (a device bridge speaking the hapticell device protocol, see \
docs/device-protocol.md; `udp` alone binds 127.0.0.1:47800), `falcon[:N]` (a Novint Falcon on \
USB, driven natively; it needs Novint's firmware file, --firmware), `falcon-emulator` (a \
software Falcon whose hand follows the scenario's tool path) or `haply[:URL]` (a Haply Inverse3 \
through Haply's Inverse Service); see docs/devices.md. Writes stats.json (rate, period and \
compute percentiles, the percentiles of each stage of the tick: read, collide, step, react, \
render; overruns by cause, watchdog events) and force.csv (t,x,y,z,fx,fy,fz,contact) to the \
output folder. Ctrl-C stops the run cleanly.",
    after_help = "Exit status: 0 on success; 1 with a one-line reason on bad input or a failure; 2 with one line for a usage error (an unknown option, a missing argument)."
)]
pub struct RunArgs {
    /// The scenario file (TOML, SI units).
    pub scenario: PathBuf,

    /// The device: `scripted:FILE`, `udp[:ADDR]`, `falcon[:N]`,
    /// `falcon-emulator` or `haply[:URL]` (default: the scenario's `[tool]`
    /// path). `hapticell devices` lists what is attached.
    #[arg(long, value_name = "SPEC")]
    pub device: Option<String>,

    /// The Novint Falcon's firmware image (Novint's, not shipped: see
    /// docs/devices.md), loaded when the Falcon has none running. Default:
    /// $HAPTICELL_FALCON_FIRMWARE, then `[falcon] firmware` in
    /// ~/.config/hapticell/devices.toml.
    #[arg(long, value_name = "FILE")]
    pub firmware: Option<PathBuf>,

    /// Tick rate (Hz), 100 to 10000.
    #[arg(
        long,
        default_value_t = 1000.0,
        value_name = "HZ",
        allow_negative_numbers = true
    )]
    pub rate: f64,

    /// Run time (s). Default: to the end of a scripted path (the
    /// falcon-emulator's hand follows the scenario's); until Ctrl-C for a
    /// hand-held device.
    #[arg(long, value_name = "S", allow_negative_numbers = true)]
    pub duration: Option<f64>,

    /// Output folder (default `hapticell-out/<scenario name>-run`). Refused if
    /// it exists and is not empty, unless --force.
    #[arg(long, short, value_name = "DIR")]
    pub out: Option<PathBuf>,

    /// Write into a non-empty output folder (replacing files of the same names).
    #[arg(long)]
    pub force: bool,

    /// Also record every tick's device input to `DIR/session.hcrec`, for replay.
    #[arg(long)]
    pub record: bool,

    /// Instead of running in real time, replay this recording through the
    /// scenario as fast as possible (at the recorded rate; --rate is
    /// ignored) and write force.csv.
    #[arg(long, value_name = "FILE", conflicts_with_all = ["device", "record"])]
    pub replay: Option<PathBuf>,

    /// Relaxation iterations per physics step at most (default: the
    /// scenario's `max_iterations`, capped at 4 multigrid-preconditioned CG
    /// iterations with two loops, at 25 CG iterations per tick with
    /// --single-rate). At least 2: one iteration per tick lets a fine model
    /// run away (`hapticell_core::haptics::MIN_TICK_ITERATIONS`).
    #[arg(long, value_name = "N")]
    pub iterations: Option<usize>,

    /// Scene position of the device origin (a udp device's zero, a
    /// Falcon's or an Inverse3's workspace centre) (m), as X,Y,Z
    /// (default: the first point of the scenario's tool path, or just above
    /// the top centre of the model).
    #[arg(long, value_name = "X,Y,Z", allow_hyphen_values = true)]
    pub offset: Option<String>,

    /// Spin this long before each deadline instead of sleeping (us).
    #[arg(long, default_value_t = 150.0, value_name = "US")]
    pub spin_us: f64,

    /// Threads of the network's step: with two loops the physics thread
    /// and N-1 persistent workers (default 2, or 1 on a one-core machine);
    /// with --single-rate the haptic thread and N-1 workers (default 1).
    /// 1 to 64.
    #[arg(long, value_name = "N")]
    pub threads: Option<usize>,

    /// Step the whole network inside every haptic tick, as before the two
    /// loops: the loop's rate is then the physics' rate (a large model
    /// cannot keep 1 kHz). Default: two loops, a physics thread at its own
    /// rate and the haptic tick rendering its contact model.
    #[arg(long)]
    pub single_rate: bool,

    /// Two loops: no new contact model from the physics thread for this
    /// long (s) ramps the force to zero, as a silent device does.
    #[arg(
        long,
        default_value_t = 0.1,
        value_name = "S",
        allow_negative_numbers = true
    )]
    pub physics_timeout: f64,

    /// Two loops: the physics thread's time step and period at the start
    /// and at least (s), at most 0.04; it grows when a step takes longer (up
    /// to 0.04 s).
    #[arg(
        long,
        default_value_t = TwoLoopConfig::default().period_s,
        value_name = "S",
        allow_negative_numbers = true
    )]
    pub physics_period: f64,

    /// Working precision of the network: `f32` (default; the fast SIMD
    /// kernels) or `f64` (the reference kernels).
    #[arg(long, default_value = "f32", value_name = "P")]
    pub precision: String,

    /// Do not ask for real-time priority (SCHED_FIFO) or lock memory.
    #[arg(long)]
    pub no_rt: bool,

    /// Pin the haptic thread: `auto` (only with 4+ cores), `off`, or a core number.
    #[arg(long, default_value = "auto", value_name = "CORE")]
    pub pin: String,

    /// No live status line, no summary.
    #[arg(long, short)]
    pub quiet: bool,
}

/// What a scenario gives the runtime.
pub struct Prepared {
    /// The simulation.
    pub sim: Box<dyn Simulation>,
    /// The scripted path of the scenario's tool, if any.
    pub path: Option<Trajectory>,
    /// Device limits.
    pub spec: hapticell_rt::device::DeviceSpec,
    /// A default scene offset for device frames centred on zero (m).
    pub offset_m: [f64; 3],
    /// Short name.
    pub label: String,
}

fn parse_vec3(s: &str) -> Result<[f64; 3]> {
    let v: Vec<f64> = s
        .split(',')
        .map(|x| x.trim().parse::<f64>())
        .collect::<Result<_, _>>()
        .with_context(|| format!("--offset {s:?}: expected X,Y,Z in metres"))?;
    if v.len() != 3 || !v.iter().all(|x| x.is_finite()) {
        bail!("--offset {s:?}: expected three finite numbers X,Y,Z in metres");
    }
    Ok([v[0], v[1], v[2]])
}

fn prepare(args: &RunArgs, centred_device: bool) -> Result<Prepared> {
    let sc = Scenario::load(&args.scenario).map_err(|e| anyhow::anyhow!("{e}"))?;
    let model = Model::build(&sc).map_err(|e| anyhow::anyhow!("{e}"))?;
    let cnn = model.cnn;
    let (radius, device, path) = match &sc.tool {
        Some(t) => (
            t.item.radius_m,
            t.item.device.clone(),
            Some(Trajectory::from_keyframes(&t.item.path).context("the scenario's tool path")?),
        ),
        None => (0.01, "falcon".to_string(), None),
    };
    let h = cnn.grid().spacing_m();
    let offset_m = match (&args.offset, &path) {
        (Some(s), _) => parse_vec3(s)?,
        (None, Some(p)) => p.sample(0.0).0,
        (None, None) => top_centre(&cnn, radius + 0.5 * h),
    };
    // A recording replays bit for bit only when each tick computes its
    // force from its own inputs: --record (and replay) run single-rate.
    let loops = if args.single_rate || args.record || args.replay.is_some() {
        Loops::SingleRate {
            threads: args.threads.unwrap_or(1),
        }
    } else {
        Loops::Two {
            config: TwoLoopConfig {
                threads: args.threads.unwrap_or_else(TwoLoopConfig::default_threads),
                stall_timeout_s: args.physics_timeout,
                period_s: args.physics_period,
                ..TwoLoopConfig::default()
            },
            tick_s: 1.0 / args.rate,
        }
    };
    let iterations = args
        .iterations
        .unwrap_or(loops.iterations(model.options.max_iterations));
    let label = args
        .scenario
        .file_stem()
        .map_or("scenario".into(), |s| s.to_string_lossy().into_owned());
    let mut scene = SceneSpec::new(
        radius,
        haptics::DeviceSpec::preset(&device).unwrap_or_else(haptics::DeviceSpec::falcon),
        iterations,
    );
    if centred_device {
        scene.scene_offset_m = offset_m;
    }
    let sim = match args.precision.as_str() {
        "f32" => session::simulation(
            cnn.converted::<f32>().context("network")?,
            &scene,
            &label,
            loops,
        ),
        "f64" => session::simulation(cnn, &scene, &label, loops),
        p => bail!("--precision {p:?}: use f32 or f64"),
    }?;
    let spec = scene.device;
    Ok(Prepared {
        sim,
        path,
        spec,
        offset_m,
        label,
    })
}

/// The point `above_m` over the centre of the model's top (m).
pub fn top_centre<T: Real>(cnn: &Cnn<T>, above_m: f64) -> [f64; 3] {
    let (mut lo, mut hi) = ([f64::INFINITY; 3], [f64::NEG_INFINITY; 3]);
    for n in cnn.cells() {
        let p = cnn.position(n);
        for a in 0..3 {
            lo[a] = lo[a].min(p[a]);
            hi[a] = hi[a].max(p[a]);
        }
    }
    [
        0.5 * (lo[0] + hi[0]),
        0.5 * (lo[1] + hi[1]),
        hi[2] + above_m,
    ]
}

fn rt_policy(args_no_rt: bool, pin: &str) -> Result<RtPolicy> {
    let pin = match pin {
        "auto" => PinPolicy::Auto,
        "off" | "none" => PinPolicy::Off,
        s => PinPolicy::Core(
            s.parse()
                .with_context(|| format!("--pin {s:?}: expected auto, off or a core number"))?,
        ),
    };
    Ok(RtPolicy {
        fifo_priority: (!args_no_rt).then_some(80),
        pin,
        lock_memory: !args_no_rt,
    })
}

/// Runs `hapticell run`.
pub fn run(args: RunArgs) -> Result<()> {
    run_with(args, Stop::CtrlC).map(|_| ())
}

/// Runs `hapticell run` with `stop` ending it early; returns stats.json's
/// value (a replay's is `null`: it writes force.csv only).
pub fn run_with(args: RunArgs, stop: Stop) -> Result<Value> {
    let out = args.out.clone().unwrap_or_else(|| {
        let stem = args
            .scenario
            .file_stem()
            .map_or("scenario".into(), |s| s.to_string_lossy().into_owned());
        PathBuf::from("hapticell-out").join(format!("{stem}-run"))
    });
    if !(args.rate.is_finite() && (100.0..=10_000.0).contains(&args.rate)) {
        bail!("--rate {} Hz is out of range: use 100 to 10000", args.rate);
    }
    let least = hapticell_core::haptics::MIN_TICK_ITERATIONS.0;
    if let Some(n) = args.iterations
        && n < least
    {
        bail!(
            "--iterations {n} is too few: a dynamic tick needs at least {least} CG iterations (with one, a fine model runs away; see docs/safety.md)"
        );
    }
    if let Some(d) = args.duration
        && !(d.is_finite() && d > 0.0)
    {
        bail!("--duration {d}: must be a positive number of seconds");
    }
    if !(args.physics_timeout.is_finite() && args.physics_timeout > 0.0) {
        bail!(
            "--physics-timeout {}: must be a positive number of seconds",
            args.physics_timeout
        );
    }
    let longest = TwoLoopConfig::default().max_period_s;
    if !(args.physics_period.is_finite()
        && args.physics_period >= 1.0 / args.rate
        && args.physics_period <= longest)
    {
        bail!(
            "--physics-period {}: must be from one tick (1/--rate) to {longest} s",
            args.physics_period
        );
    }
    if let Some(n) = args.threads
        && !(1..=64).contains(&n)
    {
        bail!("--threads {n}: use 1 to 64");
    }
    if let Some(rec) = &args.replay {
        return replay_run(&args, rec, &out).map(|()| Value::Null);
    }
    let choice = DeviceChoice::parse(args.device.as_deref())?;
    let rt = rt_policy(args.no_rt, &args.pin)?;
    let prep = prepare(&args, choice.centred())?;
    let opened = devices::open(
        &choice,
        &DeviceContext {
            spec: prep.spec,
            path: prep.path.as_ref(),
            offset_m: prep.offset_m,
            rate_hz: args.rate,
            firmware: args.firmware.as_deref(),
            quiet: args.quiet,
        },
    )
    .with_context(|| match &args.device {
        Some(spec) => format!("--device {spec}"),
        None => args.scenario.display().to_string(),
    })?;
    // A script runs to its end; a hand-held device until Ctrl-C.
    let duration = args
        .duration
        .or(opened.script_end_s.map(|e| e.max(1.0 / args.rate)));
    let device = opened.device;
    let _lock = prepare_out_dir(&out, args.force)?;
    live(LiveRun {
        sim: prep.sim,
        device,
        rate_hz: args.rate,
        duration_s: duration,
        out,
        record: args.record,
        spec: prep.spec,
        spin_us: args.spin_us,
        rt,
        quiet: args.quiet,
        extra: vec![
            (
                "scenario".into(),
                json!(args.scenario.display().to_string()),
            ),
            ("label".into(), json!(prep.label)),
        ],
        stop,
    })
    .map(|(_, stats)| stats)
}

fn replay_run(args: &RunArgs, rec_path: &Path, out: &Path) -> Result<()> {
    let rec = Recording::read(rec_path).map_err(|e| anyhow::anyhow!("{e}"))?;
    let prep = prepare(args, false)?;
    if prep.sim.nodes() as u64 != rec.header.nodes {
        bail!(
            "{} was recorded on {} nodes but {} builds {}: replay needs the same scenario",
            rec_path.display(),
            rec.header.nodes,
            args.scenario.display(),
            prep.sim.nodes()
        );
    }
    let _lock = prepare_out_dir(out, args.force)?;
    let fin = out.join("force.csv");
    let tmp = out.join("force.csv.tmp");
    let f =
        std::fs::File::create(&tmp).with_context(|| format!("cannot create {}", tmp.display()))?;
    let (summary, w) = record::replay(prep.sim, &rec, std::io::BufWriter::new(f))
        .with_context(|| format!("cannot write {}", tmp.display()))?;
    let f = w
        .into_inner()
        .map_err(|e| anyhow::anyhow!("cannot write {}: {e}", tmp.display()))?;
    f.sync_all().ok();
    std::fs::rename(&tmp, &fin).with_context(|| format!("cannot write {}", fin.display()))?;
    if !args.quiet {
        println!(
            "replayed {} ticks of {} ({} bytes after the last complete record ignored); max force {:.3} N; wrote {}",
            summary.ticks,
            rec_path.display(),
            rec.ignored_bytes,
            summary.max_force_n,
            fin.display()
        );
    }
    Ok(())
}
