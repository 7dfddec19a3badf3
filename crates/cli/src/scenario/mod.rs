//! Scenario files (TOML): loading, checking, and building the engine from
//! them. The format is `docs/scenario-format.md` (a superset of the
//! project's interface contract).
//!
//! Loading goes in two passes: serde reads the file into the [`raw`] types
//! (unknown keys and wrong types are refused there, with the line from
//! toml's spans and the key path from `serde_path_to_error`), then
//! [`Scenario::load`] checks the values and resolves files, and
//! [`build::Model::build`] makes the network and checks what needs it (a
//! region that selects no node, for one). Every error is one line naming
//! the file, the line and the key.

pub mod build;
mod check;
pub mod error;
pub mod extent;
pub mod memory;
pub mod raw;

use std::path::{Path, PathBuf};

use hapticell_core::{Components, Material, Method, Region, TemplateKind};

pub use error::{KeyPath, ScenarioError, Seg, Source};
use raw::{Axis, RawBox, RawScenario, RawSphere};

/// A region of a scenario item, with where it was written.
#[derive(Debug, Clone)]
pub struct Placed<T> {
    /// The item.
    pub item: T,
    /// Its key path (`fixed[0]`).
    pub key: KeyPath,
}

/// The geometry.
#[derive(Debug, Clone)]
pub enum Domain {
    /// A box from `min` to `max` (m), `cubes` cubes of edge `spacing`.
    Box {
        /// Lower corner (m).
        min: [f64; 3],
        /// Number of cubes per axis.
        cubes: [usize; 3],
    },
    /// A mesh file, voxelized at the spacing.
    Mesh {
        /// Resolved path.
        path: PathBuf,
        /// The unit of its coordinates.
        units: String,
        /// A factor on the coordinates after `units` (1 by default).
        scale: f64,
    },
    /// The built-in liver phantom (`hapticell_mesh::phantom`, 20 x 15 x 8
    /// cm), voxelized at the spacing.
    Phantom,
}

/// A support: components held at zero.
#[derive(Debug, Clone, Copy)]
pub struct Fixed {
    /// Which nodes.
    pub region: Region,
    /// Which components.
    pub components: Components,
}

/// What a load applies.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum LoadKind {
    /// A total force (N) split equally over the region's nodes.
    Force([f64; 3]),
    /// A traction (Pa) on the free faces whose centres lie in the region.
    Traction([f64; 3]),
}

/// A load with its time window.
#[derive(Debug, Clone, Copy)]
pub struct Load {
    /// Force or traction.
    pub kind: LoadKind,
    /// Where.
    pub region: Region,
    /// Active from (s).
    pub start_s: f64,
    /// Active until (s), inclusive; infinite when not given.
    pub end_s: f64,
}

impl Load {
    /// Whether the load acts at time `t_s`.
    pub fn active_at(&self, t_s: f64) -> bool {
        t_s >= self.start_s - 1e-12 && t_s <= self.end_s + 1e-12
    }
}

/// Driven nodes.
#[derive(Debug, Clone, Copy)]
pub struct Displacement {
    /// Final displacement (m).
    pub value_m: [f64; 3],
    /// Speed along `value_m` (m/s); `None`: a step at `start_s`.
    pub velocity_m_s: Option<f64>,
    /// When the motion starts (s).
    pub start_s: f64,
    /// Which components are driven.
    pub components: Components,
    /// Which nodes.
    pub region: Region,
}

impl Displacement {
    /// The fraction of `value_m` reached at time `t_s` (0 to 1).
    pub fn fraction_at(&self, t_s: f64) -> f64 {
        let tau = t_s - self.start_s;
        if tau < -1e-12 {
            return 0.0;
        }
        let mag = norm(self.value_m);
        match self.velocity_m_s {
            None => 1.0,
            Some(_) if mag == 0.0 => 1.0,
            Some(v) => (v * tau.max(0.0) / mag).min(1.0),
        }
    }
    /// The prescribed displacement at `t_s` (m).
    pub fn value_at(&self, t_s: f64) -> [f64; 3] {
        let f = self.fraction_at(t_s);
        self.value_m.map(|x| x * f)
    }
}

/// The tool of a scenario.
#[derive(Debug, Clone)]
pub struct Tool {
    /// Sphere radius (m).
    pub radius_m: f64,
    /// `[t, x, y, z]` keyframes (s, m), increasing in t.
    pub path: Vec<[f64; 4]>,
    /// Device preset name.
    pub device: String,
}

