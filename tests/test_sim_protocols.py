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
  with pytest.raises(P.ProtocolError, match=r"expected one of avn \| gt \| gt_friction \| "
                     r"oracle_labels \| random \| chu \| ggcnn \| pointnet"):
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


@pytest.mark.slow  # a whole single-object protocol run twice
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
  out = capsys.readouterr().out
  assert "| all | - | - | - | 4 |" in out and "| fitting | - | yes |" in out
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


# ------------------------------------------------------------ replanning and attempt counting


class Recording:
  """Scripted detector that also keeps each frame it was shown, failing (a grasp in the air)
  for its first ``fails`` calls and then grasping the box where it lies now: top-down,
  closing across the box's shorter horizontal side."""

  source = "recording"

  def __init__(self, fails: int):
    self.fails, self.frames, self.seeds = fails, [], []

  def __call__(self, rgb, depth, K, model_ids, poses, cam_to_world, seed):
    self.frames.append((rgb.copy(), depth.copy()))
    self.seeds.append(seed)
    p = np.asarray(poses)[0]
    axes, half = p[:3, :3], np.asarray(BOX) / 2
    up = int(np.argmax(np.abs(axes[2])))
    flat = [k for k in range(3) if k != up]
    close = min(flat, key=lambda k: half[k])
    closing = axes[:, close] * [1, 1, 0]
    closing /= np.linalg.norm(closing)
    approach = np.array([0.0, 0.0, -1.0])
    R = np.stack([approach, closing, np.cross(approach, closing)], 1)
    top = p[2, 3] + half[up] * abs(axes[2, up])
    t = [p[0, 3], p[1, 3], top - 0.005]  # fingertips 2.5 cm down: above the table
    if len(self.frames) <= self.fails:
      t = [t[0], t[1], t[2] + 0.2]  # 20 cm above the box: closes on air
    inv = np.linalg.inv(cam_to_world)
    row = np.zeros(17, np.float32)
    row[0], row[1], row[2], row[3] = 0.9, 0.1, 0.02, 0.02
    row[4:13] = (inv[:3, :3] @ R).reshape(9)
    row[13:16] = inv[:3, :3] @ np.asarray(t) + inv[:3, 3]
    return row[None]


def test_clutter_replans_on_a_fresh_frame_after_a_failure_and_counts_every_attempt(box_episode):
  ep = box_episode
  ep.detector = Recording(fails=1)
  res = P.clutter(ep, 0)
  assert [r["reason"] for r in res["records"]] == ["empty", "ok"]
  assert res["attempts"] == 2 and res["successes"] == 1 and res["success_rate"] == 0.5
  assert res["lifted"] == [0] and res["cleared"]
  # the second plan came from a new render (new sensor noise or view) and a new seed
  (rgb0, depth0), (rgb1, depth1) = ep.detector.frames
  assert not (np.array_equal(depth0, depth1) and np.array_equal(rgb0, rgb1))
  assert ep.detector.seeds[0] != ep.detector.seeds[1]


@pytest.mark.parametrize("tries, reasons, drop_rate", [
  (1, ["empty"], 0.0),  # the paper's count: one attempt per placement
  (3, ["empty", "ok"], 1.0),  # a failure is followed by a replanned attempt; success ends it
])
def test_single_object_tries_per_drop_replan_and_count(box_episode, tries, reasons, drop_rate):
  ep = box_episode
  ep.detector = Recording(fails=1)
  ep.cfg = P.ProtocolConfig(attempts=1, tries_per_drop=tries)
  res = P.single_object(ep, [0])
  recs = res["objects"][0]["records"]
  assert [r["reason"] for r in recs] == reasons
  assert [r["try"] for r in recs] == list(range(len(reasons)))
  assert [r["drop"] for r in recs] == [0] * len(reasons)
  assert [r["attempt"] for r in recs] == list(range(len(reasons)))
  assert res["attempts"] == len(reasons) == len(ep.detector.frames)
  assert res["drops"] == 1 and res["drop_success_rate"] == drop_rate
  assert res["success_rate"] == (reasons.count("ok") / len(reasons))
  if tries > 1:
    assert not np.array_equal(ep.detector.frames[0][1], ep.detector.frames[1][1])


# --------------------------------------------------------------- objects that fit the gripper


class _Label:
  """A hand-made grasp label of one object: 2 points x 300 views x 12 angles x 4 depths."""

  def __init__(self, points):
    self.points = np.asarray(points, np.float32)
    self.shape = (len(points), 300, 12, 4)
    self.scores = np.full(self.shape, -1.0, np.float32)
    self.offsets = np.zeros((*self.shape, 3), np.float32)
    self.offsets[..., 2] = 0.1
    self.collision = np.zeros(self.shape, bool)


