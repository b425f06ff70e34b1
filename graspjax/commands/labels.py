"""``graspjax labels build``: per-scene grasp tables for on-the-fly AVH labels; ``graspjax
labels size``: the device table store's size per device (``data.labels='store'``)."""

from __future__ import annotations

from graspjax.commands import _common


def register(sub) -> None:
  p = sub.add_parser("labels", help="ground-truth label tools (build per-scene grasp tables, "
                     "size the device table store)")
  lsub = p.add_subparsers(dest="labels_command", metavar="ACTION")
  b = lsub.add_parser(
    "build", help="build the compact per-scene grasp tables of a dataset",
    description="For every scene of the split: keep every grasp with 0 < mu <= threshold that "
    "collides neither with its object nor with the scene, in the frame-0 camera frame, and write "
    "OUT/scene_XXXX_<camera>.npz (default OUT = DATASET/grasp_tables). Prints one JSON line per "
    "scene (grasps, bytes per scene / per frame vs the 2.5 MB dense label) and a summary.")
  b.add_argument("--dataset", required=True, help="GraspNet-1Billion-layout root")
  b.add_argument("--camera", required=True, choices=("kinect", "realsense"))
  b.add_argument("--split", default="all",
                 help="split name (train, test, test_seen, ...; default all scenes present)")
  b.add_argument("--scenes", default="", help="scene ids, e.g. '0,1' or '100-129' (overrides --split)")
  b.add_argument("--out", default=None, help="output folder (default DATASET/grasp_tables)")
  b.add_argument("--overwrite", action="store_true",
                 help="replace existing tables (refused by default: other runs may read them)")
  b.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                 help="override a TableConfig field, e.g. --set friction_threshold=0.8")
  b.set_defaults(func=run_build)
  z = lsub.add_parser(
    "size", help="the device table store's size per device (data.labels='store')",
    description="From the grasp tables' small fields (no table is expanded): the scenes of the "
    "split, rows per scene (min / median / max), the padded rows M and orientation-set size U, "
    "bytes per row and the bytes per device of the compact store (point, friction, mask and the "
    "orientation index) and of the full tables, as one JSON object.")
  z.add_argument("--dataset", required=True, help="GraspNet-1Billion-layout root")
  z.add_argument("--camera", required=True, choices=("kinect", "realsense"))
  z.add_argument("--split", default="train",
                 help="split name (train, trainval, test, ...; default train)")
  z.add_argument("--tables", default=None, help="the grasp tables (default DATASET/grasp_tables)")
  z.set_defaults(func=run_size)
  p.set_defaults(func=lambda args: (p.print_help(), 0)[1])


def run_build(args) -> int:
  import json
  from pathlib import Path

  import numpy as np

  from graspjax import config as config_lib
  from graspjax.data import tables

  cfg = config_lib.apply_overrides(tables.TableConfig(), args.overrides)
  dataset = tables.open_dataset(args.dataset, args.camera)
  if args.scenes:
    scenes = dataset.scene_ids(_common.parse_scene_ids(args.scenes))
  else:
    scenes = (dataset.available_scene_ids() if args.split == "all"
              else dataset.scene_ids(args.split, missing="skip"))
  if not scenes:
    raise ValueError(f"no scenes of split {args.split!r} under {args.dataset}/scenes")
  out = Path(args.out) if args.out else Path(args.dataset) / "grasp_tables"
  existing = [p for p in (tables.table_path(out, s, args.camera) for s in scenes) if p.exists()]
  if existing and not args.overwrite:
    raise ValueError(f"{len(existing)} grasp table(s) exist already (e.g. {existing[0]}); other runs "
                     f"may use them: pass --out NEW_FOLDER for tables with other settings, or "
                     f"--overwrite to replace them")
  reports = tables.build_tables(args.dataset, args.camera, scenes, out, cfg)
  for r in reports:
    print(json.dumps(r))
  per_scene = float(np.mean([r["bytes_per_scene"] for r in reports]))
  per_frame = float(np.mean([r["bytes_per_frame"] for r in reports]))
  print(json.dumps(dict(summary=True, scenes=len(reports), config=config_lib.to_dict(cfg),
                        mean_grasps=float(np.mean([r["grasps"] for r in reports])),
                        mean_bytes_per_scene=per_scene, mean_bytes_per_frame=per_frame,
                        dense_bytes_per_image=reports[0]["dense_bytes_per_image"],
                        ratio_to_dense=per_frame / reports[0]["dense_bytes_per_image"])))
  return 0


def run_size(args) -> int:
  import json

  from graspjax.data import pipeline

  config = pipeline.PipelineConfig(dataset=args.dataset, camera=args.camera, split=args.split,
                                   tables=args.tables or "")
  print(json.dumps(pipeline.table_store_bytes(config)))
  return 0
