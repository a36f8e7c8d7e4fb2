#!/usr/bin/env bash
# The reconstruction's real-time factors: natively (`markerspace bench`: the synthetic 10 s
# throw, one thread, per-step breakdown, fast vs dense control law) and in the wasm build
# under Node. Usage: scripts/bench.sh [SECONDS]
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh >/dev/null
seconds="${1:-10}"
cargo run -q --release -- bench --duration "$seconds"
cargo build -q --lib --release --target wasm32-unknown-unknown
wasm-bindgen --target nodejs --out-dir target/bench-node --no-typescript \
  target/wasm32-unknown-unknown/release/markerspace.wasm
echo '{ "type": "commonjs" }' > target/bench-node/package.json
node scripts/bench-throw-wasm.cjs target/bench-node "$seconds"