impl Tool {
    /// The tool centre at `t_s` (m), linear between keyframes, held before
    /// the first and after the last.
    pub fn position_at(&self, t_s: f64) -> [f64; 3] {
        let p = &self.path;
        if t_s <= p[0][0] {
            return [p[0][1], p[0][2], p[0][3]];
        }
        for w in p.windows(2) {
            let (a, b) = (w[0], w[1]);
            if t_s <= b[0] {
                let s = if b[0] > a[0] {
                    (t_s - a[0]) / (b[0] - a[0])
                } else {
                    1.0
                };
                return std::array::from_fn(|i| a[i + 1] + s * (b[i + 1] - a[i + 1]));
            }
        }
        let l = p[p.len() - 1];
        [l[1], l[2], l[3]]
    }
}

/// How to solve.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Solve {
    /// The equilibrium with every load and the final displacements.
    Static,
    /// A time history.
    Dynamic {
        /// Time step (s).
        dt_s: f64,
        /// Simulated time (s).
        duration_s: f64,
        /// Time between output rows and frames (s).
        output_every_s: f64,
    },
}

/// A probe.
#[derive(Debug, Clone)]
pub struct Probe {
    /// Its name.
    pub name: String,
    /// The point asked for (m).
    pub at: [f64; 3],
}

/// Where a region material applies.
#[derive(Debug, Clone)]
pub enum MaterialShape {
    /// A box or sphere.
    Region(Region),
    /// Inside a closed surface mesh (resolved path, units).
    Mesh(PathBuf, String),
}

/// A material for the cubes whose centres lie in a shape.
#[derive(Debug, Clone)]
pub struct RegionMaterial {
    /// Where.
    pub shape: MaterialShape,
    /// What.
    pub material: Material,
}

/// A checked scenario.
#[derive(Debug, Clone)]
pub struct Scenario {
    /// The file's text and name, for errors found later.
    pub source: Source,
    /// The base material.
    pub material: Material,
    /// The geometry.
    pub domain: Domain,
    /// Cube edge h (m).
    pub spacing_m: f64,
    /// Template builder.
    pub templates: TemplateKind,
    /// Output saturation (m).
    pub displacement_scale_m: Option<f64>,
    /// Supports.
    pub fixed: Vec<Placed<Fixed>>,
    /// Loads.
    pub loads: Vec<Placed<Load>>,
    /// Driven nodes.
    pub displacements: Vec<Placed<Displacement>>,
    /// The tool.
    pub tool: Option<Placed<Tool>>,
    /// How to solve.
    pub solve: Solve,
    /// Tolerance of each solve or step.
    pub tolerance: f64,
    /// Iterations at most per solve or step.
    pub max_iterations: usize,
    /// The relaxation scheme.
    pub method: Method,
    /// The relaxation of the physics steps with `[haptics] physics_period`:
    /// `method` where the file names one, else [`Method::MgCg`] (as the
    /// physics thread of `hapticell run`; `jacobi` for `fd` templates).
    pub physics_method: Method,
    /// Probes.
    pub probes: Vec<Placed<Probe>>,
    /// Region materials, later entries win.
    pub region_materials: Vec<Placed<RegionMaterial>>,
    /// Loading velocities of a sweep (m/s).
    pub sweep_velocities: Option<Vec<f64>>,
    /// Whether dynamic runs write `.vtu` frames.
    pub vtk_frames: bool,
    /// Time between VTK frames (s), if given.
    pub vtk_every_s: Option<f64>,
    /// `[haptics] physics_period`: the tool's force by the two-loop
    /// algorithm in simulated time, the network stepped every this many
    /// time steps (`None`: single-rate, every step).
    pub physics_period_steps: Option<u32>,
}

