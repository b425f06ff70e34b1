"""Ground-truth Angle-View Heatmaps (AVH), rasterised on the fly from grasp tables.

A scene's ground-truth grasps live once, in the frame-0 camera frame, in a padded
:class:`GraspTable` (struct of arrays + validity mask; built by
``graspjax.data.tables``). For one image the rasteriser

1. moves every grasp into that image's camera: ``camera_pose`` is the camera of the
   frame in frame-0 camera coordinates (GraspNet's ``camera_poses.npy[frame]``), so a
   frame-0 point ``p0`` is ``inv(camera_pose) @ p0`` in the frame's camera;
2. keeps a grasp only if it is valid (``mask``), its friction coefficient satisfies
   ``0 < mu <= config.friction_threshold``, its grasp point is in front of the camera
   (``z > 0``), and its approach faces away from the camera: ``a_z > config.min_approach_z``
   with ``a`` the unit approach vector in the frame's camera (default 0: any approach
   with a component pointing from the camera into the scene; the AVN views cover
   exactly that hemisphere);
3. optionally (``config.visibility``) drops grasps that are hidden in this image: the
   grasp point lies behind the observed depth ``d`` at its pixel by more than
   ``config.visibility_tolerance`` (``z > d + tol``); pixels with no depth (``d == 0``)
   keep their grasps;
4. picks the nearest AVN view by approach and the nearest angle by closing axis modulo
   pi (``geometry.nearest_view`` / ``geometry.nearest_angle``), class
   ``c = view * A + angle``. Tables built from grasp labels carry their orientation set
   (every row is one of the label grid's 300 views x 12 angles turned by its object's
   pose): steps 1 (rotation), 2 (approach test) and 4 run once per orientation
   (``U <= objects x 3,600``) and are gathered per row, which makes the per-row work
   O(1) in the number of views (same bits as the per-row path, which tables without
   an orientation set take);
5. projects the grasp point with ``K`` (the intrinsics of the image the network sees,
   after any crop/resize) to its cell (``geometry.project`` + ``geometry.pixel_to_cell``);
   points outside the image fall outside the grid and are dropped;
6. scatters ``value`` into the flat ``(G_H * G_W * V * A)`` heatmap with
   ``.at[].max(mode='drop')``; invalid grasps are sent to an out-of-range sentinel.

Values: ``'binary'`` gives 1 for every positive entry; ``'friction'`` gives
``clip(1.1 - mu, 0.1, 1.0)`` (GraspNet's score ``1.1 - mu``, so mu = 0.1 -> 1.0), the
maximum over the grasps that land in the entry (i.e. the best grasp's score).
Everything else is 0.

All functions are pure and jit/vmap-safe; :func:`rasterize_avh` is jitted with the
image size and config static, and :func:`rasterize_avh_batch` vmaps it over a batch.
:func:`rasterize_avh_numpy` is a vectorised numpy twin for host-side (input pipeline)
rasterisation; the slow loop oracle lives in the tests.
"""

from __future__ import annotations

import dataclasses
import functools
from typing import Literal

import jax
import jax.numpy as jnp
import numpy as np

from graspjax import geometry as geo


