"""The results book's queue: entries run once per commit, publish atomically with their
provenance, resume after a failure, and name every canonical study that exists."""

import json
import subprocess
import sys

import numpy as np
import pytest

from experiments.book import queue, write
from graspjax.sweep import stages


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
    if e.argv[:3] == ("python", "-m", "experiments.book.robot"):
      continue  # the robot entry plans study_main (test_the_robot_entry_...)
    study = next(a for a in e.argv if a.startswith("experiments/configs/"))
    assert (queue.ROOT / study.split(":")[0]).is_file(), study
  with pytest.raises(KeyError, match="no canonical entry 'nope'"):
    queue.entry("nope")


# ------------------------------------------------------------------------ the book


def _trial(labels: dict, base: float, rng, scenes=(100, 101, 102), frames=(0, 16, 32, 48),
           splits=("seen", "similar", "novel")) -> dict:
  """A sweep trial record with per-image tables: AP around ``base`` on every split."""
  images, metrics = {}, {}
  for i, split in enumerate(splits):
    ap = np.clip(base - 3 * i + rng.normal(0, 2, (len(scenes), len(frames))), 0, 100)
    table = {"scenes": [s + 30 * i for s in scenes], "frames": list(frames)}
    for m in ("AP", "AP0.8", "AP0.4"):
      table[m] = ap.tolist()
    images[split] = table
    metrics[split] = {m: float(ap.mean()) for m in ("AP", "AP0.8", "AP0.4")}
  name = "__".join(f"{k}={v}" for k, v in labels.items())
  return {"trial": name, "labels": labels, "metrics": metrics, "images": images}


@pytest.fixture
def published(tmp_path):
  """A published main_small (the AVN with the paper's search far above GG-CNN, level with
  Fang; the default search above it) and nothing else."""
  rng = np.random.default_rng(0)
  trials = []
  for camera in ("realsense", "kinect"):
    for method, base in ((write.AVN_PAPER, 20.0), (write.RANDOM_PAPER, 2.0), ("GG-CNN", 8.0),
                         ("Fang et al. (point cloud)", 20.0), (write.AVN, 26.0)):
      for seed in range(3):
        trials.append(_trial({"camera": camera, "method": method, "seed": str(seed)}, base, rng))
  folder = tmp_path / "results" / "main_small"
  folder.mkdir(parents=True)
  (folder / "results.json").write_text(json.dumps({"study": "main_small", "trials": trials}))
  prov = {"commit": "a" * 40, "command": "graspjax sweep experiments/configs/study_main.py:small",
          "wall_s": 7200, "cpu_s": 14400, "machine": {"cores": 2, "cpu": "test CPU", "memory_gib": 24},
          "stage_versions": stages.stage_versions()}
  (folder / "provenance.json").write_text(json.dumps(prov))
  return write.load_entries(tmp_path / "results")


def test_the_book_states_verdicts_from_the_intervals(published, tmp_path):
  text = write.render(published, bench_dir=tmp_path / "no_benchmarks")
  assert text.startswith("# Results\n\n**Every number here was measured on graspjax's synthetic benchmark")
  assert f"Every table comes from commit `{'a' * 12}`." in text
  lines = text.splitlines()
  claim = {l.split(":")[0] + ":" + l.split(":")[1]: l for l in lines if l.startswith("- ") and " above " in l}
  avn = write.AVN_PAPER
  assert claim[f"- realsense: {avn} above GG-CNN"].endswith("**supported**")
  assert claim[f"- kinect: {avn} above {write.RANDOM_PAPER}"].endswith("**supported**")
  assert "inconclusive" in claim[f"- realsense: {avn} above Fang et al. (point cloud)"]
  assert claim["- kinect: beyond the paper, the default search (occlusion-aware) above the "
               "paper's"].endswith("**supported**")
  # Table I: the paper's RGBD-Grasp beside the paper's search, the default in a row of its own
  rgbd = next(l for l in lines if l.startswith(f"| {avn} |"))
  assert "| 27.98 |" not in rgbd and "| 28.0 |" in rgbd  # the paper's RealSense seen, 27.98
  default = next(l for l in lines if l.startswith(f"| {write.AVN} |"))
  assert default.split("|")[2].strip() == "-"
  # the paper's numbers beside ours, the pending entries with their commands
  row = next(l for l in lines if l.startswith("| GG-CNN |"))
  assert "| 15.5 |" in row and "| 13.3 |" in row  # Table I, RealSense seen and similar
  assert "`python -m experiments.book queue --only cross_small` makes it" in text
  assert "4.0 CPU-hours, 2.0 h wall on 2 cores of test CPU" in text
  # the stage versions it was made with still hold; a bump says so
  bumped = {**published["main_small"].provenance, "stage_versions": {"train": 0}}
  published["main_small"].provenance = bumped
  assert f"**Stage versions changed since these runs** (train 0 -> {stages.TrainStage.version})" in write.render(published)


