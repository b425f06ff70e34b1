"""Ablation: AVH loss, L2 (paper) vs sigmoid BCE vs focal.

  graspjax sweep experiments/configs/study_ablation_loss.py:small
"""

from graspjax.sweep import Axis, AxisValue, PlotSpec, StudyConfig, TableSpec, Trial  # noqa: F401

from experiments.configs import study_common as common


def get_config(scale: str = "small") -> StudyConfig:
  return StudyConfig(
    name=f"ablation_loss_{scale}",
    description="AVN(RGB)+FAS trained with each AVH loss.",
    base=common.base(scale),
    axes=(Axis("loss", tuple(AxisValue(k, common.train_set("loss", k))
                             for k in ("l2", "bce", "focal"))), common.seed_axis()),
    tables=(TableSpec("AP by loss", rows=("loss",), cols=("split", "metric"), metrics=("AP",)),),
    paper="The paper trains with L2 between predicted and ground-truth AVH.",
  )
