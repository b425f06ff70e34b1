"""The paper's two robot protocols, in simulation: single objects and clutter clearing.

Each attempt closes the loop the robot closes: the tabletop as it is now is rendered
(the benchmark's renderer, :class:`data_tools.render.SceneRenderer`, with the dataset's
lighting and sensor model, :func:`data_tools.sensors.simulate`, depth quantised to mm as
the dataset's PNGs are), the detector runs on that RGB-D frame
(:func:`graspjax.inference.predict_frame`), its best-scored grasp is executed in MuJoCo
(:func:`graspjax.sim.attempt.execute`), and the objects settle under gravity with the
gripper out of the way before the next view.

How the paper counts attempts, and how this module follows it (Gou et al., the real
robot experiments): on single objects, "9 objects ... placed on the table at random place
with random orientation ... 20 experiments for each object", Table III listing 20
*attempts* per object, so one experiment is one placement and one executed grasp, and the
success rate is successes / attempts; in clutter, 4-8 objects are placed and "the best
grasp pose candidate" is found and executed "until all the objects are taken away", with
success rate = number of objects / number of attempts, so every executed grasp counts,
failed ones included, and each attempt plans afresh on what the camera sees then. Here:

* :func:`single_object` (the paper's Table III): each of ``objects`` models (chosen round
  robin over the seen / similar / novel splits) is dropped ``attempts`` times at a random
  pose (uniform orientation, uniform position in a disc of ``drop_radius`` around the
  table centre, lowest point ``drop_height`` above the table), settles, and one grasp is
  attempted (``tries_per_drop = 1``, the paper's count). With ``tries_per_drop > 1`` a
  failed attempt is followed, on the same placement, by another one that starts from a
  fresh frame: the object settles where the failure left it, a new view is rendered
  with new sensor noise, and the detector plans again (never the failed plan's second
  choice); every try counts as an attempt. Success rate = successes / attempts (each
  placement's first success ends it); ``drop_success_rate`` = placements with a success
  / placements.
* :func:`clutter` (Table IV): a benchmark scene's objects at their annotated poses
  settle; then render -> detect -> execute the top grasp -> remove the lifted object ->
  settle -> re-render, until the table is clear, ``consecutive_failures`` attempts in a
  row fail, or ``ceil(attempts_per_object * objects)`` attempts were made (the two limits
  are ours: the paper stops only when the table is clear). A failed attempt is followed
  by a fresh frame and a new plan, as after a success. Success rate = successes /
  attempts (= the paper's objects / attempts when the table is cleared); completion =
  objects lifted / objects.

Objects that fit the gripper (:func:`gripper_fit`): an object *fits* when at least one of
its label grasps is in force closure at the simulation's friction (``0 < mu <=
friction``), free of self-collision, and narrower than the gripper's opening
(``width < 0.1 m``). The label generator sets a width of ``2 * (farther contact offset)
+ 1 cm`` capped at 0.1 m, so a width under the cap means both contacts lie within 4.5 cm
of the grasp centre: the part grasped (the whole object, a handle, a rim) fits between
the open fingers with the label's own 5 mm clearance. Capped labels are left out on
purpose: an object wider than the opening everywhere still gets force-closure labels at
the cap (the contact search starts inside it), and those cannot be executed. The
object's minimum extent across any direction (``min_extent``, of its convex hull) is
reported beside the rule, for a reader to check it. Reports give success on the
objects that fit and on all.

Intervals (:mod:`graspjax.sim.intervals`): the single-object rate resamples objects,
clutter resamples scenes; :func:`pool` pools several runs of different seeds,
resampling seeds and then objects (scenes) within each seed. Attempt-level Wilson
intervals are shown beside them for comparison only.

The camera of each attempt is a camera pose of the scene's recorded trajectory (frame
drawn at random per attempt), so views vary as the benchmark's do. Objects that leave
the table's workspace (``|x|, |y| > workspace`` or below the table top) are removed as
``lost`` and do not count as lifted.

Detector sources: ``avn`` (a trained AVN, :func:`graspjax.inference.load_model`),
``random`` (random orientations + FAS), a comparator of :data:`graspjax.registry.PREDICTORS`
(``pointnet``, ``ggcnn``, ``chu``: its trained workdir, its own decoding; ``--set
detector.KEY=VALUE`` goes to its config, e.g. Fang et al.'s collision detector), and
three oracles built from each object's grasp labels (``grasp_label/XXX_labels.npz``,
``0 < mu <= friction_threshold``, no self-collision) moved to where the object lies now:

* ``gt``: the ground-truth AVH of the current poses, rasterised
  (:func:`graspjax.avn.labels.rasterize_avh`), binary (ties broken by the search's score
  noise), then FAS. Scene-collision labels do not exist for a new arrangement, so none
  are applied: FAS's own collision test against the depth is the only filter
  (``GT-AVH*`` in reports).
* ``gt_friction``: the same AVH weighted by friction (``labels.value=friction``: a cell's
  class scores ``1.1 - mu``, so the most robust labelled orientation is searched first).
* ``oracle_labels`` (:class:`LabelOracle`): the label grasps themselves, no image and no
  search: ranked by friction (lowest ``mu`` first: in force closure at the least
  friction), ties in a seeded random order per attempt, with every grasp dropped whose
  gripper (the metric's finger and palm boxes at the opening the hand comes in with,
  :attr:`graspjax.sim.scene.SimConfig.approach`) reaches below the table top at the grasp
  pose or anywhere on its straight approach from ``standoff``, and, with other objects
  present, whose boxes at the grasp pose hold a point of another object's surface (the
  metric's collision test).

Determinism: every draw comes from ``numpy.random.default_rng([seed, ...])`` keyed by
what it is for (object, attempt, scene), MuJoCo's CPU pipeline and the renderer are
deterministic and the detector's key is derived from the same generators, so a seed
gives the same attempts, bit for bit.
"""

from __future__ import annotations

import dataclasses
import json
import math
import time
from pathlib import Path
from typing import Callable, Sequence

import numpy as np

from graspjax.sim import attempt as attempt_lib
from graspjax.sim import gripper as gripper_lib
from graspjax.sim import scene as scene_lib

REASONS = ("ok", "no_grasp", *[r for r in attempt_lib.REASONS if r not in ("ok", "skipped")])
"""Outcome of a protocol attempt: :data:`graspjax.sim.attempt.REASONS` plus ``no_grasp``
(the detector returned nothing)."""


class ProtocolError(ValueError):
  """Bad input to a protocol (the message names the file or field)."""


