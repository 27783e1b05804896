"""The Python API against the CLI: same rows on the golden corpus, score_proposals equal to scoring the same
trajectories as candidates, errors as exceptions, results independent of the thread count.

Run by tests/python_api.rs (the README's test command) with S2SIM_BIN (the CLI) and S2SIM_SHARED (../shared)."""

import json
import math
import os
import subprocess
import tempfile

import numpy as np
import pytest

import s2sim

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
SCENES = os.path.join(ROOT, "scenarios", "scenes")
BIN = os.environ.get("S2SIM_BIN", os.path.join(ROOT, "target", "release", "s2sim"))
SHARED = os.environ.get("S2SIM_SHARED", os.path.join(os.path.dirname(ROOT), "shared"))
GOLDEN = os.path.join(SHARED, "golden", "navsim-v1.1")


def cli_rows(*args):
    out = subprocess.run([BIN, "score", *args, "--format", "json"], capture_output=True, check=False)
    assert out.returncode in (0, 1), out.stderr.decode()
    return json.loads(out.stdout)["rows"]


def same(a, b):
    return (math.isnan(a) and math.isnan(b)) or a == b


@pytest.mark.skipif(not os.path.isdir(GOLDEN), reason="../shared/golden/navsim-v1.1 is missing")
def test_score_reproduces_the_cli_on_the_golden_corpus():
    rows = cli_rows(GOLDEN, "--threads", "2")
    got = s2sim.score(GOLDEN, threads=2)
    assert list(got["token"]) == [r["token"] for r in rows]
    assert list(got["candidate"]) == [r["candidate"] for r in rows]
    assert list(got["valid"]) == [r["valid"] for r in rows]
    for name in s2sim.METRICS:
        want = [r[name] if r[name] is not None else float("nan") for r in rows]
        assert all(same(a, b) for a, b in zip(got[name], want)), name


def proposals(n=24, seed=0):
    rng = np.random.default_rng(seed)
    t = np.linspace(0.5, 4.0, 8)
    v = rng.uniform(0, 15, n)[:, None]
    lat = rng.uniform(-3, 3, n)[:, None]
    x, y = v * t, lat * (t / 4) ** 2
    h = np.arctan2(np.gradient(y, axis=1), np.gradient(x, axis=1) + 1e-9)
    return np.stack([x, y, h], -1)


@pytest.mark.parametrize("dtype", [np.float64, np.float32])
def test_score_proposals_equals_scoring_them_as_candidates(dtype):
    path = os.path.join(SCENES, "highway_cut_in.json")
    scene = s2sim.load_scene(path)
    props = proposals().astype(dtype)
    got = s2sim.score_proposals(scene, props)
    doc = json.load(open(path))
    doc["candidates"] = [
        {"name": f"p{i}", "interval_length": 0.5, "poses": p.astype(np.float64).tolist(), "float32": dtype == np.float32}
        for i, p in enumerate(props)
    ]
    with tempfile.TemporaryDirectory() as d:
        f = os.path.join(d, "scene.json")
        json.dump(doc, open(f, "w"))
        want = s2sim.score(f)
        rows = cli_rows(f)
    assert want["valid"].all() and len(rows) == len(props)
    pairs = [("nc", "no_at_fault_collisions"), ("dac", "drivable_area_compliance"), ("ddc", "driving_direction_compliance"),
             ("ep", "ego_progress"), ("ttc", "time_to_collision"), ("comfort", "comfort"), ("pdms", "score")]
    for ours, theirs in pairs:
        assert np.array_equal(got[ours], want[theirs]), ours
        assert np.array_equal(got[ours], np.array([r[theirs] for r in rows])), ours
    assert got["raw_progress_m"].shape == (len(props),) and np.isfinite(got["raw_progress_m"]).all()


