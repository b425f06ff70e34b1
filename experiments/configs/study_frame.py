"""Frame handling, the first handling and today's: what the network sees x what FAS searches.

Four AVN(RGB)+FAS variants on the same test frames, each camera's AVN trained and tested
on that camera:

* ``crop / network depth`` (the first handling): the network sees the centred 4:3 crop of the
  16:9 frame (trained on such crops), FAS searches the network-resolution depth (128x96
  on ``small``) with the window and buffer as given;
* ``crop / frame depth``: the same model, FAS on the frame's own depth over the crop;
* ``whole / network depth``: a model trained on whole frames (resized, aspect not kept),
  FAS on the network-resolution depth;
* ``whole / frame depth`` (the default now): whole frames, FAS on the frame's own depth
  at its resolution (320x180), window and buffer scaled to its focal length.

Random+FAS under both frame handlings isolates the search's input from the network. The
two crop rows share one trained model, and so do the two whole rows (the dump settings
are not part of the train stage's key).

  graspjax sweep experiments/configs/study_frame.py:small --set frames=16 --set frame_stride=16
"""

from graspjax.sweep import Axis, AxisValue, StudyConfig, TableSpec

from experiments.configs import study_common as common

CROP_TRAIN = ("train.data.frame=crop",)
NETWORK_DEPTH = ("dump.frame.fas_input=network", "dump.frame.fas_window=fixed")
LEGACY_DUMP = ("dump.frame.mode=crop",) + NETWORK_DEPTH


def variants() -> tuple[AxisValue, ...]:
  avn = ("source=avn",) + common.train_set("modality", "rgb")
  return (
    AxisValue("AVN(RGB)+FAS, crop / network depth (before)", avn + CROP_TRAIN + NETWORK_DEPTH),
    AxisValue("AVN(RGB)+FAS, crop / frame depth", avn + CROP_TRAIN),
    AxisValue("AVN(RGB)+FAS, whole / network depth", avn + NETWORK_DEPTH),
    AxisValue("AVN(RGB)+FAS, whole / frame depth (after)", avn),
    AxisValue("Random+FAS, crop / network depth (before)", ("source=random",) + LEGACY_DUMP),
    AxisValue("Random+FAS, whole / frame depth (after)", ("source=random",)),
  )


def get_config(scale: str = "small") -> StudyConfig:
  return StudyConfig(
    name=f"frame_{scale}",
    description="What the network sees (the centred 4:3 crop of the 16:9 frame, or the whole "
    "frame resized) x what FAS searches (the network-resolution depth, or the frame's own "
    "depth); AP in percent (GraspNet metric, our evaluator).",
    base=common.base(scale),
    axes=(Axis("camera", common.camera_values("both")), Axis("variant", variants()),
          common.seed_axis()),
    tables=(
      TableSpec("AP by camera and split", rows=("variant",), cols=("camera", "split"),
                metrics=("AP",)),
      TableSpec("AP / AP0.8 / AP0.4", rows=("camera", "variant"), cols=("split", "metric"),
                splits=("seen", "similar", "novel")),
    ),
    paper="The paper resizes the whole 1280x720 image to 384x288 for the network and searches "
    "the full-resolution scene cloud; the first handling cropped and searched the network "
    "resolution. The paper reports no such comparison.",
  )
