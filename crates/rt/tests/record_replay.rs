//! Recording and replay: a real-time run records every tick's input;
//! replaying the file through a fresh simulation gives a byte-identical
//! force.csv. A recording being written when its process is SIGKILLed reads
//! back up to its last complete record.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

use hapticell_rt::clock::{PinPolicy, RtPolicy};
use hapticell_rt::device::{DeviceSpec, ScriptedDevice, Trajectory};
use hapticell_rt::record::{HEADER_LEN, RECORD_LEN, Recording, replay};
use hapticell_rt::runtime::{self, RunConfig};
use hapticell_rt::safety::FLAG_RESET;
use hapticell_rt::sim::SpringWall;

fn tmp(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("hc-rr-{}-{tag}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn cfg(dir: &Path, seconds: f64) -> RunConfig {
    RunConfig {
        rate_hz: 1000.0,
        duration_s: Some(seconds),
        force_csv: Some(dir.join("force.csv")),
        record: Some(dir.join("session.hcrec")),
        rt: RtPolicy {
            lock_memory: false,
            pin: PinPolicy::Off,
            ..RtPolicy::default()
        },
        ..RunConfig::default()
    }
}

fn wall() -> SpringWall {
    let mut w = SpringWall::new(0.0, 700.0);
    w.damping_n_s_per_m = 3.0;
    w.nan_at_tick = Some(450); // a watchdog event inside the recording
    w
}

fn press() -> ScriptedDevice {
    let t = Trajectory::parse(
        "t,x,y,z\n0,0,0,0.01\n0.3,0.001,0,-0.012\n0.6,0,0.002,-0.004\n1.0,0,0,0.01\n",
    )
    .unwrap();
    ScriptedDevice::new(t, DeviceSpec::falcon(), "press")
}

#[test]
fn replay_reproduces_force_csv_bit_for_bit() {
    let dir = tmp("replay");
    let mut run = runtime::start(Box::new(wall()), Box::new(press()), cfg(&dir, 1.0)).unwrap();
    // A reset in the middle, from another thread, as the viewer would.
    let ctl = run.control();
    while ctl.ticks() < 600 {
        std::thread::sleep(Duration::from_millis(2));
    }
    ctl.reset();
    let _ = run.tool();
    let (report, _) = run.join().unwrap();
    assert_eq!(report.ticks, 1000);
    assert_eq!(report.recorded_ticks, 1000);
    assert_eq!(report.watchdog.counts["non_finite"], 1);
    assert_eq!(report.watchdog.counts["reset"], 1);

    let rec = Recording::read(&dir.join("session.hcrec")).unwrap();
    assert_eq!(rec.inputs.len(), 1000);
    assert_eq!(rec.ignored_bytes, 0);
    assert_eq!(
        rec.inputs
            .iter()
            .filter(|i| i.flags & FLAG_RESET != 0)
            .count(),
        1
    );
    let (summary, replayed) = replay(Box::new(wall()), &rec, Vec::new()).unwrap();
    assert_eq!(summary.ticks, 1000);
    assert!(
        summary.max_force_n > 1.0,
        "the run pressed: {}",
        summary.max_force_n
    );
    let original = std::fs::read(dir.join("force.csv")).unwrap();
    assert_eq!(original.len(), replayed.len());
    assert!(original == replayed, "replayed force.csv differs");
    // And a different simulation does not reproduce it (the check can fail).
    let (_, other) = replay(Box::new(SpringWall::new(0.0, 701.0)), &rec, Vec::new()).unwrap();
    assert!(original != other);
    std::fs::remove_dir_all(&dir).unwrap();
}

/// The child of the SIGKILL test: records for up to 60 s.
#[test]
fn recording_child() {
    let Ok(dir) = std::env::var("HC_RECORD_CHILD") else {
        return;
    };
    let run = runtime::start(
        Box::new(wall()),
        Box::new(press()),
        cfg(Path::new(&dir), 60.0),
    )
    .unwrap();
    let _ = run.join();
}

#[test]
fn sigkill_leaves_a_readable_recording() {
    if std::env::var("HC_RECORD_CHILD").is_ok() {
        return;
    }
    let dir = tmp("kill");
    let file = dir.join("session.hcrec");
    let mut child = Command::new(std::env::current_exe().unwrap())
        .args(["--exact", "recording_child", "--test-threads=1"])
        .env("HC_RECORD_CHILD", &dir)
        .stdout(std::process::Stdio::null())
        .spawn()
        .unwrap();
    let t0 = Instant::now();
    let want = (HEADER_LEN + 700 * RECORD_LEN) as u64;
    while std::fs::metadata(&file).map_or(0, |m| m.len()) < want {
        assert!(
            t0.elapsed() < Duration::from_secs(30),
            "child never recorded"
        );
        std::thread::sleep(Duration::from_millis(5));
    }
    child.kill().unwrap(); // SIGKILL on Unix
    child.wait().unwrap();
    let rec = Recording::read(&file).unwrap();
    assert!(rec.inputs.len() >= 700, "{} records", rec.inputs.len());
    assert!(rec.ignored_bytes < RECORD_LEN as u64);
    assert!(
        rec.inputs
            .iter()
            .enumerate()
            .all(|(i, r)| r.tick == i as u64)
    );
    // The partial session replays too.
    let (s, _) = replay(Box::new(wall()), &rec, Vec::new()).unwrap();
    assert_eq!(s.ticks, rec.inputs.len() as u64);
    // force.csv was never renamed into place: only the temporary exists.
    assert!(!dir.join("force.csv").exists());
    std::fs::remove_dir_all(&dir).unwrap();
}
