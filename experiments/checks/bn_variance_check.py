"""Does flax's one-pass BatchNorm variance explain the JAX-vs-PyTorch gradient gap at batch 2?

  python experiments/checks/bn_variance_check.py

Runs experiments/benchmarks/train_torch.py's step comparison on the tiny preset at batch 2
twice: with ``flax.linen.BatchNorm(use_fast_variance=True)`` (flax's default, E[x^2] -
E[x]^2, used by graspjax.avn.network) and with the two-pass variance PyTorch computes. Prints the
worst and median per-tensor relative gradient error of each against PyTorch. (Measured:
2.44% / 0.33% both ways, so the variance formula is not the cause.)
"""

import functools
import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "experiments" / "benchmarks"))
sys.path.insert(0, str(ROOT))

import flax.linen as nn  # noqa: E402

import train as train_bench  # noqa: E402
import train_torch  # noqa: E402
from graspjax.avn import network as avn  # noqa: E402
from graspjax import config as config_lib  # noqa: E402

_BN = nn.BatchNorm
_PRESET = train_bench._preset_config


def _batch2(name, paper_batch, platform):
  cfg = _PRESET(name, paper_batch, platform)
  return config_lib.apply_overrides(cfg, ["data.batch_size=2"]) if name == "tiny" else cfg


def main() -> int:
  train_bench._preset_config = _batch2
  for fast in (True, False):
    avn.nn.BatchNorm = functools.partial(_BN, use_fast_variance=fast)
    r = train_torch.compare_preset("tiny", 2, 1, smoke=True)
    a = r.get("agreement", r)
    print(json.dumps({"use_fast_variance": fast, **{k: v for k, v in a.items()
                                                     if "grad" in k and "by_tensor" not in k}}), flush=True)
  return 0


if __name__ == "__main__":
  raise SystemExit(main())
