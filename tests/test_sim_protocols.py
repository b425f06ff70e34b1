"""The paper's protocols in simulation (data_tools.sim_protocols): the closed loop's bookkeeping
with scripted detectors on a one-box scene, the physics helpers, and whole runs on the test
dataset's objects (random / GT-AVH sources) that must repeat exactly."""

from __future__ import annotations

import json

import numpy as np
import pytest

pytest.importorskip("mujoco")

from test_sim_cli import BOX, TOP_NARROW, make_box_dataset  # noqa: E402

from data_tools import sim_protocols as P  # noqa: E402
from graspjax import cli  # noqa: E402
from graspjax.sim import scene as scene_lib  # noqa: E402


@pytest.fixture()
def box_episode(tmp_path):
  """An episode on the one-box scene of test_sim_cli (two recorded cameras looking down),
  rendered at 64x36; its detector is set per test."""
  from graspjax.data.graspnet import GraspNetDataset

  root = tmp_path / "ds"
  make_box_dataset(root)
  ds = GraspNetDataset(root, "kinect")
  poses = np.stack([scene_lib.frame_to_world(ds, 0, f) for f in range(2)])
  view = P.View(np.array([[60.0, 0, 31.5], [0, 60.0, 17.5], [0, 0, 1]]), (36, 64), poses)
  render_cfg, sensor_cfg = P.dataset_render_config(root)
  return P.Episode(ds, "kinect", None, view, P.ProtocolConfig(), scene_lib.SimConfig(),
                   render_cfg, sensor_cfg)


class Scripted:
  """A detector that returns, in the camera frame, one grasp placed on the first object's
  current position (``dz`` above the box top: 0 grasps the box, 0.3 closes on air);
  ``None`` returns no grasp. Records what it was shown."""

  source = "scripted"

  def __init__(self, dz: float | None = 0.0, table_first: bool = False):
    self.dz, self.table_first, self.calls = dz, table_first, []

  def __call__(self, rgb, depth, K, model_ids, poses, cam_to_world, seed):
    self.calls.append((rgb.shape, float((depth > 0).mean()), list(model_ids), seed))
    if self.dz is None:
      return np.zeros((0, 17), np.float32)
    p = np.asarray(poses)[0]
    inv = np.linalg.inv(cam_to_world)
    grasps = [(0.9, [p[0, 3], p[1, 3], BOX[2] - 0.01 + self.dz])]
    if self.table_first:  # a better scored grasp on the table top, 10 cm beside the box
      grasps = [(0.8, grasps[0][1]), (0.95, [p[0, 3] + 0.1, p[1, 3], 0.0])]
    rows = []
    for score, t in grasps:
      row = np.zeros(17, np.float32)
      row[0], row[1], row[2], row[3] = score, 0.06, 0.02, 0.03
      row[4:13] = (inv[:3, :3] @ TOP_NARROW).reshape(9)
      row[13:16] = inv[:3, :3] @ np.asarray(t) + inv[:3, 3]
      rows.append(row)
    rows = np.stack(rows)
    return rows[np.argsort(-rows[:, 0], kind="stable")]


def test_clutter_lifts_and_removes_the_box_and_the_table_is_clear(box_episode):
  ep = box_episode
  ep.detector = Scripted(0.0)
  res = P.clutter(ep, 0)
  assert res["attempts"] == 1 and res["successes"] == 1 and res["lifted"] == [0]
  assert res["cleared"] and res["remaining"] == [] and res["stop"] == "cleared"
  assert res["completion"] == 1.0 and res["success_rate"] == 1.0
  assert res["records"][0]["reason"] == "ok"
  shape, valid, ids, _ = ep.detector.calls[0]
  assert shape == (36, 64, 3) and valid > 0.5 and ids == [0]  # it saw the table and the box


@pytest.mark.parametrize("dz, consecutive, per_object, stop, attempts, reason", [
  (0.3, 3, 10.0, "consecutive_failures", 3, "empty"),  # closes on air, 3 in a row
  (None, 3, 10.0, "consecutive_failures", 3, "no_grasp"),  # the detector finds nothing
  (0.3, 5, 2.0, "attempt_limit", 2, "empty"),  # ceil(2 x 1 object) attempts
])
def test_clutter_stops_at_the_failure_and_attempt_limits(box_episode, dz, consecutive, per_object,
                                                        stop, attempts, reason):
  ep = box_episode
  ep.detector = Scripted(dz)
  ep.cfg = P.ProtocolConfig(consecutive_failures=consecutive, attempts_per_object=per_object)
  res = P.clutter(ep, 0)
  assert res["stop"] == stop and res["attempts"] == attempts and res["successes"] == 0
  assert not res["cleared"] and res["remaining"] == [0] and res["completion"] == 0.0
  assert [r["reason"] for r in res["records"]] == [reason] * attempts
  # each attempt renders anew, from a view and detector seed drawn for that attempt
  assert len(ep.detector.calls) == attempts
  assert len({c[3] for c in ep.detector.calls}) == attempts


