"""Training the Angle-View Net: config, state, pure train step, loop, evaluation, restore.

The same code runs on one CPU, on 8 fake CPU devices, on one GPU and on many hosts:

* :class:`TrainConfig` composes :class:`graspjax.avn.network.AVNConfig`,
  :class:`graspjax.avn.labels.LabelConfig`, :class:`graspjax.data.pipeline.PipelineConfig`,
  :class:`graspjax.avn.losses.LossConfig` and :class:`OptimConfig` (optax Adam with the
  paper's schedule by default: lr 1e-3, / 10 every 20k steps, 60k steps, batch 16).
* :class:`TrainState` ``(step, params, opt_state, batch_stats)`` is a pytree. Its shapes
  come from ``jax.eval_shape``; the shardings (replicated over the mesh) are derived
  from them, and the init is jitted with ``out_shardings`` so nothing is built on one
  device first (big_vision).
* :func:`train_step` ``(state, batch, rng, config, tables=None) -> (state, metrics)`` is
  pure; it rasterises the targets on device (``labels.avh_from_batch``; with
  ``data.labels='store'`` from rows of the device-resident table store ``tables``,
  :func:`load_label_tables`, passed as a jit argument), folds the step into the rng,
  and is jitted with the state donated. Data parallelism is the batch's
  ``PartitionSpec('data')`` on a ``jax.make_mesh`` mesh; XLA inserts the gradient
  all-reduce, and BatchNorm statistics are over the global batch, so 1 device and N
  devices compute the same step.
* :func:`make_trainer` describes the AVN to :func:`graspjax.training.loop.run` (the loop
  every trainer shares: resume of params, optimizer state, batch stats, step and the
  grain iterator, checkpoints, JSON-lines metrics from process 0, a tqdm bar, a clear
  stop on a NaN/inf loss, the eval schedule, ``config.json`` and ``environment.jsonl``);
  its evaluation is held-out AVH precision / recall at the top-k classes per cell
  (:func:`eval_step`, :func:`summarise_eval`). :func:`train` runs it.
* :func:`restore_for_inference` ``(workdir) -> InferenceModel(config, variables)``
  (unpacks as a pair; ``.predict_avh(rgb, depth, K)`` runs the net on one frame).

Multi-host: call ``jax.distributed.initialize()`` before anything else (the CLI does,
see ``graspjax train --help``); each process then feeds its own part of the batch.

Data sources: ``source='pipeline'`` (GraspNet-format data through
``graspjax.data.pipeline``) or ``source='random'`` (deterministic random frames, for
tests, benchmarks and smoke runs; see :class:`RandomDataConfig`).
"""

from __future__ import annotations

import dataclasses
import functools
import importlib
import json
import math
import os
from pathlib import Path
from typing import Any, Literal, NamedTuple

import flax.struct
import grain
import jax
import jax.numpy as jnp
import numpy as np
import optax

from graspjax import config as config_lib
from graspjax import geometry
from graspjax.avn import labels, losses
from graspjax.avn import network as avn
from graspjax.data import augment, pipeline
from graspjax.data.pipeline import DeviceIterator, PipelineConfig
from graspjax.training import loop
from graspjax.training import mesh as mesh_lib
from graspjax.training.checkpoint import restore_variables
from graspjax.training.loop import NonFiniteLossError, summarise_steps  # noqa: F401 (re-exported)
from graspjax.training.mesh import batch_sharding, state_shardings  # noqa: F401 (re-exported)

# ------------------------------------------------------------------------- configs


