"""Collision geometry of an object: exact primitives and convex pieces per object family.

MuJoCo collides a mesh geom as its convex hull, so a concave object (a mug, a bowl, a
handle, a star-shaped extrusion) must be given as a union of convex pieces. For the
procedural families of the synthetic benchmark (``data_tools/objects.py``; the model's
``object.json`` holds the family and its parameters) the pieces are built from the
parameters:

* box, cylinder, sphere (an ellipsoid), capsule: one exact MuJoCo primitive;
* dumbbell: a capsule bar and two spheres (exact);
* superquadric (convex for exponents <= 2), cone (frustum), blob (an ellipsoid cut by
  planes): one convex mesh, the hull of the model's vertices (or of two circles for the
  frustum);
* extrusion: one prism per triangle of the polygon (ear clipping), exact;
* mug: a bottom disc, the wall as ``sectors`` convex wall segments and the handle as a
  chain of capsules along the torus' centre circle (the part outside the wall);
* bowl: the spherical band cut into ``bands`` x ``sectors`` convex shell patches;
* handle: the torus arch as a capsule chain plus the two box feet.

Chord errors of the segmented pieces are ``radius * (1 - cos(pi / sectors))`` (0.4 mm
for a 5 cm mug with 24 sectors). Any other model (a real GraspNet-1Billion object, an
unknown family) falls back to an approximate convex decomposition of its mesh with
CoACD (``pip install coacd``), cached in memory and on disk (:func:`coacd_pieces`): one
``.npz`` per decomposition under :func:`default_cache_dir`, keyed by the SHA-256 digest of
the mesh file and the decomposition's settings, so an edited file misses the cache and a
copy of the same file anywhere hits it.

Which file is the mesh (:func:`load_mesh`): ``nontextured.ply``; when it holds points only
(a vertex list without faces, as some GraspNet-1Billion ``nontextured.ply`` files are:
the official toolkit reads them as point clouds), the ``textured.obj`` beside it, which
GraspNet-1Billion ships in the same model frame.

Pieces are in the model frame of ``models/XXX`` (the frame of ``nontextured.ply``,
whose origin is the centre of mass): the family's canonical frame shifted by
``-center_offset``. Units are metres. Numpy only.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import os
from pathlib import Path
from typing import Callable

import numpy as np
import trimesh
from scipy.spatial import ConvexHull

from graspjax.io import atomic_open

PRIMITIVES = ("box", "cylinder", "ellipsoid", "capsule", "sphere", "mesh")


class ShapeError(ValueError):
  """A model's geometry cannot be turned into collision pieces (the message names the file)."""


@dataclasses.dataclass(frozen=True)
class Piece:
  """One convex collision geom in the model frame.

  Attributes:
    kind: one of :data:`PRIMITIVES` (MuJoCo geom types).
    pos: ``(3,)`` centre, m.
    quat: ``(4,)`` orientation ``w x y z`` (the geom's local z is a cylinder's or a
      capsule's axis).
    size: MuJoCo ``size`` (half sizes for a box, ``(radius, half length)`` for a
      cylinder / capsule, radii for an ellipsoid, ``(radius,)`` for a sphere); empty for
      a mesh.
    vertices: ``(V, 3)`` vertices of a mesh piece (its hull is the piece), model frame;
      ``None`` otherwise.
  """

  kind: str
  pos: tuple = (0.0, 0.0, 0.0)
  quat: tuple = (1.0, 0.0, 0.0, 0.0)
  size: tuple = ()
  vertices: np.ndarray | None = None

  def shifted(self, offset) -> "Piece":
    """The same piece translated by ``offset (3,)``."""
    off = np.asarray(offset, np.float64)
    verts = None if self.vertices is None else self.vertices + off
    pos = tuple(float(v) for v in np.asarray(self.pos) + off)
    return dataclasses.replace(self, pos=pos, vertices=verts)


# ---------------------------------------------------------------------- helpers


def _quat_z_to(direction) -> tuple:
  """Quaternion (w x y z) rotating +z onto ``direction (3,)``."""
  d = np.asarray(direction, np.float64)
  d = d / np.linalg.norm(d)
  z = np.array([0.0, 0.0, 1.0])
  c = float(z @ d)
  if c > 1 - 1e-12:
    return (1.0, 0.0, 0.0, 0.0)
  if c < -1 + 1e-12:
    return (0.0, 1.0, 0.0, 0.0)
  axis = np.cross(z, d)
  axis /= np.linalg.norm(axis)
  half = math.acos(c) / 2
  return (math.cos(half), *(math.sin(half) * axis))


