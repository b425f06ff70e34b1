"""The results book, experiments/RESULTS.md, written from the canonical results.

  python -m experiments.book write            # rewrite experiments/RESULTS.md
  python -m experiments.book write --check    # exit 1 when the file differs from its data

Every number comes from a file: the canonical entries' ``results.json`` and
``provenance.json`` under experiments/results/<entry>/ (published by
``python -m experiments.book queue``), the paper's numbers (:mod:`experiments.book.paper`)
and the benchmarks' JSON under experiments/benchmarks/results/. An entry not yet published
shows as pending, with the command that makes it. The book is never edited by hand
(tests/test_book.py regenerates it and fails on any difference).

Intervals: a cell is the mean over its trials (the training seeds) and test images, with a
95% percentile bootstrap over test scenes and frames (``graspjax.sweep.results``); a
difference between two rows is paired over the same images and, where both rows hold the
same seeds, over seeds too (a two-level bootstrap). A verdict reads the interval of the
difference the claim is about: supported when it lies on the claimed side of zero,
contradicted when it lies on the other side, inconclusive when it holds zero.
"""

from __future__ import annotations

import ast
import dataclasses
import json
from pathlib import Path

import numpy as np

from experiments.book import paper, plan, queue
from experiments.configs import study_ablation_fas, study_common as common, study_occlusion
from graspjax.avn.labels import LabelConfig
from graspjax.io import atomic_write_bytes
from graspjax.search.detector import DetectorConfig
from graspjax.sweep import results as R
from graspjax.sweep import stages

BOOK = queue.ROOT / "experiments" / "RESULTS.md"
BENCHMARKS = queue.ROOT / "experiments" / "benchmarks" / "results"
SPLITS = paper.SPLITS
CAMERAS = paper.CAMERAS
AVN = "AVN(RGB)+FAS"
PAPER_SEARCH = common.PAPER_SEARCH_LABEL
AVN_PAPER = f"{AVN} {PAPER_SEARCH}"
RANDOM_PAPER = f"Random+FAS {PAPER_SEARCH}"
FANG = "Fang et al. (point cloud)"


# ---------------------------------------------------------------------------- data


@dataclasses.dataclass
class Entry:
  """One canonical entry as published: its records (``results_to_records``) and provenance."""

  name: str
  records: list[dict]
  provenance: dict

  def select(self, split: str, **where: str) -> list[dict]:
    """The records of ``split`` whose labels match ``where`` (every seed), in seed order."""
    rows = [r for r in self.records if r["split"] == split
            and all(str(r.get(k)) == str(v) for k, v in where.items())]
    return sorted(rows, key=lambda r: str(r.get("seed", "")))


def load_entries(results_dir: Path = queue.RESULTS) -> dict[str, Entry]:
  """The published canonical entries (a folder with results.json and provenance.json)."""
  out = {}
  for e in queue.ENTRIES:
    folder = results_dir / e.name
    if not (folder / "results.json").is_file() or not (folder / "provenance.json").is_file():
      continue
    data = json.loads((folder / "results.json").read_text())
    provenance = json.loads((folder / "provenance.json").read_text())
    if "trials" in data:
      out[e.name] = Entry(e.name, R.results_to_records(data["trials"]), provenance)
    else:  # the robot entry: pooled protocol results, kept beside the provenance
      out[e.name] = Entry(e.name, [], {**provenance, "pooled": data.get("pooled", [])})
  return out


@dataclasses.dataclass(frozen=True)
class Cell:
  """A mean AP over trials and images with its bootstrap interval (None: no per-image data)."""

  value: float
  lo: float | None = None
  hi: float | None = None
  n: int = 1

  def text(self) -> str:
    if self.lo is None:
      return f"{self.value:.1f}"
    return f"{self.value:.1f} [{self.lo:.1f}, {self.hi:.1f}]"


def cell(records: list[dict], metric: str = "AP") -> Cell | None:
  if not records:
    return None
  value = float(np.mean([r[metric] for r in records]))
  ci = R.cell_interval(records, metric)
  return Cell(value, *(ci or (None, None)), n=len(records))


@dataclasses.dataclass(frozen=True)
class Difference:
  """``a - b`` with its paired interval; ``seeds``: whether the seeds were resampled too."""

  value: float
  lo: float
  hi: float
  seeds: bool

  def text(self) -> str:
    return f"{self.value:+.1f} [{self.lo:+.1f}, {self.hi:+.1f}]"


