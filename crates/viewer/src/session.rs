//! The viewer's side of the haptic loop, on `hapticell_rt`: the runtime's
//! haptic thread steps a [`ViewerSim`] (the [`HapticScene`] plus a mailbox
//! for live material changes) with the `virtual` device that the mouse
//! moves. The viewer only reads the runtime's lock-free snapshots (tool,
//! displacement field) and the sim's own triple buffer (probe, contacts,
//! session metrics, tick times); it never blocks the haptic thread.

use std::sync::mpsc::{Receiver, Sender, channel};
use std::time::Instant;

use hapticell_core::haptics::{Fault, HapticScene, SessionMetrics};
use hapticell_core::{Material, NodeId};
use hapticell_rt::device::{DeviceInput, DeviceSpec, VirtualDevice, VirtualHandle};
use hapticell_rt::runtime::{FieldSnapshot, RunConfig, Running};
use hapticell_rt::triple::{Reader, Writer, triple_buffer};
use hapticell_rt::{SimOutput, Simulation};

/// Tick times kept for the rolling compute percentile (about 1 s at 1 kHz).
pub const TICK_RING: usize = 1024;

/// Loop rates as the viewer sees them.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct LoopStats {
    /// Target rate (Hz).
    pub rate_hz: f64,
    /// Ticks per second of wall time over the last second or so (Hz).
    pub achieved_hz: f64,
    /// 99th percentile of the scene's tick compute time over the last
    /// [`TICK_RING`] ticks (us).
    pub compute_p99_us: f64,
    /// Largest of those (us).
    pub compute_max_us: f64,
    /// Overrun ticks the runtime counted since the start.
    pub overruns: u64,
    /// Ticks since the start.
    pub ticks: u64,
}

/// The latest state of the haptic loop, assembled by [`HapticSession::latest`].
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Frame {
    /// Simulated time (s).
    pub t_s: f64,
    /// Tool centre as the haptic thread has it (m).
    pub tool_m: [f64; 3],
    /// Force sent to the device (N), after the runtime's safety stage.
    pub force_n: [f64; 3],
    /// Whether the tool touches the tissue.
    pub contact: bool,
    /// Held cells.
    pub contacts: usize,
    /// Indentation depth (m).
    pub indentation_m: f64,
    /// Displacement of the probe node (m).
    pub probe_u_m: [f64; 3],
    /// Displacements over the padded lattice (m).
    pub u_m: Vec<[f32; 3]>,
    /// The scene's session metrics.
    pub metrics: Option<SessionMetrics>,
    /// Loop rates.
    pub stats: LoopStats,
    /// A fault latched by the scene.
    pub fault: Option<Fault>,
}

/// A request to the haptic thread, applied at the start of its next tick.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Command {
    /// Replace material `id` (live material controls). Rebuilding the
    /// templates allocates: this tick may overrun, once.
    SetMaterial(u16, Material),
    /// Back to rest: displacements, contacts, faults and metrics.
    Reset,
}

/// What the sim publishes after each tick besides the runtime's snapshots.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Extras {
    /// Displacement of the probe node (m).
    pub probe_u_m: [f64; 3],
    /// Held cells.
    pub contacts: usize,
    /// Indentation depth (m).
    pub indentation_m: f64,
    /// Session metrics.
    pub metrics: SessionMetrics,
    /// Latched fault.
    pub fault: Option<Fault>,
    /// Ticks done.
    pub ticks: u64,
    /// Compute time of the last [`TICK_RING`] ticks (us), ring indexed by
    /// tick number.
    pub tick_us: [f32; TICK_RING],
}

/// The simulation the runtime steps for the viewer.
pub struct ViewerSim {
    scene: HapticScene<f64>,
    probe: NodeId,
    commands: Receiver<Command>,
    extras: Writer<Extras>,
    ring: [f32; TICK_RING],
    ticks: u64,
}

impl Simulation for ViewerSim {
    fn tick(&mut self, input: &DeviceInput, dt_s: f64) -> SimOutput {
        let t0 = Instant::now();
        while let Ok(c) = self.commands.try_recv() {
            match c {
                Command::SetMaterial(id, m) => {
                    let _ = self.scene.cnn_mut().set_material(id, m);
                }
                Command::Reset => {
                    self.scene.reset();
                    self.scene.reset_metrics();
                }
            }
        }
        let out = self.scene.tick(input.position_m, dt_s);
        self.ring[(self.ticks % TICK_RING as u64) as usize] = t0.elapsed().as_secs_f32() * 1e6;
        self.ticks += 1;
        let e = self.extras.write();
        e.probe_u_m = self.scene.cnn().displacement(self.probe);
        e.contacts = out.contacts;
        e.indentation_m = out.indentation_m;
        e.metrics = *self.scene.metrics();
        e.fault = self.scene.fault();
        e.ticks = self.ticks;
        e.tick_us = self.ring;
        self.extras.publish();
        SimOutput {
            force_n: out.force_n,
            contact: out.contact,
            tool_m: out.tool_center_m,
            fault: out.fault.is_some(),
        }
    }

    fn reset(&mut self) {
        self.scene.reset();
    }

    fn nodes(&self) -> usize {
        self.scene.cnn().cell_count()
    }

    fn name(&self) -> String {
        "viewer haptic scene".into()
    }

    fn field_len(&self) -> usize {
        3 * self.scene.cnn().lattice().len()
    }

