//! Splitting work between workers without owning threads.
//!
//! The core is free of threads: it describes parallel work as `tasks`
//! independent closures calls `f(0) .. f(tasks - 1)` and hands them to an
//! [`Executor`], which may run them on any number of workers (the runtime's
//! persistent pool, `hapticell_rt::workers::Pool`) or one after the other
//! ([`Serial`]).
//!
//! The kernels ([`crate::kernel::fast`]) make the result independent of the
//! executor: the cells are cut into a **fixed** list of chunks (set by the
//! model, not by the number of workers), each task writes only its chunk's
//! disjoint range of the output, and reductions (dot products, residual
//! norms) are summed per chunk and then over the chunks in chunk order. So
//! one, two or sixteen workers give bit-identical results, and a recorded
//! session replays exactly on any machine with the same dispatch level.
//!
//! ```
//! use hapticell_core::exec::{Executor, Serial};
//! use std::sync::atomic::{AtomicUsize, Ordering};
//! let sum = AtomicUsize::new(0);
//! Serial.for_each(10, &|i| {
//!     sum.fetch_add(i, Ordering::Relaxed);
//! });
//! assert_eq!(sum.into_inner(), 45);
//! ```

use std::fmt;
use std::sync::Arc;

/// Runs a batch of independent tasks, possibly concurrently.
pub trait Executor: Send + Sync {
    /// Calls `f(i)` exactly once for every `i` in `0..tasks`, in any order
    /// and on any of its workers (the calling thread included), and returns
    /// when all calls have returned. Must not allocate per call (it runs in
    /// the haptic tick). A panic in `f` may be propagated to the caller.
    fn for_each(&self, tasks: usize, f: &(dyn Fn(usize) + Sync));

    /// Number of workers that share the tasks (the calling thread
    /// included); 1 for [`Serial`].
    fn workers(&self) -> usize {
        1
    }
}

/// Runs every task on the calling thread, in order.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Serial;

impl Executor for Serial {
    fn for_each(&self, tasks: usize, f: &(dyn Fn(usize) + Sync)) {
        for i in 0..tasks {
            f(i);
        }
    }
}

/// A shared executor, as a [`crate::Cnn`] holds it (cloning the network
/// shares the executor). Defaults to [`Serial`].
#[derive(Clone)]
pub struct ExecHandle(pub Arc<dyn Executor>);

impl ExecHandle {
    /// The serial executor.
    pub fn serial() -> Self {
        Self(Arc::new(Serial))
    }
    /// The executor.
    pub fn get(&self) -> &dyn Executor {
        &*self.0
    }
}

impl Default for ExecHandle {
    fn default() -> Self {
        Self::serial()
    }
}

impl fmt::Debug for ExecHandle {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "ExecHandle({} workers)", self.0.workers())
    }
}
