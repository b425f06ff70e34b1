"""The dump's parallel parts change no result: reader threads, frames split over devices,
background writes and scenes spread over processes (``--engine local:N``)."""

from __future__ import annotations

import json
import types

import jax
import numpy as np
import pytest

from graspjax import cli, grasps, inference
from graspjax.avn import network as avn
from graspjax.avn import trainer as avn_trainer
from graspjax.data import frames as frames_lib

SMALL = ["top_n=32", "fas.window=32", "fas.max_points=512"]


def _dumped(out):
  """``{scene_XXXX/<camera>/NNNN.npy: grasps}`` of a dump folder."""
  return {str(p.relative_to(out)): grasps.read_dump(p) for p in sorted(out.rglob("*.npy"))}


def _untrained_avn():
  """A tiny AVN (64x32 input, 3 views x 2 angles) with fresh weights: its AVH is as good
  as a trained one's for checking that batching does not change the dump."""
  from test_train_common import tiny_config

  config = tiny_config()
  w, h = config.data.image_wh
  return avn_trainer.InferenceModel(config, avn.init(jax.random.key(0), config.model, (h, w)))


def test_readers_and_devices_do_not_change_the_random_dump(tiny_dataset, tmp_path):
  """readers=1 on one device against readers=3 over 4 of the 8 fake CPU devices (batch 2,
  rounded up to 4): the random source has no network, so the files are equal bit for bit."""
  config = inference.resolve_dump_config("random", "realsense", SMALL, image_wh=(128, 96),
                                         frames=3, batch_size=2)
  runs = {}
  for name, readers, devices in (("one", 1, 1), ("four", 3, 4)):
    inference.dump(tiny_dataset, [0, 100], tmp_path / name, config, progress=False, log=None,
                   readers=readers, devices=devices)
    runs[name] = _dumped(tmp_path / name)
  assert len(runs["one"]) == 6 and runs["one"].keys() == runs["four"].keys()
  for key, ref in runs["one"].items():
    np.testing.assert_array_equal(runs["four"][key], ref, err_msg=key)


@pytest.mark.slow
def test_readers_and_devices_do_not_change_the_avn_dump(tiny_dataset, tmp_path):
  """readers=1 on one device against readers=3 with each batch split over 4 of the 8 fake
  CPU devices: the frames' order, keys and padding are the same, so only the network's
  float rounding may differ (each device runs the convolutions on a batch of 1 instead of
  4, ~1e-7 relative, see :func:`graspjax.inference.avn_detect`): grasps agree to rtol 1e-4,
  atol 1e-5 (the bound the AVN's batched-against-single-frame test uses)."""
  model = _untrained_avn()
  config = inference.resolve_dump_config("avn", "realsense", SMALL, model_config=model.config,
                                         frames=5, batch_size=4)
  runs = {}
  for name, readers, devices in (("one", 1, 1), ("four", 3, 4)):
    out = tmp_path / name
    inference.dump(tiny_dataset, [100], out, config, model=model, progress=False, log=None,
                   readers=readers, devices=devices)
    runs[name] = _dumped(out)
  assert len(runs["one"]) == 5 and runs["one"].keys() == runs["four"].keys()
  assert sum(len(g) for g in runs["one"].values()) > 0
  for key, ref in runs["one"].items():
    got = runs["four"][key]
    assert got.shape == ref.shape, key
    np.testing.assert_allclose(got, ref, rtol=1e-4, atol=1e-5, err_msg=key)


def test_devices_round_the_batch_and_are_checked(capsys):
  assert inference.dump_mesh(4, 1) == (None, 4)
  mesh, bs = inference.dump_mesh(3, 2)
  assert mesh.size == 2 and bs == 4
  assert inference.dump_mesh(4) == (None, 4)  # a CPU host's devices share its cores: one


