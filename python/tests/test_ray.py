"""`s2sim.ray`: sharded scoring on Ray equals `s2sim score` byte for byte, survives a killed worker (Ray's retry)
and resumes a failed run (finished shards skipped); without Ray, `import s2sim` works and `s2sim.ray` raises a
clear ImportError.

Without Ray installed the Ray tests skip loudly, except under S2SIM_REQUIRE_PYTHON=1 (.ci/run), where they fail.
Run by tests/python_api.rs with S2SIM_BIN (the CLI) and S2SIM_SHARED (../shared)."""

import json
import os
import re
import shutil
import signal
import subprocess
import sys
import threading
import time

import pytest

import s2sim
from s2sim import _s2sim

try:
    import ray
except ImportError:
    ray = None

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
SCENES = os.path.join(ROOT, "scenarios", "scenes")
BIN = os.environ.get("S2SIM_BIN", os.path.join(ROOT, "target", "release", "s2sim"))
SHARED = os.environ.get("S2SIM_SHARED", os.path.join(os.path.dirname(ROOT), "shared"))
GOLDEN = os.path.join(SHARED, "golden", "navsim-v1.1")
REQUIRE = os.environ.get("S2SIM_REQUIRE_PYTHON") == "1"


@pytest.fixture
def sray():
    """The `s2sim.ray` module; skips loudly without Ray (fails under S2SIM_REQUIRE_PYTHON=1)."""
    if ray is None:
        if REQUIRE:
            pytest.fail("S2SIM_REQUIRE_PYTHON=1 but Ray is not installed in .venv (bash scripts/setup.sh pins it)")
        pytest.skip("!!!!! Ray is not installed: the s2sim.ray tests did not run (bash scripts/setup.sh) !!!!!")
    import s2sim.ray

    return s2sim.ray


