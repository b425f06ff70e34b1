"""The accelerator figures in one budgeted run (450 s by default), written to one JSON file.

Install on a bare accelerator machine (from the repository root; CUDA 12 wheels):

  python3 -m venv .venv && .venv/bin/pip install -e ".[cuda]"

(the ``cuda`` extra is ``jax[cuda12]``). Then:

  .venv/bin/python experiments/benchmarks/device.py --out experiments/results/device_<gpu>.json
  .venv/bin/python experiments/benchmarks/device.py --smoke --out device_smoke.json  # CPU, tiny

Sections, in this order (each one records its own wall time; one that fails records its
error and the run goes on; one that would not fit in what is left of ``--budget-s`` is
skipped and says so; the JSON is rewritten after every section):

* ``fas``: jitted graspjax.search.fas.fas, ms per image on a 1280x720 frame (ray-cast tabletop of
  tests/test_fas_scenes.py, GraspNet Kinect K), 1,000 candidates x 10 widths x 5 deltas,
  window and buffer scaled to the frame (experiments/benchmarks/fas.py
  ``scaled_fas_config``).
* ``realsense``: the same at the RealSense 1280x720 K (fx 927.17, fy 927.37, cx 651.32,
  cy 349.62): the same scene (same seed) seen through it, candidates drawn alike, its own
  scaled config (a larger focal length: a larger window and buffer), and its ms per image
  over the Kinect's.
* ``detector``: frames/s at batch 1, 16 and 64 of one jitted call: the 1280x720 RGB
  resized to the paper's 384x288, the AVN (ResNet-50 + DUC, 60 x 6 classes) in bf16, AVH
  decoding, FAS on the frame's own 1280x720 depth and K, grasp NMS; latency at batch 1
  (median and 90th percentile).
* ``train``: the paper config's train step (train_graspnet.py, bf16, random source) at
  batch 16 and 64: images/s and MFU = XLA cost-analysis FLOPs / step time / the chip's
  dense bf16 peak (:data:`PEAK_BF16`; "unknown" for other chips).
* ``labels``: the on-the-fly label rasteriser at GraspNet scale (10 objects x 3,500 grasp
  points x 50 rows, orientation sets) for a batch of 16, alone, as a share of the batch-16
  train step; and, when time is left, the step with the tables rasterised inside it.
* ``augment``: the device-augmentation overhead: the paper config's train step (random-source
  targets) at batch 16 fed 640x360 uint8 store-like records with crop boxes and jitter
  factors (crop, resize and jitter inside the jitted step, graspjax.data.augment) against
  the same images already augmented to 384x288, interleaved rounds (the measurement of
  experiments/benchmarks/pipeline.py ``step_arms``): images/s of both, the overhead, and
  the augmentation alone in ms and as a share of the step.
* ``store_feed``: a real frame store (32 frames written at 1280x720, stored at 640x360, one
  GraspNet-scale grasp table: 10 objects x 3,500 points x 50 rows) read by the training
  pipeline (``make_train_iterator``, ``augment='device'``, ``labels='store'``, one grain
  worker per host core) feeding the paper config's train step, against the same step on
  one resident batch, interleaved rounds: images/s of both and of the pipeline alone.
* ``scaling``: the batch-16-per-device train step data-parallel over 1, 2, 4, ... up to
  every device (global batch 16 x devices): images/s per device count and the efficiency
  against one device (one row on one device; in smoke at most 2 of the CPU devices there
  are, e.g. the tests' 8 fake ones).
* ``evaluator``: seconds per 256-frame scene of graspjax's evaluator on a generated
  ``test``-preset dataset (data_tools, written to a temp folder; no external data):
  cold (first scene, compilation included) and warm (the other scene).
* ``dump``: frames/s of the whole ``graspjax.inference.dump`` (reading, checks, the fused
  AVN + detector call, writing) of 64 frames of that dataset's test scene (160x90 frames)
  with a freshly initialised AVN of the paper's shapes at batch 16, against the fused call
  alone on the same frames already in memory, interleaved.
* ``memory``: device memory (``memory_stats``; "unavailable" on a CPU) around the batch-16
  train step with XLA's own account of the compiled step beside it; a compact label store
  of the GraspNet projection (docs/training.md "Labels": M = 2^21 rows, U = 36,000
  orientations; point, friction, mask, a uint16 orientation index and the orientation set)
  for 4 scenes, allocated with random data: bytes in use before and after against the
  projection; and the largest train batch that compiles and runs (random-source rows),
  doubling from 16 up to 512 while the budget lasts, an out-of-memory error ending the
  search: the largest under JAX's allocator limit (``bytes_limit``; 75% of a GPU unless
  ``XLA_PYTHON_CLIENT_MEM_FRACTION`` says otherwise, recorded). Last, since the search takes
  what is left of the budget.

Sections compile the train step of the same config and batch more than once (train,
labels, augment, scaling, memory); the run keeps a persistent compilation cache in a fresh
temp folder (unless ``jax_compilation_cache_dir`` is already set), so a program compiled
earlier in the run is read back: the first ``compile_s`` of a program is its compile time.
A run stops starting sections at ``--budget-s``; the sections it leaves out say so (run them
in a second call with ``--sections``).

``--smoke`` runs every section on the CPU with tiny shapes (a tiny AVN, small frames,
few candidates, 2 evaluator frames and 1 dump frame on tests/official_fixture.py's scenes,
a 4-frame store, batches of 2, a batch search up to 4); the test
tests/test_benchmarks_device.py runs it.
"""

from __future__ import annotations

import argparse
import dataclasses
import gc
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
import traceback
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[2]
for p in (REPO, REPO / "tests", REPO / "experiments" / "benchmarks"):
  if str(p) not in sys.path:
    sys.path.insert(0, str(p))

# dense bf16 peak FLOP/s per chip (vendor datasheets, SXM parts, without sparsity)
PEAK_BF16 = {"H200": 989e12, "H100": 989e12, "A100": 312e12}


def peak_bf16(device_kind: str):
  """Dense bf16 peak FLOP/s of a device kind, or None when not in :data:`PEAK_BF16`."""
  for name, peak in PEAK_BF16.items():
    if name.lower() in device_kind.lower():
      return peak
  return None


