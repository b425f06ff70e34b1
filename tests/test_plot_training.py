"""experiments/analysis/plot_training.py: reads train workdirs' metrics.jsonl, plots, tabulates."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
_spec = importlib.util.spec_from_file_location("plot_training", ROOT / "experiments" / "analysis" / "plot_training.py")
plot_training = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(plot_training)


def _run(tmp_path, name, records):
  d = tmp_path / name
  d.mkdir()
  (d / "metrics.jsonl").write_text("\n".join(json.dumps(r) for r in records) + "\n")
  return d


def test_table_and_png(tmp_path, capsys):
  ev = {"kind": "eval", "step": 500, "split": "test_seen", "loss": 0.1, "precision@1": 0.6,
        "precision@5": 0.5, "precision@10": 0.4, "recall@10": 0.3, "chance_precision": 0.2}
  run = _run(tmp_path, "a", [{"kind": "train", "step": s, "loss": 1.0 / s} for s in (10, 20)] + [ev])
  out = tmp_path / "c.png"
  assert plot_training.main([str(run), "--out", str(out), "--labels", "rgb"]) == 0
  text = capsys.readouterr().out
  assert "| rgb | 500 | test_seen | 0.1000 | 0.600 | 0.500 | 0.400 | 0.300 | 0.200 | 3.0 |" in text
  assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_bad_inputs_name_the_file(tmp_path, capsys):
  assert plot_training.main([str(tmp_path / "nope"), "--out", str(tmp_path / "x.png")]) == 2
  assert "nope/metrics.jsonl: missing" in capsys.readouterr().err
  bad = _run(tmp_path, "bad", [])
  (bad / "metrics.jsonl").write_text("{not json\n")
  with pytest.raises(ValueError, match=r"metrics.jsonl:1: not a JSON object"):
    plot_training.read_metrics(bad)
  assert not (tmp_path / "x.png").exists()
