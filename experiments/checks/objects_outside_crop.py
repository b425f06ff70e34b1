"""How many objects lie where the old 4:3 centre crop cannot see them?

  python experiments/checks/objects_outside_crop.py DATASET [--stride 16] [--network-wh 128,96]

For each camera, over the test scenes (ids >= 100) and every ``--stride``-th frame: the
share of object centres (annotated poses, projected with the camera's K) that fall inside
the frame but outside the centred crop of the network's aspect ratio, and the share that
fall outside the frame. Prints JSON.
"""

from __future__ import annotations

import argparse
import json


from graspjax.data import frames
from graspjax.data.graspnet import GraspNetDataset


def main(argv=None) -> int:
  ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
  ap.add_argument("dataset")
  ap.add_argument("--stride", type=int, default=16)
  ap.add_argument("--network-wh", default="128,96")
  a = ap.parse_args(argv)
  net_wh = frames.parse_wh(a.network_wh)
  out = {}
  for cam in ("realsense", "kinect"):
    ds = GraspNetDataset(a.dataset, cam)
    total = inside = outside_crop = 0
    for scene in [s for s in ds.available_scene_ids() if s >= 100]:
      K = ds.camK(scene)
      h, w = ds.depth(scene, 0).shape
      x0, _, cw, _ = frames.network_crop((h, w), net_wh, "crop")
      for f in ds.frame_ids(scene)[:: a.stride]:
        _, poses = ds.object_poses(scene, f)
        c = poses[:, :3, 3]
        u = K[0, 0] * c[:, 0] / c[:, 2] + K[0, 2]
        v = K[1, 1] * c[:, 1] / c[:, 2] + K[1, 2]
        ins = (u >= 0) & (u < w) & (v >= 0) & (v < h)
        total += len(u)
        inside += int(ins.sum())
        outside_crop += int((ins & ((u < x0) | (u >= x0 + cw))).sum())
    out[cam] = {"object_centres": total, "in_frame_outside_crop": round(outside_crop / max(total, 1), 4),
                "outside_frame": round(1 - inside / max(total, 1), 4)}
  print(json.dumps(out))
  return 0


if __name__ == "__main__":
  raise SystemExit(main())
