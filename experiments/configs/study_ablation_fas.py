"""Ablation: the FAS search grid (widths x approach offsets), one trained AVN.

All trials share one trained model; only the dump stage's FAS grid changes. Every grid
searches with the detector's default occlusion model
(:data:`graspjax.search.detector.DEFAULT_FAS`; study_occlusion.py varies that model).

  graspjax sweep experiments/configs/study_ablation_fas.py:small
"""

import dataclasses
from graspjax.sweep import Axis, AxisValue, PlotSpec, StudyConfig, TableSpec, Trial  # noqa: F401

from experiments.configs import study_common as common

GRIDS = {
  "paper": ("dump.fas.widths=[0.01,0.02,0.03,0.04,0.05,0.06,0.07,0.08,0.09,0.10]",
            "dump.fas.deltas=[-0.02,-0.01,0.0,0.01,0.02]"),
  "width0.10": ("dump.fas.widths=[0.10]", "dump.fas.deltas=[-0.02,-0.01,0.0,0.01,0.02]"),
  "coarse": ("dump.fas.widths=[0.02,0.04,0.06,0.08,0.10]", "dump.fas.deltas=[-0.02,0.0,0.02]"),
  "no_offset": ("dump.fas.widths=[0.01,0.02,0.03,0.04,0.05,0.06,0.07,0.08,0.09,0.10]",
                "dump.fas.deltas=[0.0]"),
}


def get_config(scale: str = "small") -> StudyConfig:
  return StudyConfig(
    name=f"ablation_fas_{scale}",
    description="FAS width/offset grids: the paper's 10 widths x 5 offsets, the released "
    "code's single 0.10 m width, a coarse grid, and no offset search (each with the "
    "detector's default occlusion model).",
    # the main study's RGB model (same train stage: trained once for both studies)
    base=dataclasses.replace(common.base(scale), train_set=common.TRAIN_RGB),
    axes=(Axis("fas_grid", tuple(AxisValue(k, v) for k, v in GRIDS.items())), common.seed_axis()),
    tables=(TableSpec("AP by FAS grid", rows=("fas_grid",), cols=("split", "metric"),
                      metrics=("AP",)),),
    paper="The paper searches widths 0.01..0.10 m and offsets -0.02..0.02 m along the "
    "approach; the released code uses one width (0.10 m).",
  )
