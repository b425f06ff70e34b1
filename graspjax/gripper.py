"""The parallel-jaw gripper of GraspNet's metric: its dimensions and which points are where.

The one definition of the gripper's boxes, used by the metric
(:mod:`graspjax.evaluation.collision`) and by the Fast Analytic Search
(:mod:`graspjax.search.fas`, hard and soft), so that what FAS accepts the metric does not call
a collision. It is graspnetAPI's ``eval_utils.collision_detection`` verbatim
(docs/metric.md, step 5). Points are in the gripper frame ``p' = R^T (q - t)`` (columns
of ``R``: approach ``x``, closing ``y``, height ``z``), all lengths in metres, grasp
width ``w``, grasp depth ``d`` (fingertips at ``x = d``), jaw ``height``,
``finger_width`` ``f`` and ``depth_base`` ``b`` (palm-to-``t`` distance). Bounds are
strict unless noted:

* every box: ``-height/2 < z < height/2``;
* left finger: ``-b < x < d`` and ``-(w/2 + f) < y < -w/2``;
* right finger: ``-b < x < d`` and ``w/2 < y < w/2 + f``;
* palm ("bottom"): ``-(b + f) < x < -b`` and ``-(w/2 + f) < y < w/2 + f``;
* grasp space ("inner"): ``-b < x < d`` and ``-w/2 <= y <= w/2`` (closed in ``y``);
* approach box (optional, not in the metric; FAS's ``corridor``): the space the
  gripper sweeps behind the palm while approaching, ``-(b + f) - L < x < -(b + f)``,
  ``|y| < W/2``, ``|z| < H/2`` for a length ``L``, width ``W`` and height ``H``.

A grasp collides when any point is in a finger or the palm; it is empty when fewer
than ``EMPTY_THRESH`` points are in the grasp space.

Per-axis interval form. Every box is an ``x`` interval times a ``|y|`` interval times
the ``z`` slab, because float negation is exact: ``y > -(w/2 + f)`` and
``y < w/2 + f`` together are ``|y| < w/2 + f`` (:func:`outer_y`), ``~(y < -w/2)`` and
``~(y > w/2)`` together are ``|y| <= w/2`` (:func:`inner_y`), and the two fingers
together are ``outer_y & ~inner_y``. So for finite points

* fingers = ``z_slab & finger_x & outer_y & ~inner_y``,
* palm = ``z_slab & palm_x & outer_y``,
* grasp space = ``z_slab & finger_x & inner_y``,

and the finger and palm ``x`` intervals are disjoint. The factored FAS evaluates the
``x`` intervals per offset ``delta`` and the ``|y|`` intervals per width ``w`` and
counts their products with matmuls. (tests/test_gripper.py checks both forms against a
per-point loop of graspnetAPI's code, points on the faces included.)

Pure, jit/vmap-safe jax; imports only jax, numpy and graspjax.geometry (it sits below
FAS and the evaluator in the dependency order).
"""

from __future__ import annotations

from typing import NamedTuple

import jax.numpy as jnp

from graspjax.label_grid import GRASP_HEIGHT

HEIGHT = GRASP_HEIGHT  # m, jaw thickness along the height axis
FINGER_WIDTH = 0.01  # m, finger thickness along the closing axis
DEPTH_BASE = 0.02  # m, distance from the palm's front face to the grasp point t
EMPTY_THRESH = 10  # a grasp with fewer grasp-space points is empty


class Boxes(NamedTuple):
  """Which points lie in which part of the gripper: bool arrays shaped like the points
  without their last axis.

  Attributes:
    left, right: the two fingers (``y < 0`` and ``y > 0``).
    bottom: the palm.
    inner: the grasp space between the fingers.
  """

  left: jnp.ndarray
  right: jnp.ndarray
  bottom: jnp.ndarray
  inner: jnp.ndarray

  @property
  def occupied(self) -> jnp.ndarray:
    """Points the gripper's body occupies (fingers or palm): any of them is a collision."""
    return self.left | self.right | self.bottom


# ------------------------------------------------------------- per-axis intervals


def z_slab(z, height=HEIGHT):
  """``-height/2 < z < height/2``: the slab every box lies in."""
  return (z > -height / 2) & (z < height / 2)


def finger_x(x, depth, depth_base=DEPTH_BASE):
  """``-depth_base < x < depth``: the fingers' and the grasp space's extent along the
  approach axis."""
  return (x > -depth_base) & (x < depth)


