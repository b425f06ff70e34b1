"""Chu, Xu and Vela (RA-L 2018), "Real-world multi-object, multi-grasp detection", in Flax.

What the paper and GraspNet's adaptation of its code
(graspnet/rectangle-graspnet-multiObject-multiGrasp) do: a Faster R-CNN (ResNet-50) on
RGD images (the blue channel replaced by depth); a grasp is an axis-aligned box in the
rectangle's own frame (width = opening, height = jaw) plus an orientation class, one of
19 angle bins (10 degrees apart, ``round((theta + 90) / 10) + 1`` for the angle theta in
degrees of the open vector in y-up image coordinates) or "no grasp" (class 0, the
detector's background); anchors of 3 scales x 3 aspect ratios on the stride-16 features;
per-class box regression, per-class NMS (IoU 0.3); a detection of class k is the
rectangle of its box turned by ``-90 - 10 (k - 1)`` degrees.

This is a one-stage variant, with these simplifications (each a deliberate choice):

* One stage: the anchors are classified directly into the 20 classes (19 angles +
  "no grasp") and regressed, i.e. Faster R-CNN's RPN carries Chu et al.'s classification
  head; there is no second (ROI) stage, so no ROI pooling / layer-4 head and no
  class-specific box regression (one class-agnostic box per anchor).
* Encoder: graspjax.avn.network's ResNet v1.5 (``tiny`` / ``resnet18`` / ``34`` / ``50``), features
  of stage 3 (stride 16, Faster R-CNN's conv4); stage 4 is built but unused (XLA drops its
  computation; its parameters get zero gradients). Trained from scratch here (Chu et al.
  start from ImageNet; ``graspjax.avn.network.load_torchvision_resnet`` could supply that where a
  file exists).
* Input normalisation: R and G with ImageNet statistics, depth as ``(d - mean) / std``
  with invalid depth 0 (GraspNet wrote raw depth into an 8-bit channel).
* Anchor labels: positive when the best IoU with a ground-truth box is >= ``pos_iou`` or
  the anchor is a ground truth's best anchor, negative below ``neg_iou``, ignored between;
  a positive takes the orientation class of its best box. Every positive and up to
  ``neg_per_pos`` times as many random negatives (at least ``min_negatives``) enter the
  classification loss (Faster R-CNN samples 256 anchors, half positive at most).
  Anchors crossing the border are kept (Faster R-CNN ignores them in training).
* Decoding: the top ``pre_nms_top_k`` (anchor, angle class) pairs by class probability,
  then class-aware greedy NMS at ``nms_iou`` (one box suppresses another only of its own
  class, what per-class NMS does), at most ``max_detections`` kept. Per-class NMS over
  all boxes keeps the same boxes above the K-th best score.
* Boxes outside the image are dropped from the labels (GraspNet's preprocessing does
  this too); labels come from :func:`graspjax.planar.rectangles.table_rects`.
"""

from __future__ import annotations

import dataclasses
import math

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np

from graspjax.avn import network as avn
from graspjax.planar.initializers import init_from_one_draw, normal_like
from graspjax.planar.rectangles import Rects

NUM_ANGLE_CLASSES = 19
NUM_CLASSES = NUM_ANGLE_CLASSES + 1  # + "no grasp" (class 0)
FEATURE_STRIDE = 16
BOX_STDS = (0.1, 0.1, 0.2, 0.2)  # Faster R-CNN's target normalisation


