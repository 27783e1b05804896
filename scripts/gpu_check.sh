#!/usr/bin/env bash
# S²Planner's GPU check (issue #15): trains one configuration (default `s16`) for a fixed number of optimiser steps
# on scenes converted from the CommonRoad recordings in ../shared/data and prints the step time, camera images per
# second and the peak GPU memory of the training process.
#
#   bash scripts/gpu_check.sh [--device cuda|cuda:N|cpu] [--config s16] [--steps 20] [--batch-size 16]
#                             [--precision fp32|bf16] [--checkpoint-vit-blocks] [--out DIR]
#
# The binary is $S2SIM_BIN (default: $CARGO_TARGET_DIR/debug/s2sim, else target/debug/s2sim), built with
# `--features torch` against a CUDA libtorch for a GPU run (`bash scripts/setup_libtorch.sh --cuda DIR`, then
# LIBTORCH=DIR and LD_LIBRARY_PATH=DIR/lib for the build and the run). Peak GPU memory is sampled from
# `nvidia-smi` every 100 ms for the training process (the driver's view: libtorch's caching allocator included);
# without nvidia-smi it says so. Scenes: `--steps × --batch-size` for training and one batch for validation, one
# epoch, views rendered from each scene per batch (`train --stream`), in a split file written here; data from
# $S2SIM_DATA (default ../shared/data). Everything goes to --out (default: a fresh temporary folder), the
# summary also to DIR/gpu_check.txt. `--device cpu --config tiny --steps 3 --batch-size 2` is the smoke test the
# integration tests run.
set -euo pipefail
cd "$(dirname "$0")/.."
DEVICE=cuda CONFIG=s16 STEPS=20 BATCH=16 PRECISION=fp32 CKPT="" OUT=""
while [ $# -gt 0 ]; do
  case "$1" in
    --device) DEVICE=${2:?--device needs a value}; shift 2 ;;
    --config) CONFIG=${2:?--config needs a value}; shift 2 ;;
    --steps) STEPS=${2:?--steps needs a value}; shift 2 ;;
    --batch-size) BATCH=${2:?--batch-size needs a value}; shift 2 ;;
    --precision) PRECISION=${2:?--precision needs a value}; shift 2 ;;
    --checkpoint-vit-blocks) CKPT=--checkpoint-vit-blocks; shift ;;
    --out) OUT=${2:?--out needs a value}; shift 2 ;;
    *) echo "gpu_check: unknown argument $1 (see the header of $0)" >&2; exit 2 ;;
  esac
done
case "$STEPS$BATCH" in *[!0-9]*) echo "gpu_check: --steps and --batch-size take whole numbers" >&2; exit 2 ;; esac
[ "$STEPS" -ge 1 ] && [ "$BATCH" -ge 1 ] || { echo "gpu_check: --steps and --batch-size must be ≥ 1" >&2; exit 2; }
BIN=${S2SIM_BIN:-${CARGO_TARGET_DIR:-target}/debug/s2sim}
[ -x "$BIN" ] || { echo "gpu_check: no s2sim binary at $BIN (build with --features torch, or set S2SIM_BIN)" >&2; exit 2; }
DATA=${S2SIM_DATA:-../shared/data}
[ -d "$DATA/commonroad" ] || { echo "gpu_check: no CommonRoad recordings in $DATA/commonroad (set S2SIM_DATA)" >&2; exit 2; }
if [ -z "$OUT" ]; then OUT=$(mktemp -d -t s2sim-gpu-check.XXXXXX); fi
mkdir -p "$OUT"
NEED=$(( STEPS * BATCH + BATCH + 1 ))   # + one scene for the split file's (unused) test side

# Scenes: recordings converted one at a time until there are enough.
SCENES="$OUT/scenes"
rm -rf "$SCENES"; mkdir -p "$SCENES"
for f in "$DATA"/commonroad/*.xml; do
  have=$(find "$SCENES" -name '*.json' | wc -l)
  [ "$have" -ge "$NEED" ] && break
  "$BIN" convert commonroad "$f" --out "$SCENES/$(basename "$f" .xml)" >/dev/null 2>&1 \
    || echo "gpu_check: $f did not convert; skipped" >&2
done
python3 - "$SCENES" "$STEPS" "$BATCH" "$OUT/split.json" <<'PY'
import glob, json, os, sys
scenes, steps, batch, out = sys.argv[1], int(sys.argv[2]), int(sys.argv[3]), sys.argv[4]
files = sorted(glob.glob(os.path.join(scenes, "**", "*.json"), recursive=True))
tokens = []
for f in files:
    with open(f) as fh:
        tokens.append(json.load(fh)["token"])
need = steps * batch + batch
if len(tokens) <= need:
    sys.exit(f"gpu_check: {len(tokens)} scenes converted, {need + 1} needed")
train, val, test = tokens[: steps * batch], tokens[steps * batch : need], tokens[need:]
split = {"schema": "s2sim-split/2", "key": "place", "seed": 0, "val_fraction": 0.0, "test_fraction": 0.0,
         "places": {}, "train_places": [], "val_places": [], "test_places": [],
         "train_tokens": sorted(train), "val_tokens": sorted(val), "test_tokens": sorted(test)}
tmp = out + ".tmp"
with open(tmp, "w") as fh:
    json.dump(split, fh)
os.replace(tmp, out)
PY

# Peak GPU memory of the training process, sampled while it runs.
SMI_LOG="$OUT/nvidia-smi.csv"
: > "$SMI_LOG"
"$BIN" train --planner s2planner --config "$CONFIG" --device "$DEVICE" --scenes "$SCENES" --split "$OUT/split.json" \
  --out "$OUT/model.safetensors" --epochs 1 --batch-size "$BATCH" --stream --precision "$PRECISION" $CKPT \
  --threads "$(nproc)" 2> "$OUT/train.log" &
PID=$!
SMI_PID=""
if command -v nvidia-smi >/dev/null 2>&1 && [ "$DEVICE" != cpu ]; then
  nvidia-smi --query-compute-apps=pid,used_memory --format=csv,noheader,nounits -lms 100 > "$SMI_LOG" 2>/dev/null &
  SMI_PID=$!
fi
set +e
wait "$PID"
RC=$?
set -e
[ -n "$SMI_PID" ] && kill "$SMI_PID" 2>/dev/null || true
if [ "$RC" -ne 0 ]; then
  echo "gpu_check: training failed (exit $RC); its log, $OUT/train.log:" >&2
  tail -n 20 "$OUT/train.log" >&2
  exit 1
fi
PEAK=$(awk -F', *' -v p="$PID" '$1 == p && $2 + 0 > m { m = $2 + 0 } END { if (m > 0) print m " MiB" }' "$SMI_LOG")
if [ -z "$PEAK" ]; then
  if [ "$DEVICE" = cpu ]; then PEAK="n/a (--device cpu)"; else PEAK="n/a (nvidia-smi not found or no sample)"; fi
fi
{
  echo "gpu_check: config $CONFIG, device $DEVICE, precision $PRECISION${CKPT:+, ViT blocks checkpointed}, $STEPS steps × $BATCH scenes"
  grep -E "^train: ([0-9]+ optimiser steps|peak memory)" "$OUT/train.log" | sed -e "s/^train: peak memory/gpu_check: peak host memory (VmHWM)/" -e "s/^train: /gpu_check: /"
  echo "gpu_check: peak GPU memory $PEAK"
} | tee "$OUT/gpu_check.txt"
