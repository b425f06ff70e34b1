"""The study schema: typed study configs and their expansion into resolved trials.

A study config file (``experiments/configs/study_NAME.py``) defines ``get_config(arg)``
returning a :class:`StudyConfig`: a base :class:`ExperimentConfig` plus named trials,
given explicitly and/or as the cartesian product of :class:`Axis` values. Every trial and
every axis value is a tuple of dotted overrides:

* ``train.KEY=VALUE`` overrides a field of the train stage's TrainConfig, ``tables.`` of
  the grasp tables' TableConfig, ``dump.`` of the dump's DetectorConfig (``dump.labels.``
  of its ground-truth LabelConfig) and ``evaluate.`` of the evaluator's EvalConfig;
* ``noise.KEY=VALUE`` overrides a field of the test-depth noise model
  (:class:`graspjax.sweep.noise.DepthNoise`, e.g. ``noise.kind=correlated``);
* any other ``KEY=VALUE`` sets a typed field of :class:`ExperimentConfig`
  (``source=random``, ``test_camera=kinect``, ``test_depth_noise=0.005``,
  ``noise_on=fas``).

:mod:`graspjax.sweep.stages` turns a resolved trial into stages.
"""

from __future__ import annotations

import dataclasses
import itertools
import os
from typing import Iterable, Literal

from graspjax import config as config_lib
from graspjax import inference
from graspjax.sweep.errors import SweepError  # noqa: F401  (re-exported)
from graspjax.sweep.noise import DepthNoise

SPLITS = ("seen", "similar", "novel")
"""The test splits: a study's default, and what a trial's ``mean`` averages."""
ALL_SPLITS = SPLITS + ("val",)
"""Every split a trial may dump and score: the test splits and the validation split (where
studies choose settings; it never enters the ``mean``)."""
METRICS = ("AP", "AP0.8", "AP0.4")



@dataclasses.dataclass(frozen=True)
class ExperimentConfig:
  """One experiment = dataset + (trained model | candidate source) + test setting.

  Paths are relative to the directory the sweep runs in (the repository root).
  """

  dataset: str = "data/synthetic_small"
  """GraspNet-format dataset root (ours or GraspNet-1Billion)."""
  dataset_preset: str = ""
  """Synthetic preset (``graspjax make-dataset --preset``) that builds ``dataset`` when it
  is missing ('' = the dataset must exist)."""
  dataset_seed: int = 0
  """Seed passed to ``make-dataset`` when it builds the dataset."""
  dataset_set: tuple[str, ...] = ()
  """Overrides of the preset's DatasetConfig when it is built (e.g. ``cameras=['realsense']``)."""
  test_dataset: str = ""
  """Dataset whose test scenes are dumped and evaluated ('' = ``dataset``); models still train
  on ``dataset``, so more test scenes need no retraining. It must exist. A synthetic one
  must come from the same config and seed as ``dataset`` except for its scene counts
  (``train_scenes``, ``test_*_scenes``): every draw is seeded per scene, so the objects and
  the scenes both hold are identical (:func:`graspjax.sweep.stages.check_test_dataset`)."""
  train_config: str = "experiments/configs/train_small.py"
  """Train config file (``path.py`` or ``path.py:arg``; its ``get_config`` returns the
  TrainConfig the train stage resolves)."""
  train_set: tuple[str, ...] = ()
  """Overrides of that TrainConfig (dotted fields; trial ``train.K=V`` overrides append)."""
  train_camera: str = "realsense"
  """Camera whose frames train the model (the train config's ``data.camera``)."""
  tables_set: tuple[str, ...] = ()
  """Overrides of the grasp tables' TableConfig (``tables.K=V`` appends)."""
  seed: int = 0
  """Seed of the whole trial (the train config's ``seed``; random candidates, tie breaks)."""
  checkpoint: str = ""
  """Use this trained workdir instead of running the train stage ('' = train)."""
  source: str = "avn"
  """What dumps the grasps: the AVN's AVH, the ground-truth AVH (an orientation oracle),
  random orientations or the AVH of Fang et al.'s grasps (``pointnet_fas``, its network
  trained from ``train_config``), each + FAS; or a comparator trained from ``train_config``
  (``pointnet``, ``ggcnn``, ``chu``: :data:`graspjax.registry.PREDICTORS`)."""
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
  avh_grid_config: str = ""
  """For source ``pointnet_fas`` (whose train config is the point-cloud network's): an AVN
  train config file whose image size, V and A its AVH grid takes, the grid the AVN rows of
  the study search ('' = 384x288 with the detector's default V and A)."""
  test_depth_noise: float = 0.0
  """Std (metres) of Gaussian noise added to every valid test depth pixel (0 = none): the
  ``sigma`` of the noise model (i.i.d. by default; ``noise_set`` picks another)."""
  noise_seed: int = 0
  """Seed of the depth noise (the same noise for every trial at one level)."""
  noise_set: tuple[str, ...] = ()
  """Overrides of the test-depth noise model, a :class:`graspjax.sweep.noise.DepthNoise`
  whose ``sigma`` starts at ``test_depth_noise`` (``noise.K=V`` appends: ``noise.kind=z2``,
  ``noise.b=0.032``, ``noise.kind=holes``, ``noise.edge_drop=0.5``, ...). The noise is on
  when the resolved model changes depth (:meth:`DepthNoise.active`)."""
  noise_on: Literal["both", "network", "fas"] = "both"
  """Which reads of the dump see the noisy test depth: ``both`` (the network input and FAS,
  the original study), ``network`` (the network input only; FAS and its cell depths read
  the clean depth) or ``fas`` (FAS and its cell depths only; the network sees the clean
  frame). The evaluation always scores against the clean dataset."""
  dump_set: tuple[str, ...] = ()
  """Overrides of the dump's DetectorConfig (``labels.K=V``: the ground-truth AVH's
  LabelConfig; ``dump.K=V`` appends)."""
  evaluate_set: tuple[str, ...] = ()
  """Overrides of the evaluator's EvalConfig (``evaluate.K=V`` appends)."""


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
  splits: tuple[str, ...] = SPLITS + ("mean", "val")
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
  backend: str = ""
  """Who runs the stages: '' = the library, in process (:class:`graspjax.sweep.stages.Library`);
  ``module:factory`` or ``file.py:factory`` = the object ``factory()`` returns, with the
  same methods (tests plug in a fake one)."""


