"""Write a complete synthetic benchmark in the GraspNet-1Billion layout.

``make_dataset(out, cfg, seed)`` writes, under ``out``:

```
models/XXX/{nontextured.ply, textured.obj, textured.sdf, object.json}   (model_io)
grasp_label/XXX_labels.npz                                            (grasp_labels)
scenes/scene_XXXX/object_id_list.txt, rs_wrt_kn.npy (256, 4, 4)
  <camera>/camK.npy, camera_poses.npy (256, 4, 4), cam0_wrt_table.npy
  <camera>/rgb|depth|depth_clean|label/NNNN.png, meta/NNNN.mat, annotations/NNNN.xml
collision_label/scene_XXXX/collision_labels.npz
dataset.json                      the resolved config, seed and counts
.make_dataset/                    step markers (resume bookkeeping; not data)
```

``depth/`` is the simulated sensor (``data_tools.sensors``); ``depth_clean/`` the
noise-free render of the same camera (uint16 mm), for ablations. Everything else
follows docs/graspnet.md. Label images hold ``model id + 1`` (0 = table/background).

Resumable steps: objects (model files + grasp labels, one step per object), then per
scene: ``layout``, ``render_<camera>`` and ``collision``. A step's marker file is
written last; a rerun skips finished steps, and within a render step skips frames
whose annotation XML (the last file of a frame) exists. Every file is written to a
temporary name and moved into place with ``os.replace``.

Determinism: every random draw comes from a ``numpy`` Generator seeded by
``SeedSequence([seed, scene_id, step, ...])``; PNGs are encoded by OpenCV, .mat files
get a fixed header (scipy writes the creation date there), npz files fixed zip
timestamps; so the same seed and config give byte-identical files.
"""

from __future__ import annotations

import functools
import io
import json
import time
import zipfile
from collections.abc import Mapping
from pathlib import Path
from xml.dom import minidom
from xml.etree.ElementTree import Element, SubElement, tostring

import numpy as np

from data_tools import scenes as scenes_lib
from data_tools.presets import DatasetConfig
from graspjax import config as config_lib
from graspjax import engines
from graspjax import geometry
from graspjax.io import atomic_write_bytes

MARKERS = ".make_dataset"
SPLIT_POOL = {"train": "train", "val": "train", "test_seen": "train", "test_similar": "similar",
              "test_novel": "novel"}
_STEP_TAGS = {"layout": 1, "render": 2, "collision": 3, "grasp": 4}


# ------------------------------------------------------------------ file bytes


def npy_bytes(array: np.ndarray) -> bytes:
  buf = io.BytesIO()
  np.save(buf, np.ascontiguousarray(array))
  return buf.getvalue()


def png_bytes(image: np.ndarray) -> bytes:
  """PNG of a uint8 (H, W) / (H, W, 3 BGR) or uint16 (H, W) image (OpenCV, deterministic)."""
  import cv2

  ok, enc = cv2.imencode(".png", image)
  if not ok:
    raise RuntimeError(f"cv2.imencode failed for an image of shape {image.shape} {image.dtype}")
  return enc.tobytes()


def npz_bytes(arrays: dict, compress: bool = True) -> bytes:
  """An .npz archive of ``arrays`` (in the given order) with fixed zip timestamps."""
  buf = io.BytesIO()
  method = zipfile.ZIP_DEFLATED if compress else zipfile.ZIP_STORED
  with zipfile.ZipFile(buf, "w", compression=method) as zf:
    for name, arr in arrays.items():
      info = zipfile.ZipInfo(f"{name}.npy", date_time=(1980, 1, 1, 0, 0, 0))
      info.compress_type = method
      info.external_attr = 0o644 << 16
      zf.writestr(info, npy_bytes(np.asarray(arr)))
  return buf.getvalue()


_MAT_HEADER = b"MATLAB 5.0 MAT-file, written by graspjax make-dataset"


