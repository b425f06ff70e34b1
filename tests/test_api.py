"""The Python entry points of ``import graspjax``: lazy, and the README's example runs."""

import json
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]


def readme_api_example() -> str:
  """The ```python block of README.md under its "Python API" heading."""
  text = (ROOT / "README.md").read_text()
  m = re.search(r"^#+ [^\n]*Python API[^\n]*\n(.*?)(?=^#+ |\Z)", text, flags=re.M | re.S)
  assert m, "README.md has no 'Python API' section"
  block = re.search(r"```python\n(.*?)```", m.group(1), flags=re.S)
  assert block, "README.md's Python API section has no ```python block"
  return block.group(1)


def test_import_is_light_and_every_exported_name_resolves():
  code = ("import sys, graspjax\n"
          "heavy = [m for m in ('jax', 'graspjax.inference', 'graspjax.api') if m in sys.modules]\n"
          "assert not heavy, heavy\n"
          "names = [n for n in graspjax.__all__ if n != '__version__']\n"
          "objs = [getattr(graspjax, n) for n in names]\n"
          "api = [o for o in objs if callable(o) and not isinstance(o, type)\n"
          "       and o.__module__ == 'graspjax.api']\n"
          "assert len(api) == 3 and all('Example' in (o.__doc__ or '') for o in api), names\n"
          "print(' '.join(names))\n")
  proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120,
                        cwd=ROOT, check=False)
  assert proc.returncode == 0, proc.stderr
  names = proc.stdout.split()
  for name in ("load_model", "predict", "evaluate", "GraspNetDataset", "Grasps"):
    assert name in names
  import graspjax  # noqa: PLC0415

  assert set(graspjax.__all__) == set(graspjax._EXPORTS) | {"__version__"}
  with pytest.raises(AttributeError, match="no attribute 'nope'"):
    graspjax.nope  # noqa: B018


def test_depth_units_and_run_kinds(tmp_path):
  from graspjax import api  # noqa: PLC0415
  from graspjax.data.frames import InputError  # noqa: PLC0415

  mm = np.array([[0, 500], [1250, 65535]], np.uint16)
  np.testing.assert_allclose(api.depth_in_metres(mm), [[0, 0.5], [1.25, 65.535]], rtol=1e-6)
  np.testing.assert_allclose(api.depth_in_metres(mm, 4000), [[0, 0.125], [0.3125, 16.38375]],
                             rtol=1e-6)
  m = np.array([[0.0, 0.7]], np.float32)
  np.testing.assert_array_equal(api.depth_in_metres(m), m)
  with pytest.raises(InputError, match="8-bit"):
    api.depth_in_metres(mm.astype(np.uint8))
  with pytest.raises(InputError, match="depth_scale"):
    api.depth_in_metres(mm, 0)
  for data, kind in (({"kind": "ggcnn", "model": {}}, "ggcnn"), ({"kind": "chu"}, "chu"),
                     ({"targets": {}, "model": {}}, "pointnet"),
                     ({"model": {}, "softfas": {}}, "avn"), ({"model": {}, "labels": {}}, "avn")):
    (tmp_path / "config.json").write_text(json.dumps(data))
    assert api.run_kind(tmp_path) == kind
  with pytest.raises(FileNotFoundError, match="config.json"):
    api.run_kind(tmp_path / "missing")
  with pytest.raises(ValueError, match="kind 'resnet'"):
    api.load_model(tmp_path, kind="resnet")


