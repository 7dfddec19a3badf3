//! The Haply Inverse3 through Haply's Inverse Service (the `haply` crate,
//! Haply's own client; this module is built with the `haply` feature).
//!
//! The service answers each frame it receives with one state frame, so
//! the rate is the sender's: a worker thread (its own single-threaded
//! tokio runtime) sends the latest force and takes the latest cursor state
//! every millisecond. The haptic tick only reads and writes atomics behind
//! a sequence lock: it never waits on the network and allocates nothing.
//!
//! Frame: Haply's (right-handed, `x` to the user's right, `y` forward,
//! `z` up), which is the scene's; metres, metres per second, newtons. The
//! workspace centre is where the cursor is when the device connects: the
//! scene's tool start. A lost connection is a device fault.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU8, AtomicU64, Ordering};
use std::thread::JoinHandle;
use std::time::Duration;

use haply::HaplyDevice;
use haply::device_model::{Force, ForceInput};

use super::{Device, DeviceInput, DeviceOutput, DeviceSample, DeviceSpec, TickClock};
use crate::clock;

/// Longest wait for the service's first state (s).
const CONNECT_TIMEOUT: Duration = Duration::from_secs(3);
/// The worker's frame period.
const FRAME: Duration = Duration::from_millis(1);

const FAULT_NONE: u8 = 0;
const FAULT_LOST: u8 = 1;

#[derive(Debug, Default)]
struct Shared {
    /// Odd while the worker writes.
    seq: AtomicU64,
    pos_vel: [AtomicU64; 6],
    /// `CLOCK_MONOTONIC` of the last new state (ns); 0 before the first.
    stamp_ns: AtomicU64,
    force: [AtomicU64; 3],
    stop: AtomicBool,
    fault: AtomicU8,
}

impl Shared {
    fn publish(&self, pos_vel: [f64; 6]) {
        let seq = self.seq.load(Ordering::Relaxed);
        self.seq.store(seq.wrapping_add(1), Ordering::Relaxed);
        std::sync::atomic::fence(Ordering::Release);
        for (slot, v) in self.pos_vel.iter().zip(pos_vel) {
            slot.store(v.to_bits(), Ordering::Relaxed);
        }
        self.stamp_ns.store(clock::mono_ns(), Ordering::Relaxed);
        self.seq.store(seq.wrapping_add(2), Ordering::Release);
    }

    fn read(&self) -> Option<([f64; 6], u64)> {
        for _ in 0..64 {
            let s0 = self.seq.load(Ordering::Acquire);
            if s0 % 2 == 1 {
                std::hint::spin_loop();
                continue;
            }
            let v = self
                .pos_vel
                .each_ref()
                .map(|a| f64::from_bits(a.load(Ordering::Relaxed)));
            let stamp = self.stamp_ns.load(Ordering::Relaxed);
            std::sync::atomic::fence(Ordering::Acquire);
            if self.seq.load(Ordering::Relaxed) == s0 {
                return Some((v, stamp));
            }
        }
        None
    }
}

/// An Inverse3 through the Inverse Service.
pub struct InverseDevice {
    shared: Arc<Shared>,
    spec: DeviceSpec,
    name: String,
    origin_m: Option<[f64; 3]>,
    last: DeviceInput,
    worker: Option<JoinHandle<()>>,
}

impl InverseDevice {
    /// Connects to the service's WebSocket at `url` (its HTTP side is the
    /// same host and port) and takes its first Inverse3.
    pub fn connect(url: &str, spec: DeviceSpec) -> Result<Self, String> {
        let http = url
            .replacen("ws://", "http://", 1)
            .trim_end_matches('/')
            .to_string();
        let shared = Arc::new(Shared::default());
        let (tx, rx) = std::sync::mpsc::channel::<Result<String, String>>();
        let (url_w, sh) = (url.to_string(), shared.clone());
        let worker = std::thread::Builder::new()
            .name("haply".into())
            .spawn(move || {
                let rt = match tokio::runtime::Builder::new_current_thread()
                    .enable_all()
                    .build()
                {
                    Ok(rt) => rt,
                    Err(e) => {
                        let _ = tx.send(Err(format!("cannot start the client: {e}")));
                        return;
                    }
                };
                rt.block_on(worker(http, url_w, sh, tx));
            })
            .map_err(|e| format!("cannot start the Haply thread: {e}"))?;
        match rx.recv_timeout(CONNECT_TIMEOUT + Duration::from_secs(1)) {
            Ok(Ok(id)) => Ok(Self {
                shared,
                spec,
                name: format!("haply:{url} (Inverse3 {id})"),
                origin_m: None,
                last: DeviceInput::default(),
                worker: Some(worker),
            }),
            Ok(Err(e)) => Err(e),
            Err(_) => Err(format!(
                "the Inverse Service did not answer in {CONNECT_TIMEOUT:?}"
            )),
        }
    }
}

