"""Benchmark: ground-truth AVH labels (jit rasteriser vs loop oracle) and the input pipeline.

Prints one JSON object (and writes it to --out when given):

* ``rasteriser``: frames/s of the jit rasteriser (vmapped over a batch) with the tables'
  orientation sets (classes once per (object, label view, label angle), gathered per
  row: the path tables from labels take) and per row (the old path), same frames, same
  run, checked equal; of its numpy twin and of the loop oracle
  (tests/test_labels_loop.py), for a synthetic frame (tiny-benchmark scale) and a
  GraspNet-scale frame (10 objects x 3,500 grasp points x 50 label-grid rows); the
  oracle is timed on a prefix of the rows and scaled linearly (it is a plain loop over
  rows) where timing all rows would take minutes -- the JSON says so.
* ``train_step``: the AVN train step at the paper configuration (ResNet-50, 384 x 288,
  V*A = 360, batch --step-batch) with precomputed AVH targets and with on-device
  rasterisation from GraspNet-scale tables inside the step (orientation-set path); the
  difference is the label cost, reported per image and as a fraction of the step; the
  rasteriser alone (both paths) is timed in the same interleaved repetitions.
* ``pipeline``: batches/s of the grain pipeline at the tiny training config (128 x 96,
  batch 8, labels on device and on host, 0 and 2 workers) vs train steps/s of the tiny
  config, on a small GraspNet-layout dataset written to a temp folder.

* ``--jit-vs-numpy`` (only this): the one rasteriser figure, jit (one frame per call,
  orientation-set path) against its vectorised numpy twin ``labels.rasterize_avh_numpy``
  on the same GraspNet-scale frame, interleaved repetitions (jit, numpy, jit, numpy,
  ...), medians, ratio, outputs checked equal in every repetition.

Usage: ``.venv/bin/python experiments/benchmarks/labels.py [--quick] [--out FILE]``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import platform
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests"))

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

from graspjax import geometry as geo  # noqa: E402
from graspjax.avn import labels as L  # noqa: E402

PAPER = L.LabelConfig()  # 60 views x 6 angles, 72 x 96 grid, visibility on
PAPER_HW = (288, 384)


def device_name() -> str:
  d = jax.devices()[0]
  return f"{d.platform}:{d.device_kind} x{jax.device_count()} ({os.cpu_count()} host cores, {platform.machine()})"


def label_grid_arrays(rng, num_objects, points_per_object, rows_per_point, K, image_hw) -> dict:
  """A GraspNet-like table in the tables.py on-disk layout, rows on the label grid.

  Objects are spheres of 3-6 cm at 0.45-0.8 m in view of the frame-0 camera, each in a
  random pose; every label point holds ``rows_per_point`` distinct (label view, label
  angle) rows out of 300 x 12 whose approach points into the surface (within 60 degrees of
  the inward normal), sorted like a built table; mu in {0.1, ..., 0.4}.
  """
  from graspjax.data import tables

  h, w = image_hw
  views = geo.generate_views(tables.NUM_LABEL_VIEWS)
  num_angles = 12
  model_points, poses, point_index, view, angle = [], [], [], [], []
  for o in range(num_objects):
    z = rng.uniform(0.45, 0.8)
    centre = np.asarray(geo.back_project(np.asarray([rng.uniform(0.15, 0.85) * w, rng.uniform(0.15, 0.85) * h]), z, K))
    pose = np.eye(4, dtype=np.float32)
    pose[:3, :3] = np.asarray(geo.quaternion_to_matrix(rng.normal(size=4).astype(np.float32)))
    pose[:3, 3] = centre
    poses.append(pose)
    normal = rng.normal(size=(points_per_object, 3))
    normal /= np.linalg.norm(normal, axis=1, keepdims=True)
    model_points.append((rng.uniform(0.03, 0.06) * normal).astype(np.float32))
    # approach = -view: inward when the view is within 60 degrees of the outward normal
    ok = np.repeat(normal @ views.T > 0.5, num_angles, axis=1)  # (P, 300 * 12)
    score = np.where(ok, rng.random(ok.shape), -1.0)
    pick = np.sort(np.argpartition(-score, rows_per_point - 1, axis=1)[:, :rows_per_point], axis=1)
    point_index.append(np.repeat(np.arange(points_per_object) + o * points_per_object, rows_per_point))
    view.append((pick // num_angles).ravel())
    angle.append((pick % num_angles).ravel())
  n_points = num_objects * points_per_object
  point_index = np.concatenate(point_index)
  n = point_index.shape[0]
  return dict(
    version=np.int32(tables.TABLE_VERSION), friction_threshold=np.float32(0.4),
    self_collision=np.bool_(True), merge_depths=np.bool_(True),
    object_ids=np.arange(num_objects, dtype=np.int16), poses=np.stack(poses),
    model_points=np.concatenate(model_points),
    point_offsets=np.arange(0, n_points + 1, points_per_object, dtype=np.int64),
    angle_values=(np.arange(num_angles) * np.float32(np.pi / num_angles)).astype(np.float32),
    point_index=point_index.astype(np.uint16 if n_points <= 65535 else np.uint32),
    view=np.concatenate(view).astype(np.uint16), angle=np.concatenate(angle).astype(np.uint8),
    friction=rng.choice(np.asarray([0.1, 0.2, 0.3, 0.4], np.float32), n).astype(np.float16),
    width=rng.uniform(0.01, 0.1, n).astype(np.float16),
    depth=rng.choice(np.asarray([0.01, 0.02, 0.03, 0.04], np.float32), n).astype(np.float16),
  )


def scene_table(rng, num_objects, points_per_object, rows_per_point, K, image_hw) -> L.GraspTable:
  """:func:`label_grid_arrays` expanded like ``tables.load_table`` (with its orientation set)."""
  from graspjax.data import tables

  return tables.expand_table(label_grid_arrays(rng, num_objects, points_per_object, rows_per_point, K, image_hw))


def graspnet_table_bytes(rng, num_objects, points_per_object, rows_per_point, tmp: Path) -> dict:
  """On-disk size of a GraspNet-scale table in the tables.py layout (label-grid rows)."""
  from graspjax.data import tables

  arrays = label_grid_arrays(rng, num_objects, points_per_object, rows_per_point, paper_K(), PAPER_HW)
  n = int(arrays["point_index"].shape[0])
  nbytes = tables.save_table(tmp / "graspnet_scale.npz", arrays)
  return {"rows": n, "bytes_per_scene": nbytes, "bytes_per_frame": nbytes / 256,
          "dense_bytes_per_image": 2_488_320, "ratio_to_dense": nbytes / 256 / 2_488_320,
          "note": "synthetic label-grid rows (random views/angles/mu/width) in the on-disk layout"}


def paper_K():
  # kinect intrinsics of 1280x720, centred 960x720 crop resized to 384x288 (the eval view)
  k = geo.intrinsics_matrix(631.55, 631.21, 638.43, 366.50)
  return np.asarray(geo.crop_resize_intrinsics(k, (160, 0, 960, 720), (384, 288)), np.float32)


def timed(fn, reps):
  fn()  # warm-up / compile
  times = []
  for _ in range(reps):
    t = time.perf_counter()
    fn()
    times.append(time.perf_counter() - t)
  return float(np.median(times))


def pad_like_pipeline(table: L.GraspTable) -> L.GraspTable:
  """Rows padded to a power of two, the orientation set to the pipeline's bound
  ``min(rows, objects x 300 x 12)`` (``tables.max_orientations``)."""
  m = int(table.mask.shape[0])
  bound = min(m, (int(np.max(table.object_index)) + 1) * 300 * 12)
  return L.pad_table(table, 1 << int(np.ceil(np.log2(m))), num_orientations=bound)


def random_poses(batch, seed=1):
  """Cameras near frame 0: rotations up to ~0.15 rad, 2 cm shifts, ``(batch, 4, 4)``."""
  rng = np.random.default_rng(seed)
  poses = []
  for _ in range(batch):
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    ang = rng.uniform(-0.15, 0.15)
    pose = np.eye(4, dtype=np.float32)
    pose[:3, :3] = np.eye(3) + np.sin(ang) * k + (1 - np.cos(ang)) * k @ k
    pose[:3, 3] = rng.normal(scale=0.02, size=3)
    poses.append(pose)
  return np.stack(poses)


def bench_rasteriser(name, table, K, depth, batch, reps, oracle_rows):
  """Frames/s of the jit rasteriser with the orientation set (new) and per row (old, same
  frames, same run), of the numpy twin and of the loop oracle."""
  from test_labels_loop import loop_avh

  m = int(table.mask.shape[0])
  padded = pad_like_pipeline(table)
  size = int(padded.mask.shape[0])
  per_row = padded.without_orientations()
  poses = random_poses(batch)
  ks = jnp.asarray(np.broadcast_to(K, (batch, 3, 3)))
  depths = jnp.asarray(np.broadcast_to(depth, (batch,) + depth.shape))
  poses_d = jnp.asarray(poses)
  fn = jax.jit(lambda t, p, k, d: L.rasterize_avh_batch(t, p, k, PAPER_HW, PAPER, d))
  out = {"frame": name, "table_rows": m, "padded_rows": size, "batch": batch,
         "orientations": int(table.num_orientations), "padded_orientations": int(padded.num_orientations)}
  avhs, secs = {}, {}
  for label, t in (("orientation_set", padded), ("per_row", per_row)):
    stacked = jax.tree.map(lambda a: jnp.asarray(np.broadcast_to(a, (batch,) + a.shape)), t)
    secs[label] = timed(lambda: fn(stacked, poses_d, ks, depths).block_until_ready(), reps) / batch
    avhs[label] = np.asarray(fn(stacked, poses_d, ks, depths))
    del stacked
  ref0 = avhs["orientation_set"][0]
  np_s = timed(lambda: L.rasterize_avh_numpy(padded, poses[0], K, PAPER_HW, PAPER, depth), max(1, reps // 2))
  twin_equal = bool(np.array_equal(L.rasterize_avh_numpy(padded, poses[0], K, PAPER_HW, PAPER, depth), ref0))
  rows = min(m, oracle_rows)
  t = time.perf_counter()
  loop = loop_avh(table.point[:rows], table.approach[:rows], table.closing[:rows], table.friction[:rows],
                  poses[0], K, PAPER_HW, PAPER, depth)
  loop_s = (time.perf_counter() - t) * (m / rows)
  agree = None
  if rows == m:
    agree = bool(np.array_equal(loop, ref0))
  out.update({
    "positives_per_frame": int((ref0 > 0).sum()),
    "jit_frames_per_s": 1.0 / secs["orientation_set"], "jit_ms_per_frame": 1e3 * secs["orientation_set"],
    "jit_per_row_frames_per_s": 1.0 / secs["per_row"], "jit_per_row_ms_per_frame": 1e3 * secs["per_row"],
    "orientation_set_speedup_over_per_row": secs["per_row"] / secs["orientation_set"],
    "orientation_set_equals_per_row_all_frames": bool(np.array_equal(avhs["orientation_set"], avhs["per_row"])),
    "numpy_twin_frames_per_s": 1.0 / np_s, "numpy_twin_equals_jit": twin_equal,
    "loop_oracle_frames_per_s": 1.0 / loop_s,
    "loop_oracle_timed_rows": rows, "loop_oracle_extrapolated": rows < m,
    "jit_over_loop_ratio": loop_s / secs["orientation_set"],
    "jit_equals_loop_oracle": agree,
    "table_bytes_per_image_transfer": int(sum(np.asarray(x).nbytes for x in jax.tree.leaves(padded))),
    "load_average_1_5_15": list(os.getloadavg()),
  })
  return out


def bench_jit_vs_numpy(table, K, depth, reps, seed=1):
  """Jit rasteriser (one frame, orientation set) vs the numpy twin, interleaved."""
  import subprocess

  padded = pad_like_pipeline(table)
  poses = random_poses(reps, seed)
  fn = jax.jit(lambda t, p, k, d: L.rasterize_avh(t, p, k, PAPER_HW, PAPER, d))
  t_dev = jax.device_put(padded)
  k_dev, d_dev = jnp.asarray(K), jnp.asarray(depth)
  t = time.perf_counter()
  fn(t_dev, jnp.asarray(poses[0]), k_dev, d_dev).block_until_ready()
  first = time.perf_counter() - t
  uptime = [subprocess.run(["uptime"], capture_output=True, text=True).stdout.strip()]
  times = {"jit": [], "numpy_twin": []}
  equal = []
  for i in range(reps):  # interleaved, a new camera pose each repetition
    pose_d = jnp.asarray(poses[i])
    t = time.perf_counter()
    a = np.asarray(fn(t_dev, pose_d, k_dev, d_dev).block_until_ready())
    times["jit"].append(time.perf_counter() - t)
    t = time.perf_counter()
    b = L.rasterize_avh_numpy(padded, poses[i], K, PAPER_HW, PAPER, depth)
    times["numpy_twin"].append(time.perf_counter() - t)
    equal.append(bool(np.array_equal(a, b)))
  uptime.append(subprocess.run(["uptime"], capture_output=True, text=True).stdout.strip())
  med = {k: float(np.median(v)) for k, v in times.items()}
  return {"table_rows": int(table.mask.shape[0]), "padded_rows": int(padded.mask.shape[0]),
          "orientations": int(table.num_orientations), "reps_interleaved": reps,
          "jit_first_call_s": first, "times_s": times,
          "jit_ms_per_frame": 1e3 * med["jit"], "numpy_twin_ms_per_frame": 1e3 * med["numpy_twin"],
          "ratio_numpy_over_jit": med["numpy_twin"] / med["jit"],
          "outputs_equal_every_rep": all(equal), "positives_last_frame": int((b > 0).sum()),
          "uptime_before_after": uptime}


def bench_train_step(table, K, depth, batch, reps):
  from graspjax.avn import trainer as T

  cfg = T.TrainConfig(source="random", steps=10, progress=False)
  cfg = dataclasses.replace(cfg, model=dataclasses.replace(cfg.model, dtype="float32"),
                            data=dataclasses.replace(cfg.data, batch_size=batch))
  mesh = T.make_mesh(dataclasses.replace(cfg, mesh_shape=(1,)))
  state, shardings = T.create_state(cfg, mesh)
  step = T.make_train_step(cfg, shardings)
  rng = jax.random.key(0)
  h, w = PAPER_HW
  r = np.random.default_rng(0)
  m = int(table.mask.shape[0])
  padded = pad_like_pipeline(table)
  common = {"rgb": r.integers(0, 256, (batch, h, w, 3), dtype=np.uint8),
            "depth": np.broadcast_to(depth, (batch, h, w)).astype(np.float32),
            "K": np.broadcast_to(K, (batch, 3, 3)).astype(np.float32),
            "camera_pose": np.broadcast_to(np.eye(4, dtype=np.float32), (batch, 4, 4)).copy(),
            "valid": np.ones(batch, bool)}
  with_avh = dict(common, avh=(r.random((batch, 72, 96, 360)) < 0.01).astype(np.float32))
  with_table = dict(common, **{k: np.broadcast_to(v, (batch,) + v.shape).copy()
                               for k, v in padded.to_batch().items()})
  fn = jax.jit(lambda t, p, k, d: L.rasterize_avh_batch(t, p, k, PAPER_HW, PAPER, d))
  table_args = [jax.device_put(x) for x in (L.GraspTable.from_batch(with_table), with_table["camera_pose"],
                                             with_table["K"], with_table["depth"])]
  per_row_args = [table_args[0].without_orientations()] + table_args[1:]
  batches = {"precomputed_avh": jax.device_put(with_avh, T.batch_sharding(mesh)),
             "table_rasterised_in_step": jax.device_put(with_table, T.batch_sharding(mesh))}
  holder = {"state": state}

  def run_step(b):
    holder["state"], metrics = step(holder["state"], b, rng)
    jax.block_until_ready(metrics["loss"])

  def run_labels():
    fn(*table_args).block_until_ready()

  def run_labels_per_row():
    fn(*per_row_args).block_until_ready()

  for b in batches.values():  # compile
    run_step(b)
  run_labels()
  run_labels_per_row()
  load_before = list(os.getloadavg())
  times = {"precomputed_avh": [], "table_rasterised_in_step": [], "labels_alone": [],
           "labels_alone_per_row": []}
  for _ in range(reps):  # interleaved, so load drift on a shared machine hits all three alike
    for name, b in batches.items():
      t = time.perf_counter()
      run_step(b)
      times[name].append(time.perf_counter() - t)
    t = time.perf_counter()
    run_labels()
    times["labels_alone"].append(time.perf_counter() - t)
    t = time.perf_counter()
    run_labels_per_row()
    times["labels_alone_per_row"].append(time.perf_counter() - t)
  med = {k: float(np.median(v)) for k, v in times.items()}
  return {"config": "paper: resnet50, 384x288, V*A=360, float32 on CPU", "batch": batch,
          "table_rows": m, "orientations": int(table.num_orientations), "reps_interleaved": reps,
          "labels": "in step and labels_alone: orientation-set path; labels_alone_per_row: per-row path",
          "load_average_before_after": [load_before, list(os.getloadavg())], "all_times_s": times,
          "labels_alone_per_row_s_per_image": med["labels_alone_per_row"] / batch,
          "label_fraction_of_step_standalone_per_row": med["labels_alone_per_row"] / med["precomputed_avh"],
          "step_s_precomputed_avh": med["precomputed_avh"],
          "step_s_table_in_step": med["table_rasterised_in_step"],
          "labels_alone_s_per_image": med["labels_alone"] / batch,
          "step_s_per_image_precomputed_avh": med["precomputed_avh"] / batch,
          "label_fraction_of_step_in_step_difference":
            (med["table_rasterised_in_step"] - med["precomputed_avh"]) / med["precomputed_avh"],
          "label_fraction_of_step_standalone": med["labels_alone"] / med["precomputed_avh"]}


def write_mini_dataset(root: Path, frames: int, src_wh=(320, 180)):
  """One train scene in the GraspNet layout at the tiny preset's resolution, with tables."""
  import cv2

  from graspjax.data import tables
  from test_labels_tables import make_scene, write_layout

  rng = np.random.default_rng(0)
  ids, poses, labels, collisions, cams = make_scene(rng, num_objects=4, num_points=16)
  cams = np.concatenate([cams] * (-(-frames // len(cams))))[:frames]
  write_layout(root, ids, poses, labels, collisions, cams, frames=(0,), scene=0)
  cam = root / "scenes" / "scene_0000" / "realsense"
  kin = root / "scenes" / "scene_0000" / "kinect"
  os.replace(kin, cam)
  k = geo.intrinsics_matrix(927.17 / 4, 927.37 / 4, 651.32 / 4, 349.62 / 4)
  np.save(cam / "camK.npy", k)
  (cam / "rgb").mkdir()
  (cam / "depth").mkdir()
  w, h = src_wh
  for f in range(frames):
    rgb = rng.integers(0, 256, (h, w, 3), dtype=np.uint8)
    cv2.imwrite(str(cam / "rgb" / f"{f:04d}.png"), rgb)
    cv2.imwrite(str(cam / "depth" / f"{f:04d}.png"), rng.integers(400, 900, (h, w)).astype(np.uint16))
  tables.build_tables(root, "realsense", [0], progress=False)


def bench_pipeline(tmp: Path, batches: int, steps: int):
  from graspjax import config as config_lib
  from graspjax.avn import trainer as T
  from graspjax.data import pipeline as P

  write_mini_dataset(tmp, frames=64)
  cfg = config_lib.load_config(str(ROOT / "experiments" / "configs" / "train_tiny.py"))
  out = {"dataset": "1 scene x 64 frames, 320x180 PNGs (random texture), 4 objects x 16 label points",
         "tiny_config": "experiments/configs/train_tiny.py (128x96, batch 8)"}
  for labels in ("device", "host"):
    for workers in (0, 2):
      data = dataclasses.replace(cfg.data, dataset=str(tmp), labels=labels, num_workers=workers)
      it = P.make_train_iterator(data, cfg.labels, mesh=None)
      next(it)  # start-up (workers, caches)
      t = time.perf_counter()
      for _ in range(batches):
        next(it)
      out[f"pipeline_batches_per_s_labels_{labels}_workers_{workers}"] = batches / (time.perf_counter() - t)
      del it
  mesh = T.make_mesh(dataclasses.replace(cfg, mesh_shape=(1,)))
  state, shardings = T.create_state(cfg, mesh)
  step = T.make_train_step(cfg, shardings)
  data = dataclasses.replace(cfg.data, dataset=str(tmp), num_workers=0)
  batch = jax.device_put(next(P.make_train_iterator(data, cfg.labels, mesh=None)), T.batch_sharding(mesh))
  rng = jax.random.key(0)
  holder = {"state": state}

  def run():
    holder["state"], metrics = step(holder["state"], batch, rng)
    jax.block_until_ready(metrics["loss"])

  s = timed(run, steps)
  out["tiny_train_steps_per_s"] = 1.0 / s
  return out


def main():
  ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
  ap.add_argument("--quick", action="store_true", help="small sizes (smoke run)")
  ap.add_argument("--skip-train-step", action="store_true")
  ap.add_argument("--skip-pipeline", action="store_true")
  ap.add_argument("--skip-rasteriser", action="store_true")
  ap.add_argument("--rows-per-point", type=int, default=50,
                  help="(view, angle) rows kept per label point at GraspNet scale (default 50)")
  ap.add_argument("--step-batch", type=int, default=2)
  ap.add_argument("--jit-vs-numpy", action="store_true",
                  help="only the jit vs numpy-twin rasteriser figure at GraspNet scale")
  ap.add_argument("--reps", type=int, default=5, help="repetitions of --jit-vs-numpy")
  ap.add_argument("--out", default="")
  args = ap.parse_args()
  K = paper_K()
  rng = np.random.default_rng(0)
  depth = np.full(PAPER_HW, 0.9, np.float32)  # a background plane behind every object
  if args.jit_vs_numpy:
    gn_points = 350 if args.quick else 3500
    synthetic = scene_table(rng, 4, 64, 100, K, PAPER_HW)  # same rng stream as the full run
    table = scene_table(rng, 10, gn_points, args.rows_per_point, K, PAPER_HW)
    result = {"benchmark": "labels_jit_vs_numpy", "device": device_name(), "jax": jax.__version__,
              "numpy": np.__version__, "label_config": dataclasses.asdict(PAPER), "image_hw": PAPER_HW,
              "frame": f"graspnet-scale (10 objects x {gn_points} points x {args.rows_per_point} rows)",
              **bench_jit_vs_numpy(table, K, depth, args.reps)}
    del synthetic
    text = json.dumps(result, indent=1)
    print(text)
    if args.out:
      Path(args.out).write_text(text + "\n")
    return
  synthetic = scene_table(rng, 4, 64, 100, K, PAPER_HW)
  gn_points = 350 if args.quick else 3500
  graspnet = scene_table(rng, 10, gn_points, args.rows_per_point, K, PAPER_HW)
  result = {"benchmark": "labels", "device": device_name(), "jax": jax.__version__,
            "command": "python experiments/benchmarks/labels.py" + (" --quick" if args.quick else ""),
            "label_config": dataclasses.asdict(PAPER), "image_hw": PAPER_HW,
            "graspnet_scale": {"objects": 10, "points_per_object": gn_points,
                               "rows_per_point": args.rows_per_point,
                               "share_of_3600_orientations": args.rows_per_point / 3600}}
  with tempfile.TemporaryDirectory() as tmp:
    result["table_bytes_graspnet_scale"] = graspnet_table_bytes(
      np.random.default_rng(2), 10, gn_points, args.rows_per_point, Path(tmp))
  result["rasteriser"] = [] if args.skip_rasteriser else [
    bench_rasteriser("synthetic (4 objects x 64 points x 100 rows)", synthetic, K, depth, 4, 5, 10**9),
  ] + ([] if args.skip_rasteriser else [
    bench_rasteriser(f"graspnet-scale (10 objects x {gn_points} points x {args.rows_per_point} rows)",
                     graspnet, K, depth, 2 if not args.quick else 4, 3, 20000),
  ])
  print(json.dumps(result["rasteriser"], indent=1), file=sys.stderr)
  if not args.skip_train_step:
    result["train_step"] = bench_train_step(graspnet, K, depth, args.step_batch, 2 if args.quick else 3)
    print(json.dumps(result["train_step"], indent=1), file=sys.stderr)
  if not args.skip_pipeline:
    with tempfile.TemporaryDirectory() as tmp:
      result["pipeline"] = bench_pipeline(Path(tmp), 4 if args.quick else 10, 3 if args.quick else 10)
  text = json.dumps(result, indent=1)
  print(text)
  if args.out:
    Path(args.out).write_text(text + "\n")


if __name__ == "__main__":
  main()
