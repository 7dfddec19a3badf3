//! The machine's multiply-add peak: a loop of independent vector
//! multiply-adds on registers only, with no memory traffic, at a SIMD
//! [`Level`] of the fast kernels.
//!
//! It is the roof of the roofline: no kernel built from `acc + c x` can
//! do more multiply-adds per second on this core than this loop, so the
//! time of `n` useful multiply-adds is at least `n / peak`. `hapticell
//! bench` times it beside the kernels, in the same run, to say what
//! fraction of the machine a kernel uses and what a tick's operator work
//! costs at best (BENCHMARKS.md, "Roofline").
//!
//! The loop keeps [`CHAINS`] vectors, each following the recurrence
//!
//! ```text
//! x_{k+1} = b x_k + c,   x_0 = 0,   so   x_n = c (1 - b^n) / (1 - b)
//! ```
//!
//! [`CHAINS`] is larger than the fused multiply-add latency times the
//! units that issue them (4 cycles x 2 units on current x86 cores), so the
//! chains do not wait on each other, and small enough that they stay in
//! the 16 vector registers of AVX2. The closed form checks the arithmetic
//! (and that the compiler kept the loop).
//!
//! ```
//! use hapticell_core::kernel::fast::Level;
//! use hapticell_core::kernel::peak;
//! let level = Level::detect();
//! let x = peak::multiply_add_loop(level, 1000);
//! let want = peak::closed_form(1000);
//! assert!((x - want).abs() <= 1e-4 * want.abs());
//! assert_eq!(peak::multiply_adds_per_round(level), (peak::CHAINS * level.lanes()) as u64);
//! ```

// The chains are indexed alongside each other.
#![allow(clippy::needless_range_loop)]

use super::fast::Level;
use super::simd::{Fused, Madd, Split, V};

/// Independent vector chains in the loop.
pub const CHAINS: usize = 12;

/// The loop's factor `b` (below 1, so the chains stay finite).
const B: f32 = 0.999;
/// The loop's increment `c`.
const C: f32 = 1e-3;

/// Multiply-adds of one round of [`multiply_add_loop`] at `level`
/// ([`CHAINS`] vectors of [`Level::lanes`] lanes).
pub fn multiply_adds_per_round(level: Level) -> u64 {
    (CHAINS * level.lanes()) as u64
}

/// `x_n` of the loop's recurrence in f64: what every lane of
/// [`multiply_add_loop`] ends near after `rounds` rounds.
pub fn closed_form(rounds: u64) -> f32 {
    let (b, c) = (B as f64, C as f64);
    (c * (1.0 - b.powf(rounds as f64)) / (1.0 - b)) as f32
}

#[inline(always)]
fn body<const W: usize, M: Madd>(rounds: u64) -> f32 {
    let b = V::<W>::splat(std::hint::black_box(B));
    let c = V::<W>::splat(std::hint::black_box(C));
    let mut x = [V::<W>::zero(); CHAINS];
    for _ in 0..rounds {
        for k in 0..CHAINS {
            x[k] = c.madd::<M>(x[k], b);
        }
    }
    // Lane 0 of the mean of the chains (all equal): the caller's check.
    let mut s = 0.0;
    for k in 0..CHAINS {
        s += x[k].0[0];
    }
    s / CHAINS as f32
}

/// Runs `rounds` rounds of [`CHAINS`] vector multiply-adds at `level` (the
/// detected level if `level` is not supported here) and returns one lane's
/// value, near [`closed_form`]`(rounds)`. Time it to get the peak:
/// `rounds * multiply_adds_per_round(level) / seconds`.
///
/// At [`Level::Baseline`] a multiply-add is a multiply and an add (SSE2
/// has no fused one), as in the fast kernels' baseline build.
pub fn multiply_add_loop(level: Level, rounds: u64) -> f32 {
    let level = if level.is_supported() {
        level
    } else {
        Level::detect()
    };
    match level {
        #[cfg(target_arch = "x86_64")]
        Level::Avx512 => {
            #[target_feature(enable = "avx512f,avx2,fma")]
            fn go(rounds: u64) -> f32 {
                body::<16, Fused>(rounds)
            }
            // SAFETY: `level` is supported on this CPU (checked above).
            unsafe { go(rounds) }
        }
        #[cfg(target_arch = "x86_64")]
        Level::Avx2 => {
            #[target_feature(enable = "avx2,fma")]
            fn go(rounds: u64) -> f32 {
                body::<8, Fused>(rounds)
            }
            // SAFETY: as above.
            unsafe { go(rounds) }
        }
        _ => body::<4, Split>(rounds),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_supported_level_follows_the_recurrence() {
        for level in Level::supported() {
            for rounds in [0u64, 1, 7, 5000] {
                let x = multiply_add_loop(level, rounds);
                let want = closed_form(rounds);
                assert!(
                    (x - want).abs() <= 1e-4 * want.abs() + 1e-9,
                    "{} after {rounds} rounds: {x} against {want}",
                    level.name()
                );
            }
            assert_eq!(
                multiply_adds_per_round(level),
                (CHAINS * level.lanes()) as u64
            );
        }
    }
}
