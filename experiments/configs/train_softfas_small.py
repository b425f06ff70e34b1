"""The small AVN (train_small.py) trained through the soft FAS, beside it.

``graspjax train --config experiments/configs/train_softfas_small.py[:VARIANT] --workdir RUN``
(variants as train_softfas_tiny.py: '', 'dims', 'avh'). Same model, data, optimiser, seed
and 1,500 steps as train_small.py, so a train_small.py run with the same seed is the
AVH-only comparison. To fine-tune a trained train_small.py run instead:
``--set softfas.init_from=RUN_SMALL --set steps=N`` (and the control ``:avh`` with the
same settings).
"""

from graspjax.avn.softfas_trainer import SoftFASTrainConfig

from experiments.configs import train_small, train_softfas_tiny


def get_config(arg: str = "") -> SoftFASTrainConfig:
  return train_softfas_tiny.softfas_config(train_small.get_config(""), arg)
