//! The runtime alone: the haptic loop with a trivial simulation (a spring
//! wall) and a scripted device, to see what the machine's scheduler does to
//! the timing without any physics cost.
//!
//! ```text
//! cargo run --release -p hapticell-rt --example jitter -- [RATE_HZ] [SECONDS] [--no-rt] [--spin US]
//! ```

use hapticell_rt::clock::RtPolicy;
use hapticell_rt::device::{DeviceSpec, ScriptedDevice, Trajectory};
use hapticell_rt::runtime::{self, RunConfig};
use hapticell_rt::sim::SpringWall;

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let rate: f64 = args.first().and_then(|s| s.parse().ok()).unwrap_or(1000.0);
    let seconds: f64 = args.get(1).and_then(|s| s.parse().ok()).unwrap_or(5.0);
    let no_rt = args.iter().any(|a| a == "--no-rt");
    let spin_us: f64 = args
        .iter()
        .position(|a| a == "--spin")
        .and_then(|i| args.get(i + 1))
        .and_then(|s| s.parse().ok())
        .unwrap_or(150.0);
    let path = Trajectory::parse("0,0,0,0.01\n1,0,0,-0.01\n2,0,0,0.01\n").expect("path");
    let dev = ScriptedDevice::new(path, DeviceSpec::falcon(), "bounce");
    let cfg = RunConfig {
        rate_hz: rate,
        duration_s: Some(seconds),
        spin_us,
        rt: RtPolicy {
            fifo_priority: (!no_rt).then_some(80),
            lock_memory: !no_rt,
            ..RtPolicy::default()
        },
        ..RunConfig::default()
    };
    let run = match runtime::start(Box::new(SpringWall::new(0.0, 300.0)), Box::new(dev), cfg) {
        Ok(r) => r,
        Err(e) => {
            eprintln!("error: {e}");
            std::process::exit(1);
        }
    };
    let (r, _) = run.join().expect("run");
    println!(
        "{} ticks at {:.3} Hz (target {rate}); period us p50 {:.1} p99 {:.1} max {:.1}; \
         compute us p50 {:.1} p99 {:.1} max {:.1}; lateness us p99 {:.1} max {:.1}; \
         overruns {} ({} compute, {} scheduler); skipped {}; {}",
        r.ticks,
        r.achieved_hz,
        r.period_us.p50,
        r.period_us.p99,
        r.period_us.max,
        r.compute_us.p50,
        r.compute_us.p99,
        r.compute_us.max,
        r.start_lateness_us.p99,
        r.start_lateness_us.max,
        r.overruns,
        r.overrun_causes.compute,
        r.overrun_causes.scheduler,
        r.skipped_slots,
        r.realtime.scheduler
    );
    for n in &r.realtime.notes {
        println!("note: {n}");
    }
}
