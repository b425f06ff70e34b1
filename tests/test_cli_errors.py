"""Every command refuses bad input in one clear line (exit code 2, no traceback), checks its
outputs before working, and destroys nothing on disk."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from graspjax import cli

ROOT = Path(__file__).resolve().parents[1]


def _fails(capsys, argv, *needles) -> str:
  """Run ``graspjax ARGV`` in process: exit code 2, one stderr line naming every needle."""
  rc = cli.main([str(a) for a in argv])
  err = capsys.readouterr().err
  assert rc == 2, (rc, err)
  assert "Traceback" not in err
  assert err.startswith(f"graspjax {argv[0]}: ") or err.startswith("WARNING"), err
  for n in needles:
    assert n in err, (n, err)
  return err


def _frame(tmp_path, depth_mm=600, dtype=np.uint16, w=160, h=120):
  import cv2

  rgb = np.random.default_rng(0).integers(0, 255, (h, w, 3), dtype=np.uint8)
  cv2.imwrite(str(tmp_path / "rgb.png"), rgb)
  cv2.imwrite(str(tmp_path / "depth.png"), np.full((h, w), depth_mm, dtype))
  return tmp_path / "rgb.png", tmp_path / "depth.png", f"{0.6 * w},{0.6 * w},{w / 2 - 0.5},{h / 2 - 0.5}"


def test_make_dataset_refuses_unknown_names_and_foreign_folders(capsys, tmp_path):
  _fails(capsys, ["make-dataset", "--preset", "nope", "--out", tmp_path / "a"], "unknown dataset preset 'nope'")
  _fails(capsys, ["make-dataset", "--preset", "test", "--out", tmp_path / "a", "--set", "nokey=1"], "nokey")
  _fails(capsys, ["make-dataset", "--preset", "test", "--out", tmp_path / "a", "--cameras", "foo"], "'foo'")
  foreign = tmp_path / "photos"
  foreign.mkdir()
  (foreign / "holiday.jpg").write_bytes(b"not ours")
  _fails(capsys, ["make-dataset", "--preset", "test", "--out", foreign], "not a graspjax synthetic dataset")
  assert (foreign / "holiday.jpg").read_bytes() == b"not ours" and len(list(foreign.iterdir())) == 1


def test_config_files_that_do_not_parse(capsys, tmp_path):
  bad = tmp_path / "bad.py"
  bad.write_text("def get_config(:\n")
  _fails(capsys, ["train", "--config", bad, "--workdir", tmp_path / "run"], "bad.py:1", "does not parse")
  assert not (tmp_path / "run").exists()
  _fails(capsys, ["sweep", bad], "bad.py:1")


def test_debug_shows_the_traceback(tmp_path):
  proc = subprocess.run([sys.executable, "-m", "graspjax", "--debug", "make-dataset", "--preset", "nope",
                         "--out", str(tmp_path / "a")], capture_output=True, text=True, timeout=120)
  assert proc.returncode != 0 and "Traceback" in proc.stderr


def test_train_checks_the_workdir_before_writing(capsys, tmp_path):
  cfg = ROOT / "experiments/configs/train_tiny.py"
  run = tmp_path / "run"
  run.mkdir()
  (run / "notes.txt").write_text("mine")
  _fails(capsys, ["train", "--config", cfg, "--workdir", run], "not a training run of ours")
  assert sorted(p.name for p in run.iterdir()) == ["notes.txt"]
  # a run of another config is refused, and its config.json is not rewritten
  from graspjax import config as config_lib
  from graspjax.avn import trainer as train

  other = tmp_path / "other"
  other.mkdir()
  old = config_lib.apply_overrides(config_lib.load_config(str(cfg)), ["steps=7"])
  (other / "config.json").write_text(config_lib.to_json(old))
  before = (other / "config.json").read_bytes()
  _fails(capsys, ["train", "--config", cfg, "--workdir", other, "--set", "source=random"],
         "another config", "steps: 7 -> 300", "--allow-changed-config")
  assert (other / "config.json").read_bytes() == before and not (other / "checkpoints").exists()
  (other / "config.json").write_text("{not json")
  _fails(capsys, ["train", "--config", cfg, "--workdir", other], "not readable JSON")
  assert isinstance(old, train.TrainConfig)


def test_a_failed_new_run_leaves_nothing_behind(capsys, tmp_path):
  run = tmp_path / "run"
  _fails(capsys, ["train", "--config", ROOT / "experiments/configs/train_tiny.py", "--workdir", run,
                  "--set", f"data.dataset={tmp_path / 'no_dataset'}"], "no_dataset")
  assert not run.exists() or not any(run.iterdir())


def test_predict_refuses_suspect_input_and_protects_files(capsys, tmp_path):
  rgb, depth, K = _frame(tmp_path)
  base = ["predict", "--source", "random", "--rgb", rgb, "--intrinsics", K, "--image-wh", "128,96"]
  _fails(capsys, base + ["--depth", depth, "--out", rgb], "also an input", "never overwritten")
  out = tmp_path / "g.npy"
  out.write_bytes(b"keep")
  _fails(capsys, base + ["--depth", depth, "--out", out], "exists", "--overwrite")
  assert out.read_bytes() == b"keep"
  assert cli.main([str(a) for a in base + ["--depth", depth, "--out", out, "--overwrite", "--set", "top_n=20"]]) == 0
  assert np.load(out).shape[1] == 17
  _fails(capsys, base + ["--depth", depth, "--out", tmp_path / "x.npy", "--image-wh", "0,0"],
         "--image-wh '0,0'")
  strings = tmp_path / "s.npy"
  np.save(strings, np.full((120, 160), "abc"))
  _fails(capsys, base + ["--depth", strings, "--out", tmp_path / "x.npy"], "not numeric", str(strings))
  _, d8, _ = _frame(tmp_path / "..", dtype=np.uint8, depth_mm=60)
  _fails(capsys, base + ["--depth", d8, "--out", tmp_path / "x.npy"], "8-bit")
  _fails(capsys, ["predict", "--source", "random", "--rgb", rgb, "--depth", depth, "--intrinsics",
                  "5000,5000,79.5,59.5", "--out", tmp_path / "x.npy"], "fx=5000", "absurd")
  ckpt = tmp_path / "ckpt"
  ckpt.mkdir()
  (ckpt / "config.json").write_text("{broken")
  _fails(capsys, ["predict", "--checkpoint", ckpt, "--rgb", rgb, "--depth", depth, "--intrinsics", K,
                  "--out", tmp_path / "x.npy"], str(ckpt), "not readable JSON")
  assert not (tmp_path / "x.npy").exists()


def test_predict_warns_on_a_depth_scale_unlike_a_tabletop(capsys, tmp_path):
  rgb, depth, K = _frame(tmp_path, depth_mm=80)   # 8 cm: centimetres read as millimetres?
  rc = cli.main(["predict", "--source", "random", "--rgb", str(rgb), "--depth", str(depth),
                 "--intrinsics", K, "--image-wh", "128,96", "--out", str(tmp_path / "g.npy"),
                 "--set", "top_n=50"])
  captured = capsys.readouterr()
  assert rc == 0 and "WARNING" in captured.err and "median depth 0.080 m" in captured.err


def test_dump_and_evaluate_refuse_bad_settings_and_changed_inputs(capsys, tmp_path, tiny_dataset):
  base = ["dump", "--dataset", tiny_dataset, "--camera", "realsense", "--scenes", "100",
          "--source", "random", "--image-wh", "128,96", "--quiet"]
  out = tmp_path / "d"
  _fails(capsys, base + ["--out", out, "--frames", "-1"], "--frames: expected >= 0")
  _fails(capsys, base + ["--out", out, "--set", "fas.widths=[]"], "widths and deltas must be non-empty")
  _fails(capsys, base + ["--out", out, "--set", "top_k=0"], "top_k and top_n must be >= 1")
  _fails(capsys, base + ["--out", out, "--set", "nope=1"], "nope")
  assert not out.exists()                                   # refused before anything was written
  # a split of which the dataset holds only part
  partial = tmp_path / "partial"
  shutil.copytree(tiny_dataset, partial, ignore=shutil.ignore_patterns("scene_0100"))
  meta = json.loads((partial / "dataset.json").read_text())
  assert "scene_0100" in meta["scenes"]
  (partial / "scenes" / "scene_0000").rename(partial / "scenes" / "scene_0101")
  meta["scenes"]["scene_0102"] = meta["scenes"]["scene_0100"]
  (partial / "dataset.json").write_text(json.dumps(meta))
  _fails(capsys, ["dump", "--dataset", partial, "--camera", "realsense", "--split", "test_seen",
                  "--out", out, "--source", "random"], "incomplete", "scene_0100", "--allow-partial-split")
  # resume with other settings is refused, naming what changed
  assert cli.main([str(a) for a in base + ["--out", out, "--frames", "1", "--set", "top_n=20"]]) == 0
  capsys.readouterr()
  _fails(capsys, base + ["--out", out, "--frames", "2", "--set", "top_n=30"], "detector")
  _fails(capsys, ["evaluate", "--dataset", tiny_dataset, "--camera", "realsense", "--scenes", "100",
                  "--dump", out, "--frames", "1", "--frame-stride", "0"], "--frame-stride")
  res = tmp_path / "res"
  res.mkdir()
  (res / "summary.json").write_text("{}")
  _fails(capsys, ["evaluate", "--dataset", tiny_dataset, "--camera", "realsense", "--scenes", "100",
                  "--dump", out, "--frames", "1", "--out", res], "exists", "--overwrite")
  assert (res / "summary.json").read_text() == "{}"
  assert cli.main(["evaluate", "--dataset", str(tiny_dataset), "--camera", "realsense", "--scenes", "100",
                   "--dump", str(out), "--frames", "1", "--out", str(res), "--overwrite", "--quiet"]) == 0
  assert json.loads((res / "summary.json").read_text())["dump"] == str(out.resolve())


def test_show_commands_default_to_a_camera_the_dataset_has(capsys, tmp_path, tiny_dataset):
  one = tmp_path / "one_camera"
  shutil.copytree(tiny_dataset, one, ignore=shutil.ignore_patterns("kinect"))
  rc = cli.main(["show-scene", str(one), "--scene", "100", "--out", str(tmp_path / "s.png")])
  assert rc == 0, capsys.readouterr().err
  _fails(capsys, ["show-scene", one, "--scene", "55", "--out", tmp_path / "s.png"], "scene_0055")
  _fails(capsys, ["show-labels", one, "--scene", "100", "--out", tmp_path / "l.png"],
         "scene_0100_realsense.npz", "labels build")


def test_labels_build_never_replaces_tables_silently(capsys, tmp_path, tiny_dataset):
  out = tmp_path / "tables"
  args = ["labels", "build", "--dataset", str(tiny_dataset), "--camera", "realsense", "--scenes",
          "100-100", "--out", str(out)]
  assert cli.main(args) == 0
  capsys.readouterr()
  table = out / "scene_0100_realsense.npz"
  before = table.read_bytes()
  _fails(capsys, args, "exist already", "--overwrite")
  assert table.read_bytes() == before
  assert cli.main(args + ["--overwrite"]) == 0 and table.read_bytes() == before


def test_numbers_nan_inf_and_friction_thresholds(capsys, tmp_path, tiny_dataset):
  from graspjax import config as config_lib
  from graspjax.search import detector

  cfg = config_lib.apply_overrides(detector.DetectorConfig(), ["fas.occlusion_thickness=inf"])
  assert cfg.fas.occlusion_thickness == float("inf")
  with pytest.raises(config_lib.ConfigError, match="NaN is not"):
    config_lib.apply_overrides(detector.DetectorConfig(), ["min_score=nan"])
  _fails(capsys, ["labels", "build", "--dataset", tiny_dataset, "--camera", "realsense", "--scenes", "100",
                  "--out", tmp_path / "t", "--set", "friction_threshold=0"], "friction_threshold: expected > 0")
  _fails(capsys, ["dump", "--dataset", tiny_dataset, "--camera", "realsense", "--scenes", "100", "--out",
                  tmp_path / "d", "--source", "gt", "--set", "labels.friction_threshold=-1"],
         "friction_threshold: expected > 0")
