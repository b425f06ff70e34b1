"""``graspjax predict``: grasps for one RGB-D image of your own camera.

Reads RGB + depth + intrinsics and checks them (:mod:`graspjax.data.frames`), runs the
AVN + FAS + NMS (:func:`graspjax.inference.predict_frame`) and writes the grasps as a
GraspNet ``(N, 17)`` float32 ``.npy`` in the camera frame of the input image; optionally
a picture (``--viz``) and a 3D scene (``--glb``).
"""

from __future__ import annotations

from graspjax.commands import _common


def register(sub) -> None:
  p = sub.add_parser(
    "predict", help="grasps for one RGB-D image (AVN + FAS + NMS)",
    description="Predict 7-DoF grasps for one RGB-D image. Writes an (N, 17) GraspNet array "
    "[score, width, height, depth, R (9), t (3), object_id] in the camera frame (metres).")
  p.add_argument("--checkpoint", default="", help="training workdir (graspjax train --workdir)")
  p.add_argument("--rgb", required=True, help="colour image (PNG/JPEG)")
  p.add_argument("--depth", required=True,
                 help="depth image: 16-bit PNG (divided by --depth-scale) or .npy (metres unless "
                 "--depth-scale is given)")
  p.add_argument("--intrinsics", required=True,
                 help="'fx,fy,cx,cy' (pixels), a 3x3 K .npy, or a GraspNet meta .mat "
                 "(intrinsic_matrix; its factor_depth sets the depth scale)")
  p.add_argument("--depth-scale", type=float, default=None,
                 help="depth units per metre (default: 1000 for integer images, 1 for float "
                 ".npy, factor_depth of a meta .mat)")
  p.add_argument("--out", required=True, help="output .npy of grasps")
  p.add_argument("--viz", default="", help="write a PNG with the grasps drawn on the RGB image")
  p.add_argument("--glb", default="", help="write a GLB scene (point cloud + grippers)")
  p.add_argument("--source", default="avn",
                 choices=("avn", "random", "pointnet_fas", "pointnet", "ggcnn", "chu"),
                 help="the AVN (needs --checkpoint), random orientations, Fang et al.'s grasps as "
                 "the AVH (pointnet_fas; --checkpoint: a pointnet run), or a trained comparator")
  p.add_argument("--image-wh", default="384,288",
                 help="network input W,H when no checkpoint gives it (random, pointnet_fas)")
  p.add_argument("--seed", type=int, default=0, help="seed of random candidates / tie breaks")
  p.add_argument("--max-drawn", type=int, default=15,
                 help="best grasps (after NMS) drawn by --viz/--glb (default 15)")
  p.add_argument("--overwrite", action="store_true",
                 help="replace existing --out/--viz/--glb files (never the inputs)")
  _common.add_set_arg(p, "override a DetectorConfig field, e.g. --set top_n=500 --set fas.n_min=5; frame.K=V a "
                      "FrameConfig field (frame.fas_stride=2: FAS on every 2nd pixel of the frame; "
                      "frame.workspace=plane: candidates only above the fitted table plane)")
  p.set_defaults(func=run)


def run(args) -> int:
  import numpy as np

  from graspjax import inference, outputs
  from graspjax.data import frames
  from graspjax.io import atomic_save_npy

  if args.max_drawn < 0:
    raise ValueError(f"--max-drawn: expected a count >= 0 of grasps to draw, got {args.max_drawn}")
  inputs = (args.rgb, args.depth, args.intrinsics, args.checkpoint)
  outputs.check_distinct_outputs({"--out": args.out, "--viz": args.viz, "--glb": args.glb})
  for flag in ("out", "viz", "glb"):
    outputs.check_output_file(getattr(args, flag), f"--{flag}", args.overwrite, inputs)
  K, factor = frames.read_intrinsics(args.intrinsics)
  scale = args.depth_scale if args.depth_scale is not None else factor
  rgb = frames.read_rgb(args.rgb)
  depth = frames.check_frame(rgb, frames.read_depth(args.depth, scale), K, scale=scale)
  model = None
  if inference.trained(args.source) and not args.checkpoint:
    raise ValueError(f"--checkpoint is required with --source {args.source}")
  if args.source == "avn":
    model = inference.load_model(args.checkpoint)
  config = inference.resolve_dump_config(args.source, overrides=args.overrides,
                                         model_config=model.config if model else None,
                                         image_wh=frames.parse_wh(args.image_wh), seed=args.seed)
  grasps = inference.predict_frame(rgb, depth, K, config, model, checkpoint=args.checkpoint)
  atomic_save_npy(args.out, grasps.astype(np.float32))
  print(f"{len(grasps)} grasps -> {args.out}" if len(grasps) else
        f"no grasp survived the search: wrote an empty (0, 17) array to {args.out}")
  best = grasps[: args.max_drawn]
  if args.viz:
    from graspjax.viz import predictions

    predictions.save_grasp_picture(args.viz, rgb, grasps, K, top=args.max_drawn)
    print(f"picture -> {args.viz}")
  if args.glb:
    from graspjax.viz import predictions

    predictions.depth_scene_glb(args.glb, depth, rgb, K, best)
    print(f"3D scene -> {args.glb}")
  return 0
