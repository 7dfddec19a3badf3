//! Builders the runtime's tests share.
#![allow(dead_code)]

use std::net::SocketAddr;
use std::path::PathBuf;

use hapticell_core::Material;
use hapticell_core::haptics::{HapticScene, SceneConfig};
use hapticell_rt::clock::{PinPolicy, RtPolicy};
use hapticell_rt::device::{UdpConfig, UdpDevice};
use hapticell_rt::runtime::RunConfig;

/// A 4 x 4 x 2 cm block of liver tissue at h = 5 mm, bottom fixed, under
/// a 1 cm tool, and the tool centre at first contact over the top centre.
pub fn pressed_block() -> (HapticScene<f32>, [f64; 3]) {
    let cnn = hapticell_testkit::block_on_table::<f32>(0.005, [8, 8, 4], Material::liver());
    let scene = HapticScene::new(cnn, SceneConfig::new(0.01)).unwrap();
    let top = [0.02, 0.02, 0.02 + scene.contact_radius_m()];
    (scene, top)
}

/// A UDP device on a free loopback port, its address, and a 1 kHz run of
/// `duration_s` writing `force.csv` into a fresh folder named `name` (no
/// real-time priority, pinning or memory locking: a test shares the
/// machine).
pub fn udp_run(name: &str, duration_s: f64) -> (UdpDevice, SocketAddr, RunConfig, PathBuf) {
    let dev = UdpDevice::bind(UdpConfig {
        bind: "127.0.0.1:0".parse().unwrap(),
        ..UdpConfig::default()
    })
    .unwrap();
    let addr = dev.local_addr().unwrap();
    let dir = std::env::temp_dir().join(format!("{name}-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let csv = dir.join("force.csv");
    let cfg = RunConfig {
        rate_hz: 1000.0,
        duration_s: Some(duration_s),
        force_csv: Some(csv.clone()),
        rt: RtPolicy {
            lock_memory: false,
            pin: PinPolicy::Off,
            ..RtPolicy::default()
        },
        ..RunConfig::default()
    };
    (dev, addr, cfg, csv)
}
