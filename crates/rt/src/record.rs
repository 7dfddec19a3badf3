//! Session recordings: every tick's [`TickInput`] in an append-only file of
//! fixed-size records behind a header, and their replay.
//!
//! # File format (version 1, little-endian)
//!
//! Header, 128 bytes:
//!
//! | offset | type | field |
//! |---|---|---|
//! | 0 | `[u8; 8]` | magic `HCRECORD` |
//! | 8 | u32 | version (1) |
//! | 12 | u32 | header length (128) |
//! | 16 | u32 | record length (64) |
//! | 20 | u32 | flags (0) |
//! | 24 | f64 | tick rate (Hz) |
//! | 32 | f64 | time step (s) |
//! | 40 | u64 | nodes of the simulation |
//! | 48 | u64 | creation time (ms since the Unix epoch) |
//! | 56 | f64 | safety ramp-in time (s) |
//! | 64 | f64 | safety ramp-out time (s) |
//! | 72 | f64 | force cap (N) |
//! | 80 | 48 bytes | zero |
//!
//! Record, 64 bytes, one per tick in order:
//!
//! | offset | type | field |
//! |---|---|---|
//! | 0 | u64 | tick |
//! | 8 | 3 x f64 | position (m) |
//! | 32 | 3 x f64 | velocity (m/s) |
//! | 56 | u32 | buttons |
//! | 60 | u16 | input flags (`safety::FLAG_*`) |
//! | 62 | u16 | check: the low 16 bits of FNV-1a over bytes 0..62 |
//!
//! The writer only appends whole records and the file is flushed as the
//! run goes, so a process killed at any moment leaves a file that reads
//! back up to its last complete record; [`Recording::read`] stops at a
//! partial or corrupt record and reports how many bytes it ignored.

use std::fs::File;
use std::io::{BufWriter, Read, Write};
use std::path::{Path, PathBuf};

use thiserror::Error;

use crate::device::DeviceInput;
use crate::safety::{SafetyConfig, TickInput, TickLogic};
use crate::sim::Simulation;

/// Magic of a recording.
pub const RECORD_MAGIC: [u8; 8] = *b"HCRECORD";
/// Version of the format.
pub const RECORD_VERSION: u32 = 1;
/// Header length (bytes).
pub const HEADER_LEN: usize = 128;
/// Record length (bytes).
pub const RECORD_LEN: usize = 64;

/// Errors reading or writing recordings.
#[derive(Debug, Error)]
pub enum RecordError {
    /// File system error.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// Not a recording, or one this build cannot read.
    #[error("{path}: {why}")]
    Format {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        why: String,
    },
}

/// The header's contents.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RecordHeader {
    /// Tick rate (Hz).
    pub rate_hz: f64,
    /// Time step (s).
    pub dt_s: f64,
    /// Nodes of the simulation recorded.
    pub nodes: u64,
    /// Creation time (ms since the Unix epoch).
    pub created_unix_ms: u64,
    /// Safety settings that shape the force (the rest are in the inputs).
    pub ramp_in_s: f64,
    /// Ramp-out time (s).
    pub ramp_out_s: f64,
    /// Force cap (N).
    pub max_force_n: f64,
}

impl RecordHeader {
    fn encode(&self) -> [u8; HEADER_LEN] {
        let mut b = [0u8; HEADER_LEN];
        b[0..8].copy_from_slice(&RECORD_MAGIC);
        b[8..12].copy_from_slice(&RECORD_VERSION.to_le_bytes());
        b[12..16].copy_from_slice(&(HEADER_LEN as u32).to_le_bytes());
        b[16..20].copy_from_slice(&(RECORD_LEN as u32).to_le_bytes());
        b[24..32].copy_from_slice(&self.rate_hz.to_le_bytes());
        b[32..40].copy_from_slice(&self.dt_s.to_le_bytes());
        b[40..48].copy_from_slice(&self.nodes.to_le_bytes());
        b[48..56].copy_from_slice(&self.created_unix_ms.to_le_bytes());
        b[56..64].copy_from_slice(&self.ramp_in_s.to_le_bytes());
        b[64..72].copy_from_slice(&self.ramp_out_s.to_le_bytes());
        b[72..80].copy_from_slice(&self.max_force_n.to_le_bytes());
        b
    }

