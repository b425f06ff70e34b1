"""Fang et al.'s orientations + our FAS (``pointnet_fas``): grasps -> AVH, and dumps."""

from __future__ import annotations

import itertools
import json

import numpy as np
import pytest

from graspjax import config as config_lib
from graspjax import geometry, inference
from graspjax import grasps as grasps_lib
from graspjax.avn import labels as labels_lib
from graspjax.pointnet import hybrid

V, A = 10, 4
IMAGE_HW = (64, 96)
GRID = (16, 24)
K = np.array([[80.0, 0.0, 47.5], [0.0, 80.0, 31.5], [0.0, 0.0, 1.0]], np.float32)


def random_grasps(n: int, rng) -> np.ndarray:
  """``n`` GraspNet rows at distinct cells, approaching away from the camera, random scores."""
  cells = rng.choice(GRID[0] * GRID[1], n, replace=False)
  gy, gx = cells // GRID[1], cells % GRID[1]
  uv = np.stack([(gx + 0.5) * IMAGE_HW[1] / GRID[1] - 0.5,
                 (gy + 0.5) * IMAGE_HW[0] / GRID[0] - 0.5], -1)
  z = rng.uniform(0.4, 0.8, n)
  t = np.stack([(uv[:, 0] - K[0, 2]) * z / K[0, 0], (uv[:, 1] - K[1, 2]) * z / K[1, 1], z], -1)
  approach = rng.normal(size=(n, 3))
  approach[:, 2] = np.abs(approach[:, 2]) + 0.2
  approach /= np.linalg.norm(approach, axis=-1, keepdims=True)
  angle = rng.uniform(0, 2 * np.pi, n)
  rot = np.asarray(geometry.viewpoint_to_matrix(approach.astype(np.float32),
                                                angle.astype(np.float32)))
  rows = np.zeros((n, 17), np.float32)
  rows[:, 0] = rng.uniform(0.1, 1.0, n)
  rows[:, 1], rows[:, 2], rows[:, 3] = 0.05, 0.02, 0.02
  rows[:, 4:13] = rot.reshape(n, 9)
  rows[:, 13:16] = t
  rows[:, 16] = -1
  return rows


def test_grasp_classes_match_the_label_rasteriser():
  """Twin: the class each grasp gets is the one the (numpy) label rasteriser gives a
  ground-truth grasp of the same rotation at the same point; the value is its score."""
  rng = np.random.default_rng(0)
  rows = random_grasps(40, rng)
  avh = np.asarray(hybrid.grasps_to_avh(rows, K, IMAGE_HW, V, A, GRID))
  assert avh.shape == GRID + (V * A,)
  rot = rows[:, 4:13].reshape(-1, 3, 3)
  table = labels_lib.GraspTable(
    point=rows[:, 13:16], approach=rot[:, :, 0], closing=rot[:, :, 1],
    friction=np.full(40, 0.2, np.float32), width=rows[:, 1], depth=rows[:, 3],
    object_index=np.zeros(40, np.int32), mask=np.ones(40, bool))
  labels = labels_lib.rasterize_avh_numpy(table, np.eye(4), K, IMAGE_HW, labels_lib.LabelConfig(
    num_views=V, num_angles=A, grid=GRID, visibility=False))
  filled = np.isfinite(avh).any(-1)
  np.testing.assert_array_equal(filled, labels.any(-1))
  assert filled.sum() == 40  # one grasp per cell, none dropped
  for gy, gx in zip(*np.nonzero(filled)):
    assert np.isfinite(avh[gy, gx]).sum() == 1
    assert np.argmax(avh[gy, gx]) == np.argmax(labels[gy, gx])
  np.testing.assert_allclose(np.sort(avh[np.isfinite(avh)]), np.sort(rows[:, 0]))