@dataclasses.dataclass(frozen=True)
class Shapes:
  """What the run measures at (the paper's, or the smoke test's tiny ones)."""

  frame_hw: tuple[int, int] = (720, 1280)
  net_hw: tuple[int, int] = (288, 384)
  encoder: str = "resnet50"
  width: int = 64
  decoder_widths: tuple[int, ...] = (1024, 512)
  views: int = 60
  angles: int = 6
  dtype: str = "bfloat16"
  candidates: int = 1000
  detector_batches: tuple[int, ...] = (1, 16, 64)
  latency_reps: int = 20
  throughput_reps: int = 5
  train_batches: tuple[int, ...] = (16, 64)
  train_steps: int = 10
  label_objects: int = 10
  label_points: int = 3500
  label_rows: int = 50
  label_batch: int = 16
  eval_frames: int = 256
  labels_in_step: bool = True
  augment_batch: int = 16
  store_wh: tuple[int, int] = (640, 360)  # (W, H) of store records (augment, store_feed)
  augment_steps: int = 5
  augment_rounds: int = 3
  store_frames: int = 32
  store_source_wh: tuple[int, int] = (1280, 720)
  store_batch: int = 16
  store_table: tuple[int, int, int] = (10, 3500, 50)  # objects, points per object, rows per point
  store_steps: int = 10
  store_rounds: int = 3
  scaling_batch: int = 16  # per device
  scaling_max_devices: int = 0  # 0: every device
  memory_batch: int = 16
  memory_scenes: int = 4
  memory_rows: int = 1 << 21  # M of the GraspNet projection
  memory_orientations: int = 36_000  # U = 10 objects x 300 views x 12 angles
  max_batch_start: int = 16
  max_batch_cap: int = 512
  dump_frames: int = 64
  dump_batch: int = 16
  dump_reps: int = 3
  smoke: bool = False


SMOKE = Shapes(frame_hw=(90, 160), net_hw=(64, 96), encoder="tiny", width=8, decoder_widths=(16, 8),
               views=4, angles=2, dtype="float32", candidates=16, detector_batches=(1, 2),
               latency_reps=2, throughput_reps=2, train_batches=(2,), train_steps=2,
               label_objects=2, label_points=16, label_rows=10, label_batch=2, eval_frames=2,
               labels_in_step=False, augment_batch=2, store_wh=(160, 90), augment_steps=1,
               augment_rounds=2, store_frames=4, store_source_wh=(320, 180), store_batch=2,
               store_table=(2, 16, 10), store_steps=2, store_rounds=2, scaling_batch=2,
               scaling_max_devices=2,
               memory_batch=2, memory_scenes=2, memory_rows=1 << 10, memory_orientations=64,
               max_batch_start=2, max_batch_cap=4, dump_frames=1, dump_batch=1, dump_reps=2,
               smoke=True)

REALSENSE_1280x720 = (927.17, 927.37, 651.32, 349.62)  # fx, fy, cx, cy (GraspNet's RealSense)


def _uptime() -> str:
  try:
    return subprocess.run(["uptime"], capture_output=True, text=True, timeout=5).stdout.strip()
  except (OSError, subprocess.SubprocessError):
    return " ".join(f"{x:.2f}" for x in os.getloadavg())


def _block(x):
  import jax

  return jax.block_until_ready(x)


def _camera_K(camera: str, hw):
  """The GraspNet camera's 1280x720 intrinsics scaled to ``hw = (H, W)`` (pixel centres)."""
  from fas import kinect_K

  if camera == "kinect":
    return kinect_K(hw)
  if camera != "realsense":
    raise ValueError(f"camera: expected 'kinect' or 'realsense', got {camera!r}")
  from graspjax import geometry

  h, w = hw
  sx, sy = w / 1280, h / 720
  fx, fy, cx, cy = REALSENSE_1280x720
  return np.asarray(geometry.intrinsics_matrix(fx * sx, fy * sy, (cx + 0.5) * sx - 0.5,
                                               (cy + 0.5) * sy - 0.5), np.float32)


def _frame(shapes: Shapes, seed: int = 0, camera: str = "kinect"):
  from test_fas_scenes import synthetic_frame

  depth, K, _ = synthetic_frame(seed, shapes.frame_hw, _camera_K(camera, shapes.frame_hw))
  return depth, K


# ------------------------------------------------------------------------- sections


def bench_fas(shapes: Shapes, camera: str = "kinect") -> dict:
  """Jitted FAS, ms per image at the frame size, seen through ``camera``'s K."""
  import jax
  import jax.numpy as jnp

  from fas import scaled_fas_config
  from graspjax.search import fas
  from test_fas_scenes import random_candidates

  depth, K = _frame(shapes, camera=camera)
  pts, rot, _ = random_candidates(depth, K, shapes.candidates, seed=1, grid_hw=(72, 96))
  cfg = scaled_fas_config(K)
  fn = jax.jit(fas.fas, static_argnames="config")
  args = tuple(jnp.asarray(a) for a in (depth, K, pts, rot))
  t = time.perf_counter()
  res = _block(fn(*args, config=cfg))
  first = time.perf_counter() - t
  times = []
  for _ in range(max(3, shapes.throughput_reps)):
    t = time.perf_counter()
    _block(fn(*args, config=cfg))
    times.append(time.perf_counter() - t)
  return {"camera": camera, "fx_px": float(K[0, 0]), "frame_hw": list(shapes.frame_hw),
          "candidates": shapes.candidates, "grid": [len(cfg.widths), len(cfg.deltas)],
          "window": cfg.window, "max_points": cfg.max_points,
          "first_call_s": first, "ms_per_image": 1e3 * float(np.median(times)), "times_s": times,
          "covered_fraction": float(np.mean(np.asarray(res.covered))),
          "valid_fraction": float(np.mean(np.asarray(res.valid)))}


def _avn_config(shapes: Shapes):
  from graspjax.avn import network as avn

  return avn.AVNConfig(encoder=shapes.encoder, width=shapes.width, decoder_widths=shapes.decoder_widths,
                       num_views=shapes.views, num_angles=shapes.angles, dtype=shapes.dtype)


