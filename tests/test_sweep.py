"""The sweep runner: expansion, stage sharing, resumption after a kill, results, Ray.

The stages are run by a fake stage runner (written to a temp file) that records every
call and derives its metrics from what the stages really passed along (the dump reads the
train stage's marker, the evaluation reads the dump), so sharing and resumption are
checked on the data flow, not on a counter alone.
"""

from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from graspjax import config as config_lib
from graspjax import sweep as S

ROOT = Path(__file__).resolve().parents[1]

FAKE_RUNNER = '''
import hashlib, json, os, signal
from pathlib import Path

import cv2
import numpy as np

CALLS = os.environ["FAKE_SWEEP_CALLS"]
KILL_AFTER = int(os.environ.get("FAKE_SWEEP_KILL_AFTER", "0"))


def _record(kind, **info):
  with open(CALLS, "a") as f:
    f.write(json.dumps({"kind": kind, **info}, sort_keys=True) + "\\n")
  n = sum(1 for _ in open(CALLS))
  if KILL_AFTER and n >= KILL_AFTER:
    os.kill(os.getpid(), signal.SIGKILL)   # dies mid-stage: no result.json for this one


class FakeRunner:
  def make_dataset(self, preset, out, seed, log):
    for scene in (100, 130, 160):
      d = Path(out) / "scenes" / f"scene_{scene:04d}" / "realsense" / "depth"
      d.mkdir(parents=True, exist_ok=True)
      depth = np.full((6, 8), 500, np.uint16); depth[0, 0] = 0
      cv2.imwrite(str(d / "0000.png"), depth)
    (Path(out) / "preset.txt").write_text(preset)
    _record("dataset", preset=preset)
    return {"path": str(out)}

  def tables(self, dataset, camera, overrides, out, log):
    _record("tables", camera=camera)
    Path(out).mkdir(parents=True, exist_ok=True)
    (Path(out) / "tables.txt").write_text(camera)
    return {"tables": str(out)}

  def train(self, config, overrides, workdir, log):
    paths = dict(o.split("=", 1) for o in overrides if o.startswith(("data.dataset=", "data.tables=")))
    assert (Path(paths["data.dataset"]) / "preset.txt").is_file()
    assert (Path(paths["data.tables"]) / "tables.txt").read_text() in overrides[2]
    overrides = [o for o in overrides if not o.startswith(("data.dataset=", "data.tables="))]
    _record("train", overrides=overrides)
    Path(workdir).mkdir(parents=True, exist_ok=True)
    (Path(workdir) / "marker.json").write_text(json.dumps(sorted(overrides)))
    return {"workdir": str(workdir)}

  def dump(self, checkpoint, dataset, camera, splits, source, seed, overrides, out, log,
           image_wh="", **kw):
    assert bool(image_wh) == (source != "avn")
    if image_wh:
      assert overrides[0].startswith("num_views=") and overrides[1].startswith("num_angles=")
    trained = json.loads((Path(checkpoint) / "marker.json").read_text()) if checkpoint else None
    scenes = sorted(p.name for p in (Path(dataset) / "scenes").iterdir())
    depth = cv2.imread(str(Path(dataset) / "scenes" / scenes[0] / camera / "depth" / "0000.png"), -1)
    _record("dump", source=source, splits=splits, camera=camera)
    Path(out).mkdir(parents=True, exist_ok=True)
    (Path(out) / "dump.json").write_text(json.dumps({
      "trained": trained, "source": source, "splits": splits, "set": overrides,
      "noise": float(np.abs(depth[depth > 0].astype(float) - 500).mean())}))
    return {"dump": str(out)}

  def evaluate(self, dataset, dump, camera, splits, overrides, out, log):
    d = json.loads((Path(dump) / "dump.json").read_text())
    assert d["splits"] == splits
    _record("evaluate", splits=splits)
    per_split = {}
    for split in splits:
      text = json.dumps([d, split], sort_keys=True).encode()
      h = int(hashlib.sha1(text).hexdigest()[:6], 16) / 0xFFFFFF
      ap = {"avn": 30.0, "random": 5.0, "gt": 60.0}[d["source"]] + 5 * h - d["noise"]
      per_split[split] = {"AP": ap, "AP0.8": ap * 1.1, "AP0.4": ap / 1.2}
    Path(out).mkdir(parents=True, exist_ok=True)
    (Path(out) / "summary.json").write_text(json.dumps({"AP": 1.0, "AP0.8": 1.0, "AP0.4": 1.0,
                                                        "per_split": per_split}))
    from graspjax.sweep import read_metrics
    return read_metrics(Path(out))


def make():
  return FakeRunner()
'''


