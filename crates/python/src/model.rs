//! `Material` and `Model`: a tissue's constants and its cubic-cell model.

use std::path::PathBuf;

use hapticell::scenario::memory;
use hapticell_core::{Cnn, CnnParams, Grid};
use hapticell_mesh::{SurfaceEmbedding, Units, VoxelizeOptions};
use numpy::ndarray::Array2;
use numpy::{IntoPyArray, PyArray2};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;

use crate::{MeshError, vec3};

/// A linear Kelvin-Voigt tissue: the Lame pair (Pa), density (kg/m^3) and
/// viscosity eta (Pa s, 0 = elastic). Give `lambda_pa` and `mu_pa`, or
/// `young_pa` and `poisson`.
///
/// >>> m = Material(young_pa=1800.0, poisson=0.45, viscosity_pa_s=100.0)
/// >>> round(m.lambda_pa, 1), round(m.mu_pa, 1)
/// (5586.2, 620.7)
#[pyclass(module = "hapticell", frozen, from_py_object)]
#[derive(Clone, Copy)]
pub struct Material {
    pub(crate) inner: hapticell_core::Material,
}

#[pymethods]
impl Material {
    #[new]
    #[pyo3(signature = (lambda_pa=None, mu_pa=None, *, young_pa=None, poisson=None, density_kg_m3=1000.0, viscosity_pa_s=0.0))]
    fn new(
        lambda_pa: Option<f64>,
        mu_pa: Option<f64>,
        young_pa: Option<f64>,
        poisson: Option<f64>,
        density_kg_m3: f64,
        viscosity_pa_s: f64,
    ) -> PyResult<Self> {
        use hapticell_core::Material as M;
        let inner = match (lambda_pa, mu_pa, young_pa, poisson) {
            (Some(l), Some(m), None, None) => M::from_lame(l, m, density_kg_m3, viscosity_pa_s),
            (None, None, Some(e), Some(nu)) => {
                M::from_young_poisson(e, nu, density_kg_m3, viscosity_pa_s)
            }
            _ => {
                return Err(PyValueError::new_err(
                    "give lambda_pa and mu_pa, or young_pa and poisson",
                ));
            }
        }
        .map_err(|e| PyValueError::new_err(format!("material: {e}")))?;
        Ok(Self { inner })
    }

    /// The paper's liver (Table 1): E = 1800 Pa, nu = 0.45, 1000 kg/m^3,
    /// eta = 100 Pa s.
    #[staticmethod]
    fn liver() -> Self {
        Self {
            inner: hapticell_core::Material::liver(),
        }
    }

    /// Lame's first parameter lambda (Pa).
    #[getter]
    fn lambda_pa(&self) -> f64 {
        self.inner.lambda_pa
    }
    /// The shear modulus mu (Pa).
    #[getter]
    fn mu_pa(&self) -> f64 {
        self.inner.mu_pa
    }
    /// Young's modulus E (Pa).
    #[getter]
    fn young_pa(&self) -> f64 {
        self.inner.young()
    }
    /// Poisson's ratio nu.
    #[getter]
    fn poisson(&self) -> f64 {
        self.inner.poisson()
    }
    /// Density (kg/m^3).
    #[getter]
    fn density_kg_m3(&self) -> f64 {
        self.inner.density_kg_m3
    }
    /// The Kelvin-Voigt viscosity eta (Pa s).
    #[getter]
    fn viscosity_pa_s(&self) -> f64 {
        self.inner.viscosity_pa_s
    }

    fn __repr__(&self) -> String {
        let m = &self.inner;
        format!(
            "Material(lambda_pa={}, mu_pa={}, density_kg_m3={}, viscosity_pa_s={})",
            m.lambda_pa, m.mu_pa, m.density_kg_m3, m.viscosity_pa_s
        )
    }
}

/// A cubic-cell model of an organ: the active cubes of a regular grid of
/// spacing `spacing_m`, its nodes (the network's cells) and, for a meshed
/// organ, the surface embedded in the cubes. Built by `Model.from_mesh`,
/// `Model.box` or `Model.phantom`; the tissue's material is given to the
/// scene that uses it.
#[pyclass(module = "hapticell", frozen)]
pub struct Model {
    pub(crate) cnn: Cnn<f64>,
    pub(crate) surface: Option<SurfaceEmbedding>,
    /// A cell's place in `cnn.cells()` (the arrays' row), by its padded
    /// lattice index (`NodeId`).
    row_of: Vec<u32>,
}

impl Model {
    /// The bounding box of the nodes at rest (m).
    pub(crate) fn bounds(&self) -> ([f64; 3], [f64; 3]) {
        let mut lo = [f64::INFINITY; 3];
        let mut hi = [f64::NEG_INFINITY; 3];
        for n in self.cnn.cells() {
            let p = self.cnn.position(n);
            for a in 0..3 {
                lo[a] = lo[a].min(p[a]);
                hi[a] = hi[a].max(p[a]);
            }
        }
        (lo, hi)
    }

