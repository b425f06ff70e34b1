"""Summaries of evaluator results: AP tables, per-split / per-mu / per-object breakdowns, files."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from graspjax.evaluation.evaluator import MU_LIST, summarize
from graspjax.io import atomic_save_npy, atomic_write_bytes
from graspjax.label_grid import SPLIT_ALIASES, SPLITS

SPLIT_RANGES = {**{short: SPLITS[name] for short, name in SPLIT_ALIASES.items()}, "val": SPLITS["val"]}
"""Scene ids of each split a summary reports: the three test splits and the validation split."""


def per_mu(precision: np.ndarray) -> dict:
  """Mean P@k (in %) per friction coefficient: ``{"0.2": ..., ..., "1.2": ...}``."""
  p = np.asarray(precision)
  return {f"{mu:.1f}": float(100 * p[..., j].mean()) for j, mu in enumerate(MU_LIST)}


def per_object(results) -> dict:
  """Per model id: kept grasps, collision / empty rates, force-closure rate at each mu."""
  stats: dict = {}
  for r in results:
    for img in r.images:
      for o in np.unique(img.object):
        sel = img.object == o
        key = f"{int(r.object_ids[o]):03d}"
        s = stats.setdefault(key, {"grasps": 0, "collision": 0, "empty": 0,
                                   **{f"fc@{mu:.1f}": 0 for mu in MU_LIST}})
        s["grasps"] += int(sel.sum())
        s["collision"] += int((img.collision[sel] & ~img.empty[sel]).sum())
        s["empty"] += int(img.empty[sel].sum())
        for mu in MU_LIST:
          s[f"fc@{mu:.1f}"] += int(((img.mu[sel] > 0) & (img.mu[sel] <= mu + 1e-9)).sum())
  out = {}
  for key in sorted(stats):
    s = stats[key]
    n = max(s["grasps"], 1)
    out[key] = {"grasps": s["grasps"], "collision_rate": s["collision"] / n,
                "empty_rate": s["empty"] / n,
                **{k: v / n for k, v in s.items() if k.startswith("fc@")}}
  return out


def outcomes(objects: dict) -> dict:
  """What happened to the scored grasps, over all objects of a :func:`per_object` dict:
  ``grasps`` and the rates of ``collision`` (with the scene models or the table), ``empty``
  (too few model points between the fingers) and ``fc@mu`` (force closure at that friction
  coefficient; the rest of the non-colliding, non-empty grasps failed force closure)."""
  n = sum(o["grasps"] for o in objects.values())
  if not n:
    return {"grasps": 0}
  keys = ["collision_rate", "empty_rate"] + [f"fc@{mu:.1f}" for mu in MU_LIST]
  return {"grasps": n, **{k: sum(o[k] * o["grasps"] for o in objects.values()) / n for k in keys}}


def build_summary(results, camera: str, frames) -> dict:
  """The JSON summary: overall, per scene, per split (seen/similar/novel), per mu, per object."""
  precision = np.stack([r.precision for r in results])
  scenes = [r.scene for r in results]
  per_scene = {f"{r.scene:04d}": summarize(r.precision) for r in results}
  per_split = {}
  for name, rng in SPLIT_RANGES.items():
    idx = [i for i, s in enumerate(scenes) if s in rng]
    if idx:
      per_split[name] = {**summarize(precision[idx]), "scenes": len(idx)}
  bad = {f"{r.scene:04d}": {str(k): v for k, v in r.bad_rows.items()} for r in results if r.bad_rows}
  objects = per_object(results)
  return {
    "camera": camera,
    "scenes": scenes,
    "frames": len(list(frames)),
    **summarize(precision),
    "per_split": per_split,
    "per_scene": per_scene,
    "per_mu": per_mu(precision),
    "per_object": objects,
    "outcomes": outcomes(objects),
    "dropped_rows": bad,
  }


def format_table(summary: dict) -> str:
  """A plain-text table of AP / AP0.8 / AP0.4 per scene, split and overall."""
  lines = [f"camera {summary['camera']}, {len(summary['scenes'])} scene(s) x "
           f"{summary['frames']} frame(s)", f"{'':14s} {'AP':>8s} {'AP0.8':>8s} {'AP0.4':>8s}"]
  for key, s in summary["per_scene"].items():
    lines.append(f"scene {key:8s} {s['AP']:8.2f} {s['AP0.8']:8.2f} {s['AP0.4']:8.2f}")
  for key, s in summary["per_split"].items():
    lines.append(f"{key:14s} {s['AP']:8.2f} {s['AP0.8']:8.2f} {s['AP0.4']:8.2f}")
  lines.append(f"{'all':14s} {summary['AP']:8.2f} {summary['AP0.8']:8.2f} {summary['AP0.4']:8.2f}")
  lines.append("AP per mu: " + "  ".join(f"{k}: {v:.2f}" for k, v in summary["per_mu"].items()))
  o = summary.get("outcomes", {})
  if o.get("grasps"):
    lines.append(f"{o['grasps']} scored grasps: {100 * o['collision_rate']:.1f}% collide, "
                 f"{100 * o['empty_rate']:.1f}% empty, force closure at mu <= 0.4 / 0.8 / 1.2: "
                 f"{100 * o['fc@0.4']:.1f}% / {100 * o['fc@0.8']:.1f}% / {100 * o['fc@1.2']:.1f}%")
  if summary["dropped_rows"]:
    n = sum(sum(v.values()) for v in summary["dropped_rows"].values())
    lines.append(f"WARNING: {n} dump row(s) with NaN/inf or an improper rotation were dropped "
                 "(see dropped_rows in summary.json)")
  return "\n".join(lines)


OUTPUT_FILES = ("res.npy", "scene_ids.npy", "per_object.json", "per_mu.json", "summary.json")
"""The files of an evaluation folder, in the order :func:`write_outputs` writes them:
``summary.json`` last, as the set's completion marker."""


def output_paths(out_dir) -> dict:
  """``{name: out_dir / name}`` for each of :data:`OUTPUT_FILES`."""
  return {k: Path(out_dir) / k for k in OUTPUT_FILES}


def is_complete(out_dir) -> bool:
  """Whether ``out_dir`` holds a complete result set (its ``summary.json`` exists: the
  marker :func:`write_outputs` writes last). A folder holding only some of the files is an
  interrupted write (a full disk, a kill): treat it as absent and score again."""
  return (Path(out_dir) / "summary.json").is_file()


def write_outputs(out_dir, results, summary: dict) -> dict:
  """Write ``res.npy`` (scenes, frames, 50, 6), ``scene_ids.npy``, ``per_object.json``,
  ``per_mu.json`` and ``summary.json`` under ``out_dir``, as a set.

  Each file is written atomically; ``summary.json``, the set's completion marker
  (:func:`is_complete`), is removed first and written last, so a write that fails
  half-way (``ENOSPC``: a :class:`graspjax.io.WriteError` naming the file) leaves a folder
  without it, which reads as absent, never one that mixes two runs or looks complete.

  Returns: the paths, ``{name: Path}``.
  """
  paths = output_paths(out_dir)
  paths["summary.json"].unlink(missing_ok=True)
  res = np.stack([r.precision for r in results])
  atomic_save_npy(paths["res.npy"], res)
  atomic_save_npy(paths["scene_ids.npy"], np.asarray(summary["scenes"]))
  for key, obj in (("per_object.json", summary["per_object"]), ("per_mu.json", summary["per_mu"]),
                   ("summary.json", summary)):
    atomic_write_bytes(paths[key], json.dumps(obj, indent=2).encode())
  return paths
