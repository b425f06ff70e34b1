"""Score a dump folder and write the official outputs: what ``graspjax evaluate``, the sweep
and the demo call.

:func:`score_dump` selects the frames, runs :func:`graspjax.evaluation.evaluator.evaluate_scene`
per scene (inline, or spread over an :mod:`graspjax.engines` engine: one task per scene),
builds the summary (:func:`graspjax.evaluation.report.build_summary`) and, with ``out``,
writes ``res.npy``, ``summary.json``, ``per_object.json`` and ``per_mu.json``.

Before scoring, a dump's own record (``DUMP/dump_config.json``, written by ``graspjax
dump``) is checked against the request (:func:`check_dump_record`): another camera,
another dataset or frames the dump never selected are refused, naming both values. After
scoring, grasp rows outside the gripper's range or in the wrong unit
(:func:`graspjax.evaluation.evaluator.suspect_rows`) are reported once per dump, with
their counts (``summary["suspect_rows"]``).
"""

from __future__ import annotations

import dataclasses
import json
import re
import sys
import time
import warnings
from pathlib import Path
from typing import Sequence

import numpy as np
from tqdm import tqdm

from graspjax import config as config_lib
from graspjax import engines, outputs
from graspjax import io as io_lib
from graspjax.data.graspnet import GraspNetDataset
from graspjax.evaluation import evaluator as ev
from graspjax.evaluation import report


def select_frames(dataset, scenes: Sequence[int], frames: int = 0, frame_stride: int = 1) -> list[int]:
  """The frames scored per scene: ``0, S, ..., (frames - 1) * S`` (``frames > 0``) or every
  annotated frame of the first scene (``NNNN.xml`` under its ``annotations/``)."""
  if frames < 0 or frame_stride < 1:
    raise ev.EvaluationError(f"frames must be >= 0 and frame_stride >= 1, got {frames}, {frame_stride}")
  if frames:
    return list(range(0, frames * frame_stride, frame_stride))
  ann = dataset.camera_dir(scenes[0]) / "annotations"
  found = sorted(int(p.stem) for p in ann.glob("*.xml") if re.fullmatch(r"\d{4}", p.stem))
  if not found:
    raise ev.EvaluationError(f"{ann}: no NNNN.xml annotation files")
  return found


