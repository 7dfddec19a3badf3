//! Fuzz target: the UDP device protocol's decoders. What decodes must be
//! a packet of the exact size with finite numbers, and re-encode to the
//! same bytes.
#![no_main]

use hapticell_rt::protocol::{FORCE_LEN, STATE_LEN, decode_force, decode_state};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    if let Ok(p) = decode_state(data) {
        assert_eq!(data.len(), STATE_LEN);
        assert!(
            p.position_m
                .iter()
                .chain(&p.velocity_m_s)
                .all(|x| x.is_finite())
        );
        assert_eq!(&p.encode()[..76], &data[..76]);
    }
    if let Ok(p) = decode_force(data) {
        assert_eq!(data.len(), FORCE_LEN);
        assert!(p.force_n.iter().all(|x| x.is_finite()));
        assert_eq!(&p.encode()[..60], &data[..60]);
    }
});
