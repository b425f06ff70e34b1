"""`graspjax predict` and `graspjax dump`: outputs, resumability, and refusal of bad input."""

import json

import cv2
import numpy as np
import pytest
from test_fas_scenes import default_K, synthetic_frame

from graspjax import cli, grasps

FAST = ["--set", "top_n=64", "--set", "fas.window=64", "--set", "fas.max_points=1024",
        "--image-wh", "160,128"]


def _frame(hw=(120, 160), seed=0):
  depth, K, _ = synthetic_frame(seed, hw, default_K(hw))
  rgb = np.clip(np.stack([depth * 300, depth * 200, 255 - depth * 200], -1), 0, 255).astype(np.uint8)
  return rgb, depth, K


def _write_inputs(tmp_path, rgb, depth_mm, name="in"):
  cv2.imwrite(str(tmp_path / f"{name}_rgb.png"), rgb[..., ::-1])
  cv2.imwrite(str(tmp_path / f"{name}_depth.png"), depth_mm.astype(np.uint16))
  return str(tmp_path / f"{name}_rgb.png"), str(tmp_path / f"{name}_depth.png")


def test_predict_random_writes_grasps_picture_and_scene(tmp_path):
  rgb, depth, K = _frame()
  rgb_p, depth_p = _write_inputs(tmp_path, rgb, np.round(depth * 1000))
  np.save(tmp_path / "K.npy", K)
  out = tmp_path / "g.npy"
  rc = cli.main(["predict", "--source", "random", "--rgb", rgb_p, "--depth", depth_p,
                 "--intrinsics", str(tmp_path / "K.npy"), "--out", str(out),
                 "--viz", str(tmp_path / "v.png"), "--glb", str(tmp_path / "s.glb"), *FAST])
  assert rc == 0
  g = np.load(out)
  assert g.ndim == 2 and g.shape[1] == 17 and len(g) > 0
  grasps.validate_grasp_array(g)
  assert np.all(np.diff(g[:, 0]) <= 0)
  # translations lie in the viewing frustum near the observed surface
  uv = g[:, 13:15] / g[:, 15:16] * [K[0, 0], K[1, 1]] + [K[0, 2], K[1, 2]]
  assert np.all((uv > -20) & (uv < [180, 140]))
  assert (tmp_path / "v.png").stat().st_size > 1000 and (tmp_path / "s.glb").stat().st_size > 1000
  # intrinsics as a string give the same grasps
  out2 = tmp_path / "g2.npy"
  kstr = ",".join(repr(float(x)) for x in (K[0, 0], K[1, 1], K[0, 2], K[1, 2]))
  assert cli.main(["predict", "--source", "random", "--rgb", rgb_p, "--depth", depth_p,
                   "--intrinsics", kstr, "--out", str(out2), *FAST]) == 0
  np.testing.assert_allclose(np.load(out2), g, atol=1e-5)


def _predict_err(capsys, tmp_path, rgb_p, depth_p, intr, *extra):
  rc = cli.main(["predict", "--source", "random", "--rgb", rgb_p, "--depth", depth_p,
                 "--intrinsics", intr, "--out", str(tmp_path / "x.npy"), *extra, *FAST])
  err = capsys.readouterr().err
  assert rc == 2 and not (tmp_path / "x.npy").exists()
  return err


def test_predict_refuses_bad_input(tmp_path, capsys):
  rgb, depth, K = _frame()
  rgb_p, depth_p = _write_inputs(tmp_path, rgb, np.round(depth * 1000))
  kstr = f"{K[0, 0]},{K[1, 1]},{K[0, 2]},{K[1, 2]}"
  # RGB and depth of different sizes
  small = str(tmp_path / "small.png")
  cv2.imwrite(small, rgb[:100, :150])
  assert "must be registered images of one size" in _predict_err(capsys, tmp_path, small, depth_p, kstr)
  # millimetres declared as metres (float .npy defaults to metres)
  np.save(tmp_path / "mm.npy", depth * 1000)
  err = _predict_err(capsys, tmp_path, rgb_p, str(tmp_path / "mm.npy"), kstr)
  assert "millimetres" in err and "--depth-scale 1000" in err
  # metres declared as millimetres
  np.save(tmp_path / "m.npy", depth)
  err = _predict_err(capsys, tmp_path, rgb_p, str(tmp_path / "m.npy"), kstr, "--depth-scale", "1000")
  assert "implausible" in err and "--depth-scale 1" in err
  # NaN depth, all-invalid depth
  nan = depth.copy()
  nan[5, 5] = np.nan
  np.save(tmp_path / "nan.npy", nan)
  assert "NaN" in _predict_err(capsys, tmp_path, rgb_p, str(tmp_path / "nan.npy"), kstr)
  np.save(tmp_path / "zero.npy", np.zeros_like(depth))
  assert "no valid depth" in _predict_err(capsys, tmp_path, rgb_p, str(tmp_path / "zero.npy"), kstr)
  # intrinsics of another resolution (a 1280x720 camera's K for a 160x120 image)
  err = _predict_err(capsys, tmp_path, rgb_p, depth_p, "631.5,631.2,638.4,366.5")
  assert "principal point" in err and "another resolution" in err
  assert "fx,fy,cx,cy" in _predict_err(capsys, tmp_path, rgb_p, depth_p, "1,2,3")
  assert "does not exist" in _predict_err(capsys, tmp_path, rgb_p, depth_p, str(tmp_path / "none.npy"))
  assert "--checkpoint is required" in _predict_err(capsys, tmp_path, rgb_p, depth_p, kstr, "--source", "avn")


