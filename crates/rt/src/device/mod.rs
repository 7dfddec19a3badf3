//! Haptic devices behind one trait (after CHAI3D's `cGenericHapticDevice`):
//! position, velocity and buttons in; force out; a specification the force
//! pipeline respects.
//!
//! * [`ScriptedDevice`]: a trajectory of `t,x,y,z` keyframes, linear in
//!   between (tests, benchmarks, reproducible experiments);
//! * [`UdpDevice`]: a real device's driver process streaming over the
//!   hapticell device protocol ([`crate::protocol`]);
//! * [`VirtualDevice`]: positions set from another thread (the viewer's
//!   mouse);
//! * [`falcon::FalconDevice`]: a Novint Falcon over USB, natively, or the
//!   [`falcon::FalconEmulator`] speaking the same wire protocol.
//!
//! `read` and `write` are called inside the haptic tick: implementations
//! must not block, allocate or log.

pub mod falcon;
#[cfg(feature = "haply")]
pub mod haply;
mod scripted;
mod seqlock;
mod udp;
mod virtual_device;

pub use scripted::{
    MAX_COORDINATE_M, MAX_TIME_S, MAX_TRAJECTORY_BYTES, ScriptError, ScriptedDevice, Trajectory,
};
pub use udp::{UdpConfig, UdpCounters, UdpDevice};
pub use virtual_device::{VirtualDevice, VirtualHandle};

/// The limits of a device, which the force pipeline respects: the
/// engine's one specification (its presets, `falcon` and `touch`, are the
/// values CHAI3D's drivers report).
pub use hapticell_core::haptics::DeviceSpec;

/// One reading of the device.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct DeviceInput {
    /// Tool position (m).
    pub position_m: [f64; 3],
    /// Tool velocity (m/s).
    pub velocity_m_s: [f64; 3],
    /// Button bits.
    pub buttons: u32,
}

/// A reading with its age: how long ago the device last produced new data.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DeviceSample {
    /// The latest input (the last good one if nothing new came).
    pub input: DeviceInput,
    /// Nanoseconds since the device last delivered fresh data; `u64::MAX`
    /// if it never has. The watchdog calls the device silent past its
    /// timeout.
    pub age_ns: u64,
}

/// The clock of the tick being run.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TickClock {
    /// Tick index, from 0.
    pub tick: u64,
    /// Nominal time of the tick: `tick * dt` (s). Scripted devices follow
    /// this, so a run is reproducible whatever the scheduler does.
    pub t_s: f64,
    /// `CLOCK_MONOTONIC` when the tick started (ns).
    pub now_ns: u64,
}

/// What the runtime sends to the device each tick.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct DeviceOutput {
    /// The force to render (N), after the safety stage.
    pub force_n: [f64; 3],
    /// `protocol::STATUS_*` bits.
    pub status: u32,
}

/// A haptic device.
pub trait Device: Send {
    /// The device's limits.
    fn spec(&self) -> DeviceSpec;
    /// Reads the device for the tick `clock` (inside the tick: no blocking,
    /// allocation or logging).
    fn read(&mut self, clock: &TickClock) -> DeviceSample;
    /// Sends the tick's force (inside the tick).
    fn write(&mut self, clock: &TickClock, out: &DeviceOutput);
    /// A fault that ends the run (a USB error, an unplug), checked after
    /// each tick's write; `None` while the device works. The device should
    /// also go silent, so the watchdog ramps the force to zero.
    fn fault(&self) -> Option<&'static str> {
        None
    }
    /// Counters for the run's report, as `(name, value)` (called after the
    /// run, may allocate).
    fn counters(&self) -> Vec<(&'static str, u64)> {
        Vec::new()
    }
    /// A short description for reports, e.g. `scripted:press.csv`.
    fn describe(&self) -> String;
}