@dataclasses.dataclass(frozen=True)
class ProtocolConfig:
  """Settings of the two protocols (SI units).

  Attributes:
    seed: every random draw derives from it.
    objects: single object: how many models (round robin over the splits, seeded).
    attempts: single object: attempts (drops) per model.
    drop_radius: the drop point is uniform in a disc of this radius around the table
      centre, m.
    drop_height: the dropped object's lowest point starts this far above the table, m.
    settle_time: physics time after a drop or an attempt, gripper parked, s.
    consecutive_failures: clutter stops after this many failed attempts in a row.
    attempts_per_object: clutter stops after ``ceil(this * objects)`` attempts.
    workspace: objects whose centre leaves ``|x|, |y| <= workspace`` (m) or sinks below
      the table top are lost.
    min_height: grasps whose centre lies less than this above the table top (m) are
      dropped before the best is chosen, as a robot's workspace filter removes the table
      plane (0: off, the detector's own best grasp is executed).
    tries_per_drop: single object: attempts per placement, each on a fresh frame with a
      new plan, until one succeeds (1: the paper's count, one attempt per placement).
  """

  seed: int = 0
  objects: int = 9
  attempts: int = 20
  drop_radius: float = 0.08
  drop_height: float = 0.03
  settle_time: float = 1.5
  consecutive_failures: int = 3
  attempts_per_object: float = 2.0
  workspace: float = 0.45
  min_height: float = 0.0
  tries_per_drop: int = 1

  def __post_init__(self):
    if not self.min_height >= 0:
      raise ValueError(f"ProtocolConfig.min_height: expected >= 0, got {self.min_height}")
    for name in ("objects", "attempts", "consecutive_failures", "tries_per_drop"):
      if getattr(self, name) < 1:
        raise ValueError(f"ProtocolConfig.{name}: expected >= 1, got {getattr(self, name)}")
    for name in ("drop_radius", "drop_height", "settle_time", "attempts_per_object", "workspace"):
      if not getattr(self, name) > 0:
        raise ValueError(f"ProtocolConfig.{name}: expected > 0, got {getattr(self, name)}")


# ------------------------------------------------------------------ objects and views


@dataclasses.dataclass
class ObjectAsset:
  """What the protocols need of one model: its mesh and texture (rendering) and its
  collision pieces and mass (:class:`graspjax.sim.scene.ObjectModelInfo`)."""

  model_id: int
  split: str
  mesh: object  # trimesh.Trimesh, model frame, m
  albedo: Callable  # model-frame points (M, 3) -> RGB (M, 3) in [0, 1]
  info: scene_lib.ObjectModelInfo
  fit: dict = dataclasses.field(default_factory=dict)  # gripper_fit(); empty: not assessed


def _albedo_fn(model_dir: Path, mesh):
  """The model's texture: the procedural one of ``object.json`` when present, else the
  mesh's vertex colours (nearest vertex)."""
  from graspjax.sim.shapes import read_object_json  # noqa: PLC0415

  info = read_object_json(model_dir)
  if info is not None and "texture" in info.get("spec", {}):
    from data_tools.objects import Texture  # noqa: PLC0415

    tex = Texture(**{k: tuple(v) if isinstance(v, list) else v
                     for k, v in info["spec"]["texture"].items()})
    offset = np.asarray(info.get("center_offset", [0.0, 0.0, 0.0]), np.float64)
    return lambda p: tex.color_at(np.asarray(p, np.float64) + offset)
  colors = getattr(getattr(mesh, "visual", None), "vertex_colors", None)
  if colors is None or len(colors) != len(mesh.vertices):
    return lambda p: np.full((len(p), 3), 0.6, np.float32)
  from scipy.spatial import cKDTree  # noqa: PLC0415

  tree, rgb = cKDTree(np.asarray(mesh.vertices)), np.asarray(colors)[:, :3] / 255.0
  return lambda p: rgb[tree.query(np.asarray(p, np.float64))[1]].astype(np.float32)


def min_extent(points, directions: int = 2000) -> float:
  """Smallest extent of ``points (N, 3)`` along any direction (m): over the normals of their
  convex hull's faces and a Fibonacci lattice of ``directions`` directions (the hull's
  width, to within the lattice's spacing where an edge pair sets it)."""
  from scipy.spatial import ConvexHull  # noqa: PLC0415

  from graspjax.geometry import generate_views  # noqa: PLC0415

  p = np.asarray(points, np.float64).reshape(-1, 3)
  hull = ConvexHull(p)
  v = p[hull.vertices]
  dirs = np.concatenate([hull.equations[:, :3], np.asarray(generate_views(directions))])
  proj = v @ dirs.T
  return float((proj.max(axis=0) - proj.min(axis=0)).min())


def gripper_fit(dataset, model_id: int, mesh, friction: float,
                max_width: float = gripper_lib.OPEN_WIDTH) -> dict:
  """Does a model fit the gripper (the rule of the module docstring)?

  Args:
    dataset: GraspNetDataset (its ``grasp_label/XXX_labels.npz``).
    model_id: the model.
    mesh: its mesh (for ``min_extent``).
    friction: the simulation's friction coefficient.
    max_width: the gripper's opening, m.

  Returns: ``{"fits": bool, "closure_grasps": labels with 0 < mu <= friction and no
  self-collision, "narrow_grasps": those with width < max_width, "min_extent": m}``.
  """
  lab = dataset.grasp_label(int(model_id))
  mu = np.asarray(lab.scores)
  good = (mu > 0) & (mu <= friction + 1e-9) & ~np.asarray(lab.collision)
  width = np.asarray(lab.offsets)[..., 2]
  narrow = good & (width < max_width - 1e-6)
  return {"fits": bool(narrow.any()), "closure_grasps": int(good.sum()),
          "narrow_grasps": int(narrow.sum()),
          "min_extent": min_extent(np.asarray(mesh.vertices))}


def load_asset(dataset, model_id: int, sim_cfg: scene_lib.SimConfig,
               cache_dir=None) -> ObjectAsset:
  """:class:`ObjectAsset` of ``models/XXX`` (ProtocolError naming a missing file), with its
  :func:`gripper_fit` at ``sim_cfg.friction`` when the model has a grasp label.

  The mesh is :func:`graspjax.sim.shapes.load_mesh`'s (``textured.obj`` when the
  ``.ply`` holds points only); ``cache_dir`` is the decomposition cache.
  """
  from graspjax.data.graspnet import DatasetError  # noqa: PLC0415
  from graspjax.sim.shapes import ShapeError, load_mesh, read_object_json  # noqa: PLC0415

  try:
    paths = dataset.model_paths(int(model_id))
    info = scene_lib.object_model_info(paths.ply, sim_cfg, cache_dir)
    mesh, _ = load_mesh(paths.ply)
  except (DatasetError, ShapeError) as e:
    raise ProtocolError(str(e)) from None
  spec = (read_object_json(paths.ply.parent) or {}).get("spec", {})
  try:
    fit = gripper_fit(dataset, int(model_id), mesh, sim_cfg.friction)
  except (DatasetError, FileNotFoundError):
    fit = {}
  return ObjectAsset(int(model_id), str(spec.get("split", "unknown")), mesh,
                     _albedo_fn(paths.ply.parent, mesh), info, fit)


def choose_objects(dataset, count: int, seed: int) -> list[int]:
  """``count`` model ids (all when fewer): round robin over the splits recorded in the
  models' ``object.json`` (train = seen, similar, novel; then any other), each split's
  models in a seeded random order, as the paper picked objects of each difficulty."""
  from graspjax.sim.shapes import read_object_json  # noqa: PLC0415

  models = sorted(int(p.name) for p in (Path(dataset.root) / "models").iterdir()
                  if p.is_dir() and p.name.isdigit())
  if not models:
    raise ProtocolError(f"{Path(dataset.root) / 'models'}: no models")
  by_split: dict[str, list[int]] = {}
  for m in models:
    info = read_object_json(Path(dataset.root) / "models" / f"{m:03d}") or {}
    by_split.setdefault(str(info.get("spec", {}).get("split", "other")), []).append(m)
  order = [s for s in ("train", "similar", "novel") if s in by_split]
  order += sorted(s for s in by_split if s not in order)
  rng = np.random.default_rng([seed, 1])
  queues = [list(rng.permutation(by_split[s])) for s in order]
  out = []
  while len(out) < count and any(queues):
    for q in queues:
      if q and len(out) < count:
        out.append(int(q.pop(0)))
  return out


