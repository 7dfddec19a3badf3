//! Loading Novint's firmware into the Falcon.
//!
//! A Falcon forgets its firmware at every power-up; until it is loaded the
//! DSP's boot loader answers instead. The image is Novint's and is not
//! shipped here: the user names the file (`--firmware FILE`, the
//! `HAPTICELL_FALCON_FIRMWARE` variable or the device config file; see
//! docs/devices.md). The upload, over [`Ftdi`]:
//!
//! 1. the loader's line ([`Ftdi::firmware_mode`]: 9600 8N1, DTR pulsed);
//! 2. `"\nC\r"` until the boot loader answers `"\nD,\r"` (up to 100 tries);
//! 3. DTR low, ~140 kbaud, `'A'` echoed;
//! 4. the image in 62-byte chunks (62 + 2 status bytes fill one USB
//!    packet), each byte echoed and compared;
//! 5. back to normal mode.

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use super::ftdi::{Ftdi, LinkError, UsbLink, request};

/// Size of the firmware image of Novint's nVent software (bytes).
pub const NVENT_FIRMWARE_BYTES: usize = 8492;
/// Size of `NOVINT.BIN` from Novint's driver distribution (bytes).
pub const TEST_FIRMWARE_BYTES: usize = 7324;
/// Image bytes per USB packet during the upload.
pub const CHUNK_BYTES: usize = 62;
/// The boot loader's greeting request and its answer.
pub const HELLO: [u8; 3] = [0x0A, 0x43, 0x0D];
/// The boot loader's answer to [`HELLO`] (sometimes after a `0x00`).
pub const HELLO_REPLY: [u8; 4] = [0x0A, 0x44, 0x2C, 0x0D];
/// The byte the loader echoes before the image.
pub const READY: u8 = 0x41;
/// Tries of [`HELLO`] before giving up.
pub const HELLO_TRIES: usize = 100;

/// Why a firmware image could not be used or loaded.
#[derive(Debug, thiserror::Error)]
pub enum FirmwareError {
    /// No image was named.
    #[error(
        "the Falcon has no firmware loaded and none was given: it needs Novint's firmware image at each power-up, which hapticell does not ship; give --firmware FILE (nVent's {NVENT_FIRMWARE_BYTES}-byte image, or NOVINT.BIN, {TEST_FIRMWARE_BYTES} bytes, from Novint's driver), set HAPTICELL_FALCON_FIRMWARE, or see docs/devices.md"
    )]
    Missing,
    /// The file could not be read.
    #[error("cannot read the Falcon firmware {path}: {source}")]
    Read {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// The file is not a Falcon firmware image.
    #[error(
        "{path} is {bytes} bytes, not a Falcon firmware image (nVent's is {NVENT_FIRMWARE_BYTES} bytes, NOVINT.BIN {TEST_FIRMWARE_BYTES})"
    )]
    Size {
        /// The file.
        path: PathBuf,
        /// Its size.
        bytes: u64,
    },
    /// The boot loader never answered the greeting.
    #[error(
        "the Falcon's boot loader did not answer ({HELLO_TRIES} tries): unplug the Falcon's USB and power, plug them back, and try again"
    )]
    NoBootLoader,
    /// The loader did not echo the ready byte.
    #[error("the Falcon's boot loader did not echo the start byte (got {got:#04x})")]
    NotReady {
        /// What came back.
        got: u8,
    },
    /// An echoed byte differed from the image.
    #[error(
        "firmware upload failed at byte {offset}: sent {sent:#04x}, the Falcon echoed {got:#04x}; power-cycle the Falcon and try again"
    )]
    Echo {
        /// Offset in the image.
        offset: usize,
        /// The image's byte.
        sent: u8,
        /// The echo.
        got: u8,
    },
    /// The whole upload took longer than allowed.
    #[error("the firmware upload did not finish in {0:?}")]
    Timeout(Duration),
    /// The link failed.
    #[error("firmware upload: {0}")]
    Link(#[from] LinkError),
}

