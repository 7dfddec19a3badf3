//! The UDP device: a real device's driver process streams its state over
//! the hapticell device protocol and takes forces back.
//!
//! * Bound to loopback by default ([`UdpConfig::default`]).
//! * One peer at a time: the first valid state packet pairs its sender.
//!   Packets from any other address are ignored and counted as `foreign`,
//!   until the peer has been silent for [`UdpConfig::repair_timeout_s`];
//!   then the next valid packet from anyone pairs anew.
//! * A packet whose sequence number is not above the last accepted one is a
//!   `duplicate` (equal) or `stale` (lower: reordered or replayed), as is
//!   one whose timestamp goes back; malformed datagrams are counted by what
//!   is wrong with them. None of them changes the device state, and none
//!   counts as fresh data for the watchdog (its silence runs from the last
//!   *accepted* state).
//! * After [`UdpConfig::repair_timeout_s`] of such silence the same
//!   address starts afresh only with a packet that is new: a session's
//!   first packet (`seq` 1) whose timestamp is above every one accepted
//!   from it (a restarted bridge; timestamps come from a clock that does
//!   not restart with it, such as `CLOCK_MONOTONIC`), or a higher sequence
//!   number after a timestamp poisoned far ahead. A hung bridge re-sending
//!   its last datagram, one running backwards, or one looping over old
//!   states never brings the force back.
//! * At most [`UdpConfig::max_packets_per_tick`] datagrams are read per
//!   tick, so a flood costs a bounded time; the kernel drops what overflows
//!   its socket buffer.

use std::io::ErrorKind;
use std::net::{SocketAddr, UdpSocket};

use serde::Serialize;

use super::{Device, DeviceInput, DeviceOutput, DeviceSample, DeviceSpec, TickClock};
use crate::protocol::{self, DecodeError, ForcePacket};

/// Settings of a [`UdpDevice`].
#[derive(Debug, Clone, PartialEq)]
pub struct UdpConfig {
    /// Address to bind (default `127.0.0.1:47800`, loopback only).
    pub bind: SocketAddr,
    /// Silence of the paired peer after which another sender may pair (s).
    pub repair_timeout_s: f64,
    /// Datagrams read per tick at most.
    pub max_packets_per_tick: usize,
    /// The limits of the device behind the bridge.
    pub spec: DeviceSpec,
}

impl Default for UdpConfig {
    fn default() -> Self {
        Self {
            bind: SocketAddr::from(([127, 0, 0, 1], protocol::DEFAULT_PORT)),
            repair_timeout_s: 0.5,
            max_packets_per_tick: 64,
            spec: DeviceSpec::falcon(),
        }
    }
}

/// What the UDP device saw, for the run's report.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct UdpCounters {
    /// Datagrams received.
    pub datagrams: u64,
    /// State packets accepted.
    pub accepted: u64,
    /// Shorter than a packet.
    pub truncated: u64,
    /// Longer than a packet.
    pub oversized: u64,
    /// Wrong magic, version or kind.
    pub bad_header: u64,
    /// NaN or infinite values.
    pub non_finite: u64,
    /// Same sequence number as the last accepted.
    pub duplicate: u64,
    /// Older sequence number or timestamp (reordered or replayed).
    pub stale: u64,
    /// From an address other than the paired peer.
    pub foreign: u64,
    /// Times a peer was paired.
    pub pairings: u64,
    /// Force packets sent.
    pub sent: u64,
    /// Sends that failed.
    pub send_errors: u64,
    /// Receive errors other than "nothing to read".
    pub recv_errors: u64,
}

/// A device on the other end of a UDP socket.
#[derive(Debug)]
pub struct UdpDevice {
    sock: UdpSocket,
    cfg: UdpConfig,
    peer: Option<SocketAddr>,
    last_seq: Option<u64>,
    last_ts_us: u64,
    /// The highest timestamp ever accepted from the paired address (us),
    /// kept when the same address pairs again.
    peer_peak_ts_us: Option<u64>,
    last_rx_ns: Option<u64>,
    input: DeviceInput,
    seq_out: u64,
    counters: UdpCounters,
}

impl UdpDevice {
    /// Binds the socket (non-blocking).
    pub fn bind(cfg: UdpConfig) -> std::io::Result<Self> {
        let sock = UdpSocket::bind(cfg.bind)?;
        sock.set_nonblocking(true)?;
        Ok(Self {
            sock,
            cfg,
            peer: None,
            last_seq: None,
            last_ts_us: 0,
            peer_peak_ts_us: None,
            last_rx_ns: None,
            input: DeviceInput::default(),
            seq_out: 0,
            counters: UdpCounters::default(),
        })
    }