def _study_source(runner_path: Path, dataset: Path) -> str:
  return textwrap.dedent(f'''
    from graspjax.sweep import (Axis, AxisValue, ExperimentConfig, PlotSpec, StudyConfig,
                                TableSpec, Trial)

    def get_config(arg="noise"):
      base = ExperimentConfig(dataset={str(dataset)!r}, dataset_preset="tiny",
                              train_config="experiments/configs/train_tiny.py",
                              splits=("seen", "novel"))
      if arg == "noise":
        return StudyConfig(
          name="fake_noise", base=base, stage_runner={str(runner_path) + ":make"!r},
          axes=(Axis("modality", tuple(AxisValue(m, (f"train.avn.modality={{m}}",))
                                       for m in ("rgb", "depth"))),
                Axis("noise", tuple(AxisValue(f"{{s:g}}", (f"test_depth_noise={{s}}",))
                                    for s in (0.0, 0.002, 0.01)))),
          trials=(Trial("random", ("source=random",), (("modality", "random"), ("noise", "0"))),),
          tables=(TableSpec("AP vs noise", rows=("modality",), cols=("noise",), metrics=("AP",),
                            splits=("mean",)),),
          plots=(PlotSpec("noise", kind="line", x="noise", series="modality"),))
      return StudyConfig(
        name="fake_cross", base=base, stage_runner={str(runner_path) + ":make"!r},
        axes=(Axis("train_camera", (AxisValue("realsense", ("train_camera=realsense",)),
                                    AxisValue("kinect", ("train_camera=kinect",)))),
              Axis("test_camera", (AxisValue("realsense", ("test_camera=realsense",)),))),
        plots=(PlotSpec("cross", kind="heatmap", rows="train_camera", cols="test_camera",
                        splits=("seen", "mean")),))
  ''')


@pytest.fixture()
def fake(tmp_path, monkeypatch):
  runner = tmp_path / "fake_runner.py"
  runner.write_text(FAKE_RUNNER)
  study = tmp_path / "study_fake.py"
  study.write_text(_study_source(runner, tmp_path / "dataset"))
  calls = tmp_path / "calls.jsonl"
  monkeypatch.setenv("FAKE_SWEEP_CALLS", str(calls))
  monkeypatch.delenv("FAKE_SWEEP_KILL_AFTER", raising=False)
  return {"study": study, "calls": calls, "tmp": tmp_path}


def _calls(path: Path) -> list[dict]:
  return [json.loads(l) for l in path.read_text().splitlines()] if path.exists() else []


# ----------------------------------------------------------------------------- expansion


def test_expand_routes_overrides_and_names_trials():
  study = S.StudyConfig(
    name="t", base=S.ExperimentConfig(train_set=("a=1",)),
    axes=(S.Axis("loss", (S.AxisValue("l2", ("train.loss=l2",)), S.AxisValue("bce", ("train.loss=bce",)))),
          S.Axis("src", (S.AxisValue("gt", ("source=gt", "dump.fas.widths=[0.1]")),))),
    trials=(S.Trial("x", ("test_camera=kinect", "evaluate.k=3")),))
  trials = S.expand_trials(study, ["train.steps=5", "seed=7"])
  assert [t.name for t in trials] == ["x", "loss=l2__src=gt", "loss=bce__src=gt"]
  x, l2, bce = (t.experiment for t in trials)
  assert x.test_camera == "kinect" and x.evaluate_set == ("k=3",) and x.seed == 7
  assert x.train_set == ("a=1", "steps=5")
  assert l2.train_set == ("a=1", "steps=5", "loss=l2") and bce.train_set[-1] == "loss=bce"
  assert l2.source == "gt" and l2.dump_set == ("fas.widths=[0.1]",)
  assert dict(trials[2].labels) == {"loss": "bce", "src": "gt"}


