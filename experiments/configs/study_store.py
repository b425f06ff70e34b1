"""Training from the frame store: does an AVN trained on pre-decoded frames, augmented on the
device, reach the AP of one trained from the PNGs?

Both rows train the small recipe on RealSense, seeds 0-2. ``PNG`` is the main table's AVN
(the same train stage); ``store + device augmentation`` reads the split from a frame store
(``graspjax store build``, :mod:`graspjax.data.store`) and crops, resizes and jitters inside
the jitted step (``data.augment=device``). The canonical queue builds the store first
(``experiments/book/queue.py``).

  graspjax store build --dataset data/synthetic_small --camera realsense --split train \\
      --out data/stores/small_realsense_train
  graspjax sweep experiments/configs/study_store.py:small
"""

from graspjax.sweep import Axis, AxisValue, StudyConfig, TableSpec

from experiments.configs import study_common as common


def store_path(scale: str) -> str:
  """The frame store of the scale's RealSense training split."""
  return f"data/stores/{scale}_realsense_train"


def get_config(scale: str = "small") -> StudyConfig:
  if scale not in ("tiny", "small"):
    raise ValueError(f"study_store: scale must be one of ('tiny', 'small'), got {scale!r}")
  avn = ("source=avn",) + common.train_set("modality", "rgb")
  inputs = (AxisValue("PNG", avn),
            AxisValue("store + device augmentation",
                      avn + (f"train.data.store={store_path(scale)}", "train.data.augment=device")))
  return StudyConfig(
    name=f"store_{scale}",
    description="AVN(RGB)+FAS trained from the PNGs against trained from a frame store with "
                "the augmentation on the device (RealSense).",
    base=common.base(scale),
    axes=(Axis("input", inputs), Axis("camera", common.camera_values("both")[:1]),
          common.seed_axis()),
    tables=(TableSpec("AP by training input", rows=("input",), cols=("split", "metric"),
                      metrics=("AP",)),),
    paper="The paper trains from the dataset's images; the store is this library's input path "
          "for accelerators.",
  )
