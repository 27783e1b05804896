#!/usr/bin/env python3
"""Ray scale-out of `s2sim.ray.score_folder`: 1 vs 2 (or more) local Ray workers on the same input, against the
in-process `s2sim.score` (the CLI's pipeline) on as many threads, and Ray's per-task overhead (BENCHMARKS.md).

    .venv/bin/python scripts/bench_ray.py                     # ../shared/golden/navsim-v1.1 x 8 (or scenes x 100)
    .venv/bin/python scripts/bench_ray.py --input D --repeat 1 --workers 1 2 4 --shards 32

The input is `--repeat` hard-linked copies of the input folder's scene files (one sub-folder each). Every merged
CSV is checked byte for byte against the in-process scoring rendered by the CLI's CSV code. Ray start-up
(`ray.init`) is timed apart; a run's wall time is `score_folder` with the Ray instance already up (listing, tasks,
shard files, merge). `--wait-load L` first waits (at most 15 min) for the 1-minute load average to drop below L.
"""

import argparse
import os
import shutil
import statistics
import sys
import tempfile
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def load1():
    return os.getloadavg()[0]


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    golden = os.path.join(os.path.dirname(ROOT), "shared", "golden", "navsim-v1.1")
    have_golden = os.path.isdir(golden)
    ap.add_argument("--input", default=golden if have_golden else os.path.join(ROOT, "scenarios", "scenes"))
    ap.add_argument("--repeat", type=int, default=8 if have_golden else 100)
    ap.add_argument("--workers", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--shards", type=int, default=16)
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--wait-load", type=float, default=None)
    args = ap.parse_args()

    if args.wait_load is not None:
        end = time.monotonic() + 15 * 60
        while load1() >= args.wait_load and time.monotonic() < end:
            time.sleep(10)
        if load1() >= args.wait_load:
            print(f"note: load average still {load1():.2f} after 15 min; measuring anyway", file=sys.stderr)
    start_load = os.getloadavg()

    import ray

    import s2sim
    import s2sim.ray as sray
    from s2sim import _s2sim

    tmp = tempfile.mkdtemp(prefix="s2sim-bench-ray-")
    try:
        files = [p for p, err in sray.list_inputs(args.input) if err is None]
        data = os.path.join(tmp, "in")
        for r in range(args.repeat):
            d = os.path.join(data, f"r{r:03d}")
            os.makedirs(d)
            for p in files:
                os.link(p, os.path.join(d, os.path.basename(p)))
        n = len(sray.list_inputs(data))
        single = os.path.join(tmp, "single")
        os.makedirs(single)
        for p in files:
            os.link(p, os.path.join(single, os.path.basename(p)))
        n_single = len(files)

        rows = {}
        # In-process baseline: the CLI's pipeline on `w` rayon threads.
        want = None
        for w in args.workers:
            times = []
            for _ in range(args.runs):
                t = time.perf_counter()
                got = _s2sim._render(_s2sim._score_paths([data], w), "csv")
                times.append(time.perf_counter() - t)
                assert want is None or got == want, "in-process output depends on the thread count"
                want = got
            rows[("in-process", w)] = times

        inits, overhead = {}, None
        for w in args.workers:
            t = time.perf_counter()
            ray.init(num_cpus=w, include_dashboard=False, log_to_driver=False)
            inits[w] = time.perf_counter() - t
            try:
                # Warm-up: the workers import s2sim once.
                sray.score_folder(single, os.path.join(tmp, f"warm{w}"), num_shards=w)
                times = []
                for k in range(args.runs):
                    out = os.path.join(tmp, f"ray{w}-{k}")
                    t = time.perf_counter()
                    run = sray.score_folder(data, out, num_shards=args.shards)
                    times.append(time.perf_counter() - t)
                    assert open(run.merged).read() == want, "merged CSV differs from the in-process scoring"
                    shutil.rmtree(out)
                rows[("ray", w)] = times
                if w == 1:
                    # Per-task overhead: the single copy as 1 task vs one task per file, on one worker.
                    one, many = [], []
                    for k in range(args.runs):
                        for shards, acc in ((1, one), (n_single, many)):
                            out = os.path.join(tmp, f"ovh{shards}-{k}")
                            t = time.perf_counter()
                            sray.score_folder(single, out, num_shards=shards)
                            acc.append(time.perf_counter() - t)
                            shutil.rmtree(out)
                    overhead = (min(one), min(many), (min(many) - min(one)) / (n_single - 1))
            finally:
                ray.shutdown()

        print(f"input: {args.input} x {args.repeat} = {n} scene files; {args.shards} shards; "
              f"load average at start {start_load[0]:.2f} / {start_load[1]:.2f} / {start_load[2]:.2f}, "
              f"at end {os.getloadavg()[0]:.2f}; Ray {ray.__version__}, s2sim {s2sim.__version__}")
        print()
        print(f"| run | workers | wall s (median of {args.runs}) | scenes/s | speed-up vs 1 worker "
              "| throughput vs in-process, same workers |")
        print("|---|---:|---:|---:|---:|---:|")
        for kind in ("in-process", "ray"):
            base = statistics.median(rows[(kind, args.workers[0])])
            for w in args.workers:
                m = statistics.median(rows[(kind, w)])
                ref = statistics.median(rows[("in-process", w)])
                print(f"| {kind} | {w} | {m:.2f} | {n / m:.0f} | {base / m:.2f}x | {ref / m:.2f} |")
        print()
        print("ray.init: " + ", ".join(f"{w} worker(s) {s:.1f} s" for w, s in inits.items()))
        if overhead:
            print(f"per-task overhead (1 worker, {n_single} files): 1 task {overhead[0]:.3f} s, {n_single} tasks "
                  f"{overhead[1]:.3f} s: {overhead[2] * 1000:.1f} ms per extra task")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
