"""``graspjax simulate`` end to end on a minimal GraspNet-layout scene (one box), the refusal
of bad inputs, and ``--top-k`` against the evaluator's own selection."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("mujoco")

from graspjax import cli  # noqa: E402
from graspjax import grasps as grasps_lib  # noqa: E402
from graspjax.sim import run as run_lib  # noqa: E402
from graspjax.sim.scene import matrix_to_quat  # noqa: E402

BOX = (0.04, 0.08, 0.10)
TOP_NARROW = np.stack([[0, 0, -1], [1, 0, 0], [0, -1, 0]], 1).astype(float)


def _rot_z(a):
  c, s = np.cos(a), np.sin(a)
  return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])


def make_box_dataset(root: Path) -> dict:
  """A one-scene, two-frame GraspNet layout: a box on the table seen from above; frame 1's
  camera is frame 0's turned 90 degrees about its optical axis. Returns the frames'
  camera -> table transforms."""
  import trimesh

  model = root / "models" / "000"
  model.mkdir(parents=True)
  mesh = trimesh.creation.box(extents=BOX)
  mesh.export(model / "nontextured.ply")
  mesh.export(model / "textured.obj")
  from graspjax.evaluation import force_closure as fc

  res = 0.004
  origin = -np.asarray(BOX) / 2 - 5 * res
  n = np.ceil((np.asarray(BOX) + 10 * res) / res).astype(int) + 1
  grid = np.stack(np.meshgrid(*[origin[k] + res * np.arange(n[k]) for k in range(3)],
                              indexing="ij"), -1)
  q = np.abs(grid) - np.asarray(BOX) / 2  # exact box distance
  dist = np.linalg.norm(np.maximum(q, 0), axis=-1) + np.minimum(q.max(-1), 0)
  fc.write_sdf(model / "textured.sdf", fc.SDF(dist, origin, res))
  (model / "object.json").write_text(json.dumps(
    {"spec": {"family": "box", "params": {"size": list(BOX)}}, "center_offset": [0, 0, 0]}))
  cam_dir = root / "scenes" / "scene_0000" / "kinect"
  (cam_dir / "annotations").mkdir(parents=True)
  (root / "scenes" / "scene_0000" / "object_id_list.txt").write_text("0\n")
  cam0 = np.eye(4)
  cam0[:3, :3] = np.stack([[1, 0, 0], [0, -1, 0], [0, 0, -1]], 1)  # looking down
  cam0[:3, 3] = [0.0, 0.0, 0.6]
  rel = np.eye(4)
  rel[:3, :3] = _rot_z(np.pi / 2)
  camera_poses = np.stack([np.eye(4), rel])
  np.save(cam_dir / "cam0_wrt_table.npy", cam0.astype(np.float32))
  np.save(cam_dir / "camera_poses.npy", camera_poses.astype(np.float32))
  np.save(cam_dir / "camK.npy", np.array([[600, 0, 320], [0, 600, 240], [0, 0, 1]], np.float32))
  obj = np.eye(4)
  obj[2, 3] = BOX[2] / 2
  to_world = {}
  for f in range(2):
    T = cam0 @ camera_poses[f]
    to_world[f] = T
    pose = np.linalg.inv(T) @ obj
    q = matrix_to_quat(pose[:3, :3])
    (cam_dir / "annotations" / f"{f:04d}.xml").write_text(
      "<scene><obj><obj_id>0</obj_id>"
      f"<pos_in_world>{' '.join(map(str, pose[:3, 3]))}</pos_in_world>"
      f"<ori_in_world>{' '.join(map(str, q))}</ori_in_world></obj></scene>")
  return to_world


def world_rows(grasps):
  """(R, t, width) world grasps -> (N, 17) rows (depth 3 cm)."""
  rows = []
  for R, t, w in grasps:
    r = np.zeros(17, np.float32)
    r[0], r[1], r[2], r[3] = 0.9, w, 0.02, 0.03
    r[4:13] = np.asarray(R).reshape(9)
    r[13:16] = t
    rows.append(r)
  return np.stack(rows)


def to_camera(rows, T):
  out = rows.copy()
  inv = np.linalg.inv(T)
  out[:, 4:13] = (inv[:3, :3] @ rows[:, 4:13].reshape(-1, 3, 3)).reshape(-1, 9)
  out[:, 13:16] = rows[:, 13:16] @ inv[:3, :3].T + inv[:3, 3]
  return out.astype(np.float32)


TOP = [0.0, 0.0, BOX[2] - 0.01]
# a good grasp, one in mid-air, and one 2 cm deeper whose palm stands inside the box (a
# collision whether the hand comes in open or at the grasp width; within NMS's 3 cm of
# the first)
GRASPS = [(TOP_NARROW, TOP, 0.06), (TOP_NARROW, [0.3, 0.0, TOP[2]], 0.06),
          (TOP_NARROW, [0.0, 0.0, TOP[2] - 0.02], 0.03)]
EXPECTED = ["ok", "empty", "collision"]


@pytest.fixture()
def box_setup(tmp_path):
  root = tmp_path / "ds"
  to_world = make_box_dataset(root)
  dump = tmp_path / "dump"
  for f, T in to_world.items():
    grasps_lib.write_dump(grasps_lib.dump_path(dump, 0, "kinect", f),
                          to_camera(world_rows(GRASPS), T))
  return root, dump, tmp_path, to_world


def simulate(root, dump, out, *extra):
  return cli.main(["simulate", "--dataset", str(root), "--dump", str(dump), "--camera", "kinect",
                   "--out", str(out), "--quiet", *extra])


def test_cli_box_outcomes_per_dump_row(box_setup, capsys):
  root, dump, tmp, to_world = box_setup
  assert simulate(root, dump, tmp / "out", "--scenes", "0") == 0
  for f in range(2):  # frame 1 sees the scene from another camera: same outcomes
    with np.load(run_lib.frame_path(tmp / "out", 0, "kinect", f)) as z:
      assert z["success"].tolist() == [True, False, False]
      assert z["reason"].tolist() == EXPECTED
      assert z["attempted"].all()
      assert z["object"].tolist() == [0, -1, -1]
  summary = json.loads((tmp / "out" / "summary.json").read_text())
  assert summary["attempts"] == 6 and summary["successes"] == 2
  assert summary["reasons"]["collision"] == 2 and summary["reasons"]["empty"] == 2
  assert summary["config"]["friction"] == 0.4
  assert "6 attempt(s), 2 succeeded" in capsys.readouterr().out


def test_cli_same_inputs_same_outputs(box_setup, capsys):
  root, dump, tmp, to_world = box_setup
  for name in ("a", "b"):
    assert simulate(root, dump, tmp / name, "--scenes", "0", "--frames", "1") == 0
  # an earlier run's results are not replaced without --overwrite
  assert simulate(root, dump, tmp / "b", "--scenes", "0", "--frames", "1") == 2
  assert "exists; pass --overwrite" in capsys.readouterr().err
  with np.load(run_lib.frame_path(tmp / "a", 0, "kinect", 0)) as a, \
       np.load(run_lib.frame_path(tmp / "b", 0, "kinect", 0)) as b:
    for k in ("success", "reason", "object", "rise"):
      np.testing.assert_array_equal(a[k], b[k])


def _bad_dump(dump, arr):
  np.save(grasps_lib.dump_path(dump, 0, "kinect", 0), arr)


@pytest.mark.parametrize("case, message", [
  ("missing_model", "nontextured.ply: file does not exist"),
  ("wrong_shape", "expected a (N, 17) grasp array, got shape (3, 16)"),
  ("nan", "non-finite values (NaN/inf) in row(s) [1]"),
  ("missing_dump", "1 dump file(s) missing"),
  ("unknown_scene", "requested scene(s) missing for camera 'kinect': scene_0007"),
  ("bad_friction", "--friction: expected > 0"),
])
def test_cli_refuses_bad_inputs_with_one_clear_line(box_setup, capsys, case, message):
  root, dump, tmp, to_world = box_setup
  scenes, extra = "0", []
  if case == "missing_model":
    (root / "models" / "000" / "nontextured.ply").unlink()
  elif case == "wrong_shape":
    _bad_dump(dump, np.zeros((3, 16), np.float32))
  elif case == "nan":
    rows = to_camera(world_rows(GRASPS), to_world[0])
    rows[1, 14] = np.nan
    _bad_dump(dump, rows)
  elif case == "missing_dump":
    grasps_lib.dump_path(dump, 0, "kinect", 1).unlink()
  elif case == "unknown_scene":
    scenes = "0,7"
  elif case == "bad_friction":
    extra = ["--friction", "0"]
  assert simulate(root, dump, tmp / "out", "--scenes", scenes, *extra) == 2
  err = capsys.readouterr().err.strip()
  assert err.startswith("graspjax simulate: ")
  assert message in err
  assert not (tmp / "out" / "summary.json").exists()


def test_cli_unknown_camera_is_refused(box_setup, capsys):
  root, dump, tmp, to_world = box_setup
  with pytest.raises(SystemExit) as e:
    cli.main(["simulate", "--dataset", str(root), "--dump", str(dump), "--camera", "zed",
              "--scenes", "0", "--out", str(tmp / "out")])
  assert e.value.code == 2
  assert "invalid choice: 'zed'" in capsys.readouterr().err


def test_top_k_attempts_the_best_nms_survivors(box_setup):
  """Rows 0 and 2 are within NMS distance (2 cm apart, same rotation): the metric's NMS
  keeps the better scored (row 2), so ``--top-k 1`` attempts the best (row 1) and
  ``--top-k 5`` rows 1 and 2 only."""
  root, dump, tmp, to_world = box_setup
  rows = world_rows(GRASPS)
  rows[:, 0] = [0.5, 0.9, 0.7]
  grasps_lib.write_dump(grasps_lib.dump_path(dump, 0, "kinect", 0), to_camera(rows, to_world[0]))
  for k, attempted in ((1, [False, True, False]), (5, [False, True, True])):
    out = tmp / f"top{k}"
    assert simulate(root, dump, out, "--scenes", "0", "--frames", "1", "--top-k", str(k)) == 0
    with np.load(run_lib.frame_path(out, 0, "kinect", 0)) as z:
      assert z["attempted"].tolist() == attempted
      assert z["reason"].tolist() == [r if a else "skipped" for r, a in zip(EXPECTED, attempted)]
      assert z["success"].tolist() == [False, False, False]  # row 1 is the mid-air grasp


@pytest.mark.slow
def test_top_k_attempts_what_the_metric_scores(tiny_dataset, tmp_path):
  """``--top-k K`` attempts exactly the K best of the grasps the evaluator scores."""
  from graspjax.data.graspnet import GraspNetDataset
  from graspjax.evaluation import evaluator as ev

  ds = GraspNetDataset(tiny_dataset, "kinect")
  rows = ds.scene_grasps(0, 0, fric_coef_thresh=1.2).to_array()
  rng = np.random.default_rng(0)
  rows = rows[rng.permutation(len(rows))[:400]]
  rows[:, 0] = rng.uniform(0.1, 1.0, len(rows)).astype(np.float32)  # distinct scores
  dump = tmp_path / "dump"
  grasps_lib.write_dump(grasps_lib.dump_path(dump, 0, "kinect", 0), rows)
  k = 4
  models = ev.load_scene_models(ds, 0)
  idx = run_lib.top_k_rows(rows, models, ev.read_poses(ds, 0, 0)[1], k)
  # the evaluator itself, scoring the dump file
  scored = ev.evaluate_scene(ds, dump, 0, [0]).images[0].grasps
  best = scored[np.argsort(-scored[:, 0], kind="stable")[:k]]
  np.testing.assert_array_equal(rows[idx][:, :16], best[:, :16])
  assert cli.main(["simulate", "--dataset", str(tiny_dataset), "--dump", str(dump), "--camera",
                   "kinect", "--scenes", "0", "--frames", "1", "--top-k", str(k), "--quiet",
                   "--out", str(tmp_path / "out")]) == 0
  with np.load(run_lib.frame_path(tmp_path / "out", 0, "kinect", 0)) as z:
    assert len(z["success"]) == len(rows)
    assert sorted(np.flatnonzero(z["attempted"]).tolist()) == sorted(idx.tolist())
    assert set(z["reason"][~z["attempted"]].tolist()) == {"skipped"}
    assert not z["success"][~z["attempted"]].any()
    assert "skipped" not in z["reason"][z["attempted"]].tolist()


@pytest.mark.slow
def test_scene_copy_without_a_model_is_refused_before_simulating(tiny_dataset, tmp_path, capsys):
  root = tmp_path / "ds"
  shutil.copytree(tiny_dataset / "scenes" / "scene_0000", root / "scenes" / "scene_0000")
  shutil.copytree(tiny_dataset / "models", root / "models")
  id_list = root / "scenes" / "scene_0000" / "object_id_list.txt"
  ids = [int(x) for x in id_list.read_text().split()]
  shutil.rmtree(root / "models" / f"{ids[-1]:03d}")
  dump = tmp_path / "dump"
  grasps_lib.write_dump(grasps_lib.dump_path(dump, 0, "kinect", 0), np.zeros((0, 17), np.float32))
  assert cli.main(["simulate", "--dataset", str(root), "--dump", str(dump), "--camera", "kinect",
                   "--scenes", "0", "--frames", "1", "--quiet", "--out", str(tmp_path / "o")]) == 2
  assert f"models/{ids[-1]:03d}/nontextured.ply: file does not exist" in capsys.readouterr().err


def test_worker_processes_give_the_same_outcomes(box_setup):
  root, dump, tmp, to_world = box_setup
  shutil.copytree(root / "scenes" / "scene_0000", root / "scenes" / "scene_0001")
  shutil.copytree(dump / "scene_0000", dump / "scene_0001")
  assert simulate(root, dump, tmp / "inline", "--scenes", "0,1", "--frames", "1") == 0
  assert simulate(root, dump, tmp / "pool", "--scenes", "0,1", "--frames", "1",
                  "--engine", "local:2") == 0
  for s in (0, 1):
    with np.load(run_lib.frame_path(tmp / "inline", s, "kinect", 0)) as a, \
         np.load(run_lib.frame_path(tmp / "pool", s, "kinect", 0)) as b:
      assert a["reason"].tolist() == EXPECTED
      for k in ("success", "reason", "object", "rise"):
        np.testing.assert_array_equal(a[k], b[k])
  pool = json.loads((tmp / "pool" / "summary.json").read_text())
  assert pool["engine_workers"] == 2 and pool["attempts"] == 6 and pool["successes"] == 2


def test_top_k_ranks_and_sim_success_at_k(box_setup):
  """Scores 0.9 / 0.5 / 0.7: NMS drops row 2 (row 0's pose, lower score), so row 0 (the
  good grasp) ranks 0 and row 1 (mid-air) ranks 1. sim-success@1 is 1, @5 is 1/5 (the
  three missing grasps count as failures); the summary reports @K of both frames."""
  from graspjax.sim import success as success_lib

  root, dump, tmp, to_world = box_setup
  rows = world_rows(GRASPS)
  rows[:, 0] = [0.9, 0.5, 0.7]
  for f, T in to_world.items():
    grasps_lib.write_dump(grasps_lib.dump_path(dump, 0, "kinect", f), to_camera(rows, T))
  out = tmp / "top5"
  assert simulate(root, dump, out, "--scenes", "0", "--top-k", "5") == 0
  for f in range(2):
    with np.load(run_lib.frame_path(out, 0, "kinect", f)) as z:
      assert z["rank"].tolist() == [0, 1, -1]
      assert z["reason"].tolist() == ["ok", "empty", "skipped"]
  summary = json.loads((out / "summary.json").read_text())
  assert summary["per_image_success_at_k"] == [[0.2, 0.2]]
  assert summary["success_at_k"]["success_at_k"] == pytest.approx(20.0)
  assert summary["success_at_k"]["per_split"] == {"other": pytest.approx(20.0)}
  for k, value in ((1, 1.0), (2, 0.5), (5, 0.2)):
    np.testing.assert_allclose(success_lib.read_success_at_k(out, [0], [0, 1], "kinect", k),
                               [[value, value]])
  with pytest.raises(ValueError, match="needs simulate --top-k >= 6"):
    success_lib.read_success_at_k(out, [0], [0, 1], "kinect", 6)
  assert simulate(root, dump, tmp / "all", "--scenes", "0", "--frames", "1") == 0
  with np.load(run_lib.frame_path(tmp / "all", 0, "kinect", 0)) as z:
    assert z["rank"].tolist() == [-1, -1, -1]  # every row attempted, none ranked
  with pytest.raises(ValueError, match="the run attempted the top 0"):
    success_lib.read_success_at_k(tmp / "all", [0], [0], "kinect", 1)


def test_sim_rank_script_reports_sim_success_beside_ap_and_the_rank_correlation(box_setup):
  """experiments/analysis/sim_rank.py on three dumps of the box scene: the good grasp ranked first
  (A), ranked second (B), absent (C). sim@1 is 100 / 0 / 0 and sim@2 50 / 50 / 0; with
  AP given as 3 / 2 / 1 the correlations are those of scipy on those numbers."""
  import importlib.util

  from scipy import stats

  root, dump, tmp, to_world = box_setup
  spec = importlib.util.spec_from_file_location(
    "sim_rank", Path(__file__).resolve().parents[1] / "experiments" / "analysis" / "sim_rank.py")
  sim_rank = importlib.util.module_from_spec(spec)
  spec.loader.exec_module(sim_rank)
  good, air = GRASPS[0], GRASPS[1]
  cases = {"A": ([good, air], [0.9, 0.5]), "B": ([good, air], [0.5, 0.9]), "C": ([air], [0.9])}
  args = []
  for label, (grasps, scores) in cases.items():
    rows = world_rows(grasps)
    rows[:, 0] = scores
    for f, T in to_world.items():
      grasps_lib.write_dump(grasps_lib.dump_path(tmp / label, 0, "kinect", f), to_camera(rows, T))
    args += ["--method", label, str(tmp / label), {"A": "3", "B": "2", "C": "1"}[label]]
  out = tmp / "rank"
  common = ["--dataset", str(root), "--camera", "kinect", "--scenes", "0", "--top-k", "2",
            "--k", "1,2", "--friction", "0.4", "--out", str(out), *args]
  assert sim_rank.main(common) == 0
  report = json.loads((out / "sim_rank.json").read_text())
  at = {m["label"]: {k: m["sim"]["0.4"][k]["success_at_k"] for k in ("1", "2")}
        for m in report["methods"]}
  assert at == {"A": {"1": 100.0, "2": 50.0}, "B": {"1": 0.0, "2": 50.0}, "C": {"1": 0.0, "2": 0.0}}
  corr = {c["k"]: c for c in report["correlations"] if c["ap"] == "AP"}
  for k in (1, 2):
    ys = [at[m][str(k)] for m in "ABC"]
    assert corr[k]["spearman"] == pytest.approx(stats.spearmanr([3, 2, 1], ys).statistic)
    assert corr[k]["kendall"] == pytest.approx(stats.kendalltau([3, 2, 1], ys).statistic)
  text = (out / "sim_rank.md").read_text()
  assert "| A | 3.0 | n/a | n/a | 100.0 [100.0, 100.0] | 50.0 [50.0, 50.0] |" in text
  # a rerun reuses the simulations it finds, by dump: in another order too
  summary = out / sim_rank.method_slug(tmp / "A") / "sim_mu0.4" / "summary.json"
  mtime = summary.stat().st_mtime_ns
  by_label = {args[i + 1]: args[i:i + 4] for i in range(0, len(args), 4)}
  reordered = [a for label in "CBA" for a in by_label[label]]
  assert sim_rank.main(common[:-len(args)] + reordered) == 0
  assert summary.stat().st_mtime_ns == mtime
  assert "Simulation: 0 new attempts in 0 s; 10 reused from earlier runs." in (
    out / "sim_rank.md").read_text()
  report = json.loads((out / "sim_rank.json").read_text())
  assert [m["label"] for m in report["methods"]] == ["C", "B", "A"]
  assert {m["label"]: m["sim"]["0.4"]["1"]["success_at_k"] for m in report["methods"]} == {
    "A": 100.0, "B": 0.0, "C": 0.0}
  # experiments/analysis/sim_agreement.py crosses every attempted grasp with the metric's verdict
  spec = importlib.util.spec_from_file_location(
    "sim_agreement", Path(__file__).resolve().parents[1] / "experiments" / "analysis" / "sim_agreement.py")
  sim_agreement = importlib.util.module_from_spec(spec)
  spec.loader.exec_module(sim_agreement)
  assert sim_agreement.main(["--dataset", str(root), "--sim-rank", str(out),
                             "--out", str(tmp / "agree")]) == 0
  got = json.loads((tmp / "agree" / "sim_agreement.json").read_text())
  assert {m["label"]: m["n"] for m in got["methods"]} == {"C": 2, "B": 4, "A": 4}
  assert "| A | 4 |" in (tmp / "agree" / "sim_agreement.md").read_text()


def test_sim_rank_reads_a_studys_trials(tmp_path):
  import importlib.util

  spec = importlib.util.spec_from_file_location(
    "sim_rank", Path(__file__).resolve().parents[1] / "experiments" / "analysis" / "sim_rank.py")
  sim_rank = importlib.util.module_from_spec(spec)
  spec.loader.exec_module(sim_rank)
  trials = [
    {"trial": "a", "labels": {"camera": "kinect", "method": "AVN+FAS"},
     "stages": ["tables-1", "train-2", "dump-3", "evaluate-4"]},
    {"trial": "b", "labels": {"camera": "realsense", "method": "AVN+FAS"},
     "stages": ["dump-5", "evaluate-6"]},
    {"trial": "c", "labels": {"camera": "kinect", "method": "Random+FAS", "seed": 1},
     "stages": ["dump-7", "evaluate-8"]},
  ]
  (tmp_path / "results.json").write_text(json.dumps({"study": "s", "trials": trials}))
  for k in (3, 5, 7, 9):
    (tmp_path / "stages" / f"dump-{k}").mkdir(parents=True)
  got = sim_rank.study_methods(tmp_path, "kinect")
  assert got == [("AVN+FAS", tmp_path / "stages" / "dump-3" / "dump",
                  str(tmp_path / "stages" / "evaluate-4" / "out" / "summary.json")),
                 ("Random+FAS, 1", tmp_path / "stages" / "dump-7" / "dump",
                  str(tmp_path / "stages" / "evaluate-8" / "out" / "summary.json"))]
  got = sim_rank.study_methods(tmp_path, "kinect", where=[("seed", "1")])
  assert [g[0] for g in got] == ["Random+FAS, 1"]
  with pytest.raises(SystemExit, match="no trials on camera kinect with seed=2"):
    sim_rank.study_methods(tmp_path, "kinect", where=[("seed", "2")])
  store = tmp_path / "store"
  (tmp_path / "stages").rename(store)
  with pytest.raises(SystemExit, match="pass the sweep's --stages store"):
    sim_rank.study_methods(tmp_path, "kinect")
  got = sim_rank.study_methods(tmp_path, "kinect", stages=store)
  assert got[0][1] == store / "dump-3" / "dump"
  store.rename(tmp_path / "stages")
  trials[0]["stages"].append("dump-9")
  (tmp_path / "results.json").write_text(json.dumps({"study": "s", "trials": trials}))
  with pytest.raises(SystemExit, match="expected one dump and one evaluate"):
    sim_rank.study_methods(tmp_path, "kinect")


def test_dump_agreement_crosses_a_simulated_dump_with_the_metric(box_setup):
  """The box dump (a narrow-side grasp, one in mid-air, one into the box) simulated on
  both frames: dump_agreement pairs each attempted row's simulated outcome with the
  metric's verdict on that row (checked against metric_verdicts called frame by frame).
  A dump that no longer matches the simulation is refused."""
  from graspjax.data.graspnet import GraspNetDataset
  from graspjax.sim import agreement

  root, dump, tmp, to_world = box_setup
  assert simulate(root, dump, tmp / "out", "--scenes", "0") == 0
  ds = GraspNetDataset(root, "kinect")
  res = agreement.dump_agreement(ds, dump, tmp / "out", [0], [0, 1], 0.4)
  assert res["n"] == 6
  by_sim = {r: sum(row[r] for row in res["table"].values()) for r in ("ok", "collision", "empty")}
  assert by_sim == {"ok": 2, "collision": 2, "empty": 2}
  want = []
  for f in (0, 1):
    rows = grasps_lib.read_dump(grasps_lib.dump_path(dump, 0, "kinect", f))
    cls = agreement.metric_verdicts(ds, 0, f, rows).classes(0.4)
    want += [(c, r) for c, r in zip(cls, EXPECTED)]
  for c in agreement.METRIC_CLASSES:
    for r in ("ok", "collision", "empty"):
      assert res["table"][c][r] == want.count((c, r)), (c, r)
  rows = grasps_lib.read_dump(grasps_lib.dump_path(dump, 0, "kinect", 1))
  grasps_lib.write_dump(grasps_lib.dump_path(dump, 0, "kinect", 1), rows[:2])
  with pytest.raises(ValueError, match="3 simulated rows, but the dump file has 2"):
    agreement.dump_agreement(ds, dump, tmp / "out", [0], [0, 1], 0.4)
  with pytest.raises(FileNotFoundError, match="no simulated frame"):
    agreement.dump_agreement(ds, dump, tmp / "missing", [0], [0], 0.4)


@pytest.mark.parametrize("command, extra", [
  ("simulate", ["--dump", "nodump"]),
  ("simulate-ceiling", []),
  ("simulate-protocol", ["--protocol", "single", "--source", "random"]),
])
def test_every_simulator_command_refuses_a_friction_that_is_not_positive(tmp_path, capsys, command, extra):
  """One check (commands._common.sim_config) names the flag for all three commands, before
  any dataset is read."""
  argv = [command, "--dataset", str(tmp_path / "absent"), "--camera", "kinect", "--scenes", "0",
          "--out", str(tmp_path / "out"), "--friction", "-0.1", *extra]
  assert cli.main(argv) == 2
  err = capsys.readouterr().err.strip()
  assert err == f"graspjax {command}: --friction: expected > 0, got -0.1", err
  assert not (tmp_path / "out").exists() or not any((tmp_path / "out").iterdir())