def bench_detector(shapes: Shapes, deadline: float) -> dict:
  """AVN (bf16) + decoding + FAS on the frame's depth + NMS in one jit, per batch size."""
  import jax
  import jax.numpy as jnp

  from fas import scaled_fas_config
  from graspjax.avn import network as avn
  from graspjax.search import detector
  from graspjax.avn import losses

  depth, K = _frame(shapes)
  mcfg = _avn_config(shapes)
  variables = avn.init(jax.random.key(0), mcfg, shapes.net_hw)
  dcfg = detector.DetectorConfig(num_views=shapes.views, num_angles=shapes.angles, top_n=shapes.candidates,
                                 fas=scaled_fas_config(K))
  nh, nw = shapes.net_hw
  loss_cfg = losses.LossConfig(kind="l2")  # the paper's loss: the AVH is the regressed logits

  @jax.jit
  def detect(rgb, depth, K):
    x = jax.image.resize(rgb.astype(jnp.float32) / 255.0, (rgb.shape[0], nh, nw, 3), "linear")
    logits = avn.apply(variables, {"rgb": x}, mcfg, train=False)[0]
    return detector.detect(depth, K, losses.avh_scores(logits, loss_cfg), dcfg)

  rng = np.random.default_rng(0)
  h, w = shapes.frame_hw
  out = {"frame_hw": [h, w], "net_hw": [nh, nw], "avn": f"{shapes.encoder} {shapes.dtype}",
         "classes": shapes.views * shapes.angles, "top_k": dcfg.top_k, "top_n": dcfg.top_n,
         "fas_window": dcfg.fas.window, "fas_max_points": dcfg.fas.max_points, "batches": {}}
  for b in shapes.detector_batches:
    if time.perf_counter() > deadline:
      out["batches"][str(b)] = "skipped: time budget"
      continue
    rgb = jnp.asarray(rng.integers(0, 256, (b, h, w, 3), dtype=np.uint8))
    d = jnp.asarray(np.repeat(depth[None], b, 0))
    k = jnp.asarray(np.repeat(K[None], b, 0))
    t = time.perf_counter()
    g = _block(detect(rgb, d, k))
    rec = {"compile_and_first_call_s": time.perf_counter() - t,
           "grasps_per_image": float(np.mean(np.asarray(g.mask).sum(-1)))}
    reps = shapes.latency_reps if b == 1 else shapes.throughput_reps
    times = []
    for _ in range(reps):
      t = time.perf_counter()
      _block(detect(rgb, d, k))
      times.append(time.perf_counter() - t)
    med = float(np.median(times))
    rec.update({"step_s_median": med, "frames_per_s": b / med, "times_s": times})
    if b == 1:
      rec["latency_ms_median"] = 1e3 * med
      rec["latency_ms_p90"] = 1e3 * float(np.percentile(times, 90))
    out["batches"][str(b)] = rec
  return out


def _train_config(shapes: Shapes, batch: int, devices: int = 1, extra=()):
  """The train config the sections time: the paper's (train_graspnet.py, random source) or the
  smoke test's tiny one, at global ``batch`` on a mesh of ``devices``; ``extra``: further
  ``KEY=VALUE`` overrides (applied last)."""
  from graspjax import config as config_lib

  if shapes.smoke:
    over = ["source=random", "progress=false", f"data.batch_size={batch}",
            f"mesh_shape=[{devices}]", f"data.image_wh=[{shapes.net_hw[1]},{shapes.net_hw[0]}]",
            f"labels.grid=[{shapes.net_hw[0] // 4},{shapes.net_hw[1] // 4}]",
            f"model.width={shapes.width}", f"model.decoder_widths={list(shapes.decoder_widths)}",
            f"model.num_views={shapes.views}", f"model.num_angles={shapes.angles}",
            f"labels.num_views={shapes.views}", f"labels.num_angles={shapes.angles}", *extra]
    return config_lib.load_config(REPO / "experiments/configs/train_tiny.py", over)
  return config_lib.load_config(
    REPO / "experiments/configs/train_graspnet.py",
    ["source=random", "progress=false", f"data.batch_size={batch}", f"model.dtype={shapes.dtype}",
     "init_from=", f"mesh_shape=[{devices}]", "data.labels=device", *extra])


def _compiled_step(cfg, batch_override=None):
  import jax

  from graspjax.avn import trainer as train

  mesh = train.make_mesh(cfg)
  state, shardings = train.create_state(cfg, mesh)
  batch = batch_override if batch_override is not None else next(train.random_iterator(cfg, mesh))
  batch = jax.device_put(batch, train.batch_sharding(mesh))
  step = train.make_train_step(cfg, shardings)
  rng = jax.random.key(0)
  t = time.perf_counter()
  compiled = step.lower(state, batch, rng).compile()
  compile_s = time.perf_counter() - t
  cost = compiled.cost_analysis()
  cost = cost[0] if isinstance(cost, (list, tuple)) else cost
  return compiled, state, batch, rng, compile_s, float((cost or {}).get("flops", float("nan")))


def _time_steps(compiled, state, batch, rng, steps):
  state, m = compiled(state, batch, rng)  # warm-up
  _block(m["loss"])
  times = []
  for _ in range(steps):
    t = time.perf_counter()
    state, m = compiled(state, batch, rng)
    _block(m["loss"])
    times.append(time.perf_counter() - t)
  return float(np.median(times)), times


def bench_train(shapes: Shapes, deadline: float) -> dict:
  """Images/s and MFU of the paper-config train step per batch size."""
  import jax

  kind = jax.devices()[0].device_kind
  peak = peak_bf16(kind)
  out = {"device_kind": kind, "peak_bf16_flops": peak if peak else "unknown", "batches": {}}
  for b in shapes.train_batches:
    if time.perf_counter() > deadline:
      out["batches"][str(b)] = "skipped: time budget"
      continue
    cfg = _train_config(shapes, b)
    compiled, state, batch, rng, compile_s, flops = _compiled_step(cfg)
    med, times = _time_steps(compiled, state, batch, rng, shapes.train_steps)
    out["batches"][str(b)] = {
      "encoder": cfg.model.encoder, "image_hw": list(cfg.image_hw), "classes": cfg.model.num_classes,
      "dtype": cfg.model.dtype, "compile_s": compile_s, "xla_flops_per_step": flops,
      "step_s_median": med, "times_s": times, "images_per_s": b / med,
      "achieved_flops_per_s": flops / med, "mfu_bf16": (flops / med / peak) if peak else "unknown"}
    del compiled, state, batch
  return out


