"""Training and inference of the planar baselines (GG-CNN, Chu et al.).

* Configs: :class:`GGCNNTrainConfig` and :class:`ChuTrainConfig` (field ``kind`` names the
  model; ``graspjax.config`` overrides and JSON round trip work on them). They reuse
  :class:`graspjax.data.pipeline.PipelineConfig` (frames, crops, colour jitter, the grasp
  tables shipped with every batch: ``data.labels='device'``) and
  :class:`graspjax.avn.trainer.OptimConfig`.
* Labels: each batch's grasp table becomes that image's ground-truth rectangles on device
  (:func:`graspjax.planar.rectangles.table_rects`, graspnetAPI's ``to_rect_grasp_group``
  rule with the network image's K), then GG-CNN maps or Chu anchor labels.
* :func:`train_step` is pure (``(state, batch, rng) -> (state, metrics)``; the rng is folded
  with the step), jitted with the state donated; data parallel over a ('data',) mesh.
* :func:`train` ``(config, workdir) -> dict``: :func:`make_trainer` through
  :func:`graspjax.training.loop.run` (resume of state + grain iterator, ``config.json``,
  ``metrics.jsonl`` with train lines and held-out loss lines, a stop on a NaN/inf loss:
  :class:`graspjax.training.loop.NonFiniteLossError`).
* :func:`make_predictor` ``(workdir, overrides) -> predict(rgb, depth, K) -> (N, 17)``: a full
  resolution frame in, 6-DoF grasps in its camera frame out (centred crop of the
  network's aspect ratio resized to the network input, as the evaluation pipeline; the
  rectangles are mapped back to the full frame and converted with graspnetAPI's
  ``to_grasp_group`` rule on the full-resolution depth and K).
"""

from __future__ import annotations

import dataclasses
import functools
import json
import os
from pathlib import Path
from typing import Any, Callable, Literal, Sequence

import jax
import jax.numpy as jnp
import numpy as np
import optax

from graspjax import config as config_lib
from graspjax.avn import labels as labels_lib
from graspjax.avn import trainer as avn_train
from graspjax.avn.trainer import OptimConfig, TrainState
from graspjax.data import augment, frames, pipeline
from graspjax.data.pipeline import PipelineConfig
from graspjax.planar import chu, ggcnn
from graspjax.planar.rectangles import (
  RectLabelConfig,
  Rects,
  compact_rects,
  rect_grasps,
  table_rects,
)
from graspjax.training import loop
from graspjax.training import mesh as mesh_lib
from graspjax.training.checkpoint import restore_variables
from graspjax.training.loop import NonFiniteLossError

__all__ = ["GGCNNTrainConfig", "ChuTrainConfig", "train", "train_step", "make_predictor",
           "load_run_config", "restore", "NonFiniteLossError"]


@dataclasses.dataclass(frozen=True)
class GGCNNTrainConfig:
  """A GG-CNN training run (written to ``workdir/config.json``).

  Attributes:
    kind: 'ggcnn' (selects the model when a workdir is read back).
    model: :class:`graspjax.planar.ggcnn.GGCNNConfig` (architecture, targets, decoding).
    labels: :class:`RectLabelConfig` (which grasps become rectangles).
    data: the input pipeline; ``data.image_wh`` is the network input (any size),
      ``data.labels`` must be 'device'.
    optim: optax Adam and schedule (GG-CNN: Adam, lr 1e-3).
    steps, seed, log_every, eval_every, eval_split, eval_batches, checkpoint_every,
    keep_checkpoints, mesh_shape, progress: as :class:`graspjax.avn.trainer.TrainConfig`
      (evaluation is the held-out loss on ``eval_split``, '' disables).
  """

  kind: Literal["ggcnn"] = "ggcnn"
  model: ggcnn.GGCNNConfig = ggcnn.GGCNNConfig()
  labels: RectLabelConfig = RectLabelConfig()
  data: PipelineConfig = PipelineConfig(image_wh=(192, 108), batch_size=8)
  optim: OptimConfig = OptimConfig(schedule="constant")
  steps: int = 2000
  seed: int = 0
  log_every: int = 20
  eval_every: int = 500
  eval_split: str = "val"
  eval_batches: int = 8
  checkpoint_every: int = 500
  keep_checkpoints: int = 3
  mesh_shape: tuple[int, ...] = (-1,)
  progress: bool = True


