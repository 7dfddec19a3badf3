//! The Haply Inverse3 as a `--device`: through Haply's Inverse Service
//! (the `haply` crate) when this build has the `haply` feature.

use anyhow::{Result, bail};
use hapticell_rt::device::{Device, DeviceSpec};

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
        bail!(
            "haply:{url}: this hapticell was built without Haply support; build it with `cargo build --release --features haply` (it needs OpenSSL's headers: apt-get install libssl-dev pkg-config)"
        )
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
