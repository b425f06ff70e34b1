"""The tiny AVN (train_tiny.py) trained through the soft FAS (graspjax/avn/softfas_trainer.py).

``graspjax train --config experiments/configs/train_softfas_tiny.py[:VARIANT] --workdir RUN
--set data.dataset=PATH [--set data.tables=T]``. Variants:

* ``''`` (default): AVH loss + 0.1 * (1 - expected soft feasibility) + 0.1 * (1 - expected
  label quality of the searched grasp) over each image's top 16 candidates;
* ``dims``: the same, and the search's jaw height, finger width and palm depth learned
  beside it (calibrated against the labels; RUN/gripper.json);
* ``avh``: every soft-FAS weight 0: the AVH-only control through the same trainer (the
  step is graspjax.avn.trainer.train_step itself).

Same model, data, optimiser, seed and steps as train_tiny.py, so RUN and a train_tiny.py
run differ only in the loss.
"""

import dataclasses

from graspjax.search.fas import FASConfig
from graspjax.avn.softfas_trainer import SoftFASLossConfig, SoftFASTrainConfig

from experiments.configs import train_tiny

LEARNED_DIMS = ("height", "finger_width", "depth_base")


def _base():
  return train_tiny.get_config("")


def softfas_config(base, arg: str) -> SoftFASTrainConfig:
  """``base`` (a TrainConfig) with the soft-FAS loss of variant ``arg`` ('', 'dims', 'avh')."""
  loss = SoftFASLossConfig(weight_feasibility=0.1, weight_quality=0.1, top_k=3, top_n=16,
                           temperature=1.0, tau=3e-3, count_tau=0.5, fas=FASConfig(window=40))
  if arg == "dims":
    loss = dataclasses.replace(loss, learn_dims=LEARNED_DIMS)
  elif arg == "avh":
    loss = dataclasses.replace(loss, weight_feasibility=0.0, weight_quality=0.0)
  elif arg:
    raise ValueError(f"train_softfas config: unknown variant {arg!r}; "
                     "expected '', 'dims' or 'avh'")
  fields = {f.name: getattr(base, f.name) for f in dataclasses.fields(base)}
  return SoftFASTrainConfig(**fields, softfas=loss)


def get_config(arg: str = "") -> SoftFASTrainConfig:
  return softfas_config(_base(), arg)