def mat_bytes(data: dict) -> bytes:
  """A MATLAB 5 .mat file (scipy) whose 116-byte text header has no creation date."""
  import scipy.io

  buf = io.BytesIO()
  scipy.io.savemat(buf, data, do_compression=False, oned_as="row")
  raw = bytearray(buf.getvalue())
  raw[:116] = _MAT_HEADER.ljust(116, b" ")
  return bytes(raw)


def annotation_xml(object_ids, poses_cam: np.ndarray) -> bytes:
  """GraspNet annotation XML of one frame (graspnetAPI ``xmlWriter`` layout).

  ``<scene><obj>`` per object with, in order, obj_id (0-based), obj_name, obj_path,
  pos_in_world "x y z" and ori_in_world quaternion "w x y z", both the object's pose
  in this frame's camera coordinates (8 decimals rather than the toolkit's 4, so the
  pose survives the round trip to well under 1e-6 m).
  """
  top = Element("scene")
  quats = geometry.matrix_to_quaternion(poses_cam[:, :3, :3])
  for oid, pose, q in zip(object_ids, poses_cam, quats):
    obj = SubElement(top, "obj")
    SubElement(obj, "obj_id").text = str(int(oid))
    SubElement(obj, "obj_name").text = f"{int(oid):03d}.ply"
    SubElement(obj, "obj_path").text = f"models/{int(oid):03d}/nontextured.ply"
    SubElement(obj, "pos_in_world").text = "{:.8f} {:.8f} {:.8f}".format(*pose[:3, 3])
    SubElement(obj, "ori_in_world").text = "{:.8f} {:.8f} {:.8f} {:.8f}".format(*q)
  text = minidom.parseString(tostring(top)).toprettyxml(indent="    ")
  text = "".join(s for s in text.splitlines(True) if s.strip())
  return text.encode()


# ------------------------------------------------------------------------- helpers


def _rng(seed: int, *keys: int) -> np.random.Generator:
  return np.random.default_rng(np.random.SeedSequence([int(seed), *[int(k) for k in keys]]))


def _marker(out: Path, name: str) -> Path:
  return out / MARKERS / f"{name}.done"


def _done(out: Path, name: str) -> bool:
  return _marker(out, name).exists()


def _mark(out: Path, name: str, started: float | None = None) -> None:
  """Write a step's marker; it records the step's wall and CPU seconds (bookkeeping only,
  not part of the dataset, so determinism is unaffected)."""
  info = {"step": name}
  if started is not None:
    info["wall_s"] = round(time.time() - started[0], 2)
    info["cpu_s"] = round(time.process_time() - started[1], 2)
  atomic_write_bytes(_marker(out, name), (json.dumps(info) + "\n").encode())


def _start():
  return (time.time(), time.process_time())


def step_times(out) -> dict:
  """Step name -> ``{"wall_s", "cpu_s"}`` from the markers of a dataset folder."""
  times = {}
  for m in sorted((Path(out) / MARKERS).glob("*.done")):
    try:
      info = json.loads(m.read_text())
    except ValueError:
      continue
    if "wall_s" in info:
      times[info["step"]] = {"wall_s": info["wall_s"], "cpu_s": info["cpu_s"]}
  return times


def scene_dir(out: Path, scene_id: int) -> Path:
  return Path(out) / "scenes" / f"scene_{scene_id:04d}"


def catalog(cfg: DatasetConfig, seed: int):
  """The object catalogue (``data_tools.objects.object_catalog``) of a config + seed."""
  from data_tools import objects

  return objects.object_catalog(
    cfg.num_train_objects, cfg.num_similar_objects, cfg.num_novel_objects, seed=seed
  )


def scene_pools(cfg: DatasetConfig, specs) -> dict[int, list[int]]:
  """Scene id -> model ids it may use (train objects for train / test_seen, the
  similar objects for test_similar, the novel ones for test_novel)."""
  by_split = {"train": [], "similar": [], "novel": []}
  for s in specs:
    by_split[s.split].append(s.id)
  return {sid: by_split[SPLIT_POOL[scenes_lib.split_of_scene(sid)]] for sid in cfg.scene_ids()}


