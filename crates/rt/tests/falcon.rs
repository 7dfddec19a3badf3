//! The Falcon driver against the emulated Falcon: set-up, firmware upload,
//! packets, faults, and the whole device path in a real-time run.

use std::time::Duration;

use hapticell_rt::device::falcon::driver::{device_from_scene, scene_from_device};
use hapticell_rt::device::falcon::emulator::encoder_position_m;
use hapticell_rt::device::falcon::firmware::{NVENT_FIRMWARE_BYTES, TEST_FIRMWARE_BYTES};
use hapticell_rt::device::falcon::kinematics::WORKSPACE_CENTRE_M;
use hapticell_rt::device::falcon::{
    EmulatorConfig, EmulatorHandle, FalconConfig, FalconDevice, FalconEmulator, FalconError,
    FirmwareError, FirmwareImage, LED_BLUE, LED_GREEN, LED_RED,
};
use hapticell_rt::device::{Device, DeviceOutput, TickClock};
use hapticell_rt::protocol::STATUS_ACTIVE;
use hapticell_rt::runtime::{self, RunConfig};
use hapticell_rt::sim::SpringWall;

/// A made-up image of the nVent size (not Novint's firmware).
fn fake_image(len: usize) -> FirmwareImage {
    let bytes = (0..len).map(|i| (i * 31 % 251) as u8).collect();
    FirmwareImage::from_bytes(bytes).unwrap()
}

fn emulator(cfg: EmulatorConfig) -> (FalconEmulator, EmulatorHandle) {
    FalconEmulator::new(cfg)
}

fn clock(tick: u64) -> TickClock {
    TickClock {
        tick,
        t_s: tick as f64 * 1e-3,
        now_ns: 1_000_000_000 + tick * 1_000_000,
    }
}

/// Runs `n` ticks of read then write with `force_n`, from tick `from`.
fn ticks(dev: &mut impl Device, from: u64, n: u64, force_n: [f64; 3]) -> u64 {
    for t in from..from + n {
        let c = clock(t);
        let _ = dev.read(&c);
        dev.write(
            &c,
            &DeviceOutput {
                force_n,
                status: STATUS_ACTIVE,
            },
        );
    }
    from + n
}

#[test]
fn a_powered_up_falcon_takes_its_firmware_and_answers() {
    let (emu, handle) = emulator(EmulatorConfig {
        firmware_loaded: false,
        ..EmulatorConfig::default()
    });
    let image = fake_image(NVENT_FIRMWARE_BYTES);
    let mut dev = FalconDevice::open(
        emu,
        FalconConfig {
            firmware: Some(image),
            ..FalconConfig::default()
        },
    )
    .expect("handshake and upload");
    assert_eq!(handle.uploaded_bytes(), NVENT_FIRMWARE_BYTES as u64);
    let t = ticks(&mut dev, 0, 50, [0.0; 3]);
    let s = dev.read(&clock(t));
    assert!(s.age_ns < 2_000_000, "fresh data: {}", s.age_ns);
    let c = dev.falcon_counters();
    assert!(c.statuses >= 49 && c.commands >= 50, "{c:?}");
    assert_eq!(c.malformed, 0);
}

#[test]
fn without_firmware_the_error_says_what_to_do() {
    let (emu, _) = emulator(EmulatorConfig {
        firmware_loaded: false,
        ..EmulatorConfig::default()
    });
    let err = FalconDevice::open(emu, FalconConfig::default())
        .err()
        .expect("no firmware");
    assert!(matches!(err, FalconError::Firmware(FirmwareError::Missing)));
    let msg = err.to_string();
    assert!(
        msg.contains("--firmware FILE") && msg.contains("docs/devices.md"),
        "{msg}"
    );
}