/// A firmware image, checked by size.
#[derive(Clone, PartialEq, Eq)]
pub struct FirmwareImage {
    bytes: Vec<u8>,
}

impl std::fmt::Debug for FirmwareImage {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "FirmwareImage({} bytes)", self.bytes.len())
    }
}

impl FirmwareImage {
    /// Reads and checks an image file (read with a bound: a file larger
    /// than any image is refused before it is read).
    pub fn load(path: &Path) -> Result<Self, FirmwareError> {
        let read_err = |source| FirmwareError::Read {
            path: path.to_path_buf(),
            source,
        };
        let len = std::fs::metadata(path).map_err(read_err)?.len();
        if len != NVENT_FIRMWARE_BYTES as u64 && len != TEST_FIRMWARE_BYTES as u64 {
            return Err(FirmwareError::Size {
                path: path.to_path_buf(),
                bytes: len,
            });
        }
        let bytes = std::fs::read(path).map_err(read_err)?;
        Self::from_bytes(bytes).map_err(|_| FirmwareError::Size {
            path: path.to_path_buf(),
            bytes: len,
        })
    }

    /// An image from bytes; `Err` (with them back) if the size is not an
    /// image's.
    pub fn from_bytes(bytes: Vec<u8>) -> Result<Self, Vec<u8>> {
        if bytes.len() == NVENT_FIRMWARE_BYTES || bytes.len() == TEST_FIRMWARE_BYTES {
            Ok(Self { bytes })
        } else {
            Err(bytes)
        }
    }

    /// The image.
    pub fn bytes(&self) -> &[u8] {
        &self.bytes
    }
}

/// Uploads `image` and leaves the link in normal mode; gives up after
/// `timeout` in all.
pub fn upload<L: UsbLink>(
    ftdi: &mut Ftdi<L>,
    image: &FirmwareImage,
    timeout: Duration,
) -> Result<(), FirmwareError> {
    let deadline = Instant::now() + timeout;
    let check_time = || {
        if Instant::now() >= deadline {
            Err(FirmwareError::Timeout(timeout))
        } else {
            Ok(())
        }
    };
    ftdi.firmware_mode()?;
    greet(ftdi, &check_time)?;
    ftdi.control(request::MODEM_CTRL, request::DTR_LOW)?;
    ftdi.control(request::BAUD, request::BAUD_FIRMWARE)?;
    ftdi.write(&[READY])?;
    let mut echo = [0u8; 1];
    ftdi.read_exact(&mut echo, Duration::from_secs(1))?;
    if echo[0] != READY {
        return Err(FirmwareError::NotReady { got: echo[0] });
    }
    let mut back = [0u8; CHUNK_BYTES];
    for (k, chunk) in image.bytes().chunks(CHUNK_BYTES).enumerate() {
        check_time()?;
        ftdi.write(chunk)?;
        let back = &mut back[..chunk.len()];
        ftdi.read_exact(back, Duration::from_secs(1))?;
        if let Some(i) = (0..chunk.len()).find(|&i| back[i] != chunk[i]) {
            return Err(FirmwareError::Echo {
                offset: k * CHUNK_BYTES + i,
                sent: chunk[i],
                got: back[i],
            });
        }
    }
    ftdi.normal_mode()?;
    Ok(())
}

/// Step 2: the greeting, until the loader answers.
fn greet<L: UsbLink>(
    ftdi: &mut Ftdi<L>,
    check_time: &impl Fn() -> Result<(), FirmwareError>,
) -> Result<(), FirmwareError> {
    let mut reply = [0u8; 8];
    for _ in 0..HELLO_TRIES {
        check_time()?;
        ftdi.write(&HELLO)?;
        let n = ftdi.read_until_quiet(&mut reply, Duration::from_millis(40))?;
        let got = &reply[..n];
        if got == HELLO_REPLY || (n == 5 && got[0] == 0 && got[1..] == HELLO_REPLY) {
            return Ok(());
        }
    }
    Err(FirmwareError::NoBootLoader)
}
