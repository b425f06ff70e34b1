"""The results book's queue: entries run once per commit, publish atomically with their
provenance, resume after a failure, and name every canonical study that exists."""

import json
import sys

import pytest

from experiments.book import queue


@pytest.fixture
def fake_book(tmp_path, monkeypatch):
  """A queue of two small commands writing into their workdirs, results under tmp_path."""
  script = ("import json, pathlib, sys; d = pathlib.Path(sys.argv[1]); d.mkdir(parents=True, "
            "exist_ok=True); (d / 'results.json').write_text(json.dumps({'AP': float(sys.argv[2])}))")
  entries = (
    queue.Entry("first_tiny", (sys.executable, "-c", script, "{workdir}", "1.5"),
                ("results.json", "plots?"), "a claim"),
    queue.Entry("second_tiny", (sys.executable, "-c", script, "{workdir}", "2.5"),
                ("results.json",), "another claim"),
  )
  monkeypatch.setattr(queue, "ENTRIES", entries)
  monkeypatch.setattr(queue, "RESULTS", tmp_path / "results")
  monkeypatch.setattr(queue, "RUNS", tmp_path / "runs")
  return tmp_path


def test_each_entry_runs_once_per_commit_with_its_provenance(fake_book):
  commit = queue.head_commit()
  assert [queue.state(e, commit) for e in queue.ENTRIES] == ["missing", "missing"]
  assert queue.run_queue(allow_dirty=True, log=lambda *_: None) == 0
  for e, ap in zip(queue.ENTRIES, (1.5, 2.5)):
    folder = fake_book / "results" / e.name
    assert json.loads((folder / "results.json").read_text()) == {"AP": ap}
    prov = json.loads((folder / "provenance.json").read_text())
    assert prov["commit"] == commit and prov["name"] == e.name and prov["wall_s"] >= 0
    assert prov["machine"]["cores"] >= 1 and "cpu_s" in prov
    assert str(fake_book) not in prov["command"]  # commands are written relative to the repo
    assert queue.state(e, commit) == "done"
  ran = []
  assert queue.run_queue(allow_dirty=True, log=ran.append) == 0
  assert ran == ["[book] 0 entries run at " + commit[:12]]
  # an entry done at another commit is stale and runs again
  (fake_book / "results" / "first_tiny" / "provenance.json").write_text(json.dumps({"commit": "0" * 40}))
  assert queue.state(queue.ENTRIES[0], commit) == "stale"
  assert queue.status_lines(commit)[1].split()[:2] == ["stale", "first_tiny"]


def test_a_failed_entry_publishes_nothing_and_keeps_the_earlier_results(fake_book, monkeypatch):
  assert queue.run_queue(allow_dirty=True, log=lambda *_: None) == 0
  folder = fake_book / "results" / "first_tiny"
  before = (folder / "provenance.json").read_text()
  failing = queue.Entry("first_tiny", (sys.executable, "-c", "raise SystemExit(3)"), ("results.json",), "")
  with pytest.raises(RuntimeError, match="first_tiny: the command exited with 3"):
    queue.run_entry(failing, "f" * 40, log=lambda *_: None)
  assert (folder / "provenance.json").read_text() == before
  # a command that exits 0 without its outputs is refused, and nothing is half-replaced
  silent = queue.Entry("first_tiny", (sys.executable, "-c", "pass"), ("missing.json",), "")
  with pytest.raises(FileNotFoundError, match="without writing missing.json"):
    queue.run_entry(silent, "f" * 40, log=lambda *_: None)
  assert (folder / "provenance.json").read_text() == before
  assert sorted(p.name for p in folder.parent.iterdir()) == ["first_tiny", "second_tiny"]


def test_the_canonical_entries_name_studies_that_exist():
  names = [e.name for e in queue.ENTRIES]
  assert len(names) == len(set(names)) and "main_small" in names
  for e in queue.ENTRIES:
    assert e.claim
    study = next(a for a in e.argv if a.startswith("experiments/configs/"))
    assert (queue.ROOT / study.split(":")[0]).is_file(), study
  with pytest.raises(KeyError, match="no canonical entry 'nope'"):
    queue.entry("nope")
