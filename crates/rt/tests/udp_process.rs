//! A UDP client PROCESS drives a run through the real socket: forces come
//! back, a garbage packet and a flood of 10,000 packets do not stop the
//! loop, and killing the client brings the force to zero within the
//! documented timeout (silent timeout + ramp-out = 70 ms at the defaults).
//!
//! The client is this test binary re-spawned with `HC_CLIENT_ADDR` set.

use std::io::{BufRead, BufReader};
use std::net::{SocketAddr, UdpSocket};
use std::process::{Command, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

mod common;

use hapticell_rt::client::BridgeClient;
use hapticell_rt::protocol::StatePacket;
use hapticell_rt::runtime;
use hapticell_rt::sim::SpringWall;

/// The child: streams z = -1 cm (1 cm into the wall) at about 1 kHz and
/// prints every 100th force it gets.
#[test]
fn client_child() {
    let Ok(addr) = std::env::var("HC_CLIENT_ADDR") else {
        return; // not a child: nothing to do
    };
    let server: SocketAddr = addr.parse().unwrap();
    let mut c = BridgeClient::connect(server).unwrap();
    let mut got = 0u64;
    let t0 = Instant::now();
    while t0.elapsed() < Duration::from_secs(30) {
        c.send_state([0.0, 0.0, -0.01], [0.0; 3], 0).unwrap();
        while let Some(f) = c.try_recv_force().unwrap() {
            got += 1;
            if got.is_multiple_of(100) {
                println!("FORCE {got} {}", f.force_n[2]);
            }
        }
        std::thread::sleep(Duration::from_micros(900));
    }
}

#[test]
fn udp_client_process_drives_the_loop() {
    if std::env::var("HC_CLIENT_ADDR").is_ok() {
        return;
    }
    let (dev, addr, cfg, csv) = common::udp_run("hc-udp", 60.0);
    let timeout_ticks =
        ((cfg.safety.silent_timeout_s + cfg.safety.ramp_out_s) * cfg.rate_hz).round() as u64;
    let wall = SpringWall::new(0.0, 300.0); // 1 cm deep: 3 N
    let mut run = runtime::start(Box::new(wall), Box::new(dev), cfg).unwrap();
    let ctl = run.control();

    let mut child = Command::new(std::env::current_exe().unwrap())
        .args(["--exact", "client_child", "--nocapture", "--test-threads=1"])
        .env("HC_CLIENT_ADDR", addr.to_string())
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let (tx, rx) = mpsc::channel::<(u64, f64)>();
    let out = child.stdout.take().unwrap();
    std::thread::spawn(move || {
        for line in BufReader::new(out).lines().map_while(Result::ok) {
            let w: Vec<&str> = line.split_whitespace().collect();
            if w.len() == 3 && w[0] == "FORCE" {
                let _ = tx.send((w[1].parse().unwrap(), w[2].parse().unwrap()));
            }
        }
    });
    // Forces come back to the client process: 300 of them, ramped in.
    let wait_for = |n: u64| -> (u64, f64) {
        let t0 = Instant::now();
        loop {
            let (k, f) = rx
                .recv_timeout(Duration::from_secs(20))
                .expect("the client reports forces");
            if k >= n || t0.elapsed() > Duration::from_secs(20) {
                return (k, f);
            }
        }
    };
    let (k, f) = wait_for(300);
    assert!(k >= 300);
    assert!(f > 0.0 && f <= 3.0 + 1e-9, "the wall pushes up: {f}");

    // Garbage and a flood of 10,000 packets from a second address.
    let intruder = UdpSocket::bind("127.0.0.1:0").unwrap();
    intruder.send_to(b"\x00garbage\xff", addr).unwrap();
    let fake = StatePacket {
        seq: 1 << 40,
        timestamp_us: 1 << 40,
        position_m: [0.0, 0.0, -1.0],
        ..StatePacket::default()
    };
    for i in 0..10_000u64 {
        let mut p = fake;
        p.seq += i;
        let _ = intruder.send_to(&p.encode(), addr);
    }
    let ticks_after_flood = ctl.ticks();
    // The loop keeps going and the client keeps getting forces.
    let (k2, f2) = wait_for(k + 300);
    assert!(k2 > k);
    // (Forces that arrived while the flood was being sent count toward
    // the 300, so how many ticks that took depends on the machine's
    // speed: only that the loop went on is checked.)
    assert!(
        ctl.ticks() > ticks_after_flood,
        "ticks {} after the flood at {ticks_after_flood}, forces {k} then {k2}",
        ctl.ticks()
    );
    assert!(
        f2 > 0.0 && f2 <= 3.0 + 1e-9,
        "the flood did not move the tool: {f2}"
    );
    let snap = run.tool();
    assert!(
        snap.force_n[2] > 2.0,
        "in contact at full force: {:?}",
        snap.force_n
    );

    // Kill the client: the force goes to zero within the timeout.
    child.kill().unwrap();
    let kill_ns = hapticell_rt::clock::mono_ns();
    let kill_count = ctl.ticks();
    // Also the slot the schedule was at when the client died: a loop that
    // runs late catches up, so counting from ctl.ticks() alone would charge
    // the watchdog for the loop's own lag; the schedule is wall time.
    let origin = ctl.schedule_origin_ns().unwrap();
    let kill_sched = (kill_ns - origin) / 1_000_000;
    child.wait().unwrap();
    let t0 = Instant::now();
    while ctl.ticks() < kill_count.max(kill_sched) + timeout_ticks + 200
        && t0.elapsed() < Duration::from_secs(10)
    {
        std::thread::sleep(Duration::from_millis(5));
    }
    assert_eq!(run.tool().force_n, [0.0; 3]);
    ctl.stop();
    let (report, _) = run.join().unwrap();
    let text = std::fs::read_to_string(&csv).unwrap();
    let fz: Vec<f64> = text
        .lines()
        .skip(1)
        .map(|l| l.split(',').nth(6).unwrap().parse().unwrap())
        .collect();
    assert_eq!(fz.len() as u64, report.ticks);
    // With skipped slots tick indices fall behind the schedule: then only
    // the (conservative) count is meaningful.
    let kill_tick = if report.skipped_slots == 0 {
        kill_sched.max(kill_count)
    } else {
        kill_count
    };
    let first_zero = (kill_tick as usize..fz.len())
        .find(|&i| fz[i..].iter().all(|&f| f == 0.0))
        .expect("the force reached zero and stayed there");
    let took = first_zero as u64 - kill_tick;
    eprintln!(
        "force zero {took} ticks after the kill (limit {timeout_ticks} + 5); counters {:?}",
        report.device_counters
    );
    assert!(took <= timeout_ticks + 5, "took {took} ticks");
    let c = &report.device_counters;
    assert!(c["foreign"] >= 1, "flood counted: {c:?}");
    assert!(
        c["truncated"] + c["bad_header"] >= 1,
        "garbage counted: {c:?}"
    );
    assert_eq!(c["pairings"], 1);
    assert!(report.watchdog.counts["device_silent"] >= 1);
    std::fs::remove_dir_all(csv.parent().unwrap()).unwrap();
}
