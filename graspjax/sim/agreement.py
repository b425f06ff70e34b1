"""Does the metric's verdict on a grasp predict its simulated execution? Per-grasp agreement.

For a set of grasps of one frame, :func:`metric_verdicts` asks the evaluator
(:func:`graspjax.evaluation.evaluator.evaluate_scene`, with its selection opened up so
that every grasp is scored: no NMS, no per-object or global top-k) for what it decides
per grasp: the object it assigns, collision, empty, and the force-closure coefficient
``mu`` (the smallest friction at which the grasp is in force closure, -1 for none).
:func:`confusion` crosses those verdicts with simulated outcomes at a friction ``f``:
the metric calls a grasp good at ``f`` when it neither collides nor is empty and
``0 < mu <= f`` (the rule of its AP at that friction).
"""

from __future__ import annotations

import dataclasses
import time

import numpy as np

from graspjax.evaluation import evaluator as ev
from graspjax.sim import run as run_lib
from graspjax.sim import scene as scene_lib
from graspjax.sim.attempt import REASONS

METRIC_CLASSES = ("collision", "empty", "no_closure", "closure")
"""Metric verdict per grasp at a friction ``f``: collision, empty, no force closure at
``f`` (``mu = -1`` or ``mu > f``), force closure at ``f``."""


@dataclasses.dataclass
class Verdicts:
  """The metric's verdicts on ``N`` grasps (input row order).

  Attributes:
    object: int ``(N,)`` scene index of the assigned object.
    collision, empty: bool ``(N,)``.
    mu: float ``(N,)`` force-closure coefficient (-1: none, or collision / empty).
  """

  object: np.ndarray
  collision: np.ndarray
  empty: np.ndarray
  mu: np.ndarray

  def classes(self, friction: float) -> np.ndarray:
    """str ``(N,)``: each grasp's :data:`METRIC_CLASSES` entry at ``friction``."""
    out = np.full(len(self.mu), "no_closure", dtype="<U16")
    out[(self.mu > 0) & (self.mu <= friction + 1e-9)] = "closure"
    out[self.empty] = "empty"
    out[self.collision] = "collision"
    return out


def metric_verdicts(dataset, scene: int, frame: int, rows) -> Verdicts:
  """The evaluator's verdict on every row of ``rows (N, 17)`` (camera frame of ``frame``).

  Runs :func:`~graspjax.evaluation.evaluator.evaluate_scene` with NMS off
  (``nms_translation = 0``: no two grasps are closer than 0) and the top-k limits at
  ``N``, so every grasp is assigned, collision-checked and force-closure-tested exactly
  as the metric does for the grasps it scores. The row index travels in the object-id
  column, which the metric does not read.
  """
  rows = np.array(rows, np.float32, copy=True).reshape(-1, 17)
  n = len(rows)
  if n == 0:
    return Verdicts(np.zeros(0, np.int64), np.zeros(0, bool), np.zeros(0, bool), np.zeros(0))
  rows[:, 16] = np.arange(n, dtype=np.float32)
  cfg = ev.EvalConfig(top_k=n, per_object_top=n, nms_translation=0.0)
  res = ev.evaluate_scene(dataset, None, scene, [frame], cfg, grasps_by_frame={frame: rows})
  img = res.images[0]
  idx = np.rint(img.grasps[:, 16]).astype(np.int64)
  if len(idx) != n or len(np.unique(idx)) != n:
    raise RuntimeError(f"metric_verdicts: the evaluator kept {len(np.unique(idx))} of {n} grasps "
                       "(expected all with NMS and top-k off)")
  out = Verdicts(np.zeros(n, np.int64), np.zeros(n, bool), np.zeros(n, bool), np.zeros(n))
  out.object[idx], out.collision[idx], out.empty[idx], out.mu[idx] = (
    img.object, img.collision, img.empty, img.mu)
  return out


