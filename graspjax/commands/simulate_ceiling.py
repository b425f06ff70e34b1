"""``graspjax simulate-ceiling``: the simulator's ceiling. Label grasps that the metric calls
good are executed alone and in clutter, with the hand coming in open and at the grasp width,
and tabulated by failure reason and by whose model the failure comes from.

The work is :func:`graspjax.sim.ceiling.label_ceiling`; bad input raises (a ValueError) and
the CLI's error boundary prints it as one line with exit code 2.
"""

from __future__ import annotations

from graspjax.commands import _common


def register(sub) -> None:
  p = sub.add_parser(
    "simulate-ceiling", help="execute metric-good label grasps: the simulator's own ceiling",
    description="Samples each frame's ground-truth label grasps, keeps those the metric calls "
    "good at --friction, executes them in MuJoCo with only their object on the table and with "
    "the whole scene, the hand coming in open and at the grasp width, and tabulates outcomes "
    "(ok, collision, approach, empty, slipped, dropped) and whose model each failure comes "
    "from. Writes OUT/ceiling.json and OUT/ceiling.md.")
  p.add_argument("--dataset", required=True, help="GraspNet-1Billion-layout root")
  p.add_argument("--camera", required=True, choices=("kinect", "realsense"))
  _common.add_scene_args(p, "test | test_seen | test_similar | test_novel | seen | ...")
  _common.add_frame_args(p, "sample label grasps of")
  p.add_argument("--per-frame", type=int, default=50,
                 help="label grasps sampled per frame before the metric's verdict (default 50)")
  p.add_argument("--friction", type=float, default=0.4,
                 help="friction of every contact and the metric's threshold (default 0.4)")
  p.add_argument("--seed", type=int, default=0, help="sampling seed")
  p.add_argument("--decomposition-cache", default="",
                 help="folder of cached convex decompositions (default "
                 "$GRASPJAX_DECOMPOSITION_CACHE or ~/.cache/graspjax/decompositions)")
  p.add_argument("--out", required=True, help="output folder (ceiling.json, ceiling.md)")
  p.add_argument("--overwrite", action="store_true", help="replace an earlier run in --out")
  _common.add_set_arg(p, "override a SimConfig field, e.g. --set grip_force=30")
  p.add_argument("--quiet", action="store_true", help="no per-frame lines")
  p.set_defaults(func=run)


def run(args) -> int:
  import json
  from pathlib import Path

  from graspjax import outputs
  from graspjax.data.graspnet import GraspNetDataset
  from graspjax.evaluation import scoring
  from graspjax.io import atomic_write_text
  from graspjax.sim import ceiling

  _common.check_frame_args(args.frames, args.frame_stride)
  if args.per_frame < 1:
    raise ValueError(f"--per-frame: expected >= 1, got {args.per_frame}")
  outputs.check_output_file(Path(args.out) / "ceiling.json", "--out", args.overwrite)
  cfg = _common.sim_config(args.friction, args.overrides)
  dataset = GraspNetDataset(args.dataset, args.camera)
  scenes = _common.select_scenes(dataset, args.split, args.scenes, args.allow_partial_split)
  frames = scoring.select_frames(dataset, scenes, args.frames, args.frame_stride)
  result = ceiling.label_ceiling(dataset, scenes, frames, cfg, args.per_frame, args.seed,
                                 cache_dir=args.decomposition_cache or None,
                                 progress=not args.quiet)
  result.update(camera=args.camera, scenes=scenes, frames=list(frames))
  text = ceiling.format_ceiling(result)
  atomic_write_text(Path(args.out) / "ceiling.json", json.dumps(result, indent=1) + "\n")
  atomic_write_text(Path(args.out) / "ceiling.md", text + "\n")
  print(text)
  print(f"wrote {Path(args.out) / 'ceiling.json'}")
  return 0
