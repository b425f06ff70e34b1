"""A dump that reads a frame store (``graspjax dump --store``): the same files as one that
decodes the PNGs, without them; a store of another camera, dataset or size is refused in
one line; the view survives pickling (an engine's workers get it)."""

from __future__ import annotations

import json
import pickle
import shutil

import numpy as np
import pytest

from graspjax import cli, grasps, inference
from graspjax.data import store as S
from graspjax.data.graspnet import GraspNetDataset

FRAMES = (0, 1, 2, 3)


@pytest.fixture(scope="module")
def scene_store(tiny_dataset, tmp_path_factory):
  out = tmp_path_factory.mktemp("dump_store") / "test_seen_kinect"
  S.build_store(tiny_dataset, "kinect", "test_seen", out, frames=FRAMES)
  return out


def _files(root):
  return {p.relative_to(root): grasps.read_dump(p) for p in sorted(root.rglob("*.npy"))}


def test_the_view_gives_the_png_readers_arrays_bit_for_bit(tiny_dataset, scene_store):
  ds, view = GraspNetDataset(tiny_dataset, "kinect"), S.StoreView(tiny_dataset, scene_store, "kinect")
  again = pickle.loads(pickle.dumps(view))
  for v in (view, again):
    for f in FRAMES:
      assert v.holds(100, f)
      for got, want in zip(inference.read_frame(v, 100, f), inference.read_frame(ds, 100, f)):
        assert got.dtype == want.dtype
        np.testing.assert_array_equal(got, want)
  assert not view.holds(100, 4)  # not in the store: read from its PNGs
  np.testing.assert_array_equal(view.depth(100, 4), ds.depth(100, 4))


def test_a_dump_from_the_store_writes_the_same_files_without_the_pngs(tiny_dataset, scene_store,
                                                                      tmp_path, capsys):
  common = ["dump", "--camera", "kinect", "--scenes", "100", "--source", "random",
            "--frames", str(len(FRAMES)), "--image-wh", "64,32", "--quiet"]
  assert cli.main([*common, "--dataset", str(tiny_dataset), "--out", str(tmp_path / "png")]) == 0
  # a copy of the dataset whose frames' PNGs are gone: the store must supply them
  copy = tmp_path / "ds"
  shutil.copytree(tiny_dataset, copy, ignore=shutil.ignore_patterns("rgb", "depth", "collision_label"))
  assert cli.main([*common, "--dataset", str(copy), "--store", str(scene_store),
                   "--out", str(tmp_path / "store")]) == 0
  png, stored = _files(tmp_path / "png"), _files(tmp_path / "store")
  assert len(png) == len(FRAMES) and png.keys() == stored.keys()
  for k in png:
    np.testing.assert_array_equal(png[k], stored[k])
  record = json.loads((tmp_path / "store" / "dump_config.json").read_text())
  assert record["store"] == str(scene_store.resolve())
  # without the store, the copy's frames are missing and the dump says so
  capsys.readouterr()
  assert cli.main([*common, "--dataset", str(copy), "--out", str(tmp_path / "none")]) != 0
  assert "4 requested frame(s) cannot be read" in capsys.readouterr().err


def test_a_store_of_another_camera_dataset_or_size_is_refused(tiny_dataset, scene_store, tmp_path,
                                                             capsys):
  with pytest.raises(S.StoreError, match="camera kinect, not realsense"):
    S.StoreView(tiny_dataset, scene_store, "realsense")
  other = tmp_path / "other"
  shutil.copytree(tiny_dataset, other, ignore=shutil.ignore_patterns("scenes", "grasp_label",
                                                                   "collision_label", "models"))
  (other / "scenes").mkdir()
  info = json.loads((other / "dataset.json").read_text())
  (other / "dataset.json").write_text(json.dumps({**info, "seed": 12345}))
  with pytest.raises(S.StoreError, match="built from another dataset"):
    S.StoreView(other, scene_store, "kinect")
  small = tmp_path / "small"
  S.build_store(tiny_dataset, "kinect", "test_seen", small, frames=(0,), frame_wh=(80, 45))
  assert cli.main(["dump", "--dataset", str(tiny_dataset), "--camera", "kinect", "--scenes", "100",
                   "--source", "random", "--frames", "1", "--store", str(small),
                   "--out", str(tmp_path / "d")]) != 0
  err = capsys.readouterr().err
  assert "--frame-wh 80,45" in err and len(err.strip().splitlines()) == 1