@dataclasses.dataclass(frozen=True)
class ChuTrainConfig:
  """A Chu et al. training run; fields as :class:`GGCNNTrainConfig` with
  ``model`` a :class:`graspjax.planar.chu.ChuConfig` and ``data.image_wh`` multiples of 16."""

  kind: Literal["chu"] = "chu"
  model: chu.ChuConfig = chu.ChuConfig()
  labels: RectLabelConfig = RectLabelConfig()
  data: PipelineConfig = PipelineConfig(image_wh=(256, 144), batch_size=8)
  optim: OptimConfig = OptimConfig(schedule="constant", learning_rate=1e-3)
  steps: int = 2000
  seed: int = 0
  log_every: int = 20
  eval_every: int = 500
  eval_split: str = "val"
  eval_batches: int = 8
  checkpoint_every: int = 500
  keep_checkpoints: int = 3
  mesh_shape: tuple[int, ...] = (-1,)
  progress: bool = True


PlanarConfig = GGCNNTrainConfig | ChuTrainConfig
CONFIG_CLASSES = {"ggcnn": GGCNNTrainConfig, "chu": ChuTrainConfig}


def image_hw(config: PlanarConfig) -> tuple[int, int]:
  return int(config.data.image_wh[1]), int(config.data.image_wh[0])


def validate(config: PlanarConfig) -> None:
  """Raise ``ConfigError`` naming the field when the config cannot train."""
  err = config_lib.ConfigError
  if config.kind not in CONFIG_CLASSES or not isinstance(config, CONFIG_CLASSES[config.kind]):
    raise err(f"kind {config.kind!r} does not match {type(config).__name__}")
  if config.data.labels != "device":
    raise err(f"data.labels: planar training needs 'device' (grasp tables in the batch), got {config.data.labels!r}")
  if config.steps < 1 or config.log_every < 1 or config.checkpoint_every < 1:
    raise err("steps, log_every and checkpoint_every must be >= 1")
  if config.labels.max_rects < 1:
    raise err(f"labels.max_rects must be >= 1, got {config.labels.max_rects}")
  loop.check_held_out(config.data.split, config.eval_split)
  if config.kind == "chu":
    chu.feature_shape(image_hw(config))


# ------------------------------------------------------------------------ the models


def init_variables(rng: jax.Array, config: PlanarConfig) -> dict:
  """``{'params', 'batch_stats'}`` of the configured model (GG-CNN has no batch stats)."""
  if config.kind == "ggcnn":
    v = ggcnn.init(rng, config.model, image_hw(config))
    return {"params": v["params"], "batch_stats": {}}
  return chu.init(rng, config.model, image_hw(config))


def init_state(rng: jax.Array, config: PlanarConfig) -> TrainState:
  """A fresh :class:`graspjax.avn.trainer.TrainState` (pure)."""
  v = init_variables(rng, config)
  return TrainState(step=jnp.zeros((), jnp.int32), params=v["params"],
                    opt_state=avn_train.make_optimizer(config).init(v["params"]),
                    batch_stats=v["batch_stats"])


def batch_rects(batch: dict, config: PlanarConfig) -> tuple[Rects, jax.Array]:
  """Ground-truth rectangles ``(B, R)`` of a pipeline batch (network pixels), at most
  ``R = config.labels.max_rects`` per image (:func:`compact_rects`), and ``(B,)`` how many
  valid rectangles of each image did not fit."""
  table = labels_lib.GraspTable.from_batch(batch).without_orientations()
  depth = batch["depth"] if config.labels.visibility else None
  size = int(config.labels.max_rects)

  def one(t, p, k, d=None):
    return compact_rects(table_rects(t, p, k, config.labels, depth=d), size)

  if depth is None:
    return jax.vmap(one)(table, batch["camera_pose"], batch["K"])
  return jax.vmap(one)(table, batch["camera_pose"], batch["K"], depth)


def ggcnn_targets(batch: dict, config: GGCNNTrainConfig) -> tuple[dict, jax.Array]:
  rects, dropped = batch_rects(batch, config)
  return jax.vmap(lambda r: ggcnn.rasterize_targets(r, image_hw(config), config.model))(rects), dropped