@functools.cache
def _model(spec):
  """Built object (cached per process; building is deterministic)."""
  from data_tools import objects

  return objects.build_object(spec)


@functools.cache
def _stable(spec):
  """Stable resting poses of an object (cached per process; deterministic)."""
  return scenes_lib.stable_poses(_model(spec).mesh)


class _Lazy(Mapping):
  """A read-only mapping over ``keys`` whose values ``fn(key)`` are computed on access
  (a scene's pool has many objects; only the chosen few need building)."""

  def __init__(self, keys, fn):
    self._keys, self._fn = list(keys), fn

  def __getitem__(self, key):
    if key not in self._keys:
      raise KeyError(key)
    return self._fn(key)

  def __iter__(self):
    return iter(self._keys)

  def __len__(self):
    return len(self._keys)


# ------------------------------------------------------------------------- objects


def make_object(out: Path, cfg: DatasetConfig, seed: int, spec) -> dict:
  """Step ``object_XXX``: model files and grasp labels of one object. Returns counts."""
  from data_tools import grasp_labels, model_io

  out = Path(out)
  name = f"object_{spec.id:03d}"
  label_path = out / "grasp_label" / f"{spec.id:03d}_labels.npz"
  if not _done(out, name):
    t0 = _start()
    model = _model(spec)
    model_io.write_model(out / "models" / f"{spec.id:03d}", model)
    sdf = model_io.compute_sdf(model)
    labels = grasp_labels.compute_grasp_labels(
      model, num_points=cfg.grasp_points, seed=int(_rng(seed, spec.id, _STEP_TAGS["grasp"]).integers(2**31)),
      sdf=sdf, cfg=cfg.labels,
    )
    grasp_labels.write_grasp_labels(label_path, labels)
    _mark(out, name, t0)
  with np.load(label_path) as f:
    scores, coll = f["scores"], f["collision"]
    return {
      "grasp_points": int(scores.shape[0]),
      "grasps": int(scores.size),
      "force_closure_grasps": int(np.sum((scores > 0) & ~coll)),
    }


# -------------------------------------------------------------------------- scenes


def _layout_path(out: Path, scene_id: int) -> Path:
  return out / MARKERS / f"scene_{scene_id:04d}_layout.npz"


def load_layout(out: Path, scene_id: int) -> scenes_lib.Scene:
  """The :class:`~data_tools.scenes.Scene` written by the layout step."""
  with np.load(_layout_path(Path(out), scene_id)) as f:
    return scenes_lib.Scene(
      scene_id=scene_id,
      object_ids=tuple(int(x) for x in f["object_ids"]),
      object_poses=f["object_poses"],
      camera_poses={c: f[f"camera_{c}"] for c in scenes_lib.CAMERAS},
      rs_wrt_kn=f["rs_wrt_kn"],
    )


