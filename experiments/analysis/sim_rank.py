"""Does GraspNet AP rank methods as simulated execution does? sim-success@k beside AP.

For each method (a label, its dump folder and, optionally, its AP), runs
``graspjax simulate --top-k K`` in-process at each friction (graspjax.sim.run.simulate),
reads sim-success@k per image for each k <= K (graspjax.sim.success: successes among the
metric's k best scored grasps / k, bootstrap 95% interval over scenes x frames), and
reports Spearman's rho and Kendall's tau between the methods' AP and their sim-success@k,
as Markdown (OUT/sim_rank.md) and JSON (OUT/sim_rank.json).

AP comes from a `graspjax evaluate --out` folder or its summary.json, or a number, or
(when not given) is computed here with graspjax.evaluation.scoring.score_dump on the same
scenes and frames. An evaluate summary must cover the same scenes and frames.

  python -m experiments.analysis sim_rank --dataset data/synthetic_small --camera realsense --split test \
    --frames 16 --frame-stride 16 --top-k 10 --k 1,5,10 --friction 0.4,0.8 --out runs/sim_rank \
    --method 'AVN(RGB)+FAS' DUMP_AVN EVAL_AVN --method 'Random+FAS' DUMP_RANDOM EVAL_RANDOM ...

or, for every row of a study run by `graspjax sweep` (its results.json names each trial's
dump and evaluate stages; the frames are the ones its evaluations scored; ``--study`` repeats
for sweeps scored on the same frames):

  python -m experiments.analysis sim_rank --dataset data/synthetic_small --camera realsense --split test \
    --study runs/main_small --top-k 10 --out runs/sim_rank_small

``--where LABEL=VALUE`` (repeatable) keeps only the study trials with that label, e.g.
``--where seed=0``. Each method's simulations live in OUT under a folder named by a digest
of its dump folder's path; those already there (same dump, settings, scenes and frames)
are reused, so a rerun with one more --method or --study simulates only what is new.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[2]
if str(REPO) not in sys.path:
  sys.path.insert(0, str(REPO))


def parse_floats(text: str, what: str) -> list[float]:
  try:
    values = [float(x) for x in text.split(",") if x.strip()]
  except ValueError:
    raise SystemExit(f"{what}: expected comma-separated numbers, got {text!r}") from None
  if not values or any(not v > 0 for v in values):
    raise SystemExit(f"{what}: expected positive numbers, got {text!r}")
  return values


def read_ap(source: str, scenes, frames) -> dict:
  """``{"AP", "AP0.8", "AP0.4"}`` (percent) from a number or an evaluate summary."""
  try:
    return {"AP": float(source), "AP0.8": None, "AP0.4": None, "source": "given"}
  except ValueError:
    pass
  path = Path(source)
  if path.is_dir():
    path = path / "summary.json"
  if not path.is_file():
    raise SystemExit(f"AP source {source}: neither a number nor an evaluate summary.json")
  s = json.loads(path.read_text())
  if [int(x) for x in s["scenes"]] != list(scenes):
    raise SystemExit(f"{path}: scores scenes {s['scenes']}, the simulation {list(scenes)}")
  for split in s.get("per_image", {}).values():
    if [int(f) for f in split["frames"]] != list(frames):
      raise SystemExit(f"{path}: scores frames {split['frames']}, the simulation {list(frames)}")
  return {"AP": float(s["AP"]), "AP0.8": float(s["AP0.8"]), "AP0.4": float(s["AP0.4"]),
          "source": str(path)}


def study_methods(study, camera: str, where=(), stages=None) -> list[tuple[str, Path, str]]:
  """``(label, dump folder, evaluate summary)`` of each trial of a sweep's results.json on
  ``camera`` (label: the trial's other labels, e.g. its method) whose labels match every
  ``(label, value)`` of ``where``; the stages are read from ``stages`` (default
  STUDY/stages, the sweep's own store)."""
  study = Path(study)
  store = Path(stages) if stages else study / "stages"
  path = study / "results.json"
  if not path.is_file():
    raise SystemExit(f"--study {study}: no results.json (expected a graspjax sweep output)")
  out = []
  for t in json.loads(path.read_text())["trials"]:
    labels = dict(t.get("labels", {}))
    if labels.pop("camera", camera) != camera:
      continue
    if any(str(t.get("labels", {}).get(k)) != v for k, v in where):
      continue
    stages = t.get("stages", [])
    dump = [x for x in stages if x.startswith("dump-")]
    ev = [x for x in stages if x.startswith("evaluate-")]
    if len(dump) != 1 or len(ev) != 1:
      raise SystemExit(f"{path}: trial {t['trial']} has stages {stages}, expected one dump and "
                       "one evaluate")
    label = ", ".join(str(v) for v in labels.values()) or t["trial"]
    if not (store / dump[0]).is_dir():
      raise SystemExit(f"{store / dump[0]} does not exist: pass the sweep's --stages store")
    out.append((label, store / dump[0] / "dump", str(store / ev[0] / "out" / "summary.json")))
  if not out:
    raise SystemExit(f"{path}: no trials on camera {camera}"
                     + (f" with {', '.join(f'{k}={v}' for k, v in where)}" if where else ""))
  return out


def summary_frames(summary_path: str) -> list[int]:
  s = json.loads(Path(summary_path).read_text())
  frames = {tuple(split["frames"]) for split in s.get("per_image", {}).values()}
  if len(frames) != 1:
    raise SystemExit(f"{summary_path}: cannot read which frames it scored (per_image)")
  return [int(f) for f in frames.pop()]


def compute_ap(dataset, dump, scenes, frames, out) -> dict:
  from graspjax.evaluation import scoring

  stride = frames[1] - frames[0] if len(frames) > 1 else 1
  if frames != [frames[0] + stride * i for i in range(len(frames))] or frames[0] != 0:
    raise SystemExit(f"frames {frames}: AP can be computed here only for 0, S, 2S, ... (give "
                     "an evaluate summary instead)")
  s = scoring.score_dump(dataset, dump, scenes, len(frames), stride, out=out, progress=False)
  return {"AP": float(s["AP"]), "AP0.8": float(s["AP0.8"]), "AP0.4": float(s["AP0.4"]),
          "source": str(out)}


def simulated(dataset, dump, scenes, frames, friction, top_k, out, engine, overrides) -> dict:
  """The simulate summary of ``dump`` at ``friction`` (reused when OUT holds a run with
  the same settings)."""
  import dataclasses

  from graspjax import config as config_lib
  from graspjax.sim import run as sim_run
  from graspjax.sim import scene as scene_lib

  cfg = config_lib.apply_overrides(scene_lib.SimConfig(friction=friction), overrides)
  summary_path = Path(out) / "summary.json"
  if summary_path.is_file():
    old = json.loads(summary_path.read_text())
    if (old.get("config") == json.loads(json.dumps(dataclasses.asdict(cfg)))
        and old.get("top_k") == top_k and old.get("scenes") == list(scenes)
        and old.get("frames") == list(frames) and old.get("camera") == dataset.camera
        and "success_at_k" in old):
      print(f"  reusing {summary_path}", flush=True)
      return {**old, "reused": True}
  return sim_run.simulate(dataset, dump, scenes, frames, cfg, top_k, out, progress=False,
                          engine=engine)


def method_slug(dump) -> str:
  """The OUT sub-folder of a method's simulations: a digest of its dump folder's absolute
  path, so reuse follows the dump, not the method's position on the command line."""
  return "m" + hashlib.sha1(str(Path(dump).resolve()).encode()).hexdigest()[:12]


def correlation(x, y) -> tuple[float | None, float | None]:
  """(Spearman rho, Kendall tau-b) of two sequences; None where undefined (n < 3, or a
  constant sequence)."""
  from scipy import stats

  x, y = np.asarray(x, np.float64), np.asarray(y, np.float64)
  if len(x) < 3 or np.ptp(x) == 0 or np.ptp(y) == 0:
    return None, None
  rho = stats.spearmanr(x, y).statistic
  tau = stats.kendalltau(x, y).statistic
  return (None if math.isnan(rho) else float(rho)), (None if math.isnan(tau) else float(tau))


def fmt(v, digits=1) -> str:
  return "n/a" if v is None else f"{v:.{digits}f}"


def markdown(report: dict) -> str:
  ks, frictions = report["k"], report["frictions"]
  cols = [(f, k) for f in frictions for k in ks]
  lines = []
  if report.get("note"):
    lines += [f"**{report['note']}**", ""]
  lines += [f"{report['dataset']}, {report['camera']}, scenes {report['scenes']}, "
            f"{len(report['frames'])} frames each ({report['images']} images); simulate "
            f"--top-k {report['top_k']}; sim-success@k = successes among the metric's k best "
            "scored grasps / k (missing grasps fail), percent, [95% bootstrap interval over "
            "scenes x frames].", ""]
  head = "| method | AP | AP0.8 | AP0.4 | " + " | ".join(
    f"sim@{k} (mu {f:g})" for f, k in cols) + " |"
  lines += [head, "|---|---:|---:|---:|" + "---|" * len(cols)]
  for m in report["methods"]:
    cells = []
    for f, k in cols:
      r = m["sim"][f"{f:g}"][str(k)]
      cells.append(f"{r['success_at_k']:.1f} [{r['interval'][0]:.1f}, {r['interval'][1]:.1f}]")
    lines.append(f"| {m['label']} | {fmt(m['AP'])} | {fmt(m['AP0.8'])} | {fmt(m['AP0.4'])} | "
                 + " | ".join(cells) + " |")
  lines += ["", f"Rank correlation over the {len(report['methods'])} methods:", "",
            "| AP | sim-success | Spearman rho | Kendall tau |", "|---|---|---:|---:|"]
  for c in report["correlations"]:
    lines.append(f"| {c['ap']} | sim@{c['k']} (mu {c['friction']:g}) | {fmt(c['spearman'], 2)} "
                 f"| {fmt(c['kendall'], 2)} |")
  lines += ["", f"Simulation: {report['attempts']} new attempts in {report['sim_seconds']:.0f} s"
            + (f"; {report['reused_attempts']} reused from earlier runs." if report.get(
              "reused_attempts") else ".")]
  return "\n".join(lines) + "\n"


def main(argv=None) -> int:
  p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
  p.add_argument("--dataset", required=True)
  p.add_argument("--camera", required=True, choices=("kinect", "realsense"))
  which = p.add_mutually_exclusive_group(required=True)
  which.add_argument("--split")
  which.add_argument("--scenes")
  p.add_argument("--allow-partial-split", action="store_true")
  p.add_argument("--frames", type=int, default=0)
  p.add_argument("--frame-stride", type=int, default=1)
  p.add_argument("--study", action="append", default=[], help="a graspjax sweep output: every "
                 "trial on --camera becomes a method (its dump and evaluate stages); repeatable "
                 "(sweeps scored on the same frames)")
  p.add_argument("--stages", default=None, help="the stage store the --study sweeps used "
                 "(their --stages; default STUDY/stages)")
  p.add_argument("--where", action="append", default=[], metavar="LABEL=VALUE",
                 help="keep only the --study trials with this label value, e.g. seed=0 "
                 "(repeatable)")
  p.add_argument("--method", nargs="+", action="append", default=[],
                 metavar="LABEL DUMP [AP]",
                 help="a method: its label, dump folder and optionally its AP (a number, or an "
                 "evaluate --out folder / summary.json); repeat per method")
  p.add_argument("--top-k", type=int, default=10, help="simulate --top-k (default 10)")
  p.add_argument("--k", default="", help="k values to report, each <= --top-k (default: 1,5,"
                 "and --top-k)")
  p.add_argument("--friction", default="0.4,0.8", help="frictions to simulate (default 0.4,0.8)")
  p.add_argument("--set", dest="overrides", action="append", default=[],
                 help="SimConfig override KEY=VALUE")
  p.add_argument("--engine", default="local", help="local | local:N | ray (scenes in parallel)")
  p.add_argument("--note", default="", help="a line printed above the table")
  p.add_argument("--out", required=True)
  args = p.parse_args(argv)

  from graspjax.commands import _common
  from graspjax.data.graspnet import GraspNetDataset
  from graspjax.evaluation import scoring
  from graspjax.io import atomic_write_text

  if args.top_k < 1:
    raise SystemExit(f"--top-k: expected >= 1, got {args.top_k}")
  ks = ([int(x) for x in args.k.split(",")] if args.k
        else sorted({k for k in (1, 5, args.top_k) if k <= args.top_k}))
  if any(k < 1 or k > args.top_k for k in ks):
    raise SystemExit(f"--k {args.k}: each k must be in 1..--top-k ({args.top_k})")
  frictions = parse_floats(args.friction, "--friction")
  where = []
  for w in args.where:
    key, sep, value = w.partition("=")
    if not sep or not key:
      raise SystemExit(f"--where {w}: expected LABEL=VALUE")
    where.append((key, value))
  methods = [m for study in args.study
             for m in study_methods(study, args.camera, where, args.stages)]
  if not methods and not args.method:
    raise SystemExit("give --method LABEL DUMP [AP] (repeat) or --study DIR")
  for m in args.method:
    if len(m) not in (2, 3):
      raise SystemExit(f"--method {' '.join(m)}: expected LABEL DUMP [AP]")
    methods.append((m[0], Path(m[1]), m[2] if len(m) == 3 else None))
  labels = [m[0] for m in methods]
  if len(set(labels)) != len(labels):
    raise SystemExit(f"--method labels must differ, got {labels}")

  ds = GraspNetDataset(args.dataset, args.camera)
  scenes = _common.select_scenes(ds, args.split, args.scenes, args.allow_partial_split)
  if args.study and not args.frames:  # the frames the study's evaluations scored
    frames = summary_frames(methods[0][2])
  else:
    frames = scoring.select_frames(ds, scenes, args.frames, args.frame_stride)
  out = Path(args.out)
  from graspjax.sim import success as success_lib

  report = {"note": args.note, "dataset": str(args.dataset), "camera": args.camera,
            "scenes": scenes, "frames": frames, "images": len(scenes) * len(frames),
            "top_k": args.top_k, "k": ks, "frictions": frictions, "methods": [],
            "attempts": 0, "sim_seconds": 0.0, "reused_attempts": 0}
  for label, dump, ap_source in methods:
    slug = method_slug(dump)
    print(f"[{label}] {dump}", flush=True)
    ap = (read_ap(ap_source, scenes, frames) if ap_source is not None
          else compute_ap(ds, dump, scenes, frames, out / slug / "eval"))
    entry = {"label": label, "dump": str(dump), **ap, "sim": {}}
    for f in frictions:
      sim_out = out / slug / f"sim_mu{f:g}"
      t0 = time.perf_counter()
      summary = simulated(ds, dump, scenes, frames, f, args.top_k, sim_out, args.engine,
                          args.overrides)
      if summary.get("reused"):
        report["reused_attempts"] += summary["attempts"]
      else:
        report["sim_seconds"] += time.perf_counter() - t0
        report["attempts"] += summary["attempts"]
      entry["sim"][f"{f:g}"] = {
        str(k): {**success_lib.summarise(success_lib.read_success_at_k(
          sim_out, scenes, frames, args.camera, k), scenes, frames), "out": str(sim_out)}
        for k in ks}
      entry["sim"][f"{f:g}"]["reasons"] = summary["reasons"]
      print(f"  mu {f:g}: " + ", ".join(
        f"sim@{k} {entry['sim'][f'{f:g}'][str(k)]['success_at_k']:.1f}%" for k in ks)
        + f"; AP {ap['AP']:.2f}", flush=True)
    report["methods"].append(entry)
  corr = []
  for f in frictions:
    aps = ["AP"] + [a for a, mu in (("AP0.4", 0.4), ("AP0.8", 0.8)) if abs(mu - f) < 1e-9]
    for a in aps:
      xs = [m[a] for m in report["methods"]]
      if any(x is None for x in xs):
        continue
      for k in ks:
        ys = [m["sim"][f"{f:g}"][str(k)]["success_at_k"] for m in report["methods"]]
        rho, tau = correlation(xs, ys)
        corr.append({"ap": a, "friction": f, "k": k, "spearman": rho, "kendall": tau,
                     "n": len(xs)})
  report["correlations"] = corr
  text = markdown(report)
  atomic_write_text(out / "sim_rank.json", json.dumps(report, indent=1, default=str) + "\n")
  atomic_write_text(out / "sim_rank.md", text)
  print(text)
  return 0


if __name__ == "__main__":
  sys.exit(main())
