//! `docs/hapticell_bridge.h` speaks the same bytes as the Rust protocol:
//! a C program built against it encodes a state packet that Rust decodes,
//! and decodes a force packet that Rust encoded. Skipped (with a note) if
//! no C compiler is installed.

use std::process::Command;

use hapticell_rt::protocol::{ForcePacket, StatePacket, decode_state};

fn hex(b: &[u8]) -> String {
    b.iter().map(|x| format!("{x:02x}")).collect()
}

#[test]
fn c_header_matches_the_rust_protocol() {
    let header = concat!(env!("CARGO_MANIFEST_DIR"), "/../../docs/hapticell_bridge.h");
    let dir = std::env::temp_dir().join(format!("hc-cheader-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let src = dir.join("t.c");
    std::fs::write(
        &src,
        format!(
            r#"#include "{header}"
#include <stdio.h>
#include <stdlib.h>
int main(int argc, char **argv) {{
    hc_state s = {{0}};
    s.seq = 0x0102030405060708ull; s.timestamp_us = 123456789ull;
    s.position_m[0] = 0.5; s.position_m[1] = -0.25; s.position_m[2] = 1e-3;
    s.velocity_m_s[0] = 1.0; s.velocity_m_s[1] = 2.0; s.velocity_m_s[2] = -3.5;
    s.buttons = 5;
    uint8_t out[HC_STATE_LEN];
    hc_encode_state(&s, out);
    for (unsigned i = 0; i < HC_STATE_LEN; i++) printf("%02x", out[i]);
    printf("\n");
    const char *h = argv[1];
    uint8_t in[HC_FORCE_LEN];
    for (unsigned i = 0; i < HC_FORCE_LEN; i++) {{ char b[3] = {{h[2*i], h[2*i+1], 0}}; in[i] = (uint8_t)strtoul(b, 0, 16); }}
    hc_force f;
    int rc = hc_decode_force(in, HC_FORCE_LEN, &f);
    printf("%d %llu %llu %llu %.17g %.17g %.17g %u\n", rc, (unsigned long long)f.seq,
           (unsigned long long)f.timestamp_us, (unsigned long long)f.echo_seq,
           f.force_n[0], f.force_n[1], f.force_n[2], f.status);
    printf("%d %d\n", hc_decode_force(in, 63, &f), (in[0] = 'X', hc_decode_force(in, 64, &f)));
    return 0;
}}
"#
        ),
    )
    .unwrap();
    let exe = dir.join("t");
    let built = Command::new("cc")
        .args(["-std=c99", "-Wall", "-Werror", "-o"])
        .arg(&exe)
        .arg(&src)
        .status();
    match built {
        Ok(s) if s.success() => {}
        Ok(s) => panic!("the header does not compile cleanly: {s}"),
        Err(e) => {
            eprintln!("note: no C compiler ({e}); skipping the C header check");
            return;
        }
    }
    let force = ForcePacket {
        seq: 77,
        timestamp_us: 987654321,
        echo_seq: 76,
        force_n: [0.125, -1.5, 3.0],
        status: 9,
    };
    let out = Command::new(&exe)
        .arg(hex(&force.encode()))
        .output()
        .unwrap();
    assert!(out.status.success());
    let text = String::from_utf8(out.stdout).unwrap();
    let lines: Vec<&str> = text.lines().collect();
    let want = StatePacket {
        seq: 0x0102030405060708,
        timestamp_us: 123456789,
        position_m: [0.5, -0.25, 1e-3],
        velocity_m_s: [1.0, 2.0, -3.5],
        buttons: 5,
    };
    assert_eq!(lines[0], hex(&want.encode()), "C encodes the same bytes");
    let bytes: Vec<u8> = (0..80)
        .map(|i| u8::from_str_radix(&lines[0][2 * i..2 * i + 2], 16).unwrap())
        .collect();
    assert_eq!(decode_state(&bytes), Ok(want));
    assert_eq!(lines[1], "0 77 987654321 76 0.125 -1.5 3 9");
    assert_eq!(lines[2], "-1 -2", "wrong length and wrong magic refused");
    std::fs::remove_dir_all(&dir).unwrap();
}
