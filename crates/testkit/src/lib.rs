//! What hapticell's tests share (a dev-dependency of the other crates).
//!
//! The organ meshes for tests and benchmarks live in `../shared/data/`
//! beside the checkout (see its PROVENANCE.md), not in the repository.
//! [`shared_data`] finds one; when it is absent a test that needs it is
//! skipped with a note, unless `HAPTICELL_REQUIRE_DATA=1` (CI sets it):
//! then the test fails, so a run without the data cannot pass by not
//! testing the mesher on real organs.

#![warn(missing_docs)]

use std::path::PathBuf;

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
