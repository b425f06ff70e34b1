"""Planar grasp rectangles and their conversion to and from 6-DoF grasps, as graspnetAPI does.

A rectangle grasp is GraspNet's 7-vector ``[center_x, center_y, open_x, open_y, height,
score, object_id]`` in pixels of one image: the centre, one end of the opening (the
rectangle's half-length is ``|open - center|``, so the opening in pixels is twice that),
and the jaw height in pixels (graspnetAPI ``RectGraspGroup``).

6-DoF -> rectangle (graspnetAPI ``GraspGroup.to_rect_grasp_group``), per grasp ``(R, t, w)``
in the camera frame:

1. keep only grasps whose approach (column 0 of ``R``) lies close to the camera axis:
   ``R[2, 0] > 0.99`` (:data:`MIN_APPROACH_Z`; a cone of about 8.1 degrees);
2. four key points in the gripper frame, all ``DEPTH_BASE = 0.02`` m behind the grasp
   point along the approach: centre ``(-0.02, 0, 0)``, open point ``(-0.02, -w/2, 0)`` and
   ``(-0.02, -w/2, +-0.01)`` (half the fixed jaw height 0.02 m along the height axis);
3. move them into the camera (``R k + t``), project with the pinhole ``K``;
   ``height = |proj(upper) - proj(lower)|``; the score and object id are kept.

graspnetAPI looks the intrinsics up by camera name (the published 1280x720 values); here
``K`` is an argument, the intrinsics of the image the rectangles live in.

Rectangle -> 6-DoF (graspnetAPI ``RectGraspGroup.to_grasp_group`` with its default
``batch_center_depth``):

1. unit open direction ``u = (open - center) / |open - center|``; the upper point is
   ``center + rot90(u) * height / 2`` with ``rot90 = [[0, -1], [1, 0]]`` (counter-clockwise in
   the formula, clockwise on screen since image y points down);
2. the depth ``d`` is the depth image at the rounded centre pixel
   (``depth[round(cy), round(cx)]``, numpy's round half to even);
3. a rectangle is dropped when ``|d| <= 1e-8`` (invalid depth) or any two of centre, open
   and upper points coincide (``<= 1e-8`` px apart);
4. centre, open and upper points are back-projected at that one depth ``d``; width =
   ``2 |open_xyz - center_xyz|``, height = ``2 |upper_xyz - center_xyz|``, grasp depth fixed at
   ``GRASP_DEPTH = 0.02`` m, rotation ``[(0, 0, 1), unit(open_xyz - center_xyz),
   unit(upper_xyz - center_xyz)]`` (the approach along the camera axis), translation the
   centre point; score and object id carried over.

Deviation: graspnetAPI indexes the depth image with the rounded centre as is, so a centre
rounding to a negative index wraps around (numpy) and one past the last row/column raises
``IndexError``; here a centre outside the image is invalid (dropped). Depth is in metres
here (graspnetAPI reads millimetres and divides by 1000).

Functions come in two forms: jit-safe ``jnp`` kernels on padded arrays with a validity
mask (:func:`grasp_rects`, :func:`table_rects`, :func:`rect_grasps`), and numpy wrappers on
ragged arrays with graspnetAPI's array layouts (:func:`grasps_to_rects`,
:func:`rects_to_grasps`). :func:`planar_view_mask` gives the AVN classes inside the cone.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from typing import Literal

import jax
import jax.numpy as jnp
import numpy as np

from graspjax import geometry as geo

RECT_ARRAY_LEN = 7
MIN_APPROACH_Z = 0.99
"""graspnetAPI's cone: ``R[2, 0] > 0.99``, approach within ``acos(0.99)`` ~ 8.11 degrees."""
DEPTH_BASE = 0.02  # m, key points lie this far behind the grasp point (graspnetAPI)
GRASP_HEIGHT = 0.02  # m, jaw height of the key points (graspnetAPI)
GRASP_DEPTH = 0.02  # m, depth of the grasps made from rectangles (graspnetAPI)
EPS = 1e-8  # graspnetAPI's validity threshold

CONE_HALF_ANGLE_DEG = math.degrees(math.acos(MIN_APPROACH_Z))


# ------------------------------------------------------------------ rectangle pytree


@functools.partial(
  jax.tree_util.register_dataclass,
  data_fields=["center", "open", "height", "score", "object_id", "mask"], meta_fields=[])
