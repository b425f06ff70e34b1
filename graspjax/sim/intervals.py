"""Intervals for robot-protocol success rates that resample what varies: objects, scenes, seeds.

A protocol's attempts are not independent: the single-object protocol's success runs from
0% to 65% per object, so an interval that treats its 180 attempts as 180 coin flips is too
narrow. The unit here is an object (single-object protocol) or a scene (clutter), each
with its successes ``s_i`` and attempts ``n_i``; the rate is the pooled ratio
``sum(s) / sum(n)`` (what the protocol reports), and its percentile-bootstrap interval
resamples units with replacement. With several protocol runs of different seeds (each
seed draws its own objects, drops and views) the bootstrap has two levels: seeds with
replacement, then each drawn seed's units with replacement.

Numpy only.
"""

from __future__ import annotations

import numpy as np
from scipy import stats


def _check(successes, attempts, groups):
  s = np.asarray(successes, np.float64).reshape(-1)
  n = np.asarray(attempts, np.float64).reshape(-1)
  if s.shape != n.shape:
    raise ValueError(f"successes {s.shape} and attempts {n.shape}: expected one entry per unit")
  if np.any(s < 0) or np.any(s > n):
    raise ValueError("successes: expected 0 <= successes <= attempts per unit")
  g = np.zeros(len(s), np.int64) if groups is None else np.asarray(groups).reshape(-1)
  if g.shape != s.shape:
    raise ValueError(f"groups {g.shape}: expected one label per unit like successes {s.shape}")
  return s, n, g


def resampled_rates(successes, attempts, groups=None, draws: int = 10000,
                    seed: int = 0) -> np.ndarray:
  """Bootstrap replicates of the pooled rate ``sum(s) / sum(n)``.

  Args:
    successes, attempts: ``(U,)`` per unit (object or scene).
    groups: ``(U,)`` label of each unit's protocol run (its seed); ``None`` or one label:
      units are resampled alone; several labels: the labels with replacement, then each
      drawn label's units with replacement (as many as it has).
    draws: bootstrap replicates.
    seed: seed of the resampling.

  Returns: ``(draws,)`` float64 rates (``nan`` for a replicate without attempts).
  """
  s, n, g = _check(successes, attempts, groups)
  if len(s) == 0:
    return np.full(draws, np.nan)
  rng = np.random.default_rng(seed)
  labels = list(dict.fromkeys(g.tolist()))
  members = [np.flatnonzero(g == label) for label in labels]
  k = len(labels)
  # totals[j, c, b]: draw b's resample of label c's units, in slot j (independent per slot)
  tot_s = np.zeros((k, k, draws))
  tot_n = np.zeros((k, k, draws))
  for j in range(k):
    for c, idx in enumerate(members):
      pick = idx[rng.integers(0, len(idx), size=(draws, len(idx)))]
      tot_s[j, c], tot_n[j, c] = s[pick].sum(axis=1), n[pick].sum(axis=1)
  if k == 1:
    num, den = tot_s[0, 0], tot_n[0, 0]
  else:
    which = rng.integers(0, k, size=(draws, k))  # slot j of draw b holds label which[b, j]
    slots = np.arange(k)[None, :]
    cols = np.arange(draws)[:, None]
    num = tot_s[slots, which, cols].sum(axis=1)
    den = tot_n[slots, which, cols].sum(axis=1)
  with np.errstate(invalid="ignore", divide="ignore"):
    return np.where(den > 0, num / np.where(den > 0, den, 1.0), np.nan)


def rate_interval(successes, attempts, groups=None, level: float = 0.95, draws: int = 10000,
                  seed: int = 0) -> dict:
  """The pooled rate with a unit- (and seed-) resampled percentile interval.

  Args: as :func:`resampled_rates`; ``level``: the interval's coverage.

  Returns: ``{"rate", "interval": [lo, hi], "units", "groups", "attempts",
  "successes"}``; rates as fractions in ``[0, 1]`` (``None`` without attempts).
  """
  if not 0 < level < 1:
    raise ValueError(f"level: expected in (0, 1), got {level}")
  s, n, g = _check(successes, attempts, groups)
  out = {"units": int(len(s)), "groups": int(len(set(g.tolist()))),
         "attempts": int(n.sum()), "successes": int(s.sum())}
  if n.sum() == 0:
    return {"rate": None, "interval": [None, None], **out}
  reps = resampled_rates(s, n, groups, draws, seed)
  reps = reps[np.isfinite(reps)]
  alpha = (1 - level) / 2
  lo, hi = np.quantile(reps, [alpha, 1 - alpha])
  return {"rate": float(s.sum() / n.sum()), "interval": [float(lo), float(hi)], **out}


def wilson_interval(successes: int, attempts: int, level: float = 0.95) -> list:
  """Wilson score interval of ``successes / attempts`` treating attempts as independent
  (for comparison with :func:`rate_interval`); ``[None, None]`` without attempts."""
  if attempts == 0:
    return [None, None]
  z = float(stats.norm.ppf(1 - (1 - level) / 2))
  p = successes / attempts
  centre = (p + z * z / (2 * attempts)) / (1 + z * z / attempts)
  half = z / (1 + z * z / attempts) * np.sqrt(p * (1 - p) / attempts + z * z / (4 * attempts ** 2))
  return [float(centre - half), float(centre + half)]
