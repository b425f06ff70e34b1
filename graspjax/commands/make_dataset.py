"""``graspjax make-dataset``: write a synthetic benchmark in the GraspNet-1Billion layout."""

from __future__ import annotations


def register(sub) -> None:
  p = sub.add_parser(
    "make-dataset",
    help="generate a synthetic GraspNet-format benchmark (objects, labels, scenes, renders)",
    description=(
      "Write models/, grasp_label/, scenes/ and collision_label/ in the GraspNet-1Billion "
      "layout (see data_tools/make_dataset.py). Resumable: rerun the same command to "
      "finish an interrupted run; the same seed gives byte-identical files."
    ),
  )
  p.add_argument("--out", required=True, help="dataset root folder")
  p.add_argument("--preset", default="tiny", help="test | tiny | small | small_v1 | standard (default tiny)")
  p.add_argument("--seed", type=int, default=0, help="master seed (default 0)")
  p.add_argument("--cameras", default=None,
                 help="comma-separated sensors to render (default: the preset's, kinect,realsense)")
  p.add_argument("--workers", type=int, default=1, help="processes (default 1; same as --engine local:N)")
  p.add_argument("--engine", default=None,
                 help="where objects and scenes are made: local:N (N processes) or ray[:ADDRESS] "
                 "(a Ray cluster: ray:auto on a cluster node; default address $RAY_ADDRESS)")
  p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                 help="override a DatasetConfig field, e.g. --set train_scenes=4 (repeatable)")
  p.add_argument("--quiet", action="store_true", help="no progress bars")
  p.set_defaults(func=run)


def run(args) -> int:
  import dataclasses
  import json
  import time

  from data_tools.build import check_target
  from data_tools.make_dataset import make_dataset, step_times
  from data_tools.presets import get_preset
  from graspjax.config import apply_overrides

  cfg = apply_overrides(get_preset(args.preset), args.overrides)
  if args.cameras:
    cfg = dataclasses.replace(cfg, cameras=tuple(c.strip() for c in args.cameras.split(",") if c.strip()))
  check_target(args.out)
  t0 = time.time()
  summary = make_dataset(args.out, cfg, seed=args.seed, workers=args.workers, progress=not args.quiet,
                         engine=args.engine)
  steps = {}
  for name, t in step_times(args.out).items():
    kind = name.split("_")[0] if name.startswith("object") else name.split("_", 2)[2].split("_")[0]
    s = steps.setdefault(kind, {"steps": 0, "wall_s": 0.0, "cpu_s": 0.0})
    s["steps"] += 1
    s["wall_s"] = round(s["wall_s"] + t["wall_s"], 2)
    s["cpu_s"] = round(s["cpu_s"] + t["cpu_s"], 2)
  print(json.dumps({"out": str(args.out), "preset": cfg.name, "seed": args.seed,
                    "wall_s": round(time.time() - t0, 1), **summary["counts"],
                    "step_times": steps}))
  return 0