def _groups(records: list[dict]) -> list[list[dict]]:
  n = len(records[0]["_images"])
  return [[r["_images"][i] for r in records] for i in range(n)]


def difference(a: list[dict], b: list[dict], metric: str = "AP") -> Difference | None:
  """The paired difference of two cells' records (same split, same images), or None when
  either lacks per-image results. Equal seed counts: seeds resampled too."""
  if not a or not b or any("_images" not in r for r in a + b):
    return None
  ga, gb = _groups(a), _groups(b)
  if len(a) == len(b) and len(a) > 1:
    return Difference(*R.seed_difference_interval(ga, gb, metric), seeds=True)
  return Difference(*R.difference_interval(ga, gb, metric), seeds=False)


def unpaired_difference(a: list[dict], b: list[dict], metric: str = "AP") -> Difference | None:
  """``a - b`` for cells scored on different images (e.g. two test splits): each resampled
  on its own images, the interval of the difference of the resampled means."""
  if not a or not b or any("_images" not in r for r in a + b):
    return None
  rng = np.random.default_rng(R.BOOTSTRAP_SEED)
  diff = R.bootstrap_means(_groups(a), metric, rng) - R.bootstrap_means(_groups(b), metric, rng)
  lo, hi = np.quantile(diff, [0.025, 0.975])
  value = float(np.mean([r[metric] for r in a]) - np.mean([r[metric] for r in b]))
  return Difference(value, float(lo), float(hi), seeds=False)


def _minus(a: dict, b: dict, metric: str) -> dict:
  return {"scenes": a["scenes"], "frames": a["frames"],
          metric: (np.asarray(a[metric], np.float64) - np.asarray(b[metric], np.float64)).tolist()}


def drop(same: list[dict], other: list[dict], metric: str = "AP") -> list[dict]:
  """Pseudo-records whose per-image values are ``same - other`` seed by seed (a loss of AP
  on the same images), so that two drops can be compared with :func:`difference`."""
  if len(same) != len(other):
    return []
  out = []
  for s, o in zip(same, other):
    if "_images" not in s or "_images" not in o:
      return []
    out.append({metric: s[metric] - o[metric],
                "_images": [_minus(x, y, metric) for x, y in zip(s["_images"], o["_images"])]})
  return out


def verdict(d: Difference | None, sign: int = 1) -> str:
  """'supported' when the interval lies on the claimed side of zero (``sign``), else
  'contradicted' or 'inconclusive'."""
  if d is None:
    return "not measured"
  lo, hi = (d.lo, d.hi) if sign > 0 else (-d.hi, -d.lo)
  if lo > 0:
    return "supported"
  if hi < 0:
    return "contradicted"
  return "inconclusive (the interval holds 0)"


# ------------------------------------------------------------------------ writing


class Book:
  """Accumulates the Markdown and counts the verdicts and difference intervals it reports."""

  def __init__(self, entries: dict[str, Entry]):
    self.entries = entries
    self.lines: list[str] = []
    self.verdicts = 0
    self.differences = 0

  def add(self, *lines: str) -> None:
    self.lines.extend(lines)

  def table(self, header: list[str], rows: list[list[str]]) -> None:
    self.add("| " + " | ".join(header) + " |", "|" + "---|" * len(header))
    self.add(*("| " + " | ".join(r) + " |" for r in rows))
    self.add("")

  def entry(self, name: str) -> Entry | None:
    """The published entry ``name`` with its provenance line added, or None with a line
    saying it is pending and which command makes it."""
    e = self.entries.get(name)
    if e is None:
      self.add(f"*Pending:* `{name}` is not published yet; "
               f"`python -m experiments.book queue --only {name}` makes it.", "")
    else:
      self.source(e)
    return e

  def source(self, e: Entry) -> None:
    p = e.provenance
    cmd = p.get("command", "")
    self.add(f"Command: `{cmd}` at commit `{p.get('commit', '?')[:12]}`; the run that finished "
             f"it: {_hours(p.get('cpu_s'))} CPU-hours, {_hours(p.get('wall_s'))} h wall on "
             f"{_machine(p.get('machine', {}))}.{_cost_text(p)}", "")

  def claim(self, text: str, d: Difference | None, sign: int = 1) -> str:
    self.verdicts += 1
    if d is not None:
      self.differences += 1
    v = verdict(d, sign)
    shown = "" if d is None else f": {d.text()}{'' if d.seeds else ' (images only)'}"
    return f"- {text}{shown} - **{v}**"


def _text(c: Cell | None) -> str:
  return "-" if c is None else c.text()


