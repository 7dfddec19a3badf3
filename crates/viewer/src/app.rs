//! The eframe application: the 3D view, the mouse as the device, and the
//! panels (plots, loop rates, material, record/replay, session metrics).

use std::collections::VecDeque;
use std::path::PathBuf;
use std::sync::{Arc, Mutex};

use web_time::Instant;

use eframe::egui::{self, Color32, PointerButton, Sense};
use eframe::egui_wgpu;
use egui_plot::{Line, Plot, PlotPoints};
use glam::Vec3;
use hapticell_core::Material;

use crate::camera::OrbitCamera;
use crate::geometry::{MeshData, Vertex, append_arrow, colormap, smooth_normals, unit_sphere};
use crate::model::VisualModel;
use crate::profile::{FrameProfile, FrameTimes};
use crate::render::{SceneCallback, SceneFrame};
use crate::session::{Command, Frame, HapticSession};
use crate::setup::Setup;
use crate::{Loader, ViewerOptions};

/// Background of the 3D view (the screenshot test counts pixels that
/// differ from it).
pub const BACKGROUND: Color32 = Color32::from_rgb(24, 28, 36);
const LIVER: [f32; 4] = [0.60, 0.22, 0.20, 1.0];
const TOOL: [f32; 4] = [0.78, 0.80, 0.86, 1.0];
const ARROW: [f32; 4] = [1.0, 0.85, 0.15, 1.0];
const NODE: [f32; 4] = [0.55, 0.75, 0.95, 1.0];
const FIXED: [f32; 4] = [0.95, 0.25, 0.25, 1.0];
/// Seconds of history in the plots.
const HISTORY_S: f64 = 30.0;
/// Most points a plot line is drawn with (the history is decimated to it,
/// keeping each bucket's extremes).
pub const PLOT_POINTS: usize = 600;
/// Redraw interval while nothing moves (ms).
const IDLE_REPAINT_MS: u64 = 200;

/// A tool path: `(t s, position m)` rows.
type ToolPath = Vec<(f64, [f64; 3])>;

/// One row of the plot history.
#[derive(Debug, Clone, Copy)]
struct Sample {
    t_s: f64,
    force_n: [f64; 3],
    probe_u_m: [f64; 3],
}

/// Outcome of a `--screenshot` run, read by [`crate::run`] after the window
/// closes.
pub type ShotResult = Arc<Mutex<Option<Result<(), String>>>>;

pub(crate) struct ViewerApp {
    opts: ViewerOptions,
    loader: Option<Loader>,
    label: String,
    visual: VisualModel,
    session: HapticSession,
    camera: OrbitCamera,
    tool_target: Vec3,
    tool_home: Vec3,
    press: (Vec3, Vec3),
    /// The tool's drawn radius: its contact radius (m).
    drawn_tool_radius_m: f32,
    workspace: (Vec3, Vec3),
    material: Material,
    young_pa: f64,
    poisson: f64,
    show_colormap: bool,
    show_nodes: bool,
    show_fixed: bool,
    show_arrow: bool,
    arrow_m_per_n: f32,
    history: VecDeque<Sample>,
    frame_times: VecDeque<Instant>,
    frames: u32,
    shot_image: Arc<Mutex<Option<Arc<egui::ColorImage>>>>,
    shot_requested: bool,
    shot_result: ShotResult,
    recording: Option<(Instant, ToolPath)>,
    replay: Option<(Instant, ToolPath)>,
    record_path: String,
    open_path: String,
    message: String,
    frame: Frame,
    pos: Vec<Vec3>,
    mag: Vec<f32>,
    normals: Vec<Vec3>,
    mesh: MeshData,
    sphere_hi: MeshData,
    sphere_lo: MeshData,
    started: Instant,
    colormap_scale_m: f32,
    last_view: Option<(egui::Rect, glam::Mat4)>,
    profile: FrameProfile,
    last_ui: Option<Instant>,
    mesh_ms: f64,
}

impl ViewerApp {
    pub(crate) fn new(
        opts: ViewerOptions,
        setup: Setup,
        loader: Option<Loader>,
        shot_result: ShotResult,
    ) -> Result<Self, String> {
        let (visual, session, material) = open(&setup, &opts)?;
        let (lo, hi) = visual.bounds_m;
        let start = Vec3::from(setup.tool_start_m.map(|x| x as f32));
        let mut camera = OrbitCamera::framing(lo, hi);
        camera.zoom(opts.zoom);
        if let Some([yaw, pitch]) = opts.view_deg {
            camera.yaw_rad = yaw.to_radians();
            camera.pitch_rad = pitch.to_radians().clamp(-1.55, 1.55);
        }
        Ok(Self {
            camera,
            workspace: workspace(lo, hi, &setup),
            tool_target: start,
            tool_home: start,
            press: (start, Vec3::from(setup.press_to_m.map(|x| x as f32))),
            drawn_tool_radius_m: setup.drawn_tool_radius_m() as f32,
            young_pa: material.young(),
            poisson: material.poisson(),
            material,
            show_colormap: opts.colormap,
            show_nodes: opts.show_nodes,
            show_fixed: opts.show_nodes,
            show_arrow: true,
            arrow_m_per_n: 0.05,
            history: VecDeque::new(),
            frame_times: VecDeque::new(),
            frames: 0,
            shot_image: Arc::new(Mutex::new(None)),
            shot_requested: false,
            shot_result,
            recording: None,
            replay: None,
            record_path: "hapticell-out/tool-path.csv".into(),
            open_path: opts
                .scenario
                .as_ref()
                .map(|p| p.display().to_string())
                .unwrap_or_default(),
            message: opts.device.as_ref().map_or(String::new(), |d| {
                format!("the tool follows {} (not the mouse)", d.name)
            }),
            frame: Frame::default(),
            pos: Vec::new(),
            mag: Vec::new(),
            normals: Vec::new(),
            mesh: MeshData::default(),
            sphere_hi: unit_sphere(3),
            sphere_lo: unit_sphere(1),
            started: Instant::now(),
            colormap_scale_m: 1e-3,
            last_view: None,
            profile: FrameProfile::default(),
            last_ui: None,
            mesh_ms: 0.0,
            label: setup.label,
            visual,
            session,
            loader,
            opts,
        })
    }

