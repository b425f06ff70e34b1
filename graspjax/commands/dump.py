"""``graspjax dump``: official prediction dumps for every frame of a split.

Writes ``OUT/scene_XXXX/<camera>/NNNN.npy`` (GraspNet ``(N, 17)`` float32, atomically;
an image without grasps gets :data:`graspjax.grasps.PLACEHOLDER_GRASP`, see
``graspjax.grasps``), which ``graspjax evaluate`` and graspnetAPI's ``GraspNetEval``
read. Resumable: frames whose file exists are skipped, and ``OUT/dump_config.json``
records the resolved settings (a resumed run with different settings is refused).

Candidate sources: ``avn`` (``--checkpoint``), ``gt`` (ground-truth AVH rasterised from
the grasp tables of ``graspjax labels build``, ``--tables``; only labelled pairs, see
:data:`GT_MIN_SCORE`) and ``random``.
Frames are prepared as the evaluation pipeline does (centred crop of the network aspect
ratio, resized to the network input; K changes accordingly); grasps are in the camera
frame of the original image.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

GT_MIN_SCORE = 0.05
"""Default ``min_score`` of the gt source: ground-truth AVHs are 0 at unlabelled classes
(binary labels are 1, friction-valued labels >= 0.1), so only labelled pairs become
candidates (override with ``--set min_score=...``)."""


def register(sub) -> None:
  p = sub.add_parser(
    "dump", help="write official grasp dumps for a split (AVN / GT-AVH / random + FAS + NMS)",
    description="Run the detector on every frame of a split and write DUMP/scene_XXXX/<camera>/"
    "NNNN.npy grasp files (resumable).")
  p.add_argument("--dataset", required=True, help="GraspNet-1Billion-layout root")
  p.add_argument("--camera", required=True, choices=("kinect", "realsense"))
  which = p.add_mutually_exclusive_group(required=True)
  which.add_argument("--split", help="test | test_seen | test_similar | test_novel | seen | ... | train")
  which.add_argument("--scenes", help="scene ids, e.g. '100,101' or '100-129'")
  p.add_argument("--out", required=True, help="dump root")
  p.add_argument("--source", default="avn", choices=("avn", "gt", "random"))
  p.add_argument("--checkpoint", default="", help="training workdir (source avn)")
  p.add_argument("--tables", default="", help="grasp tables folder (source gt; default DATASET/grasp_tables)")
  p.add_argument("--seed", type=int, default=0, help="seed of random candidates and tie breaks")
  p.add_argument("--frames", type=int, default=0,
                 help="only N frames of each scene: 0, S, ..., (N-1)*S for --frame-stride S (0: all)")
  p.add_argument("--frame-stride", type=int, default=1,
                 help="spacing S of the --frames subset (e.g. --frames 16 --frame-stride 16 spreads "
                 "16 frames over all 256 camera poses; default 1)")
  p.add_argument("--image-wh", default="384,288",
                 help="network input W,H (sources gt/random; avn takes the checkpoint's)")
  p.add_argument("--batch-size", type=int, default=4, help="frames per detector call")
  p.add_argument("--overwrite", action="store_true", help="recompute frames that already exist")
  p.add_argument("--quiet", action="store_true", help="no progress bar")
  p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                 help="override a DetectorConfig field, e.g. --set top_n=500 --set fas.widths=[0.1]; "
                 "with --source gt, labels.K=V sets a LabelConfig field of the ground-truth AVH, e.g. "
                 "--set labels.value=friction (graded by friction: candidates ranked by their best mu)")
  p.set_defaults(func=run)


def _write_json_atomic(path: Path, data: dict) -> None:
  from graspjax.io import atomic_open

  with atomic_open(path, "w") as f:
    json.dump(data, f, indent=2)


def run(args) -> int:
  import dataclasses

  import jax
  import jax.numpy as jnp
  import numpy as np
  from tqdm import tqdm

  from graspjax import config as config_lib
  from graspjax import detector, grasps as grasps_lib
  from graspjax.commands.evaluate import parse_scene_ids
  from graspjax.commands.predict import InputError, check_frame, network_frame, parse_wh
  from graspjax.data.graspnet import DatasetError, GraspNetDataset, frame_subset

  if args.frame_stride < 1:
    print(f"graspjax dump: --frame-stride: expected >= 1, "
          f"got {args.frame_stride}", file=sys.stderr)
    return 2
  try:
    ds = GraspNetDataset(args.dataset, args.camera)
    scenes = (ds.scene_ids(args.split, missing="skip") if args.split
              else ds.scene_ids(parse_scene_ids(args.scenes)))
    if not scenes:
      raise InputError(f"{args.dataset}: no scenes of {args.split or args.scenes} on disk")
    model = None
    label_config = None
    if args.source == "avn":
      if not args.checkpoint:
        raise InputError("--checkpoint is required with --source avn")
      from graspjax import train

      model = train.restore_for_inference(args.checkpoint)
      image_wh = tuple(int(x) for x in model.config.data.image_wh)
      base = detector.DetectorConfig(num_views=model.config.model.num_views,
                                     num_angles=model.config.model.num_angles)
    else:
      image_wh = parse_wh(args.image_wh)
      base = detector.DetectorConfig()
    base = dataclasses.replace(base, source=args.source)
    if args.source == "gt":  # only labelled (cell, class) pairs: a GT AVH is 0 elsewhere
      base = dataclasses.replace(base, min_score=GT_MIN_SCORE)
    label_sets = [o[len("labels."):] for o in args.overrides if o.startswith("labels.")]
    if label_sets and args.source != "gt":
      raise InputError(f"--set labels.*: ground-truth AVH settings need --source gt, got {args.source}")
    cfg = config_lib.apply_overrides(base, [o for o in args.overrides if not o.startswith("labels.")])
    grid = (image_wh[1] // 4, image_wh[0] // 4)
    if args.source == "gt":
      from graspjax import labels
      from graspjax.data import tables

      label_config = config_lib.apply_overrides(
        labels.LabelConfig(num_views=cfg.num_views, num_angles=cfg.num_angles, grid=grid), label_sets)
      tables_root = Path(args.tables or Path(args.dataset) / "grasp_tables")
    if args.batch_size < 1:
      raise InputError(f"--batch-size must be >= 1, got {args.batch_size}")
  except (InputError, config_lib.ConfigError, DatasetError, FileNotFoundError, ValueError) as e:
    print(f"graspjax dump: {e}", file=sys.stderr)
    return 2

  out = Path(args.out)
  record = {"source": args.source, "camera": args.camera, "seed": args.seed, "image_wh": list(image_wh),
            "checkpoint": str(args.checkpoint), "detector": config_lib.to_dict(cfg)}
  if label_config is not None:
    record["labels"] = config_lib.to_dict(label_config)
  record_path = out / "dump_config.json"
  if record_path.is_file() and not args.overwrite:
    old = json.loads(record_path.read_text())
    if old != json.loads(json.dumps(record)):
      print(f"graspjax dump: {record_path} records other settings than this run; use a new --out "
            f"or --overwrite", file=sys.stderr)
      return 2
  _write_json_atomic(record_path, record)

  todo = []
  for scene in scenes:
    frames = frame_subset(ds.frame_ids(scene), args.frames, args.frame_stride)
    for frame in frames:
      path = grasps_lib.dump_path(out, scene, args.camera, frame)
      if args.overwrite or not path.is_file():
        todo.append((scene, frame, path))
  total = sum(len(frame_subset(ds.frame_ids(s), args.frames, args.frame_stride)) for s in scenes)
  print(f"{len(todo)} of {total} frames to dump ({total - len(todo)} already written) -> {out}")

  base_key = jax.random.key(args.seed)
  gt_table = {}
  prepared_cfg = {}

  def gt_avh(scene, frame, depth_n, K_n):
    from graspjax import labels
    from graspjax.data import tables

    if scene not in gt_table:
      path = tables.table_path(tables_root, scene, args.camera)
      if not path.is_file():
        raise FileNotFoundError(f"grasp table {path} does not exist: run `graspjax labels build "
                                f"--dataset {args.dataset} --camera {args.camera}` or pass --tables")
      t = tables.load_table(path)
      size = 1 << max(4, int(np.ceil(np.log2(max(int(np.asarray(t.mask).shape[0]), 1)))))
      gt_table.clear()
      gt_table[scene] = (labels.pad_table(t, size), ds.camera_poses(scene))
    table, poses = gt_table[scene]
    return labels.rasterize_avh(table, jnp.asarray(poses[frame], jnp.float32), jnp.asarray(K_n),
                                (depth_n.shape[0], depth_n.shape[1]), label_config,
                                jnp.asarray(depth_n) if label_config.visibility else None)

  bar = tqdm(total=len(todo), disable=args.quiet, desc=f"dump {args.source}", unit="frame")
  try:
    for start in range(0, len(todo), args.batch_size):
      chunk = todo[start:start + args.batch_size]
      depths, Ks, avhs, keys = [], [], [], []
      for scene, frame, _ in chunk:
        rgb = ds.rgb(scene, frame)
        depth = ds.depth(scene, frame)
        K = ds.camK(scene)
        depth = check_frame(rgb, np.where(np.isfinite(depth), depth, 0), K,
                            names=(str(ds.frame_path(scene, "rgb", frame)),
                                   str(ds.frame_path(scene, "depth", frame)),
                                   str(ds.camera_dir(scene) / "camK.npy")))
        rgb_n, depth_n, K_n = network_frame(rgb, depth, K, image_wh)
        if args.source == "avn":
          avh = model.predict_avh(rgb_n, depth_n, K_n)
        elif args.source == "gt":
          avh = gt_avh(scene, frame, depth_n, K_n)
        else:
          avh = jnp.zeros(grid + (cfg.num_views * cfg.num_angles,), jnp.float32)
        depths.append(depth_n), Ks.append(K_n), avhs.append(avh)
        keys.append(jax.random.fold_in(jax.random.fold_in(base_key, scene), frame))
      n = len(chunk)
      while len(depths) < args.batch_size:  # pad the last call to the static batch size
        depths.append(depths[-1]), Ks.append(Ks[-1]), avhs.append(avhs[-1]), keys.append(keys[-1])
      k_key = tuple(np.round(Ks[0], 3).ravel())
      if k_key not in prepared_cfg:
        prepared_cfg[k_key] = detector.prepare_config(cfg, Ks[0], depths[0].shape)
      g = detector.detect(jnp.asarray(np.stack(depths)), jnp.asarray(np.stack(Ks)), jnp.stack(avhs),
                          prepared_cfg[k_key], jnp.stack(keys))
      for (scene, frame, path), arr in zip(chunk, detector.to_arrays(g)[:n]):
        grasps_lib.write_dump(path, arr)
      bar.update(n)
  except (InputError, DatasetError, FileNotFoundError) as e:
    bar.close()
    print(f"graspjax dump: {e}", file=sys.stderr)
    return 2
  bar.close()
  print(f"wrote {len(todo)} frames under {out}")
  return 0
