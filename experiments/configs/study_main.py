"""Main table (paper Table I): AVN(RGB)+FAS vs the paper's comparators, Random+FAS and ground-truth AVHs + FAS, both cameras.

AP / AP0.8 / AP0.4 on the seen / similar / novel test splits; each camera's model is trained
and tested on that camera. Random (anywhere, or restricted to the workspace: above the
fitted table plane, or the ground-truth segmentation) and GT-AVH need no training; the
comparators (Fang et al., GG-CNN, Chu et al.) train from their own configs
(study_common.comparators), and "Fang orientations + FAS" feeds the point-cloud comparator's
grasps to our FAS with that same trained network (study_common.fang_orientations_row).
Scales: see study_common.py.

  graspjax sweep experiments/configs/study_main.py:small
"""

from graspjax.sweep import Axis, AxisValue, PlotSpec, StudyConfig, TableSpec, Trial  # noqa: F401

from experiments.configs import study_common as common


def get_config(scale: str = "small") -> StudyConfig:
  hybrid = common.fang_orientations_row(scale)
  methods = common.methods() + common.comparators(scale) + ((hybrid,) if hybrid else ())
  return StudyConfig(
    name=f"main_{scale}",
    description="AVN(RGB)+FAS against the paper's comparators (Fang et al.'s point-cloud "
    "network, GG-CNN, Chu et al.), Random-orientation+FAS (anywhere, above the fitted table "
    "plane, in the ground-truth workspace), Fang et al.'s orientations + our FAS and "
    "ground-truth AVHs + FAS (binary, and ranked by friction); AP in percent (GraspNet "
    "metric, our evaluator).",
    base=common.base(scale),
    axes=(Axis("camera", common.camera_values("both")), Axis("method", methods),
          common.seed_axis()),
    tables=(
      TableSpec("AP by camera and split", rows=("method",), cols=("camera", "split"),
                metrics=("AP",)),
      TableSpec("AP / AP0.8 / AP0.4", rows=("camera", "method"), cols=("split", "metric"),
                splits=("seen", "similar", "novel")),
    ),
    paper="Table I of the paper reports RGBD-Grasp (AVN on RGB + FAS) on GraspNet-1Billion "
    "for both cameras (27.98 / 32.08 AP seen, RealSense / Kinect), with AP falling from seen to "
    "similar to novel objects, above Fang et al. (27.56 / 29.88 seen), Chu et al. (15.97 / "
    "17.59) and GG-CNN (15.48 / 16.89). Its Random row (the AVN removed and candidates "
    "sampled at random for FAS) has 10.87 / 11.44 seen. The paper does not say where its random "
    "candidates go; the authors' released code keeps candidates inside the ground-truth "
    "workspace, so the paper's row is closest to our Random+FAS (workspace: GT, uses ground "
    "truth). Random+FAS samples every cell with valid depth, and Random+FAS (workspace: plane) "
    "the cells above the table plane fitted to the depth (no ground truth). The paper has no "
    "GT-AVH rows and no Fang orientations + FAS row. Random+FAS is the floor; the GT-AVH rows "
    "give FAS the labelled orientations, unranked (binary) or ranked by friction. They are not "
    "AP upper bounds: AP also scores the order of the grasps.",
  )