@pytest.mark.parametrize("min_height, reason", [(0.0, "collision"), (0.01, "ok")])
def test_min_height_drops_grasps_on_the_table_before_the_best_is_chosen(box_episode, min_height,
                                                                        reason):
  ep = box_episode
  ep.detector = Scripted(0.0, table_first=True)
  ep.cfg = P.ProtocolConfig(min_height=min_height, consecutive_failures=1)
  res = P.clutter(ep, 0)
  rec = res["records"][0]
  assert rec["reason"] == reason and rec["detected"] == 2
  assert rec["grasps"] == (2 if min_height == 0 else 1)
  assert rec["score"] == pytest.approx(0.95 if min_height == 0 else 0.8)


def test_settle_keeps_a_resting_box_and_drops_a_lifted_one(box_episode):
  asset = P.load_asset(box_episode.dataset, 0, scene_lib.SimConfig())
  rest = np.eye(4)
  rest[2, 3] = BOX[2] / 2
  sim = P.build_sim([asset], [rest], scene_lib.SimConfig())
  after = P.settle(sim, [rest], 1.0)
  np.testing.assert_allclose(after[0][:3, 3], rest[:3, 3], atol=2e-3)
  high = rest.copy()
  high[2, 3] += 0.2
  np.testing.assert_allclose(P.settle(sim, [high], 1.0)[0][:3, 3], rest[:3, 3], atol=2e-3)
  away = rest.copy()
  away[0, 3] = 0.6
  assert P.on_table([asset, asset], np.stack([rest, away]), 0.45).tolist() == [True, False]


def test_drop_pose_is_a_rotation_with_the_lowest_point_at_the_drop_height(box_episode):
  asset = P.load_asset(box_episode.dataset, 0, scene_lib.SimConfig())
  cfg = P.ProtocolConfig(drop_radius=0.05, drop_height=0.02)
  rng = np.random.default_rng(0)
  zs = []
  for _ in range(20):
    pose = P.drop_pose(asset, rng, cfg)
    R = pose[:3, :3]
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(R) == pytest.approx(1.0)
    verts = np.asarray(asset.mesh.vertices) @ R.T + pose[:3, 3]
    assert verts[:, 2].min() == pytest.approx(0.02)
    assert np.linalg.norm(pose[:2, 3]) <= 0.05
    zs.append(R[2, 2])
  assert np.ptp(zs) > 1.0  # orientations vary (the box's z axis points up and down)
  rng_a, rng_b = np.random.default_rng([1, 2]), np.random.default_rng([1, 2])
  np.testing.assert_array_equal(P.drop_pose(asset, rng_a, cfg), P.drop_pose(asset, rng_b, cfg))


def test_choose_objects_round_robin_over_the_splits(tmp_path):
  class DS:
    root = tmp_path

  for m, split in enumerate(["train", "train", "train", "similar", "novel", "novel"]):
    d = tmp_path / "models" / f"{m:03d}"
    d.mkdir(parents=True)
    (d / "object.json").write_text(json.dumps({"spec": {"split": split}}))
  picked = P.choose_objects(DS, 5, seed=0)
  splits = {0: "train", 1: "train", 2: "train", 3: "similar", 4: "novel", 5: "novel"}
  assert [splits[m] for m in picked] == ["train", "similar", "novel", "train", "novel"]
  assert len(set(picked)) == 5
  assert sorted(P.choose_objects(DS, 9, seed=0)) == list(range(6))  # all, when fewer
  assert P.choose_objects(DS, 5, seed=0) == picked


def test_bad_settings_and_sources_are_refused(box_episode):
  with pytest.raises(ValueError, match="ProtocolConfig.attempts: expected >= 1"):
    P.ProtocolConfig(attempts=0)
  with pytest.raises(ValueError, match="ProtocolConfig.settle_time: expected > 0"):
    P.ProtocolConfig(settle_time=0.0)
  with pytest.raises(ValueError, match="ProtocolConfig.min_height: expected >= 0"):
    P.ProtocolConfig(min_height=-0.01)
  with pytest.raises(P.ProtocolError,
                     match=r"expected one of avn \| gt \| random \| chu \| ggcnn \| pointnet"):
    P.Detector("fang", box_episode.dataset, "kinect")
  with pytest.raises(P.ProtocolError, match="source pointnet needs --checkpoint"):
    P.Detector("pointnet", box_episode.dataset, "kinect")
  with pytest.raises(P.ProtocolError, match="source avn needs --checkpoint"):
    P.Detector("avn", box_episode.dataset, "kinect")
  (box_episode.dataset.root / "models" / "000" / "nontextured.ply").unlink()
  with pytest.raises(P.ProtocolError, match="nontextured.ply: file does not exist"):
    P.load_asset(box_episode.dataset, 0, scene_lib.SimConfig())


