"""Frames as the detector sees them: reading and checking user input, and the network view.

* :func:`read_intrinsics`, :func:`read_rgb`, :func:`read_depth`: one RGB-D image of the
  user's own camera (``graspjax predict``), with errors that name the file and the field;
* :func:`check_frame`: refuses inconsistent input (sizes, NaN, depth in the wrong unit,
  intrinsics of another resolution) and returns the depth with invalid pixels as 0;
* :func:`network_frame`: the image the network sees: by default the whole frame resized
  to the network size, aspect not kept (the paper's and the release's choice, 1280x720 ->
  384x288); ``mode='crop'`` takes the centred crop of the network's aspect ratio first
  (graspjax's first default, which loses the sides of a 16:9 frame). Either is a change of
  K, and the training pipeline prepares frames the same way;
* :func:`search_frame`: the depth FAS searches: the same region of the frame at the
  frame's own resolution, optionally decimated (every ``stride``-th pixel), with its K.
  AVH cells cover equal fractions of that region, so they map to full-resolution pixels.

Used by :mod:`graspjax.inference` (dumps, predict, the demo).
"""

from __future__ import annotations

import sys
from pathlib import Path

import cv2
import numpy as np
import scipy.io

from graspjax.io import NPY_READS
from graspjax.data.augment import crop_resize_intrinsics_numpy
from graspjax.data.pipeline import crop_box

PLAUSIBLE_DEPTH = (0.05, 20.0)  # metres: the median valid depth of a real scene lies here
TABLETOP_DEPTH = (0.15, 3.0)  # metres: ... and of a tabletop grasping scene, here (else a warning)
PLAUSIBLE_FOCAL = (0.2, 10.0)  # focal length / image width of real cameras (about 0.5-2)
MEDIAN_SAMPLES = 20_000
"""About how many valid depth values :func:`check_frame`'s median is taken over (see
:func:`median_valid_depth`)."""


class InputError(ValueError):
  """Bad user input; the message names the file, the field and what was expected."""


# ------------------------------------------------------------------------ input


def read_intrinsics(spec: str) -> tuple[np.ndarray, float | None]:
  """``(K (3, 3) float64, depth factor or None)`` from 'fx,fy,cx,cy', a .npy or a .mat."""
  path = Path(spec)
  if path.suffix.lower() == ".npy" and path.is_file():
    try:
      with NPY_READS:
        K = np.load(path, allow_pickle=False)
    except Exception as e:  # noqa: BLE001
      raise InputError(f"--intrinsics {path}: not a readable .npy ({e})") from e
    factor = None
  elif path.suffix.lower() == ".mat" and path.is_file():
    try:
      meta = scipy.io.loadmat(str(path))
    except Exception as e:  # noqa: BLE001
      raise InputError(f"--intrinsics {path}: not a readable .mat file ({e})") from e
    if "intrinsic_matrix" not in meta:
      raise InputError(f"--intrinsics {path}: no 'intrinsic_matrix' variable (a GraspNet meta .mat has one)")
    K = meta["intrinsic_matrix"]
    factor = float(np.asarray(meta["factor_depth"]).reshape(-1)[0]) if "factor_depth" in meta else None
  elif path.suffix.lower() in (".npy", ".mat"):
    raise InputError(f"--intrinsics {path}: file does not exist")
  else:
    parts = spec.split(",")
    try:
      fx, fy, cx, cy = (float(x) for x in parts)
    except ValueError:
      raise InputError(f"--intrinsics {spec!r}: expected 'fx,fy,cx,cy' (four numbers, pixels), "
                       "a K .npy file or a meta .mat file") from None
    K = np.array([[fx, 0, cx], [0, fy, cy], [0, 0, 1]])
    factor = None
  K = np.asarray(K)
  if not np.issubdtype(K.dtype, np.number) or K.dtype == bool:
    raise InputError(f"--intrinsics {spec}: K has dtype {K.dtype}; expected numbers")
  K = K.astype(np.float64)
  if K.shape != (3, 3):
    raise InputError(f"--intrinsics {spec}: K has shape {K.shape}, expected (3, 3)")
  if not np.all(np.isfinite(K)):
    raise InputError(f"--intrinsics {spec}: K contains NaN/inf")
  return K, factor