def test_expand_errors_name_the_problem():
  base = S.StudyConfig(name="t", trials=(S.Trial("a", ("sourc=gt",)),))
  with pytest.raises(S.SweepError, match="sourc"):
    S.expand_trials(base)
  with pytest.raises(S.SweepError, match="expected one of"):
    S.expand_trials(S.StudyConfig(name="t", trials=(S.Trial("a", ("source=oracle",)),)))
  with pytest.raises(S.SweepError, match="duplicate trial name 'a'"):
    S.expand_trials(S.StudyConfig(name="t", trials=(S.Trial("a"), S.Trial("a"))))
  with pytest.raises(S.SweepError, match="unknown split"):
    S.expand_trials(S.StudyConfig(name="t", trials=(S.Trial("a", ("splits=['train']",)),)))
  with pytest.raises(S.SweepError, match="no trials"):
    S.expand_trials(S.StudyConfig(name="t"))


def test_plan_shares_train_and_noisy_stages_and_skips_training_without_avn(fake):
  study = S.load_study(f"{fake['study']}:noise")
  plans = [S.plan_trial(t) for t in S.expand_trials(study)]
  assert len(plans) == 7
  trains = {p.trial.name: p.train for p in plans}
  assert trains["random"] is None
  by_mod = {}
  for p in plans[1:]:
    by_mod.setdefault(dict(p.trial.labels)["modality"], set()).add(p.train.key)
  assert all(len(v) == 1 for v in by_mod.values()) and len(set.union(*by_mod.values())) == 2
  noisy = {}
  for p in plans[1:]:
    noisy.setdefault(dict(p.trial.labels)["noise"], set()).add(p.noisy.key if p.noisy else None)
  assert noisy["0"] == {None} and len(noisy["0.002"]) == 1 and len(noisy["0.01"]) == 1
  assert noisy["0.002"] != noisy["0.01"]
  # the dump of a trained trial depends on its train stage; different splits differ
  p = plans[1]
  assert p.dump.spec["model"] == p.train.key and p.dump.spec["splits"] == ["seen", "novel"]
  assert p.evaluation.spec["dump"] == p.dump.key


# ----------------------------------------------------------------------------- running


def test_local_run_writes_results_and_runs_each_shared_stage_once(fake):
  study = S.load_study(f"{fake['study']}:noise")
  wd = fake["tmp"] / "wd"
  results = S.Sweep(study, wd, progress=False).run()
  calls = _calls(fake["calls"])
  kinds = [c["kind"] for c in calls]
  assert kinds.count("dataset") == 1 and kinds.count("tables") == 1
  assert kinds.count("train") == 2                       # one per modality, shared by 3 noise levels
  assert kinds.count("dump") == 7 and kinds.count("evaluate") == 7   # one per trial, all splits
  assert {tuple(c["overrides"][-1:]) for c in calls if c["kind"] == "train"} == {
    ("avn.modality=rgb",), ("avn.modality=depth",)}
  by = {r["trial"]: r for r in results}
  # the noise really reached the dumped depth: AP falls with sigma in the fake metric
  rgb = [by[f"modality=rgb__noise={s}"]["metrics"]["seen"]["AP"] for s in ("0", "0.002", "0.01")]
  assert rgb[0] > rgb[1] > rgb[2]
  assert by["random"]["metrics"]["seen"]["AP"] < min(rgb[:2])
  # per-trial files: resolved config before, result after
  cfg = json.loads((wd / "trials" / "modality=depth__noise=0.01" / "config.json").read_text())
  assert cfg["experiment"]["test_depth_noise"] == 0.01
  assert "avn.modality=depth" in cfg["experiment"]["train_set"]
  assert config_lib.from_dict(S.ExperimentConfig, cfg["experiment"]).test_depth_noise == 0.01
  rows = list(csv.DictReader(open(wd / "results.csv")))
  assert len(rows) == 7 * 3                               # 2 splits + mean per trial
  assert {r["split"] for r in rows} == {"seen", "novel", "mean"}
  md = (wd / "results.md").read_text()
  assert "| modality | 0 | 0.002 | 0.01 |" in md and "| random | " in md
  png = (wd / "plots" / "noise.png").read_bytes()
  assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 5000
  # a second run does nothing at all
  n = len(calls)
  again = S.Sweep(study, wd, progress=False).run()
  assert len(_calls(fake["calls"])) == n and again == results
  # a changed setting reruns only the stages it changes, and the trial results follow
  changed = S.Sweep(study, wd, ["dump.top_n=5"], progress=False).run()
  new_kinds = [c["kind"] for c in _calls(fake["calls"])[n:]]
  assert sorted(set(new_kinds)) == ["dump", "evaluate"] and len(new_kinds) == 14
  assert {r["trial"]: r["metrics"] for r in changed} != {r["trial"]: r["metrics"] for r in results}