@dataclasses.dataclass(frozen=True)
class ChuConfig:
  """Chu et al. detector (one-stage variant; see the module docstring).

  Attributes:
    encoder, width, dtype: the ResNet (graspjax.avn.network.AVNConfig fields).
    head_width: channels of the 3x3 conv of the detection head.
    anchor_sizes: anchor sqrt(area) in pixels of the network image (Faster R-CNN:
      128, 256, 512 at ~600 px; ours are smaller for small images).
    anchor_ratios: anchor height / width.
    pos_iou, neg_iou: anchor labelling thresholds.
    neg_per_pos, min_negatives: negatives sampled per image for the loss.
    box_weight: weight of the smooth-L1 box loss; ``box_beta`` its transition point.
    drop_outside: drop ground-truth boxes that leave the image.
    pre_nms_top_k, nms_iou, max_detections, min_score: decoding.
    rgb_mean, rgb_std, depth_mean, depth_std: input normalisation (R, G, D).
  """

  encoder: avn.Encoder = "resnet18"
  width: int = 64
  dtype: str = "float32"
  head_width: int = 256
  anchor_sizes: tuple[float, ...] = (16.0, 32.0, 64.0)
  anchor_ratios: tuple[float, ...] = (0.25, 0.5, 1.0)
  pos_iou: float = 0.5
  neg_iou: float = 0.3
  neg_per_pos: int = 3
  min_negatives: int = 64
  box_weight: float = 1.0
  box_beta: float = 1.0 / 9.0
  drop_outside: bool = True
  pre_nms_top_k: int = 400
  nms_iou: float = 0.3
  max_detections: int = 100
  min_score: float = 0.0
  rgb_mean: tuple[float, float] = (0.485, 0.456)
  rgb_std: tuple[float, float] = (0.229, 0.224)
  depth_mean: float = 0.6
  depth_std: float = 0.3

  @property
  def anchors_per_cell(self) -> int:
    return len(self.anchor_sizes) * len(self.anchor_ratios)

  def encoder_config(self) -> avn.AVNConfig:
    return avn.AVNConfig(encoder=self.encoder, width=self.width, dtype=self.dtype)


# ---------------------------------------------------------------------------- boxes


def feature_shape(image_hw) -> tuple[int, int]:
  """Stride-16 feature grid of the ResNet for an ``(H, W)`` input (H, W multiples of 16)."""
  h, w = image_hw
  if h % FEATURE_STRIDE or w % FEATURE_STRIDE:
    raise ValueError(f"Chu detector input {h}x{w}: height and width must be multiples of 16")
  return h // FEATURE_STRIDE, w // FEATURE_STRIDE


def make_anchors(image_hw, config: ChuConfig) -> np.ndarray:
  """Anchor boxes ``(Hf * Wf * A, 4)`` float32 ``(x1, y1, x2, y2)``, cell-major then size, ratio.

  Cell ``(i, j)`` is centred on ``((j + 0.5) 16 - 0.5, (i + 0.5) 16 - 0.5)``; an anchor of size
  ``s`` and ratio ``r`` is ``s / sqrt(r)`` wide and ``s sqrt(r)`` tall.
  """
  hf, wf = feature_shape(image_hw)
  cy = (np.arange(hf) + 0.5) * FEATURE_STRIDE - 0.5
  cx = (np.arange(wf) + 0.5) * FEATURE_STRIDE - 0.5
  shapes = np.array([(s / math.sqrt(r), s * math.sqrt(r)) for s in config.anchor_sizes
                     for r in config.anchor_ratios])  # (A, 2) w, h
  yy, xx = np.meshgrid(cy, cx, indexing="ij")
  c = np.stack([xx, yy], -1).reshape(-1, 1, 2)
  half = shapes[None] / 2
  boxes = np.concatenate([c - half, c + half], -1)
  return boxes.reshape(-1, 4).astype(np.float32)


def box_iou(a: jax.Array, b: jax.Array) -> jax.Array:
  """IoU ``(N, M)`` of boxes ``(N, 4)`` and ``(M, 4)`` in ``(x1, y1, x2, y2)``."""
  lt = jnp.maximum(a[:, None, :2], b[None, :, :2])
  rb = jnp.minimum(a[:, None, 2:], b[None, :, 2:])
  inter = jnp.prod(jnp.clip(rb - lt, 0.0), axis=-1)
  area_a = jnp.prod(jnp.clip(a[:, 2:] - a[:, :2], 0.0), axis=-1)
  area_b = jnp.prod(jnp.clip(b[:, 2:] - b[:, :2], 0.0), axis=-1)
  union = area_a[:, None] + area_b[None, :] - inter
  return jnp.where(union > 0, inter / jnp.maximum(union, 1e-12), 0.0)


def encode_boxes(boxes: jax.Array, anchors: jax.Array) -> jax.Array:
  """Regression targets ``(N, 4)`` of boxes relative to anchors (Faster R-CNN, normalised)."""
  aw, ah = anchors[:, 2] - anchors[:, 0], anchors[:, 3] - anchors[:, 1]
  ax, ay = anchors[:, 0] + aw / 2, anchors[:, 1] + ah / 2
  bw = jnp.maximum(boxes[:, 2] - boxes[:, 0], 1e-3)
  bh = jnp.maximum(boxes[:, 3] - boxes[:, 1], 1e-3)
  bx, by = boxes[:, 0] + bw / 2, boxes[:, 1] + bh / 2
  t = jnp.stack([(bx - ax) / aw, (by - ay) / ah, jnp.log(bw / aw), jnp.log(bh / ah)], -1)
  return t / jnp.asarray(BOX_STDS)