def read_rgb(path) -> np.ndarray:
  path = Path(path)
  if not path.is_file():
    raise InputError(f"--rgb {path}: file does not exist")
  img = cv2.imread(str(path), cv2.IMREAD_COLOR)
  if img is None:
    raise InputError(f"--rgb {path}: not a readable image")
  return cv2.cvtColor(img, cv2.COLOR_BGR2RGB)  # img[..., ::-1] without numpy's slow copy


def read_depth(path, scale: float | None) -> np.ndarray:
  """Depth in metres (float32, 0 = invalid; NaN kept so :func:`check_frame` can refuse it)."""
  path = Path(path)
  if not path.is_file():
    raise InputError(f"--depth {path}: file does not exist")
  if path.suffix.lower() == ".npy":
    try:
      with NPY_READS:
        raw = np.load(path, allow_pickle=False)
    except Exception as e:  # noqa: BLE001
      raise InputError(f"--depth {path}: not a readable .npy ({e})") from e
  else:
    raw = cv2.imread(str(path), cv2.IMREAD_ANYDEPTH)
    if raw is None:
      raise InputError(f"--depth {path}: not a readable image")
  raw = np.asarray(raw)
  if raw.ndim == 3 and raw.shape[2] == 1:
    raw = raw[..., 0]
  if raw.ndim != 2:
    raise InputError(f"--depth {path}: expected a single-channel (H, W) depth image, got shape {raw.shape}")
  if not (np.issubdtype(raw.dtype, np.integer) or np.issubdtype(raw.dtype, np.floating)) or raw.dtype == bool:
    raise InputError(f"--depth {path}: dtype {raw.dtype} is not numeric; expected uint16 millimetres "
                     f"or float metres")
  if raw.dtype in (np.uint8, np.int8):
    raise InputError(f"--depth {path}: an 8-bit image cannot hold depth (at most 255 units); expected "
                     f"a 16-bit PNG in millimetres or a float .npy in metres (was a picture of the "
                     f"depth saved instead?)")
  if scale is None:
    scale = 1.0 if np.issubdtype(raw.dtype, np.floating) else 1000.0
  if not scale > 0:
    raise InputError(f"--depth-scale must be > 0, got {scale}")
  return (raw.astype(np.float64) / scale).astype(np.float32)


