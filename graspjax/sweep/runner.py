"""Running a study: materialise its datasets, plan its stages, run what is missing.

Each stage runs in ``STAGES/<kind>-<key>/`` (``STAGES`` = ``WORKDIR/stages`` or a store
shared by several studies) and writes ``result.json`` atomically as its last act; a stage
with a ``result.json`` is never run again, so an interrupted sweep rerun with the same
workdir finishes only what is missing. Each trial writes its resolved config
(``trials/<name>/config.json``) before it runs and its metrics (``result.json``) last.

The work goes through an engine (:mod:`graspjax.engines`) in waves: datasets (their
builder spreads objects and scenes over the engine), then noisy copies and grasp tables,
then every distinct training, then every distinct dump, then every distinct evaluation;
each trial then collects its results here. ``local`` runs all of it here, one stage after
another; ``local:N`` and ``ray[:ADDRESS]`` run each wave's stages in parallel. Each stage
asks the engine for what its kind declares (:meth:`Stage.resources` from the engine's
:class:`graspjax.engines.Placement`: the accelerator for train and dump stages when the
engine has one, e.g. ``--engine ray:auto,accelerator=gpu``; CPUs for the rest), and is
named in the engine's errors as ``<kind> stage <key>``.
"""

from __future__ import annotations

import contextlib
import dataclasses
import fcntl
import json
import os
import shutil
import time
from pathlib import Path
from typing import Any, Iterable

from tqdm import tqdm

from graspjax import config as config_lib
from graspjax import engines as engines_lib
from graspjax import outputs as outputs_lib
from graspjax.sweep import keys as keys_lib
from graspjax.sweep import results as results_lib
from graspjax.sweep.schema import (METRICS, ResolvedTrial, StudyConfig, SweepError, _safe_name,
                                       expand_trials)
from graspjax.sweep.stages import (Context, DatasetRef, Stage, TrialPlan, load_backend,
                                       plan_trial)


@contextlib.contextmanager
def _stage_lock(directory: Path):
  """An exclusive lock on a stage directory (several local processes or Ray workers)."""
  directory.mkdir(parents=True, exist_ok=True)
  with open(directory / ".lock", "w") as f:
    fcntl.flock(f, fcntl.LOCK_EX)
    try:
      yield
    finally:
      fcntl.flock(f, fcntl.LOCK_UN)


def is_done(ctx: Context, stage: Stage) -> bool:
  return (ctx.stage_dir(stage) / "result.json").is_file()


def run_stage(ctx: Context, stage: Stage) -> dict:
  """Run ``stage`` unless its ``result.json`` exists; returns its result."""
  d = ctx.stage_dir(stage)
  if is_done(ctx, stage):
    return json.loads((d / "result.json").read_text())["result"]
  with _stage_lock(d):
    if is_done(ctx, stage):  # another worker finished it while we waited
      return json.loads((d / "result.json").read_text())["result"]
    spec = stage.spec()
    results_lib.write_json(d / "spec.json", spec)
    t0 = time.time()
    result = stage.run(ctx)
    results_lib.write_json(d / "result.json", {**spec, "key": stage.key, "seconds": time.time() - t0,
                                               "environment": outputs_lib.environment(),
                                               "code": keys_lib.code_version(), "result": result})
    return result


def _run_stage_job(job: tuple) -> dict:
  """Engine task: one stage (module level, so it pickles).

  ``job`` is ``(ctx, stage)`` or ``(ctx, stage, key, code)`` with the key and code version
  the sweep computed: a worker whose graspjax computes another key (other code, e.g. an
  older install on a cluster node) would write where the sweep never looks, so it fails
  naming both versions instead."""
  ctx, stage, *expected = job
  if expected and stage.key != expected[0]:
    raise SweepError(f"{stage.kind} stage {expected[0]}: this worker computes key {stage.key} "
                     f"with graspjax {keys_lib.code_version()}, the sweep "
                     f"{expected[1]}: run the same code on the workers (the ray engine's "
                     f"package=upload ships this checkout)")
  if isinstance(ctx.backend, str):  # a backend spec: built in the worker
    ctx = dataclasses.replace(ctx, backend=load_backend(ctx.backend, progress=ctx.progress))
  return run_stage(ctx, stage)


def run_wave(engine: engines_lib.Engine, ctx: Context, stages: list[Stage]) -> list[dict]:
  """Run ``stages`` (independent of each other) through ``engine``; their results in order.

  Each stage asks for ``stage.resources(engine.placement)`` (an engine without a placement:
  the default :class:`graspjax.engines.Placement`, CPUs only) and is named
  ``<kind> stage <key>`` in the engine's errors; retries are the engine's default. A worker
  that computes another key than this process fails (:func:`_run_stage_job`)."""
  placement = getattr(engine, "placement", None) or engines_lib.Placement()
  jobs = [(ctx, s, s.key, keys_lib.code_version()) for s in stages]
  return engines_lib.run_all(engine, _run_stage_job, jobs,
                             resources=[s.resources(placement) for s in stages],
                             names=[f"{s.kind} stage {s.key}" for s in stages])


