#!/usr/bin/env python3
"""The web viewer in a real browser: headless Chromium (Debian's package)
loads web/dist from a local server, once at rest and once with a scripted
press (?press=1), takes a screenshot of each, and checks that

* the liver covers at least 10% of the canvas,
* the pressed screenshot differs from the rest one where the tool touches,
* the browser's console shows no error and the page threw none,
* the pressed page reports a contact and a force.

It prints one JSON report (the page's size, its load time, frame and
physics rates) and writes it with the screenshots to the output folder.

    python3 web/test/browser.py [--dist web/dist] [--out web/test-out]

Needs: `pip install playwright pillow` (Playwright drives the system's
Chromium; it downloads no browser) and `bash scripts/build-web.sh` first.
"""

import argparse
import functools
import gzip
import http.server
import json
import os
import sys
import threading
import time

from PIL import Image, ImageChops
from playwright.sync_api import sync_playwright

CHROMIUM = os.environ.get("HAPTICELL_CHROMIUM", "/usr/bin/chromium")
# As root, without a sandbox; WebGL2 on SwiftShader (no GPU); no calls home.
ARGS = [
    "--no-sandbox",
    "--use-angle=swiftshader",
    "--enable-unsafe-swiftshader",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
]
VIEWPORT = {"width": 1280, "height": 800}
# The page's scripted press (crates/viewer/src/page.rs, WEB_PRESS_FRAMES).
PRESS_FRAMES = 150
REST_FRAMES = 40
TIMEOUT_MS = 300_000


def serve(directory):
    handler = functools.partial(QuietHandler, directory=directory)
    server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), handler)
    threading.Thread(target=server.serve_forever, daemon=True).start()
    return server


class QuietHandler(http.server.SimpleHTTPRequestHandler):
    extensions_map = {
        **http.server.SimpleHTTPRequestHandler.extensions_map,
        ".wasm": "application/wasm",
        ".js": "text/javascript",
    }

    def log_message(self, *args):
        pass


def state(page):
    raw = page.get_attribute("#hapticell", "data-state")
    return json.loads(raw) if raw else None


def open_page(browser, url, ready, errors):
    """Loads `url`, waits until the page's state satisfies `ready`, and
    returns (page, state, seconds to the first drawn frame)."""
    page = browser.new_page(viewport=VIEWPORT)
    page.on(
        "console",
        lambda m: errors.append(f"console {m.type}: {m.text}") if m.type == "error" else None,
    )
    page.on("pageerror", lambda e: errors.append(f"page error: {e}"))
    t0 = time.monotonic()
    page.goto(url)
    page.wait_for_function(
        "() => document.getElementById('hapticell').dataset.state !== undefined",
        timeout=TIMEOUT_MS,
    )
    load_s = time.monotonic() - t0
    deadline = time.monotonic() + TIMEOUT_MS / 1000
    while True:
        s = state(page)
        if s is not None and ready(s):
            return page, s, load_s
        if time.monotonic() > deadline:
            raise SystemExit(f"browser test: {url} never got ready; last state {s}")
        page.wait_for_timeout(200)


def liver_fraction(img):
    """Share of the image's pixels that are the liver's red (the lit liver
    colour: red well above green and blue)."""
    px = img.convert("RGB").getdata()
    n = sum(1 for r, g, b in px if r > 60 and r > 1.6 * g and r > 1.6 * b)
    return n / (img.width * img.height)


def changed_near(rest, pressed, xy, half):
    """Share of pixels within `half` px of `xy` that changed by more than
    24 levels in some channel between the two screenshots."""
    x, y = xy
    box = (
        max(0, int(x - half)),
        max(0, int(y - half)),
        min(rest.width, int(x + half)),
        min(rest.height, int(y + half)),
    )
    a = rest.convert("RGB").crop(box)
    b = pressed.convert("RGB").crop(box)
    diff = ImageChops.difference(a, b).getdata()
    n = sum(1 for d in diff if max(d) > 24)
    return n / max(1, a.width * a.height)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--dist", default="web/dist")
    ap.add_argument("--out", default="web/test-out")
    args = ap.parse_args()
    wasm = os.path.join(args.dist, "hapticell_web_bg.wasm")
    if not os.path.exists(CHROMIUM):
        raise SystemExit(
            f"browser test: no Chromium at {CHROMIUM}: apt-get install chromium (.ci/packages does)"
        )
    if not os.path.exists(wasm):
        raise SystemExit(f"browser test: no {wasm}: run scripts/build-web.sh first")
    os.makedirs(args.out, exist_ok=True)
    with open(wasm, "rb") as f:
        blob = f.read()
    report = {"wasm_bytes": len(blob), "wasm_gzip_bytes": len(gzip.compress(blob, 9))}

    server = serve(args.dist)
    base = f"http://127.0.0.1:{server.server_address[1]}/"
    errors = []
    failures = []
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, headless=True, args=ARGS)
        page, rest_state, load_s = open_page(
            browser, base, lambda s: s["frames"] >= REST_FRAMES, errors
        )
        rest_png = os.path.join(args.out, "web-rest.png")
        page.screenshot(path=rest_png)
        page.close()
        page, pressed_state, _ = open_page(
            browser,
            base + "?press=1",
            lambda s: s["pressed"] and s["frames"] >= PRESS_FRAMES and s["contact"],
            errors,
        )
        pressed_png = os.path.join(args.out, "web-pressed.png")
        page.screenshot(path=pressed_png)
        # The rates of a few seconds of holding the press.
        page.wait_for_timeout(5000)
        held = state(page)
        page.close()
        browser.close()
    server.shutdown()

    rest = Image.open(rest_png)
    pressed = Image.open(pressed_png)
    cover = liver_fraction(rest)
    near = changed_near(rest, pressed, pressed_state["tool_px"], 60)
    report.update(
        {
            "load_s": round(load_s, 3),
            "liver_fraction": round(cover, 4),
            "changed_near_tool": round(near, 4),
            "pressed_force_n": pressed_state["force_n"],
            "fps": held["fps"],
            "haptic_hz": held["haptic_hz"],
            "physics_hz": held["physics_hz"],
            "sim_time_ratio": held["sim_time_ratio"],
            "adapter": held["adapter"],
            "console_errors": errors,
        }
    )
    if cover < 0.10:
        failures.append(f"the liver covers {cover:.1%} of the canvas (< 10%)")
    if near < 0.05:
        failures.append(f"only {near:.1%} of the pixels near the tool changed when pressed")
    if not (pressed_state["contact"] and pressed_state["force_n"] > 0.0):
        failures.append(f"the pressed page reports no force: {pressed_state}")
    if errors:
        failures.append(f"the console shows errors: {errors}")
    report["failures"] = failures
    line = json.dumps(report)
    with open(os.path.join(args.out, "report.json"), "w") as f:
        f.write(line + "\n")
    print(line)
    if failures:
        for msg in failures:
            print(f"browser test: {msg}", file=sys.stderr)
        sys.exit(1)


if __name__ == "__main__":
    main()
