//! The Falcon as a [`Device`]: the link's set-up once, then one command
//! out and one status back per tick.
//!
//! Each tick [`FalconDevice::read`] drains what has arrived (without
//! waiting), reassembles the status packets, and turns the latest one's
//! encoder counts into the grip's position (the converged forward
//! kinematics, warm-started from the last pose); [`FalconDevice::write`]
//! turns the tick's force into motor commands and sends them with the
//! LEDs: blue while homing, green while the force is live, red when the
//! safety stage holds it at zero. Like libnifalcon, one command is in
//! flight at a time; a status that does not come within
//! [`KICK_AFTER_NS`] is given up and the next command sent.
//!
//! Frames: the device reports positions in the scene's axes, relative to
//! the workspace centre ([`WORKSPACE_CENTRE_M`]); the force pipeline's
//! scene offset puts that centre at the scene's tool start.
//! libnifalcon's `x` (right), `y` (up), `z` (toward the user) become the
//! scene's `x`, `z` and `-y`.
//!
//! Until the three axes are homed the encoders are not absolute: the
//! device reports no fresh data, so the watchdog holds the force at zero.
//! A USB error or an unplug is a fault ([`Device::fault`]): the device
//! goes silent and the run ends with the reason.

use std::time::Duration;

use super::firmware::{self, FirmwareError, FirmwareImage};
use super::ftdi::{Ftdi, LinkError, UsbLink};
use super::kinematics::{WORKSPACE_CENTRE_M, encoder_to_theta_rad, forward, motor_commands};
use super::packet::{
    FalconStatus, LED_BLUE, LED_GREEN, LED_RED, PACKET_BYTES, PacketParser, decode_status,
    encode_command,
};
use crate::device::{Device, DeviceInput, DeviceOutput, DeviceSample, DeviceSpec, TickClock};
use crate::protocol::STATUS_ACTIVE;

/// A command whose status has not come back after this long is given up
/// (ns).
pub const KICK_AFTER_NS: u64 = 3_000_000;
/// Low-pass time constant of the velocity estimate (s).
pub const VELOCITY_FILTER_S: f64 = 0.005;

/// How to bring a Falcon up.
#[derive(Debug, Clone)]
pub struct FalconConfig {
    /// The limits the force pipeline respects.
    pub spec: DeviceSpec,
    /// The firmware to load if the Falcon has none running.
    pub firmware: Option<FirmwareImage>,
    /// Longest the firmware upload may take.
    pub upload_timeout: Duration,
}

impl Default for FalconConfig {
    fn default() -> Self {
        Self {
            spec: DeviceSpec::falcon(),
            firmware: None,
            upload_timeout: Duration::from_secs(20),
        }
    }
}

/// Why a Falcon could not be brought up.
#[derive(Debug, thiserror::Error)]
pub enum FalconError {
    /// The firmware could not be loaded (or none was given).
    #[error(transparent)]
    Firmware(#[from] FirmwareError),
    /// The link failed during set-up.
    #[error("Falcon set-up: {0}")]
    Link(#[from] LinkError),
    /// The firmware was loaded but does not answer.
    #[error(
        "the Falcon took its firmware but does not answer commands: power-cycle it and try again"
    )]
    Silent,
}

/// Counters of a Falcon's run.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct FalconCounters {
    /// Commands sent.
    pub commands: u64,
    /// Status packets decoded.
    pub statuses: u64,
    /// Framed packets that failed to decode or did not end in `'>'`.
    pub malformed: u64,
    /// Commands given up after [`KICK_AFTER_NS`] without a status.
    pub kicks: u64,
    /// Statuses whose encoders no pose of the arms explains.
    pub unreachable: u64,
    /// Statuses read before the axes were homed.
    pub unhomed: u64,
}

