"""Paired bootstrap interval of a difference between two sweep cells."""

import numpy as np
import pytest

from graspjax.sweep.results import bootstrap_interval, difference_interval


def _table(values, scenes=(100, 101, 102), frames=(0, 16, 32, 48)):
  return {"scenes": list(scenes), "frames": list(frames), "AP": np.asarray(values).tolist()}


def test_a_shared_image_effect_cancels_in_the_paired_difference():
  rng = np.random.default_rng(0)
  image = rng.uniform(0, 40, (3, 4))  # hard and easy images: both methods feel them
  a = [[_table(image + 2.0 + rng.normal(0, 0.1, (3, 4)))] for _ in range(2)]
  b = [[_table(image)] for _ in range(2)]
  d, lo, hi = difference_interval(a, b)
  assert d == pytest.approx(np.mean([np.mean(g[0]["AP"]) for g in a]) - image.mean())
  assert 1.8 < lo < d < hi < 2.2  # tight: the image variation cancels
  # unpaired, the two cells' own intervals overlap although A beats B on every image
  lo_a, hi_a = bootstrap_interval(a)
  lo_b, hi_b = bootstrap_interval(b)
  assert lo_a < hi_b


def test_the_difference_of_a_cell_with_itself_is_zero_and_other_images_are_refused():
  rng = np.random.default_rng(1)
  g = [[_table(rng.uniform(0, 40, (3, 4)))]]
  assert difference_interval(g, g) == (0.0, 0.0, 0.0)
  other = [[_table(rng.uniform(0, 40, (3, 4)), frames=(0, 8, 16, 24))]]
  with pytest.raises(ValueError, match="different images"):
    difference_interval(g, other)


def test_the_seed_interval_equals_the_image_interval_when_every_seed_agrees():
  from graspjax.sweep.results import seed_difference_interval

  rng = np.random.default_rng(4)
  image = rng.uniform(0, 40, (2, 3, 4))  # per split
  a = [[_table(image[i] + 1.5 + rng.normal(0, 1, (3, 4)))] for i in range(2)]
  b = [[_table(image[i])] for i in range(2)]
  three = lambda g: [[x[0]] * 3 for x in g]  # noqa: E731  (three identical seeds)
  np.testing.assert_allclose(seed_difference_interval(three(a), three(b)), difference_interval(a, b),
                             rtol=1e-12)


def test_the_seed_interval_matches_a_loop_and_widens_when_seeds_disagree():
  from graspjax.sweep.results import seed_difference_interval

  rng = np.random.default_rng(5)
  image = rng.uniform(0, 40, (3, 4))
  shifts = (0.5, 2.0, 6.0)  # three trainings that disagree on the size of the gain
  a = [[_table(image + d + rng.normal(0, 0.5, (3, 4))) for d in shifts]]
  b = [[_table(image) for _ in shifts]]
  d, lo, hi = seed_difference_interval(a, b, samples=400, seed=7)
  # the obviously-correct twin: the same draws, one resample at a time
  r, rs = np.random.default_rng(7), np.random.default_rng([7, 1])
  seeds = rs.integers(0, 3, (400, 3))
  scenes, frames = r.integers(0, 3, (400, 3)), r.integers(0, 4, (400, 3, 4))
  diff = [np.asarray(x["AP"]) - np.asarray(y["AP"]) for x, y in zip(a[0], b[0])]
  stats = [np.mean([np.mean([diff[j][scenes[k, i], frames[k, i, f]] for i in range(3) for f in range(4)])
                    for j in seeds[k]]) for k in range(400)]
  np.testing.assert_allclose((lo, hi), np.quantile(stats, [0.025, 0.975]), rtol=1e-12)
  assert d == pytest.approx(np.mean(diff))
  _, ilo, ihi = difference_interval(a, b, samples=400, seed=7)
  assert hi - lo > 3 * (ihi - ilo)  # the images alone cannot see the trainings' spread
  with pytest.raises(ValueError, match="different numbers of seeds"):
    seed_difference_interval(a, [b[0][:2]])


def test_the_paired_difference_script_splits_labels_holding_equals_and_filters_rows():
  import importlib.util
  from pathlib import Path

  spec = importlib.util.spec_from_file_location(
    "paired_difference", Path(__file__).resolve().parents[1] / "experiments" / "analysis" / "paired_difference.py")
  script = importlib.util.module_from_spec(spec)
  spec.loader.exec_module(script)
  rows = {"paper grid, t = 4 cm", "paper grid, no occlusion", "x"}
  assert script.split_pair("paper grid, t = 4 cm=paper grid, no occlusion", rows) == (
    "paper grid, t = 4 cm", "paper grid, no occlusion")
  with pytest.raises(SystemExit, match="no split gives two rows"):
    script.split_pair("paper grid, t = 4 cm=y", rows)
  with pytest.raises(SystemExit, match="expected A=B"):
    script.split_pair("x", rows)
  trials = [{"labels": {"noise": "0.01", "modality": "rgb"}}, {"labels": {"noise": "0", "modality": "rgb"}}]
  assert script.select(trials, ["noise=0.01"]) == trials[:1]
  with pytest.raises(SystemExit, match="no trial matches"):
    script.select(trials, ["noise=0.5"])


