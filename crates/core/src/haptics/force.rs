//! The force pipeline between the model and the device.
//!
//! Every tick the tissue's force on the tool (the *raw* force, scene frame,
//! N) passes these stages, **in this order**:
//!
//! 1. **Workspace scaling.** Device positions map to the scene by
//!    `x_scene = offset + position_scale * x_device`, forces back by
//!    `F_device = force_scale * F_scene`. `force_scale = position_scale`
//!    keeps the work done on the device equal to the work done in the scene
//!    (passive); the default is 1 and 1 (the scene is the device's space).
//! 2. **Virtual coupling** (optional, off by default). The tool in the scene
//!    is a *proxy* joined to the device by a spring `k_c` with damping
//!    `b_c`: the proxy moves as `b_c x_p' = k_c (x_d - x_p) + F_t` (implicit
//!    in the spring, the tissue force `F_t` of the last tick explicit) and
//!    the device feels `k_c (x_p - x_d)`. At rest this is the tissue force;
//!    the stiffness the user feels is at most `k_c` (the tissue and the
//!    spring in series), so stiff tissue cannot drive the device past its
//!    stable stiffness. Out of contact the proxy sits on the device.
//! 3. **Saturation** at the device's maximum force: a force longer than
//!    `max_force_n` is shortened to it, direction kept.
//! 4. **Force-rate limit**: the output changes by at most
//!    `max_force_rate_n_per_s * dt` per tick (vector length).
//! 5. **Ramp-in**: when forces are switched on (a new scene, after
//!    [`ForcePipeline::reset`]) the allowed force length rises linearly from
//!    0 to the device maximum over `ramp_in_s`: a force longer than the cap
//!    is shortened to it. The cap never falls, so (the ball of the last
//!    output being inside the ball of the new cap) this stage never makes a
//!    per-tick change larger than stage 4 allows.
//! 6. **Zero without contact**: when no cell is held the output is exactly
//!    zero (and so is the limiter's memory, so the next contact starts from
//!    zero).
//!
//! A non-finite value at any stage (or a fault reported by the scene) makes
//! the output exactly zero on that tick ([`ForcePipeline::zero`]).
//!
//! **Guarantees**: `|F| <= max_force_n` always (stage 3, and stages 4-6
//! only shorten or move toward a point inside that ball); between two
//! ticks in contact `|F_n - F_(n-1)| <= max_force_rate_n_per_s * dt`; when
//! contact ends, the step to zero is the last in-contact force, which the
//! no-sticking release rule keeps small (measured in the continuity test).

use super::device::DeviceSpec;

/// Virtual coupling parameters.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CouplingConfig {
    /// Spring between device and proxy (N/m, scene frame).
    pub stiffness_n_per_m: f64,
    /// Damping of the proxy's motion (N s/m, scene frame).
    pub damping_n_s_per_m: f64,
}

impl CouplingConfig {
    /// Half the device's maximum stiffness and its maximum damping.
    pub fn for_device(device: &DeviceSpec) -> Self {
        Self {
            stiffness_n_per_m: 0.5 * device.max_stiffness_n_per_m,
            damping_n_s_per_m: device.max_damping_n_s_per_m,
        }
    }
}

/// How the pipeline is set up.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PipelineConfig {
    /// Scene metres per device metre (stage 1).
    pub position_scale: f64,
    /// Scene position of the device's origin (m, stage 1).
    pub scene_offset_m: [f64; 3],
    /// Device newtons per scene newton (stage 1).
    pub force_scale: f64,
    /// The virtual coupling, if any (stage 2).
    pub coupling: Option<CouplingConfig>,
    /// Largest change of the output per second (N/s, stage 4); `None`
    /// takes the device's maximum force per 50 ms (160 N/s on a Falcon:
    /// 0.16 N per 1 kHz tick).
    pub max_force_rate_n_per_s: Option<f64>,
    /// Duration of the ramp-in (s, stage 5); 0 switches it off.
    pub ramp_in_s: f64,
}

