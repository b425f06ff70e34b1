"""The released search (graspjax/search/released.py) against its slow numpy twin, the port of the
authors' code in experiments/benchmarks/released_fas.py, and the detector's switch."""

import dataclasses
import os
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "experiments" / "benchmarks"))

import released_fas as rf  # noqa: E402
from test_fas_scenes import random_candidates, synthetic_frame  # noqa: E402

from graspjax import cli, grasps  # noqa: E402
from graspjax import config as config_lib
from graspjax.search import (
  detector,  # noqa: E402
  fas,  # noqa: E402
  released,  # noqa: E402
)

SHIPPED = released.ReleasedConfig()
PAPER_GRID = dataclasses.replace(SHIPPED, widths=tuple(round(0.01 * i, 2) for i in range(1, 11)),
                                 deltas=(-0.02, -0.01, 0.0, 0.01, 0.02))


def _twin(depth, K, pts, rot, config):
  return rf.released_search(rf.depth_cloud(depth, K), pts, rot, rf.from_config(config))


def _assert_same_choice(got, ref, where):
  """The jitted search equals the twin on every covered candidate; uncovered ones are
  rejected."""
  got = jax.tree.map(np.asarray, got)
  cov = got.covered
  assert not got.valid[~cov].any(), where
  np.testing.assert_array_equal(got.valid[cov], ref["valid"][cov], err_msg=where)
  ok = got.valid
  np.testing.assert_allclose(got.width[ok], ref["width"][ok], atol=1e-7, err_msg=where)
  np.testing.assert_allclose(got.delta[ok], ref["delta"][ok], atol=1e-7, err_msg=where)
  np.testing.assert_allclose(got.translation[ok], ref["translation"][ok], atol=1e-6, err_msg=where)


@pytest.fixture(scope="module")
def frames():
  return [synthetic_frame(seed)[:2] for seed in (3, 11)]


@pytest.fixture(scope="module")
def dataset_root(request):
  """$GRASPJAX_TEST_DATASET read as it is when it holds a dataset (these tests only read
  it), else the session's ``tiny_dataset`` (which also checks that its config is
  today's preset)."""
  env = os.environ.get("GRASPJAX_TEST_DATASET")
  if env and (Path(env) / "dataset.json").exists():
    return Path(env)
  return request.getfixturevalue("tiny_dataset")


@pytest.fixture(scope="module")
def dataset_frame(dataset_root):
  from graspjax.data.graspnet import GraspNetDataset

  ds = GraspNetDataset(dataset_root, "realsense")
  scene = ds.available_scene_ids()[-1]
  return ds.depth(scene, 0).astype(np.float32), np.asarray(ds.camK(scene), np.float32)


# ------------------------------------------------------------------ pieces


def test_voxel_down_sample_matches_the_twin_and_flags_overflow():
  rng = np.random.default_rng(0)
  n = 3000
  for scale in (0.2, 0.02):  # sparse (mostly one point per voxel) and dense
    pts = (rng.normal(size=(n, 3)) * scale + [0.0, 0.0, 0.7]).astype(np.float32)
    valid = rng.random(n) > 0.2
    pts_junk = np.where(valid[:, None], pts, 1e3)  # invalid points must not count
    ref = rf.voxel_down_sample(pts[valid], 0.005)
    cloud = jax.jit(released.voxel_down_sample, static_argnums=(2, 3))(pts_junk, valid, 0.005, n)
    m = np.asarray(cloud.mask)
    assert bool(cloud.fits) and m.sum() == len(ref) and m[: len(ref)].all()
    np.testing.assert_allclose(np.asarray(cloud.means)[: len(ref)], ref, atol=2e-7)
    kx = np.asarray(cloud.kx)[: len(ref)]
    assert (np.diff(kx) >= 0).all()  # the slab lookup relies on it
    x0 = float(cloud.x0)
    assert (ref[:, 0] >= x0 + kx * 0.005 - 1e-6).all()
    assert (ref[:, 0] <= x0 + (kx + 1) * 0.005 + 1e-6).all()
  vds = jax.jit(released.voxel_down_sample, static_argnums=(2, 3))
  small = vds(pts_junk, valid, 0.005, len(ref) - 1)
  assert not bool(small.fits)
  np.testing.assert_allclose(np.asarray(small.means), ref[:-1], atol=2e-7)


