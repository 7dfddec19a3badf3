//! A software Falcon behind the same [`UsbLink`] as the real one: the FTDI
//! bridge (baud, latency, modem lines, purges, the two status bytes of
//! every IN packet), the DSP's boot loader (greeting, ready byte, echoed
//! upload) and Novint's firmware (one status packet per command), driving
//! a simulated arm.
//!
//! The arm is the grip as a point mass in libnifalcon's frame, pushed by
//! the motors (the command's torques through the kinematics, `F = J^T tau`)
//! and held by a hand: a spring and damper to the hand's position, which
//! follows a script (the scenario's tool path) or stays put. It stops at
//! the edge of the reachable workspace. Time advances a fixed step per
//! command, so a run is reproducible.
//!
//! Faults for tests: [`EmulatorHandle::drop_statuses`] (a reply lost),
//! [`EmulatorHandle::corrupt_statuses`] (a reply malformed),
//! [`EmulatorHandle::unplug`] (every transfer fails from then on).

use std::collections::VecDeque;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU32, AtomicU64, Ordering};

use super::firmware::{HELLO, HELLO_REPLY, NVENT_FIRMWARE_BYTES, READY};
use super::ftdi::{LinkError, STATUS_BYTES, USB_PACKET_BYTES, UsbLink, request};
use super::kinematics::{
    WORKSPACE_CENTRE_M, command_torques, encoder_to_theta_rad, forward, grip_force, inverse,
    theta_to_encoder,
};
use super::packet::{FalconStatus, PACKET_BYTES, PacketParser, decode_command, encode_status};

/// The FTDI chip's buffer towards the host (bytes).
const FTDI_BUFFER_BYTES: usize = 256;

/// Where the simulated hand wants the grip at a time (s), in libnifalcon's
/// frame (m).
pub type HandPath = Box<dyn FnMut(f64) -> [f64; 3] + Send>;

/// The simulated Falcon's set-up.
pub struct EmulatorConfig {
    /// Whether the firmware is already running (a Falcon loaded by an
    /// earlier run); otherwise the boot loader waits for an upload of
    /// `firmware_bytes`.
    pub firmware_loaded: bool,
    /// The image size the boot loader expects (bytes).
    pub firmware_bytes: usize,
    /// Emulated time per command (s): the host's tick.
    pub step_s: f64,
    /// Effective mass of the grip and arms (kg).
    pub arm_mass_kg: f64,
    /// Friction of the arms (N s/m).
    pub arm_damping_n_s_per_m: f64,
    /// Stiffness of the hand holding the grip (N/m).
    pub hand_stiffness_n_per_m: f64,
    /// Damping of the hand (N s/m).
    pub hand_damping_n_s_per_m: f64,
    /// Time in homing mode before the axes report homed (s).
    pub homing_s: f64,
    /// The hand's path; `None` holds the workspace centre.
    pub hand: Option<HandPath>,
}

impl Default for EmulatorConfig {
    fn default() -> Self {
        Self {
            firmware_loaded: true,
            firmware_bytes: NVENT_FIRMWARE_BYTES,
            step_s: 1e-3,
            arm_mass_kg: 0.15,
            arm_damping_n_s_per_m: 1.0,
            hand_stiffness_n_per_m: 500.0,
            hand_damping_n_s_per_m: 6.0,
            homing_s: 0.02,
            hand: None,
        }
    }
}

/// Fault injection and observation from another thread.
#[derive(Debug, Clone, Default)]
pub struct EmulatorHandle {
    shared: Arc<Shared>,
}

#[derive(Debug, Default)]
struct Shared {
    drop: AtomicU32,
    corrupt: AtomicU32,
    unplugged: AtomicBool,
    commands: AtomicU64,
    uploaded: AtomicU64,
    /// Grip position (m, libnifalcon's frame) and motor force (N), as bits.
    grip: [AtomicU64; 3],
    force: [AtomicU64; 3],
    leds: AtomicU32,
}

