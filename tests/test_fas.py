"""Hard FAS (graspjax.search.fas) against the brute-force oracle over the full point cloud."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from test_fas_scenes import brute_force_fas, default_K, random_candidates, synthetic_frame

from graspjax import geometry
from graspjax.search import fas

N_FRAMES = 4
N_PER_FRAME = 300  # 1,200 candidates in all


@pytest.fixture(scope="module")
def frames():
  depth, K, pts, rot = [], [], [], []
  for i in range(N_FRAMES):
    d, k, _ = synthetic_frame(100 + i)
    if i == 3:  # quantised to whole millimetres, as uint16 sensors store depth
      d = np.round(d * 1000) / 1000
    p, r, _ = random_candidates(d, k, N_PER_FRAME, seed=200 + i)
    depth.append(d), K.append(k), pts.append(p), rot.append(r)
  return tuple(np.stack(a) for a in (depth, K, pts, rot))


def _run(frames, config):
  depth, K, pts, rot = (jnp.asarray(a) for a in frames)
  out = jax.jit(fas.fas_batched, static_argnames="config")(depth, K, pts, rot, config=config)
  return jax.tree.map(np.asarray, out)


def _oracle(frames, config, n=None):
  depth, K, pts, rot = frames
  res = [brute_force_fas(depth[i], K[i], pts[i][:n], rot[i][:n], config) for i in range(len(depth))]
  return tuple(np.stack([r[j] for r in res]) for j in range(3))


def _assert_identical(out, ref, n=None):
  valid, width, delta = ref
  cov = out.covered[:, :n]
  assert cov.mean() >= 0.98, f"only {cov.mean():.3f} of candidates covered by their window"
  assert not out.valid[:, :n][~cov].any()
  np.testing.assert_array_equal(out.valid[:, :n][cov], valid[cov])
  np.testing.assert_array_equal(out.width[:, :n][cov], width[cov].astype(np.float32))
  np.testing.assert_array_equal(out.delta[:, :n][cov], delta[cov].astype(np.float32))
  return valid[cov]


def test_fas_matches_brute_force_on_1200_candidates(frames):
  config = fas.FASConfig(window=64, max_points=1024)
  out = _run(frames, config)
  valid = _assert_identical(out, _oracle(frames, config))
  assert valid.size >= 1000
  # both outcomes well represented, and several widths / deltas chosen
  assert 0.1 < valid.mean() < 0.9
  chosen = out.valid & out.covered
  assert len(np.unique(out.width[chosen])) >= 5 and len(np.unique(out.delta[chosen])) >= 3
  # outputs: t = p + delta * approach, rotation unchanged, grasp depth from the config
  pts, rot = frames[2], frames[3]
  np.testing.assert_allclose(out.translation, pts + out.delta[..., None] * rot[..., :, 0], atol=1e-6)
  np.testing.assert_array_equal(out.rotation, rot)
  assert np.all(out.depth == np.float32(config.grasp_depth))
  assert np.all(out.score[~out.valid] == 0) and np.all(out.score[out.valid] == 1)


def test_grid_method_and_corridor_match_brute_force(frames):
  sub = tuple(a[1:2] for a in frames)
  n = 100
  sub = (sub[0], sub[1], sub[2][:, :n], sub[3][:, :n])
  for config in (fas.FASConfig(method="grid", max_points=0, window=64),
                 fas.FASConfig(corridor_length=0.05, corridor_width=0.05, corridor_height=0.03,
                               n_min=5, window=64, max_points=1024, widths=(0.02, 0.05, 0.08), deltas=(-0.01, 0.0, 0.015))):
    out = _run(sub, config)
    _assert_identical(out, _oracle(sub, config))


def test_window_covers_every_point_in_any_gripper_box(frames):
  """The proof obligation: for every covered candidate, every point of the FULL cloud
  that lies in the search volume (which contains every box at every (w, delta), checked
  in test_search_box_contains_every_box) projects inside the candidate's window."""
  config = fas.FASConfig(max_points=0, window=64)
  depth, K, pts, rot = frames
  lo, hi = fas.search_box(config)
  checked = 0
  for i in range(len(depth)):
    h, w = depth[i].shape
    v0, u0, cov = jax.vmap(lambda p, r: fas.window_origin(p, r, jnp.asarray(K[i]), (h, w), config))(
      jnp.asarray(pts[i]), jnp.asarray(rot[i]))
    v0, u0, cov = np.asarray(v0), np.asarray(u0), np.asarray(cov)
    vv, uu = np.nonzero(depth[i] > 0)
    z = depth[i][vv, uu].astype(np.float64)
    cloud = np.stack([(uu - K[i][0, 2]) * z / K[i][0, 0], (vv - K[i][1, 2]) * z / K[i][1, 1], z], -1)
    for j in np.nonzero(cov)[0]:
      local = (cloud - pts[i][j]) @ rot[i][j].astype(np.float64)
      inside = np.all((local > lo) & (local < hi), axis=1)
      checked += inside.sum()
      assert np.all((uu[inside] >= u0[j]) & (uu[inside] < u0[j] + config.window))
      assert np.all((vv[inside] >= v0[j]) & (vv[inside] < v0[j] + config.window))
  assert checked > 10000


