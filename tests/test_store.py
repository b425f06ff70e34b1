"""Frame store: record round trip, resumable build, refusal of other settings, pipeline equality."""

import dataclasses
import json
import os
import shutil

import cv2
import numpy as np
import pytest
from test_pipeline import FRAMES, LABELS, config_for, mini_dataset, take  # noqa: F401 (fixture)
from test_train_common import REPO

from graspjax import cli
from graspjax.data import augment
from graspjax.data import pipeline as P
from graspjax.data import store as S
from graspjax.data.graspnet import GraspNetDataset


@pytest.fixture(scope="module")
def full_store(mini_dataset, tmp_path_factory):  # noqa: F811
  """The mini dataset's train split at the frames' own size."""
  out = tmp_path_factory.mktemp("store") / "train_kinect"
  S.build_store(mini_dataset, "kinect", "train", out)
  return out


def test_records_round_trip_and_hold_what_the_png_reader_gives(
  mini_dataset,  # noqa: F811
  full_store,
):
  arrays = {
    "a": np.arange(7, dtype=np.uint16).reshape(7, 1),
    "s": np.float64(0.25),
    "e": np.zeros((0, 3), np.float32),
    "i": np.int32(-3),
  }
  back = S.decode_record(S.encode_record(arrays))
  assert back.keys() == arrays.keys()
  for k, v in arrays.items():
    assert back[k].dtype == np.asarray(v).dtype and back[k].shape == np.asarray(v).shape
    np.testing.assert_array_equal(back[k], v)
  with pytest.raises(S.StoreError, match="not a graspjax frame record"):
    S.decode_record(b"PNG\0" + bytes(60), "x")

  ds = GraspNetDataset(mini_dataset, "kinect")
  fs = S.FrameStore(full_store)
  assert len(fs) == 8 and fs.pairs() == [(s, f) for s in (0, 1) for f in FRAMES]
  assert fs.settings["source_wh"] == fs.settings["stored_wh"] == [160, 90]
  for scene in (0, 1):
    for f in FRAMES:
      rec = fs.frame(scene, f)
      assert rec.keys() == S.FIELDS.keys()
      np.testing.assert_array_equal(rec["rgb"], ds.rgb(scene, f))
      np.testing.assert_array_equal(rec["depth"], ds.depth_raw(scene, f))
      metres = rec["depth"].astype(np.float32) / np.float32(rec["depth_factor"])
      np.testing.assert_array_equal(metres, ds.depth(scene, f))
      np.testing.assert_array_equal(rec["K"], ds.camK(scene))
      np.testing.assert_array_equal(rec["camera_pose"], ds.camera_poses(scene)[f])
      assert int(rec["scene"]) == scene and int(rec["frame"]) == f
      assert rec["rgb"].dtype == np.uint8 and rec["depth"].dtype == np.uint16
  with pytest.raises(S.StoreError, match="no frame 9 of scene 0"):
    fs.frame(0, 9)


def test_reduced_store_holds_the_resized_frame_and_its_K(mini_dataset, tmp_path):  # noqa: F811
  out = S.build_store(
    mini_dataset, "kinect", "train", tmp_path / "st", frames=(1, 2), frame_wh=(144, 81)
  )
  assert out["stored_wh"] == [144, 81] and out["records"] == 4
  ds, fs = GraspNetDataset(mini_dataset, "kinect"), S.FrameStore(tmp_path / "st")
  rec = fs.frame(1, 2)
  np.testing.assert_array_equal(
    rec["rgb"], cv2.resize(ds.rgb(1, 2), (144, 81), interpolation=cv2.INTER_AREA)
  )
  assert rec["depth"].shape == (81, 144)
  np.testing.assert_array_equal(
    rec["K"], augment.crop_resize_intrinsics_numpy(ds.camK(1), (0, 0, 160, 90), (144, 81))
  )
  # the pipeline trains from it when the config asks for those frames at a size it can give
  cfg = config_for(mini_dataset, store=str(tmp_path / "st"), frames=(1, 2))
  batch = next(P.make_train_iterator(cfg, LABELS, mesh=None))
  assert batch["rgb"].shape == (4, 48, 64, 3) and set(batch["frame"].tolist()) <= {1, 2}


