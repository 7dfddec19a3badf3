#!/usr/bin/env bash
# Builds the web viewer into web/dist/ (index.html, the .wasm and its .js
# glue): a folder of static files, served by any web server, e.g.
#   python3 -m http.server -d web/dist
# Installs what it needs: the wasm32 target (rustup) and wasm-bindgen-cli
# from crates.io at the version of the wasm-bindgen crate in Cargo.lock
# (the two must match exactly). See docs/web.md.
set -euo pipefail
cd "$(dirname "$0")/.."

version=$(awk '/^name = "wasm-bindgen"$/ { getline; gsub(/[^0-9.]/, ""); print; exit }' Cargo.lock)
if [ -z "$version" ]; then
    echo "build-web: no wasm-bindgen in Cargo.lock" >&2
    exit 1
fi
if ! rustup target list --installed 2>/dev/null | grep -qx wasm32-unknown-unknown; then
    rustup target add wasm32-unknown-unknown
fi
if ! wasm-bindgen --version 2>/dev/null | grep -q " $version\$"; then
    echo "build-web: installing wasm-bindgen-cli $version from crates.io"
    cargo install wasm-bindgen-cli --version "$version"
fi

# WebAssembly SIMD (128-bit lanes, in every current browser) for the
# kernels' four-lane loops; no debug information in the page.
export CARGO_TARGET_WASM32_UNKNOWN_UNKNOWN_RUSTFLAGS="-C target-feature=+simd128"
export CARGO_PROFILE_RELEASE_DEBUG=0
cargo build --release --target wasm32-unknown-unknown -p hapticell-web

out=web/dist
rm -rf "$out"
mkdir -p "$out"
wasm-bindgen --target web --no-typescript --out-dir "$out" \
    target/wasm32-unknown-unknown/release/hapticell_web.wasm
cp web/index.html "$out/"
wasm="$out/hapticell_web_bg.wasm"
echo "build-web: $out ($(wc -c <"$wasm") bytes of wasm, $(gzip -9 -c "$wasm" | wc -c) gzipped)"
