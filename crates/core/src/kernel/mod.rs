//! The kernels: the operator `K u`, the residual, the cell-update
//! preconditioner and the CNN sweep, over the padded lattice.
//!
//! * [`mod@reference`] (re-exported here: `kernel::apply_masked`,
//!   `kernel::sweep_range`, ...) is the straightforward loop over cells,
//!   neighbours and 3x3 blocks, generic over [`crate::Real`]. It is the
//!   oracle: every faster kernel is tested against it.
//! * [`fast`] is the f32 fast path: the same operations, vectorised
//!   *across* the nodes of a run (consecutive cells sharing one template),
//!   skipping the templates' structural zeros, dispatched at run time to
//!   AVX-512, AVX2+FMA or the baseline (SSE2) build, and split into fixed
//!   chunks that an [`crate::exec::Executor`] runs on several workers with
//!   deterministic reductions.
//! * [`peak`] is the machine's multiply-add peak (a register-only loop at
//!   each SIMD level): the roof the benchmarks measure the kernels against.
//!
//! # The operator
//!
//! At cell `p` with template `t = tpl[p]`, for each force component `a`,
//!
//! ```text
//! (K u)_p,a = sum_{o = 0..27} sum_{b = 0..3} T_t[9 o + 3 a + b] u_b[p + off_o]
//! ```
//!
//! where `off_o` is the constant padded-index offset of neighbour `o`
//! ([`crate::lattice::Lattice::offsets`]). Fixed components (mask bit
//! `1 << a`) have a zero row in [`apply_masked`] / [`residual`] and are
//! copied in [`sweep_range`].

pub mod fast;
pub mod peak;
pub mod reference;
mod simd;

pub use reference::*;
