"""The occlusion model of the Fast Analytic Search: the space hidden behind observed depth.

A depth image shows only the front of the scene, while the metric checks the fingers
against the whole objects. With ``FASConfig.occlusion_thickness = t > 0`` the search
counts the space behind each valid depth pixel, along its camera ray, as occupied from
the observed depth ``z`` to ``z + t`` (``t = inf``: all of it): pixel ``q`` contributes the
segment ``R^T (q - p) + s * R^T q / q_z``, ``0 <= s <= t``, in the gripper frame
(:func:`window_rays`). A ``(w, delta)`` also collides when one of these segments meets a
finger, the palm or the corridor (the metric's open boxes, :mod:`graspjax.gripper`).

The test is exact per pixel: the part of a segment inside an axis-aligned box is an
interval of ``s`` per axis (:func:`segment_interval`), and the segment meets the box iff
the intersection of the three with ``[0, t]`` is non-empty (:func:`occlusion_grid`,
factored over widths and deltas like the point counts of :mod:`graspjax.search.fas`).
The hard search (:mod:`graspjax.search.fas`) and the soft one
(:mod:`graspjax.search.soft`) both use these functions; ``config`` arguments are
:class:`graspjax.search.fas.FASConfig` instances (static).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

# ------------------------------------------------------------ occluded volume

_PARALLEL = 1e-6  # |direction component| below this: the segment is parallel to that slab
_FAR = 1e4  # m along a segment: "never" (finite, so that no inf - inf appears)


def segment_interval(start, direction, lo, hi):
  """Where a segment ``start + s * direction`` lies inside an open axis-aligned box.

  Args:
    start, direction: ``(..., 3)`` (broadcastable; gripper frame, m and m per m of depth).
    lo, hi: ``(..., 3)`` box bounds (broadcastable against ``start``).

  Returns: ``(first, last)``, ``(...)`` each: ``lo < start + s * direction < hi`` holds
  exactly for ``first < s < last`` (an empty interval when ``first >= last``). A
  component with ``|direction| < 1e-6`` is treated as parallel to its slab (the whole
  line inside or outside it, by ``start``): over the at most 1 m of a segment that
  matters, an error below 1e-6 m.
  """
  first, last = _slab_interval(start[..., 0], direction[..., 0], lo[..., 0], hi[..., 0])
  for j in (1, 2):
    f, l = _slab_interval(start[..., j], direction[..., j], lo[..., j], hi[..., j])
    first, last = jnp.maximum(first, f), jnp.minimum(last, l)
  return first, last


def _slab_interval(a, d, lo, hi):
  """Open interval of ``s`` with ``lo < a + s d < hi`` (one axis), as ``(first, last)``."""
  moving = jnp.abs(d) >= _PARALLEL
  safe = jnp.where(moving, d, 1.0)
  s_lo, s_hi = (lo - a) / safe, (hi - a) / safe
  inside = (a > lo) & (a < hi)
  first = jnp.where(moving, jnp.minimum(s_lo, s_hi), jnp.where(inside, -_FAR, _FAR))
  last = jnp.where(moving, jnp.maximum(s_lo, s_hi), jnp.where(inside, _FAR, -_FAR))
  return first, last


def window_rays(channels, valid, v0, u0, rotation, window_hw):
  """The window's camera rays in the gripper frame, ``R^T q / q_z`` (so the point at
  depth ``q_z + s`` on pixel ``q``'s ray is ``R^T (q - p) + s * ray``).

  Args: as :func:`window_gripper_frame`. Returns ``(rows * cols, 3)`` (0 where invalid).
  """
  rows, cols = window_hw
  c = jax.lax.dynamic_slice(channels, (0, v0, u0), (3, rows, cols)).reshape(3, -1)
  ok = jax.lax.dynamic_slice(valid, (v0, u0), (rows, cols)).reshape(-1)
  z = jnp.where(ok, c[2], 1.0)
  r = [jnp.where(ok, c[i] / z, 0.0) for i in range(3)]
  return jnp.stack([r[0] * rotation[0, j] + r[1] * rotation[1, j] + r[2] * rotation[2, j]
                    for j in range(3)], -1)




def occlusion_grid(local, rays, valid, widths_grid, deltas_grid, config):
  """Whether the occluded volume meets the gripper's body, ``(n_d, n_w)`` bool.

  Pixel ``i``'s occluded segment is ``local_i + s * rays_i``, ``0 <= s <= t``
  (``t = config.occlusion_thickness``; ``s`` is depth behind the observed surface, m).
  For an open box the ``s`` inside it form an open interval per axis
  (:func:`segment_interval`); the segment meets the box iff the intersection of these
  with ``[0, t]`` is non-empty, i.e. (for ``t > 0``) ``max(first, 0) < min(last, t)``.
  Factored like :func:`_counts_factored`: the ``z`` slab and ``[0, t]`` depend on the
  pixel only, the ``x`` intervals on ``delta`` only, the ``y`` intervals on ``w`` only;
  the ``(n_d, n_w, P)`` combination is one max, one min and one compare per box.
  Boxes: the two fingers, the palm and (when on) the corridor; all of them are the
  metric's open boxes (:mod:`graspjax.gripper`).
  """
  h2, f, b, d = config.height / 2, config.finger_width, config.depth_base, config.grasp_depth
  t = jnp.float32(config.occlusion_thickness)
  ax, ay, az = local[:, 0], local[:, 1], local[:, 2]
  rx, ry, rz = rays[:, 0], rays[:, 1], rays[:, 2]
  z_first, z_last = _slab_interval(az, rz, -h2, h2)  # (P,)
  z_first = jnp.where(valid, jnp.maximum(z_first, 0.0), _FAR)  # with [0, t]; invalid: empty
  z_last = jnp.minimum(z_last, t)
  dl = deltas_grid[:, None]  # (n_d, 1)
  fx_first, fx_last = _slab_interval(ax[None], rx[None], dl - b, dl + d)  # fingers' x, (n_d, P)
  px_first, px_last = _slab_interval(ax[None], rx[None], dl - (b + f), dl - b)  # palm's x
  fx_first, fx_last = jnp.maximum(fx_first, z_first), jnp.minimum(fx_last, z_last)
  px_first, px_last = jnp.maximum(px_first, z_first), jnp.minimum(px_last, z_last)
  half = widths_grid[:, None] / 2  # (n_w, 1)
  a_y, r_y = ay[None], ry[None]
  left = _slab_interval(a_y, r_y, -(half + f), -half)  # (n_w, P)
  right = _slab_interval(a_y, r_y, half, half + f)
  palm = _slab_interval(a_y, r_y, -(half + f), half + f)

  def meets(x_first, x_last, y):
    return jnp.maximum(x_first[:, None], y[0][None]) < jnp.minimum(x_last[:, None], y[1][None])

  hit = (meets(fx_first, fx_last, left) | meets(fx_first, fx_last, right)
         | meets(px_first, px_last, palm)).any(-1)  # (n_d, n_w)
  if config.corridor_length > 0:
    back = -(b + f)
    c_first, c_last = _slab_interval(ax[None], rx[None], dl + back - config.corridor_length, dl + back)
    cy = _slab_interval(ay, ry, -config.corridor_width / 2, config.corridor_width / 2)
    cz = _slab_interval(az, rz, -config.corridor_height / 2, config.corridor_height / 2)
    c_first = jnp.maximum(jnp.maximum(c_first, cy[0]), jnp.maximum(cz[0], 0.0))
    c_last = jnp.minimum(jnp.minimum(c_last, cy[1]), jnp.minimum(cz[1], t))
    corridor = (valid & (c_first < c_last)).any(-1)  # (n_d,)
    hit = hit | corridor[:, None]
  return hit


