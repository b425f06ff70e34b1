"""The one training loop (graspjax/training/loop.py) under every trainer.

For each of the five trainers (the AVN, the soft-FAS fine-tuning, Fang et al.'s point-cloud
network, GG-CNN, Chu et al.), on tiny configs and a few steps:

* 4 fake CPU devices (of the 8 the tests start) take the same first steps as 1 device on
  the same global batch, and environment.jsonl records the 4-device mesh;
* a training killed at a chosen step (an exception from a hooked step) and started again
  ends with the parameters of an uninterrupted run, bit for bit (one device);
* a NaN loss stops the run with NonFiniteLossError naming the step;
* metrics.jsonl and environment.jsonl get one line per event and per start;
* a start that fails before its first checkpoint leaves nothing in its workdir, and a
  restore that fails writes nothing.
"""

import dataclasses
import json
import re

import jax
import numpy as np
import pytest
from test_planar_train import CHU, GG
from test_pointnet_train import TEST_MODEL
from test_softfas_train import softfas_config
from test_train_common import tiny_config

from graspjax import registry
from graspjax.avn import softfas_trainer as S
from graspjax.avn import trainer as avn_trainer
from graspjax.avn.trainer import OptimConfig
from graspjax.planar import trainer as planar_trainer
from graspjax.pointnet import trainer as pointnet_trainer
from graspjax.pointnet.targets import TargetConfig
from graspjax.training import loop

KINDS = ["avn", "softfas", "pointnet", "ggcnn", "chu"]
DATA_KINDS = {"pointnet", "ggcnn", "chu"}
# the 4-device, kill/resume and NaN cases of the comparators and the soft-FAS fine-tuning run
# with the slow tests; the default run keeps the AVN's (the loop is one code path; the other
# trainers' own test files still train, resume and restore them through it)
HEAVY = {"softfas", "pointnet", "ggcnn", "chu"}
KINDS_HEAVY_SLOW = [pytest.param(k, marks=pytest.mark.slow) if k in HEAVY else k for k in KINDS]


@pytest.fixture(scope="module")
def planar_tables(tiny_dataset, tmp_path_factory):
  from graspjax.data import tables

  out = tmp_path_factory.mktemp("loop_tables")
  tables.build_tables(tiny_dataset, "realsense", [0, 100], out_dir=out, progress=False)
  return out


@pytest.fixture
def data(request):
  """(dataset, tables) for the trainers that read the test dataset, else None."""
  if request.node.callspec.params["kind"] not in DATA_KINDS:
    return None
  return request.getfixturevalue("tiny_dataset"), request.getfixturevalue("planar_tables")


def make_config(kind, data, *, devices=1, steps=4, batch=4):
  """The tiny config of ``kind``: ``steps`` steps, metrics every step, a checkpoint every 2,
  global batch ``batch`` over ``devices`` devices, no held-out evaluation."""
  common = {"steps": steps, "log_every": 1, "checkpoint_every": 2, "mesh_shape": (devices,)}
  if kind == "avn":
    return tiny_config(f"steps={steps}", "log_every=1", "checkpoint_every=2", f"mesh_shape=[{devices}]",
                       f"data.batch_size={batch}", "optim.learning_rate=1e-2")
  if kind == "softfas":
    return softfas_config(f"steps={steps}", "log_every=1", "checkpoint_every=2", f"mesh_shape=[{devices}]",
                          f"data.batch_size={batch}", "softfas.fas.window=16", "eval_split=",
                          variant="dims")
  dataset, tables = data
  if kind == "pointnet":
    return pointnet_trainer.PointNetTrainConfig(
      model=TEST_MODEL, targets=TargetConfig(min_object_points=3, min_grasp_points=6),
      data=pointnet_trainer.DataConfig(dataset=str(dataset), camera="kinect", split="train", frames=4,
                                       frame_stride=64, batch_size=batch, workers=1),
      optim=OptimConfig(learning_rate=3e-3, schedule="constant"), progress=False, **common)
  base = GG if kind == "ggcnn" else CHU
  pipe = dataclasses.replace(base.data, dataset=str(dataset), camera="realsense", tables=str(tables),
                             frames=(0, 1, 2, 3), batch_size=batch)
  return dataclasses.replace(base, data=pipe, eval_split="", **common)


def make_trainer(config) -> loop.Trainer:
  """The trainer of ``config`` as its train function builds it."""
  if isinstance(config, S.SoftFASTrainConfig):
    return avn_trainer.make_trainer(config, make_state=S.create_state, make_step=S.make_train_step)
  if isinstance(config, avn_trainer.TrainConfig):
    return avn_trainer.make_trainer(config)
  if isinstance(config, pointnet_trainer.PointNetTrainConfig):
    return pointnet_trainer.make_trainer(config)
  return planar_trainer.make_trainer(config)


