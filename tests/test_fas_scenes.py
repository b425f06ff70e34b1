"""Synthetic depth frames and the brute-force FAS oracle (no tests here), shared by
tests/test_fas*.py, tests/test_detector*.py and experiments/benchmarks/fas.py.

Frames are ray-cast analytically (numpy, float64): a tilted, bounded table plane with
boxes, cylinders and spheres standing on it; then sensor artefacts: Gaussian noise,
rectangular holes, dropped pixels at depth edges and scattered dropouts. 0 = invalid.
"""

from __future__ import annotations

import numpy as np

from graspjax import geometry


def default_K(hw=(120, 160), f=150.0):
  h, w = hw
  return geometry.intrinsics_matrix(f, f, (w - 1) / 2 + 0.3, (h - 1) / 2 - 0.2)


def _rays(hw, K):
  h, w = hw
  v, u = np.mgrid[0:h, 0:w].astype(np.float64)
  return np.stack([(u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1], np.ones_like(u)], -1)


def _hit_box(rays, centre, axes, half):
  """Ray parameter (= depth, rays have d_z = 1) of the first hit of an oriented box."""
  o = -centre @ axes  # camera origin in box frame
  d = rays @ axes
  with np.errstate(divide="ignore", invalid="ignore"):
    t1 = (-half - o) / d
    t2 = (half - o) / d
  tmin = np.nanmax(np.minimum(t1, t2), -1)
  tmax = np.nanmin(np.maximum(t1, t2), -1)
  hit = (tmax >= tmin) & (tmin > 0)
  return np.where(hit, tmin, np.inf)


def _hit_cylinder(rays, base, axis, radius, height):
  e1 = np.cross(axis, [1.0, 0, 0])
  if np.linalg.norm(e1) < 1e-6:
    e1 = np.cross(axis, [0, 1.0, 0])
  e1 /= np.linalg.norm(e1)
  e2 = np.cross(axis, e1)
  frame = np.stack([e1, e2, axis], 1)
  o = -base @ frame
  d = rays @ frame
  a = d[..., 0] ** 2 + d[..., 1] ** 2
  b = 2 * (o[0] * d[..., 0] + o[1] * d[..., 1])
  c = o[0] ** 2 + o[1] ** 2 - radius**2
  disc = b * b - 4 * a * c
  with np.errstate(invalid="ignore", divide="ignore"):
    t_side = (-b - np.sqrt(disc)) / (2 * a)
  z_side = o[2] + t_side * d[..., 2]
  side = np.where((disc >= 0) & (t_side > 0) & (z_side >= 0) & (z_side <= height), t_side, np.inf)
  with np.errstate(divide="ignore", invalid="ignore"):
    t_cap = (height - o[2]) / d[..., 2]
  px = o[0] + t_cap * d[..., 0]
  py = o[1] + t_cap * d[..., 1]
  cap = np.where((t_cap > 0) & (px**2 + py**2 <= radius**2), t_cap, np.inf)
  return np.minimum(side, cap)


def _hit_sphere(rays, centre, radius):
  a = np.sum(rays * rays, -1)
  b = -2 * rays @ centre
  c = centre @ centre - radius**2
  disc = b * b - 4 * a * c
  with np.errstate(invalid="ignore"):
    t = (-b - np.sqrt(disc)) / (2 * a)
  return np.where((disc >= 0) & (t > 0), t, np.inf)


def synthetic_frame(seed: int, hw=(120, 160), K=None, n_objects: int = 7, artefacts: bool = True):
  """A ray-cast tabletop depth frame (metres, float32, 0 = invalid) and its K.

  Returns ``(depth (H, W) float32, K (3, 3) float32, info dict)``.
  """
  rng = np.random.default_rng(seed)
  K = default_K(hw) if K is None else np.asarray(K, np.float64)
  rays = _rays(hw, K)
  elev = np.deg2rad(rng.uniform(35, 80))  # angle between optical axis and table plane
  up = np.array([0.0, -np.cos(elev), -np.sin(elev)])  # table normal (toward the camera)
  dist = rng.uniform(0.5, 0.7)
  c0 = np.array([0.0, 0.0, dist])
  ex = np.array([1.0, 0, 0])
  ey = np.cross(up, ex)
  # table: a thin wide box so it has edges
  table_axes = np.stack([ex, ey, up], 1)
  depth = _hit_box(rays, c0 - up * 0.01, table_axes, np.array([0.3, 0.3, 0.01]))
  for _ in range(n_objects):
    off = c0 + ex * rng.uniform(-0.15, 0.15) + ey * rng.uniform(-0.15, 0.15)
    kind = rng.integers(3)
    if kind == 0:
      half = rng.uniform([0.015, 0.015, 0.02], [0.05, 0.05, 0.08])
      yaw = rng.uniform(0, np.pi)
      a1 = np.cos(yaw) * ex + np.sin(yaw) * ey
      a2 = np.cross(up, a1)
      t = _hit_box(rays, off + up * half[2], np.stack([a1, a2, up], 1), half)
    elif kind == 1:
      t = _hit_cylinder(rays, off, up, rng.uniform(0.015, 0.04), rng.uniform(0.04, 0.15))
    else:
      r = rng.uniform(0.02, 0.05)
      t = _hit_sphere(rays, off + up * r, r)
    depth = np.minimum(depth, t)
  depth = np.where(np.isfinite(depth), depth, 0.0)
  if artefacts:
    valid = depth > 0
    depth = depth + rng.normal(0, 0.0008, depth.shape) * valid
    h, w = hw
    for _ in range(4):  # rectangular holes
      y0, x0 = rng.integers(0, h - 8), rng.integers(0, w - 8)
      depth[y0:y0 + rng.integers(3, 10), x0:x0 + rng.integers(3, 14)] = 0
    # drop pixels at depth edges (as ToF/stereo sensors do), and scattered dropouts
    pad = np.pad(depth, 1, mode="edge")
    jump = np.zeros(hw, bool)
    for dy, dx in ((0, 1), (2, 1), (1, 0), (1, 2)):
      jump |= np.abs(pad[dy:dy + h, dx:dx + w] - depth) > 0.015
    depth[jump & (rng.random(hw) < 0.6)] = 0
    depth[rng.random(hw) < 0.02] = 0
    depth[~valid] = 0
  return depth.astype(np.float32), K.astype(np.float32), dict(up=up, c0=c0)


