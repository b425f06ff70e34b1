"""graspjax's FAS algorithm written in vectorised numpy: the comparator a numpy user would
write for the same search (window, compaction, factored counts), not an oracle.

Same steps, same float32 arithmetic and the same results as :func:`graspjax.search.fas.fas`
(checked field by field in experiments/benchmarks/fas.py ``--compare`` and
tests/test_benchmarks_fas.py):

1. back-project the depth image once (``point_image``);
2. per candidate, the window that contains the projection of the gripper's whole search
   volume (``window_origin``: the bounding rectangle of the 8 projected corners of the
   search box; ``covered`` False when it does not fit);
3. the window's points in the gripper frame at ``delta = 0``, compacted: the points
   inside the search box go, in pixel order, to the front of a ``max_points`` buffer
   (``covered`` False when there are more);
4. factored counts: per box an ``x`` interval that depends only on ``delta`` times a
   ``|y|`` interval that depends only on the width, so all ``(delta, width)`` counts are
   one 0/1 matmul per candidate;
5. the first feasible ``(w, delta)`` in priority order (deepest, then narrowest).

Candidates are processed ``chunk`` at a time, each step vectorised over the chunk.
Only the static helpers of graspjax.search.fas (the grid order, the search box, the window
size) are imported; no JAX runs here.
"""

from __future__ import annotations

import numpy as np

from graspjax.search import fas as fas_lib

F32 = np.float32


def point_image(depth, K):
  """``(channels (3, H, W), valid (H, W))`` as :func:`graspjax.search.fas.point_image`."""
  depth = np.asarray(depth, F32)
  K = np.asarray(K, F32)
  h, w = depth.shape
  v, u = np.meshgrid(np.arange(h, dtype=F32), np.arange(w, dtype=F32), indexing="ij")
  valid = (depth > 0) & np.isfinite(depth)
  x = (u - K[0, 2]) * depth / K[0, 0]
  y = (v - K[1, 2]) * depth / K[1, 1]
  pts = np.stack([x, y, depth], 0)
  return np.where(valid[None], pts, F32(0)), valid


def _corners(lo, hi):
  lo, hi = np.asarray(lo, F32), np.asarray(hi, F32)
  sel = np.array(np.meshgrid([0, 1], [0, 1], [0, 1], indexing="ij")).reshape(3, 8).T.astype(F32)
  return lo + sel * (hi - lo)  # (8, 3)


def window_origin(points, rotations, K, image_hw, config):
  """Vectorised :func:`graspjax.search.fas.window_origin`: int ``v0 (N,)``, ``u0 (N,)`` and
  bool ``covered (N,)`` for ``points (N, 3)``, ``rotations (N, 3, 3)``."""
  h, w = image_hw
  win_h, win_w = fas_lib.window_shape(config, image_hw)
  lo, hi = fas_lib.search_box(config)
  c8 = _corners(lo, hi)
  # corners (N, 8, 3) = p + c8 @ R^T, the K = 3 sums written out in order
  corners = points[:, None, :] + (c8[None, :, 0:1] * rotations[:, None, :, 0]
                                  + c8[None, :, 1:2] * rotations[:, None, :, 1]
                                  + c8[None, :, 2:3] * rotations[:, None, :, 2])
  cz = corners[..., 2]
  in_front = np.all(cz > F32(1e-4), 1)
  z = np.where(cz > F32(1e-4), cz, F32(1))
  K = np.asarray(K, F32)
  u = K[0, 0] * corners[..., 0] / z + K[0, 2]
  v = K[1, 1] * corners[..., 1] / z + K[1, 2]
  margin = F32(0.01)

  def axis(c, n, win):
    cmin, cmax = c.min(1), c.max(1)
    lo_px = np.clip(np.floor(cmin - margin), 0, n - 1)
    hi_px = np.clip(np.ceil(cmax + margin), 0, n - 1)
    span = hi_px - lo_px + 1
    start = np.clip(lo_px - np.floor((win - span) / 2), 0, n - win)
    empty = (cmax + margin < 0) | (cmin - margin > n - 1)
    return start.astype(np.int64), (span <= win) | empty

  u0, ok_u = axis(u, w, win_w)
  v0, ok_v = axis(v, h, win_h)
  return v0, u0, in_front & ok_u & ok_v


def gripper_frame_windows(channels, valid, v0, u0, points, rotations, window_hw):
  """The windows' points in the gripper frame: ``local (C, P, 3)``, ``valid (C, P)``."""
  rows, cols = window_hw
  rr = v0[:, None] + np.arange(rows)[None]  # (C, rows)
  cc = u0[:, None] + np.arange(cols)[None]
  c = channels[:, rr[:, :, None], cc[:, None, :]].reshape(3, len(v0), -1)  # (3, C, P)
  ok = valid[rr[:, :, None], cc[:, None, :]].reshape(len(v0), -1)
  d = [c[i] - points[:, i:i + 1] for i in range(3)]
  local = np.stack([d[0] * rotations[:, 0, j:j + 1] + d[1] * rotations[:, 1, j:j + 1]
                    + d[2] * rotations[:, 2, j:j + 1] for j in range(3)], -1)
  return local, ok