@dataclasses.dataclass
class View:
  """The camera the protocols render from: intrinsics, image size and the recorded
  camera poses (camera -> table) of one scene."""

  K: np.ndarray  # (3, 3)
  hw: tuple  # (H, W)
  poses: np.ndarray  # (F, 4, 4) camera -> table

  @classmethod
  def of_scene(cls, dataset, scene: int) -> "View":
    cams = np.asarray(dataset.camera_poses(scene), np.float64)
    poses = np.asarray(dataset.cam0_wrt_table(scene), np.float64)[None] @ cams
    rgb = dataset.rgb(scene, 0)
    return cls(np.asarray(dataset.camK(scene), np.float64), tuple(rgb.shape[:2]), poses)


def dataset_render_config(root):
  """``(RenderConfig, SensorConfig)`` of a dataset (its ``dataset.json``; the defaults
  when it has none)."""
  from data_tools.render import RenderConfig  # noqa: PLC0415
  from data_tools.sensors import SensorConfig  # noqa: PLC0415

  from graspjax import config as config_lib  # noqa: PLC0415

  path = Path(root) / "dataset.json"
  if not path.is_file():
    return RenderConfig(), SensorConfig()
  cfg = json.loads(path.read_text()).get("config", {})
  render = config_lib.from_dict(RenderConfig, cfg["render"]) if "render" in cfg else RenderConfig()
  sensors = (config_lib.from_dict(SensorConfig, cfg["sensors"]) if "sensors" in cfg
             else SensorConfig())
  return render, sensors


def render_frame(assets: Sequence[ObjectAsset], poses, cam_to_world, view: View, camera: str,
                 render_cfg, sensor_cfg, scene_rng_seed,
                 frame_rng) -> tuple[np.ndarray, np.ndarray]:
  """RGB-D of the tabletop now, as the dataset's sensor would record it.

  Args:
    assets, poses: the objects present and their ``(O, 4, 4)`` model -> table poses.
    cam_to_world: ``(4, 4)`` the camera.
    view: :class:`View` (K, image size).
    camera: ``kinect`` | ``realsense`` (colour response and depth model).
    render_cfg, sensor_cfg: the dataset's configs (:func:`dataset_render_config`).
    scene_rng_seed: seed of the lights and table texture (fixed per episode).
    frame_rng: Generator of this frame's pixel and depth noise.

  Returns: ``(rgb uint8 (H, W, 3), depth float32 (H, W) m, 0 = invalid, mm steps)``.
  """
  from data_tools import render, sensors  # noqa: PLC0415

  poses = np.asarray(poses, np.float64).reshape(-1, 4, 4)
  r = render.SceneRenderer([a.mesh for a in assets], poses, [a.albedo for a in assets],
                           np.random.default_rng(scene_rng_seed), render_cfg)
  fr = r.render(np.asarray(cam_to_world, np.float64), view.K, view.hw, camera, frame_rng)
  depth = sensors.simulate(camera, fr, view.K, frame_rng, sensor_cfg)
  depth = sensors.depth_to_png_mm(depth).astype(np.float32) / 1000.0
  return fr.rgb, depth


# --------------------------------------------------------------------------- detectors


class _GroundTruthModel:
  """Duck-typed AVN for :func:`graspjax.inference.predict_frame` whose AVH is the
  ground truth of the current poses (see the module docstring)."""

  def __init__(self, dataset, config):
    self.dataset, self.dump_config = dataset, config
    # the rows of the per-scene tables `graspjax labels build` writes (TableConfig's
    # default), or more when the labels ask for a looser threshold
    self.friction_threshold = max(0.4, float(config.labels.friction_threshold))
    self.config = _ImageSize(tuple(config.image_wh))
    self._labels: dict[int, tuple] = {}
    self.table, self.cam_to_world = None, None

  def _label(self, model_id: int):
    if model_id not in self._labels:
      lab = self.dataset.grasp_label(int(model_id))
      self._labels[model_id] = (np.asarray(lab["points"]), np.asarray(lab["offsets"]),
                                np.asarray(lab["scores"]), np.asarray(lab["collision"]))
    return self._labels[model_id]

  def set_state(self, model_ids, poses, cam_to_world) -> None:
    """The objects (model ids, ``(O, 4, 4)`` model -> table) and the camera of the next frame."""
    from graspjax.avn import labels as labels_lib  # noqa: PLC0415
    from graspjax.data import tables  # noqa: PLC0415

    labels = [self._label(int(m)) for m in model_ids]
    scol = [np.zeros(lab[2].shape, bool) for lab in labels]
    arrays = tables.build_table_arrays(
      np.asarray(model_ids), np.asarray(poses, np.float32), labels, scol,
      tables.TableConfig(friction_threshold=self.friction_threshold), where="protocol state")
    t = tables.expand_table(arrays)
    size = 1 << max(4, int(np.ceil(np.log2(max(int(t.mask.shape[0]), 1)))))
    self.table, self.cam_to_world = labels_lib.pad_table(t, size), np.asarray(cam_to_world)

  def predict_avh(self, rgb_n, depth_n, K_n):
    import jax.numpy as jnp  # noqa: PLC0415

    from graspjax.avn import labels as labels_lib  # noqa: PLC0415

    lc = self.dump_config.labels
    return labels_lib.rasterize_avh(self.table, jnp.asarray(self.cam_to_world, jnp.float32),
                                    jnp.asarray(K_n), (depth_n.shape[0], depth_n.shape[1]), lc,
                                    jnp.asarray(depth_n) if lc.visibility else None)


TABLE_CLEARANCE = 0.001
"""m: :class:`LabelOracle` keeps a grasp only when every gripper box stays this far above
the table top (MuJoCo counts touching as contact)."""


def lowest_gripper_point(rotations, translations, width, depth) -> np.ndarray:
  """``(N,)`` lowest world ``z`` of the gripper's finger and palm boxes (the metric's,
  :func:`graspjax.gripper.boxes`) at each pose, m.

  The union of the two fingers and the palm spans ``x in [-(b + f), d]``, ``|y| <= w/2 +
  f``, ``|z| <= h/2`` in the gripper frame and holds every corner of that box (the
  fingertips' outer corners and the palm's back corners), so the lowest point of the
  union is the lowest corner of the box: ``t_z + sum_k min(R[2, k] lo_k, R[2, k] hi_k)``.

  Args:
    rotations: ``(N, 3, 3)`` gripper -> world; translations: ``(N, 3)`` m; width, depth:
      ``(N,)`` or scalars, m (width: the opening the hand has there).
  """
  from graspjax.gripper import DEPTH_BASE, FINGER_WIDTH, HEIGHT  # noqa: PLC0415

  R = np.asarray(rotations, np.float64).reshape(-1, 3, 3)
  t = np.asarray(translations, np.float64).reshape(-1, 3)
  n = len(R)
  w = np.broadcast_to(np.asarray(width, np.float64), (n,))
  d = np.broadcast_to(np.asarray(depth, np.float64), (n,))
  lo = np.stack([np.full(n, -(DEPTH_BASE + FINGER_WIDTH)), -(w / 2 + FINGER_WIDTH),
                 np.full(n, -HEIGHT / 2)], 1)
  hi = np.stack([d, w / 2 + FINGER_WIDTH, np.full(n, HEIGHT / 2)], 1)
  rz = R[:, 2, :]
  return t[:, 2] + np.minimum(rz * lo, rz * hi).sum(axis=1)