def test_kill_and_rerun_finishes_only_the_remaining_work(fake, monkeypatch):
  """SIGKILL the `graspjax sweep` process in the middle of a stage, then rerun it."""
  env = {**os.environ, "FAKE_SWEEP_KILL_AFTER": "9", "JAX_PLATFORMS": "cpu"}
  wd = fake["tmp"] / "wd"
  cmd = [sys.executable, "-m", "graspjax", "sweep", f"{fake['study']}:noise", "--workdir", str(wd)]
  proc = subprocess.run(cmd, env=env, capture_output=True, text=True, cwd=ROOT, timeout=300)
  assert proc.returncode == -signal.SIGKILL, proc.stderr
  first = _calls(fake["calls"])
  assert len(first) == 9 and not (wd / "results.csv").exists()
  done_before = {p.parent.name for p in (wd / "stages").glob("*/result.json")}
  trials_before = {p.parent.name for p in (wd / "trials").glob("*/result.json")}
  assert 0 < len(trials_before) < 7
  env.pop("FAKE_SWEEP_KILL_AFTER")
  proc = subprocess.run(cmd, env=env, capture_output=True, text=True, cwd=ROOT, timeout=300)
  assert proc.returncode == 0, proc.stderr
  second = _calls(fake["calls"])[len(first):]
  # the killed stage runs again; nothing that had finished does
  assert len(first) - 1 + len(second) == 1 + 1 + 2 + 7 + 7
  stages_after = {p.parent.name for p in (wd / "stages").glob("*/result.json")}
  assert done_before < stages_after
  # the same results as an uninterrupted sweep
  monkeypatch.setenv("FAKE_SWEEP_CALLS", str(fake["tmp"] / "calls2.jsonl"))
  fresh = S.Sweep(S.load_study(f"{fake['study']}:noise"), fake["tmp"] / "wd2", progress=False).run()
  resumed = json.loads((wd / "results.json").read_text())["trials"]
  strip = lambda rs: {r["trial"]: r["metrics"] for r in rs}  # noqa: E731
  assert strip(resumed) == strip(fresh)


def test_cross_domain_heatmap_and_dry_run(fake):
  wd = fake["tmp"] / "cross"
  proc = subprocess.run([sys.executable, "-m", "graspjax", "sweep", f"{fake['study']}:cross",
                         "--workdir", str(wd), "--dry-run"], capture_output=True, text=True,
                        cwd=ROOT, timeout=120, env={**os.environ, "JAX_PLATFORMS": "cpu"})
  assert proc.returncode == 0, proc.stderr
  assert "2 trials, 9 distinct stages" in proc.stdout
  assert proc.stdout.count("[todo]") == 2 * 5 and "[done]" not in proc.stdout
  assert not _calls(fake["calls"])
  S.Sweep(S.load_study(f"{fake['study']}:cross"), wd, progress=False).run()
  assert (wd / "plots" / "cross.png").stat().st_size > 5000
  rows = list(csv.DictReader(open(wd / "results.csv")))
  assert {(r["train_camera"], r["test_camera"]) for r in rows} == {
    ("realsense", "realsense"), ("kinect", "realsense")}


def test_missing_dataset_without_preset_is_a_clear_error(fake):
  study = S.StudyConfig(name="m", base=S.ExperimentConfig(dataset=str(fake["tmp"] / "nope")),
                        trials=(S.Trial("a", ("source=gt",)),),
                        stage_runner=f"{fake['tmp'] / 'fake_runner.py'}:make")
  with pytest.raises(S.SweepError, match="does not exist and the study sets no dataset_preset"):
    S.Sweep(study, fake["tmp"] / "wd", progress=False).run()


