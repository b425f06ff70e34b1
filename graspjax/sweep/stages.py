"""Stages: the units of a sweep, each a small class behind one interface.

A trial expands into

``dataset`` (reuse, or build a synthetic preset) -> ``noisy`` (a copy of the test depth
with noise, only when the trial's noise model changes depth: ``test_depth_noise > 0`` or a
structured model of ``noise.*``, :mod:`.noise`) -> ``tables`` (per-scene grasp tables of
the train camera, and of the test camera for ``source='gt'``) -> ``train``
(``source='avn'``, ``'pointnet_fas'`` or a comparator, without a given checkpoint) -> ``dump``
-> ``evaluate`` (one dump and one evaluation for all the trial's test splits).
:func:`plan_trial` plans
them with the small planner of the trial's candidate source (:data:`SOURCE_PLANNERS`) and
that of its test data (:func:`_plan_test_data`).

The dump reads two datasets: the network input (``DumpStage.dataset``) and the depth that
FAS searches (``DumpStage.search_dataset``; None = the same), handed to the library's dump
as one :class:`graspjax.sweep.views.SearchDepthView`. ``noise_on`` says which of them is
the noisy copy: ``both`` (network = noisy, no separate search dataset: the original
study's stages and keys), ``network`` (network = noisy, search = clean) or
``fas`` (network = clean, search = noisy). The evaluation always reads the clean dataset.
A trial's ``test_dataset`` (the same objects, other or more test scenes; see
:func:`check_test_dataset`) takes ``dataset``'s place in every stage after training, so
more test scenes reuse the trained models.

Every stage holds resolved config dataclasses (a TrainConfig, a DumpConfig, an
EvalConfig, ...), not command-line strings, and calls the library in process through a
*backend* (:class:`Library` by default; tests plug in a fake one with the same methods).
Its :attr:`Stage.key` hashes its resolved config (JSON, every default included), the keys
or digests of what it reads, and the declared :attr:`Stage.version` of its kind (the
behaviour its outputs depend on), so a changed default, dataset, table, model or behaviour
makes a new stage instead of reusing a stale one, while an edit that changes no output
(a refactor, a docstring, another module) keeps every cached stage. Each kind's version is
bumped in the change that alters what it writes for the same config and inputs;
tests/test_stage_versions.py reruns a tiny trial of every kind against stored fingerprints
and fails on an output change without a bump. Identical stages are shared between trials
and studies (the stage store).
"""

from __future__ import annotations

import dataclasses
import importlib
import importlib.util
import json
from pathlib import Path
from typing import Any, Callable, ClassVar

from graspjax import config as config_lib
from graspjax import inference, registry
from graspjax.avn import trainer as avn_trainer
from graspjax.data import graspnet
from graspjax.data import tables as tables_lib
from graspjax.evaluation import scoring
from graspjax.evaluation.evaluator import EvalConfig
from graspjax.sweep import keys as keys_lib
from graspjax.sweep.noise import DepthNoise, add_depth_noise
from graspjax.sweep.schema import ALL_SPLITS, ExperimentConfig, ResolvedTrial, SweepError, resolve_noise
from graspjax.sweep.views import SearchDepthView

# dotted fields of a train config the train stage fills in (paths are not in the key)
TRAIN_DATASET, TRAIN_TABLES, TRAIN_CAMERA, TRAIN_SEED = "data.dataset", "data.tables", "data.camera", "seed"


def _has_field(cfg, dotted: str) -> bool:
  obj = cfg
  for part in dotted.split("."):
    if not dataclasses.is_dataclass(obj) or part not in {f.name for f in dataclasses.fields(obj)}:
      return False
    obj = getattr(obj, part)
  return True


def _set(cfg, dotted: str, value):
  return config_lib.set_field(cfg, dotted, value) if _has_field(cfg, dotted) else cfg


# ----------------------------------------------------------------------------- the interface


@dataclasses.dataclass(frozen=True)
class DatasetRef:
  """A dataset a stage reads: its folder and a digest of its content (None: not built yet)."""

  path: str
  digest: str | None


