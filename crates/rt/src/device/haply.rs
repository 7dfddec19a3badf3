//! The Haply Inverse3 through Haply's Inverse Service (this module is
//! built with the `haply` feature).
//!
//! The service answers each frame it receives with one state frame, so
//! the rate is the sender's: a worker thread sends the latest force and
//! takes the cursor's state every millisecond, over a WebSocket of its own
//! (`tungstenite`, blocking, with a read timeout) and with the service's
//! data model from Haply's `haply` crate (`ServiceData`, parsed as Haply's
//! client parses it). Haply's own async client is not used for the
//! connection: when the service closes it, the client's listener task
//! polls the finished stream in a loop that never yields (100% of a core,
//! and its stop signal is never seen), which a haptic machine cannot
//! afford. The haptic tick only reads and writes atomics behind a sequence
//! lock: it never waits on the network and allocates nothing.
//!
//! Frame: Haply's (right-handed, `x` to the user's right, `y` forward,
//! `z` up), which is the scene's; metres, metres per second, newtons. The
//! workspace centre is where the cursor is when the device connects: the
//! scene's tool start. A lost connection (an error, or no answer within
//! [`ANSWER_TIMEOUT`]) is a device fault.
//!
//! [`InverseEmulator`] is an Inverse Service of its own on a local port (one
//! simulated Inverse3: a grip of some mass held by a hand that follows a
//! script, pushed by the commanded force), so the whole path runs without
//! the device or Haply's service.

use std::net::TcpStream;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU8, AtomicU64, Ordering};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use haply::device_model::ServiceData;
use tungstenite::stream::MaybeTlsStream;
use tungstenite::{Message, WebSocket};

use super::seqlock::SeqWords;
use super::{Device, DeviceInput, DeviceOutput, DeviceSample, DeviceSpec, TickClock};
use crate::clock;

/// Longest wait for the service's first state.
const CONNECT_TIMEOUT: Duration = Duration::from_secs(3);
/// The worker's frame period.
const FRAME: Duration = Duration::from_millis(1);
/// A service that does not answer a frame within this is lost.
pub const ANSWER_TIMEOUT: Duration = Duration::from_millis(200);

const FAULT_NONE: u8 = 0;
const FAULT_LOST: u8 = 1;

/// The cursor (position and velocity as f64 bits, and the
/// `CLOCK_MONOTONIC` of the state, ns, 0 before the first) behind a
/// sequence lock; the force and the worker's flags in plain atomics.
#[derive(Debug, Default)]
struct Shared {
    cursor: SeqWords<7>,
    force: [AtomicU64; 3],
    stop: AtomicBool,
    fault: AtomicU8,
}

impl Shared {
    fn publish(&self, pos_vel: [f64; 6]) {
        let b = pos_vel.map(f64::to_bits);
        self.cursor
            .write([b[0], b[1], b[2], b[3], b[4], b[5], clock::mono_ns()]);
    }

    fn read(&self) -> Option<([f64; 6], u64)> {
        let w = self.cursor.read(64)?;
        Some(([0, 1, 2, 3, 4, 5].map(|i| f64::from_bits(w[i])), w[6]))
    }

