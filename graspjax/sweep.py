"""Paper studies as typed configs, and a resumable sweep runner (train -> dump -> evaluate).

A study config file (``experiments/configs/study_NAME.py``) defines ``get_config(arg)``
returning a :class:`StudyConfig`: a base :class:`ExperimentConfig` plus named trials,
given explicitly and/or as the cartesian product of :class:`Axis` values. Every trial and
every axis value is a tuple of dotted overrides:

* ``train.KEY=VALUE`` is appended to the train stage's ``--set`` list (the
  ``TrainConfig`` of ``graspjax train``), ``dump.KEY=VALUE`` to the dump stage's and
  ``evaluate.KEY=VALUE`` to the evaluate stage's;
* any other ``KEY=VALUE`` sets a typed field of :class:`ExperimentConfig`
  (``source=random``, ``test_camera=kinect``, ``test_depth_noise=0.005``).

A trial expands into stages, each identified by a hash of everything it depends on:

``dataset`` (build a preset with ``graspjax make-dataset`` when missing) ->
``noisy`` (a copy of the test depth with Gaussian noise, only when
``test_depth_noise > 0``) -> ``tables`` (per-scene grasp tables, ``graspjax labels
build``, for the train camera and, with ``source='gt'``, the test camera) -> ``train``
(only for ``source='avn'``) -> ``dump`` -> ``evaluate`` (one of each for all the trial's
test splits: one detector compile and one evaluator run, per-split metrics from the
evaluator's ``per_split`` summary).

Identical stages are shared: e.g. the noise levels of one modality share one trained
model, and the three modalities at one noise level share one noisy dataset. Each stage
runs in ``WORKDIR/stages/<kind>-<hash>/`` (or a stage store shared by several studies,
``--stages DIR``) and writes ``result.json`` atomically as its
last act; a stage with a ``result.json`` is never run again, so an interrupted sweep
rerun with the same workdir finishes only what is missing. Each trial writes its
resolved config (``trials/<name>/config.json``) before it runs and its metrics
(``trials/<name>/result.json``) last. The study's results are ``results.json``,
``results.csv`` (one row per trial x split), ``results.md`` (the study's tables) and
``plots/*.png``.

Engines: ``local`` runs the trials in this process, one after another; ``ray`` hands
them to a Ray cluster (``ray.init(address)``; a local instance when no address is given),
with every distinct train stage as one task and each trial as a task depending on it.

The stages themselves are run by a *stage runner*: by default :class:`CLIStageRunner`,
which calls the ``graspjax`` subcommands in subprocesses (so a crash or an interrupt in
one stage never corrupts another); tests plug in a fake one (``StudyConfig.stage_runner``
= ``"path/to/file.py:factory"`` or ``"module:factory"``).
"""

from __future__ import annotations

import contextlib
import csv
import dataclasses
import hashlib
import importlib
import importlib.util
import io
import itertools
import json
import math
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path
from typing import Any, Callable, Iterable, Literal, Protocol

from graspjax import config as config_lib
from graspjax.io import atomic_open, atomic_write_bytes

SPLITS = ("seen", "similar", "novel")
METRICS = ("AP", "AP0.8", "AP0.4")


class SweepError(RuntimeError):
  """A study config is inconsistent or a stage failed."""


# ----------------------------------------------------------------------------- configs


@dataclasses.dataclass(frozen=True)
class ExperimentConfig:
  """One experiment = dataset + (trained model | candidate source) + test setting.

  Paths are relative to the directory the sweep runs in (the repository root).
  """

  dataset: str = "data/synthetic_small"
  """GraspNet-format dataset root (ours or GraspNet-1Billion)."""
  dataset_preset: str = ""
  """``graspjax make-dataset --preset`` that builds ``dataset`` when it is missing
  ('' = the dataset must exist)."""
  dataset_seed: int = 0
  """Seed passed to ``make-dataset`` when it builds the dataset."""
  dataset_set: tuple[str, ...] = ()
  """``--set`` overrides of ``make-dataset`` (DatasetConfig, e.g. ``cameras=['realsense']``)."""
  train_config: str = "experiments/configs/train_small.py"
  """Train config file for ``graspjax train --config`` (``path.py`` or ``path.py:arg``)."""
  train_set: tuple[str, ...] = ()
  """Extra ``--set`` overrides of the train stage (trial ``train.K=V`` overrides append)."""
  train_camera: str = "realsense"
  """Camera whose frames train the AVN (passed as ``--set {train_camera_field}=...``)."""
  train_camera_field: str = "data.camera"
  """Dotted TrainConfig field that selects the training camera ('' = do not pass)."""
  train_dataset_field: str = "data.dataset"
  """Dotted TrainConfig field that takes the dataset path ('' = do not pass)."""
  train_tables_field: str = "data.tables"
  """Dotted TrainConfig field that takes the grasp-table folder ('' = no tables stage)."""
  tables_set: tuple[str, ...] = ()
  """``--set`` overrides of ``graspjax labels build`` (TableConfig; ``tables.K=V`` appends)."""
  seed: int = 0
  """Seed of the whole trial (train, dump with random candidates)."""
  train_seed_field: str = "seed"
  """Dotted TrainConfig field that takes ``seed`` ('' = do not pass)."""
  checkpoint: str = ""
  """Use this trained workdir instead of running the train stage ('' = train)."""
  source: Literal["avn", "gt", "random"] = "avn"
  """Candidate orientations: the AVN's AVH, the ground-truth AVH (upper bound) or random."""
  test_camera: str = "realsense"
  """Camera whose test frames are dumped and evaluated."""
  splits: tuple[str, ...] = SPLITS
  """Test splits to dump and evaluate (subset of seen / similar / novel)."""
  frames: int = 0
  """Dump and evaluate only ``frames`` frames of each test scene (0 = all 256): frames
  ``0, S, ..., (frames - 1) * S`` for ``frame_stride`` S."""
  frame_stride: int = 1
  """Spacing of the ``frames`` subset (e.g. frames=16, frame_stride=16 spreads 16 frames
  over all 256 camera poses; 1 = the first ``frames`` frames)."""
  candidates_like_train: bool = True
  """For sources gt / random, search the AVH grid the AVN is trained on (the train
  config's image size, V and A), so every candidate source works at one resolution."""
  test_depth_noise: float = 0.0
  """Std (metres) of Gaussian noise added to every valid test depth pixel (0 = none)."""
  noise_seed: int = 0
  """Seed of the depth noise (the same noise for every trial at one level)."""
  dump_set: tuple[str, ...] = ()
  """Extra ``--set`` overrides of the dump stage (DetectorConfig; ``dump.K=V`` appends)."""
  evaluate_set: tuple[str, ...] = ()
  """Extra ``--set`` overrides of the evaluate stage (``evaluate.K=V`` appends)."""


