"""Training the AVN through the soft Fast Analytic Search.

The AVN only ranks anchors: a candidate's pose (the cell centre back-projected at the
cell's robust depth, the class's anchor rotation; :func:`graspjax.search.detector.decode`)
does not depend on the network's parameters, only which candidates are ranked first
does. So a loss that flows from the search to the AVN has to flow through the
candidates' confidences. For each training image this trainer

1. decodes the ``top_n`` candidates (per-cell ``top_k`` classes, then the image's best)
   from the AVN's own confidences, exactly as the detector does (the selection is held
   constant for the derivative: it is a discrete choice);
2. runs the soft FAS (:func:`graspjax.search.soft.soft_fas`, temperatures ``tau`` metres and
   ``count_tau`` points) on the batch's depth and K for them: ``F_i``, the soft
   probability that some ``(w, delta)`` is collision-free and non-empty;
3. reads the label quality ``q_i`` of each candidate: the friction-valued ground-truth
   AVH (``clip(1.1 - mu, 0.1, 1)`` of the best label grasp in that cell and class, 0
   where no label grasp lands; the same rasteriser as the AVH targets);
4. weights the candidates by ``w_i = softmax_i(s_i / temperature)`` over the image's
   covered candidates, ``s_i`` the raw AVN output (logit) of the candidate's cell and
   class: the Plackett-Luce probability that candidate ``i`` is ranked first;
5. adds to the AVH loss ``weight_feasibility * (1 - E_w[F])`` and
   ``weight_quality * (1 - E_w[F q])``, averaged over the batch's images.

Why this form: ``d E_w[F] / d s_i = w_i (F_i - E_w[F]) / temperature``. It raises the
outputs of candidates the search can complete above the average of the image's top
candidates and lowers the others by the same total, so it re-ranks (the order is all
the detector and the AP read) without inflating every output against the AVH loss's
calibration, and its size is bounded (<= 1 / temperature per image). ``F`` is soft, so
a candidate one millimetre from feasible counts more than one buried in the surface.
``E_w[F q]`` is the expected label quality of the grasp the search returns, counting 0
for candidates no label supports; it ranks "feasible and labelled good" first.

Second experiment, ``learn_dims``: the search's gripper dimensions
(:class:`graspjax.search.fas.GripperDims` fields, ``dims = config dims * exp(g)``, ``g``
trained with its own Adam at ``dims_learning_rate``) are fitted so that the soft
feasibility predicts the labels: a class-balanced cross-entropy between ``F_i`` and
``q_i > 0`` over the candidates, weighted by ``stop_gradient(w_i)``
(``weight_calibration``). Maximising ``E_w[F]`` in the dimensions would only shrink the
gripper (a smaller gripper collides less), so the ranking terms use
``stop_gradient(F)`` and the dimensions learn from the calibration term alone; the
labels see the objects' hidden sides, the search only the depth image, so the fit says
how much bigger (or smaller) a search gripper must be for its verdicts to agree with
the labels. ``workdir/gripper.json`` gets the learned dimensions and the
``graspjax dump --set fas.NAME=VALUE`` overrides that use them.

With every weight 0 and no ``learn_dims`` the step is :func:`graspjax.avn.trainer.train_step`
itself (the same computation, bit for bit): the AVH-only control through this trainer.

Runs are ordinary AVN runs for ``graspjax dump``, ``predict`` and the sweep: their
``config.json`` carries the key ``softfas`` (:data:`graspjax.avn.trainer.RUN_EXTENSIONS`), so
:func:`graspjax.avn.trainer.load_run_config` returns the :class:`graspjax.avn.trainer.TrainConfig`
part and :func:`graspjax.avn.trainer.restore_for_inference` comes here.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import os
from pathlib import Path
from typing import Any, Literal

import flax.struct
import jax
import jax.numpy as jnp
import numpy as np
import optax
from etils import epath

from graspjax import config as config_lib
from graspjax.avn import labels, losses
from graspjax.avn import network as avn
from graspjax.avn import trainer as train_lib
from graspjax.data import augment
from graspjax.search import detector
from graspjax.search import fas as fas_lib
from graspjax.search import soft as soft_lib
from graspjax.training import loop
from graspjax.training import mesh as mesh_lib
from graspjax.training.checkpoint import restore_on_first_device, restore_variables

DIM_FIELDS: tuple[str, ...] = fas_lib.GripperDims._fields
"""The :class:`graspjax.search.fas.GripperDims` fields, in the order of the state's log-scales."""


