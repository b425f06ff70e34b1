"""Study plots: AP against a numeric axis (e.g. depth noise) and heatmaps (e.g. the
cross-domain train x test camera matrix), from the flat records of
:func:`graspjax.sweep.results_to_records`. ``spec`` is a
:class:`graspjax.sweep.PlotSpec` (read by attribute: this module does not import the sweep)."""

from __future__ import annotations

import io
from pathlib import Path

import matplotlib
import matplotlib.pyplot as plt
import numpy as np

from graspjax.io import atomic_write_bytes


def _parse_number(text: str) -> float:
  try:
    return float(text)
  except ValueError:
    return float("nan")


def make_plot(spec, records: list[dict], path: Path) -> None:
  """Render a :class:`PlotSpec` to a PNG at ``path`` (atomic)."""
  matplotlib.use("Agg")
  n = len(spec.splits)
  fig, axes = plt.subplots(1, n, figsize=(4.2 * n + (1.0 if spec.kind == "heatmap" else 0), 3.6),
                           squeeze=False)
  for ax, split in zip(axes[0], spec.splits):
    rs = [r for r in records if r["split"] == split]
    if spec.kind == "line":
      series = []
      for r in rs:
        if r.get(spec.series, "") not in series:
          series.append(r.get(spec.series, ""))
      for s in series:
        by_x: dict[float, list[float]] = {}  # several trials at one point (seeds): their mean
        for r in rs:
          if r.get(spec.series, "") == s and spec.x in r:
            by_x.setdefault(_parse_number(r[spec.x]), []).append(r[spec.metric])
        pts = sorted((x, float(np.mean(v))) for x, v in by_x.items())
        if pts:
          ax.plot([p[0] for p in pts], [p[1] for p in pts], marker="o", label=str(s) or spec.metric)
      ax.set_xlabel(spec.xlabel or spec.x)
      ax.set_ylabel(spec.metric)
      ax.grid(alpha=0.3)
      if series:
        ax.legend(title=spec.series or None, fontsize=8)
    elif spec.kind == "heatmap":
      rows = sorted({r[spec.rows] for r in rs if spec.rows in r})
      cols = sorted({r[spec.cols] for r in rs if spec.cols in r})
      cells: dict[tuple[int, int], list[float]] = {}
      for r in rs:
        if spec.rows in r and spec.cols in r:
          cells.setdefault((rows.index(r[spec.rows]), cols.index(r[spec.cols])), []).append(r[spec.metric])
      grid = np.full((len(rows), len(cols)), np.nan)
      for (i, j), v in cells.items():
        grid[i, j] = np.mean(v)
      im = ax.imshow(grid, cmap="viridis")
      ax.set_xticks(range(len(cols)), cols)
      ax.set_yticks(range(len(rows)), rows)
      ax.set_xlabel(spec.cols)
      ax.set_ylabel(spec.rows)
      for (i, j), v in np.ndenumerate(grid):
        if not np.isnan(v):
          ax.text(j, i, f"{v:.1f}", ha="center", va="center",
                  color="w" if v < np.nanmean(grid) else "k")
      fig.colorbar(im, ax=ax, label=spec.metric, shrink=0.8)
    else:
      raise ValueError(f"plot {spec.name!r}: unknown kind {spec.kind!r}; expected 'line' or 'heatmap'")
    ax.set_title(f"{spec.title or spec.name} ({split})", fontsize=9)
  fig.tight_layout()
  buf = io.BytesIO()
  fig.savefig(buf, format="png", dpi=110)
  plt.close(fig)
  atomic_write_bytes(path, buf.getvalue())