@dataclasses.dataclass(frozen=True)
class TrialJob:
  """One trial's remaining work: its stages in order, then its result file."""

  study: str
  plan: TrialPlan
  trial_dir: Path

  def result_path(self) -> Path:
    return self.trial_dir / "result.json"

  def keys(self) -> list[str]:
    return [s.key for s in self.plan.stages()]

  def cached(self) -> dict | None:
    out = self.result_path()
    if out.is_file():
      done = json.loads(out.read_text())
      if done.get("stages") == self.keys():
        return done
    return None  # never run, or its config changed since (its stages stay cached)

  def run(self, ctx: Context) -> dict:
    done = self.cached()
    if done is not None:
      return done
    trial = self.plan.trial
    results_lib.write_json(self.trial_dir / "config.json", {
      "study": self.study, "trial": trial.name, "labels": dict(trial.labels),
      "overrides": list(trial.overrides), "experiment": config_lib.to_dict(trial.experiment),
      "stages": {s.key: s.spec() for s in self.plan.stages()},
    })
    metrics, images = {}, {}
    for stage in self.plan.stages():
      result = run_stage(ctx, stage)
      if stage.kind == "evaluate":
        per_split = result.get("per_split", {})
        for split in stage.splits:
          if split not in per_split:
            raise SweepError(f"trial {trial.name!r}: the evaluation has no {split!r} split "
                             f"(has {sorted(per_split)}; {ctx.stage_dir(stage)})")
          metrics[split] = {m: float(per_split[split][m]) for m in METRICS}
          if split in result.get("per_image", {}):
            images[split] = result["per_image"][split]
    result = {"study": self.study, "trial": trial.name, "labels": dict(trial.labels),
              "metrics": metrics, "stages": self.keys()}
    if images:
      result["images"] = images
    results_lib.write_json(self.result_path(), result)
    return result