impl EmulatorHandle {
    /// Loses the next `n` status packets.
    pub fn drop_statuses(&self, n: u32) {
        self.shared.drop.fetch_add(n, Ordering::Relaxed);
    }
    /// Sends the next `n` status packets malformed (a broken end byte).
    pub fn corrupt_statuses(&self, n: u32) {
        self.shared.corrupt.fetch_add(n, Ordering::Relaxed);
    }
    /// Unplugs the device: every transfer fails from now on.
    pub fn unplug(&self) {
        self.shared.unplugged.store(true, Ordering::Relaxed);
    }
    /// Commands the firmware has answered.
    pub fn commands(&self) -> u64 {
        self.shared.commands.load(Ordering::Relaxed)
    }
    /// Image bytes the boot loader has received.
    pub fn uploaded_bytes(&self) -> u64 {
        self.shared.uploaded.load(Ordering::Relaxed)
    }
    /// The grip's position (m, libnifalcon's frame).
    pub fn grip_m(&self) -> [f64; 3] {
        self.shared
            .grip
            .each_ref()
            .map(|a| f64::from_bits(a.load(Ordering::Relaxed)))
    }
    /// The force the motors put on the grip (N, libnifalcon's frame).
    pub fn motor_force_n(&self) -> [f64; 3] {
        self.shared
            .force
            .each_ref()
            .map(|a| f64::from_bits(a.load(Ordering::Relaxed)))
    }
    /// The LED bits of the last command.
    pub fn leds(&self) -> u8 {
        self.shared.leds.load(Ordering::Relaxed) as u8
    }
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Stage {
    /// Power-up: the boot loader waits for the DTR pulse and the greeting.
    Boot { pulsed: bool },
    /// Greeted: waiting for the ready byte at the upload baud.
    Greeted,
    /// Receiving the image.
    Upload { received: usize },
    /// Novint's firmware runs.
    Running,
}

/// The emulated Falcon (a [`UsbLink`]).
pub struct FalconEmulator {
    cfg: EmulatorConfig,
    handle: EmulatorHandle,
    stage: Stage,
    baud: u16,
    dtr: bool,
    /// Payload bytes waiting for the host.
    to_host: VecDeque<u8>,
    parser: PacketParser,
    polls: u32,
    // The arm.
    t_s: f64,
    x_m: [f64; 3],
    v_m_s: [f64; 3],
    motor: [i16; 3],
    homing_for_s: f64,
}

impl FalconEmulator {
    /// A Falcon at power-up (or with its firmware running), and its handle.
    pub fn new(cfg: EmulatorConfig) -> (Self, EmulatorHandle) {
        let handle = EmulatorHandle::default();
        let stage = if cfg.firmware_loaded {
            Stage::Running
        } else {
            Stage::Boot { pulsed: false }
        };
        let mut e = Self {
            cfg,
            handle: handle.clone(),
            stage,
            baud: request::BAUD_9600,
            dtr: false,
            to_host: VecDeque::with_capacity(FTDI_BUFFER_BYTES.max(NVENT_FIRMWARE_BYTES)),
            parser: PacketParser::default(),
            polls: 0,
            t_s: 0.0,
            x_m: WORKSPACE_CENTRE_M,
            v_m_s: [0.0; 3],
            motor: [0; 3],
            homing_for_s: 0.0,
        };
        if let Some(h) = e.cfg.hand.as_mut() {
            let p = h(0.0);
            if inverse(p).is_some() {
                e.x_m = p;
            }
        }
        e.publish([0.0; 3]);
        (e, handle)
    }

    fn check(&self) -> Result<(), LinkError> {
        if self.handle.shared.unplugged.load(Ordering::Relaxed) {
            Err(LinkError::Disconnected)
        } else {
            Ok(())
        }
    }

    fn publish(&self, force: [f64; 3]) {
        let shared = &self.handle.shared;
        for ((g, f), (x, fv)) in shared
            .grip
            .iter()
            .zip(&shared.force)
            .zip(self.x_m.iter().zip(force))
        {
            g.store(x.to_bits(), Ordering::Relaxed);
            f.store(fv.to_bits(), Ordering::Relaxed);
        }
    }

    /// Advances the arm one command step under the motor torques.
    fn step_arm(&mut self) -> [f64; 3] {
        let dt = self.cfg.step_s;
        let hand = match self.cfg.hand.as_mut() {
            Some(h) => (h(self.t_s), h(self.t_s + dt)),
            None => (WORKSPACE_CENTRE_M, WORKSPACE_CENTRE_M),
        };
        let hand_v = [0, 1, 2].map(|i| (hand.1[i] - hand.0[i]) / dt);
        let motor = grip_force(self.x_m, command_torques(self.motor)).unwrap_or([0.0; 3]);
        const SUBSTEPS: usize = 10;
        let h = dt / SUBSTEPS as f64;
        for s in 0..SUBSTEPS {
            let a = (s as f64 + 0.5) / SUBSTEPS as f64;
            let mut next = self.x_m;
            for i in 0..3 {
                let target = hand.0[i] + a * (hand.1[i] - hand.0[i]);
                let f = motor[i]
                    + self.cfg.hand_stiffness_n_per_m * (target - self.x_m[i])
                    + self.cfg.hand_damping_n_s_per_m * (hand_v[i] - self.v_m_s[i])
                    - self.cfg.arm_damping_n_s_per_m * self.v_m_s[i];
                self.v_m_s[i] += h * f / self.cfg.arm_mass_kg;
                next[i] = self.x_m[i] + h * self.v_m_s[i];
            }
            if inverse(next).is_some() {
                self.x_m = next;
            } else {
                // The arms' stops.
                self.v_m_s = [0.0; 3];
            }
        }
        self.t_s += dt;
        motor
    }

    fn status(&self) -> FalconStatus {
        let q = inverse(self.x_m);
        let encoders = [0, 1, 2].map(|i| {
            q.and_then(|q| theta_to_encoder(q.theta1[i]))
                .unwrap_or_default()
        });
        let homed = self.homing_for_s >= self.cfg.homing_s;
        FalconStatus {
            encoders,
            buttons: 0,
            homed: [homed; 3],
        }
    }