def restore_params(kind, workdir) -> dict:
  """``{'params', 'batch_stats'}`` of a finished run of ``kind`` (first local device)."""
  if kind in ("avn", "softfas"):
    return jax.device_get(avn_trainer.restore_for_inference(workdir).variables)
  module = pointnet_trainer if kind == "pointnet" else planar_trainer
  return jax.device_get(module.restore(workdir)[1])


class Killed(Exception):
  """Stands for a SIGKILL: raised from the step hook."""


def hooked(trainer: loop.Trainer, at: int, what: str) -> loop.Trainer:
  """``trainer`` whose step number ``at`` (1-based, counted from step 0 of the run) raises
  :class:`Killed` (``what='kill'``) or returns a NaN loss (``what='nan'``)."""
  step = trainer.train_step

  def hook(state, batch, rng):
    number = int(jax.device_get(state.step)) + 1
    if number == at and what == "kill":
      raise Killed(f"killed at step {at}")
    state, metrics = step(state, batch, rng)
    if number == at and what == "nan":
      metrics = {**metrics, "loss": np.float32(np.nan)}
    return state, metrics

  return dataclasses.replace(trainer, train_step=hook)


def lines(path):
  return [json.loads(x) for x in path.read_text().splitlines()]


def leaves(state):
  tree = {"params": state.params, "batch_stats": state.batch_stats}
  return [np.asarray(x) for x in jax.tree.leaves(jax.device_get(tree))]


@pytest.fixture(scope="module")
def uninterrupted(tmp_path_factory):
  """kind, data -> (result, workdir) of an uninterrupted 1-device run (made once per kind)."""
  runs = {}

  def get(kind, data):
    if kind not in runs:
      work = tmp_path_factory.mktemp(f"uninterrupted_{kind}") / "run"
      config = make_config(kind, data)
      runs[kind] = (registry.train(config, work), work)
    return runs[kind]

  return get


@pytest.mark.parametrize("kind", KINDS_HEAVY_SLOW)
def test_four_devices_take_the_steps_of_one(kind, data, uninterrupted, tmp_path):
  _, one_work = uninterrupted(kind, data)
  config = make_config(kind, data, devices=4, steps=2)
  registry.train(config, tmp_path / "run")
  env = lines(tmp_path / "run" / "environment.jsonl")
  assert len(env) == 1 and env[0]["mesh"]["devices"] == 4 and env[0]["mesh"]["processes"] == 1
  assert env[0]["resumed_from"] is None and "started" in env[0]
  assert env[0]["packages"]["jax"] == jax.__version__ and env[0]["cpu_count"] >= 1
  assert lines(one_work / "environment.jsonl")[0]["mesh"]["devices"] == 1
  four = [x["loss"] for x in lines(tmp_path / "run" / "metrics.jsonl") if x["kind"] == "train"]
  ones = [x["loss"] for x in lines(one_work / "metrics.jsonl") if x["kind"] == "train"][:2]
  assert len(four) == 2 and np.all(np.isfinite(four))
  # the first step starts from the same state: only the order of the batch reductions differs;
  # after it, discrete choices (top views, thresholds) may amplify float32 rounding a little
  np.testing.assert_allclose(four[0], ones[0], rtol=2e-5)
  np.testing.assert_allclose(four[1], ones[1], rtol=5e-3)


@pytest.mark.parametrize("kind", KINDS_HEAVY_SLOW)
def test_killed_and_restarted_ends_where_an_uninterrupted_run_ends(kind, data, uninterrupted, tmp_path):
  reference, _ = uninterrupted(kind, data)
  config = make_config(kind, data)
  work = tmp_path / "run"
  # killed before the first checkpoint (step 2): the start leaves nothing behind
  with pytest.raises(Killed):
    loop.run(hooked(make_trainer(config), 2, "kill"), work)
  assert not work.exists()
  # killed after the checkpoint of step 2, in step 4
  with pytest.raises(Killed):
    loop.run(hooked(make_trainer(config), 4, "kill"), work)
  assert sorted(p.name for p in (work / "checkpoints").iterdir() if p.name.isdigit()) == ["2"]
  resumed = registry.train(config, work)
  assert resumed["step"] == 4
  for a, b in zip(leaves(resumed["state"]), leaves(reference["state"]), strict=True):
    np.testing.assert_array_equal(a, b)
  if kind == "softfas":
    np.testing.assert_array_equal(np.asarray(resumed["state"].gripper), np.asarray(reference["state"].gripper))
  env = lines(work / "environment.jsonl")
  assert [e["resumed_from"] for e in env] == [None, 2]  # the second start and the resume
  steps = [x["step"] for x in lines(work / "metrics.jsonl") if x["kind"] == "train"]
  assert steps == [1, 2, 3, 3, 4], steps  # once each, from process 0; step 3 again after the resume


