"""sim-success@k: the simulated success rate of the top-k scored grasps of each image.

With ``graspjax simulate --top-k K`` each frame's ``.npz`` holds, per dump row, its
``rank`` in the metric's selection (0 = best scored, -1 = not among the top K) and its
simulated ``success``. The per-image value at ``k <= K`` is

    sim-success@k = (successes among ranks 0 .. k-1) / k,

so an image with fewer than ``k`` scored grasps counts the missing ones as failures,
as the metric's precision@k does (graspnetAPI divides by ``k`` too). The overall value
is computed like the evaluator's AP: the mean over the images of each test split, then
the mean over the splits present (scenes outside the three test splits form one group
of their own). Its 95% interval is the percentile bootstrap of
:func:`graspjax.sweep.results.bootstrap_interval`: scenes resampled within each split,
frames within each drawn scene.

Numpy only (no simulation); reads the outputs of :func:`graspjax.sim.run.simulate`.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Sequence

import numpy as np

from graspjax.evaluation.report import SPLIT_RANGES
from graspjax.sim.files import frame_path
from graspjax.sweep.results import bootstrap_interval


def image_success_at_k(success, rank, k: int) -> float:
  """sim-success@k of one image.

  Args:
    success: bool ``(N,)`` simulated outcome per dump row.
    rank: int ``(N,)`` rank in the metric's top-k order (0 best; -1 not ranked).
    k: how many of the best to count (>= 1).

  Returns: successes among ranks ``0 .. k-1``, divided by ``k``.
  """
  if k < 1:
    raise ValueError(f"k: expected >= 1, got {k}")
  success = np.asarray(success, bool).reshape(-1)
  rank = np.asarray(rank, np.int64).reshape(-1)
  if success.shape != rank.shape:
    raise ValueError(f"success {success.shape} and rank {rank.shape} must have one entry per row")
  return float(np.sum(success & (rank >= 0) & (rank < k))) / k


def split_groups(scenes: Sequence[int]) -> dict[str, list[int]]:
  """Scene ids by test split (``seen`` / ``similar`` / ``novel``, as the evaluator's
  :data:`graspjax.evaluation.report.SPLIT_RANGES`), others under ``other``; only the
  groups that hold a scene, in that order."""
  groups: dict[str, list[int]] = {}
  for s in scenes:
    name = next((n for n, r in SPLIT_RANGES.items() if int(s) in r), "other")
    groups.setdefault(name, []).append(int(s))
  order = [*SPLIT_RANGES, "other"]
  return {n: groups[n] for n in order if n in groups}


def read_success_at_k(out, scenes: Sequence[int], frames: Sequence[int], camera: str,
                      k: int) -> np.ndarray:
  """Per-image sim-success@k ``(S, F)`` from a ``graspjax simulate --top-k K`` output.

  Raises: ValueError naming the file when ``OUT/summary.json`` or a frame's file is
  missing, the run had no ``--top-k`` (or ``K < k``), or a file has no ``rank``.
  """
  summary = Path(out) / "summary.json"
  if not summary.is_file():
    raise ValueError(f"{summary}: missing (expected the output of graspjax simulate --top-k)")
  top_k = int(json.loads(summary.read_text()).get("top_k", 0))
  if top_k < k:
    raise ValueError(f"{summary}: the run attempted the top {top_k} per image (0: every row, "
                     f"unranked); sim-success@{k} needs simulate --top-k >= {k}")
  values = np.zeros((len(scenes), len(frames)))
  for i, s in enumerate(scenes):
    for j, f in enumerate(frames):
      path = frame_path(out, s, camera, f)
      if not path.is_file():
        raise ValueError(f"{path}: missing (expected the simulate output of this frame)")
      with np.load(path) as z:
        if "rank" not in z:
          raise ValueError(f"{path}: no 'rank' field (written by an older graspjax simulate)")
        values[i, j] = image_success_at_k(z["success"], z["rank"], k)
  return values


def summarise(values, scenes: Sequence[int], frames: Sequence[int], level: float = 0.95,
              seed: int = 0) -> dict:
  """Overall sim-success@k (percent) of per-image values, with a bootstrap interval.

  Args:
    values: ``(S, F)`` per-image values in ``[0, 1]`` (:func:`read_success_at_k`).
    scenes, frames: their ids.
    level: interval coverage.
    seed: bootstrap seed.

  Returns: ``{"success_at_k": percent (mean of the split means), "interval": [lo, hi]
  percent, "per_split": {name: percent}, "images": S * F}``.
  """
  values = 100.0 * np.asarray(values, np.float64).reshape(len(scenes), len(frames))
  index = {int(s): i for i, s in enumerate(scenes)}
  tables, per_split = [], {}
  for name, ids in split_groups(scenes).items():
    v = values[[index[s] for s in ids]]
    per_split[name] = float(v.mean())
    tables.append([{"scenes": ids, "frames": list(frames), "value": v}])
  lo, hi = bootstrap_interval(tables, "value", level=level, seed=seed)
  return {"success_at_k": float(np.mean(list(per_split.values()))), "interval": [lo, hi],
          "per_split": per_split, "images": int(values.size)}
