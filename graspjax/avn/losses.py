"""AVH losses: L2 (the paper), sigmoid BCE with a positive weight, focal; masked means.

All losses take raw logits ``(B, G_H, G_W, V*A)`` (float32) and targets of the same
shape in ``[0, 1]`` (the rasterised AVH), plus an optional mask broadcastable to the
logits (e.g. ``(B, 1, 1, 1)`` for padded examples, ``(B, G_H, G_W, 1)`` for ignored
cells). The loss is the mean over the unmasked entries (0 when nothing is unmasked).
:func:`avh_scores` turns logits into the confidences the loss is trained for, which
is what decoding (detector) and evaluation rank.
"""

from __future__ import annotations

import dataclasses
from typing import Literal

import jax
import jax.numpy as jnp


@dataclasses.dataclass(frozen=True)
class LossConfig:
  """Which AVH loss.

  Attributes:
    kind: 'l2' -- mean squared error of raw outputs against the 0/1 AVH (paper);
      'bce' -- sigmoid binary cross-entropy, positives weighted by ``pos_weight``;
      'focal' -- sigmoid focal loss (Lin et al. 2017) with ``focal_gamma`` and
      ``focal_alpha`` (alpha weights positives, 1 - alpha negatives; < 0 disables).
    pos_weight: BCE weight of positive entries (the AVH is very sparse).
    focal_gamma, focal_alpha: focal loss parameters.
  """

  kind: Literal["l2", "bce", "focal"] = "l2"
  pos_weight: float = 1.0
  focal_gamma: float = 2.0
  focal_alpha: float = 0.25


def masked_mean(values: jnp.ndarray, mask: jnp.ndarray | None = None) -> jnp.ndarray:
  """Mean of ``values`` over entries where ``mask`` (broadcast to ``values``) is nonzero.

  Returns a float32 scalar; 0 when the mask selects nothing.
  """
  values = values.astype(jnp.float32)
  if mask is None:
    return jnp.mean(values)
  mask = jnp.broadcast_to(jnp.asarray(mask, jnp.float32), values.shape)
  return jnp.sum(values * mask) / jnp.maximum(jnp.sum(mask), 1.0)


def l2_loss(logits, targets, mask=None):
  """Paper loss: masked mean of ``(logits - targets)**2``."""
  return masked_mean(jnp.square(logits.astype(jnp.float32) - targets), mask)


def bce_loss(logits, targets, mask=None, pos_weight: float = 1.0):
  """Masked mean of ``-(w t log s(x) + (1 - t) log(1 - s(x)))``, ``w = pos_weight``.

  Written with ``log_sigmoid`` so large logits stay finite.
  """
  x = logits.astype(jnp.float32)
  t = targets.astype(jnp.float32)
  per = -(pos_weight * t * jax.nn.log_sigmoid(x) + (1.0 - t) * jax.nn.log_sigmoid(-x))
  return masked_mean(per, mask)


def focal_loss(logits, targets, mask=None, gamma: float = 2.0, alpha: float = 0.25):
  """Masked mean of the sigmoid focal loss ``-a_t (1 - p_t)^gamma log p_t``."""
  x = logits.astype(jnp.float32)
  t = targets.astype(jnp.float32)
  p = jax.nn.sigmoid(x)
  ce = -(t * jax.nn.log_sigmoid(x) + (1.0 - t) * jax.nn.log_sigmoid(-x))
  p_t = p * t + (1.0 - p) * (1.0 - t)
  per = ce * jnp.power(1.0 - p_t, gamma)
  if alpha >= 0:
    per = per * (alpha * t + (1.0 - alpha) * (1.0 - t))
  return masked_mean(per, mask)


def avh_loss(logits, targets, config: LossConfig, mask=None) -> jnp.ndarray:
  """The configured loss (scalar float32). Shapes as in the module docstring."""
  if logits.shape != targets.shape:
    raise ValueError(f"avh_loss: logits {logits.shape} and targets {targets.shape} differ")
  if config.kind == "l2":
    return l2_loss(logits, targets, mask)
  if config.kind == "bce":
    return bce_loss(logits, targets, mask, config.pos_weight)
  if config.kind == "focal":
    return focal_loss(logits, targets, mask, config.focal_gamma, config.focal_alpha)
  raise ValueError(f"LossConfig.kind: expected 'l2', 'bce' or 'focal', got {config.kind!r}")


def avh_scores(logits, config: LossConfig) -> jnp.ndarray:
  """Confidences from logits: identity for 'l2' (regressed directly), sigmoid otherwise."""
  if config.kind == "l2":
    return logits.astype(jnp.float32)
  return jax.nn.sigmoid(logits.astype(jnp.float32))