@dataclasses.dataclass(frozen=True)
class Context:
  """What a running stage needs besides itself (picklable: it travels to workers)."""

  stage_root: Path
  backend: Any
  progress: bool = False
  engine: Any = None

  def stage_dir(self, stage: "Stage") -> Path:
    return self.stage_root / stage.key

  def output(self, stage: "Stage") -> Path:
    return stage.output(self)


class Stage:
  """One unit of work. Subclasses are frozen dataclasses that define ``kind``,
  :meth:`config` (the resolved settings, JSON), :meth:`inputs` (what it reads: stages or
  digests), :meth:`run` and (optionally) :meth:`output`."""

  kind: ClassVar[str] = ""
  version: ClassVar[int] = 1
  """The version of the behaviour this kind's outputs depend on (it enters the key). Bump it
  in the change that makes the stage write something else for the same config and inputs."""
  accelerated: ClassVar[bool] = False
  """Whether this kind runs a network and so takes the engine's accelerator (train, dump)."""

  def resources(self, placement):
    """What this stage asks its engine for (a :class:`graspjax.engines.Resources`), from the
    engine's :class:`graspjax.engines.Placement`: ``placement.accelerated()`` for the kinds
    that run a network (:attr:`accelerated`), ``placement.cpu()`` for the rest."""
    return placement.accelerated() if self.accelerated else placement.cpu()

  def config(self) -> dict:
    raise NotImplementedError

  def inputs(self) -> dict[str, Any]:
    """Upstream :class:`Stage` objects or digest strings, by role."""
    return {}

  def upstream(self) -> list["Stage"]:
    return [v for v in self.inputs().values() if isinstance(v, Stage)]

  def spec(self) -> dict:
    """Everything the key hashes."""
    inputs = {k: (v.key if isinstance(v, Stage) else v) for k, v in self.inputs().items()}
    return {"kind": self.kind, "config": self.config(), "inputs": inputs, "version": self.version}

  @property
  def key(self) -> str:
    return f"{self.kind}-{keys_lib.digest(self.spec())}"

  def output(self, ctx: Context) -> Path:
    return ctx.stage_dir(self) / "out"

  def run(self, ctx: Context) -> dict:
    raise NotImplementedError


@dataclasses.dataclass(frozen=True)
class NoisyStage(Stage):
  """A copy of the dataset whose test depth carries noise (:mod:`.noise`): i.i.d. Gaussian
  of std ``sigma`` metres, or the structured model ``noise`` (a
  :class:`graspjax.sweep.noise.DepthNoise` of another kind than ``iid``; its
  :meth:`~graspjax.sweep.noise.DepthNoise.params` enter the key, ``sigma`` is then 0)."""

  kind: ClassVar[str] = "noisy"
  dataset: DatasetRef
  camera: str
  splits: tuple[str, ...]
  sigma: float
  seed: int
  frames: int = 0
  frame_stride: int = 1
  noise: Any = None  # graspjax.sweep.noise.DepthNoise | None (None: iid of `sigma`)

  def config(self):
    out = {"camera": self.camera, "splits": sorted(self.splits), "sigma": self.sigma,
           "seed": self.seed, "frames": self.frames, "frame_stride": self.frame_stride}
    if self.noise is not None:  # absent for iid noise: the original study's keys
      out["noise"] = self.noise.params()
    return out

  def model(self):
    """The :class:`graspjax.sweep.noise.DepthNoise` this stage writes."""
    return self.noise if self.noise is not None else DepthNoise("iid", sigma=self.sigma)

  def inputs(self):
    return {"dataset": self.dataset.digest}

  def output(self, ctx):
    return ctx.stage_dir(self) / "dataset"

  def run(self, ctx):
    return add_depth_noise(Path(self.dataset.path), self.output(ctx), self.camera, self.splits,
                           self.sigma, self.seed, progress=ctx.progress, frames=self.frames,
                           frame_stride=self.frame_stride, model=self.model())


