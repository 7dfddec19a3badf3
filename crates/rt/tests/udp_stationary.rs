//! A bridge that presses the tissue as a hand does and holds still, over
//! the real UDP socket, with the two loops: once in contact, the contact
//! never drops for a tick (a one-tick loss of contact is a buzz in the
//! hand), and the rendered force never changes by more than the rate
//! limit's step in a tick.

mod common;

use std::time::{Duration, Instant};

use hapticell_rt::client::BridgeClient;
use hapticell_rt::runtime;
use hapticell_rt::two_loop::{TwoLoopConfig, TwoLoopSim};

#[test]
fn a_still_pressing_tool_keeps_its_contact_every_tick() {
    let (scene, top) = common::pressed_block();
    let dt = 1e-3;
    let sim = TwoLoopSim::start(scene, "block", TwoLoopConfig::default(), dt).unwrap();
    let (dev, addr, cfg, csv) = common::udp_run("hc-udp-still", 3.0);
    let max_step_n = cfg.safety.max_step_n(dt);
    let run = runtime::start(Box::new(sim), Box::new(dev), cfg).unwrap();
    // The bridge, as a hand: from 2 mm above first contact to 3 mm into
    // the top in 0.3 s, then still, at about 1 kHz.
    let bridge = std::thread::spawn(move || {
        let mut c = BridgeClient::connect(addr).unwrap();
        let t0 = Instant::now();
        while t0.elapsed() < Duration::from_millis(3200) {
            let s = (t0.elapsed().as_secs_f64() / 0.3).min(1.0);
            let z = top[2] + 0.002 - 0.005 * s;
            c.send_state([top[0], top[1], z], [0.0; 3], 0).unwrap();
            while c.try_recv_force().unwrap().is_some() {}
            std::thread::sleep(Duration::from_micros(900));
        }
    });
    let (report, _) = run.join().unwrap();
    bridge.join().unwrap();
    let text = std::fs::read_to_string(&csv).unwrap();
    let rows: Vec<(f64, [f64; 3], bool)> = text
        .lines()
        .skip(1)
        .map(|l| {
            let v: Vec<f64> = l.split(',').map(|x| x.parse().unwrap()).collect();
            (v[0], [v[4], v[5], v[6]], v[7] != 0.0)
        })
        .collect();
    assert!(
        rows.len() > 2000,
        "{} rows, {} ticks",
        rows.len(),
        report.ticks
    );
    let first = rows.iter().position(|r| r.2).expect("the tool touches");
    let lost: Vec<f64> = rows[first..].iter().filter(|r| !r.2).map(|r| r.0).collect();
    assert!(
        lost.is_empty(),
        "contact lost at t = {lost:?} s while the tool was still"
    );
    let worst = rows
        .windows(2)
        .map(|w| {
            (0..3)
                .map(|a| (w[1].1[a] - w[0].1[a]).abs())
                .fold(0.0, f64::max)
        })
        .fold(0.0, f64::max);
    assert!(
        worst <= max_step_n + 1e-12,
        "a step of {worst} N against the limit {max_step_n} N"
    );
    assert!(rows.last().unwrap().1[2] > 0.01, "the tissue pushes back");
    let _ = std::fs::remove_dir_all(csv.parent().unwrap());
}
