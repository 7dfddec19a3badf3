//! The Falcon's delta kinematics: encoder counts to arm angles to the grip's
//! position, and the grip's force to motor commands.
//!
//! The geometry is the Novint Falcon's as R. E. Stamper's parallel
//! manipulator analysis describes it, with libnifalcon's measurements (its
//! `FalconGeometry.h`: link lengths `a..f`, leg base `r, s`, the legs at
//! `phi_i` around the axis). Frame: libnifalcon's, in metres: `x` to the
//! user's right, `y` up, `z` along the grip's axis toward the user, the
//! workspace around [`WORKSPACE_CENTRE_M`].
//!
//! * The **inverse** map (position to the three thigh angles `theta1`) is
//!   closed form ([`inverse`]).
//! * The **forward** map has no closed form; [`forward`] solves
//!   `inverse(x) = theta1` by Newton's method with the exact joint Jacobian
//!   and a backtracking step, to [`ANGLE_TOLERANCE_RAD`], so a position is
//!   the converged solution and never one loose step.
//! * Forces: with `J = d theta1 / d x` ([`joint_jacobian`]) the virtual-work
//!   principle gives the joint torques of a grip force `F` as
//!   `tau = J^-T F` (the Jacobian of the forward map is `J^-1`, and a
//!   torque is its transpose times the force). libnifalcon's `getForces`
//!   transposes its matrix in place (`setTranspose` of its own data),
//!   which leaves a symmetric matrix instead of the transpose; this module
//!   solves `J^T tau = F` instead. The motor command is libnifalcon's
//!   scale, `-10000 tau`, scaled down as a whole when one axis would leave
//!   the `i16` range, so the force keeps its direction.
//!
//! ```
//! use hapticell_rt::device::falcon::{motor_commands, position_m};
//! let p = position_m([0, 0, 0]).unwrap();
//! // Encoders at zero put every thigh at 35 degrees: the grip on the axis.
//! assert!(p[0].abs() < 1e-9 && p[1].abs() < 1e-9 && p[2] > 0.05);
//! // No force, no command; a push gives commands of the opposite sign.
//! assert_eq!(motor_commands(p, [0.0; 3]), Some([0, 0, 0]));
//! assert!(motor_commands(p, [0.0, 0.0, 1.0]).is_some());
//! ```

use std::f64::consts::PI;

/// Thigh link: leg base to knee (m).
pub const A_M: f64 = 0.060;
/// Shin parallelogram side (m).
pub const B_M: f64 = 0.1025;
/// Shin joint to the grip centre, `u` component (m).
pub const C_M: f64 = 0.014;
/// Shin to grip joint (m).
pub const D_M: f64 = 0.01125;
/// Knee to shin joint (m).
pub const E_M: f64 = D_M;
/// Shin joint to the grip centre, `v` component (m).
pub const F_M: f64 = -0.025;
/// Frame origin to a leg base, `u` component (m).
pub const R_M: f64 = 0.037233758;
/// Frame origin to a leg base, `v` component (m).
pub const S_M: f64 = -0.027330909;
/// Each leg's tilt from the desk plane (rad): 15 degrees.
const OFFSET_ANGLE_RAD: f64 = PI / 12.0;
/// The three legs' angles around the axis (rad), from the top clockwise
/// seen from the front.
pub const PHI_RAD: [f64; 3] = [
    PI / 2.0 + OFFSET_ANGLE_RAD,
    -PI / 6.0 + OFFSET_ANGLE_RAD,
    -5.0 * PI / 6.0 + OFFSET_ANGLE_RAD,
];

/// Slots on an encoder wheel (quadrature: four counts per slot).
const WHEEL_SLOTS: f64 = 320.0;
/// Motor shaft diameter (m).
const SHAFT_DIAMETER_M: f64 = 0.01425;
/// The arm's capstan diameter (m).
const ARM_DIAMETER_M: f64 = 0.110;
/// The thigh angle at encoder count zero (degrees).
const THETA_AT_ZERO_DEG: f64 = 35.0;
/// Thigh angle per encoder count (degrees): the shaft's arc per count over
/// the arm's arc per degree.
pub const DEG_PER_COUNT: f64 =
    (SHAFT_DIAMETER_M * PI / (WHEEL_SLOTS * 4.0)) / (PI * ARM_DIAMETER_M / 360.0);