@dataclasses.dataclass(frozen=True)
class OptimConfig:
  """Optimiser and learning-rate schedule.

  Attributes:
    learning_rate: peak learning rate (paper 1e-3).
    schedule: 'step' (multiply by ``decay_factor`` every ``decay_every`` steps, the
      paper's), 'cosine' (to 0 at ``TrainConfig.steps``) or 'constant'.
    decay_every, decay_factor: step schedule (paper 20k, 0.1).
    warmup_steps: linear warm-up from 0 (0 disables).
    lr_scaling: how the peak learning rate follows the global batch ``B``: 'none' (the
      same at every batch), 'linear' (``learning_rate * B / reference_batch``, Goyal et
      al. 2017; with warm-up) or 'sqrt' (``learning_rate * sqrt(B / reference_batch)``,
      the rule for Adam of Malladi et al. 2022). :func:`peak_learning_rate`.
    reference_batch: the global batch ``learning_rate`` was set for (the paper's 16).
    b1, b2, eps: Adam.
    weight_decay: decoupled weight decay (AdamW) when > 0.
    grad_clip_norm: clip gradients to this global norm (0 disables).
  """

  learning_rate: float = 1e-3
  schedule: Literal["step", "cosine", "constant"] = "step"
  decay_every: int = 20_000
  decay_factor: float = 0.1
  warmup_steps: int = 0
  lr_scaling: Literal["none", "linear", "sqrt"] = "none"
  reference_batch: int = 16
  b1: float = 0.9
  b2: float = 0.999
  eps: float = 1e-8
  weight_decay: float = 0.0
  grad_clip_norm: float = 0.0


@dataclasses.dataclass(frozen=True)
class RandomDataConfig:
  """Deterministic random frames (``TrainConfig.source='random'``).

  Frame ``i`` has uniform-noise RGB, depth in [0.5, 1] m, a pinhole K, identity camera
  pose and a random binary AVH with about ``positive_fraction`` positives, all drawn
  from ``seed`` and ``i``; training record ``r`` is frame ``r % frames``, held-out
  records are frames ``frames .. frames + eval_frames - 1``.
  """

  frames: int = 2
  eval_frames: int = 2
  positive_fraction: float = 0.02
  seed: int = 0


@dataclasses.dataclass(frozen=True)
class TrainConfig:
  """Everything a training run depends on (written to ``workdir/config.json``).

  Attributes:
    model, labels, data, loss, optim: the component configs. ``data.batch_size`` is
      the global batch size and ``data.image_wh`` the network input size.
    source: 'pipeline' (``data``) or 'random' (``random``).
    steps: optimiser steps (paper 60k).
    seed: model init and the step rng.
    log_every: metrics line every N steps (also where a NaN/inf loss is detected).
    eval_every: held-out evaluation every N steps (0 disables) and at the end.
    eval_split: split of ``data.dataset`` evaluated (default ``val``, the validation
      scenes: never a test split; '' disables evaluation; any non-empty value evaluates the
      held-out frames of the random source). It must share no scene with ``data.split``.
    eval_batches: cap on evaluated batches (0: the whole split).
    eval_topk: the k of precision@k / recall@k.
    checkpoint_every: checkpoint every N steps (and at the end).
    keep_checkpoints: checkpoints kept.
    mesh_shape: shape of the ('data',) device mesh; -1 = every device.
    bn_statistics: BatchNorm statistics in training: 'global' (over the global batch, so
      every device count computes the same step) or 'device' (each device over its own
      shard, as per-GPU BatchNorm in PyTorch DDP; ``shard_map``,
      :func:`graspjax.training.mesh.per_device_value_and_grad`).
    init_from: torchvision ResNet weights (.safetensors/.npz) for the encoder ('' none).
    progress: show a tqdm bar (process 0).
  """

  model: avn.AVNConfig = avn.AVNConfig()
  labels: labels.LabelConfig = labels.LabelConfig()
  data: PipelineConfig = PipelineConfig()
  loss: losses.LossConfig = losses.LossConfig()
  optim: OptimConfig = OptimConfig()
  source: Literal["pipeline", "random"] = "pipeline"
  random: RandomDataConfig = RandomDataConfig()
  steps: int = 60_000
  seed: int = 0
  log_every: int = 50
  eval_every: int = 2_000
  eval_split: str = "val"
  eval_batches: int = 0
  eval_topk: tuple[int, ...] = (1, 5, 10)
  checkpoint_every: int = 2_000
  keep_checkpoints: int = 3
  mesh_shape: tuple[int, ...] = (-1,)
  bn_statistics: Literal["global", "device"] = "global"
  init_from: str = ""
  progress: bool = True

  @property
  def image_hw(self) -> tuple[int, int]:
    return int(self.data.image_wh[1]), int(self.data.image_wh[0])

  @property
  def batch_size(self) -> int:
    return int(self.data.batch_size)

  def validate(self) -> None:
    """Raise ``ConfigError`` naming the fields when the components disagree."""
    err = config_lib.ConfigError
    grid = avn.grid_shape(self.image_hw)
    if tuple(self.labels.grid) != grid:
      raise err(f"labels.grid {tuple(self.labels.grid)} != AVH grid {grid} of data.image_wh "
                f"{tuple(self.data.image_wh)} (output stride 4)")
    if (self.model.num_views, self.model.num_angles) != (self.labels.num_views, self.labels.num_angles):
      raise err(f"model.num_views/num_angles ({self.model.num_views}, {self.model.num_angles}) != "
                f"labels.num_views/num_angles ({self.labels.num_views}, {self.labels.num_angles})")
    if self.steps < 1 or self.log_every < 1 or self.checkpoint_every < 1:
      raise err("steps, log_every and checkpoint_every must be >= 1")
    if self.bn_statistics not in ("global", "device"):
      raise err(f"bn_statistics: expected 'global' or 'device', got {self.bn_statistics!r}")
    check_lr_scaling(self.optim)
    if self.source == "pipeline":
      loop.check_held_out(self.data.split, self.eval_split)
    if any(k < 1 or k > self.model.num_classes for k in self.eval_topk):
      raise err(f"eval_topk {self.eval_topk}: each k must be in [1, V*A={self.model.num_classes}]")


