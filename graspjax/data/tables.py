"""Per-scene grasp tables: every positive ground-truth grasp of a scene, compact on disk.

Built once per (scene, camera) from the object grasp labels (``grasp_label/NNN_labels.npz``),
the scene collision labels and the frame-0 object poses, and stored as one npz file
``OUT/scene_XXXX_<camera>.npz`` (default ``OUT = DATASET/grasp_tables``).

A grasp is kept when ``0 < mu <= friction_threshold`` and it collides neither with its own
object (``collision`` in the grasp label; ``self_collision=False`` ignores it, as
graspnetAPI's ``loadGrasp`` does) nor with the rest of the scene (the collision label).
With ``merge_depths`` (default) the 4 gripper depths of one (point, view, angle) -- which
share grasp point and rotation, hence class and cell in every image -- collapse to one row
holding the kept depth with the lowest mu (ties: the shallower). The AVH of any image is
unchanged by this (binary: some depth is kept; friction-graded: the max value is that of
the lowest mu), and the table is up to 4x smaller.

On-disk layout (npz, compressed, version 1):

* ``object_ids`` int16 ``(O,)`` model ids, in the scene's object order.
* ``poses`` float32 ``(O, 4, 4)`` object -> frame-0 camera.
* ``model_points`` float32 ``(P, 3)`` the objects' label points (model frame),
  concatenated; ``point_offsets`` int64 ``(O+1,)`` where each object's points start.
* ``angle_values`` float32 ``(12,)`` in-plane angle of each label angle index.
* per grasp row (``N`` rows): ``point_index`` uint16/uint32 into ``model_points``,
  ``view`` uint16 (index into the 300-view lattice; approach = -view), ``angle`` uint8,
  ``friction`` float16 when that is exact for every row, else float32, ``width`` and
  ``depth`` float16 (metres; within 3.1e-5 m below 0.125 m, half a float16 step; not
  used by the AVH).
* ``friction_threshold``, ``self_collision``, ``merge_depths``, ``version`` scalars.

:func:`load_table` expands that to a :class:`graspjax.avn.labels.GraspTable` in the frame-0
camera frame (float32 points and unit approach / closing axes, computed with
``geometry.viewpoint_to_matrix`` exactly as graspnetAPI builds its rotations), padded to
a static size, with its orientation set: the distinct (object, label view, label angle)
of its rows, which lets the rasteriser classify each orientation once per image instead
of each row (``labels.grasp_classes_and_cells``).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
from tqdm import tqdm

from graspjax import geometry as geo
from graspjax import label_grid
from graspjax.avn.labels import GraspTable, pad_table
from graspjax.data.graspnet import GraspNetDataset
from graspjax.io import NPY_READS, atomic_open

TABLE_VERSION = 1
NUM_LABEL_VIEWS = label_grid.NUM_VIEWS


class TableError(ValueError):
  """A grasp table or one of its inputs is malformed (the message names file and field)."""


@dataclasses.dataclass(frozen=True)
class TableConfig:
  """How per-scene grasp tables are built.

  Attributes:
    friction_threshold: keep grasps with ``0 < mu <= friction_threshold`` (keep it at
      least as loose as any ``LabelConfig.friction_threshold`` you train with).
    self_collision: also drop grasps flagged in the object label's ``collision``.
    merge_depths: collapse the depths of one (point, view, angle); see the module doc.
    frame: the frame whose object poses define the table (GraspNet: 0).
  """

  friction_threshold: float = 0.4
  self_collision: bool = True
  merge_depths: bool = True
  frame: int = 0

  def __post_init__(self):
    if not self.friction_threshold > 0:
      raise ValueError(f"TableConfig.friction_threshold: expected > 0 (grasps with "
                       f"0 < mu <= threshold are kept), got {self.friction_threshold}")


def table_path(out_dir, scene: int, camera: str) -> Path:
  return Path(out_dir) / f"scene_{scene:04d}_{camera}.npz"


def _check(arr, shape_tail, name, where):
  arr = np.asarray(arr)
  if arr.shape[1:len(shape_tail) + 1] != tuple(shape_tail) and shape_tail:
    raise TableError(f"{where}: field {name!r} has shape {arr.shape}, expected (Np,) + {tuple(shape_tail)}")
  return arr


def _check_finite(values, name: str, where: str, what: str = "") -> None:
  """Refuse NaN/inf in a label field (a damaged label file), naming the field and where."""
  arr = np.asarray(values)
  if arr.dtype.kind == "f" and not np.all(np.isfinite(arr)):
    bad = int((~np.isfinite(arr)).sum())
    raise TableError(f"{where}: field {name!r} holds {bad} NaN/inf value(s){what}; expected finite "
                     "numbers (the grasp label file is damaged: restore or regenerate it)")


def object_rows(points, offsets, scores, collision, scene_collision, config: TableConfig,
                where: str = "grasp label") -> dict:
  """Positive grasps of one object: the rows of its part of a table.

  Args:
    points: ``(Np, 3)`` label points in the model frame.
    offsets: ``(Np, 300, A, D, 3)`` (angle, depth, width) per label grasp.
    scores: ``(Np, 300, A, D)`` minimum friction coefficient mu (<= 0: no force closure).
    collision: ``(Np, 300, A, D)`` bool self-collision, or None.
    scene_collision: ``(Np, 300, A, D)`` bool collision with the rest of the scene.
    config: :class:`TableConfig`.
    where: names the input in error messages.

  Returns: dict of numpy arrays ``point`` (int64 local point index), ``view``, ``angle``,
  ``friction``, ``width``, ``depth``, one entry per kept row.

  Raises: :class:`TableError` naming ``where`` and the field for a shape mismatch or a
  NaN/inf in ``points``, ``scores`` or the ``offsets`` of a kept grasp.
  """
  points = np.asarray(points)
  if points.ndim != 2 or points.shape[1] != 3:
    raise TableError(f"{where}: field 'points' has shape {points.shape}, expected (Np, 3)")
  n = points.shape[0]
  scores = np.asarray(scores)
  if scores.ndim != 4 or scores.shape[:2] != (n, NUM_LABEL_VIEWS):
    raise TableError(f"{where}: field 'scores' has shape {scores.shape}, expected ({n}, 300, A, D)")
  offsets = np.asarray(offsets)
  if offsets.shape != scores.shape + (3,):
    raise TableError(f"{where}: field 'offsets' has shape {offsets.shape}, expected {scores.shape + (3,)}")
  scene_collision = np.asarray(scene_collision, bool)
  if scene_collision.shape != scores.shape:
    raise TableError(f"{where}: scene collision label has shape {scene_collision.shape}, expected {scores.shape}")
  scores = scores.astype(np.float32)
  _check_finite(points, "points", where)
  _check_finite(scores, "scores", where)
  ok = (scores > 0) & (scores <= np.float32(config.friction_threshold)) & ~scene_collision
  if config.self_collision and collision is not None:
    collision = np.asarray(collision, bool)
    if collision.shape != scores.shape:
      raise TableError(f"{where}: field 'collision' has shape {collision.shape}, expected {scores.shape}")
    ok &= ~collision
  if config.merge_depths:
    mu = np.where(ok, scores, np.inf)
    best = np.argmin(mu, axis=-1)  # first minimum: the shallower depth on ties
    any_ok = ok.any(-1)
    p, v, a = np.nonzero(any_ok)
    d = best[p, v, a]
  else:
    p, v, a, d = np.nonzero(ok)
  off = offsets[p, v, a, d]
  _check_finite(off, "offsets", where, " at the kept grasps")
  return dict(point=p.astype(np.int64), view=v.astype(np.int64), angle=a.astype(np.int64),
              friction=scores[p, v, a, d], width=off[:, 2].astype(np.float32),
              depth=off[:, 1].astype(np.float32), angle_value=off[:, 0].astype(np.float32))


def build_table_arrays(object_ids, poses, labels, scene_collisions, config: TableConfig,
                       where: str = "scene", label_files=None) -> dict:
  """Assemble a scene's table (the on-disk dict, see the module docstring).

  Args:
    object_ids: ``(O,)`` model ids in the scene's object order.
    poses: ``(O, 4, 4)`` object -> frame-0 camera.
    labels: list of O tuples ``(points, offsets, scores, collision_or_None)``.
    scene_collisions: list of O bool arrays ``(Np, 300, A, D)``.
    config: :class:`TableConfig`.
    where: names the scene in error messages.
    label_files: optional O paths, the grasp label file of each object (named in errors).
  """
  object_ids = np.asarray(object_ids)
  poses = np.asarray(poses, np.float32)
  if poses.shape != (len(object_ids), 4, 4):
    raise TableError(f"{where}: object poses have shape {poses.shape}, expected ({len(object_ids)}, 4, 4)")
  if len(labels) != len(object_ids) or len(scene_collisions) != len(object_ids):
    raise TableError(f"{where}: {len(object_ids)} objects but {len(labels)} grasp labels and "
                     f"{len(scene_collisions)} collision labels")
  rows, model_points, starts = [], [], [0]
  angle_values = None
  for o, ((pts, offsets, scores, collision), scol) in enumerate(zip(labels, scene_collisions)):
    source = f" ({label_files[o]})" if label_files is not None and label_files[o] else ""
    r = object_rows(pts, offsets, scores, collision, scol, config,
                    where=f"{where}: object {int(object_ids[o])} (slot {o}){source}")
    r["point"] = r["point"] + starts[-1]
    rows.append(r)
    model_points.append(np.asarray(pts, np.float32))
    starts.append(starts[-1] + len(pts))
    num_angles = np.asarray(scores).shape[2]
    if angle_values is None:
      angle_values = np.full((num_angles,), np.nan, np.float32)
    if angle_values.shape[0] != num_angles:
      raise TableError(f"{where}: object {int(object_ids[o])}: {num_angles} label angles, other objects have {angle_values.shape[0]}")
    for a in np.unique(r["angle"]):
      vals = r["angle_value"][r["angle"] == a]
      if np.isnan(angle_values[a]):
        angle_values[a] = vals[0]
      if not np.all(vals == angle_values[a]):
        raise TableError(f"{where}: object {int(object_ids[o])}: field 'offsets' angle of label angle "
                         f"index {a} is not one value ({np.unique(vals)[:4]} vs {angle_values[a]})")
  if angle_values is not None:
    # angle indices no kept grasp uses: GraspNet's a * pi / A (never read)
    fill = np.arange(angle_values.shape[0], dtype=np.float32) * np.float32(np.pi / angle_values.shape[0])
    angle_values = np.where(np.isnan(angle_values), fill, angle_values)
  cat = {k: np.concatenate([r[k] for r in rows]) if rows else np.zeros((0,)) for k in
         ("point", "view", "angle", "friction", "width", "depth")}
  num_points = starts[-1]
  friction = cat["friction"].astype(np.float32)
  f16 = friction.astype(np.float16)
  friction_stored = f16 if np.array_equal(f16.astype(np.float32), friction) else friction
  return dict(
    version=np.int32(TABLE_VERSION),
    friction_threshold=np.float32(config.friction_threshold),
    self_collision=np.bool_(config.self_collision),
    merge_depths=np.bool_(config.merge_depths),
    object_ids=object_ids.astype(np.int16),
    poses=poses,
    model_points=np.concatenate(model_points).astype(np.float32) if model_points else np.zeros((0, 3), np.float32),
    point_offsets=np.asarray(starts, np.int64),
    angle_values=(angle_values if angle_values is not None else np.zeros((0,), np.float32)).astype(np.float32),
    point_index=cat["point"].astype(np.uint16 if num_points <= 65535 else np.uint32),
    view=cat["view"].astype(np.uint16),
    angle=cat["angle"].astype(np.uint8),
    friction=friction_stored,
    width=cat["width"].astype(np.float16),
    depth=cat["depth"].astype(np.float16),
  )


def save_table(path, arrays: dict) -> int:
  """Write a table dict atomically as a compressed npz; returns the file size in bytes."""
  path = Path(path)
  with atomic_open(path, "wb") as f:
    np.savez_compressed(f, **arrays)
  return path.stat().st_size


_REQUIRED = ("object_ids", "poses", "model_points", "point_offsets", "angle_values", "point_index",
             "view", "angle", "friction", "width", "depth", "version")


def read_table_arrays(path) -> dict:
  """Read a table npz into a dict of numpy arrays, checking fields and version."""
  path = Path(path)
  if not path.is_file():
    raise FileNotFoundError(f"grasp table {path} does not exist (build it with `graspjax labels build`)")
  with NPY_READS, np.load(path) as f:
    data = {k: f[k] for k in f.files}
  missing = [k for k in _REQUIRED if k not in data]
  if missing:
    raise TableError(f"{path}: missing field(s) {missing}; expected a grasp table (version {TABLE_VERSION})")
  if int(data["version"]) != TABLE_VERSION:
    raise TableError(f"{path}: field 'version' is {int(data['version'])}, expected {TABLE_VERSION}")
  n = data["point_index"].shape[0]
  for k in ("view", "angle", "friction", "width", "depth"):
    if data[k].shape != (n,):
      raise TableError(f"{path}: field {k!r} has shape {data[k].shape}, expected ({n},)")
  if n and int(data["point_index"].max()) >= data["model_points"].shape[0]:
    raise TableError(f"{path}: field 'point_index' points past 'model_points' ({data['model_points'].shape[0]} rows)")
  return data


def orientation_keys(data: dict) -> tuple[np.ndarray, np.ndarray]:
  """Each row's (object slot, label view, label angle) as one int64 key, and its object.

  ``key = (object * 300 + view) * A + angle`` with ``A = len(data['angle_values'])``.
  Returns ``(key (N,), object int32 (N,))``.
  """
  pidx = data["point_index"].astype(np.int64)
  obj = (np.searchsorted(data["point_offsets"], pidx, side="right") - 1).astype(np.int32)
  num_angles = max(int(data["angle_values"].shape[0]), 1)
  key = (obj.astype(np.int64) * NUM_LABEL_VIEWS + data["view"].astype(np.int64)) * num_angles \
      + data["angle"].astype(np.int64)
  return key, obj


def max_orientations(data: dict) -> int:
  """An upper bound on a table's orientation set size, from its small fields only:
  ``min(rows, objects x 300 x A)`` (at least 1)."""
  rows = int(data["point_index"].shape[0])
  grid = int(data["object_ids"].shape[0]) * NUM_LABEL_VIEWS * int(data["angle_values"].shape[0])
  return max(1, min(rows, grid))


def expand_table(data: dict, orientations: bool = True) -> GraspTable:
  """Unpadded numpy :class:`GraspTable` (frame-0 camera frame) of a table dict.

  With ``orientations`` (default) the table carries its orientation set: the ``U``
  distinct (object, label view, label angle) of its rows, in key order
  (:func:`orientation_keys`), as frame-0 unit approach / closing axes, and each row's
  index into it. The rows' ``approach`` / ``closing`` are gathered from that set either
  way (so they are the same bits with or without it); ``U >= 1`` (an empty table gets
  one unused entry).
  """
  n = data["point_index"].shape[0]
  pidx = data["point_index"].astype(np.int64)
  key, obj = orientation_keys(data)
  poses = data["poses"].astype(np.float32)
  rot = poses[obj, :3, :3]
  trans = poses[obj, :3, 3]
  p_model = data["model_points"][pidx].astype(np.float32)
  point = np.einsum("nij,nj->ni", rot, p_model) + trans
  if n:
    num_angles = int(data["angle_values"].shape[0])
    unique, inverse = np.unique(key, return_inverse=True)
    u_obj = unique // (NUM_LABEL_VIEWS * num_angles)
    u_view = (unique // num_angles) % NUM_LABEL_VIEWS
    u_angle = unique % num_angles
    views = label_grid.views()
    r_model = np.asarray(geo.viewpoint_to_matrix(-views[u_view], data["angle_values"][u_angle]))
    r = np.einsum("nij,njk->nik", poses[u_obj, :3, :3], r_model).astype(np.float32)
    u_approach, u_closing = r[:, :, 0], r[:, :, 1]
    inverse = inverse.reshape(-1).astype(np.int32)
  else:
    u_approach = np.asarray([[0.0, 0.0, 1.0]], np.float32)
    u_closing = np.asarray([[0.0, 1.0, 0.0]], np.float32)
    inverse = np.zeros((0,), np.int32)
  table = GraspTable(
    point=point.astype(np.float32),
    approach=np.ascontiguousarray(u_approach[inverse], np.float32),
    closing=np.ascontiguousarray(u_closing[inverse], np.float32),
    friction=data["friction"].astype(np.float32),
    width=data["width"].astype(np.float32),
    depth=data["depth"].astype(np.float32),
    object_index=obj,
    mask=np.ones((n,), bool),
    orientation=inverse,
    orientation_approach=np.ascontiguousarray(u_approach, np.float32),
    orientation_closing=np.ascontiguousarray(u_closing, np.float32),
  )
  return table if orientations else table.without_orientations()


def load_table(path, size: int | None = None, num_orientations: int | None = None,
               orientations: bool = True) -> GraspTable:
  """Load a table file as a numpy :class:`GraspTable`, padded to ``size`` rows (if given).

  ``orientations``: keep the orientation set (:func:`expand_table`; the rasteriser's
  fast path); when ``size`` is given it is padded to ``num_orientations`` entries (None:
  the next power of two, see ``labels.pad_table``). Raises :class:`TableError` naming
  the file when the table holds more than ``size`` rows or ``num_orientations``
  orientations (raise ``PipelineConfig.max_grasps`` or tighten the table's threshold).
  """
  table = expand_table(read_table_arrays(path), orientations=orientations)
  if size is None:
    return table
  if table.mask.shape[0] > size:
    raise TableError(f"{path}: the table holds {table.mask.shape[0]} grasps, more than the static size {size}")
  if orientations and num_orientations is not None and table.num_orientations > num_orientations:
    raise TableError(f"{path}: the table holds {table.num_orientations} distinct orientations, more than "
                     f"the static size {num_orientations}")
  return pad_table(table, size, num_orientations if orientations else None)


def table_bytes_report(path, frames_per_scene: int = 256, dense_bytes_per_image: int = 2_488_320) -> dict:
  """Bytes of one table file, per frame, and the ratio to the dense label per image.

  ``dense_bytes_per_image`` defaults to the authors' dense bool label, 360 x 72 x 96.
  """
  size = Path(path).stat().st_size
  per_frame = size / frames_per_scene
  return dict(path=str(path), bytes_per_scene=size, bytes_per_frame=per_frame,
              dense_bytes_per_image=dense_bytes_per_image, ratio_to_dense=per_frame / dense_bytes_per_image)


# ---------------------------------------------------------------- dataset-level builder


def build_scene_table(dataset, scene: int, config: TableConfig = TableConfig()) -> dict:
  """Table dict of one scene of a ``graspjax.data.graspnet.GraspNetDataset``.

  Uses the dataset's ``object_poses(scene, config.frame)``, ``grasp_label(obj_id)`` and
  ``collision_labels(scene)``.
  """
  ids, poses = dataset.object_poses(scene, config.frame)
  ids = np.asarray(ids)
  poses = np.asarray(poses, np.float32)
  if config.frame != 0:
    # express the table in the frame-0 camera: p0 = camera_pose[frame] @ p_frame
    cam = np.asarray(dataset.camera_poses(scene), np.float32)[config.frame]
    poses = cam[None] @ poses
  collisions = dataset.collision_labels(scene)
  if isinstance(collisions, dict):
    collisions = [collisions[f"arr_{i}"] for i in range(len(collisions))]
  labels, files = [], []
  for obj in ids:
    lab = dataset.grasp_label(int(obj))
    files.append(str(getattr(lab, "path", "") or ""))
    if isinstance(lab, dict):
      labels.append((lab["points"], lab["offsets"], lab["scores"], lab.get("collision")))
    else:
      labels.append(tuple(lab) + (None,) * (4 - len(lab)))
  return build_table_arrays(ids, poses, labels, list(collisions), config,
                            where=f"scene {scene:04d} ({getattr(dataset, 'camera', '?')})",
                            label_files=files)


def open_dataset(root, camera: str):
  """The ``graspjax.data.graspnet.GraspNetDataset`` a table is built from."""
  return GraspNetDataset(root, camera)


def build_tables(root, camera: str, scenes, out_dir=None, config: TableConfig = TableConfig(),
                 progress: bool = True) -> list[dict]:
  """Build and write the tables of ``scenes``; returns one :func:`table_bytes_report` each.

  ``out_dir`` defaults to ``root/grasp_tables``.
  """
  dataset = open_dataset(root, camera)
  out_dir = Path(out_dir) if out_dir is not None else Path(root) / "grasp_tables"
  reports = []
  for scene in tqdm(list(scenes), desc=f"grasp tables ({camera})", disable=not progress):
    arrays = build_scene_table(dataset, int(scene), config)
    path = table_path(out_dir, int(scene), camera)
    save_table(path, arrays)
    rep = table_bytes_report(path)
    rep.update(scene=int(scene), grasps=int(arrays["point_index"].shape[0]))
    reports.append(rep)
  return reports