def check_frame(rgb: np.ndarray, depth: np.ndarray, K: np.ndarray, names=("--rgb", "--depth", "--intrinsics"),
                scale: float | None = None) -> np.ndarray:
  """Refuse inconsistent input; return the depth with invalid pixels as 0.

  Checks: RGB uint8 ``(H, W, 3)``; depth ``(H, W)`` of the same size; no NaN; some
  valid (> 0) pixels; the median valid depth (:func:`median_valid_depth`, over a fixed
  subsample of about :data:`MEDIAN_SAMPLES` valid pixels) within :data:`PLAUSIBLE_DEPTH`
  metres (else it names the likely unit mistake); K with positive focal lengths and its
  principal point inside the image, near its centre (else the intrinsics belong to
  another resolution).

  Returns ``depth`` itself when it is float32 and has no pixel to zero (none negative or
  -0), else a float32 copy with those pixels 0.
  """
  n_rgb, n_depth, n_k = names
  if rgb.ndim != 3 or rgb.shape[2] != 3:
    raise InputError(f"{n_rgb}: expected an (H, W, 3) colour image, got shape {rgb.shape}")
  if depth.shape != rgb.shape[:2]:
    raise InputError(f"{n_depth}: depth is {depth.shape[1]}x{depth.shape[0]} but {n_rgb} is "
                     f"{rgb.shape[1]}x{rgb.shape[0]} (W x H); they must be registered images of one size")
  nan = ~np.isfinite(depth)
  if nan.any():
    raise InputError(f"{n_depth}: {int(nan.sum())} depth pixels are NaN/inf; mark invalid pixels with 0")
  valid = depth > 0
  if not valid.any():
    raise InputError(f"{n_depth}: no valid depth (every pixel is <= 0)")
  med = median_valid_depth(depth, valid)
  lo, hi = PLAUSIBLE_DEPTH
  sc = "" if scale is None else f" with --depth-scale {scale:g}"
  if med > hi:
    raise InputError(f"{n_depth}: median depth {med:.1f} m{sc} is implausible: the values look like "
                     f"millimetres read as metres; pass --depth-scale 1000")
  if med < lo:
    raise InputError(f"{n_depth}: median depth {med:.4f} m{sc} is implausible: the values look like "
                     f"metres divided again (pass --depth-scale 1 for depth stored in metres)")
  t_lo, t_hi = TABLETOP_DEPTH
  if not t_lo <= med <= t_hi:
    hint = ("centimetres read as millimetres? (--depth-scale 100)" if med < t_lo else
            "a room rather than a tabletop, or the wrong --depth-scale?")
    print(f"WARNING: {n_depth}: median depth {med:.3f} m{sc} is outside the {t_lo}-{t_hi} m of a "
          f"tabletop camera: {hint}", file=sys.stderr)
  h, w = depth.shape
  fx, fy, cx, cy = K[0, 0], K[1, 1], K[0, 2], K[1, 2]
  if fx <= 0 or fy <= 0:
    raise InputError(f"{n_k}: focal lengths must be > 0, got fx={fx:g}, fy={fy:g}")
  f_lo, f_hi = PLAUSIBLE_FOCAL
  for name, f in (("fx", fx), ("fy", fy)):
    if not f_lo * w <= f <= f_hi * w:
      raise InputError(f"{n_k}: {name}={f:g} px is absurd for a {w}x{h} image (expected about "
                       f"{0.5 * w:g}-{2 * w:g} px; {f_lo}-{f_hi} x the width is accepted): the "
                       f"intrinsics are probably for another resolution or in other units")
  if not (0 <= cx < w and 0 <= cy < h) or abs(cx - (w - 1) / 2) > 0.25 * w or abs(cy - (h - 1) / 2) > 0.25 * h:
    raise InputError(f"{n_k}: principal point ({cx:g}, {cy:g}) does not fit the {w}x{h} image "
                     f"(expected near its centre ({(w - 1) / 2:g}, {(h - 1) / 2:g})); the intrinsics "
                     f"are probably for another resolution")
  if not np.allclose(K[2], [0, 0, 1]) or K[1, 0] != 0 or abs(K[0, 1]) > 1e-3 * fx:
    raise InputError(f"{n_k}: expected a pinhole K [[fx,0,cx],[0,fy,cy],[0,0,1]], got {K.tolist()}")
  if depth.dtype == np.float32 and not np.signbit(depth).any():
    return depth  # every invalid pixel is 0 already
  return np.where(valid, depth, 0).astype(np.float32, copy=False)


