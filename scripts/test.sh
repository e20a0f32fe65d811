#!/usr/bin/env bash
# The whole test suite, exactly as CI runs it: set-up, format, lints, every test.
set -euo pipefail
cd "$(dirname "$0")/.."

bash scripts/setup.sh
echo "== cargo fmt --check"
cargo fmt --all -- --check
echo "== cargo clippy (host)"
cargo clippy --workspace --all-targets --locked -- -D warnings
echo "== cargo test (includes the python-can/cantools CAN peer e2e, server/tests/can_python_peer.rs)"
# With the venv set up above, the CAN peer test must run rather than skip.
export PNEUMARM_CAN_PEER_REQUIRED=1
cargo test --workspace --locked
