"""A study's results: flat records, Markdown pivot tables, CSV, plots."""

from __future__ import annotations

import csv
import io
import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from graspjax.io import atomic_write_bytes
from graspjax.sweep.schema import METRICS, SPLITS, StudyConfig, TableSpec, _safe_name
from graspjax.viz.plots import make_plot


def write_json(path, obj: Any) -> None:
  """``obj`` as indented JSON at ``path`` (atomic; non-JSON values via ``str``)."""
  atomic_write_bytes(path, (json.dumps(obj, indent=2, sort_keys=False, default=str) + "\n").encode())


BOOTSTRAP_SAMPLES = 2000
"""Resamples of a bootstrap interval."""
BOOTSTRAP_SEED = 0


def _check_same_images(fn: str, tables: list[dict], what: str) -> None:
  """Raise ValueError unless every per-image table covers the first one's scenes and frames."""
  ref = tables[0]
  for g in tables[1:]:
    if g["scenes"] != ref["scenes"] or g["frames"] != ref["frames"]:
      raise ValueError(f"{fn}: {what} were scored on different images "
                       f"({ref['scenes']} x {len(ref['frames'])} vs {g['scenes']} x {len(g['frames'])})")


def _image_draws(rng, n_scenes: int, n_frames: int, samples: int):
  """One bootstrap's draws: scenes with replacement, then frames within each drawn scene."""
  return (rng.integers(0, n_scenes, (samples, n_scenes)),
          rng.integers(0, n_frames, (samples, n_scenes, n_frames)))


def bootstrap_interval(groups: list[list[dict]], metric: str = "AP", level: float = 0.95,
                       samples: int = BOOTSTRAP_SAMPLES, seed: int = BOOTSTRAP_SEED) -> tuple[float, float]:
  """A percentile bootstrap interval of a mean AP over test scenes and frames.

  ``groups`` holds one list per test split; each list holds the per-image tables (see
  :func:`graspjax.evaluation.scoring.per_image`) of the trials averaged in one cell, e.g.
  the seeds of one row, which share that split's test images. One resample draws the
  split's scenes with replacement, then frames with replacement within each drawn scene
  (the same draw for every trial of the group: a paired bootstrap), and takes the mean
  over trials and images; the statistic is the mean of the splits' means, as the
  ``mean`` split is. Returns the ``(1 - level) / 2`` and ``(1 + level) / 2`` quantiles.
  """
  stats = bootstrap_means(groups, metric, np.random.default_rng(seed), samples)
  lo, hi = np.quantile(stats, [(1 - level) / 2, (1 + level) / 2])
  return float(lo), float(hi)


def bootstrap_means(groups: list[list[dict]], metric: str, rng: np.random.Generator,
                    samples: int = BOOTSTRAP_SAMPLES) -> np.ndarray:
  """``samples`` resampled means of one cell (the statistic of :func:`bootstrap_interval`,
  whose ``groups`` these are), drawn from ``rng``: for cells scored on different images,
  resample each from one generator and compare the draws."""
  stats = np.zeros(samples)
  for group in groups:
    _check_same_images("bootstrap_interval", group, "trials of one cell")
    values = np.asarray([g[metric] for g in group], np.float64).mean(0)  # (scenes, frames)
    scenes, frames = _image_draws(rng, *values.shape, samples)
    stats += values[scenes[..., None], frames].mean((1, 2))
  return stats / len(groups)


def difference_interval(groups_a: list[list[dict]], groups_b: list[list[dict]], metric: str = "AP",
                        level: float = 0.95, samples: int = BOOTSTRAP_SAMPLES,
                        seed: int = BOOTSTRAP_SEED) -> tuple[float, float, float]:
  """``(mean(a) - mean(b), lo, hi)``: a paired percentile bootstrap interval of the
  difference between two cells scored on the same test images (same splits, scenes and
  frames), e.g. two methods or two frame handlings. Each resample draws scenes, then frames
  within them, once and applies the draw to both cells (see :func:`bootstrap_interval`, whose
  groups these are), so the image-to-image variation both share cancels.

  Raises ValueError when the cells were scored on different images.
  """
  if len(groups_a) != len(groups_b):
    raise ValueError(f"difference_interval: {len(groups_a)} vs {len(groups_b)} splits")
  rng = np.random.default_rng(seed)
  stats = np.zeros(samples)
  point = 0.0
  for ga, gb in zip(groups_a, groups_b):
    _check_same_images("difference_interval", list(ga) + list(gb), "the cells")
    diff = (np.asarray([g[metric] for g in ga], np.float64).mean(0)
            - np.asarray([g[metric] for g in gb], np.float64).mean(0))  # (scenes, frames)
    point += float(diff.mean())
    scenes, frames = _image_draws(rng, *diff.shape, samples)
    stats += diff[scenes[..., None], frames].mean((1, 2))
  stats /= len(groups_a)
  lo, hi = np.quantile(stats, [(1 - level) / 2, (1 + level) / 2])
  return point / len(groups_a), float(lo), float(hi)


