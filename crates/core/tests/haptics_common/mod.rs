//! Shared models for the haptics tests.
#![allow(dead_code)]

use hapticell_core::{Cnn, CnnParams, Components, Grid, Material, Real, Region};

/// A liver-like dome: the upper half of an ellipsoid with half-axes
/// `(a, b, c)` (m) on a flat fixed base at z = 0, cubes of `h` (m), centred
/// on x = y = 0. Returns the network and the top point (m).
pub fn dome<T: Real>(a: f64, b: f64, c: f64, h: f64, mat: Material) -> (Cnn<T>, [f64; 3]) {
    let cubes = [
        (2.0 * a / h).ceil() as usize,
        (2.0 * b / h).ceil() as usize,
        (c / h).ceil() as usize,
    ];
    let origin = [
        -(cubes[0] as f64) * h / 2.0,
        -(cubes[1] as f64) * h / 2.0,
        0.0,
    ];
    let n = cubes[0] * cubes[1] * cubes[2];
    let mut active = vec![false; n];
    for k in 0..cubes[2] {
        for j in 0..cubes[1] {
            for i in 0..cubes[0] {
                let p = [
                    origin[0] + (i as f64 + 0.5) * h,
                    origin[1] + (j as f64 + 0.5) * h,
                    origin[2] + (k as f64 + 0.5) * h,
                ];
                let r = (p[0] / a).powi(2) + (p[1] / b).powi(2) + (p[2] / c).powi(2);
                active[i + cubes[0] * (j + cubes[1] * k)] = r <= 1.0;
            }
        }
    }
    let grid = Grid::from_parts(origin, h, cubes, active, vec![0; n], vec![mat]).unwrap();
    let mut cnn = Cnn::<T>::new(grid, CnnParams::default()).unwrap();
    let base = Region::Box {
        min: [-1.0, -1.0, -1e-9],
        max: [1.0, 1.0, 1e-9],
    };
    for n in cnn.cells_in(&base) {
        cnn.fix(n, Components::ALL, [0.0; 3]);
    }
    // The highest cell on the axis.
    let top = cnn
        .cells()
        .filter(|&n| {
            let p = cnn.position(n);
            p[0].abs() < 0.5 * h && p[1].abs() < 0.5 * h
        })
        .map(|n| cnn.position(n)[2])
        .fold(0.0, f64::max);
    (cnn, [0.0, 0.0, top])
}

/// Piecewise-linear path through `(t, z)` keyframes, at time `t`.
pub fn path_z(keys: &[(f64, f64)], t: f64) -> f64 {
    if t <= keys[0].0 {
        return keys[0].1;
    }
    for w in keys.windows(2) {
        let ((t0, z0), (t1, z1)) = (w[0], w[1]);
        if t <= t1 {
            return z0 + (z1 - z0) * (t - t0) / (t1 - t0);
        }
    }
    keys[keys.len() - 1].1
}

/// Length of a vector.
pub fn len(v: [f64; 3]) -> f64 {
    (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt()
}
