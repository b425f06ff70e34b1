"""Parameter initialisation from ONE random draw (flax's per-parameter key folding costs
seconds to minutes of XLA compile time on a CPU; graspjax.avn.network.init does the same)."""

from __future__ import annotations

import math
from typing import Callable

import jax
import jax.numpy as jnp


def _names(path) -> tuple[str, ...]:
  return tuple(getattr(k, "key", str(k)) for k in path)


def init_from_one_draw(module, rng: jax.Array, kernel_init: Callable, *args, **kwargs) -> dict:
  """Variables of ``module.init(..., *args, **kwargs)`` with every ``kernel`` drawn at once.

  Args:
    module: a flax linen module.
    rng: the only key used.
    kernel_init: ``(names, shape, unit) -> array``: turns ``unit``, a slice of one draw of
      i.i.d. standard uniforms on [-1, 1) shaped like the kernel, into its initial value
      (``names`` is the parameter path, e.g. ``('conv1', 'kernel')``).
    args, kwargs: the module's call arguments (only their shapes matter).

  Returns: the variables dict (``'params'`` and any other collection, e.g. ``'batch_stats'``);
  kernels from ``kernel_init``, BatchNorm ``scale``/``var`` 1, everything else 0.
  """
  shapes = jax.eval_shape(lambda: module.init(jax.random.key(0), *args, **kwargs))
  flat = jax.tree_util.tree_flatten_with_path(shapes)[0]
  kernels = [(_names(p), x.shape) for p, x in flat if _names(p)[-1] == "kernel"]
  total = sum(math.prod(s) for _, s in kernels)
  draw = jax.random.uniform(rng, (max(total, 1),), jnp.float32, -1.0, 1.0)
  values, offset = {}, 0
  for names, shape in kernels:
    n = math.prod(shape)
    values[names] = kernel_init(names, shape, draw[offset:offset + n].reshape(shape))
    offset += n

  def fill(path, x):
    names = _names(path)
    if names in values:
      return values[names]
    if names[-1] in ("scale", "var"):
      return jnp.ones(x.shape, jnp.float32)
    return jnp.zeros(x.shape, x.dtype)

  return jax.tree_util.tree_map_with_path(fill, shapes)


def xavier_uniform(names, shape, unit):
  """Glorot uniform (GG-CNN's ``xavier_uniform_``): ``U(-a, a)``, ``a = sqrt(6 / (fan_in + fan_out))``."""
  receptive = math.prod(shape[:-2]) if len(shape) > 2 else 1
  fan_in, fan_out = shape[-2] * receptive, shape[-1] * receptive
  return unit * math.sqrt(6.0 / (fan_in + fan_out))


def normal_like(unit, std):
  """A zero-mean variable of standard deviation ``std`` from uniforms (``sqrt(3)`` scaling)."""
  return unit * (std * math.sqrt(3.0))
