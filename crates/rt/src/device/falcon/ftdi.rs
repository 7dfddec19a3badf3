//! The Falcon's USB side: an FTDI serial bridge (VID 0x0403, PID 0xCB48).
//!
//! [`UsbLink`] is the transport: vendor control requests and the two bulk
//! endpoints, nothing more; the real device ([`super::usb::NusbLink`]) and
//! the emulator ([`super::emulator::FalconEmulator`]) both implement it.
//! [`Ftdi`] speaks FTDI over any link: the modem-status bytes that start
//! every IN packet, the baud, latency and modem-line requests, and the
//! two set-ups the Falcon uses (firmware loading at 9600 then ~140 kbaud,
//! normal mode at 1.5 Mbaud with a 1 ms latency timer).

use std::time::{Duration, Instant};

/// FTDI's USB vendor id.
pub const VENDOR_ID: u16 = 0x0403;
/// The Falcon's product id.
pub const PRODUCT_ID: u16 = 0xCB48;
/// Bulk OUT endpoint (host to device).
pub const EP_OUT: u8 = 0x02;
/// Bulk IN endpoint (device to host).
pub const EP_IN: u8 = 0x81;
/// A full-speed bulk packet (bytes).
pub const USB_PACKET_BYTES: usize = 64;
/// Modem and line status bytes the FTDI puts before every IN packet.
pub const STATUS_BYTES: usize = 2;

/// FTDI vendor requests (`bmRequestType` 0x40, `wIndex` 0).
pub mod request {
    /// Reset or purge: `wValue` 0 reset, 1 purge RX, 2 purge TX.
    pub const RESET: u8 = 0x00;
    /// Modem control: DTR and RTS.
    pub const MODEM_CTRL: u8 = 0x01;
    /// Flow control (`wValue` 0: none).
    pub const FLOW_CTRL: u8 = 0x02;
    /// Baud divisor.
    pub const BAUD: u8 = 0x03;
    /// Line properties (`wValue` 8: 8 data bits, no parity, 1 stop bit).
    pub const DATA: u8 = 0x04;
    /// Latency timer (ms).
    pub const LATENCY: u8 = 0x09;

    /// `RESET` value: purge the receive buffer.
    pub const PURGE_RX: u16 = 1;
    /// `RESET` value: purge the transmit buffer.
    pub const PURGE_TX: u16 = 2;
    /// `MODEM_CTRL` values.
    pub const DTR_HIGH: u16 = 0x0101;
    /// `MODEM_CTRL`: DTR low.
    pub const DTR_LOW: u16 = 0x0100;
    /// `MODEM_CTRL`: RTS low.
    pub const RTS_LOW: u16 = 0x0200;
    /// `BAUD` divisor for 9600 baud.
    pub const BAUD_9600: u16 = 0x4138;
    /// `BAUD` divisor for the firmware upload (3 MHz / 21, ~142.9 kbaud).
    pub const BAUD_FIRMWARE: u16 = 0x0015;
    /// `BAUD` divisor for normal mode (3 MHz / 2, 1.5 Mbaud).
    pub const BAUD_NORMAL: u16 = 0x0002;
    /// `DATA`: 8N1.
    pub const DATA_8N1: u16 = 0x0008;
}

/// A transport failure.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum LinkError {
    /// The device is gone (unplugged).
    #[error("the device was unplugged")]
    Disconnected,
    /// A transfer failed (stall, I/O error).
    #[error("a USB transfer failed")]
    Transfer,
    /// Nothing came back in time.
    #[error("the device did not answer in time")]
    Timeout,
}

/// A USB link to an FTDI device: vendor control requests out, bulk packets
/// both ways. Bulk calls never block: `bulk_out` queues, `bulk_in` returns
/// a packet only if one has arrived.
pub trait UsbLink: Send {
    /// A vendor OUT control request without data (`bmRequestType` 0x40,
    /// `wIndex` 0).
    fn control(&mut self, request: u8, value: u16) -> Result<(), LinkError>;
    /// Queues `data` (at most [`USB_PACKET_BYTES`]) on [`EP_OUT`].
    fn bulk_out(&mut self, data: &[u8]) -> Result<(), LinkError>;
    /// The next packet from [`EP_IN`] into `packet`, its length (the two
    /// status bytes included), or `None` when none has arrived.
    fn bulk_in(&mut self, packet: &mut [u8; USB_PACKET_BYTES]) -> Result<Option<usize>, LinkError>;
    /// A short description (`usb 1-4`, `emulator`).
    fn describe(&self) -> String;
}

impl<L: UsbLink + ?Sized> UsbLink for Box<L> {
    fn control(&mut self, request: u8, value: u16) -> Result<(), LinkError> {
        (**self).control(request, value)
    }
    fn bulk_out(&mut self, data: &[u8]) -> Result<(), LinkError> {
        (**self).bulk_out(data)
    }
    fn bulk_in(&mut self, packet: &mut [u8; USB_PACKET_BYTES]) -> Result<Option<usize>, LinkError> {
        (**self).bulk_in(packet)
    }
    fn describe(&self) -> String {
        (**self).describe()
    }
}