def random_candidates(depth, K, n: int, seed: int, grid_hw=(30, 40), views: int = 60,
                      angles: int = 6, arbitrary_fraction: float = 0.25):
  """Random FAS candidates at grid cells with valid (median) depth.

  Rotations: AVN classes (all 60 views incl. near-grazing ones) and a fraction of
  arbitrary rotations whose approach points into the scene. Returns float32
  ``points (n, 3)``, ``rotations (n, 3, 3)``, int ``cells (n, 2)``.
  """
  import jax.numpy as jnp

  from graspjax.search import fas

  rng = np.random.default_rng(seed)
  cz = np.asarray(fas.cell_depths(jnp.asarray(depth), grid_hw, "median"))
  centres = np.asarray(geometry.cell_centers(depth.shape, grid_hw))
  ok = np.argwhere(cz > 0)
  pick = ok[rng.integers(len(ok), size=n)]
  uv = centres[pick[:, 0], pick[:, 1]]
  z = cz[pick[:, 0], pick[:, 1]]
  pts = np.asarray(geometry.back_project(jnp.asarray(uv), jnp.asarray(z), jnp.asarray(K)))
  rot = np.asarray(geometry.class_rotations(views, angles))[rng.integers(views * angles, size=n)]
  arb = rng.random(n) < arbitrary_fraction
  a = rng.normal(size=(n, 3))
  a[:, 2] = np.abs(a[:, 2])
  r_arb = np.asarray(geometry.viewpoint_to_matrix(jnp.asarray(a, jnp.float32),
                                                  jnp.asarray(rng.uniform(0, np.pi, n), jnp.float32)))
  rot = np.where(arb[:, None, None], r_arb, rot)
  return pts.astype(np.float32), rot.astype(np.float32), pick


def brute_force_fas(depth, K, points, rotations, config):
  """Obviously-correct FAS over the FULL point cloud (numpy float64, loops over
  candidates; the metric's masks verbatim). Returns ``(valid, width, delta)`` arrays."""
  depth = np.asarray(depth, np.float64)
  K = np.asarray(K, np.float64)
  h, w = depth.shape
  v, u = np.mgrid[0:h, 0:w].astype(np.float64)
  keep = (depth > 0) & np.isfinite(depth)
  cloud = np.stack([(u - K[0, 2]) * depth / K[0, 0], (v - K[1, 2]) * depth / K[1, 1], depth], -1)[keep]
  pairs = sorted(((d, wd) for d in config.deltas for wd in config.widths), key=lambda p: (-p[0], p[1]))
  deltas = np.array([p[0] for p in pairs])[:, None]
  widths = np.array([p[1] for p in pairs])[:, None]
  h2, fw, db, gd = config.height / 2, config.finger_width, config.depth_base, config.grasp_depth
  zlim = max(h2, config.corridor_height / 2) if config.corridor_length > 0 else h2
  n = len(points)
  valid = np.zeros(n, bool)
  width = np.zeros(n)
  delta = np.zeros(n)
  for i in range(n):
    p = np.asarray(points[i], np.float64)
    R = np.asarray(rotations[i], np.float64)
    target = (cloud - p) @ R
    target = target[np.abs(target[:, 2]) < zlim]  # every box needs |z| < zlim: same answer
    x = target[None, :, 0] - deltas
    y = target[None, :, 1]
    z = target[None, :, 2]
    mask1 = (z > -h2) & (z < h2)
    mask2 = (x > -db) & (x < gd)
    mask3 = y > -(widths / 2 + fw)
    mask4 = y < -widths / 2
    mask5 = y < (widths / 2 + fw)
    mask6 = y > widths / 2
    mask7 = (x > -(db + fw)) & (x < -db)
    left = mask1 & mask2 & mask3 & mask4
    right = mask1 & mask2 & mask5 & mask6
    bottom = mask1 & mask3 & mask5 & mask7
    inner = mask1 & mask2 & ~mask4 & ~mask6
    occupied = left | right | bottom
    if config.corridor_length > 0:
      back = -(db + fw)
      occupied |= ((x > back - config.corridor_length) & (x < back)
                   & (np.abs(y) < config.corridor_width / 2) & (np.abs(z) < config.corridor_height / 2))
    feasible = ~occupied.any(1) & (inner.sum(1) >= config.n_min)
    if feasible.any() and p[2] > 0:
      k = int(np.argmax(feasible))
      valid[i], width[i], delta[i] = True, widths[k, 0], deltas[k, 0]
  return valid, width, delta
