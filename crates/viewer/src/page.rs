//! What the web page runs: its options from the URL's query and the
//! built-in liver it opens. Plain Rust, so native tests check it; the
//! browser side is `crate::web` (wasm32 only).
//!
//! ```
//! use hapticell_viewer::page::options_from_query;
//! let o = options_from_query("?press=1&colormap=1").unwrap();
//! assert!(o.press && o.colormap);
//! assert!(options_from_query("?press=maybe").is_err());
//! ```

use crate::ViewerOptions;
use crate::session::Loops;

/// Cube edge of the page's liver (m): coarser than the desktop viewer's
/// ([`crate::setup::DEMO_SPACING_M`]), since the page steps the physics
/// on one thread between its frames (`web/test/browser.py` reports its
/// physics rate in headless Chromium).
pub const WEB_SPACING_M: f64 = 0.008;

/// Haptic ticks per physics step on the page (at 1 kHz: a 10 ms physics
/// period, the two loops' default).
pub const WEB_PERIOD_TICKS: u32 = 10;

/// Frames of a scripted press (`?press=1`): the tool reaches the press
/// point at 60% of them and holds.
pub const WEB_PRESS_FRAMES: u32 = 150;

/// The camera's zoom on the page: the liver fills more of a browser
/// window, whose side and plot panels take a larger share of it.
pub const WEB_ZOOM: f32 = 1.6;

/// The page's options from its URL query (`?press=1&colormap=1&nodes=1`,
/// with or without the leading `?`): `press` scripts a press over
/// [`WEB_PRESS_FRAMES`] frames, `colormap` and `nodes` start with the
/// displacement colour map or the nodes shown. An unknown key or a value
/// other than `0` or `1` is an error naming it.
pub fn options_from_query(query: &str) -> Result<ViewerOptions, String> {
    let mut o = ViewerOptions {
        loops: Loops::Stepped {
            period_ticks: WEB_PERIOD_TICKS,
        },
        frames: WEB_PRESS_FRAMES,
        zoom: WEB_ZOOM,
        ..ViewerOptions::default()
    };
    for pair in query.trim_start_matches('?').split('&') {
        if pair.is_empty() {
            continue;
        }
        let (key, value) = pair.split_once('=').unwrap_or((pair, "1"));
        let on = match value {
            "1" | "true" => true,
            "0" | "false" => false,
            _ => return Err(format!("{key}={value}: use {key}=1 or {key}=0")),
        };
        match key {
            "press" => o.press = on,
            "colormap" => o.colormap = on,
            "nodes" => o.show_nodes = on,
            _ => return Err(format!("unknown option {key:?} (press, colormap, nodes)")),
        }
    }
    Ok(o)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_query_sets_the_options_and_rejects_what_it_does_not_know() {
        let o = options_from_query("").unwrap();
        assert!(!o.press && !o.colormap && !o.show_nodes);
        assert_eq!(
            o.loops,
            Loops::Stepped {
                period_ticks: WEB_PERIOD_TICKS
            }
        );
        let o = options_from_query("press&nodes=true").unwrap();
        assert!(o.press && o.show_nodes && !o.colormap);
        let e = options_from_query("?zoom=2").unwrap_err();
        assert!(e.contains("zoom"), "{e}");
    }

    /// The page's liver pressed by the frame-stepped loop as the page
    /// steps it (frames 16 ms apart): the tool
    /// touches, the force rises, and the physics ran every period.
    #[test]
    fn the_page_liver_pressed_in_frames_pushes_back() {
        use crate::session::HapticSession;
        let setup = crate::Setup::demo_with(WEB_SPACING_M).unwrap();
        let o = options_from_query("press=1").unwrap();
        let mut s = HapticSession::start(&setup, o.loops, o.rate_hz).unwrap();
        s.set_tool(setup.press_to_m);
        let mut last = s.latest().clone();
        for _ in 0..400 {
            if last.contact && last.force_n[2] > 0.05 {
                break;
            }
            std::thread::sleep(std::time::Duration::from_millis(16));
            last = s.latest().clone();
        }
        assert!(last.contact, "{:?}", last.stats);
        assert!(last.force_n[2] > 0.05, "force {:?}", last.force_n);
        assert!(last.probe_u_m[2] < 0.0, "probe {:?}", last.probe_u_m);
        assert!(last.stats.ticks > 0 && last.stats.physics_hz > 0.0);
    }
}