@dataclasses.dataclass(frozen=True)
class TablesStage(Stage):
  """Per-scene grasp tables of one camera (:func:`graspjax.data.tables.build_tables`)."""

  kind: ClassVar[str] = "tables"
  dataset: DatasetRef
  camera: str
  table_config: Any  # graspjax.data.tables.TableConfig

  def config(self):
    return {"camera": self.camera, "tables": config_lib.to_dict(self.table_config)}

  def inputs(self):
    return {"dataset": self.dataset.digest}

  def output(self, ctx):
    return ctx.stage_dir(self) / "tables"

  def run(self, ctx):
    return ctx.backend.tables(Path(self.dataset.path), self.camera, self.table_config, self.output(ctx))


@dataclasses.dataclass(frozen=True)
class TrainStage(Stage):
  """Train a model from a resolved train config (dataset and table paths filled in at run
  time; they are not part of the key)."""

  kind: ClassVar[str] = "train"
  accelerated: ClassVar[bool] = True
  dataset: DatasetRef
  tables: TablesStage | None
  train_config: Any  # graspjax.avn.trainer.TrainConfig (or a comparator's config)

  def config(self):
    cfg = _set(_set(self.train_config, TRAIN_DATASET, ""), TRAIN_TABLES, "")
    kind = type(self.train_config)
    return {"class": f"{kind.__module__}.{kind.__qualname__}", "train": config_lib.to_dict(cfg)}

  def inputs(self):
    out = {"dataset": self.dataset.digest}
    if self.tables is not None:
      out["tables"] = self.tables
    return out

  def output(self, ctx):
    return ctx.stage_dir(self) / "run"

  def resolved(self, ctx) -> Any:
    """The train config with this run's dataset and table folders."""
    cfg = _set(self.train_config, TRAIN_DATASET, str(self.dataset.path))
    if self.tables is not None:
      cfg = _set(cfg, TRAIN_TABLES, str(self.tables.output(ctx)))
    return cfg

  def run(self, ctx):
    return ctx.backend.train(self.resolved(ctx), self.output(ctx))


def _dataset_input(dataset: "DatasetRef | Stage"):
  """What a key hashes for a dataset a stage reads: a stage (its key) or a digest."""
  return dataset if isinstance(dataset, Stage) else dataset.digest


def _dataset_path(dataset: "DatasetRef | Stage", ctx: Context) -> Path:
  return dataset.output(ctx) if isinstance(dataset, Stage) else Path(dataset.path)


@dataclasses.dataclass(frozen=True)
class DumpStage(Stage):
  """Dump grasps for every frame of the test splits (:func:`graspjax.inference.dump`).

  ``dataset`` feeds the network (and the frames dumped); ``search_dataset``, when given,
  is where the depth that FAS searches and the cell depths come from (the decomposition of
  the noise study: a clean copy beside a noisy one; the backend's ``dump`` gets it as its
  ``search_dataset`` keyword). Without it the key is the one of a dump that reads one
  dataset."""

  kind: ClassVar[str] = "dump"
  version: ClassVar[int] = 2  # 2: the detector's default search is occlusion-aware
  accelerated: ClassVar[bool] = True
  dataset: DatasetRef | NoisyStage
  splits: tuple[str, ...]
  dump_config: Any  # graspjax.inference.DumpConfig
  model: TrainStage | None = None
  checkpoint: str = ""
  """An existing training workdir (instead of ``model``); its config.json and newest
  checkpoint step are hashed."""
  tables: TablesStage | None = None
  search_dataset: DatasetRef | NoisyStage | None = None
  """The dataset FAS searches (None: ``dataset``); its digest or stage key enters the key."""

  def config(self):
    return {"splits": list(self.splits), "dump": config_lib.to_dict(self.dump_config)}

  def inputs(self):
    out = {"dataset": _dataset_input(self.dataset)}
    if self.search_dataset is not None:
      out["search_dataset"] = _dataset_input(self.search_dataset)
    if self.model is not None:
      out["model"] = self.model
    if self.checkpoint:
      try:
        out["checkpoint"] = keys_lib.checkpoint_digest(self.checkpoint)
      except FileNotFoundError as e:
        raise SweepError(f"checkpoint: {e}") from e
    if self.tables is not None:
      out["tables"] = self.tables
    return out

  def output(self, ctx):
    return ctx.stage_dir(self) / "dump"

  def run(self, ctx):
    dataset = _dataset_path(self.dataset, ctx)
    checkpoint = self.model.output(ctx) if self.model is not None else (self.checkpoint or None)
    tables = self.tables.output(ctx) if self.tables is not None else None
    scenes = split_scenes(dataset, self.splits)
    # backends without the keyword (older fakes) still run dumps that read one dataset
    extra = ({} if self.search_dataset is None
             else {"search_dataset": _dataset_path(self.search_dataset, ctx)})
    return ctx.backend.dump(dataset, scenes, self.dump_config, self.output(ctx), checkpoint, tables,
                            **extra)


