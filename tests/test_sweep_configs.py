"""Every committed study config loads, expands and plans at every scale."""

from __future__ import annotations

from pathlib import Path

import pytest

from graspjax import sweep as S

ROOT = Path(__file__).resolve().parents[1]
STUDIES = sorted(p for p in (ROOT / "experiments" / "configs").glob("study_*.py")
                 if p.name != "study_common.py")


def test_the_paper_studies_exist():
  names = {p.stem for p in STUDIES}
  assert {"study_main", "study_noise", "study_cross"} <= names
  assert {f"study_ablation_{k}" for k in ("views_angles", "loss", "fas", "friction", "visibility",
                                           "encoder")} <= names


@pytest.mark.parametrize("scale", ["tiny", "small", "graspnet"])
@pytest.mark.parametrize("path", STUDIES, ids=lambda p: p.stem)
def test_study_config_expands(path, scale):
  study = S.load_study(f"{path}:{scale}")
  trials = S.expand_trials(study)
  assert study.name.endswith(scale) and trials
  plans = [S.plan_trial(t) for t in trials]
  for t in trials:
    e = t.experiment
    assert e.train_config.endswith(f"train_{scale}.py")
    assert set(e.splits) <= set(S.SPLITS)
    if scale == "graspnet":
      assert e.dataset_preset == ""            # the real dataset is never "built"
    else:
      assert e.dataset_preset == scale
  # tables and plots only name keys the records have
  keys = {a.name for a in study.axes} | {k for t in study.trials for k, _ in t.labels}
  keys |= {"trial", "split", "metric"}
  for table in study.tables:
    assert set(table.rows) | set(table.cols) <= keys, table
  for plot in study.plots:
    assert {k for k in (plot.x, plot.series, plot.rows, plot.cols) if k} <= keys, plot
  # identical train stages are shared: never more trainings than trials that need one
  trains = {p.train.key for p in plans if p.train is not None}
  assert len(trains) <= sum(p.train is not None for p in plans)


def test_main_and_noise_studies_have_the_papers_shape():
  main = S.expand_trials(S.load_study(f"{ROOT}/experiments/configs/study_main.py:small"))
  combos = {(dict(t.labels)["camera"], t.experiment.source) for t in main}
  assert combos == {(c, s) for c in ("realsense", "kinect") for s in ("avn", "random", "gt")}
  assert all(t.experiment.train_camera == t.experiment.test_camera for t in main)
  noise = S.expand_trials(S.load_study(f"{ROOT}/experiments/configs/study_noise.py:small"))
  plans = [S.plan_trial(t) for t in noise]
  assert len({p.train.key for p in plans if p.train}) == 3       # one AVN per modality
  sigmas = {t.experiment.test_depth_noise for t in noise}
  assert 0.0 in sigmas and len(sigmas) >= 4
  cross = S.expand_trials(S.load_study(f"{ROOT}/experiments/configs/study_cross.py:small"))
  assert {(t.experiment.train_camera, t.experiment.test_camera) for t in cross} == {
    (a, b) for a in ("realsense", "kinect") for b in ("realsense", "kinect")}


@pytest.mark.parametrize("path", STUDIES, ids=lambda p: p.stem)
def test_study_overrides_name_real_config_fields(path):
  """Every train./tables./dump. override of every trial is a field of its stage's config."""
  train = pytest.importorskip("graspjax.train", reason="graspjax.train not available")
  from graspjax import config as config_lib
  from graspjax import detector, labels
  from graspjax.data import tables

  for scale in ("small", "graspnet"):
    for t in S.expand_trials(S.load_study(f"{path}:{scale}")):
      plan = S.plan_trial(t)
      if plan.train is not None:
        sets = [f"{plan.train.spec['dataset_field']}=/x", f"{plan.train.spec['tables_field']}=/y"]
        cfg = config_lib.apply_overrides(train.TrainConfig(), sets + plan.train.spec["set"])
        assert cfg.data.camera == t.experiment.train_camera and cfg.seed == t.experiment.seed
      config_lib.apply_overrides(tables.TableConfig(), t.experiment.tables_set)
      label_sets = [o[len("labels."):] for o in t.experiment.dump_set if o.startswith("labels.")]
      assert not label_sets or t.experiment.source == "gt"  # dump refuses them otherwise
      config_lib.apply_overrides(labels.LabelConfig(), label_sets)
      config_lib.apply_overrides(detector.DetectorConfig(),
                                 [o for o in t.experiment.dump_set if not o.startswith("labels.")])