def decode_boxes(deltas: jax.Array, anchors: jax.Array) -> jax.Array:
  """Inverse of :func:`encode_boxes`: boxes ``(N, 4)`` from deltas ``(N, 4)``."""
  d = deltas * jnp.asarray(BOX_STDS)
  aw, ah = anchors[:, 2] - anchors[:, 0], anchors[:, 3] - anchors[:, 1]
  ax, ay = anchors[:, 0] + aw / 2, anchors[:, 1] + ah / 2
  cx, cy = ax + d[:, 0] * aw, ay + d[:, 1] * ah
  w = aw * jnp.exp(jnp.clip(d[:, 2], -10.0, math.log(1000.0 / 16)))
  h = ah * jnp.exp(jnp.clip(d[:, 3], -10.0, math.log(1000.0 / 16)))
  return jnp.stack([cx - w / 2, cy - h / 2, cx + w / 2, cy + h / 2], -1)


def angle_class(rects: Rects) -> jax.Array:
  """Chu / GraspNet orientation class ``(N,)`` in 1..19 of rectangles.

  ``theta = atan(-(oy - cy) / (ox - cx))`` in degrees (y up), -90 for a vertical open
  vector; class ``round((theta + 90) / 10) + 1`` (round half to even).
  """
  d = rects.open - rects.center
  dx, dy = d[..., 0], d[..., 1]
  theta = jnp.degrees(jnp.arctan(-dy / jnp.where(dx == 0, 1.0, dx)))
  theta = jnp.where(dx == 0, -90.0, theta)
  return (jnp.round((theta + 90.0) / 10.0) + 1).astype(jnp.int32)


def class_angle(cls: jax.Array) -> jax.Array:
  """Open-vector angle (radians, y up) of orientation class ``cls`` in 1..19: ``10 (k-1) - 90`` deg."""
  return jnp.radians(10.0 * (cls.astype(jnp.float32) - 1.0) - 90.0)


def rect_boxes(rects: Rects, image_hw, config: ChuConfig):
  """Ground-truth boxes of rectangles: ``(boxes (N, 4), cls int32 (N,), valid bool (N,))``.

  Box ``(cx - w/2, cy - h/2, cx + w/2, cy + h/2)`` with ``w`` the opening (``2 |open - centre|``)
  and ``h`` the jaw height; ``valid`` also drops boxes outside the image
  (``config.drop_outside``) and degenerate ones.
  """
  h_img, w_img = image_hw
  d = rects.open - rects.center
  w = 2 * jnp.linalg.norm(d, axis=-1)
  hh = rects.height
  c = rects.center
  boxes = jnp.stack([c[:, 0] - w / 2, c[:, 1] - hh / 2, c[:, 0] + w / 2, c[:, 1] + hh / 2], -1)
  valid = rects.mask & (w > 0) & (hh > 0)
  if config.drop_outside:
    valid &= (boxes[:, 0] >= 0) & (boxes[:, 1] >= 0) & (boxes[:, 2] <= w_img) & (boxes[:, 3] <= h_img)
  return boxes, angle_class(rects), valid


def box_rects(boxes: jax.Array, cls: jax.Array, score: jax.Array, mask: jax.Array) -> Rects:
  """Rectangles of detections: centre the box centre, open point ``(x2, cy)`` turned about the
  centre by the class angle (GraspNet's ``Rotate2D(..., -pi/2 - pi/18 (k - 1))``), height the
  box height."""
  c = (boxes[:, :2] + boxes[:, 2:]) / 2
  half = (boxes[:, 2] - boxes[:, 0]) / 2
  ang = -jnp.pi / 2 - jnp.pi / 18 * (cls.astype(jnp.float32) - 1)
  # Rotate2D: (p - c) @ [[cos, sin], [-sin, cos]] + c with p - c = (half, 0)
  opn = c + half[:, None] * jnp.stack([jnp.cos(ang), jnp.sin(ang)], -1)
  return Rects(center=c, open=opn, height=boxes[:, 3] - boxes[:, 1], score=score,
               object_id=jnp.full(score.shape, -1.0, jnp.float32), mask=mask)


# ------------------------------------------------------------------------ targets