@dataclasses.dataclass(frozen=True)
class EvaluateStage(Stage):
  """Score a dump with the GraspNet AP metric (:func:`graspjax.evaluation.scoring.score_dump`)."""

  kind: ClassVar[str] = "evaluate"
  version: ClassVar[int] = 2  # 2: ties with a friction cone decided with the C library's acos
  dataset: DatasetRef
  dump: DumpStage
  camera: str
  splits: tuple[str, ...]
  eval_config: Any  # graspjax.evaluation.evaluator.EvalConfig
  frames: int = 0
  frame_stride: int = 1

  def config(self):
    return {"camera": self.camera, "splits": list(self.splits), "frames": self.frames,
            "frame_stride": self.frame_stride, "evaluate": config_lib.to_dict(self.eval_config)}

  def inputs(self):
    return {"dataset": self.dataset.digest, "dump": self.dump}

  def run(self, ctx):
    dataset = Path(self.dataset.path)
    scenes = split_scenes(dataset, self.splits)
    return ctx.backend.evaluate(dataset, self.camera, self.dump.output(ctx), scenes, self.frames,
                                self.frame_stride, self.eval_config, self.output(ctx))


STAGE_KINDS: tuple[type[Stage], ...] = (NoisyStage, TablesStage, TrainStage, DumpStage, EvaluateStage)


def stage_versions() -> dict[str, int]:
  """``{kind: declared version}`` of every stage kind (what a results record keeps, so a
  later checkout can tell whether its stages still compute the same thing)."""
  return {cls.kind: cls.version for cls in STAGE_KINDS}


def split_scenes(dataset: Path, splits) -> list[int]:
  """Scene ids of the test splits present under ``dataset/scenes`` (sorted)."""
  ids = sorted({i for s in splits for i in graspnet.split_scene_ids(dataset, s)})
  if not ids:
    raise SweepError(f"{dataset}: no scene of the test splits {list(splits)} on disk")
  return ids


# ----------------------------------------------------------------------------- planning


@dataclasses.dataclass
class TrialPlan:
  """The stages of one trial, in order."""

  trial: ResolvedTrial
  dataset: DatasetRef
  noisy: NoisyStage | None
  tables: dict[str, TablesStage]
  train: TrainStage | None
  dump: DumpStage
  evaluation: EvaluateStage

  def stages(self) -> list[Stage]:
    out: list[Stage] = [self.noisy] if self.noisy is not None else []
    out += list(self.tables.values()) + ([self.train] if self.train is not None else [])
    return out + [self.dump, self.evaluation]


def resolve_train_config(path: str, overrides) -> Any:
  """The train config a file gives with ``overrides`` applied (any config dataclass)."""
  try:
    return config_lib.load_config(path, list(overrides))
  except (config_lib.ConfigError, FileNotFoundError, ValueError) as e:
    raise SweepError(f"train config {path} with {list(overrides)}: {e}") from e


SCENE_COUNTS = ("train_scenes", "test_seen_scenes", "test_similar_scenes", "test_novel_scenes")
"""The fields of a synthetic dataset's config that only say how many scenes it holds."""


