"""Every committed study config loads, expands and plans at every scale."""

from __future__ import annotations

from pathlib import Path

import pytest

from graspjax import sweep as S

ROOT = Path(__file__).resolve().parents[1]
REF = S.DatasetRef("/nonexistent/dataset", None)
STUDIES = sorted(p for p in (ROOT / "experiments" / "configs").glob("study_*.py")
                 if p.name != "study_common.py")


CPU_ONLY = {"study_softfas", "study_recipe", "study_compute", "study_store"}  # studies without a graspnet scale


def test_compute_curve_shares_the_main_tables_trainings_at_its_recipe_budget():
  """The compute study's 1x rows are the main table's RealSense seed-0 trainings (no retrain);
  the other budgets train anew with their own step counts."""
  main = {(dict(t.labels)["method"], dict(t.labels)["camera"], t.experiment.seed): S.plan_trial(t, REF)
          for t in S.expand_trials(S.load_study(f"{ROOT}/experiments/configs/study_main.py:small"))}
  compute = {(dict(t.labels)["method"], dict(t.labels)["budget"]): S.plan_trial(t, REF)
             for t in S.expand_trials(S.load_study(f"{ROOT}/experiments/configs/study_compute.py:small"))}
  assert len(compute) == 6
  for method in ("AVN(RGB)+FAS", "Fang et al. (point cloud)"):
    assert compute[method, "1x"].train.key == main[method, "realsense", 0].train.key
    steps = [compute[method, b].train.train_config.steps for b in ("1/3x", "1x", "3x")]
    assert steps[0] * 3 == steps[1] and steps[1] * 3 == steps[2]


def test_the_store_study_reuses_the_main_tables_png_trainings():
  main = {(dict(t.labels)["method"], dict(t.labels)["camera"], t.experiment.seed): S.plan_trial(t, REF)
          for t in S.expand_trials(S.load_study(f"{ROOT}/experiments/configs/study_main.py:small"))}
  store = {(dict(t.labels)["input"], t.experiment.seed): S.plan_trial(t, REF)
           for t in S.expand_trials(S.load_study(f"{ROOT}/experiments/configs/study_store.py:small"))}
  for seed in (0, 1, 2):
    assert store["PNG", seed].train.key == main["AVN(RGB)+FAS", "realsense", seed].train.key
    cfg = store["store + device augmentation", seed].train.train_config
    assert cfg.data.store.endswith("small_realsense_train") and cfg.data.augment == "device"


def test_the_paper_studies_exist():
  names = {p.stem for p in STUDIES}
  assert {"study_main", "study_noise", "study_cross"} <= names
  assert {f"study_ablation_{k}" for k in ("views_angles", "loss", "fas", "friction", "visibility",
                                           "encoder")} <= names


@pytest.mark.parametrize("scale", ["tiny", "small", "graspnet"])
@pytest.mark.parametrize("path", STUDIES, ids=lambda p: p.stem)
def test_study_config_expands(path, scale):
  if path.stem in CPU_ONLY and scale == "graspnet":  # no graspnet scale
    with pytest.raises(ValueError, match="scale must be one of"):
      S.load_study(f"{path}:{scale}")
    return
  study = S.load_study(f"{path}:{scale}")
  trials = S.expand_trials(study)
  assert study.name.endswith(scale) and trials
  plans = [S.plan_trial(t, REF) for t in trials]
  for t in trials:
    e = t.experiment
    if e.source in ("pointnet", "ggcnn", "chu"):  # a comparator trains from its own config
      assert e.train_config.endswith(f"train_{e.source}_{scale}.py")
    elif e.source == "pointnet_fas":  # the point-cloud comparator's network, the AVN's grid
      assert e.train_config.endswith(f"train_pointnet_{scale}.py")
      assert e.avh_grid_config.endswith(f"train_{scale}.py")
    elif path.stem == "study_softfas":  # fine-tunes through the soft-FAS trainer
      assert e.train_config.split(":")[0].endswith(f"train_softfas_{scale}.py")
    else:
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
  assert combos == {(c, s) for c in ("realsense", "kinect")
                    for s in ("avn", "random", "gt", "pointnet", "ggcnn", "chu", "pointnet_fas")}
  methods = {dict(t.labels)["method"]: t for t in main}
  workspaces = {m: t.experiment.dump_set for m, t in methods.items()
                if t.experiment.source == "random"}
  assert workspaces == {"Random+FAS": (),
                        "Random+FAS (the paper's search)": ("fas.occlusion_thickness=0.0",),
                        "Random+FAS (workspace: plane)": ("frame.workspace=plane",),
                        "Random+FAS (workspace: GT, uses ground truth)": ("frame.workspace=gt",)}
  assert {t.experiment.seed for t in main} == {0, 1, 2}                 # every row with 3 seeds
  # the paper's-search AVN row is a dump of the same trained model as the default row
  trains = {(dict(t.labels)["method"], dict(t.labels)["camera"], t.experiment.seed):
            S.plan_trial(t, REF).train.key for t in main if t.experiment.source == "avn"}
  for (method, camera, seed), key in trains.items():
    if method == "AVN(RGB)+FAS (the paper's search)":
      assert key == trains["AVN(RGB)+FAS", camera, seed]
  assert all(t.experiment.train_camera == t.experiment.test_camera for t in main)
  noise = S.expand_trials(S.load_study(f"{ROOT}/experiments/configs/study_noise.py:small"))
  plans = [S.plan_trial(t, REF) for t in noise]
  # one AVN per modality and seed, and one point-cloud network per seed
  assert len({p.train.key for p in plans if p.train}) == 3 * 3 + 3
  assert {t.experiment.source for t in noise} == {"avn", "random", "pointnet"}
  sigmas = {t.experiment.test_depth_noise for t in noise}
  assert 0.0 in sigmas and len(sigmas) >= 4
  cross = S.expand_trials(S.load_study(f"{ROOT}/experiments/configs/study_cross.py:small"))
  assert {(t.experiment.source, t.experiment.train_camera, t.experiment.test_camera) for t in cross} == {
    (s, a, b) for s in ("avn", "pointnet") for a in ("realsense", "kinect") for b in ("realsense", "kinect")}


