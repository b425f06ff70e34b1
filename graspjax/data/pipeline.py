"""The grain input pipeline: (scene, camera, frame) records -> augmented, labelled batches.

Stages (``grain.MapDataset``):

1. :class:`FrameRecords`, a random-access source of ``(scene, frame)`` pairs of one
   camera and split (``len`` = scenes x frames), of the dataset on disk or, when
   ``PipelineConfig.store`` names one, of a frame store (:mod:`graspjax.data.store`:
   frames decoded once; a store of other settings is refused, :func:`check_store`);
2. for training a seeded shuffle (re-shuffled every epoch) and infinite repeat;
3. :class:`LoadFrame`, a ``grain.RandomMapTransform``: decodes RGB + depth (or reads them
   from the store, the same arrays), picks a random
   crop (``PipelineConfig.frame``: of the frame's own aspect ratio by default, so that at
   scale 1 the network sees the whole frame as at inference; of the network's aspect ratio
   with ``frame='crop'``), resizes it to ``PipelineConfig.image_wh`` and
   expresses that as a change of K (``geometry.crop_resize_intrinsics``), so the labels
   are rasterised exactly for the augmented image; colour jitter; attaches the scene's
   grasp table (padded to ``max_grasps``) or, with ``labels='host'``, the rasterised AVH.
   Grain derives its rng from the pipeline seed and the record's position, so the same
   seed gives the same batches (from PNGs or from a store of the frames' own size).
   With ``augment='device'`` the crop box and jitter factors are drawn the same way, K
   and the depth follow the crop on the host, and the pixels are left to the train step
   (:func:`graspjax.data.augment.apply`);
4. :class:`ProcessRows`: with several JAX processes, each loads only its rows of every
   global batch of that one stream (so the batches do not depend on the process count);
   batching (``drop_remainder``), ``mp_prefetch`` worker processes (default: one per
   core of the host, :func:`resolve_num_workers`);
5. :class:`DeviceIterator` puts every batch on the mesh with
   ``jax.make_array_from_process_local_data`` and a ``NamedSharding`` over ``'data'``.

Batch contract (what the train step reads; keep it):

* ``rgb`` uint8 ``(B, H, W, 3)``; ``depth`` float32 ``(B, H, W)`` metres, 0 invalid;
  with ``augment='device'``, ``rgb`` is the whole frame, uint8 ``(B, Hs, Ws, 3)`` at the
  store's (or the frame's) size, with ``crop`` int32 ``(B, 4)`` ``(x0, y0, w, h)`` in its
  pixels and ``jitter`` float32 ``(B, 3)`` (brightness, contrast, saturation factors):
  the train step calls ``graspjax.data.augment.apply(batch, image_wh)`` first, which
  makes ``rgb`` ``(B, H, W, 3)`` (``depth`` and ``K`` are the augmented view's already);
* ``K`` float32 ``(B, 3, 3)`` of the network image; ``camera_pose`` float32 ``(B, 4, 4)``
  (the frame's camera in frame-0 camera coordinates);
* ``scene``, ``frame`` int32 ``(B,)``; ``valid`` bool ``(B,)`` (False for eval padding);
* labels, one of: ``table_point/approach/closing`` float32 ``(B, M, 3)``,
  ``table_friction/width/depth`` float32 ``(B, M)``, ``table_object_index`` int32,
  ``table_mask`` bool ``(B, M)`` and, when the split uses orientation sets
  (``PipelineConfig.orientation_set``), ``table_orientation`` int32 ``(B, M)`` and
  ``table_orientation_approach/closing`` float32 ``(B, U, 3)``
  (``labels='device'``, the default), or ``avh`` float32
  ``(B, G_H, G_W, V*A)`` (``labels='host'``), or ``table_index`` int32 ``(B,)``, the
  scene's slot in the device-resident table store (``labels='store'``, see
  :func:`load_table_store`). Use ``graspjax.avn.labels.avh_from_batch(batch, config,
  tables=store)`` inside the train step; it hides the choice.

The iterator is checkpointable: :meth:`DeviceIterator.get_state` / ``set_state`` (JSON-able
dicts), and ``DeviceIterator.grain_iterator`` for Orbax's
``grain.checkpoint.CheckpointSave`` / ``CheckpointRestore``.
"""

from __future__ import annotations

import collections
import dataclasses
import logging
import math
import os
from pathlib import Path
from typing import Literal, NamedTuple

import cv2
import grain
import jax
import numpy as np
from jax.sharding import AxisType, NamedSharding, PartitionSpec

from graspjax import outputs
from graspjax.io import NPY_READS
from graspjax.avn import labels as labels_lib
from graspjax.avn.labels import GraspTable, LabelConfig, rasterize_avh_numpy
from graspjax.data import augment, tables
from graspjax.data import store as frame_store
from graspjax.data.graspnet import GraspNetDataset

_LOG = logging.getLogger(__name__)