def make_layout(out: Path, cfg: DatasetConfig, seed: int, scene_id: int, pool, specs) -> None:
  """Step ``scene_XXXX_layout``: place objects, draw cameras, write the scene-level files."""
  name = f"scene_{scene_id:04d}_layout"
  if _done(out, name):
    return
  t0 = _start()
  by_id = {s.id: s for s in specs}
  meshes = _Lazy(pool, lambda i: _model(by_id[i]).mesh)
  stable = _Lazy(pool, lambda i: _stable(by_id[i]))
  scene = scenes_lib.make_scene(scene_id, list(pool), meshes, _rng(seed, scene_id, 1), cfg.scene,
                                stable=stable)
  d = scene_dir(out, scene_id)
  atomic_write_bytes(
    _layout_path(out, scene_id),
    npz_bytes({
      "object_ids": np.asarray(scene.object_ids, np.int64),
      "object_poses": scene.object_poses,
      **{f"camera_{c}": scene.camera_poses[c] for c in scenes_lib.CAMERAS},
      "rs_wrt_kn": scene.rs_wrt_kn,
    }),
  )
  atomic_write_bytes(d / "object_id_list.txt", "".join(f"{i}\n" for i in scene.object_ids).encode())
  atomic_write_bytes(d / "rs_wrt_kn.npy", npy_bytes(np.repeat(scene.rs_wrt_kn[None], cfg.scene.num_frames, 0)))
  for cam in cfg.cameras:
    from data_tools.sensors import camera_intrinsics

    K = camera_intrinsics(cam, cfg.image_wh).astype(np.float64)
    atomic_write_bytes(d / cam / "camK.npy", npy_bytes(K))
    atomic_write_bytes(d / cam / "camera_poses.npy", npy_bytes(scene.relative_camera_poses(cam)))
    atomic_write_bytes(d / cam / "cam0_wrt_table.npy", npy_bytes(scene.cam0_wrt_table(cam)))
  _mark(out, name, t0)


def make_render(out: Path, cfg: DatasetConfig, seed: int, scene_id: int, camera: str, specs,
                progress=None, frames=None) -> None:
  """Step ``scene_XXXX_render_<camera>``: the 256 frames of one camera.

  ``frames`` (a subset of frame ids) renders only those and writes no marker (tests).
  """
  from data_tools import render, sensors

  name = f"scene_{scene_id:04d}_render_{camera}"
  if _done(out, name):
    return
  t0 = _start()
  scene = load_layout(out, scene_id)
  by_id = {s.id: s for s in specs}
  models = [_model(by_id[i]) for i in scene.object_ids]
  renderer = render.SceneRenderer(
    [m.mesh for m in models], scene.object_poses, [m.color_at for m in models],
    _rng(seed, scene_id, 2), cfg.render,
  )
  cam_index = scenes_lib.CAMERAS.index(camera)
  K = sensors.camera_intrinsics(camera, cfg.image_wh).astype(np.float64)
  w, h = cfg.image_wh
  d = scene_dir(out, scene_id) / camera
  lut = np.zeros(256, np.uint8)
  lut[1 : len(scene.object_ids) + 1] = np.asarray(scene.object_ids) + 1
  cls = np.asarray(scene.object_ids, np.int32)[None] + 1
  for frame in (range(cfg.scene.num_frames) if frames is None else frames):
    stem = f"{frame:04d}"
    if (d / "annotations" / f"{stem}.xml").exists():
      if progress:
        progress(1)
      continue
    rng = _rng(seed, scene_id, 2, cam_index, frame)
    fr = renderer.render(scene.camera_poses[camera][frame], K, (h, w), camera, rng)
    depth = sensors.simulate(camera, fr, K, rng, cfg.sensors)
    poses_cam = scene.object_to_camera(camera, frame)
    atomic_write_bytes(d / "rgb" / f"{stem}.png", png_bytes(np.ascontiguousarray(fr.rgb[..., ::-1])))
    atomic_write_bytes(d / "depth" / f"{stem}.png", png_bytes(sensors.depth_to_png_mm(depth)))
    atomic_write_bytes(d / "depth_clean" / f"{stem}.png", png_bytes(sensors.depth_to_png_mm(fr.depth)))
    atomic_write_bytes(d / "label" / f"{stem}.png", png_bytes(lut[fr.label]))
    meta = {
      "poses": np.ascontiguousarray(np.transpose(poses_cam[:, :3, :4], (1, 2, 0)).astype(np.float32)),
      "cls_indexes": cls,
      "intrinsic_matrix": K,
      "factor_depth": np.array([[1000.0]]),
    }
    atomic_write_bytes(d / "meta" / f"{stem}.mat", mat_bytes(meta))
    atomic_write_bytes(d / "annotations" / f"{stem}.xml", annotation_xml(scene.object_ids, poses_cam))
    if progress:
      progress(1)
  if frames is None:
    _mark(out, name, t0)