def seed_difference_interval(groups_a: list[list[dict]], groups_b: list[list[dict]], metric: str = "AP",
                             level: float = 0.95, samples: int = BOOTSTRAP_SAMPLES,
                             seed: int = BOOTSTRAP_SEED) -> tuple[float, float, float]:
  """:func:`difference_interval` with the trainings resampled too: a two-level paired bootstrap.

  ``groups_a[i][j]`` and ``groups_b[i][j]`` are split ``i`` of the same training seed ``j`` of
  rows A and B (so every group holds one table per seed, in one seed order). One resample
  draws seeds with replacement (one draw for all splits and both rows), then scenes and
  frames as :func:`difference_interval` does (the same image draws, so with identical seeds
  the two functions agree), and takes the mean over the drawn seeds of each seed's
  difference. The interval then covers how much another set of trainings could move the
  difference, which an image-only interval over a few seeds does not. With n seeds the
  bootstrap's seed-level variance is (n - 1) / n of the seeds' sample variance, so with 3
  seeds this interval is still narrower than a t interval over the per-seed differences.

  Returns ``(mean(a) - mean(b), lo, hi)``. Raises ValueError when the rows were scored on
  different images or hold different numbers of seeds.
  """
  if len(groups_a) != len(groups_b):
    raise ValueError(f"seed_difference_interval: {len(groups_a)} vs {len(groups_b)} splits")
  n_seeds = {len(g) for g in list(groups_a) + list(groups_b)}
  if len(n_seeds) != 1:
    raise ValueError(f"seed_difference_interval: rows hold different numbers of seeds {sorted(n_seeds)} "
                     "(each seed of row A pairs with the same seed of row B)")
  (n_seeds,) = n_seeds
  rng = np.random.default_rng(seed)
  seed_draw = np.random.default_rng([seed, 1]).integers(0, n_seeds, (samples, n_seeds))
  stats = np.zeros(samples)
  point = 0.0
  for ga, gb in zip(groups_a, groups_b):
    _check_same_images("seed_difference_interval", list(ga) + list(gb), "the cells")
    diff = (np.asarray([g[metric] for g in ga], np.float64)
            - np.asarray([g[metric] for g in gb], np.float64))  # (seeds, scenes, frames)
    point += float(diff.mean())
    scenes, frames = _image_draws(rng, *diff.shape[1:], samples)
    per_seed = diff[:, scenes[..., None], frames].mean((2, 3))  # (seeds, samples)
    stats += per_seed[seed_draw, np.arange(samples)[:, None]].mean(1)
  stats /= len(groups_a)
  lo, hi = np.quantile(stats, [(1 - level) / 2, (1 + level) / 2])
  return point / len(groups_a), float(lo), float(hi)


def results_to_records(results: list[dict]) -> list[dict]:
  """Per-trial results -> flat records ``{trial, <axis>: label, split, AP, AP0.8, AP0.4}``
  with a ``mean`` split (mean over the trial's test splits, never ``val``) added per trial. Trials scored with
  per-image results also carry them (``_images``: one per-image table per split), from
  which tables and CSV compute bootstrap intervals."""
  rows = []
  for r in results:
    per_split = r["metrics"]
    images = r.get("images") or {}
    for split, m in per_split.items():
      row = {"trial": r["trial"], **r["labels"], "split": split, **{k: m[k] for k in METRICS}}
      if split in images:
        row["_images"] = [images[split]]
      rows.append(row)
    tests = {s: m for s, m in per_split.items() if s in SPLITS}  # the validation split stays out
    if tests:
      row = {"trial": r["trial"], **r["labels"], "split": "mean",
             **{k: sum(m[k] for m in tests.values()) / len(tests) for k in METRICS}}
      if all(s in images for s in tests):
        row["_images"] = [images[s] for s in tests]
      rows.append(row)
  return rows


