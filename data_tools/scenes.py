"""Tabletop scenes for the synthetic benchmark: object placement and camera rigs.

Frames (all right-handed, metres):

* table frame: the table top is the plane ``z = 0``, ``+z`` up, the scene centred at
  the origin (the official metric's table slab covers ``x, y in [-0.5, 0.5]``,
  ``z in [-0.05, 0]``).
* model frame: the frame of each object's mesh (``models/XXX``).
* camera frame: OpenCV (x right, y down, z forward).

A :class:`Scene` holds the object poses in the table frame and, per camera, the 256
camera poses in the table frame. The GraspNet files derive from it:
``cam0_wrt_table = T_cam[0]``, ``camera_poses[i] = inv(T_cam[0]) @ T_cam[i]`` and the
object->camera pose of frame ``i`` is ``inv(T_cam[i]) @ T_obj``.

Objects rest in one of their stable poses (``trimesh.poses.compute_stable_poses``,
deterministic with ``sigma=0``), with a random yaw and position, and never
interpenetrate: the xy footprints (convex hulls of the posed vertices, grown by
``SceneConfig.margin``) are pairwise disjoint (separating-axis test), which is
sufficient because every object stands on the table and nothing is stacked.

The two sensors sit on one rig (like GraspNet's arm-mounted cameras): the realsense
pose of frame ``i`` is ``T_kinect[i] @ rs_wrt_kn``; ``rs_wrt_kn.npy`` is saved as
``(256, 4, 4)`` (the same fixed rig transform for every frame).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from graspjax.label_grid import SPLITS, UNION_SPLITS

CAMERAS = ("kinect", "realsense")
NUM_FRAMES = 256



def split_of_scene(scene_id: int) -> str:
  """Name of the official split that holds ``scene_id`` (0..189; see
  :data:`graspjax.label_grid.SPLITS`)."""
  for name, ids in SPLITS.items():
    if name not in UNION_SPLITS and scene_id in ids:
      return name
  raise ValueError(f"scene id {scene_id} is outside the official split ranges 0..189")


@dataclasses.dataclass(frozen=True)
class SceneConfig:
  """How scenes are laid out and where the cameras go.

  Attributes:
    num_objects: (min, max) objects per scene (inclusive), capped by the pool size.
    region_radius: objects' centres lie in a disc of this radius (m) around the origin
      (an ellipse when ``region_aspect != 1``).
    region_aspect: the region's semi-axis along table x over its semi-axis along table y
      (``region_radius``). With the camera cap centred on azimuth -90 degrees (cameras on
      the -y side), table x is the image's horizontal axis, so an aspect near the frame's
      16:9 spreads objects towards the left and right edges as GraspNet's scenes do.
    margin: minimum gap (m) between the xy footprints of two objects.
    max_tries: placement attempts per object before it is left out of the scene.
    num_frames: camera poses per scene per camera (graspnetAPI hard-codes 256).
    cap_azimuth_deg: (first, last) azimuth of the camera cap, degrees about table z.
    cap_elevation_deg: (low, high) elevation above the table plane, degrees.
    cap_radius: (min, max) camera distance (m) from the look-at point.
    look_at_jitter: std (m) of the look-at point around the scene centre (x, y).
    roll_jitter_deg: std (degrees) of the camera roll about its optical axis.
    rig_translation: realsense optical centre in the kinect camera frame (m).
    rig_rotation_deg: realsense rotation in the kinect frame, xyz Euler degrees.
  """

  num_objects: tuple[int, int] = (3, 6)
  region_radius: float = 0.14
  region_aspect: float = 1.0
  margin: float = 0.01
  max_tries: int = 200
  num_frames: int = NUM_FRAMES
  cap_azimuth_deg: tuple[float, float] = (-150.0, -30.0)
  cap_elevation_deg: tuple[float, float] = (35.0, 75.0)
  cap_radius: tuple[float, float] = (0.45, 0.58)
  look_at_jitter: float = 0.02
  roll_jitter_deg: float = 3.0
  rig_translation: tuple[float, float, float] = (0.0, -0.07, 0.0)
  rig_rotation_deg: tuple[float, float, float] = (-4.0, 0.0, 0.0)


@dataclasses.dataclass(frozen=True)
class Scene:
  """One scene: objects on the table and the camera trajectories.

  Attributes:
    scene_id: official scene index.
    object_ids: 0-based model ids in object order (``object_id_list.txt``).
    object_poses: float64 ``(N, 4, 4)`` model->table transforms.
    camera_poses: dict camera name -> float64 ``(F, 4, 4)`` camera->table transforms.
    rs_wrt_kn: float64 ``(4, 4)`` realsense camera in the kinect camera frame.
  """

  scene_id: int
  object_ids: tuple[int, ...]
  object_poses: np.ndarray
  camera_poses: dict
  rs_wrt_kn: np.ndarray

  def cam0_wrt_table(self, camera: str) -> np.ndarray:
    """``(4, 4)`` frame-0 camera in the table frame."""
    return self.camera_poses[camera][0]

  def relative_camera_poses(self, camera: str) -> np.ndarray:
    """``(F, 4, 4)`` camera of frame i in frame-0 camera coordinates (camera_poses.npy)."""
    t = self.camera_poses[camera]
    return np.linalg.inv(t[0])[None] @ t

  def object_to_camera(self, camera: str, frame: int) -> np.ndarray:
    """``(N, 4, 4)`` model->camera transforms of frame ``frame``."""
    return np.linalg.inv(self.camera_poses[camera][frame])[None] @ self.object_poses


# ------------------------------------------------------------------------ rotations


def rotation_z(angle: float) -> np.ndarray:
  """``(3, 3)`` rotation by ``angle`` radians about z."""
  c, s = np.cos(angle), np.sin(angle)
  return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def euler_xyz(deg) -> np.ndarray:
  """``(3, 3)`` rotation ``Rz @ Ry @ Rx`` of xyz Euler angles given in degrees."""
  ax, ay, az = np.deg2rad(np.asarray(deg, dtype=np.float64))
  rx = np.array([[1, 0, 0], [0, np.cos(ax), -np.sin(ax)], [0, np.sin(ax), np.cos(ax)]])
  ry = np.array([[np.cos(ay), 0, np.sin(ay)], [0, 1, 0], [-np.sin(ay), 0, np.cos(ay)]])
  return rotation_z(az) @ ry @ rx


def look_at(eye, target, up=(0.0, 0.0, 1.0), roll: float = 0.0) -> np.ndarray:
  """OpenCV camera->world ``(4, 4)`` at ``eye`` looking at ``target``.

  z (forward) points from ``eye`` to ``target``; x is horizontal (``z x up``), y
  points down in the image; ``roll`` (radians) rotates the camera about z.
  """
  eye = np.asarray(eye, dtype=np.float64)
  z = np.asarray(target, dtype=np.float64) - eye
  z /= np.linalg.norm(z)
  x = np.cross(z, np.asarray(up, dtype=np.float64))
  if np.linalg.norm(x) < 1e-9:
    x = np.array([1.0, 0.0, 0.0])
  x /= np.linalg.norm(x)
  y = np.cross(z, x)
  r = np.stack([x, y, z], axis=1) @ rotation_z(roll)
  t = np.eye(4)
  t[:3, :3] = r
  t[:3, 3] = eye
  return t


# ------------------------------------------------------------------------- cameras


def camera_cap_poses(rng: np.random.Generator, cfg: SceneConfig) -> np.ndarray:
  """Kinect camera->table poses ``(F, 4, 4)`` on a cap above the table.

  The frames walk a ``sqrt(F) x sqrt(F)`` (azimuth x elevation) grid in serpentine
  order, so consecutive frames are neighbours, like a robot arm sweeping the cap.
  Each pose gets a jittered distance, look-at point and roll.
  """
  n = cfg.num_frames
  rows = int(np.ceil(np.sqrt(n)))
  cols = int(np.ceil(n / rows))
  az = np.deg2rad(np.linspace(*cfg.cap_azimuth_deg, cols))
  el = np.deg2rad(np.linspace(*cfg.cap_elevation_deg, rows))
  poses = []
  for r in range(rows):
    order = range(cols) if r % 2 == 0 else range(cols - 1, -1, -1)
    for c in order:
      if len(poses) == n:
        break
      radius = rng.uniform(*cfg.cap_radius)
      target = np.array([*rng.normal(0.0, cfg.look_at_jitter, 2), 0.02])
      eye = target + radius * np.array(
        [np.cos(el[r]) * np.cos(az[c]), np.cos(el[r]) * np.sin(az[c]), np.sin(el[r])]
      )
      roll = np.deg2rad(rng.normal(0.0, cfg.roll_jitter_deg))
      poses.append(look_at(eye, target, roll=roll))
  return np.stack(poses)


def rig_transform(cfg: SceneConfig) -> np.ndarray:
  """``(4, 4)`` realsense camera pose in the kinect camera frame."""
  t = np.eye(4)
  t[:3, :3] = euler_xyz(cfg.rig_rotation_deg)
  t[:3, 3] = cfg.rig_translation
  return t


# ----------------------------------------------------------------------- placement


def stable_poses(mesh, max_poses: int = 6) -> tuple[np.ndarray, np.ndarray]:
  """Stable resting poses of ``mesh`` on the plane ``z = 0``.

  Returns ``(transforms (P, 4, 4), probabilities (P,))`` with the probabilities
  renormalised over the ``P <= max_poses`` most likely poses; the transformed mesh
  touches z = 0 from above. Deterministic (no sampling noise).
  """
  import trimesh

  # Stable poses depend only on the convex hull and the centre of mass; the hull of
  # voxel-thinned vertices (voxel ~ extent / 40) has a few hundred faces instead of
  # thousands, which makes trimesh's search ~100x faster; the exact mesh is snapped
  # onto z = 0 below.
  verts = np.asarray(mesh.vertices, np.float64)
  voxel = max(0.002, float(np.max(mesh.extents)) / 40.0)
  _, first = np.unique(np.floor(verts / voxel).astype(np.int64), axis=0, return_index=True)
  try:
    hull = trimesh.convex.convex_hull(verts[np.sort(first)])
  except Exception:  # degenerate (flat) point sets: fall back to the full hull
    hull = mesh.convex_hull
  transforms, probs = trimesh.poses.compute_stable_poses(
    hull, center_mass=np.asarray(mesh.center_mass), sigma=0.0, n_samples=1
  )
  if len(transforms) == 0:
    t = np.eye(4)
    t[2, 3] = -mesh.bounds[0, 2]
    return t[None], np.ones(1)
  order = np.argsort(-probs, kind="stable")[:max_poses]
  transforms = np.asarray(transforms)[order]
  probs = np.asarray(probs, dtype=np.float64)[order]
  # snap exactly onto the table (compute_stable_poses leaves ~1e-12 offsets)
  for i, t in enumerate(transforms):
    z = (mesh.vertices @ t[:3, :3].T + t[:3, 3])[:, 2].min()
    transforms[i, 2, 3] -= z
  return transforms, probs / probs.sum()


def _convex_hull_2d(points: np.ndarray) -> np.ndarray:
  """Counter-clockwise convex hull ``(M, 2)`` of 2D points (monotone chain)."""
  pts = np.unique(np.round(points, 9), axis=0)
  if len(pts) < 3:
    return pts

  def cross(o, a, b):
    return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])

  lower, upper = [], []
  for p in pts:
    while len(lower) >= 2 and cross(lower[-2], lower[-1], p) <= 0:
      lower.pop()
    lower.append(p)
  for p in pts[::-1]:
    while len(upper) >= 2 and cross(upper[-2], upper[-1], p) <= 0:
      upper.pop()
    upper.append(p)
  return np.asarray(lower[:-1] + upper[:-1])


def hull_candidates(vertices: np.ndarray, rotation: np.ndarray, tol: float = 1e-6) -> np.ndarray:
  """Indices of the vertices that can be vertices of the table footprint's 2D hull.

  The footprint of ``vertices @ rotation.T`` under any further yaw about z and shift in
  the table plane is the same rigid motion of the footprint of ``vertices @
  rotation.T``, so its hull vertices are among the points within ``tol`` of this
  footprint's hull boundary (``tol`` >> the 1e-9 rounding of
  :func:`_convex_hull_2d`). :func:`place_objects` runs the exact (pure Python) hull
  on these few hundred points instead of the tens of thousands of vertices: the same
  hull (tests/test_synth_scenes.py), without the per-try cost that dominated layouts.
  """
  from scipy.spatial import ConvexHull

  xy = (np.asarray(vertices, np.float64) @ np.asarray(rotation, np.float64).T)[:, :2]
  try:
    eq = ConvexHull(xy).equations  # (E, 3): n . p + c <= 0 inside
  except Exception:  # degenerate (collinear) footprints: keep everything
    return np.arange(len(xy))
  inside = -(xy @ eq[:, :2].T + eq[:, 2])  # distance to each edge's line, >= 0 inside
  return np.nonzero(inside.min(axis=1) < tol)[0]


def footprints_overlap(a: np.ndarray, b: np.ndarray, margin: float) -> bool:
  """Whether convex polygons ``a (M, 2)`` and ``b (K, 2)`` come closer than ``margin``.

  Separating-axis test over the edge normals of both polygons: the polygons are
  at least ``margin`` apart along some axis iff they do not overlap once grown by
  ``margin``. (Conservative near corners, which only makes placement stricter.)
  """
  for poly in (a, b):
    edges = np.roll(poly, -1, axis=0) - poly
    normals = np.stack([edges[:, 1], -edges[:, 0]], axis=1)
    normals /= np.linalg.norm(normals, axis=1, keepdims=True) + 1e-12
    pa = a @ normals.T
    pb = b @ normals.T
    gap = np.maximum(pb.min(0) - pa.max(0), pa.min(0) - pb.max(0))
    if np.any(gap >= margin):
      return False
  return True


def place_objects(
  meshes, rng: np.random.Generator, cfg: SceneConfig, stable=None
) -> tuple[list[int], np.ndarray]:
  """Rest meshes on the table in stable poses without interpenetration.

  Args:
    meshes: list of trimesh meshes in their model frames (metres).
    rng: numpy Generator (seeded per scene).
    cfg: scene layout.
    stable: optional precomputed ``[stable_poses(m) for m in meshes]``.

  Returns:
    ``(placed, poses)``: indices into ``meshes`` of the objects that found a place
    (in placement order) and their model->table transforms ``(len(placed), 4, 4)``.
  """
  stable = stable or [stable_poses(m) for m in meshes]
  placed, poses, hulls = [], [], []
  for i, mesh in enumerate(meshes):
    transforms, probs = stable[i]
    candidates = {}
    for _ in range(cfg.max_tries):
      k = int(rng.choice(len(probs), p=probs))
      if k not in candidates:
        candidates[k] = hull_candidates(mesh.vertices, transforms[k][:3, :3])
      t = transforms[k].copy()
      yaw = np.eye(4)
      yaw[:3, :3] = rotation_z(rng.uniform(0.0, 2.0 * np.pi))
      t = yaw @ t
      verts = mesh.vertices @ t[:3, :3].T + t[:3, 3]
      centre = 0.5 * (verts[:, :2].min(0) + verts[:, :2].max(0))
      r = cfg.region_radius * np.sqrt(rng.uniform())
      phi = rng.uniform(0.0, 2.0 * np.pi)
      shift = np.array([cfg.region_aspect * r * np.cos(phi), r * np.sin(phi)]) - centre
      t[:2, 3] += shift
      hull = _convex_hull_2d(verts[candidates[k], :2] + shift)
      if all(not footprints_overlap(hull, h, cfg.margin) for h in hulls):
        placed.append(i)
        poses.append(t)
        hulls.append(hull)
        break
  return placed, np.asarray(poses, dtype=np.float64).reshape(-1, 4, 4)


def make_scene(
  scene_id: int,
  pool: list[int],
  meshes: dict,
  rng: np.random.Generator,
  cfg: SceneConfig,
  stable: dict | None = None,
) -> Scene:
  """Draw one scene: choose objects from ``pool``, place them, sample the cameras.

  Args:
    scene_id: official scene id (names the files; the split decides the pool).
    pool: model ids this scene may use.
    meshes: model id -> trimesh mesh (model frame, metres).
    rng: numpy Generator seeded for this scene.
    cfg: scene layout.
    stable: optional model id -> ``stable_poses`` result (cache).

  Returns: a :class:`Scene` whose objects are in placement order.
  """
  if not pool:
    raise ValueError(f"scene {scene_id}: the object pool is empty")
  lo, hi = cfg.num_objects
  hi = min(hi, len(pool))
  lo = min(lo, hi)
  count = int(rng.integers(lo, hi + 1))
  chosen = [int(x) for x in rng.choice(np.asarray(pool), size=count, replace=False)]
  placed, poses = place_objects(
    [meshes[i] for i in chosen], rng, cfg,
    stable=None if stable is None else [stable[i] for i in chosen],
  )
  if not placed:
    raise RuntimeError(f"scene {scene_id}: no object could be placed")
  kinect = camera_cap_poses(rng, cfg)
  rig = rig_transform(cfg)
  return Scene(
    scene_id=scene_id,
    object_ids=tuple(chosen[i] for i in placed),
    object_poses=poses,
    camera_poses={"kinect": kinect, "realsense": kinect @ rig},
    rs_wrt_kn=rig,
  )