class LabelOracle:
  """The ``oracle_labels`` source: the objects' label grasps where they lie now, ranked by
  friction and filtered against the table (and the other objects), best first.

  Args:
    dataset: GraspNetDataset (``grasp_label/XXX_labels.npz``, the models' meshes).
    friction_threshold: keep labels with ``0 < mu <= friction_threshold`` (default: the
      simulation's friction, so every kept grasp is in force closure there).
    sim_cfg: :class:`graspjax.sim.scene.SimConfig`: its ``approach`` sets the opening the
      boxes are checked with (the full opening for ``open``, the grasp's width for
      ``grasp_width``), its ``standoff`` the start of the approach.
    top: at most this many grasps are returned.
    surface_points: points sampled on each other object's surface for the collision test.
  """

  def __init__(self, dataset, friction_threshold: float | None = None,
               sim_cfg: scene_lib.SimConfig = scene_lib.SimConfig(), top: int = 20,
               surface_points: int = 3000):
    self.dataset, self.sim_cfg, self.top = dataset, sim_cfg, int(top)
    self.friction_threshold = float(sim_cfg.friction if friction_threshold is None
                                    else friction_threshold)
    self.surface_points = int(surface_points)
    self._grasps: dict[int, np.ndarray] = {}
    self._surfaces: dict[int, np.ndarray] = {}

  def model_grasps(self, model_id: int) -> np.ndarray:
    """``(K, 17)`` float32 label grasps of a model in its own frame (``0 < mu <=
    friction_threshold``, no self-collision; score ``1.1 - mu``), cached."""
    from graspjax.data import graspnet  # noqa: PLC0415

    m = int(model_id)
    if m not in self._grasps:
      lab = self.dataset.grasp_label(m)
      mu = np.asarray(lab.scores)
      keep = (mu > 0) & (mu <= self.friction_threshold + 1e-9) & ~np.asarray(lab.collision)
      p_idx, v_idx = np.nonzero(keep)[:2]
      # the dataset's own label -> grasp conversion (graspnetAPI's loadGrasp), in the
      # model frame
      self._grasps[m] = graspnet._label_rows(np.asarray(lab.points)[p_idx], v_idx,
                                             np.asarray(lab.offsets)[keep], mu[keep], np.eye(4),
                                             m, lab.shape[1])
    return self._grasps[m]

  def _surface(self, model_id: int) -> np.ndarray:
    """``(P, 3)`` points on a model's surface (model frame), sampled once, seeded."""
    import trimesh  # noqa: PLC0415

    from graspjax.sim.shapes import load_mesh  # noqa: PLC0415

    m = int(model_id)
    if m not in self._surfaces:
      mesh, _ = load_mesh(self.dataset.model_paths(m).ply)
      pts, _ = trimesh.sample.sample_surface(mesh, self.surface_points, seed=0)
      self._surfaces[m] = np.concatenate([np.asarray(mesh.vertices), pts]).astype(np.float32)
    return self._surfaces[m]

  def world_grasps(self, model_ids, poses) -> np.ndarray:
    """``(K, 17)`` float64 label grasps of every object at ``poses (O, 4, 4)`` (model ->
    table), object id column = the object's index in ``model_ids``."""
    out = []
    for o, (m, pose) in enumerate(zip(model_ids, np.asarray(poses, np.float64))):
      g = self.model_grasps(int(m)).astype(np.float64)
      if not len(g):
        continue
      w = g.copy()
      w[:, 4:13] = (pose[:3, :3] @ g[:, 4:13].reshape(-1, 3, 3)).reshape(-1, 9)
      w[:, 13:16] = g[:, 13:16] @ pose[:3, :3].T + pose[:3, 3]
      w[:, 16] = o
      out.append(w)
    return np.concatenate(out) if out else np.zeros((0, 17))

  def opening(self, widths) -> np.ndarray:
    """The opening the hand has at the grasp pose for grasps of these ``widths``."""
    from graspjax.sim.gripper import OPEN_WIDTH  # noqa: PLC0415

    widths = np.clip(np.asarray(widths, np.float64), 0.0, OPEN_WIDTH)
    return np.full_like(widths, OPEN_WIDTH) if self.sim_cfg.approach == "open" else widths

  def clear_of_table(self, rows) -> np.ndarray:
    """bool ``(K,)``: world rows whose boxes stay above the table at the grasp pose and at
    the approach's start (``standoff`` back along the approach; the swept boxes' lowest
    point is at one of the two ends)."""
    R = rows[:, 4:13].reshape(-1, 3, 3)
    t = rows[:, 13:16]
    w, d = self.opening(rows[:, 1]), rows[:, 3]
    start = t - self.sim_cfg.standoff * R[:, :, 0]
    return ((lowest_gripper_point(R, t, w, d) > TABLE_CLEARANCE)
            & (lowest_gripper_point(R, start, w, d) > TABLE_CLEARANCE))

  def clear_of_others(self, rows, model_ids, poses) -> np.ndarray:
    """bool ``(K,)``: world rows whose boxes (at the opening the hand has) hold no surface
    point of an object other than their own (the metric's collision test)."""
    from graspjax.evaluation.collision import gripper_collision  # noqa: PLC0415

    poses = np.asarray(poses, np.float64)
    ok = np.ones(len(rows), bool)
    if len(model_ids) < 2 or not len(rows):
      return ok
    clouds = [self._surface(int(m)) @ p[:3, :3].T.astype(np.float32) + p[:3, 3].astype(np.float32)
              for m, p in zip(model_ids, poses)]
    owner = np.rint(rows[:, 16]).astype(np.int64)
    for o in range(len(model_ids)):
      sel = np.flatnonzero(owner == o)
      if not len(sel):
        continue
      others = np.concatenate([c for k, c in enumerate(clouds) if k != o])
      coll, _ = gripper_collision(others, rows[sel, 4:13].reshape(-1, 3, 3).astype(np.float32),
                                  rows[sel, 13:16].astype(np.float32),
                                  self.opening(rows[sel, 1]).astype(np.float32),
                                  rows[sel, 3].astype(np.float32))
      ok[sel] = ~np.asarray(coll)
    return ok

  def __call__(self, rgb, depth, K, model_ids, poses, cam_to_world, seed: int) -> np.ndarray:
    """``(<= top, 17)`` float32 camera-frame grasps, best first (object id column: the
    model id); the image is not looked at."""
    rows = self.world_grasps(model_ids, poses)
    rows = rows[self.clear_of_table(rows)]
    rng = np.random.default_rng(int(seed))
    mu = 1.1 - rows[:, 0].astype(np.float32)
    order = np.lexsort((rng.random(len(rows)), mu))  # lowest mu first, ties at random
    rows = rows[order]
    kept = []
    for start in range(0, len(rows), 256):  # the collision test only as far as needed
      chunk = rows[start:start + 256]
      kept.append(chunk[self.clear_of_others(chunk, model_ids, poses)])
      if sum(len(k) for k in kept) >= self.top:
        break
    rows = np.concatenate(kept)[:self.top] if kept else np.zeros((0, 17))
    if len(rows):
      rows[:, 16] = np.asarray(model_ids)[np.rint(rows[:, 16]).astype(np.int64)]
    inv = np.linalg.inv(np.asarray(cam_to_world, np.float64))
    cam = rows.copy()
    cam[:, 4:13] = (inv[:3, :3] @ rows[:, 4:13].reshape(-1, 3, 3)).reshape(-1, 9)
    cam[:, 13:16] = rows[:, 13:16] @ inv[:3, :3].T + inv[:3, 3]
    return cam.astype(np.float32)


@dataclasses.dataclass(frozen=True)
class _Data:
  image_wh: tuple


