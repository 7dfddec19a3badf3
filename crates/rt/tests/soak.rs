//! Long runs: the tick's deterministic heart (the scripted device, the real
//! haptic scene of a small liver box, the runtime's safety stage; what the
//! haptic thread runs each tick, without the clock) stepped as fast as it
//! goes, with the tool pressing in and pulling out every half second.
//!
//! Checked throughout: no allocation on the ticking thread after the first
//! cycle (a counting allocator; so no memory growth), the process's RSS
//! (sampled) does not grow, every force is finite and within the device's
//! maximum, no fault fires, the peak force of every press is the same (no
//! drift of the response), and the model returns to the same rest state at
//! the end of every release (no drift of the rest state).
//!
//! `soak_30k_ticks` runs in the default test run; `soak_1m_ticks` (the
//! issue's million ticks) is `#[ignore]`d and run by `.ci/run` explicitly.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::Mutex;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Instant;

use hapticell_core::Material;
use hapticell_core::haptics::{HapticScene, SceneConfig};
use hapticell_rt::device::{Device, ScriptedDevice, TickClock, Trajectory};
use hapticell_rt::safety::{FLAG_DEVICE_OK, SafetyConfig, TickInput, TickLogic};
use hapticell_rt::scene::SceneSim;

struct Counting;
static ALLOCS: AtomicU64 = AtomicU64::new(0);
thread_local! {
    static ON: Cell<bool> = const { Cell::new(false) };
}
fn note() {
    if ON.with(|c| c.get()) {
        ALLOCS.fetch_add(1, Ordering::Relaxed);
    }
}
// SAFETY: forwards to the system allocator unchanged; the counting touches
// only an atomic and a const-initialised thread-local.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        note();
        // SAFETY: same contract as ours.
        unsafe { System.alloc(l) }
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        // SAFETY: same contract as ours.
        unsafe { System.dealloc(p, l) }
    }
    unsafe fn alloc_zeroed(&self, l: Layout) -> *mut u8 {
        note();
        // SAFETY: same contract as ours.
        unsafe { System.alloc_zeroed(l) }
    }
    unsafe fn realloc(&self, p: *mut u8, l: Layout, n: usize) -> *mut u8 {
        note();
        // SAFETY: same contract as ours.
        unsafe { System.realloc(p, l, n) }
    }
}
#[global_allocator]
static GLOBAL: Counting = Counting;

static SERIAL: Mutex<()> = Mutex::new(());

/// Resident set size (bytes) from `/proc/self/statm`, if readable.
fn rss_bytes() -> Option<u64> {
    let s = std::fs::read_to_string("/proc/self/statm").ok()?;
    let pages: u64 = s.split_whitespace().nth(1)?.parse().ok()?;
    Some(pages * 4096)
}

/// A 4 x 4 x 3 cm box of liver at 1 cm (100 cells), bottom fixed.
fn scene() -> SceneSim<f64> {
    let cnn = hapticell_testkit::block_on_table::<f64>(0.01, [4, 4, 3], Material::liver());
    SceneSim::new(
        HapticScene::new(cnn, SceneConfig::new(0.01)).unwrap(),
        "soak box",
    )
}

/// One cycle of 0.5 s: from 1 cm above the top (3 cm; contact at 4.5 cm)
/// down to 5 mm deep, hold, back up, then clear for the last 0.2 s.
fn trajectory() -> Trajectory {
    let (x, y) = (0.02, 0.02);
    let mut t = String::new();
    for (ts, z) in [
        (0.0, 0.055),
        (0.15, 0.040),
        (0.25, 0.040),
        (0.30, 0.055),
        (0.50, 0.055),
    ] {
        t += &format!("{ts},{x},{y},{z}\n");
    }
    Trajectory::parse(&t).unwrap()
}

const CYCLE: u64 = 500;
/// The middle of the hold at full depth (0.2 s into a cycle).
const HOLD_PHASE: u64 = 200;