@pytest.mark.parametrize("kind", KINDS_HEAVY_SLOW)
def test_a_nan_loss_stops_every_trainer_naming_the_step(kind, data, tmp_path):
  config = make_config(kind, data, steps=3)
  with pytest.raises(loop.NonFiniteLossError, match=r"non-finite training loss nan at step 3 \(workdir .*"
                                                    r"last checkpoint: step 2\)"):
    loop.run(hooked(make_trainer(config), 3, "nan"), tmp_path / "run")
  assert [x["step"] for x in lines(tmp_path / "run" / "metrics.jsonl")] == [1, 2]


def test_a_failed_restore_writes_nothing(tmp_path):
  config = make_config("avn", None, steps=2)
  work = tmp_path / "run"
  registry.train(config, work)
  before = {p.name: p.read_bytes() for p in work.iterdir() if p.is_file()}
  other = make_config("avn", None, steps=3)
  wider = dataclasses.replace(other, model=dataclasses.replace(other.model, width=16))  # other shapes
  with pytest.raises(Exception):  # noqa: B017 (whichever error the checkpoint layer raises)
    avn_trainer.train(wider, work)
  assert {p.name: p.read_bytes() for p in work.iterdir() if p.is_file()} == before


def test_every_trainer_gets_a_final_eval(tmp_path):
  """eval_every=0 still evaluates at the last step (the point-cloud trainer used not to)."""
  config = dataclasses.replace(make_config("avn", None, steps=2), eval_every=0, eval_split="test_seen",
                               eval_batches=1)
  out = avn_trainer.train(config, tmp_path / "run")
  evals = [x for x in lines(tmp_path / "run" / "metrics.jsonl") if x["kind"] == "eval"]
  assert [x["step"] for x in evals] == [2] and evals[0]["split"] == "random"
  assert out["eval"]["frames"] > 0


def test_the_cli_stops_on_a_nan_loss_with_status_3_and_leaves_nothing(tmp_path, capsys):
  from test_train_common import TINY_CONFIG, TINY_OVERRIDES

  from graspjax import cli

  sets = TINY_OVERRIDES + ["steps=4", "log_every=2", "mesh_shape=[1]", "optim.learning_rate=1e30",
                           "loss.kind=l2", "checkpoint_every=100"]
  argv = ["train", "--config", TINY_CONFIG, "--workdir", str(tmp_path / "run")]
  assert cli.main(argv + [a for o in sets for a in ("--set", o)]) == 3
  assert re.search(r"stopped: non-finite training loss .* at step [12] ", capsys.readouterr().err)
  assert not (tmp_path / "run").exists()  # failed before its first checkpoint: nothing left


def test_held_out_evaluation_never_shares_scenes_with_training():
  """eval_split must be disjoint from data.split (val against train, not against trainval),
  for the AVN and the comparators' configs alike."""
  from graspjax import config as config_lib  # noqa: PLC0415

  check_held_out = loop.check_held_out
  planar, pointnet, train = planar_trainer, pointnet_trainer, avn_trainer
  check_held_out("train", "val")
  check_held_out("trainval", "test_seen")
  check_held_out("trainval", "")
  for train_split, held_out in (("trainval", "val"), ("train", "train"), ("test", "seen")):
    with pytest.raises(config_lib.ConfigError, match="shares scenes with data.split"):
      check_held_out(train_split, held_out)
  base = train.TrainConfig()
  assert base.eval_split == "val" and base.data.split == "train"
  base.validate()
  with pytest.raises(config_lib.ConfigError, match="eval_split 'val' shares scenes"):
    dataclasses.replace(base, data=dataclasses.replace(base.data, split="trainval")).validate()
  g = planar.GGCNNTrainConfig()
  with pytest.raises(config_lib.ConfigError, match="shares scenes"):
    planar.validate(dataclasses.replace(g, data=dataclasses.replace(g.data, split="trainval")))
  pc = pointnet.PointNetTrainConfig()
  with pytest.raises(config_lib.ConfigError, match="shares scenes"):
    dataclasses.replace(pc, eval_split="val", data=dataclasses.replace(pc.data, split="trainval")).validate()