@dataclasses.dataclass(frozen=True)
class SoftFASLossConfig:
  """The soft-FAS loss and the learnable gripper (see the module docstring).

  Attributes:
    weight_feasibility: weight of ``1 - E_w[F]`` (0 = off).
    weight_quality: weight of ``1 - E_w[F q]`` (0 = off).
    top_k: classes per cell decoded into candidates (the detector's default: 3).
    top_n: candidates per image searched (static; cost is linear in it).
    temperature: of the softmax over the candidates' raw outputs (logits).
    tau: soft FAS box-face temperature, m. count_tau: its count temperature, points.
    fas: the search (grid, n_min, ``window`` in pixels of the network image, cell depth
      statistic, occlusion). Candidates whose window does not cover the gripper's search
      volume (:func:`graspjax.search.fas.window_origin`) are left out of the expectations.
    learn_dims: :class:`graspjax.search.fas.GripperDims` fields to learn (e.g.
      ``("height", "finger_width", "depth_base")``; empty: none).
    weight_calibration: weight of the dimensions' calibration cross-entropy.
    dims_learning_rate: Adam learning rate of the dimensions' log-scales.
    init_from: a ``graspjax train`` AVN workdir whose latest params and batch statistics
      start this run (fine-tuning; '' = the usual init). Its model config must match.
    kernel: 'factored' (default): :func:`soft_fas_factored`, the same function as
      :func:`graspjax.search.soft.soft_fas` evaluated per axis (about 10x fewer transcendentals);
      'reference': :func:`graspjax.search.soft.soft_fas` itself. With ``fas.occlusion_thickness >
      0`` the reference is used either way (its occluded segments do not factor).
  """

  weight_feasibility: float = 0.0
  weight_quality: float = 0.0
  top_k: int = 3
  top_n: int = 16
  temperature: float = 1.0
  tau: float = 3e-3
  count_tau: float = 0.5
  fas: fas_lib.FASConfig = fas_lib.FASConfig(window=40)
  learn_dims: tuple[str, ...] = ()
  weight_calibration: float = 1.0
  dims_learning_rate: float = 1e-2
  init_from: str = ""
  kernel: Literal["factored", "reference"] = "factored"

  @property
  def active(self) -> bool:
    """Whether the step differs from :func:`graspjax.avn.trainer.train_step`."""
    return self.weight_feasibility > 0 or self.weight_quality > 0 or bool(self.learn_dims)


@dataclasses.dataclass(frozen=True)
class SoftFASTrainConfig(train_lib.TrainConfig):
  """A :class:`graspjax.avn.trainer.TrainConfig` plus ``softfas`` (:class:`SoftFASLossConfig`)."""

  softfas: SoftFASLossConfig = SoftFASLossConfig()

  def validate(self) -> None:
    super().validate()
    err = config_lib.ConfigError
    if self.bn_statistics != "global":
      raise err(f"bn_statistics {self.bn_statistics!r}: the soft-FAS fine-tuning computes batch "
                "statistics over the global batch only ('global')")
    s = self.softfas
    for name in ("weight_feasibility", "weight_quality", "weight_calibration"):
      if not getattr(s, name) >= 0:
        raise err(f"softfas.{name}: expected >= 0, got {getattr(s, name)}")
    if not (s.temperature > 0 and s.tau > 0 and s.count_tau > 0 and s.dims_learning_rate > 0):
      raise err(f"softfas.temperature, tau, count_tau and dims_learning_rate must be > 0, got "
                f"{s.temperature}, {s.tau}, {s.count_tau}, {s.dims_learning_rate}")
    if not 1 <= s.top_k <= self.model.num_classes or s.top_n < 1:
      raise err(f"softfas.top_k {s.top_k} must be in [1, V*A={self.model.num_classes}] and "
                f"softfas.top_n {s.top_n} >= 1")
    bad = [d for d in s.learn_dims if d not in DIM_FIELDS]
    if bad or len(set(s.learn_dims)) != len(s.learn_dims):
      raise err(f"softfas.learn_dims {list(s.learn_dims)}: expected distinct names from "
                f"{list(DIM_FIELDS)}")
    if "corridor_length" in s.learn_dims and s.fas.corridor_length <= 0:
      raise err("softfas.learn_dims has corridor_length but softfas.fas.corridor_length is 0 (the "
                "corridor is off; a log-scale cannot move 0)")


