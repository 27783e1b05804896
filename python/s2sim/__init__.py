"""s2sim from Python: NAVSIM v1.1's PDM score (NC, DAC, DDC, EP, TTC, C, PDMS), number for number as the CLI.

Load scenes once, score many proposals against them inside a training loop::

    import numpy as np, s2sim
    scene = s2sim.load_scene("scenarios/scenes/highway_cut_in.json")
    vocab = np.load("vocab_8192.npy")                 # (N, 8, 3) float32, ego rear-axle frame, 0.5 ... 4.0 s
    targets = s2sim.score_proposals(scene, vocab)    # dict of (N,) float64 arrays: nc, dac, ..., pdms
    rows = s2sim.score("scenarios/scenes", threads=0) # the CLI's columns as numpy arrays

A corpus on a Ray cluster, sharded, resumable, merged into the CLI's CSV: `s2sim.ray.score_folder` (`import
s2sim.ray`; Ray is optional and only that module needs it).
"""

from __future__ import annotations

import os
from typing import Dict, Iterable, Optional, Sequence, Union

import numpy as np

from ._s2sim import (
    METRICS,
    PROPOSAL_METRICS,
    Scene,
    __version__,
    _score_paths,
    _score_proposals,
    _score_scenes,
    load_scene,
    load_scenes,
)

__all__ = ["Scene", "load_scene", "load_scenes", "score", "score_proposals", "METRICS", "PROPOSAL_METRICS", "__version__"]

# METRICS: the metric columns of `score`, in the CLI's order; PROPOSAL_METRICS: the arrays `score_proposals`
# returns. Both come from the extension (the CLI's CSV columns and vocabulary columns), so they cannot drift.


def _columns(rows) -> Dict[str, np.ndarray]:
    out = {
        "token": np.array([r[0] for r in rows], dtype=object),
        "candidate": np.array([r[1] for r in rows], dtype=object),
        "valid": np.array([r[2] for r in rows], dtype=bool),
    }
    metrics = np.array([r[3] for r in rows], dtype=np.float64).reshape(len(rows), len(METRICS))
    for k, name in enumerate(METRICS):
        out[name] = metrics[:, k]
    out["error"] = np.array([r[4] for r in rows], dtype=object)
    return out


def score(
    scenes_or_paths: Union[str, os.PathLike, Scene, Iterable[Union[str, os.PathLike, Scene]]],
    *,
    submission: Optional[Union[str, os.PathLike]] = None,
    planner: Optional[str] = None,
    threads: int = 0,
) -> Dict[str, np.ndarray]:
    """Scores scene files/folders (or loaded `Scene`s) as `s2sim score` does.

    Returns a dict of numpy columns: `token`, `candidate`, `valid`, the seven metrics of `METRICS` (NaN on invalid
    rows) and `error`. `submission` (s2sim JSON or navsim's pickle) or `planner` (a built-in planner name) replace
    the scenes' own candidates, as the CLI's flags do. Raises `ValueError` on a run error (a path that does not
    exist, an unknown planner, an unreadable submission); bad scenes are invalid rows, as in the CLI.
    """
    if isinstance(scenes_or_paths, (str, os.PathLike, Scene)):
        scenes_or_paths = [scenes_or_paths]
    items = list(scenes_or_paths)
    if items and all(isinstance(s, Scene) for s in items):
        if submission is not None or planner is not None:
            raise ValueError("submission= and planner= apply to paths; score loaded scenes' own candidates only")
        return _columns(_score_scenes(items, threads))
    if any(isinstance(s, Scene) for s in items):
        raise ValueError("give either paths or Scene objects, not both")
    sub = None if submission is None else os.fspath(submission)
    return _columns(_score_paths([os.fspath(p) for p in items], threads, sub, planner))


def score_proposals(scene: Scene, proposals, *, interval_length: float = 0.5, threads: int = 0) -> Dict[str, np.ndarray]:
    """Scores N proposals against one scene: the vocabulary-target call.

    `proposals` is an array-like of shape (N, 8, 3) (x, y, heading in the ego rear-axle frame at 0.5 ... 4.0 s),
    float32 (scored as float32, like a model's output) or float64. The scene is prepared and its EP reference
    (PDM-Closed) computed once; the proposals are scored on `threads` threads (0 = all cores) with the GIL
    released; the result does not depend on `threads`. Returns a dict of (N,) float64 arrays: `nc`, `dac`, `ddc`,
    `ep`, `ttc`, `comfort`, `pdms`, `raw_progress_m` — the numbers `s2sim score` gives the same trajectories as
    candidates. Raises `ValueError` when a proposal is not finite or the scene cannot be scored.
    """
    a = np.asarray(proposals)
    if a.ndim != 3 or a.shape[1:] != (8, 3):
        raise ValueError(f"proposals: shape {a.shape}, expected (N, 8, 3)")
    if a.dtype == np.float32:
        data, f32 = np.ascontiguousarray(a, dtype="<f4"), True
    else:
        data, f32 = np.ascontiguousarray(a, dtype="<f8"), False
    # Read in place by the extension (no copy when `proposals` is already a C-contiguous <f4/<f8 array).
    out, _rust_ns = _score_proposals(scene, data, f32, float(interval_length), int(threads))
    return {name: np.frombuffer(b, dtype="<f8") for name, b in zip(PROPOSAL_METRICS, out)}
