//! The 16-byte packets of Novint's SDK firmware: one command out, one
//! status back.
//!
//! Both are printable ASCII: `'<'`, fourteen bytes each carrying a value
//! plus `0x41` (`'A'`), `'>'`. Bytes 1 to 12 hold three `i16` as four
//! nibbles each, least significant first (motor commands out, encoder
//! counts back). Byte 13 out: the LED bits and the homing-mode bit; byte 13
//! back: the grip's four buttons (low nibble) and the three axes' homed
//! flags (bits 4 to 6). Byte 14 is `'A'` out and unused back.
//!
//! ```
//! use hapticell_rt::device::falcon::{decode_status, encode_command, LED_GREEN};
//! let p = encode_command([1000, 0, -1], LED_GREEN, true);
//! assert_eq!(&p, b"<IODAAAAAPPPPDA>");
//! let s = decode_status(b"<JFKPAAAAAAAAQA>").unwrap();
//! assert_eq!(s.encoders, [-1447, 0, 0]);
//! assert_eq!(s.homed, [true, false, false]);
//! ```

/// The green LED bit of a command (the driver's "live").
pub const LED_GREEN: u8 = 0x02;
/// The blue LED bit of a command (the driver's "homing").
pub const LED_BLUE: u8 = 0x04;
/// The red LED bit of a command (the driver's "force off": a watchdog
/// fault or a stop).
pub const LED_RED: u8 = 0x08;
/// The homing-mode bit of a command: set in every command, the firmware
/// homes the axes as the grip sweeps its range and keeps them homed.
pub const HOMING_MODE: u8 = 0x01;

/// Packet length (bytes).
pub const PACKET_BYTES: usize = 16;
const START: u8 = b'<';
const END: u8 = b'>';
const BASE: u8 = 0x41;

/// One status packet, decoded.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct FalconStatus {
    /// The three encoder counts (top, right, left axis seen from the front).
    pub encoders: [i16; 3],
    /// The grip's buttons, bit 0 the far right to bit 3 the far left.
    pub buttons: u8,
    /// Whether each axis is homed.
    pub homed: [bool; 3],
}

impl FalconStatus {
    /// Whether all three axes are homed (the encoders are then absolute).
    pub fn all_homed(&self) -> bool {
        self.homed.iter().all(|&h| h)
    }
}

fn put_i16(p: &mut [u8; PACKET_BYTES], base: usize, v: i16) {
    let v = v as u16;
    for k in 0..4 {
        p[base + k] = BASE + ((v >> (4 * k)) & 0xF) as u8;
    }
}

fn get_i16(p: &[u8; PACKET_BYTES], base: usize) -> Option<i16> {
    let mut v = 0u16;
    for k in 0..4 {
        let n = p[base + k].checked_sub(BASE).filter(|n| *n < 16)?;
        v |= u16::from(n) << (4 * k);
    }
    Some(v as i16)
}

/// The command packet: three motor commands, the LED bits
/// ([`LED_GREEN`], [`LED_BLUE`], [`LED_RED`]; others ignored) and the
/// homing mode.
pub fn encode_command(motor: [i16; 3], leds: u8, homing: bool) -> [u8; 16] {
    let mut p = [BASE; PACKET_BYTES];
    p[0] = START;
    p[15] = END;
    for (i, &m) in motor.iter().enumerate() {
        put_i16(&mut p, 1 + 4 * i, m);
    }
    let bits = (leds & (LED_GREEN | LED_BLUE | LED_RED)) | if homing { HOMING_MODE } else { 0 };
    p[13] = BASE + bits;
    p
}

/// A status packet's fields; `None` if it is not one (framing, a nibble
/// out of `'A'..='P'`, a flag byte out of range).
pub fn decode_status(packet: &[u8; 16]) -> Option<FalconStatus> {
    if packet[0] != START || packet[15] != END {
        return None;
    }
    let encoders = [
        get_i16(packet, 1)?,
        get_i16(packet, 5)?,
        get_i16(packet, 9)?,
    ];
    let s = packet[13].checked_sub(BASE).filter(|s| *s < 0x80)?;
    Some(FalconStatus {
        encoders,
        buttons: s & 0x0F,
        homed: [s & 0x10 != 0, s & 0x20 != 0, s & 0x40 != 0],
    })
}

/// The status packet the firmware would send (the emulator's side).
pub fn encode_status(status: &FalconStatus) -> [u8; 16] {
    let mut p = [BASE; PACKET_BYTES];
    p[0] = START;
    p[15] = END;
    for (i, &e) in status.encoders.iter().enumerate() {
        put_i16(&mut p, 1 + 4 * i, e);
    }
    let homed = status
        .homed
        .iter()
        .enumerate()
        .fold(0u8, |m, (i, &h)| m | (u8::from(h) << (4 + i)));
    p[13] = BASE + ((status.buttons & 0x0F) | homed);
    p
}

