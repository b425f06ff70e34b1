"""The authors' released grasp search (RGB Matters code), jitted: an ablation of FAS.

The released code (GouMinghao/rgb_matters, ``convert_grasp`` with
``ModelFreeCollisionDetector``; read, not copied; docs/method.md, "The authors' released
search") replaces the paper's search by a cheaper, different one. :func:`released_search`
reimplements it as a pure JAX function with static shapes, so the detector can run it in place of
:func:`graspjax.search.fas.fas` (``DetectorConfig.search = 'released'``). For one image:

1. **Search cloud.** Every valid pixel of the depth image back-projected with its K
   (:func:`graspjax.geometry.depth_to_points`), voxel down-sampled at ``config.voxel``
   (5 mm): open3d's ``voxel_down_sample``, the mean of the points of every occupied voxel
   of a grid anchored at the cloud's minimum minus half a voxel
   (:func:`voxel_down_sample`: a sort of packed voxel keys and a segment sum into a
   static ``config.max_voxels`` buffer, with a ``fits`` flag). The release first
   crops the cloud to the ground-truth foreground's bounding box (+ 2 cm); that needs
   ground truth, so it is not done here: the whole frame is the search cloud.
2. **Grid.** Every candidate (contact point ``p``, rotation ``R``, columns [approach,
   closing, height]) is expanded to ``widths x deltas`` (shipped: 0.10 m x {-0.01, 0,
   0.01} m) with translation ``t = p + delta * e_z``: the shift is along the CAMERA z
   axis (``config.shift = 'approach'`` shifts along the approach instead). The grasps
   have depth ``d = config.grasp_depth`` (0.04) and height ``h = config.height`` (0.02).
3. **Tests** (gripper frame ``q = R^T (v - t)`` of each voxel ``v``; finger length
   ``L = 0.06``, finger width ``f = 0.01``, corridor ``c = max(approach_dist, f)``
   (``approach_dist`` 0.05); all boxes ``-h/2 < q_z < h/2``):

   * fingers ``d - L < q_x < d``, ``w/2 < |q_y| < w/2 + f`` (strict as shipped, each side);
   * palm ("bottom") ``d - L - f < q_x <= d - L``, ``|q_y| < w/2 + f``;
   * corridor ("shifting") ``d - L - f - c < q_x <= d - L - f``, ``|q_y| < w/2 + f``;
   * grasp space ("inner") ``d - L < q_x < d``, ``-w/2 <= q_y <= w/2``.

   Collision: ``n_occupied / (V_occupied + 1e-6) > collision_thresh`` with the boxes'
   volumes in voxels (``V = h (2 L f + (w + 2 f) f + (w + 2 f) c) / voxel^3``); empty:
   ``n_inner / (h L w / voxel^3) < empty_thresh``. At the shipped values that is
   "2 voxels or more in the gripper" and "fewer than 10 voxels between the fingers".
   Both ratios are turned into integer count thresholds on the host, in float64 with the
   release's own formulas (:func:`count_thresholds`), so the device compares integers.
4. **Choice.** The release scores every survivor ``score + w/10 - delta`` and runs grasp
   NMS over all of them; within one candidate (same rotation, translations 1-2 cm apart)
   that keeps its best-scored survivor: the SMALLEST shift (toward the camera), then the
   widest opening (``config.select = 'released'``; ``'paper'`` = deepest, then
   narrowest). The per-candidate choice is made here directly; the NMS across
   candidates is the detector's. (The one case that differs: when another candidate's
   grasp suppresses this candidate's best survivor, the release can still keep one of
   its other survivors if it lies 3 cm or more from the suppressor; here the candidate
   then has no grasp.) ``config.score = 'released'`` also adds the release's
   ``w/10 - delta`` to the output score (default ``'candidate'``: the candidate's score,
   as FAS).

Cost. The voxel buffer is sorted by voxel key, so the voxels whose x key lies within a
candidate's reach along the camera x axis are one contiguous run; each candidate reads
that run (``config.max_slab`` rows), rotates it into its frame, compacts the voxels
inside the union of its boxes over the grid (plus 0.1 mm) into ``config.max_points``
rows, and evaluates the grid on those: ``O(candidates * (max_slab + max_points *
grid))``. A candidate whose run or box holds more voxels than its buffer is marked
``covered=False`` and rejected; the search is exact otherwise (the dropped voxels lie in
no box).

The output is a :class:`graspjax.search.fas.FASResult`, so the detector's NMS and output format
are unchanged. The slow, obviously-correct numpy twin is
experiments/benchmarks/released_fas.py (``ReleasedSearch``; its ``from_config`` maps a
:class:`ReleasedConfig` onto it); tests/test_released.py checks that the two agree.
"""

