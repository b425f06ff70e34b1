"""Frames in, grasps out: the detector loop that ``dump``, ``predict``, the demo and the sweep share.

* :class:`DumpConfig`: everything a dump depends on (candidate source, camera, frames,
  network size, detector and ground-truth label settings), resolved by
  :func:`resolve_dump_config` from a source, optional model config and ``--set`` style
  overrides;
* :func:`load_model`: the trained AVN of a ``graspjax train`` workdir;
* :func:`predict_frame`: grasps ``(N, 17)`` of one checked frame;
* :func:`read_frame`: one checked full-resolution frame of a dataset;
* :func:`dump`: every selected frame of a dataset -> ``OUT/scene_XXXX/<camera>/NNNN.npy``
  (resumable; frames are read ahead by a pool of reader threads while the detector runs;
  ``N`` frames go through one jitted call, the AVN and the detector fused for ``avn``
  (:func:`avn_detect`), split over the host's local devices (:func:`dump_mesh`); the files
  are written by a few threads off the detector's path; ``engine`` spreads the scenes over
  processes).

Candidate sources: ``avn`` (the Angle-View Net's AVH), ``gt`` (the ground-truth AVH
rasterised from the per-scene grasp tables; only labelled pairs become candidates, see
:data:`GT_MIN_SCORE`), ``random`` (random orientations at random valid cells) and
``pointnet_fas`` (the AVH of the trained point-cloud comparator's grasps,
:mod:`graspjax.pointnet.hybrid`), each searched by the same FAS
(:mod:`graspjax.search.detector`). ``frame.workspace`` restricts the cells candidates may take
(:mod:`graspjax.search.workspace`: every cell, the ground-truth segmentation's, or those above
the table plane fitted to the frame's depth).

How a frame reaches the network and FAS (:class:`FrameConfig`, ``--set frame.KEY=VALUE``):
the network sees the whole frame resized to its input size (aspect not kept, as the paper
does; ``frame.mode=crop``: the centred crop of its aspect ratio, graspjax's first frame handling),
:func:`graspjax.data.frames.network_frame`; FAS searches the same region of the frame at
the frame's own resolution (``frame.fas_stride`` decimates it;
:func:`graspjax.data.frames.search_frame`), with its window and point buffer scaled to that
resolution's focal length (:func:`graspjax.search.fas.scale_to_focal`). ``frame.fas_input=network``
searches the network-resolution depth instead (the first handling). Grasps are in the camera
frame of the original image either way.
"""

from __future__ import annotations

import collections
import concurrent.futures as cf
import contextlib
import dataclasses
import functools
import json
import os
from pathlib import Path
from typing import Any, Callable, Iterable, Iterator, Sequence

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import PartitionSpec
from tqdm import tqdm

from graspjax import config as config_lib
from graspjax import engines, outputs
from graspjax import grasps as grasps_lib
from graspjax import registry as models
from graspjax.avn import labels as labels_lib
from graspjax.avn import losses
from graspjax.avn import network as avn
from graspjax.avn import trainer as avn_trainer
from graspjax.data import frames as frames_lib
from graspjax.data import tables as tables_lib
from graspjax.data.frames import InputError
from graspjax.data.graspnet import DatasetError, GraspNetDataset
from graspjax.io import atomic_open, folder_lock
from graspjax.pointnet import hybrid
from graspjax.search import detector, fas
from graspjax.search import workspace as workspace_lib
from graspjax.training import mesh as mesh_lib

GT_MIN_SCORE = 0.05
"""Default ``min_score`` of the gt source: ground-truth AVHs are 0 at unlabelled classes
(binary labels are 1, friction-valued labels >= 0.1), so only labelled pairs become
candidates (override with ``--set min_score=...``)."""

DETECTOR_SOURCES = ("avn", "gt", "random", "pointnet_fas")
"""Sources whose candidates go through the AVH -> FAS -> NMS detector (``pointnet_fas``: the
AVH of Fang et al.'s predicted grasps, :mod:`graspjax.pointnet.hybrid`)."""


def sources() -> tuple[str, ...]:
  """Every dump source: the detector's and the comparators' (:data:`graspjax.registry.PREDICTORS`)."""
  return DETECTOR_SOURCES + tuple(models.PREDICTORS)


def trained(source: str) -> bool:
  """Whether ``source`` needs a trained model (the AVN or a comparator)."""
  return source != "gt" and source != "random"


@dataclasses.dataclass(frozen=True)
class FrameConfig:
  """How a frame reaches the network and the search.

  Attributes:
    mode: ``resize`` (the whole frame, aspect not kept; default) or ``crop`` (the centred
      crop of the network's aspect ratio); for ``avn`` it is the model's
      (``PipelineConfig.frame``), so training and inference agree.
    fas_input: ``frame`` (default): FAS searches the frame's own depth over that region,
      at its resolution; ``network``: the network-resolution depth (nearest resize).
    fas_stride: with ``fas_input=frame``, search every ``fas_stride``-th pixel (point
      spacing ``z * fas_stride / f``; see :func:`graspjax.data.frames.search_frame`).
    fas_window: ``focal`` (default): ``fas.window`` and ``fas.max_points`` are sizes at
      :data:`graspjax.search.fas.REFERENCE_FOCAL` and grow with the searched image's focal length
      (:func:`graspjax.search.fas.scale_to_focal`); ``fixed``: used as given.
    workspace: where candidates may go (the authors' released code restricts them to the
      workspace; :mod:`graspjax.search.workspace`): ``all`` (default: every cell), ``gt``
      (USES GROUND TRUTH: cells where the frame's segmentation, ``label/NNNN.png``, shows an
      object; dataset dumps only, and tables of such runs must say "GT workspace") or
      ``plane`` (cells with a valid depth point more than ``workspace_margin`` above the
      table plane fitted to the frame's depth; no ground truth).
    gt_workspace_mask: the older spelling of ``workspace=gt``: True sets ``workspace`` to
      ``gt`` and is folded into it (the field then reads False), so either spelling gives
      the same config and record.
    workspace_margin: metres above the fitted table plane a point must be to make its cell
      a candidate cell (``workspace=plane``).
  """

  mode: str = "resize"
  fas_input: str = "frame"
  fas_stride: int = 1
  fas_window: str = "focal"
  gt_workspace_mask: bool = False
  workspace: str = "all"
  workspace_margin: float = 0.01

  def __post_init__(self):
    for name, allowed in (("mode", frames_lib.FRAME_MODES), ("fas_input", ("frame", "network")),
                          ("fas_window", ("focal", "fixed"))):
      if getattr(self, name) not in allowed:
        raise config_lib.ConfigError(f"frame.{name}: expected one of {allowed}, got {getattr(self, name)!r}")
    if self.fas_stride < 1:
      raise config_lib.ConfigError(f"frame.fas_stride: expected an integer >= 1, got {self.fas_stride}")
    if self.workspace not in workspace_lib.WORKSPACES:
      raise config_lib.ConfigError(f"frame.workspace: expected one of {workspace_lib.WORKSPACES}, "
                                   f"got {self.workspace!r}")
    if self.gt_workspace_mask:  # the older spelling of workspace=gt
      if self.workspace not in ("all", "gt"):
        raise config_lib.ConfigError(f"frame.gt_workspace_mask=true asks for workspace=gt, but "
                                     f"frame.workspace is {self.workspace!r}; set one of them")
      object.__setattr__(self, "workspace", "gt")
      object.__setattr__(self, "gt_workspace_mask", False)
    if not self.workspace_margin >= 0:
      raise config_lib.ConfigError(f"frame.workspace_margin: expected metres >= 0, got "
                                   f"{self.workspace_margin}")


