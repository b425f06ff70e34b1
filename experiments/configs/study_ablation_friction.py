"""Ablation: the label friction threshold (ground-truth grasps kept with mu <= threshold).

  graspjax sweep experiments/configs/study_ablation_friction.py:small
"""

import dataclasses
from graspjax.sweep import Axis, AxisValue, PlotSpec, StudyConfig, TableSpec, Trial  # noqa: F401

from experiments.configs import study_common as common


def get_config(scale: str = "small") -> StudyConfig:
  return StudyConfig(
    name=f"ablation_friction_{scale}",
    description="AVN(RGB)+FAS trained on AVH labels from grasps with friction "
    "coefficient mu <= threshold (lower = stricter).",
    # the grasp tables keep mu <= 0.8 (the loosest threshold); the labels then filter
    base=dataclasses.replace(common.base(scale), tables_set=("friction_threshold=0.8",)),
    axes=(Axis("friction", tuple(AxisValue(f"{m:g}", common.train_set("friction", m))
                                 for m in (0.2, 0.4, 0.8))), common.seed_axis()),
    tables=(TableSpec("AP by label friction threshold", rows=("friction",),
                      cols=("split", "metric"), metrics=("AP",)),),
  )
