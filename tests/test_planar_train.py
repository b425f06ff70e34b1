"""Planar training: a step lowers the loss on a fixed batch; train/resume/restore/predict round trip."""

import dataclasses
import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from graspjax import config as config_lib
from graspjax import geometry as geo
from graspjax.avn import labels as L
from graspjax.avn.trainer import OptimConfig
from graspjax.data.pipeline import PipelineConfig
from graspjax.grasps import validate_grasp_array
from graspjax.planar import chu, ggcnn
from graspjax.planar import trainer as T
from graspjax.planar.rectangles import RectLabelConfig

GG = T.GGCNNTrainConfig(
  model=ggcnn.GGCNNConfig(width_scale_px=40.0, target_window=21),
  labels=RectLabelConfig(visibility=False),
  data=PipelineConfig(image_wh=(84, 48), batch_size=2, crop_scale=(1.0, 1.0), colour_jitter=0.0),
  optim=OptimConfig(learning_rate=3e-3, schedule="constant"), mesh_shape=(1,), progress=False)
CHU = T.ChuTrainConfig(
  model=chu.ChuConfig(encoder="tiny", width=8, head_width=16, anchor_sizes=(12.0, 24.0), anchor_ratios=(0.25, 0.5),
                      min_negatives=16, pre_nms_top_k=64, max_detections=20),
  labels=RectLabelConfig(visibility=False),
  data=PipelineConfig(image_wh=(96, 64), batch_size=2, crop_scale=(1.0, 1.0), colour_jitter=0.0),
  optim=OptimConfig(learning_rate=3e-3, schedule="constant"), mesh_shape=(1,), progress=False)


def fixed_batch(config, n_grasps=64, seed=0):
  """Two frames with random near-top-down grasps (table in the camera frame: identity pose)."""
  rng = np.random.default_rng(seed)
  w, h = config.data.image_wh
  K = geo.intrinsics_matrix(0.9 * w, 0.9 * w, (w - 1) / 2, (h - 1) / 2)
  batch = {}
  tables = []
  for _ in range(2):
    z = rng.uniform(0.45, 0.6, n_grasps)
    uv = np.stack([rng.uniform(8, w - 8, n_grasps), rng.uniform(8, h - 8, n_grasps)], -1)
    point = np.asarray(geo.back_project(uv, z, K))
    tilt = rng.normal(scale=0.03, size=(n_grasps, 2))
    approach = np.concatenate([tilt, np.ones((n_grasps, 1))], 1)
    approach /= np.linalg.norm(approach, axis=1, keepdims=True)
    rot = np.asarray(geo.viewpoint_to_matrix(approach.astype(np.float32), rng.uniform(0, np.pi, n_grasps)))
    tables.append(L.GraspTable(
      point=point.astype(np.float32), approach=rot[:, :, 0], closing=rot[:, :, 1],
      friction=np.full(n_grasps, 0.2, np.float32), width=rng.uniform(0.02, 0.06, n_grasps).astype(np.float32),
      depth=np.full(n_grasps, 0.02, np.float32), object_index=np.zeros(n_grasps, np.int32),
      mask=np.ones(n_grasps, bool)))
  for k in tables[0].field_names():
    batch["table_" + k] = np.stack([np.asarray(getattr(t, k)) for t in tables])
  batch["rgb"] = rng.integers(0, 255, (2, h, w, 3), dtype=np.uint8)
  yy, xx = np.mgrid[0:h, 0:w]
  batch["depth"] = np.stack([0.55 + 0.04 * np.sin(xx / 5.0 + i) * np.cos(yy / 7.0) for i in range(2)]).astype(np.float32)
  batch["K"] = np.stack([K, K])
  batch["camera_pose"] = np.stack([np.eye(4, dtype=np.float32)] * 2)
  batch["valid"] = np.ones(2, bool)
  return {k: jnp.asarray(v) for k, v in batch.items()}


@pytest.mark.parametrize("config", [GG, CHU], ids=["ggcnn", "chu"])
def test_train_step_lowers_the_loss_on_a_fixed_batch(config):
  batch = fixed_batch(config)
  rects, dropped = T.batch_rects(batch, config)
  assert int(np.sum(rects.mask)) > 60  # most grasps are inside the cone and the image
  assert not np.any(dropped)
  state = jax.jit(lambda k: T.init_state(k, config))(jax.random.key(0))
  step = jax.jit(lambda s, b, k: T.train_step(s, b, k, config))
  losses = []
  for i in range(12):
    state, m = step(state, batch, jax.random.key(i))
    losses.append(float(m["loss"]))
  assert np.all(np.isfinite(losses))
  # GG-CNN's maps are mostly empty: the loss first falls to the targets' variance (a few %)
  assert losses[-1] < (0.97 if config.kind == "ggcnn" else 0.8) * losses[0], losses
  assert int(state.step) == 12


@pytest.fixture(scope="module")
def tables_dir(tiny_dataset, tmp_path_factory):
  from graspjax.data import tables

  out = tmp_path_factory.mktemp("planar_tables")
  tables.build_tables(tiny_dataset, "realsense", [0, 100], out_dir=out, progress=False)
  return out


