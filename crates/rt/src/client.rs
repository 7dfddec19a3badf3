//! The client side of the device protocol: what a device's driver process
//! does, in Rust. The reference client (`examples/bridge_client.rs`) and
//! the tests use it; a C bridge does the same with `docs/hapticell_bridge.h`.
//!
//! ```no_run
//! use hapticell_rt::client::BridgeClient;
//! let mut c = BridgeClient::connect("127.0.0.1:47800".parse().unwrap()).unwrap();
//! c.send_state([0.0, 0.0, 0.01], [0.0; 3], 0).unwrap();
//! if let Some(f) = c.try_recv_force().unwrap() {
//!     println!("render {:?} N", f.force_n);
//! }
//! ```

use std::io::ErrorKind;
use std::net::{SocketAddr, UdpSocket};
use std::time::Instant;

use crate::protocol::{self, ForcePacket, StatePacket};

/// A device bridge talking to a runtime.
#[derive(Debug)]
pub struct BridgeClient {
    sock: UdpSocket,
    server: SocketAddr,
    seq: u64,
    t0: Instant,
    /// Datagrams received that were not valid force packets.
    pub rejected: u64,
}

impl BridgeClient {
    /// Binds an ephemeral local port (on the server's interface family) and
    /// targets `server`. Non-blocking.
    pub fn connect(server: SocketAddr) -> std::io::Result<Self> {
        let local: SocketAddr = if server.is_ipv4() {
            ([0, 0, 0, 0], 0).into()
        } else {
            (std::net::Ipv6Addr::UNSPECIFIED, 0).into()
        };
        let sock = UdpSocket::bind(local)?;
        sock.set_nonblocking(true)?;
        Ok(Self {
            sock,
            server,
            seq: 0,
            t0: Instant::now(),
            rejected: 0,
        })
    }

    /// The local address.
    pub fn local_addr(&self) -> std::io::Result<SocketAddr> {
        self.sock.local_addr()
    }

    /// Sends one state with the next sequence number and the current time.
    pub fn send_state(
        &mut self,
        position_m: [f64; 3],
        velocity_m_s: [f64; 3],
        buttons: u32,
    ) -> std::io::Result<()> {
        self.seq += 1;
        let p = StatePacket {
            seq: self.seq,
            timestamp_us: self.t0.elapsed().as_micros() as u64,
            position_m,
            velocity_m_s,
            buttons,
        };
        self.sock.send_to(&p.encode(), self.server).map(|_| ())
    }

    /// Sends raw bytes (for tests of hostile input).
    pub fn send_raw(&self, bytes: &[u8]) -> std::io::Result<()> {
        self.sock.send_to(bytes, self.server).map(|_| ())
    }

    /// The next valid force packet from the server, if one is waiting.
    pub fn try_recv_force(&mut self) -> std::io::Result<Option<ForcePacket>> {
        let mut buf = [0u8; 256];
        loop {
            match self.sock.recv_from(&mut buf) {
                Ok((n, from)) => {
                    if from != self.server {
                        self.rejected += 1;
                        continue;
                    }
                    match protocol::decode_force(&buf[..n]) {
                        Ok(p) => return Ok(Some(p)),
                        Err(_) => self.rejected += 1,
                    }
                }
                Err(e) if e.kind() == ErrorKind::WouldBlock => return Ok(None),
                Err(e) if e.kind() == ErrorKind::Interrupted => continue,
                // ICMP "port unreachable" while the server is not up yet.
                Err(e) if e.kind() == ErrorKind::ConnectionRefused => return Ok(None),
                Err(e) => return Err(e),
            }
        }
    }

    /// The newest force packet waiting (drains older ones).
    pub fn latest_force(&mut self) -> std::io::Result<Option<ForcePacket>> {
        let mut last = None;
        while let Some(p) = self.try_recv_force()? {
            last = Some(p);
        }
        Ok(last)
    }
}