async fn worker(
    http: String,
    url: String,
    shared: Arc<Shared>,
    ready: std::sync::mpsc::Sender<Result<String, String>>,
) {
    let mut dev = match HaplyDevice::new(&http, &url).await {
        Ok(d) => d,
        Err(e) => {
            let _ = ready.send(Err(format!(
                "cannot reach Haply's Inverse Service ({e}): is it running, the Inverse3 plugged in?"
            )));
            return;
        }
    };
    // The service sends a full snapshot on connect; wait for an Inverse3.
    let deadline = tokio::time::Instant::now() + CONNECT_TIMEOUT;
    let id = loop {
        if let Ok(s) = dev.read_state().await
            && let Some(d) = s.inverse3.first()
        {
            break d.device_id.clone();
        }
        if tokio::time::Instant::now() >= deadline {
            let _ = ready.send(Err(
                "the Inverse Service answers but lists no Inverse3: plug it in and check Haply Hub"
                    .into(),
            ));
            return;
        }
        // Any frame makes the service answer with its state.
        let _ = dev.send_command().await;
        tokio::time::sleep(Duration::from_millis(20)).await;
    };
    let _ = ready.send(Ok(id.clone()));
    let mut tick = tokio::time::interval(FRAME);
    tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    let mut last_stamp = None;
    while !shared.stop.load(Ordering::Relaxed) {
        tick.tick().await;
        let (stamp, state) = {
            let s = dev.state.lock().await;
            let d = s.data.inverse3.iter().find(|d| d.device_id == id);
            (
                s.timestamp,
                d.and_then(|d| Some((d.state.cursor_position?, d.state.cursor_velocity))),
            )
        };
        if last_stamp != Some(stamp)
            && let Some((p, v)) = state
        {
            last_stamp = Some(stamp);
            let v = v.unwrap_or_default();
            shared.publish([p.x, p.y, p.z, v.x, v.y, v.z].map(f64::from));
        }
        let f = shared
            .force
            .each_ref()
            .map(|a| f64::from_bits(a.load(Ordering::Relaxed)) as f32);
        let input = vec![ForceInput {
            device_id: id.clone(),
            forces: Force {
                x: f[0],
                y: f[1],
                z: f[2],
            },
        }];
        if dev
            .update_force(input, Some(true), Some(true))
            .await
            .is_err()
        {
            shared.fault.store(FAULT_LOST, Ordering::Relaxed);
            return;
        }
    }
    let zero = vec![ForceInput {
        device_id: id,
        forces: Force::default(),
    }];
    let _ = dev.update_force(zero, Some(true), Some(true)).await;
    let _ = dev.shutdown().await;
}

impl Device for InverseDevice {
    fn spec(&self) -> DeviceSpec {
        self.spec
    }

    fn read(&mut self, clock: &TickClock) -> DeviceSample {
        let mut age_ns = u64::MAX;
        if let Some((v, stamp)) = self.shared.read()
            && stamp != 0
        {
            let p = [v[0], v[1], v[2]];
            let origin = *self.origin_m.get_or_insert(p);
            self.last.position_m = [0, 1, 2].map(|i| p[i] - origin[i]);
            self.last.velocity_m_s = [v[3], v[4], v[5]];
            age_ns = clock.now_ns.saturating_sub(stamp);
        }
        DeviceSample {
            input: self.last,
            age_ns,
        }
    }

    fn write(&mut self, _clock: &TickClock, out: &DeviceOutput) {
        for (slot, f) in self.shared.force.iter().zip(out.force_n) {
            slot.store(f.to_bits(), Ordering::Relaxed);
        }
    }

    fn fault(&self) -> Option<&'static str> {
        match self.shared.fault.load(Ordering::Relaxed) {
            FAULT_NONE => None,
            _ => Some("the connection to Haply's Inverse Service was lost"),
        }
    }

    fn describe(&self) -> String {
        self.name.clone()
    }
}

impl Drop for InverseDevice {
    fn drop(&mut self) {
        self.shared.stop.store(true, Ordering::Relaxed);
        if let Some(w) = self.worker.take() {
            let _ = w.join();
        }
    }
}