def test_the_best_score_wins_and_unplaceable_grasps_are_dropped():
  rows = random_grasps(3, np.random.default_rng(1))
  rows[1] = rows[0]
  rows[0, 0], rows[1, 0] = 0.3, 0.7                      # two grasps on one (cell, class)
  rows[2, 4:13] = (rows[2, 4:13].reshape(3, 3) * [-1, -1, 1]).ravel()  # approach toward the camera
  avh = np.asarray(hybrid.grasps_to_avh(rows, K, IMAGE_HW, V, A, GRID))
  assert np.isfinite(avh).sum() == 1 and avh[np.isfinite(avh)][0] == np.float32(0.7)
  outside = rows[:1].copy()
  outside[0, 13] = 10.0                                   # projects far outside the image
  assert not np.isfinite(np.asarray(hybrid.grasps_to_avh(outside, K, IMAGE_HW, V, A, GRID))).any()
  empty = np.asarray(hybrid.grasps_to_avh(np.zeros((0, 17)), K, IMAGE_HW, V, A, GRID))
  assert empty.shape == GRID + (V * A,) and not np.isfinite(empty).any()


def test_pointnet_fas_needs_a_checkpoint(tiny_dataset, tmp_path):
  cfg = inference.resolve_dump_config("pointnet_fas", "realsense", image_wh=(64, 64), frames=1)
  assert cfg.detector.source == "pointnet_fas" and "pointnet_fas" in inference.DETECTOR_SOURCES
  with pytest.raises(inference.InputError, match="checkpoint"):
    inference.dump(tiny_dataset, [100], tmp_path / "out", cfg, progress=False, log=None)


def test_pointnet_fas_passes_predictor_settings_to_the_point_cloud_network(tiny_dataset, tmp_path,
                                                                          monkeypatch):
  """``predictor.KEY=VALUE`` overrides reach the point-cloud network's predictor (and the
  dump's record), the others the detector; other sources refuse them."""
  cfg = inference.resolve_dump_config("pointnet_fas", "realsense",
                                      ["predictor.decode.collision_detection=true", "top_n=200"],
                                      image_wh=(64, 64), frames=1)
  assert cfg.predictor_set == ("decode.collision_detection=true",) and cfg.detector.top_n == 200
  assert inference.dump_record(cfg, None)["predictor_set"] == ["decode.collision_detection=true"]
  for source in ("random", "gt"):
    with pytest.raises(config_lib.ConfigError, match="predictor"):
      inference.resolve_dump_config(
        source, "realsense", ["predictor.decode.collision_detection=true"], image_wh=(64, 64))
  seen = []

  class Loaded(Exception):
    pass

  def load(checkpoint, overrides=()):
    seen.append((str(checkpoint), tuple(overrides)))
    raise Loaded

  monkeypatch.setattr(hybrid, "load_predictor", load)
  with pytest.raises(Loaded):
    inference.dump(tiny_dataset, [100], tmp_path / "out", cfg, checkpoint=str(tmp_path / "run"),
                   progress=False, log=None)
  assert seen == [(str(tmp_path / "run"), ("decode.collision_detection=true",))]


def test_spread_dump_workers_load_the_point_cloud_network(monkeypatch):
  """A worker process of ``dump --engine local:N`` loads the point-cloud network for
  ``pointnet_fas`` (with the dump's predictor settings), not nothing."""
  calls = []

  def load(checkpoint, overrides=()):
    calls.append((checkpoint, overrides))
    return "net"

  monkeypatch.setattr(hybrid, "load_predictor", load)
  inference._worker_model.cache_clear()
  try:
    sets = ("decode.collision_detection=true",)
    assert inference._worker_model("pointnet_fas", "RUN", sets) == "net"
    assert inference._worker_model("random", "", ()) is None
  finally:
    inference._worker_model.cache_clear()
  assert calls == [("RUN", ("decode.collision_detection=true",))]


