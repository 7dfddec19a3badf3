//! Steady-state ticks allocate nothing: a counting global allocator counts
//! the haptic thread's allocations between the end of the warm-up and the
//! last tick (the runtime's thread hook switches counting on and off for
//! that thread only), with every part of a tick in use: a device, the
//! safety stage, the writer ring with force.csv and a recording, the tool
//! snapshot and the displacement-field snapshot.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::net::UdpSocket;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Duration;

mod common;

use hapticell_rt::clock::{PinPolicy, RtPolicy};
use hapticell_rt::device::{
    Device, DeviceSpec, ScriptedDevice, Trajectory, UdpConfig, UdpDevice, VirtualDevice,
};
use hapticell_rt::protocol::StatePacket;
use hapticell_rt::runtime::{self, RunConfig, ThreadEvent};
use hapticell_rt::sim::{SimOutput, Simulation, SpringWall};

struct Counting;

static BYTES: AtomicU64 = AtomicU64::new(0);
static COUNT: AtomicU64 = AtomicU64::new(0);
thread_local! {
    static ON: Cell<bool> = const { Cell::new(false) };
}

fn note(size: usize) {
    if ON.with(|c| c.get()) {
        BYTES.fetch_add(size as u64, Ordering::Relaxed);
        COUNT.fetch_add(1, Ordering::Relaxed);
    }
}