LEGACY_FRAME = FrameConfig(mode="crop", fas_input="network", fas_window="fixed")
"""graspjax's first frame handling (centred crop; FAS on the network-resolution depth with
the window and buffer as given): ``--set frame.mode=crop --set frame.fas_input=network
--set frame.fas_window=fixed``."""


@dataclasses.dataclass(frozen=True)
class DumpConfig:
  """What a dump depends on (besides the dataset, the model and the grasp tables).

  Attributes:
    source: ``avn`` | ``gt`` | ``random`` | ``pointnet_fas`` (the detector's candidates), or
      a comparator of :data:`graspjax.registry.PREDICTORS` (``pointnet``, ``ggcnn``, ``chu``).
    camera: ``kinect`` | ``realsense``.
    seed: seed of random candidates and tie breaks (per frame: folded with scene, frame).
    frames: only this many frames per scene, ``0, S, ..., (frames - 1) * S`` for
      ``frame_stride`` S (0 = every frame).
    frame_stride: spacing S of the ``frames`` subset.
    image_wh: network input (W, H); for ``avn`` the model's.
    batch_size: frames per jitted call, split over the local devices (rounded up to a
      multiple of the devices used, :func:`dump_mesh`; gt / random results do not depend on
      it; avn results only through float rounding of the batched network, see
      :func:`avn_detect`).
    detector: decoding, FAS and NMS settings.
    labels: the ground-truth AVH's settings (``gt`` only).
    frame: how frames reach the network and FAS (:class:`FrameConfig`).
    predictor_set: ``KEY=VALUE`` overrides of a comparator's config (its decoding), or for
      ``pointnet_fas`` of the point-cloud network's predictor that gives its grasps.
  """

  source: str = "avn"
  camera: str = "realsense"
  seed: int = 0
  frames: int = 0
  frame_stride: int = 1
  image_wh: tuple[int, int] = (384, 288)
  batch_size: int = 4
  detector: detector.DetectorConfig = detector.DetectorConfig()
  labels: labels_lib.LabelConfig = labels_lib.LabelConfig()
  frame: FrameConfig = FrameConfig()
  predictor_set: tuple[str, ...] = ()

  def __post_init__(self):
    if self.source not in sources():
      raise config_lib.ConfigError(f"DumpConfig.source: expected one of {sources()}, got {self.source!r}")
    if self.frames < 0:
      raise config_lib.ConfigError(f"DumpConfig.frames: expected >= 0, got {self.frames}")
    if self.frame_stride < 1:
      raise config_lib.ConfigError(f"DumpConfig.frame_stride: expected >= 1, got {self.frame_stride}")
    if self.batch_size < 1:
      raise config_lib.ConfigError(f"DumpConfig.batch_size: expected >= 1, got {self.batch_size}")
    w, h = self.image_wh
    if w <= 0 or h <= 0 or w % 32 or h % 32:
      raise config_lib.ConfigError(f"DumpConfig.image_wh: W and H must be positive multiples of 32, "
                                   f"got {tuple(self.image_wh)}")

  @property
  def grid(self) -> tuple[int, int]:
    """The AVH grid (G_H, G_W) of the network size."""
    return self.image_wh[1] // 4, self.image_wh[0] // 4