def test_ray_engine_matches_local(fake, monkeypatch):
  ray = pytest.importorskip("ray", reason="ray is not installed (pip install 'graspjax[ray]')")
  study = S.load_study(f"{fake['study']}:cross")
  local = S.Sweep(study, fake["tmp"] / "local", progress=False).run()
  monkeypatch.setenv("FAKE_SWEEP_CALLS", str(fake["tmp"] / "calls_ray.jsonl"))
  ray.init(num_cpus=1, include_dashboard=False, log_to_driver=False)
  try:
    remote = S.Sweep(study, fake["tmp"] / "ray", progress=False).run(engine="ray")
  finally:
    ray.shutdown()
  calls = _calls(fake["tmp"] / "calls_ray.jsonl")
  assert [c["kind"] for c in calls].count("train") == 2
  assert {r["trial"]: r["metrics"] for r in remote} == {r["trial"]: r["metrics"] for r in local}
  assert (fake["tmp"] / "ray" / "results.csv").is_file()


# ----------------------------------------------------------------------------- pieces


def test_add_depth_noise_only_touches_valid_test_depth(tmp_path):
  cv2 = pytest.importorskip("cv2")
  src = tmp_path / "src"
  rng = np.random.default_rng(0)
  for scene in (5, 100, 131):
    for cam in ("realsense", "kinect"):
      d = src / "scenes" / f"scene_{scene:04d}" / cam / "depth"
      d.mkdir(parents=True)
      depth = rng.integers(300, 900, (40, 50)).astype(np.uint16)
      depth[:5] = 0
      cv2.imwrite(str(d / "0000.png"), depth)
      (d.parent / "rgb").mkdir()
      (d.parent / "rgb" / "0000.png").write_bytes(b"x")
  (src / "models").mkdir()
  out = tmp_path / "noisy"
  info = S.add_depth_noise(src, out, "realsense", ["seen", "similar"], 0.01, seed=3, progress=False)
  assert info["scenes"] == [100, 131] and info["frames"] == 2
  for scene in (100, 131):
    a = cv2.imread(str(src / f"scenes/scene_{scene:04d}/realsense/depth/0000.png"), -1).astype(float)
    b = cv2.imread(str(out / f"scenes/scene_{scene:04d}/realsense/depth/0000.png"), -1).astype(float)
    assert np.all(b[:5] == 0) and np.all(b[5:] > 0)
    diff = (b - a)[5:]
    assert abs(diff.std() - 10.0) < 1.5 and abs(diff.mean()) < 1.5
    assert (out / f"scenes/scene_{scene:04d}/realsense/rgb").is_symlink()
    assert (out / f"scenes/scene_{scene:04d}/kinect").is_symlink()
  assert (out / "scenes/scene_0005").is_symlink() and (out / "models").is_symlink()
  again = tmp_path / "again"
  S.add_depth_noise(src, again, "realsense", ["seen", "similar"], 0.01, seed=3, progress=False)
  assert (again / "scenes/scene_0100/realsense/depth/0000.png").read_bytes() == (
    out / "scenes/scene_0100/realsense/depth/0000.png").read_bytes()


def test_read_metrics_prefers_summary_json(tmp_path):
  (tmp_path / "a").mkdir()
  (tmp_path / "a" / "per_object.json").write_text(json.dumps({"AP": 1.0, "AP0.8": 2.0, "AP0.4": 3.0}))
  (tmp_path / "a" / "summary.json").write_text(json.dumps({
    "AP": 0.5, "AP0.8": 0.6, "AP0.4": 0.2, "scenes": [100],
    "per_split": {"seen": {"AP": 0.5, "AP0.8": 0.6, "AP0.4": 0.2, "scenes": 1}}}))
  m = S.read_metrics(tmp_path / "a")
  assert (m["AP"], m["AP0.8"], m["AP0.4"]) == (0.5, 0.6, 0.2)   # percent, never rescaled
  assert m["per_split"] == {"seen": {"AP": 0.5, "AP0.8": 0.6, "AP0.4": 0.2}}
  (tmp_path / "c").mkdir()
  (tmp_path / "c" / "summary.json").write_text(json.dumps({"ap": 1}))
  with pytest.raises(S.SweepError, match="AP, AP0.8, AP0.4"):
    S.read_metrics(tmp_path / "c")


