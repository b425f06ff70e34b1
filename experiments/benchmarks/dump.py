"""Benchmark: the dump's fused AVN + detector call against the per-frame AVN path it replaced,
and the dump's host side (reading frames) with one reader thread against the host's cores.

  python experiments/benchmarks/dump.py RUN DATASET [--camera realsense] [--scene 100]
      [--frames 8] [--batch 4] [--reps 3] [--readers N] [--out JSON]

Both paths take the same prepared frames (read, checked, network view and searched view,
:func:`graspjax.inference._load_views`) and the same per-frame keys, and time only what
differs, interleaved (A, B, A, B, ...), compiled first:

* A, what ``graspjax dump`` first ran: the AVN once per frame
  (``InferenceModel.predict_avh``, jitted alone), then one jitted detector call per batch;
* B, what it runs now: :func:`graspjax.inference.avn_detect`, the AVN and the detector in
  one jitted call per batch (the fused benchmark: frames already in memory);
* C, the user path: the whole :func:`graspjax.inference.dump` of the same frames (reading
  and decoding ahead by ``--readers`` threads, default the host's cores; checks, views, B on
  the local devices, writing the files in the background), into a fresh folder each time,
  compiled already. C / B is the share of the fused figure a user gets;
* C1, the same dump with one reader thread: C / C1 is what the reader pool buys.

Host side, before the timed runs: milliseconds per frame of
:func:`graspjax.inference._load_views` (median over the frames, after one warm-up pass) and
of the PNG decodes inside that same call, as experiments/benchmarks/dump_host.py times them
(``dump_host.host_ms``).

Agreement: the grasps of every frame, A against B (allclose; the batched network can
differ from the per-frame one by float rounding, experiments/avn_batch_agreement.py), and
the files of C against C1 (equal: the readers change no result).
Prints JSON: frames/s of each, the ratios, the host milliseconds, the agreement, the load,
the device.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import time

import numpy as np

from dump_host import host_ms  # this folder is on sys.path when run as a script


def main(argv=None) -> int:
  import jax
  import jax.numpy as jnp

  from graspjax import inference
  from graspjax.search import detector
  from graspjax.data.graspnet import GraspNetDataset

  ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
  ap.add_argument("run")
  ap.add_argument("dataset")
  ap.add_argument("--camera", default="realsense")
  ap.add_argument("--scene", type=int, default=100)
  ap.add_argument("--frames", type=int, default=8)
  ap.add_argument("--batch", type=int, default=4)
  ap.add_argument("--reps", type=int, default=3)
  ap.add_argument("--readers", type=int, default=0, help="C's reader threads (0: the host's cores)")
  ap.add_argument("--out", default="")
  a = ap.parse_args(argv)
  model = inference.load_model(a.run)
  config = inference.resolve_dump_config("avn", a.camera, model_config=model.config, batch_size=a.batch)
  ds = GraspNetDataset(a.dataset, a.camera)
  frame_ids = ds.frame_ids(a.scene)[: a.frames]
  if len(frame_ids) % a.batch:
    raise SystemExit(f"--frames {a.frames}: expected a multiple of --batch {a.batch}")
  host = host_ms(lambda f: inference._load_views(ds, a.scene, f, config), frame_ids)
  host = {k: round(v, 3) for k, v in host.items()}
  host["frame_hw"] = list(ds.depth(a.scene, frame_ids[0]).shape)
  views = [inference._load_views(ds, a.scene, f, config)[:5] for f in frame_ids]
  det = inference.search_config(config, views[0][4], views[0][3].shape)
  keys = [jax.random.fold_in(jax.random.fold_in(jax.random.key(0), a.scene), f) for f in frame_ids]
  batches = [(views[i:i + a.batch], jnp.stack(keys[i:i + a.batch])) for i in range(0, len(views), a.batch)]

  def per_frame():  # A
    out = []
    for chunk, k in batches:
      avh = jnp.stack([model.predict_avh(v[0], v[1], v[2]) for v in chunk])
      g = detector.detect(jnp.asarray(np.stack([v[3] for v in chunk])), jnp.asarray(np.stack([v[4] for v in chunk])),
                          avh, det, k)
      out += detector.to_arrays(g)
    return out

  def fused():  # B
    out = []
    for chunk, k in batches:
      stack = [jnp.asarray(np.stack([v[i] for v in chunk])) for i in range(5)]
      out += detector.to_arrays(inference.avn_detect(model, *stack, k, det))
    return out

  import tempfile

  dump_config = inference.resolve_dump_config("avn", a.camera, model_config=model.config, batch_size=a.batch,
                                              frames=len(frame_ids), frame_stride=1)
  tmp = tempfile.mkdtemp(prefix="dump_bench_")
  runs = iter(range(10 ** 6))
  readers = inference.resolve_readers(a.readers, len(frame_ids))
  last = {}

  def user_path(n):  # C (n = readers) and C1 (n = 1)
    out = f"{tmp}/{next(runs)}"
    inference.dump(ds, [a.scene], out, dump_config, model=model, progress=False, log=None,
                   readers=n)
    last[n] = out

  ref, got = per_frame(), fused()  # compile both
  user_path(readers)
  paths = {"A_per_frame_avn_then_detector": per_frame, "B_fused_avn_detector": fused,
           "C_graspjax_dump": lambda: user_path(readers),
           "C1_graspjax_dump_1_reader": lambda: user_path(1)}
  times = {name: [] for name in paths}
  uptime0 = subprocess.run(["uptime"], capture_output=True, text=True).stdout.strip()
  for _ in range(a.reps):
    for name, fn in paths.items():
      t = time.perf_counter()
      fn()
      times[name].append(time.perf_counter() - t)
  med = {k: float(np.median(v)) for k, v in times.items()}
  agree = [bool(r.shape == g.shape and np.allclose(r, g, rtol=1e-4, atol=1e-5)) for r, g in zip(ref, got)]
  readers_agree = _same_dumps(last[readers], last[1])
  dev = jax.devices()[0]
  rec = {"benchmark": "dump_fused_vs_per_frame", "device": f"{dev.platform}:{dev.device_kind}",
         "host": platform.node(), "cpu_count": os.cpu_count(), "run": a.run, "camera": a.camera,
         "scene": a.scene, "frames": len(frame_ids), "batch": a.batch,
         "network_wh": list(config.image_wh), "search_hw": list(views[0][3].shape),
         "frames_per_s": {k: round(len(frame_ids) / v, 2) for k, v in med.items()},
         "ratio_B_over_A": round(med["A_per_frame_avn_then_detector"] / med["B_fused_avn_detector"], 2),
         "user_path_share_of_fused_C_over_B": round(med["B_fused_avn_detector"] / med["C_graspjax_dump"], 2),
         "readers": {"C": readers, "C1": 1, "host_cores": inference.host_cores()},
         "ratio_C_over_C1_readers": round(med["C1_graspjax_dump_1_reader"]
                                          / med["C_graspjax_dump"], 2),
         "load_views_ms_per_frame": host,
         "runs_s": {k: [round(x, 3) for x in v] for k, v in times.items()},
         "frames_agreeing": f"{sum(agree)}/{len(agree)}",
         "dump_files_equal_C_vs_C1": readers_agree,
         "uptime_at_start": uptime0,
         "uptime_at_end": subprocess.run(["uptime"], capture_output=True, text=True).stdout.strip()}
  text = json.dumps(rec, indent=2)
  print(text)
  if a.out:
    from graspjax.io import atomic_open

    with atomic_open(a.out, "w") as f:
      f.write(text + "\n")
  return 0


def _same_dumps(a: str, b: str) -> str:
  """``"equal/files"``: how many dump files of folder ``b`` equal ``a``'s."""
  from pathlib import Path

  from graspjax import grasps

  files = sorted(p.relative_to(a) for p in Path(a).rglob("*.npy"))
  same = sum(bool(np.array_equal(grasps.read_dump(Path(a) / f), grasps.read_dump(Path(b) / f)))
             for f in files if (Path(b) / f).is_file())
  return f"{same}/{len(files)}"


if __name__ == "__main__":
  raise SystemExit(main())