impl Default for PipelineConfig {
    fn default() -> Self {
        Self {
            position_scale: 1.0,
            scene_offset_m: [0.0; 3],
            force_scale: 1.0,
            coupling: None,
            max_force_rate_n_per_s: None,
            ramp_in_s: 0.1,
        }
    }
}

impl PipelineConfig {
    /// The force-rate limit for `device` (N/s).
    pub fn force_rate_n_per_s(&self, device: &DeviceSpec) -> f64 {
        self.max_force_rate_n_per_s
            .unwrap_or(device.max_force_n / 0.05)
    }

    /// The bound on the change of the output between two ticks in contact,
    /// `dt` apart (N).
    pub fn max_step_n(&self, device: &DeviceSpec, dt_s: f64) -> f64 {
        self.force_rate_n_per_s(device) * dt_s
    }

    /// Checks the numbers; returns the offending field's name.
    pub fn validate(&self) -> Result<(), &'static str> {
        let pos = |x: f64| x.is_finite() && x > 0.0;
        if !pos(self.position_scale) {
            return Err("position_scale");
        }
        if !self.scene_offset_m.iter().all(|x| x.is_finite()) {
            return Err("scene_offset_m");
        }
        if !pos(self.force_scale) {
            return Err("force_scale");
        }
        if let Some(c) = self.coupling {
            if !pos(c.stiffness_n_per_m) {
                return Err("coupling.stiffness_n_per_m");
            }
            if !pos(c.damping_n_s_per_m) {
                return Err("coupling.damping_n_s_per_m");
            }
        }
        if self.max_force_rate_n_per_s.is_some_and(|r| !pos(r)) {
            return Err("max_force_rate_n_per_s");
        }
        if !(self.ramp_in_s.is_finite() && self.ramp_in_s >= 0.0) {
            return Err("ramp_in_s");
        }
        Ok(())
    }
}

/// The pipeline's state: proxy, limiter memory, ramp clock.
#[derive(Debug, Clone)]
pub struct ForcePipeline {
    config: PipelineConfig,
    device: DeviceSpec,
    rate_n_per_s: f64,
    last_n: [f64; 3],
    on_s: f64,
    proxy_m: Option<[f64; 3]>,
}

/// The force after each stage of one tick (N), for inspection and logs.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Stages {
    /// After stages 1-2 (scaled; the coupling force if coupled).
    pub scaled_n: [f64; 3],
    /// After saturation.
    pub saturated_n: [f64; 3],
    /// After the rate limit.
    pub limited_n: [f64; 3],
    /// After the ramp-in.
    pub ramped_n: [f64; 3],
    /// The output (after zero-without-contact).
    pub output_n: [f64; 3],
}

impl ForcePipeline {
    /// A pipeline for `device`; forces start at zero and ramp in.
    pub fn new(config: PipelineConfig, device: DeviceSpec) -> Self {
        Self {
            rate_n_per_s: config.force_rate_n_per_s(&device),
            config,
            device,
            last_n: [0.0; 3],
            on_s: 0.0,
            proxy_m: None,
        }
    }

    /// The configuration.
    pub fn config(&self) -> &PipelineConfig {
        &self.config
    }

    /// The device.
    pub fn device(&self) -> &DeviceSpec {
        &self.device
    }

    /// The last output (N).
    pub fn last_output_n(&self) -> [f64; 3] {
        self.last_n
    }

    /// Stage 1, positions: the scene position of a device position (m).
    pub fn to_scene(&self, device_m: [f64; 3]) -> [f64; 3] {
        let c = &self.config;
        std::array::from_fn(|a| c.scene_offset_m[a] + c.position_scale * device_m[a])
    }