@dataclasses.dataclass(frozen=True)
class LabelConfig:
  """How ground-truth AVHs are made (every field is an ablation knob).

  Attributes:
    num_views: V, AVN views on the camera-facing hemisphere (paper: 60).
    num_angles: A, in-plane angles in [0, pi) (paper: 6).
    grid: ``(G_H, G_W)`` AVH grid (paper: 72 x 96 for a 288 x 384 input).
    friction_threshold: keep grasps with ``0 < mu <= friction_threshold``.
    min_approach_z: keep grasps whose unit approach vector in the image's camera has
      ``a_z > min_approach_z`` (0: faces away from the camera).
    visibility: drop grasps hidden behind the observed depth (needs a depth map).
    visibility_tolerance: metres a grasp point may lie behind the observed depth.
    value: ``'binary'`` or ``'friction'`` (``clip(1.1 - mu, 0.1, 1)``).
  """

  num_views: int = 60
  num_angles: int = 6
  grid: tuple[int, int] = (72, 96)
  friction_threshold: float = 0.4
  min_approach_z: float = 0.0
  visibility: bool = True
  visibility_tolerance: float = 0.02
  value: Literal["binary", "friction"] = "binary"

  @property
  def num_classes(self) -> int:
    return self.num_views * self.num_angles

  def __post_init__(self):
    if self.num_views < 1 or self.num_angles < 1:
      raise ValueError(f"LabelConfig: num_views and num_angles must be >= 1, got {self.num_views}, {self.num_angles}")
    if len(self.grid) != 2 or min(self.grid) < 1:
      raise ValueError(f"LabelConfig.grid: expected (G_H, G_W) >= 1, got {self.grid}")
    if self.value not in ("binary", "friction"):
      raise ValueError(f"LabelConfig.value: expected 'binary' or 'friction', got {self.value!r}")
    if not self.friction_threshold > 0:
      raise ValueError(f"LabelConfig.friction_threshold: expected > 0 (grasps with "
                       f"0 < mu <= threshold are labels), got {self.friction_threshold}")


ORIENTATION_FIELDS = ("orientation", "orientation_approach", "orientation_closing")

RASTERISER_DROPPED_FIELDS = ("approach", "closing", "width", "depth", "object_index")
"""The per-row fields a rasteriser table (:meth:`GraspTable.for_rasteriser`) leaves out: with
an orientation set the rasteriser reads only ``point``, ``friction``, ``mask`` and the set."""

ROW_FIELD_BYTES = {"point": 12, "approach": 12, "closing": 12, "friction": 4, "width": 4,
                   "depth": 4, "object_index": 4, "mask": 1, "orientation": 4}
"""Bytes per row of each per-row field of a full table (``orientation`` int32)."""

ORIENTATION_ENTRY_BYTES = 24
"""Bytes per entry of an orientation set (``orientation_approach`` + ``orientation_closing``,
2 x 3 float32)."""


def orientation_index_dtype(num_orientations: int) -> np.dtype:
  """The dtype of a rasteriser table's ``orientation`` column for a set of ``U`` entries:
  uint16 when every index fits (``U <= 65536``, e.g. GraspNet's bound of 10 objects x 300
  views x 12 angles = 36,000), else int32."""
  return np.dtype(np.uint16) if num_orientations <= 1 << 16 else np.dtype(np.int32)


def table_row_bytes(num_orientations: int, rasteriser: bool = False) -> int:
  """Bytes per row of a table with an orientation set of ``num_orientations`` entries (0:
  none): the full layout (53 B, 57 B with a set) or, with ``rasteriser``, the layout of
  :meth:`GraspTable.for_rasteriser` (point, friction, mask and the orientation index: 19 B
  with a uint16 index). A rasteriser table needs a set."""
  if rasteriser:
    if num_orientations < 1:
      raise ValueError("table_row_bytes: a rasteriser table needs an orientation set, got "
                       f"num_orientations={num_orientations}")
    kept = [n for n in ROW_FIELD_BYTES if n not in RASTERISER_DROPPED_FIELDS and n != "orientation"]
    index = orientation_index_dtype(num_orientations).itemsize
    return sum(ROW_FIELD_BYTES[n] for n in kept) + index
  names = [n for n in ROW_FIELD_BYTES if n != "orientation" or num_orientations > 0]
  return sum(ROW_FIELD_BYTES[n] for n in names)


