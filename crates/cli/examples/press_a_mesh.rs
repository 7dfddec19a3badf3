//! Build a model from a mesh, press it with a tool and read the force.
//!
//! A closed surface (here a 4.2 x 4.2 x 2.2 cm box given as OBJ text; any
//! `.obj`, `.stl`, `.msh` or `.vtk` file works the same through
//! `hapticell_mesh::read_path`) becomes 5 mm cubes of liver, its bottom
//! is fixed, and a 1 cm sphere comes down from 5 mm above the top nodes
//! to 4 mm into them over 0.9 s of 1 kHz haptic ticks, then holds.
//!
//! ```text
//! cargo run --release -p hapticell --example press_a_mesh
//! ```

use hapticell_core::haptics::{HapticScene, SceneConfig};
use hapticell_core::{Cnn, CnnParams, Components, Material};
use hapticell_mesh::read::{Format, read_bytes};
use hapticell_mesh::{VoxelizeOptions, voxelize_mesh};

/// A box from (0, 0, 0) to (4.2, 4.2, 2.2) cm, faces wound outwards.
const BOX_OBJ: &str = "\
v 0 0 0\nv 0.042 0 0\nv 0.042 0.042 0\nv 0 0.042 0\n\
v 0 0 0.022\nv 0.042 0 0.022\nv 0.042 0.042 0.022\nv 0 0.042 0.022\n\
f 1 3 2\nf 1 4 3\nf 5 6 7\nf 5 7 8\nf 1 2 6\nf 1 6 5\n\
f 4 8 7\nf 4 7 3\nf 1 5 8\nf 1 8 4\nf 2 3 7\nf 2 7 6\n";

fn main() -> Result<(), Box<dyn std::error::Error>> {
    // 1. The mesh, voxelized into cubes of 5 mm: the CNN's grid.
    let mesh = read_bytes(BOX_OBJ.as_bytes(), Format::Obj)?;
    let voxels = voxelize_mesh(&mesh, 0.005, &VoxelizeOptions::default())?;
    let grid = voxels.to_grid(vec![Material::liver()])?;
    let mut cnn = Cnn::<f64>::new(grid, CnnParams::default())?;

    // 2. Supports: the bottom layer of nodes is fixed.
    let positions: Vec<_> = cnn.cells().map(|n| (n, cnn.position(n))).collect();
    let z_bottom = positions
        .iter()
        .map(|p| p.1[2])
        .fold(f64::INFINITY, f64::min);
    let z_top = positions
        .iter()
        .map(|p| p.1[2])
        .fold(f64::NEG_INFINITY, f64::max);
    for &(n, p) in &positions {
        if p[2] < z_bottom + 1e-9 {
            cnn.fix(n, Components::ALL, [0.0; 3]);
        }
    }
    println!(
        "{} nodes, top at z = {:.1} mm",
        cnn.cell_count(),
        z_top * 1e3
    );

    // 3. A haptic scene: a tool sphere of 1 cm radius on the model.
    let radius_m = 0.01;
    let mut scene = HapticScene::new(cnn, SceneConfig::new(radius_m))?;

    // 4. Press: the tool's surface comes down from 5 mm above the top
    // nodes to 4 mm into them over 0.9 s, then holds; a tick per ms.
    let (x, y) = (0.021, 0.021);
    let dt_s = 1e-3;
    for tick in 0..=1200 {
        let t_s = tick as f64 * dt_s;
        let depth_m = -0.005 + 0.009 * (t_s / 0.9).min(1.0);
        let out = scene.tick([x, y, z_top + radius_m - depth_m], dt_s);
        if tick % 100 == 0 {
            println!(
                "t = {t_s:.1} s  depth {:+.1} mm  force z {:+.3} N  contact {}  held cells {}",
                depth_m * 1e3,
                out.force_n[2],
                out.contact,
                out.contacts
            );
        }
    }
    println!("peak force {:.3} N", scene.metrics().peak_force_n);
    Ok(())
}
