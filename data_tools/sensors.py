"""Simulated depth sensors: a time-of-flight "kinect" and a stereo "realsense".

Both take the noise-free render of their own camera (:class:`data_tools.render.Frame`)
and return a depth image in metres with 0 marking invalid pixels, like the real
sensors' uint16 millimetre images. Every effect is a field of the sensor's config
dataclass; ``enabled=False`` gives the clean depth (the dataset also keeps the clean
depth on disk as ``depth_clean/NNNN.png`` for ablations).

Kinect (time of flight, :class:`KinectConfig`), applied in this order:

1. axial noise: ``z += N(0, sigma(z))`` with ``sigma(z) = noise_base + noise_slope * z``;
2. flying pixels: where the 3x3 neighbourhood spans more than ``edge_threshold`` in
   depth, with probability ``flying_prob`` the pixel takes a depth uniformly between
   the neighbourhood's nearest and farthest surface (mixed returns);
3. dropouts: with probability ``grazing_prob`` where ``|cos(incidence)| <
   grazing_cos`` (grazing angles), with probability ``dark_prob`` where the albedo
   luminance is below ``dark_albedo`` (too little signal), and with probability
   ``random_prob`` anywhere;
4. range: depths outside ``[min_range, max_range]`` are invalid.

RealSense (active stereo, :class:`RealSenseConfig`), baseline ``b`` along +x:

1. noise grows with ``z^2``: ``z += N(0, noise_coeff * z^2)`` (from a constant
   disparity noise: ``sigma_z = z^2 sigma_d / (f b)``);
2. quantisation: disparity ``d = f_native b / z`` is rounded to steps of
   ``1 / subpixel`` pixels of the native 1280-wide sensor before converting back;
3. invalid shadows beside occluding edges: a pixel is invalid when the second imager
   (at +b along x) cannot see its surface point: in rectified stereo pixel ``u``
   lands at ``u - d(u)`` in the other image and is hidden when some pixel to its
   right lands at or left of it (``u - d(u) >= min_{u' > u} (u' - d(u'))``); this
   leaves bands left of foreground objects, and, when ``left_band`` is set, the
   image's left strip that the other imager never sees;
4. dropouts with probability ``random_prob``; range limits as for the kinect.

Intrinsics: the published 1280x720 matrices (docs/graspnet.md), rescaled to the preset's
image size with :func:`graspjax.geometry.resize_intrinsics`.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from graspjax import geometry

NATIVE_WH = (1280, 720)
NATIVE_INTRINSICS = {
  "kinect": (631.55, 631.21, 638.43, 366.50),
  "realsense": (927.17, 927.37, 651.32, 349.62),
}


def camera_intrinsics(camera: str, wh: tuple[int, int]) -> np.ndarray:
  """float32 ``(3, 3)`` intrinsics of ``camera`` for an image of ``wh = (W, H)`` pixels.

  The published 1280x720 values rescaled with the pixel-centre mapping of
  ``cv2.resize``; the aspect ratio must be 16:9 so that no crop is implied.
  """
  if camera not in NATIVE_INTRINSICS:
    raise ValueError(f"unknown camera {camera!r}; expected one of {sorted(NATIVE_INTRINSICS)}")
  w, h = wh
  if w * 9 != h * 16:
    raise ValueError(f"image size {w}x{h} is not 16:9; the sensors' native size is 1280x720")
  K = geometry.intrinsics_matrix(*NATIVE_INTRINSICS[camera])
  return np.asarray(geometry.resize_intrinsics(K, NATIVE_WH, (w, h)), dtype=np.float32)


@dataclasses.dataclass(frozen=True)
class KinectConfig:
  """Time-of-flight depth model (see the module docstring). Lengths in metres."""

  enabled: bool = True
  noise_base: float = 0.001
  noise_slope: float = 0.002
  edge_threshold: float = 0.02
  flying_prob: float = 0.5
  grazing_cos: float = 0.26
  grazing_prob: float = 0.8
  dark_albedo: float = 0.08
  dark_prob: float = 0.7
  random_prob: float = 0.002
  min_range: float = 0.25
  max_range: float = 3.0

  def sigma(self, z):
    """Axial noise std (m) at depth ``z`` (m)."""
    return self.noise_base + self.noise_slope * np.asarray(z)


@dataclasses.dataclass(frozen=True)
class RealSenseConfig:
  """Active-stereo depth model (see the module docstring). Lengths in metres."""

  enabled: bool = True
  baseline: float = 0.055
  noise_coeff: float = 0.008
  subpixel: int = 8
  left_band: bool = True
  random_prob: float = 0.004
  min_range: float = 0.2
  max_range: float = 3.0

  def sigma(self, z):
    """Noise std (m) at depth ``z`` (m): ``noise_coeff * z^2``."""
    return self.noise_coeff * np.asarray(z) ** 2


@dataclasses.dataclass(frozen=True)
class SensorConfig:
  """Both sensors' depth models."""

  kinect: KinectConfig = KinectConfig()
  realsense: RealSenseConfig = RealSenseConfig()


def _luminance(rgb: np.ndarray) -> np.ndarray:
  return rgb[..., 0] * 0.299 + rgb[..., 1] * 0.587 + rgb[..., 2] * 0.114


