"""GraspNet-1Billion reader (numpy, host side), matching graspnetAPI's file layout.

Layout (see docs/graspnet.md)::

  ROOT/scenes/scene_XXXX/object_id_list.txt
  ROOT/scenes/scene_XXXX/<camera>/{rgb,depth,label}/NNNN.png, meta/NNNN.mat,
      annotations/NNNN.xml, camK.npy, camera_poses.npy, cam0_wrt_table.npy
  ROOT/models/XXX/{nontextured.ply, textured.obj, textured.sdf}
  ROOT/grasp_label/XXX_labels.npz          points, offsets, scores, collision
  ROOT/collision_label/scene_XXXX/collision_labels.npz   arr_0 .. arr_{n-1}

Decisions:

* ``scene_ids(split)`` raises :class:`DatasetError` when a scene of the split is not on
  disk (pass ``missing='skip'`` to get the present ones; :meth:`available_scene_ids`
  lists what is there).
* ``frame_ids(scene)`` are the frames whose ``rgb/NNNN.png`` exists (256 in the real
  dataset).
* ``depth`` divides by ``meta['factor_depth']`` when the frame's meta file exists, else by
  1000 (graspnetAPI's ``loadScenePointCloud`` hard-codes 1000; the real data has 1000).
* ``grasp_label(obj)`` is lazy: the .npz member headers are read (and checked) at once,
  the arrays on first access. An uncompressed (``np.savez``) member is memory-mapped at
  its offset inside the zip file, so nothing is read until it is used; a compressed
  (``np.savez_compressed``) member cannot be mapped and is decompressed on first access.
* ``scene_grasps`` is graspnetAPI's ``loadGrasp(format='6d')``: a label entry is kept
  when ``0 < mu <= fric_coef_thresh`` and the scene collision label is False;
  ``score = 1.1 - mu``. graspnetAPI does NOT use the grasp label's own ``collision``
  array there (it loads only points, offsets, scores); ``self_collision=True`` also
  drops those. Scene collision labels are matched to objects through
  ``object_id_list.txt`` (graspnetAPI uses the annotation XML order; both orders are
  the same in the real data).
* Every missing or malformed file raises :class:`DatasetError` naming the path and what
  was expected. Files that load but lie are refused too: ``camera_poses.npy`` must hold a
  pose for every frame of the scene (:meth:`GraspNetDataset.num_frames`), and a grasp
  label's ``points`` and ``scores`` (and the ``offsets`` a reader keeps,
  :func:`check_finite`) must be finite.
"""

from __future__ import annotations

import dataclasses
import functools
import os
import re
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path
from typing import Iterable

import cv2
import jax
import numpy as np
import scipy.io

from graspjax import label_grid
from graspjax.io import NPY_READS
from graspjax.geometry import quaternion_to_matrix, viewpoint_to_matrix
from graspjax.grasps import Grasps
from graspjax.label_grid import GRASP_HEIGHT, SPLITS
from graspjax.padding import padded_size

CAMERAS = ("kinect", "realsense")


class DatasetError(ValueError):
  """A dataset file is missing or malformed; the message names the path and the expectation."""


# --------------------------------------------------------------------------- lazy npz


@dataclasses.dataclass(frozen=True)
class _Member:
  name: str
  shape: tuple
  dtype: np.dtype
  fortran_order: bool
  data_offset: int | None  # byte offset of the array data in the zip file when stored


def _read_npy_header(fp, where: str):
  try:
    with NPY_READS:
      version = np.lib.format.read_magic(fp)
      if version == (1, 0):
        shape, fortran, dtype = np.lib.format.read_array_header_1_0(fp)
      else:
        shape, fortran, dtype = np.lib.format.read_array_header_2_0(fp)
  except Exception as e:  # noqa: BLE001
    raise DatasetError(f"{where}: not a valid .npy member ({e})") from e
  return tuple(shape), fortran, np.dtype(dtype)


