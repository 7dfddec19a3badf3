//! The one error type of the mesher.

use std::path::PathBuf;

use hapticell_core::GridError;
use thiserror::Error;

/// Why a mesh could not be read, voxelized, embedded, saved or loaded.
///
/// Every message is one line and says what was wrong and where (file, line or
/// byte offset, element number), so that the command line can print it as is.
#[derive(Debug, Error)]
pub enum MeshError {
    /// The operating system refused a read or write.
    #[error("{path}: {err}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The reason.
        err: std::io::Error,
    },
    /// An error inside a named file (wraps the reader's error).
    #[error("{path}: {inner}")]
    InFile {
        /// The file.
        path: PathBuf,
        /// What went wrong in it.
        inner: Box<MeshError>,
    },
    /// The file's extension names no supported format.
    #[error("unknown mesh format `{extension}` (supported: .msh, .vtk, .obj, .stl)")]
    UnknownFormat {
        /// The extension that was found (may be empty).
        extension: String,
    },
    /// The file does not follow its format.
    #[error("{format} {at}: {message}")]
    Format {
        /// The format being read (`"gmsh"`, `"vtk"`, `"obj"`, `"stl"`).
        format: &'static str,
        /// Where: `line N` or `byte N`.
        at: String,
        /// What was wrong.
        message: String,
    },
    /// A coordinate is NaN or infinite.
    #[error("vertex {index} has a coordinate that is not a finite number")]
    NonFinite {
        /// 0-based vertex index.
        index: usize,
    },
    /// An element refers to a vertex that does not exist.
    #[error("{element} {index} refers to vertex {vertex}, but there are only {count} vertices")]
    IndexOutOfRange {
        /// The element kind (`"triangle"`, `"tetrahedron"`).
        element: &'static str,
        /// 0-based element index.
        index: usize,
        /// The vertex index it used (0-based; negative as written).
        vertex: i64,
        /// Number of vertices.
        count: usize,
    },
    /// The file holds no usable element.
    #[error("no {0} found: the mesher needs tetrahedra or a closed triangle surface")]
    NoElements(&'static str),
    /// A surface mesh has holes.
    #[error(
        "surface is not closed: {boundary_edges} edges belong to an odd number of triangles (e.g. the edge between vertices {a} and {b}); the mesher needs a closed surface or a tetrahedral mesh"
    )]
    OpenSurface {
        /// Number of boundary (odd-count) edges.
        boundary_edges: usize,
        /// One of them, 0-based vertex indices.
        a: u32,
        /// Its other end.
        b: u32,
    },
    /// Spacing is not a positive finite number.
    #[error("spacing {0} m must be a positive finite number")]
    Spacing(f64),
    /// The grid would be too large or is otherwise invalid.
    #[error(transparent)]
    Grid(#[from] GridError),
    /// Nothing of the mesh is left at this spacing.
    #[error(
        "no cube is kept at spacing {spacing_m} m: the spacing is too coarse for a mesh of extent {extent_m:?} m"
    )]
    NoActiveCube {
        /// The spacing (m).
        spacing_m: f64,
        /// The mesh's bounding-box extent (m).
        extent_m: [f64; 3],
    },
    /// A surface vertex is too far from the model to be embedded.
    #[error(
        "surface vertex {index} is farther than {limit_m:.4} m from every active cube: is the surface in the same units and place as the model?"
    )]
    EmbedTooFar {
        /// 0-based vertex index.
        index: usize,
        /// The limit (m).
        limit_m: f64,
    },
    /// A saved model file is not one, or is damaged.
    #[error("model file: {0}")]
    ModelFile(String),
    /// A saved model file of another version.
    #[error(
        "model file has format version {found}, this build reads version {supported}; re-run `hapticell mesh` to regenerate it"
    )]
    ModelVersion {
        /// Version in the file.
        found: u32,
        /// Version this build reads and writes.
        supported: u32,
    },
    /// A saved model file whose contents do not match its checksum.
    #[error(
        "model file is damaged: checksum {computed:08x} does not match the stored {stored:08x}"
    )]
    ModelChecksum {
        /// Stored CRC-32.
        stored: u32,
        /// CRC-32 of the contents read.
        computed: u32,
    },
    /// An argument is out of range (named in the message).
    #[error("{0}")]
    Invalid(String),
}

impl MeshError {
    /// Wraps an error with the file it came from.
    pub fn in_file(self, path: impl Into<PathBuf>) -> Self {
        MeshError::InFile {
            path: path.into(),
            inner: Box::new(self),
        }
    }
}
