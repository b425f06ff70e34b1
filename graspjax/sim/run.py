"""Simulate the grasps of a dump folder: every row (or the metric's top k) of every image.

For each scene the MuJoCo model is compiled once (:func:`graspjax.sim.scene.load_scene`);
for each frame the objects are put at that frame's annotated poses (in the table frame)
and each grasp of the frame's dump file, moved from the frame's camera into the table
frame, is executed alone from the same fresh state (:func:`graspjax.sim.attempt.execute`).

Outputs (:func:`simulate` with ``out``):

* ``OUT/scene_XXXX/<camera>/NNNN.npz`` per frame: ``success`` bool ``(N,)`` and
  ``reason`` str ``(N,)`` (:data:`graspjax.sim.attempt.REASONS`), one entry per row of the
  dump file in its row order (a placeholder file, an image without grasps, has
  ``N = 0``), plus ``attempted`` bool ``(N,)``, ``object`` int ``(N,)`` (scene index of
  the object lifted, -1 none), ``rise`` float ``(N,)`` (m) and ``rank`` int ``(N,)``
  (with ``top_k``: the row's place in the metric's order, 0 = best scored; -1 for rows not
  among the top ``top_k`` and for every row of a run without it);
* ``OUT/summary.json``: the settings, counts per reason, success rates (with ``top_k``
  also sim-success@K per image, :mod:`graspjax.sim.success`), time (``seconds``
  of wall time; ``build_seconds`` and ``attempt_seconds`` summed over scenes) and
  ``attempts_per_second`` (attempts over the time spent attempting, per process).

Scenes are independent: ``engine`` (:mod:`graspjax.engines`) spreads them over worker
processes or a Ray cluster, with the same outcomes.

Inputs are checked before any simulation: a missing or malformed dump file (wrong
shape, NaN, improper rotation) or a missing model raises :class:`SimulationError`
naming the file.
"""

from __future__ import annotations

import dataclasses
import json
import time
from pathlib import Path
from typing import Sequence

import numpy as np
from tqdm import tqdm

from graspjax import engines
from graspjax import grasps as grasps_lib
from graspjax.data.graspnet import DatasetError, GraspNetDataset
from graspjax.evaluation import evaluator as ev
from graspjax.io import atomic_open, atomic_write_text
from graspjax.sim import attempt as attempt_lib
from graspjax.sim import scene as scene_lib
from graspjax.sim import success as success_lib
from graspjax.sim.files import frame_path  # noqa: F401  (re-exported: graspjax.sim.run.frame_path)


class SimulationError(ValueError):
  """Bad input to the simulation (the message names the file and what was expected)."""


def read_frame_grasps(dump, scene: int, camera: str, frame: int) -> np.ndarray:
  """One dump file, validated (:func:`graspjax.grasps.read_dump`): float32 ``(N, 17)``.

  Raises: SimulationError naming the file (missing, not (N, 17), NaN/inf, improper
  rotation).
  """
  path = grasps_lib.dump_path(dump, scene, camera, frame)
  try:
    return grasps_lib.read_dump(path, validate=True)
  except grasps_lib.GraspArrayError as e:
    raise SimulationError(str(e)) from None


def check_inputs(dataset, dump, scenes: Sequence[int], frames: Sequence[int]) -> dict:
  """Read (and check) every dump file and check every model exists, before simulating
  anything. The arrays are not kept: a test split's dumps need not fit in memory.

  Returns: ``{(scene, frame): number of rows}``.

  Raises: SimulationError naming the first bad file (missing dump files: all of them,
  first 10 shown).
  """
  missing = [grasps_lib.dump_path(dump, s, dataset.camera, f) for s in scenes for f in frames]
  missing = [p for p in missing if not p.is_file()]
  if missing:
    shown = "\n  ".join(str(p) for p in missing[:10])
    more = f"\n  ... and {len(missing) - 10} more" if len(missing) > 10 else ""
    raise SimulationError(f"{len(missing)} dump file(s) missing (expected DUMP/scene_XXXX/"
                          f"{dataset.camera}/NNNN.npy):\n  {shown}{more}")
  for s in scenes:
    try:
      for o in dataset.object_poses(s, frames[0])[0]:
        dataset.model_paths(int(o))
    except DatasetError as e:
      raise SimulationError(str(e)) from None
  return {(s, f): len(read_frame_grasps(dump, s, dataset.camera, f))
          for s in scenes for f in frames}


