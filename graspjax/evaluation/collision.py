"""Gripper collision and emptiness against a point cloud, with the metric's exact boxes.

graspnetAPI's ``eval_utils.collision_detection``: every point goes into the gripper
frame ``p' = R^T (p - t)`` (columns of R: approach x, closing y, height z) and is
tested against the boxes of :func:`graspjax.gripper.boxes` (the one definition of the
fingers, the palm and the grasp space, shared with FAS; dimensions
:data:`graspjax.gripper.HEIGHT` 0.02, ``FINGER_WIDTH`` 0.01, ``DEPTH_BASE`` 0.02).

``collision`` = any point in a finger or the palm; ``empty`` = fewer than
``empty_thresh`` (10) points in the grasp space. (The official code then ORs ``empty``
into its collision mask; callers do that themselves.)
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp

from graspjax import gripper

HEIGHT = gripper.HEIGHT
FINGER_WIDTH = gripper.FINGER_WIDTH
DEPTH_BASE = gripper.DEPTH_BASE
EMPTY_THRESH = gripper.EMPTY_THRESH


@functools.partial(
  jax.jit, static_argnames=("height", "finger_width", "depth_base", "empty_thresh", "chunk")
)
def gripper_collision(
  points: jnp.ndarray,
  rotation: jnp.ndarray,
  translation: jnp.ndarray,
  width: jnp.ndarray,
  depth: jnp.ndarray,
  point_mask: jnp.ndarray | None = None,
  height: float = HEIGHT,
  finger_width: float = FINGER_WIDTH,
  depth_base: float = DEPTH_BASE,
  empty_thresh: int = EMPTY_THRESH,
  chunk: int = 64,
):
  """Collision and emptiness of ``N`` grasps against ``P`` points (the metric's boxes).

  Args:
    points: ``(P, 3)`` scene points (m), same frame as the grasps.
    rotation: ``(N, 3, 3)`` gripper rotations, columns [approach, closing, height].
    translation: ``(N, 3)`` gripper positions t (m).
    width: ``(N,)`` opening widths (m). depth: ``(N,)`` grasp depths (m).
    point_mask: optional bool ``(P,)`` (points that exist, e.g. padding off) or
      ``(N, P)`` (per-grasp point sets, e.g. the official per-object workspace crop).
    height, finger_width, depth_base: gripper dimensions (m); the metric's defaults.
    empty_thresh: a grasp with fewer inner points is empty.
    chunk: grasps per step; memory is ``O(chunk * P)``.

  Returns: ``(collision (N,) bool, empty (N,) bool)``.
  """
  n = rotation.shape[0]
  p = points.shape[0]
  dtype = points.dtype
  if point_mask is None:
    point_mask = jnp.ones((p,), bool)
  per_grasp = point_mask.ndim == 2
  pad = (-n) % chunk
  def padded(a):
    return jnp.pad(a, [(0, pad)] + [(0, 0)] * (a.ndim - 1))
  rot = padded(jnp.asarray(rotation, dtype)).reshape(-1, chunk, 3, 3)
  trans = padded(jnp.asarray(translation, dtype)).reshape(-1, chunk, 3)
  wid = padded(jnp.asarray(width, dtype)).reshape(-1, chunk)
  dep = padded(jnp.asarray(depth, dtype)).reshape(-1, chunk)
  masks = padded(point_mask).reshape(-1, chunk, p) if per_grasp else None

  def body(args):
    r, t, w, d, m = args
    # p' = R^T (p - t), written out as broadcast multiply-adds (a K=3 dot is slow on CPU)
    diff = points[None, :, :] - t[:, None, :]  # (c, P, 3)
    local = (diff[..., 0:1] * r[:, None, 0, :] + diff[..., 1:2] * r[:, None, 1, :]
             + diff[..., 2:3] * r[:, None, 2, :])
    box = gripper.boxes(local, w[:, None], d[:, None], height, finger_width, depth_base)
    mm = m if per_grasp else point_mask[None, :]
    collision = jnp.any(box.occupied & mm, axis=-1)
    empty = jnp.sum(box.inner & mm, axis=-1) < empty_thresh
    return collision, empty

  xs = (rot, trans, wid, dep, masks if per_grasp else jnp.zeros((rot.shape[0],), bool))
  collision, empty = jax.lax.map(body, xs)
  return collision.reshape(-1)[:n], empty.reshape(-1)[:n]
