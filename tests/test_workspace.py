"""The candidate workspace without ground truth: the table plane fitted to a frame's depth.

A synthetic tilted table with a box on it checks :func:`graspjax.search.workspace.plane_cells`
against a slow per-cell loop over pixels with the KNOWN plane; a frame of the tiny dataset
checks that the plane's cells and the ground-truth segmentation's cells agree; the frame
options (``workspace``, its ``gt_workspace_mask`` alias) and a dump and a single-frame
prediction with ``workspace=plane`` close the loop.
"""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from graspjax import config as config_lib
from graspjax import inference
from graspjax.data import frames
from graspjax.search import workspace as W

H, W_PX = 120, 160
K = np.array([[150.0, 0.0, 79.5], [0.0, 150.0, 59.5], [0.0, 0.0, 1.0]])
NORMAL = np.array([0.0, -0.6, -0.8])  # unit; the camera (origin) is on the positive side
OFFSET = 0.48                          # the table passes through (0, 0, 0.6)
BOX = ((-0.08, 0.08), (-0.06, 0.08), (0.0, 0.05))  # plane-frame x, y and height ranges (m)


def _plane_frame():
  """Orthonormal axes (e1, e2 along the table; NORMAL up) and the table point on the optical
  axis."""
  e1 = np.array([1.0, 0.0, 0.0])
  e2 = np.cross(NORMAL, e1)
  return e1, e2, np.array([0.0, 0.0, OFFSET / -NORMAL[2]])


def tilted_table_with_box() -> tuple[np.ndarray, np.ndarray]:
  """``(depth (H, W), hits_box (H, W))``: rays through every pixel cast onto the tilted table
  and an axis-aligned box standing on it (slab test in the table's frame)."""
  e1, e2, origin = _plane_frame()
  v, u = np.indices((H, W_PX), dtype=np.float64)
  rays = np.stack([(u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1], np.ones_like(u)], -1)
  enter = np.full((H, W_PX), -np.inf)
  leave = np.full((H, W_PX), np.inf)
  for axis, (lo, hi), start in ((e1, BOX[0], -origin @ e1), (e2, BOX[1], -origin @ e2),
                                (NORMAL, BOX[2], OFFSET)):
    rate = rays @ axis
    t1, t2 = (lo - start) / rate, (hi - start) / rate
    enter = np.maximum(enter, np.minimum(t1, t2))
    leave = np.minimum(leave, np.maximum(t1, t2))
  hits = (enter <= leave) & (leave > 0)
  table = -OFFSET / (rays @ NORMAL)
  depth = np.where(hits, enter, table)  # rays have z = 1, so t is the depth
  return depth.astype(np.float32), hits


def slow_plane_cells(depth, image_wh, mode, grid, margin):
  """Per cell, a loop over the frame's pixels: True when one of them back-projects more than
  ``margin`` above the KNOWN plane."""
  x0, y0, cw, ch = frames.network_crop(depth.shape, image_wh, mode)
  gh, gw = grid
  out = np.zeros(grid, bool)
  for v in range(y0, y0 + ch):
    for u in range(x0, x0 + cw):
      z = float(depth[v, u])
      if z <= 0:
        continue
      p = np.array([(u - K[0, 2]) * z / K[0, 0], (v - K[1, 2]) * z / K[1, 1], z])
      if p @ NORMAL + OFFSET > margin:
        out[int((v - y0 + 0.5) * gh / ch), int((u - x0 + 0.5) * gw / cw)] = True
  return out


def test_plane_fit_recovers_the_tilted_table():
  depth, hits = tilted_table_with_box()
  assert 0.05 < hits.mean() < 0.5  # the box covers part of the frame, the table the rest
  normal, offset = W.fit_table_plane(depth, K)
  # not exact: the foot of the box's sides (< 5 mm high) counts as table in the refit
  np.testing.assert_allclose(normal, NORMAL, atol=1e-4)
  np.testing.assert_allclose(offset, OFFSET, atol=1e-4)


