//! The machine's multiply-add peak: a loop of independent vector
//! multiply-adds on registers only, with no memory traffic, at a SIMD
//! [`Level`] of the fast kernels.
//!
//! It is the roof of the roofline: no kernel built from `acc + c x` can
//! do more multiply-adds per second on this core than this loop, so the
//! time of `n` useful multiply-adds is at least `n / peak`. `hapticell
//! bench` times it beside the kernels, in the same run, to say what
//! fraction of the machine a kernel uses and what a tick's operator work
//! costs at best (the `% peak` column and the liver's `operator` line of
//! BENCHMARKS.md).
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
#[cfg(not(target_arch = "x86_64"))]
use super::simd::{Madd, Split, V};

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

/// The loop at `W` lanes of the portable lane vectors: the baseline level
/// and targets other than x86-64.
#[cfg(not(target_arch = "x86_64"))]
#[inline(always)]
fn body<const W: usize, M: Madd>(rounds: u64, b: f32, c: f32) -> f32 {
    let b = V::<W>::splat(b);
    let c = V::<W>::splat(c);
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

/// The x86-64 loops, written with the vector intrinsics of each level.
///
/// Not with the portable lane vectors: at 16 lanes LLVM vectorised the
/// array of chains across chains, with gathers inside the loop, and the
/// "peak" came out below the kernels it is meant to bound. With the
/// intrinsics each level's loop body is [`CHAINS`] register-to-register
/// multiply-adds (`vfmadd213ps` on zmm or ymm registers; `mulps` and
/// `addps` at the baseline), with no memory access: check with
/// `objdump -d` on the `multiply_add_loop` symbols.
#[cfg(target_arch = "x86_64")]
mod x86 {
    use std::arch::x86_64::*;

    use super::CHAINS;

    #[target_feature(enable = "avx512f,avx2,fma")]
    pub(super) fn avx512(rounds: u64, b: f32, c: f32) -> f32 {
        let (b, c) = (_mm512_set1_ps(b), _mm512_set1_ps(c));
        let mut x = [_mm512_setzero_ps(); CHAINS];
        for _ in 0..rounds {
            for v in &mut x {
                *v = _mm512_fmadd_ps(*v, b, c);
            }
        }
        let mut lane0 = [0.0f32; 16];
        let mut s = 0.0;
        for v in x {
            // SAFETY: `lane0` holds 16 f32, the width of the store.
            unsafe { _mm512_storeu_ps(lane0.as_mut_ptr(), v) };
            s += lane0[0];
        }
        s / CHAINS as f32
    }

    #[target_feature(enable = "avx2,fma")]
    pub(super) fn avx2(rounds: u64, b: f32, c: f32) -> f32 {
        let (b, c) = (_mm256_set1_ps(b), _mm256_set1_ps(c));
        let mut x = [_mm256_setzero_ps(); CHAINS];
        for _ in 0..rounds {
            for v in &mut x {
                *v = _mm256_fmadd_ps(*v, b, c);
            }
        }
        let mut s = 0.0;
        for v in x {
            s += _mm256_cvtss_f32(v);
        }
        s / CHAINS as f32
    }

    /// SSE2 (every x86-64 CPU): a multiply and an add, as in the fast
    /// kernels' baseline build.
    #[target_feature(enable = "sse,sse2")]
    pub(super) fn baseline(rounds: u64, b: f32, c: f32) -> f32 {
        let (b, c) = (_mm_set1_ps(b), _mm_set1_ps(c));
        let mut x = [_mm_setzero_ps(); CHAINS];
        for _ in 0..rounds {
            for v in &mut x {
                *v = _mm_add_ps(_mm_mul_ps(*v, b), c);
            }
        }
        let mut s = 0.0;
        for v in x {
            s += _mm_cvtss_f32(v);
        }
        s / CHAINS as f32
    }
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
    // Hidden from the optimiser here, outside the `#[target_feature]`
    // functions, so that inside them they are plain register arguments.
    let (b, c) = (std::hint::black_box(B), std::hint::black_box(C));
    #[cfg(target_arch = "x86_64")]
    {
        match level {
            // SAFETY: `level` is supported on this CPU (checked above).
            Level::Avx512 => unsafe { x86::avx512(rounds, b, c) },
            // SAFETY: as above.
            Level::Avx2 => unsafe { x86::avx2(rounds, b, c) },
            // SAFETY: SSE and SSE2 are part of every x86-64 CPU.
            Level::Baseline => unsafe { x86::baseline(rounds, b, c) },
        }
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        let _ = level;
        body::<4, Split>(rounds, b, c)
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