def palm_x(x, finger_width=FINGER_WIDTH, depth_base=DEPTH_BASE):
  """``-(depth_base + finger_width) < x < -depth_base``: the palm's extent along the
  approach axis."""
  return (x > -(depth_base + finger_width)) & (x < -depth_base)


def approach_x(x, length, finger_width=FINGER_WIDTH, depth_base=DEPTH_BASE):
  """``-(depth_base + finger_width) - length < x < -(depth_base + finger_width)``: the
  approach box's extent along the approach axis (behind the palm)."""
  back = -(depth_base + finger_width)
  return (x > back - length) & (x < back)


def outer_y(abs_y, width, finger_width=FINGER_WIDTH):
  """``|y| < width/2 + finger_width``: inside the fingers' outer faces (the palm's and
  the fingers' extent along the closing axis), given ``abs_y = |y|``."""
  return abs_y < width / 2 + finger_width


def inner_y(abs_y, width):
  """``|y| <= width/2``: between the fingers' inner faces (closed), given ``abs_y = |y|``."""
  return abs_y <= width / 2


# ------------------------------------------------------------------------- boxes


def boxes(local, width, depth, height=HEIGHT, finger_width=FINGER_WIDTH,
          depth_base=DEPTH_BASE) -> Boxes:
  """The metric's box masks of gripper-frame points (graspnetAPI's masks verbatim).

  Args:
    local: ``(..., 3)`` points in the gripper frame, m.
    width, depth: grasp width and depth, m; scalars or arrays broadcastable against
      ``local[..., 0]`` (e.g. ``(N, 1)`` for ``(N, P, 3)`` points).
    height, finger_width, depth_base: gripper dimensions, m (the metric's defaults).

  Returns: :class:`Boxes` of bool ``local.shape[:-1]`` (broadcast with width / depth).
  """
  x, y, z = local[..., 0], local[..., 1], local[..., 2]
  half = width / 2
  mask1 = z_slab(z, height)
  mask2 = finger_x(x, depth, depth_base)
  mask3 = y > -(half + finger_width)
  mask4 = y < -half
  mask5 = y < half + finger_width
  mask6 = y > half
  mask7 = palm_x(x, finger_width, depth_base)
  return Boxes(
    left=mask1 & mask2 & mask3 & mask4,
    right=mask1 & mask2 & mask5 & mask6,
    bottom=mask1 & mask3 & mask5 & mask7,
    inner=mask1 & mask2 & ~mask4 & ~mask6,
  )


def approach_box(local, length, width, height, finger_width=FINGER_WIDTH,
                 depth_base=DEPTH_BASE):
  """Points in the approach box behind the palm (FAS's corridor; not in the metric):
  ``-(b + f) - length < x < -(b + f)``, ``|y| < width/2``, ``|z| < height/2``.

  Args:
    local: ``(..., 3)`` gripper-frame points, m; length, width, height: the box, m
      (broadcastable like :func:`boxes`' width).

  Returns: bool ``local.shape[:-1]``.
  """
  x, y, z = local[..., 0], local[..., 1], local[..., 2]
  return (approach_x(x, length, finger_width, depth_base)
          & (jnp.abs(y) < width / 2) & (jnp.abs(z) < height / 2))


def box_bounds(width, depth, height=HEIGHT, finger_width=FINGER_WIDTH, depth_base=DEPTH_BASE,
               approach_length=None, approach_width=None, approach_height=None):
  """Corner bounds of each box: ``{name: (lo (3,), hi (3,))}`` in the gripper frame, m.

  The same boxes as :func:`boxes` (and :func:`approach_box` when ``approach_length``
  is given) as ``(x, y, z)`` intervals, for smooth (soft) membership tests; which faces
  are open or closed is :func:`boxes`' business. Scalar arguments (python floats or
  traced 0-d arrays, so the bounds are differentiable w.r.t. every dimension). Names:
  'left', 'right', 'bottom', 'inner' and, optionally, 'approach'.
  """
  half, f, b, h2 = width / 2, finger_width, depth_base, height / 2
  out = {
    "left": ([-b, -(half + f), -h2], [depth, -half, h2]),
    "right": ([-b, half, -h2], [depth, half + f, h2]),
    "bottom": ([-(b + f), -(half + f), -h2], [-b, half + f, h2]),
    "inner": ([-b, -half, -h2], [depth, half, h2]),
  }
  if approach_length is not None:
    back = -(b + f)
    out["approach"] = ([back - approach_length, -approach_width / 2, -approach_height / 2],
                       [back, approach_width / 2, approach_height / 2])
  return {k: (jnp.stack(lo), jnp.stack(hi)) for k, (lo, hi) in out.items()}
