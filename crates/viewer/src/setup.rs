//! What the viewer opens: a physical model (a [`Cnn`] with its
//! constraints), the surface drawn for it, and the tool. [`Setup::demo`]
//! is the built-in liver-like default.

use glam::Vec3;
use hapticell_core::haptics::{HapticScene, SceneError};
use hapticell_core::{Cnn, NodeId};
use hapticell_rt::session::{Loops, SceneSpec};

use crate::model::VisualModel;

/// Cube edge of the viewer's built-in liver (m), as `hapticell demo`'s: a
/// smooth surface and dent, about 24,000 nodes for the two loops' physics
/// thread (single-rate, only a coarse liver such as
/// `Setup::demo_with(0.015)` keeps 1 kHz).
pub const DEMO_SPACING_M: f64 = 0.004;

/// A model ready to be opened by the viewer.
#[derive(Debug, Clone)]
pub struct Setup {
    /// A name for the title bar.
    pub label: String,
    /// The physical model with its fixed cells.
    pub cnn: Cnn<f64>,
    /// The surface drawn (rest positions in m, triangles); `None` draws the
    /// boundary faces of the active cubes.
    pub surface: Option<(Vec<Vec3>, Vec<u32>)>,
    /// The mesher's surface embedding (takes precedence over `surface`).
    pub embedding: Option<hapticell_mesh::SurfaceEmbedding>,
    /// Tool sphere radius (m).
    pub tool_radius_m: f64,
    /// The haptic device the force pipeline is limited to (its force and
    /// stiffness caps).
    pub device: hapticell_core::haptics::DeviceSpec,
    /// Where the tool starts, clear of the tissue (m).
    pub tool_start_m: [f64; 3],
    /// Where a scripted press (`--press`) takes the tool (m).
    pub press_to_m: [f64; 3],
    /// The node whose displacement the probe plot shows.
    pub probe: NodeId,
}

/// Why a setup could not be made.
#[derive(Debug, thiserror::Error)]
pub enum SetupError {
    /// The model has no cell.
    #[error("the model has no cell to draw")]
    Empty,
    /// A surface vertex lies more than two cubes from the model.
    #[error("the surface does not fit the model: a vertex lies outside every cube near it")]
    SurfaceOutside,
    /// The grid or network could not be built.
    #[error("{0}")]
    Build(String),
}

impl Setup {
    /// The built-in demo at the command line's default spacing (2 cm).
    pub fn demo() -> Result<Self, SetupError> {
        Self::demo_with(DEMO_SPACING_M)
    }

    /// The built-in demo, as `hapticell demo` sets it up: the phantom liver
    /// (`hapticell_mesh::phantom`, 22 x 16 x 9 cm, Table 1 material) at
    /// cube edge `spacing_m`, resting on a table (its lowest layer of cells
    /// fixed), and a 1 cm tool above the top of the right lobe's dome.
    /// The scripted press goes 12 mm past first contact.
    pub fn demo_with(spacing_m: f64) -> Result<Self, SetupError> {
        let h = spacing_m;
        if !(h.is_finite() && (0.002..=0.04).contains(&h)) {
            return Err(SetupError::Build(format!(
                "spacing {h} m: use 0.002 to 0.04 m"
            )));
        }
        // On a table (its lowest layer of cells fixed); the tool above the
        // top of the right lobe's dome.
        let hapticell_mesh::phantom::OnTable {
            cnn,
            embedding,
            dome,
            dome_m,
            ..
        } = hapticell_mesh::phantom::on_table::<f64>(h)
            .map_err(|e| SetupError::Build(format!("liver phantom at spacing {h} m: {e}")))?;
        let [cx, cy, z_top] = dome_m;
        let probe = dome;
        let r = 0.01;
        let z_contact = z_top + r + 0.5 * h;
        Ok(Self {
            label: format!(
                "demo liver phantom, h = {:.1} cm, {} nodes",
                h * 100.0,
                cnn.cell_count()
            ),
            cnn,
            surface: None,
            embedding,
            tool_radius_m: r,
            device: hapticell_core::haptics::SceneConfig::new(r).device,
            tool_start_m: [cx, cy, z_contact + 0.01],
            press_to_m: [cx, cy, z_contact - 0.012],
            probe,
        })
    }

