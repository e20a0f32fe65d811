#!/usr/bin/env bash
# Runs pneumarm on the simulated arm: builds the console (wasm) into web-dist/, then serves it with
# the control loop at http://127.0.0.1:8080 (arguments go to `pneumarm serve`, e.g. --addr).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
cargo xtask web
cargo run --release --locked -p pneumarm-server -- serve --web-dir web-dist "$@"