@dataclasses.dataclass(frozen=True)
class AxisValue:
  """One value of a study axis: a label for tables/plots and the overrides it applies."""

  label: str
  overrides: tuple[str, ...] = ()


@dataclasses.dataclass(frozen=True)
class Axis:
  """A study axis; the trials of a study are the cartesian product of its axes."""

  name: str
  values: tuple[AxisValue, ...]


@dataclasses.dataclass(frozen=True)
class Trial:
  """A named trial: overrides on the base experiment, and its labels (axis -> label)."""

  name: str
  overrides: tuple[str, ...] = ()
  labels: tuple[tuple[str, str], ...] = ()


@dataclasses.dataclass(frozen=True)
class TableSpec:
  """A Markdown pivot table of the results.

  ``rows`` and ``cols`` are keys of the flat result records: an axis name, ``trial``,
  ``split`` (seen / similar / novel / ``mean``) or ``metric`` (AP / AP0.8 / AP0.4).
  """

  title: str
  rows: tuple[str, ...] = ("trial",)
  cols: tuple[str, ...] = ("split", "metric")
  metrics: tuple[str, ...] = METRICS
  splits: tuple[str, ...] = SPLITS + ("mean",)
  digits: int = 1


@dataclasses.dataclass(frozen=True)
class PlotSpec:
  """A matplotlib figure of the results (one panel per split in ``splits``).

  ``kind='line'``: ``metric`` against axis ``x`` (labels parsed as numbers), one line per
  value of axis ``series``. ``kind='heatmap'``: ``metric`` over axis ``rows`` x axis
  ``cols`` (e.g. train camera x test camera).
  """

  name: str
  kind: Literal["line", "heatmap"] = "line"
  x: str = ""
  series: str = ""
  rows: str = ""
  cols: str = ""
  metric: str = "AP"
  splits: tuple[str, ...] = ("mean",)
  title: str = ""
  xlabel: str = ""


@dataclasses.dataclass(frozen=True)
class StudyConfig:
  """A study: a base experiment, its trials and how its results are shown."""

  name: str
  base: ExperimentConfig = ExperimentConfig()
  axes: tuple[Axis, ...] = ()
  trials: tuple[Trial, ...] = ()
  tables: tuple[TableSpec, ...] = (TableSpec(title="Results"),)
  plots: tuple[PlotSpec, ...] = ()
  description: str = ""
  paper: str = ""
  """What the paper reports for this study (Markdown), shown beside our tables."""
  stage_runner: str = "cli"
  """``cli`` (the graspjax subcommands) or ``module:factory`` / ``file.py:factory``."""


@dataclasses.dataclass(frozen=True)
class ResolvedTrial:
  """A trial with its overrides applied: the experiment plus its labels."""

  name: str
  experiment: ExperimentConfig
  labels: tuple[tuple[str, str], ...]
  overrides: tuple[str, ...]


_STAGE_PREFIXES = {"tables.": "tables_set", "train.": "train_set", "dump.": "dump_set", "evaluate.": "evaluate_set"}


def apply_experiment_overrides(exp: ExperimentConfig, overrides: Iterable[str]) -> ExperimentConfig:
  """Apply trial-style overrides (see the module docstring) to an experiment config."""
  for item in overrides or ():
    if "=" not in item:
      raise config_lib.ConfigError(f"override {item!r} is not of the form key=value")
    for prefix, field in _STAGE_PREFIXES.items():
      if item.startswith(prefix):
        exp = dataclasses.replace(exp, **{field: getattr(exp, field) + (item[len(prefix):],)})
        break
    else:
      exp = config_lib.apply_overrides(exp, [item])
  return exp


def _safe_name(text: str) -> str:
  out = "".join(c if (c.isalnum() or c in "-_.=+") else "_" for c in text)
  if not out or out in (".", ".."):
    raise SweepError(f"trial name {text!r} gives no usable directory name")
  return out