def confusion(verdicts: Verdicts, success, reasons, friction: float) -> dict:
  """Cross the metric's verdicts with simulated outcomes.

  Args:
    verdicts: :class:`Verdicts` of ``N`` grasps.
    success: bool ``(N,)`` simulated success; reasons: str ``(N,)`` simulated outcome
      (:data:`graspjax.sim.attempt.REASONS`).
    friction: the friction of the simulation (the metric's threshold).

  Returns: dict with ``table`` (``{metric class: {sim reason: count}}``), ``binary``
  (``{'metric_good_sim_ok', 'metric_good_sim_fail', 'metric_bad_sim_ok',
  'metric_bad_sim_fail'}`` counts), ``agreement`` (fraction of grasps where the two
  agree), ``precision`` (P(sim ok | metric good)), ``recall`` (P(metric good | sim ok))
  and ``n``.
  """
  success = np.asarray(success, bool)
  reasons = np.asarray(reasons).astype(str)
  cls = verdicts.classes(friction)
  good = cls == "closure"
  table = {c: {r: int(np.sum((cls == c) & (reasons == r))) for r in REASONS if r != "skipped"}
           for c in METRIC_CLASSES}
  tp, fp = int(np.sum(good & success)), int(np.sum(good & ~success))
  fn, tn = int(np.sum(~good & success)), int(np.sum(~good & ~success))
  n = len(success)
  return {
    "n": n, "friction": float(friction), "table": table,
    "binary": {"metric_good_sim_ok": tp, "metric_good_sim_fail": fp,
               "metric_bad_sim_ok": fn, "metric_bad_sim_fail": tn},
    "agreement": (tp + tn) / n if n else None,
    "precision": tp / (tp + fp) if tp + fp else None,
    "recall": tp / (tp + fn) if tp + fn else None,
  }


def merge(confusions) -> dict:
  """Sum several :func:`confusion` results (same friction) into one."""
  confusions = list(confusions)
  if not confusions:
    raise ValueError("merge: nothing to merge")
  table = {c: {r: sum(x["table"][c][r] for x in confusions) for r in confusions[0]["table"][c]}
           for c in confusions[0]["table"]}
  binary = {k: sum(x["binary"][k] for x in confusions) for k in confusions[0]["binary"]}
  n = sum(x["n"] for x in confusions)
  tp, fp = binary["metric_good_sim_ok"], binary["metric_good_sim_fail"]
  fn, tn = binary["metric_bad_sim_ok"], binary["metric_bad_sim_fail"]
  return {"n": n, "friction": confusions[0]["friction"], "table": table, "binary": binary,
          "agreement": (tp + tn) / n if n else None,
          "precision": tp / (tp + fp) if tp + fp else None,
          "recall": tp / (tp + fn) if tp + fn else None}


def format_table(result: dict) -> str:
  """Markdown table of a :func:`confusion` result (rows: metric verdict; columns: sim)."""
  cols = [r for r in next(iter(result["table"].values()))]
  lines = ["| metric \\ sim | " + " | ".join(cols) + " | total |",
           "|---|" + "---:|" * (len(cols) + 1)]
  for c, row in result["table"].items():
    lines.append(f"| {c} | " + " | ".join(str(row[r]) for r in cols) + f" | {sum(row.values())} |")
  b = result["binary"]
  pct = lambda v: "n/a" if v is None else f"{100 * v:.1f}%"  # noqa: E731
  lines.append("")
  lines.append(f"friction {result['friction']}: {result['n']} grasps; metric good & sim ok "
               f"{b['metric_good_sim_ok']}, metric good & sim fail {b['metric_good_sim_fail']}, "
               f"metric bad & sim ok {b['metric_bad_sim_ok']}, metric bad & sim fail "
               f"{b['metric_bad_sim_fail']}; agreement {pct(result['agreement'])}, "
               f"P(sim ok | metric good) {pct(result['precision'])}, "
               f"P(metric good | sim ok) {pct(result['recall'])}")
  return "\n".join(lines)


