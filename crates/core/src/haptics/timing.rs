//! Where a haptic tick's time goes: one timer per stage of
//! [`HapticScene::tick`](crate::haptics::HapticScene::tick).
//!
//! The tick runs five stages in order ([`Stage`]); each is wrapped in
//! [`StageTimer::time`], and the durations come back with the tick as a
//! [`StageTimes`] (in [`TickOutput::stage_times`](crate::haptics::TickOutput::stage_times)).
//! The glue between stages (copying results into the output) and the
//! handling of a fault (zeroing the pipeline, a reset) belong to no stage,
//! so the stages add up to at most the tick's own time.
//!
//! The clock is a [`StageClock`]: by default the monotonic
//! [`std::time::Instant`] (two reads per stage, a few tens of nanoseconds
//! each where the OS maps the clock into the process); [`StageClock::Off`]
//! reads no clock and reports zeros; [`StageClock::Custom`] takes any
//! monotonic nanosecond counter (a test's fake clock, a cycle counter,
//! the browser's `performance.now()`). On `wasm32` there is no monotonic
//! clock without the host's JavaScript: there `Monotonic` reads no clock,
//! as `Off` does, and a caller that has one passes it as `Custom`.
//! Nothing here allocates.
//!
//! ```
//! use hapticell_core::haptics::timing::{Stage, StageClock, StageTimer};
//! let mut timer = StageTimer::new(StageClock::Monotonic);
//! let x = timer.time(Stage::Read, || 2 + 2);
//! assert_eq!(x, 4);
//! let times = timer.times();
//! assert_eq!(times.step_ns, 0, "a stage that did not run reads zero");
//! assert_eq!(times.total_ns(), times.read_ns);
//! ```

#[cfg(not(target_arch = "wasm32"))]
use std::time::Instant;

/// A stage of the haptic tick, in the order the tick runs them. (Not the
/// force pipeline's stages, [`crate::haptics::Stages`]: those are all
/// inside [`Stage::Render`].)
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Stage {
    /// The device position mapped to the scene, and to the proxy with
    /// virtual coupling: the tool centre.
    Read,
    /// Held cells carried onto the tool, the collision query, new contacts
    /// engaged (and, in a tick without physics, the held cells moved onto
    /// the tool).
    Collide,
    /// The network's step or static solve (does not run in a tick without
    /// physics).
    Step,
    /// The no-sticking release rule and the tissue's force on the tool.
    React,
    /// The force pipeline and the session metrics.
    Render,
}

impl Stage {
    /// Every stage, in tick order.
    pub const ALL: [Stage; 5] = [
        Stage::Read,
        Stage::Collide,
        Stage::Step,
        Stage::React,
        Stage::Render,
    ];

    /// A short lower-case name (`read`, `collide`, `step`, `react`,
    /// `render`), as used in reports.
    pub fn name(self) -> &'static str {
        match self {
            Stage::Read => "read",
            Stage::Collide => "collide",
            Stage::Step => "step",
            Stage::React => "react",
            Stage::Render => "render",
        }
    }
}

/// The time each stage of one tick took (ns). A stage that did not run on
/// the tick (the step of a tick without physics, the stages after a fault)
/// reads zero.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct StageTimes {
    /// [`Stage::Read`] (ns).
    pub read_ns: u64,
    /// [`Stage::Collide`] (ns).
    pub collide_ns: u64,
    /// [`Stage::Step`] (ns).
    pub step_ns: u64,
    /// [`Stage::React`] (ns).
    pub react_ns: u64,
    /// [`Stage::Render`] (ns).
    pub render_ns: u64,
}

impl StageTimes {
    /// The time of `stage` (ns).
    pub fn get(&self, stage: Stage) -> u64 {
        match stage {
            Stage::Read => self.read_ns,
            Stage::Collide => self.collide_ns,
            Stage::Step => self.step_ns,
            Stage::React => self.react_ns,
            Stage::Render => self.render_ns,
        }
    }

    /// The time of `stage` (ns), to change.
    pub fn get_mut(&mut self, stage: Stage) -> &mut u64 {
        match stage {
            Stage::Read => &mut self.read_ns,
            Stage::Collide => &mut self.collide_ns,
            Stage::Step => &mut self.step_ns,
            Stage::React => &mut self.react_ns,
            Stage::Render => &mut self.render_ns,
        }
    }

    /// The sum over the stages (ns, saturating).
    pub fn total_ns(&self) -> u64 {
        Stage::ALL
            .iter()
            .fold(0u64, |s, &st| s.saturating_add(self.get(st)))
    }

