"""The GraspNet AP metric (graspnetAPI's ``GraspNetEval``), vectorised over grasps and images.

Follows ``graspnetAPI/graspnet_eval.py`` + ``utils/eval_utils.py`` step by step
(docs/metric.md, "The metric, step by step"), per image:

1. clip width to ``[0, max_width]``;
2. grasp NMS (:func:`graspjax.grasps.nms`, the official rule);
3. assign each grasp to the object owning the nearest model point (model points =
   ``nontextured.ply`` voxelised at 8 mm with Open3D's rule, :func:`voxel_down_sample`,
   moved by the frame's annotated pose);
4. keep each object's 10 best, then those at or above the 50th best score overall;
5. collision / emptiness (:mod:`graspjax.evaluation.collision`) against all model points
   plus the table slab, cropped per object to its bounding box +- 5 cm (float64, as the
   toolkit: see :func:`batched_collision`);
6. force closure on the object's SDF (:mod:`graspjax.evaluation.force_closure`, float64,
   contacts once for all mu);
7. P@k for k = 1..50 and mu in 0.2..1.2 over the kept grasps sorted by score.

Speed comes from batching: the scene's model points, KD-trees and SDFs are loaded once;
collision runs one jit call per image; force closure runs one batched call per object
for all images of the scene.

Ties in predicted scores are ordered as the toolkit orders them (its unstable sorts are
replayed by :mod:`graspjax.evaluation.tie_order`), and poses and grasps reach the contact
search with the toolkit's bits (see force_closure), so results match image by image also
when the camera moves (tests/test_evaluation_poses.py). Known differences from the
official toolkit (see tests/test_evaluation_scene.py): out-of-grid SDF samples (see
force_closure), and this evaluator accepts empty images (the toolkit crashes on them)
and scores them 0.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import warnings
import xml.etree.ElementTree as ET
from typing import Iterable, Sequence

import jax
import numpy as np
import trimesh
from scipy.spatial import cKDTree
from tqdm import tqdm

from graspjax import grasps as grasps_lib
from graspjax import io as io_lib
from graspjax.evaluation import collision as collision_lib
from graspjax.evaluation import force_closure as fc
from graspjax.evaluation import tie_order
from graspjax.grasps import Grasps
from graspjax.padding import padded_size

MU_LIST = (0.2, 0.4, 0.6, 0.8, 1.0, 1.2)
"""Friction coefficients of the P@k columns (res[..., j] is mu = MU_LIST[j])."""

NUM_FRAMES = 256


class EvaluationError(ValueError):
  """Bad or missing evaluator input (the message names the file and what was expected)."""


@dataclasses.dataclass(frozen=True)
class EvalConfig:
  """Settings of the official metric (defaults are graspnetAPI's)."""

  top_k: int = 50
  per_object_top: int = 10
  max_width: float = 0.1
  voxel_size: float = 0.008
  nms_translation: float = 0.03
  nms_rotation_deg: float = 30.0
  outlier: float = 0.05
  empty_thresh: int = 10
  fc_chunk: int = 2048


# ------------------------------------------------------------------------- geometry


def voxel_down_sample(points: np.ndarray, voxel_size: float) -> np.ndarray:
  """Open3D's ``PointCloud.voxel_down_sample``: the mean of the points in each voxel.

  Voxels are anchored at ``min(points) - voxel_size / 2``; index ``floor((p - anchor) /
  voxel_size)``. Returns float64 ``(M, 3)`` (voxel order, which Open3D leaves
  unspecified, is sorted by voxel index here).
  """
  p = np.asarray(points, np.float64)
  if len(p) == 0:
    return p.reshape(0, 3)
  anchor = p.min(axis=0) - voxel_size * 0.5
  idx = np.floor((p - anchor) / voxel_size).astype(np.int64)
  _, inverse, counts = np.unique(idx, axis=0, return_inverse=True, return_counts=True)
  inverse = inverse.reshape(-1)
  sums = np.zeros((len(counts), 3))
  np.add.at(sums, inverse, p)
  return sums / counts[:, None]


def table_points(grid_size: float = 0.008) -> np.ndarray:
  """graspnetAPI's table slab: ``create_table_points(1, 1, 0.05, -0.5, -0.5, -0.05)``.

  A 1 m x 1 m x 5 cm grid, top at table z = 0, in the table frame; float64 ``(T, 3)``.
  """
  lx, ly, lz = 1.0, 1.0, 0.05
  xmap = np.linspace(0, lx, int(lx / grid_size))
  ymap = np.linspace(0, ly, int(ly / grid_size))
  zmap = np.linspace(0, lz, int(lz / grid_size))
  xmap, ymap, zmap = np.meshgrid(xmap, ymap, zmap, indexing="xy")
  points = np.stack([xmap - 0.5, ymap - 0.5, zmap - 0.05], axis=-1)
  return points.reshape(-1, 3)


def _transform(points, T):
  return points @ T[:3, :3].T + T[:3, 3]


def _toolkit_transform(points, T):
  """graspnetAPI's ``transform_points``: ``(T @ [p; 1])[:3]`` as one ``(4, 4) @ (4, N)``
  product (its rounding; ``T`` keeps its dtype, the points theirs). Returns ``(N, 3)``."""
  points = np.asarray(points)
  homog = np.concatenate([points, np.ones((len(points), 1), points.dtype)], axis=-1)
  return np.matmul(T, homog.T).T[:, :3]


def read_ply_points(path) -> np.ndarray:
  """Vertices of a ``.ply`` file (what ``o3d.io.read_point_cloud`` returns), float64 ``(N, 3)``."""
  try:
    geom = trimesh.load(str(path), process=False)
  except Exception as e:  # noqa: BLE001
    raise EvaluationError(f"{path}: cannot read model points ({e})") from e
  vertices = getattr(geom, "vertices", None)
  if vertices is None or len(vertices) == 0:
    raise EvaluationError(f"{path}: no vertices (expected the model's point cloud / mesh)")
  return np.asarray(vertices, np.float64)


# ------------------------------------------------------------------------ scene data


@dataclasses.dataclass
class SceneModels:
  """The objects of one scene: ids, voxelised model points, KD-trees and SDFs."""

  object_ids: np.ndarray  # (O,) int, frame-0 annotation order
  points: list  # O x (M_i, 3) float64, model frame, voxelised
  trees: list  # O x scipy cKDTree over points
  sdfs: list  # O x SDF (numpy, float64)
  bounds: list  # O x (min (3,), max (3,)) of the model points in the model frame


def load_model(dataset, obj_id: int, voxel_size: float = 0.008):
  """(voxelised points, KD-tree, SDF) of one model, cached per (files, voxel size)."""
  paths = dataset.model_paths(obj_id)
  return _load_model_files(str(paths.ply), str(paths.sdf), float(voxel_size))


@functools.cache
def _load_model_files(ply: str, sdf: str, voxel_size: float):
  pts = voxel_down_sample(read_ply_points(ply), voxel_size)
  return pts, cKDTree(pts), fc.load_sdf(sdf)


def load_scene_models(dataset, scene: int, voxel_size: float = 0.008) -> SceneModels:
  """Models of ``scene`` in the order of its frame-0 annotation (as graspnetAPI)."""
  ids, _ = dataset.object_poses(scene, 0)
  pts, trees, sdfs, bounds = [], [], [], []
  for o in ids:
    p, tree, sdf = load_model(dataset, int(o), voxel_size)
    pts.append(p)
    trees.append(tree)
    sdfs.append(sdf)
    bounds.append((p.min(axis=0), p.max(axis=0)))
  return SceneModels(np.asarray(ids), pts, trees, sdfs, bounds)


# ----------------------------------------------------------------------- per image


@dataclasses.dataclass
class ImageGrasps:
  """The grasps of one image that the metric scores (after NMS and top-k), score-sorted.

  ``grasps`` float32 (K, 17) (width clipped); ``object`` (K,) index into the scene's
  objects; ``collision``, ``empty`` bool (K,); ``mu`` (K,) the force-closure score
  (-1 for collision / empty / no force closure).
  """

  grasps: np.ndarray
  object: np.ndarray
  collision: np.ndarray
  empty: np.ndarray
  mu: np.ndarray


def image_precision(scores_sorted: np.ndarray, top_k: int = 50, mu_list=MU_LIST) -> np.ndarray:
  """P@k: ``(top_k, len(mu_list))``; row k-1 counts ``0 < mu <= mu_j`` in the first k, / k."""
  s = np.asarray(scores_sorted, np.float64)
  mu = np.asarray(mu_list)
  good = (s[:, None] > 0) & (s[:, None] <= mu[None, :] + 1e-9)  # (K, M)
  csum = np.cumsum(good, axis=0)
  k = np.arange(1, top_k + 1)
  idx = np.minimum(k, len(s)) - 1
  counts = csum[idx] if len(s) else np.zeros((top_k, len(mu)))
  return counts / k[:, None]


# ------------------------------------------------------------------------ one scene


@dataclasses.dataclass
class SceneResult:
  """Per-image results of one scene."""

  scene: int
  precision: np.ndarray  # (F, top_k, 6)
  images: list  # F x ImageGrasps (score-sorted)
  object_ids: np.ndarray  # (O,)
  bad_rows: dict  # frame -> number of rows dropped (NaN / improper rotation)
  suspect_rows: dict = dataclasses.field(default_factory=dict)  # reason -> rows (suspect_rows())


GRIPPER_RANGE = {"max_width": 0.10, "max_translation": 5.0}
"""What a grasp of the metric's gripper can hold: widths in (0, 0.10] m (the official
evaluator clips wider ones), heights and depths >= 0, translations within a few metres of
the camera (a dump in millimetres has ``|t|`` in the hundreds)."""


SUSPECT_REASONS = (f"width > {GRIPPER_RANGE['max_width']:.2f} m", "width <= 0", "height < 0",
                   "depth < 0",
                   f"|translation| > {GRIPPER_RANGE['max_translation']:g} m (millimetres?)")
"""The reasons :func:`suspect_rows` counts, in the order it reports them."""


def suspect_rows(arr: np.ndarray, tol: float = 1e-6) -> dict:
  """Rows of an ``(N, 17)`` grasp array outside the gripper's range or in the wrong unit.

  Returns ``{reason: count}`` for the reasons that occur (a row may count under several):
  ``"width > 0.10 m"``, ``"width <= 0"``, ``"height < 0"``, ``"depth < 0"``,
  ``"|translation| > 5 m (millimetres?)"``; widths are compared with ``tol`` slack
  (float32 rounding of 0.10). The metric scores such rows anyway, as graspnetAPI does.
  """
  arr = np.asarray(arr, np.float64).reshape(-1, 17)
  if not len(arr):
    return {}
  width, height, depth = arr[:, 1], arr[:, 2], arr[:, 3]
  far = np.linalg.norm(arr[:, 13:16], axis=1) > GRIPPER_RANGE["max_translation"]
  counts = [int((width > GRIPPER_RANGE["max_width"] + tol).sum()), int((width <= 0).sum()),
            int((height < 0).sum()), int((depth < 0).sum()), int(far.sum())]
  return {k: v for k, v in zip(SUSPECT_REASONS, counts) if v}


def _bad_rows(arr: np.ndarray, tol: float = 1e-3) -> np.ndarray:
  finite = np.all(np.isfinite(arr), axis=1)
  r = np.where(finite[:, None, None], arr[:, 4:13].reshape(-1, 3, 3), np.eye(3)).astype(np.float64)
  ortho = np.abs(r @ np.swapaxes(r, 1, 2) - np.eye(3)).max(axis=(1, 2)) <= tol
  proper = np.abs(np.linalg.det(r) - 1.0) <= tol
  return ~(finite & ortho & proper)


def read_image_grasps(dump, scene: int, camera: str, frame: int, missing_as_empty: bool = False):
  """One dump file as float32 (N, 17) (placeholder row / empty array -> (0, 17)), plus
  the number of rows dropped because they hold NaN/inf or an improper rotation."""
  path = grasps_lib.dump_path(dump, scene, camera, frame)
  if not path.is_file():
    if missing_as_empty:
      return np.zeros((0, 17), np.float32), 0
    raise EvaluationError(f"{path}: dump file does not exist (expected an (N, 17) .npy)")
  arr = grasps_lib.read_dump(path, validate=False)
  if arr.ndim != 2 or arr.shape[1] != 17:
    raise EvaluationError(f"{path}: expected an (N, 17) grasp array, got shape {arr.shape}")
  bad = _bad_rows(arr) if len(arr) else np.zeros(0, bool)
  return arr[~bad], int(bad.sum())


def check_dumps(dump, scenes: Iterable[int], camera: str, frames: Sequence[int]) -> None:
  """Raise :class:`EvaluationError` naming every missing dump file (first 10 shown)."""
  missing = [grasps_lib.dump_path(dump, s, camera, f) for s in scenes for f in frames]
  missing = [p for p in missing if not p.is_file()]
  if missing:
    shown = "\n  ".join(str(p) for p in missing[:10])
    more = f"\n  ... and {len(missing) - 10} more" if len(missing) > 10 else ""
    raise EvaluationError(
      f"{len(missing)} dump file(s) missing (expected DUMP/scene_XXXX/{camera}/NNNN.npy; "
      f"pass --missing-as-empty to score them as empty images):\n  {shown}{more}"
    )


def read_poses(dataset, scene: int, frame: int):
  """``(object_ids (O,), poses float32 (O, 4, 4))`` of a frame's annotation XML, numpy only.

  Same result as ``GraspNetDataset.object_poses`` (tested), without its per-call JAX
  dispatch (this runs 256 times per scene).
  """
  path = dataset.frame_path(scene, "annotations", frame)
  try:
    top = ET.parse(path).getroot()
  except (OSError, ET.ParseError) as e:
    raise EvaluationError(f"{path}: cannot read the annotation XML ({e})") from e
  ids, quats, trans = [], [], []
  for i, obj in enumerate(top.findall("obj")):
    try:
      ids.append(int(obj.find("obj_id").text))
      trans.append([float(v) for v in obj.find("pos_in_world").text.split()])
      quats.append([float(v) for v in obj.find("ori_in_world").text.split()])
      if len(trans[-1]) != 3 or len(quats[-1]) != 4:
        raise ValueError
    except (AttributeError, ValueError):
      raise EvaluationError(
        f"{path}: <obj> #{i}: expected <obj_id>, <pos_in_world> 'x y z' and <ori_in_world> "
        "'w x y z'") from None
  poses = np.tile(np.eye(4, dtype=np.float32), (len(ids), 1, 1))
  for i, q in enumerate(quats):  # graspnetAPI's quaternion -> Euler -> matrix, bit for bit
    poses[i, :3, :3] = fc.graspnetapi_rotation(q)
  poses[:, :3, 3] = np.asarray(trans, np.float64).reshape(-1, 3)
  return np.asarray(ids, np.int64), poses


@functools.cache
def _jit_batched_nms():
  """:func:`graspjax.grasps.nms` vmapped over images and jitted (built once)."""
  return jax.jit(jax.vmap(grasps_lib.nms, in_axes=(0, None, None)), static_argnums=(1, 2))


def batched_nms(arrays: Sequence[np.ndarray], cfg: EvalConfig = EvalConfig()) -> list:
  """The official grasp NMS on many images at once (one vmapped call per chunk of images).

  Args: ``arrays``: per image (N_i, 17) float32. Returns per image the survivors (K_i, 17)
  sorted by descending score (:func:`graspjax.grasps.nms`).
  """
  out = [None] * len(arrays)
  todo = [i for i, a in enumerate(arrays) if len(a)]
  for i, a in enumerate(arrays):
    if not len(a):
      out[i] = np.zeros((0, 17), np.float32)
  if not todo:
    return out
  n = padded_size(max(len(arrays[i]) for i in todo), minimum=16)
  per_call = padded_size((1 << 21) // n)
  for c in range(0, len(todo), per_call):
    idx = todo[c : c + per_call]
    sets = [Grasps.from_array(arrays[i], size=n) for i in idx]
    sets += [Grasps.empty(n)] * (padded_size(len(idx)) - len(idx))  # few distinct batch sizes
    batch = jax.tree.map(lambda *fields: np.stack(fields), *sets)
    kept = jax.device_get(_jit_batched_nms()(batch, float(cfg.nms_translation),
                                             math.radians(cfg.nms_rotation_deg)))
    for k, i in enumerate(idx):
      out[i] = jax.tree.map(lambda field, k=k: field[k], kept).to_array()
  return out


def assign_and_select(arr, models: SceneModels, poses, cfg: EvalConfig):
  """Steps 3-4 on NMS survivors: nearest-model-point owner, per-object and global top-k.

  Returns ``(grasps (K, 17), object (K,))`` in the official order (objects in turn, each
  by descending score).
  """
  if len(arr) == 0:
    return arr, np.zeros((0,), np.int64)
  t = arr[:, 13:16].astype(np.float64)
  dists = []
  for tree, pose in zip(models.trees, poses):
    pose = np.asarray(pose, np.float64)
    local = (t - pose[:3, 3]) @ pose[:3, :3]  # = R^T (t - T): distances are rigid-invariant
    dists.append(tree.query(local)[0])
  owner = np.argmin(np.stack(dists, axis=0), axis=0)
  keep_rows, keep_obj = [], []
  for o in range(len(models.trees)):
    rows = arr[owner == o]
    # graspnetAPI's GraspGroup.sort_by_score: np.argsort(score)[::-1] (its tie order)
    rows = rows[tie_order.numpy_quicksort_argsort(rows[:, 0])[::-1]][: cfg.per_object_top]
    keep_rows.append(rows)
    keep_obj.append(np.full(len(rows), o))
  pre = np.concatenate(keep_rows)
  order = np.argsort(pre[:, 0])[::-1]
  min_score = pre[order[min(cfg.top_k - 1, len(order) - 1)], 0]
  mask = pre[:, 0] >= min_score
  return pre[mask], np.concatenate(keep_obj)[mask]


def _clip_width(arr, cfg):
  arr = np.array(arr, np.float32, copy=True).reshape(-1, 17)
  arr[:, 1] = np.clip(arr[:, 1], 0, cfg.max_width)
  return arr


@functools.cache
def _jit_batched_collision(empty_thresh: int):
  """:func:`graspjax.evaluation.collision.gripper_collision` of (N, 17) grasp groups,
  vmapped over groups and jitted (built once per ``empty_thresh``)."""
  def one(p, m, g):
    return collision_lib.gripper_collision(
      p, g[:, 4:13].reshape(-1, 3, 3), g[:, 13:16], g[:, 1], g[:, 3], point_mask=m,
      empty_thresh=empty_thresh, chunk=g.shape[0])

  return jax.jit(jax.vmap(one))


def batched_collision(points, point_mask, grasps, cfg: EvalConfig):
  """Collision / empty of padded grasp groups, each against its own point set.

  Args: ``points (G, P, 3)`` (m), ``point_mask (G, P)`` bool, ``grasps (G, N, 17)``
  (float32 rows). Returns two bool ``(G, N)`` arrays. One vmapped call per chunk of groups.

  Float64 collision arithmetic: graspnetAPI moves its float64 scene points into each
  gripper frame in float64, and a point within float32 rounding (tens of nm at half a
  metre) of a finger face or of the grasp space's boundary is decided by those bits
  (tests/test_evaluation_precision.py).
  """
  fn = _jit_batched_collision(cfg.empty_thresh)
  g_count, n, _ = grasps.shape
  p = points.shape[1]
  # float64 like graspnetAPI (see the docstring); the float32 grasp values are kept exactly
  points = np.asarray(points, np.float64)
  grasps = np.asarray(grasps, np.float32).astype(np.float64)
  per_call = padded_size((1 << 22) // (n * p))
  coll, empty = np.zeros((g_count, n), bool), np.zeros((g_count, n), bool)
  with jax.enable_x64(True):
    for s in range(0, g_count, per_call):
      sl = slice(s, s + per_call)
      k = len(points[sl])
      size = min(padded_size(k), per_call)
      pad = lambda a: np.concatenate([a, np.zeros((size - k,) + a.shape[1:], a.dtype)])  # noqa: E731
      c, e = fn(pad(points[sl]), pad(point_mask[sl]), pad(grasps[sl]))
      coll[sl] = np.asarray(c)[:k]
      empty[sl] = np.asarray(e)[:k]
  return coll, empty


def _table_near_objects(models, table, align, pose0, cfg):
  """Table points (table frame) that can fall in any object's per-frame workspace crop.

  The crop is the object's camera-frame bounding box +- ``outlier``; whatever the camera
  rotation, it lies within ``sqrt(3) (r + outlier)`` of the object's centre (r = radius
  of its model points about their mean), so farther table points never count. A 2 cm
  margin absorbs annotation noise between frames.
  """
  keep = np.zeros(len(table), bool)
  to_table = align.astype(np.float64)
  for o, pts in enumerate(models.points):
    centre = pts.mean(axis=0)
    radius = np.linalg.norm(pts - centre, axis=1).max()
    c = _transform(_transform(centre[None], pose0[o].astype(np.float64)), to_table)[0]
    keep |= np.linalg.norm(table - c, axis=1) < np.sqrt(3) * (radius + cfg.outlier) + 0.02
  return table[keep]


def read_scene_grasps(dataset, dump, scene: int, frames: Sequence[int], models: SceneModels,
                      cfg: EvalConfig, missing_as_empty: bool = False,
                      grasps_by_frame: dict | None = None, suspect: dict | None = None):
  """Step 1 for every frame: read the grasps (dropping bad rows), clip widths, read poses.

  Returns ``(grasps, poses, bad_rows)``: per frame the clipped float32 ``(N, 17)`` grasps
  and the ``(O, 4, 4)`` model -> camera poses (models order), and ``{frame: rows
  dropped}``. ``suspect``, when given, is filled with the :func:`suspect_rows` counts of
  the grasps as read (before clipping), summed over the frames. Raises
  :class:`EvaluationError` when a frame's objects differ from frame 0's.
  """
  grasps, poses, bad_rows = [], [], {}
  for f in frames:
    if grasps_by_frame is not None:
      arr, nbad = np.asarray(grasps_by_frame[f], np.float32).reshape(-1, 17), 0
    else:
      arr, nbad = read_image_grasps(dump, scene, dataset.camera, f, missing_as_empty)
    if nbad:
      bad_rows[f] = nbad
    if suspect is not None:
      for reason, n in suspect_rows(arr).items():
        suspect[reason] = suspect.get(reason, 0) + n
    ids, frame_poses = read_poses(dataset, scene, f)
    if list(ids) != list(models.object_ids):
      raise EvaluationError(
        f"{dataset.frame_path(scene, 'annotations', f)}: objects {ids.tolist()} differ from "
        f"frame 0's {models.object_ids.tolist()}"
      )
    poses.append(frame_poses)
    grasps.append(_clip_width(arr, cfg))
  return grasps, poses, bad_rows


def scene_collisions(dataset, scene: int, frames: Sequence[int], selected: list,
                     frame_poses: list, models: SceneModels, cfg: EvalConfig):
  """Step 5: collision / empty of the selected grasps against models + table (batched).

  One group per (image, object): that object's grasps (<= ``per_object_top``) and the
  points of its workspace crop (all models + the table inside its box +- ``outlier``).

  Args:
    selected: per frame ``(grasps (K, 17), object (K,))`` from :func:`assign_and_select`.
    frame_poses: per frame ``(O, 4, 4)`` model -> camera poses.

  Returns: ``(collisions, empties)``, per frame bool ``(K,)``.
  """
  dataset.camera_poses(scene)  # checks the file (frames, shape)
  dataset.cam0_wrt_table(scene)
  # graspnetAPI uses the files' own values and dtypes (the dataset reader holds float32)
  with io_lib.NPY_READS:
    camera_poses = np.load(dataset.camera_dir(scene) / "camera_poses.npy", allow_pickle=False)
    align = np.load(dataset.camera_dir(scene) / "cam0_wrt_table.npy", allow_pickle=False)
  table = _table_near_objects(models, table_points(cfg.voxel_size), align,
                              read_poses(dataset, scene, 0)[1], cfg)
  groups = []  # (frame index, grasp row indices, crop points)
  for fi, f in enumerate(frames):
    g, obj = selected[fi]
    if not len(g):
      continue
    cam = np.linalg.inv(np.matmul(align, camera_poses[f]))  # table -> this camera
    # float32 poses times float64 points, in graspnetAPI's order of operations
    scene_models = [_toolkit_transform(p, frame_poses[fi][o])
                    for o, p in enumerate(models.points)]
    pts = np.concatenate(scene_models + [_toolkit_transform(table, cam)])
    for o in np.unique(obj):
      m = scene_models[o]
      crop = np.all((pts > m.min(axis=0) - cfg.outlier) & (pts < m.max(axis=0) + cfg.outlier),
                    axis=1)
      groups.append((fi, np.flatnonzero(obj == o), pts[crop]))
  collisions = [np.zeros(len(g), bool) for g, _ in selected]
  empties = [np.zeros(len(g), bool) for g, _ in selected]
  if not groups:
    return collisions, empties
  n_max = padded_size(max(len(i) for _, i, _ in groups), minimum=16)
  p_max = padded_size(max(len(p) for _, _, p in groups), minimum=256)
  pts_b = np.zeros((len(groups), p_max, 3), np.float64)  # float64: see batched_collision
  mask_b = np.zeros((len(groups), p_max), bool)
  grasps_b = np.zeros((len(groups), n_max, 17), np.float32)
  grasps_b[:, :, 4:13] = np.eye(3, dtype=np.float32).reshape(9)
  for k, (fi, idx, p) in enumerate(groups):
    pts_b[k, : len(p)] = p
    mask_b[k, : len(p)] = True
    grasps_b[k, : len(idx)] = selected[fi][0][idx]
  coll_b, empty_b = batched_collision(pts_b, mask_b, grasps_b, cfg)
  for k, (fi, idx, _) in enumerate(groups):
    collisions[fi][idx] = coll_b[k, : len(idx)]
    empties[fi][idx] = empty_b[k, : len(idx)]
  return collisions, empties


def scene_force_closure(selected: list, collisions: list, empties: list, frame_poses: list,
                        models: SceneModels, cfg: EvalConfig) -> list:
  """Step 6: force closure of the free grasps, one batched float64 call per object over
  all images.

  Returns per frame ``(K,)`` float64 mu (-1 for collision / empty / no force closure).
  """
  mus = [np.full(len(s[0]), -1.0) for s in selected]
  with jax.enable_x64(True):
    for o in range(len(models.object_ids)):
      centers, closing, widths, where = [], [], [], []
      for fi in range(len(selected)):
        g, obj = selected[fi]
        sel = (obj == o) & ~collisions[fi] & ~empties[fi]
        if not sel.any():
          continue
        # graspnetAPI's camera -> model conversion, bit for bit (see the function)
        c, b, w = fc.grasps_in_model_frame(g[sel], frame_poses[fi][o])
        centers.append(c)
        closing.append(b)
        widths.append(w)
        where.append((fi, np.flatnonzero(sel)))
      if not centers:
        continue
      centers, closing, widths = map(np.concatenate, (centers, closing, widths))
      sdf = fc.pad_sdf(models.sdfs[o])  # one compiled kernel per padded size
      n_samples = fc.num_line_samples(widths, sdf.resolution)
      max_samples = padded_size(int(n_samples.max()), minimum=8)
      out = np.empty(len(widths))
      for s in range(0, len(widths), cfg.fc_chunk):
        sl = slice(s, s + cfg.fc_chunk)
        k = len(widths[sl])
        size = 256 if k <= 256 else cfg.fc_chunk  # few distinct shapes: few compilations
        def pad(a, fill=0.0, k=k, size=size):
          return np.concatenate([a, np.full((size - k,) + a.shape[1:], fill, a.dtype)])
        contacts = fc.find_contacts(
          sdf, pad(centers[sl]), pad(closing[sl], 1.0), pad(widths[sl]),
          num_samples=pad(n_samples[sl], 3), max_samples=max_samples,
        )
        mu = np.asarray(fc.antipodal_mu(contacts))[:k]
        contacts = fc.Contacts(*(np.asarray(a)[:k] for a in contacts))
        out[sl] = fc.settle_cone_ties(contacts, mu)  # ties with a cone: the C library's acos
      start = 0
      for fi, idx in where:
        mus[fi][idx] = out[start : start + len(idx)]
        start += len(idx)
  return mus


def score_images(selected: list, collisions: list, empties: list, mus: list, cfg: EvalConfig):
  """Step 7: sort each image's grasps by score and take P@k.

  Returns ``(precision (F, top_k, 6), images)``: a list of :class:`ImageGrasps`.
  """
  precision = np.zeros((len(selected), cfg.top_k, len(MU_LIST)))
  images = []
  for fi, (g, obj) in enumerate(selected):
    order = tie_order.numpy_quicksort_argsort(-g[:, 0])  # eval_scene's tie order
    img = ImageGrasps(g[order], obj[order], collisions[fi][order], empties[fi][order],
                      mus[fi][order])
    images.append(img)
    if len(g):
      precision[fi] = image_precision(img.mu, cfg.top_k)
  return precision, images


def evaluate_scene(
  dataset,
  dump,
  scene: int,
  frames: Sequence[int] = range(NUM_FRAMES),
  cfg: EvalConfig = EvalConfig(),
  missing_as_empty: bool = False,
  grasps_by_frame: dict | None = None,
) -> SceneResult:
  """Score one scene of a dump folder (one camera: ``dataset.camera``).

  The steps of the module docstring: :func:`read_scene_grasps` (1), :func:`batched_nms`
  (2), :func:`assign_and_select` (3-4), :func:`scene_collisions` (5),
  :func:`scene_force_closure` (6) and :func:`score_images` (7).

  Args:
    dataset: :class:`graspjax.data.graspnet.GraspNetDataset`.
    dump: dump root (``DUMP/scene_XXXX/<camera>/NNNN.npy``).
    scene: scene id.
    frames: annotation ids to score (the official evaluator scores all 256).
    cfg: :class:`EvalConfig`.
    missing_as_empty: score a missing dump file as an empty image instead of failing.
    grasps_by_frame: optional ``{frame: (N, 17) array}`` used instead of reading files.

  Returns: :class:`SceneResult`.
  """
  frames = list(frames)
  models = load_scene_models(dataset, scene, cfg.voxel_size)
  suspect: dict = {}
  raw, frame_poses, bad_rows = read_scene_grasps(dataset, dump, scene, frames, models, cfg,
                                                 missing_as_empty, grasps_by_frame, suspect)
  # grasp_nms walks the grasps in std::sort's order; our NMS keeps the given order on ties
  raw = [a[tie_order.stdsort_descending(a[:, 0])] for a in raw]
  survivors = batched_nms(raw, cfg)
  selected = [assign_and_select(a, models, p, cfg) for a, p in zip(survivors, frame_poses)]
  collisions, empties = scene_collisions(dataset, scene, frames, selected, frame_poses, models, cfg)
  mus = scene_force_closure(selected, collisions, empties, frame_poses, models, cfg)
  precision, images = score_images(selected, collisions, empties, mus, cfg)
  return SceneResult(int(scene), precision, images, models.object_ids, bad_rows, suspect)


def summarize(precision: np.ndarray) -> dict:
  """AP, AP0.8, AP0.4 (in %) of a ``(..., top_k, 6)`` P@k array (mean over all leading axes)."""
  p = np.asarray(precision)
  return {
    "AP": float(100 * p.mean()),
    "AP0.8": float(100 * p[..., MU_LIST.index(0.8)].mean()),
    "AP0.4": float(100 * p[..., MU_LIST.index(0.4)].mean()),
  }


def evaluate(
  dataset,
  dump,
  scenes: Sequence[int],
  frames: Sequence[int] = range(NUM_FRAMES),
  cfg: EvalConfig = EvalConfig(),
  missing_as_empty: bool = False,
  progress: bool = True,
) -> list:
  """Score several scenes; returns a list of :class:`SceneResult` (``res`` = stack of
  their ``precision``, shape (scenes, frames, 50, 6) like ``eval_all``)."""
  frames = list(frames)
  if not missing_as_empty:
    check_dumps(dump, scenes, dataset.camera, frames)
  out = []
  for s in tqdm(list(scenes), desc="evaluate", unit="scene", disable=not progress):
    with warnings.catch_warnings():
      warnings.simplefilter("ignore", UserWarning)
      out.append(evaluate_scene(dataset, dump, s, frames, cfg, missing_as_empty))
  return out