def check_test_dataset(dataset: DatasetRef, test: DatasetRef) -> None:
  """Raise :class:`SweepError` unless ``test`` holds the objects ``dataset`` trains on.

  Two synthetic datasets (``dataset.json``) must share their seed and every config field
  but the scene counts (:data:`SCENE_COUNTS`; ``name`` is ignored too): every draw is
  seeded per object and per scene, so their objects and their common scenes are then
  identical. Two GraspNet-1Billion layouts must list the same object models."""
  metas = [Path(d.path) / "dataset.json" for d in (dataset, test)]
  if metas[0].is_file() != metas[1].is_file():
    raise SweepError(f"test_dataset {test.path}: one of it and dataset {dataset.path} is synthetic "
                     f"(dataset.json) and the other is not")
  if metas[0].is_file():
    have = [json.loads(m.read_text()) for m in metas]
    cfgs = [{k: v for k, v in h.get("config", {}).items() if k not in SCENE_COUNTS + ("name",)}
            for h in have]
    fields = sorted(k for k in set(cfgs[0]) | set(cfgs[1]) if cfgs[0].get(k) != cfgs[1].get(k))
    if have[0].get("seed") != have[1].get("seed"):
      fields = ["seed"] + fields
    if fields:
      raise SweepError(f"{metas[1]}: config differs from {metas[0]} in {fields}; a test_dataset "
                       f"may differ only in its scene counts {list(SCENE_COUNTS)}")
    return
  models = [sorted(p.name for p in (Path(d.path) / "models").glob("*")) for d in (dataset, test)]
  if models[0] != models[1]:
    raise SweepError(f"test_dataset {test.path}: its models/ differ from those of dataset {dataset.path}")


@dataclasses.dataclass
class TrialInputs:
  """What the planners of one trial share: the resolved trial, its datasets, the noise model
  and stage configs every kind of trial uses, and the grasp-table stages planned so far (one
  per camera and dataset).

  ``test`` is where the noisy copy, the dump, the evaluation and the ground-truth source's
  test tables read; the train stage and its tables read ``dataset``."""

  trial: ResolvedTrial
  dataset: DatasetRef
  test: DatasetRef
  noise: DepthNoise | None
  table_config: Any  # graspjax.data.tables.TableConfig
  eval_config: Any  # graspjax.evaluation.evaluator.EvalConfig
  tables: dict[str, TablesStage] = dataclasses.field(default_factory=dict)

  @classmethod
  def resolve(cls, trial: ResolvedTrial, dataset: DatasetRef,
              test_dataset: DatasetRef | None = None) -> TrialInputs:
    """The inputs of ``trial`` (:func:`check_test_dataset` checks a given ``test_dataset``
    against ``dataset`` once both are built); :class:`SweepError` names the trial and the
    bad setting."""
    exp, where = trial.experiment, f"trial {trial.name!r}"
    test = dataset
    if test_dataset is not None:
      if test_dataset.digest is not None and dataset.digest is not None:
        check_test_dataset(dataset, test_dataset)
      test = test_dataset
    noise = resolve_noise(exp, where)
    try:
      table_config = config_lib.apply_overrides(tables_lib.TableConfig(), exp.tables_set)
      eval_config = config_lib.apply_overrides(EvalConfig(), exp.evaluate_set)
    except config_lib.ConfigError as e:
      raise SweepError(f"{where}: {e}") from e
    return cls(trial, dataset, test, noise, table_config, eval_config)

  @property
  def exp(self) -> ExperimentConfig:
    return self.trial.experiment

  @property
  def where(self) -> str:
    """How errors name the trial."""
    return f"trial {self.trial.name!r}"

  @property
  def splits(self) -> tuple[str, ...]:
    """The splits the dump and the evaluation read, in :data:`ALL_SPLITS` order."""
    return tuple(s for s in ALL_SPLITS if s in self.exp.splits)

  def tables_for(self, camera: str, ds: DatasetRef | None = None) -> TablesStage:
    """The grasp-table stage of ``camera`` on ``ds`` (default ``dataset``), planned once."""
    ds = self.dataset if ds is None else ds
    key = camera if ds is self.dataset else f"{camera} (test_dataset)"
    if key not in self.tables:
      self.tables[key] = TablesStage(ds, camera, self.table_config)
    return self.tables[key]

  def train_config(self) -> Any:
    """The train config file's config with the trial's overrides, train camera and seed."""
    exp = self.exp
    cfg = resolve_train_config(exp.train_config, exp.train_set)
    return _set(_set(cfg, TRAIN_CAMERA, exp.train_camera), TRAIN_SEED, exp.seed)

  def train_stage(self) -> TrainStage:
    """The train stage of the trial's model on ``dataset`` (reading the train camera's grasp
    tables when its config has a tables folder)."""
    cfg = self.train_config()
    tables = self.tables_for(self.exp.train_camera) if _has_field(cfg, TRAIN_TABLES) else None
    return TrainStage(self.dataset, tables, cfg)

  def dump_config(self, model_config=None, image_wh: tuple[int, int] = (384, 288),
                  grid_sets: tuple[str, ...] = ()) -> Any:
    """The dump's :class:`graspjax.inference.DumpConfig`: the trial's source, test camera,
    seed and frames; ``model_config`` the AVN's (its size, V and A), or ``image_wh`` and
    ``grid_sets`` (``num_views=..``, ``num_angles=..``) for untrained candidates, before
    the trial's ``dump_set``."""
    exp = self.exp
    try:
      return inference.resolve_dump_config(
        exp.source, exp.test_camera, list(grid_sets) + list(exp.dump_set),
        model_config=model_config, image_wh=image_wh, seed=exp.seed, frames=exp.frames,
        frame_stride=exp.frame_stride)
    except config_lib.ConfigError as e:
      raise SweepError(f"{self.where}: dump settings: {e}") from e


