"""Occlusion-aware FAS (FASConfig.occlusion_thickness) against a brute-force voxel
reference, on a scene with a known occluder and on ray-cast tabletop frames.

The reference voxelises the occupied volume of each candidate's neighbourhood from the
depth image in numpy (float64): every valid pixel's ray is sampled from its observed
depth z to z + t every 0.5 mm, the samples are binned into 1 mm voxels of a grid aligned
with the gripper, and a box collides when one of its voxels (a voxel centre inside it)
is occupied. Voxels blur by at most eps (half a sample step along the ray plus half a
voxel diagonal), so the reference with the boxes shrunk by eps can only under-report
and with the boxes grown by eps only over-report: the exact per-pixel test must lie
between the two, and equal them wherever they agree.
"""

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from test_fas_scenes import default_K, random_candidates, synthetic_frame

from graspjax import config as config_lib
from graspjax.search import detector, fas
from graspjax.search import occlusion as occlusion_lib
from graspjax.search import soft as soft_lib

THICKNESSES = (0.01, 0.02, 0.04, math.inf)
VOXEL = 1e-3  # m
STEP = 5e-4  # m of depth between samples along a ray


# ------------------------------------------------------------------ reference


def _rays(hw, K):
  v, u = np.mgrid[0:hw[0], 0:hw[1]].astype(np.float64)
  return np.stack([(u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1], np.ones(hw)], -1)


def _box_bounds(config, w, d):
  """The metric's occupied boxes (fingers, palm) at (w, delta = d), gripper frame."""
  b, f, gd, h2 = config.depth_base, config.finger_width, config.grasp_depth, config.height / 2
  return [
    (np.array([d - b, -(w / 2 + f), -h2]), np.array([d + gd, -w / 2, h2])),  # left finger
    (np.array([d - b, w / 2, -h2]), np.array([d + gd, w / 2 + f, h2])),  # right finger
    (np.array([d - b - f, -(w / 2 + f), -h2]), np.array([d - b, w / 2 + f, h2])),  # palm
  ]


def voxel_reference(depth, K, point, rotation, config, thickness):
  """Brute-force collision bracket of one candidate over the configs of
  ``fas.search_order(config)``: ``(lower (K,), upper (K,), n_inner (K,))``."""
  depth = np.asarray(depth, np.float64)
  K = np.asarray(K, np.float64)
  p, R = np.asarray(point, np.float64), np.asarray(rotation, np.float64)
  widths, deltas = fas.search_order(config)
  lo, hi = fas.search_box(config)
  r_all = _rays(depth.shape, K)
  ok = (depth > 0) & np.isfinite(depth)
  rays, z_obs = r_all[ok], depth[ok]
  eps = STEP * np.linalg.norm(rays, axis=1).max() / 2 + math.sqrt(3) * VOXEL / 2 + 2e-5
  radius = np.abs(np.stack([lo, hi])).max(0)
  radius = float(np.linalg.norm(radius)) + 2 * eps
  # where each ray is within `radius` of p (ray-sphere), clipped to [z_obs, z_obs + t]
  a = np.sum(rays * rays, 1)
  bq = -2 * rays @ p
  c = p @ p - radius**2
  disc = bq * bq - 4 * a * c
  near = disc > 0
  root = np.sqrt(np.where(near, disc, 0))
  z_lo = np.maximum(z_obs, (-bq - root) / (2 * a))
  z_hi = np.minimum(z_obs + thickness, (-bq + root) / (2 * a))
  keep = near & (z_lo <= z_hi)
  rays, z_lo, z_hi = rays[keep], z_lo[keep], z_hi[keep]
  n = np.floor((z_hi - z_lo) / STEP).astype(int) + 2  # samples, both ends included
  idx = np.repeat(np.arange(len(n)), n)
  k = np.arange(n.sum()) - np.repeat(np.cumsum(n) - n, n)
  z = np.minimum(z_lo[idx] + k * STEP, z_hi[idx])
  local = (z[:, None] * rays[idx] - p) @ R
  occupied = np.unique(np.floor(local / VOXEL).astype(np.int64), axis=0)
  centres = (occupied + 0.5) * VOXEL  # the occupied voxels, gripper frame
  # the observed points (for the grasp-space count): the metric's inner mask verbatim
  q = (depth[ok][:, None] * r_all[ok] - p) @ R
  lower, upper, n_inner = [], [], []
  for w, d in zip(widths.astype(np.float64), deltas.astype(np.float64)):
    lo_hit = hi_hit = False
    for blo, bhi in _box_bounds(config, w, d):
      lo_hit |= bool(np.any(np.all((centres > blo + eps) & (centres < bhi - eps), 1)))
      hi_hit |= bool(np.any(np.all((centres > blo - eps) & (centres < bhi + eps), 1)))
    lower.append(lo_hit), upper.append(hi_hit)
    x, y, zz = q[:, 0] - d, q[:, 1], q[:, 2]
    inner = ((zz > -config.height / 2) & (zz < config.height / 2) & (x > -config.depth_base)
             & (x < config.grasp_depth) & ~(y < -w / 2) & ~(y > w / 2))
    n_inner.append(int(inner.sum()))
  return np.array(lower), np.array(upper), np.array(n_inner)


