"""The authors' released grasp search (RGB Matters), reimplemented in numpy as it ships.

What the release does (GouMinghao/rgb_matters ``rgbd_graspnet/data/utils/convert.py``
``convert_grasp`` with its ``ModelFreeCollisionDetector`` from
``rgbd_graspnet/data/utils/collision.py``, the CPU class of graspnet-baseline's
``utils/collision_detector.py``), read from the public sources and rewritten here (no
code copied); docs/method.md, "The authors' released search", lists how it
differs from the paper:

1. The search cloud is the full-resolution frame's point cloud (inside a workspace box:
   the ground-truth foreground's bounding box in the table frame + 2 cm), voxel
   down-sampled at 5 mm (open3d ``voxel_down_sample``: the mean of the points of every
   occupied voxel; :func:`voxel_down_sample`).
2. Every candidate (contact point ``p``, rotation ``R``) is expanded to the grid
   ``widths x delta_depths`` (as shipped: one width, 0.10 m, and shifts -0.01, 0, 0.01 m)
   with translation ``p + (0, 0, delta)``: the shift is along the CAMERA z axis, not the
   approach. Grasp depth 0.04 m, height 0.02 m.
3. All expanded grasps are checked against the whole voxelised cloud at once (points in
   the gripper frame ``(q - t) R``): finger length 0.06 m and thickness 0.01 m, so the
   fingers span ``depth - 0.06 < x < depth``, the palm ``depth - 0.07 < x <= depth - 0.06``
   and a "shifting" corridor behind it ``depth - 0.07 - approach_dist < x <= depth - 0.07``
   (``approach_dist`` 0.05 m, at least the finger width), all ``|z| < height/2`` and
   within the fingers' outer faces in ``y``. Collision: (points in fingers + palm +
   corridor) / (their volume in 5 mm voxels) > ``collision_thresh`` (0.001: two points
   or more). Empty: (points between the fingers) / (that volume in voxels) <
   ``empty_thresh`` (0.01: fewer than 10 points at width 0.10 m).
4. Survivors are scored ``score + width / 10 - delta`` and go through grasp NMS (3 cm,
   30 degrees); within one candidate that keeps the best-scored survivor, i.e. the
   SMALLEST shift (toward the camera) and then the widest opening. Here the per-candidate
   choice is made directly (:func:`select`); the NMS across candidates is the detector's
   stage, timed with neither side.

:class:`ReleasedSearch` holds every one of these choices as a field, so the same code
also runs the paper's predicate (``exact_predicate``: no voxels, any point collides,
fewer than ``n_min`` points is empty, shifts along the approach, the metric's box sizes,
the paper's selection) and must then give graspjax.search.fas.fas's decisions on covered
candidates. The only change to the release's computation is that the grasps are
processed in chunks (``chunk_elements`` grasp-point pairs at a time) to bound memory;
the release builds one ``(grasps, points, 3)`` array.

graspjax's own jitted version of this search is graspjax/search/released.py (the detector's
``DetectorConfig.search = 'released'``); :func:`from_config` sets this port to one of its
configs, and tests/test_released.py checks that the two agree.
"""

from __future__ import annotations

import dataclasses
import os
import sys
import time
from pathlib import Path
from typing import Literal

import numpy as np


@dataclasses.dataclass(frozen=True)
class ReleasedSearch:
  """One configuration of the released search (lengths in metres).

  Attributes:
    widths, deltas: the grid (shipped: (0.10,) x (-0.01, 0.0, 0.01)).
    shift: 'camera_z' (shipped) or 'approach' (the paper) axis of the delta shift.
    grasp_depth: the grasps' depth (shipped 0.04); fingertips at ``x = grasp_depth``.
    height: jaw thickness (0.02). finger_width: 0.01. finger_length: 0.06.
    approach_dist: length of the corridor behind the palm (shipped 0.05, clamped below
      by ``finger_width`` as shipped); ``None`` = no corridor (not possible in the
      release; for the exact-predicate check only).
    rule: 'density' (shipped: thresholds on point counts over box volumes in voxels)
      or 'exact' (any point collides, fewer than ``n_min`` points inside is empty).
    collision_thresh, empty_thresh, voxel: the density rule's parameters (voxel size is
      also the down-sampling size); ``voxel = 0`` = no down-sampling.
    n_min: the exact rule's empty threshold.
    select: 'released' (smallest shift, then widest: ``score + w/10 - delta``) or
      'paper' (largest delta, then smallest width).
    chunk_elements: grasp-point pairs evaluated per numpy call (memory bound).
  """

  widths: tuple[float, ...] = (0.10,)
  deltas: tuple[float, ...] = (-0.01, 0.0, 0.01)
  shift: Literal["camera_z", "approach"] = "camera_z"
  grasp_depth: float = 0.04
  height: float = 0.02
  finger_width: float = 0.01
  finger_length: float = 0.06
  approach_dist: float | None = 0.05
  rule: Literal["density", "exact"] = "density"
  collision_thresh: float = 0.001
  empty_thresh: float = 0.01
  voxel: float = 0.005
  n_min: int = 10
  select: Literal["released", "paper"] = "released"
  chunk_elements: int = 1 << 18


