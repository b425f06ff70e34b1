"""The comparators' harness: a registered trainer and predictor run through `graspjax train`,
`graspjax dump`, `graspjax predict` and a sweep trial exactly like the AVN does."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest

from graspjax import cli, grasps, inference
from graspjax import registry as models
from graspjax import sweep as S

ROOT = Path(__file__).resolve().parents[1]


@dataclasses.dataclass(frozen=True)
class FakeData:
  dataset: str = ""
  camera: str = "realsense"
  tables: str = ""


@dataclasses.dataclass(frozen=True)
class FakeConfig:
  """A comparator's config: the harness fills data.dataset/camera/tables and seed."""

  data: FakeData = FakeData()
  seed: int = 0
  offset: float = 0.05


def fake_train(config: FakeConfig, workdir) -> dict:
  from graspjax import config as config_lib

  Path(workdir).mkdir(parents=True, exist_ok=True)
  (Path(workdir) / "config.json").write_text(config_lib.to_json(config))
  (Path(workdir) / "checkpoints" / "1").mkdir(parents=True, exist_ok=True)
  return {"step": 1, "train": {"loss": 0.0}, "eval": {}}


def fake_predictor(workdir: str, overrides=()):
  """One grasp straight ahead of the median valid depth, scored by ``offset``."""
  offset = float(dict(o.split("=") for o in overrides).get("offset", 0.05))

  def predict(rgb, depth, K):
    assert rgb.dtype == np.uint8 and depth.shape == rgb.shape[:2] and K.shape == (3, 3)
    z = float(np.median(depth[depth > 0]))
    g = np.zeros((1, 17), np.float32)
    g[0, :4] = [offset, 0.05, 0.02, 0.02]
    g[0, 4:13] = np.array([[0, 0, 1], [1, 0, 0], [0, 1, 0]], np.float32).T.ravel()
    g[0, 13:16] = [0.0, 0.0, z]
    g[0, 16] = -1
    return g

  return predict


@pytest.fixture()
def registered(monkeypatch):
  monkeypatch.setitem(models.TRAINERS, f"{__name__}.FakeConfig", f"{__name__}:fake_train")
  monkeypatch.setitem(models.PREDICTORS, "fake", f"{__name__}:fake_predictor")


def test_comparator_sources_dump_predict_and_refuse_without_checkpoint(registered, tmp_path, tiny_dataset, capsys):
  run = tmp_path / "run"
  assert models.train(FakeConfig(), run)["step"] == 1
  config = inference.resolve_dump_config("fake", "realsense", ["offset=0.3"], frames=2)
  assert config.predictor_set == ("offset=0.3",)
  out = tmp_path / "dump"
  inference.dump(tiny_dataset, [100], out, config, checkpoint=run, progress=False, log=None)
  for f in (0, 1):
    g = grasps.read_dump(grasps.dump_path(out, 100, "realsense", f))
    assert g.shape == (1, 17) and abs(g[0, 0] - 0.3) < 1e-6
  record = json.loads((out / "dump_config.json").read_text())
  assert record["source"] == "fake" and record["predictor_set"] == ["offset=0.3"]
  assert record["inputs"]["model"] and record["inputs"]["dataset"]
  with pytest.raises(inference.InputError, match="needs a checkpoint"):
    inference.dump(tiny_dataset, [100], tmp_path / "d2", config, progress=False, log=None)
  # the commands know the real comparators by name
  rc = cli.main(["dump", "--dataset", str(tiny_dataset), "--camera", "realsense", "--scenes", "100",
                 "--out", str(tmp_path / "d3"), "--source", "pointnet"])
  assert rc == 2 and "--checkpoint is required with --source pointnet" in capsys.readouterr().err
  assert set(models.PREDICTORS) >= {"pointnet", "ggcnn", "chu"}
  for name in models.TRAINERS.values():
    module, _, attr = name.partition(":")
    assert callable(getattr(__import__(module, fromlist=[attr]), attr)), name