# ----------------------------------------------------------------- known occluder


def _block_scene():
  """A wall at 0.6 m and, in front of it, the 3.5 x 6 cm face of a block at 0.505 m;
  a candidate 2 mm in front of the face at its left edge, approaching along the face
  (camera +x) and closing along the camera's z axis: one finger passes in front of the
  face, the other BEHIND it, where the block really is but no depth point lies."""
  hw = (96, 96)
  K = default_K(hw, f=200.0)
  v, u = np.mgrid[0:hw[0], 0:hw[1]].astype(np.float64)
  x, y = (u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1]
  face = 0.505
  depth = np.full(hw, 0.60)
  depth[(np.abs(x * face) < 0.0175) & (np.abs(y * face) < 0.03)] = face
  p = np.array([[-0.02, 0.0, face - 0.002]], np.float32)
  R = np.stack([[1, 0, 0], [0, 0, 1], [0, -1, 0]], 1).astype(np.float32)[None]  # [approach, closing, height]
  return depth.astype(np.float32), K, p, R


@pytest.mark.slow  # the default run keeps the voxel-reference twins
def test_hidden_finger_behind_a_known_occluder():
  """The finger behind the face spans depth (p_z + w/2, p_z + w/2 + f) with p_z = face -
  2 mm: it meets the occupied volume [face, face + t] iff w/2 < t + 2 mm, so the search
  must open to the smallest grid width with w/2 >= t + 2 mm, and with t = inf no width
  is free. Plain FAS (off) takes the narrowest width, 1 cm, through the hidden block.
  The 'grid' method chooses the same, and the soft FAS at a small temperature finds
  nothing feasible with t = inf."""
  depth, K, p, R = _block_scene()
  args = tuple(jnp.asarray(a) for a in (depth, K, p, R))
  soft_fn = jax.jit(soft_lib.soft_fas, static_argnums=4)
  widths, deltas = fas.search_order(fas.FASConfig())
  expected = {0.0: 0.01, 0.01: 0.03, 0.02: 0.05, 0.04: 0.09, math.inf: None}
  for t, width in expected.items():
    cfg = fas.FASConfig(window=96, occlusion_thickness=t)
    grid = jax.tree.map(np.asarray, fas.search_grid_jit(*args, cfg))
    assert grid.covered[0]
    chosen = [(grid.feasible[0].any(), widths[grid.feasible[0].argmax()], deltas[grid.feasible[0].argmax()])]
    if t == 0.02:  # the whole search, both methods
      for c in (cfg, dataclasses.replace(cfg, method="grid")):
        out = jax.tree.map(np.asarray, fas.fas_jit(*args, c))
        chosen.append((out.valid[0], out.width[0], out.delta[0]))
    for valid, w, d in chosen:
      if width is None:
        assert not valid, t
      else:
        assert valid and w == pytest.approx(width, rel=1e-6) and d == pytest.approx(0.02, rel=1e-6), (t, w, d)
    ref_lo, ref_hi, n_inner = voxel_reference(depth, K, p[0], R[0], cfg, t)
    assert np.all(ref_lo <= grid.collides[0]) and np.all(grid.collides[0] <= ref_hi), t
    assert np.mean(ref_lo == ref_hi) >= 0.9
    np.testing.assert_array_equal(grid.n_inner[0], n_inner)
    if t == math.inf:  # (finite t: tests/test_fas_soft.py)
      soft = soft_fn(*args, cfg, None, 1e-5, 0.01)
      assert float(soft.feasibility[0]) < 1e-3


# ------------------------------------------------------------ tabletop frames

GRID = dict(widths=(0.02, 0.04, 0.06, 0.08), deltas=(-0.01, 0.0, 0.01))


@pytest.fixture(scope="module")
def tabletop():
  hw = (90, 120)
  frames = []
  for i in range(2):
    depth, K, _ = synthetic_frame(900 + i, hw, default_K(hw, f=110.0))
    pts, rot, _ = random_candidates(depth, K, 14, seed=910 + i, grid_hw=(15, 20))
    frames.append((depth, K, pts, rot))
  return frames