@dataclasses.dataclass(frozen=True)
class PipelineConfig:
  """Input pipeline settings.

  Attributes:
    dataset: GraspNet-layout root.
    camera: ``'kinect'`` or ``'realsense'``.
    split: split name for training (``graspjax.data.graspnet.SPLITS``) or ``'all'``.
    tables: folder of grasp tables ('' -> ``dataset/grasp_tables``).
    frames: frame ids per scene (empty: every frame on disk).
    batch_size: global batch size (split evenly over JAX processes).
    image_wh: ``(W, H)`` of the network image (paper 384 x 288).
    frame: how frames become network images, as at inference
      (:func:`graspjax.data.frames.network_frame`): ``'resize'`` (default; the paper's
      choice) resizes the whole frame to ``image_wh``, aspect not kept, and training crops
      keep the frame's aspect ratio; ``'crop'`` (the first default) takes crops of the network's
      aspect ratio, so the sides of a 16:9 frame are never seen at inference. A saved
      config without this field predates it and loads as ``'crop'``.
    crop_scale: ``(min, max)`` of the crop's height as a fraction of the largest crop of
      that aspect ratio that fits the source image (training; eval uses 1).
    colour_jitter: brightness / contrast / saturation factors drawn from
      ``[1 - j, 1 + j]`` (0 disables).
    labels: ``'device'`` (ship the padded tables with every record; the train step
      rasterises), ``'store'`` (ship only ``table_index``; the tables of the whole split
      live on the device, :func:`load_table_store`; the train step gathers and
      rasterises) or ``'host'`` (rasterise in the pipeline with the numpy twin; ship
      ``avh``).
    max_grasps: static table size M (0: the largest table of the split, rounded up to a
      power of two).
    orientation_set: whether tables carry their orientation set, which lets the
      rasteriser classify each (object, label view, label angle) once per image and
      gather per row instead of classifying every row (same labels bit for bit):
      ``'on'``, ``'off'`` or ``'auto'`` (on when the split's bound on the set size,
      :func:`resolve_max_orientations`, is at most a quarter of ``max_grasps``: large
      tables such as GraspNet's 10 objects x 3,500 points x ~50 rows, not tiny ones).
    seed: pipeline seed (shuffle and per-record augmentation).
    num_workers: grain ``mp_prefetch`` worker processes (0: in the main process; None,
      the default: one per core this process may use, :func:`resolve_num_workers`).
      Grain slices the records over the workers, so the batch order depends on the
      count: pin it for runs that must repeat on other hosts (or resume there).
    read_threads: grain read threads per process.
    store: a frame store folder (``graspjax store build``; '' reads the PNGs). It must be
      of this config's dataset, camera, split and frames, with frames large enough for
      its crops (:func:`check_store`); evaluation on another split reads that split's
      PNGs. The grasp tables still come from ``tables`` / the dataset.
    augment: ``'host'`` (crop, resize, jitter in the pipeline: the batch contract above)
      or ``'device'`` (the pipeline draws the crop and jitter and makes K and depth; the
      train step makes the pixels with :func:`graspjax.data.augment.apply`).
  """

  dataset: str = ""
  camera: str = "kinect"
  split: str = "train"
  tables: str = ""
  frames: tuple[int, ...] = ()
  batch_size: int = 16
  image_wh: tuple[int, int] = (384, 288)
  frame: Literal["resize", "crop"] = "resize"
  crop_scale: tuple[float, float] = (0.8, 1.0)
  colour_jitter: float = 0.2
  labels: Literal["device", "host", "store"] = "device"
  max_grasps: int = 0
  orientation_set: Literal["auto", "on", "off"] = "auto"
  seed: int = 0
  num_workers: int | None = None
  read_threads: int = 2
  store: str = ""
  augment: Literal["host", "device"] = "host"

  __legacy_defaults__ = {"frame": "crop"}  # saved before the field existed: centre crops

  def __post_init__(self):
    if self.frame not in ("resize", "crop"):
      raise ValueError(f"PipelineConfig.frame: expected 'resize' or 'crop', got {self.frame!r}")
    if self.augment not in ("host", "device"):
      raise ValueError(f"PipelineConfig.augment: expected 'host' or 'device', got {self.augment!r}")


# --------------------------------------------------------------------------- source


class FrameRecords:
  """Random-access source of ``{'scene', 'frame', 'valid'}`` records (grain protocol)."""

  def __init__(self, pairs, valid=None):
    self._pairs = np.asarray(pairs, np.int32).reshape(-1, 2)
    self._valid = np.ones(len(self._pairs), bool) if valid is None else np.asarray(valid, bool)

  def __len__(self) -> int:
    return len(self._pairs)

  def __getitem__(self, index: int) -> dict:
    s, f = self._pairs[index]
    return {"scene": np.int32(s), "frame": np.int32(f), "valid": np.bool_(self._valid[index])}

  def __repr__(self):
    return f"FrameRecords({len(self)} frames)"


