//! VTK XML files for ParaView: an `UnstructuredGrid` (`.vtu`, ASCII) of
//! the active cubes as hexahedra, and a `.pvd` collection for time series.
//!
//! Point data: `displacement` (m, 3 components) and `fixed` (the bit mask
//! of held components, x = 1, y = 2, z = 4). Cell data (per cube, at its
//! centre, from the trilinear interpolation of the nodal displacements,
//! the strain of the `hex` element): `strain` (9 components, row-major,
//! dimensionless), `stress` (Pa, the elastic part `lambda tr(eps) I + 2 mu
//! eps` of the cube's material), `von_mises_stress` (Pa) and `material` (the
//! cube's material index: 0 is `[material]`, 1.. the `[[region_material]]`
//! entries in order).

use std::collections::HashMap;
use std::fmt::Write;

use hapticell_core::{Cnn, NodeId};

use super::num;

/// The topology of a model for VTK: its points and hexahedra.
#[derive(Debug, Clone)]
pub struct VtkMesh {
    nodes: Vec<NodeId>,
    points: Vec<[f64; 3]>,
    /// Point indices of each hexahedron, in VTK order.
    hexes: Vec<[u32; 8]>,
    /// Nodes of each hexahedron by local corner `ax + 2 ay + 4 az`.
    corners: Vec<[NodeId; 8]>,
    material: Vec<u16>,
    spacing_m: f64,
}

/// VTK_HEXAHEDRON.
const HEX: u8 = 12;

impl VtkMesh {
    /// The cells of `cnn` as points, its active cubes as hexahedra.
    pub fn new(cnn: &Cnn<f64>) -> Self {
        let nodes: Vec<NodeId> = cnn.cells().collect();
        let index: HashMap<NodeId, u32> = nodes
            .iter()
            .enumerate()
            .map(|(i, &n)| (n, i as u32))
            .collect();
        let points = nodes.iter().map(|&n| cnn.position(n)).collect();
        let g = cnn.grid();
        let mut hexes = Vec::new();
        let mut corners = Vec::new();
        let mut material = Vec::new();
        for (c, &active) in g.active().iter().enumerate() {
            if !active {
                continue;
            }
            let [i, j, k] = g.cube_ijk(c);
            let local: [NodeId; 8] = std::array::from_fn(|a| {
                let (dx, dy, dz) = (a & 1, (a >> 1) & 1, a >> 2);
                cnn.node(i + dx, j + dy, k + dz)
                    .expect("every corner of an active cube is a cell")
            });
            // VTK order: (0,0,0) (1,0,0) (1,1,0) (0,1,0), then the same at z = 1.
            let order = [0usize, 1, 3, 2, 4, 5, 7, 6];
            hexes.push(order.map(|a| index[&local[a]]));
            corners.push(local);
            material.push(g.material_ids()[c]);
        }
        Self {
            nodes,
            points,
            hexes,
            corners,
            material,
            spacing_m: g.spacing_m(),
        }
    }

    /// The displacement gradient `du_i/dx_j` (row-major) at the centre of
    /// hexahedron `h`.
    pub fn gradient(&self, cnn: &Cnn<f64>, h: usize) -> [f64; 9] {
        let u: [[f64; 3]; 8] = self.corners[h].map(|n| cnn.displacement(n));
        let mut g = [0.0; 9];
        let s = 1.0 / (4.0 * self.spacing_m);
        for (a, ua) in u.iter().enumerate() {
            let bits = [a & 1, (a >> 1) & 1, a >> 2];
            for j in 0..3 {
                let sign = if bits[j] == 1 { 1.0 } else { -1.0 };
                for i in 0..3 {
                    g[3 * i + j] += sign * s * ua[i];
                }
            }
        }
        g
    }

