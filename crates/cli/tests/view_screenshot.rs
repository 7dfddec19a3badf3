//! `hapticell view --screenshot` on the demo, at rest and with a scripted
//! tool pressing in, checked from the PNGs. Starts Xvfb itself when
//! `DISPLAY` is unset (skips with a note when Xvfb is not installed).
#![cfg(feature = "viewer")]

use std::path::{Path, PathBuf};
use std::process::Command;

use hapticell_testkit::display::{display, drawing};

const BACKGROUND: [u8; 3] = [24, 28, 36];

struct Shot {
    w: usize,
    h: usize,
    rgb: Vec<[u8; 3]>,
    view: [usize; 4],
    tool: [f64; 2],
    report: String,
}

fn num_list(report: &str, key: &str) -> Vec<f64> {
    let at = report
        .find(&format!("\"{key}\":["))
        .unwrap_or_else(|| panic!("no {key} in {report}"));
    let rest = &report[at + key.len() + 4..];
    rest[..rest.find(']').unwrap()]
        .split(',')
        .map(|x| x.trim().parse().unwrap())
        .collect()
}

fn shoot(display: &str, out: &Path, extra: &[&str]) -> Shot {
    let o = Command::new(env!("CARGO_BIN_EXE_hapticell"))
        .args(["view", "--screenshot"])
        .arg(out)
        .args(["--frames", "90", "--size", "1100x720"])
        .args(extra)
        .env("DISPLAY", display)
        .output()
        .expect("run hapticell");
    let stdout = String::from_utf8_lossy(&o.stdout).to_string();
    assert!(
        o.status.success(),
        "hapticell view failed: {}\n{stdout}",
        String::from_utf8_lossy(&o.stderr)
    );
    let report = stdout
        .lines()
        .find(|l| l.starts_with("{\"screenshot\""))
        .unwrap_or_else(|| panic!("no report line in {stdout}"))
        .to_string();
    let img = image::open(out).expect("a PNG").to_rgb8();
    let (w, h) = (img.width() as usize, img.height() as usize);
    let v = num_list(&report, "view_px");
    let t = num_list(&report, "tool_px");
    Shot {
        w,
        h,
        rgb: img.pixels().map(|p| p.0).collect(),
        view: [
            v[0] as usize,
            v[1] as usize,
            (v[2] as usize).min(w),
            (v[3] as usize).min(h),
        ],
        tool: [t[0], t[1]],
        report,
    }
}

fn differs(a: [u8; 3], b: [u8; 3], tol: i32) -> bool {
    (0..3).any(|c| (a[c] as i32 - b[c] as i32).abs() > tol)
}