// SAFETY: forwards to the system allocator unchanged; the counting touches
// only atomics and a const-initialised thread-local (no allocation).
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        note(layout.size());
        // SAFETY: same contract as ours.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: same contract as ours.
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        note(layout.size());
        // SAFETY: same contract as ours.
        unsafe { System.alloc_zeroed(layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        note(new_size);
        // SAFETY: same contract as ours.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

fn hook(e: ThreadEvent) {
    match e {
        ThreadEvent::WarmedUp => ON.with(|c| c.set(true)),
        ThreadEvent::Stopping => ON.with(|c| c.set(false)),
        ThreadEvent::Started => {}
    }
}

/// A wall that also shares a small displacement field, so the field
/// snapshot path runs too.
struct FieldWall(SpringWall, Vec<f32>);
impl Simulation for FieldWall {
    fn tick(&mut self, input: &hapticell_rt::device::DeviceInput, dt_s: f64) -> SimOutput {
        let o = self.0.tick(input, dt_s);
        self.1[0] = o.force_n[2] as f32;
        o
    }
    fn reset(&mut self) {
        self.0.reset()
    }
    fn nodes(&self) -> usize {
        self.1.len() / 3
    }
    fn field_len(&self) -> usize {
        self.1.len()
    }
    fn write_field(&self, out: &mut [f32]) {
        out.copy_from_slice(&self.1);
    }
}

fn run_counted(
    sim: Box<dyn Simulation>,
    device: Box<dyn Device>,
    tag: &str,
    feed: Option<std::net::SocketAddr>,
) -> (u64, u64, u64) {
    let dir = std::env::temp_dir().join(format!("hc-alloc-{}-{tag}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let cfg = RunConfig {
        rate_hz: 1000.0,
        duration_s: Some(0.8),
        force_csv: Some(dir.join("force.csv")),
        record: Some(dir.join("session.hcrec")),
        field_every: 10,
        thread_hook: Some(hook),
        rt: RtPolicy {
            lock_memory: false,
            pin: PinPolicy::Off,
            ..RtPolicy::default()
        },
        ..RunConfig::default()
    };
    BYTES.store(0, Ordering::Relaxed);
    COUNT.store(0, Ordering::Relaxed);
    let run = runtime::start(sim, device, cfg).unwrap();
    let feeder = feed.map(|addr| {
        std::thread::spawn(move || {
            let s = UdpSocket::bind("127.0.0.1:0").unwrap();
            for i in 1..=900u64 {
                let p = StatePacket {
                    seq: i,
                    timestamp_us: i * 1000,
                    position_m: [0.0, 0.0, -0.001 * (i % 10) as f64],
                    ..StatePacket::default()
                };
                let _ = s.send_to(&p.encode(), addr);
                if i % 50 == 0 {
                    let _ = s.send_to(b"junk", addr); // malformed, counted
                }
                std::thread::sleep(Duration::from_millis(1));
            }
        })
    });
    let (report, _) = run.join().unwrap();
    if let Some(f) = feeder {
        f.join().unwrap();
    }
    std::fs::remove_dir_all(&dir).unwrap();
    (
        BYTES.load(Ordering::Relaxed),
        COUNT.load(Ordering::Relaxed),
        report.ticks,
    )
}

#[test]
fn steady_state_ticks_allocate_nothing() {
    // The counter itself works: an allocation on a counted thread is seen.
    // (One test function, so nothing else runs between reset and read.)
    BYTES.store(0, Ordering::Relaxed);
    std::thread::spawn(|| {
        ON.with(|c| c.set(true));
        let v: Vec<u8> = Vec::with_capacity(100);
        std::hint::black_box(&v);
        ON.with(|c| c.set(false));
    })
    .join()
    .unwrap();
    assert_eq!(BYTES.load(Ordering::Relaxed), 100);

    let traj = Trajectory::parse("0,0,0,0.01\n0.4,0,0,-0.01\n0.8,0,0,0.01\n").unwrap();
    let dev = ScriptedDevice::new(traj, DeviceSpec::falcon(), "press");
    let sim = FieldWall(SpringWall::new(0.0, 500.0), vec![0.0; 3000]);
    let (bytes, count, ticks) = run_counted(Box::new(sim), Box::new(dev), "scripted", None);
    assert_eq!(ticks, 800);
    assert_eq!((bytes, count), (0, 0), "scripted run allocated");

    let udp = UdpDevice::bind(UdpConfig {
        bind: "127.0.0.1:0".parse().unwrap(),
        ..UdpConfig::default()
    })
    .unwrap();
    let addr = udp.local_addr().unwrap();
    let (bytes, count, _) = run_counted(
        Box::new(SpringWall::new(0.0, 500.0)),
        Box::new(udp),
        "udp",
        Some(addr),
    );
    assert_eq!((bytes, count), (0, 0), "udp run allocated");

    let (virt, h) = VirtualDevice::new(DeviceSpec::falcon(), [0.0, 0.0, 0.01]);
    let mover = std::thread::spawn(move || {
        for i in 0..700 {
            h.set([0.0, 0.0, 0.01 - 1e-5 * i as f64], [0.0; 3], 0);
            std::thread::sleep(Duration::from_millis(1));
        }
    });
    let (bytes, count, _) = run_counted(
        Box::new(SpringWall::new(0.0, 500.0)),
        Box::new(virt),
        "virtual",
        None,
    );
    mover.join().unwrap();
    assert_eq!((bytes, count), (0, 0), "virtual run allocated");

    // The Falcon driver over its emulated wire protocol: packets out and
    // back, the stream parser, the forward kinematics and the force's
    // motor commands, every tick, while the emulated hand presses the grip
    // into a wall.
    use hapticell_rt::device::falcon::kinematics::WORKSPACE_CENTRE_M;
    use hapticell_rt::device::falcon::{
        EmulatorConfig, FalconConfig, FalconDevice, FalconEmulator,
    };
    let (emu, _handle) = FalconEmulator::new(EmulatorConfig {
        hand: Some(Box::new(|t: f64| {
            let c = WORKSPACE_CENTRE_M;
            [c[0], c[1] - 0.01 * t.min(0.8), c[2]]
        })),
        ..EmulatorConfig::default()
    });
    let falcon = FalconDevice::open(emu, FalconConfig::default()).unwrap();
    let (bytes, count, ticks) = run_counted(
        Box::new(SpringWall::new(0.0, 500.0)),
        Box::new(falcon),
        "falcon",
        None,
    );
    assert_eq!(ticks, 800);
    assert_eq!((bytes, count), (0, 0), "falcon run allocated");

    // The two loops: the haptic tick renders the physics thread's contact
    // models (and copies its displacement field) without allocating while
    // the physics steps a pressed block beside it.
    let (sim, top) = two_loop_block();
    let path = format!(
        "0,{x},{y},{z0}\n0.4,{x},{y},{z1}\n0.8,{x},{y},{z0}\n",
        x = top[0],
        y = top[1],
        z0 = top[2] + 0.002,
        z1 = top[2] - 0.004
    );
    let dev = ScriptedDevice::new(
        Trajectory::parse(&path).unwrap(),
        DeviceSpec::falcon(),
        "press",
    );
    let (bytes, count, ticks) = run_counted(Box::new(sim), Box::new(dev), "two-loop", None);
    assert_eq!(ticks, 800);
    assert_eq!((bytes, count), (0, 0), "two-loop run allocated");

    // Negative control: a simulation that allocates once in steady state
    // is caught.
    struct Leaky(SpringWall, u64);
    impl Simulation for Leaky {
        fn tick(&mut self, input: &hapticell_rt::device::DeviceInput, dt_s: f64) -> SimOutput {
            self.1 += 1;
            if self.1 == 500 {
                std::hint::black_box(Vec::<u8>::with_capacity(64));
            }
            self.0.tick(input, dt_s)
        }
        fn reset(&mut self) {}
        fn nodes(&self) -> usize {
            0
        }
    }
    let traj = Trajectory::parse("0,0,0,0.01\n").unwrap();
    let dev = ScriptedDevice::new(traj, DeviceSpec::falcon(), "still");
    let (bytes, count, _) = run_counted(
        Box::new(Leaky(SpringWall::new(0.0, 1.0), 0)),
        Box::new(dev),
        "leaky",
        None,
    );
    assert_eq!(
        (bytes, count),
        (64, 1),
        "the allocation in tick 500 is seen"
    );
}

/// The two loops over the pressed block of `common`.
fn two_loop_block() -> (hapticell_rt::two_loop::TwoLoopSim, [f64; 3]) {
    let (scene, top) = common::pressed_block();
    let sim = hapticell_rt::two_loop::TwoLoopSim::start(
        scene,
        "block",
        hapticell_rt::two_loop::TwoLoopConfig::default(),
        1e-3,
    )
    .unwrap();
    (sim, top)
}
