"""Pictures of predicted grasps on the user's own frame (``graspjax predict --viz / --glb``)."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from graspjax import geometry
from graspjax.io import atomic_write_bytes
from graspjax.viz import grippers


def save_grasp_picture(path, rgb: np.ndarray, grasps: np.ndarray, K: np.ndarray,
                       top: int = grippers.PICTURE_TOP, title: str = "") -> Path:
  """PNG (whatever the suffix) of the ``top`` best of ``grasps`` ``(N, 17)`` on ``rgb`` uint8
  ``(H, W, 3)`` (intrinsics ``K`` ``(3, 3)``), upscaled to a readable size, with a score
  colour bar and a legend (:func:`graspjax.viz.grippers.grasp_picture`); the frame alone
  (and the legend "0 best of 0 grasps") when there is none."""
  img = grippers.grasp_picture(rgb, grasps, K, top=top, title=title)
  ok, buf = cv2.imencode(".png", np.ascontiguousarray(img[..., ::-1]))
  if not ok:
    raise OSError(f"could not encode {path}")
  return atomic_write_bytes(path, buf.tobytes())


def depth_scene_glb(path, depth: np.ndarray, rgb: np.ndarray, K: np.ndarray, grasps: np.ndarray) -> None:
  """GLB of the frame's back-projected depth (coloured by ``rgb``) with the grippers."""
  points = np.asarray(geometry.depth_to_points(depth, K)).reshape(-1, 3)
  grippers.scene_glb(path, points, rgb.reshape(-1, 3), grasps if len(grasps) else None)
