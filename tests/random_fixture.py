"""Randomised oracle scenes in the official GraspNet-1Billion layout, for evaluator agreement.

``write_random_fixture(root, seed)`` writes one scene the way tests/pose_fixture.py does
(models with a dense ``nontextured.ply``, ``textured.obj`` and an SDFGen ``textured.sdf``;
``camK.npy``, ``camera_poses.npy``, ``cam0_wrt_table.npy`` and 256 annotation XMLs; no
images), but everything is drawn from ``seed``:

* 2 to 4 objects, each a box, cylinder, sphere, capsule or convex polytope ("mesh": the hull
  of random points, SDF = the largest signed face-plane distance) of random size, rotated
  at random (any orientation, not only resting ones) and lifted so that its lowest vertex
  lies between 2 mm under and 3 mm above the table top, placed close together (gaps from
  3 mm) so that grasps on one object can touch its neighbours;
* a camera trajectory of random orbit, elevation, distance and roll sweeps plus per-frame
  jitter, so every frame has its own pose;
* :func:`random_grasps`: rigid grasps in the table frame, drawn near the metric's
  boundaries: closing axes tilted from the surface normal by up to 65 degrees (friction
  ladder), widths a few mm either side of the jaw line's chord through the object
  (fingers touching or clearing it), centres near or outside the surface (few points in
  the grasp space: emptiness), approaches that leave the object soonest, depths that put
  the palm just before or just into the object (or 0 to 4 cm), a few widths above the
  gripper's 0.1 m (clipped); scores mostly on a 0.1 grid (ties), some continuous.

:func:`random_dumps` moves a random subset of the grasps into each frame's camera (float32
rows, shuffled), like :func:`pose_fixture.pose_dumps`; :func:`pose_fixture.write_dumps`
writes them as a dump folder.
"""

from __future__ import annotations

import dataclasses
import math
import pickle
from pathlib import Path

import numpy as np
from official_fixture import look_at, write_sdf_text, write_xml
from pose_fixture import _cylinder_sdf, _frame

NUM_FRAMES = 256
CAMERA = "kinect"
KINDS = ("box", "cylinder", "sphere", "capsule", "mesh")


# ----------------------------------------------------------------------------- shapes


@dataclasses.dataclass(frozen=True)
class Shape:
  """One object: ``kind``, its parameters (m) and the SDF resolution (m)."""

  kind: str
  params: tuple
  resolution: float


def _box_sdf(half):
  half = np.asarray(half)

  def sdf(p):
    q = np.abs(p) - half
    return np.linalg.norm(np.maximum(q, 0), axis=-1) + np.minimum(q.max(axis=-1), 0)

  return sdf


def _capsule_sdf(r, hh):
  def sdf(p):
    z = np.clip(p[:, 2], -hh, hh)
    return np.linalg.norm(p - np.stack([0 * z, 0 * z, z], -1), axis=-1) - r

  return sdf


def _hull_sdf(mesh):
  normals = np.asarray(mesh.face_normals)
  offsets = np.einsum("ij,ij->i", normals, np.asarray(mesh.triangles)[:, 0])

  def sdf(p):  # exact inside, a lower bound outside (the metric only reads it near the surface)
    return (p @ normals.T - offsets).max(axis=-1)

  return sdf


def draw_shape(rng) -> Shape:
  """A random :class:`Shape` (sizes 1.2 to 5 cm across a half extent)."""
  kind = KINDS[int(rng.integers(len(KINDS)))]
  res = float(rng.choice([0.0015, 0.002, 0.0025, 0.003]))
  if kind == "box":
    params = tuple(rng.uniform(0.012, 0.045, 3))
  elif kind in ("cylinder", "capsule"):
    params = (rng.uniform(0.012, 0.035), rng.uniform(0.015, 0.05))
  elif kind == "sphere":
    params = (rng.uniform(0.015, 0.04),)
  else:
    params = tuple(rng.normal(scale=rng.uniform(0.015, 0.03), size=(int(rng.integers(8, 20)), 3))
                   .ravel())
  return Shape(kind, params, res)