def expand_trials(study: StudyConfig, overrides: Iterable[str] = ()) -> list[ResolvedTrial]:
  """Expand a study into resolved trials: explicit trials, then the axes' product.

  ``overrides`` (the sweep's ``--set``) apply to the base before every trial's own.
  Trial names are unique (an error names the duplicate).
  """
  base = apply_experiment_overrides(study.base, overrides)
  specs: list[Trial] = list(study.trials)
  if study.axes:
    for combo in itertools.product(*(axis.values for axis in study.axes)):
      name = "__".join(f"{axis.name}={v.label}" for axis, v in zip(study.axes, combo))
      specs.append(Trial(
        name=name,
        overrides=tuple(o for v in combo for o in v.overrides),
        labels=tuple((axis.name, v.label) for axis, v in zip(study.axes, combo)),
      ))
  if not specs:
    raise SweepError(f"study {study.name!r} has no trials (no trials and no axes)")
  seen, out = set(), []
  for t in specs:
    if t.name in seen:
      raise SweepError(f"study {study.name!r}: duplicate trial name {t.name!r}")
    seen.add(t.name)
    _safe_name(t.name)
    try:
      exp = apply_experiment_overrides(base, t.overrides)
    except config_lib.ConfigError as e:
      raise SweepError(f"study {study.name!r}, trial {t.name!r}: {e}") from e
    for s in exp.splits:
      if s not in SPLITS:
        raise SweepError(f"trial {t.name!r}: unknown split {s!r}; expected one of {SPLITS}")
    if exp.test_depth_noise < 0:
      raise SweepError(f"trial {t.name!r}: test_depth_noise must be >= 0, got {exp.test_depth_noise}")
    out.append(ResolvedTrial(t.name, exp, t.labels, tuple(overrides) + tuple(t.overrides)))
  return out


def load_study(spec: str | os.PathLike) -> StudyConfig:
  """Load a study config file (``path.py`` or ``path.py:arg``); checks the type."""
  study = config_lib.load_config(spec)
  if not isinstance(study, StudyConfig):
    raise SweepError(f"{spec}: get_config() returned {type(study).__name__}, expected StudyConfig")
  return study


# ----------------------------------------------------------------------------- stages


def _digest(obj: Any) -> str:
  text = json.dumps(obj, sort_keys=True, default=str)
  return hashlib.sha1(text.encode()).hexdigest()[:12]


def write_json_atomic(path: str | os.PathLike, obj: Any) -> None:
  """Write ``obj`` as JSON to ``path`` via a temp file in the same folder + os.replace."""
  with atomic_open(path, "w") as f:
    json.dump(obj, f, indent=2, sort_keys=False, default=str)
    f.write("\n")


def write_text_atomic(path: str | os.PathLike, text: str | bytes) -> None:
  """Write text (or bytes) to ``path`` via a temp file + os.replace."""
  atomic_write_bytes(path, text.encode() if isinstance(text, str) else text)


@dataclasses.dataclass(frozen=True)
class Stage:
  """One unit of work: ``kind`` in dataset | noisy | tables | train | dump | evaluate.

  ``spec`` is everything the stage depends on (JSON-able); its hash names the stage
  directory, so two trials with the same spec share the stage.
  """

  kind: str
  spec: dict

  @property
  def key(self) -> str:
    return f"{self.kind}-{_digest({'kind': self.kind, **self.spec})}"


@dataclasses.dataclass
class TrialPlan:
  """The stages of one trial, in order, and where their outputs land."""

  trial: ResolvedTrial
  dataset: Stage
  noisy: Stage | None
  tables: dict[str, Stage]
  train: Stage | None
  dump: Stage
  evaluation: Stage

  def stages(self) -> list[Stage]:
    out = [self.dataset] + ([self.noisy] if self.noisy is not None else [])
    out += list(self.tables.values()) + ([self.train] if self.train is not None else [])
    out += [self.dump, self.evaluation]
    return out


def config_digest(config: str) -> str | None:
  """Short sha256 of a config file's bytes (``path.py`` or ``path.py:arg``; relative paths
  from the working directory), or None when the file does not exist. It is part of the
  train stage's spec, so editing a config file retrains instead of reusing a stale model."""
  path = Path(config.split(":", 1)[0])
  if not path.is_file():
    return None
  return hashlib.sha256(path.read_bytes()).hexdigest()[:16]


def plan_trial(trial: ResolvedTrial) -> TrialPlan:
  """The stages of a trial (reads nothing but the train config file, for its digest)."""
  exp = trial.experiment
  digest = config_digest(exp.train_config)
  dataset = Stage("dataset", {"path": exp.dataset, "preset": exp.dataset_preset,
                              "seed": exp.dataset_seed, "set": list(exp.dataset_set)})
  noisy = None
  # only in the spec when used, so stage keys of runs without it stay the same
  stride = {"frame_stride": exp.frame_stride} if exp.frame_stride != 1 else {}
  if exp.test_depth_noise > 0:
    noisy = Stage("noisy", {"dataset": dataset.key, "camera": exp.test_camera,
                            "splits": sorted(exp.splits), "sigma": exp.test_depth_noise,
                            "seed": exp.noise_seed, "frames": exp.frames} | stride)
  tables: dict[str, Stage] = {}

  def tables_for(camera: str) -> Stage:
    if camera not in tables:
      tables[camera] = Stage("tables", {"dataset": dataset.key, "camera": camera,
                                        "set": list(exp.tables_set)})
    return tables[camera]

  train = None
  if exp.source == "avn" and not exp.checkpoint:
    train_set = []
    if exp.train_camera_field:
      train_set.append(f"{exp.train_camera_field}={exp.train_camera}")
    if exp.train_seed_field:
      train_set.append(f"{exp.train_seed_field}={exp.seed}")
    train_set += list(exp.train_set)
    spec = {"dataset": dataset.key, "config": exp.train_config, "set": train_set,
            "dataset_field": exp.train_dataset_field}
    if digest is not None:
      spec["config_digest"] = digest
    if exp.train_tables_field:
      spec |= {"tables": tables_for(exp.train_camera).key, "tables_field": exp.train_tables_field}
    train = Stage("train", spec)
  test_tables = tables_for(exp.test_camera).key if exp.source == "gt" else None
  like_train = None
  if exp.source != "avn" and exp.candidates_like_train:
    like_train = {"config": exp.train_config, "set": list(exp.train_set)}
    if digest is not None:
      like_train["config_digest"] = digest
  model = train.key if train is not None else (exp.checkpoint if exp.source == "avn" else None)
  splits = [s for s in SPLITS if s in exp.splits]
  dump = Stage("dump", {
    "dataset": (noisy or dataset).key, "model": model, "source": exp.source,
    "camera": exp.test_camera, "splits": splits, "seed": exp.seed, "set": list(exp.dump_set),
    "tables": test_tables, "frames": exp.frames, "like_train": like_train} | stride)
  evaluation = Stage("evaluate", {
    "dataset": dataset.key, "dump": dump.key, "camera": exp.test_camera,
    "splits": splits, "set": list(exp.evaluate_set), "frames": exp.frames} | stride)
  return TrialPlan(trial, dataset, noisy, tables, train, dump, evaluation)


