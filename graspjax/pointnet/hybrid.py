"""Fang et al.'s orientations searched by our FAS: the ``pointnet_fas`` dump source.

The trained point-cloud network (:func:`graspjax.pointnet.trainer.make_predictor`, the
``pointnet`` comparator's predictor, run on the same full-resolution frame) predicts grasps;
:func:`grasps_to_avh` turns them into an Angle-View Heatmap on the AVN's grid, which the
detector then decodes and searches with FAS exactly as it does the AVN's AVH (the ``avn``
source). So the row measures Fang et al.'s choice of where and how to grasp, with our
search choosing the width and depth and testing collisions.

A predicted grasp (GraspNet row: score, width, height, depth, R row-major, t, object id)
lands in the AVH as the label rasteriser places a ground-truth grasp
(:func:`graspjax.avn.labels.grasp_classes_and_cells`, with the identity camera pose and no
visibility test): its translation ``t`` projected with the network image's K into its grid
cell, its approach (column 0 of R) to the nearest AVN view and its closing axis (column 1)
to the nearest in-plane angle modulo pi, class ``view * A + angle``. Grasps that approach
toward the camera (no AVN view) or project outside the image are dropped, as the label
rasteriser drops them. The value of a (cell, class) is the highest score of the grasps that
land there; (cell, class) pairs no grasp lands in are ``-inf``, so they never become
candidates.
"""

from __future__ import annotations

import functools
from typing import Callable

import jax
import jax.numpy as jnp
import numpy as np

from graspjax import registry
from graspjax.avn import labels as labels_lib

Predictor = Callable[[np.ndarray, np.ndarray, np.ndarray], np.ndarray]
"""``predict(rgb, depth, K) -> (N, 17)`` camera-frame grasps (GraspNet rows)."""


def load_predictor(checkpoint, overrides=()) -> Predictor:
  """The trained point-cloud network's predictor of a ``graspjax train`` workdir (the
  ``pointnet`` comparator's: :func:`graspjax.pointnet.trainer.make_predictor`), with
  ``overrides`` (``KEY=VALUE``) of its config, as the comparator takes them (a dump's
  ``--set predictor.KEY=VALUE``)."""
  if not checkpoint:
    raise ValueError("source pointnet_fas needs the point-cloud network's training workdir "
                     "(--checkpoint RUN of a PointNetTrainConfig run)")
  return registry.predictor("pointnet", checkpoint, overrides)


def grasp_table(grasps) -> labels_lib.GraspTable:
  """The ``(N, 17)`` grasps as a label :class:`graspjax.avn.labels.GraspTable` in their own
  camera frame (rows padded to a power of two, at least 16, so few shapes compile): point
  ``t``, approach and closing the columns 0 and 1 of R, a friction every label rule keeps."""
  g = np.asarray(grasps, np.float32).reshape(-1, 17)
  n = g.shape[0]
  size = 1 << max(4, int(np.ceil(np.log2(max(n, 1)))))
  rot = g[:, 4:13].reshape(-1, 3, 3)
  table = labels_lib.GraspTable(
    point=g[:, 13:16], approach=rot[:, :, 0], closing=rot[:, :, 1],
    friction=np.full((n,), 0.1, np.float32), width=g[:, 1], depth=g[:, 3],
    object_index=np.zeros((n,), np.int32), mask=np.ones((n,), bool))
  return labels_lib.pad_table(table, size)


def label_config(num_views: int, num_angles: int, grid) -> labels_lib.LabelConfig:
  """The label rules a predicted grasp is placed with: the AVN's V, A and grid, no
  visibility test, the default approach rule (away from the camera)."""
  return labels_lib.LabelConfig(num_views=num_views, num_angles=num_angles,
                                grid=tuple(int(x) for x in grid), visibility=False)


@functools.partial(jax.jit, static_argnames=("image_size", "config"))
def _avh(table: labels_lib.GraspTable, scores, K, image_size, config: labels_lib.LabelConfig):
  keep, cls, gy, gx, _ = labels_lib.grasp_classes_and_cells(
    table, jnp.eye(4, dtype=jnp.float32), K, image_size, config)
  gh, gw = config.grid
  c = config.num_classes
  sentinel = gh * gw * c
  flat = jnp.where(keep, (gy * gw + gx) * c + cls, sentinel)
  avh = jnp.full((sentinel,), -jnp.inf, jnp.float32).at[flat].max(
    jnp.where(keep, scores, -jnp.inf), mode="drop")
  return avh.reshape(gh, gw, c)


def grasps_to_avh(grasps, K, image_hw, num_views: int, num_angles: int, grid) -> jax.Array:
  """The AVH ``(G_H, G_W, V*A)`` float32 of predicted grasps (module docstring).

  Args:
    grasps: ``(N, 17)`` GraspNet rows in the camera frame of the image ``K`` describes.
    K: ``(3, 3)`` intrinsics of the network's image (after its crop / resize).
    image_hw: that image's ``(H, W)``.
    num_views, num_angles, grid: the AVN's V, A and ``(G_H, G_W)``.
  """
  g = np.asarray(grasps, np.float32).reshape(-1, 17)
  table = grasp_table(g)
  scores = np.full((table.size,), -np.inf, np.float32)
  scores[:g.shape[0]] = g[:, 0]
  return _avh(table, jnp.asarray(scores), jnp.asarray(K, jnp.float32),
              tuple(int(x) for x in image_hw), label_config(num_views, num_angles, grid))


def frame_avh(predict: Predictor, rgb, depth, K, K_n, image_hw, config) -> jax.Array:
  """The ``pointnet_fas`` AVH of one frame: ``predict`` on the full frame (``rgb``,
  ``depth``, ``K``), its grasps placed on the grid of the network's image (``K_n``,
  ``image_hw``) of the dump ``config`` (:class:`graspjax.inference.DumpConfig`)."""
  grasps = predict(rgb, depth, np.asarray(K, np.float64))
  det = config.detector
  grid = (int(image_hw[0]) // 4, int(image_hw[1]) // 4)
  return grasps_to_avh(grasps, K_n, image_hw, det.num_views, det.num_angles, grid)


class DatasetAVH:
  """The ``pointnet_fas`` AVH of each dataset frame, called as the dump calls the ground
  truth's: ``(scene, frame, depth_n, K_n[, full]) -> (G_H, G_W, V*A)``. The network sees the
  full-resolution frame ``full = (rgb, depth, K)``, the one the dump's readers read ahead
  (:func:`graspjax.inference.read_frame`: the same frame the ``pointnet`` comparator sees),
  or, when none is given, the one ``read_frame(ds, scene, frame)`` reads again."""

  def __init__(self, ds, predict: Predictor, config, read_frame: Callable):
    self.ds, self.predict, self.config, self.read_frame = ds, predict, config, read_frame

  def __call__(self, scene: int, frame: int, depth_n, K_n, full=None):
    rgb, depth, K = self.read_frame(self.ds, scene, frame) if full is None else full
    return frame_avh(self.predict, rgb, depth, K, K_n, np.shape(depth_n), self.config)
