//! The models the cases measure: the built-in phantom liver on a table,
//! sized by node count, and the step load of the residual measurements.

use anyhow::{Context, Result, bail};
use hapticell_core::{Cnn, Components, NodeId, Real, Region};

/// The phantom liver network at `h` (m), lowest layer of cells fixed (on a
/// table, as in `hapticell demo`).
pub fn phantom_network<T: Real>(h: f64) -> Result<Cnn<T>> {
    Ok(hapticell_mesh::phantom::on_table::<T>(h)
        .map_err(|e| anyhow::anyhow!("liver phantom at spacing {h} m: {e}"))?
        .cnn)
}

/// The highest cell within a spacing of the model's x-y centre, and the
/// centre `(x, y)` (m).
pub fn top_centre<T: Real>(cnn: &Cnn<T>) -> Option<(NodeId, f64, f64)> {
    let h = cnn.grid().spacing_m();
    let (mut lo, mut hi) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
    for n in cnn.cells() {
        let p = cnn.position(n);
        for a in 0..2 {
            lo[a] = lo[a].min(p[a]);
            hi[a] = hi[a].max(p[a]);
        }
    }
    let (cx, cy) = (0.5 * (lo[0] + hi[0]), 0.5 * (lo[1] + hi[1]));
    cnn.cells()
        .filter(|&n| {
            let p = cnn.position(n);
            (p[0] - cx).abs() <= h && (p[1] - cy).abs() <= h
        })
        .max_by(|&a, &b| cnn.position(a)[2].total_cmp(&cnn.position(b)[2]))
        .map(|n| (n, cx, cy))
}

/// A step load: 0.5 N downward spread over the cells within 1 cm (at least
/// two spacings) of the top centre. Returns the loaded cells.
pub fn apply_step_load<T: Real>(cnn: &mut Cnn<T>) -> Result<usize> {
    let (top, _, _) = top_centre(cnn).context("the model has no top cell")?;
    let r = (2.0 * cnn.grid().spacing_m()).max(0.01);
    let nodes: Vec<NodeId> = cnn
        .cells_in(&Region::Sphere {
            center: cnn.position(top),
            radius: r,
        })
        .into_iter()
        .filter(|&n| cnn.fixed(n) == Components::NONE)
        .collect();
    if nodes.is_empty() {
        bail!("no free cell under the step load");
    }
    let f = -0.5 / nodes.len() as f64;
    for &n in &nodes {
        cnn.set_force(n, [0.0, 0.0, f]);
    }
    Ok(nodes.len())
}

/// The phantom spacing (m) for at least about `nodes` nodes: the node
/// count `N(h) = a / h^3 + b / h^2` (volume and surface terms) fitted at
/// two calibration spacings, solved by bisection, 1% to spare.
pub fn phantom_spacing_for(nodes: usize) -> Result<f64> {
    let count = |h: f64| -> Result<f64> {
        let m = hapticell_mesh::phantom::try_liver(h)
            .map_err(|e| anyhow::anyhow!("liver phantom at spacing {h} m: {e}"))?;
        Ok(m.cell_count() as f64)
    };
    let (h1, h2) = (0.008, 0.004);
    let (n1, n2) = (count(h1)?, count(h2)?);
    // n = a x^3 + b x^2 with x = 1/h: two linear equations in (a, b).
    let (x1, x2) = (1.0 / h1, 1.0 / h2);
    let det = x1.powi(3) * x2.powi(2) - x2.powi(3) * x1.powi(2);
    let a = (n1 * x2.powi(2) - n2 * x1.powi(2)) / det;
    let b = (x1.powi(3) * n2 - x2.powi(3) * n1) / det;
    let want = 1.01 * nodes as f64;
    let n_of = |h: f64| a / h.powi(3) + b / h.powi(2);
    let (mut lo, mut hi) = (1e-4_f64, 0.05_f64);
    for _ in 0..100 {
        let mid = (lo * hi).sqrt();
        if n_of(mid) > want {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    Ok(lo)
}