SHIPPED = ReleasedSearch()


def from_config(config) -> ReleasedSearch:
  """This port set to a :class:`graspjax.search.released.ReleasedConfig` (the jitted search of
  ``DetectorConfig.search = 'released'``): the same grid, shift axis, boxes, density
  thresholds, voxel size and selection; the port is that search's slow numpy twin
  (float64, the whole voxel cloud per grasp, no buffers)."""
  return ReleasedSearch(
    widths=tuple(config.widths), deltas=tuple(config.deltas), shift=config.shift,
    grasp_depth=config.grasp_depth, height=config.height, finger_width=config.finger_width,
    finger_length=config.finger_length, approach_dist=config.approach_dist, rule="density",
    collision_thresh=config.collision_thresh, empty_thresh=config.empty_thresh,
    voxel=config.voxel, select=config.select)


def paper_grid(search: ReleasedSearch = SHIPPED) -> ReleasedSearch:
  """The release's search at the paper's 10 widths x 5 deltas (still camera-z shifts,
  density rule, voxels, released selection)."""
  return dataclasses.replace(search, widths=tuple(round(0.01 * i, 2) for i in range(1, 11)),
                             deltas=(-0.02, -0.01, 0.0, 0.01, 0.02))


def exact_predicate(fas_config) -> ReleasedSearch:
  """The release's code path set to graspjax's predicate for ``fas_config`` (a
  graspjax.search.fas.FASConfig without corridor): the same boxes, grid, shift axis, rule and
  selection, on the undecimated cloud."""
  if fas_config.corridor_length > 0:
    raise ValueError("exact_predicate: FASConfig.corridor_length > 0 has no released equivalent")
  return ReleasedSearch(
    widths=tuple(fas_config.widths), deltas=tuple(fas_config.deltas), shift="approach",
    grasp_depth=fas_config.grasp_depth, height=fas_config.height,
    finger_width=fas_config.finger_width,
    finger_length=fas_config.grasp_depth + fas_config.depth_base, approach_dist=None,
    rule="exact", voxel=0.0, n_min=fas_config.n_min, select="paper")


def voxel_down_sample(points, voxel: float):
  """open3d's ``PointCloud.voxel_down_sample``: the mean of the points in every occupied
  voxel of side ``voxel`` (grid anchored at the cloud's minimum minus half a voxel).

  Args:
    points: ``(N, 3)`` metres. voxel: m.

  Returns: float64 ``(M, 3)`` voxel means, in lexicographic voxel order (open3d's order
  differs; the set is the same).
  """
  pts = np.asarray(points, np.float64)
  if len(pts) == 0 or voxel <= 0:
    return pts.copy()
  lo = pts.min(0) - voxel * 0.5
  key = np.floor((pts - lo) / voxel).astype(np.int64)
  _, inverse, counts = np.unique(key, axis=0, return_inverse=True, return_counts=True)
  inverse = inverse.reshape(-1)
  out = np.zeros((len(counts), 3))
  for j in range(3):
    out[:, j] = np.bincount(inverse, weights=pts[:, j], minlength=len(counts))
  return out / counts[:, None]


def workspace_cloud(depth, K, table_origin, table_axes, foreground_height: float = 0.003,
                    outlier: float = 0.02):
  """The release's ``load_cloud``: the frame's valid points inside the foreground's
  bounding box in the table frame, grown by ``outlier`` (2 cm as shipped).

  The release takes the foreground from the ground-truth segmentation; a synthetic frame
  has none, so here the foreground is every point more than ``foreground_height`` above
  the table plane (``table_axes[:, 2]`` is its normal, toward the camera).

  Args:
    depth: ``(H, W)`` m (0 invalid); K ``(3, 3)``; table_origin ``(3,)`` a point of the
      table's top plane and table_axes ``(3, 3)`` its frame, both in the camera frame.

  Returns: float64 ``(N, 3)`` camera-frame points.
  """
  cloud = depth_cloud(depth, K)
  local = (cloud - np.asarray(table_origin, np.float64)) @ np.asarray(table_axes, np.float64)
  fg = local[local[:, 2] > foreground_height]
  if len(fg) == 0:
    return cloud
  lo, hi = fg.min(0) - outlier, fg.max(0) + outlier
  keep = np.all((local > lo) & (local < hi), axis=1)
  return cloud[keep]