class LazyNpz:
  """Random access to the arrays of an .npz file without reading them up front.

  ``LazyNpz(path)`` reads only the zip directory and each member's .npy header.
  ``load(name)`` returns a read-only ``np.memmap`` for uncompressed members and a
  decompressed array for compressed ones.

  Why not ``np.load(path, mmap_mode="r")``: numpy ignores ``mmap_mode`` for ``.npz``
  files (every member access reads and copies the whole array), and :mod:`zipfile` has
  no public API for a stored member's data offset, so the 30-byte local file header is
  read here.
  """

  def __init__(self, path):
    self.path = Path(path)
    if not self.path.is_file():
      raise DatasetError(f"{self.path}: file does not exist (expected an .npz archive)")
    self.members: dict[str, _Member] = {}
    try:
      with zipfile.ZipFile(self.path) as zf, open(self.path, "rb") as raw:
        for info in zf.infolist():
          if not info.filename.endswith(".npy"):
            continue
          name = info.filename[:-4]
          where = f"{self.path}[{name}]"
          offset = None
          if info.compress_type == zipfile.ZIP_STORED:
            raw.seek(info.header_offset)
            local = raw.read(30)
            if local[:4] != b"PK\x03\x04":
              raise DatasetError(f"{where}: corrupt zip local header")
            n_name = int.from_bytes(local[26:28], "little")
            n_extra = int.from_bytes(local[28:30], "little")
            raw.seek(info.header_offset + 30 + n_name + n_extra)
            shape, fortran, dtype = _read_npy_header(raw, where)
            offset = raw.tell()
          else:
            with zf.open(info) as f:
              shape, fortran, dtype = _read_npy_header(f, where)
          if dtype.hasobject:
            raise DatasetError(f"{where}: object arrays are not supported")
          self.members[name] = _Member(name, shape, dtype, fortran, offset)
    except (zipfile.BadZipFile, OSError) as e:
      raise DatasetError(f"{self.path}: not a readable .npz archive ({e})") from e

  def __contains__(self, name):
    return name in self.members

  def member(self, name) -> _Member:
    if name not in self.members:
      raise DatasetError(
        f"{self.path}: has no array {name!r} (it holds {sorted(self.members)})"
      )
    return self.members[name]

  def load(self, name) -> np.ndarray:
    m = self.member(name)
    if m.data_offset is not None:
      if int(np.prod(m.shape)) == 0:
        return np.zeros(m.shape, m.dtype)
      return np.memmap(self.path, dtype=m.dtype, mode="r", offset=m.data_offset,
                       shape=m.shape, order="F" if m.fortran_order else "C")
    with NPY_READS, np.load(self.path, allow_pickle=False) as z:
      return z[name]


def check_finite(values, path, field: str, what: str = "") -> None:
  """Raise :class:`DatasetError` naming ``path`` and ``field`` when ``values`` holds NaN/inf.

  Args:
    values: any float array (a memory map is read in full).
    path: the file the values come from (named in the message).
    field: the array's name in that file (``points``, ``scores``, ``offsets``, ...).
    what: optional words on which part was checked (e.g. ``"of the kept grasps"``).
  """
  arr = np.asarray(values)
  if arr.dtype.kind != "f":
    return
  bad = ~np.isfinite(arr)
  if bad.any():
    first = tuple(int(i) for i in np.argwhere(bad)[0])
    raise DatasetError(f"{path}: field {field!r} holds {int(bad.sum())} NaN/inf value(s)"
                       f"{' ' + what if what else ''} (first at index {first}); expected finite "
                       "numbers: the file is damaged, restore or regenerate it")


def _check_shape(where, name, m: _Member, ndim, tail=None, kind="f"):
  if len(m.shape) != ndim or (tail is not None and tuple(m.shape[-len(tail):]) != tuple(tail)):
    want = "(" + ", ".join(["N"] * (ndim - len(tail or ())) + [str(t) for t in tail or ()]) + ")"
    raise DatasetError(f"{where}: {name!r} has shape {m.shape}, expected {want}")
  if kind == "b" and m.dtype != np.bool_:
    raise DatasetError(f"{where}: {name!r} has dtype {m.dtype}, expected bool")
  if kind == "f" and m.dtype.kind not in "fiu":
    raise DatasetError(f"{where}: {name!r} has dtype {m.dtype}, expected a float array")


class GraspLabel:
  """The grasp label of one object, loaded lazily (see the module docstring).

  Attributes (numpy, loaded on first access, then kept):
    points: ``(Np, 3)`` float32 grasp points in the model frame, m.
    offsets: ``(Np, V, A, D, 3)`` float32 (in-plane angle rad, depth m, width m).
    scores: ``(Np, V, A, D)`` float32 minimum friction coefficient (``<= 0``: none).
    collision: ``(Np, V, A, D)`` bool, the gripper hits the object itself.

  Iterating yields ``(points, offsets, scores, collision)``; ``label['points']`` works.
  """

  FIELDS = ("points", "offsets", "scores", "collision")

  def __init__(self, path):
    self.path = Path(path)
    self._npz = LazyNpz(path)
    where = str(self.path)
    for name in self.FIELDS:
      self._npz.member(name)
    p = self._npz.member("points")
    o = self._npz.member("offsets")
    s = self._npz.member("scores")
    c = self._npz.member("collision")
    _check_shape(where, "points", p, 2, (3,))
    _check_shape(where, "offsets", o, 5, (3,))
    _check_shape(where, "scores", s, 4)
    _check_shape(where, "collision", c, 4, kind="b")
    if not (o.shape[:4] == s.shape == c.shape and s.shape[0] == p.shape[0]):
      raise DatasetError(
        f"{where}: inconsistent shapes points {p.shape}, offsets {o.shape}, scores {s.shape}, "
        f"collision {c.shape}; expected (Np,3), (Np,V,A,D,3), (Np,V,A,D), (Np,V,A,D)"
      )
    self.shape = s.shape  # (Np, V, A, D)
    self._cache: dict[str, np.ndarray] = {}

  def _get(self, name):
    if name not in self._cache:
      arr = self._npz.load(name)
      if name != "collision" and arr.dtype != np.float32:
        arr = arr.astype(np.float32)
      if name in ("points", "scores"):  # read whole by every user; offsets: see check_finite
        check_finite(arr, self.path, name)
      self._cache[name] = arr
    return self._cache[name]

  points = property(lambda self: self._get("points"))
  offsets = property(lambda self: self._get("offsets"))
  scores = property(lambda self: self._get("scores"))
  collision = property(lambda self: self._get("collision"))

  def __getitem__(self, name):
    if name not in self.FIELDS:
      raise KeyError(name)
    return self._get(name)

  def __iter__(self):
    return iter([self._get(n) for n in self.FIELDS])

  def __len__(self):
    return len(self.FIELDS)

  @property
  def is_memory_mapped(self) -> dict[str, bool]:
    """Which fields are memory-mapped (uncompressed members) rather than decompressed."""
    return {n: self._npz.member(n).data_offset is not None for n in self.FIELDS}


