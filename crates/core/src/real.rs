//! The floating-point scalar the engine is generic over.
//!
//! Validation runs in `f64` (patch test, FEM comparison); the real-time loop
//! runs in `f32`, which halves memory traffic and doubles SIMD width.

use std::fmt::{Debug, Display};
use std::iter::Sum;

use num_traits::{Float, FromPrimitive, NumAssign};

/// A floating-point type the engine can compute in: `f32` or `f64`.
pub trait Real:
    Float + NumAssign + FromPrimitive + Sum + Default + Debug + Display + Send + Sync + 'static
{
    /// Converts from `f64`, rounding to the nearest representable value.
    fn of(x: f64) -> Self;
    /// Widens to `f64` (exact).
    fn to_f64x(self) -> f64;
}

impl Real for f32 {
    #[inline(always)]
    fn of(x: f64) -> Self {
        x as f32
    }
    #[inline(always)]
    fn to_f64x(self) -> f64 {
        self as f64
    }
}

impl Real for f64 {
    #[inline(always)]
    fn of(x: f64) -> Self {
        x
    }
    #[inline(always)]
    fn to_f64x(self) -> f64 {
        self
    }
}