# --------------------------------------------------------------------------- state


@flax.struct.dataclass
class TrainState:
  """The whole trainable state (a pytree). Only ``params`` go to the optimiser."""

  step: jax.Array
  params: Any
  opt_state: Any
  batch_stats: Any


def check_lr_scaling(optim: OptimConfig) -> None:
  """``ConfigError`` naming ``optim.lr_scaling`` / ``optim.reference_batch`` when invalid."""
  if optim.lr_scaling not in ("none", "linear", "sqrt"):
    raise config_lib.ConfigError(
      f"optim.lr_scaling: expected 'none', 'linear' or 'sqrt', got {optim.lr_scaling!r}")
  if optim.reference_batch < 1:
    raise config_lib.ConfigError(f"optim.reference_batch: expected >= 1, got {optim.reference_batch}")


def peak_learning_rate(optim: OptimConfig, batch_size: int) -> float:
  """``optim.learning_rate`` scaled to the global ``batch_size`` by ``optim.lr_scaling``."""
  check_lr_scaling(optim)
  ratio = batch_size / optim.reference_batch
  scale = {"none": 1.0, "linear": ratio, "sqrt": math.sqrt(ratio)}[optim.lr_scaling]
  return float(optim.learning_rate) * scale


def learning_rate_schedule(config: TrainConfig) -> optax.Schedule:
  """The configured schedule ``step -> lr`` (peak: :func:`peak_learning_rate` of the
  config's global batch ``config.data.batch_size``)."""
  o = config.optim
  peak = peak_learning_rate(o, config.data.batch_size)
  if o.schedule == "step":
    main = optax.exponential_decay(
      peak, transition_steps=max(o.decay_every, 1), decay_rate=o.decay_factor, staircase=True
    )
  elif o.schedule == "cosine":
    main = optax.cosine_decay_schedule(peak, max(config.steps - o.warmup_steps, 1))
  elif o.schedule == "constant":
    main = optax.constant_schedule(peak)
  else:
    raise config_lib.ConfigError(f"optim.schedule: expected step|cosine|constant, got {o.schedule!r}")
  if o.warmup_steps <= 0:
    return main
  warm = optax.linear_schedule(0.0, peak, o.warmup_steps)
  return optax.join_schedules([warm, main], [o.warmup_steps])


def make_optimizer(config: TrainConfig, schedule: optax.Schedule | None = None) -> optax.GradientTransformation:
  """optax Adam (AdamW when ``weight_decay > 0``) on ``schedule`` (default
  :func:`learning_rate_schedule`), after optional global-norm clipping. Reads only
  ``config.optim``, so the comparators' configs use it too."""
  o = config.optim
  sched = learning_rate_schedule(config) if schedule is None else schedule
  if o.weight_decay > 0:
    opt = optax.adamw(sched, b1=o.b1, b2=o.b2, eps=o.eps, weight_decay=o.weight_decay)
  else:
    opt = optax.adam(sched, b1=o.b1, b2=o.b2, eps=o.eps)
  if o.grad_clip_norm > 0:
    opt = optax.chain(optax.clip_by_global_norm(o.grad_clip_norm), opt)
  return opt