/// A command packet's fields (the emulator's side): motors, LED bits,
/// homing mode; `None` if it is not one.
pub fn decode_command(packet: &[u8; 16]) -> Option<([i16; 3], u8, bool)> {
    if packet[0] != START || packet[15] != END || packet[14] != BASE {
        return None;
    }
    let motor = [
        get_i16(packet, 1)?,
        get_i16(packet, 5)?,
        get_i16(packet, 9)?,
    ];
    let bits = packet[13].checked_sub(BASE).filter(|b| *b < 16)?;
    Some((motor, bits & !HOMING_MODE, bits & HOMING_MODE != 0))
}

/// Reassembles packets from a byte stream that USB cuts anywhere: skips to
/// a `'<'`, collects 16 bytes, and keeps the packet if it ends in `'>'`
/// (otherwise counts it malformed and looks for the next `'<'`).
#[derive(Debug, Clone, Default)]
pub struct PacketParser {
    buf: [u8; PACKET_BYTES],
    len: usize,
    malformed: u64,
}

impl PacketParser {
    /// Feeds `bytes`; calls `on_packet` for each whole framed packet.
    pub fn feed(&mut self, bytes: &[u8], mut on_packet: impl FnMut(&[u8; PACKET_BYTES])) {
        for &b in bytes {
            if self.len == 0 && b != START {
                continue;
            }
            self.buf[self.len] = b;
            self.len += 1;
            if self.len == PACKET_BYTES {
                self.len = 0;
                if self.buf[15] == END {
                    on_packet(&self.buf);
                } else {
                    self.malformed += 1;
                    // Resynchronise on a '<' inside the bad packet.
                    if let Some(i) = self.buf[1..].iter().position(|&c| c == START) {
                        let rest = self.buf;
                        for &c in &rest[1 + i..] {
                            self.buf[self.len] = c;
                            self.len += 1;
                        }
                    }
                }
            }
        }
    }

    /// Framed packets of 16 bytes that did not end in `'>'` so far.
    pub fn malformed(&self) -> u64 {
        self.malformed
    }

    /// Drops a partial packet (after a purge).
    pub fn clear(&mut self) {
        self.len = 0;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn commands_and_statuses_round_trip() {
        for m in [[0i16, 0, 0], [1000, -1, i16::MIN], [i16::MAX, 4095, -4095]] {
            for leds in [0, LED_GREEN, LED_RED | LED_BLUE] {
                for homing in [false, true] {
                    let p = encode_command(m, leds, homing);
                    assert_eq!(decode_command(&p), Some((m, leds, homing)));
                    assert!(p.iter().all(|c| c.is_ascii_graphic()));
                }
            }
        }
        let s = FalconStatus {
            encoders: [-1447, 12, 3000],
            buttons: 0b1001,
            homed: [true, true, true],
        };
        let p = encode_status(&s);
        assert_eq!(p[13], 0x41 + 0x70 + 0x09);
        assert_eq!(decode_status(&p), Some(s));
        assert!(s.all_homed());
    }

    #[test]
    fn bad_packets_are_refused() {
        let good = encode_status(&FalconStatus::default());
        assert_eq!(&good, b"<AAAAAAAAAAAAAA>");
        let mut p = good;
        p[15] = b'x';
        assert_eq!(decode_status(&p), None);
        let mut p = good;
        p[3] = b'Z';
        assert_eq!(decode_status(&p), None);
        let mut p = good;
        p[13] = 0x30;
        assert_eq!(decode_status(&p), None);
    }

    #[test]
    fn the_parser_reassembles_split_packets_and_skips_garbage() {
        let a = encode_status(&FalconStatus {
            encoders: [1, 2, 3],
            ..FalconStatus::default()
        });
        let b = encode_status(&FalconStatus {
            encoders: [-4, 5, -6],
            ..FalconStatus::default()
        });
        let mut stream = b"xx".to_vec();
        stream.extend_from_slice(&a[..5]);
        stream.extend_from_slice(b"<AAAA"); // a packet cut short, then garbage
        stream.extend_from_slice(&b);
        stream.extend_from_slice(&a);
        let mut parser = PacketParser::default();
        let mut got = Vec::new();
        for chunk in stream.chunks(7) {
            parser.feed(chunk, |p| got.push(decode_status(p).unwrap().encoders));
        }
        assert_eq!(got.last(), Some(&[1, 2, 3]));
        assert!(got.contains(&[-4, 5, -6]), "{got:?}");
        assert!(parser.malformed() >= 1);
    }
}
