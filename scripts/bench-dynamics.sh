#!/usr/bin/env bash
# Rigid-body algorithm cost, in one run: ours natively and in wasm (Node), and Pinocchio
# (PyPI `pin`, through Python) on the same exported model. Usage: scripts/bench-dynamics.sh
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh >/dev/null
cargo bench -q --bench dynamics
cargo build -q --lib --release --target wasm32-unknown-unknown
wasm-bindgen --target nodejs --out-dir target/bench-node --no-typescript \
  target/wasm32-unknown-unknown/release/markerspace.wasm
echo '{ "type": "commonjs" }' > target/bench-node/package.json
node scripts/bench-dynamics-wasm.cjs target/bench-node
if [ ! -x target/bench-venv/bin/python ]; then python3 -m venv target/bench-venv; fi
target/bench-venv/bin/python -c "import pinocchio" 2>/dev/null || target/bench-venv/bin/pip install -q pin==4.1.0
cargo run -q --release -- model --variant paper --mjcf target/bench-paper.xml 2>/dev/null
cargo run -q --release -- model --variant default --mjcf target/bench-default.xml 2>/dev/null
for v in paper default; do
  echo -n "$v: "
  target/bench-venv/bin/python scripts/bench-dynamics-pinocchio.py target/bench-$v.xml target/bench-dynamics-$v.json
done
