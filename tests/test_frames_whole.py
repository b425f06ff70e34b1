"""Whole-frame handling: the network sees the whole frame, FAS searches the frame's own depth.

* labels near every corner of a 16:9 frame survive rasterise -> decode -> back-projection
  (and the old centre crop loses the side ones);
* an object outside the old centre crop receives grasps;
* the decimated search image and its K describe the frame's own pixels;
* FAS on a full-resolution 640x360 frame (window and buffer scaled to its focal length)
  equals the brute-force full-cloud oracle;
* a model saved before ``PipelineConfig.frame`` existed loads as a centre-crop model.
"""

import dataclasses
import json
import types

import jax.numpy as jnp
import numpy as np
import pytest
from test_fas_scenes import brute_force_fas, random_candidates, synthetic_frame

from graspjax import config as config_lib
from graspjax import geometry, inference
from graspjax.avn import labels as L
from graspjax.data import frames
from graspjax.data.pipeline import PipelineConfig
from graspjax.search import detector, fas

FRAME_WH = (320, 180)  # small's frames (16:9)
NET_WH = (128, 96)  # small's network input (4:3)
GRID = (NET_WH[1] // 4, NET_WH[0] // 4)
K_FULL = geometry.intrinsics_matrix(231.8, 231.8, 162.7, 87.3)  # RealSense scaled to 320x180


def _corner_table(pixels, z=0.5):
  """One grasp per pixel at depth z, approaching along the camera axis (friction 0.1)."""
  uv = np.asarray(pixels, np.float64)
  m = len(uv)
  point = np.asarray(geometry.back_project(jnp.asarray(uv), jnp.full((m,), z), jnp.asarray(K_FULL)))
  return L.GraspTable(
    point=point.astype(np.float32), approach=np.tile([0.0, 0.0, 1.0], (m, 1)).astype(np.float32),
    closing=np.tile([1.0, 0.0, 0.0], (m, 1)).astype(np.float32), friction=np.full(m, 0.1, np.float32),
    width=np.full(m, 0.05, np.float32), depth=np.full(m, 0.02, np.float32),
    object_index=np.arange(m, dtype=np.int32), mask=np.ones(m, bool))


@pytest.mark.parametrize("mode", ["resize", "crop"])
def test_corner_labels_survive_rasterise_decode_backprojection(mode):
  w, h = FRAME_WH
  corners = [(5.0, 4.0), (w - 6.0, 4.0), (5.0, h - 5.0), (w - 6.0, h - 5.0)]
  x0, y0, cw, ch = frames.network_crop((h, w), NET_WH, mode)
  K_n = np.asarray(geometry.crop_resize_intrinsics(K_FULL, (x0, y0, cw, ch), NET_WH), np.float32)
  lc = L.LabelConfig(num_views=20, num_angles=6, grid=GRID, friction_threshold=0.8, visibility=False)
  avh = np.asarray(L.rasterize_avh(_corner_table(corners), np.eye(4, dtype=np.float32), K_n,
                                   (NET_WH[1], NET_WH[0]), lc, None))
  depth = np.full((h, w), 0.5, np.float32)  # a wall at 0.5 m: every cell's depth is exact
  depth_s, K_s = frames.search_frame(depth, K_FULL, NET_WH, mode, 1)
  cfg = detector.DetectorConfig(num_views=20, num_angles=6, top_k=1, top_n=8, min_score=0.5,
                                tie_break=0.0)
  cand = detector.decode(jnp.asarray(depth_s), jnp.asarray(K_s), jnp.asarray(avh), cfg)
  pts = np.asarray(cand["point"])[np.asarray(cand["mask"])]
  uv = np.stack([K_FULL[0, 0] * pts[:, 0] / pts[:, 2] + K_FULL[0, 2],
                 K_FULL[1, 1] * pts[:, 1] / pts[:, 2] + K_FULL[1, 2]], 1)
  cell_w, cell_h = cw / GRID[1], ch / GRID[0]  # one cell in full-resolution pixels
  found = []
  for cu, cv in corners:
    near = np.abs(uv[:, 0] - cu) <= cell_w + 1e-3
    near &= np.abs(uv[:, 1] - cv) <= cell_h + 1e-3
    found.append(bool(near.any()))
  if mode == "resize":
    assert found == [True] * 4, (uv, found)
    assert len(pts) == 4  # nothing else was labelled
  else:  # the 4:3 centre crop of a 16:9 frame cuts the left and right corners off
    assert (x0, cw) == (40, 240)
    assert not any(found)


class _TopDownNet:
  """A stand-in for the AVN: every cell prefers approaching along the camera axis."""

  def __init__(self, mode):
    self.config = types.SimpleNamespace(data=types.SimpleNamespace(image_wh=NET_WH, frame=mode))
    rot = np.asarray(geometry.class_rotations(20, 6))
    self.score = rot[:, 2, 0]  # approach (rotation column 0) . camera z

  def predict_avh(self, rgb_n, depth_n, K_n):
    return jnp.asarray(np.broadcast_to(self.score, GRID + self.score.shape), jnp.float32)


def test_an_object_outside_the_old_centre_crop_receives_grasps():
  w, h = FRAME_WH
  depth = np.full((h, w), 0.60, np.float32)  # a wall / table facing the camera
  depth[70:110, 6:30] = 0.55  # a 5 cm high block at the left edge: left of the 4:3 crop (u < 40)
  rgb = np.zeros((h, w, 3), np.uint8)
  got = {}
  for name, frame in (("whole", inference.FrameConfig()), ("legacy", inference.LEGACY_FRAME)):
    config = inference.DumpConfig(source="avn", image_wh=NET_WH, frame=frame, detector=detector.DetectorConfig(
      num_views=20, num_angles=6, top_n=400))
    g = inference.predict_frame(rgb, depth, K_FULL, config, model=_TopDownNet(frame.mode))
    t = g[:, 13:16]
    u = K_FULL[0, 0] * t[:, 0] / t[:, 2] + K_FULL[0, 2]
    got[name] = int(((u < 40) & (t[:, 2] < 0.58)).sum())  # on the block
  assert got["whole"] > 0
  assert got["legacy"] == 0


@pytest.mark.parametrize("mode", ["resize", "crop"])
def test_network_frame_is_the_crop_resized_and_its_k_the_jax_twins(mode):
  """The network view's K (numpy on the host, no eager JAX per frame) equals
  :func:`graspjax.geometry.crop_resize_intrinsics` bit for bit, and its images are
  cv2's resize of the crop."""
  import cv2

  rng = np.random.default_rng(7)
  w, h = 1280, 720
  rgb = rng.integers(0, 256, (h, w, 3), dtype=np.uint8)
  depth = rng.uniform(0.3, 0.9, (h, w)).astype(np.float32)
  K = geometry.intrinsics_matrix(927.2, 927.2, 651.3, 349.6)
  rgb_n, depth_n, K_n = frames.network_frame(rgb, depth, K, (384, 288), mode)
  box = frames.network_crop((h, w), (384, 288), mode)
  np.testing.assert_array_equal(K_n, np.asarray(geometry.crop_resize_intrinsics(K, box, (384, 288))))
  assert K_n.dtype == np.float32
  x0, y0, cw, ch = box
  np.testing.assert_array_equal(rgb_n, cv2.resize(rgb[y0:y0 + ch, x0:x0 + cw], (384, 288)))
  np.testing.assert_array_equal(depth_n, cv2.resize(depth[y0:y0 + ch, x0:x0 + cw], (384, 288),
                                                    interpolation=cv2.INTER_NEAREST))


@pytest.mark.parametrize("mode", ["resize", "crop"])
@pytest.mark.parametrize("stride", [1, 2, 3])
def test_search_frame_is_the_frames_own_pixels(mode, stride):
  rng = np.random.default_rng(stride)
  w, h = FRAME_WH
  depth = rng.uniform(0.3, 0.9, (h, w)).astype(np.float32)
  depth_s, K_s = frames.search_frame(depth, K_FULL, NET_WH, mode, stride)
  x0, y0, cw, ch = frames.network_crop((h, w), NET_WH, mode)
  assert depth_s.shape == (ch // stride, cw // stride)
  off = (stride - 1) // 2
  j, i = np.mgrid[0:depth_s.shape[0], 0:depth_s.shape[1]]
  src_u, src_v = x0 + stride * i + off, y0 + stride * j + off
  np.testing.assert_array_equal(depth_s, depth[src_v, src_u])
  ours = np.asarray(geometry.depth_to_points(jnp.asarray(depth_s), jnp.asarray(K_s)))
  ref = np.asarray(geometry.back_project(jnp.asarray(np.stack([src_u, src_v], -1), jnp.float32),
                                         jnp.asarray(depth_s), jnp.asarray(K_FULL, jnp.float32)))
  np.testing.assert_allclose(ours, ref, atol=2e-6)
  with pytest.raises(frames.InputError, match="stride"):
    frames.search_frame(depth, K_FULL, NET_WH, mode, 0)


def test_fas_on_a_full_resolution_frame_equals_the_brute_force_oracle():
  hw = (360, 640)
  K = geometry.intrinsics_matrix(463.6, 463.7, 325.9, 174.6)  # RealSense scaled to 640x360
  depth, K, _ = synthetic_frame(3, hw, K)
  cfg = fas.scale_to_focal(fas.FASConfig(), K)
  assert (cfg.window, cfg.max_points) == (208, 11264)
  pts, rot, _ = random_candidates(depth, K, 40, seed=4, grid_hw=(72, 96))
  res = fas.fas_jit(jnp.asarray(depth), jnp.asarray(K), jnp.asarray(pts), jnp.asarray(rot), config=cfg)
  valid, width, delta = brute_force_fas(depth, K, pts, rot, cfg)
  assert np.asarray(res.covered).all()
  assert valid.sum() >= 5  # the comparison exercises accepted candidates
  np.testing.assert_array_equal(np.asarray(res.valid), valid)
  np.testing.assert_allclose(np.asarray(res.width)[valid], width[valid], atol=1e-6)
  np.testing.assert_allclose(np.asarray(res.delta)[valid], delta[valid], atol=1e-6)


def test_scale_to_focal_grows_with_the_focal_length_only():
  base = fas.FASConfig()
  low = geometry.intrinsics_matrix(150.0, 150.0, 80.0, 45.0)
  assert fas.scale_to_focal(base, low) == base
  high = fas.scale_to_focal(base, geometry.intrinsics_matrix(927.2, 927.4, 651.3, 349.6))
  assert high.window >= base.window * 927.4 / 252 and high.window % 16 == 0
  assert high.max_points >= base.max_points * (927.4 / 252) ** 2 and high.max_points % 1024 == 0


def test_a_model_saved_before_the_frame_field_loads_as_a_centre_crop_model():
  saved = config_lib.to_dict(PipelineConfig())
  del saved["frame"]
  assert config_lib.from_dict(PipelineConfig, saved).frame == "crop"
  assert config_lib.from_dict(PipelineConfig, json.loads(json.dumps(config_lib.to_dict(PipelineConfig())))).frame == "resize"
  with pytest.raises(ValueError, match="PipelineConfig.frame"):
    PipelineConfig(frame="pad")


def test_dump_config_takes_the_models_frame_mode_and_refuses_another():
  model_config = types.SimpleNamespace(
    data=types.SimpleNamespace(image_wh=NET_WH, frame="crop"),
    model=types.SimpleNamespace(num_views=20, num_angles=6))
  cfg = inference.resolve_dump_config("avn", model_config=model_config, overrides=["frame.fas_stride=2"])
  assert cfg.frame == dataclasses.replace(inference.FrameConfig(mode="crop"), fas_stride=2)
  with pytest.raises(config_lib.ConfigError, match="trained on 'crop' frames"):
    inference.resolve_dump_config("avn", model_config=model_config, overrides=["frame.mode=resize"])
  with pytest.raises(config_lib.ConfigError, match="frame.fas_input"):
    inference.resolve_dump_config("random", overrides=["frame.fas_input=pixels"])


def test_workspace_cells_match_a_loop_over_pixels():
  rng = np.random.default_rng(5)
  h, w = 45, 80
  label = np.zeros((h, w), np.uint8)
  for _ in range(4):
    y, x = rng.integers(0, h - 6), rng.integers(0, w - 9)
    label[y:y + rng.integers(1, 6), x:x + rng.integers(1, 9)] = rng.integers(1, 5)
  for mode, net_wh in (("resize", (64, 32)), ("crop", (64, 32))):
    grid = (net_wh[1] // 4, net_wh[0] // 4)
    got = inference.workspace_cells(label, net_wh, mode, grid)
    x0, y0, cw, ch = frames.network_crop((h, w), net_wh, mode)
    ref = np.zeros(grid, bool)
    for v in range(y0, y0 + ch):
      for u in range(x0, x0 + cw):
        if label[v, u] > 0:
          ref[int((v - y0 + 0.5) * grid[0] / ch), int((u - x0 + 0.5) * grid[1] / cw)] = True
    np.testing.assert_array_equal(got, ref)
    assert 0 < ref.sum() < ref.size


def test_gt_workspace_keeps_grasps_on_objects_only(tiny_dataset, tmp_path):
  from graspjax.data.graspnet import GraspNetDataset

  ds = GraspNetDataset(tiny_dataset, "realsense")
  base = inference.resolve_dump_config("random", "realsense", ["top_n=300"], image_wh=(64, 64),
                                       frames=1, seed=2)
  masked = dataclasses.replace(base, frame=dataclasses.replace(base.frame, workspace="gt"))
  counts = {}
  for name, cfg in (("plain", base), ("masked", masked)):
    out = tmp_path / name
    inference.dump(ds, [100], out, cfg, progress=False, log=None)
    g = np.load(out / "scene_0100" / "realsense" / "0000.npy")
    record = json.loads((out / "dump_config.json").read_text())
    assert record["frame"]["workspace"] == ("gt" if name == "masked" else "all")
    label = ds.label(100, 0)
    K = ds.camK(100)
    t = g[:, 13:16]
    u = np.clip(np.round(K[0, 0] * t[:, 0] / t[:, 2] + K[0, 2]).astype(int), 0, label.shape[1] - 1)
    v = np.clip(np.round(K[1, 1] * t[:, 1] / t[:, 2] + K[1, 2]).astype(int), 0, label.shape[0] - 1)
    cells = inference.workspace_cells(label, (64, 64), "resize", (16, 16))
    gy = np.floor((v + 0.5) * 16 / label.shape[0]).astype(int)
    gx = np.floor((u + 0.5) * 16 / label.shape[1]).astype(int)
    counts[name] = (len(g), int((~cells[gy, gx]).sum()))
  assert counts["masked"][0] > 0
  assert counts["plain"][1] > 0  # random candidates also land on the table ...
  assert counts["masked"][1] <= 0.05 * counts["masked"][0]  # ... masked ones (almost) never
  with pytest.raises(frames.InputError, match="workspace=gt"):
    inference.predict_frame(np.zeros((90, 160, 3), np.uint8), np.ones((90, 160), np.float32),
                            ds.camK(100), masked)
