//! The virtual device: another thread (the viewer's mouse) sets the tool
//! position; the haptic thread reads it without locks and publishes the
//! force back the same way.

use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};

use super::seqlock::SeqWords;
use super::{Device, DeviceInput, DeviceOutput, DeviceSample, DeviceSpec, TickClock};

/// Position, velocity (as f64 bits) and buttons behind a sequence lock;
/// the force back in plain atomics.
#[derive(Debug, Default)]
struct Shared {
    input: SeqWords<7>,
    force: [AtomicU64; 3],
}

/// The handle another thread uses to move the virtual tool and see the
/// force. Cloneable; the setters must be used from one thread at a time.
#[derive(Debug, Clone)]
pub struct VirtualHandle {
    shared: Arc<Shared>,
}

/// A device whose position is set through a [`VirtualHandle`]. Never silent.
#[derive(Debug)]
pub struct VirtualDevice {
    shared: Arc<Shared>,
    spec: DeviceSpec,
    last: DeviceInput,
}

impl VirtualDevice {
    /// A virtual device starting at `position_m`, and its handle.
    pub fn new(spec: DeviceSpec, position_m: [f64; 3]) -> (Self, VirtualHandle) {
        let shared = Arc::new(Shared::default());
        let h = VirtualHandle {
            shared: shared.clone(),
        };
        h.set(position_m, [0.0; 3], 0);
        (
            Self {
                shared,
                spec,
                last: DeviceInput {
                    position_m,
                    ..DeviceInput::default()
                },
            },
            h,
        )
    }
}

impl VirtualHandle {
    /// Sets the tool's position (m), velocity (m/s) and buttons.
    pub fn set(&self, position_m: [f64; 3], velocity_m_s: [f64; 3], buttons: u32) {
        let (p, v) = (position_m, velocity_m_s);
        self.shared.input.write([
            p[0].to_bits(),
            p[1].to_bits(),
            p[2].to_bits(),
            v[0].to_bits(),
            v[1].to_bits(),
            v[2].to_bits(),
            u64::from(buttons),
        ]);
    }

    /// The force the runtime sent last (N), after the safety stage.
    pub fn force_n(&self) -> [f64; 3] {
        let f = &self.shared.force;
        [0, 1, 2].map(|i| f64::from_bits(f[i].load(Ordering::Relaxed)))
    }
}

impl Device for VirtualDevice {
    fn spec(&self) -> DeviceSpec {
        self.spec
    }

    fn read(&mut self, _clock: &TickClock) -> DeviceSample {
        // A few tries; if the setter keeps writing, keep the last value.
        if let Some(w) = self.shared.input.read(8) {
            let v = [0, 1, 2, 3, 4, 5].map(|i| f64::from_bits(w[i]));
            if v.iter().all(|x| x.is_finite()) {
                self.last = DeviceInput {
                    position_m: [v[0], v[1], v[2]],
                    velocity_m_s: [v[3], v[4], v[5]],
                    buttons: w[6] as u32,
                };
            }
        }
        DeviceSample {
            input: self.last,
            age_ns: 0,
        }
    }

    fn write(&mut self, _clock: &TickClock, out: &DeviceOutput) {
        for (slot, f) in self.shared.force.iter().zip(out.force_n) {
            slot.store(f.to_bits(), Ordering::Relaxed);
        }
    }

    fn describe(&self) -> String {
        "virtual".into()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn positions_cross_threads_whole() {
        let (mut d, h) = VirtualDevice::new(DeviceSpec::falcon(), [0.0; 3]);
        let clock = TickClock {
            tick: 0,
            t_s: 0.0,
            now_ns: 0,
        };
        let t = std::thread::spawn(move || {
            for i in 0..100_000 {
                let x = i as f64;
                h.set([x, x, x], [x; 3], i);
            }
            h
        });
        let mut last = -1.0;
        for _ in 0..100_000 {
            let p = d.read(&clock).input;
            assert!(p.position_m.iter().all(|&v| v == p.position_m[0]), "torn");
            assert!(p.position_m[0] >= last);
            last = p.position_m[0];
        }
        let h = t.join().unwrap();
        d.write(
            &clock,
            &DeviceOutput {
                force_n: [1.0, 2.0, 3.0],
                status: 0,
            },
        );
        assert_eq!(h.force_n(), [1.0, 2.0, 3.0]);
        assert_eq!(d.read(&clock).input.position_m, [99_999.0; 3]);
    }
}
