//! Numerical faults injected into the real haptic scene while the loop
//! runs (a CNN box pressed by a scripted tool): NaN in a cell's
//! displacement, NaN in a load, a NaN contact force, and an exploding
//! (finite but runaway) displacement. Each gives exactly zero force on the
//! tick it happens, a `non_finite` event at that tick in the run's report,
//! a model back at rest on the next tick, and the loop keeps running: the
//! force ramps back in and every tick is run.

use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};

use hapticell_core::haptics::{HapticScene, InjectedFault, SceneConfig};
use hapticell_core::{Material, NodeId};
use hapticell_rt::clock::{PinPolicy, RtPolicy};
use hapticell_rt::device::{DeviceInput, ScriptedDevice, Trajectory};
use hapticell_rt::runtime::{self, RunConfig};
use hapticell_rt::safety::SafetyConfig;
use hapticell_rt::scene::SceneSim;
use hapticell_rt::sim::{SimOutput, Simulation};

/// An 8 x 8 x 4 cm box of liver (1 cm cubes), bottom fixed.
fn scene() -> SceneSim<f64> {
    let cnn = hapticell_testkit::block_on_table::<f64>(0.01, [8, 8, 4], Material::liver());
    SceneSim::new(
        HapticScene::new(cnn, SceneConfig::new(0.01)).unwrap(),
        "box",
    )
}

#[derive(Clone, Copy, Debug)]
enum Inject {
    Core(InjectedFault),
    /// A finite displacement of 1 km on one cell: a state that explodes.
    Runaway(NodeId),
}

/// The scene with faults planted at given ticks; it notes whether the
/// model was at rest (and finite) on the tick after each fault.
struct Faulty {
    sim: SceneSim<f64>,
    plan: Vec<(u64, Inject)>,
    tick: u64,
    at_rest_after: Arc<AtomicU64>,
    fault_ticks: Vec<u64>,
}

impl Simulation for Faulty {
    fn tick(&mut self, input: &DeviceInput, dt_s: f64) -> SimOutput {
        let t = self.tick;
        self.tick += 1;
        if self.fault_ticks.contains(&(t.wrapping_sub(1))) {
            let cnn = self.sim.scene().cnn();
            if cnn.is_finite() && cnn.max_displacement_m() == 0.0 {
                self.at_rest_after.fetch_add(1, Ordering::Relaxed);
            }
        }
        if let Some(&(_, f)) = self.plan.iter().find(|(k, _)| *k == t) {
            match f {
                Inject::Core(f) => self.sim.scene_mut().inject_fault(f),
                Inject::Runaway(n) => self
                    .sim
                    .scene_mut()
                    .cnn_mut()
                    .set_displacement(n, [0.0, 0.0, 1e3]),
            }
        }
        self.sim.tick(input, dt_s)
    }
    fn reset(&mut self) {
        self.sim.reset();
    }
    fn nodes(&self) -> usize {
        self.sim.nodes()
    }
}

#[test]
fn injected_faults_zero_the_force_on_that_tick_report_and_reset() {
    let dir = std::env::temp_dir().join(format!("hc-numfault-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let sim = scene();
    let cnn = sim.scene().cnn();
    let top = cnn.node(4, 4, 4).unwrap();
    let inner = cnn.node(2, 3, 2).unwrap();
    // The tool presses 6 mm into the top from 0.3 s to 2.2 s; faults at
    // 0.6, 1.0, 1.4 and 1.8 s, each after the force has ramped in again.
    let plan = vec![
        (600, Inject::Core(InjectedFault::NanDisplacement(top))),
        (1000, Inject::Core(InjectedFault::NanLoad(inner))),
        (1400, Inject::Core(InjectedFault::NanForce)),
        (1800, Inject::Runaway(inner)),
    ];
    let fault_ticks: Vec<u64> = plan.iter().map(|p| p.0).collect();
    let at_rest = Arc::new(AtomicU64::new(0));
    let faulty = Faulty {
        sim,
        plan,
        tick: 0,
        at_rest_after: at_rest.clone(),
        fault_ticks: fault_ticks.clone(),
    };
    let t = Trajectory::parse(
        "0,0.04,0.04,0.06\n0.3,0.04,0.04,0.049\n2.2,0.04,0.04,0.049\n2.4,0.04,0.04,0.06\n",
    )
    .unwrap();
    let dev = ScriptedDevice::new(t, SceneConfig::new(0.01).device, "press");
    let csv = dir.join("force.csv");
    let cfg = RunConfig {
        duration_s: Some(2.4),
        force_csv: Some(csv.clone()),
        // Timing is not under test here (the machine may be loaded): no
        // overrun trip.
        safety: SafetyConfig {
            overrun_limit: u32::MAX,
            ..SafetyConfig::default()
        },
        rt: RtPolicy {
            lock_memory: false,
            pin: PinPolicy::Off,
            ..RtPolicy::default()
        },
        ..RunConfig::default()
    };
    let run = runtime::start(Box::new(faulty), Box::new(dev), cfg).unwrap();
    let (report, _) = run.join().unwrap();

    eprintln!("overruns: {:?}", report.overrun_causes);
    // The loop kept running: every tick was run.
    assert_eq!(report.ticks, 2400);
    // Each fault reported once, at the tick it happened.
    assert_eq!(
        report.watchdog.counts["non_finite"], 4,
        "{:?}",
        report.watchdog
    );
    let ticks: Vec<u64> = report
        .watchdog
        .events
        .iter()
        .filter(|e| e.kind == hapticell_rt::safety::EventKind::NonFinite)
        .map(|e| e.tick)
        .collect();
    assert_eq!(ticks, fault_ticks);
    // The model was at rest on the tick after each fault.
    assert_eq!(at_rest.load(Ordering::Relaxed), 4);
    assert!(!report.watchdog.tripped_at_end);

    // The force history: zero on each fault tick, felt just before it,
    // and ramping back in (continuously, from zero) after it.
    let text = std::fs::read_to_string(&csv).unwrap();
    let fz: Vec<f64> = text
        .lines()
        .skip(1)
        .map(|l| {
            let c: Vec<&str> = l.split(',').collect();
            let f: Vec<f64> = c[4..7].iter().map(|x| x.parse().unwrap()).collect();
            (f[0] * f[0] + f[1] * f[1] + f[2] * f[2]).sqrt()
        })
        .collect();
    assert_eq!(fz.len(), 2400);
    assert!(fz.iter().all(|f| f.is_finite() && *f <= 8.9 + 1e-9));
    for &k in &fault_ticks {
        let k = k as usize;
        assert!(
            fz[k - 1] > 0.02,
            "no force before the fault at {k}: {}",
            fz[k - 1]
        );
        assert_eq!(fz[k], 0.0, "force at the fault tick {k}");
        assert!(fz[k + 1] < 0.1 * fz[k - 1], "jump after the fault at {k}");
        assert!(fz[k + 300] > 0.5 * fz[k - 1], "no recovery after {k}");
    }
    std::fs::remove_dir_all(&dir).unwrap();
}