    /// Replaces the model by `setup` (the open-file control).
    fn reopen(&mut self, setup: Setup) -> Result<(), String> {
        if self.opts.device.is_some() {
            // One program at a time may hold a USB device: let it go first.
            self.session.halt();
        }
        let (visual, session, material) = open(&setup, &self.opts)?;
        let (lo, hi) = visual.bounds_m;
        self.camera = OrbitCamera::framing(lo, hi);
        self.workspace = workspace(lo, hi, &setup);
        let start = Vec3::from(setup.tool_start_m.map(|x| x as f32));
        self.tool_target = start;
        self.tool_home = start;
        self.press = (start, Vec3::from(setup.press_to_m.map(|x| x as f32)));
        self.drawn_tool_radius_m = setup.drawn_tool_radius_m() as f32;
        self.material = material;
        self.young_pa = material.young();
        self.poisson = material.poisson();
        self.history.clear();
        self.label = setup.label;
        self.visual = visual;
        self.session = session; // the old haptic thread stops on drop
        Ok(())
    }

    /// Whether anything on screen may change by itself: the tool on its
    /// way to the mouse, a force, a deformed tissue (still relaxing), a
    /// replay or a recording, a drag.
    fn busy(&self) -> bool {
        let f = &self.frame;
        let tool = Vec3::from(f.tool_m.map(|x| x as f32));
        f.contact
            || f.force_n != [0.0; 3]
            || (tool - self.tool_target).length() > 1e-6
            || f.u_m.iter().any(|u| *u != [0.0; 3])
            || self.replay.is_some()
            || self.recording.is_some()
    }

    /// Frames per second over the last second.
    fn fps(&self) -> f64 {
        match (self.frame_times.front(), self.frame_times.back()) {
            (Some(a), Some(b)) if self.frame_times.len() > 1 => {
                (self.frame_times.len() - 1) as f64 / (*b - *a).as_secs_f64().max(1e-9)
            }
            _ => 0.0,
        }
    }

    /// Where the device is this frame: a scripted press, a replay, or the
    /// mouse.
    fn drive_device(&mut self) {
        if self.opts.device.is_some() {
            return; // the device moves the tool
        }
        if self.opts.press {
            // Approach over the first 60% of the frames, then hold.
            let n = self.opts.frames.max(1) as f32;
            let s = (self.frames as f32 / (0.6 * n)).clamp(0.0, 1.0);
            let s = s * s * (3.0 - 2.0 * s);
            self.tool_target = self.press.0.lerp(self.press.1, s);
        } else if let Some((t0, path)) = &self.replay {
            let t = t0.elapsed().as_secs_f64();
            match path.iter().position(|(ti, _)| *ti > t) {
                None => {
                    if let Some((_, p)) = path.last() {
                        self.tool_target = Vec3::from(p.map(|x| x as f32));
                    }
                    self.replay = None;
                    self.message = "replay done".into();
                }
                Some(0) => self.tool_target = Vec3::from(path[0].1.map(|x| x as f32)),
                Some(i) => {
                    let (ta, a) = path[i - 1];
                    let (tb, b) = path[i];
                    let f = ((t - ta) / (tb - ta).max(1e-9)) as f32;
                    self.tool_target =
                        Vec3::from(a.map(|x| x as f32)).lerp(Vec3::from(b.map(|x| x as f32)), f);
                }
            }
        }
        self.tool_target = self.tool_target.clamp(self.workspace.0, self.workspace.1);
        let p = self.tool_target;
        self.session.set_tool([p.x as f64, p.y as f64, p.z as f64]);
        if let Some((t0, rows)) = &mut self.recording {
            rows.push((
                t0.elapsed().as_secs_f64(),
                [p.x as f64, p.y as f64, p.z as f64],
            ));
        }
    }