@functools.partial(
  jax.tree_util.register_dataclass,
  data_fields=["point", "approach", "closing", "friction", "width", "depth", "object_index", "mask",
               *ORIENTATION_FIELDS],
  meta_fields=[],
)
@dataclasses.dataclass(frozen=True)
class GraspTable:
  """A scene's ground-truth grasps, padded to a static size ``M`` (leading ``...`` batch).

  Attributes (frame-0 camera frame, metres):
    point: float32 ``(..., M, 3)`` grasp points ``t``.
    approach: float32 ``(..., M, 3)`` unit approach vectors (column 0 of R).
    closing: float32 ``(..., M, 3)`` unit closing axes (column 1 of R).
    friction: float32 ``(..., M)`` minimum friction coefficient mu (lower is better).
    width: float32 ``(..., M)`` gripper opening, metres.
    depth: float32 ``(..., M)`` gripper depth, metres.
    object_index: int32 ``(..., M)`` index of the object in the scene's object list.
    mask: bool ``(..., M)`` True for real rows, False for padding.

  A rasteriser table (:meth:`for_rasteriser`; the device table store of
  ``graspjax.data.pipeline.load_table_store``) has an orientation set and None for
  ``approach``, ``closing``, ``width``, ``depth`` and ``object_index``
  (:data:`RASTERISER_DROPPED_FIELDS`): the rasteriser reads only ``point``, ``friction``,
  ``mask`` and the set, and its ``orientation`` column may be uint16
  (:func:`orientation_index_dtype`).

  Optional orientation set (all three or none; ``None`` for tables whose rows are not on
  a shared set of rotations, e.g. random test tables). Tables built from grasp labels
  (``graspjax.data.tables.expand_table``) have one: every row's rotation is one of the
  label grid's 300 views x 12 angles turned by its object's pose, so the class of a row
  in any image depends only on its (object, label view, label angle). The rasteriser
  then classifies the ``U`` orientations once per image and gathers per row
  (:func:`grasp_classes_and_cells`), bit for bit what the per-row path gives because
  ``approach`` / ``closing`` are exactly these rows of the set:

    orientation: int32 ``(..., M)`` row -> index into the set (``approach[i] ==
      orientation_approach[orientation[i]]``, same for closing; padding rows: 0); uint16
      in a rasteriser table whose set has at most 65,536 entries.
    orientation_approach: float32 ``(..., U, 3)`` unit approach of each orientation.
    orientation_closing: float32 ``(..., U, 3)`` unit closing axis of each orientation.
  """

  point: jax.Array
  approach: jax.Array | None
  closing: jax.Array | None
  friction: jax.Array
  width: jax.Array | None
  depth: jax.Array | None
  object_index: jax.Array | None
  mask: jax.Array
  orientation: jax.Array | None = None
  orientation_approach: jax.Array | None = None
  orientation_closing: jax.Array | None = None

  @property
  def size(self) -> int:
    return self.mask.shape[-1]

  @property
  def has_orientations(self) -> bool:
    """True when the table carries an orientation set (the rasteriser's fast path)."""
    present = [getattr(self, n) is not None for n in ORIENTATION_FIELDS]
    if any(present) and not all(present):
      raise ValueError(f"GraspTable: fields {ORIENTATION_FIELDS} must be all set or all None, got "
                       f"{dict(zip(ORIENTATION_FIELDS, present))}")
    return all(present)

  @property
  def is_rasteriser_table(self) -> bool:
    """True for a table made by :meth:`for_rasteriser` (the dropped per-row fields are None)."""
    dropped = [getattr(self, n) is None for n in RASTERISER_DROPPED_FIELDS]
    if any(dropped) and not all(dropped):
      raise ValueError(f"GraspTable: fields {RASTERISER_DROPPED_FIELDS} must be all set (a full "
                       f"table) or all None (a rasteriser table), got "
                       f"{dict(zip(RASTERISER_DROPPED_FIELDS, (not d for d in dropped)))}")
    return all(dropped)

  @property
  def num_orientations(self) -> int:
    """``U``, the size of the orientation set (0 without one)."""
    return self.orientation_approach.shape[-2] if self.has_orientations else 0

  @staticmethod
  def field_names() -> tuple[str, ...]:
    """The per-row fields (leading axis ``M``) of a full table."""
    return ("point", "approach", "closing", "friction", "width", "depth", "object_index", "mask")

  def present_field_names(self) -> tuple[str, ...]:
    """:meth:`field_names` (less :data:`RASTERISER_DROPPED_FIELDS` in a rasteriser table)
    plus the orientation fields when the table has them."""
    names = self.field_names()
    if self.is_rasteriser_table:
      names = tuple(n for n in names if n not in RASTERISER_DROPPED_FIELDS)
    return names + (ORIENTATION_FIELDS if self.has_orientations else ())

  def to_batch(self, prefix: str = "table_") -> dict:
    """Fields as a dict ``{prefix + name: array}`` (the input-pipeline batch layout)."""
    return {prefix + n: getattr(self, n) for n in self.present_field_names()}

  @classmethod
  def from_batch(cls, batch: dict, prefix: str = "table_") -> "GraspTable":
    missing = [prefix + n for n in cls.field_names() if prefix + n not in batch]
    if missing:
      raise KeyError(f"batch has no grasp-table fields {missing}; it has {sorted(batch)}")
    names = cls.field_names()
    if any(prefix + n in batch for n in ORIENTATION_FIELDS):
      names += ORIENTATION_FIELDS  # all three or a KeyError
      missing = [prefix + n for n in ORIENTATION_FIELDS if prefix + n not in batch]
      if missing:
        raise KeyError(f"batch has some orientation fields but not {missing}; it has {sorted(batch)}")
    return cls(**{n: batch[prefix + n] for n in names})

  def without_orientations(self) -> "GraspTable":
    """The same table without its orientation set (the rasteriser's per-row path)."""
    if self.is_rasteriser_table:
      raise ValueError("GraspTable.without_orientations: a rasteriser table (for_rasteriser) has "
                       "no per-row approach / closing, so its orientation set is its only "
                       "rotations; keep the set or use the full table")
    return dataclasses.replace(self, **{n: None for n in ORIENTATION_FIELDS})

  def for_rasteriser(self) -> GraspTable:
    """The table with only what the rasteriser reads: ``point``, ``friction``, ``mask`` and
    the orientation set, the ``orientation`` column as :func:`orientation_index_dtype`
    (uint16 for sets of at most 65,536 entries), the other fields None. Gives the same AVH
    bits as the full table; numpy or jax arrays alike.

    Raises: ValueError when the table has no orientation set (the rasteriser's per-row path
    reads ``approach`` and ``closing``).
    """
    if not self.has_orientations:
      raise ValueError("GraspTable.for_rasteriser: the table has no orientation set (fields "
                       f"{ORIENTATION_FIELDS} are None), so the rasteriser reads its per-row "
                       "approach and closing: keep the full table")
    orientation = self.orientation.astype(orientation_index_dtype(self.num_orientations))
    return dataclasses.replace(self, orientation=orientation,
                               **{n: None for n in RASTERISER_DROPPED_FIELDS})


