"""Training curves from ``graspjax train`` workdirs: loss and held-out AVH precision@k.

    python -m experiments.analysis plot_training RUN_DIR [RUN_DIR ...] --out curves.png [--labels a,b]

Reads each ``RUN_DIR/metrics.jsonl`` (train and eval records, written by graspjax/avn/trainer.py),
draws the training loss (left) and the held-out precision@1/5/10 with the chance level of
the same cells (right), and prints the eval records as a Markdown table (step, split,
loss, P@1, P@5, P@10, R@10, chance, P@1 / chance) for a report.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path


def read_metrics(run: Path) -> tuple[list[dict], list[dict]]:
  """``(train_records, eval_records)`` of ``run/metrics.jsonl``; ValueError naming the file
  when it is missing, empty or not JSON lines."""
  path = Path(run) / "metrics.jsonl"
  if not path.is_file():
    raise ValueError(f"{path}: missing (expected the metrics.jsonl of a graspjax train workdir)")
  train, evals = [], []
  for i, line in enumerate(path.read_text().splitlines(), 1):
    if not line.strip():
      continue
    try:
      rec = json.loads(line)
    except json.JSONDecodeError as e:
      raise ValueError(f"{path}:{i}: not a JSON object ({e})") from e
    (evals if rec.get("kind") == "eval" else train).append(rec)
  if not train and not evals:
    raise ValueError(f"{path}: no records")
  return train, evals


def markdown_table(label: str, evals: list[dict]) -> str:
  rows = ["| run | step | split | loss | P@1 | P@5 | P@10 | R@10 | chance | P@1 / chance |",
          "|---|---|---|---|---|---|---|---|---|---|"]
  for r in evals:
    chance = r.get("chance_precision", float("nan"))
    ratio = r["precision@1"] / chance if chance else float("nan")
    rows.append(f"| {label} | {r['step']} | {r.get('split', '')} | {r['loss']:.4f} | "
                f"{r['precision@1']:.3f} | {r['precision@5']:.3f} | {r['precision@10']:.3f} | "
                f"{r.get('recall@10', float('nan')):.3f} | {chance:.3f} | {ratio:.1f} |")
  return "\n".join(rows)


def plot(runs: list[Path], labels: list[str], out: Path) -> None:
  import matplotlib  # noqa: PLC0415

  matplotlib.use("Agg")
  import matplotlib.pyplot as plt  # noqa: PLC0415

  from graspjax.io import atomic_open  # noqa: PLC0415

  fig, (ax_l, ax_p) = plt.subplots(1, 2, figsize=(10, 3.8))
  for run, label in zip(runs, labels):
    train, evals = read_metrics(run)
    if train:
      ax_l.plot([r["step"] for r in train], [r["loss"] for r in train], label=label, lw=1)
    if evals:
      steps = [r["step"] for r in evals]
      line, = ax_p.plot(steps, [r["precision@1"] for r in evals], marker="o", label=f"{label} P@1")
      ax_p.plot(steps, [r["precision@5"] for r in evals], marker="s", ls="--", color=line.get_color(),
                label=f"{label} P@5")
      ax_p.plot(steps, [r.get("chance_precision", float("nan")) for r in evals], ls=":",
                color=line.get_color(), label=f"{label} chance")
  ax_l.set(xlabel="step", ylabel="train loss", title="training loss")
  ax_l.set_yscale("log")
  ax_p.set(xlabel="step", ylabel="precision", title="held-out AVH precision@k", ylim=(0, None))
  for ax in (ax_l, ax_p):
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
  fig.tight_layout()
  with atomic_open(out, "wb") as f:
    fig.savefig(f, format="png", dpi=110)
  plt.close(fig)


def main(argv=None) -> int:
  p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
  p.add_argument("runs", nargs="+", type=Path, help="graspjax train workdirs")
  p.add_argument("--out", type=Path, required=True, help="PNG to write")
  p.add_argument("--labels", default="", help="comma-separated run labels (default: folder names)")
  args = p.parse_args(argv)
  labels = args.labels.split(",") if args.labels else [r.name for r in args.runs]
  if len(labels) != len(args.runs):
    print(f"plot_training: {len(labels)} labels for {len(args.runs)} runs", file=sys.stderr)
    return 2
  try:
    for run, label in zip(args.runs, labels):
      print(markdown_table(label, read_metrics(run)[1]))
    plot(args.runs, labels, args.out)
  except ValueError as e:
    print(f"plot_training: {e}", file=sys.stderr)
    return 2
  print(f"wrote {args.out}")
  return 0


if __name__ == "__main__":
  sys.exit(main())