@pytest.mark.parametrize("thickness", THICKNESSES)
def test_occlusion_matches_the_voxel_reference(tabletop, thickness):
  """Every (candidate, w, delta) collision verdict lies inside the voxel bracket, the
  bracket decides most of them, the occluded volume adds collisions the observed points
  alone do not, and where the bracket decides every configuration of a candidate the
  first feasible configuration (the one FAS keeps) is the reference's."""
  cfg = fas.FASConfig(window=120, max_points=2048, occlusion_thickness=thickness, **GRID)
  plain = dataclasses.replace(cfg, occlusion_thickness=0.0)
  decided = total = added = chosen = 0
  for depth, K, pts, rot in tabletop:
    args = (jnp.asarray(depth), jnp.asarray(K), jnp.asarray(pts), jnp.asarray(rot))
    grid = jax.tree.map(np.asarray, fas.search_grid_jit(*args, cfg))
    base = jax.tree.map(np.asarray, fas.search_grid_jit(*args, plain))
    assert grid.covered.all()
    assert np.all(base.collides <= grid.collides)  # more thickness only adds collisions
    added += int((grid.collides & ~base.collides).sum())
    for j in range(len(pts)):
      lo, hi, n_inner = voxel_reference(depth, K, pts[j], rot[j], cfg, thickness)
      c = grid.collides[j]
      assert np.all(lo <= c) and np.all(c <= hi), (j, lo.astype(int), c.astype(int), hi.astype(int))
      np.testing.assert_array_equal(grid.n_inner[j], n_inner)
      decided += int((lo == hi).sum())
      total += len(lo)
      if np.all(lo == hi):  # FAS keeps the first feasible configuration: the same one
        feasible = ~lo & (n_inner >= cfg.n_min)
        assert feasible.any() == grid.feasible[j].any()
        assert np.argmax(feasible) == np.argmax(grid.feasible[j])
        chosen += 1
  assert decided >= 0.85 * total, (decided, total)
  assert chosen >= 10 and added >= 5, (chosen, added)


def test_thin_occlusion_is_the_plain_search_and_feasibility_shrinks_with_thickness(tabletop):
  """t -> 0 is the plain search (a segment of length 1e-7 m is its observed point), and
  every configuration feasible at some t is feasible at every smaller t."""
  base = fas.FASConfig(window=120, max_points=2048, **GRID)  # the configs of the test above
  for depth, K, pts, rot in tabletop:
    args = (jnp.asarray(depth), jnp.asarray(K), jnp.asarray(pts), jnp.asarray(rot))
    feasible = [np.asarray(fas.search_grid_jit(*args, dataclasses.replace(base, occlusion_thickness=t)).feasible)
                for t in (0.0, 1e-7) + THICKNESSES]
    np.testing.assert_array_equal(feasible[0], feasible[1])
    for a, b in zip(feasible[1:], feasible[2:]):
      assert np.all(b <= a)
    assert feasible[0].sum() > feasible[-1].sum() > 0


def test_occlusion_is_a_config_field_with_checks():
  cfg = config_lib.apply_overrides(detector.DetectorConfig(), ["fas.occlusion_thickness=0.02"])
  assert cfg.fas.occlusion_thickness == 0.02
  cfg = config_lib.apply_overrides(detector.DetectorConfig(), ["fas.occlusion_thickness=Infinity"])
  assert cfg.fas.occlusion_thickness == math.inf
  assert config_lib.from_json(detector.DetectorConfig, config_lib.to_json(cfg)) == cfg
  assert fas.FASConfig().occlusion_thickness == 0.0 and detector.PAPER_FAS == fas.FASConfig()
  # the detector's default: the paper's grid with t = 4 cm (docs/method.md, the book's defaults)
  assert detector.DetectorConfig().fas == dataclasses.replace(fas.FASConfig(), occlusion_thickness=0.04)
  for bad in (-0.01, math.nan):
    with pytest.raises(ValueError, match="occlusion_thickness"):
      fas.FASConfig(occlusion_thickness=bad)


def test_segment_interval_matches_sampling():
  """The open interval of s inside a box, against dense sampling of the segment."""
  rng = np.random.default_rng(5)
  lo, hi = np.array([-0.02, -0.03, -0.01]), np.array([0.02, 0.01, 0.01])
  start = rng.uniform(-0.05, 0.05, (400, 3))
  direction = rng.normal(size=(400, 3))
  direction[np.arange(50), rng.integers(3, size=50)] = 0.0  # parallel to a slab
  first, last = (np.asarray(a, np.float64) for a in occlusion_lib.segment_interval(
    jnp.asarray(start, jnp.float32), jnp.asarray(direction, jnp.float32), jnp.asarray(lo, jnp.float32),
    jnp.asarray(hi, jnp.float32)))
  s = np.linspace(-0.2, 0.2, 4001)
  pts = start[:, None] + s[None, :, None] * direction[:, None]
  inside = np.all((pts > lo) & (pts < hi), -1)
  away = np.minimum(np.abs(s[None] - first[:, None]), np.abs(s[None] - last[:, None])) > 1e-4
  want = (s[None] > first[:, None]) & (s[None] < last[:, None])
  np.testing.assert_array_equal(inside[away], want[away])
  assert inside.any(1).sum() > 50 and (~inside.any(1)).sum() > 50