def pad_table(table: GraspTable, size: int, num_orientations: int | None = None) -> GraspTable:
  """Pad (numpy) a table's rows to ``size`` and its orientation set to ``num_orientations``.

  Padding rows are zeros (``mask`` False, ``orientation`` 0). A table with an orientation
  set has it padded to ``num_orientations`` entries, or, when that is None, to the next
  power of two (few distinct shapes, few compilations); padding entries are the unit
  approach ``(0, 0, 1)`` and closing ``(0, 1, 0)`` and no row points at them. Errors if
  the table holds more rows (or orientations) than asked for.
  """
  n = table.mask.shape[0]
  if n > size:
    raise ValueError(f"pad_table: table has {n} rows, more than the static size {size}")
  out = {n: None for n in RASTERISER_DROPPED_FIELDS}  # stay None in a rasteriser table
  for name in table.present_field_names():
    a = np.asarray(getattr(table, name))
    if name in ("orientation_approach", "orientation_closing"):
      continue
    pad = [(0, size - n)] + [(0, 0)] * (a.ndim - 1)
    out[name] = np.pad(a, pad)
  if table.has_orientations:
    u = table.num_orientations
    if num_orientations is None:
      num_orientations = 1 << max(0, int(np.ceil(np.log2(max(u, 1)))))
    if u > num_orientations:
      raise ValueError(f"pad_table: table has {u} orientations, more than the static size {num_orientations}")
    for name, fill in (("orientation_approach", (0.0, 0.0, 1.0)), ("orientation_closing", (0.0, 1.0, 0.0))):
      a = np.asarray(getattr(table, name), np.float32)
      out[name] = np.concatenate([a, np.tile(np.asarray(fill, np.float32), (num_orientations - u, 1))])
  elif num_orientations:
    raise ValueError(f"pad_table: num_orientations={num_orientations} asked for, but the table has no "
                     "orientation set")
  return GraspTable(**out)


