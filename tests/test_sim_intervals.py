"""Object- (and seed-) resampled intervals of protocol success rates (graspjax.sim.intervals),
against a plain loop bootstrap."""

from __future__ import annotations

import numpy as np
import pytest

from graspjax.sim import intervals

# nine objects, 20 attempts each, success per object from 0% to 65% (as the protocol's AVN)
SUCC = np.array([0, 0, 0, 3, 5, 7, 9, 11, 13], np.float64)
ATT = np.full(9, 20.0)


def loop_bootstrap(successes, attempts, groups, draws, seed):
  """The obvious nested loop: draw groups with replacement, then each drawn group's units
  with replacement; the pooled ratio of each replicate."""
  rng = np.random.default_rng(seed)
  labels = list(dict.fromkeys(groups))
  members = {g: [i for i, x in enumerate(groups) if x == g] for g in labels}
  out = []
  for _ in range(draws):
    chosen = [labels[rng.integers(len(labels))] for _ in labels] if len(labels) > 1 else labels
    num = den = 0.0
    for g in chosen:
      idx = members[g]
      for _ in idx:
        i = idx[rng.integers(len(idx))]
        num += successes[i]
        den += attempts[i]
    out.append(num / den)
  return np.array(out)


@pytest.mark.parametrize("groups", [None, [0, 0, 0, 1, 1, 1, 2, 2, 2]])
def test_resampled_rates_match_a_loop_bootstrap(groups):
  draws = 4000
  fast = intervals.resampled_rates(SUCC, ATT, groups, draws=draws, seed=1)
  slow = loop_bootstrap(SUCC, ATT, [0] * 9 if groups is None else groups, draws, seed=2)
  assert fast.shape == (draws,)
  # two independent bootstraps of the same distribution: moments and quantiles agree to
  # Monte Carlo error (sd of the replicates ~ 0.09 / 0.11; 4000 draws)
  assert fast.mean() == pytest.approx(slow.mean(), abs=0.006)
  assert fast.std() == pytest.approx(slow.std(), rel=0.06)
  for q in (0.025, 0.5, 0.975):
    assert np.quantile(fast, q) == pytest.approx(np.quantile(slow, q), abs=0.015)


def test_seed_resampling_widens_the_interval_when_seeds_differ():
  """Three seeds whose objects differ in level: resampling seeds as well as objects gives a
  wider interval than resampling the 9 objects as one pool."""
  groups = [0, 0, 0, 1, 1, 1, 2, 2, 2]
  succ = np.array([0, 1, 2, 8, 9, 10, 16, 17, 18], np.float64)
  one = intervals.rate_interval(succ, ATT)
  two = intervals.rate_interval(succ, ATT, groups)
  assert one["rate"] == two["rate"] == pytest.approx(succ.sum() / ATT.sum())
  width = lambda iv: iv["interval"][1] - iv["interval"][0]  # noqa: E731
  assert width(two) > 1.3 * width(one)
  assert two["groups"] == 3 and one["groups"] == 1


def test_object_interval_is_wider_than_attempts_as_coin_flips():
  iv = intervals.rate_interval(SUCC, ATT)
  lo, hi = iv["interval"]
  wlo, whi = intervals.wilson_interval(int(SUCC.sum()), int(ATT.sum()))
  assert lo < iv["rate"] < hi
  assert (hi - lo) > 1.5 * (whi - wlo)
  # identical objects: every replicate is the same rate, so the interval is a point
  same = intervals.rate_interval(np.full(5, 10.0), np.full(5, 20.0))
  assert same["interval"] == [pytest.approx(0.5), pytest.approx(0.5)]
  assert intervals.rate_interval(SUCC, ATT) == iv  # seeded


def test_bad_input_is_refused():
  with pytest.raises(ValueError, match="one entry per unit"):
    intervals.rate_interval([1, 2], [3])
  with pytest.raises(ValueError, match="0 <= successes <= attempts"):
    intervals.rate_interval([4], [3])
  with pytest.raises(ValueError, match="one label per unit"):
    intervals.rate_interval([1, 2], [3, 3], groups=[0])
  assert intervals.rate_interval([], [])["rate"] is None
