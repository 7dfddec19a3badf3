//! `hapticell view`: the viewer (crate `hapticell-viewer`, behind the
//! `viewer` cargo feature, on by default).

use std::path::PathBuf;

use clap::Args;

/// Options of `hapticell view`.
#[derive(Debug, Args)]
#[cfg_attr(not(feature = "viewer"), allow(dead_code))]
pub struct ViewArgs {
    /// Scenario file (TOML); without it the built-in demo liver.
    pub scenario: Option<PathBuf>,
    /// Render `--frames` frames, save the last one to this PNG and exit.
    #[arg(long, value_name = "FILE.png")]
    pub screenshot: Option<PathBuf>,
    /// Frames to render before the screenshot.
    #[arg(long, default_value_t = 60, value_name = "N")]
    pub frames: u32,
    /// Script the device: the tool presses into the tissue over the first
    /// 60% of the frames, then holds (for screenshots and checks).
    #[arg(long)]
    pub press: bool,
    /// Start with the displacement colour map on.
    #[arg(long)]
    pub colormap: bool,
    /// Start with the node spheres and fixed nodes shown.
    #[arg(long)]
    pub nodes: bool,
    /// Haptic loop rate (Hz).
    #[arg(long, default_value_t = 1000.0, value_name = "HZ")]
    pub rate: f64,
    /// Step the whole network inside every haptic tick (only a coarse
    /// model keeps the rate). Default: the two loops of `hapticell run`, a
    /// physics thread and the tick rendering its contact model.
    #[arg(long)]
    pub single_rate: bool,
    /// Window size in points, WIDTHxHEIGHT.
    #[arg(long, default_value = "1280x800", value_name = "WxH")]
    pub size: String,
    /// Multisampling (1 = off, 4 = smooth edges at about half the frame
    /// rate on a software rasteriser).
    #[arg(long, default_value_t = 1, value_name = "N")]
    pub msaa: u16,
    /// Present without waiting for vertical sync (draw as fast as possible).
    #[arg(long)]
    pub no_vsync: bool,
    /// The camera's direction, YAW,PITCH in degrees (default -90,35: from
    /// the front, 35 degrees above; -90,8 looks along the surface).
    #[arg(long, value_name = "YAW,PITCH", allow_hyphen_values = true)]
    pub view: Option<String>,

    /// Drive the tool from a haptic device instead of the mouse:
    /// `falcon[:N]`, `falcon-emulator` (its hand presses to the press point
    /// and back), `haply[:URL]` or `udp[:ADDR]`; see docs/devices.md.
    #[arg(long, value_name = "SPEC")]
    pub device: Option<String>,

    /// The Falcon's firmware file (see `run --firmware`).
    #[arg(long, value_name = "FILE")]
    pub firmware: Option<PathBuf>,
}

/// Runs `hapticell view`.
#[cfg(feature = "viewer")]
pub fn run(args: ViewArgs) -> anyhow::Result<()> {
    use anyhow::Context;
    let (w, h) = args
        .size
        .split_once('x')
        .and_then(|(w, h)| Some((w.parse::<f32>().ok()?, h.parse::<f32>().ok()?)))
        .filter(|(w, h)| (200.0..=8192.0).contains(w) && (200.0..=8192.0).contains(h))
        .with_context(|| {
            format!(
                "--size {:?}: expected WIDTHxHEIGHT, 200 to 8192 each",
                args.size
            )
        })?;
    if ![1, 2, 4].contains(&args.msaa) {
        anyhow::bail!("--msaa {}: use 1, 2 or 4", args.msaa);
    }
    let view_deg = match &args.view {
        None => None,
        Some(v) => Some(
            v.split_once(',')
                .and_then(|(a, b)| {
                    Some([a.trim().parse::<f32>().ok()?, b.trim().parse::<f32>().ok()?])
                })
                .filter(|[y, p]| y.is_finite() && (-90.0..=90.0).contains(p))
                .with_context(|| {
                    format!("--view {v:?}: expected YAW,PITCH in degrees, pitch -90 to 90")
                })?,
        ),
    };
    // A scenario is loaded and checked before any window opens, so a bad
    // file is a one-line error and a non-zero exit.
    let setup = match &args.scenario {
        Some(path) => Some(scenario_setup(path).map_err(anyhow::Error::msg)?),
        None => None,
    };
    let device = match &args.device {
        None => None,
        Some(spec) => Some(device_source(spec, args.firmware.clone(), args.rate)?),
    };
    let opts = hapticell_viewer::ViewerOptions {
        scenario: args.scenario,
        screenshot: args.screenshot,
        frames: args.frames,
        press: args.press,
        colormap: args.colormap,
        show_nodes: args.nodes,
        rate_hz: args.rate,
        loops: if args.single_rate {
            hapticell_viewer::session::Loops::SingleRate
        } else {
            hapticell_viewer::session::Loops::Two
        },
        window_size: [w, h],
        msaa_samples: args.msaa,
        vsync: !args.no_vsync,
        view_deg,
        device,
        ..Default::default()
    };
    let loader: hapticell_viewer::Loader = std::sync::Arc::new(scenario_setup);
    match setup {
        Some(setup) => hapticell_viewer::run_with(opts, setup, Some(loader))?,
        None => hapticell_viewer::run_with(opts, hapticell_viewer::Setup::demo()?, Some(loader))?,
    }
    Ok(())
}

