"""Training and inference of the point-cloud network: config, loss, pure step, loop, predictor.

* :class:`PointNetTrainConfig` composes :class:`~graspjax.pointnet.model.PointNetConfig`,
  :class:`~graspjax.pointnet.targets.TargetConfig`, :class:`DataConfig`,
  :class:`LossConfig`, :class:`graspjax.avn.trainer.OptimConfig` and
  :class:`~graspjax.pointnet.decode.DecodeConfig`. Config files
  (experiments/configs/train_pointnet_*.py) return one from ``get_config(arg)``.
* :func:`loss_fn` is the baseline's ``get_loss``: objectness cross-entropy + view-score
  MSE (on object seeds) + 0.2 x (grasp-score Huber + angle cross-entropy + width Huber
  / 0.1) at the predicted top view, on object seeds whose target score exceeds 0.1.
  In training the crop is centred on each seed's nearest label grasp point and rotated by
  that label's view frame, as the baseline does.
* :func:`train_step` ``(state, batch, config) -> (state, metrics)`` is pure and jitted
  with the state donated; :func:`make_trainer` describes the network to
  :func:`graspjax.training.loop.run` (resume, checkpoints, ``metrics.jsonl``,
  ``config.json``, the eval schedule with a final held-out eval); :func:`train` runs it.
  The data stream is a deterministic function of (seed, step), so a resumed run sees the
  same batches without a saved iterator.
* :func:`make_predictor` ``(workdir, overrides) -> predict(rgb, depth, K) -> (N, 17)``.

Data parallel over a ('data',) mesh of ``mesh_shape`` devices (every device of every
process by default; :mod:`graspjax.training.mesh`): each process builds its rows of every
batch on the host with a small thread pool, and batch statistics are over the global
batch, so 1 and N devices take the same steps.
"""

from __future__ import annotations

import concurrent.futures
import dataclasses
import functools
import os
from pathlib import Path
from typing import Callable

import jax
import jax.numpy as jnp
import numpy as np
import optax

from graspjax import config as config_lib
from graspjax.avn import trainer as avn_train
from graspjax.avn.trainer import OptimConfig, TrainState
from graspjax.data.graspnet import GraspNetDataset, frame_subset
from graspjax.pointnet import decode as decode_lib
from graspjax.pointnet import model as model_lib
from graspjax.pointnet import targets as targets_lib
from graspjax.pointnet.decode import DecodeConfig
from graspjax.pointnet.model import PointNetConfig
from graspjax.pointnet.targets import TargetConfig
from graspjax.training import loop
from graspjax.training import mesh as mesh_lib
from graspjax.training.checkpoint import restore_variables


@dataclasses.dataclass(frozen=True)
class DataConfig:
  """Where the training frames come from.

  Attributes:
    dataset: GraspNet-layout root. camera: 'kinect' | 'realsense'.
    split: scene split of the training frames; scenes: explicit scene ids instead.
    frames: frames per scene (0: all), spread with ``frame_stride``.
    batch_size: frames per step (the global batch; each process builds its share).
    workers: host threads building batches; prefetch: batches built ahead.
  """

  dataset: str = ""
  camera: str = "realsense"
  split: str = "train"
  scenes: tuple[int, ...] = ()
  frames: int = 0
  frame_stride: int = 1
  batch_size: int = 2
  workers: int = 2
  prefetch: int = 2


@dataclasses.dataclass(frozen=True)
class LossConfig:
  """The baseline's loss weights and thresholds."""

  grasp_weight: float = 0.2
  thresh_bad: float = 0.1
  max_width: float = 0.1
  huber_delta: float = 1.0