def init_state(rng: jax.Array, config: TrainConfig) -> TrainState:
  """A fresh state (pure; run it under ``jax.eval_shape`` / ``jit``)."""
  variables = avn.init(rng, config.model, config.image_hw)
  params = variables["params"]
  return TrainState(
    step=jnp.zeros((), jnp.int32),
    params=params,
    opt_state=make_optimizer(config).init(params),
    batch_stats=variables["batch_stats"],
  )


def make_mesh(config: TrainConfig) -> jax.sharding.Mesh:
  """The ('data',) mesh of ``config.mesh_shape`` (-1: every device of every process;
  :func:`graspjax.training.mesh.make_mesh`)."""
  return mesh_lib.make_mesh(config.mesh_shape)


def create_state(config: TrainConfig, mesh) -> tuple[TrainState, TrainState]:
  """``(state, shardings)``: shapes by ``eval_shape``, then a jitted init with ``out_shardings``.

  With ``config.init_from`` the encoder is overwritten by torchvision weights.
  """
  state, shardings = mesh_lib.init_replicated(functools.partial(init_state, config=config),
                                              jax.random.key(config.seed), mesh)
  if config.init_from:
    host = {"params": jax.device_get(state.params), "batch_stats": jax.device_get(state.batch_stats)}
    loaded = avn.load_torchvision_resnet(config.init_from, host, config.model)
    put = lambda x, s: jax.make_array_from_callback(np.shape(x), s, lambda idx: np.asarray(x)[idx])  # noqa: E731
    state = state.replace(
      params=jax.tree_util.tree_map(put, loaded["params"], shardings.params),
      batch_stats=jax.tree_util.tree_map(put, loaded["batch_stats"], shardings.batch_stats),
    )
  return state, shardings


# ------------------------------------------------------------------------ the step


def _loss_and_grads(state: TrainState, batch: dict, targets, mask, config: TrainConfig, mesh):
  """``(loss, new batch_stats, grads)`` of the AVH loss, BatchNorm statistics as
  ``config.bn_statistics`` says (the global batch, or each device's shard on ``mesh``)."""
  streams = avn.model_inputs(batch, config.model)  # per-example network inputs, (B, H, W, C)

  def loss_fn(params, batch_stats, streams, targets, mask):
    logits, aux = avn.apply_streams({"params": params, "batch_stats": batch_stats}, streams,
                                    config.model, train=True)
    weight = jnp.sum(jnp.broadcast_to(mask, logits.shape)) if mask is not None else logits.size
    return losses.avh_loss(logits, targets, config.loss, mask), weight, aux["batch_stats"]

  if config.bn_statistics == "device":
    if mesh is None:
      raise ValueError("bn_statistics='device' needs the mesh (make_train_step passes it)")
    (loss, batch_stats), grads = mesh_lib.per_device_value_and_grad(loss_fn, mesh)(
      state.params, state.batch_stats, streams, targets, mask)
    return loss, batch_stats, grads

  def global_fn(params):
    loss, _, batch_stats = loss_fn(params, state.batch_stats, streams, targets, mask)
    return loss, batch_stats

  (loss, batch_stats), grads = jax.value_and_grad(global_fn, has_aux=True)(state.params)
  return loss, batch_stats, grads


