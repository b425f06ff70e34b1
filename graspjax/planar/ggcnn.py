"""GG-CNN (Morrison, Corke and Leitner, RSS 2018) in Flax: depth in, four pixel-wise maps out.

The network (the RSS paper's, as in the public code dougsm/ggcnn): three strided convs
(32 9x9/3, 16 5x5/2, 8 3x3/2, ReLU), three transposed convs (8 3x3/2, 16 5x5/2, 32 9x9/3,
ReLU), four 2x2 output convs: grasp quality ``q``, ``cos 2 theta``, ``sin 2 theta`` and the
opening ``width`` (divided by ``width_scale_px``; GG-CNN: 150 px). Loss: the sum of the four
mean squared errors.

Input (GG-CNN's Cornell preprocessing): the depth image in metres with invalid pixels
filled, minus its mean, clipped to [-1, 1]. GG-CNN inpaints missing depth with OpenCV;
here (on device) invalid pixels take the mean of the valid ones (a stated simplification).

Transposed convs: XLA computes a stride-s transposed conv at the output resolution over
the zero-dilated input (s^2 times the useful work; GG-CNN's last layer, 9x9 stride 3 at
full resolution, dominated the step: 3.9 CPU-s for 8 images of 192x108). By default each is
computed as a sub-pixel conv instead: a ``ceil(k/s)``-sized conv at the input resolution to
``s^2 C`` channels, then a pixel shuffle. That is the same family of functions (every output
phase of a transposed conv is a conv of the input with ``ceil(k/s)^2`` or fewer of its taps)
with a few more free taps; ``subpixel=False`` restores ``ConvTranspose``.

Padding: every layer pads 'SAME' and the input is edge-padded to a multiple of the total
stride (12) and the output cropped back, so any ``(H, W)`` gives ``(H, W)`` maps
(PyTorch GG-CNN needs 300 x 300 to come out at 300 x 300).

Targets (GG-CNN's ``GraspRectangles.draw``): every ground-truth rectangle paints its centre
third -- length ``opening / 3`` along the grasp axis, the full jaw height across it --
with ``q = 1``, its angle and its opening in pixels; a later rectangle overwrites an
earlier one. Here a pixel belongs to a rectangle when its centre (integer coordinates)
lies in the closed rectangle (skimage's polygon fill may differ on the border), and only
pixels within ``target_window`` of the rounded centre are visited (a static window;
rectangles larger than it are truncated). The angle is ``atan2(-(open_y - y), open_x - x)``
wrapped to [-pi/2, pi/2) (GG-CNN's "anticlockwise from horizontal" in image coordinates).

Decoding (GG-CNN's ``post_process_output`` + ``detect_grasps``): Gaussian filters
(sigma 2 on q and on the angle map, 1 on the width map; scipy's 'nearest' borders, radius
``int(4 sigma + 0.5)``), then the local maxima of q (``peak_local_max``: equal to the max
over a ``2 min_distance + 1`` window, above ``threshold``, away from the border by
``min_distance``), strongest ``num_peaks`` first. Each peak is a rectangle: centre the
pixel, opening ``width`` along the angle, jaw height half the opening (GG-CNN's
``g.width = g.length / 2``), score the filtered q. Exact ties on a plateau all count as
peaks (skimage >= 0.18 thins them; filtered float maps essentially never tie).

Weights: the paper's GG-CNN row used Cornell-pretrained weights (fine-tuned on GraspNet);
Cornell is not available here, so this GG-CNN is trained from scratch on our rectangles.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np

from graspjax.avn import network as avn
from graspjax.planar.initializers import init_from_one_draw, xavier_uniform
from graspjax.planar.rectangles import Rects

TOTAL_STRIDE = 12


@dataclasses.dataclass(frozen=True)
class GGCNNDecodeConfig:
  """Peak decoding (GG-CNN's defaults in brackets; ours are tuned to give many grasps).

  Attributes:
    q_sigma, angle_sigma, width_sigma: Gaussian filter sigmas in pixels [2, 2, 1].
    min_distance: peak window half size in pixels [20 at 300 px].
    threshold: peaks need ``q > threshold`` [0.2].
    num_peaks: at most this many peaks, strongest first [1].
    exclude_border: drop peaks within ``min_distance`` of the border [True].
  """

  q_sigma: float = 2.0
  angle_sigma: float = 2.0
  width_sigma: float = 1.0
  min_distance: int = 2
  threshold: float = 0.05
  num_peaks: int = 100
  exclude_border: bool = True


@dataclasses.dataclass(frozen=True)
class GGCNNConfig:
  """GG-CNN architecture, targets and decoding.

  Attributes:
    filters, kernels, strides: the six (transposed) conv layers (paper values).
    width_scale_px: the width map is ``opening_px / width_scale_px`` clipped to [0, 1]
      (GG-CNN: 150 px at 300 px input).
    subpixel: compute each transposed conv as a sub-pixel conv (see the module docstring);
      False uses ``flax.linen.ConvTranspose`` (the paper's layer, ~s^2 times the work on CPU).
    target_window: odd window (pixels) around each rectangle centre painted by the targets.
    depth_clip: the normalised depth is clipped to +- this (metres; GG-CNN 1).
    decode: :class:`GGCNNDecodeConfig`.
  """

  filters: tuple[int, ...] = (32, 16, 8, 8, 16, 32)
  kernels: tuple[int, ...] = (9, 5, 3, 3, 5, 9)
  strides: tuple[int, ...] = (3, 2, 2, 2, 2, 3)
  subpixel: bool = True
  width_scale_px: float = 150.0
  target_window: int = 41
  depth_clip: float = 1.0
  decode: GGCNNDecodeConfig = GGCNNDecodeConfig()

  def __post_init__(self):
    if not (len(self.filters) == len(self.kernels) == len(self.strides) == 6):
      raise ValueError("GGCNNConfig: filters, kernels and strides need 6 entries each")
    if self.target_window < 1 or self.target_window % 2 == 0:
      raise ValueError(f"GGCNNConfig.target_window must be odd and >= 1, got {self.target_window}")


# ---------------------------------------------------------------------------- network

XAVIER = nn.initializers.xavier_uniform()


class GGCNN(nn.Module):
  """The GG-CNN; input ``(B, H, W, 1)`` with H, W multiples of the total stride."""

  config: GGCNNConfig

  @nn.compact
  def __call__(self, x):
    cfg = self.config
    for i in range(3):
      k, s = cfg.kernels[i], cfg.strides[i]
      x = nn.relu(nn.Conv(cfg.filters[i], (k, k), (s, s), padding="SAME", kernel_init=XAVIER,
                          name=f"conv{i + 1}")(x))
    for i in range(3, 6):
      k, s = cfg.kernels[i], cfg.strides[i]
      if cfg.subpixel:
        # stride-s transposed conv as a conv at the input resolution to s*s*C channels +
        # pixel shuffle: ceil(k/s)^2 taps per output phase (the transposed conv's taps and
        # a few more), the work of the transposed conv instead of s^2 times it
        kk = -(-k // s)
        y = nn.Conv(cfg.filters[i] * s * s, (kk, kk), padding="SAME", kernel_init=XAVIER, name=f"convt{i - 2}")(x)
        x = nn.relu(avn.pixel_shuffle(y, s))
      else:
        x = nn.relu(nn.ConvTranspose(cfg.filters[i], (k, k), (s, s), padding="SAME", kernel_init=XAVIER,
                                     name=f"convt{i - 2}")(x))
    heads = {}
    for name in ("q", "cos", "sin", "width"):
      heads[name] = nn.Conv(1, (2, 2), padding="SAME", kernel_init=XAVIER, name=f"{name}_output")(x)[..., 0]
    return heads


def depth_input(depth: jax.Array, config: GGCNNConfig) -> jax.Array:
  """GG-CNN's input ``(B, H, W, 1)`` from metric depth ``(B, H, W)`` (0 invalid).

  Invalid pixels take the mean of the valid ones; then minus the mean, clipped.
  """
  depth = depth.astype(jnp.float32)
  valid = depth > 0
  n = jnp.maximum(jnp.sum(valid, axis=(1, 2), keepdims=True), 1)
  mean = jnp.sum(jnp.where(valid, depth, 0.0), axis=(1, 2), keepdims=True) / n
  filled = jnp.where(valid, depth, mean)
  x = jnp.clip(filled - jnp.mean(filled, axis=(1, 2), keepdims=True), -config.depth_clip, config.depth_clip)
  return x[..., None]


def _padded_hw(h, w):
  return -(-h // TOTAL_STRIDE) * TOTAL_STRIDE, -(-w // TOTAL_STRIDE) * TOTAL_STRIDE


def init(rng: jax.Array, config: GGCNNConfig, image_hw=(108, 192)) -> dict:
  """Fresh variables ``{'params': ...}`` (Xavier-uniform kernels as GG-CNN, zero biases),
  all kernels from one random draw (:mod:`graspjax.planar.initializers`)."""
  ph, pw = _padded_hw(*image_hw)
  v = init_from_one_draw(GGCNN(config), rng, xavier_uniform, jnp.zeros((1, ph, pw, 1), jnp.float32))
  return {"params": v["params"]}


def apply(variables, depth: jax.Array, config: GGCNNConfig) -> dict:
  """Raw maps of a batch: ``{'q', 'cos', 'sin', 'width'}`` each float32 ``(B, H, W)``.

  Args:
    variables: ``{'params'}`` from :func:`init` or a checkpoint.
    depth: ``(B, H, W)`` metres, 0 invalid (any H, W; padded to the stride inside).
  """
  b, h, w = depth.shape
  ph, pw = _padded_hw(h, w)
  x = depth_input(depth, config)
  x = jnp.pad(x, ((0, 0), (0, ph - h), (0, pw - w), (0, 0)), mode="edge")
  out = GGCNN(config).apply({"params": variables["params"]}, x)
  return {k: v[:, :h, :w] for k, v in out.items()}


# ---------------------------------------------------------------------------- targets


def rect_angles(rects: Rects) -> jax.Array:
  """GG-CNN angle ``(N,)`` of rectangles: ``atan2(-(oy - cy), ox - cx)`` in [-pi/2, pi/2)."""
  d = rects.open - rects.center
  theta = jnp.arctan2(-d[..., 1], d[..., 0])
  return (theta + jnp.pi / 2) % jnp.pi - jnp.pi / 2


def rasterize_targets(rects: Rects, image_hw: tuple[int, int], config: GGCNNConfig) -> dict:
  """GG-CNN training maps of one image (see the module docstring; jit-safe).

  Args:
    rects: :class:`Rects` with ``N`` rows (pixels of the network image).
    image_hw: static ``(H, W)``.
    config: :class:`GGCNNConfig` (``target_window``, ``width_scale_px``).

  Returns: ``{'q', 'cos', 'sin', 'width', 'angle'}`` float32 ``(H, W)``: ``q`` 1 inside a
  rectangle's centre third, ``cos``/``sin`` of twice its angle, ``width`` the opening in
  pixels over ``width_scale_px`` clipped to [0, 1], ``angle`` the angle (0 outside);
  the last covering rectangle (highest row index) wins.
  """
  h, w = image_hw
  s = config.target_window
  r = s // 2
  n = rects.mask.shape[0]
  center = rects.center.astype(jnp.float32)
  d = rects.open.astype(jnp.float32) - center
  length = 2 * jnp.linalg.norm(d, axis=-1)
  axis = d / jnp.maximum(length[:, None] / 2, 1e-12)
  normal = jnp.stack([-axis[:, 1], axis[:, 0]], -1)
  base = jnp.round(center).astype(jnp.int32)  # (N, 2) x, y
  off = jnp.arange(-r, r + 1, dtype=jnp.int32)
  oy, ox = jnp.meshgrid(off, off, indexing="ij")
  px = base[:, 0, None, None] + ox[None]
  py = base[:, 1, None, None] + oy[None]  # (N, S, S)
  rel_x = px.astype(jnp.float32) - center[:, 0, None, None]
  rel_y = py.astype(jnp.float32) - center[:, 1, None, None]
  along = rel_x * axis[:, 0, None, None] + rel_y * axis[:, 1, None, None]
  across = rel_x * normal[:, 0, None, None] + rel_y * normal[:, 1, None, None]
  inside = (jnp.abs(along) <= length[:, None, None] / 6) & (jnp.abs(across) <= rects.height[:, None, None] / 2)
  inside &= rects.mask[:, None, None] & (length[:, None, None] > 0)
  inside &= (px >= 0) & (px < w) & (py >= 0) & (py < h)
  flat = jnp.where(inside, py * w + px, h * w)
  prio = jnp.broadcast_to(jnp.arange(1, n + 1, dtype=jnp.int32)[:, None, None], flat.shape)
  winner = jnp.zeros((h * w,), jnp.int32).at[flat.reshape(-1)].max(prio.reshape(-1), mode="drop")
  winner = winner.reshape(h, w) - 1
  hit = winner >= 0
  idx = jnp.maximum(winner, 0)
  angle = jnp.where(hit, rect_angles(rects)[idx], 0.0)
  width = jnp.where(hit, jnp.clip(length[idx], 0.0, config.width_scale_px) / config.width_scale_px, 0.0)
  return {"q": hit.astype(jnp.float32), "cos": jnp.where(hit, jnp.cos(2 * angle), 0.0).astype(jnp.float32),
          "sin": jnp.where(hit, jnp.sin(2 * angle), 0.0).astype(jnp.float32),
          "width": width.astype(jnp.float32), "angle": angle.astype(jnp.float32)}


def loss(pred: dict, targets: dict, valid: jax.Array | None = None) -> tuple[jax.Array, dict]:
  """GG-CNN's loss: the sum of the four maps' mean squared errors.

  Args:
    pred, targets: dicts with ``'q', 'cos', 'sin', 'width'`` float32 ``(B, H, W)``.
    valid: optional ``(B,)`` bool (padding rows count nothing).

  Returns: ``(loss, {'q_loss', 'cos_loss', 'sin_loss', 'width_loss'})``.
  """
  weight = jnp.ones(pred["q"].shape[0], jnp.float32) if valid is None else valid.astype(jnp.float32)
  denom = jnp.maximum(jnp.sum(weight), 1.0) * pred["q"].shape[1] * pred["q"].shape[2]
  parts = {}
  for k in ("q", "cos", "sin", "width"):
    parts[f"{k}_loss"] = jnp.sum(jnp.square(pred[k] - targets[k]) * weight[:, None, None]) / denom
  return sum(parts.values()), parts


# --------------------------------------------------------------------------- decoding


def gaussian_filter(image: jax.Array, sigma: float) -> jax.Array:
  """``scipy.ndimage.gaussian_filter(image, sigma, mode='nearest')`` of a ``(H, W)`` map."""
  if sigma <= 0:
    return image
  radius = int(4.0 * sigma + 0.5)
  x = np.arange(-radius, radius + 1, dtype=np.float64)
  k = np.exp(-0.5 * x * x / (sigma * sigma))
  k = jnp.asarray(k / k.sum(), jnp.float32)
  img = jnp.pad(image.astype(jnp.float32), radius, mode="edge")
  img = jax.vmap(lambda row: jnp.convolve(row, k, mode="valid"))(img)
  img = jax.vmap(lambda col: jnp.convolve(col, k, mode="valid"), in_axes=1, out_axes=1)(img)
  return img


def post_process(raw: dict, config: GGCNNConfig) -> dict:
  """GG-CNN's ``post_process_output`` on one image's raw maps ``(H, W)``.

  Returns: ``{'q', 'angle', 'width'}`` (width in pixels), each Gaussian-filtered.
  """
  dc = config.decode
  angle = jnp.arctan2(raw["sin"], raw["cos"]) / 2.0
  width = raw["width"] * config.width_scale_px
  return {"q": gaussian_filter(raw["q"], dc.q_sigma), "angle": gaussian_filter(angle, dc.angle_sigma),
          "width": gaussian_filter(width, dc.width_sigma)}


def local_peaks(q: jax.Array, min_distance: int, threshold: float, num_peaks: int,
                exclude_border: bool = True):
  """Local maxima of a ``(H, W)`` map, strongest first (skimage ``peak_local_max``).

  A pixel is a peak when it equals the maximum of its ``(2 min_distance + 1)^2`` window,
  exceeds ``threshold`` and (``exclude_border``) lies at least ``min_distance`` pixels
  from the border.

  Returns: ``(rows int32 (K,), cols int32 (K,), values float32 (K,), valid bool (K,))`` with
  ``K = num_peaks`` (static), sorted by value; rows past the number of peaks are invalid.
  """
  h, w = q.shape
  size = 2 * min_distance + 1
  mx = jax.lax.reduce_window(q, -jnp.inf, jax.lax.max, (size, size), (1, 1),
                             ((min_distance, min_distance), (min_distance, min_distance)))
  peak = (q == mx) & (q > threshold)
  if exclude_border and min_distance > 0:
    rows = jnp.arange(h)[:, None]
    cols = jnp.arange(w)[None, :]
    inner = (rows >= min_distance) & (rows < h - min_distance) & (cols >= min_distance) & (cols < w - min_distance)
    peak &= inner
  k = min(num_peaks, h * w)
  vals = jnp.where(peak, q, -jnp.inf).reshape(-1)
  top, idx = jax.lax.top_k(vals, k)
  valid = jnp.isfinite(top)
  return (idx // w).astype(jnp.int32), (idx % w).astype(jnp.int32), jnp.where(valid, top, 0.0), valid


def decode(raw: dict, config: GGCNNConfig) -> Rects:
  """Rectangles ``(num_peaks,)`` of one image's raw maps (network pixels; see the module doc)."""
  dc = config.decode
  maps = post_process(raw, config)
  rows, cols, score, valid = local_peaks(maps["q"], dc.min_distance, dc.threshold, dc.num_peaks,
                                         dc.exclude_border)
  angle = maps["angle"][rows, cols]
  length = jnp.maximum(maps["width"][rows, cols], 0.0)
  center = jnp.stack([cols, rows], -1).astype(jnp.float32)
  opn = center + (length / 2)[:, None] * jnp.stack([jnp.cos(angle), -jnp.sin(angle)], -1)
  valid &= length > 0
  return Rects(center=center, open=opn, height=length / 2, score=score,
               object_id=jnp.full(score.shape, -1.0, jnp.float32), mask=valid)


def count_parameters(tree: Any) -> int:
  return int(sum(math.prod(x.shape) for x in jax.tree_util.tree_leaves(tree)))
