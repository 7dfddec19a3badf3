//! `hapticell run` and `hapticell demo` end to end, through the binary:
//! outputs and their formats, refusals, record and replay. Timing is not
//! asserted here (the machine is shared); see docs/runtime.md for the
//! measured numbers.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_hapticell"))
}

fn tmp(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("hc-cli-run-{}-{tag}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// The paper's cube pressed by a sphere for `seconds`.
fn cube_scenario(dir: &Path, seconds: f64) -> PathBuf {
    let p = dir.join("cube.toml");
    let s = seconds;
    std::fs::write(
        &p,
        format!(
            r#"
[material]
lambda = 5586.0
mu = 620.0
density = 1000.0
viscosity = 100.0
[domain]
box = {{ min = [0.0, 0.0, 0.0], max = [1.0, 1.0, 0.5] }}
spacing = 0.1
[[fixed]]
box = {{ min = [-1.0, -1.0, -1.0], max = [2.0, 2.0, 0.0] }}
[tool]
radius = 0.05
path = [[0.0, 0.5, 0.5, 0.61], [{a}, 0.5, 0.5, 0.57], [{b}, 0.5, 0.5, 0.61]]
[solve]
kind = "dynamic"
dt = 0.001
duration = {s}
output_every = 0.01
tolerance = 1e-6
"#,
            a = s * 0.5,
            b = s
        ),
    )
    .unwrap();
    p
}

fn ok(o: &Output) {
    assert!(
        o.status.success(),
        "failed: {}\n{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
}

fn one_line_error(o: &Output) -> String {
    assert!(!o.status.success());
    let e = String::from_utf8_lossy(&o.stderr).trim().to_string();
    assert_eq!(e.lines().count(), 1, "one line: {e}");
    assert!(e.starts_with("error: "), "{e}");
    assert!(!e.contains("panicked"), "{e}");
    e
}

fn stats(dir: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(dir.join("stats.json")).unwrap()).unwrap()
}

fn force_rows(dir: &Path) -> Vec<Vec<f64>> {
    let text = std::fs::read_to_string(dir.join("force.csv")).unwrap();
    let mut lines = text.lines();
    assert_eq!(lines.next(), Some("t,x,y,z,fx,fy,fz,contact"));
    lines
        .map(|l| l.split(',').map(|x| x.parse().unwrap()).collect())
        .collect()
}

#[test]
fn run_writes_stats_and_force_csv() {
    let d = tmp("basic");
    let sc = cube_scenario(&d, 1.0);
    let out = d.join("out");
    let o = bin()
        .args(["run", sc.to_str().unwrap(), "--rate", "300", "--out"])
        .arg(&out)
        .arg("--quiet")
        .output()
        .unwrap();
    ok(&o);
    let s = stats(&out);
    assert_eq!(s["rate_hz"], 300.0);
    assert_eq!(s["ticks"], 300);
    assert_eq!(s["nodes"], 726);
    for k in ["period_us", "compute_us"] {
        for q in ["p50", "p99", "max"] {
            assert!(s[k][q].as_f64().unwrap() > 0.0, "{k}.{q}");
        }
    }
    // The achieved rate is a wall-clock figure: only its presence is
    // checked here (the tick count above is the scheduler's own).
    let achieved = s["achieved_hz"].as_f64().unwrap();
    assert!(achieved.is_finite() && achieved > 0.0, "{achieved}");
    assert!(s["overruns"].as_u64().is_some());
    assert!(s["overrun_causes"]["scheduler"].as_u64().is_some());
    assert!(s["realtime"]["scheduler"].is_string());
    let rows = force_rows(&out);
    assert_eq!(rows.len(), 300);
    // The tool follows the path and touches the cube on the way down.
    assert!((rows[0][3] - 0.61).abs() < 1e-12);
    assert!(rows.iter().any(|r| r[7] == 1.0), "contact");
    let fz_max = rows.iter().map(|r| r[6]).fold(f64::MIN, f64::max);
    assert!(fz_max > 0.0, "the cube pushes the tool up: {fz_max}");
    assert!(
        rows.iter()
            .all(|r| r[4..7].iter().all(|f| f.is_finite() && f.abs() <= 8.9))
    );

    // A non-empty folder is refused without --force, and the error says so.
    let o = bin()
        .args(["run", sc.to_str().unwrap(), "--duration", "0.1", "--out"])
        .arg(&out)
        .output()
        .unwrap();
    let e = one_line_error(&o);
    assert!(e.contains("not empty") && e.contains("--force"), "{e}");
    let o = bin()
        .args([
            "run",
            sc.to_str().unwrap(),
            "--duration",
            "0.1",
            "--force",
            "-q",
            "--out",
        ])
        .arg(&out)
        .output()
        .unwrap();
    ok(&o);
    assert_eq!(stats(&out)["ticks"], 100);
    std::fs::remove_dir_all(&d).unwrap();
}

#[test]
fn record_then_replay_gives_identical_force_csv() {
    let d = tmp("replay");
    let sc = cube_scenario(&d, 0.6);
    let a = d.join("a");
    let o = bin()
        .args(["run", sc.to_str().unwrap(), "--record", "-q", "--out"])
        .arg(&a)
        .output()
        .unwrap();
    ok(&o);
    assert!(a.join("session.hcrec").exists());
    let b = d.join("b");
    let o = bin()
        .args(["run", sc.to_str().unwrap(), "-q", "--replay"])
        .arg(a.join("session.hcrec"))
        .arg("--out")
        .arg(&b)
        .output()
        .unwrap();
    ok(&o);
    let fa = std::fs::read(a.join("force.csv")).unwrap();
    let fb = std::fs::read(b.join("force.csv")).unwrap();
    assert!(fa.len() > 1000);
    assert!(fa == fb, "replayed force.csv differs");
    // Replaying on another model is refused.
    let other = d.join("other.toml");
    let text = std::fs::read_to_string(&sc)
        .unwrap()
        .replace("spacing = 0.1", "spacing = 0.125");
    std::fs::write(&other, text).unwrap();
    let o = bin()
        .args(["run", other.to_str().unwrap(), "--replay"])
        .arg(a.join("session.hcrec"))
        .arg("--out")
        .arg(d.join("c"))
        .output()
        .unwrap();
    assert!(one_line_error(&o).contains("nodes"));
    std::fs::remove_dir_all(&d).unwrap();
}

#[test]
fn bad_input_is_one_line_errors() {
    let d = tmp("bad");
    let sc = cube_scenario(&d, 0.5);
    let cases: Vec<(Vec<&str>, &str)> = vec![
        (vec!["--device", "serial:/dev/x"], "unknown device"),
        (vec!["--rate", "50"], "out of range"),
        (vec!["--rate", "nan"], "out of range"),
        (vec!["--duration", "-1"], "positive"),
        (vec!["--device", "scripted:/nonexistent.csv"], "cannot read"),
        (vec!["--device", "udp:not-an-address"], "address"),
        (vec!["--pin", "x"], "--pin"),
        (vec!["--iterations", "1"], "at least 2 CG iterations"),
        (vec!["--iterations", "0"], "at least 2 CG iterations"),
    ];
    for (extra, want) in cases {
        let o = bin()
            .arg("run")
            .arg(&sc)
            .args(&extra)
            .arg("--out")
            .arg(d.join("o"))
            .output()
            .unwrap();
        let e = one_line_error(&o);
        assert!(e.contains(want), "{extra:?}: {e}");
    }
    let o = bin()
        .args(["run", "/nonexistent/s.toml", "--out"])
        .arg(d.join("o"))
        .output()
        .unwrap();
    one_line_error(&o);
    // A bad trajectory file names the line.
    let traj = d.join("t.csv");
    std::fs::write(&traj, "t,x,y,z\n0,0,0,0\n1,0,0\n").unwrap();
    let o = bin()
        .arg("run")
        .arg(&sc)
        .arg("--device")
        .arg(format!("scripted:{}", traj.display()))
        .arg("--out")
        .arg(d.join("o"))
        .output()
        .unwrap();
    assert!(one_line_error(&o).contains("line 3"));
    std::fs::remove_dir_all(&d).unwrap();
}

#[test]
fn scripted_device_file_drives_the_run() {
    let d = tmp("scripted");
    let sc = cube_scenario(&d, 0.5);
    let traj = d.join("press.csv");
    std::fs::write(&traj, "t,x,y,z\n0,0.5,0.5,0.65\n0.4,0.5,0.5,0.58\n").unwrap();
    let out = d.join("o");
    let o = bin()
        .arg("run")
        .arg(&sc)
        .arg("--device")
        .arg(format!("scripted:{}", traj.display()))
        .args(["--rate", "500", "-q", "--out"])
        .arg(&out)
        .output()
        .unwrap();
    ok(&o);
    let rows = force_rows(&out);
    assert_eq!(
        rows.len(),
        200,
        "duration = the path's end, 0.4 s at 500 Hz"
    );
    assert!(
        (rows[100][3] - (0.65 - 0.07 * 0.5)).abs() < 1e-9,
        "{:?}",
        rows[100]
    );
    std::fs::remove_dir_all(&d).unwrap();
}

#[test]
fn demo_runs_headless_and_falls_back_without_a_viewer() {
    let d = tmp("demo");
    let out = d.join("out");
    let o = bin()
        .args(["demo", "--duration", "0.5", "--out"])
        .arg(&out)
        .output()
        .unwrap();
    ok(&o);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("viewer is not available"), "{err}");
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(text.contains("ticks at"), "prints the stats: {text}");
    let s = stats(&out);
    assert_eq!(s["ticks"], 500);
    assert!(s["nodes"].as_u64().unwrap() > 100);
    assert_eq!(force_rows(&out).len(), 500);
    // Again into the same folder: refused without --force.
    let o = bin()
        .args(["demo", "--headless", "--duration", "0.2", "--out"])
        .arg(&out)
        .output()
        .unwrap();
    assert!(one_line_error(&o).contains("--force"));
    std::fs::remove_dir_all(&d).unwrap();
}

#[test]
fn run_with_a_udp_bridge() {
    use hapticell_rt::client::BridgeClient;
    use std::time::{Duration, Instant};
    let d = tmp("udp");
    let sc = cube_scenario(&d, 1.0);
    // A free port: bind one, note it, let it go.
    let port = std::net::UdpSocket::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let out = d.join("o");
    let mut child = bin()
        .arg("run")
        .arg(&sc)
        .arg("--device")
        .arg(format!("udp:127.0.0.1:{port}"))
        .args(["--duration", "2", "-q", "--out"])
        .arg(&out)
        .spawn()
        .unwrap();
    let server = format!("127.0.0.1:{port}").parse().unwrap();
    let mut c = BridgeClient::connect(server).unwrap();
    let t0 = Instant::now();
    let (mut got, mut max_fz) = (0u64, 0.0f64);
    // The device origin is the path's first point (0.5, 0.5, 0.61): 3 cm
    // down presses the cube.
    while t0.elapsed() < Duration::from_millis(1500) {
        c.send_state([0.0, 0.0, -0.03], [0.0; 3], 0).unwrap();
        while let Some(f) = c.try_recv_force().unwrap() {
            got += 1;
            max_fz = max_fz.max(f.force_n[2]);
        }
        std::thread::sleep(Duration::from_millis(1));
    }
    let status = child.wait().unwrap();
    assert!(status.success());
    assert!(got > 100, "forces came back: {got}");
    assert!(max_fz > 0.0, "the cube pushed back: {max_fz}");
    let s = stats(&out);
    assert!(s["device_counters"]["accepted"].as_u64().unwrap() > 100);
    assert_eq!(s["device_counters"]["pairings"], 1);
    let rows = force_rows(&out);
    assert!(rows.iter().any(|r| r[7] == 1.0), "contact");
    std::fs::remove_dir_all(&d).unwrap();
}

/// A single-rate tick far too slow for the rate: most ticks overrun for
/// compute (the scheduler's own accounting), and the summary says which
/// rate the model holds and what to change (a 67,626-node box stepped in
/// each tick at 10 kHz).
#[test]
fn a_tick_too_slow_for_the_rate_gets_a_hint() {
    let d = tmp("too-slow");
    let sc = cube_scenario(&d, 0.02);
    let text = std::fs::read_to_string(&sc)
        .unwrap()
        .replace("spacing = 0.1", "spacing = 0.02");
    std::fs::write(&sc, text).unwrap();
    let out = d.join("out");
    let o = bin()
        .args([
            "run",
            sc.to_str().unwrap(),
            "--rate",
            "10000",
            "--single-rate",
            "--no-rt",
            "--out",
        ])
        .arg(&out)
        .output()
        .unwrap();
    ok(&o);
    let stdout = String::from_utf8_lossy(&o.stdout);
    let hint = stdout
        .lines()
        .find(|l| l.starts_with("hint: the tick's compute"))
        .unwrap_or_else(|| panic!("no hint in:\n{stdout}"));
    assert!(
        hint.contains("10000 Hz")
            && hint.contains("--iterations")
            && hint.contains("--single-rate"),
        "{hint}"
    );
    let s = stats(&out);
    assert!(s["overrun_causes"]["compute"].as_u64().unwrap() * 2 >= s["ticks"].as_u64().unwrap());
}

/// A usage error (an unknown option, a missing argument) exits with 2 and
/// one line on standard error, for every command; `--help` exits with 0.
#[test]
fn usage_errors_exit_2_with_one_line() {
    for args in [
        &["--bogus"][..],
        &["run"],
        &["run", "x.toml", "--no-such-option"],
        &["simulate"],
        &["mesh", "--spacing"],
        &["bench", "--only", "sweep", "--frobnicate"],
    ] {
        let o = bin().args(args).output().unwrap();
        assert_eq!(o.status.code(), Some(2), "{args:?}");
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(err.trim_end().lines().count(), 1, "{args:?}: {err}");
        assert!(
            err.starts_with("error: ") && err.contains("--help"),
            "{err}"
        );
    }
    let o = bin().args(["run", "--help"]).output().unwrap();
    assert_eq!(o.status.code(), Some(0));
}

/// Two runs into one output folder: the second is refused with one line
/// while the first writes there (no mix of two runs' files), and the
/// folder holds the first run's complete outputs afterwards.
#[test]
fn a_second_run_into_the_same_folder_is_refused_while_the_first_writes() {
    let d = tmp("two-runs");
    let sc = cube_scenario(&d, 3.0);
    let out = d.join("out");
    let mut first = bin()
        .args(["run", sc.to_str().unwrap(), "--quiet", "--no-rt", "--out"])
        .arg(&out)
        .spawn()
        .unwrap();
    // The lock appears once the first run has claimed the folder.
    let lock = out.join(".hapticell.lock");
    let mut polls = 0;
    while !lock.exists() {
        std::thread::sleep(std::time::Duration::from_millis(10));
        polls += 1;
        assert!(polls < 3000, "the first run never took the folder");
    }
    let second = bin()
        .args(["run", sc.to_str().unwrap(), "--quiet", "--force", "--out"])
        .arg(&out)
        .output()
        .unwrap();
    let e = one_line_error(&second);
    assert_eq!(second.status.code(), Some(1));
    assert!(e.contains("another hapticell run"), "{e}");
    assert!(first.wait().unwrap().success());
    assert!(!lock.exists(), "the lock is gone with the run");
    let s = stats(&out);
    assert_eq!(s["ticks"].as_u64(), Some(force_rows(&out).len() as u64));
    std::fs::remove_dir_all(&d).unwrap();
}

/// Control bytes of an input (a terminal escape sequence in a mesh's
/// coordinate) are shown escaped in the one-line error, never sent raw.
#[test]
fn errors_escape_control_bytes_from_the_input() {
    let d = tmp("escape");
    let mesh = d.join("bad.obj");
    std::fs::write(&mesh, "v 0 0 \u{1b}[31mx\nv 1 0 0\nv 0 1 0\nf 1 2 3\n").unwrap();
    let o = bin()
        .args(["mesh", "--spacing", "0.1"])
        .arg(&mesh)
        .output()
        .unwrap();
    let e = one_line_error(&o);
    assert!(!e.contains('\u{1b}'), "a raw escape byte: {e:?}");
    assert!(e.contains("\\u{1b}"), "{e}");
    std::fs::remove_dir_all(&d).unwrap();
}

/// A scripted path with huge (finite) coordinates is refused up front with
/// one line, instead of a run whose force.csv holds infinities.
#[test]
fn a_scripted_path_with_huge_coordinates_is_refused() {
    let d = tmp("huge-path");
    let sc = cube_scenario(&d, 1.0);
    let path = d.join("huge.csv");
    std::fs::write(&path, "0,0,0,0.7\n0.5,1e300,0,0.7\n").unwrap();
    let o = bin()
        .args(["run", sc.to_str().unwrap(), "--quiet", "--device"])
        .arg(format!("scripted:{}", path.display()))
        .arg("--out")
        .arg(d.join("out"))
        .output()
        .unwrap();
    let e = one_line_error(&o);
    assert!(e.contains("out of range"), "{e}");
    assert!(!d.join("out").join("force.csv").exists());
    std::fs::remove_dir_all(&d).unwrap();
}

/// An input path on the command line that is not a regular file (a
/// device such as /dev/zero reads without end) is refused with one line
/// before anything is read: the scenario, a mesh, a scripted trajectory,
/// a recording to replay.
/// (/dev/null here, which ends at once, so a regression fails rather than
/// hangs.)
#[test]
fn inputs_that_are_not_regular_files_are_refused() {
    let d = tmp("devices");
    let mesh = d.join("null.obj");
    std::os::unix::fs::symlink("/dev/null", &mesh).unwrap();
    let sc = cube_scenario(&d, 1.0);
    let cases: Vec<Vec<String>> = vec![
        vec!["simulate".into(), "/dev/null".into()],
        vec![
            "mesh".into(),
            mesh.display().to_string(),
            "--spacing".into(),
            "0.01".into(),
        ],
        vec![
            "run".into(),
            sc.display().to_string(),
            "--device".into(),
            "scripted:/dev/null".into(),
            "--out".into(),
            d.join("out").display().to_string(),
        ],
        vec![
            "run".into(),
            sc.display().to_string(),
            "--replay".into(),
            "/dev/null".into(),
            "--out".into(),
            d.join("out2").display().to_string(),
        ],
    ];
    for args in cases {
        let o = bin().args(&args).output().unwrap();
        let e = one_line_error(&o);
        assert!(e.contains("not a regular file"), "{args:?}: {e}");
    }
    std::fs::remove_dir_all(&d).unwrap();
}

#[test]
fn the_falcon_emulator_presses_the_scenario_through_the_whole_device_path() {
    let d = tmp("falcon-emulator");
    let sc = cube_scenario(&d, 1.0);
    let out = d.join("o");
    let o = bin()
        .arg("run")
        .arg(&sc)
        .args(["--device", "falcon-emulator", "-q", "--no-rt", "--out"])
        .arg(&out)
        .output()
        .unwrap();
    ok(&o);
    let s = stats(&out);
    assert_eq!(s["device"], "falcon-emulator");
    let ticks = s["ticks"].as_u64().unwrap();
    assert_eq!(ticks, 1000, "the hand's script is the scenario's path, 1 s");
    let c = &s["device_counters"];
    assert!(
        c["falcon_statuses"].as_u64().unwrap() > ticks * 9 / 10,
        "{c}"
    );
    assert_eq!(c["falcon_malformed"], 0);
    let rows = force_rows(&out);
    // The emulated hand carries the grip down the path into the cube.
    let z_min = rows.iter().map(|r| r[3]).fold(f64::MAX, f64::min);
    assert!(z_min < 0.59, "pressed to {z_min}");
    assert!(rows.iter().any(|r| r[7] == 1.0), "contact");
    let fz_max = rows.iter().map(|r| r[6]).fold(f64::MIN, f64::max);
    assert!(fz_max > 0.0, "the cube pushes back: {fz_max}");
    std::fs::remove_dir_all(&d).unwrap();
}

#[test]
fn device_errors_say_what_to_do() {
    let d = tmp("device-errors");
    let sc = cube_scenario(&d, 0.5);
    let bad = d.join("firmware.bin");
    std::fs::write(&bad, [1u8; 10]).unwrap();
    for (args, want) in [
        (
            vec![
                "--device",
                "falcon-emulator",
                "--firmware",
                bad.to_str().unwrap(),
            ],
            "not a Falcon firmware image",
        ),
        (vec!["--device", "joystick"], "falcon-emulator"),
        (vec!["--device", "falcon:x"], "the Falcon's number"),
        (vec!["--device", "falcon:7"], "Falcon"),
    ] {
        let o = bin()
            .arg("run")
            .arg(&sc)
            .args(&args)
            .args(["-q", "--out"])
            .arg(d.join("o"))
            .output()
            .unwrap();
        let e = one_line_error(&o);
        assert!(e.contains(want), "{args:?}: {e}");
    }
    std::fs::remove_dir_all(&d).unwrap();
}

#[test]
fn devices_lists_one_line_per_kind() {
    let o = bin().arg("devices").output().unwrap();
    ok(&o);
    let text = String::from_utf8_lossy(&o.stdout);
    for kind in ["falcon", "falcon-emulator", "haply", "udp"] {
        assert!(
            text.lines().any(|l| l.starts_with(kind)),
            "{kind} missing:\n{text}"
        );
    }
    assert!(text.lines().all(|l| l.contains("needs: ")), "{text}");
}
