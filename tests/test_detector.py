"""Detector: AVH decoding against a loop, and end-to-end properties on synthetic frames."""

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from test_fas_scenes import brute_force_fas, synthetic_frame

from graspjax import geometry
from graspjax.search import detector, fas

V, A = 10, 3
GRID = (30, 40)
CONFIG = detector.DetectorConfig(num_views=V, num_angles=A, top_k=2, top_n=120, tie_break=0.0,
                                 fas=fas.FASConfig(window=64, max_points=768))


def _loop_decode(depth, avh, config):
  cz = np.asarray(fas.cell_depths(jnp.asarray(depth), avh.shape[:2], config.fas.cell_depth))
  items = []
  for gy in range(avh.shape[0]):
    for gx in range(avh.shape[1]):
      if cz[gy, gx] <= 0:
        continue
      order = np.argsort(-avh[gy, gx], kind="stable")[: config.top_k]
      items += [(avh[gy, gx, c], gy, gx, c) for c in order if avh[gy, gx, c] >= config.min_score]
  items.sort(key=lambda t: -t[0])
  return items[: config.top_n], cz


@pytest.fixture(scope="module")
def frame():
  depth, K, _ = synthetic_frame(500)
  return depth, K


def test_decode_matches_a_loop(frame):
  depth, K = frame
  rng = np.random.default_rng(0)
  avh = rng.random(GRID + (V * A,)).astype(np.float32)
  for config in (CONFIG, dataclasses.replace(CONFIG, min_score=0.9, top_n=3000)):
    got = jax.tree.map(np.asarray, jax.jit(detector.decode, static_argnames="config")(
      jnp.asarray(depth), jnp.asarray(K), jnp.asarray(avh), config=config))
    ref, cz = _loop_decode(depth, avh, config)
    m = len(ref)
    assert got["mask"].sum() == m
    np.testing.assert_array_equal(got["score"][:m], np.array([r[0] for r in ref], np.float32))
    assert {(int(a), int(b), int(c)) for a, b, c in zip(got["cell"][:m, 0], got["cell"][:m, 1], got["cls"][:m])} \
      == {(r[1], r[2], r[3]) for r in ref}
    # candidates: cell centre at the cell depth, the class's anchor rotation
    centres = np.asarray(geometry.cell_centers(depth.shape, GRID))
    uv = centres[got["cell"][:m, 0], got["cell"][:m, 1]]
    z = cz[got["cell"][:m, 0], got["cell"][:m, 1]]
    np.testing.assert_allclose(got["point"][:m, 2], z, rtol=1e-6)
    np.testing.assert_allclose(np.asarray(geometry.project(jnp.asarray(got["point"][:m]), K)), uv, atol=1e-3)
    rots = np.asarray(geometry.class_rotations(V, A))
    np.testing.assert_allclose(got["rotation"][:m], rots[got["cls"][:m]], atol=1e-6)
    assert not got["mask"][m:].any()


def _pairwise_close(t, r, trans=0.03, rot=math.radians(30)):
  d = np.linalg.norm(t[:, None] - t[None], axis=-1)
  tr = np.einsum("aij,bij->ab", r, r)
  ang = np.arccos(np.clip((tr - 1) / 2, -1, 1))
  close = (d < trans) & (ang < rot)
  np.fill_diagonal(close, False)
  return close


def test_detect_end_to_end(frame):
  depth, K = frame
  rng = np.random.default_rng(1)
  avh = rng.random(GRID + (V * A,)).astype(np.float32)
  d2 = np.stack([depth, depth[:, ::-1]])  # batch of two images
  k2 = np.stack([K, K])
  a2 = np.stack([avh, avh])
  g = detector.detect(jnp.asarray(d2), jnp.asarray(k2), jnp.asarray(a2), CONFIG)
  arrays = detector.to_arrays(g)
  assert len(arrays) == 2 and all(a.shape[1] == 17 and len(a) > 5 for a in arrays)
  for a, dep in zip(arrays, d2):
    assert np.all(np.diff(a[:, 0]) <= 0)  # sorted by score
    rot = a[:, 4:13].reshape(-1, 3, 3)
    assert not _pairwise_close(a[:, 13:16], rot).any()  # NMS left no close pair
    np.testing.assert_allclose(a[:, 2], 0.02) and np.testing.assert_allclose(a[:, 3], 0.02)
    assert np.all(a[:, 16] == -1)
    # every output grasp is feasible for the brute-force FAS at its own (w, delta=0)
    single = dataclasses.replace(CONFIG.fas, deltas=(0.0,))
    for row in a:
      ok, _, _ = brute_force_fas(dep, K, row[None, 13:16], rot[:1] * 0 + row[4:13].reshape(1, 3, 3),
                                 dataclasses.replace(single, widths=(float(row[1]),)))
      assert ok[0]
  # without NMS there are at least as many grasps, and the NMS set is a subset
  g_all = detector.to_arrays(detector.detect(jnp.asarray(d2[:1]), jnp.asarray(k2[:1]), jnp.asarray(a2[:1]),
                                             dataclasses.replace(CONFIG, nms=False)))[0]
  assert len(g_all) >= len(arrays[0])
  kept = {tuple(np.round(r[13:16], 6)) + (round(float(r[1]), 4),) for r in g_all}
  assert all(tuple(np.round(r[13:16], 6)) + (round(float(r[1]), 4),) in kept for r in arrays[0])


def test_random_source_ignores_the_avh_and_follows_the_key(frame):
  depth, K = frame
  cfg = dataclasses.replace(CONFIG, source="random")
  args = (jnp.asarray(depth[None]), jnp.asarray(K[None]))
  a = detector.to_arrays(detector.detect(*args, jnp.zeros((1,) + GRID + (V * A,)), cfg, jax.random.key(1)))[0]
  b = detector.to_arrays(detector.detect(*args, jnp.ones((1,) + GRID + (V * A,)), cfg, jax.random.key(1)))[0]
  c = detector.to_arrays(detector.detect(*args, jnp.ones((1,) + GRID + (V * A,)), cfg, jax.random.key(2)))[0]
  np.testing.assert_array_equal(a, b)
  assert len(a) > 0 and (a.shape != c.shape or not np.array_equal(a, c))


def test_config_errors():
  with pytest.raises(ValueError, match="source"):
    detector.DetectorConfig(source="oracle")
  with pytest.raises(ValueError, match="classes"):
    detector.decode(jnp.ones((8, 8)), jnp.eye(3), jnp.ones((2, 2, 7)), CONFIG)
  # window sized from K for a minimum depth
  K = geometry.intrinsics_matrix(150.0, 150.0, 80, 60)
  cfg = detector.prepare_config(dataclasses.replace(CONFIG, window_min_depth=0.5), K, (120, 160))
  assert cfg.fas.window == fas.required_window(CONFIG.fas, K, (120, 160), 0.5)
