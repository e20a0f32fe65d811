#!/usr/bin/env bash
# The timing-sensitive and end-to-end tests, N runs in a row (default 10), stopping at the first
# failure. Each run logs its load average, so a failure can be read against the machine's state.
# Usage: bash scripts/ten_runs.sh [N]    (after `bash scripts/setup.sh` and `cargo xtask web`)
set -euo pipefail
cd "$(dirname "$0")/.."
runs="${1:-10}"
export PNEUMARM_CAN_PEER_REQUIRED=1
cargo build --release --locked -p pneumarm-server
# The server's own timing tests (real-time loop, CAN over UDP, the Python CAN peer, the stop lane,
# the lease, faults, the hold, recording and replay) and the system tests that start the binary.
server_tests=(runtime can_runtime can_udp can_lockstep can_python_peer stop_lane lease ws_queue faults gates hold recording)
args=()
for t in "${server_tests[@]}"; do args+=(--test "$t"); done
cargo test --locked -p pneumarm-server "${args[@]}" --no-run
cargo test --locked -p pneumarm-tests --no-run
for i in $(seq 1 "$runs"); do
  echo "== run $i/$runs, load $(cut -d' ' -f1-3 /proc/loadavg), $(date -u +%H:%M:%S)"
  cargo test --locked -q -p pneumarm-server "${args[@]}"
  cargo test --locked -q -p pneumarm-tests
  (cd tests/e2e && npm test --silent)
done
echo "== $runs runs in a row passed, load $(cut -d' ' -f1-3 /proc/loadavg)"