    fn from_grid(grid: Grid, surface: Option<SurfaceEmbedding>) -> PyResult<Self> {
        let cnn = Cnn::new(grid, CnnParams::default())
            .map_err(|e| MeshError::new_err(format!("cannot build the model: {e}")))?;
        let len = cnn.cells().map(|n| n.index() + 1).max().unwrap_or(0);
        let mut row_of = vec![u32::MAX; len];
        for (row, n) in cnn.cells().enumerate() {
            row_of[n.index()] = row as u32;
        }
        Ok(Self {
            cnn,
            surface,
            row_of,
        })
    }

    /// The row (in `node_positions_m`) of the cell at grid node `ijk`.
    fn row(&self, [i, j, k]: [usize; 3]) -> i64 {
        let n = self
            .cnn
            .node(i, j, k)
            .expect("a corner of an active cube is a cell");
        i64::from(self.row_of[n.index()])
    }
}

fn check_memory(extent_m: [f64; 3], spacing_m: f64) -> PyResult<()> {
    let nodes = memory::lattice_nodes_for_extent(extent_m, spacing_m);
    memory::check_fits_machine(nodes, spacing_m).map_err(MeshError::new_err)
}

fn check_spacing(spacing_m: f64) -> PyResult<()> {
    if spacing_m.is_finite() && spacing_m > 0.0 {
        Ok(())
    } else {
        Err(PyValueError::new_err(format!(
            "spacing_m = {spacing_m}: must be a positive number of metres"
        )))
    }
}

#[pymethods]
impl Model {
    /// Voxelizes an organ mesh (Gmsh .msh, VTK .vtk, .obj, .stl) into cubes
    /// of `spacing_m` (m); `units` ("m", "cm", "mm") says what the file's
    /// coordinates are and `scale` multiplies them after that. The mesh's
    /// surface is embedded in the cubes (`surface`). Releases the GIL.
    #[staticmethod]
    #[pyo3(signature = (path, spacing_m, units="m", scale=1.0))]
    fn from_mesh(
        py: Python<'_>,
        path: PathBuf,
        spacing_m: f64,
        units: &str,
        scale: f64,
    ) -> PyResult<Self> {
        check_spacing(spacing_m)?;
        let units = Units::parse(units).ok_or_else(|| {
            PyValueError::new_err(format!("units = {units:?}: use \"m\", \"cm\" or \"mm\""))
        })?;
        if !(scale.is_finite() && scale > 0.0) {
            return Err(PyValueError::new_err(format!(
                "scale = {scale}: must be a positive factor"
            )));
        }
        let cannot = |e: hapticell_mesh::MeshError| {
            MeshError::new_err(hapticell::one_line(&format!(
                "cannot mesh {}: {e}",
                path.display()
            )))
        };
        let mut mesh = py
            .detach(|| hapticell_mesh::read_path(&path, units))
            .map_err(cannot)?;
        if scale != 1.0 {
            mesh.scale(scale);
        }
        if let Some(b) = mesh.bbox() {
            check_memory(b.extent(), spacing_m)?;
        }
        let voxels = py.detach(|| {
            let mut v =
                hapticell_mesh::voxelize_mesh(&mesh, spacing_m, &VoxelizeOptions::default())?;
            v.embed_surface(&mesh.surface())?;
            Ok(v)
        });
        let voxels = voxels.map_err(cannot)?;
        let grid = voxels
            .to_grid(vec![hapticell_core::Material::liver()])
            .map_err(|e| MeshError::new_err(e.to_string()))?;
        Self::from_grid(grid, voxels.embedding)
    }

    /// A box from `min_m` to `max_m` (m) filled with cubes of `spacing_m`;
    /// each extent must be a whole number of spacings.
    #[staticmethod]
    #[pyo3(name = "box")]
    fn box_(min_m: &Bound<'_, PyAny>, max_m: &Bound<'_, PyAny>, spacing_m: f64) -> PyResult<Self> {
        check_spacing(spacing_m)?;
        let lo = vec3(min_m, "min_m")?;
        let hi = vec3(max_m, "max_m")?;
        let mut cubes = [0usize; 3];
        for a in 0..3 {
            let n = (hi[a] - lo[a]) / spacing_m;
            if !(n >= 0.5 && (n - n.round()).abs() <= 1e-6 * n.max(1.0)) {
                return Err(PyValueError::new_err(format!(
                    "the box's extent along {} ({} m) is not a positive whole number of spacings ({spacing_m} m)",
                    ["x", "y", "z"][a],
                    hi[a] - lo[a]
                )));
            }
            cubes[a] = n.round() as usize;
        }
        check_memory(std::array::from_fn(|a| hi[a] - lo[a]), spacing_m)?;
        let grid = Grid::new_box(lo, spacing_m, cubes, hapticell_core::Material::liver())
            .map_err(|e| MeshError::new_err(e.to_string()))?;
        Self::from_grid(grid, None)
    }