def test_count_thresholds_are_the_released_ratios():
  other = dataclasses.replace(PAPER_GRID, collision_thresh=0.01, empty_thresh=0.05, voxel=0.004,
                              approach_dist=0.0)
  for cfg in (SHIPPED, PAPER_GRID, other):
    collide_at, inner_at = released.count_thresholds(cfg)
    width, _ = released.grid(cfg)
    h, L, f, v3 = cfg.height, cfg.finger_length, cfg.finger_width, cfg.voxel ** 3
    c = max(cfg.approach_dist, f)
    for w, ca, ia in zip(width, collide_at, inner_at):
      volume = (h * L * f / v3) * 2 + h * (w + 2 * f) * f / v3 + h * (w + 2 * f) * c / v3
      for n in range(200):
        assert (n >= ca) == (n / (volume + 1e-6) > cfg.collision_thresh)
        assert (n < ia) == (n / (h * L * w / v3) < cfg.empty_thresh)
  assert tuple(released.count_thresholds(SHIPPED)[0]) == (2, 2, 2)  # docs/method.md: >= 2 points
  assert tuple(released.count_thresholds(SHIPPED)[1]) == (10, 10, 10)  # < 10 points is empty


def test_priority_is_the_released_score_order():
  width, delta = released.grid(PAPER_GRID)
  order = released.priority(PAPER_GRID)
  key = width / 10 - delta
  assert (np.diff(key[order]) < 0).all()
  assert delta[order[0]] == -0.02 and width[order[0]] == 0.10  # shallowest, then widest
  paper = released.priority(dataclasses.replace(PAPER_GRID, select="paper"))
  assert delta[paper[0]] == 0.02 and width[paper[0]] == 0.01


def test_every_grid_verdict_matches_the_twin(frames):
  """Collision and emptiness of every (width, shift) of every candidate, both shift axes."""
  depth, K = frames[0]
  pts, rot, _ = random_candidates(depth, K, 40, seed=5)
  grid = dataclasses.replace(SHIPPED, widths=(0.04, 0.07, 0.10), deltas=(-0.02, 0.0, 0.01))
  for cfg in (grid, dataclasses.replace(grid, shift="approach")):
    n_occ, n_inner, fits, cloud_fits = jax.tree.map(
      np.asarray, released.counts_jit(depth, K, pts, rot, config=cfg))
    assert cloud_fits and fits.all()
    collide_at, inner_at = released.count_thresholds(cfg)
    s = rf.from_config(cfg)
    cloud = rf.voxel_down_sample(rf.depth_cloud(depth, K), s.voxel)
    t, width, _ = rf.grid_grasps(pts, rot, s)
    g = len(width)
    coll, empty = rf.detect(cloud, t.reshape(-1, 3), np.repeat(rot.astype(np.float64), g, 0),
                            np.tile(width, len(pts)), s)
    np.testing.assert_array_equal(n_occ >= collide_at, coll.reshape(-1, g), err_msg=cfg.shift)
    np.testing.assert_array_equal(n_inner < inner_at, empty.reshape(-1, g), err_msg=cfg.shift)
    assert 0 < coll.mean() < 1 and 0 < empty.mean() < 1  # both outcomes occur


# ------------------------------------------------------------ whole search


def test_released_search_matches_the_twin_on_synthetic_frames(frames):
  for i, (depth, K) in enumerate(frames):
    pts, rot, _ = random_candidates(depth, K, 200, seed=i)
    got = released.released_search_jit(depth, K, pts, rot, config=SHIPPED)
    assert np.asarray(got.covered).all()
    ref = _twin(depth, K, pts, rot, SHIPPED)
    assert ref["valid"].sum() >= 10
    _assert_same_choice(got, ref, f"frame {i}")
    got = jax.tree.map(np.asarray, got)
    ok = got.valid
    # shipped: one width, shifts along the camera z axis only
    assert (got.width[ok] == np.float32(0.10)).all()
    shift = np.stack([0 * got.delta, 0 * got.delta, got.delta], -1)
    np.testing.assert_allclose(got.translation[ok] - pts[ok], shift[ok], atol=1e-7)


def test_small_buffers_reject_only_uncovered_candidates(frames):
  depth, K = frames[1]
  pts, rot, _ = random_candidates(depth, K, 200, seed=7)
  ref = _twin(depth, K, pts, rot, SHIPPED)
  cfg = dataclasses.replace(SHIPPED, max_slab=2500, max_points=400)  # both buffers bind sometimes
  got = released.released_search_jit(depth, K, pts, rot, config=cfg)
  assert 0.05 < np.asarray(got.covered).mean() < 0.95
  _assert_same_choice(got, ref, str(cfg))
  few = dataclasses.replace(SHIPPED, max_voxels=100)
  got = released.released_search_jit(depth, K, pts, rot, config=few)
  assert not np.asarray(got.covered).any() and not np.asarray(got.valid).any()