def test_an_interrupted_build_resumes_without_rewriting_complete_shards(
  mini_dataset,  # noqa: F811
  tmp_path,
  monkeypatch,
):
  out = tmp_path / "st"
  real = S.frame_arrays
  calls = []

  def failing(dataset, scene, frame, *a, **kw):
    calls.append((scene, frame))
    if scene == 1 and frame == 2:
      raise KeyboardInterrupt  # the build is killed in scene 1
    return real(dataset, scene, frame, *a, **kw)

  monkeypatch.setattr(S, "frame_arrays", failing)
  with pytest.raises(KeyboardInterrupt):
    S.build_store(mini_dataset, "kinect", "train", out)
  shard0, shard1 = S.shard_path(out, 0), S.shard_path(out, 1)
  assert shard0.is_file() and not shard1.exists() and not (out / S.SETTINGS_NAME).exists()
  assert not [p for p in shard1.parent.iterdir() if p.name.endswith(".tmp")]  # no half shard left
  with pytest.raises(S.StoreError, match="build was interrupted.*rerun"):
    S.read_settings(out)
  mtime = shard0.stat().st_mtime_ns
  calls.clear()
  monkeypatch.setattr(S, "frame_arrays", real)
  counted = []
  monkeypatch.setattr(S, "frame_arrays", lambda *a, **kw: counted.append(a[1:3]) or real(*a, **kw))
  done = S.build_store(mini_dataset, "kinect", "train", out)
  assert done["written"] == 1 and done["skipped"] == 1
  assert counted == [(1, f) for f in FRAMES]  # scene 0 was not decoded again
  assert shard0.stat().st_mtime_ns == mtime
  fs = S.FrameStore(out)
  assert len(fs) == 8
  np.testing.assert_array_equal(
    fs.frame(1, 3)["rgb"], GraspNetDataset(mini_dataset, "kinect").rgb(1, 3)
  )
  assert S.build_store(mini_dataset, "kinect", "train", out)["written"] == 0
  with pytest.raises(S.StoreError, match=r"frame_wh null, but this build asks for \[80, 45\]"):
    S.build_store(mini_dataset, "kinect", "train", out, frame_wh=(80, 45))


def test_the_pipeline_reading_a_store_gives_the_png_batches(mini_dataset, full_store):  # noqa: F811
  for kw in ({}, {"labels": "host"}, {"frame": "crop", "colour_jitter": 0.0}):
    png = config_for(mini_dataset, **kw)
    stored = dataclasses.replace(png, store=str(full_store))
    for x, y in zip(
      take(P.make_train_iterator(png, LABELS, mesh=None), 3),
      take(P.make_train_iterator(stored, LABELS, mesh=None), 3),
    ):
      assert x.keys() == y.keys()
      for k in x:
        np.testing.assert_array_equal(x[k], y[k], err_msg=k)
  cfg = config_for(mini_dataset, batch_size=3)
  a = list(P.make_eval_iterator(cfg, "train", LABELS, mesh=None))
  b = list(
    P.make_eval_iterator(
      dataclasses.replace(cfg, store=str(full_store)), "train", LABELS, mesh=None
    )
  )
  assert len(a) == len(b) == 3
  for x, y in zip(a, b):
    for k in x:
      np.testing.assert_array_equal(x[k], y[k], err_msg=k)