def test_markdown_pivot_table():
  results = [
    {"trial": "a", "labels": {"m": "rgb", "cam": "k"}, "metrics": {"seen": {"AP": 10, "AP0.8": 12, "AP0.4": 3},
                                                        "novel": {"AP": 4, "AP0.8": 5, "AP0.4": 1}}},
    {"trial": "b", "labels": {"m": "depth", "cam": "k"}, "metrics": {"seen": {"AP": 8, "AP0.8": 9, "AP0.4": 2}}},
  ]
  rec = S.results_to_records(results)
  md = S.markdown_table(S.TableSpec("T", rows=("m",), cols=("split",), metrics=("AP",)), rec)
  lines = md.splitlines()
  assert lines[2] == "| m | seen | novel | mean |"
  assert lines[4] == "| rgb | 10.0 | 4.0 | 7.0 |"
  assert lines[5] == "| depth | 8.0 | - | 8.0 |"


def test_studies_sharing_a_stage_store_share_trainings(fake):
  noise = S.load_study(f"{fake['study']}:noise")
  cross = S.load_study(f"{fake['study']}:cross")
  store = fake["tmp"] / "store"
  S.Sweep(noise, fake["tmp"] / "n", progress=False, only=["modality=rgb__noise=0"], stages=store).run()
  # the cross study's realsense model has the same train stage iff its overrides match
  S.Sweep(cross, fake["tmp"] / "c", ["train.avn.modality=rgb"], progress=False,
          only=["train_camera=realsense__test_camera=realsense"], stages=store).run()
  kinds = [c["kind"] for c in _calls(fake["calls"])]
  assert kinds.count("train") == 1 and kinds.count("dataset") == 1
  assert not (fake["tmp"] / "c" / "stages").exists()


def test_frame_stride_spreads_the_scored_frames_and_reaches_every_stage(tmp_path):
  import dataclasses
  from graspjax.data.graspnet import frame_subset
  assert frame_subset(range(256), 4, 64) == [0, 64, 128, 192]
  assert frame_subset(range(256), 3) == [0, 1, 2]
  assert frame_subset([5, 0, 32], 0) == [0, 5, 32]
  assert frame_subset(range(10), 4, 4) == [0, 4, 8]  # only frames that exist
  with pytest.raises(ValueError, match="stride"):
    frame_subset(range(4), 2, 0)
  # the stride is in the dump / evaluate / noisy specs only when it is not 1 (stage keys of
  # earlier runs stay valid) and reaches the CLI runner's commands
  exp = S.ExperimentConfig(frames=4, test_depth_noise=0.01)
  plain = S.plan_trial(S.ResolvedTrial("t", exp, (), ()))
  strided = S.plan_trial(S.ResolvedTrial("t", dataclasses.replace(exp, frame_stride=64), (), ()))
  for a, b in ((plain.dump, strided.dump), (plain.evaluation, strided.evaluation),
               (plain.noisy, strided.noisy)):
    assert "frame_stride" not in a.spec and b.spec["frame_stride"] == 64 and a.key != b.key
  # add_depth_noise: only the strided subset gets noise, the rest are links
  cv2 = pytest.importorskip("cv2")
  src = tmp_path / "src"
  d = src / "scenes" / "scene_0100" / "realsense" / "depth"
  d.mkdir(parents=True)
  for f in range(8):
    cv2.imwrite(str(d / f"{f:04d}.png"), np.full((4, 4), 500, np.uint16))
  (src / "models").mkdir()
  info = S.add_depth_noise(src, tmp_path / "noisy", "realsense", ["seen"], 0.01, seed=0,
                           progress=False, frames=2, frame_stride=4)
  assert info["frames"] == 2
  out = tmp_path / "noisy" / "scenes" / "scene_0100" / "realsense" / "depth"
  assert sorted(p.name for p in out.iterdir() if not p.is_symlink()) == ["0000.png", "0004.png"]


def test_editing_the_train_config_file_changes_the_train_stage(tmp_path, monkeypatch):
  import dataclasses
  monkeypatch.chdir(tmp_path)
  (tmp_path / "cfg.py").write_text("STEPS = 10\n")
  exp = S.ExperimentConfig(train_config="cfg.py:arg")
  gt = dataclasses.replace(exp, source="gt")

  def keys():
    return (S.plan_trial(S.ResolvedTrial("t", exp, (), ())).train.key,
            S.plan_trial(S.ResolvedTrial("t", gt, (), ())).dump.key)

  before = keys()
  assert keys() == before  # deterministic
  (tmp_path / "cfg.py").write_text("STEPS = 20\n")
  after = keys()
  assert after[0] != before[0] and after[1] != before[1]
  assert S.config_digest("missing.py") is None