def _fake_dataset(root, scene=100, frames=3, camera="realsense"):
  d = root / "scenes" / f"scene_{scene:04d}" / camera
  (d / "rgb").mkdir(parents=True)
  (d / "depth").mkdir()
  for f in range(frames):
    rgb, depth, K = _frame(seed=f)
    cv2.imwrite(str(d / "rgb" / f"{f:04d}.png"), rgb[..., ::-1])
    cv2.imwrite(str(d / "depth" / f"{f:04d}.png"), np.round(depth * 1000).astype(np.uint16))
  np.save(d / "camK.npy", K)
  np.save(d / "camera_poses.npy", np.tile(np.eye(4, dtype=np.float32), (frames, 1, 1)))
  return root


def test_dump_random_is_complete_resumable_and_guarded(tmp_path, capsys):
  root = _fake_dataset(tmp_path / "ds")
  out = tmp_path / "dump"
  cmd = ["dump", "--dataset", str(root), "--camera", "realsense", "--split", "test_seen", "--allow-partial-split", "--out", str(out),
         "--source", "random", "--seed", "3", "--batch-size", "2", "--quiet", *FAST]
  assert cli.main(cmd) == 0
  files = sorted((out / "scene_0100" / "realsense").glob("*.npy"))
  assert [f.name for f in files] == ["0000.npy", "0001.npy", "0002.npy"]
  arrays = [grasps.read_dump(f) for f in files]
  assert all(a.shape[1] == 17 for a in arrays) and sum(len(a) for a in arrays) > 0
  assert json.loads((out / "dump_config.json").read_text())["source"] == "random"
  capsys.readouterr()
  # resumable: a deleted frame is redone, the others are skipped, results identical
  files[1].unlink()
  assert cli.main(cmd) == 0
  assert "1 of 3 frames to dump" in capsys.readouterr().out
  np.testing.assert_array_equal(grasps.read_dump(files[1]), arrays[1])
  # other settings into the same folder are refused
  capsys.readouterr()
  assert cli.main(cmd + ["--set", "top_k=1"]) == 2
  assert "other settings" in capsys.readouterr().err
  # gt without tables is refused with the command that builds them
  rc = cli.main(["dump", "--dataset", str(root), "--camera", "realsense", "--split", "test_seen", "--allow-partial-split",
                 "--out", str(tmp_path / "gt"), "--source", "gt", "--quiet", *FAST])
  assert rc == 2 and "labels build" in capsys.readouterr().err


@pytest.mark.slow
def test_dump_results_do_not_depend_on_the_batch_size(tmp_path):
  root = _fake_dataset(tmp_path / "ds")
  results = []
  for b in ("1", "3"):
    out = tmp_path / f"dump{b}"
    assert cli.main(["dump", "--dataset", str(root), "--camera", "realsense", "--split", "test_seen", "--allow-partial-split",
                     "--out", str(out), "--source", "random", "--seed", "3", "--batch-size", b,
                     "--quiet", *FAST]) == 0
    results.append([grasps.read_dump(f) for f in sorted((out / "scene_0100" / "realsense").glob("*.npy"))])
  for a, b in zip(*results):
    np.testing.assert_array_equal(a, b)


