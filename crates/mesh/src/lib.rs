//! # hapticell-mesh
//!
//! The offline side of hapticell (paper section 5.2-5.3): organ meshes in,
//! the cubic-cell model that the CNN engine needs out, with the graphical
//! surface embedded so it follows the deformation.
//!
//! - [`read`]: Gmsh `.msh` (v1, 2.x, 4.1; ASCII and binary), legacy VTK
//!   (tets, triangles; ASCII and binary), OBJ, STL. Bad input gives a
//!   [`MeshError`], never a panic or an allocation from an unchecked count.
//! - [`voxel`]: the voxelizer, tet path and closed-surface path.
//! - [`embed`]: a surface tied to the cubes with trilinear weights.
//! - [`model_file`]: the saved model (versioned, checksummed).
//! - [`vtu`]: the cube model for ParaView.
//! - [`phantom`]: a built-in liver, no file needed.
//!
//! ```
//! use hapticell_mesh::{Mesh, TetMesh, VoxelizeOptions, voxelize_mesh};
//! use hapticell_core::Material;
//! // One tet, 1 m legs, at h = 0.05 m: about 1/6 m^3 of cubes.
//! let tet = TetMesh {
//!     positions: vec![[0.0; 3], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]],
//!     tets: vec![[0, 1, 2, 3]],
//! };
//! let model = voxelize_mesh(&Mesh::Tet(tet), 0.05, &VoxelizeOptions::default()).unwrap();
//! assert!((model.model_volume_m3() - 1.0 / 6.0).abs() < 0.02);
//! let grid = model.to_grid(vec![Material::liver()]).unwrap();
//! assert_eq!(grid.active_cube_count(), model.active_count());
//! ```

#![warn(missing_docs)]
// Small fixed-size geometry loops (`for a in 0..3`) read best indexed.
#![allow(clippy::needless_range_loop)]

pub mod embed;
mod error;
pub mod geom;
pub mod model_file;
pub mod phantom;
pub mod read;
pub mod surface;
mod units;
pub mod voxel;
pub mod vtu;
pub mod write;

use std::path::Path;

pub use embed::SurfaceEmbedding;
pub use error::MeshError;
pub use geom::{Aabb, Mesh, TetMesh, TriMesh, mesh_volume};
pub use model_file::{load_model, save_model};
pub use read::read_path;
pub use surface::ClosedSurface;
pub use units::Units;
pub use voxel::{
    BoundaryRule, IslandReport, MaterialRegion, TetRule, VoxelModel, VoxelizeOptions,
    voxelize_mesh, voxelize_mesh_with_progress,
};
pub use vtu::write_vtu;

/// Reads a mesh file of any supported format (coordinates in `units`),
/// voxelizes it at `spacing_m` (m) and embeds its surface (the triangles of a
/// surface mesh, the boundary of a tet mesh). The model records the input
/// volume (m^3) in [`VoxelModel::input_volume_m3`].
pub fn voxelize_path(
    path: &Path,
    spacing_m: f64,
    units: Units,
    opts: &VoxelizeOptions,
) -> Result<VoxelModel, MeshError> {
    voxelize_path_with_progress(path, spacing_m, units, opts, &mut |_| {})
}

/// [`voxelize_path`] with progress reports (fraction 0 to 1).
pub fn voxelize_path_with_progress(
    path: &Path,
    spacing_m: f64,
    units: Units,
    opts: &VoxelizeOptions,
    progress: &mut dyn FnMut(f64),
) -> Result<VoxelModel, MeshError> {
    let mesh = read_path(path, units)?;
    let mut model =
        voxelize_mesh_with_progress(&mesh, spacing_m, opts, progress).map_err(|e| match e {
            e @ (MeshError::Spacing(_) | MeshError::Grid(_) | MeshError::NoActiveCube { .. }) => e,
            e => e.in_file(path),
        })?;
    model
        .embed_surface(&mesh.surface())
        .map_err(|e| e.in_file(path))?;
    Ok(model)
}
