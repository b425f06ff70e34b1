"""The one training loop every trainer runs through.

A trainer describes itself as a :class:`Trainer`: its run config, mesh, initial state and
shardings, jitted train step, train-batch source and (optionally) eval step, eval-batch
source and eval summary. :func:`run` owns everything else, the same way for every model:

* **resume**: the newest intact checkpoint of ``workdir/checkpoints``
  (:mod:`graspjax.training.checkpoint`): params, optimizer state, batch statistics, step,
  and the data iterator's state (per process) when the trainer's iterator is
  checkpointable, else the iterator is rebuilt at the restored step;
* **checkpoint cadence**: every ``checkpoint_every`` steps and at the end;
* **metrics**: JSON lines in ``workdir/metrics.jsonl`` written once, from process 0
  (``kind`` ``train``: the mean of the last ``log_every`` steps' metrics and a
  throughput; ``kind`` ``eval``: the eval summary);
* **NaN / inf stop**: :class:`NonFiniteLossError` naming the first bad step, the workdir and
  the last checkpoint (detected at each metrics line);
* **eval schedule**: every ``eval_every`` steps (0: never in between) and a final eval
  at ``steps`` for every trainer that has an eval source;
* a tqdm **progress bar** (process 0, ``progress``);
* the **environment record**: one line per start or resume in ``workdir/environment.jsonl``
  (:func:`graspjax.outputs.environment` plus the step it started from and the mesh:
  devices, processes, device kind), and ``workdir/config.json``, both from process 0.

Nothing in the workdir is written before the restore has succeeded (a damaged run is
left as it was); a fresh run that fails before its first checkpoint removes what it
wrote (process 0). Workdirs are ``etils.epath`` paths, so ``gs://`` stays ``gs://``.

The run config is read for ``steps``, ``seed``, ``log_every``, ``checkpoint_every``,
``keep_checkpoints``, ``eval_every`` and ``progress`` (every trainer's config has them).
The step rng is ``jax.random.key(seed + 1)``, replicated over the mesh and passed unchanged
to every step (trainers fold the step in).
"""

from __future__ import annotations

import dataclasses
import json
import sys
import time
from collections.abc import Callable, Iterable, Iterator
from typing import Any

import jax
import numpy as np
from etils import epath
from tqdm import tqdm

from graspjax import config as config_lib
from graspjax import label_grid, outputs
from graspjax.io import atomic_write_text
from graspjax.training import mesh as mesh_lib
from graspjax.training.checkpoint import Checkpointer, abstract_with_sharding

RUN_FILES = ("config.json", "metrics.jsonl", "environment.jsonl", "checkpoints")
"""What :func:`run` writes into a workdir."""


class NonFiniteLossError(FloatingPointError):
  """The training loss became NaN or infinite (``graspjax train`` exits with status 3)."""


# --------------------------------------------------------------------------- writing


def check_held_out(train_split: str, eval_split: str) -> None:
  """``ConfigError`` when the held-out ``eval_split`` shares scenes with the training
  ``data.split`` (say ``trainval`` and ``val``): a held-out curve must not see training
  scenes. Names outside :data:`graspjax.label_grid.SPLITS` are left to the reader."""
  def scenes(name):
    return set(label_grid.SPLITS.get(label_grid.SPLIT_ALIASES.get(name, name), ()))

  if eval_split and scenes(train_split) & scenes(eval_split):
    raise config_lib.ConfigError(
      f"eval_split {eval_split!r} shares scenes with data.split {train_split!r}: evaluate on "
      f"scenes the run does not train on (data.split=train with eval_split=val, or eval_split='')")



def is_main_process() -> bool:
  """Whether this is process 0 (the one that writes run files)."""
  return jax.process_index() == 0


def write_text(path: str | epath.PathLike, text: str) -> None:
  """Replace the file ``path`` by ``text`` (local: :func:`graspjax.io.atomic_write_text`;
  object stores write whole objects, so a plain write is already all-or-nothing there)."""
  path = epath.Path(path)
  if "://" not in str(path):
    atomic_write_text(str(path), text)
  else:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text)


def write_config(workdir: str | epath.PathLike, config: Any) -> None:
  """``workdir/config.json``: the resolved config (process 0; atomic)."""
  if is_main_process():
    write_text(epath.Path(workdir) / "config.json", config_lib.to_json(config) + "\n")


def append_line(path: epath.Path, record: dict) -> None:
  """Append ``record`` as one sorted-keys JSON line to ``path`` (the caller picks the process)."""
  path.parent.mkdir(parents=True, exist_ok=True)
  with path.open("a") as f:
    f.write(json.dumps(record, sort_keys=True) + "\n")


def mesh_record(mesh) -> dict:
  """What the run ran on: ``devices`` (of the mesh), ``processes``, ``device_kind``, ``shape``."""
  return {"devices": int(mesh.size), "processes": int(jax.process_count()),
          "device_kind": str(mesh.devices.flat[0].device_kind),
          "shape": {str(k): int(v) for k, v in mesh.shape.items()}}


