"""Test depth with noise: copies of a dataset for the depth-noise studies.

A noisy copy mirrors a dataset with symlinks except the test depth images of one camera,
which are rewritten with the noise of a :class:`DepthNoise` model:

* ``iid``: i.i.d. Gaussian noise of std ``sigma`` metres on every valid pixel (the
  original study's model);
* ``z2``: Gaussian noise whose std grows with the square of the depth,
  ``sigma(z) = a + b z^2`` (structured-light / stereo sensors: a constant disparity noise
  gives a depth noise proportional to ``z^2``);
* ``correlated``: a spatially correlated Gaussian field (white noise filtered by a
  Gaussian, rescaled to the std ``sigma``) whose autocorrelation at a lag of ``d`` pixels
  is ``exp(-d^2 / (2 length_px^2))``, so neighbouring pixels move together (low-frequency
  warps of the surface rather than per-pixel jitter);
* ``holes``: depth set to 0 (invalid) at depth edges (valid pixels whose
  ``edge_window x edge_window`` neighbourhood spans more than ``edge_range`` metres of
  depth among its valid pixels), each dropped with probability ``edge_drop``, and on
  dark surfaces (RGB luminance below ``dark_luminance``), each dropped with probability
  ``dark_drop``.

Every model is seeded per frame: the noise of frame ``(scene, frame)`` comes from
``numpy.random.default_rng([seed, scene, frame])``, so it is the same in every trial and
every run. Invalid pixels (0) stay invalid; valid noisy depth is rounded to the PNG's
units and clipped to ``[1, 65535]``.
"""

from __future__ import annotations

import dataclasses
import math
import os
import shutil
from pathlib import Path
from typing import Iterable, Literal

import cv2
import numpy as np
import scipy.io
from scipy import ndimage
from tqdm import tqdm

from graspjax.data import graspnet
from graspjax.data.graspnet import frame_subset
from graspjax.io import atomic_write_bytes
from graspjax.sweep.errors import SweepError

NOISE_KINDS = ("iid", "z2", "correlated", "holes")

# the fields of DepthNoise each kind reads (what a noisy copy's stage key hashes)
_KIND_FIELDS = {
  "iid": ("sigma",),
  "z2": ("a", "b"),
  "correlated": ("sigma", "length_px"),
  "holes": ("edge_range", "edge_window", "edge_drop", "dark_luminance", "dark_drop"),
}