    /// Each stage with its time (ns), in tick order.
    pub fn iter(&self) -> impl ExactSizeIterator<Item = (Stage, u64)> + '_ {
        Stage::ALL.into_iter().map(|s| (s, self.get(s)))
    }
}

/// Where stage timers read the time.
#[derive(Debug, Clone, Copy, Default)]
pub enum StageClock {
    /// [`std::time::Instant`]: the OS's monotonic clock (the default; on
    /// `wasm32`, where there is none, no clock is read).
    #[default]
    Monotonic,
    /// No clock is read; every stage reads zero.
    Off,
    /// A caller's clock: nanoseconds since any fixed origin, never
    /// decreasing (a decrease reads as zero). Called twice per stage.
    Custom(fn() -> u64),
}

/// A point in time as the timer's clock gives it.
#[derive(Debug, Clone, Copy)]
enum Mark {
    #[cfg(not(target_arch = "wasm32"))]
    Instant(Instant),
    Ns(u64),
    Off,
}

/// Times the stages of one tick: each [`StageTimer::time`] call adds the
/// duration of its closure to its stage. Copy-sized, allocation-free.
#[derive(Debug, Clone, Copy)]
pub struct StageTimer {
    clock: StageClock,
    times: StageTimes,
}

impl StageTimer {
    /// A timer reading `clock`, every stage at zero.
    pub fn new(clock: StageClock) -> Self {
        Self {
            clock,
            times: StageTimes::default(),
        }
    }

    #[inline]
    fn mark(&self) -> Mark {
        match self.clock {
            #[cfg(not(target_arch = "wasm32"))]
            StageClock::Monotonic => Mark::Instant(Instant::now()),
            #[cfg(target_arch = "wasm32")]
            StageClock::Monotonic => Mark::Off,
            StageClock::Off => Mark::Off,
            StageClock::Custom(now) => Mark::Ns(now()),
        }
    }

    #[inline]
    fn since(&self, start: Mark) -> u64 {
        match (start, self.clock) {
            #[cfg(not(target_arch = "wasm32"))]
            (Mark::Instant(t), _) => u64::try_from(t.elapsed().as_nanos()).unwrap_or(u64::MAX),
            (Mark::Ns(t), StageClock::Custom(now)) => now().saturating_sub(t),
            _ => 0,
        }
    }

    /// Runs `f` as (part of) `stage` and returns its result; the time it
    /// took is added to the stage.
    #[inline]
    pub fn time<R>(&mut self, stage: Stage, f: impl FnOnce() -> R) -> R {
        let start = self.mark();
        let r = f();
        let ns = self.since(start);
        let slot = self.times.get_mut(stage);
        *slot = slot.saturating_add(ns);
        r
    }

    /// The times so far.
    pub fn times(&self) -> StageTimes {
        self.times
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::atomic::{AtomicU64, Ordering};

    static FAKE_NS: AtomicU64 = AtomicU64::new(0);

    /// Each read advances the fake clock by 10 ns.
    fn fake_now() -> u64 {
        FAKE_NS.fetch_add(10, Ordering::Relaxed)
    }

    #[test]
    fn custom_clock_adds_per_stage() {
        let mut t = StageTimer::new(StageClock::Custom(fake_now));
        t.time(Stage::Read, || {
            FAKE_NS.fetch_add(1000, Ordering::Relaxed);
        });
        t.time(Stage::Render, || ());
        t.time(Stage::Render, || ());
        let s = t.times();
        assert_eq!(s.read_ns, 1010);
        assert_eq!(s.render_ns, 20);
        assert_eq!((s.collide_ns, s.step_ns, s.react_ns), (0, 0, 0));
        assert_eq!(s.total_ns(), 1030);
        let names: Vec<_> = s.iter().map(|(st, _)| st.name()).collect();
        assert_eq!(names, ["read", "collide", "step", "react", "render"]);
    }

    #[test]
    fn off_reads_zero_and_monotonic_measures() {
        let mut off = StageTimer::new(StageClock::Off);
        off.time(Stage::Step, || {
            std::thread::sleep(std::time::Duration::from_millis(2))
        });
        assert_eq!(off.times(), StageTimes::default());
        let mut on = StageTimer::new(StageClock::Monotonic);
        let outer = Instant::now();
        on.time(Stage::Step, || {
            std::thread::sleep(std::time::Duration::from_millis(2))
        });
        let outer_ns = outer.elapsed().as_nanos() as u64;
        let step = on.times().step_ns;
        // A sleep lasts at least as long as asked; the stage is inside the
        // outer measurement.
        assert!(
            (2_000_000..=outer_ns).contains(&step),
            "{step} of {outer_ns}"
        );
    }
}