/// The viewer's `--device`: opened for each model it shows, the
/// falcon-emulator's hand pressing to the setup's press point and back.
#[cfg(feature = "viewer")]
fn device_source(
    spec: &str,
    firmware: Option<PathBuf>,
    rate_hz: f64,
) -> anyhow::Result<hapticell_viewer::DeviceSource> {
    use crate::devices::{self, DeviceChoice, DeviceContext};
    use hapticell_rt::device::Trajectory;
    let choice = DeviceChoice::parse(Some(spec))?;
    if !choice.centred() {
        anyhow::bail!(
            "view --device {spec:?}: use a hand-held device (falcon[:N], falcon-emulator, haply[:URL], udp[:ADDR]); the mouse and --press are the viewer's scripts"
        );
    }
    let open = move |setup: &hapticell_viewer::Setup| {
        let (a, b) = (setup.tool_start_m, setup.press_to_m);
        // Down over 2 s, held 2 s, up over 2 s.
        let keys = [
            [0.0, a[0], a[1], a[2]],
            [2.0, b[0], b[1], b[2]],
            [4.0, b[0], b[1], b[2]],
            [6.0, a[0], a[1], a[2]],
        ];
        let press = Trajectory::from_keyframes(&keys).map_err(|e| e.to_string())?;
        devices::open(
            &choice,
            &DeviceContext {
                spec: setup.device,
                path: Some(&press),
                offset_m: setup.tool_start_m,
                rate_hz,
                firmware: firmware.as_deref(),
                quiet: false,
            },
        )
        .map(|o| o.device)
        .map_err(|e| crate::one_line(&format!("{e:#}")))
    };
    Ok(hapticell_viewer::DeviceSource {
        name: spec.to_string(),
        open: std::sync::Arc::new(open),
    })
}

/// Loads the scenario at `path` (the format of `simulate`) and builds what
/// the viewer opens: the scenario's network with its grid, material,
/// templates and supports, drawn as the boundary faces of its active cubes.
/// The tool is the scenario's `[tool]` (radius, device preset, starting at
/// its first keyframe, a scripted press going to the keyframe nearest the
/// model's centre); without one, a sphere of half a cube edge above the top
/// centre (clear of the whole model), pressing 0.6 cube edges past first
/// contact. The probe plot follows the first `[[probe]]`, else the top
/// centre node. Loads of the scenario are not applied in the viewer (the
/// mouse is the load) and its driven nodes are held at rest, so the model
/// starts and stays at rest until the tool touches it. Errors are one line.
#[cfg(feature = "viewer")]
pub fn scenario_setup(path: &std::path::Path) -> Result<hapticell_viewer::Setup, String> {
    use crate::scenario::Scenario;
    use crate::scenario::build::Model;
    use hapticell_core::NodeId;
    use hapticell_core::haptics::{DeviceSpec, SceneConfig};

    let one_line = |e: &dyn std::fmt::Display| e.to_string().replace('\n', " ");
    let sc = Scenario::load(path).map_err(|e| one_line(&e))?;
    let model = Model::build(&sc).map_err(|e| one_line(&e))?;
    let h = sc.spacing_m;
    let mut cnn = model.cnn;
    // `Model::build` applies the scenario's loads and prescribed
    // displacements at t = 0, for `simulate`. The viewer's haptic thread
    // would step the network under them (a `[[load]]` made the model creep
    // away from rest with the tool nowhere near it): the mouse is the only
    // load here, so the forces go and a driven node is held at rest.
    cnn.clear_forces();
    for d in &model.drives {
        for &n in &d.nodes {
            cnn.fix(n, d.disp.components, [0.0; 3]);
        }
    }
    let cells: Vec<NodeId> = cnn.cells().collect();
    if cells.is_empty() {
        return Err(format!("{}: the model has no cell to draw", path.display()));
    }
    let (mut lo, mut hi) = ([f64::INFINITY; 3], [f64::NEG_INFINITY; 3]);
    for &n in &cells {
        let p = cnn.position(n);
        for a in 0..3 {
            lo[a] = lo[a].min(p[a]);
            hi[a] = hi[a].max(p[a]);
        }
    }
    let centre: [f64; 3] = std::array::from_fn(|a| 0.5 * (lo[a] + hi[a]));
    // The highest node near the vertical line through the centre.
    let top = cells
        .iter()
        .map(|&n| (n, cnn.position(n)))
        .min_by(|a, b| {
            let d = |p: [f64; 3]| (p[0] - centre[0]).powi(2) + (p[1] - centre[1]).powi(2);
            d(a.1).total_cmp(&d(b.1)).then(b.1[2].total_cmp(&a.1[2]))
        })
        .map(|(n, _)| n)
        .ok_or_else(|| format!("{}: the model has no cell to draw", path.display()))?;
    let top_p = cnn.position(top);
    let (radius_m, device, start_m, press_m) = match &sc.tool {
        Some(t) => {
            let tool = &t.item;
            let device = DeviceSpec::preset(&tool.device)
                .ok_or_else(|| format!("{}: unknown device {:?}", path.display(), tool.device))?;
            let start = tool.position_at(tool.path[0][0]);
            let dist = |k: &[f64; 4]| (0..3).map(|a| (k[a + 1] - centre[a]).powi(2)).sum::<f64>();
            let deepest = tool
                .path
                .iter()
                .min_by(|a, b| dist(a).total_cmp(&dist(b)))
                .map(|k| [k[1], k[2], k[3]])
                .unwrap_or(start);
            (tool.radius_m, device, start, deepest)
        }
        None => {
            let r = 0.5 * h;
            let z_contact = top_p[2] + r + 0.5 * h;
            // Start clear of the whole model, not only of the node below.
            let z_start = (z_contact + r).max(hi[2] + 2.0 * r + 0.5 * h);
            (
                r,
                SceneConfig::new(r).device,
                [top_p[0], top_p[1], z_start],
                [top_p[0], top_p[1], z_contact - 0.6 * h],
            )
        }
    };
    let probe = model.probes.first().map(|p| p.node).unwrap_or(top);
    let name = path
        .file_name()
        .map(|f| f.to_string_lossy().into_owned())
        .unwrap_or_else(|| path.display().to_string());
    Ok(hapticell_viewer::Setup {
        label: format!("{name}, h = {} cm, {} nodes", h * 100.0, cells.len()),
        cnn,
        surface: None,
        embedding: None,
        tool_radius_m: radius_m,
        device,
        tool_start_m: start_m,
        press_to_m: press_m,
        probe,
    })
}