@dataclasses.dataclass(frozen=True)
class PointNetTrainConfig:
  """Everything a point-cloud network run depends on (``workdir/config.json``).

  Attributes:
    steps: optimiser steps. seed: init, data order and augmentation.
    log_every, checkpoint_every, keep_checkpoints: loop cadence.
    eval_split, eval_frames, eval_every: held-out loss on ``eval_frames`` frames of
      ``eval_split`` (one per scene in turn; '' or 0 disables).
    lr_boundaries: when set, the learning rate is ``optim.learning_rate`` times
      ``optim.decay_factor`` per boundary passed (the baseline decays by 0.1 at epochs 8,
      12 and 16); ``optim.schedule`` is then ignored (warm-up still applies).
    mesh_shape: shape of the ('data',) device mesh; -1 = every device of every process.
    progress: tqdm bar.
  """

  model: PointNetConfig = PointNetConfig()
  targets: TargetConfig = TargetConfig()
  data: DataConfig = DataConfig()
  loss: LossConfig = LossConfig()
  optim: OptimConfig = OptimConfig()
  decode: DecodeConfig = DecodeConfig()
  steps: int = 1000
  seed: int = 0
  log_every: int = 10
  checkpoint_every: int = 500
  keep_checkpoints: int = 2
  eval_split: str = ""
  eval_frames: int = 0
  eval_every: int = 0
  lr_boundaries: tuple[int, ...] = ()
  mesh_shape: tuple[int, ...] = (-1,)
  progress: bool = True

  def validate(self) -> None:
    self.model.validate()
    if self.steps < 1 or self.log_every < 1 or self.checkpoint_every < 1:
      raise config_lib.ConfigError("steps, log_every and checkpoint_every must be >= 1")
    if self.data.batch_size < 1:
      raise config_lib.ConfigError("data.batch_size must be >= 1")
    loop.check_held_out(self.data.split, self.eval_split)


# ------------------------------------------------------------------- the optimiser


def learning_rate_schedule(config: PointNetTrainConfig):
  """``step -> lr``: piecewise constant at ``lr_boundaries``, else graspjax.avn.trainer's schedule."""
  o = config.optim
  if not config.lr_boundaries:
    return avn_train.learning_rate_schedule(config)
  peak = avn_train.peak_learning_rate(o, config.data.batch_size)
  scales = {int(b): o.decay_factor for b in config.lr_boundaries}
  main = optax.piecewise_constant_schedule(peak, scales)
  if o.warmup_steps <= 0:
    return main
  warm = optax.linear_schedule(0.0, peak, o.warmup_steps)
  return optax.join_schedules([warm, main], [o.warmup_steps])


def make_optimizer(config: PointNetTrainConfig) -> optax.GradientTransformation:
  """graspjax.avn.trainer's optimizer on :func:`learning_rate_schedule`."""
  return avn_train.make_optimizer(config, learning_rate_schedule(config))


# ------------------------------------------------------------------------ the loss


def huber(x, delta: float = 1.0):
  """The baseline's Huber: ``0.5 x^2`` up to ``delta``, then linear."""
  a = jnp.abs(x)
  q = jnp.minimum(a, delta)
  return 0.5 * q * q + delta * (a - q)


def target_scores(mu: jax.Array, u_max: jax.Array) -> jax.Array:
  """``log(u_max / mu)`` where ``mu > 0``, else 0 (the baseline's score label)."""
  safe = jnp.where(mu > 0, mu, 1.0)
  return jnp.where(mu > 0, jnp.log(u_max / safe), 0.0)


def crop_frames(batch: dict, top_view: jax.Array, num_views: int) -> jax.Array:
  """Training crop rotations ``(B, Ns, 3, 3)``: ``R_pose @ R(-view_{view_map[top]}, 0)`` of
  each seed's label object, at the predicted top view."""
  vm = batch["view_map"]  # (B, O, V)
  obj = batch["grasp_object"]  # (B, Ns)
  per_seed_map = jnp.take_along_axis(vm, obj[..., None], axis=1)  # (B, Ns, V)
  label_view = jnp.take_along_axis(per_seed_map, top_view[..., None], axis=-1)[..., 0]
  # (B, Ns, 3, 3)
  rot_obj = jnp.take_along_axis(batch["object_rotation"], obj[..., None, None], axis=1)
  templates = jnp.asarray(model_lib.view_rotations(num_views))
  return rot_obj @ templates[label_view]