def train_step(state: TrainState, batch: dict, rng: jax.Array, config: TrainConfig,
               tables: labels.GraspTable | None = None, mesh=None):
  """One optimiser step (pure).

  Args:
    state: the current :class:`TrainState`.
    batch: the pipeline's batch (``rgb`` uint8 ``(B, H, W, 3)``, ``depth``, ``K``,
      ``camera_pose``, label fields; optional ``valid`` ``(B,)``).
    rng: a base key; the step is folded in (reserved for stochastic layers and
      on-device augmentation; the AVN itself is deterministic).
    config: the run config (static).
    tables: the device table store (fields ``(S, M, ...)``) when the batch carries
      ``table_index`` (``data.labels='store'``, :func:`load_label_tables`), else None.
    mesh: the device mesh; needed by ``config.bn_statistics='device'`` only.

  Returns: ``(new_state, metrics)``, metrics a dict of float32 scalars: ``loss``,
  ``grad_norm``, ``learning_rate``, ``positive_fraction`` (of the targets).
  """
  del rng  # folded per step by callers that need randomness: jax.random.fold_in(rng, state.step)
  batch = augment.apply(batch, config.data.image_wh)  # data.augment='device': crop + jitter here
  targets = labels.avh_from_batch(batch, config.labels, tables=tables)
  mask = mesh_lib.valid_mask(batch)
  loss, batch_stats, grads = _loss_and_grads(state, batch, targets, mask, config, mesh)
  optimizer = make_optimizer(config)
  updates, opt_state = optimizer.update(grads, state.opt_state, state.params)
  params = optax.apply_updates(state.params, updates)
  metrics = {
    "loss": loss,
    "grad_norm": optax.tree.norm(grads),
    "learning_rate": jnp.asarray(learning_rate_schedule(config)(state.step), jnp.float32),
    "positive_fraction": jnp.mean((targets > 0).astype(jnp.float32)),
  }
  new_state = state.replace(step=state.step + 1, params=params, opt_state=opt_state, batch_stats=batch_stats)
  return new_state, metrics


def make_train_step(config: TrainConfig, shardings: TrainState):
  """``train_step`` jitted with donated state, the rng folded with the step.

  Call it as ``step(state, batch, rng)`` or, with ``data.labels='store'``,
  ``step(state, batch, rng, tables)``.
  """

  mesh = jax.tree_util.tree_leaves(shardings)[0].mesh

  def step(state, batch, rng, tables=None):
    return train_step(state, batch, jax.random.fold_in(rng, state.step), config, tables, mesh)

  return jax.jit(step, donate_argnums=(0,), out_shardings=(shardings, None))


# ------------------------------------------------------------------------ evaluation


def avh_topk_counts(scores: jnp.ndarray, targets: jnp.ndarray, topk, valid=None) -> dict:
  """Counts for precision / recall at the top-k classes of each cell.

  Only cells with at least one positive class count. For each such cell the ``k``
  highest-scoring classes are taken; ``hits@k`` counts how many are positive.

  Args:
    scores: ``(B, G_H, G_W, C)`` confidences; targets: same shape (positive: > 0).
    topk: tuple of k.
    valid: optional ``(B,)`` bool (padding rows count nothing).

  Returns: dict of float32 scalars: ``cells`` (positive cells), ``positives``,
  ``chance`` (sum over positive cells of positives / C, the expected precision of a
  random class), ``hits@k`` for each k.
  """
  pos = targets > 0
  cell = jnp.any(pos, axis=-1)
  if valid is not None:
    cell = cell & valid[:, None, None]
  cellf = cell.astype(jnp.float32)
  n_pos = jnp.sum(pos, axis=-1).astype(jnp.float32)
  kmax = max(topk)
  _, idx = jax.lax.top_k(scores, kmax)
  hit = jnp.take_along_axis(pos, idx, axis=-1).astype(jnp.float32)  # (B, GH, GW, kmax)
  cum = jnp.cumsum(hit, axis=-1)
  out = {
    "cells": jnp.sum(cellf),
    "positives": jnp.sum(n_pos * cellf),
    "chance": jnp.sum(n_pos / scores.shape[-1] * cellf),
  }
  for k in topk:
    out[f"hits@{k}"] = jnp.sum(cum[..., k - 1] * cellf)
  return out


def summarise_counts(counts: dict, topk) -> dict:
  """precision@k = hits@k / (k cells), recall@k = hits@k / positives, chance precision."""
  cells = max(float(counts["cells"]), 1.0)
  out = {"cells": float(counts["cells"]), "chance_precision": float(counts["chance"]) / cells}
  for k in topk:
    out[f"precision@{k}"] = float(counts[f"hits@{k}"]) / (k * cells)
    out[f"recall@{k}"] = float(counts[f"hits@{k}"]) / max(float(counts["positives"]), 1.0)
  return out