def test_a_difference_of_identical_rows_is_zero_and_a_drop_pairs_seeds(published):
  e = published["main_small"]
  avn = e.select("mean", camera="kinect", method="AVN(RGB)+FAS")
  assert [r["seed"] for r in avn] == ["0", "1", "2"]
  d = write.difference(avn, avn)
  assert d.seeds and d.value == d.lo == d.hi == 0.0
  assert write.verdict(d) == "inconclusive (the interval holds 0)"
  gg = e.select("mean", camera="kinect", method="GG-CNN")
  drops = write.drop(avn, gg)
  assert len(drops) == 3
  np.testing.assert_allclose(drops[0]["AP"], avn[0]["AP"] - gg[0]["AP"])
  assert write.verdict(write.difference(drops, [dict(r, AP=0.0, _images=[
    {**t, "AP": np.zeros_like(np.asarray(t["AP"])).tolist()} for t in r["_images"]]) for r in drops])) == "supported"
  assert write.verdict(None) == "not measured"


def test_results_md_is_the_book_written_from_its_data():
  """experiments/RESULTS.md is generated: regenerate it and compare (never edit it by hand:
  run ``python -m experiments.book write``)."""
  assert write.BOOK.read_text() == write.render(), \
    "experiments/RESULTS.md differs from its data: run python -m experiments.book write"


def test_a_pinned_commit_runs_in_its_own_worktree(fake_book):
  parent = queue.git("rev-parse", "HEAD")  # HEAD's own worktree (a clone may hold one commit)
  script = ("import json, os, pathlib, sys; d = pathlib.Path(sys.argv[1]); d.mkdir(parents=True, "
            "exist_ok=True); (d / 'results.json').write_text(json.dumps({'cwd': os.getcwd()}))")
  queue.ENTRIES = (queue.Entry("first_tiny", (sys.executable, "-c", script, "{workdir}"), ("results.json",), "c"),)
  try:
    assert queue.run_queue(commit="HEAD", log=lambda *_: None) == 0
    tree = fake_book / "runs" / parent[:12] / "tree"
    assert queue.git("-C", str(tree), "rev-parse", "HEAD") == parent
    published = fake_book / "results" / "first_tiny"
    assert json.loads((published / "results.json").read_text())["cwd"] == str(tree)
    assert json.loads((published / "provenance.json").read_text())["commit"] == parent
    assert queue.state(queue.ENTRIES[0], parent) == "done"
    assert queue.status_lines(parent)[0].startswith(f"HEAD {parent[:12]}")
  finally:
    subprocess.run(["git", "worktree", "remove", "--force", str(fake_book / "runs" / parent[:12] / "tree")],
                   cwd=queue.ROOT, capture_output=True, check=False)


def test_an_entry_runs_its_before_commands_first(fake_book):
  script = ("import pathlib, sys; d = pathlib.Path(sys.argv[1]); d.mkdir(parents=True, exist_ok=True); "
            "f = d / 'results.json'; f.write_text((f.read_text() if f.exists() else '') + sys.argv[2])")
  step = lambda tag: (sys.executable, "-c", script, "{workdir}", tag)  # noqa: E731
  queue.ENTRIES = (queue.Entry("first_tiny", step("main"), ("results.json",), "c", (step("a"), step("b"))),)
  assert queue.run_queue(allow_dirty=True, log=lambda *_: None) == 0
  published = fake_book / "results" / "first_tiny"
  assert (published / "results.json").read_text() == "abmain"
  assert json.loads((published / "provenance.json").read_text())["command"].count(" && ") == 2
  failing = queue.Entry("first_tiny", step("main"), ("results.json",), "c",
                        ((sys.executable, "-c", "raise SystemExit(4)"),))
  with pytest.raises(RuntimeError, match="exited with 4"):
    queue.run_entry(failing, "e" * 40, log=lambda *_: None)


