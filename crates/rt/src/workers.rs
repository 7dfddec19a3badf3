//! A persistent worker pool for the haptic tick: the
//! [`hapticell_core::exec::Executor`] that shares the fast kernels' chunks
//! between threads.
//!
//! A thread wake-up through the kernel (condvar, futex) costs tens of
//! microseconds, a large part of a 1000-microsecond tick, and a solve
//! dispatches a few chunked kernels per iteration. So the workers stay
//! awake: after each batch a worker **spins** on an atomic word for
//! [`Pool::spin`] (default 200 us) before it parks on a condvar; a batch
//! published while it spins is picked up within a few hundred nanoseconds.
//! [`Pool::wake`] (called by [`crate::scene::SceneSim`] at the start of
//! each tick) rouses parked workers early, so they spin by the time the
//! solve dispatches.
//!
//! The calling thread (the haptic thread) takes a share of every batch: it
//! claims tasks from the same atomic counter as the workers, and returns
//! when every task is done. A worker that is still parked when a batch is
//! published does not delay it: the caller (and the awake workers) do its
//! share, and a worker joins a batch only while it is open. No allocation,
//! no lock on the caller's path (a parked worker is notified under a mutex
//! only when one is parked).
//!
//! The results do not depend on which thread runs which task: the kernels
//! cut the work into fixed chunks and sum reductions in chunk order.
//!
//! ```
//! use hapticell_core::exec::Executor;
//! use hapticell_rt::workers::Pool;
//! use std::sync::atomic::{AtomicUsize, Ordering};
//! let pool = Pool::new(2).unwrap();
//! let sum = AtomicUsize::new(0);
//! pool.for_each(100, &|i| {
//!     sum.fetch_add(i, Ordering::Relaxed);
//! });
//! assert_eq!(sum.into_inner(), 4950);
//! ```

