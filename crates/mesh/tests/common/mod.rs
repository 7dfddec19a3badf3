//! Shared helpers of the mesher's tests.
#![allow(dead_code)]

use std::path::PathBuf;

/// `../shared/data/NAME` beside the checkout, or `None` (with a note) if the
/// folder is absent.
pub fn data(name: &str) -> Option<PathBuf> {
    let p = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../../shared/data")
        .join(name);
    if p.exists() {
        Some(p)
    } else {
        eprintln!("note: {} is absent; test skipped", p.display());
        None
    }
}