def depth_cloud(depth, K):
  """Valid pixels of a depth image as camera-frame points, float64 ``(N, 3)`` (graspnetAPI
  ``create_point_cloud_from_depth_image``, depth already in metres)."""
  depth = np.asarray(depth, np.float64)
  K = np.asarray(K, np.float64)
  h, w = depth.shape
  v, u = np.mgrid[0:h, 0:w].astype(np.float64)
  keep = (depth > 0) & np.isfinite(depth)
  z = depth[keep]
  return np.stack([(u[keep] - K[0, 2]) * z / K[0, 0], (v[keep] - K[1, 2]) * z / K[1, 1], z], -1)


def grid_grasps(points, rotations, search: ReleasedSearch):
  """Expand candidates to the (width, delta) grid as ``convert_grasp`` does.

  Args:
    points: ``(N, 3)`` contact points; rotations ``(N, 3, 3)``.

  Returns: ``(translation (N, G, 3), width (G,), delta (G,))``, float64, with
  ``G = len(widths) * len(deltas)`` in ``product(widths, deltas)`` order.
  """
  points = np.asarray(points, np.float64)
  rotations = np.asarray(rotations, np.float64)
  width = np.repeat(np.asarray(search.widths, np.float64), len(search.deltas))
  delta = np.tile(np.asarray(search.deltas, np.float64), len(search.widths))
  if search.shift == "camera_z":
    axis = np.broadcast_to(np.array([0.0, 0.0, 1.0]), points.shape)
  elif search.shift == "approach":
    axis = rotations[:, :, 0]
  else:
    raise ValueError(f"ReleasedSearch.shift: expected 'camera_z' or 'approach', got {search.shift!r}")
  return points[:, None, :] + delta[None, :, None] * axis[:, None, :], width, delta