@dataclasses.dataclass(frozen=True)
class Rects:
  """Padded rectangle grasps of one image (leading ``...`` batch dims allowed).

  Attributes (pixels of the image the rectangles live in):
    center: float32 ``(..., N, 2)`` centre ``(x, y)``.
    open: float32 ``(..., N, 2)`` open point ``(x, y)`` (half the opening from the centre).
    height: float32 ``(..., N)`` jaw height in pixels.
    score: float32 ``(..., N)``.
    object_id: float32 ``(..., N)`` (GraspNet stores it as a float column).
    mask: bool ``(..., N)`` True for real rectangles.
  """

  center: jax.Array
  open: jax.Array
  height: jax.Array
  score: jax.Array
  object_id: jax.Array
  mask: jax.Array

  def to_array(self) -> np.ndarray:
    """The valid rows as graspnetAPI's ``(M, 7)`` float32 rectangle array (one image)."""
    m = np.asarray(self.mask, bool)
    return np.concatenate([
      np.asarray(self.center)[m], np.asarray(self.open)[m], np.asarray(self.height)[m, None],
      np.asarray(self.score)[m, None], np.asarray(self.object_id)[m, None]], axis=1).astype(np.float32)

  @classmethod
  def from_array(cls, arr, size: int | None = None, where: str = "rectangle array") -> "Rects":
    """Padded :class:`Rects` of an ``(N, 7)`` rectangle array (numpy)."""
    a = np.asarray(arr, np.float32)
    if a.ndim != 2 or a.shape[1] != RECT_ARRAY_LEN:
      raise ValueError(f"{where}: expected a (N, 7) rectangle array, got shape {a.shape}")
    n = a.shape[0]
    size = n if size is None else size
    if n > size:
      raise ValueError(f"{where}: {n} rectangles, more than the static size {size}")
    pad = np.zeros((size - n, RECT_ARRAY_LEN), np.float32)
    a = np.concatenate([a, pad])
    return cls(center=a[:, 0:2], open=a[:, 2:4], height=a[:, 4], score=a[:, 5], object_id=a[:, 6],
               mask=np.arange(size) < n)


# ---------------------------------------------------------------- 6-DoF -> rectangle


def grasp_rects(rotation: jax.Array, translation: jax.Array, width: jax.Array, score: jax.Array,
                object_id: jax.Array, K: jax.Array, mask: jax.Array | None = None,
                min_approach_z: float = MIN_APPROACH_Z) -> Rects:
  """Rectangles of 6-DoF grasps (``to_rect_grasp_group``; jit-safe, static shapes).

  Args:
    rotation: ``(N, 3, 3)`` camera-frame rotations, columns [approach, closing, height].
    translation: ``(N, 3)`` grasp points, metres, camera frame.
    width: ``(N,)`` gripper opening, metres.
    score, object_id: ``(N,)`` carried over.
    K: ``(3, 3)`` intrinsics of the image the rectangles live in.
    mask: optional ``(N,)`` bool of real rows.
    min_approach_z: keep ``R[2, 0] > min_approach_z`` (graspnetAPI: 0.99).

  Returns: :class:`Rects` with ``N`` rows; ``mask`` adds the cone test (and ``z > 0`` of
  all key points, without which a projection is meaningless; graspnetAPI would
  produce a non-finite or mirrored rectangle there).
  """
  rotation = jnp.asarray(rotation, jnp.float32)
  translation = jnp.asarray(translation, jnp.float32)
  width = jnp.asarray(width, jnp.float32)
  half = width / 2
  zeros = jnp.zeros_like(half)
  base = jnp.full_like(half, -DEPTH_BASE)
  key = jnp.stack([
    jnp.stack([base, zeros, zeros], -1),
    jnp.stack([base, -half, zeros], -1),
    jnp.stack([base, -half, zeros + GRASP_HEIGHT / 2], -1),
    jnp.stack([base, -half, zeros - GRASP_HEIGHT / 2], -1),
  ], axis=1)  # (N, 4, 3) gripper frame
  points = jnp.einsum("nij,nkj->nki", rotation, key) + translation[:, None, :]
  keep = rotation[:, 2, 0] > min_approach_z
  keep &= jnp.all(points[..., 2] > 0, axis=-1)
  if mask is not None:
    keep &= jnp.asarray(mask, bool)
  safe = jnp.where(keep[:, None, None], points, jnp.asarray([0.0, 0.0, 1.0]))
  uv = geo.project(safe, K)  # (N, 4, 2)
  height = jnp.linalg.norm(uv[:, 2] - uv[:, 3], axis=-1)
  return Rects(center=uv[:, 0], open=uv[:, 1], height=height,
               score=jnp.asarray(score, jnp.float32), object_id=jnp.asarray(object_id, jnp.float32),
               mask=keep)