#[test]
fn demo_is_drawn_and_the_press_shows_where_the_tool_is() {
    let _drawing = drawing();
    let Some((display, _xvfb)) = display() else {
        println!("note: no DISPLAY and no Xvfb: the viewer screenshot test is skipped");
        return;
    };
    let dir = std::env::temp_dir().join(format!("hapticell-view-test-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let rest = shoot(&display, &dir.join("rest.png"), &[]);
    let pressed = shoot(&display, &dir.join("pressed.png"), &["--press"]);
    println!("rest: {}\npressed: {}", rest.report, pressed.report);
    assert_eq!((rest.w, rest.h), (pressed.w, pressed.h));
    assert!(
        pressed.report.contains("\"contact\":true"),
        "the scripted tool never touched: {}",
        pressed.report
    );

    // The liver fills the middle of the 3D view.
    let [x0, y0, x1, y1] = rest.view;
    assert!(
        x1 > x0 + 200 && y1 > y0 + 200,
        "3D view {:?} too small",
        rest.view
    );
    let (cx, cy) = ((x0 + x1) / 2, (y0 + y1) / 2);
    let (hw, hh) = ((x1 - x0) / 4, (y1 - y0) / 4);
    let mut drawn = 0;
    let mut total = 0;
    for y in cy - hh..cy + hh {
        for x in cx - hw..cx + hw {
            total += 1;
            if differs(rest.rgb[y * rest.w + x], BACKGROUND, 6) {
                drawn += 1;
            }
        }
    }
    let frac = drawn as f64 / total as f64;
    println!(
        "liver covers {:.0}% of the middle of the view",
        frac * 100.0
    );
    assert!(
        frac > 0.4,
        "only {:.1}% of the middle is drawn",
        frac * 100.0
    );
    // The corners of the view are background: it is a picture, not noise.
    let corner = rest.rgb[(y0 + 3) * rest.w + x0 + 3];
    assert!(
        !differs(corner, BACKGROUND, 6),
        "corner {corner:?} is not background"
    );

    // Pressed against rest: a clear change around the tool, little far away.
    let [tx, ty] = pressed.tool;
    assert!(
        (x0 as f64..x1 as f64).contains(&tx) && (y0 as f64..y1 as f64).contains(&ty),
        "tool at {:?} is outside the view",
        pressed.tool
    );
    // About 1.5 tool radii on screen at this window size.
    let r = 0.06 * (y1 - y0) as f64;
    let (mut near, mut near_n, mut far, mut far_n) = (0usize, 0usize, 0usize, 0usize);
    for y in y0..y1 {
        for x in x0..x1 {
            let d = ((x as f64 - tx).powi(2) + (y as f64 - ty).powi(2)).sqrt();
            let changed = differs(rest.rgb[y * rest.w + x], pressed.rgb[y * rest.w + x], 24);
            if d < r {
                near_n += 1;
                near += changed as usize;
            } else if d > 4.0 * r {
                far_n += 1;
                far += changed as usize;
            }
        }
    }
    let (near_f, far_f) = (
        near as f64 / near_n as f64,
        far as f64 / far_n.max(1) as f64,
    );
    println!(
        "changed: {:.0}% near the tool, {:.1}% far from it",
        near_f * 100.0,
        far_f * 100.0
    );
    assert!(
        near_f > 0.25,
        "only {:.1}% changed near the tool",
        near_f * 100.0
    );
    assert!(
        near_f > 2.0 * far_f,
        "the change is not concentrated at the tool"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// The fraction of the middle half of the 3D view that is not background.
fn middle_drawn(s: &Shot) -> f64 {
    let [x0, y0, x1, y1] = s.view;
    let (cx, cy) = ((x0 + x1) / 2, (y0 + y1) / 2);
    let (hw, hh) = ((x1 - x0) / 4, (y1 - y0) / 4);
    let (mut drawn, mut total) = (0usize, 0usize);
    for y in cy - hh..cy + hh {
        for x in cx - hw..cx + hw {
            total += 1;
            drawn += differs(s.rgb[y * s.w + x], BACKGROUND, 6) as usize;
        }
    }
    drawn as f64 / total.max(1) as f64
}

fn repo_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

#[test]
fn a_scenario_file_is_opened_and_drawn() {
    let _drawing = drawing();
    let Some((display, _xvfb)) = display() else {
        println!("note: no DISPLAY and no Xvfb: the scenario viewer test is skipped");
        return;
    };
    let dir = std::env::temp_dir().join(format!("hapticell-view-sc-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let scenario = repo_root().join("scenarios/example.toml");
    let sc = scenario.to_str().unwrap();
    let rest = shoot(&display, &dir.join("rest.png"), &[sc]);
    println!("example.toml: {}", rest.report);
    // At rest the tool is clear of the cube: no contact, no force.
    assert!(
        rest.report.contains("\"contact\":false"),
        "the tool starts in contact: {}",
        rest.report
    );
    let frac = middle_drawn(&rest);
    println!(
        "the cube covers {:.0}% of the middle of the view",
        frac * 100.0
    );
    assert!(
        frac > 0.4,
        "only {:.1}% of the middle is drawn",
        frac * 100.0
    );
    let [x0, y0, ..] = rest.view;
    let corner = rest.rgb[(y0 + 3) * rest.w + x0 + 3];
    assert!(
        !differs(corner, BACKGROUND, 6),
        "corner {corner:?} is not background"
    );
    // The scripted press reaches the cube of the scenario.
    let pressed = shoot(&display, &dir.join("pressed.png"), &[sc, "--press"]);
    println!("example.toml pressed: {}", pressed.report);
    assert!(
        pressed.report.contains("\"contact\":true"),
        "the scripted tool never touched the scenario's cube: {}",
        pressed.report
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_bad_scenario_is_a_one_line_error_before_any_window() {
    let dir = std::env::temp_dir().join(format!("hapticell-view-bad-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let bad = dir.join("bad.toml");
    std::fs::write(&bad, "[material]\nlambda = \"soft\"\nmu = 620.0\n").unwrap();
    let missing = dir.join("missing.toml");
    for (file, needle) in [(&bad, "material.lambda"), (&missing, "cannot read")] {
        // No display at all: the error must come from the scenario, before
        // any window is tried.
        let o = Command::new(env!("CARGO_BIN_EXE_hapticell"))
            .arg("view")
            .arg(file)
            .args(["--screenshot"])
            .arg(dir.join("never.png"))
            .env_remove("DISPLAY")
            .env_remove("WAYLAND_DISPLAY")
            .output()
            .expect("run hapticell");
        let err = String::from_utf8_lossy(&o.stderr);
        println!("{}: {err}", file.display());
        assert!(!o.status.success(), "a bad scenario exited 0");
        assert_eq!(err.trim_end().lines().count(), 1, "not one line: {err:?}");
        assert!(err.starts_with("error: "), "{err}");
        assert!(err.contains(needle), "{err:?} does not name {needle}");
        assert!(!err.contains("panicked"), "{err}");
        assert!(!dir.join("never.png").exists());
    }
    let _ = std::fs::remove_dir_all(&dir);
}