@dataclasses.dataclass(frozen=True)
class ModelPaths:
  """Files of one object model: ``ply`` (points/mesh), ``obj`` (mesh), ``sdf`` (SDFGen text)."""

  ply: Path
  obj: Path
  sdf: Path


# ---------------------------------------------------------------------------- helpers


def _resolve_split(split: str) -> range:
  split = label_grid.SPLIT_ALIASES.get(split, split)
  if split == "all":
    return range(0, 190)
  if split not in SPLITS:
    raise DatasetError(
      f"unknown split {split!r}: expected one of {sorted(SPLITS)} (or seen/similar/novel/all)"
    )
  return SPLITS[split]


def _load_npy(path: Path, shape_tail: tuple | None = None, ndim: int | None = None,
              what: str = "array") -> np.ndarray:
  if not path.is_file():
    raise DatasetError(f"{path}: file does not exist (expected {what})")
  try:
    with NPY_READS:
      arr = np.load(path, allow_pickle=False)
  except Exception as e:  # noqa: BLE001
    raise DatasetError(f"{path}: not a readable .npy file ({e}); expected {what}") from e
  if arr.dtype.kind not in "fiu":
    raise DatasetError(f"{path}: dtype {arr.dtype}, expected a float {what}")
  if (ndim is not None and arr.ndim != ndim) or (
    shape_tail is not None and arr.shape[arr.ndim - len(shape_tail):] != shape_tail
  ):
    raise DatasetError(f"{path}: shape {arr.shape}, expected {what}")
  if not np.all(np.isfinite(arr)):
    raise DatasetError(f"{path}: contains NaN/inf; expected a finite {what}")
  return arr


def _factor_depth(path: Path, value) -> float:
  """A meta file's ``factor_depth``, checked to be one positive finite number."""
  try:
    factor = np.asarray(value, dtype=np.float64).reshape(-1)
  except (TypeError, ValueError):
    factor = np.zeros(0)
  if factor.shape != (1,) or not np.isfinite(factor[0]) or factor[0] <= 0:
    raise DatasetError(f"{path}: 'factor_depth' is {value!r}, expected one positive number")
  return float(factor[0])


def _imread(path: Path, what: str) -> np.ndarray:
  if not path.is_file():
    raise DatasetError(f"{path}: file does not exist (expected {what})")
  img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
  if img is None:
    raise DatasetError(f"{path}: not a readable image (expected {what})")
  return img


# ---------------------------------------------------------------------------- dataset


def frame_subset(frames, count: int = 0, stride: int = 1) -> list[int]:
  """The frames ``0, stride, ..., (count - 1) * stride`` that ``frames`` holds (sorted).

  ``count=0`` keeps every frame. ``stride > 1`` spreads a small scored subset over all
  camera poses of a scene instead of the first ``count`` (neighbouring, similar) views.
  """
  if count < 0 or stride < 1:
    raise ValueError(f"frame_subset: expected count >= 0 and stride >= 1, got count={count}, "
                     f"stride={stride}")
  frames = sorted(int(f) for f in frames)
  if not count:
    return frames
  wanted = set(range(0, count * stride, stride))
  return [f for f in frames if f in wanted]


def split_scene_ids(root, split: str) -> list[int]:
  """Scene ids of ``split`` (also ``seen``/``similar``/``novel``) present under ``root``.

  Looks only at ``root/scenes/scene_XXXX`` directories (any camera).
  """
  wanted = set(_resolve_split(split))
  present = _scene_dirs(Path(root))
  return sorted(s for s in present if s in wanted)