    /// The `.vtu` text of the current state of `cnn`; `tensors` adds the
    /// `strain` and `stress` cell data (frames of a time series leave them
    /// out to stay small).
    pub fn render(&self, cnn: &Cnn<f64>, time_s: Option<f64>, tensors: bool) -> String {
        let mut s = String::with_capacity(200 * self.points.len() + 400 * self.hexes.len());
        let np = self.points.len();
        let nc = self.hexes.len();
        s.push_str("<?xml version=\"1.0\"?>\n");
        s.push_str(
            "<VTKFile type=\"UnstructuredGrid\" version=\"0.1\" byte_order=\"LittleEndian\">\n<UnstructuredGrid>\n",
        );
        if let Some(t) = time_s {
            let _ = writeln!(
                s,
                "<FieldData><DataArray type=\"Float64\" Name=\"TimeValue\" NumberOfTuples=\"1\" format=\"ascii\">{}</DataArray></FieldData>",
                num(t)
            );
        }
        let _ = writeln!(s, "<Piece NumberOfPoints=\"{np}\" NumberOfCells=\"{nc}\">");
        s.push_str(
            "<Points>\n<DataArray type=\"Float64\" NumberOfComponents=\"3\" format=\"ascii\">\n",
        );
        for p in &self.points {
            let _ = writeln!(s, "{} {} {}", num(p[0]), num(p[1]), num(p[2]));
        }
        s.push_str("</DataArray>\n</Points>\n<Cells>\n");
        s.push_str("<DataArray type=\"Int32\" Name=\"connectivity\" format=\"ascii\">\n");
        for h in &self.hexes {
            let _ = writeln!(
                s,
                "{} {} {} {} {} {} {} {}",
                h[0], h[1], h[2], h[3], h[4], h[5], h[6], h[7]
            );
        }
        s.push_str("</DataArray>\n<DataArray type=\"Int32\" Name=\"offsets\" format=\"ascii\">\n");
        for i in 0..nc {
            let _ = write!(s, "{} ", 8 * (i + 1));
        }
        s.push_str("\n</DataArray>\n<DataArray type=\"UInt8\" Name=\"types\" format=\"ascii\">\n");
        for _ in 0..nc {
            let _ = write!(s, "{HEX} ");
        }
        s.push_str("\n</DataArray>\n</Cells>\n");

        s.push_str("<PointData Vectors=\"displacement\">\n");
        s.push_str(
            "<DataArray type=\"Float64\" Name=\"displacement\" NumberOfComponents=\"3\" format=\"ascii\">\n",
        );
        for &n in &self.nodes {
            let u = cnn.displacement(n);
            let _ = writeln!(s, "{} {} {}", num(u[0]), num(u[1]), num(u[2]));
        }
        s.push_str("</DataArray>\n<DataArray type=\"Int32\" Name=\"fixed\" format=\"ascii\">\n");
        for &n in &self.nodes {
            let _ = write!(s, "{} ", cnn.fixed(n).0);
        }
        s.push_str("\n</DataArray>\n</PointData>\n");

        s.push_str(if tensors {
            "<CellData Tensors=\"stress\" Scalars=\"von_mises_stress\">\n"
        } else {
            "<CellData Scalars=\"von_mises_stress\">\n"
        });
        let mats = cnn.grid().materials();
        let mut strain = String::new();
        let mut stress = String::new();
        let mut vm = String::new();
        for h in 0..nc {
            let g = self.gradient(cnn, h);
            let e: [f64; 9] = std::array::from_fn(|q| {
                let (i, j) = (q / 3, q % 3);
                0.5 * (g[3 * i + j] + g[3 * j + i])
            });
            let m = &mats[self.material[h] as usize];
            let tr = e[0] + e[4] + e[8];
            let sig: [f64; 9] = std::array::from_fn(|q| {
                2.0 * m.mu_pa * e[q] + if q % 4 == 0 { m.lambda_pa * tr } else { 0.0 }
            });
            let von_mises = (0.5
                * ((sig[0] - sig[4]).powi(2)
                    + (sig[4] - sig[8]).powi(2)
                    + (sig[8] - sig[0]).powi(2))
                + 3.0 * (sig[1].powi(2) + sig[2].powi(2) + sig[5].powi(2)))
            .sqrt();
            let line = |v: &[f64; 9]| v.iter().map(|&x| num(x)).collect::<Vec<_>>().join(" ");
            let _ = writeln!(strain, "{}", line(&e));
            let _ = writeln!(stress, "{}", line(&sig));
            let _ = write!(vm, "{} ", num(von_mises));
        }
        if tensors {
            let _ = write!(
                s,
                "<DataArray type=\"Float64\" Name=\"strain\" NumberOfComponents=\"9\" format=\"ascii\">\n{strain}</DataArray>\n"
            );
            let _ = write!(
                s,
                "<DataArray type=\"Float64\" Name=\"stress\" NumberOfComponents=\"9\" format=\"ascii\">\n{stress}</DataArray>\n"
            );
        }
        let _ = write!(
            s,
            "<DataArray type=\"Float64\" Name=\"von_mises_stress\" format=\"ascii\">\n{vm}\n</DataArray>\n"
        );
        s.push_str("<DataArray type=\"Int32\" Name=\"material\" format=\"ascii\">\n");
        for &m in &self.material {
            let _ = write!(s, "{m} ");
        }
        s.push_str("\n</DataArray>\n</CellData>\n</Piece>\n</UnstructuredGrid>\n</VTKFile>\n");
        s
    }
}

/// A `.pvd` collection of `(time s, relative file)` frames.
pub fn pvd(frames: &[(f64, String)]) -> String {
    let mut s = String::from(
        "<?xml version=\"1.0\"?>\n<VTKFile type=\"Collection\" version=\"0.1\" byte_order=\"LittleEndian\">\n<Collection>\n",
    );
    for (t, f) in frames {
        let _ = writeln!(
            s,
            "<DataSet timestep=\"{}\" group=\"\" part=\"0\" file=\"{}\"/>",
            num(*t),
            f
        );
    }
    s.push_str("</Collection>\n</VTKFile>\n");
    s
}
