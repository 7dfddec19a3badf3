//! A lock-free triple buffer: one writer publishes values, one reader takes
//! the latest. Neither ever waits for the other and neither allocates after
//! construction: the writer fills its private buffer in place and swaps it
//! with the shared "back" buffer in one atomic operation; the reader swaps
//! its own private buffer with the back buffer when a new value is there.
//!
//! ```
//! let (mut w, mut r) = hapticell_rt::triple::triple_buffer([0u32; 4]);
//! w.write().fill(7);
//! w.publish();
//! assert_eq!(*r.read(), [7; 4]);
//! ```

use std::cell::UnsafeCell;
use std::sync::Arc;
use std::sync::atomic::{AtomicU8, Ordering};

/// Set in the shared byte when the back buffer holds a value the reader has
/// not taken yet.
const FRESH: u8 = 0b100;
const INDEX: u8 = 0b011;

struct Shared<T> {
    bufs: [UnsafeCell<T>; 3],
    /// Index of the back buffer (bits 0-1) and the FRESH flag.
    back: AtomicU8,
}

// SAFETY: each of the three buffers is owned by exactly one side at a time:
// the writer's (index held by `Writer`), the reader's (held by `Reader`) and
// the back one (index in `back`, touched by nobody until swapped out). The
// swaps are atomic with acquire/release ordering, so a buffer's contents are
// handed over completely. Hence sharing `Shared<T>` needs only `T: Send`.
unsafe impl<T: Send> Sync for Shared<T> {}

/// The writing half of a triple buffer.
pub struct Writer<T> {
    shared: Arc<Shared<T>>,
    idx: u8,
}

/// The reading half of a triple buffer.
pub struct Reader<T> {
    shared: Arc<Shared<T>>,
    idx: u8,
}

/// A triple buffer whose three slots start as clones of `init`.
pub fn triple_buffer<T: Clone + Send>(init: T) -> (Writer<T>, Reader<T>) {
    let shared = Arc::new(Shared {
        bufs: [
            UnsafeCell::new(init.clone()),
            UnsafeCell::new(init.clone()),
            UnsafeCell::new(init),
        ],
        back: AtomicU8::new(1),
    });
    (
        Writer {
            shared: shared.clone(),
            idx: 0,
        },
        Reader { shared, idx: 2 },
    )
}

impl<T: Send> Writer<T> {
    /// The writer's private buffer, to fill in place. It holds whatever was
    /// last written to this slot (two publishes ago, or the initial value),
    /// so overwrite every field that matters.
    #[inline]
    pub fn write(&mut self) -> &mut T {
        // SAFETY: slot `idx` belongs to the writer until the next publish.
        unsafe { &mut *self.shared.bufs[self.idx as usize].get() }
    }

    /// Makes the private buffer the latest value and takes the old back
    /// buffer as the new private one. Wait-free.
    #[inline]
    pub fn publish(&mut self) {
        let old = self.shared.back.swap(self.idx | FRESH, Ordering::AcqRel);
        self.idx = old & INDEX;
    }
}

impl<T: Send> Reader<T> {
    /// Whether a value newer than the one last read has been published.
    #[inline]
    pub fn has_new(&self) -> bool {
        self.shared.back.load(Ordering::Relaxed) & FRESH != 0
    }

    /// The latest published value (or the last one read, if nothing new has
    /// been published since). Wait-free.
    #[inline]
    pub fn read(&mut self) -> &T {
        if self.has_new() {
            let old = self.shared.back.swap(self.idx, Ordering::AcqRel);
            self.idx = old & INDEX;
        }
        // SAFETY: slot `idx` belongs to the reader until its next swap.
        unsafe { &*self.shared.bufs[self.idx as usize].get() }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reader_sees_latest_and_initial() {
        let (mut w, mut r) = triple_buffer(0u64);
        assert_eq!(*r.read(), 0);
        *w.write() = 1;
        w.publish();
        *w.write() = 2;
        w.publish();
        assert!(r.has_new());
        assert_eq!(*r.read(), 2);
        assert!(!r.has_new());
        assert_eq!(*r.read(), 2);
        *w.write() = 3;
        w.publish();
        assert_eq!(*r.read(), 3);
    }

    #[test]
    fn concurrent_values_are_whole_and_monotonic() {
        // Each value is an array filled with one counter; a torn read would
        // show two different counters, a stale swap a counter going back.
        let (mut w, mut r) = triple_buffer([0u64; 64]);
        let n = 50_000u64;
        let t = std::thread::spawn(move || {
            for i in 1..=n {
                w.write().fill(i);
                w.publish();
            }
        });
        let mut last = 0;
        let mut distinct = 0;
        while last < n {
            let v = r.read();
            let first = v[0];
            assert!(v.iter().all(|&x| x == first), "torn value");
            assert!(first >= last, "went back from {last} to {first}");
            if first != last {
                distinct += 1;
            }
            last = first;
        }
        t.join().unwrap();
        assert!(distinct > 0);
    }
}
