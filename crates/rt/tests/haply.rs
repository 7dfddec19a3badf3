//! The Inverse3 path (`haply` feature): the Inverse Service protocol against the
//! emulated Inverse Service, in a real-time run; and a service that quits.
#![cfg(feature = "haply")]

use std::time::Duration;

use hapticell_rt::device::haply::{InverseDevice, InverseEmulator};
use hapticell_rt::device::{Device, DeviceSpec};
use hapticell_rt::runtime::{self, RunConfig};
use hapticell_rt::sim::SpringWall;

fn press(t: f64) -> [f64; 3] {
    [0.0, 0.0, -0.01 * t.min(0.5)]
}

#[test]
fn an_emulated_inverse3_presses_a_wall_through_the_inverse_service() {
    let emu = InverseEmulator::start(Box::new(press), 1e-3, None).unwrap();
    let dev = InverseDevice::connect(emu.url(), DeviceSpec::falcon()).unwrap();
    assert!(dev.describe().contains("EMU1"), "{}", dev.describe());
    let cfg = RunConfig {
        duration_s: Some(1.0),
        ..RunConfig::default()
    };
    // The cursor starts at the scene's zero; the wall is 2 mm below.
    let run = runtime::start(Box::new(SpringWall::new(-0.002, 300.0)), Box::new(dev), cfg).unwrap();
    let (report, _) = run.join().unwrap();
    assert!(report.device_fault.is_none(), "{:?}", report.device_fault);
    assert!(
        report.max_force_n > 0.2,
        "the wall pushed back: {}",
        report.max_force_n
    );
    assert!(emu.frames() > 300, "{} frames", emu.frames());
}

#[test]
fn a_service_that_quits_is_a_fault_that_ends_the_run() {
    let emu = InverseEmulator::start(Box::new(press), 1e-3, Some(200)).unwrap();
    let dev = InverseDevice::connect(emu.url(), DeviceSpec::falcon()).unwrap();
    let cfg = RunConfig {
        duration_s: Some(10.0),
        ..RunConfig::default()
    };
    let run = runtime::start(Box::new(SpringWall::new(-0.002, 300.0)), Box::new(dev), cfg).unwrap();
    let (report, _) = run.join().unwrap();
    assert_eq!(
        report.device_fault.as_deref(),
        Some("the connection to Haply's Inverse Service was lost")
    );
    assert!(report.ticks < 5000, "ended early: {} ticks", report.ticks);
}

#[test]
fn no_service_is_a_clear_error() {
    let e = InverseDevice::connect("ws://127.0.0.1:9/", DeviceSpec::falcon())
        .err()
        .expect("nothing listens on port 9");
    assert!(e.contains("Inverse Service"), "{e}");
    std::thread::sleep(Duration::from_millis(1));
}