/// libnifalcon's torque-to-command scale: `command = -COMMAND_PER_TORQUE * tau`.
pub const COMMAND_PER_TORQUE: f64 = 10000.0;
/// Largest motor command magnitude (the `i16` range, symmetric).
pub const MAX_COMMAND: f64 = i16::MAX as f64;

/// Where [`forward`] starts without a better guess, and the centre of the
/// usable workspace the driver maps to the scene's tool start (m).
pub const WORKSPACE_CENTRE_M: [f64; 3] = [0.0, 0.0, 0.11];

/// The forward solve stops when every thigh angle is this close (rad).
pub const ANGLE_TOLERANCE_RAD: f64 = 1e-10;
const MAX_NEWTON_STEPS: usize = 40;

/// The joint angles of the three legs (rad): thigh `theta1`, knee
/// `theta2`, shin `theta3`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LegAngles {
    /// Thigh angles, the motors' axes (rad).
    pub theta1: [f64; 3],
    /// Knee angles (rad).
    pub theta2: [f64; 3],
    /// Shin angles (rad).
    pub theta3: [f64; 3],
}

/// An encoder count to its thigh angle (rad).
pub fn encoder_to_theta_rad(count: i16) -> f64 {
    (f64::from(count) * DEG_PER_COUNT + THETA_AT_ZERO_DEG).to_radians()
}

/// A thigh angle (rad) to the nearest encoder count, `None` outside `i16`.
pub fn theta_to_encoder(theta_rad: f64) -> Option<i16> {
    let c = ((theta_rad.to_degrees() - THETA_AT_ZERO_DEG) / DEG_PER_COUNT).round();
    (c.is_finite() && c.abs() <= MAX_COMMAND).then_some(c as i16)
}

/// The legs' angles that put the grip at `p` (m), closed form; `None` out
/// of reach.
pub fn inverse(p: [f64; 3]) -> Option<LegAngles> {
    let (a, b, c, d, e) = (A_M, B_M, C_M, D_M, E_M);
    let mut out = LegAngles {
        theta1: [0.0; 3],
        theta2: [0.0; 3],
        theta3: [0.0; 3],
    };
    for (i, &phi) in PHI_RAD.iter().enumerate() {
        let (sp, cp) = phi.sin_cos();
        // The grip in the leg's own (u, v, w) frame.
        let u = cp * p[0] + sp * p[1] - R_M;
        let v = -sp * p[0] + cp * p[1] - S_M;
        let w = p[2];
        let t3 = ((v + F_M) / b).acos();
        let s3 = t3.sin();
        let common = w * w + u * u + 2.0 * c * u + a * a + c * c
            - d * d
            - e * e
            - b * b * s3 * s3
            - 2.0 * b * e * s3
            - 2.0 * b * d * s3
            - 2.0 * d * e;
        let l0 = common - 2.0 * a * u - 2.0 * a * c;
        let l1 = -4.0 * a * w;
        let l2 = common + 2.0 * a * u + 2.0 * a * c;
        // tan(theta1 / 2) solves l2 t^2 + l1 t + l0 = 0; the Falcon's
        // branch is the smaller root.
        let t = (-l1 - (l1 * l1 - 4.0 * l0 * l2).sqrt()) / (2.0 * l2);
        let t1 = 2.0 * t.atan();
        let t2 = ((-u + a * t1.cos() - c) / (-d - e - b * s3)).acos();
        if !(t1.is_finite() && t2.is_finite() && t3.is_finite()) {
            return None;
        }
        out.theta1[i] = t1;
        out.theta2[i] = t2;
        out.theta3[i] = t3;
    }
    Some(out)
}