def top_k_rows(rows, models, poses, k: int, eval_cfg=None) -> np.ndarray:
  """Indices of the rows the metric would score, best first, at most ``k`` of them.

  The evaluator's own selection (width clip, :func:`~graspjax.evaluation.evaluator.batched_nms`,
  :func:`~graspjax.evaluation.evaluator.assign_and_select`: nearest-object assignment, 10
  per object, top 50), then the
  ``k`` best scores. The row index travels through it in the object-id column, which the
  selection does not read.

  Args:
    rows: ``(N, 17)`` camera-frame grasps; models: the scene's
      :class:`~graspjax.evaluation.evaluator.SceneModels`; poses: ``(O, 4, 4)`` the
      frame's model -> camera poses; k: how many; eval_cfg: ``EvalConfig``.

  Returns: int ``(<= k,)`` row indices.
  """
  rows = np.array(rows, np.float32, copy=True).reshape(-1, 17)
  if not len(rows):
    return np.zeros(0, np.int64)
  if len(rows) >= 1 << 24:
    raise SimulationError(f"{len(rows)} rows: too many to index through float32")
  cfg = eval_cfg or ev.EvalConfig()
  rows[:, 1] = np.clip(rows[:, 1], 0, cfg.max_width)  # step 1 of the metric
  rows[:, 16] = np.arange(len(rows), dtype=np.float32)
  sel, _ = ev.assign_and_select(ev.batched_nms([rows], cfg)[0], models, poses, cfg)
  order = np.argsort(-sel[:, 0], kind="stable")[:k]
  return np.rint(sel[order, 16]).astype(np.int64)


@dataclasses.dataclass
class FrameResult:
  """Outcomes of one frame's dump rows (``N`` = rows of the file)."""

  success: np.ndarray  # bool (N,)
  reason: np.ndarray  # str (N,)
  attempted: np.ndarray  # bool (N,)
  object: np.ndarray  # int (N,)
  rise: np.ndarray  # float (N,)
  rank: np.ndarray  # int (N,): place in the metric's top-k order, -1 not ranked


def simulate_rows(scene, camera_to_world, rows, attempt_mask=None, progress=None,
                  order=None) -> FrameResult:
  """Execute the rows of one frame (each from the scene's fresh state).

  Args:
    scene: :class:`graspjax.sim.scene.Scene` with the frame's object poses set.
    camera_to_world: ``(4, 4)`` the frame's camera -> table.
    rows: ``(N, 17)`` camera-frame grasps.
    attempt_mask: bool ``(N,)``, rows to attempt (default all); the others are
      ``skipped``.
    progress: optional tqdm bar, advanced once per attempt.
    order: int ``(M,)`` row indices best first (:func:`top_k_rows`): only these are
      attempted (``attempt_mask`` is then ignored) and ``rank[order[i]] = i``.

  Returns: :class:`FrameResult`.
  """
  rows = np.asarray(rows, np.float64).reshape(-1, 17)
  n = len(rows)
  rank = np.full(n, -1, np.int64)
  if order is not None:
    order = np.asarray(order, np.int64).reshape(-1)
    rank[order] = np.arange(len(order))
    mask = rank >= 0
  else:
    mask = np.ones(n, bool) if attempt_mask is None else np.asarray(attempt_mask, bool)
  R, t = attempt_lib.grasp_to_world(rows, camera_to_world)
  out = FrameResult(np.zeros(n, bool), np.full(n, "skipped", dtype="<U16"), mask.copy(),
                    np.full(n, -1, np.int64), np.zeros(n), rank)
  for i in np.flatnonzero(mask):
    o = attempt_lib.execute(scene, R[i], t[i], rows[i, 1], rows[i, 3])
    out.success[i], out.reason[i] = o.success, o.reason
    out.object[i], out.rise[i] = o.object, o.rise
    if progress is not None:
      progress.update(1)
  return out


