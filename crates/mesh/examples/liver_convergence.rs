//! Ticks to convergence after a step load on the 20 cm liver: plain CNN
//! (Jacobi) sweeps, Chebyshev, multigrid V-cycles and MG-preconditioned CG,
//! each with a fixed amount of work per tick, warm-started from the last
//! tick (f32, as the haptic loop runs).
//!
//! ```text
//! cargo run --release -p hapticell-mesh --example liver_convergence -- [NODES] [MAX_TICKS]
//! ```
//!
//! The model: `../shared/data/liver-smooth.obj` scaled so that its longest
//! side is 0.20 m, voxelized at the spacing that gives at least NODES cells
//! (default 50,000), Table 1 tissue, the nodes in the lowest 20% of its
//! height fixed (its bed), and a step load of -10 Pa on the top surface in
//! a 5 cm x 5 cm column over the centre (see `docs/solver.md`). Prints one
//! line per method and budget: ticks until the static relative residual is
//! below 1e-3, the counted work per tick (fine sweep equivalents) and the
//! measured time per tick on this machine (one thread, the kernels the
//! solver calls at the time of the run).

use std::time::Instant;

use hapticell_core::exec::Serial;
use hapticell_core::field::Field3;
use hapticell_core::multigrid::{TickMethod, TickOptions, TickSolver, residual_ticks};

#[path = "../tests/common/liver_model.rs"]
mod liver_model;
use liver_model::liver;

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let nodes: usize = args.get(1).and_then(|s| s.parse().ok()).unwrap_or(50_000);
    let max_ticks: usize = args.get(2).and_then(|s| s.parse().ok()).unwrap_or(400);
    let Some(path) = liver_model::shared_obj() else {
        return;
    };
    let t0 = Instant::now();
    let mut cnn = liver(&path, nodes);
    eprintln!(
        "liver: {} cells, h = {:.2} mm, built in {:.2} s",
        cnn.cell_count(),
        cnn.grid().spacing_m() * 1e3,
        t0.elapsed().as_secs_f64()
    );
    let force: Vec<_> = cnn.cells().map(|n| (n, cnn.force(n))).collect();
    println!(
        "| method | steps/tick | ticks to 1e-3 | work/tick (counted sweeps) | us/tick | us/sweep (same run) | tick/sweep (measured) | setup s |"
    );
    println!("|---|---|---|---|---|---|---|---|");
    // (method, steps per tick, recompute the residual every tick)
    for (method, steps, recompute) in [
        (TickMethod::Jacobi, 4, true),
        (TickMethod::Chebyshev, 4, true),
        (TickMethod::VCycle, 1, true),
        (TickMethod::MgCg, 1, true),
        (TickMethod::MgCg, 1, false),
        (TickMethod::Chebyshev, 2, true),
        (TickMethod::VCycle, 2, true),
    ] {
        // Fresh start: at rest, then the step load.
        cnn.reset();
        cnn.clear_forces();
        let t = Instant::now();
        let opts = TickOptions {
            recompute_residual: recompute,
            ..TickOptions::method(method).with_steps(steps)
        };
        let mut s = TickSolver::new(&mut cnn, opts).expect("solver");
        let setup = t.elapsed().as_secs_f64();
        for &(n, f) in &force {
            cnn.set_force(n, f);
        }
        let count = residual_ticks(&mut cnn, &mut s, 1e-3, max_ticks);
        // Time the ticks alone (the residual checks excluded), from rest.
        cnn.reset();
        s.restart();
        let k = count.ticks.unwrap_or(max_ticks).clamp(1, 50);
        let t = Instant::now();
        for _ in 0..k {
            s.tick(&mut cnn);
        }
        let us = t.elapsed().as_secs_f64() * 1e6 / k as f64;
        // The plain fast CNN sweep (one thread) right after, as the unit.
        let sweep_us = {
            let len = cnn.lattice().len();
            let (mut u, mut out) = (Field3::<f32>::zeros(len), Field3::<f32>::zeros(len));
            let fs = cnn.fast_sweep();
            let n = 20;
            let t = Instant::now();
            for _ in 0..n {
                fs.run(&u, &mut out, &Serial);
                std::mem::swap(&mut u, &mut out);
            }
            t.elapsed().as_secs_f64() * 1e6 / n as f64
        };
        println!(
            "| {}{} | {steps} | {} | {:.2} | {us:.0} | {sweep_us:.0} | {:.2} | {setup:.2} |",
            method.name(),
            if recompute { "" } else { " (recursive r)" },
            count
                .ticks
                .map_or(format!("> {max_ticks}"), |t| t.to_string()),
            count.work_per_tick,
            us / sweep_us,
        );
        if let Some(h) = s.hierarchy() {
            eprintln!(
                "  levels {:?}, templates {:?}, coarse unknowns {}",
                h.level_cells(),
                h.level_templates(),
                h.coarse_unknowns()
            );
        } else {
            eprintln!("  bounds of D^-1 K: {:?}", s.bounds());
        }
    }
}
