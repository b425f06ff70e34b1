"""`graspjax labels build` and `graspjax show-labels` on a small GraspNet-layout dataset."""

import json

import cv2
import numpy as np

from graspjax import cli
from graspjax.data import tables as T
from test_pipeline import mini_dataset  # noqa: F401  (module-scoped fixture)


def test_labels_build_and_show_labels(mini_dataset, tmp_path, capsys):  # noqa: F811
  out = tmp_path / "tables"
  rc = cli.main(["labels", "build", "--dataset", str(mini_dataset), "--camera", "kinect",
                 "--scenes", "0,1", "--out", str(out), "--set", "friction_threshold=0.8"])
  assert rc == 0
  lines = [json.loads(x) for x in capsys.readouterr().out.strip().splitlines()]
  assert [r["scene"] for r in lines[:2]] == [0, 1] and lines[2]["summary"]
  assert lines[2]["config"]["friction_threshold"] == 0.8
  assert lines[0]["bytes_per_frame"] == lines[0]["bytes_per_scene"] / 256
  # looser threshold than the fixture's tables (0.6): more grasps
  assert T.load_table(T.table_path(out, 0, "kinect")).mask.sum() > \
      T.load_table(T.table_path(mini_dataset / "grasp_tables", 0, "kinect")).mask.sum()
  png = tmp_path / "labels.png"
  rc = cli.main(["show-labels", str(mini_dataset), "--scene", "0", "--camera", "kinect",
                 "--frame", "2", "--out", str(png), "--tables", str(out), "--image-wh", "64,48",
                 "--set", "grid=[12,16]"])
  assert rc == 0
  info = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
  assert info["positives"] > 0
  img = cv2.imread(str(png))
  assert img.shape == (48, 128, 3)
  assert not np.array_equal(img[:, :64], img[:, 64:])  # the right half carries the heatmap
  rc = cli.main(["show-labels", str(mini_dataset), "--scene", "7", "--out", str(png)])
  assert rc == 2 and "does not exist" in capsys.readouterr().err


def test_labels_size_prints_the_store_size(mini_dataset, tmp_path, capsys):  # noqa: F811
  from graspjax.data import pipeline as P

  rc = cli.main(["labels", "size", "--dataset", str(mini_dataset), "--camera", "kinect"])
  assert rc == 0
  out = capsys.readouterr().out.strip().splitlines()
  assert len(out) == 1
  size = json.loads(out[0])
  config = P.PipelineConfig(dataset=str(mini_dataset), camera="kinect", split="train")
  assert size == json.loads(json.dumps(P.table_store_bytes(config)))
  assert size["scenes"] == 2 and size["split"] == "train" and size["layout"] == "full"
  assert size["bytes_per_row"] == {"compact": 19, "full": 53}
  rc = cli.main(["labels", "size", "--dataset", str(mini_dataset), "--camera", "kinect",
                 "--split", "train", "--tables", str(tmp_path / "none")])
  err = capsys.readouterr().err
  assert rc == 2 and "does not exist" in err and "labels build" in err
