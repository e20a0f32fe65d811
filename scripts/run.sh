#!/usr/bin/env bash
# Runs pneumarm on the simulated arm (until the server lands: the IK demo on the built-in arm).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
cargo run --release --locked -p pneumarm-server -- config "$@"