from __future__ import annotations

import dataclasses
from typing import Literal, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from graspjax import geometry
from graspjax.search import fas as fas_lib


@dataclasses.dataclass(frozen=True)
class ReleasedConfig:
  """The released search's settings (lengths in metres); defaults = as shipped.

  Attributes:
    widths: openings tried (shipped: one, 0.10).
    deltas: shifts tried (shipped: -0.01, 0, 0.01), along ``shift``.
    shift: 'camera_z' (shipped: ``t = p + delta * (0, 0, 1)``) or 'approach'
      (``t = p + delta * approach``, the paper's axis).
    grasp_depth: the grasps' depth ``d`` (shipped 0.04); fingertips at ``q_x = d``.
    height: jaw thickness ``h`` (0.02).
    finger_width: ``f`` (0.01). finger_length: ``L`` (0.06).
    approach_dist: the corridor behind the palm (0.05; clamped below by
      ``finger_width`` as shipped).
    collision_thresh: collision when points / volume (in voxels) of the fingers, palm and
      corridor exceeds it (0.001).
    empty_thresh: empty when points / volume (in voxels) of the grasp space is below it
      (0.01).
    voxel: voxel side of the down-sampling and of the volumes (0.005).
    max_voxels: static size of the voxel buffer (0, the default: one slot per pixel,
      always enough; its size costs only the per-image voxelisation, not the
      per-candidate search). An image with more occupied voxels marks all its
      candidates ``covered=False``.
    max_slab: per candidate, the voxels whose x key lies within the candidate's reach
      along the camera x axis (a contiguous run of the key-sorted buffer) are read into
      a buffer of this many rows (0 = the whole voxel buffer). A candidate with a longer
      run is marked ``covered=False``.
    max_points: per candidate, voxels inside the union of its boxes over the grid are
      compacted into this many rows (0 = no compaction: the grid is evaluated on the
      whole buffer). A candidate with more is marked ``covered=False``.
    select: 'released' (smallest ``delta``, then widest: the order of the release's
      ``w/10 - delta`` score) or 'paper' (largest ``delta``, then narrowest).
    score: 'candidate' (the output score is the candidate's, as FAS) or 'released'
      (plus ``w/10 - delta`` of the chosen entry, as the release scores it).
    chunk: candidates processed together (``lax.map`` batch size).
  """

  widths: tuple[float, ...] = (0.10,)
  deltas: tuple[float, ...] = (-0.01, 0.0, 0.01)
  shift: Literal["camera_z", "approach"] = "camera_z"
  grasp_depth: float = 0.04
  height: float = 0.02
  finger_width: float = 0.01
  finger_length: float = 0.06
  approach_dist: float = 0.05
  collision_thresh: float = 0.001
  empty_thresh: float = 0.01
  voxel: float = 0.005
  max_voxels: int = 0
  max_slab: int = 16384
  max_points: int = 4096
  select: Literal["released", "paper"] = "released"
  score: Literal["candidate", "released"] = "candidate"
  chunk: int = 16

  def __post_init__(self):
    if not self.widths or not self.deltas:
      raise ValueError("ReleasedConfig: widths and deltas must be non-empty")
    if min(self.widths) <= 0:
      raise ValueError(f"ReleasedConfig.widths must be > 0, got {self.widths}")
    for name in ("height", "finger_width", "finger_length", "voxel"):
      if not getattr(self, name) > 0:
        raise ValueError(f"ReleasedConfig.{name} must be > 0, got {getattr(self, name)}")
    for name in ("approach_dist", "collision_thresh", "empty_thresh"):
      if not getattr(self, name) >= 0:
        raise ValueError(f"ReleasedConfig.{name} must be >= 0, got {getattr(self, name)}")
    if min(self.max_voxels, self.max_slab, self.max_points) < 0 or self.chunk < 1:
      raise ValueError("ReleasedConfig: max_voxels, max_slab and max_points must be >= 0 and "
                       f"chunk >= 1, got {self.max_voxels}, {self.max_slab}, {self.max_points}, "
                       f"{self.chunk}")
    if self.shift not in ("camera_z", "approach"):
      raise ValueError("ReleasedConfig.shift: expected 'camera_z' or 'approach', "
                       f"got {self.shift!r}")
    if self.select not in ("released", "paper"):
      raise ValueError("ReleasedConfig.select: expected 'released' or 'paper', "
                       f"got {self.select!r}")
    if self.score not in ("candidate", "released"):
      raise ValueError("ReleasedConfig.score: expected 'candidate' or 'released', "
                       f"got {self.score!r}")