def loss_terms(s1: dict, s2: dict, batch: dict, top_view: jax.Array,
               config: PointNetTrainConfig) -> dict:
  """The baseline's loss terms (scalars) and ``loss`` (their weighted sum).

  ``s1``: stage 1 outputs; ``s2``: stage 2 outputs at ``top_view (B, Ns)``; ``batch``:
  the stacked records (see :func:`graspjax.pointnet.targets.make_record`).
  """
  lc = config.loss
  objectness = batch["objectness"]
  obj_loss = jnp.mean(optax.softmax_cross_entropy_with_integer_labels(s1["objectness"], objectness))
  obj_pred = jnp.argmax(s1["objectness"], -1)
  objm = (objectness > 0).astype(jnp.float32)
  mu = batch["mu"].astype(jnp.float32)  # (B, Ns, V, D)
  u_max = jnp.max(batch["mu_max"])
  score = target_scores(mu, u_max)
  view_label = jnp.max(score, axis=-1)  # (B, Ns, V)
  v = view_label.shape[-1]
  view_err = (s1["view_score"] - view_label) ** 2
  view_loss = jnp.sum(view_err * objm[..., None]) / (jnp.sum(objm) * v + 1e-6)

  take = lambda x: jnp.take_along_axis(x, top_view[..., None, None], axis=2)[:, :, 0]  # noqa: E731
  t_score = take(score)  # (B, Ns, D)
  t_angle = take(batch["angle"].astype(jnp.int32))
  t_width = take(batch["width"].astype(jnp.float32))
  mask = objm[..., None] * (t_score > lc.thresh_bad).astype(jnp.float32)
  denom = jnp.sum(mask) + 1e-6
  at = lambda x: jnp.take_along_axis(x, t_angle[..., None], axis=-1)[..., 0]  # noqa: E731
  score_loss = jnp.sum(huber(at(s2["grasp_score"]) - t_score, lc.huber_delta) * mask) / denom
  angle_ce = optax.softmax_cross_entropy_with_integer_labels(s2["angle_logits"], t_angle)
  angle_loss = jnp.sum(angle_ce * mask) / denom
  width_err = (at(s2["width"]) - t_width) / lc.max_width
  width_loss = jnp.sum(huber(width_err, lc.huber_delta) * mask) / denom
  grasp_loss = score_loss + angle_loss + width_loss
  angle_acc = jnp.sum((jnp.argmax(s2["angle_logits"], -1) == t_angle) * mask) / denom
  return {
    "loss": obj_loss + view_loss + lc.grasp_weight * grasp_loss,
    "objectness_loss": obj_loss,
    "objectness_acc": jnp.mean((obj_pred == objectness).astype(jnp.float32)),
    "view_loss": view_loss,
    "grasp_score_loss": score_loss,
    "angle_loss": angle_loss,
    "width_loss": width_loss,
    "angle_acc": angle_acc,
    "graspable_fraction": jnp.mean(mask),
  }


def _fps(batch):
  return tuple(batch[f"fps{i}"] for i in range(1, 5))


def loss_fn(params, batch_stats, batch: dict, config: PointNetTrainConfig, train: bool = True):
  """``(loss, (new_batch_stats, terms))`` of one batch (both stages)."""
  variables = {"params": params, "batch_stats": batch_stats}
  mc = config.model
  s1, bs1 = model_lib.apply_stage1(variables, batch["points"], mc, train, fps=_fps(batch))
  top_view = jnp.argmax(jax.lax.stop_gradient(s1["view_score"]), axis=-1).astype(jnp.int32)
  rot = crop_frames(batch, top_view, mc.num_views)
  s2, bs2 = model_lib.apply_stage2(variables, batch["points"], batch["grasp_point"], rot, mc, train)
  terms = loss_terms(s1, s2, batch, top_view, config)
  return terms["loss"], ({"stage1": bs1, "stage2": bs2}, terms)


# ------------------------------------------------------------------- state and step


def init_state(rng: jax.Array, config: PointNetTrainConfig) -> TrainState:
  """A fresh :class:`graspjax.avn.trainer.TrainState` (pure)."""
  variables = model_lib.init(rng, config.model)
  params = variables["params"]
  return TrainState(step=jnp.zeros((), jnp.int32), params=params,
                    opt_state=make_optimizer(config).init(params),
                    batch_stats=variables["batch_stats"])


def train_step(state: TrainState, batch: dict, config: PointNetTrainConfig):
  """One optimiser step (pure): ``(new_state, metrics)``; metrics are float32 scalars
  (the loss terms, ``grad_norm``, ``learning_rate``)."""
  (_, (batch_stats, terms)), grads = jax.value_and_grad(loss_fn, has_aux=True)(
    state.params, state.batch_stats, batch, config, True)
  updates, opt_state = make_optimizer(config).update(grads, state.opt_state, state.params)
  params = optax.apply_updates(state.params, updates)
  metrics = dict(terms)
  metrics["grad_norm"] = optax.tree.norm(grads)
  metrics["learning_rate"] = jnp.asarray(learning_rate_schedule(config)(state.step), jnp.float32)
  new = state.replace(step=state.step + 1, params=params, opt_state=opt_state,
                      batch_stats=batch_stats)
  return new, metrics