    /// Stage 2, positions: where the tool is in the scene this tick, given
    /// the device's scene position and the tissue force on the tool of the
    /// last tick (N, scene frame). Without coupling, the device position.
    pub fn tool_center(
        &mut self,
        device_scene_m: [f64; 3],
        last_tissue_force_n: [f64; 3],
        in_contact: bool,
        dt_s: f64,
    ) -> [f64; 3] {
        let Some(cp) = self.config.coupling else {
            return device_scene_m;
        };
        let next = match self.proxy_m {
            Some(x) if in_contact => {
                let (k, b) = (cp.stiffness_n_per_m, cp.damping_n_s_per_m);
                std::array::from_fn(|a| {
                    (b * x[a] + dt_s * (k * device_scene_m[a] + last_tissue_force_n[a]))
                        / (b + dt_s * k)
                })
            }
            _ => device_scene_m,
        };
        let next = if next.iter().all(|x| x.is_finite()) {
            next
        } else {
            device_scene_m
        };
        self.proxy_m = Some(next);
        next
    }

    /// Stages 1-6: the force to render (N, device frame) from the raw
    /// tissue force (N, scene frame), the tool and device scene positions
    /// (m) and whether any cell is held.
    pub fn render(
        &mut self,
        raw_n: [f64; 3],
        tool_scene_m: [f64; 3],
        device_scene_m: [f64; 3],
        contact: bool,
        dt_s: f64,
    ) -> Stages {
        let mut s = Stages::default();
        self.on_s += dt_s;
        // 1-2: scale (coupling force if coupled).
        let scene = match self.config.coupling {
            Some(cp) => std::array::from_fn(|a| {
                cp.stiffness_n_per_m * (tool_scene_m[a] - device_scene_m[a])
            }),
            None => raw_n,
        };
        s.scaled_n = scene.map(|x| x * self.config.force_scale);
        if !all_finite(s.scaled_n) || !all_finite(raw_n) {
            self.zero();
            return s;
        }
        // 3: saturation.
        s.saturated_n = clamp_len(s.scaled_n, self.device.max_force_n);
        // 4: rate limit.
        let d = sub(s.saturated_n, self.last_n);
        let step = self.rate_n_per_s * dt_s;
        s.limited_n = add(self.last_n, clamp_len(d, step));
        // 5: ramp-in cap.
        let cap = if self.config.ramp_in_s > 0.0 {
            self.device.max_force_n * (self.on_s / self.config.ramp_in_s).min(1.0)
        } else {
            self.device.max_force_n
        };
        s.ramped_n = clamp_len(s.limited_n, cap);
        // 6: zero without contact.
        s.output_n = if contact { s.ramped_n } else { [0.0; 3] };
        // Saturation again as the last word (round-off of the stages).
        s.output_n = clamp_len(s.output_n, self.device.max_force_n);
        if !all_finite(s.output_n) {
            self.zero();
            s.output_n = [0.0; 3];
            return s;
        }
        self.last_n = s.output_n;
        s
    }

    /// Zero force now: the limiter forgets, the proxy returns to the device.
    /// The ramp clock keeps running (see [`ForcePipeline::reset`]).
    pub fn zero(&mut self) {
        self.last_n = [0.0; 3];
        self.proxy_m = None;
    }

    /// Forces switched on anew: zero output and a fresh ramp-in.
    pub fn reset(&mut self) {
        self.zero();
        self.on_s = 0.0;
    }
}

/// `v` shortened to length `max` if longer (direction kept); the result's
/// length never exceeds `max`, round-off included.
#[inline]
pub fn clamp_len(v: [f64; 3], max: f64) -> [f64; 3] {
    let len = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
    if len <= max {
        return v;
    }
    if max.is_nan() || max <= 0.0 || !len.is_finite() {
        return [0.0; 3];
    }
    let mut k = max / len;
    let mut out = v.map(|x| x * k);
    // Round-off can leave the length a few ulps above `max`.
    while (out[0] * out[0] + out[1] * out[1] + out[2] * out[2]).sqrt() > max {
        k *= 1.0 - 1e-12;
        out = v.map(|x| x * k);
    }
    out
}

#[inline]
fn all_finite(v: [f64; 3]) -> bool {
    v.iter().all(|x| x.is_finite())
}

#[inline]
fn add(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] + b[0], a[1] + b[1], a[2] + b[2]]
}