@dataclasses.dataclass(frozen=True)
class _ImageSize:
  image_wh: tuple

  @property
  def data(self):
    return _Data(self.image_wh)


class Detector:
  """The grasp detector of an attempt: ``detector(rgb, depth, K, model_ids, poses,
  cam_to_world, seed) -> (N, 17)`` camera-frame grasps, best first.

  Args:
    source: ``avn`` | ``gt`` | ``gt_friction`` | ``oracle_labels`` | ``random`` | a
      comparator of :data:`graspjax.registry.PREDICTORS` (see the module docstring).
    dataset: the GraspNetDataset (the oracles: its grasp labels).
    camera: the dataset camera.
    checkpoint: ``avn`` or a comparator: the training workdir.
    overrides: ``KEY=VALUE`` detector overrides (as ``graspjax dump --set``; a
      comparator's go to its own config; ``oracle_labels``: ``friction_threshold``,
      ``top``).
    image_wh: network size of ``gt`` / ``random`` (``avn`` takes its model's).
    sim_cfg: the simulation's settings (``oracle_labels``: friction, approach, standoff).
  """

  def __init__(self, source: str, dataset, camera: str, checkpoint=None, overrides=(),
               image_wh=(384, 288), sim_cfg: scene_lib.SimConfig = scene_lib.SimConfig()):
    from graspjax import inference  # noqa: PLC0415
    from graspjax import registry as models  # noqa: PLC0415

    sources = ("avn", "gt", "gt_friction", "oracle_labels", "random", *sorted(models.PREDICTORS))
    if source not in sources:
      raise ProtocolError(f"source: expected one of {' | '.join(sources)}, got {source!r}")
    self.source = source
    self.model = None
    self.predict = None
    self.oracle = None
    if source == "oracle_labels":
      known = {"friction_threshold": float, "top": int}
      kw = {}
      for o in overrides:
        key, _, value = o.partition("=")
        if key not in known:
          raise ProtocolError(f"--set detector.{key}: source oracle_labels takes "
                              f"{' | '.join(known)}")
        kw[key] = known[key](value)
      self.oracle = LabelOracle(dataset, sim_cfg=sim_cfg, **kw)
      self.config = None
      return
    if source == "gt_friction":  # the ground-truth AVH, each class valued 1.1 - mu
      source, overrides = "gt", ["labels.value=friction", *overrides]
    if source == "avn" or source in models.PREDICTORS:
      if not checkpoint:
        raise ProtocolError(f"source {source} needs --checkpoint (a training workdir)")
    if source == "avn":
      self.model = inference.load_model(checkpoint)
    self.config = inference.resolve_dump_config(
      source, camera, overrides, model_config=self.model.config if self.model else None,
      image_wh=tuple(image_wh))
    if source in models.PREDICTORS:  # loaded once, not per attempt
      self.predict = models.predictor(source, checkpoint, self.config.predictor_set)
    if source == "gt":
      self.model = _GroundTruthModel(dataset, self.config)

  def __call__(self, rgb, depth, K, model_ids, poses, cam_to_world, seed: int) -> np.ndarray:
    from graspjax import inference  # noqa: PLC0415

    if self.oracle is not None:
      rows = self.oracle(rgb, depth, K, model_ids, poses, cam_to_world, seed)
      return rows[np.argsort(-rows[:, 0], kind="stable")]
    if isinstance(self.model, _GroundTruthModel):
      self.model.set_state(model_ids, poses, cam_to_world)
    if self.predict is not None:
      rows = self.predict(rgb, depth, np.asarray(K, np.float64))
    else:
      config = dataclasses.replace(self.config, seed=int(seed))
      rows = inference.predict_frame(rgb, depth, K, config, model=self.model)
    rows = np.asarray(rows, np.float32).reshape(-1, 17)
    return rows[np.argsort(-rows[:, 0], kind="stable")]


# ---------------------------------------------------------------------------- physics


def object_poses(sim) -> np.ndarray:
  """``(O, 4, 4)`` current model -> table poses of a :class:`graspjax.sim.scene.Scene`."""
  import mujoco  # noqa: PLC0415

  out = np.tile(np.eye(4), (len(sim.object_bodies), 1, 1))
  mat = np.zeros(9)
  for o, adr in enumerate(sim._object_qpos):
    out[o, :3, 3] = sim.data.qpos[adr : adr + 3]
    mujoco.mju_quat2Mat(mat, sim.data.qpos[adr + 3 : adr + 7])
    out[o, :3, :3] = mat.reshape(3, 3)
  return out


def build_sim(assets: Sequence[ObjectAsset], poses, sim_cfg: scene_lib.SimConfig):
  """A compiled :class:`graspjax.sim.scene.Scene` of these objects at ``poses``."""
  return scene_lib.Scene([a.info for a in assets], np.asarray(poses, np.float64).reshape(-1, 4, 4),
                         sim_cfg, [a.model_id for a in assets])


def settle(sim, poses, seconds: float) -> np.ndarray:
  """Let the objects, released at rest at ``poses (O, 4, 4)``, move under gravity for
  ``seconds`` with the gripper parked far above; returns their poses after."""
  import mujoco  # noqa: PLC0415

  m, d, ids = sim.model, sim.data, sim.gripper
  sim.set_object_poses(poses)
  m.body_pos[ids.lift_body] = (0.0, 0.0, gripper_lib.PARK_HEIGHT)
  mujoco.mj_resetData(m, d)
  for _ in range(int(round(seconds / m.opt.timestep))):
    mujoco.mj_step(m, d)
  return object_poses(sim)


def on_table(assets: Sequence[ObjectAsset], poses, workspace: float) -> np.ndarray:
  """bool ``(O,)``: centre of mass within ``|x|, |y| <= workspace`` and above the table
  top."""
  poses = np.asarray(poses, np.float64).reshape(-1, 4, 4)
  com = np.stack([p[:3, :3] @ a.info.com + p[:3, 3] for a, p in zip(assets, poses)]) \
    if len(assets) else np.zeros((0, 3))
  return (np.abs(com[:, 0]) <= workspace) & (np.abs(com[:, 1]) <= workspace) & (com[:, 2] > 0)


