#!/usr/bin/env bash
# `npm test`: set up, then every check CI runs, in order of cost. Stops at the first failure.
set -euo pipefail
cd "$(dirname "$0")/.."

step() { printf '\n==> %s\n' "$*"; }
start=$(date +%s)

step "set-up"
bash scripts/setup.sh

step "cargo fmt --check"
cargo fmt --check

step "cargo clippy (native, all targets)"
cargo clippy --all-targets -- -D warnings
step "cargo clippy (wasm32: the web bindings and wasm tests)"
cargo clippy --lib --tests --target wasm32-unknown-unknown -- -D warnings

step "cargo test (native)"
cargo test

step "dynamics against MuJoCo (mass matrix, bias forces, marker sites)"
target/pyenv/bin/python tests/mujoco/check_dynamics.py target/debug/markerspace

step "reconstructions against MuJoCo's inverse dynamics (qpos/qvel/qacc, qfrc_applied, grf.mot)"
target/pyenv/bin/python tests/mujoco/check_reconstruction.py target/debug/markerspace ../shared/c3d

step "reconstruction files load in OpenSim (.mot, .sto, .trc)"
target/pyenv/bin/python tests/opensim/check_files.py target/debug/markerspace

step "grf.mot against ezc3d's force platforms, external_loads.xml in OpenSim (the shared gait trials)"
target/pyenv/bin/python tests/opensim/check_grf.py target/debug/markerspace ../shared/c3d

step "wasm tests in Node (wasm-bindgen-test-runner)"


cargo test --target wasm32-unknown-unknown --test wasm
step "wasm tests in headless Chromium (chromedriver)"
WASM_BINDGEN_USE_BROWSER=1 CHROMEDRIVER=/usr/bin/chromedriver \
  cargo test --target wasm32-unknown-unknown --test wasm
step "wasm tests in a Web Worker of headless Chromium"
WASM_BINDGEN_USE_DEDICATED_WORKER=1 CHROMEDRIVER=/usr/bin/chromedriver \
  cargo test --target wasm32-unknown-unknown --test wasm

step "build the wasm core for the page (release)"
bash scripts/build-wasm.sh

step "end-to-end browser tests (playwright-core + /usr/bin/chromium)"
node --test --test-reporter=spec tests/e2e/*.test.mjs

step "all checks passed in $(( $(date +%s) - start )) s"
