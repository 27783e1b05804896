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
echo "setup: done"