use std::cell::UnsafeCell;
use std::panic::{AssertUnwindSafe, catch_unwind};
use std::sync::atomic::{AtomicBool, AtomicU64, AtomicUsize, Ordering};
use std::sync::{Arc, Condvar, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use hapticell_core::exec::Executor;

/// Most threads a pool runs (the caller included).
pub const MAX_THREADS: usize = 64;

/// The batch word: epoch in the high 32 bits, the open flag, and the
/// number of workers that joined the batch in the low 31 bits.
const OPEN: u64 = 1 << 31;
const JOINED: u64 = OPEN - 1;

/// The job of a batch, lifetime erased (see `Pool::for_each`).
type Job = *const (dyn Fn(usize) + Sync);

struct Shared {
    ctl: AtomicU64,
    job: UnsafeCell<Job>,
    tasks: AtomicUsize,
    next: AtomicUsize,
    done: AtomicUsize,
    stop: AtomicBool,
    panicked: AtomicBool,
    sleeping: AtomicUsize,
    spin_ns: AtomicU64,
    lock: Mutex<()>,
    cv: Condvar,
}

// SAFETY: `job` is written only by the dispatching thread while no batch is
// open and no worker is inside one (the `busy` flag and the join protocol),
// and read by workers only after joining an open batch, which the
// Acquire/Release pair on `ctl` orders after the write. Everything else is
// atomics and a mutex.
unsafe impl Sync for Shared {}
// SAFETY: as above; the raw job pointer is only dereferenced under the
// protocol, on any thread.
unsafe impl Send for Shared {}

/// Why a pool could not be started.
#[derive(Debug, thiserror::Error)]
pub enum PoolError {
    /// The thread count is 0 or above [`MAX_THREADS`].
    #[error("worker threads: {0} is out of range 1..={MAX_THREADS}")]
    Threads(usize),
    /// The OS refused a thread.
    #[error("worker threads: could not start a thread: {0}")]
    Spawn(#[from] std::io::Error),
}

/// A pool of `threads - 1` persistent workers plus the calling thread.
pub struct Pool {
    shared: Arc<Shared>,
    workers: Vec<JoinHandle<()>>,
    busy: AtomicBool,
    threads: usize,
}

impl std::fmt::Debug for Pool {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Pool")
            .field("threads", &self.threads)
            .finish()
    }
}

impl Pool {
    /// Starts `threads - 1` workers (`threads = 1`: no worker, every batch
    /// runs on the caller).
    pub fn new(threads: usize) -> Result<Self, PoolError> {
        if threads == 0 || threads > MAX_THREADS {
            return Err(PoolError::Threads(threads));
        }
        let noop: &(dyn Fn(usize) + Sync) = &|_| {};
        let shared = Arc::new(Shared {
            ctl: AtomicU64::new(0),
            job: UnsafeCell::new(noop as Job),
            tasks: AtomicUsize::new(0),
            next: AtomicUsize::new(0),
            done: AtomicUsize::new(0),
            stop: AtomicBool::new(false),
            panicked: AtomicBool::new(false),
            sleeping: AtomicUsize::new(0),
            spin_ns: AtomicU64::new(200_000),
            lock: Mutex::new(()),
            cv: Condvar::new(),
        });
        let mut pool = Self {
            shared,
            workers: Vec::with_capacity(threads - 1),
            busy: AtomicBool::new(false),
            threads,
        };
        for i in 1..threads {
            let sh = Arc::clone(&pool.shared);
            let h = std::thread::Builder::new()
                .name(format!("hapticell-worker-{i}"))
                .spawn(move || worker(sh))?;
            pool.workers.push(h);
        }
        Ok(pool)
    }

    /// Threads sharing a batch (the caller included).
    pub fn threads(&self) -> usize {
        self.threads
    }

    /// How long an idle worker spins before it parks.
    pub fn spin(&self) -> Duration {
        Duration::from_nanos(self.shared.spin_ns.load(Ordering::Relaxed))
    }

    /// Sets how long an idle worker spins before it parks (longer: fewer
    /// late workers, more CPU burnt between ticks).
    pub fn set_spin(&self, d: Duration) {
        let ns = u64::try_from(d.as_nanos()).unwrap_or(u64::MAX);
        self.shared.spin_ns.store(ns, Ordering::Relaxed);
    }

    /// Rouses parked workers so that they spin, ready for the next batch
    /// (call it a little ahead of the work, e.g. at the start of a tick).
    /// Cheap when no worker is parked.
    pub fn wake(&self) {
        if self.shared.sleeping.load(Ordering::SeqCst) > 0 {
            let _g = self.shared.lock.lock().unwrap_or_else(|e| e.into_inner());
            self.shared.cv.notify_all();
        }
    }
}

/// Claims and runs tasks until none is left; returns whether one panicked.
fn run_tasks(sh: &Shared, f: &(dyn Fn(usize) + Sync)) -> bool {
    let n = sh.tasks.load(Ordering::Relaxed);
    let mut ok = true;
    loop {
        let i = sh.next.fetch_add(1, Ordering::Relaxed);
        if i >= n {
            break;
        }
        if catch_unwind(AssertUnwindSafe(|| f(i))).is_err() {
            ok = false;
        }
    }
    !ok
}

fn worker(sh: Arc<Shared>) {
    let mut seen = 0u64;
    loop {
        // Wait for a new epoch: spin, then park.
        let t0 = Instant::now();
        let mut spins = 0u32;
        let mut s = sh.ctl.load(Ordering::Acquire);
        while s >> 32 == seen && !sh.stop.load(Ordering::Relaxed) {
            std::hint::spin_loop();
            spins = spins.wrapping_add(1);
            if spins.is_multiple_of(64) {
                let spin = Duration::from_nanos(sh.spin_ns.load(Ordering::Relaxed));
                if t0.elapsed() > spin {
                    let g = sh.lock.lock().unwrap_or_else(|e| e.into_inner());
                    sh.sleeping.fetch_add(1, Ordering::SeqCst);
                    let s2 = sh.ctl.load(Ordering::SeqCst);
                    if s2 >> 32 == seen && !sh.stop.load(Ordering::SeqCst) {
                        let _ = sh
                            .cv
                            .wait_timeout(g, Duration::from_millis(20))
                            .unwrap_or_else(|e| e.into_inner());
                    }
                    sh.sleeping.fetch_sub(1, Ordering::SeqCst);
                    break;
                }
            }
            s = sh.ctl.load(Ordering::Acquire);
        }
        if sh.stop.load(Ordering::Acquire) {
            return;
        }
        s = sh.ctl.load(Ordering::Acquire);
        if s >> 32 == seen {
            continue;
        }
        seen = s >> 32;
        // Join the batch if it is still open.
        let mut joined = false;
        while s >> 32 == seen && s & OPEN != 0 {
            match sh
                .ctl
                .compare_exchange_weak(s, s + 1, Ordering::AcqRel, Ordering::Acquire)
            {
                Ok(_) => {
                    joined = true;
                    break;
                }
                Err(now) => s = now,
            }
        }
        if !joined {
            continue;
        }
        // SAFETY: we joined an open batch: the dispatcher wrote the job
        // before publishing it (Release on ctl, Acquire on our CAS) and does
        // not return, so the closure stays alive, until `done` counts us.
        let f: &(dyn Fn(usize) + Sync) = unsafe { &**sh.job.get() };
        if run_tasks(&sh, f) {
            sh.panicked.store(true, Ordering::Relaxed);
        }
        sh.done.fetch_add(1, Ordering::Release);
    }
}

/// Closes the open batch and waits for the workers that joined it (also
/// when the caller's own task panics).
struct Close<'a> {
    pool: &'a Pool,
}