    fn force(&self) -> [f64; 3] {
        self.force
            .each_ref()
            .map(|a| f64::from_bits(a.load(Ordering::Relaxed)))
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

type Socket = WebSocket<MaybeTlsStream<TcpStream>>;

impl InverseDevice {
    /// Connects to the service's WebSocket at `url` and takes its first
    /// Inverse3.
    pub fn connect(url: &str, spec: DeviceSpec) -> Result<Self, String> {
        let shared = Arc::new(Shared::default());
        let (tx, rx) = std::sync::mpsc::channel::<Result<String, String>>();
        let (url_w, sh) = (url.to_string(), shared.clone());
        let worker = std::thread::Builder::new()
            .name("haply".into())
            .spawn(move || worker(&url_w, &sh, &tx))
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

/// The cursor's position and velocity of device `id` (or the first) in a
/// state frame.
fn cursor(frame: &str, id: Option<&str>) -> Option<(String, [f64; 6])> {
    let data: ServiceData = serde_json::from_str(frame).ok()?;
    let d = data
        .inverse3
        .iter()
        .find(|d| id.is_none_or(|id| d.device_id == id))?;
    let p = d.state.cursor_position?;
    let v = d.state.cursor_velocity.unwrap_or_default();
    let pv = [p.x, p.y, p.z, v.x, v.y, v.z].map(f64::from);
    pv.iter()
        .all(|x| x.is_finite())
        .then(|| (d.device_id.clone(), pv))
}

/// One frame of the force command for device `id` (the service's JSON).
fn force_frame(id: &str, f: [f64; 3]) -> String {
    let f = f.map(|x| if x.is_finite() { x } else { 0.0 });
    serde_json::json!({
        "session": {},
        "inverse3": [{
            "device_id": id,
            "commands": {"set_cursor_force": {"vector": {"x": f[0], "y": f[1], "z": f[2]}, "execute": true}}
        }]
    })
    .to_string()
}

/// The next text frame, or `None` on a timeout, an error or a close.
fn next_text(ws: &mut Socket) -> Option<String> {
    loop {
        match ws.read() {
            Ok(Message::Text(t)) => return Some(t.as_str().to_owned()),
            Ok(Message::Close(_)) | Err(_) => return None,
            Ok(_) => {}
        }
    }
}

fn worker(url: &str, shared: &Shared, ready: &std::sync::mpsc::Sender<Result<String, String>>) {
    let mut ws = match tungstenite::connect(url) {
        Ok((ws, _)) => ws,
        Err(e) => {
            let _ = ready.send(Err(format!(
                "cannot reach Haply's Inverse Service at {url} ({e}): is it running, the Inverse3 plugged in?"
            )));
            return;
        }
    };
    if let MaybeTlsStream::Plain(s) = ws.get_ref() {
        let _ = s.set_read_timeout(Some(ANSWER_TIMEOUT));
        let _ = s.set_nodelay(true);
    }
    // The service sends a full snapshot on connect; any frame gets a state.
    let deadline = Instant::now() + CONNECT_TIMEOUT;
    let id = loop {
        if let Some((id, pv)) = next_text(&mut ws).and_then(|t| cursor(&t, None)) {
            shared.publish(pv);
            break id;
        }
        if Instant::now() >= deadline {
            let _ = ready.send(Err(
                "the Inverse Service answers but lists no Inverse3 with a position: plug it in and check Haply Hub"
                    .into(),
            ));
            return;
        }
        let _ = ws.send(Message::Text("{}".into()));
    };
    let _ = ready.send(Ok(id.clone()));
    let mut next = Instant::now();
    while !shared.stop.load(Ordering::Relaxed) {
        next += FRAME;
        if let Some(wait) = next.checked_duration_since(Instant::now()) {
            std::thread::sleep(wait);
        } else {
            next = Instant::now();
        }
        let sent = ws.send(Message::Text(force_frame(&id, shared.force()).into()));
        match sent.ok().and_then(|()| next_text(&mut ws)) {
            Some(t) => {
                if let Some((_, pv)) = cursor(&t, Some(&id)) {
                    shared.publish(pv);
                }
            }
            None => {
                shared.fault.store(FAULT_LOST, Ordering::Relaxed);
                return;
            }
        }
    }
    let _ = ws.send(Message::Text(force_frame(&id, [0.0; 3]).into()));
    let _ = ws.close(None);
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

/// Where the emulated Inverse3's cursor rests (m, Haply's frame): in front
/// of the device, above its base.
pub const EMULATOR_CENTRE_M: [f64; 3] = [0.0, -0.12, 0.15];

/// The emulated hand's target at a time (s), relative to
/// [`EMULATOR_CENTRE_M`] (m, Haply's frame).
pub type InverseHand = Box<dyn FnMut(f64) -> [f64; 3] + Send>;

/// A local Inverse Service with one simulated Inverse3.
pub struct InverseEmulator {
    url: String,
    frames: Arc<AtomicU64>,
    thread: Option<JoinHandle<()>>,
}

impl InverseEmulator {
    /// Serves one client on a free local port. Each frame the client sends
    /// advances the simulated grip `step_s` (its force held over the step)
    /// and is answered with one state frame, as the service does; after
    /// `close_after` frames, if given, the service closes the connection
    /// (a service that quits).
    pub fn start(
        mut hand: InverseHand,
        step_s: f64,
        close_after: Option<u64>,
    ) -> Result<Self, String> {
        let listener = std::net::TcpListener::bind("127.0.0.1:0")
            .map_err(|e| format!("cannot open the emulated Inverse Service: {e}"))?;
        let port = listener.local_addr().map_err(|e| e.to_string())?.port();
        let frames = Arc::new(AtomicU64::new(0));
        let counted = frames.clone();
        let thread = std::thread::Builder::new()
            .name("inverse-emulator".into())
            .spawn(move || {
                let Ok((tcp, _)) = listener.accept() else {
                    return;
                };
                let _ = tcp.set_nodelay(true);
                let Ok(mut ws) = tungstenite::accept(tcp) else {
                    return;
                };
                let (mut x, mut v) = (hand(0.0), [0.0f64; 3]);
                let mut t = 0.0;
                let frame = |x: [f64; 3], v: [f64; 3], f: [f64; 3], full: bool| {
                    let c = EMULATOR_CENTRE_M;
                    let p = |a: [f64; 3], off: [f64; 3]| {
                        serde_json::json!({"x": a[0] + off[0], "y": a[1] + off[1], "z": a[2] + off[2]})
                    };
                    let mut dev = serde_json::json!({
                        "device_id": "EMU1",
                        "state": {
                            "cursor_position": p(x, c),
                            "cursor_velocity": p(v, [0.0; 3]),
                            "current_cursor_force": p(f, [0.0; 3]),
                            "mode": "position"
                        },
                        "status": {"calibrated": true, "in_use": true, "power_supply": true, "ready": true, "started": true}
                    });
                    if full {
                        dev["config"] = serde_json::json!({
                            "type": "inverse3", "port": "emulated",
                            "device_info": {"id": "EMU1", "major_version": 0, "minor_version": 0, "device_type": 4, "uuid": "hapticell-emulator"},
                            "extended_device_id": "EMU1", "extended_firmware_version": "emulated",
                            "gravity_compensation": {"enabled": false, "scaling_factor": 1.0},
                            "handedness": "right", "torque_scaling": {"enabled": false}
                        });
                    }
                    serde_json::json!({"session_id": 1, "inverse3": [dev]}).to_string()
                };
                if ws.send(frame(x, v, [0.0; 3], true).into()).is_err() {
                    return;
                }
                while let Ok(msg) = ws.read() {
                    let tungstenite::Message::Text(text) = msg else {
                        continue;
                    };
                    let cmd: serde_json::Value =
                        serde_json::from_str(text.as_str()).unwrap_or_default();
                    let fv = &cmd["inverse3"][0]["commands"]["set_cursor_force"]["vector"];
                    let f = ["x", "y", "z"].map(|k| fv[k].as_f64().filter(|f| f.is_finite()).unwrap_or(0.0));
                    // The grip: 0.2 kg, held by a 500 N/m, 6 N s/m hand.
                    let target = hand(t + step_s);
                    for i in 0..3 {
                        let a = (f[i] + 500.0 * (target[i] - x[i]) - 6.0 * v[i]) / 0.2;
                        v[i] += a * step_s;
                        x[i] += v[i] * step_s;
                    }
                    t += step_s;
                    let n = counted.fetch_add(1, Ordering::Relaxed) + 1;
                    if close_after.is_some_and(|c| n >= c) {
                        let _ = ws.close(None);
                        return;
                    }
                    if ws.send(frame(x, v, f, false).into()).is_err() {
                        return;
                    }
                }
            })
            .map_err(|e| e.to_string())?;
        Ok(Self {
            url: format!("ws://127.0.0.1:{port}/"),
            frames,
            thread: Some(thread),
        })
    }

    /// The address to connect to.
    pub fn url(&self) -> &str {
        &self.url
    }

    /// Frames the emulated service has answered.
    pub fn frames(&self) -> u64 {
        self.frames.load(Ordering::Relaxed)
    }
}

impl Drop for InverseEmulator {
    fn drop(&mut self) {
        // The thread ends when its client disconnects; it is not waited
        // for if none ever connected.
        if let Some(t) = self.thread.take()
            && t.is_finished()
        {
            let _ = t.join();
        }
    }
}