/// A Novint Falcon over a [`UsbLink`] (the real one or the emulator).
pub struct FalconDevice<L: UsbLink> {
    ftdi: Ftdi<L>,
    spec: DeviceSpec,
    parser: PacketParser,
    latest: FalconStatus,
    /// Grip position in libnifalcon's frame (m): the warm start and the
    /// point the force is mapped at.
    grip_m: [f64; 3],
    reachable: bool,
    input: DeviceInput,
    fresh_ns: Option<u64>,
    in_flight_since_ns: Option<u64>,
    counters: FalconCounters,
    fault: Option<&'static str>,
    name: String,
}

impl<L: UsbLink> FalconDevice<L> {
    /// Brings the Falcon on `link` up: normal mode, a probe command, the
    /// firmware upload if none answers (from `cfg.firmware`), and a probe
    /// again.
    pub fn open(link: L, cfg: FalconConfig) -> Result<Self, FalconError> {
        let name = link.describe();
        let mut ftdi = Ftdi::new(link);
        ftdi.normal_mode()?;
        if probe(&mut ftdi)?.is_none() {
            let image = cfg.firmware.as_ref().ok_or(FirmwareError::Missing)?;
            firmware::upload(&mut ftdi, image, cfg.upload_timeout)?;
            if probe(&mut ftdi)?.is_none() {
                return Err(FalconError::Silent);
            }
        }
        Ok(Self {
            ftdi,
            spec: cfg.spec,
            parser: PacketParser::default(),
            latest: FalconStatus::default(),
            grip_m: WORKSPACE_CENTRE_M,
            reachable: false,
            input: DeviceInput::default(),
            fresh_ns: None,
            in_flight_since_ns: None,
            counters: FalconCounters::default(),
            fault: None,
            name,
        })
    }

    /// The link (the emulator's handle in tests).
    pub fn link(&self) -> &L {
        self.ftdi.link()
    }

    /// The counters so far.
    pub fn falcon_counters(&self) -> FalconCounters {
        self.counters
    }

    /// The latest status decoded.
    pub fn status(&self) -> FalconStatus {
        self.latest
    }

    fn set_fault(&mut self, e: LinkError) {
        if self.fault.is_none() {
            self.fault = Some(match e {
                LinkError::Disconnected => "the Falcon was unplugged",
                LinkError::Transfer => "a USB transfer to the Falcon failed",
                LinkError::Timeout => "the Falcon stopped answering",
            });
        }
    }

    /// Drains the link; returns whether a new status came.
    fn drain(&mut self) -> bool {
        let mut got = false;
        let mut buf = [0u8; 64];
        loop {
            let n = match self.ftdi.read(&mut buf) {
                Ok(n) => n,
                Err(e) => {
                    self.set_fault(e);
                    return got;
                }
            };
            if n == 0 {
                return got;
            }
            let (mut latest, mut decoded, mut bad) = (self.latest, false, 0u64);
            let before = self.parser.malformed();
            self.parser.feed(&buf[..n], |p| match decode_status(p) {
                Some(s) => {
                    latest = s;
                    decoded = true;
                }
                None => bad += 1,
            });
            self.counters.malformed += bad + (self.parser.malformed() - before);
            if decoded {
                self.latest = latest;
                self.counters.statuses += 1;
                got = true;
            }
        }
    }
}

impl<L: UsbLink> FalconDevice<L> {
    /// A new status at `now_ns`: buttons, and once homed the position
    /// (fresh) and the velocity.
    fn on_status(&mut self, now_ns: u64) {
        let s = self.latest;
        self.input.buttons = u32::from(s.buttons);
        if !s.all_homed() {
            self.counters.unhomed += 1;
            return;
        }
        let Some(g) = forward(s.encoders.map(encoder_to_theta_rad), self.grip_m) else {
            self.counters.unreachable += 1;
            self.reachable = false;
            return;
        };
        let p = scene_from_device([0, 1, 2].map(|i| g[i] - WORKSPACE_CENTRE_M[i]));
        if let Some(t0) = self.fresh_ns {
            let dt = now_ns.saturating_sub(t0) as f64 * 1e-9;
            if dt > 0.0 {
                let a = dt / (dt + VELOCITY_FILTER_S);
                for ((v, new), old) in self
                    .input
                    .velocity_m_s
                    .iter_mut()
                    .zip(p)
                    .zip(self.input.position_m)
                {
                    *v += a * ((new - old) / dt - *v);
                }
            }
        }
        self.grip_m = g;
        self.reachable = true;
        self.input.position_m = p;
        self.fresh_ns = Some(now_ns);
    }
}