/// `J = d theta1 / d x` at the pose `q` (rows: legs; columns: x, y, z), from
/// the legs' closure equations (Stamper's two-step Jacobian
/// `J = J_I^-1 J_F`, `J_I` diagonal).
pub fn joint_jacobian(q: &LegAngles) -> [[f64; 3]; 3] {
    let mut j = [[0.0; 3]; 3];
    for (i, row) in j.iter_mut().enumerate() {
        let (sp, cp) = PHI_RAD[i].sin_cos();
        let (s2, c2) = q.theta2[i].sin_cos();
        let (s3, c3) = q.theta3[i].sin_cos();
        let den = A_M * (q.theta2[i] - q.theta1[i]).sin() * s3;
        *row = [
            (c2 * s3 * cp - c3 * sp) / den,
            (c3 * cp + c2 * s3 * sp) / den,
            (s2 * s3) / den,
        ];
    }
    j
}

/// The grip position (m) whose thigh angles are `theta1` (rad), by Newton's
/// method from `guess`, converged to [`ANGLE_TOLERANCE_RAD`]; `None` when
/// no pose of the arms gives them. Far from the guess (where a straight
/// Newton path would leave the arms' reach) it walks the angles there
/// from the guess's own in steps, each solved from the last.
pub fn forward(theta1: [f64; 3], guess: [f64; 3]) -> Option<[f64; 3]> {
    if let Some(x) = newton(theta1, guess) {
        return Some(x);
    }
    let start = inverse(guess).or_else(|| inverse(WORKSPACE_CENTRE_M))?;
    let mut x = if inverse(guess).is_some() {
        guess
    } else {
        WORKSPACE_CENTRE_M
    };
    // Steps that halve where a solve fails and grow where it succeeds.
    let (mut s, mut h) = (0.0f64, 0.125f64);
    while s < 1.0 {
        let to = (s + h).min(1.0);
        let t = [0, 1, 2].map(|i| start.theta1[i] + to * (theta1[i] - start.theta1[i]));
        match newton(t, x) {
            Some(next) => {
                (x, s) = (next, to);
                h = (2.0 * h).min(0.25);
            }
            None if h > 1.0 / 4096.0 => h *= 0.5,
            None => return None,
        }
    }
    Some(x)
}

/// Newton's method with a backtracking step on `inverse(x) = theta1`.
fn newton(theta1: [f64; 3], guess: [f64; 3]) -> Option<[f64; 3]> {
    let residual = |x: [f64; 3]| -> Option<([f64; 3], LegAngles)> {
        let q = inverse(x)?;
        Some(([0, 1, 2].map(|i| theta1[i] - q.theta1[i]), q))
    };
    let norm = |r: [f64; 3]| r.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    let mut x = guess;
    let (mut r, mut q) = residual(x)?;
    for _ in 0..MAX_NEWTON_STEPS {
        if norm(r) <= ANGLE_TOLERANCE_RAD {
            return Some(x);
        }
        let step = solve3(&joint_jacobian(&q), r)?;
        // Backtrack until the residual falls (and the grip stays in reach).
        let mut lambda = 1.0;
        loop {
            let trial = [0, 1, 2].map(|i| x[i] + lambda * step[i]);
            if let Some((rt, qt)) = residual(trial)
                && norm(rt) < norm(r)
            {
                (x, r, q) = (trial, rt, qt);
                break;
            }
            lambda *= 0.5;
            if lambda < 1e-6 {
                return None;
            }
        }
    }
    (norm(r) <= ANGLE_TOLERANCE_RAD).then_some(x)
}

/// The grip position (m, libnifalcon's frame) for three encoder counts;
/// `None` if no pose of the arms gives them.
pub fn position_m(encoders: [i16; 3]) -> Option<[f64; 3]> {
    forward(encoders.map(encoder_to_theta_rad), WORKSPACE_CENTRE_M)
}

/// Joint torques (N m) that render the grip force `force_n` (N) at
/// `position_m` (m): `tau = J^-T F`.
pub fn joint_torques(position_m: [f64; 3], force_n: [f64; 3]) -> Option<[f64; 3]> {
    let q = inverse(position_m)?;
    let j = joint_jacobian(&q);
    let jt = [0, 1, 2].map(|r| [0, 1, 2].map(|c| j[c][r]));
    solve3(&jt, force_n)
}

