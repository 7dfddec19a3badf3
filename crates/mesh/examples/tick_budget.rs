//! Whether a budget of `N` CG iterations per dynamic tick stays stable on
//! the 20 cm liver: the largest displacement and the saturated outputs
//! every few hundred ticks, for each budget, from rest under the step load
//! of `tests/common/liver_model.rs` (bed fixed, -10 Pa on a top column).
//! Each step is warm-started from the extrapolation of the last two levels
//! ([`hapticell_core::Cnn::step`]); the haptic scene refuses budgets below
//! [`hapticell_core::haptics::MIN_TICK_ITERATIONS`], and this example shows
//! why (it steps the network directly, so it can still run one).
//!
//! ```text
//! cargo run --release -p hapticell-mesh --example tick_budget -- [NODES] [TICKS] [BUDGETS...]
//! ```
//!
//! Defaults: 56,000 nodes, 3,000 ticks of 1 ms, budgets 1 2 3 25, and a
//! converged reference (tolerance 1e-7, about f32's reach, 300 iterations at
//! most) whose largest displacement the others are compared with.

use std::time::Instant;

use hapticell_core::{Method, SolveOptions};

#[path = "../tests/common/liver_model.rs"]
mod liver_model;

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let nodes: usize = args.get(1).and_then(|s| s.parse().ok()).unwrap_or(56_000);
    let ticks: usize = args.get(2).and_then(|s| s.parse().ok()).unwrap_or(3_000);
    let mut budgets: Vec<usize> = args.iter().skip(3).filter_map(|s| s.parse().ok()).collect();
    if budgets.is_empty() {
        budgets = vec![1, 2, 3, 25];
    }
    let Some(path) = liver_model::shared_obj() else {
        return;
    };
    let t0 = Instant::now();
    let mut cnn = liver_model::liver(&path, nodes);
    println!(
        "liver: {} cells, h = {:.2} mm, built in {:.1} s; {} ticks of 1 ms per budget",
        cnn.cell_count(),
        cnn.grid().spacing_m() * 1e3,
        t0.elapsed().as_secs_f64(),
        ticks
    );
    let every = (ticks / 10).max(1);
    let mut runs: Vec<(String, SolveOptions)> = budgets
        .iter()
        .map(|&b| {
            (
                format!("{b} CG iteration(s)"),
                SolveOptions {
                    tolerance: 1e-6,
                    max_iterations: b,
                    method: Method::Cg,
                },
            )
        })
        .collect();
    runs.push((
        "converged (1e-7, <= 300)".into(),
        SolveOptions {
            tolerance: 1e-7,
            max_iterations: 300,
            method: Method::Cg,
        },
    ));
    for (name, opts) in runs {
        cnn.reset();
        let t = Instant::now();
        let mut line = String::new();
        let mut saturated_ticks = 0usize;
        let mut first_saturated = None;
        for k in 1..=ticks {
            let r = cnn.step(1e-3, &opts);
            if r.saturated > 0 {
                saturated_ticks += 1;
                first_saturated.get_or_insert(k);
            }
            if k % every == 0 {
                line.push_str(&format!(" {:.2}", cnn.max_displacement_m() * 1e3));
            }
        }
        println!(
            "{name:>26}: max |u| (mm) every {every} ticks:{line}; saturated in {saturated_ticks} ticks (first {}); {:.1} s",
            first_saturated.map_or("none".into(), |k| k.to_string()),
            t.elapsed().as_secs_f64()
        );
    }
}