def median_valid_depth(depth: np.ndarray, valid: np.ndarray) -> float:
  """The median of the valid (``valid``, > 0) pixels of ``depth`` among every ``k``-th
  pixel in row-major order: ``k`` about ``n_valid / MEDIAN_SAMPLES`` (1 for small images),
  raised to be coprime with the width so the samples visit every column, a fixed subsample
  of about :data:`MEDIAN_SAMPLES` values (the full-frame median costs ~30 ms of a
  1280x720 frame; for the plausibility check this one is as good). Falls back to every
  valid pixel when the stride misses them all."""
  width = depth.shape[1] if depth.ndim > 1 else 1
  k = max(1, int(np.count_nonzero(valid)) // MEDIAN_SAMPLES)
  while k > 1 and np.gcd(k, width) > 1:
    k += 1
  values = depth.reshape(-1)[::k][valid.reshape(-1)[::k]]
  if values.size == 0:
    values = depth[valid]
  return float(np.median(values))


FRAME_MODES = ("resize", "crop")
"""How a frame becomes the network image: ``resize`` (the whole frame, aspect not kept) or
``crop`` (the centred crop of the network's aspect ratio, then resized)."""


def check_mode(mode: str, where: str = "frame") -> str:
  if mode not in FRAME_MODES:
    raise InputError(f"{where}: expected one of {FRAME_MODES}, got {mode!r}")
  return mode


def network_crop(image_hw, image_wh, mode: str = "resize") -> tuple[int, int, int, int]:
  """The region ``(x0, y0, w, h)`` of a full ``(H, W)`` frame that :func:`network_frame`
  resizes to ``image_wh``: the whole frame (``resize``) or the centred crop of the
  network's aspect ratio (``crop``)."""
  h, w = image_hw
  if check_mode(mode) == "resize":
    return 0, 0, int(w), int(h)
  return crop_box(None, (w, h), tuple(image_wh), (1.0, 1.0))


def network_frame(rgb, depth, K, image_wh, mode: str = "resize"):
  """The network's view of a frame: the region :func:`network_crop` gives, resized to
  ``image_wh`` (as the training pipeline does): ``(rgb uint8 (linear), depth float32
  (nearest), K float32)``."""
  out_w, out_h = image_wh
  x0, y0, cw, ch = network_crop(depth.shape, image_wh, mode)
  rgb_n = cv2.resize(rgb[y0:y0 + ch, x0:x0 + cw], (out_w, out_h), interpolation=cv2.INTER_LINEAR)
  depth_n = cv2.resize(depth[y0:y0 + ch, x0:x0 + cw], (out_w, out_h), interpolation=cv2.INTER_NEAREST)
  K_n = crop_resize_intrinsics_numpy(K, (x0, y0, cw, ch), (out_w, out_h))  # no eager JAX per frame
  return np.ascontiguousarray(rgb_n, np.uint8), depth_n.astype(np.float32), K_n


def decimate_intrinsics(K, box, stride: int) -> np.ndarray:
  """K of :func:`search_frame`'s image: pixel ``(i, j)`` of it is the frame's pixel
  ``(x0 + s i + o, y0 + s j + o)`` with ``o = (s - 1) // 2`` (the middle of each
  ``s x s`` block), so ``f' = f / s`` and ``c' = (c - x0 - o) / s``."""
  x0, y0 = box[0], box[1]
  off = (stride - 1) // 2
  K = np.asarray(K, np.float64)
  out = np.array([[K[0, 0] / stride, 0.0, (K[0, 2] - x0 - off) / stride],
                  [0.0, K[1, 1] / stride, (K[1, 2] - y0 - off) / stride],
                  [0.0, 0.0, 1.0]])
  return out.astype(np.float32)


def search_frame(depth, K, image_wh, mode: str = "resize", stride: int = 1):
  """The depth image FAS searches and its K: the frame's own pixels over the region the
  network sees (:func:`network_crop`), every ``stride``-th pixel in each direction (the
  middle pixel of each block; no blending, so no depth appears that the camera did not
  measure). Point spacing on a surface at depth ``z`` is ``z * stride / f`` (``f`` the
  frame's focal length in pixels): at 0.45 m, 1.9 mm on ``small``'s 320x180 RealSense
  frames (f = 232 px) and 0.5 mm on GraspNet's 1280x720 ones (f = 927 px) with stride 1. Returns ``(depth float32 (H', W'), K float32)``."""
  if int(stride) != stride or stride < 1:
    raise InputError(f"search stride: expected an integer >= 1, got {stride!r}")
  stride = int(stride)
  box = network_crop(depth.shape, image_wh, mode)
  x0, y0, cw, ch = box
  off = (stride - 1) // 2
  region = np.asarray(depth, np.float32)[y0:y0 + ch, x0:x0 + cw]
  out = region[off::stride, off::stride][: ch // stride, : cw // stride]
  return np.ascontiguousarray(out), decimate_intrinsics(K, box, stride)


def parse_wh(text: str) -> tuple[int, int]:
  try:
    w, h = (int(x) for x in text.split(","))
  except ValueError:
    raise InputError(f"--image-wh {text!r}: expected 'W,H'") from None
  if w % 32 or h % 32 or w <= 0 or h <= 0:
    raise InputError(f"--image-wh {text!r}: W and H must be positive multiples of 32")
  return w, h