/// The grip force (N) that joint torques `tau` (N m) render at `position_m`:
/// `F = J^T tau`, the inverse of [`joint_torques`] (the emulator's arm).
pub fn grip_force(position_m: [f64; 3], tau: [f64; 3]) -> Option<[f64; 3]> {
    let q = inverse(position_m)?;
    let j = joint_jacobian(&q);
    Some([0, 1, 2].map(|c| (0..3).map(|r| j[r][c] * tau[r]).sum()))
}

/// Motor commands for the grip force `force_n` (N) at `position_m` (m):
/// `-10000 tau`, rounded, and scaled down together when one would leave
/// the `i16` range; `None` out of reach or for a non-finite force.
pub fn motor_commands(position_m: [f64; 3], force_n: [f64; 3]) -> Option<[i16; 3]> {
    if !force_n.iter().all(|f| f.is_finite()) {
        return None;
    }
    let tau = joint_torques(position_m, force_n)?;
    let mut cmd = tau.map(|t| -COMMAND_PER_TORQUE * t);
    let largest = cmd.iter().fold(0.0f64, |m, c| m.max(c.abs()));
    if !largest.is_finite() {
        return None;
    }
    if largest > MAX_COMMAND {
        let s = MAX_COMMAND / largest;
        cmd = cmd.map(|c| c * s);
    }
    Some(cmd.map(|c| c.round().clamp(-MAX_COMMAND, MAX_COMMAND) as i16))
}

/// The torques (N m) that motor commands stand for: the inverse of the
/// command scale.
pub fn command_torques(cmd: [i16; 3]) -> [f64; 3] {
    cmd.map(|c| -f64::from(c) / COMMAND_PER_TORQUE)
}