def build(shape: Shape):
  """``(trimesh mesh, sdf(points (N, 3)) -> (N,))`` of ``shape`` (model frame, m)."""
  import trimesh  # noqa: PLC0415

  p = shape.params
  if shape.kind == "box":
    return trimesh.creation.box(extents=2 * np.asarray(p)), _box_sdf(p)
  if shape.kind == "cylinder":
    return trimesh.creation.cylinder(radius=p[0], height=2 * p[1], sections=64), _cylinder_sdf(*p)
  if shape.kind == "capsule":
    return trimesh.creation.capsule(height=2 * p[1], radius=p[0], count=[32, 32]), _capsule_sdf(*p)
  if shape.kind == "sphere":
    mesh = trimesh.creation.icosphere(subdivisions=3, radius=p[0])
    return mesh, (lambda q: np.linalg.norm(q, axis=-1) - p[0])
  mesh = trimesh.convex.convex_hull(np.asarray(p).reshape(-1, 3))
  return mesh, _hull_sdf(mesh)


def _random_rotation(rng) -> np.ndarray:
  q = np.linalg.qr(rng.normal(size=(3, 3)))[0]
  return q * np.sign(np.linalg.det(q))


# ----------------------------------------------------------------------------- scene


@dataclasses.dataclass
class Scene:
  """A drawn scene: shapes, model -> table poses (O, 4, 4), camera -> table poses (256, 4, 4)."""

  shapes: list
  object_in_table: np.ndarray
  camera_wrt_table: np.ndarray
  seed: int


def draw_scene(seed: int) -> Scene:
  """The scene of ``seed`` (deterministic)."""
  rng = np.random.default_rng([seed, 17])
  n = int(rng.integers(2, 5))
  shapes = [draw_shape(rng) for _ in range(n)]
  poses, centres, radii = [], [], []
  for s in shapes:
    mesh, _ = build(s)
    rot = _random_rotation(rng)
    v = np.asarray(mesh.vertices) @ rot.T
    radius = float(np.linalg.norm(v[:, :2], axis=1).max())
    for _ in range(1000):  # close together, not overlapping
      xy = rng.uniform(-0.09, 0.09, 2)
      gaps = [np.linalg.norm(xy - c) - radius - r for c, r in zip(centres, radii)]
      if not gaps or min(gaps) > 0.003:
        break
    t = np.eye(4)
    t[:3, :3] = rot
    t[:3, 3] = [xy[0], xy[1], -v[:, 2].min() + rng.uniform(-0.002, 0.003)]
    poses.append(t)
    centres.append(xy)
    radii.append(radius)
  # camera path: random sweeps plus per-frame jitter
  az0, az_span = rng.uniform(0, 2 * np.pi), rng.uniform(0.5, 2 * np.pi)
  el0, el_amp, el_f = rng.uniform(0.45, 1.1), rng.uniform(0.0, 0.35), int(rng.integers(1, 6))
  d0, d_amp, d_f = rng.uniform(0.35, 0.7), rng.uniform(0.0, 0.15), int(rng.integers(1, 8))
  roll_amp = rng.uniform(0.0, math.pi)
  cams = []
  for i in range(NUM_FRAMES):
    u = i / NUM_FRAMES
    az = az0 + az_span * u + rng.normal(scale=0.01)
    el = min(el0 + el_amp * math.sin(2 * np.pi * el_f * u) + rng.normal(scale=0.01), 1.5)
    dist = d0 + d_amp * math.cos(2 * np.pi * d_f * u)
    eye = dist * np.array([math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), math.sin(el)])
    t = look_at(eye, rng.normal(scale=0.02, size=3) + [0, 0, 0.03])
    roll = roll_amp * math.sin(2 * np.pi * u) + rng.normal(scale=0.02)
    c, s = math.cos(roll), math.sin(roll)
    t[:3, :3] = t[:3, :3] @ np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
    cams.append(t)
  return Scene(shapes, np.stack(poses), np.stack(cams), seed)


