//! A multigrid level as the kernels see it ([`View`]): its operator,
//! constraints and cell-update blocks, and the fast kernels' plan where the
//! level runs them; the network's own fine level as one ([`fine_view`],
//! [`fine_parts`]); and the work count of a cycle.

// Component loops (`for a in 0..3`) index several arrays at once.
#![allow(clippy::needless_range_loop)]

use std::any::Any;

use crate::cnn::Cnn;
use crate::exec::Executor;
use crate::field::Field3;
use crate::kernel::fast::Plan;
use crate::kernel::{self, Mask, Operator, TEMPLATE_LEN};
use crate::lattice::Lattice;
use crate::real::Real;

/// What the kernels need of one level: operator, constraints, the inverse
/// centre blocks of the cell update; and, for f32, the fast kernels' plan
/// and executor ([`crate::kernel::fast`]), used when `plan` is given.
#[derive(Clone, Copy)]
pub(crate) struct View<'a, T> {
    pub op: Operator<'a, T>,
    /// The same table as `op.table`, as its `Vec` (for the f32 fast path).
    pub table: &'a Vec<[T; TEMPLATE_LEN]>,
    pub lattice: &'a Lattice,
    pub fixed: &'a [Mask],
    pub block_inv: &'a Vec<[T; 9]>,
    pub diag_inv: &'a Vec<[T; 3]>,
    /// The fast kernels' plan of this level, if they are to be used.
    pub plan: Option<&'a Plan>,
    /// Who runs the fast kernels' chunks.
    pub exec: &'a dyn Executor,
}

/// The f32 view of a field when `T` is f32.
#[inline]
fn f32_ref<T: Real>(x: &Field3<T>) -> Option<&Field3<f32>> {
    (x as &dyn Any).downcast_ref::<Field3<f32>>()
}

/// The f32 view of a field when `T` is f32.
#[inline]
fn f32_mut<T: Real>(x: &mut Field3<T>) -> Option<&mut Field3<f32>> {
    (x as &mut dyn Any).downcast_mut::<Field3<f32>>()
}

impl<'a, T: Real> View<'a, T> {
    /// The plan and the f32 operator when the fast path applies.
    #[inline]
    fn fast(&self) -> Option<(&'a Plan, Operator<'a, f32>)> {
        let plan = self.plan?;
        let table = (self.table as &dyn Any).downcast_ref::<Vec<[f32; TEMPLATE_LEN]>>()?;
        Some((plan, self.op.with_table(table)))
    }

