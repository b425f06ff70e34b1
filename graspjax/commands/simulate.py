"""``graspjax simulate``: execute a dump folder's grasps in MuJoCo (approach, close, lift, hold).
(``graspjax simulate-protocol`` is commands/simulate_protocol.py.)

The work is :func:`graspjax.sim.run.simulate`;
bad input raises (a ValueError) and the CLI's error boundary prints it as one line with exit
code 2.
"""

from __future__ import annotations

from graspjax.commands import _common


def register(sub) -> None:
  p = sub.add_parser(
    "simulate", help="execute dumped grasps in a MuJoCo simulation of the scenes",
    description="Executes the grasps of DUMP/scene_XXXX/<camera>/NNNN.npy on the benchmark's "
    "own scenes in MuJoCo: the objects at their annotated poses on the table, a free-floating "
    "parallel-jaw gripper with the metric's dimensions and force-limited fingers; each grasp "
    "alone from a fresh scene: approach along its axis with the hand open (0.1 m), close, lift "
    "0.15 m, hold 1 s. Writes "
    "OUT/scene_XXXX/<camera>/NNNN.npz (success, reason per dump row) and OUT/summary.json.")
  p.add_argument("--dataset", required=True, help="GraspNet-1Billion-layout root")
  p.add_argument("--dump", required=True, help="dump root holding scene_XXXX/<camera>/NNNN.npy")
  p.add_argument("--camera", required=True, choices=("kinect", "realsense"))
  _common.add_scene_args(p, "test | test_seen | test_similar | test_novel | seen | ...")
  p.add_argument("--out", required=True, help="output folder (per-frame .npz, summary.json)")
  p.add_argument("--overwrite", action="store_true",
                 help="replace the results of an earlier run in --out")
  _common.add_frame_args(p, "simulate")
  p.add_argument("--top-k", type=int, default=0,
                 help="attempt only what the metric scores: its NMS and selection, then the K "
                 "best per image (default 0: every row)")
  p.add_argument("--friction", type=float, default=0.4,
                 help="friction coefficient of every contact (0.4 / 0.8 mirror AP0.4 / AP0.8)")
  p.add_argument("--engine", default="local",
                 help="where scenes run: local (here), local:N (N processes), ray[:ADDRESS]")
  p.add_argument("--decomposition-cache", default="",
                 help="folder of cached convex decompositions (default "
                 "$GRASPJAX_DECOMPOSITION_CACHE or ~/.cache/graspjax/decompositions)")
  _common.add_set_arg(p, "override a SimConfig field, e.g. --set grip_force=30, --set "
                      "approach=grasp_width (the hand comes in at the grasp's width, not open)")
  p.add_argument("--quiet", action="store_true", help="no progress bar")
  p.set_defaults(func=run)


def run(args) -> int:
  from pathlib import Path

  from graspjax import outputs
  from graspjax.data.graspnet import GraspNetDataset
  from graspjax.evaluation import scoring
  from graspjax.sim import run as sim_run

  _common.check_frame_args(args.frames, args.frame_stride)
  if args.top_k < 0:
    raise ValueError(f"--top-k: expected >= 0, got {args.top_k}")
  outputs.check_output_file(Path(args.out) / "summary.json", "--out", args.overwrite)
  cfg = _common.sim_config(args.friction, args.overrides)
  dataset = GraspNetDataset(args.dataset, args.camera)
  scenes = _common.select_scenes(dataset, args.split, args.scenes, args.allow_partial_split)
  frames = scoring.select_frames(dataset, scenes, args.frames, args.frame_stride)
  summary = sim_run.simulate(dataset, args.dump, scenes, frames, cfg, args.top_k, args.out,
                             progress=not args.quiet, engine=args.engine,
                             cache_dir=args.decomposition_cache or None)
  rate = summary["success_rate"]
  print(f"{summary['attempts']} attempt(s), {summary['successes']} succeeded"
        + (f" ({100 * rate:.1f}%)" if rate is not None else "")
        + f", friction {cfg.friction}, {summary['seconds']:.1f} s "
        f"({summary['attempts_per_second'] or 0:.1f} attempts/s)")
  if args.top_k:
    at_k = summary["success_at_k"]
    lo, hi = at_k["interval"]
    print(f"sim-success@{args.top_k}: {at_k['success_at_k']:.1f}% (95% interval {lo:.1f}-{hi:.1f}, "
          f"{at_k['images']} images; missing grasps count as failures)")
  print("reasons: " + ", ".join(f"{k} {v}" for k, v in summary["reasons"].items() if v))
  print(f"wrote {Path(args.out) / 'summary.json'}")
  return 0
