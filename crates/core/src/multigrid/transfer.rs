//! Grid transfers between a level and the next coarser one: trilinear
//! prolongation `P` and its transpose, the restriction `R = P^T`.
//!
//! Coarsening is vertex based and 2:1 per axis: coarse node `I` sits on fine
//! node `2 I`, so a grid of `n` nodes along an axis has `n / 2 + 1` coarse
//! nodes. Fine node `2 I + d` (`d` in `-1, 0, 1`) takes the weight
//! `w(d) = 1` for `d = 0` and `1/2` otherwise from coarse node `I`; in 3D
//! the weight is the product over the axes, `w(d) = w(dx) w(dy) w(dz)`, and
//! every fine node is interpolated from its 1, 2, 4 or 8 coarse parents.
//!
//! Constraints enter the transfers component-wise: the prolongation writes
//! only the free components of fine cells (a fixed component is never
//! corrected), and the restriction reads a residual that is already zero at
//! fixed components. So with the masks of the moment, `P` is the trilinear
//! map followed by the projection on the free components, `R` its exact
//! transpose, and the two loops below are mirror images of each other.

// Component loops (`for a in 0..3`) index several arrays at once.
#![allow(clippy::needless_range_loop)]

use crate::field::Field3;
use crate::kernel::Mask;
use crate::lattice::Lattice;
use crate::real::Real;

/// The interpolation weight of fine offset `d` in `-1..=1` along one axis.
#[inline(always)]
pub(crate) fn weight_1d(d: i32) -> f64 {
    if d == 0 { 1.0 } else { 0.5 }
}

/// The coarse node count along an axis of `fine` nodes.
#[inline]
pub(crate) fn coarse_count(fine: usize) -> usize {
    fine / 2 + 1
}

/// The range of `d` in `-1..=1` for which `2 c + d` is a real fine node
/// (`0..fine`), as `(lo, hi)` inclusive.
#[inline(always)]
fn support(c: usize, fine: usize) -> (i32, i32) {
    let lo = if c == 0 { 0 } else { -1 };
    let f = 2 * c;
    let hi = if f + 1 < fine {
        1
    } else if f < fine {
        0
    } else {
        -1
    };
    (lo, hi)
}

/// The fine nodes of a coarse node's support as `(padded fine index,
/// weight)`: at most 27.
#[inline]
fn for_support(fine: &Lattice, coarse: &Lattice, pc: usize, mut f: impl FnMut(usize, f64)) {
    let [ci, cj, ck] = coarse.grid_ijk(pc);
    let n = fine.grid_nodes;
    let (il, ih) = support(ci, n[0]);
    let (jl, jh) = support(cj, n[1]);
    let (kl, kh) = support(ck, n[2]);
    for dk in kl..=kh {
        let fk = (2 * ck as i32 + dk) as usize;
        for dj in jl..=jh {
            let fj = (2 * cj as i32 + dj) as usize;
            let wjk = weight_1d(dj) * weight_1d(dk);
            for di in il..=ih {
                let fi = (2 * ci as i32 + di) as usize;
                f(fine.padded_ijk(fi, fj, fk), wjk * weight_1d(di));
            }
        }
    }
}

/// `bc = R rf` at the coarse cells (`coarse.cells`), zero at the coarse
/// fixed components. `rf` must be zero at non-cells and fixed components
/// (as the kernels' residuals are). Both lattices are padded; `coarse` is
/// the 2:1 coarsening of `fine`.
pub fn restrict<T: Real>(
    fine: &Lattice,
    coarse: &Lattice,
    coarse_fixed: &[Mask],
    rf: &Field3<T>,
    bc: &mut Field3<T>,
) {
    for &pc in &coarse.cells {
        let pc = pc as usize;
        let mut acc = [T::zero(); 3];
        for_support(fine, coarse, pc, |pf, w| {
            let w = T::of(w);
            for a in 0..3 {
                acc[a] += w * rf.c[a][pf];
            }
        });
        let m = coarse_fixed[pc];
        for a in 0..3 {
            bc.c[a][pc] = if m & (1 << a) != 0 { T::zero() } else { acc[a] };
        }
    }
}

/// `xf += P xc` at the free components of fine cells (`fine_tpl != 0`,
/// `fine_fixed` the fine constraint masks), from the coarse cells of
/// `coarse`.
pub fn prolong_add<T: Real>(
    fine: &Lattice,
    fine_tpl: &[u32],
    fine_fixed: &[Mask],
    coarse: &Lattice,
    xc: &Field3<T>,
    xf: &mut Field3<T>,
) {
    for &pc in &coarse.cells {
        let pc = pc as usize;
        let v = xc.get(pc);
        if v.iter().all(|x| *x == T::zero()) {
            continue;
        }
        for_support(fine, coarse, pc, |pf, w| {
            if fine_tpl[pf] == 0 {
                return;
            }
            let w = T::of(w);
            let m = fine_fixed[pf];
            for a in 0..3 {
                if m & (1 << a) == 0 {
                    xf.c[a][pf] += w * v[a];
                }
            }
        });
    }
}
