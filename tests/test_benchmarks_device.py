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


def test_device_counts_and_out_of_memory():
  assert device._device_counts(1) == [1]
  assert device._device_counts(2) == [1, 2]
  assert device._device_counts(8) == [1, 2, 4, 8]
  assert device._device_counts(6) == [1, 2, 4, 6]
  assert device._device_counts(8, most=2) == [1, 2] and device._device_counts(1, most=2) == [1]
  assert device._is_oom(RuntimeError("RESOURCE_EXHAUSTED: Out of memory while trying to allocate"))
  assert not device._is_oom(ValueError("Incompatible shapes for broadcasting"))


@pytest.mark.slow  # 130 s here; run with -m slow before touching experiments/benchmarks/device.py
def test_smoke_run_writes_every_section(tmp_path):
  out = tmp_path / "device.json"
  assert device.main(["--smoke", "--out", str(out)]) == 0
  r = json.loads(out.read_text())
  s = r["sections"]
  assert list(s) == list(device.SECTIONS)
  assert not any("error" in v or "skipped" in v for v in s.values()), s
  assert s["fas"]["ms_per_image"] > 0 and 0 < s["fas"]["covered_fraction"] <= 1
  rs = s["realsense"]
  assert rs["camera"] == "realsense" and rs["fx_px"] > s["fas"]["fx_px"]
  assert rs["ms_per_image"] > 0 and rs["ms_per_image_over_kinect"] > 0
  assert rs["candidates"] == s["fas"]["candidates"]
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
  aug = s["augment"]
  assert aug["record_wh"] == list(device.SMOKE.store_wh)
  assert aug["batch"] == device.SMOKE.augment_batch
  assert min(aug["images_per_s"].values()) > 0 and aug["augment_alone_ms"] > 0
  assert aug["device_augment_overhead"] > -1 and aug["first_loss_rel_diff"] <= 1e-5  # float32
  feed = s["store_feed"]
  assert min(feed["images_per_s"].values()) > 0 and feed["pipeline_alone_images_per_s"] > 0
  assert feed["workers"] >= 1 and feed["fed_over_resident"] > 0
  assert feed["table_rows"] == 2 * 16 * 10
  rows = s["scaling"]["devices"]
  assert list(rows) == [str(n) for n in device._device_counts(r["device_count"], 2)]
  assert rows["1"]["efficiency"] == 1.0 and min(v["images_per_s"] for v in rows.values()) > 0
  d = s["dump"]
  assert d["frames"] == device.SMOKE.dump_frames and min(d["frames_per_s"].values()) > 0
  assert d["dump_share_of_fused"] > 0
  mem = s["memory"]
  assert mem["train_step"]["memory_stats_before"] == "unavailable on cpu"
  assert mem["train_step"]["xla_memory_analysis"]["total"] > 0
  store = mem["label_store"]
  assert store["row_bytes"] == 19 and store["array_bytes_total"] == store["projected_bytes"]
  big = mem["largest_batch"]
  assert big["largest_that_ran"] == device.SMOKE.max_batch_cap and big["reached_cap"]
  assert list(big["tries"]) == ["2", "4"]
