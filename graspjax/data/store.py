"""The frame store: a dataset's frames decoded once, in ArrayRecord files grain reads.

Training from PNGs spends most of its host time decoding them (a 1280x720 GraspNet frame:
about 35 ms of PNG decoding per core); the store decodes each frame once, when it is
built, and training reads raw arrays with random access.

Layout of a store folder::

  STORE/store.json                 settings, shards, written last (its presence = complete)
  STORE/build.json                 the settings of a build in progress (resume checks them)
  STORE/shards/scene_XXXX.array_record   one shard per scene, one record per frame

A shard is written to a temp name beside it and renamed when complete, so an interrupted
build resumes by skipping the shards that exist (:func:`build_store`). ArrayRecord options:
``group_size:1,uncompressed`` (one record per chunk: a random read touches one record;
frames of random texture or real photos hardly compress, and decompressing would cost the
time the store exists to save).

A record (:func:`encode_record`) is raw bytes with a small header: ``b"GJFS"``, a uint32
header length, a JSON header ``{name: [dtype, shape, offset]}``, then each array's bytes at
a 64-byte-aligned offset; :func:`decode_record` returns numpy views of the record's bytes
(no copy). Per frame (:data:`FIELDS`):

* ``rgb`` uint8 ``(H, W, 3)`` RGB order, at the store's ``frame_wh`` (default the frame's
  own size; smaller with ``frame_wh``, INTER_AREA);
* ``depth`` uint16 ``(H, W)`` as stored on disk (millimetres in GraspNet), at the same size
  (nearest pixel centre when resized); ``depth_factor`` float64 ``()``: metres =
  ``depth.astype(float32) / float32(depth_factor)``, exactly the PNG reader's
  (:meth:`graspjax.data.graspnet.GraspNetDataset.depth`);
* ``K`` float32 ``(3, 3)`` of the stored image; ``camera_pose`` float32 ``(4, 4)`` (the
  frame's camera in frame-0 camera coordinates); ``scene``, ``frame`` int32 ``()``.

The grasp tables are not in the store (they are per scene and small; the pipeline reads
them from the dataset as before).
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import struct
import threading
from collections.abc import Iterable
from pathlib import Path

import cv2
import grain
import numpy as np
from array_record.python import array_record_module
from tqdm import tqdm

from graspjax import engines, outputs
from graspjax import io as io_lib
from graspjax.data.augment import crop_resize_intrinsics_numpy
from graspjax.data.graspnet import DatasetError, GraspNetDataset

STORE_VERSION = 1
SETTINGS_NAME = "store.json"
PENDING_NAME = "build.json"
SHARD_DIR = "shards"
WRITER_OPTIONS = "group_size:1,uncompressed"
RECORD_MAGIC = b"GJFS"
_ALIGN = 64

FIELDS = {
  "rgb": ("uint8", "(H, W, 3)"),
  "depth": ("uint16", "(H, W)"),
  "depth_factor": ("float64", "()"),
  "K": ("float32", "(3, 3)"),
  "camera_pose": ("float32", "(4, 4)"),
  "scene": ("int32", "()"),
  "frame": ("int32", "()"),
}
"""What a record holds: name -> (dtype, shape)."""


class StoreError(ValueError):
  """A store that is missing, incomplete, of another version or of other settings."""


# ------------------------------------------------------------------------- records


def encode_record(arrays: dict[str, np.ndarray]) -> bytes:
  """One record's bytes: magic, header length, JSON header, 64-byte-aligned array bytes.

  Args:
    arrays: name -> numpy array (any shape; a scalar as a 0-d array or numpy scalar).

  Returns: the record (``bytes``); :func:`decode_record` inverts it.
  """
  arrays = {k: np.asarray(v) for k, v in arrays.items()}  # tobytes() writes C order
  offsets, at = {}, 0
  for name, a in arrays.items():
    offsets[name] = at
    at += -(-a.nbytes // _ALIGN) * _ALIGN
  header = json.dumps(
    {k: [a.dtype.str, list(a.shape), offsets[k]] for k, a in arrays.items()}, separators=(",", ":")
  ).encode()
  head = RECORD_MAGIC + struct.pack("<I", len(header)) + header
  head += b"\0" * (-len(head) % _ALIGN)
  body = bytearray(at)
  for name, a in arrays.items():
    body[offsets[name] : offsets[name] + a.nbytes] = a.tobytes()
  return head + bytes(body)


def decode_record(data: bytes, where: str = "record") -> dict[str, np.ndarray]:
  """The arrays of a record made by :func:`encode_record`: read-only numpy views of
  ``data`` (0-d arrays for scalars). ``where`` names the record in errors."""
  if data[:4] != RECORD_MAGIC:
    raise StoreError(
      f"{where}: not a graspjax frame record (starts with {bytes(data[:4])!r}, "
      f"expected {RECORD_MAGIC!r})"
    )
  (n,) = struct.unpack_from("<I", data, 4)
  header = json.loads(bytes(data[8 : 8 + n]))
  base = 8 + n + (-(8 + n) % _ALIGN)
  out = {}
  for name, (dtype, shape, offset) in header.items():
    dt = np.dtype(dtype)
    count = math.prod(shape)
    out[name] = np.frombuffer(data, dt, count, base + offset).reshape(shape)
  return out


def frame_arrays(
  dataset: GraspNetDataset,
  scene: int,
  frame: int,
  K: np.ndarray,
  poses: np.ndarray,
  frame_wh: tuple[int, int] | None = None,
) -> dict[str, np.ndarray]:
  """One frame's record arrays (:data:`FIELDS`) decoded from the dataset's files.

  Args:
    dataset: the reader of the dataset and camera.
    scene, frame: ids.
    K: float32 ``(3, 3)`` the scene's ``camK``; poses: float32 ``(F, 4, 4)`` its camera poses.
    frame_wh: ``(W, H)`` to store the images at (None: the frame's own size).
  """
  rgb = dataset.rgb(scene, frame)
  depth = dataset.depth_raw(scene, frame)
  if frame >= len(poses):
    raise DatasetError(
      f"{dataset.camera_dir(scene) / 'camera_poses.npy'}: no pose for frame {frame}"
    )
  src_h, src_w = rgb.shape[:2]
  if depth.shape != (src_h, src_w):
    raise DatasetError(
      f"{dataset.frame_path(scene, 'depth', frame)}: depth is {depth.shape[1]}x"
      f"{depth.shape[0]} but the RGB image is {src_w}x{src_h}"
    )
  K = np.asarray(K, np.float32)
  if frame_wh is not None and tuple(frame_wh) != (src_w, src_h):
    rgb = cv2.resize(rgb, tuple(frame_wh), interpolation=cv2.INTER_AREA)
    depth = cv2.resize(depth, tuple(frame_wh), interpolation=cv2.INTER_NEAREST_EXACT)
    K = crop_resize_intrinsics_numpy(K, (0, 0, src_w, src_h), frame_wh)
  return {
    "rgb": rgb,
    "depth": depth,
    "depth_factor": np.float64(dataset.depth_factor(scene, frame)),
    "K": K,
    "camera_pose": np.asarray(poses[frame], np.float32),
    "scene": np.int32(scene),
    "frame": np.int32(frame),
  }


# --------------------------------------------------------------------------- build


def shard_path(root, scene: int) -> Path:
  """``STORE/shards/scene_XXXX.array_record``."""
  return Path(root) / SHARD_DIR / f"scene_{int(scene):04d}.array_record"


def _count_records(path: Path) -> int:
  reader = array_record_module.ArrayRecordReader(str(path), "readahead_buffer_size:0")
  try:
    return int(reader.num_records())
  finally:
    reader.close()


@dataclasses.dataclass(frozen=True)
class ShardJob:
  """One scene's shard (picklable: it travels to engine workers)."""

  dataset: str
  camera: str
  scene: int
  frames: tuple[int, ...]
  frame_wh: tuple[int, int] | None
  out: str


def build_shard(job: ShardJob) -> dict:
  """Write one scene's shard unless a complete one exists (the resume step).

  A shard exists only once complete (written to ``.NAME.PID.tmp`` and renamed:
  ArrayRecord's writer takes a path, not a file object, so :func:`graspjax.io.atomic_open`
  cannot wrap it); one of another frame count is rewritten.

  Returns: ``{'scene', 'frames' (ids), 'bytes', 'source_wh', 'frame_wh', 'written'}``.
  """
  path = shard_path(job.out, job.scene)
  dataset = GraspNetDataset(job.dataset, job.camera)
  probe = dataset.rgb(job.scene, job.frames[0])
  source_wh = (int(probe.shape[1]), int(probe.shape[0]))
  frame_wh = tuple(job.frame_wh) if job.frame_wh else source_wh
  report = {
    "scene": job.scene,
    "frames": list(job.frames),
    "source_wh": list(source_wh),
    "frame_wh": list(frame_wh),
  }
  if path.is_file() and _count_records(path) == len(job.frames):
    return {**report, "bytes": path.stat().st_size, "written": False}
  K, poses = dataset.camK(job.scene), dataset.camera_poses(job.scene)
  tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
  try:
    path.parent.mkdir(parents=True, exist_ok=True)
    writer = array_record_module.ArrayRecordWriter(str(tmp), WRITER_OPTIONS)
    try:
      for f in job.frames:
        arrays = frame_arrays(dataset, job.scene, f, K, poses, job.frame_wh)
        if arrays["rgb"].shape[:2] != (frame_wh[1], frame_wh[0]):
          raise DatasetError(
            f"{dataset.frame_path(job.scene, 'rgb', f)}: {arrays['rgb'].shape[1]}x"
            f"{arrays['rgb'].shape[0]}, but frame {job.frames[0]} of the scene is "
            f"{frame_wh[0]}x{frame_wh[1]}: a store holds frames of one size"
          )
        writer.write(encode_record(arrays))
    finally:
      writer.close()
    os.replace(tmp, path)
  except BaseException as e:
    tmp.unlink(missing_ok=True)
    if isinstance(e, OSError):
      raise io_lib.explain_write_error(e, path) from e
    raise
  return {**report, "bytes": path.stat().st_size, "written": True}


def store_settings(
  dataset,
  camera: str,
  split: str,
  scenes: Iterable[int],
  frames: Iterable[int],
  frame_wh: tuple[int, int] | None,
) -> dict:
  """What a store is a store of (the part of ``store.json`` a resumed build must match)."""
  return {
    "version": STORE_VERSION,
    "dataset_digest": outputs.dataset_digest(dataset),
    "camera": camera,
    "split": split,
    "scenes": [int(s) for s in scenes],
    "frames": [int(f) for f in frames],
    "frame_wh": list(frame_wh) if frame_wh else None,
    "fields": {k: list(v) for k, v in FIELDS.items()},
    "writer_options": WRITER_OPTIONS,
  }


def _scene_frames(dataset: GraspNetDataset, scene: int, frames: tuple[int, ...]) -> tuple[int, ...]:
  on_disk = dataset.frame_ids(scene)
  chosen = [f for f in on_disk if f in set(frames)] if frames else on_disk
  if not chosen:
    raise DatasetError(
      f"{dataset.camera_dir(scene) / 'rgb'}: none of the requested frames "
      f"({list(frames)[:8]}) is on disk"
    )
  return tuple(chosen)


def build_store(
  dataset,
  camera: str,
  split: str,
  out,
  frames: Iterable[int] = (),
  frame_wh: tuple[int, int] | None = None,
  engine="local",
  progress: bool = False,
) -> dict:
  """Convert a dataset's split into a frame store (resumable; see the module docstring).

  Args:
    dataset: GraspNet-layout root.
    camera: ``'kinect'`` or ``'realsense'``.
    split: split name (``graspjax.data.graspnet.SPLITS``) or ``'all'``; scenes of the split
      missing on disk are skipped, as the training pipeline skips them.
    out: the store folder.
    frames: frame ids per scene (empty: every frame on disk), as ``PipelineConfig.frames``.
    frame_wh: ``(W, H)`` the images are stored at (None: each frame's own size). Smaller
      stores read faster; the pipeline refuses one too small for its crops.
    engine: where scenes are converted (:func:`graspjax.engines.make_engine` spec or engine).
    progress: a progress bar over scenes.

  Returns: the ``store.json`` settings (with ``shards``, ``records``, ``source_wh``) plus
  ``written`` (shards written by this call) and ``skipped`` (complete ones kept).

  Raises: :class:`StoreError` when ``out`` holds a store or a partial build of other
  settings.
  """
  ds = GraspNetDataset(dataset, camera)
  scenes = ds.available_scene_ids() if split == "all" else ds.scene_ids(split, missing="skip")
  if not scenes:
    raise DatasetError(f"{dataset}: split {split!r} ({camera}) has no scenes on disk")
  frames = tuple(int(f) for f in frames)
  settings = store_settings(dataset, camera, split, scenes, frames, frame_wh)
  out = Path(out)
  with io_lib.folder_lock(out, "store"):
    for name in (SETTINGS_NAME, PENDING_NAME):
      if (out / name).is_file():
        held = json.loads((out / name).read_text())
        _check_same_build(out / name, {k: held.get(k) for k in settings}, settings)
    io_lib.atomic_write_text(out / PENDING_NAME, json.dumps(settings, indent=1))
    jobs = [
      ShardJob(str(dataset), camera, s, _scene_frames(ds, s, frames), frame_wh, str(out))
      for s in scenes
    ]
    bar = None
    if progress:
      bar = tqdm(total=len(jobs), desc="store shards", unit="scene")
    reports = engines.run_all(engines.make_engine(engine), build_shard, jobs, bar=bar)
    if bar is not None:
      bar.close()
    sources = {tuple(r["source_wh"]) for r in reports}
    if len(sources) > 1:
      raise DatasetError(
        f"{dataset}: the scenes' frames have different sizes {sorted(sources)}; "
        "a store holds frames of one size (pass frame_wh)"
      )
    shards = [
      {
        "scene": r["scene"],
        "path": str(shard_path("", r["scene"])),
        "frames": r["frames"],
        "bytes": r["bytes"],
      }
      for r in reports
    ]
    full = {
      **settings,
      "source_wh": list(sources.pop()),
      "stored_wh": reports[0]["frame_wh"],
      "records": sum(len(s["frames"]) for s in shards),
      "shards": shards,
    }
    io_lib.atomic_write_text(out / SETTINGS_NAME, json.dumps(full, indent=1))
  return {
    **full,
    "written": sum(r["written"] for r in reports),
    "skipped": sum(not r["written"] for r in reports),
  }


def build_summary(result: dict) -> dict:
  """The one-line report of a :func:`build_store` result: camera, split, scene and record
  counts, stored and source sizes, bytes, shards written and kept."""
  return {
    "camera": result["camera"],
    "split": result["split"],
    "scenes": len(result["scenes"]),
    "records": result["records"],
    "stored_wh": result["stored_wh"],
    "source_wh": result["source_wh"],
    "bytes": sum(s["bytes"] for s in result["shards"]),
    "shards_written": result["written"],
    "shards_kept": result["skipped"],
  }


def parse_frame_wh(text: str) -> tuple[int, int]:
  """``'W,H'`` -> ``(W, H)``, two positive integers (``--frame-wh``); ValueError otherwise."""
  try:
    wh = tuple(int(x) for x in text.split(","))
  except ValueError:
    wh = ()
  if len(wh) != 2 or min(wh) < 1:
    raise ValueError(f"--frame-wh {text!r}: expected 'W,H' (two positive integers)")
  return wh


def _check_same_build(where: Path, held: dict, wanted: dict) -> None:
  for key, value in wanted.items():
    if held.get(key) != value:
      raise StoreError(
        f"{where}: holds a store (or a partial build) with {key} "
        f"{_short(held.get(key))}, but this build asks for {_short(value)}: build "
        f"into another folder, or delete this one"
      )


def _short(value) -> str:
  text = json.dumps(value)
  return text if len(text) <= 60 else text[:57] + "..."


# ---------------------------------------------------------------------------- read


def read_settings(path) -> dict:
  """The ``store.json`` of a complete store (``path``: the folder or the file).

  Raises: :class:`StoreError` naming the folder when it is no store, an interrupted build
  (rerun the build to finish it) or of another version.
  """
  root = Path(path)
  root = root.parent if root.name == SETTINGS_NAME else root
  meta = root / SETTINGS_NAME
  if not meta.is_file():
    if (root / PENDING_NAME).is_file():
      raise StoreError(
        f"{root}: the frame store's build was interrupted (no {SETTINGS_NAME}); "
        "rerun the same `graspjax store build` to finish it"
      )
    raise StoreError(
      f"{root}: not a frame store (no {SETTINGS_NAME}; build one with `graspjax store build`)"
    )
  try:
    settings = json.loads(meta.read_text())
  except json.JSONDecodeError as e:
    raise StoreError(f"{meta}: not valid JSON ({e})") from e
  if settings.get("version") != STORE_VERSION:
    raise StoreError(
      f"{meta}: store version {settings.get('version')!r}, this graspjax reads "
      f"version {STORE_VERSION}: rebuild the store"
    )
  return settings


class FrameStore:
  """Random access to a store's frames (picklable: each grain worker opens its own reader).

  Args:
    path: the store folder.

  Attributes:
    settings: its ``store.json``.
  """

  def __init__(self, path):
    self.root = Path(path)
    self.settings = read_settings(self.root)
    self._index: dict[tuple[int, int], int] = {}
    for shard in self.settings["shards"]:
      for f in shard["frames"]:
        self._index[(int(shard["scene"]), int(f))] = len(self._index)
    self._source = None

  def __getstate__(self):
    return {**self.__dict__, "_source": None}

  @property
  def source(self) -> grain.sources.ArrayRecordDataSource:
    if self._source is None:
      paths = [str(self.root / s["path"]) for s in self.settings["shards"]]
      for p in paths:
        if not Path(p).is_file():
          raise StoreError(f"{p}: shard missing from the frame store {self.root}")
      self._source = grain.sources.ArrayRecordDataSource(paths)
    return self._source

  def __len__(self) -> int:
    return len(self._index)

  def pairs(self) -> list[tuple[int, int]]:
    """Every ``(scene, frame)`` the store holds, in record order."""
    return list(self._index)

  def index(self, scene: int, frame: int) -> int:
    """The record index of a frame; :class:`StoreError` when the store lacks it."""
    try:
      return self._index[(int(scene), int(frame))]
    except KeyError:
      raise StoreError(
        f"{self.root}: the frame store holds no frame {frame} of scene {scene} "
        f"({self.settings['camera']}, split {self.settings['split']})"
      ) from None

  def __getitem__(self, index: int) -> dict[str, np.ndarray]:
    return decode_record(self.source[int(index)], f"{self.root} record {index}")

  def frame(self, scene: int, frame: int) -> dict[str, np.ndarray]:
    """The record of ``(scene, frame)`` (:data:`FIELDS`; read-only arrays)."""
    return self[self.index(scene, frame)]

  def __repr__(self) -> str:
    return f"FrameStore({str(self.root)!r}, {len(self)} frames)"


# ------------------------------------------------------------------ dumps from a store


def open_frames(root, camera: str, store=None) -> GraspNetDataset:
  """The dataset at ``root`` for ``camera``, its frames read from ``store`` when one is given
  (:class:`StoreView`)."""
  return StoreView(root, store, camera) if store else GraspNetDataset(root, camera)


class StoreView(GraspNetDataset):
  """A dataset whose frames' RGB and depth come from a frame store instead of their PNGs.

  Everything else (intrinsics, camera poses, segmentation, meta files, grasp labels) is read
  from the dataset as before. What the view returns is what the PNG reader returns, bit for
  bit: the store keeps the RGB as decoded and the depth as stored (uint16) with its factor,
  and :meth:`depth` divides as :meth:`GraspNetDataset.depth` does. So a dump that reads a
  store (``graspjax dump --store STORE``) writes the same files as one that decodes the
  PNGs, without decoding. A frame the store does not hold is read from its PNGs.

  Args:
    root: the dataset the store was built from (its digest must match the store's).
    store: the store folder (:class:`FrameStore`), built at the frames' own size (no
      ``--frame-wh``): a dump searches the frame's own pixels.
    camera: the camera of both.

  Raises: :class:`StoreError` naming the store and what differs.
  """

  def __init__(self, root, store, camera: str = "kinect"):
    super().__init__(root, camera)
    self.store = store if isinstance(store, FrameStore) else FrameStore(store)
    settings = self.store.settings
    if settings["camera"] != camera:
      raise StoreError(f"{self.store.root}: a frame store of camera {settings['camera']}, "
                       f"not {camera}")
    digest = outputs.dataset_digest(self.root)
    if settings["dataset_digest"] != digest:
      raise StoreError(f"{self.store.root}: built from another dataset (digest "
                       f"{settings['dataset_digest']}) than {self.root} ({digest}); rebuild it "
                       f"with `graspjax store build --dataset {self.root}`")
    if settings.get("frame_wh"):
      w, h = settings["frame_wh"]
      raise StoreError(f"{self.store.root}: built with --frame-wh {w},{h}; a dump searches the "
                       f"frames' own pixels, so it reads a store built without --frame-wh")
    self._held = set(self.store.pairs())
    self._make_reader()

  def _make_reader(self):
    self._lock = threading.Lock()
    self._last = threading.local()  # the record this thread read last (rgb, then depth)

  def __getstate__(self):
    state = super().__getstate__()
    state.pop("_lock", None)
    state.pop("_last", None)
    return state

  def __setstate__(self, state):
    super().__setstate__(state)
    self._make_reader()

  def __repr__(self):
    return f"StoreView(root={str(self.root)!r}, store={str(self.store.root)!r}, camera={self.camera!r})"

  def holds(self, scene: int, frame: int) -> bool:
    """Whether the store holds the frame (else it is read from the PNGs)."""
    return (int(scene), int(frame)) in self._held

  def _record(self, scene: int, frame: int) -> dict[str, np.ndarray]:
    last = getattr(self._last, "record", None)
    if last is not None and self._last.key == (scene, frame):
      return last
    with self._lock:  # the source opens its shards once (its readers are thread-safe)
      source = self.store.source
    data = source[self.store.index(scene, frame)]
    record = decode_record(data, f"{self.store.root} scene {scene} frame {frame}")
    self._last.key, self._last.record = (scene, frame), record
    return record

  def rgb(self, scene: int, frame: int) -> np.ndarray:
    if not self.holds(scene, frame):
      return super().rgb(scene, frame)
    return self._record(scene, frame)["rgb"]

  def depth(self, scene: int, frame: int) -> np.ndarray:
    if not self.holds(scene, frame):
      return super().depth(scene, frame)
    rec = self._record(scene, frame)
    depth = rec["depth"].astype(np.float32)
    depth /= np.float32(float(rec["depth_factor"]))  # as GraspNetDataset.depth divides
    return depth