def eval_step(state: TrainState, batch: dict, config: TrainConfig,
              tables: labels.GraspTable | None = None) -> dict:
  """Held-out counts of one batch (pure): :func:`avh_topk_counts` + summed loss.

  ``tables``: the eval split's device table store when the batch carries ``table_index``.
  """
  batch = augment.apply(batch, config.data.image_wh)
  targets = labels.avh_from_batch(batch, config.labels, tables=tables)
  logits, _ = avn.apply(
    {"params": state.params, "batch_stats": state.batch_stats}, batch, config.model, train=False
  )
  valid = batch["valid"].astype(bool) if "valid" in batch else None
  counts = avh_topk_counts(losses.avh_scores(logits, config.loss), targets, tuple(config.eval_topk), valid)
  n = jnp.sum(valid) if valid is not None else jnp.asarray(logits.shape[0])
  mask = mesh_lib.valid_mask(batch)
  counts["loss_sum"] = losses.avh_loss(logits, targets, config.loss, mask) * n
  counts["frames"] = n.astype(jnp.float32)
  return counts


def evaluate(state, batches, config: TrainConfig, jitted=None, tables=None) -> dict:
  """Run :func:`eval_step` over an iterable of batches; returns the summary dict.

  ``jitted``: ``jax.jit(functools.partial(eval_step, config=config))`` to reuse;
  ``tables``: the split's device table store (``data.labels='store'``).
  """
  fn = jitted or jax.jit(functools.partial(eval_step, config=config))
  step = fn if tables is None else (lambda s, b: fn(s, b, tables=tables))  # noqa: E731
  return loop.evaluate(step, state, batches, functools.partial(summarise_eval, config=config),
                       config.eval_batches)


def summarise_eval(total: dict, config: TrainConfig) -> dict:
  """The eval summary of :func:`eval_step` counts summed over a split: precision / recall
  at k (:func:`summarise_counts`), the mean ``loss`` per frame and ``frames``."""
  out = summarise_counts(total, tuple(config.eval_topk))
  out["loss"] = float(total["loss_sum"]) / max(float(total["frames"]), 1.0)
  out["frames"] = float(total["frames"])
  return out


# ------------------------------------------------------------------- random source


def random_frame(index: int, config: TrainConfig) -> dict:
  """Frame ``index`` of the random source (numpy; see :class:`RandomDataConfig`)."""
  r = config.random
  h, w = config.image_hw
  rng = np.random.default_rng([r.seed, int(index)])
  gh, gw = config.labels.grid
  return {
    "rgb": rng.integers(0, 256, (h, w, 3), dtype=np.uint8),
    "depth": rng.uniform(0.5, 1.0, (h, w)).astype(np.float32),
    "K": geometry.intrinsics_matrix(w, w, (w - 1) / 2, (h - 1) / 2),
    "camera_pose": np.eye(4, dtype=np.float32),
    "avh": (rng.random((gh, gw, config.labels.num_classes)) < r.positive_fraction).astype(np.float32),
    "valid": np.bool_(True),
  }


class _RandomBatches:
  """grain map: global batch index -> this process's rows of that batch."""

  def __init__(self, config: TrainConfig, train: bool):
    self.config = config
    self.train = train

  def __call__(self, b):
    cfg = self.config
    pc, pi = jax.process_count(), jax.process_index()
    local = cfg.batch_size // pc
    rows = []
    for j in range(local):
      r = int(b) * cfg.batch_size + pi * local + j
      if self.train:
        frame = r % cfg.random.frames
      else:
        frame = cfg.random.frames + r % max(cfg.random.eval_frames, 1)
      rows.append(random_frame(frame, cfg))
    out = {k: np.stack([row[k] for row in rows]) for k in rows[0]}
    if not self.train:
      n_eval = cfg.random.eval_frames
      first = int(b) * cfg.batch_size + pi * local
      out["valid"] = (np.arange(first, first + local) < n_eval)
    return out


