"""Grasps: the struct-of-arrays pytree, the GraspNet (N, 17) format, dumps and grasp NMS.

* :class:`Grasps` is a padded struct of arrays with a validity ``mask``; it is a JAX
  pytree (all fields are leaves), so it goes through ``jit``/``vmap``/``scan``.
* The GraspNet interchange layout, one row per grasp, float::

    [score, width, height, depth, R row-major (9), t (3), object_id]   (17 columns)

  with R the gripper rotation (columns [approach, closing, height]) and t the gripper
  centre in the camera frame, metres.
* Dumps: ``DUMP/scene_XXXX/<camera>/NNNN.npy``, one (N >= 1, 17) float32 array per image,
  exactly what graspnetAPI's ``GraspNetEval`` reads.

  **An image with no grasp.** The official evaluator crashes on a (0, 17) array
  (``eval_grasp`` indexes the sorted score list at ``min(49, n - 1) = -1``), so
  :func:`write_dump` writes the single :data:`PLACEHOLDER_GRASP` row instead, and
  :func:`read_dump` reads that file back as an empty (0, 17) array. The placeholder has
  width 0 and sits 100 m behind the camera (t = (0, 0, -100)): the official evaluator
  assigns it to some object (there is no distance cut-off), finds fewer than 10 scene
  points between its fingers (every scene point is metres away), marks it empty, i.e.
  colliding, and gives it score -1, which no precision count includes. The image thus
  scores P@k = 0 for every k and mu, exactly what "no grasp" deserves. (Tested against
  graspnetAPI in tests/test_grasps.py.)
* :func:`nms`: graspnetAPI's grasp NMS (``grasp_nms.nms_grasp``) rule exactly: sort by
  score descending; walk the list, and for each grasp still kept drop every later grasp
  ``j`` with ``|t_i - t_j| < translation_thresh`` AND ``arccos((trace(R_i R_j^T) - 1)/2) <
  rotation_thresh`` (both strict, the trace clipped to [-1, 3]); no finger-swap symmetry
  unless ``symmetric=True``. Equal scores are ordered by index (the C++ code uses an
  unstable ``std::sort``, so its order among ties is unspecified).
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path
from typing import Sequence

import jax
import jax.numpy as jnp
import numpy as np

from graspjax.io import NPY_READS, atomic_save_npy
from graspjax.label_grid import GRASP_HEIGHT

GRASP_ARRAY_LEN = 17

# Columns of the (N, 17) layout.
SCORE, WIDTH, HEIGHT, DEPTH = 0, 1, 2, 3
ROTATION = slice(4, 13)
TRANSLATION = slice(13, 16)
OBJECT_ID = 16

#: The single row written for an image without grasps (see the module docstring):
#: score 0, width 0, height 0.02, depth 0.02, R = I, t = (0, 0, -100) m, object_id -1.
PLACEHOLDER_GRASP = np.array(
  [0.0, 0.0, GRASP_HEIGHT, 0.02, 1, 0, 0, 0, 1, 0, 0, 0, 1, 0.0, 0.0, -100.0, -1.0],
  dtype=np.float32,
)


class GraspArrayError(ValueError):
  """A grasp array (or dump file) does not have the (N, 17) GraspNet layout."""


# ------------------------------------------------------------------------------ pytree


@dataclasses.dataclass(frozen=True)
class Grasps:
  """A padded set of ``N`` grasps, struct of arrays. All fields are pytree leaves.

  Attributes:
    score: ``(N,)`` float, higher is better.
    width: ``(N,)`` float, gripper opening, m.
    height: ``(N,)`` float, jaw thickness, m (0.02 in GraspNet).
    depth: ``(N,)`` float, fingertip offset along the approach axis from ``translation``, m.
    rotation: ``(N, 3, 3)`` float, columns [approach, closing, height].
    translation: ``(N, 3)`` float, gripper centre in the camera frame, m.
    object_id: ``(N,)`` int32, 0-based model id (-1 when unknown).
    mask: ``(N,)`` bool, True for real grasps, False for padding.

  Leading batch dimensions are allowed (e.g. after ``vmap``) for the pure functions;
  the host-side helpers (:meth:`to_array`, :meth:`num_valid`) expect one set.
  """

  score: jax.Array
  width: jax.Array
  height: jax.Array
  depth: jax.Array
  rotation: jax.Array
  translation: jax.Array
  object_id: jax.Array
  mask: jax.Array

  # ------------------------------------------------------------- construction

  @classmethod
  def from_array(cls, arr, size: int | None = None, where: str = "grasp array") -> "Grasps":
    """Grasps from an (N, 17) GraspNet array, padded to ``size`` rows (mask False).

    Host-side for numpy input; a jax array input stays on device, so this also works
    inside ``jit`` (``size`` static).

    Args:
      arr: ``(N, 17)`` array-like (numpy or jax) in the GraspNet layout.
      size: static number of rows of the result (``>= N``); default ``N``.
      where: name used in error messages (e.g. the file it came from).

    Returns: :class:`Grasps` with float32 fields and int32 ``object_id``.
    """
    xp = jnp if isinstance(arr, jax.Array) else np  # jax input (also traced): stay in jax
    a = xp.asarray(arr, dtype=np.float32)
    if a.ndim != 2 or a.shape[1] != GRASP_ARRAY_LEN:
      raise GraspArrayError(f"{where}: expected shape (N, 17), got {a.shape}")
    n = a.shape[0]
    size = n if size is None else int(size)
    if size < n:
      raise GraspArrayError(f"{where}: {n} grasps do not fit in size={size}")
    pad = np.zeros((size - n, GRASP_ARRAY_LEN), np.float32)
    pad[:, ROTATION] = np.eye(3, dtype=np.float32).reshape(9)
    a = xp.concatenate([a, xp.asarray(pad)], axis=0)
    mask = np.arange(size) < n
    return cls(
      score=jnp.asarray(a[:, SCORE]),
      width=jnp.asarray(a[:, WIDTH]),
      height=jnp.asarray(a[:, HEIGHT]),
      depth=jnp.asarray(a[:, DEPTH]),
      rotation=jnp.asarray(a[:, ROTATION].reshape(size, 3, 3)),
      translation=jnp.asarray(a[:, TRANSLATION]),
      object_id=jnp.asarray(xp.rint(a[:, OBJECT_ID]).astype(np.int32)),
      mask=jnp.asarray(mask),
    )

  @classmethod
  def empty(cls, size: int) -> "Grasps":
    """``size`` padding rows (mask all False, identity rotations)."""
    return cls.from_array(np.zeros((0, GRASP_ARRAY_LEN), np.float32), size=size)

  # ---------------------------------------------------------------- host side

  def to_array(self) -> np.ndarray:
    """The valid rows as a numpy float32 ``(M, 17)`` array in the GraspNet layout."""
    mask = np.asarray(self.mask).astype(bool)
    n = mask.shape[0]
    cols = [
      np.asarray(self.score, np.float32).reshape(n, 1),
      np.asarray(self.width, np.float32).reshape(n, 1),
      np.asarray(self.height, np.float32).reshape(n, 1),
      np.asarray(self.depth, np.float32).reshape(n, 1),
      np.asarray(self.rotation, np.float32).reshape(n, 9),
      np.asarray(self.translation, np.float32).reshape(n, 3),
      np.asarray(self.object_id).astype(np.float32).reshape(n, 1),
    ]
    return np.concatenate(cols, axis=1)[mask]

  def num_valid(self) -> int:
    """Number of valid rows (host-side int)."""
    return int(np.asarray(self.mask).sum())

  @property
  def size(self) -> int:
    """Padded size N (static)."""
    return self.mask.shape[-1]

  # --------------------------------------------------------------- jit-safe ops

  def take(self, indices) -> "Grasps":
    """Rows ``indices`` (int ``(K,)``); out-of-range indices give padding rows (mask False)."""
    indices = jnp.asarray(indices, jnp.int32)

    def g(x, fill):
      return jnp.take(x, indices, axis=0, mode="fill", fill_value=fill)

    return Grasps(
      score=g(self.score, 0),
      width=g(self.width, 0),
      height=g(self.height, 0),
      depth=g(self.depth, 0),
      rotation=g(self.rotation, 0),
      translation=g(self.translation, 0),
      object_id=g(self.object_id, -1),
      mask=g(self.mask, False),
    )

  def sort_by_score(self) -> "Grasps":
    """Valid rows by score descending (ties by index), padding rows last."""
    return self.take(score_order(self.score, self.mask))

  def replace(self, **changes) -> "Grasps":
    return dataclasses.replace(self, **changes)


jax.tree_util.register_dataclass(
  Grasps,
  data_fields=[f.name for f in dataclasses.fields(Grasps)],
  meta_fields=[],
)


def score_order(score: jax.Array, mask: jax.Array) -> jax.Array:
  """Permutation ``(N,)`` int32 putting valid rows by score descending, ties by index,
  then padding rows (in index order)."""
  n = score.shape[0]
  # Two stable sorts: first by score descending, then valid before invalid.
  order = jnp.argsort(-score.astype(jnp.float32), stable=True)
  order = order[jnp.argsort(~mask[order], stable=True)]
  return order.astype(jnp.int32).reshape(n)


def concatenate(grasps: Sequence[Grasps]) -> Grasps:
  """Concatenate several :class:`Grasps` along the grasp axis (sizes add up)."""
  if not grasps:
    raise ValueError("concatenate: need at least one Grasps")
  return jax.tree_util.tree_map(lambda *xs: jnp.concatenate(xs, axis=0), *grasps)


# -------------------------------------------------------------------------- validation


def validate_grasp_array(arr, where: str = "grasp array", tol: float = 1e-3) -> np.ndarray:
  """Check an (N, 17) GraspNet array; return it as float32.

  Checks: 2-D with 17 columns; real numeric dtype; all values finite; every rotation
  orthonormal (``max |R R^T - I| <= tol``) with ``|det R - 1| <= tol``.

  Args:
    arr: array-like.
    where: the file (or other source) named in the error.
    tol: tolerance of the rotation checks.

  Raises: :class:`GraspArrayError` naming ``where``, the check and the first bad rows.
  """
  a = np.asarray(arr)
  if a.ndim != 2 or a.shape[1] != GRASP_ARRAY_LEN:
    raise GraspArrayError(f"{where}: expected a (N, 17) grasp array, got shape {a.shape}")
  if not (np.issubdtype(a.dtype, np.floating) or np.issubdtype(a.dtype, np.integer)):
    raise GraspArrayError(f"{where}: expected a float array, got dtype {a.dtype}")
  a = a.astype(np.float32)

  def rows(bad):
    idx = np.flatnonzero(bad)
    more = f" (and {len(idx) - 8} more)" if len(idx) > 8 else ""
    return f"row(s) {idx[:8].tolist()}{more}"

  bad = ~np.all(np.isfinite(a), axis=1)
  if bad.any():
    raise GraspArrayError(f"{where}: non-finite values (NaN/inf) in {rows(bad)}")
  r = a[:, ROTATION].reshape(-1, 3, 3).astype(np.float64)
  ortho = np.abs(r @ np.swapaxes(r, 1, 2) - np.eye(3)).max(axis=(1, 2)) if len(r) else r[:, 0, 0]
  bad = ortho > tol
  if bad.any():
    raise GraspArrayError(
      f"{where}: rotation (columns 4..12, row-major) is not orthonormal "
      f"(max |R R^T - I| = {ortho.max():.3g} > {tol}) in {rows(bad)}"
    )
  det = np.linalg.det(r) if len(r) else r[:, 0, 0]
  bad = np.abs(det - 1.0) > tol
  if bad.any():
    raise GraspArrayError(
      f"{where}: rotation is not proper (det != +1; a reflection?) in {rows(bad)}"
    )
  return a


# ------------------------------------------------------------------------------- dumps


def dump_path(root, scene_id: int, camera: str, ann_id: int) -> Path:
  """``root/scene_XXXX/<camera>/NNNN.npy``, the official dump location of one image."""
  return Path(root) / f"scene_{int(scene_id):04d}" / camera / f"{int(ann_id):04d}.npy"


def is_placeholder(arr: np.ndarray) -> bool:
  """True when ``arr`` is exactly the one-row :data:`PLACEHOLDER_GRASP` dump."""
  a = np.asarray(arr)
  return a.shape == (1, GRASP_ARRAY_LEN) and bool(
    np.allclose(a[0], PLACEHOLDER_GRASP, rtol=0, atol=1e-6)
  )


def write_dump(path, grasps) -> Path:
  """Write one image's grasps atomically (temp file + ``os.replace``) as float32 .npy.

  Args:
    path: target file (parents are created), e.g. from :func:`dump_path`.
    grasps: :class:`Grasps` (valid rows are written) or an (N, 17) array. N = 0
      writes the :data:`PLACEHOLDER_GRASP` row (see the module docstring).

  Returns: the path written.
  """
  path = Path(path)
  arr = grasps.to_array() if isinstance(grasps, Grasps) else np.asarray(grasps)
  arr = validate_grasp_array(arr, where=f"grasps for {path}")
  if arr.shape[0] == 0:
    arr = PLACEHOLDER_GRASP[None].copy()
  elif is_placeholder(arr):
    raise GraspArrayError(f"grasps for {path}: a real grasp equals the placeholder row")
  return atomic_save_npy(path, np.ascontiguousarray(arr, dtype=np.float32))


def read_dump(path, validate: bool = True) -> np.ndarray:
  """Read a dump file; float32 ``(N, 17)``, the placeholder row read as ``(0, 17)``.

  Raises: :class:`GraspArrayError` naming the file when it is missing, unreadable or
  not a valid grasp array.
  """
  path = Path(path)
  if not path.is_file():
    raise GraspArrayError(f"{path}: dump file does not exist (expected an (N, 17) .npy)")
  try:
    with NPY_READS:
      arr = np.load(path, allow_pickle=False)
  except Exception as e:  # noqa: BLE001 - any unreadable file is reported the same way
    raise GraspArrayError(f"{path}: not a readable .npy file ({e})") from e
  arr = validate_grasp_array(arr, where=str(path)) if validate else arr.astype(np.float32)
  if is_placeholder(arr):
    return np.zeros((0, GRASP_ARRAY_LEN), np.float32)
  return arr


# --------------------------------------------------------------------------------- NMS


def nms(
  grasps: Grasps,
  translation_thresh: float = 0.03,
  rotation_thresh: float = math.radians(30.0),
  symmetric: bool = False,
) -> Grasps:
  """Greedy grasp NMS, graspnetAPI's rule (see the module docstring). Jit-able.

  Works on one padded set: rows with ``mask`` False neither suppress nor survive.
  Memory is O(N): a ``lax.while_loop`` visits only the survivors, computing each one's
  suppression row on the fly; time O(N * survivors).

  Args:
    grasps: :class:`Grasps` of padded size ``N``.
    translation_thresh: m; drop when the centre distance is strictly below it (may be a
      traced scalar).
    rotation_thresh: radians; and the rotation angle is strictly below it (likewise).
    symmetric: also treat a gripper turned by pi about its approach axis (closing and
      height axes negated) as the same rotation (not the official rule; for detectors).

  Returns: :class:`Grasps` sorted by score (valid first), ``mask`` = survivors.
  """
  g = grasps.sort_by_score()
  n = g.size
  if n == 0:
    return g
  t = g.translation.astype(jnp.float32)
  r9 = g.rotation.astype(jnp.float32).reshape(n, 9)
  # trace(R_i R_j^T) = vec(R_i) . vec(R_j); the half-turn twin R_j diag(1, -1, -1) flips
  # the signs of the closing and height columns.
  flip = jnp.asarray([1, -1, -1] * 3, jnp.float32)
  # rotation angle < thresh  <=>  (trace - 1)/2 > cos(thresh), trace clipped as in C++.
  # (thresholds may be traced, e.g. swept under vmap)
  cos_thresh = jnp.cos(jnp.asarray(rotation_thresh, jnp.float32))
  t2 = jnp.asarray(translation_thresh, jnp.float32) ** 2
  idx = jnp.arange(n)

  def suppress(i, keep):
    d2 = jnp.sum((t - t[i]) ** 2, axis=-1)
    trace = r9 @ r9[i]
    if symmetric:
      trace = jnp.maximum(trace, r9 @ (r9[i] * flip))
    c = 0.5 * (jnp.clip(trace, -1.0, 3.0) - 1.0)
    close = (d2 < t2) & (c > cos_thresh) & (idx > i)
    return keep & ~close

  def next_alive(i, keep):
    later = keep & (idx > i)
    return jnp.where(later.any(), jnp.argmax(later), n)

  # Walk only the survivors: i is always a kept grasp; each step drops the later grasps
  # it suppresses and jumps to the next one still kept (graspnetAPI's list walk).
  def body(state):
    i, keep = state
    keep = suppress(i, keep)
    return next_alive(i, keep), keep

  keep0 = g.mask
  i0 = jnp.where(keep0.any(), jnp.argmax(keep0), n)
  _, keep = jax.lax.while_loop(lambda s: s[0] < n, body, (i0, keep0))
  return g.replace(mask=keep)