def _hours(seconds) -> str:
  return "?" if seconds is None else f"{float(seconds) / 3600:.1f}"


def _stage_counts(stage_s: dict) -> str:
  """``"24 train, 84 dump"``: the stages of ``{stage key: seconds}`` by kind, in pipeline order."""
  counts: dict[str, int] = {}
  for key in stage_s:
    counts[plan.kind(key)] = counts.get(plan.kind(key), 0) + 1
  order = {k: i for i, k in enumerate(plan.KINDS)}
  return ", ".join(f"{counts[k]} {k}"
                   for k in sorted(counts, key=lambda k: (order.get(k, len(order)), k)))


def _cost_text(p: dict) -> str:
  """What the entry's parts took, whichever runs computed them (empty for a provenance that
  predates the record)."""
  if "cost_s" not in p:
    return ""
  if "stage_s" in p:
    resumed = len(p.get("resumed", ()))
    return (f" Its stages ({_stage_counts(p['stage_s'])}) took {_hours(p['cost_s'])} h of "
            "stage time, some shared with other entries (the cost section counts each once)"
            + (f"; {resumed} of them {'was' if resumed == 1 else 'were'} stopped and resumed, and "
               "count only the run that finished them, so the figure is a lower bound."
               if resumed else "."))
  return f" Its {p.get('cost_parts', '?')} runs took {_hours(p['cost_s'])} h."


def _machine(m: dict) -> str:
  acc = m.get("accelerator", "none")
  return (f"{m.get('cores', '?')} cores of {m.get('cpu', '?')}, {m.get('memory_gib', '?')} GiB"
          + ("" if acc == "none" else f", {acc}"))


def _paper_cell(method: str, camera: str, split: str) -> str:
  return f"{paper.TABLE_I[method][camera][split][0]:.1f}"


TABLE_I_ROWS = (  # (paper row, our method label); the paper's rows are its own search
  ("Random", RANDOM_PAPER),
  (None, "Random+FAS"),
  ("GG-CNN", "GG-CNN"),
  ("Chu et al.", "Chu et al."),
  ("Fang et al.", f"{FANG} + collision detector"),
  (None, FANG),
  ("RGBD-Grasp", AVN_PAPER),
  (None, AVN),
)
"""Table I's rows: RGBD-Grasp and Random are the paper's search (no occlusion model); the
rows without a paper value are the detector's default search (occlusion-aware) and Fang et
al. without its collision detector."""
TABLE_I_AGAINST = (RANDOM_PAPER, "GG-CNN", "Chu et al.", f"{FANG} + collision detector", FANG)
"""The rows the paper's method is claimed to beat (Fang et al. both ways)."""


def section_header(b: Book) -> None:
  commits = sorted({e.provenance.get("commit", "?") for e in b.entries.values()})
  b.add("# Results", "",
        "**Every number here was measured on graspjax's synthetic benchmark, on CPUs; none on "
        "GraspNet-1Billion. The benchmark has the dataset's layout, cameras and metric but "
        "its own objects and scenes, so what carries over to the paper is orderings and "
        "ratios between methods (who beats whom, by how much relative to the floor), not "
        "absolute AP.**", "",
        "This book is written by `python -m experiments.book write` from the results under "
        "experiments/results/ (made by `python -m experiments.book queue`); do not edit it by "
        "hand.", "")
  if not commits:
    b.add("No canonical entry is published yet: every table below is pending.", "")
  elif len(commits) == 1:
    b.add(f"Every table comes from commit `{commits[0][:12]}`.", "")
  else:
    b.add("**The tables come from more than one commit** ("
          + ", ".join(f"`{c[:12]}`" for c in commits) + "): the entries below name theirs.", "")
  changed = _changed_stage_versions(b.entries)
  if changed:
    b.add("**Stage versions changed since these runs** (" + ", ".join(changed)
          + "): the tables that use those stages no longer describe the code at HEAD; "
          "rerun the queue.", "")


def _changed_stage_versions(entries: dict[str, Entry]) -> list[str]:
  now = stages.stage_versions()
  out = set()
  for e in entries.values():
    then = e.provenance.get("stage_versions")
    if then is None:
      continue
    out |= {f"{k} {then[k]} -> {v}" for k, v in now.items() if k in then and then[k] != v}
  return sorted(out)


