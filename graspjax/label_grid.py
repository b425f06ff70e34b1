"""The GraspNet-1Billion label format's fixed conventions, defined once.

Every ``grasp_label/XXX_labels.npz`` holds, per grasp point, a grid of
:data:`NUM_VIEWS` views x :data:`NUM_ANGLES` in-plane angles x ``len(DEPTHS)`` depths:

* view ``v``: approach ``-views()[v]`` (the 300-point Fibonacci lattice,
  :func:`graspjax.geometry.generate_views`);
* angle ``a``: ``a * pi / 12`` rad (:func:`angles`, the float32 values the files store);
* depth ``d``: :data:`DEPTHS` m;
* the rotation of grid cell ``(v, a)`` is ``viewpoint_to_matrix(-views[v], angles[a])``
  (columns approach, closing, height; :func:`rotations`).

Every GraspNet grasp has the jaw height :data:`GRASP_HEIGHT`, and the scenes are split
by id (:data:`SPLITS`). The arrays are built once per process (``functools.cache``) and
returned read-only: index or copy them, never write to them.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np

from graspjax import geometry

NUM_VIEWS = 300
"""Views of the label grid (the approach of view ``v`` is ``-views()[v]``)."""

NUM_ANGLES = 12
"""In-plane angles of the label grid, ``a * pi / NUM_ANGLES`` for ``a = 0..11``."""

DEPTHS = (0.01, 0.02, 0.03, 0.04)
"""Depths of the label grid (m): fingertips at ``t + depth * approach``."""

GRASP_HEIGHT = 0.02
"""Jaw thickness (m) of every GraspNet grasp (graspnetAPI's ``GRASP_HEIGHT``)."""

SPLITS = {
  "train": range(0, 90),
  "val": range(90, 100),
  "trainval": range(0, 100),
  "test_seen": range(100, 130),
  "test_similar": range(130, 160),
  "test_novel": range(160, 190),
  "test": range(100, 190),
}
"""Scene ids of each split. GraspNet-1Billion's official training split (scenes 0-99) is
``trainval``: its last ten scenes, 90-99, are held out as ``val`` (new scenes of the seen
objects, the training distribution) and ``train`` is the other 90. Trainers evaluate and
studies choose settings on ``val``, never on the test scenes; the paper's configs train on
``trainval``, all 100 scenes, as the paper did. ``test`` is the three test splits together."""

UNION_SPLITS = ("trainval", "test")
"""Splits that are unions of others (a scene's own split is never one of them)."""

SPLIT_ALIASES = {"seen": "test_seen", "similar": "test_similar", "novel": "test_novel"}
"""Short names of the three test splits (as the paper's tables name them)."""


def _frozen(a: np.ndarray) -> np.ndarray:
  a.setflags(write=False)
  return a


@functools.cache
def views(num_views: int = NUM_VIEWS) -> np.ndarray:
  """The view lattice, float32 ``(num_views, 3)`` (read-only), bit for bit graspnetAPI's.

  Args:
    num_views: lattice size; the label grid's is :data:`NUM_VIEWS`.
  """
  return _frozen(geometry.generate_views(num_views))


@functools.cache
def angles() -> np.ndarray:
  """The grid's in-plane angles as the label files store them, float32 ``(12,)`` (rad).

  ``a * pi / 12`` computed in float64, then rounded to float32 (graspnetAPI's
  ``offsets[..., 0]``). Read-only.
  """
  return _frozen((np.arange(NUM_ANGLES) * np.pi / NUM_ANGLES).astype(np.float32))


@functools.cache
def rotations(dtype: type = np.float64) -> np.ndarray:
  """Rotations of the label grid, ``(300, 12, 3, 3)`` (view-major), read-only.

  Args:
    dtype: ``np.float64``: computed in float64 from the float32 views and the stored
      :func:`angles` (what graspnetAPI's loader rebuilds; the grasp labels use these).
      ``np.float32``: computed in float32 from the float32 views and the float32
      product ``a * float32(pi / 12)`` (:func:`graspjax.geometry.angle_values`; the
      collision labels use these). The two angle sets differ by one float32 ulp at
      ``a = 7`` and ``a = 11``; both are kept so existing datasets stay byte-identical.

  Returns: ``dtype`` array ``(NUM_VIEWS, NUM_ANGLES, 3, 3)``, columns approach, closing,
  height.
  """
  dtype = np.dtype(dtype).type
  if dtype is np.float64:
    approach = -views().astype(np.float64)
    theta = angles().astype(np.float64)
  elif dtype is np.float32:
    approach = -views()
    theta = geometry.angle_values(NUM_ANGLES)
  else:
    raise ValueError(f"label_grid.rotations: dtype must be float32 or float64, got {dtype}")
  approach = np.repeat(approach[:, None], NUM_ANGLES, 1)
  theta = np.broadcast_to(theta, (NUM_VIEWS, NUM_ANGLES))
  with jax.enable_x64(dtype is np.float64):
    r = geometry.viewpoint_to_matrix(jnp.asarray(approach), jnp.asarray(theta))
    return _frozen(np.asarray(r, dtype))
