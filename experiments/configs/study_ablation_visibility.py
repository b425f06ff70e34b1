"""Ablation: the label visibility filter (drop ground-truth grasps hidden behind the depth).

  graspjax sweep experiments/configs/study_ablation_visibility.py:small
"""

from graspjax.sweep import Axis, AxisValue, PlotSpec, StudyConfig, TableSpec, Trial  # noqa: F401

from experiments.configs import study_common as common


def get_config(scale: str = "small") -> StudyConfig:
  return StudyConfig(
    name=f"ablation_visibility_{scale}",
    description="AVN(RGB)+FAS trained with and without the visibility filter on the labels.",
    base=common.base(scale),
    axes=(Axis("visibility", (AxisValue("on", common.train_set("visibility", True)),
                              AxisValue("off", common.train_set("visibility", False)))),
          common.seed_axis()),
    tables=(TableSpec("AP by visibility filter", rows=("visibility",), cols=("split", "metric"),
                      metrics=("AP",)),),
    paper="The released code labels with all grasps, occluded ones included.",
  )
