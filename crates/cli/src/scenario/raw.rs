//! The scenario file as written: serde types that mirror the TOML one to
//! one, every table `deny_unknown_fields`, so that a misspelt key is an
//! error rather than a silent default. Nothing here checks values; see
//! [`super::Scenario::load`].

use serde::Deserialize;

/// The whole file.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawScenario {
    /// `[material]`: the tissue (required).
    pub material: RawMaterial,
    /// `[domain]`: the geometry (required).
    pub domain: RawDomain,
    /// `[model]`: the discretisation.
    #[serde(default)]
    pub model: RawModel,
    /// `[[fixed]]`: supports.
    #[serde(default)]
    pub fixed: Vec<RawFixed>,
    /// `[[load]]`: forces and tractions.
    #[serde(default)]
    pub load: Vec<RawLoad>,
    /// `[[displacement]]`: driven nodes.
    #[serde(default)]
    pub displacement: Vec<RawDisplacement>,
    /// `[tool]`: a sphere moved along a path.
    pub tool: Option<RawTool>,
    /// `[solve]`: static or dynamic.
    #[serde(default)]
    pub solve: RawSolve,
    /// `[[probe]]`: nodes whose displacement is recorded.
    #[serde(default)]
    pub probe: Vec<RawProbe>,
    /// `[[region_material]]`: other materials inside regions.
    #[serde(default)]
    pub region_material: Vec<RawRegionMaterial>,
    /// `[sweep]`: one run per value of a parameter.
    pub sweep: Option<RawSweep>,
    /// `[output]`: what to write.
    #[serde(default)]
    pub output: RawOutput,
    /// `[haptics]`: how the tool's force is computed.
    pub haptics: Option<RawHaptics>,
}

/// `[haptics]`.
#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawHaptics {
    /// The physics period of the two-loop haptics (s), a multiple of `dt`.
    pub physics_period: Option<f64>,
}

/// `[output]`.
#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawOutput {
    /// Dynamic runs: a `.vtu` per output time (default true); false writes
    /// only the final `result.vtu`.
    pub vtk_frames: Option<bool>,
    /// Time between VTK frames (s); default `output_every`, made coarser
    /// so that a run writes at most about 100 frames.
    pub vtk_every: Option<f64>,
}

/// `[material]` and the material keys of `[[region_material]]`.
#[derive(Debug, Default, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawMaterial {
    /// First Lame parameter (Pa).
    pub lambda: Option<f64>,
    /// Shear modulus (Pa).
    pub mu: Option<f64>,
    /// Young's modulus (Pa).
    pub young: Option<f64>,
    /// Poisson's ratio.
    pub poisson: Option<f64>,
    /// Density (kg/m^3).
    pub density: Option<f64>,
    /// Kelvin-Voigt viscosity eta (Pa s).
    pub viscosity: Option<f64>,
}

/// `box = { min, max }` (m).
#[derive(Debug, Clone, Copy, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawBox {
    /// Lower corner (m).
    pub min: [f64; 3],
    /// Upper corner (m).
    pub max: [f64; 3],
}

/// `sphere = { center, radius }` (m).
#[derive(Debug, Clone, Copy, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawSphere {
    /// Centre (m).
    pub center: [f64; 3],
    /// Radius (m).
    pub radius: f64,
}

/// `[domain]`.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawDomain {
    /// A box filled with cubes.
    #[serde(rename = "box")]
    pub bbox: Option<RawBox>,
    /// A mesh file (tetrahedral volume or closed surface), relative to the
    /// scenario file's folder.
    pub mesh: Option<String>,
    /// The unit of the mesh file's coordinates: m, cm or mm.
    pub units: Option<String>,
    /// A factor applied to the mesh's coordinates after `units` (extension).
    pub scale: Option<f64>,
    /// A built-in model instead of a box or a mesh: `"liver-phantom"`
    /// (extension).
    pub builtin: Option<String>,
    /// Cube edge h (m).
    pub spacing: f64,
}

/// `[model]`.
#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawModel {
    /// Template builder.
    pub templates: Option<Templates>,
    /// Output saturation (m), see `CnnParams::displacement_scale_m`.
    pub displacement_scale: Option<f64>,
}

/// `templates = "hex" | "fd"`.
#[derive(Debug, Clone, Copy, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "lowercase")]
pub enum Templates {
    /// Trilinear hexahedra.
    Hex,
    /// The paper's finite differences.
    Fd,
}