def chu_targets(batch: dict, config: ChuTrainConfig, rng: jax.Array) -> tuple[dict, jax.Array]:
  rects, dropped = batch_rects(batch, config)
  anchors = jnp.asarray(chu.make_anchors(image_hw(config), config.model))
  boxes, cls, valid = jax.vmap(lambda r: chu.rect_boxes(r, image_hw(config), config.model))(rects)
  keys = jax.random.split(rng, boxes.shape[0])
  targets = jax.vmap(lambda b, c, v, k: chu.anchor_targets(anchors, b, c, v, config.model, k))(
    boxes, cls, valid, keys)
  return targets, dropped


def model_loss(params, batch_stats, batch: dict, rng: jax.Array, config: PlanarConfig, train: bool):
  """``(loss, (metrics, new_batch_stats))`` of a batch for either model (pure)."""
  batch = augment.apply(batch, config.data.image_wh)  # data.augment='device': crop + jitter here
  valid = batch.get("valid")
  if config.kind == "ggcnn":
    targets, dropped = ggcnn_targets(batch, config)
    pred = ggcnn.apply({"params": params}, batch["depth"], config.model)
    total, parts = ggcnn.loss(pred, targets, valid)
    parts["positive_fraction"] = jnp.mean(targets["q"])
    parts["rects_dropped"] = jnp.mean(dropped.astype(jnp.float32))
    return total, (parts, batch_stats)
  targets, dropped = chu_targets(batch, config, rng)
  logits, deltas, new_stats = chu.apply({"params": params, "batch_stats": batch_stats}, batch["rgb"],
                                        batch["depth"], config.model, train)
  total, parts = chu.loss(logits, deltas, targets, config.model, valid)
  parts["rects_dropped"] = jnp.mean(dropped.astype(jnp.float32))
  return total, (parts, new_stats)


def train_step(state: TrainState, batch: dict, rng: jax.Array, config: PlanarConfig):
  """One optimiser step (pure). ``rng`` is used as given (callers fold in the step)."""

  def loss_fn(params):
    return model_loss(params, state.batch_stats, batch, rng, config, True)

  (loss, (parts, batch_stats)), grads = jax.value_and_grad(loss_fn, has_aux=True)(state.params)
  optimizer = avn_train.make_optimizer(config)
  updates, opt_state = optimizer.update(grads, state.opt_state, state.params)
  params = optax.apply_updates(state.params, updates)
  metrics = {"loss": loss, "grad_norm": optax.tree.norm(grads),
             "learning_rate": jnp.asarray(avn_train.learning_rate_schedule(config)(state.step), jnp.float32),
             **parts}
  return state.replace(step=state.step + 1, params=params, opt_state=opt_state, batch_stats=batch_stats), metrics


def make_train_step(config: PlanarConfig, shardings):
  """:func:`train_step` jitted with donated state; the rng folded with the step."""

  def step(state, batch, rng):
    return train_step(state, batch, jax.random.fold_in(rng, state.step), config)

  return jax.jit(step, donate_argnums=(0,), out_shardings=(shardings, None))


def eval_step(state: TrainState, batch: dict, config: PlanarConfig) -> dict:
  """Summed held-out loss of one batch (pure)."""
  loss, (parts, _) = model_loss(state.params, state.batch_stats, batch, jax.random.key(0), config, False)
  n = jnp.sum(batch["valid"]) if "valid" in batch else jnp.asarray(batch["depth"].shape[0])
  out = {k: v * n for k, v in parts.items()}
  out["loss"] = loss * n
  out["frames"] = n.astype(jnp.float32)
  return out


# ---------------------------------------------------------------------------- loop


def load_run_config(workdir: str | os.PathLike) -> PlanarConfig:
  """The config a planar run wrote to ``workdir/config.json`` (class chosen by ``kind``)."""
  path = Path(workdir) / "config.json"
  if not path.is_file():
    raise FileNotFoundError(f"{path} does not exist: not a planar `graspjax train` workdir")
  data = json.loads(path.read_text())
  kind = data.get("kind")
  if kind not in CONFIG_CLASSES:
    raise config_lib.ConfigError(f"{path}: field 'kind' is {kind!r}, expected one of {sorted(CONFIG_CLASSES)}")
  return config_lib.from_dict(CONFIG_CLASSES[kind], data)