def resolve_dump_config(source: str = "avn", camera: str = "realsense", overrides: Iterable[str] = (),
                        model_config=None, image_wh: tuple[int, int] = (384, 288), seed: int = 0,
                        frames: int = 0, frame_stride: int = 1, batch_size: int = 4) -> DumpConfig:
  """The :class:`DumpConfig` of a dump.

  Args:
    source: ``avn`` | ``gt`` | ``random`` | ``pointnet_fas``, or a comparator.
    model_config: the trained AVN's :class:`graspjax.avn.trainer.TrainConfig` (``avn``: its
      image size, V and A are the dump's); None for gt / random / pointnet_fas.
    image_wh: network size of gt / random / pointnet_fas candidates (ignored with
      ``model_config``).
    overrides: ``KEY=VALUE`` of :class:`graspjax.search.detector.DetectorConfig` fields;
      ``labels.KEY=VALUE`` of the ground-truth AVH's :class:`graspjax.avn.labels.LabelConfig`
      (``gt`` only); ``frame.KEY=VALUE`` of :class:`FrameConfig` (for ``avn``,
      ``frame.mode`` must be the model's); ``predictor.KEY=VALUE`` of the point-cloud
      network's config whose grasps ``pointnet_fas`` searches (``pointnet_fas`` only; its
      ``predictor_set``, as a comparator's overrides are).

  For a comparator source, ``overrides`` go to its own config (``predictor_set``).

  Raises: :class:`graspjax.config.ConfigError` naming the bad field or value.
  """
  if source not in sources():
    raise config_lib.ConfigError(f"source: expected one of {sources()}, got {source!r}")
  overrides = list(overrides)
  if source not in DETECTOR_SOURCES:
    return DumpConfig(source=source, camera=camera, seed=seed, frames=frames, frame_stride=frame_stride,
                      batch_size=batch_size, predictor_set=tuple(overrides))
  if model_config is not None:
    image_wh = tuple(int(x) for x in model_config.data.image_wh)
    base = detector.DetectorConfig(num_views=model_config.model.num_views,
                                   num_angles=model_config.model.num_angles)
  elif source == "avn":
    raise config_lib.ConfigError("source avn needs the trained model (a checkpoint)")
  else:
    base = detector.DetectorConfig()
  base = dataclasses.replace(base, source=source)
  if source == "gt":  # only labelled (cell, class) pairs: a GT AVH is 0 elsewhere
    base = dataclasses.replace(base, min_score=GT_MIN_SCORE)
  label_sets = [o[len("labels."):] for o in overrides if o.startswith("labels.")]
  if label_sets and source != "gt":
    raise config_lib.ConfigError(f"--set labels.*: ground-truth AVH settings need --source gt, got {source}")
  predictor_sets = [o[len("predictor."):] for o in overrides if o.startswith("predictor.")]
  if predictor_sets and source != "pointnet_fas":
    raise config_lib.ConfigError(f"--set predictor.*: settings of the point-cloud network whose "
                                 f"grasps are searched need --source pointnet_fas, got {source}")
  frame_sets = [o[len("frame."):] for o in overrides if o.startswith("frame.")]
  frame = FrameConfig() if model_config is None else FrameConfig(mode=model_config.data.frame)
  frame = config_lib.apply_overrides(frame, frame_sets)
  if model_config is not None and frame.mode != model_config.data.frame:
    raise config_lib.ConfigError(f"--set frame.mode={frame.mode}: the model was trained on "
                                 f"'{model_config.data.frame}' frames (PipelineConfig.frame); "
                                 f"the network must see frames as in training")
  try:
    det = config_lib.apply_overrides(base, [o for o in overrides if not o.startswith(
      ("labels.", "frame.", "predictor."))])
  except ValueError as e:  # DetectorConfig.__post_init__
    raise config_lib.ConfigError(str(e)) from e
  w, h = (int(x) for x in image_wh)
  label_config = labels_lib.LabelConfig(num_views=det.num_views, num_angles=det.num_angles,
                                        grid=(h // 4, w // 4))
  label_config = config_lib.apply_overrides(label_config, label_sets)
  return DumpConfig(source=source, camera=camera, seed=seed, frames=frames, frame_stride=frame_stride,
                    image_wh=(w, h), batch_size=batch_size, detector=det, labels=label_config,
                    frame=frame, predictor_set=tuple(predictor_sets))


def load_model(checkpoint: str | Path):
  """The trained AVN of a ``graspjax train`` workdir (:class:`graspjax.avn.trainer.InferenceModel`)."""
  try:
    return avn_trainer.restore_for_inference(checkpoint)
  except json.JSONDecodeError as e:
    raise InputError(f"--checkpoint {checkpoint}: config.json is not readable JSON ({e})") from e
  except config_lib.ConfigError as e:
    raise InputError(f"--checkpoint {checkpoint}: config.json does not describe an AVN run ({e})") from e


# ----------------------------------------------------------------------------- one frame


def random_avh(config: DumpConfig):
  """The (ignored) AVH argument of the random source: zeros ``(G_H, G_W, V*A)``."""
  det = config.detector
  return jnp.zeros(config.grid + (det.num_views * det.num_angles,), jnp.float32)


def predict_frame(rgb, depth, K, config: DumpConfig, model=None, checkpoint=None) -> np.ndarray:
  """Grasps ``(N, 17)`` float32 of one checked frame (camera frame of the input image).

  Args:
    rgb: uint8 ``(H, W, 3)``; depth: float32 ``(H, W)`` metres, 0 = invalid; K ``(3, 3)``
      (see :func:`graspjax.data.frames.check_frame`).
    config: ``source`` avn (needs ``model``), random, pointnet_fas or a comparator (need
      ``checkpoint``); ``frame.workspace`` ``all`` or ``plane`` (``gt`` needs a dataset).
    model: :class:`graspjax.avn.trainer.InferenceModel` for ``avn``; for ``pointnet_fas``
      optionally the point-cloud network's loaded predictor
      (:func:`graspjax.pointnet.hybrid.load_predictor`) instead of ``checkpoint``.
  """
  if config.source not in DETECTOR_SOURCES:
    predict = models.predictor(config.source, checkpoint, config.predictor_set)
    return np.asarray(predict(rgb, depth, np.asarray(K, np.float64)), np.float32).reshape(-1, 17)

  own_size = model is not None and config.source != "pointnet_fas"  # an AVN gives its input size
  image_wh = tuple(model.config.data.image_wh) if own_size else config.image_wh
  rgb_n, depth_n, K_n = frames_lib.network_frame(rgb, depth, K, image_wh, config.frame.mode)
  depth_s, K_s = search_view(config, depth, K, depth_n, K_n, image_wh)
  det = search_config(config, K_s, depth_s.shape)
  key = jax.random.key(config.seed)
  cells = workspace_lib.candidate_cells(config.frame.workspace, image_wh, config.frame.mode,
                                        (image_wh[1] // 4, image_wh[0] // 4), depth, K,
                                        margin=config.frame.workspace_margin)
  cells = None if cells is None else jnp.asarray(cells)[None]
  if config.source == "avn" and hasattr(model, "variables"):
    keys = jax.random.split(key, 1)  # what detect() does with one key for a batch of 1
    g = avn_detect(model, jnp.asarray(rgb_n)[None], jnp.asarray(depth_n)[None], jnp.asarray(K_n)[None],
                   jnp.asarray(depth_s)[None], jnp.asarray(K_s)[None], keys, det, cells)
    return detector.to_arrays(g)[0]
  if config.source == "pointnet_fas":  # Fang et al.'s grasps -> AVH (graspjax.pointnet.hybrid)
    predict = model if model is not None else hybrid.load_predictor(checkpoint,
                                                                    config.predictor_set)
    avh = hybrid.frame_avh(predict, rgb, depth, K, K_n, depth_n.shape, config)
  elif config.source == "random" or model is None:
    avh = random_avh(dataclasses.replace(config, image_wh=tuple(image_wh)))
  else:
    avh = model.predict_avh(rgb_n, depth_n, K_n)
  g = detector.detect(jnp.asarray(depth_s)[None], jnp.asarray(K_s)[None], avh[None], det, key,
                      cells)
  return detector.to_arrays(g)[0]


def search_view(config: DumpConfig, depth, K, depth_n, K_n, image_wh=None):
  """The depth and K FAS searches (:class:`FrameConfig`): the frame's own pixels over the
  network's region (``fas_input=frame``), or the network image's (``network``)."""
  if config.frame.fas_input == "network":
    return depth_n, K_n
  image_wh = tuple(config.image_wh if image_wh is None else image_wh)
  return frames_lib.search_frame(depth, K, image_wh, config.frame.mode, config.frame.fas_stride)


def search_config(config: DumpConfig, K_s, image_hw) -> detector.DetectorConfig:
  """Host side: the detector settings for a searched image of intrinsics ``K_s``: the
  window and buffer scaled to its focal length (``frame.fas_window=focal``), then
  :func:`graspjax.search.detector.prepare_config`."""
  det = config.detector
  if config.frame.fas_window == "focal":
    det = dataclasses.replace(det, fas=fas.scale_to_focal(det.fas, K_s))
  return detector.prepare_config(det, K_s, image_hw)


def _avn_detect_impl(variables, rgb_n, depth_n, K_n, depth_s, K_s, keys, cells, model_config,
                     loss_config, det):
  logits = avn.apply(variables, {"rgb": rgb_n, "depth": depth_n, "K": K_n}, model_config, train=False)[0]
  return detector.detect(depth_s, K_s, losses.avh_scores(logits, loss_config), det, keys, cells)


_AVN_DETECT = None


def avn_detect(model, rgb_n, depth_n, K_n, depth_s, K_s, keys, det: detector.DetectorConfig,
               cells=None):
  """AVN + detector of a batch in ONE jitted call (``graspjax dump`` and ``predict``).

  Args:
    model: :class:`graspjax.avn.trainer.InferenceModel`; rgb_n uint8 ``(B, h, w, 3)``, depth_n
      ``(B, h, w)`` and K_n ``(B, 3, 3)``: the network's view; depth_s ``(B, H, W)`` and
      K_s ``(B, 3, 3)``: the searched one; keys ``(B,)`` per-frame PRNG keys; cells:
      optional bool ``(B, G_H, G_W)`` candidate cells (:func:`graspjax.search.detector.detect`).

  The AVH of a frame batched with others can differ from its AVH alone by float rounding
  of the batched convolutions (~2e-7, experiments/checks/avn_batch_agreement.py), which can
  reorder near-tied candidates; everything after the AVN is per image.
  """
  global _AVN_DETECT
  if _AVN_DETECT is None:
    _AVN_DETECT = jax.jit(_avn_detect_impl, static_argnames=("model_config", "loss_config", "det"))
  return _AVN_DETECT(model.variables, rgb_n, depth_n, K_n, depth_s, K_s, keys, cells,
                     model_config=model.config.model, loss_config=model.config.loss, det=det)


def _detect_impl(depth_s, K_s, avh, keys, cells, det):
  return detector.detect(depth_s, K_s, avh, det, keys, cells)


# ----------------------------------------------------------------------------- devices


def dump_mesh(batch_size: int, devices: int = 0):
  """``(mesh, per-call batch)`` of a detector dump.

  The ('data',) mesh (:func:`graspjax.training.mesh.make_mesh`) over the first ``n`` local
  devices: ``devices``, or for 0 every local accelerator but at most ``batch_size`` (a call
  never holds fewer frames than devices) and one device on a CPU host (its devices share
  the same cores: splitting over them adds compilation and buys nothing); the per-call
  batch is ``batch_size`` rounded up to a multiple of ``n``. One device: ``(None,
  batch_size)``, the unsharded single-device call. Raises
  :class:`graspjax.config.ConfigError` naming ``devices`` when there are not that many (or
  the dump runs in a multi-process JAX job, whose devices are not all local).
  """
  local = jax.local_devices()
  if devices < 0 or devices > len(local):
    raise config_lib.ConfigError(f"devices: expected 0 (every local device) to {len(local)}, "
                                 f"got {devices}")
  n = devices or (1 if local[0].platform == "cpu" else min(len(local), batch_size))
  if n == 1:
    return None, batch_size
  if jax.process_count() > 1:
    raise config_lib.ConfigError(f"devices: a dump shards frames over this process's devices; "
                                 f"this JAX job has {jax.process_count()} processes (spread scenes "
                                 f"with --engine instead)")
  return mesh_lib.make_mesh((n,)), -(-batch_size // n) * n


@functools.cache
def _per_device(impl: Callable, mesh, replicated: int, static: tuple) -> Callable:
  """``impl(*args, **dict(static))`` jitted over ``mesh``: each device runs it on its rows of
  the batch (``shard_map``), the first ``replicated`` arguments copied on every device and
  the others split along their leading axis."""
  local = functools.partial(impl, **dict(static))

  def run(*args):
    specs = tuple(PartitionSpec() if i < replicated else PartitionSpec("data")
                  for i in range(len(args)))
    return jax.shard_map(local, mesh=mesh, in_specs=specs, out_specs=PartitionSpec("data"),
                         check_vma=False)(*args)

  return jax.jit(run)


def _on_mesh(mesh, impl: Callable, replicated: int, args: Sequence, **static):
  """``impl`` of one batch over ``mesh`` (:func:`_per_device`): the batch arguments put on
  the devices split along their leading axis, the replicated ones copied (a no-op for
  arrays already there)."""
  shardings = [mesh_lib.replicated(mesh) if i < replicated else mesh_lib.batch_sharding(mesh)
               for i in range(len(args))]
  args = [a if a is None else jax.device_put(a, sh) for a, sh in zip(args, shardings)]
  return _per_device(impl, mesh, replicated, tuple(sorted(static.items())))(*args)


# ----------------------------------------------------------------------------- dumps


def dump_record(config: DumpConfig, checkpoint: str | Path | None, dataset_root: str | Path | None = None,
                tables: Iterable[Path] = ()) -> dict:
  """What ``OUT/dump_config.json`` holds: the settings and input digests a resumed dump
  must share (the model's config.json and checkpoints, the dataset's dataset.json, the
  grasp tables the gt source reads)."""
  record = {"source": config.source, "camera": config.camera, "seed": config.seed,
            "image_wh": list(config.image_wh), "checkpoint": str(checkpoint or ""),
            "detector": config_lib.to_dict(config.detector), "frame": config_lib.to_dict(config.frame)}
  if config.predictor_set:
    record["predictor_set"] = list(config.predictor_set)
  if config.source == "gt":
    record["labels"] = config_lib.to_dict(config.labels)
  inputs = {}
  if dataset_root is not None:
    inputs["dataset"] = outputs.dataset_digest(dataset_root)
  if checkpoint:
    inputs["model"] = outputs.checkpoint_digest(checkpoint)
  tables = list(tables)
  if tables:
    inputs["tables"] = outputs.digest([outputs.file_digest(t) for t in tables], 16)
  record["inputs"] = inputs
  return json.loads(json.dumps(record))


RECORD_NOTES = ("selections", "skipped", "dataset_root", "store")
"""Entries of ``dump_config.json`` that describe what was dumped rather than how (so a
resume may differ in them): ``selections``, the ``{"frames", "frame_stride"}`` of every
run into the folder; ``skipped``, frames left out with ``skip_missing`` (``scene_XXXX/NNNN``
and the missing files); ``dataset_root``, where the dataset was; ``store``, the frame store
the last run read its frames from (:class:`graspjax.data.store.StoreView`: the same frames,
bit for bit, so a resume may read the PNGs instead)."""


def _check_resume(record_path: Path, record: dict) -> None:
  """Refuse to add frames to a dump made with other settings or inputs (naming them)."""
  old = json.loads(record_path.read_text())
  old = {k: v for k, v in old.items() if k not in RECORD_NOTES}
  record = {k: v for k, v in record.items() if k not in RECORD_NOTES}
  if old == record:
    return
  changed = sorted(k for k in set(old) | set(record) if old.get(k) != record.get(k))
  if "inputs" in changed:
    a, b = old.get("inputs", {}), record["inputs"]
    changed.remove("inputs")
    changed += [f"inputs.{k} ({a.get(k)} -> {b.get(k)})" for k in sorted(set(a) | set(b))
                if a.get(k) != b.get(k)]
  raise config_lib.ConfigError(f"{record_path} records other settings or inputs than this run "
                               f"({', '.join(changed)}); use a new --out, or --overwrite to redo "
                               f"every frame")


class _GroundTruth:
  """The ground-truth AVH of each frame, from the scene's grasp table (one scene cached)."""

  def __init__(self, ds, tables_root: Path, config: DumpConfig):
    self.ds, self.root, self.config = ds, Path(tables_root), config
    self.scene, self.table, self.poses = None, None, None

  def __call__(self, scene: int, frame: int, depth_n, K_n):
    if scene != self.scene:
      path = tables_lib.table_path(self.root, scene, self.config.camera)
      if not path.is_file():
        raise FileNotFoundError(f"grasp table {path} does not exist: run `graspjax labels build "
                                f"--dataset {self.ds.root} --camera {self.config.camera}` or pass --tables")
      t = tables_lib.load_table(path)
      size = 1 << max(4, int(np.ceil(np.log2(max(int(np.asarray(t.mask).shape[0]), 1)))))
      self.scene, self.table, self.poses = scene, labels_lib.pad_table(t, size), self.ds.camera_poses(scene)
    lc = self.config.labels
    return labels_lib.rasterize_avh(self.table, jnp.asarray(self.poses[frame], jnp.float32),
                                    jnp.asarray(K_n), (depth_n.shape[0], depth_n.shape[1]), lc,
                                    jnp.asarray(depth_n) if lc.visibility else None)


def workspace_cells(label, image_wh, mode: str, grid_hw) -> np.ndarray:
  """bool ``(G_H, G_W)``: the AVH cells whose region of the frame holds at least one
  object pixel of the segmentation ``label`` (``(H, W)`` ints, 0 = background), with the
  pixel -> cell rule of :func:`graspjax.search.fas.cell_depths`
  (:func:`graspjax.search.workspace.segmentation_cells`)."""
  return workspace_lib.segmentation_cells(label, image_wh, mode, grid_hw)


def read_frame(ds, scene: int, frame: int):
  """Read and check one full-resolution dataset frame: ``(rgb, depth, K as stored)``
  (:func:`graspjax.data.frames.check_frame`, naming the frame's files)."""
  rgb = ds.rgb(scene, frame)
  depth = ds.depth(scene, frame)
  K = ds.camK(scene)
  bad = ~np.isfinite(depth)
  if bad.any():
    depth = np.where(bad, 0, depth)
  depth = frames_lib.check_frame(rgb, depth, K,
                                 names=(str(ds.frame_path(scene, "rgb", frame)),
                                        str(ds.frame_path(scene, "depth", frame)),
                                        str(ds.camera_dir(scene) / "camK.npy")))
  return rgb, depth, K


def _search_depth(ds, scene: int, frame: int, rgb, K):
  """``ds.search_depth(scene, frame)``'s depth, checked to be registered to the frame (its
  size and K)."""
  depth, K_search = ds.search_depth(scene, frame)
  if depth.shape != rgb.shape[:2] or not np.allclose(K_search, K):
    raise InputError(f"{ds!r}: the search depth of scene {scene} frame {frame} (shape "
                     f"{depth.shape}, K {np.asarray(K_search).tolist()}) does not match "
                     f"{ds.frame_path(scene, 'depth', frame)} (shape {rgb.shape[:2]}, K "
                     f"{np.asarray(K).tolist()})")
  return depth


def _load_views(ds, scene: int, frame: int, config: DumpConfig, full_frame: bool = False):
  """Read, check and prepare one dataset frame: ``(rgb_n, depth_n, K_n, depth_s, K_s,
  cell_mask)``, the network's view, the searched one (from ``ds.search_depth`` when the
  dataset has one, see :func:`dump`) and the candidate cells of ``frame.workspace`` (None
  for ``all``; :func:`graspjax.search.workspace.candidate_cells`, the plane fitted to the
  searched depth); with ``full_frame``, a seventh entry: the checked full-resolution
  ``(rgb, depth, K)`` itself (:func:`read_frame`; the point-cloud network of
  ``pointnet_fas`` reads it)."""
  rgb, depth, K = read_frame(ds, scene, frame)
  image_wh = tuple(config.image_wh)
  rgb_n, depth_n, K_n = frames_lib.network_frame(rgb, depth, K, image_wh, config.frame.mode)
  searched, searched_n = depth, depth_n
  if hasattr(ds, "search_depth"):
    searched = _search_depth(ds, scene, frame, rgb, K)
    searched_n = frames_lib.network_frame(rgb, searched, K, image_wh, config.frame.mode)[1]
  depth_s, K_s = search_view(config, searched, K, searched_n, K_n, image_wh)
  cells = workspace_lib.candidate_cells(config.frame.workspace, image_wh, config.frame.mode,
                                        config.grid, searched, K, lambda: ds.label(scene, frame),
                                        config.frame.workspace_margin)
  if full_frame:
    return rgb_n, depth_n, K_n, depth_s, K_s, cells, (rgb, depth, K)
  return rgb_n, depth_n, K_n, depth_s, K_s, cells


def requested_frames(ds, scene: int, config: DumpConfig) -> list[int]:
  """The frames a dump asks of ``scene``: ``0, S, ..., (frames - 1) * S`` (``frames > 0``),
  else every frame the scene claims, ``0 .. ds.num_frames(scene) - 1`` (whether or not its
  files are all there: see :func:`missing_frame_files`)."""
  if config.frames:
    return list(range(0, config.frames * config.frame_stride, config.frame_stride))
  return list(range(ds.num_frames(scene)))


def missing_frame_files(ds, scene: int, frame: int) -> list[Path]:
  """The files of a requested frame a dump cannot do without (RGB and depth) that are not
  on disk (none for a frame a dataset view holds otherwise: ``ds.holds(scene, frame)``, as
  :class:`graspjax.data.store.StoreView` does)."""
  if hasattr(ds, "holds") and ds.holds(scene, frame):
    return []
  return [p for p in (ds.frame_path(scene, "rgb", frame), ds.frame_path(scene, "depth", frame))
          if not p.is_file()]


def dump_todo(ds, scenes: Sequence[int], out: Path, config: DumpConfig, overwrite: bool = False,
              skip_missing: bool = False) -> tuple[list[tuple[int, int, Path]], int, dict]:
  """``([(scene, frame, path) still to write], total frames requested, skipped)``.

  A requested frame (:func:`requested_frames`) whose RGB or depth file is missing is
  refused (:class:`graspjax.data.graspnet.DatasetError` naming the files, the first few of
  them, and how many), or with ``skip_missing`` left out and listed in ``skipped``:
  ``{"scene_XXXX/NNNN": [missing file, ...]}``. Frames whose dump file exists already
  are not redone (unless ``overwrite``).
  """
  todo, total, skipped = [], 0, {}
  for scene in scenes:
    frames = requested_frames(ds, scene, config)
    total += len(frames)
    for frame in frames:
      path = grasps_lib.dump_path(out, scene, config.camera, frame)
      if not overwrite and path.is_file():
        continue
      lost = missing_frame_files(ds, scene, frame)
      if lost:
        skipped[f"scene_{scene:04d}/{frame:04d}"] = [str(p) for p in lost]
        continue
      todo.append((scene, frame, path))
  if skipped and not skip_missing:
    files = [f for lost in skipped.values() for f in lost]
    shown = ", ".join(files[:3]) + (f" and {len(files) - 3} more" if len(files) > 3 else "")
    raise DatasetError(f"{len(skipped)} requested frame(s) cannot be read: {shown} do(es) not "
                       "exist; restore them, choose --frames/--frame-stride that leave them out, "
                       "or pass --skip-missing to dump the others and list these in dump_config.json")
  return todo, total, skipped


def dump(dataset, scenes: Sequence[int], out: str | Path, config: DumpConfig, *,
         checkpoint: str | Path | None = None, model=None, tables: str | Path | None = None,
         overwrite: bool = False, progress: bool = True,
         log: Callable[[str], None] | None = print, skip_missing: bool = False,
         readers: int = 0, devices: int = 0, engine=None) -> dict:
  """Write the official dump of every selected frame: ``OUT/scene_XXXX/<camera>/NNNN.npy``.

  GraspNet ``(N, 17)`` float32 files, written atomically; an image without grasps gets
  :data:`graspjax.grasps.PLACEHOLDER_GRASP`. Resumable: frames whose file exists are
  skipped, and ``OUT/dump_config.json`` records the settings (a resumed dump with other
  settings is refused unless ``overwrite``).

  Args:
    dataset: a :class:`graspjax.data.graspnet.GraspNetDataset` of ``config.camera`` (or a
      view of one, below) or its root folder.
    scenes: scene ids (on disk).
    config: see :func:`resolve_dump_config`.
    checkpoint: training workdir of the AVN (``avn``; or pass ``model``), of the
      point-cloud network (``pointnet_fas``; or pass its predictor as ``model``) or of a
      comparator.
    tables: grasp-table folder of the ``gt`` source (default ``DATASET/grasp_tables``).
    log: where the one-line progress notes go (None: nowhere).
    skip_missing: leave out requested frames whose RGB or depth file is missing (listed in
      ``dump_config.json``'s ``skipped`` and the log) instead of refusing them.
    readers: threads that read and prepare frames ahead of the device, in order (0: the
      host's cores, at most :data:`MAX_READERS`; :func:`resolve_readers`).
    devices: local devices each batch is split over (0: all of them, at most
      ``batch_size``; :func:`dump_mesh`); detector sources only.
    engine: where the scenes go (:func:`graspjax.engines.make_engine`: ``local``, the
      default, in this process; ``local:N`` N processes, ``ray[:ADDRESS]``): each scene is
      dumped by one task into ``out``; the record is written once, here, before the first
      task starts. Workers load the model from ``checkpoint``.

  None of ``readers``, ``devices``, ``engine`` or ``batch_size`` changes the gt and random
  sources' grasps; the AVN's only through float rounding of the batched network (see
  :func:`avn_detect`).

  A dataset view (a ``GraspNetDataset`` subclass, e.g.
  :class:`graspjax.sweep.views.SearchDepthView`) may let FAS and the cell depths search
  another depth than the network sees: its ``search_depth(scene, frame) -> (depth, K)``
  gives that depth (registered to the frame: same size and K, checked), and its
  ``input_roots() -> {name: folder}`` the folders it reads besides its root (their
  digests join the record's ``inputs``). Detector sources only.

  ``OUT`` is locked while the dump runs (:func:`graspjax.io.folder_lock`): a second dump
  into it is refused, naming the first one's pid.

  Returns: ``{"dump": out, "frames": written, "total": selected, "skipped": {...}}``.

  Raises: :class:`graspjax.data.frames.InputError` for a bad frame,
  :class:`graspjax.data.graspnet.DatasetError` for missing files, FileNotFoundError for a
  missing grasp table, :class:`graspjax.config.ConfigError` for a refused resume.
  """
  ds = _open_dataset(dataset, config)
  log = log or (lambda _msg: None)
  if trained(config.source) and not checkpoint and model is None:
    raise InputError(f"source {config.source} needs a checkpoint (--checkpoint RUN)")
  if config.source == "avn" and model is None:
    model = load_model(checkpoint)
  elif config.source == "pointnet_fas" and model is None:  # the point-cloud network's predictor
    model = hybrid.load_predictor(checkpoint, config.predictor_set)
  out = Path(out)
  outputs.check_output_folder(out, "--out", {"--dataset": ds.root, "--checkpoint": checkpoint,
                                             "--tables": tables, **_input_roots(ds)})
  run = _Run(readers=readers, devices=devices, progress=progress, log=log)
  with folder_lock(out, "--out"):
    return _dump_locked(ds, scenes, out, config, checkpoint, model, tables, overwrite, run,
                        skip_missing, engines.make_engine(engine))


def _open_dataset(dataset, config: DumpConfig):
  """The dataset a dump reads (opened from its root for ``config.camera``); a view with its
  own search depth is refused for a source that searches none (a comparator)."""
  ds = dataset if isinstance(dataset, GraspNetDataset) else GraspNetDataset(dataset, config.camera)
  if hasattr(ds, "search_depth") and config.source not in DETECTOR_SOURCES:
    raise InputError(f"{ds!r} gives FAS its own search depth: only the detector sources "
                     f"{DETECTOR_SOURCES} search a depth image, not {config.source}")
  return ds


def _input_roots(ds) -> dict:
  """``{name: folder}`` a dataset view reads besides its root (:func:`dump`); {} for a dataset."""
  return dict(ds.input_roots()) if hasattr(ds, "input_roots") else {}


def _dump_locked(ds, scenes, out: Path, config: DumpConfig, checkpoint, model, tables, overwrite,
                 run: _Run, skip_missing, engine) -> dict:
  """:func:`dump` once ``out`` is locked and the model loaded."""
  log = run.log
  tables_root, table_files = _gt_tables(ds, scenes, config, tables)
  record = dump_record(config, checkpoint, ds.root, table_files)
  for name, root in _input_roots(ds).items():
    record["inputs"][name] = outputs.dataset_digest(root)
  record_path = out / "dump_config.json"
  old_record = _resumed_record(record_path, record, overwrite)
  todo, total, skipped = dump_todo(ds, scenes, out, config, overwrite, skip_missing)
  _add_record_notes(record, old_record, ds, out, config, skipped)

  def write_record():  # with the first frame: a dump that fails early leaves nothing behind
    with atomic_open(record_path, "w") as f:
      json.dump(record, f, indent=2)

  if skipped:
    log(f"skipping {len(skipped)} requested frame(s) whose RGB or depth file is missing (listed "
        f"under 'skipped' in {record_path}): {', '.join(list(skipped)[:5])}"
        f"{' ...' if len(skipped) > 5 else ''}")
  log(f"{len(todo)} of {total} frames to dump ({total - len(todo) - len(skipped)} already written) "
      f"-> {out}")
  if engine.workers != 1 and len({scene for scene, _, _ in todo}) > 1:
    write_record()  # once, before any worker writes a frame
    _dump_spread(ds, todo, config, checkpoint, tables_root, engine, run)
  elif config.source in DETECTOR_SOURCES:
    _dump_detector(ds, todo, config, model, tables_root, write_record, run)
  else:
    _dump_comparator(ds, todo, config, checkpoint, write_record, run)
  log(f"wrote {len(todo)} frames under {out}")
  return {"dump": str(out), "frames": len(todo), "total": total, "skipped": skipped}


def _gt_tables(ds, scenes, config: DumpConfig, tables) -> tuple[Path, list[Path]]:
  """The grasp-table folder (``tables``, default ``DATASET/grasp_tables``) and the tables of
  ``scenes`` the gt source reads (none for the other sources); FileNotFoundError when one is
  missing."""
  tables_root = Path(tables or Path(ds.root) / "grasp_tables")
  table_files = ([tables_lib.table_path(tables_root, s, config.camera) for s in scenes]
                 if config.source == "gt" else [])
  missing = [t for t in table_files if not t.is_file()]
  if missing:
    raise FileNotFoundError(f"grasp table {missing[0]} does not exist ({len(missing)} of "
                            f"{len(table_files)} missing): run `graspjax labels build --dataset "
                            f"{ds.root} --camera {config.camera}` or pass --tables")
  return tables_root, table_files


def _resumed_record(record_path: Path, record: dict, overwrite: bool) -> dict:
  """The record of the dump this one resumes ({} for a new dump or with ``overwrite``);
  :func:`_check_resume` refuses one of other settings or inputs."""
  if overwrite or not record_path.is_file():
    return {}
  _check_resume(record_path, record)
  return json.loads(record_path.read_text())


def _add_record_notes(record: dict, old_record: dict, ds, out: Path, config: DumpConfig,
                      skipped: dict) -> None:
  """Set the :data:`RECORD_NOTES` of ``record``: where the dataset is, every selection dumped
  into ``out`` (this one last) and the frames skipped (this run's, and an earlier run's
  that are still not dumped)."""
  record["dataset_root"] = str(Path(ds.root).resolve())
  if hasattr(ds, "store"):
    record["store"] = str(Path(ds.store.root).resolve())
  selection = {"frames": config.frames, "frame_stride": config.frame_stride}
  earlier = [x for x in old_record.get("selections", []) if x != selection]
  record["selections"] = earlier + [selection]
  record["skipped"] = {**{k: v for k, v in old_record.get("skipped", {}).items()
                          if not (out / k.partition("/")[0] / config.camera
                                  / f"{k.partition('/')[2]}.npy").is_file()}, **skipped}


MAX_READERS = 32
"""The most reader threads a dump starts by default (``readers=0``: the host's cores)."""

WRITERS = 2
"""Threads that write a dump's files (small ``.npy`` files: two keep up with any device)."""

MAX_PENDING_WRITES = 64
"""Dump files queued for the writers at most (beyond it the loop waits for the oldest)."""


def host_cores() -> int:
  """The cores this process may run on (its CPU affinity; ``os.cpu_count()`` where unknown)."""
  try:
    return len(os.sched_getaffinity(0))
  except (AttributeError, OSError):
    return os.cpu_count() or 1


def resolve_readers(readers: int, frames: int) -> int:
  """Reader threads of a dump of ``frames`` frames: ``readers``, or for 0 the host's cores
  (:func:`host_cores`, at most :data:`MAX_READERS`); never more than ``frames``, at least 1.
  PNG decoding and resizing in OpenCV release the GIL, so threads scale with the cores."""
  if readers < 0:
    raise config_lib.ConfigError(f"readers: expected >= 0 (0: the host's cores), got {readers}")
  return max(1, min(readers or min(host_cores(), MAX_READERS), frames))


def _read_ahead(load: Callable, items: Sequence, workers: int = 1, ahead: int = 2) -> Iterator:
  """``load(item)`` for each of ``items`` in order, computed by ``workers`` threads at most
  ``ahead`` items ahead of the one the caller takes (so memory stays bounded; the order,
  and so every result, does not depend on ``workers``). An error of ``load`` is raised when
  its item is taken. Close the generator to stop early: the pending loads are cancelled."""
  ahead = max(1, ahead)
  with cf.ThreadPoolExecutor(max_workers=max(1, workers), thread_name_prefix="dump-read") as pool:
    pending: collections.deque = collections.deque()
    submitted = 0
    try:
      for _ in range(len(items)):
        while submitted < len(items) and len(pending) < ahead:
          pending.append(pool.submit(load, items[submitted]))
          submitted += 1
        yield pending.popleft().result()
    finally:
      for future in pending:
        future.cancel()


class _Writes:
  """The dump's file writes, done by :data:`WRITERS` threads off the detector's path.

  ``writes(path, grasps)`` queues :func:`graspjax.grasps.write_dump` (atomic: temp file +
  rename, so a file that exists is complete, what a resumed dump relies on). Leaving the
  ``with`` block waits for every queued write and re-raises the first error (an error seen
  earlier stops the loop at its next write); a block left by an exception still lets the
  queued writes finish, and raises its own exception.
  """

  def __init__(self, workers: int = WRITERS):
    self._pool = cf.ThreadPoolExecutor(max_workers=workers, thread_name_prefix="dump-write")
    self._pending: collections.deque = collections.deque()

  def __enter__(self):
    return self

  def __call__(self, path: Path, grasps) -> None:
    while self._pending and (self._pending[0].done() or len(self._pending) >= MAX_PENDING_WRITES):
      self._pending.popleft().result()
    self._pending.append(self._pool.submit(grasps_lib.write_dump, path, grasps))

  def __exit__(self, exc_type, exc, tb) -> bool:
    self._pool.shutdown(wait=True)
    if exc_type is None:
      for future in self._pending:
        future.result()
    return False


def _progress_bar(frames: int, config: DumpConfig, progress: bool):
  """The dump's progress bar over ``frames`` frames (off unless ``progress``)."""
  return tqdm(total=frames, disable=not progress, desc=f"dump {config.source}", unit="frame")


@dataclasses.dataclass(frozen=True)
class _Run:
  """How a dump's loop runs (none of it changes a result): ``readers`` threads (0: the
  host's cores, :func:`resolve_readers`), ``devices`` (0: the local devices,
  :func:`dump_mesh`), a progress bar or not, where notes go."""

  readers: int = 0
  devices: int = 0
  progress: bool = True
  log: Callable[[str], None] = print


def _dump_detector(ds, todo, config: DumpConfig, model, tables_root: Path, write_record,
                   run: _Run) -> None:
  """The dump loop of the detector sources: one jitted call per device batch (``batch_size``
  frames, rounded up to a multiple of the devices: :func:`dump_mesh`), the frames read
  ahead by ``run.readers`` threads (at most 2 x readers x batch frames ahead)."""
  gt = _GroundTruth(ds, tables_root, config) if config.source == "gt" else None
  if config.source == "pointnet_fas":  # per-frame AVH of the point-cloud network's grasps
    gt = hybrid.DatasetAVH(ds, model, config, read_frame)
  base_key = jax.random.key(config.seed)
  prepared: dict[tuple, detector.DetectorConfig] = {}
  mesh, bs = dump_mesh(config.batch_size, run.devices)
  if bs != config.batch_size:
    run.log(f"batch_size {config.batch_size} -> {bs} frames per call: a multiple of the "
            f"{mesh.size} devices it is split over")
  if mesh is not None and config.source == "avn":  # the parameters copied to every device once
    model = model._replace(variables=jax.device_put(model.variables, mesh_lib.replicated(mesh)))
  chunks = [todo[i:i + bs] for i in range(0, len(todo), bs)]
  readers = resolve_readers(run.readers, len(todo))

  full_frame = config.source == "pointnet_fas"  # its network reads the frame the readers read

  def load(item):
    return _load_views(ds, item[0], item[1], config, full_frame)

  with (_progress_bar(len(todo), config, run.progress) as bar,
        contextlib.closing(_read_ahead(load, todo, readers, 2 * readers * bs)) as views,
        _Writes() as write):
    for i, chunk in enumerate(chunks):
      loaded = [next(views) for _ in chunk]
      arrays = _detect_chunk(chunk, loaded, config, model, gt, base_key, prepared, bs, mesh)
      if i == 0:
        write_record()
      for (_, _, path), arr in zip(chunk, arrays):
        write(path, arr)
      bar.update(len(chunk))
  if not chunks:
    write_record()


def _detect_chunk(chunk, loaded, config: DumpConfig, model, gt, base_key, prepared: dict,
                  bs: int | None = None, mesh=None) -> list:
  """Grasp arrays of the frames of ``chunk`` (``loaded``: their :func:`_load_views`), run
  as one call of the static batch size ``bs`` (default ``config.batch_size``; the last
  chunk padded with its last frame), split over ``mesh`` (None: one device); ``prepared``
  caches the detector settings per searched intrinsics."""
  bs = bs or config.batch_size
  n = len(chunk)
  loaded = loaded + [loaded[-1]] * (bs - n)  # pad the last call to the static batch size
  frame_ids = [(scene, frame) for scene, frame, _ in chunk]
  frame_ids += [frame_ids[-1]] * (bs - n)
  fulls = [views[6] for views in loaded] if len(loaded[0]) > 6 else None  # pointnet_fas
  rgb_n, depth_n, K_n, depth_s, K_s, cells = zip(*(views[:6] for views in loaded))
  rgb_n, depth_n, K_n, depth_s, K_s = (np.stack(x) for x in (rgb_n, depth_n, K_n, depth_s, K_s))
  cells = None if cells[0] is None else jnp.asarray(np.stack(cells))
  keys = jnp.stack([jax.random.fold_in(jax.random.fold_in(base_key, scene), frame)
                    for scene, frame in frame_ids])
  k_key = tuple(np.round(K_s[0], 3).ravel())
  if k_key not in prepared:
    prepared[k_key] = search_config(config, K_s[0], depth_s[0].shape)
  det = prepared[k_key]
  if config.source == "avn":  # network and detector in one jitted call
    if mesh is None:
      g = avn_detect(model, jnp.asarray(rgb_n), jnp.asarray(depth_n), jnp.asarray(K_n),
                     jnp.asarray(depth_s), jnp.asarray(K_s), keys, det, cells)
    else:
      g = _on_mesh(mesh, _avn_detect_impl, 1,
                   (model.variables, rgb_n, depth_n, K_n, depth_s, K_s, keys, cells),
                   model_config=model.config.model, loss_config=model.config.loss, det=det)
    return detector.to_arrays(g)[:n]
  if gt is not None and fulls is not None:  # pointnet_fas: its network on the frames read
    avhs = jnp.stack([gt(scene, frame, d, k, full) for (scene, frame), d, k, full
                      in zip(frame_ids, depth_n, K_n, fulls)])
  elif gt is not None:  # a per-frame AVH: the ground truth's
    avhs = jnp.stack([gt(scene, frame, d, k)
                      for (scene, frame), d, k in zip(frame_ids, depth_n, K_n)])
  else:
    avhs = jnp.stack([random_avh(config)] * bs)
  if mesh is None:
    g = detector.detect(jnp.asarray(depth_s), jnp.asarray(K_s), avhs, det, keys, cells)
  else:
    g = _on_mesh(mesh, _detect_impl, 0, (depth_s, K_s, avhs, keys, cells), det=det)
  return detector.to_arrays(g)[:n]


def _dump_comparator(ds, todo, config: DumpConfig, checkpoint, write_record, run: _Run) -> None:
  """The dump loop of a comparator: its predictor sees each full-resolution frame (read
  ahead by ``run.readers`` threads)."""
  predict = models.predictor(config.source, checkpoint, config.predictor_set)
  readers = resolve_readers(run.readers, len(todo))
  frames = _read_ahead(lambda item: read_frame(ds, *item[:2]), todo, readers, 2 * readers)
  with (_progress_bar(len(todo), config, run.progress) as bar, contextlib.closing(frames),
        _Writes() as write):
    for i, ((_, _, path), (rgb, depth, K)) in enumerate(zip(todo, frames)):
      grasps = predict(rgb, depth, np.asarray(K, np.float64))
      grasps = np.asarray(grasps, np.float32).reshape(-1, 17)
      if i == 0:
        write_record()
      write(path, grasps)
      bar.update(1)
  if not todo:
    write_record()


# ----------------------------------------------------------------------------- engines


@dataclasses.dataclass(frozen=True)
class _DumpPart:
  """One engine task of a spread dump: the frames of one scene still to write (the record is
  the parent's)."""

  ds: Any
  todo: tuple
  config: DumpConfig
  checkpoint: str | None
  tables_root: str
  readers: int
  devices: int


@functools.lru_cache(maxsize=2)
def _worker_model(source: str, checkpoint: str, predictor_set: tuple[str, ...] = ()):
  """What a worker process's detector runs for ``source``, loaded once per process: the AVN
  of ``checkpoint`` (``avn``), the point-cloud network's predictor (``pointnet_fas``, with
  its ``predictor_set``), or None (``gt``, ``random``)."""
  if source == "avn":
    return load_model(checkpoint)
  if source == "pointnet_fas":
    return hybrid.load_predictor(checkpoint, predictor_set)
  return None


def _dump_part(part: _DumpPart) -> int:
  """An engine task (:func:`_dump_spread`): write ``part``'s frames; returns how many."""
  run = _Run(readers=part.readers, devices=part.devices, progress=False, log=lambda _msg: None)
  todo = list(part.todo)
  if part.config.source not in DETECTOR_SOURCES:
    _dump_comparator(part.ds, todo, part.config, part.checkpoint, lambda: None, run)
    return len(todo)
  model = _worker_model(part.config.source, part.checkpoint, tuple(part.config.predictor_set))
  _dump_detector(part.ds, todo, part.config, model, Path(part.tables_root), lambda: None, run)
  return len(todo)


def _dump_spread(ds, todo, config: DumpConfig, checkpoint, tables_root: Path, engine,
                 run: _Run) -> None:
  """The frames of ``todo`` spread over ``engine``: one task per scene (each scene's frames
  written by one process); a worker's readers default to its share of the host's cores
  (local) or the CPUs its task asks for (Ray)."""
  if config.source in ("avn", "pointnet_fas") and not checkpoint:
    what = "AVN" if config.source == "avn" else "point-cloud network"
    raise InputError(f"--engine {engine!r}: the workers load the {what} from its checkpoint; "
                     f"pass checkpoint (--checkpoint RUN), not only a loaded model")
  readers = run.readers or (max(1, host_cores() // engine.workers) if engine.workers
                            else engine.placement.accelerated().threads)
  scenes = sorted({scene for scene, _, _ in todo})
  checkpoint = str(checkpoint) if checkpoint else None
  parts = [_DumpPart(ds, tuple(t for t in todo if t[0] == scene), config, checkpoint,
                     str(tables_root), readers, run.devices) for scene in scenes]
  with _progress_bar(len(todo), config, run.progress) as bar:
    for _, written in engine.map(_dump_part, parts, resources=engine.placement.accelerated(),
                                 names=[f"dump scene_{s:04d}" for s in scenes]):
      bar.update(written)
