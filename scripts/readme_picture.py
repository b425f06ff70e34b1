"""The README's picture: the best grasps of one dump frame, drawn as ``graspjax predict --viz`` does.

  python scripts/readme_picture.py DATASET DUMP --scene 100 --frame 0 --camera realsense \\
    --out docs/images/grasps.png [--top 15] [--title TEXT]

docs/images/grasps.png was made so (a 640x360 `tiny` variant, the friction-ranked
ground-truth heatmap searched by FAS):

  graspjax make-dataset --out DS --preset tiny --cameras realsense --set train_scenes=1 \\
    --set test_seen_scenes=1 --set test_similar_scenes=0 --set test_novel_scenes=0 \\
    --set "image_wh=[640,360]" --set "scene.num_objects=[3,4]"
  graspjax labels build --dataset DS --camera realsense --scenes 100 --out TABLES
  graspjax dump --dataset DS --camera realsense --scenes 100 --out DUMP --source gt \\
    --tables TABLES --frames 4 --frame-stride 64 --set labels.value=friction
  python scripts/readme_picture.py DS DUMP --scene 100 --frame 128 --out docs/images/grasps.png \\
    --title "Ground-truth heatmap (ranked by friction) + FAS: synthetic scene 100, frame 128, \\
    realsense, 640x360"

DUMP is a ``graspjax dump --out`` folder (``DUMP/scene_XXXX/<camera>/NNNN.npy``); the frame's
RGB image and intrinsics come from DATASET. The picture is
:func:`graspjax.viz.grippers.grasp_picture`'s, stored with a 256-colour palette to keep the
repository small.
"""

from __future__ import annotations

import argparse
import io
import sys

from PIL import Image

from graspjax import grasps as grasps_lib
from graspjax.data.graspnet import GraspNetDataset
from graspjax.io import atomic_write_bytes
from graspjax.viz import grippers


def main(argv=None) -> int:
  p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
  p.add_argument("dataset", help="GraspNet-layout dataset root")
  p.add_argument("dump", help="a graspjax dump --out folder")
  p.add_argument("--scene", type=int, default=100)
  p.add_argument("--frame", type=int, default=0)
  p.add_argument("--camera", default="realsense", choices=("kinect", "realsense"))
  p.add_argument("--top", type=int, default=15, help="best grasps drawn")
  p.add_argument("--title", default="", help="a line above the legend")
  p.add_argument("--out", required=True, help="output PNG")
  args = p.parse_args(argv)
  ds = GraspNetDataset(args.dataset, args.camera)
  g = grasps_lib.read_dump(grasps_lib.dump_path(args.dump, args.scene, args.camera, args.frame))
  picture = grippers.grasp_picture(ds.rgb(args.scene, args.frame), g, ds.camK(args.scene),
                                   top=args.top, title=args.title)
  buf = io.BytesIO()
  palette = Image.fromarray(picture).quantize(256, method=Image.Quantize.FASTOCTREE,
                                              dither=Image.Dither.NONE)
  palette.save(buf, "PNG", optimize=True)
  atomic_write_bytes(args.out, buf.getvalue())
  print(f"{min(args.top, len(g))} of {len(g)} grasps -> {args.out}")
  return 0


if __name__ == "__main__":
  sys.exit(main())
