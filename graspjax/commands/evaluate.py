"""``graspjax evaluate``: the GraspNet AP metric on a dump folder (fast, official semantics).

The work is :func:`graspjax.evaluation.scoring.score_dump`.
"""

from __future__ import annotations

from graspjax.commands import _common


def register(sub) -> None:
  p = sub.add_parser(
    "evaluate", help="score a dump folder with the GraspNet AP metric",
    description="Scores DUMP/scene_XXXX/<camera>/NNNN.npy grasp files (the official dump "
    "layout) with graspnetAPI's metric, re-implemented and vectorised. Prints an AP table; "
    "with --out writes res.npy (scenes, frames, 50, 6) like eval_all, summary.json, "
    "per_object.json and per_mu.json.")
  p.add_argument("--dataset", required=True, help="GraspNet-1Billion-layout root")
  p.add_argument("--dump", required=True, help="dump root holding scene_XXXX/<camera>/NNNN.npy")
  p.add_argument("--camera", required=True, choices=("kinect", "realsense"))
  _common.add_scene_args(p, "test | test_seen | test_similar | test_novel | seen | ...")
  _common.add_frame_args(p, "score")
  p.add_argument("--out", default="",
                 help="folder for res.npy and the JSON summaries (written as a set, summary.json "
                 "last: a folder without summary.json is incomplete and is redone)")
  p.add_argument("--overwrite", action="store_true", help="replace the results of an earlier run in --out")
  p.add_argument("--missing-as-empty", action="store_true",
                 help="score missing dump files as empty images instead of failing")
  p.add_argument("--engine", default="local",
                 help="where scenes are scored: local (here), local:N (N processes), ray[:ADDRESS]")
  _common.add_set_arg(p, "override an EvalConfig field, e.g. --set top_k=50")
  p.add_argument("--quiet", action="store_true", help="no progress bar")
  p.set_defaults(func=run)


def run(args) -> int:
  import sys
  from pathlib import Path

  from graspjax import config as config_lib
  from graspjax import outputs
  from graspjax.data.graspnet import GraspNetDataset
  from graspjax.evaluation import evaluator, report, scoring

  _common.check_frame_args(args.frames, args.frame_stride)
  if args.out:
    outputs.check_output_folder(args.out, "--out", {"--dump": args.dump, "--dataset": args.dataset})
    outputs.check_output_file(Path(args.out) / "summary.json", "--out", args.overwrite)
    left = [p.name for p in report.output_paths(args.out).values() if p.is_file()]
    if left and "summary.json" not in left:  # an interrupted earlier write
      print(f"NOTE: --out {args.out} holds an incomplete result ({', '.join(left)} without "
            "summary.json, which is written last): scoring again", file=sys.stderr)
  cfg = config_lib.apply_overrides(evaluator.EvalConfig(), args.overrides)
  dataset = GraspNetDataset(args.dataset, args.camera)
  scenes = _common.select_scenes(dataset, args.split, args.scenes, args.allow_partial_split)
  summary = scoring.score_dump(dataset, args.dump, scenes, args.frames, args.frame_stride, cfg,
                               out=args.out or None, missing_as_empty=args.missing_as_empty,
                               progress=not args.quiet, engine=args.engine)
  print(report.format_table(summary))
  print(f"{len(scenes)} scene(s) in {summary['seconds']:.1f} s")
  if args.out:
    print(f"wrote {summary['files']['res.npy']} and {summary['files']['summary.json']}")
  return 0