def _scene_dirs(root: Path) -> list[int]:
  d = root / "scenes"
  if not d.is_dir():
    return []
  out = []
  for p in d.iterdir():
    m = re.fullmatch(r"scene_(\d{4})", p.name)
    if m and p.is_dir():
      out.append(int(m.group(1)))
  return sorted(out)


class GraspNetDataset:
  """Reader of a GraspNet-1Billion-layout dataset for one camera.

  Args:
    root: dataset root (holds ``scenes/``, ``models/``, ``grasp_label/``,
      ``collision_label/``).
    camera: camera directory name, ``'kinect'`` or ``'realsense'``.
    label_cache_size: how many objects' :class:`GraspLabel` to keep open.
  """

  def __init__(self, root, camera: str = "kinect", label_cache_size: int = 32):
    self.root = Path(root)
    if camera not in CAMERAS:
      raise DatasetError(f"camera {camera!r}: expected one of {CAMERAS}")
    self.camera = camera
    if not (self.root / "scenes").is_dir():
      raise DatasetError(f"{self.root / 'scenes'}: directory does not exist "
                         "(expected a GraspNet-1Billion root holding scenes/)")
    self.label_cache_size = label_cache_size
    self._make_cache()

  def _make_cache(self):
    self.grasp_label = functools.lru_cache(maxsize=self.label_cache_size)(self._grasp_label)
    self.grasp_label.__doc__ = self._grasp_label.__doc__
    self._collision_cache = functools.lru_cache(maxsize=2)(self._load_collision_labels)
    self._camK_cache = functools.lru_cache(maxsize=16)(self._load_camK)

  # Picklable (e.g. for grain worker processes): the label cache stays behind.
  def __getstate__(self):
    state = dict(self.__dict__)
    state.pop("grasp_label", None)
    state.pop("_collision_cache", None)
    state.pop("_camK_cache", None)
    return state

  def __setstate__(self, state):
    self.__dict__.update(state)
    self._make_cache()

  def __repr__(self):
    return f"GraspNetDataset(root={str(self.root)!r}, camera={self.camera!r})"

  # ----------------------------------------------------------------------- paths

  def scene_dir(self, scene: int) -> Path:
    return self.root / "scenes" / f"scene_{int(scene):04d}"

  def camera_dir(self, scene: int) -> Path:
    return self.scene_dir(scene) / self.camera

  def frame_path(self, scene: int, kind: str, frame: int) -> Path:
    """Path of ``kind`` in rgb/depth/label (.png), meta (.mat), annotations (.xml), rect (.npy)."""
    ext = {"rgb": "png", "depth": "png", "label": "png", "meta": "mat", "annotations": "xml",
           "rect": "npy"}[kind]
    return self.camera_dir(scene) / kind / f"{int(frame):04d}.{ext}"

  # ---------------------------------------------------------------- scene lists

  def available_scene_ids(self) -> list[int]:
    """Scenes present on disk for this camera (``scenes/scene_XXXX/<camera>/`` exists)."""
    return [s for s in _scene_dirs(self.root) if self.camera_dir(s).is_dir()]

  def scene_ids(self, split: str | Iterable[int], missing: str = "error") -> list[int]:
    """Scene ids of a split name (see :data:`SPLITS`) or an explicit list.

    Args:
      split: split name or iterable of ints.
      missing: ``'error'`` (default) raises :class:`DatasetError` naming the missing
        scenes; ``'skip'`` returns only the scenes present.
    """
    if missing not in ("error", "skip"):
      raise ValueError(f"missing must be 'error' or 'skip', got {missing!r}")
    ids = list(_resolve_split(split)) if isinstance(split, str) else [int(s) for s in split]
    present = set(self.available_scene_ids())
    absent = [s for s in ids if s not in present]
    if absent and missing == "error":
      shown = ", ".join(f"scene_{s:04d}" for s in absent[:5])
      more = f" and {len(absent) - 5} more" if len(absent) > 5 else ""
      raise DatasetError(
        f"{self.root / 'scenes'}: {len(absent)} requested scene(s) missing for camera "
        f"{self.camera!r}: {shown}{more}; present: {len(present)} scene(s) "
        f"(see available_scene_ids(), or pass missing='skip')"
      )
    return [s for s in ids if s in present]

  def num_frames(self, scene: int) -> int:
    """How many frames the scene claims: 1 + the largest frame id among its ``rgb/``,
    ``depth/``, ``label/`` and ``meta/`` files and ``annotations/`` (0 when none). A
    frame of lower id whose files are missing still counts (it is missing, not absent)."""
    top = -1
    for kind in ("rgb", "depth", "label", "meta", "annotations"):
      d = self.camera_dir(scene) / kind
      if not d.is_dir():
        continue
      with os.scandir(d) as it:
        for entry in it:
          stem, _, _ = entry.name.partition(".")
          if len(stem) == 4 and stem.isdigit():
            top = max(top, int(stem))
    return top + 1

  def frame_ids(self, scene: int) -> list[int]:
    """Frames of a scene: those with an ``rgb/NNNN.png`` (sorted)."""
    d = self.camera_dir(scene) / "rgb"
    if not d.is_dir():
      raise DatasetError(f"{d}: directory does not exist (expected rgb/NNNN.png frames)")
    return sorted(int(p.stem) for p in d.glob("*.png") if re.fullmatch(r"\d{4}", p.stem))

  # --------------------------------------------------------------------- images

  def rgb(self, scene: int, frame: int) -> np.ndarray:
    """Colour image, uint8 ``(H, W, 3)`` in RGB order."""
    path = self.frame_path(scene, "rgb", frame)
    img = _imread(path, "a uint8 RGB PNG")
    if img.dtype != np.uint8 or img.ndim != 3 or img.shape[2] != 3:
      raise DatasetError(f"{path}: got {img.dtype} image of shape {img.shape}, "
                         "expected a uint8 3-channel (H, W, 3) PNG")
    return cv2.cvtColor(img, cv2.COLOR_BGR2RGB)  # img[..., ::-1] without numpy's slow copy

  def depth_raw(self, scene: int, frame: int) -> np.ndarray:
    """Depth PNG as stored, uint16 ``(H, W)`` (millimetres in the real data)."""
    path = self.frame_path(scene, "depth", frame)
    img = _imread(path, "a uint16 depth PNG")
    if img.dtype != np.uint16 or img.ndim != 2:
      raise DatasetError(f"{path}: got {img.dtype} image of shape {img.shape}, "
                         "expected a single-channel uint16 depth PNG (millimetres)")
    return img

  def depth_factor(self, scene: int, frame: int) -> float:
    """``meta['factor_depth']`` when the frame's meta file exists, else 1000 (only that
    variable is read: the depth reader needs no more of the file)."""
    path = self.frame_path(scene, "meta", frame)
    if not path.is_file():
      return 1000.0
    try:
      raw = scipy.io.loadmat(str(path), variable_names=["factor_depth"])
    except Exception as e:  # noqa: BLE001
      raise DatasetError(f"{path}: not a readable .mat file ({e})") from e
    if "factor_depth" not in raw:
      raise DatasetError(f"{path}: missing variable 'factor_depth' "
                         "(expected poses, cls_indexes, intrinsic_matrix, factor_depth)")
    return _factor_depth(path, raw["factor_depth"])

  def depth(self, scene: int, frame: int) -> np.ndarray:
    """Depth in metres, float32 ``(H, W)``; 0 marks invalid pixels."""
    raw = self.depth_raw(scene, frame)
    depth = raw.astype(np.float32)
    depth /= np.float32(self.depth_factor(scene, frame))  # in place: the same float32 division
    return depth

  def label(self, scene: int, frame: int) -> np.ndarray:
    """Segmentation, uint8 ``(H, W)``: 0 background, ``k + 1`` = model ``k``."""
    path = self.frame_path(scene, "label", frame)
    img = _imread(path, "a single-channel uint8 label PNG")
    if img.ndim != 2 or img.dtype not in (np.uint8, np.uint16):
      raise DatasetError(f"{path}: got {img.dtype} image of shape {img.shape}, "
                         "expected a single-channel uint8 label PNG")
    if img.dtype == np.uint16:
      if img.max(initial=0) > 255:
        raise DatasetError(f"{path}: label values up to {img.max()}, expected <= 255")
      img = img.astype(np.uint8)
    return img

  def meta(self, scene: int, frame: int) -> dict:
    """The frame's .mat file, checked and normalised.

    Returns a dict with ``poses`` float32 ``(3, 4, N)`` object->camera,
    ``cls_indexes`` int32 ``(N,)`` (1-based model ids), ``intrinsic_matrix`` float32
    ``(3, 3)``, ``factor_depth`` float, plus any other variables as stored.
    """
    path = self.frame_path(scene, "meta", frame)
    if not path.is_file():
      raise DatasetError(f"{path}: file does not exist (expected a .mat meta file)")
    try:
      raw = scipy.io.loadmat(str(path))
    except Exception as e:  # noqa: BLE001
      raise DatasetError(f"{path}: not a readable .mat file ({e})") from e
    out = {k: v for k, v in raw.items() if not k.startswith("__")}
    for key in ("poses", "cls_indexes", "intrinsic_matrix", "factor_depth"):
      if key not in out:
        raise DatasetError(f"{path}: missing variable {key!r} "
                           "(expected poses, cls_indexes, intrinsic_matrix, factor_depth)")
    cls = np.asarray(out["cls_indexes"]).reshape(-1)
    poses = np.asarray(out["poses"], dtype=np.float32)
    if poses.ndim == 2 and poses.shape == (3, 4):
      poses = poses[..., None]
    if poses.shape != (3, 4, cls.shape[0]):
      raise DatasetError(f"{path}: 'poses' has shape {poses.shape}, expected (3, 4, "
                         f"{cls.shape[0]}) to match cls_indexes")
    k = np.asarray(out["intrinsic_matrix"], dtype=np.float32)
    if k.shape != (3, 3):
      raise DatasetError(f"{path}: 'intrinsic_matrix' has shape {k.shape}, expected (3, 3)")
    factor = _factor_depth(path, out["factor_depth"])
    if not (np.all(np.isfinite(poses)) and np.all(np.isfinite(k))):
      raise DatasetError(f"{path}: 'poses' or 'intrinsic_matrix' contains NaN/inf")
    out.update(poses=poses, cls_indexes=cls.astype(np.int32), intrinsic_matrix=k,
               factor_depth=factor)
    return out

  # -------------------------------------------------------------------- poses

  def object_poses(self, scene: int, frame: int) -> tuple[np.ndarray, np.ndarray]:
    """Objects of a frame from its annotation XML.

    Returns: ``(object_ids int32 (N,), poses float32 (N, 4, 4))``, pose = model frame ->
    this frame's camera frame (the XML's ``pos_in_world`` / ``ori_in_world``, quaternion
    ``w x y z``), in XML order.
    """
    path = self.frame_path(scene, "annotations", frame)
    if not path.is_file():
      raise DatasetError(f"{path}: file does not exist (expected an annotation XML)")
    try:
      top = ET.parse(path).getroot()
    except ET.ParseError as e:
      raise DatasetError(f"{path}: not valid XML ({e})") from e
    ids, quats, trans = [], [], []
    for i, obj in enumerate(top.findall("obj")):
      def field(tag, n, obj=obj, i=i):
        el = obj.find(tag)
        try:
          vals = [float(v) for v in el.text.split()]
          if len(vals) != n or not np.all(np.isfinite(vals)):
            raise ValueError
        except (AttributeError, ValueError):
          raise DatasetError(
            f"{path}: <obj> #{i}: <{tag}> missing or malformed, expected {n} finite number(s)"
          ) from None
        return vals
      ids.append(int(field("obj_id", 1)[0]))
      trans.append(field("pos_in_world", 3))
      q = field("ori_in_world", 4)
      if np.linalg.norm(q) < 1e-6:
        raise DatasetError(f"{path}: <obj> #{i}: <ori_in_world> is a zero quaternion")
      quats.append(q)
    n = len(ids)
    poses = np.tile(np.eye(4, dtype=np.float32), (n, 1, 1))
    if n:
      poses[:, :3, :3] = np.asarray(quaternion_to_matrix(np.asarray(quats, np.float32)))
      poses[:, :3, 3] = np.asarray(trans, np.float32)
    return np.asarray(ids, np.int32), poses

  def camK(self, scene: int) -> np.ndarray:
    """Intrinsics ``camK.npy``, float32 ``(3, 3)`` (a fresh copy; the file is read once per
    scene)."""
    return self._camK_cache(int(scene)).copy()

  def _load_camK(self, scene: int) -> np.ndarray:
    return _load_npy(self.camera_dir(scene) / "camK.npy", (3, 3), 2, "a (3, 3) matrix").astype(
      np.float32)

  def camera_poses(self, scene: int) -> np.ndarray:
    """``camera_poses.npy``: camera of frame i in frame-0 camera coords, float32 ``(F, 4, 4)``.

    Raises :class:`DatasetError` naming the file, the frames it should cover and the poses
    it holds when ``F`` is smaller than :meth:`num_frames` (a pose for every frame; more
    poses than frame files is a scene of which only some frames were copied).
    """
    path = self.camera_dir(scene) / "camera_poses.npy"
    poses = _load_npy(path, (4, 4), 3, "(256, 4, 4) camera poses").astype(np.float32)
    frames = self.num_frames(scene)
    if poses.shape[0] < frames:
      raise DatasetError(f"{path}: holds {poses.shape[0]} camera poses, expected {frames} (one per "
                         f"frame: the scene's frame files go up to {frames - 1:04d}); the file "
                         "does not belong to this scene or is truncated")
    return poses

  def cam0_wrt_table(self, scene: int) -> np.ndarray:
    """``cam0_wrt_table.npy``: frame-0 camera in the table frame, float32 ``(4, 4)``."""
    return _load_npy(self.camera_dir(scene) / "cam0_wrt_table.npy", (4, 4), 2,
                     "a (4, 4) transform").astype(np.float32)

  def object_ids(self, scene: int) -> np.ndarray:
    """``object_id_list.txt``: 0-based model ids, int32 ``(N,)`` (collision label order)."""
    path = self.scene_dir(scene) / "object_id_list.txt"
    if not path.is_file():
      raise DatasetError(f"{path}: file does not exist (expected one model id per line)")
    ids = []
    for k, line in enumerate(path.read_text().splitlines()):
      if not line.strip():
        continue
      try:
        ids.append(int(line.strip()))
      except ValueError:
        raise DatasetError(f"{path}: line {k + 1} is {line!r}, expected an integer id") from None
    return np.asarray(ids, np.int32)

  # ------------------------------------------------------------------- labels

  def _grasp_label(self, obj_id: int) -> GraspLabel:
    """``grasp_label/XXX_labels.npz`` of model ``obj_id`` as a lazy :class:`GraspLabel`
    (cached per object, ``label_cache_size`` of them)."""
    return GraspLabel(self.root / "grasp_label" / f"{int(obj_id):03d}_labels.npz")

  def collision_labels(self, scene: int) -> list[np.ndarray]:
    """Scene collision labels, one bool ``(Np_i, V, A, D)`` array per object in
    ``object_id_list`` order (memory-mapped when stored uncompressed; the arrays of the
    last two scenes are cached, treat them as read-only)."""
    return list(self._collision_cache(int(scene)))

  def _load_collision_labels(self, scene: int) -> list[np.ndarray]:
    path = self.root / "collision_label" / f"scene_{int(scene):04d}" / "collision_labels.npz"
    npz = LazyNpz(path)
    n = len(self.object_ids(scene))
    names = [f"arr_{i}" for i in range(n)]
    if set(npz.members) != set(names):
      raise DatasetError(f"{path}: holds {sorted(npz.members)}, expected arr_0..arr_{n - 1} "
                         f"(one per object of object_id_list.txt)")
    out = []
    for name in names:
      _check_shape(str(path), name, npz.member(name), 4, kind="b")
      out.append(npz.load(name))
    return out

  def model_paths(self, obj_id: int) -> ModelPaths:
    """Paths of ``models/XXX/{nontextured.ply, textured.obj, textured.sdf}`` (must exist)."""
    d = self.root / "models" / f"{int(obj_id):03d}"
    paths = ModelPaths(d / "nontextured.ply", d / "textured.obj", d / "textured.sdf")
    for p in (paths.ply, paths.obj, paths.sdf):
      if not p.is_file():
        raise DatasetError(f"{p}: file does not exist (model {int(obj_id):03d} needs "
                           "nontextured.ply, textured.obj and textured.sdf)")
    return paths

  # ---------------------------------------------------------------- grasps

  def scene_grasps(self, scene: int, frame: int, fric_coef_thresh: float = 0.4,
                   self_collision: bool = False, size: int | None = None):
    """Ground-truth grasps of a frame in its camera frame (graspnetAPI ``loadGrasp`` 6d).

    Keeps label entries with ``0 < mu <= fric_coef_thresh`` and no scene collision
    (and, with ``self_collision=True``, no self collision); score ``1.1 - mu``, width and
    depth from the offsets, height 0.02, rotation ``R_pose @ R(-views[v], angle)``,
    translation ``pose @ point``; rows ordered by object (XML order), then point, view,
    angle, depth, like graspnetAPI.

    Returns: :class:`graspjax.grasps.Grasps` (padded to ``size`` when given).
    """
    ids, poses = self.object_poses(scene, frame)
    order = {int(o): i for i, o in enumerate(self.object_ids(scene))}
    collisions = self.collision_labels(scene)
    rows = []
    for obj, pose in zip(ids, poses):
      if int(obj) not in order:
        raise DatasetError(f"{self.frame_path(scene, 'annotations', frame)}: object {obj} is "
                           f"not in {self.scene_dir(scene) / 'object_id_list.txt'}")
      lab = self.grasp_label(int(obj))
      coll = collisions[order[int(obj)]]
      if coll.shape != lab.shape:
        raise DatasetError(
          f"collision label arr_{order[int(obj)]} of scene {scene:04d} has shape {coll.shape}, "
          f"expected {lab.shape} like {lab.path}")
      mu = np.asarray(lab.scores)
      keep = (mu <= fric_coef_thresh) & (mu > 0) & ~np.asarray(coll)
      if self_collision:
        keep &= ~np.asarray(lab.collision)
      p_idx, v_idx = np.nonzero(keep)[:2]
      off = np.asarray(lab.offsets)[keep]
      check_finite(off, lab.path, "offsets", "at the kept grasps")
      rows.append(_label_rows(lab.points[p_idx], v_idx, off, mu[keep], pose, int(obj),
                              lab.shape[1]))
    arr = np.concatenate(rows) if rows else np.zeros((0, 17), np.float32)
    return Grasps.from_array(arr, size=size, where=f"scene {scene:04d} frame {frame:04d}")

  # ------------------------------------------------------------ point cloud

  def workspace(self, scene: int, frame: int) -> tuple[int, int, int, int]:
    """graspnetAPI's ``loadWorkSpace``: bounding box ``(x1, y1, x2, y2)`` of the label mask."""
    mask = self.label(scene, frame)
    maskx = np.any(mask, axis=0)
    masky = np.any(mask, axis=1)
    x1 = int(np.argmax(maskx))
    y1 = int(np.argmax(masky))
    x2 = len(maskx) - int(np.argmax(maskx[::-1]))
    y2 = len(masky) - int(np.argmax(masky[::-1]))
    return x1, y1, x2, y2

  def scene_point_cloud(self, scene: int, frame: int, align: bool = False,
                        use_workspace: bool = False, use_mask: bool = True,
                        use_inpainting: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """graspnetAPI's ``loadScenePointCloud(..., format='numpy')`` with the same defaults.

    Points from the depth image and ``camK.npy`` (pixel centres at integer
    coordinates). ``align``: into the table frame (``cam0_wrt_table @ camera_poses[f]``);
    ``use_workspace``: crop to the label mask's bounding box; ``use_mask``: drop
    pixels with depth 0 (else all pixels, row-major); ``use_inpainting``: depths below
    200 raw units are zeroed and filled by ``cv2.inpaint`` (Navier-Stokes, radius 5).

    Returns: ``(points float32 (M, 3) m, colors float32 (M, 3) in [0, 1] RGB)``.
    """
    colors = self.rgb(scene, frame).astype(np.float32) / 255.0
    depths = self.depth_raw(scene, frame)
    if use_inpainting:
      depths = depths.copy()
      depths[depths < 200] = 0
      inpainting_mask = (np.abs(depths) < 10).astype(np.uint8)
      depths = cv2.inpaint(depths, inpainting_mask, 5, cv2.INPAINT_NS)
    k = self.camK(scene).astype(np.float64)
    fx, fy, cx, cy = k[0, 0], k[1, 1], k[0, 2], k[1, 2]
    s = self.depth_factor(scene, frame)
    xmap, ymap = np.meshgrid(np.arange(colors.shape[1]), np.arange(colors.shape[0]))
    z = depths / s
    x = (xmap - cx) / fx * z
    y = (ymap - cy) / fy * z
    if use_workspace:
      x1, y1, x2, y2 = self.workspace(scene, frame)
      x, y, z, colors = x[y1:y2, x1:x2], y[y1:y2, x1:x2], z[y1:y2, x1:x2], colors[y1:y2, x1:x2]
    points = np.stack([x, y, z], axis=-1)
    if use_mask:
      mask = z > 0
      points, colors = points[mask], colors[mask]
    else:
      points, colors = points.reshape(-1, 3), colors.reshape(-1, 3)
    if align:
      pose = self.cam0_wrt_table(scene).astype(np.float64) @ self.camera_poses(scene)[frame]
      points = points @ pose[:3, :3].T + pose[:3, 3]
    return points.astype(np.float32), colors.astype(np.float32)


# ------------------------------------------------------------------- label -> grasps


@functools.cache
def _rotations_fn():
  return jax.jit(viewpoint_to_matrix)


def _label_rows(points, v_idx, offsets, mu, pose, obj_id, num_views) -> np.ndarray:
  """(K, 17) float32 scene grasps of kept label entries of one object.

  Args:
    points: ``(K, 3)`` grasp points (model frame); v_idx: ``(K,)`` view indices;
    offsets: ``(K, 3)`` (angle, depth, width); mu: ``(K,)``; pose: ``(4, 4)`` model ->
    camera; num_views: V of the label's view lattice.
  """
  k = len(mu)
  if k == 0:
    return np.zeros((0, 17), np.float32)
  views = label_grid.views(num_views)[v_idx]
  n = padded_size(k, minimum=256)  # pad to a few static sizes so the jitted rotation compiles rarely
  approach = np.zeros((n, 3), np.float32)
  approach[:, 0] = 1.0
  approach[:k] = -views
  angle = np.zeros((n,), np.float32)
  angle[:k] = offsets[:, 0]
  rot = np.asarray(_rotations_fn()(approach, angle))[:k]
  pose = np.asarray(pose, np.float32)
  rot = np.einsum("ij,kjl->kil", pose[:3, :3], rot)
  t = np.asarray(points, np.float32) @ pose[:3, :3].T + pose[:3, 3]
  return Grasps(
    score=np.float32(1.1) - mu, width=offsets[:, 2], height=np.full(k, GRASP_HEIGHT),
    depth=offsets[:, 1], rotation=rot, translation=t, object_id=np.full(k, obj_id, np.int32),
    mask=np.ones(k, bool),
  ).to_array()
