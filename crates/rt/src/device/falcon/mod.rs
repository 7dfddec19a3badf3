//! The Novint Falcon, natively: no libnifalcon, no CHAI3D.
//!
//! After libnifalcon's split, each part on its own:
//!
//! * [`ftdi`]: the transport, the FTDI bridge over a [`UsbLink`] (the real
//!   device through `nusb` in [`usb`], or the [`emulator`]);
//! * [`firmware`]: loading Novint's firmware image (which the user
//!   supplies) through the DSP's boot loader;
//! * [`packet`]: the firmware's 16-byte command and status packets;
//! * [`kinematics`]: encoders to the grip's position and the grip's force
//!   to motor commands;
//! * [`driver`]: all of them as a [`crate::device::Device`].
//!
//! The public functions [`position_m`], [`motor_commands`],
//! [`encode_command`] and [`decode_status`] are the ones to check against
//! libnifalcon's own numbers.

pub mod driver;
pub mod emulator;
pub mod firmware;
pub mod ftdi;
pub mod kinematics;
pub mod packet;
#[cfg(not(target_arch = "wasm32"))]
pub mod usb;

pub use driver::{FalconConfig, FalconCounters, FalconDevice, FalconError};
pub use emulator::{EmulatorConfig, EmulatorHandle, FalconEmulator};
pub use firmware::{FirmwareError, FirmwareImage};
pub use ftdi::{LinkError, UsbLink};
pub use kinematics::{motor_commands, position_m};
pub use packet::{FalconStatus, LED_BLUE, LED_GREEN, LED_RED, decode_status, encode_command};
