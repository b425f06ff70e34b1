"""The contact model: SDF lookup, the jaw-closing contact search, normals, force closure.

This is the single implementation of GraspNet's force-closure test (dex-net's
``ParallelJawPtGrasp3D.close_fingers`` + ``PointGraspMetrics3D.force_closure`` as the
official evaluator calls them). Both the evaluator and the synthetic label generator
call it, so a label's friction coefficient and the metric's verdict on the same grasp
come from one piece of code.

Everything below :func:`load_sdf` / :func:`write_sdf` is pure and jit/vmap-safe. The
arithmetic follows the dtype of ``SDF.grid``: with a float64 grid (under
``jax.enable_x64(True)``) the results match dex-net's float64 numpy code to rounding;
with float32 they agree except where a quantity sits on a threshold. Like dex-net,
sample points are rounded to float32 before the model->grid transform (see
:func:`_f32`). The evaluator uses float64.

Bit-level agreement. On flat faces, and on jaw lines through a cylinder's axis, the SDF
along the line is linear, the quadratic fit's curvature is rounding noise and dex-net's
``|a| < 1e-10`` test decides on it. The verdict then hangs on the last bits of the sample
points, i.e. of the grasp's model-frame centre and axis, which change with the camera
pose (a rigid grasp's float32 camera-frame row differs from frame to frame). To give
dex-net's verdict in every frame the whole chain repeats dex-net's and graspnetAPI's
operations bit for bit: :func:`graspnetapi_rotation` (annotation quaternion -> pose),
:func:`grasps_in_model_frame` (camera row -> model-frame centre and axis, the numpy calls
graspnetAPI makes), the float32 rounding of the model-frame samples, :func:`to_grid` /
:func:`to_model` in dex-net's order of operations, and float32 normals (dex-net's
``NormalCloud``). Tested against graspnetAPI in tests/test_evaluation_poses.py.

Frames and units. Contact search runs in the SDF's *model* frame (metres). The SDF
grid maps to the model frame by ``p_model = origin + resolution * p_grid`` (dex-net's
``SimilarityTransform(translation=origin, scale=resolution)``); grid index ``(i, j, k)``
is voxel ``grid[i, j, k]``. Values are signed distances in metres, negative inside.

The dex-net algorithm, step by step (``graspnetAPI/utils/dexnet/grasping/grasp.py``):

1. ``n = max(int(2 * (w / resolution) / 2), 3)`` samples per jaw.
2. Jaw 1 starts at ``c - w/2 * closing`` and moves along ``+closing``, jaw 2 starts at
   ``c + w/2 * closing`` and moves along ``-closing``; sample ``j`` is at distance
   ``t_j = linspace(0, w/2, n)[j]`` from the start.
3. A sample is on the surface when ``|sdf| < resolution * sqrt(2) / 2`` (trilinear
   interpolation). At the first on-surface sample ``i`` the zero crossing is refined by
   a quadratic through samples ``(i-1, i, i+1)`` (``(0, 1, 2)`` when ``i = 0``,
   ``(n-3, n-2, n-1)`` when ``i = n-1``); the sample is rejected (and the search goes on)
   when the fit fails or, except at the last sample, when ``|sdf[i+1]| < |sdf[i]|``.
4. The refined point must itself be on the surface; its normal is a plane fit (smallest
   singular vector) to the 27 points ``{centre} + 1.5 voxel * unit(d)``,
   ``d in {-1, 0, 1}^3 \\ 0``, that are on the surface.
5. Force closure (Nguyen, two contacts): for each contact, the angle between its normal
   (sign ignored) and the line to the other contact must be ``<= arctan(mu)``; identical
   contact points fail.
6. The mu ladder ``1.2, 1.0, ..., 0.2`` is tried in order with first-failure stop; the
   score is the smallest mu that passed, ``-1`` when 1.2 fails or contacts are missing.

Known differences from dex-net (rare; documented in the tests):

* Out-of-grid samples: dex-net takes the distance to the nearest of 1000 *randomly
  chosen* surface voxels plus that voxel's value (non-deterministic); here the value is
  ``sdf(clamped point) + distance to the clamped point``. It only matters when a surface
  lies within about one voxel of the grid border.
* Degenerate normal fits (fewer than 3 on-surface samples around a contact) pick an
  arbitrary normal in both implementations, not necessarily the same one.
* ``width == 0``: dex-net divides by zero; here no contact is found (score -1).
* Ties with a friction cone (a contact angle equal to ``arctan(mu)`` up to the last bits,
  as on a box's edge at mu = 1): the verdict depends on the math library's ``acos``, and so
  does graspnetAPI's own (its pinned numpy calls SVML on AVX-512 CPUs and the C library
  elsewhere). The evaluator decides ties with the C library's (:func:`settle_cone_ties`);
  the label generator keeps XLA's, so at such a tie a label's mu and the metric's verdict can
  differ by one rung.
"""

