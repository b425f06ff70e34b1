"""``graspjax evaluate``: the GraspNet AP metric on a dump folder (fast, official semantics)."""

from __future__ import annotations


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
  which = p.add_mutually_exclusive_group(required=True)
  which.add_argument("--split", help="test | test_seen | test_similar | test_novel | seen | ...")
  which.add_argument("--scenes", help="scene ids, e.g. '100,101' or '100-129'")
  p.add_argument("--frames", type=int, default=0,
                 help="score N frames per scene: 0, S, ..., (N-1)*S for --frame-stride S "
                 "(default: every annotated frame, 256 in GraspNet)")
  p.add_argument("--frame-stride", type=int, default=1,
                 help="spacing S of the --frames subset (default 1: frames 0..N-1)")
  p.add_argument("--out", default="", help="folder for res.npy and the JSON summaries")
  p.add_argument("--missing-as-empty", action="store_true",
                 help="score missing dump files as empty images instead of failing")
  p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                 help="override an EvalConfig field, e.g. --set top_k=50")
  p.add_argument("--quiet", action="store_true", help="no progress bar")
  p.set_defaults(func=run)


def parse_scene_ids(text: str) -> list[int]:
  """'100,101,105-107' -> [100, 101, 105, 106, 107]."""
  out = []
  for part in text.split(","):
    part = part.strip()
    if not part:
      continue
    lo, sep, hi = part.partition("-")
    try:
      out.extend(range(int(lo), int(hi) + 1) if sep else [int(lo)])
    except ValueError:
      raise ValueError(f"--scenes: {part!r} is not an id or a range like 100-129") from None
  return out


def run(args) -> int:
  import re
  import sys
  import time

  from graspjax import config as config_lib
  from graspjax.data.graspnet import DatasetError, GraspNetDataset
  from graspjax.evaluation import evaluator as ev
  from graspjax.evaluation import report

  if args.frame_stride < 1:
    print(f"graspjax evaluate: --frame-stride: expected >= 1, "
          f"got {args.frame_stride}", file=sys.stderr)
    return 2
  try:
    cfg = config_lib.apply_overrides(ev.EvalConfig(), args.overrides)
    dataset = GraspNetDataset(args.dataset, args.camera)
    scenes = (dataset.scene_ids(args.split, missing="skip") if args.split
              else dataset.scene_ids(parse_scene_ids(args.scenes)))
    if not scenes:
      raise ev.EvaluationError(f"{args.dataset}: no scenes selected")
    if args.frames:
      frames = list(range(0, args.frames * args.frame_stride, args.frame_stride))
    else:
      ann = dataset.camera_dir(scenes[0]) / "annotations"
      frames = sorted(int(p.stem) for p in ann.glob("*.xml") if re.fullmatch(r"\d{4}", p.stem))
      if not frames:
        raise ev.EvaluationError(f"{ann}: no NNNN.xml annotation files")
    start = time.perf_counter()
    results = ev.evaluate(dataset, args.dump, scenes, frames, cfg, args.missing_as_empty,
                          progress=not args.quiet)
    seconds = time.perf_counter() - start
  except (config_lib.ConfigError, DatasetError, ev.EvaluationError, ValueError) as e:
    print(f"graspjax evaluate: {e}", file=sys.stderr)
    return 2
  summary = report.build_summary(results, args.camera, frames)
  summary["seconds"] = seconds
  summary["config"] = config_lib.to_dict(cfg)
  print(report.format_table(summary))
  print(f"{len(scenes)} scene(s) in {seconds:.1f} s")
  if args.out:
    paths = report.write_outputs(args.out, results, summary)
    print(f"wrote {paths['res.npy']} and {paths['summary.json']}")
  return 0
