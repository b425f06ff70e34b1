"""Occlusion-aware FAS: the space behind the observed surface counts as occupied.

One trained AVN(RGB) per camera and seed (the main study's model, shared through the stage
store); only the dump stage's FAS changes. The search treats the space behind each valid
depth pixel, along its camera ray, as occupied up to a thickness ``t``
(``fas.occlusion_thickness``; 0 = off, the paper's search; ``Infinity`` = everything behind
the surface). Each thickness runs on the paper's grid (10 widths x 5 offsets); the released
code's single 0.10 m width runs without and with the unbounded model. Read the AP beside
the share of scored grasps that collide and that are empty
(``python -m experiments.analysis outcomes WORKDIR --axis fas --stages STORE``).

  graspjax sweep experiments/configs/study_occlusion.py:small
"""

from graspjax.sweep import Axis, AxisValue, PlotSpec, StudyConfig, TableSpec, Trial  # noqa: F401

from experiments.configs import study_common as common

WIDTH_010 = ("dump.fas.widths=[0.10]",)
OFF = ("dump.fas.occlusion_thickness=0.0",)
VARIANTS = (
  ("paper grid, no occlusion (the paper)", OFF),
  ("paper grid, t = 1 cm", ("dump.fas.occlusion_thickness=0.01",)),
  ("paper grid, t = 2 cm", ("dump.fas.occlusion_thickness=0.02",)),
  ("paper grid, t = 4 cm", ("dump.fas.occlusion_thickness=0.04",)),
  ("paper grid, t = unbounded", ("dump.fas.occlusion_thickness=Infinity",)),
  ("width 0.10 m (released), no occlusion", WIDTH_010 + OFF),
  ("width 0.10 m (released), t = unbounded", WIDTH_010 + ("dump.fas.occlusion_thickness=Infinity",)),
)
"""Every row names its thickness, so the rows do not move with the detector's default
(:data:`graspjax.search.detector.DEFAULT_FAS`; the results book says which row it is)."""


def get_config(scale: str = "small") -> StudyConfig:
  avn = ("source=avn",) + common.train_set("modality", "rgb")
  return StudyConfig(
    name=f"occlusion_{scale}",
    description="AVN(RGB)+FAS with the occlusion-aware search at several thicknesses t, on "
    "the paper's FAS grid and on the released code's single 0.10 m width; AP in percent.",
    base=common.base(scale),
    axes=(Axis("camera", common.camera_values("both")),
          Axis("fas", tuple(AxisValue(label, avn + sets) for label, sets in VARIANTS)),
          common.seed_axis()),
    tables=(TableSpec("AP by FAS variant and camera", rows=("fas",), cols=("camera", "split"),
                      metrics=("AP",)),),
    paper="Not in the paper: its FAS tests the gripper against the visible surface only, "
    "while the metric collides it with the full object models.",
  )
