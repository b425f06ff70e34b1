"""Argument helpers the command modules share (not a command: the name starts with ``_``)."""

from __future__ import annotations


def parse_scene_ids(text: str) -> list[int]:
  """'100,101,105-107' -> [100, 101, 105, 106, 107]."""
  out = []
  for part in text.split(","):
    part = part.strip()
    if not part:
      continue
    lo, sep, hi = part.partition("-")
    try:
      out.extend(range(int(lo), int(hi) + 1) if sep else [int(lo)])
    except ValueError:
      raise ValueError(f"--scenes: {part!r} is not an id or a range like 100-129") from None
  return out


def add_scene_args(p, split_help: str = "test | test_seen | test_similar | test_novel | seen | ... | train") -> None:
  """``--split S | --scenes IDS`` (one of them required) and ``--allow-partial-split``."""
  which = p.add_mutually_exclusive_group(required=True)
  which.add_argument("--split", help=split_help)
  which.add_argument("--scenes", help="scene ids, e.g. '100,101' or '100-129'")
  p.add_argument("--allow-partial-split", action="store_true",
                 help="accept a --split of which the dataset holds only some scenes")


def add_frame_args(p, what: str = "dump") -> None:
  """``--frames N`` and ``--frame-stride S``."""
  p.add_argument("--frames", type=int, default=0,
                 help=f"{what} only N frames of each scene: 0, S, ..., (N-1)*S for --frame-stride S "
                 "(0: all)")
  p.add_argument("--frame-stride", type=int, default=1,
                 help="spacing S of the --frames subset (e.g. --frames 16 --frame-stride 16 spreads "
                 "16 frames over all 256 camera poses; default 1)")


def add_set_arg(p, help_text: str) -> None:
  p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                 help=help_text)


def expected_scenes(dataset, split: str) -> list[int]:
  """The scenes of ``split`` the dataset should hold: those its ``dataset.json`` lists (a
  synthetic benchmark) or GraspNet-1Billion's split ranges."""
  import json  # noqa: PLC0415

  from graspjax.data.graspnet import _resolve_split  # noqa: PLC0415

  wanted = list(_resolve_split(split))
  meta = dataset.root / "dataset.json"
  if meta.is_file():
    listed = json.loads(meta.read_text()).get("scenes")
    if listed:
      have = {int(k.rpartition("_")[2]) for k in listed}
      return [s for s in wanted if s in have]
  return wanted


def select_scenes(dataset, split: str | None, scenes: str | None, allow_partial: bool = False) -> list[int]:
  """Scene ids of ``--split`` or ``--scenes`` (all must exist). A split of which the
  dataset holds only some of the scenes it should (:func:`expected_scenes`) is refused
  unless ``allow_partial``, naming the missing ones."""
  if not split:
    return dataset.scene_ids(parse_scene_ids(scenes))
  ids = dataset.scene_ids(split, missing="skip")
  if not ids:
    raise ValueError(f"{dataset.root}: no scenes of {split} on disk for camera {dataset.camera}")
  missing = [s for s in expected_scenes(dataset, split) if s not in ids]
  if missing and not allow_partial:
    shown = ", ".join(f"scene_{s:04d}" for s in missing[:5]) + (" ..." if len(missing) > 5 else "")
    raise ValueError(f"{dataset.root}: --split {split} is incomplete: {len(missing)} of its "
                     f"{len(missing) + len(ids)} scenes are missing for camera {dataset.camera} "
                     f"({shown}); pass --allow-partial-split to use the {len(ids)} present")
  return ids


def check_frame_args(frames: int, stride: int) -> None:
  if frames < 0:
    raise ValueError(f"--frames: expected >= 0, got {frames}")
  if stride < 1:
    raise ValueError(f"--frame-stride: expected >= 1, got {stride}")


def default_camera(root, camera: str | None) -> str:
  """``camera``, or the first of kinect / realsense that ``root/scenes/*/`` holds."""
  from pathlib import Path  # noqa: PLC0415

  if camera:
    return camera
  scenes = Path(root) / "scenes"
  if not scenes.is_dir():
    raise ValueError(f"{scenes}: directory does not exist (expected a GraspNet-layout dataset root)")
  for name in ("kinect", "realsense"):
    if any((d / name).is_dir() for d in scenes.glob("scene_*")):
      return name
  raise ValueError(f"{scenes}: no scene has a kinect/ or realsense/ folder")


