"""Where candidates may go: the AVH cells of a frame's workspace, with or without ground truth.

The authors' released code keeps candidates inside the workspace (the objects on the table).
:class:`graspjax.inference.FrameConfig` ``workspace`` chooses the cells the detector may
place candidates at (:func:`candidate_cells`):

* ``all``: every cell (the paper's search; no restriction);
* ``gt``: cells whose region of the frame holds at least one object pixel of the frame's
  ground-truth segmentation (:func:`segmentation_cells`). USES GROUND TRUTH: dataset dumps
  only, and results of such runs must say so;
* ``plane``: cells holding at least one valid depth point more than ``margin`` (default 1 cm)
  above the table plane fitted to the frame's own depth (:func:`fit_table_plane`,
  :func:`plane_cells`). Needs no ground truth, so it also works on a single frame.

The plane fit runs once per frame on the host (numpy): every valid pixel is back-projected
with K; RANSAC on a fixed-seed subsample of those points finds the plane with the most points
within ``inlier_distance``; a least-squares fit (the smallest principal axis) of all of the
frame's points within that distance of it, done twice, gives the plane. The table is assumed
to be the frame's largest plane; a frame where no plane holds ``min_inlier_fraction`` of the
valid points raises :class:`PlaneNotFoundError`.

Pixels map to cells with the rule of :func:`graspjax.search.fas.cell_depths` over the region
of the frame the network sees (:func:`graspjax.data.frames.network_crop`):
:func:`pixel_cells`.
"""

from __future__ import annotations

import dataclasses
from typing import Callable

import numpy as np

from graspjax.data import frames as frames_lib
from graspjax.data.frames import InputError

WORKSPACES = ("all", "gt", "plane")
"""The values of ``FrameConfig.workspace``."""


class PlaneNotFoundError(InputError):
  """The frame's depth holds no plane that could be the table (see :func:`fit_table_plane`)."""


@dataclasses.dataclass(frozen=True)
class PlaneFit:
  """RANSAC settings of :func:`fit_table_plane` (the defaults suit frames of 0.2-2 m depth).

  Attributes:
    sample: points RANSAC draws its hypotheses from and scores them on (a fixed-seed
      subsample of the valid points).
    iterations: plane hypotheses (three sample points each).
    inlier_distance: metres from a plane within which a point supports it.
    min_inlier_fraction: the best plane must hold at least this fraction of the sample,
      else :class:`PlaneNotFoundError`.
    seed: seed of the subsample and the hypotheses (the fit is deterministic).
  """

  sample: int = 4096
  iterations: int = 256
  inlier_distance: float = 0.005
  min_inlier_fraction: float = 0.2
  seed: int = 0


def back_project(depth, K) -> tuple[np.ndarray, np.ndarray]:
  """``(points (H, W, 3) float64 camera frame, valid (H, W) bool)`` of a depth image in
  metres (0 or non-finite = invalid) and its intrinsics ``K (3, 3)``; pixel ``(u, v)`` is
  at column ``u``, row ``v``."""
  depth = np.asarray(depth, np.float64)
  K = np.asarray(K, np.float64)
  valid = np.isfinite(depth) & (depth > 0)
  z = np.where(valid, depth, 0.0)
  v, u = np.indices(depth.shape, dtype=np.float64)
  x = (u - K[0, 2]) * z / K[0, 0]
  y = (v - K[1, 2]) * z / K[1, 1]
  return np.stack([x, y, z], -1), valid


def _least_squares_plane(points: np.ndarray) -> tuple[np.ndarray, float]:
  """The plane ``n . p + d = 0`` (unit ``n``) of least squared distances to ``points``."""
  centre = points.mean(0)
  normal = np.linalg.svd(points - centre, full_matrices=False)[2][-1]
  return normal, -float(normal @ centre)


