//! Write your own device: four methods (`spec`, `read`, `write`,
//! `describe`) make anything a haptic device for the runtime's 1 kHz loop.
//!
//! Here the "device" is a hand that moves up and down once a second
//! through a virtual wall (a spring at z = 0) and records the force it is
//! sent. A real driver reads its hardware in `read` and sends the force in
//! `write`, without blocking or allocating: both run inside the haptic
//! tick. The loop's safety stage (ramp-in, cap, rate limit, watchdog)
//! stands between the simulation and `write`.
//!
//! ```text
//! cargo run --release -p hapticell --example your_own_device
//! ```

use std::f64::consts::TAU;
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};

use hapticell_rt::device::{
    Device, DeviceInput, DeviceOutput, DeviceSample, DeviceSpec, TickClock,
};
use hapticell_rt::sim::SpringWall;
use hapticell_rt::{RunConfig, start};

/// A hand moving along z = -A sin(2 pi t), 1 Hz, and the force it feels.
struct SineHand {
    amplitude_m: f64,
    /// The largest force sent (N, as f64 bits: shared without a lock).
    peak_force_n: Arc<AtomicU64>,
    writes: u64,
}

impl Device for SineHand {
    fn spec(&self) -> DeviceSpec {
        DeviceSpec::falcon()
    }

    fn read(&mut self, clock: &TickClock) -> DeviceSample {
        let w = TAU * clock.t_s;
        let input = DeviceInput {
            position_m: [0.0, 0.0, -self.amplitude_m * w.sin()],
            velocity_m_s: [0.0, 0.0, -self.amplitude_m * TAU * w.cos()],
            buttons: 0,
        };
        // age_ns: how old the reading is (0: fresh). The watchdog ramps the
        // force out when a device stops delivering.
        DeviceSample { input, age_ns: 0 }
    }

    fn write(&mut self, _clock: &TickClock, out: &DeviceOutput) {
        self.writes += 1;
        let f = out.force_n;
        let norm = (f[0] * f[0] + f[1] * f[1] + f[2] * f[2]).sqrt();
        // An atomic, never a lock, inside the tick (for non-negative
        // floats the bits order as the numbers do).
        self.peak_force_n
            .fetch_max(norm.to_bits(), Ordering::Relaxed);
    }

    fn describe(&self) -> String {
        format!("sine-hand ({} writes)", self.writes)
    }
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let peak = Arc::new(AtomicU64::new(0));
    let hand = SineHand {
        amplitude_m: 0.005,
        peak_force_n: peak.clone(),
        writes: 0,
    };
    // A wall at z = 0 of 500 N/m: 5 mm into it is 2.5 N.
    let wall = SpringWall::new(0.0, 500.0);
    let cfg = RunConfig {
        duration_s: Some(2.0),
        ..RunConfig::default()
    };
    let (report, _sim) = start(Box::new(wall), Box::new(hand), cfg)?.join()?;
    println!(
        "{} ticks at {:.1} Hz on {}; largest force sent {:.3} N (the device saw {:.3} N)",
        report.ticks,
        report.achieved_hz,
        report.device,
        report.max_force_n,
        f64::from_bits(peak.load(Ordering::Relaxed))
    );
    Ok(())
}
