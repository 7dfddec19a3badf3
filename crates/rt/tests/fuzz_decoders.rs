//! Property tests of the readers of untrusted input (bounded, inside
//! `cargo test`): the UDP packet decoders, the recording reader and the
//! trajectory parser never panic, and what they accept round-trips.

use hapticell_rt::device::Trajectory;
use hapticell_rt::protocol::{self, ForcePacket, StatePacket, decode_force, decode_state};
use hapticell_rt::record::{Recording, decode_record, encode_record};
use hapticell_rt::safety::TickInput;
use proptest::prelude::*;

fn finite() -> impl Strategy<Value = f64> {
    -1e6..1e6f64
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(256))]

    #[test]
    fn any_bytes_decode_without_panic(b in proptest::collection::vec(any::<u8>(), 0..300)) {
        let s = decode_state(&b);
        let f = decode_force(&b);
        if s.is_ok() { prop_assert_eq!(b.len(), protocol::STATE_LEN); }
        if f.is_ok() { prop_assert_eq!(b.len(), protocol::FORCE_LEN); }
    }

    #[test]
    fn valid_header_random_body(body in proptest::collection::vec(any::<u8>(), 72)) {
        let mut b = StatePacket::default().encode().to_vec();
        b[8..].copy_from_slice(&body);
        if let Ok(p) = decode_state(&b) {
            prop_assert!(p.position_m.iter().chain(&p.velocity_m_s).all(|x| x.is_finite()));
            prop_assert_eq!(p.encode()[..76].to_vec(), b[..76].to_vec());
        }
    }

    #[test]
    fn packets_round_trip(seq in any::<u64>(), ts in any::<u64>(),
                          p in proptest::array::uniform3(finite()),
                          v in proptest::array::uniform3(finite()), buttons in any::<u32>()) {
        let s = StatePacket { seq, timestamp_us: ts, position_m: p, velocity_m_s: v, buttons };
        prop_assert_eq!(decode_state(&s.encode()), Ok(s));
        let f = ForcePacket { seq, timestamp_us: ts, echo_seq: seq ^ 1, force_n: p, status: buttons };
        prop_assert_eq!(decode_force(&f.encode()), Ok(f));
    }

    #[test]
    fn records_round_trip_and_detect_flips(tick in any::<u64>(),
                                           p in proptest::array::uniform3(finite()),
                                           flags in 0u32..8, byte in 0usize..64, bit in 0u8..8) {
        let mut input = TickInput { tick, flags, ..TickInput::default() };
        input.device.position_m = p;
        let mut r = encode_record(&input);
        prop_assert_eq!(decode_record(&r), Some(input));
        r[byte] ^= 1 << bit;
        // A single flipped bit is always caught by the check (FNV-1a's low
        // 16 bits change for any one-bit change of the input).
        prop_assert!(decode_record(&r).is_none_or(|d| d != input));
    }

    #[test]
    fn trajectory_parser_never_panics(text in "[0-9t,.#xyz\n -]{0,200}") {
        let _ = Trajectory::parse(&text);
    }

    /// Keyframes with coordinates and times of any magnitude: refused, or
    /// accepted with every sampled position and velocity finite (no
    /// infinity reaches force.csv from a path).
    #[test]
    fn trajectories_of_any_magnitude_are_refused_or_sample_finite(
        keys in proptest::collection::vec(
            (0usize..4, -320i32..309, 1.0f64..10.0, any::<bool>()), 1..6),
        t in 0.0f64..10.0,
    ) {
        let mut rows = [[0.0, 0.0, 0.0, 0.1], [1.0, 0.0, 0.0, 0.0], [2.0, 0.01, 0.0, 0.0]];
        for (col, exp, mant, neg) in keys {
            let x = mant * 10f64.powi(exp) * if neg { -1.0 } else { 1.0 };
            rows[(exp.unsigned_abs() as usize) % 3][col] = x;
        }
        let text: String = rows
            .iter()
            .map(|r| format!("{:e},{:e},{:e},{:e}\n", r[0], r[1], r[2], r[3]))
            .collect();
        if let Ok(path) = Trajectory::parse(&text) {
            let (p, v) = path.sample(t * path.end_s().max(1e-9) / 10.0);
            prop_assert!(p.iter().chain(&v).all(|x| x.is_finite()), "{text}: {p:?} {v:?}");
        }
    }
}

#[test]
fn recording_reader_survives_random_files() {
    let dir = std::env::temp_dir().join(format!("hc-fuzzrec-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let p = dir.join("r.hcrec");
    let mut x = 0x2545_F491_4F6C_DD1Du64;
    for len in [0usize, 7, 8, 127, 128, 129, 191, 192, 500, 4096] {
        for magic in [false, true] {
            let mut b: Vec<u8> = (0..len)
                .map(|_| {
                    x ^= x << 13;
                    x ^= x >> 7;
                    x ^= x << 17;
                    x as u8
                })
                .collect();
            if magic && len >= 8 {
                b[..8].copy_from_slice(b"HCRECORD");
            }
            std::fs::write(&p, &b).unwrap();
            let _ = Recording::read(&p); // an error or a (short) recording, never a panic
        }
    }
    std::fs::remove_dir_all(&dir).unwrap();
}