def base_config(config: SoftFASTrainConfig) -> train_lib.TrainConfig:
  """The :class:`graspjax.avn.trainer.TrainConfig` part of ``config`` (what inference reads)."""
  names = [f.name for f in dataclasses.fields(train_lib.TrainConfig)]
  return train_lib.TrainConfig(**{n: getattr(config, n) for n in names})


# --------------------------------------------------------------------------- state


@flax.struct.dataclass
class SoftFASState:
  """:class:`graspjax.avn.trainer.TrainState` plus the gripper's log-scales.

  Attributes: ``step``, ``params``, ``opt_state``, ``batch_stats`` as the AVN's;
  ``gripper`` float32 ``(len(DIM_FIELDS),)`` log-scales of the search's dimensions
  (dims = config dims * exp(gripper); 0 = the config's); ``gripper_opt_state`` its Adam.
  """

  step: jax.Array
  params: Any
  opt_state: Any
  batch_stats: Any
  gripper: jax.Array
  gripper_opt_state: Any


def gripper_optimizer(config: SoftFASTrainConfig) -> optax.GradientTransformation:
  return optax.adam(config.softfas.dims_learning_rate)


def init_state(rng: jax.Array, config: SoftFASTrainConfig) -> SoftFASState:
  """A fresh state (pure): :func:`graspjax.avn.trainer.init_state` and zero log-scales."""
  base = train_lib.init_state(rng, config)
  gripper = jnp.zeros((len(DIM_FIELDS),), jnp.float32)
  return SoftFASState(step=base.step, params=base.params, opt_state=base.opt_state,
                      batch_stats=base.batch_stats, gripper=gripper,
                      gripper_opt_state=gripper_optimizer(config).init(gripper))


def create_state(config: SoftFASTrainConfig, mesh) -> tuple[SoftFASState, SoftFASState]:
  """``(state, shardings)``, replicated over ``mesh``: the AVN's state as
  :func:`graspjax.avn.trainer.create_state` makes it (same values for the same seed), then
  ``softfas.init_from``'s params and batch statistics when set."""
  base, base_shardings = train_lib.create_state(config, mesh)
  replicated = jax.sharding.NamedSharding(mesh, jax.sharding.PartitionSpec())
  gripper = jax.device_put(jnp.zeros((len(DIM_FIELDS),), jnp.float32), replicated)
  g_opt = jax.device_put(gripper_optimizer(config).init(gripper), replicated)
  state = SoftFASState(step=base.step, params=base.params, opt_state=base.opt_state,
                       batch_stats=base.batch_stats, gripper=gripper, gripper_opt_state=g_opt)
  shardings = jax.tree_util.tree_map(lambda _: replicated, state)
  if config.softfas.init_from:
    source = config.softfas.init_from
    try:
      model = train_lib.restore_for_inference(source)
    except FileNotFoundError as e:
      raise config_lib.ConfigError(f"softfas.init_from {source}: {e}") from e
    for name in ("params", "batch_stats"):
      mine, theirs = getattr(state, name), model.variables[name]
      same = jax.tree.structure(mine) == jax.tree.structure(theirs) and all(
        a.shape == b.shape for a, b in zip(jax.tree.leaves(mine), jax.tree.leaves(theirs)))
      if not same:
        raise config_lib.ConfigError(f"softfas.init_from {source}: its {name} do not fit this run's "
                                     f"model config (model.* differs from {source}/config.json)")
    state = state.replace(
      params=jax.tree.map(lambda x, s: jax.device_put(x, s), model.variables["params"], shardings.params),
      batch_stats=jax.tree.map(lambda x, s: jax.device_put(x, s), model.variables["batch_stats"],
                               shardings.batch_stats))
  del base_shardings
  return state, shardings