def section_table_i(b: Book) -> None:
  b.add("## Table I: the detector against its comparators", "")
  e = b.entry("main_small")
  if e is None:
    return
  for camera in CAMERAS:
    rows = []
    for paper_row, ours in TABLE_I_ROWS:
      cells = [cell(e.select(s, camera=camera, method=ours)) for s in SPLITS]
      if all(c is None for c in cells):
        continue
      row = [ours]
      for s, c in zip(SPLITS, cells):
        row += ["-" if paper_row is None else _paper_cell(paper_row, camera, s),
                _text(c)]
      rows.append(row)
    b.add(f"**{camera}**: AP in the paper / here (mean over seeds [95% interval]).", "")
    b.table(["method"] + [f"{s} {w}" for s in SPLITS for w in ("paper", "here")], rows)
  b.add("Claims of the paper (its method: the AVN with the paper's search; differences of the "
        "mean AP over the three test splits, seeds paired):", "")
  claims = []
  for camera in CAMERAS:
    avn = e.select("mean", camera=camera, method=AVN_PAPER)
    for ours in TABLE_I_AGAINST:
      other = e.select("mean", camera=camera, method=ours)
      if other:
        claims.append(b.claim(f"{camera}: {AVN_PAPER} above {ours}", difference(avn, other)))
    novel = e.select("novel", camera=camera, method=AVN_PAPER)
    seen = e.select("seen", camera=camera, method=AVN_PAPER)
    claims.append(b.claim(f"{camera}: the AVN's AP falls from seen to novel objects",
                          unpaired_difference(seen, novel)))
    default = e.select("mean", camera=camera, method=AVN)
    if default and avn:
      claims.append(b.claim(f"{camera}: beyond the paper, the default search (occlusion-aware) "
                            f"above the paper's", difference(default, avn)))
  b.add(*claims, "")
  random_share = []
  for camera in CAMERAS:
    a = cell(e.select("mean", camera=camera, method=AVN_PAPER))
    r = cell(e.select("mean", camera=camera, method=RANDOM_PAPER))
    if a and r and a.value > 0:
      random_share.append(f"{camera} {100 * r.value / a.value:.0f}% here, "
                          f"{100 * paper.mean_ap('Random', camera) / paper.mean_ap('RGBD-Grasp', camera):.0f}% in the paper")
  if random_share:
    b.add("Random+FAS keeps, of the AVN's mean AP (both with the paper's search): "
          + "; ".join(random_share) + ".", "")


def section_cross(b: Book) -> None:
  b.add("## Cross-camera: trained on one camera, tested on the other", "")
  e = b.entry("cross_small")
  if e is None:
    return
  rows, claims = [], []
  for method, ours in (("Fang et al.", FANG), ("RGBD-Grasp", AVN)):
    for train in CAMERAS:
      for test in CAMERAS:
        c = cell(e.select("mean", method=ours, train_camera=train, test_camera=test))
        p = paper.CROSS[(method, train, test)]
        rows.append([ours, train, test, f"{sum(p) / 3:.1f}", _text(c)])
  b.add("Mean AP over the three test splits, in the paper / here.", "")
  b.table(["method", "train", "test", "paper", "here"], rows)
  for test in CAMERAS:
    other = next(c for c in CAMERAS if c != test)
    drops = {m: drop(e.select("mean", method=m, train_camera=test, test_camera=test),
                     e.select("mean", method=m, train_camera=other, test_camera=test)) for m in (AVN, FANG)}
    claims.append(b.claim(f"tested on {test}: training on {other} costs {FANG} more AP than the AVN",
                          difference(drops[FANG], drops[AVN])))
  b.add(*claims, "")


def section_noise(b: Book) -> None:
  b.add("## Depth noise", "")
  b.add("The paper adds Gaussian noise of an unstated deviation to the test depth: Fang et al. "
        f"loses {paper.mean_ap('Fang et al.', 'realsense') - paper.mean_ap('Fang et al. with noise', 'realsense'):.1f} "
        f"(RealSense) and {paper.mean_ap('Fang et al.', 'kinect') - paper.mean_ap('Fang et al. with noise', 'kinect'):.1f} "
        "(Kinect) mean AP, RGBD-Grasp "
        f"{paper.mean_ap('RGBD-Grasp', 'realsense') - paper.mean_ap('RGBD-Grasp with noise', 'realsense'):.1f} and "
        f"{paper.mean_ap('RGBD-Grasp', 'kinect') - paper.mean_ap('RGBD-Grasp with noise', 'kinect'):.1f}.", "")
  e = b.entry("noise_small")
  if e is None:
    return
  sigmas = sorted({str(r["noise"]) for r in e.records}, key=float)
  modalities = sorted({str(r["modality"]) for r in e.records})
  rows = [[m] + [_text(cell(e.select("mean", modality=m, noise=s))) for s in sigmas]
          for m in modalities]
  b.add("Mean AP over the test splits by the noise's standard deviation (m):", "")
  b.table(["input"] + sigmas, rows)
  claims = []
  for s in sigmas[1:]:
    d = {m: drop(e.select("mean", modality=m, noise="0"), e.select("mean", modality=m, noise=s))
         for m in ("rgb", FANG)}
    claims.append(b.claim(f"noise {s} m: {FANG} loses more AP than the RGB AVN", difference(d[FANG], d["rgb"])))
  b.add(*claims, "")


