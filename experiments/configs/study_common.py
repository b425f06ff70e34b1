"""Shared pieces of the study configs (a helper: it defines no get_config()).

Every study file takes one argument, the scale (``graspjax sweep
experiments/configs/study_NAME.py:SCALE``):

* ``small`` (default): the synthetic ``small`` benchmark, CPU-scale training
  (``experiments/configs/train_small.py``); the dataset is built on first use.
* ``tiny``: the synthetic ``tiny`` benchmark and ``train_tiny.py``, minutes on a laptop.
* ``graspnet``: GraspNet-1Billion at ``$GRASPNET_ROOT`` (default ``data/graspnet``) with
  the paper's setting (``train_graspnet.py``: ResNet-50, V=60, A=6, 60k steps), both
  cameras; meant for accelerators.

The TrainConfig field names the studies override are collected in ``TRAIN`` below, so
a rename in graspjax/avn/trainer.py is a one-line change here. The train stage itself sets the
config's ``data.camera``, ``data.dataset``, ``data.tables`` and ``seed``
(graspjax/sweep/stages.py).
"""

from __future__ import annotations

import os
from pathlib import Path

from graspjax.sweep import AxisValue, ExperimentConfig

SCALES = ("tiny", "small", "graspnet")
CAMERAS = ("realsense", "kinect")

# dotted TrainConfig fields (graspjax/avn/trainer.py) the studies set
TRAIN = {
  "camera": "data.camera",
  "seed": "seed",
  "modality": "model.modality",
  "encoder": "model.encoder",
  "num_views": ("model.num_views", "labels.num_views"),
  "num_angles": ("model.num_angles", "labels.num_angles"),
  "loss": "loss.kind",
  "friction": "labels.friction_threshold",
  "visibility": "labels.visibility",
}


def train_set(name: str, value) -> tuple[str, ...]:
  """``train.FIELD=value`` overrides for the named TrainConfig knob (see ``TRAIN``)."""
  fields = TRAIN[name]
  fields = (fields,) if isinstance(fields, str) else fields
  text = str(value).lower() if isinstance(value, bool) else value
  return tuple(f"train.{f}={text}" for f in fields)


TRAIN_RGB = (f"{TRAIN['modality']}=rgb",)
"""``ExperimentConfig.train_set`` of the main study's AVN(RGB) rows: a study whose base
sets it shares that trained model through the stage store."""


def base(scale: str) -> ExperimentConfig:
  """The base experiment of every study at ``scale`` (see the module docstring)."""
  if scale not in SCALES:
    raise ValueError(f"study scale must be one of {SCALES}, got {scale!r}")
  if scale == "graspnet":
    return ExperimentConfig(
      dataset=os.environ.get("GRASPNET_ROOT", "data/graspnet"), dataset_preset="",
      train_config="experiments/configs/train_graspnet.py")
  return ExperimentConfig(
    dataset=f"data/synthetic_{scale}", dataset_preset=scale,
    train_config=f"experiments/configs/train_{scale}.py")


PAPER_SEARCH = ("dump.fas.occlusion_thickness=0.0",)
"""The paper's Fast Analytic Search (:data:`graspjax.search.detector.PAPER_FAS`): the
detector's default with the occlusion model off."""
PAPER_SEARCH_LABEL = "(the paper's search)"


def methods() -> tuple[AxisValue, ...]:
  """The paper's main-table rows: AVN(RGB)+FAS and Random+FAS; the planar control row (the
  same AVN restricted to the classes a rectangle grasp can be, graspnetAPI's 8.11-degree cone
  around the camera axis: it separates "planar" from "this network"); Random+FAS with its
  candidates restricted to the workspace, as the authors' released code restricts them:
  the cells above the table plane fitted to the frame's depth (no ground truth) and the
  cells of the ground-truth segmentation (uses ground truth); plus two ground-truth
  orientation oracles: GT-AVH+FAS (binary AVH: every labelled (cell, class) with the same
  score, so the grasps reach the metric in random order) and GT-AVH(mu-ranked)+FAS (AVH
  graded by the best friction coefficient of each (cell, class): the ranked oracle).
  Every FAS row searches with the detector's default (occlusion-aware,
  :data:`graspjax.search.detector.DEFAULT_FAS`); AVN(RGB)+FAS and Random+FAS also run with
  the paper's own search (no occlusion model): the rows the results book sets beside the
  paper's Table I."""
  return (AxisValue("AVN(RGB)+FAS", ("source=avn",) + train_set("modality", "rgb")),
          AxisValue(f"AVN(RGB)+FAS {PAPER_SEARCH_LABEL}",
                    ("source=avn",) + PAPER_SEARCH + train_set("modality", "rgb")),
          AxisValue("AVN(RGB, planar views)+FAS",
                    ("source=avn", "dump.planar_cone_deg=8.11") + train_set("modality", "rgb")),
          AxisValue("Random+FAS", ("source=random",)),
          AxisValue(f"Random+FAS {PAPER_SEARCH_LABEL}", ("source=random",) + PAPER_SEARCH),
          AxisValue("Random+FAS (workspace: plane)",
                    ("source=random", "dump.frame.workspace=plane")),
          AxisValue("Random+FAS (workspace: GT, uses ground truth)",
                    ("source=random", "dump.frame.workspace=gt")),
          AxisValue("GT-AVH+FAS", ("source=gt",)),
          AxisValue("GT-AVH(mu-ranked)+FAS", ("source=gt", "dump.labels.value=friction")))


