//! Mesh file readers. Each works on the whole file in memory, checks every
//! count against the bytes that are left before it allocates, and returns a
//! [`MeshError`] (never panics) on bad input.
//!
//! | format | versions | encodings | elements kept |
//! |---|---|---|---|
//! | Gmsh `.msh` | legacy v1, 2.x, 4.1 | ASCII, binary | tets (4, 10, ... nodes: corners), triangles |
//! | VTK legacy `.vtk` | 2.0 to 5.1 | ASCII, binary | `UNSTRUCTURED_GRID` tets / triangles, `POLYDATA` polygons, strips |
//! | Wavefront `.obj` | - | text, any line ending | faces (polygons fan-triangulated) |
//! | STL `.stl` | - | ASCII, binary | facets |

mod cursor;
mod msh;
mod obj;
mod stl;
mod vtk;

use std::path::Path;

pub use msh::read_msh;
pub use obj::read_obj;
pub use stl::read_stl;
pub use vtk::read_vtk;

use crate::{Mesh, MeshError, Units};

/// A mesh file format.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Format {
    /// Gmsh `.msh`.
    Gmsh,
    /// Legacy VTK `.vtk`.
    Vtk,
    /// Wavefront `.obj`.
    Obj,
    /// STL `.stl`.
    Stl,
}

impl Format {
    /// The format a path's extension names (case-insensitive).
    pub fn from_path(path: &Path) -> Result<Format, MeshError> {
        let ext = path
            .extension()
            .and_then(|e| e.to_str())
            .unwrap_or("")
            .to_ascii_lowercase();
        match ext.as_str() {
            "msh" => Ok(Format::Gmsh),
            "vtk" => Ok(Format::Vtk),
            "obj" => Ok(Format::Obj),
            "stl" => Ok(Format::Stl),
            _ => Err(MeshError::UnknownFormat { extension: ext }),
        }
    }
}

/// Reads a mesh held in memory in the given format (file units).
pub fn read_bytes(data: &[u8], format: Format) -> Result<Mesh, MeshError> {
    match format {
        Format::Gmsh => read_msh(data),
        Format::Vtk => read_vtk(data),
        Format::Obj => read_obj(data),
        Format::Stl => read_stl(data),
    }
}

/// Largest input mesh or model file read (bytes): 4 GiB.
pub const MAX_MESH_FILE_BYTES: u64 = 4 << 30;

/// Reads a whole input file, which must be a regular file (not a device,
/// a pipe or a folder, whose reads may never end) of at most `max_bytes`;
/// the error says which rule failed.
pub fn read_input_file(path: &Path, max_bytes: u64) -> std::io::Result<Vec<u8>> {
    use std::io::{Error, ErrorKind, Read};
    let meta = std::fs::metadata(path)?;
    if !meta.is_file() {
        return Err(Error::new(
            ErrorKind::InvalidInput,
            "not a regular file (a device, pipe or folder is not read)",
        ));
    }
    if meta.len() > max_bytes {
        return Err(Error::new(
            ErrorKind::InvalidInput,
            format!(
                "{} bytes, more than the {} read at most",
                meta.len(),
                max_bytes
            ),
        ));
    }
    // The file may still grow while it is read: read one byte past the
    // limit to notice.
    let mut data = Vec::with_capacity(meta.len() as usize);
    std::fs::File::open(path)?
        .take(max_bytes + 1)
        .read_to_end(&mut data)?;
    if data.len() as u64 > max_bytes {
        return Err(Error::new(
            ErrorKind::InvalidInput,
            format!("grew past the {max_bytes} bytes read at most while being read"),
        ));
    }
    Ok(data)
}

/// Reads a mesh file (format from the extension) and scales it to metres.
/// Errors name the file.
pub fn read_path(path: &Path, units: Units) -> Result<Mesh, MeshError> {
    let format = Format::from_path(path).map_err(|e| e.in_file(path))?;
    let data = read_input_file(path, MAX_MESH_FILE_BYTES).map_err(|err| MeshError::Io {
        path: path.to_path_buf(),
        err,
    })?;
    let mut mesh = read_bytes(&data, format).map_err(|e| e.in_file(path))?;
    mesh.scale(units.scale_to_m());
    Ok(mesh)
}