def _selection_covers(selection: dict, frame: int) -> bool:
  """Whether a dump run's ``{"frames": N, "frame_stride": S}`` selected ``frame``."""
  n, stride = int(selection.get("frames", 0)), max(int(selection.get("frame_stride", 1)), 1)
  return n == 0 or (frame % stride == 0 and frame // stride < n)


def check_dump_record(dataset, dump: str | Path, frame_ids: Sequence[int]) -> None:
  """Refuse to score a dump whose ``dump_config.json`` says it was made for something else.

  Checks, when the record holds them: its ``camera`` against ``dataset.camera``, its
  ``inputs.dataset`` digest against the evaluated dataset's
  (:func:`graspjax.outputs.dataset_digest`), and its ``selections`` (the frames of every
  dump run into the folder) against ``frame_ids``. A dump without a record (made by
  another tool) is not checked.

  Raises: :class:`graspjax.evaluation.evaluator.EvaluationError` naming both values.
  """
  path = Path(dump) / "dump_config.json"
  if not path.is_file():
    return
  try:
    record = json.loads(path.read_text())
  except json.JSONDecodeError as e:
    raise ev.EvaluationError(f"{path}: not readable JSON ({e}); expected the record graspjax dump "
                             "writes (remove it to score the dump unchecked)") from e
  if not isinstance(record, dict):
    raise ev.EvaluationError(f"{path}: expected a JSON object (the record graspjax dump writes)")
  camera = record.get("camera")
  if camera and camera != dataset.camera:
    raise ev.EvaluationError(f"{path} records camera {camera!r}, but --camera {dataset.camera} was "
                             f"asked for: score it with --camera {camera}, or pass the dump of "
                             f"{dataset.camera}")
  recorded = (record.get("inputs") or {}).get("dataset")
  if recorded:
    here = outputs.dataset_digest(dataset.root)
    if here != recorded:
      raise ev.EvaluationError(
        f"{path} records dataset {record.get('dataset_root', '(path not recorded)')} with digest "
        f"{recorded}, but --dataset {dataset.root} has digest {here}: the dump was made from "
        "other data; score it on the dataset it was made from")
  selections = record.get("selections")
  if selections:
    outside = [f for f in frame_ids if not any(_selection_covers(x, f) for x in selections)]
    if outside:
      held = "; ".join(f"--frames {x.get('frames', 0)} --frame-stride {x.get('frame_stride', 1)}"
                       for x in selections)
      shown = ", ".join(f"{f:04d}" for f in outside[:5]) + (" ..." if len(outside) > 5 else "")
      raise ev.EvaluationError(
        f"{path} records frames {held}, but {len(outside)} of the {len(frame_ids)} frames asked "
        f"for were never dumped ({shown}): pass the dump's --frames/--frame-stride, or dump "
        "those frames first")


def report_suspect_rows(results, dump) -> dict:
  """Sum the scenes' :attr:`SceneResult.suspect_rows` and print one warning for the dump
  (stderr) when any row is outside the gripper's range; returns the sums."""
  total: dict = {}
  for r in results:
    for reason, n in getattr(r, "suspect_rows", {}).items():
      total[reason] = total.get(reason, 0) + int(n)
  order = {reason: i for i, reason in enumerate(ev.SUSPECT_REASONS)}
  total = dict(sorted(total.items(), key=lambda kv: order.get(kv[0], len(order))))
  if total:
    parts = ", ".join(f"{n} with {reason}" for reason, n in total.items())
    print(f"WARNING: {dump}: grasp rows outside the gripper's range or in the wrong unit: {parts} "
          "(scored anyway, as graspnetAPI does; widths are clipped to 0.10 m)", file=sys.stderr)
  return total


@dataclasses.dataclass(frozen=True)
class _SceneJob:
  root: str
  camera: str
  dump: str
  scene: int
  frames: tuple[int, ...]
  config: ev.EvalConfig
  missing_as_empty: bool


def _score_scene(job: _SceneJob):
  with warnings.catch_warnings():
    warnings.simplefilter("ignore", UserWarning)
    return ev.evaluate_scene(GraspNetDataset(job.root, job.camera), job.dump, job.scene,
                             list(job.frames), job.config, job.missing_as_empty)


def per_image(results, frame_ids) -> dict:
  """Per test split, every image's AP / AP0.8 / AP0.4 (percent): ``{split: {"scenes": [...],
  "frames": [...], "AP": [[per frame] per scene], ...}}``, what bootstrap intervals over
  scenes and frames need (:func:`graspjax.sweep.results.bootstrap_interval`)."""
  mu = list(ev.MU_LIST)
  out = {}
  for name, rng in report.SPLIT_RANGES.items():
    rs = [r for r in results if r.scene in rng]
    if not rs:
      continue
    p = np.stack([r.precision for r in rs])  # (scenes, frames, top_k, mu)
    out[name] = {"scenes": [int(r.scene) for r in rs], "frames": [int(f) for f in frame_ids],
                 "AP": np.round(100 * p.mean((2, 3)), 6).tolist(),
                 "AP0.8": np.round(100 * p[..., mu.index(0.8)].mean(2), 6).tolist(),
                 "AP0.4": np.round(100 * p[..., mu.index(0.4)].mean(2), 6).tolist()}
  return out


def score_dump(dataset, dump: str | Path, scenes: Sequence[int], frames: int = 0, frame_stride: int = 1,
               config: ev.EvalConfig = ev.EvalConfig(), out: str | Path | None = None,
               missing_as_empty: bool = False, progress: bool = True, engine=None) -> dict:
  """Score ``dump`` on ``scenes`` of ``dataset`` (a GraspNetDataset); returns the summary.

  The summary is :func:`graspjax.evaluation.report.build_summary`'s (AP / AP0.8 / AP0.4 in
  percent overall, ``per_split``, ``per_scene``, ``per_mu``, ``per_object``, ``outcomes``)
  plus ``per_image``, ``suspect_rows`` (:func:`report_suspect_rows`), ``seconds``,
  ``config``, ``dump`` and ``dataset``. ``engine`` (see
  :func:`graspjax.engines.make_engine`) spreads the scenes over processes or a Ray cluster;
  None scores them here, one after another.

  With ``out``, the folder is locked while scoring (:func:`graspjax.io.folder_lock`; a
  second writer is refused naming the first one's pid) and the files are written as a
  set, ``summary.json`` last (:func:`graspjax.evaluation.report.write_outputs`).

  Raises: :class:`graspjax.evaluation.evaluator.EvaluationError` for a dump whose record
  does not fit the request (:func:`check_dump_record`) or a missing dump file.
  """
  scenes = list(scenes)
  if not scenes:
    raise ev.EvaluationError(f"{dataset.root}: no scenes selected")
  frame_ids = select_frames(dataset, scenes, frames, frame_stride)
  check_dump_record(dataset, dump, frame_ids)
  if out:
    with io_lib.folder_lock(out, "--out"):
      return _score(dataset, dump, scenes, frame_ids, config, out, missing_as_empty, progress,
                    engine)
  return _score(dataset, dump, scenes, frame_ids, config, None, missing_as_empty, progress, engine)


def _score(dataset, dump, scenes, frame_ids, config, out, missing_as_empty, progress,
           engine) -> dict:
  """:func:`score_dump` once the frames are known (and ``out`` locked)."""
  start = time.perf_counter()
  engine = engines.make_engine(engine)
  if engine.workers == 1:
    results = ev.evaluate(dataset, dump, scenes, frame_ids, config, missing_as_empty, progress=progress)
  else:
    if not missing_as_empty:
      ev.check_dumps(dump, scenes, dataset.camera, frame_ids)
    jobs = [_SceneJob(str(dataset.root), dataset.camera, str(dump), s, tuple(frame_ids), config,
                      missing_as_empty) for s in scenes]
    with tqdm(total=len(jobs), desc="evaluate", unit="scene", disable=not progress) as bar:
      results = engines.run_all(engine, _score_scene, jobs, bar)
  summary = report.build_summary(results, dataset.camera, frame_ids)
  summary["per_image"] = per_image(results, frame_ids)
  summary["suspect_rows"] = report_suspect_rows(results, dump)
  summary["seconds"] = time.perf_counter() - start
  summary["config"] = config_lib.to_dict(config)
  summary["dump"] = str(Path(dump).resolve())
  summary["dataset"] = str(Path(dataset.root).resolve())
  if out:
    summary["files"] = {k: str(v) for k, v in report.output_paths(out).items()}
    report.write_outputs(out, results, summary)
  return summary