class Sweep:
  """A study's trials in ``workdir``; see the module docstring.

  Args:
    study: the study config.
    workdir: where trials, results and (by default) stages go.
    overrides: the sweep's ``--set`` (applied to the base before every trial's own).
    backend: who runs the stages (default: ``study.backend``, i.e. the library).
    dataset_builder: builds a missing synthetic preset (the CLI passes
      ``data_tools.make_dataset.build_preset``).
    only: run only these trials.
    stages: the stage store (default ``workdir/stages``).
  """

  def __init__(self, study: StudyConfig, workdir: str | os.PathLike, overrides: Iterable[str] = (),
               backend: Any = None, dataset_builder=None, progress: bool = True,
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
    self.progress = progress
    # a backend named by the study is rebuilt from its spec in worker processes
    self.backend_spec = study.backend if backend is None and study.backend else None
    if backend is None:
      backend = load_backend(study.backend, **({} if study.backend else
                                               {"dataset_builder": dataset_builder, "progress": progress}))
    self.backend = backend
    self.plans: list[TrialPlan] | None = None
    self.datasets: dict[tuple, DatasetRef] = {}

  # -- paths
  def trial_dir(self, trial: ResolvedTrial) -> Path:
    return self.workdir / "trials" / _safe_name(trial.name)

  def context(self, engine=None) -> Context:
    return Context(self.stage_root, self.backend, self.progress, engine)

  def stage_dir(self, stage: Stage) -> Path:
    return self.stage_root / stage.key

  # -- datasets and plans
  @staticmethod
  def _dataset_key(trial: ResolvedTrial) -> tuple:
    e = trial.experiment
    return (e.dataset, e.dataset_preset, e.dataset_seed, tuple(e.dataset_set))

  def materialise_datasets(self, build: bool = True, engine=None) -> dict[tuple, DatasetRef]:
    """Build every missing synthetic dataset (``build``) and digest each one."""
    for trial in self.trials:
      key = self._dataset_key(trial)
      if key in self.datasets:
        continue
      path, preset, seed, overrides = key
      started = Path(path).parent / f".{Path(path).name}.building"
      if build and (not Path(path).exists() or started.exists()):
        if not preset:
          raise SweepError(f"dataset {path} does not exist and the study sets no dataset_preset "
                           f"to build it (set dataset_preset=tiny|small|standard or build it)")
        Path(path).parent.mkdir(parents=True, exist_ok=True)
        if started.exists() and Path(path).exists():  # an interrupted build of ours: start over
          shutil.rmtree(path)
        started.write_text(json.dumps({"preset": preset, "seed": seed}))
        self.backend.make_dataset(preset, Path(path), seed, list(overrides),
                                  engines_lib.make_engine(engine))
        started.unlink()
      self.datasets[key] = DatasetRef(str(path), keys_lib.dataset_digest(path))
    return self.datasets

  def test_dataset(self, trial: ResolvedTrial) -> DatasetRef | None:
    """The trial's ``test_dataset`` (None: it tests on ``dataset``); it is never built."""
    path = trial.experiment.test_dataset
    if not path:
      return None
    key = ("test_dataset", path)
    if key not in self.datasets:
      if not Path(path).is_dir():
        raise SweepError(f"trial {trial.name!r}: test_dataset {path} does not exist (it is never "
                         f"built: make it, e.g. `graspjax make-dataset --preset small --out {path} "
                         f"--set train_scenes=0 --set test_seen_scenes=8 ...`)")
      self.datasets[key] = DatasetRef(str(path), keys_lib.dataset_digest(path))
    return self.datasets[key]

  def plan(self, build: bool = True, engine=None) -> list[TrialPlan]:
    """The trials' stages (materialises the datasets first; ``build=False`` only digests)."""
    datasets = self.materialise_datasets(build, engine)
    self.plans = [plan_trial(t, datasets[self._dataset_key(t)], self.test_dataset(t))
                  for t in self.trials]
    return self.plans

  def jobs(self) -> list[TrialJob]:
    return [TrialJob(self.study.name, p, self.trial_dir(p.trial)) for p in self.plans]

  def distinct(self, kinds: tuple[str, ...]) -> list[Stage]:
    """The plans' distinct stages of these kinds, in first-use order."""
    seen: dict[str, Stage] = {}
    for p in self.plans:
      for s in p.stages():
        if s.kind in kinds and s.key not in seen:
          seen[s.key] = s
    return list(seen.values())

  # -- running
  def run(self, engine: str | engines_lib.Engine = "local") -> list[dict]:
    """Run every trial not yet finished; then write the study's results. Returns the
    per-trial results (in trial order)."""
    engine = engines_lib.make_engine(engine)
    self.workdir.mkdir(parents=True, exist_ok=True)
    results_lib.write_json(self.workdir / "study.json", {
      "study": config_lib.to_dict(self.study), "overrides": list(self.overrides),
      "trials": [t.name for t in self.trials]})
    self.plan(build=True, engine=engine)
    ctx = self.context()
    jobs = self.jobs()
    todo = [j for j in jobs if j.cached() is None]
    if engine.workers != 1:  # parallel waves: shared inputs first, each distinct stage once
      remote = dataclasses.replace(ctx, backend=self.backend_spec) if self.backend_spec else ctx
      # CPU inputs, trainings (accelerator), dumps (accelerator), evaluations (CPU)
      for kinds in (("noisy", "tables"), ("train",), ("dump",), ("evaluate",)):
        stages = [s for s in self.distinct(kinds) if not is_done(ctx, s)
                  and any(s.key in j.keys() for j in todo)]
        run_wave(engine, remote, stages)
      done = {id(j): j.run(ctx) for j in todo}  # every stage is done: reads and writes results
    else:
      done = {}
      with tqdm(total=len(jobs), desc=f"sweep {self.study.name}", unit="trial",
                disable=not self.progress) as bar:
        for j in jobs:
          if j.cached() is None:
            bar.set_postfix_str(j.plan.trial.name, refresh=True)
            done[id(j)] = j.run(ctx)
          bar.update(1)
    results = [done.get(id(j)) or j.cached() for j in jobs]
    self.write_results(results)
    return results

  def write_results(self, results: list[dict]) -> None:
    results_lib.write_study_results(self.study, results, self.workdir)

  def describe(self) -> list[str]:
    """The ``--dry-run`` listing: trials and their stages, done or not."""
    if self.plans is None:
      self.plan(build=False)
    ctx = self.context()
    n = len({s.key for p in self.plans for s in p.stages()})
    lines = [f"study {self.study.name}: {len(self.trials)} trials, {n} distinct stages, "
             f"workdir {self.workdir}"]
    for ref in self.datasets.values():
      if ref.digest is None:
        lines.append(f"  dataset {ref.path}: not built yet (the stages below will get new keys "
                     f"once it is)")
    for plan in self.plans:
      lines.append(f"  {plan.trial.name}")
      for stage in plan.stages():
        mark = "done" if is_done(ctx, stage) else "todo"
        lines.append(f"    [{mark}] {stage.key}  {json.dumps(stage.config(), default=str)[:160]}")
    return lines