def bench_labels(shapes: Shapes, deadline: float, step_s: float | None) -> dict:
  """The on-the-fly rasteriser for a batch, alone and as a share of the train step."""
  import jax
  import jax.numpy as jnp

  import labels as labels_bench
  from graspjax.avn import labels as L

  cfg = _train_config(shapes, shapes.label_batch)
  hw = cfg.image_hw
  lcfg = cfg.labels
  K = labels_bench.paper_K() if not shapes.smoke else np.asarray(
    [[hw[1], 0, (hw[1] - 1) / 2], [0, hw[1], (hw[0] - 1) / 2], [0, 0, 1]], np.float32)
  rng = np.random.default_rng(0)
  table = labels_bench.scene_table(rng, shapes.label_objects, shapes.label_points, shapes.label_rows, K, hw)
  padded = labels_bench.pad_like_pipeline(table)
  b = shapes.label_batch
  depth = np.full(hw, 0.9, np.float32)
  poses = labels_bench.random_poses(b)
  stacked = jax.tree.map(lambda a: jnp.asarray(np.broadcast_to(a, (b,) + a.shape)), padded)
  fn = jax.jit(lambda t, p, k, d: L.rasterize_avh_batch(t, p, k, hw, lcfg, d))
  args = (stacked, jnp.asarray(poses), jnp.asarray(np.broadcast_to(K, (b, 3, 3))),
          jnp.asarray(np.broadcast_to(depth, (b,) + hw)))
  _block(fn(*args))
  times = []
  for _ in range(max(3, shapes.throughput_reps)):
    t = time.perf_counter()
    _block(fn(*args))
    times.append(time.perf_counter() - t)
  med = float(np.median(times))
  out = {"table_rows": int(table.mask.shape[0]), "padded_rows": int(padded.mask.shape[0]),
         "orientations": int(table.num_orientations), "batch": b, "rasterise_batch_s": med,
         "times_s": times}
  if step_s:
    out["share_of_train_step_standalone"] = med / step_s
  del stacked, args
  if not shapes.labels_in_step:
    out["in_step"] = "not run (--smoke without --labels-in-step)"
    return out
  if time.perf_counter() > deadline:
    out["in_step"] = "skipped: time budget"
    return out
  # the step with the tables in the batch, rasterised inside it, vs precomputed AVH
  from graspjax.avn import trainer as train

  base = train._RandomBatches(cfg, True)(0)
  with_table = {k: v for k, v in base.items() if k != "avh"}
  with_table.update({k: np.broadcast_to(v, (b,) + v.shape).copy() for k, v in padded.to_batch().items()})
  with_table["depth"] = np.broadcast_to(depth, (b,) + hw).copy()
  with_table["K"] = np.broadcast_to(K, (b, 3, 3)).copy()
  runs = {}
  for name, batch in (("precomputed_avh", base), ("tables_in_step", with_table)):
    compiled, state, bd, r, _, _ = _compiled_step(cfg, batch)
    runs[name] = _time_steps(compiled, state, bd, r, shapes.train_steps)[0]
    del compiled, state, bd
  out["in_step"] = {"step_s_precomputed_avh": runs["precomputed_avh"],
                    "step_s_tables_in_step": runs["tables_in_step"],
                    "label_share": (runs["tables_in_step"] - runs["precomputed_avh"]) / runs["precomputed_avh"]}
  return out


_DATASETS: dict = {}
"""The generated dataset of the evaluator and dump sections, made once per process per mode."""


def _eval_dataset(shapes: Shapes) -> dict:
  """``{"root", "camera", "scenes", "source", "generate_s", "generated_by"}`` of the dataset the
  evaluator and dump sections read: data_tools' ``test`` preset (or, in smoke, the official
  fixture's two scenes, one PNG frame each), written to a temp folder by the first section
  that needs it."""
  if shapes.smoke in _DATASETS:
    return dict(_DATASETS[shapes.smoke], reused=True)
  tmp = Path(tempfile.mkdtemp(prefix="device_eval_"))
  t = time.perf_counter()
  if shapes.smoke:
    from official_fixture import write_official_fixture

    root = write_official_fixture(tmp / "data", scene_ids=(100, 101), cameras=("kinect",),
                                  num_frames=1)
    camera, scenes, source = "kinect", [100, 101], "tests/official_fixture.py"
  else:
    from data_tools.make_dataset import make_dataset
    from data_tools.presets import get_preset

    root = tmp / "data"
    make_dataset(root, get_preset("test"), seed=0, workers=os.cpu_count() or 1, progress=False)
    camera, source = "realsense", "data_tools preset 'test' (generated)"
    scenes = sorted(int(p.name.split("_")[1]) for p in (root / "scenes").iterdir())[:2]
  _DATASETS[shapes.smoke] = {"root": root, "camera": camera, "scenes": scenes, "source": source,
                             "generate_s": time.perf_counter() - t}
  return dict(_DATASETS[shapes.smoke], reused=False)


def bench_evaluator(shapes: Shapes) -> dict:
  """graspjax's evaluator, seconds per scene, cold and warm (a different scene)."""
  import evaluate as eval_bench
  from graspjax.data.graspnet import GraspNetDataset
  from graspjax.evaluation import evaluator as ev

  data = _eval_dataset(shapes)
  root, camera, scenes, source, gen_s = (data[k] for k in ("root", "camera", "scenes", "source",
                                                           "generate_s"))
  dataset = GraspNetDataset(root, camera)
  frames = list(range(shapes.eval_frames))
  dump = Path(tempfile.mkdtemp(prefix="device_eval_dump_"))
  for s in scenes:
    eval_bench.make_dumps(dataset, s, frames, dump, 20, 80, s)
  out = {"dataset": source, "generate_s": gen_s, "camera": camera, "frames_per_scene": len(frames),
         "grasps_per_frame": 100, "scenes": {}}
  for i, s in enumerate(scenes):
    t = time.perf_counter()
    res = ev.evaluate_scene(dataset, dump, s, frames)
    out["scenes"][str(s)] = {"role": "cold (first scene, compiles)" if i == 0 else "warm (other scene)",
                             "seconds": time.perf_counter() - t,
                             "AP": ev.summarize(res.precision)["AP"]}
  secs = [v["seconds"] for v in out["scenes"].values()]
  out["seconds_per_scene_cold"], out["seconds_per_scene_warm"] = secs[0], secs[-1]
  return out


