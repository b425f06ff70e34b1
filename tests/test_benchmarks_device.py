"""experiments/benchmarks/device.py: the prepared accelerator script runs end to end in its
CPU smoke mode and writes one JSON with every section measured."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "experiments" / "benchmarks"))

import device  # noqa: E402


def test_peak_table():
  assert device.peak_bf16("NVIDIA H100 80GB HBM3") == 989e12
  assert device.peak_bf16("NVIDIA H200") == 989e12
  assert device.peak_bf16("NVIDIA A100-SXM4-40GB") == 312e12
  assert device.peak_bf16("cpu") is None


@pytest.mark.slow  # 57 s here; run with -m slow before touching experiments/benchmarks/device.py
def test_smoke_run_writes_every_section(tmp_path):
  out = tmp_path / "device.json"
  assert device.main(["--smoke", "--out", str(out)]) == 0
  r = json.loads(out.read_text())
  s = r["sections"]
  assert set(s) == {"fas", "detector", "train", "labels", "evaluator"}
  assert not any("error" in v or "skipped" in v for v in s.values()), s
  assert s["fas"]["ms_per_image"] > 0 and 0 < s["fas"]["covered_fraction"] <= 1
  for b in ("1", "2"):
    assert s["detector"]["batches"][b]["frames_per_s"] > 0
  assert s["detector"]["batches"]["1"]["latency_ms_p90"] >= s["detector"]["batches"]["1"]["latency_ms_median"] * 0.5
  step = s["train"]["batches"]["2"]
  assert step["xla_flops_per_step"] > 0 and step["images_per_s"] > 0
  assert step["mfu_bf16"] == "unknown" and s["train"]["peak_bf16_flops"] == "unknown"  # a CPU
  assert s["labels"]["share_of_train_step_standalone"] > 0
  ev = s["evaluator"]
  assert ev["seconds_per_scene_cold"] > 0 and ev["seconds_per_scene_warm"] > 0
  assert all(0 <= v["AP"] <= 100 for v in ev["scenes"].values())
