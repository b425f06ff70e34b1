"""The end-to-end detector: AVH -> per-cell top-k -> global top-N -> FAS -> grasp NMS.

For one image (network image: its depth, its K, its AVH ``(G_H, G_W, V*A)``):

1. every cell's contact depth: :func:`graspjax.search.fas.cell_depths` (a robust statistic over
   the cell's valid pixels, ``config.fas.cell_depth``);
2. per cell the ``top_k`` classes by confidence (``lax.top_k``: the true top-k, not the
   released code's argsort-vs-rank comparison);
3. over the image the ``top_n`` (cell, class) pairs by confidence among cells with valid
   depth (and confidence ``>= min_score``);
4. candidate = (cell centre back-projected at the cell depth, the class's anchor
   rotation from :func:`graspjax.geometry.class_rotations`), searched by
   :func:`graspjax.search.fas.fas` (``config.search = 'fas'``, the default) or by the authors'
   released search :func:`graspjax.search.released.released_search` (``'released'``);
5. grasp NMS (:func:`graspjax.grasps.nms`, the official rule by default) over the
   survivors, sorted by score.

Candidate sources (``config.source``; the AVH is an argument either way):

* ``'avn'``: the Angle-View Net's confidences;
* ``'gt'``: a ground-truth AVH (an orientation oracle for the decoding + FAS stages;
  binary labels leave the grasps unranked);
* ``'random'``: the paper's "Random" ablation: the AVH argument is ignored and replaced
  by uniform noise drawn from ``key``, i.e. random classes at random cells with valid
  depth (a ``cell_mask`` restricts the cells, e.g. to the workspace:
  :mod:`graspjax.search.workspace`);
* ``'pointnet_fas'``: the AVH of Fang et al.'s predicted grasps (their orientations, at
  their cells, scored by their scores; ``-inf`` elsewhere): :mod:`graspjax.pointnet.hybrid`.

``config.tie_break`` adds ``tie_break * U(0, 1)`` noise (from ``key``) to the AVH, so a
binary ground-truth AVH does not always favour the top-left cells and lowest classes.

Everything is one jitted function per (image size, grid, config): :func:`detect`
(batched, leading axis B). The output is a :class:`graspjax.grasps.Grasps` with ``(B, N)``
leaves, ``N = top_n``, valid rows first by score; :func:`to_arrays` gives one
GraspNet ``(M, 17)`` array per image.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from typing import Literal

import jax
import jax.numpy as jnp
import numpy as np

from graspjax import geometry
from graspjax import grasps as grasps_lib
from graspjax.planar.rectangles import planar_view_mask
from graspjax.search import fas as fas_lib
from graspjax.search import released as released_lib


PAPER_FAS = fas_lib.FASConfig()
"""The paper's Fast Analytic Search: its grid (widths 0.01..0.10 m x offsets -0.02..0.02 m),
the gripper tested against the observed points only (``--set fas.occlusion_thickness=0``)."""

DEFAULT_FAS = dataclasses.replace(PAPER_FAS, occlusion_thickness=0.04)
"""The detector's default search: the paper's grid with the occlusion model at ``t = 4 cm``
(:mod:`graspjax.search.occlusion`), chosen on the validation scenes of the synthetic
benchmark over the paper's search, other thicknesses and the released single width
(experiments/RESULTS.md, "Defaults chosen on the validation scenes")."""

SOURCES = ("avn", "gt", "random", "pointnet_fas")
"""Where a detector's AVH comes from (module docstring); only ``random`` changes what the
detector does (it draws its own AVH)."""


@dataclasses.dataclass(frozen=True)
class DetectorConfig:
  """Decoding and search settings.

  Attributes:
    num_views, num_angles: V and A of the AVH classes (must match the AVH).
    top_k: classes kept per cell.
    top_n: candidates kept per image (= the output's padded size).
    source: 'avn' | 'gt' | 'random' | 'pointnet_fas' (see the module docstring).
    min_score: candidates below this confidence are dropped (``-inf``: none).
    tie_break: amplitude of uniform noise added to the AVH to break ties.
    fas: the Fast Analytic Search settings (also the decoding's ``fas.cell_depth``); default
      :data:`DEFAULT_FAS` (occlusion-aware), the paper's own search :data:`PAPER_FAS`.
    search: how candidates become grasps: 'fas' (default: the paper's Fast Analytic
      Search, :func:`graspjax.search.fas.fas`) or 'released' (the authors' released search,
      :func:`graspjax.search.released.released_search`: width 0.10 m only, 3 shifts along the
      camera z axis, density-threshold collision / empty tests on a 5 mm voxel cloud of
      ``depth``; no ground truth used). Decoding, NMS and the output format are the same
      either way; with 'released' the output grasps' depth and height are
      ``released.grasp_depth`` (0.04, as shipped) and ``released.height``.
    released: the released search's settings (used when ``search='released'``).
    nms: apply grasp NMS.
    nms_translation: m; nms_rotation_deg: degrees; nms_symmetric: also suppress a
      gripper turned by pi about its approach axis (not the official rule).
    window_min_depth: when > 0, :func:`prepare_config` sets ``fas.window`` to
      :func:`graspjax.search.fas.required_window` for the image's K and this depth (m), so no
      candidate beyond it is lost to its window.
    planar_cone_deg: when > 0, only the classes a planar (rectangle) grasp approaching
      within this angle of the camera axis can be
      (:func:`graspjax.planar.rectangles.planar_view_mask`, rule ``'cell'``; graspnetAPI's
      rectangle cone is acos(0.99) = 8.11 degrees): the planar-AVN control row of the
      main table, which separates "planar" from "this network".
  """

  num_views: int = 60
  num_angles: int = 6
  top_k: int = 3
  top_n: int = 1000
  source: Literal["avn", "gt", "random", "pointnet_fas"] = "avn"
  min_score: float = -math.inf
  tie_break: float = 1e-6
  fas: fas_lib.FASConfig = DEFAULT_FAS
  search: Literal["fas", "released"] = "fas"
  released: released_lib.ReleasedConfig = released_lib.ReleasedConfig()
  nms: bool = True
  nms_translation: float = 0.03
  nms_rotation_deg: float = 30.0
  nms_symmetric: bool = False
  window_min_depth: float = 0.0
  planar_cone_deg: float = 0.0

  def __post_init__(self):
    if self.source not in SOURCES:
      raise ValueError(f"DetectorConfig.source: expected one of {SOURCES}, got {self.source!r}")
    if self.search not in ("fas", "released"):
      raise ValueError(f"DetectorConfig.search: expected 'fas' or 'released', got {self.search!r}")
    if self.top_k < 1 or self.top_n < 1:
      raise ValueError(f"DetectorConfig: top_k and top_n must be >= 1, got {self.top_k}, {self.top_n}")


def prepare_config(config: DetectorConfig, K, image_hw) -> DetectorConfig:
  """Host side: ``config`` with ``fas.window`` sized for ``K`` when
  ``config.window_min_depth > 0`` (see :class:`DetectorConfig`)."""
  if config.window_min_depth <= 0:
    return config
  win = fas_lib.required_window(config.fas, np.asarray(K), image_hw, config.window_min_depth)
  return dataclasses.replace(config, fas=dataclasses.replace(config.fas, window=win))


def decode(depth, K, avh, config: DetectorConfig):
  """AVH -> the ``top_n`` candidates of ONE image.

  Args:
    depth: ``(H, W)`` metres (0 invalid); K ``(3, 3)``; avh ``(G_H, G_W, V*A)``.

  Returns: dict with ``point (N, 3)``, ``rotation (N, 3, 3)``, ``score (N,)``,
  ``mask (N,)``, ``cell (N, 2)``, ``cls (N,)`` (``N = config.top_n``).
  """
  gh, gw, c = avh.shape
  if c != config.num_views * config.num_angles:
    raise ValueError(f"decode: the AVH has {c} classes, DetectorConfig says "
                     f"{config.num_views} x {config.num_angles} = {config.num_views * config.num_angles}")
  k = min(config.top_k, c)
  n_total = gh * gw * k
  n = min(config.top_n, n_total)
  cell_z = fas_lib.cell_depths(depth, (gh, gw), config.fas.cell_depth)
  scores, classes = jax.lax.top_k(avh.astype(jnp.float32), k)  # (gh, gw, k)
  ok = (cell_z > 0)[..., None] & (scores >= config.min_score) & jnp.isfinite(scores)
  flat = jnp.where(ok, scores, -jnp.inf).reshape(-1)
  best, idx = jax.lax.top_k(flat, n)
  cell = idx // k
  gy, gx = cell // gw, cell % gw
  cls = classes.reshape(-1)[idx]
  mask = jnp.isfinite(best)
  centres = geometry.cell_centers(depth.shape, (gh, gw))
  uv = centres[gy, gx]
  point = geometry.back_project(uv, cell_z[gy, gx], K)
  rotation = geometry.class_rotations(config.num_views, config.num_angles)[cls]
  if n < config.top_n:  # pad to the static output size
    pad = config.top_n - n
    point = jnp.concatenate([point, jnp.zeros((pad, 3), point.dtype) + jnp.array([0.0, 0.0, 1.0])])
    rotation = jnp.concatenate([rotation, jnp.broadcast_to(jnp.eye(3), (pad, 3, 3))])
    best = jnp.concatenate([best, jnp.full((pad,), -jnp.inf)])
    mask = jnp.concatenate([mask, jnp.zeros((pad,), bool)])
    gy = jnp.concatenate([gy, jnp.zeros((pad,), gy.dtype)])
    gx = jnp.concatenate([gx, jnp.zeros((pad,), gx.dtype)])
    cls = jnp.concatenate([cls, jnp.zeros((pad,), cls.dtype)])
  return dict(point=point, rotation=rotation, score=jnp.where(mask, best, 0.0), mask=mask,
              cell=jnp.stack([gy, gx], -1).astype(jnp.int32), cls=cls.astype(jnp.int32))


def detect_one(depth, K, avh, config: DetectorConfig, key=None, cell_mask=None) -> grasps_lib.Grasps:
  """The whole detector for ONE image; see :func:`detect`."""
  avh = jnp.asarray(avh, jnp.float32)
  if config.source == "random" or config.tie_break > 0:
    key = jax.random.key(0) if key is None else key
    k_random, k_tie = jax.random.split(key)
    if config.source == "random":
      avh = jax.random.uniform(k_random, avh.shape)
    elif config.tie_break > 0:
      avh = avh + config.tie_break * jax.random.uniform(k_tie, avh.shape)
  if config.planar_cone_deg > 0:  # static: the mask is a constant of the compiled detector
    keep = planar_view_mask(config.num_views, config.num_angles, config.planar_cone_deg)
    avh = jnp.where(jnp.asarray(keep), avh, -jnp.inf)
  if cell_mask is not None:  # e.g. the ground-truth workspace mask (graspjax.inference.FrameConfig)
    avh = jnp.where(jnp.asarray(cell_mask, bool)[..., None], avh, -jnp.inf)
  cand = decode(depth, K, avh, config)
  if config.search == "released":
    res = released_lib.released_search(depth, K, cand["point"], cand["rotation"], config.released,
                                       cand["mask"], cand["score"])
    height, grasp_depth = config.released.height, config.released.grasp_depth
  else:
    res = fas_lib.fas(depth, K, cand["point"], cand["rotation"], config.fas, cand["mask"], cand["score"])
    height, grasp_depth = config.fas.height, config.fas.grasp_depth
  n = config.top_n
  g = grasps_lib.Grasps(
    score=res.score, width=res.width, height=jnp.full((n,), height, jnp.float32),
    depth=jnp.full((n,), grasp_depth, jnp.float32), rotation=res.rotation,
    translation=res.translation, object_id=jnp.full((n,), -1, jnp.int32), mask=res.valid,
  )
  if config.nms:
    g = grasps_lib.nms(g, config.nms_translation, math.radians(config.nms_rotation_deg),
                       config.nms_symmetric)
  return g.sort_by_score()


@functools.partial(jax.jit, static_argnames=("config",))
def detect(depth, K, avh, config: DetectorConfig, key=None, cell_mask=None) -> grasps_lib.Grasps:
  """Grasps of a batch of images.

  Args:
    depth: ``(B, H, W)`` metres, 0 = invalid (the network image's depth).
    K: ``(B, 3, 3)`` intrinsics of that image.
    avh: ``(B, G_H, G_W, V*A)`` confidences (ignored for ``source='random'``).
    config: static :class:`DetectorConfig` (use :func:`prepare_config` on the host
      first when ``window_min_depth`` is set).
    key: PRNG key (random source and tie-breaking), split per image; or a ``(B,)``
      array of per-image keys (results then do not depend on how images are batched).
    cell_mask: optional bool ``(B, G_H, G_W)``: candidates only at True cells (applied
      after the random source's draw and the tie-break noise, so it removes candidates
      without changing the others).

  Returns: :class:`graspjax.grasps.Grasps` with ``(B, top_n)`` leaves (valid rows first,
  by score descending; NMS survivors only).
  """
  b = depth.shape[0]
  key = jax.random.key(0) if key is None else key
  keys = jax.random.split(key, b) if key.ndim == 0 else key
  if cell_mask is None:
    return jax.vmap(lambda d, k, a, r: detect_one(d, k, a, config, r))(
      jnp.asarray(depth, jnp.float32), jnp.asarray(K, jnp.float32), avh, keys)
  return jax.vmap(lambda d, k, a, r, m: detect_one(d, k, a, config, r, m))(
    jnp.asarray(depth, jnp.float32), jnp.asarray(K, jnp.float32), avh, keys, jnp.asarray(cell_mask, bool))


def to_arrays(g: grasps_lib.Grasps) -> list[np.ndarray]:
  """Host side: one GraspNet float32 ``(M_b, 17)`` array per image of a batched result."""
  g = jax.device_get(g)
  b = np.asarray(g.mask).shape[0]
  return [jax.tree.map(lambda x: x[i], g).to_array() for i in range(b)]
