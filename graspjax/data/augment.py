"""Training augmentation split between the host and the device.

The host draws each record's augmentation and does the geometry; the device does the
pixels:

* host (numpy, per record, microseconds): the crop box and the colour-jitter factors,
  drawn from grain's per-record rng in exactly the order the host pipeline draws them
  (:class:`graspjax.data.pipeline.LoadFrame`), so one seed gives the same crops on either
  path; the K of the augmented view (:func:`crop_resize_intrinsics_numpy`, bit for bit
  :func:`graspjax.geometry.crop_resize_intrinsics` without an eager JAX call per frame);
  the camera pose is not changed by a crop or a resize;
* device (:func:`augment_images`, inside jit): the crop and bilinear resize of the uint8
  frame to the network size, then the colour jitter, on the whole batch.

Why the host draws and not the step's rng: the labels are rasterised with the K of the
augmented view, and that K needs the box; drawing on the host keeps box, K and pixels one
draw, makes the device path reproduce the host path (the host twin), and keeps the draws
inside the grain iterator's checkpointed state. The device never sees a random number.

Pixel rules (the host twin is ``cv2.resize(..., INTER_LINEAR)`` of the crop, then
:func:`graspjax.data.pipeline.colour_jitter`):

* resize: output pixel ``u'`` samples the crop at ``u = (u' + 0.5) w / W' - 0.5`` (the
  pixel-centre mapping of cv2 and of K), clamped to the crop, bilinear between the two
  neighbours; cv2 rounds its weights to 11 bits, this computes in float32 and rounds once,
  so the two differ by at most 1 grey level;
* colour jitter, factors ``(b, c, s)``: ``x * b``; contrast about the image mean,
  ``(x - m) c + m``; saturation about the BT.601 grey ``g``, ``(x - g) s + g``; rounded
  and clipped to uint8. Factors ``(1, 1, 1)`` leave the image unchanged.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np

GREY_WEIGHTS = (0.299, 0.587, 0.114)
"""BT.601 luma weights of the saturation jitter (the host pipeline's)."""


def crop_resize_intrinsics_numpy(K, crop_xywh, out_wh) -> np.ndarray:
  """:func:`graspjax.geometry.crop_resize_intrinsics` in numpy float32 (the same operations
  in the same order, so the same bits), for the host's per-frame K without a JAX call.

  Args:
    K: ``(3, 3)`` intrinsics of the source image (pixels).
    crop_xywh: ``(x0, y0, w, h)`` of the crop in source pixels.
    out_wh: ``(W', H')`` of the resized image.

  Returns: float32 ``(3, 3)``: ``fx' = fx W'/w``, ``cx' = (cx - x0 + 0.5) W'/w - 0.5``
  (likewise for y).
  """
  K = np.asarray(K, np.float32)
  x0, y0, w, h = (np.float32(c) for c in crop_xywh)
  sx = np.float32(out_wh[0]) / w
  sy = np.float32(out_wh[1]) / h
  half = np.float32(0.5)
  out = np.zeros((3, 3), np.float32)
  out[0, 0] = K[0, 0] * sx
  out[1, 1] = K[1, 1] * sy
  out[0, 2] = (K[0, 2] - x0 + half) * sx - half
  out[1, 2] = (K[1, 2] - y0 + half) * sy - half
  out[2, 2] = 1.0
  return out


def jitter_factors(rng: np.random.Generator | None, amount: float) -> np.ndarray:
  """Brightness, contrast and saturation factors, float64 ``(3,)``, drawn from
  ``[1 - amount, 1 + amount]`` (one ``rng.uniform(..., 3)`` call, as the host pipeline
  draws them); ones when ``rng`` is None or ``amount <= 0`` (nothing is drawn then)."""
  if rng is None or amount <= 0:
    return np.ones(3)
  return np.asarray(rng.uniform(1 - amount, 1 + amount, 3), np.float64)


def _axis_taps(start, size, out_n: int):
  """Source indices ``(lo, hi)`` int32 ``(out_n,)`` and the weight of ``hi`` float32 for
  resizing ``size`` source pixels from ``start`` to ``out_n`` (cv2's INTER_LINEAR rule)."""
  size_f = size.astype(jnp.float32)
  coord = (jnp.arange(out_n, dtype=jnp.float32) + 0.5) * (size_f / out_n) - 0.5
  lo = jnp.floor(coord)
  frac = coord - lo
  lo = lo.astype(jnp.int32)
  frac = jnp.where(lo < 0, 0.0, frac)
  lo = jnp.maximum(lo, 0)
  at_end = lo >= size - 1
  frac = jnp.where(at_end, 0.0, frac)
  lo = jnp.where(at_end, size - 1, lo)
  hi = jnp.minimum(lo + 1, size - 1)
  return start + lo, start + hi, frac


def crop_resize(image, crop_xywh, out_wh: tuple[int, int]):
  """Crop one image and resize it bilinearly (jit-safe; the box may be traced).

  Args:
    image: ``(H, W, C)`` any numeric dtype.
    crop_xywh: int32 ``(4,)`` ``(x0, y0, w, h)`` inside the image.
    out_wh: static ``(W', H')``.

  Returns: float32 ``(H', W', C)``, unrounded.
  """
  out_w, out_h = out_wh
  box = jnp.asarray(crop_xywh, jnp.int32)
  y_lo, y_hi, fy = _axis_taps(box[1], box[3], out_h)
  x_lo, x_hi, fx = _axis_taps(box[0], box[2], out_w)
  img = image.astype(jnp.float32)
  rows = img[y_lo] * (1.0 - fy)[:, None, None] + img[y_hi] * fy[:, None, None]
  return rows[:, x_lo] * (1.0 - fx)[None, :, None] + rows[:, x_hi] * fx[None, :, None]


def colour_jitter(image, factors):
  """Brightness, contrast, saturation jitter of one float image of uint8 levels.

  Args:
    image: float32 ``(H, W, 3)`` with values in [0, 255].
    factors: float32 ``(3,)`` ``(brightness, contrast, saturation)``.

  Returns: uint8 ``(H, W, 3)`` (rounded half to even, clipped).
  """
  b, c, s = factors[0], factors[1], factors[2]
  img = image * b
  mean = img.mean()
  img = (img - mean) * c + mean
  grey = img @ jnp.asarray(GREY_WEIGHTS, jnp.float32)
  img = (img - grey[..., None]) * s + grey[..., None]
  return jnp.clip(jnp.round(img), 0, 255).astype(jnp.uint8)


def augment_image(image, crop_xywh, factors, out_wh: tuple[int, int]):
  """One frame's network image: :func:`crop_resize`, rounded to uint8 levels, then
  :func:`colour_jitter`. Shapes as there; returns uint8 ``(H', W', 3)``."""
  resized = jnp.clip(jnp.round(crop_resize(image, crop_xywh, out_wh)), 0, 255)
  return colour_jitter(resized, jnp.asarray(factors, jnp.float32))


def apply(batch: dict, image_wh: tuple[int, int]) -> dict:
  """The batch as the network and the labels see it, for inside the jitted train step.

  Args:
    batch: a pipeline batch of ``PipelineConfig.augment='device'``: ``rgb`` uint8
      ``(B, Hs, Ws, 3)`` at the stored (or decoded) frame size, ``crop`` int32 ``(B, 4)``
      boxes in those pixels and ``jitter`` float32 ``(B, 3)`` factors; ``K`` and ``depth``
      are already the augmented view's (the host made them).
    image_wh: static ``(W, H)`` of the network image (``PipelineConfig.image_wh``).

  Returns: the batch with ``rgb`` uint8 ``(B, H, W, 3)`` and without ``crop`` and
  ``jitter``; a batch without ``crop`` (host augmentation) is returned unchanged.
  """
  if "crop" not in batch:
    return batch
  out = {k: v for k, v in batch.items() if k not in ("crop", "jitter")}
  fn = functools.partial(augment_image, out_wh=tuple(int(x) for x in image_wh))
  out["rgb"] = jax.vmap(fn)(batch["rgb"], batch["crop"], batch["jitter"])
  return out


@functools.partial(jax.jit, static_argnames=("image_wh",))
def augment_images(rgb, crop, jitter, image_wh: tuple[int, int]):
  """Jitted batch augmentation: uint8 ``(B, Hs, Ws, 3)``, int32 ``(B, 4)`` boxes, float32
  ``(B, 3)`` factors -> uint8 ``(B, H, W, 3)`` for ``image_wh = (W, H)`` (see :func:`apply`)."""
  return apply({"rgb": rgb, "crop": crop, "jitter": jitter}, image_wh)["rgb"]
