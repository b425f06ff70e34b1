"""Losses against slow, obviously-correct numpy twins."""

import math

import jax.numpy as jnp
import numpy as np
import pytest

from graspjax.avn import losses


def _slow(kind, x, t, m, pos_weight=1.0, gamma=2.0, alpha=0.25):
  num = den = 0.0
  for xi, ti, mi in zip(x.ravel(), t.ravel(), m.ravel()):
    if not mi:
      continue
    s = 1.0 / (1.0 + math.exp(-xi))
    if kind == "l2":
      v = (xi - ti) ** 2
    elif kind == "bce":
      v = -(pos_weight * ti * math.log(s) + (1 - ti) * math.log(1 - s))
    else:
      pt = s if ti == 1 else 1 - s
      at = alpha if ti == 1 else 1 - alpha
      v = -at * (1 - pt) ** gamma * math.log(pt)
    num += v
    den += 1
  return num / max(den, 1)


@pytest.mark.parametrize("kind", ["l2", "bce", "focal"])
def test_losses_match_loop(kind):
  rng = np.random.default_rng(0)
  x = rng.normal(size=(2, 3, 4, 6)).astype(np.float32) * 3
  t = (rng.random((2, 3, 4, 6)) < 0.2).astype(np.float32)
  cell_mask = (rng.random((2, 3, 4, 1)) < 0.7).astype(np.float32)
  cfg = losses.LossConfig(kind=kind, pos_weight=5.0)
  got = float(losses.avh_loss(jnp.asarray(x), jnp.asarray(t), cfg, jnp.asarray(cell_mask)))
  want = _slow(kind, x, t, np.broadcast_to(cell_mask, x.shape), pos_weight=5.0)
  np.testing.assert_allclose(got, want, rtol=1e-5)
  # no mask == all ones
  got = float(losses.avh_loss(jnp.asarray(x), jnp.asarray(t), cfg))
  np.testing.assert_allclose(got, _slow(kind, x, t, np.ones_like(x), pos_weight=5.0), rtol=1e-5)


def test_empty_mask_and_extreme_logits_are_finite():
  x = jnp.asarray([[-1e4, 1e4]], jnp.float32)
  t = jnp.asarray([[1.0, 0.0]], jnp.float32)
  for kind in ("bce", "focal"):
    cfg = losses.LossConfig(kind=kind)
    assert np.isfinite(float(losses.avh_loss(x, t, cfg)))
    assert float(losses.avh_loss(x, t, cfg, jnp.zeros((1, 1)))) == 0.0
  assert float(losses.avh_loss(x, t, losses.LossConfig("bce"))) > 1e3


def test_shape_mismatch_and_scores():
  with pytest.raises(ValueError, match="differ"):
    losses.avh_loss(jnp.zeros((1, 2)), jnp.zeros((1, 3)), losses.LossConfig())
  x = jnp.asarray([0.0, 2.0])
  np.testing.assert_allclose(losses.avh_scores(x, losses.LossConfig("l2")), [0.0, 2.0])
  np.testing.assert_allclose(losses.avh_scores(x, losses.LossConfig("bce")), [0.5, 1 / (1 + np.exp(-2))], rtol=1e-6)
