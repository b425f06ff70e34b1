"""Does this code still write an existing synthetic dataset, byte for byte?

Regenerates chosen steps of a dataset made by ``graspjax make-dataset`` (its config and
seed from ``DIR/dataset.json``) into a temporary folder with the code checked out now,
and compares every file they write with the dataset's own:

* ``layout``: per scene, the layout record, ``object_id_list.txt``, ``rs_wrt_kn.npy``
  and each camera's ``camK.npy`` / ``camera_poses.npy`` / ``cam0_wrt_table.npy``;
* ``render``: the chosen frames of each camera (rgb, depth, depth_clean, label PNGs,
  meta .mat, annotation XML);
* ``collision``: ``collision_labels.npz`` (reads the dataset's own grasp labels);
* ``object``: model files and grasp labels of the chosen objects (the slow step).

Use it after changing the generator, to show a refactor left the data alone:

  python -m data_tools.check_reproducible data/synthetic_small --steps layout,collision --scenes 100,130

Exit status 0 when every compared file is identical, 1 when one differs, 2 on bad input.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

from data_tools import make_dataset as md
from data_tools.presets import DatasetConfig
from graspjax import config as config_lib

STEPS = ("layout", "render", "collision", "object")


def load_dataset_config(root: Path) -> tuple[DatasetConfig, int]:
  """(config, seed) a dataset was made with, from ``root/dataset.json``."""
  path = root / "dataset.json"
  if not path.is_file():
    raise FileNotFoundError(f"{path}: missing (is {root} a dataset written by graspjax make-dataset?)")
  info = json.loads(path.read_text())
  if "config" not in info or "seed" not in info:
    raise ValueError(f"{path}: expected the fields 'config' and 'seed'")
  return config_lib.from_dict(DatasetConfig, info["config"]), int(info["seed"])


def _layout_files(cfg: DatasetConfig, scene_id: int) -> list[str]:
  d = f"scenes/scene_{scene_id:04d}"
  files = [f"{md.MARKERS}/scene_{scene_id:04d}_layout.npz", f"{d}/object_id_list.txt",
           f"{d}/rs_wrt_kn.npy"]
  for cam in cfg.cameras:
    files += [f"{d}/{cam}/{n}" for n in ("camK.npy", "camera_poses.npy", "cam0_wrt_table.npy")]
  return files


def _render_files(cfg: DatasetConfig, scene_id: int, frame: int) -> list[str]:
  d = f"scenes/scene_{scene_id:04d}"
  stem = f"{frame:04d}"
  return [f"{d}/{cam}/{sub}/{stem}.{ext}" for cam in cfg.cameras
          for sub, ext in (("rgb", "png"), ("depth", "png"), ("depth_clean", "png"),
                           ("label", "png"), ("meta", "mat"), ("annotations", "xml"))]


def check(root, steps=("layout",), scenes=None, frames=(0,), objects=(), log=print) -> dict:
  """Regenerate ``steps`` of the dataset at ``root`` and compare; returns
  ``{"compared": n, "different": [relative paths], "missing": [...], "seconds": s}``.

  Args:
    root: dataset folder.
    steps: any of :data:`STEPS`.
    scenes: scene ids for layout/render/collision (default: every scene of the config).
    frames: frame ids for ``render``.
    objects: model ids for ``object``.
    log: called with one line per compared step.
  """
  root = Path(root)
  for s in steps:
    if s not in STEPS:
      raise ValueError(f"check_reproducible: unknown step {s!r}; expected some of {STEPS}")
  cfg, seed = load_dataset_config(root)
  specs = md.catalog(cfg, seed)
  pools = md.scene_pools(cfg, specs)
  scene_ids = cfg.scene_ids() if scenes is None else list(scenes)
  for sid in scene_ids:
    if sid not in pools:
      raise ValueError(f"{root / 'dataset.json'}: scene {sid} is not in this dataset "
                       f"(scenes {cfg.scene_ids()})")
  by_id = {s.id: s for s in specs}
  if "object" in steps and not objects:
    raise ValueError("check_reproducible: --steps object needs the model ids to rebuild (--objects 0,1)")
  for oid in objects:
    if oid not in by_id:
      raise ValueError(f"{root / 'dataset.json'}: object {oid} is not in this dataset's catalogue")
  if "collision" in steps and not (root / "grasp_label").is_dir():
    raise FileNotFoundError(f"{root / 'grasp_label'}: missing (the collision step reads the "
                            "dataset's grasp labels)")
  result = {"compared": 0, "different": [], "missing": []}
  t0 = time.time()

  def compare(out: Path, files: list[str], what: str) -> None:
    """Compare ``root / rel`` with the regenerated ``out / rel`` for every ``rel``."""
    bad = 0
    for rel in files:
      a, b = root / rel, out / rel
      if not a.is_file():
        result["missing"].append(rel)
        bad += 1
        continue
      result["compared"] += 1
      if a.read_bytes() != b.read_bytes():
        result["different"].append(rel)
        bad += 1
    log(f"{what}: {len(files) - bad}/{len(files)} files identical")

  with tempfile.TemporaryDirectory(prefix="graspjax_reproduce_") as tmp:
    out = Path(tmp)
    # later steps read the dataset's own grasp labels (not regenerated unless asked)
    (out / "grasp_label").symlink_to((root / "grasp_label").resolve(), target_is_directory=True)
    for oid in objects if "object" in steps else ():
      obj_out = out / "objects"  # its own grasp_label/, beside the linked one
      md.make_object(obj_out, cfg, seed, by_id[oid])
      files = [f"models/{oid:03d}/{n}" for n in ("nontextured.ply", "textured.obj", "textured.sdf")]
      compare(obj_out, files + [f"grasp_label/{oid:03d}_labels.npz"], f"object {oid:03d}")
    for sid in scene_ids if {"layout", "render", "collision"} & set(steps) else ():
      md.make_layout(out, cfg, seed, sid, pools[sid], specs)
      if "layout" in steps:
        compare(out, _layout_files(cfg, sid), f"scene {sid} layout")
      if "render" in steps:
        for cam in cfg.cameras:
          md.make_render(out, cfg, seed, sid, cam, specs, frames=list(frames))
        compare(out, [f for fr in frames for f in _render_files(cfg, sid, fr)],
                f"scene {sid} render, frames {list(frames)}")
      if "collision" in steps:
        md.make_collision(out, cfg, seed, sid, specs)
        compare(out, [f"collision_label/scene_{sid:04d}/collision_labels.npz"],
                f"scene {sid} collision labels")
  result["seconds"] = round(time.time() - t0, 1)
  return result


def _ids(text: str) -> list[int]:
  try:
    return [int(x) for x in text.split(",") if x.strip()]
  except ValueError:
    raise argparse.ArgumentTypeError(f"expected comma-separated integers, got {text!r}") from None


def main(argv=None) -> int:
  ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
  ap.add_argument("dataset", type=Path)
  ap.add_argument("--steps", default="layout", help=f"comma-separated, of {','.join(STEPS)} (default layout)")
  ap.add_argument("--scenes", type=_ids, default=None, help="scene ids (default: all)")
  ap.add_argument("--frames", type=_ids, default=[0], help="frames for --steps render (default 0)")
  ap.add_argument("--objects", type=_ids, default=[], help="model ids for --steps object")
  args = ap.parse_args(argv)
  steps = tuple(s.strip() for s in args.steps.split(",") if s.strip())
  try:
    res = check(args.dataset, steps, args.scenes, args.frames, args.objects)
  except (FileNotFoundError, ValueError) as e:
    print(f"error: {e}", file=sys.stderr)
    return 2
  print(json.dumps(res))
  return 0 if not res["different"] and not res["missing"] else 1


if __name__ == "__main__":
  raise SystemExit(main())
