//! # hapticell-viewer
//!
//! The graphics loop of the paper (Fig. 1, 10-12): a liver surface linked
//! to the physical model, drawn while the haptic loop runs on its own
//! thread. The mouse is the device: a left drag moves the tool in the view
//! plane, the wheel moves it in depth; or a haptic device does
//! ([`ViewerOptions::device`]). The tool is drawn where the haptic thread
//! has it, and the viewer only ever reads the haptic thread's latest
//! published frame.
//!
//! Rendering: eframe/egui with wgpu; the 3D view is one lit, depth-tested
//! triangle pipeline drawn from an egui paint callback.
//!
//! Entry points: [`run`] opens the built-in demo, [`run_with`] any
//! [`Setup`]. With [`ViewerOptions::screenshot`] set, the viewer draws
//! [`ViewerOptions::frames`] frames, saves the last one as a PNG and exits
//! (for headless checks under Xvfb).
//!
//! On the web (`wasm32`, the `web` module) the same application runs in a canvas,
//! the scene stepped in its frames ([`session::Loops::Stepped`]).

#![warn(missing_docs)]

pub mod app;
pub mod camera;
pub mod geometry;
pub mod model;
pub mod page;
pub mod profile;
pub mod render;
pub mod session;
pub mod setup;
#[cfg(target_arch = "wasm32")]
pub mod web;

use std::path::{Path, PathBuf};
use std::sync::Arc;
#[cfg(not(target_arch = "wasm32"))]
use std::sync::Mutex;

pub use setup::{Setup, SetupError};

/// The depth format of the 3D view (eframe's 24-bit depth buffer).
pub const DEPTH_FORMAT: eframe::wgpu::TextureFormat = eframe::wgpu::TextureFormat::Depth24Plus;

/// CG iterations per haptic tick (the tick's relaxation budget).
pub const SOLVE_ITERATIONS: usize = 25;

/// Opens a scenario or model file as a [`Setup`] (given by the command
/// line, which knows the file formats); errors are one line.
pub type Loader = Arc<dyn Fn(&Path) -> Result<Setup, String> + Send + Sync>;

/// How the viewer runs.
#[derive(Debug, Clone, PartialEq)]
pub struct ViewerOptions {
    /// The scenario or model file shown in the open-file field.
    pub scenario: Option<PathBuf>,
    /// Save the last of [`Self::frames`] frames here (PNG) and exit.
    pub screenshot: Option<PathBuf>,
    /// Frames to draw before the screenshot.
    pub frames: u32,
    /// Give up on a screenshot after this many seconds.
    pub screenshot_timeout_s: u64,
    /// Script the device: the tool moves from its start to the setup's
    /// press point over the first 60% of [`Self::frames`], then holds.
    pub press: bool,
    /// Start with the displacement colour map on.
    pub colormap: bool,
    /// Start with the node spheres and fixed nodes shown.
    pub show_nodes: bool,
    /// Haptic loop rate (Hz).
    pub rate_hz: f64,
    /// How the haptic scene is stepped: the two loops (default) or
    /// single-rate.
    pub loops: session::Loops,
    /// Window size (points).
    pub window_size: [f32; 2],
    /// Multisampling of the whole window (1 = off, the default: on a
    /// software rasteriser 4x multisampling costs about half the frame
    /// rate).
    pub msaa_samples: u16,
    /// Wait for the display's vertical sync before presenting (`false`:
    /// present at once, as fast as frames are drawn).
    pub vsync: bool,
    /// The camera's yaw and pitch (degrees) about the model, instead of
    /// the default view from the front and above (-90, 35).
    pub view_deg: Option<[f32; 2]>,
    /// The camera's zoom over the default framing of the model (1: the
    /// model's bounding sphere fills the view's height).
    pub zoom: f32,
    /// A haptic device to drive the scene instead of the mouse (a Falcon,
    /// its emulator, an Inverse3, a UDP bridge), opened for each model.
    pub device: Option<DeviceSource>,
}

/// Opens the device that drives a [`Setup`]'s tool: it reports positions
/// around zero, which the scene offsets to the setup's tool start.
pub type DeviceOpener =
    Arc<dyn Fn(&Setup) -> Result<Box<dyn hapticell_rt::device::Device>, String> + Send + Sync>;

/// A device for [`ViewerOptions::device`]: its name and how to open it.
#[derive(Clone)]
pub struct DeviceSource {
    /// What the side panel shows (`falcon:0`, `falcon-emulator`).
    pub name: String,
    /// Opens it for a setup.
    pub open: DeviceOpener,
}

impl std::fmt::Debug for DeviceSource {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("DeviceSource")
            .field("name", &self.name)
            .finish()
    }
}

impl PartialEq for DeviceSource {
    fn eq(&self, other: &Self) -> bool {
        self.name == other.name && Arc::ptr_eq(&self.open, &other.open)
    }
}

