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
# highway-env and what it needs (gymnasium, numpy, pygame-ce, matplotlib, pandas), pinned, for `s2sim stress`
# (feature `reactive`, which embeds this interpreter through pyo3 and needs a shared libpython) and
# tests/reactive.rs. Pure-Python wheels, no compile. Set S2SIM_SKIP_HIGHWAY_ENV=1 to leave it out (the reactive
# tests then skip loudly).
HIGHWAY_ENV_VERSION="1.12.1"
GYMNASIUM_VERSION="1.4.0"
if [ "${S2SIM_SKIP_HIGHWAY_ENV:-0}" != "1" ]; then
  if ! .venv/bin/python -c "import importlib.metadata as m, sys; sys.exit(m.version('highway-env') != '$HIGHWAY_ENV_VERSION' or m.version('gymnasium') != '$GYMNASIUM_VERSION')" 2>/dev/null; then
    .venv/bin/pip install --quiet "highway-env==$HIGHWAY_ENV_VERSION" "gymnasium==$GYMNASIUM_VERSION"
  fi
  .venv/bin/python -c "import importlib.metadata as m; print('setup: python highway-env', m.version('highway-env'), 'gymnasium', m.version('gymnasium'))"
  if [ "$(.venv/bin/python -c "import sysconfig; print(sysconfig.get_config_var('Py_ENABLE_SHARED'))")" != "1" ]; then
    echo "setup: warning: this Python has no shared libpython; \`--features reactive\` needs one (pyenv: PYTHON_CONFIGURE_OPTS=--enable-shared)" >&2
  fi
fi
# CPU libtorch 2.13.0 for `tch` 0.26 (feature `torch`: the learned planner `ego-mlp`, `s2sim train`,
# `s2sim compute-report`), assembled in .libtorch/ (gitignored, ~490 MB) from three pinned, hash-checked PyPI
# wheels downloaded with `pip download --no-deps` into .libtorch-wheels/ (gitignored, ~540 MB; kept so a rerun
# downloads nothing). ~10 s. Then `source scripts/env.sh` sets LIBTORCH and LD_LIBRARY_PATH. Set
# S2SIM_SKIP_LIBTORCH=1 to leave it out (builds with `--features torch` then fail early, naming LIBTORCH).
if [ "${S2SIM_SKIP_LIBTORCH:-0}" != "1" ]; then
  bash scripts/setup_libtorch.sh "$PWD/.libtorch" "$PWD/.libtorch-wheels"
fi
# The Python package `s2sim` (python/: a pyo3 extension built by maturin, abi3 for CPython >= 3.9), installed into
# .venv in editable mode with pytest for its tests (tests/python_api.rs runs python/tests). Its own cargo workspace
# and target folder (S2SIM_PY_TARGET_DIR, default ~/.cache/s2sim/pytarget): ~6 CPU-minutes cold, seconds after.
# Set S2SIM_SKIP_PYTHON_PACKAGE=1 to leave it out (the Python API test then skips loudly).
MATURIN_VERSION="1.16.0"
PYTEST_VERSION="9.2.0"
if [ "${S2SIM_SKIP_PYTHON_PACKAGE:-0}" != "1" ]; then
  if ! .venv/bin/python -c "import importlib.metadata as m, sys; sys.exit(m.version('maturin') != '$MATURIN_VERSION' or m.version('pytest') != '$PYTEST_VERSION')" 2>/dev/null; then
    .venv/bin/pip install --quiet "maturin==$MATURIN_VERSION" "pytest==$PYTEST_VERSION"
  fi
  VIRTUAL_ENV="$PWD/.venv" CARGO_TARGET_DIR="${S2SIM_PY_TARGET_DIR:-$HOME/.cache/s2sim/pytarget}" \
    .venv/bin/maturin develop --release --manifest-path python/Cargo.toml >/dev/null 2>.venv/maturin.log \
    || { cat .venv/maturin.log >&2; echo "setup: building the Python package failed" >&2; exit 1; }
  .venv/bin/python -c "import s2sim; print('setup: python s2sim', s2sim.__version__)"
fi
# Ray, pinned, for the optional `s2sim.ray` (sharded scoring on a Ray cluster; python/tests/test_ray.py): a binary
# wheel (~250 MB installed) with pure-Python dependencies, no compile; `import s2sim` works without it. Set
# S2SIM_SKIP_RAY=1 to leave it out (the Ray tests then skip loudly, and fail under .ci/run's S2SIM_REQUIRE_PYTHON=1).
RAY_VERSION="2.61.0"
if [ "${S2SIM_SKIP_RAY:-0}" != "1" ]; then
  if ! .venv/bin/python -c "import importlib.metadata as m, sys; sys.exit(m.version('ray') != '$RAY_VERSION')" 2>/dev/null; then
    .venv/bin/pip install --quiet "ray==$RAY_VERSION"
  fi
  .venv/bin/python -c "import importlib.metadata as m; print('setup: python ray', m.version('ray'))"
fi
# Headless Chromium for the report's browser test (tests/report.rs), from the distribution's packages (Debian:
# `chromium`). Installed only when missing and apt-get can run (root); otherwise the test skips loudly (and fails
# under .ci/run, which sets S2SIM_REQUIRE_BROWSER=1). Set S2SIM_SKIP_BROWSER=1 to leave it out.
if [ "${S2SIM_SKIP_BROWSER:-0}" != "1" ] && ! command -v chromium >/dev/null 2>&1; then
  if command -v apt-get >/dev/null 2>&1 && [ "$(id -u)" = "0" ]; then
    DEBIAN_FRONTEND=noninteractive apt-get install -y --no-install-recommends chromium >/dev/null \
      || { apt-get update >/dev/null && DEBIAN_FRONTEND=noninteractive apt-get install -y --no-install-recommends chromium >/dev/null; }
  else
    echo "setup: warning: no chromium and no apt-get as root; the report's browser test will skip" >&2
  fi
fi
command -v chromium >/dev/null 2>&1 && echo "setup: $(chromium --version 2>/dev/null | head -1)"
echo "setup: done"
