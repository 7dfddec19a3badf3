//! A deep press with a small tool on a coarse model, driven the way the
//! viewer drives it: the device target is set once per drawn frame (a
//! scripted press at `FPS` frames per second), and the haptic scene ticks
//! at 1 kHz in between. Prints, for the tool following the device with and
//! without the viewer's [`ToolLimiter`], and with the tick's 25-iteration
//! budget or a converged solve, whether the tool is still in contact at the
//! end, the cells held and the force.
//!
//! `cargo run --release -p hapticell-viewer --example coarse_press -- [FPS] [DEPTH_M]`
//! (defaults 2 fps, 0.15 m of travel from the start).

use hapticell_core::haptics::{DeviceSpec, HapticScene, SceneConfig};
use hapticell_core::{Cnn, CnnParams, Components, Grid, Material};
use hapticell_rt::Simulation;
use hapticell_rt::device::DeviceInput;
use hapticell_rt::scene::SceneSim;
use hapticell_viewer::session::{ToolLimiter, ViewerSim};

fn main() {
    let mut args = std::env::args().skip(1);
    let fps: f64 = args.next().and_then(|s| s.parse().ok()).unwrap_or(2.0);
    let depth_m: f64 = args.next().and_then(|s| s.parse().ok()).unwrap_or(0.15);
    println!("fps {fps}, travel {depth_m} m");
    for limit in [false, true] {
        for iterations in [25usize, 100_000] {
            let r = run(fps, depth_m, limit, iterations);
            println!(
                "limiter {limit:5}  iterations {iterations:6}: contact at end {}, held {}, |F| end {:.3} N, peak {:.3} N, contact ticks {} of {}",
                r.0, r.1, r.2, r.3, r.4, r.5
            );
        }
    }
}

/// The example scenario's cube (1 x 1 x 0.5 m, h = 10 cm, the paper's
/// material, bottom fixed) and a 3 cm Touch tool 2 cm above first contact.
fn run(
    fps: f64,
    depth_m: f64,
    limit: bool,
    iterations: usize,
) -> (bool, usize, f64, f64, u64, u64) {
    let m = Material::from_lame(5586.0, 620.0, 1000.0, 100.0).expect("material");
    let grid = Grid::new_box([0.0; 3], 0.1, [10, 10, 5], m).expect("grid");
    let mut cnn = Cnn::<f64>::new(grid, CnnParams::default()).expect("cnn");
    let cells: Vec<_> = cnn.cells().collect();
    for n in cells {
        if cnn.position(n)[2] <= 1e-9 {
            cnn.fix(n, Components::ALL, [0.0; 3]);
        }
    }
    let r = 0.03;
    let mut cfg = SceneConfig::new(r);
    cfg.device = DeviceSpec::touch();
    cfg.solve.max_iterations = iterations;
    if iterations > 25 {
        cfg.solve.tolerance = 1e-8;
    }
    let scene = HapticScene::new(cnn, cfg).expect("scene");
    let start = [0.5, 0.5, 0.5 + r + 0.05 + 0.02];
    let end = [start[0], start[1], start[2] - depth_m];
    let limiter = if limit {
        ToolLimiter::new(start)
    } else {
        ToolLimiter::with_limits(start, 0.0, 0.0)
    };
    let (mut sim, _tx, mut extras) =
        ViewerSim::new(Box::new(SceneSim::new(scene, "cube")), limiter);
    let frames = 130u64;
    let ticks_per_frame = (1000.0 / fps).round() as u64;
    let (mut peak, mut contact_ticks, mut last) = (0.0f64, 0u64, None);
    for frame in 0..frames {
        let s = (frame as f64 / (0.6 * frames as f64)).clamp(0.0, 1.0);
        let s = s * s * (3.0 - 2.0 * s);
        let target: [f64; 3] = std::array::from_fn(|a| start[a] + (end[a] - start[a]) * s);
        let input = DeviceInput {
            position_m: target,
            ..DeviceInput::default()
        };
        for _ in 0..ticks_per_frame {
            let o = sim.tick(&input, 1e-3);
            let f = o.force_n.iter().map(|x| x * x).sum::<f64>().sqrt();
            peak = peak.max(f);
            contact_ticks += o.contact as u64;
            last = Some((o.contact, f));
        }
    }
    let (contact, f) = last.expect("ticks");
    let held = extras.read().tissue.map_or(0, |t| t.contacts);
    (
        contact,
        held,
        f,
        peak,
        contact_ticks,
        frames * ticks_per_frame,
    )
}
