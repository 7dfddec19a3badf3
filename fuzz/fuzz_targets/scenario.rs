//! Fuzz target: the scenario parser and checker of `hapticell simulate`
//! (the binary's `scenario` module, included by path), and the model
//! build for scenarios small enough to build in a moment.
#![no_main]
#![allow(dead_code, unused_imports)]

#[path = "../../crates/cli/src/scenario/mod.rs"]
mod scenario;

use std::path::Path;

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    let Ok(sc) = scenario::Scenario::parse(Path::new("fuzz.toml"), text.to_string()) else {
        return;
    };
    if let scenario::Domain::Box { cubes, .. } = &sc.domain
        && cubes
            .iter()
            .try_fold(1usize, |a, &c| a.checked_mul(c))
            .is_some_and(|n| n <= 4096)
    {
        let _ = scenario::build::Model::build(&sc);
    }
});