/// `m x = b` for a 3 x 3 `m` by Cramer's rule; `None` when singular.
fn solve3(m: &[[f64; 3]; 3], b: [f64; 3]) -> Option<[f64; 3]> {
    let det = |m: &[[f64; 3]; 3]| {
        m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1])
            - m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0])
            + m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0])
    };
    let d = det(m);
    if !(d.is_finite() && d.abs() > 1e-300) {
        return None;
    }
    let x = [0, 1, 2].map(|k| {
        let mut mk = *m;
        for r in 0..3 {
            mk[r][k] = b[r];
        }
        det(&mk) / d
    });
    x.iter().all(|v| v.is_finite()).then_some(x)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Central differences of the closed-form inverse.
    fn numeric_jacobian(p: [f64; 3]) -> [[f64; 3]; 3] {
        let h = 1e-7;
        let mut j = [[0.0; 3]; 3];
        for c in 0..3 {
            let mut a = p;
            let mut b = p;
            a[c] += h;
            b[c] -= h;
            let (qa, qb) = (inverse(a).unwrap(), inverse(b).unwrap());
            for (row, (ta, tb)) in j.iter_mut().zip(qa.theta1.iter().zip(qb.theta1)) {
                row[c] = (ta - tb) / (2.0 * h);
            }
        }
        j
    }

    fn grid() -> impl Iterator<Item = [f64; 3]> {
        (-4..=4).flat_map(|i| {
            (-4..=4).flat_map(move |j| {
                (-4..=4).map(move |k| {
                    [
                        0.01 * f64::from(i),
                        0.01 * f64::from(j),
                        0.11 + 0.01 * f64::from(k),
                    ]
                })
            })
        })
    }

    #[test]
    fn the_analytic_jacobian_is_the_derivative_of_the_inverse() {
        let mut checked = 0;
        for p in grid() {
            let Some(q) = inverse(p) else { continue };
            let (ja, jn) = (joint_jacobian(&q), numeric_jacobian(p));
            for r in 0..3 {
                for c in 0..3 {
                    let scale = jn[r].iter().fold(1.0f64, |m, v| m.max(v.abs()));
                    assert!(
                        (ja[r][c] - jn[r][c]).abs() < 1e-5 * scale,
                        "at {p:?}: J[{r}][{c}] {} vs {}",
                        ja[r][c],
                        jn[r][c]
                    );
                }
            }
            checked += 1;
        }
        assert!(checked > 600, "only {checked} poses in reach");
    }

    #[test]
    fn forward_inverts_inverse_across_the_workspace() {
        for p in grid() {
            let Some(q) = inverse(p) else { continue };
            let x = forward(q.theta1, WORKSPACE_CENTRE_M).expect("converges");
            let err = (0..3).map(|i| (x[i] - p[i]).abs()).fold(0.0, f64::max);
            assert!(err < 1e-9, "{p:?} -> {x:?}");
        }
    }

    #[test]
    fn position_from_encoders_converges_over_the_reachable_range() {
        // Every pose of the Falcon's workspace (10 cm wide, z from 7.5 to
        // 17.5 cm): its encoder counts give it back within a tenth of a
        // millimetre (the counts' rounding), from the fixed start of
        // `position_m`.
        let (mut reached, mut worst) = (0usize, 0.0f64);
        for i in -10..=10 {
            for j in -10..=10 {
                for k in -7..=13 {
                    let p = [
                        0.005 * f64::from(i),
                        0.005 * f64::from(j),
                        0.11 + 0.005 * f64::from(k),
                    ];
                    let Some(q) = inverse(p) else { continue };
                    let Some(enc) = q
                        .theta1
                        .iter()
                        .map(|&t| theta_to_encoder(t))
                        .collect::<Option<Vec<_>>>()
                    else {
                        continue;
                    };
                    let Some(x) = position_m([enc[0], enc[1], enc[2]]) else {
                        panic!("{p:?} {enc:?} {:?}", forward(q.theta1, WORKSPACE_CENTRE_M))
                    };
                    let err = (0..3).map(|a| (x[a] - p[a]).abs()).fold(0.0, f64::max);
                    worst = worst.max(err);
                    reached += 1;
                }
            }
        }
        assert!(reached > 5000, "{reached} poses");
        assert!(worst < 1e-4, "worst {worst} m");
    }

    #[test]
    fn encoders_round_trip_within_a_count() {
        for c in [-3000i16, -1, 0, 1, 1234, 3000] {
            assert_eq!(theta_to_encoder(encoder_to_theta_rad(c)), Some(c));
        }
        assert!((DEG_PER_COUNT - 0.036434659).abs() < 1e-8);
    }

    #[test]
    fn torques_do_the_work_of_the_force() {
        // Virtual work: tau . dtheta = F . dx for any small motion.
        let p = [0.012, -0.02, 0.125];
        let f = [1.5, -2.0, 3.0];
        let tau = joint_torques(p, f).unwrap();
        let dx = [1e-6, 2e-6, -1.5e-6];
        let q0 = inverse(p).unwrap();
        let q1 = inverse([p[0] + dx[0], p[1] + dx[1], p[2] + dx[2]]).unwrap();
        let w_joint: f64 = (0..3).map(|i| tau[i] * (q1.theta1[i] - q0.theta1[i])).sum();
        let w_grip: f64 = (0..3).map(|i| f[i] * dx[i]).sum();
        assert!(
            (w_joint - w_grip).abs() < 1e-4 * w_grip.abs(),
            "{w_joint} vs {w_grip}"
        );
        let back = grip_force(p, tau).unwrap();
        for i in 0..3 {
            assert!((back[i] - f[i]).abs() < 1e-9);
        }
    }

    #[test]
    fn saturated_commands_keep_the_direction() {
        let p = WORKSPACE_CENTRE_M;
        let small = motor_commands(p, [0.0, 0.0, 0.5]).unwrap();
        let big = motor_commands(p, [0.0, 0.0, 500.0]).unwrap();
        let largest = big.iter().map(|c| c.unsigned_abs()).max().unwrap();
        assert_eq!(largest, i16::MAX as u16);
        for i in 0..3 {
            let ratio_small = f64::from(small[i]) / f64::from(small[0]);
            let ratio_big = f64::from(big[i]) / f64::from(big[0]);
            assert!(
                (ratio_small - ratio_big).abs() < 0.02,
                "{small:?} vs {big:?}"
            );
        }
        assert_eq!(motor_commands(p, [f64::NAN, 0.0, 0.0]), None);
        assert_eq!(position_m([i16::MAX; 3]), None);
    }
}