class _LabelDataset:
  def __init__(self, labels):
    self.labels = labels

  def grasp_label(self, m):
    return self.labels[m]


def test_gripper_fit_needs_a_narrow_force_closure_label():
  import trimesh

  mesh = trimesh.creation.box(extents=BOX)
  lab = _Label([[0, 0, 0], [0, 0, 0.05]])
  lab.scores[0, 0, 0, 0], lab.offsets[0, 0, 0, 0, 2] = 0.2, 0.1  # capped width: not narrow
  lab.scores[0, 1, 0, 0], lab.offsets[0, 1, 0, 0, 2] = 0.8, 0.05  # narrow, mu above friction
  lab.scores[0, 2, 0, 0], lab.offsets[0, 2, 0, 0, 2] = 0.2, 0.05  # narrow but self-colliding
  lab.collision[0, 2, 0, 0] = True
  ds = _LabelDataset({0: lab})
  fit = P.gripper_fit(ds, 0, mesh, friction=0.4)
  assert fit == {"fits": False, "closure_grasps": 1, "narrow_grasps": 0,
                 "min_extent": pytest.approx(BOX[0])}
  assert P.gripper_fit(ds, 0, mesh, friction=0.8)["fits"]  # the mu 0.8 label counts now
  lab.scores[1, 5, 3, 2], lab.offsets[1, 5, 3, 2, 2] = 0.4, 0.099
  assert P.gripper_fit(ds, 0, mesh, friction=0.4)["narrow_grasps"] == 1


def _single_result(per_object):
  """A single-object result with (fits, successes, attempts) per object."""
  objects = [{"model_id": k, "split": "train", "fits": f, "fit": {"min_extent": 0.05},
              "attempts": n, "successes": s, "success_rate": s / n, "records": []}
             for k, (f, s, n) in enumerate(per_object)]
  res = {"protocol": "single_object", "objects": objects,
         "attempts": sum(o["attempts"] for o in objects),
         "successes": sum(o["successes"] for o in objects), "drops": 0,
         "reasons": {"ok": 0}}
  res["success_rate"] = res["successes"] / res["attempts"]
  return res


def test_reports_give_success_on_the_fitting_objects_and_on_all():
  res = _single_result([(True, 13, 20), (True, 7, 20), (False, 0, 20)])
  iv = P.summary_intervals(res)
  assert iv["fitting"]["rate"] == pytest.approx(20 / 40)
  assert iv["fitting"]["units"] == 2 and iv["fitting"]["attempts"] == 40
  assert iv["all"]["rate"] == pytest.approx(20 / 60) and iv["all"]["units"] == 3
  text = P.format_single(res)
  assert "| 002 | train | no | 5.0 | 20 | 0 | 0.0% |" in text
  assert "| fitting | - | yes | - | 40 | 20 | 50.0% [" in text
  assert "| all | - | - | - | 60 | 20 | 33.3% [" in text


def test_pooled_seeds_resample_seeds_and_objects():
  runs = []
  for seed, per in ((0, [(True, 10, 20), (False, 0, 20)]), (1, [(True, 16, 20), (True, 4, 20)])):
    r = _single_result(per)
    r.update(source="oracle_labels", camera="realsense", config={"seed": seed})
    runs.append(r)
  pooled = P.pool(runs)
  assert pooled["seeds"] == [0, 1]
  assert pooled["all"]["rate"] == pytest.approx(30 / 80) and pooled["all"]["groups"] == 2
  assert pooled["fitting"]["rate"] == pytest.approx(30 / 60)
  assert pooled["all"]["per_seed"] == {"0": 0.25, "1": 0.5}
  lo, hi = pooled["all"]["interval"]
  assert lo < 30 / 80 < hi
  assert "| fitting | 3 | 60 | 30 | 50.0% [" in P.format_pooled(pooled)
  runs[1]["config"]["seed"] = 0
  with pytest.raises(P.ProtocolError, match="seeds \\[0, 0\\] repeat"):
    P.pool(runs)
  runs[1]["source"] = "gt"
  with pytest.raises(P.ProtocolError, match="differ in source"):
    P.pool(runs)


# ----------------------------------------------------------------------------- the label oracle