class StageRunner(Protocol):
  """What runs the stages. Each method writes its outputs under the given paths and
  returns a JSON-able dict (the stage's result); it raises on failure."""

  def make_dataset(self, preset: str, out: Path, seed: int, log: Path,
                   overrides: list[str] = ()) -> dict: ...

  def tables(self, dataset: Path, camera: str, overrides: list[str], out: Path, log: Path) -> dict: ...

  def train(self, config: str, overrides: list[str], workdir: Path, log: Path) -> dict: ...

  def dump(self, checkpoint: Path | None, dataset: Path, camera: str, splits: list[str], source: str,
           seed: int, overrides: list[str], out: Path, log: Path,
           tables: Path | None = None, frames: int = 0, image_wh: str = "",
           frame_stride: int = 1) -> dict: ...

  def evaluate(self, dataset: Path, dump: Path, camera: str, splits: list[str], overrides: list[str],
               out: Path, log: Path, frames: int = 0, frame_stride: int = 1) -> dict:
    """Returns ``{"per_split": {split: {"AP": ..., "AP0.8": ..., "AP0.4": ...}}, ...}``."""


# ----------------------------------------------------------------------------- CLI runner


def _run_logged(cmd: list[str], log: Path, echo: bool) -> None:
  """Run ``cmd``; its stdout+stderr go to ``log`` (and to our stderr when ``echo``)."""
  log.parent.mkdir(parents=True, exist_ok=True)
  with open(log, "ab") as f:
    f.write(("$ " + " ".join(cmd) + "\n").encode())
    f.flush()
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
    try:
      while True:
        chunk = proc.stdout.read1(65536) if hasattr(proc.stdout, "read1") else proc.stdout.read(4096)
        if not chunk:
          break
        f.write(chunk)
        f.flush()
        if echo:
          sys.stderr.buffer.write(chunk)
          sys.stderr.flush()
      rc = proc.wait()
    except BaseException:
      proc.kill()
      proc.wait()
      raise
  if rc != 0:
    tail = log.read_bytes()[-3000:].decode(errors="replace")
    raise SweepError(f"command failed (rc={rc}): {' '.join(cmd)}\nlog: {log}\n{tail}")


def read_metrics(out: Path) -> dict:
  """AP / AP0.8 / AP0.4 (percent), overall and ``per_split``, from the evaluator's
  ``summary.json`` under ``out``.

  ``graspjax evaluate --out`` writes ``summary.json`` with top-level ``AP``, ``AP0.8``,
  ``AP0.4`` in percent; other JSON files are only searched when it is absent.
  """
  files = sorted(out.rglob("summary.json")) or sorted(out.rglob("*.json"))
  if not files:
    raise SweepError(f"evaluate wrote no JSON summary under {out}")
  for path in files:
    data = json.loads(path.read_text())
    if isinstance(data, dict) and all(isinstance(data.get(m), (int, float)) for m in METRICS):
      per_split = {k: {m: float(v[m]) for m in METRICS}
                   for k, v in (data.get("per_split") or {}).items()}
      return ({m: float(data[m]) for m in METRICS}
              | {"per_split": per_split, "summary_file": str(path)})
  raise SweepError(f"no JSON under {out} has the fields AP, AP0.8, AP0.4 (files: "
                   f"{[str(f) for f in files]})")


def _scenes_arg(dataset: Path, splits: list[str]) -> str:
  ids = sorted({i for s in splits for i in _split_scene_ids(Path(dataset), s)})
  if not ids:
    raise SweepError(f"{dataset}: no scene of the test splits {list(splits)} on disk")
  return ",".join(str(i) for i in ids)


class CLIStageRunner:
  """Runs stages with the ``graspjax`` subcommands in subprocesses (the default)."""

  def __init__(self, echo: bool = False, python: str = sys.executable):
    self.echo = echo
    self.python = python

  def _cmd(self, *args: str) -> list[str]:
    return [self.python, "-m", "graspjax", *args]

  @staticmethod
  def _sets(overrides: list[str]) -> list[str]:
    return [a for o in overrides for a in ("--set", o)]

  def make_dataset(self, preset, out, seed, log, overrides=()):
    _run_logged(self._cmd("make-dataset", "--preset", preset, "--out", str(out),
                          "--seed", str(seed), *self._sets(list(overrides))), log, self.echo)
    return {"path": str(out)}

  def tables(self, dataset, camera, overrides, out, log):
    _run_logged(self._cmd("labels", "build", "--dataset", str(dataset), "--camera", camera,
                          "--out", str(out), *self._sets(overrides)), log, self.echo)
    return {"tables": str(out)}

  def train(self, config, overrides, workdir, log):
    _run_logged(self._cmd("train", "--config", config, "--workdir", str(workdir),
                          *self._sets(overrides)), log, self.echo)
    return {"workdir": str(workdir)}

  def dump(self, checkpoint, dataset, camera, splits, source, seed, overrides, out, log,
           tables=None, frames=0, image_wh="", frame_stride=1):
    cmd = ["dump", "--dataset", str(dataset), "--camera", camera,
           "--scenes", _scenes_arg(dataset, splits),
           "--out", str(out), "--source", source, "--seed", str(seed)]
    if checkpoint is not None:
      cmd += ["--checkpoint", str(checkpoint)]
    if tables is not None:
      cmd += ["--tables", str(tables)]
    if frames:
      cmd += ["--frames", str(frames)]
    if frame_stride != 1:
      cmd += ["--frame-stride", str(frame_stride)]
    if image_wh:
      cmd += ["--image-wh", image_wh]
    _run_logged(self._cmd(*cmd, *self._sets(overrides)), log, self.echo)
    return {"dump": str(out)}

  def evaluate(self, dataset, dump, camera, splits, overrides, out, log, frames=0,
               frame_stride=1):
    extra = ["--frames", str(frames)] if frames else []
    extra += ["--frame-stride", str(frame_stride)] if frame_stride != 1 else []
    _run_logged(self._cmd("evaluate", "--dataset", str(dataset), "--dump", str(dump),
                          "--camera", camera, "--scenes", _scenes_arg(dataset, splits),
                          "--out", str(out), *extra,
                          *self._sets(overrides)), log, self.echo)
    return read_metrics(out)