def write_frame(path, result: FrameResult) -> Path:
  """Write a :class:`FrameResult` atomically as ``.npz`` (no pickled objects)."""
  path = Path(path)
  with atomic_open(path, "wb") as f:
    np.savez(f, success=result.success, reason=result.reason.astype("<U16"),
             attempted=result.attempted, object=result.object, rise=result.rise,
             rank=result.rank)
  return path


def simulate_scene(dataset, dump, scene: int, frames: Sequence[int],
                   cfg: scene_lib.SimConfig = scene_lib.SimConfig(), top_k: int = 0, out=None,
                   bar=None, cache_dir=None) -> dict:
  """Simulate one scene's frames (inputs already checked by :func:`check_inputs`).

  Builds the scene once, then per frame: the objects at the frame's poses, the dump
  file's rows (the metric's top ``top_k`` when ``top_k > 0``), one attempt each,
  ``OUT/scene_XXXX/<camera>/NNNN.npz`` written when ``out`` is given. ``cache_dir``: the
  decomposition cache (:func:`graspjax.sim.shapes.coacd_pieces`).

  Returns: ``{'reasons': {reason: count}, 'attempts', 'successes', 'build_seconds',
  'attempt_seconds', 'success_at_k'}`` (the last: per frame sim-success@``top_k``,
  :func:`graspjax.sim.success.image_success_at_k`; empty without ``top_k``).
  """
  frames = [int(f) for f in frames]
  counts = {r: 0 for r in attempt_lib.REASONS}
  start = time.perf_counter()
  models = ev.load_scene_models(dataset, scene) if top_k else None
  sim, _ = scene_lib.load_scene(dataset, scene, frames[0], cfg, cache_dir)
  build_seconds = time.perf_counter() - start
  attempt_seconds = 0.0
  ok = tried = 0
  at_k = []
  for f in frames:
    ids, poses = dataset.object_poses(scene, f)
    if list(ids) != list(sim.object_ids):
      raise SimulationError(f"{dataset.frame_path(scene, 'annotations', f)}: objects "
                            f"{ids.tolist()} differ from frame {frames[0]}'s "
                            f"{sim.object_ids.tolist()}")
    cam_to_world = scene_lib.frame_to_world(dataset, scene, f)
    sim.set_object_poses(cam_to_world @ np.asarray(poses, np.float64))
    rows = read_frame_grasps(dump, scene, dataset.camera, f)
    order = top_k_rows(rows, models, ev.read_poses(dataset, scene, f)[1], top_k) if top_k else None
    t0 = time.perf_counter()
    res = simulate_rows(sim, cam_to_world, rows, progress=bar, order=order)
    attempt_seconds += time.perf_counter() - t0
    if top_k:
      at_k.append(success_lib.image_success_at_k(res.success, res.rank, top_k))
    for r in res.reason.tolist():
      counts[r] += 1
    ok += int(res.success.sum())
    tried += int(res.attempted.sum())
    if out is not None:
      write_frame(frame_path(out, scene, dataset.camera, f), res)
  return {"reasons": counts, "attempts": tried, "successes": ok,
          "build_seconds": build_seconds, "attempt_seconds": attempt_seconds,
          "success_at_k": at_k}


@dataclasses.dataclass(frozen=True)
class _SceneJob:
  """One scene's work for an engine worker (picklable)."""

  root: str
  camera: str
  dump: str
  scene: int
  frames: tuple
  cfg: scene_lib.SimConfig
  top_k: int
  out: str | None
  cache_dir: str | None = None


def _run_scene_job(job: _SceneJob) -> dict:
  return simulate_scene(GraspNetDataset(job.root, job.camera), job.dump, job.scene,
                        job.frames, job.cfg, job.top_k, job.out, cache_dir=job.cache_dir)


