#!/usr/bin/env bash
# Regenerates every planner score of the README, from scratch, writing its scenes, splits, checkpoints and CSVs to
# WORK_DIR (a temporary folder when none is given). Two parts:
#
# 1. The non-learned planners (constant-velocity, log-replay, pdm-closed) and ego-mlp (seed 0) on the 333 scenes
#    converted from the 7 logs the first tables were made on (both AV2 logs and the five CommonRoad files below,
#    `convert commonroad --keep-off-map-egos`), then `prepare --cache` and `score --planner NAME --cache`; each row
#    as the README's Markdown (means over valid rows, 3 decimals).
# 2. The protocol of issue #15 (with `--features torch`): every recording of $SHARED/data (all CommonRoad files,
#    both AV2 logs) converted with the default filters, split three ways by place (`s2sim split --seed 0`: 20 %
#    validation, 20 % test, a CommonRoad map section or an AV2 log on one side only), the learned planners —
#    ego-mlp, the ego-state-only control (`--config tiny+ego-only`: S²Planner's decoder and training without the
#    image branch) and S²Planner tiny — trained on the training side for seeds 0–2 with selection on validation,
#    and every number reported on the test side only (scripts/protocol_table.py: means, mean ± std over seeds,
#    paired 95 % intervals from `s2sim compare --split split.json --side test`).
#
# The whole run takes ≈ 45 min on 2 cores (BENCHMARKS.md), most of it the 3 × 2 trainings of the S²Planner decoder
# on ≈ 1,060 scenes. tests/first_hour.rs runs it reduced (PROTOCOL_SEEDS=0 PROTOCOL_EPOCHS=1) and checks that the
# README holds every row that does not depend on the learned planners' training (part 1, the split, the protocol's
# baselines); with S2SIM_FULL_PROTOCOL=1 it runs it whole and checks every row.
#
# Usage: bash scripts/planner_table.sh [WORK_DIR]
#   S2SIM=BINARY          the s2sim to run (default: `cargo build --release`, then target/release/s2sim)
#   SHARED=DIR            the shared folder (default ../shared)
#   PROTOCOL_SEEDS="0 1 2" the seeds of the protocol's learned planners
#   PROTOCOL_EPOCHS=N     train S²Planner and the ego-state-only control for N epochs (default: the configuration's)
set -euo pipefail
cd "$(dirname "$0")/.."
if [ -z "${S2SIM:-}" ]; then
  cargo build --release --locked --quiet
  S2SIM="${CARGO_TARGET_DIR:-target}/release/s2sim"
fi
SHARED="${SHARED:-../shared}"
WORK="${1:-}"
if [ -z "$WORK" ]; then
  WORK="$(mktemp -d)"
  trap 'rm -rf "$WORK"' EXIT
