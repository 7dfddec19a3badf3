//! A display for the tests that open a window: the caller's `DISPLAY`, or
//! a fresh Xvfb (killed when dropped).

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::{Mutex, MutexGuard};
use std::time::{Duration, Instant};

/// An Xvfb server this process started; killed on drop.
pub struct Xvfb(Child);

impl Drop for Xvfb {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

fn which(name: &str) -> Option<PathBuf> {
    std::env::var_os("PATH")?
        .to_str()?
        .split(':')
        .map(|d| Path::new(d).join(name))
        .find(|p| p.is_file())
}

/// Serialises the tests that draw: each may start its own Xvfb, and two
/// started at once in this process would pick the same display number, so
/// that one test's Xvfb dies under the other's window when it finishes.
static DRAWING: Mutex<()> = Mutex::new(());

/// Holds the drawing lock for the rest of a test (a panic in another test
/// does not poison it for the next).
pub fn drawing() -> MutexGuard<'static, ()> {
    DRAWING.lock().unwrap_or_else(|e| e.into_inner())
}

/// A display to draw on: the caller's, or a fresh Xvfb; `None` when there
/// is neither.
pub fn display() -> Option<(String, Option<Xvfb>)> {
    if let Ok(d) = std::env::var("DISPLAY")
        && !d.is_empty()
    {
        return Some((d, None));
    }
    let xvfb = which("Xvfb")?;
    for n in 0..20 {
        let num = 90 + (std::process::id() as usize + n) % 400;
        let lock = format!("/tmp/.X{num}-lock");
        if Path::new(&lock).exists() {
            continue;
        }
        let child = Command::new(&xvfb)
            .args([
                &format!(":{num}"),
                "-screen",
                "0",
                "1600x1000x24",
                "-nolisten",
                "tcp",
            ])
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .ok()?;
        let guard = Xvfb(child);
        let socket = format!("/tmp/.X11-unix/X{num}");
        let t0 = Instant::now();
        while t0.elapsed() < Duration::from_secs(10) {
            if Path::new(&socket).exists() {
                return Some((format!(":{num}"), Some(guard)));
            }
            std::thread::sleep(Duration::from_millis(50));
        }
    }
    None
}
