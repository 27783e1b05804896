"""Python call overhead of s2sim.score_proposals against the Rust scoring it wraps (BENCHMARKS.md).

Usage: .venv/bin/python scripts/bench_python.py [--threads 1] [--repeat 5]
For N = 1, 64, 1024, 8192 proposals on a shipped scene: the median wall time of the Python call, the median time
the Rust scoring itself took (measured inside the extension), and the overhead share (call − Rust) / call.
"""
import argparse
import os
import time

import numpy as np

import s2sim
from s2sim._s2sim import _score_proposals

ap = argparse.ArgumentParser()
ap.add_argument("--threads", type=int, default=1)
ap.add_argument("--repeat", type=int, default=5)
args = ap.parse_args()
root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
scene = s2sim.load_scene(os.path.join(root, "scenarios", "scenes", "highway_cut_in.json"))
rng = np.random.default_rng(0)
print(f"| N | Python call | Rust scoring | overhead | per proposal |  (threads={args.threads})")
print("|---:|---:|---:|---:|---:|")
for n in (1, 64, 1024, 8192):
    t = np.linspace(0.5, 4.0, 8)
    v = rng.uniform(0, 15, n)[:, None]
    lat = rng.uniform(-3, 3, n)[:, None]
    x, y = v * t, lat * (t / 4) ** 2
    props = np.stack([x, y, np.zeros_like(x)], -1).astype(np.float32)
    calls, rusts = [], []
    for _ in range(args.repeat):
        t0 = time.perf_counter_ns()
        a = np.ascontiguousarray(props, dtype="<f4")
        out, rust_ns = _score_proposals(scene, a, True, 0.5, args.threads)
        _ = {k: np.frombuffer(b, dtype="<f8") for k, b in zip(s2sim.PROPOSAL_METRICS, out)}
        calls.append(time.perf_counter_ns() - t0)
        rusts.append(rust_ns)
    c, r = float(np.median(calls)), float(np.median(rusts))
    print(f"| {n} | {c / 1e6:.2f} ms | {r / 1e6:.2f} ms | {100 * (c - r) / c:.2f} % | {c / n / 1e3:.1f} µs |")
