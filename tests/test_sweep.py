"""The sweep: expansion, stage keys and sharing, resumption after a kill, results, engines.

The stages are run by a fake backend (written to a temp file) that records every call and
derives its metrics from what the stages really passed along (the dump reads the train
stage's marker, the evaluation reads the dump), so sharing and resumption are checked on
the data flow, not on a counter alone. The backend receives resolved config dataclasses.
"""

from __future__ import annotations

import csv
import dataclasses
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
from graspjax.sweep import keys as keys_lib

ROOT = Path(__file__).resolve().parents[1]

FAKE_BACKEND = '''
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


class FakeBackend:
  def make_dataset(self, preset, out, seed, overrides, engine):
    for scene in (100, 130, 160):
      d = Path(out) / "scenes" / f"scene_{scene:04d}" / "realsense" / "depth"
      d.mkdir(parents=True, exist_ok=True)
      depth = np.full((6, 8), 500, np.uint16); depth[0, 0] = 0
      cv2.imwrite(str(d / "0000.png"), depth)
    (Path(out) / "preset.txt").write_text(preset)
    _record("dataset", preset=preset)
    return {"path": str(out)}

  def tables(self, dataset, camera, config, out):
    _record("tables", camera=camera, threshold=config.friction_threshold)
    Path(out).mkdir(parents=True, exist_ok=True)
    (Path(out) / "tables.txt").write_text(camera)
    return {"tables": str(out)}

  def train(self, config, workdir):
    assert (Path(config.data.dataset) / "preset.txt").is_file()
    assert (Path(config.data.tables) / "tables.txt").read_text() == config.data.camera
    info = {"modality": config.model.modality, "camera": config.data.camera, "seed": config.seed}
    _record("train", **info)
    Path(workdir).mkdir(parents=True, exist_ok=True)
    (Path(workdir) / "marker.json").write_text(json.dumps(info, sort_keys=True))
    return {"workdir": str(workdir)}

  def dump(self, dataset, scenes, config, out, checkpoint, tables):
    assert (checkpoint is None) == (config.source != "avn")
    if config.source != "avn":
      assert tuple(config.image_wh) == (128, 96) and config.detector.num_views == 10
    trained = json.loads((Path(checkpoint) / "marker.json").read_text()) if checkpoint else None
    depth = cv2.imread(str(Path(dataset) / "scenes" / f"scene_{scenes[0]:04d}" / config.camera
                           / "depth" / "0000.png"), -1)
    _record("dump", source=config.source, scenes=list(scenes), camera=config.camera)
    Path(out).mkdir(parents=True, exist_ok=True)
    (Path(out) / "dump.json").write_text(json.dumps({
      "trained": trained, "source": config.source, "scenes": list(scenes),
      "top_n": config.detector.top_n,
      "noise": float(np.abs(depth[depth > 0].astype(float) - 500).mean())}))
    return {"dump": str(out)}

  def evaluate(self, dataset, camera, dump, scenes, frames, frame_stride, config, out):
    d = json.loads((Path(dump) / "dump.json").read_text())
    assert d["scenes"] == list(scenes)
    _record("evaluate", scenes=list(scenes))
    per_split = {}
    for split, lo in (("seen", 100), ("similar", 130), ("novel", 160)):
      if not any(lo <= s < lo + 30 for s in scenes):
        continue
      text = json.dumps([d, split], sort_keys=True).encode()
      h = int(hashlib.sha1(text).hexdigest()[:6], 16) / 0xFFFFFF
      ap = {"avn": 30.0, "random": 5.0, "gt": 60.0}[d["source"]] + 5 * h - d["noise"]
      per_split[split] = {"AP": ap, "AP0.8": ap * 1.1, "AP0.4": ap / 1.2}
    return {"AP": 1.0, "AP0.8": 1.0, "AP0.4": 1.0, "per_split": per_split}


def make():
  return FakeBackend()
'''


def _study_source(backend_path: Path, dataset: Path) -> str:
  return textwrap.dedent(f'''
    from graspjax.sweep import (Axis, AxisValue, ExperimentConfig, PlotSpec, StudyConfig,
                                TableSpec, Trial)

    def get_config(arg="noise"):
      base = ExperimentConfig(dataset={str(dataset)!r}, dataset_preset="tiny",
                              train_config={str(ROOT / "experiments/configs/train_tiny.py")!r},
                              splits=("seen", "novel"))
      if arg == "noise":
        return StudyConfig(
          name="fake_noise", base=base, backend={str(backend_path) + ":make"!r},
          axes=(Axis("modality", tuple(AxisValue(m, (f"train.model.modality={{m}}",))
                                       for m in ("rgb", "depth"))),
                Axis("noise", tuple(AxisValue(f"{{s:g}}", (f"test_depth_noise={{s}}",))
                                    for s in (0.0, 0.002, 0.01)))),
          trials=(Trial("random", ("source=random",), (("modality", "random"), ("noise", "0"))),),
          tables=(TableSpec("AP vs noise", rows=("modality",), cols=("noise",), metrics=("AP",),
                            splits=("mean",)),),
          plots=(PlotSpec("noise", kind="line", x="noise", series="modality"),))
      return StudyConfig(
        name="fake_cross", base=base, backend={str(backend_path) + ":make"!r},
        axes=(Axis("train_camera", (AxisValue("realsense", ("train_camera=realsense",)),
                                    AxisValue("kinect", ("train_camera=kinect",)))),
              Axis("test_camera", (AxisValue("realsense", ("test_camera=realsense",)),))),
        plots=(PlotSpec("cross", kind="heatmap", rows="train_camera", cols="test_camera",
                        splits=("seen", "mean")),))
  ''')