def _step_key(config: PointNetTrainConfig) -> PointNetTrainConfig:
  """``config`` with the fields a compiled step does not read reset, so runs that differ
  only in data, logging or evaluation settings share one compiled step."""
  keep_steps = config.optim.schedule == "cosine" and not config.lr_boundaries
  return PointNetTrainConfig(model=config.model, loss=config.loss, optim=config.optim,
                             lr_boundaries=config.lr_boundaries,
                             steps=config.steps if keep_steps else 1)


def make_train_step(config: PointNetTrainConfig, mesh=None):
  """:func:`train_step` jitted with the state donated: ``step(state, batch)`` (one compiled
  function per model / loss / optimiser setting and mesh in a process). With ``mesh`` the
  new state is replicated over it (data parallel; batches split over 'data')."""
  return _jitted_step(_step_key(config), mesh)


@functools.lru_cache(maxsize=4)
def _jitted_step(config: PointNetTrainConfig, mesh):
  fn = functools.partial(train_step, config=config)
  if mesh is None:
    return jax.jit(fn, donate_argnums=(0,))
  return jax.jit(fn, donate_argnums=(0,), out_shardings=(mesh_lib.replicated(mesh), None))


def eval_terms(state: TrainState, batch: dict, config: PointNetTrainConfig) -> dict:
  """Loss terms of a batch in eval mode (running BatchNorm statistics)."""
  _, (_, terms) = loss_fn(state.params, state.batch_stats, batch, config, False)
  return terms


def _eval_fn(config: PointNetTrainConfig):
  return _jitted_eval(_step_key(config))


@functools.lru_cache(maxsize=4)
def _jitted_eval(config: PointNetTrainConfig):
  return jax.jit(functools.partial(eval_terms, config=config))


def eval_step(state: TrainState, batch: dict, config: PointNetTrainConfig) -> dict:
  """:func:`eval_terms` of one held-out batch plus ``batches`` (1), summed by the loop."""
  terms = dict(_eval_fn(config)(state, batch))
  terms["batches"] = np.float32(1.0)
  return terms


def summarise_eval(total: dict) -> dict:
  """The mean of each eval term over the held-out batches."""
  total = dict(total)
  n = max(float(total.pop("batches")), 1.0)
  return {k: float(v) / n for k, v in total.items()}


# ------------------------------------------------------------------------------ data


def frame_list(config: PointNetTrainConfig, split: str | None = None) -> list[tuple[int, int]]:
  """(scene, frame) pairs of the training split (or ``split``)."""
  dc = config.data
  ds = GraspNetDataset(dc.dataset, dc.camera)
  if dc.scenes and split is None:
    scenes = list(dc.scenes)
  else:
    scenes = ds.scene_ids(split or dc.split, missing="skip")
  pairs = []
  for s in scenes:
    frames = ds.frame_ids(s)
    if split is None:
      frames = frame_subset(frames, dc.frames, dc.frame_stride)
    pairs += [(int(s), int(f)) for f in frames]
  if not pairs:
    raise config_lib.ConfigError(f"data: no frames in {dc.dataset} ({dc.camera}, "
                                 f"split {split or dc.split})")
  return pairs


def stack(records: list[dict]) -> dict:
  return {k: np.stack([r[k] for r in records]) for k in records[0]}


