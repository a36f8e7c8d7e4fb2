#!/usr/bin/env bash
# C3D parse throughput, in one run: our reader natively and in wasm (Node), and ezc3d
# (installed into target/bench-venv from PyPI). Usage: scripts/bench-c3d.sh [FILE]
# (default: the largest file in ../shared/c3d).
set -euo pipefail
cd "$(dirname "$0")/.."
file=${1:-$(ls -S ../shared/c3d/*.c3d | head -1)}
bash scripts/setup.sh >/dev/null
cargo bench -q --bench c3d_read -- "$file"
cargo build -q --lib --release --target wasm32-unknown-unknown
wasm-bindgen --target nodejs --out-dir target/bench-node --no-typescript \
  target/wasm32-unknown-unknown/release/markerspace.wasm
echo '{ "type": "commonjs" }' > target/bench-node/package.json
node scripts/bench-c3d-wasm.cjs target/bench-node "$file"
if [ ! -x target/bench-venv/bin/python ]; then
  python3 -m venv target/bench-venv
  target/bench-venv/bin/pip install -q ezc3d==1.7.2
fi
target/bench-venv/bin/python scripts/bench-c3d.py "$file"
