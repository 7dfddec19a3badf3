//! The Haply Inverse3 as a `--device`: through Haply's Inverse Service
//! (the `haply` crate) when this build has the `haply` feature.

use anyhow::Result;
use hapticell_rt::device::{Device, DeviceSpec, Trajectory};

use crate::devices::DeviceLine;

/// The Inverse Service's default WebSocket address (its simulation
/// channel; HTTP is on the same port).
pub const DEFAULT_URL: &str = "ws://localhost:10001/";

/// Opens the Inverse3 at `url` (default [`DEFAULT_URL`]).
pub fn open(url: Option<&str>, spec: DeviceSpec) -> Result<Box<dyn Device>> {
    let url = url.unwrap_or(DEFAULT_URL);
    #[cfg(feature = "haply")]
    {
        let dev = hapticell_rt::device::haply::InverseDevice::connect(url, spec)
            .map_err(|e| anyhow::anyhow!("haply:{url}: {e}"))?;
        Ok(Box::new(dev))
    }
    #[cfg(not(feature = "haply"))]
    {
        let _ = spec;
        anyhow::bail!("haply:{url}: {NOT_BUILT}")
    }
}

#[cfg(not(feature = "haply"))]
const NOT_BUILT: &str = "this hapticell was built without Haply support; build it with `cargo build --release --features haply` (it needs OpenSSL's headers: apt-get install libssl-dev pkg-config)";

/// Starts the emulated Inverse Service, its hand following `path` (scene
/// positions, relative to `offset_m`), `step_s` per frame, and connects to
/// it.
pub fn open_emulator(
    path: Option<&Trajectory>,
    offset_m: [f64; 3],
    step_s: f64,
    spec: DeviceSpec,
) -> Result<Box<dyn Device>> {
    #[cfg(feature = "haply")]
    {
        use hapticell_rt::device::haply::{InverseDevice, InverseEmulator};
        let path = path.cloned();
        let hand = move |t: f64| match &path {
            Some(p) => {
                let q = p.sample(t).0;
                [0, 1, 2].map(|i| q[i] - offset_m[i])
            }
            None => [0.0; 3],
        };
        // The emulator's thread ends when the device disconnects.
        let emu = InverseEmulator::start(Box::new(hand), step_s, None)
            .map_err(|e| anyhow::anyhow!("haply-emulator: {e}"))?;
        let dev = InverseDevice::connect(emu.url(), spec)
            .map_err(|e| anyhow::anyhow!("haply-emulator: {e}"))?;
        Ok(Box::new(dev))
    }
    #[cfg(not(feature = "haply"))]
    {
        let _ = (path, offset_m, step_s, spec);
        anyhow::bail!("haply-emulator: {NOT_BUILT}")
    }
}

/// `hapticell devices`' line for the Inverse3: whether anything listens at
/// the service's address.
pub fn probe_line() -> DeviceLine {
    use std::net::{TcpStream, ToSocketAddrs};
    use std::time::Duration;
    let reachable = ("localhost", 10001)
        .to_socket_addrs()
        .ok()
        .into_iter()
        .flatten()
        .any(|a| TcpStream::connect_timeout(&a, Duration::from_millis(200)).is_ok());
    let built = cfg!(feature = "haply");
    DeviceLine {
        spec: "haply[:URL]".into(),
        state: if reachable {
            format!("an Inverse Service answers at {DEFAULT_URL}")
        } else {
            format!("no Inverse Service at {DEFAULT_URL}")
        },
        needs: if built {
            "Haply's Inverse Service (3.5 or later) running, the Inverse3 plugged in".into()
        } else {
            "a build with `--features haply`, and Haply's Inverse Service running".into()
        },
    }
}
