"""A small wrapper around Orbax's CheckpointManager (its v1 API is coming; keep it here).

One checkpoint = the train state pytree (step, params, optimizer state, batch stats) as
item ``'state'`` plus, optionally, the grain data-iterator state as item ``'data'``
(``grain.checkpoint.CheckpointSave`` / ``CheckpointRestore``: one JSON file per JAX
process), so a killed run resumes at the same batch. Orbax writes every checkpoint to a
temporary directory and renames it when complete, so a run killed mid-save never sees a
half-written checkpoint. Saving is synchronous (simple and safe to SIGKILL right after a
save returns); multi-host runs call every method on every process.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import jax
import orbax.checkpoint as ocp


def _grain_args():
  import grain

  return grain.checkpoint.CheckpointSave, grain.checkpoint.CheckpointRestore


def _iterator_for_orbax(data_iterator):
  """The grain iterator inside ``data_iterator`` (graspjax.data.pipeline.DeviceIterator)."""
  return getattr(data_iterator, "grain_iterator", data_iterator)


class Checkpointer:
  """Save / restore train state + data iterator under ``directory``.

  Args:
    directory: checkpoint root (created). Step ``s`` lives in ``directory/s``.
    max_to_keep: how many recent checkpoints to keep (older ones are deleted).
  """

  def __init__(self, directory: str | os.PathLike, max_to_keep: int = 3):
    self.directory = Path(directory).absolute()
    options = ocp.CheckpointManagerOptions(
      max_to_keep=max_to_keep, create=True, enable_async_checkpointing=False
    )
    self._manager = ocp.CheckpointManager(self.directory, options=options)

  def latest_step(self) -> int | None:
    """The newest complete checkpoint's step, or None."""
    return self._manager.latest_step()

  def all_steps(self) -> list[int]:
    return list(self._manager.all_steps())

  def save(self, step: int, state: Any, data_iterator=None) -> None:
    """Write checkpoint ``step`` (state pytree + optional iterator); blocks until done."""
    items = {"state": ocp.args.StandardSave(state)}
    if data_iterator is not None:
      save_cls, _ = _grain_args()
      items["data"] = save_cls(_iterator_for_orbax(data_iterator))
    self._manager.save(int(step), args=ocp.args.Composite(**items), force=True)
    self._manager.wait_until_finished()

  def restore(self, step: int | None, abstract_state: Any, data_iterator=None) -> Any:
    """Restore checkpoint ``step`` (None: the latest) into the structure of ``abstract_state``.

    Args:
      abstract_state: pytree of ``jax.ShapeDtypeStruct`` with ``sharding`` set (e.g.
        from ``jax.eval_shape`` + the run's shardings); arrays come back sharded so.
      data_iterator: when given, its state is restored in place from the same step.

    Returns: the restored state pytree.

    Raises: FileNotFoundError when there is no checkpoint.
    """
    step = self.latest_step() if step is None else step
    if step is None:
      raise FileNotFoundError(f"no checkpoint in {self.directory}")
    items = {"state": ocp.args.StandardRestore(abstract_state)}
    if data_iterator is not None:
      _, restore_cls = _grain_args()
      items["data"] = restore_cls(_iterator_for_orbax(data_iterator))
    restored = self._manager.restore(int(step), args=ocp.args.Composite(**items))
    return restored["state"]

  def close(self) -> None:
    self._manager.wait_until_finished()
    self._manager.close()

  def __enter__(self):
    return self

  def __exit__(self, *exc):
    self.close()


def abstract_with_sharding(tree: Any, shardings: Any) -> Any:
  """``jax.ShapeDtypeStruct`` tree of ``tree`` (arrays or abstract) carrying ``shardings``."""
  return jax.tree_util.tree_map(
    lambda x, s: jax.ShapeDtypeStruct(x.shape, x.dtype, sharding=s), tree, shardings
  )


def restore_on_first_device(directory, abstract: Any, step: int | None = None) -> Any:
  """Restore the ``step`` (None: latest) checkpoint of ``directory`` onto the first local
  device, shaped like ``abstract`` (e.g. ``jax.eval_shape`` of the run's init function)."""
  sharding = jax.sharding.SingleDeviceSharding(jax.local_devices()[0])
  shardings = jax.tree_util.tree_map(lambda _: sharding, abstract)
  with Checkpointer(directory) as ckpt:
    return ckpt.restore(step, abstract_with_sharding(abstract, shardings))

