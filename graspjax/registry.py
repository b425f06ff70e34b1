"""The trainable models and dump sources the harness knows, one entry each.

* :data:`TRAINERS`: config class (``module.QualName``) -> ``"module:function"`` that trains
  it in a workdir. ``graspjax train --config FILE`` and the sweep's train stage look the
  config's class up here, so a new model is one entry.
* :data:`PREDICTORS`: dump source name -> ``"module:function"``, a factory
  ``make_predictor(workdir, overrides) -> predict(rgb, depth, K) -> (N, 17)`` for sources
  that do not go through the AVH + FAS detector (the comparators). ``avn``, ``gt`` and
  ``random`` are :mod:`graspjax.inference`'s own.

Entries are strings, imported only when used, so ``graspjax --help`` stays fast and the
comparators' code loads only for their runs.
"""

from __future__ import annotations

import importlib
import json

from etils import epath
from typing import Any, Callable

from graspjax import config as config_lib

TRAINERS: dict[str, str] = {
  "graspjax.avn.trainer.TrainConfig": "graspjax.avn.trainer:train",
  "graspjax.avn.softfas_trainer.SoftFASTrainConfig": "graspjax.avn.softfas_trainer:train",  # AVN + soft-FAS loss
  "graspjax.pointnet.trainer.PointNetTrainConfig": "graspjax.pointnet.trainer:train",
  "graspjax.planar.trainer.GGCNNTrainConfig": "graspjax.planar.trainer:train",
  "graspjax.planar.trainer.ChuTrainConfig": "graspjax.planar.trainer:train",
}

PREDICTORS: dict[str, str] = {
  "pointnet": "graspjax.pointnet.trainer:make_predictor",  # Fang et al.'s point-cloud network
  "ggcnn": "graspjax.planar.trainer:make_predictor",       # GG-CNN (planar, depth)
  "chu": "graspjax.planar.trainer:make_predictor",         # Chu et al. (planar, RGD)
}


def _resolve(target: str) -> Callable:
  module, _, attr = target.partition(":")
  return getattr(importlib.import_module(module), attr)


def config_name(config: Any) -> str:
  kind = type(config)
  return f"{kind.__module__}.{kind.__qualname__}"


def trainer(config: Any) -> Callable:
  """The train function of ``config``'s class; ValueError naming the known ones otherwise."""
  name = config_name(config)
  if name not in TRAINERS:
    raise ValueError(f"no trainer for a {name} config; known config classes: {sorted(TRAINERS)}")
  return _resolve(TRAINERS[name])


RUN_FILES = ("config.json", "metrics.jsonl", "checkpoints", "environment.jsonl")
"""What a training run writes into its workdir (``environment.jsonl``: one
:func:`graspjax.outputs.environment` line per start or resume, with the mesh, so a run
continued on another machine says so; :mod:`graspjax.training.loop` writes them all)."""

PRESENTATION_FIELDS = frozenset({"progress"})
"""Config fields that change what a run shows, not what it computes: a run continued with
another value of one of them is the same run (``graspjax sweep --quiet`` turns bars off)."""


def _flat(d: dict, prefix: str = "") -> dict:
  out = {}
  for k, v in d.items():
    if isinstance(v, dict):
      out.update(_flat(v, f"{prefix}{k}."))
    else:
      out[f"{prefix}{k}"] = v
  return out


def check_workdir(config: Any, workdir, allow_changed: bool = False) -> bool:
  """Check a training workdir before anything is written; returns whether it holds a run.

  Refuses (ValueError naming the path and the fields): a file; a folder holding other
  things than a run; checkpoints without a ``config.json``; a run of another config class;
  a run whose config differs from ``config`` in a field other than the
  ``PRESENTATION_FIELDS`` (unless ``allow_changed``: the run then continues with the new
  config).
  """
  workdir = epath.Path(workdir)
  if workdir.exists() and not workdir.is_dir():
    raise ValueError(f"--workdir {workdir} is a file; expected a run folder")
  if not workdir.is_dir() or all(p.name == "environment.jsonl" for p in workdir.iterdir()):
    return False  # new (a start killed before config.json leaves only its environment line)
  others = sorted(p.name for p in workdir.iterdir() if p.name not in RUN_FILES and not p.name.startswith("."))
  path = workdir / "config.json"
  if not path.is_file():
    what = "checkpoints but no config.json" if (workdir / "checkpoints").exists() else f"{others[:5]}"
    raise ValueError(f"--workdir {workdir} is not a training run of ours (it holds {what}); choose a "
                     f"new or empty folder")
  try:
    old = json.loads(path.read_text())
  except json.JSONDecodeError as e:
    raise ValueError(f"{path}: not readable JSON ({e}); the run cannot be continued") from e
  new = json.loads(config_lib.to_json(config))
  old_f, new_f = _flat(old), _flat(new)
  # a run saved before a field existed holds that field at its default (config.from_dict);
  # fields it has that the config lacks, or a whole component it lacks, make it another kind
  missing_parts = [k for k, v in new.items() if isinstance(v, dict) and k not in old]
  if set(old_f) - set(new_f) or missing_parts:
    raise ValueError(f"{path}: that run has another kind of config (fields "
                     f"{sorted(set(old_f) ^ set(new_f))[:6]} differ); choose a new --workdir")
  if set(new_f) - set(old_f):
    old_f = _flat(json.loads(config_lib.to_json(config_lib.from_dict(type(config), old))))
  changed = sorted(k for k in new_f if old_f[k] != new_f[k] and k not in PRESENTATION_FIELDS)
  if changed and not allow_changed:
    shown = ", ".join(f"{k}: {old_f[k]!r} -> {new_f[k]!r}" for k in changed[:6])
    raise ValueError(f"--workdir {workdir} holds a run with another config ({shown}"
                     f"{' ...' if len(changed) > 6 else ''}); use a new --workdir, or "
                     f"--allow-changed-config to continue it with the new one")
  return True


def train(config: Any, workdir, allow_changed: bool = False) -> dict:
  """Train (or resume) ``config`` in ``workdir``; returns the trainer's final metrics.

  The workdir is checked first (:func:`check_workdir`); the trainer then runs through
  :func:`graspjax.training.loop.run`, which writes the run's files (process 0) once its
  restore has succeeded, and removes them again when a new run fails before its first
  checkpoint.
  """
  fn = trainer(config)
  check_workdir(config, workdir, allow_changed)
  return fn(config, workdir)


def predictor(source: str, workdir, overrides=()) -> Callable:
  """``predict(rgb, depth, K) -> (N, 17)`` of a registered comparator source."""
  if source not in PREDICTORS:
    raise ValueError(f"unknown dump source {source!r}; registered: {sorted(PREDICTORS)}")
  return _resolve(PREDICTORS[source])(str(workdir), list(overrides))