def gripper_dims(log_scales: jax.Array, config: fas_lib.FASConfig) -> fas_lib.GripperDims:
  """The search's dimensions ``config dims * exp(log_scales)`` (``(len(DIM_FIELDS),)``)."""
  base = fas_lib.gripper_dims(config)
  return fas_lib.GripperDims(*(v * jnp.exp(log_scales[i]) for i, v in enumerate(base)))


def learn_mask(config: SoftFASTrainConfig) -> np.ndarray:
  """float32 ``(len(DIM_FIELDS),)``: 1 for the learned dimensions."""
  return np.array([1.0 if f in config.softfas.learn_dims else 0.0 for f in DIM_FIELDS], np.float32)


# ---------------------------------------------------------------- factored soft FAS


def _log_slab(a, lo, hi, tau):
  """``log sigmoid((a - lo) / tau) + log sigmoid((hi - a) / tau)`` (one axis of
  :func:`graspjax.search.soft._log_in_box`), broadcast."""
  return jax.nn.log_sigmoid((a - lo) / tau) + jax.nn.log_sigmoid((hi - a) / tau)


def soft_fas_factored_candidate(depth, K, point, rotation, config: fas_lib.FASConfig,
                                dims: fas_lib.GripperDims | None = None, tau: float = 1e-3,
                                count_tau: float = 0.25) -> soft_lib.SoftFASResult:
  """:func:`graspjax.search.soft.soft_fas_candidate` (no occlusion) for ONE candidate, factored.

  The soft membership of a point in a gripper box is a product of one factor per axis
  (``exp`` of the sum of :func:`_log_slab` terms). Along the approach axis only ``delta``
  moves the boxes, across it only ``w``, and the height slab is fixed, so for the whole
  ``(w, delta)`` grid the soft collision and grasp-space counts are sums over points of
  ``X[delta, p] * Y[p, w] * Z[p]``: small matmuls of ``(n_d, P)`` and ``(P, n_w)``
  factors instead of ``n_d * n_w * P`` box tests (the hard search's ``'factored'`` method,
  with sigmoids). Same function as the reference up to float rounding (tests).

  Args: as :func:`graspjax.search.soft.soft_fas_candidate` (``depth (H, W)`` with ``H, W >=
  config.window``; the window origin from :func:`graspjax.search.fas.window_origin`, constant).

  Returns: :class:`graspjax.search.soft.SoftFASResult`.
  """
  if config.occlusion_thickness > 0:
    raise ValueError("soft_fas_factored_candidate: occlusion_thickness > 0 does not factor; use "
                     "graspjax.search.soft.soft_fas_candidate")
  dims = fas_lib.gripper_dims(config) if dims is None else dims
  point = jnp.asarray(point, jnp.float32)
  rotation = jnp.asarray(rotation, jnp.float32)
  K = jnp.asarray(K, jnp.float32)
  v0, u0, _ = fas_lib.window_origin(jax.lax.stop_gradient(point), jax.lax.stop_gradient(rotation),
                                    jax.lax.stop_gradient(K), depth.shape, config)
  pts, valid = fas_lib.window_points(depth, K, v0, u0, config.window)
  local = (pts - point) @ rotation  # (P, 3) gripper frame, relative to p
  uw, ud, flat = fas_lib._grid_axes(config)
  uw, ud = jnp.asarray(uw), jnp.asarray(ud)
  x = local[None, :, 0] - ud[:, None]  # (n_d, P)
  y = local[:, 1][:, None]  # (P, 1)
  half = uw[None, :] / 2  # (1, n_w)
  d, h, f, b = dims.grasp_depth, dims.height, dims.finger_width, dims.depth_base
  vz = valid.astype(jnp.float32) * jnp.exp(_log_slab(local[:, 2], -h / 2, h / 2, tau))  # (P,)
  x_finger = jnp.exp(_log_slab(x, -b, d, tau)) * vz  # fingers and grasp space share it
  x_palm = jnp.exp(_log_slab(x, -(b + f), -b, tau)) * vz
  y_sides = jnp.exp(_log_slab(y, -(half + f), -half, tau)) + jnp.exp(_log_slab(y, half, half + f, tau))
  y_palm = jnp.exp(_log_slab(y, -(half + f), half + f, tau))
  y_inner = jnp.exp(_log_slab(y, -half, half, tau))
  hi = jax.lax.Precision.HIGHEST
  # (n_d, n_w) soft counts
  n_collision = jnp.dot(x_finger, y_sides, precision=hi) + jnp.dot(x_palm, y_palm, precision=hi)
  n_inner = jnp.dot(x_finger, y_inner, precision=hi)
  if config.corridor_length > 0:
    back = -(b + f)
    lc, wc, hc = dims.corridor_length, dims.corridor_width, dims.corridor_height
    in_c = (jnp.exp(_log_slab(x, back - lc, back, tau) + _log_slab(local[:, 1], -wc / 2, wc / 2, tau)
                    + _log_slab(local[:, 2], -hc / 2, hc / 2, tau)) * valid.astype(jnp.float32))
    n_collision = n_collision + in_c.sum(-1)[:, None]
  log_f = (jax.nn.log_sigmoid((0.5 - n_collision) / count_tau)
           + jax.nn.log_sigmoid((n_inner - config.n_min + 0.5) / count_tau)).reshape(-1)[jnp.asarray(flat)]
  weights, feasibility = soft_lib.soft_select(log_f)
  widths, deltas = (jnp.asarray(a) for a in fas_lib.search_order(config))
  delta = jnp.sum(weights * deltas)
  return soft_lib.SoftFASResult(
    feasibility=feasibility, width=jnp.sum(weights * widths), delta=delta,
    translation=point + delta * rotation[:, 0], weights=weights, config_feasibility=jnp.exp(log_f))


