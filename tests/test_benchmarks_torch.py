"""experiments/benchmarks/train_torch.py: graspjax's train step and its PyTorch twin agree on
the loss, the gradients and the step (needs torch; skipped otherwise)."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "experiments" / "benchmarks"))

pytestmark = pytest.mark.torch


def test_tiny_step_agrees_with_torch():
  pytest.importorskip("torch", reason="torch is not installed (pip install torch torchvision)")
  import train_torch

  r = train_torch.compare_preset("tiny", paper_batch=2, reps=1, smoke=True)
  a = r["agreement"]
  assert a["loss_rel_diff"] < 1e-5
  assert a["loss_jax_train_step"] == pytest.approx(a["loss_jax"], rel=1e-6)
  assert a["grad_norm_jax"] == pytest.approx(a["grad_norm_torch"], rel=1e-3)
  errs = a["grad_rel_err_by_tensor"]
  assert len(errs) == a["tensors_compared"] > 40
  # every tensor to float32 rounding at the preset's batch of 8 (measured: 2.8e-5 worst,
  # 6.6e-6 median); at batch 2 the stages before layer4 differ by up to 2.4%
  # (experiments/benchmarks/train_torch.py)
  assert max(errs.values()) < 1e-3 and np.median(list(errs.values())) < 1e-4
  assert a["learning_rate_step0"] > 0
  # Adam's first update is ~lr * sign(g): a gradient component near 0 whose sign differs
  # between the two moves its parameter by up to 2 lr apart, so count the elements
  assert a["params_after_step_fraction_within_1e-3_lr"] > 0.99
  assert r["jax_step_s"] > 0 and r["torch_step_s"] > 0