def test_the_robot_entry_runs_the_main_tables_trained_detectors(tmp_path, monkeypatch):
  """Every protocol x detector x seed is one simulate-protocol run; the trained ones read the
  main table's RealSense model of their seed from the stage store (planned, not built)."""
  from experiments.book import robot
  from graspjax.sweep import keys

  monkeypatch.setattr(keys, "dataset_digest", lambda path: "d" * 16)
  stages = tmp_path / "stages"
  todo = robot.runs(stages, tmp_path / "robot")
  assert len(todo) == 2 * (len(robot.TRAINED) + len(robot.UNTRAINED)) * 3
  ckpts = robot.checkpoints(stages)
  for protocol, row, seed, cmd in todo:
    assert cmd[cmd.index("--seed") + 1] == str(seed) and cmd[cmd.index("--protocol") + 1] == protocol
    if (row, seed) in ckpts:  # trained: its own seed's model
      assert cmd[cmd.index("--checkpoint") + 1] == str(ckpts[row, seed])
    else:
      assert "--image-wh" in cmd and "--checkpoint" not in cmd
  keys_by_seed = {str(ckpts["AVN(RGB)+FAS", s]) for s in (0, 1, 2)}
  assert len(keys_by_seed) == 3 and all(k.startswith(str(stages / "train-")) for k in keys_by_seed)
  assert robot.main(["--stages", str(stages), "--workdir", str(tmp_path / "robot")]) == 1  # no models


def _publish(root, name: str, trials: list[dict]) -> None:
  folder = root / "results" / name
  folder.mkdir(parents=True)
  (folder / "results.json").write_text(json.dumps({"study": name, "trials": trials}))
  (folder / "provenance.json").write_text(json.dumps({"commit": "b" * 40, "command": "c"}))


def test_defaults_are_chosen_on_the_validation_rows(tmp_path):
  """The defaults section reads the studies' val rows: a clear lead switches the default (and
  says the code still uses the old one), a lead within noise keeps it, a study scored
  without val says so, and an entry not published is pending."""
  assert write.default_friction_row() == "0.4" and write.default_fas_grid_row() == "paper"
  assert write.default_occlusion_row() == "paper grid, t = 4 cm"  # detector.DEFAULT_FAS
  rng = np.random.default_rng(1)
  splits = ("seen", "similar", "novel", "val")

  def friction_trials(lead):
    return [_trial({"friction": f, "seed": str(seed)}, base, rng, splits=splits)
            for f, base in (("0.2", 10.0), ("0.4", 12.0), ("0.8", 12.0 + lead)) for seed in range(3)]

  def line(entries):
    text = write.render(entries, bench_dir=tmp_path / "none")
    section = text.split("## Defaults chosen on the validation scenes")[1].split("## ")[0]
    return {row.split(" | ")[0].strip("| "): row for row in section.splitlines()
            if row.startswith("| ") and not row.startswith("| setting")}

  _publish(tmp_path / "clear", "ablation_friction_small", friction_trials(8.0))
  _publish(tmp_path / "clear", "ablation_fas_small",  # scored without the val split
           [_trial({"fas_grid": g, "seed": "0"}, 10.0, rng) for g in ("paper", "coarse")])
  rows = line(write.load_entries(tmp_path / "clear" / "results"))
  assert "**switch to 0.8**: it leads the default by +" in rows["friction"]
  assert "the code still uses 0.4" in rows["friction"]
  assert "no validation rows" in rows["fas_grid"]
  assert "| pending |" in rows["fas"]
  _publish(tmp_path / "noise", "ablation_friction_small", friction_trials(0.3))
  rows = line(write.load_entries(tmp_path / "noise" / "results"))
  assert "| keep 0.4: " in rows["friction"], rows["friction"]
  with pytest.raises(KeyError, match="not among"):
    write.choose_default({"0.2": []}, "0.4")


