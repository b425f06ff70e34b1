"""Pictures of ground-truth (or predicted) Angle-View Heatmaps.

:func:`avh_overlay` blends the AVH's maximum over classes onto the image as a heatmap
(one flat block per grid cell); :func:`draw_cell_classes` draws the top classes of the
strongest cells as grippers (rotation = the class's anchor, translation = the cell
centre back-projected at the cell's median valid depth); :func:`labels_picture` does
both (save it with :func:`graspjax.io.atomic_write_image`). numpy in, numpy out; not jit code.
"""

from __future__ import annotations

import cv2
import numpy as np

from graspjax import geometry as geo
from graspjax.viz.grippers import draw_grasps


def avh_overlay(rgb: np.ndarray, avh: np.ndarray, alpha: float = 0.55) -> np.ndarray:
  """uint8 ``(H, W, 3)``: ``rgb`` with ``max_c avh`` (``(G_H, G_W, C)``, values in [0, 1])
  as a jet heatmap; cells with no positive class keep the plain (dimmed) image."""
  rgb = np.asarray(rgb)
  if rgb.dtype != np.uint8 or rgb.ndim != 3 or rgb.shape[2] != 3:
    raise ValueError(f"avh_overlay: rgb must be uint8 (H, W, 3), got {rgb.dtype} {rgb.shape}")
  h, w = rgb.shape[:2]
  heat = np.asarray(avh, np.float32).max(-1)
  up = cv2.resize(heat, (w, h), interpolation=cv2.INTER_NEAREST)
  colour = cv2.applyColorMap(np.clip(up * 255, 0, 255).astype(np.uint8), cv2.COLORMAP_JET)[..., ::-1]
  base = (rgb.astype(np.float32) * 0.6)
  a = np.where(up[..., None] > 0, alpha, 0.0)
  return np.clip(base * (1 - a) + colour.astype(np.float32) * a, 0, 255).astype(np.uint8)


def strongest_cells(avh: np.ndarray, num_cells: int) -> list[tuple[int, int]]:
  """The ``num_cells`` cells with the most positive mass (sum over classes), best first."""
  mass = np.asarray(avh, np.float32).sum(-1)
  order = np.argsort(-mass.ravel(), kind="stable")[:num_cells]
  gw = mass.shape[1]
  return [(int(i // gw), int(i % gw)) for i in order if mass.ravel()[i] > 0]


def draw_cell_classes(image: np.ndarray, avh: np.ndarray, K, depth, num_views: int, num_angles: int,
                      num_cells: int = 6, top_k: int = 3, width: float = 0.05,
                      gripper_depth: float = 0.02) -> np.ndarray:
  """Draw the ``top_k`` classes of the ``num_cells`` strongest cells as grippers.

  Args:
    image: uint8 ``(H, W, 3)``, the image ``K`` and ``depth`` describe.
    avh: ``(G_H, G_W, V*A)``.
    K: ``(3, 3)``; depth: ``(H, W)`` metres (0 invalid).
    num_views, num_angles: V, A of the AVH.
  """
  h, w = image.shape[:2]
  gh, gw, _ = avh.shape
  anchors = np.asarray(geo.class_rotations(num_views, num_angles))
  centres = np.asarray(geo.cell_centers((h, w), (gh, gw)))
  rots, trans, scores = [], [], []
  for gy, gx in strongest_cells(avh, num_cells):
    block = depth[gy * h // gh:(gy + 1) * h // gh, gx * w // gw:(gx + 1) * w // gw]
    valid = block[block > 0]
    if valid.size == 0:
      continue
    z = float(np.median(valid))
    t = np.asarray(geo.back_project(centres[gy, gx], z, K))
    for c in np.argsort(-avh[gy, gx], kind="stable")[:top_k]:
      if avh[gy, gx, c] <= 0:
        break
      rots.append(anchors[c])
      trans.append(t - gripper_depth * anchors[c][:, 0])  # fingertips reach the surface point
      scores.append(float(avh[gy, gx, c]))
  if not rots:
    return image.copy()
  n = len(rots)
  return draw_grasps(image, rotation=np.asarray(rots), translation=np.asarray(trans),
                     width=np.full(n, width), depth=np.full(n, gripper_depth), K=K,
                     color=(255, 255, 255), thickness=1)


def labels_picture(rgb, avh, K, depth, num_views: int, num_angles: int, num_cells: int = 6,
                   top_k: int = 3) -> np.ndarray:
  """Image | heatmap with grippers, side by side, uint8 ``(H, 2W, 3)``."""
  over = avh_overlay(rgb, avh)
  over = draw_cell_classes(over, avh, K, depth, num_views, num_angles, num_cells, top_k)
  return np.concatenate([np.asarray(rgb, np.uint8), over], axis=1)

