//! The scripted device: a tool path of `t,x,y,z` keyframes.
//!
//! # The trajectory file
//!
//! Plain text, one keyframe per line: `t,x,y,z` (s, m, m, m), comma
//! separated, times strictly increasing. An optional header line starting
//! with a letter (e.g. `t,x,y,z`), blank lines and lines starting with `#`
//! are skipped. Between keyframes the position is linear in time; before
//! the first and after the last it stays at that keyframe. The velocity is
//! the slope of the segment (zero outside the path).
//!
//! ```
//! use hapticell_rt::device::Trajectory;
//! let t = Trajectory::parse("t,x,y,z\n0,0,0,0.1\n1,0,0,0.0\n").unwrap();
//! let (p, v) = t.sample(0.25);
//! assert!((p[2] - 0.075).abs() < 1e-12);
//! assert!((v[2] + 0.1).abs() < 1e-12);
//! ```

use std::path::{Path, PathBuf};

use thiserror::Error;

use super::{Device, DeviceInput, DeviceOutput, DeviceSample, DeviceSpec, TickClock};

/// Why a trajectory could not be read.
#[derive(Debug, Error)]
pub enum ScriptError {
    /// The file could not be read.
    #[error("cannot read trajectory {path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// A line that is not four numbers.
    #[error("trajectory line {line}: expected t,x,y,z (four finite numbers), got {text:?}")]
    Syntax {
        /// 1-based line number.
        line: usize,
        /// The line, cut to 60 characters.
        text: String,
    },
    /// Times not strictly increasing.
    #[error("trajectory line {line}: time {t} s is not after the previous keyframe")]
    NotIncreasing {
        /// 1-based line number.
        line: usize,
        /// The time.
        t: f64,
    },
    /// No keyframes at all.
    #[error("trajectory has no keyframes")]
    Empty,
    /// A coordinate beyond [`MAX_COORDINATE_M`], or a time beyond
    /// [`MAX_TIME_S`]: finite, but far outside any workspace, and the
    /// interpolation between such keyframes overflows.
    #[error(
        "trajectory keyframe {keyframe}: {what} {value} is out of range (at most {limit} in magnitude)"
    )]
    OutOfRange {
        /// 1-based keyframe number.
        keyframe: usize,
        /// `time (s)` or `coordinate (m)`.
        what: &'static str,
        /// The value.
        value: f64,
        /// The bound.
        limit: f64,
    },
}

/// Largest magnitude of a trajectory coordinate (m): a kilometre, far
/// beyond any device's workspace and small enough that differences and
/// velocities between keyframes stay finite.
pub const MAX_COORDINATE_M: f64 = 1e3;

/// Largest trajectory file read (bytes): 64 MiB.
pub const MAX_TRAJECTORY_BYTES: u64 = 64 << 20;

/// Largest magnitude of a keyframe time (s): about 31 years.
pub const MAX_TIME_S: f64 = 1e9;

/// Keyframes `(t, [x, y, z])`, linear in between.
#[derive(Debug, Clone, PartialEq)]
pub struct Trajectory {
    t_s: Vec<f64>,
    p_m: Vec<[f64; 3]>,
}

impl Trajectory {
    /// A press, hold and release over `duration_s` at `xy_m`: the tool
    /// waits 1 cm above `z_contact_m` (the tool centre's height at first
    /// contact) for the first tenth, goes `depth_m` below it by 40%, holds
    /// until 65%, is back up by 90% and waits there to the end (keyframes
    /// linearly interpolated). The demo's press.
    ///
    /// ```
    /// use hapticell_rt::device::Trajectory;
    /// let t = Trajectory::press(10.0, [0.0, 0.0], 0.05, 0.006).unwrap();
    /// assert!((t.sample(0.0).0[2] - 0.06).abs() < 1e-12);
    /// assert!((t.sample(5.0).0[2] - 0.044).abs() < 1e-12);
    /// assert_eq!(t.end_s(), 10.0);
    /// ```
    pub fn press(
        duration_s: f64,
        xy_m: [f64; 2],
        z_contact_m: f64,
        depth_m: f64,
    ) -> Result<Self, ScriptError> {
        let d = duration_s;
        let [x, y] = xy_m;
        let above = z_contact_m + 0.01;
        let pressed = z_contact_m - depth_m;
        Self::from_keyframes(&[
            [0.0, x, y, above],
            [0.1 * d, x, y, above],
            [0.4 * d, x, y, pressed],
            [0.65 * d, x, y, pressed],
            [0.9 * d, x, y, above],
            [d, x, y, above],
        ])
    }