def grasps_to_rects(grasp_array, K, min_approach_z: float = MIN_APPROACH_Z) -> np.ndarray:
  """graspnetAPI's ``GraspGroup.to_rect_grasp_group`` on an ``(N, 17)`` array (numpy).

  Args:
    grasp_array: ``(N, 17)`` GraspNet grasps in the camera frame of the image.
    K: ``(3, 3)`` intrinsics of that image.

  Returns: ``(M, 7)`` float32 rectangles of the grasps inside the cone, in input order
  (graspnetAPI returns ``None`` when ``M == 0``; this returns a ``(0, 7)`` array).
  """
  g = np.asarray(grasp_array, np.float32).reshape(-1, 17)
  rects = _grasp_rects_jit(g[:, 4:13].reshape(-1, 3, 3), g[:, 13:16], g[:, 1], g[:, 0], g[:, 16],
                           jnp.asarray(K, jnp.float32), min_approach_z=min_approach_z)
  return jax.device_get(rects).to_array()


@dataclasses.dataclass(frozen=True)
class RectLabelConfig:
  """Which ground-truth grasps become training rectangles (each an ablation knob).

  Attributes:
    friction_threshold: keep grasps with ``0 < mu <= friction_threshold`` (score ``1.1 - mu``
      as graspnetAPI's ``loadGrasp``). GraspNet's Chu et al. preprocessing kept only
      rectangles with score field ``<= 0.1``.
    min_approach_z: the cone (graspnetAPI 0.99).
    visibility: drop grasps whose point lies behind the observed depth at its pixel by
      more than ``visibility_tolerance`` (as ``graspjax.avn.labels``; graspnetAPI converts
      every grasp it is given, which is ``visibility=False``).
    visibility_tolerance: metres.
    max_rects: training keeps at most this many rectangles per image (the first ones in
      table order, :func:`compact_rects`), so the training targets cost memory in
      proportion to it rather than to the table's rows (tens of thousands on ``small``);
      the rows that do not fit are counted (``rects_dropped`` in the training metrics).
  """

  friction_threshold: float = 0.4
  min_approach_z: float = MIN_APPROACH_Z
  visibility: bool = True
  visibility_tolerance: float = 0.02
  max_rects: int = 1024


def compact_rects(rects: Rects, size: int) -> tuple[Rects, jax.Array]:
  """The first ``size`` valid rows of one image's ``rects`` (``N`` rows), in their order,
  padded with invalid rows; and how many valid rows did not fit (jit-safe).

  Order is kept, so rasterising rules that depend on it (GG-CNN's "last covering
  rectangle wins") give the same maps whenever every valid row fits.
  """
  n = rects.mask.shape[-1]
  count = jnp.sum(rects.mask.astype(jnp.int32))
  if size >= n:
    return rects, jnp.zeros((), jnp.int32)
  idx = jnp.nonzero(rects.mask, size=size, fill_value=0)[0]
  out = jax.tree_util.tree_map(lambda x: x[idx], rects)
  out = dataclasses.replace(out, mask=out.mask & (jnp.arange(size) < count))
  return out, jnp.maximum(count - size, 0)