def write_random_fixture(root, seed: int, scene: int = 100, camera: str = CAMERA) -> Scene:
  """Write the scene of ``seed`` under ``root`` (see the module docstring); returns it."""
  root = Path(root)
  sc = draw_scene(seed)
  for obj_id, shape in enumerate(sc.shapes):
    mesh, sdf = build(shape)
    d = root / "models" / f"{obj_id:03d}"
    d.mkdir(parents=True, exist_ok=True)
    mesh.copy().subdivide_to_size(0.003).export(d / "nontextured.ply")
    mesh.export(d / "textured.obj")
    write_sdf_text(d / "textured.sdf", sdf, mesh.bounds, shape.resolution)
  sdir = root / "scenes" / f"scene_{scene:04d}"
  cdir = sdir / camera
  (cdir / "annotations").mkdir(parents=True, exist_ok=True)
  ids = list(range(len(sc.shapes)))
  (sdir / "object_id_list.txt").write_text("".join(f"{o}\n" for o in ids))
  np.save(cdir / "camK.npy", np.array([[631.5, 0, 638.4], [0, 631.2, 366.5], [0, 0, 1]]))
  cams = sc.camera_wrt_table
  np.save(cdir / "cam0_wrt_table.npy", cams[0])
  np.save(cdir / "camera_poses.npy", np.stack([np.linalg.inv(cams[0]) @ c for c in cams]))
  for i in range(NUM_FRAMES):
    write_xml(cdir / "annotations" / f"{i:04d}.xml", ids,
              [np.linalg.inv(cams[i]) @ t for t in sc.object_in_table])
  return sc


# ----------------------------------------------------------------------------- grasps


def _chord(sdf, centre, axis, step=2.5e-4, reach=0.12):
  """Extent (m) of the object along ``centre + s axis`` on each side of ``centre`` (0 when
  ``centre`` is outside on that side's first sample)."""
  s = np.arange(0, reach, step)
  out = []
  for sign in (1, -1):
    inside = sdf(centre[None] + sign * s[:, None] * axis[None]) < 0
    out.append(s[np.argmin(inside)] if inside[0] else 0.0)
  return np.array(out)


def random_grasps(scene: Scene, per_object: int = 40, seed: int = 0):
  """Rigid grasps of ``scene`` in the table frame, near the metric's boundaries.

  Returns ``(rotation (G, 3, 3), translation (G, 3), width (G,), depth (G,), score (G,),
  object (G,))`` with ``translation = centre - depth * approach``.
  """
  import trimesh  # noqa: PLC0415

  rng = np.random.default_rng([scene.seed, seed, 29])
  out = [[] for _ in range(6)]
  for obj_id, shape in enumerate(scene.shapes):
    mesh, sdf = build(shape)
    pts, faces = trimesh.sample.sample_surface(mesh, per_object, seed=int(rng.integers(1 << 30)))
    normals = np.asarray(mesh.face_normals)[faces]
    rows = []
    for p, nrm in zip(np.asarray(pts), normals):
      tilt = rng.uniform(0, math.radians(65)) if rng.random() < 0.8 else 0.0
      side = rng.normal(size=3)
      side -= nrm * (side @ nrm)
      side /= np.linalg.norm(side)
      closing = math.cos(tilt) * nrm + math.sin(tilt) * side
      inset = rng.choice([rng.uniform(0.002, 0.03), rng.uniform(-0.006, 0.0)], p=[0.8, 0.2])
      centre = p - inset * nrm
      ext = _chord(sdf, centre, closing)
      centre = centre + 0.5 * (ext[0] - ext[1]) * closing  # centred on the chord
      chord = ext.sum()
      width = chord + rng.choice([rng.uniform(-0.004, 0.004), rng.uniform(0.004, 0.03)])
      if rng.random() < 0.05:
        width = rng.uniform(0.1, 0.12)  # above the gripper: clipped to 0.1
      # approach: of a few random directions across the closing axis, the one that leaves
      # the object soonest behind the centre without coming up from under the table
      to_table = scene.object_in_table[obj_id][:3, :3]
      cands = rng.normal(size=(8, 3))
      cands -= np.outer(cands @ closing, closing)
      cands /= np.linalg.norm(cands, axis=1, keepdims=True)
      back = np.array([_chord(sdf, centre, -c)[0] + 10 * max(0.0, (to_table @ c)[2] - 0.3)
                       for c in cands])
      approach = cands[np.argmin(back)]
      if rng.random() < 0.2:  # from above, towards the table
        approach = np.array([0.0, 0, -1]) @ to_table
      rot = _frame(approach, closing)
      # depth: the palm just touching or clearing the object behind the centre, or a grid value
      palm = _chord(sdf, centre, -rot[:, 0])[0] - 0.02 + rng.uniform(-0.003, 0.003)
      depth = float(rng.choice([0.0, 0.01, 0.02, 0.03, 0.04, np.clip(palm, 0.0, 0.05)],
                               p=[0.1, 0.1, 0.1, 0.1, 0.1, 0.5]))
      rows.append((rot, centre, max(width, 0.0), depth))
    rot = np.stack([r for r, _, _, _ in rows])
    centre = np.stack([c for _, c, _, _ in rows])
    width = np.array([w for *_, w, _ in rows])
    depth = np.array([d for *_, d in rows])
    pose = scene.object_in_table[obj_id]
    rot_t = pose[:3, :3] @ rot
    centre_t = centre @ pose[:3, :3].T + pose[:3, 3]
    score = np.round(rng.integers(1, 11, len(width)) * 0.1, 1)
    free = rng.random(len(width)) < 0.25
    score[free] = rng.uniform(0.05, 1.0, int(free.sum()))
    out[0].append(rot_t)
    out[1].append(centre_t - depth[:, None] * rot_t[:, :, 0])
    out[2].append(width)
    out[3].append(depth)
    out[4].append(score)
    out[5].append(np.full(len(width), obj_id))
  return tuple(np.concatenate(x) for x in out)


