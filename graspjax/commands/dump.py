"""``graspjax dump``: official prediction dumps for every frame of a split.

Writes ``OUT/scene_XXXX/<camera>/NNNN.npy`` for ``graspjax evaluate`` and graspnetAPI;
resumable. The loop is :func:`graspjax.inference.dump`.
"""

from __future__ import annotations

from graspjax.commands import _common


def register(sub) -> None:
  p = sub.add_parser(
    "dump", help="write official grasp dumps for a split (AVN / GT-AVH / random + FAS + NMS)",
    description="Run the detector on every frame of a split and write DUMP/scene_XXXX/<camera>/"
    "NNNN.npy grasp files (resumable; DUMP/dump_config.json records the settings).")
  p.add_argument("--dataset", required=True, help="GraspNet-1Billion-layout root")
  p.add_argument("--camera", required=True, choices=("kinect", "realsense"))
  _common.add_scene_args(p)
  p.add_argument("--out", required=True, help="dump root")
  p.add_argument("--store", default="",
                 help="read the frames' RGB and depth from this frame store (`graspjax store "
                 "build` without --frame-wh) instead of decoding their PNGs: the same files")
  p.add_argument("--source", default="avn",
                 choices=("avn", "gt", "random", "pointnet_fas", "pointnet", "ggcnn", "chu"),
                 help="avn / gt / random candidates + FAS, pointnet_fas (Fang et al.'s grasps as "
                 "the AVH + FAS; --checkpoint: a pointnet run), or a trained comparator: pointnet "
                 "(Fang et al.), ggcnn (GG-CNN), chu (Chu et al.)")
  p.add_argument("--checkpoint", default="",
                 help="training workdir (source avn, pointnet_fas or a comparator)")
  p.add_argument("--tables", default="", help="grasp tables folder (source gt; default DATASET/grasp_tables)")
  p.add_argument("--seed", type=int, default=0, help="seed of random candidates and tie breaks")
  _common.add_frame_args(p)
  p.add_argument("--image-wh", default="384,288",
                 help="network input W,H (sources gt/random/pointnet_fas; avn takes the "
                 "checkpoint's)")
  p.add_argument("--batch-size", type=int, default=4,
                 help="frames per detector call, split over the local accelerators (rounded up "
                 "to a multiple of them)")
  p.add_argument("--readers", type=int, default=0,
                 help="threads reading frames ahead of the device (default 0: the host's cores; "
                 "results do not depend on it)")
  p.add_argument("--engine", default="local",
                 help="where scenes are dumped: local (this process), local:N (N processes), "
                 "ray[:ADDRESS] (see graspjax.engines); each scene by one process into --out")
  p.add_argument("--overwrite", action="store_true", help="recompute frames that already exist")
  p.add_argument("--skip-missing", action="store_true",
                 help="dump the requested frames that can be read and list those whose RGB or "
                 "depth file is missing under 'skipped' in DUMP/dump_config.json (default: refuse "
                 "them)")
  p.add_argument("--quiet", action="store_true", help="no progress bar")
  _common.add_set_arg(p, "override a DetectorConfig field, e.g. --set top_n=500 --set fas.widths=[0.1]; "
                      "with --source gt, labels.K=V sets a LabelConfig field of the ground-truth AVH, "
                      "e.g. --set labels.value=friction (candidates ranked by their best mu); "
                      "frame.K=V sets how frames reach the network and FAS (FrameConfig: frame.mode=resize|crop, "
                      "frame.fas_input=frame|network, frame.fas_stride=N, "
                      "frame.fas_window=focal|fixed, frame.workspace=all|plane|gt: where "
                      "candidates may go); for a "
                      "comparator, a field of its own config (its decoding)")
  p.set_defaults(func=run)


def run(args) -> int:
  from graspjax import inference
  from graspjax.data.frames import parse_wh
  from graspjax.data.store import open_frames

  _common.check_frame_args(args.frames, args.frame_stride)
  _common.check_positive(args.batch_size, "--batch-size")
  if args.readers < 0:
    raise ValueError(f"--readers: expected >= 0 (0: the host's cores), got {args.readers}")
  ds = open_frames(args.dataset, args.camera, args.store)
  scenes = _common.select_scenes(ds, args.split, args.scenes, args.allow_partial_split)
  model = None
  if inference.trained(args.source) and not args.checkpoint:
    raise ValueError(f"--checkpoint is required with --source {args.source}")
  if args.source == "avn":
    model = inference.load_model(args.checkpoint)
  config = inference.resolve_dump_config(
    args.source, args.camera, args.overrides, model_config=model.config if model else None,
    image_wh=parse_wh(args.image_wh), seed=args.seed, frames=args.frames,
    frame_stride=args.frame_stride, batch_size=args.batch_size)
  inference.dump(ds, scenes, args.out, config, checkpoint=args.checkpoint or None, model=model,
                 tables=args.tables or None, overwrite=args.overwrite, progress=not args.quiet,
                 skip_missing=args.skip_missing, readers=args.readers, engine=args.engine)
  return 0