class ProcessRows(grain.MapDataset):
  """One process's rows of every global batch of ``parent``: local record ``i`` is global
  record ``(i // local) * local * count + index * local + i % local``, so that process
  ``index`` of ``count`` builds rows ``index * local .. (index + 1) * local - 1`` of each
  global batch of ``local * count`` (what ``jax.make_array_from_process_local_data``
  expects). The global stream, its shuffle and every record's augmentation draw are then
  those of one process: the same config trains the same model on any number of hosts.
  """

  def __init__(self, parent: grain.MapDataset, index: int, count: int, local: int):
    super().__init__(parent)
    self._index, self._count, self._local = int(index), int(count), int(local)

  def __len__(self) -> int:
    return len(self._parent) // self._count

  def _global(self, i: int) -> int:
    b, j = divmod(int(i), self._local)
    return (b * self._count + self._index) * self._local + j

  def __getitem__(self, index):
    if isinstance(index, slice):
      return self.slice(index)
    return self._parent[self._global(index)]

  def _getitems(self, indices):
    return self._parent._getitems([self._global(i) for i in indices])  # noqa: SLF001

  def __str__(self) -> str:
    return f"ProcessRows(process {self._index} of {self._count}, {self._local} rows per batch)"


def crop_box(rng: np.random.Generator | None, src_wh, out_wh, scale) -> tuple[int, int, int, int]:
  """Integer crop ``(x0, y0, w, h)`` of the output aspect ratio inside the source image.

  The largest crop of aspect ``out_w / out_h`` that fits, scaled by ``s`` drawn from
  ``[scale[0], scale[1]]`` (``rng=None``: ``s = scale[1]``, centred).
  """
  sw, sh = src_wh
  ow, oh = out_wh
  aspect = ow / oh
  h_max = min(sh, sw / aspect)
  s = scale[1] if rng is None else rng.uniform(scale[0], scale[1])
  h = max(1, min(sh, int(round(h_max * s))))
  w = max(1, min(sw, int(round(h * aspect))))
  if rng is None:
    return (sw - w) // 2, (sh - h) // 2, w, h
  return int(rng.integers(0, sw - w + 1)), int(rng.integers(0, sh - h + 1)), w, h


def colour_jitter(rgb: np.ndarray, rng: np.random.Generator, amount: float) -> np.ndarray:
  """Brightness, contrast and saturation jitter of a uint8 image (factors in [1-a, 1+a])."""
  if amount <= 0:
    return rgb
  return apply_colour_jitter(rgb, augment.jitter_factors(rng, amount))


def apply_colour_jitter(rgb: np.ndarray, factors) -> np.ndarray:
  """:func:`colour_jitter` with given factors ``(b, c, s)``: uint8 ``(H, W, 3)`` -> uint8
  (the host twin of :func:`graspjax.data.augment.colour_jitter`)."""
  img = rgb.astype(np.float32)
  b, c, s = (np.float64(x) for x in factors)
  img = img * b
  mean = img.mean()
  img = (img - mean) * c + mean
  grey = img @ np.asarray([0.299, 0.587, 0.114], np.float32)
  img = (img - grey[..., None]) * s + grey[..., None]
  return np.clip(np.round(img), 0, 255).astype(np.uint8)


def _cpu_context():
  return jax.default_device(jax.devices("cpu")[0])