def table_rects(table, camera_pose: jax.Array, K: jax.Array, config: RectLabelConfig,
                depth: jax.Array | None = None) -> Rects:
  """Ground-truth rectangles of one image from a scene's grasp table (jit-safe).

  Each table row (frame-0 camera frame) is moved into the image's camera
  (``inv(camera_pose)``), its rotation rebuilt as ``[approach, closing, approach x closing]``
  (GraspNet's columns), then :func:`grasp_rects` with ``K``. Rows are kept when valid, with
  ``0 < mu <= friction_threshold``, inside the cone, with the grasp point in front of the
  camera and (``config.visibility``) not hidden behind ``depth``.

  Args:
    table: :class:`graspjax.avn.labels.GraspTable` with ``M`` rows.
    camera_pose: ``(4, 4)`` the image's camera in frame-0 camera coordinates.
    K: ``(3, 3)`` intrinsics of the image (after any crop/resize).
    config: :class:`RectLabelConfig`.
    depth: ``(H, W)`` metres of that image (needed when ``config.visibility``).

  Returns: :class:`Rects` with ``M`` rows (score ``1.1 - mu``, object id = the row's
  object index in the scene).
  """
  world_to_cam = geo.invert_transform(jnp.asarray(camera_pose, jnp.float32))
  rot = world_to_cam[:3, :3]
  point = geo.transform_points(world_to_cam, jnp.asarray(table.point, jnp.float32))
  approach = jnp.asarray(table.approach, jnp.float32) @ rot.T
  closing = jnp.asarray(table.closing, jnp.float32) @ rot.T
  height_axis = jnp.cross(approach, closing)
  rotation = jnp.stack([approach, closing, height_axis], axis=-1)
  friction = jnp.asarray(table.friction, jnp.float32)
  keep = jnp.asarray(table.mask, bool) & (friction > 0) & (friction <= config.friction_threshold)
  keep &= point[:, 2] > 0
  if config.visibility:
    if depth is None:
      raise ValueError("table_rects: RectLabelConfig.visibility is on but no depth map was given")
    h, w = depth.shape
    uv = geo.project(jnp.where(keep[:, None], point, jnp.asarray([0.0, 0.0, 1.0])), K)
    col = jnp.clip(jnp.floor(uv[:, 0] + 0.5).astype(jnp.int32), 0, w - 1)
    row = jnp.clip(jnp.floor(uv[:, 1] + 0.5).astype(jnp.int32), 0, h - 1)
    observed = depth[row, col]
    keep &= ~((observed > 0) & (point[:, 2] > observed + config.visibility_tolerance))
  return grasp_rects(rotation, point, table.width, 1.1 - friction,
                     jnp.asarray(table.object_index, jnp.float32), K, keep, config.min_approach_z)


# ---------------------------------------------------------------- rectangle -> 6-DoF


def rect_key_points(center: jax.Array, open_point: jax.Array, height: jax.Array):
  """graspnetAPI's ``batch_get_key_points``: ``(center, open, upper)``, each ``(N, 2)``.

  ``upper = center + rot90(unit(open - center)) * height / 2``, rot90 = ``[[0, -1], [1, 0]]``;
  a zero-length open vector gives a NaN upper point (as graspnetAPI; the caller masks it).
  """
  v = open_point - center
  norm = jnp.linalg.norm(v, axis=-1, keepdims=True)
  u = v / norm
  upper = jnp.stack([-u[:, 1], u[:, 0]], axis=-1) * height[:, None] / 2 + center
  return center, open_point, upper


def rect_grasps(rects: Rects, depth: jax.Array, K: jax.Array):
  """6-DoF grasps of rectangles (``to_grasp_group``; jit-safe, static shapes).

  Args:
    rects: :class:`Rects` with ``N`` rows, pixels of the depth image.
    depth: ``(H, W)`` float metres (0 = invalid).
    K: ``(3, 3)`` intrinsics of the depth image.

  Returns: ``(grasps float32 (N, 17), valid bool (N,))`` in the GraspNet layout; invalid
  rows hold finite filler values.
  """
  h, w = depth.shape
  center = jnp.asarray(rects.center, jnp.float32)
  opn = jnp.asarray(rects.open, jnp.float32)
  height = jnp.asarray(rects.height, jnp.float32)
  center, opn, upper = rect_key_points(center, opn, height)
  col = jnp.round(center[:, 0])
  row = jnp.round(center[:, 1])
  inside = (col >= 0) & (col <= w - 1) & (row >= 0) & (row <= h - 1)
  d = depth[jnp.clip(row, 0, h - 1).astype(jnp.int32), jnp.clip(col, 0, w - 1).astype(jnp.int32)]
  d = d.astype(jnp.float32)

  def dist(a, b):
    return jnp.linalg.norm(a - b, axis=-1)

  valid = jnp.asarray(rects.mask, bool) & inside & (jnp.abs(d) > EPS)
  valid &= (dist(center, opn) > EPS) & (dist(center, upper) > EPS) & (dist(upper, opn) > EPS)
  # finite filler for invalid rows: a unit open vector and a unit depth
  d = jnp.where(valid, d, 1.0)
  opn = jnp.where(valid[:, None], opn, center + jnp.asarray([1.0, 0.0]))
  upper = jnp.where(valid[:, None], upper, center + jnp.asarray([0.0, 1.0]))
  c3 = geo.back_project(center, d, K)
  o3 = geo.back_project(opn, d, K)
  u3 = geo.back_project(upper, d, K)
  ov, uv = o3 - c3, u3 - c3
  width = 2 * jnp.linalg.norm(ov, axis=-1)
  gh = 2 * jnp.linalg.norm(uv, axis=-1)
  x_axis = jnp.broadcast_to(jnp.asarray([0.0, 0.0, 1.0]), c3.shape)
  rotation = jnp.stack([x_axis, ov / (width[:, None] / 2), uv / (gh[:, None] / 2)], axis=-1)
  n = center.shape[0]
  out = jnp.concatenate([
    jnp.asarray(rects.score, jnp.float32)[:, None], width[:, None], gh[:, None],
    jnp.full((n, 1), GRASP_DEPTH, jnp.float32), rotation.reshape(n, 9), c3,
    jnp.asarray(rects.object_id, jnp.float32)[:, None]], axis=1)
  return out, valid