def section_compute(b: Book) -> None:
  b.add("### Compute: does the gap to Fang et al. close with training?", "")
  e = b.entry("compute_small")
  if e is None:
    return
  rows = []
  for key, recs in _row_groups(e, "budget").items():
    labels = dict(key)
    c = cell(recs)
    rows.append([labels.get("method", "?"), labels.get("budget", "?"), labels.get("images", "?"),
                 _text(c)])
  b.add("RealSense, seed 0; mean AP over the test splits by training budget (images seen).", "")
  b.table(["method", "budget", "training images", "mean AP"], rows)


def section_robot(b: Book) -> None:
  b.add("## The robot trials", "",
        f"The paper: {paper.ROBOT_SINGLE[0]} of {paper.ROBOT_SINGLE[1]} single-object grasps "
        f"({100 * paper.ROBOT_SINGLE[0] / paper.ROBOT_SINGLE[1]:.1f}%) and {paper.ROBOT_CLUTTER[0]} objects "
        f"cleared in {paper.ROBOT_CLUTTER[1]} attempts ({100 * paper.ROBOT_CLUTTER[0] / paper.ROBOT_CLUTTER[1]:.1f}%) "
        "on a UR5. Not testable here: there is no robot. The simulated protocols "
        "(`graspjax simulate-protocol`, docs/simulation.md) stand in: they test the "
        "detectors against each other, not the paper's absolute rates.", "")
  e = b.entry("robot_small")
  if e is None:
    return
  rows = []
  for p in e.provenance.get("pooled", []):
    rows.append([p["protocol"], p["detector"], _rate(p.get("fitting")), _rate(p.get("all"))])
  b.add("Success rate, pooled over three protocol seeds [95% interval resampling seeds, then "
        "objects (single) or scenes (clutter)]:", "")
  b.table(["protocol", "detector", "objects that fit the gripper", "all objects"], rows)


def _rate(r: dict | None) -> str:
  if not r or r.get("rate") is None:
    return "-"
  lo, hi = r["interval"]
  return f"{100 * r['rate']:.1f}% [{100 * lo:.1f}, {100 * hi:.1f}]"


ABLATIONS = (  # (entry, axis, the paper's setting or the default, what it varies)
  ("recipe_small", "recipe", "l2", "the paper's L2 loss, one change of the training at a time"),
  ("ablation_loss_small", "loss", "l2", "the AVH loss"),
  ("ablation_views_angles_small", "V", "60", "views (V) x angles (A)"),
  ("ablation_friction_small", "friction", "0.4", "the label friction threshold"),
  ("ablation_visibility_small", "visibility", "on", "the label visibility filter"),
  ("ablation_encoder_small", "encoder", "tiny", "the encoder"),
  ("ablation_fas_small", "fas_grid", "paper", "the FAS search grid"),
  ("occlusion_small", "fas", study_occlusion.VARIANTS[0][0], "occlusion-aware FAS"),
  ("batch_small", "batch", "8", "the global batch (equal training images)"),
  ("store_small", "input", "PNG", "training from the frame store, augmented on the device"),
)


def section_beyond(b: Book) -> None:
  b.add("## Beyond the paper", "",
        "Each study varies one setting; its rows are the mean AP over the test splits, and "
        "the difference to the reference row is paired over images (and seeds where both "
        "rows have the same ones).", "")
  for name, axis, reference, what in ABLATIONS:
    b.add(f"### {what}", "")
    e = b.entry(name)
    if e is None:
      continue
    groups = _row_groups(e, axis)
    rows = []
    for key, recs in groups.items():
      # the reference row of the same other labels (the same camera: the same images)
      ref = tuple((k, reference if k == axis else v) for k, v in key)
      c = cell(recs)
      d = None if key == ref or ref not in groups else difference(recs, groups[ref])
      if d is not None:
        b.differences += 1
      rows.append([", ".join(f"{k}={v}" for k, v in key), _text(c),
                   "reference" if key == ref else ("-" if d is None else d.text())])
    b.table(["row", "mean AP", f"difference to {axis}={reference}"], rows)