COMPARATORS = (("pointnet", "Fang et al. (point cloud)"), ("ggcnn", "GG-CNN"), ("chu", "Chu et al."))
"""The paper's comparators (dump source, row label); each trains from
``experiments/configs/train_<source>_<scale>.py``."""


def comparator_overrides(source: str, scale: str) -> tuple[str, ...]:
  """The overrides of a comparator row: its dump source and its train config at ``scale``."""
  path = Path(__file__).with_name(f"train_{source}_{scale}.py")
  if not path.is_file():
    raise FileNotFoundError(f"{path} does not exist: no {source} config at scale {scale!r}")
  return (f"source={source}", f"train_config=experiments/configs/{path.name}")


def comparator_row(source: str, scale: str) -> AxisValue | None:
  """The plain row of one comparator at ``scale`` (None when it has no config there)."""
  label = dict(COMPARATORS)[source]
  return next((v for v in comparators(scale) if v.label == label), None)


def comparators(scale: str) -> tuple[AxisValue, ...]:
  """The comparator rows whose train config exists at ``scale`` (``graspnet`` has the
  point-cloud one only): Fang et al. as the baseline's test.py runs it (without and with
  its model-free collision detector, one trained model), GG-CNN and Chu et al. (trained
  from scratch on our rectangle labels, scored through graspnetAPI's rectangle rule)."""
  rows = []
  for source, label in COMPARATORS:
    if not Path(__file__).with_name(f"train_{source}_{scale}.py").is_file():
      continue
    rows.append(AxisValue(label, comparator_overrides(source, scale)))
    if source == "pointnet":
      rows.append(AxisValue(f"{label} + collision detector", comparator_overrides(source, scale)
                            + ("dump.decode.collision_detection=true",)))
  return tuple(rows)


def fang_orientations_row(scale: str) -> AxisValue | None:
  """Fang et al.'s orientations + FAS (dump source ``pointnet_fas``,
  :mod:`graspjax.pointnet.hybrid`): the point-cloud comparator's grasps turned into an AVH on
  the grid of the scale's AVN and searched by our FAS. Its network is the comparator row's
  (the same train config, so the same train stage: no extra training); None when the scale
  has no point-cloud config."""
  row = comparator_row("pointnet", scale)
  if row is None:
    return None
  kept = tuple(o for o in row.overrides if not o.startswith("source="))
  return AxisValue("Fang orientations + FAS", ("source=pointnet_fas",) + kept
                   + (f"avh_grid_config={base(scale).train_config}",))


SEEDS = (0, 1, 2)
"""Every trained row of the main, cross-domain, noise, loss, FAS-grid, visibility and friction
studies runs with these seeds (the same seeds seed the random candidates and tie breaks);
tables average the seeds and give bootstrap intervals over test scenes and frames."""


def seed_axis(seeds=SEEDS) -> "Axis":
  """The ``seed`` axis (not a table row or column: tables average over it)."""
  from graspjax.sweep import Axis  # noqa: PLC0415

  return Axis("seed", tuple(AxisValue(str(s), (f"seed={s}",)) for s in seeds))


def camera_values(field: str = "both") -> tuple[AxisValue, ...]:
  """One axis value per camera setting train and test camera (``both``) or one of them."""
  keys = {"both": ("train_camera", "test_camera"), "train": ("train_camera",),
          "test": ("test_camera",)}[field]
  return tuple(AxisValue(c, tuple(f"{k}={c}" for k in keys)) for c in CAMERAS)