/// A component name.
#[derive(Debug, Clone, Copy, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "lowercase")]
pub enum Axis {
    /// x.
    X,
    /// y.
    Y,
    /// z.
    Z,
}

/// `[[fixed]]`.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawFixed {
    /// Box region.
    #[serde(rename = "box")]
    pub bbox: Option<RawBox>,
    /// Sphere region.
    pub sphere: Option<RawSphere>,
    /// Held components (default all).
    pub components: Option<Vec<Axis>>,
}

/// `[[load]]`.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawLoad {
    /// Total force (N), split equally over the region's nodes.
    pub force: Option<[f64; 3]>,
    /// Traction (Pa) on the free faces whose centres lie in the region.
    pub traction: Option<[f64; 3]>,
    /// Box region.
    #[serde(rename = "box")]
    pub bbox: Option<RawBox>,
    /// Sphere region.
    pub sphere: Option<RawSphere>,
    /// Active from (s).
    pub start: Option<f64>,
    /// Active until (s).
    pub end: Option<f64>,
}

/// `[[displacement]]`.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawDisplacement {
    /// Final displacement (m).
    pub value: [f64; 3],
    /// Speed along `value` (m/s); absent: a step.
    pub velocity: Option<f64>,
    /// When the motion starts (s).
    pub start: Option<f64>,
    /// Driven components (default all three).
    pub components: Option<Vec<Axis>>,
    /// Box region.
    #[serde(rename = "box")]
    pub bbox: Option<RawBox>,
    /// Sphere region.
    pub sphere: Option<RawSphere>,
}

/// `[tool]`.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawTool {
    /// Tool sphere radius (m).
    pub radius: f64,
    /// `[t, x, y, z]` keyframes (s, m).
    pub path: Option<Vec<[f64; 4]>>,
    /// A CSV file of `t,x,y,z` rows, relative to the scenario's folder.
    pub path_file: Option<String>,
    /// Device preset.
    pub device: Option<String>,
}

/// `kind = "static" | "dynamic"`.
#[derive(Debug, Clone, Copy, Default, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "lowercase")]
pub enum SolveKind {
    /// Equilibrium.
    #[default]
    Static,
    /// Time history.
    Dynamic,
}

/// `method = "cg" | "jacobi" | "mgcg"`.
#[derive(Debug, Clone, Copy, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "lowercase")]
pub enum RawMethod {
    /// Preconditioned conjugate gradients.
    Cg,
    /// Plain CNN relaxation.
    Jacobi,
    /// Conjugate gradients preconditioned by a multigrid V-cycle.
    Mgcg,
}

/// `[solve]`.
#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawSolve {
    /// Static or dynamic.
    pub kind: Option<SolveKind>,
    /// Relative residual to reach (each solve or step).
    pub tolerance: Option<f64>,
    /// Iterations at most per solve or step.
    pub max_iterations: Option<u64>,
    /// Relaxation scheme.
    pub method: Option<RawMethod>,
    /// Time step (s).
    pub dt: Option<f64>,
    /// Simulated time (s).
    pub duration: Option<f64>,
    /// Time between outputs (s).
    pub output_every: Option<f64>,
}

/// `[[probe]]`.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawProbe {
    /// Name in the outputs.
    pub name: String,
    /// A point (m); the nearest cell is recorded.
    pub at: [f64; 3],
}

/// `[[region_material]]`: a material for the cubes whose centres lie in a
/// region (a box, a sphere or a closed surface mesh).
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawRegionMaterial {
    /// Box region.
    #[serde(rename = "box")]
    pub bbox: Option<RawBox>,
    /// Sphere region.
    pub sphere: Option<RawSphere>,
    /// A closed surface mesh, relative to the scenario's folder.
    pub mesh: Option<String>,
    /// Units of `mesh`.
    pub units: Option<String>,
    /// First Lame parameter (Pa).
    pub lambda: Option<f64>,
    /// Shear modulus (Pa).
    pub mu: Option<f64>,
    /// Young's modulus (Pa).
    pub young: Option<f64>,
    /// Poisson's ratio.
    pub poisson: Option<f64>,
    /// Density (kg/m^3); default: the `[material]` density.
    pub density: Option<f64>,
    /// Viscosity (Pa s); default: the `[material]` viscosity.
    pub viscosity: Option<f64>,
}

/// `[sweep]`.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawSweep {
    /// Loading velocities (m/s): one run per value, each replacing the
    /// `velocity` of every `[[displacement]]`.
    pub velocity: Vec<f64>,
}
