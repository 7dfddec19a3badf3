//! `hapticell bench` as users script it: `--quick --json` prints exactly one
//! JSON object with its documented keys, and bad options fail in one line.
//! No speed is asserted here (the machine is shared); the numbers only have
//! to be there and make sense.

use std::process::{Command, Output};

fn hapticell(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_hapticell"))
        .args(args)
        .output()
        .expect("run hapticell")
}

fn positive(v: &serde_json::Value, what: &str) -> f64 {
    let x = v
        .as_f64()
        .unwrap_or_else(|| panic!("{what} is not a number: {v}"));
    assert!(x.is_finite() && x > 0.0, "{what} = {x}");
    x
}

#[test]
fn quick_json_has_every_case() {
    let dir = std::env::temp_dir().join(format!("hapticell-bench-cli-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let png = dir.join("scaling.png");
    let out = hapticell(&[
        "bench",
        "--quick",
        "--json",
        "--plot",
        png.to_str().unwrap(),
    ]);
    assert!(
        out.status.success(),
        "stderr: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let stdout = String::from_utf8(out.stdout).unwrap();
    let mut it = serde_json::Deserializer::from_str(&stdout).into_iter::<serde_json::Value>();
    let v = it.next().expect("a JSON value").expect("valid JSON");
    assert!(it.next().is_none(), "more than one JSON value: {stdout}");

    let sweep = v["sweep"].as_array().expect("sweep rows");
    for threads in [1, 2] {
        let row = sweep
            .iter()
            .find(|r| r["kernel"] == "reference" && r["threads"] == threads)
            .unwrap_or_else(|| panic!("no reference row on {threads} threads: {sweep:?}"));
        assert_eq!(row["nodes"], 16 * 16 * 8);
        positive(&row["node_sweeps_per_s"], "node_sweeps_per_s");
        // The split sweep computes the same numbers as the single one.
        assert_eq!(row["max_diff_to_reference_m"], 0.0, "{row}");
    }
    assert!(
        sweep
            .iter()
            .any(|r| r["kernel"] == "fast" && r["threads"] == 2),
        "no fast row on 2 threads: {sweep:?}"
    );
    let peak = &v["fma_peak"];
    let (one, two) = (
        positive(&peak["multiply_adds_per_s_1_thread"], "peak 1 thread"),
        positive(&peak["multiply_adds_per_s_2_threads"], "peak 2 threads"),
    );
    let peak_on = |threads: f64| if threads > 1.0 { two } else { one };
    // The peak names the level it ran at, with that level's lanes, and has
    // a 1-thread figure for every level this CPU has (the best one among
    // them).
    let lanes = match peak["simd"].as_str().expect("fma_peak.simd") {
        "avx512" => 16,
        "avx2" => 8,
        "baseline" => 4,
        other => panic!("unknown SIMD level {other}"),
    };
    assert_eq!(peak["lanes"], lanes, "{peak}");
    let by_level = peak["multiply_adds_per_s_1_thread_by_level"]
        .as_object()
        .expect("fma_peak.multiply_adds_per_s_1_thread_by_level");
    assert!(by_level.contains_key("baseline"), "{peak}");
    for (name, r) in by_level {
        positive(r, name);
    }
    for row in sweep {
        let d = row["max_diff_to_reference_m"].as_f64().unwrap();
        assert!(d < 1e-9, "kernel {} differs by {d} m", row["kernel"]);
        // The roofline: useful multiply-adds per node (an interior hex
        // template has 153 nonzero coefficients of 243; boundary cells
        // fewer) and the fraction of the peak on the row's threads,
        // computed from the numbers this JSON reports (arithmetic, not a
        // comparison of two timings).
        let m = positive(&row["multiply_adds_per_node"], "multiply_adds_per_node");
        assert!((20.0..=153.0).contains(&m), "{row}");
        let frac = positive(&row["fraction_of_fma_peak"], "fraction_of_fma_peak");
        let rate = positive(&row["node_sweeps_per_s"], "node_sweeps_per_s");
        let threads = positive(&row["threads"], "threads");
        let want = rate * m / peak_on(threads);
        assert!(
            (frac - want).abs() <= 1e-9 * want,
            "fraction {frac} against rate x multiply-adds / peak = {want}: {row}"
        );
    }

    let liver = &v["liver"];
    assert!(liver["nodes"].as_u64().unwrap() > 100);
    // The tick's operator work: a dynamic CG tick runs the step's bias,
    // the starting residual and one operator apply per iteration, and at
    // the peak that work takes less than the step took.
    let passes = positive(&liver["operator_passes_per_tick"], "passes per tick");
    assert!((1.0..=40.0).contains(&passes), "{passes} passes per tick");
    let madds = positive(&liver["multiply_adds_per_pass"], "multiply_adds_per_pass");
    // The operator bound is those passes at the peak on the case's
    // threads, and its fraction is of the step stage's median: both
    // recomputed from the JSON's own numbers.
    let bound = positive(&liver["operator_bound_us"], "operator_bound_us");
    let threads = positive(&liver["threads"], "liver threads");
    let want = passes * madds / peak_on(threads) * 1e6;
    assert!(
        (bound - want).abs() <= 1e-9 * want,
        "operator bound {bound} us against {want} us"
    );
    let frac = positive(
        &liver["operator_bound_fraction_of_step_p50"],
        "operator bound fraction",
    );
    let step_p50 = positive(&liver["stages_us"]["step"]["p50"], "step p50");
    assert!(
        (frac - bound / step_p50).abs() <= 1e-9 * frac,
        "fraction {frac} against {bound} / {step_p50}"
    );
    // Every cell is in one run-length bin.
    let bins = liver["cells_by_run_length"]
        .as_object()
        .expect("cells_by_run_length");
    assert_eq!(bins.len(), 6, "{bins:?}");
    let total: f64 = bins.values().map(|v| v.as_f64().unwrap()).sum();
    assert!(
        (total - 1.0).abs() < 1e-9,
        "run-length shares sum to {total}"
    );
    let c = &liver["compute_us"];
    let (p50, p99, max) = (
        positive(&c["p50"], "p50"),
        positive(&c["p99"], "p99"),
        positive(&c["max"], "max"),
    );
    assert!(p50 <= p99 && p99 <= max, "{c}");
    // Each stage of the tick from the scene's own timers: there, ordered,
    // non-negative, and together inside the tick (means are exact and add
    // up; the stage timers and the tick's timer read the same clock).
    let st = &liver["stages_us"];
    let mut mean_sum = 0.0;
    for name in ["read", "collide", "step", "react", "render"] {
        let p = &st[name];
        let q = |k: &str| {
            p[k].as_f64()
                .unwrap_or_else(|| panic!("stages_us.{name}.{k}: {st}"))
        };
        assert!(
            0.0 <= q("p50") && q("p50") <= q("p99") && q("p99") <= q("max"),
            "{name}: {p}"
        );
        assert!(q("max") <= max, "{name} max above the tick's: {p} vs {c}");
        mean_sum += q("mean");
    }
    let mean = positive(&c["mean"], "mean");
    assert!(
        mean_sum <= mean * (1.0 + 1e-9),
        "stages {mean_sum} us > tick {mean} us"
    );
    positive(&st["step"]["max"], "stages_us.step.max");
    // The quick liver is small: the step load converges within the limit.
    let k = liver["residual_ticks"].as_u64().expect("residual_ticks");
    assert!((1..=200).contains(&k), "{k}");
    // The multigrid tick timed on 1 thread and on the case's threads.
    let mg = &liver["multigrid"];
    positive(&mg["tick_us"]["p50"], "multigrid.tick_us.p50");
    assert_eq!(mg["tick_us_threads"]["threads"], liver["threads"]);
    positive(
        &mg["tick_us_threads"]["p50"],
        "multigrid.tick_us_threads.p50",
    );

    let scaling = v["scaling"].as_array().expect("scaling rows");
    for (kernel, threads) in [("fast", 1), ("fast", 2), ("reference", 1)] {
        let sizes: Vec<u64> = scaling
            .iter()
            .filter(|r| r["kernel"] == kernel && r["threads"] == threads)
            .map(|r| {
                positive(&r["tick_ms"], "tick_ms");
                r["nodes"].as_u64().unwrap()
            })
            .collect();
        assert!(sizes.len() >= 2, "{kernel} x {threads}: {scaling:?}");
        assert!(sizes.windows(2).all(|w| w[0] < w[1]), "{sizes:?}");
    }
    let bytes = std::fs::read(&png).expect("the scaling plot");
    assert_eq!(&bytes[1..4], b"PNG");

    let m = &v["memory"];
    let nodes = m["nodes"].as_u64().unwrap();
    assert!((5_000..=20_000).contains(&nodes), "{nodes}");
    let peak = positive(&v["peak_rss_mb"], "peak_rss_mb");
    assert_eq!(Some(peak), m["vm_hwm_mb"].as_f64());
    assert!(peak < 1000.0, "{peak} MB for {nodes} nodes");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn only_and_table() {
    let out = hapticell(&["bench", "--quick", "--only", "sweep"]);
    assert!(out.status.success());
    let s = String::from_utf8(out.stdout).unwrap();
    assert!(s.contains("M node-sweeps/s"), "{s}");
    assert!(!s.contains("memory:"), "{s}");
    // The liver table has its per-stage line, stages in tick order.
    let out = hapticell(&["bench", "--quick", "--only", "liver"]);
    assert!(out.status.success());
    let s = String::from_utf8(out.stdout).unwrap();
    let line = s
        .lines()
        .find(|l| l.contains("tick stages us (p50 / p99):"))
        .unwrap_or_else(|| panic!("no stage line: {s}"));
    let at = |w: &str| line.find(w).unwrap_or_else(|| panic!("{w}: {line}"));
    assert!(at(" read ") < at(" collide ") && at(" collide ") < at(" step "));
    assert!(at(" step ") < at(" react ") && at(" react ") < at(" render "));
}

#[test]
fn bad_options_fail_in_one_line() {
    for args in [
        &["bench", "--repeats", "0"][..],
        &["bench", "--only", "nonsense"],
        &["bench", "--plot", "x.jpg"],
        &["bench", "--scenario", "no/such/file.toml"],
    ] {
        let out = hapticell(args);
        assert!(!out.status.success(), "{args:?}");
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(!err.contains("panicked"), "{args:?}: {err}");
        assert!(err.starts_with("error"), "{args:?}: {err}");
    }
}

/// The 1 kHz bench scenarios load and reach 50,000 nodes (`[domain] scale`
/// and `builtin`), and the two extensions refuse misuse in one line.
#[test]
fn bench_scenarios_have_50000_nodes() {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    let mut names = vec!["phantom-1khz.toml"];
    if hapticell_testkit::shared_data("liver-smooth.obj").is_some() {
        names.push("liver-smooth-1khz.toml");
    }
    for name in names {
        let p = root.join("scenarios/bench").join(name);
        let out = hapticell(&["simulate", "--check", p.to_str().unwrap()]);
        let s = String::from_utf8_lossy(&out.stdout);
        assert!(
            out.status.success(),
            "{name}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        // "...: ok (N nodes, M cells)"
        let nodes: u64 = s
            .split('(')
            .nth(1)
            .and_then(|x| x.split_whitespace().next())
            .and_then(|x| x.parse().ok())
            .unwrap_or_else(|| panic!("{name}: {s}"));
        assert!(nodes >= 50_000, "{name}: {nodes} nodes");
    }
    let dir = std::env::temp_dir().join(format!("hapticell-bench-sc-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    for (text, want) in [
        (
            "[domain]\nbox = { min = [0.0, 0.0, 0.0], max = [0.1, 0.1, 0.1] }\nscale = 2.0\nspacing = 0.05\n",
            "`scale` applies to a `mesh`",
        ),
        (
            "[domain]\nbuiltin = \"heart\"\nspacing = 0.02\n",
            "unknown built-in model",
        ),
    ] {
        let p = dir.join("bad.toml");
        std::fs::write(
            &p,
            format!("[material]\nyoung = 1800.0\npoisson = 0.45\n{text}"),
        )
        .unwrap();
        let out = hapticell(&["simulate", "--check", p.to_str().unwrap()]);
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success());
        assert!(err.contains(want) && err.lines().count() == 1, "{err}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}