def test_a_sweep_trial_trains_and_dumps_a_comparator(registered, tmp_path, tiny_dataset):
  cfg = tmp_path / "train_fake.py"
  cfg.write_text(f"from {__name__} import FakeConfig\n\ndef get_config(arg=''):\n  return FakeConfig()\n")
  study = S.StudyConfig(name="harness", base=S.ExperimentConfig(
    dataset=str(tiny_dataset), train_config=str(cfg), splits=("seen",), frames=1,
    candidates_like_train=False), trials=(S.Trial("fake", ("source=fake", "dump.offset=0.5", "seed=4")),))
  sweep = S.Sweep(study, tmp_path / "wd", progress=False)
  plan = sweep.plan(build=False)[0]
  assert plan.train.train_config.seed == 4 and plan.train.train_config.data.camera == "realsense"
  assert plan.dump.dump_config.predictor_set == ("offset=0.5",)
  # the train stage runs the registered trainer with the dataset and tables filled in
  ctx = sweep.context()
  resolved = plan.train.resolved(ctx)
  assert resolved.data.dataset == str(tiny_dataset) and resolved.data.tables.endswith("tables")
  S.run_stage(ctx, plan.train)
  S.run_stage(ctx, plan.dump)
  g = grasps.read_dump(grasps.dump_path(plan.dump.output(ctx), 100, "realsense", 0))
  assert abs(g[0, 0] - 0.5) < 1e-6


@pytest.mark.slow
def test_ggcnn_trains_dumps_and_scores_through_the_commands(tmp_path, tiny_dataset):
  """The real GG-CNN: 2 train steps by `graspjax train`, then dump + evaluate one frame."""
  tables = tmp_path / "tables"
  assert cli.main(["labels", "build", "--dataset", str(tiny_dataset), "--camera", "realsense",
                   "--out", str(tables)]) == 0
  run = tmp_path / "ggcnn"
  assert cli.main(["train", "--config", str(ROOT / "experiments/configs/train_ggcnn_tiny.py"),
                   "--workdir", str(run), "--set", f"data.dataset={tiny_dataset}",
                   "--set", f"data.tables={tables}", "--set", "steps=2",
                   "--set", "eval_split=test_seen"]) == 0  # the test preset has no val scene
  dump = tmp_path / "dump"
  assert cli.main(["dump", "--dataset", str(tiny_dataset), "--camera", "realsense", "--scenes", "100",
                   "--frames", "1", "--source", "ggcnn", "--checkpoint", str(run), "--out", str(dump),
                   "--quiet"]) == 0
  assert grasps.read_dump(grasps.dump_path(dump, 100, "realsense", 0)).shape[1] == 17
  assert cli.main(["evaluate", "--dataset", str(tiny_dataset), "--camera", "realsense", "--scenes", "100",
                   "--frames", "1", "--dump", str(dump), "--quiet"]) == 0


@pytest.mark.slow  # the default run keeps the sweep's Ray-against-local test
def test_evaluate_spreads_scenes_over_processes_with_the_same_results(tmp_path, tiny_dataset):
  from graspjax.data.graspnet import GraspNetDataset
  from graspjax.evaluation import scoring

  dump = tmp_path / "dump"
  config = inference.resolve_dump_config("random", "realsense", ["top_n=100"], image_wh=(128, 96),
                                         frames=1)
  inference.dump(tiny_dataset, [0, 100], dump, config, progress=False, log=None)
  ds = GraspNetDataset(tiny_dataset, "realsense")
  here = scoring.score_dump(ds, dump, [0, 100], frames=1, progress=False)
  spread = scoring.score_dump(ds, dump, [0, 100], frames=1, progress=False, engine="local:2")
  assert spread["per_scene"] == here["per_scene"] and spread["AP"] == here["AP"]
  assert spread["per_image"] == here["per_image"]