def test_a_store_of_other_settings_is_refused_in_one_line(
  mini_dataset,  # noqa: F811
  full_store,
  tmp_path,
):
  cfg = config_for(mini_dataset, store=str(full_store))
  settings = S.read_settings(full_store)
  P.check_store(cfg, settings)  # its own settings pass
  cases = [
    ({"camera": "realsense"}, {}, r"camera is 'realsense' but PipelineConfig.camera is 'kinect'"),
    ({"split": "test_seen"}, {}, r"split is 'test_seen' but PipelineConfig.split is 'train'"),
    ({"dataset_digest": "0123"}, {}, r"digest '0123' but PipelineConfig.dataset .* has digest"),
    (
      {"frames": [0, 1]},
      {},
      r"holds frames \[0, 1\] of each scene but PipelineConfig.frames is \(\)",
    ),
    ({"frames": [0, 1]}, {"frames": (1, 2)}, r"asks also for \[2\]"),
    (
      {"stored_wh": [80, 45]},
      {},
      (
        r"stored at 80x45 .* crop of scale 0.6 has 48x27 pixels, fewer "
        r"than PipelineConfig.image_wh 64x48"
      ),
    ),
  ]
  for change, config_change, message in cases:
    with pytest.raises(S.StoreError, match=message) as err:
      P.check_store(dataclasses.replace(cfg, **config_change), {**settings, **change})
    assert "\n" not in str(err.value)
  # through the iterator: a store.json of another camera
  other = tmp_path / "other"
  shutil.copytree(full_store, other)
  (other / S.SETTINGS_NAME).write_text(json.dumps({**settings, "camera": "realsense"}))
  with pytest.raises(S.StoreError, match="camera is 'realsense'"):
    P.make_train_iterator(dataclasses.replace(cfg, store=str(other)), LABELS, mesh=None)
  with pytest.raises(S.StoreError, match="not a frame store"):
    P.make_train_iterator(dataclasses.replace(cfg, store=str(tmp_path)), LABELS, mesh=None)


def test_store_build_command_and_worker_default(mini_dataset, tmp_path, capsys):  # noqa: F811
  out = tmp_path / "cli"
  assert (
    cli.main(
      [
        "store",
        "build",
        "--dataset",
        str(mini_dataset),
        "--camera",
        "kinect",
        "--split",
        "train",
        "--out",
        str(out),
        "--frames",
        "2",
        "--quiet",
      ]
    )
    == 0
  )
  line = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
  assert line["records"] == 4 and line["scenes"] == 2 and line["shards_written"] == 2
  assert S.read_settings(out)["frames"] == [0, 1]
  assert (
    cli.main(
      [
        "store",
        "build",
        "--dataset",
        str(mini_dataset),
        "--camera",
        "kinect",
        "--split",
        "train",
        "--out",
        str(out),
        "--frame-wh",
        "64",
      ]
    )
    == 2
  )
  assert "--frame-wh '64'" in capsys.readouterr().err
  assert P.resolve_num_workers(P.PipelineConfig()) == len(os.sched_getaffinity(0))
  assert P.resolve_num_workers(P.PipelineConfig(num_workers=0)) == 0


def test_training_from_a_store_with_device_augmentation_takes_the_host_steps(
  mini_dataset,  # noqa: F811
  full_store,
  tmp_path,
):
  """The AVN's train step on device-augmented store batches against the PNG path's
  host-augmented ones: the same crops and jitter are drawn and the images agree within 2
  levels, so the first loss (same parameters) agrees to 1e-3 and the next ones, after
  updates from slightly different images, to 1e-2."""
  from graspjax import config as config_lib, registry
  from graspjax.avn import trainer

  common = ["source=pipeline", f"data.dataset={mini_dataset}", "data.camera=kinect",
            "data.num_workers=0", "data.image_wh=[64,32]", "labels.grid=[8,16]",
            "labels.friction_threshold=0.6", "data.batch_size=4", "mesh_shape=[1]", "steps=3",
            "log_every=1", "checkpoint_every=3", "eval_every=0", "eval_split=", "progress=false",
            "model.width=8", "model.decoder_widths=[16,8]", "optim.warmup_steps=0",
            "data.crop_scale=[0.6,1.0]", "data.colour_jitter=0.2", "data.seed=3"]
  tiny = str(REPO / "experiments" / "configs" / "train_tiny.py")
  runs = {}
  for name, extra in (("host", []), ("device", [f"data.store={full_store}", "data.augment=device"])):
    cfg = config_lib.load_config(tiny, common + extra)
    registry.train(cfg, tmp_path / name)
    lines = [json.loads(l) for l in (tmp_path / name / "metrics.jsonl").read_text().splitlines()]
    runs[name] = [l["loss"] for l in lines if l["kind"] == "train"]
    assert trainer.restore_for_inference(tmp_path / name).config.data.augment == name
  assert len(runs["host"]) == len(runs["device"]) == 3
  np.testing.assert_allclose(runs["device"][0], runs["host"][0], rtol=1e-3)
  np.testing.assert_allclose(runs["device"], runs["host"], rtol=1e-2)