@dataclasses.dataclass(frozen=True)
class ResolvedTrial:
  """A trial with its overrides applied: the experiment plus its labels."""

  name: str
  experiment: ExperimentConfig
  labels: tuple[tuple[str, str], ...]
  overrides: tuple[str, ...]


_STAGE_PREFIXES = {"tables.": "tables_set", "train.": "train_set", "dump.": "dump_set",
                   "evaluate.": "evaluate_set", "noise.": "noise_set"}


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


def resolve_noise(exp: ExperimentConfig, where: str = "noise") -> DepthNoise | None:
  """The test-depth noise model of ``exp`` (``DepthNoise(sigma=test_depth_noise)`` with
  ``noise_set`` applied), or None when it changes no depth. Raises :class:`SweepError`
  naming ``where`` and the field for a bad override or value."""
  if exp.test_depth_noise < 0:
    raise SweepError(f"{where}: test_depth_noise must be >= 0, got {exp.test_depth_noise}")
  try:
    model = config_lib.apply_overrides(DepthNoise(sigma=float(exp.test_depth_noise)), exp.noise_set)
  except config_lib.ConfigError as e:
    raise SweepError(f"{where}: noise settings: {e}") from e
  model.validate(f"{where}: noise")
  return model if model.active() else None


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
    if exp.source not in inference.sources():
      raise SweepError(f"trial {t.name!r}: source {exp.source!r}: expected one of {inference.sources()}")
    for s in exp.splits:
      if s not in ALL_SPLITS:
        raise SweepError(f"trial {t.name!r}: unknown split {s!r}; expected one of {ALL_SPLITS}")
    noise = resolve_noise(exp, f"trial {t.name!r}")
    if noise is not None and exp.noise_on != "both" and exp.source not in inference.DETECTOR_SOURCES:
      raise SweepError(f"trial {t.name!r}: noise_on={exp.noise_on} splits the network input from "
                       f"FAS; source {exp.source!r} runs no FAS (expected one of "
                       f"{list(inference.DETECTOR_SOURCES)})")
    out.append(ResolvedTrial(t.name, exp, t.labels, tuple(overrides) + tuple(t.overrides)))
  return out


def load_study(spec: str | os.PathLike) -> StudyConfig:
  """Load a study config file (``path.py`` or ``path.py:arg``); checks the type."""
  study = config_lib.load_config(spec)
  if not isinstance(study, StudyConfig):
    raise SweepError(f"{spec}: get_config() returned {type(study).__name__}, expected StudyConfig")
  return study
