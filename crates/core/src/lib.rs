//! # hapticell-core
//!
//! Soft tissue as a **cellular neural network** on a regular cubic grid
//! (Sabouri-Manesh et al.): each grid node of an active cube is a cell whose
//! three-layer state is its displacement; cells are coupled to their 26
//! neighbours by 3x3x3 x (3x3) templates built from the Navier-Cauchy
//! (elastic) and Kelvin-Voigt (viscous) equations; relaxing the network
//! solves them.
//!
//! Pure computation: no files and no threads of its own (parallel work goes
//! through an [`exec::Executor`] the caller supplies); the only clock read is
//! the haptic tick's stage timer ([`haptics::timing`], switchable off).
//!
//! ```
//! use hapticell_core::{Cnn, CnnParams, Components, Grid, Material, Region, SolveOptions};
//! // The paper's cube, bottom fixed, pressed on top.
//! let grid = Grid::new_box([0.0; 3], 0.1, [10, 10, 5], Material::liver()).unwrap();
//! let mut cnn = Cnn::<f64>::new(grid, CnnParams::default()).unwrap();
//! let bottom = Region::Box { min: [-1.0; 3], max: [2.0, 2.0, 0.0] };
//! for n in cnn.cells_in(&bottom) {
//!     cnn.fix(n, Components::ALL, [0.0; 3]);
//! }
//! let top = cnn.nearest_cell([0.5, 0.5, 0.5]).unwrap();
//! cnn.set_force(top, [0.0, 0.0, -0.05]);
//! let report = cnn.solve_static(&SolveOptions::default());
//! assert!(report.converged);
//! assert!(cnn.displacement(top)[2] < 0.0);
//! // The supports carry the load.
//! let r = cnn.total_reaction(&cnn.cells_in(&bottom));
//! assert!((r[2] - 0.05).abs() < 1e-6);
//! ```

pub mod cnn;
pub mod exec;
pub mod field;
pub mod grid;
pub mod haptics;
pub mod kernel;
pub mod lattice;
pub mod material;
pub mod multigrid;
pub mod real;
pub mod region;
pub mod solver;
pub mod template;

pub use cnn::{Cnn, CnnError, CnnParams, Components, NodeId};
pub use field::Field3;
pub use grid::{Grid, GridError};
pub use material::{Material, MaterialError};
pub use real::Real;
pub use region::Region;
pub use solver::{Method, SolveOptions, SolveReport};
pub use template::{TemplateKind, TemplateSet};