def cell_interval(records: list[dict], metric: str) -> tuple[float, float] | None:
  """The bootstrap interval of the mean of ``records`` (one table cell), or None when one
  of them has no per-image results."""
  if not records or any("_images" not in r for r in records):
    return None
  n = len(records[0]["_images"])
  if any(len(r["_images"]) != n for r in records):
    return None
  groups = [[r["_images"][i] for r in records] for i in range(n)]
  return bootstrap_interval(groups, metric)


def _fmt(v: float | None, digits: int) -> str:
  return "-" if v is None or (isinstance(v, float) and math.isnan(v)) else f"{v:.{digits}f}"


def markdown_table(spec: TableSpec, records: list[dict]) -> str:
  """A Markdown pivot table of ``records`` (see :class:`TableSpec`); missing cells are '-'."""
  long = [{**{k: v for k, v in r.items() if k not in METRICS}, "metric": m, "value": r[m], "_record": r}
          for r in records if r["split"] in spec.splits for m in spec.metrics]

  def key(r, keys):
    return tuple(str(r.get(k, "")) for k in keys)

  def ordered(keys):
    out = []
    for r in long:
      k = key(r, keys)
      if k not in out:
        out.append(k)
    return out

  row_keys, col_keys = ordered(spec.rows), ordered(spec.cols)
  cells: dict[tuple, list[dict]] = {}
  for r in long:
    cells.setdefault((key(r, spec.rows), key(r, spec.cols)), []).append(r)

  def cell(entries) -> str:
    if not entries:
      return "-"
    text = _fmt(sum(e["value"] for e in entries) / len(entries), spec.digits)
    metrics = {e["metric"] for e in entries}
    ci = cell_interval([e["_record"] for e in entries], metrics.pop()) if len(metrics) == 1 else None
    return text if ci is None else f"{text} [{_fmt(ci[0], spec.digits)}, {_fmt(ci[1], spec.digits)}]"

  head = [" / ".join(spec.rows)] + [" ".join(c) for c in col_keys]
  lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
  for rk in row_keys:
    lines.append("| " + " | ".join([" ".join(rk)] + [cell(cells.get((rk, ck))) for ck in col_keys]) + " |")
  seeds = {len(v) for v in cells.values()}
  note = ""
  if any("_images" in e["_record"] for v in cells.values() for e in v):
    note = (f"\n[lo, hi]: bootstrap 95% interval over test scenes and frames ({BOOTSTRAP_SAMPLES} "
            f"resamples); a cell averages {', '.join(map(str, sorted(seeds)))} trial(s).\n")
  return f"**{spec.title}**\n\n" + "\n".join(lines) + "\n" + note


def write_study_results(study: StudyConfig, results: list[dict], workdir: Path) -> None:
  """``results.json``, ``results.csv``, ``results.md`` and ``plots/*.png`` in ``workdir``."""
  workdir = Path(workdir)
  records = results_to_records(results)
  write_json(workdir / "results.json", {"study": study.name, "trials": results})
  axis_names = [a.name for a in study.axes] + sorted(
    {k for t in study.trials for k, _ in t.labels} - {a.name for a in study.axes})
  fields = ["study", "trial", *axis_names, "split", *METRICS]
  with_ci = any("_images" in r for r in records)
  if with_ci:
    fields += [f"{m}_{end}" for m in METRICS for end in ("lo", "hi")]
  buf = io.StringIO()
  w = csv.DictWriter(buf, fieldnames=fields, extrasaction="ignore", lineterminator="\n")
  w.writeheader()
  for r in records:
    row = {"study": study.name, **{k: (f"{v:.4f}" if k in METRICS else v) for k, v in r.items()}}
    if with_ci:
      for m in METRICS:
        ci = cell_interval([r], m)
        row[f"{m}_lo"], row[f"{m}_hi"] = (f"{ci[0]:.4f}", f"{ci[1]:.4f}") if ci else ("", "")
    w.writerow(row)
  atomic_write_bytes(workdir / "results.csv", buf.getvalue().encode())
  md = [f"## {study.name}\n"]
  if study.description:
    md.append(study.description.strip() + "\n")
  for spec in study.tables:
    md.append(markdown_table(spec, records))
  for spec in study.plots:
    make_plot(spec, records, workdir / "plots" / f"{spec.name}.png")
    md.append(f"![{spec.name}](plots/{spec.name}.png)\n")
  if study.paper:
    md.append("Paper: " + study.paper.strip() + "\n")
  atomic_write_bytes(workdir / "results.md", "\n".join(md).encode())


def default_workdir(study: StudyConfig) -> Path:
  """``runs/sweeps/<study name>``."""
  return Path("runs") / "sweeps" / _safe_name(study.name)
