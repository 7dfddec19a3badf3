//! The deterministic heart of a tick: the simulation step followed by the
//! runtime's safety stage (the watchdog's force gain). Everything that
//! decides the force is in [`TickInput`], which is what a recording stores,
//! so replaying the inputs through a fresh [`TickLogic`] reproduces the
//! force history bit for bit.
//!
//! # The watchdog
//!
//! | condition | detected by | force | recovery |
//! |---|---|---|---|
//! | the device is silent for longer than `silent_timeout_s` | the loop (age of the last fresh sample) | ramps to zero in `ramp_out_s` | ramps back in when data comes again |
//! | `overrun_limit` consecutive ticks whose own CPU time exceeded the period | the loop | ramps to zero in `ramp_out_s`, latched | [`crate::runtime::Control::reset`] |
//! | the simulation returns a non-finite force or reports a fault | this stage | zero at once (that tick) | the simulation is reset at once and the force ramps back in |
//! | the simulation reports its force as stalled (the two-loop haptics' physics delivered no new contact model within its timeout) | the simulation | ramps to zero in `ramp_out_s` | ramps back in when fresh models come again |
//!
//! The force always starts at zero and ramps in over `ramp_in_s`, and is
//! capped at the device's maximum force.

use serde::Serialize;

use crate::device::DeviceInput;
use crate::sim::{SimOutput, Simulation};

/// Input flag: the device delivered fresh data recently.
pub const FLAG_DEVICE_OK: u32 = 1;
/// Input flag: the loop saw too many consecutive compute overruns.
pub const FLAG_TIMING_FAULT: u32 = 2;
/// Input flag: a reset was requested.
pub const FLAG_RESET: u32 = 4;
/// Input flag: the device has not delivered any data yet, so its reading
/// is no position: the simulation is not ticked with it (it would step the
/// tissue with a tool where there is none, and the physics thread of the
/// two loops would make its contact model there).
pub const FLAG_NO_DATA: u32 = 8;

/// Everything that decides a tick's force: what a recording stores.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct TickInput {
    /// Tick index.
    pub tick: u64,
    /// The device reading.
    pub device: DeviceInput,
    /// `FLAG_*` bits.
    pub flags: u32,
}

/// Settings of the safety stage.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct SafetyConfig {
    /// Time for the force gain to go from 0 to 1 (s).
    pub ramp_in_s: f64,
    /// Time for it to go from 1 to 0 (s).
    pub ramp_out_s: f64,
    /// Force cap (N), normally the device's maximum.
    pub max_force_n: f64,
    /// Device silence after which the force ramps out (s).
    pub silent_timeout_s: f64,
    /// Consecutive compute overruns that trip the watchdog.
    pub overrun_limit: u32,
    /// Largest change of the force sent to the device per second (N/s),
    /// the last stage before the device, after the gain and the cap;
    /// `None` takes `max_force_n` per 50 ms (as the engine's own pipeline).
    /// A ramp-out (a silent device, a stalled physics, a trip) lowers the
    /// force at the ramp's own pace, and a fault zeroes it at once.
    pub max_force_rate_n_per_s: Option<f64>,
}

impl SafetyConfig {
    /// The largest change (in magnitude, N) of the sent force in a tick of
    /// `dt_s`: [`SafetyConfig::max_force_rate_n_per_s`] times the tick, by
    /// default the maximum force over 50 ms.
    pub fn max_step_n(&self, dt_s: f64) -> f64 {
        self.max_force_rate_n_per_s
            .unwrap_or(self.max_force_n / 0.05)
            * dt_s
    }
}

impl Default for SafetyConfig {
    fn default() -> Self {
        Self {
            ramp_in_s: 0.2,
            ramp_out_s: 0.02,
            max_force_n: crate::device::DeviceSpec::falcon().max_force_n,
            silent_timeout_s: 0.05,
            overrun_limit: 5,
            max_force_rate_n_per_s: None,
        }
    }
}

/// Kinds of watchdog events.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum EventKind {
    /// The device went silent (force ramping out).
    DeviceSilent,
    /// The device delivers data again (force ramping in).
    DeviceBack,
    /// Too many consecutive compute overruns (force ramping out, latched).
    Overrun,
    /// A non-finite force or a fault the simulation reported (NaN, a
    /// runaway state): force zeroed, model reset.
    NonFinite,
    /// A reset was requested and done.
    Reset,
    /// The simulation's physics stopped delivering (force ramping out).
    PhysicsStalled,
    /// The physics delivers again (force ramping in).
    PhysicsBack,
}