def make_collision(out: Path, cfg: DatasetConfig, seed: int, scene_id: int, specs) -> dict:
  """Step ``scene_XXXX_collision``: collision_labels.npz of one scene. Returns counts."""
  from data_tools import collision_labels

  name = f"scene_{scene_id:04d}_collision"
  path = Path(out) / "collision_label" / f"scene_{scene_id:04d}" / "collision_labels.npz"
  scene = load_layout(out, scene_id)
  if not _done(out, name):
    t0 = _start()
    by_id = {s.id: s for s in specs}
    points, widths = [], []
    for oid in scene.object_ids:
      with np.load(Path(out) / "grasp_label" / f"{oid:03d}_labels.npz") as f:
        points.append(f["points"])
        widths.append(f["offsets"][..., 2])
    meshes = [_model(by_id[i]).mesh for i in scene.object_ids]
    labels = collision_labels.scene_collision_labels(
      points, widths, scene.object_poses, meshes, cfg.collision,
      seed=int(_rng(seed, scene_id, 3).integers(2**31)),
    )
    # uncompressed, so readers can memory-map the members
    atomic_write_bytes(path, npz_bytes({f"arr_{i}": a for i, a in enumerate(labels)}, compress=False))
    _mark(out, name, t0)
  counts = {"objects": len(scene.object_ids), "scene_grasps": 0, "scene_collision_free": 0}
  with np.load(path) as f:
    for i, oid in enumerate(scene.object_ids):
      with np.load(Path(out) / "grasp_label" / f"{oid:03d}_labels.npz") as g:
        ok = (g["scores"] > 0) & ~g["collision"] & ~f[f"arr_{i}"]
        counts["scene_grasps"] += int(g["scores"].size)
        counts["scene_collision_free"] += int(ok.sum())
  return counts


def make_scene(out, cfg: DatasetConfig, seed: int, scene_id: int, pool, specs, progress=None) -> dict:
  """All steps of one scene (layout, render per camera, collision). Returns counts."""
  out = Path(out)
  make_layout(out, cfg, seed, scene_id, pool, specs)
  for cam in cfg.cameras:
    make_render(out, cfg, seed, scene_id, cam, specs, progress=progress)
  return make_collision(out, cfg, seed, scene_id, specs)


# --------------------------------------------------------------------------- driver


def _only_more_scenes(have: dict, want: dict) -> bool:
  """Whether ``want`` is ``have`` with more scenes in some splits and nothing else changed."""
  if not isinstance(have, dict) or set(have) != set(want):
    return False
  counts = [k for k in want if k.endswith("_scenes")]
  same = all(have[k] == want[k] for k in want if k not in counts)
  return same and all(want[k] >= have[k] for k in counts) and have != want


def _check_config(out: Path, cfg: DatasetConfig, seed: int) -> None:
  path = out / "dataset.json"
  want = {"config": config_lib.to_dict(cfg), "seed": int(seed)}
  if path.exists():
    have = json.loads(path.read_text())
    try:  # a field added since (with its default) does not make an old dataset another one
      have_config = config_lib.to_dict(config_lib.from_dict(DatasetConfig, have.get("config", {})))
    except (config_lib.ConfigError, TypeError, ValueError):
      have_config = have.get("config")
    if have.get("seed") == want["seed"] and _only_more_scenes(have_config, want["config"]):
      # more scenes of a split (say validation scenes added to a preset): the scenes already
      # written are the ones a fresh run writes (each is seeded by (seed, scene id)), the
      # objects are shared; the run adds the new scenes
      atomic_write_bytes(path, (json.dumps(want, indent=1) + "\n").encode())
      return
    if have_config != want["config"] or have.get("seed") != want["seed"]:
      raise ValueError(
        f"{path}: this folder was made with a different config or seed "
        f"(preset {have.get('config', {}).get('name')!r}, seed {have.get('seed')}); "
        f"use a new --out or delete it"
      )
  else:
    atomic_write_bytes(path, (json.dumps(want, indent=1) + "\n").encode())


