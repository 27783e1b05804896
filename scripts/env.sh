# Source after `bash scripts/setup.sh`: `source scripts/env.sh`. Sets what the optional features need:
# LIBTORCH (CPU libtorch 2.13.0 in .libtorch/, for `--features torch`) and LD_LIBRARY_PATH so binaries and tests
# linked against it find it at run time (the crates also bake in an rpath when LIBTORCH is set at build time),
# and puts .venv/bin (python with mcap, rerun) first on PATH. With S2SIM_TORCH=cuda: the CUDA libtorch in
# .libtorch-cuda/ instead (`bash scripts/setup_libtorch.sh --cuda .libtorch-cuda`; build it into its own
# CARGO_TARGET_DIR, since the two libtorch builds link differently).
_s2sim_root="$(cd "$(dirname "${BASH_SOURCE[0]:-$0}")/.." && pwd)"
_s2sim_lt="$_s2sim_root/.libtorch"
if [ "${S2SIM_TORCH:-cpu}" = cuda ]; then
  _s2sim_lt="$_s2sim_root/.libtorch-cuda"
  [ -f "$_s2sim_lt/lib/libtorch_cuda.so" ] || echo "env.sh: S2SIM_TORCH=cuda but no CUDA libtorch in $_s2sim_lt; run bash scripts/setup_libtorch.sh --cuda $_s2sim_lt" >&2
fi
if [ -f "$_s2sim_lt/build-version" ]; then
  export LIBTORCH="$_s2sim_lt"
  case ":${LD_LIBRARY_PATH:-}:" in
    *":$LIBTORCH/lib:"*) ;;
    *) export LD_LIBRARY_PATH="$LIBTORCH/lib${LD_LIBRARY_PATH:+:$LD_LIBRARY_PATH}" ;;
  esac
elif [ "${S2SIM_TORCH:-cpu}" != cuda ]; then
  echo "env.sh: no libtorch in $_s2sim_lt; run bash scripts/setup.sh (needed for --features torch)" >&2
fi
if [ -d "$_s2sim_root/.venv/bin" ]; then
  case ":$PATH:" in
    *":$_s2sim_root/.venv/bin:"*) ;;
    *) export PATH="$_s2sim_root/.venv/bin:$PATH" ;;
  esac
fi
unset _s2sim_root _s2sim_lt
