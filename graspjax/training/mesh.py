"""Data parallelism shared by every trainer: the ('data',) mesh, state and batch shardings,
global batches from host arrays, and the padding-row mask.

Every trainer runs data parallel over the devices of every process: the train state is
replicated over a 1-D ``('data',)`` mesh and each batch is split along its leading axis
(``PartitionSpec('data')``); XLA inserts the gradient all-reduce, and batch statistics are
over the global batch, so 1 device and N devices compute the same step.
:func:`per_device_value_and_grad` is the other choice: each device's batch statistics over its
own shard (``shard_map``), gradients and loss averaged over the global batch.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Iterator
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import NamedSharding, PartitionSpec

from graspjax import config as config_lib
from graspjax.data import pipeline


def make_mesh(mesh_shape, batch_size: int | None = None) -> jax.sharding.Mesh:
  """The ('data',) mesh of ``mesh_shape`` (``(-1,)``: every device of every process).

  Args:
    mesh_shape: a 1-tuple, the number of devices (-1: all of them).
    batch_size: the global batch size, checked to split evenly over the mesh (None: no check).

  Raises: ``ConfigError`` naming ``mesh_shape`` / ``data.batch_size`` when they do not fit.
  """
  shape = tuple(mesh_shape)
  if len(shape) != 1:
    raise config_lib.ConfigError(f"mesh_shape {shape}: only a 1-D ('data',) mesh is supported")
  n = jax.device_count() if shape[0] == -1 else shape[0]
  if n < 1 or n > jax.device_count():
    raise config_lib.ConfigError(f"mesh_shape {shape} needs {n} devices; {jax.device_count()} exist")
  mesh = pipeline.make_mesh(n)
  if batch_size is not None and batch_size % mesh.size:
    raise config_lib.ConfigError(f"data.batch_size {batch_size} is not divisible by the {mesh.size} "
                                 f"devices of the mesh (mesh_shape {shape})")
  return mesh


def replicated(mesh) -> NamedSharding:
  """The sharding of a leaf copied on every device of ``mesh``."""
  return NamedSharding(mesh, PartitionSpec())


def state_shardings(abstract_state: Any, mesh) -> Any:
  """Sharding of every state leaf: replicated over the mesh (pure data parallelism)."""
  sharding = replicated(mesh)
  return jax.tree_util.tree_map(lambda _: sharding, abstract_state)


def batch_sharding(mesh) -> NamedSharding:
  """Batches are split along their leading axis over 'data'."""
  return NamedSharding(mesh, PartitionSpec("data"))


def init_replicated(init: Callable[[jax.Array], Any], rng: jax.Array, mesh) -> tuple[Any, Any]:
  """``(state, shardings)`` of ``init(rng)``: shapes by ``jax.eval_shape``, then the init
  jitted with ``out_shardings`` (replicated), so nothing is built on one device first."""
  abstract = jax.eval_shape(init, rng)
  shardings = state_shardings(abstract, mesh)
  return jax.jit(init, out_shardings=shardings)(rng), shardings


def global_batch(batch: dict, mesh) -> dict:
  """A host batch holding the WHOLE global batch (the same on every process), as global
  arrays split over 'data' (each process keeps its devices' rows)."""
  sharding = batch_sharding(mesh)

  def put(x):
    x = np.asarray(x)
    return jax.make_array_from_callback(x.shape, sharding, lambda index: x[index])

  return {k: put(v) for k, v in batch.items()}


def process_batch(local: dict, mesh) -> dict:
  """This process's rows of a global batch (``B / process_count`` rows each, in process
  order) as global arrays split over 'data'."""
  sharding = batch_sharding(mesh)
  return {k: jax.make_array_from_process_local_data(sharding, np.asarray(v)) for k, v in local.items()}


def process_rows(batch_size: int) -> range:
  """The rows of a global batch of ``batch_size`` this process builds (contiguous, in
  process order; what :func:`process_batch` expects)."""
  local = batch_size // jax.process_count()
  first = jax.process_index() * local
  return range(first, first + local)


class OnMesh:
  """An iterator of host batches turned into global batches on ``mesh``.

  Args:
    batches: an iterable of dicts of arrays.
    mesh: the ('data',) mesh.
    whole: True: every batch is the whole global batch (:func:`global_batch`); False: this
      process's rows (:func:`process_batch`).
  """

  def __init__(self, batches: Iterable[dict], mesh, whole: bool):
    self._it = iter(batches)
    self.mesh = mesh
    self.whole = whole

  def __iter__(self) -> Iterator[dict]:
    return self

  def __next__(self) -> dict:
    batch = next(self._it)
    return global_batch(batch, self.mesh) if self.whole else process_batch(batch, self.mesh)

  def close(self) -> None:
    close = getattr(self._it, "close", None)
    if close is not None:
      close()


def valid_mask(batch: dict) -> jax.Array | None:
  """float32 ``(B, 1, 1, 1)`` weights of a batch's rows (0: a padding row, from the batch's
  ``valid (B,)`` field), broadcastable over ``(B, H, W, C)`` maps; None without ``valid``."""
  if "valid" not in batch:
    return None
  return batch["valid"].astype(jnp.float32)[:, None, None, None]


def per_device_value_and_grad(fn: Callable, mesh, axis: str = "data") -> Callable:
  """``value_and_grad`` with each device computing on its own shard of the batch.

  ``fn(params, replicated, *sharded) -> (loss, weight, aux)``: ``loss`` is a mean over
  ``weight`` unmasked entries of the shard, ``replicated`` a pytree copied on every device
  (for example batch-norm statistics), each of ``sharded`` a pytree split along its
  leading axis. Inside ``fn`` every batch statistic (BatchNorm in train mode) is over the
  device's shard alone: per-device batch norm, as in the paper's 8-GPU PyTorch setting
  and flax's ImageNet example, instead of the global-batch statistics a plain ``jit``
  over a sharded batch computes.

  Returns ``g(params, replicated, *sharded) -> ((loss, aux), grads)``: ``loss`` and
  ``grads`` are those of the weight-averaged loss over all devices, the mean over every
  unmasked entry of the global batch (so with one device, or with statistics that do not
  depend on the batch, they equal the global computation), and ``aux`` is the mean over
  devices (``pmean``; running batch-norm averages stay replicated).
  """
  spec = PartitionSpec(axis)

  def local(params, replicated, *sharded):
    def objective(p):
      loss, weight, aux = fn(p, replicated, *sharded)
      total = jax.lax.psum(jnp.asarray(weight, jnp.float32), axis)
      return loss * weight / jnp.maximum(total, 1.0), aux

    (loss, aux), grads = jax.value_and_grad(objective, has_aux=True)(params)
    return (jax.lax.psum(loss, axis), jax.lax.pmean(aux, axis)), jax.lax.psum(grads, axis)

  def run(params, replicated, *sharded):
    in_specs = (PartitionSpec(), PartitionSpec()) + (spec,) * len(sharded)
    return jax.shard_map(local, mesh=mesh, in_specs=in_specs,
                         out_specs=((PartitionSpec(), PartitionSpec()), PartitionSpec()),
                         check_vma=False)(params, replicated, *sharded)

  return run
