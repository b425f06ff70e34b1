"""The released code's protocol switches against the paper's search, on
the main table's AVN(RGB) models: the authors' released search (width 0.10 m, 3 shifts
along the camera z axis, density tests on a 5 mm voxel cloud), and the ground-truth
segmentation workspace mask on candidates, which USES GROUND TRUTH (so named in every
row). Dumps only: each camera's AVN is the main study's (shared through the stage store).

  graspjax sweep experiments/configs/study_switches.py:small
"""

from graspjax.sweep import Axis, AxisValue, StudyConfig, TableSpec

from experiments.configs import study_common as common

AVN = ("source=avn",) + common.train_set("modality", "rgb")
GT_MASK = ("dump.frame.workspace=gt",)


def switches() -> tuple[AxisValue, ...]:
  paper = AVN + common.PAPER_SEARCH  # the paper's search, not the detector's occlusion default
  return (AxisValue("paper FAS", paper),
          AxisValue("released search", AVN + ("dump.search=released",)),
          AxisValue("paper FAS + GT workspace mask (uses ground truth)", paper + GT_MASK),
          AxisValue("released search + GT workspace mask (uses ground truth)",
                    AVN + ("dump.search=released",) + GT_MASK))


def get_config(scale: str = "small") -> StudyConfig:
  return StudyConfig(
    name=f"switches_{scale}",
    description="AVN(RGB) with the paper's FAS against the authors' released search and the "
    "ground-truth workspace mask (uses ground truth); AP in percent.",
    base=common.base(scale),
    axes=(Axis("camera", common.camera_values("both")), Axis("switch", switches()),
          common.seed_axis()),
    tables=(TableSpec("AP by camera and split", rows=("switch",), cols=("camera", "split"),
                      metrics=("AP",)),),
    paper="The paper searches with FAS on every candidate; the authors' release searches "
    "with a single 0.10 m width and keeps candidates inside the ground-truth workspace.",
  )