    fn build_mesh(&mut self) {
        let f = &self.frame;
        self.visual.deform(&f.u_m, &mut self.pos, &mut self.mag);
        smooth_normals(&self.pos, &self.visual.triangles, &mut self.normals);
        let scale = self.mag.iter().copied().fold(0.0f32, f32::max).max(1e-3);
        self.mesh.clear();
        self.mesh
            .vertices
            .extend(
                self.pos
                    .iter()
                    .zip(&self.normals)
                    .zip(&self.mag)
                    .map(|((p, n), m)| Vertex {
                        pos: (*p).into(),
                        normal: (*n).into(),
                        color: if self.show_colormap {
                            colormap(m / scale)
                        } else {
                            LIVER
                        },
                    }),
            );
        self.mesh.indices.extend_from_slice(&self.visual.triangles);
        let tool = Vec3::from(f.tool_m.map(|x| x as f32));
        if tool.is_finite() {
            self.mesh
                .append_instance(&self.sphere_hi, tool, self.drawn_tool_radius_m, TOOL);
            let force = Vec3::from(f.force_n.map(|x| x as f32));
            if self.show_arrow && force.is_finite() && force.length() > 1e-4 {
                let dir = force.normalize();
                let len = (force.length() * self.arrow_m_per_n).min(0.15);
                let from = tool + dir * self.drawn_tool_radius_m;
                append_arrow(
                    &mut self.mesh,
                    from,
                    from + dir * len,
                    self.drawn_tool_radius_m * 0.15,
                    ARROW,
                );
            }
        }
        if self.show_nodes || self.show_fixed {
            let r = self.visual.spacing_m * 0.12;
            for n in &self.visual.nodes {
                let show = if n.fixed {
                    self.show_fixed
                } else {
                    self.show_nodes
                };
                if !show {
                    continue;
                }
                let u = f.u_m.get(n.padded as usize).copied().unwrap_or([0.0; 3]);
                let c = if n.fixed { FIXED } else { NODE };
                self.mesh
                    .append_instance(&self.sphere_lo, n.rest_m + Vec3::from(u), r, c);
            }
        }
        self.colormap_scale_m = scale;
    }
}

/// At most about `max_points` of `points` (in order): the first and last
/// point and, of each bucket of consecutive points, its lowest and highest
/// (in their order), so that a peak of the force survives.
pub fn decimate(points: &[[f64; 2]], max_points: usize) -> Vec<[f64; 2]> {
    let n = points.len();
    if n <= max_points.max(4) {
        return points.to_vec();
    }
    let buckets = (max_points.max(4) - 2) / 2;
    let size = (n - 2).div_ceil(buckets);
    let mut out = Vec::with_capacity(2 * buckets + 2);
    out.push(points[0]);
    for b in points[1..n - 1].chunks(size) {
        let lo = b
            .iter()
            .enumerate()
            .min_by(|x, y| x.1[1].total_cmp(&y.1[1]));
        let hi = b
            .iter()
            .enumerate()
            .max_by(|x, y| x.1[1].total_cmp(&y.1[1]));
        if let (Some((i, l)), Some((j, h))) = (lo, hi) {
            match i.cmp(&j) {
                std::cmp::Ordering::Less => out.extend([*l, *h]),
                std::cmp::Ordering::Greater => out.extend([*h, *l]),
                std::cmp::Ordering::Equal => out.push(*l),
            }
        }
    }
    out.push(points[n - 1]);
    out
}

/// Where the mouse may take the tool: the model's bounds `lo`..`hi` (m)
/// grown by 5 cm or four tool radii, whichever is more, and always holding
/// the tool's start and scripted press point.
fn workspace(lo: [f32; 3], hi: [f32; 3], setup: &Setup) -> (Vec3, Vec3) {
    let margin = Vec3::splat(0.05f32.max(4.0 * setup.tool_radius_m as f32));
    let start = Vec3::from(setup.tool_start_m.map(|x| x as f32));
    let press = Vec3::from(setup.press_to_m.map(|x| x as f32));
    (
        (Vec3::from(lo) - margin).min(start).min(press),
        (Vec3::from(hi) + margin).max(start).max(press),
    )
}

/// Builds the graphical model and starts the haptic loop for `setup`.
fn open(
    setup: &Setup,
    opts: &ViewerOptions,
) -> Result<(VisualModel, HapticSession, Material), String> {
    let visual = setup.visual().map_err(|e| e.to_string())?;
    let material = setup
        .cnn
        .grid()
        .materials()
        .first()
        .copied()
        .unwrap_or_else(Material::liver);
    let external = match &opts.device {
        Some(d) => Some((d.open)(setup).map_err(|e| format!("{}: {e}", d.name))?),
        None => None,
    };
    let session = HapticSession::start_with(setup, opts.loops, opts.rate_hz, external)?;
    Ok((visual, session, material))
}

fn save_png(path: &PathBuf, img: &egui::ColorImage) -> Result<(), String> {
    if let Some(dir) = path.parent()
        && !dir.as_os_str().is_empty()
    {
        std::fs::create_dir_all(dir)
            .map_err(|e| format!("cannot create {}: {e}", dir.display()))?;
    }
    let [w, h] = img.size;
    let mut rgba = Vec::with_capacity(w * h * 4);
    for c in &img.pixels {
        rgba.extend_from_slice(&[c.r(), c.g(), c.b(), 255]);
    }
    image::save_buffer(path, &rgba, w as u32, h as u32, image::ColorType::Rgba8)
        .map_err(|e| format!("cannot write {}: {e}", path.display()))
}

fn write_path_csv(path: &str, rows: &[(f64, [f64; 3])]) -> Result<(), String> {
    use std::io::Write;
    let p = std::path::Path::new(path);
    if let Some(dir) = p.parent()
        && !dir.as_os_str().is_empty()
    {
        std::fs::create_dir_all(dir)
            .map_err(|e| format!("cannot create {}: {e}", dir.display()))?;
    }
    let mut out = String::from("t,x,y,z\n");
    for (t, x) in rows {
        out.push_str(&format!("{t:.6},{:.6},{:.6},{:.6}\n", x[0], x[1], x[2]));
    }
    std::fs::File::create(p)
        .and_then(|mut f| f.write_all(out.as_bytes()))
        .map_err(|e| format!("cannot write {path}: {e}"))
}

