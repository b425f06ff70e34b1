"""Paired differences between rows of a sweep, with bootstrap 95% intervals.

For every camera of a sweep workdir, the mean AP (over seen / similar / novel) of row A
minus row B, both averaged over their seeds, with a paired bootstrap interval over the
test scenes and frames they share (graspjax.sweep.results.difference_interval). Rows are
values of one axis (``--axis``, default ``variant``); ``--pair A=B`` is repeatable.

  python -m experiments.analysis paired_difference runs/sweeps/frame_small --axis variant \\
    --pair "AVN(RGB)+FAS, whole / frame depth (after)=AVN(RGB)+FAS, crop / network depth (before)"

Several workdirs pool their trials (rows of sweeps run from different code versions, on the
same test frames); ``--where KEY=VALUE`` keeps the trials with that label (e.g. one noise
level of the noise study):

  python -m experiments.analysis paired_difference runs/noise_avn runs/noise_pointnet --axis modality \\
    --where noise=0.01 --pair "rgb=Fang et al. (point cloud)"

Each trial also carries the label ``workdir`` (its workdir's folder name), so the same trials
run in two workdirs with different ``--set`` overrides pair by workdir:

  python -m experiments.analysis paired_difference runs/nd_rs runs/nd_rs_released --axis workdir \\
    --where model=iid --where where=fas --pair "nd_rs_released=nd_rs"

``--where-a`` / ``--where-b`` filter only row A's / row B's trials, for a row B that lives under
other labels (the noise study's one clean trial is labelled model=iid):

  python -m experiments.analysis paired_difference runs/nd_rs --axis where --pair fas=clean \\
    --where-a model=z2 --where-b model=iid

The interval above resamples test images only: it says how sure the difference is for these
trainings. ``--over-seeds`` adds each seed's own difference and an interval that resamples
the seeds too (graspjax.sweep.results.seed_difference_interval; rows A and B need the same
seeds), for how much another set of trainings could move it:

  python -m experiments.analysis paired_difference runs/loss --axis loss --pair bce=focal --over-seeds

``--scenes 104-107,134-137,164-167`` keeps only those test scenes (ids and ranges; every
split must keep one), e.g. the scenes a ``test_dataset`` added, to see whether a difference
repeats on scenes it was not first measured on.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

from graspjax.sweep.results import difference_interval, seed_difference_interval  # noqa: E402

SPLITS = ("seen", "similar", "novel")


def load_trials(workdir: Path) -> list[dict]:
  """The workdir's finished trials, each labelled ``workdir`` = the folder's name."""
  trials = [json.loads(p.read_text()) for p in sorted((workdir / "trials").glob("*/result.json"))]
  if not trials:
    raise SystemExit(f"{workdir}/trials: no finished trial (run the sweep first)")
  for t in trials:
    if "workdir" in t["labels"]:
      raise SystemExit(f"{workdir}: a trial already has a label 'workdir'")
    t["labels"]["workdir"] = workdir.resolve().name
  return trials


def select(trials: list[dict], where: list[str]) -> list[dict]:
  """The trials whose labels match every ``KEY=VALUE`` of ``where``."""
  for cond in where:
    key, sep, value = cond.partition("=")
    if not sep:
      raise SystemExit(f"--where {cond!r}: expected KEY=VALUE")
    trials = [t for t in trials if t["labels"].get(key) == value]
  if not trials:
    raise SystemExit(f"--where {where}: no trial matches")
  return trials


def parse_scenes(text: str) -> set[int]:
  """``"104-107,134"`` -> {104, 105, 106, 107, 134}."""
  out: set[int] = set()
  for part in filter(None, (p.strip() for p in text.split(","))):
    lo, _, hi = part.partition("-")
    try:
      out.update(range(int(lo), int(hi or lo) + 1))
    except ValueError:
      raise SystemExit(f"--scenes {text!r}: expected scene ids and ranges such as 104-107,134") from None
  return out


def keep_scenes(trials: list[dict], scenes: set[int]) -> list[dict]:
  """The trials with only the per-image rows of ``scenes`` (every split keeps at least one)."""
  out = []
  for t in trials:
    images = {}
    for split, block in (t.get("images") or {}).items():
      rows = [i for i, s in enumerate(block["scenes"]) if s in scenes]
      if not rows:
        raise SystemExit(f"--scenes: trial {t['trial']!r} has no scene of {sorted(scenes)} in split "
                         f"{split} (it has {block['scenes']})")
      images[split] = {k: ([v[i] for i in rows] if k != "frames" else v) for k, v in block.items()}
    out.append({**t, "images": images})
  return out


def groups(trials, axis: str, value: str, camera: str, metric: str):
  """Row ``axis=value`` on ``camera``: per split, its trials' per-image tables in seed order,
  and the seeds."""
  rows = [t for t in trials if t["labels"].get(axis) == value and t["labels"].get("camera") == camera]
  if not rows:
    return None, []
  if any(not all(s in (t.get("images") or {}) for s in SPLITS) for t in rows):
    raise SystemExit(f"{axis}={value!r} ({camera}): a trial has no per-image results")
  seed = lambda t: str(t["labels"].get("seed", ""))  # noqa: E731
  rows.sort(key=lambda t: (len(seed(t)), seed(t)))
  return [[t["images"][s] for t in rows] for s in SPLITS], [seed(t) for t in rows]


def per_seed_differences(ga, gb, metric: str) -> list[float]:
  """Each seed's mean-over-splits difference (groups in one seed order, as :func:`groups`)."""
  return [sum(_mean(a[j][metric]) - _mean(b[j][metric]) for a, b in zip(ga, gb)) / len(ga)
          for j in range(len(ga[0]))]


