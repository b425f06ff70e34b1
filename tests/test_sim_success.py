"""sim-success@k per image and its summary (graspjax.sim.success), against direct counts."""

from __future__ import annotations

import numpy as np
import pytest

from graspjax.sim import success as success_lib


def test_image_success_at_k_counts_the_k_best_and_missing_grasps_fail():
  success = np.array([True, False, True, True, False])
  rank = np.array([2, 0, -1, 1, 3])  # row 2 succeeded but was not ranked
  assert success_lib.image_success_at_k(success, rank, 1) == 0.0  # rank 0 is row 1: failed
  assert success_lib.image_success_at_k(success, rank, 2) == 0.5  # rows 1, 3
  assert success_lib.image_success_at_k(success, rank, 3) == pytest.approx(2 / 3)
  assert success_lib.image_success_at_k(success, rank, 10) == pytest.approx(2 / 10)
  assert success_lib.image_success_at_k(np.zeros(0, bool), np.zeros(0, int), 5) == 0.0
  with pytest.raises(ValueError, match="k: expected >= 1"):
    success_lib.image_success_at_k(success, rank, 0)
  with pytest.raises(ValueError, match="one entry per row"):
    success_lib.image_success_at_k(success, rank[:3], 1)


def test_summarise_is_the_mean_of_split_means_with_a_bootstrap_interval():
  rng = np.random.default_rng(0)
  scenes = [100, 101, 130, 160, 161, 5]  # seen x2, similar, novel x2, a train scene
  frames = [0, 64, 128]
  values = rng.uniform(0, 1, (len(scenes), len(frames)))
  out = success_lib.summarise(values, scenes, frames)
  groups = {"seen": [0, 1], "similar": [2], "novel": [3, 4], "other": [5]}
  assert list(out["per_split"]) == list(groups)
  for name, idx in groups.items():
    assert out["per_split"][name] == pytest.approx(100 * values[idx].mean())
  expected = np.mean([100 * values[idx].mean() for idx in groups.values()])
  assert out["success_at_k"] == pytest.approx(expected)
  lo, hi = out["interval"]
  assert lo < out["success_at_k"] < hi and 0 <= lo and hi <= 100
  assert out["images"] == values.size
  assert success_lib.summarise(values, scenes, frames)["interval"] == [lo, hi]  # seeded
  constant = success_lib.summarise(np.full(values.shape, 0.25), scenes, frames)
  assert constant["interval"] == [pytest.approx(25.0), pytest.approx(25.0)]
