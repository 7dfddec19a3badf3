//! Network faults on the UDP device, one case per row: each hostile
//! datagram is ignored (the device state does not move) and counted under
//! its own counter; only the paired peer is heard; the default bind is
//! loopback. The last test runs a flood through the real haptic loop and
//! reads the counters from the run's report.

use std::net::{SocketAddr, UdpSocket};
use std::time::{Duration, Instant};

use hapticell_rt::clock::{PinPolicy, RtPolicy};
use hapticell_rt::device::{
    Device, DeviceOutput, DeviceSample, TickClock, UdpConfig, UdpCounters, UdpDevice,
};
use hapticell_rt::protocol::{self, ForcePacket, StatePacket, decode_force};
use hapticell_rt::runtime::{self, RunConfig};
use hapticell_rt::sim::SpringWall;

fn dev() -> UdpDevice {
    UdpDevice::bind(UdpConfig {
        bind: "127.0.0.1:0".parse().unwrap(),
        ..UdpConfig::default()
    })
    .unwrap()
}

fn clock(now_ns: u64) -> TickClock {
    TickClock {
        tick: 0,
        t_s: 0.0,
        now_ns,
    }
}

fn state(seq: u64, ts_us: u64, z: f64) -> [u8; protocol::STATE_LEN] {
    StatePacket {
        seq,
        timestamp_us: ts_us,
        position_m: [0.0, 0.0, z],
        ..StatePacket::default()
    }
    .encode()
}

/// Reads (as the haptic tick does) until `n` more datagrams arrived.
fn pump(d: &mut UdpDevice, n: u64, now_ns: u64) -> DeviceSample {
    let want = d.udp_counters().datagrams + n;
    let t0 = Instant::now();
    loop {
        let s = d.read(&clock(now_ns));
        if d.udp_counters().datagrams >= want {
            return s;
        }
        assert!(t0.elapsed() < Duration::from_secs(10), "datagrams lost");
    }
}

/// A device paired with `peer` at z = 0.01 (seq 10, t = 10 ms).
fn paired() -> (UdpDevice, SocketAddr, UdpSocket) {
    let mut d = dev();
    let addr = d.local_addr().unwrap();
    let peer = UdpSocket::bind("127.0.0.1:0").unwrap();
    peer.send_to(&state(10, 10_000, 0.01), addr).unwrap();
    let s = pump(&mut d, 1, 1_000_000);
    assert_eq!(s.input.position_m[2], 0.01);
    (d, addr, peer)
}