class LoadFrame(grain.transforms.RandomMap):
  """Decode, augment and label one record (a ``grain.RandomMapTransform``).

  Args:
    config: :class:`PipelineConfig`.
    label_config: :class:`LabelConfig` (used when ``config.labels == 'host'``).
    max_grasps: static table size.
    train: random crop + colour jitter when True; centred full crop otherwise.
    table_cache: how many scenes' tables to keep per worker.
    store_slots: ``{scene: slot}`` of the table store (``labels='store'``).
    max_orientations: static orientation-set size of the tables (see
      :func:`resolve_max_orientations`); 0 ships tables without one (per-row
      rasteriser path); None keeps each table's own set (padded to a power of two).
    frame_store: the frame store folder to read frames from (None: the PNGs).
  """

  def __init__(self, config: PipelineConfig, label_config: LabelConfig, max_grasps: int,
               train: bool, table_cache: int = 8, store_slots: dict | None = None,
               max_orientations: int | None = None, frame_store: str | None = None):
    self.config = config
    self.frame_store = frame_store
    self._frames = None
    self.label_config = label_config
    self.max_grasps = max_grasps
    self.max_orientations = max_orientations
    self.train = train
    self.table_cache = table_cache
    self.store_slots = store_slots or {}
    self._dataset = None
    self._tables: collections.OrderedDict = collections.OrderedDict()
    self._scene_meta: dict = {}

  def __getstate__(self):
    state = dict(self.__dict__)
    state.update(_dataset=None, _tables=collections.OrderedDict(), _scene_meta={}, _frames=None)
    return state

  @property
  def dataset(self):
    if self._dataset is None:
      self._dataset = GraspNetDataset(self.config.dataset, self.config.camera)
    return self._dataset

  def _table(self, scene: int):
    if scene not in self._tables:
      root = self.config.tables or str(Path(self.config.dataset) / "grasp_tables")
      with _cpu_context():
        self._tables[scene] = tables.load_table(
          tables.table_path(root, scene, self.config.camera), self.max_grasps,
          num_orientations=self.max_orientations or None, orientations=self.max_orientations != 0)
      while len(self._tables) > self.table_cache:
        self._tables.popitem(last=False)
    return self._tables[scene]

  def _meta(self, scene: int):
    if scene not in self._scene_meta:
      self._scene_meta[scene] = (self.dataset.camK(scene), self.dataset.camera_poses(scene))
    return self._scene_meta[scene]

  def _source_frame(self, scene: int, frame: int):
    """``(rgb uint8 (H, W, 3), depth (H, W), depth factor or None, K (3, 3), camera pose
    (4, 4))`` of a frame: from the frame store (depth uint16 as stored, with its factor) or
    decoded from the PNGs (depth float32 metres, factor None)."""
    if self.frame_store:
      if self._frames is None:
        self._frames = frame_store.FrameStore(self.frame_store)
      rec = self._frames.frame(scene, frame)
      return rec["rgb"], rec["depth"], np.float32(rec["depth_factor"]), rec["K"], rec["camera_pose"]
    K, poses = self._meta(scene)
    if frame >= len(poses):
      raise IndexError(f"{self.dataset.camera_dir(scene) / 'camera_poses.npy'}: no pose for "
                       f"frame {frame}")
    return self.dataset.rgb(scene, frame), self.dataset.depth(scene, frame), None, K, poses[frame]

  def random_map(self, record: dict, rng: np.random.Generator) -> dict:
    scene, frame = int(record["scene"]), int(record["frame"])
    rgb, depth, factor, K, pose = self._source_frame(scene, frame)
    out_w, out_h = self.config.image_wh
    src_h, src_w = rgb.shape[:2]
    aspect_wh = (src_w, src_h) if self.config.frame == "resize" else (out_w, out_h)
    box = crop_box(rng if self.train else None, (src_w, src_h), aspect_wh,
                   self.config.crop_scale if self.train else (1.0, 1.0))
    x0, y0, w, h = box
    # nearest: never blend depths across an edge into points that exist nowhere
    depth = cv2.resize(depth[y0:y0 + h, x0:x0 + w], (out_w, out_h), interpolation=cv2.INTER_NEAREST)
    depth = depth.astype(np.float32) if factor is None else depth.astype(np.float32) / factor
    k_net = augment.crop_resize_intrinsics_numpy(K, box, (out_w, out_h))
    jitter = augment.jitter_factors(rng if self.train else None, self.config.colour_jitter)
    out = {"depth": depth, "K": k_net, "camera_pose": np.asarray(pose, np.float32),
           "scene": np.int32(scene), "frame": np.int32(frame), "valid": np.bool_(record["valid"])}
    if self.config.augment == "device":  # the train step crops, resizes and jitters
      out.update(rgb=np.ascontiguousarray(rgb, np.uint8), crop=np.asarray(box, np.int32),
                 jitter=jitter.astype(np.float32))
    else:
      rgb = cv2.resize(rgb[y0:y0 + h, x0:x0 + w], (out_w, out_h), interpolation=cv2.INTER_LINEAR)
      if self.train and self.config.colour_jitter > 0:
        rgb = apply_colour_jitter(rgb, jitter)
      out["rgb"] = np.ascontiguousarray(rgb, np.uint8)
    if self.config.labels == "store":
      if scene not in self.store_slots:
        raise KeyError(f"scene {scene} has no slot in the table store ({sorted(self.store_slots)})")
      out["table_index"] = np.int32(self.store_slots[scene])
      return out
    table = self._table(scene)
    if self.config.labels == "host":
      lc = self.label_config
      out["avh"] = rasterize_avh_numpy(table, out["camera_pose"], k_net, (out_h, out_w), lc,
                                       out["depth"] if lc.visibility else None)
    else:
      out.update(table.to_batch())
    return out


# ------------------------------------------------------------------------ iterators


def _scenes_and_frames(config: PipelineConfig, split: str, store_settings: dict | None = None):
  """``(scenes, [(scene, frame), ...])`` of ``split``: from the dataset on disk, or from a
  frame store's ``store.json`` (``store_settings``, already checked by :func:`check_store`)."""
  if store_settings is not None:  # the order the PNG path gives: scenes of the split, frames
    shards = store_settings["shards"]
    pairs = [(int(sh["scene"]), int(f)) for sh in shards for f in (config.frames or sh["frames"])]
    return [int(sh["scene"]) for sh in shards], pairs
  ds = GraspNetDataset(config.dataset, config.camera)
  scenes = ds.available_scene_ids() if split == "all" else ds.scene_ids(split, missing="skip")
  pairs = []
  for s in scenes:
    frames = list(config.frames) if config.frames else ds.frame_ids(s)
    pairs += [(s, f) for f in frames]
  if not pairs:
    hint = ""
    if split == "val":  # trainers evaluate on it by default; datasets made before it lack it
      hint = ("; rerun `graspjax make-dataset` with the dataset's preset (it adds the validation "
              "scenes), or evaluate elsewhere with --set eval_split=... ('' for none)")
    raise ValueError(f"{config.dataset}: split {split!r} ({config.camera}) has no frames{hint}")
  return scenes, pairs