def random_dumps(scene: Scene, frames=range(NUM_FRAMES), seed: int = 0) -> dict:
  """Per frame a random subset (30 to 80 %) of :func:`random_grasps` in that frame's camera,
  shuffled: ``{frame: (N, 17) float32}`` rows ``[score, width, 0.02, depth, R (9), t (3),
  -1]``."""
  rot, trans, width, depth, score, _ = random_grasps(scene, seed=seed)
  rng = np.random.default_rng([scene.seed, seed, 31])
  out = {}
  for f in range(NUM_FRAMES):
    keep = rng.uniform(0.3, 0.8)
    sel = rng.permutation(len(width))[: max(1, int(round(keep * len(width))))]
    if f not in frames:
      continue
    to_cam = np.linalg.inv(scene.camera_wrt_table[f])
    r_c = to_cam[:3, :3] @ rot[sel]
    t_c = trans[sel] @ to_cam[:3, :3].T + to_cam[:3, 3]
    rows = np.concatenate([
      score[sel, None], width[sel, None], np.full((len(sel), 1), 0.02), depth[sel, None],
      r_c.reshape(-1, 9), t_c, np.full((len(sel), 1), -1.0)], axis=1)
    out[f] = rows.astype(np.float32)
  return out


# ----------------------------------------------------------------------------- agreement


def first_difference(img, off: dict, precision: np.ndarray) -> str:
  """The first quantity in which one image's scoring differs from graspnetAPI's, or ``""``.

  Args: ``img``: our :class:`graspjax.evaluation.evaluator.ImageGrasps`; ``off``: the
  official image (``grasps (K, 17)``, ``collision (K,)`` = collision or empty, ``mu
  (K,)``, ``acc (50, 6)``, as tests/test_evaluation_poses.py's ``ORACLE_SCENE`` returns);
  ``precision``: our ``(50, 6)`` P@k. Checked in the metric's order: the selected grasps
  (count, then rows), their collision / emptiness, their mu, then P@k.
  """
  theirs = np.asarray(off["grasps"]).reshape(-1, 17)
  if len(img.grasps) != len(theirs):
    return f"selected grasps: {len(img.grasps)} ours, {len(theirs)} official"
  rows = np.flatnonzero(np.any(img.grasps != theirs.astype(np.float32), axis=1))
  if len(rows):
    return f"selected grasp {rows[0]} (score {theirs[rows[0], 0]:.4f}): rows differ"
  blocked = img.collision | img.empty
  coll = np.asarray(off["collision"], bool).reshape(-1)
  rows = np.flatnonzero(blocked != coll)
  if len(rows):
    i = rows[0]
    return (f"grasp {i} collision/empty: ours {bool(img.collision[i])}/{bool(img.empty[i])}, "
            f"official {bool(coll[i])}")
  mu = np.asarray(off["mu"]).reshape(-1)
  rows = np.flatnonzero(img.mu != mu)
  if len(rows):
    i = rows[0]
    return f"grasp {i} mu: ours {img.mu[i]}, official {mu[i]}"
  k = np.flatnonzero(np.any(precision != np.asarray(off["acc"]), axis=1))
  return f"P@{k[0] + 1} differs" if len(k) else ""