fi
mkdir -p "$WORK"
av2=("$SHARED"/data/av2/*/)
cr=()
for f in USA_Lanker-2_1_T-1 USA_Lanker-2_3_T-1 USA_Peach-2_1_T-1 USA_US101-4_1_T-1 USA_US101-5_1_T-1; do
  cr+=("$SHARED/data/commonroad/$f.xml")
done

"$S2SIM" convert av2 "${av2[@]}" --out "$WORK/d333/av2" 2>/dev/null
"$S2SIM" convert commonroad "${cr[@]}" --out "$WORK/d333/commonroad" --keep-off-map-egos 2>/dev/null

# The `average` row (last line) of a score CSV: NC DAC DDC EP TTC C PDMS with 3 decimals, and the scene count.
average() {
  tail -n 1 "$1" | awk -F, '{ split($3, v, "/"); printf "%d %.3f %.3f %.3f %.3f %.3f %.3f %.3f\n", v[2], $4, $5, $6, $7, $8, $9, $10 }'
}

# Trains a torch planner (`train ARGS... --seed S --out F`); 0 if it trained, 3 when this s2sim has no torch.
train_torch() {
  local status=0
  "$S2SIM" train "$@" 2>"$WORK/train.err" || status=$?
  if [ "$status" -eq 0 ]; then
    return 0
  elif grep -q "torch" "$WORK/train.err"; then
    return 3
  fi
  cat "$WORK/train.err" >&2
  exit "$status"
}

no_torch=0
"$S2SIM" prepare "$WORK/d333" --cache "$WORK/d333.cache" 2>/dev/null
for planner in constant-velocity log-replay pdm-closed; do
  # Exit status 1 (some invalid rows) still gives a complete file; anything else stops the script.
  "$S2SIM" score "$WORK/d333" --planner "$planner" --cache "$WORK/d333.cache" --out "$WORK/d333.$planner.csv" 2>/dev/null \
    || [ $? -eq 1 ]
  read -r n nc dac ddc ep ttc c pdms < <(average "$WORK/d333.$planner.csv")
  echo "| $planner | $nc | $dac | $ddc | $ep | $ttc | $c | $pdms |"
done
status=0
train_torch --scenes "$WORK/d333" --out "$WORK/ego_mlp.s0.safetensors" --seed 0 || status=$?
if [ "$status" -eq 3 ]; then
  echo "planner_table: no ego-mlp or s2planner rows: this s2sim was built without --features torch" >&2
  no_torch=1
else
  "$S2SIM" score "$WORK/d333" --planner ego-mlp --checkpoint "$WORK/ego_mlp.s0.safetensors" \
    --cache "$WORK/d333.cache" --out "$WORK/d333.ego-mlp.s0.csv" 2>/dev/null || [ $? -eq 1 ]
  read -r n nc dac ddc ep ttc c pdms < <(average "$WORK/d333.ego-mlp.s0.csv")
  echo "| ego-mlp | $nc | $dac | $ddc | $ep | $ttc | $c | $pdms |"
fi

# 2. The protocol: all recordings, a place-disjoint three-way split, numbers on the test side only.
P="$WORK/protocol"
mkdir -p "$P"
# Exit status 1: some recording gave no scene (e.g. no car tracked for 5.5 s); it is listed in convert.err and the
# others are converted.
"$S2SIM" convert av2 "${av2[@]}" --out "$P/scenes/av2" 2>"$P/convert.err" || [ $? -eq 1 ]
"$S2SIM" convert commonroad "$SHARED"/data/commonroad/*.xml --out "$P/scenes/commonroad" 2>>"$P/convert.err" \
  || [ $? -eq 1 ]
"$S2SIM" split "$P/scenes" --out "$P/split.json" --seed 0 2>"$P/split.txt"
# Only the test side is scored: its scene files, listed from the split (converted files are named TOKEN.json).
mapfile -t test_files < <(python3 -c '
import json, os, sys
test = set(json.load(open(sys.argv[1]))["test_tokens"])
for root, _, files in os.walk(sys.argv[2]):
    for f in sorted(files):
        if f.endswith(".json") and f[:-5] in test:
            print(os.path.join(root, f))
' "$P/split.json" "$P/scenes" | sort)
"$S2SIM" prepare "${test_files[@]}" --cache "$P/cache" 2>/dev/null
for planner in constant-velocity pdm-closed; do
  "$S2SIM" score "${test_files[@]}" --planner "$planner" --cache "$P/cache" --out "$P/$planner.csv" 2>/dev/null \
    || [ $? -eq 1 ]
done
seeds=(${PROTOCOL_SEEDS:-0 1 2})
epochs=()
[ -n "${PROTOCOL_EPOCHS:-}" ] && epochs=(--epochs "$PROTOCOL_EPOCHS")
learned=()
if [ "$no_torch" = 0 ]; then
  learned=(ego-mlp ego-only s2planner)
  for seed in "${seeds[@]}"; do
    train_torch --scenes "$P/scenes" --split "$P/split.json" --out "$P/ego-mlp.s$seed.safetensors" --seed "$seed"
    "$S2SIM" score "${test_files[@]}" --planner ego-mlp --checkpoint "$P/ego-mlp.s$seed.safetensors" \
      --cache "$P/cache" --out "$P/ego-mlp.s$seed.csv" 2>/dev/null || [ $? -eq 1 ]
    for model in ego-only s2planner; do
      config=tiny
      [ "$model" = ego-only ] && config=tiny+ego-only
      train_torch --planner s2planner --config "$config" --scenes "$P/scenes" --split "$P/split.json" \
        --out "$P/$model.s$seed.safetensors" --seed "$seed" --threads 2 "${epochs[@]+"${epochs[@]}"}"
      "$S2SIM" score "${test_files[@]}" --planner s2planner --checkpoint "$P/$model.s$seed.safetensors" \
        --cache "$P/cache" --out "$P/$model.s$seed.csv" 2>/dev/null || [ $? -eq 1 ]
    done
  done
fi
PROTOCOL_SEEDS="${seeds[*]}" python3 scripts/protocol_table.py "$S2SIM" "$P" "${learned[@]+"${learned[@]}"}"