class RecordStream:
  """Deterministic batches: batch ``b`` holds records ``b*B .. b*B+B-1`` of the infinite
  stream whose epoch ``e`` is ``permutation(seed, e)`` of :func:`frame_list`; record
  ``r``'s randomness (point sampling, label subsets, augmentation) comes from
  ``default_rng([seed, r])``. Each process builds only its rows of a batch
  (:func:`graspjax.training.mesh.process_rows`; all of them on one process). Batches are
  built ahead by ``data.workers`` threads."""

  def __init__(self, config: PointNetTrainConfig, start_batch: int = 0, pairs=None):
    self.config = config
    self.pairs = pairs if pairs is not None else frame_list(config)
    self.dataset = GraspNetDataset(config.data.dataset, config.data.camera)
    self.views = model_lib.template_views(config.model.num_views)
    self.next_batch = start_batch
    self._pool = concurrent.futures.ThreadPoolExecutor(max(config.data.workers, 1))
    self._queue = []

  def pair(self, record: int) -> tuple[int, int]:
    n = len(self.pairs)
    epoch, i = divmod(int(record), n)
    perm = np.random.default_rng([self.config.seed, 7, epoch]).permutation(n)
    return self.pairs[perm[i]]

  def record(self, record: int) -> dict:
    scene, frame = self.pair(record)
    rng = np.random.default_rng([self.config.seed, int(record)])
    c = self.config
    return targets_lib.make_record(self.dataset, scene, frame, c.model.sa_points,
                                   c.model.num_points, c.targets, rng, self.views)

  def batch(self, b: int) -> dict:
    bs = self.config.data.batch_size
    return stack([self.record(b * bs + j) for j in mesh_lib.process_rows(bs)])

  def __iter__(self):
    return self

  def __next__(self) -> dict:
    while len(self._queue) < max(self.config.data.prefetch, 1):
      b = self.next_batch + len(self._queue)
      self._queue.append(self._pool.submit(self.batch, b))
    fut = self._queue.pop(0)
    self.next_batch += 1
    return fut.result()

  def close(self):
    self._pool.shutdown(wait=False, cancel_futures=True)