def _mean(table) -> float:
  flat = [v for row in table for v in row]
  return sum(flat) / len(flat)


def split_pair(pair: str, values: set) -> tuple[str, str]:
  """``A=B`` split at the ``=`` that leaves two known row values (labels may hold '=')."""
  cuts = [i for i, c in enumerate(pair) if c == "="]
  for i in cuts:
    if pair[:i] in values and pair[i + 1:] in values:
      return pair[:i], pair[i + 1:]
  if not cuts:
    raise SystemExit(f"--pair {pair!r}: expected A=B")
  raise SystemExit(f"--pair {pair!r}: no split gives two rows of the axis; rows: {sorted(map(str, values))}")


def main(argv=None) -> int:
  ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
  ap.add_argument("workdir", type=Path, nargs="+", help="sweep workdir(s); their trials are pooled")
  ap.add_argument("--where", action="append", default=[], metavar="KEY=VALUE",
                  help="keep only trials with this label (repeatable)")
  ap.add_argument("--where-a", action="append", default=[], metavar="KEY=VALUE",
                  help="keep only these trials for row A (repeatable)")
  ap.add_argument("--where-b", action="append", default=[], metavar="KEY=VALUE",
                  help="keep only these trials for row B (repeatable)")
  ap.add_argument("--axis", default="variant")
  ap.add_argument("--pair", action="append", required=True, metavar="A=B")
  ap.add_argument("--metric", default="AP")
  ap.add_argument("--scenes", default="", metavar="IDS",
                  help="keep only these test scenes, e.g. 104-107,134-137 (default: all)")
  ap.add_argument("--over-seeds", action="store_true",
                  help="add each seed's difference and an interval that resamples the seeds too")
  args = ap.parse_args(argv)
  trials = select([t for w in args.workdir for t in load_trials(w)], args.where)
  if args.scenes:
    trials = keep_scenes(trials, parse_scenes(args.scenes))
  cameras = sorted({t["labels"].get("camera") for t in trials}, key=str)
  extra = " per seed | 95% interval, seeds resampled |" if args.over_seeds else ""
  print(f"| camera | A | B | seeds (A; B) | mean {args.metric} A - B | 95% interval |{extra}")
  print("|---|---|---|---|---|---|" + ("---|---|" if args.over_seeds else ""))
  for pair in args.pair:
    a, b = split_pair(pair, {t["labels"].get(args.axis) for t in trials})
    for cam in cameras:
      ga, sa = groups(select(trials, args.where_a), args.axis, a, cam, args.metric)
      gb, sb = groups(select(trials, args.where_b), args.axis, b, cam, args.metric)
      if ga is None or gb is None:
        continue
      d, lo, hi = difference_interval(ga, gb, args.metric)
      line = f"| {cam} | {a} | {b} | {','.join(sa)}; {','.join(sb)} | {d:+.1f} | [{lo:+.1f}, {hi:+.1f}] |"
      if args.over_seeds:
        if sa != sb:
          raise SystemExit(f"--over-seeds: {a!r} has seeds {sa} and {b!r} has {sb} ({cam}); "
                           "each seed pairs with the same seed (filter with --where seed=...)")
        _, slo, shi = seed_difference_interval(ga, gb, args.metric)
        each = ", ".join(f"{v:+.1f}" for v in per_seed_differences(ga, gb, args.metric))
        line += f" {each} | [{slo:+.1f}, {shi:+.1f}] |"
      print(line)
  return 0


if __name__ == "__main__":
  raise SystemExit(main())
