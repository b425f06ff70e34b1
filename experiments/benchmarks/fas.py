"""Benchmark: vmapped FAS vs the brute-force full-cloud reference, same run, same frame.

Prints one JSON object: per image, 1,000 candidates x 10 widths x 5 deltas (the default
FASConfig), the jitted FAS (compiled; median of --reps runs) against the numpy brute
force over the full point cloud (tests/test_fas_scenes.py, the test oracle), their
ratio, the agreement between the two, the fraction of candidates covered by their
window, the load average and the device. ``--also WINDOW:MAX_POINTS`` (repeatable)
times other window / buffer sizes against the same reference; all configurations are
timed round-robin, half of the runs before and half after the reference, so that load
swings on a shared machine hit them alike. With --detector also the
end-to-end detector (AVN at the paper's configuration + FAS + NMS) in frames per second
for batch 1 and --batch (meant for an accelerator).

Usage: .venv/bin/python experiments/benchmarks/fas.py [--candidates 1000] [--hw 288,384]

Comparator mode, ``--compare [--sizes 360x640,720x1280] [--candidates 200] [--reps 3]``:
per image size, one synthetic tabletop frame (tests/test_fas_scenes.py's ray-cast
frame, GraspNet Kinect intrinsics scaled to the size) and the same random candidates for
every method, timed interleaved (A, B, C, D, A, B, C, D, ...): (A) jitted
graspjax.search.fas.fas; (B) the same algorithm in vectorised numpy
(experiments/benchmarks/fas_numpy.py); (C) the authors' released search as it ships
(experiments/benchmarks/released_fas.py: workspace cloud, 5 mm voxels, width 0.10 m x 3
camera-z shifts, density rule) and (D) the same at the paper's 10 x 5 grid. Agreement:
B equals A field by field; the released code path set to graspjax's predicate
(``released_fas.exact_predicate``, not timed) equals A on every covered candidate; the
fraction of candidates each accepts. Prints JSON (and writes it with ``--out``).

Second mode, candidate sources under the metric: ``--score-dumps DATASET --camera C
--scene S [--frames N] NAME=DUMP ...`` scores each dump folder (written by ``graspjax dump --source
gt|random ...``) of one scene with graspjax's evaluator and with graspnetAPI itself (its
separate environment, ``$GRASPNETAPI_PYTHON`` or ``~/.cache/graspnetapi-venv``), and
prints AP / AP0.8 / AP0.4 (percent) of both per dump as JSON.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "tests"))
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "experiments" / "benchmarks"))


def _median_time(fn, reps):
  ts = []
  for _ in range(reps):
    t = time.perf_counter()
    fn()
    ts.append(time.perf_counter() - t)
  return float(np.median(ts)), [round(x, 4) for x in ts]


GNAPI_SCRIPT = """
import json, sys, warnings, logging
import numpy as np
warnings.filterwarnings('ignore'); logging.disable(logging.WARNING)
from graspnetAPI import GraspNet, GraspNetEval
root, camera, scene, dump, frames = sys.argv[1], sys.argv[2], int(sys.argv[3]), sys.argv[4], int(sys.argv[5])
ge = GraspNetEval.__new__(GraspNetEval)  # its __init__ insists on all 90 test scenes
GraspNet.__init__(ge, root, camera, split='custom', sceneIds=[scene])
acc = np.asarray(ge.eval_scene(scene, dump))[:frames]  # frames are scored independently
print(json.dumps(dict(AP=float(100 * acc.mean()), AP08=float(100 * acc[:, :, 3].mean()),
                      AP04=float(100 * acc[:, :, 1].mean()))))
