"""Files that load but lie, and pieces missing inside a request: each is refused in one line
naming the file (and what it holds against what was expected), never scored or dropped
silently."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from graspjax import cli
from graspjax.data import graspnet as gn

SCENE = 100
CAMERA = "realsense"


def _fails(capsys, argv, *needles, one_line: bool = True) -> str:
  """Run ``graspjax ARGV`` in process: exit code 2, one stderr line naming every needle."""
  rc = cli.main([str(a) for a in argv])
  err = capsys.readouterr().err
  assert rc == 2, (rc, err)
  lines = [ln for ln in err.replace("\r", "\n").splitlines() if ln.strip() and "%|" not in ln]
  err = "\n".join(lines)  # without progress bars
  assert "Traceback" not in err and err.startswith(f"graspjax {argv[0]}: "), err
  assert not one_line or len(lines) == 1, err
  for n in needles:
    assert n in err, (n, err)
  return err


def _copy(tiny_dataset, dst: Path) -> Path:
  """Scene 100, realsense only, of the session's tiny dataset (writable)."""
  shutil.copytree(tiny_dataset, dst, ignore=shutil.ignore_patterns("scene_0000", "kinect", "grasp_tables"))
  return dst


def _dump_args(root, out, *extra):
  return ["dump", "--dataset", root, "--camera", CAMERA, "--scenes", SCENE, "--source", "random",
          "--image-wh", "128,96", "--quiet", "--set", "top_n=20", "--out", out, *extra]


def _evaluate_args(root, dump, *extra):
  return ["evaluate", "--dataset", root, "--camera", CAMERA, "--scenes", SCENE, "--dump", dump,
          "--quiet", *extra]


@pytest.fixture(scope="module")
def dumped(tiny_dataset, tmp_path_factory):
  """(dataset copy, random dump of its frames 0-1 made by ``graspjax dump``)."""
  base = tmp_path_factory.mktemp("reliability_inputs")
  root = _copy(tiny_dataset, base / "ds")
  out = base / "dump"
  assert cli.main([str(a) for a in _dump_args(root, out, "--frames", "2")]) == 0
  return root, out


def test_camera_poses_must_cover_every_frame(capsys, tmp_path, dumped):
  root, out = dumped
  broken = _copy(root, tmp_path / "ds")
  path = broken / "scenes" / f"scene_{SCENE:04d}" / CAMERA / "camera_poses.npy"
  np.save(path, np.load(path)[:100])
  ds = gn.GraspNetDataset(broken, CAMERA)
  assert ds.num_frames(SCENE) == 256
  with pytest.raises(gn.DatasetError, match=r"camera_poses\.npy: holds 100 camera poses, expected 256"):
    ds.camera_poses(SCENE)
  # the evaluator used to end in an IndexError deep in the collision step; the record's
  # dataset digest is the same (dataset.json is), so the poses themselves are what is refused
  _fails(capsys, _evaluate_args(broken, out, "--frames", "1"), str(path), "holds 100 camera poses",
         "expected 256")
  # more poses than frame files (a scene of which only some frames were copied) is fine
  np.save(path, np.tile(np.eye(4, dtype=np.float32), (300, 1, 1)))
  assert ds.camera_poses(SCENE).shape == (300, 4, 4)


@pytest.mark.parametrize("field", ["scores", "points", "offsets"])
def test_a_nan_in_a_grasp_label_is_refused_naming_file_and_field(capsys, tmp_path, dumped, field):
  root = _copy(dumped[0], tmp_path / "ds")
  path = root / "grasp_label" / "002_labels.npz"
  with np.load(path) as z:
    arrays = {k: np.array(z[k]) for k in z.files}
  if field == "offsets":  # at a grasp the table keeps (0 < mu <= 0.4, no collision)
    keep = (arrays["scores"] > 0) & (arrays["scores"] <= 0.4) & ~arrays["collision"]
    first = tuple(np.argwhere(keep)[0])
    arrays["offsets"][first + (2,)] = np.nan
  else:
    arrays[field].reshape(-1)[3] = np.inf if field == "points" else np.nan
  np.savez(path, **arrays)
  tables = tmp_path / "tables"
  _fails(capsys, ["labels", "build", "--dataset", root, "--camera", CAMERA, "--scenes", SCENE, "--out",
                  tables], str(path), repr(field), "NaN/inf")
  assert not (tables / f"scene_{SCENE:04d}_{CAMERA}.npz").exists()