@pytest.mark.slow
@pytest.mark.parametrize("config", [GG, CHU], ids=["ggcnn", "chu"])
def test_train_resume_restore_predict(config, tiny_dataset, tables_dir, tmp_path):
  data = dataclasses.replace(config.data, dataset=str(tiny_dataset), camera="realsense", tables=str(tables_dir),
                             frames=(0, 1, 2, 3))
  cfg = dataclasses.replace(config, data=data, steps=2, log_every=1, eval_every=0, eval_batches=1,
                            checkpoint_every=1, eval_split="test_seen")  # the test preset has no val
  out = T.train(cfg, tmp_path)
  assert out["step"] == 2 and np.isfinite(out["train"]["loss"])
  lines = [json.loads(x) for x in (tmp_path / "metrics.jsonl").read_text().splitlines()]
  assert [x["step"] for x in lines if x["kind"] == "train"] == [1, 2]
  assert any(x["kind"] == "eval" for x in lines)
  # the checkpoint holds the returned state
  back_cfg, variables = T.restore(tmp_path)
  assert back_cfg == cfg
  for a, b in zip(jax.tree_util.tree_leaves(variables["params"]), jax.tree_util.tree_leaves(out["state"].params)):
    np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
  # resuming continues from step 2
  out3 = T.train(dataclasses.replace(cfg, steps=3), tmp_path)
  assert out3["step"] == 3
  # the predictor turns a full-resolution frame into valid grasps in its camera frame
  from graspjax.data.graspnet import GraspNetDataset

  ds = GraspNetDataset(tiny_dataset, "realsense")
  overrides = ["model.decode.threshold=-1.0"] if config.kind == "ggcnn" else ["model.min_score=0.0"]
  predict = T.make_predictor(str(tmp_path), overrides)
  grasps = predict(ds.rgb(100, 0), ds.depth(100, 0), ds.camK(100))
  assert grasps.ndim == 2 and grasps.shape[1] == 17 and len(grasps) > 0
  validate_grasp_array(grasps)
  np.testing.assert_allclose(grasps[:, 4:13].reshape(-1, 3, 3)[:, :, 0], np.tile([0, 0, 1.0], (len(grasps), 1)))
  assert np.all(np.diff(grasps[:, 0]) <= 0)
  assert np.all(grasps[:, 15] > 0)


def test_config_round_trip_and_overrides():
  for cfg in (GG, CHU):
    text = config_lib.to_json(cfg)
    assert config_lib.from_json(type(cfg), text) == cfg
  c = config_lib.apply_overrides(GG, ["model.decode.num_peaks=7", "labels.friction_threshold=0.2"])
  assert c.model.decode.num_peaks == 7 and c.labels.friction_threshold == 0.2
  with pytest.raises(config_lib.ConfigError, match="data.labels"):
    T.validate(dataclasses.replace(GG, data=dataclasses.replace(GG.data, labels="host")))
  with pytest.raises(ValueError, match="multiples of 16"):
    T.validate(dataclasses.replace(CHU, data=dataclasses.replace(CHU.data, image_wh=(100, 64))))
  with pytest.raises(config_lib.ConfigError, match="labels.max_rects"):
    T.validate(dataclasses.replace(GG, labels=dataclasses.replace(GG.labels, max_rects=0)))


def test_training_rectangles_are_capped_without_changing_the_targets_that_fit():
  """batch_rects keeps the first max_rects valid rectangles in table order: with room for
  all of them the GG-CNN maps equal those of the uncapped table; with less room, the rows
  that did not fit are counted and every kept one is a valid rectangle of the full set."""
  batch = fixed_batch(GG, n_grasps=64)
  batch["table_mask"] = batch["table_mask"] & (jnp.arange(64) % 3 != 0)[None]  # 42 valid rows
  full = dataclasses.replace(GG, labels=dataclasses.replace(GG.labels, max_rects=64))
  capped = dataclasses.replace(GG, labels=dataclasses.replace(GG.labels, max_rects=42))
  tight = dataclasses.replace(GG, labels=dataclasses.replace(GG.labels, max_rects=8))
  rects_full, dropped_full = T.batch_rects(batch, full)
  n_valid = np.asarray(rects_full.mask).sum(axis=1)
  assert rects_full.mask.shape == (2, 64) and not np.any(dropped_full)
  assert np.all(n_valid <= 42) and np.all(n_valid > 8)
  maps_full, _ = T.ggcnn_targets(batch, full)
  maps_capped, dropped = T.ggcnn_targets(batch, capped)
  assert not np.any(dropped)
  for k in maps_full:
    np.testing.assert_array_equal(np.asarray(maps_full[k]), np.asarray(maps_capped[k]), err_msg=k)
  rects_tight, dropped_tight = T.batch_rects(batch, tight)
  assert rects_tight.mask.shape == (2, 8)
  np.testing.assert_array_equal(np.asarray(dropped_tight), np.maximum(n_valid - 8, 0))
  for i in range(2):  # the kept rows are the first 8 valid rows, in order
    first = np.flatnonzero(np.asarray(rects_full.mask[i]))[:8]
    kept = np.asarray(rects_tight.mask[i])
    np.testing.assert_array_equal(np.asarray(rects_tight.center[i])[kept], np.asarray(rects_full.center[i])[first])
