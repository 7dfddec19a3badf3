//! After a step load, the static relative residual on
//! the 50,000-node liver falls below 1e-3 within 50 ticks of the
//! tick-budgeted solver (MG-preconditioned CG, one step per tick, f32).
//!
//! The model is the one of `examples/liver_convergence.rs` (which also
//! compares the other methods and times them): `liver-smooth.obj` scaled to
//! a 20 cm liver, voxelized to at least 50,000 cells, the lowest 20% of its
//! height fixed, -10 Pa on a 5 cm x 5 cm patch of its top.

#[path = "common/liver_model.rs"]
mod liver_model;

use hapticell_core::multigrid::{TickMethod, TickOptions, TickSolver, residual_ticks};

#[test]
fn liver_step_load_converges_within_50_ticks() {
    let Some(path) = liver_model::shared_obj() else {
        return;
    };
    let mut cnn = liver_model::liver(&path, 50_000);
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