def test_an_ablation_row_is_compared_with_the_reference_of_its_own_camera(tmp_path):
  """Two cameras: each row's difference pairs its images with its own camera's reference row
  (the same scenes and frames), never with the other camera's."""
  rng = np.random.default_rng(2)
  off, on = write.study_occlusion.VARIANTS[0][0], "paper grid, t = 4 cm"
  trials = [_trial({"camera": camera, "fas": fas, "seed": str(seed)}, base + lead, rng)
            for camera, base in (("realsense", 30.0), ("kinect", 10.0))
            for fas, lead in ((off, 0.0), (on, 5.0)) for seed in range(3)]
  _publish(tmp_path, "occlusion_small", trials)
  text = write.render(write.load_entries(tmp_path / "results"), bench_dir=tmp_path / "none")
  section = text.split("### occlusion-aware FAS")[1].split("### ")[0]
  for camera in ("realsense", "kinect"):
    row = next(l for l in section.splitlines() if l.startswith(f"| camera={camera}, fas={on} |"))
    lead = float(row.split("|")[3].split("[")[0])
    assert 3.0 < lead < 7.0, row
    ref = next(l for l in section.splitlines() if l.startswith(f"| camera={camera}, fas={off} |"))
    assert ref.endswith("| reference |")


def test_the_plan_counts_a_shared_stage_once_and_times_stages_by_their_kind(tmp_path):
  from experiments.book import plan

  listing = ("study s: 2 trials\n  a\n    [done] tables-1  {}\n    [todo] train-2  {}\n"
             "    [todo] dump-3  {}\n  b\n    [todo] train-2  {}\n    [todo] dump-4  {}\n")
  first = queue.parse_dry_run(listing)
  assert first == {"tables-1": True, "train-2": False, "dump-3": False, "dump-4": False}
  second = queue.parse_dry_run("    [done] train-2  {}\n    [todo] dump-5  {}\n    [todo] noisy-6  {}\n")
  for key, seconds in (("train-a", 400), ("train-b", 600), ("dump-c", 100)):
    (tmp_path / key).mkdir()
    (tmp_path / key / "result.json").write_text(json.dumps({"seconds": seconds}))
  (tmp_path / "dump-d").mkdir()  # unfinished: no result.json
  seconds = plan.median_seconds(tmp_path)
  assert seconds == {"train": 500.0, "dump": 100.0}
  rows = plan.tally([("one", first), ("two", second), ("robot", None)], seconds)
  assert rows[0] == {"name": "one", "todo": {"train": 1, "dump": 2}, "estimate_s": 700.0}
  # train-2 is the first entry's; a noisy stage has no finished stage to time it by
  assert rows[1] == {"name": "two", "todo": {"dump": 1, "noisy": 1}, "estimate_s": None}
  assert rows[2]["todo"] is None
  text = "\n".join(plan.lines(rows, seconds, "c" * 40))
  assert "one" in text and "1 train, 2 dump: 0.2 h" in text and "?" in text


def test_status_shows_the_stores_finished_stages_and_where_each_unfinished_training_is(fake_book):
  commit = queue.git("rev-parse", "HEAD")
  _, store = queue.workdirs(commit, queue.ENTRIES[0])
  assert queue.store_lines(store) == [f"store {store}: empty"]
  for key in ("tables-a1", "train-b2", "train-c3"):
    (store / key).mkdir(parents=True)
    (store / key / "result.json").write_text(json.dumps({"seconds": 1.0}))
  running = store / "train-d4"
  (running / "run").mkdir(parents=True)
  (running / "spec.json").write_text(json.dumps({"config": {"train": {"steps": 1500}}}))
  (running / "run" / "metrics.jsonl").write_text(
    json.dumps({"kind": "train", "step": 20}) + "\n" + json.dumps({"kind": "eval", "step": 40})
    + "\n" + '{"kind": "train", "st')  # the line the trainer is writing
  (store / "train-e5").mkdir()  # started, nothing logged yet
  (store / "dump-f6").mkdir()
  lines = queue.store_lines(store)
  assert lines[0] == f"store {store}: finished tables 1, train 2; unfinished 3"
  assert lines[1:] == ["    dump-f6", "    train-d4  (step 40 of 1500)", "    train-e5"]
  assert queue.status_lines(commit)[-4:] == lines