def _neighbourhood_minmax(depth: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
  """3x3 min and max over valid (> 0) depths; invalid neighbours are ignored."""
  h, w = depth.shape
  big = np.where(depth > 0, depth, np.inf)
  small = np.where(depth > 0, depth, -np.inf)
  pb = np.pad(big, 1, constant_values=np.inf)
  ps = np.pad(small, 1, constant_values=-np.inf)
  lo = np.full_like(depth, np.inf)
  hi = np.full_like(depth, -np.inf)
  for dy in range(3):
    for dx in range(3):
      lo = np.minimum(lo, pb[dy:dy + h, dx:dx + w])
      hi = np.maximum(hi, ps[dy:dy + h, dx:dx + w])
  return lo, hi


def simulate_kinect(
  depth: np.ndarray, cos_incidence: np.ndarray, albedo: np.ndarray,
  rng: np.random.Generator, cfg: KinectConfig,
) -> np.ndarray:
  """Time-of-flight depth from a clean render.

  Args:
    depth: float ``(H, W)`` clean z-depth (m), 0 = no surface.
    cos_incidence: ``(H, W)`` |cos| between ray and normal.
    albedo: ``(H, W, 3)`` surface albedo in [0, 1].
    rng: Generator for this frame.
    cfg: :class:`KinectConfig`.

  Returns: float32 ``(H, W)`` depth (m), 0 = invalid.
  """
  depth = np.asarray(depth, np.float64)
  valid = depth > 0
  if not cfg.enabled:
    return depth.astype(np.float32)
  out = depth + rng.normal(size=depth.shape) * cfg.sigma(depth)
  lo, hi = _neighbourhood_minmax(depth)
  edge = valid & np.isfinite(lo) & (hi - lo > cfg.edge_threshold)
  fly = edge & (rng.random(depth.shape) < cfg.flying_prob)
  mix = rng.random(depth.shape)
  out = np.where(fly, np.where(fly, lo, 0.0) + mix * np.where(fly, hi - lo, 0.0), out)
  drop = (cos_incidence < cfg.grazing_cos) & (rng.random(depth.shape) < cfg.grazing_prob)
  drop |= (_luminance(albedo) < cfg.dark_albedo) & (rng.random(depth.shape) < cfg.dark_prob)
  drop |= rng.random(depth.shape) < cfg.random_prob
  keep = valid & ~drop & (out >= cfg.min_range) & (out <= cfg.max_range)
  return np.where(keep, out, 0.0).astype(np.float32)


def stereo_shadow(depth: np.ndarray, fx: float, baseline: float, left_band: bool) -> np.ndarray:
  """Pixels the second stereo imager (offset ``+baseline`` along x) cannot see.

  Args:
    depth: ``(H, W)`` clean depth (m), 0 = no surface (never occludes).
    fx: focal length (pixels) of this image.
    baseline: metres.
    left_band: also mark pixels that project left of the other image's border.

  Returns: bool ``(H, W)``, True = shadowed (invalid).
  """
  h, w = depth.shape
  disp = np.where(depth > 0, fx * baseline / np.maximum(depth, 1e-6), 0.0)
  u = np.arange(w, dtype=np.float64)[None, :]
  x_other = u - disp
  # min over u' > u of x_other(u'), surfaces only
  masked = np.where(depth > 0, x_other, np.inf)
  rev_min = np.minimum.accumulate(masked[:, ::-1], axis=1)[:, ::-1]
  right_min = np.concatenate([rev_min[:, 1:], np.full((h, 1), np.inf)], axis=1)
  shadow = (depth > 0) & (x_other >= right_min - 0.5)
  if left_band:
    shadow |= (depth > 0) & (x_other < -0.5)
  return shadow


def simulate_realsense(
  depth: np.ndarray, fx: float, image_width: int, rng: np.random.Generator,
  cfg: RealSenseConfig,
) -> np.ndarray:
  """Active-stereo depth from a clean render.

  Args:
    depth: float ``(H, W)`` clean z-depth (m), 0 = no surface.
    fx: focal length (pixels) of this image (for the shadow geometry).
    image_width: W, to relate this image's pixels to the native 1280-wide sensor.
    rng: Generator for this frame.
    cfg: :class:`RealSenseConfig`.

  Returns: float32 ``(H, W)`` depth (m), 0 = invalid.
  """
  depth = np.asarray(depth, np.float64)
  valid = depth > 0
  if not cfg.enabled:
    return depth.astype(np.float32)
  out = depth + rng.normal(size=depth.shape) * cfg.sigma(depth)
  f_native = fx * NATIVE_WH[0] / image_width
  disp = f_native * cfg.baseline / np.maximum(out, 1e-6)
  disp = np.maximum(np.round(disp * cfg.subpixel), 1.0) / cfg.subpixel
  out = f_native * cfg.baseline / disp
  drop = stereo_shadow(depth, fx, cfg.baseline, cfg.left_band)
  drop |= rng.random(depth.shape) < cfg.random_prob
  keep = valid & ~drop & (out >= cfg.min_range) & (out <= cfg.max_range)
  return np.where(keep, out, 0.0).astype(np.float32)


def simulate(camera: str, frame, K: np.ndarray, rng: np.random.Generator, cfg: SensorConfig):
  """Depth (m, float32 ``(H, W)``, 0 invalid) of ``camera`` for a rendered frame."""
  if camera == "kinect":
    return simulate_kinect(frame.depth, frame.cos_incidence, frame.albedo, rng, cfg.kinect)
  if camera == "realsense":
    return simulate_realsense(frame.depth, float(K[0, 0]), frame.depth.shape[1], rng, cfg.realsense)
  raise ValueError(f"unknown camera {camera!r}; expected 'kinect' or 'realsense'")


def depth_to_png_mm(depth: np.ndarray) -> np.ndarray:
  """uint16 millimetres of a depth image in metres (0 stays 0; clipped to 65535)."""
  return np.clip(np.round(np.asarray(depth) * 1000.0), 0, 65535).astype(np.uint16)