def record_environment(workdir: str | epath.PathLike, mesh, step: int | None) -> None:
  """One line in ``workdir/environment.jsonl`` (process 0): the start time, the step the
  run starts from (None: fresh), :func:`mesh_record` and :func:`graspjax.outputs.environment`."""
  if is_main_process():
    record = {"started": time.strftime("%Y-%m-%dT%H:%M:%S%z"), "resumed_from": step,
              "mesh": mesh_record(mesh), **outputs.environment()}
    append_line(epath.Path(workdir) / "environment.jsonl", record)


class MetricsWriter:
  """JSON lines appended to ``path`` from process 0 only (other processes write nothing)."""

  def __init__(self, path: str | epath.PathLike):
    self.path = epath.Path(path)
    self.enabled = is_main_process()
    self._f = None
    if self.enabled:
      self.path.parent.mkdir(parents=True, exist_ok=True)
      self._f = self.path.open("a")

  def write(self, record: dict) -> None:
    if self._f is not None:
      self._f.write(json.dumps(record, sort_keys=True) + "\n")
      self._f.flush()

  def close(self) -> None:
    if self._f is not None:
      self._f.close()
      self._f = None


# --------------------------------------------------------------------------- summaries


def summarise_steps(pending: list, done: int, seconds: float, batch_size: int, where: str,
                    rate_name: str = "images_per_second") -> dict:
  """The mean of the metrics of the last ``len(pending)`` steps (ending at step ``done``)
  plus ``rate_name`` (examples per second over ``seconds``); one host transfer.

  Raises :class:`NonFiniteLossError` naming the first bad step and ``where`` (the workdir
  and last checkpoint) on a NaN/inf loss."""
  host = jax.device_get(pending)
  losses = np.array([m["loss"] for m in host])
  if not np.all(np.isfinite(losses)):
    bad = done - len(pending) + int(np.argmin(np.isfinite(losses)))
    raise NonFiniteLossError(
      f"non-finite training loss {losses[~np.isfinite(losses)][0]} at step {bad + 1} ({where}). "
      f"Lower optim.learning_rate or set optim.grad_clip_norm.")
  last = {k: float(np.mean([m[k] for m in host])) for k in host[0]}
  last[rate_name] = len(pending) * batch_size / max(seconds, 1e-9)
  return last


def evaluate(eval_step: Callable[[Any, dict], dict], state: Any, batches: Iterable[dict],
             summarise: Callable[[dict], dict], limit: int = 0) -> dict:
  """``summarise`` of the sum over ``batches`` (at most ``limit``; 0: all) of
  ``eval_step(state, batch)`` (dicts of scalars, summed on the host); {} without batches."""
  total = None
  for i, batch in enumerate(batches):
    if limit and i >= limit:
      break
    counts = jax.device_get(eval_step(state, batch))
    total = counts if total is None else {k: total[k] + counts[k] for k in total}
  return {} if total is None else summarise(total)


# ------------------------------------------------------------------------------ the loop


@dataclasses.dataclass
class Trainer:
  """What one model brings to :func:`run`.

  Attributes:
    config: the run config (written to ``config.json``; see the module docstring for the
      fields the loop reads).
    mesh: the ('data',) mesh (:func:`graspjax.training.mesh.make_mesh`).
    state: the initial train state (a pytree with a scalar ``step``), sharded as ``shardings``.
    shardings: the state's shardings (restored checkpoints come back so).
    train_step: ``(state, batch, rng) -> (state, metrics)``, metrics a dict of scalars with
      ``loss``; jitted by the trainer (state donated).
    train_batches: ``start_step -> iterator`` of global batches on ``mesh``.
    batch_size: global batch size (for the throughput).
    checkpoint_iterator: True: the iterator's state is saved in every checkpoint (a grain
      iterator or a pipeline ``DeviceIterator``, one state per process), and the iterator is
      built at step 0 and restored in place; False: it is rebuilt from the restored step
      (a deterministic stream), nothing of it is saved.
    eval_step: ``(state, batch) -> dict`` of scalars summed over the eval batches (None:
      no evaluation).
    eval_batches: ``() -> iterable`` of eval batches on ``mesh`` (None: no evaluation).
    summarise_eval: the summed eval dict -> the summary written and returned.
    eval_limit: at most this many eval batches (0: all).
    eval_split: the ``split`` field of the eval lines.
    rate_name: name of the throughput metric.
    description: the progress bar's label.
  """

  config: Any
  mesh: Any
  state: Any
  shardings: Any
  train_step: Callable[[Any, dict, jax.Array], tuple[Any, dict]]
  train_batches: Callable[[int], Iterator[dict]]
  batch_size: int
  checkpoint_iterator: bool = False
  eval_step: Callable[[Any, dict], dict] | None = None
  eval_batches: Callable[[], Iterable[dict]] | None = None
  summarise_eval: Callable[[dict], dict] = dict
  eval_limit: int = 0
  eval_split: str = ""
  rate_name: str = "images_per_second"
  description: str = "train"


