"""Grippers drawn on images (cv2 lines) and as 3D meshes / GLB scenes (trimesh).

Geometry is the official metric's parallel-jaw gripper (graspnetAPI
``eval_utils.collision_detection``; docs/metric.md, step 5), in the gripper frame whose
axes are the columns of ``R`` = [approach, closing, height] and whose origin is the
grasp translation ``t``:

* left finger  x in (-depth_base, depth), y in (-width/2 - finger_width, -width/2)
* right finger x in (-depth_base, depth), y in (width/2, width/2 + finger_width)
* palm         x in (-depth_base - finger_width, -depth_base),
               y in (-width/2 - finger_width, width/2 + finger_width)
* all boxes    z in (-height/2, height/2)

Defaults: height 0.02, finger_width 0.01, depth_base 0.02 (metres). Everything here
takes numpy arrays (or anything ``np.asarray`` accepts) and is not jit code.

Grasps may be given as a GraspNet ``(N, 17)`` array [score, width, height, depth,
R (9), t (3), object_id], or any object with ``rotation``, ``translation``, ``width``,
``depth`` (and optionally ``score``, ``mask``) attributes such as
``graspjax.grasps.Grasps``.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import matplotlib
import numpy as np
import trimesh

from graspjax.gripper import DEPTH_BASE, FINGER_WIDTH, HEIGHT  # the metric's gripper
from graspjax.io import atomic_write_bytes

STUB_LENGTH = 0.04


# ------------------------------------------------------------------------ grasp input


def grasp_arrays(grasps) -> dict[str, np.ndarray]:
  """Normalise grasps to numpy arrays ``rotation (N,3,3)``, ``translation (N,3)``,
  ``width (N,)``, ``depth (N,)``, ``score (N,)`` (rows with a false ``mask`` dropped).

  Accepts a ``(N, 17)`` GraspNet array, a ``(17,)`` single grasp, or an object with
  attributes ``rotation``, ``translation``, ``width``, ``depth`` [, ``score``, ``mask``].
  """
  if isinstance(grasps, dict):
    get = grasps.get
  elif hasattr(grasps, "rotation"):
    get = lambda k, d=None: getattr(grasps, k, d)  # noqa: E731
  else:
    arr = np.asarray(grasps, dtype=np.float64)
    if arr.ndim == 1:
      arr = arr[None]
    if arr.ndim != 2 or arr.shape[1] != 17:
      raise ValueError(f"grasps: expected an (N, 17) GraspNet array, got shape {arr.shape}")
    return dict(
      rotation=arr[:, 4:13].reshape(-1, 3, 3), translation=arr[:, 13:16], width=arr[:, 1],
      depth=arr[:, 3], score=arr[:, 0],
    )
  rotation = np.asarray(get("rotation"), np.float64).reshape(-1, 3, 3)
  n = rotation.shape[0]
  out = dict(
    rotation=rotation,
    translation=np.asarray(get("translation"), np.float64).reshape(n, 3),
    width=np.asarray(get("width"), np.float64).reshape(n),
    depth=np.asarray(get("depth"), np.float64).reshape(n),
  )
  score = get("score", None)
  out["score"] = np.ones(n) if score is None else np.asarray(score, np.float64).reshape(n)
  mask = get("mask", None)
  if mask is not None:
    keep = np.asarray(mask, bool).reshape(n)
    out = {k: v[keep] for k, v in out.items()}
  return out


# --------------------------------------------------------------------------- 2D lines


def gripper_segments(width, depth, depth_base: float = DEPTH_BASE,
                     stub: float = STUB_LENGTH) -> np.ndarray:
  """The gripper's U shape as 3D segments in the gripper frame, ``(N, 4, 2, 3)`` (m).

  Segments: left finger, right finger (from the palm at ``x = -depth_base`` to the
  tips at ``x = depth``, at ``y = -+width/2``), palm (across ``y``), approach stub
  (from the palm centre back along ``-approach`` by ``stub``).
  """
  w = np.atleast_1d(np.asarray(width, np.float64))
  d = np.atleast_1d(np.asarray(depth, np.float64))
  w, d = np.broadcast_arrays(w, d)
  z = np.zeros_like(w)
  b = np.full_like(w, -depth_base)

  def pt(x, y):
    return np.stack([x, y, z], -1)

  left = np.stack([pt(b, -w / 2), pt(d, -w / 2)], 1)
  right = np.stack([pt(b, w / 2), pt(d, w / 2)], 1)
  palm = np.stack([pt(b, -w / 2), pt(b, w / 2)], 1)
  tail = np.stack([pt(b, z), pt(b - stub, z)], 1)
  return np.stack([left, right, palm, tail], 1)


def gripper_lines(grasps=None, K=None, *, rotation=None, translation=None, width=None,
                  depth=None, depth_base: float = DEPTH_BASE, stub: float = STUB_LENGTH):
  """Project grippers' U shapes into an image.

  Call as ``gripper_lines(grasps, K)`` (grasps as in :func:`grasp_arrays`) or with the
  keyword arrays ``rotation (N,3,3)``, ``translation (N,3)``, ``width (N,)``,
  ``depth (N,)``.

  Returns: ``(lines, visible)``: ``lines`` float ``(N, 4, 2, 2)`` pixel endpoints
  ``(u, v)`` of [left finger, right finger, palm, approach stub]; ``visible`` bool
  ``(N, 4)``: both endpoints in front of the camera (``z > 1 mm``).
  """
  if K is None:
    raise ValueError("gripper_lines: intrinsics K (3, 3) are required")
  if grasps is not None:
    g = grasp_arrays(grasps)
    rotation, translation, width, depth = g["rotation"], g["translation"], g["width"], g["depth"]
  rotation = np.asarray(rotation, np.float64).reshape(-1, 3, 3)
  translation = np.asarray(translation, np.float64).reshape(-1, 3)
  K = np.asarray(K, np.float64).reshape(3, 3)
  seg = gripper_segments(width, depth, depth_base, stub)  # (N,4,2,3)
  cam = np.einsum("nij,nsej->nsei", rotation, seg) + translation[:, None, None, :]
  z = cam[..., 2]
  zs = np.where(z > 1e-3, z, 1.0)
  u = K[0, 0] * cam[..., 0] / zs + K[0, 2]
  v = K[1, 1] * cam[..., 1] / zs + K[1, 2]
  return np.stack([u, v], -1), np.all(z > 1e-3, axis=-1)


def score_colors(scores, cmap: str = "jet") -> np.ndarray:
  """RGB uint8 colours ``(N, 3)`` for scores: blue (low) to red (high).

  Scores already in [0, 1] are used as they are (so colours compare across images);
  otherwise they are min-max normalised.
  """
  s = np.asarray(scores, np.float64).reshape(-1)
  if s.size and (s.min() < 0 or s.max() > 1):
    span = s.max() - s.min()
    s = (s - s.min()) / span if span > 0 else np.ones_like(s)
  rgba = matplotlib.colormaps[cmap](np.clip(s, 0, 1))
  return (rgba[:, :3] * 255).round().astype(np.uint8)


def draw_grasps(image_rgb, rotation=None, translation=None, width=None, depth=None, K=None,
                color=(255, 0, 0), scores=None, thickness: int = 2, grasps=None,
                depth_base: float = DEPTH_BASE, stub: float = STUB_LENGTH) -> np.ndarray:
  """Draw grippers on a copy of an RGB image.

  Args:
    image_rgb: uint8 ``(H, W, 3)`` RGB image (the image ``K`` describes).
    rotation, translation, width, depth: ``(N,3,3)``, ``(N,3)`` (m), ``(N,)`` (m),
      ``(N,)`` (m) camera-frame grasps; or pass ``grasps=`` instead.
    K: ``(3, 3)`` intrinsics.
    color: RGB colour used when ``scores`` is None.
    scores: optional ``(N,)``; colours by :func:`score_colors`, best drawn last (on top).
    thickness: line thickness in pixels.

  Returns: a new uint8 ``(H, W, 3)`` image.
  """
  img = np.asarray(image_rgb)
  if img.ndim != 3 or img.shape[2] != 3 or img.dtype != np.uint8:
    raise ValueError(f"draw_grasps: image_rgb must be uint8 (H, W, 3), got {img.dtype} {img.shape}")
  if grasps is not None:
    g = grasp_arrays(grasps)
    rotation, translation, width, depth = g["rotation"], g["translation"], g["width"], g["depth"]
    if scores is None and color is None:
      scores = g["score"]
  lines, visible = gripper_lines(rotation=rotation, translation=translation, width=width,
                                 depth=depth, K=K, depth_base=depth_base, stub=stub)
  n = lines.shape[0]
  if scores is not None:
    colors = score_colors(scores)
    order = np.argsort(np.asarray(scores).reshape(-1), kind="stable")
  else:
    colors = np.tile(np.asarray(color, np.uint8).reshape(1, 3), (n, 1))
    order = np.arange(n)
  out = np.ascontiguousarray(img.copy())
  limit = 4 * max(img.shape[:2])  # keep cv2 away from huge coordinates
  for i in order:
    c = tuple(int(x) for x in colors[i])
    for s in range(4):
      if not visible[i, s]:
        continue
      p0, p1 = np.clip(lines[i, s], -limit, limit)
      cv2.line(out, (int(round(p0[0])), int(round(p0[1]))),
               (int(round(p1[0])), int(round(p1[1]))), c, thickness, cv2.LINE_AA)
  return out


PICTURE_TOP = 15
"""Grasps a picture of predictions draws by default (the best, after the detector's NMS)."""

PICTURE_MIN_WIDTH = 960
"""A picture's frame is upscaled (by a whole factor) to at least this many pixels wide."""


PICTURE_RANKED = 5
"""How many of the drawn grasps carry their rank (1 = best) in a picture."""


def score_range(scores) -> tuple[float, float]:
  """The score span :func:`score_colors` maps to blue..red: ``(0, 1)`` when every score lies
  in [0, 1], else the scores' ``(min, max)``."""
  s = np.asarray(scores, np.float64).reshape(-1)
  if not s.size or (s.min() >= 0 and s.max() <= 1):
    return 0.0, 1.0
  return float(s.min()), float(s.max())


def picture_score_range(scores) -> tuple[float, float]:
  """The colour bar's span for the drawn ``scores``: their ``(min, max)``, so the colours
  separate the grasps drawn; equal scores fall back to :func:`score_range` (``(0, 1)`` for
  scores in [0, 1], else ``(score - 1, score)``)."""
  s = np.asarray(scores, np.float64).reshape(-1)
  lo, hi = (float(s.min()), float(s.max())) if s.size else (0.0, 1.0)
  if hi - lo > 1e-6 * max(1.0, abs(hi)):
    return lo, hi
  lo, hi = score_range(s)
  return (lo, hi) if hi - lo > 0 else (hi - 1.0, hi)


def upscale_frame(image_rgb, K,
                  min_width: int = PICTURE_MIN_WIDTH) -> tuple[np.ndarray, np.ndarray, int]:
  """``(image, K, factor)``: the frame enlarged by the smallest whole ``factor`` that makes
  it at least ``min_width`` pixels wide (1 when it already is), and its intrinsics (pixel
  centres kept: ``c' = factor * c + (factor - 1) / 2``)."""
  img = np.asarray(image_rgb)
  factor = max(1, -(-int(min_width) // img.shape[1]))
  K = np.asarray(K, np.float64).reshape(3, 3).copy()
  if factor == 1:
    return img, K, 1
  big = cv2.resize(img, (img.shape[1] * factor, img.shape[0] * factor),
                   interpolation=cv2.INTER_CUBIC)
  K[:2, :2] *= factor
  K[:2, 2] = factor * K[:2, 2] + (factor - 1) / 2
  return big, K, factor


def _colour_bar(height: int, lo: float, hi: float, width: int = 130,
                cmap: str = "jet") -> np.ndarray:
  """A white panel ``(height, width, 3)`` holding a vertical colour bar from ``lo`` (bottom)
  to ``hi`` (top) with five tick labels and the title "score"."""
  panel = np.full((height, width, 3), 255, np.uint8)
  top, bottom, x0, x1 = 44, height - 24, 14, 40
  if bottom - top < 20:
    return panel
  t = np.linspace(1, 0, bottom - top)
  bar = (matplotlib.colormaps[cmap](t)[:, :3] * 255).round().astype(np.uint8)
  panel[top:bottom, x0:x1] = bar[:, None]
  cv2.rectangle(panel, (x0, top), (x1 - 1, bottom - 1), (0, 0, 0), 1)
  font = cv2.FONT_HERSHEY_SIMPLEX
  cv2.putText(panel, "score", (x0 - 2, top - 16), font, 0.6, (0, 0, 0), 1, cv2.LINE_AA)
  for k in range(5):
    frac = k / 4
    y = int(round(bottom - 1 - frac * (bottom - top - 1)))
    cv2.line(panel, (x1, y), (x1 + 6, y), (0, 0, 0), 1)
    cv2.putText(panel, f"{lo + frac * (hi - lo):.2f}", (x1 + 10, y + 6), font, 0.55, (0, 0, 0), 1,
                cv2.LINE_AA)
  return panel


def grasp_picture(image_rgb, grasps, K, top: int = PICTURE_TOP, min_width: int = PICTURE_MIN_WIDTH,
                  title: str = "") -> np.ndarray:
  """A picture of predictions a person can read: the ``top`` best grasps on the upscaled frame,
  a score colour bar and a legend.

  The frame is enlarged to at least ``min_width`` pixels wide (:func:`upscale_frame`); each
  gripper is drawn as its U shape (fingers, palm, approach stub; :func:`gripper_lines`) in
  its score's colour over a dark outline, best on top; the :data:`PICTURE_RANKED` best carry
  their rank (1 = best) at the palm. Right: the colour bar over the drawn scores
  (:func:`picture_score_range`). Below: ``title``, then a legend line (how many grasps of how
  many are drawn, what the colours and numbers mean).

  Args:
    image_rgb: uint8 ``(H, W, 3)`` RGB frame; K: its ``(3, 3)`` intrinsics.
    grasps: ``(N, 17)`` GraspNet rows (or anything :func:`grasp_arrays` takes), e.g. the
      output of the detector (already NMS-ed); the ``top`` highest scores are drawn.
    top: how many to draw (0 draws none).

  Returns: uint8 ``(H', W', 3)`` RGB, ``W' >= min_width + 130``.
  """
  img = np.asarray(image_rgb)
  if img.ndim != 3 or img.shape[2] != 3 or img.dtype != np.uint8:
    raise ValueError(f"grasp_picture: image_rgb must be uint8 (H, W, 3), got {img.dtype} "
                     f"{img.shape}")
  if top < 0:
    raise ValueError(f"grasp_picture: top must be >= 0, got {top}")
  g = grasp_arrays(grasps) if grasps is not None and len(np.asarray(grasps).reshape(-1)) else None
  total = 0 if g is None else len(g["score"])
  big, K_big, factor = upscale_frame(img, K, min_width)
  out = np.ascontiguousarray(big.copy())
  chosen = np.argsort(-g["score"], kind="stable")[:top] if total else np.zeros(0, int)
  lo, hi = picture_score_range(g["score"][chosen]) if len(chosen) else (0.0, 1.0)
  thickness = max(2, int(round(big.shape[1] / 480)))
  if len(chosen):
    sel = {k: v[chosen] for k, v in g.items()}
    lines, visible = gripper_lines(rotation=sel["rotation"], translation=sel["translation"],
                                   width=sel["width"], depth=sel["depth"], K=K_big)
    s = (np.clip(sel["score"], lo, hi) - lo) / max(hi - lo, 1e-12)
    colours = score_colors(s)
    limit = 4 * max(out.shape[:2])
    font = cv2.FONT_HERSHEY_SIMPLEX
    for rank in range(len(chosen) - 1, -1, -1):  # worst first, best on top
      c = tuple(int(x) for x in colours[rank])
      for pass_colour, extra in (((20, 20, 20), 2), (c, 0)):
        for seg in range(4):
          if not visible[rank, seg]:
            continue
          p0, p1 = np.clip(lines[rank, seg], -limit, limit)
          a, b = np.round(p0).astype(int), np.round(p1).astype(int)
          cv2.line(out, (int(a[0]), int(a[1])), (int(b[0]), int(b[1])), pass_colour,
                   thickness + extra, cv2.LINE_AA)
      if rank < PICTURE_RANKED and visible[rank, 2]:
        u, v = lines[rank, 2].mean(axis=0)
        if 0 <= u < out.shape[1] and 0 <= v < out.shape[0]:
          label, org = str(rank + 1), (int(u) + 4, int(v) - 4)
          cv2.putText(out, label, org, font, 0.55, (0, 0, 0), 3, cv2.LINE_AA)
          cv2.putText(out, label, org, font, 0.55, (255, 255, 255), 1, cv2.LINE_AA)
  panel = _colour_bar(out.shape[0], lo, hi)
  canvas = np.concatenate([out, panel], axis=1)
  legend = (f"{len(chosen)} best of {total} grasps"
            + (f" (scores {g['score'].min():.2f}-{g['score'].max():.2f})" if total else "")
            + f"; colour = score, numbers = rank of the {min(PICTURE_RANKED, len(chosen))} best"
            + (f"; frame upscaled x{factor}" if factor > 1 else ""))
  strip = np.full((34 if not title else 60, canvas.shape[1], 3), 255, np.uint8)
  y = 22
  if title:
    cv2.putText(strip, title, (10, y), cv2.FONT_HERSHEY_SIMPLEX, 0.6, (0, 0, 0), 1, cv2.LINE_AA)
    y += 26
  cv2.putText(strip, legend, (10, y), cv2.FONT_HERSHEY_SIMPLEX, 0.55, (60, 60, 60), 1, cv2.LINE_AA)
  return np.concatenate([canvas, strip], axis=0)


# --------------------------------------------------------------------------- 3D meshes


def gripper_boxes(width, depth, height: float = HEIGHT, finger_width: float = FINGER_WIDTH,
                  depth_base: float = DEPTH_BASE) -> np.ndarray:
  """Axis-aligned boxes of the metric's gripper in the gripper frame, ``(N, 3, 2, 3)``.

  ``boxes[n, b] = (lo, hi)`` for b in [left finger, right finger, palm] (metres).
  """
  w = np.atleast_1d(np.asarray(width, np.float64))
  d = np.atleast_1d(np.asarray(depth, np.float64))
  w, d = np.broadcast_arrays(w, d)
  h2 = np.full_like(w, height / 2)
  b = np.full_like(w, -depth_base)
  left = np.stack([np.stack([b, -w / 2 - finger_width, -h2], -1),
                   np.stack([d, -w / 2, h2], -1)], 1)
  right = np.stack([np.stack([b, w / 2, -h2], -1),
                    np.stack([d, w / 2 + finger_width, h2], -1)], 1)
  palm = np.stack([np.stack([b - finger_width, -w / 2 - finger_width, -h2], -1),
                   np.stack([b, w / 2 + finger_width, h2], -1)], 1)
  return np.stack([left, right, palm], 1)


def gripper_mesh(rotation, translation, width, depth, height: float = HEIGHT,
                 finger_width: float = FINGER_WIDTH, depth_base: float = DEPTH_BASE,
                 color=None, scores=None):
  """Triangle mesh of one or many grippers (the metric's boxes), camera frame.

  Args:
    rotation: ``(3,3)`` or ``(N,3,3)``; translation ``(3,)`` or ``(N,3)`` (m);
      width, depth: scalars or ``(N,)`` (m).
    height, finger_width, depth_base: gripper dimensions (m), metric defaults.
    color: optional RGB uint8 face colour for all; ``scores`` colours by score.

  Returns: one ``trimesh.Trimesh`` with 3 boxes (12 triangles each) per gripper.
  """
  rotation = np.asarray(rotation, np.float64).reshape(-1, 3, 3)
  translation = np.asarray(translation, np.float64).reshape(-1, 3)
  n = rotation.shape[0]
  w = np.broadcast_to(np.asarray(width, np.float64).reshape(-1), (n,))
  d = np.broadcast_to(np.asarray(depth, np.float64).reshape(-1), (n,))
  boxes = gripper_boxes(w, d, height, finger_width, depth_base)  # (n,3,2,3)
  unit = trimesh.creation.box(extents=(1.0, 1.0, 1.0))
  uv, uf = np.asarray(unit.vertices), np.asarray(unit.faces)  # vertices in [-0.5, 0.5]
  lo, hi = boxes[:, :, 0], boxes[:, :, 1]
  local = (lo + hi)[:, :, None] / 2 + (hi - lo)[:, :, None] * uv[None, None]  # (n,3,8,3)
  verts = np.einsum("nij,nbkj->nbki", rotation, local) + translation[:, None, None]
  verts = verts.reshape(-1, 3)
  offsets = (np.arange(n * 3) * len(uv))[:, None, None]
  faces = (uf[None] + offsets).reshape(-1, 3)
  mesh = trimesh.Trimesh(vertices=verts, faces=faces, process=False)
  per = 3 * len(uf)
  if scores is not None:
    cols = np.repeat(score_colors(scores), per, axis=0)
  else:
    cols = np.tile(np.asarray((255, 0, 0) if color is None else color, np.uint8), (n * per, 1))
  mesh.visual.face_colors = np.concatenate([cols, np.full((len(cols), 1), 255, np.uint8)], 1)
  return mesh


def scene_glb(path, points_or_mesh, colors=None, grasps=None, max_grasps: int | None = 200,
              height: float = HEIGHT, finger_width: float = FINGER_WIDTH,
              depth_base: float = DEPTH_BASE) -> Path:
  """Write a GLB scene: a point cloud (or mesh) plus grippers, atomically.

  Args:
    path: output ``.glb`` path.
    points_or_mesh: ``(N, 3)`` or ``(H, W, 3)`` points (m; rows with ``z <= 0`` or
      non-finite are dropped) or a ``trimesh.Trimesh``.
    colors: optional colours for the points: ``(N, 3)`` / ``(H, W, 3)`` uint8 RGB
      (or floats in [0, 1]).
    grasps: optional grasps (see :func:`grasp_arrays`), coloured by score; the
      ``max_grasps`` best are drawn.

  Returns: the written path.
  """
  path = Path(path)
  scene = trimesh.Scene()
  if isinstance(points_or_mesh, trimesh.Trimesh):
    scene.add_geometry(points_or_mesh, node_name="scene")
  else:
    pts = np.asarray(points_or_mesh, np.float64).reshape(-1, 3)
    keep = np.all(np.isfinite(pts), 1) & (pts[:, 2] > 0)
    cols = None
    if colors is not None:
      c = np.asarray(colors).reshape(-1, 3)
      if c.shape[0] != pts.shape[0]:
        raise ValueError(f"scene_glb: {c.shape[0]} colours for {pts.shape[0]} points")
      if c.dtype != np.uint8:
        c = (np.clip(c, 0, 1) * 255).round().astype(np.uint8)
      cols = np.concatenate([c[keep], np.full((int(keep.sum()), 1), 255, np.uint8)], 1)
    if keep.any():
      scene.add_geometry(trimesh.PointCloud(pts[keep], colors=cols), node_name="points")
  if grasps is not None:
    g = grasp_arrays(grasps)
    order = np.argsort(-g["score"], kind="stable")
    if max_grasps is not None:
      order = order[:max_grasps]
    if len(order):
      mesh = gripper_mesh(g["rotation"][order], g["translation"][order], g["width"][order],
                          g["depth"][order], height, finger_width, depth_base,
                          scores=g["score"][order])
      scene.add_geometry(mesh, node_name="grippers")
  data = scene.export(file_type="glb")
  atomic_write_bytes(path, data)
  return path
