//! Malformed scenarios: each gives its one-line error (file, line, key,
//! reason) and a non-zero exit, never a panic, and writes nothing.

use std::path::{Path, PathBuf};
use std::process::Command;

const BIN: &str = env!("CARGO_BIN_EXE_hapticell");

/// A valid base scenario; cases replace or append lines.
const BASE: &str = r#"[material]
lambda = 5586.0
mu = 620.0
density = 1000.0

[domain]
box = { min = [0.0, 0.0, 0.0], max = [0.4, 0.4, 0.2] }
spacing = 0.1

[[fixed]]
box = { min = [-1.0, -1.0, -1.0], max = [2.0, 2.0, 0.0] }

[[load]]
force = [0.0, 0.0, -0.05]
sphere = { center = [0.2, 0.2, 0.2], radius = 0.01 }

[[probe]]
name = "p1"
at = [0.2, 0.2, 0.2]
"#;

fn tmp(name: &str) -> PathBuf {
    let d = Path::new(env!("CARGO_TARGET_TMPDIR"))
        .join("simulate_errors")
        .join(name);
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// `(name, scenario text, substrings the error line must contain)`.
fn cases() -> Vec<(&'static str, String, Vec<&'static str>)> {
    let with = |from: &str, to: &str| {
        assert!(BASE.contains(from), "{from}");
        BASE.replacen(from, to, 1)
    };
    let plus = |extra: &str| format!("{BASE}\n{extra}");
    vec![
        (
            "unknown_key",
            with("mu = 620.0", "mu = 620.0\nlamda = 1.0"),
            vec![":4:", "`material.lamda`", "unknown field `lamda`"],
        ),
        (
            "unknown_table",
            plus("[solver]\nkind = \"static\""),
            vec![":21:", "unknown field `solver`"],
        ),
        (
            "wrong_type",
            with("spacing = 0.1", "spacing = \"0.1\""),
            vec![":8:", "`domain.spacing`", "invalid type: string"],
        ),
        (
            "wrong_type_in_array",
            with("force = [0.0, 0.0, -0.05]", "force = [0.0, \"down\", -0.05]"),
            vec![":14:", "`load[0].force[1]`", "invalid type: string"],
        ),
        (
            "region_selects_no_node",
            with(
                "box = { min = [-1.0, -1.0, -1.0], max = [2.0, 2.0, 0.0] }",
                "box = { min = [5.0, 5.0, 5.0], max = [6.0, 6.0, 6.0] }",
            ),
            vec![":10:", "`fixed[0]`", "selects no node"],
        ),
        (
            "invalid_material",
            with("lambda = 5586.0\nmu = 620.0", "young = 1800.0\npoisson = 0.5"),
            vec![":1:", "`material`", "invalid material", "Poisson"],
        ),
        (
            "negative_modulus",
            with("mu = 620.0", "mu = -620.0"),
            vec!["`material`", "invalid material", "mu"],
        ),
        (
            "mixed_material_keys",
            with("mu = 620.0", "young = 1800.0"),
            vec!["`material`", "either `lambda` and `mu`"],
        ),
        (
            "missing_mesh_file",
            with(
                "box = { min = [0.0, 0.0, 0.0], max = [0.4, 0.4, 0.2] }",
                "mesh = \"no-such-liver.msh\"",
            ),
            vec![":7:", "`domain.mesh`", "no-such-liver.msh", "not found"],
        ),
        (
            "missing_material",
            BASE.replacen("[material]\nlambda = 5586.0\nmu = 620.0\ndensity = 1000.0\n", "", 1),
            vec!["missing field `material`"],
        ),
        (
            "bad_toml",
            with("spacing = 0.1", "spacing = = 0.1"),
            vec![":8:", "not valid TOML"],
        ),
        (
            "negative_spacing",
            with("spacing = 0.1", "spacing = -0.1"),
            vec![":8:", "`domain.spacing`", "positive length"],
        ),
        (
            "box_not_whole_cubes",
            with("max = [0.4, 0.4, 0.2]", "max = [0.45, 0.4, 0.2]"),
            vec![":7:", "`domain.box`", "whole number"],
        ),
        (
            "unknown_solve_kind",
            plus("[solve]\nkind = \"quasi\""),
            vec![":22:", "`solve.kind`", "unknown variant `quasi`"],
        ),
        (
            "dynamic_without_dt",
            plus("[solve]\nkind = \"dynamic\"\nduration = 1.0"),
            vec!["`solve`", "needs `dt`"],
        ),
        (
            "force_and_traction",
            with("force = [0.0, 0.0, -0.05]", "force = [0.0, 0.0, -0.05]\ntraction = [0.0, 0.0, -1.0]"),
            vec![":13:", "`load[0]`", "not both"],
        ),
        (
            "traction_no_face",
            with("force = [0.0, 0.0, -0.05]\nsphere = { center = [0.2, 0.2, 0.2], radius = 0.01 }",
                 "traction = [0.0, 0.0, -1.0]\nsphere = { center = [0.2, 0.2, 0.1], radius = 0.01 }"),
            vec!["`load[0]`", "no free boundary face"],
        ),
        (
            "bad_component",
            with("max = [2.0, 2.0, 0.0] }", "max = [2.0, 2.0, 0.0] }\ncomponents = [\"x\", \"w\"]"),
            vec![":12:", "`fixed[0].components[1]`", "unknown variant `w`"],
        ),
        (
            "duplicate_probe",
            plus("[[probe]]\nname = \"p1\"\nat = [0.0, 0.0, 0.2]"),
            vec!["`probe[1].name`", "defined twice"],
        ),
        (
            "probe_outside",
            plus("[[probe]]\nname = \"far\"\nat = [3.0, 3.0, 3.0]"),
            vec!["`probe[1].at`", "outside the model"],
        ),
        (
            "tool_needs_dynamic",
            plus("[tool]\nradius = 0.01\npath = [[0.0, 0.2, 0.2, 0.3]]"),
            vec![":21:", "`tool`", "kind = \"dynamic\""],
        ),
        (
            "unknown_device",
            plus(
                "[tool]\nradius = 0.01\npath = [[0.0, 0.2, 0.2, 0.3]]\ndevice = \"glove\"\n[solve]\nkind = \"dynamic\"\ndt = 0.01\nduration = 0.02",
            ),
            vec!["`tool.device`", "unknown device `glove`"],
        ),
        (
            "sweep_without_displacement",
            plus("[sweep]\nvelocity = [0.1]\n[solve]\nkind = \"dynamic\"\ndt = 0.01\nduration = 0.02"),
            vec!["`sweep`", "needs at least one [[displacement]]"],
        ),
        (
            "region_material_no_cube",
            plus("[[region_material]]\nsphere = { center = [0.1, 0.1, 0.1], radius = 0.001 }\nyoung = 18000.0\npoisson = 0.45"),
            vec![":21:", "`region_material[0]`", "no cube centre"],
        ),
        (
            "region_without_shape",
            plus("[[displacement]]\nvalue = [0.0, 0.0, -0.01]"),
            vec![":21:", "`displacement[0]`", "needs a region"],
        ),
        (
            "negative_velocity",
            plus("[[displacement]]\nvalue = [0.0, 0.0, -0.01]\nvelocity = -1.0\nsphere = { center = [0.2, 0.2, 0.2], radius = 0.01 }"),
            vec![":23:", "`displacement[0].velocity`", "positive speed"],
        ),
        // Finite but extreme numbers: refused up front, naming the key,
        // before they overflow into NaN or infinity in an output.
        (
            "huge_modulus",
            with("lambda = 5586.0", "lambda = 1e300"),
            vec![":2:", "`material.lambda`", "out of range"],
        ),
        (
            "tiny_spacing",
            with("spacing = 0.1", "spacing = 1e-300"),
            vec![":8:", "`domain.spacing`", "out of range"],
        ),
        (
            "huge_load",
            with("force = [0.0, 0.0, -0.05]", "force = [0.0, 0.0, -1e200]"),
            vec![":14:", "`load[0].force[2]`", "out of range"],
        ),
        (
            "infinite_density",
            with("density = 1000.0", "density = inf"),
            vec![":4:", "`material.density`", "not a finite number"],
        ),
        (
            "tiny_time_step",
            plus("[solve]\nkind = \"dynamic\"\ndt = 1e-320\nduration = 1.0"),
            vec!["`solve.dt`", "out of range"],
        ),
        (
            "huge_displacement_scale",
            plus("[model]\ndisplacement_scale = 1e308"),
            vec!["`model.displacement_scale`", "out of range"],
        ),
        (
            "poisson_a_hair_below_half",
            with(
                "lambda = 5586.0\nmu = 620.0",
                "young = 1800.0\npoisson = 0.4999999999999999",
            ),
            vec![":1:", "`material`", "lambda comes out as"],
        ),
    ]
    .into_iter()
    .collect()
}

#[test]
fn malformed_scenarios_give_one_line_errors() {
    let all = cases();
    assert!(all.len() >= 10, "the table needs at least ten cases");
    let mut failures = Vec::new();
    for (name, text, expect) in &all {
        let dir = tmp(name);
        let file = dir.join(format!("{name}.toml"));
        std::fs::write(&file, text).unwrap();
        let out_dir = dir.join("out");
        let o = Command::new(BIN)
            .arg("simulate")
            .arg(&file)
            .arg("--out")
            .arg(&out_dir)
            .output()
            .unwrap();
        let stderr = String::from_utf8_lossy(&o.stderr).into_owned();
        let code = o.status.code();
        let one_line = stderr.trim_end().lines().count() == 1;
        let mut ok = code == Some(1) && one_line && stderr.starts_with("error: ");
        ok &= stderr.contains(&format!("{name}.toml"));
        ok &= expect.iter().all(|e| stderr.contains(e));
        ok &= !stderr.contains("panicked") && !stderr.contains("RUST_BACKTRACE");
        ok &= !out_dir.exists();
        if !ok {
            failures.push(format!(
                "{name}: exit {code:?}, stderr {stderr:?}, expected {expect:?}"
            ));
        }
    }
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}

#[test]
fn missing_scenario_file_is_an_error() {
    let dir = tmp("missing_file");
    let o = Command::new(BIN)
        .arg("simulate")
        .arg(dir.join("nothing-here.toml"))
        .arg("--out")
        .arg(dir.join("out"))
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{stderr}");
    assert!(
        stderr.contains("nothing-here.toml") && stderr.contains("cannot read"),
        "{stderr}"
    );
}

#[test]
fn the_base_scenario_is_valid() {
    // The table's cases are wrong only by what each changes.
    let dir = tmp("base");
    let file = dir.join("base.toml");
    std::fs::write(&file, BASE).unwrap();
    let o = Command::new(BIN)
        .args(["simulate", "--check"])
        .arg(&file)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
}

#[test]
fn help_explains_every_option_with_units() {
    let o = Command::new(BIN)
        .args(["simulate", "--help"])
        .output()
        .unwrap();
    assert!(o.status.success());
    let help = String::from_utf8_lossy(&o.stdout);
    for needle in [
        "--out",
        "--force",
        "--check",
        "--no-vtk",
        "--no-plots",
        "--quiet",
        "in m",
        "in s",
        "in N",
        "Pa",
    ] {
        assert!(help.contains(needle), "`{needle}` missing from:\n{help}");
    }
}

/// Time steps far from the usual 1 ms (a thousand and a hundred times
/// larger, a thousand times smaller, the tool moving 7 mm per step): each
/// is refused with a one-line
/// error or runs with finite tool forces within the device's maximum,
/// never NaN (the dynamic step is implicit; the force pipeline and its
/// fault check stand behind it).
#[test]
fn unstable_time_steps_are_refused_or_handled_never_nan() {
    let scenario = |dt: f64, duration: f64| {
        format!(
            "{}\n[tool]\nradius = 0.05\npath = [[0.0, 0.2, 0.2, 0.3], [{h}, 0.2, 0.2, 0.16], [{d}, 0.2, 0.2, 0.16]]\n\
             [solve]\nkind = \"dynamic\"\ndt = {dt}\nduration = {d}\noutput_every = {dt}\n",
            BASE,
            h = duration / 2.0,
            d = duration,
        )
    };
    let mut ran = 0;
    for (name, dt, duration) in [
        ("dt_1s", 1.0, 20.0),
        ("dt_100ms", 0.1, 2.0),
        ("dt_1us", 1e-6, 2e-4),
    ] {
        let dir = tmp(name);
        let file = dir.join(format!("{name}.toml"));
        std::fs::write(&file, scenario(dt, duration)).unwrap();
        let out = dir.join("out");
        let o = Command::new(BIN)
            .arg("simulate")
            .arg(&file)
            .arg("--out")
            .arg(&out)
            .args(["--no-vtk", "--no-plots", "--quiet"])
            .output()
            .unwrap();
        let stderr = String::from_utf8_lossy(&o.stderr);
        assert!(!stderr.contains("panicked"), "{name}: {stderr}");
        if !o.status.success() {
            assert_eq!(o.status.code(), Some(1), "{name}: {stderr}");
            assert_eq!(stderr.trim().lines().count(), 1, "{name}: {stderr}");
            continue;
        }
        ran += 1;
        let tool = std::fs::read_to_string(out.join("tool.csv")).unwrap();
        let mut rows = 0;
        let mut touched = false;
        for line in tool.lines().skip(1) {
            let v: Vec<f64> = line.split(',').map(|x| x.parse().unwrap()).collect();
            let f = (v[4] * v[4] + v[5] * v[5] + v[6] * v[6]).sqrt();
            assert!(
                f.is_finite() && f <= 8.9 + 1e-9,
                "{name}: force {f} in `{line}`"
            );
            touched |= v[7] == 1.0;
            rows += 1;
        }
        assert!(rows > 10, "{name}: {rows} rows");
        assert!(touched, "{name}: the tool never touched");
        let probes = std::fs::read_to_string(out.join("probes.csv")).unwrap();
        assert!(
            !probes.contains("NaN") && !probes.contains("inf"),
            "{name}: probes.csv holds a non-finite value"
        );
    }
    eprintln!("{ran} of 3 extreme time steps ran (the others were refused)");
}

/// A spacing whose lattice would not fit the memory available is refused up
/// front, with the estimate, before anything is built (the available memory
/// capped at 100 MB here through `HAPTICELL_MEMORY_LIMIT_MB`: 1 m boxes at
/// 1 cm need about 166 MB of state).
#[test]
fn a_spacing_that_needs_more_memory_than_available_is_refused_with_the_estimate() {
    let d = tmp("memory");
    let text = BASE.replacen(
        "box = { min = [0.0, 0.0, 0.0], max = [0.4, 0.4, 0.2] }\nspacing = 0.1",
        "box = { min = [0.0, 0.0, 0.0], max = [1.0, 1.0, 1.0] }\nspacing = 0.01",
        1,
    );
    assert_ne!(text, BASE);
    let f = d.join("big.toml");
    std::fs::write(&f, &text).unwrap();
    let o = Command::new(BIN)
        .args(["simulate", f.to_str().unwrap(), "--out"])
        .arg(d.join("out"))
        .env("HAPTICELL_MEMORY_LIMIT_MB", "100")
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert_eq!(err.trim().lines().count(), 1, "{err}");
    for want in ["`domain.box`", "1030301 lattice nodes", "164 MB", "100 MB"] {
        assert!(err.contains(want), "missing {want:?} in {err}");
    }
    assert!(!d.join("out").exists(), "nothing is written");
}

/// Runs `hapticell ARGS` and returns its exit status and its own peak
/// resident size (bytes), from `wait4`.
// The child is reaped by `wait4` (which reports its own rusage), not by
// `Child::wait`.
#[allow(clippy::zombie_processes)]
fn run_peak_rss(args: &[&str]) -> (i32, u128) {
    let child = Command::new(BIN)
        .args(args)
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    let mut status = 0;
    // SAFETY: `rusage` is a plain C struct that wait4 fills in; the pid is
    // our own child's, waited for once.
    let mut usage: libc::rusage = unsafe { std::mem::zeroed() };
    let pid = unsafe { libc::wait4(child.id() as i32, &mut status, 0, &mut usage) };
    assert_eq!(pid, child.id() as i32);
    // ru_maxrss is in kilobytes on Linux.
    (status, usage.ru_maxrss as u128 * 1024)
}

/// `simulate --check`'s estimate of a run's peak memory against the peak
/// resident size of the run itself, at three model sizes, with and without
/// VTK files: within 25%.
#[test]
fn the_memory_estimate_follows_the_peak_resident_size() {
    let dir = tmp("memory_estimate");
    let mut report = Vec::new();
    for (h, vtk) in [
        (0.005, true),
        (0.004, true),
        (0.0025, true),
        (0.0025, false),
    ] {
        let text = format!(
            "[material]\nyoung = 1800.0\npoisson = 0.45\nviscosity = 100.0\n\
             [domain]\nbox = {{ min = [0.0, 0.0, 0.0], max = [0.2, 0.2, 0.1] }}\nspacing = {h}\n\
             [[fixed]]\nbox = {{ min = [-1.0, -1.0, -0.001], max = [1.0, 1.0, 0.001] }}\n\
             [[load]]\nforce = [0.0, 0.0, -0.05]\nsphere = {{ center = [0.1, 0.1, 0.1], radius = 0.01 }}\n\
             [solve]\nkind = \"dynamic\"\ndt = 0.001\nduration = 0.003\nmax_iterations = 20\n"
        );
        let file = dir.join(format!("h{h}.toml"));
        std::fs::write(&file, text).unwrap();
        let f = file.to_str().unwrap();
        let mut check = vec!["simulate", "--check", f];
        let out_dir = dir.join(format!("out-{h}-{vtk}"));
        let mut run = vec!["simulate", f, "--out", out_dir.to_str().unwrap(), "-q"];
        if !vtk {
            check.push("--no-vtk");
            run.push("--no-vtk");
        }
        let o = Command::new(BIN).args(&check).output().unwrap();
        let s = String::from_utf8_lossy(&o.stdout).to_string();
        let mb: f64 = s
            .split("about ")
            .nth(1)
            .and_then(|x| x.split_whitespace().next())
            .and_then(|x| x.parse().ok())
            .unwrap_or_else(|| panic!("no estimate in {s}"));
        let (status, peak) = run_peak_rss(&run);
        assert_eq!(status, 0, "{h}");
        let ratio = mb * 1e6 / peak as f64;
        report.push(format!(
            "h {h} vtk {vtk}: estimate {mb} MB, peak {} MB ({ratio:.2})",
            peak / 1_000_000
        ));
        assert!(
            (0.75..=1.25).contains(&ratio),
            "estimate off by more than 25%: {}",
            report.join("; ")
        );
    }
    println!("{}", report.join("\n"));
}

#[test]
fn a_malformed_memory_cap_is_refused() {
    let dir = tmp("bad_cap");
    let file = dir.join("s.toml");
    std::fs::write(&file, BASE).unwrap();
    for bad in ["lots", "-5", "0", "1.5e3"] {
        let o = Command::new(BIN)
            .args(["simulate", "--check"])
            .arg(&file)
            .env("HAPTICELL_MEMORY_LIMIT_MB", bad)
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(1), "{bad}: {err}");
        assert!(
            err.contains("HAPTICELL_MEMORY_LIMIT_MB") && err.trim_end().lines().count() == 1,
            "{bad}: {err}"
        );
    }
}
