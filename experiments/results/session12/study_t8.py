"""A finished sweep's trials again, each on its own trained model: ``checkpoint=`` of the
train stage its result.json names (so no trial trains, and one sweep call runs them all
with the evaluator's per-model caches warm). With ``--set dataset=...`` the models are
tested on another dataset's scenes (session 12: `small` with 8 test scenes per split).

  graspjax sweep experiments/results/session12/study_t8.py:STUDY,WORKDIR --set dataset=DIR ...

STUDY is a study of experiments/configs (its `small` scale), WORKDIR the finished sweep
under $RUNS (default /work/runs) whose trials are repeated; the stage store is
$RUNS/stages. Trials without a result there are left out. The stage keys are those of
``--set checkpoint=`` one trial at a time (queue.sh's first form).
"""

from __future__ import annotations

import dataclasses
import json
import os
from pathlib import Path

from graspjax.sweep import Trial, expand_trials, load_study
from graspjax.sweep.schema import _safe_name


def get_config(arg: str):
  study_name, workdir = arg.split(",")
  runs = Path(os.environ.get("RUNS", "/work/runs"))
  root = Path(__file__).resolve().parents[3]
  study = load_study(f"{root / 'experiments/configs' / study_name}.py:small")
  trials = []
  for t in expand_trials(study):
    path = runs / workdir / "trials" / _safe_name(t.name) / "result.json"
    if not path.is_file():
      continue
    train = next(s for s in json.loads(path.read_text())["stages"] if s.startswith("train-"))
    trials.append(Trial(t.name, tuple(t.overrides) + (f"checkpoint={runs / 'stages' / train / 'run'}",),
                        t.labels))
  return dataclasses.replace(study, axes=(), trials=tuple(trials))