/// Reads a `t,x,y,z` CSV (a header line allowed) of increasing times.
pub fn read_path_csv(text: &str) -> Result<ToolPath, String> {
    let mut rows = Vec::new();
    for (i, line) in text.lines().enumerate() {
        let line = line.trim();
        if line.is_empty() || line.starts_with('#') || (i == 0 && line.starts_with('t')) {
            continue;
        }
        let v: Vec<f64> = line
            .split(',')
            .map(|x| x.trim().parse::<f64>())
            .collect::<Result<_, _>>()
            .map_err(|_| format!("line {}: expected four numbers t,x,y,z", i + 1))?;
        if v.len() != 4 || !v.iter().all(|x| x.is_finite()) {
            return Err(format!(
                "line {}: expected four finite numbers t,x,y,z",
                i + 1
            ));
        }
        if let Some((t, _)) = rows.last()
            && v[0] < *t
        {
            return Err(format!("line {}: time goes backwards", i + 1));
        }
        rows.push((v[0], [v[1], v[2], v[3]]));
    }
    if rows.is_empty() {
        return Err("no rows".into());
    }
    Ok(rows)
}

impl ViewerApp {
    fn side_panel(&mut self, ui: &mut egui::Ui) {
        ui.heading("hapticell");
        ui.label(&self.label);
        ui.separator();
        self.rates(ui);
        ui.separator();
        ui.label(egui::RichText::new("Display").strong());
        ui.checkbox(&mut self.show_colormap, "displacement colour map");
        ui.checkbox(&mut self.show_nodes, "node spheres");
        ui.checkbox(&mut self.show_fixed, "fixed nodes");
        ui.checkbox(&mut self.show_arrow, "force arrow");
        ui.separator();
        self.material_controls(ui);
        ui.separator();
        ui.label(egui::RichText::new("Tool").strong());
        let f = &self.frame;
        let fm = f.force_n.iter().map(|x| x * x).sum::<f64>().sqrt();
        ui.label(format!(
            "at ({:.3}, {:.3}, {:.3}) m",
            f.tool_m[0], f.tool_m[1], f.tool_m[2]
        ));
        ui.label(format!(
            "force {fm:.3} N, {} held, indent {:.1} mm",
            f.contacts,
            f.indentation_m * 1e3
        ));
        if let Some(fault) = &f.fault {
            ui.colored_label(Color32::LIGHT_RED, format!("fault: {fault} (reset tissue)"));
        }
        ui.horizontal(|ui| {
            if ui.button("tool home").clicked() {
                self.tool_target = self.tool_home;
            }
            if ui.button("reset tissue").clicked() {
                self.session.send(Command::Reset);
                self.history.clear();
            }
        });
        if cfg!(not(target_arch = "wasm32")) {
            // Files: not on the web page, which has none.
            self.file_controls(ui);
        }
        ui.separator();
        ui.label(egui::RichText::new("Session").strong());
        if let Some(m) = &self.frame.metrics {
            egui::Grid::new("metrics").num_columns(2).show(ui, |ui| {
                ui.label("time");
                ui.label(format!("{:.1} s", m.time_s));
                ui.end_row();
                ui.label("peak force");
                ui.label(format!("{:.3} N", m.peak_force_n));
                ui.end_row();
                ui.label("above safe");
                ui.label(format!(
                    "{:.2} s (> {:.1} N)",
                    m.time_above_safe_s, m.safe_force_n
                ));
                ui.end_row();
                ui.label("contact");
                ui.label(format!(
                    "{:.2} s, {} touches",
                    m.contact_time_s, m.contacts_started
                ));
                ui.end_row();
                ui.label("max indent");
                ui.label(format!("{:.1} mm", m.max_indentation_m * 1e3));
                ui.end_row();
                ui.label("fault ticks");
                ui.label(format!("{}", m.fault_ticks));
                ui.end_row();
            });
        }
        if !self.message.is_empty() {
            ui.separator();
            ui.label(&self.message);
        }
    }

    /// The loop rates.
    fn rates(&self, ui: &mut egui::Ui) {
        let s = self.frame.stats;
        egui::Grid::new("rates").num_columns(2).show(ui, |ui| {
            ui.label("haptic rate");
            ui.label(format!("{:.1} / {:.0} Hz", s.achieved_hz, s.rate_hz));
            ui.end_row();
            ui.label("compute p99");
            ui.label(format!(
                "{:.0} us (max {:.0})",
                s.compute_p99_us, s.compute_max_us
            ));
            ui.end_row();
            if s.physics_hz > 0.0 {
                // Stepped in the frames: ticks a frame's budget dropped.
                ui.label("physics");
                ui.label(format!("{:.0} Hz", s.physics_hz));
                ui.end_row();
                ui.label("dropped ticks");
            } else {
                ui.label("overruns");
            }
            ui.label(format!("{} of {}", s.overruns, s.ticks));
            ui.end_row();
            ui.label("graphics");
            ui.label(format!("{:.1} fps", self.fps()));
            ui.end_row();
        });
    }

