"""`s2sim score` on a Ray cluster: the scene files split into shards, one Ray task per shard, one merged CSV.

::

    import s2sim.ray
    run = s2sim.ray.score_folder("D", "out/", num_shards=64)                    # a local Ray instance
    run = s2sim.ray.score_folder("D", "out/", address="ray://head:10001")     # or a running cluster
    open(run.merged).read() == open("cli.csv").read()                          # `s2sim score D --out cli.csv`

The files are listed as `s2sim score D` lists them (the library's own listing, same files, same order) and split
into `num_shards` contiguous shards. Each Ray task scores its shard with the same library as the CLI and writes
`out_dir/shard-KKKKK-of-NNNNN.json` atomically (a temp name in `out_dir`, then `os.replace`); a task whose worker
dies is retried (`max_retries`), and a run started again skips the shards whose file is already there (resume).
The shards are then merged into `out_dir/merged.csv` (atomically too), rendered by the CLI's own CSV code: byte for
byte what `s2sim score D --out F.csv` writes, rows, header and `average` row.

Ray is optional: `import s2sim` works without it; importing `s2sim.ray` without it raises `ImportError` naming
`pip install ray==RAY_VERSION`. On a cluster of several machines every node needs this `s2sim` package and Ray at
the driver's versions, and `out_dir` and the scene paths must be on storage every node sees at the same path
(relative paths are taken from the driver's working directory).
"""

from __future__ import annotations

import dataclasses
import json
import os
import time
import uuid
from typing import Callable, List, Optional, Sequence, Tuple, Union

#: The Ray version `scripts/setup.sh` pins and the tests run with.
RAY_VERSION = "2.61.0"

try:
    import ray as _ray
except ImportError as e:  # pragma: no cover - exercised by a subprocess in the tests
    raise ImportError(
        f"s2sim.ray needs Ray, which is not installed: pip install ray=={RAY_VERSION} "
        "(bash scripts/setup.sh installs it into .venv)"
    ) from e

from . import __version__
from ._s2sim import _list_inputs, _render, _score_inputs

__all__ = ["score_folder", "list_inputs", "split", "shard_name", "merge", "FolderRun", "RAY_VERSION", "MERGED"]

#: The merged output's file name in `out_dir`.
MERGED = "merged.csv"

_FORMAT = "s2sim.ray shard v1"

#: One input as `list_inputs` gives it: the path and, for a path that yields an invalid row, the reason.
Input = Tuple[str, Optional[str]]
PathLike = Union[str, "os.PathLike[str]"]


@dataclasses.dataclass(frozen=True)
class FolderRun:
    """What `score_folder` did: the merged CSV's path, the shards computed by this call and those it skipped
    because their file was already in `out_dir`, and the merged rows' counts."""

    merged: str
    num_shards: int
    computed: List[int]
    skipped: List[int]
    rows: int
    invalid: int
    wall_s: float


def list_inputs(paths: Union[PathLike, Sequence[PathLike]], *, follow_symlinks: bool = False) -> List[Input]:
    """The inputs `s2sim score PATHS` reads, in its order (the Rust library's own listing): `(path, None)` per
    scene file, `(path, reason)` per path that becomes an invalid row (a folder without scenario files, a link
    not followed). `follow_symlinks` is the CLI's `--follow-symlinks`. A path that does not exist raises
    `ValueError`, as it is a run error of the CLI."""
    if isinstance(paths, (str, os.PathLike)):
        paths = [paths]
    paths = [os.fspath(p) for p in paths]
    if not paths:
        raise ValueError("no paths given")
    missing = [p for p in paths if not os.path.exists(p)]
    if len(missing) == 1:
        raise ValueError(f"{missing[0]}: no such file or folder")
    if missing:
        raise ValueError(f"no such files or folders: {', '.join(missing)}")
    return [(os.fspath(p), err) for p, err in _list_inputs(paths, follow_symlinks)]


def split(items: Sequence, num_shards: int) -> List[list]:
    """Contiguous shards of `items`, as even as possible (the first `len % n` shards one longer); never more
    shards than items, and never an empty one."""
    if num_shards < 1:
        raise ValueError(f"num_shards = {num_shards}: at least 1")
    n = max(1, min(num_shards, len(items)))
    base, extra = divmod(len(items), n)
    out, start = [], 0
    for k in range(n):
        end = start + base + (1 if k < extra else 0)
        out.append(list(items[start:end]))
        start = end
    return out