def compare_fixture(root, seed: int, oracle, frames=range(NUM_FRAMES), official=None) -> dict:
  """Write the fixture of ``seed`` under ``root``, score it with our evaluator and with
  graspnetAPI (``oracle``: tests/conftest.py's :class:`Oracle`; its own ``eval_scene`` when
  ``frames`` is all 256, else its loop body on ``frames``). ``official``: optional pickle
  file of graspnetAPI's results, read when it exists (``oracle`` is then not called) and
  written otherwise, so our side can be rescored later without the oracle.

  Returns ``{"seed", "shapes", "images", "grasps", "blocked", "mu_counts", "identical",
  "ap_ours", "ap_official", "differ": [{"frame", "first"}]}``: AP in %, over the frames
  compared; ``grasps`` the official selected grasps, ``blocked`` those in collision or
  empty, ``mu_counts`` how many have each official mu.
  """
  from pose_fixture import write_dumps
  from test_evaluation_poses import ORACLE_SCENE

  from graspjax.data.graspnet import GraspNetDataset
  from graspjax.evaluation import evaluator as ev

  root = Path(root)
  frames = list(frames)
  scene_id = 100
  sc = write_random_fixture(root / "dataset", seed, scene_id)
  dumps = random_dumps(sc, frames)
  full = frames == list(range(NUM_FRAMES))
  if full:
    dump = write_dumps(root / "dump", dumps, scene_id, CAMERA)
    inputs = {}
  else:
    dump, inputs = None, {f"g{f}": dumps[f] for f in frames}
  if official is not None and Path(official).is_file():
    with open(official, "rb") as f:
      off = pickle.load(f)
  else:
    off = oracle.run(ORACLE_SCENE, timeout=4 * 3600, root=str(root / "dataset"), camera=CAMERA,
                     scene=scene_id, frames=frames, full=full, dump=str(dump), **inputs)
    if official is not None:
      Path(official).parent.mkdir(parents=True, exist_ok=True)
      with open(official, "wb") as f:
        pickle.dump(off, f, protocol=4)
  ds = GraspNetDataset(root / "dataset", CAMERA)
  ours = ev.evaluate_scene(ds, None, scene_id, frames, grasps_by_frame=dumps)
  differ = []
  for fi, f in enumerate(frames):
    first = first_difference(ours.images[fi], off[f], ours.precision[fi])
    if first:
      differ.append({"frame": f, "first": first})
  mus = np.concatenate([np.asarray(off[f]["mu"]).reshape(-1) for f in frames])
  blocked = np.concatenate([np.asarray(off[f]["collision"], bool).reshape(-1) for f in frames])
  return {
    "seed": seed, "shapes": [s.kind for s in sc.shapes], "images": len(frames),
    "grasps": int(len(mus)), "blocked": int(blocked.sum()),
    "mu_counts": {str(m): int(np.sum(mus == m)) for m in (0.2, 0.4, 0.6, 0.8, 1.0, 1.2)},
    "identical": len(frames) - len(differ),
    "ap_ours": float(100 * np.mean(ours.precision)),
    "ap_official": float(100 * np.mean([off[f]["acc"] for f in frames])),
    "differ": differ,
  }