    /// The built-in liver phantom of `hapticell demo` (22 x 16 x 9 cm,
    /// centred on the origin) at `spacing_m` (m), its surface embedded.
    #[staticmethod]
    #[pyo3(signature = (spacing_m=0.006))]
    fn phantom(py: Python<'_>, spacing_m: f64) -> PyResult<Self> {
        check_spacing(spacing_m)?;
        check_memory(hapticell_mesh::phantom::LIVER_SIZE_M, spacing_m)?;
        let voxels = py
            .detach(|| hapticell_mesh::phantom::try_liver(spacing_m))
            .map_err(|e| MeshError::new_err(format!("cannot mesh the liver phantom: {e}")))?;
        let grid = voxels
            .to_grid(vec![hapticell_core::Material::liver()])
            .map_err(|e| MeshError::new_err(e.to_string()))?;
        Self::from_grid(grid, voxels.embedding)
    }

    /// The cube edge h (m).
    #[getter]
    fn spacing_m(&self) -> f64 {
        self.cnn.grid().spacing_m()
    }

    /// Number of nodes (the network's cells: corners of active cubes).
    #[getter]
    fn node_count(&self) -> usize {
        self.cnn.cell_count()
    }

    /// Number of active cubes.
    #[getter]
    fn cell_count(&self) -> usize {
        self.cnn.grid().active_cube_count()
    }

    /// The model's volume (m^3): active cubes times h^3.
    #[getter]
    fn volume_m3(&self) -> f64 {
        self.cnn.grid().active_volume_m3()
    }

    /// The nodes' rest positions, `(node_count, 3)` (m), in the order of
    /// `HapticScene.displacements()`.
    #[getter]
    fn node_positions_m<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        node_positions(&self.cnn).into_pyarray(py)
    }

    /// The active cubes, `(cell_count, 8)` node indices (into
    /// `node_positions_m`), corners in the order (i, j, k) + (0,0,0),
    /// (1,0,0), (0,1,0), (1,1,0), (0,0,1), (1,0,1), (0,1,1), (1,1,1).
    #[getter]
    fn cells<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<i64>> {
        let grid = self.cnn.grid();
        let mut v = Vec::with_capacity(grid.active_cube_count() * 8);
        for (c, &on) in grid.active().iter().enumerate() {
            if !on {
                continue;
            }
            let [i, j, k] = grid.cube_ijk(c);
            for corner in 0..8 {
                v.push(self.row([i + (corner & 1), j + ((corner >> 1) & 1), k + (corner >> 2)]));
            }
        }
        Array2::from_shape_vec((v.len() / 8, 8), v)
            .expect("8 per cube")
            .into_pyarray(py)
    }

    /// The surface at rest: `(vertices_m (V, 3), triangles (T, 3))`. A
    /// meshed organ's surface (embedded in the cubes), or for a box the
    /// boundary faces of the cubes, two triangles each, over the nodes.
    #[getter]
    fn surface<'py>(
        &self,
        py: Python<'py>,
    ) -> (Bound<'py, PyArray2<f64>>, Bound<'py, PyArray2<i64>>) {
        let (v, t) = match &self.surface {
            Some(s) => (
                s.rest_positions().to_vec(),
                s.triangles()
                    .iter()
                    .map(|t| t.map(i64::from))
                    .collect::<Vec<_>>(),
            ),
            None => {
                let pos = node_positions(&self.cnn);
                let mut tri = Vec::new();
                for f in self.cnn.grid().boundary_faces() {
                    let q = f.map(|ijk| self.row(ijk));
                    tri.push([q[0], q[1], q[2]]);
                    tri.push([q[0], q[2], q[3]]);
                }
                let verts = pos.rows().into_iter().map(|r| [r[0], r[1], r[2]]).collect();
                (verts, tri)
            }
        };
        (rows(v).into_pyarray(py), rows(t).into_pyarray(py))
    }

    /// The bounding box of the nodes at rest, `(min_m, max_m)`.
    #[getter]
    fn bounds_m(&self) -> ([f64; 3], [f64; 3]) {
        self.bounds()
    }
    fn __repr__(&self) -> String {
        format!(
            "Model({} nodes, {} cubes, spacing_m={}, surface={})",
            self.cnn.cell_count(),
            self.cnn.grid().active_cube_count(),
            self.cnn.grid().spacing_m(),
            if self.surface.is_some() {
                "embedded"
            } else {
                "cubes"
            }
        )
    }
}

/// `(n, 3)` of rows.
pub(crate) fn rows<T: Copy>(v: Vec<[T; 3]>) -> Array2<T> {
    let n = v.len();
    Array2::from_shape_vec((n, 3), v.into_iter().flatten().collect()).expect("3 per row")
}

fn node_positions(cnn: &Cnn<f64>) -> Array2<f64> {
    rows(cnn.cells().map(|n| cnn.position(n)).collect())
}