    fn write_field(&self, out: &mut [f32]) {
        let u = self.scene.cnn().displacements();
        for (p, o) in out.chunks_exact_mut(3).enumerate() {
            let v = u.get(p);
            o[0] = v[0] as f32;
            o[1] = v[1] as f32;
            o[2] = v[2] as f32;
        }
    }
}

/// The running haptic loop, as the viewer sees it.
pub struct HapticSession {
    running: Option<Running>,
    field: Option<Reader<FieldSnapshot>>,
    extras: Reader<Extras>,
    device: VirtualHandle,
    commands: Sender<Command>,
    latest: Frame,
    rate_hz: f64,
    window: (Instant, u64),
    achieved_hz: f64,
    scratch: Vec<f32>,
}

impl HapticSession {
    /// Starts the runtime's haptic thread at `rate_hz` on `scene` with a
    /// virtual device at `tool_start_m`, recording `probe`'s displacement.
    pub fn start(
        scene: HapticScene<f64>,
        rate_hz: f64,
        tool_start_m: [f64; 3],
        probe: NodeId,
    ) -> Result<Self, hapticell_rt::RtError> {
        let lattice_len = scene.cnn().lattice().len();
        let (tx, rx) = channel();
        let init = Extras {
            probe_u_m: [0.0; 3],
            contacts: 0,
            indentation_m: 0.0,
            metrics: *scene.metrics(),
            fault: None,
            ticks: 0,
            tick_us: [0.0; TICK_RING],
        };
        let (extras_w, extras_r) = triple_buffer(init);
        let sim = ViewerSim {
            scene,
            probe,
            commands: rx,
            extras: extras_w,
            ring: [0.0; TICK_RING],
            ticks: 0,
        };
        let (device, handle) = VirtualDevice::new(DeviceSpec::falcon(), tool_start_m);
        let cfg = RunConfig {
            rate_hz,
            // 200 field snapshots a second at 1 kHz: enough for 60 fps.
            field_every: ((rate_hz / 200.0).round() as u32).max(1),
            ..RunConfig::default()
        };
        let mut running = hapticell_rt::start(Box::new(sim), Box::new(device), cfg)?;
        let field = running.take_field_reader();
        Ok(Self {
            running: Some(running),
            field,
            extras: extras_r,
            device: handle,
            commands: tx,
            latest: Frame {
                u_m: vec![[0.0; 3]; lattice_len],
                tool_m: tool_start_m,
                ..Frame::default()
            },
            rate_hz,
            window: (Instant::now(), 0),
            achieved_hz: 0.0,
            scratch: Vec::with_capacity(TICK_RING),
        })
    }

    /// Reads the latest snapshots (never waits) and returns them.
    pub fn latest(&mut self) -> &Frame {
        let f = &mut self.latest;
        if let Some(r) = self.running.as_mut() {
            let t = r.tool();
            f.t_s = t.t_s;
            f.tool_m = t.tool_m;
            f.force_n = t.force_n;
            f.contact = t.contact;
            f.stats.overruns = t.overruns;
            f.stats.ticks = t.ticks;
        }
        if let Some(field) = self.field.as_mut() {
            let s = field.read();
            for (dst, src) in f.u_m.iter_mut().zip(s.displacement_m.chunks_exact(3)) {
                *dst = [src[0], src[1], src[2]];
            }
        }
        let e = self.extras.read();
        f.probe_u_m = e.probe_u_m;
        f.contacts = e.contacts;
        f.indentation_m = e.indentation_m;
        f.metrics = Some(e.metrics);
        f.fault = e.fault;
        // The compute percentile over the ring's valid part.
        let n = (e.ticks as usize).min(TICK_RING);
        self.scratch.clear();
        self.scratch.extend_from_slice(&e.tick_us[..n]);
        if !self.scratch.is_empty() {
            let k = ((n as f64 * 0.99).ceil() as usize).clamp(1, n) - 1;
            let (_, p99, _) = self.scratch.select_nth_unstable_by(k, f32::total_cmp);
            f.stats.compute_p99_us = *p99 as f64;
            f.stats.compute_max_us = e.tick_us[..n].iter().copied().fold(0.0, f32::max) as f64;
        }
        // The achieved rate over windows of at least a second.
        let (t0, ticks0) = self.window;
        let dt = t0.elapsed().as_secs_f64();
        if dt >= 1.0 {
            self.achieved_hz = (f.stats.ticks.saturating_sub(ticks0)) as f64 / dt;
            self.window = (Instant::now(), f.stats.ticks);
        }
        f.stats.achieved_hz = self.achieved_hz;
        f.stats.rate_hz = self.rate_hz;
        &self.latest
    }

    /// Moves the virtual device (m).
    pub fn set_tool(&self, position_m: [f64; 3]) {
        self.device.set(position_m, [0.0; 3], 0);
    }

    /// Sends a command to the haptic thread.
    pub fn send(&self, c: Command) {
        let _ = self.commands.send(c);
    }

    /// Stops the haptic thread and returns the runtime's report (`None`
    /// if it was stopped before or its thread failed).
    pub fn stop(&mut self) -> Option<hapticell_rt::RunReport> {
        let r = self.running.take()?;
        r.control().stop();
        r.join().ok().map(|(report, _)| report)
    }
}

impl Drop for HapticSession {
    fn drop(&mut self) {
        if let Some(r) = self.running.take() {
            r.control().stop();
            let _ = r.join();
        }
    }
}