def test_a_comparator_detector_loads_once_and_returns_its_grasps_best_first(box_episode,
                                                                          monkeypatch):
  """A comparator source (here ggcnn, its predictor faked) is built once, with the
  checkpoint and its own overrides, and each call returns its grasps sorted by score."""
  from graspjax import registry as models

  calls = []

  def fake_predictor(source, workdir, overrides):
    calls.append((source, workdir, tuple(overrides)))

    def predict(rgb, depth, K):
      rows = np.zeros((3, 17), np.float32)
      rows[:, 0] = [0.2, 0.9, 0.5]
      return rows
    return predict

  monkeypatch.setattr(models, "predictor", fake_predictor)
  det = P.Detector("ggcnn", box_episode.dataset, "kinect", "RUN", ["decode.top_n=5"])
  rgb, depth, K = np.zeros((90, 160, 3), np.uint8), np.ones((90, 160), np.float32), np.eye(3)
  for _ in range(2):
    rows = det(rgb, depth, K, [0], np.eye(4)[None], np.eye(4), seed=0)
    assert rows.shape == (3, 17) and rows[:, 0].tolist() == pytest.approx([0.9, 0.5, 0.2])
  assert calls == [("ggcnn", "RUN", ("decode.top_n=5",))]


def _strip(result):
  """A protocol result without its timings."""
  def clean(x):
    if isinstance(x, dict):
      return {k: clean(v) for k, v in x.items() if k not in ("seconds", "attempts_per_second")}
    if isinstance(x, list):
      return [clean(v) for v in x]
    return x
  return clean(result)


def test_single_object_run_on_the_test_dataset_repeats_exactly(tiny_dataset, tmp_path, capsys):
  """`graspjax simulate-protocol --protocol single` with random orientations + FAS: every
  attempt recorded with a known outcome, and the same seed gives the same records."""
  args = ["simulate-protocol", "--protocol", "single", "--dataset", str(tiny_dataset),
          "--camera", "kinect", "--scenes", "100", "--source", "random", "--image-wh", "128,96",
          "--objects", "2", "--attempts", "2", "--quiet"]
  for name in ("a", "b"):
    assert cli.main([*args, "--out", str(tmp_path / name)]) == 0
  a, b = (json.loads((tmp_path / n / "protocol.json").read_text()) for n in "ab")
  assert _strip(a) == _strip(b)
  assert a["attempts"] == 4 and len(a["objects"]) == 2
  assert len({o["model_id"] for o in a["objects"]}) == 2
  records = [r for o in a["objects"] for r in o["records"]]
  assert all(r["reason"] in P.REASONS for r in records)
  assert a["successes"] == sum(r["success"] for r in records)
  assert sum(a["reasons"].values()) == 4
  assert any(r["grasps"] > 0 for r in records)  # the detector saw the object
  assert "| all | - | 4 |" in capsys.readouterr().out
  # another seed, other drops and views
  assert cli.main([*args, "--seed", "1", "--out", str(tmp_path / "c")]) == 0
  c = json.loads((tmp_path / "c" / "protocol.json").read_text())
  assert [r["view"] for o in c["objects"] for r in o["records"]] != [r["view"] for r in records]


@pytest.mark.slow
def test_clutter_run_with_ground_truth_avhs_repeats_exactly(tiny_dataset, tmp_path):
  """Clutter clearing of the test dataset's test scene with GT-AVH + FAS: the objects end up
  lifted, lost or remaining, the stop rule holds, and a rerun gives the same records."""
  from graspjax.data.graspnet import GraspNetDataset

  ds = GraspNetDataset(tiny_dataset, "kinect")
  det = P.Detector("gt", ds, "kinect", image_wh=(128, 96))
  cfg = P.ProtocolConfig(attempts_per_object=1.5)
  runs = [P.run_protocol(ds, "clutter", det, [100], cfg, out=tmp_path / n) for n in "ab"]
  assert _strip(runs[0]) == _strip(runs[1])
  r = runs[0]["scenes"][0]
  objects = sorted(ds.object_ids(100).tolist())
  assert sorted(r["lifted"] + r["lost"] + r["remaining"]) == objects
  assert 1 <= r["attempts"] <= r["limit"] == int(np.ceil(1.5 * len(objects)))
  assert r["successes"] == len(r["lifted"]) == sum(x["success"] for x in r["records"])
  assert r["cleared"] == (r["stop"] == "cleared") == (not r["remaining"])
  if r["stop"] == "consecutive_failures":
    assert not any(x["success"] for x in r["records"][-3:])
  assert (tmp_path / "a" / "protocol.md").read_text().startswith("Clutter clearing (gt)")
