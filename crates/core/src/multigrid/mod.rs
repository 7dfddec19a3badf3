//! Multigrid and Chebyshev acceleration of the CNN relaxation, and a
//! tick-budgeted quasi-static solver for the haptic loop.
//!
//! The plain network (damped block-Jacobi sweeps, [`crate::cnn`]) removes
//! the error of wavelength `lambda` in about `(lambda / h)^2` sweeps: on a
//! 50,000-node liver the smooth modes need tens of thousands of sweeps. Two
//! remedies, measured against each other in `docs/solver.md`:
//!
//! * **Multigrid** ([`Hierarchy`]): coarser CNN grids, each a 2:1
//!   vertex coarsening of the one above with the Galerkin operator
//!   `A_(l+1) = R A_l P` (trilinear `P`, `R = P^T`), which is again a
//!   27-point template network ([`hierarchy`]); a smoother on every level
//!   (the CNN sweep, or its Chebyshev acceleration, [`cycle`]); the
//!   coarsest level solved directly. One V-cycle reduces the error by a
//!   factor that does not grow with the grid size.
//! * **Chebyshev acceleration** of the sweep itself ([`chebyshev`]): a
//!   momentum term with coefficients from the spectral bounds of `D^-1 K`;
//!   about `sqrt(kappa)` sweeps instead of `kappa`.
//!
//! [`TickSolver`] spends a fixed amount of this work per tick of the 1 kHz
//! loop, warm-started from the last tick's displacement, and
//! [`residual_ticks`] counts the ticks until the static relative residual
//! falls below a tolerance after a step load.
//!
//! ```
//! use hapticell_core::{Cnn, CnnParams, Components, Grid, Material, Region};
//! use hapticell_core::multigrid::{TickMethod, TickOptions, TickSolver, residual_ticks};
//! let grid = Grid::new_box([0.0; 3], 0.01, [16, 16, 8], Material::liver()).unwrap();
//! let mut cnn = Cnn::<f32>::new(grid, CnnParams::default()).unwrap();
//! let bottom = Region::Box { min: [-1.0; 3], max: [1.0, 1.0, 0.0] };
//! for n in cnn.cells_in(&bottom) {
//!     cnn.fix(n, Components::ALL, [0.0; 3]);
//! }
//! let mut solver = TickSolver::new(&mut cnn, TickOptions::method(TickMethod::MgCg)).unwrap();
//! // A step load: a press on the top centre.
//! let top = cnn.nearest_cell([0.08, 0.08, 0.08]).unwrap();
//! cnn.set_force(top, [0.0, 0.0, -0.01]);
//! let count = residual_ticks(&mut cnn, &mut solver, 1e-3, 50);
//! assert!(count.ticks.unwrap() <= 15);
//! ```

pub mod chebyshev;
pub mod cycle;
mod dense;
pub(crate) mod elementwise;
mod error;
pub mod hierarchy;
pub(crate) mod step;
pub mod tick;
pub mod transfer;
pub(crate) mod view;

#[cfg(test)]
mod tests;

pub use error::MgError;
pub use hierarchy::Smoother;
pub use hierarchy::{Hierarchy, HierarchyOptions};
pub use step::{COVER_CM, COVER_CV};
pub use tick::{ResidualTicks, TickMethod, TickOptions, TickReport, TickSolver, residual_ticks};
