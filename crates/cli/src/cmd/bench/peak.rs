//! The roof of the kernels' measurements: the machine's multiply-add peak,
//! measured in the same run.

use std::collections::BTreeMap;
use std::time::Instant;

use hapticell_core::kernel::fast::Level;
use serde::Serialize;

/// The machine's multiply-add peak at the fast kernels' SIMD level
/// ([`hapticell_core::kernel::peak`]): register-only loops on 1 and 2
/// threads at once, and on 1 thread at every level this CPU has.
///
/// A peak is the most the machine did: each figure is the best of
/// [`FmaPeak::RUNS`] runs (other load and frequency changes only slow a
/// run down), after a warm-up that brings the core to its vector clock,
/// each run calibrated to last at least [`FmaPeak::run_s`] (far above the
/// clock's resolution).
pub struct FmaPeak {
    level: Level,
    /// Multiply-adds per second on 1 and on 2 threads at `level`.
    per_s: [f64; 2],
    /// Multiply-adds per second on 1 thread at each supported level.
    per_level: Vec<(Level, f64)>,
}

impl FmaPeak {
    /// Timed runs per figure.
    const RUNS: usize = 5;

    /// Least duration of one timed run (s).
    fn run_s(quick: bool) -> f64 {
        if quick { 0.005 } else { 0.05 }
    }

    pub fn measure(quick: bool) -> Self {
        let level = Level::detect();
        let min_s = Self::run_s(quick);
        // Warm-up: a few times the run length, untimed.
        let rounds = Self::calibrate(level, min_s);
        Self::rate(level, rounds, 1);
        let per_s = [1usize, 2].map(|threads| {
            (0..Self::RUNS)
                .map(|_| Self::rate(level, rounds, threads))
                .fold(0.0, f64::max)
        });
        let per_level = Level::supported()
            .map(|l| {
                let rounds = Self::calibrate(l, min_s);
                let best = (0..Self::RUNS)
                    .map(|_| Self::rate(l, rounds, 1))
                    .fold(0.0, f64::max);
                (l, best)
            })
            .collect();
        Self {
            level,
            per_s,
            per_level,
        }
    }

    /// Rounds of the loop at `level` that take at least `min_s` on one
    /// thread (doubling from a short run).
    fn calibrate(level: Level, min_s: f64) -> u64 {
        use hapticell_core::kernel::peak;
        let mut rounds = 1u64 << 12;
        loop {
            let t = Instant::now();
            std::hint::black_box(peak::multiply_add_loop(level, rounds));
            if t.elapsed().as_secs_f64() >= min_s || rounds >= 1 << 40 {
                return rounds;
            }
            rounds *= 2;
        }
    }

    /// Multiply-adds per second of `threads` threads each running `rounds`
    /// rounds at `level` at once (the sum of the threads' rates).
    fn rate(level: Level, rounds: u64, threads: usize) -> f64 {
        use hapticell_core::kernel::peak;
        let per_round = peak::multiply_adds_per_round(level) as f64;
        let barrier = std::sync::Barrier::new(threads);
        std::thread::scope(|sc| {
            let handles: Vec<_> = (0..threads)
                .map(|_| {
                    sc.spawn(|| {
                        barrier.wait();
                        let t = Instant::now();
                        let x = peak::multiply_add_loop(level, rounds);
                        let s = t.elapsed().as_secs_f64();
                        std::hint::black_box(x);
                        rounds as f64 * per_round / s.max(1e-9)
                    })
                })
                .collect();
            handles.into_iter().map(|h| h.join().unwrap_or(0.0)).sum()
        })
    }

    /// The peak on `threads` threads (2 and more: the 2-thread figure).
    pub fn per_s(&self, threads: usize) -> f64 {
        self.per_s[usize::from(threads > 1)]
    }

    /// The report's `fma_peak` object.
    pub fn report(&self) -> FmaPeakReport {
        FmaPeakReport {
            simd: self.level.name(),
            lanes: self.level.lanes(),
            multiply_adds_per_s_1_thread: self.per_s[0],
            multiply_adds_per_s_2_threads: self.per_s[1],
            multiply_adds_per_s_1_thread_by_level: self
                .per_level
                .iter()
                .map(|&(l, r)| (l.name(), r))
                .collect(),
            runs: Self::RUNS,
            note: "register-only vector multiply-add loops (hapticell_core::kernel::peak), f32 lanes, the best of the runs after a warm-up: no kernel of multiply-adds can exceed this on this machine",
        }
    }
}

/// The multiply-add peak as the report gives it.
#[derive(Debug, Clone, Serialize)]
pub struct FmaPeakReport {
    /// The fast kernels' SIMD level the peak was measured at.
    pub simd: &'static str,
    /// f32 lanes of one vector at that level.
    pub lanes: usize,
    /// Multiply-adds per second on one thread.
    pub multiply_adds_per_s_1_thread: f64,
    /// Multiply-adds per second on two threads at once (their sum).
    pub multiply_adds_per_s_2_threads: f64,
    /// Multiply-adds per second on one thread at each level the CPU has.
    pub multiply_adds_per_s_1_thread_by_level: BTreeMap<&'static str, f64>,
    /// Timed runs per figure (the best is kept).
    pub runs: usize,
    /// What the figures are.
    pub note: &'static str,
}
