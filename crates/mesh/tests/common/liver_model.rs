//! The 20 cm liver of the solver's convergence measurements, shared by
//! `tests/liver_convergence.rs` and `examples/liver_convergence.rs`
//! (included by path in both): `liver-smooth.obj` scaled so that its longest
//! side is 0.20 m, voxelized at the spacing that gives at least `nodes`
//! cells, Table 1 tissue, the lowest 20% of its height fixed and -10 Pa on
//! a 5 cm x 5 cm column of its top.

use hapticell_core::{Cnn, CnnParams, Components, Material, Region};
use hapticell_mesh::{Units, VoxelizeOptions, read_path, voxelize_mesh};

/// The shared `liver-smooth.obj` (`../shared/data` beside the
/// repository), or `None` with a note on stderr when it is absent.
pub fn shared_obj() -> Option<std::path::PathBuf> {
    hapticell_testkit::shared_data("liver-smooth.obj")
}

/// The 20 cm liver with at least `nodes` cells: bed fixed, top pressed.
pub fn liver(path: &std::path::Path, nodes: usize) -> Cnn<f32> {
    let mut mesh = read_path(path, Units::M).expect("liver-smooth.obj");
    let longest = mesh.bbox().expect("vertices").longest_side();
    mesh.scale(0.20 / longest);
    let b = mesh.bbox().expect("vertices");
    let volume = hapticell_mesh::mesh_volume(&mesh);
    let mut h = (volume / nodes as f64).cbrt();
    let model = loop {
        let m = voxelize_mesh(&mesh, h, &VoxelizeOptions::default()).expect("voxelize");
        if m.cell_count() >= nodes {
            break m;
        }
        h *= 0.98;
    };
    let grid = model.to_grid(vec![Material::liver()]).expect("grid");
    let mut cnn = Cnn::<f32>::new(grid, CnnParams::default()).expect("network");
    let height = b.max[2] - b.min[2];
    let bed = Region::Box {
        min: [-1.0; 3],
        max: [1.0, 1.0, b.min[2] + 0.2 * height],
    };
    for n in cnn.cells_in(&bed) {
        cnn.fix(n, Components::ALL, [0.0; 3]);
    }
    let c = [0.5 * (b.min[0] + b.max[0]), 0.5 * (b.min[1] + b.max[1])];
    let column = Region::Box {
        min: [c[0] - 0.025, c[1] - 0.025, b.min[2] + 0.5 * height],
        max: [c[0] + 0.025, c[1] + 0.025, 1.0],
    };
    let (forces, faces) = cnn.traction_forces(&column, [0.0, 0.0, -10.0]);
    assert!(faces > 0, "no loaded face");
    for (n, f) in forces {
        cnn.add_force(n, f);
    }
    cnn
}
