"""Prints the README's test-split tables of the protocol run by scripts/planner_table.sh (issue #15).

Usage: [PROTOCOL_SEEDS="0 1 2"] python3 scripts/protocol_table.py S2SIM PROTOCOL_DIR [LEARNED_NAME ...]
  PROTOCOL_DIR holds split.json, <planner>.csv for the baselines and <name>.s<seed>.csv for learned planners.
Means are over the test side's valid rows (3 decimals); a learned planner's cell is mean ± std (sample standard
deviation) over its seeds (the mean alone for one seed). Paired comparisons come from `S2SIM compare BASE NEW --split split.json --side test`.
Only the standard library: the fresh machine has Python 3.11 and nothing else.
"""

import csv
import json
import os
import statistics
import subprocess
import sys

METRICS = [
    "no_at_fault_collisions",
    "drivable_area_compliance",
    "driving_direction_compliance",
    "ego_progress",
    "time_to_collision",
    "comfort",
    "score",
]
BASELINES = ["constant-velocity", "pdm-closed"]
SEEDS = [int(s) for s in os.environ.get("PROTOCOL_SEEDS", "0 1 2").split()]
LABELS = {
    "constant-velocity": "constant velocity",
    "pdm-closed": "PDM-Closed",
    "ego-mlp": "ego-mlp",
    "ego-only": "ego-state-only control (tiny+ego-only)",
    "s2planner": "S²Planner (tiny)",
}


def test_means(path, test):
    sums = [0.0] * len(METRICS)
    n = 0
    with open(path, newline="") as f:
        for row in csv.DictReader(f):
            if row["token"] in test and row["valid"] == "true":
                n += 1
                for i, m in enumerate(METRICS):
                    sums[i] += float(row[m])
    return n, [s / n for s in sums]


def compare(s2sim, base, new, split):
    out = subprocess.run(
        [s2sim, "compare", base, new, "--split", split, "--side", "test"],
        check=True,
        capture_output=True,
        text=True,
    ).stdout
    paired = int(out.split(" ", 1)[0])
    for line in out.splitlines():
        cells = [c.strip() for c in line.split("|")]
        if len(cells) > 8 and cells[1] == "PDMS":
            lo, hi = cells[5].split(" … ")
            return paired, float(cells[2]), float(cells[3]), float(cells[4]), float(lo), float(hi), cells[6], cells[7], cells[8]
    raise SystemExit(f"no PDMS row in `s2sim compare {base} {new}`:\n{out}")


def main():
    s2sim, d = sys.argv[1], sys.argv[2]
    learned = sys.argv[3:]
    split_path = f"{d}/split.json"
    split = json.load(open(split_path))
    test = set(split["test_tokens"])
    print(
        f"Split (`s2sim split --seed 0`): training {len(split['train_tokens'])} scenes from "
        f"{len(split['train_places'])} places, validation {len(split['val_tokens'])} from "
        f"{len(split['val_places'])}, test {len(test)} from {len(split['test_places'])} "
        f"({', '.join(split['test_places'])})."
    )
    for b in BASELINES:
        n, means = test_means(f"{d}/{b}.csv", test)
        print(f"| {LABELS[b]} | {n} | " + " | ".join(f"{m:.3f}" for m in means) + " |")
    for name in learned:
        per_seed = [test_means(f"{d}/{name}.s{s}.csv", test) for s in SEEDS]
        ns = sorted({n for n, _ in per_seed})
        cells = []
        for i in range(len(METRICS)):
            v = [means[i] for _, means in per_seed]
            cells.append(f"{statistics.mean(v):.3f} ± {statistics.stdev(v):.3f}" if len(v) > 1 else f"{v[0]:.3f}")
        seeds = f"seeds {SEEDS[0]}–{SEEDS[-1]}" if len(SEEDS) > 1 else f"seed {SEEDS[0]}"
        label = f"{LABELS.get(name, name)}, {seeds}"
        print(f"| {label} | {'/'.join(map(str, ns))} | " + " | ".join(cells) + " |")
    pairs = [("constant-velocity", name) for name in learned]
    if "ego-only" in learned and "s2planner" in learned:
        pairs.append(("ego-only", "s2planner"))
    for base, new in pairs:
        for s in SEEDS:
            base_csv = f"{d}/{base}.csv" if base in BASELINES else f"{d}/{base}.s{s}.csv"
            paired, b, n, diff, lo, hi, better, worse, tied = compare(s2sim, base_csv, f"{d}/{new}.s{s}.csv", split_path)
            print(
                f"| {LABELS.get(new, new)} − {LABELS.get(base, base)} | {s} | {paired} | {b:.3f} | {n:.3f} | "
                f"{diff:+.3f} | {lo:+.3f} … {hi:+.3f} | {better} / {worse} / {tied} |"
            )


if __name__ == "__main__":
    main()