    /// The safety settings to replay with.
    pub fn safety(&self) -> SafetyConfig {
        SafetyConfig {
            ramp_in_s: self.ramp_in_s,
            ramp_out_s: self.ramp_out_s,
            max_force_n: self.max_force_n,
            ..SafetyConfig::default()
        }
    }
}

fn u64_at(b: &[u8], o: usize) -> u64 {
    u64::from_le_bytes(b[o..o + 8].try_into().expect("8 bytes"))
}
fn f64_at(b: &[u8], o: usize) -> f64 {
    f64::from_bits(u64_at(b, o))
}
fn u32_at(b: &[u8], o: usize) -> u32 {
    u32::from_le_bytes(b[o..o + 4].try_into().expect("4 bytes"))
}

fn check16(b: &[u8]) -> u16 {
    let mut h: u32 = 0x811c_9dc5;
    for &x in b {
        h ^= u32::from(x);
        h = h.wrapping_mul(0x0100_0193);
    }
    h as u16
}

/// Encodes one record.
pub fn encode_record(input: &TickInput) -> [u8; RECORD_LEN] {
    let mut b = [0u8; RECORD_LEN];
    b[0..8].copy_from_slice(&input.tick.to_le_bytes());
    for i in 0..3 {
        b[8 + 8 * i..16 + 8 * i].copy_from_slice(&input.device.position_m[i].to_le_bytes());
        b[32 + 8 * i..40 + 8 * i].copy_from_slice(&input.device.velocity_m_s[i].to_le_bytes());
    }
    b[56..60].copy_from_slice(&input.device.buttons.to_le_bytes());
    b[60..62].copy_from_slice(&(input.flags as u16).to_le_bytes());
    let c = check16(&b[..62]);
    b[62..64].copy_from_slice(&c.to_le_bytes());
    b
}

/// Decodes one record; `None` if its check fails.
pub fn decode_record(b: &[u8; RECORD_LEN]) -> Option<TickInput> {
    let c = u16::from_le_bytes([b[62], b[63]]);
    if c != check16(&b[..62]) {
        return None;
    }
    let v3 = |o: usize| [f64_at(b, o), f64_at(b, o + 8), f64_at(b, o + 16)];
    Some(TickInput {
        tick: u64_at(b, 0),
        device: DeviceInput {
            position_m: v3(8),
            velocity_m_s: v3(32),
            buttons: u32_at(b, 56),
        },
        flags: u32::from(u16::from_le_bytes([b[60], b[61]])),
    })
}

/// Appends records to a recording file.
#[derive(Debug)]
pub struct RecordWriter {
    out: BufWriter<File>,
    path: PathBuf,
    records: u64,
}

impl RecordWriter {
    /// Creates `path` (failing if it exists) and writes the header.
    pub fn create(path: &Path, header: &RecordHeader) -> Result<Self, RecordError> {
        let io = |source| RecordError::Io {
            path: path.to_path_buf(),
            source,
        };
        let f = File::options()
            .write(true)
            .create_new(true)
            .open(path)
            .map_err(io)?;
        let mut out = BufWriter::with_capacity(64 * 1024, f);
        out.write_all(&header.encode()).map_err(io)?;
        out.flush().map_err(io)?;
        Ok(Self {
            out,
            path: path.to_path_buf(),
            records: 0,
        })
    }

    /// Appends one record (buffered).
    pub fn append(&mut self, input: &TickInput) -> Result<(), RecordError> {
        self.out
            .write_all(&encode_record(input))
            .map_err(|source| RecordError::Io {
                path: self.path.clone(),
                source,
            })?;
        self.records += 1;
        Ok(())
    }

    /// Hands the buffered records to the operating system (they survive
    /// the process being killed from then on).
    pub fn flush(&mut self) -> Result<(), RecordError> {
        self.out.flush().map_err(|source| RecordError::Io {
            path: self.path.clone(),
            source,
        })
    }

    /// Records written.
    pub fn records(&self) -> u64 {
        self.records
    }
}

/// A recording read back.
#[derive(Debug, Clone, PartialEq)]
pub struct Recording {
    /// The header.
    pub header: RecordHeader,
    /// The complete, valid records, in order.
    pub inputs: Vec<TickInput>,
    /// Bytes after the last complete valid record that were ignored (a
    /// record cut short by a crash, or corruption).
    pub ignored_bytes: u64,
}

