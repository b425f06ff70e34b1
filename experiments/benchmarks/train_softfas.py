"""Step-time overhead of the soft-FAS loss (graspjax/avn/softfas_trainer.py) over the AVH-only step.

  nice -n 10 .venv/bin/python experiments/benchmarks/train_softfas.py --dataset data/tiny
      --tables TABLES [--config experiments/configs/train_softfas_tiny.py] [--batches 4]
      [--rounds 5] [--steps 3] [--variants avh,,dims] [--out result.json]

Prints one JSON object. The variants of the config (``avh``: every soft-FAS weight 0, the
step is graspjax.avn.trainer.train_step itself; ``''``: the ranking terms; ``dims``: plus the
learned gripper) are compiled once each on the same process (same threads), then timed
interleaved: ``--rounds`` rounds, each running ``--steps`` steps of every variant in turn
on the same ``--batches`` real batches of the dataset (read once, before timing, so the
input pipeline is not timed). Reports per variant the median and min ms/step over the
rounds, the compile seconds, and the overhead of each variant over ``avh`` (ratio of
medians). ``--set KEY=VALUE`` overrides config fields (e.g. ``softfas.top_n=32``).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]


def main(argv=None) -> dict:
  p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
  p.add_argument("--dataset", required=True)
  p.add_argument("--tables", default="", help="grasp tables folder (default DATASET/grasp_tables)")
  p.add_argument("--config", default=str(REPO / "experiments/configs/train_softfas_tiny.py"))
  p.add_argument("--variants", default="avh,,dims", help="comma-separated config variants ('' = default)")
  p.add_argument("--batches", type=int, default=4)
  p.add_argument("--rounds", type=int, default=5)
  p.add_argument("--steps", type=int, default=3)
  p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
  p.add_argument("--out", default="")
  args = p.parse_args(argv)
  sys.path.insert(0, str(REPO))
  import jax
  import numpy as np

  from graspjax import config as config_lib
  from graspjax.avn import softfas_trainer as softfas_train
  from graspjax.avn import trainer as train

  overrides = [f"data.dataset={args.dataset}", "progress=false", "data.num_workers=0", *args.set]
  if args.tables:
    overrides.append(f"data.tables={args.tables}")
  variants = args.variants.split(",")
  configs = {v: config_lib.load_config(f"{args.config}:{v}" if v else args.config, overrides) for v in variants}
  first = configs[variants[0]]
  if first.batch_size % jax.device_count():
    configs = {v: config_lib.apply_overrides(c, ["mesh_shape=[1]"]) for v, c in configs.items()}
    first = configs[variants[0]]
  mesh = train.make_mesh(first)
  it, _ = train.make_iterators(first, mesh)
  batches = [next(it) for _ in range(args.batches)]
  tables = train.load_label_tables(first, mesh)
  rng = jax.random.key(0)
  runs = {}
  for v, cfg in configs.items():
    state, shardings = softfas_train.create_state(cfg, mesh)
    step = softfas_train.make_train_step(cfg, shardings)
    t0 = time.perf_counter()
    state, m = step(state, batches[0], rng) if tables is None else step(state, batches[0], rng, tables)
    jax.block_until_ready(m)
    runs[v] = {"step": step, "state": state, "compile_s": time.perf_counter() - t0, "times": []}
  for _ in range(args.rounds):
    for v in variants:
      r = runs[v]
      t0 = time.perf_counter()
      for i in range(args.steps):
        b = batches[i % len(batches)]
        r["state"], m = r["step"](r["state"], b, rng) if tables is None else r["step"](r["state"], b, rng, tables)
      jax.block_until_ready(m)
      r["times"].append((time.perf_counter() - t0) / args.steps)
      r["metrics"] = {k: float(x) for k, x in jax.device_get(m).items()}
  base = float(np.median(runs[variants[0]]["times"]))
  out = {
    "config": args.config, "dataset": args.dataset, "set": args.set, "batch": first.batch_size,
    "image_hw": list(first.image_hw), "encoder": first.model.encoder, "classes": first.model.num_classes,
    "top_n": first.softfas.top_n, "window": first.softfas.fas.window,
    "fas_grid": [len(first.softfas.fas.widths), len(first.softfas.fas.deltas)],
    "rounds": args.rounds, "steps_per_round": args.steps, "devices": jax.device_count(),
    "cpu_count": os.cpu_count(), "load_average": list(os.getloadavg()), "variants": {},
  }
  for v in variants:
    t = runs[v]["times"]
    med = float(np.median(t))
    out["variants"][v or "default"] = {
      "ms_per_step_median": 1e3 * med, "ms_per_step_min": 1e3 * float(np.min(t)),
      "compile_s": round(runs[v]["compile_s"], 2), "over_" + (variants[0] or "default"): med / base,
      "last_metrics": {k: round(x, 5) for k, x in runs[v]["metrics"].items()},
    }
  text = json.dumps(out, indent=1)
  print(text)
  if args.out:
    Path(args.out).write_text(text + "\n")
  return out


if __name__ == "__main__":
  main()
