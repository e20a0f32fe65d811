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

# The python CAN peer (tests/can_peer: python-can, cantools), the recording and Foxglove
# readers (tests/recording: mcap, jsonschema, websockets) and the API fuzzer (tests/openapi:
# schemathesis), pinned, in .venv (gitignored).
if [ ! -x .venv/bin/python ]; then
  echo "setup: creating .venv for the python CAN peer"
  python3 -m venv .venv
fi
.venv/bin/python -m pip install --quiet --disable-pip-version-check -r tests/can_peer/requirements.txt \
  -r tests/recording/requirements.txt -r tests/openapi/requirements.txt

# The console's browser test (tests/e2e): Debian's Chromium (a test tool never downloads a
# browser) and playwright-core, pinned by tests/e2e/package-lock.json.
if [ ! -x /usr/bin/chromium ]; then
  echo "setup: installing Debian's chromium"
  apt-get update -qq
  DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium >/dev/null
fi
if [ ! -f tests/e2e/node_modules/playwright-core/package.json ]; then
  echo "setup: npm ci in tests/e2e (playwright-core)"
  (cd tests/e2e && npm ci --no-audit --no-fund --loglevel=error)
fi