def test_fang_orientations_row_reuses_the_point_cloud_network_on_the_avn_grid():
  """The main study's "Fang orientations + FAS" row adds no training (its train stage is the
  point-cloud comparator row's) and searches the AVN rows' AVH grid."""
  for scale in ("small", "graspnet"):
    trials = S.expand_trials(S.load_study(f"{ROOT}/experiments/configs/study_main.py:{scale}"))
    plans = {(dict(t.labels)["method"], dict(t.labels)["camera"], t.experiment.seed):
             S.plan_trial(t, REF) for t in trials}
    rows = [k for k in plans if k[0] == "Fang orientations + FAS"]
    assert len(rows) == 2 * 3
    for _, camera, seed in rows:
      plan = plans["Fang orientations + FAS", camera, seed]
      assert plan.train.key == plans["Fang et al. (point cloud)", camera, seed].train.key
      avn = plans["AVN(RGB)+FAS", camera, seed].dump.dump_config
      hybrid = plan.dump.dump_config
      assert hybrid.source == "pointnet_fas" and hybrid.image_wh == avn.image_wh
      assert (hybrid.detector.num_views, hybrid.detector.num_angles) == (
        avn.detector.num_views, avn.detector.num_angles)


def test_label_ablations_have_three_seeds_and_share_the_default_model():
  """The visibility and friction studies run seeds 0-2 like the loss study, and their default
  row (visibility on) is the loss study's BCE model of the same seed: one stage, not a retrain."""
  def plans(name):
    trials = S.expand_trials(S.load_study(f"{ROOT}/experiments/configs/{name}.py:small"))
    return {(dict(t.labels)[axis], t.experiment.seed): S.plan_trial(t, REF).train.key
            for t in trials for axis in (name.rsplit("_", 1)[1],)}
  loss, visibility, friction = (plans(f"study_ablation_{k}") for k in ("loss", "visibility", "friction"))
  for study in (loss, visibility, friction):
    assert {seed for _, seed in study} == {0, 1, 2}
  for seed in (0, 1, 2):
    assert visibility["on", seed] == loss["bce", seed]
    assert visibility["off", seed] != loss["bce", seed]
  assert len(set(friction.values())) == len(friction) == 9   # 3 thresholds x 3 seeds


@pytest.mark.parametrize("path", STUDIES, ids=lambda p: p.stem)
def test_study_overrides_resolve_into_the_stages_configs(path):
  """Every train./tables./dump./evaluate. override of every trial resolves into its stage's
  typed config (planning refuses unknown fields), with the trial's camera and seed."""
  for scale in ("small", "graspnet"):
    if path.stem in CPU_ONLY and scale == "graspnet":
      continue
    for t in S.expand_trials(S.load_study(f"{path}:{scale}")):
      plan = S.plan_trial(t, REF)
      e = t.experiment
      if plan.train is not None:
        cfg = plan.train.train_config
        assert cfg.data.camera == e.train_camera and cfg.seed == e.seed
        assert plan.train.spec()["config"]["train"]["data"]["dataset"] == ""   # no path in the key
      assert plan.dump.dump_config.source == e.source and plan.dump.dump_config.camera == e.test_camera
      if e.source == "gt" and any(o.startswith("labels.value=") for o in e.dump_set):
        assert plan.dump.dump_config.labels.value == "friction"


def test_an_unknown_override_is_refused_when_planning():
  study = S.load_study(f"{ROOT}/experiments/configs/study_main.py:small")
  with pytest.raises(S.SweepError, match="no_such_field"):
    [S.plan_trial(t, REF) for t in S.expand_trials(study, ["train.model.no_such_field=1"])]