@pytest.mark.parametrize("mode,image_wh", [("resize", (64, 32)), ("crop", (64, 64))])
def test_plane_cells_are_the_box_cells(mode, image_wh):
  depth, hits = tilted_table_with_box()
  depth[::17, ::13] = 0.0  # some invalid pixels
  grid = (image_wh[1] // 4, image_wh[0] // 4)
  got = W.plane_cells(depth, K, image_wh, mode, grid, margin=0.01)
  np.testing.assert_array_equal(got, slow_plane_cells(depth, image_wh, mode, grid, 0.01))
  # the box's cells: every cell with a box pixel above the margin, none without a box pixel
  assert 0 < got.sum() < got.size
  assert not (got & ~W.pixel_cells(hits, image_wh, mode, grid)).any()
  top = W.pixel_cells(hits & (W.back_project(depth, K)[0] @ NORMAL + OFFSET > 0.049), image_wh,
                      mode, grid)
  assert top.any() and not (top & ~got).any()


def test_no_plane_is_a_clear_error():
  with pytest.raises(W.PlaneNotFoundError, match="valid pixels"):
    W.fit_table_plane(np.zeros((H, W_PX), np.float32), K)
  noise = np.random.default_rng(0).uniform(0.3, 3.0, (H, W_PX)).astype(np.float32)
  with pytest.raises(W.PlaneNotFoundError, match="no plane"):
    W.fit_table_plane(noise, K)


def test_frame_config_workspace_and_its_alias():
  assert inference.FrameConfig().workspace == "all"
  alias = config_lib.apply_overrides(inference.FrameConfig(), ["gt_workspace_mask=true"])
  assert alias == inference.FrameConfig(workspace="gt")  # one config, one record, either spelling
  assert config_lib.apply_overrides(alias, ["workspace=all"]).workspace == "all"
  with pytest.raises(config_lib.ConfigError, match="frame.workspace"):
    inference.FrameConfig(workspace="table")
  with pytest.raises(config_lib.ConfigError, match="gt_workspace_mask"):
    inference.FrameConfig(workspace="plane", gt_workspace_mask=True)
  with pytest.raises(config_lib.ConfigError, match="workspace_margin"):
    inference.FrameConfig(workspace_margin=-0.01)


def test_predict_frame_keeps_random_candidates_above_the_table():
  depth, _ = tilted_table_with_box()
  rgb = np.zeros((H, W_PX, 3), np.uint8)
  base = inference.resolve_dump_config("random", image_wh=(64, 32), overrides=["top_n=200"])
  plane = dataclasses.replace(base, frame=dataclasses.replace(base.frame, workspace="plane"))
  cells = W.plane_cells(depth, K, (64, 32), "resize", (8, 16))
  for cfg, inside in ((base, False), (plane, True)):
    g = inference.predict_frame(rgb, depth, K, cfg)
    assert len(g)
    t = g[:, 13:16]
    u, v = K[0, 0] * t[:, 0] / t[:, 2] + K[0, 2], K[1, 1] * t[:, 1] / t[:, 2] + K[1, 2]
    gy = np.clip(np.floor((v + 0.5) * 8 / H).astype(int), 0, 7)
    gx = np.clip(np.floor((u + 0.5) * 16 / W_PX).astype(int), 0, 15)
    off = (~cells[gy, gx]).mean()
    assert (off <= 0.05) if inside else (off > 0.2), (cfg.frame.workspace, off)
  gt = dataclasses.replace(base, frame=dataclasses.replace(base.frame, workspace="gt"))
  with pytest.raises(frames.InputError, match="workspace=gt"):
    inference.predict_frame(rgb, depth, K, gt)


def test_plane_cells_match_the_ground_truth_cells_on_the_tiny_dataset(tiny_dataset, tmp_path):
  """The plane's cells and the segmentation's agree on synthetic frames: each frame's
  intersection over union is at least 0.75 and the plane finds at least 90% of the object
  cells. Not 1: the depth is noisy (Kinect more than RealSense), object pixels within 1 cm of
  the table (their bases) do not count, and noise or edges lift a few table cells; measured on
  this dataset the IoU was 0.83-1.0 over 20 frames of both cameras at two grids."""
  from graspjax.data.graspnet import GraspNetDataset

  for camera in ("realsense", "kinect"):
    ds = GraspNetDataset(tiny_dataset, camera)
    for frame in (0, 128):
      _, depth, K_ds = inference.read_frame(ds, 100, frame)
      plane = W.plane_cells(depth, K_ds, (128, 64), "resize", (16, 32))
      gt = W.segmentation_cells(ds.label(100, frame), (128, 64), "resize", (16, 32))
      both = (plane & gt).sum()
      assert both / (plane | gt).sum() >= 0.75 and both / gt.sum() >= 0.9, (camera, frame)
  # a dump with workspace=plane puts (almost) every random grasp in the plane's cells
  ds = GraspNetDataset(tiny_dataset, "realsense")
  cfg = inference.resolve_dump_config("random", "realsense", ["top_n=300", "frame.workspace=plane"],
                                      image_wh=(64, 64), frames=1, seed=2)
  inference.dump(ds, [100], tmp_path, cfg, progress=False, log=None)
  assert json.loads((tmp_path / "dump_config.json").read_text())["frame"]["workspace"] == "plane"
  g = np.load(tmp_path / "scene_0100" / "realsense" / "0000.npy")
  _, depth, K_ds = inference.read_frame(ds, 100, 0)
  cells = W.plane_cells(depth, K_ds, (64, 64), "resize", (16, 16))
  t = g[:, 13:16]
  u = K_ds[0, 0] * t[:, 0] / t[:, 2] + K_ds[0, 2]
  v = K_ds[1, 1] * t[:, 1] / t[:, 2] + K_ds[1, 2]
  gy = np.clip(np.floor((v + 0.5) * 16 / depth.shape[0]).astype(int), 0, 15)
  gx = np.clip(np.floor((u + 0.5) * 16 / depth.shape[1]).astype(int), 0, 15)
  assert len(g) > 1 and (~cells[gy, gx]).mean() <= 0.05
