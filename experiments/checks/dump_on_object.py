"""Where do a dump's grasps sit: the share of grasp points that project onto an object.

For every frame file of a prediction dump (``DUMP/scene_XXXX/<camera>/FFFF.npy``, the
official layout that ``graspjax dump`` writes), projects each grasp's translation with the scene's ``camK`` and looks
it up in the frame's segmentation (``label/FFFF.png``): an object pixel (label > 0), or
the table / background. A detector whose grasps miss the objects shows up here before
the metric calls them empty.

  python experiments/checks/dump_on_object.py data/synthetic_small DUMP [DUMP ...] --camera realsense
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np


def on_object(dataset, dump: Path, camera: str) -> dict:
  """``{"grasps": n, "on_object": k, "outside_image": m, "frames": f}`` of one dump."""
  from graspjax.geometry import project
  from graspjax.grasps import read_dump

  files = sorted(dump.glob(f"scene_*/{camera}/*.npy"))
  if not files:
    raise FileNotFoundError(
      f"{dump}: no scene_XXXX/{camera}/FFFF.npy files; pass the folder `graspjax dump --out` "
      f"wrote, and the camera it was dumped for (--camera)")
  n = k = out = 0
  for f in files:
    scene, frame = int(f.parent.parent.name.split("_")[1]), int(f.stem)
    g = read_dump(f)
    if len(g) == 0:
      continue
    K = dataset.camK(scene)
    label = dataset.label(scene, frame)
    t = g[:, 13:16]
    u, v = np.round(np.asarray(project(t, K))).T
    inside = ((t[:, 2] > 0) & np.isfinite(u) & np.isfinite(v) & (u >= 0) & (u < label.shape[1])
              & (v >= 0) & (v < label.shape[0]))
    k += int(np.sum(label[v[inside].astype(int), u[inside].astype(int)] > 0))
    out += int(np.sum(~inside))
    n += len(g)
  return {"grasps": n, "on_object": k, "outside_image": out, "frames": len(files),
          "on_object_rate": k / n if n else float("nan")}


def main() -> int:
  ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
  ap.add_argument("dataset")
  ap.add_argument("dumps", nargs="+", type=Path)
  ap.add_argument("--camera", default="realsense")
  args = ap.parse_args()
  from graspjax.data.graspnet import GraspNetDataset

  try:
    ds = GraspNetDataset(args.dataset, args.camera)
    for d in args.dumps:
      print(json.dumps({"dump": str(d), **on_object(ds, d, args.camera)}))
  except (FileNotFoundError, ValueError) as e:
    print(f"error: {e}", file=sys.stderr)
    return 2
  return 0


if __name__ == "__main__":
  raise SystemExit(main())