def compact(local, valid, config):
  """The points inside the search box (+0.1 mm) to the front of a ``max_points`` buffer.

  Returns ``(buffer (C, M', 3), valid (C, M'), fits (C,))``; numpy needs no static
  shape, so the buffer is only as long as the chunk's largest count: ``M' = min(M,
  max count)`` (rows past a candidate's count are invalid either way)."""
  lo, hi = fas_lib.search_box(config)
  lo, hi = np.asarray(lo - 1e-4, F32), np.asarray(hi + 1e-4, F32)
  inside = valid & np.all((local >= lo) & (local <= hi), -1)
  rank = np.cumsum(inside, 1, dtype=np.int32) - 1
  count = rank[:, -1] + 1
  m = max(1, min(config.max_points, int(count.max())))
  ci, pi = np.nonzero(inside & (rank < m))
  buf = np.zeros((local.shape[0], m, 3), F32)
  buf[ci, rank[ci, pi]] = local[ci, pi]
  return buf, np.arange(m)[None, :] < count[:, None], count <= config.max_points


def factored_feasible(local, valid, config):
  """``(C, n_d, n_w)`` feasibility over the sorted unique deltas x widths
  (graspjax.search.fas._check_factored, vectorised over candidates)."""
  uw, ud, _ = fas_lib._grid_axes(config)
  f, b = config.finger_width, config.depth_base
  x = local[:, None, :, 0] - ud[None, :, None]  # (C, n_d, P)
  z = local[..., 2]
  ay = np.abs(local[..., 1])
  in_z = (z > -config.height / 2) & (z < config.height / 2) & valid  # (C, P)
  fingers_x = in_z[:, None] & (x > -b) & (x < config.grasp_depth)
  palm_x = in_z[:, None] & (x > -(b + f)) & (x < -b)
  width = uw[None, None, :]  # (1, 1, n_w)
  palm_y = ay[..., None] < width / 2 + f  # (C, P, n_w)
  inner_y = ay[..., None] <= width / 2
  n_d, n_w = len(ud), len(uw)
  rows = np.concatenate([fingers_x, fingers_x | palm_x], 1).astype(F32)  # (C, 2 n_d, P)
  cols = np.concatenate([inner_y, palm_y], 2).astype(F32)  # (C, P, 2 n_w)
  counts = np.matmul(rows, cols)  # exact integers in float32 (P < 2^24)
  n_inner = counts[:, :n_d, :n_w]
  n_collision = counts[:, n_d:, n_w:] - n_inner
  return (n_collision == 0) & (n_inner >= config.n_min)


def fas_numpy(depth, K, points, rotations, config, mask=None, chunk: int = 64):
  """graspjax's hard FAS in numpy for ``N`` candidates of one image.

  Args:
    depth: ``(H, W)`` m; K ``(3, 3)``; points ``(N, 3)``; rotations ``(N, 3, 3)``;
    config: graspjax.search.fas.FASConfig (method and chunk are ignored: always factored;
      ``max_points > 0`` and no corridor are required); mask ``(N,)`` bool.
    chunk: candidates per vectorised step.

  Returns: dict with ``valid``, ``width``, ``delta``, ``translation (N, 3)``, ``covered``
  as :class:`graspjax.search.fas.FASResult`'s fields (float32).
  """
  if config.corridor_length > 0 or config.max_points <= 0:
    raise ValueError("fas_numpy: needs FASConfig.corridor_length == 0 and max_points > 0")
  points = np.asarray(points, F32)
  rotations = np.asarray(rotations, F32)
  n = len(points)
  mask = np.ones(n, bool) if mask is None else np.asarray(mask, bool)
  channels, valid_image = point_image(depth, K)
  hw = valid_image.shape
  widths, deltas = fas_lib.search_order(config)
  _, _, flat = fas_lib._grid_axes(config)
  out_valid = np.zeros(n, bool)
  out_k = np.zeros(n, np.int64)
  out_cov = np.zeros(n, bool)
  for s in range(0, n, chunk):
    p, r = points[s:s + chunk], rotations[s:s + chunk]
    v0, u0, covered = window_origin(p, r, K, hw, config)
    local, ok = gripper_frame_windows(channels, valid_image, v0, u0, p, r, fas_lib.window_shape(config, hw))
    buf, bvalid, fits = compact(local, ok, config)
    covered = covered & fits
    feasible = factored_feasible(buf, bvalid, config).reshape(len(p), -1)[:, flat]  # priority order
    out_valid[s:s + chunk] = mask[s:s + chunk] & covered & (p[:, 2] > 0) & feasible.any(1)
    out_k[s:s + chunk] = np.argmax(feasible, 1)
    out_cov[s:s + chunk] = covered
  width = np.where(out_valid, widths[out_k], F32(0))
  delta = np.where(out_valid, deltas[out_k], F32(0))
  # p + delta * a with one rounding, as XLA's fused multiply-add gives it
  translation = (points.astype(np.float64) + delta[:, None].astype(np.float64)
                 * rotations[:, :, 0].astype(np.float64)).astype(F32)
  return {"valid": out_valid, "width": width, "delta": delta, "translation": translation,
          "covered": out_cov}