impl Recording {
    /// Reads a recording, up to its last complete valid record.
    pub fn read(path: &Path) -> Result<Self, RecordError> {
        let io = |source| RecordError::Io {
            path: path.to_path_buf(),
            source,
        };
        let fmt = |why: String| RecordError::Format {
            path: path.to_path_buf(),
            why,
        };
        // A regular file (its size bounds the read); a device or a pipe
        // would be read without end.
        if !std::fs::metadata(path).map_err(io)?.is_file() {
            return Err(fmt(
                "not a regular file (a device, pipe or folder is not read)".into(),
            ));
        }
        let mut f = File::open(path).map_err(io)?;
        let mut h = [0u8; HEADER_LEN];
        let mut got = 0;
        while got < HEADER_LEN {
            let n = f.read(&mut h[got..]).map_err(io)?;
            if n == 0 {
                return Err(fmt(format!(
                    "not a hapticell recording: {got} bytes, shorter than the {HEADER_LEN}-byte header"
                )));
            }
            got += n;
        }
        if h[0..8] != RECORD_MAGIC {
            return Err(fmt("not a hapticell recording (bad magic)".into()));
        }
        let version = u32_at(&h, 8);
        if version != RECORD_VERSION {
            return Err(fmt(format!(
                "recording version {version} is not supported (this build reads {RECORD_VERSION})"
            )));
        }
        if u32_at(&h, 12) as usize != HEADER_LEN || u32_at(&h, 16) as usize != RECORD_LEN {
            return Err(fmt("unexpected header or record length".into()));
        }
        let header = RecordHeader {
            rate_hz: f64_at(&h, 24),
            dt_s: f64_at(&h, 32),
            nodes: u64_at(&h, 40),
            created_unix_ms: u64_at(&h, 48),
            ramp_in_s: f64_at(&h, 56),
            ramp_out_s: f64_at(&h, 64),
            max_force_n: f64_at(&h, 72),
        };
        let ok = |x: f64| x.is_finite() && x > 0.0;
        if !(ok(header.rate_hz)
            && ok(header.dt_s)
            && ok(header.ramp_in_s)
            && ok(header.ramp_out_s)
            && ok(header.max_force_n))
        {
            return Err(fmt("header holds invalid rates or safety settings".into()));
        }
        // The body: read what the file holds (its size bounds the memory,
        // not any count in the header).
        let mut body = Vec::new();
        f.read_to_end(&mut body).map_err(io)?;
        let mut inputs = Vec::with_capacity(body.len() / RECORD_LEN);
        let mut used = 0usize;
        for (i, chunk) in body.chunks_exact(RECORD_LEN).enumerate() {
            let rec = chunk.try_into().expect("64 bytes");
            match decode_record(rec) {
                Some(t) if t.tick == i as u64 => inputs.push(t),
                _ => break,
            }
            used += RECORD_LEN;
        }
        Ok(Self {
            header,
            inputs,
            ignored_bytes: (body.len() - used) as u64,
        })
    }
}

/// The force-history file `force.csv`: header `t,x,y,z,fx,fy,fz,contact`,
/// one row per tick, numbers in Rust's shortest round-trip form (so equal
/// numbers give equal text).
pub struct ForceCsv<W: Write> {
    out: W,
    dt_s: f64,
}

impl<W: Write> ForceCsv<W> {
    /// Writes the header.
    pub fn new(mut out: W, dt_s: f64) -> std::io::Result<Self> {
        writeln!(out, "t,x,y,z,fx,fy,fz,contact")?;
        Ok(Self { out, dt_s })
    }

    /// Writes one row: tick `tick` at `t = tick * dt`.
    pub fn row(
        &mut self,
        tick: u64,
        tool_m: [f64; 3],
        force_n: [f64; 3],
        contact: bool,
    ) -> std::io::Result<()> {
        let t = tick as f64 * self.dt_s;
        writeln!(
            self.out,
            "{t},{},{},{},{},{},{},{}",
            tool_m[0],
            tool_m[1],
            tool_m[2],
            force_n[0],
            force_n[1],
            force_n[2],
            u8::from(contact)
        )
    }

    /// Flushes and returns the writer.
    pub fn finish(mut self) -> std::io::Result<W> {
        self.out.flush()?;
        Ok(self.out)
    }
}

