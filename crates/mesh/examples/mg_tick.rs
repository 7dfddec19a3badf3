//! The wall time of one MG-CG tick on the 20 cm liver, against the fast
//! fine sweep of the same run, and the ticks to a static relative residual
//! of 1e-3 after the step load, for a few tick and hierarchy settings (one
//! thread unless `--threads 2`).
//!
//! ```text
//! cargo run --release -p hapticell-mesh --example mg_tick -- [NODES] [--threads 2] [--reps N] [--only I]
//! ```
//!
//! The model is the liver of `tests/common/liver_model.rs` (56,000 nodes
//! asked, about 63,000 cells, bed fixed, -10 Pa on a top column). For each
//! setting: ticks to 1e-3 from rest ([`residual_ticks`], at most 50), then
//! `REPS` ticks (default 100) from rest timed one by one, each followed by
//! one timed fast fine sweep, and the p50 of each; the time to 1e-3 is
//! ticks times the tick's p50. See `docs/solver.md`.

use std::sync::Arc;
use std::time::Instant;

use hapticell_core::exec::{ExecHandle, Executor, Serial};
use hapticell_core::field::Field3;
use hapticell_core::multigrid::{
    HierarchyOptions, Smoother, TickMethod, TickOptions, TickSolver, residual_ticks,
};

#[path = "../tests/common/liver_model.rs"]
mod liver_model;

/// Two workers on scoped threads (the calling thread and one spawned per
/// call): enough to compare one and two threads in an example.
struct Scoped;

impl Executor for Scoped {
    fn for_each(&self, tasks: usize, f: &(dyn Fn(usize) + Sync)) {
        std::thread::scope(|s| {
            s.spawn(|| (0..tasks).filter(|i| i % 2 == 1).for_each(f));
            (0..tasks).filter(|i| i % 2 == 0).for_each(f);
        });
    }
    fn workers(&self) -> usize {
        2
    }
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(|a, b| a.total_cmp(b));
    v[v.len() / 2]
}