    /// `z = D^-1 r` (masked).
    #[inline]
    pub(crate) fn precondition(&self, r: &Field3<T>, z: &mut Field3<T>) {
        if let Some((plan, _)) = self.fast() {
            let bi = (self.block_inv as &dyn Any).downcast_ref::<Vec<[f32; 9]>>();
            let di = (self.diag_inv as &dyn Any).downcast_ref::<Vec<[f32; 3]>>();
            if let (Some(bi), Some(di), Some(r)) = (bi, di, f32_ref(r)) {
                let z = f32_mut(z).expect("same type as r");
                plan.precondition(self.op.tpl, bi, di, self.fixed, r, z, self.exec);
                return;
            }
        }
        kernel::precondition(
            self.op.cells,
            self.op.tpl,
            self.block_inv,
            self.diag_inv,
            self.fixed,
            r,
            z,
        );
    }
    /// `t <- D^-1 t` (masked), in place: the same cell update as
    /// [`View::precondition`].
    pub(crate) fn precondition_in_place(&self, t: &mut Field3<T>) {
        for &p in self.op.cells {
            let p = p as usize;
            let tp = self.op.tpl[p] as usize;
            let m = self.fixed[p];
            let rv = [t.c[0][p], t.c[1][p], t.c[2][p]];
            if m == 0 {
                let bi = &self.block_inv[tp];
                for a in 0..3 {
                    t.c[a][p] = bi[3 * a] * rv[0] + bi[3 * a + 1] * rv[1] + bi[3 * a + 2] * rv[2];
                }
            } else {
                for a in 0..3 {
                    t.c[a][p] = if m & (1 << a) != 0 {
                        T::zero()
                    } else {
                        self.diag_inv[tp][a] * rv[a]
                    };
                }
            }
        }
    }
    /// `r = b - A x` (masked), returns `||r||^2`.
    #[inline]
    pub(crate) fn residual(&self, b: &Field3<T>, x: &Field3<T>, r: &mut Field3<T>) -> f64 {
        if let (Some((plan, op)), Some(b), Some(x)) = (self.fast(), f32_ref(b), f32_ref(x)) {
            let r = f32_mut(r).expect("same type as b");
            return plan.residual(&op, self.fixed, b, x, r, self.exec);
        }
        kernel::residual(&self.op, self.fixed, b, x, r)
    }
    /// `out = A x` (masked rows).
    #[inline]
    pub(crate) fn apply(&self, x: &Field3<T>, out: &mut Field3<T>) {
        if let (Some((plan, op)), Some(x)) = (self.fast(), f32_ref(x)) {
            let out = f32_mut(out).expect("same type as x");
            plan.apply_masked(&op, self.fixed, x, out, self.exec);
            return;
        }
        kernel::apply_masked(&self.op, self.fixed, x, out);
    }
    /// `sum x . y` over the cells, in f64 (the fast kernels' chunked
    /// reduction for f32).
    #[inline]
    pub(crate) fn dot(&self, x: &Field3<T>, y: &Field3<T>) -> f64 {
        if let (Some((plan, _)), Some(x), Some(y)) = (self.fast(), f32_ref(x), f32_ref(y)) {
            return plan.dot(x, y, self.exec);
        }
        kernel::dot(self.op.cells, x, y)
    }
    /// `out = A x` (masked rows) and `x . out`, in one pass on the fast
    /// path.
    #[inline]
    pub(crate) fn apply_dot(&self, x: &Field3<T>, out: &mut Field3<T>) -> f64 {
        if let (Some((plan, op)), Some(x)) = (self.fast(), f32_ref(x)) {
            let out = f32_mut(out).expect("same type as x");
            return plan.apply_dot(&op, self.fixed, x, out, self.exec);
        }
        kernel::apply_masked(&self.op, self.fixed, x, out);
        kernel::dot(self.op.cells, x, out)
    }
    /// Number of cells.
    pub(crate) fn cells(&self) -> usize {
        self.op.cells.len()
    }
}

/// Counts operator applications per level during a cycle.
#[derive(Debug, Clone, Default)]
pub(crate) struct WorkCount {
    /// Cells times applications, summed over levels.
    pub cell_applies: f64,
    /// Dense solves done.
    pub dense_solves: usize,
}

/// The network's current operator as a multigrid level view.
/// With [`Cnn::is_fast`] (the default) an f32 network runs the fast kernels
/// of its plan on its executor.
pub(crate) fn fine_view<T: Real>(cnn: &Cnn<T>) -> View<'_, T> {
    View {
        op: cnn.operator(),
        table: &cnn.effective,
        lattice: &cnn.lattice,
        fixed: &cnn.fixed,
        block_inv: &cnn.block_inv,
        diag_inv: &cnn.diag_inv,
        plan: cnn.fast.then_some(&cnn.plan),
        exec: cnn.exec.get(),
    }
}

/// The fine view, a right-hand side and the displacement, borrowed
/// together: the bias of the current solve or step with `bias`, else the
/// static one (the external force).
pub(crate) fn fine_parts<T: Real>(
    cnn: &mut Cnn<T>,
    bias: bool,
) -> (View<'_, T>, &Field3<T>, &mut Field3<T>) {
    let Cnn {
        effective,
        tpl,
        lattice,
        fixed,
        block_inv,
        diag_inv,
        force,
        bias: step_bias,
        state,
        plan,
        fast,
        exec,
        ..
    } = cnn;
    (
        View {
            op: Operator::new(effective, tpl, lattice),
            table: effective,
            lattice,
            fixed,
            block_inv,
            diag_inv,
            plan: fast.then_some(&*plan),
            exec: exec.get(),
        },
        if bias { step_bias } else { force },
        &mut state.u,
    )
}