    /// The live material: Young's modulus, Poisson's ratio, the viscosity
    /// (and the Lame pair they give), sent to the haptic loop on a change.
    fn material_controls(&mut self, ui: &mut egui::Ui) {
        ui.label(egui::RichText::new("Material (live)").strong());
        // Either pair sets the elasticity: Young's modulus and Poisson's
        // ratio, or the Lame constants (the paper's Table 1 gives these).
        let (mut by_young, mut by_lame, mut eta) = (false, false, false);
        egui::Grid::new("material").num_columns(2).show(ui, |ui| {
            ui.label("E (Pa)");
            by_young |= ui
                .add(
                    egui::DragValue::new(&mut self.young_pa)
                        .range(50.0..=1e6)
                        .speed(20.0),
                )
                .changed();
            ui.end_row();
            ui.label("nu");
            by_young |= ui
                .add(egui::Slider::new(&mut self.poisson, 0.0..=0.49).fixed_decimals(3))
                .changed();
            ui.end_row();
            ui.label("lambda (Pa)");
            by_lame |= ui
                .add(
                    egui::DragValue::new(&mut self.material.lambda_pa)
                        .range(0.0..=1e7)
                        .speed(20.0),
                )
                .changed();
            ui.end_row();
            ui.label("mu (Pa)");
            by_lame |= ui
                .add(
                    egui::DragValue::new(&mut self.material.mu_pa)
                        .range(1.0..=1e6)
                        .speed(5.0),
                )
                .changed();
            ui.end_row();
            ui.label("eta (Pa s)");
            eta |= ui
                .add(
                    egui::DragValue::new(&mut self.material.viscosity_pa_s)
                        .range(0.0..=1e4)
                        .speed(2.0),
                )
                .changed();
            ui.end_row();
        });
        let m = self.material;
        let made = if by_lame {
            Material::from_lame(m.lambda_pa, m.mu_pa, m.density_kg_m3, m.viscosity_pa_s)
        } else if by_young || eta {
            Material::from_young_poisson(
                self.young_pa,
                self.poisson,
                m.density_kg_m3,
                m.viscosity_pa_s,
            )
        } else {
            return;
        };
        match made {
            Ok(m) => {
                self.material = m;
                self.young_pa = m.young();
                self.poisson = m.poisson();
                self.session.send(Command::SetMaterial(0, m));
            }
            Err(e) => self.message = e.to_string(),
        }
    }

    /// Record and replay of the tool path, and the open-file control.
    fn file_controls(&mut self, ui: &mut egui::Ui) {
        ui.separator();
        ui.label(egui::RichText::new("Record / replay (t,x,y,z)").strong());
        ui.text_edit_singleline(&mut self.record_path);
        ui.horizontal(|ui| {
            if self.recording.is_none() {
                if ui.button("record").clicked() {
                    self.recording = Some((Instant::now(), Vec::new()));
                    self.message = "recording the tool path".into();
                }
            } else if ui.button("stop").clicked()
                && let Some((_, rows)) = self.recording.take()
            {
                self.message = match write_path_csv(&self.record_path, &rows) {
                    Ok(()) => format!("{} rows to {}", rows.len(), self.record_path),
                    Err(e) => e,
                };
            }
            if ui.button("replay").clicked() {
                self.message = match std::fs::read_to_string(&self.record_path)
                    .map_err(|e| format!("cannot read {}: {e}", self.record_path))
                    .and_then(|t| read_path_csv(&t))
                {
                    Ok(rows) => {
                        self.replay = Some((Instant::now(), rows));
                        "replaying".into()
                    }
                    Err(e) => e,
                };
            }
        });
        ui.separator();
        ui.label(egui::RichText::new("Open scenario / model").strong());
        ui.horizontal(|ui| {
            ui.text_edit_singleline(&mut self.open_path);
            if ui.button("open").clicked() {
                let path = PathBuf::from(self.open_path.trim());
                let r = match &self.loader {
                    Some(load) => load(&path).and_then(|s| self.reopen(s)),
                    None => Err("this build cannot open files (no loader)".into()),
                };
                self.message = match r {
                    Ok(()) => format!("opened {}", path.display()),
                    Err(e) => e,
                };
            }
        });
    }