@pytest.fixture()
def fake(tmp_path, monkeypatch):
  backend = tmp_path / "fake_backend.py"
  backend.write_text(FAKE_BACKEND)
  study = tmp_path / "study_fake.py"
  study.write_text(_study_source(backend, tmp_path / "dataset"))
  calls = tmp_path / "calls.jsonl"
  monkeypatch.setenv("FAKE_SWEEP_CALLS", str(calls))
  monkeypatch.delenv("FAKE_SWEEP_KILL_AFTER", raising=False)
  return {"study": study, "calls": calls, "tmp": tmp_path, "backend": backend}


def _calls(path: Path) -> list[dict]:
  return [json.loads(l) for l in path.read_text().splitlines()] if path.exists() else []


def _plans(study, tmp):
  sweep = S.Sweep(study, tmp / "plan_wd", progress=False)
  return sweep.plan(build=False)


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
  plans = _plans(study, fake["tmp"])
  assert len(plans) == 7 and plans[0].dataset.digest is None   # not built: nothing read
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
  # the dump of a trained trial depends on its train stage; stages hold resolved configs
  p = plans[1]
  assert p.dump.spec()["inputs"]["model"] == p.train.key and p.dump.splits == ("seen", "novel")
  assert p.evaluation.spec()["inputs"]["dump"] == p.dump.key
  assert p.train.train_config.model.modality == "rgb" and p.train.train_config.data.camera == "realsense"
  assert p.dump.dump_config.image_wh == (128, 96) and p.dump.dump_config.detector.num_views == 10
  # paths are not in a key: the same trial planned elsewhere has the same stages
  other = S.Sweep(study, fake["tmp"] / "elsewhere", progress=False).plan(build=False)
  assert [s.key for s in other[1].stages()] == [s.key for s in p.stages()]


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
  assert {(c["modality"], c["camera"], c["seed"]) for c in calls if c["kind"] == "train"} == {
    ("rgb", "realsense", 0), ("depth", "realsense", 0)}
  by = {r["trial"]: r for r in results}
  # the noise really reached the dumped depth: AP falls with sigma in the fake metric
  rgb = [by[f"modality=rgb__noise={s}"]["metrics"]["seen"]["AP"] for s in ("0", "0.002", "0.01")]
  assert rgb[0] > rgb[1] > rgb[2]
  assert by["random"]["metrics"]["seen"]["AP"] < min(rgb[:2])
  # every stage records the versions and machine that produced it (beside the result, not in the key)
  import importlib.metadata
  for rec in (wd / "stages").glob("*/result.json"):
    env = json.loads(rec.read_text())["environment"]
    assert env["packages"]["numpy"] == importlib.metadata.version("numpy") and env["cpu_count"] >= 1
    assert "environment" not in json.loads((rec.parent / "spec.json").read_text())
  # per-trial files: resolved config before, result after
  cfg = json.loads((wd / "trials" / "modality=depth__noise=0.01" / "config.json").read_text())
  assert cfg["experiment"]["test_depth_noise"] == 0.01
  assert "model.modality=depth" in cfg["experiment"]["train_set"]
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
  assert len(first) - 1 + len(second) == 1 + 1 + 2 + 7 + 7   # dataset, tables, trains, dumps, evals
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
  assert "2 trials, 8 distinct stages" in proc.stdout and "not built yet" in proc.stdout
  assert proc.stdout.count("[todo]") == 2 * 4 and "[done]" not in proc.stdout
  assert not _calls(fake["calls"])
  S.Sweep(S.load_study(f"{fake['study']}:cross"), wd, progress=False).run()
  assert (wd / "plots" / "cross.png").stat().st_size > 5000
  rows = list(csv.DictReader(open(wd / "results.csv")))
  assert {(r["train_camera"], r["test_camera"]) for r in rows} == {
    ("realsense", "realsense"), ("kinect", "realsense")}