/// The tick and hierarchy settings compared, with their names.
fn settings() -> Vec<(&'static str, TickOptions)> {
    let cheb = |steps: usize| HierarchyOptions {
        pre_smooth: steps,
        post_smooth: steps,
        ..HierarchyOptions::default()
    };
    let interval = |steps: usize, lower: f64, upper: f64| HierarchyOptions {
        smoother: Smoother::Chebyshev { lower, upper },
        ..cheb(steps)
    };
    let jacobi = HierarchyOptions {
        smoother: Smoother::Jacobi {
            omega_factor: 4.0 / 3.0,
        },
        ..HierarchyOptions::default()
    };
    vec![
        ("mgcg, cheb(1,1)", TickOptions::method(TickMethod::MgCg)),
        (
            "mgcg, cheb(1,1), recursive r",
            TickOptions {
                recompute_residual: false,
                ..TickOptions::method(TickMethod::MgCg)
            },
        ),
        (
            "mgcg, cheb(2,2)",
            TickOptions {
                hierarchy: cheb(2),
                ..TickOptions::method(TickMethod::MgCg)
            },
        ),
        (
            "mgcg, jacobi(1,1)",
            TickOptions {
                hierarchy: jacobi,
                ..TickOptions::method(TickMethod::MgCg)
            },
        ),
        (
            "mgcg x2, cheb(1,1)",
            TickOptions::method(TickMethod::MgCg).with_steps(2),
        ),
        ("vcycle, cheb(1,1)", TickOptions::method(TickMethod::VCycle)),
        (
            "mgcg, cheb(1,1) on [0.2, 1.1]",
            TickOptions {
                hierarchy: interval(1, 0.2, 1.1),
                ..TickOptions::method(TickMethod::MgCg)
            },
        ),
        (
            "mgcg, cheb(1,1) on [0.3, 1.2]",
            TickOptions {
                hierarchy: interval(1, 0.3, 1.2),
                ..TickOptions::method(TickMethod::MgCg)
            },
        ),
        (
            "mgcg, cheb(2,2) on [0.05, 1.1]",
            TickOptions {
                hierarchy: interval(2, 0.05, 1.1),
                ..TickOptions::method(TickMethod::MgCg)
            },
        ),
        (
            "mgcg, cheb(2,2) on [0.2, 1.1]",
            TickOptions {
                hierarchy: interval(2, 0.2, 1.1),
                ..TickOptions::method(TickMethod::MgCg)
            },
        ),
        (
            "mgcg, cheb(1,0)",
            TickOptions {
                hierarchy: HierarchyOptions {
                    post_smooth: 0,
                    ..HierarchyOptions::default()
                },
                ..TickOptions::method(TickMethod::MgCg)
            },
        ),
        (
            "mgcg, cheb(0,1)",
            TickOptions {
                hierarchy: HierarchyOptions {
                    pre_smooth: 0,
                    ..HierarchyOptions::default()
                },
                ..TickOptions::method(TickMethod::MgCg)
            },
        ),
    ]
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let nodes: usize = args.get(1).and_then(|s| s.parse().ok()).unwrap_or(56_000);
    let flag = |name: &str| {
        args.iter()
            .position(|a| a == name)
            .and_then(|i| args.get(i + 1))
            .and_then(|s| s.parse::<usize>().ok())
    };
    let threads = flag("--threads").unwrap_or(1);
    let reps = flag("--reps").unwrap_or(100).max(1);
    let Some(path) = liver_model::shared_obj() else {
        return;
    };
    let t0 = Instant::now();
    let mut cnn = liver_model::liver(&path, nodes);
    if threads >= 2 {
        cnn.set_executor(ExecHandle(Arc::new(Scoped)));
    }
    eprintln!(
        "liver: {} cells, h = {:.2} mm, built in {:.2} s, {} thread(s)",
        cnn.cell_count(),
        cnn.grid().spacing_m() * 1e3,
        t0.elapsed().as_secs_f64(),
        threads.min(2)
    );
    let force: Vec<_> = cnn.cells().map(|n| (n, cnn.force(n))).collect();
    let settings = settings();
    println!(
        "| setting | ticks to 1e-3 | work/tick (sweeps) | p50 us/tick | p50 us/sweep | tick/sweep | time to 1e-3 (ms) |"
    );
    println!("|---|---|---|---|---|---|---|");
    let only = flag("--only");
    for (i, (name, opts)) in settings.into_iter().enumerate() {
        if only.is_some_and(|o| o != i) {
            continue;
        }
        cnn.reset();
        cnn.clear_forces();
        let mut s = TickSolver::new(&mut cnn, opts).expect("solver");
        for &(n, f) in &force {
            cnn.set_force(n, f);
        }
        let count = residual_ticks(&mut cnn, &mut s, 1e-3, 50);
        // Time the ticks alone, from rest, one by one, each followed by
        // one fast fine sweep (same executor) as the unit, so that both see
        // the same load on a shared machine.
        cnn.reset();
        s.restart();
        let len = cnn.lattice().len();
        let (mut u, mut out) = (Field3::<f32>::zeros(len), Field3::<f32>::zeros(len));
        let exec = cnn.executor().clone();
        let exec: &dyn Executor = if threads >= 2 { &*exec.0 } else { &Serial };
        let (mut tick_times, mut sweep_times) = (Vec::new(), Vec::new());
        for _ in 0..reps {
            let t = Instant::now();
            s.tick(&mut cnn);
            tick_times.push(t.elapsed().as_secs_f64() * 1e6);
            let fs = cnn.fast_sweep();
            let t = Instant::now();
            fs.run(&u, &mut out, exec);
            sweep_times.push(t.elapsed().as_secs_f64() * 1e6);
            std::mem::swap(&mut u, &mut out);
        }
        let (tick_us, sweep_us) = (median(tick_times), median(sweep_times));
        let ticks = count.ticks;
        if std::env::var_os("MG_HISTORY").is_some() {
            eprintln!(
                "  {name}: history {:?}",
                count
                    .history
                    .iter()
                    .map(|x| format!("{x:.2e}"))
                    .collect::<Vec<_>>()
            );
        }
        println!(
            "| {name} | {} | {:.2} | {tick_us:.0} | {sweep_us:.0} | {:.1} | {} |",
            ticks.map_or("> 50".to_string(), |t| t.to_string()),
            count.work_per_tick,
            tick_us / sweep_us,
            ticks.map_or("-".to_string(), |t| format!(
                "{:.1}",
                t as f64 * tick_us / 1e3
            )),
        );
        if let Some(h) = s.hierarchy() {
            eprintln!(
                "  {name}: levels {:?}, coarse unknowns {}",
                h.level_cells(),
                h.coarse_unknowns()
            );
        }
    }
}