@pytest.mark.slow  # the default run keeps the brute-force twins
def test_window_larger_than_the_image_is_clamped_and_exact():
  """A 48x64 image with a 64 px window: the window is clamped to 48x64 (every pixel),
  so every candidate is covered and the result is the brute force's; the image padded
  with invalid pixels to 64x96 gives the same answer."""
  hw = (48, 64)
  depth, K, _ = synthetic_frame(7, hw, default_K(hw, f=60.0))
  pts, rot, _ = random_candidates(depth, K, 120, seed=8, grid_hw=(12, 16))
  config = fas.FASConfig(window=64, max_points=1024)
  assert fas.window_shape(config, hw) == (48, 64)
  run = lambda d: jax.tree.map(np.asarray, fas.fas_jit(jnp.asarray(d), jnp.asarray(K), jnp.asarray(pts),  # noqa: E731
                                                       jnp.asarray(rot), config))
  out = run(depth)
  assert out.covered.all()
  valid, width, delta = brute_force_fas(depth, K, pts, rot, config)
  assert 0 < valid.sum() < len(valid)
  np.testing.assert_array_equal(out.valid, valid)
  np.testing.assert_array_equal(out.width, width.astype(np.float32))
  np.testing.assert_array_equal(out.delta, delta.astype(np.float32))
  padded = run(np.pad(depth, ((0, 16), (0, 32))))
  for a, b in zip(out, padded):
    np.testing.assert_array_equal(a, b)


def test_prefix_count_and_compaction_match_numpy():
  rng = np.random.default_rng(4)
  for n in (1, 31, 32, 33, 1000):
    mask = rng.random(n) < rng.uniform(0.05, 0.95)
    np.testing.assert_array_equal(np.asarray(fas.prefix_count(jnp.asarray(mask))), np.cumsum(mask))
  # compaction keeps exactly the in-volume points, in order, and flags overflow
  config = fas.FASConfig(max_points=64)
  lo, hi = fas.search_box(config)
  local = rng.uniform(lo - 0.02, hi + 0.02, (500, 3)).astype(np.float32)
  valid = rng.random(500) < 0.8
  fits_seen = set()
  for keep in (500, 60):
    v = valid & (np.arange(500) < keep)
    buf, bvalid, fits = (np.asarray(a) for a in fas.compact_search_volume(jnp.asarray(local), jnp.asarray(v), config))
    inside = v & np.all((local >= (lo - 1e-4).astype(np.float32)) & (local <= (hi + 1e-4).astype(np.float32)), 1)
    want = local[inside][:64]
    assert bool(fits) == (inside.sum() <= 64)
    fits_seen.add(bool(fits))
    np.testing.assert_array_equal(bvalid, np.arange(64) < len(want))
    np.testing.assert_array_equal(buf[:len(want)], want)
    assert np.all(buf[len(want):] == 0)
  assert fits_seen == {True, False} and inside.sum() > 0


def test_search_box_contains_every_box():
  config = fas.FASConfig(corridor_length=0.03, corridor_width=0.07, corridor_height=0.03)
  lo, hi = fas.search_box(config)
  rng = np.random.default_rng(0)
  local = rng.uniform(lo - 0.03, hi + 0.03, size=(20000, 3)).astype(np.float32)
  outside = ~np.all((local > lo) & (local < hi), axis=1)
  for w in config.widths:
    for d in config.deltas:
      _, n_col, n_in = fas._check(jnp.asarray(local[outside]), jnp.ones(outside.sum(), bool), w, d, config)
      assert int(n_col) == 0 and int(n_in) == 0


def test_required_window_covers_all_candidates_beyond_min_depth(frames):
  depth, K, pts, rot = frames
  min_depth = 0.45
  win = fas.required_window(fas.FASConfig(), K[0], depth.shape[1:], min_depth)
  config = fas.FASConfig(window=win, max_points=0)
  far = pts[..., 2] >= min_depth
  assert far.sum() > 500
  v0, u0, cov = jax.vmap(jax.vmap(lambda p, r, k: fas.window_origin(p, r, k, depth.shape[1:], config),
                                  in_axes=(0, 0, None)))(jnp.asarray(pts), jnp.asarray(rot), jnp.asarray(K))
  assert np.asarray(cov)[far].all()
  with pytest.raises(ValueError, match="min_depth"):
    fas.required_window(fas.FASConfig(), K[0], depth.shape[1:], 0.05)