def capsule_between(a, b, radius: float) -> Piece:
  """A capsule of ``radius`` whose segment runs from ``a (3,)`` to ``b (3,)``."""
  a, b = np.asarray(a, np.float64), np.asarray(b, np.float64)
  length = float(np.linalg.norm(b - a))
  if length < 1e-9:
    return Piece("sphere", tuple((a + b) / 2), size=(float(radius),))
  return Piece("capsule", tuple((a + b) / 2), _quat_z_to(b - a), (float(radius), length / 2))


def capsule_arc(center, radius: float, tube: float, angles) -> list[Piece]:
  """Capsules along a circle in the x-z plane: ``center + radius (cos t, 0, sin t)`` for
  consecutive ``angles`` (rad), tube radius ``tube``."""
  c = np.asarray(center, np.float64)
  pts = [c + radius * np.array([math.cos(t), 0.0, math.sin(t)]) for t in angles]
  return [capsule_between(p, q, tube) for p, q in zip(pts[:-1], pts[1:])]


def revolve(quads, sectors: int) -> list[Piece]:
  """Convex pieces of a solid of revolution about z.

  Args:
    quads: list of ``(K, 2)`` convex polygons in the ``(s, z)`` half-plane (``s >= 0``
      the distance from the axis), m; their union is the meridian section.
    sectors: azimuth segments per turn.

  Returns: ``len(quads) * sectors`` mesh pieces, each the hull of the polygon's corners
  at the two bounding azimuths and, for corners off the axis, at the mid azimuth pushed
  out by ``1 / cos(pi / sectors)`` (so outer arcs are not cut inward).
  """
  out = []
  step = 2 * math.pi / sectors
  for q in quads:
    q = np.asarray(q, np.float64)
    for k in range(sectors):
      b0, b1 = k * step, (k + 1) * step
      bm = (b0 + b1) / 2
      verts = []
      for s, z in q:
        for b, scale in ((b0, 1.0), (b1, 1.0), (bm, 1.0 / math.cos(step / 2))):
          verts.append((s * scale * math.cos(b), s * scale * math.sin(b), z))
      out.append(Piece("mesh", vertices=np.unique(np.round(np.asarray(verts), 12), axis=0)))
  return out


def _ear_clip(poly: np.ndarray) -> list[tuple[int, int, int]]:
  """Triangles (index triples) of a simple polygon ``(M, 2)`` by ear clipping."""
  pts = np.asarray(poly, np.float64)
  idx = list(range(len(pts)))
  area = 0.5 * np.sum(pts[:, 0] * np.roll(pts[:, 1], -1) - np.roll(pts[:, 0], -1) * pts[:, 1])
  if area < 0:
    idx.reverse()

  def cross(o, a, b):
    return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])

  tris = []
  guard = 0
  while len(idx) > 3 and guard < 10000:
    guard += 1
    n = len(idx)
    for k in range(n):
      i0, i1, i2 = idx[(k - 1) % n], idx[k], idx[(k + 1) % n]
      a, b, c = pts[i0], pts[i1], pts[i2]
      if cross(a, b, c) <= 1e-15:
        continue  # reflex or degenerate corner
      inside = False
      for j in idx:
        if j in (i0, i1, i2):
          continue
        p = pts[j]
        if cross(a, b, p) >= 0 and cross(b, c, p) >= 0 and cross(c, a, p) >= 0:
          inside = True
          break
      if not inside:
        tris.append((i0, i1, i2))
        idx.pop(k)
        break
    else:
      raise ShapeError("extrusion polygon: ear clipping found no ear (self-intersecting?)")
  tris.append(tuple(idx))
  return tris


def _is_convex(poly: np.ndarray) -> bool:
  p = np.asarray(poly, np.float64)
  e = np.roll(p, -1, axis=0) - p
  cr = e[:, 0] * np.roll(e[:, 1], -1) - e[:, 1] * np.roll(e[:, 0], -1)
  return bool(np.all(cr >= -1e-12) or np.all(cr <= 1e-12))