/// Sends zero commands until a status answers (up to 10 tries, 100 ms
/// each); the status, or `None` if the firmware does not run.
fn probe<L: UsbLink>(ftdi: &mut Ftdi<L>) -> Result<Option<FalconStatus>, LinkError> {
    let mut parser = PacketParser::default();
    for _ in 0..10 {
        ftdi.write(&encode_command([0; 3], LED_BLUE, true))?;
        let mut buf = [0u8; 64];
        let start = std::time::Instant::now();
        while start.elapsed() < Duration::from_millis(100) {
            let n = ftdi.read(&mut buf)?;
            let mut found = None;
            parser.feed(&buf[..n], |p| found = decode_status(p).or(found));
            if found.is_some() {
                return Ok(found);
            }
            if n == 0 {
                std::thread::sleep(Duration::from_micros(200));
            }
        }
    }
    Ok(None)
}

/// libnifalcon's frame to the scene's axes.
pub fn scene_from_device(d: [f64; 3]) -> [f64; 3] {
    [d[0], -d[2], d[1]]
}

/// The scene's axes to libnifalcon's frame.
pub fn device_from_scene(s: [f64; 3]) -> [f64; 3] {
    [s[0], s[2], -s[1]]
}

impl<L: UsbLink> Device for FalconDevice<L> {
    fn spec(&self) -> DeviceSpec {
        self.spec
    }

    fn read(&mut self, clock: &TickClock) -> DeviceSample {
        if self.fault.is_none() && self.drain() {
            self.in_flight_since_ns = None;
            self.on_status(clock.now_ns);
        }
        DeviceSample {
            input: self.input,
            age_ns: self
                .fresh_ns
                .map_or(u64::MAX, |t| clock.now_ns.saturating_sub(t)),
        }
    }

    fn write(&mut self, clock: &TickClock, out: &DeviceOutput) {
        if self.fault.is_some() {
            return;
        }
        if let Some(t) = self.in_flight_since_ns {
            if clock.now_ns.saturating_sub(t) < KICK_AFTER_NS {
                return;
            }
            self.counters.kicks += 1;
        }
        let homed = self.latest.all_homed();
        let live = homed && self.reachable && out.status & STATUS_ACTIVE != 0;
        let motor = if live {
            motor_commands(self.grip_m, device_from_scene(out.force_n)).unwrap_or([0; 3])
        } else {
            [0; 3]
        };
        let leds = if !homed {
            LED_BLUE
        } else if live {
            LED_GREEN
        } else {
            LED_RED
        };
        let packet: [u8; PACKET_BYTES] = encode_command(motor, leds, true);
        match self.ftdi.write(&packet) {
            Ok(()) => {
                self.counters.commands += 1;
                self.in_flight_since_ns = Some(clock.now_ns);
            }
            Err(e) => self.set_fault(e),
        }
    }

    fn fault(&self) -> Option<&'static str> {
        self.fault
    }

    fn counters(&self) -> Vec<(&'static str, u64)> {
        let c = self.counters;
        vec![
            ("falcon_commands", c.commands),
            ("falcon_statuses", c.statuses),
            ("falcon_malformed", c.malformed),
            ("falcon_kicks", c.kicks),
            ("falcon_unreachable", c.unreachable),
            ("falcon_unhomed", c.unhomed),
        ]
    }

    fn describe(&self) -> String {
        self.name.clone()
    }
}