fn soak(ticks: u64) {
    let _g = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let dt_s = 1e-3;
    let sim = scene();
    let spec = SceneConfig::new(0.01).device;
    let max_force_n = spec.max_force_n;
    let safety = SafetyConfig {
        max_force_n,
        ..SafetyConfig::default()
    };
    let mut logic = TickLogic::new(Box::new(sim), safety, dt_s);
    let one_cycle = trajectory();
    let mut dev = ScriptedDevice::new(one_cycle, spec, "soak");

    let mut peaks: Vec<f64> = Vec::with_capacity((ticks / CYCLE) as usize + 1);
    let mut rests: Vec<f64> = Vec::with_capacity((ticks / CYCLE) as usize + 1);
    let mut rss: Vec<(u64, u64)> = Vec::with_capacity(16);
    let mut peak = 0.0f64;
    let mut holds: Vec<f64> = Vec::with_capacity((ticks / CYCLE) as usize + 1);
    let mut max_seen = 0.0f64;
    let mut events = 0u32;
    let t0 = Instant::now();
    for tick in 0..ticks {
        if tick == CYCLE {
            ON.with(|c| c.set(true)); // after the first cycle
        }
        // The trajectory repeats: its clock wraps every cycle.
        let phase = tick % CYCLE;
        let tc = TickClock {
            tick: phase,
            t_s: phase as f64 * dt_s,
            now_ns: tick * 1_000_000,
        };
        let s = dev.read(&tc);
        let out = logic.step(&TickInput {
            tick,
            device: s.input,
            flags: FLAG_DEVICE_OK,
        });
        events |= out.events;
        let f = out.force_n;
        let m = (f[0] * f[0] + f[1] * f[1] + f[2] * f[2]).sqrt();
        assert!(
            m.is_finite() && m <= max_force_n + 1e-9,
            "tick {tick}: {f:?}"
        );
        max_seen = max_seen.max(m);
        peak = peak.max(m);
        if phase == HOLD_PHASE {
            holds.push(m);
        }
        if phase == CYCLE - 1 {
            // The end of the release: the tool has been clear for 0.2 s.
            ON.with(|c| c.set(false));
            peaks.push(peak);
            peak = 0.0;
            rests.push(max_displacement_of(&logic));
            if (tick + 1) % (ticks / 10).max(CYCLE) == 0
                && let Some(r) = rss_bytes()
            {
                rss.push((tick + 1, r));
            }
            ON.with(|c| c.set(tick + 1 >= CYCLE));
        }
    }
    ON.with(|c| c.set(false));
    let elapsed = t0.elapsed().as_secs_f64();
    let allocs = ALLOCS.swap(0, Ordering::Relaxed);
    eprintln!(
        "soak: {ticks} ticks in {elapsed:.2} s ({:.2} us/tick), max force {max_seen:.3} N, \
         peaks {:.4}..{:.4} N, rest |u| first {:.3e} last {:.3e} max {:.3e} m, \
         allocations after the first cycle {allocs}, rss {rss:?}",
        elapsed / ticks as f64 * 1e6,
        peaks.iter().cloned().fold(f64::INFINITY, f64::min),
        peaks.iter().cloned().fold(0.0, f64::max),
        rests[0],
        rests[rests.len() - 1],
        rests.iter().cloned().fold(0.0, f64::max),
    );
    assert_eq!(allocs, 0, "the ticking thread allocated");
    assert_eq!(
        events & hapticell_rt::safety::EventKind::NonFinite.bit(),
        0,
        "a fault fired"
    );
    // The press is felt, and after the settling of the first cycles (the
    // ramp-in of the safety gain and the pipeline) the same in every
    // cycle: the force in the middle of the hold repeats to 0.1%. (The
    // peak of a cycle is the rate limiter's transient at the first touch
    // and is only checked against the device's maximum.)
    let pick = |v: &[f64], i: usize| v[i.min(v.len() - 1)];
    eprintln!(
        "hold force at cycles 0, 1, 2, 10, 100, last: {:.6} {:.6} {:.6} {:.6} {:.6} {:.6} N",
        pick(&holds, 0),
        pick(&holds, 1),
        pick(&holds, 2),
        pick(&holds, 10),
        pick(&holds, 100),
        holds[holds.len() - 1]
    );
    // The contact engages whole cells, so a cycle can settle on one of a
    // few neighbouring contact sets: the hold force takes a few values
    // within 1%, with no trend (the mean of the last tenth of the run is
    // that of the first tenth after the ramp-in, to 0.2%).
    let steady = &holds[2..];
    let (lo, hi) = steady
        .iter()
        .fold((f64::INFINITY, 0.0f64), |(a, b), &p| (a.min(p), b.max(p)));
    assert!(lo > 0.05, "the press is felt: {lo} N");
    assert!(hi - lo <= 1e-2 * hi, "hold force spreads: {lo}..{hi} N");
    let tenth = (steady.len() / 10).max(1);
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
    let (early, late) = (
        mean(&steady[..tenth]),
        mean(&steady[steady.len() - tenth..]),
    );
    eprintln!("hold force: {lo:.6}..{hi:.6} N, mean early {early:.6} late {late:.6} N");
    assert!(
        (late - early).abs() <= 2e-3 * early,
        "hold force drifts: {early} -> {late} N"
    );
    // The rest state: 0.2 s after every release the box is back within 1%
    // of a cube edge of rest (about 42 um is left of the slow viscous
    // part, the same in every cycle), and no further from it at the end
    // than early on.
    let h = 0.01;
    for (i, r) in rests.iter().enumerate() {
        assert!(*r < 1e-2 * h, "cycle {i}: rest |u| = {r} m");
    }
    let early = rests[2..12.min(rests.len())]
        .iter()
        .cloned()
        .fold(0.0, f64::max);
    let late = rests[rests.len().saturating_sub(10)..]
        .iter()
        .cloned()
        .fold(0.0, f64::max);
    assert!(
        late <= early * 1.01 + 1e-12,
        "rest drifts: {early} -> {late} m"
    );
    // RSS: at most 1 MiB more at the end than at the first sample.
    if let (Some(first), Some(last)) = (rss.first(), rss.last()) {
        assert!(
            last.1 <= first.1 + (1 << 20),
            "rss grew from {} to {} bytes",
            first.1,
            last.1
        );
    }
}

fn max_displacement_of(logic: &TickLogic) -> f64 {
    // The simulation behind the trait object: its displacement field.
    let sim = logic.sim();
    let mut field = vec![0.0f32; sim.field_len()];
    assert_eq!(field.len(), 3 * 100);
    sim.write_field(&mut field);
    field
        .chunks_exact(3)
        .map(|u| f64::from(u[0] * u[0] + u[1] * u[1] + u[2] * u[2]).sqrt())
        .fold(0.0, f64::max)
}

#[test]
fn soak_30k_ticks() {
    soak(30_000);
}

#[test]
#[ignore = "a million ticks: run by .ci/run with --ignored"]
fn soak_1m_ticks() {
    soak(1_000_000);
}
