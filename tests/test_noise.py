"""Depth-noise models (graspjax/sweep/noise.py): statistics on synthetic planes, seeding,
and the noisy copies' stage keys.

Each model is checked on a synthetic scene whose answer is known: the std of the z^2 model
against ``a + b z^2`` on a tilted plane, the correlated field's autocorrelation at its
stated length, the holes' placement at a box's outline and on a dark patch, each against a
slow twin written out pixel by pixel.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from graspjax import sweep as S
from graspjax.sweep import noise as N

cv2 = pytest.importorskip("cv2")


def _tilted_plane(h=240, w=320, near=0.3, far=1.3) -> np.ndarray:
  """uint16 mm depth growing linearly from ``near`` (top row) to ``far`` (bottom row)."""
  z = np.linspace(near, far, h)[:, None] * np.ones((1, w))
  return np.rint(z * 1000).astype(np.uint16)


def _autocorr(field: np.ndarray, lag: int) -> float:
  """Slow twin: the mean of products of pixels ``lag`` apart along x and along y, over the
  variance (the field wraps around the image, so every pixel has its neighbour)."""
  f = field - field.mean()
  var = np.mean(f * f)
  total = 0.0
  for axis in (0, 1):
    total += np.mean(f * np.roll(f, lag, axis=axis))
  return total / 2 / var


def _edges_loop(depth: np.ndarray, edge_range: float, window: int) -> np.ndarray:
  """Slow twin of :func:`noise.depth_edges`: the neighbourhood range pixel by pixel."""
  h, w = depth.shape
  r = window // 2
  out = np.zeros((h, w), bool)
  for y in range(h):
    for x in range(w):
      if depth[y, x] <= 0:
        continue
      patch = depth[max(0, y - r):y + r + 1, max(0, x - r):x + r + 1].astype(float)
      vals = patch[patch > 0]
      out[y, x] = vals.max() - vals.min() > edge_range
  return out


# ----------------------------------------------------------------------------- iid


def test_iid_is_the_original_study_noise_to_the_bit():
  depth = _tilted_plane(60, 80)
  depth[:5] = 0
  model = N.DepthNoise("iid", sigma=0.004)
  got = N.noisy_depth(depth, model, np.random.default_rng([7, 100, 3]), 1000.0)
  # the original add_depth_noise arithmetic, written out
  rng = np.random.default_rng([7, 100, 3])
  ref = depth.astype(np.float64) + rng.normal(0.0, 0.004 * 1000.0, depth.shape)
  ref = np.where(depth > 0, np.clip(np.rint(ref), 1, 65535), 0).astype(np.uint16)
  np.testing.assert_array_equal(got, ref)
  diff = got[5:].astype(float) - depth[5:]
  assert abs(diff.std() - 4.0) < 0.3 and np.all(got[:5] == 0)


# ----------------------------------------------------------------------------- z^2


def test_z2_std_grows_with_the_square_of_depth():
  depth = _tilted_plane(400, 400, 0.3, 1.3)
  model = N.DepthNoise("z2", a=0.002, b=0.02)
  noisy = N.noisy_depth(depth, model, np.random.default_rng(0), 1000.0)
  diff = (noisy.astype(float) - depth) / 1000.0
  z = depth / 1000.0
  for lo in (0.3, 0.6, 0.9, 1.2):
    band = (z >= lo) & (z < lo + 0.1)
    expected = np.sqrt(np.mean((0.002 + 0.02 * z[band] ** 2) ** 2))   # RMS of sigma(z) over the band
    assert abs(diff[band].std() / expected - 1) < 0.05, (lo, diff[band].std(), expected)
    assert abs(diff[band].mean()) < 3 * expected / math.sqrt(band.sum())
  # the far band's noise is several times the near band's (i.i.d. noise would be flat)
  near, far = diff[z < 0.4].std(), diff[z > 1.2].std()
  assert far / near > 3
  flat = N.noisy_depth(depth, N.DepthNoise("iid", sigma=0.01), np.random.default_rng(0), 1000.0)
  fd = (flat.astype(float) - depth) / 1000.0
  assert 0.9 < fd[z > 1.2].std() / fd[z < 0.4].std() < 1.1


def test_z2_uses_the_frames_depth_factor():
  depth_mm = _tilted_plane(200, 200, 0.5, 0.5)
  depth_tenth = (depth_mm.astype(np.uint32) * 10).astype(np.uint16)    # 0.1 mm units
  model = N.DepthNoise("z2", a=0.0, b=0.04)                              # 10 mm at 0.5 m
  a = N.noisy_depth(depth_mm, model, np.random.default_rng(1), 1000.0)
  b = N.noisy_depth(depth_tenth, model, np.random.default_rng(1), 10000.0)
  assert abs((a.astype(float) - depth_mm).std() / 1000 - 0.01) < 0.0005
  assert abs((b.astype(float) - depth_tenth).std() / 10000 - 0.01) < 0.0005


# ----------------------------------------------------------------------------- correlated


@pytest.mark.parametrize("length", [3.0, 8.0])
def test_correlated_field_has_its_stated_correlation_length(length):
  field = N.correlated_field((256, 256), length, np.random.default_rng(2))
  assert abs(field.mean()) < 1e-12 and abs(field.std() - 1) < 1e-12
  lag = int(length)
  expected = math.exp(-lag ** 2 / (2 * length ** 2))                 # 0.61 at lag = length
  assert abs(_autocorr(field, lag) - expected) < 0.08
  assert abs(_autocorr(field, 1) - math.exp(-1 / (2 * length ** 2))) < 0.05
  assert abs(_autocorr(field, int(4 * length))) < 0.15               # decorrelated far away


def test_correlated_noise_has_the_target_std_and_moves_neighbours_together():
  depth = _tilted_plane(180, 320, 0.5, 0.6)
  noisy = N.noisy_depth(depth, N.DepthNoise("correlated", sigma=0.01, length_px=8),
                        np.random.default_rng(3), 1000.0)
  diff = noisy.astype(float) - depth
  assert abs(diff.std() - 10.0) < 0.2                                 # rescaled to the std
  iid = N.noisy_depth(depth, N.DepthNoise("iid", sigma=0.01), np.random.default_rng(3), 1000.0)
  iid_diff = iid.astype(float) - depth
  assert _autocorr(diff, 2) > 0.9 and abs(_autocorr(iid_diff, 2)) < 0.05
  # a longer length is smoother: at a lag of 8 px, exp(-1/2) = 0.61 for 8 px, 0.88 for 16 px
  long = N.noisy_depth(depth, N.DepthNoise("correlated", sigma=0.01, length_px=16),
                       np.random.default_rng(3), 1000.0).astype(float) - depth
  assert abs(_autocorr(diff, 8) - math.exp(-0.5)) < 0.1
  assert abs(_autocorr(long, 8) - math.exp(-1 / 8)) < 0.1 and _autocorr(long, 8) > _autocorr(diff, 8) + 0.15


# ----------------------------------------------------------------------------- holes


def _box_scene():
  """A 0.6 m plane with a 0.1 m high box (rows 20-39, cols 30-59), a hole (rows 0-4) and
  a dark patch (rows 50-59, cols 0-19) in the RGB image."""
  depth = np.full((64, 80), 600, np.uint16)
  depth[20:40, 30:60] = 500
  depth[:5] = 0
  rgb = np.full((64, 80, 3), 180, np.uint8)
  rgb[50:60, :20] = (20, 25, 30)
  return depth, rgb


def test_depth_edges_match_a_loop_and_sit_on_the_box_outline():
  depth, _ = _box_scene()
  for window in (3, 5):
    fast = N.depth_edges(depth, 30, window)
    np.testing.assert_array_equal(fast, _edges_loop(depth, 30, window))
  edges = N.depth_edges(depth, 30, 3)
  ys, xs = np.nonzero(edges)
  # within one pixel of the box outline; none next to the invalid rows (0 is not a depth)
  assert ys.min() == 19 and ys.max() == 40 and xs.min() == 29 and xs.max() == 60
  assert not edges[20 + 1:40 - 1, 30 + 1:60 - 1].any() and not edges[5:18].any()
  # the threshold: a 100 mm step is an edge at 30 mm, not at 150 mm
  assert not N.depth_edges(depth, 150, 3).any()
  noisy = np.random.default_rng(0).normal(0, 3, depth.shape)
  jittered = np.where(depth > 0, depth + noisy, 0)
  assert not N.depth_edges(jittered, 30, 3)[5:18].any()               # sensor jitter is no edge


def test_holes_drop_edges_and_dark_pixels_with_their_probabilities():
  depth, rgb = _box_scene()
  edges = N.depth_edges(depth, 30, 3)
  dark = N.luminance(rgb) < 0.15
  assert dark.sum() == 200 and not (dark & edges).any()
  all_edges = N.noisy_depth(depth, N.DepthNoise("holes", edge_range=0.03, edge_window=3, edge_drop=1.0),
                            np.random.default_rng(0), 1000.0, rgb)
  np.testing.assert_array_equal(all_edges == 0, edges | (depth == 0))
  np.testing.assert_array_equal(all_edges[all_edges > 0], depth[all_edges > 0])   # values untouched
  all_dark = N.noisy_depth(depth, N.DepthNoise("holes", dark_drop=1.0, dark_luminance=0.15),
                           np.random.default_rng(0), 1000.0, rgb)
  np.testing.assert_array_equal(all_dark == 0, dark | (depth == 0))
  # probabilities: a large image of many edges and dark pixels, dropped at the stated rates
  big_depth = np.tile(depth, (6, 6))
  big_rgb = np.tile(rgb, (6, 6, 1))
  big_rgb.reshape(6, 64, 6, 80, 3)[:, 15:25, :, 25:65] = 10   # dark over the box's top edge too
  big_edges = N.depth_edges(big_depth, 30, 3)
  big_dark = N.luminance(big_rgb) < 0.15
  model = N.DepthNoise("holes", edge_drop=0.3, dark_drop=0.6)
  out = N.noisy_depth(big_depth, model, np.random.default_rng(5), 1000.0, big_rgb)
  dropped = (out == 0) & (big_depth > 0)
  # both at once: independent draws, dropped with 1 - (1 - 0.3)(1 - 0.6) = 0.72
  for mask, p in ((big_edges & ~big_dark, 0.3), (big_dark & ~big_edges, 0.6),
                  (big_dark & big_edges, 0.72)):
    n = mask.sum()
    assert abs(dropped[mask].mean() - p) < 4 * math.sqrt(p * (1 - p) / n), (p, dropped[mask].mean())
  assert not dropped[~big_edges & ~big_dark].any()
  with pytest.raises(S.SweepError, match="RGB image"):
    N.noisy_depth(depth, model, np.random.default_rng(0), 1000.0, None)


# ----------------------------------------------------------------------------- the config


def test_depth_noise_params_activity_and_validation():
  assert N.DepthNoise("z2", sigma=5, a=0.001, b=0.03).params() == {"kind": "z2", "a": 0.001, "b": 0.03}
  assert N.DepthNoise("iid", sigma=0.01, length_px=3).params() == {"kind": "iid", "sigma": 0.01}
  assert not N.DepthNoise().active() and N.DepthNoise(sigma=0.001).active()
  assert not N.DepthNoise("z2", sigma=1.0).active() and N.DepthNoise("z2", b=0.01).active()
  assert not N.DepthNoise("holes").active() and N.DepthNoise("holes", dark_drop=0.1).needs_rgb()
  assert not N.DepthNoise("holes", edge_drop=0.1).needs_rgb()
  for bad, field in ((N.DepthNoise("holes", edge_drop=1.5), "edge_drop"),
                     (N.DepthNoise("holes", edge_window=4), "edge_window"),
                     (N.DepthNoise("correlated", sigma=0.01, length_px=0), "length_px"),
                     (N.DepthNoise("z2", b=-1), "b"), (N.DepthNoise("bogus"), "kind")):
    with pytest.raises(S.SweepError, match=f"trial 'x': noise.{field}"):
      bad.validate("trial 'x': noise")
  N.DepthNoise("z2", sigma=-1, b=0.01).validate()        # a field the kind does not read is ignored


# ----------------------------------------------------------------------------- noisy copies


def _mini_dataset(root: Path, frames=8) -> Path:
  rng = np.random.default_rng(0)
  for scene in (0, 100):
    for cam in ("realsense", "kinect"):
      d = root / "scenes" / f"scene_{scene:04d}" / cam
      (d / "depth").mkdir(parents=True)
      (d / "rgb").mkdir()
      for f in range(frames):
        depth, rgb = _box_scene()
        depth = (depth + rng.integers(0, 5, depth.shape) * (depth > 0)).astype(np.uint16)
        cv2.imwrite(str(d / "depth" / f"{f:04d}.png"), depth)
        cv2.imwrite(str(d / "rgb" / f"{f:04d}.png"), rgb[..., ::-1])
  (root / "models").mkdir()
  return root


@pytest.mark.parametrize("model", [N.DepthNoise("z2", a=0.001, b=0.02),
                                   N.DepthNoise("correlated", sigma=0.005, length_px=4),
                                   N.DepthNoise("holes", edge_drop=0.5, dark_drop=0.5)],
                         ids=lambda m: m.kind)
def test_noisy_copies_are_seeded_per_scene_and_frame(tmp_path, model):
  src = _mini_dataset(tmp_path / "src")
  full = S.add_depth_noise(src, tmp_path / "a", "realsense", ["seen"], 0.0, seed=4, progress=False,
                           model=model)
  assert full["frames"] == 8 and full["noise"] == model.params() and full["scenes"] == [100]
  sub = S.add_depth_noise(src, tmp_path / "b", "realsense", ["seen"], 0.0, seed=4, progress=False,
                          frames=2, frame_stride=4, model=model)
  rel = "scenes/scene_0100/realsense/depth"
  read = lambda root, f: cv2.imread(str(root / rel / f"{f:04d}.png"), -1)  # noqa: E731
  # frame 4's noise is the same whichever frames are written, and differs from frame 0's
  np.testing.assert_array_equal(read(tmp_path / "a", 4), read(tmp_path / "b", 4))
  d0 = read(tmp_path / "a", 0).astype(float) - read(src, 0)
  d4 = read(tmp_path / "a", 4).astype(float) - read(src, 4)
  assert np.any(d0 != 0) and not np.array_equal(d0, d4)
  assert (tmp_path / "b" / rel / "0001.png").is_symlink()              # outside the subset: a link
  other_seed = S.add_depth_noise(src, tmp_path / "c", "realsense", ["seen"], 0.0, seed=5,
                                 progress=False, frames=1, model=model)
  assert not np.array_equal(read(tmp_path / "c", 0), read(tmp_path / "a", 0))
  assert (tmp_path / "a" / "scenes/scene_0100/kinect").is_symlink()
  assert (tmp_path / "a" / "scenes/scene_0100/realsense/rgb").is_symlink()
  if model.kind == "holes":
    assert 0 < full["dropped_pixels"] < full["valid_pixels"] and full["rms_m"] == 0.0
  else:
    assert full["dropped_pixels"] == 0 and full["rms_m"] > 0


def test_noisy_stage_keys_hash_the_models_own_fields(tmp_path):
  ref = S.DatasetRef(str(tmp_path / "d"), "digest")
  iid = S.NoisyStage(ref, "realsense", ("seen",), 0.01, 0)
  assert "noise" not in iid.config()                                  # the original study's key
  z2 = S.NoisyStage(ref, "realsense", ("seen",), 0.0, 0, noise=N.DepthNoise("z2", b=0.03))
  z2b = S.NoisyStage(ref, "realsense", ("seen",), 0.0, 0, noise=N.DepthNoise("z2", b=0.04))
  z2_other_field = S.NoisyStage(ref, "realsense", ("seen",), 0.0, 0,
                                noise=N.DepthNoise("z2", b=0.03, length_px=99))
  assert z2.config()["noise"] == {"kind": "z2", "a": 0.0, "b": 0.03}
  assert len({iid.key, z2.key, z2b.key}) == 3 and z2.key == z2_other_field.key
  assert iid.model() == N.DepthNoise("iid", sigma=0.01) and z2.model() == N.DepthNoise("z2", b=0.03)