def check_store(config: PipelineConfig, settings: dict, train: bool = True) -> None:
  """Refuse a frame store of other settings than ``config`` asks, in one line naming the
  field, the store's value and the config's.

  Checked: camera, split, the dataset's digest (:func:`graspjax.outputs.dataset_digest`
  of ``config.dataset``, when it has one), frames (the store must hold every frame the
  config asks for: all of them when ``config.frames`` is empty) and image size: a store
  whose frames were reduced at build must still give the smallest training crop
  (``crop_scale[0]``) at least ``image_wh`` pixels.

  Args:
    config: the pipeline settings; settings: the store's ``store.json``
      (:func:`graspjax.data.store.read_settings`); train: whether training crops apply.

  Raises: :class:`graspjax.data.store.StoreError`.
  """
  where = f"frame store {config.store}"
  hint = ("build a store for these settings (`graspjax store build`) or leave "
          "PipelineConfig.store empty")
  refuse = frame_store.StoreError
  for field in ("camera", "split"):
    if settings.get(field) != getattr(config, field):
      raise refuse(f"{where}: {field} is {settings.get(field)!r} but PipelineConfig.{field} is "
                   f"{getattr(config, field)!r}; {hint}")
  digest = outputs.dataset_digest(config.dataset) if config.dataset else None
  if digest is not None and settings.get("dataset_digest") != digest:
    raise refuse(f"{where}: built from a dataset of digest {settings.get('dataset_digest')!r} but "
                 f"PipelineConfig.dataset {config.dataset} has digest {digest!r} (another or a "
                 f"changed dataset); {hint}")
  held = [int(f) for f in settings.get("frames", [])]
  if held and not config.frames:
    raise refuse(f"{where}: holds frames {_few(held)} of each scene but PipelineConfig.frames is "
                 f"() (every frame); {hint}")
  missing = sorted(set(config.frames) - set(held)) if held else []
  if missing:
    raise refuse(f"{where}: holds frames {_few(held)} but PipelineConfig.frames asks also for "
                 f"{_few(missing)}; {hint}")
  stored, source = tuple(settings.get("stored_wh") or ()), tuple(settings.get("source_wh") or ())
  if stored and stored != source:  # reduced at build: the smallest crop must still fill the network
    out_w, out_h = config.image_wh
    aspect = stored if config.frame == "resize" else (out_w, out_h)
    s = config.crop_scale[0] if train else 1.0
    _, _, w, h = crop_box(None, stored, aspect, (s, s))
    if w < out_w or h < out_h:
      raise refuse(f"{where}: its frames were stored at {stored[0]}x{stored[1]} (frame_wh), so a "
                   f"crop of scale {s:g} has {w}x{h} pixels, fewer than PipelineConfig.image_wh "
                   f"{out_w}x{out_h}; rebuild it with a larger --frame-wh")


def _few(values) -> str:
  values = list(values)
  if len(values) <= 6:
    return str(values)
  return f"[{values[0]}, {values[1]}, ..., {values[-1]}] ({len(values)})"


class TableStats(NamedTuple):
  """What the pipeline needs of one scene's table, read once from its small fields."""

  path: Path
  rows: int
  orientations: int       # orientation-set bound (tables.max_orientations)
  threshold: float        # the table's own mu threshold (inf for tables that do not say)
  mu: np.ndarray          # the distinct positive friction coefficients it holds, sorted


def _table_stats(config: PipelineConfig, scenes) -> list[TableStats]:
  """Each scene's :class:`TableStats` (reads only small fields)."""
  root = config.tables or str(Path(config.dataset) / "grasp_tables")
  stats = []
  for s in scenes:
    path = tables.table_path(root, s, config.camera)
    if not path.is_file():
      raise FileNotFoundError(f"grasp table {path} does not exist: run `graspjax labels build "
                              f"--dataset {config.dataset} --camera {config.camera}`")
    with NPY_READS, np.load(path) as f:
      small = {k: f[k] for k in ("point_index", "object_ids", "angle_values", "friction")}
      threshold = float(f["friction_threshold"]) if "friction_threshold" in f.files else np.inf
    mu = np.unique(small["friction"].astype(np.float32))
    stats.append(TableStats(path, int(small["point_index"].shape[0]), tables.max_orientations(small),
                            threshold, mu[mu > 0]))
  return stats