@dataclasses.dataclass(frozen=True)
class SourcePlan:
  """What a trial's candidate source adds to its dump: the dump's config, the train stage of
  its model (None: a given checkpoint, or no model), that checkpoint, and the test camera's
  grasp tables it reads (the ground-truth source)."""

  dump_config: Any  # graspjax.inference.DumpConfig
  train: TrainStage | None = None
  checkpoint: str = ""
  tables: TablesStage | None = None


def _plan_avn(inputs: TrialInputs) -> SourcePlan:
  """The AVN's AVH + FAS: the AVN the trial's train stage trains, or its ``checkpoint``; the
  dump takes the model's image size, V, A and frame handling."""
  exp = inputs.exp
  if exp.checkpoint:
    try:
      model_config = avn_trainer.load_run_config(exp.checkpoint)
    except FileNotFoundError as e:
      raise SweepError(f"{inputs.where}: checkpoint: {e}") from e
    return SourcePlan(inputs.dump_config(model_config=model_config), checkpoint=exp.checkpoint)
  train = inputs.train_stage()
  return SourcePlan(inputs.dump_config(model_config=train.train_config), train=train)


def _plan_comparator(inputs: TrialInputs) -> SourcePlan:
  """A comparator (:data:`graspjax.registry.PREDICTORS`): the model the trial's train stage
  trains from its train config, or its ``checkpoint``; its own config decodes (``dump_set``
  overrides it)."""
  exp = inputs.exp
  if exp.checkpoint:
    return SourcePlan(inputs.dump_config(), checkpoint=exp.checkpoint)
  train = inputs.train_stage()
  return SourcePlan(inputs.dump_config(), train=train)


def _plan_random(inputs: TrialInputs) -> SourcePlan:
  """Random orientations + FAS, no model: with ``candidates_like_train`` on the AVH grid the
  train config's AVN works at (its image size, V and A), else at 384x288 with the detector's
  defaults."""
  exp = inputs.exp
  if not exp.candidates_like_train:
    return SourcePlan(inputs.dump_config())
  return SourcePlan(inputs.dump_config(**_avh_grid(inputs.train_config())))