/// Runs `hapticell view` (this build has no viewer).
#[cfg(not(feature = "viewer"))]
pub fn run(_args: ViewArgs) -> anyhow::Result<()> {
    anyhow::bail!(
        "this hapticell was built without the viewer (cargo feature `viewer`); rebuild with default features"
    )
}

#[cfg(all(test, feature = "viewer"))]
mod tests {
    use super::scenario_setup;
    use hapticell_rt::Simulation;
    use hapticell_rt::device::DeviceInput;
    use hapticell_rt::scene::SceneSim;
    use hapticell_viewer::session::{ToolLimiter, ViewerSim};
    use std::path::PathBuf;

    fn repo(rel: &str) -> PathBuf {
        PathBuf::from(env!("CARGO_MANIFEST_DIR"))
            .join("../..")
            .join(rel)
    }

    /// Every shipped scenario opened in the viewer starts and stays at rest
    /// on the viewer's haptic scene with the tool at its start (a network
    /// that had the scenario's `[[load]]` applied and stepped drifts).
    #[test]
    fn scenarios_stay_at_rest_in_the_viewer() {
        let have_data = repo("../shared/data/liver.msh").exists();
        let mut checked = 0;
        for rel in [
            "scenarios/example.toml",
            "scenarios/liver-tumour.toml",
            "scenarios/paper/elastic-cube.toml",
            "scenarios/paper/liver-press.toml",
            "scenarios/paper/viscoelastic-rates.toml",
        ] {
            let path = repo(rel);
            if !path.exists() || (rel.contains("liver-tumour") && !have_data) {
                eprintln!("note: {rel} skipped (file or shared data absent)");
                continue;
            }
            let setup = scenario_setup(&path).unwrap_or_else(|e| panic!("{rel}: {e}"));
            for n in setup.cnn.cells() {
                assert_eq!(setup.cnn.force(n), [0.0; 3], "{rel}: a load is left");
            }
            let scene = setup.haptic_scene().unwrap();
            let (mut sim, _tx, _extras) = ViewerSim::new(
                Box::new(SceneSim::new(scene, rel)),
                ToolLimiter::new(setup.tool_start_m),
            );
            let input = DeviceInput {
                position_m: setup.tool_start_m,
                ..DeviceInput::default()
            };
            for tick in 0..100 {
                let out = sim.tick(&input, 1e-3);
                assert!(
                    !out.contact,
                    "{rel}: the tool starts touching (tick {tick})"
                );
                assert_eq!(out.force_n, [0.0; 3], "{rel}");
            }
            let mut field = vec![1.0f32; sim.field_len()];
            sim.write_field(&mut field);
            assert!(field.iter().all(|&u| u == 0.0), "{rel}: moved at rest");
            checked += 1;
        }
        assert!(checked >= 3, "only {checked} scenarios checked");
    }
}
