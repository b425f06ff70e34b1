"""Where a sweep's scored grasps go: AP beside the share that collide and that are empty.

For each row of a sweep (the trials with the same value of ``--axis`` and camera, averaged
over their seeds), the mean AP over seen / similar / novel and, from each trial's evaluate
stage in the stage store, the share of the scored grasps (after the metric's NMS and top-50
cut) that collide with the scene and that close on nothing. Several workdirs pool their
trials, as experiments/paired_difference.py does.

  python experiments/outcomes.py runs/sweeps/main_small --axis method [--stages DIR]

``--axis`` may name several labels, comma-separated (``--axis model,where``): a row per
combination of their values, joined by " / ". Each trial also carries the label ``workdir``
(its workdir's folder name), as in experiments/paired_difference.py.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections import defaultdict
from pathlib import Path

SPLITS = ("seen", "similar", "novel")


def trial_rows(workdir: Path, stages: Path | None) -> list[dict]:
  """One record per finished trial: its labels, mean AP and evaluate-stage outcomes."""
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
  args = ap.parse_args(argv)
  keys = args.axis.split(",")
  groups: dict[tuple[str, str], list[dict]] = defaultdict(list)
  for w in args.workdir:
    for r in trial_rows(w, args.stages):
      value = " / ".join(str(r["labels"].get(k)) for k in keys)
      groups[(value, str(r["labels"].get(args.camera_label)))].append(r)
  print(f"| {args.axis} | {args.camera_label} | seeds | mean AP | scored grasps | collide | empty |")
  print("|---|---|---|---:|---:|---:|---:|")
  for (value, camera), rs in sorted(groups.items(), key=lambda kv: (kv[0][1], kv[0][0])):
    n = len(rs)
    seeds = ",".join(sorted(str(r["labels"].get("seed", "")) for r in rs))
    grasps = sum(r["grasps"] for r in rs)
    # shares of all scored grasps of the row (seeds pooled, weighted by their grasp counts)
    collide = sum(r["collide"] * r["grasps"] for r in rs) / max(grasps, 1)
    empty = sum(r["empty"] * r["grasps"] for r in rs) / max(grasps, 1)
    print(f"| {value} | {camera} | {seeds} | {sum(r['AP'] for r in rs) / n:.1f} | {grasps} | "
          f"{100 * collide:.1f}% | {100 * empty:.1f}% |")
  return 0


if __name__ == "__main__":
  sys.exit(main())