def _median_rates(rates: dict) -> dict:
  return {k: float(np.median(v)) for k, v in rates.items()}


def _store_like_records(cfg, record_wh, seed: int = 0) -> dict:
  """One batch of device-augmentation records as the frame store path gives them: random
  uint8 RGB at ``record_wh`` with the pipeline's crop boxes and jitter factors
  (``cfg.data``'s crop scale and jitter), the augmented view's K and depth, identity poses."""
  from graspjax.data import augment
  from graspjax.data import pipeline as P

  rng = np.random.default_rng(seed)
  b, (w, h) = cfg.data.batch_size, record_wh
  net_w, net_h = cfg.data.image_wh
  K_src = _camera_K("kinect", (h, w))
  boxes = [P.crop_box(rng, (w, h), (w, h), cfg.data.crop_scale) for _ in range(b)]
  return {"rgb": rng.integers(0, 256, (b, h, w, 3), dtype=np.uint8),
          "crop": np.asarray(boxes, np.int32),
          "jitter": np.stack([augment.jitter_factors(rng, cfg.data.colour_jitter)
                              for _ in range(b)]).astype(np.float32),
          "K": np.stack([augment.crop_resize_intrinsics_numpy(K_src, box, (net_w, net_h))
                         for box in boxes]),
          "depth": rng.uniform(0.5, 1.0, (b, net_h, net_w)).astype(np.float32),
          "camera_pose": np.tile(np.eye(4, dtype=np.float32), (b, 1, 1))}


def bench_augment(shapes: Shapes) -> dict:
  """The train step fed store-like records (augmenting inside it) against the same images
  pre-augmented, interleaved: experiments/benchmarks/pipeline.py ``step_arms``, wall clock."""
  import pipeline as pipeline_bench

  cfg = _train_config(shapes, shapes.augment_batch)
  records = _store_like_records(cfg, shapes.store_wh)
  raw = pipeline_bench.step_arms(cfg, records, shapes.augment_steps, shapes.augment_rounds,
                                 loss_rtol=None)
  med = _median_rates(raw["wall"])
  aug_s = float(np.median(raw["aug_wall_s"]))
  step_s = cfg.data.batch_size / med["precomputed"]
  loss = raw["first_loss"]
  return {"config": "train_graspnet.py" if not shapes.smoke else "train_tiny.py (smoke shapes)",
          "encoder": cfg.model.encoder, "dtype": cfg.model.dtype, "batch": cfg.data.batch_size,
          "record_wh": raw["record_wh"], "image_wh": list(cfg.data.image_wh),
          "images_per_s": med, "images_per_s_per_core": _median_rates(raw["cpu"]),
          "rounds_images_per_s": raw["wall"],
          "device_augment_overhead": med["precomputed"] / med["device_augment"] - 1,
          "augment_alone_ms": 1e3 * aug_s, "augment_alone_share_of_step": aug_s / step_s,
          "compile_s": raw["compile_s"], "first_loss": loss,
          "first_loss_rel_diff": abs(loss["device_augment"] - loss["precomputed"])
                                 / max(1.0, abs(loss["precomputed"])),
          "steps_per_round": shapes.augment_steps, "rounds": shapes.augment_rounds}


def _write_store_dataset(shapes: Shapes, root: Path) -> dict:
  """A one-scene GraspNet-layout dataset for ``store_feed``: pipeline.py's frames at
  ``store_source_wh`` and one label-grid grasp table of ``store_table``'s size."""
  import labels as labels_bench
  import pipeline as pipeline_bench

  from graspjax.data import tables

  t = time.perf_counter()
  png = pipeline_bench.write_frames(root, shapes.store_frames, frame_wh=shapes.store_source_wh)
  write_s = time.perf_counter() - t
  K = np.load(root / "scenes" / "scene_0000" / "kinect" / "camK.npy")
  w, h = shapes.store_source_wh
  objects, points, rows = shapes.store_table
  rng = np.random.default_rng(0)
  arrays = labels_bench.label_grid_arrays(rng, objects, points, rows, K, (h, w))
  t = time.perf_counter()
  table_bytes = tables.save_table(tables.table_path(root / "grasp_tables", 0, "kinect"), arrays)
  return {"frames_written_s": write_s, "png_bytes": png, "table_rows": int(arrays["view"].shape[0]),
          "table_bytes": table_bytes, "table_written_s": time.perf_counter() - t}


def bench_store_feed(shapes: Shapes) -> dict:
  """The train step fed by the training pipeline reading a frame store against the same
  step on one resident batch, interleaved rounds, wall clock."""
  import jax

  from graspjax.avn import trainer as train
  from graspjax.data import pipeline as P
  from graspjax.data import store as S

  workers = P.resolve_num_workers(P.PipelineConfig())  # the host's cores
  with tempfile.TemporaryDirectory(prefix="device_store_") as tmp:
    root, store = Path(tmp) / "dataset", Path(tmp) / "store"
    out = _write_store_dataset(shapes, root)
    t = time.perf_counter()
    S.build_store(root, "kinect", "train", store, frame_wh=shapes.store_wh)
    out["store_build_s"] = time.perf_counter() - t
    cfg = _train_config(shapes, shapes.store_batch, extra=[
      "source=pipeline", f"data.dataset={root}", "data.camera=kinect", "data.split=train",
      f"data.store={store}", "data.augment=device", "data.labels=store",
      f"data.num_workers={workers}", "eval_split="])
    mesh = train.make_mesh(cfg)
    t = time.perf_counter()
    tables = train.load_label_tables(cfg, mesh)
    out["table_store_load_s"] = time.perf_counter() - t
    it = P.make_train_iterator(cfg.data, cfg.labels, mesh=mesh)
    try:
      t = time.perf_counter()
      resident = next(it)
      out["pipeline_first_batch_s"] = time.perf_counter() - t
      state, shardings = train.create_state(cfg, mesh)
      step = train.make_train_step(cfg, shardings)
      rng = jax.random.key(0)
      t = time.perf_counter()
      compiled = step.lower(state, resident, rng, tables).compile()
      out["compile_s"] = time.perf_counter() - t
      state, m = compiled(state, resident, rng, tables)
      _block(m["loss"])
      holder = {"state": state}

      def arm(feed):
        t = time.perf_counter()
        for _ in range(shapes.store_steps):
          batch = next(it) if feed == "pipeline_fed" else resident
          holder["state"], m = compiled(holder["state"], batch, rng, tables)
          _block(m["loss"])
        return shapes.store_batch * shapes.store_steps / (time.perf_counter() - t)

      rates = {"pipeline_fed": [], "resident_batch": []}
      order = list(rates)
      for r in range(shapes.store_rounds):
        for name in order[r % 2:] + order[:r % 2]:  # each arm first in turn
          rates[name].append(arm(name))
      t = time.perf_counter()
      for _ in range(shapes.store_steps):
        _block(next(it)["rgb"])
      alone = shapes.store_batch * shapes.store_steps / (time.perf_counter() - t)
    finally:
      close = getattr(it.grain_iterator, "close", None)
      if close is not None:  # stop the grain workers now
        close()
  med = _median_rates(rates)
  out.update({"frames": shapes.store_frames, "source_wh": list(shapes.store_source_wh),
              "store_wh": list(shapes.store_wh), "table": list(shapes.store_table),
              "workers": workers, "batch": shapes.store_batch, "image_wh": list(cfg.data.image_wh),
              "encoder": cfg.model.encoder, "dtype": cfg.model.dtype,
              "images_per_s": med, "rounds_images_per_s": rates,
              "pipeline_alone_images_per_s": alone,
              "fed_over_resident": med["pipeline_fed"] / med["resident_batch"],
              "steps_per_round": shapes.store_steps, "rounds": shapes.store_rounds})
  return out


