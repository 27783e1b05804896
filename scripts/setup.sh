#!/usr/bin/env bash
# One entry point for everything the tests and optional features need, installed idempotently inside the clone.
# Today the default build needs only the Rust toolchain (stable ≥ 1.85); this script checks it and fetches the
# crates so a later offline build works.
set -euo pipefail
cd "$(dirname "$0")/.."
if ! command -v cargo >/dev/null 2>&1; then
  echo "setup: cargo not found; install the Rust toolchain (rustup) first" >&2
  exit 1
fi
cargo --version
cargo fetch --locked

# Python side: a virtual environment `.venv` (gitignored) with the independent MCAP reader used by
# tests/mcap_python.rs. Idempotent: the venv is created once, and pip skips a package already at the pin.
MCAP_PY_VERSION="1.6.0"
if ! command -v python3 >/dev/null 2>&1; then
  echo "setup: python3 not found; install Python ≥ 3.8 for the MCAP cross-check (tests skip without it)" >&2
  exit 1
fi
if [ ! -x .venv/bin/python ]; then
  python3 -m venv .venv
fi
if ! .venv/bin/python -c "import importlib.metadata as m, sys; sys.exit(m.version('mcap') != '$MCAP_PY_VERSION')" 2>/dev/null; then
  .venv/bin/pip install --quiet "mcap==$MCAP_PY_VERSION"
fi
.venv/bin/python -c "import importlib.metadata as m; print('setup: python mcap', m.version('mcap'))"

# The Rerun viewer and Python SDK at the exact version of the `rerun` crate (feature `viewer`): `rerun FILE.rrd`
# opens a recording (.venv/bin/rerun), and tests/viewer.rs reads recordings back with it. ~160 MB wheel, no
# compile. Set S2SIM_SKIP_RERUN_SDK=1 to leave it out (the viewer tests then skip loudly).
RERUN_SDK_VERSION="0.36.3"
if [ "${S2SIM_SKIP_RERUN_SDK:-0}" != "1" ]; then
  if ! .venv/bin/python -c "import importlib.metadata as m, sys; sys.exit(m.version('rerun-sdk') != '$RERUN_SDK_VERSION')" 2>/dev/null; then
    .venv/bin/pip install --quiet "rerun-sdk==$RERUN_SDK_VERSION"
  fi
  .venv/bin/python -c "import importlib.metadata as m; print('setup: python rerun-sdk', m.version('rerun-sdk'))"
fi
echo "setup: done"