def random_iterator(config: TrainConfig, mesh, train: bool = True):
  """Checkpointable iterator of random-source batches on ``mesh`` (global arrays)."""
  if train:
    n = 2**40
  else:
    n = -(-max(config.random.eval_frames, 1) // config.batch_size)
  ds = grain.MapDataset.range(n).map(_RandomBatches(config, train))
  return DeviceIterator(iter(ds.to_iter_dataset()), mesh)


def make_iterators(config: TrainConfig, mesh):
  """``(train_iterator, make_eval_iterator or None)`` for the configured source."""
  if config.source == "random":
    make_eval = (lambda: random_iterator(config, mesh, False)) if config.eval_split else None  # noqa: E731
    return random_iterator(config, mesh, True), make_eval
  if not config.data.dataset:
    raise config_lib.ConfigError("data.dataset is empty: set --set data.dataset=PATH (or source=random)")
  train_it = pipeline.make_train_iterator(config.data, config.labels, mesh=mesh)
  make_eval = None
  if config.eval_split:
    make_eval = lambda: pipeline.make_eval_iterator(config.data, config.eval_split, config.labels, mesh=mesh)  # noqa: E731
  return train_it, make_eval


def load_label_tables(config: TrainConfig, mesh, split: str | None = None):
  """The device table store of ``split`` (default ``data.split``), replicated over
  ``mesh``, when the run rasterises from one (``source='pipeline'`` and
  ``data.labels='store'``; ``graspjax.data.pipeline.load_table_store``); else None.

  Pass it to the step from :func:`make_train_step` (or :func:`evaluate`'s ``tables``).
  """
  if config.source != "pipeline" or config.data.labels != "store":
    return None
  store, _ = pipeline.load_table_store(config.data, split, mesh=mesh)
  return store


# ---------------------------------------------------------------------------- loop


RUN_EXTENSIONS: dict[str, str] = {
  "softfas": "graspjax.avn.softfas_trainer:restore_for_inference",
}
"""Top-level ``config.json`` keys of AVN runs whose trainer extends this one (a
:class:`TrainConfig` subclass adding that field, with its own checkpointed state) ->
``"module:function"`` restoring such a run for inference. :func:`load_run_config` returns
their :class:`TrainConfig` part and :func:`restore_for_inference` hands them to the
function, so ``graspjax dump`` and the sweep read them as AVN runs."""


def _run_extension(workdir: str | os.PathLike) -> str | None:
  """The :data:`RUN_EXTENSIONS` key ``workdir/config.json`` carries, or None."""
  path = Path(workdir) / "config.json"
  if not path.is_file():
    return None
  data = json.loads(path.read_text())
  found = [k for k in RUN_EXTENSIONS if isinstance(data, dict) and k in data]
  return found[0] if found else None


def load_run_config(workdir: str | os.PathLike) -> TrainConfig:
  """The :class:`TrainConfig` a run wrote to ``workdir/config.json`` (of an extended run,
  see :data:`RUN_EXTENSIONS`: its :class:`TrainConfig` fields)."""
  path = Path(workdir) / "config.json"
  if not path.is_file():
    raise FileNotFoundError(f"{path} does not exist: not a `graspjax train` workdir")
  extension = _run_extension(workdir)
  if extension is not None:
    data = json.loads(path.read_text())
    return config_lib.from_dict(TrainConfig, {k: v for k, v in data.items() if k != extension})
  return config_lib.from_json(TrainConfig, path.read_text())


def make_trainer(config: TrainConfig, *, train_iterator=None, make_eval_iterator=None, tables=None,
                 eval_tables=None, make_state=None, make_step=None) -> loop.Trainer:
  """The AVN as a :class:`graspjax.training.loop.Trainer` (arguments as :func:`train`)."""
  config.validate()
  mesh = mesh_lib.make_mesh(config.mesh_shape, config.batch_size)
  if train_iterator is None:
    train_iterator, default_eval = make_iterators(config, mesh)
    make_eval_iterator = make_eval_iterator or default_eval
  if tables is None:
    tables = load_label_tables(config, mesh)
  if eval_tables is None and make_eval_iterator is not None and config.eval_split:
    eval_tables = load_label_tables(config, mesh, config.eval_split)
  state, shardings = (make_state or create_state)(config, mesh)
  jitted_step = (make_step or make_train_step)(config, shardings)
  jitted_eval = jax.jit(functools.partial(eval_step, config=config))
  if tables is None:
    step = jitted_step
  else:
    def step(state, batch, rng):
      return jitted_step(state, batch, rng, tables)
  if eval_tables is None:
    evaluate_batch = jitted_eval
  else:
    def evaluate_batch(state, batch):
      return jitted_eval(state, batch, tables=eval_tables)
  return loop.Trainer(
    config=config, mesh=mesh, state=state, shardings=shardings, train_step=step,
    train_batches=lambda start: train_iterator, batch_size=config.batch_size,
    checkpoint_iterator=True, eval_step=evaluate_batch if make_eval_iterator else None,
    eval_batches=make_eval_iterator, summarise_eval=functools.partial(summarise_eval, config=config),
    eval_limit=config.eval_batches,
    eval_split=config.eval_split if config.source == "pipeline" else "random")


def train(config: TrainConfig, workdir: str | os.PathLike, *, train_iterator=None, make_eval_iterator=None,
          tables=None, eval_tables=None, make_state=None, make_step=None) -> dict:
  """Train (or resume) in ``workdir`` through :func:`graspjax.training.loop.run`; returns
  the final metrics (and eval summary).

  Layout: ``config.json`` (resolved config), ``metrics.jsonl`` (one JSON object per
  log / eval event, process 0), ``environment.jsonl`` (one line per start),
  ``checkpoints/<step>/`` (Orbax: the state and the data iterator).

  Args:
    config: the run config (validated here).
    workdir: run directory (created).
    train_iterator, make_eval_iterator: override the data (default
      :func:`make_iterators`); the train iterator must be checkpointable (grain).
    tables, eval_tables: device table stores of the train / eval split for batches
      that carry ``table_index``; default (None): loaded by :func:`load_label_tables`
      when ``data.labels == 'store'``.
    make_state, make_step: for trainers that extend the AVN's (a
      :class:`TrainConfig` subclass, e.g. :mod:`graspjax.avn.softfas_trainer`): ``make_state
      (config, mesh) -> (state, shardings)`` (default :func:`create_state`) and
      ``make_step(config, shardings) -> step`` (default :func:`make_train_step`). The
      state must carry ``step``, ``params`` and ``batch_stats`` (what evaluation reads).

  Raises: :class:`graspjax.training.loop.NonFiniteLossError` on a NaN/inf loss (naming the step).
  """
  trainer = make_trainer(config, train_iterator=train_iterator, make_eval_iterator=make_eval_iterator,
                         tables=tables, eval_tables=eval_tables, make_state=make_state,
                         make_step=make_step)
  return loop.run(trainer, workdir)


# ------------------------------------------------------------------------ inference


class InferenceModel(NamedTuple):
  """A trained AVN: ``config`` (TrainConfig) and ``variables`` ({'params', 'batch_stats'}).

  Unpacks as ``config, variables = restore_for_inference(workdir)``.
  """

  config: TrainConfig
  variables: dict

  def apply(self, inputs):
    """Logits ``(B, G_H, G_W, V*A)`` of a batch (see :func:`graspjax.avn.network.apply`), eval mode."""
    return _apply_eval(self.variables, inputs, self.config.model)

  def predict_avh(self, rgb, depth=None, K=None) -> jnp.ndarray:
    """AVH confidences ``(G_H, G_W, V*A)`` of one frame (``rgb`` uint8 ``(H, W, 3)``).

    ``depth`` ``(H, W)`` metres and ``K`` ``(3, 3)`` are needed by depth modalities.
    The confidences are what the loss trained (sigmoid for BCE/focal, raw for L2).
    """
    inputs = {"rgb": jnp.asarray(rgb)[None]}
    if depth is not None:
      inputs["depth"] = jnp.asarray(depth, jnp.float32)[None]
    if K is not None:
      inputs["K"] = jnp.asarray(K, jnp.float32)[None]
    logits = self.apply(inputs)
    return losses.avh_scores(logits, self.config.loss)[0]


@functools.partial(jax.jit, static_argnums=(2,))
def _apply_eval(variables, inputs, model_config):
  return avn.apply(variables, inputs, model_config, train=False)[0]


def restore_for_inference(workdir: str | os.PathLike, step: int | None = None) -> InferenceModel:
  """Config and variables of a training run's latest (or ``step``) checkpoint.

  Arrays come back on the first local device. Raises FileNotFoundError when
  ``workdir`` has no config.json or no checkpoint.
  """
  extension = _run_extension(workdir)
  if extension is not None:
    module, _, name = RUN_EXTENSIONS[extension].partition(":")
    return getattr(importlib.import_module(module), name)(workdir, step)
  config = load_run_config(workdir)
  abstract = jax.eval_shape(functools.partial(init_state, config=config), jax.random.key(0))
  return InferenceModel(config, restore_variables(Path(workdir) / "checkpoints", abstract, step))


def count_parameters(tree) -> int:
  return int(sum(math.prod(x.shape) for x in jax.tree_util.tree_leaves(tree)))