# ------------------------------------------------------------------ host-side constants


def corridor(config: ReleasedConfig) -> float:
  """The corridor length the release uses: ``max(approach_dist, finger_width)``."""
  return max(config.approach_dist, config.finger_width)


def grid(config: ReleasedConfig) -> tuple[np.ndarray, np.ndarray]:
  """The ``(width, delta)`` grid in the release's ``product(widths, deltas)`` order:
  float64 ``(G,)`` widths and deltas, ``G = n_w * n_d``."""
  width = np.repeat(np.asarray(config.widths, np.float64), len(config.deltas))
  delta = np.tile(np.asarray(config.deltas, np.float64), len(config.widths))
  return width, delta


def priority(config: ReleasedConfig) -> np.ndarray:
  """Grid indices (into :func:`grid`) from most to least preferred: 'released' by the
  release's ``w/10 - delta`` descending, 'paper' by ``delta`` descending then ``w``
  ascending; ties keep the grid order (``np.argmax``'s first maximum)."""
  width, delta = grid(config)
  if config.select == "released":
    key = width / 10 - delta
    return np.asarray(sorted(range(len(width)), key=lambda i: -key[i]), np.int64)
  return np.asarray(sorted(range(len(width)), key=lambda i: (-delta[i], width[i])), np.int64)


def _smallest_count(pred, guess: float) -> int:
  """Smallest integer ``n >= 0`` with ``pred(n)`` (``pred`` monotone, near ``guess``)."""
  n = max(0, int(np.floor(guess)) - 2)
  while n > 0 and pred(n - 1):
    n -= 1
  while not pred(n):
    n += 1
  return n


def count_thresholds(config: ReleasedConfig) -> tuple[np.ndarray, np.ndarray]:
  """The release's density rules as integer counts, per grid entry (:func:`grid` order).

  Collision iff ``n_occupied >= collide_at``; non-empty iff ``n_inner >= inner_at``;
  computed with the release's float64 formulas (``n / (volume + 1e-6) >
  collision_thresh``; ``n / inner_volume < empty_thresh``), so the integer tests give
  the same verdicts as the ratios for every count.

  Returns: int32 ``(G,)`` ``collide_at`` and ``inner_at``.
  """
  width, _ = grid(config)
  h, L, f, v3 = config.height, config.finger_length, config.finger_width, config.voxel ** 3
  c = corridor(config)
  collide_at, inner_at = [], []
  for w in width:
    w = float(w)
    volume = (h * L * f / v3) * 2 + h * (w + 2 * f) * f / v3 + h * (w + 2 * f) * c / v3
    inner_volume = h * L * w / v3
    ct, et = config.collision_thresh, config.empty_thresh
    collide_at.append(_smallest_count(lambda n: n / (volume + 1e-6) > ct, ct * (volume + 1e-6)))
    inner_at.append(_smallest_count(lambda n: not n / inner_volume < et, et * inner_volume))
  return np.asarray(collide_at, np.int32), np.asarray(inner_at, np.int32)


def search_box(config: ReleasedConfig) -> tuple[np.ndarray, np.ndarray]:
  """Gripper-frame box, relative to ``t`` at ``delta = 0``, that contains every box at
  every width, before the shift: ``(lo, hi)`` float64 ``(3,)``. A shift by ``delta``
  along a unit axis moves the points by at most ``|delta|`` per coordinate."""
  half_y = max(config.widths) / 2 + config.finger_width
  d, L, f = config.grasp_depth, config.finger_length, config.finger_width
  lo = np.array([d - L - f - corridor(config), -half_y, -config.height / 2])
  hi = np.array([d, half_y, config.height / 2])
  return lo, hi