def rects_to_grasps(rect_array, depth, K) -> np.ndarray:
  """graspnetAPI's ``RectGraspGroup.to_grasp_group`` on an ``(N, 7)`` array (numpy).

  Args:
    rect_array: ``(N, 7)`` rectangles in pixels of ``depth``.
    depth: ``(H, W)`` metres, 0 = invalid.
    K: ``(3, 3)`` intrinsics of ``depth``.

  Returns: ``(M, 17)`` float32 grasps of the valid rectangles, in input order (graspnetAPI
  returns ``None`` when none is valid; this returns a ``(0, 17)`` array).
  """
  rects = Rects.from_array(rect_array)
  out, valid = _rect_grasps_jit(rects, jnp.asarray(depth, jnp.float32), jnp.asarray(K, jnp.float32))
  return np.asarray(out)[np.asarray(valid)].astype(np.float32)


_grasp_rects_jit = jax.jit(grasp_rects, static_argnames=("min_approach_z",))
_rect_grasps_jit = jax.jit(rect_grasps)


# -------------------------------------------------------------- planar AVN classes


def planar_view_mask(num_views: int, num_angles: int, max_angle_deg: float = CONE_HALF_ANGLE_DEG,
                     rule: Literal["cell", "centre"] = "cell", samples: int = 4096) -> np.ndarray:
  """AVN orientation classes a rectangle grasp can be: bool ``(V*A,)``, class ``view * A + angle``.

  A planar (rectangle) grasp approaches along the camera axis up to the cone of
  ``to_rect_grasp_group`` (``max_angle_deg``, default ``acos(0.99)`` ~ 8.11 degrees); its
  in-plane angle is free, so every angle of a kept view is kept.

  Args:
    num_views, num_angles: V and A of the AVN (graspjax.geometry's views).
    max_angle_deg: half angle of the cone around the camera axis ``(0, 0, 1)``.
    rule: ``'cell'`` keeps the views that are the nearest view (the label rule of
      ``graspjax.avn.labels``) of some approach inside the cone -- the classes rectangle-like
      ground truth lands in; always at least one view (the nearest to the axis), even
      when no view centre lies in the cone (e.g. V = 20: the closest is 12.8 degrees away).
      ``'centre'`` keeps the views whose own approach lies inside the cone (may be none).
    samples: approaches sampled in the cone for ``'cell'`` (a Fibonacci spiral over the
      cap, plus the axis and its rim).

  Returns: numpy bool ``(V*A,)``.
  """
  approaches = geo.avn_approaches(num_views).astype(np.float64)
  cos_max = math.cos(math.radians(max_angle_deg))
  if rule == "centre":
    keep_view = approaches[:, 2] >= cos_max
  elif rule == "cell":
    i = np.arange(samples) + 0.5
    z = 1 - (1 - cos_max) * i / samples  # uniform in area over the cap
    r = np.sqrt(np.clip(1 - z * z, 0, None))
    phi = 2 * np.pi * i * geo.GOLDEN_PHI
    cap = np.stack([r * np.cos(phi), r * np.sin(phi), z], -1)
    t = np.linspace(0, 2 * np.pi, 360, endpoint=False)
    r_max = math.sqrt(max(1 - cos_max * cos_max, 0.0))
    rim = np.stack([r_max * np.cos(t), r_max * np.sin(t), np.full_like(t, cos_max)], -1)
    dirs = np.concatenate([[[0.0, 0.0, 1.0]], cap, rim])
    nearest = np.argmax(dirs @ approaches.T, axis=1)
    keep_view = np.zeros(num_views, bool)
    keep_view[nearest] = True
  else:
    raise ValueError(f"planar_view_mask: rule must be 'cell' or 'centre', got {rule!r}")
  return np.repeat(keep_view, num_angles)