def _set_value(sets, key: str, default):
  """The value ``key=VALUE`` of a row's overrides gives (a Python literal), or ``default``."""
  for o in sets:
    k, _, v = o.partition("=")
    if k == key:
      return float("inf") if v == "Infinity" else ast.literal_eval(v)
  return default


def _fas_matches(fas, sets) -> bool:
  widths = _set_value(sets, "dump.fas.widths", list(fas.widths))
  deltas = _set_value(sets, "dump.fas.deltas", list(fas.deltas))
  thickness = _set_value(sets, "dump.fas.occlusion_thickness", fas.occlusion_thickness)
  return (np.allclose(widths, fas.widths) and np.allclose(deltas, fas.deltas)
          and thickness == fas.occlusion_thickness)


def default_friction_row() -> str:
  """The friction study's row the code's default is (``LabelConfig.friction_threshold``)."""
  return f"{LabelConfig().friction_threshold:g}"


def default_fas_grid_row() -> str | None:
  """The FAS-grid study's row whose widths and offsets are the dump's defaults."""
  fas = DetectorConfig().fas
  return next((k for k, sets in study_ablation_fas.GRIDS.items() if _fas_matches(fas, sets)), None)


def default_occlusion_row() -> str | None:
  """The occlusion study's row that is the dump's default FAS (grid and thickness)."""
  fas = DetectorConfig().fas
  return next((label for label, sets in study_occlusion.VARIANTS if _fas_matches(fas, sets)), None)


DEFAULTS = (  # (entry, axis, where the default lives, the row the code's default is)
  ("ablation_friction_small", "friction", "graspjax.avn.labels.LabelConfig.friction_threshold",
   default_friction_row),
  ("ablation_fas_small", "fas_grid", "graspjax.search.detector.DEFAULT_FAS: widths / deltas",
   default_fas_grid_row),
  ("occlusion_small", "fas", "graspjax.search.detector.DEFAULT_FAS: occlusion_thickness",
   default_occlusion_row),
)


def choose_default(rows: dict[str, list[dict]], current: str) -> tuple[str, str, Difference | None]:
  """The rule the defaults follow, on validation records per row value: the row of the
  highest mean AP replaces ``current`` only when the paired interval of its lead lies above
  zero. Returns ``(chosen row, reason, the best row's difference to current)``."""
  if current not in rows:
    raise KeyError(f"the code's default row {current!r} is not among {sorted(rows)}")
  means = {k: float(np.mean([r["AP"] for r in recs])) for k, recs in rows.items()}
  best = max(means, key=means.get)
  if best == current:
    return current, "the default has the highest validation AP", None
  d = difference(rows[best], rows[current])
  if d is not None and d.lo > 0:
    return best, f"it leads the default by {d.text()} on the validation scenes", d
  lead = "an unmeasured lead" if d is None else f"a lead of {d.text()}, an interval that holds 0"
  return current, f"the best row, {best}, has {lead}", d


def section_defaults(b: Book) -> None:
  b.add("## Defaults chosen on the validation scenes", "",
        "Three settings of the method were fixed before a validation split existed: the label "
        "friction threshold, the FAS grid and the occlusion model. Each is chosen here on the "
        "validation scenes (new scenes of the training objects, never the test scenes): the row "
        "of the highest validation AP replaces the default only when the paired interval of "
        "its lead lies above zero; where a study has several cameras, their records pool.", "")
  rows_out = []
  for name, axis, where, current_row in DEFAULTS:
    current = current_row()
    e = b.entries.get(name)
    if e is None or current is None:
      state = "pending" if e is None else "the code's default is no row of the study"
      rows_out.append([axis, where, current or "-", state, f"`{name}`"])
      continue
    by_value: dict[str, list[dict]] = {}
    for r in e.records:
      if r["split"] == "val":
        by_value.setdefault(str(r[axis]), []).append(r)
    for recs in by_value.values():
      recs.sort(key=lambda r: (str(r.get("camera", "")), str(r.get("seed", ""))))
    if current not in by_value:
      rows_out.append([axis, where, current, "no validation rows (run with split val)", f"`{name}`"])
      continue
    chosen, reason, d = choose_default(by_value, current)
    if d is not None:
      b.differences += 1
    state = (f"keep {current}: {reason}" if chosen == current else
             f"**switch to {chosen}**: {reason}; the code still uses {current}")
    changed = _changed_stage_versions({name: e})
    if changed:  # its rows were made by other behaviour than the code's
      state = (f"ran before stage versions changed ({', '.join(changed)}), so rerun it to "
               f"choose; on its rows: {state}")
    rows_out.append([axis, where, current, state, f"`{name}`"])
  b.table(["setting", "where", "code default", "on the validation scenes", "entry"], rows_out)