def test_every_accelerator_but_not_more_than_a_batch(monkeypatch):
  gpus = [types.SimpleNamespace(platform="gpu")] * 8
  monkeypatch.setattr(jax, "local_devices", lambda: gpus)
  mesh, bs = inference.dump_mesh(4)
  assert mesh.size == 4 and bs == 4
  mesh, bs = inference.dump_mesh(6, 4)
  assert mesh.size == 4 and bs == 8
  with pytest.raises(ValueError, match="devices: expected 0"):
    inference.dump_mesh(4, len(jax.local_devices()) + 1)


def test_readers_keep_the_order_and_raise_a_frame_error_in_turn():
  items = list(range(20))
  got = list(inference._read_ahead(lambda i: i * i, items, workers=4, ahead=6))
  assert got == [i * i for i in items]
  assert inference.resolve_readers(0, 3) <= 3 and inference.resolve_readers(5, 100) == 5

  def load(i):
    if i == 7:
      raise ValueError("frame 7")
    return i

  seen = []
  with pytest.raises(ValueError, match="frame 7"):
    seen.extend(inference._read_ahead(load, items, workers=3, ahead=5))
  assert seen == list(range(7))


def test_a_failed_write_is_raised_when_the_dump_ends(tmp_path):
  blocker = tmp_path / "file"
  blocker.write_text("")
  with pytest.raises(OSError), inference._Writes() as write:
    write(tmp_path / "ok.npy", np.zeros((0, 17), np.float32))
    write(blocker / "x.npy", np.zeros((0, 17), np.float32))  # its folder is a file
  assert (tmp_path / "ok.npy").is_file()


def test_the_median_check_uses_a_strided_sample():
  rng = np.random.default_rng(0)
  depth = rng.uniform(0.3, 0.9, (720, 1280)).astype(np.float32)
  depth[rng.random(depth.shape) < 0.3] = 0
  valid = depth > 0
  assert abs(frames_lib.median_valid_depth(depth, valid) - np.median(depth[valid])) < 0.01
  small = np.array([[0, 0.5, 0.7]], np.float32)
  assert frames_lib.median_valid_depth(small, small > 0) == pytest.approx(0.6)
  rgb = np.zeros(depth.shape + (3,), np.uint8)
  K = np.array([[900.0, 0, 639.5], [0, 900, 359.5], [0, 0, 1]])
  assert frames_lib.check_frame(rgb, depth, K) is depth  # nothing to zero: no copy
  with pytest.raises(frames_lib.InputError, match="implausible"):
    frames_lib.check_frame(rgb, depth * 1000, K)


@pytest.mark.slow
def test_engine_local_2_writes_the_in_process_dump(tiny_dataset, tmp_path):
  """``graspjax dump --engine local:2``: scenes 0 and 100 each dumped by one of two
  processes into one folder; the files equal the in-process dump's and the record is one."""
  args = ["dump", "--dataset", str(tiny_dataset), "--camera", "realsense", "--scenes", "0,100",
          "--source", "random", "--image-wh", "128,96", "--frames", "2", "--quiet",
          "--set", "top_n=20"]
  assert cli.main(args + ["--out", str(tmp_path / "here"), "--readers", "2"]) == 0
  assert cli.main(args + ["--out", str(tmp_path / "spread"), "--engine", "local:2"]) == 0
  here, spread = _dumped(tmp_path / "here"), _dumped(tmp_path / "spread")
  assert len(here) == 4 and here.keys() == spread.keys()
  for key in here:
    np.testing.assert_array_equal(spread[key], here[key])
  record = json.loads((tmp_path / "spread" / "dump_config.json").read_text())
  assert record == json.loads((tmp_path / "here" / "dump_config.json").read_text())
  # resumable: a lost file is redone by the spread dump, the record accepted
  (tmp_path / "spread" / "scene_0100" / "realsense" / "0001.npy").unlink()
  assert cli.main(args + ["--out", str(tmp_path / "spread"), "--engine", "local:2"]) == 0
  assert _dumped(tmp_path / "spread").keys() == here.keys()