def soft_fas_factored(depth, K, point, rotation, config: fas_lib.FASConfig,
                      dims: fas_lib.GripperDims | None = None, tau: float = 1e-3,
                      count_tau: float = 0.25) -> soft_lib.SoftFASResult:
  """:func:`soft_fas_factored_candidate` vmapped over ``N`` candidates of one image, as
  :func:`graspjax.search.soft.soft_fas` (depth ``(H, W)`` padded to the window; point ``(N, 3)``,
  rotation ``(N, 3, 3)``)."""
  depth = jnp.asarray(depth, jnp.float32)
  ph, pw = max(0, config.window - depth.shape[0]), max(0, config.window - depth.shape[1])
  if ph or pw:
    depth = jnp.pad(depth, ((0, ph), (0, pw)))
  return jax.vmap(lambda p, r: soft_fas_factored_candidate(depth, K, p, r, config, dims, tau, count_tau))(
    point, rotation)


# -------------------------------------------------------------------------- the loss


def detector_config(config: SoftFASTrainConfig) -> detector.DetectorConfig:
  """The decoding of the training candidates (the detector's, with ``softfas`` sizes)."""
  s = config.softfas
  return detector.DetectorConfig(num_views=config.model.num_views, num_angles=config.model.num_angles,
                                 top_k=s.top_k, top_n=s.top_n, fas=s.fas, nms=False, tie_break=0.0)


def label_quality(batch: dict, config: SoftFASTrainConfig, targets: jax.Array,
                  tables: labels.GraspTable | None = None) -> jax.Array:
  """Label quality ``(B, G_H, G_W, V*A)`` in [0, 1]: the friction-valued ground-truth
  AVH (:attr:`graspjax.avn.labels.LabelConfig.value` ``'friction'``) of the batch's grasp
  tables; ``targets`` itself when the batch carries a ready AVH (random source) or the
  labels are friction-valued already."""
  if "avh" in batch or config.labels.value == "friction":
    return targets
  return labels.avh_from_batch(batch, dataclasses.replace(config.labels, value="friction"), tables=tables)


