"""Scene pictures: a contact sheet of one frame and a 3D GLB of the scene with grasps.

* :func:`frame_ground_truth`: the ground-truth grasps of one frame as graspnetAPI's
  ``loadGrasp`` gives them (``0 < mu <= fric_coef_thresh``, no scene collision), also
  without self collision, restricted to grasps whose approach points away from the
  camera (``a_z > 0``) and whose grasp point is visible in that frame (projects inside
  the image, onto a valid depth pixel, at most ``visible_tol`` behind the observed
  surface). Used by ``show-scene`` and by the ground-truth dumps of the benchmark
  tests.
* :func:`contact_sheet`: RGB | RGB with grasps | segmentation on the top row, the
  kinect depth | the realsense depth | the noise-free depth (``depth_clean/``, if
  present) on the bottom row; depths share one colour scale, invalid pixels black.
* :func:`scene_glb`: the frame's point cloud plus a sample of grasps as grippers.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from graspjax import geometry
from graspjax.data.graspnet import GraspNetDataset
from graspjax.io import atomic_write_image
from graspjax.viz import grippers


def frame_ground_truth(dataset, scene: int, frame: int, fric_coef_thresh: float = 0.4,
                       visible_tol: float = 0.01, depth: np.ndarray | None = None) -> np.ndarray:
  """Visible, collision-free ground-truth grasps of a frame, float32 ``(N, 17)``.

  Args:
    dataset: a :class:`graspjax.data.graspnet.GraspNetDataset` (one camera).
    scene, frame: which image.
    fric_coef_thresh: keep ``0 < mu <= thresh`` (score ``1.1 - mu``).
    visible_tol: metres a grasp point may lie behind the observed depth.
    depth: optional depth image (m) to test visibility against; default the frame's
      clean depth (``depth_clean/``) when present, else its sensor depth.

  Returns: GraspNet rows in the camera frame of that image.
  """
  g = dataset.scene_grasps(scene, frame, fric_coef_thresh=fric_coef_thresh, self_collision=True)
  arr = np.asarray(g.to_array(), np.float32)
  if len(arr) == 0:
    return arr
  if depth is None:
    clean = dataset.camera_dir(scene) / "depth_clean" / f"{frame:04d}.png"
    if clean.is_file():
      depth = cv2.imread(str(clean), cv2.IMREAD_UNCHANGED).astype(np.float32) / 1000.0
    else:
      depth = dataset.depth(scene, frame)
  K = dataset.camK(scene)
  t = arr[:, 13:16].astype(np.float64)
  approach_z = arr[:, 4 + 6]  # R[2, 0]: z component of the approach column
  h, w = depth.shape
  uv = np.asarray(geometry.project(t, K))
  u = np.round(uv[:, 0]).astype(np.int64)
  v = np.round(uv[:, 1]).astype(np.int64)
  inside = (t[:, 2] > 0) & (u >= 0) & (u < w) & (v >= 0) & (v < h)
  d = np.zeros(len(arr), np.float32)
  d[inside] = depth[v[inside], u[inside]]
  visible = inside & (d > 0) & (t[:, 2] <= d + visible_tol)
  return arr[visible & (approach_z > 0)]


def _colour_depth(depth: np.ndarray, lo: float, hi: float) -> np.ndarray:
  x = np.clip((depth - lo) / max(hi - lo, 1e-6), 0, 1)
  img = cv2.applyColorMap((x * 255).astype(np.uint8), cv2.COLORMAP_TURBO)[..., ::-1]
  return np.where(depth[..., None] > 0, img, 0).astype(np.uint8)


def _colour_label(label: np.ndarray) -> np.ndarray:
  rng = np.random.default_rng(12345)
  lut = rng.integers(40, 256, (256, 3)).astype(np.uint8)
  lut[0] = (30, 30, 30)
  return lut[label]


def _title(img: np.ndarray, text: str) -> np.ndarray:
  img = np.ascontiguousarray(img.copy())
  scale = max(0.3, img.shape[1] / 900)
  cv2.putText(img, text, (4, int(14 * scale / 0.4)), cv2.FONT_HERSHEY_SIMPLEX, scale,
              (255, 255, 255), 1, cv2.LINE_AA)
  return img


def contact_sheet(root, scene: int, camera: str, frame: int, out, max_grasps: int = 50,
                  seed: int = 0) -> Path:
  """Write a PNG contact sheet of one frame (see the module docstring).

  Args:
    root: dataset root.
    scene, camera, frame: which image.
    out: output PNG path (written atomically).
    max_grasps: grasps drawn (a seeded random sample of the frame's ground truth).
    seed: sampling seed.

  Returns: the written path.
  """
  ds = GraspNetDataset(root, camera)
  rgb = ds.rgb(scene, frame)
  label = ds.label(scene, frame)
  gt = frame_ground_truth(ds, scene, frame)
  if len(gt) > max_grasps:
    gt = gt[np.random.default_rng(seed).choice(len(gt), max_grasps, replace=False)]
  K = ds.camK(scene)
  drawn = (grippers.draw_grasps(rgb, grasps=gt, K=K, scores=gt[:, 0], thickness=1) if len(gt)
           else rgb)
  depths = {}
  for cam in ("kinect", "realsense"):
    other = GraspNetDataset(root, cam)
    if other.frame_path(scene, "depth", frame).is_file():
      depths[cam] = other.depth(scene, frame)
  clean = ds.camera_dir(scene) / "depth_clean" / f"{frame:04d}.png"
  if clean.is_file():
    depths[f"{camera} clean"] = cv2.imread(str(clean), cv2.IMREAD_UNCHANGED).astype(np.float32) / 1000
  valid = np.concatenate([d[d > 0] for d in depths.values()] or [np.zeros(1)])
  lo, hi = (np.percentile(valid, 1), np.percentile(valid, 99)) if valid.size > 1 else (0.0, 1.0)
  h, w = rgb.shape[:2]
  top = [_title(rgb, f"{camera} rgb s{scene} f{frame}"), _title(drawn, f"{len(gt)} gt grasps"),
         _title(_colour_label(label), "label")]
  bottom = []
  for name, d in depths.items():
    d = d if d.shape == (h, w) else cv2.resize(d, (w, h), interpolation=cv2.INTER_NEAREST)
    bottom.append(_title(_colour_depth(d, lo, hi), f"depth {name} {lo:.2f}-{hi:.2f} m"))
  while len(bottom) < 3:
    bottom.append(np.zeros_like(rgb))
  sheet = np.concatenate([np.concatenate(top, 1), np.concatenate(bottom[:3], 1)], 0)
  return atomic_write_image(out, sheet)


def scene_glb(root, scene: int, camera: str, frame: int, out, max_grasps: int = 100,
              seed: int = 0) -> Path:
  """Write a GLB of the frame's point cloud (camera frame) with sampled ground-truth grasps."""
  ds = GraspNetDataset(root, camera)
  points, colors = ds.scene_point_cloud(scene, frame)
  gt = frame_ground_truth(ds, scene, frame)
  if len(gt) > max_grasps:
    gt = gt[np.random.default_rng(seed).choice(len(gt), max_grasps, replace=False)]
  return grippers.scene_glb(out, points, colors=colors, grasps=gt if len(gt) else None,
                            max_grasps=max_grasps)
