#!/usr/bin/env bash
# Release build of the wasm core and its JS bindings into www/pkg (what the page loads).
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build --lib --release --target wasm32-unknown-unknown
wasm-bindgen --target web --out-dir www/pkg --no-typescript \
  target/wasm32-unknown-unknown/release/markerspace.wasm
echo "wasm core: www/pkg/markerspace_bg.wasm ($(wc -c < www/pkg/markerspace_bg.wasm) bytes)"
# The chart library, served from the page's own origin (no CDN).
mkdir -p www/vendor
cp node_modules/uplot/dist/uPlot.esm.js node_modules/uplot/dist/uPlot.min.css www/vendor/