def anchor_targets(anchors: jax.Array, boxes: jax.Array, cls: jax.Array, valid: jax.Array,
                   config: ChuConfig, rng: jax.Array):
  """Anchor labels of one image (jit-safe).

  Args:
    anchors: ``(N, 4)``; boxes ``(G, 4)``, cls ``(G,)`` in 1..19, valid ``(G,)`` ground truth.
    config: thresholds and sampling; rng: key for the negative sampling.

  Returns: dict ``label`` int32 ``(N,)`` (0 "no grasp", 1..19 angle class, -1 ignored),
  ``cls_weight`` float32 ``(N,)`` (1 for the positives and sampled negatives),
  ``box_target`` float32 ``(N, 4)`` (encoded best box), ``positive`` bool ``(N,)``.
  """
  iou = box_iou(anchors, boxes)
  iou = jnp.where(valid[None, :], iou, -1.0)
  best = jnp.argmax(iou, axis=1)
  best_iou = jnp.max(iou, axis=1)
  # each valid ground truth's best anchor(s) are positive (if they overlap at all)
  gt_best = jnp.max(iou, axis=0)
  is_gt_best = jnp.any((iou == gt_best[None, :]) & (gt_best[None, :] > 0) & valid[None, :], axis=1)
  positive = (best_iou >= config.pos_iou) | is_gt_best
  negative = (best_iou < config.neg_iou) & ~positive
  label = jnp.where(positive, cls[best], jnp.where(negative, 0, -1)).astype(jnp.int32)
  num_pos = jnp.sum(positive)
  num_neg = jnp.maximum(config.neg_per_pos * num_pos, config.min_negatives)
  noise = jax.random.uniform(rng, best_iou.shape)
  rank = jnp.argsort(jnp.argsort(jnp.where(negative, noise, 2.0)))
  sampled_neg = negative & (rank < num_neg)
  weight = (positive | sampled_neg).astype(jnp.float32)
  return {"label": label, "cls_weight": weight, "box_target": encode_boxes(boxes[best], anchors),
          "positive": positive}


# ---------------------------------------------------------------------------- model


def rgd_input(rgb: jax.Array, depth: jax.Array, config: ChuConfig) -> jax.Array:
  """Normalised RGD ``(B, H, W, 3)`` from uint8 RGB ``(B, H, W, 3)`` and depth metres ``(B, H, W)``."""
  rg = rgb[..., :2].astype(jnp.float32) / 255.0
  rg = (rg - jnp.asarray(config.rgb_mean)) / jnp.asarray(config.rgb_std)
  d = depth.astype(jnp.float32)
  d = jnp.where(d > 0, (d - config.depth_mean) / config.depth_std, 0.0)
  return jnp.concatenate([rg, d[..., None]], axis=-1)


class ChuDetector(nn.Module):
  """ResNet stage 3 -> 3x3 conv -> per-anchor class logits (20) and box deltas (4)."""

  config: ChuConfig

  @nn.compact
  def __call__(self, x, train: bool):
    cfg = self.config
    stages = avn.ResNetEncoder(cfg.encoder_config(), name="encoder")(x, train)
    f = stages["stage3"].astype(jnp.float32)
    f = nn.relu(nn.Conv(cfg.head_width, (3, 3), padding="SAME", kernel_init=avn.CONV_INIT, name="head_conv")(f))
    a = cfg.anchors_per_cell
    b, hf, wf, _ = f.shape
    logits = nn.Conv(a * NUM_CLASSES, (1, 1), kernel_init=nn.initializers.normal(0.01), name="cls")(f)
    deltas = nn.Conv(a * 4, (1, 1), kernel_init=nn.initializers.normal(0.001), name="box")(f)
    return logits.reshape(b, hf * wf * a, NUM_CLASSES), deltas.reshape(b, hf * wf * a, 4)


def init(rng: jax.Array, config: ChuConfig, image_hw=(144, 256)) -> dict:
  """Fresh variables ``{'params', 'batch_stats'}`` for ``(H, W)`` inputs (one random draw;
  uniform variables with the scales of torchvision's normal init: a stated simplification)."""
  h, w = image_hw
  feature_shape(image_hw)

  def kernel_init(names, shape, unit):
    if names[-2] == "cls":
      return normal_like(unit, 0.01)
    if names[-2] == "box":
      return normal_like(unit, 0.001)
    # torchvision's ResNet (and graspjax.avn.network): N(0, 2 / fan_out) for convs
    return normal_like(unit, math.sqrt(2.0 / (shape[0] * shape[1] * shape[3])))

  v = init_from_one_draw(ChuDetector(config), rng, kernel_init, jnp.zeros((1, h, w, 3), jnp.float32),
                         train=False)
  return {"params": v["params"], "batch_stats": v["batch_stats"]}


