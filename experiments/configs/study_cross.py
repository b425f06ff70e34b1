"""Cross-domain 2 x 2: train the AVN (and Fang et al.'s point-cloud network) on one camera, test on each camera.

  graspjax sweep experiments/configs/study_cross.py:small
"""

from graspjax.sweep import Axis, AxisValue, PlotSpec, StudyConfig, TableSpec, Trial  # noqa: F401

from experiments.configs import study_common as common


def methods(scale: str) -> tuple[AxisValue, ...]:
  """AVN(RGB)+FAS (the main table's row) and, where its config exists at ``scale``, Fang et
  al.'s point-cloud network (the paper's cross-domain comparator)."""
  rows = [AxisValue("AVN(RGB)+FAS", ("source=avn",) + common.train_set("modality", "rgb"))]
  point_cloud = common.comparator_row("pointnet", scale)
  rows += [point_cloud] if point_cloud is not None else []
  return tuple(rows)


def get_config(scale: str = "small") -> StudyConfig:
  return StudyConfig(
    name=f"cross_{scale}",
    description="AVN(RGB)+FAS and Fang et al.'s point-cloud network, each trained on one "
    "camera's frames and tested on each camera's test frames; AP in percent.",
    base=common.base(scale),
    axes=(Axis("method", methods(scale)), Axis("train_camera", common.camera_values("train")),
          Axis("test_camera", common.camera_values("test")), common.seed_axis()),
    tables=(TableSpec("AP (mean of splits): train camera x test camera",
                      rows=("method", "train_camera"), cols=("test_camera",), metrics=("AP",),
                      splits=("mean",)),
            TableSpec("AP per split", rows=("method", "train_camera", "test_camera"),
                      cols=("split",), metrics=("AP",))),
    plots=(PlotSpec("cross_domain", kind="heatmap", rows="train_camera", cols="test_camera",
                    metric="AP", splits=("mean", "seen", "novel"), title="train x test camera"),),
    paper="The paper's cross-domain table trains on one of the two GraspNet cameras and tests "
    "on both; the diagonal (same camera) is best and the RGB model transfers across "
    "cameras with a moderate drop, while Fang et al. loses 7-9 AP off the diagonal "
    "(27.56 -> 20.19 tested on RealSense, 29.88 -> 22.00 on Kinect, seen).",
  )
