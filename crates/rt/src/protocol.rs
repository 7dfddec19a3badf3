//! The hapticell device protocol (version 1): fixed-size little-endian UDP
//! datagrams between a device's driver process (the client) and the
//! runtime. Described for bridge writers in `docs/device-protocol.md` and
//! `docs/hapticell_bridge.h`.
//!
//! * [`StatePacket`] (client to runtime, 80 bytes): position, velocity,
//!   buttons, with a sequence number and the sender's timestamp.
//! * [`ForcePacket`] (runtime to client, 64 bytes): the force to render,
//!   with the runtime's sequence number, timestamp, the last state sequence
//!   it used and status bits.
//!
//! ```
//! use hapticell_rt::protocol::{StatePacket, decode_state};
//! let p = StatePacket { seq: 7, timestamp_us: 1000, position_m: [0.0, 0.01, 0.02],
//!                       velocity_m_s: [0.0; 3], buttons: 1 };
//! let bytes = p.encode();
//! assert_eq!(decode_state(&bytes), Ok(p));
//! ```

use thiserror::Error;

/// The four bytes every packet starts with: `H C E L`.
pub const MAGIC: [u8; 4] = *b"HCEL";
/// The protocol version this build speaks.
pub const VERSION: u16 = 1;
/// Kind of a [`StatePacket`].
pub const KIND_STATE: u16 = 1;
/// Kind of a [`ForcePacket`].
pub const KIND_FORCE: u16 = 2;
/// Size of a state packet (bytes).
pub const STATE_LEN: usize = 80;
/// Size of a force packet (bytes).
pub const FORCE_LEN: usize = 64;
/// The runtime's default UDP port.
pub const DEFAULT_PORT: u16 = 47_800;

/// Status bit of a force packet: the force is live (the safety gain is
/// above zero).
pub const STATUS_ACTIVE: u32 = 1;
/// Status bit: the watchdog has tripped (force ramped to zero until reset).
pub const STATUS_TRIPPED: u32 = 2;
/// Status bit: the runtime considers the device silent.
pub const STATUS_SILENT: u32 = 4;
/// Status bit: the tool touches the tissue.
pub const STATUS_CONTACT: u32 = 8;

/// A device state: client to runtime.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct StatePacket {
    /// Sequence number, strictly increasing within a session (start at 1).
    pub seq: u64,
    /// The sender's clock when the state was sampled (us, monotonic).
    pub timestamp_us: u64,
    /// Tool position (m), in the scene's frame.
    pub position_m: [f64; 3],
    /// Tool velocity (m/s).
    pub velocity_m_s: [f64; 3],
    /// Button bits (bit 0 = the first button).
    pub buttons: u32,
}

/// A force command: runtime to client.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ForcePacket {
    /// The runtime's sequence number (one per tick).
    pub seq: u64,
    /// The runtime's clock when the force was computed (us, monotonic).
    pub timestamp_us: u64,
    /// The sequence number of the last state packet the runtime accepted.
    pub echo_seq: u64,
    /// The force to render (N).
    pub force_n: [f64; 3],
    /// `STATUS_*` bits.
    pub status: u32,
}

/// Why a datagram was not accepted as a packet.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Error)]
pub enum DecodeError {
    /// Shorter than a packet.
    #[error("packet too short: {0} bytes")]
    Truncated(usize),
    /// Longer than a packet.
    #[error("packet too long: {0} bytes")]
    Oversized(usize),
    /// Does not start with [`MAGIC`].
    #[error("bad magic")]
    BadMagic,
    /// Another protocol version.
    #[error("unsupported protocol version {0}")]
    BadVersion(u16),
    /// Not the expected kind.
    #[error("unexpected packet kind {0}")]
    BadKind(u16),
    /// A position or velocity that is NaN or infinite.
    #[error("non-finite value")]
    NonFinite,
}