# ------------------------------------------------------------------------ voxel cloud


_BIG_KEY = np.iinfo(np.int32).max


class VoxelCloud(NamedTuple):
  """A voxel down-sampled cloud in a static buffer (:func:`voxel_down_sample`).

  Attributes:
    means: ``(M, 3)`` voxel means (camera frame, m), lexicographic ``(x, y, z)`` key
      order, valid rows first, zeros after.
    mask: ``(M,)`` rows that hold a voxel.
    fits: ``()`` False when more than ``M`` voxels were occupied (extras dropped).
    kx: ``(M,)`` int32 x key of each row (non-decreasing; int32 max in empty rows).
    x0: ``()`` the grid's x origin: voxel ``kx`` spans ``x0 + [kx, kx + 1) * voxel``.
  """

  means: jax.Array
  mask: jax.Array
  fits: jax.Array
  kx: jax.Array
  x0: jax.Array


def voxel_down_sample(points, valid, voxel: float, max_voxels: int):
  """open3d's ``voxel_down_sample`` with static shapes: the mean of the valid points of
  every occupied voxel of side ``voxel``, on the grid anchored at the valid points'
  minimum minus ``voxel / 2``.

  Each point's integer voxel coordinates ``(kx, ky, kz)`` are packed into one uint32
  ``(kx * n_y + ky) * n_z + kz`` (``n``: the cloud's extent in voxels per axis), which
  orders voxels lexicographically; the keys alone are sorted (a one-operand sort, several
  times cheaper than sorting the points along), every point finds its voxel's rank by
  binary search in the sorted keys, and the points are summed per rank.

  Args:
    points: ``(P, 3)`` metres (float32); valid ``(P,)`` bool.
    voxel: static voxel side, m.
    max_voxels: static buffer size (``>= 1``).

  Returns: :class:`VoxelCloud` (``M = max_voxels`` rows): the voxel means in
  lexicographic order of their integer ``(x, y, z)`` keys (valid rows first, zeros
  after), which rows hold a voxel, ``fits`` (False when more than ``max_voxels`` voxels
  are occupied, the extra ones dropped, or when the cloud's bounding box spans ``2^32``
  voxels or more, e.g. an 8 m cube at 5 mm: the packed key would overflow, and the
  cloud is then unusable), each row's x key and the grid's x origin.
  """
  points = jnp.asarray(points, jnp.float32)
  big = jnp.float32(np.finfo(np.float32).max)
  lo = jnp.min(jnp.where(valid[:, None], points, big), axis=0) - jnp.float32(voxel * 0.5)
  k = jnp.floor((points - lo) / jnp.float32(voxel))
  k = jnp.where(valid[:, None], k, 0.0)
  extent = jnp.max(k, axis=0) + 1.0  # voxels per axis (float32: exact below 2^24)
  packable = (jnp.prod(extent) < 4.0e9) & jnp.all(extent < 2.0 ** 24)
  ku = k.astype(jnp.uint32)
  ny, nz = extent[1].astype(jnp.uint32), extent[2].astype(jnp.uint32)
  none = jnp.uint32(np.iinfo(np.uint32).max)  # above every packed key while packable
  key = jnp.where(valid, (ku[:, 0] * ny + ku[:, 1]) * nz + ku[:, 2], none)
  sk = jnp.sort(key)
  ok = sk != none
  start = ok & jnp.concatenate([jnp.ones((1,), bool), sk[1:] != sk[:-1]])
  rank = jnp.cumsum(start.astype(jnp.int32)) - 1  # voxel index of each sorted key
  first = jnp.searchsorted(sk, key, side="left")  # each point's key's first position
  seg = jnp.where(valid, rank[first], max_voxels)  # out of range: dropped
  count = jax.ops.segment_sum(valid.astype(jnp.float32), seg, num_segments=max_voxels)
  sums = [jax.ops.segment_sum(jnp.where(valid, points[:, j], 0.0), seg, num_segments=max_voxels)
          for j in range(3)]
  mask = count > 0
  means = jnp.stack([jnp.where(mask, t / jnp.maximum(count, 1.0), 0.0) for t in sums], -1)
  n_voxels = jnp.sum(start.astype(jnp.int32))
  # each voxel's x key (sorted, non-decreasing; _BIG_KEY in empty rows)
  kx = (sk // (ny * nz)).astype(jnp.int32)
  slot = jnp.where(start, rank, max_voxels)
  voxel_kx = jnp.full((max_voxels,), _BIG_KEY, jnp.int32).at[slot].set(kx, mode="drop")
  return VoxelCloud(means, mask, (n_voxels <= max_voxels) & packable, voxel_kx, lo[0])


def search_cloud(depth, K, config: ReleasedConfig):
  """The voxel cloud of one depth image: :func:`voxel_down_sample` of its valid pixels'
  camera-frame points (``depth (H, W)`` m, 0 / non-finite invalid; ``K (3, 3)``).
  Returns :class:`VoxelCloud` with ``M = max_voxels or H * W`` rows, plus
  ``config.max_slab`` empty rows when ``0 < max_slab < M`` (the candidates' slab reads,
  :func:`candidate_counts`, then never run past the end)."""
  depth = jnp.asarray(depth, jnp.float32)
  pts = geometry.depth_to_points(depth, jnp.asarray(K, jnp.float32)).reshape(-1, 3)
  valid = ((depth > 0) & jnp.isfinite(depth)).reshape(-1)
  m = config.max_voxels or depth.shape[0] * depth.shape[1]
  cloud = voxel_down_sample(pts, valid, config.voxel, m)
  s = config.max_slab
  if 0 < s < m:  # room for every candidate's slab read (done once here, not per candidate)
    cloud = cloud._replace(means=jnp.concatenate([cloud.means, jnp.zeros((s, 3), jnp.float32)]),
                           mask=jnp.concatenate([cloud.mask, jnp.zeros((s,), bool)]),
                           kx=jnp.concatenate([cloud.kx, jnp.full((s,), _BIG_KEY, jnp.int32)]))
  return cloud


# ---------------------------------------------------------------------- the search


def _compact(local, inside, m: int):
  """Rows of ``local (P, 3)`` where ``inside (P,)`` moved to the front of an ``(m, 3)``
  buffer (in order, zeros after). Returns ``(buf, valid (m,), fits)``."""
  n = inside.shape[0]
  rank = fas_lib.prefix_count(inside) - 1
  i = jnp.arange(n, dtype=jnp.int32)
  slot = jnp.where(inside, rank, m + i)  # outside rows: distinct out-of-range slots, dropped
  src = jnp.full((m,), n, jnp.int32).at[slot].set(i, mode="drop", unique_indices=True)
  buf = jnp.stack([jnp.take(local[:, j], src, mode="fill", fill_value=0.0) for j in range(3)], -1)
  count = jnp.sum(inside.astype(jnp.int32))
  return buf, jnp.arange(m) < count, count <= m


def _shift_axis(rotation, config: ReleasedConfig):
  """The shift axis in the camera frame ``(3,)`` and in the gripper frame ``(3,)``."""
  if config.shift == "camera_z":
    return jnp.array([0.0, 0.0, 1.0], jnp.float32), rotation[2, :]
  return rotation[:, 0], jnp.array([1.0, 0.0, 0.0], jnp.float32)


def _slab(cloud: VoxelCloud, point, rotation, config: ReleasedConfig):
  """The run of ``cloud``'s rows whose x key can hold a voxel of the candidate's boxes.

  The boxes' union over the grid lies in camera x within
  ``p_x + R[0] . c +- (sum_j |R[0, j]| e_j + max|delta| |axis_x|)`` (``c``, ``e``: the
  centre and half extent of :func:`search_box`); a voxel mean lies inside its voxel, so
  only keys ``floor((x - x0) / voxel)`` over that interval (grown by 0.1 mm) matter, and
  they are contiguous in the sorted buffer. ``cloud`` carries ``S`` empty rows at its
  end (:func:`search_cloud`), so the read is not clamped (it would still be right).
  Returns ``(means (S, 3), mask (S,), fits)`` with ``S = config.max_slab`` (``fits``
  False when the run is longer).
  """
  lo, hi = search_box(config)
  centre, half = (lo + hi) / 2, (hi - lo) / 2
  axis, _ = _shift_axis(rotation, config)
  reach = max(abs(d) for d in config.deltas)
  cx = point[0] + jnp.sum(rotation[0, :] * jnp.asarray(centre, jnp.float32))
  ex = jnp.sum(jnp.abs(rotation[0, :]) * jnp.asarray(half, jnp.float32)) + reach * jnp.abs(axis[0])
  ex = ex + 1e-4
  v = jnp.float32(config.voxel)
  k_lo = jnp.floor((cx - ex - cloud.x0) / v).astype(jnp.int32)
  k_hi = jnp.floor((cx + ex - cloud.x0) / v).astype(jnp.int32)
  start = jnp.searchsorted(cloud.kx, k_lo, side="left").astype(jnp.int32)
  end = jnp.searchsorted(cloud.kx, k_hi, side="right").astype(jnp.int32)
  s = config.max_slab
  first = jnp.minimum(start, cloud.mask.shape[0] - s)  # what dynamic_slice reads (clamped)
  rows = first + jnp.arange(s, dtype=jnp.int32)
  mine = jax.lax.dynamic_slice(cloud.mask, (first,), (s,)) & (rows >= start) & (rows < end)
  return jax.lax.dynamic_slice(cloud.means, (first, 0), (s, 3)), mine, end - start <= s


def candidate_counts(cloud: VoxelCloud, point, rotation, config: ReleasedConfig):
  """Point counts of ONE candidate's grid (vmap it).

  Args:
    cloud: the image's :class:`VoxelCloud` (:func:`search_cloud`).
    point: ``(3,)`` contact point ``p`` (camera frame, m); rotation ``(3, 3)``.
    config: static :class:`ReleasedConfig`.

  Returns: ``(n_occupied (G,), n_inner (G,), fits ())`` int32 counts in :func:`grid`
  order (voxels in the fingers, palm and corridor; in the grasp space) and whether the
  voxels near the candidate fitted in ``config.max_slab`` and ``config.max_points``
  (each always fits when 0).
  """
  point = jnp.asarray(point, jnp.float32)
  rotation = jnp.asarray(rotation, jnp.float32)
  fits = jnp.bool_(True)
  if 0 < config.max_slab < cloud.means.shape[0]:
    voxels, valid, fits = _slab(cloud, point, rotation, config)
  else:
    voxels, valid = cloud.means, cloud.mask
  dv = [voxels[:, i] - point[i] for i in range(3)]
  local = jnp.stack([dv[0] * rotation[0, j] + dv[1] * rotation[1, j] + dv[2] * rotation[2, j]
                     for j in range(3)], -1)  # R^T (v - p): the gripper frame at delta = 0
  _, u = _shift_axis(rotation, config)  # at t = p + delta * axis the points move by -delta * u
  if config.max_points > 0:
    lo, hi = search_box(config)
    reach = max(abs(d) for d in config.deltas)
    inside = valid
    for j in range(3):
      grow = reach * jnp.abs(u[j]) + 1e-4
      inside = inside & (local[:, j] >= lo[j] - grow) & (local[:, j] <= hi[j] + grow)
    local, valid, fits_points = _compact(local, inside, config.max_points)
    fits = fits & fits_points
  d, L, f, h = config.grasp_depth, config.finger_length, config.finger_width, config.height
  c = corridor(config)
  widths = jnp.asarray(np.asarray(config.widths, np.float32))[:, None]  # (n_w, 1)
  n_occ, n_inner = [], []
  for delta in config.deltas:  # static: one shifted copy per delta, every width at once
    q = local - jnp.float32(delta) * u
    x, y, z = q[:, 0], q[:, 1], q[:, 2]
    in_h = valid & (z > -h / 2) & (z < h / 2)
    in_len = (x > d - L) & (x < d)
    outer = (y[None] > -(widths / 2 + f)) & (y[None] < widths / 2 + f)  # (n_w, P)
    left_in, right_in = y[None] < -widths / 2, y[None] > widths / 2
    fingers = in_len[None] & (left_in | right_in)
    palm = (x <= d - L) & (x > d - L - f)
    back = palm | ((x <= d - L - f) & (x > d - L - f - c))  # palm or corridor
    occupied = in_h[None] & outer & (fingers | back[None])
    inner = in_h[None] & in_len[None] & ~left_in & ~right_in
    n_occ.append(jnp.sum(occupied.astype(jnp.int32), axis=1))
    n_inner.append(jnp.sum(inner.astype(jnp.int32), axis=1))
  # (n_w, n_d) -> product(widths, deltas) order: index w * n_d + d
  n_occ = jnp.stack(n_occ, 1).reshape(-1)
  n_inner = jnp.stack(n_inner, 1).reshape(-1)
  return n_occ, n_inner, fits


def _candidate(cloud: VoxelCloud, point, rotation, mask, score, config: ReleasedConfig):
  """The released search for ONE candidate -> :class:`graspjax.search.fas.FASResult` fields."""
  point = jnp.asarray(point, jnp.float32)
  rotation = jnp.asarray(rotation, jnp.float32)
  n_occ, n_inner, fits = candidate_counts(cloud, point, rotation, config)
  collide_at, inner_at = count_thresholds(config)
  feasible = (n_occ < jnp.asarray(collide_at)) & (n_inner >= jnp.asarray(inner_at))
  order = priority(config)
  width, delta = grid(config)
  feasible = feasible[jnp.asarray(order)]
  covered = cloud.fits & fits
  ok = jnp.asarray(mask) & covered & (point[2] > 0) & jnp.any(feasible)
  k = jnp.argmax(feasible)
  w = jnp.where(ok, jnp.asarray(width[order], jnp.float32)[k], 0.0)
  dl = jnp.where(ok, jnp.asarray(delta[order], jnp.float32)[k], 0.0)
  axis, _ = _shift_axis(rotation, config)
  s = jnp.asarray(score, jnp.float32)
  if config.score == "released":
    s = s + w / 10 - dl
  return fas_lib.FASResult(
    valid=ok, width=w, delta=dl, translation=point + dl * axis, rotation=rotation,
    score=jnp.where(ok, s, 0.0), covered=covered,
    depth=jnp.asarray(config.grasp_depth, jnp.float32))


def released_search(depth, K, point, rotation, config: ReleasedConfig, mask=None,
                    score=None) -> fas_lib.FASResult:
  """The released search for ``N`` candidates of one image (jit with ``config`` static).

  Args:
    depth: ``(H, W)`` metres (0 / non-finite invalid): the search cloud's source.
    K: ``(3, 3)`` its intrinsics.
    point: ``(N, 3)`` contact points (camera frame, m); rotation ``(N, 3, 3)``.
    config: static :class:`ReleasedConfig`.
    mask: ``(N,)`` bool (default all True); score: ``(N,)`` (default ones).

  Returns: :class:`graspjax.search.fas.FASResult` with leading shape ``(N,)``: ``delta`` is the
  chosen shift (along ``config.shift``), ``translation = p + delta * axis``, ``covered``
  False when the image's voxels or the candidate's nearby voxels did not fit their
  buffers, ``depth = config.grasp_depth``.
  """
  n = point.shape[0]
  mask = jnp.ones((n,), bool) if mask is None else mask
  score = jnp.ones((n,), jnp.float32) if score is None else score
  cloud = search_cloud(depth, K, config)
  one = lambda a: _candidate(cloud, a[0], a[1], a[2], a[3], config)  # noqa: E731
  return jax.lax.map(one, (jnp.asarray(point, jnp.float32), jnp.asarray(rotation, jnp.float32),
                           mask, score), batch_size=min(config.chunk, max(n, 1)))


released_search_jit = jax.jit(released_search, static_argnames=("config",))


def counts(depth, K, point, rotation, config: ReleasedConfig):
  """Per-entry counts behind :func:`released_search` for ``N`` candidates (for tests and
  analysis): ``(n_occupied (N, G), n_inner (N, G), fits (N,), cloud_fits ())``, grid in
  :func:`grid` order."""
  cloud = search_cloud(depth, K, config)
  n_occ, n_inner, fits = jax.vmap(lambda p, r: candidate_counts(cloud, p, r, config))(
    jnp.asarray(point, jnp.float32), jnp.asarray(rotation, jnp.float32))
  return n_occ, n_inner, fits, cloud.fits


counts_jit = jax.jit(counts, static_argnames=("config",))
