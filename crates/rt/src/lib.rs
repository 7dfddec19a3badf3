//! # hapticell-rt
//!
//! The real-time runtime of hapticell: a haptic thread ticking at a fixed
//! rate (default 1 kHz) on absolute deadlines, devices behind one trait
//! (scripted, UDP bridge, virtual), the watchdog and safety stage, session
//! recording and bit-exact replay, and run statistics. No GUI: viewers are
//! clients reading the lock-free snapshots.
//!
//! ```no_run
//! use hapticell_rt::device::{DeviceSpec, ScriptedDevice, Trajectory};
//! use hapticell_rt::runtime::{self, RunConfig};
//! use hapticell_rt::sim::SpringWall;
//!
//! let path = Trajectory::parse("0,0,0,0.01\n1,0,0,-0.01\n").unwrap();
//! let device = ScriptedDevice::new(path, DeviceSpec::falcon(), "press");
//! let cfg = RunConfig { duration_s: Some(1.0), ..RunConfig::default() };
//! let run = runtime::start(Box::new(SpringWall::new(0.0, 500.0)), Box::new(device), cfg).unwrap();
//! let (report, _sim) = run.join().unwrap();
//! println!("{} ticks at {:.1} Hz", report.ticks, report.achieved_hz);
//! ```

#![warn(missing_docs)]
//!
//! On the web (`wasm32`) there are no threads and no POSIX clock: the
//! real-time runtime ([`runtime`], [`clock`]) and the network client are
//! not built there; the simulations, the session assembly, the safety
//! stage, the buffers and the devices' data types are, and a caller steps
//! a [`Simulation`] in its own time.

#[cfg(not(target_arch = "wasm32"))]
pub mod client;
#[cfg(not(target_arch = "wasm32"))]
pub mod clock;
pub mod device;
pub mod protocol;
pub mod record;
pub mod ring;
#[cfg(not(target_arch = "wasm32"))]
pub mod runtime;
pub mod safety;
pub mod scene;
pub mod session;
pub mod sim;
pub mod stats;
pub mod triple;
pub mod two_loop;
pub mod two_rate;
pub mod workers;

#[cfg(not(target_arch = "wasm32"))]
pub use runtime::{Control, RtError, RunConfig, RunReport, Running, start};
pub use safety::SafetyConfig;
pub use sim::{SimOutput, Simulation, TissueState};
