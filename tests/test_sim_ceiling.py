"""The simulator's ceiling (graspjax.sim.ceiling): metric-good label grasps executed alone and
in clutter, in both approach modes, tabulated by reason and by whose model a failure is."""

from __future__ import annotations

import json

import numpy as np
import pytest

pytest.importorskip("mujoco")

from test_sim_cli import make_box_dataset  # noqa: E402

from graspjax import cli  # noqa: E402
from graspjax.sim import ceiling  # noqa: E402


def test_tabulate_counts_reasons_and_attributes_failures_by_mode():
  reasons = ["ok", "ok", "collision", "approach", "slipped", "empty", "dropped", "collision"]
  at_width = ceiling.tabulate(reasons, "grasp_width")
  assert at_width["attempts"] == 8 and at_width["success_rate"] == 0.25
  assert at_width["reasons"] == {"ok": 2, "collision": 2, "approach": 1, "empty": 1,
                                 "slipped": 1, "dropped": 1}
  # at the grasp width the simulated boxes are the metric's: a collision is the simulator's
  assert at_width["blame"] == {"simulator": 2, "metric": 1, "dynamics": 3}
  # with the open hand the metric does not test the opening: the collisions are its blind spot
  assert ceiling.tabulate(reasons, "open")["blame"] == {"simulator": 0, "metric": 3,
                                                        "dynamics": 3}
  assert sum(ceiling.tabulate(reasons, "open")["blame"].values()) == 8 - 2
  with pytest.raises(ValueError, match="unexpected \\['skipped'\\]"):
    ceiling.tabulate(["ok", "skipped"], "open")
  with pytest.raises(ValueError, match="mode: expected open | grasp_width"):
    ceiling.tabulate(["ok"], "closed")


def _write_labels(root):
  """A dense box surface for the metric (it counts model points between the fingers; the
  fixture's 8-corner box leaves every grasp empty), and label grasps of the box (model
  frame: centred, 4 x 8 x 10 cm) at a point 1 cm below its top, from the view nearest
  straight down: in-plane angle 0 (closing across the 4 cm side, width 6 cm) and 90
  degrees (across the 8 cm side, width 9.5 cm), both stored at mu 0.2; every other entry
  has no force closure. No scene collisions."""
  import trimesh

  from graspjax import label_grid
  from test_sim_cli import BOX

  mesh = trimesh.creation.box(extents=BOX)
  for _ in range(5):
    mesh = mesh.subdivide()
  mesh.export(root / "models" / "000" / "nontextured.ply")
  views = label_grid.views(300)
  down = int(np.argmax(views[:, 2]))
  shape = (1, 300, 12, 4)
  scores = np.full(shape, -1.0, np.float32)
  offsets = np.zeros((*shape, 3), np.float32)
  offsets[..., 2] = 0.1
  offsets[..., 1] = 0.02
  for a, width in ((0, 0.06), (6, 0.095)):
    scores[0, down, a, 1] = 0.2
    offsets[0, down, a, 1] = (a * np.pi / 12, 0.02, width)
  (root / "grasp_label").mkdir()
  np.savez(root / "grasp_label" / "000_labels.npz", points=np.array([[0, 0, 0.04]], np.float32),
           offsets=offsets, scores=scores, collision=np.zeros(shape, bool))
  d = root / "collision_label" / "scene_0000"
  d.mkdir(parents=True)
  np.savez(d / "collision_labels.npz", arr_0=np.zeros(shape, bool))


def test_label_ceiling_on_the_box_scene_and_its_command(tmp_path, capsys):
  from graspjax.data.graspnet import GraspNetDataset
  from graspjax.sim import agreement

  root = tmp_path / "ds"
  make_box_dataset(root)
  _write_labels(root)
  ds = GraspNetDataset(root, "kinect")
  rows = ds.scene_grasps(0, 0, fric_coef_thresh=0.4).to_array()
  assert len(rows) == 2
  # the metric's own verdict decides what is executed: here it finds force closure at 0.4 for
  # the grasp across the 8 cm side only
  verdict = agreement.metric_verdicts(ds, 0, 0, rows).classes(0.4)
  assert verdict.tolist() == ["no_closure", "closure"]
  good = 1
  res = ceiling.label_ceiling(ds, [0], [0])
  assert res["sampled"] == 2 and res["metric_good"] == good
  assert set(res["table"]) == {"isolated", "clutter"}
  for setting in ("isolated", "clutter"):
    for mode in ("open", "grasp_width"):
      cell = res["table"][setting][mode]
      assert cell["attempts"] == good
      assert sum(cell["reasons"].values()) == good
      assert cell["reasons"]["ok"] == 1, (setting, mode, cell)
  # one object: alone and in its scene are the same execution
  assert res["table"]["isolated"] == res["table"]["clutter"]
  assert cli.main(["simulate-ceiling", "--dataset", str(root), "--camera", "kinect", "--scenes",
                   "0", "--frames", "1", "--quiet", "--out", str(tmp_path / "out")]) == 0
  saved = json.loads((tmp_path / "out" / "ceiling.json").read_text())
  assert saved["table"] == res["table"]
  text = (tmp_path / "out" / "ceiling.md").read_text()
  assert "| isolated | open |" in text and "| clutter | grasp_width |" in text
  assert "wrote" in capsys.readouterr().out