def label_value(friction, config: LabelConfig):
  """Heatmap value of a positive grasp with friction ``mu`` (array module agnostic)."""
  if config.value == "binary":
    return jnp.ones_like(friction)
  return jnp.clip(1.1 - friction, 0.1, 1.0)


def camera_classes(approach: jax.Array, closing: jax.Array, world_to_cam: jax.Array,
                   config: LabelConfig) -> tuple[jax.Array, jax.Array]:
  """AVN class of rotations given in the frame-0 camera, in the image's camera.

  Args:
    approach: ``(N, 3)`` approach vectors, frame-0 camera frame.
    closing: ``(N, 3)`` closing axes, frame-0 camera frame.
    world_to_cam: ``(4, 4)`` frame-0 camera -> image camera.
    config: :class:`LabelConfig` (views, angles, ``min_approach_z``).

  Returns: ``(faces_away bool (N,), cls int32 (N,))``: ``a_z > min_approach_z`` for the
  unit approach in the image's camera, and ``view * A + angle`` of the nearest view (by
  approach) and nearest angle (by closing axis, modulo pi).
  """
  rot = world_to_cam[:3, :3]
  approach = approach.astype(jnp.float32) @ rot.T
  closing = closing.astype(jnp.float32) @ rot.T
  approach = approach / jnp.linalg.norm(approach, axis=-1, keepdims=True).clip(1e-12)
  faces_away = approach[:, 2] > config.min_approach_z
  approaches = jnp.asarray(geo.avn_approaches(config.num_views))
  view = geo.nearest_view(approach, approaches)
  angle = geo.nearest_angle(closing, jnp.take(approaches, view, axis=0), config.num_angles)
  return faces_away, geo.encode_class(view, angle, config.num_angles)


def _require_row_rotations(table: GraspTable, where: str) -> None:
  """Refuse a table without an orientation set whose per-row approach / closing are None."""
  if table.approach is None or table.closing is None:
    raise ValueError(f"{where}: the table has no orientation set and no per-row approach / "
                     "closing (a rasteriser table stripped of its set?): the rasteriser needs one "
                     "of the two")


