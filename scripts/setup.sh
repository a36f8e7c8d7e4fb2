#!/usr/bin/env bash
# Idempotent set-up for a fresh machine that has only rustup's Rust, Node/npm, Python and apt.
# Every step checks first and is skipped when already satisfied, so a warm run takes seconds.
# Nothing is downloaded except from crates.io, npm and Debian's archive.
set -euo pipefail
cd "$(dirname "$0")/.."

say() { printf 'setup: %s\n' "$*"; }

# 1. The wasm target.
if ! rustup target list --installed | grep -qx wasm32-unknown-unknown; then
  say "adding the wasm32-unknown-unknown target"
  rustup target add wasm32-unknown-unknown
fi

# 2. wasm-bindgen-cli at exactly the wasm-bindgen version in Cargo.lock (the crate and the CLI
#    must match). Not --locked: with it a pinned dependency is missing from this index.
want=$(awk '/^name = "wasm-bindgen"$/ { getline; gsub(/version = |"/, ""); print; exit }' Cargo.lock)
[ -n "$want" ] || { echo "setup: wasm-bindgen not found in Cargo.lock" >&2; exit 1; }
have=$(wasm-bindgen --version 2>/dev/null | awk '{ print $2 }' || true)
if [ "$have" != "$want" ]; then
  say "installing wasm-bindgen-cli $want (found: ${have:-none}); this takes several minutes once"
  cargo install wasm-bindgen-cli --version "$want" --force
fi

# 3. npm dependencies, exactly as package-lock.json says; redone only when the lock changes.
stamp=node_modules/.markerspace-lock.sha256
lock_sum=$(sha256sum package-lock.json | awk '{ print $1 }')
if [ ! -f "$stamp" ] || [ "$(cat "$stamp")" != "$lock_sum" ]; then
  say "installing npm dependencies (npm ci)"
  npm ci --no-audit --no-fund
  echo "$lock_sum" > "$stamp"
fi

# 4. Debian packages: Chromium and its driver for browser tests, Mesa for software rendering
#    (Vulkan lavapipe, EGL llvmpipe) in native render tests.
packages=(chromium chromium-driver mesa-vulkan-drivers libegl1 libegl-mesa0 libgl1-mesa-dri)
missing=()
for p in "${packages[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
if [ ${#missing[@]} -gt 0 ]; then
  say "installing Debian packages: ${missing[*]}"
  sudo=()
  if [ "$(id -u)" -ne 0 ]; then
    command -v sudo >/dev/null || { echo "setup: need root (or sudo) to apt-get install ${missing[*]}" >&2; exit 1; }
    sudo=(sudo -n)
  fi
  "${sudo[@]}" apt-get update -qq
  DEBIAN_FRONTEND=noninteractive "${sudo[@]}" apt-get install -y -qq "${missing[@]}"
fi
# 5. Python packages for the cross-checks (MuJoCo), in target/pyenv, from PyPI.
py_sum=$(sha256sum tests/requirements.txt | awk '{ print $1 }')
py_stamp=target/pyenv/.markerspace-requirements.sha256
if [ ! -f "$py_stamp" ] || [ "$(cat "$py_stamp")" != "$py_sum" ]; then
  say "installing Python test packages into target/pyenv (tests/requirements.txt)"
  mkdir -p target
  python3 -m venv target/pyenv
  target/pyenv/bin/pip install -q --disable-pip-version-check -r tests/requirements.txt
  echo "$py_sum" > "$py_stamp"
fi
for bin in /usr/bin/chromium /usr/bin/chromedriver; do

  [ -x "$bin" ] || { echo "setup: $bin is missing after install" >&2; exit 1; }
done
say "ready (wasm-bindgen $want, $(/usr/bin/chromium --version 2>/dev/null | head -1))"