def eval_records(config: PointNetTrainConfig) -> list[dict]:
  """The held-out records: ``eval_frames`` frames of ``eval_split``, scenes in turn,
  frames spread over each scene, fixed randomness (no augmentation)."""
  if not config.eval_split or config.eval_frames <= 0:
    return []
  ds = GraspNetDataset(config.data.dataset, config.data.camera)
  scenes = ds.scene_ids(config.eval_split, missing="skip")
  views = model_lib.template_views(config.model.num_views)
  tc = dataclasses.replace(config.targets, augment=False)
  out = []
  for i in range(config.eval_frames):
    s = scenes[i % len(scenes)]
    frames = ds.frame_ids(s)
    f = frames[(i // len(scenes)) * 37 % len(frames)]
    rng = np.random.default_rng([config.seed, 99, i])
    out.append(targets_lib.make_record(ds, s, f, config.model.sa_points, config.model.num_points,
                                       tc, rng, views))
  return out


# ------------------------------------------------------------------------------ loop


def load_run_config(workdir) -> PointNetTrainConfig:
  """The :class:`PointNetTrainConfig` a run wrote to ``workdir/config.json``."""
  path = Path(workdir) / "config.json"
  if not path.is_file():
    raise FileNotFoundError(f"{path} does not exist: not a point-cloud network workdir")
  return config_lib.from_json(PointNetTrainConfig, path.read_text())


def eval_batches(records: list[dict], batch_size: int, mesh) -> list[dict]:
  """The held-out records in global batches of ``batch_size`` on ``mesh`` (the last one
  padded by repeating its last record: a static batch size; that record weighs a little
  more)."""
  out = []
  for i in range(0, len(records), batch_size):
    chunk = records[i:i + batch_size]
    chunk = chunk + [chunk[-1]] * (batch_size - len(chunk))
    out.append(mesh_lib.global_batch(stack(chunk), mesh))
  return out


def make_trainer(config: PointNetTrainConfig, *, batches=None) -> loop.Trainer:
  """The point-cloud network as a :class:`graspjax.training.loop.Trainer` (``batches`` as
  :func:`train`)."""
  config.validate()
  mesh = mesh_lib.make_mesh(config.mesh_shape, config.data.batch_size)
  state, shardings = mesh_lib.init_replicated(functools.partial(init_state, config=config),
                                              jax.random.key(config.seed), mesh)
  jitted = make_train_step(config, mesh)

  def step(state, batch, rng):
    del rng  # the network's step is deterministic; its randomness is in the records
    return jitted(state, batch)

  def train_batches(start: int):
    if batches is not None:
      return mesh_lib.OnMesh(batches, mesh, whole=True)
    return mesh_lib.OnMesh(RecordStream(config, start_batch=start), mesh, whole=False)

  held_out: list[dict] = []

  def make_eval():
    if not held_out:
      held_out.extend(eval_batches(eval_records(config), config.data.batch_size, mesh))
    return held_out

  has_eval = bool(config.eval_split) and config.eval_frames > 0
  return loop.Trainer(
    config=config, mesh=mesh, state=state, shardings=shardings, train_step=step,
    train_batches=train_batches, batch_size=config.data.batch_size, checkpoint_iterator=False,
    eval_step=functools.partial(eval_step, config=config) if has_eval else None,
    eval_batches=make_eval if has_eval else None, summarise_eval=summarise_eval,
    eval_split=config.eval_split, rate_name="frames_per_second")


def train(config: PointNetTrainConfig, workdir: str | os.PathLike, *, batches=None) -> dict:
  """Train (or resume) in ``workdir`` through :func:`graspjax.training.loop.run`; returns
  ``{'train': last metrics, 'eval': ..., 'step': int, 'state': TrainState}``.

  Layout: ``config.json``, ``metrics.jsonl`` (``kind`` train / eval lines; a held-out eval
  every ``eval_every`` steps and at the end when ``eval_split`` and ``eval_frames`` are
  set), ``environment.jsonl``, ``checkpoints/<step>/`` (Orbax: step, params, optimizer
  state, batch stats).

  Args:
    batches: optional iterable of whole global host batches to use instead of the dataset
      stream (tests); it is not checkpointed (a resumed run starts it again).

  Raises: :class:`graspjax.training.loop.NonFiniteLossError` on a NaN/inf loss.
  """
  return loop.run(make_trainer(config, batches=batches), workdir)


# ------------------------------------------------------------------------- inference


def restore(workdir, overrides=()) -> tuple[PointNetTrainConfig, dict]:
  """``(config with overrides applied, variables)`` of a run's newest checkpoint."""
  config = config_lib.apply_overrides(load_run_config(workdir), overrides)
  abstract = jax.eval_shape(functools.partial(init_state, config=config), jax.random.key(0))
  return config, restore_variables(Path(workdir) / "checkpoints", abstract)


def frame_points(depth: np.ndarray, K: np.ndarray, num_points: int, max_depth: float, seed: int):
  """Inference cloud of a frame: valid depth (``<= max_depth`` when > 0), ``num_points``
  sampled with ``default_rng(seed)``. Returns ``(sampled (N, 3), all valid (M, 3))``."""
  cloud = targets_lib.depth_cloud(depth, K)
  flat = targets_lib.valid_points(cloud, max_depth)
  if flat.shape[0] == 0:
    return None, None
  pick = flat[targets_lib.sample_indices(flat.shape[0], num_points, np.random.default_rng(seed))]
  pts = cloud.reshape(-1, 3)
  return pts[pick], pts[flat]


Predictor = Callable[[np.ndarray, np.ndarray, np.ndarray], np.ndarray]


def make_predictor(workdir: str, overrides: list[str] = ()) -> Predictor:
  """A function ``predict(rgb uint8 (H, W, 3), depth float32 (H, W) m (0 invalid), K (3, 3))
  -> (N, 17) float32`` grasps in the camera frame (GraspNet layout, object id -1).

  ``overrides``: dotted ``key=value`` settings of the run's config, e.g.
  ``decode.collision_detection=true``. The RGB image is not used (the network sees the
  cloud only). No ground-truth segmentation or workspace crop is used; ``targets.max_depth``
  applies when set.
  """
  config, variables = restore(workdir, overrides)
  mc, dc = config.model, config.decode

  @jax.jit
  def run(points):
    out = model_lib.forward_eval(variables, points[None], mc)
    one = jax.tree_util.tree_map(lambda x: x[0], {k: out[k] for k in (
      "objectness", "top_view", "seed_xyz", "grasp_score", "angle_logits", "width")})
    return decode_lib.decode(one, mc.num_views)

  def predict(rgb, depth, K):
    del rgb
    depth = np.asarray(depth, np.float32)
    pts, full = frame_points(depth, np.asarray(K, np.float32), mc.num_points,
                             config.targets.max_depth, dc.seed)
    if pts is None:
      return np.zeros((0, 17), np.float32)
    rows, mask = jax.device_get(run(jnp.asarray(pts)))
    rows = np.asarray(rows)[np.asarray(mask)]
    if dc.collision_detection and rows.shape[0]:
      hit = decode_lib.collision_mask(rows, full, dc.voxel_size, dc.approach_distance,
                                      dc.collision_thresh)
      rows = rows[~hit]
    if dc.sort:
      rows = rows[np.argsort(-rows[:, 0], kind="stable")]
    return rows.astype(np.float32)

  return predict
