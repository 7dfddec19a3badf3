//! The devices a user can name (`--device SPEC`), opened in one place for
//! `run` and `view`, and what `hapticell devices` lists.
//!
//! | SPEC | device |
//! |---|---|
//! | (none) | the scenario's `[tool]` path |
//! | `scripted:FILE` | a CSV of `t,x,y,z` keyframes |
//! | `udp[:ADDR]` | a bridge speaking the hapticell device protocol |
//! | `falcon[:N]` | the N-th Novint Falcon on USB (from 0), natively |
//! | `falcon-emulator` | a software Falcon on the same wire protocol, its hand following the scenario's tool path |
//! | `haply[:URL]` | a Haply Inverse3 through Haply's Inverse Service |
//! | `haply-emulator` | an emulated Inverse Service and Inverse3, its hand following the tool path |

use std::net::SocketAddr;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use hapticell_rt::device::falcon::emulator::HandPath;
use hapticell_rt::device::falcon::kinematics::WORKSPACE_CENTRE_M;
use hapticell_rt::device::falcon::usb::{self, NusbLink};
use hapticell_rt::device::falcon::{
    EmulatorConfig, FalconConfig, FalconDevice, FalconEmulator, FirmwareImage,
    driver::device_from_scene,
};
use hapticell_rt::device::{Device, DeviceSpec, ScriptedDevice, Trajectory, UdpConfig, UdpDevice};
use hapticell_rt::protocol;

/// The environment variable naming the Falcon's firmware file.
pub const FIRMWARE_ENV: &str = "HAPTICELL_FALCON_FIRMWARE";

/// A device as the user names it.
#[derive(Debug, Clone, PartialEq)]
pub enum DeviceChoice {
    /// The scenario's `[tool]` path.
    Tool,
    /// Keyframes from a file.
    Scripted(PathBuf),
    /// A UDP bridge bound at this address.
    Udp(SocketAddr),
    /// The N-th Falcon on USB.
    Falcon(usize),
    /// The emulated Falcon.
    FalconEmulator,
    /// A Haply Inverse3 through the Inverse Service at this URL.
    Haply(Option<String>),
    /// The emulated Inverse Service and Inverse3.
    HaplyEmulator,
}

impl DeviceChoice {
    /// Parses `--device` (`None`: the scenario's tool path).
    pub fn parse(spec: Option<&str>) -> Result<Self> {
        let Some(spec) = spec else {
            return Ok(Self::Tool);
        };
        let (kind, rest) = spec.split_once(':').unwrap_or((spec, ""));
        Ok(match kind {
            "scripted" => {
                if rest.is_empty() {
                    bail!("--device scripted: give the trajectory file, scripted:FILE");
                }
                Self::Scripted(PathBuf::from(rest))
            }
            "udp" => Self::Udp(if rest.is_empty() {
                SocketAddr::from(([127, 0, 0, 1], protocol::DEFAULT_PORT))
            } else {
                rest.parse().with_context(|| {
                    format!("--device udp:{rest}: expected an address HOST:PORT")
                })?
            }),
            "falcon" => Self::Falcon(if rest.is_empty() {
                0
            } else {
                rest.parse().with_context(|| {
                    format!("--device falcon:{rest}: expected the Falcon's number, from 0")
                })?
            }),
            "falcon-emulator" if rest.is_empty() => Self::FalconEmulator,
            "haply" => Self::Haply((!rest.is_empty()).then(|| rest.to_string())),
            "haply-emulator" if rest.is_empty() => Self::HaplyEmulator,
            _ => bail!(
                "--device {spec:?}: unknown device; use scripted:FILE, udp[:ADDR], falcon[:N], falcon-emulator, haply[:URL] or haply-emulator (`hapticell devices` lists what is attached)"
            ),
        })
    }

    /// Whether the device reports positions in its own frame centred on
    /// zero, which the scene offsets to the tool's start.
    pub fn centred(&self) -> bool {
        !matches!(self, Self::Tool | Self::Scripted(_))
    }
}

/// What opening a device needs from the scenario and the command line.
pub struct DeviceContext<'a> {
    /// The limits the force pipeline respects.
    pub spec: DeviceSpec,
    /// The scenario's tool path, if any.
    pub path: Option<&'a Trajectory>,
    /// Where the device's origin sits in the scene (m).
    pub offset_m: [f64; 3],
    /// The haptic rate (Hz): the emulator's step.
    pub rate_hz: f64,
    /// `--firmware FILE`, if given.
    pub firmware: Option<&'a Path>,
    /// Print nothing.
    pub quiet: bool,
}