from __future__ import annotations

import math
import os
from typing import NamedTuple, Sequence

import jax
import jax.numpy as jnp
import numpy as np

from graspjax.io import atomic_open

MU_LADDER = (1.2, 1.0, 0.8, 0.6, 0.4, 0.2)
"""Friction coefficients the official evaluator tries, in order."""

SAMPLES_PER_GRID = 2  # dex-net's Grasp.samples_per_grid
NORMAL_RADIUS = 1.5  # dex-net's surface_normal(delta=1.5), in voxels
QUADRATIC_EPS = 1.0  # find_zero_crossing_quadratic(eps=1.0), in voxels
QUADRATIC_MAX_ROOT = 10.0  # roots accepted in [0, 10] voxels
QUADRATIC_MIN_CURVATURE = 1e-10  # |a| < 1e-10 -> no crossing


class SDF(NamedTuple):
  """A signed distance field on a regular grid (a pytree).

  Attributes:
    grid: float ``(nx, ny, nz)`` signed distances in metres, negative inside. Its dtype
      sets the precision of every computation on it (float64 matches dex-net).
    origin: ``(3,)`` model-frame position (m) of voxel ``(0, 0, 0)``.
    resolution: scalar voxel size (m).
  """

  grid: jnp.ndarray
  origin: jnp.ndarray
  resolution: jnp.ndarray
  dims: jnp.ndarray | None = None
  """Optional int ``(3,)`` true grid size when ``grid`` is zero-padded beyond it (see
  :func:`pad_sdf`); ``None`` means ``grid.shape``."""


class Contacts(NamedTuple):
  """Jaw contacts of ``N`` grasps, in the SDF's model frame.

  Attributes:
    points: ``(N, 2, 3)`` contact points (m); jaw 0 starts at ``c - w/2 closing``.
      Meaningless where not ``found``.
    normals: ``(N, 2, 3)`` unit surface normals (sign arbitrary: the antipodal test
      ignores it).
    found: bool ``(N, 2)``.
  """

  points: jnp.ndarray
  normals: jnp.ndarray
  found: jnp.ndarray


# --------------------------------------------------------------------------------- I/O


def load_sdf(path: str | os.PathLike, dtype=np.float64) -> SDF:
  """Read an SDFGen text file (``textured.sdf``) as dex-net's ``SdfFile`` does.

  Format: line 1 ``nx ny nz``; line 2 ``ox oy oz`` (m); line 3 resolution (m); then
  ``nx*ny*nz`` values, one per line, x fastest and z slowest.

  Returns an :class:`SDF` of numpy arrays (``grid`` in ``dtype``); wrap in
  ``jnp.asarray`` as needed (``jax.tree.map(jnp.asarray, sdf)``).
  """
  path = str(path)
  try:
    with open(path) as f:
      header = [f.readline() for _ in range(3)]
      body = f.read()
  except OSError as e:
    raise FileNotFoundError(f"{path}: cannot read SDF file ({e})") from e
  try:
    dims = [int(v) for v in header[0].split()]
    origin = [float(v) for v in header[1].split()]
    resolution = float(header[2])
  except ValueError as e:
    raise ValueError(
      f"{path}: SDF header must be 'nx ny nz' / 'ox oy oz' / 'resolution', got {header!r}"
    ) from e
  if len(dims) != 3 or len(origin) != 3 or min(dims) < 1 or not resolution > 0:
    raise ValueError(
      f"{path}: SDF header must hold 3 positive dims, a 3-vector origin and a positive "
      f"resolution; got dims={dims} origin={origin} resolution={resolution}"
    )
  values = np.array(body.split(), dtype=np.float64)
  n = dims[0] * dims[1] * dims[2]
  if values.size != n:
    raise ValueError(f"{path}: SDF values: expected nx*ny*nz = {n} values, found {values.size}")
  grid = values.reshape(dims[2], dims[1], dims[0]).transpose(2, 1, 0).astype(dtype)
  return SDF(np.ascontiguousarray(grid), np.asarray(origin, dtype), np.asarray(resolution, dtype))