def check_label_friction(config: PipelineConfig, label_config: LabelConfig, stats: list[TableStats],
                         train: bool) -> None:
  """Refuse labels the tables cannot give, instead of training on them silently.

  A ``LabelConfig.friction_threshold`` looser than a table's own threshold would quietly
  train on the table's (the grasps in between were never written); for training, a
  threshold that keeps no grasp of any table gives all-zero targets (e.g. the authors'
  mu <= 0.1 on the synthetic labels, whose coefficients are 0.2, 0.4, ..., 1.2).
  ``stats``: the scenes' :func:`_table_stats`."""
  want = float(label_config.friction_threshold)
  for t in stats:
    if want > t.threshold + 1e-6:
      raise ValueError(f"grasp table {t.path} keeps grasps with mu <= {t.threshold:g}, but "
                       f"LabelConfig.friction_threshold is {want:g}: rebuild the tables with "
                       f"`graspjax labels build --dataset {config.dataset} --camera {config.camera} "
                       f"--set friction_threshold={want:g}` (or lower the label threshold)")
  mu = np.concatenate([np.zeros(0, np.float32)] + [t.mu for t in stats])
  if train and not (mu <= np.float32(want)).any():
    held = f"the smallest mu they hold is {mu.min():g}" if mu.size else "they hold no grasp"
    where = stats[0].path.parent if stats else config.tables or config.dataset
    raise ValueError(f"LabelConfig.friction_threshold {want:g} keeps no grasp of the {len(stats)} "
                     f"grasp table(s) under {where} ({config.camera}): every AVH target would be "
                     f"zero; {held}")


def resolve_max_grasps(config: PipelineConfig, scenes, stats=None) -> int:
  """``config.max_grasps`` or the largest table of ``scenes`` rounded up to a power of two.

  ``stats``: the scenes' ``_table_stats`` when the caller already read them."""
  if config.max_grasps:
    return config.max_grasps
  stats = _table_stats(config, scenes) if stats is None else stats
  largest = max([1] + [t.rows for t in stats])
  return 1 << math.ceil(math.log2(largest))


def resolve_max_orientations(config: PipelineConfig, scenes, max_grasps: int, stats=None) -> int:
  """Static orientation-set size for the tables of ``scenes``, or 0 for none.

  The bound is the largest ``min(rows, objects x 300 x label angles)`` of the split
  (``tables.max_orientations``). ``config.orientation_set``: ``'off'`` -> 0, ``'on'`` ->
  the bound, ``'auto'`` -> the bound when it is at most ``max_grasps / 4`` (classifying
  the set once per image then costs well under classifying every row), else 0.
  """
  if config.orientation_set not in ("auto", "on", "off"):
    raise ValueError(f"PipelineConfig.orientation_set: expected 'auto', 'on' or 'off', got "
                     f"{config.orientation_set!r}")
  if config.orientation_set == "off":
    return 0
  stats = _table_stats(config, scenes) if stats is None else stats
  bound = max([1] + [t.orientations for t in stats])
  if config.orientation_set == "auto" and 4 * bound > max_grasps:
    return 0
  return bound


class DeviceIterator:
  """Wraps a grain iterator: yields batches as global ``jax.Array`` on the mesh.

  Args:
    grain_iterator: a grain ``DatasetIterator`` of per-process numpy batches.
    mesh: ``jax.sharding.Mesh`` with a ``'data'`` axis (None: host numpy batches).
  """

  def __init__(self, grain_iterator, mesh=None):
    self.grain_iterator = grain_iterator
    self.mesh = mesh

  def __iter__(self):
    return self

  def __next__(self) -> dict:
    local = next(self.grain_iterator)
    if self.mesh is None:
      return local
    sharding = NamedSharding(self.mesh, PartitionSpec("data"))
    return {k: jax.make_array_from_process_local_data(sharding, np.asarray(v)) for k, v in local.items()}

  def get_state(self) -> dict:
    return self.grain_iterator.get_state()

  def set_state(self, state: dict) -> None:
    self.grain_iterator.set_state(state)


def _worker_init(worker_index: int, worker_count: int) -> None:
  # workers decode and augment on the CPU; they must never open the accelerator
  jax.config.update("jax_platforms", "cpu")


def resolve_num_workers(config: PipelineConfig) -> int:
  """``config.num_workers``, or when None the number of cores this process may run on
  (its CPU affinity; ``os.cpu_count()`` where that is unknown)."""
  if config.num_workers is not None:
    return int(config.num_workers)
  try:
    return len(os.sched_getaffinity(0))
  except (AttributeError, OSError):
    return os.cpu_count() or 1


