"""Training: 1 vs 8 devices, overfitting two frames, evaluation counts, NaN stop, restore."""

import dataclasses
import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from test_train_common import tiny_config

from graspjax import config as config_lib
from graspjax.avn import network as avn
from graspjax.avn import trainer as train


def _close(a, b, rtol=1e-4, atol=1e-5):
  for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b)):
    np.testing.assert_allclose(np.asarray(x), np.asarray(y), rtol=rtol, atol=atol)


@pytest.mark.slow  # the default run has the loop's 1 against 4 devices (test_training_loop)
def test_one_device_and_eight_devices_take_the_same_steps():
  assert jax.device_count() == 8, "conftest sets 8 fake CPU devices"
  results = []
  for n in (1, 8):
    cfg = tiny_config(f"mesh_shape=[{n}]", "optim.learning_rate=1e-3")
    mesh = train.make_mesh(cfg)
    state, shardings = train.create_state(cfg, mesh)
    assert len(state.params["head"]["kernel"].sharding.device_set) == n
    step = train.make_train_step(cfg, shardings)
    it = train.random_iterator(cfg, mesh)
    rng = jax.random.key(0)
    for _ in range(3):
      batch = next(it)
      assert batch["rgb"].sharding.spec == jax.sharding.PartitionSpec("data")
      state, metrics = step(state, batch, rng)
    results.append((jax.device_get(state), jax.device_get(metrics)))
  (s1, m1), (s8, m8) = results
  assert int(s1.step) == int(s8.step) == 3
  # Adam normalises each update to ~lr, so float noise in a near-zero gradient can move
  # a parameter by a fraction of lr: the tolerance is 5% of lr = 1e-3
  _close(s1.params, s8.params, rtol=1e-4, atol=5e-5)
  _close(s1.batch_stats, s8.batch_stats, rtol=1e-4, atol=1e-5)
  np.testing.assert_allclose(m1["loss"], m8["loss"], rtol=1e-5)
  # and the steps really moved the parameters
  fresh = jax.device_get(train.create_state(cfg, train.make_mesh(cfg))[0])
  moved = max(float(np.max(np.abs(a - b))) for a, b in zip(jax.tree.leaves(s8.params), jax.tree.leaves(fresh.params)))
  assert moved > 5e-4


@pytest.mark.slow  # 600 steps
def test_tiny_model_overfits_two_frames(tmp_path):
  # 2 random frames, batch 2; 8x16 cells x 6 classes, ~10% positive entries (random).
  cfg = tiny_config("random.frames=2", "data.batch_size=2", "mesh_shape=[1]", "steps=600",
                    "log_every=50", "loss.kind=bce", "optim.learning_rate=1e-2", "checkpoint_every=600")
  result = train.train(cfg, tmp_path / "run")
  records = [json.loads(l) for l in (tmp_path / "run" / "metrics.jsonl").read_text().splitlines()]
  train_losses = [r["loss"] for r in records if r["kind"] == "train"]
  # BCE of the best constant predictor at the positive rate p~0.085 is ~0.29
  assert train_losses[0] > 0.25 and result["train"]["loss"] < 0.05, train_losses
  mesh = train.make_mesh(cfg)
  batch = next(train.random_iterator(cfg, mesh))
  summary = train.evaluate(result["state"], [batch], cfg)
  assert summary["precision@1"] > 0.97 and summary["chance_precision"] < 0.3, summary
  logits, _ = avn.apply({"params": result["state"].params, "batch_stats": result["state"].batch_stats},
                        batch, cfg.model, train=False)
  recovered = (np.asarray(logits) > 0) == (np.asarray(batch["avh"]) > 0.5)
  assert recovered.mean() > 0.99, recovered.mean()


def _slow_topk_counts(scores, targets, topk, valid):
  out = {"cells": 0.0, "positives": 0.0, "chance": 0.0, **{f"hits@{k}": 0.0 for k in topk}}
  b, gh, gw, c = scores.shape
  for i in range(b):
    if not valid[i]:
      continue
    for y in range(gh):
      for x in range(gw):
        pos = set(np.nonzero(targets[i, y, x] > 0)[0].tolist())
        if not pos:
          continue
        out["cells"] += 1
        out["positives"] += len(pos)
        out["chance"] += len(pos) / c
        order = sorted(range(c), key=lambda j: -scores[i, y, x, j])
        for k in topk:
          out[f"hits@{k}"] += len(pos & set(order[:k]))
  return out


def test_topk_counts_match_loop():
  rng = np.random.default_rng(0)
  scores = rng.normal(size=(3, 4, 5, 7)).astype(np.float32)
  targets = (rng.random((3, 4, 5, 7)) < 0.15).astype(np.float32)
  valid = np.array([True, False, True])
  got = jax.device_get(train.avh_topk_counts(jnp.asarray(scores), jnp.asarray(targets), (1, 3), jnp.asarray(valid)))
  want = _slow_topk_counts(scores, targets, (1, 3), valid)
  for k, v in want.items():
    np.testing.assert_allclose(float(got[k]), v, rtol=1e-6, err_msg=k)
  s = train.summarise_counts(got, (1, 3))
  np.testing.assert_allclose(s["precision@3"], want["hits@3"] / (3 * want["cells"]))
  np.testing.assert_allclose(s["recall@1"], want["hits@1"] / want["positives"])