def test_a_dump_made_for_another_camera_dataset_or_frames_is_refused(capsys, tmp_path, dumped):
  root, out = dumped
  record = json.loads((out / "dump_config.json").read_text())
  assert record["camera"] == CAMERA and record["selections"] == [{"frames": 2, "frame_stride": 1}]
  # frames the dump never selected (with or without --missing-as-empty)
  for extra in ((), ("--missing-as-empty",)):
    _fails(capsys, _evaluate_args(root, out, "--frames", "4", *extra), "dump_config.json",
           "--frames 2 --frame-stride 1", "2 of the 4 frames", "0002, 0003")
  _fails(capsys, _evaluate_args(root, out, "--frames", "2", "--frame-stride", "2"), "0002")
  # another camera
  other = tmp_path / "other_camera"
  shutil.copytree(out, other)
  (other / "dump_config.json").write_text(json.dumps({**record, "camera": "kinect"}))
  _fails(capsys, _evaluate_args(root, other, "--frames", "1"), "records camera 'kinect'",
         f"--camera {CAMERA}")
  # another dataset (its dataset.json differs: another seed)
  data2 = _copy(root, tmp_path / "ds2")
  meta = json.loads((data2 / "dataset.json").read_text())
  (data2 / "dataset.json").write_text(json.dumps({**meta, "seed": 12345}))
  _fails(capsys, _evaluate_args(data2, out, "--frames", "1"), str(root.resolve()),
         record["inputs"]["dataset"], "other data")


def test_dump_refuses_a_requested_frame_it_cannot_read(capsys, tmp_path, dumped):
  root = _copy(dumped[0], tmp_path / "ds")
  cam = root / "scenes" / f"scene_{SCENE:04d}" / CAMERA
  (cam / "rgb" / "0001.png").unlink()
  (cam / "depth" / "0002.png").unlink()
  out = tmp_path / "dump"
  _fails(capsys, _dump_args(root, out, "--frames", "3"), "2 requested frame(s) cannot be read",
         str(cam / "rgb" / "0001.png"), str(cam / "depth" / "0002.png"), "--skip-missing")
  assert not out.exists()                  # refused before anything was written
  # frames past the end of the scene are missing too
  _fails(capsys, _dump_args(root, out, "--frames", "2", "--frame-stride", "300"), "rgb/0300.png",
         "depth/0300.png")
  # with --skip-missing the others are dumped and the skipped ones listed
  assert cli.main([str(a) for a in _dump_args(root, out, "--frames", "3", "--skip-missing")]) == 0
  assert "skipping 2 requested frame(s)" in capsys.readouterr().out
  files = sorted(p.name for p in (out / f"scene_{SCENE:04d}" / CAMERA).iterdir())
  assert files == ["0000.npy"]
  record = json.loads((out / "dump_config.json").read_text())
  assert sorted(record["skipped"]) == [f"scene_{SCENE:04d}/0001", f"scene_{SCENE:04d}/0002"]
  assert record["skipped"][f"scene_{SCENE:04d}/0001"] == [str(cam / "rgb" / "0001.png")]
  # ... and evaluate names them as missing dump files rather than scoring them as empty
  _fails(capsys, _evaluate_args(root, out, "--frames", "3"), "2 dump file(s) missing", "0001.npy",
         one_line=False)  # the message lists the missing files, one per line