def _remove_new_files(workdir: epath.Path, existed: set[str], workdir_existed: bool) -> None:
  """Delete what this start added to ``workdir`` (process 0; the caller checks)."""
  for name in RUN_FILES:
    path = workdir / name
    if name in existed or not path.exists():
      continue
    if path.is_dir():
      path.rmtree()
    else:
      path.unlink()
  if not workdir_existed and workdir.exists() and not any(workdir.iterdir()):
    workdir.rmdir()


def run(trainer: Trainer, workdir: str | epath.PathLike) -> dict:
  """Train (or resume) ``trainer`` in ``workdir`` (see the module docstring).

  Returns: ``{'train': the last train metrics, 'eval': the last eval summary, 'step': int,
  'state': the final state}``.

  Raises: :class:`NonFiniteLossError` on a NaN/inf loss (naming the step); whatever the
  trainer's step or data raise.
  """
  cfg = trainer.config
  workdir = epath.Path(workdir)
  main = is_main_process()
  workdir_existed = workdir.exists()
  existed = {name for name in RUN_FILES if (workdir / name).exists()} if workdir_existed else set()
  state = trainer.state
  iterator = trainer.train_batches(0) if trainer.checkpoint_iterator else None
  ckpt = Checkpointer(workdir / "checkpoints", max_to_keep=cfg.keep_checkpoints)
  saved = False
  writer = bar = None
  try:
    abstract = abstract_with_sharding(state, trainer.shardings)
    restored_step, restored = ckpt.restore_latest_intact(abstract, iterator)
    if restored_step is not None:
      state = restored
    start = int(jax.device_get(state.step))
    if iterator is None:
      iterator = trainer.train_batches(start)
    write_config(workdir, cfg)
    record_environment(workdir, trainer.mesh, restored_step)
    writer = MetricsWriter(workdir / "metrics.jsonl")
    bar = tqdm(total=cfg.steps, initial=start, desc=trainer.description,
               disable=not (main and cfg.progress), dynamic_ncols=True, file=sys.stderr)
    # made on the mesh by every process (a device_put cannot reach other processes' devices)
    rng = jax.jit(lambda: jax.random.key(cfg.seed + 1), out_shardings=mesh_lib.replicated(trainer.mesh))()
    can_eval = trainer.eval_step is not None and trainer.eval_batches is not None

    def run_eval(step: int) -> dict:
      summary = evaluate(trainer.eval_step, state, trainer.eval_batches(), trainer.summarise_eval,
                         trainer.eval_limit)
      if summary:
        writer.write({"kind": "eval", "step": step, "split": trainer.eval_split, **summary})
      return summary

    pending, last, summary = [], {}, {}
    last_saved = restored_step  # the newest checkpoint asked for (an asynchronous save may still run)
    t0 = time.perf_counter()
    for step in range(start, cfg.steps):
      batch = next(iterator)
      # steady state: no implicit transfer (a batch left on the host, a host scalar) in a step;
      # the first step of a start traces and compiles, which may place the step's constants
      with jax.transfer_guard("disallow" if step > start else "allow"):
        state, metrics = trainer.train_step(state, batch, rng)
      pending.append(metrics)
      done = step + 1
      bar.update(1)
      if done % cfg.log_every == 0 or done == cfg.steps:
        last = summarise_steps(pending, done, time.perf_counter() - t0, trainer.batch_size,
                               f"workdir {workdir}; last checkpoint: step {last_saved}",
                               trainer.rate_name)
        writer.write({"kind": "train", "step": done, **last})
        bar.set_postfix(loss=f"{last['loss']:.4g}")
        pending = []
        t0 = time.perf_counter()
      if done % cfg.checkpoint_every == 0 or done == cfg.steps:
        ckpt.save(done, state, iterator if trainer.checkpoint_iterator else None)
        saved, last_saved = True, done
      if can_eval and ((cfg.eval_every and done % cfg.eval_every == 0) or done == cfg.steps):
        summary = run_eval(done) or summary
  except BaseException:
    fresh = not saved and not ckpt.all_steps()
    _close(bar, writer, ckpt, iterator)
    if main and fresh:
      _remove_new_files(workdir, existed, workdir_existed)
    raise
  _close(bar, writer, ckpt, iterator)
  return {"train": last, "eval": summary, "step": int(jax.device_get(state.step)), "state": state}


def _close(bar, writer, ckpt: Checkpointer, iterator) -> None:
  """Close the bar, the metrics file, the checkpointer (waits for saves) and the iterator."""
  if bar is not None:
    bar.close()
  if writer is not None:
    writer.close()
  ckpt.close()
  close = getattr(iterator, "close", None)
  if close is not None:
    close()