def shard_name(index: int, count: int) -> str:
    """The file name of shard `index` of `count` in `out_dir`."""
    return f"shard-{index:05d}-of-{count:05d}.json"


def _write_atomic(path: str, data: bytes) -> None:
    """Writes to a temp name beside `path` (unique to process and call), syncs, then renames over `path`."""
    d, name = os.path.split(path)
    tmp = os.path.join(d, f".{name}.{os.getpid()}.{uuid.uuid4().hex}.tmp")
    try:
        with open(tmp, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise


def _read_shard(path: str, inputs: List[Input]) -> Optional[list]:
    """The rows of a finished shard file, or None when it is missing, unreadable or from other inputs or another
    s2sim version (then the shard is computed again)."""
    try:
        with open(path, "rb") as f:
            doc = json.loads(f.read())
    except (OSError, ValueError):
        return None
    if not isinstance(doc, dict) or doc.get("format") != _FORMAT or doc.get("s2sim") != __version__:
        return None
    if [tuple(i) for i in doc.get("inputs", [])] != [tuple(i) for i in inputs]:
        return None
    return doc.get("rows")


def _score_shard(
    index: int,
    count: int,
    inputs: List[Input],
    out_dir: str,
    threads: int,
    submission: Optional[str],
    planner: Optional[str],
    cwd: str,
    on_start: Optional[Callable[[int], None]],
) -> Tuple[int, int]:
    """The Ray task: scores one shard as `s2sim score` does and writes its file atomically. Returns (index, rows)."""
    if on_start is not None:
        on_start(index)
    here = os.getcwd()
    move = here != cwd and os.path.isdir(cwd) and any(not os.path.isabs(p) for p, _ in inputs)
    if move:  # relative paths name files from the driver's folder; the rows show them as given
        os.chdir(cwd)
    try:
        rows = _score_inputs(inputs, threads, submission, planner)
    finally:
        if move:
            os.chdir(here)
    # Valid rows keep their seven floats (JSON keeps a float exactly); invalid rows only their reason.
    out = [[t, c, v, list(m) if v else [], e] for t, c, v, m, e in rows]
    doc = {"format": _FORMAT, "s2sim": __version__, "shard": index, "of": count, "inputs": inputs, "rows": out}
    _write_atomic(os.path.join(out_dir, shard_name(index, count)), json.dumps(doc).encode())
    return index, len(out)


def merge(out_dir: PathLike, shards: List[List[Input]], *, name: str = MERGED) -> Tuple[str, int, int]:
    """Merges finished shard files (in shard order) into `out_dir/name`, rendered by the CLI's CSV code, written
    atomically. Returns (path, rows, invalid rows); raises `ValueError` naming a shard that is missing."""
    out_dir = os.fspath(out_dir)
    rows: list = []
    for k, inputs in enumerate(shards):
        path = os.path.join(out_dir, shard_name(k, len(shards)))
        got = _read_shard(path, inputs)
        if got is None:
            raise ValueError(f"{path}: missing or not from these inputs; run score_folder again")
        rows.extend(tuple(r) for r in got)
    text = _render(rows, "csv")
    merged = os.path.join(out_dir, name)
    _write_atomic(merged, text.encode())
    return merged, len(rows), sum(1 for r in rows if not r[2])


def score_folder(
    path: Union[PathLike, Sequence[PathLike]],
    out_dir: PathLike,
    *,
    num_shards: int = 16,
    address: Optional[str] = None,
    threads: int = 1,
    max_retries: int = 3,
    num_cpus: Optional[int] = None,
    planner: Optional[str] = None,
    submission: Optional[PathLike] = None,
    follow_symlinks: bool = False,
    timeout_s: Optional[float] = None,
    _on_shard_start: Optional[Callable[[int], None]] = None,
) -> FolderRun:
    """Scores scene files/folders on Ray as `s2sim score PATH --out OUT_DIR/merged.csv` would, shard by shard.

    `path` (one or a list, as the CLI's PATH...) is listed as the CLI lists it and split into `num_shards`
    contiguous shards (fewer when there are fewer inputs; keep `num_shards` fixed to resume a run). One Ray task
    per shard, each asking Ray for `max(threads, 1)` CPUs and scoring on `threads` threads (0 = every core of its
    machine), retried up to `max_retries` times when its worker dies or it raises. Each writes
    `out_dir/shard-KKKKK-of-NNNNN.json` atomically; shards whose file is already there (same inputs, same s2sim
    version) are skipped, so a run that failed or was stopped resumes where it was. Then the shards are merged
    into `out_dir/merged.csv`, byte for byte the CLI's CSV.

    Ray: an already initialised Ray is used as it is (and left running); else `address` is connected to with
    `ray.init(address=address)`; else a local instance with `num_cpus` CPUs (default: all) is started. What this
    call started it shuts down. `planner` (a built-in planner name) or `submission` replace the scenes' own
    candidates, as the CLI's flags do. Raises `ValueError` for a path that does not exist or a bad planner,
    `TimeoutError` after `timeout_s` seconds (finished shards are kept), and `RuntimeError` when shards still
    failed after their retries (the others are kept: run again to resume).
    """
    t0 = time.monotonic()
    if threads < 0 or threads > 1024:
        raise ValueError(f"threads = {threads}: 0 ... 1024")
    if max_retries < 0:
        raise ValueError(f"max_retries = {max_retries}: at least 0")
    inputs = list_inputs(path, follow_symlinks=follow_symlinks)
    shards = split(inputs, num_shards)
    sub = None if submission is None else os.path.abspath(os.fspath(submission))
    if sub is not None and not os.path.exists(sub):
        raise ValueError(f"{sub}: no such file or folder")
    if planner is not None:
        _score_inputs([], 1, None, planner)  # an unknown planner is a ValueError here, before any cluster
    out_dir = os.path.abspath(os.fspath(out_dir))
    os.makedirs(out_dir, exist_ok=True)
    count = len(shards)
    todo = [k for k in range(count) if _read_shard(os.path.join(out_dir, shard_name(k, count)), shards[k]) is None]
    if todo:
        _run_shards(shards, todo, out_dir, threads, max_retries, address, num_cpus, sub, planner, timeout_s,
                    _on_shard_start, t0)
    merged, rows, invalid = merge(out_dir, shards)
    done = set(todo)
    return FolderRun(
        merged=merged,
        num_shards=count,
        computed=sorted(done),
        skipped=[k for k in range(count) if k not in done],
        rows=rows,
        invalid=invalid,
        wall_s=time.monotonic() - t0,
    )


def _run_shards(shards, todo, out_dir, threads, max_retries, address, num_cpus, sub, planner, timeout_s, on_start, t0):
    started = False
    if not _ray.is_initialized():
        if address is not None:
            _ray.init(address=address)
        else:
            _ray.init(num_cpus=num_cpus or os.cpu_count() or 1, include_dashboard=False)
        started = True
    try:
        task = _ray.remote(_score_shard).options(
            num_cpus=max(threads, 1), max_retries=max_retries, retry_exceptions=max_retries > 0
        )
        cwd = os.getcwd()
        refs = {
            task.remote(k, len(shards), shards[k], out_dir, threads, sub, planner, cwd, on_start): k for k in todo
        }
        pending, failed = list(refs), []
        while pending:
            left = None if timeout_s is None else timeout_s - (time.monotonic() - t0)
            if left is not None and left <= 0:
                for r in pending:
                    _ray.cancel(r, force=True)
                raise TimeoutError(
                    f"{len(pending)} of {len(shards)} shards unfinished after {timeout_s} s; the finished ones are "
                    f"kept in {out_dir}: run again to resume"
                )
            ready, pending = _ray.wait(pending, num_returns=1, timeout=left)
            for r in ready:
                try:
                    _ray.get(r)
                except Exception as e:  # the task's error or its worker's death, after the retries
                    failed.append((refs[r], e))
        if failed:
            k, e = min(failed, key=lambda f: f[0])
            raise RuntimeError(
                f"{len(failed)} of {len(shards)} shards failed after {max_retries} retries (first: shard {k}: "
                f"{type(e).__name__}: {e}); the finished ones are kept in {out_dir}: run again to resume"
            ) from e
    finally:
        if started:
            _ray.shutdown()