impl EventKind {
    /// All kinds, in bit order.
    pub const ALL: [EventKind; 7] = [
        EventKind::DeviceSilent,
        EventKind::DeviceBack,
        EventKind::Overrun,
        EventKind::NonFinite,
        EventKind::Reset,
        EventKind::PhysicsStalled,
        EventKind::PhysicsBack,
    ];
    /// Its bit in [`TickOutcome::events`].
    pub fn bit(self) -> u32 {
        1 << (self as u32)
    }
    /// Its name in reports (`snake_case`).
    pub fn name(self) -> &'static str {
        match self {
            EventKind::DeviceSilent => "device_silent",
            EventKind::DeviceBack => "device_back",
            EventKind::Overrun => "overrun",
            EventKind::NonFinite => "non_finite",
            EventKind::Reset => "reset",
            EventKind::PhysicsStalled => "physics_stalled",
            EventKind::PhysicsBack => "physics_back",
        }
    }
    /// A sentence for reports.
    pub fn describe(self) -> &'static str {
        match self {
            EventKind::DeviceSilent => "device silent: force ramped to zero",
            EventKind::DeviceBack => "device delivering again: force ramping in",
            EventKind::Overrun => "consecutive compute overruns: force ramped to zero until reset",
            EventKind::NonFinite => "non-finite or runaway physics: force zeroed, model reset",
            EventKind::Reset => "reset: model at rest, force ramping in",
            EventKind::PhysicsStalled => {
                "physics stalled (no new contact model in time): force ramped to zero"
            }
            EventKind::PhysicsBack => "physics delivering again: force ramping in",
        }
    }
}

/// What a tick produced.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct TickOutcome {
    /// The force sent to the device (N).
    pub force_n: [f64; 3],
    /// The simulation's force before the safety gain (N; zero if
    /// non-finite).
    pub raw_force_n: [f64; 3],
    /// The tool position (m).
    pub tool_m: [f64; 3],
    /// Contact.
    pub contact: bool,
    /// The safety gain (0..=1).
    pub gain: f64,
    /// `protocol::STATUS_*` bits.
    pub status: u32,
    /// [`EventKind::bit`]s of the events of this tick.
    pub events: u32,
}

/// The simulation plus the safety stage.
pub struct TickLogic {
    sim: Box<dyn Simulation>,
    cfg: SafetyConfig,
    dt_s: f64,
    gain: f64,
    tripped: bool,
    silent: bool,
    stalled: bool,
    /// The force sent on the last tick (N).
    last_n: [f64; 3],
}

impl TickLogic {
    /// Wraps `sim` stepping by `dt_s`.
    pub fn new(sim: Box<dyn Simulation>, cfg: SafetyConfig, dt_s: f64) -> Self {
        Self {
            sim,
            cfg,
            dt_s,
            gain: 0.0,
            tripped: false,
            silent: false,
            stalled: false,
            last_n: [0.0; 3],
        }
    }

    /// The simulation.
    pub fn sim(&self) -> &dyn Simulation {
        &*self.sim
    }

    /// Gives the simulation back.
    pub fn into_sim(self) -> Box<dyn Simulation> {
        self.sim
    }

    /// Whether the watchdog is latched off (overruns) until a reset.
    pub fn tripped(&self) -> bool {
        self.tripped
    }

    /// The current force gain.
    pub fn gain(&self) -> f64 {
        self.gain
    }

    /// Runs one tick. Allocation-free as long as the simulation's is.
    pub fn step(&mut self, input: &TickInput) -> TickOutcome {
        let mut events = 0;
        if input.flags & FLAG_RESET != 0 {
            self.sim.reset();
            self.tripped = false;
            self.gain = 0.0;
            self.last_n = [0.0; 3];
            events |= EventKind::Reset.bit();
        }
        if input.flags & FLAG_TIMING_FAULT != 0 && !self.tripped {
            self.tripped = true;
            events |= EventKind::Overrun.bit();
        }
        let silent = input.flags & FLAG_DEVICE_OK == 0;
        if silent != self.silent {
            self.silent = silent;
            events |= if silent {
                EventKind::DeviceSilent.bit()
            } else {
                EventKind::DeviceBack.bit()
            };
        }
        if input.flags & FLAG_NO_DATA != 0 {
            return self.zero(input, events);
        }
        let out: SimOutput = self.sim.tick(&input.device, self.dt_s);
        let finite = !out.fault
            && out.force_n.iter().all(|f| f.is_finite())
            && out.tool_m.iter().all(|f| f.is_finite());
        if !finite {
            self.sim.reset();
            return self.zero(input, events | EventKind::NonFinite.bit());
        }
        if out.stalled != self.stalled {
            self.stalled = out.stalled;
            events |= if out.stalled {
                EventKind::PhysicsStalled.bit()
            } else {
                EventKind::PhysicsBack.bit()
            };
        }
        let ramping_out = silent || self.stalled || self.tripped;
        if ramping_out {
            self.gain = (self.gain - self.dt_s / self.cfg.ramp_out_s).max(0.0);
        } else {
            self.gain = (self.gain + self.dt_s / self.cfg.ramp_in_s).min(1.0);
        }
        let mut f = out.force_n.map(|c| c * self.gain);
        let norm = (f[0] * f[0] + f[1] * f[1] + f[2] * f[2]).sqrt();
        if norm > self.cfg.max_force_n {
            let s = self.cfg.max_force_n / norm;
            f = f.map(|c| c * s);
        }
        // The rate limit, last: the change of what the device renders.
        let f = self.rate_limited(f, ramping_out);
        self.last_n = f;
        TickOutcome {
            force_n: f,
            raw_force_n: out.force_n,
            tool_m: out.tool_m,
            contact: out.contact,
            gain: self.gain,
            status: self.status(out.contact),
            events,
        }
    }

