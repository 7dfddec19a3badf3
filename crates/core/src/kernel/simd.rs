//! Lane vectors of the fast kernels: fixed-size `[f32; W]` arrays whose
//! element-wise loops LLVM maps to one SSE (W = 4), AVX (8) or AVX-512 (16)
//! register when they are inlined into a function compiled with the
//! matching `#[target_feature]` (see [`super::fast`]; the generated code is
//! checked with `objdump`, see `docs/architecture.md`, "Kernels").

// Lane loops index several arrays at once.
#![allow(clippy::needless_range_loop)]

/// How `acc + a b` is computed: fused (one rounding, needs FMA hardware) or
/// as a multiply and an add (the baseline build, where `mul_add` would
/// call the slow software `fmaf`).
pub(crate) trait Madd: Copy {
    /// `acc + a b`.
    fn madd(acc: f32, a: f32, b: f32) -> f32;
}

/// `acc + a b` with one rounding (FMA; the x86-64 levels' kernels).
#[cfg(target_arch = "x86_64")]
#[derive(Clone, Copy)]
pub(crate) struct Fused;

/// `acc + a b` as a multiply and an add.
#[derive(Clone, Copy)]
pub(crate) struct Split;

#[cfg(target_arch = "x86_64")]
impl Madd for Fused {
    #[inline(always)]
    fn madd(acc: f32, a: f32, b: f32) -> f32 {
        a.mul_add(b, acc)
    }
}

impl Madd for Split {
    #[inline(always)]
    fn madd(acc: f32, a: f32, b: f32) -> f32 {
        acc + a * b
    }
}

/// `W` lanes of f32.
#[derive(Clone, Copy)]
pub(crate) struct V<const W: usize>(pub [f32; W]);

impl<const W: usize> V<W> {
    /// All lanes zero.
    #[inline(always)]
    pub fn zero() -> Self {
        Self([0.0; W])
    }

    /// All lanes `x`.
    #[inline(always)]
    pub fn splat(x: f32) -> Self {
        Self([x; W])
    }

    /// Loads `W` consecutive values.
    ///
    /// # Safety
    /// `p .. p + W` must be readable.
    #[inline(always)]
    pub unsafe fn load(p: *const f32) -> Self {
        // SAFETY: the caller guarantees W readable values at p; the read is
        // unaligned.
        Self(unsafe { p.cast::<[f32; W]>().read_unaligned() })
    }

    /// Loads lanes from a slice of exactly `W` values (bounds-checked).
    #[inline(always)]
    pub fn from_slice(s: &[f32]) -> Self {
        let mut v = [0.0; W];
        v.copy_from_slice(&s[..W]);
        Self(v)
    }

    /// `self + a b`, lane-wise.
    #[inline(always)]
    pub fn madd<M: Madd>(self, a: Self, b: Self) -> Self {
        let mut o = self.0;
        for l in 0..W {
            o[l] = M::madd(o[l], a.0[l], b.0[l]);
        }
        Self(o)
    }
}