    fn plots(&mut self, ui: &mut egui::Ui) {
        let t_end = self.history.back().map_or(0.0, |s| s.t_s);
        // The window grows with the run up to HISTORY_S, so a short run
        // fills the plot instead of crowding its right end.
        let t_start = self
            .history
            .front()
            .map_or(0.0, |s| s.t_s)
            .max(t_end - HISTORY_S);
        let width = (ui.available_width() - 8.0) / 2.0;
        // Below its caption, a plot takes the panel's height that is left
        // (measured after the caption, so the panel does not grow by a
        // caption's height every frame).
        let fill = |ui: &egui::Ui| ui.available_height().max(150.0);
        let pts = |f: &dyn Fn(&Sample) -> f64| -> PlotPoints<'static> {
            let all: Vec<[f64; 2]> = self.history.iter().map(|s| [s.t_s, f(s)]).collect();
            decimate(&all, PLOT_POINTS).into()
        };
        let fmag = pts(&|s| s.force_n.iter().map(|x| x * x).sum::<f64>().sqrt());
        let fz = pts(&|s| s.force_n[2]);
        let uz = pts(&|s| s.probe_u_m[2] * 1e3);
        let umag = pts(&|s| s.probe_u_m.iter().map(|x| x * x).sum::<f64>().sqrt() * 1e3);
        const MAG: Color32 = Color32::from_rgb(255, 200, 40);
        const FZ: Color32 = Color32::from_rgb(90, 170, 255);
        const UMAG: Color32 = Color32::from_rgb(120, 230, 140);
        const UZ: Color32 = Color32::from_rgb(230, 120, 220);
        ui.horizontal(|ui| {
            ui.vertical(|ui| {
                caption(
                    ui,
                    "force on the tool (N) against time (s)",
                    &[("|F|", MAG), ("Fz", FZ)],
                );
                time_plot("force", width, fill(ui), t_start, t_end).show(ui, |p| {
                    p.line(Line::new("|F|", fmag).color(MAG).width(2.5));
                    p.line(Line::new("Fz", fz).color(FZ).width(1.5));
                });
            });
            ui.vertical(|ui| {
                caption(
                    ui,
                    "probe displacement (mm) against time (s)",
                    &[("|u|", UMAG), ("uz", UZ)],
                );
                time_plot("probe", width, fill(ui), t_start, t_end).show(ui, |p| {
                    p.line(Line::new("|u|", umag).color(UMAG).width(2.5));
                    p.line(Line::new("uz", uz).color(UZ).width(1.5));
                });
            });
        });
    }

    fn view3d(&mut self, ui: &mut egui::Ui) {
        let rect = ui.available_rect_before_wrap();
        let response = ui.allocate_rect(rect, Sense::click_and_drag());
        let d = response.drag_delta();
        if response.dragged_by(PointerButton::Primary) && !self.opts.press && self.replay.is_none()
        {
            self.tool_target +=
                self.camera
                    .drag_in_view_plane(self.tool_target, d.x, d.y, rect.height());
        } else if response.dragged_by(PointerButton::Secondary) {
            self.camera.orbit(d.x, d.y);
        } else if response.dragged_by(PointerButton::Middle) {
            self.camera.pan(d.x, d.y, rect.height());
        }
        if response.hovered() {
            let (scroll, zoom) = ui.input(|i| (i.smooth_scroll_delta.y, i.zoom_delta()));
            if zoom != 1.0 {
                self.camera.zoom(zoom);
            } else if scroll != 0.0 && !self.opts.press {
                // Wheel: the tool in depth, 1 cm per 50 points.
                self.tool_target += self.camera.forward() * scroll * 2e-4;
            }
        }
        let t_mesh = Instant::now();
        self.build_mesh();
        self.mesh_ms = t_mesh.elapsed().as_secs_f64() * 1e3;
        let aspect = rect.width() / rect.height().max(1.0);
        let view_proj = self.camera.projection(aspect) * self.camera.view();
        let eye = self.camera.eye();
        self.last_view = Some((rect, view_proj));
        let light_dir =
            (self.camera.up() * 0.8 - self.camera.right() * 0.4 - self.camera.forward() * 0.6)
                .normalize();
        let mesh = Arc::new(std::mem::take(&mut self.mesh));
        ui.painter().add(egui_wgpu::Callback::new_paint_callback(
            rect,
            SceneCallback(SceneFrame {
                view_proj,
                eye,
                light_dir,
                mesh: mesh.clone(),
            }),
        ));
        // Take the buffers back for the next frame if nobody else holds them.
        self.mesh = Arc::try_unwrap(mesh).unwrap_or_default();
        // Overlay: colour legend and a hint.
        let painter = ui.painter_at(rect);
        if self.show_colormap {
            let x0 = rect.right() - 40.0;
            let y0 = rect.top() + 30.0;
            let h = 160.0;
            for i in 0..32 {
                let s = 1.0 - i as f32 / 31.0;
                let c = colormap(s);
                let col = Color32::from_rgb(
                    (c[0] * 255.0) as u8,
                    (c[1] * 255.0) as u8,
                    (c[2] * 255.0) as u8,
                );
                let r = egui::Rect::from_min_size(
                    egui::pos2(x0, y0 + i as f32 * h / 32.0),
                    egui::vec2(14.0, h / 32.0 + 0.5),
                );
                painter.rect_filled(r, 0.0, col);
            }
            painter.text(
                egui::pos2(x0 + 7.0, y0 - 4.0),
                egui::Align2::CENTER_BOTTOM,
                format!("|u| {:.1} mm", self.colormap_scale_m * 1e3),
                egui::FontId::proportional(12.0),
                Color32::WHITE,
            );
            painter.text(
                egui::pos2(x0 + 7.0, y0 + h + 4.0),
                egui::Align2::CENTER_TOP,
                "0",
                egui::FontId::proportional(12.0),
                Color32::WHITE,
            );
        }
        let st = &self.frame.stats;
        let physics = if st.physics_hz > 0.0 {
            format!(
                "   physics {:.0} Hz ({:.2}x real time)",
                st.physics_hz, st.sim_time_ratio
            )
        } else {
            String::new()
        };
        painter.text(
            rect.left_top() + egui::vec2(8.0, 8.0),
            egui::Align2::LEFT_TOP,
            format!(
                "{:.0} fps   haptic {:.0} Hz{physics}",
                self.fps(),
                st.achieved_hz
            ),
            egui::FontId::monospace(12.0),
            Color32::from_gray(200),
        );
        painter.text(
            rect.left_bottom() + egui::vec2(8.0, -8.0),
            egui::Align2::LEFT_BOTTOM,
            "left drag: tool in the view plane   wheel: tool in depth   right drag: orbit   middle drag: pan   ctrl+wheel: zoom",
            egui::FontId::proportional(12.0),
            Color32::from_gray(170),
        );
    }
}

