"""The Python entry points: load a trained model, predict grasps for a frame, score a dump.

What ``import graspjax`` offers (re-exported lazily by ``graspjax/__init__.py``):

* :func:`load_model`: a trained run folder of any registered kind (the AVN of
  ``graspjax train``, or a comparator: ``pointnet``, ``ggcnn``, ``chu``) as a :class:`Model`;
* :func:`predict`: grasps ``(N, 17)`` for one RGB-D frame (RGB uint8, depth in metres or
  integer units with a scale, intrinsics ``K``), best first;
* :func:`evaluate`: the GraspNet AP of a dump folder on a dataset;
* ``graspjax.GraspNetDataset`` (:class:`graspjax.data.graspnet.GraspNetDataset`) and
  ``graspjax.Grasps`` (:class:`graspjax.grasps.Grasps`).

These are thin wrappers of :mod:`graspjax.inference` (what ``graspjax predict`` and
``graspjax dump`` run), :mod:`graspjax.registry` and :mod:`graspjax.evaluation.scoring`,
so a frame predicted here gets the same grasps as the command line.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from typing import Any, Callable, Iterable, Sequence

import numpy as np

from graspjax import config as config_lib
from graspjax import inference, registry
from graspjax.data import frames as frames_lib
from graspjax.data.graspnet import GraspNetDataset
from graspjax.evaluation import evaluator, scoring

KINDS = ("avn",) + tuple(registry.PREDICTORS)
"""Model kinds :func:`load_model` reads: the AVN and the registered comparators."""


def run_kind(path: str | Path) -> str:
  """The kind of the training run in ``path`` (one of :data:`KINDS`), read from its
  ``config.json``: ``kind`` ``ggcnn`` / ``chu`` (the planar comparators), a ``targets``
  section (Fang et al.'s point network), otherwise an AVN run (soft-FAS runs included).

  Raises: FileNotFoundError when ``path/config.json`` does not exist; ValueError when it
  is not a JSON object.
  """
  config = Path(path) / "config.json"
  if not config.is_file():
    raise FileNotFoundError(f"{config} does not exist: expected a `graspjax train --workdir` "
                            f"folder")
  try:
    data = json.loads(config.read_text())
  except json.JSONDecodeError as e:
    raise ValueError(f"{config}: not readable JSON ({e})") from e
  if not isinstance(data, dict):
    raise ValueError(f"{config}: expected a JSON object (a run's config), got "
                     f"{type(data).__name__}")
  if data.get("kind") in ("ggcnn", "chu"):
    return data["kind"]
  if "targets" in data:
    return "pointnet"
  return "avn"


@dataclasses.dataclass
class Model:
  """A trained model ready to predict (made by :func:`load_model`).

  Attributes:
    kind: ``avn``, ``pointnet``, ``ggcnn`` or ``chu``.
    path: the run folder.
    config: the dump settings (:class:`graspjax.inference.DumpConfig`): for ``avn`` the
      detector (decoding, FAS, NMS) and the frame handling, resolved from the run's config.
    network: for ``avn`` the :class:`graspjax.avn.trainer.InferenceModel` (its
      ``predict_avh`` gives the heatmap); for a comparator its ``predict(rgb, depth, K)``.
  """

  kind: str
  path: Path
  config: inference.DumpConfig
  network: Any

  def predict(self, rgb, depth, K, depth_scale: float | None = None) -> np.ndarray:
    """Grasps of one frame; see :func:`predict`."""
    return predict(self, rgb, depth, K, depth_scale=depth_scale)


def load_model(path: str | Path, kind: str | None = None, settings: Iterable[str] = (),
               seed: int = 0) -> Model:
  """Load the trained model of a ``graspjax train --workdir`` folder (latest checkpoint).

  Args:
    path: the run folder (``config.json`` + ``checkpoints/``), e.g. the demo's
      ``runs/demo/sweep/train/...`` folder it prints as "Trained AVN".
    kind: one of :data:`KINDS`; None reads it from the run (:func:`run_kind`).
    settings: ``KEY=VALUE`` overrides as ``graspjax predict --set`` takes them: for ``avn``
      :class:`graspjax.search.detector.DetectorConfig` fields (``top_n=500``,
      ``fas.n_min=5``) and ``frame.KEY`` fields; for a comparator its own config's
      decoding fields.
    seed: seed of tie breaks (and of the search's random choices).

  Returns: a :class:`Model`.

  Raises: FileNotFoundError for a folder without ``config.json`` or checkpoints;
  :class:`graspjax.config.ConfigError` naming a bad setting; ValueError for an unknown kind.

  Example::

    import graspjax
    model = graspjax.load_model("runs/demo/sweep/train/avn", settings=["top_n=200"])
    print(model.kind, model.config.image_wh)
  """
  path = Path(path)
  kind = run_kind(path) if kind is None else kind
  if kind not in KINDS:
    raise ValueError(f"kind {kind!r}: expected one of {KINDS}")
  settings = list(settings)
  if kind == "avn":
    network = inference.load_model(path)
    config = inference.resolve_dump_config("avn", overrides=settings, model_config=network.config,
                                           seed=seed)
    return Model(kind, path, config, network)
  config = inference.resolve_dump_config(kind, overrides=settings, seed=seed)
  return Model(kind, path, config, registry.predictor(kind, path, settings))


def depth_in_metres(depth, depth_scale: float | None = None) -> np.ndarray:
  """Depth ``(H, W)`` as float32 metres (0 = invalid).

  Integer images (uint16 millimetres from most RGB-D cameras) are divided by
  ``depth_scale`` (units per metre, default 1000); float arrays are metres unless a
  ``depth_scale`` is given. 8-bit images are refused (they cannot hold depth).
  """
  raw = np.asarray(depth)
  if raw.ndim == 3 and raw.shape[2] == 1:
    raw = raw[..., 0]
  if raw.ndim != 2:
    raise frames_lib.InputError(f"depth: expected an (H, W) array, got shape {raw.shape}")
  numeric = np.issubdtype(raw.dtype, np.integer) or np.issubdtype(raw.dtype, np.floating)
  if raw.dtype == bool or not numeric:
    raise frames_lib.InputError(f"depth: dtype {raw.dtype} is not numeric; expected uint16 "
                                f"millimetres or float metres")
  if raw.dtype in (np.uint8, np.int8):
    raise frames_lib.InputError("depth: an 8-bit array cannot hold depth; expected uint16 "
                                "millimetres or float metres")
  integer = np.issubdtype(raw.dtype, np.integer)
  scale = depth_scale if depth_scale is not None else (1000.0 if integer else 1.0)
  if not scale > 0:
    raise frames_lib.InputError(f"depth_scale: expected units per metre > 0, got {scale}")
  return (raw.astype(np.float64) / scale).astype(np.float32)


def predict(model: Model, rgb, depth, K, depth_scale: float | None = None) -> np.ndarray:
  """Grasps for one RGB-D frame: ``(N, 17)`` float32 GraspNet rows, best score first.

  Args:
    model: from :func:`load_model`.
    rgb: uint8 ``(H, W, 3)`` RGB (not BGR: ``cv2.imread(...)[..., ::-1]``).
    depth: ``(H, W)`` registered to ``rgb``: float metres, or integer units (uint16
      millimetres) divided by ``depth_scale`` (default 1000); 0 = invalid.
    K: ``(3, 3)`` intrinsics of this image size (pixels).
    depth_scale: depth units per metre (see :func:`depth_in_metres`).

  Returns: rows ``[score, width, height, depth, R (9), t (3), object_id]`` in the camera
  frame of the input image (metres; ``R``'s columns are approach, closing, height;
  object_id -1). ``graspjax.Grasps.from_array(g)`` gives the padded pytree.

  Raises: :class:`graspjax.data.frames.InputError` for inconsistent input (sizes, NaN,
  depth in the wrong unit, intrinsics of another resolution), naming the field.

  Example::

    import cv2, numpy as np, graspjax
    model = graspjax.load_model("runs/demo/sweep/train/avn")
    rgb = cv2.imread("rgb.png")[..., ::-1]
    depth = cv2.imread("depth.png", cv2.IMREAD_ANYDEPTH)      # uint16 mm
    K = np.array([[631.5, 0, 638.4], [0, 631.2, 366.5], [0, 0, 1]])
    g = graspjax.predict(model, rgb, depth, K)                # (N, 17), best first
    print(len(g), "grasps; best score", g[0, 0], "at", g[0, 13:16], "m")
  """
  rgb = np.ascontiguousarray(np.asarray(rgb))
  if rgb.dtype != np.uint8:
    raise frames_lib.InputError(f"rgb: expected a uint8 (H, W, 3) image, got {rgb.dtype}")
  K = np.asarray(K, np.float64)
  if K.shape != (3, 3):
    raise frames_lib.InputError(f"K: expected a (3, 3) intrinsics matrix, got shape {K.shape}")
  metres = frames_lib.check_frame(rgb, depth_in_metres(depth, depth_scale), K,
                                  names=("rgb", "depth", "K"), scale=depth_scale)
  if model.kind == "avn":
    return inference.predict_frame(rgb, metres, K, model.config, model.network)
  predict_fn: Callable = model.network
  return np.asarray(predict_fn(rgb, metres, K), np.float32).reshape(-1, 17)


def evaluate(dataset: str | Path | GraspNetDataset, dump: str | Path, camera: str = "realsense",
             split: str | None = "test", scenes: Sequence[int] | None = None, frames: int = 0,
             frame_stride: int = 1, settings: Iterable[str] = (), out: str | Path | None = None,
             progress: bool = False) -> dict:
  """GraspNet AP of a dump folder (``DUMP/scene_XXXX/<camera>/NNNN.npy``), as
  ``graspjax evaluate`` computes it (:func:`graspjax.evaluation.scoring.score_dump`).

  Args:
    dataset: a GraspNet-layout root (or a :class:`graspjax.data.graspnet.GraspNetDataset`).
    dump: the dump folder (``graspjax dump --out``).
    camera: ``realsense`` or ``kinect`` (ignored when ``dataset`` is a reader).
    split: ``test``, ``test_seen``, ``test_similar``, ``test_novel`` ...: every scene of it
      present on disk; ``scenes`` (scene ids) instead when given.
    frames, frame_stride: score frames ``0, S, ..., (frames - 1) * S`` (0 = all).
    settings: ``KEY=VALUE`` :class:`graspjax.evaluation.evaluator.EvalConfig` overrides.
    out: optional folder for ``res.npy`` and the JSON summaries.

  Returns: the summary: ``AP``, ``AP0.8``, ``AP0.4`` (percent), ``per_split``,
  ``per_scene``, ``per_object``, ``per_mu``, ``per_image`` ...

  Example::

    import graspjax
    summary = graspjax.evaluate("data/graspnet", "dumps/avn", camera="realsense", split="test_seen")
    print(f"AP {summary['AP']:.1f}  AP0.8 {summary['AP0.8']:.1f}  AP0.4 {summary['AP0.4']:.1f}")
  """
  ds = dataset if isinstance(dataset, GraspNetDataset) else GraspNetDataset(dataset, camera)
  if scenes is not None:
    ids = ds.scene_ids(list(scenes))
  else:
    ids = ds.scene_ids(split, missing="skip")
    if not ids:
      raise ValueError(f"{ds.root}: no scenes of split {split!r} on disk for camera {ds.camera}")
  cfg = config_lib.apply_overrides(evaluator.EvalConfig(), list(settings))
  return scoring.score_dump(ds, dump, ids, frames, frame_stride, cfg, out=out, progress=progress)
