"""Ablation: encoder depth (ResNet-18 / 34 / 50; the tiny encoder at CPU scale).

  graspjax sweep experiments/configs/study_ablation_encoder.py:small
"""

from graspjax.sweep import Axis, AxisValue, PlotSpec, StudyConfig, TableSpec, Trial  # noqa: F401

from experiments.configs import study_common as common


def get_config(scale: str = "small") -> StudyConfig:
  encoders = ("resnet18", "resnet34", "resnet50") if scale == "graspnet" else ("tiny", "resnet18")
  return StudyConfig(
    name=f"ablation_encoder_{scale}",
    description="AVN(RGB)+FAS with each encoder.",
    base=common.base(scale),
    axes=(Axis("encoder", tuple(AxisValue(e, common.train_set("encoder", e)) for e in encoders)),),
    tables=(TableSpec("AP by encoder", rows=("encoder",), cols=("split", "metric"),
                      metrics=("AP",)),),
    paper="The paper uses a ResNet-50 encoder.",
  )