    /// From keyframes `[t, x, y, z]`, checked (finite, within
    /// [`MAX_TIME_S`] and [`MAX_COORDINATE_M`], times strictly increasing,
    /// at least one).
    pub fn from_keyframes(keys: &[[f64; 4]]) -> Result<Self, ScriptError> {
        if keys.is_empty() {
            return Err(ScriptError::Empty);
        }
        let mut t_s = Vec::with_capacity(keys.len());
        let mut p_m = Vec::with_capacity(keys.len());
        for (i, k) in keys.iter().enumerate() {
            if !k.iter().all(|x| x.is_finite()) {
                return Err(ScriptError::Syntax {
                    line: i + 1,
                    text: format!("{k:?}"),
                });
            }
            let range = |what, value: f64, limit| ScriptError::OutOfRange {
                keyframe: i + 1,
                what,
                value,
                limit,
            };
            if k[0].abs() > MAX_TIME_S {
                return Err(range("time (s)", k[0], MAX_TIME_S));
            }
            if let Some(&x) = k[1..].iter().find(|x| x.abs() > MAX_COORDINATE_M) {
                return Err(range("coordinate (m)", x, MAX_COORDINATE_M));
            }
            if let Some(&last) = t_s.last()
                && k[0] <= last
            {
                return Err(ScriptError::NotIncreasing {
                    line: i + 1,
                    t: k[0],
                });
            }
            if let (Some(&t0), Some(p0)) = (t_s.last(), p_m.last()) {
                let p0: [f64; 3] = *p0;
                let dt = k[0] - t0;
                if let Some(a) = (0..3).find(|&a| !((k[1 + a] - p0[a]) / dt).is_finite()) {
                    return Err(range(
                        "coordinate (m) for the time step",
                        k[1 + a],
                        MAX_COORDINATE_M,
                    ));
                }
            }
            t_s.push(k[0]);
            p_m.push([k[1], k[2], k[3]]);
        }
        Ok(Self { t_s, p_m })
    }

    /// Parses the CSV text described in the module docs.
    pub fn parse(text: &str) -> Result<Self, ScriptError> {
        let mut keys = Vec::new();
        let mut header_seen = false;
        for (i, raw) in text.lines().enumerate() {
            let line = raw.trim();
            if line.is_empty() || line.starts_with('#') {
                continue;
            }
            if keys.is_empty()
                && !header_seen
                && line.starts_with(|c: char| c.is_ascii_alphabetic())
            {
                header_seen = true;
                continue;
            }
            let bad = || ScriptError::Syntax {
                line: i + 1,
                text: line.chars().take(60).collect(),
            };
            let fields: Vec<&str> = line.split(',').map(str::trim).collect();
            if fields.len() != 4 {
                return Err(bad());
            }
            let mut k = [0.0; 4];
            for (v, f) in k.iter_mut().zip(&fields) {
                *v = f.parse::<f64>().map_err(|_| bad())?;
                if !v.is_finite() {
                    return Err(bad());
                }
            }
            if let Some(last) = keys.last().map(|k: &[f64; 4]| k[0])
                && k[0] <= last
            {
                return Err(ScriptError::NotIncreasing {
                    line: i + 1,
                    t: k[0],
                });
            }
            keys.push(k);
        }
        Self::from_keyframes(&keys)
    }

    /// Reads and parses a file.
    pub fn load(path: &Path) -> Result<Self, ScriptError> {
        let io = |source| ScriptError::Io {
            path: path.to_path_buf(),
            source,
        };
        // A regular file of bounded size: a device or an endless pipe is
        // refused, not read until memory runs out.
        let meta = std::fs::metadata(path).map_err(io)?;
        if !meta.is_file() || meta.len() > MAX_TRAJECTORY_BYTES {
            return Err(io(std::io::Error::new(
                std::io::ErrorKind::InvalidInput,
                format!(
                    "not a regular file of at most {MAX_TRAJECTORY_BYTES} bytes (a device, pipe or folder is not read)"
                ),
            )));
        }
        let mut text = String::new();
        std::io::Read::read_to_string(
            &mut std::io::Read::take(std::fs::File::open(path).map_err(io)?, MAX_TRAJECTORY_BYTES),
            &mut text,
        )
        .map_err(io)?;
        Self::parse(&text)
    }

    /// The keyframes `[t, x, y, z]` (s, m), as given.
    pub fn keyframes(&self) -> Vec<[f64; 4]> {
        self.t_s
            .iter()
            .zip(&self.p_m)
            .map(|(&t, p)| [t, p[0], p[1], p[2]])
            .collect()
    }

    /// Time of the last keyframe (s).
    pub fn end_s(&self) -> f64 {
        *self.t_s.last().expect("non-empty")
    }