def test_the_paired_difference_script_pairs_the_same_trials_across_workdirs(tmp_path, capsys):
  import importlib.util
  import json
  from pathlib import Path

  spec = importlib.util.spec_from_file_location(
    "paired_difference", Path(__file__).resolve().parents[1] / "experiments" / "analysis" / "paired_difference.py")
  script = importlib.util.module_from_spec(spec)
  spec.loader.exec_module(script)
  rng = np.random.default_rng(3)
  base = rng.uniform(0, 40, (3, 4))
  for name, shift in (("paper", 0.0), ("released", -2.0)):
    trial = {"labels": {"camera": "realsense", "model": "iid", "seed": "0"},
             "images": {s: _table(base + shift, frames=(0, 8, 16, 24)) for s in ("seen", "similar", "novel")}}
    out = tmp_path / name / "trials" / "t0"
    out.mkdir(parents=True)
    (out / "result.json").write_text(json.dumps(trial))
  assert script.main([str(tmp_path / "released"), str(tmp_path / "paper"), "--axis", "workdir",
                      "--pair", "released=paper"]) == 0
  row = capsys.readouterr().out.strip().splitlines()[-1]
  assert "| realsense | released | paper | 0; 0 | -2.0 | [-2.0, -2.0] |" == row
  # side filters: row A's trials under one label, row B's under another
  assert script.main([str(tmp_path / "released"), str(tmp_path / "paper"), "--axis", "workdir",
                      "--pair", "released=paper", "--where-a", "model=iid", "--where-b", "seed=0"]) == 0
  assert capsys.readouterr().out.strip().splitlines()[-1] == row
  with pytest.raises(SystemExit, match="no trial matches"):
    script.main([str(tmp_path / "released"), str(tmp_path / "paper"), "--axis", "workdir",
                 "--pair", "released=paper", "--where-b", "model=z2"])
  # --over-seeds: a second seed on both sides, each seed's difference, and a refusal to pair
  # rows with other seeds
  for name, shift in (("paper", 0.0), ("released", -4.0)):
    trial = {"labels": {"camera": "realsense", "model": "iid", "seed": "1"},
             "images": {s: _table(base + shift, frames=(0, 8, 16, 24)) for s in ("seen", "similar", "novel")}}
    (tmp_path / name / "trials" / "t1").mkdir()
    (tmp_path / name / "trials" / "t1" / "result.json").write_text(json.dumps(trial))
  assert script.main([str(tmp_path / "released"), str(tmp_path / "paper"), "--axis", "workdir",
                      "--pair", "released=paper", "--over-seeds"]) == 0
  row = capsys.readouterr().out.strip().splitlines()[-1]
  assert row.startswith("| realsense | released | paper | 0,1; 0,1 | -3.0 | [-3.0, -3.0] | -2.0, -4.0 | [-4.0, ")
  with pytest.raises(SystemExit, match="each seed pairs with the same seed"):
    script.main([str(tmp_path / "released"), str(tmp_path / "paper"), "--axis", "workdir",
                 "--pair", "released=paper", "--over-seeds", "--where-b", "seed=0"])