def test_fas_on_a_known_block():
  """A 3.5 cm wide block 10 cm in front of a wall, grasped straight on: FAS opens to the
  smallest grid width with finger clearance (4 cm) and goes as deep as the visible face
  allows: at delta = 0.02 the face would sit exactly on the palm-side boundary of the
  grasp space (x = -depth_base, excluded), leaving it empty, so delta = 0.01."""
  hw = (96, 96)
  K = default_K(hw, f=200.0)
  v, u = np.mgrid[0:hw[0], 0:hw[1]].astype(np.float64)
  x = (u - K[0, 2]) / K[0, 0]
  y = (v - K[1, 2]) / K[1, 1]
  depth = np.full(hw, 0.60)
  front = 0.50
  on_block = (np.abs(x * front) < 0.0175) & (np.abs(y * front) < 0.03)
  depth[on_block] = front
  depth = depth.astype(np.float32)
  cfg = fas.FASConfig(window=96)
  p = np.array([[0.0, 0.0, front]], np.float32)
  # approach +z (into the scene), closing +x, height: the third axis
  R = np.zeros((1, 3, 3), np.float32)
  R[0] = np.stack([[0, 0, 1], [1, 0, 0], [0, 1, 0]], 1)
  out = jax.tree.map(np.asarray, fas.fas_jit(jnp.asarray(depth), jnp.asarray(K), jnp.asarray(p),
                                             jnp.asarray(R), cfg))
  assert out.valid[0] and out.covered[0]
  assert out.width[0] == pytest.approx(0.04, rel=1e-6) and out.delta[0] == pytest.approx(0.01, rel=1e-6)
  ref = brute_force_fas(depth, K, p, R, cfg)
  assert ref[0][0] and ref[1][0] == pytest.approx(0.04) and ref[2][0] == pytest.approx(0.01)
  # closing along the block's long side (6 cm; its pixels end just inside +-3 cm): 6 cm fits
  R2 = R.copy()
  R2[0] = np.stack([[0, 0, 1], [0, 1, 0], [-1, 0, 0]], 1)
  out2 = fas.fas_jit(jnp.asarray(depth), jnp.asarray(K), jnp.asarray(p), jnp.asarray(R2), cfg)
  assert bool(out2.valid[0]) and float(out2.width[0]) == pytest.approx(0.06, rel=1e-6)
  # padding candidates and candidates without depth are invalid
  out3 = fas.fas_jit(jnp.asarray(depth), jnp.asarray(K), jnp.asarray(p), jnp.asarray(R), cfg,
                     mask=jnp.array([False]))
  assert not bool(out3.valid[0])


def _loop_cell_depths(depth, grid_hw, stat):
  h, w = depth.shape
  gh, gw = grid_hw
  rows = np.floor((np.arange(h) + 0.5) * gh / h).astype(int)
  cols = np.floor((np.arange(w) + 0.5) * gw / w).astype(int)
  out = np.zeros(grid_hw)
  for gy in range(gh):
    for gx in range(gw):
      cell = depth[np.ix_(rows == gy, cols == gx)]
      if stat == "center":
        ri, ci = np.nonzero(rows == gy)[0], np.nonzero(cols == gx)[0]
        z = depth[(ri[0] + ri[-1]) // 2, (ci[0] + ci[-1]) // 2]
        out[gy, gx] = z if z > 0 else 0
        continue
      vals = cell[cell > 0]
      if vals.size:
        out[gy, gx] = dict(median=np.median, mean=np.mean, min=np.min)[stat](vals)
  return out


@pytest.mark.parametrize("hw,grid", [((24, 32), (6, 8)), ((31, 41), (7, 9))])
def test_cell_depths_match_a_loop(hw, grid):
  rng = np.random.default_rng(3)
  depth = rng.uniform(0.3, 0.9, hw).astype(np.float32)
  depth[rng.random(hw) < 0.4] = 0
  depth[: hw[0] // 3, : hw[1] // 3] = 0  # whole cells empty
  depth[-1, -1] = np.nan
  clean = np.nan_to_num(depth)
  for stat in ("median", "mean", "min", "center"):
    got = np.asarray(fas.cell_depths(jnp.asarray(depth), grid, stat))
    np.testing.assert_allclose(got, _loop_cell_depths(clean, grid, stat), rtol=1e-6, err_msg=stat)


def test_config_rejects_bad_values():
  with pytest.raises(ValueError, match="widths"):
    fas.FASConfig(widths=(0.0, 0.02))
  with pytest.raises(ValueError, match="finger_width"):
    fas.FASConfig(finger_width=-0.01)
  with pytest.raises(ValueError, match="method"):
    fas.fas(jnp.zeros((64, 64)), jnp.eye(3), jnp.ones((1, 3)), jnp.eye(3)[None],
            dataclasses.replace(fas.FASConfig(), method="nope"))
