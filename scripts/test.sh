#!/usr/bin/env bash
# The project's test command (named in the README, run by .ci/run): every crate, every test, one build profile.
set -euo pipefail
cd "$(dirname "$0")/.."
cargo test --workspace --locked "$@"
