"""Where a sweep's scored grasps go: AP beside the share that collide and that are empty.

For each row of a sweep (the trials with the same value of ``--axis`` and camera, averaged
over their seeds), the mean AP over seen / similar / novel and, from each trial's evaluate
stage in the stage store, the share of the scored grasps (after the metric's NMS and top-50
cut) that collide with the scene and that close on nothing. Several workdirs pool their
trials, as experiments/analysis/paired_difference.py does.

  python -m experiments.analysis outcomes runs/sweeps/main_small --axis method [--stages DIR]

``--axis`` may name several labels, comma-separated (``--axis model,where``): a row per
combination of their values, joined by " / ". Each trial also carries the label ``workdir``
(its workdir's folder name), as in experiments/analysis/paired_difference.py.

``--heldout`` adds the trainer's class precision@1 at labelled cells of held-out frames
(the last ``test_seen`` eval of the trial's train stage, ``run/metrics.jsonl``), averaged
over the row's trials, beside its chance level: it tells a model that ranks orientations
badly from one whose search loses the grasps.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections import defaultdict
from pathlib import Path

SPLITS = ("seen", "similar", "novel")


def heldout_precision(store: Path, trial: dict, split: str = "test_seen") -> tuple[float, float]:
  """(precision@1, chance) of the last ``split`` eval of the trial's train stage; NaNs for a
  trial that trains nothing (Random+FAS, the ground-truth oracles)."""
  train = [k for k in trial.get("stages", []) if k.startswith("train-")]
  if not train:
    return float("nan"), float("nan")
  path = store / train[0] / "run" / "metrics.jsonl"
  if not path.is_file():
    raise SystemExit(f"{path} does not exist: pass the sweep's --stages store")
  evals = [r for r in map(json.loads, path.read_text().splitlines())
           if r.get("kind") == "eval" and r.get("split") == split]
  if not evals:
    raise SystemExit(f"{path}: no '{split}' eval record (kind=eval) to read precision@1 from")
  return evals[-1]["precision@1"], evals[-1]["chance_precision"]


def trial_rows(workdir: Path, stages: Path | None, heldout: bool = False) -> list[dict]:
  """One record per finished trial: its labels, mean AP and evaluate-stage outcomes (and with
  ``heldout`` the train stage's held-out precision@1 and its chance level)."""
  store = stages or workdir / "stages"
  rows = []
  for path in sorted((workdir / "trials").glob("*/result.json")):
    trial = json.loads(path.read_text())
    evaluate = [k for k in trial.get("stages", []) if k.startswith("evaluate-")]
    if not evaluate:
      raise SystemExit(f"{path}: no evaluate stage listed under 'stages'")
    result_path = store / evaluate[-1] / "result.json"
    if not result_path.is_file():
      raise SystemExit(f"{result_path} does not exist: pass the sweep's --stages store")
    outcomes = json.loads(result_path.read_text())["result"].get("outcomes", {})
    ap = sum(trial["metrics"][s]["AP"] for s in SPLITS) / len(SPLITS)
    labels = {**trial["labels"], "workdir": workdir.resolve().name}
    rows.append({"labels": labels, "AP": ap, "grasps": outcomes.get("grasps", 0),
                 "collide": outcomes.get("collision_rate", float("nan")),
                 "empty": outcomes.get("empty_rate", float("nan"))})
    if heldout:
      rows[-1]["p1"], rows[-1]["chance"] = heldout_precision(store, trial)
  if not rows:
    raise SystemExit(f"{workdir}/trials: no finished trial (run the sweep first)")
  return rows


def main(argv=None) -> int:
  ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
  ap.add_argument("workdir", type=Path, nargs="+", help="sweep workdir(s); their trials are pooled")
  ap.add_argument("--axis", default="method",
                  help="label whose values are the rows (several: comma-separated)")
  ap.add_argument("--camera-label", default="camera", help="label whose values are the column groups")
  ap.add_argument("--stages", type=Path, default=None, help="stage store (default WORKDIR/stages)")
  ap.add_argument("--heldout", action="store_true",
                  help="add the train stage's held-out class precision@1 (and its chance level)")
  args = ap.parse_args(argv)
  keys = args.axis.split(",")
  groups: dict[tuple[str, str], list[dict]] = defaultdict(list)
  for w in args.workdir:
    for r in trial_rows(w, args.stages, args.heldout):
      value = " / ".join(str(r["labels"].get(k)) for k in keys)
      groups[(value, str(r["labels"].get(args.camera_label)))].append(r)
  extra = " held-out P@1 (chance) |" if args.heldout else ""
  print(f"| {args.axis} | {args.camera_label} | seeds | mean AP | scored grasps | collide | empty |{extra}")
  print("|---|---|---|---:|---:|---:|---:|" + ("---:|" if args.heldout else ""))
  for (value, camera), rs in sorted(groups.items(), key=lambda kv: (kv[0][1], kv[0][0])):
    n = len(rs)
    seeds = ",".join(sorted(str(r["labels"].get("seed", "")) for r in rs))
    grasps = sum(r["grasps"] for r in rs)
    # shares of all scored grasps of the row (seeds pooled, weighted by their grasp counts)
    collide = sum(r["collide"] * r["grasps"] for r in rs) / max(grasps, 1)
    empty = sum(r["empty"] * r["grasps"] for r in rs) / max(grasps, 1)
    cell = ""
    if args.heldout:
      cell = f" {sum(r['p1'] for r in rs) / n:.3f} ({sum(r['chance'] for r in rs) / n:.3f}) |"
    print(f"| {value} | {camera} | {seeds} | {sum(r['AP'] for r in rs) / n:.1f} | {grasps} | "
          f"{100 * collide:.1f}% | {100 * empty:.1f}% |{cell}")
  return 0


if __name__ == "__main__":
  sys.exit(main())