/// Euclidean norm.
pub fn norm(v: [f64; 3]) -> f64 {
    (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt()
}

fn finite3(v: [f64; 3]) -> bool {
    v.iter().all(|x| x.is_finite())
}

fn components(axes: &Option<Vec<Axis>>) -> Components {
    match axes {
        None => Components::ALL,
        Some(v) => v.iter().fold(Components::NONE, |c, a| {
            c.with(match a {
                Axis::X => Components::X,
                Axis::Y => Components::Y,
                Axis::Z => Components::Z,
            })
        }),
    }
}

/// Largest scenario or tool-path file read (bytes): 64 MiB.
pub const MAX_SCENARIO_BYTES: u64 = 64 << 20;

/// A regular text file of at most `max_bytes`, as UTF-8
/// ([`hapticell_mesh::read::read_input_file`]).
pub fn read_text(path: &Path, max_bytes: u64) -> std::io::Result<String> {
    let data = hapticell_mesh::read::read_input_file(path, max_bytes)?;
    String::from_utf8(data)
        .map_err(|_| std::io::Error::new(std::io::ErrorKind::InvalidData, "not UTF-8 text"))
}

impl Scenario {
    /// Reads and checks a scenario file.
    pub fn load(path: &Path) -> Result<Self, ScenarioError> {
        let text = read_text(path, MAX_SCENARIO_BYTES).map_err(|e| ScenarioError {
            file: path.to_path_buf(),
            line: None,
            key: None,
            message: format!("cannot read the scenario file: {e}"),
        })?;
        Self::parse(path, text)
    }

    /// Checks a scenario's text; `path` names it in errors and anchors its
    /// relative file names.
    pub fn parse(path: &Path, text: String) -> Result<Self, ScenarioError> {
        let src = Source::new(path, text);
        check_magnitudes(&src)?;
        let raw = deserialize(&src)?;
        Self::check(src, raw)
    }

    /// The value checks, section by section ([`check`]), then the
    /// scenario.
    fn check(src: Source, raw: RawScenario) -> Result<Self, ScenarioError> {
        let base = match src.file.parent() {
            Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
            _ => PathBuf::from("."),
        };
        let material = material(&src, &KeyPath::root("material"), &raw.material, None)?;
        let (domain, spacing_m) = check::domain(&src, &base, &raw.domain)?;
        let templates = check::model(&src, &raw.model)?;
        let solve = check::solve(&src, &raw.solve, templates)?;
        let dynamic = matches!(solve.solve, Solve::Dynamic { .. });
        check::output(&src, &raw.output)?;
        let fixed = check::fixed(&src, &raw.fixed)?;
        let loads = check::loads(&src, &raw.load)?;
        let displacements = check::displacements(&src, &raw.displacement)?;
        let tool = match &raw.tool {
            None => None,
            Some(t) => {
                let key = KeyPath::root("tool");
                Some(Placed {
                    item: tool(&src, &base, &key, t, dynamic)?,
                    key,
                })
            }
        };
        let probes = check::probes(&src, &raw.probe)?;
        let region_materials =
            check::region_materials(&src, &base, &raw.region_material, &material)?;
        let sweep_velocities = check::sweep(&src, raw.sweep.as_ref(), &displacements, dynamic)?;
        let physics_period_steps =
            check::haptics(&src, raw.haptics.as_ref(), &solve.solve, tool.is_some())?;
        Ok(Self {
            source: src,
            material,
            domain,
            spacing_m,
            templates,
            displacement_scale_m: raw.model.displacement_scale,
            fixed,
            loads,
            displacements,
            tool,
            solve: solve.solve,
            tolerance: solve.tolerance,
            max_iterations: solve.max_iterations,
            method: solve.method,
            physics_method: solve.physics_method,
            probes,
            region_materials,
            sweep_velocities,
            vtk_frames: raw.output.vtk_frames.unwrap_or(true),
            vtk_every_s: raw.output.vtk_every,
            physics_period_steps,
        })
    }

    /// This scenario with every `[[displacement]]` moving at `v_m_s`.
    pub fn with_velocity(&self, v_m_s: f64) -> Self {
        let mut s = self.clone();
        for d in &mut s.displacements {
            d.item.velocity_m_s = Some(v_m_s);
        }
        s
    }
}

/// serde pass: the raw types, with line and key path on failure.
fn deserialize(src: &Source) -> Result<RawScenario, ScenarioError> {
    let de = toml::Deserializer::parse(&src.text).map_err(|e| ScenarioError {
        file: src.file.clone(),
        line: e.span().map(|s| src.line_of(s.start)),
        key: None,
        message: format!("not valid TOML: {}", e.message().trim()),
    })?;
    serde_path_to_error::deserialize(de).map_err(|e| {
        let path = e.path().to_string();
        let inner = e.inner();
        let mut key = KeyPath::default();
        for seg in e.path().iter() {
            match seg {
                serde_path_to_error::Segment::Seq { index } => key.0.push(Seg::Index(*index)),
                serde_path_to_error::Segment::Map { key: k } => key.0.push(Seg::Key(k.clone())),
                serde_path_to_error::Segment::Enum { variant } => {
                    key.0.push(Seg::Key(variant.clone()))
                }
                serde_path_to_error::Segment::Unknown => {}
            }
        }
        let line = inner
            .span()
            .map(|s| src.line_of(s.start))
            .or_else(|| src.locate(&key));
        ScenarioError {
            file: src.file.clone(),
            line,
            key: (path != ".").then_some(path),
            message: inner.message().trim().to_string(),
        }
    })
}

fn box_region(src: &Source, key: &KeyPath, b: &RawBox) -> Result<Region, ScenarioError> {
    let r = Region::Box {
        min: b.min,
        max: b.max,
    };
    if !r.is_valid() {
        return Err(src.error(
            key,
            format!(
                "a box needs finite corners with min <= max, got min {:?} max {:?}",
                b.min, b.max
            ),
        ));
    }
    Ok(r)
}

fn sphere_region(src: &Source, key: &KeyPath, s: &RawSphere) -> Result<Region, ScenarioError> {
    let r = Region::Sphere {
        center: s.center,
        radius: s.radius,
    };
    if !r.is_valid() {
        return Err(src.error(
            key,
            format!(
                "a sphere needs a finite centre and a radius >= 0 m, got radius {}",
                s.radius
            ),
        ));
    }
    Ok(r)
}

/// Exactly one of `box` and `sphere`.
fn region(
    src: &Source,
    key: &KeyPath,
    bbox: Option<&RawBox>,
    sphere: Option<&RawSphere>,
) -> Result<Region, ScenarioError> {
    match (bbox, sphere) {
        (Some(b), None) => box_region(src, &key.key("box"), b),
        (None, Some(s)) => sphere_region(src, &key.key("sphere"), s),
        (Some(_), Some(_)) => Err(src.error(key, "give either `box` or `sphere`, not both")),
        (None, None) => Err(src.error(
            key,
            "needs a region: `box = { min, max }` or `sphere = { center, radius }`",
        )),
    }
}

/// A material from Lame or Young-Poisson keys; `base` gives the density
/// and viscosity defaults of a region material.
fn material(
    src: &Source,
    key: &KeyPath,
    m: &raw::RawMaterial,
    base: Option<&Material>,
) -> Result<Material, ScenarioError> {
    let density = m
        .density
        .unwrap_or(base.map_or(1000.0, |b| b.density_kg_m3));
    let viscosity = m
        .viscosity
        .unwrap_or(base.map_or(0.0, |b| b.viscosity_pa_s));
    let r = match (m.lambda, m.mu, m.young, m.poisson) {
        (Some(l), Some(mu), None, None) => Material::from_lame(l, mu, density, viscosity),
        (None, None, Some(e), Some(nu)) => Material::from_young_poisson(e, nu, density, viscosity),
        _ => {
            return Err(src.error(
                key,
                "invalid material: give either `lambda` and `mu` (Pa) or `young` (Pa) and `poisson`",
            ));
        }
    };
    let m = r.map_err(|e| src.error(key, format!("invalid material: {e}")))?;
    // The derived constants stay in range too (a Poisson's ratio a hair
    // below 0.5 makes lambda overflow what the inputs' check allows).
    let derived = [
        ("lambda", m.lambda_pa),
        ("mu", m.mu_pa),
        ("the P-wave modulus lambda + 2 mu", m.p_wave_modulus_pa()),
        ("the viscous lambda", m.viscous_lambda_pa_s()),
        ("the viscous mu", m.viscous_mu_pa_s()),
    ];
    for (name, v) in derived {
        if !(v.is_finite() && v.abs() <= MAX_MAGNITUDE) {
            return Err(src.error(
                key,
                format!("invalid material: {name} comes out as {v:e}, beyond {MAX_MAGNITUDE:e}"),
            ));
        }
    }
    Ok(m)
}

/// Largest magnitude of any number in a scenario (1e15): beyond it,
/// products the engine forms (a modulus times a spacing over a time step
/// squared, a density times a cube's volume) could leave the range of its
/// floating-point numbers.
pub const MAX_MAGNITUDE: f64 = 1e15;
/// Smallest non-zero magnitude of any number in a scenario (1e-15).
pub const MIN_MAGNITUDE: f64 = 1e-15;

/// Every number in the scenario is finite and zero or of a magnitude from
/// [`MIN_MAGNITUDE`] to [`MAX_MAGNITUDE`]; the first that is not is an
/// error naming its key.
fn check_magnitudes(src: &Source) -> Result<(), ScenarioError> {
    use toml::de::{DeTable, DeValue};
    fn walk(src: &Source, v: &DeValue<'_>, at: &mut KeyPath) -> Result<(), ScenarioError> {
        let x = match v {
            DeValue::Float(f) => f.to_string().parse::<f64>().ok(),
            DeValue::Integer(i) => i.to_string().parse::<f64>().ok(),
            DeValue::Table(t) => {
                for (k, x) in t {
                    at.0.push(Seg::Key(k.get_ref().to_string()));
                    walk(src, x.get_ref(), at)?;
                    at.0.pop();
                }
                return Ok(());
            }
            DeValue::Array(a) => {
                for (i, x) in a.iter().enumerate() {
                    at.0.push(Seg::Index(i));
                    walk(src, x.get_ref(), at)?;
                    at.0.pop();
                }
                return Ok(());
            }
            _ => return Ok(()),
        };
        let Some(x) = x else {
            return Ok(());
        };
        if !x.is_finite() {
            return Err(src.error(at, format!("{x} is not a finite number")));
        }
        if x != 0.0 && !(MIN_MAGNITUDE..=MAX_MAGNITUDE).contains(&x.abs()) {
            return Err(src.error(
                at,
                format!(
                    "{x:e} is out of range: numbers in a scenario are 0 or of a magnitude from {MIN_MAGNITUDE:e} to {MAX_MAGNITUDE:e} (SI units)"
                ),
            ));
        }
        Ok(())
    }
    // A file that does not parse is reported by the deserializer.
    let Ok(table) = DeTable::parse(&src.text) else {
        return Ok(());
    };
    walk(
        src,
        &DeValue::Table(table.into_inner()),
        &mut KeyPath::default(),
    )
}

fn check_units(src: &Source, key: &KeyPath, u: &str) -> Result<(), ScenarioError> {
    if hapticell_mesh::Units::parse(u).is_some() {
        Ok(())
    } else {
        Err(src.error(
            key,
            format!("unknown unit `{u}`, expected \"m\", \"cm\" or \"mm\""),
        ))
    }
}

/// A file name relative to the scenario's folder, which must exist.
fn resolve_file(
    src: &Source,
    base: &Path,
    key: &KeyPath,
    name: &str,
    what: &str,
) -> Result<PathBuf, ScenarioError> {
    let p = Path::new(name);
    let path = if p.is_absolute() {
        p.to_path_buf()
    } else {
        base.join(p)
    };
    if !path.is_file() {
        return Err(src.error(
            key,
            format!("{what} `{name}` not found (looked for {})", path.display()),
        ));
    }
    Ok(path)
}

fn tool(
    src: &Source,
    base: &Path,
    key: &KeyPath,
    t: &raw::RawTool,
    dynamic: bool,
) -> Result<Tool, ScenarioError> {
    if !dynamic {
        return Err(src.error(key, "a [tool] needs [solve] kind = \"dynamic\""));
    }
    if !(t.radius.is_finite() && t.radius > 0.0) {
        return Err(src.error(
            &key.key("radius"),
            format!("must be a positive length in metres, got {}", t.radius),
        ));
    }
    let path = match (&t.path, &t.path_file) {
        (Some(_), Some(_)) => {
            return Err(src.error(key, "give either `path` or `path_file`, not both"));
        }
        (None, None) => return Err(src.error(key, "needs a `path` or a `path_file`")),
        (Some(p), None) => p.clone(),
        (None, Some(f)) => {
            let fk = key.key("path_file");
            let file = resolve_file(src, base, &fk, f, "path file")?;
            read_path_csv(&file).map_err(|m| src.error(&fk, m))?
        }
    };
    let pk = key.key(if t.path.is_some() {
        "path"
    } else {
        "path_file"
    });
    if path.is_empty() {
        return Err(src.error(&pk, "needs at least one [t, x, y, z] keyframe"));
    }
    if path.iter().any(|k| !k.iter().all(|x| x.is_finite())) {
        return Err(src.error(&pk, "keyframes must be finite numbers"));
    }
    if path.windows(2).any(|w| w[1][0] < w[0][0]) {
        return Err(src.error(&pk, "keyframe times must not decrease"));
    }
    let device = t.device.clone().unwrap_or_else(|| "falcon".into());
    if hapticell_core::haptics::DeviceSpec::preset(&device).is_none() {
        return Err(src.error(
            &key.key("device"),
            format!(
                "unknown device `{device}`, expected one of {:?}",
                hapticell_core::haptics::DeviceSpec::PRESET_NAMES
            ),
        ));
    }
    Ok(Tool {
        radius_m: t.radius,
        path,
        device,
    })
}

/// Reads `t,x,y,z` rows (an optional header line; `#` comments).
fn read_path_csv(file: &Path) -> Result<Vec<[f64; 4]>, String> {
    let text = read_text(file, MAX_SCENARIO_BYTES)
        .map_err(|e| format!("cannot read {}: {e}", file.display()))?;
    let mut out = Vec::new();
    for (n, line) in text.lines().enumerate() {
        let l = line.trim();
        if l.is_empty() || l.starts_with('#') {
            continue;
        }
        let cols: Vec<&str> = l.split(',').map(str::trim).collect();
        let nums: Result<Vec<f64>, _> = cols.iter().map(|c| c.parse::<f64>()).collect();
        match nums {
            Ok(v) if v.len() == 4 => out.push([v[0], v[1], v[2], v[3]]),
            Err(_) if out.is_empty() && n == 0 => continue, // a header
            _ => {
                return Err(format!(
                    "{}:{}: expected four numbers t,x,y,z",
                    file.display(),
                    n + 1
                ));
            }
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(text: &str) -> Result<Scenario, ScenarioError> {
        Scenario::parse(Path::new("t.toml"), text.to_string())
    }

    const MIN: &str = "[material]\nyoung = 1800.0\npoisson = 0.45\n[domain]\nbox = { min = [0.0, 0.0, 0.0], max = [0.2, 0.2, 0.1] }\nspacing = 0.1\n";

    #[test]
    fn defaults() {
        let s = parse(MIN).unwrap();
        assert_eq!(s.solve, Solve::Static);
        assert_eq!(s.templates, TemplateKind::Hex);
        assert_eq!(s.method, Method::Cg);
        assert_eq!(s.material.density_kg_m3, 1000.0);
        assert_eq!(s.material.viscosity_pa_s, 0.0);
        assert!(matches!(
            s.domain,
            Domain::Box {
                cubes: [2, 2, 1],
                ..
            }
        ));
        let fd = parse(&format!("{MIN}[model]\ntemplates = \"fd\"\n")).unwrap();
        assert_eq!(fd.method, Method::Jacobi);
    }

    #[test]
    fn ramps_and_paths() {
        let d = Displacement {
            value_m: [0.0, 0.0, -0.05],
            velocity_m_s: Some(0.1),
            start_s: 0.2,
            components: Components::ALL,
            region: Region::Sphere {
                center: [0.0; 3],
                radius: 1.0,
            },
        };
        assert_eq!(d.fraction_at(0.1), 0.0);
        assert!((d.fraction_at(0.45) - 0.5).abs() < 1e-12);
        assert_eq!(d.fraction_at(2.0), 1.0);
        assert!((d.value_at(0.45)[2] + 0.025).abs() < 1e-12);
        let step = Displacement {
            velocity_m_s: None,
            ..d
        };
        assert_eq!(step.fraction_at(0.2), 1.0);
        let t = Tool {
            radius_m: 0.01,
            path: vec![[1.0, 0.0, 0.0, 1.0], [2.0, 1.0, 0.0, 0.0]],
            device: "falcon".into(),
        };
        assert_eq!(t.position_at(0.0), [0.0, 0.0, 1.0]);
        assert_eq!(t.position_at(1.5), [0.5, 0.0, 0.5]);
        assert_eq!(t.position_at(9.0), [1.0, 0.0, 0.0]);
        let l = Load {
            kind: LoadKind::Force([0.0; 3]),
            region: d.region,
            start_s: 0.1,
            end_s: 0.2,
        };
        assert!(!l.active_at(0.05) && l.active_at(0.1) && l.active_at(0.2) && !l.active_at(0.25));
    }

    #[test]
    fn errors_name_line_and_key() {
        let e = parse(&format!(
            "{MIN}[[probe]]\nname = \"a\"\nat = [0.0, 0.0, \"x\"]\n"
        ))
        .unwrap_err();
        assert_eq!(e.line, Some(9), "{e}");
        assert_eq!(e.key.as_deref(), Some("probe[0].at[2]"));
        let e = parse(&format!("{MIN}[[load]]\nforce = [0.0, 0.0, 1.0]\n")).unwrap_err();
        assert_eq!(e.line, Some(7), "{e}");
        assert!(
            e.to_string()
                .starts_with("t.toml:7: `load[0]`: needs a region"),
            "{e}"
        );
    }
}
