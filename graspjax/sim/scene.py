"""A benchmark scene in MuJoCo: the table, the objects at their annotated poses and the gripper.

World frame = the scene's table frame (``cam0_wrt_table``): the table top is ``z = 0``,
``+z`` up, gravity ``-z``. Frame ``f``'s camera is at ``T_f = cam0_wrt_table @
camera_poses[f]`` and an object whose annotated pose is ``P`` (model -> camera ``f``)
stands at ``T_f @ P``; a grasp ``(R, t)`` of a dump file of frame ``f`` is at
``(T_f R, T_f t)`` (what the evaluator does with the table points, inverted).

Bodies:

* ``table``: a static box, top face at ``z = 0``.
* ``object_i``: one free body per object (frame-0 annotation order), its geoms the
  convex pieces of :mod:`graspjax.sim.shapes`, its mass and inertia those of the
  model's mesh at ``SimConfig.density``.
* the gripper (:mod:`graspjax.sim.gripper`): ``gripper_lift`` (a slide joint along
  world ``z``, position servo) carries ``gripper_hand`` (the palm) which carries the
  two fingers (slide joints along the closing axis, coupled, force-limited servos).
  The grasp pose is the lift body's position and the hand's orientation, model
  parameters set per attempt, so one compiled model serves every attempt of a scene.

Every geom has sliding friction ``SimConfig.friction`` (MuJoCo takes the larger of a
pair's two coefficients, so every contact has exactly that coefficient), elliptic
friction cones and ``impratio`` 10 (stiff friction: little creep under static load).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import mujoco
import numpy as np

from graspjax.data.graspnet import DatasetError
from graspjax.sim import gripper as gripper_lib
from graspjax.sim import shapes
from graspjax.sim.gripper import matrix_to_quat  # noqa: F401  (also used by callers of scene)

APPROACHES = ("open", "grasp_width")
"""Values of :attr:`SimConfig.approach`."""


class SceneError(ValueError):
  """A scene cannot be built (the message names the file and what was expected)."""


@dataclasses.dataclass(frozen=True)
class SimConfig:
  """Settings of the simulated grasp execution (SI units).

  Attributes:
    friction: sliding friction coefficient of every contact (0.4 / 0.8 mirror AP0.4 /
      AP0.8).
    torsional_friction: MuJoCo's torsional coefficient (m), so a two-point grip can hold
      a torque about the closing axis.
    rolling_friction: MuJoCo's rolling coefficient (m): without it an ellipsoid or a
      rounded object placed a hair off its equilibrium rolls away during an attempt
      (condim 6 carries both).
    density: object density, kg/m^3.
    grip_force: force limit of each finger, N.
    timestep: physics step, s.
    standoff: the approach starts this far behind the grasp along its approach axis, m.
    approach_step: spacing of the collision checks along the approach, m.
    close_time: time allowed for the fingers to close, s.
    lift_height: how far the hand rises, m.
    lift_time: duration of the rise (smooth-step profile), s.
    hold_time: how long the hand holds still at the top, s.
    success_height: the object must rise at least this much, m.
    sectors, bands: segmentation of the concave families (see :mod:`graspjax.sim.shapes`).
    shapes: ``'auto'`` | ``'family'`` | ``'coacd'`` | ``'hull'`` (see
      :func:`graspjax.sim.shapes.model_pieces`).
    approach: how the hand comes in (:mod:`graspjax.sim.attempt`): ``'open'`` (default,
      as a parallel-jaw gripper does: the fingers open to the full width
      :data:`graspjax.sim.gripper.OPEN_WIDTH` on the way in and at the grasp pose, then
      close on the object) or ``'grasp_width'`` (the fingers already at the grasp's width,
      the metric's boxes: any contact on the way or at the pose fails).
  """

  friction: float = 0.4
  torsional_friction: float = 0.005
  rolling_friction: float = 0.002
  density: float = 500.0
  grip_force: float = 20.0
  timestep: float = 0.002
  standoff: float = 0.10
  approach_step: float = 0.002
  close_time: float = 0.5
  lift_height: float = 0.15
  lift_time: float = 0.6
  hold_time: float = 1.0
  success_height: float = 0.10
  sectors: int = 24
  bands: int = 6
  shapes: str = "auto"
  approach: str = "open"

  def __post_init__(self):
    if self.shapes not in ("auto", "family", "coacd", "hull"):
      raise ValueError("SimConfig.shapes: expected auto | family | coacd | hull, got "
                       f"{self.shapes!r}")
    if self.approach not in APPROACHES:
      raise ValueError(f"SimConfig.approach: expected {' | '.join(APPROACHES)}, got "
                       f"{self.approach!r}")
    for f in dataclasses.fields(self):
      v = getattr(self, f.name)
      if f.name not in ("shapes", "approach") and not (v > 0):
        raise ValueError(f"SimConfig.{f.name}: expected > 0, got {v!r}")
    if self.success_height > self.lift_height:
      raise ValueError(f"SimConfig.success_height ({self.success_height}) exceeds lift_height "
                       f"({self.lift_height}): no attempt could succeed")


def _fmt(values) -> str:
  return " ".join(f"{float(v):.9g}" for v in np.asarray(values).reshape(-1))


@dataclasses.dataclass
class ObjectModelInfo:
  """Collision pieces and mass properties of one model (model frame)."""

  pieces: list
  mass: float
  com: np.ndarray  # (3,)
  inertia: np.ndarray  # (3, 3) about the centre of mass


_MODEL_INFO_CACHE: dict = {}


def object_model_info(ply_path, cfg: SimConfig, cache_dir=None) -> ObjectModelInfo:
  """Pieces and mass properties of ``models/XXX/nontextured.ply`` at ``cfg.density``.

  The mesh is :func:`graspjax.sim.shapes.load_mesh`'s (the ``textured.obj`` beside a
  point-only ``.ply``); the result is cached in memory per file content (SHA-256) and
  settings; ``cache_dir`` is the on-disk decomposition cache
  (:func:`graspjax.sim.shapes.coacd_pieces`).
  """
  mesh, source = shapes.load_mesh(ply_path)
  key = (shapes.file_digest(source), str(Path(ply_path).resolve().parent), cfg.density,
         cfg.sectors, cfg.bands, cfg.shapes)
  if key in _MODEL_INFO_CACHE:
    return _MODEL_INFO_CACHE[key]
  pieces = shapes.model_pieces(ply_path, cfg.shapes, cache_dir=cache_dir, sectors=cfg.sectors,
                               bands=cfg.bands)
  if getattr(mesh, "is_watertight", False) and abs(mesh.volume) > 1e-9:
    mesh.density = cfg.density
    mass = float(abs(mesh.mass))
    com = np.asarray(mesh.center_mass, np.float64)
    inertia = np.asarray(mesh.moment_inertia, np.float64) * np.sign(mesh.volume)
  else:  # not watertight (a scanned model): a solid box of its extents
    lo, hi = np.asarray(mesh.bounds, np.float64)
    ext = hi - lo
    mass = float(cfg.density * np.prod(ext))
    com = (lo + hi) / 2
    inertia = np.diag(mass / 12 * np.array([ext[1] ** 2 + ext[2] ** 2, ext[0] ** 2 + ext[2] ** 2,
                                            ext[0] ** 2 + ext[1] ** 2]))
  info = ObjectModelInfo(pieces, mass, com, inertia)
  _MODEL_INFO_CACHE[key] = info
  return info


def _piece_xml(piece: shapes.Piece, name: str, mesh_name: str) -> str:
  if piece.kind == "mesh":
    return f'<geom name="{name}" type="mesh" mesh="{mesh_name}"/>'
  return (f'<geom name="{name}" type="{piece.kind}" size="{_fmt(piece.size)}" '
          f'pos="{_fmt(piece.pos)}" quat="{_fmt(piece.quat)}"/>')


def scene_xml(objects: list[ObjectModelInfo], poses, cfg: SimConfig) -> str:
  """MJCF text of a scene.

  Args:
    objects: per object its :class:`ObjectModelInfo`.
    poses: ``(O, 4, 4)`` model -> table (world) poses.
    cfg: :class:`SimConfig`.

  Returns: the XML string (compile with ``mujoco.MjModel.from_xml_string``).
  """
  poses = np.asarray(poses, np.float64)
  assets, bodies = [], []
  for o, (info, pose) in enumerate(zip(objects, poses)):
    geoms = []
    for k, pc in enumerate(info.pieces):
      mesh_name = f"object_{o}_mesh_{k}"
      if pc.kind == "mesh":
        assets.append(f'<mesh name="{mesh_name}" vertex="{_fmt(pc.vertices)}"/>')
      geoms.append(_piece_xml(pc, f"object_{o}_geom_{k}", mesh_name))
    I = info.inertia
    bodies.append(
      f'<body name="object_{o}" pos="{_fmt(pose[:3, 3])}" '
      f'quat="{_fmt(matrix_to_quat(pose[:3, :3]))}">'
      f'<freejoint name="object_{o}_joint"/>'
      f'<inertial pos="{_fmt(info.com)}" mass="{info.mass:.9g}" '
      f'fullinertia="{_fmt([I[0, 0], I[1, 1], I[2, 2], I[0, 1], I[0, 2], I[1, 2]])}"/>'
      + "".join(geoms) + "</body>")
  f = cfg.friction
  return f"""<mujoco model="graspjax_scene">
  <compiler angle="radian" autolimits="true" inertiafromgeom="false"/>
  <option timestep="{cfg.timestep}" cone="elliptic" impratio="10" integrator="implicitfast"/>
  <default>
    <geom friction="{f} {cfg.torsional_friction} {cfg.rolling_friction}" condim="6"
          solref="0.004 1"/>
  </default>
  <asset>{''.join(assets)}</asset>
  <worldbody>
    <geom name="table" type="box" size="1 1 0.025" pos="0 0 -0.025"/>
    {''.join(bodies)}
    {gripper_lib.gripper_xml(cfg)}
  </worldbody>
  {gripper_lib.gripper_extras_xml(cfg)}