impl Default for ViewerOptions {
    fn default() -> Self {
        Self {
            scenario: None,
            screenshot: None,
            frames: 60,
            screenshot_timeout_s: 120,
            press: false,
            colormap: false,
            show_nodes: false,
            rate_hz: 1000.0,
            loops: session::Loops::Two,
            window_size: [1280.0, 800.0],
            msaa_samples: 1,
            vsync: true,
            view_deg: None,
            zoom: 1.0,
            device: None,
        }
    }
}

/// Why the viewer could not run.
#[derive(Debug, thiserror::Error)]
pub enum ViewerError {
    /// The model could not be prepared.
    #[error(transparent)]
    Setup(#[from] SetupError),
    /// No window could be opened (no display, no GPU adapter).
    #[error("cannot open the viewer window: {0}")]
    Window(String),
    /// The screenshot failed.
    #[error("screenshot failed: {0}")]
    Screenshot(String),
    /// Bad options.
    #[error("{0}")]
    Options(String),
}

/// The GPU adapter the window renders with, once it is open.
pub(crate) static ADAPTER: std::sync::OnceLock<String> = std::sync::OnceLock::new();

/// The application for eframe's creation context: the 3D view's renderer
/// registered with the window's wgpu state, then the viewer.
fn create_app(
    cc: &eframe::CreationContext<'_>,
    opts: ViewerOptions,
    setup: Setup,
    loader: Option<Loader>,
    shot: app::ShotResult,
) -> Result<Box<dyn eframe::App>, Box<dyn std::error::Error + Send + Sync>> {
    let msaa = u32::from(opts.msaa_samples.max(1));
    let rs = cc
        .wgpu_render_state
        .as_ref()
        .ok_or("the wgpu renderer did not start")?;
    let info = rs.adapter.get_info();
    let _ = ADAPTER.set(format!("{} ({:?})", info.name, info.backend));
    let renderer = render::SceneRenderer::new(&rs.device, rs.target_format, msaa);
    rs.renderer.write().callback_resources.insert(renderer);
    let app = app::ViewerApp::new(opts, setup, loader, shot)?;
    Ok(Box::new(app))
}

/// Whether a display to open a window on is configured (`DISPLAY` or
/// `WAYLAND_DISPLAY`).
#[cfg(not(target_arch = "wasm32"))]
pub fn has_display() -> bool {
    ["DISPLAY", "WAYLAND_DISPLAY"]
        .iter()
        .any(|v| std::env::var_os(v).is_some_and(|s| !s.is_empty()))
}

/// Opens the viewer on the built-in demo.
#[cfg(not(target_arch = "wasm32"))]
pub fn run(opts: ViewerOptions) -> Result<(), ViewerError> {
    run_with(opts, Setup::demo()?, None)
}

/// Opens the viewer on `setup`; `loader` serves the open-file control.
#[cfg(not(target_arch = "wasm32"))]
pub fn run_with(
    opts: ViewerOptions,
    setup: Setup,
    loader: Option<Loader>,
) -> Result<(), ViewerError> {
    if !(opts.rate_hz.is_finite() && (100.0..=10_000.0).contains(&opts.rate_hz)) {
        return Err(ViewerError::Options(format!(
            "rate {} Hz is out of range: use 100 to 10000 Hz",
            opts.rate_hz
        )));
    }
    if opts.screenshot.is_some() && opts.frames == 0 {
        return Err(ViewerError::Options("--frames must be at least 1".into()));
    }
    if !has_display() {
        return Err(ViewerError::Window(
            "no display (DISPLAY and WAYLAND_DISPLAY are unset); run under Xvfb for headless use"
                .into(),
        ));
    }
    let title = format!("hapticell - {}", setup.label);
    let native = eframe::NativeOptions {
        viewport: eframe::egui::ViewportBuilder::default()
            .with_title(title.clone())
            .with_inner_size(opts.window_size),
        renderer: eframe::Renderer::Wgpu,
        depth_buffer: 24,
        multisampling: opts.msaa_samples.max(1),
        // egui's dither adds a noise function to every pixel of the window.
        dithering: false,
        ..Default::default()
    };
    let mut native = native;
    native.wgpu_options.surface.present_mode = if opts.vsync {
        eframe::wgpu::PresentMode::AutoVsync
    } else {
        eframe::wgpu::PresentMode::AutoNoVsync
    };
    let shot: app::ShotResult = Arc::new(Mutex::new(None));
    let screenshot = opts.screenshot.clone();
    let result = {
        let shot = shot.clone();
        eframe::run_native(
            &title,
            native,
            Box::new(move |cc| create_app(cc, opts, setup, loader, shot)),
        )
    };
    result.map_err(|e| ViewerError::Window(e.to_string().replace('\n', " ")))?;
    if screenshot.is_some() {
        match shot.lock().ok().and_then(|mut s| s.take()) {
            Some(Ok(())) => Ok(()),
            Some(Err(e)) => Err(ViewerError::Screenshot(e)),
            None => Err(ViewerError::Screenshot(
                "the window closed before the screenshot".into(),
            )),
        }
    } else {
        Ok(())
    }
}