def make_stage_runner(spec: str, echo: bool = False) -> StageRunner:
  """``cli`` -> :class:`CLIStageRunner`; ``module:factory`` or ``file.py:factory`` -> the
  object ``factory()`` returns."""
  if spec == "cli":
    return CLIStageRunner(echo=echo)
  target, _, attr = spec.rpartition(":")
  if not target or not attr:
    raise SweepError(f"stage_runner {spec!r}: expected 'cli', 'module:factory' or 'file.py:factory'")
  if target.endswith(".py"):
    path = Path(target)
    if not path.is_file():
      raise SweepError(f"stage_runner {spec!r}: file {path} does not exist")
    mspec = importlib.util.spec_from_file_location(f"_graspjax_runner_{path.stem}", path)
    module = importlib.util.module_from_spec(mspec)
    mspec.loader.exec_module(module)
  else:
    module = importlib.import_module(target)
  return getattr(module, attr)()


# ----------------------------------------------------------------------------- depth noise


def _split_scene_ids(dataset: Path, split: str) -> list[int]:
  """Scene ids of a test split: from ``graspjax.data.graspnet`` when it knows the dataset,
  else GraspNet-1Billion's (seen 100-129, similar 130-159, novel 160-189), restricted to
  the scenes present."""
  ids = None
  with contextlib.suppress(Exception):
    from graspjax.data import graspnet  # noqa: PLC0415

    fn = getattr(graspnet, "split_scene_ids", None) or getattr(graspnet, "scene_ids", None)
    if fn is not None:
      ids = [int(i) for i in fn(dataset, split)]
  if ids is None:
    start = {"seen": 100, "similar": 130, "novel": 160}[split]
    ids = list(range(start, start + 30))
  present = {int(p.name.split("_")[-1]) for p in (dataset / "scenes").glob("scene_*")}
  return [i for i in ids if i in present]


def _link_tree_except(src: Path, dst: Path, keep_out: set[Path]) -> None:
  """Mirror ``src`` into ``dst`` with symlinks, descending only where ``keep_out`` needs it."""
  dst.mkdir(parents=True, exist_ok=True)
  for child in sorted(src.iterdir()):
    target = dst / child.name
    if child in keep_out:
      continue
    if child.is_dir() and any(k.is_relative_to(child) for k in keep_out):
      _link_tree_except(child, target, keep_out)
    elif not target.exists():
      os.symlink(child.resolve(), target)


def _depth_factor(meta_path: Path) -> float:
  """``factor_depth`` of a frame's meta .mat when it exists, else 1000 (millimetres)."""
  if not meta_path.is_file():
    return 1000.0
  import scipy.io  # noqa: PLC0415

  try:
    return float(scipy.io.loadmat(str(meta_path))["factor_depth"].reshape(-1)[0])
  except Exception as e:  # noqa: BLE001
    raise SweepError(f"{meta_path}: cannot read factor_depth ({e})") from e


