//! Drive a scene from a script: a tool path as `t,x,y,z` rows (seconds,
//! metres), played by the scripted device into the real-time loop, on a
//! soft block stepped by the two loops (a physics thread and the 1 kHz
//! haptic thread joined by a contact model), as `hapticell run` does.
//!
//! The same rows in a file are a scenario's `[tool] path_file`, or
//! `hapticell run --device scripted`'s path.
//!
//! ```text
//! cargo run --release -p hapticell --example scripted_scene
//! ```

use hapticell_core::{Cnn, CnnParams, Components, Grid, Material, Region};
use hapticell_rt::device::{DeviceSpec, ScriptedDevice, Trajectory};
use hapticell_rt::session::{self, Loops, SceneSpec};
use hapticell_rt::two_loop::TwoLoopConfig;
use hapticell_rt::{RunConfig, start};

/// Down onto the block's top (z = 3 cm) and 3 mm into it with a 1 cm
/// tool, hold, and back up.
const PATH: &str = "\
# t, x, y, z
0.0, 0.025, 0.025, 0.045
1.0, 0.025, 0.025, 0.037
1.5, 0.025, 0.025, 0.037
2.0, 0.025, 0.025, 0.045
";

fn main() -> Result<(), Box<dyn std::error::Error>> {
    // A 5 x 5 x 3 cm block of liver in 1 cm cubes, bottom fixed.
    let grid = Grid::new_box([0.0; 3], 0.01, [5, 5, 3], Material::liver())?;
    let mut cnn = Cnn::<f32>::new(grid, CnnParams::default())?;
    let bottom = Region::Box {
        min: [-1.0; 3],
        max: [1.0, 1.0, 1e-9],
    };
    for n in cnn.cells_in(&bottom) {
        cnn.fix(n, Components::ALL, [0.0; 3]);
    }

    // The session: the two loops, a 1 cm tool, a Falcon's limits.
    let rate_hz = 1000.0;
    let loops = Loops::Two {
        config: TwoLoopConfig::default(),
        tick_s: 1.0 / rate_hz,
    };
    let spec = SceneSpec::new(0.01, DeviceSpec::falcon(), loops.iterations(25));
    let sim = session::simulation(cnn, &spec, "block", loops)?;

    // The script: the path as rows, played at the loop's ticks.
    let path = Trajectory::parse(PATH)?;
    let device = ScriptedDevice::new(path, DeviceSpec::falcon(), "press");
    let cfg = RunConfig {
        rate_hz,
        duration_s: Some(2.0),
        ..RunConfig::default()
    };
    let (report, mut sim) = start(sim, Box::new(device), cfg)?.join()?;
    println!(
        "{} ticks at {:.1} Hz, compute p99 {:.1} us, largest force {:.3} N",
        report.ticks, report.achieved_hz, report.compute_us.p99, report.max_force_n
    );
    if let Some(p) = sim.physics_report() {
        println!("physics: {} steps at {:.1} Hz", p.steps, p.rate_hz);
    }
    Ok(())
}
