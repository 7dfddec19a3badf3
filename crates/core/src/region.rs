//! Regions that select nodes: boxes and spheres, both inclusive.

/// A box or a sphere in space (m). Both include their boundary.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Region {
    /// An axis-aligned box from `min` to `max`.
    Box {
        /// Lower corner (m).
        min: [f64; 3],
        /// Upper corner (m).
        max: [f64; 3],
    },
    /// A ball.
    Sphere {
        /// Centre (m).
        center: [f64; 3],
        /// Radius (m).
        radius: f64,
    },
}

/// Relative tolerance on region boundaries, so that a node exactly on a face
/// written in decimal (0.1 * 3 vs 0.3) is included.
const EPS: f64 = 1e-9;

impl Region {
    /// Whether `p` lies inside (boundary included, with a tolerance of 1e-9
    /// of the region's size).
    pub fn contains(&self, p: [f64; 3]) -> bool {
        match *self {
            Region::Box { min, max } => {
                let scale = (0..3)
                    .map(|a| (max[a] - min[a]).abs())
                    .fold(1e-12, f64::max);
                (0..3).all(|a| p[a] >= min[a] - EPS * scale && p[a] <= max[a] + EPS * scale)
            }
            Region::Sphere { center, radius } => {
                let d2: f64 = (0..3).map(|a| (p[a] - center[a]).powi(2)).sum();
                d2.sqrt() <= radius * (1.0 + EPS) + 1e-15
            }
        }
    }

    /// Whether the region's numbers are finite and its extent non-negative.
    pub fn is_valid(&self) -> bool {
        match *self {
            Region::Box { min, max } => {
                min.iter().chain(max.iter()).all(|x| x.is_finite())
                    && (0..3).all(|a| min[a] <= max[a])
            }
            Region::Sphere { center, radius } => {
                center.iter().all(|x| x.is_finite()) && radius.is_finite() && radius >= 0.0
            }
        }
    }
}