def simulate(dataset, dump, scenes: Sequence[int], frames: Sequence[int],
             cfg: scene_lib.SimConfig = scene_lib.SimConfig(), top_k: int = 0, out=None,
             progress: bool = True, engine=None, cache_dir=None) -> dict:
  """Simulate a dump folder; returns the summary (and writes the outputs under ``out``).

  Args:
    dataset: :class:`graspjax.data.graspnet.GraspNetDataset` (its camera).
    dump: dump root (``DUMP/scene_XXXX/<camera>/NNNN.npy``).
    scenes, frames: ids.
    cfg: :class:`graspjax.sim.scene.SimConfig`.
    top_k: 0 attempts every row; ``K > 0`` only the metric's top ``K`` per image
      (:func:`top_k_rows`).
    out: output folder, or ``None`` to write nothing.
    progress: show a tqdm bar (one tick per attempt; per scene with a multi-worker
      engine).
    engine: :func:`graspjax.engines.make_engine` spec (``local``, ``local:N``, ``ray``):
      scenes run in parallel, one task each; the outcomes do not depend on it.
    cache_dir: the decomposition cache (:func:`graspjax.sim.shapes.coacd_pieces`; default
      :func:`graspjax.sim.shapes.default_cache_dir`).

  Returns: the summary dict (also ``OUT/summary.json``): ``attempts``, ``successes``,
  ``success_rate``, ``reasons``, ``per_scene``, ``seconds`` (wall), ``build_seconds`` and
  ``attempt_seconds`` (summed over scenes), ``attempts_per_second`` (per process:
  attempts / attempt_seconds), ``throughput`` (attempts / wall seconds), ``config``.
  """
  scenes, frames = [int(s) for s in scenes], [int(f) for f in frames]
  if not frames:
    raise SimulationError("no frames selected")
  num_rows = check_inputs(dataset, dump, scenes, frames)
  engine = engines.make_engine(engine)
  start = time.perf_counter()
  if engine.workers == 1:
    # per-attempt ticks; with --top-k the total is an upper bound, settled at the end
    total = sum(min(n, top_k) if top_k else n for n in num_rows.values())
    with tqdm(total=total, desc="simulate", unit="grasp", disable=not progress) as bar:
      results = [simulate_scene(dataset, dump, s, frames, cfg, top_k, out, bar, cache_dir)
                 for s in scenes]
      bar.total = bar.n
  else:
    jobs = [_SceneJob(str(dataset.root), dataset.camera, str(dump), s, tuple(frames), cfg,
                      int(top_k), None if out is None else str(out),
                      None if cache_dir is None else str(cache_dir)) for s in scenes]
    with tqdm(total=len(jobs), desc="simulate", unit="scene", disable=not progress) as bar:
      results = engines.run_all(engine, _run_scene_job, jobs, bar)
  seconds = time.perf_counter() - start
  counts = {r: sum(x["reasons"][r] for x in results) for r in attempt_lib.REASONS}
  attempts = sum(x["attempts"] for x in results)
  successes = sum(x["successes"] for x in results)
  attempt_seconds = sum(x["attempt_seconds"] for x in results)
  summary = {
    "camera": dataset.camera, "scenes": scenes, "frames": frames, "top_k": int(top_k),
    "rows": int(sum(num_rows.values())), "attempts": attempts,
    "successes": successes, "success_rate": successes / attempts if attempts else None,
    "reasons": counts,
    "per_scene": {f"{s:04d}": {"attempts": x["attempts"], "successes": x["successes"],
                               "success_rate": (x["successes"] / x["attempts"]
                                                if x["attempts"] else None)}
                  for s, x in zip(scenes, results)},
    "seconds": seconds, "build_seconds": sum(x["build_seconds"] for x in results),
    "attempt_seconds": attempt_seconds,
    "attempts_per_second": attempts / attempt_seconds if attempt_seconds > 0 else None,
    "throughput": attempts / seconds if seconds > 0 else None,
    "engine_workers": engine.workers,
    "config": dataclasses.asdict(cfg),
  }
  if top_k:
    values = np.asarray([x["success_at_k"] for x in results], np.float64)
    summary["success_at_k"] = success_lib.summarise(values, scenes, frames)
    summary["per_image_success_at_k"] = values.tolist()
  if out is not None:
    atomic_write_text(Path(out) / "summary.json", json.dumps(summary, indent=1) + "\n")
  return summary