impl ViewerApp {
    /// One JSON line about the viewer's state (and a saved screenshot):
    /// where the 3D view and the tool are in pixels, the loop rates, the
    /// force.
    fn state_json(&self, path: Option<&std::path::Path>, ppp: f32) -> String {
        let (view, tool) = match self.last_view {
            Some((rect, vp)) => {
                let t = Vec3::from(self.frame.tool_m.map(|x| x as f32));
                let c = vp * t.extend(1.0);
                let (nx, ny) = (c.x / c.w, c.y / c.w);
                let px = rect.left() + (nx + 1.0) * 0.5 * rect.width();
                let py = rect.top() + (1.0 - ny) * 0.5 * rect.height();
                (
                    format!(
                        "[{:.0},{:.0},{:.0},{:.0}]",
                        rect.left() * ppp,
                        rect.top() * ppp,
                        rect.right() * ppp,
                        rect.bottom() * ppp
                    ),
                    format!("[{:.1},{:.1}]", px * ppp, py * ppp),
                )
            }
            None => ("null".into(), "null".into()),
        };
        let f = &self.frame;
        let fm = f.force_n.iter().map(|x| x * x).sum::<f64>().sqrt();
        let shot = path.map_or("null".into(), |p| format!("{:?}", p.display().to_string()));
        format!(
            "{{\"screenshot\":{shot},\"frames\":{},\"fps\":{:.2},\"fps_mean\":{:.2},\"profile_ms\":{},\"haptic_hz\":{:.2},\"physics_hz\":{:.2},\"sim_time_ratio\":{:.3},\"compute_p99_us\":{:.1},\"ticks\":{},\"view_px\":{view},\"tool_px\":{tool},\"tool_m\":[{:.5},{:.5},{:.5}],\"force_n\":{fm:.4},\"contact\":{},\"pressed\":{},\"adapter\":{:?}}}",
            self.frames,
            self.fps(),
            self.profile.mean_fps(),
            self.profile.json(),
            f.stats.achieved_hz,
            f.stats.physics_hz,
            f.stats.sim_time_ratio,
            f.stats.compute_p99_us,
            f.stats.ticks,
            f.tool_m[0],
            f.tool_m[1],
            f.tool_m[2],
            f.contact,
            self.opts.press && self.frames as f32 >= 0.6 * self.opts.frames as f32,
            crate::ADAPTER.get().cloned().unwrap_or_default()
        )
    }
}

/// One JSON line about a finished run of the haptic loop (and of the
/// physics thread of the two loops: its rate and steps).
#[cfg(not(target_arch = "wasm32"))]
pub fn run_report_line(
    r: &hapticell_rt::RunReport,
    physics: Option<&hapticell_rt::two_loop::PhysicsReport>,
) -> String {
    let (physics_hz, physics_steps) = physics.map_or((0.0, 0), |p| (p.rate_hz, p.steps));
    format!(
        "{{\"haptic_run\":{{\"rate_hz\":{},\"ticks\":{},\"elapsed_s\":{:.3},\"achieved_hz\":{:.3},\"period_us_p99\":{:.1},\"period_us_max\":{:.1},\"compute_us_p99\":{:.1},\"compute_us_max\":{:.1},\"overruns\":{},\"late_starts\":{},\"physics_hz\":{:.1},\"physics_steps\":{}}}}}",
        r.rate_hz,
        r.ticks,
        r.elapsed_s,
        r.achieved_hz,
        r.period_us.p99,
        r.period_us.max,
        r.compute_us.p99,
        r.compute_us.max,
        r.overruns,
        r.late_starts,
        physics_hz,
        physics_steps
    )
}

impl eframe::App for ViewerApp {
    fn clear_color(&self, _visuals: &egui::Visuals) -> [f32; 4] {
        BACKGROUND.to_normalized_gamma_f32()
    }

    fn on_exit(&mut self) {
        #[cfg(not(target_arch = "wasm32"))]
        if let Some((r, physics)) = self.session.stop()
            && self.opts.screenshot.is_some()
        {
            println!("{}", run_report_line(&r, physics.as_ref()));
        }
        #[cfg(target_arch = "wasm32")]
        self.session.halt();
    }