</mujoco>"""


class Scene:
  """A compiled scene: the MuJoCo model, its data and the ids of its parts.

  Attributes:
    model, data: ``mujoco.MjModel`` / ``mujoco.MjData``.
    object_ids: ``(O,)`` model ids (frame-0 annotation order).
    object_bodies: ``(O,)`` MuJoCo body ids of the objects.
    gripper: :class:`graspjax.sim.gripper.GripperIds`.
    cfg: the :class:`SimConfig` it was built with.
  """

  def __init__(self, objects: list[ObjectModelInfo], poses, cfg: SimConfig, object_ids=None):
    self.cfg = cfg
    self.object_ids = np.asarray(object_ids if object_ids is not None else range(len(objects)))
    xml = scene_xml(objects, poses, cfg)
    try:
      self.model = mujoco.MjModel.from_xml_string(xml)
    except ValueError as e:
      raise SceneError(f"MuJoCo could not compile the scene ({e})") from e
    self.data = mujoco.MjData(self.model)
    self.object_bodies = np.array(
      [mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_BODY, f"object_{o}")
       for o in range(len(objects))], np.int64)
    self.gripper = gripper_lib.GripperIds.find(self.model)
    self.geom_object = np.full(self.model.ngeom, -1, np.int64)  # geom -> object index
    for o, b in enumerate(self.object_bodies):
      self.geom_object[self.model.geom_bodyid == b] = o
    self._object_qpos = [int(self.model.jnt_qposadr[self.model.body_jntadr[b]])
                         for b in self.object_bodies]

  def set_object_poses(self, poses) -> None:
    """Place the objects at ``poses (O, 4, 4)`` (model -> world) in the model's rest
    configuration ``qpos0`` (used by every later reset)."""
    poses = np.asarray(poses, np.float64)
    for adr, pose in zip(self._object_qpos, poses):
      self.model.qpos0[adr : adr + 3] = pose[:3, 3]
      self.model.qpos0[adr + 3 : adr + 7] = matrix_to_quat(pose[:3, :3])

  def object_heights(self) -> np.ndarray:
    """``(O,)`` current z of each object's model-frame origin, m."""
    return np.array([self.data.qpos[a + 2] for a in self._object_qpos])