def test_the_paired_difference_script_keeps_only_the_scenes_asked_for(tmp_path, capsys):
  import importlib.util
  import json
  from pathlib import Path

  spec = importlib.util.spec_from_file_location(
    "paired_difference", Path(__file__).resolve().parents[1] / "experiments" / "analysis" / "paired_difference.py")
  script = importlib.util.module_from_spec(spec)
  spec.loader.exec_module(script)
  assert script.parse_scenes("104-106, 134") == {104, 105, 106, 134}
  with pytest.raises(SystemExit, match="expected scene ids and ranges"):
    script.parse_scenes("104-x")
  base = np.random.default_rng(5).uniform(0, 40, (3, 4))
  gain = np.zeros((3, 4))
  gain[1] = 6.0  # row A gains on its second scene of every split only
  for name, shift in (("a", gain), ("b", 0.0)):
    trial = {"trial": name, "labels": {"camera": "realsense", "seed": "0"},
             "images": {s: _table(base + shift, scenes=(lo, lo + 1, lo + 2))
                        for s, lo in (("seen", 100), ("similar", 130), ("novel", 160))}}
    (tmp_path / name / "trials" / "t").mkdir(parents=True)
    (tmp_path / name / "trials" / "t" / "result.json").write_text(json.dumps(trial))
  run = lambda *extra: (script.main([str(tmp_path / "a"), str(tmp_path / "b"), "--axis", "workdir",  # noqa: E731
                                     "--pair", "a=b", *extra]),
                        capsys.readouterr().out.strip().splitlines()[-1])
  assert run()[1].startswith("| realsense | a | b | 0; 0 | +2.0 |")
  assert run("--scenes", "101,131,161")[1] == "| realsense | a | b | 0; 0 | +6.0 | [+6.0, +6.0] |"
  assert run("--scenes", "100,102,130,132,160,162")[1] == "| realsense | a | b | 0; 0 | +0.0 | [+0.0, +0.0] |"
  with pytest.raises(SystemExit, match="no scene of .* in split similar"):
    run("--scenes", "100-102")


def test_the_outcomes_script_weights_shares_by_grasps_and_groups_by_several_labels(tmp_path, capsys):
  import importlib.util
  import json
  from pathlib import Path

  spec = importlib.util.spec_from_file_location(
    "outcomes", Path(__file__).resolve().parents[1] / "experiments" / "analysis" / "outcomes.py")
  script = importlib.util.module_from_spec(spec)
  spec.loader.exec_module(script)
  trials = [({"camera": "kinect", "model": "iid", "where": "fas", "seed": "0"}, 100, 0.5, 0.1, 9.0),
            ({"camera": "kinect", "model": "iid", "where": "fas", "seed": "1"}, 300, 0.1, 0.3, 12.0),
            ({"camera": "kinect", "model": "iid", "where": "clean", "seed": "0"}, 50, 0.2, 0.0, 20.0)]
  for i, (labels, grasps, collide, empty, ap) in enumerate(trials):
    (tmp_path / "stages" / f"evaluate-{i}").mkdir(parents=True)
    (tmp_path / "stages" / f"evaluate-{i}" / "result.json").write_text(json.dumps(
      {"result": {"outcomes": {"grasps": grasps, "collision_rate": collide, "empty_rate": empty}}}))
    (tmp_path / "w" / "trials" / f"t{i}").mkdir(parents=True)
    (tmp_path / "w" / "trials" / f"t{i}" / "result.json").write_text(json.dumps(
      {"labels": labels, "stages": [f"dump-{i}", f"evaluate-{i}"],
       "metrics": {s: {"AP": ap} for s in ("seen", "similar", "novel")}}))
  assert script.main([str(tmp_path / "w"), "--axis", "model,where", "--stages", str(tmp_path / "stages")]) == 0
  rows = capsys.readouterr().out.strip().splitlines()[2:]
  assert rows == ["| iid / clean | kinect | 0 | 20.0 | 50 | 20.0% | 0.0% |",
                  "| iid / fas | kinect | 0,1 | 10.5 | 400 | 20.0% | 25.0% |"]
  # --heldout: the last test_seen eval of each trial's train stage, averaged over the row
  for i, p1 in enumerate((0.2, 0.4)):
    run = tmp_path / "stages" / f"train-{i}" / "run"
    run.mkdir(parents=True)
    records = [{"kind": "train", "step": 10, "loss": 1.0},
               {"kind": "eval", "split": "test_seen", "step": 10, "precision@1": 0.9, "chance_precision": 0.1},
               {"kind": "eval", "split": "test_novel", "step": 20, "precision@1": 0.9, "chance_precision": 0.1},
               {"kind": "eval", "split": "test_seen", "step": 20, "precision@1": p1, "chance_precision": 0.1}]
    run.joinpath("metrics.jsonl").write_text("".join(json.dumps(r) + "\n" for r in records))
    result = tmp_path / "w" / "trials" / f"t{i}" / "result.json"
    trial = json.loads(result.read_text())
    result.write_text(json.dumps({**trial, "stages": [f"train-{i}"] + trial["stages"]}))
  assert script.main([str(tmp_path / "w"), "--axis", "model,where", "--stages", str(tmp_path / "stages"),
                      "--heldout"]) == 0
  rows = capsys.readouterr().out.strip().splitlines()[2:]
  assert rows == ["| iid / clean | kinect | 0 | 20.0 | 50 | 20.0% | 0.0% | nan (nan) |",
                  "| iid / fas | kinect | 0,1 | 10.5 | 400 | 20.0% | 25.0% | 0.300 (0.100) |"]