def test_released_search_matches_the_twin_on_a_dataset_frame(dataset_frame):
  depth, K = dataset_frame
  pts, rot, _ = random_candidates(depth, K, 200, seed=2, grid_hw=(22, 40))
  got = released.released_search_jit(depth, K, pts, rot, config=SHIPPED)
  assert np.asarray(got.covered).all()
  ref = _twin(depth, K, pts, rot, SHIPPED)
  assert ref["valid"].sum() >= 10
  _assert_same_choice(got, ref, "dataset frame")


# ---------------------------------------------------------------- detector


V, A = 10, 3
DET = detector.DetectorConfig(num_views=V, num_angles=A, top_k=2, top_n=120, tie_break=0.0,
                              fas=fas.FASConfig(window=64, max_points=768))


def test_detector_switch_runs_the_released_search(frames):
  depth, K = frames[0]
  avh = np.random.default_rng(0).random((30, 40, V * A)).astype(np.float32)
  cfg = config_lib.apply_overrides(DET, ["search=released", "released.score=released"])
  assert DET.search == "fas" and cfg.search == "released"
  out = detector.detect(jnp.asarray(depth)[None], jnp.asarray(K)[None], jnp.asarray(avh)[None], cfg)
  out = jax.tree.map(lambda x: np.asarray(x[0]), out)
  m = out.mask
  assert m.sum() >= 5
  # the candidates the detector searched, through the twin: the same survivors
  decode = jax.jit(detector.decode, static_argnames="config")
  cand = jax.tree.map(np.asarray, decode(depth, K, avh, config=cfg))
  ref = _twin(depth, K, cand["point"], cand["rotation"], cfg.released)
  ref_valid = ref["valid"] & cand["mask"]
  score = cand["score"] + ref["width"] / 10 - ref["delta"]  # score='released'
  for s, t in zip(out.score[m], out.translation[m]):  # each output grasp is a twin survivor
    near = ref_valid & (np.abs(score - s) < 1e-5) & (np.abs(ref["translation"] - t).max(1) < 1e-6)
    assert near.sum() == 1
  assert (out.width[m] == np.float32(0.10)).all() and (out.depth[m] == np.float32(0.04)).all()
  assert (out.height[m] == np.float32(0.02)).all() and (np.diff(out.score[m]) <= 0).all()
  # NMS as for FAS: the survivors are the official NMS of all searched grasps
  n = len(score)
  g = grasps.Grasps(score=jnp.asarray(score, jnp.float32),
                    width=jnp.asarray(ref["width"], jnp.float32), height=jnp.full((n,), 0.02),
                    depth=jnp.full((n,), 0.04),
                    rotation=jnp.asarray(cand["rotation"]),
                    translation=jnp.asarray(ref["translation"], jnp.float32),
                    object_id=jnp.full((n,), -1, jnp.int32), mask=jnp.asarray(ref_valid))
  kept = jax.tree.map(np.asarray, grasps.nms(g, 0.03, np.deg2rad(30.0)))
  assert kept.mask.sum() == m.sum()


@pytest.mark.slow
def test_dump_with_the_released_search(dataset_root, tmp_path):
  out = tmp_path / "dump"
  rc = cli.main(["dump", "--dataset", str(dataset_root), "--camera", "realsense", "--scenes", "100",
                 "--frames", "1", "--source", "random", "--image-wh", "128,96", "--quiet",
                 "--out", str(out),
                 "--set", "search=released", "--set", "top_n=200"])
  assert rc == 0
  files = sorted(out.rglob("*.npy"))
  assert len(files) == 1
  a = grasps.read_dump(files[0])
  assert len(a) > 0 and np.allclose(a[:, 1], 0.10) and np.allclose(a[:, 3], 0.04)


def test_bad_settings_are_refused_by_name():
  with pytest.raises(ValueError, match="DetectorConfig.search"):
    detector.DetectorConfig(search="fast")
  with pytest.raises(ValueError, match="ReleasedConfig.shift"):
    released.ReleasedConfig(shift="z")
  with pytest.raises(ValueError, match="widths and deltas"):
    config_lib.apply_overrides(DET, ["search=released", "released.widths=[]"])
  with pytest.raises(config_lib.ConfigError, match="search"):
    config_lib.apply_overrides(DET, ["search=paper"])  # not a Literal value