    /// The bound address (useful with port 0).
    pub fn local_addr(&self) -> std::io::Result<SocketAddr> {
        self.sock.local_addr()
    }

    /// The paired peer, if any.
    pub fn peer(&self) -> Option<SocketAddr> {
        self.peer
    }

    /// The counters so far.
    pub fn udp_counters(&self) -> UdpCounters {
        self.counters
    }

    fn handle(&mut self, buf: &[u8], from: SocketAddr, now_ns: u64) {
        let c = &mut self.counters;
        c.datagrams += 1;
        let p = match protocol::decode_state(buf) {
            Ok(p) => p,
            Err(e) => {
                match e {
                    DecodeError::Truncated(_) => c.truncated += 1,
                    DecodeError::Oversized(_) => c.oversized += 1,
                    DecodeError::NonFinite => c.non_finite += 1,
                    DecodeError::BadMagic
                    | DecodeError::BadVersion(_)
                    | DecodeError::BadKind(_) => c.bad_header += 1,
                }
                return;
            }
        };
        let silent_long = match self.last_rx_ns {
            Some(t) => now_ns.saturating_sub(t) as f64 * 1e-9 > self.cfg.repair_timeout_s,
            None => true,
        };
        match self.peer {
            Some(peer) if peer != from => {
                if !silent_long {
                    c.foreign += 1;
                    return;
                }
                self.pair(from);
            }
            Some(_) => {
                if silent_long && self.restarts(&p) {
                    self.pair(from);
                }
            }
            None => self.pair(from),
        }
        let c = &mut self.counters;
        if let Some(last) = self.last_seq {
            if p.seq == last {
                c.duplicate += 1;
                return;
            }
            if p.seq < last || p.timestamp_us < self.last_ts_us {
                c.stale += 1;
                return;
            }
        }
        c.accepted += 1;
        self.last_seq = Some(p.seq);
        self.last_ts_us = p.timestamp_us;
        // A poisoned timestamp far ahead does not raise the peak: it would
        // block a genuine restart for good.
        if p.timestamp_us != u64::MAX {
            self.peer_peak_ts_us = Some(
                self.peer_peak_ts_us
                    .map_or(p.timestamp_us, |t| t.max(p.timestamp_us)),
            );
        }
        self.last_rx_ns = Some(now_ns);
        self.input = DeviceInput {
            position_m: p.position_m,
            velocity_m_s: p.velocity_m_s,
            buttons: p.buttons,
        };
    }

    /// Whether a packet of the paired address, after the re-pair silence,
    /// starts afresh though it does not follow the last accepted one:
    ///
    /// * a sequence number above the last but a timestamp below it (the
    ///   timestamp of the last was poisoned far ahead): new data;
    /// * a session's first packet (`seq` 1) whose timestamp is above every
    ///   one accepted from this address (a bridge restarted; its monotonic
    ///   clock has moved on).
    ///
    /// Never a duplicate of the last (a hung bridge re-sending it), a lower
    /// sequence number other than 1 (running backwards), or a session
    /// start with an old timestamp (a bridge looping over a recording).
    fn restarts(&self, p: &protocol::StatePacket) -> bool {
        let Some(last) = self.last_seq else {
            return false;
        };
        let forward_poisoned_ts = p.seq > last && p.timestamp_us < self.last_ts_us;
        let new_session = p.seq == 1 && self.peer_peak_ts_us.is_none_or(|t| p.timestamp_us > t);
        forward_poisoned_ts || new_session
    }

    fn pair(&mut self, from: SocketAddr) {
        if self.peer != Some(from) {
            self.peer_peak_ts_us = None;
        }
        self.peer = Some(from);
        self.last_seq = None;
        self.last_ts_us = 0;
        self.counters.pairings += 1;
    }
}

impl Device for UdpDevice {
    fn spec(&self) -> DeviceSpec {
        self.cfg.spec
    }

    fn read(&mut self, clock: &TickClock) -> DeviceSample {
        let mut buf = [0u8; 2048];
        for _ in 0..self.cfg.max_packets_per_tick {
            match self.sock.recv_from(&mut buf) {
                Ok((n, from)) => self.handle(&buf[..n], from, clock.now_ns),
                Err(e) if e.kind() == ErrorKind::WouldBlock => break,
                Err(e) if e.kind() == ErrorKind::Interrupted => continue,
                Err(_) => {
                    // E.g. ECONNREFUSED reported after an ICMP from a dead
                    // peer: count it and keep reading next tick.
                    self.counters.recv_errors += 1;
                    break;
                }
            }
        }
        DeviceSample {
            input: self.input,
            age_ns: self
                .last_rx_ns
                .map_or(u64::MAX, |t| clock.now_ns.saturating_sub(t)),
        }
    }