def test_proposals_are_read_in_place_from_any_numpy_layout():
    scene = s2sim.load_scene(os.path.join(SCENES, "highway_cut_in.json"))
    props = proposals(16, seed=3)
    want = s2sim.score_proposals(scene, props)
    with tempfile.TemporaryDirectory() as d:
        # A memory-mapped, read-only .npy is scored in place (the extension reads numpy's buffer, not a copy).
        f = os.path.join(d, "vocab.npy")
        np.save(f, props)
        mapped = np.load(f, mmap_mode="r")
        got = s2sim.score_proposals(scene, mapped)
        del mapped
    for k in s2sim.PROPOSAL_METRICS:
        assert got[k].tobytes() == want[k].tobytes(), k
    # A strided view, a big-endian copy and a misaligned buffer give the same numbers.
    wide = np.zeros((16, 8, 6))
    wide[:, :, ::2] = props
    big = props.astype(">f8")
    raw = np.zeros(props.nbytes + 1, dtype=np.uint8)
    misaligned = raw[1:].view("<f8").reshape(props.shape)
    misaligned[...] = props
    for variant in (wide[:, :, ::2], big, misaligned):
        got = s2sim.score_proposals(scene, variant)
        for k in s2sim.PROPOSAL_METRICS:
            assert got[k].tobytes() == want[k].tobytes(), k
    # The extension only reads numpy arrays of the stated layout: anything else is an error, never a raw read.
    from s2sim._s2sim import _score_proposals

    class Fake:
        __array_interface__ = {"data": (8, True), "shape": (1, 8, 3), "strides": None, "typestr": "<f8", "version": 3}

    with pytest.raises(ValueError, match="numpy.ndarray"):
        _score_proposals(scene, Fake(), False)
    with pytest.raises(ValueError, match="dtype"):
        _score_proposals(scene, props.astype("<f4"), False)
    with pytest.raises(ValueError, match="C-contiguous"):
        _score_proposals(scene, wide[:, :, ::2], False)
    with pytest.raises(ValueError, match="shape"):
        _score_proposals(scene, np.zeros((2, 8, 2)), False)


def test_results_do_not_depend_on_the_thread_count():
    scene = s2sim.load_scene(os.path.join(SCENES, "urban_cone_row.json"))
    props = proposals(64, seed=1)
    a = s2sim.score_proposals(scene, props, threads=1)
    b = s2sim.score_proposals(scene, props, threads=2)
    for k in s2sim.PROPOSAL_METRICS:
        assert a[k].tobytes() == b[k].tobytes(), k
    r1, r2 = s2sim.score(SCENES, threads=1), s2sim.score(SCENES, threads=2)
    for k in s2sim.METRICS:
        assert r1[k].tobytes() == r2[k].tobytes(), k


def test_bad_input_raises_with_the_clis_messages():
    with pytest.raises(ValueError, match="no such file or folder"):
        s2sim.score(os.path.join(SCENES, "missing.json"))
    with pytest.raises(ValueError, match="unknown planner|planner"):
        s2sim.score(SCENES, planner="no-such-planner")
    scene = s2sim.load_scene(os.path.join(SCENES, "highway_cut_in.json"))
    with pytest.raises(ValueError, match=r"expected \(N, 8, 3\)"):
        s2sim.score_proposals(scene, np.zeros((4, 7, 3)))
    bad = proposals(3)
    bad[1, 2, 0] = np.nan
    with pytest.raises(ValueError, match=r"proposals\[1\]"):
        s2sim.score_proposals(scene, bad)
    doc = json.load(open(os.path.join(SCENES, "highway_cut_in.json")))
    doc["ego"]["vx"] = "fast"
    with tempfile.TemporaryDirectory() as d:
        f = os.path.join(d, "bad.json")
        json.dump(doc, open(f, "w"))
        with pytest.raises(ValueError, match=r"bad\.json.*ego\.vx"):
            s2sim.load_scene(f)
        # In a batch the bad file is an invalid row naming file and field, as in the CLI.
        r = s2sim.score(d)
        assert not r["valid"][0] and "ego.vx" in r["error"][0]


def test_scenes_expose_what_a_planner_may_see():
    scene = s2sim.load_scene(os.path.join(SCENES, "highway_cut_in.json"))
    assert scene.token == "highway_cut_in"
    assert set(scene.ego) >= {"x", "y", "heading", "vx", "vy", "ax", "ay"}
    assert len(scene.ego_history) == 4 and scene.driving_command == "straight"
    assert scene.agents_now and scene.candidates
    scenes = s2sim.load_scenes([SCENES])
    assert len(scenes) == 13
    r = s2sim.score(scenes)
    assert r["valid"].all() and len(r["token"]) == sum(len(s.candidates) for s in scenes)