def add_depth_noise(dataset: Path, out: Path, camera: str, splits: Iterable[str], sigma: float,
                    seed: int, progress: bool = True, frames: int = 0,
                    frame_stride: int = 1) -> dict:
  """Write a copy of ``dataset`` at ``out`` whose test depth images carry Gaussian noise.

  Everything but ``scenes/scene_XXXX/<camera>/depth`` of the test scenes is a symlink to
  the original. Each valid depth pixel (value > 0) gets ``N(0, sigma)`` metres of noise
  (converted with the frame's ``factor_depth``, default 1000 = millimetres), rounded and
  clipped to [1, 65535]; invalid pixels stay 0. The noise of frame ``(scene, frame)`` is
  seeded by ``(seed, scene, frame)``, so it is identical for every trial. With ``frames``
  > 0 only the frames ``0, S, ..., (frames - 1) * S`` (S = ``frame_stride``) get noise;
  the others are links to the originals.
  Returns counts.
  """
  import cv2  # noqa: PLC0415
  import numpy as np  # noqa: PLC0415
  from tqdm import tqdm  # noqa: PLC0415

  from graspjax.data.graspnet import frame_subset  # noqa: PLC0415

  scene_ids = sorted({i for s in splits for i in _split_scene_ids(dataset, s)})
  if not scene_ids:
    raise SweepError(f"add_depth_noise: {dataset}/scenes holds no scene of splits {list(splits)}")
  depth_dirs = [dataset / "scenes" / f"scene_{i:04d}" / camera / "depth" for i in scene_ids]
  for d in depth_dirs:
    if not d.is_dir():
      raise SweepError(f"add_depth_noise: {d} does not exist (dataset {dataset}, camera {camera})")
  if out.exists():
    shutil.rmtree(out)
  _link_tree_except(dataset.resolve(), out, {d.resolve() for d in depth_dirs})
  limit = frames
  frames = []
  for i, d in zip(scene_ids, depth_dirs):
    pngs = sorted(d.glob("*.png"))
    keep = set(frame_subset([int(p.stem) for p in pngs], limit, frame_stride))
    for p in pngs:
      if int(p.stem) not in keep:
        target = out / "scenes" / f"scene_{i:04d}" / camera / "depth" / p.name
        target.parent.mkdir(parents=True, exist_ok=True)
        os.symlink(p.resolve(), target)
      else:
        frames.append((i, p))
  for scene, png in tqdm(frames, desc=f"depth noise {sigma:g} m", disable=not progress):
    factor = _depth_factor(png.parent.parent / "meta" / f"{png.stem}.mat")
    depth = cv2.imread(str(png), cv2.IMREAD_UNCHANGED)
    if depth is None or depth.dtype != np.uint16:
      raise SweepError(f"add_depth_noise: {png} is not a uint16 depth PNG")
    rng = np.random.default_rng([seed, scene, int(png.stem)])
    noisy = depth.astype(np.float64) + rng.normal(0.0, sigma * factor, depth.shape)
    noisy = np.where(depth > 0, np.clip(np.rint(noisy), 1, 65535), 0).astype(np.uint16)
    target = out / "scenes" / f"scene_{scene:04d}" / camera / "depth" / png.name
    target.parent.mkdir(parents=True, exist_ok=True)
    ok, buf = cv2.imencode(".png", noisy)
    if not ok:
      raise SweepError(f"add_depth_noise: could not encode {target}")
    write_text_atomic(target, buf.tobytes())
  return {"path": str(out), "frames": len(frames), "scenes": scene_ids, "sigma": sigma}


# ----------------------------------------------------------------------------- execution


def _train_resolution(train_config: str, train_set: list[str]) -> tuple[str, list[str]]:
  """(``"W,H"``, detector overrides ``num_views=V``, ``num_angles=A``) of a train config."""
  try:
    cfg = config_lib.load_config(train_config, train_set)
    w, h = (int(x) for x in cfg.data.image_wh)
    views, angles = int(cfg.model.num_views), int(cfg.model.num_angles)
  except Exception as e:  # noqa: BLE001
    raise SweepError(f"candidates_like_train: cannot read image size / V / A from train config "
                     f"{train_config} with {train_set}: {e}") from e
  return f"{w},{h}", [f"num_views={views}", f"num_angles={angles}"]


@contextlib.contextmanager
def _stage_lock(directory: Path):
  """An exclusive lock on a stage directory (several local processes or Ray workers)."""
  import fcntl  # noqa: PLC0415

  directory.mkdir(parents=True, exist_ok=True)
  with open(directory / ".lock", "w") as f:
    fcntl.flock(f, fcntl.LOCK_EX)
    try:
      yield
    finally:
      fcntl.flock(f, fcntl.LOCK_UN)