def test_label_oracle_ranks_by_friction_and_drops_grasps_into_the_table():
  """Three labels of a box standing on the table: a bottom-up one (mu 0.2, the most robust,
  but its gripper reaches below the table top), top-down ones at mu 0.4 and 0.3. The oracle
  returns the two top-down grasps, the lower mu first, in the camera frame."""
  from graspjax import label_grid

  views = label_grid.views(300)
  down = int(np.argmax(views[:, 2]))  # approach -view: straight down
  up = int(np.argmin(views[:, 2]))
  lab = _Label([[0, 0, BOX[2] / 2 - 0.01], [0, 0, -BOX[2] / 2 + 0.01]])
  for p, v, mu in ((1, up, 0.2), (0, down, 0.4)):
    lab.scores[p, v, 0, 1], lab.offsets[p, v, 0, 1] = mu, (0.0, 0.02, 0.05)
  lab.scores[0, down, 6, 1], lab.offsets[0, down, 6, 1] = 0.3, (np.pi / 2, 0.02, 0.05)
  oracle = P.LabelOracle(_LabelDataset({0: lab}), sim_cfg=scene_lib.SimConfig())
  pose = np.eye(4)
  pose[2, 3] = BOX[2] / 2
  cam = np.eye(4)
  cam[:3, :3] = np.stack([[1, 0, 0], [0, -1, 0], [0, 0, -1]], 1)
  cam[:3, 3] = [0.0, 0.0, 0.6]
  rows = oracle(None, None, None, [0], pose[None], cam, seed=0)
  assert rows.shape == (2, 17)
  np.testing.assert_allclose(rows[:, 0], [1.1 - 0.3, 1.1 - 0.4], atol=1e-6)
  world_t = rows[:, 13:16] @ cam[:3, :3].T + cam[:3, 3]
  np.testing.assert_allclose(world_t, [[0, 0, BOX[2] - 0.01]] * 2, atol=1e-6)
  approach = (cam[:3, :3] @ rows[:, 4:13].reshape(-1, 3, 3))[:, :, 0]
  assert (approach[:, 2] < -0.99).all()  # the lattice view nearest to straight down
  # the bottom-up grasp's lowest box corner is below the table; the top-down ones clear it
  world = oracle.world_grasps([0], pose[None])
  low = P.lowest_gripper_point(world[:, 4:13].reshape(-1, 3, 3), world[:, 13:16], 0.1,
                               world[:, 3])
  assert sorted(low < 0) == [False, False, True]
  # a slow twin of the lowest point: every corner of the three boxes, moved to the world
  from graspjax.gripper import DEPTH_BASE as b, FINGER_WIDTH as f, HEIGHT as h

  for R, t, d in zip(world[:, 4:13].reshape(-1, 3, 3), world[:, 13:16], world[:, 3]):
    boxes = [((-b, -(0.05 + f), -h / 2), (d, -0.05, h / 2)),
             ((-b, 0.05, -h / 2), (d, 0.05 + f, h / 2)),
             ((-(b + f), -(0.05 + f), -h / 2), (-b, 0.05 + f, h / 2))]
    corners = [np.array([x, y, z]) for lo, hi in boxes for x in (lo[0], hi[0])
               for y in (lo[1], hi[1]) for z in (lo[2], hi[2])]
    slow = min((R @ c + t)[2] for c in corners)
    fast = P.lowest_gripper_point(R[None], t[None], 0.1, d)[0]
    assert fast == pytest.approx(slow, abs=1e-12)


def test_oracle_sources_are_named(box_episode):
  det = P.Detector("oracle_labels", box_episode.dataset, "kinect", overrides=["top=5"])
  assert det.oracle.top == 5 and det.oracle.friction_threshold == 0.4
  with pytest.raises(P.ProtocolError, match="source oracle_labels takes friction_threshold"):
    P.Detector("oracle_labels", box_episode.dataset, "kinect", overrides=["labels.value=x"])
  det = P.Detector("gt_friction", box_episode.dataset, "kinect", image_wh=(64, 32))
  assert det.source == "gt_friction" and det.config.labels.value == "friction"


def test_protocol_report_command_pools_runs(tmp_path, capsys):
  paths = []
  for seed, per in ((0, [(True, 10, 20), (False, 0, 20)]), (1, [(True, 16, 20), (True, 4, 20)])):
    r = _single_result(per)
    r.update(source="avn", camera="realsense", config={"seed": seed})
    (tmp_path / f"s{seed}").mkdir()
    (tmp_path / f"s{seed}" / "protocol.json").write_text(json.dumps(r))
    paths.append(str(tmp_path / f"s{seed}"))
  assert cli.main(["protocol-report", *paths, "--out", str(tmp_path / "pooled")]) == 0
  pooled = json.loads((tmp_path / "pooled" / "pooled.json").read_text())
  assert pooled["seeds"] == [0, 1] and pooled["all"]["rate"] == pytest.approx(30 / 80)
  assert "| all | 4 | 80 | 30 | 37.5% [" in capsys.readouterr().out
  assert cli.main(["protocol-report", str(tmp_path / "missing")]) == 2
  assert "missing: missing (expected the protocol.json" in capsys.readouterr().err