def test_an_entry_records_what_its_parts_took_and_the_book_counts_a_shared_stage_once(
    tmp_path, monkeypatch):
  """The provenance's cost is the store's stage seconds (not the last run's wall time, which
  misses stages an earlier, stopped run finished); the book's cost section sums each stage
  once, by the first entry in queue order that lists it."""
  store = tmp_path / "stages"
  for key, seconds in (("train-a", 900.0), ("dump-b", 60.0), ("dump-c", 40.0)):
    (store / key).mkdir(parents=True)
    (store / key / "result.json").write_text(json.dumps({"seconds": seconds}))
  (store / "dump-d").mkdir()  # listed but unfinished: no seconds
  assert queue.stage_seconds({"train-a", "dump-b", "dump-d"}, store) == {
    "dump-b": 60.0, "dump-d": None, "train-a": 900.0}
  (store / "train-a" / "run").mkdir()
  (store / "train-a" / "run" / "environment.jsonl").write_text('{"cpu": "x"}\n')
  assert queue.resumed_stages({"train-a", "dump-b"}, store) == []  # one start
  (store / "train-a" / "run" / "environment.jsonl").write_text('{"cpu": "x"}\n' * 2)
  assert queue.resumed_stages({"train-a", "dump-b"}, store) == ["train-a"]  # a stop, a resume
  # an entry that is not a sweep: the seconds of the files its ``timed`` glob finds
  monkeypatch.setattr(queue, "ROOT", tmp_path)
  monkeypatch.setattr(queue, "RUNS", type(queue.RUNS)("runs"))
  robot = queue.entry("robot_small")
  work = tmp_path / "runs" / ("e" * 12) / "robot_small"
  for i, seconds in enumerate((100.0, 250.5)):
    (work / "single" / "avn" / f"seed_{i}").mkdir(parents=True)
    (work / "single" / "avn" / f"seed_{i}" / "protocol.json").write_text(
      json.dumps({"seconds": seconds}))
  assert queue.entry_cost(robot, "e" * 40, None) == {"cost_s": 350.5, "cost_parts": 2}

  rng = np.random.default_rng(4)
  trials = [_trial({"method": "AVN(RGB)+FAS", "seed": "0"}, 20.0, rng)]
  for name, stage_s in (("main_small", {"train-a": 900.0, "dump-b": 60.0}),
                        ("cross_small", {"train-a": 900.0, "dump-c": 40.0})):
    _publish(tmp_path, name, trials)
    prov = tmp_path / "results" / name / "provenance.json"
    prov.write_text(json.dumps({**json.loads(prov.read_text()), "stage_s": stage_s,
                                "cost_s": sum(stage_s.values()), "resumed": ["train-a"]}))
  text = write.render(write.load_entries(tmp_path / "results"), bench_dir=tmp_path / "none")
  assert ("Its stages (1 train, 1 dump) took 0.3 h of stage time, some shared with other "
          "entries (the cost section counts each once); 1 of them was stopped and resumed"
          in text)
  assert "counts only the run that finished it (1 here: the total is a lower bound)" in text
  section = text.split("## What the book cost")[1].split("## ")[0]
  rows = {r.split(" | ")[0].strip("| `"): r for r in section.splitlines() if r.startswith("| ")}
  assert rows["main_small"].startswith("| `main_small` | 1 train, 1 dump | 0.3 |")
  assert rows["cross_small"].startswith("| `cross_small` | 1 dump | 0.0 |")  # train-a: main's
  assert rows["total"].startswith("| total |  | 0.3 |")
  robot = tmp_path / "results" / "robot_small"  # an older provenance: no stage times
  robot.mkdir()
  (robot / "results.json").write_text(json.dumps({"study": "robot_small", "pooled": []}))
  (robot / "provenance.json").write_text(json.dumps({"commit": "b" * 40, "command": "c"}))
  text = write.render(write.load_entries(tmp_path / "results"), bench_dir=tmp_path / "none")
  assert "Left out, published without stage times: `robot_small`." in text


def test_a_default_study_run_with_other_stage_versions_says_to_rerun_it(tmp_path):
  rng = np.random.default_rng(3)
  trials = [_trial({"friction": f, "seed": str(seed)}, base, rng, splits=("seen", "val"))
            for f, base in (("0.4", 12.0), ("0.8", 20.0)) for seed in range(3)]
  _publish(tmp_path, "ablation_friction_small", trials)
  prov = tmp_path / "results" / "ablation_friction_small" / "provenance.json"
  prov.write_text(json.dumps({**json.loads(prov.read_text()), "stage_versions": {"train": 0}}))
  text = write.render(write.load_entries(tmp_path / "results"), bench_dir=tmp_path / "none")
  row = next(l for l in text.splitlines() if l.startswith("| friction |"))
  assert (f"ran before stage versions changed (train 0 -> {stages.TrainStage.version}), so rerun "
          f"it to choose; on its rows: **switch to 0.8**") in row