@pytest.mark.slow
def test_predict_and_dump_with_a_trained_avn(tmp_path):
  """The AVN path end to end: a 2-step tiny training run, then predict and dump with it."""
  from test_train_common import TINY_CONFIG, TINY_OVERRIDES

  workdir = tmp_path / "run"
  sets = ["steps=2", "checkpoint_every=1", "mesh_shape=[1]", "keep_checkpoints=1"]
  argv = ["train", "--config", TINY_CONFIG, "--workdir", str(workdir)]
  assert cli.main(argv + [a for o in TINY_OVERRIDES + sets for a in ("--set", o)]) == 0
  rgb, depth, K = _frame()
  rgb_p, depth_p = _write_inputs(tmp_path, rgb, np.round(depth * 1000))
  kstr = ",".join(repr(float(x)) for x in (K[0, 0], K[1, 1], K[0, 2], K[1, 2]))
  small = ["--set", "top_n=32", "--set", "fas.window=32", "--set", "fas.max_points=512"]
  out = tmp_path / "g.npy"
  assert cli.main(["predict", "--checkpoint", str(workdir), "--rgb", rgb_p, "--depth", depth_p,
                   "--intrinsics", kstr, "--out", str(out), *small]) == 0
  g = np.load(out)
  assert g.shape[1] == 17
  root = _fake_dataset(tmp_path / "ds", frames=2)
  dump = tmp_path / "dump"
  assert cli.main(["dump", "--dataset", str(root), "--camera", "realsense", "--split", "test_seen", "--allow-partial-split",
                   "--out", str(dump), "--source", "avn", "--checkpoint", str(workdir), "--quiet",
                   *small]) == 0
  files = sorted((dump / "scene_0100" / "realsense").glob("*.npy"))
  assert len(files) == 2
  # the fused AVN + detector call of the dump equals the AVN alone, then the detector
  import jax  # noqa: PLC0415
  import jax.numpy as jnp  # noqa: PLC0415

  from graspjax import inference  # noqa: PLC0415
  from graspjax.data.graspnet import GraspNetDataset  # noqa: PLC0415
  from graspjax.search import detector  # noqa: PLC0415

  model = inference.load_model(workdir)
  config = inference.resolve_dump_config("avn", "realsense", small[1::2], model_config=model.config)
  ds = GraspNetDataset(root, "realsense")
  for path in files:
    frame = int(path.stem)
    rgb_n, depth_n, K_n, depth_s, K_s, _ = inference._load_views(ds, 100, frame, config)
    det = inference.search_config(config, K_s, depth_s.shape)
    key = jax.random.fold_in(jax.random.fold_in(jax.random.key(0), 100), frame)
    g = detector.detect(jnp.asarray(depth_s)[None], jnp.asarray(K_s)[None],
                        model.predict_avh(rgb_n, depth_n, K_n)[None], det, key[None])
    ref = detector.to_arrays(g)[0]
    got = grasps.read_dump(path)
    assert got.shape == ref.shape and len(ref) > 0
    np.testing.assert_allclose(got, ref, rtol=1e-4, atol=1e-5)


def test_dump_gt_labels_overrides_rank_candidates_by_friction(tiny_dataset, tmp_path, capsys):
  """--set labels.value=friction grades the ground-truth AVH, so gt grasps carry their
  best mu as a score (clip(1.1 - mu, 0.1, 1)) instead of a flat 1; labels.* needs gt."""
  tables = tmp_path / "tables"
  assert cli.main(["labels", "build", "--dataset", str(tiny_dataset), "--camera", "realsense",
                   "--scenes", "100", "--out", str(tables)]) == 0
  base = ["dump", "--dataset", str(tiny_dataset), "--camera", "realsense", "--scenes", "100",
          "--tables", str(tables), "--frames", "1", "--image-wh", "128,96", "--quiet",
          "--set", "num_views=20", "--set", "num_angles=6", *FAST]
  scores = {}
  for value in ("binary", "friction"):
    out = tmp_path / value
    assert cli.main(base + ["--source", "gt", "--out", str(out), "--set", f"labels.value={value}"]) == 0
    g = grasps.read_dump(out / "scene_0100" / "realsense" / "0000.npy")
    assert len(g) > 0
    scores[value] = g[:, 0]
    assert json.loads((out / "dump_config.json").read_text())["labels"]["value"] == value
  np.testing.assert_allclose(scores["binary"], 1.0, atol=1e-5)
  f = scores["friction"]
  assert np.all((f >= 0.1 - 1e-5) & (f <= 1.0 + 1e-5)) and f.min() < 0.99
  capsys.readouterr()
  rc = cli.main(base + ["--source", "random", "--out", str(tmp_path / "r"), "--set", "labels.value=friction"])
  assert rc == 2 and "need --source gt" in capsys.readouterr().err
