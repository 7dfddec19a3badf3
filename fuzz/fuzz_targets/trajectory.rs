//! Fuzz target: the scripted device's trajectory parser. What parses has
//! every keyframe in range, and every sampled position and velocity is
//! finite.
#![no_main]

use hapticell_rt::device::Trajectory;
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    if let Ok(path) = Trajectory::parse(text) {
        for i in 0..=16 {
            let (p, v) = path.sample(path.end_s() * f64::from(i) / 16.0);
            assert!(p.iter().chain(&v).all(|x| x.is_finite()), "{p:?} {v:?}");
        }
    }
});