def _iterators(config: PlanarConfig, mesh):
  if not config.data.dataset:
    raise config_lib.ConfigError("data.dataset is empty: set --set data.dataset=PATH")
  label_config = labels_lib.LabelConfig()
  train_it = pipeline.make_train_iterator(config.data, label_config, mesh=mesh)
  make_eval = None
  if config.eval_split:
    make_eval = lambda: pipeline.make_eval_iterator(config.data, config.eval_split, label_config, mesh=mesh)  # noqa: E731
  return train_it, make_eval


def summarise_eval(total: dict) -> dict:
  """The held-out summary of :func:`eval_step` sums: each term per frame, and ``frames``."""
  total = dict(total)
  n = max(float(total.pop("frames")), 1.0)
  summary = {k: float(v) / n for k, v in total.items()}
  summary["frames"] = n
  return summary


def make_trainer(config: PlanarConfig, *, train_iterator=None, make_eval_iterator=None) -> loop.Trainer:
  """The planar model of ``config`` as a :class:`graspjax.training.loop.Trainer`
  (arguments as :func:`train`)."""
  validate(config)
  mesh = mesh_lib.make_mesh(config.mesh_shape, config.data.batch_size)
  if train_iterator is None:
    train_iterator, default_eval = _iterators(config, mesh)
    make_eval_iterator = make_eval_iterator or default_eval
  state, shardings = mesh_lib.init_replicated(functools.partial(init_state, config=config),
                                              jax.random.key(config.seed), mesh)
  return loop.Trainer(
    config=config, mesh=mesh, state=state, shardings=shardings,
    train_step=make_train_step(config, shardings), train_batches=lambda start: train_iterator,
    batch_size=config.data.batch_size, checkpoint_iterator=True,
    eval_step=jax.jit(functools.partial(eval_step, config=config)) if make_eval_iterator else None,
    eval_batches=make_eval_iterator, summarise_eval=summarise_eval, eval_limit=config.eval_batches,
    eval_split=config.eval_split, description=f"train {config.kind}")


def train(config: PlanarConfig, workdir: str | os.PathLike, *, train_iterator=None,
          make_eval_iterator=None) -> dict:
  """Train (or resume) a planar model in ``workdir`` through :func:`graspjax.training.loop.run`.

  Layout as :func:`graspjax.avn.trainer.train`: ``config.json``, ``metrics.jsonl``,
  ``environment.jsonl``, ``checkpoints/<step>/``. ``train_iterator`` / ``make_eval_iterator``
  override the data (the train iterator must be checkpointable, e.g. a pipeline
  ``DeviceIterator``).

  Returns: ``{'train': last train metrics, 'eval': last held-out summary, 'step': int,
  'state': TrainState}``.

  Raises: :class:`graspjax.training.loop.NonFiniteLossError` on a NaN/inf loss.
  """
  trainer = make_trainer(config, train_iterator=train_iterator, make_eval_iterator=make_eval_iterator)
  return loop.run(trainer, workdir)


# ----------------------------------------------------------------------- inference


def restore(workdir: str | os.PathLike, step: int | None = None) -> tuple[PlanarConfig, dict]:
  """``(config, {'params', 'batch_stats'})`` of a run's latest (or ``step``) checkpoint, on
  the first local device. Raises FileNotFoundError without config.json or checkpoint."""
  config = load_run_config(workdir)
  abstract = jax.eval_shape(functools.partial(init_state, config=config), jax.random.key(0))
  return config, restore_variables(Path(workdir) / "checkpoints", abstract, step)


def network_rects(variables: dict, rgb: jax.Array, depth: jax.Array, config: PlanarConfig) -> Rects:
  """Predicted rectangles of one network-resolution frame (pure; network pixels).

  Args: ``rgb`` uint8 ``(H, W, 3)``, ``depth`` float32 ``(H, W)`` metres (the network image).
  """
  if config.kind == "ggcnn":
    raw = ggcnn.apply({"params": variables["params"]}, depth[None], config.model)
    return ggcnn.decode({k: v[0] for k, v in raw.items()}, config.model)
  logits, deltas, _ = chu.apply(variables, rgb[None], depth[None], config.model, False)
  anchors = jnp.asarray(chu.make_anchors(depth.shape, config.model))
  return chu.detect(logits[0], deltas[0], anchors, config.model)


