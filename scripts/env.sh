# Source after `bash scripts/setup.sh`: `source scripts/env.sh`. Sets what the optional features need:
# LIBTORCH (CPU libtorch 2.13.0 in .libtorch/, for `--features torch`) and LD_LIBRARY_PATH so binaries and tests
# linked against it find it at run time (the crates also bake in an rpath when LIBTORCH is set at build time),
# and puts .venv/bin (python with mcap, rerun) first on PATH.
_s2sim_root="$(cd "$(dirname "${BASH_SOURCE[0]:-$0}")/.." && pwd)"
if [ -f "$_s2sim_root/.libtorch/build-version" ]; then
  export LIBTORCH="$_s2sim_root/.libtorch"
  case ":${LD_LIBRARY_PATH:-}:" in
    *":$LIBTORCH/lib:"*) ;;
    *) export LD_LIBRARY_PATH="$LIBTORCH/lib${LD_LIBRARY_PATH:+:$LD_LIBRARY_PATH}" ;;
  esac
else
  echo "env.sh: no libtorch in $_s2sim_root/.libtorch; run bash scripts/setup.sh (needed for --features torch)" >&2
fi
if [ -d "$_s2sim_root/.venv/bin" ]; then
  case ":$PATH:" in
    *":$_s2sim_root/.venv/bin:"*) ;;
    *) export PATH="$_s2sim_root/.venv/bin:$PATH" ;;
  esac
fi
unset _s2sim_root
