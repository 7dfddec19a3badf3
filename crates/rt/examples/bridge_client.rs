//! The reference device bridge: streams a tool path to a running
//! `hapticell run --device udp:ADDR` at 1 kHz over the hapticell device
//! protocol and prints the forces that come back.
//!
//! ```text
//! cargo run -p hapticell-rt --example bridge_client -- [ADDR] [SECONDS] [Z_TOP] [Z_BOTTOM]
//! ```
//!
//! ADDR defaults to 127.0.0.1:47800. The tool moves at the centre of the
//! workspace (x = y = 0) from `Z_TOP` down to `Z_BOTTOM` and back (m),
//! once per second (defaults 0.02 and -0.01). A real bridge replaces the
//! path by the device's measured position and renders the force it gets.

use std::net::SocketAddr;
use std::time::{Duration, Instant};

use hapticell_rt::client::BridgeClient;

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let parse = |i: usize, d: &str| args.get(i).map_or(d.to_string(), |s| s.clone());
    let server: SocketAddr = match parse(0, "127.0.0.1:47800").parse() {
        Ok(a) => a,
        Err(e) => {
            eprintln!("error: bad address: {e}");
            std::process::exit(2);
        }
    };
    let num = |i: usize, d: &str| -> f64 {
        parse(i, d).parse().unwrap_or_else(|_| {
            eprintln!("error: argument {} must be a number", i + 1);
            std::process::exit(2)
        })
    };
    let seconds = num(1, "5");
    let (z_top, z_bottom) = (num(2, "0.02"), num(3, "-0.01"));
    let mut client = match BridgeClient::connect(server) {
        Ok(c) => c,
        Err(e) => {
            eprintln!("error: cannot open a socket: {e}");
            std::process::exit(1);
        }
    };
    let period = Duration::from_micros(1000);
    let t0 = Instant::now();
    let (mut sent, mut received, mut max_f) = (0u64, 0u64, 0.0f64);
    let mut next = t0;
    let mut last_print = t0;
    while t0.elapsed().as_secs_f64() < seconds {
        let t = t0.elapsed().as_secs_f64();
        // A triangle wave between z_top and z_bottom, one cycle per second.
        let phase = t.fract();
        let s = if phase < 0.5 {
            2.0 * phase
        } else {
            2.0 - 2.0 * phase
        };
        let z = z_top + (z_bottom - z_top) * s;
        let vz = if phase < 0.5 { 2.0 } else { -2.0 } * (z_bottom - z_top);
        if client.send_state([0.0, 0.0, z], [0.0, 0.0, vz], 0).is_ok() {
            sent += 1;
        }
        while let Ok(Some(f)) = client.try_recv_force() {
            received += 1;
            let m = f.force_n.iter().map(|x| x * x).sum::<f64>().sqrt();
            max_f = max_f.max(m);
            if last_print.elapsed() > Duration::from_millis(250) {
                println!(
                    "t={t:.2}s z={z:+.4}m force=[{:+.3} {:+.3} {:+.3}]N status={:#x} sent={sent} received={received}",
                    f.force_n[0], f.force_n[1], f.force_n[2], f.status
                );
                last_print = Instant::now();
            }
        }
        next += period;
        let now = Instant::now();
        if next > now {
            std::thread::sleep(next - now);
        }
    }
    println!("done: sent {sent} states, received {received} forces, max |f| = {max_f:.3} N");
}