    /// The radius the tool is drawn with (m): its contact radius, the tool's
    /// plus a node sphere's (half a spacing), so the drawn tool touches the
    /// drawn surface exactly when the tissue feels it.
    pub fn drawn_tool_radius_m(&self) -> f64 {
        hapticell_core::haptics::SceneConfig::new(self.tool_radius_m)
            .contact_radius_m(self.cnn.grid().spacing_m())
    }

    /// The haptic scene the viewer's single-rate haptic thread runs for
    /// this setup (f64): the network as it is (its forces and constraints;
    /// a scenario's loads are cleared by its loader), the tool radius and
    /// device, and the tick's relaxation budget [`crate::SOLVE_ITERATIONS`].
    pub fn haptic_scene(&self) -> Result<HapticScene<f64>, SceneError> {
        let loops = Loops::SingleRate { threads: 1 };
        let spec = self.scene_spec(loops.iterations(crate::SOLVE_ITERATIONS));
        HapticScene::new(self.cnn.clone(), spec.scene_config(&loops))
    }

    /// The session's scene besides the network: the tool, the device and
    /// `iterations` per step.
    pub fn scene_spec(&self, iterations: usize) -> SceneSpec {
        SceneSpec::new(self.tool_radius_m, self.device, iterations)
    }

    /// The graphical model: the surface embedded in the cubes, or the
    /// boundary faces of the active cubes.
    pub fn visual(&self) -> Result<VisualModel, SetupError> {
        if let Some(e) = &self.embedding {
            return VisualModel::from_embedding(&self.cnn, e).ok_or(SetupError::SurfaceOutside);
        }
        let (pos, tri) = match &self.surface {
            Some((p, t)) => (p.clone(), t.clone()),
            None => cube_boundary(&self.cnn),
        };
        if pos.is_empty() {
            return Err(SetupError::Empty);
        }
        VisualModel::embed(&self.cnn, pos, tri).ok_or(SetupError::SurfaceOutside)
    }
}

/// The boundary faces of the active cubes of `cnn`'s grid, two triangles
/// each, with vertices shared at grid nodes (outward winding).
pub fn cube_boundary(cnn: &Cnn<f64>) -> (Vec<Vec3>, Vec<u32>) {
    let grid = cnn.grid();
    let mut index = std::collections::HashMap::new();
    let mut pos = Vec::new();
    let mut tri = Vec::new();
    for face in grid.boundary_faces() {
        let v = face.map(|[i, j, k]| {
            *index.entry((i, j, k)).or_insert_with(|| {
                let p = grid.node_position(i, j, k);
                pos.push(Vec3::new(p[0] as f32, p[1] as f32, p[2] as f32));
                pos.len() as u32 - 1
            })
        });
        tri.extend([v[0], v[1], v[2], v[0], v[2], v[3]]);
    }
    (pos, tri)
}

#[cfg(test)]
mod tests {
    use super::*;
    use hapticell_core::{CnnParams, Grid, Material};

    #[test]
    fn demo_builds_with_fixed_bottom_and_tool_above() {
        let s = Setup::demo().unwrap();
        let v = s.visual().unwrap();
        assert!(v.nodes.iter().any(|n| n.fixed));
        assert!(v.nodes.iter().any(|n| !n.fixed));
        assert!(s.tool_start_m[2] - s.tool_radius_m > v.bounds_m.1[2] as f64);
        assert!(s.press_to_m[2] - s.tool_radius_m < v.bounds_m.1[2] as f64);
    }

    #[test]
    fn a_box_without_surface_draws_its_six_faces() {
        let grid = Grid::new_box([0.0; 3], 0.1, [2, 2, 1], Material::liver()).unwrap();
        let cnn = Cnn::new(grid, CnnParams::default()).unwrap();
        let (p, t) = cube_boundary(&cnn);
        assert_eq!(p.len(), 18);
        // 2x2 top + 2x2 bottom + 4 sides of 2 faces = 16 faces.
        assert_eq!(t.len(), 16 * 6);
    }
}
