"""Benchmark: the dump's host side per frame at a dataset's own frame size, and its frames/s
with one reader thread against several.

  python experiments/benchmarks/dump_host.py DATASET [--camera realsense] [--scene 100]
      [--frames 16] [--readers 1,2] [--reps 3] [--store STORE] [--out JSON]

What ``graspjax dump`` does on the host for each frame before the device sees it is
:func:`graspjax.inference._load_views`: read the two PNGs, check the frame
(:func:`graspjax.data.frames.check_frame`), make the network's view and the searched view,
and the candidate cells. No model is needed: the host side is the same for every detector
source (the network size is the paper's, 384 x 288; ``workspace=all``).

* Per frame, one thread, after a warm-up pass over the frames: ``load_views_ms``, the whole
  of ``_load_views``, and ``decode_ms``, the PNG decodes inside that same call (the dataset
  reader's ``cv2.imread`` of the two files, timed where it is called);
  ``beyond_decode_ms`` is the median over the frames of their difference: the host work a
  faster decoder (or a frame store) would not remove.
* Readers: frames/s of the dump's reader pool (:func:`graspjax.inference._read_ahead` over
  ``_load_views``, with the dump's read-ahead depth) at each thread count of ``--readers``,
  interleaved over ``--reps`` repetitions (median); the ratio to one thread, and the same
  views from every count (agreement).
* With ``--store``, the same two figures for the dump reading that frame store
  (:class:`graspjax.data.store.StoreView`, ``graspjax dump --store``: no PNG to decode), its
  views checked equal to the PNG path's, interleaved with it.

A GraspNet-sized dataset to run it on (1280 x 720 RealSense frames, the test scenes only),
and a store of the frames it times:

  graspjax make-dataset --preset test --out DS --cameras realsense \
      --set "image_wh=(1280,720)" --set train_scenes=0
  graspjax store build --dataset DS --camera realsense --split test_seen --frames 16 --out STORE

Prints JSON; the goal recorded beside it: beyond decoding <= 5 ms per 1280x720 frame, and
frames/s growing with the readers (>= 0.8 N x one thread's at N threads). Run it on an
otherwise idle host: other processes take the cores the readers would use.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import time

import numpy as np

GOAL_BEYOND_DECODE_MS = 5.0
GOAL_SCALING = 0.8


def main(argv=None) -> int:
  from graspjax import inference
  from graspjax.data.graspnet import GraspNetDataset

  ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
  ap.add_argument("dataset")
  ap.add_argument("--camera", default="realsense")
  ap.add_argument("--scene", type=int, default=100)
  ap.add_argument("--frames", type=int, default=16)
  ap.add_argument("--readers", default="", help="thread counts, e.g. 1,2 (default: 1 and the host's cores)")
  ap.add_argument("--batch", type=int, default=4, help="the dump's batch (its read-ahead depth)")
  ap.add_argument("--reps", type=int, default=3)
  ap.add_argument("--store", default="", help="also time the dump reading this frame store")
  ap.add_argument("--out", default="")
  a = ap.parse_args(argv)
  ds = GraspNetDataset(a.dataset, a.camera)
  scene = a.scene
  frame_ids = ds.frame_ids(scene)[: a.frames]
  if not frame_ids:
    raise SystemExit(f"{a.dataset}: scene {scene} has no {a.camera} frames")
  counts = ([int(x) for x in a.readers.split(",")] if a.readers
            else sorted({1, inference.host_cores()}))
  config = inference.resolve_dump_config("random", a.camera, image_wh=(384, 288))

  def load(f):
    return inference._load_views(ds, scene, f, config)

  paths = {"png": load}
  if a.store:
    from graspjax.data.store import StoreView

    view = StoreView(a.dataset, a.store, a.camera)
    missing = [f for f in frame_ids if not view.holds(scene, f)]
    if missing:
      raise SystemExit(f"--store {a.store}: holds no frame {missing[0]} of scene {scene}")
    paths["store"] = lambda f: inference._load_views(view, scene, f, config)

  ms = host_ms(load, frame_ids, also=paths.get("store"))
  if "store" in paths:
    ms["store_load_views_ms"] = ms.pop("also_ms")

  reference = [load(f) for f in frame_ids]
  runs = [(name, n) for name in paths for n in counts]
  times: dict[tuple, list] = {r: [] for r in runs}
  same = {r: True for r in runs}
  uptime0 = _uptime()
  for _ in range(a.reps):
    for name, n in runs:
      t = time.perf_counter()
      got = list(inference._read_ahead(paths[name], frame_ids, n, 2 * n * a.batch))
      times[name, n].append(time.perf_counter() - t)
      same[name, n] &= all(_same_views(r, g) for r, g in zip(reference, got))
  rates = {r: len(frame_ids) / float(np.median(v)) for r, v in times.items()}
  rate = {n: rates["png", n] for n in counts}
  base = rate[min(counts)] / min(counts)  # one thread's rate
  scaling = {str(n): round(rate[n] / base, 2) for n in counts}
  rec = {"benchmark": "dump_host_side", "host": platform.node(), "cpu_count": os.cpu_count(),
         "host_cores": inference.host_cores(), "dataset": os.path.basename(os.path.normpath(a.dataset)),
         "camera": a.camera, "scene": scene, "frames": len(frame_ids),
         "frame_hw": list(ds.depth(scene, frame_ids[0]).shape), "network_wh": [384, 288],
         "per_frame_one_thread": {k: round(v, 3) for k, v in ms.items()},
         "goal_beyond_decode_ms": GOAL_BEYOND_DECODE_MS,
         "beyond_decode_within_goal": bool(ms["beyond_decode_ms"] <= GOAL_BEYOND_DECODE_MS),
         "readers_frames_per_s": {str(n): round(r, 2) for n, r in rate.items()},
         "readers_speedup_over_one": scaling,
         "goal_speedup": {str(n): round(GOAL_SCALING * n, 2) for n in counts},
         "readers_within_goal": bool(all(rate[n] / base >= GOAL_SCALING * n for n in counts)),
         "views_equal_every_count": bool(all(same.values())),
         **({"store": os.path.basename(os.path.normpath(a.store)), "store_readers_frames_per_s":
             {str(n): round(rates["store", n], 2) for n in counts},
             "store_over_png_frames_per_s": {str(n): round(rates["store", n] / rate[n], 2)
                                            for n in counts}} if "store" in paths else {}),
         "runs_s": {f"{name}:{n}": [round(x, 4) for x in v] for (name, n), v in times.items()},
         "uptime_at_start": uptime0, "uptime_at_end": _uptime()}
  text = json.dumps(rec, indent=2)
  print(text)
  if a.out:
    from graspjax.io import atomic_open

    with atomic_open(a.out, "w") as f:
      f.write(text + "\n")
  return 0


def host_ms(load, frame_ids, also=None) -> dict:
  """Median milliseconds per frame of ``load(f)`` (one thread, after a warm-up pass over the
  frames): ``load_views_ms``, the whole call; ``decode_ms``, the PNG decodes inside that same
  call (the dataset reader's ``cv2.imread``, timed where it is called); ``beyond_decode_ms``,
  the median of their difference. With ``also``, ``also(f)`` is timed after each ``load(f)``
  (interleaved) as ``also_ms``."""
  from graspjax.data import graspnet as graspnet_lib

  decode, whole, beyond, other = [], [], [], []
  inner: list[float] = []  # the PNG decodes inside one call
  imread = graspnet_lib._imread

  def timed_imread(path, what):
    t = time.perf_counter()
    img = imread(path, what)
    inner.append(time.perf_counter() - t)
    return img

  graspnet_lib._imread = timed_imread
  try:
    for rep in range(2):  # the first pass warms the page cache and the code paths
      for f in frame_ids:
        inner.clear()
        t0 = time.perf_counter()
        load(f)
        t1 = time.perf_counter()
        if also is not None:
          also(f)
        t2 = time.perf_counter()
        if rep:
          decode.append(sum(inner))
          whole.append(t1 - t0)
          beyond.append((t1 - t0) - sum(inner))
          other.append(t2 - t1)
  finally:
    graspnet_lib._imread = imread
  ms = {"decode_ms": _median_ms(decode), "load_views_ms": _median_ms(whole),
        "beyond_decode_ms": _median_ms(beyond)}
  if also is not None:
    ms["also_ms"] = _median_ms(other)
  return ms


def _median_ms(values) -> float:
  return float(np.median(values)) * 1e3


def _same_views(a, b) -> bool:
  return all((x is None and y is None) or np.array_equal(x, y) for x, y in zip(a, b))


def _uptime() -> str:
  return subprocess.run(["uptime"], capture_output=True, text=True).stdout.strip()


if __name__ == "__main__":
  raise SystemExit(main())
