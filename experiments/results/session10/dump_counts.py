"""How many grasps each trial's dump holds (before the metric's NMS and top-50 cut), summed
over its test images, beside the count the metric scored (outcomes.py's "scored grasps").

  python experiments/results/session10/dump_counts.py /work/runs/nd_realsense /work/runs/nd_realsense_released \
    --stages /work/runs/stages
"""
import argparse
import json
from pathlib import Path

import numpy as np

ap = argparse.ArgumentParser()
ap.add_argument("workdir", type=Path, nargs="+")
ap.add_argument("--stages", type=Path, required=True)
args = ap.parse_args()
print("| workdir | trial | images | dumped grasps | per image | scored grasps |")
print("|---|---|---:|---:|---:|---:|")
for w in args.workdir:
  for path in sorted((w / "trials").glob("*/result.json")):
    trial = json.loads(path.read_text())
    dump = [k for k in trial["stages"] if k.startswith("dump-")][-1]
    evaluate = [k for k in trial["stages"] if k.startswith("evaluate-")][-1]
    files = sorted((args.stages / dump / "dump").glob("scene_*/*/*.npy"))
    n = sum(np.load(f, mmap_mode="r").shape[0] for f in files)
    scored = json.loads((args.stages / evaluate / "result.json").read_text())["result"]["outcomes"]["grasps"]
    print(f"| {w.name} | {trial['trial']} | {len(files)} | {n} | {n / max(len(files), 1):.1f} | {scored} |")