def _avh_grid(cfg) -> dict:
  """The ``image_wh`` and ``grid_sets`` of :meth:`TrialInputs.dump_config` for candidates on
  the AVH grid of the AVN train config ``cfg`` (its image size, V and A)."""
  return {"image_wh": tuple(int(x) for x in cfg.data.image_wh),
          "grid_sets": (f"num_views={cfg.model.num_views}", f"num_angles={cfg.model.num_angles}")}


def _plan_pointnet_fas(inputs: TrialInputs) -> SourcePlan:
  """Fang et al.'s orientations + FAS (:mod:`graspjax.pointnet.hybrid`): the point-cloud
  network the trial's train stage trains from its train config (the ``pointnet``
  comparator's stage when the configs agree, so no extra training), or its
  ``checkpoint``; the AVH grid of ``avh_grid_config`` (an AVN train config file)."""
  exp = inputs.exp
  grid = {}
  if exp.avh_grid_config:
    grid = _avh_grid(resolve_train_config(exp.avh_grid_config, ()))
  dump_config = inputs.dump_config(**grid)
  if exp.checkpoint:
    return SourcePlan(dump_config, checkpoint=exp.checkpoint)
  return SourcePlan(dump_config, train=inputs.train_stage())


def _plan_gt(inputs: TrialInputs) -> SourcePlan:
  """The ground-truth AVH + FAS (an orientation oracle): candidates as for random, the AVH
  rasterised from the test camera's grasp tables of the test dataset."""
  plan = _plan_random(inputs)
  return dataclasses.replace(plan, tables=inputs.tables_for(inputs.exp.test_camera, inputs.test))


SOURCE_PLANNERS: dict[str, Callable[[TrialInputs], SourcePlan]] = {
  "avn": _plan_avn, "gt": _plan_gt, "random": _plan_random, "pointnet_fas": _plan_pointnet_fas}
"""Candidate source -> the planner of its part of a trial; every other source is a
comparator (:func:`_plan_comparator`)."""


def _plan_test_data(inputs: TrialInputs) -> tuple[NoisyStage | None, Any, Any]:
  """The noisy copy of the test depth (None when the trial adds no noise) and the two
  datasets the dump reads: the network's input and the one FAS searches (None: the same),
  as ``noise_on`` says (``both``: the noisy copy for both, the original study's keys)."""
  exp, test, noise = inputs.exp, inputs.test, inputs.noise
  if noise is None:
    return None, test, None
  iid = noise.kind == "iid"
  noisy = NoisyStage(test, exp.test_camera, tuple(sorted(exp.splits)), noise.sigma if iid else 0.0,
                     exp.noise_seed, exp.frames, exp.frame_stride, noise=None if iid else noise)
  if exp.noise_on != "both" and exp.source not in inference.DETECTOR_SOURCES:
    raise SweepError(f"{inputs.where}: noise_on={exp.noise_on}: source {exp.source!r} runs no FAS")
  network_input, search = {"both": (noisy, None), "network": (noisy, test),
                           "fas": (test, noisy)}[exp.noise_on]
  return noisy, network_input, search


def plan_trial(trial: ResolvedTrial, dataset: DatasetRef,
               test_dataset: DatasetRef | None = None) -> TrialPlan:
  """The stages of ``trial`` on the (materialised) ``dataset``; reads the train config file.

  ``test_dataset`` (None: ``dataset``) is where the noisy copy, the dump, the evaluation
  and the ground-truth source's test tables read; the train stage and its tables read
  ``dataset`` (:func:`check_test_dataset` checks that both hold the same objects).

  The trial's candidate source plans its model and dump settings (:data:`SOURCE_PLANNERS`),
  its noise its test data (:func:`_plan_test_data`); the train and test cameras only
  choose what those stages read."""
  inputs = TrialInputs.resolve(trial, dataset, test_dataset)
  exp = inputs.exp
  source = SOURCE_PLANNERS.get(exp.source, _plan_comparator)(inputs)
  noisy, network_input, search = _plan_test_data(inputs)
  dump = DumpStage(network_input, inputs.splits, source.dump_config, model=source.train,
                   checkpoint=source.checkpoint, tables=source.tables, search_dataset=search)
  evaluation = EvaluateStage(inputs.test, dump, exp.test_camera, inputs.splits, inputs.eval_config,
                             exp.frames, exp.frame_stride)
  return TrialPlan(trial, dataset, noisy, inputs.tables, source.train, dump, evaluation)


