"""``graspjax store build``: decode a dataset's frames once into a frame store for training."""

from __future__ import annotations


def register(sub) -> None:
  p = sub.add_parser(
    "store", help="frame stores: a split's frames decoded once, for fast training input"
  )
  ssub = p.add_subparsers(dest="store_command", metavar="ACTION")
  b = ssub.add_parser(
    "build",
    help="convert a dataset's split into a frame store (ArrayRecord shards)",
    description="For every scene of the split, write STORE/shards/scene_XXXX.array_record "
    "with each frame's RGB, depth, K and camera pose decoded once, then STORE/store.json (the "
    "settings and the dataset's digest). Resumable: rerun the same command to finish an "
    "interrupted build (complete shards are kept). Train from it with --set data.store=STORE. "
    "Prints one JSON line.",
  )
  b.add_argument("--dataset", required=True, help="GraspNet-1Billion-layout root")
  b.add_argument("--camera", required=True, choices=("kinect", "realsense"))
  b.add_argument("--split", required=True, help="split name (train, test_seen, ..., or all)")
  b.add_argument("--out", required=True, help="the store folder")
  b.add_argument(
    "--frames",
    type=int,
    default=0,
    help="store only frames 0, S, ..., (N-1)*S of each scene for --frame-stride S (0: all); "
    "train from it with the same data.frames",
  )
  b.add_argument("--frame-stride", type=int, default=1, help="spacing S of the --frames subset")
  b.add_argument(
    "--frame-wh",
    default=None,
    help="store the images at W,H (default: the frames' own size; e.g. 640,360 for "
    "GraspNet at the paper's 384x288 with crops of scale >= 0.8: 4x smaller, faster to read)",
  )
  b.add_argument(
    "--engine",
    default="local",
    help="where scenes are converted: local, local:N (N processes) or ray[:ADDRESS]",
  )
  b.add_argument("--quiet", action="store_true", help="no progress bar")
  b.set_defaults(func=run_build)
  p.set_defaults(func=lambda args: (p.print_help(), 0)[1])


def run_build(args) -> int:
  import json

  from graspjax.commands import _common
  from graspjax.data import store

  _common.check_frame_args(args.frames, args.frame_stride)
  frames = tuple(range(0, args.frames * args.frame_stride, args.frame_stride))
  out = store.build_store(
    args.dataset,
    args.camera,
    args.split,
    args.out,
    frames=frames,
    frame_wh=store.parse_frame_wh(args.frame_wh) if args.frame_wh else None,
    engine=args.engine,
    progress=not args.quiet,
  )
  print(json.dumps({"store": str(args.out), **store.build_summary(out)}))
  return 0