@pytest.mark.slow  # the default run keeps the loop's NaN stop (test_training_loop)
def test_nan_loss_stops_with_a_clear_error(tmp_path):
  cfg = tiny_config("steps=4", "log_every=2", "mesh_shape=[1]", "optim.learning_rate=1e30",
                    "loss.kind=l2", "checkpoint_every=100")
  with pytest.raises(train.NonFiniteLossError, match=r"non-finite training loss .* at step \d"):
    train.train(cfg, tmp_path / "run")


def test_config_validation_and_schedule():
  cfg = tiny_config()
  with pytest.raises(config_lib.ConfigError, match="labels.grid"):
    dataclasses.replace(cfg, labels=dataclasses.replace(cfg.labels, grid=(9, 16))).validate()
  with pytest.raises(config_lib.ConfigError, match="num_views"):
    dataclasses.replace(cfg, labels=dataclasses.replace(cfg.labels, num_views=4)).validate()
  paper = config_lib.load_config("experiments/configs/train_graspnet.py")
  paper.validate()
  sched = train.learning_rate_schedule(paper)
  np.testing.assert_allclose([float(sched(s)) for s in (0, 19_999, 20_000, 40_000, 59_999)],
                             [1e-3, 1e-3, 1e-4, 1e-5, 1e-5], rtol=1e-5)
  assert paper.steps == 60_000 and paper.batch_size == 16 and paper.model.encoder == "resnet50"
  assert avn.grid_shape(paper.image_hw) == (72, 96) and paper.model.num_classes == 360
  for cam in ("kinect", "realsense"):
    assert config_lib.load_config(f"experiments/configs/train_graspnet_{cam}.py").data.camera == cam
  for name in ("tiny", "small"):
    config_lib.load_config(f"experiments/configs/train_{name}.py").validate()


def test_restore_for_inference_and_cli(tmp_path):
  from graspjax import cli

  workdir = tmp_path / "run"
  sets = [a for o in ["steps=2", "checkpoint_every=1", "mesh_shape=[1]", "keep_checkpoints=1"] for a in ("--set", o)]
  from test_train_common import TINY_CONFIG, TINY_OVERRIDES

  argv = ["train", "--config", TINY_CONFIG, "--workdir", str(workdir)]
  argv += [a for o in TINY_OVERRIDES for a in ("--set", o)] + sets
  assert cli.main(argv) == 0
  saved = json.loads((workdir / "config.json").read_text())
  assert saved["steps"] == 2 and saved["model"]["num_views"] == 3
  config, variables = train.restore_for_inference(workdir)
  assert config.steps == 2
  model = train.restore_for_inference(workdir)
  frame = train.random_frame(0, config)
  avh = model.predict_avh(frame["rgb"], frame["depth"], frame["K"])
  assert avh.shape == (8, 16, 6) and float(avh.min()) >= 0 and float(avh.max()) <= 1
  assert cli.main(["train", "--config", TINY_CONFIG, "--workdir", str(workdir), "--set", "nope=1"]) == 2
  with pytest.raises(FileNotFoundError, match="config.json"):
    train.restore_for_inference(tmp_path / "empty")


@pytest.mark.slow  # two train-step compilations: ~60 s on 2 busy cores (+ the tiny_dataset fixture)
def test_store_labels_train_like_device_labels(tiny_dataset, tmp_path):
  """`train` with data.labels='store' (device table store + orientation sets) takes the
  same steps as labels='device' (tables shipped per record, per-row rasteriser path)."""
  from graspjax.data import tables

  out = tmp_path / "tables"
  tables.build_tables(tiny_dataset, "kinect", [0], out_dir=out, config=tables.TableConfig(friction_threshold=0.8),
                      progress=False)
  common = ["source=pipeline", f"data.dataset={tiny_dataset}", f"data.tables={out}", "data.camera=kinect",
            "data.split=train", "data.batch_size=4", "data.frames=[0,1,2,3,4,5,6,7]", "data.read_threads=1",
            "mesh_shape=[2]", "steps=3", "log_every=3", "checkpoint_every=3", "labels.friction_threshold=0.8",
            "optim.learning_rate=1e-3"]
  results = {}
  for name, extra in (("device", ["data.labels=device", "data.orientation_set=off"]),
                      ("store", ["data.labels=store", "data.orientation_set=on"])):
    cfg = tiny_config(*common, *extra)
    if name == "store":
      store = train.load_label_tables(cfg, train.make_mesh(cfg))
      assert store.has_orientations and store.mask.shape[0] == 1  # one train scene
    results[name] = train.train(cfg, tmp_path / name)
  dev, sto = results["device"], results["store"]
  assert dev["step"] == sto["step"] == 3
  assert dev["train"]["positive_fraction"] > 0  # the targets hold real positives
  assert sto["train"]["positive_fraction"] == dev["train"]["positive_fraction"]
  np.testing.assert_allclose(sto["train"]["loss"], dev["train"]["loss"], rtol=1e-6)
  _close(sto["state"].params, dev["state"].params, rtol=1e-6, atol=1e-7)
  _close(sto["state"].batch_stats, dev["state"].batch_stats, rtol=1e-6, atol=1e-7)
  fresh = jax.device_get(train.create_state(cfg, train.make_mesh(cfg))[0])
  assert max(float(np.max(np.abs(a - b))) for a, b in
             zip(jax.tree.leaves(sto["state"].params), jax.tree.leaves(fresh.params))) > 1e-4
