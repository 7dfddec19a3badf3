//! Shared helpers of the mesher's tests.
#![allow(dead_code)]

use std::path::PathBuf;

/// `../shared/data/NAME` beside the checkout, or `None` (with a note) if
/// absent; a failure instead under `HAPTICELL_REQUIRE_DATA=1`
/// ([`hapticell_testkit::shared_data`]).
pub fn data(name: &str) -> Option<PathBuf> {
    hapticell_testkit::shared_data(name)
}
