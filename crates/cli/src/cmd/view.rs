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
    /// Window size in points, WIDTHxHEIGHT.
    #[arg(long, default_value = "1280x800", value_name = "WxH")]
    pub size: String,
    /// Multisampling (1 = off, 4 = smooth edges).
    #[arg(long, default_value_t = 4, value_name = "N")]
    pub msaa: u16,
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
    if let Some(s) = &args.scenario {
        anyhow::bail!(
            "opening {} in the viewer needs the scenario loader, which is not wired yet; run `hapticell view` for the built-in demo",
            s.display()
        );
    }
    let opts = hapticell_viewer::ViewerOptions {
        scenario: args.scenario,
        screenshot: args.screenshot,
        frames: args.frames,
        press: args.press,
        colormap: args.colormap,
        show_nodes: args.nodes,
        rate_hz: args.rate,
        window_size: [w, h],
        msaa_samples: args.msaa,
        ..Default::default()
    };
    hapticell_viewer::run(opts)?;
    Ok(())
}

/// Runs `hapticell view` (this build has no viewer).
#[cfg(not(feature = "viewer"))]
pub fn run(_args: ViewArgs) -> anyhow::Result<()> {
    anyhow::bail!(
        "this hapticell was built without the viewer (cargo feature `viewer`); rebuild with default features"
    )
}