def write_sdf(path: str | os.PathLike, sdf: SDF) -> None:
  """Write ``sdf`` in SDFGen's text format (atomically: temp file + ``os.replace``)."""
  grid = np.asarray(sdf.grid, dtype=np.float64)
  if grid.ndim != 3:
    raise ValueError(f"{path}: SDF grid must be 3-D (nx, ny, nz), got shape {grid.shape}")
  origin = np.asarray(sdf.origin, np.float64).reshape(3)
  resolution = float(np.asarray(sdf.resolution))
  nx, ny, nz = grid.shape
  with atomic_open(os.path.abspath(os.fspath(path)), "w") as f:
    f.write(f"{nx} {ny} {nz}\n")
    f.write(" ".join(repr(float(v)) for v in origin) + "\n")
    f.write(f"{resolution!r}\n")
    np.savetxt(f, grid.transpose(2, 1, 0).reshape(-1), fmt="%.9g")


def pad_sdf(sdf: SDF, multiple: int = 32) -> SDF:
  """Zero-pad the grid to a cube whose side is a multiple of ``multiple`` (numpy).

  Lookups use ``dims`` (the true size), so results are unchanged; SDFs of similar size
  then share one compiled kernel instead of compiling once per grid shape.
  """
  grid = np.asarray(sdf.grid)
  dims = np.asarray(grid.shape if sdf.dims is None else sdf.dims, np.int32)
  side = int(-(-max(grid.shape) // multiple) * multiple)
  padded = np.zeros((side, side, side), grid.dtype)
  padded[: grid.shape[0], : grid.shape[1], : grid.shape[2]] = grid
  return SDF(padded, np.asarray(sdf.origin), np.asarray(sdf.resolution), dims)


def _dims(sdf: SDF) -> jnp.ndarray:
  if sdf.dims is None:
    return jnp.asarray(sdf.grid.shape, jnp.int32)
  return jnp.asarray(sdf.dims, jnp.int32)


# ------------------------------------------------------------------------- SDF lookup


def surface_threshold(sdf: SDF) -> jnp.ndarray:
  """dex-net's on-surface threshold ``resolution * sqrt(2) / 2`` (m)."""
  return jnp.asarray(sdf.resolution, sdf.grid.dtype) * np.sqrt(2.0) / 2.0


def to_grid(sdf: SDF, points: jnp.ndarray) -> jnp.ndarray:
  """Model-frame points ``(..., 3)`` (m) to continuous grid coordinates ``(..., 3)``.

  In dex-net's arithmetic: its ``SimilarityTransform.inverse`` has scale ``s = 1 / res``
  and translation ``-(s * origin)``, and applies them as ``p * s + t``. This differs from
  ``(p - origin) / res`` in the last bit, which decides the zero-crossing fit on flat
  faces (see :func:`_f32`).
  """
  dtype = sdf.grid.dtype
  scale = 1 / jnp.asarray(sdf.resolution, dtype)
  return jnp.asarray(points, dtype) * scale + -(scale * jnp.asarray(sdf.origin, dtype))


def to_model(sdf: SDF, coords: jnp.ndarray) -> jnp.ndarray:
  """Grid coordinates ``(..., 3)`` to model-frame points ``(..., 3)`` (m): ``res * c + origin``
  (dex-net's ``T_grid_world``, in its order of operations)."""
  dtype = sdf.grid.dtype
  return jnp.asarray(sdf.resolution, dtype) * coords + jnp.asarray(sdf.origin, dtype)


def sdf_lookup(sdf: SDF, coords: jnp.ndarray) -> jnp.ndarray:
  """Trilinear SDF value (m) at grid coordinates ``coords (..., 3)``, as dex-net.

  Inside ``[0, dims)`` on every axis: clamp to ``[0, dims - 1]``, interpolate the 8
  corners ``floor(c) + {0, 1}`` with weights ``prod(1 - |corner - c|)``; a corner past
  the grid counts 0 (its weight is 0 there anyway). Outside: the value at the clamped
  point plus the distance (m) to it (dex-net: distance to a random surface voxel; see
  the module docstring).
  """
  grid = sdf.grid
  dtype = grid.dtype
  coords = jnp.asarray(coords, dtype)
  shape = _dims(sdf)
  dims = shape.astype(dtype)
  oob = jnp.any(coords < 0, axis=-1) | jnp.any(coords >= dims, axis=-1)
  c = jnp.clip(coords, 0, dims - 1)
  lo = jnp.floor(c)
  value = jnp.zeros(coords.shape[:-1], dtype)
  for corner in np.ndindex(2, 2, 2):
    p = lo + jnp.asarray(corner, dtype)
    w = jnp.prod(1 - jnp.abs(p - c), axis=-1)
    idx = p.astype(jnp.int32)
    inside = jnp.all(idx < shape, axis=-1)
    idx = jnp.minimum(idx, shape - 1)
    v = grid[idx[..., 0], idx[..., 1], idx[..., 2]]
    value = value + w * jnp.where(inside, v, 0)
  outside = jnp.linalg.norm(coords - c, axis=-1) * jnp.asarray(sdf.resolution, dtype)
  return jnp.where(oob, value + outside, value)


# ------------------------------------------------------------------------ contacts


def _zero_crossing(x1, y1, x2, y2, x3, y3):
  """dex-net's ``find_zero_crossing_quadratic`` (eps = 1), vectorised.

  Args: grid points ``x* (..., 3)`` along one line and their SDF values ``y* (...)``.

  Fits ``y = a t^2 + b t + c`` with ``t`` the distance from ``x1`` along the line
  (voxels), takes the smallest real root in ``[0, 10]`` (numpy's ``roots`` lists the
  larger first and dex-net keeps the last match), else the vertex ``-b / 2a``; fails
  when ``|a| < 1e-10`` or the chosen ``t`` lies outside ``[-1, 1]``.

  Returns: ``(point (..., 3), ok (...) bool)``.
  """
  d2 = x2 - x1
  norm = jnp.linalg.norm(d2, axis=-1, keepdims=True)
  v = d2 / jnp.where(norm > 0, norm, 1)
  # dex-net measures t along the first axis where v is nonzero
  k = jnp.argmax(v != 0, axis=-1)[..., None]
  vk = jnp.take_along_axis(v, k, axis=-1)[..., 0]
  safe_vk = jnp.where(vk != 0, vk, 1)
  t2 = jnp.take_along_axis(d2, k, axis=-1)[..., 0] / safe_vk
  t3 = jnp.take_along_axis(x3 - x1, k, axis=-1)[..., 0] / safe_vk
  safe_t2 = jnp.where(t2 != 0, t2, 1)
  safe_t3 = jnp.where(t3 != 0, t3, 1)
  s2 = (y2 - y1) / safe_t2
  s3 = (y3 - y1) / safe_t3
  denom = t3 - t2
  a = (s3 - s2) / jnp.where(denom != 0, denom, 1)
  b = s2 - a * t2
  c = y1
  ok = (t2 != 0) & (t3 != 0) & (denom != 0) & (jnp.abs(a) >= QUADRATIC_MIN_CURVATURE)
  safe_a = jnp.where(a != 0, a, 1)
  disc = b * b - 4 * a * c
  sq = jnp.sqrt(jnp.maximum(disc, 0))
  r1 = (-b - sq) / (2 * safe_a)
  r2 = (-b + sq) / (2 * safe_a)
  lo = jnp.minimum(r1, r2)
  hi = jnp.maximum(r1, r2)
  real = disc >= 0
  lo_ok = real & (lo >= 0) & (lo <= QUADRATIC_MAX_ROOT)
  hi_ok = real & (hi >= 0) & (hi <= QUADRATIC_MAX_ROOT)
  vertex = -b / (2 * safe_a)
  t = jnp.where(lo_ok, lo, jnp.where(hi_ok, hi, vertex))
  ok = ok & (t >= -QUADRATIC_EPS) & (t <= QUADRATIC_EPS)
  return x1 + t[..., None] * v, ok


def _normal_offsets(dtype) -> jnp.ndarray:
  """The 27 sample offsets of dex-net's ``surface_normal`` (voxels), ``(27, 3)``."""
  d = np.array(list(np.ndindex(3, 3, 3)), np.float64) - 1.0
  n = np.linalg.norm(d, axis=-1, keepdims=True)
  d = np.where(n > 0, NORMAL_RADIUS * d / np.where(n > 0, n, 1), 0.0)
  return jnp.asarray(d, dtype)


def surface_normal(sdf: SDF, coords: jnp.ndarray) -> jnp.ndarray:
  """Plane-fit normal at grid coordinates ``coords (..., 3)`` (unit, sign arbitrary).

  The smallest principal axis of the on-surface points among the 27 samples at the
  centre and 1.5 voxels around it (dex-net's ``Sdf3D.surface_normal``). Grid and model
  frames share axes, so it is also the model-frame normal.
  """
  dtype = sdf.grid.dtype
  pts = coords[..., None, :] + _normal_offsets(dtype)
  vals = sdf_lookup(sdf, pts)
  m = (jnp.abs(vals) < surface_threshold(sdf)).astype(dtype)
  count = jnp.maximum(jnp.sum(m, axis=-1), 1)
  mean = jnp.sum(pts * m[..., None], axis=-2) / count[..., None]
  centred = (pts - mean[..., None, :]) * m[..., None]
  cov = jnp.einsum("...ki,...kj->...ij", centred, centred)
  _, vecs = jnp.linalg.eigh(cov)
  return vecs[..., :, 0]


def num_line_samples(widths, resolution) -> np.ndarray:
  """Samples per jaw, ``max(int(2 * (w / resolution) / 2), 3)``, in float64 (numpy).

  Computed on the host in float64 exactly as dex-net does (``(1 / resolution) * w``),
  so widths on the 1 cm grid give the same integer. Returns int32 ``(N,)``.
  """
  w = np.asarray(widths, np.float64)
  grid_width = (1.0 / float(np.asarray(resolution))) * w
  n = np.floor(SAMPLES_PER_GRID * grid_width / 2).astype(np.int64)
  return np.maximum(n, 3).astype(np.int32)


def find_contacts(
  sdf: SDF,
  centers: jnp.ndarray,
  closing: jnp.ndarray,
  widths: jnp.ndarray,
  num_samples: jnp.ndarray | None = None,
  max_samples: int | None = None,
) -> Contacts:
  """Close both jaws of ``N`` parallel-jaw grasps on an SDF (dex-net's ``close_fingers``).

  Args:
    sdf: the object's :class:`SDF`.
    centers: ``(N, 3)`` grasp centres ``t + depth * approach`` in the model frame (m).
    closing: ``(N, 3)`` closing axes (normalised here).
    widths: ``(N,)`` opening widths (m).
    num_samples: optional int ``(N,)`` samples per jaw; default
      :func:`num_line_samples` (host float64) when the inputs are concrete, else the
      same formula in the grid dtype.
    max_samples: static padded line length (>= every ``num_samples``); required under
      ``jit``; default ``max(num_samples)``.

  Returns: :class:`Contacts` in the model frame.
  """
  dtype = sdf.grid.dtype
  if num_samples is None:
    try:
      num_samples = num_line_samples(np.asarray(widths), np.asarray(sdf.resolution))
    except jax.errors.TracerArrayConversionError:
      grid_width = (1 / jnp.asarray(sdf.resolution, dtype)) * jnp.asarray(widths, dtype)
      num_samples = jnp.maximum(jnp.floor(grid_width).astype(jnp.int32), 3)
  if max_samples is None:
    try:
      max_samples = int(np.max(np.asarray(num_samples), initial=3))
    except jax.errors.TracerArrayConversionError as e:
      raise ValueError("find_contacts: pass a static max_samples when called under jit") from e
  return _find_contacts(
    sdf, jnp.asarray(centers, dtype), jnp.asarray(closing, dtype), jnp.asarray(widths, dtype),
    jnp.asarray(num_samples, jnp.int32), int(max_samples),
  )


@jax.jit(static_argnames=("max_samples",))
def _find_contacts(sdf, centers, closing, widths, num_samples, max_samples):
  dtype = sdf.grid.dtype
  thresh = surface_threshold(sdf)
  axis = closing / jnp.linalg.norm(closing, axis=-1, keepdims=True)  # (N, 3)
  half = widths / 2
  # jaw 0 from c - w/2 axis along +axis; jaw 1 from c + w/2 axis along -axis
  direction = jnp.stack([axis, -axis], axis=1)  # (N, 2, 3)
  start = centers[:, None, :] - half[:, None, None] * direction
  n = num_samples[:, None]  # (N, 1)
  j = jnp.arange(max_samples)[None, :]  # (1, L)
  step = half[:, None] / (n - 1).astype(dtype)
  t = jnp.where(j == n - 1, half[:, None], j.astype(dtype) * step)  # numpy linspace
  valid = j < n  # (N, L)
  pts = start[:, :, None, :] + t[:, None, :, None] * direction[:, :, None, :]  # (N,2,L,3)
  coords = to_grid(sdf, _f32(pts))
  vals = sdf_lookup(sdf, coords)  # (N, 2, L)
  on = (jnp.abs(vals) < thresh) & valid[:, None, :]

  def take(a, idx):  # a (N,2,L,...) gather along L with idx (N,1,L) clipped
    idx = jnp.clip(idx, 0, max_samples - 1)
    if a.ndim == 4:
      return jnp.take_along_axis(a, idx[..., None], axis=2)
    return jnp.take_along_axis(a, idx, axis=2)

  jj = jnp.broadcast_to(j[:, None, :], on.shape)
  last = jnp.broadcast_to((n - 1)[:, None, :], on.shape)
  first_i = jnp.where(jj == 0, 0, jnp.where(jj == last, jj - 2, jj - 1))
  i1, i2, i3 = first_i, first_i + 1, first_i + 2
  zc, ok = _zero_crossing(
    take(coords, i1), take(vals, i1), take(coords, i2), take(vals, i2), take(coords, i3),
    take(vals, i3),
  )
  after = take(vals, jj + 1)
  ok = ok & ((jj == last) | (jnp.abs(after) >= jnp.abs(vals)))
  candidate = on & ok
  hit = jnp.argmax(candidate, axis=-1)  # first candidate sample (N, 2)
  any_hit = jnp.any(candidate, axis=-1)
  zc = jnp.take_along_axis(zc, hit[..., None, None], axis=2)[:, :, 0, :]  # (N, 2, 3)
  # dex-net: grid -> model (float32 input) -> Contact3D -> grid again (float32 input)
  point = to_model(sdf, _f32(zc))
  zc = to_grid(sdf, _f32(point))
  on_surface = jnp.abs(sdf_lookup(sdf, zc)) < thresh
  found = any_hit & on_surface & (widths[:, None] > 0)
  # dex-net's Contact3D moves the normal grid -> model as a float32 NormalCloud
  normals = _f32(surface_normal(sdf, zc))
  return Contacts(point, normals, found)


def _f32(x):
  """Round to float32 and back, as dex-net's frame transforms do (``astype(np.float32)``).

  This matters: on exactly planar SDF regions the quadratic fit's curvature ``a`` is
  pure rounding noise, and dex-net's noise (from these float32 coordinates, about
  1e-8) passes its ``|a| < 1e-10`` test where exact float64 arithmetic would not.
  """
  return x.astype(jnp.float32).astype(x.dtype)


# ------------------------------------------------------------- grasps to model frame


def grasps_in_model_frame(grasps: np.ndarray, pose: np.ndarray):
  """Camera-frame grasp rows -> dex-net grasps in the model frame, as graspnetAPI does (numpy).

  graspnetAPI's ``collision_detection`` builds each ``ParallelJawPtGrasp3D`` from the
  row as its grasp NMS returns it (float64 copies of the float32 values): centre
  ``c = R [d, 0, 0] + t``, ``inv(pose) [c; 1]`` (float32 inverse, one ``(4, 4) @ (4, 1)``
  product per grasp), closing axis = column 1 of ``pose[:3, :3].T @ R`` (float32 pose
  times float64 rotation). The operations here are the same numpy calls with the same
  operand types and shapes, so the results are bit-identical (tested against
  graspnetAPI): the contact search rounds sample points to float32 and decides flat faces
  on rounding noise, so one ulp of the centre or axis can move a contact.

  Args:
    grasps: ``(N, 17)`` rows ``[score, width, height, depth, R (9, row-major), t, id]``
      (camera frame, m; rounded to float32 as graspnetAPI's ``GraspGroup`` holds them).
    pose: ``(4, 4)`` model -> camera pose (cast to float32, as graspnetAPI parses it).

  Returns: ``(centers (N, 3), closing (N, 3), widths (N,))`` float64, model frame, for
  :func:`find_contacts` (``closing`` unnormalised, as dex-net's configuration holds it).
  """
  rows = np.asarray(grasps, np.float32).reshape(-1, 17).astype(np.float64)
  pose = np.asarray(pose, np.float32).reshape(4, 4)
  n = len(rows)
  rot = rows[:, 4:13].reshape(n, 3, 3)
  centre = rot[:, :, 0] * rows[:, 3:4] + rows[:, 13:16]
  homog = np.concatenate([centre, np.ones((n, 1))], axis=1)[:, :, None]
  inv = np.broadcast_to(np.linalg.inv(pose), (n, 4, 4))
  centers = np.matmul(inv, homog)[:, :3, 0]
  rot_model = np.matmul(np.broadcast_to(pose[:3, :3].T, (n, 3, 3)), rot)
  return centers, rot_model[:, :, 1], rows[:, 1]


def graspnetapi_rotation(quaternion) -> np.ndarray:
  """The rotation graspnetAPI's evaluator reads from an annotation's ``w x y z`` quaternion.

  Its ``xmlReader`` turns the quaternion into static-xyz Euler angles in degrees
  (transforms3d ``quat2euler``), ``parse_posevector`` turns them back into radians and a
  matrix (``euler2mat``) stored as float32. The round trip is the identity up to
  rounding, but not bit for bit, and the contact search sees single bits (see
  :func:`grasps_in_model_frame`). This replays the same scalar float64 arithmetic.

  Args: ``quaternion``: 4 floats ``w, x, y, z`` (any norm > 0). Returns float32 ``(3, 3)``.
  """
  w, x, y, z = (float(v) for v in quaternion)
  # quat2mat
  nq = w * w + x * x + y * y + z * z
  if nq < np.finfo(np.float64).eps:
    m = np.eye(3)
  else:
    s = 2.0 / nq
    sx, sy, sz = x * s, y * s, z * s
    wx, wy, wz = w * sx, w * sy, w * sz
    xx, xy, xz = x * sx, x * sy, x * sz
    yy, yz, zz = y * sy, y * sz, z * sz
    m = np.array([[1.0 - (yy + zz), xy - wz, xz + wy], [xy + wz, 1.0 - (xx + zz), yz - wx],
                  [xz - wy, yz + wx, 1.0 - (xx + yy)]])
  # mat2euler, static xyz
  cy = math.sqrt(m[0, 0] * m[0, 0] + m[1, 0] * m[1, 0])
  if cy > np.finfo(np.float64).eps * 4.0:
    ax, ay, az = (math.atan2(m[2, 1], m[2, 2]), math.atan2(-m[2, 0], cy),
                  math.atan2(m[1, 0], m[0, 0]))
  else:
    ax, ay, az = math.atan2(-m[1, 2], m[1, 1]), math.atan2(-m[2, 0], cy), 0.0
  # degrees (xmlReader) and back (parse_posevector)
  ax, ay, az = (a * (180.0 / np.pi) / 180.0 * np.pi for a in (ax, ay, az))
  # euler2mat, static xyz
  si, sj, sk = math.sin(ax), math.sin(ay), math.sin(az)
  ci, cj, ck = math.cos(ax), math.cos(ay), math.cos(az)
  cc, cs, sc, ss = ci * ck, ci * sk, si * ck, si * sk
  r = np.array([[cj * ck, sj * sc - cs, sj * cc + ss], [cj * sk, sj * ss + cc, sj * cs - sc],
                [-sj, cj * si, cj * ci]])
  return r.astype(np.float32)


# -------------------------------------------------------------------- force closure


def antipodal_pass(contacts: Contacts, mu) -> jnp.ndarray:
  """Two-contact force closure (Nguyen) for friction coefficients ``mu (M,)``.

  For each contact the angle between its normal (sign ignored) and the line to the
  other contact must be ``<= arctan(mu)``; missing contacts or identical points fail
  (dex-net's ``PointGraspMetrics3D.force_closure`` with ``use_abs_value=True``).

  Returns: bool ``(N, M)``.
  """
  p, nrm = jnp.asarray(contacts.points), jnp.asarray(contacts.normals)
  dtype = p.dtype
  mu = jnp.atleast_1d(jnp.asarray(mu, dtype))
  diff = p[:, 1] - p[:, 0]  # from contact 0 to contact 1
  dist = jnp.linalg.norm(diff, axis=-1)
  alphas = []
  for k, d in ((0, diff), (1, -diff)):
    proj = jnp.abs(jnp.sum(nrm[:, k] * d, axis=-1)) / jnp.linalg.norm(nrm[:, k], axis=-1)
    alphas.append(jnp.arccos(proj / dist))  # NaN when rounding pushes it past 1: passes
  alpha = jnp.stack(alphas, axis=-1)  # (N, 2)
  fail = jnp.any(alpha[:, None, :] > jnp.arctan(mu)[None, :, None], axis=-1)
  same = jnp.all(p[:, 0] == p[:, 1], axis=-1)
  ok = jnp.all(contacts.found, axis=-1) & ~same
  return ok[:, None] & ~fail


def antipodal_mu(contacts: Contacts, mu_ladder: Sequence[float] = MU_LADDER) -> jnp.ndarray:
  """The official score: smallest passing mu of the ladder with first-failure stop.

  ``mu_ladder`` is tried in order (default ``1.2, 1.0, ..., 0.2``); the result is the
  last mu before the first failure, or ``-1`` when the first fails or no contacts were
  found (graspnetAPI's ``get_grasp_score``). Contacts are computed once for all mu.

  Returns: ``(N,)`` in the contacts' dtype.
  """
  contacts = Contacts(*(jnp.asarray(a) for a in contacts))
  return _antipodal_mu(contacts, tuple(float(m) for m in mu_ladder))


@jax.jit(static_argnames=("mu_ladder",))
def _antipodal_mu(contacts: Contacts, mu_ladder) -> jnp.ndarray:
  ladder = jnp.asarray(mu_ladder, contacts.points.dtype)
  passed = antipodal_pass(contacts, ladder)
  count = jnp.sum(jnp.cumprod(passed.astype(jnp.int32), axis=-1), axis=-1)
  return jnp.where(count == 0, -1.0, ladder[jnp.maximum(count - 1, 0)]).astype(ladder.dtype)


CONE_TIE = 1e-13
"""Radians: a contact angle this close to a cone half-angle ``arctan(mu)`` of the ladder is a
tie, decided again by :func:`settle_cone_ties`."""


def settle_cone_ties(contacts: Contacts, mu, mu_ladder: Sequence[float] = MU_LADDER) -> np.ndarray:
  """The official score of the grasps whose contact angle ties with a friction cone, decided
  as dex-net decides it with the C library's ``acos`` and ``atan``; the others keep ``mu``.

  Host numpy, float64. At a tie (a contact angle within :data:`CONE_TIE` of
  ``arctan(mu)``: a contact on a box's edge has a 45-degree normal, exactly the cone of
  mu = 1) the verdict hangs on the last bit of ``acos``, and math libraries differ there by
  an ulp: XLA's (what :func:`antipodal_mu` computes with), numpy 2's, and SVML's, which the
  numpy that graspnetAPI pins (1.23) calls on CPUs with AVX-512. graspnetAPI's verdict on
  such a grasp therefore depends on the CPU it runs on. This function takes the C library's
  ``acos``, what that numpy calls on every other CPU, in dex-net's order of operations
  (``PointGraspMetrics3D.force_closure``: ``|n . d| / |n|``, then ``/ |d|``, then ``acos``;
  a ratio past 1 gives NaN, which passes), and the ladder's first-failure rule.

  Args:
    contacts: :func:`find_contacts`'s result for ``N`` grasps.
    mu: ``(N,)`` their scores from :func:`antipodal_mu`.

  Returns: ``(N,)`` float64 scores.
  """
  p = np.asarray(contacts.points, np.float64)
  nrm = np.asarray(contacts.normals, np.float64)
  found = np.all(np.asarray(contacts.found), axis=-1)
  out = np.array(mu, np.float64, copy=True).reshape(-1)
  if not len(out):
    return out
  diff = p[:, 1] - p[:, 0]
  with np.errstate(all="ignore"):
    dist = np.linalg.norm(diff, axis=-1)
    alpha = np.stack([np.arccos(np.abs(np.sum(nrm[:, k] * d, axis=-1))
                                / np.linalg.norm(nrm[:, k], axis=-1) / dist)
                      for k, d in ((0, diff), (1, -diff))], axis=-1)
  cones = np.array([math.atan(m) for m in mu_ladder])
  tie = np.any(np.abs(alpha[:, :, None] - cones) < CONE_TIE, axis=(1, 2)) & found
  for i in np.flatnonzero(tie):
    out[i] = dexnet_mu(p[i], nrm[i], mu_ladder)
  return out


def dexnet_mu(points, normals, mu_ladder: Sequence[float] = MU_LADDER) -> float:
  """One grasp's official score from its two contacts, as graspnetAPI's ``get_grasp_score``
  and dex-net's force-closure test compute it (numpy per contact, the C library's ``acos``
  and ``atan``): the last mu of the ladder before its first failure, ``-1`` when the first
  fails or the contacts coincide."""
  p1, p2 = (np.asarray(x, np.float64) for x in points)
  n1, n2 = (np.asarray(x, np.float64) for x in normals)
  if np.array_equal(p1, p2):
    return -1.0
  score = -1.0
  for m in mu_ladder:
    for normal, contact, other in ((-n1, p1, p2), (-n2, p2, p1)):
      diff = other - contact
      ratio = float(abs(normal.dot(diff)) / np.linalg.norm(normal) / np.linalg.norm(diff))
      alpha = math.acos(ratio) if -1.0 <= ratio <= 1.0 else math.nan
      if alpha > math.atan(m):
        return score
    score = float(m)
  return score


def force_closure_mu(
  sdf: SDF,
  centers: jnp.ndarray,
  closing: jnp.ndarray,
  widths: jnp.ndarray,
  mu_ladder: Sequence[float] = MU_LADDER,
  num_samples: jnp.ndarray | None = None,
  max_samples: int | None = None,
) -> jnp.ndarray:
  """:func:`find_contacts` then :func:`antipodal_mu`: the official mu of ``N`` grasps.

  Args as :func:`find_contacts` (model frame, metres). Returns ``(N,)``: the smallest
  passing mu of ``mu_ladder`` or ``-1``.
  """
  contacts = find_contacts(sdf, centers, closing, widths, num_samples, max_samples)
  return antipodal_mu(contacts, mu_ladder)
