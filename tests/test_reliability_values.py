"""Values that parse but make no sense are refused where the config is resolved (or at the
command), naming the field; grasp arrays outside the gripper's range are scored with one
warning per dump that counts them."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from graspjax import cli
from graspjax import config as config_lib
from graspjax.commands import _common
from graspjax.evaluation import evaluator as ev

ROOT = Path(__file__).resolve().parents[1]
TINY = ROOT / "experiments/configs/train_tiny.py"


def _fails(capsys, argv, *needles) -> str:
  rc = cli.main([str(a) for a in argv])
  err = capsys.readouterr().err
  assert rc == 2, (rc, err)
  lines = [ln for ln in err.splitlines() if ln.strip()]
  assert len(lines) == 1 and lines[0].startswith(f"graspjax {argv[0]}: "), err
  for n in needles:
    assert n in lines[0], (n, err)
  return lines[0]


@pytest.mark.parametrize("setting, needle", [
  ("optim.learning_rate=-1e-3", "optim.learning_rate: expected a finite number > 0, got -0.001"),
  ("optim.learning_rate=0", "optim.learning_rate: expected a finite number > 0"),
  ("optim.learning_rate=inf", "optim.learning_rate: expected a finite number > 0, got inf"),
  ("steps=0", "steps: expected an integer >= 1, got 0"),
  ("data.batch_size=0", "data.batch_size: expected an integer >= 1"),
  ("optim.warmup_steps=-5", "optim.warmup_steps: expected a finite number >= 0"),
  ("keep_checkpoints=0", "keep_checkpoints: expected an integer >= 1"),
])
def test_train_refuses_values_without_a_meaning(capsys, tmp_path, setting, needle):
  run = tmp_path / "run"
  _fails(capsys, ["train", "--config", TINY, "--workdir", run, "--set", "source=random", "--set", setting],
         needle)
  assert not run.exists()


def test_values_in_a_config_file_are_checked_too(tmp_path):
  cfg = tmp_path / "neg.py"
  cfg.write_text(f"import runpy\nbase = runpy.run_path({str(TINY)!r})['get_config']\n"
                 "import dataclasses\n"
                 "def get_config():\n"
                 "  c = base()\n"
                 "  return dataclasses.replace(c, optim=dataclasses.replace(c.optim, learning_rate=-0.1))\n")
  with pytest.raises(config_lib.ConfigError, match=r"optim\.learning_rate: expected a finite number > 0"):
    config_lib.load_config(str(cfg))
  ok = config_lib.load_config(str(TINY), ["optim.learning_rate=3e-4"])
  assert math.isclose(ok.optim.learning_rate, 3e-4)
  config_lib.check_values(ok)                     # the shipped config passes


def test_batch_sizes_against_the_frames_and_the_memory(capsys, tmp_path, tiny_dataset):
  run = tmp_path / "run"
  base = ["train", "--config", TINY, "--workdir", run, "--set", f"data.dataset={tiny_dataset}"]
  # the tiny dataset's train split: scene 0, 256 frames
  _fails(capsys, base + ["--set", "data.batch_size=5000"], "data.batch_size 5000",
         "larger than the 256 frame(s)", "'train'", "at most 256")
  _fails(capsys, base + ["--set", "data.frames=[0,1,2]", "--set", "data.batch_size=8"],
         "larger than the 3 frame(s)")
  limit, _ = _common.available_memory()
  side = int(math.sqrt(limit / (200 * _common.TRAIN_BYTES_PER_PIXEL))) + 64
  _fails(capsys, base + ["--set", "data.batch_size=200", "--set", f"data.image_wh=[{side},{side}]"],
         "data.batch_size 200", "needs roughly", "GiB", "lower data.batch_size")
  assert not run.exists()


def test_dump_and_evaluate_counts(capsys, tmp_path, tiny_dataset):
  base = ["dump", "--dataset", tiny_dataset, "--camera", "realsense", "--scenes", "100", "--source",
          "random", "--out", tmp_path / "d", "--quiet"]
  _fails(capsys, base + ["--batch-size", "0"], "--batch-size: expected an integer >= 1, got 0")
  _fails(capsys, ["evaluate", "--dataset", tiny_dataset, "--camera", "realsense", "--scenes", "100",
                  "--dump", tmp_path / "d", "--set", "top_k=0"], "top_k: expected an integer >= 1")
  assert not (tmp_path / "d").exists()


def _rows(n, width, height=0.02, depth=0.02, t=(0.0, 0.0, 0.5)):
  arr = np.zeros((n, 17), np.float32)
  arr[:, 0] = np.linspace(1.0, 0.5, n)
  arr[:, 1], arr[:, 2], arr[:, 3] = width, height, depth
  arr[:, 4:13] = np.eye(3, dtype=np.float32).reshape(9)
  arr[:, 13:16] = t
  arr[:, 16] = -1
  return arr


def test_suspect_rows_counts_each_reason():
  arr = np.concatenate([_rows(2, 0.05), _rows(3, 0.2), _rows(1, 0.0), _rows(1, 0.05, height=-0.02),
                        _rows(2, 0.05, depth=-0.01), _rows(4, 0.05, t=(30.0, -12.0, 640.0)),
                        _rows(1, np.float32(0.1))])
  assert ev.suspect_rows(arr) == {"width > 0.10 m": 3, "width <= 0": 1, "height < 0": 1, "depth < 0": 2,
                                  "|translation| > 5 m (millimetres?)": 4}
  # the slow twin: one row at a time
  slow: dict = {}
  for row in arr:
    for k, v in ev.suspect_rows(row[None]).items():
      slow[k] = slow.get(k, 0) + v
  assert slow == ev.suspect_rows(arr)
  assert ev.suspect_rows(_rows(5, 0.1)) == {} and ev.suspect_rows(np.zeros((0, 17))) == {}


def test_evaluate_warns_once_per_dump_about_grasps_outside_the_gripper(capsys, tmp_path, tiny_dataset):
  from graspjax import grasps as grasps_lib

  dump = tmp_path / "dump"
  for frame, arr in ((0, np.concatenate([_rows(3, 0.2), _rows(2, 0.05, t=(10.0, 20.0, 600.0))])),
                     (1, np.concatenate([_rows(1, -0.01), _rows(2, 0.05)]))):
    grasps_lib.write_dump(grasps_lib.dump_path(dump, 100, "realsense", frame), arr)
  out = tmp_path / "res"
  rc = cli.main(["evaluate", "--dataset", str(tiny_dataset), "--camera", "realsense", "--scenes", "100",
                 "--dump", str(dump), "--frames", "2", "--quiet", "--out", str(out)])
  err = capsys.readouterr().err
  assert rc == 0, err
  warnings = [ln for ln in err.splitlines() if ln.startswith("WARNING")]
  assert len(warnings) == 1, err
  assert ("3 with width > 0.10 m, 1 with width <= 0, 2 with |translation| > 5 m (millimetres?)"
          in warnings[0]) and str(dump) in warnings[0]
  assert json.loads((out / "summary.json").read_text())["suspect_rows"] == {
    "width > 0.10 m": 3, "width <= 0": 1, "|translation| > 5 m (millimetres?)": 2}