def test_missing_dataset_without_preset_is_a_clear_error(fake):
  study = S.StudyConfig(name="m", base=S.ExperimentConfig(dataset=str(fake["tmp"] / "nope")),
                        trials=(S.Trial("a", ("source=gt",)),),
                        backend=f"{fake['backend']}:make")
  with pytest.raises(S.SweepError, match="does not exist and the study sets no dataset_preset"):
    S.Sweep(study, fake["tmp"] / "wd", progress=False).run()


def test_ray_engine_matches_local(fake, monkeypatch):
  ray = pytest.importorskip("ray", reason="ray is not installed (pip install 'graspjax[ray]')")
  study = S.load_study(f"{fake['study']}:cross")
  local = S.Sweep(study, fake["tmp"] / "local", progress=False).run()
  monkeypatch.setenv("FAKE_SWEEP_CALLS", str(fake["tmp"] / "calls_ray.jsonl"))
  ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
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
  S.Sweep(cross, fake["tmp"] / "c", ["train.model.modality=rgb"], progress=False,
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
  # the stride reaches the dump, evaluate and noisy stages' configs (and keys)
  exp = S.ExperimentConfig(frames=4, test_depth_noise=0.01, source="random",
                           train_config=str(ROOT / "experiments/configs/train_tiny.py"))
  ref = S.DatasetRef(str(tmp_path / "d"), "abc")
  plain = S.plan_trial(S.ResolvedTrial("t", exp, (), ()), ref)
  strided = S.plan_trial(S.ResolvedTrial("t", dataclasses.replace(exp, frame_stride=64), (), ()), ref)
  assert strided.dump.dump_config.frame_stride == 64 and strided.evaluation.frame_stride == 64
  assert strided.noisy.frame_stride == 64
  for a, b in ((plain.dump, strided.dump), (plain.evaluation, strided.evaluation),
               (plain.noisy, strided.noisy)):
    assert a.key != b.key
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


def test_stage_keys_follow_resolved_config_defaults_inputs_and_versions(tmp_path, monkeypatch):
  from graspjax.search import detector

  cfg = tmp_path / "cfg.py"
  body = textwrap.dedent(f"""
    import importlib.util
    spec = importlib.util.spec_from_file_location("t", {str(ROOT / "experiments/configs/train_tiny.py")!r})
    m = importlib.util.module_from_spec(spec); spec.loader.exec_module(m)
    STEPS = 10
    def get_config(arg=""):
      import dataclasses
      return dataclasses.replace(m.get_config(), steps=STEPS)
  """)
  cfg.write_text(body)
  exp = S.ExperimentConfig(train_config=str(cfg))
  gt = dataclasses.replace(exp, source="gt")
  ref = S.DatasetRef(str(tmp_path / "d"), "digest-1")

  def keys(r=ref):
    return (S.plan_trial(S.ResolvedTrial("t", exp, (), ()), r).train.key,
            S.plan_trial(S.ResolvedTrial("t", gt, (), ()), r).dump.key)

  before = keys()
  assert keys() == before                                  # deterministic
  cfg.write_text(body.replace("STEPS = 10", "STEPS = 10  # a comment"))
  assert keys() == before                                  # a comment changes nothing
  cfg.write_text(body.replace("STEPS = 10", "STEPS = 20"))
  after = keys()
  assert after[0] != before[0] and after[1] == before[1]   # the gt dump does not read steps
  # a changed library default (DetectorConfig.top_k) changes the dump stages' keys
  fields = [f for f in dataclasses.fields(detector.DetectorConfig) if f.init]
  defaults = list(detector.DetectorConfig.__init__.__defaults__)
  i = [f.name for f in fields if f.default is not dataclasses.MISSING].index("top_k")
  defaults[i] = 7
  monkeypatch.setattr(detector.DetectorConfig.__init__, "__defaults__", tuple(defaults))
  assert detector.DetectorConfig().top_k == 7
  changed = keys()
  assert changed[1] != after[1] and changed[0] == after[0]
  monkeypatch.undo()
  # another dataset content, and a bumped stage version, change the keys; the code alone does not
  assert keys(S.DatasetRef(ref.path, "digest-2"))[0] != after[0]
  monkeypatch.setattr(keys_lib, "code_version", lambda package="graspjax": "other+code")
  assert keys() == after
  monkeypatch.setattr(S.TrainStage, "version", S.TrainStage.version + 1)
  bumped = keys()
  assert bumped[0] != after[0] and bumped[1] == after[1]     # the gt dump reads no model
  monkeypatch.setattr(S.DumpStage, "version", S.DumpStage.version + 1)
  dumped = keys()
  assert dumped[0] == bumped[0] and dumped[1] != bumped[1]   # the train stage reads no dump


def test_engines_run_every_item_once(tmp_path):
  from graspjax import engines

  assert engines.run_all(engines.make_engine("local"), abs, [-1, 2, -3]) == [1, 2, 3]
  assert engines.run_all(engines.make_engine("local:2"), abs, [-1, 2, -3, 4]) == [1, 2, 3, 4]
  assert repr(engines.make_engine("local", workers=3)) == "local:3"
  with pytest.raises(engines.EngineError, match="expected local, local:N, ray or ray:ADDRESS"):
    engines.make_engine("slurm")
  with pytest.raises(engines.EngineError, match="whole number"):
    engines.make_engine("local:x")


# ----------------------------------------------------------------------------- intervals


def _images(values, scenes=None):
  values = np.asarray(values, float)
  return {"scenes": scenes or list(range(100, 100 + values.shape[0])),
          "frames": list(range(values.shape[1])), "AP": values.tolist(),
          "AP0.8": (values * 2).tolist(), "AP0.4": (values / 2).tolist()}


def test_bootstrap_interval_matches_a_loop_and_covers_the_mean():
  from graspjax.sweep.results import bootstrap_interval

  rng = np.random.default_rng(1)
  a, b = rng.normal(20, 5, (4, 6)), rng.normal(10, 5, (4, 6))
  group = [_images(a), _images(b)]                      # two seeds on the same images
  lo, hi = bootstrap_interval([group], "AP", samples=500, seed=3)
  # the obviously-correct twin: the same draws, one resample at a time
  r = np.random.default_rng(3)
  scenes = r.integers(0, 4, (500, 4))
  frames = r.integers(0, 6, (500, 4, 6))
  mean = (a + b) / 2
  stats = [np.mean([mean[scenes[k, i], frames[k, i, j]] for i in range(4) for j in range(6)])
           for k in range(500)]
  np.testing.assert_allclose((lo, hi), np.quantile(stats, [0.025, 0.975]), rtol=1e-12)
  assert lo < mean.mean() < hi
  assert bootstrap_interval([[_images(np.full((3, 5), 7.0))]]) == (7.0, 7.0)
  wide = bootstrap_interval([[_images(rng.normal(0, 5, (2, 4)))]])
  narrow = bootstrap_interval([[_images(rng.normal(0, 5, (40, 16)))]])
  assert narrow[1] - narrow[0] < wide[1] - wide[0]
  with pytest.raises(ValueError, match="different images"):
    bootstrap_interval([[_images(a), _images(b, scenes=[1, 2, 3, 4])]])


def test_tables_and_csv_carry_intervals_when_trials_have_per_image_results(tmp_path):
  rng = np.random.default_rng(0)
  results = []
  for seed in (0, 1, 2):
    seen, novel = rng.normal(20, 4, (2, 8)), rng.normal(10, 4, (2, 8))
    results.append({"trial": f"avn_s{seed}", "labels": {"method": "avn", "seed": str(seed)},
                    "metrics": {"seen": {"AP": seen.mean(), "AP0.8": 2 * seen.mean(), "AP0.4": seen.mean() / 2},
                                "novel": {"AP": novel.mean(), "AP0.8": 2 * novel.mean(), "AP0.4": novel.mean() / 2}},
                    "images": {"seen": _images(seen), "novel": _images(novel, [160, 161])}})
  study = S.StudyConfig(name="ci", axes=(S.Axis("method", (S.AxisValue("avn"),)),
                                         S.Axis("seed", tuple(S.AxisValue(str(i)) for i in range(3)))),
                        tables=(S.TableSpec("AP", rows=("method",), cols=("split",), metrics=("AP",)),))
  S.write_study_results(study, results, tmp_path)
  md = (tmp_path / "results.md").read_text()
  row = next(l for l in md.splitlines() if l.startswith("| avn |"))
  cells = [c.strip() for c in row.strip("|").split("|")][1:]
  for c in cells:                                        # "value [lo, hi]" with lo < value < hi
    value, lo, hi = (float(x) for x in c.replace("[", " ").replace("]", " ").replace(",", " ").split())
    assert lo < value < hi
  assert "bootstrap 95% interval" in md and "averages 3 trial(s)" in md
  rows = list(csv.DictReader(open(tmp_path / "results.csv")))
  assert all(float(r["AP_lo"]) < float(r["AP"]) < float(r["AP_hi"]) for r in rows)


# ----------------------------------------------------------------------------- noise decomposition

DECOMPOSITION_BACKEND = '''
import json, os
from pathlib import Path

import cv2
import numpy as np

CALLS = os.environ["FAKE_SWEEP_CALLS"]
CLEAN = Path(os.environ["FAKE_DECOMP_CLEAN"])


def _record(kind, **info):
  with open(CALLS, "a") as f:
    f.write(json.dumps({"kind": kind, **info}, sort_keys=True) + "\\n")


def _depth(root, scene, camera, frame):
  d = cv2.imread(str(Path(root) / "scenes" / f"scene_{scene:04d}" / camera / "depth" / f"{frame:04d}.png"), -1)
  assert d is not None and d.dtype == np.uint16
  return d.astype(np.float64)


def _change(root, scenes, camera, frames):
  """How the depth under `root` differs from the clean test dataset's, over the frames."""
  changed, dropped, added, sq, n, rho = [], 0, 0, 0.0, 0, []
  for scene in scenes:
    for frame in frames:
      a, b = _depth(CLEAN, scene, camera, frame), _depth(root, scene, camera, frame)
      both = (a > 0) & (b > 0)
      d = np.where(both, b - a, 0.0)
      changed.append(float(np.mean(d[both] != 0)))
      dropped += int(((a > 0) & (b == 0)).sum())
      added += int(((a == 0) & (b > 0)).sum())
      sq, n = sq + float(np.sum(d * d)), n + int(both.sum())
      pair = both[:, 1:] & both[:, :-1]
      x, y = d[:, 1:][pair], d[:, :-1][pair]
      rho.append(float(np.corrcoef(x, y)[0, 1]) if x.std() > 0 and y.std() > 0 else 0.0)
  return {"changed": float(np.mean(changed)), "dropped": dropped, "added": added,
          "rms_m": (sq / max(n, 1)) ** 0.5 / 1000.0, "rho": float(np.mean(rho))}


class DecompositionBackend:
  def make_dataset(self, preset, out, seed, overrides, engine):
    raise AssertionError("the test dataset exists: nothing to build")

  def tables(self, dataset, camera, config, out):
    Path(out).mkdir(parents=True, exist_ok=True)
    (Path(out) / "camera.txt").write_text(camera)
    return {"tables": str(out)}

  def train(self, config, workdir):
    assert Path(config.data.dataset).resolve() == CLEAN.resolve()     # trained on clean frames
    assert (Path(config.data.tables) / "camera.txt").read_text() == config.data.camera
    info = {"modality": config.model.modality, "camera": config.data.camera, "seed": config.seed}
    _record("train", **info)
    Path(workdir).mkdir(parents=True, exist_ok=True)
    (Path(workdir) / "marker.json").write_text(json.dumps(info))
    return {"workdir": str(workdir)}

  def dump(self, dataset, scenes, config, out, checkpoint, tables, search_dataset=None):
    from graspjax.data.graspnet import frame_subset
    trained = json.loads((Path(checkpoint) / "marker.json").read_text())
    frames = frame_subset(range(256), config.frames, config.frame_stride)
    network = _change(dataset, scenes, config.camera, frames)    # what the network reads
    fas = _change(search_dataset if search_dataset is not None else dataset, scenes,
                  config.camera, frames)                          # what FAS searches
    info = {"out": str(out), "camera": config.camera, "trained": trained, "frames": frames,
            "network_dataset": str(dataset),
            "search_dataset": None if search_dataset is None else str(search_dataset),
            "network": network, "fas": fas}
    _record("dump", **info)
    Path(out).mkdir(parents=True, exist_ok=True)
    (Path(out) / "dump.json").write_text(json.dumps(info))
    return {"dump": str(out)}

  def evaluate(self, dataset, camera, dump, scenes, frames, frame_stride, config, out):
    assert Path(dataset).resolve() == CLEAN.resolve()                 # scored against clean data
    d = json.loads((Path(dump) / "dump.json").read_text())
    # a made-up metric: FAS loses with its depth's change; the network only if it reads depth
    reads_depth = d["trained"]["modality"] != "rgb"
    ap = 30.0 - 500 * d["fas"]["rms_m"] - 0.01 * d["fas"]["dropped"]
    ap -= reads_depth * (300 * d["network"]["rms_m"] + 0.01 * d["network"]["dropped"])
    return {"AP": ap, "AP0.8": ap, "AP0.4": ap,
            "per_split": {"seen": {"AP": ap, "AP0.8": ap, "AP0.4": ap}}}


def make():
  return DecompositionBackend()
'''


def test_noise_decomposition_sweep_feeds_network_and_fas_the_right_datasets(tiny_dataset, tmp_path,
                                                                            monkeypatch):
  """The decomposition study (tiny scale) end to end on the test dataset: real noisy copies,
  a fake backend that measures how the depth it is handed for the network and for FAS
  differs from the clean dataset's."""
  from graspjax.sweep.stages import load_backend

  backend = tmp_path / "decomposition_backend.py"
  backend.write_text(DECOMPOSITION_BACKEND)
  calls = tmp_path / "calls.jsonl"
  monkeypatch.setenv("FAKE_SWEEP_CALLS", str(calls))
  monkeypatch.setenv("FAKE_DECOMP_CLEAN", str(tiny_dataset))
  study = S.load_study(ROOT / "experiments/configs/study_noise_decomposition.py:tiny")
  sweep = S.Sweep(study, tmp_path / "wd", [f"dataset={tiny_dataset}", "splits=['seen']", "frames=2",
                                           "frame_stride=128"],
                  backend=load_backend(f"{backend}:make"), progress=False)
  results = sweep.run()
  # camera x (AVN(RGB): 4 models x clean/fas/both + the iid network control;
  #           AVN(depth): 4 models x clean/network/fas/both), one seed
  assert len(results) == 2 * (4 * 3 + 1 + 4 * 4)
  log = _calls(calls)
  trains = [c for c in log if c["kind"] == "train"]
  assert sorted((c["camera"], c["modality"]) for c in trains) == sorted(
    (c, m) for c in ("realsense", "kinect") for m in ("rgb", "depth"))
  dumps = {Path(c["out"]).parent.name: c for c in log if c["kind"] == "dump"}
  # one clean dump per camera and method (shared by the 4 models); AVN(RGB)'s both = its fas
  assert len(dumps) == 2 * ((1 + 4 + 1) + (1 + 3 * 4))
  noisy_keys = {}
  for plan in sweep.plans:
    labels = dict(plan.trial.labels)
    where, model, camera = labels["where"], labels["model"], labels["camera"]
    rgb = labels["method"] == "AVN(RGB)+FAS"
    assert not (rgb and where == "network" and model != "iid")
    call = dumps[plan.dump.key]
    assert call["camera"] == camera and call["trained"]["camera"] == camera
    assert call["trained"]["modality"] == {"AVN(RGB)+FAS": "rgb", "AVN(depth)+FAS": "depth"}[labels["method"]]
    assert call["frames"] == [0, 128]
    net, fas = call["network"], call["fas"]
    clean = lambda m: m["changed"] == 0 and m["dropped"] == 0 and m["added"] == 0  # noqa: E731
    if where == "clean":
      assert plan.noisy is None and clean(net) and clean(fas) and call["search_dataset"] is None
      continue
    noisy_dir = str(sweep.context().output(plan.noisy))
    noisy_keys.setdefault((camera, model), set()).add(plan.noisy.key)
    on = "fas" if rgb and where == "both" else where   # the RGB network reads no depth
    noised = {"network": (net,), "fas": (fas,), "both": (net, fas)}[on]
    assert {"network": clean(fas), "fas": clean(net), "both": True}[on]
    assert call["network_dataset"] == (str(tiny_dataset) if on == "fas" else noisy_dir)
    assert call["search_dataset"] == {"network": str(tiny_dataset), "fas": noisy_dir,
                                      "both": None}[on]
    for m in noised:
      assert m["added"] == 0                            # invalid pixels stay invalid
      if model == "holes":                              # holes only: values untouched
        assert m["dropped"] > 0 and m["changed"] == 0 and m["rms_m"] == 0
      else:
        assert m["dropped"] == 0 and m["changed"] > 0.5 and 0.003 < m["rms_m"] < 0.03
        assert (m["rho"] > 0.8) if model == "correlated" else (abs(m["rho"]) < 0.2)
  # network, fas and both read one noisy copy per camera and model
  assert len(noisy_keys) == 8 and all(len(v) == 1 for v in noisy_keys.values())
  # the table: AVN(RGB) reads no depth, so its network column equals its clean column
  md = (tmp_path / "wd" / "results.md").read_text()
  assert "| camera / method / model | clean | network | fas | both |" in md
  cell = lambda x: None if x.strip() == "-" else float(x)  # noqa: E731
  rows = {tuple(l.strip("|").split("|")[0].strip().split(" ", 2)):
          [cell(x) for x in l.strip("|").split("|")[1:]] for l in md.split("**AP per split**")[0].splitlines()
          if l.startswith("| realsense") or l.startswith("| kinect")}
  assert len(rows) == 16
  for (camera, method, model), (c, n, f, b) in rows.items():
    if method == "AVN(RGB)+FAS":
      assert (n == c) if model == "iid" else (n is None)
      assert f < c and b == f
    else:
      assert n < c and f < c and b < min(n, f), (camera, method, model, c, n, f, b)


def test_decomposition_keys_and_errors(tmp_path):
  ref = S.DatasetRef(str(tmp_path / "d"), "digest-1")
  exp = S.ExperimentConfig(source="random", train_config=str(ROOT / "experiments/configs/train_tiny.py"),
                           test_depth_noise=0.01)
  plan = lambda e, r=ref: S.plan_trial(S.ResolvedTrial("t", e, (), ()), r)  # noqa: E731
  both = plan(exp)
  assert "search_dataset" not in both.dump.spec()["inputs"]          # the original study's key
  assert plan(dataclasses.replace(exp, noise_on="both", noise_set=("kind=iid",))).dump.key == both.dump.key
  network = plan(dataclasses.replace(exp, noise_on="network"))
  fas = plan(dataclasses.replace(exp, noise_on="fas"))
  assert network.noisy.key == fas.noisy.key == both.noisy.key       # one noisy copy for all three
  assert network.dump.spec()["inputs"]["search_dataset"] == "digest-1"
  assert fas.dump.spec()["inputs"]["search_dataset"] == both.noisy.key
  assert fas.dump.spec()["inputs"]["dataset"] == "digest-1"
  assert len({both.dump.key, network.dump.key, fas.dump.key}) == 3
  # the search dataset's digest is in the key: another clean content, another network-only dump
  other = S.DatasetRef(ref.path, "digest-2")
  base = S.DumpStage(ref, ("seen",), both.dump.dump_config)
  assert (dataclasses.replace(base, search_dataset=ref).key
          != dataclasses.replace(base, search_dataset=other).key != base.key)
  # structured models: their own fields enter the noisy stage; no noise, no noisy stage
  z2 = plan(dataclasses.replace(exp, test_depth_noise=0.0, noise_set=("kind=z2", "b=0.03")))
  assert z2.noisy.config()["noise"] == {"kind": "z2", "a": 0.0, "b": 0.03} and z2.noisy.sigma == 0
  off = plan(dataclasses.replace(exp, test_depth_noise=0.0, noise_on="fas",
                                 noise_set=("kind=holes", "edge_drop=0")))
  assert off.noisy is None and off.dump.key == plan(dataclasses.replace(exp, test_depth_noise=0.0)).dump.key
  # overrides route through noise.*; bad fields and values name the trial and the field
  trials = S.expand_trials(S.StudyConfig(name="t", trials=(
    S.Trial("a", ("noise.kind=correlated", "noise.length_px=4", "test_depth_noise=0.01", "noise_on=fas")),)))
  assert trials[0].experiment.noise_set == ("kind=correlated", "length_px=4")
  for overrides, match in ((("noise.bogus=1",), "trial 'a': noise settings: .*bogus"),
                           (("noise.kind=holes", "noise.edge_drop=2"), "trial 'a': noise.edge_drop"),
                           (("noise_on=camera",), "noise_on"),
                           (("source=ggcnn", "noise_on=network", "test_depth_noise=0.01"), "runs no FAS")):
    with pytest.raises(S.SweepError, match=match):
      S.expand_trials(S.StudyConfig(name="t", trials=(S.Trial("a", overrides),)))


def test_search_depth_view_feeds_fas_the_other_dataset_and_is_recorded(tiny_dataset, tmp_path):
  """The library's dump of a SearchDepthView (the decomposition's network / FAS split): FAS
  searches the search root's depth (random candidates read no network input, so the view's
  dump is the search root's own, byte for byte), the record holds the search dataset's
  digest, and a source without FAS or a search depth not registered to the frame is refused."""
  from graspjax import inference, outputs
  from graspjax.sweep.views import SearchDepthView

  noisy = tmp_path / "noisy"
  S.add_depth_noise(tiny_dataset, noisy, "realsense", ["seen"], 0.01, seed=1, progress=False,
                    frames=2)
  config = inference.resolve_dump_config("random", "realsense", ["top_n=50"], image_wh=(64, 32),
                                         frames=2, batch_size=2)
  files = {}
  for name, dataset in (("clean", tiny_dataset), ("noisy", noisy),
                        ("view", SearchDepthView(tiny_dataset, noisy, "realsense"))):
    out = tmp_path / f"dump_{name}"
    inference.dump(dataset, [100], out, config, progress=False, log=None)
    files[name] = [p.read_bytes() for p in sorted(out.glob("scene_0100/realsense/*.npy"))]
  assert len(files["view"]) == 2 and files["view"] == files["noisy"] != files["clean"]
  record = json.loads((tmp_path / "dump_view" / "dump_config.json").read_text())
  assert record["inputs"]["search_dataset"] == outputs.dataset_digest(noisy)
  assert record["dataset_root"] == str(Path(tiny_dataset).resolve())
  plain = json.loads((tmp_path / "dump_noisy" / "dump_config.json").read_text())
  assert "search_dataset" not in plain["inputs"]

  class Unregistered(SearchDepthView):
    def search_depth(self, scene, frame):
      depth, K = super().search_depth(scene, frame)
      return depth[1:], K

  with pytest.raises(inference.InputError, match="search depth of scene 100 frame 0 .* does not"):
    inference.dump(Unregistered(tiny_dataset, noisy, "realsense"), [100], tmp_path / "bad", config,
                   progress=False, log=None)
  comparator = inference.resolve_dump_config("ggcnn", "realsense", frames=1)
  with pytest.raises(inference.InputError, match="only the detector sources"):
    inference.dump(SearchDepthView(tiny_dataset, noisy, "realsense"), [100], tmp_path / "cmp",
                   comparator, checkpoint=tmp_path, progress=False, log=None)


def test_test_dataset_reuses_the_trainings_and_tests_on_its_scenes(fake):
  """``test_dataset``: more test scenes without retraining; a config that differs in more
  than the scene counts is refused."""
  import shutil

  import cv2

  study = S.load_study(f"{fake['study']}:noise")
  store, only = fake["tmp"] / "store", ["modality=rgb__noise=0", "modality=rgb__noise=0.01"]
  first = S.Sweep(study, fake["tmp"] / "a", progress=False, only=only, stages=store).run()
  n = len(_calls(fake["calls"]))
  # the same objects, one more seen scene (its depth differs, so the fake metric moves)
  more = fake["tmp"] / "more"
  shutil.copytree(fake["tmp"] / "dataset", more)
  d = more / "scenes" / "scene_0101" / "realsense" / "depth"
  d.mkdir(parents=True)
  cv2.imwrite(str(d / "0000.png"), np.full((6, 8), 500, np.uint16))
  sweep = S.Sweep(study, fake["tmp"] / "b", [f"test_dataset={more}"], progress=False, only=only,
                  stages=store)
  plans = sweep.plan(build=False)
  base = S.Sweep(study, fake["tmp"] / "a", progress=False, only=only, stages=store).plan(build=False)
  assert [p.train.key for p in plans] == [p.train.key for p in base]      # the same trainings
  assert all(p.dump.key != q.dump.key for p, q in zip(plans, base))
  assert plans[1].noisy.dataset.path == str(more) and plans[1].evaluation.dataset.path == str(more)
  second = sweep.run()
  new = _calls(fake["calls"])[n:]
  assert sorted(c["kind"] for c in new) == ["dump", "dump", "evaluate", "evaluate"]
  assert all(c["scenes"] == [100, 101, 160] for c in new)            # splits seen, novel
  assert {r["trial"] for r in second} == {r["trial"] for r in first}
  # noise still reaches the test dataset's dump (the fake metric falls with it)
  by = {r["trial"]: r["metrics"]["seen"]["AP"] for r in second}
  assert by["modality=rgb__noise=0"] > by["modality=rgb__noise=0.01"]
  # a missing test dataset is never built
  with pytest.raises(S.SweepError, match="test_dataset .*nope does not exist"):
    S.Sweep(study, fake["tmp"] / "c", [f"test_dataset={fake['tmp'] / 'nope'}"], progress=False,
            only=only, stages=store).plan(build=False)
  # synthetic datasets: only the scene counts (and the name) may differ
  meta = {"config": {"name": "small", "image_wh": [320, 180], "train_scenes": 16,
                     "test_seen_scenes": 4}, "seed": 0}
  (fake["tmp"] / "dataset" / "dataset.json").write_text(json.dumps(meta))
  (more / "dataset.json").write_text(json.dumps(
    {**meta, "config": {**meta["config"], "name": "x", "train_scenes": 0, "test_seen_scenes": 8}}))
  ref, test = S.DatasetRef(str(fake["tmp"] / "dataset"), "a"), S.DatasetRef(str(more), "b")
  S.check_test_dataset(ref, test)
  (more / "dataset.json").write_text(json.dumps(
    {**meta, "seed": 1, "config": {**meta["config"], "image_wh": [160, 90]}}))
  with pytest.raises(S.SweepError, match=r"config differs from .* in \['seed', 'image_wh'\]"):
    S.check_test_dataset(ref, test)
  (more / "dataset.json").unlink()
  with pytest.raises(S.SweepError, match="is synthetic"):
    S.check_test_dataset(ref, test)


def test_the_validation_split_is_scored_but_never_averaged_into_the_test_mean():
  from graspjax.sweep.results import results_to_records  # noqa: PLC0415

  metrics = {"seen": {"AP": 30.0, "AP0.8": 1.0, "AP0.4": 1.0},
             "novel": {"AP": 10.0, "AP0.8": 1.0, "AP0.4": 1.0},
             "val": {"AP": 90.0, "AP0.8": 1.0, "AP0.4": 1.0}}
  rows = results_to_records([{"trial": "t", "labels": {}, "metrics": metrics}])
  by_split = {r["split"]: r["AP"] for r in rows}
  assert by_split == {"seen": 30.0, "novel": 10.0, "val": 90.0, "mean": 20.0}
  only_val = results_to_records([{"trial": "t", "labels": {}, "metrics": {"val": metrics["val"]}}])
  assert [r["split"] for r in only_val] == ["val"]
  assert "val" in S.ALL_SPLITS and "val" not in S.SPLITS
  one = (S.Trial("t", ("source=random",)),)
  study = S.StudyConfig(name="v", base=S.ExperimentConfig(splits=("val",)), trials=one)
  assert S.expand_trials(study)[0].experiment.splits == ("val",)
  with pytest.raises(S.SweepError, match="unknown split 'validation'"):
    S.expand_trials(S.StudyConfig(name="v", base=S.ExperimentConfig(splits=("validation",)), trials=one))