def _device_counts(n: int, most: int = 0) -> list[int]:
  """1, 2, 4, ... below ``n``, then ``n``; with ``most`` > 0, only those up to ``most``."""
  counts, k = [], 1
  while k < n:
    counts.append(k)
    k *= 2
  return [c for c in counts + [n] if not most or c <= most]


def bench_scaling(shapes: Shapes, deadline: float) -> dict:
  """Images/s of the data-parallel train step per device count and the efficiency against one
  device (the same per-device batch)."""
  import jax

  out = {"per_device_batch": shapes.scaling_batch, "device_count": jax.device_count(),
         "devices": {}}
  for n in _device_counts(jax.device_count(), shapes.scaling_max_devices):
    if not shapes.smoke and time.perf_counter() > deadline:
      out["devices"][str(n)] = "skipped: time budget"
      continue
    cfg = _train_config(shapes, shapes.scaling_batch * n, devices=n)
    compiled, state, batch, rng, compile_s, _ = _compiled_step(cfg)
    med, times = _time_steps(compiled, state, batch, rng, shapes.train_steps)
    out["devices"][str(n)] = {"global_batch": shapes.scaling_batch * n, "compile_s": compile_s,
                              "step_s_median": med, "times_s": times,
                              "images_per_s": shapes.scaling_batch * n / med}
    del compiled, state, batch
  one = out["devices"].get("1")
  if isinstance(one, dict):
    for n, rec in out["devices"].items():
      if isinstance(rec, dict):
        rec["efficiency"] = rec["images_per_s"] / (int(n) * one["images_per_s"])
  return out


def bench_dump(shapes: Shapes) -> dict:
  """Frames/s of the whole ``graspjax.inference.dump`` against its fused AVN + detector call
  alone, a fresh AVN, the generated dataset's last scene, interleaved repetitions."""
  import jax
  import jax.numpy as jnp

  from graspjax import inference
  from graspjax.avn import network as avn
  from graspjax.avn import trainer as train
  from graspjax.data.graspnet import GraspNetDataset
  from graspjax.search import detector

  data = _eval_dataset(shapes)
  cfg = _train_config(shapes, shapes.dump_batch)
  model = train.InferenceModel(cfg, avn.init(jax.random.key(0), cfg.model, cfg.image_hw))
  ds = GraspNetDataset(data["root"], data["camera"])
  scene = data["scenes"][-1]
  frame_ids = ds.frame_ids(scene)[:shapes.dump_frames]
  b = shapes.dump_batch
  if len(frame_ids) % b:
    raise ValueError(f"dump: {len(frame_ids)} frames of scene {scene}, expected a multiple of "
                     f"Shapes.dump_batch {b}")
  dcfg = inference.resolve_dump_config("avn", data["camera"], model_config=cfg, batch_size=b,
                                       frames=len(frame_ids), frame_stride=1)
  views = [inference._load_views(ds, scene, f, dcfg)[:5] for f in frame_ids]
  det = inference.search_config(dcfg, views[0][4], views[0][3].shape)
  keys = [jax.random.fold_in(jax.random.fold_in(jax.random.key(dcfg.seed), scene), f)
          for f in frame_ids]
  batches = [([jnp.asarray(np.stack([v[i] for v in views[j:j + b]])) for i in range(5)],
              jnp.stack(keys[j:j + b])) for j in range(0, len(views), b)]

  def fused():
    return [detector.to_arrays(inference.avn_detect(model, *stack, k, det)) for stack, k in batches]

  tmp = Path(tempfile.mkdtemp(prefix="device_dump_"))
  runs = iter(range(10 ** 6))

  def whole():
    inference.dump(ds, [scene], tmp / str(next(runs)), dcfg, model=model, progress=False, log=None)

  t = time.perf_counter()
  fused()
  first_fused = time.perf_counter() - t
  t = time.perf_counter()
  whole()
  first_dump = time.perf_counter() - t
  times = {"fused_avn_detector": [], "whole_dump": []}
  for _ in range(shapes.dump_reps):
    for name, fn in (("fused_avn_detector", fused), ("whole_dump", whole)):
      t = time.perf_counter()
      fn()
      times[name].append(time.perf_counter() - t)
  med = _median_rates(times)
  fps = {k: len(frame_ids) / v for k, v in med.items()}
  h, w = views[0][3].shape
  return {"dataset": data["source"],
          "dataset_generate_s": 0.0 if data["reused"] else data["generate_s"],
          "camera": data["camera"], "scene": scene, "frames": len(frame_ids), "batch": b,
          "frame_hw": [h, w], "network_wh": list(dcfg.image_wh), "encoder": cfg.model.encoder,
          "dtype": cfg.model.dtype, "readers": inference.resolve_readers(0, len(frame_ids)),
          "first_call_s": {"fused_avn_detector": first_fused, "whole_dump": first_dump},
          "frames_per_s": fps, "runs_s": times,
          "dump_share_of_fused": fps["whole_dump"] / fps["fused_avn_detector"]}


