"""Every accelerator figure in one run (< 8 minutes on one GPU), written to one JSON file.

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
* ``evaluator``: seconds per 256-frame scene of graspjax's evaluator on a generated
  ``test``-preset dataset (data_tools, written to a temp folder; no external data):
  cold (first scene, compilation included) and warm (the other scene).

``--smoke`` runs every section on the CPU with tiny shapes (a tiny AVN, small frames,
few candidates, 2 evaluator frames on tests/official_fixture.py's scene); the test
tests/test_benchmarks_device.py runs it.
"""

from __future__ import annotations

import argparse
import dataclasses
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
  smoke: bool = False


SMOKE = Shapes(frame_hw=(90, 160), net_hw=(64, 96), encoder="tiny", width=8, decoder_widths=(16, 8),
               views=4, angles=2, dtype="float32", candidates=16, detector_batches=(1, 2),
               latency_reps=2, throughput_reps=2, train_batches=(2,), train_steps=2,
               label_objects=2, label_points=16, label_rows=10, label_batch=2, eval_frames=2,
               labels_in_step=False, smoke=True)


def _uptime() -> str:
  try:
    return subprocess.run(["uptime"], capture_output=True, text=True, timeout=5).stdout.strip()
  except (OSError, subprocess.SubprocessError):
    return " ".join(f"{x:.2f}" for x in os.getloadavg())


def _block(x):
  import jax

  return jax.block_until_ready(x)


def _frame(shapes: Shapes, seed: int = 0):
  from fas import kinect_K
  from test_fas_scenes import synthetic_frame

  depth, K, _ = synthetic_frame(seed, shapes.frame_hw, kinect_K(shapes.frame_hw))
  return depth, K


# ------------------------------------------------------------------------- sections


def bench_fas(shapes: Shapes) -> dict:
  """Jitted FAS, ms per image at the frame size."""
  import jax
  import jax.numpy as jnp

  from fas import scaled_fas_config
  from graspjax.search import fas
  from test_fas_scenes import random_candidates

  depth, K = _frame(shapes)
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
  return {"frame_hw": list(shapes.frame_hw), "candidates": shapes.candidates,
          "grid": [len(cfg.widths), len(cfg.deltas)], "window": cfg.window, "max_points": cfg.max_points,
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


def _train_config(shapes: Shapes, batch: int):
  from graspjax import config as config_lib

  if shapes.smoke:
    over = ["source=random", "progress=false", f"data.batch_size={batch}", "mesh_shape=[1]",
            f"data.image_wh=[{shapes.net_hw[1]},{shapes.net_hw[0]}]",
            f"labels.grid=[{shapes.net_hw[0] // 4},{shapes.net_hw[1] // 4}]",
            f"model.width={shapes.width}", f"model.decoder_widths={list(shapes.decoder_widths)}",
            f"model.num_views={shapes.views}", f"model.num_angles={shapes.angles}",
            f"labels.num_views={shapes.views}", f"labels.num_angles={shapes.angles}"]
    return config_lib.load_config(REPO / "experiments/configs/train_tiny.py", over)
  return config_lib.load_config(
    REPO / "experiments/configs/train_graspnet.py",
    ["source=random", "progress=false", f"data.batch_size={batch}", f"model.dtype={shapes.dtype}",
     "init_from=", "mesh_shape=[1]", "data.labels=device"])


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


def bench_evaluator(shapes: Shapes) -> dict:
  """graspjax's evaluator, seconds per scene, cold and warm (a different scene)."""
  import evaluate as eval_bench
  from graspjax.data.graspnet import GraspNetDataset
  from graspjax.evaluation import evaluator as ev

  tmp = Path(tempfile.mkdtemp(prefix="device_eval_"))
  t = time.perf_counter()
  if shapes.smoke:
    from official_fixture import write_official_fixture

    root = write_official_fixture(tmp / "data", scene_ids=(100, 101), cameras=("kinect",), num_frames=1)
    camera, scenes, source = "kinect", [100, 101], "tests/official_fixture.py"
  else:
    from data_tools.make_dataset import make_dataset
    from data_tools.presets import get_preset

    root = tmp / "data"
    make_dataset(root, get_preset("test"), seed=0, workers=os.cpu_count() or 1, progress=False)
    camera, source = "realsense", "data_tools preset 'test' (generated)"
    scenes = sorted(int(p.name.split("_")[1]) for p in (root / "scenes").iterdir())[:2]
  gen_s = time.perf_counter() - t
  dataset = GraspNetDataset(root, camera)
  frames = list(range(shapes.eval_frames))
  dump = tmp / "dump"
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


# ---------------------------------------------------------------------------- driver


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

  # rough share of the budget each section needs before it starts (s, at paper scale)
  need = {"fas": 20, "detector": 90, "train": 90, "labels": 30, "evaluator": 60}
  step16 = None
  for name in sections:
    left = deadline - time.perf_counter()
    if not shapes.smoke and left < need[name]:
      result["sections"][name] = {"skipped": f"time budget: {left:.0f} s left, needs ~{need[name]} s"}
      write()
      continue
    t = time.perf_counter()
    try:
      if name == "fas":
        rec = bench_fas(shapes)
      elif name == "detector":
        rec = bench_detector(shapes, deadline)
      elif name == "train":
        rec = bench_train(shapes, deadline)
        first = rec["batches"].get(str(shapes.label_batch))
        step16 = first.get("step_s_median") if isinstance(first, dict) else None
      elif name == "labels":
        rec = bench_labels(shapes, deadline - 60 if not shapes.smoke else deadline, step16)
      elif name == "evaluator":
        rec = bench_evaluator(shapes)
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
  ap.add_argument("--sections", default="fas,detector,train,labels,evaluator")
  ap.add_argument("--labels-in-step", action="store_true",
                  help="with --smoke: also time the train step with tables rasterised inside it")
  args = ap.parse_args(argv)
  if args.smoke:
    os.environ.setdefault("JAX_PLATFORMS", "cpu")
  shapes = SMOKE if args.smoke else Shapes()
  if args.labels_in_step:
    shapes = dataclasses.replace(shapes, labels_in_step=True)
  sections = [s for s in args.sections.split(",") if s]
  result = run(shapes, args.out, args.budget_s, sections)
  errors = {k: v["error"] for k, v in result["sections"].items() if isinstance(v, dict) and "error" in v}
  print(json.dumps({"device": result["device"], "elapsed_s": round(result["elapsed_s"], 1),
                    "errors": errors}, indent=2))
  return 1 if errors else 0


if __name__ == "__main__":
  sys.exit(main())
