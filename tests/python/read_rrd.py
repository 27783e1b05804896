#!/usr/bin/env python3
"""Independent reader of s2sim recordings (Rerun .rrd), used by tests/viewer.rs.

Reads FILE.rrd with the Python rerun-sdk (`rerun.experimental.RrdReader`, rerun-sdk 0.36.3) and prints one JSON
object on stdout:

    {"rerun_sdk": "0.36.3",
     "recordings": N, "blueprints": N,
     "timelines": ["log_time", "sim_time", "step"],
     "steps": [0, 1, ...],                      # every value of the `step` timeline, sorted
     "entities": {"/scenes/<token>/...": {"rows": N, "static": bool, "components": [...],
                                          "steps": [...], "sim_time_s": [...], "labels": [...]}}}

`labels` is filled for entities with at most 64 rows (markers), from any `*:labels` column.
Usage: read_rrd.py FILE.rrd
"""
import json
import sys

import rerun
from rerun.experimental import RrdReader  # rerun-sdk 0.41+: rerun.chunk.RrdReader


def main(path: str) -> None:
    reader = RrdReader(path)
    entities: dict = {}
    timelines: set = set()
    steps: set = set()
    for chunk in reader.stream().to_chunks():
        e = entities.setdefault(
            chunk.entity_path,
            {"rows": 0, "static": True, "components": set(), "steps": set(), "sim_time_s": set(), "labels": []},
        )
        batch = chunk.to_record_batch()
        e["rows"] += chunk.num_rows
        e["static"] = e["static"] and bool(chunk.is_static)
        timelines.update(chunk.timeline_names)
        names = batch.schema.names
        e["components"].update(n for n in names if ":" in n)
        if "step" in names:
            vals = [v for v in batch.column("step").to_pylist() if v is not None]
            e["steps"].update(vals)
            steps.update(vals)
        if "sim_time" in names:
            e["sim_time_s"].update(
                round(v.total_seconds(), 6) for v in batch.column("sim_time").to_pylist() if v is not None
            )
        if e["rows"] <= 64:
            for n in names:
                if n.endswith(":labels"):
                    for row in batch.column(n).to_pylist():
                        e["labels"].extend(row or [])
    out = {
        "rerun_sdk": rerun.__version__,
        "recordings": len(list(reader.recordings())),
        "blueprints": len(list(reader.blueprints())),
        "timelines": sorted(timelines),
        "steps": sorted(steps),
        "entities": {
            p: {**e, "components": sorted(e["components"]), "steps": sorted(e["steps"]), "sim_time_s": sorted(e["sim_time_s"])}
            for p, e in sorted(entities.items())
        },
    }
    json.dump(out, sys.stdout, indent=1)
    sys.stdout.write("\n")


if __name__ == "__main__":
    if len(sys.argv) != 2:
        sys.exit("usage: read_rrd.py FILE.rrd")
    main(sys.argv[1])
