//! Vector fields over the node lattice, stored as a struct of arrays.
//!
//! One contiguous array per component (`x`, `y`, `z`) so that kernels can
//! stream a component with unit stride (SIMD across consecutive nodes).

use crate::real::Real;

/// A 3-component field, one value per padded lattice node.
#[derive(Debug, Clone, PartialEq)]
pub struct Field3<T> {
    /// The components: `c[0]` is x, `c[1]` is y, `c[2]` is z.
    pub c: [Vec<T>; 3],
}

impl<T: Real> Field3<T> {
    /// A zero field of `n` nodes.
    pub fn zeros(n: usize) -> Self {
        Self {
            c: [vec![T::zero(); n], vec![T::zero(); n], vec![T::zero(); n]],
        }
    }
    /// Number of nodes.
    pub fn len(&self) -> usize {
        self.c[0].len()
    }
    /// Whether the field has no node.
    pub fn is_empty(&self) -> bool {
        self.c[0].is_empty()
    }
    /// The vector at node `i`.
    #[inline]
    pub fn get(&self, i: usize) -> [T; 3] {
        [self.c[0][i], self.c[1][i], self.c[2][i]]
    }
    /// Sets the vector at node `i`.
    #[inline]
    pub fn set(&mut self, i: usize, v: [T; 3]) {
        self.c[0][i] = v[0];
        self.c[1][i] = v[1];
        self.c[2][i] = v[2];
    }
    /// Sets every value to zero (no allocation).
    pub fn fill_zero(&mut self) {
        for c in &mut self.c {
            c.iter_mut().for_each(|x| *x = T::zero());
        }
    }
    /// Copies `other` into `self` (same length, no allocation).
    pub fn copy_from(&mut self, other: &Self) {
        for a in 0..3 {
            self.c[a].copy_from_slice(&other.c[a]);
        }
    }
    /// Whether every value is finite.
    pub fn all_finite(&self) -> bool {
        self.c.iter().all(|c| c.iter().all(|x| x.is_finite()))
    }
}

/// A mutable view of a contiguous range of a [`Field3`]'s nodes: padded node
/// `p` of the range is at `c[a][p - base]`.
///
/// Cells are listed in increasing padded index, so a contiguous run of cells
/// writes a contiguous range of nodes: [`FieldSliceMut::split_at`] hands
/// disjoint ranges to different workers without `unsafe`.
///
/// ```
/// use hapticell_core::Field3;
/// let mut f = Field3::<f64>::zeros(10);
/// let (mut lo, mut hi) = f.slice_mut().split_at(4);
/// lo.c[0][3] = 1.0; // node 3
/// hi.c[0][0] = 2.0; // node 4
/// assert_eq!((lo.base, hi.base), (0, 4));
/// assert_eq!(f.c[0][3..5], [1.0, 2.0]);
/// ```
#[derive(Debug)]
pub struct FieldSliceMut<'a, T> {
    /// The components of the range: `c[0]` is x, `c[1]` is y, `c[2]` is z.
    pub c: [&'a mut [T]; 3],
    /// Padded index of the range's first node.
    pub base: usize,
}

impl<'a, T> FieldSliceMut<'a, T> {
    /// Splits at padded node `at` (absolute, `base <= at <= base + len`):
    /// the first part holds the nodes before `at`, the second the rest.
    pub fn split_at(self, at: usize) -> (FieldSliceMut<'a, T>, FieldSliceMut<'a, T>) {
        let base = self.base;
        let k = at - base;
        let [x, y, z] = self.c;
        let (x0, x1) = x.split_at_mut(k);
        let (y0, y1) = y.split_at_mut(k);
        let (z0, z1) = z.split_at_mut(k);
        (
            FieldSliceMut {
                c: [x0, y0, z0],
                base,
            },
            FieldSliceMut {
                c: [x1, y1, z1],
                base: at,
            },
        )
    }

    /// Number of nodes in the range.
    pub fn len(&self) -> usize {
        self.c[0].len()
    }

    /// Whether the range is empty.
    pub fn is_empty(&self) -> bool {
        self.c[0].is_empty()
    }
}

impl<T> Field3<T> {
    /// The whole field as a mutable range view (base 0).
    pub fn slice_mut(&mut self) -> FieldSliceMut<'_, T> {
        let [x, y, z] = &mut self.c;
        FieldSliceMut {
            c: [x.as_mut_slice(), y.as_mut_slice(), z.as_mut_slice()],
            base: 0,
        }
    }
}

/// A [`Field3`] lent to several tasks that each write a *disjoint* range of
/// its nodes (the fixed chunks of [`crate::kernel::fast::Plan`]). Crate
/// internal: only the chunked kernels hand out ranges, one per chunk.
pub(crate) struct FieldShare<'a, T> {
    ptr: [*mut T; 3],
    len: usize,
    _life: std::marker::PhantomData<&'a mut Field3<T>>,
}

// SAFETY: a FieldShare is only a way to hand disjoint ranges of a field that
// is mutably borrowed for 'a to tasks on other threads; `T: Send` values may
// be written from any thread, and `range` requires disjointness.
unsafe impl<T: Send> Send for FieldShare<'_, T> {}
// SAFETY: as above; the shared reference only gives out disjoint ranges.
unsafe impl<T: Send> Sync for FieldShare<'_, T> {}

impl<'a, T> FieldShare<'a, T> {
    /// Shares `f` for `'a`.
    pub(crate) fn new(f: &'a mut Field3<T>) -> Self {
        let len = f.c[0].len();
        assert!(f.c[1].len() == len && f.c[2].len() == len, "ragged field");
        let [x, y, z] = &mut f.c;
        Self {
            ptr: [x.as_mut_ptr(), y.as_mut_ptr(), z.as_mut_ptr()],
            len,
            _life: std::marker::PhantomData,
        }
    }

    /// The nodes `lo..hi` as a range view.
    ///
    /// # Safety
    /// No two live views may overlap: every caller must ask for ranges
    /// disjoint from every other view in use at the same time.
    ///
    /// # Panics
    /// If `lo > hi` or `hi` is beyond the field.
    pub(crate) unsafe fn range(&self, lo: usize, hi: usize) -> FieldSliceMut<'a, T> {
        assert!(
            lo <= hi && hi <= self.len,
            "range {lo}..{hi} of {}",
            self.len
        );
        let n = hi - lo;
        // SAFETY: lo..hi lies inside each component (checked above); the
        // caller guarantees the range is not aliased by another view, and
        // the field is mutably borrowed for 'a.
        let c = self
            .ptr
            .map(|p| unsafe { std::slice::from_raw_parts_mut(p.add(lo), n) });
        FieldSliceMut { c, base: lo }
    }
}
