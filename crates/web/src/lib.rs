//! # hapticell-web
//!
//! The entry point of the web build: when the page has loaded the
//! WebAssembly module, `main` starts the viewer in the page's canvas
//! (`hapticell_viewer::web`). `scripts/build-web.sh` builds it into
//! `web/dist/`; on other targets this crate is empty.

#[cfg(target_arch = "wasm32")]
use wasm_bindgen::prelude::*;

/// Starts the viewer; an error is logged to the console and shown in the
/// page's `#status` line.
#[cfg(target_arch = "wasm32")]
#[wasm_bindgen(start)]
pub fn main() {
    wasm_bindgen_futures::spawn_local(async {
        if let Err(e) = hapticell_viewer::web::start().await {
            hapticell_viewer::web::console_error(&format!("hapticell: {e}"));
            hapticell_viewer::web::show_status(&format!("hapticell could not start: {e}"));
        }
    });
}
