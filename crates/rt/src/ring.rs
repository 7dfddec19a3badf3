//! A bounded lock-free single-producer single-consumer ring of `Copy`
//! values: the haptic thread pushes its per-tick records and events, a
//! writer thread pops them and does the file I/O. Pushing never blocks and
//! never allocates; when the ring is full the value is refused (and the
//! caller counts the loss).
//!
//! ```
//! let (mut tx, mut rx) = hapticell_rt::ring::ring::<u32>(4);
//! assert!(tx.push(1).is_ok());
//! assert_eq!(rx.pop(), Some(1));
//! assert_eq!(rx.pop(), None);
//! ```

use std::cell::UnsafeCell;
use std::mem::MaybeUninit;
use std::sync::Arc;
use std::sync::atomic::{AtomicUsize, Ordering};

#[repr(align(64))]
struct Padded(AtomicUsize);

struct Shared<T> {
    slots: Box<[UnsafeCell<MaybeUninit<T>>]>,
    mask: usize,
    /// Next slot to write (only the producer stores it).
    head: Padded,
    /// Next slot to read (only the consumer stores it).
    tail: Padded,
}

// SAFETY: a slot is written only by the producer while it lies outside
// [tail, head) and read only by the consumer while inside it; head and tail
// are published with release and read with acquire, so a slot's contents
// are complete before the other side may touch it.
unsafe impl<T: Copy + Send> Sync for Shared<T> {}

/// The producing half.
pub struct Producer<T> {
    shared: Arc<Shared<T>>,
}

/// The consuming half.
pub struct Consumer<T> {
    shared: Arc<Shared<T>>,
}

/// A ring holding up to `capacity` values (rounded up to a power of two,
/// at least 2).
pub fn ring<T: Copy + Send>(capacity: usize) -> (Producer<T>, Consumer<T>) {
    let cap = capacity.max(2).next_power_of_two();
    let slots = (0..cap)
        .map(|_| UnsafeCell::new(MaybeUninit::uninit()))
        .collect::<Vec<_>>()
        .into_boxed_slice();
    let shared = Arc::new(Shared {
        slots,
        mask: cap - 1,
        head: Padded(AtomicUsize::new(0)),
        tail: Padded(AtomicUsize::new(0)),
    });
    (
        Producer {
            shared: shared.clone(),
        },
        Consumer { shared },
    )
}

impl<T: Copy + Send> Producer<T> {
    /// Appends `value`; gives it back when the ring is full. Wait-free.
    #[inline]
    pub fn push(&mut self, value: T) -> Result<(), T> {
        let s = &*self.shared;
        let head = s.head.0.load(Ordering::Relaxed);
        let tail = s.tail.0.load(Ordering::Acquire);
        if head.wrapping_sub(tail) > s.mask {
            return Err(value);
        }
        // SAFETY: the slot at `head` is outside [tail, head): the consumer
        // does not read it until the store of head below.
        unsafe { (*s.slots[head & s.mask].get()).write(value) };
        s.head.0.store(head.wrapping_add(1), Ordering::Release);
        Ok(())
    }

    /// The ring's capacity.
    pub fn capacity(&self) -> usize {
        self.shared.mask + 1
    }
}

impl<T: Copy + Send> Consumer<T> {
    /// Takes the oldest value, if any. Wait-free.
    #[inline]
    pub fn pop(&mut self) -> Option<T> {
        let s = &*self.shared;
        let tail = s.tail.0.load(Ordering::Relaxed);
        let head = s.head.0.load(Ordering::Acquire);
        if tail == head {
            return None;
        }
        // SAFETY: the slot at `tail` is inside [tail, head): the producer
        // wrote it completely before publishing head, and will not write it
        // again until tail moves past it.
        let v = unsafe { (*s.slots[tail & s.mask].get()).assume_init() };
        s.tail.0.store(tail.wrapping_add(1), Ordering::Release);
        Some(v)
    }

    /// Whether the producer half has been dropped (then, once `pop` returns
    /// `None`, nothing more will come).
    pub fn is_abandoned(&self) -> bool {
        Arc::strong_count(&self.shared) == 1
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fifo_and_full() {
        let (mut tx, mut rx) = ring::<u32>(3);
        assert_eq!(tx.capacity(), 4);
        for i in 0..4 {
            tx.push(i).unwrap();
        }
        assert_eq!(tx.push(9), Err(9));
        assert_eq!(rx.pop(), Some(0));
        tx.push(4).unwrap();
        assert_eq!(
            (1..=4).map(|_| rx.pop().unwrap()).collect::<Vec<_>>(),
            [1, 2, 3, 4]
        );
        assert_eq!(rx.pop(), None);
        assert!(!rx.is_abandoned());
        drop(tx);
        assert!(rx.is_abandoned());
    }

    #[test]
    fn threads_see_every_value_in_order() {
        let (mut tx, mut rx) = ring::<[u64; 4]>(64);
        let n = 100_000u64;
        let t = std::thread::spawn(move || {
            let mut i = 0;
            while i < n {
                if tx.push([i; 4]).is_ok() {
                    i += 1;
                } else {
                    std::hint::spin_loop();
                }
            }
        });
        let mut next = 0;
        while next < n {
            if let Some(v) = rx.pop() {
                assert_eq!(v, [next; 4]);
                next += 1;
            }
        }
        t.join().unwrap();
        assert_eq!(rx.pop(), None);
    }
}
