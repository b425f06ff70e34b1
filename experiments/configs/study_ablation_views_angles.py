"""Ablation: number of views V x number of in-plane angles A (AVH channels = V * A).

  graspjax sweep experiments/configs/study_ablation_views_angles.py:small
"""

from graspjax.sweep import Axis, AxisValue, PlotSpec, StudyConfig, TableSpec, Trial  # noqa: F401

from experiments.configs import study_common as common


def get_config(scale: str = "small") -> StudyConfig:
  views = (30, 60, 120) if scale == "graspnet" else (20, 60)
  angles = (6, 12) if scale == "graspnet" else (3, 6)
  return StudyConfig(
    name=f"ablation_views_angles_{scale}",
    description="AVN(RGB)+FAS with V views x A angles (the labels use the same V, A).",
    base=common.base(scale),
    axes=(Axis("V", tuple(AxisValue(str(v), common.train_set("num_views", v)) for v in views)),
          Axis("A", tuple(AxisValue(str(a), common.train_set("num_angles", a)) for a in angles))),
    tables=(TableSpec("AP (mean of splits): V x A", rows=("V",), cols=("A",), metrics=("AP",),
                      splits=("mean",)),),
    plots=(PlotSpec("views_angles", kind="heatmap", rows="V", cols="A", metric="AP"),),
    paper="The paper uses V=60, A=6 (360 classes).",
  )