def load_scene(dataset, scene: int, frame: int, cfg: SimConfig = SimConfig(),
               cache_dir=None) -> tuple:
  """Build the :class:`Scene` of ``scene`` with the objects at frame ``frame``'s poses.

  Args:
    dataset: :class:`graspjax.data.graspnet.GraspNetDataset` (its camera picks the poses).
    scene, frame: ids.
    cfg: :class:`SimConfig`.
    cache_dir: on-disk decomposition cache (:func:`graspjax.sim.shapes.coacd_pieces`).

  Returns: ``(Scene, camera_to_world (4, 4) float64)`` where ``camera_to_world`` maps
  frame ``frame``'s camera frame to the world (table) frame.

  Raises: SceneError / DatasetError naming the missing or malformed file.
  """
  ids, poses = dataset.object_poses(scene, frame)
  cam_to_world = frame_to_world(dataset, scene, frame)
  infos = []
  for o in ids:
    try:
      paths = dataset.model_paths(int(o))
    except DatasetError as e:
      raise SceneError(str(e)) from None
    try:
      infos.append(object_model_info(paths.ply, cfg, cache_dir))
    except shapes.ShapeError as e:
      raise SceneError(str(e)) from None
  world = cam_to_world @ np.asarray(poses, np.float64)
  return Scene(infos, world, cfg, ids), cam_to_world


def frame_to_world(dataset, scene: int, frame: int) -> np.ndarray:
  """``(4, 4)`` float64: frame ``frame``'s camera -> table (``cam0_wrt_table @
  camera_poses[frame]``)."""
  cams = np.asarray(dataset.camera_poses(scene), np.float64)
  if not 0 <= frame < len(cams):
    raise SceneError(f"{dataset.camera_dir(scene) / 'camera_poses.npy'}: holds {len(cams)} "
                     f"poses, frame {frame} requested")
  return np.asarray(dataset.cam0_wrt_table(scene), np.float64) @ cams[frame]