@pytest.mark.slow  # the default run keeps the class twin and the max-score rule
def test_pointnet_fas_dumps_the_given_orientations(tiny_dataset, tmp_path):
  """With a stand-in predictor that returns the random source's grasps of the frame, the
  dump finds grasps (FAS searches those orientations at those cells) and the record names
  the source; each frame's RGB is read once (the readers' read serves the network)."""
  from graspjax.data.graspnet import GraspNetDataset

  ds = GraspNetDataset(tiny_dataset, "realsense")
  reads, read_rgb = [], ds.rgb
  ds.rgb = lambda scene, frame: (reads.append((scene, frame)), read_rgb(scene, frame))[1]
  rnd = inference.resolve_dump_config("random", "realsense", ["top_n=200"], image_wh=(64, 64))
  given = {}

  def predict(rgb, depth, K_frame):
    key = float(depth.sum())
    if key not in given:
      given[key] = inference.predict_frame(rgb, depth, K_frame, rnd)
    return given[key]

  cfg = inference.resolve_dump_config("pointnet_fas", "realsense", ["top_n=200"],
                                      image_wh=(64, 64), frames=2, batch_size=2)
  inference.dump(ds, [100], tmp_path, cfg, model=predict, progress=False, log=None)
  assert json.loads((tmp_path / "dump_config.json").read_text())["source"] == "pointnet_fas"
  for frame in (0, 1):
    g = np.load(grasps_lib.dump_path(tmp_path, 100, "realsense", frame))
    assert g.shape[1] == 17 and len(g) > 1, frame
  assert len(given) == 2
  assert sorted(reads) == [(100, 0), (100, 1)]


@pytest.mark.slow  # trains a tiny point-cloud network (a minute on two cores)
def test_pointnet_fas_dump_with_a_trained_point_cloud_network(tiny_dataset, tmp_path):
  """A tiny trained point-cloud network's checkpoint runs through a 2-frame dump end to end,
  and its grasps become the AVH the dump searched."""
  from graspjax.avn.trainer import OptimConfig
  from graspjax.data.graspnet import GraspNetDataset
  from graspjax.pointnet import trainer as T
  from graspjax.pointnet.model import PointNetConfig
  from graspjax.pointnet.targets import TargetConfig

  model = PointNetConfig(num_points=512, sa_points=(128, 64, 32, 16), sa_samples=(8, 8, 8, 8),
                         sa_mlps=((8, 16), (16, 32), (16, 32), (16, 32)), fp_mlps=((32,), (32,)),
                         crop_samples=8, crop_mlp=(8, 16), operation_widths=(16,))
  cfg = T.PointNetTrainConfig(
    model=model, targets=TargetConfig(min_object_points=3, min_grasp_points=6),
    data=T.DataConfig(dataset=str(tiny_dataset), camera="kinect", split="train", frames=2,
                      frame_stride=64, batch_size=2, workers=1),
    optim=OptimConfig(learning_rate=3e-3, schedule="constant"),
    steps=2, log_every=1, checkpoint_every=2, mesh_shape=(1,), progress=False)
  stream = T.RecordStream(cfg)
  batch = stream.batch(0)
  stream.close()
  work = tmp_path / "run"
  T.train(cfg, work, batches=itertools.repeat(batch))
  dump_cfg = inference.resolve_dump_config("pointnet_fas", "kinect", ["top_n=100"],
                                           image_wh=(64, 64), frames=2, batch_size=2)
  out = tmp_path / "dump"
  inference.dump(tiny_dataset, [100], out, dump_cfg, checkpoint=work, progress=False, log=None)
  record = json.loads((out / "dump_config.json").read_text())
  assert record["source"] == "pointnet_fas" and record["inputs"]["model"]
  ds = GraspNetDataset(tiny_dataset, "kinect")
  predict = hybrid.load_predictor(work)
  for frame in (0, 1):
    g = np.load(grasps_lib.dump_path(out, 100, "kinect", frame))
    assert g.ndim == 2 and g.shape[1] == 17
    rgb, depth, K_ds = inference.read_frame(ds, 100, frame)
    _, depth_n, K_n = inference.frames_lib.network_frame(rgb, depth, K_ds, (64, 64))
    avh = np.asarray(hybrid.DatasetAVH(ds, predict, dump_cfg, inference.read_frame)(
      100, frame, depth_n, K_n))
    rows = predict(rgb, depth, K_ds)
    np.testing.assert_array_equal(avh, np.asarray(hybrid.grasps_to_avh(
      rows, K_n, (64, 64), dump_cfg.detector.num_views, dump_cfg.detector.num_angles, (16, 16))))
    if not np.isfinite(avh).any():  # an untrained network may predict no grasp at all
      assert len(g) == 1 and np.array_equal(g[0], grasps_lib.PLACEHOLDER_GRASP)
  # one frame of one's own camera: the same AVH and search from the checkpoint
  one = inference.predict_frame(rgb, depth, K_ds, dump_cfg, checkpoint=work)
  assert one.ndim == 2 and one.shape[1] == 17
