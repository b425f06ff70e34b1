"""The point-cloud network's train step, loop, checkpoints and predictor on the test dataset."""

import dataclasses
import itertools
import json

import jax
import numpy as np
import pytest

from graspjax import config as config_lib
from graspjax.avn.trainer import OptimConfig
from graspjax.data.graspnet import GraspNetDataset
from graspjax.pointnet import trainer as T
from graspjax.pointnet.model import PointNetConfig
from graspjax.pointnet.targets import TargetConfig

TEST_MODEL = PointNetConfig(
  num_points=512, sa_points=(128, 64, 32, 16), sa_samples=(8, 8, 8, 8),
  sa_mlps=((8, 16), (16, 32), (16, 32), (16, 32)), fp_mlps=((32,), (32,)),
  crop_samples=8, crop_mlp=(8, 16), operation_widths=(16,),
)


@pytest.fixture(scope="module")
def setup(tiny_dataset):
  cfg = T.PointNetTrainConfig(
    model=TEST_MODEL,
    targets=TargetConfig(min_object_points=3, min_grasp_points=6),
    data=T.DataConfig(dataset=str(tiny_dataset), camera="kinect", split="train", frames=4,
                      frame_stride=64, batch_size=2, workers=1),
    optim=OptimConfig(learning_rate=3e-3, schedule="constant"),
    steps=6, log_every=1, checkpoint_every=2, mesh_shape=(1,), progress=False,
  )
  stream = T.RecordStream(cfg)
  batch = stream.batch(0)
  stream.close()
  return cfg, batch


@pytest.mark.slow  # the default run trains it through the loop (test_training_loop)
def test_loss_decreases_on_a_fixed_batch(setup):
  cfg, batch = setup
  assert batch["objectness"].any() and (batch["mu"] > 0).any()
  state = jax.jit(lambda r: T.init_state(r, cfg))(jax.random.key(0))
  step = T.make_train_step(cfg)
  losses = []
  for _ in range(6):
    state, m = step(state, batch)
    losses.append(float(m["loss"]))
  assert all(np.isfinite(losses))
  assert losses[-1] < losses[0], losses
  assert int(state.step) == 6


def test_stream_is_deterministic(setup):
  cfg, batch = setup
  again = T.RecordStream(cfg).batch(0)
  for k in batch:
    np.testing.assert_array_equal(again[k], batch[k])


@pytest.mark.slow  # the default run resumes through the same loop (test_training_loop)
def test_checkpoint_round_trip_and_resume(setup, tmp_path):
  cfg, batch = setup
  work = tmp_path / "run"
  cfg2 = dataclasses.replace(cfg, steps=2)
  r = T.train(cfg2, work, batches=itertools.repeat(batch))
  assert r["step"] == 2
  config, variables = T.restore(work)
  assert config == cfg2
  leaves = jax.tree_util.tree_leaves
  for a, b in zip(leaves(variables["params"]), leaves(r["state"].params)):
    np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
  for a, b in zip(leaves(variables["batch_stats"]), leaves(r["state"].batch_stats)):
    np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
  # resume: the loop continues at step 2, the config file round trips
  r3 = T.train(dataclasses.replace(cfg2, steps=3), work, batches=itertools.repeat(batch))
  assert r3["step"] == 3
  lines = [json.loads(x) for x in (work / "metrics.jsonl").read_text().splitlines()]
  assert [x["step"] for x in lines if x["kind"] == "train"] == [1, 2, 3]
  assert config_lib.from_json(T.PointNetTrainConfig, (work / "config.json").read_text()).steps == 3


@pytest.mark.slow
def test_eval_and_predictor(setup, tmp_path, tiny_dataset):
  cfg, batch = setup
  work = tmp_path / "run"
  cfg2 = dataclasses.replace(cfg, steps=2, eval_split="test_seen", eval_frames=1, eval_every=2)
  r = T.train(cfg2, work, batches=itertools.repeat(batch))
  assert set(r["eval"]) >= {"loss", "objectness_acc", "view_loss"}
  assert any(json.loads(x)["kind"] == "eval" for x in (work / "metrics.jsonl").read_text().splitlines())
  # predictor: full frame in, (N, 17) camera-frame grasps out
  ds = GraspNetDataset(tiny_dataset, "kinect")
  predict = T.make_predictor(str(work), ["decode.collision_detection=true"])
  depth = ds.depth(100, 3)
  rows = predict(ds.rgb(100, 3), depth, ds.camK(100).astype(np.float64))
  assert rows.ndim == 2 and rows.shape[1] == 17 and rows.dtype == np.float32
  assert rows.shape[0] <= TEST_MODEL.num_seeds
  if rows.shape[0]:
    rot = rows[:, 4:13].reshape(-1, 3, 3)
    eye = np.broadcast_to(np.eye(3), rot.shape)
    np.testing.assert_allclose(np.einsum("nji,njk->nik", rot, rot), eye, atol=1e-5)
    assert np.all(np.diff(rows[:, 0]) <= 0)  # best first
    assert np.all((rows[:, 1] >= 0) & (rows[:, 1] <= 0.1))
    assert np.all(rows[:, 13:16][:, 2] > 0)  # seeds are observed points
  assert predict(ds.rgb(100, 3), np.zeros_like(depth), ds.camK(100)).shape == (0, 17)