fn header(buf: &[u8], want_len: usize, want_kind: u16) -> Result<(), DecodeError> {
    if buf.len() < want_len {
        // A short datagram with a valid start is truncated; anything else
        // that short is still reported as truncated (its length is the
        // first thing wrong with it).
        return Err(DecodeError::Truncated(buf.len()));
    }
    if buf.len() > want_len {
        return Err(DecodeError::Oversized(buf.len()));
    }
    if buf[0..4] != MAGIC {
        return Err(DecodeError::BadMagic);
    }
    let version = u16::from_le_bytes([buf[4], buf[5]]);
    if version != VERSION {
        return Err(DecodeError::BadVersion(version));
    }
    let kind = u16::from_le_bytes([buf[6], buf[7]]);
    if kind != want_kind {
        return Err(DecodeError::BadKind(kind));
    }
    Ok(())
}

#[inline]
fn u64_at(b: &[u8], o: usize) -> u64 {
    let mut a = [0u8; 8];
    a.copy_from_slice(&b[o..o + 8]);
    u64::from_le_bytes(a)
}
#[inline]
fn f64_at(b: &[u8], o: usize) -> f64 {
    f64::from_bits(u64_at(b, o))
}
#[inline]
fn u32_at(b: &[u8], o: usize) -> u32 {
    let mut a = [0u8; 4];
    a.copy_from_slice(&b[o..o + 4]);
    u32::from_le_bytes(a)
}
#[inline]
fn vec3_at(b: &[u8], o: usize) -> [f64; 3] {
    [f64_at(b, o), f64_at(b, o + 8), f64_at(b, o + 16)]
}
#[inline]
fn put_header(b: &mut [u8], kind: u16) {
    b[0..4].copy_from_slice(&MAGIC);
    b[4..6].copy_from_slice(&VERSION.to_le_bytes());
    b[6..8].copy_from_slice(&kind.to_le_bytes());
}
#[inline]
fn put_vec3(b: &mut [u8], o: usize, v: [f64; 3]) {
    for (i, x) in v.iter().enumerate() {
        b[o + 8 * i..o + 8 * i + 8].copy_from_slice(&x.to_le_bytes());
    }
}

/// Decodes a state packet, checking length, magic, version, kind and that
/// every number is finite.
pub fn decode_state(buf: &[u8]) -> Result<StatePacket, DecodeError> {
    header(buf, STATE_LEN, KIND_STATE)?;
    let p = StatePacket {
        seq: u64_at(buf, 8),
        timestamp_us: u64_at(buf, 16),
        position_m: vec3_at(buf, 24),
        velocity_m_s: vec3_at(buf, 48),
        buttons: u32_at(buf, 72),
    };
    if !p
        .position_m
        .iter()
        .chain(&p.velocity_m_s)
        .all(|x| x.is_finite())
    {
        return Err(DecodeError::NonFinite);
    }
    Ok(p)
}

/// Decodes a force packet.
pub fn decode_force(buf: &[u8]) -> Result<ForcePacket, DecodeError> {
    header(buf, FORCE_LEN, KIND_FORCE)?;
    let p = ForcePacket {
        seq: u64_at(buf, 8),
        timestamp_us: u64_at(buf, 16),
        echo_seq: u64_at(buf, 24),
        force_n: vec3_at(buf, 32),
        status: u32_at(buf, 56),
    };
    if !p.force_n.iter().all(|x| x.is_finite()) {
        return Err(DecodeError::NonFinite);
    }
    Ok(p)
}

impl StatePacket {
    /// The 80 wire bytes.
    pub fn encode(&self) -> [u8; STATE_LEN] {
        let mut b = [0u8; STATE_LEN];
        put_header(&mut b, KIND_STATE);
        b[8..16].copy_from_slice(&self.seq.to_le_bytes());
        b[16..24].copy_from_slice(&self.timestamp_us.to_le_bytes());
        put_vec3(&mut b, 24, self.position_m);
        put_vec3(&mut b, 48, self.velocity_m_s);
        b[72..76].copy_from_slice(&self.buttons.to_le_bytes());
        b
    }
}