def grasp_classes_and_cells(
  table: GraspTable,
  camera_pose: jax.Array,
  K: jax.Array,
  image_size: tuple[int, int],
  config: LabelConfig,
  depth: jax.Array | None = None,
):
  """Per grasp: keep flag, class, cell and value in the image of ``camera_pose`` / ``K``.

  When the table has an orientation set (:attr:`GraspTable.has_orientations`, e.g. every
  table built from grasp labels), the class and the faces-away flag are computed once
  per orientation (``U`` of them) and gathered per row; otherwise per row. Both give the
  same bits (the rows' axes are copies of the set's). The per-row work left is the
  point transform, the projection, the visibility test and the gathers.

  Args:
    table: :class:`GraspTable` with ``M`` rows, frame-0 camera frame.
    camera_pose: ``(4, 4)`` the image's camera in frame-0 camera coordinates.
    K: ``(3, 3)`` intrinsics of the image the network sees.
    image_size: static ``(H, W)`` of that image.
    config: :class:`LabelConfig`.
    depth: optional ``(H, W)`` observed depth in metres (0 invalid); needed when
      ``config.visibility`` is set, else ignored.

  Returns: ``(keep bool (M,), cls int32 (M,), gy int32 (M,), gx int32 (M,),
  value float32 (M,))``.
  """
  h, w = image_size
  gh, gw = config.grid
  world_to_cam = geo.invert_transform(jnp.asarray(camera_pose, jnp.float32))
  point = geo.transform_points(world_to_cam, table.point.astype(jnp.float32))
  if table.has_orientations:
    away_u, cls_u = camera_classes(table.orientation_approach, table.orientation_closing, world_to_cam, config)
    orientation = table.orientation.astype(jnp.int32)
    faces_away = jnp.take(away_u, orientation, axis=0, mode="clip")
    cls = jnp.take(cls_u, orientation, axis=0, mode="clip")
  else:
    _require_row_rotations(table, "grasp_classes_and_cells")
    faces_away, cls = camera_classes(table.approach, table.closing, world_to_cam, config)
  friction = table.friction.astype(jnp.float32)

  keep = table.mask & (friction > 0) & (friction <= config.friction_threshold)
  keep &= faces_away
  keep &= point[:, 2] > 0
  safe_point = jnp.where(keep[:, None], point, jnp.asarray([0.0, 0.0, 1.0]))
  uv = geo.project(safe_point, K)
  gy, gx = geo.pixel_to_cell(uv, (h, w), (gh, gw))
  keep &= (gy >= 0) & (gy < gh) & (gx >= 0) & (gx < gw)
  if config.visibility:
    if depth is None:
      raise ValueError("rasterize_avh: LabelConfig.visibility is on but no depth map was given")
    if depth.shape != (h, w):
      raise ValueError(f"rasterize_avh: depth has shape {depth.shape}, expected image_size {(h, w)}")
    col = jnp.clip(jnp.floor(uv[:, 0] + 0.5).astype(jnp.int32), 0, w - 1)
    row = jnp.clip(jnp.floor(uv[:, 1] + 0.5).astype(jnp.int32), 0, h - 1)
    observed = depth[row, col]
    hidden = (observed > 0) & (point[:, 2] > observed + config.visibility_tolerance)
    keep &= ~hidden

  value = label_value(friction, config).astype(jnp.float32)
  return keep, cls, gy, gx, value


@functools.partial(jax.jit, static_argnames=("image_size", "config"))
def rasterize_avh(
  table: GraspTable,
  camera_pose: jax.Array,
  K: jax.Array,
  image_size: tuple[int, int],
  config: LabelConfig,
  depth: jax.Array | None = None,
) -> jax.Array:
  """Ground-truth AVH of one image, float32 ``(G_H, G_W, V*A)``.

  See the module docstring for the rules. Args as in :func:`grasp_classes_and_cells`
  (``table`` unbatched, ``(M, ...)``). Jitted with ``image_size`` and ``config``
  static; vmap it (or use :func:`rasterize_avh_batch`) for a batch.
  """
  gh, gw = config.grid
  c = config.num_classes
  keep, cls, gy, gx, value = grasp_classes_and_cells(table, camera_pose, K, image_size, config, depth)
  sentinel = gh * gw * c
  flat = jnp.where(keep, (gy * gw + gx) * c + cls, sentinel)
  avh = jnp.zeros((sentinel,), jnp.float32).at[flat].max(jnp.where(keep, value, 0.0), mode="drop")
  return avh.reshape(gh, gw, c)


