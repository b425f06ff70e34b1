"""Per-grasp agreement of simulated execution with the metric, for each method of a
sim_rank run.

For every method in ``SIM_RANK/sim_rank.json`` and each friction it simulated, crosses
the simulated outcome of every grasp it attempted (the metric's top-k after NMS) with the
metric's verdict on that grasp (graspjax.sim.agreement.dump_agreement: collision, empty,
force closure at that friction or not). With ``--labels N`` it also simulates N sampled
ground-truth label grasps per image (graspjax.sim.agreement.label_agreement) on the same
scenes and frames. Writes OUT/sim_agreement.json and OUT/sim_agreement.md.

  python -m experiments.analysis sim_agreement --dataset data/synthetic_small --sim-rank runs/sim_rank_small_rs \
    --labels 20 --out runs/sim_agreement_rs
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path


def pct(v) -> str:
  return "n/a" if v is None else f"{100 * v:.1f}"


def summary_row(label: str, res: dict) -> str:
  """One Markdown row: n, agreement, P(sim ok | metric good), P(metric good | sim ok), and
  the two ways they disagree."""
  b = res.get("binary") or {}
  return (f"| {label} | {res['n']} | {pct(res['agreement'])} | {pct(res['precision'])} | "
          f"{pct(res['recall'])} | {b.get('metric_good_sim_fail', 0)} | "
          f"{b.get('metric_bad_sim_ok', 0)} |")


def main(argv=None) -> int:
  p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
  p.add_argument("--dataset", required=True)
  p.add_argument("--sim-rank", required=True, help="a sim_rank.py --out folder")
  p.add_argument("--labels", type=int, default=0,
                 help="also simulate this many label grasps per image (0: none)")
  p.add_argument("--out", required=True)
  args = p.parse_args(argv)

  from graspjax.data.graspnet import GraspNetDataset
  from graspjax.io import atomic_write_text
  from graspjax.sim import agreement
  from graspjax.sim import scene as scene_lib

  path = Path(args.sim_rank) / "sim_rank.json"
  if not path.is_file():
    raise SystemExit(f"--sim-rank {args.sim_rank}: no sim_rank.json (run experiments/analysis/sim_rank.py)")
  report = json.loads(path.read_text())
  ds = GraspNetDataset(args.dataset, report["camera"])
  scenes, frames = report["scenes"], report["frames"]
  out = {"sim_rank": str(path), "camera": report["camera"], "scenes": scenes, "frames": frames,
         "methods": [], "labels": {}}
  head = ("| grasps | n | agreement % | P(sim ok \\| metric good) % | "
          "P(metric good \\| sim ok) % | metric good, sim fails | metric bad, sim ok |\n"
          "|---|---:|---:|---:|---:|---:|---:|")
  text = [f"Per-grasp agreement, {report['camera']}, {len(scenes)} scenes x {len(frames)} "
          f"frames; each method's top-{report['top_k']} grasps per image ({path})."]
  for f in report["frictions"]:
    key = f"{f:g}"
    text += ["", f"**Friction {key}** (the metric's verdict: force closure at mu <= {key})", "",
             head]
    for m in report["methods"]:
      sim_out = m["sim"][key][str(report["k"][0])]["out"]
      res = agreement.dump_agreement(ds, m["dump"], sim_out, scenes, frames, f)
      out["methods"].append({"label": m["label"], "friction": f, **res})
      text.append(summary_row(m["label"], res))
      print(f"[{m['label']}] mu {key}: {res['n']} grasps, agreement {pct(res['agreement'])}%",
            flush=True)
    if args.labels:
      t0 = time.perf_counter()
      res = agreement.label_agreement(ds, scenes, frames, scene_lib.SimConfig(friction=f),
                                      per_frame=args.labels)
      res["wall_seconds"] = time.perf_counter() - t0
      out["labels"][key] = res
      text.append(summary_row(f"ground-truth labels ({args.labels} per image)", res))
    for m in [x for x in out["methods"] if x["friction"] == f and x["n"]]:
      text += ["", f"{m['label']}, friction {key}:", "", agreement.format_table(m)]
    if args.labels:
      text += ["", f"ground-truth labels, friction {key}:", "",
               agreement.format_table(out["labels"][key])]
  dest = Path(args.out)
  atomic_write_text(dest / "sim_agreement.json", json.dumps(out, indent=1, default=str) + "\n")
  atomic_write_text(dest / "sim_agreement.md", "\n".join(text) + "\n")
  print("\n".join(text))
  return 0


if __name__ == "__main__":
  sys.exit(main())
