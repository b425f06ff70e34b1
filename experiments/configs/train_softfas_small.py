"""The small AVN (train_small.py) trained through the soft FAS, beside it.

``graspjax train --config experiments/configs/train_softfas_small.py[:VARIANT] --workdir RUN``
(variants as train_softfas_tiny.py: '', 'dims', 'avh'). Same model, data, optimiser, seed
and 1,500 steps as train_small.py, so a train_small.py run with the same seed is the
AVH-only comparison. To fine-tune a trained train_small.py run instead:
``--set softfas.init_from=RUN_SMALL --set steps=N`` (and the control ``:avh`` with the
same settings).
"""

import importlib.util
from pathlib import Path

from graspjax.avn.softfas_trainer import SoftFASTrainConfig


def _load(name):
  spec = importlib.util.spec_from_file_location(f"_softfas_{name[:-3]}", Path(__file__).with_name(name))
  module = importlib.util.module_from_spec(spec)
  spec.loader.exec_module(module)
  return module


def get_config(arg: str = "") -> SoftFASTrainConfig:
  return _load("train_softfas_tiny.py").softfas_config(_load("train_small.py").get_config(""), arg)
