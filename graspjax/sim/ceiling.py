"""The simulator's ceiling: how often grasps the metric calls good succeed in simulation, and why
the others fail.

A sample of each frame's ground-truth label grasps (:meth:`GraspNetDataset.scene_grasps`:
``0 < mu <= friction``, free of scene collision) is scored by the metric itself
(:func:`graspjax.sim.agreement.metric_verdicts`); the grasps it calls good at the
simulation's friction (no collision, not empty, force closure) are executed
(:func:`graspjax.sim.attempt.execute`) in two settings and both approach modes:

* ``isolated``: a scene holding only the grasp's own object, at its pose;
* ``clutter``: the benchmark scene, every object at its pose;

x ``open`` (the hand comes in at the full opening) and ``grasp_width`` (at the grasp's
width: the metric's boxes).

Every failure of a metric-good grasp is a disagreement between the two, and its reason
says whose model it comes from (:data:`ATTRIBUTION`):

* ``collision`` at the grasp width: the simulator's. The simulated fingers and palm are
  the metric's boxes at the same pose, so a contact there comes from the simulator's
  collision geometry (convex pieces, MuJoCo's contact margin) disagreeing with the
  metric's model points.
* ``collision`` with the open hand, and ``approach`` (in either mode): the metric's. The
  metric tests the gripper at the grasp width at the grasp pose only; it does not test
  the way in, nor the opening a parallel-jaw gripper comes in with.
* ``empty``, ``slipped``, ``dropped``: dynamics. The metric's force closure is a static
  two-contact friction-cone test without the object's weight or the torque about the
  contact line; the simulator closes force-limited fingers on a free body and lifts it.
  Where the two disagree here, neither is the robot; the table shows how much of the gap
  this is.

Numpy and MuJoCo (CPU); the metric runs through the evaluator.
"""

from __future__ import annotations

import dataclasses
import time
from typing import Sequence

import numpy as np

from graspjax.sim import agreement
from graspjax.sim import run as run_lib
from graspjax.sim import scene as scene_lib

SETTINGS = ("isolated", "clutter")
"""Where the grasps are executed (see the module docstring)."""

ATTRIBUTION = {
  ("collision", "grasp_width"): "simulator",
  ("collision", "open"): "metric",
  ("approach", "grasp_width"): "metric",
  ("approach", "open"): "metric",
  ("empty", "grasp_width"): "dynamics",
  ("empty", "open"): "dynamics",
  ("slipped", "grasp_width"): "dynamics",
  ("slipped", "open"): "dynamics",
  ("dropped", "grasp_width"): "dynamics",
  ("dropped", "open"): "dynamics",
}
"""Whose model a failure of a metric-good grasp comes from, by (reason, approach mode):
``simulator`` (its geometry), ``metric`` (what it does not test) or ``dynamics`` (static
force closure against simulated contact)."""

FAILURES = ("collision", "approach", "empty", "slipped", "dropped")


def tabulate(reasons, mode: str) -> dict:
  """Outcome counts of one (setting, mode) cell.

  Args:
    reasons: str ``(N,)`` simulated outcomes (:data:`graspjax.sim.attempt.REASONS`).
    mode: the approach mode they ran with (``open`` | ``grasp_width``).

  Returns: ``{"attempts", "reasons": {reason: count} (ok and every failure), "success_rate",
  "blame": {"simulator", "metric", "dynamics": count}}``.
  """
  if mode not in scene_lib.APPROACHES:
    raise ValueError(f"mode: expected {' | '.join(scene_lib.APPROACHES)}, got {mode!r}")
  reasons = [str(r) for r in np.asarray(reasons).reshape(-1)]
  unknown = sorted(set(reasons) - {"ok", *FAILURES})
  if unknown:
    raise ValueError(f"reasons: unexpected {unknown} (expected ok or one of {FAILURES})")
  counts = {r: reasons.count(r) for r in ("ok", *FAILURES)}
  blame = {"simulator": 0, "metric": 0, "dynamics": 0}
  for r in FAILURES:
    blame[ATTRIBUTION[(r, mode)]] += counts[r]
  n = len(reasons)
  return {"attempts": n, "reasons": counts, "success_rate": counts["ok"] / n if n else None,
          "blame": blame}


def _isolated_scene(sim_all: scene_lib.Scene, infos, poses, index: int, cfg) -> scene_lib.Scene:
  """A compiled scene holding only object ``index`` of a scene, at ``poses[index]``."""
  return scene_lib.Scene([infos[index]], np.asarray(poses)[index:index + 1], cfg,
                         [sim_all.object_ids[index]])