class Sweep:
  """Runs a study's trials in ``workdir``; see the module docstring."""

  def __init__(self, study: StudyConfig, workdir: str | os.PathLike, overrides: Iterable[str] = (),
               runner: StageRunner | None = None, echo: bool = False, progress: bool = True,
               only: Iterable[str] = (), stages: str | os.PathLike | None = None):
    self.study = study
    self.workdir = Path(workdir)
    self.stage_root = Path(stages) if stages else self.workdir / "stages"
    self.overrides = tuple(overrides)
    self.trials = expand_trials(study, self.overrides)
    only = list(only)
    if only:
      names = {t.name for t in self.trials}
      missing = [o for o in only if o not in names]
      if missing:
        raise SweepError(f"--only: no trial(s) {missing} in study {study.name!r}; trials: {sorted(names)}")
      self.trials = [t for t in self.trials if t.name in only]
    self.plans = [plan_trial(t) for t in self.trials]
    self.runner = runner if runner is not None else make_stage_runner(study.stage_runner, echo)
    self.progress = progress
    self._stages: dict[str, Stage] = {s.key: s for p in self.plans for s in p.stages()}

  # -- paths
  def stage_dir(self, stage: Stage) -> Path:
    return self.stage_root / stage.key

  def trial_dir(self, trial: ResolvedTrial) -> Path:
    return self.workdir / "trials" / _safe_name(trial.name)

  def dataset_path(self, stage: Stage) -> Path:
    if stage.kind == "noisy":
      return self.stage_dir(stage) / "dataset"
    return Path(stage.spec["path"])

  def is_done(self, stage: Stage) -> bool:
    return (self.stage_dir(stage) / "result.json").is_file()

  def stage_result(self, stage: Stage) -> dict:
    return json.loads((self.stage_dir(stage) / "result.json").read_text())["result"]

  # -- one stage
  def run_stage(self, stage: Stage) -> dict:
    """Run ``stage`` unless its ``result.json`` exists; returns its result."""
    d = self.stage_dir(stage)
    if self.is_done(stage):
      return self.stage_result(stage)
    with _stage_lock(d):
      if self.is_done(stage):  # another worker finished it while we waited
        return self.stage_result(stage)
      write_json_atomic(d / "spec.json", {"kind": stage.kind, "spec": stage.spec})
      log = d / "log.txt"
      t0 = time.time()
      s = stage.spec
      if stage.kind == "dataset":
        path = Path(s["path"])
        started = d / "started"
        if path.exists() and not started.exists():
          result = {"path": str(path), "built": False}
        elif not s["preset"]:
          raise SweepError(f"dataset {path} does not exist and the study sets no dataset_preset "
                           f"to build it (set dataset_preset=tiny|small|standard or build it)")
        else:
          if started.exists() and path.exists():  # an interrupted build of ours: start over
            shutil.rmtree(path)
          write_text_atomic(started, "")
          kwargs = {"overrides": list(s["set"])} if s.get("set") else {}
          result = self.runner.make_dataset(s["preset"], path, s["seed"], log, **kwargs)
          result |= {"built": True}
      elif stage.kind == "noisy":
        src = self.dataset_path(self._stages[s["dataset"]])
        result = add_depth_noise(src, d / "dataset", s["camera"], s["splits"], s["sigma"],
                                 s["seed"], progress=self.progress, frames=s.get("frames", 0),
                                 frame_stride=s.get("frame_stride", 1))
      elif stage.kind == "tables":
        result = self.runner.tables(self.dataset_path(self._stages[s["dataset"]]), s["camera"],
                                    list(s["set"]), d / "tables", log)
      elif stage.kind == "train":
        # paths are not part of the spec (the hash must not depend on where stages live)
        paths = []
        if s.get("dataset_field"):
          paths.append(f"{s['dataset_field']}={self.dataset_path(self._stages[s['dataset']])}")
        if s.get("tables"):
          paths.append(f"{s['tables_field']}={self.stage_dir(self._stages[s['tables']]) / 'tables'}")
        result = self.runner.train(s["config"], paths + list(s["set"]), d / "run", log)
      elif stage.kind == "dump":
        model = s["model"]
        checkpoint = None
        if model is not None:
          checkpoint = self.stage_dir(self._stages[model]) / "run" if model in self._stages else Path(model)
        kwargs = {}
        if s.get("tables"):
          kwargs["tables"] = self.stage_dir(self._stages[s["tables"]]) / "tables"
        if s.get("frames"):
          kwargs["frames"] = s["frames"]
        if s.get("frame_stride", 1) != 1:
          kwargs["frame_stride"] = s["frame_stride"]
        overrides = list(s["set"])
        if s.get("like_train"):
          image_wh, like = _train_resolution(s["like_train"]["config"], s["like_train"]["set"])
          kwargs["image_wh"] = image_wh
          overrides = like + overrides
        result = self.runner.dump(checkpoint, self.dataset_path(self._stages[s["dataset"]]),
                                  s["camera"], list(s["splits"]), s["source"], s["seed"], overrides,
                                  d / "dump", log, **kwargs)
      elif stage.kind == "evaluate":
        kwargs = {"frames": s["frames"]} if s.get("frames") else {}
        if s.get("frame_stride", 1) != 1:
          kwargs["frame_stride"] = s["frame_stride"]
        result = self.runner.evaluate(self.dataset_path(self._stages[s["dataset"]]),
                                      self.stage_dir(self._stages[s["dump"]]) / "dump",
                                      s["camera"], list(s["splits"]), list(s["set"]), d / "out", log,
                                      **kwargs)
      else:
        raise SweepError(f"unknown stage kind {stage.kind!r}")
      write_json_atomic(d / "result.json", {"kind": stage.kind, "spec": stage.spec,
                                            "seconds": time.time() - t0, "result": result})
      return result

  # -- one trial
  def trial_result_path(self, trial: ResolvedTrial) -> Path:
    return self.trial_dir(trial) / "result.json"

  def run_trial(self, plan: TrialPlan, bar=None) -> dict:
    """Run (or skip) every stage of one trial; writes config.json first, result.json last."""
    trial = plan.trial
    out = self.trial_result_path(trial)
    if out.is_file():
      done = json.loads(out.read_text())
      if done.get("stages") == [s.key for s in plan.stages()]:
        return done
      # the trial's config changed since that result: recompute it (stages stay cached)
    write_json_atomic(self.trial_dir(trial) / "config.json", {
      "study": self.study.name, "trial": trial.name, "labels": dict(trial.labels),
      "overrides": list(trial.overrides), "experiment": config_lib.to_dict(trial.experiment),
      "stages": {s.key: {"kind": s.kind, "spec": s.spec} for s in plan.stages()},
    })
    metrics = {}
    for stage in plan.stages():
      if bar is not None:
        bar.set_postfix_str(f"{trial.name}: {stage.kind}", refresh=True)
      result = self.run_stage(stage)
      if stage.kind == "evaluate":
        per_split = result.get("per_split", {})
        for split in stage.spec["splits"]:
          if split not in per_split:
            raise SweepError(f"trial {trial.name!r}: the evaluation has no {split!r} split "
                             f"(has {sorted(per_split)}; {self.stage_dir(stage)})")
          metrics[split] = {m: float(per_split[split][m]) for m in METRICS}
    result = {"study": self.study.name, "trial": trial.name, "labels": dict(trial.labels),
              "metrics": metrics,
              "stages": [s.key for s in plan.stages()]}
    write_json_atomic(out, result)
    return result

  # -- engines
  def run(self, engine: Literal["local", "ray"] = "local", ray_address: str | None = None) -> list[dict]:
    """Run every trial not yet finished; then write the study's results. Returns the
    per-trial results (in trial order)."""
    self.workdir.mkdir(parents=True, exist_ok=True)
    write_json_atomic(self.workdir / "study.json", {
      "study": config_lib.to_dict(self.study), "overrides": list(self.overrides),
      "trials": [t.name for t in self.trials]})
    if engine == "local":
      results = self._run_local()
    elif engine == "ray":
      results = self._run_ray(ray_address)
    else:
      raise SweepError(f"unknown engine {engine!r}; expected local or ray")
    self.write_results(results)
    return results

  def _run_local(self) -> list[dict]:
    from tqdm import tqdm  # noqa: PLC0415

    results = []
    with tqdm(total=len(self.plans), desc=f"sweep {self.study.name}", unit="trial",
              disable=not self.progress) as bar:
      for plan in self.plans:
        results.append(self.run_trial(plan, bar))
        bar.update(1)
    return results

  def _run_ray(self, address: str | None) -> list[dict]:
    try:
      import ray  # noqa: PLC0415
    except ImportError as e:
      raise SweepError("--engine ray needs Ray: pip install 'graspjax[ray]'") from e
    if not ray.is_initialized():
      ray.init(address=address or os.environ.get("RAY_ADDRESS") or None)
    # Datasets (and noisy copies) are shared by many trials and cheap: prepare them here.
    for plan in self.plans:
      self.run_stage(plan.dataset)
      if plan.noisy is not None:
        self.run_stage(plan.noisy)
      for stage in plan.tables.values():
        self.run_stage(stage)
    sweep = self

    @ray.remote
    def stage_task(key: str) -> dict:
      return sweep.run_stage(sweep._stages[key])

    @ray.remote
    def trial_task(index: int, *deps) -> dict:
      return sweep.run_trial(sweep.plans[index])

    train_refs = {}
    refs = []
    for i, plan in enumerate(self.plans):
      deps = []
      if plan.train is not None and not self.trial_result_path(plan.trial).is_file():
        key = plan.train.key
        if key not in train_refs:
          train_refs[key] = stage_task.remote(key)
        deps.append(train_refs[key])
      refs.append(trial_task.remote(i, *deps))
    return list(ray.get(refs))

  # -- results
  def records(self, results: list[dict]) -> list[dict]:
    """Flat rows: one per (trial, split) plus a ``mean`` split over the trial's splits."""
    return results_to_records(results)

  def write_results(self, results: list[dict]) -> None:
    write_study_results(self.study, results, self.workdir)


