//! Issue 8, target 2: after a step load, the static relative residual on
//! the 50,000-node liver falls below 1e-3 within 50 ticks of the
//! tick-budgeted solver (MG-preconditioned CG, one step per tick, f32).
//!
//! The model is the one of `examples/liver_convergence.rs` (which also
//! compares the other methods and times them): `liver-smooth.obj` scaled to
//! a 20 cm liver, voxelized to at least 50,000 cells, the lowest 20% of its
//! height fixed, -10 Pa on a 5 cm x 5 cm patch of its top.

mod common;

use hapticell_core::multigrid::{TickMethod, TickOptions, TickSolver, residual_ticks};
use hapticell_core::{Cnn, CnnParams, Components, Material, Region};
use hapticell_mesh::{Units, VoxelizeOptions, read_path, voxelize_mesh};

/// The 20 cm liver with at least `nodes` cells: bed fixed, top pressed.
fn liver(path: &std::path::Path, nodes: usize) -> Cnn<f32> {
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

#[test]
fn liver_step_load_converges_within_50_ticks() {
    let Some(path) = common::data("liver-smooth.obj") else {
        return;
    };
    let mut cnn = liver(&path, 50_000);
    assert!(cnn.cell_count() >= 50_000);
    // The solver is built at rest with the supports; then the step load.
    let force: Vec<_> = cnn.cells().map(|n| (n, cnn.force(n))).collect();
    cnn.clear_forces();
    let mut s = TickSolver::new(&mut cnn, TickOptions::method(TickMethod::MgCg)).unwrap();
    for (n, f) in force {
        cnn.set_force(n, f);
    }
    let count = residual_ticks(&mut cnn, &mut s, 1e-3, 50);
    eprintln!(
        "liver: {} cells, levels {:?}: {:?} ticks to 1e-3 at {:.2} fine sweeps per tick; history {:?}",
        cnn.cell_count(),
        s.hierarchy().unwrap().level_cells(),
        count.ticks,
        count.work_per_tick,
        count
            .history
            .iter()
            .map(|h| format!("{h:.1e}"))
            .collect::<Vec<_>>()
    );
    let ticks = count.ticks.expect("below 1e-3 within 50 ticks");
    assert!(ticks <= 50);
    // Bounded work: one V-cycle and two more applications per tick.
    assert!(count.work_per_tick < 5.0, "{}", count.work_per_tick);
    // The load is carried: the patch went down, nothing ran away.
    assert!(cnn.is_finite());
    let top = cnn.max_displacement_m();
    assert!(top > 0.0 && top < 0.05, "max displacement {top} m");
}
