//! Clocks, sleeping to an absolute deadline, and the real-time set-up of the
//! haptic thread (priority, core pinning, timer slack, locked memory).
//!
//! Everything here is a thin wrapper over POSIX calls (through `libc`); on a
//! system that refuses one of them the runtime keeps going and the refusal
//! ends up as a note in the run's statistics.

use serde::Serialize;

/// Nanoseconds on `CLOCK_MONOTONIC` (the clock `std::time::Instant` uses).
#[inline]
pub fn mono_ns() -> u64 {
    clock_ns(libc::CLOCK_MONOTONIC)
}

/// CPU time consumed by the calling thread, in nanoseconds
/// (`CLOCK_THREAD_CPUTIME_ID`). Wall time minus this is time the thread was
/// not running: preempted by the scheduler or blocked.
#[inline]
pub fn thread_cpu_ns() -> u64 {
    clock_ns(libc::CLOCK_THREAD_CPUTIME_ID)
}

#[inline]
fn clock_ns(clock: libc::clockid_t) -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `ts` is a valid, writable timespec; clock_gettime only writes it.
    let rc = unsafe { libc::clock_gettime(clock, &mut ts) };
    if rc != 0 {
        return 0;
    }
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

/// Sleeps until `CLOCK_MONOTONIC` reads at least `deadline_ns` (an absolute
/// deadline, so no error accumulates from one sleep to the next). Returns at
/// once if the deadline has passed. Interrupted sleeps are resumed.
pub fn sleep_until_ns(deadline_ns: u64) {
    let ts = libc::timespec {
        tv_sec: (deadline_ns / 1_000_000_000) as libc::time_t,
        tv_nsec: (deadline_ns % 1_000_000_000) as libc::c_long,
    };
    loop {
        // SAFETY: `ts` is a valid timespec; the remaining-time pointer may be
        // null for TIMER_ABSTIME sleeps.
        let rc = unsafe {
            libc::clock_nanosleep(
                libc::CLOCK_MONOTONIC,
                libc::TIMER_ABSTIME,
                &ts,
                std::ptr::null_mut(),
            )
        };
        if rc != libc::EINTR {
            return;
        }
    }
}

/// Waits for `deadline_ns`: sleeps until `spin_ns` before it, then spins on
/// the clock (the kernel's wake-up is late by tens of microseconds; the spin
/// absorbs that). Returns the time read when the wait ended.
#[inline]
pub fn wait_until_ns(deadline_ns: u64, spin_ns: u64) -> u64 {
    let now = mono_ns();
    if now >= deadline_ns {
        return now;
    }
    if deadline_ns - now > spin_ns {
        sleep_until_ns(deadline_ns - spin_ns);
    }
    loop {
        let now = mono_ns();
        if now >= deadline_ns {
            return now;
        }
        std::hint::spin_loop();
    }
}

/// Which core to pin the haptic thread to.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum PinPolicy {
    /// Pin to the last allowed core when at least four are allowed; on a
    /// smaller machine pinning would only keep the thread from moving to
    /// whichever core is free, so it is left to the scheduler.
    #[default]
    Auto,
    /// Do not pin.
    Off,
    /// Pin to this core (an index into the system's CPUs).
    Core(usize),
}

/// What the real-time set-up asked for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RtPolicy {
    /// `SCHED_FIFO` priority to ask for (1..=99); `None` leaves the thread
    /// on the normal time-sharing scheduler.
    pub fifo_priority: Option<i32>,
    /// Core pinning.
    pub pin: PinPolicy,
    /// Lock the process's memory as mapped when the run starts
    /// (`mlockall(MCL_CURRENT)`) so a tick never waits for a page fault.
    /// Future mappings are not locked (with `MCL_FUTURE` an allocation past
    /// the memory-lock limit would fail).
    pub lock_memory: bool,
}

impl Default for RtPolicy {
    fn default() -> Self {
        Self {
            fifo_priority: Some(80),
            pin: PinPolicy::Auto,
            lock_memory: true,
        }
    }
}

/// What the real-time set-up achieved, with a note for each thing the
/// system did not allow. Goes into `stats.json` as `"realtime"`.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct RtReport {
    /// The scheduler the haptic thread runs under: `"SCHED_FIFO"` or
    /// `"SCHED_OTHER"`.
    pub scheduler: String,
    /// The `SCHED_FIFO` priority obtained, if any.
    pub priority: Option<i32>,
    /// The core the haptic thread is pinned to, if any.
    pub pinned_core: Option<usize>,
    /// Whether the process's memory is locked.
    pub memory_locked: bool,
    /// Cores the process may run on.
    pub cpus_allowed: usize,
    /// One line per thing that was refused or skipped, and why.
    pub notes: Vec<String>,
}

