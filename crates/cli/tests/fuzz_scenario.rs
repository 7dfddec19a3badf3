//! Bounded fuzzing of the scenario parser and checker (the binary's
//! `scenario` module, included here by path), inside `cargo test`; the
//! deeper run is the `scenario` target in `fuzz/` (`docs/fuzzing.md`).
//! Arbitrary text, scenarios made of the format's own keys and values,
//! and mutations of a valid scenario all parse or fail with one error line
//! (file, line, key), never a panic; small ones that parse are built into
//! a network too.

#![allow(dead_code, unused_imports)]

#[path = "../src/scenario/mod.rs"]
mod scenario;

use std::path::Path;

use proptest::prelude::*;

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

[tool]
radius = 0.05
path = [[0.0, 0.2, 0.2, 0.3], [0.01, 0.2, 0.2, 0.2]]

[solve]
kind = "dynamic"
dt = 0.001
duration = 0.01

[[probe]]
name = "p1"
at = [0.2, 0.2, 0.2]
"#;

const VALUES: &[&str] = &[
    "0.0",
    "-1.0",
    "1e308",
    "-1e308",
    "nan",
    "inf",
    "-inf",
    "0",
    "1",
    "-0.0",
    "1e-320",
    "18446744073709551616",
    "\"x\"",
    "[]",
    "[0.0]",
    "[0.0, 0.0, 0.0]",
    "[nan, 0.0, 0.0]",
    "{}",
    "{ min = [0.0, 0.0, 0.0], max = [0.0, 0.0, 0.0] }",
    "true",
    "\"static\"",
    "\"dynamic\"",
    "\"hex\"",
    "\"fd\"",
    "[[0.0, 0.0, 0.0, 0.0]]",
    "1e-9",
    "1e9",
    "1e300",
    "-1e300",
    "1e16",
    "1e-16",
    "0.4999999999999999",
    "4.9e-324",
];

fn parse(text: &str) -> Result<(), TestCaseError> {
    match scenario::Scenario::parse(Path::new("fuzz.toml"), text.to_string()) {
        Err(e) => {
            let s = e.to_string();
            prop_assert!(!s.contains('\n'), "multi-line error: {s}");
            prop_assert!(s.contains("fuzz.toml"), "error names no file: {s}");
        }
        Ok(sc) => {
            // What was accepted is in range, derived constants included,
            // so nothing the engine forms from it overflows.
            let m = &sc.material;
            for v in [
                m.lambda_pa,
                m.mu_pa,
                m.p_wave_modulus_pa(),
                m.viscous_lambda_pa_s(),
                m.viscous_mu_pa_s(),
                m.density_kg_m3,
                sc.spacing_m,
            ] {
                prop_assert!(
                    v.is_finite() && v.abs() <= scenario::MAX_MAGNITUDE,
                    "accepted {v}"
                );
            }
            if let scenario::Domain::Box { cubes, .. } = &sc.domain
                && cubes
                    .iter()
                    .try_fold(1usize, |a, &c| a.checked_mul(c))
                    .is_some_and(|n| n <= 4096)
                && let Err(e) = scenario::build::Model::build(&sc)
            {
                prop_assert!(!e.to_string().contains('\n'), "multi-line error: {e}");
            }
        }
    }
    Ok(())
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 1024, failure_persistence: None, ..ProptestConfig::default() })]

    #[test]
    fn arbitrary_text_never_panics(text in "\\PC{0,300}") {
        parse(&text)?;
    }

    /// Each value of the base replaced by a hostile one.
    #[test]
    fn hostile_values_are_refused_or_accepted_cleanly(
        edits in proptest::collection::vec((any::<usize>(), 0usize..VALUES.len()), 1..4),
    ) {
        let mut lines: Vec<String> = BASE.lines().map(String::from).collect();
        for (at, v) in edits {
            let i = at % lines.len();
            if let Some(eq) = lines[i].find(" = ") {
                let key = lines[i][..eq].to_string();
                lines[i] = format!("{key} = {}", VALUES[v]);
            }
        }
        parse(&lines.join("\n"))?;
    }

    /// Each number of the base replaced by one of any magnitude f64 has:
    /// refused naming its key, or accepted within range.
    #[test]
    fn numbers_of_any_magnitude_are_refused_or_in_range(
        at in any::<usize>(),
        exp in -324i32..309,
        mant in 1.0f64..10.0,
        negative in any::<bool>(),
    ) {
        let x = mant * 10f64.powi(exp) * if negative { -1.0 } else { 1.0 };
        let numbers: Vec<usize> = BASE.match_indices(|c: char| c.is_ascii_digit()).map(|(i, _)| i).collect();
        let mut b = BASE.to_string();
        // The number around a digit: from the start of its token to its end.
        let i = numbers[at % numbers.len()];
        let start = b[..i].rfind(|c: char| " [,=".contains(c)).map_or(0, |p| p + 1);
        let end = i + b[i..].find(|c: char| " ],\n".contains(c)).unwrap_or(b.len() - i);
        b.replace_range(start..end, &format!("{x:e}"));
        parse(&b)?;
    }

    /// Bytes of the base cut, repeated or replaced.
    #[test]
    fn mutated_scenarios_never_panic(
        edits in proptest::collection::vec((any::<usize>(), any::<usize>(), 0u8..3, "[\\[\\]{}=,.\"a-z0-9 \n-]{0,8}"), 1..4),
    ) {
        let mut b = BASE.to_string();
        for (at, len, op, piece) in edits {
            let mut i = at % b.len();
            while !b.is_char_boundary(i) { i -= 1; }
            let mut e = (i + len % 24).min(b.len());
            while !b.is_char_boundary(e) { e -= 1; }
            match op {
                0 => b.replace_range(i..e, ""),
                1 => { let p = b[i..e].to_string(); b.insert_str(i, &p) }
                _ => b.replace_range(i..e, &piece),
            }
        }
        parse(&b)?;
    }
}

#[test]
fn the_base_parses_and_builds() {
    let sc = scenario::Scenario::parse(Path::new("fuzz.toml"), BASE.to_string()).unwrap();
    scenario::build::Model::build(&sc).unwrap();
}