def hull_vertices(points, max_vertices: int = 400) -> np.ndarray:
  """Vertices of the convex hull of ``points (N, 3)``; when there are more than
  ``max_vertices``, a deterministic farthest-point subset of them (its hull lies inside
  the full hull and touches it at every kept vertex)."""
  p = np.asarray(points, np.float64).reshape(-1, 3)
  v = p[ConvexHull(p).vertices]
  if len(v) <= max_vertices:
    return v
  chosen = [int(np.argmax(np.linalg.norm(v - v.mean(0), axis=1)))]
  d = np.linalg.norm(v - v[chosen[0]], axis=1)
  for _ in range(max_vertices - 1):
    k = int(np.argmax(d))
    chosen.append(k)
    d = np.minimum(d, np.linalg.norm(v - v[k], axis=1))
  return v[np.sort(chosen)]


# ------------------------------------------------------------------ per family


def _circle(radius, z, n=32):
  t = np.arange(n) * 2 * np.pi / n
  return np.stack([radius * np.cos(t), radius * np.sin(t), np.full(n, z)], 1)


def family_pieces(family: str, prm: dict, vertices=None, sectors: int = 24,
                  bands: int = 6) -> list[Piece]:
  """Convex pieces of one procedural object in its canonical frame (before the centre
  of mass shift).

  Args:
    family: a family of ``data_tools.objects`` (box, cylinder, ..., dumbbell).
    prm: its parameters (``ObjectSpec.params``, lists or tuples).
    vertices: ``(N, 3)`` the model's mesh vertices in the canonical frame (needed by the
      hull families: superquadric, blob).
    sectors, bands: azimuth segments per turn and latitude bands (segmented families).

  Returns: list of :class:`Piece`.

  Raises: ShapeError for an unknown family or a hull family without vertices.
  """
  if family == "box":
    return [Piece("box", size=tuple(float(s) / 2 for s in prm["size"]))]
  if family == "cylinder":
    return [Piece("cylinder", size=(float(prm["radius"]), float(prm["height"]) / 2))]
  if family == "sphere":
    return [Piece("ellipsoid", size=tuple(float(r) for r in prm["radii"]))]
  if family == "capsule":
    return [Piece("capsule", size=(float(prm["radius"]), max(float(prm["length"]) / 2, 1e-6)))]
  if family == "dumbbell":
    rb, rbar, half = float(prm["ball_radius"]), float(prm["bar_radius"]), float(prm["length"]) / 2
    return [capsule_between((-half, 0, 0), (half, 0, 0), rbar),
            Piece("sphere", (-half, 0.0, 0.0), size=(rb,)),
            Piece("sphere", (half, 0.0, 0.0), size=(rb,))]
  if family in ("superquadric", "blob"):
    if vertices is None:
      raise ShapeError(f"family {family!r}: its hull needs the model's vertices")
    return [Piece("mesh", vertices=hull_vertices(vertices))]
  if family == "cone":
    r0, r1, hh = float(prm["radius_bottom"]), float(prm["radius_top"]), float(prm["height"]) / 2
    pts = [_circle(r0, -hh, 48)]
    pts.append(_circle(r1, hh, 48) if r1 > 1e-6 else np.array([[0.0, 0.0, hh]]))
    return [Piece("mesh", vertices=np.concatenate(pts))]
  if family == "extrusion":
    poly = np.asarray(prm["polygon"], np.float64)
    hh = float(prm["height"]) / 2
    parts = [poly] if _is_convex(poly) else [poly[list(t)] for t in _ear_clip(poly)]
    return [Piece("mesh", vertices=np.concatenate(
      [np.c_[p, np.full(len(p), -hh)], np.c_[p, np.full(len(p), hh)]])) for p in parts]
  if family == "mug":
    r, h, wall, bottom = (float(prm[k]) for k in ("radius", "height", "wall", "bottom"))
    hm, hn = float(prm["handle_major"]), float(prm["handle_minor"])
    hh = h / 2
    ri = r - wall
    pieces = [Piece("cylinder", (0.0, 0.0, -hh + bottom / 2), size=(r, bottom / 2))]
    pieces += revolve([[(ri, -hh), (r, -hh), (r, hh), (ri, hh)]], sectors)
    # handle: capsules along the torus' centre circle, ending where their caps reach the
    # wall's inner face (x = r - wall), so they fill the handle's roots but not the cavity
    t0 = math.acos(max(-1.0, min(1.0, (hn - wall) / hm)))
    n = max(6, sectors // 2)
    pieces += capsule_arc((r, 0.0, 0.0), hm, hn, np.linspace(-t0, t0, n + 1))
    return pieces
  if family == "bowl":
    r, wall, rim, foot = (float(prm[k]) for k in ("radius", "wall", "rim", "foot"))
    ri = r - wall
    z_lo, z_hi = -(r - foot), rim
    zs = np.linspace(z_lo, z_hi, bands + 1)

    def s(rad, z):
      return math.sqrt(max(rad * rad - z * z, 0.0))

    quads = []
    for z0, z1 in zip(zs[:-1], zs[1:]):
      zm = (z0 + z1) / 2  # the outer arc bulges outward: its mid point keeps it
      quads.append([(s(ri, z0), z0), (s(r, z0), z0), (s(r, zm), zm), (s(r, z1), z1),
                    (s(ri, z1), z1)])
    return revolve(quads, sectors)
  if family == "handle":
    major, minor, cut = float(prm["major"]), float(prm["minor"]), float(prm["cut"])
    t0 = math.asin(max(-1.0, min(1.0, cut / major)))
    n = max(8, sectors // 2)
    pieces = capsule_arc((0.0, 0.0, 0.0), major, minor, np.linspace(t0, math.pi - t0, n + 1))
    foot = (minor * 1.6, minor * 1.6, minor)
    pieces += [Piece("box", (major, 0.0, cut), size=foot),
               Piece("box", (-major, 0.0, cut), size=foot)]
    return pieces
  raise ShapeError(f"unknown object family {family!r}")


DECOMPOSITION_FORMAT = 1
"""Version of the on-disk decomposition files (part of their key: bump it when the stored
pieces change meaning)."""

CACHE_ENV = "GRASPJAX_DECOMPOSITION_CACHE"
"""Environment variable naming the decomposition cache folder (see :func:`default_cache_dir`)."""

_COACD_CACHE: dict = {}


def default_cache_dir() -> Path:
  """Where decompositions are cached: ``$GRASPJAX_DECOMPOSITION_CACHE`` when set, else
  ``$XDG_CACHE_HOME/graspjax/decompositions`` (``~/.cache/graspjax/decompositions``).

  A user cache rather than the dataset folder: GraspNet-1Billion often lives on read-only
  storage, and the key is the file's content, so one cache serves every copy of a model."""
  env = os.environ.get(CACHE_ENV, "")
  if env:
    return Path(env)
  base = os.environ.get("XDG_CACHE_HOME", "") or str(Path.home() / ".cache")
  return Path(base) / "graspjax" / "decompositions"


def file_digest(path) -> str:
  """SHA-256 hex digest of a file's bytes."""
  with open(path, "rb") as f:
    return hashlib.file_digest(f, "sha256").hexdigest()


def _run_coacd(vertices, faces, threshold: float, seed: int) -> list[np.ndarray]:
  """CoACD's convex parts of a mesh: a list of ``(K, 3)`` vertex arrays."""
  try:
    import coacd  # noqa: PLC0415  optional: pip install 'graspjax[sim]'
  except ImportError as e:
    raise ShapeError("no family parameters for exact pieces, and CoACD (pip install coacd) is "
                     "not installed for a convex decomposition") from e
  coacd.set_log_level("error")
  mesh = coacd.Mesh(np.asarray(vertices, np.float64), np.asarray(faces, np.int32))
  # a shallow tree search: CoACD's defaults take minutes per 10k-vertex mesh on 2 cores;
  # these settings took 37 s for a synthetic mug (24 pieces, IoU 0.87 with the solid)
  parts = coacd.run_coacd(mesh, threshold=threshold, preprocess_mode="auto", mcts_nodes=10,
                          mcts_iterations=50, mcts_max_depth=2, seed=seed)
  return [np.asarray(v, np.float64) for v, _ in parts]


def decomposition_path(cache_dir, digest: str, threshold: float, seed: int) -> Path:
  """``CACHE/<digest[:2]>/<digest>-t<threshold>-s<seed>-v<format>.npz``: the cache file of
  one decomposition of the mesh file whose SHA-256 is ``digest``."""
  return (Path(cache_dir) / digest[:2]
          / f"{digest}-t{float(threshold):.6g}-s{int(seed)}-v{DECOMPOSITION_FORMAT}.npz")


def _read_decomposition(path: Path) -> list[Piece] | None:
  """The pieces stored at ``path``, or ``None`` when the file is missing or unreadable
  (a cache miss: the decomposition is recomputed and the file rewritten)."""
  if not path.is_file():
    return None
  try:
    with np.load(path) as z:
      n = int(z["count"])
      return [Piece("mesh", vertices=np.asarray(z[f"piece_{k}"], np.float64)) for k in range(n)]
  except (OSError, KeyError, ValueError):
    return None


def _write_decomposition(path: Path, pieces: list[Piece]) -> None:
  with atomic_open(path, "wb") as f:
    np.savez(f, count=np.int64(len(pieces)),
             **{f"piece_{k}": p.vertices for k, p in enumerate(pieces)})


def coacd_pieces(vertices, faces, threshold: float = 0.05, seed: int = 0, key=None,
                 digest: str | None = None, cache_dir=None,
                 decomposer: Callable | None = None) -> list[Piece]:
  """Approximate convex decomposition (CoACD) of a mesh, deterministic in ``seed``, cached.

  Args:
    vertices: ``(N, 3)`` float, m; faces: ``(F, 3)`` int.
    threshold: CoACD's concavity threshold (lower: more, finer pieces).
    key: the mesh file's path, for messages.
    digest: SHA-256 of the mesh file (:func:`file_digest`): with it the result is cached in
      memory and in ``cache_dir``; ``None`` disables both caches.
    cache_dir: the on-disk cache folder (default :func:`default_cache_dir`); ``False`` keeps
      the in-memory cache only.
    decomposer: ``(vertices, faces, threshold, seed) -> list of (K, 3) vertex arrays``
      (default CoACD); the cache stores its output as it is.

  Returns: list of mesh :class:`Piece` (each the hull of one part, at most 400 vertices).

  Raises: ShapeError naming ``key`` when CoACD is needed and not installed.
  """
  mem_key = None if digest is None else (digest, float(threshold), int(seed))
  if mem_key is not None and mem_key in _COACD_CACHE:
    return _COACD_CACHE[mem_key]
  path = None
  if digest is not None and cache_dir is not False:
    path = decomposition_path(default_cache_dir() if cache_dir is None else cache_dir, digest,
                              threshold, seed)
    out = _read_decomposition(path)
    if out is not None:
      _COACD_CACHE[mem_key] = out
      return out
  run = _run_coacd if decomposer is None else decomposer
  try:
    parts = run(vertices, faces, threshold, seed)
  except ShapeError as e:
    raise ShapeError(f"{key}: {e}") from e
  out = [Piece("mesh", vertices=hull_vertices(np.asarray(v, np.float64))) for v in parts]
  if path is not None:
    _write_decomposition(path, out)
  if mem_key is not None:
    _COACD_CACHE[mem_key] = out
  return out


def load_mesh(ply_path):
  """The surface mesh of a model: ``(trimesh.Trimesh, the file it was read from)``.

  ``ply_path`` (``models/XXX/nontextured.ply``) when it holds a mesh; when it holds points
  only (no faces), the ``textured.obj`` beside it.

  Raises: ShapeError naming the file: missing, unreadable, or points only with no
  ``textured.obj`` beside it (the message names the file it needs).
  """
  ply_path = Path(ply_path)
  if not ply_path.is_file():
    raise ShapeError(f"{ply_path}: file does not exist (expected the model's mesh)")
  try:
    loaded = trimesh.load(str(ply_path), process=False)
    if isinstance(loaded, trimesh.Scene):
      loaded = trimesh.load(str(ply_path), process=False, force="mesh")
  except Exception as e:  # noqa: BLE001
    raise ShapeError(f"{ply_path}: cannot read the mesh ({e})") from e
  faces = getattr(loaded, "faces", None)
  if faces is not None and len(faces) > 0:
    return loaded, ply_path
  points = len(getattr(loaded, "vertices", ()))
  obj = ply_path.parent / "textured.obj"
  if not obj.is_file():
    raise ShapeError(f"{ply_path}: {points} points and no faces; the simulator needs a mesh: "
                     f"expected {obj} beside it")
  try:
    mesh = trimesh.load(str(obj), process=False, force="mesh", skip_materials=True)
  except Exception as e:  # noqa: BLE001
    raise ShapeError(f"{obj}: cannot read the mesh ({e}; needed because {ply_path.name} holds "
                     "points only)") from e
  if len(getattr(mesh, "faces", ())) == 0:
    raise ShapeError(f"{obj}: no faces ({ply_path.name} holds points only, so the simulator "
                     "needs this mesh)")
  return mesh, obj


def read_object_json(model_dir) -> dict | None:
  """``models/XXX/object.json`` (the synthetic benchmark's spec) or ``None`` when absent."""
  path = Path(model_dir) / "object.json"
  if not path.is_file():
    return None
  try:
    return json.loads(path.read_text())
  except (OSError, json.JSONDecodeError) as e:
    raise ShapeError(f"{path}: not valid JSON ({e})") from e


def model_pieces(ply_path, method: str = "auto", cache_dir=None, decomposer=None,
                 **kw) -> list[Piece]:
  """Collision pieces of ``models/XXX`` in the model frame (the ``.ply``'s frame).

  Args:
    ply_path: the model's ``nontextured.ply`` (its folder may hold ``object.json``; a
      point-only file falls back to ``textured.obj``, :func:`load_mesh`).
    method: ``'auto'`` (family pieces when ``object.json`` names a known family, else
      CoACD), ``'family'``, ``'coacd'`` or ``'hull'`` (one convex hull: wrong for
      concave objects, for comparison only).
    cache_dir, decomposer: of :func:`coacd_pieces` (the cache is keyed by the digest of
      the mesh file read).
    kw: passed to :func:`family_pieces` (sectors, bands).

  Returns: list of :class:`Piece`.

  Raises: ShapeError naming the file when it cannot be read or decomposed.
  """
  ply_path = Path(ply_path)
  mesh, source = load_mesh(ply_path)
  verts = np.asarray(mesh.vertices, np.float64)
  if len(verts) < 4:
    raise ShapeError(f"{source}: {len(verts)} vertices, expected a mesh")
  info = read_object_json(ply_path.parent) if method in ("auto", "family") else None
  if info is not None:
    spec = info.get("spec", {})
    offset = np.asarray(info.get("center_offset", (0.0, 0.0, 0.0)), np.float64)
    try:
      pieces = family_pieces(spec.get("family", ""), spec.get("params", {}), verts + offset, **kw)
      return [p.shifted(-offset) for p in pieces]
    except (ShapeError, KeyError, TypeError) as e:
      if method == "family":
        raise ShapeError(f"{ply_path.parent / 'object.json'}: {e}") from e
  elif method == "family":
    raise ShapeError(f"{ply_path.parent / 'object.json'}: missing (needed by method='family')")
  if method == "hull":
    return [Piece("mesh", vertices=hull_vertices(verts))]
  faces = np.asarray(mesh.faces, np.int64)
  return coacd_pieces(verts, faces, key=str(source), digest=file_digest(source),
                      cache_dir=cache_dir, decomposer=decomposer)


# ---------------------------------------------------------------- membership


def _quat_to_matrix(q):
  w, x, y, z = np.asarray(q, np.float64) / np.linalg.norm(q)
  return np.array([
    [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
    [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
    [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def contains(pieces, points) -> np.ndarray:
  """Bool ``(N,)``: ``points (N, 3)`` inside the union of ``pieces`` (for tests and checks)."""
  p = np.asarray(points, np.float64).reshape(-1, 3)
  out = np.zeros(len(p), bool)
  for pc in pieces:
    if pc.kind == "mesh":
      lo, hi = pc.vertices.min(axis=0), pc.vertices.max(axis=0)
      near = np.flatnonzero(np.all((p >= lo - 1e-12) & (p <= hi + 1e-12), axis=1))
      eq = ConvexHull(pc.vertices).equations  # (F, 4): n . x + c <= 0 inside
      out[near[np.all(p[near] @ eq[:, :3].T + eq[:, 3] <= 1e-12, axis=1)]] = True
      continue
    local = (p - np.asarray(pc.pos)) @ _quat_to_matrix(pc.quat)
    s = pc.size
    if pc.kind == "box":
      out |= np.all(np.abs(local) <= np.asarray(s), axis=1)
    elif pc.kind == "cylinder":
      out |= (np.hypot(local[:, 0], local[:, 1]) <= s[0]) & (np.abs(local[:, 2]) <= s[1])
    elif pc.kind == "ellipsoid":
      out |= np.sum((local / np.asarray(s)) ** 2, axis=1) <= 1
    elif pc.kind == "sphere":
      out |= np.linalg.norm(local, axis=1) <= s[0]
    elif pc.kind == "capsule":
      z = np.clip(local[:, 2], -s[1], s[1])
      out |= np.linalg.norm(local - np.c_[np.zeros((len(p), 2)), z], axis=1) <= s[0]
  return out
