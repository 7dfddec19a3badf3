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

use super::elementwise::Layout;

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

/// The coarse parents of fine row coordinate `f` along one axis, as
/// `(coarse coordinate, weight)`: one for an even `f`, two for an odd one.
#[inline(always)]
fn row_parents(f: usize) -> ([(usize, f64); 2], usize) {
    if f.is_multiple_of(2) {
        ([(f / 2, 1.0), (0, 0.0)], 1)
    } else {
        ([(f / 2, 0.5), (f / 2 + 1, 0.5)], 2)
    }
}

/// [`restrict`] by rows: the same `bc = R rf` (up to summation order),
/// walking the spans of the coarse cells (`coarse_layout`) and, for each,
/// the 9 fine x-rows of its support as contiguous slices. Relies on `rf`
/// being zero at every fine node that is not a cell, the padding included
/// (as [`restrict`] requires).
pub(crate) fn restrict_rows<T: Real>(
    fine: &Lattice,
    coarse: &Lattice,
    coarse_layout: &Layout,
    coarse_fixed: &[Mask],
    rf: &Field3<T>,
    bc: &mut Field3<T>,
) {
    let nf = fine.grid_nodes;
    let half = T::of(0.5);
    for s in coarse_layout.spans() {
        let [ci0, cj, ck] = coarse.grid_ijk(s.start);
        let n = s.len();
        for a in 0..3 {
            bc.c[a][s.clone()].fill(T::zero());
        }
        for dk in -1i64..=1 {
            let fk = 2 * ck as i64 + dk;
            if fk < 0 || fk >= nf[2] as i64 {
                continue;
            }
            for dj in -1i64..=1 {
                let fj = 2 * cj as i64 + dj;
                if fj < 0 || fj >= nf[1] as i64 {
                    continue;
                }
                let w = T::of(weight_1d(dj as i32) * weight_1d(dk as i32));
                // Fine node 2 ci of this row; its x neighbours 2 ci - 1 and
                // 2 ci + 1 are real nodes or padding (zero), and the last
                // one past the row's end is the next row's padding.
                let base = fine.padded_ijk(2 * ci0, fj as usize, fk as usize);
                for a in 0..3 {
                    let f = &rf.c[a][base - 1..base + 2 * n];
                    let out = &mut bc.c[a][s.clone()];
                    for (i, o) in out.iter_mut().enumerate() {
                        let c = 2 * i + 1;
                        *o += w * (f[c] + half * (f[c - 1] + f[c + 1]));
                    }
                }
            }
        }
        for (p, &m) in s.clone().zip(&coarse_fixed[s.clone()]) {
            for a in 0..3 {
                if m & (1 << a) != 0 {
                    bc.c[a][p] = T::zero();
                }
            }
        }
    }
}

/// Fine nodes of a span handled at a time by [`prolong_add_rows`].
const PROLONG_BLOCK: usize = 128;

/// [`prolong_add`] by rows: the same `xf += P xc` at the free components
/// of fine cells (up to summation order), walking the spans of the fine
/// cells (`fine_layout`) in blocks of up to 128 nodes. For each block and
/// component the 1, 2 or 4 coarse x-rows its nodes interpolate from are
/// first summed (y and z weights) into one coarse row, which is then
/// interpolated along x and added where the component is free. Relies on
/// `xc` being zero at every coarse node that is not a cell (never written
/// there, as the cycle leaves it).
pub(crate) fn prolong_add_rows<T: Real>(
    fine: &Lattice,
    fine_layout: &Layout,
    fine_fixed: &[Mask],
    coarse: &Lattice,
    xc: &Field3<T>,
    xf: &mut Field3<T>,
) {
    let half = T::of(0.5);
    let mut row = [T::zero(); PROLONG_BLOCK / 2 + 3];
    let mut vals = [T::zero(); PROLONG_BLOCK + 2];
    for s in fine_layout.spans() {
        let [si, j, k] = fine.grid_ijk(s.start);
        let (pj, nj) = row_parents(j);
        let (pk, nk) = row_parents(k);
        // (padded coarse node of coarse x = 0 of the row, weight)
        let mut rows = [(0usize, T::zero()); 4];
        let mut nr = 0;
        for &(ck, wk) in &pk[..nk] {
            for &(cj, wj) in &pj[..nj] {
                rows[nr] = (coarse.padded_ijk(0, cj, ck), T::of(wj * wk));
                nr += 1;
            }
        }
        let rows = &rows[..nr];
        let mut start = s.start;
        while start < s.end {
            let end = s.end.min(start + PROLONG_BLOCK);
            let n = end - start;
            let i0 = si + (start - s.start);
            // Coarse x range: i0 / 2 ..= (i0 + n) / 2 (odd nodes read the
            // coarse node on each side).
            let c0 = i0 / 2;
            let nc = (i0 + n) / 2 - c0 + 1;
            let m = &fine_fixed[start..end];
            for a in 0..3 {
                let xca = &xc.c[a];
                // One zero past the range, read by a last node's unused
                // odd neighbour.
                row[nc] = T::zero();
                let (b0, w0) = rows[0];
                for (o, &x) in row[..nc].iter_mut().zip(&xca[b0 + c0..b0 + c0 + nc]) {
                    *o = w0 * x;
                }
                for &(b, w) in &rows[1..] {
                    for (o, &x) in row[..nc].iter_mut().zip(&xca[b + c0..b + c0 + nc]) {
                        *o += w * x;
                    }
                }
                // vals[q] is fine node i0 - (i0 % 2) + q.
                let odd = i0 % 2;
                for q in 0..(n + odd).div_ceil(2) {
                    vals[2 * q] = row[q];
                    vals[2 * q + 1] = half * (row[q] + row[q + 1]);
                }
                let bit = 1 << a;
                let out = &mut xf.c[a][start..end];
                for ((o, &v), &mv) in out.iter_mut().zip(&vals[odd..odd + n]).zip(m) {
                    *o += if mv & bit == 0 { v } else { T::zero() };
                }
            }
            start = end;
        }
    }
}