"""


def score_dumps(dataset, camera, scene, named_dumps, frames=256):
  """AP of each dump under graspjax's evaluator and graspnetAPI (subprocesses), over
  frames ``0..frames-1`` (graspnetAPI needs all 256 files: the rest are filled with
  the empty-image placeholder in a copy, and only the first ``frames`` are averaged)."""
  import subprocess
  import tempfile

  py = os.environ.get("GRASPNETAPI_PYTHON") or str(Path.home() / ".cache/graspnetapi-venv/bin/python")
  out = {"dataset": str(dataset), "camera": camera, "scene": scene, "dumps": {}}
  for item in named_dumps:
    name, _, dump = item.partition("=")
    rec = {"dump": dump, "frames": frames}
    with tempfile.TemporaryDirectory() as tmp:
      t = time.perf_counter()
      subprocess.run([sys.executable, "-m", "graspjax", "evaluate", "--dataset", str(dataset), "--dump", dump,
                      "--camera", camera, "--scenes", str(scene), "--out", tmp, "--quiet",
                      "--frames", str(frames)],
                     check=True, capture_output=True, text=True)
      summary = json.loads((Path(tmp) / "summary.json").read_text())
      rec["graspjax_s"] = round(time.perf_counter() - t, 1)
      rec["graspjax"] = {k: summary[k] for k in summary if k.startswith("AP")} if "AP" in summary else summary
    import shutil

    from graspjax import grasps as grasps_lib

    with tempfile.TemporaryDirectory() as full:
      for f in range(256):
        src = grasps_lib.dump_path(dump, scene, camera, f)
        dst = grasps_lib.dump_path(full, scene, camera, f)
        if f < frames:
          dst.parent.mkdir(parents=True, exist_ok=True)
          shutil.copy(src, dst)
        else:
          grasps_lib.write_dump(dst, np.zeros((0, 17), np.float32))
      t = time.perf_counter()
      res = subprocess.run([py, "-c", GNAPI_SCRIPT, str(dataset), camera, str(scene), full, str(frames)],
                           check=True, capture_output=True, text=True, env={**os.environ, "PYTHONPATH": ""})
      rec["graspnetapi"] = json.loads(res.stdout[res.stdout.rindex("{"):].strip())  # after its progress lines
      rec["graspnetapi_s"] = round(time.perf_counter() - t, 1)
    out["dumps"][name] = rec
  return out


KINECT_1280x720 = (631.55, 631.21, 638.43, 366.50)  # docs/graspnet.md: fx, fy, cx, cy


def kinect_K(hw):
  """GraspNet's Kinect intrinsics scaled from 1280x720 to ``hw = (H, W)`` (pixel-centre
  convention of a resize)."""
  from graspjax import geometry

  h, w = hw
  sx, sy = w / 1280, h / 720
  fx, fy, cx, cy = KINECT_1280x720
  return np.asarray(geometry.intrinsics_matrix(fx * sx, fy * sy, (cx + 0.5) * sx - 0.5,
                                               (cy + 0.5) * sy - 0.5), np.float32)


def scaled_fas_config(K):
  """The default FASConfig with the window and buffer scaled to K's focal length, as
  ``graspjax dump`` sizes them for full-resolution frames (:func:`graspjax.search.fas.scale_to_focal`:
  the default 112 px / 3,072 points are sizes at 252 px; a window grows with f and the
  points of the search volume with f^2, rounded up to 16 px and 1,024 rows)."""
  from graspjax.search import fas

  return fas.scale_to_focal(fas.FASConfig(), K)


def compare(sizes, n_candidates, reps, seed, skip_paper_grid=False):
  """The comparator run (see the module docstring); returns a JSON-able dict."""
  import subprocess

  import jax
  import jax.numpy as jnp

  import fas_numpy
  import released_fas as rf
  from graspjax.search import fas
  from test_fas_scenes import random_candidates, synthetic_frame

  dev = jax.devices()[0]
  out = {"benchmark": "fas_compare", "device": f"{dev.platform}:{dev.device_kind}",
         "host": platform.node(), "cpu_count": os.cpu_count(), "jax": jax.__version__,
         "numpy": np.__version__, "candidates_per_image": n_candidates, "reps": reps,
         "frame": "tests/test_fas_scenes.synthetic_frame (ray-cast tabletop, noise, holes, "
                  "edge dropouts), GraspNet Kinect K scaled to the size",
         "sizes": {}}
  fn = jax.jit(fas.fas, static_argnames="config")
  for hw in sizes:
    h, w = hw
    rec = {"uptime_at_start": subprocess.run(["uptime"], capture_output=True, text=True).stdout.strip()}
    depth, K, info = synthetic_frame(seed, hw, kinect_K(hw))
    pts, rot, _ = random_candidates(depth, K, n_candidates, seed=seed + 1, grid_hw=(72, 96))
    cfg = scaled_fas_config(K)
    up = np.asarray(info["up"], np.float64)
    ex = np.array([1.0, 0.0, 0.0])
    table_axes = np.stack([ex, np.cross(up, ex), up], 1)
    shipped, paper = rf.SHIPPED, rf.paper_grid()
    rec.update({"image_hw": [h, w], "fx_px": round(float(K[0, 0]), 2),
                "valid_pixels": int((depth > 0).sum()), "fas_window": cfg.window,
                "fas_max_points": cfg.max_points})
    args_j = tuple(jnp.asarray(a) for a in (depth, K, pts, rot))
    t = time.perf_counter()
    ours = jax.tree.map(np.asarray, jax.block_until_ready(fn(*args_j, config=cfg)))
    rec["jit_first_call_s"] = round(time.perf_counter() - t, 2)

    def run_numpy():
      return fas_numpy.fas_numpy(depth, K, pts, rot, cfg)

    def run_released(search):
      cloud = rf.workspace_cloud(depth, K, info["c0"], table_axes)  # per frame, as shipped
      return rf.released_search(cloud, pts, rot, search)

    methods = {"A_graspjax_jit": lambda: jax.block_until_ready(fn(*args_j, config=cfg)),
               "B_numpy_same_algorithm": run_numpy,
               "C_released_shipped_1x3": lambda: run_released(shipped)}
    if not skip_paper_grid:
      methods["D_released_paper_grid_10x5"] = lambda: run_released(paper)
    runs = {k: [] for k in methods}
    results = {}
    for _ in range(reps):  # interleaved: A B C D A B C D ...
      for name, f in methods.items():
        t = time.perf_counter()
        results[name] = f()
        runs[name].append(time.perf_counter() - t)
    med = {k: float(np.median(v)) for k, v in runs.items()}
    rec["ms_per_image"] = {k: round(1000 * v, 1) for k, v in med.items()}
    rec["runs_s"] = {k: [round(x, 3) for x in v] for k, v in runs.items()}
    a = med["A_graspjax_jit"]
    rec["ratio_to_A"] = {k: round(v / a, 1) for k, v in med.items() if k != "A_graspjax_jit"}
    # agreement
    b = results["B_numpy_same_algorithm"]
    rec["B_equals_A"] = {k: float(np.mean(np.all((np.asarray(getattr(ours, k)) == b[k]).reshape(len(pts), -1), 1)))
                         for k in ("valid", "width", "delta", "translation", "covered")}
    exact = rf.released_search_cropped(rf.depth_cloud(depth, K), pts, rot, rf.exact_predicate(cfg))
    cov = ours.covered
    same = ((ours.valid == exact["valid"]) & (ours.width == exact["width"].astype(np.float32))
            & (ours.delta == exact["delta"].astype(np.float32)))
    rec["released_code_at_graspjax_predicate_equals_A_on_covered"] = float(same[cov].mean())
    rec["A_covered_fraction"] = float(cov.mean())
    accept = {"A_graspjax (paper grid, approach shifts, exact boxes, frame depth)": float(ours.valid.mean()),
              "C_released_shipped": float(results["C_released_shipped_1x3"]["valid"].mean())}
    if "D_released_paper_grid_10x5" in results:
      accept["D_released_paper_grid"] = float(results["D_released_paper_grid_10x5"]["valid"].mean())
    rec["accepted_fraction"] = accept
    c_valid = results["C_released_shipped_1x3"]["valid"]
    rec["A_and_C_both_accept"] = float((ours.valid & c_valid).mean())
    rec["released_cloud_points_after_voxels"] = int(results["C_released_shipped_1x3"]["cloud_points"])
    rec["uptime_at_end"] = subprocess.run(["uptime"], capture_output=True, text=True).stdout.strip()
    out["sizes"][f"{w}x{h}"] = rec
    print(json.dumps({f"{w}x{h}": rec["ms_per_image"]}), file=sys.stderr, flush=True)
  return out


def main(argv=None):
  if argv is None and "--score-dumps" in sys.argv:
    ap = argparse.ArgumentParser()
    ap.add_argument("--score-dumps", required=True, metavar="DATASET")
    ap.add_argument("--camera", required=True)
    ap.add_argument("--scene", type=int, required=True)
    ap.add_argument("--frames", type=int, default=256)
    ap.add_argument("dumps", nargs="+", metavar="NAME=DUMP")
    a = ap.parse_args()
    print(json.dumps(score_dumps(a.score_dumps, a.camera, a.scene, a.dumps, a.frames), indent=2))
    return
  if argv is None and "--compare" in sys.argv:
    ap = argparse.ArgumentParser()
    ap.add_argument("--compare", action="store_true")
    ap.add_argument("--sizes", default="360x640,720x1280", help="HxW,HxW")
    ap.add_argument("--candidates", type=int, default=200)
    ap.add_argument("--reps", type=int, default=3)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--skip-paper-grid", action="store_true")
    ap.add_argument("--out", default="")
    a = ap.parse_args()
    sizes = [tuple(int(x) for x in sz.split("x")) for sz in a.sizes.split(",")]
    text = json.dumps(compare(sizes, a.candidates, a.reps, a.seed, a.skip_paper_grid), indent=2)
    print(text)
    if a.out:
      from graspjax.io import atomic_write_text

      atomic_write_text(a.out, text + "\n")
    return
  ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
  ap.add_argument("--candidates", type=int, default=1000)
  ap.add_argument("--hw", default="288,384", help="image H,W (the paper's network input)")
  ap.add_argument("--focal", type=float, default=252.0,
                  help="fx = fy in pixels (a 1280x720 Kinect frame centre-cropped to 4:3 and "
                  "resized to 384x288 has ~252)")
  ap.add_argument("--min-depth", type=float, default=0.0,
                  help="size the window to cover every candidate beyond this depth (m; 0: the "
                  "FASConfig default window)")
  ap.add_argument("--window", type=int, default=0, help="FASConfig.window (0: the default or --min-depth's)")
  ap.add_argument("--max-points", type=int, default=-1, help="FASConfig.max_points (-1: the default)")
  ap.add_argument("--also", action="append", default=[], metavar="WINDOW:MAX_POINTS",
                  help="also time FAS with this window / max_points against the same reference "
                  "run (repeatable)")
  ap.add_argument("--reps", type=int, default=5)
  ap.add_argument("--reference-candidates", type=int, default=0,
                  help="candidates timed with the brute force (0: all); its time is scaled to all")
  ap.add_argument("--seed", type=int, default=0)
  ap.add_argument("--detector", action="store_true", help="also time AVN + FAS + NMS end to end")
  ap.add_argument("--batch", type=int, default=16, help="large batch of the detector timing")
  args = ap.parse_args(argv)

  import jax
  import jax.numpy as jnp

  from graspjax.search import fas
  from test_fas_scenes import brute_force_fas, default_K, random_candidates, synthetic_frame

  h, w = (int(x) for x in args.hw.split(","))
  K = default_K((h, w), args.focal)
  depth, K, _ = synthetic_frame(args.seed, (h, w), K)
  grid = (h // 4, w // 4)
  pts, rot, _ = random_candidates(depth, K, args.candidates, seed=args.seed + 1, grid_hw=grid)
  base = fas.FASConfig()
  window = fas.required_window(base, K, (h, w), args.min_depth) if args.min_depth > 0 else base.window
  window = args.window or window
  cfg = fas.FASConfig(window=window, max_points=base.max_points if args.max_points < 0 else args.max_points)
  dev = jax.devices()[0]
  out = {
    "benchmark": "fas", "device": f"{dev.platform}:{dev.device_kind}", "host": platform.node(),
    "cpu_count": os.cpu_count(), "jax": jax.__version__,
    "image_hw": [h, w], "focal_px": args.focal, "valid_pixels": int((depth > 0).sum()),
    "candidates": args.candidates, "widths": len(cfg.widths), "deltas": len(cfg.deltas),
    "window": window, "window_min_depth_m": args.min_depth, "max_points": cfg.max_points,
    "method": cfg.method,
  }
  out["loadavg_1_5_15_at_start"] = [round(x, 2) for x in os.getloadavg()]
  args_j = tuple(jnp.asarray(a) for a in (depth, K, pts, rot))
  fn = jax.jit(fas.fas, static_argnames="config")
  configs = {"default": cfg}
  for spec in args.also:  # other window / buffer sizes: same frame, same reference
    win_s, _, mp_s = spec.partition(":")
    configs[spec] = fas.FASConfig(window=int(win_s), max_points=int(mp_s or cfg.max_points))
  results, runs = {}, {name: [] for name in configs}
  for name, c in configs.items():
    t = time.perf_counter()
    results[name] = jax.tree.map(np.asarray, jax.block_until_ready(fn(*args_j, config=c)))
    if name == "default":
      out["fas_first_call_s"] = round(time.perf_counter() - t, 3)
  n_ref = args.reference_candidates or args.candidates

  def time_round():  # every config once, interleaved, so load swings hit them alike
    for name, c in configs.items():
      t = time.perf_counter()
      jax.block_until_ready(fn(*args_j, config=c))
      runs[name].append(time.perf_counter() - t)

  for _ in range((args.reps + 1) // 2):
    time_round()
  t = time.perf_counter()
  valid, width, delta = brute_force_fas(depth, K, pts[:n_ref], rot[:n_ref], cfg)
  ref = (time.perf_counter() - t) * args.candidates / n_ref
  for _ in range(args.reps // 2):
    time_round()
  out["reference_candidates_timed"] = n_ref
  out["reference_s"] = round(ref, 3)
  out["valid_fraction"] = round(float(valid.mean()), 4)

  def summary(name):
    res = results[name]
    fast = float(np.median(runs[name]))
    cov = res.covered[:n_ref]
    return {
      "fas_s": round(fast, 5), "fas_runs_s": [round(x, 4) for x in runs[name]],
      "speedup": round(ref / fast, 1),
      "covered_fraction": round(float(cov.mean()), 4),  # of the reference's candidates
      "covered_fraction_all": round(float(res.covered.mean()), 4),
      "agreement_on_covered": float(np.mean(
        (res.valid[:n_ref] == valid)[cov] & (res.width[:n_ref] == width.astype(np.float32))[cov]
        & (res.delta[:n_ref] == delta.astype(np.float32))[cov])),
      "fas_valid_fraction": round(float(res.valid.mean()), 4),
    }

  out.update(summary("default"))
  out["also"] = {name: {"window": c.window, "max_points": c.max_points, **summary(name)}
                 for name, c in configs.items() if name != "default"}
  out["loadavg_1_5_15_at_end"] = [round(x, 2) for x in os.getloadavg()]

  if args.detector:
    out["detector"] = detector_fps(args, depth, K)
  print(json.dumps(out, indent=2))


def detector_fps(args, depth, K):
  """AVN (ResNet-50, paper decoder, 60x6 classes, bf16 on accelerators) + FAS + NMS."""
  import jax
  import jax.numpy as jnp

  from graspjax.avn import network as avn
  from graspjax.search import detector

  h, w = depth.shape
  mcfg = avn.AVNConfig(dtype="bfloat16" if jax.default_backend() != "cpu" else "float32")
  variables = avn.init(jax.random.key(0), mcfg, (h, w))
  dcfg = detector.prepare_config(detector.DetectorConfig(window_min_depth=args.min_depth), K, (h, w))

  @jax.jit
  def step(rgb, depth, K):
    logits = avn.apply(variables, {"rgb": rgb}, mcfg, train=False)[0]
    g = detector.detect(depth, K, jax.nn.sigmoid(logits), dcfg)
    return g

  result = {"avn": "resnet50", "top_k": dcfg.top_k, "top_n": dcfg.top_n, "window": dcfg.fas.window}
  rng = np.random.default_rng(0)
  for b in (1, args.batch):
    rgb = jnp.asarray(rng.integers(0, 255, (b, h, w, 3), dtype=np.uint8))
    d = jnp.asarray(np.repeat(depth[None], b, 0))
    k = jnp.asarray(np.repeat(K[None], b, 0))
    jax.block_until_ready(step(rgb, d, k))
    sec, _ = _median_time(lambda: jax.block_until_ready(step(rgb, d, k)), args.reps)
    result[f"batch{b}_s"] = round(sec, 4)
    result[f"batch{b}_fps"] = round(b / sec, 2)
  return result


if __name__ == "__main__":
  main()