def network_frame(rgb: np.ndarray, depth: np.ndarray, K: np.ndarray, image_wh, mode: str = "resize"):
  """:func:`graspjax.data.frames.network_frame` plus its region: ``(rgb, depth (nearest), K,
  crop (x0, y0, w, h))`` (``mode``: the model's ``PipelineConfig.frame``; the planar configs'
  16:9 network sizes make ``resize`` and ``crop`` the same whole-frame region on 16:9 frames)."""
  return (*frames.network_frame(rgb, depth, K, image_wh, mode),
          frames.network_crop(depth.shape, image_wh, mode))


def rects_to_full_frame(rects: Rects, crop, image_wh) -> Rects:
  """Rectangles in network pixels -> pixels of the full frame (inverse of crop + resize).

  ``u = (u' + 0.5) w / W' - 0.5 + x0`` (cv2.resize's pixel-centre mapping) for centre and
  open point (exact for any scale); the height scales by ``sqrt(sx sy)`` (exact when the
  network keeps the frame's aspect ratio, ``sx = sy``, as the planar configs do).
  """
  x0, y0, cw, ch = crop
  sx, sy = cw / image_wh[0], ch / image_wh[1]

  def back(p):
    return jnp.stack([(p[:, 0] + 0.5) * sx - 0.5 + x0, (p[:, 1] + 0.5) * sy - 0.5 + y0], -1)

  return dataclasses.replace(rects, center=back(rects.center), open=back(rects.open),
                             height=rects.height * float(np.sqrt(sx * sy)))


def make_predictor(workdir: str, overrides: Sequence[str] = ()) -> Callable[[np.ndarray, np.ndarray, np.ndarray], np.ndarray]:
  """A trained planar model as ``predict(rgb, depth, K) -> (N, 17) float32`` grasps.

  Args:
    workdir: a GG-CNN or Chu training workdir (config.json + checkpoints/).
    overrides: dotted ``key=value`` overrides of its config (decoding, e.g.
      ``model.decode.num_peaks=50`` for GG-CNN or ``model.nms_iou=0.5`` for Chu).

  The returned function takes a full-resolution frame -- ``rgb`` uint8 ``(H, W, 3)``,
  ``depth`` float32 ``(H, W)`` metres (0 invalid), ``K`` ``(3, 3)`` -- and returns its grasps
  in the camera frame, best score first (graspnetAPI's ``to_grasp_group`` rule: depth at
  the rectangle centre, approach along the camera axis, grasp depth 0.02 m).
  """
  config, variables = restore(workdir)
  config = config_lib.apply_overrides(config, list(overrides))
  wh = tuple(int(x) for x in config.data.image_wh)
  net = jax.jit(functools.partial(network_rects, config=config))

  @jax.jit
  def to_grasps(rects, depth, K):
    return rect_grasps(rects, depth, K)

  def predict(rgb, depth, K) -> np.ndarray:
    rgb = np.asarray(rgb)
    depth = np.where(np.isfinite(depth), np.asarray(depth, np.float32), 0.0).astype(np.float32)
    K = np.asarray(K, np.float64)
    if rgb.shape[:2] != depth.shape or rgb.ndim != 3:
      raise ValueError(f"make_predictor: rgb {rgb.shape} and depth {depth.shape} must be (H, W, 3) and (H, W)")
    rgb_n, depth_n, _, crop = network_frame(rgb, depth, K, wh, config.data.frame)
    rects = rects_to_full_frame(net(variables, jnp.asarray(rgb_n), jnp.asarray(depth_n)), crop, wh)
    out, valid = jax.device_get(to_grasps(rects, jnp.asarray(depth), jnp.asarray(K, jnp.float32)))
    out = np.asarray(out)[np.asarray(valid)]
    return out[np.argsort(-out[:, 0], kind="stable")].astype(np.float32)

  predict.config = config
  return predict


def count_parameters(tree: Any) -> int:
  return avn_train.count_parameters(tree)
