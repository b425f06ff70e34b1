"""A generated synthetic dataset (the ``tiny_dataset`` fixture, preset ``test``):
layout, consistency of renders and poses, determinism, resume, and the official
toolkit (oracle) loading and scoring it."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest

from data_tools import make_dataset as md
from data_tools import presets
from graspjax.data.graspnet import GraspNetDataset

SCENES = (0, 100)


@pytest.fixture(scope="module")
def root(tiny_dataset) -> Path:
  return Path(tiny_dataset)


def test_layout_and_shapes(root):
  info = json.loads((root / "dataset.json").read_text())
  assert info["config"]["name"] == "test" and info["counts"]["frames"] == 2 * 2 * 256
  for sid in SCENES:
    d = root / "scenes" / f"scene_{sid:04d}"
    ids = [int(x) for x in (d / "object_id_list.txt").read_text().split()]
    assert ids and all((root / "models" / f"{i:03d}" / "textured.sdf").is_file() for i in ids)
    assert np.load(d / "rs_wrt_kn.npy").shape == (256, 4, 4)
    with np.load(root / "collision_label" / f"scene_{sid:04d}" / "collision_labels.npz") as f:
      assert sorted(f.keys()) == [f"arr_{i}" for i in range(len(ids))]
      for i, oid in enumerate(ids):
        with np.load(root / "grasp_label" / f"{oid:03d}_labels.npz") as g:
          assert f[f"arr_{i}"].shape == g["scores"].shape and f[f"arr_{i}"].dtype == bool
    for cam in ("kinect", "realsense"):
      c = d / cam
      poses = np.load(c / "camera_poses.npy")
      assert poses.shape == (256, 4, 4)
      np.testing.assert_allclose(poses[0], np.eye(4), atol=1e-9)
      assert np.load(c / "cam0_wrt_table.npy").shape == (4, 4)
      for kind, ext in (("rgb", "png"), ("depth", "png"), ("depth_clean", "png"), ("label", "png"),
                        ("meta", "mat"), ("annotations", "xml")):
        assert len(list((c / kind).glob(f"*.{ext}"))) == 256, (c, kind)
      assert not list(c.rglob("*.tmp"))


def test_frames_are_consistent(root):
  """Clean depth back-projected on an object's label lands on that object's mesh, the
  XML and .mat poses agree, and cam0_wrt_table @ camera_poses[f] @ pose_f is the same
  table-frame pose for every frame."""
  import trimesh

  for cam in ("kinect", "realsense"):
    ds = GraspNetDataset(root, cam)
    sid = 100
    K = ds.camK(sid)
    ids = list(ds.object_ids(sid))
    meshes = {i: trimesh.load(root / "models" / f"{i:03d}" / "textured.obj", process=False) for i in ids}
    world = None
    for frame in (0, 77, 255):
      oids, poses = ds.object_poses(sid, frame)
      meta = ds.meta(sid, frame)
      np.testing.assert_array_equal(meta["cls_indexes"], np.asarray(oids) + 1)
      np.testing.assert_allclose(np.transpose(meta["poses"], (2, 0, 1)), poses[:, :3, :], atol=2e-6)
      np.testing.assert_allclose(meta["intrinsic_matrix"], K, atol=1e-6)
      table = ds.cam0_wrt_table(sid) @ ds.camera_poses(sid)[frame] @ poses
      if world is None:
        world = table
      np.testing.assert_allclose(table, world, atol=1e-5)
      label = ds.label(sid, frame)
      assert set(np.unique(label)) <= {0, *[i + 1 for i in ids]}
      clean = cv2.imread(str(ds.camera_dir(sid) / "depth_clean" / f"{frame:04d}.png"),
                         cv2.IMREAD_UNCHANGED).astype(np.float64) / 1000
      depth = ds.depth(sid, frame)
      for oid, pose in zip(oids, poses):
        v, u = np.nonzero((label == oid + 1) & (clean > 0))
        if len(v) < 5:
          continue
        z = clean[v, u]
        pts = np.stack([(u - K[0, 2]) * z / K[0, 0], (v - K[1, 2]) * z / K[1, 1], z], 1)
        inv = np.linalg.inv(pose.astype(np.float64))
        local = pts @ inv[:3, :3].T + inv[:3, 3]
        _, dist, _ = trimesh.proximity.closest_point(meshes[oid], local)
        assert np.median(dist) < 1e-3 and np.percentile(dist, 95) < 2.5e-3, (cam, frame, oid)
      # the sensor depth is near the clean depth where both are valid
      both = (depth > 0) & (clean > 0)
      assert both.mean() > 0.5
      assert np.median(np.abs(depth[both] - clean[both])) < 0.01


def test_objects_rest_on_the_table_without_interpenetration(root):
  """Catalogue objects as placed: lowest point on z = 0 (table frame), and no surface
  sample of one object inside another (the objects' analytic SDFs)."""
  cfg = presets.get_preset("test")
  specs = {s.id: s for s in md.catalog(cfg, 0)}
  for sid in SCENES:
    scene = md.load_layout(root, sid)
    models = [md._model(specs[i]) for i in scene.object_ids]
    for i, (m, pose) in enumerate(zip(models, scene.object_poses)):
      verts = m.mesh.vertices @ pose[:3, :3].T + pose[:3, 3]
      assert abs(verts[:, 2].min()) < 1e-6
      samples = m.mesh.sample(2000, seed=i) @ pose[:3, :3].T + pose[:3, 3]
      for j, (other, opose) in enumerate(zip(models, scene.object_poses)):
        if i != j:
          inv = np.linalg.inv(opose)
          assert not np.any(other.contains(samples @ inv[:3, :3].T + inv[:3, 3])), (sid, i, j)


def test_same_seed_gives_identical_files(root, tmp_path):
  """Re-render a few frames and redo the collision labels in a fresh folder."""
  cfg = presets.get_preset("test")
  specs = md.catalog(cfg, 0)
  pools = md.scene_pools(cfg, specs)
  out = tmp_path / "again"
  (out / "grasp_label").mkdir(parents=True)
  for f in (root / "grasp_label").iterdir():
    (out / "grasp_label" / f.name).symlink_to(f)
  sid = 100
  md.make_layout(out, cfg, 0, sid, pools[sid], specs)
  md.make_render(out, cfg, 0, sid, "realsense", specs, frames=[0, 131])
  md.make_collision(out, cfg, 0, sid, specs)
  a, b = root / "scenes" / f"scene_{sid:04d}", out / "scenes" / f"scene_{sid:04d}"
  names = ["object_id_list.txt", "rs_wrt_kn.npy", "kinect/camera_poses.npy", "realsense/camK.npy"]
  for f in (0, 131):
    names += [f"realsense/{k}/{f:04d}.{e}" for k, e in (("rgb", "png"), ("depth", "png"),
              ("depth_clean", "png"), ("label", "png"), ("meta", "mat"), ("annotations", "xml"))]
  for n in names:
    assert (a / n).read_bytes() == (b / n).read_bytes(), n
  rel = Path("collision_label") / f"scene_{sid:04d}" / "collision_labels.npz"
  assert (root / rel).read_bytes() == (out / rel).read_bytes()


def test_check_reproducible_reports_identical_changed_and_missing_files(root, tmp_path, capsys):
  from data_tools import check_reproducible as cr

  res = cr.check(root, ("layout", "render", "collision"), scenes=[100], frames=[3], log=lambda s: None)
  assert res["compared"] == 9 + 12 + 1, res
  assert res["different"] == [] and res["missing"] == []
  # a copy without the images and with one changed intrinsics file
  fake = tmp_path / "fake"
  shutil.copytree(root, fake, symlinks=True, ignore=shutil.ignore_patterns(
    "rgb", "depth", "depth_clean", "label", "meta", "annotations", "collision_label"))
  camk = fake / "scenes" / "scene_0100" / "kinect" / "camK.npy"
  data = bytearray(camk.read_bytes())
  data[-1] ^= 1
  camk.write_bytes(bytes(data))
  assert cr.main([str(fake), "--steps", "layout,render", "--scenes", "100", "--frames", "3"]) == 1
  res = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
  assert res["different"] == ["scenes/scene_0100/kinect/camK.npy"]
  assert len(res["missing"]) == 12 and all("/0003." in m for m in res["missing"])
  assert cr.main([str(tmp_path / "nothing")]) == 2
  assert "dataset.json: missing" in capsys.readouterr().err
  assert cr.main([str(root), "--scenes", "7"]) == 2


def test_resume_rewrites_only_missing_work(root, tmp_path):
  """Delete one frame and a step marker in a copy: the rerun restores the same bytes and
  leaves finished steps alone."""
  cfg = presets.get_preset("test")
  copy = tmp_path / "copy"
  shutil.copytree(root, copy, symlinks=True)
  cam = copy / "scenes" / "scene_0000" / "kinect"
  original = {k: (cam / k / "0042.png").read_bytes() for k in ("rgb", "depth", "label")}
  for k in ("rgb", "depth", "label", "depth_clean"):
    (cam / k / "0042.png").unlink()
  (cam / "annotations" / "0042.xml").unlink()
  (copy / md.MARKERS / "scene_0000_render_kinect.done").unlink()
  untouched = copy / "scenes" / "scene_0100" / "kinect" / "rgb" / "0000.png"
  before = untouched.stat().st_mtime_ns
  md.make_dataset(copy, cfg, seed=0, workers=1, progress=False)
  for k, data in original.items():
    assert (cam / k / "0042.png").read_bytes() == data
  assert untouched.stat().st_mtime_ns == before
  assert (copy / md.MARKERS / "scene_0000_render_kinect.done").exists()
  with pytest.raises(ValueError, match="different config"):
    md.make_dataset(copy, presets.get_preset("tiny"), seed=0, progress=False)


def test_a_dataset_gains_scenes_of_a_split_and_nothing_else(root, tmp_path):
  """A preset that adds scenes (validation scenes, say) extends an existing folder: the check
  accepts it and records the new config; any other change, or fewer scenes, is refused."""
  import dataclasses  # noqa: PLC0415

  from graspjax import config as config_lib  # noqa: PLC0415

  folder = tmp_path / "d"
  folder.mkdir()
  cfg = presets.get_preset("test")
  (folder / "dataset.json").write_text((root / "dataset.json").read_text())
  more = dataclasses.replace(cfg, val_scenes=1)
  md._check_config(folder, more, 0)  # accepted, and recorded
  assert json.loads((folder / "dataset.json").read_text())["config"] == config_lib.to_dict(more)
  with pytest.raises(ValueError, match="different config"):
    md._check_config(folder, cfg, 0)  # fewer scenes
  with pytest.raises(ValueError, match="different config"):
    md._check_config(folder, dataclasses.replace(more, grasp_points=17), 0)
  with pytest.raises(ValueError, match="different config"):
    md._check_config(folder, dataclasses.replace(more, val_scenes=2), 1)  # another seed
  assert more.scene_ids() == [0, 90, 100] and presets.get_preset("small").scene_ids()[16:20] == [90, 91, 92, 93]


def test_show_scene_writes_contact_sheet(root, tmp_path):
  from graspjax.cli import main

  out = tmp_path / "sheet.png"
  assert main(["show-scene", str(root), "--scene", "0", "--camera", "realsense", "--frame", "3",
               "--out", str(out), "--glb", str(tmp_path / "s.glb")]) == 0
  img = cv2.imread(str(out))
  assert img.shape == (2 * 90, 3 * 160, 3)
  assert (tmp_path / "s.glb").stat().st_size > 1000


def test_ground_truth_grasps_are_visible_and_collision_free(root):
  from graspjax.viz.scene import frame_ground_truth

  ds = GraspNetDataset(root, "kinect")
  gt = frame_ground_truth(ds, 100, 5)
  assert len(gt) > 0
  allg = ds.scene_grasps(100, 5).to_array()
  assert len(gt) <= len(allg)
  assert np.all(gt[:, 0] >= 1.1 - 0.4 - 1e-6) and np.all(gt[:, 4 + 6] > 0)


# ------------------------------------------------------------------------ oracle

_LOAD = """
from graspnetAPI import GraspNet
root = inputs['root']
out = {}
for cam in ('kinect', 'realsense'):
    g = GraspNet(root, camera=cam, split='custom', sceneIds=[0, 100])
    gg = g.loadGrasp(sceneId=100, annId=3, camera=cam, fric_coef_thresh=0.4)
    pts, cols = g.loadScenePointCloud(100, cam, 3, format='numpy')
    coll = g.loadCollisionLabels(100)
    out[cam] = dict(grasps=gg.grasp_group_array, points=pts, ncoll=len(coll['scene_0100']),
                    shapes=[c.shape for c in coll['scene_0100']], objs=g.objIds)
outputs = out
"""


@pytest.mark.oracle
def test_graspnetapi_loads_the_dataset(root, oracle):
  res = oracle.run(_LOAD, root=str(root))
  for cam in ("kinect", "realsense"):
    ds = GraspNetDataset(root, cam)
    r = res[cam]
    ours = ds.scene_grasps(100, 3).to_array()
    assert len(r["grasps"]) == len(ours) > 0
    np.testing.assert_allclose(r["grasps"][:, 13:16], ours[:, 13:16], atol=1e-5)
    pts, _ = ds.scene_point_cloud(100, 3)
    np.testing.assert_allclose(r["points"], pts, atol=1e-6)
    assert r["ncoll"] == len(ds.object_ids(100))
    assert sorted(r["objs"]) == sorted({*ds.object_ids(0), *ds.object_ids(100)})


_EVAL_FRAMES = """
import numpy as np
from graspnetAPI import GraspNetEval, GraspGroup
from graspnetAPI.utils.config import get_config
from graspnetAPI.utils.eval_utils import create_table_points, transform_points, voxel_sample_points, eval_grasp
ge = GraspNetEval(inputs['root'], inputs['camera'], split='custom')
sid = int(inputs['scene'])
config = get_config()
table = create_table_points(1.0, 1.0, 0.05, dx=-0.5, dy=-0.5, dz=-0.05, grid_size=0.008)
models, dexmodels, _ = ge.get_scene_models(sid, ann_id=0)
models = [voxel_sample_points(m, 0.008) for m in models]
res = {}
for name in ('gt', 'random'):
    acc = []
    for k, ann in enumerate(inputs['frames']):
        arr = inputs[name + '_' + str(k)].astype(np.float32)
        gg = GraspGroup(arr)
        _, poses, cam_pose, align = ge.get_model_poses(sid, int(ann))
        table_t = transform_points(table, np.linalg.inv(np.matmul(align, cam_pose)))
        gl, sl, cl = eval_grasp(gg, models, dexmodels, poses, config, table=table_t, voxel_size=0.008, TOP_K=50)
        gl = [x for x in gl if len(x)]; sl = [x for x in sl if len(x)]
        a = np.zeros((50, 6))
        if sl:
            conf = np.concatenate(gl)[:, 0]; s = np.concatenate(sl)[np.argsort(-conf)]
            for fi, mu in enumerate([0.2, 0.4, 0.6, 0.8, 1.0, 1.2]):
                for kk in range(50):
                    a[kk, fi] = np.sum((s[:kk + 1] <= mu) & (s[:kk + 1] > 0)) / (kk + 1)
        acc.append(a)
    res[name] = np.array(acc)
outputs = res
"""


def _random_grasps(ds, scene, frame, n, rng):
  """Random grasps at observed scene points with random orientations (a weak baseline)."""
  from scipy.spatial.transform import Rotation

  pts, _ = ds.scene_point_cloud(scene, frame)
  label = ds.label(scene, frame)
  fg = pts[(label.reshape(-1)[ds.depth_raw(scene, frame).reshape(-1) > 0]) > 0]
  pick = fg[rng.integers(len(fg), size=n)] if len(fg) else pts[rng.integers(len(pts), size=n)]
  rot = Rotation.random(n, random_state=rng.integers(2**31)).as_matrix()
  arr = np.zeros((n, 17), np.float32)
  arr[:, 0] = rng.random(n)
  arr[:, 1] = rng.uniform(0.02, 0.1, n)
  arr[:, 2] = 0.02
  arr[:, 3] = rng.choice([0.01, 0.02, 0.03, 0.04], n)
  arr[:, 4:13] = rot.reshape(n, 9)
  arr[:, 13:16] = pick
  arr[:, 16] = -1
  return arr


@pytest.mark.oracle
def test_graspnetapi_scores_ground_truth_high_and_random_low(root, oracle):
  """The official per-image evaluation (eval_grasp, as GraspNetEval.eval_scene runs it)
  on 2 frames: ground-truth dumps score a high AP, random grasps a low one."""
  from graspjax.viz.scene import frame_ground_truth

  ds = GraspNetDataset(root, "kinect")
  rng = np.random.default_rng(0)
  frames = [0, 128]
  inputs = {}
  for k, f in enumerate(frames):
    gt = frame_ground_truth(ds, 100, f)
    assert len(gt) > 0
    inputs[f"gt_{k}"] = gt
    inputs[f"random_{k}"] = _random_grasps(ds, 100, f, 200, rng)
  res = oracle.run(_EVAL_FRAMES, root=str(root), camera="kinect", scene=100, frames=frames, **inputs)
  ap_gt, ap_random = float(res["gt"].mean()), float(res["random"].mean())
  print(json.dumps({"scene": 100, "camera": "kinect", "frames": frames, "ap_ground_truth": ap_gt,
                    "ap_random": ap_random}))
  assert ap_gt > 0.5, ap_gt
  assert ap_random < 0.2, ap_random
  assert ap_gt > 3 * ap_random


_EVAL_SCENE = """
from graspnetAPI import GraspNetEval
import numpy as np
ge = GraspNetEval(inputs['root'], inputs['camera'], split='custom')
outputs = {name: np.array(ge.eval_scene(int(inputs['scene']), dump_folder=inputs[name]))
           for name in ('gt_dump', 'random_dump')}
"""


@pytest.mark.slow
@pytest.mark.oracle
def test_graspnetapi_eval_scene_ground_truth_vs_random(root, oracle, tmp_path):
  """Full GraspNetEval.eval_scene (256 images) on dumps of every frame's ground truth
  and of random grasps (slow: the toolkit's force closure runs in Python)."""
  from graspjax.grasps import dump_path, write_dump
  from graspjax.viz.scene import frame_ground_truth

  ds = GraspNetDataset(root, "kinect")
  rng = np.random.default_rng(0)
  for f in range(256):
    write_dump(dump_path(tmp_path / "gt", 100, "kinect", f), frame_ground_truth(ds, 100, f))
    write_dump(dump_path(tmp_path / "random", 100, "kinect", f), _random_grasps(ds, 100, f, 200, rng))
  res = oracle.run(_EVAL_SCENE, root=str(root), camera="kinect", scene=100,
                   gt_dump=str(tmp_path / "gt"), random_dump=str(tmp_path / "random"), timeout=7200)
  ap_gt, ap_random = float(res["gt_dump"].mean()), float(res["random_dump"].mean())
  print(json.dumps({"scene": 100, "camera": "kinect", "ap_ground_truth": ap_gt, "ap_random": ap_random}))
  assert ap_gt > 0.5 and ap_random < 0.2