def label_ceiling(dataset, scenes: Sequence[int], frames: Sequence[int],
                  cfg: scene_lib.SimConfig = scene_lib.SimConfig(), per_frame: int = 50,
                  seed: int = 0, modes: Sequence[str] = scene_lib.APPROACHES,
                  settings: Sequence[str] = SETTINGS, cache_dir=None,
                  progress: bool = False) -> dict:
  """Execute metric-good label grasps in each setting and mode; tabulate outcomes.

  Args:
    dataset: GraspNetDataset (its camera's annotations and label files).
    scenes, frames: the images whose label grasps are sampled.
    cfg: :class:`graspjax.sim.scene.SimConfig` (its friction is the metric's threshold;
      its ``approach`` is replaced by each of ``modes``).
    per_frame: label grasps sampled per frame (uniformly, seeded by ``(seed, scene,
      frame)``), before the metric's verdict.
    seed: sampling seed.
    modes: approach modes; settings: :data:`SETTINGS` to run.
    cache_dir: the decomposition cache.
    progress: print one line per frame.

  Returns: ``{"friction", "sampled" (label grasps drawn), "metric_good" (executed),
  "table": {setting: {mode: tabulate(...)}}, "seconds", "config"}``.
  """
  for m in modes:
    if m not in scene_lib.APPROACHES:
      raise ValueError(f"modes: expected {' | '.join(scene_lib.APPROACHES)}, got {m!r}")
  for s in settings:
    if s not in SETTINGS:
      raise ValueError(f"settings: expected {' | '.join(SETTINGS)}, got {s!r}")
  start = time.perf_counter()
  reasons = {s: {m: [] for m in modes} for s in settings}
  sampled = good_total = 0
  cfgs = {m: dataclasses.replace(cfg, approach=m) for m in modes}
  for sc in scenes:
    sims = {m: scene_lib.load_scene(dataset, sc, frames[0], cfgs[m], cache_dir)[0] for m in modes}
    infos = [scene_lib.object_model_info(dataset.model_paths(int(o)).ply, cfg, cache_dir)
             for o in sims[modes[0]].object_ids]
    for f in frames:
      rows = dataset.scene_grasps(sc, f, fric_coef_thresh=cfg.friction).to_array()
      rng = np.random.default_rng([seed, sc, f])
      rows = rows[np.sort(rng.permutation(len(rows))[:per_frame])]
      sampled += len(rows)
      verdicts = agreement.metric_verdicts(dataset, sc, f, rows)
      rows = rows[verdicts.classes(cfg.friction) == "closure"]
      good_total += len(rows)
      cam_to_world = scene_lib.frame_to_world(dataset, sc, f)
      ids, poses = dataset.object_poses(sc, f)
      world = cam_to_world @ np.asarray(poses, np.float64)
      index = {int(o): i for i, o in enumerate(ids)}
      for m in modes:
        if "clutter" in settings:
          sims[m].set_object_poses(world)
          res = run_lib.simulate_rows(sims[m], cam_to_world, rows)
          reasons["clutter"][m] += res.reason.tolist()
        if "isolated" in settings:
          owner = np.array([index[int(round(r[16]))] for r in rows], np.int64)
          for o in np.unique(owner):
            alone = _isolated_scene(sims[m], infos, world, int(o), cfgs[m])
            res = run_lib.simulate_rows(alone, cam_to_world, rows[owner == o])
            reasons["isolated"][m] += res.reason.tolist()
      if progress:
        print(f"scene {sc:04d} frame {f:04d}: {len(rows)} metric-good grasps", flush=True)
  table = {s: {m: tabulate(reasons[s][m], m) for m in modes} for s in settings}
  return {"friction": float(cfg.friction), "sampled": int(sampled), "metric_good": int(good_total),
          "table": table, "seconds": time.perf_counter() - start,
          "config": dataclasses.asdict(cfg)}


def format_ceiling(result: dict) -> str:
  """Markdown of :func:`label_ceiling`: one row per (setting, mode), outcomes and blame."""
  cols = ("ok", *FAILURES)
  lines = [f"Metric-good label grasps in simulation (friction {result['friction']}: "
           f"{result['metric_good']} of {result['sampled']} sampled label grasps are good by "
           "the metric):", "",
           "| setting | approach | attempts | success | " + " | ".join(cols[1:])
           + " | simulator's | metric's | dynamics |",
           "|---|---|---:|---:|" + "---:|" * (len(cols) - 1) + "---:|---:|---:|"]
  for s, per_mode in result["table"].items():
    for m, t in per_mode.items():
      rate = "n/a" if t["success_rate"] is None else f"{100 * t['success_rate']:.1f}%"
      lines.append(f"| {s} | {m} | {t['attempts']} | {rate} | "
                   + " | ".join(str(t["reasons"][r]) for r in cols[1:])
                   + f" | {t['blame']['simulator']} | {t['blame']['metric']} | "
                   f"{t['blame']['dynamics']} |")
  lines += ["", "simulator's: collision at the grasp width (the same boxes as the metric, so "
            "the collision geometry disagrees); metric's: what it does not test (the approach, "
            "the open hand's collisions); dynamics: empty / slipped / dropped (static force "
            "closure against simulated contact)."]
  return "\n".join(lines)