def _scene_job(out, cfg, seed, pools, specs, sid):
  return make_scene(out, cfg, seed, sid, pools[sid], specs)


def make_dataset(out, cfg: DatasetConfig, seed: int = 0, workers: int = 1, progress: bool = True,
                 engine=None) -> dict:
  """Write (or finish) a synthetic GraspNet-format dataset.

  Args:
    out: root folder (created).
    cfg: :class:`~data_tools.presets.DatasetConfig` (validated here).
    seed: master seed.
    workers: processes (objects and scenes run in parallel; 1 = in this process).
    progress: show tqdm bars.
    engine: where objects and scenes run instead (:func:`graspjax.engines.make_engine`:
      ``local:N``, ``ray``, ``ray:ADDRESS``, or an engine); overrides ``workers``.

  Returns: the summary written to ``dataset.json`` (config, seed, counts).
  """
  from tqdm import tqdm

  cfg.validate()
  out = Path(out)
  out.mkdir(parents=True, exist_ok=True)
  _check_config(out, cfg, seed)
  specs = catalog(cfg, seed)
  pools = scene_pools(cfg, specs)
  used = sorted({i for p in pools.values() for i in p})
  specs_used = [s for s in specs if s.id in used]
  engine = engines.make_engine(engine, workers=workers)
  obj_counts = {}
  with tqdm(total=len(specs_used), desc="objects", unit="obj", disable=not progress) as bar:
    for i, counts in engine.map(functools.partial(make_object, out, cfg, seed), specs_used):
      obj_counts[specs_used[i].id] = counts
      bar.update(1)
  scene_counts = {}
  frames = len(cfg.cameras) * cfg.scene.num_frames
  ids = cfg.scene_ids()
  with tqdm(total=len(ids) * frames, desc="scenes", unit="frame", disable=not progress) as bar:
    if engine.workers == 1:  # in this process: a bar that moves per frame
      for sid in ids:
        scene_counts[sid] = make_scene(out, cfg, seed, sid, pools[sid], specs, progress=bar.update)
    else:
      job = functools.partial(_scene_job, out, cfg, seed, pools, specs)
      for i, counts in engine.map(job, ids):
        scene_counts[ids[i]] = counts
        bar.update(frames)
  summary = {
    "config": config_lib.to_dict(cfg),
    "seed": int(seed),
    "counts": {
      "objects": len(specs_used),
      "scenes": len(ids),
      "frames": len(ids) * frames,
      "grasp_points": sum(c["grasp_points"] for c in obj_counts.values()),
      "object_grasps": sum(c["grasps"] for c in obj_counts.values()),
      "object_force_closure_grasps": sum(c["force_closure_grasps"] for c in obj_counts.values()),
      "scene_object_instances": sum(c["objects"] for c in scene_counts.values()),
      "scene_collision_free_grasps": sum(c["scene_collision_free"] for c in scene_counts.values()),
    },
    "objects": {f"{s.id:03d}": {"family": s.family, "split": s.split, "difficulty": s.difficulty}
                for s in specs_used},
    "scenes": {f"scene_{sid:04d}": {"split": scenes_lib.split_of_scene(sid),
                                    "objects": list(load_layout(out, sid).object_ids)}
               for sid in sorted(ids)},
  }
  atomic_write_bytes(out / "dataset.json", (json.dumps(summary, indent=1) + "\n").encode())
  if summary["counts"]["object_force_closure_grasps"] == 0:
    import warnings

    warnings.warn(f"{out}: no object has a single force-closure, collision-free grasp label; "
                  "the grasp labels are unusable (check data_tools.grasp_labels)", stacklevel=2)
  return summary