def rasterize_avh_batch(
  table: GraspTable,
  camera_pose: jax.Array,
  K: jax.Array,
  image_size: tuple[int, int],
  config: LabelConfig,
  depth: jax.Array | None = None,
) -> jax.Array:
  """:func:`rasterize_avh` vmapped over a leading batch axis: ``(B, G_H, G_W, V*A)``.

  ``table`` fields are ``(B, M, ...)``, ``camera_pose (B, 4, 4)``, ``K (B, 3, 3)``,
  ``depth (B, H, W)`` (or None when ``config.visibility`` is off).
  """
  if config.visibility:
    one = lambda t, p, k, d: rasterize_avh(t, p, k, image_size, config, d)  # noqa: E731
    args = (table, camera_pose, K, depth)
  else:
    one = lambda t, p, k: rasterize_avh(t, p, k, image_size, config)  # noqa: E731
    args = (table, camera_pose, K)
  return jax.vmap(one)(*args)


def gather_tables(store: GraspTable, index: jax.Array) -> GraspTable:
  """Rows ``index (B,)`` of a stacked table store (fields ``(S, M, ...)``): ``(B, M, ...)``."""
  return jax.tree.map(lambda a: jnp.take(a, index, axis=0), store)


def avh_from_batch(batch: dict, config: LabelConfig, tables: GraspTable | None = None) -> jax.Array:
  """The ground-truth AVH ``(B, G_H, G_W, V*A)`` float32 of an input-pipeline batch.

  Returns ``batch['avh']`` when the pipeline already rasterised the labels, else
  rasterises them (on the device the batch lives on; call it inside the jitted train
  step) from the batch's grasp tables, ``camera_pose``, ``K`` and, when
  ``config.visibility`` is on, ``depth``. The image size is ``batch['rgb'].shape[1:3]``.
  The tables are either the batch's own ``table_*`` fields (``PipelineConfig.labels =
  'device'``) or, when the batch carries ``table_index`` (``labels='store'``), rows of
  the device-resident store ``tables`` (``graspjax.data.pipeline.load_table_store``;
  pass it as a jit argument, not a closed-over constant).
  """
  if "table_index" in batch and "avh" not in batch:
    if tables is None:
      raise ValueError("the batch carries 'table_index' (PipelineConfig.labels='store'): pass the "
                       "device table store, avh_from_batch(batch, config, tables=store)")
    table = gather_tables(tables, batch["table_index"])
    image_size = tuple(int(s) for s in batch["rgb"].shape[1:3])
    depth = batch["depth"] if config.visibility else None
    return rasterize_avh_batch(table, batch["camera_pose"], batch["K"], image_size, config, depth)
  if "avh" in batch:
    avh = batch["avh"]
    expected = tuple(config.grid) + (config.num_classes,)
    if tuple(avh.shape[1:]) != expected:
      raise ValueError(f"batch['avh'] has shape {avh.shape}, expected (B,) + {expected} for this LabelConfig")
    return avh.astype(jnp.float32)
  table = GraspTable.from_batch(batch)
  image_size = tuple(int(s) for s in batch["rgb"].shape[1:3])
  depth = batch["depth"] if config.visibility else None
  return rasterize_avh_batch(table, batch["camera_pose"], batch["K"], image_size, config, depth)


# ------------------------------------------------------------------ host (numpy) twin


def _np_nearest_classes(approach: np.ndarray, closing: np.ndarray, config: LabelConfig) -> np.ndarray:
  """numpy version of nearest view + nearest angle (modulo pi), float32, same formulas."""
  approaches = geo.avn_approaches(config.num_views)
  a = approach / np.linalg.norm(approach, axis=-1, keepdims=True)
  view = np.argmax(a @ approaches.T, axis=-1)
  va = approaches[view]
  y0 = np.stack([-va[:, 1], va[:, 0], np.zeros_like(va[:, 0])], -1)
  degenerate = np.linalg.norm(y0, axis=-1, keepdims=True) == 0
  y0 = np.where(degenerate, np.asarray([0.0, 1.0, 0.0], np.float32), y0)
  x = va / np.linalg.norm(va, axis=-1, keepdims=True)
  y0 = y0 / np.linalg.norm(y0, axis=-1, keepdims=True)
  z0 = np.cross(x, y0)
  theta = np.arctan2(np.sum(closing * z0, -1), np.sum(closing * y0, -1))
  step = np.float32(np.pi / config.num_angles)
  k = np.round(np.mod(theta, np.float32(np.pi)) / step).astype(np.int32)
  return (view * config.num_angles + np.mod(k, config.num_angles)).astype(np.int64)