def test_the_planar_avn_control_row_keeps_only_rectangle_classes():
  import jax
  import jax.numpy as jnp
  from test_fas_scenes import synthetic_frame

  from graspjax import geometry
  from graspjax.planar.rectangles import planar_view_mask
  from graspjax.search import detector

  depth, K, _ = synthetic_frame(0, hw=(96, 128))
  V, A = 20, 6
  keep = planar_view_mask(V, A, 8.11)
  assert 0 < keep.sum() < V * A
  kept_approaches = geometry.avn_approaches(V)[keep.reshape(V, A)[:, 0]]
  base = detector.DetectorConfig(num_views=V, num_angles=A, source="random", top_n=200)
  for cone, only_kept in ((0.0, False), (8.11, True)):
    cfg = dataclasses.replace(base, planar_cone_deg=cone)
    g = detector.detect(jnp.asarray(depth)[None], jnp.asarray(K)[None],
                        jnp.zeros((1, depth.shape[0] // 4, depth.shape[1] // 4, V * A)), cfg,
                        jax.random.key(0))
    arr = detector.to_arrays(g)[0]
    assert len(arr) > 0
    approach = arr[:, 4:13].reshape(-1, 3, 3)[:, :, 0]
    near = np.abs(approach @ kept_approaches.T).max(1) > 1 - 1e-5
    assert near.all() == only_kept


@dataclasses.dataclass(frozen=True)
class BarConfig(FakeConfig):
  """A config with a progress bar switch, as every trainer's has."""

  progress: bool = True


def test_a_quiet_sweep_trains_without_bars_and_resumes_either_way(monkeypatch, tmp_path):
  seen = []

  def train(config, workdir):
    seen.append(config.progress)
    return fake_train(config, workdir)

  monkeypatch.setitem(models.TRAINERS, f"{__name__}.BarConfig", f"{__name__}:fake_train")
  monkeypatch.setattr(models, "trainer", lambda config: train)
  run = tmp_path / "run"
  S.Library(progress=False).train(BarConfig(), run)
  S.Library(progress=True).train(BarConfig(), run)   # the same run, bars on
  assert seen == [False, True]
  with pytest.raises(ValueError, match="offset: 0.05 -> 0.1"):     # a real change still refused
    models.train(BarConfig(offset=0.1), run)


def test_a_killed_start_is_a_new_run(registered, tmp_path):
  # (each start's environment line is the training loop's: tests/test_training_loop.py)
  # a start killed before its config.json leaves only the environment line: still a new run
  fresh = tmp_path / "fresh"
  fresh.mkdir()
  (fresh / "environment.jsonl").write_text("{}\n")
  assert models.check_workdir(FakeConfig(), fresh) is False
  # a start that fails before its first checkpoint leaves nothing behind
  monkeypatch = pytest.MonkeyPatch()
  monkeypatch.setitem(models.TRAINERS, f"{__name__}.FakeConfig", f"{__name__}:failing_train")
  try:
    with pytest.raises(RuntimeError, match="boom"):
      models.train(FakeConfig(), tmp_path / "failed")
  finally:
    monkeypatch.undo()
  assert not (tmp_path / "failed").exists() or not any((tmp_path / "failed").iterdir())


def failing_train(config, workdir):
  raise RuntimeError("boom")


def test_a_run_saved_before_a_field_existed_continues_and_other_kinds_are_refused(tmp_path):
  """A config.json without a field the config class gained since (say ``offset``) holds that
  field at its default: the run continues. One with a field the class lacks, or without a
  whole component (``data``), is another kind of run."""
  run = tmp_path / "run"
  run.mkdir()
  full = json.loads(json.dumps(dataclasses.asdict(FakeConfig())))
  (run / "config.json").write_text(json.dumps({k: v for k, v in full.items() if k != "offset"}))
  assert models.check_workdir(FakeConfig(), run) is True
  with pytest.raises(ValueError, match=r"offset: 0.05 -> 0.1"):
    models.check_workdir(FakeConfig(offset=0.1), run)
  (run / "config.json").write_text(json.dumps({**full, "retired": 1}))
  with pytest.raises(ValueError, match="another kind of config"):
    models.check_workdir(FakeConfig(), run)
  (run / "config.json").write_text(json.dumps({k: v for k, v in full.items() if k != "data"}))
  with pytest.raises(ValueError, match="another kind of config"):
    models.check_workdir(FakeConfig(), run)
