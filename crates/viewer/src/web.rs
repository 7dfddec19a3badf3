//! The viewer in a browser: the same application in a `<canvas>`, the
//! built-in liver ([`crate::page::WEB_SPACING_M`]) stepped in the page's
//! frames on the two loops' algorithm in simulated time. The page's
//! options come from its URL ([`crate::page::options_from_query`]); after
//! every few frames the canvas's `data-state` attribute holds the viewer's
//! state as one JSON object (frames, frame and physics rates, the tool and
//! the 3D view in pixels, the force), which the browser test reads.

use wasm_bindgen::JsCast;
use wasm_bindgen::prelude::*;

use crate::{Setup, ViewerOptions, app, create_app, page};

/// The `id` of the page's canvas.
pub const CANVAS_ID: &str = "hapticell";

/// Starts the viewer in the page's canvas [`CANVAS_ID`] with the options
/// of the page's URL. Errors are one line, for the page to show.
pub async fn start() -> Result<(), String> {
    let window = web_sys::window().ok_or("no window")?;
    let document = window.document().ok_or("no document")?;
    let canvas = document
        .get_element_by_id(CANVAS_ID)
        .ok_or_else(|| format!("no element #{CANVAS_ID} in the page"))?
        .dyn_into::<web_sys::HtmlCanvasElement>()
        .map_err(|_| format!("#{CANVAS_ID} is not a canvas"))?;
    let query = window.location().search().unwrap_or_default();
    let opts: ViewerOptions = page::options_from_query(&query)?;
    let setup = Setup::demo_with(page::WEB_SPACING_M).map_err(|e| e.to_string())?;
    let web = eframe::WebOptions {
        depth_buffer: 24,
        dithering: false,
        ..eframe::WebOptions::default()
    };
    let shot: app::ShotResult = Default::default();
    eframe::WebRunner::new()
        .start(
            canvas,
            web,
            Box::new(move |cc| create_app(cc, opts, setup, None, shot)),
        )
        .await
        .map_err(|e| format!("{e:?}"))
}

/// Writes `json` to the canvas's `data-state` attribute.
pub(crate) fn publish_state(json: &str) {
    let canvas = web_sys::window()
        .and_then(|w| w.document())
        .and_then(|d| d.get_element_by_id(CANVAS_ID));
    if let Some(c) = canvas {
        let _ = c.set_attribute("data-state", json);
    }
}

/// Logs `message` to the browser's console as an error.
pub fn console_error(message: &str) {
    web_sys::console::error_1(&JsValue::from_str(message));
}

/// Shows `message` in the page's `#status` line (if it has one).
pub fn show_status(message: &str) {
    let el = web_sys::window()
        .and_then(|w| w.document())
        .and_then(|d| d.get_element_by_id("status"));
    if let Some(el) = el {
        el.set_text_content(Some(message));
    }
}
