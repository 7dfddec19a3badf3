//! `N` words shared by one writer thread and one reader behind a sequence
//! lock: the reader never waits and never sees a torn set (the virtual
//! device's and the Inverse3's state, written outside the haptic tick and
//! read inside it).

use std::sync::atomic::{AtomicU64, Ordering, fence};

/// `N` 64-bit words behind a sequence counter (odd while written).
#[derive(Debug)]
pub(crate) struct SeqWords<const N: usize> {
    seq: AtomicU64,
    words: [AtomicU64; N],
}

impl<const N: usize> Default for SeqWords<N> {
    fn default() -> Self {
        Self {
            seq: AtomicU64::new(0),
            words: std::array::from_fn(|_| AtomicU64::new(0)),
        }
    }
}

impl<const N: usize> SeqWords<N> {
    /// Writes all words (from one thread at a time).
    pub(crate) fn write(&self, words: [u64; N]) {
        let seq = self.seq.load(Ordering::Relaxed);
        self.seq.store(seq.wrapping_add(1), Ordering::Relaxed);
        fence(Ordering::Release);
        for (slot, w) in self.words.iter().zip(words) {
            slot.store(w, Ordering::Relaxed);
        }
        self.seq.store(seq.wrapping_add(2), Ordering::Release);
    }

    /// A whole set, or `None` if the writer kept writing through `tries`
    /// attempts.
    pub(crate) fn read(&self, tries: usize) -> Option<[u64; N]> {
        for _ in 0..tries {
            let s0 = self.seq.load(Ordering::Acquire);
            if s0 % 2 == 1 {
                std::hint::spin_loop();
                continue;
            }
            let w = self.words.each_ref().map(|a| a.load(Ordering::Relaxed));
            fence(Ordering::Acquire);
            if self.seq.load(Ordering::Relaxed) == s0 {
                return Some(w);
            }
        }
        None
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::Arc;

    #[test]
    fn a_reader_never_sees_a_torn_set() {
        let s = Arc::new(SeqWords::<4>::default());
        let w = s.clone();
        let t = std::thread::spawn(move || {
            for i in 0..200_000u64 {
                w.write([i; 4]);
            }
        });
        let mut last = 0;
        for _ in 0..200_000 {
            if let Some(v) = s.read(8) {
                assert!(v.iter().all(|&x| x == v[0]), "torn: {v:?}");
                assert!(v[0] >= last);
                last = v[0];
            }
        }
        t.join().unwrap();
        assert_eq!(s.read(1), Some([199_999; 4]));
    }
}