def check_positive(value: int, flag: str) -> None:
  """Refuse a count flag below 1, naming it."""
  if value < 1:
    raise ValueError(f"{flag}: expected an integer >= 1, got {value}")


TRAIN_BYTES_PER_PIXEL = 1000
"""A rough lower bound on the memory one training sample takes per input pixel (float32
activations kept for the backward pass of a ResNet encoder and the AVN decoder, inputs,
labels): 384 x 288 -> about 0.11 GB. Only a batch well past the machine is refused."""


def training_frames(data) -> tuple[int, int]:
  """``(frames, scenes)`` a pipeline config trains on: the frames on disk of the scenes of
  ``data.split`` (or ``data.scenes``), restricted to ``data.frames`` (a tuple of ids, or a
  count spread by ``data.frame_stride``)."""
  from graspjax.data.graspnet import GraspNetDataset, frame_subset

  ds = GraspNetDataset(data.dataset, data.camera)
  scenes = ds.scene_ids(list(getattr(data, "scenes", ()) or ()) or data.split, missing="skip")
  wanted = getattr(data, "frames", ())
  total = 0
  for s in scenes:
    ids = ds.frame_ids(s)
    if isinstance(wanted, int):
      ids = frame_subset(ids, wanted, getattr(data, "frame_stride", 1))
    elif wanted:
      ids = sorted(set(ids) & {int(f) for f in wanted})
    total += len(ids)
  return total, len(scenes)


def available_memory() -> tuple[int, str]:
  """``(bytes, what)``: the memory a training step can use, the accelerators' together
  (``memory_stats()['bytes_limit']``) or, on the CPU backend, the machine's RAM."""
  import os

  import jax

  devices = jax.local_devices()
  if devices and devices[0].platform != "cpu":
    limits = [(d.memory_stats() or {}).get("bytes_limit", 0) for d in devices]
    if all(limits):
      return int(sum(limits)), f"the {len(devices)} {devices[0].device_kind} device(s)' memory"
  return os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES"), "this machine's memory"


def check_training_data(cfg) -> None:
  """Refuse a training config whose batch cannot be filled or cannot fit.

  For a config with a ``data`` section read from a dataset (``source`` 'pipeline'): the
  global ``data.batch_size`` must not exceed the frames it trains on
  (:func:`training_frames`), and ``batch_size x W x H x`` :data:`TRAIN_BYTES_PER_PIXEL`
  must fit :func:`available_memory`.

  Raises: :class:`graspjax.config.ConfigError` naming the field, the frame count or the
  estimate.
  """
  from graspjax.config import ConfigError

  data = getattr(cfg, "data", None)
  if data is None or getattr(cfg, "source", "pipeline") != "pipeline":
    return
  batch = getattr(data, "batch_size", 0)
  if not batch or not getattr(data, "dataset", ""):
    return
  from pathlib import Path

  if (Path(data.dataset) / "scenes").is_dir():  # else the trainer names the missing dataset
    frames, scenes = training_frames(data)
    if scenes and batch > frames:
      raise ConfigError(f"data.batch_size {batch} is larger than the {frames} frame(s) of split "
                        f"{data.split!r} in {data.dataset} (camera {data.camera}, {scenes} "
                        f"scene(s)): set data.batch_size to at most {frames}")
  w, h = (int(x) for x in getattr(data, "image_wh", (384, 288)))
  estimate = batch * w * h * TRAIN_BYTES_PER_PIXEL
  limit, what = available_memory()
  if estimate > limit:
    most = max(limit // (w * h * TRAIN_BYTES_PER_PIXEL), 1)
    raise ConfigError(f"data.batch_size {batch} at {w}x{h} needs roughly "
                      f"{estimate / 2**30:.0f} GiB (a rough lower bound), more than {what} "
                      f"({limit / 2**30:.0f} GiB): lower "
                      f"data.batch_size (at most about {most})")


def sim_config(friction: float, overrides=()):
  """The simulator's :class:`graspjax.sim.scene.SimConfig` of ``--friction`` and ``--set``
  overrides (the same for simulate, simulate-ceiling and simulate-protocol); a friction that
  is not positive is refused naming the flag."""
  from graspjax import config as config_lib
  from graspjax.sim import scene as scene_lib

  if not friction > 0:
    raise ValueError(f"--friction: expected > 0, got {friction}")
  return config_lib.apply_overrides(scene_lib.SimConfig(friction=friction), list(overrides))