impl Drop for Close<'_> {
    fn drop(&mut self) {
        let sh = &*self.pool.shared;
        let s = sh.ctl.fetch_and(!OPEN, Ordering::AcqRel);
        let joined = (s & JOINED) as usize;
        let mut spins = 0u32;
        while sh.done.load(Ordering::Acquire) < joined {
            // A worker that joined may have been preempted mid-task (a
            // loaded machine): after a while, give it the CPU.
            spins = spins.saturating_add(1);
            if spins < 4096 {
                std::hint::spin_loop();
            } else {
                std::thread::yield_now();
            }
        }
        self.pool.busy.store(false, Ordering::Release);
    }
}

impl Executor for Pool {
    fn for_each(&self, tasks: usize, f: &(dyn Fn(usize) + Sync)) {
        if tasks <= 1
            || self.workers.is_empty()
            || self
                .busy
                .compare_exchange(false, true, Ordering::Acquire, Ordering::Relaxed)
                .is_err()
        {
            // One task, no worker, or another thread is dispatching on
            // this pool: run here (same results, the chunks are fixed).
            for i in 0..tasks {
                f(i);
            }
            return;
        }
        let sh = &*self.shared;
        // SAFETY: no batch is open and every worker that joined the last
        // one has finished (Close waited), so nobody reads `job` now; the
        // lifetime is erased because `Close` below does not let this
        // function return (or unwind) before every worker that joined is
        // done with `f`.
        unsafe {
            *sh.job.get() = std::mem::transmute::<&(dyn Fn(usize) + Sync), Job>(f);
        }
        sh.tasks.store(tasks, Ordering::Relaxed);
        sh.next.store(0, Ordering::Relaxed);
        sh.done.store(0, Ordering::Relaxed);
        sh.panicked.store(false, Ordering::Relaxed);
        let epoch = (sh.ctl.load(Ordering::Relaxed) >> 32).wrapping_add(1) & 0xffff_ffff;
        // Epoch 0 is the initial state workers have seen.
        let epoch = if epoch == 0 { 1 } else { epoch };
        sh.ctl.store(epoch << 32 | OPEN, Ordering::SeqCst);
        let close = Close { pool: self };
        self.wake();
        let mine = run_tasks(sh, f);
        drop(close);
        if mine || sh.panicked.load(Ordering::Relaxed) {
            panic!("a task of the worker pool panicked");
        }
    }

    fn workers(&self) -> usize {
        self.threads
    }
}

impl Drop for Pool {
    fn drop(&mut self) {
        self.shared.stop.store(true, Ordering::SeqCst);
        {
            let _g = self.shared.lock.lock().unwrap_or_else(|e| e.into_inner());
            self.shared.cv.notify_all();
        }
        for h in self.workers.drain(..) {
            let _ = h.join();
        }
    }
}

#[cfg(test)]
mod tests {
    // (This file is also compiled into core's relaxation bench, where the
    // tests are dropped and the import is unused.)
    #[allow(unused_imports)]
    use super::*;

    #[test]
    fn every_task_once() {
        for threads in [1, 2, 3] {
            let pool = Pool::new(threads).unwrap();
            for tasks in [0, 1, 2, 7, 100] {
                let hits: Vec<AtomicUsize> = (0..tasks).map(|_| AtomicUsize::new(0)).collect();
                for _ in 0..50 {
                    pool.for_each(tasks, &|i| {
                        hits[i].fetch_add(1, Ordering::Relaxed);
                    });
                }
                assert!(hits.iter().all(|h| h.load(Ordering::Relaxed) == 50));
            }
        }
    }

    #[test]
    fn parked_workers_come_back() {
        let pool = Pool::new(2).unwrap();
        pool.set_spin(Duration::from_micros(10));
        let sum = AtomicUsize::new(0);
        for _ in 0..5 {
            std::thread::sleep(Duration::from_millis(5));
            pool.for_each(64, &|i| {
                sum.fetch_add(i, Ordering::Relaxed);
            });
        }
        assert_eq!(sum.into_inner(), 5 * 2016);
    }

    #[test]
    fn a_panicking_task_is_reported_and_the_pool_survives() {
        let pool = Pool::new(2).unwrap();
        let r = catch_unwind(AssertUnwindSafe(|| {
            pool.for_each(16, &|i| {
                if i == 9 {
                    panic!("task 9");
                }
            })
        }));
        assert!(r.is_err());
        let n = AtomicUsize::new(0);
        pool.for_each(16, &|_| {
            n.fetch_add(1, Ordering::Relaxed);
        });
        assert_eq!(n.into_inner(), 16);
    }

    #[test]
    fn bad_thread_counts_are_refused() {
        assert!(Pool::new(0).is_err());
        assert!(Pool::new(MAX_THREADS + 1).is_err());
    }
}
