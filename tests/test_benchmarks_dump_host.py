"""experiments/benchmarks/dump_host.py: the dump's host side is timed per frame (decoding
against the rest) and its reader pool at each thread count, with the views every count
reads checked equal to one thread's."""

from __future__ import annotations

import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "experiments" / "benchmarks"))

import dump_host  # noqa: E402


def test_dump_host_times_decoding_the_rest_and_the_readers(tiny_dataset, tmp_path, capsys):
  out = tmp_path / "host.json"
  assert dump_host.main([str(tiny_dataset), "--camera", "kinect", "--frames", "4", "--reps", "1",
                         "--readers", "1,2", "--out", str(out)]) == 0
  report = json.loads(capsys.readouterr().out)
  assert report == json.loads(out.read_text())
  assert report["frame_hw"] == [90, 160] and report["frames"] == 4
  ms = report["per_frame_one_thread"]
  assert ms["decode_ms"] > 0 and ms["load_views_ms"] > 0
  assert set(report["readers_frames_per_s"]) == {"1", "2"}
  assert report["readers_speedup_over_one"]["1"] == 1.0
  assert report["views_equal_every_count"] is True
  assert report["beyond_decode_within_goal"] == (ms["beyond_decode_ms"] <= 5.0)


def test_views_differing_in_one_pixel_are_not_the_same():
  import numpy as np

  a = (np.zeros((2, 2)), None, np.ones(3))
  b = (np.zeros((2, 2)), None, np.ones(3))
  assert dump_host._same_views(a, b)
  b[0][1, 1] = 1e-7
  assert not dump_host._same_views(a, b)
