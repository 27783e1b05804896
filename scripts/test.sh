#!/usr/bin/env bash
# The project's test command (named in the README, run by .ci/run): every crate, every test, every optional
# feature, one build profile. `bash scripts/setup.sh` first installs what the features need (libtorch, the .venv).
# S2SIM_TEST_FEATURES overrides the feature list (e.g. "" for the quick default build).
set -euo pipefail
cd "$(dirname "$0")/.."
# shellcheck source=/dev/null
source scripts/env.sh
FEATURES="${S2SIM_TEST_FEATURES-viewer torch reactive}"
cargo test --workspace --locked --features "$FEATURES" "$@"
