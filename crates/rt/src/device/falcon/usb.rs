//! The real Falcon's [`UsbLink`], over `nusb` (pure-Rust USB, no libusb).
//!
//! Bulk transfers are queued and reaped without waiting: four IN
//! transfers of one packet each stay submitted, and finished OUT buffers
//! are reused, so a tick neither blocks nor allocates once running.

use std::time::Duration;

use nusb::transfer::{Buffer, Bulk, ControlOut, ControlType, In, Out, Recipient, TransferError};
use nusb::{Endpoint, MaybeFuture};

use super::ftdi::{EP_IN, EP_OUT, LinkError, PRODUCT_ID, USB_PACKET_BYTES, UsbLink, VENDOR_ID};

const IN_FLIGHT_READS: usize = 4;
const OUT_BUFFERS: usize = 8;
const CONTROL_TIMEOUT: Duration = Duration::from_millis(1000);

/// A Falcon on the USB bus.
#[derive(Debug, Clone)]
pub struct FalconUsbInfo {
    /// Its place among the Falcons found, from 0 (`--device falcon:N`).
    pub index: usize,
    /// Bus and port, e.g. `bus 1 address 4`.
    pub location: String,
    /// The USB serial number, if it reports one.
    pub serial: Option<String>,
}

/// The Falcons on the bus, in enumeration order.
pub fn list() -> Result<Vec<FalconUsbInfo>, String> {
    let devices = nusb::list_devices()
        .wait()
        .map_err(|e| format!("cannot list USB devices: {e}"))?;
    Ok(devices
        .filter(|d| d.vendor_id() == VENDOR_ID && d.product_id() == PRODUCT_ID)
        .enumerate()
        .map(|(index, d)| FalconUsbInfo {
            index,
            location: format!("bus {} address {}", d.busnum(), d.device_address()),
            serial: d.serial_number().map(str::to_owned),
        })
        .collect())
}

/// The USB link to a Falcon.
pub struct NusbLink {
    interface: nusb::Interface,
    reader: Endpoint<Bulk, In>,
    writer: Endpoint<Bulk, Out>,
    free_out: Vec<Buffer>,
    name: String,
}

fn link_error(e: TransferError) -> LinkError {
    match e {
        TransferError::Disconnected => LinkError::Disconnected,
        _ => LinkError::Transfer,
    }
}

impl NusbLink {
    /// Opens the `index`-th Falcon (from 0) and claims its interface.
    pub fn open(index: usize) -> Result<Self, String> {
        let devices = nusb::list_devices()
            .wait()
            .map_err(|e| format!("no Falcon: this machine's USB devices cannot be listed ({e})"))?;
        let mut falcons =
            devices.filter(|d| d.vendor_id() == VENDOR_ID && d.product_id() == PRODUCT_ID);
        let Some(info) = falcons.nth(index) else {
            return Err(format!(
                "no Falcon number {index} on USB (FTDI {VENDOR_ID:04x}:{PRODUCT_ID:04x}): is it plugged in and powered? `hapticell devices` lists what is seen"
            ));
        };
        let name = format!(
            "falcon:{index} (bus {} address {})",
            info.busnum(),
            info.device_address()
        );
        let denied = |e: nusb::Error| {
            format!(
                "cannot open {name}: {e} (on Linux, install the udev rule in docs/devices.md and replug the Falcon)"
            )
        };
        let device = info.open().wait().map_err(denied)?;
        let interface = device
            .detach_and_claim_interface(0)
            .wait()
            .map_err(denied)?;
        let reader = interface
            .endpoint::<Bulk, In>(EP_IN)
            .map_err(|e| format!("{name}: IN endpoint: {e}"))?;
        let writer = interface
            .endpoint::<Bulk, Out>(EP_OUT)
            .map_err(|e| format!("{name}: OUT endpoint: {e}"))?;
        let free_out = (0..OUT_BUFFERS)
            .map(|_| writer.allocate(USB_PACKET_BYTES))
            .collect();
        let mut link = Self {
            interface,
            reader,
            writer,
            free_out,
            name,
        };
        for _ in 0..IN_FLIGHT_READS {
            let b = link.reader.allocate(USB_PACKET_BYTES);
            link.reader.submit(b);
        }
        Ok(link)
    }

    /// Takes finished OUT transfers back into the free list.
    fn reap_writes(&mut self) -> Result<(), LinkError> {
        while self.writer.pending() > 0 {
            let Some(c) = self.writer.wait_next_complete(Duration::ZERO) else {
                break;
            };
            c.status.map_err(link_error)?;
            let mut b = c.buffer;
            b.clear();
            self.free_out.push(b);
        }
        Ok(())
    }
}

impl UsbLink for NusbLink {
    fn control(&mut self, request: u8, value: u16) -> Result<(), LinkError> {
        self.interface
            .control_out(
                ControlOut {
                    control_type: ControlType::Vendor,
                    recipient: Recipient::Device,
                    request,
                    value,
                    index: 0,
                    data: &[],
                },
                CONTROL_TIMEOUT,
            )
            .wait()
            .map_err(link_error)
    }

    fn bulk_out(&mut self, data: &[u8]) -> Result<(), LinkError> {
        self.reap_writes()?;
        let Some(mut b) = self.free_out.pop() else {
            // Every buffer is still queued: the device has stopped taking data.
            return Err(LinkError::Timeout);
        };
        b.extend_from_slice(&data[..data.len().min(USB_PACKET_BYTES)]);
        self.writer.submit(b);
        Ok(())
    }

    fn bulk_in(&mut self, packet: &mut [u8; USB_PACKET_BYTES]) -> Result<Option<usize>, LinkError> {
        let Some(c) = self.reader.wait_next_complete(Duration::ZERO) else {
            return Ok(None);
        };
        c.status.map_err(link_error)?;
        let n = c.actual_len.min(USB_PACKET_BYTES);
        packet[..n].copy_from_slice(&c.buffer[..n]);
        let mut b = c.buffer;
        b.clear();
        b.set_requested_len(USB_PACKET_BYTES);
        self.reader.submit(b);
        Ok(Some(n))
    }

    fn describe(&self) -> String {
        self.name.clone()
    }
}