def _memory_stats(dev):
  """The device's ``memory_stats()`` (bytes in use, peak, limit), or why there are none."""
  stats = dev.memory_stats() if hasattr(dev, "memory_stats") else None
  if not stats:
    return f"unavailable on {dev.platform}"
  keys = ("bytes_in_use", "peak_bytes_in_use", "bytes_limit")
  return {k: int(stats[k]) for k in keys if k in stats}


def _memory_analysis(compiled):
  """XLA's account of a compiled program's device memory (bytes), or why there is none."""
  try:
    m = compiled.memory_analysis()
  except (AttributeError, NotImplementedError, RuntimeError) as e:  # not every backend reports it
    return f"unavailable: {type(e).__name__}: {e}"
  if m is None:
    return "unavailable"
  out = {k: int(getattr(m, f"{k}_size_in_bytes")) for k in ("argument", "output", "alias", "temp",
                                                            "generated_code")}
  out["total"] = out["argument"] + out["output"] - out["alias"] + out["temp"]
  return out


def _is_oom(e: Exception) -> bool:
  text = f"{type(e).__name__}: {e}".lower()
  return any(s in text for s in ("resource_exhausted", "out of memory", "resource exhausted"))


def _label_store_bytes(shapes: Shapes, dev) -> dict:
  """A compact label store of ``memory_scenes`` x ``memory_rows`` rows (point f32 x 3, friction
  f32, mask bool, orientation index uint16) with its ``memory_orientations`` orientation set
  (approach and closing, f32 x 3 each), random data made on the device; bytes in use around
  it against the projection."""
  import jax
  import jax.numpy as jnp

  from graspjax.avn import labels as L

  S, M, U = shapes.memory_scenes, shapes.memory_rows, shapes.memory_orientations

  @jax.jit
  def make(key):
    k = jax.random.split(key, 6)
    return {"point": jax.random.uniform(k[0], (S, M, 3), jnp.float32, -0.5, 0.5),
            "friction": jax.random.uniform(k[1], (S, M), jnp.float32, 0.1, 0.4),
            "mask": jax.random.bernoulli(k[2], 0.85, (S, M)),
            "orientation": jax.random.randint(k[3], (S, M), 0, U).astype(jnp.uint16),
            "orientation_approach": jax.random.normal(k[4], (S, U, 3), jnp.float32),
            "orientation_closing": jax.random.normal(k[5], (S, U, 3), jnp.float32)}

  before = _memory_stats(dev)
  store = _block(make(jax.random.key(0)))
  after = _memory_stats(dev)
  nbytes = {k: int(v.nbytes) for k, v in store.items()}
  row_bytes = sum(nbytes[k] for k in ("point", "friction", "mask", "orientation")) // (S * M)
  per_scene = M * row_bytes + U * 24
  out = {"scenes": S, "rows_per_scene": M, "orientations": U, "row_bytes": row_bytes,
         "array_bytes": nbytes, "array_bytes_total": sum(nbytes.values()),
         "projected_bytes": S * per_scene, "projected_bytes_per_scene": per_scene,
         "projected_bytes_trainval_100_scenes": 100 * per_scene,
         "bytes_in_use_before": before, "bytes_in_use_after": after}
  out["table_row_bytes"] = L.table_row_bytes(U, rasteriser=True)
  if isinstance(before, dict) and isinstance(after, dict):
    out["bytes_in_use_delta"] = after["bytes_in_use"] - before["bytes_in_use"]
  del store
  return out


