//! The cube model as a VTK XML unstructured grid (`.vtu`) for ParaView:
//! one hexahedron per active cube, with its material id as cell data.

use std::fmt::Write as _;
use std::path::Path;

use crate::MeshError;
use crate::model_file::write_atomic;
use crate::voxel::VoxelModel;

/// The `.vtu` text of a model (ASCII data arrays).
pub fn vtu_string(m: &VoxelModel) -> String {
    let [cx, cy, cz] = m.cubes;
    let (nx, ny) = (cx + 1, cy + 1);
    let mut point_id = vec![u32::MAX; nx * ny * (cz + 1)];
    let mut points: Vec<[usize; 3]> = Vec::new();
    let mut hexes: Vec<([u32; 8], u16)> = Vec::new();
    // VTK_HEXAHEDRON corner order.
    const CORNERS: [[usize; 3]; 8] = [
        [0, 0, 0],
        [1, 0, 0],
        [1, 1, 0],
        [0, 1, 0],
        [0, 0, 1],
        [1, 0, 1],
        [1, 1, 1],
        [0, 1, 1],
    ];
    for k in 0..cz {
        for j in 0..cy {
            for i in 0..cx {
                let c = m.cube_index(i, j, k);
                if !m.active[c] {
                    continue;
                }
                let mut ids = [0u32; 8];
                for (q, d) in CORNERS.iter().enumerate() {
                    let (a, b, e) = (i + d[0], j + d[1], k + d[2]);
                    let n = a + nx * (b + ny * e);
                    if point_id[n] == u32::MAX {
                        point_id[n] = points.len() as u32;
                        points.push([a, b, e]);
                    }
                    ids[q] = point_id[n];
                }
                hexes.push((ids, m.material_ids[c]));
            }
        }
    }
    let mut s = String::with_capacity(64 * points.len() + 80 * hexes.len() + 1024);
    let _ = writeln!(s, "<?xml version=\"1.0\"?>");
    let _ = writeln!(
        s,
        "<VTKFile type=\"UnstructuredGrid\" version=\"0.1\" byte_order=\"LittleEndian\">"
    );
    let _ = writeln!(s, "<UnstructuredGrid>");
    let _ = writeln!(
        s,
        "<Piece NumberOfPoints=\"{}\" NumberOfCells=\"{}\">",
        points.len(),
        hexes.len()
    );
    let _ = writeln!(
        s,
        "<Points>\n<DataArray type=\"Float64\" NumberOfComponents=\"3\" format=\"ascii\">"
    );
    let h = m.spacing_m;
    for p in &points {
        let _ = writeln!(
            s,
            "{} {} {}",
            m.origin_m[0] + h * p[0] as f64,
            m.origin_m[1] + h * p[1] as f64,
            m.origin_m[2] + h * p[2] as f64
        );
    }
    let _ = writeln!(s, "</DataArray>\n</Points>\n<Cells>");
    let _ = writeln!(
        s,
        "<DataArray type=\"Int32\" Name=\"connectivity\" format=\"ascii\">"
    );
    for (ids, _) in &hexes {
        let _ = writeln!(
            s,
            "{} {} {} {} {} {} {} {}",
            ids[0], ids[1], ids[2], ids[3], ids[4], ids[5], ids[6], ids[7]
        );
    }
    let _ = writeln!(
        s,
        "</DataArray>\n<DataArray type=\"Int32\" Name=\"offsets\" format=\"ascii\">"
    );
    for k in 0..hexes.len() {
        let _ = writeln!(s, "{}", 8 * (k + 1));
    }
    let _ = writeln!(
        s,
        "</DataArray>\n<DataArray type=\"UInt8\" Name=\"types\" format=\"ascii\">"
    );
    for _ in 0..hexes.len() {
        let _ = writeln!(s, "12");
    }
    let _ = writeln!(s, "</DataArray>\n</Cells>\n<CellData Scalars=\"material\">");
    let _ = writeln!(
        s,
        "<DataArray type=\"Int32\" Name=\"material\" format=\"ascii\">"
    );
    for (_, mat) in &hexes {
        let _ = writeln!(s, "{mat}");
    }
    let _ = writeln!(
        s,
        "</DataArray>\n</CellData>\n</Piece>\n</UnstructuredGrid>\n</VTKFile>"
    );
    s
}

/// Writes the model as a `.vtu` file (atomically).
pub fn write_vtu(path: &Path, model: &VoxelModel) -> Result<(), MeshError> {
    write_atomic(path, vtu_string(model).as_bytes())
}
