"""``graspjax show-labels``: a frame with its ground-truth AVH and the top classes as grippers."""

from __future__ import annotations

from graspjax.commands import _common


def register(sub) -> None:
  p = sub.add_parser(
    "show-labels", help="draw a frame's ground-truth AVH (heatmap + top classes as grippers)",
    description="Rasterises the frame's AVH from its scene's grasp table exactly as training "
    "sees it (the evaluation view: centred crop of the network aspect, resized to --image-wh) "
    "and writes a PNG: the image, and beside it the max-over-classes heatmap with the top "
    "classes of the strongest cells drawn as grippers.")
  p.add_argument("dataset", help="GraspNet-1Billion-layout root")
  p.add_argument("--scene", type=int, required=True)
  p.add_argument("--camera", default=None, choices=("kinect", "realsense"),
                 help="default: the first camera the dataset has (kinect, then realsense)")
  p.add_argument("--frame", type=int, default=0)
  p.add_argument("--out", required=True, help="output PNG")
  p.add_argument("--tables", default="", help="grasp-table folder (default DATASET/grasp_tables)")
  p.add_argument("--image-wh", default="384,288", help="network image W,H (default 384,288)")
  p.add_argument("--cells", type=int, default=6, help="cells whose top classes are drawn")
  p.add_argument("--top-k", type=int, default=3, help="classes drawn per cell")
  p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                 help="override a LabelConfig field, e.g. --set value=friction")
  p.set_defaults(func=run)


def run(args) -> int:
  import json
  from pathlib import Path

  import numpy as np

  from graspjax import config as config_lib
  from graspjax.avn import labels as L
  from graspjax.data import pipeline, tables
  from graspjax.io import atomic_write_image
  from graspjax.viz import labels as viz

  camera = _common.default_camera(args.dataset, args.camera)
  label_config = config_lib.apply_overrides(L.LabelConfig(), args.overrides)
  try:
    out_w, out_h = (int(v) for v in args.image_wh.split(","))
  except ValueError:
    raise ValueError(f"--image-wh {args.image_wh!r}: expected 'W,H'") from None
  if out_w <= 0 or out_h <= 0 or out_w % 4 or out_h % 4:
    raise ValueError(f"--image-wh {args.image_wh!r}: W and H must be positive multiples of 4 (the AVH cell)")
  root = args.tables or str(Path(args.dataset) / "grasp_tables")
  n = tables.load_table(tables.table_path(root, args.scene, camera)).mask.shape[0]
  cfg = pipeline.PipelineConfig(dataset=args.dataset, camera=camera, tables=args.tables,
                                image_wh=(out_w, out_h), max_grasps=max(n, 1))
  load = pipeline.LoadFrame(cfg, label_config, max(n, 1), train=False)
  rec = load.random_map({"scene": args.scene, "frame": args.frame, "valid": True}, None)
  avh = np.asarray(L.rasterize_avh(L.GraspTable.from_batch(rec), rec["camera_pose"], rec["K"],
                                   (out_h, out_w), label_config,
                                   rec["depth"] if label_config.visibility else None))
  picture = viz.labels_picture(rec["rgb"], avh, rec["K"], rec["depth"], label_config.num_views,
                               label_config.num_angles, args.cells, args.top_k)
  path = atomic_write_image(args.out, picture)
  print(json.dumps({"out": str(path), "camera": camera, "positives": int((avh > 0).sum()),
                    "cells_with_positives": int((avh.max(-1) > 0).sum()), "grasps_in_table": n}))
  return 0