    fn ui(&mut self, ui: &mut egui::Ui, frame: &mut eframe::Frame) {
        let now = Instant::now();
        let interval_ms = self
            .last_ui
            .replace(now)
            .map_or(0.0, |t| (now - t).as_secs_f64() * 1e3);
        self.frame_times.push_back(now);
        while self.frame_times.len() > 2
            && now
                .duration_since(*self.frame_times.front().expect("non-empty"))
                .as_secs_f64()
                > 1.0
        {
            self.frame_times.pop_front();
        }
        self.drive_device();
        let t_latest = Instant::now();
        self.frame.clone_from(self.session.latest());
        let latest_ms = t_latest.elapsed().as_secs_f64() * 1e3;
        let f = &self.frame;
        if self.history.back().is_none_or(|s| f.t_s > s.t_s) {
            self.history.push_back(Sample {
                t_s: f.t_s,
                force_n: f.force_n,
                probe_u_m: f.probe_u_m,
            });
        }
        while self
            .history
            .front()
            .is_some_and(|s| s.t_s < f.t_s - HISTORY_S)
        {
            self.history.pop_front();
        }

        let t_panels = Instant::now();
        // The panels draw no background of their own: the window is
        // cleared to the view's background once (`clear_color`), and on a
        // software rasteriser every full-panel fill is a textured, blended
        // pass over its pixels each frame.
        let panel = egui::Frame::side_top_panel(ui.style()).fill(Color32::TRANSPARENT);
        egui::Panel::left("controls")
            .frame(panel)
            .default_size(270.0)
            .show(ui, |ui| {
                egui::ScrollArea::vertical().show(ui, |ui| self.side_panel(ui));
            });
        egui::Panel::bottom("plots")
            .frame(panel)
            .resizable(true)
            .min_size(190.0)
            .default_size(230.0)
            .show(ui, |ui| self.plots(ui));
        let panels_ms = t_panels.elapsed().as_secs_f64() * 1e3;
        // The 3D view's background is the window's clear colour
        // (`clear_color`): no full-view fill drawn over it every frame.
        egui::CentralPanel::default()
            .frame(egui::Frame::NONE)
            .show(ui, |ui| self.view3d(ui));
        self.profile.add(FrameTimes {
            interval_ms,
            ui_ms: now.elapsed().as_secs_f64() * 1e3,
            latest_ms,
            mesh_ms: self.mesh_ms,
            panels_ms,
            eframe_cpu_ms: frame.info().cpu_usage.map(|s| s as f64 * 1e3),
        });

        self.frames += 1;
        #[cfg(target_arch = "wasm32")]
        if self.frames.is_multiple_of(10) || self.opts.press {
            crate::web::publish_state(&self.state_json(None, ui.ctx().pixels_per_point()));
        }
        if let Some(path) = self.opts.screenshot.clone() {
            if !self.shot_requested && self.frames >= self.opts.frames.max(1) {
                let slot = self.shot_image.clone();
                ui.ctx().request_screenshot(move |img| {
                    if let Ok(mut s) = slot.lock() {
                        *s = Some(img);
                    }
                });
                self.shot_requested = true;
            }
            let taken = self.shot_image.lock().ok().and_then(|mut s| s.take());
            if let Some(img) = taken {
                let r = save_png(&path, &img);
                if r.is_ok() {
                    println!(
                        "{}",
                        self.state_json(Some(&path), ui.ctx().pixels_per_point())
                    );
                }
                if let Ok(mut out) = self.shot_result.lock() {
                    *out = Some(r);
                }
                ui.ctx().send_viewport_cmd(egui::ViewportCommand::Close);
            }
            if self.started.elapsed().as_secs() > self.opts.screenshot_timeout_s {
                if let Ok(mut out) = self.shot_result.lock() {
                    *out = Some(Err(format!(
                        "no screenshot after {} s ({} frames drawn)",
                        self.opts.screenshot_timeout_s, self.frames
                    )));
                }
                ui.ctx().send_viewport_cmd(egui::ViewportCommand::Close);
            }
        }
        if self.opts.screenshot.is_some() || self.busy() {
            ui.ctx().request_repaint();
        } else {
            // Nothing moves: redraw a few times a second for the rates
            // (input events repaint at once anyway).
            ui.ctx()
                .request_repaint_after(std::time::Duration::from_millis(IDLE_REPAINT_MS));
        }
    }
}

/// A plot's title with its legend beside it (coloured names), above the
/// plot, where it covers no data.
fn caption(ui: &mut egui::Ui, title: &str, series: &[(&str, Color32)]) {
    ui.horizontal(|ui| {
        ui.label(title);
        for &(name, colour) in series {
            ui.label(egui::RichText::new(format!("\u{2014} {name}")).color(colour));
        }
    });
}

/// A fixed (no drag, zoom or scroll) plot from `t_start` to `t_end` (s),
/// y from 0, no background fill, no legend inside (see [`caption`]).
fn time_plot(id: &str, width: f32, height: f32, t_start: f64, t_end: f64) -> Plot<'_> {
    Plot::new(id)
        .width(width)
        .height(height)
        .include_x(t_start)
        .include_x(t_end.max(t_start + 1e-3))
        .include_y(0.0)
        .allow_drag(false)
        .allow_zoom(false)
        .allow_scroll(false)
        .show_background(false)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn decimate_keeps_the_ends_and_the_peaks_within_its_budget() {
        let pts: Vec<[f64; 2]> = (0..5000)
            .map(|i| [i as f64, if i == 2345 { 9.0 } else { (i % 7) as f64 }])
            .collect();
        let d = decimate(&pts, PLOT_POINTS);
        assert!(d.len() <= PLOT_POINTS, "{}", d.len());
        assert_eq!(d.first(), pts.first());
        assert_eq!(d.last(), pts.last());
        assert!(d.contains(&[2345.0, 9.0]));
        assert!(d.windows(2).all(|w| w[0][0] < w[1][0]));
        let few = &pts[..100];
        assert_eq!(decimate(few, PLOT_POINTS), few.to_vec());
    }
}
