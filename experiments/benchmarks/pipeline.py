"""Benchmark: host cost per training image, PNG path against the frame store, one core.

Prints one JSON object (and writes it to --out when given). At the paper's sizes
(1280x720 frames, 384x288 network input, crops of scale 0.8-1, colour jitter 0.2) it times
the per-record work of the training pipeline's ``LoadFrame`` plus the batch collation
(``np.stack`` of 16 records, as grain's batch does) in one process, one thread
(``cv2.setNumThreads(1)``), on frames it writes itself (GraspNet-sized PNGs: random
texture, ~1.5 MB RGB, ~0.5 MB depth) into a temp folder:

* ``png``: today's path: decode both PNGs, crop + resize + jitter on the host;
* ``store``: a store of the frames at 640x360 (``graspjax store build --frame-wh 640,360``:
  the smallest 16:9 size whose 0.8 crop still holds 384x288 pixels) read with
  ``augment='device'``: the host reads the record, draws the crop and jitter, makes K and
  the network-size depth; the pixels are the train step's (not timed here);
* ``store_full_size``: the same at the frames' own size (1280x720);
* ``store_host_augment``: the full-size store with the host augmentation (its batches are
  the PNG path's, bit for bit).

The paths run interleaved (every round runs each once over all frames); rates are images
per CPU second of the process (``time.process_time``: all its threads, so the store
reader's are counted; robust to other load on the machine), medians over rounds. Checks,
every round: the full-size store with host augmentation gives the PNG path's arrays
exactly; the device-augmentation records carry the PNG path's K, depth and pose exactly;
at the end the device augmentation of those records (on this CPU) is within 2 grey levels
of the PNG path's image, and the 640x360 store's RGB is the decoded PNG resized.

Then the device-augmentation overhead (``step``; skip with ``--step-batch 0``): the paper
config's train step (``train_graspnet.py``: ResNet-50 + DUC, 60 x 6 classes, 384x288, Adam;
float32 on a CPU) jitted twice, once fed the ``store`` path's records as they come
(640x360 uint8 RGB with their crop boxes and jitter factors: the crop, resize and jitter
run inside the step) and once fed the same images already augmented (precomputed 384x288
batches: the step without augmentation). Both arms take the same random-source targets
(``avh`` in the batch, so no label rasterisation in either: the augmentation's share of a
step that also rasterises labels is smaller). The arms run interleaved, ``--step-steps``
steps each per round, each arm first in turn (so a position in the round favours none);
rates are images per CPU second of the process (all XLA threads),
medians over rounds; wall rates beside them. A third arm, ``pipeline_fed``, runs the store
reader for each batch and then the augmenting step, one after the other in this one process
(on an accelerator the reader runs in workers beside the step instead). Check: from equal
initial states, the first step's loss of the two step arms agrees to 1e-5. Beside the arms,
the augmentation alone (the jitted crop + resize + jitter of the batch, 10 calls per arm-step)
in CPU ms and as a share of the precomputed step: the direct figure, less noisy than the ratio
of two step rates on a loaded machine.

Usage: ``.venv/bin/python experiments/benchmarks/pipeline.py [--frames 16] [--rounds 3]
[--step-batch 4] [--step-steps 2] [--out FILE.json]``.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

import cv2
import numpy as np

from graspjax import geometry as geo
from graspjax import io as io_lib
from graspjax import outputs
from graspjax.avn.labels import LabelConfig
from graspjax.data import augment
from graspjax.data import pipeline as P
from graspjax.data import store as S

FRAME_WH = (1280, 720)
NET_WH = (384, 288)
SMALL_WH = (640, 360)
BATCH = 16
TARGET_IMG_S = 3000


def write_frames(root: Path, frames: int, seed: int = 0, frame_wh=FRAME_WH) -> dict:
  """One GraspNet-layout scene (``scene_0000``, kinect) of ``frames`` frames of ``frame_wh``
  (default 1280x720; K the Kinect's at 1280x720 whatever the size); returns the mean PNG sizes."""
  rng = np.random.default_rng(seed)
  cam = root / "scenes" / "scene_0000" / "kinect"
  (cam / "rgb").mkdir(parents=True)
  (cam / "depth").mkdir()
  w, h = frame_wh
  np.save(cam / "camK.npy", geo.intrinsics_matrix(631.5, 631.2, 638.4, 366.5))
  np.save(cam / "camera_poses.npy", np.tile(np.eye(4, dtype=np.float32), (frames, 1, 1)))
  yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
  sizes = {"rgb": [], "depth": []}
  for f in range(frames):
    base = np.stack([128 + 100 * np.sin(xx / (23 + f) + c) * np.cos(yy / 31) for c in range(3)], -1)
    rgb = np.clip(base + rng.integers(0, 12, (h, w, 3)), 0, 255).astype(np.uint8)
    depth = 700 + 150 * np.sin(xx / 90.0 + f) * np.cos(yy / 70.0) + rng.integers(0, 3, (h, w))
    depth = depth.astype(np.uint16)
    depth[rng.random((h, w)) < 0.02] = 0
    for kind, img in (("rgb", np.ascontiguousarray(rgb[..., ::-1])), ("depth", depth)):
      path = cam / kind / f"{f:04d}.png"
      cv2.imwrite(str(path), img)
      sizes[kind].append(path.stat().st_size)
  return {k: float(np.mean(v)) for k, v in sizes.items()}


def loader(root, store, augment_mode):
  cfg = P.PipelineConfig(
    dataset=str(root),
    camera="kinect",
    split="train",
    batch_size=BATCH,
    image_wh=NET_WH,
    crop_scale=(0.8, 1.0),
    colour_jitter=0.2,
    labels="store",
    store=str(store) if store else "",
    augment=augment_mode,
    num_workers=0,
  )
  return P.LoadFrame(
    cfg, LabelConfig(), 1, train=True, store_slots={0: 0}, frame_store=str(store) if store else None
  )


def run_path(load, frames: int, seed: int):
  """Every frame once, batched; returns (records, CPU seconds, wall seconds)."""
  records = []
  t_cpu, t_wall = time.process_time(), time.perf_counter()
  for start in range(0, frames, BATCH):
    batch = [
      load.random_map({"scene": 0, "frame": f, "valid": True}, np.random.default_rng(seed + f))
      for f in range(start, min(frames, start + BATCH))
    ]
    stacked = {k: np.stack([r[k] for r in batch]) for k in batch[0]}
    records.append(stacked)
  return records, time.process_time() - t_cpu, time.perf_counter() - t_wall


def _block(tree):
  import jax

  return jax.tree.map(lambda a: a.block_until_ready(), tree)


def step_arms(cfg, records, steps: int, rounds: int, load=None,
              loss_rtol: float | None = 1e-5) -> dict:
  """The train step of ``cfg`` fed augmenting records against precomputed batches, timed
  interleaved (the measurement of :func:`bench_step`, shared with experiments/benchmarks/device.py).

  Args:
    cfg: a random-source :class:`graspjax.avn.trainer.TrainConfig`: its batch size, network
      size (``data.image_wh``) and the ``avh`` targets both arms take.
    records: one stacked batch of device-augmentation records (``rgb`` at the stored size,
      ``crop``, ``jitter``, ``K``, ``depth``, ``camera_pose``), at least the batch's rows.
    steps, rounds: steps per arm per round, rounds.
    load: the store path's loader, for the ``pipeline_fed`` arm (None: no such arm).
    loss_rtol: the first losses of the two step arms must agree to this (relative to
      ``max(1, loss)``), checked before the timing; None records them only.

  Returns the raw figures: ``cpu`` and ``wall`` images/s per arm per round, ``aug_cpu_s``
  and ``aug_wall_s`` (the augmentation alone, seconds per call, per round), ``compile_s``,
  ``first_loss``, ``batch``, ``record_wh``.
  """
  import jax

  from graspjax.avn import trainer as train

  batch = cfg.data.batch_size
  net_wh = tuple(int(x) for x in cfg.data.image_wh)
  mesh = train.make_mesh(cfg)
  targets = next(train.random_iterator(cfg, mesh))  # the random source: avh, valid, shapes
  rows = {k: np.asarray(v)[:batch] for k, v in records.items()}
  common = {"depth": rows["depth"], "K": rows["K"], "camera_pose": rows["camera_pose"],
            "avh": np.asarray(targets["avh"]), "valid": np.ones((batch,), bool)}
  augmenting = {**common, "rgb": rows["rgb"], "crop": rows["crop"], "jitter": rows["jitter"]}
  pre_rgb = np.asarray(augment.augment_images(rows["rgb"], rows["crop"], rows["jitter"], net_wh))
  precomputed = {**common, "rgb": pre_rgb}
  sharding = train.batch_sharding(mesh)
  feeds = {"device_augment": jax.device_put(augmenting, sharding),
           "precomputed": jax.device_put(precomputed, sharding)}
  rng = jax.random.key(0)
  arms, compile_s, first_loss = {}, {}, {}
  for name, fed in feeds.items():
    state, shardings = train.create_state(cfg, mesh)
    step = train.make_train_step(cfg, shardings)
    t = time.perf_counter()
    compiled = step.lower(state, fed, rng).compile()
    compile_s[name] = round(time.perf_counter() - t, 1)
    state, metrics = compiled(state, fed, rng)
    first_loss[name] = float(metrics["loss"])
    arms[name] = [compiled, state]
  if loss_rtol is not None:
    loss_diff = abs(first_loss["device_augment"] - first_loss["precomputed"])
    assert loss_diff <= loss_rtol * max(1.0, abs(first_loss["precomputed"])), first_loss

  def pipeline_batch(seed):
    out = [load.random_map({"scene": 0, "frame": f, "valid": True},
                           np.random.default_rng(seed + f)) for f in range(batch)]
    stacked = {k: np.stack([r[k] for r in out]) for k in ("rgb", "crop", "jitter", "K", "depth",
                                                         "camera_pose")}
    return jax.device_put({**stacked, "avh": common["avh"], "valid": common["valid"]}, sharding)

  aug_args = [jax.device_put(rows[k]) for k in ("rgb", "crop", "jitter")]
  _block(augment.augment_images(*aug_args, net_wh))  # compiled before the rounds
  names = (*feeds, "pipeline_fed") if load is not None else tuple(feeds)
  cpu = {k: [] for k in names}
  wall = {k: [] for k in names}
  aug_cpu, aug_wall = [], []
  order = list(cpu)
  for r in range(rounds):
    for name in order[r % len(order):] + order[:r % len(order)]:  # each arm first in turn
      arm = arms["device_augment" if name == "pipeline_fed" else name]
      t_cpu, t_wall = time.process_time(), time.perf_counter()
      for i in range(steps):
        fed = pipeline_batch(1000 * r + 100 * i) if name == "pipeline_fed" else feeds[name]
        arm[1], metrics = arm[0](arm[1], fed, rng)
        _block(metrics)
      cpu[name].append(batch * steps / (time.process_time() - t_cpu))
      wall[name].append(batch * steps / (time.perf_counter() - t_wall))
    t_cpu, t_wall = time.process_time(), time.perf_counter()
    for _ in range(10 * steps):
      _block(augment.augment_images(*aug_args, net_wh))
    aug_cpu.append((time.process_time() - t_cpu) / (10 * steps))
    aug_wall.append((time.perf_counter() - t_wall) / (10 * steps))
  return {"cpu": cpu, "wall": wall, "aug_cpu_s": aug_cpu, "aug_wall_s": aug_wall,
          "compile_s": compile_s, "first_loss": first_loss, "batch": batch,
          "record_wh": [int(rows["rgb"].shape[2]), int(rows["rgb"].shape[1])]}


def bench_step(records, load, batch: int, steps: int, rounds: int) -> dict:
  """The train step fed augmenting records against precomputed batches (module docstring).

  ``records``: one stacked batch of the ``store`` path (rgb at the store's size, crop,
  jitter, K, depth, camera pose); ``load``: that path's loader, for ``pipeline_fed``."""
  import jax

  from graspjax import config as config_lib

  cfg = config_lib.load_config(
    ROOT / "experiments/configs/train_graspnet.py",
    ["source=random", "progress=false", f"data.batch_size={batch}", "init_from=", "mesh_shape=[1]",
     "model.dtype=float32" if jax.default_backend() == "cpu" else "model.dtype=bfloat16"])
  raw = step_arms(cfg, records, steps, rounds, load)
  cpu, wall, aug_cpu = raw["cpu"], raw["wall"], raw["aug_cpu_s"]
  med = {k: statistics.median(v) for k, v in cpu.items()}
  overhead = med["precomputed"] / med["device_augment"] - 1
  step_cpu_s = batch / med["precomputed"]
  return {
    "network": {"config": "experiments/configs/train_graspnet.py", "encoder": cfg.model.encoder,
                "image_wh": list(NET_WH), "classes": cfg.model.num_classes,
                "dtype": cfg.model.dtype, "batch": batch},
    "store_record_wh": raw["record_wh"],
    "img_s_per_core": {k: round(v, 3) for k, v in med.items()},
    "img_s_wall": {k: round(statistics.median(v), 3) for k, v in wall.items()},
    "rounds_img_s_per_core": {k: [round(x, 3) for x in v] for k, v in cpu.items()},
    "device_augment_overhead": round(overhead, 4),
    "augment_alone_cpu_ms": round(1e3 * statistics.median(aug_cpu), 2),
    "augment_alone_share_of_step": round(statistics.median(aug_cpu) / step_cpu_s, 5),
    "pipeline_fed_overhead": round(med["precomputed"] / med["pipeline_fed"] - 1, 4),
    "compile_s": raw["compile_s"],
    "first_loss": raw["first_loss"],
    "steps_per_round": steps,
    "rounds": rounds,
    "goal": {"device_augment_overhead <= 0.10": overhead <= 0.10,
             "augment_alone_share_of_step <= 0.10":
               statistics.median(aug_cpu) / step_cpu_s <= 0.10},
  }


def main() -> None:
  ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
  ap.add_argument("--frames", type=int, default=16, help="frames written and timed per round")
  ap.add_argument("--rounds", type=int, default=3)
  ap.add_argument("--step-batch", type=int, default=4,
                  help="batch of the train-step section (0 skips it; at most 16)")
  ap.add_argument("--step-steps", type=int, default=2, help="train steps per arm per round")
  ap.add_argument("--out", default="")
  args = ap.parse_args()
  if not 0 <= args.step_batch <= min(BATCH, args.frames):
    ap.error(f"--step-batch: expected 0..{min(BATCH, args.frames)}, got {args.step_batch}")
  cv2.setNumThreads(1)
  load_before = os.getloadavg()
  with tempfile.TemporaryDirectory() as tmp:
    root = Path(tmp) / "dataset"
    png_bytes = write_frames(root, args.frames)
    t0 = time.perf_counter()
    S.build_store(root, "kinect", "train", Path(tmp) / "full")
    build_s = (time.perf_counter() - t0) / args.frames
    S.build_store(root, "kinect", "train", Path(tmp) / "small", frame_wh=SMALL_WH)
    paths = {
      "png": loader(root, None, "host"),
      "store": loader(root, Path(tmp) / "small", "device"),
      "store_full_size": loader(root, Path(tmp) / "full", "device"),
      "store_host_augment": loader(root, Path(tmp) / "full", "host"),
    }
    for load in paths.values():  # open the readers, warm the caches: not timed
      run_path(load, min(2, args.frames), seed=0)
    rates = {k: [] for k in paths}
    walls = {k: [] for k in paths}
    last = {}
    for r in range(args.rounds):
      for name, load in paths.items():
        out, cpu, wall = run_path(load, args.frames, seed=1000 * r)
        rates[name].append(args.frames / cpu)
        walls[name].append(args.frames / wall)
        last[name] = out
      for a, b in zip(last["png"], last["store_host_augment"]):  # the same frame, the same arrays
        for k in a:
          np.testing.assert_array_equal(a[k], b[k], err_msg=f"store_host_augment {k}")
      for a, b, c in zip(last["png"], last["store_full_size"], last["store"]):
        for k in ("K", "depth", "camera_pose", "scene", "frame"):
          np.testing.assert_array_equal(a[k], b[k], err_msg=f"store_full_size {k}")
        for k in ("camera_pose", "scene", "frame"):
          np.testing.assert_array_equal(a[k], c[k], err_msg=f"store {k}")
        # the small store's crops are the same fractions of the frame, up to whole pixels
        np.testing.assert_allclose(c["K"], a["K"], rtol=0.02, atol=1.0, err_msg="store K")
    dev_max = 0
    for a, b in zip(last["png"], last["store_full_size"]):
      rgb = np.asarray(augment.augment_images(b["rgb"], b["crop"], b["jitter"], NET_WH))
      dev_max = max(dev_max, int(np.abs(rgb.astype(int) - a["rgb"]).max()))
    assert dev_max <= 2, dev_max
    rec = S.FrameStore(Path(tmp) / "small").frame(0, 0)
    png_rgb = cv2.imread(str(root / "scenes/scene_0000/kinect/rgb/0000.png"))[..., ::-1]
    np.testing.assert_array_equal(
      rec["rgb"], cv2.resize(png_rgb, SMALL_WH, interpolation=cv2.INTER_AREA)
    )
    record_bytes = {
      name: S.read_settings(Path(tmp) / name)["shards"][0]["bytes"] / args.frames
      for name in ("full", "small")
    }
    step = ("skipped (--step-batch 0)" if not args.step_batch else
            bench_step(last["store"][0], paths["store"], args.step_batch, args.step_steps,
                       args.rounds))
  med = {k: statistics.median(v) for k, v in rates.items()}
  result = {
    "png_img_s_per_core": round(med["png"], 1),
    "store_img_s_per_core": round(med["store"], 1),
    "png_cores_for_3000_img_s": round(TARGET_IMG_S / med["png"], 1),
    "store_cores_for_3000_img_s": round(TARGET_IMG_S / med["store"], 1),
    "store_over_png": round(med["store"] / med["png"], 1),
    "variants_img_s_per_core": {k: round(v, 1) for k, v in med.items()},
    "variants_img_s_wall": {k: round(statistics.median(v), 1) for k, v in walls.items()},
    "rounds_img_s_per_core": {k: [round(x, 1) for x in v] for k, v in rates.items()},
    "goals": {
      "store_img_s_per_core >= 500": med["store"] >= 500,
      "store_over_png >= 20": med["store"] / med["png"] >= 20,
    },
    "checks": {
      "store_host_augment_equals_png": True,
      "store_full_size_K_depth_pose_equal_png": True,
      "device_augment_max_level_diff": dev_max,
      "small_store_rgb_is_resized_png": True,
    },
    "sizes": {
      "frame_wh": FRAME_WH,
      "net_wh": NET_WH,
      "small_store_wh": SMALL_WH,
      "batch": BATCH,
      "crop_scale": [0.8, 1.0],
      "colour_jitter": 0.2,
      "png_rgb_bytes": round(png_bytes["rgb"]),
      "png_depth_bytes": round(png_bytes["depth"]),
      "record_bytes_full": round(record_bytes["full"]),
      "record_bytes_small": round(record_bytes["small"]),
      "store_build_s_per_frame": round(build_s, 4),
    },
    "step": step,
    "frames": args.frames,
    "rounds": args.rounds,
    "load_average": {
      "before": [round(x, 1) for x in load_before],
      "after": [round(x, 1) for x in os.getloadavg()],
    },
    "command": "python experiments/benchmarks/pipeline.py " + " ".join(sys.argv[1:]),
    "environment": outputs.environment(),
  }
  text = json.dumps(result, indent=1)
  print(text)
  if args.out:
    io_lib.atomic_write_text(args.out, text + "\n")


if __name__ == "__main__":
  main()