/// An opened device and, for a scripted one, where its script ends (s).
pub struct Opened {
    /// The device.
    pub device: Box<dyn Device>,
    /// The end of its script, if it has one.
    pub script_end_s: Option<f64>,
}

/// Opens `choice`.
pub fn open(choice: &DeviceChoice, ctx: &DeviceContext) -> Result<Opened> {
    let scripted = |path: Trajectory, name: &str| Opened {
        script_end_s: Some(path.end_s()),
        device: Box::new(ScriptedDevice::new(path, ctx.spec, name)),
    };
    Ok(match choice {
        DeviceChoice::Tool => {
            let Some(path) = ctx.path else {
                bail!(
                    "the scenario has no [tool] path: give --device scripted:FILE, udp:ADDR, falcon or falcon-emulator"
                );
            };
            scripted(path.clone(), "[tool].path")
        }
        DeviceChoice::Scripted(file) => {
            let path = Trajectory::load(file).map_err(|e| anyhow::anyhow!("{e}"))?;
            scripted(path, &file.display().to_string())
        }
        DeviceChoice::Udp(bind) => {
            let dev = UdpDevice::bind(UdpConfig {
                bind: *bind,
                spec: ctx.spec,
                ..UdpConfig::default()
            })
            .with_context(|| format!("cannot bind udp:{bind}"))?;
            if !ctx.quiet {
                eprintln!(
                    "listening on udp:{} (device origin at scene {:?} m); Ctrl-C to stop",
                    dev.local_addr().map_or(*bind, |a| a),
                    ctx.offset_m
                );
            }
            Opened {
                device: Box::new(dev),
                script_end_s: None,
            }
        }
        DeviceChoice::Falcon(index) => {
            let link = NusbLink::open(*index).map_err(|e| anyhow::anyhow!(e))?;
            let dev = FalconDevice::open(link, falcon_config(ctx)?)
                .with_context(|| format!("falcon:{index}"))?;
            if !ctx.quiet {
                eprintln!(
                    "{} ready: move the grip fully out and in to home it (LED blue until homed, green live, red force off); Ctrl-C to stop",
                    dev.describe()
                );
            }
            Opened {
                device: Box::new(dev),
                script_end_s: None,
            }
        }
        DeviceChoice::FalconEmulator => {
            let cfg = falcon_config(ctx)?;
            let emulator = EmulatorConfig {
                firmware_loaded: cfg.firmware.is_none(),
                firmware_bytes: cfg.firmware.as_ref().map_or(
                    hapticell_rt::device::falcon::firmware::NVENT_FIRMWARE_BYTES,
                    |f| f.bytes().len(),
                ),
                step_s: 1.0 / ctx.rate_hz,
                hand: ctx.path.map(|p| emulator_hand(p.clone(), ctx.offset_m)),
                ..EmulatorConfig::default()
            };
            let (emu, _handle) = FalconEmulator::new(emulator);
            let dev = FalconDevice::open(emu, cfg).context("falcon-emulator")?;
            Opened {
                device: Box::new(dev),
                script_end_s: ctx.path.map(Trajectory::end_s),
            }
        }
        DeviceChoice::Haply(url) => Opened {
            device: crate::haply::open(url.as_deref(), ctx.spec)?,
            script_end_s: None,
        },
        DeviceChoice::HaplyEmulator => Opened {
            device: crate::haply::open_emulator(
                ctx.path,
                ctx.offset_m,
                1.0 / ctx.rate_hz,
                ctx.spec,
            )?,
            script_end_s: ctx.path.map(Trajectory::end_s),
        },
    })
}

/// The emulated hand: the scene's tool path, in the Falcon's frame around
/// its workspace centre.
fn emulator_hand(path: Trajectory, offset_m: [f64; 3]) -> HandPath {
    Box::new(move |t| {
        let p = path.sample(t).0;
        let d = device_from_scene([0, 1, 2].map(|i| p[i] - offset_m[i]));
        [0, 1, 2].map(|i| WORKSPACE_CENTRE_M[i] + d[i])
    })
}

