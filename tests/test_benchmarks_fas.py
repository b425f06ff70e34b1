"""The FAS comparators of experiments/benchmarks: the numpy twin of graspjax's algorithm
and the port of the authors' released search (experiments/benchmarks/fas_numpy.py,
released_fas.py), each against an obviously-correct version."""

from __future__ import annotations

import dataclasses
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "experiments" / "benchmarks"))

import fas_numpy  # noqa: E402
import released_fas as rf  # noqa: E402
from test_fas_scenes import default_K, random_candidates, synthetic_frame  # noqa: E402

from graspjax import geometry  # noqa: E402
from graspjax.search import fas  # noqa: E402


@pytest.fixture(scope="module")
def frame():
  depth, K, info = synthetic_frame(3, (120, 160), default_K((120, 160), 150.0))
  pts, rot, _ = random_candidates(depth, K, 96, seed=4, grid_hw=(30, 40))
  return depth, K, info, pts, rot


@pytest.fixture(scope="module")
def ours(frame):
  depth, K, _, pts, rot = frame
  cfg = fas.FASConfig(window=64, max_points=1024)
  res = fas.fas_jit(jnp.asarray(depth), jnp.asarray(K), jnp.asarray(pts), jnp.asarray(rot), config=cfg)
  return cfg, jax.tree.map(np.asarray, res)


def test_numpy_twin_equals_graspjax_fas(frame, ours):
  depth, K, _, pts, rot = frame
  cfg, res = ours
  mask = np.arange(len(pts)) % 7 != 3  # some padding candidates
  res_m = jax.tree.map(np.asarray, fas.fas_jit(jnp.asarray(depth), jnp.asarray(K), jnp.asarray(pts),
                                               jnp.asarray(rot), config=cfg, mask=jnp.asarray(mask)))
  got = fas_numpy.fas_numpy(depth, K, pts, rot, cfg, mask=mask, chunk=10)
  for k in ("valid", "width", "delta", "translation", "covered"):
    np.testing.assert_array_equal(got[k], getattr(res_m, k), err_msg=k)
  assert 0 < res_m.valid.mean() < 1 and not res_m.valid[~mask].any()
  assert not res.covered.all()  # the 64 px window leaves some candidates uncovered: both agree


def test_released_code_at_our_predicate_equals_graspjax_fas(frame, ours):
  depth, K, _, pts, rot = frame
  cfg, res = ours
  search = rf.exact_predicate(cfg)
  cloud = rf.depth_cloud(depth, K)
  cropped = rf.released_search_cropped(cloud, pts, rot, search)
  full = rf.released_search(cloud, pts[:24], rot[:24], search)
  for k in ("valid", "width", "delta"):
    np.testing.assert_array_equal(full[k], cropped[k][:24], err_msg=k)
  cov = res.covered
  assert cov.mean() > 0.5
  for k in ("valid", "width", "delta"):
    np.testing.assert_array_equal(cropped[k][cov].astype(np.float32), getattr(res, k)[cov], err_msg=k)


def _loop_detect(cloud, t, R, w, s: rf.ReleasedSearch):
  """The released ModelFreeCollisionDetector's masks, one grasp and one point at a time."""
  fw, fl, d, h = s.finger_width, s.finger_length, s.grasp_depth, s.height
  appr = max(s.approach_dist, fw)
  occ = inner = 0
  for q in (cloud - t) @ R:
    x, y, z = q
    if not (-h / 2 < z < h / 2):
      continue
    outer = -(w / 2 + fw) < y < w / 2 + fw
    if d - fl < x < d and outer and (y < -w / 2 or y > w / 2):
      occ += 1  # a finger
    elif outer and d - fl - fw < x <= d - fl:
      occ += 1  # the palm
    elif outer and d - fl - fw - appr < x <= d - fl - fw:
      occ += 1  # the shifting corridor
    if d - fl < x < d and -w / 2 <= y <= w / 2:
      inner += 1
  v3 = s.voxel ** 3
  volume = 2 * h * fl * fw / v3 + h * (w + 2 * fw) * fw / v3 + h * (w + 2 * fw) * appr / v3
  return occ / (volume + 1e-6) > s.collision_thresh, inner / (h * fl * w / v3) < s.empty_thresh