    fn write(&mut self, clock: &TickClock, out: &DeviceOutput) {
        let Some(peer) = self.peer else { return };
        self.seq_out += 1;
        let pkt = ForcePacket {
            seq: self.seq_out,
            timestamp_us: clock.now_ns / 1000,
            echo_seq: self.last_seq.unwrap_or(0),
            force_n: out.force_n,
            status: out.status,
        };
        match self.sock.send_to(&pkt.encode(), peer) {
            Ok(_) => self.counters.sent += 1,
            Err(_) => self.counters.send_errors += 1,
        }
    }

    fn counters(&self) -> Vec<(&'static str, u64)> {
        let c = self.counters;
        vec![
            ("datagrams", c.datagrams),
            ("accepted", c.accepted),
            ("truncated", c.truncated),
            ("oversized", c.oversized),
            ("bad_header", c.bad_header),
            ("non_finite", c.non_finite),
            ("duplicate", c.duplicate),
            ("stale", c.stale),
            ("foreign", c.foreign),
            ("pairings", c.pairings),
            ("sent", c.sent),
            ("send_errors", c.send_errors),
            ("recv_errors", c.recv_errors),
        ]
    }

    fn describe(&self) -> String {
        match self.sock.local_addr() {
            Ok(a) => format!("udp:{a}"),
            Err(_) => "udp".into(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::protocol::{StatePacket, decode_force};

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

    fn state(seq: u64, z: f64) -> [u8; protocol::STATE_LEN] {
        StatePacket {
            seq,
            timestamp_us: seq * 1000,
            position_m: [0.0, 0.0, z],
            ..StatePacket::default()
        }
        .encode()
    }

    /// Reads until the socket has delivered `n` more datagrams.
    fn pump(d: &mut UdpDevice, n: u64, now_ns: u64) -> DeviceSample {
        let want = d.counters.datagrams + n;
        let t0 = std::time::Instant::now();
        loop {
            let s = d.read(&clock(now_ns));
            if d.counters.datagrams >= want || t0.elapsed().as_secs() > 5 {
                return s;
            }
        }
    }

    #[test]
    fn pairs_filters_and_answers() {
        let mut d = dev();
        let addr = d.local_addr().unwrap();
        let a = UdpSocket::bind("127.0.0.1:0").unwrap();
        let b = UdpSocket::bind("127.0.0.1:0").unwrap();
        assert_eq!(d.read(&clock(0)).age_ns, u64::MAX);

        a.send_to(&state(5, 0.1), addr).unwrap();
        let s = pump(&mut d, 1, 1_000);
        assert_eq!(s.input.position_m[2], 0.1);
        assert_eq!(s.age_ns, 0);
        assert_eq!(d.peer(), Some(a.local_addr().unwrap()));

        // Duplicate, stale (replayed), garbage, oversized, a foreign sender.
        a.send_to(&state(5, 0.2), addr).unwrap();
        a.send_to(&state(3, 0.3), addr).unwrap();
        a.send_to(b"hello", addr).unwrap();
        a.send_to(&[0u8; 3000], addr).unwrap();
        b.send_to(&state(100, 0.4), addr).unwrap();
        let s = pump(&mut d, 5, 2_000_000);
        assert_eq!(s.input.position_m[2], 0.1, "none of them may move the tool");
        assert_eq!(s.age_ns, 2_000_000 - 1_000);
        let c = d.udp_counters();
        assert_eq!(
            (c.duplicate, c.stale, c.truncated, c.oversized, c.foreign),
            (1, 1, 1, 1, 1)
        );
        assert_eq!(c.accepted, 1);

        // The force goes back to the peer, echoing its sequence number.
        d.write(
            &clock(3_000_000),
            &DeviceOutput {
                force_n: [0.0, 0.0, 1.5],
                status: protocol::STATUS_ACTIVE,
            },
        );
        let mut buf = [0u8; 128];
        a.set_read_timeout(Some(std::time::Duration::from_secs(2)))
            .unwrap();
        let (n, _) = a.recv_from(&mut buf).unwrap();
        let f = decode_force(&buf[..n]).unwrap();
        assert_eq!((f.echo_seq, f.force_n[2], f.seq), (5, 1.5, 1));

        // After the peer's silence passes the re-pair timeout, b may pair.
        b.send_to(&state(1, 0.5), addr).unwrap();
        let s = pump(&mut d, 1, 1_000 + 600_000_000);
        assert_eq!(s.input.position_m[2], 0.5);
        assert_eq!(d.peer(), Some(b.local_addr().unwrap()));
        assert_eq!(d.udp_counters().pairings, 2);
    }
}