def bench_memory(shapes: Shapes, deadline: float) -> dict:
  """Device memory of the train step and a GraspNet-scale label store, and the largest train
  batch that compiles and runs (doubling, an out-of-memory error ends the search)."""
  import jax

  from graspjax.avn import trainer as train

  dev = jax.devices()[0]
  cfg = _train_config(shapes, shapes.memory_batch)
  before = _memory_stats(dev)
  compiled, state, batch, rng, compile_s, _ = _compiled_step(cfg)
  loaded = _memory_stats(dev)
  med, _ = _time_steps(compiled, state, batch, rng, 1)
  env = ("XLA_PYTHON_CLIENT_PREALLOCATE", "XLA_PYTHON_CLIENT_MEM_FRACTION",
         "XLA_PYTHON_CLIENT_ALLOCATOR")
  out = {"platform": dev.platform, "device_kind": dev.device_kind,
         "allocator_env": {k: os.environ.get(k) for k in env},
         "train_step": {"batch": shapes.memory_batch, "compile_s": compile_s, "step_s": med,
                        "xla_memory_analysis": _memory_analysis(compiled),
                        "memory_stats_before": before, "memory_stats_with_state_and_batch": loaded,
                        "memory_stats_after_steps": _memory_stats(dev),
                        "note": "peak_bytes_in_use is the process's peak so far (earlier sections "
                                "included); the XLA analysis is this program's own"}}
  del compiled, state, batch
  gc.collect()
  out["label_store"] = _label_store_bytes(shapes, dev)
  gc.collect()
  tries, largest, last_s, b = {}, None, 0.0, shapes.max_batch_start
  template = None
  while b <= shapes.max_batch_cap:
    if not shapes.smoke and time.perf_counter() + max(30.0, 1.5 * last_s) > deadline:
      tries[str(b)] = "skipped: time budget"
      break
    t = time.perf_counter()
    try:
      cfg = _train_config(shapes, b)
      if template is None:  # random-source rows, tiled to each batch (cheaper than drawing them)
        template = jax.device_get(next(train.random_iterator(cfg, train.make_mesh(cfg))))
      reps = -(-b // shapes.max_batch_start)
      fed = {k: np.concatenate([v] * reps)[:b] for k, v in template.items()}
      compiled, state, fed, rng, compile_s, _ = _compiled_step(cfg, fed)
      med, _ = _time_steps(compiled, state, fed, rng, 1)
      tries[str(b)] = {"compile_s": compile_s, "step_s": med, "images_per_s": b / med,
                       "xla_memory_analysis": _memory_analysis(compiled),
                       "memory_stats": _memory_stats(dev)}
      largest = b
      del compiled, state
    except Exception as e:  # out of memory ends the search; anything else is an error
      if not _is_oom(e):
        raise
      tries[str(b)] = f"out of memory: {str(e).strip().splitlines()[0][:300]}"
      break
    finally:
      fed = None
      gc.collect()
    last_s = time.perf_counter() - t
    b *= 2
  out["largest_batch"] = {"start": shapes.max_batch_start, "cap": shapes.max_batch_cap,
                          "largest_that_ran": largest, "tries": tries,
                          "reached_cap": largest is not None and 2 * largest > shapes.max_batch_cap}
  return out


# ---------------------------------------------------------------------------- driver


SECTIONS = ("fas", "realsense", "detector", "train", "labels", "augment", "store_feed", "scaling",
            "evaluator", "dump", "memory")
"""Every section, in the default order (the module docstring)."""


def _enable_compile_cache() -> str:
  """Turn on JAX's persistent compilation cache in a fresh temp folder (unless a cache folder
  is set already), so a program compiled twice in the run compiles once; says which."""
  import jax

  if jax.config.jax_compilation_cache_dir:
    return "the cache folder set before the run (jax_compilation_cache_dir)"
  jax.config.update("jax_compilation_cache_dir", tempfile.mkdtemp(prefix="device_jit_cache_"))
  return "a fresh temp folder for this run"


def run(shapes: Shapes, out_path: str, budget_s: float, sections) -> dict:
  """Run the ``sections`` (names of the module docstring) and write the JSON after each."""
  import jax

  start = time.perf_counter()
  deadline = start + budget_s
  dev = jax.devices()[0]
  result = {"benchmark": "device", "smoke": shapes.smoke, "device": f"{dev.platform}:{dev.device_kind}",
            "device_count": jax.device_count(), "host": platform.node(), "cpu_count": os.cpu_count(),
            "jax": jax.__version__, "python": platform.python_version(), "budget_s": budget_s,
            "shapes": dataclasses.asdict(shapes), "uptime_at_start": _uptime(), "sections": {}}

  def write():
    if out_path:
      from graspjax.io import atomic_write_text

      atomic_write_text(out_path, json.dumps(result, indent=2) + "\n")

  cache = _enable_compile_cache()
  result["compilation_cache"] = cache
  # rough share of the budget each section needs before it starts (s, at paper scale; guesses
  # until measured on an accelerator: compiles of the ResNet-50 train step dominate)
  need = {"fas": 20, "realsense": 20, "detector": 90, "train": 90, "labels": 30, "augment": 60,
          "store_feed": 90,
          "scaling": 20 + 45 * (len(_device_counts(jax.device_count(),
                                                   shapes.scaling_max_devices)) - 1),
          "evaluator": 60, "dump": 60, "memory": 60}
  step16 = None
  for name in sections:
    left = deadline - time.perf_counter()
    if not shapes.smoke and left < need.get(name, 0):
      result["sections"][name] = {"skipped": f"time budget: {left:.0f} s left, needs ~{need[name]} s"}
      write()
      continue
    t = time.perf_counter()
    try:
      if name == "fas":
        rec = bench_fas(shapes)
      elif name == "realsense":
        rec = bench_fas(shapes, camera="realsense")
        kinect = result["sections"].get("fas", {}).get("ms_per_image")
        if kinect:
          rec["ms_per_image_over_kinect"] = rec["ms_per_image"] / kinect
      elif name == "detector":
        rec = bench_detector(shapes, deadline)
      elif name == "train":
        rec = bench_train(shapes, deadline)
        first = rec["batches"].get(str(shapes.label_batch))
        step16 = first.get("step_s_median") if isinstance(first, dict) else None
      elif name == "labels":
        rec = bench_labels(shapes, deadline - 60 if not shapes.smoke else deadline, step16)
      elif name == "augment":
        rec = bench_augment(shapes)
      elif name == "store_feed":
        rec = bench_store_feed(shapes)
      elif name == "scaling":
        rec = bench_scaling(shapes, deadline)
      elif name == "evaluator":
        rec = bench_evaluator(shapes)
      elif name == "dump":
        rec = bench_dump(shapes)
      elif name == "memory":
        rec = bench_memory(shapes, deadline)
      else:
        raise ValueError(f"unknown section {name!r}")
    except Exception as e:  # record and go on: one broken section must not lose the others
      rec = {"error": f"{type(e).__name__}: {e}", "traceback": traceback.format_exc()[-3000:]}
    rec["section_wall_s"] = time.perf_counter() - t
    result["sections"][name] = rec
    result["elapsed_s"] = time.perf_counter() - start
    write()
    print(f"[device] {name}: {rec['section_wall_s']:.1f} s", file=sys.stderr, flush=True)
  result["uptime_at_end"] = _uptime()
  result["elapsed_s"] = time.perf_counter() - start
  write()
  return result


def main(argv=None) -> int:
  ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
  ap.add_argument("--smoke", action="store_true", help="tiny shapes on the CPU (the test)")
  ap.add_argument("--out", default="", help="JSON file (rewritten after every section)")
  ap.add_argument("--budget-s", type=float, default=450.0,
                  help="stop starting sections after this many seconds (default 450: < 8 min)")
  ap.add_argument("--sections", default=",".join(SECTIONS),
                  help=f"comma-separated, run in this order (default {','.join(SECTIONS)})")
  ap.add_argument("--labels-in-step", action="store_true",
                  help="with --smoke: also time the train step with tables rasterised inside it")
  args = ap.parse_args(argv)
  if args.smoke:
    os.environ.setdefault("JAX_PLATFORMS", "cpu")
  shapes = SMOKE if args.smoke else Shapes()
  if args.labels_in_step:
    shapes = dataclasses.replace(shapes, labels_in_step=True)
  sections = [s for s in args.sections.split(",") if s]
  unknown = [s for s in sections if s not in SECTIONS]
  if unknown:
    ap.error(f"--sections: unknown {unknown}; expected names from {','.join(SECTIONS)}")
  result = run(shapes, args.out, args.budget_s, sections)
  errors = {k: v["error"] for k, v in result["sections"].items() if isinstance(v, dict) and "error" in v}
  print(json.dumps({"device": result["device"], "elapsed_s": round(result["elapsed_s"], 1),
                    "errors": errors}, indent=2))
  return 1 if errors else 0


if __name__ == "__main__":
  sys.exit(main())