impl ForcePacket {
    /// The 64 wire bytes.
    pub fn encode(&self) -> [u8; FORCE_LEN] {
        let mut b = [0u8; FORCE_LEN];
        put_header(&mut b, KIND_FORCE);
        b[8..16].copy_from_slice(&self.seq.to_le_bytes());
        b[16..24].copy_from_slice(&self.timestamp_us.to_le_bytes());
        b[24..32].copy_from_slice(&self.echo_seq.to_le_bytes());
        put_vec3(&mut b, 32, self.force_n);
        b[56..60].copy_from_slice(&self.status.to_le_bytes());
        b
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trips_and_layout() {
        let s = StatePacket {
            seq: 0x0102_0304_0506_0708,
            timestamp_us: 99,
            position_m: [1.0, -2.0, 0.5],
            velocity_m_s: [0.25, 0.0, -1.0],
            buttons: 0b101,
        };
        let b = s.encode();
        assert_eq!(&b[0..4], b"HCEL");
        assert_eq!(&b[4..8], &[1, 0, 1, 0]);
        assert_eq!(b[8], 0x08); // little-endian
        assert_eq!(&b[24..32], &1.0f64.to_le_bytes());
        assert_eq!(decode_state(&b), Ok(s));
        let f = ForcePacket {
            seq: 5,
            timestamp_us: 6,
            echo_seq: 7,
            force_n: [0.1, 0.2, -0.3],
            status: STATUS_ACTIVE | STATUS_CONTACT,
        };
        let fb = f.encode();
        assert_eq!(&fb[6..8], &[2, 0]);
        assert_eq!(decode_force(&fb), Ok(f));
        // A force packet is not a state packet.
        assert_eq!(decode_state(&fb), Err(DecodeError::Truncated(64)));
    }

    #[test]
    fn rejects_hostile_datagrams() {
        let good = StatePacket::default().encode();
        assert_eq!(decode_state(&[]), Err(DecodeError::Truncated(0)));
        assert_eq!(decode_state(&good[..79]), Err(DecodeError::Truncated(79)));
        let mut long = good.to_vec();
        long.push(0);
        assert_eq!(decode_state(&long), Err(DecodeError::Oversized(81)));
        let mut b = good;
        b[0] = b'X';
        assert_eq!(decode_state(&b), Err(DecodeError::BadMagic));
        let mut b = good;
        b[4] = 2;
        assert_eq!(decode_state(&b), Err(DecodeError::BadVersion(2)));
        let mut b = good;
        b[6] = 9;
        assert_eq!(decode_state(&b), Err(DecodeError::BadKind(9)));
        let mut b = good;
        b[24..32].copy_from_slice(&f64::NAN.to_le_bytes());
        assert_eq!(decode_state(&b), Err(DecodeError::NonFinite));
        let mut b = good;
        b[48..56].copy_from_slice(&f64::INFINITY.to_le_bytes());
        assert_eq!(decode_state(&b), Err(DecodeError::NonFinite));
    }

    #[test]
    fn arbitrary_bytes_never_panic() {
        // A small deterministic fuzz: every length up to 200, pseudo-random
        // contents, some with a valid header.
        let mut x = 0x9E37_79B9_7F4A_7C15u64;
        for len in 0..200 {
            for k in 0..20 {
                let mut b = vec![0u8; len];
                for v in b.iter_mut() {
                    x ^= x << 13;
                    x ^= x >> 7;
                    x ^= x << 17;
                    *v = x as u8;
                }
                if k % 2 == 0 && len >= 8 {
                    b[..8].copy_from_slice(&StatePacket::default().encode()[..8]);
                }
                let _ = decode_state(&b);
                let _ = decode_force(&b);
            }
        }
    }
}
