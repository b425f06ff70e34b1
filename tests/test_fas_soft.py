"""Soft FAS: gradients against finite differences, and the hard limit as tau -> 0."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from test_fas_scenes import random_candidates, synthetic_frame

from graspjax.search import fas
from graspjax.search import soft as soft_lib

# a coarser grid than the default keeps the soft (transcendental-heavy) tests quick
CONFIG = fas.FASConfig(widths=(0.02, 0.04, 0.06, 0.08, 0.1), deltas=(-0.01, 0.0, 0.01),
                       window=48, max_points=0)


@pytest.fixture(scope="module")
def scene():
  depth, K, pts, rot = [], [], [], []
  for i in range(2):
    d, k, _ = synthetic_frame(300 + i)
    p, r, _ = random_candidates(d, k, 200, seed=400 + i)
    depth.append(d), K.append(k), pts.append(p), rot.append(r)
  return tuple(jnp.asarray(np.stack(a)) for a in (depth, K, pts, rot))


def test_soft_fas_agrees_with_hard_fas_as_tau_shrinks(scene):
  depth, K, pts, rot = scene
  hard = jax.jit(fas.fas_batched, static_argnames="config")(depth, K, pts, rot, config=CONFIG)
  hard = jax.tree.map(np.asarray, hard)
  soft_fn = jax.jit(jax.vmap(soft_lib.soft_fas, in_axes=(0, 0, 0, 0, None, None, None, None)),
                    static_argnums=4)
  widths, deltas = fas.search_order(CONFIG)
  cov = hard.covered
  assert cov.sum() >= 350 and 0.1 < hard.valid[cov].mean() < 0.9
  rates = []
  for tau, count_tau in ((3e-3, 0.5), (1e-5, 0.01)):  # the last one is kept as `soft`
    soft = jax.tree.map(np.asarray, soft_fn(depth, K, pts, rot, CONFIG, None, tau, count_tau))
    k = soft.weights.argmax(-1)
    soft_valid = soft.feasibility > 0.5
    same = (soft_valid == hard.valid) & (
      ~hard.valid | ((widths[k] == hard.width) & (deltas[k] == hard.delta)))
    rates.append(same[cov].mean())
    assert np.all(np.isfinite(soft.feasibility)) and np.all((soft.feasibility >= 0) & (soft.feasibility <= 1))
    np.testing.assert_allclose(soft.weights.sum(-1), 1, atol=1e-5)
  assert rates[1] >= 0.99, rates
  assert rates[1] > rates[0]
  # in the limit the expected width/delta are the hard ones
  both = cov & hard.valid & (soft.feasibility > 0.5)
  assert np.mean(np.abs(soft.width[both] - hard.width[both]) < 1e-3) >= 0.99


def _skew(w):
  return jnp.array([[0, -w[2], w[1]], [w[2], 0, -w[0]], [-w[1], w[0], 0]])


def test_soft_fas_gradients_match_finite_differences(scene):
  depth, K, pts, rot = (a[0] for a in scene)
  tau, count_tau = 3e-3, 0.5
  dims0 = fas.gripper_dims(CONFIG)
  zero_dims = jax.tree.map(jnp.zeros_like, dims0)

  # candidates whose feasibility is neither ~0 nor ~1 have informative gradients
  f_all = jax.jit(jax.vmap(lambda p, R: soft_lib.soft_fas_candidate(
    depth, K, p, R, CONFIG, dims0, tau, count_tau).feasibility))(pts, rot)
  picks = np.nonzero((np.asarray(f_all) > 0.05) & (np.asarray(f_all) < 0.95))[0][:3]
  assert len(picks) >= 3

  def f(x, p, R, v0, u0):
    d, dp, w, ddims = x
    Rw = jax.scipy.linalg.expm(_skew(w)) @ R
    dims = jax.tree.map(lambda a, b: a + b, dims0, ddims)
    out = soft_lib.soft_fas_candidate(d, K, p + dp, Rw, CONFIG, dims, tau, count_tau, origin=(v0, u0))
    return jnp.stack([out.feasibility, out.width * 10, out.delta * 10])

  f_jit = jax.jit(f)
  jvp_jit = jax.jit(lambda x, t, *a: jax.jvp(lambda y: f(y, *a), (x,), (t,))[1])
  rng = np.random.default_rng(0)
  x0 = (depth, jnp.zeros(3), jnp.zeros(3), zero_dims)
  zd, z3 = jnp.zeros_like(depth), jnp.zeros(3)
  checked = 0
  for i in picks:
    p, R = pts[i], rot[i]
    v0, u0, _ = fas.window_origin(p, R, K, depth.shape, CONFIG)
    args = (p, R, v0, u0)
    window = np.zeros(depth.shape, np.float32)
    window[int(v0):int(v0) + CONFIG.window, int(u0):int(u0) + CONFIG.window] = 1
    directions = {
      "depth": (jnp.asarray(rng.normal(size=depth.shape) * window * 1e-3, jnp.float32), z3, z3, zero_dims),
      "translation": (zd, jnp.asarray(rng.normal(size=3) * 1e-3, jnp.float32), z3, zero_dims),
      "rotation": (zd, z3, jnp.asarray(rng.normal(size=3) * 2e-2, jnp.float32), zero_dims),
      "gripper": (zd, z3, z3, fas.GripperDims(*(jnp.float32(x) for x in
                                                 rng.normal(size=7) * [1e-3, 1e-3, 1e-3, 1e-3, 0, 0, 0]))),
    }
    for name, tangent in directions.items():
      jvp = np.asarray(jvp_jit(x0, tangent, *args))
      h = 0.05  # step along the (already small) direction
      plus = f_jit(jax.tree.map(lambda a, t: a + h * t, x0, tangent), *args)
      minus = f_jit(jax.tree.map(lambda a, t: a - h * t, x0, tangent), *args)
      fd = np.asarray((plus - minus) / (2 * h))
      np.testing.assert_allclose(jvp, fd, rtol=0.05, atol=2e-3, err_msg=name)
      checked += np.abs(jvp[0]) > 1e-2
  assert checked >= 6  # most derivatives were non-trivial


def test_soft_select_is_first_feasible_in_the_hard_limit():
  f = jnp.array([0.0, 1.0, 1.0, 0.0])
  w, feas = soft_lib.soft_select(jnp.log(jnp.clip(f, 1e-30, 1.0)))
  np.testing.assert_allclose(np.asarray(w), [0, 1, 0, 0], atol=1e-5)
  assert float(feas) == pytest.approx(1.0, abs=1e-5)
  w, feas = soft_lib.soft_select(jnp.log(jnp.array([0.5, 0.5])))
  np.testing.assert_allclose(np.asarray(w), [2 / 3, 1 / 3], rtol=1e-5)
  assert float(feas) == pytest.approx(0.75, rel=1e-5)


@pytest.mark.parametrize("thickness", [pytest.param(t, marks=pytest.mark.slow) for t in (0.02, float("inf"))])
def test_soft_occlusion_agrees_with_hard_occlusion_as_tau_shrinks(scene, thickness):
  """The soft FAS with occlusion (each pixel's occluded segment in the finger / palm
  boxes) tends to the hard occlusion-aware FAS, and occlusion changes many choices."""
  depth, K, pts, rot = scene
  if np.isfinite(thickness):  # (with t = inf only ~4% stay feasible: the slow run takes all 400)
    pts, rot = pts[:, :120], rot[:, :120]
  cfg = dataclasses.replace(CONFIG, occlusion_thickness=thickness)
  hard_fn = jax.jit(fas.fas_batched, static_argnames="config")
  hard = jax.tree.map(np.asarray, hard_fn(depth, K, pts, rot, config=cfg))
  plain = jax.tree.map(np.asarray, hard_fn(depth, K, pts, rot, config=CONFIG))
  soft_fn = jax.jit(jax.vmap(soft_lib.soft_fas, in_axes=(0, 0, 0, 0, None, None, None, None)), static_argnums=4)
  soft = jax.tree.map(np.asarray, soft_fn(depth, K, pts, rot, cfg, None, 1e-5, 0.01))
  widths, deltas = fas.search_order(cfg)
  cov = hard.covered & plain.covered
  changed = (hard.valid != plain.valid) | (hard.width != plain.width) | (hard.delta != plain.delta)
  assert changed[cov].mean() > 0.05 and hard.valid[cov].sum() >= 10
  k = soft.weights.argmax(-1)
  same = ((soft.feasibility > 0.5) == hard.valid) & (
    ~hard.valid | ((widths[k] == hard.width) & (deltas[k] == hard.delta)))
  assert same[cov].mean() >= 0.99, same[cov].mean()


def test_soft_occlusion_gradients_match_finite_differences(scene):
  """d(feasibility, width, delta) w.r.t. depth, pose and gripper dimensions with
  occlusion on (t = 2 cm), against central differences."""
  depth, K, pts, rot = (a[0] for a in scene)
  pts, rot = pts[:80], rot[:80]
  cfg = dataclasses.replace(CONFIG, occlusion_thickness=0.02)
  tau, count_tau = 3e-3, 0.5
  dims0 = fas.gripper_dims(cfg)
  f_all = jax.jit(jax.vmap(lambda p, R: soft_lib.soft_fas_candidate(
    depth, K, p, R, cfg, dims0, tau, count_tau).feasibility))(pts, rot)
  picks = np.nonzero((np.asarray(f_all) > 0.05) & (np.asarray(f_all) < 0.95))[0][:2]
  assert len(picks) >= 2

  def f(x, p, R, v0, u0):
    d, dp, w, ddims = x
    Rw = jax.scipy.linalg.expm(_skew(w)) @ R
    dims = jax.tree.map(lambda a, b: a + b, dims0, ddims)
    out = soft_lib.soft_fas_candidate(d, K, p + dp, Rw, cfg, dims, tau, count_tau, origin=(v0, u0))
    return jnp.stack([out.feasibility, out.width * 10, out.delta * 10])

  f_jit = jax.jit(f)
  jvp_jit = jax.jit(lambda x, t, *a: jax.jvp(lambda y: f(y, *a), (x,), (t,))[1])
  zero_dims = jax.tree.map(jnp.zeros_like, dims0)
  rng = np.random.default_rng(1)
  x0 = (depth, jnp.zeros(3), jnp.zeros(3), zero_dims)
  zd, z3 = jnp.zeros_like(depth), jnp.zeros(3)
  checked = 0
  for i in picks:
    p, R = pts[i], rot[i]
    v0, u0, _ = fas.window_origin(p, R, K, depth.shape, cfg)
    window = np.zeros(depth.shape, np.float32)
    window[int(v0):int(v0) + cfg.window, int(u0):int(u0) + cfg.window] = 1
    directions = {
      "depth": (jnp.asarray(rng.normal(size=depth.shape) * window * 1e-3, jnp.float32), z3, z3, zero_dims),
      "translation": (zd, jnp.asarray(rng.normal(size=3) * 1e-3, jnp.float32), z3, zero_dims),
      "rotation": (zd, z3, jnp.asarray(rng.normal(size=3) * 2e-2, jnp.float32), zero_dims),
      "gripper": (zd, z3, z3, fas.GripperDims(*(jnp.float32(x) for x in
                                                 rng.normal(size=7) * [1e-3, 1e-3, 1e-3, 1e-3, 0, 0, 0]))),
    }
    for name, tangent in directions.items():
      jvp = np.asarray(jvp_jit(x0, tangent, p, R, v0, u0))
      h = 0.05
      plus = f_jit(jax.tree.map(lambda a, t: a + h * t, x0, tangent), p, R, v0, u0)
      minus = f_jit(jax.tree.map(lambda a, t: a - h * t, x0, tangent), p, R, v0, u0)
      np.testing.assert_allclose(jvp, np.asarray((plus - minus) / (2 * h)), rtol=0.05, atol=2e-3,
                                 err_msg=name)
      checked += np.abs(jvp[0]) > 1e-2
  assert checked >= 4