# ----------------------------------------------------------------------------- backends


class Library:
  """The stages' work, done by the library in this process (the default backend).

  ``dataset_builder(preset, out, seed, overrides, engine) -> dict`` builds a synthetic
  preset; the library does not import the offline tools, so the CLI passes
  ``data_tools.make_dataset.build_preset``. Without it, a missing dataset is an error.
  """

  def __init__(self, dataset_builder: Callable | None = None, progress: bool = True):
    self.dataset_builder = dataset_builder
    self.progress = progress

  def make_dataset(self, preset: str, out: Path, seed: int, overrides=(), engine=None) -> dict:
    if self.dataset_builder is None:
      raise SweepError(f"dataset {out} does not exist and this sweep has no dataset builder: "
                       f"run `graspjax make-dataset --preset {preset} --out {out}` first, or run "
                       f"the sweep with the graspjax command")
    return self.dataset_builder(preset, out, seed, list(overrides), engine)

  def tables(self, dataset: Path, camera: str, config, out: Path) -> dict:
    ds = tables_lib.open_dataset(dataset, camera)
    scenes = ds.available_scene_ids()
    if not scenes:
      raise SweepError(f"{dataset}: no scene of camera {camera} on disk")
    reports = tables_lib.build_tables(dataset, camera, scenes, out, config, progress=self.progress)
    return {"tables": str(out), "scenes": len(reports), "grasps": sum(r["grasps"] for r in reports)}

  def train(self, config, workdir: Path) -> dict:
    if not self.progress and getattr(config, "progress", False):
      # presentation only: the stage key was computed from the config before this
      config = dataclasses.replace(config, progress=False)
    result = registry.train(config, workdir)
    return {"workdir": str(workdir), "step": int(result.get("step", 0))}

  def dump(self, dataset: Path, scenes, config, out: Path, checkpoint, tables,
           search_dataset: Path | None = None) -> dict:
    """``dataset`` feeds the network; ``search_dataset`` (None: ``dataset``) the depth FAS
    searches and the cell depths: the dump then reads a
    :class:`graspjax.sweep.views.SearchDepthView` of the two."""
    if search_dataset is not None:
      dataset = SearchDepthView(dataset, search_dataset, config.camera)
    return inference.dump(dataset, scenes, out, config, checkpoint=checkpoint, tables=tables,
                          progress=self.progress, log=None)

  def evaluate(self, dataset: Path, camera: str, dump: Path, scenes, frames: int, frame_stride: int,
               config, out: Path) -> dict:
    summary = scoring.score_dump(graspnet.GraspNetDataset(dataset, camera), dump, scenes, frames,
                                 frame_stride, config, out, progress=self.progress)
    return {k: summary[k] for k in ("AP", "AP0.8", "AP0.4", "per_split", "per_image", "outcomes",
                                    "seconds")}


def load_backend(spec: str, **kwargs):
  """'' -> :class:`Library` (``kwargs`` passed on); ``module:factory`` or
  ``file.py:factory`` -> the object ``factory()`` returns."""
  if not spec:
    return Library(**kwargs)
  target, _, attr = spec.rpartition(":")
  if not target or not attr:
    raise SweepError(f"backend {spec!r}: expected '', 'module:factory' or 'file.py:factory'")
  if target.endswith(".py"):
    path = Path(target)
    if not path.is_file():
      raise SweepError(f"backend {spec!r}: file {path} does not exist")
    mspec = importlib.util.spec_from_file_location(f"_graspjax_backend_{path.stem}", path)
    module = importlib.util.module_from_spec(mspec)
    mspec.loader.exec_module(module)
  else:
    module = importlib.import_module(target)
  return getattr(module, attr)()
