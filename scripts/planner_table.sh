#!/usr/bin/env bash
# Regenerates the README's rows for the non-learned planners (constant-velocity, log-replay, pdm-closed) on the
# scenes converted from the 7 logs of ../shared/data the README's tables were made on (both AV2 logs and the five
# CommonRoad files below; ../shared/data/commonroad now holds more), exactly as the README describes the runs:
#   333 scenes: `convert av2`, `convert commonroad --keep-off-map-egos` (the ego-mlp table);
#   317 scenes: `convert av2`, `convert commonroad` with the default filter (the S²Planner table);
# then `prepare --cache` and `score --planner NAME --cache`, and prints each row as the README's Markdown
# (means over valid rows, 3 decimals). tests/first_hour.rs runs it and checks that the README holds every row.
#
# Usage: bash scripts/planner_table.sh [WORK_DIR]
#   S2SIM=BINARY   the s2sim to run (default: `cargo build --release`, then target/release/s2sim)
#   SHARED=DIR     the shared folder (default ../shared)
# With `--features torch` it also trains ego-mlp (seeds 0–2, the 333 scenes) and s2planner tiny (seeds 0–2, the 317
# scenes, ~1 min each on 2 threads) and prints their rows and each seed's held-out comparison against constant velocity
# (`s2sim compare cv.csv new.csv --split F.split.json`), so every planner score the README states comes from here.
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
mkdir -p "$WORK/d317"
cp -r "$WORK/d333/av2" "$WORK/d317/av2"
"$S2SIM" convert commonroad "${cr[@]}" --out "$WORK/d317/commonroad" 2>/dev/null

# The `average` row (last line) of a score CSV: NC DAC DDC EP TTC C PDMS with 3 decimals, and the scene count.
average() {
  tail -n 1 "$1" | awk -F, '{ split($3, v, "/"); printf "%d %.3f %.3f %.3f %.3f %.3f %.3f %.3f\n", v[2], $4, $5, $6, $7, $8, $9, $10 }'
}

# One row of a held-out table from `s2sim compare BASE NEW --split SPLIT` (validation side, 10 000 resamples):
# | seed | scenes (logs) | base PDMS | new PDMS | new - base | 95 % CI | better / worse / tied |
heldout_row() {
  local seed=$1 base=$2 new=$3 split=$4 out logs
  out="$("$S2SIM" compare "$base" "$new" --split "$split")"
  logs="$(python3 -c 'import json,sys; print(len(json.load(open(sys.argv[1]))["val_logs"]))' "$split")"
  printf '%s\n' "$out" | awk -F'|' -v seed="$seed" -v logs="$logs" '
    NR == 1 { n = $0; sub(/ .*/, "", n) }
    $2 == " PDMS " {
      split($6, ci, " … ")
      printf "| %s | %d (%d) | %.3f | %.3f | %+.3f | %+.3f … %+.3f | %d / %d / %d |\n", seed, n, logs, $3, $4, $5, ci[1], ci[2], $7, $8, $9
    }'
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
for set in d333 d317; do
  "$S2SIM" prepare "$WORK/$set" --cache "$WORK/$set.cache" 2>/dev/null
  for planner in constant-velocity log-replay pdm-closed; do
    # Exit status 1 (some invalid rows) still gives a complete file; anything else stops the script.
    "$S2SIM" score "$WORK/$set" --planner "$planner" --cache "$WORK/$set.cache" --out "$WORK/$set.$planner.csv" 2>/dev/null \
      || [ $? -eq 1 ]
    read -r n nc dac ddc ep ttc c pdms < <(average "$WORK/$set.$planner.csv")
    if [ "$set" = d333 ]; then
      echo "| $planner | $nc | $dac | $ddc | $ep | $ttc | $c | $pdms |"
    else
      echo "| $planner | all $n | $nc | $dac | $ddc | $ep | $ttc | $c | $pdms |"
    fi
  done
  heldout=()
  for seed in 0 1 2; do
    [ "$no_torch" = 1 ] && break
    if [ "$set" = d333 ]; then
      # ego-mlp: the all-scene row for seed 0, the held-out comparison for each seed.
      status=0
      train_torch --scenes "$WORK/d333" --out "$WORK/ego_mlp.s$seed.safetensors" --seed "$seed" || status=$?
      if [ "$status" -eq 3 ]; then
        echo "planner_table: no ego-mlp or s2planner rows: this s2sim was built without --features torch" >&2
        no_torch=1
        break
      fi
      csv="$WORK/d333.ego-mlp.s$seed.csv"
      "$S2SIM" score "$WORK/d333" --planner ego-mlp --checkpoint "$WORK/ego_mlp.s$seed.safetensors" \
        --cache "$WORK/d333.cache" --out "$csv" 2>/dev/null || [ $? -eq 1 ]
      if [ "$seed" = 0 ]; then
        read -r n nc dac ddc ep ttc c pdms < <(average "$csv")
        echo "| ego-mlp | $nc | $dac | $ddc | $ep | $ttc | $c | $pdms |"
      fi
      heldout+=("$(heldout_row "$seed" "$WORK/d333.constant-velocity.csv" "$csv" "$WORK/ego_mlp.s$seed.split.json")")
    else
      # s2planner, tiny configuration, from scratch on 2 threads: a row per seed and its held-out comparison.
      train_torch --planner s2planner --config tiny --scenes "$WORK/d317" --out "$WORK/s2p.s$seed.safetensors" \
        --seed "$seed" --threads 2
      csv="$WORK/d317.s2planner.s$seed.csv"
      "$S2SIM" score "$WORK/d317" --planner s2planner --checkpoint "$WORK/s2p.s$seed.safetensors" \
        --cache "$WORK/d317.cache" --out "$csv" 2>/dev/null || [ $? -eq 1 ]
      read -r n nc dac ddc ep ttc c pdms < <(average "$csv")
      echo "| s2planner (tiny, seed $seed) | all $n | $nc | $dac | $ddc | $ep | $ttc | $c | $pdms |"
      heldout+=("$(heldout_row "$seed" "$WORK/d317.constant-velocity.csv" "$csv" "$WORK/s2p.s$seed.split.json")")
    fi
  done
  for row in "${heldout[@]+"${heldout[@]}"}"; do
    echo "$row"
  done
done