def _row_groups(e: Entry, axis: str) -> dict[tuple, list[dict]]:
  """The entry's mean records grouped by their labels other than the seed."""
  groups: dict[tuple, list[dict]] = {}
  for r in e.records:
    if r["split"] != "mean":
      continue
    key = tuple((k, str(v)) for k, v in r.items()
                if k not in R.METRICS and k not in ("trial", "split", "seed") and not k.startswith("_"))
    groups.setdefault(key, []).append(r)
  for recs in groups.values():
    recs.sort(key=lambda r: str(r.get("seed", "")))
  return groups


PERFORMANCE = (  # (file, what, [(label, dotted key[, format])])
  ("pipeline_cpu.json", "input pipeline, images/s per core at the paper's sizes",
   [("PNG path", "png_img_s_per_core"), ("frame store", "store_img_s_per_core"),
    ("store / PNG", "store_over_png")]),
  ("pipeline_cpu.json", "augmentation in the paper's train step (ResNet-50, 384x288)",
   [("crop + resize + jitter, CPU ms per step", "step.augment_alone_cpu_ms"),
    ("share of the step", "step.augment_alone_share_of_step", "{:.2%}"),
    ("step rate, precomputed / augmenting - 1", "step.device_augment_overhead", "{:+.1%}")]),
  ("dump_fused_cpu.json", "graspjax dump, frames/s (small AVN, 320x180 frames)",
   [("fused AVN + detector", "frames_per_s.B_fused_avn_detector"),
    ("whole dump", "frames_per_s.C_graspjax_dump")]),
  ("dump_host_720_cpu.json", "graspjax dump, host side of a 1280x720 frame (ms, one thread)",
   [("PNG decode", "per_frame_one_thread.decode_ms"),
    ("everything else", "per_frame_one_thread.beyond_decode_ms"),
    ("frames/s, 2 readers / 1", "readers_speedup_over_one.2", "{:.2f}x"),
    ("frames/s from a frame store / PNGs, 1 reader", "store_over_png_frames_per_s.1", "{:.2f}x")]),
  ("fas_compare_cpu.json", "FAS at 640x360, ms per image (200 candidates)",
   [("graspjax jit", "sizes.640x360.ms_per_image.A_graspjax_jit"),
    ("numpy, same algorithm", "sizes.640x360.ms_per_image.B_numpy_same_algorithm"),
    ("released search, paper grid", "sizes.640x360.ms_per_image.D_released_paper_grid_10x5")]),
  ("labels_jit_vs_numpy_cpu.json", "AVH rasteriser, ms per GraspNet-scale frame",
   [("jit", "jit_ms_per_frame"), ("numpy twin", "numpy_twin_ms_per_frame"),
    ("ratio", "ratio_numpy_over_jit")]),
  ("evaluate_whole_scenes_cpu_rerun.json", "AP evaluation of two whole scenes, seconds",
   [("graspnetAPI (2 processes)", "official.wall_s_all_scenes"),
    ("graspjax (one process)", "ours_in_one_process.process_wall_s")]),
  ("evaluator_agreement_cpu.json", "our evaluator against graspnetAPI, 40 randomised scenes "
   "(before cone ties were settled; graspnetAPI with SVML's acos)",
   [("images", "images"), ("identical", "identical")]),
  ("evaluator_agreement_c_math_cpu.json", "our evaluator against graspnetAPI, both with the C "
   "library's acos (the tie scene and 10 new ones)", [("images", "images"),
                                                      ("identical", "identical")]),
)


def section_performance(b: Book, bench_dir: Path = BENCHMARKS) -> None:
  b.add("## Performance", "",
        "From the benchmark scripts' JSON (experiments/benchmarks/results/; each file names "
        "its command and machine). CPU figures of a 2-core machine; no GPU figure yet.", "")
  rows = []
  for fname, what, keys in PERFORMANCE:
    path = bench_dir / fname
    if not path.is_file():
      rows.append([what, "pending", fname])
      continue
    data = json.loads(path.read_text())
    values = ", ".join(f"{k[0]} {_dig(data, *k[1:])}" for k in keys)
    rows.append([what, values, fname])
  b.table(["what", "measured", "file"], rows)