#[test]
fn a_file_of_the_wrong_size_is_not_firmware() {
    let dir = std::env::temp_dir().join(format!("hapticell-fw-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let bad = dir.join("not-firmware.bin");
    std::fs::write(&bad, [0u8; 100]).unwrap();
    let e = FirmwareImage::load(&bad).unwrap_err().to_string();
    assert!(e.contains("100 bytes") && e.contains("8492"), "{e}");
    let good = dir.join("novint.bin");
    std::fs::write(&good, vec![7u8; TEST_FIRMWARE_BYTES]).unwrap();
    assert_eq!(
        FirmwareImage::load(&good).unwrap().bytes().len(),
        TEST_FIRMWARE_BYTES
    );
    let e = FirmwareImage::load(&dir.join("missing.bin"))
        .unwrap_err()
        .to_string();
    assert!(e.contains("cannot read"), "{e}");
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn an_upload_whose_echo_differs_fails_at_that_byte() {
    // The emulator expects the smaller image: it stops echoing after it,
    // so the nVent-sized upload's next chunk times out; a short upload of
    // the wrong size cannot pass the echo check.
    let (emu, _) = emulator(EmulatorConfig {
        firmware_loaded: false,
        firmware_bytes: TEST_FIRMWARE_BYTES,
        ..EmulatorConfig::default()
    });
    let err = FalconDevice::open(
        emu,
        FalconConfig {
            firmware: Some(fake_image(NVENT_FIRMWARE_BYTES)),
            upload_timeout: Duration::from_secs(5),
            ..FalconConfig::default()
        },
    )
    .err()
    .expect("the upload cannot finish");
    let msg = err.to_string();
    assert!(msg.contains("firmware upload"), "{msg}");
}

#[test]
fn the_driver_reads_the_grip_where_the_hand_holds_it() {
    let target = [0.012, -0.018, 0.125];
    let (emu, handle) = emulator(EmulatorConfig {
        hand: Some(Box::new(move |_| target)),
        ..EmulatorConfig::default()
    });
    let mut dev = FalconDevice::open(emu, FalconConfig::default()).unwrap();
    let t = ticks(&mut dev, 0, 400, [0.0; 3]);
    let s = dev.read(&clock(t));
    let grip = handle.grip_m();
    for i in 0..3 {
        assert!(
            (grip[i] - target[i]).abs() < 1e-4,
            "the hand holds the grip: {grip:?}"
        );
    }
    let seen = scene_from_device([0, 1, 2].map(|i| grip[i] - WORKSPACE_CENTRE_M[i]));
    for i in 0..3 {
        // Within an encoder count (about 0.04 mm of thigh arc).
        assert!(
            (s.input.position_m[i] - seen[i]).abs() < 2e-4,
            "{:?} vs {seen:?}",
            s.input.position_m
        );
    }
    let direct = encoder_position_m(&dev.status()).unwrap();
    let from_dev = device_from_scene(s.input.position_m);
    for i in 0..3 {
        assert!((from_dev[i] + WORKSPACE_CENTRE_M[i] - direct[i]).abs() < 1e-9);
    }
}

#[test]
fn the_motors_push_the_grip_the_way_the_force_says() {
    let (emu, handle) = emulator(EmulatorConfig::default());
    let mut dev = FalconDevice::open(emu, FalconConfig::default()).unwrap();
    let mut t = ticks(&mut dev, 0, 50, [0.0; 3]);
    assert_eq!(handle.leds(), LED_GREEN);
    // 2 N up in the scene (+z) is +y for the Falcon.
    t = ticks(&mut dev, t, 5, [0.0, 0.0, 2.0]);
    let f = handle.motor_force_n();
    assert!(
        (f[1] - 2.0).abs() < 0.05 && f[0].abs() < 0.05 && f[2].abs() < 0.05,
        "{f:?}"
    );
    // The arm moves with it against the hand.
    let before = handle.grip_m()[1];
    ticks(&mut dev, t, 100, [0.0, 0.0, 2.0]);
    assert!(handle.grip_m()[1] > before + 1e-3);
}

#[test]
fn lost_and_malformed_statuses_are_counted_and_survived() {
    let (emu, handle) = emulator(EmulatorConfig::default());
    let mut dev = FalconDevice::open(emu, FalconConfig::default()).unwrap();
    let mut t = ticks(&mut dev, 0, 20, [0.0; 3]);
    handle.drop_statuses(1);
    t = ticks(&mut dev, t, 10, [0.0; 3]);
    handle.corrupt_statuses(2);
    t = ticks(&mut dev, t, 10, [0.0; 3]);
    let c = dev.falcon_counters();
    // One lost status and two that did not parse: three commands given up.
    assert_eq!(c.kicks, 3, "{c:?}");
    assert_eq!(c.malformed, 2, "{c:?}");
    let s = dev.read(&clock(t));
    assert!(s.age_ns < 3_000_000, "data flows again: {}", s.age_ns);
    assert!(dev.fault().is_none());
}

#[test]
fn the_leds_say_homing_live_and_off() {
    let (emu, handle) = emulator(EmulatorConfig {
        homing_s: 0.01,
        ..EmulatorConfig::default()
    });
    let mut dev = FalconDevice::open(emu, FalconConfig::default()).unwrap();
    let c = clock(0);
    let s = dev.read(&c);
    assert_eq!(s.age_ns, u64::MAX, "not homed: no position yet");
    dev.write(&c, &DeviceOutput::default());
    assert_eq!(handle.leds(), LED_BLUE);
    let t = ticks(&mut dev, 1, 30, [0.0; 3]);
    assert_eq!(handle.leds(), LED_GREEN);
    dev.read(&clock(t));
    dev.write(&clock(t), &DeviceOutput::default());
    assert_eq!(handle.leds(), LED_RED, "force not active");
}

#[test]
fn an_unplug_mid_run_zeroes_the_force_and_ends_the_run_with_the_reason() {
    let (emu, handle) = emulator(EmulatorConfig::default());
    let dev = FalconDevice::open(emu, FalconConfig::default()).unwrap();
    let cfg = RunConfig {
        duration_s: Some(5.0),
        force_csv: None,
        ..RunConfig::default()
    };
    // A wall the grip starts inside of: a force from the first tick.
    let wall_z = 0.005;
    let run = runtime::start(Box::new(SpringWall::new(wall_z, 200.0)), Box::new(dev), cfg).unwrap();
    while run.control().ticks() < 300 {
        std::thread::sleep(Duration::from_millis(5));
    }
    handle.unplug();
    let (report, _) = run.join().unwrap();
    assert_eq!(
        report.device_fault.as_deref(),
        Some("the Falcon was unplugged")
    );
    assert!(
        report.ticks < 5000,
        "the run ended early: {} ticks",
        report.ticks
    );
    assert!(
        report.max_force_n > 0.1,
        "a force was felt: {}",
        report.max_force_n
    );
    // Silent while homing at the start, and again after the unplug.
    let last = report.watchdog.events.last().expect("events");
    assert_eq!(last.kind.name(), "device_silent");
    assert!(last.tick >= 300, "{last:?}");
    assert!(report.watchdog.reason_at_end.is_some());
}