def random_rotation(rng: np.random.Generator) -> np.ndarray:
  """A uniformly distributed rotation ``(3, 3)`` (normalised Gaussian quaternion)."""
  q = rng.normal(size=4)
  w, x, y, z = q / np.linalg.norm(q)
  return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                   [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                   [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def drop_pose(asset: ObjectAsset, rng: np.random.Generator, cfg: ProtocolConfig) -> np.ndarray:
  """``(4, 4)`` model -> table pose of a drop: uniform orientation, uniform point of the
  disc of ``drop_radius``, lowest vertex ``drop_height`` above the table."""
  R = random_rotation(rng)
  r = cfg.drop_radius * math.sqrt(rng.uniform())
  a = rng.uniform(0.0, 2 * math.pi)
  lowest = float((np.asarray(asset.mesh.vertices) @ R.T)[:, 2].min())
  pose = np.eye(4)
  pose[:3, :3] = R
  pose[:3, 3] = (r * math.cos(a), r * math.sin(a), cfg.drop_height - lowest)
  return pose


# ----------------------------------------------------------------------------- attempts


@dataclasses.dataclass
class Episode:
  """The shared parts of a protocol run: dataset, camera, detector and settings."""

  dataset: object
  camera: str
  detector: Detector
  view: View
  cfg: ProtocolConfig
  sim_cfg: scene_lib.SimConfig
  render_cfg: object
  sensor_cfg: object
  cache_dir: object = None  # the decomposition cache (graspjax.sim.shapes.coacd_pieces)

  def attempt(self, sim, assets, poses, rng: np.random.Generator, scene_seed) -> dict:
    """One attempt on the objects ``assets`` at ``poses`` (``sim`` holds exactly them):
    render from a random recorded view, detect, execute the best grasp.

    Returns: ``{"view", "detected" (grasps returned), "grasps" (left after
    ``min_height``), "score", "success", "reason", "object" (scene index of the lifted
    object, -1 none), "model_id", "rise", "seconds"}``; ``sim.data`` holds the state
    after the attempt.
    """
    t0 = time.perf_counter()
    view = int(rng.integers(len(self.view.poses)))
    cam = self.view.poses[view]
    rgb, depth = render_frame(assets, poses, cam, self.view, self.camera, self.render_cfg,
                              self.sensor_cfg, scene_seed, rng)
    rows = self.detector(rgb, depth, self.view.K, [a.model_id for a in assets], poses, cam,
                         int(rng.integers(2**31)))
    detected = len(rows)
    R, t = attempt_lib.grasp_to_world(rows, cam)
    if self.cfg.min_height > 0:
      keep = t[:, 2] >= self.cfg.min_height
      rows, R, t = rows[keep], R[keep], t[keep]
    rec = {"view": view, "detected": int(detected), "grasps": int(len(rows)), "score": None,
           "success": False, "reason": "no_grasp", "object": -1, "model_id": -1, "rise": 0.0}
    if len(rows):
      sim.set_object_poses(poses)
      out = attempt_lib.execute(sim, R[0], t[0], float(rows[0, 1]), float(rows[0, 3]))
      rec.update(score=float(rows[0, 0]), success=bool(out.success), reason=out.reason,
                 object=int(out.object) if out.success else -1,
                 model_id=int(assets[out.object].model_id) if out.success else -1,
                 rise=float(out.rise))
    rec["seconds"] = time.perf_counter() - t0
    return rec


def make_episode(dataset, camera: str, detector: Detector, view_scene: int,
                 cfg: ProtocolConfig = ProtocolConfig(),
                 sim_cfg: scene_lib.SimConfig = scene_lib.SimConfig(),
                 cache_dir=None) -> Episode:
  """An :class:`Episode` rendering from the recorded cameras of ``view_scene``."""
  render_cfg, sensor_cfg = dataset_render_config(dataset.root)
  return Episode(dataset, camera, detector, View.of_scene(dataset, view_scene), cfg, sim_cfg,
                 render_cfg, sensor_cfg, cache_dir)


def _rate(successes: int, attempts: int):
  return successes / attempts if attempts else None


def _fits(asset: ObjectAsset):
  """``True`` / ``False`` when assessed (:func:`gripper_fit`), ``None`` without a label."""
  return asset.fit.get("fits") if asset.fit else None


def single_object(ep: Episode, model_ids: Sequence[int] | None = None, progress=None) -> dict:
  """The single-object protocol (see the module docstring for how attempts are counted).

  Args:
    ep: :class:`Episode`.
    model_ids: the models (default :func:`choose_objects` of ``ep.cfg.objects``).
    progress: optional callable, called once per attempt with its record.

  Returns: ``{"protocol": "single_object", "objects": [{"model_id", "split", "fits",
  "fit", "attempts", "successes", "success_rate", "drops", "drop_successes", "records":
  [...]}], "attempts", "successes", "success_rate", "drops", "drop_success_rate",
  "intervals", "reasons", "seconds"}``; each record has ``drop`` (placement index),
  ``try`` (0 for a placement's first attempt) and ``attempt`` (index over the object's
  attempts); ``intervals`` is :func:`summary_intervals`.
  """
  cfg = ep.cfg
  model_ids = list(model_ids) if model_ids is not None else choose_objects(ep.dataset, cfg.objects,
                                                                          cfg.seed)
  start = time.perf_counter()
  objects = []
  for m in model_ids:
    asset = load_asset(ep.dataset, m, ep.sim_cfg, ep.cache_dir)
    sim = None
    records = []
    drop_ok = 0
    for a in range(cfg.attempts):
      rng = np.random.default_rng([cfg.seed, 2, int(m), a])
      for _ in range(10):  # a drop that leaves the workspace is redrawn
        pose = drop_pose(asset, rng, cfg)
        sim = sim or build_sim([asset], [pose], ep.sim_cfg)
        poses = settle(sim, [pose], cfg.settle_time)
        if on_table([asset], poses, cfg.workspace).all():
          break
      else:
        raise ProtocolError(f"model {m:03d}: 10 drops in a row left the workspace")
      for k in range(cfg.tries_per_drop):
        if k:  # a fresh frame: the object settles where the failed attempt left it
          poses = settle(sim, object_poses(sim), cfg.settle_time)
          if not on_table([asset], poses, cfg.workspace).all():
            break
        seed = [cfg.seed, 3, int(m)] if k == 0 else [cfg.seed, 3, int(m), a, k]
        rec = ep.attempt(sim, [asset], poses, rng, seed)
        rec.update(model_id=int(m), attempt=len(records), drop=a, **{"try": k})
        records.append(rec)
        if progress is not None:
          progress(rec)
        if rec["success"]:
          drop_ok += 1
          break
    ok = sum(r["success"] for r in records)
    objects.append({"model_id": int(m), "split": asset.split, "fits": _fits(asset),
                    "fit": asset.fit, "attempts": len(records), "successes": ok,
                    "success_rate": _rate(ok, len(records)), "drops": cfg.attempts,
                    "drop_successes": drop_ok, "records": records})
  attempts = sum(o["attempts"] for o in objects)
  successes = sum(o["successes"] for o in objects)
  drops = sum(o["drops"] for o in objects)
  reasons = {r: sum(rec["reason"] == r for o in objects for rec in o["records"]) for r in REASONS}
  result = {"protocol": "single_object", "objects": objects, "attempts": attempts,
            "successes": successes, "success_rate": _rate(successes, attempts), "drops": drops,
            "drop_success_rate": _rate(sum(o["drop_successes"] for o in objects), drops),
            "reasons": reasons, "seconds": time.perf_counter() - start}
  result["intervals"] = summary_intervals(result)
  return result


def clutter(ep: Episode, scene: int, progress=None) -> dict:
  """Clear one benchmark scene (see the module docstring).

  Returns: ``{"scene", "objects" (model ids), "fits" (per object, :func:`gripper_fit`),
  "attempts", "successes", "success_rate", "lifted" (model ids, in order), "lost",
  "remaining", "completion" (lifted / objects), "cleared", "stop" ('cleared' |
  'consecutive_failures' | 'attempt_limit'), "records", "seconds"}``.
  """
  cfg = ep.cfg
  start = time.perf_counter()
  ids, poses_cam = ep.dataset.object_poses(scene, 0)
  world = scene_lib.frame_to_world(ep.dataset, scene, 0) @ np.asarray(poses_cam, np.float64)
  assets = [load_asset(ep.dataset, int(m), ep.sim_cfg, ep.cache_dir) for m in ids]
  fits = [_fits(a) for a in assets]
  n = len(assets)
  limit = int(math.ceil(cfg.attempts_per_object * n))
  sim = build_sim(assets, world, ep.sim_cfg)
  poses = settle(sim, world, cfg.settle_time)
  lifted, lost, records = [], [], []
  fails = 0
  stop = "cleared"

  def drop_lost(assets, poses, sim):
    keep = on_table(assets, poses, cfg.workspace)
    if keep.all():
      return assets, poses, sim
    lost.extend(a.model_id for a, k in zip(assets, keep) if not k)
    assets = [a for a, k in zip(assets, keep) if k]
    poses = poses[keep]
    return assets, poses, (build_sim(assets, poses, ep.sim_cfg) if assets else None)

  assets, poses, sim = drop_lost(assets, poses, sim)
  while assets:
    if len(records) >= limit:
      stop = "attempt_limit"
      break
    if fails >= cfg.consecutive_failures:
      stop = "consecutive_failures"
      break
    rng = np.random.default_rng([cfg.seed, 4, int(scene), len(records)])
    rec = ep.attempt(sim, assets, poses, rng, [cfg.seed, 5, int(scene)])
    rec["attempt"] = len(records)
    records.append(rec)
    if progress is not None:
      progress(rec)
    after = object_poses(sim)
    if rec["success"]:
      fails = 0
      lifted.append(rec["model_id"])
      keep = np.arange(len(assets)) != rec["object"]
      assets, after = [a for a, k in zip(assets, keep) if k], after[keep]
      sim = build_sim(assets, after, ep.sim_cfg) if assets else None
    else:
      fails += 1
    if assets:  # the next attempt plans on a fresh frame of the table as it is now
      poses = settle(sim, after, cfg.settle_time)
      assets, poses, sim = drop_lost(assets, poses, sim)
  successes = sum(r["success"] for r in records)
  return {"scene": int(scene), "objects": [int(m) for m in ids], "fits": fits,
          "attempts": len(records), "successes": successes,
          "success_rate": _rate(successes, len(records)), "lifted": lifted, "lost": lost,
          "remaining": [a.model_id for a in assets], "completion": len(lifted) / n if n else None,
          "cleared": not assets, "stop": stop, "limit": limit, "records": records,
          "seconds": time.perf_counter() - start}


def clutter_protocol(ep_for_scene: Callable[[int], Episode], scenes: Sequence[int],
                     progress=None) -> dict:
  """:func:`clutter` on each scene; totals as the paper reports them.

  Args:
    ep_for_scene: scene id -> its :class:`Episode` (views of that scene).
    scenes: scene ids.

  Returns: ``{"protocol": "clutter", "scenes": [per-scene results], "attempts",
  "successes", "success_rate" (successes / attempts), "objects", "lifted", "completion"
  (lifted / objects), "fitting_objects", "fitting_lifted", "fitting_completion" (over the
  objects that fit the gripper), "cleared" (scenes cleared), "intervals", "reasons",
  "seconds"}``.
  """
  start = time.perf_counter()
  results = [clutter(ep_for_scene(int(s)), int(s), progress) for s in scenes]
  attempts = sum(r["attempts"] for r in results)
  successes = sum(r["successes"] for r in results)
  objects = sum(len(r["objects"]) for r in results)
  lifted = sum(len(r["lifted"]) for r in results)
  fit_objects = sum(bool(f) for r in results for f in r["fits"])
  fit_lifted = sum(bool(f) for r in results for m, f in zip(r["objects"], r["fits"])
                   if m in r["lifted"])
  reasons = {x: sum(rec["reason"] == x for r in results for rec in r["records"]) for x in REASONS}
  result = {"protocol": "clutter", "scenes": results, "attempts": attempts,
            "successes": successes, "success_rate": _rate(successes, attempts),
            "objects": objects, "lifted": lifted,
            "completion": lifted / objects if objects else None,
            "fitting_objects": fit_objects, "fitting_lifted": fit_lifted,
            "fitting_completion": fit_lifted / fit_objects if fit_objects else None,
            "cleared": sum(r["cleared"] for r in results), "reasons": reasons,
            "seconds": time.perf_counter() - start}
  result["intervals"] = summary_intervals(result)
  return result


# ---------------------------------------------------------------------------- intervals


def units(result: dict, fitting_only: bool = False) -> tuple[np.ndarray, np.ndarray]:
  """The resampling units of a protocol result: ``(successes (U,), attempts (U,))`` per
  object (single object) or per scene (clutter: successes are objects lifted, so the
  ratio is the success rate; ``fitting_only``: per scene, the objects that fit and
  how many of them were lifted, so the ratio is the completion over them)."""
  if result["protocol"] == "single_object":
    objs = [o for o in result["objects"] if o.get("fits") or not fitting_only]
    return (np.array([o["successes"] for o in objs], np.float64),
            np.array([o["attempts"] for o in objs], np.float64))
  scenes = result["scenes"]
  if not fitting_only:
    return (np.array([r["successes"] for r in scenes], np.float64),
            np.array([r["attempts"] for r in scenes], np.float64))
  fit = [[m for m, f in zip(r["objects"], r["fits"]) if f] for r in scenes]
  return (np.array([sum(m in r["lifted"] for m in ms) for r, ms in zip(scenes, fit)], np.float64),
          np.array([len(ms) for ms in fit], np.float64))


def summary_intervals(result: dict, level: float = 0.95) -> dict:
  """Intervals of one protocol run: ``{"all": ..., "fitting": ...}``, each
  :func:`graspjax.sim.intervals.rate_interval` over the run's units (objects or scenes;
  for clutter ``fitting`` is the completion over the objects that fit), plus
  ``"wilson"``: the attempt-level interval of the whole run, for comparison."""
  from graspjax.sim import intervals  # noqa: PLC0415

  out = {}
  for name, fitting in (("all", False), ("fitting", True)):
    s, n = units(result, fitting)
    out[name] = intervals.rate_interval(s, n, level=level)
  out["wilson"] = intervals.wilson_interval(int(result["successes"]), int(result["attempts"]),
                                            level)
  return out


def pool(results: Sequence[dict], level: float = 0.95, seed: int = 0) -> dict:
  """Pool protocol runs of one protocol and detector over seeds.

  Args:
    results: the runs' ``protocol.json`` contents (:func:`run_protocol`), of different
      ``config.seed`` (one run per seed).
    level, seed: the interval's coverage and the bootstrap's seed.

  Returns: ``{"protocol", "source", "seeds", "all", "fitting"}`` where ``all`` / ``fitting``
  are :func:`graspjax.sim.intervals.rate_interval` over every run's units, resampling
  seeds and then units within each seed, plus per-seed rates (``per_seed``).

  Raises: ProtocolError when the runs mix protocols, sources, cameras or repeat a seed.
  """
  from graspjax.sim import intervals  # noqa: PLC0415

  results = list(results)
  if not results:
    raise ProtocolError("pool: no protocol results")
  first = results[0]
  for key in ("protocol", "source", "camera"):
    values = sorted({str(r.get(key)) for r in results})
    if len(values) > 1:
      raise ProtocolError(f"pool: the runs differ in {key} ({', '.join(values)}); pool runs of "
                          "one protocol, source and camera")
  seeds = [int(r["config"]["seed"]) for r in results]
  if len(set(seeds)) != len(seeds):
    raise ProtocolError(f"pool: seeds {seeds} repeat; pool runs of different seeds")
  out = {"protocol": first["protocol"], "source": first.get("source"),
         "camera": first.get("camera"), "seeds": seeds}
  for name, fitting in (("all", False), ("fitting", True)):
    parts = [units(r, fitting) for r in results]
    s = np.concatenate([p[0] for p in parts])
    n = np.concatenate([p[1] for p in parts])
    groups = np.concatenate([np.full(len(p[0]), k) for k, p in enumerate(parts)])
    out[name] = intervals.rate_interval(s, n, groups, level=level, seed=seed)
    out[name]["per_seed"] = {str(sd): (float(p[0].sum() / p[1].sum()) if p[1].sum() else None)
                             for sd, p in zip(seeds, parts)}
  return out


# ----------------------------------------------------------------------------- reports


def _pct(v) -> str:
  return "n/a" if v is None else f"{100 * v:.1f}%"


def _interval(iv: dict) -> str:
  lo, hi = iv["interval"]
  if lo is None:
    return "n/a"
  return f"{100 * iv['rate']:.1f}% [{100 * lo:.1f}, {100 * hi:.1f}]"


def _fit_text(fits) -> str:
  return {True: "yes", False: "no", None: "?"}[fits]


def format_single(result: dict, label: str = "") -> str:
  """Markdown table of a :func:`single_object` result (one row per model, then the
  objects that fit and all, with object-resampled intervals)."""
  lines = [f"Single objects{' (' + label + ')' if label else ''}:", "",
           "| model | split | fits | min extent (cm) | attempts | successes | success rate |",
           "|---|---|---|---:|---:|---:|---:|"]
  for o in result["objects"]:
    ext = o.get("fit", {}).get("min_extent")
    lines.append(f"| {o['model_id']:03d} | {o['split']} | {_fit_text(o.get('fits'))} | "
                 f"{'-' if ext is None else f'{100 * ext:.1f}'} | {o['attempts']} | "
                 f"{o['successes']} | {_pct(o['success_rate'])} |")
  iv = result.get("intervals") or summary_intervals(result)
  fit = iv["fitting"]
  lines.append(f"| fitting | - | yes | - | {fit['attempts']} | {fit['successes']} | "
               f"{_interval(fit)} |")
  lines.append(f"| all | - | - | - | {result['attempts']} | {result['successes']} | "
               f"{_interval(iv['all'])} |")
  w = iv["wilson"]
  lines += ["", "Intervals: 95%, objects resampled (attempt-level Wilson, treating attempts as "
            "independent: " + ("n/a" if w[0] is None else f"[{100 * w[0]:.1f}, {100 * w[1]:.1f}]")
            + "). Fits: a force-closure label grasp narrower than the 10 cm opening."]
  if result.get("drops") and result["drops"] != result["attempts"]:
    lines.append(f"Placements: {result['drops']}, {_pct(result['drop_success_rate'])} with a "
                 "success (a failed attempt replans on a fresh frame).")
  lines += ["", "failure modes: " + ", ".join(f"{k} {v}" for k, v in result["reasons"].items()
                                               if v and k != "ok")]
  return "\n".join(lines)


def format_clutter(result: dict, label: str = "") -> str:
  """Markdown table of a :func:`clutter_protocol` result (one row per scene, then totals)."""
  lines = [f"Clutter clearing{' (' + label + ')' if label else ''}:", "",
           "| scene | objects | fit | lifted | lost | attempts | success rate | completion | "
           "stop |", "|---|---:|---:|---:|---:|---:|---:|---:|---|"]
  for r in result["scenes"]:
    fit = sum(bool(f) for f in r.get("fits", []))
    lines.append(f"| {r['scene']:04d} | {len(r['objects'])} | {fit} | {len(r['lifted'])} | "
                 f"{len(r['lost'])} | {r['attempts']} | {_pct(r['success_rate'])} | "
                 f"{_pct(r['completion'])} | {r['stop']} |")
  iv = result.get("intervals") or summary_intervals(result)
  lines.append(f"| all | {result['objects']} | {result.get('fitting_objects', '-')} | "
               f"{result['lifted']} | {sum(len(r['lost']) for r in result['scenes'])} | "
               f"{result['attempts']} | {_interval(iv['all'])} | {_pct(result['completion'])} | "
               f"{result['cleared']} of {len(result['scenes'])} cleared |")
  lines += ["", f"Completion over the objects that fit the gripper: "
            f"{result.get('fitting_lifted', 0)}/{result.get('fitting_objects', 0)} = "
            f"{_interval(iv['fitting'])}. Intervals: 95%, scenes resampled."]
  lines += ["", "failure modes: " + ", ".join(f"{k} {v}" for k, v in result["reasons"].items()
                                               if v and k != "ok")]
  return "\n".join(lines)


def format_pooled(pooled: dict) -> str:
  """Markdown of :func:`pool`: the pooled rates with seed- and unit-resampled intervals."""
  unit = "objects" if pooled["protocol"] == "single_object" else "scenes"
  what = "success" if pooled["protocol"] == "single_object" else "success (all) / completion (fit)"
  lines = [f"Pooled over seeds {', '.join(map(str, pooled['seeds']))} "
           f"({pooled['protocol']}, {pooled['source']}, {pooled['camera']}): {what}", "",
           "| subset | units | attempts | successes | rate [95%: seeds, then " + unit
           + " resampled] | per seed |", "|---|---:|---:|---:|---:|---|"]
  for name in ("fitting", "all"):
    iv = pooled[name]
    per = ", ".join(f"{k}: {_pct(v)}" for k, v in iv["per_seed"].items())
    lines.append(f"| {name} | {iv['units']} | {iv['attempts']} | {iv['successes']} | "
                 f"{_interval(iv)} | {per} |")
  return "\n".join(lines)


def run_protocol(dataset, protocol: str, detector: Detector, scenes: Sequence[int],
                 cfg: ProtocolConfig = ProtocolConfig(),
                 sim_cfg: scene_lib.SimConfig = scene_lib.SimConfig(), model_ids=None,
                 out=None, progress=None, cache_dir=None) -> dict:
  """Run ``protocol`` (``single`` | ``clutter``) and write ``OUT/protocol.json`` (every
  attempt's record) and ``OUT/protocol.md`` when ``out`` is given.

  Args:
    dataset: GraspNetDataset (its camera renders and detects).
    detector: :class:`Detector`.
    scenes: ``clutter``: the scenes to clear; ``single``: the first one's recorded
      cameras are the views.
    model_ids: ``single``: the models (default :func:`choose_objects`).
    cache_dir: the decomposition cache (:func:`graspjax.sim.shapes.coacd_pieces`).

  Returns: the protocol's result plus ``config``, ``sim_config``, ``source``, ``camera``
  and ``attempts_per_second``.
  """
  if protocol not in ("single", "clutter"):
    raise ProtocolError(f"protocol: expected single | clutter, got {protocol!r}")
  scenes = [int(s) for s in scenes]
  if not scenes:
    raise ProtocolError("no scenes selected")
  if protocol == "single":
    ep = make_episode(dataset, dataset.camera, detector, scenes[0], cfg, sim_cfg, cache_dir)
    result = single_object(ep, model_ids, progress)
    text = format_single(result, detector.source)
  else:
    result = clutter_protocol(
      lambda s: make_episode(dataset, dataset.camera, detector, s, cfg, sim_cfg, cache_dir), scenes,
      progress)
    text = format_clutter(result, detector.source)
  result.update(source=detector.source, camera=dataset.camera, config=dataclasses.asdict(cfg),
                sim_config=dataclasses.asdict(sim_cfg),
                attempts_per_second=(result["attempts"] / result["seconds"]
                                     if result["seconds"] > 0 else None))
  if out is not None:
    from graspjax.io import atomic_write_text  # noqa: PLC0415

    atomic_write_text(Path(out) / "protocol.json", json.dumps(result, indent=1) + "\n")
    atomic_write_text(Path(out) / "protocol.md", text + "\n")
  result["markdown"] = text
  return result