@dataclasses.dataclass(frozen=True)
class DepthNoise:
  """A depth-noise model (see the module docstring); lengths in metres unless stated.

  Only the fields of ``kind`` are read (:meth:`params`): ``sigma`` (iid, correlated),
  ``a`` and ``b`` (z2), ``length_px`` (correlated), the ``edge_*`` and ``dark_*`` fields
  (holes).
  """

  kind: Literal["iid", "z2", "correlated", "holes"] = "iid"
  sigma: float = 0.0
  """iid, correlated: std of the noise [m]."""
  a: float = 0.0
  """z2: std at zero depth [m] (``sigma(z) = a + b z^2``)."""
  b: float = 0.0
  """z2: growth of the std with the squared depth [1/m] (``b = 0.032`` gives 8 mm at 0.5 m)."""
  length_px: float = 8.0
  """correlated: correlation length [pixels of the depth image]: the autocorrelation of
  the field at a lag of ``length_px`` pixels is ``exp(-1/2)`` = 0.61."""
  edge_range: float = 0.03
  """holes: a valid pixel is at a depth edge when the valid depths of its neighbourhood
  span more than this [m]. With ``edge_window=3`` on the 320x180 synthetic frames, most
  flagged pixels lie within 3 px of an object's outline (a smaller range or a wider window
  also flags the tilted table and the sensor's own noise)."""
  edge_window: int = 3
  """holes: side of the (square, odd) neighbourhood of the edge test [pixels]."""
  edge_drop: float = 0.0
  """holes: probability that an edge pixel becomes invalid."""
  dark_luminance: float = 0.15
  """holes: a pixel is dark when its RGB luminance (0.299 R + 0.587 G + 0.114 B, in [0, 1])
  is below this."""
  dark_drop: float = 0.0
  """holes: probability that a dark pixel becomes invalid."""

  def params(self) -> dict:
    """``{"kind": ..., field: value}`` for the fields ``kind`` reads (what a key hashes)."""
    return {"kind": self.kind, **{f: getattr(self, f) for f in _KIND_FIELDS[self.kind]}}

  def active(self) -> bool:
    """Whether this model changes any depth (a zero std or drop probability does not)."""
    if self.kind in ("iid", "correlated"):
      return self.sigma > 0
    if self.kind == "z2":
      return self.a > 0 or self.b > 0
    return self.edge_drop > 0 or self.dark_drop > 0

  def needs_rgb(self) -> bool:
    """Whether the model reads the frame's RGB image (dark-surface holes)."""
    return self.kind == "holes" and self.dark_drop > 0

  def label(self) -> str:
    """A short human-readable description, e.g. ``z2(a=0.002,b=0.032)``."""
    return f"{self.kind}(" + ",".join(f"{f}={getattr(self, f):g}" for f in _KIND_FIELDS[self.kind]) + ")"

  def validate(self, where: str = "noise") -> "DepthNoise":
    """Check the fields ``kind`` reads; raises :class:`~graspjax.sweep.schema.SweepError`
    naming ``where`` and the field. Returns ``self``."""
    if self.kind not in NOISE_KINDS:
      raise SweepError(f"{where}.kind: expected one of {list(NOISE_KINDS)}, got {self.kind!r}")
    checks = {
      "sigma": (self.sigma >= 0 and math.isfinite(self.sigma), "a finite std >= 0 [m]"),
      "a": (self.a >= 0 and math.isfinite(self.a), "a finite std >= 0 [m]"),
      "b": (self.b >= 0 and math.isfinite(self.b), "a finite coefficient >= 0 [1/m]"),
      "length_px": (self.length_px > 0 and math.isfinite(self.length_px), "a length > 0 [pixels]"),
      "edge_range": (self.edge_range > 0, "a depth range > 0 [m]"),
      "edge_window": (self.edge_window >= 3 and self.edge_window % 2 == 1, "an odd size >= 3 [pixels]"),
      "edge_drop": (0 <= self.edge_drop <= 1, "a probability in [0, 1]"),
      "dark_luminance": (0 <= self.dark_luminance <= 1, "a luminance in [0, 1]"),
      "dark_drop": (0 <= self.dark_drop <= 1, "a probability in [0, 1]"),
    }
    for field in _KIND_FIELDS[self.kind]:
      ok, expected = checks[field]
      if not ok:
        raise SweepError(f"{where}.{field}: expected {expected}, got {getattr(self, field)!r}")
    return self


# ----------------------------------------------------------------------------- the models


def luminance(rgb: np.ndarray) -> np.ndarray:
  """``(H, W)`` float64 Rec. 601 luminance in [0, 1] of an ``(H, W, 3)`` uint8 RGB image."""
  rgb = np.asarray(rgb, np.float64) / 255.0
  return rgb[..., 0] * 0.299 + rgb[..., 1] * 0.587 + rgb[..., 2] * 0.114


def depth_edges(depth: np.ndarray, edge_range: float, window: int) -> np.ndarray:
  """``(H, W)`` bool: valid pixels whose ``window x window`` neighbourhood (clipped at the
  image border) holds valid depths spanning more than ``edge_range``.

  Args:
    depth: ``(H, W)`` depth in any unit, 0 = invalid.
    edge_range: threshold in the unit of ``depth``.
    window: odd neighbourhood side in pixels.
  """
  depth = np.asarray(depth, np.float64)
  valid = depth > 0
  hi = ndimage.maximum_filter(np.where(valid, depth, -np.inf), size=window, mode="nearest")
  lo = ndimage.minimum_filter(np.where(valid, depth, np.inf), size=window, mode="nearest")
  return valid & (hi - lo > edge_range)


def correlated_field(shape: tuple[int, int], length_px: float, rng: np.random.Generator) -> np.ndarray:
  """``(H, W)`` float64 stationary Gaussian field with zero mean and unit std (over the image)
  whose autocorrelation at lag ``d`` pixels is ``exp(-d^2 / (2 length_px^2))``.

  White noise filtered by a Gaussian of std ``s`` has the autocorrelation
  ``exp(-d^2 / (4 s^2))``, so ``s = length_px / sqrt(2)``; the filter wraps around the
  image so that the field's statistics are the same at the borders. The result is
  rescaled by its own mean and std so that its std over the image is exactly 1.
  """
  white = rng.standard_normal(shape)
  field = ndimage.gaussian_filter(white, sigma=length_px / math.sqrt(2.0), mode="wrap", truncate=4.0)
  field = field - field.mean()
  std = field.std()
  return field / std if std > 0 else field