@pytest.fixture
def corpus(tmp_path):
    """A small scene folder: 8 golden scenes (or shipped ones), a scene that is invalid, and an empty sub-folder;
    with an empty folder beside it, two paths as the CLI takes them."""
    scenes = tmp_path / "scenes"
    scenes.mkdir()
    if os.path.isdir(GOLDEN):
        names = sorted(n for n in os.listdir(GOLDEN) if n.endswith(".json") and not n.endswith(".expected.json"))
        picked = [os.path.join(GOLDEN, n) for n in names[:: max(1, len(names) // 8)][:8]]
    else:
        picked = [os.path.join(SCENES, n) for n in sorted(os.listdir(SCENES))[:8]]
    for p in picked:
        shutil.copy(p, scenes / os.path.basename(p))
    doc = json.load(open(os.path.join(SCENES, "highway_cut_in.json")))
    doc["ego"]["vx"] = "fast"  # an invalid row whose reason names a file with a comma: a quoted CSV field
    json.dump(doc, open(scenes / "bad, quoted.json", "w"))
    (scenes / "sub").mkdir()
    (tmp_path / "empty").mkdir()
    return [str(scenes), str(tmp_path / "empty")]


def single_process_csv(paths, tmp_path):
    """What `s2sim score PATHS --out F.csv` writes: the CLI when found, else the same library in this process
    rendered by the CLI's CSV code."""
    if os.path.exists(BIN):
        out = tmp_path / "cli.csv"
        r = subprocess.run([BIN, "score", *paths, "--out", str(out)], capture_output=True, timeout=120)
        assert r.returncode in (0, 1), r.stderr.decode()
        return out.read_bytes()
    if REQUIRE:
        pytest.fail(f"S2SIM_REQUIRE_PYTHON=1 but the CLI {BIN} is missing")
    return _s2sim._render(_s2sim._score_paths(list(paths), 1), "csv").encode()


def test_listing_and_splitting_follow_the_cli(sray, corpus):
    inputs = sray.list_inputs(corpus)
    assert [os.path.basename(p) for p, _ in inputs][:2] == sorted(os.listdir(corpus[0]))[:2]
    assert inputs[-1] == (corpus[1], "folder holds no scenario files (*.json, *.mcap)")
    assert [os.fspath(p) for p, _ in _s2sim._list_inputs(corpus)] == [p for p, _ in inputs]
    shards = sray.split(inputs, 4)
    assert len(inputs) == 10 and [len(s) for s in shards] == [3, 3, 2, 2] and sum(shards, []) == inputs
    assert len(sray.split(inputs, 100)) == len(inputs) and sray.split([], 3) == [[]]
    with pytest.raises(ValueError, match="no such file or folder"):
        sray.list_inputs(os.path.join(corpus[0], "missing"))


def test_merged_csv_equals_the_cli_byte_for_byte(sray, corpus, tmp_path):
    want = single_process_csv(corpus, tmp_path)
    assert b"average," in want and b'"' in want  # an invalid row whose reason is quoted
    out = tmp_path / "out"
    # No Ray running: score_folder starts a local one and shuts it down.
    run = sray.score_folder(corpus, out, num_shards=4, num_cpus=2, timeout_s=60)
    assert not ray.is_initialized()
    assert open(run.merged, "rb").read() == want
    assert run.computed == [0, 1, 2, 3] and run.skipped == [] and run.invalid == 2
    assert sorted(os.listdir(out)) == ["merged.csv"] + [sray.shard_name(k, 4) for k in range(4)]
    # Run again: every shard is there, nothing starts, the merge is the same.
    again = sray.score_folder(corpus, out, num_shards=4, timeout_s=60)
    assert again.computed == [] and again.skipped == [0, 1, 2, 3]
    assert open(again.merged, "rb").read() == want
    # A planner instead of the scenes' own candidates, as `--planner`.
    if os.path.exists(BIN):
        r = subprocess.run([BIN, "score", *corpus, "--planner", "constant-velocity"], capture_output=True, timeout=120)
        p = sray.score_folder(corpus, tmp_path / "cv", num_shards=3, num_cpus=2, planner="constant-velocity")
        assert open(p.merged, "rb").read() == r.stdout
    with pytest.raises(ValueError, match="planner"):
        sray.score_folder(corpus, tmp_path / "x", planner="no-such-planner")


@pytest.fixture
def cluster():
    """A local Ray cluster on 127.0.0.1 with 2 CPUs, shut down afterwards."""
    ray.init(num_cpus=2, include_dashboard=False, _node_ip_address="127.0.0.1", log_to_driver=False)
    try:
        yield
    finally:
        ray.shutdown()


def _killer(marker, deadline_s=60):
    """Waits for the victim's PID in `marker`/victim, then SIGKILLs that worker (in a thread of the test)."""
    box = {}

    def watch():
        end = time.monotonic() + deadline_s
        victim = os.path.join(marker, "victim")
        while time.monotonic() < end and not os.path.exists(victim):
            time.sleep(0.02)
        if os.path.exists(victim):
            box["pid"] = int(open(victim).read())
            open(os.path.join(marker, "killed"), "w").close()
            os.kill(box["pid"], signal.SIGKILL)
            os.remove(victim)

    t = threading.Thread(target=watch, daemon=True)
    t.start()
    return t, box


def _hook(marker, victim_shard):
    """Runs at the start of each shard task on its worker: notes the attempt; the first attempt of
    `victim_shard` publishes its PID and waits (at most 60 s) to be killed."""

    def on_start(index):
        import os as _os
        import time as _time

        open(_os.path.join(marker, f"attempt-{index}-{_os.getpid()}"), "w").close()
        if index == victim_shard and not _os.path.exists(_os.path.join(marker, "killed")):
            tmp = _os.path.join(marker, "victim.part")
            with open(tmp, "w") as f:
                f.write(str(_os.getpid()))
            _os.replace(tmp, _os.path.join(marker, "victim"))
            end = _time.monotonic() + 60
            while _time.monotonic() < end:
                _time.sleep(0.05)

    return on_start


def attempts(marker):
    out = {}
    for n in os.listdir(marker):
        if n.startswith("attempt-"):
            _, k, pid = n.split("-")
            out.setdefault(int(k), []).append(int(pid))
    return out


def test_a_killed_worker_is_retried_and_a_failed_run_resumes(sray, corpus, tmp_path, cluster):
    want = single_process_csv(corpus, tmp_path)
    # 1. Retry: shard 1's worker is SIGKILLed mid-task; Ray runs the task again on another worker.
    marker = tmp_path / "m1"
    marker.mkdir()
    watcher, box = _killer(str(marker))
    run = sray.score_folder(corpus, tmp_path / "o1", num_shards=3, max_retries=2, timeout_s=60,
                            _on_shard_start=_hook(str(marker), 1))
    watcher.join(5)
    tries = attempts(str(marker))
    assert "pid" in box and box["pid"] in tries[1] and len(tries[1]) == 2, tries
    assert len(set(tries[1])) == 2 and len(tries[0]) == len(tries[2]) == 1
    assert run.computed == [0, 1, 2] and open(run.merged, "rb").read() == want
    assert ray.is_initialized()  # a Ray it did not start is left running

    # 2. Resume: without retries the killed shard fails the run; the finished shards are kept, and a rerun computes
    # only the missing one.
    marker = tmp_path / "m2"
    marker.mkdir()
    out = tmp_path / "o2"
    watcher, box = _killer(str(marker))
    with pytest.raises(RuntimeError, match=r"1 of 3 shards failed.*shard 2.*run again to resume"):
        sray.score_folder(corpus, out, num_shards=3, max_retries=0, timeout_s=60,
                          _on_shard_start=_hook(str(marker), 2))
    watcher.join(5)
    assert "pid" in box
    assert sorted(os.listdir(out)) == [sray.shard_name(0, 3), sray.shard_name(1, 3)]
    marker2 = tmp_path / "m3"
    marker2.mkdir()
    again = sray.score_folder(corpus, out, num_shards=3, max_retries=0, timeout_s=60,
                              _on_shard_start=_hook(str(marker2), -1))
    assert again.computed == [2] and again.skipped == [0, 1] and list(attempts(str(marker2))) == [2]
    assert open(again.merged, "rb").read() == want
    # No temp files left behind by the killed attempts or the writes.
    assert not [n for n in os.listdir(out) if n.endswith(".tmp")]

    # 3. `address=`: another driver process connects to this cluster, scores, and disconnects (the cluster stays).
    code = (
        "import sys, s2sim.ray\n"
        "run = s2sim.ray.score_folder(sys.argv[3:], sys.argv[2], num_shards=2, address=sys.argv[1], timeout_s=60)\n"
        "print(run.merged)\n"
    )
    gcs = ray.get_runtime_context().gcs_address
    r = subprocess.run([sys.executable, "-c", code, gcs, str(tmp_path / "o3"), *corpus], capture_output=True,
                       text=True, timeout=90)
    assert r.returncode == 0, r.stderr
    assert open(r.stdout.strip().splitlines()[-1], "rb").read() == want
    assert ray.get(ray.remote(lambda: 1).remote(), timeout=30) == 1


def test_without_ray_import_s2sim_works_and_s2sim_ray_says_how_to_install_it():
    code = (
        "import sys; sys.modules['ray'] = None\n"  # hides Ray: `import ray` raises ImportError
        "import s2sim\n"
        "assert 'ray' not in sys.modules or sys.modules['ray'] is None\n"
        "s2sim.score(sys.argv[1])\n"
        "try:\n"
        "    import s2sim.ray\n"
        "except ImportError as e:\n"
        "    print('ImportError:', e)\n"
        "else:\n"
        "    raise SystemExit('s2sim.ray imported without Ray')\n"
    )
    r = subprocess.run([sys.executable, "-c", code, os.path.join(SCENES, "highway_cut_in.json")],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    pin = re.search(r'^RAY_VERSION="([^"]+)"', open(os.path.join(ROOT, "scripts", "setup.sh")).read(), re.M).group(1)
    assert f"pip install ray=={pin}" in r.stdout, r.stdout
    src = open(os.path.join(os.path.dirname(s2sim.__file__), "ray.py")).read()
    assert f'RAY_VERSION = "{pin}"' in src  # the module names the version setup.sh pins
