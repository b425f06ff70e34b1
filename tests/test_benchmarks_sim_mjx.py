"""experiments/benchmarks/sim_mjx.py: C MuJoCo is timed on a benchmark scene and every MJX
implementation asked for is either timed against it or reported with the error that
stopped it (here, without mujoco-mjx installed: an import error), never silently dropped."""

from __future__ import annotations

import json
import sys
from pathlib import Path


sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "experiments" / "benchmarks"))

import sim_mjx  # noqa: E402


def test_sim_mjx_reports_c_speed_and_each_implementation(tiny_dataset, capsys):
  assert sim_mjx.main(["--dataset", str(tiny_dataset), "--camera", "kinect", "--scene", "100",
                       "--steps", "3", "--batch", "2", "--impl", "jax,warp"]) == 0
  report = json.loads(capsys.readouterr().out)
  assert report["c_steps_per_second"] > 0 and report["steps"] == 3 and report["batch"] == 2
  assert [r["impl"] for r in report["mjx"]] == ["jax", "warp"]
  for r in report["mjx"]:
    assert ("error" in r) != ("steps_per_second" in r), r
    if "steps_per_second" in r:
      assert r["speedup_vs_c"] > 0 and r["max_qpos_difference"] >= 0