def fit_table_plane(depth, K, fit: PlaneFit = PlaneFit()) -> tuple[np.ndarray, float]:
  """The table plane of a frame: ``(normal (3,) unit float64, offset)``; the height of a
  camera-frame point ``p`` above the table is ``normal @ p + offset`` (oriented so the
  camera, at the origin, is above it: ``offset > 0``).

  Args:
    depth: ``(H, W)`` metres, 0 = invalid; K: ``(3, 3)`` its intrinsics.
    fit: the RANSAC settings (:class:`PlaneFit`).

  Raises: :class:`PlaneNotFoundError` when the frame has fewer than 3 valid pixels, or no
  plane holds ``fit.min_inlier_fraction`` of the sampled points.
  """
  points, valid = back_project(depth, K)
  pts = points[valid]
  if pts.shape[0] < 3:
    raise PlaneNotFoundError(f"workspace=plane: the depth image has {pts.shape[0]} valid pixels; "
                             "fitting the table plane needs at least 3")
  rng = np.random.default_rng(fit.seed)
  sample = pts if pts.shape[0] <= fit.sample else pts[rng.choice(pts.shape[0], fit.sample,
                                                                  replace=False)]
  trio = sample[rng.integers(0, sample.shape[0], (fit.iterations, 3))]  # (I, 3 points, 3)
  normals = np.cross(trio[:, 1] - trio[:, 0], trio[:, 2] - trio[:, 0])
  norms = np.linalg.norm(normals, axis=-1)
  ok = norms > 1e-12
  best_count = 0
  if ok.any():
    normals = normals[ok] / norms[ok, None]
    offsets = -np.einsum("ij,ij->i", normals, trio[ok, 0])
    counts = (np.abs(sample @ normals.T + offsets) < fit.inlier_distance).sum(0)
    best = int(np.argmax(counts))
    best_count = int(counts[best])
  needed = fit.min_inlier_fraction * sample.shape[0]
  if best_count < max(needed, 3):
    raise PlaneNotFoundError(f"workspace=plane: no plane in the depth image holds "
                             f"{fit.min_inlier_fraction:.0%} of {sample.shape[0]} sampled points "
                             f"within {fit.inlier_distance} m (the best holds {best_count}); the "
                             "frame shows no table to fit")
  normal, offset = normals[best], float(offsets[best])
  for _ in range(2):  # least squares on every point near the current plane
    near = pts[np.abs(pts @ normal + offset) < fit.inlier_distance]
    if near.shape[0] < 3:
      break
    normal, offset = _least_squares_plane(near)
  if offset < 0:
    normal, offset = -normal, -offset
  return normal, offset


def pixel_cells(mask, image_wh, mode: str, grid_hw) -> np.ndarray:
  """bool ``(G_H, G_W)``: the AVH cells whose region of the frame holds at least one True
  pixel of ``mask (H, W)`` (the full frame), with the pixel -> cell rule of
  :func:`graspjax.search.fas.cell_depths` over the network's region of the frame
  (:func:`graspjax.data.frames.network_crop`)."""
  mask = np.asarray(mask, bool)
  x0, y0, cw, ch = frames_lib.network_crop(mask.shape, image_wh, mode)
  region = mask[y0:y0 + ch, x0:x0 + cw]
  gh, gw = grid_hw
  rows = np.floor((np.arange(ch) + 0.5) * (gh / ch)).astype(np.int64)
  cols = np.floor((np.arange(cw) + 0.5) * (gw / cw)).astype(np.int64)
  out = np.zeros((gh, gw), bool)
  yy, xx = np.nonzero(region)
  out[rows[yy], cols[xx]] = True
  return out


def segmentation_cells(label, image_wh, mode: str, grid_hw) -> np.ndarray:
  """USES GROUND TRUTH. bool ``(G_H, G_W)``: the cells holding an object pixel of the
  segmentation ``label (H, W)`` (ints, 0 = background)."""
  return pixel_cells(np.asarray(label) > 0, image_wh, mode, grid_hw)


def above_plane(depth, K, margin: float, fit: PlaneFit = PlaneFit()) -> np.ndarray:
  """bool ``(H, W)``: the valid pixels of ``depth`` more than ``margin`` m above its table
  plane (:func:`fit_table_plane`)."""
  normal, offset = fit_table_plane(depth, K, fit)
  points, valid = back_project(depth, K)
  return valid & (points @ normal + offset > margin)


def plane_cells(depth, K, image_wh, mode: str, grid_hw, margin: float = 0.01,
                fit: PlaneFit = PlaneFit()) -> np.ndarray:
  """bool ``(G_H, G_W)``: the cells holding at least one valid point of the full-frame
  ``depth`` (intrinsics ``K``) more than ``margin`` m above the frame's table plane. No
  ground truth is used."""
  return pixel_cells(above_plane(depth, K, margin, fit), image_wh, mode, grid_hw)


def candidate_cells(workspace: str, image_wh, mode: str, grid_hw, depth=None, K=None,
                    label: Callable[[], np.ndarray] | None = None,
                    margin: float = 0.01) -> np.ndarray | None:
  """The cells the detector may place candidates at (``FrameConfig.workspace``): None for
  ``all`` (every cell), :func:`segmentation_cells` of ``label()`` for ``gt``,
  :func:`plane_cells` of ``depth`` and ``K`` (the full frame) for ``plane``.

  Raises: :class:`graspjax.data.frames.InputError` for ``gt`` without a segmentation
  (``label`` None: a single frame), :class:`PlaneNotFoundError` when ``plane`` finds no table.
  """
  if workspace == "all":
    return None
  if workspace == "gt":
    if label is None:
      raise InputError("frame.workspace=gt: a single frame has no ground-truth segmentation; it "
                       "applies to dataset dumps only (frame.workspace=plane needs none)")
    return segmentation_cells(label(), image_wh, mode, grid_hw)
  if workspace == "plane":
    return plane_cells(depth, K, image_wh, mode, grid_hw, margin)
  raise InputError(f"frame.workspace: expected one of {WORKSPACES}, got {workspace!r}")