def apply(variables, rgb: jax.Array, depth: jax.Array, config: ChuConfig, train: bool):
  """``(logits (B, N, 20), deltas (B, N, 4), batch_stats)`` of a batch (anchors as :func:`make_anchors`)."""
  x = rgd_input(rgb, depth, config)
  v = {"params": variables["params"], "batch_stats": variables["batch_stats"]}
  if train:
    (logits, deltas), upd = ChuDetector(config).apply(v, x, train=True, mutable=["batch_stats"])
    return logits, deltas, upd["batch_stats"]
  logits, deltas = ChuDetector(config).apply(v, x, train=False)
  return logits, deltas, variables["batch_stats"]


def smooth_l1(x: jax.Array, beta: float) -> jax.Array:
  ax = jnp.abs(x)
  return jnp.where(ax < beta, 0.5 * ax * ax / beta, ax - 0.5 * beta)


def loss(logits: jax.Array, deltas: jax.Array, targets: dict, config: ChuConfig,
         valid: jax.Array | None = None) -> tuple[jax.Array, dict]:
  """Cross entropy over the sampled anchors + smooth L1 over the positives (per image, averaged).

  Args:
    logits ``(B, N, 20)``, deltas ``(B, N, 4)``; targets: batched :func:`anchor_targets`.
    valid: optional ``(B,)`` bool.
  """
  label = targets["label"]
  logp = jax.nn.log_softmax(logits, axis=-1)
  ce = -jnp.take_along_axis(logp, jnp.maximum(label, 0)[..., None], axis=-1)[..., 0]
  w = targets["cls_weight"]
  cls_loss = jnp.sum(ce * w, axis=1) / jnp.maximum(jnp.sum(w, axis=1), 1.0)
  pos = targets["positive"].astype(jnp.float32)
  box = jnp.sum(smooth_l1(deltas - targets["box_target"], config.box_beta), axis=-1)
  box_loss = jnp.sum(box * pos, axis=1) / jnp.maximum(jnp.sum(pos, axis=1), 1.0)
  img_w = jnp.ones(logits.shape[0]) if valid is None else valid.astype(jnp.float32)
  n = jnp.maximum(jnp.sum(img_w), 1.0)
  cls_loss = jnp.sum(cls_loss * img_w) / n
  box_loss = jnp.sum(box_loss * img_w) / n
  total = cls_loss + config.box_weight * box_loss
  return total, {"cls_loss": cls_loss, "box_loss": box_loss,
                 "positives": jnp.sum(pos * img_w[:, None]) / n}


# --------------------------------------------------------------------------- decode


def class_aware_nms(boxes: jax.Array, cls: jax.Array, valid: jax.Array, iou_threshold: float) -> jax.Array:
  """Greedy NMS over boxes sorted by score: ``keep`` bool ``(K,)``; only same-class boxes suppress."""
  iou = box_iou(boxes, boxes)
  same = cls[:, None] == cls[None, :]
  k = boxes.shape[0]
  later = jnp.arange(k)[None, :] > jnp.arange(k)[:, None]
  kill = (iou > iou_threshold) & same & later

  def body(i, keep):
    return keep & ~(keep[i] & kill[i])

  return jax.lax.fori_loop(0, k, body, valid)


def detect(logits: jax.Array, deltas: jax.Array, anchors: jax.Array, config: ChuConfig) -> Rects:
  """Rectangles ``(max_detections,)`` of one image (network pixels; see the module docstring)."""
  probs = jax.nn.softmax(logits, axis=-1)[:, 1:]  # (N, 19)
  n = probs.shape[0]
  k = min(config.pre_nms_top_k, n * NUM_ANGLE_CLASSES)
  score, idx = jax.lax.top_k(probs.reshape(-1), k)
  anchor = idx // NUM_ANGLE_CLASSES
  cls = (idx % NUM_ANGLE_CLASSES + 1).astype(jnp.int32)
  boxes = decode_boxes(deltas[anchor], anchors[anchor])
  valid = (score > config.min_score) & (boxes[:, 2] > boxes[:, 0]) & (boxes[:, 3] > boxes[:, 1])
  keep = class_aware_nms(boxes, cls, valid, config.nms_iou)
  m = min(config.max_detections, k)
  order = jnp.argsort(jnp.where(keep, -score, jnp.inf))[:m]  # stable: best kept first
  return box_rects(boxes[order], cls[order], score[order], keep[order])