def _dig(data: dict, dotted: str, fmt: str = "") -> str:
  """The value at ``dotted`` (keys joined by dots) of a benchmark's JSON, formatted with
  ``fmt`` when given, else with one decimal (floats) or thousands separators; '?' when absent."""
  node = data
  for part in dotted.split("."):
    if not isinstance(node, dict) or part not in node:
      return "?"
    node = node[part]
  if fmt and isinstance(node, (int, float)):
    return fmt.format(node)
  return f"{node:,.1f}" if isinstance(node, float) else f"{node:,}" if isinstance(node, int) else str(node)


def section_method(b: Book) -> None:
  b.add("## How the numbers were made", "",
        "- The benchmark: `graspjax make-dataset --preset small` (docs/benchmark.md): 16 "
        "train and 4 validation scenes of the seen objects, 4 test scenes per split, both "
        "simulated cameras. Test images: 16 frames of each test scene, spread over its 256 "
        "camera poses.",
        "- The studies score the validation scenes beside the test scenes, so that a setting "
        "can be chosen on them; the defaults in force were set before the validation split "
        "existed, on test-scene results (the hand-kept results of commit da63c78, "
        "`git show da63c78:experiments/RESULTS.md`).",
        "- Seeds 0-2 for every trained row unless a table says otherwise.",
        "- Intervals: 95% percentile bootstrap over test scenes and frames within them "
        f"({R.BOOTSTRAP_SAMPLES} resamples); a difference resamples the same images for both "
        "rows and, when both hold the same seeds, the seeds too.",
        f"- Multiplicity: this book reports {b.verdicts} verdicts and {b.differences} "
        "difference intervals, each at 95%; about one in twenty of intervals that hold no "
        "effect would still exclude zero by chance.", "")


def section_cost(b: Book) -> None:
  """What the published entries cost: each stage counted once, by the first entry (queue
  order) that lists it; the runs of an entry that is not a sweep as they are."""
  rows, seen, total, resumed, untimed = [], set(), 0.0, set(), []
  for qe in queue.ENTRIES:
    e = b.entries.get(qe.name)
    if e is None:
      continue
    if "cost_s" not in e.provenance:
      untimed.append(f"`{qe.name}`")
      continue
    p = e.provenance
    if "stage_s" in p:
      own = {k: v for k, v in p["stage_s"].items() if k not in seen}
      seen.update(p["stage_s"])
      secs = sum(v for v in own.values() if v is not None)
      what = _stage_counts(own) or "none of its own"
      resumed.update(k for k in p.get("resumed", ()) if k in own)
    else:
      secs, what = float(p["cost_s"]), f"{p.get('cost_parts', '?')} runs"
    total += secs
    rows.append([f"`{qe.name}`", what, _hours(secs), f"`{p.get('commit', '?')[:12]}`"])
  if not rows:
    return
  b.add("## What the book cost", "",
        "Seconds of each stage's own run (its `result.json`), summed per entry, a stage that "
        "several entries share counted once by the first of them in queue order: wall time on "
        "the machine each entry names, under the load of the engine its command names "
        "(`local:2`: two stages side by side). A stage that a stop interrupted and a later "
        "run resumed counts only the run that finished it"
        + (f" ({len(resumed)} here: the total is a lower bound)" if resumed else "")
        + ". `python -m experiments.book plan` estimates what is still to run."
        + (f" Left out, published without stage times: {', '.join(untimed)}."
           if untimed else ""), "")
  b.table(["entry", "stages (its own)", "stage hours", "commit"],
          rows + [["total", "", _hours(total), ""]])


def render(entries: dict[str, Entry] | None = None, bench_dir: Path = BENCHMARKS) -> str:
  """The book's Markdown."""
  b = Book(load_entries() if entries is None else entries)
  section_header(b)
  section_table_i(b)
  section_compute(b)
  section_cross(b)
  section_noise(b)
  section_robot(b)
  section_beyond(b)
  section_defaults(b)
  section_performance(b, bench_dir)
  section_cost(b)
  section_method(b)
  return "\n".join(b.lines).rstrip() + "\n"


def write(path: Path = BOOK) -> bool:
  """Rewrite the book; True when it changed."""
  text = render()
  old = path.read_text() if path.is_file() else None
  if text != old:
    atomic_write_bytes(path, text.encode())
  return text != old
