//! What hapticell's tests share (a dev-dependency of the other crates).
//!
//! The organ meshes for tests and benchmarks live in `../shared/data/`
//! beside the checkout (see its PROVENANCE.md), not in the repository.
//! [`shared_data`] finds one; when it is absent a test that needs it is
//! skipped with a note, unless `HAPTICELL_REQUIRE_DATA=1` (CI sets it):
//! then the test fails, so a run without the data cannot pass by not
//! testing the mesher on real organs.
//!
//! [`block_on_table`] is the model most tests press: a box of tissue with
//! its bottom face held, as an organ resting on a table.

#![warn(missing_docs)]

use std::path::PathBuf;

use hapticell_core::{Cnn, CnnParams, Components, Grid, Material, Real, Region};

pub mod display;

/// The environment variable that turns a missing data file into a failure.
pub const REQUIRE_DATA: &str = "HAPTICELL_REQUIRE_DATA";

/// The folder of the shared data: `../shared/data` beside the checkout.
pub fn shared_data_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../../shared/data")
}

/// Whether `HAPTICELL_REQUIRE_DATA=1` is set.
pub fn data_required() -> bool {
    std::env::var(REQUIRE_DATA).is_ok_and(|v| v == "1")
}

/// The shared data file `name`, or `None` (with a note on standard error)
/// when it is absent and the data is not required.
///
/// # Panics
///
/// When the file is absent and `HAPTICELL_REQUIRE_DATA=1`.
pub fn shared_data(name: &str) -> Option<PathBuf> {
    let p = shared_data_dir().join(name);
    if p.is_file() {
        return Some(p);
    }
    if data_required() {
        panic!(
            "{} is absent and {REQUIRE_DATA}=1: the test needs the shared organ meshes beside the checkout",
            p.display()
        );
    }
    eprintln!("note: {} is absent; test skipped", p.display());
    None
}

/// A box of `cubes` cubes of side `spacing_m` of `material`, its corner at
/// the origin (so its top face is at `z = cubes[2] * spacing_m`), with every
/// node of its bottom face (`z = 0`) fixed at zero displacement, and the
/// default network parameters.
///
/// ```
/// use hapticell_core::Components;
/// let cnn = hapticell_testkit::block_on_table::<f64>(
///     0.01,
///     [4, 4, 2],
///     hapticell_core::Material::liver(),
/// );
/// assert_eq!(cnn.cells().count(), 5 * 5 * 3);
/// let held = cnn.cells().filter(|&n| cnn.fixed(n) == Components::ALL);
/// assert_eq!(held.count(), 5 * 5);
/// ```
pub fn block_on_table<T: Real>(spacing_m: f64, cubes: [usize; 3], material: Material) -> Cnn<T> {
    let grid = Grid::new_box([0.0; 3], spacing_m, cubes, material).expect("a valid box");
    let mut cnn = Cnn::<T>::new(grid, CnnParams::default()).expect("a valid network");
    let beyond = |k: usize| (k + 1) as f64 * spacing_m;
    let bottom = Region::Box {
        min: [-spacing_m; 3],
        max: [beyond(cubes[0]), beyond(cubes[1]), 1e-3 * spacing_m],
    };
    for n in cnn.cells_in(&bottom) {
        cnn.fix(n, Components::ALL, [0.0; 3]);
    }
    cnn
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_absent_file_is_none_or_a_failure_when_required() {
        let name = "no-such-file-for-the-testkit.msh";
        let got = std::panic::catch_unwind(|| shared_data(name));
        if data_required() {
            assert!(got.is_err(), "a required, absent file must fail");
        } else {
            assert_eq!(got.ok(), Some(None));
        }
    }
}
