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

Usage: ``.venv/bin/python experiments/benchmarks/pipeline.py [--frames 16] [--rounds 3]
[--out FILE.json]``.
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


def write_frames(root: Path, frames: int, seed: int = 0) -> dict:
  """One GraspNet-layout scene of ``frames`` 1280x720 frames; returns the mean PNG sizes."""
  rng = np.random.default_rng(seed)
  cam = root / "scenes" / "scene_0000" / "kinect"
  (cam / "rgb").mkdir(parents=True)
  (cam / "depth").mkdir()
  w, h = FRAME_WH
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


def main() -> None:
  ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
  ap.add_argument("--frames", type=int, default=16, help="frames written and timed per round")
  ap.add_argument("--rounds", type=int, default=3)
  ap.add_argument("--out", default="")
  args = ap.parse_args()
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