/// The counters that count rejections, by name.
fn rejected(c: &UdpCounters) -> [(&'static str, u64); 7] {
    [
        ("truncated", c.truncated),
        ("oversized", c.oversized),
        ("bad_header", c.bad_header),
        ("non_finite", c.non_finite),
        ("duplicate", c.duplicate),
        ("stale", c.stale),
        ("foreign", c.foreign),
    ]
}

#[test]
fn every_hostile_datagram_is_ignored_and_counted() {
    let good = state(11, 11_000, 0.5);
    let with = |at: usize, bytes: &[u8]| {
        let mut b = good.to_vec();
        b[at..at + bytes.len()].copy_from_slice(bytes);
        b
    };
    // (case, datagrams from the peer, counter that must count each one)
    let cases: Vec<(&str, Vec<Vec<u8>>, &str)> = vec![
        ("empty", vec![vec![]], "truncated"),
        ("one byte", vec![vec![b'H']], "truncated"),
        ("truncated by one", vec![good[..79].to_vec()], "truncated"),
        ("header only", vec![good[..8].to_vec()], "truncated"),
        (
            "a force packet",
            vec![ForcePacket::default().encode().to_vec()],
            "truncated",
        ),
        (
            "oversized by one",
            vec![[&good[..], &[0]].concat()],
            "oversized",
        ),
        (
            "oversized 1500",
            vec![[&good[..], &[0u8; 1420][..]].concat()],
            "oversized",
        ),
        // Larger than the device's read buffer (2 KiB): the kernel cuts it
        // to the buffer, still too long for a packet.
        ("oversized 60000", vec![vec![0x55; 60_000]], "oversized"),
        ("wrong magic", vec![with(0, b"XCEL")], "bad_header"),
        (
            "wrong version",
            vec![with(4, &2u16.to_le_bytes())],
            "bad_header",
        ),
        (
            "wrong kind",
            vec![with(6, &protocol::KIND_FORCE.to_le_bytes())],
            "bad_header",
        ),
        (
            "NaN position",
            vec![with(24, &f64::NAN.to_le_bytes())],
            "non_finite",
        ),
        (
            "inf position",
            vec![with(40, &f64::INFINITY.to_le_bytes())],
            "non_finite",
        ),
        (
            "NaN velocity",
            vec![with(56, &f64::NAN.to_le_bytes())],
            "non_finite",
        ),
        (
            "-inf velocity",
            vec![with(64, &f64::NEG_INFINITY.to_le_bytes())],
            "non_finite",
        ),
        (
            "duplicated (same seq, 3 times)",
            vec![state(10, 10_000, 0.5).to_vec(); 3],
            "duplicate",
        ),
        (
            "replayed older packet",
            vec![state(9, 9_000, 0.5).to_vec()],
            "stale",
        ),
        (
            "replayed first packet",
            vec![state(1, 1_000, 0.5).to_vec()],
            "stale",
        ),
        (
            "newer seq, older timestamp",
            vec![state(11, 9_999, 0.5).to_vec()],
            "stale",
        ),
    ];
    for (name, datagrams, counter) in &cases {
        let (mut d, addr, peer) = paired();
        let before = d.udp_counters();
        for g in datagrams {
            peer.send_to(g, addr).unwrap();
        }
        let s = pump(&mut d, datagrams.len() as u64, 2_000_000);
        let c = d.udp_counters();
        assert_eq!(s.input.position_m[2], 0.01, "{name}: the state moved");
        assert_eq!(s.age_ns, 1_000_000, "{name}: counted as fresh data");
        assert_eq!(c.accepted, before.accepted, "{name}: accepted");
        assert_eq!(d.peer(), Some(peer.local_addr().unwrap()), "{name}: peer");
        for (k, v) in rejected(&c) {
            let was = rejected(&before).iter().find(|(n, _)| *n == k).unwrap().1;
            let want = if k == *counter {
                was + datagrams.len() as u64
            } else {
                was
            };
            assert_eq!(v, want, "{name}: counter {k}");
        }
        // The link still works: the next proper packet is taken.
        peer.send_to(&state(12, 12_000, 0.02), addr).unwrap();
        let s = pump(&mut d, 1, 3_000_000);
        assert_eq!(s.input.position_m[2], 0.02, "{name}: not recovered");
    }
}

#[test]
fn reordered_packets_keep_the_newest() {
    let (mut d, addr, peer) = paired();
    // Sent out of order: 13, 11, 12, 14 (11 and 12 arrive after 13).
    for (seq, z) in [(13, 0.13), (11, 0.11), (12, 0.12), (14, 0.14)] {
        peer.send_to(&state(seq, seq * 1000, z), addr).unwrap();
    }
    let s = pump(&mut d, 4, 2_000_000);
    let c = d.udp_counters();
    assert_eq!(s.input.position_m[2], 0.14);
    assert_eq!((c.accepted, c.stale), (3, 2), "{c:?}");
}

#[test]
fn a_flood_from_a_second_address_is_ignored_bounded_and_counted() {
    let (mut d, addr, peer) = paired();
    let flood = UdpSocket::bind("127.0.0.1:0").unwrap();
    let per_tick = UdpConfig::default().max_packets_per_tick as u64;
    // Valid-looking packets with ever higher sequence numbers, far more
    // than a tick reads, interleaved with the peer's own stream.
    let n = 2_000u64;
    let mut sent = 0;
    for i in 0..n {
        if flood
            .send_to(&state(1_000 + i, 1_000_000 + i, -0.5), addr)
            .is_ok()
        {
            sent += 1;
        }
        if i.is_multiple_of(100) {
            let seq = 11 + i / 100;
            peer.send_to(&state(seq, seq * 1000, 0.03), addr).unwrap();
        }
    }
    let t0 = Instant::now();
    let mut last = d.udp_counters().datagrams;
    let mut reads = 0;
    let mut s;
    loop {
        s = d.read(&clock(2_000_000));
        reads += 1;
        let now = d.udp_counters().datagrams;
        assert!(
            now - last <= per_tick,
            "a tick read {} datagrams",
            now - last
        );
        if now == last && t0.elapsed() > Duration::from_millis(200) {
            break;
        }
        last = now;
    }
    let c = d.udp_counters();
    assert!(reads > 1);
    // The kernel may drop some of the flood (socket buffer): whatever
    // arrived from the flooder was counted as foreign, nothing of it used.
    assert!(c.foreign > 0 && c.foreign <= sent, "{c:?}");
    assert_eq!(c.datagrams, 1 + c.foreign + (c.accepted - 1) + c.stale);
    assert_eq!(
        s.input.position_m[2], 0.03,
        "the peer's state, not the flood's"
    );
    assert_eq!(c.pairings, 1);
    // The force goes to the peer only.
    d.write(
        &clock(3_000_000),
        &DeviceOutput {
            force_n: [0.0, 0.0, 1.0],
            status: 0,
        },
    );
    flood
        .set_read_timeout(Some(Duration::from_millis(200)))
        .unwrap();
    peer.set_read_timeout(Some(Duration::from_secs(2))).unwrap();
    let mut buf = [0u8; 128];
    let (len, _) = peer.recv_from(&mut buf).unwrap();
    assert_eq!(decode_force(&buf[..len]).unwrap().force_n[2], 1.0);
    assert!(
        flood.recv_from(&mut buf).is_err(),
        "the flooder heard a force"
    );
}

#[test]
fn a_poisoned_timestamp_from_the_peer_does_not_lock_the_link() {
    // Found while writing the matrix: a packet with a timestamp far in the
    // future made every later packet stale, and the same peer could never
    // pair again (only a lower sequence number re-paired). Now the peer
    // re-pairs after the re-pair silence.
    let (mut d, addr, peer) = paired();
    peer.send_to(&state(11, u64::MAX, 0.2), addr).unwrap();
    pump(&mut d, 1, 2_000_000);
    peer.send_to(&state(12, 12_000, 0.3), addr).unwrap();
    let s = pump(&mut d, 1, 3_000_000);
    assert_eq!(s.input.position_m[2], 0.2);
    assert_eq!(d.udp_counters().stale, 1);
    // After the silence the link comes back.
    peer.send_to(&state(13, 13_000, 0.4), addr).unwrap();
    let s = pump(&mut d, 1, 3_000_000 + 600_000_000);
    assert_eq!(s.input.position_m[2], 0.4);
    assert_eq!(d.udp_counters().pairings, 2);
}

#[test]
fn default_bind_is_loopback() {
    let c = UdpConfig::default();
    assert!(c.bind.ip().is_loopback(), "{}", c.bind);
    assert_eq!(c.bind.port(), protocol::DEFAULT_PORT);
}

#[test]
fn flood_in_the_running_loop_is_counted_in_the_report() {
    let d = dev();
    let addr = d.local_addr().unwrap();
    let cfg = RunConfig {
        duration_s: Some(0.6),
        rt: RtPolicy {
            lock_memory: false,
            pin: PinPolicy::Off,
            ..RtPolicy::default()
        },
        ..RunConfig::default()
    };
    let run = runtime::start(Box::new(SpringWall::new(0.0, 500.0)), Box::new(d), cfg).unwrap();
    let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    let (s1, s2) = (stop.clone(), stop.clone());
    // The peer: 1 kHz of states 1 cm into the wall.
    let peer = std::thread::spawn(move || {
        let sock = UdpSocket::bind("127.0.0.1:0").unwrap();
        let t0 = Instant::now();
        let mut seq = 1;
        while !s1.load(std::sync::atomic::Ordering::Relaxed) {
            let ts = t0.elapsed().as_micros() as u64 + 1;
            let _ = sock.send_to(&state(seq, ts, -0.01), addr);
            seq += 1;
            std::thread::sleep(Duration::from_millis(1));
        }
    });
    // The flood: garbage, duplicates and valid packets from another port.
    let flood = std::thread::spawn(move || {
        let sock = UdpSocket::bind("127.0.0.1:0").unwrap();
        std::thread::sleep(Duration::from_millis(50));
        let mut i = 0u64;
        while !s2.load(std::sync::atomic::Ordering::Relaxed) {
            let _ = sock.send_to(&state(1 << 40 | i, 1 << 40, -0.04), addr);
            let _ = sock.send_to(b"garbage", addr);
            i += 1;
            if i.is_multiple_of(16) {
                std::thread::sleep(Duration::from_micros(200));
            }
        }
    });
    let (report, _) = run.join().unwrap();
    stop.store(true, std::sync::atomic::Ordering::Relaxed);
    peer.join().unwrap();
    flood.join().unwrap();
    let c = &report.device_counters;
    assert!(c["foreign"] > 100, "{c:?}");
    assert!(c["truncated"] > 100, "{c:?}");
    assert_eq!(c["pairings"], 1, "{c:?}");
    // The wall at 1 cm depth and 500 N/m: 5 N, never the 20 N the flood's
    // 4 cm would give.
    assert!(report.max_force_n > 1.0, "{}", report.max_force_n);
    assert!(report.max_force_n <= 5.0 + 1e-9, "{}", report.max_force_n);
}

/// A live link in simulated time: one datagram and one tick of the safety
/// stage per millisecond, the device's silence judged as the runtime does.
struct Link {
    d: UdpDevice,
    addr: SocketAddr,
    peer: UdpSocket,
    logic: hapticell_rt::safety::TickLogic,
    silent_ns: u64,
    tick: u64,
}

impl Link {
    /// Sends `packet`, reads it at the tick's clock, runs the safety stage
    /// and returns the force's z (N).
    fn step(&mut self, packet: [u8; protocol::STATE_LEN]) -> f64 {
        use hapticell_rt::safety::{FLAG_DEVICE_OK, TickInput};
        self.peer.send_to(&packet, self.addr).unwrap();
        let now_ns = 1_000_000 * (self.tick + 1);
        let s = pump(&mut self.d, 1, now_ns);
        let flags = if s.age_ns <= self.silent_ns {
            FLAG_DEVICE_OK
        } else {
            0
        };
        let o = self.logic.step(&TickInput {
            tick: self.tick,
            device: s.input,
            flags,
        });
        self.tick += 1;
        o.force_n[2]
    }
}

/// A bridge that hangs re-sending its last datagram, then loops over its
/// old states, then runs its sequence numbers backwards, and at last
/// restarts: through 10 s of each hostile phase the force stays exactly
/// zero once the fresh states end (the silence plus the ramp-out), and it
/// comes back only for the restarted session.
#[test]
fn a_hung_looping_or_backwards_bridge_never_brings_the_force_back() {
    use hapticell_rt::safety::{SafetyConfig, TickLogic};
    let d = dev();
    let addr = d.local_addr().unwrap();
    let safety = SafetyConfig::default();
    let mut link = Link {
        d,
        addr,
        peer: UdpSocket::bind("127.0.0.1:0").unwrap(),
        // A wall at z = 0 pressed 5 mm: 2.5 N whenever the link is live.
        logic: TickLogic::new(Box::new(SpringWall::new(0.0, 500.0)), safety, 1e-3),
        silent_ns: (safety.silent_timeout_s * 1e9) as u64,
        tick: 0,
    };
    let ts = |k: u64| 1_000 * k; // the bridge's clock (us)
    // Fresh states for 0.5 s: the force ramps in.
    let mut f = 0.0;
    for k in 1..=500 {
        f = link.step(state(k, ts(k), -0.005));
    }
    assert!(f > 2.0, "live force {f}");
    let zero_after = ((safety.silent_timeout_s + safety.ramp_out_s) * 1e3) as u64 + 2;
    type Phase<'a> = (&'a str, &'a dyn Fn(u64) -> [u8; protocol::STATE_LEN]);
    let phases: [Phase; 3] = [
        // Hung: the last datagram again and again.
        ("hung", &|_| state(500, ts(500), -0.005)),
        // Looping over the recorded session from its start.
        ("looping", &|k| {
            let s = 1 + k % 500;
            state(s, ts(s), -0.005)
        }),
        // Running backwards from just below the last.
        ("backwards", &|k| {
            state(499 - (k % 498), ts(1_000_000 + k), -0.005)
        }),
    ];
    for (name, packet) in phases {
        for k in 0..10_000u64 {
            let f = link.step(packet(k));
            if k >= zero_after {
                assert_eq!(f, 0.0, "{name}: force {f} N at {k} ms into it");
            }
        }
    }
    let c = link.d.udp_counters();
    assert_eq!(c.pairings, 1, "{c:?}");
    // A restart: a session's first packet with the clock moved on.
    let t0 = 50_000_000;
    let mut f = 0.0;
    for k in 1..=500 {
        f = link.step(state(k, t0 + ts(k), -0.005));
    }
    assert!(f > 2.0, "the restarted session's force: {f}");
    assert_eq!(link.d.udp_counters().pairings, 2);
}
