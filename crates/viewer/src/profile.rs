//! Where a graphics frame's time goes: running means of the phases of a
//! frame (wall time, ms), reported in the `--screenshot` JSON line.
//!
//! The phases measured inside [`eframe::App::ui`] are the snapshot read,
//! the surface deform (embedding, normals, vertex build), the panels
//! (controls and plots laid out by egui) and the whole `ui` call. eframe
//! reports the CPU time of the previous frame (`ui` plus tessellation and
//! command encoding, without the wait for the surface texture, the submit
//! and the present); the rest of the frame interval is the renderer's time
//! (on llvmpipe: rasterising, i.e. the fill, and the present).

/// Frames skipped before the means start (shader compilation, first
/// uploads, window mapping).
pub const WARMUP_FRAMES: u32 = 5;

/// Running sums of the phases of the frames after [`WARMUP_FRAMES`].
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct FrameProfile {
    frames: u32,
    seen: u32,
    interval_ms: f64,
    ui_ms: f64,
    latest_ms: f64,
    mesh_ms: f64,
    panels_ms: f64,
    eframe_cpu_ms: f64,
    cpu_frames: u32,
    graphics_cpu_start_ms: Option<f64>,
}

/// CPU time (ms) used so far by this process's threads other than the
/// haptic thread and its writer (`hapticell-hapti*`, `hapticell-write*`):
/// the graphics side, i.e. the UI thread and the software rasteriser's
/// worker threads. Unlike wall time it hardly depends on what else the
/// machine runs. Read from `/proc/self/task/*/stat` (Linux; `None`
/// elsewhere or if it cannot be read).
pub fn graphics_cpu_ms() -> Option<f64> {
    if !cfg!(target_os = "linux") {
        return None;
    }
    let mut ticks = 0u64;
    for t in std::fs::read_dir("/proc/self/task").ok()?.flatten() {
        let comm = std::fs::read_to_string(t.path().join("comm")).unwrap_or_default();
        if comm.starts_with("hapticell-hapti") || comm.starts_with("hapticell-write") {
            continue;
        }
        let Ok(stat) = std::fs::read_to_string(t.path().join("stat")) else {
            continue;
        };
        // After the parenthesised name: state, then fields 4..; utime and
        // stime are fields 14 and 15 of the whole line.
        let rest = stat.rsplit_once(')').map_or("", |(_, r)| r);
        let f: Vec<&str> = rest.split_whitespace().collect();
        let field = |i: usize| f.get(i).and_then(|x| x.parse::<u64>().ok()).unwrap_or(0);
        ticks += field(11) + field(12);
    }
    // /proc reports in USER_HZ, 100 per second on Linux.
    Some(ticks as f64 * 10.0)
}

/// The phases of one frame (ms).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct FrameTimes {
    /// From the previous frame's `ui` start to this one's.
    pub interval_ms: f64,
    /// The whole `ui` call.
    pub ui_ms: f64,
    /// Reading the snapshots.
    pub latest_ms: f64,
    /// Deforming the surface and building the vertex buffer.
    pub mesh_ms: f64,
    /// Laying out the panels (controls and plots).
    pub panels_ms: f64,
    /// eframe's CPU time of the previous frame, if it gave one.
    pub eframe_cpu_ms: Option<f64>,
}

impl FrameProfile {
    /// Adds one frame (the first [`WARMUP_FRAMES`] are only counted).
    pub fn add(&mut self, t: FrameTimes) {
        self.seen += 1;
        if self.seen <= WARMUP_FRAMES {
            return;
        }
        if self.frames == 0 {
            self.graphics_cpu_start_ms = graphics_cpu_ms();
        }
        self.frames += 1;
        self.interval_ms += t.interval_ms;
        self.ui_ms += t.ui_ms;
        self.latest_ms += t.latest_ms;
        self.mesh_ms += t.mesh_ms;
        self.panels_ms += t.panels_ms;
        if let Some(c) = t.eframe_cpu_ms {
            self.eframe_cpu_ms += c;
            self.cpu_frames += 1;
        }
    }

    /// Frames in the means.
    pub fn frames(&self) -> u32 {
        self.frames
    }

    /// Mean frame rate over the measured frames (fps), 0 without any.
    pub fn mean_fps(&self) -> f64 {
        if self.frames == 0 || self.interval_ms <= 0.0 {
            0.0
        } else {
            1e3 * self.frames as f64 / self.interval_ms
        }
    }

    /// Graphics CPU time per measured frame (ms, all graphics threads
    /// together, see [`graphics_cpu_ms`]), if it could be read.
    pub fn graphics_cpu_ms_per_frame(&self) -> Option<f64> {
        let start = self.graphics_cpu_start_ms?;
        let now = graphics_cpu_ms()?;
        (self.frames > 1).then(|| (now - start) / (self.frames - 1) as f64)
    }

    /// The means as a JSON object (ms): `frame`, `ui`, `latest`, `mesh`,
    /// `panels`, `eframe_cpu`, `render` (frame minus eframe's CPU time) and
    /// `graphics_cpu` (CPU time of all graphics threads per frame).
    pub fn json(&self) -> String {
        let n = self.frames.max(1) as f64;
        let cpu = if self.cpu_frames > 0 {
            self.eframe_cpu_ms / self.cpu_frames as f64
        } else {
            f64::NAN
        };
        let frame = self.interval_ms / n;
        let num = |x: f64| {
            if x.is_finite() {
                format!("{x:.2}")
            } else {
                "null".into()
            }
        };
        format!(
            "{{\"frames\":{},\"frame\":{},\"ui\":{},\"latest\":{},\"mesh\":{},\"panels\":{},\"eframe_cpu\":{},\"render\":{},\"graphics_cpu\":{}}}",
            self.frames,
            num(frame),
            num(self.ui_ms / n),
            num(self.latest_ms / n),
            num(self.mesh_ms / n),
            num(self.panels_ms / n),
            num(cpu),
            num(frame - cpu),
            num(self.graphics_cpu_ms_per_frame().unwrap_or(f64::NAN)),
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn means_skip_the_warmup() {
        let mut p = FrameProfile::default();
        for i in 0..(WARMUP_FRAMES + 4) {
            p.add(FrameTimes {
                interval_ms: if i < WARMUP_FRAMES { 1000.0 } else { 20.0 },
                ui_ms: 2.0,
                eframe_cpu_ms: Some(5.0),
                ..Default::default()
            });
        }
        assert_eq!(p.frames(), 4);
        assert!((p.mean_fps() - 50.0).abs() < 1e-9);
        assert!(p.json().contains("\"render\":15.00"), "{}", p.json());
        if cfg!(target_os = "linux") {
            assert!(graphics_cpu_ms().is_some_and(|c| c >= 0.0));
        }
    }
}
