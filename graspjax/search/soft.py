"""The soft, differentiable Fast Analytic Search.

Every point-in-box test of the hard search (:mod:`graspjax.search.fas`) becomes a
product of sigmoids of signed distances to the box faces (temperature ``tau``, metres);
the collision and grasp-space counts become sums of these soft memberships, each turned
into a feasibility by a sigmoid with temperature ``count_tau`` (points); the selection
"first feasible (w, delta) in priority order" becomes a softmax over the configurations
with logits ``log f_k + sum_{j before k} log(1 - f_j)`` (the log-probability that ``k`` is
the first feasible configuration). The expected width and delta, and the feasibility
``1 - prod_k (1 - f_k)``, are differentiable w.r.t. the depth map, the pose (``p``, ``R``)
and the gripper dimensions (:class:`graspjax.search.fas.GripperDims`). As
``tau, count_tau -> 0`` the soft choice is the hard one. With occlusion on
(:mod:`graspjax.search.occlusion`), a pixel's soft membership in a finger / palm /
corridor box is the largest soft point membership along its occluded segment
(:func:`_soft_segment_in_box`), which tends to the hard segment test as ``tau -> 0``.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from graspjax import gripper
from graspjax.search.fas import (FASConfig, GripperDims, _pad_to_window, gripper_dims, search_order,
                                 window_origin, window_points)
from graspjax.search.occlusion import segment_interval



class SoftFASResult(NamedTuple):
  """Per-candidate soft FAS output.

  Attributes:
    feasibility: soft probability that some ``(w, delta)`` is feasible, in [0, 1].
    width, delta: expected width / delta under the selection softmax, m.
    translation: ``(..., 3)`` ``p + delta * approach``.
    weights: ``(..., n_w * n_d)`` selection softmax in :func:`search_order` order.
    config_feasibility: ``(..., n_w * n_d)`` soft feasibility of each configuration.
  """

  feasibility: jax.Array
  width: jax.Array
  delta: jax.Array
  translation: jax.Array
  weights: jax.Array
  config_feasibility: jax.Array


def _log_in_box(q, lo, hi, tau):
  """Sum over axes of log sigmoid of the signed distances to both faces: ``(P,)``."""
  return (jax.nn.log_sigmoid((q - lo) / tau) + jax.nn.log_sigmoid((hi - q) / tau)).sum(-1)


def _soft_check(local, valid, width, delta, dims: GripperDims, n_min, tau, count_tau,
                use_corridor: bool, rays=None, thickness: float = 0.0):
  """Soft feasibility logit pieces of one ``(w, delta)``: ``log f``.

  With ``rays`` (occlusion on, ``thickness > 0``), a pixel's membership in a finger, the
  palm or the corridor is the largest along its occluded segment (:func:`_soft_segment_in_box`)."""
  x = local[:, 0] - delta
  q = jnp.stack([x, local[:, 1], local[:, 2]], -1)
  v = valid.astype(q.dtype)
  corridor = (dims.corridor_length, dims.corridor_width, dims.corridor_height) if use_corridor else (None,) * 3
  bounds = gripper.box_bounds(width, dims.grasp_depth, dims.height, dims.finger_width, dims.depth_base,
                              *corridor)

  def box(name):
    lo, hi = bounds[name]
    return jnp.exp(_log_in_box(q, lo, hi, tau)) * v

  def body(name):
    if rays is None:
      return box(name)
    lo, hi = bounds[name]
    return _soft_segment_in_box(q, rays, lo, hi, thickness, tau) * v

  n_collision = (body("left") + body("right") + body("bottom")).sum()
  if use_corridor:
    n_collision = n_collision + body("approach").sum()
  n_inner = box("inner").sum()
  return (jax.nn.log_sigmoid((0.5 - n_collision) / count_tau)
          + jax.nn.log_sigmoid((n_inner - n_min + 0.5) / count_tau))


def _soft_segment_in_box(q, rays, lo, hi, thickness, tau, newton_steps: int = 4):
  """Soft membership ``(P,)`` of each pixel's occluded segment ``q + s * ray``,
  ``0 <= s <= thickness``, in the box ``(lo, hi)``: the largest soft point membership
  (:func:`_log_in_box`) along the segment, ``max_s m(s)``.

  ``log m(s)`` is a sum of log-sigmoids of affine functions of ``s``, so concave: its
  maximiser ``s*`` is found by safeguarded Newton steps (at most ``3 tau`` each, kept in
  ``[0, thickness]``) from the middle of the segment's part inside the box
  (:func:`segment_interval`; the middle of the gap where it misses). ``s*`` is held
  constant for the derivative (the envelope theorem: at a maximum, moving ``s*`` does
  not change the value to first order), so the gradient is that of the membership of
  the point ``q + s* ray``. As ``tau -> 0`` the value is 1 exactly when the segment
  meets the open box (the hard test of :func:`_occlusion_grid`), else 0."""
  first, last = segment_interval(q, rays, lo, hi)
  t = jnp.float32(thickness)
  qs, rs = jax.lax.stop_gradient(q), jax.lax.stop_gradient(rays)
  los, his = jax.lax.stop_gradient(lo), jax.lax.stop_gradient(hi)
  s = jax.lax.stop_gradient(jnp.clip(0.5 * (jnp.maximum(first, 0.0) + jnp.minimum(last, t)), 0.0, t))
  slope = rs / tau  # d u / d s of the lower-face argument, per axis
  for _ in range(newton_steps):
    x = qs + s[:, None] * rs
    u1, u2 = (x - los) / tau, (his - x) / tau
    g1 = jnp.sum(slope * (jax.nn.sigmoid(-u1) - jax.nn.sigmoid(-u2)), -1)
    c1, c2 = jax.nn.sigmoid(u1) * jax.nn.sigmoid(-u1), jax.nn.sigmoid(u2) * jax.nn.sigmoid(-u2)
    g2 = jnp.sum(slope * slope * (c1 + c2), -1)  # -(second derivative) >= 0
    step = jnp.clip(g1 / jnp.maximum(g2, 1e-30), -3 * tau, 3 * tau)
    s = jnp.clip(s + step, 0.0, t)
  return jnp.exp(_log_in_box(q + s[:, None] * rays, lo, hi, tau))


def _log1mexp(x):
  """``log(1 - exp(x))`` for ``x <= 0``, stable (clamped just below 0)."""
  x = jnp.minimum(x, -1e-6)
  return jnp.where(x > -0.693, jnp.log(-jnp.expm1(x)), jnp.log1p(-jnp.exp(x)))


def soft_select(log_f):
  """Softmax selection of the first feasible configuration in priority order.

  Args:
    log_f: ``(K,)`` log soft feasibility of each configuration, in priority order.

  Returns: ``(weights (K,), feasibility ())``: ``softmax(log f_k + sum_{j<k} log(1-f_j))``
  and ``1 - prod_k (1 - f_k)``.
  """
  log_not = _log1mexp(log_f)
  before = jnp.cumsum(log_not) - log_not  # sum over j < k
  logits = log_f + before
  weights = jax.nn.softmax(logits)
  feasibility = -jnp.expm1(jnp.sum(log_not))
  return weights, feasibility


def soft_fas_candidate(depth, K, point, rotation, config: FASConfig, dims: GripperDims | None = None,
                       tau: float = 1e-3, count_tau: float = 0.25, origin=None) -> SoftFASResult:
  """Soft (differentiable) FAS for ONE candidate.

  Args:
    depth: ``(H, W)`` metres (``H, W >= config.window``); K ``(3, 3)``.
    point: ``(3,)`` contact point ``p``; rotation ``(3, 3)``.
    config: static :class:`FASConfig` (grid, n_min, window, corridor on/off).
    dims: :class:`GripperDims` (default: the config's), differentiable.
    tau: box-face temperature, m. count_tau: count temperature, points.
    origin: optional ``(v0, u0)`` of the window (default: :func:`window_origin`,
      treated as a constant).

  Returns: :class:`SoftFASResult` (scalars, ``translation (3,)``, weights ``(K,)``).
  """
  dims = gripper_dims(config) if dims is None else dims
  point = jnp.asarray(point, jnp.float32)
  rotation = jnp.asarray(rotation, jnp.float32)
  K = jnp.asarray(K, jnp.float32)
  if origin is None:
    v0, u0, _ = window_origin(jax.lax.stop_gradient(point), jax.lax.stop_gradient(rotation),
                              jax.lax.stop_gradient(K), depth.shape, config)
  else:
    v0, u0 = origin
  pts, valid = window_points(depth, K, v0, u0, config.window)
  local = (pts - point) @ rotation
  rays = None
  if config.occlusion_thickness > 0:  # pixel rays from the pixel grid (independent of depth)
    ones = jnp.ones((config.window, config.window), jnp.float32)
    rays = window_points(ones, K, v0, u0, config.window)[0] @ rotation
  widths, deltas = (jnp.asarray(a) for a in search_order(config))
  log_f = jax.vmap(lambda w, d: _soft_check(local, valid, w, d, dims, config.n_min, tau, count_tau,
                                            config.corridor_length > 0, rays,
                                            config.occlusion_thickness))(widths, deltas)
  weights, feasibility = soft_select(log_f)
  delta = jnp.sum(weights * deltas)
  return SoftFASResult(
    feasibility=feasibility, width=jnp.sum(weights * widths), delta=delta,
    translation=point + delta * rotation[:, 0], weights=weights,
    config_feasibility=jnp.exp(log_f),
  )


def soft_fas(depth, K, point, rotation, config: FASConfig, dims: GripperDims | None = None,
             tau: float = 1e-3, count_tau: float = 0.25) -> SoftFASResult:
  """:func:`soft_fas_candidate` vmapped over ``N`` candidates of one image
  (point ``(N, 3)``, rotation ``(N, 3, 3)``; dims shared)."""
  depth = _pad_to_window(jnp.asarray(depth, jnp.float32), config.window)
  return jax.vmap(lambda p, r: soft_fas_candidate(depth, K, p, r, config, dims, tau, count_tau))(
    point, rotation)