/// What a replay did.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ReplaySummary {
    /// Ticks replayed.
    pub ticks: u64,
    /// Largest force magnitude (N).
    pub max_force_n: f64,
}

/// Replays `rec` through `sim` (which must be built exactly as the
/// recorded one was, from rest) as fast as possible, writing the force
/// history to `out` in the `force.csv` format.
pub fn replay<W: Write>(
    sim: Box<dyn Simulation>,
    rec: &Recording,
    out: W,
) -> std::io::Result<(ReplaySummary, W)> {
    let mut logic = TickLogic::new(sim, rec.header.safety(), rec.header.dt_s);
    let mut csv = ForceCsv::new(out, rec.header.dt_s)?;
    let mut max_f: f64 = 0.0;
    for input in &rec.inputs {
        let o = logic.step(input);
        max_f = max_f.max(o.force_n.iter().map(|f| f * f).sum::<f64>().sqrt());
        csv.row(input.tick, o.tool_m, o.force_n, o.contact)?;
    }
    let w = csv.finish()?;
    Ok((
        ReplaySummary {
            ticks: rec.inputs.len() as u64,
            max_force_n: max_f,
        },
        w,
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn header() -> RecordHeader {
        RecordHeader {
            rate_hz: 1000.0,
            dt_s: 0.001,
            nodes: 7,
            created_unix_ms: 1,
            ramp_in_s: 0.2,
            ramp_out_s: 0.02,
            max_force_n: 8.9,
        }
    }

    #[test]
    fn write_read_and_cut_files() {
        let dir = std::env::temp_dir().join(format!("hc-rec-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("a.hcrec");
        let _ = std::fs::remove_file(&p);
        let mut w = RecordWriter::create(&p, &header()).unwrap();
        for t in 0..10u64 {
            w.append(&TickInput {
                tick: t,
                device: DeviceInput {
                    position_m: [t as f64, -1.5, 0.25],
                    velocity_m_s: [0.0, 1.0, 2.0],
                    buttons: 3,
                },
                flags: 1,
            })
            .unwrap();
        }
        w.flush().unwrap();
        assert!(
            RecordWriter::create(&p, &header()).is_err(),
            "never overwrites"
        );
        let r = Recording::read(&p).unwrap();
        assert_eq!(r.header, header());
        assert_eq!(r.inputs.len(), 10);
        assert_eq!(r.inputs[9].device.position_m, [9.0, -1.5, 0.25]);
        assert_eq!(r.ignored_bytes, 0);
        // Cut in the middle of record 7: 7 complete records remain.
        let bytes = std::fs::read(&p).unwrap();
        std::fs::write(&p, &bytes[..HEADER_LEN + 7 * RECORD_LEN + 30]).unwrap();
        let r = Recording::read(&p).unwrap();
        assert_eq!((r.inputs.len(), r.ignored_bytes), (7, 30));
        // A flipped byte in record 3 stops the read there.
        let mut b = bytes.clone();
        b[HEADER_LEN + 3 * RECORD_LEN + 10] ^= 0xff;
        std::fs::write(&p, &b).unwrap();
        assert_eq!(Recording::read(&p).unwrap().inputs.len(), 3);
        // Hostile headers.
        std::fs::write(&p, b"HCREC").unwrap();
        assert!(
            Recording::read(&p)
                .unwrap_err()
                .to_string()
                .contains("shorter")
        );
        let mut b = bytes.clone();
        b[0] = b'X';
        std::fs::write(&p, &b).unwrap();
        assert!(
            Recording::read(&p)
                .unwrap_err()
                .to_string()
                .contains("magic")
        );
        let mut b = bytes;
        b[8] = 9;
        std::fs::write(&p, &b).unwrap();
        assert!(
            Recording::read(&p)
                .unwrap_err()
                .to_string()
                .contains("version 9")
        );
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn force_csv_rows() {
        let mut c = ForceCsv::new(Vec::new(), 0.001).unwrap();
        c.row(3, [0.5, 0.0, -0.25], [0.0, 0.0, 1.0 / 3.0], true)
            .unwrap();
        let s = String::from_utf8(c.finish().unwrap()).unwrap();
        assert_eq!(
            s,
            "t,x,y,z,fx,fy,fz,contact\n0.003,0.5,0,-0.25,0,0,0.3333333333333333,1\n"
        );
    }
}