    /// Exactly zero force on this tick, the ramp back at its start.
    fn zero(&mut self, input: &TickInput, events: u32) -> TickOutcome {
        self.gain = 0.0;
        self.last_n = [0.0; 3];
        TickOutcome {
            force_n: [0.0; 3],
            raw_force_n: [0.0; 3],
            tool_m: input.device.position_m,
            contact: false,
            gain: 0.0,
            status: self.status(false),
            events,
        }
    }

    /// The largest change of the sent force per tick (N).
    pub fn max_step_n(&self) -> f64 {
        self.cfg.max_step_n(self.dt_s)
    }

    /// `f` moved towards from the last tick's force by at most
    /// [`TickLogic::max_step_n`], direction kept; while ramping out a
    /// force no larger than the last is sent as it is (the ramp's pace).
    fn rate_limited(&self, f: [f64; 3], ramping_out: bool) -> [f64; 3] {
        let sq = |v: [f64; 3]| v[0] * v[0] + v[1] * v[1] + v[2] * v[2];
        if ramping_out && sq(f) <= sq(self.last_n) {
            return f;
        }
        let step = self.max_step_n();
        let d: [f64; 3] = std::array::from_fn(|a| f[a] - self.last_n[a]);
        let len = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
        if len <= step || !(len.is_finite() && step.is_finite()) {
            return f;
        }
        let s = step / len;
        std::array::from_fn(|a| self.last_n[a] + d[a] * s)
    }