def _build(config: PipelineConfig, label_config: LabelConfig, split: str, train: bool, mesh,
           process_index: int | None, process_count: int | None):
  if config.labels not in ("device", "host", "store"):
    raise ValueError(f"PipelineConfig.labels: expected 'device', 'host' or 'store', got {config.labels!r}")
  pi = jax.process_index() if process_index is None else process_index
  pc = jax.process_count() if process_count is None else process_count
  if config.batch_size % pc:
    raise ValueError(f"PipelineConfig.batch_size {config.batch_size} is not divisible by the "
                     f"{pc} JAX processes")
  local_batch = config.batch_size // pc
  store_settings = None
  if config.store:
    store_settings = frame_store.read_settings(config.store)
    if train or split == store_settings.get("split"):  # eval on another split reads its PNGs
      check_store(dataclasses.replace(config, split=split), store_settings, train)
    else:
      store_settings = None
  scenes, pairs = _scenes_and_frames(config, split, store_settings)
  stats = _table_stats(config, scenes)  # each table's small fields, read once
  check_label_friction(config, label_config, stats, train)
  max_grasps = resolve_max_grasps(config, scenes, stats)
  max_orientations = resolve_max_orientations(config, scenes, max_grasps, stats)
  valid = None
  if not train:  # pad to whole global batches; padding rows carry valid=False
    total = -(-len(pairs) // config.batch_size) * config.batch_size
    valid = [True] * len(pairs) + [False] * (total - len(pairs))
    pairs = pairs + [pairs[-1]] * (total - len(pairs))
  ds = grain.MapDataset.source(FrameRecords(pairs, valid))
  if train:
    ds = ds.shuffle(seed=config.seed).repeat(None)
  slots = {int(s): i for i, s in enumerate(sorted(scenes))}
  # the records and their draws are those of the global stream; each process then loads
  # only its rows of every global batch
  ds = ds.random_map(LoadFrame(config, label_config, max_grasps, train, store_slots=slots,
                               max_orientations=max_orientations,
                               frame_store=config.store if store_settings else None),
                     seed=config.seed)
  if pc > 1:
    ds = ProcessRows(ds, pi, pc, local_batch)
  it = ds.to_iter_dataset(grain.ReadOptions(num_threads=config.read_threads, prefetch_buffer_size=2 * local_batch))
  it = it.batch(local_batch, drop_remainder=True)
  num_workers = resolve_num_workers(config)
  if num_workers > 0:
    it = it.mp_prefetch(grain.MultiprocessingOptions(num_workers=num_workers),
                        worker_init_fn=_worker_init)
  return DeviceIterator(iter(it), mesh)


def load_table_store(config: PipelineConfig, split: str | None = None, mesh=None):
  """The grasp tables of a split's scenes stacked on the device: the ``labels='store'`` tables.

  Returns ``(store, slots)``: a :class:`graspjax.avn.labels.GraspTable` with fields
  ``(S, M, ...)`` (scenes in sorted order, ``M`` = :func:`resolve_max_grasps`; with
  ``(S, U, 3)`` orientation sets when :func:`resolve_max_orientations` gives ``U > 0``),
  replicated over ``mesh`` (or on the default device when None), and ``{scene: slot}``,
  the ``table_index`` the pipeline writes. With orientation sets the store is a rasteriser
  table (:meth:`GraspTable.for_rasteriser`: point, friction, mask and a uint16 orientation
  index, 19 B per row; the same AVH bits as the full tables), so it holds
  ``S x (M x 19 + U x 24)`` bytes per device; without them the full tables,
  ``S x M x 53`` bytes. :func:`table_store_bytes` gives the figures without loading the
  tables; this function logs them in one line.
  """
  split = split or config.split
  scenes, _ = _scenes_and_frames(config, split)
  scenes = sorted(scenes)
  stats = _table_stats(config, scenes)
  size = resolve_max_grasps(config, scenes, stats)
  num_orientations = resolve_max_orientations(config, scenes, size, stats)
  report = _store_size(config, split, scenes, stats, size, num_orientations)
  _LOG.info("table store of split %r (%s): %d scenes x %d rows, %d orientations, %s layout, %d B "
            "per row: %.1f MB per device (compact %.1f MB, full %.1f MB)", split, config.camera,
            report["scenes"], size, num_orientations, report["layout"],
            report["bytes_per_row"][report["layout"]], report["store_bytes_per_device"] / 1e6,
            report["bytes_per_device"]["compact"] / 1e6, report["bytes_per_device"]["full"] / 1e6)
  root = config.tables or str(Path(config.dataset) / "grasp_tables")
  with _cpu_context():
    loaded = [tables.load_table(tables.table_path(root, s, config.camera), size,
                                num_orientations=num_orientations or None,
                                orientations=num_orientations > 0) for s in scenes]
  host = GraspTable(**{n: np.stack([np.asarray(getattr(t, n)) for t in loaded])
                       for n in loaded[0].present_field_names()})
  if host.has_orientations:  # only what the rasteriser reads
    host = host.for_rasteriser()
  if mesh is None:
    store = jax.device_put(host)
  else:
    store = jax.device_put(host, NamedSharding(mesh, PartitionSpec()))
  return store, {int(s): i for i, s in enumerate(scenes)}


def _store_size(config: PipelineConfig, split: str, scenes, stats: list[TableStats],
                max_grasps: int, num_orientations: int) -> dict:
  """:func:`table_store_bytes` of tables already read (``stats``), ``M`` and ``U`` resolved."""
  rows = np.asarray([t.rows for t in stats], np.int64)
  median = float(np.median(rows)) if rows.size else 0.0
  s, m, u = len(stats), int(max_grasps), int(num_orientations)
  # the compact layout needs orientation sets: without them, at the size 'on' would give
  on = dataclasses.replace(config, orientation_set="on")
  u_compact = u or resolve_max_orientations(on, scenes, m, stats)
  entry = labels_lib.ORIENTATION_ENTRY_BYTES
  full_row = labels_lib.table_row_bytes(u)
  compact_row = labels_lib.table_row_bytes(u_compact, rasteriser=True)
  full, compact = s * (m * full_row + u * entry), s * (m * compact_row + u_compact * entry)
  return {
    "split": split, "camera": config.camera,
    "tables": config.tables or str(Path(config.dataset) / "grasp_tables"),
    "scenes": s,
    "rows_per_scene": {"min": int(rows.min()) if rows.size else 0,
                       "median": int(median) if median.is_integer() else median,
                       "max": int(rows.max()) if rows.size else 0},
    "max_grasps": m, "orientations": u,
    "orientation_set": config.orientation_set,
    "compact_orientations": u_compact,
    "orientation_index": labels_lib.orientation_index_dtype(u_compact).name,
    "bytes_per_row": {"compact": compact_row, "full": full_row},
    "bytes_per_device": {"compact": compact, "full": full},
    "layout": "compact" if u > 0 else "full",
    "store_bytes_per_device": compact if u > 0 else full,
  }


def table_store_bytes(config: PipelineConfig, split: str | None = None) -> dict:
  """The size of the device table store :func:`load_table_store` would hold, per device,
  from the tables' small fields only (no table is expanded).

  Returns a JSON-able dict: ``split``, ``camera``, ``tables`` (the folder), ``scenes``
  (``S``), ``rows_per_scene`` (``min`` / ``median`` / ``max`` grasps of a scene's table),
  ``max_grasps`` (``M``, the padded rows per scene), ``orientations`` (``U``, the padded
  orientation-set size :func:`resolve_max_orientations` gives for ``orientation_set``; 0:
  no sets), ``bytes_per_row`` and ``bytes_per_device`` of the ``full`` layout (the tables
  as they are, ``S x (M x 57 + U x 24)``, ``S x M x 53`` without sets) and of the
  ``compact`` one (:meth:`graspjax.avn.labels.GraspTable.for_rasteriser`,
  ``S x (M x 19 + U' x 24)`` with a uint16 ``orientation_index``), whose set size
  ``compact_orientations`` ``U'`` is ``U``, or, when the config ships no sets, the size
  ``orientation_set='on'`` would give; ``layout``, the one the store holds (``compact``
  when ``U > 0``), and its ``store_bytes_per_device``.

  Raises: FileNotFoundError naming a missing table (``graspjax labels build`` makes them).
  """
  split = split or config.split
  scenes, _ = _scenes_and_frames(config, split)
  scenes = sorted(scenes)
  stats = _table_stats(config, scenes)
  size = resolve_max_grasps(config, scenes, stats)
  return _store_size(config, split, scenes, stats, size,
                     resolve_max_orientations(config, scenes, size, stats))


def make_mesh(num_devices: int | None = None):
  """A 1-D mesh with the axis ``'data'`` over the first ``num_devices`` devices.

  ``Auto`` axis type (plain data parallelism: jitted code needs no mesh context, XLA
  propagates the shardings; ``jax.make_mesh`` itself defaults to ``Explicit`` axes, which
  the rasteriser does not support).

  Args:
    num_devices: devices of the mesh (the first ones of ``jax.devices()``); default all
      devices of every process.
  """
  n = jax.device_count() if num_devices is None else int(num_devices)
  return jax.make_mesh((n,), ("data",), axis_types=(AxisType.Auto,), devices=jax.devices()[:n])


def make_train_iterator(config: PipelineConfig, label_config: LabelConfig = LabelConfig(), mesh="auto",
                        process_index: int | None = None, process_count: int | None = None):
  """Infinite, shuffled, augmented training batches of ``config.split`` on ``mesh``.

  ``mesh='auto'`` builds :func:`make_mesh`; ``None`` yields host numpy batches.
  ``process_index``/``process_count`` default to JAX's (override to test sharding).
  """
  mesh = make_mesh() if mesh == "auto" else mesh
  return _build(config, label_config, config.split, True, mesh, process_index, process_count)


def make_eval_iterator(config: PipelineConfig, split: str, label_config: LabelConfig = LabelConfig(),
                       mesh="auto", process_index: int | None = None, process_count: int | None = None):
  """One pass over ``split`` in order, centred crops, no jitter; the last batch is padded
  (``valid`` False on the padding rows)."""
  mesh = make_mesh() if mesh == "auto" else mesh
  return _build(config, label_config, split, False, mesh, process_index, process_count)