    /// The firmware's answer to one command packet.
    fn on_command(&mut self, packet: &[u8; PACKET_BYTES]) {
        let Some((motor, leds, homing)) = decode_command(packet) else {
            return; // the firmware ignores what it cannot parse
        };
        self.motor = motor;
        self.homing_for_s = if homing {
            self.homing_for_s + self.cfg.step_s
        } else {
            0.0
        };
        let force = self.step_arm();
        self.publish(force);
        let shared = &self.handle.shared;
        shared.leds.store(u32::from(leds), Ordering::Relaxed);
        shared.commands.fetch_add(1, Ordering::Relaxed);
        let mut reply = encode_status(&self.status());
        if take_one(&shared.drop) {
            return;
        }
        if take_one(&shared.corrupt) {
            reply[15] = b'#';
        }
        // The FTDI's receive buffer: a host that stops reading loses data.
        if self.to_host.len() + PACKET_BYTES <= FTDI_BUFFER_BYTES {
            self.to_host.extend(reply);
        }
    }

    fn on_bytes(&mut self, data: &[u8]) {
        match self.stage {
            Stage::Boot { pulsed } => {
                if pulsed && self.baud == request::BAUD_9600 && data == HELLO {
                    self.to_host.extend(HELLO_REPLY);
                    self.stage = Stage::Greeted;
                }
            }
            Stage::Greeted => {
                if self.baud == request::BAUD_FIRMWARE && !self.dtr && data == [READY] {
                    self.to_host.push_back(READY);
                    self.stage = Stage::Upload { received: 0 };
                }
            }
            Stage::Upload { received } => {
                if self.baud != request::BAUD_FIRMWARE {
                    return;
                }
                let take = data.len().min(self.cfg.firmware_bytes - received);
                self.to_host.extend(&data[..take]);
                let received = received + take;
                self.handle
                    .shared
                    .uploaded
                    .store(received as u64, Ordering::Relaxed);
                self.stage = if received == self.cfg.firmware_bytes {
                    Stage::Running
                } else {
                    Stage::Upload { received }
                };
            }
            Stage::Running => {
                if self.baud != request::BAUD_NORMAL {
                    return; // garbage at the wrong baud
                }
                let mut parser = std::mem::take(&mut self.parser);
                let mut packets = [[0u8; PACKET_BYTES]; 4];
                let mut n = 0;
                parser.feed(data, |p| {
                    if n < packets.len() {
                        packets[n] = *p;
                        n += 1;
                    }
                });
                self.parser = parser;
                for p in &packets[..n] {
                    self.on_command(p);
                }
            }
        }
    }
}

fn take_one(counter: &AtomicU32) -> bool {
    counter
        .fetch_update(Ordering::Relaxed, Ordering::Relaxed, |n| n.checked_sub(1))
        .is_ok()
}

impl UsbLink for FalconEmulator {
    fn control(&mut self, req: u8, value: u16) -> Result<(), LinkError> {
        self.check()?;
        match (req, value) {
            (request::RESET, request::PURGE_RX) => {
                self.to_host.clear();
                self.parser.clear();
            }
            (request::BAUD, b) => self.baud = b,
            (request::MODEM_CTRL, request::DTR_HIGH) => {
                if !self.dtr && matches!(self.stage, Stage::Boot { .. }) {
                    self.stage = Stage::Boot { pulsed: true };
                }
                self.dtr = true;
            }
            (request::MODEM_CTRL, request::DTR_LOW) => self.dtr = false,
            _ => {}
        }
        Ok(())
    }

    fn bulk_out(&mut self, data: &[u8]) -> Result<(), LinkError> {
        self.check()?;
        if data.len() > USB_PACKET_BYTES {
            return Err(LinkError::Transfer);
        }
        self.on_bytes(data);
        Ok(())
    }

    fn bulk_in(&mut self, packet: &mut [u8; USB_PACKET_BYTES]) -> Result<Option<usize>, LinkError> {
        self.check()?;
        // FTDI modem status (CTS, DSR) and line status (THRE, TEMT).
        packet[0] = 0x31;
        packet[1] = 0x60;
        if self.to_host.is_empty() {
            // An idle FTDI still sends its two status bytes now and then.
            self.polls = self.polls.wrapping_add(1);
            return Ok(self.polls.is_multiple_of(4).then_some(STATUS_BYTES));
        }
        let n = self.to_host.len().min(USB_PACKET_BYTES - STATUS_BYTES);
        for (dst, b) in packet[STATUS_BYTES..]
            .iter_mut()
            .zip(self.to_host.drain(..n))
        {
            *dst = b;
        }
        Ok(Some(STATUS_BYTES + n))
    }

    fn describe(&self) -> String {
        "falcon-emulator".into()
    }
}

/// The grip position the emulator's encoders stand for (a check for tests:
/// the driver's position should equal it within an encoder count).
pub fn encoder_position_m(status: &FalconStatus) -> Option<[f64; 3]> {
    forward(
        status.encoders.map(encoder_to_theta_rad),
        WORKSPACE_CENTRE_M,
    )
}