/// Applies `policy` to the calling thread and reports what it got. Never
/// fails: a refusal becomes a note.
pub fn apply_rt_policy(policy: &RtPolicy) -> RtReport {
    let mut r = RtReport {
        scheduler: "SCHED_OTHER".into(),
        ..RtReport::default()
    };
    // Timer slack: the default 50 us would be added to every sleep.
    // SAFETY: PR_SET_TIMERSLACK takes one integer argument; no pointers.
    let rc = unsafe { libc::prctl(libc::PR_SET_TIMERSLACK, 1 as libc::c_ulong, 0, 0, 0) };
    if rc != 0 {
        r.notes.push(format!(
            "timer slack not lowered: {}",
            std::io::Error::last_os_error()
        ));
    }
    let allowed = allowed_cpus();
    r.cpus_allowed = allowed.len();
    if let Some(prio) = policy.fifo_priority {
        let param = libc::sched_param {
            sched_priority: prio.clamp(1, 99),
        };
        // SAFETY: `param` is a valid sched_param; pthread_self is the caller.
        let rc =
            unsafe { libc::pthread_setschedparam(libc::pthread_self(), libc::SCHED_FIFO, &param) };
        if rc == 0 {
            r.scheduler = "SCHED_FIFO".into();
            r.priority = Some(param.sched_priority);
        } else {
            r.notes.push(format!(
                "SCHED_FIFO priority {} refused ({}): running on the normal scheduler, \
                 so ticks can start late when other processes load the machine",
                param.sched_priority,
                std::io::Error::from_raw_os_error(rc)
            ));
        }
    } else {
        r.notes
            .push("real-time priority not requested: normal scheduler".into());
    }
    let core = match policy.pin {
        PinPolicy::Off => {
            r.notes.push("core pinning off by request".into());
            None
        }
        PinPolicy::Core(c) => Some(c),
        PinPolicy::Auto => {
            if allowed.len() >= 4 {
                allowed.last().copied()
            } else {
                r.notes.push(format!(
                    "not pinned: only {} core(s) allowed, pinning would stop the thread \
                     moving to a free core",
                    allowed.len()
                ));
                None
            }
        }
    };
    if let Some(c) = core {
        if pin_to(c) {
            r.pinned_core = Some(c);
        } else {
            r.notes.push(format!(
                "pinning to core {c} refused: {}",
                std::io::Error::last_os_error()
            ));
        }
    }
    if policy.lock_memory {
        // SAFETY: mlockall takes flags only.
        let rc = unsafe { libc::mlockall(libc::MCL_CURRENT) };
        if rc == 0 {
            r.memory_locked = true;
        } else {
            r.notes.push(format!(
                "memory not locked (mlockall: {}): a page fault can delay a tick",
                std::io::Error::last_os_error()
            ));
        }
    }
    r
}

/// Undoes the memory lock of [`apply_rt_policy`] (called when a run ends,
/// so a long-lived process does not keep everything it maps locked).
pub fn unlock_memory() {
    // SAFETY: munlockall takes no arguments.
    unsafe {
        libc::munlockall();
    }
}

/// The CPUs the calling thread may run on.
pub fn allowed_cpus() -> Vec<usize> {
    // SAFETY: a zeroed cpu_set_t is a valid empty set; sched_getaffinity
    // writes at most size_of::<cpu_set_t>() bytes into it.
    unsafe {
        let mut set: libc::cpu_set_t = std::mem::zeroed();
        if libc::sched_getaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &mut set) != 0 {
            return vec![0];
        }
        (0..libc::CPU_SETSIZE as usize)
            .filter(|&c| libc::CPU_ISSET(c, &set))
            .collect()
    }
}

fn pin_to(core: usize) -> bool {
    if core >= libc::CPU_SETSIZE as usize {
        return false;
    }
    // SAFETY: as in `allowed_cpus`; the set is fully initialised before use.
    unsafe {
        let mut set: libc::cpu_set_t = std::mem::zeroed();
        libc::CPU_SET(core, &mut set);
        libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set) == 0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn clocks_advance() {
        let a = mono_ns();
        let c0 = thread_cpu_ns();
        let mut x = 0u64;
        for i in 0..100_000u64 {
            x = x.wrapping_add(i * i);
        }
        std::hint::black_box(x);
        assert!(mono_ns() > a);
        assert!(thread_cpu_ns() >= c0);
    }

    #[test]
    fn wait_until_reaches_the_deadline() {
        let start = mono_ns();
        let deadline = start + 2_000_000;
        let woke = wait_until_ns(deadline, 200_000);
        assert!(woke >= deadline);
        // A past deadline returns at once.
        let t = wait_until_ns(start, 200_000);
        assert!(t >= deadline);
    }

    #[test]
    fn allowed_cpus_is_not_empty() {
        assert!(!allowed_cpus().is_empty());
    }
}