def detect(cloud, translation, rotation, width, search: ReleasedSearch):
  """``ModelFreeCollisionDetector.detect(..., return_empty_grasp=True)`` for M grasps.

  Args:
    cloud: ``(P, 3)`` search cloud (already down-sampled). translation ``(M, 3)``,
      rotation ``(M, 3, 3)``, width ``(M,)``.

  Returns: ``(collision (M,), empty (M,))`` bool.
  """
  fw, fl, d, h = search.finger_width, search.finger_length, search.grasp_depth, search.height
  m = len(translation)
  collision = np.zeros(m, bool)
  empty = np.zeros(m, bool)
  step = max(1, search.chunk_elements // max(len(cloud), 1))
  approach = None if search.approach_dist is None else max(search.approach_dist, fw)
  for s in range(0, m, step):
    t, r, w = translation[s:s + step], rotation[s:s + step], width[s:s + step, None]
    q = np.matmul(cloud[None, :, :] - t[:, None, :], r)  # (m, P, 3) gripper frame
    x, y, z = q[..., 0], q[..., 1], q[..., 2]
    in_h = (z > -h / 2) & (z < h / 2)
    in_len = (x > d - fl) & (x < d)
    outer = (y > -(w / 2 + fw)) & (y < w / 2 + fw)
    left_in, right_in = y < -w / 2, y > w / 2
    fingers = in_h & in_len & outer & (left_in | right_in)
    palm = in_h & outer & (x <= d - fl) & (x > d - fl - fw)
    occupied = fingers | palm
    if approach is not None:
      occupied |= in_h & outer & (x <= d - fl - fw) & (x > d - fl - fw - approach)
    inner = (in_h & in_len & ~left_in & ~right_in).sum(1)
    n_occ = occupied.sum(1)
    if search.rule == "density":
      v3 = search.voxel ** 3
      finger_vol = h * fl * fw / v3
      palm_vol = h * (w[:, 0] + 2 * fw) * fw / v3
      corridor_vol = h * (w[:, 0] + 2 * fw) * (approach or 0.0) / v3
      volume = 2 * finger_vol + palm_vol + corridor_vol
      collision[s:s + step] = n_occ / (volume + 1e-6) > search.collision_thresh
      empty[s:s + step] = inner / (h * fl * w[:, 0] / v3) < search.empty_thresh
    elif search.rule == "exact":
      collision[s:s + step] = n_occ > 0
      empty[s:s + step] = inner < search.n_min
    else:
      raise ValueError(f"ReleasedSearch.rule: expected 'density' or 'exact', got {search.rule!r}")
  return collision, empty


def select(feasible, width, delta, search: ReleasedSearch):
  """Per candidate, the chosen grid entry among the feasible ones.

  Args:
    feasible: ``(N, G)`` bool; width, delta ``(G,)``.

  Returns: ``(valid (N,), index (N,))`` (index 0 where invalid).
  """
  if search.select == "released":
    key = width / 10 - delta  # convert_grasp's score on top of the candidate's
  elif search.select == "paper":
    key = delta * 1000 - width  # deepest first, then narrowest (deltas are >= 1 mm apart)
  else:
    raise ValueError(f"ReleasedSearch.select: expected 'released' or 'paper', got {search.select!r}")
  score = np.where(feasible, key[None, :], -np.inf)
  return feasible.any(1), np.argmax(score, 1)


def released_search(cloud, points, rotations, search: ReleasedSearch = SHIPPED,
                    downsampled: bool = False):
  """The whole released search for ``N`` candidates of one frame.

  Args:
    cloud: ``(P, 3)`` the frame's search cloud BEFORE down-sampling (the release
      down-samples per frame; timed here), or after it with ``downsampled=True``.
    points: ``(N, 3)`` contact points; rotations ``(N, 3, 3)``.

  Returns: dict of ``valid (N,)`` bool, ``width (N,)``, ``delta (N,)``,
  ``translation (N, 3)`` (0 where invalid), ``cloud_points`` (after down-sampling).
  """
  cloud = np.asarray(cloud, np.float64)
  if search.voxel > 0 and not downsampled:
    cloud = voxel_down_sample(cloud, search.voxel)
  t, width, delta = grid_grasps(points, rotations, search)
  n, g = t.shape[:2]
  rot = np.repeat(np.asarray(rotations, np.float64), g, axis=0)
  collision, empty = detect(cloud, t.reshape(-1, 3), rot, np.tile(width, n), search)
  feasible = ~(collision | empty).reshape(n, g)
  valid, k = select(feasible, width, delta, search)
  rows = np.arange(n)
  return {"valid": valid, "width": np.where(valid, width[k], 0.0),
          "delta": np.where(valid, delta[k], 0.0),
          "translation": np.where(valid[:, None], t[rows, k], 0.0), "cloud_points": len(cloud)}


def released_search_cropped(cloud, points, rotations, search: ReleasedSearch):
  """:func:`released_search` one candidate at a time on the points within reach of it
  (a ball that contains every box at every grid entry): the same decisions, for checks
  on large undecimated clouds (not a timing of the release)."""
  cloud = voxel_down_sample(cloud, search.voxel) if search.voxel > 0 else np.asarray(cloud, np.float64)
  fw, fl, d = search.finger_width, search.finger_length, search.grasp_depth
  back = fl + fw + (0.0 if search.approach_dist is None else max(search.approach_dist, fw))
  reach = (np.sqrt(max(abs(d), abs(d - back)) ** 2 + (max(search.widths) / 2 + fw) ** 2
                   + (search.height / 2) ** 2) + max(map(abs, search.deltas)) + 1e-6)
  out = {k: [] for k in ("valid", "width", "delta", "translation")}
  for p, r in zip(np.asarray(points, np.float64), np.asarray(rotations, np.float64)):
    near = cloud[np.sum((cloud - p) ** 2, 1) < reach * reach]
    res = released_search(near, p[None], r[None], search, downsampled=True)
    for k in out:
      out[k].append(res[k][0])
  return {k: np.asarray(v) for k, v in out.items()}


# ------------------------------------------------------------------ benchmark


def benchmark(sizes, n_candidates: int = 1000, reps: int = 3, seed: int = 0, config=None):
  """The detector's jitted released search (graspjax.search.released, ``DetectorConfig.search =
  'released'``) against this port, interleaved, on the same frame and candidates.

  Per image size: one synthetic tabletop frame (tests/test_fas_scenes.synthetic_frame,
  GraspNet Kinect K scaled to the size; the search cloud is the whole frame, voxelised
  at 5 mm, as the switch does) and ``n_candidates`` random candidates
  (tests/test_fas_scenes.random_candidates). J = graspjax.search.released.released_search
  (jitted, compiled first; includes the per-frame voxelisation), N = this port
  (:func:`released_search` with :func:`from_config`; includes its voxelisation), timed
  J, N, J, N, ... Agreement: fraction of candidates where J's (valid, width, delta,
  translation) equal N's, on the candidates J covers; J's covered fraction.

  Returns a JSON-able dict.
  """
  import subprocess

  import jax
  import jax.numpy as jnp

  from fas import kinect_K  # experiments/benchmarks/fas.py
  from graspjax.search import released
  from test_fas_scenes import random_candidates, synthetic_frame

  config = released.ReleasedConfig() if config is None else config
  dev = jax.devices()[0]
  out = {"benchmark": "released_search", "device": f"{dev.platform}:{dev.device_kind}",
         "cpu_count": os.cpu_count(), "jax": jax.__version__, "numpy": np.__version__,
         "candidates_per_image": n_candidates, "reps": reps, "config": dataclasses.asdict(config),
         "frame": "tests/test_fas_scenes.synthetic_frame, GraspNet Kinect K scaled", "sizes": {}}
  fn = jax.jit(released.released_search, static_argnames="config")
  twin = from_config(config)
  for hw in sizes:
    uptime = subprocess.run(["uptime"], capture_output=True, text=True).stdout.strip()
    rec = {"uptime_at_start": uptime}
    depth, K, _ = synthetic_frame(seed, hw, kinect_K(hw))
    pts, rot, _ = random_candidates(depth, K, n_candidates, seed=seed + 1, grid_hw=(72, 96))
    args = tuple(jnp.asarray(a) for a in (depth, K, pts, rot))
    t = time.perf_counter()
    jax.block_until_ready(fn(*args, config=config))
    rec["jit_first_call_s"] = round(time.perf_counter() - t, 2)
    def run_jit():
      return jax.tree.map(np.asarray, jax.block_until_ready(fn(*args, config=config)))

    methods = {"J_graspjax_released_jit": run_jit,
               "N_numpy_port": lambda: released_search(depth_cloud(depth, K), pts, rot, twin)}
    runs = {k: [] for k in methods}
    results = {}
    for _ in range(reps):
      for name, f in methods.items():
        t = time.perf_counter()
        results[name] = f()
        runs[name].append(time.perf_counter() - t)
    med = {k: float(np.median(v)) for k, v in runs.items()}
    j, n = results["J_graspjax_released_jit"], results["N_numpy_port"]
    cov = j.covered
    same = (j.valid == n["valid"]) & (~j.valid | (
      np.isclose(j.width, n["width"], atol=1e-7) & np.isclose(j.delta, n["delta"], atol=1e-7)
      & np.all(np.isclose(j.translation, n["translation"], atol=1e-6), 1)))
    rec.update({"image_hw": list(hw), "valid_pixels": int((depth > 0).sum()),
                "voxels": int(n["cloud_points"]),
                "ms_per_image": {k: round(1000 * v, 1) for k, v in med.items()},
                "runs_s": {k: [round(x, 3) for x in v] for k, v in runs.items()},
                "port_over_jit": round(med["N_numpy_port"] / med["J_graspjax_released_jit"], 1),
                "J_covered_fraction": float(cov.mean()),
                "J_equals_N_on_covered": float(same[cov].mean()),
                "uncovered_rejected": bool(not j.valid[~cov].any()),
                "accepted_fraction": {"J": float(j.valid.mean()), "N": float(n["valid"].mean())}})
    out["sizes"][f"{hw[0]}x{hw[1]}"] = rec
  return out


def main(argv=None):
  import argparse
  import json

  ap = argparse.ArgumentParser(description=benchmark.__doc__.split("\n")[0])
  ap.add_argument("--sizes", default="360x640,720x1280", help="HxW[,HxW...]")
  ap.add_argument("--candidates", type=int, default=1000)
  ap.add_argument("--reps", type=int, default=3)
  ap.add_argument("--seed", type=int, default=0)
  ap.add_argument("--set", dest="overrides", action="append", default=[],
                  help="ReleasedConfig field=value (repeatable), e.g. max_slab=8192")
  ap.add_argument("--out", help="also write the JSON here")
  a = ap.parse_args(argv)
  from graspjax import config as config_lib
  from graspjax.search import released
  from graspjax.io import atomic_write_text

  config = config_lib.apply_overrides(released.ReleasedConfig(), a.overrides)
  sizes = [tuple(int(v) for v in s.split("x")) for s in a.sizes.split(",")]
  text = json.dumps(benchmark(sizes, a.candidates, a.reps, a.seed, config), indent=2)
  print(text)
  if a.out:
    atomic_write_text(a.out, text + "\n")


if __name__ == "__main__":
  ROOT = Path(__file__).resolve().parents[2]
  for p in (ROOT / "tests", ROOT, ROOT / "experiments" / "benchmarks"):
    sys.path.insert(0, str(p))
  main()