def label_agreement(dataset, scenes, frames, cfg=None, per_frame: int = 200, seed: int = 0,
                    fric_coef_thresh: float = 1.2, progress: bool = False) -> dict:
  """Agreement on ground-truth label grasps: simulate a sample of each frame's label
  grasps (:meth:`~graspjax.data.graspnet.GraspNetDataset.scene_grasps` with ``0 < mu <=
  fric_coef_thresh``, no scene collision) and compare with the metric's verdicts.

  Args:
    dataset: GraspNetDataset; scenes, frames: ids.
    cfg: :class:`graspjax.sim.scene.SimConfig` (its friction is the comparison's).
    per_frame: grasps sampled per frame (uniformly, without replacement, seeded).
    seed: sampling seed (the sample depends on it and on (scene, frame) only).

  Returns: :func:`merge` of the per-frame :func:`confusion` results, plus ``seconds``
  (simulation wall time) and ``attempts``.
  """
  cfg = cfg or scene_lib.SimConfig()
  parts, sim_seconds, attempts = [], 0.0, 0
  for s in scenes:
    sim, _ = scene_lib.load_scene(dataset, s, frames[0], cfg)
    for f in frames:
      rows = dataset.scene_grasps(s, f, fric_coef_thresh=fric_coef_thresh).to_array()
      rng = np.random.default_rng([seed, s, f])
      rows = rows[np.sort(rng.permutation(len(rows))[:per_frame])]
      verdicts = metric_verdicts(dataset, s, f, rows)
      cam_to_world = scene_lib.frame_to_world(dataset, s, f)
      _, poses = dataset.object_poses(s, f)
      sim.set_object_poses(cam_to_world @ np.asarray(poses, np.float64))
      start = time.perf_counter()
      res = run_lib.simulate_rows(sim, cam_to_world, rows)
      sim_seconds += time.perf_counter() - start
      attempts += len(rows)
      parts.append(confusion(verdicts, res.success, res.reason, cfg.friction))
      if progress:
        print(f"scene {s:04d} frame {f:04d}: {len(rows)} grasps, sim ok {int(res.success.sum())}",
              flush=True)
  out = merge(parts)
  out.update(seconds=sim_seconds, attempts=attempts)
  return out


def dump_agreement(dataset, dump, sim_out, scenes, frames, friction: float) -> dict:
  """Agreement on a method's own grasps: every dump row a ``graspjax simulate`` run in
  ``sim_out`` attempted (its ``attempted`` mask; with ``--top-k`` the metric's top
  grasps), crossed with the metric's verdicts on the same rows.

  Args:
    dataset: GraspNetDataset (its camera is the dump's); dump: the dump folder.
    sim_out: the simulate output folder (``OUT/scene_XXXX/<camera>/NNNN.npz``).
    scenes, frames: the images to read; each must have a dump file and a simulated frame.
    friction: the friction the simulation ran at (the metric's threshold).

  Returns: :func:`merge` of the per-frame :func:`confusion` results (frames with no
  attempted row are skipped; ``n`` 0 when none was attempted anywhere).

  Raises: FileNotFoundError naming a missing simulated frame; ValueError when a simulated
  frame's rows do not match its dump file's.
  """
  parts = []
  for s in scenes:
    for f in frames:
      rows = run_lib.read_frame_grasps(dump, s, dataset.camera, f)
      path = run_lib.frame_path(sim_out, s, dataset.camera, f)
      if not path.is_file():
        raise FileNotFoundError(f"{path}: no simulated frame (run graspjax simulate on {dump} "
                                f"for scene {s}, frame {f})")
      with np.load(path) as z:
        success, reason, attempted = z["success"], z["reason"], z["attempted"].astype(bool)
      if len(attempted) != len(rows):
        raise ValueError(f"{path}: {len(attempted)} simulated rows, but the dump file has "
                         f"{len(rows)} (a simulation of another dump?)")
      if not attempted.any():
        continue
      verdicts = metric_verdicts(dataset, s, f, rows[attempted])
      parts.append(confusion(verdicts, success[attempted], reason[attempted], friction))
  if not parts:
    return {"n": 0, "friction": float(friction), "table": {}, "binary": {}, "agreement": None,
            "precision": None, "recall": None}
  return merge(parts)
