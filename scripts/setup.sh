#!/usr/bin/env bash
# Installs everything the build and the tests need, idempotently: the pinned Rust toolchain with
# the wasm32 target, and (as the console and CAN tests arrive) Chromium, npm and Python packages.
set -euo pipefail
cd "$(dirname "$0")/.."

toolchain=$(sed -n 's/^channel *= *"\(.*\)"/\1/p' rust-toolchain.toml)
if ! rustup target list --installed --toolchain "$toolchain" 2>/dev/null | grep -q wasm32-unknown-unknown; then
  echo "setup: installing the wasm32-unknown-unknown target for $toolchain"
  rustup target add wasm32-unknown-unknown --toolchain "$toolchain"
fi