def results_to_records(results: list[dict]) -> list[dict]:
  """Per-trial results -> flat records ``{trial, <axis>: label, split, AP, AP0.8, AP0.4}``
  with a ``mean`` split (mean over the trial's splits) added per trial."""
  rows = []
  for r in results:
    per_split = r["metrics"]
    for split, m in per_split.items():
      rows.append({"trial": r["trial"], **r["labels"], "split": split, **{k: m[k] for k in METRICS}})
    if per_split:
      rows.append({"trial": r["trial"], **r["labels"], "split": "mean",
                   **{k: sum(m[k] for m in per_split.values()) / len(per_split) for k in METRICS}})
  return rows


def _fmt(v: float | None, digits: int) -> str:
  return "-" if v is None or (isinstance(v, float) and math.isnan(v)) else f"{v:.{digits}f}"


def markdown_table(spec: TableSpec, records: list[dict]) -> str:
  """A Markdown pivot table of ``records`` (see :class:`TableSpec`); missing cells are '-'."""
  long = [{**{k: v for k, v in r.items() if k not in METRICS}, "metric": m, "value": r[m]}
          for r in records if r["split"] in spec.splits for m in spec.metrics]

  def key(r, keys):
    return tuple(str(r.get(k, "")) for k in keys)

  def ordered(keys):
    out = []
    for r in long:
      k = key(r, keys)
      if k not in out:
        out.append(k)
    return out

  row_keys, col_keys = ordered(spec.rows), ordered(spec.cols)
  cells: dict[tuple, list[float]] = {}
  for r in long:
    cells.setdefault((key(r, spec.rows), key(r, spec.cols)), []).append(r["value"])
  head = [" / ".join(spec.rows)] + [" ".join(c) for c in col_keys]
  lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
  for rk in row_keys:
    vals = [cells.get((rk, ck)) for ck in col_keys]
    lines.append("| " + " | ".join([" ".join(rk)] + [
      _fmt(sum(v) / len(v) if v else None, spec.digits) for v in vals]) + " |")
  return f"**{spec.title}**\n\n" + "\n".join(lines) + "\n"


def write_study_results(study: StudyConfig, results: list[dict], workdir: Path) -> None:
  """``results.json``, ``results.csv``, ``results.md`` and ``plots/*.png`` in ``workdir``."""
  workdir = Path(workdir)
  records = results_to_records(results)
  write_json_atomic(workdir / "results.json", {"study": study.name, "trials": results})
  axis_names = [a.name for a in study.axes] + sorted(
    {k for t in study.trials for k, _ in t.labels} - {a.name for a in study.axes})
  fields = ["study", "trial", *axis_names, "split", *METRICS]
  buf = io.StringIO()
  w = csv.DictWriter(buf, fieldnames=fields, extrasaction="ignore", lineterminator="\n")
  w.writeheader()
  for r in records:
    w.writerow({"study": study.name, **{k: (f"{v:.4f}" if k in METRICS else v) for k, v in r.items()}})
  write_text_atomic(workdir / "results.csv", buf.getvalue())
  md = [f"## {study.name}\n"]
  if study.description:
    md.append(study.description.strip() + "\n")
  for spec in study.tables:
    md.append(markdown_table(spec, records))
  for spec in study.plots:
    from graspjax.viz.plots import make_plot  # noqa: PLC0415

    make_plot(spec, records, workdir / "plots" / f"{spec.name}.png")
    md.append(f"![{spec.name}](plots/{spec.name}.png)\n")
  if study.paper:
    md.append("Paper: " + study.paper.strip() + "\n")
  write_text_atomic(workdir / "results.md", "\n".join(md))


def default_workdir(study: StudyConfig) -> Path:
  return Path("runs") / "sweeps" / _safe_name(study.name)