    /// Position (m) and velocity (m/s) at `t_s`.
    pub fn sample(&self, t_s: f64) -> ([f64; 3], [f64; 3]) {
        let n = self.t_s.len();
        if n == 1 || t_s <= self.t_s[0] {
            return (self.p_m[0], [0.0; 3]);
        }
        if t_s >= self.t_s[n - 1] {
            return (self.p_m[n - 1], [0.0; 3]);
        }
        // The segment [i, i+1] holding t (binary search: no allocation).
        let i = self.t_s.partition_point(|&x| x <= t_s) - 1;
        let (t0, t1) = (self.t_s[i], self.t_s[i + 1]);
        let s = (t_s - t0) / (t1 - t0);
        let (a, b) = (self.p_m[i], self.p_m[i + 1]);
        let mut p = [0.0; 3];
        let mut v = [0.0; 3];
        for c in 0..3 {
            p[c] = a[c] + s * (b[c] - a[c]);
            v[c] = (b[c] - a[c]) / (t1 - t0);
        }
        (p, v)
    }
}

/// A device that follows a [`Trajectory`] in the tick's nominal time, so
/// two runs see exactly the same positions. Never silent.
#[derive(Debug, Clone)]
pub struct ScriptedDevice {
    traj: Trajectory,
    spec: DeviceSpec,
    label: String,
    last_force_n: [f64; 3],
}

impl ScriptedDevice {
    /// A scripted device with the given limits; `label` names the path in
    /// reports.
    pub fn new(traj: Trajectory, spec: DeviceSpec, label: impl Into<String>) -> Self {
        Self {
            traj,
            spec,
            label: label.into(),
            last_force_n: [0.0; 3],
        }
    }

    /// The trajectory.
    pub fn trajectory(&self) -> &Trajectory {
        &self.traj
    }

    /// The force written last (N).
    pub fn last_force_n(&self) -> [f64; 3] {
        self.last_force_n
    }
}

impl Device for ScriptedDevice {
    fn spec(&self) -> DeviceSpec {
        self.spec
    }
    fn read(&mut self, clock: &TickClock) -> DeviceSample {
        let (p, v) = self.traj.sample(clock.t_s);
        DeviceSample {
            input: DeviceInput {
                position_m: p,
                velocity_m_s: v,
                buttons: 0,
            },
            age_ns: 0,
        }
    }
    fn write(&mut self, _clock: &TickClock, out: &DeviceOutput) {
        self.last_force_n = out.force_n;
    }
    fn describe(&self) -> String {
        format!("scripted:{}", self.label)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn huge_coordinates_and_times_are_refused() {
        for text in [
            "0,0,0,0\n1,1e300,0,0\n",
            "0,-1e308,0,0\n1,1e308,0,0\n",
            "0,0,0,0\n1e12,0,0,0\n",
            "0,0,0,0\n5e-324,1,0,0\n",
        ] {
            let e = Trajectory::parse(text).unwrap_err();
            assert!(matches!(e, ScriptError::OutOfRange { .. }), "{text:?}: {e}");
            assert!(e.to_string().contains("out of range"), "{e}");
        }
        let ok = Trajectory::parse("0,-1000,0,0\n1,1000,0,0\n").unwrap();
        let (p, v) = ok.sample(0.5);
        assert!(p.iter().chain(&v).all(|x| x.is_finite()));
    }

    #[test]
    fn interpolates_and_holds_the_ends() {
        let t = Trajectory::parse("# press\n0, 0,0,1\n1, 1,0,0\n3, 1,2,0\n").unwrap();
        assert_eq!(t.sample(-1.0), ([0.0, 0.0, 1.0], [0.0; 3]));
        assert_eq!(t.sample(0.5).0, [0.5, 0.0, 0.5]);
        assert_eq!(t.sample(0.5).1, [1.0, 0.0, -1.0]);
        assert_eq!(t.sample(2.0).0, [1.0, 1.0, 0.0]);
        assert_eq!(t.sample(1.0).0, [1.0, 0.0, 0.0]);
        assert_eq!(t.sample(9.0), ([1.0, 2.0, 0.0], [0.0; 3]));
        assert_eq!(t.end_s(), 3.0);
        let one = Trajectory::from_keyframes(&[[0.0, 1.0, 2.0, 3.0]]).unwrap();
        assert_eq!(one.sample(5.0).0, [1.0, 2.0, 3.0]);
    }

    #[test]
    fn bad_files_are_clear_errors() {
        let e = |s: &str| Trajectory::parse(s).unwrap_err().to_string();
        assert!(e("").contains("no keyframes"));
        assert!(e("t,x,y,z\n").contains("no keyframes"));
        assert!(e("0,0,0\n").contains("line 1"));
        assert!(e("0,0,0,0\n0,1,1,1\n").contains("not after"));
        assert!(e("0,0,0,nan\n").contains("four finite"));
        assert!(e("0,0,0,0\n1,0,x,0\n").contains("line 2"));
        let missing = Trajectory::load(Path::new("/nonexistent/x.csv")).unwrap_err();
        assert!(missing.to_string().contains("cannot read"));
    }
}
