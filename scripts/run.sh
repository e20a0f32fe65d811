#!/usr/bin/env bash
# Runs pneumarm on the simulated arm: `pneumarm serve` (release build) on http://127.0.0.1:8080,
# REST under /api, WebSocket /ws, the console at / once it is built. Extra flags go to `serve`
# (e.g. `bash scripts/run.sh --addr 127.0.0.1:9000`). Ctrl-C puts the valves in the safe state.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
cargo run --release --locked -p pneumarm-server -- serve "$@"