def test_released_detector_matches_a_per_point_loop():
  rng = np.random.default_rng(0)
  s = rf.paper_grid()
  blob = rng.normal(size=(800, 3))
  blob = 0.015 * blob / np.linalg.norm(blob, axis=1, keepdims=True) + [0.0, 0.0, 0.5]  # a sphere
  cloud = np.concatenate([blob, rng.uniform([-0.1, -0.1, 0.4], [0.1, 0.1, 0.6], (60, 3))])
  m = 60
  t = rng.normal([0.0, 0.0, 0.5], 0.02, (m, 3))
  a = rng.normal(size=(m, 3))
  a[:, 2] = np.abs(a[:, 2]) + 0.5
  R = np.asarray(geometry.viewpoint_to_matrix(
    jnp.asarray(a, jnp.float32), jnp.asarray(rng.uniform(0, np.pi, m), jnp.float32)), np.float64)
  w = rng.choice(np.asarray(s.widths), m)
  coll, empty = rf.detect(cloud, t, R, w, dataclasses.replace(s, chunk_elements=5000))
  ref = np.array([_loop_detect(cloud, t[i], R[i], w[i], s) for i in range(m)])
  np.testing.assert_array_equal(coll, ref[:, 0])
  np.testing.assert_array_equal(empty, ref[:, 1])
  assert 0 < coll.mean() < 1 and 0 < empty.mean() < 1


def test_released_grid_shifts_along_camera_z_and_selects_shallow_then_wide():
  pts = np.array([[0.0, 0.0, 0.5]])
  R = np.eye(3)[None][:, :, [1, 0, 2]]  # approach along camera x: a camera-z shift is sideways
  t, width, delta = rf.grid_grasps(pts, R, rf.paper_grid())
  np.testing.assert_allclose(t[0] - pts[0], delta[:, None] * np.array([0, 0, 1.0]))
  feasible = np.zeros((1, len(width)), bool)
  feasible[0, (delta == 0.01) & (width == 0.05)] = True
  feasible[0, (delta == 0.0) & (width == 0.03)] = True
  feasible[0, (delta == 0.0) & (width == 0.07)] = True
  valid, k = rf.select(feasible, width, delta, rf.paper_grid())
  assert valid[0] and delta[k[0]] == 0.0 and width[k[0]] == pytest.approx(0.07)
  valid, k = rf.select(feasible, width, delta, dataclasses.replace(rf.paper_grid(), select="paper"))
  assert delta[k[0]] == pytest.approx(0.01) and width[k[0]] == pytest.approx(0.05)


def _loop_voxels(points, voxel):
  lo = points.min(0) - voxel / 2
  groups = {}
  for p in points:
    groups.setdefault(tuple(np.floor((p - lo) / voxel).astype(int)), []).append(p)
  return np.array(sorted(np.mean(g, 0).tolist() for g in groups.values()))


def test_voxel_down_sample_is_the_mean_per_voxel():
  rng = np.random.default_rng(1)
  pts = rng.uniform(-0.05, 0.05, (2000, 3))
  got = rf.voxel_down_sample(pts, 0.01)
  np.testing.assert_allclose(np.array(sorted(got.tolist())), _loop_voxels(pts, 0.01), atol=1e-12)


@pytest.mark.oracle
def test_voxel_down_sample_matches_open3d(oracle):
  rng = np.random.default_rng(2)
  pts = rng.uniform([-0.3, -0.2, 0.4], [0.3, 0.2, 0.9], (20000, 3))
  out = oracle.run(
    "import open3d as o3d\n"
    "pc = o3d.geometry.PointCloud(); pc.points = o3d.utility.Vector3dVector(inputs['pts'])\n"
    "outputs = {'down': np.asarray(pc.voxel_down_sample(0.005).points)}\n",
    pts=pts)
  ref = out["down"]
  got = rf.voxel_down_sample(pts, 0.005)
  assert len(got) == len(ref)
  key = lambda a: a[np.lexsort(a.T[::-1])]  # noqa: E731
  np.testing.assert_allclose(key(got), key(ref), atol=1e-9)