def noisy_depth(depth: np.ndarray, model: DepthNoise, rng: np.random.Generator, factor: float = 1000.0,
                rgb: np.ndarray | None = None) -> np.ndarray:
  """One frame's depth with the noise of ``model``.

  Args:
    depth: ``(H, W)`` uint16 depth in the PNG's units (``factor`` units per metre), 0 = invalid.
    model: the noise model.
    rng: the frame's generator (``default_rng([seed, scene, frame])``).
    factor: ``factor_depth`` of the frame (1000 = millimetres).
    rgb: ``(H, W, 3)`` uint8 RGB of the frame (``holes`` with ``dark_drop > 0`` only).

  Returns: ``(H, W)`` uint16: invalid pixels stay 0, valid ones are rounded and clipped to
  ``[1, 65535]`` (``holes``: dropped pixels are 0).
  """
  depth = np.asarray(depth)
  valid = depth > 0
  if model.kind == "iid":  # the original study's arithmetic, to the bit
    noisy = depth.astype(np.float64) + rng.normal(0.0, model.sigma * factor, depth.shape)
  elif model.kind == "z2":
    z = depth.astype(np.float64) / factor
    noisy = depth.astype(np.float64) + rng.standard_normal(depth.shape) * (model.a + model.b * z * z) * factor
  elif model.kind == "correlated":
    noisy = depth.astype(np.float64) + correlated_field(depth.shape, model.length_px, rng) * model.sigma * factor
  elif model.kind == "holes":
    edge_u = rng.random(depth.shape)
    dark_u = rng.random(depth.shape)
    drop = depth_edges(depth, model.edge_range * factor, model.edge_window) & (edge_u < model.edge_drop)
    if model.dark_drop > 0:
      if rgb is None or np.shape(rgb)[:2] != depth.shape:
        raise SweepError(f"holes: the RGB image ({None if rgb is None else np.shape(rgb)}) must "
                         f"match the depth image {depth.shape}")
      drop |= (luminance(rgb) < model.dark_luminance) & (dark_u < model.dark_drop)
    return np.where(drop, 0, depth).astype(np.uint16)
  else:
    raise SweepError(f"noise.kind: expected one of {list(NOISE_KINDS)}, got {model.kind!r}")
  return np.where(valid, np.clip(np.rint(noisy), 1, 65535), 0).astype(np.uint16)


# ----------------------------------------------------------------------------- noisy copies


def _link_tree_except(src: Path, dst: Path, keep_out: set[Path]) -> None:
  """Mirror ``src`` into ``dst`` with symlinks, descending only where ``keep_out`` needs it."""
  dst.mkdir(parents=True, exist_ok=True)
  for child in sorted(src.iterdir()):
    target = dst / child.name
    if child in keep_out:
      continue
    if child.is_dir() and any(k.is_relative_to(child) for k in keep_out):
      _link_tree_except(child, target, keep_out)
    elif not target.exists():
      os.symlink(child.resolve(), target)


def _depth_factor(meta_path: Path) -> float:
  """``factor_depth`` of a frame's meta .mat when it exists, else 1000 (millimetres)."""
  if not meta_path.is_file():
    return 1000.0
  try:
    return float(scipy.io.loadmat(str(meta_path))["factor_depth"].reshape(-1)[0])
  except Exception as e:  # noqa: BLE001
    raise SweepError(f"{meta_path}: cannot read factor_depth ({e})") from e


def _read_rgb(png: Path, shape: tuple[int, int]) -> np.ndarray:
  """The RGB frame beside depth ``png`` (``../rgb/NNNN.png``), ``(H, W, 3)`` uint8 RGB."""
  path = png.parent.parent / "rgb" / png.name
  bgr = cv2.imread(str(path), cv2.IMREAD_COLOR)
  if bgr is None:
    raise SweepError(f"depth noise 'holes': cannot read the RGB frame {path} (dark-surface holes "
                     f"need it)")
  if bgr.shape[:2] != tuple(shape):
    raise SweepError(f"depth noise 'holes': {path} is {bgr.shape[1]}x{bgr.shape[0]}, the depth "
                     f"{png} is {shape[1]}x{shape[0]}; expected the same size")
  return bgr[..., ::-1]


