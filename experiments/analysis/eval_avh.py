"""Held-out AVH precision / recall at the top-k classes of a trained AVN, per test split.

    python -m experiments.analysis eval_avh RUN_DIR [--splits test_seen,test_similar,test_novel]
        [--dataset DIR] [--tables DIR] [--batches N] [--out avh_eval.json]

Restores the run's latest checkpoint (``graspjax train`` workdir) and runs the same
evaluation as training's periodic one (graspjax/avn/trainer.py ``evaluate``: precision@k and
recall@k over the grid cells that hold at least one positive class, and the chance
precision of random classes in those cells) over every frame of each split, in order,
with centred crops. Prints a Markdown table; ``--out`` also writes the numbers as JSON.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from pathlib import Path


def evaluate_run(run: Path, splits, dataset: str = "", tables: str = "", batches: int = 0) -> list[dict]:
  """One summary dict per split (keys as in training's eval records, plus ``split``)."""
  import jax  # noqa: PLC0415

  from graspjax.avn import trainer as train  # noqa: PLC0415
  from graspjax.data import pipeline  # noqa: PLC0415

  config = train.load_run_config(run)
  data = config.data
  if dataset:
    data = dataclasses.replace(data, dataset=dataset)
  if tables:
    data = dataclasses.replace(data, tables=tables)
  config = dataclasses.replace(config, data=data, eval_batches=batches)
  model = train.restore_for_inference(run)
  state = train.TrainState(step=jax.numpy.zeros((), jax.numpy.int32), params=model.variables["params"],
                           opt_state=None, batch_stats=model.variables["batch_stats"])
  mesh = train.make_mesh(dataclasses.replace(config, mesh_shape=(1,)))  # the restored arrays' device
  out = []
  for split in splits:
    t0 = time.perf_counter()
    it = pipeline.make_eval_iterator(config.data, split, config.labels, mesh=mesh)
    # data.labels='store' runs rasterise from a device table store of the split
    summary = train.evaluate(state, it, config, tables=train.load_label_tables(config, mesh, split))
    if not summary:
      raise ValueError(f"{config.data.dataset}: split {split!r} gave no frames for {run}")
    out.append({"split": split, "seconds": time.perf_counter() - t0, **summary})
  return out


def markdown(run_label: str, rows: list[dict]) -> str:
  lines = ["| run | split | frames | cells | P@1 | P@5 | P@10 | R@10 | chance | P@1 / chance |",
           "|---|---|---|---|---|---|---|---|---|---|"]
  for r in rows:
    c = r["chance_precision"]
    lines.append(f"| {run_label} | {r['split']} | {r['frames']:.0f} | {r['cells']:.0f} | "
                 f"{r['precision@1']:.3f} | {r['precision@5']:.3f} | {r['precision@10']:.3f} | "
                 f"{r['recall@10']:.3f} | {c:.3f} | {r['precision@1'] / c if c else float('nan'):.1f} |")
  return "\n".join(lines)


def main(argv=None) -> int:
  p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
  p.add_argument("run", type=Path, help="graspjax train workdir")
  p.add_argument("--splits", default="test_seen,test_similar,test_novel")
  p.add_argument("--dataset", default="", help="dataset root (default: the run's data.dataset)")
  p.add_argument("--tables", default="", help="grasp tables (default: the run's data.tables)")
  p.add_argument("--batches", type=int, default=0, help="cap on batches per split (0: whole split)")
  p.add_argument("--label", default="", help="run label in the table (default: folder name)")
  p.add_argument("--out", type=Path, help="write the summaries as JSON here")
  args = p.parse_args(argv)
  try:
    rows = evaluate_run(args.run, [s for s in args.splits.split(",") if s], args.dataset,
                        args.tables, args.batches)
  except (ValueError, FileNotFoundError) as e:
    print(f"eval_avh: {e}", file=sys.stderr)
    return 2
  print(markdown(args.label or args.run.name, rows))
  if args.out:
    from graspjax.io import atomic_write_text  # noqa: PLC0415

    atomic_write_text(args.out, json.dumps({"run": str(args.run), "splits": rows}, indent=2))
  return 0


if __name__ == "__main__":
  sys.exit(main())
