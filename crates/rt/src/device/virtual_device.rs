//! The virtual device: another thread (the viewer's mouse) sets the tool
//! position; the haptic thread reads it without locks and publishes the
//! force back the same way.

use std::sync::Arc;
use std::sync::atomic::{AtomicU32, AtomicU64, Ordering};

use super::{Device, DeviceInput, DeviceOutput, DeviceSample, DeviceSpec, TickClock};

/// Nine f64 slots (position, velocity, force) behind a sequence lock.
#[derive(Debug, Default)]
struct Shared {
    /// Odd while the setter writes.
    seq: AtomicU64,
    pos_vel: [AtomicU64; 6],
    buttons: AtomicU32,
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
        let s = &*self.shared;
        let seq = s.seq.load(Ordering::Relaxed);
        s.seq.store(seq.wrapping_add(1), Ordering::Relaxed);
        std::sync::atomic::fence(Ordering::Release);
        for (i, v) in position_m.iter().chain(&velocity_m_s).enumerate() {
            s.pos_vel[i].store(v.to_bits(), Ordering::Relaxed);
        }
        s.buttons.store(buttons, Ordering::Relaxed);
        s.seq.store(seq.wrapping_add(2), Ordering::Release);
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
        let s = &*self.shared;
        // A few tries; if the setter keeps writing, keep the last value.
        for _ in 0..8 {
            let a = s.seq.load(Ordering::Acquire);
            if a % 2 == 1 {
                std::hint::spin_loop();
                continue;
            }
            let v: [f64; 6] =
                [0, 1, 2, 3, 4, 5].map(|i| f64::from_bits(s.pos_vel[i].load(Ordering::Relaxed)));
            let buttons = s.buttons.load(Ordering::Relaxed);
            std::sync::atomic::fence(Ordering::Acquire);
            if s.seq.load(Ordering::Relaxed) == a && v.iter().all(|x| x.is_finite()) {
                self.last = DeviceInput {
                    position_m: [v[0], v[1], v[2]],
                    velocity_m_s: [v[3], v[4], v[5]],
                    buttons,
                };
                break;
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
