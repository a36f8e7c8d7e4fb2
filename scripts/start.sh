#!/usr/bin/env bash
# `npm start`: set up, build the wasm core (release), serve the app and print its URL.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
bash scripts/build-wasm.sh
exec node scripts/serve.mjs "$@"