/// FTDI over a [`UsbLink`]: the payload without the status bytes.
pub struct Ftdi<L> {
    link: L,
    /// Payload bytes received but not yet taken.
    pending: [u8; USB_PACKET_BYTES],
    pending_at: usize,
    pending_len: usize,
}

impl<L: UsbLink> Ftdi<L> {
    /// Wraps a link.
    pub fn new(link: L) -> Self {
        Self {
            link,
            pending: [0; USB_PACKET_BYTES],
            pending_at: 0,
            pending_len: 0,
        }
    }

    /// The link.
    pub fn link(&self) -> &L {
        &self.link
    }

    /// The link, mutably (the emulator's fault injection in tests).
    pub fn link_mut(&mut self) -> &mut L {
        &mut self.link
    }

    /// A vendor request.
    pub fn control(&mut self, request: u8, value: u16) -> Result<(), LinkError> {
        self.link.control(request, value)
    }

    /// Empties both FTDI buffers and drops what this side held.
    pub fn purge(&mut self) -> Result<(), LinkError> {
        self.pending_len = 0;
        self.link.control(request::RESET, request::PURGE_RX)?;
        self.link.control(request::RESET, request::PURGE_TX)
    }

    /// Normal mode: 1 ms latency timer, 1.5 Mbaud, buffers purged.
    pub fn normal_mode(&mut self) -> Result<(), LinkError> {
        self.link.control(request::LATENCY, 1)?;
        self.link.control(request::BAUD, request::BAUD_NORMAL)?;
        self.purge()
    }

    /// The firmware loader's line: purged, 16 ms latency, 9600 8N1 without
    /// flow control, RTS low, DTR pulsed low then high (which resets the
    /// Falcon's boot loader).
    pub fn firmware_mode(&mut self) -> Result<(), LinkError> {
        self.purge()?;
        self.link.control(request::LATENCY, 16)?;
        self.link.control(request::BAUD, request::BAUD_9600)?;
        self.link.control(request::DATA, request::DATA_8N1)?;
        self.link.control(request::FLOW_CTRL, 0)?;
        self.link.control(request::MODEM_CTRL, request::RTS_LOW)?;
        self.link.control(request::MODEM_CTRL, request::DTR_LOW)?;
        self.link.control(request::MODEM_CTRL, request::DTR_HIGH)
    }

    /// Queues `data` (any length: cut into USB packets).
    pub fn write(&mut self, data: &[u8]) -> Result<(), LinkError> {
        for chunk in data.chunks(USB_PACKET_BYTES) {
            self.link.bulk_out(chunk)?;
        }
        Ok(())
    }

    /// Payload bytes that have arrived, up to `out.len()`, without waiting.
    pub fn read(&mut self, out: &mut [u8]) -> Result<usize, LinkError> {
        let mut n = 0;
        while n < out.len() {
            if self.pending_len == 0 {
                let mut packet = [0u8; USB_PACKET_BYTES];
                match self.link.bulk_in(&mut packet)? {
                    None => break,
                    Some(len) => {
                        let len = len.min(USB_PACKET_BYTES);
                        if len <= STATUS_BYTES {
                            continue;
                        }
                        self.pending[..len - STATUS_BYTES]
                            .copy_from_slice(&packet[STATUS_BYTES..len]);
                        self.pending_at = 0;
                        self.pending_len = len - STATUS_BYTES;
                    }
                }
            }
            let take = self.pending_len.min(out.len() - n);
            out[n..n + take]
                .copy_from_slice(&self.pending[self.pending_at..self.pending_at + take]);
            self.pending_at += take;
            self.pending_len -= take;
            n += take;
        }
        Ok(n)
    }

    /// Reads exactly `out.len()` payload bytes, polling until `timeout`.
    /// Set-up only (it sleeps between polls).
    pub fn read_exact(&mut self, out: &mut [u8], timeout: Duration) -> Result<(), LinkError> {
        let deadline = Instant::now() + timeout;
        let mut n = 0;
        while n < out.len() {
            n += self.read(&mut out[n..])?;
            if n < out.len() {
                if Instant::now() >= deadline {
                    return Err(LinkError::Timeout);
                }
                std::thread::sleep(Duration::from_micros(100));
            }
        }
        Ok(())
    }

    /// Reads whatever arrives until `quiet` passes without a byte, up to
    /// `out.len()` (set-up only).
    pub fn read_until_quiet(
        &mut self,
        out: &mut [u8],
        quiet: Duration,
    ) -> Result<usize, LinkError> {
        let mut n = 0;
        let mut last = Instant::now();
        while n < out.len() {
            let got = self.read(&mut out[n..])?;
            n += got;
            if got > 0 {
                last = Instant::now();
            } else if last.elapsed() >= quiet {
                break;
            } else {
                std::thread::sleep(Duration::from_micros(100));
            }
        }
        Ok(n)
    }
}