def image_terms(logits, depth, K, quality, dims: fas_lib.GripperDims, config: SoftFASTrainConfig) -> dict:
  """The soft-FAS pieces of ONE image.

  Args:
    logits: ``(G_H, G_W, V*A)`` raw AVN outputs (differentiable).
    depth: ``(H, W)`` metres of the network image; K ``(3, 3)`` its intrinsics.
    quality: ``(G_H, G_W, V*A)`` label quality (:func:`label_quality`).
    dims: the search's gripper dimensions (differentiable).
    config: static.

  Returns: dict of ``(N,)`` arrays (``N = softfas.top_n``): ``weight`` (softmax over the
  covered candidates, 0 elsewhere; sums to 1 when any is covered), ``feasibility``
  (soft FAS, differentiable in ``dims``), ``quality``, ``mask`` (a decoded candidate
  whose window covers its search volume), ``decoded``.
  """
  s = config.softfas
  depth = jax.lax.stop_gradient(jnp.asarray(depth, jnp.float32))
  K = jnp.asarray(K, jnp.float32)
  scores = jax.lax.stop_gradient(losses.avh_scores(logits, config.loss))
  cand = detector.decode(depth, K, scores, detector_config(config))
  gy, gx, cls = cand["cell"][:, 0], cand["cell"][:, 1], cand["cls"]
  padded = (max(depth.shape[0], s.fas.window), max(depth.shape[1], s.fas.window))  # soft_fas pads so
  covered = jax.vmap(lambda p, r: fas_lib.window_origin(p, r, K, padded, s.fas)[2])(
    cand["point"], cand["rotation"])
  mask = cand["mask"] & covered
  search = soft_lib.soft_fas if s.kernel == "reference" or s.fas.occlusion_thickness > 0 else soft_fas_factored
  soft = search(depth, K, cand["point"], cand["rotation"], s.fas, dims, s.tau, s.count_tau)
  out = logits[gy, gx, cls].astype(jnp.float32) / s.temperature
  weight = jax.nn.softmax(jnp.where(mask, out, -1e30)) * mask
  weight = weight / jnp.maximum(weight.sum(), 1e-30)
  return {"weight": weight, "feasibility": soft.feasibility, "quality": quality[gy, gx, cls],
          "mask": mask, "decoded": cand["mask"]}


def softfas_terms(logits, batch: dict, quality, gripper: jax.Array, config: SoftFASTrainConfig,
                  per_candidate: bool = False) -> dict:
  """The batch's soft-FAS loss terms and metrics (float32 scalars).

  Args:
    logits: ``(B, G_H, G_W, V*A)`` raw AVN outputs; batch: with ``depth (B, H, W)``,
    ``K (B, 3, 3)`` and optional ``valid (B,)``; quality: ``(B, G_H, G_W, V*A)``;
    gripper: ``(len(DIM_FIELDS),)`` log-scales.

  Returns: dict with ``expected_feasibility`` ``E_w[F]`` and ``expected_quality``
  ``E_w[F q]`` (means over the images with a covered candidate; differentiable in the
  logits through ``w``, ``F`` held constant), ``calibration`` (the dimensions'
  balanced cross-entropy; differentiable in ``gripper`` only), and metrics:
  ``mean_feasibility`` (unweighted, over covered candidates), ``covered_fraction`` (of
  decoded candidates), ``labelled_fraction`` (covered candidates with ``q > 0``),
  ``images`` (counted images); with ``per_candidate`` also ``candidates``, the
  :func:`image_terms` dict of every image (``(B, N)`` arrays).
  """
  dims = gripper_dims(gripper, config.softfas.fas)
  per = jax.vmap(lambda lg, d, k, q: image_terms(lg, d, k, q, dims, config))(
    logits, batch["depth"], batch["K"], quality)
  w, feas, q, m = per["weight"], per["feasibility"], per["quality"], per["mask"].astype(jnp.float32)
  image = jnp.any(per["mask"], -1)
  if "valid" in batch:
    image = image & batch["valid"].astype(bool)
  image = image.astype(jnp.float32)
  n_img = jnp.maximum(image.sum(), 1.0)
  f_const = jax.lax.stop_gradient(feas)
  e_f = jnp.sum(image * jnp.sum(w * f_const, -1)) / n_img
  e_q = jnp.sum(image * jnp.sum(w * f_const * q, -1)) / n_img
  # the dimensions: balanced cross-entropy of F against "a label grasp supports it"
  wc = jax.lax.stop_gradient(w) * image[:, None]
  pos = (q > 0).astype(jnp.float32)
  log_f = jnp.log(jnp.clip(feas, 1e-6, 1.0))
  log_not = jnp.log(jnp.clip(1.0 - feas, 1e-6, 1.0))
  wp, wn = wc * pos, wc * (1.0 - pos)
  calibration = (-jnp.sum(wp * log_f) / jnp.maximum(wp.sum(), 1e-6)
                 - jnp.sum(wn * log_not) / jnp.maximum(wn.sum(), 1e-6))
  decoded = per["decoded"].astype(jnp.float32)
  extra = {"candidates": per} if per_candidate else {}
  return {
    **extra,
    "expected_feasibility": e_f,
    "expected_quality": e_q,
    "calibration": calibration,
    "mean_feasibility": jnp.sum(m * f_const) / jnp.maximum(m.sum(), 1.0),
    "covered_fraction": m.sum() / jnp.maximum(decoded.sum(), 1.0),
    "labelled_fraction": jnp.sum(m * pos) / jnp.maximum(m.sum(), 1.0),
    "images": image.sum(),
  }