def rasterize_avh_numpy(table: GraspTable, camera_pose, K, image_size, config: LabelConfig,
                        depth=None) -> np.ndarray:
  """Host-side numpy twin of :func:`rasterize_avh` (same rules), float32 ``(G_H, G_W, V*A)``.

  For the input pipeline when labels are rasterised on the host. Vectorised (classes
  once per orientation when the table has an orientation set); float32 arithmetic like
  the jit kernel, so the two agree except for grasps within float
  rounding of a class or cell boundary (the tests measure this).
  """
  h, w = image_size
  gh, gw = config.grid
  c = config.num_classes
  pose = np.asarray(camera_pose, np.float32)
  rot_t = pose[:3, :3]  # world_to_cam rotation is rot_t.T
  t = pose[:3, 3]
  mask = np.asarray(table.mask, bool)
  friction = np.asarray(table.friction, np.float32)
  keep = mask & (friction > 0) & (friction <= np.float32(config.friction_threshold))
  idx = np.nonzero(keep)[0]
  p0 = np.asarray(table.point, np.float32)[idx]
  point = (p0 - t) @ rot_t
  if table.has_orientations:  # classify the U orientations once, gather per row
    approach = np.asarray(table.orientation_approach, np.float32) @ rot_t
    closing = np.asarray(table.orientation_closing, np.float32) @ rot_t
    orientation = np.asarray(table.orientation, np.int64)[idx]
  else:
    _require_row_rotations(table, "rasterize_avh_numpy")
    approach = np.asarray(table.approach, np.float32)[idx] @ rot_t
    closing = np.asarray(table.closing, np.float32)[idx] @ rot_t
    orientation = np.arange(idx.shape[0])
  approach = approach / np.maximum(np.linalg.norm(approach, axis=-1, keepdims=True), 1e-12)
  ok = (approach[orientation, 2] > config.min_approach_z) & (point[:, 2] > 0)
  idx, point, orientation = idx[ok], point[ok], orientation[ok]
  K = np.asarray(K, np.float32)
  u = K[0, 0] * point[:, 0] / point[:, 2] + K[0, 2]
  v = K[1, 1] * point[:, 1] / point[:, 2] + K[1, 2]
  gx = np.floor((u + 0.5) * np.float32(gw / w)).astype(np.int64)
  gy = np.floor((v + 0.5) * np.float32(gh / h)).astype(np.int64)
  ok = (gy >= 0) & (gy < gh) & (gx >= 0) & (gx < gw)
  if config.visibility:
    if depth is None:
      raise ValueError("rasterize_avh_numpy: LabelConfig.visibility is on but no depth map was given")
    depth = np.asarray(depth, np.float32)
    col = np.clip(np.floor(u + 0.5), 0, w - 1).astype(np.int64)
    row = np.clip(np.floor(v + 0.5), 0, h - 1).astype(np.int64)
    observed = depth[row, col]
    ok &= ~((observed > 0) & (point[:, 2] > observed + np.float32(config.visibility_tolerance)))
  idx, gy, gx, orientation = idx[ok], gy[ok], gx[ok], orientation[ok]
  if table.has_orientations:
    cls = _np_nearest_classes(approach, closing, config)[orientation]
  else:
    cls = _np_nearest_classes(approach[orientation], closing[orientation], config)
  flat = (gy * gw + gx) * c + cls
  avh = np.zeros((gh * gw * c,), np.float32)
  if config.value == "binary":
    avh[flat] = 1.0
  else:
    np.maximum.at(avh, flat, np.clip(1.1 - friction[idx], 0.1, 1.0).astype(np.float32))
  return avh.reshape(gh, gw, c)