def write_noisy_copy(dataset: Path, out: Path, camera: str, splits: Iterable[str], model: DepthNoise,
                     seed: int, progress: bool = True, frames: int = 0, frame_stride: int = 1) -> dict:
  """Write a copy of ``dataset`` at ``out`` whose test depth images carry ``model``'s noise.

  Everything but ``scenes/scene_XXXX/<camera>/depth`` of the test scenes is a symlink to
  the original (so ``depth_clean/``, RGB, labels and meta are the original's). The noise
  of frame ``(scene, frame)`` is seeded by ``(seed, scene, frame)`` (see
  :func:`noisy_depth`). With ``frames`` > 0 only the frames ``0, S, ..., (frames - 1) * S``
  (S = ``frame_stride``) get noise; the others are links to the originals.

  Returns ``{"path", "frames", "scenes", "sigma", "noise", "valid_pixels", "dropped_pixels",
  "rms_m"}``: frames rewritten, their valid pixels, those the noise made invalid and the
  RMS depth change [m] of the pixels valid before and after.
  """
  model.validate()
  dataset, out, splits = Path(dataset), Path(out), list(splits)
  scene_ids = sorted({i for s in splits for i in graspnet.split_scene_ids(dataset, s)})
  if not scene_ids:
    raise SweepError(f"add_depth_noise: {dataset}/scenes holds no scene of splits {splits}")
  depth_dirs = [dataset / "scenes" / f"scene_{i:04d}" / camera / "depth" for i in scene_ids]
  for d in depth_dirs:
    if not d.is_dir():
      raise SweepError(f"add_depth_noise: {d} does not exist (dataset {dataset}, camera {camera})")
  if out.exists():
    shutil.rmtree(out)
  _link_tree_except(dataset.resolve(), out, {d.resolve() for d in depth_dirs})
  todo = []
  for i, d in zip(scene_ids, depth_dirs):
    pngs = sorted(d.glob("*.png"))
    keep = set(frame_subset([int(p.stem) for p in pngs], frames, frame_stride))
    for p in pngs:
      if int(p.stem) not in keep:
        target = out / "scenes" / f"scene_{i:04d}" / camera / "depth" / p.name
        target.parent.mkdir(parents=True, exist_ok=True)
        os.symlink(p.resolve(), target)
      else:
        todo.append((i, p))
  valid_px = dropped_px = 0
  sq_sum, sq_n = 0.0, 0
  desc = f"depth noise {model.sigma:g} m" if model.kind == "iid" else f"depth noise {model.label()}"
  for scene, png in tqdm(todo, desc=desc, disable=not progress):
    factor = _depth_factor(png.parent.parent / "meta" / f"{png.stem}.mat")
    depth = cv2.imread(str(png), cv2.IMREAD_UNCHANGED)
    if depth is None or depth.dtype != np.uint16 or depth.ndim != 2:
      raise SweepError(f"add_depth_noise: {png} is not a single-channel uint16 depth PNG")
    rgb = _read_rgb(png, depth.shape) if model.needs_rgb() else None
    rng = np.random.default_rng([seed, scene, int(png.stem)])
    noisy = noisy_depth(depth, model, rng, factor, rgb)
    before, after = depth > 0, noisy > 0
    both = before & after
    valid_px += int(before.sum())
    dropped_px += int((before & ~after).sum())
    diff = (noisy[both].astype(np.float64) - depth[both].astype(np.float64)) / factor
    sq_sum, sq_n = sq_sum + float(np.square(diff).sum()), sq_n + int(both.sum())
    target = out / "scenes" / f"scene_{scene:04d}" / camera / "depth" / png.name
    target.parent.mkdir(parents=True, exist_ok=True)
    ok, buf = cv2.imencode(".png", noisy)
    if not ok:
      raise SweepError(f"add_depth_noise: could not encode {target}")
    atomic_write_bytes(target, buf.tobytes())
  return {"path": str(out), "frames": len(todo), "scenes": scene_ids, "sigma": model.sigma,
          "noise": model.params(), "valid_pixels": valid_px, "dropped_pixels": dropped_px,
          "rms_m": math.sqrt(sq_sum / sq_n) if sq_n else 0.0}


def add_depth_noise(dataset: Path, out: Path, camera: str, splits: Iterable[str], sigma: float,
                    seed: int, progress: bool = True, frames: int = 0, frame_stride: int = 1,
                    model: DepthNoise | None = None) -> dict:
  """Write a copy of ``dataset`` at ``out`` whose test depth carries noise
  (:func:`write_noisy_copy`): by default i.i.d. Gaussian noise of std ``sigma`` metres on
  every valid pixel; ``model`` gives another noise model (``sigma`` is then unused).
  Returns counts."""
  model = model if model is not None else DepthNoise("iid", sigma=float(sigma))
  return write_noisy_copy(dataset, out, camera, splits, model, seed, progress=progress,
                          frames=frames, frame_stride=frame_stride)
