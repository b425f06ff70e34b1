"""graspjax/evaluation/report.py: the outcome breakdown of the scored grasps."""

from __future__ import annotations

import numpy as np

from graspjax.evaluation import report
from graspjax.evaluation.evaluator import ImageGrasps, SceneResult


def _image(obj, collision, empty, mu):
  n = len(obj)
  return ImageGrasps(np.zeros((n, 17), np.float32), np.asarray(obj), np.asarray(collision, bool),
                     np.asarray(empty, bool), np.asarray(mu, float))


def test_outcomes_count_every_scored_grasp_once():
  # 8 grasps over two objects: 2 collide, 1 empty, mu 0.3 / 0.7 / 1.1 / 2.0 (fails) / -1
  a = _image([0, 0, 1, 1], [True, False, False, False], [False, True, False, False],
             [-1, -1, 0.3, 0.7])
  b = _image([1, 0, 0, 1], [True, False, False, False], [False] * 4, [-1, 1.1, 2.0, -1])
  res = SceneResult(100, np.zeros((2, 50, 6)), [a, b], np.array([7, 9]), {})
  s = report.build_summary([res], "realsense", [0, 1])
  o = s["outcomes"]
  assert o["grasps"] == 8
  assert np.isclose(o["collision_rate"], 2 / 8) and np.isclose(o["empty_rate"], 1 / 8)
  assert np.isclose(o["fc@0.4"], 1 / 8) and np.isclose(o["fc@0.8"], 2 / 8)
  assert np.isclose(o["fc@1.2"], 3 / 8)
  text = report.format_table(s)
  assert "8 scored grasps: 25.0% collide, 12.5% empty" in text and "12.5% / 25.0% / 37.5%" in text
  assert report.outcomes({}) == {"grasps": 0}