#[inline]
fn sub(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

#[cfg(test)]
mod tests {
    use super::*;

    fn len(v: [f64; 3]) -> f64 {
        (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt()
    }

    #[test]
    fn stages_in_order() {
        let dev = DeviceSpec::falcon();
        let mut p = ForcePipeline::new(
            PipelineConfig {
                ramp_in_s: 0.0,
                ..Default::default()
            },
            dev,
        );
        let dt = 1e-3;
        // A huge force saturates, then is rate limited from zero.
        let s = p.render([0.0, 0.0, 100.0], [0.0; 3], [0.0; 3], true, dt);
        assert!((len(s.saturated_n) - 8.0).abs() < 1e-12);
        assert!((s.output_n[2] - 0.16).abs() < 1e-12);
        // No contact: exactly zero, and the limiter restarts from zero.
        let s = p.render([0.0, 0.0, 100.0], [0.0; 3], [0.0; 3], false, dt);
        assert_eq!(s.output_n, [0.0; 3]);
        let s = p.render([0.0, 0.0, 100.0], [0.0; 3], [0.0; 3], true, dt);
        assert!((s.output_n[2] - 0.16).abs() < 1e-12);
        // NaN: zero.
        let s = p.render([f64::NAN, 0.0, 1.0], [0.0; 3], [0.0; 3], true, dt);
        assert_eq!(s.output_n, [0.0; 3]);
    }

    #[test]
    fn ramp_caps_without_extra_jumps() {
        let dev = DeviceSpec::touch();
        let mut p = ForcePipeline::new(
            PipelineConfig {
                ramp_in_s: 0.1,
                max_force_rate_n_per_s: Some(1e6),
                ..Default::default()
            },
            dev,
        );
        let dt = 1e-3;
        let mut last = [0.0; 3];
        for i in 0..200 {
            let s = p.render([0.0, 10.0, 0.0], [0.0; 3], [0.0; 3], true, dt);
            let cap = 3.3 * ((i + 1) as f64 * dt / 0.1).min(1.0);
            assert!(len(s.output_n) <= cap + 1e-12);
            assert!(len(sub(s.output_n, last)) <= 3.3 * dt / 0.1 + 1e-9);
            last = s.output_n;
        }
        assert!((len(last) - 3.3).abs() < 1e-12);
    }

    #[test]
    fn clamp_never_exceeds() {
        for &v in &[[1e300, 1e300, 0.0], [3.0, 4.0, 0.0], [0.1, 0.2, 0.3]] {
            assert!(len(clamp_len(v, 4.9999999)) <= 4.9999999);
        }
        assert_eq!(clamp_len([f64::INFINITY, 0.0, 0.0], 1.0), [0.0; 3]);
    }

    #[test]
    fn coupling_settles_on_tissue_force() {
        // A wall of stiffness K at x = 0 (force -K x for x > 0) behind a
        // coupling of k: the device at x_d feels K k / (K + k) x_d at rest.
        let dev = DeviceSpec::falcon();
        let cp = CouplingConfig::for_device(&dev);
        let mut p = ForcePipeline::new(
            PipelineConfig {
                coupling: Some(cp),
                ramp_in_s: 0.0,
                max_force_rate_n_per_s: Some(1e9),
                ..Default::default()
            },
            dev,
        );
        let (kw, xd, dt) = (4000.0, 1e-3, 1e-3);
        let mut f_t = [0.0; 3];
        let mut out = [0.0; 3];
        for _ in 0..2000 {
            let x = p.tool_center([xd, 0.0, 0.0], f_t, true, dt);
            f_t = [-kw * x[0].max(0.0), 0.0, 0.0];
            out = p.render(f_t, x, [xd, 0.0, 0.0], true, dt).output_n;
        }
        let k = cp.stiffness_n_per_m;
        let want = -kw * k / (kw + k) * xd;
        assert!(
            (out[0] - want).abs() < 1e-6 * want.abs(),
            "{out:?} vs {want}"
        );
    }
}