fn falcon_config(ctx: &DeviceContext) -> Result<FalconConfig> {
    let firmware = match firmware_path(ctx.firmware) {
        Some(p) => Some(FirmwareImage::load(&p).map_err(|e| anyhow::anyhow!("{e}"))?),
        None => None,
    };
    Ok(FalconConfig {
        spec: ctx.spec,
        firmware,
        ..FalconConfig::default()
    })
}

/// The device config file: `$XDG_CONFIG_HOME/hapticell/devices.toml`, or
/// `~/.config/hapticell/devices.toml`.
pub fn config_file() -> Option<PathBuf> {
    let base = std::env::var_os("XDG_CONFIG_HOME")
        .map(PathBuf::from)
        .or_else(|| std::env::var_os("HOME").map(|h| PathBuf::from(h).join(".config")))?;
    Some(base.join("hapticell").join("devices.toml"))
}

/// The Falcon firmware file: `--firmware`, else [`FIRMWARE_ENV`], else
/// `[falcon] firmware` in the [`config_file`].
pub fn firmware_path(arg: Option<&Path>) -> Option<PathBuf> {
    if let Some(p) = arg {
        return Some(p.to_path_buf());
    }
    if let Some(p) = std::env::var_os(FIRMWARE_ENV).filter(|p| !p.is_empty()) {
        return Some(PathBuf::from(p));
    }
    let file = config_file()?;
    let text = read_small(&file)?;
    let table: toml::Table = text.parse().ok()?;
    let p = table.get("falcon")?.get("firmware")?.as_str()?;
    let p = PathBuf::from(p);
    Some(if p.is_relative() {
        file.parent().map_or(p.clone(), |d| d.join(&p))
    } else {
        p
    })
}

fn read_small(path: &Path) -> Option<String> {
    use std::io::Read;
    let mut text = String::new();
    std::fs::File::open(path)
        .ok()?
        .take(64 * 1024)
        .read_to_string(&mut text)
        .ok()?;
    Some(text)
}

/// One line of `hapticell devices`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct DeviceLine {
    /// What to pass to `--device`.
    pub spec: String,
    /// What was found, or that nothing was.
    pub state: String,
    /// What it needs before it works.
    pub needs: String,
}

/// The devices this machine can see, one line per kind.
pub fn list() -> Vec<DeviceLine> {
    let mut lines = Vec::new();
    let firmware = match firmware_path(None) {
        Some(p) if p.is_file() => format!("firmware {}", p.display()),
        Some(p) => format!("the firmware file {} is missing", p.display()),
        None => format!(
            "Novint's firmware file (--firmware FILE or {FIRMWARE_ENV}); on Linux the udev rule in docs/devices.md"
        ),
    };
    match usb::list() {
        Ok(found) if found.is_empty() => lines.push(DeviceLine {
            spec: "falcon".into(),
            state: "no Novint Falcon on USB".into(),
            needs: firmware,
        }),
        Ok(found) => {
            for f in found {
                lines.push(DeviceLine {
                    spec: format!("falcon:{}", f.index),
                    state: format!(
                        "Novint Falcon at {}{}",
                        f.location,
                        f.serial.map_or(String::new(), |s| format!(", serial {s}"))
                    ),
                    needs: firmware.clone(),
                });
            }
        }
        Err(e) => lines.push(DeviceLine {
            spec: "falcon".into(),
            state: format!("no USB bus readable on this machine, so no Falcon ({e})"),
            needs: firmware,
        }),
    }
    lines.push(DeviceLine {
        spec: "falcon-emulator".into(),
        state: "always available (a software Falcon on the same wire protocol)".into(),
        needs: "nothing".into(),
    });
    lines.push(crate::haply::probe_line());
    lines.push(DeviceLine {
        spec: "haply-emulator".into(),
        state: if cfg!(feature = "haply") {
            "available (an emulated Inverse Service and Inverse3 on a local port)".into()
        } else {
            "not in this build".into()
        },
        needs: if cfg!(feature = "haply") {
            "nothing".into()
        } else {
            "a build with `--features haply`".into()
        },
    });
    lines.push(DeviceLine {
        spec: "udp[:ADDR]".into(),
        state: format!(
            "a bridge program of your own (default 127.0.0.1:{})",
            protocol::DEFAULT_PORT
        ),
        needs: "a driver speaking docs/device-protocol.md".into(),
    });
    lines
}