def objective(params, gripper, batch_stats, batch: dict, targets, quality, config: SoftFASTrainConfig,
              per_candidate: bool = False):
  """The total loss ``(loss, (new_batch_stats, metrics))`` (pure; differentiable in
  ``params`` and ``gripper``): the AVH loss plus the weighted soft-FAS terms; metrics
  are ``avh_loss`` and the :func:`softfas_terms` entries."""
  s = config.softfas
  logits, aux = avn.apply({"params": params, "batch_stats": batch_stats}, batch, config.model, train=True)
  avh = losses.avh_loss(logits, targets, config.loss, mesh_lib.valid_mask(batch))
  terms = softfas_terms(logits, batch, quality, gripper, config, per_candidate)
  loss = (avh + s.weight_feasibility * (1.0 - terms["expected_feasibility"])
          + s.weight_quality * (1.0 - terms["expected_quality"]))
  if s.learn_dims:
    loss = loss + s.weight_calibration * terms["calibration"]
  return loss, (aux["batch_stats"], {"avh_loss": avh, **terms})


def train_step(state: SoftFASState, batch: dict, rng: jax.Array, config: SoftFASTrainConfig,
               tables: labels.GraspTable | None = None):
  """One optimiser step (pure); :func:`graspjax.avn.trainer.train_step` itself when
  ``config.softfas`` is inactive.

  Returns ``(new_state, metrics)``: the base metrics (``loss`` = the total) plus
  ``avh_loss``, the :func:`softfas_terms` entries and ``dims.NAME`` (m) of the learned
  dimensions.
  """
  if not config.softfas.active:
    base = train_lib.TrainState(step=state.step, params=state.params, opt_state=state.opt_state,
                            batch_stats=state.batch_stats)
    new, metrics = train_lib.train_step(base, batch, rng, config, tables)
    return state.replace(step=new.step, params=new.params, opt_state=new.opt_state,
                         batch_stats=new.batch_stats), metrics
  del rng
  batch = augment.apply(batch, config.data.image_wh)  # data.augment='device'
  targets = labels.avh_from_batch(batch, config.labels, tables=tables)
  quality = label_quality(batch, config, targets, tables)
  (loss, (batch_stats, extra)), (g_params, g_gripper) = jax.value_and_grad(
    objective, argnums=(0, 1), has_aux=True)(state.params, state.gripper, state.batch_stats, batch,
                                            targets, quality, config)
  updates, opt_state = train_lib.make_optimizer(config).update(g_params, state.opt_state, state.params)
  params = optax.apply_updates(state.params, updates)
  g_gripper = g_gripper * jnp.asarray(learn_mask(config))
  g_updates, g_opt = gripper_optimizer(config).update(g_gripper, state.gripper_opt_state, state.gripper)
  gripper = state.gripper + g_updates * jnp.asarray(learn_mask(config))
  metrics = {
    "loss": loss,
    "grad_norm": optax.tree.norm(g_params),
    "learning_rate": jnp.asarray(train_lib.learning_rate_schedule(config)(state.step), jnp.float32),
    "positive_fraction": jnp.mean((targets > 0).astype(jnp.float32)),
    **extra,
  }
  dims = gripper_dims(gripper, config.softfas.fas)
  for name in config.softfas.learn_dims:
    metrics[f"dims.{name}"] = getattr(dims, name)
  new_state = state.replace(step=state.step + 1, params=params, opt_state=opt_state,
                            batch_stats=batch_stats, gripper=gripper, gripper_opt_state=g_opt)
  return new_state, metrics


