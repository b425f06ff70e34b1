"""Score frames of a prediction dump with our evaluator and with graspnetAPI, and compare.

graspnetAPI runs in its own environment (``tools/graspnetapi-venv.sh``): its
``eval_grasp`` (NMS, per-object top 50, collision with the full models and the table,
dex-net force closure) and ``eval_scene``'s precision at k, on the same dump files that
``graspjax evaluate`` reads. Reports the grasps each side kept, the per-grasp agreement of
the outcomes (collision / empty / friction coefficient) and both APs.

  python -m experiments.analysis crosscheck_dump DATASET DUMP --camera realsense --scene 100 --frames 0,32
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests"))


def main(argv=None) -> int:
  ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
  ap.add_argument("dataset", type=Path)
  ap.add_argument("dump", type=Path, help="dump folder (scene_XXXX/<camera>/NNNN.npy)")
  ap.add_argument("--camera", default="realsense")
  ap.add_argument("--scene", type=int, required=True)
  ap.add_argument("--frames", default="0", help="comma-separated frame ids")
  ap.add_argument("--out", type=Path, default=None, help="JSON file for the comparison")
  args = ap.parse_args(argv)

  from conftest import Oracle, find_oracle_python
  from test_evaluation_scene import ORACLE_SCENE

  from graspjax import grasps as grasps_lib
  from graspjax.data.graspnet import GraspNetDataset
  from graspjax.evaluation import evaluator as ev
  from graspjax.io import atomic_write_text

  python = find_oracle_python()
  if python is None:
    print("graspnetAPI environment not found: build it with tools/graspnetapi-venv.sh "
          "(or set GRASPNETAPI_PYTHON)", file=sys.stderr)
    return 2
  frames = [int(f) for f in args.frames.split(",") if f.strip()]
  ds = GraspNetDataset(args.dataset, args.camera)
  try:  # read_dump: clear errors, and an empty frame's placeholder row read as no grasps
    dumps = {f: grasps_lib.read_dump(grasps_lib.dump_path(args.dump, args.scene, args.camera, f))
             for f in frames}
  except grasps_lib.GraspArrayError as e:
    print(f"{e} (dump the frame first)", file=sys.stderr)
    return 2
  t0 = time.perf_counter()
  ours = ev.evaluate_scene(ds, None, args.scene, frames, grasps_by_frame=dumps)
  t_ours = time.perf_counter() - t0
  with tempfile.TemporaryDirectory(prefix="crosscheck_") as tmp:
    t0 = time.perf_counter()
    off = Oracle(python, Path(tmp)).run(ORACLE_SCENE, timeout=3600, root=str(args.dataset),
                                        camera=args.camera, scene=args.scene, frames=frames,
                                        **{f"g{f}": dumps[f] for f in frames})
    t_off = time.perf_counter() - t0
  report = {"dataset": str(args.dataset), "dump": str(args.dump), "camera": args.camera,
            "scene": args.scene, "frames": []}
  total = same = 0
  for i, f in enumerate(frames):
    img, o = ours.images[i], off[f]
    kept_equal = img.grasps.shape == o["grasps"].shape and bool(
      np.allclose(img.grasps, o["grasps"], atol=1e-5))
    mine = np.where(img.collision | img.empty, -2.0, img.mu)
    n = min(len(mine), len(o["mu"]))
    theirs = np.where(o["collision"], -2.0, o["mu"])
    agree = int(np.sum(mine[:n] == theirs[:n])) if kept_equal else 0
    total += len(mine)
    same += agree
    report["frames"].append({
      "frame": f, "dump_rows": int(dumps[f].shape[0]), "scored_ours": int(len(mine)),
      "scored_graspnetapi": int(len(o["mu"])), "same_grasps_kept": kept_equal,
      "outcomes_agree": agree, "AP_ours": float(100 * np.mean(ours.precision[i])),
      "AP_graspnetapi": float(100 * np.mean(o["acc"]))})
  report["per_grasp_agreement"] = same / max(total, 1)
  report["AP_ours"] = float(ev.summarize(ours.precision)["AP"])
  report["AP_graspnetapi"] = float(100 * np.mean([off[f]["acc"] for f in frames]))
  report["seconds"] = {"ours": round(t_ours, 1), "graspnetapi": round(t_off, 1)}
  print(json.dumps(report, indent=1))
  if args.out:
    atomic_write_text(args.out, json.dumps(report, indent=1) + "\n")
  return 0


if __name__ == "__main__":
  raise SystemExit(main())