    fn status(&self, contact: bool) -> u32 {
        use crate::protocol::*;
        let mut s = 0;
        if self.gain > 0.0 {
            s |= STATUS_ACTIVE;
        }
        if self.tripped {
            s |= STATUS_TRIPPED;
        }
        if self.silent {
            s |= STATUS_SILENT;
        }
        if contact {
            s |= STATUS_CONTACT;
        }
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::SpringWall;

    /// The default force cap: a Falcon's.
    const MAX: f64 = 8.0;

    fn input(tick: u64, z: f64, flags: u32) -> TickInput {
        TickInput {
            tick,
            device: DeviceInput {
                position_m: [0.0, 0.0, z],
                ..DeviceInput::default()
            },
            flags,
        }
    }

    fn logic(sim: SpringWall) -> TickLogic {
        TickLogic::new(Box::new(sim), SafetyConfig::default(), 0.001)
    }

    /// Before the device's first data there is no position: the
    /// simulation's answer for the default reading (here a tool 1 cm into
    /// the wall) is not asked for, and the force stays zero until data
    /// comes, then ramps in.
    #[test]
    fn no_data_yet_ticks_no_simulation() {
        let mut l = logic(SpringWall::new(0.0, 1000.0));
        for t in 0..5 {
            let o = l.step(&input(t, -0.01, FLAG_NO_DATA));
            assert_eq!(
                (o.force_n, o.raw_force_n, o.contact),
                ([0.0; 3], [0.0; 3], false)
            );
        }
        let o = l.step(&input(5, -0.01, FLAG_DEVICE_OK));
        assert!(
            o.contact && o.force_n[2] > 0.0 && o.force_n[2] < 0.1,
            "{o:?}"
        );
    }

    #[test]
    fn ramps_in_caps_and_ramps_out_when_silent() {
        let mut l = logic(SpringWall::new(0.0, 1000.0));
        // 1 cm deep: 10 N raw, capped at the Falcon's 8 N once ramped in.
        let o = l.step(&input(0, -0.01, FLAG_DEVICE_OK));
        assert!(
            (o.force_n[2] - 10.0 * 0.005).abs() < 1e-12,
            "{:?}",
            o.force_n
        );
        let mut last = o.force_n[2];
        for t in 1..200 {
            let o = l.step(&input(t, -0.01, FLAG_DEVICE_OK));
            assert!(o.force_n[2] >= last - 1e-12 && o.force_n[2] <= MAX + 1e-12);
            last = o.force_n[2];
        }
        assert_eq!(l.gain(), 1.0);
        assert!((last - MAX).abs() < 1e-12);
        // Silent: gone within ramp_out (20 ms = 20 ticks), an event on the edge.
        let o = l.step(&input(200, -0.01, 0));
        assert_eq!(o.events, EventKind::DeviceSilent.bit());
        for t in 201..220 {
            l.step(&input(t, -0.01, 0));
        }
        assert_eq!(l.step(&input(220, -0.01, 0)).force_n, [0.0; 3]);
        let o = l.step(&input(221, -0.01, FLAG_DEVICE_OK));
        assert_eq!(o.events, EventKind::DeviceBack.bit());
        assert!(o.force_n[2] > 0.0);
    }

    /// A simulation whose force rises by `step_n` per tick from zero up to
    /// `top_n` (as a pipeline at its own rate limit), then jumps to
    /// `jump_n` at tick `jump_at`.
    struct Rising {
        tick: u64,
        step_n: f64,
        top_n: f64,
        jump_at: u64,
        jump_n: f64,
    }

    impl Simulation for Rising {
        fn tick(&mut self, input: &DeviceInput, _dt_s: f64) -> SimOutput {
            let t = self.tick;
            self.tick += 1;
            let f = if t >= self.jump_at {
                self.jump_n
            } else {
                (self.step_n * t as f64).min(self.top_n)
            };
            SimOutput {
                force_n: [0.0, 0.0, f],
                contact: true,
                tool_m: input.position_m,
                ..SimOutput::default()
            }
        }
        fn reset(&mut self) {
            self.tick = 0;
        }
        fn nodes(&self) -> usize {
            0
        }
    }

    /// The ramp-in multiplies a force that is already rising at its own
    /// limit; the rate limit after the gain keeps the sent force's change
    /// per tick within the limit, and a jump of the simulation's force
    /// is spread out.
    #[test]
    fn the_rate_limit_is_the_last_stage() {
        let sim = Rising {
            tick: 0,
            step_n: 0.178,
            top_n: 8.0,
            jump_at: 400,
            jump_n: 2.0,
        };
        let mut l = TickLogic::new(Box::new(sim), SafetyConfig::default(), 0.001);
        let limit = l.max_step_n();
        assert!((limit - MAX / 0.05 * 0.001).abs() < 1e-12);
        let mut last = 0.0;
        let mut largest = 0.0f64;
        for t in 0..500 {
            let o = l.step(&input(t, -0.01, FLAG_DEVICE_OK));
            largest = largest.max((o.force_n[2] - last).abs());
            last = o.force_n[2];
            if t == 400 {
                // The jump from 8 N to 2 N: one limited step down.
                assert!((o.force_n[2] - (8.0 - limit)).abs() < 1e-9, "{o:?}");
            }
        }
        assert!(
            largest <= limit + 1e-12,
            "{largest} N in one tick against {limit} N"
        );
        assert!((last - 2.0).abs() < 1e-12, "reaches the new force: {last}");
    }

    #[test]
    fn non_finite_is_zero_in_the_same_tick_then_recovers() {
        let mut w = SpringWall::new(0.0, 100.0);
        w.nan_at_tick = Some(300);
        let mut l = logic(w);
        for t in 0..300 {
            l.step(&input(t, -0.01, FLAG_DEVICE_OK));
        }
        let o = l.step(&input(300, -0.01, FLAG_DEVICE_OK));
        assert_eq!(o.force_n, [0.0; 3]);
        assert_eq!(o.events, EventKind::NonFinite.bit());
        let o = l.step(&input(301, -0.01, FLAG_DEVICE_OK));
        assert!(
            o.force_n[2] > 0.0 && o.force_n[2] < 0.01,
            "ramping in again"
        );
    }

    #[test]
    fn overrun_latches_until_reset() {
        let mut l = logic(SpringWall::new(0.0, 100.0));
        for t in 0..300 {
            l.step(&input(t, -0.01, FLAG_DEVICE_OK));
        }
        let o = l.step(&input(300, -0.01, FLAG_DEVICE_OK | FLAG_TIMING_FAULT));
        assert_eq!(o.events, EventKind::Overrun.bit());
        assert!(l.tripped());
        let mut o = o;
        for t in 301..400 {
            o = l.step(&input(t, -0.01, FLAG_DEVICE_OK));
        }
        assert_eq!(o.force_n, [0.0; 3], "stays off");
        assert_ne!(o.status & crate::protocol::STATUS_TRIPPED, 0);
        let o = l.step(&input(400, -0.01, FLAG_DEVICE_OK | FLAG_RESET));
        assert_eq!(o.events, EventKind::Reset.bit());
        assert!(!l.tripped());
        assert!(o.force_n[2] > 0.0);
    }
}