def make_train_step(config: SoftFASTrainConfig, shardings: SoftFASState):
  """:func:`train_step` jitted with donated state, the rng folded with the step (as
  :func:`graspjax.avn.trainer.make_train_step`)."""

  def step(state, batch, rng, tables=None):
    return train_step(state, batch, jax.random.fold_in(rng, state.step), config, tables)

  return jax.jit(step, donate_argnums=(0,), out_shardings=(shardings, None))


# ---------------------------------------------------------------------------- loop


def learned_gripper(state: SoftFASState, config: SoftFASTrainConfig) -> dict:
  """``{'dims': {field: m}, 'log_scales': {field: g}, 'dump_set': ['fas.NAME=VALUE', ...]}``
  of a state (host side; ``dump_set`` lists the learned fields only)."""
  g = np.asarray(jax.device_get(state.gripper), np.float64)
  dims = {f: float(v) for f, v in zip(DIM_FIELDS, jax.device_get(gripper_dims(jnp.asarray(g, jnp.float32),
                                                                                 config.softfas.fas)))}
  return {"dims": dims, "log_scales": dict(zip(DIM_FIELDS, map(float, g))),
          "dump_set": [f"fas.{f}={dims[f]:.6g}" for f in config.softfas.learn_dims]}


def train(config: SoftFASTrainConfig, workdir: str | os.PathLike, **kwargs) -> dict:
  """Train (or resume) in ``workdir`` through :func:`graspjax.training.loop.run`: the AVN's
  trainer (:func:`graspjax.avn.trainer.make_trainer`: data, evaluation) with this module's
  state and step (same layout, metrics, checkpoints and evaluation). With
  ``softfas.learn_dims`` also writes ``workdir/gripper.json`` (:func:`learned_gripper`,
  process 0). ``kwargs`` go to :func:`graspjax.avn.trainer.make_trainer`."""
  if not isinstance(config, SoftFASTrainConfig):
    raise TypeError(f"softfas_trainer.train: expected a SoftFASTrainConfig, got {type(config).__name__}")
  trainer = train_lib.make_trainer(config, make_state=create_state, make_step=make_train_step, **kwargs)
  result = loop.run(trainer, workdir)
  if config.softfas.learn_dims:
    result["gripper"] = learned_gripper(result["state"], config)
    if loop.is_main_process():
      loop.write_text(epath.Path(workdir) / "gripper.json", json.dumps(result["gripper"], indent=2) + "\n")
  return result


def load_run_config(workdir: str | os.PathLike) -> SoftFASTrainConfig:
  """The whole :class:`SoftFASTrainConfig` a run wrote to ``workdir/config.json``."""
  path = Path(workdir) / "config.json"
  if not path.is_file():
    raise FileNotFoundError(f"{path} does not exist: not a `graspjax train` workdir")
  return config_lib.from_json(SoftFASTrainConfig, path.read_text())


def restore(workdir: str | os.PathLike, step: int | None = None) -> tuple[SoftFASTrainConfig, SoftFASState]:
  """``(config, state)`` of a run's latest (or ``step``) checkpoint, on the first local device."""
  config = load_run_config(workdir)
  abstract = jax.eval_shape(functools.partial(init_state, config=config), jax.random.key(0))
  state = restore_on_first_device(Path(workdir) / "checkpoints", abstract, step)
  return config, state


def restore_for_inference(workdir: str | os.PathLike, step: int | None = None) -> train_lib.InferenceModel:
  """The run's AVN as :func:`graspjax.avn.trainer.restore_for_inference` gives an ordinary run's
  (its config is the :class:`graspjax.avn.trainer.TrainConfig` part)."""
  config = load_run_config(workdir)
  abstract = jax.eval_shape(functools.partial(init_state, config=config), jax.random.key(0))
  variables = restore_variables(Path(workdir) / "checkpoints", abstract, step)
  return train_lib.InferenceModel(base_config(config), variables)
