"""Training through the soft FAS: fine-tune a trained AVN with and without the search's loss.

Every row fine-tunes the same trained AVN(RGB) (``train.softfas.init_from=RUN``, a
train_small.py workdir: pass it with ``--set``) for the same steps, learning rate, data
order and seed, through graspjax/avn/softfas_trainer.py:

* ``AVH loss only (control)``: every soft-FAS weight 0 (the ``:avh`` variant);
* ``AVH + soft-FAS loss``: plus 0.1 x (1 - expected soft feasibility) and 0.1 x (1 - expected
  label quality) of each image's top candidates;
* ``AVH + soft-FAS loss, learned gripper``: the same, with the search's jaw height, finger
  width and palm depth learned beside it (``:dims``).

The rows differ in the loss only; dump and evaluation are the main study's (hard FAS, the
metric's gripper).

  graspjax sweep experiments/configs/study_softfas.py:small \\
    --set train.softfas.init_from=RUN_OF_train_small.py

The camera is the base's (realsense); for the other camera add ``--set train_camera=kinect
--set test_camera=kinect`` with a kinect-trained RUN and its own ``--workdir``.
"""

SCALES = ("tiny", "small")

from graspjax.sweep import Axis, AxisValue, PlotSpec, StudyConfig, TableSpec, Trial  # noqa: F401

from experiments.configs import study_common as common

FINE_TUNE = ("train.steps=300", "train.optim.learning_rate=0.0001", "train.optim.warmup_steps=20")
VARIANTS = (("AVH loss only (control)", "avh"), ("AVH + soft-FAS loss", ""),
            ("AVH + soft-FAS loss, learned gripper", "dims"))


def get_config(scale: str = "small") -> StudyConfig:
  if scale not in SCALES:
    raise ValueError(f"study_softfas: scale must be one of {SCALES} (no soft-FAS train config "
                     f"at {scale!r}), got {scale!r}")
  path = f"experiments/configs/train_softfas_{scale}.py"
  return StudyConfig(
    name=f"softfas_{scale}",
    description="A trained AVN(RGB) fine-tuned for the same steps with the AVH loss only or "
    "with the soft-FAS loss beside it (and a learned gripper); AP in percent.",
    base=common.base(scale),
    axes=(Axis("loss", tuple(AxisValue(label, (f"train_config={path}:{arg}" if arg else
                                                f"train_config={path}",) + FINE_TUNE)
                             for label, arg in VARIANTS)),
          common.seed_axis()),
    tables=(TableSpec("AP by fine-tuning loss", rows=("loss",), cols=("split",),
                      metrics=("AP",)),),
    paper="Not in the paper: its AVN is trained on the AVH loss alone.",
  )
