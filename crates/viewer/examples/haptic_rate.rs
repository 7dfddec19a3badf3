//! The haptic loop of the viewer's demo without a window, for comparing
//! the haptic rate with and without the viewer:
//! `cargo run --release -p hapticell-viewer --example haptic_rate -- [SECONDS] [--press] [--single-rate]`.

use std::time::{Duration, Instant};

use hapticell_viewer::session::{HapticSession, Loops};
use hapticell_viewer::{Setup, app::run_report_line};

fn main() {
    let mut args = std::env::args().skip(1);
    let seconds: f64 = args.next().and_then(|s| s.parse().ok()).unwrap_or(10.0);
    let press = std::env::args().any(|a| a == "--press");
    let loops = if std::env::args().any(|a| a == "--single-rate") {
        Loops::SingleRate
    } else {
        Loops::Two
    };
    let setup = match Setup::demo() {
        Ok(s) => s,
        Err(e) => {
            eprintln!("error: {e}");
            std::process::exit(1);
        }
    };
    let mut s = match HapticSession::start(&setup, loops, 1000.0) {
        Ok(s) => s,
        Err(e) => {
            eprintln!("error: {e}");
            std::process::exit(1);
        }
    };
    let t0 = Instant::now();
    while t0.elapsed().as_secs_f64() < seconds {
        if press {
            let f = (t0.elapsed().as_secs_f64() / (0.6 * seconds)).min(1.0);
            let p: [f64; 3] = std::array::from_fn(|a| {
                setup.tool_start_m[a] + (setup.press_to_m[a] - setup.tool_start_m[a]) * f
            });
            s.set_tool(p);
        }
        let _ = s.latest();
        std::thread::sleep(Duration::from_millis(16));
    }
    if let Some((r, physics)) = s.stop() {
        println!("{}", run_report_line(&r, physics.as_ref()));
    }
}