def test_readme_example_runs_and_matches_the_predict_command(tiny_dataset, tmp_path, monkeypatch):
  """The README's ten lines on a 2-step tiny AVN laid out where the demo puts its model;
  the grasps equal what ``graspjax predict`` writes for the same frame and settings."""
  import cv2  # noqa: PLC0415
  from test_train_common import TINY_CONFIG, TINY_OVERRIDES  # noqa: PLC0415

  from graspjax import api, cli  # noqa: PLC0415

  run = tmp_path / "runs" / "demo" / "sweep" / "stages" / "train-0123" / "out"
  sets = ["steps=2", "checkpoint_every=2", "mesh_shape=[1]", "keep_checkpoints=1"]
  argv = ["train", "--config", TINY_CONFIG, "--workdir", str(run)]
  assert cli.main(argv + [a for o in TINY_OVERRIDES + sets for a in ("--set", o)]) == 0
  (tmp_path / "runs" / "demo" / "dataset").symlink_to(tiny_dataset, target_is_directory=True)
  monkeypatch.chdir(tmp_path)
  scope: dict = {}
  exec(compile(readme_api_example(), "README.md", "exec"), scope)  # noqa: S102
  grasps, model = scope["grasps"], scope["model"]
  assert model.kind == "avn" and Path(scope["run"]) == run.relative_to(tmp_path)
  assert grasps.dtype == np.float32 and grasps.ndim == 2 and grasps.shape[1] == 17 and len(grasps)
  assert np.all(np.diff(grasps[:, 0]) <= 0)
  assert scope["best"].num_valid() == min(10, len(grasps))
  # the same frame through the command line
  ds = scope["data"]
  rgb_p = tmp_path / "rgb.png"
  cv2.imwrite(str(rgb_p), ds.rgb(100, 0)[..., ::-1])
  np.save(tmp_path / "K.npy", ds.camK(100))
  out = tmp_path / "cli.npy"
  assert cli.main(["predict", "--checkpoint", str(run), "--rgb", str(rgb_p),
                   "--depth", str(ds.frame_path(100, "depth", 0)),
                   "--intrinsics", str(tmp_path / "K.npy"), "--out", str(out)]) == 0
  np.testing.assert_allclose(np.load(out), grasps, rtol=1e-5, atol=1e-6)
  # depth as metres gives the same grasps; a frame in the wrong unit is refused by name
  again = api.predict(model, ds.rgb(100, 0), ds.depth(100, 0), ds.camK(100))
  np.testing.assert_allclose(again, grasps, rtol=1e-5, atol=1e-6)
  with pytest.raises(ValueError, match="depth: median depth"):
    api.predict(model, ds.rgb(100, 0), ds.depth(100, 0) * 1000, ds.camK(100))


@pytest.mark.slow
def test_evaluate_scores_a_dump_as_the_evaluate_command_does(tiny_dataset, tmp_path):
  """graspjax.evaluate on a 2-frame random dump equals ``graspjax evaluate --out``'s summary."""
  import graspjax  # noqa: PLC0415
  from graspjax import cli  # noqa: PLC0415

  dump = tmp_path / "dump"
  scene = ["--dataset", str(tiny_dataset), "--camera", "realsense", "--scenes", "100"]
  assert cli.main(["dump", *scene, "--out", str(dump), "--source", "random", "--frames", "2",
                   "--frame-stride", "8", "--image-wh", "160,96", "--quiet", "--set", "top_n=64", "--set", "fas.window=32",
                   "--set", "fas.max_points=512"]) == 0
  assert cli.main(["evaluate", *scene, "--dump", str(dump), "--frames", "2", "--frame-stride", "8",
                   "--out", str(tmp_path / "ev"), "--quiet"]) == 0
  command = json.loads((tmp_path / "ev" / "summary.json").read_text())
  summary = graspjax.evaluate(tiny_dataset, dump, camera="realsense", scenes=[100], frames=2,
                              frame_stride=8)
  for key in ("AP", "AP0.8", "AP0.4"):
    assert summary[key] == pytest.approx(command[key], abs=1e-9)
  assert summary["per_image"] == command["per_image"]
  # by split name: the test preset's test_seen split is scene 100 alone
  by_split = graspjax.evaluate(tiny_dataset, dump, split="test_seen", frames=2, frame_stride=8)
  assert by_split["AP"] == pytest.approx(summary["AP"], abs=1e-9)
  with pytest.raises(ValueError, match="no scenes of split 'test_novel'"):
    graspjax.evaluate(tiny_dataset, dump, split="test_novel")
