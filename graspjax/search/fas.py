"""Fast Analytic Search (FAS): candidate (point, rotation) -> 7-DoF grasp (the hard search).

The search, as the paper states it (docs/method.md, "Fast Analytic Search"). For one candidate with
contact point ``p`` (the cell's robust depth back-projected through the cell pixel) and
rotation ``R`` (columns [approach ``a``, closing, height]; built from the candidate's
(view, angle) by :func:`graspjax.geometry.viewpoint_to_matrix`):

* for every width ``w`` in ``config.widths`` and every offset ``delta`` in
  ``config.deltas``, place the gripper at ``t = p + delta * a``;
* reject ``(w, delta)`` if any scene point lies in the gripper's occupied space (the two
  fingers, the palm, and the optional approach corridor behind the palm), or if fewer
  than ``config.n_min`` scene points lie in the grasping space between the fingers;
* among the survivors keep the largest ``delta`` (deepest), then the smallest ``w``.
  A candidate without survivors is invalid.

Gripper geometry. The boxes are exactly the official metric's (graspnetAPI
``eval_utils.collision_detection``; docs/metric.md, step 5), defined once in
:mod:`graspjax.gripper` (shared with the evaluator), in the gripper frame
``p' = R^T (q - t)`` with ``d = config.grasp_depth``, ``h = config.height``,
``f = config.finger_width``, ``b = config.depth_base`` and all boxes ``|z| < h/2``:

* left finger   ``-b < x < d``, ``-(w/2 + f) < y < -w/2``
* right finger  ``-b < x < d``, ``w/2 < y < w/2 + f``
* palm          ``-(b + f) < x < -b``, ``-(w/2 + f) < y < w/2 + f``
* grasp space   ``-b < x < d``, ``-w/2 <= y <= w/2``
* corridor      ``-(b + f) - L < x < -(b + f)``, ``|y| < W_c/2``, ``|z| < H_c/2``
  (``L = config.corridor_length``; 0 disables it, the default).

**The depth of an output grasp** is ``config.grasp_depth`` (default 0.02 m, the middle of
GraspNet's label depths) and its translation is ``t = p + delta * a``: the metric then
checks precisely the boxes FAS checked (same ``t``, ``w``, ``d``, ``h = 0.02``), so a grasp
FAS accepts is collision-free and non-empty under the metric against the observed depth
points (the metric also sees the hidden sides of objects, which no depth image shows).

Neighbourhood. The gripper's volume over the whole search (union over all ``w`` and
``delta``) is a box in the gripper frame; the bounding rectangle of its 8 projected
corners contains the projection of every point inside it (a box in front of the camera
projects into the convex hull of its projected corners). Each candidate reads a fixed
``config.window x config.window`` pixel neighbourhood (clamped to the image) placed to
contain that rectangle; when the rectangle does not fit (the candidate is too close to
the camera for the window, or the box crosses the camera plane) the candidate is
marked ``covered=False`` and rejected. :func:`required_window` gives the window that covers every candidate
beyond a given depth. The image is back-projected once (:func:`point_image`) and
each candidate slices its window from it, rotates it into the gripper frame and
compacts the points inside the search volume into ``config.max_points`` rows
(:func:`compact_search_volume`) before the ``(w, delta)`` grid is evaluated; cost is
``O(candidates * (window^2 + max_points * (widths + deltas)))``, independent of the
image size.

Occlusion (``config.occlusion_thickness = t > 0``; off by default): the space behind each
valid depth pixel counts as occupied to ``t`` behind the surface; the exact per-pixel
segment test is :mod:`graspjax.search.occlusion`. The grasp-space (emptiness) test still
counts observed points only, and the compaction keeps the pixels whose segment meets the
search volume (:func:`compact_occlusion_volume`), so ``max_points`` bounds those.

The soft, differentiable twin of this search is :mod:`graspjax.search.soft`.

Everything here is pure and jit/vmap-safe; configs are static (hashable) arguments.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Literal, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from graspjax import geometry, gripper
from graspjax.search import occlusion as occlusion_lib


def _grid(lo: float, hi: float, step: float) -> tuple[float, ...]:
  n = int(round((hi - lo) / step)) + 1
  return tuple(round(lo + i * step, 6) for i in range(n))


@dataclasses.dataclass(frozen=True)
class FASConfig:
  """Fast Analytic Search configuration (all lengths in metres).

  Attributes:
    widths: gripper openings tried (default 0.01..0.10, step 0.01).
    deltas: offsets along the approach axis tried (default -0.02..0.02, step 0.01);
      positive = deeper into the object.
    grasp_depth: the output grasps' depth ``d`` (fingertips at ``t + d * approach``);
      the finger and grasp-space boxes reach ``x < d``.
    height: jaw thickness (metric: 0.02).
    finger_width: finger thickness along the closing axis (metric: 0.01).
    depth_base: palm-to-``t`` distance (metric: 0.02).
    n_min: minimum number of depth points in the grasp space (metric's empty test: 10).
    corridor_length: length of an approach corridor behind the palm that must be free
      of points (0 = off).
    corridor_width, corridor_height: its extent along the closing / height axes.
    cell_depth: statistic over a cell's valid pixels giving the contact depth:
      'median' (robust, default), 'mean', 'min' (nearest surface) or 'center' (the
      depth at the pixel nearest the cell centre, 0 if invalid).
    window: side in pixels of the square neighbourhood each candidate reads (clamped
      to the image's height / width, :func:`window_shape`). Default 112: on the
      benchmark's 288x384 frame (fx 252 px, candidates at 0.35-0.8 m) 99.4% of the
      candidates are covered with ``max_points=3072`` (96 and 2048, the earlier
      default: 94.0%; experiments/benchmarks/fas.py).
    method: how the ``(w, delta)`` grid is evaluated for a candidate. 'grid': the
      metric's masks vmapped over the grid (``O(P n_w n_d)`` elementwise work).
      'factored' (default, same predicate, exact): every box is an ``(x, z)``
      condition that depends only on ``delta`` times a ``|y|`` condition that depends
      only on ``w``, so the grid's collision and grasp-space counts are products of
      ``(n_d, P)`` and ``(P, n_w)`` 0/1 matrices (``O(P (n_w + n_d))`` masks plus two
      small matmuls).
    max_points: the window's points inside the search volume (the union of all boxes
      over the grid, plus 0.1 mm) are compacted into a buffer of this many rows before
      the grid is evaluated (0 = no compaction: all ``window^2`` points). A candidate
      with more points there is marked ``covered=False`` and rejected, like one whose
      window is too small; exact otherwise (points outside the volume are in no box).
    chunk: candidates processed together (``lax.map`` batch size), bounding memory.
    occlusion_thickness: occlusion-aware search (0 = off, the default; ``inf`` = all the
      space behind the surface). The space behind each valid depth pixel along its
      camera ray, from the observed depth ``z`` to ``z + occlusion_thickness`` (m), counts
      as occupied: a ``(w, delta)`` is also rejected when one of these segments meets a
      finger, the palm or the corridor (the grasp-space test still counts the observed
      points only). Exact per pixel (:func:`segment_interval`); see the module docstring.
      On the command line ``inf`` is written ``Infinity``
      (``--set fas.occlusion_thickness=Infinity``).
  """

  widths: tuple[float, ...] = _grid(0.01, 0.10, 0.01)
  deltas: tuple[float, ...] = _grid(-0.02, 0.02, 0.01)
  grasp_depth: float = 0.02
  height: float = gripper.HEIGHT
  finger_width: float = gripper.FINGER_WIDTH
  depth_base: float = gripper.DEPTH_BASE
  n_min: int = gripper.EMPTY_THRESH
  corridor_length: float = 0.0
  corridor_width: float = 0.04
  corridor_height: float = 0.02
  cell_depth: Literal["median", "mean", "min", "center"] = "median"
  window: int = 112
  method: Literal["factored", "grid"] = "factored"
  max_points: int = 3072
  chunk: int = 16
  occlusion_thickness: float = 0.0

  def __post_init__(self):
    if not self.widths or not self.deltas:
      raise ValueError("FASConfig: widths and deltas must be non-empty")
    if min(self.widths) <= 0:
      raise ValueError(f"FASConfig.widths must be > 0, got {self.widths}")
    for name in ("grasp_depth", "height", "finger_width", "depth_base"):
      if getattr(self, name) <= 0:
        raise ValueError(f"FASConfig.{name} must be > 0, got {getattr(self, name)}")
    if self.window < 1:
      raise ValueError(f"FASConfig.window must be >= 1, got {self.window}")
    if self.corridor_length < 0:
      raise ValueError(f"FASConfig.corridor_length must be >= 0, got {self.corridor_length}")
    if not self.occlusion_thickness >= 0:  # also rejects NaN
      raise ValueError("FASConfig.occlusion_thickness must be >= 0 (0 = off, inf = unbounded), "
                       f"got {self.occlusion_thickness}")


class GripperDims(NamedTuple):
  """Gripper dimensions as (differentiable) arrays, metres; see :class:`FASConfig`."""

  height: jax.Array
  finger_width: jax.Array
  depth_base: jax.Array
  grasp_depth: jax.Array
  corridor_length: jax.Array
  corridor_width: jax.Array
  corridor_height: jax.Array


def gripper_dims(config: FASConfig) -> GripperDims:
  """The config's gripper dimensions as float32 scalars (a pytree for grad / vmap)."""
  f = lambda v: jnp.asarray(v, jnp.float32)  # noqa: E731
  return GripperDims(f(config.height), f(config.finger_width), f(config.depth_base),
                     f(config.grasp_depth), f(config.corridor_length),
                     f(config.corridor_width), f(config.corridor_height))


class FASResult(NamedTuple):
  """Per-candidate FAS output (leading shape ``(N,)``, or ``(B, N)`` batched).

  Attributes:
    valid: bool, a feasible (width, delta) was found (and the candidate was valid and
      covered by its window).
    width: chosen opening, m (0 where invalid).
    delta: chosen offset along the approach axis, m (0 where invalid).
    translation: ``(..., 3)`` gripper translation ``p + delta * approach``, m.
    rotation: ``(..., 3, 3)`` the candidate's rotation (unchanged).
    score: the candidate's score, passed through (0 where invalid).
    covered: bool, the window contained the gripper's whole search volume.
    depth: the output grasps' depth (``config.grasp_depth``), m.
  """

  valid: jax.Array
  width: jax.Array
  delta: jax.Array
  translation: jax.Array
  rotation: jax.Array
  score: jax.Array
  covered: jax.Array
  depth: jax.Array


# ------------------------------------------------------------------- search order


def search_order(config: FASConfig) -> tuple[np.ndarray, np.ndarray]:
  """The ``(width, delta)`` grid in priority order: largest delta first, then smallest
  width. Returns float32 ``(n_w * n_d,)`` widths and deltas."""
  pairs = sorted(((d, w) for d in config.deltas for w in config.widths),
                 key=lambda dw: (-dw[0], dw[1]))
  return (np.array([w for _, w in pairs], np.float32),
          np.array([d for d, _ in pairs], np.float32))


def search_box(config: FASConfig) -> tuple[np.ndarray, np.ndarray]:
  """Gripper-frame box (relative to ``p``) containing every box at every ``(w, delta)``.

  Returns ``(lo, hi)``, float64 ``(3,)`` each, metres.
  """
  b, f, d = config.depth_base, config.finger_width, config.grasp_depth
  back = b + f + config.corridor_length
  half_y = max(max(config.widths) / 2 + f, config.corridor_width / 2 if config.corridor_length > 0 else 0)
  half_z = max(config.height / 2, config.corridor_height / 2 if config.corridor_length > 0 else 0)
  lo = np.array([min(config.deltas) - back, -half_y, -half_z])
  hi = np.array([max(config.deltas) + d, half_y, half_z])
  return lo, hi


REFERENCE_FOCAL = 252.0
"""Focal length (pixels) at which :class:`FASConfig`'s default ``window`` and
``max_points`` were measured (the 288x384 network frame, candidates at 0.35-0.8 m)."""


def scale_to_focal(config: FASConfig, K, reference_focal: float = REFERENCE_FOCAL) -> FASConfig:
  """``config`` with ``window`` and ``max_points`` scaled from ``reference_focal`` to the
  focal length of ``K`` (the larger of fx, fy): a window spans the same metric extent
  when it grows with f, and the points of the search volume grow with f^2. Rounded up to
  16 px and 1,024 rows; never below the given sizes (a lower focal length keeps them).

  Full-resolution frames need it: the defaults cover 99.4% of candidates at f = 252 px;
  a 1280x720 RealSense frame has f = 927 px (window 416, 41,984 points), 640x360 463 px
  (208, 11,264). Coverage and cost per size: ``experiments/benchmarks/fas.py --compare``.
  """
  K = np.asarray(K, np.float64)
  s = max(float(K[0, 0]), float(K[1, 1])) / float(reference_focal)
  if s <= 1:
    return config
  window = int(-(-config.window * s // 16) * 16)
  max_points = int(-(-config.max_points * s * s // 1024) * 1024) if config.max_points > 0 else 0
  return dataclasses.replace(config, window=window, max_points=max_points)


def required_window(config: FASConfig, K, image_hw, min_depth: float) -> int:
  """A window side (pixels) that covers every candidate whose contact point projects
  into the ``image_hw = (H, W)`` image and lies at depth ``>= min_depth`` (m), for any
  rotation.

  Conservative bound: the search box lies in a ball of radius ``r`` around its centre
  ``c`` (at most ``|c|`` from ``p``); for a point ``q`` in the ball and the ball centre
  ``m``, ``|q_x/q_z - m_x/m_z| <= r sqrt(1 + (m_x/m_z)^2) / q_z`` with
  ``q_z >= p_z - |c| - r``, and ``|m_x/m_z|`` is bounded by the image's field of view
  (``|m_x/m_z| <= (tan_p p_z + |c|) / (p_z - |c|)``, worst at ``p_z = min_depth``).
  """
  lo, hi = search_box(config)
  K = np.asarray(K, np.float64)
  h, w = image_hw
  centre = (lo + hi) / 2
  r = float(np.linalg.norm((hi - lo) / 2))
  reach = r + float(np.linalg.norm(centre))
  z_near = min_depth - reach
  if z_near <= 0:
    raise ValueError(f"required_window: min_depth {min_depth} m must exceed the gripper's "
                     f"reach {reach:.3f} m")
  spans = []
  for f, c, n in ((K[0, 0], K[0, 2], w), (K[1, 1], K[1, 2], h)):
    tan_p = max(abs(-0.5 - c), abs(n - 0.5 - c)) / f  # |p_x / p_z| for p in the image
    off = float(np.linalg.norm(centre))
    tan = (tan_p * min_depth + off) / (min_depth - off)  # bound on |m_x / m_z|
    spans.append(2 * f * r * math.sqrt(1 + tan * tan) / z_near)
  return int(math.ceil(max(spans))) + 3


def _corners(lo, hi):
  lo = jnp.asarray(lo, jnp.float32)
  hi = jnp.asarray(hi, jnp.float32)
  sel = jnp.asarray(np.array(np.meshgrid([0, 1], [0, 1], [0, 1], indexing="ij")).reshape(3, 8).T,
                    jnp.float32)
  return lo + sel * (hi - lo)  # (8, 3)


def window_origin(point, rotation, K, image_hw, config: FASConfig):
  """Where a candidate's pixel window lies and whether it covers the search volume.

  Args:
    point: ``(3,)`` contact point ``p`` (camera frame, m).
    rotation: ``(3, 3)`` gripper rotation.
    K: ``(3, 3)`` intrinsics of the depth image.
    image_hw: static ``(H, W)``.
    config: static :class:`FASConfig`.

  Returns: ``(v0, u0, covered)``: int32 top-left row and column of the window (of
  :func:`window_shape` pixels) and a bool that is True when every pixel whose point
  could lie in any gripper box at any ``(w, delta)`` is inside the window.
  """
  h, w = image_hw
  win_h, win_w = window_shape(config, image_hw)
  lo, hi = search_box(config)
  corners = point + _corners(lo, hi) @ rotation.T  # (8, 3) camera frame
  in_front = jnp.all(corners[:, 2] > 1e-4)
  z = jnp.where(corners[:, 2] > 1e-4, corners[:, 2], 1.0)
  u = K[0, 0] * corners[:, 0] / z + K[0, 2]
  v = K[1, 1] * corners[:, 1] / z + K[1, 2]
  margin = 0.01  # pixels, against rounding at the rectangle's edge

  def axis(c, n, win):
    lo_px = jnp.clip(jnp.floor(c.min() - margin), 0, n - 1)
    hi_px = jnp.clip(jnp.ceil(c.max() + margin), 0, n - 1)
    span = hi_px - lo_px + 1
    start = jnp.clip(lo_px - jnp.floor((win - span) / 2), 0, n - win)
    empty = (c.max() + margin < 0) | (c.min() - margin > n - 1)  # wholly outside: nothing to see
    return start.astype(jnp.int32), (span <= win) | empty

  u0, ok_u = axis(u, w, win_w)
  v0, ok_v = axis(v, h, win_h)
  return v0, u0, in_front & ok_u & ok_v


def window_shape(config: FASConfig, image_hw) -> tuple[int, int]:
  """Static ``(rows, cols)`` of a candidate's window in an ``image_hw = (H, W)`` image:
  ``config.window`` clamped to the image (a window as tall / wide as the image holds
  every pixel of that axis, so the clamp changes no result, only the cost)."""
  return min(config.window, image_hw[0]), min(config.window, image_hw[1])


def window_points(depth, K, v0, u0, window: int):
  """Camera-frame points ``(window^2, 3)`` and validity ``(window^2,)`` of the depth
  pixels in the window with top-left ``(v0, u0)`` (same formula as
  :func:`graspjax.geometry.depth_to_points`)."""
  patch = jax.lax.dynamic_slice(depth, (v0, u0), (window, window))
  jj, ii = jnp.meshgrid(jnp.arange(window, dtype=jnp.float32), jnp.arange(window, dtype=jnp.float32),
                        indexing="xy")
  uv = jnp.stack([u0.astype(jnp.float32) + jj, v0.astype(jnp.float32) + ii], -1)
  pts = geometry.back_project(uv, patch, K).reshape(-1, 3)
  z = patch.reshape(-1)
  valid = (z > 0) & jnp.isfinite(z)
  return jnp.where(valid[:, None], pts, 0.0), valid


def point_image(depth, K):
  """The depth image's camera-frame points once per image, for the windows of all its
  candidates: ``(channels (3, H, W), valid (H, W))``, m. Channel ``i`` is coordinate
  ``i`` of :func:`graspjax.geometry.depth_to_points` (0 where invalid): bit-identical to
  what :func:`window_points` computes per window."""
  valid = (depth > 0) & jnp.isfinite(depth)
  pts = jnp.where(valid[..., None], geometry.depth_to_points(depth, K), 0.0)
  return jnp.moveaxis(pts, -1, 0), valid


def window_gripper_frame(channels, valid, v0, u0, point, rotation, window_hw):
  """The window's points in the gripper frame at ``delta = 0``, ``R^T (q - p)``.

  Args:
    channels: ``(3, H, W)`` and valid ``(H, W)`` from :func:`point_image`.
    v0, u0: int32 top-left of the window (:func:`window_origin`).
    point: ``(3,)`` contact point ``p``; rotation ``(3, 3)``.
    window_hw: static ``(rows, cols)`` of the window (:func:`window_shape`).

  Returns: ``(local (rows * cols, 3), valid (rows * cols,))``. The rotation is written
  as broadcast multiply-adds: a ``K = 3`` dot is several times slower on CPU.
  """
  rows, cols = window_hw
  c = jax.lax.dynamic_slice(channels, (0, v0, u0), (3, rows, cols)).reshape(3, -1)
  ok = jax.lax.dynamic_slice(valid, (v0, u0), (rows, cols)).reshape(-1)
  d = [c[i] - point[i] for i in range(3)]
  local = jnp.stack([d[0] * rotation[0, j] + d[1] * rotation[1, j] + d[2] * rotation[2, j]
                     for j in range(3)], -1)
  return local, ok


def prefix_count(mask):
  """Inclusive int32 prefix count of a bool ``(P,)`` (the integers of
  ``jnp.cumsum(mask)``), by bit packing: 32 flags per uint32 word, a cumsum over the
  words' popcounts, and the popcount of each word's lower bits. Elementwise work plus
  a ``P / 32`` cumsum: several times cheaper on CPU than XLA's cumsum of ``P``."""
  n = mask.shape[0]
  words_n = -(-n // 32)
  bits = jnp.pad(mask, (0, words_n * 32 - n)).reshape(words_n, 32).astype(jnp.uint32)
  shift = jnp.arange(32, dtype=jnp.uint32)
  words = jnp.sum(bits << shift, axis=1, dtype=jnp.uint32)  # distinct bits: the sum is the OR
  count = jax.lax.population_count(words).astype(jnp.int32)
  before = jnp.cumsum(count) - count  # flags in earlier words
  lower = words[:, None] & ((jnp.uint32(1) << shift) - jnp.uint32(1))[None, :]  # bits below k
  rank = before[:, None] + jax.lax.population_count(lower).astype(jnp.int32)
  return (rank + bits.astype(jnp.int32)).reshape(-1)[:n]


# --------------------------------------------------------------------- hard search


def compact_search_volume(local, valid, config: FASConfig):
  """Move the points inside the search volume to the front of a ``config.max_points``
  buffer (prefix count, scatter of source indices with ``mode='drop'``, gather).

  Args:
    local: ``(P, 3)`` gripper-frame points at ``delta = 0``; valid ``(P,)``.

  Returns: ``(local (M, 3), valid (M,), fits)`` with ``M = config.max_points``; ``fits``
  is False when more than ``M`` points lie in the volume (some were dropped).
  """
  lo, hi = _search_box_f32(config)
  inside = valid
  for j in range(3):
    inside = inside & (local[:, j] >= lo[j]) & (local[:, j] <= hi[j])
  (buf,), bvalid, fits = _compact((local,), inside, config.max_points)
  return buf, bvalid, fits


def _search_box_f32(config: FASConfig):
  """:func:`search_box` grown by 0.1 mm, float32: a superset of the union of the boxes
  despite float32 rounding."""
  lo, hi = search_box(config)
  margin = 1e-4
  return np.asarray(lo - margin, np.float32), np.asarray(hi + margin, np.float32)


def _compact(columns, inside, m: int):
  """Stream compaction of the rows where ``inside`` (bool ``(P,)``) is True: each
  ``(P, C)`` array of ``columns`` -> ``(m, C)``, rows in order, zero-padded.

  The k-th inside row goes to slot k (dropped when k >= m). Only the int32 source index
  is scattered, every row to a distinct slot (the outside ones to out-of-range slots
  ``m + P + i``, dropped), then the rows are gathered column by column.
  Returns ``(columns, valid (m,), fits)``.
  """
  n = inside.shape[0]
  rank = prefix_count(inside) - 1
  i = jnp.arange(n, dtype=jnp.int32)
  slot = jnp.where(inside, rank, m + n + i)
  src = jnp.full((m,), n, jnp.int32).at[slot].set(i, mode="drop", unique_indices=True)
  out = tuple(jnp.stack([jnp.take(c[:, j], src, mode="fill", fill_value=0.0) for j in range(c.shape[1])], -1)
              for c in columns)
  count = inside.sum()
  return out, jnp.arange(m) < count, count <= m


def compact_occlusion_volume(local, rays, valid, config: FASConfig):
  """:func:`compact_search_volume` for the occlusion-aware search: keep the pixels whose
  occluded segment (depth ``z`` to ``z + config.occlusion_thickness``, which includes the
  observed point) meets the search volume.

  Args: local ``(P, 3)``, rays ``(P, 3)`` (:func:`window_rays`), valid ``(P,)``.

  Returns: ``(local (M, 3), rays (M, 3), valid (M,), fits)``. Rows outside every box
  and whose segment meets none are the only ones dropped, so the result is exact while
  ``fits``.
  """
  lo, hi = _search_box_f32(config)
  first, last = occlusion_lib.segment_interval(local, rays, jnp.asarray(lo), jnp.asarray(hi))
  t = jnp.float32(config.occlusion_thickness)
  inside = valid & (jnp.maximum(first, 0.0) < jnp.minimum(last, t))
  (buf, rbuf), bvalid, fits = _compact((local, rays), inside, config.max_points)
  return buf, rbuf, bvalid, fits



def _check(local, valid, width, delta, config: FASConfig):
  """One ``(w, delta)`` for one candidate: ``(feasible, n_collision, n_inner)``.

  ``local``: ``(P, 3)`` points in the gripper frame at ``delta = 0`` (``R^T (q - p)``).
  The masks are the metric's, :func:`graspjax.gripper.boxes` (docs/metric.md, step 5).
  """
  q = jnp.stack([local[:, 0] - delta, local[:, 1], local[:, 2]], -1)
  f, b = config.finger_width, config.depth_base
  box = gripper.boxes(q, width, config.grasp_depth, config.height, f, b)
  occupied = box.occupied
  if config.corridor_length > 0:
    occupied = occupied | gripper.approach_box(q, config.corridor_length, config.corridor_width,
                                               config.corridor_height, f, b)
  n_collision = jnp.sum(occupied & valid)
  n_inner = jnp.sum(box.inner & valid)
  return (n_collision == 0) & (n_inner >= config.n_min), n_collision, n_inner


def _counts_factored(local, valid, widths_grid, deltas_grid, config: FASConfig):
  """All of the ``(w, delta)`` grid for one candidate at once: ``(n_collision, n_inner)``,
  ``(n_d, n_w)`` float32 (exact integer counts).

  ``widths_grid (n_w,)``, ``deltas_grid (n_d,)`` (any order). Exactly the predicate of
  :func:`_check`, in the per-axis interval form of :mod:`graspjax.gripper`: fingers
  ``outer_y & ~inner_y``, palm ``outer_y``, grasp space ``inner_y`` (functions of
  ``|y|`` and ``w`` only) times ``x`` intervals (functions of ``x - delta`` only).
  """
  x = local[:, 0][None, :] - deltas_grid[:, None]  # (n_d, P)
  z = local[:, 2]
  ay = jnp.abs(local[:, 1])
  f, b = config.finger_width, config.depth_base
  in_z = gripper.z_slab(z, config.height) & valid  # (P,)
  fingers_x = in_z & gripper.finger_x(x, config.grasp_depth, b)  # (n_d, P): finger / grasp-space slab
  palm_x = in_z & gripper.palm_x(x, f, b)
  width = widths_grid[None, :]  # (1, n_w)
  palm_y = gripper.outer_y(ay[:, None], width, f)  # (P, n_w)
  inner_y = gripper.inner_y(ay[:, None], width)
  # fingers_y = palm_y & ~inner_y, and the finger and palm x-slabs are disjoint, so
  # #fingers + #palm = (fingers_x | palm_x) @ palm_y - fingers_x @ inner_y: 0/1 matmuls
  # with exact integer counts, (n_d, n_w) each; both are blocks of ONE matmul
  n_d, n_w = deltas_grid.shape[0], widths_grid.shape[0]
  rows = jnp.concatenate([fingers_x, fingers_x | palm_x], 0).astype(jnp.float32)  # (2 n_d, P)
  cols = jnp.concatenate([inner_y, palm_y], 1).astype(jnp.float32)  # (P, 2 n_w)
  counts = jnp.dot(rows, cols, precision=jax.lax.Precision.HIGHEST)
  n_inner = counts[:n_d, :n_w]
  n_collision = counts[n_d:, n_w:] - n_inner
  if config.corridor_length > 0:
    corridor = (gripper.approach_x(x, config.corridor_length, f, b) & valid
                & (ay < config.corridor_width / 2) & (jnp.abs(z) < config.corridor_height / 2))
    n_collision = n_collision + corridor.sum(-1, dtype=jnp.float32)[:, None]
  return n_collision, n_inner


def _grid_axes(config: FASConfig):
  """Sorted unique widths / deltas and, for the priority order of :func:`search_order`,
  the flat index into the ``(n_d, n_w)`` grid of each configuration."""
  widths, deltas = search_order(config)
  uw = np.unique(np.asarray(config.widths, np.float32))
  ud = np.unique(np.asarray(config.deltas, np.float32))
  flat = np.searchsorted(ud, deltas) * len(uw) + np.searchsorted(uw, widths)
  return uw, ud, flat


def fas_candidate(depth, K, point, rotation, config: FASConfig, mask=True, score=1.0) -> FASResult:
  """Hard FAS for ONE candidate (vmap it; :func:`fas` does).

  Args:
    depth: ``(H, W)`` depth image, metres (0 or non-finite = invalid).
    K: ``(3, 3)`` its intrinsics.
    point: ``(3,)`` contact point ``p`` (camera frame, m; ``p_z > 0``).
    rotation: ``(3, 3)`` gripper rotation, columns [approach, closing, height].
    config: static :class:`FASConfig`.
    mask: bool, False for padding candidates.
    score: the candidate's score (passed through).

  Returns: :class:`FASResult` with scalar fields (``translation (3,)``, ``rotation (3,3)``).
  (Vmapped over candidates with ``depth`` shared, :func:`point_image` runs once.)
  """
  K = jnp.asarray(K, jnp.float32)
  channels, valid = point_image(jnp.asarray(depth, jnp.float32), K)
  return _fas_candidate(channels, valid, K, point, rotation, config, mask, score)


def _fas_candidate(channels, valid_image, K, point, rotation, config: FASConfig, mask, score):
  """:func:`fas_candidate` on the image's :func:`point_image`."""
  point = jnp.asarray(point, jnp.float32)
  rotation = jnp.asarray(rotation, jnp.float32)
  feasible, _, _, covered = _candidate_grid(channels, valid_image, K, point, rotation, config)
  widths, deltas = search_order(config)
  ok = jnp.asarray(mask) & covered & (point[2] > 0) & jnp.any(feasible)
  k = jnp.argmax(feasible)
  width = jnp.where(ok, jnp.asarray(widths)[k], 0.0)
  delta = jnp.where(ok, jnp.asarray(deltas)[k], 0.0)
  return FASResult(
    valid=ok, width=width, delta=delta, translation=point + delta * rotation[:, 0],
    rotation=rotation, score=jnp.where(ok, jnp.asarray(score, jnp.float32), 0.0),
    covered=covered, depth=jnp.asarray(config.grasp_depth, jnp.float32),
  )


def _candidate_grid(channels, valid_image, K, point, rotation, config: FASConfig):
  """The whole ``(w, delta)`` grid of one candidate, in :func:`search_order` order:
  ``(feasible (K,), collides (K,), n_inner (K,), covered ())``."""
  v0, u0, covered = window_origin(point, rotation, K, valid_image.shape, config)
  window_hw = window_shape(config, valid_image.shape)
  local, valid = window_gripper_frame(channels, valid_image, v0, u0, point, rotation, window_hw)
  occlusion = config.occlusion_thickness > 0
  rays = occlusion_lib.window_rays(channels, valid_image, v0, u0, rotation, window_hw) if occlusion else None
  if config.max_points > 0:
    if occlusion:
      local, rays, valid, fits = compact_occlusion_volume(local, rays, valid, config)
    else:
      local, valid, fits = compact_search_volume(local, valid, config)
    covered = covered & fits
  widths, deltas = search_order(config)
  uw, ud, flat = _grid_axes(config)
  if config.method == "grid":
    _, n_collision, n_inner = jax.vmap(lambda w, d: _check(local, valid, w, d, config))(
      jnp.asarray(widths), jnp.asarray(deltas))
  elif config.method == "factored":
    n_collision, n_inner = _counts_factored(local, valid, jnp.asarray(uw), jnp.asarray(ud), config)
    n_collision = n_collision.reshape(-1)[jnp.asarray(flat)]
    n_inner = n_inner.reshape(-1)[jnp.asarray(flat)]
  else:
    raise ValueError(f"FASConfig.method must be 'factored' or 'grid', got {config.method!r}")
  collides = n_collision > 0
  if occlusion:
    hidden = occlusion_lib.occlusion_grid(local, rays, valid, jnp.asarray(uw), jnp.asarray(ud), config)
    collides = collides | hidden.reshape(-1)[jnp.asarray(flat)]
  feasible = ~collides & (n_inner >= config.n_min)
  return feasible, collides, n_inner.astype(jnp.int32), covered


class FASGrid(NamedTuple):
  """Every ``(w, delta)`` of every candidate (:func:`search_grid`); the configurations
  are in :func:`search_order` order (last axis ``K = n_w * n_d``).

  Attributes:
    feasible: bool ``(N, K)``: no collision and a non-empty grasp space.
    collides: bool ``(N, K)``: a depth point, or (occlusion on) an occluded segment, meets
      a finger, the palm or the corridor.
    n_inner: ``(N, K)`` depth points in the grasp space.
    covered: bool ``(N,)``, as :attr:`FASResult.covered`.
  """

  feasible: jax.Array
  collides: jax.Array
  n_inner: jax.Array
  covered: jax.Array


def search_grid(depth, K, point, rotation, config: FASConfig) -> FASGrid:
  """The per-configuration verdicts behind :func:`fas` for ``N`` candidates of one image
  (for tests and analysis; :func:`fas` picks the first feasible one).

  Args: depth ``(H, W)`` m; K ``(3, 3)``; point ``(N, 3)``; rotation ``(N, 3, 3)``;
  config static. Returns :class:`FASGrid`.
  """
  depth = jnp.asarray(depth, jnp.float32)
  K = jnp.asarray(K, jnp.float32)
  channels, valid = point_image(depth, K)
  one = lambda p, r: _candidate_grid(channels, valid, K, jnp.asarray(p, jnp.float32),  # noqa: E731
                                     jnp.asarray(r, jnp.float32), config)
  return FASGrid(*jax.vmap(one)(point, rotation))


search_grid_jit = jax.jit(search_grid, static_argnames=("config",))


def _pad_to_window(depth, window: int):
  h, w = depth.shape[-2:]
  ph, pw = max(0, window - h), max(0, window - w)
  if ph or pw:
    pad = [(0, 0)] * (depth.ndim - 2) + [(0, ph), (0, pw)]
    depth = jnp.pad(depth, pad)
  return depth


def fas(depth, K, point, rotation, config: FASConfig, mask=None, score=None) -> FASResult:
  """Hard FAS for ``N`` candidates of one image (vmapped :func:`fas_candidate`).

  Args:
    depth: ``(H, W)`` metres; K ``(3, 3)``; point ``(N, 3)``; rotation ``(N, 3, 3)``;
    mask: ``(N,)`` bool (default all True); score: ``(N,)`` (default ones).

  Returns: :class:`FASResult` with leading shape ``(N,)``. Jit it with
  ``config`` static (see :func:`fas_jit`).
  """
  depth = jnp.asarray(depth, jnp.float32)
  n = point.shape[0]
  mask = jnp.ones((n,), bool) if mask is None else mask
  score = jnp.ones((n,), jnp.float32) if score is None else score
  K = jnp.asarray(K, jnp.float32)
  channels, valid = point_image(depth, K)  # once per image, shared by every candidate
  one = lambda a: _fas_candidate(channels, valid, K, a[0], a[1], config, a[2], a[3])  # noqa: E731
  return jax.lax.map(one, (point, rotation, mask, score), batch_size=min(config.chunk, max(n, 1)))


fas_jit = jax.jit(fas, static_argnames=("config",))


def fas_batched(depth, K, point, rotation, config: FASConfig, mask=None, score=None) -> FASResult:
  """:func:`fas` over a batch of images: depth ``(B, H, W)``, K ``(B, 3, 3)``,
  point ``(B, N, 3)``, rotation ``(B, N, 3, 3)``, mask/score ``(B, N)``."""
  b, n = point.shape[:2]
  mask = jnp.ones((b, n), bool) if mask is None else mask
  score = jnp.ones((b, n), jnp.float32) if score is None else score
  return jax.vmap(lambda d, k, p, r, m, s: fas(d, k, p, r, config, m, s))(
    depth, K, point, rotation, mask, score)


# ---------------------------------------------------------------- cell depths


def _cell_ranges(n: int, g: int) -> tuple[np.ndarray, np.ndarray, int]:
  """Per cell, the first pixel index and the static max cell size, using the pixel ->
  cell rule of :func:`graspjax.geometry.pixel_to_cell` (``floor((i + 0.5) g / n)``)."""
  cell = np.floor((np.arange(n) + 0.5) * (g / n)).astype(np.int64)
  starts = np.searchsorted(cell, np.arange(g), side="left")
  ends = np.searchsorted(cell, np.arange(g), side="right")
  return starts, ends, int((ends - starts).max())


def cell_depths(depth, grid_hw, statistic: str = "median"):
  """Robust depth of every grid cell over its valid pixels, ``(G_H, G_W)`` metres.

  Args:
    depth: ``(H, W)`` metres, 0 / non-finite = invalid.
    grid_hw: static ``(G_H, G_W)``.
    statistic: 'median' (the mean of the two middle values), 'mean', 'min', or
      'center' (the pixel at the cell centre, rounded down).

  Returns: float32 ``(G_H, G_W)``; 0 where a cell has no valid pixel.
  """
  h, w = depth.shape
  gh, gw = grid_hw
  rs, re, ch = _cell_ranges(h, gh)
  cs, ce, cw = _cell_ranges(w, gw)
  depth = jnp.asarray(depth, jnp.float32)
  if statistic == "center":
    rows = jnp.asarray(((rs + re - 1) // 2).astype(np.int32))
    cols = jnp.asarray(((cs + ce - 1) // 2).astype(np.int32))
    z = depth[rows[:, None], cols[None, :]]
    return jnp.where(jnp.isfinite(z) & (z > 0), z, 0.0)
  ri = rs[:, None] + np.arange(ch)[None]  # (G_H, ch)
  rm = ri < re[:, None]
  ci = cs[:, None] + np.arange(cw)[None]
  cm = ci < ce[:, None]
  ri, ci = np.minimum(ri, h - 1), np.minimum(ci, w - 1)
  patch = depth[jnp.asarray(ri)[:, None, :, None], jnp.asarray(ci)[None, :, None, :]]  # (gh,gw,ch,cw)
  inside = jnp.asarray(rm[:, None, :, None] & cm[None, :, None, :])
  valid = inside & jnp.isfinite(patch) & (patch > 0)
  patch = patch.reshape(gh, gw, -1)
  valid = valid.reshape(gh, gw, -1)
  n = valid.sum(-1)
  if statistic == "mean":
    out = jnp.where(valid, patch, 0.0).sum(-1) / jnp.maximum(n, 1)
  elif statistic == "min":
    out = jnp.where(valid, patch, jnp.inf).min(-1)
  elif statistic == "median":
    s = jnp.sort(jnp.where(valid, patch, jnp.inf), axis=-1)
    lo = jnp.take_along_axis(s, jnp.maximum((n - 1) // 2, 0)[..., None], -1)[..., 0]
    hi = jnp.take_along_axis(s, jnp.maximum(n // 2, 0)[..., None], -1)[..., 0]
    out = 0.5 * (jnp.where(n > 0, lo, 0.0) + jnp.where(n > 0, hi, 0.0))
  else:
    raise ValueError(f"cell_depths: statistic must be median|mean|min|center, got {statistic!r}")
  return jnp.where(n > 0, out, 0.0)


