"""Tests of graspjax.data.graspnet against the official-layout fixture (and graspnetAPI)."""

from __future__ import annotations

import shutil
import zipfile

import cv2
import numpy as np
import pytest
import scipy.io

from graspjax import geometry
from graspjax.data import graspnet as gn
from graspjax.grasps import Grasps

from official_fixture import NUM_ANGLES, NUM_DEPTHS, NUM_VIEWS, write_official_fixture

SCENES = (100, 101)


@pytest.fixture(scope="module")
def root(tmp_path_factory):
  return write_official_fixture(tmp_path_factory.mktemp("graspnet"), scene_ids=SCENES)


@pytest.fixture(scope="module")
def ds(root):
  return gn.GraspNetDataset(root, "kinect")


@pytest.fixture
def broken(root, tmp_path):
  """A writable copy of the fixture (scene 100, kinect) to break files in."""
  dst = tmp_path / "copy"
  shutil.copytree(root, dst, ignore=shutil.ignore_patterns("scene_0101"))
  return dst, gn.GraspNetDataset(dst, "kinect")


# ------------------------------------------------------------------- scenes and frames


def test_splits_and_scene_ids(ds, root):
  assert list(gn.SPLITS["test"]) == list(range(100, 190))
  assert len(gn.SPLITS["train"]) == 100 - 10 and gn.SPLITS["test_novel"][0] == 160
  # the official training split is trainval; its last ten scenes are the validation split
  assert list(gn.SPLITS["trainval"]) == list(range(100)) == list(gn.SPLITS["train"]) + list(gn.SPLITS["val"])
  assert ds.available_scene_ids() == list(SCENES)
  assert ds.scene_ids([101, 100]) == [101, 100]
  assert ds.scene_ids("test_seen", missing="skip") == list(SCENES)
  with pytest.raises(gn.DatasetError, match=r"28 requested scene\(s\) missing.*scene_0102"):
    ds.scene_ids("test_seen")
  with pytest.raises(gn.DatasetError, match="scene_0005"):
    ds.scene_ids([100, 5])
  with pytest.raises(gn.DatasetError, match="unknown split"):
    ds.scene_ids("validation")
  assert gn.split_scene_ids(root, "seen") == list(SCENES)
  assert gn.split_scene_ids(root, "novel") == [] and gn.split_scene_ids(root, "all") == list(SCENES)
  assert ds.frame_ids(100) == [0, 1, 2]
  with pytest.raises(gn.DatasetError, match="camera"):
    gn.GraspNetDataset(root, "zed")
  with pytest.raises(gn.DatasetError, match="scenes"):
    gn.GraspNetDataset(root / "nope")


def test_images_meta_and_camera_files(ds):
  rgb, depth, label = ds.rgb(100, 1), ds.depth(100, 1), ds.label(100, 1)
  assert rgb.dtype == np.uint8 and rgb.shape == (48, 64, 3)
  assert depth.dtype == np.float32 and depth.shape == (48, 64)
  raw = cv2.imread(str(ds.frame_path(100, "depth", 1)), cv2.IMREAD_UNCHANGED)
  np.testing.assert_array_equal(depth, raw.astype(np.float32) / 1000)
  bgr = cv2.imread(str(ds.frame_path(100, "rgb", 1)))
  np.testing.assert_array_equal(rgb, bgr[..., ::-1])
  assert label.dtype == np.uint8 and set(np.unique(label)) <= {0, 1, 2, 3}
  assert (label > 0).sum() > 50  # the objects are visible
  # objects stand on the table: their pixels are closer than the table behind them
  meta = ds.meta(100, 1)
  assert meta["factor_depth"] == 1000.0 and meta["poses"].shape == (3, 4, 3)
  np.testing.assert_array_equal(meta["cls_indexes"], [1, 2, 3])
  np.testing.assert_allclose(meta["intrinsic_matrix"], ds.camK(100), rtol=1e-6)
  assert ds.camera_poses(100).shape == (256, 4, 4)
  np.testing.assert_allclose(ds.camera_poses(100)[0], np.eye(4), atol=1e-6)
  assert ds.cam0_wrt_table(100).shape == (4, 4)
  np.testing.assert_array_equal(ds.object_ids(100), [0, 1, 2])
  np.testing.assert_array_equal(ds.object_ids(101), [2, 1])
  paths = ds.model_paths(2)
  assert paths.ply.name == "nontextured.ply" and paths.sdf.is_file() and paths.obj.is_file()


def test_object_poses_match_meta_and_camera_motion(ds):
  ids0, poses0 = ds.object_poses(100, 0)
  cams = ds.camera_poses(100)
  for f in (1, 2, 200):
    ids, poses = ds.object_poses(100, f)
    np.testing.assert_array_equal(ids, ids0)
    assert poses.dtype == np.float32 and poses.shape == (3, 4, 4)
    # the same objects seen from camera f: pose_f = inv(cam_f) @ pose_0
    want = np.linalg.inv(cams[f].astype(np.float64)) @ poses0
    np.testing.assert_allclose(poses, want, atol=2e-5)
    if f < 3:
      meta = ds.meta(100, f)
      np.testing.assert_allclose(poses[:, :3, :4], meta["poses"].transpose(2, 0, 1), atol=2e-6)
  # the depth image agrees with the object poses: the projected centre of the sphere
  # (model 0, radius 3 cm) sees its front surface about 3 cm in front of its centre
  ids, poses = ds.object_poses(100, 1)
  centre = poses[0, :3, 3]
  u, v = np.asarray(geometry.project(centre, ds.camK(100)))
  d = ds.depth(100, 1)
  patch = d[int(round(v)) - 1 : int(round(v)) + 2, int(round(u)) - 1 : int(round(u)) + 2]
  patch = patch[patch > 0]
  assert patch.size and abs(np.median(patch) - (np.linalg.norm(centre) - 0.03)) < 0.01


def test_grasp_label_lazy_mmap_and_compressed(ds, root):
  lab0, lab1 = ds.grasp_label(0), ds.grasp_label(1)
  assert ds.grasp_label(0) is lab0  # cached
  assert all(lab0.is_memory_mapped.values()) and not any(lab1.is_memory_mapped.values())
  for obj, lab in ((0, lab0), (1, lab1)):
    ref = np.load(root / "grasp_label" / f"{obj:03d}_labels.npz")
    assert lab.shape == ref["scores"].shape == (12, NUM_VIEWS, NUM_ANGLES, NUM_DEPTHS)
    for name in gn.GraspLabel.FIELDS:
      np.testing.assert_array_equal(np.asarray(lab[name]), ref[name])
    points, offsets, scores, collision = lab  # iterable like graspnetAPI's tuple
    assert points.shape == (12, 3) and collision.dtype == np.bool_
  assert isinstance(lab0.offsets, np.memmap)
  import pickle

  clone = pickle.loads(pickle.dumps(ds))  # e.g. shipped to a grain worker
  np.testing.assert_array_equal(clone.grasp_label(0).scores, lab0.scores)
  assert clone.camera == "kinect" and clone.frame_ids(100) == ds.frame_ids(100)
  coll = ds.collision_labels(100)
  assert len(coll) == 3 and coll[2].shape == ds.grasp_label(2).shape and coll[0].dtype == bool


def _slow_scene_grasps(root, ds, scene, frame, thresh):
  """Independent numpy twin of loadGrasp('6d'): walks the label entry by entry."""
  ids, poses = ds.object_poses(scene, frame)
  order = list(ds.object_ids(scene))
  coll = np.load(root / "collision_label" / f"scene_{scene:04d}" / "collision_labels.npz")
  views = geometry.generate_views(NUM_VIEWS)
  rows, approach, angles, rot_pose = [], [], [], []
  for obj, pose in zip(ids, poses):
    lab = np.load(root / "grasp_label" / f"{obj:03d}_labels.npz")
    c = coll[f"arr_{order.index(obj)}"]
    for p, v, a, d in np.ndindex(*lab["scores"].shape):
      mu = lab["scores"][p, v, a, d]
      if not (0 < mu <= thresh) or c[p, v, a, d]:
        continue
      angle, depth, width = lab["offsets"][p, v, a, d]
      t = pose[:3, :3] @ lab["points"][p] + pose[:3, 3]
      rows.append(np.concatenate([[1.1 - mu, width, 0.02, depth], np.zeros(9), t, [obj]]))
      approach.append(-views[v])
      angles.append(angle)
      rot_pose.append(pose[:3, :3])
  rows = np.asarray(rows, np.float32)
  r = np.asarray(geometry.viewpoint_to_matrix(np.asarray(approach), np.asarray(angles)))
  rows[:, 4:13] = (np.asarray(rot_pose) @ r).reshape(-1, 9)
  return rows


def test_scene_grasps_match_slow_twin(ds, root, tmp_path):
  # shrink the labels so the entry-by-entry twin is quick: keep only 1 point per object
  small = tmp_path / "small"
  shutil.copytree(root, small, ignore=shutil.ignore_patterns("scene_0100", "rgb", "depth"))
  sd = gn.GraspNetDataset(small, "kinect")
  for obj in (0, 1, 2):
    lab = dict(np.load(small / "grasp_label" / f"{obj:03d}_labels.npz"))
    np.savez(small / "grasp_label" / f"{obj:03d}_labels.npz",
             **{k: (v[:1, :, :2, :1] if k != "points" else v[:1]) for k, v in lab.items()})
  cl = dict(np.load(small / "collision_label" / "scene_0101" / "collision_labels.npz"))
  np.savez(small / "collision_label" / "scene_0101" / "collision_labels.npz",
           **{k: v[:1, :, :2, :1] for k, v in cl.items()})
  for thresh in (0.4, 1.0):
    got = sd.scene_grasps(101, 2, fric_coef_thresh=thresh)
    assert isinstance(got, Grasps)
    want = _slow_scene_grasps(small, sd, 101, 2, thresh)
    assert len(want) > 20
    np.testing.assert_allclose(got.to_array(), want, atol=2e-6)
  # self_collision also drops the label's own collision
  all_ = ds.scene_grasps(100, 0)
  no_self = ds.scene_grasps(100, 0, self_collision=True, size=all_.size)
  assert 0 < no_self.num_valid() < all_.num_valid() and no_self.size == all_.size
  a = all_.to_array()
  assert np.all((a[:, 0] >= 0.7 - 1e-6) & (a[:, 0] < 1.1)) and np.all(a[:, 2] == 0.02)
  np.testing.assert_allclose(np.linalg.det(a[:, 4:13].reshape(-1, 3, 3)), 1, atol=1e-5)


def test_scene_point_cloud_basic(ds):
  pts, col = ds.scene_point_cloud(100, 0)
  d = ds.depth(100, 0)
  assert pts.shape == ((d > 0).sum(), 3) and col.shape == pts.shape
  np.testing.assert_allclose(np.sort(pts[:, 2]), np.sort(d[d > 0]), rtol=1e-6)
  # aligned cloud: the table top is z = 0 in the table frame
  pts_t, _ = ds.scene_point_cloud(100, 0, align=True)
  table = ds.label(100, 0)[ds.depth(100, 0) > 0] == 0
  assert np.percentile(np.abs(pts_t[table, 2]), 90) < 0.003
  full, _ = ds.scene_point_cloud(100, 0, use_mask=False, use_workspace=True)
  x1, y1, x2, y2 = ds.workspace(100, 0)
  assert full.shape == ((y2 - y1) * (x2 - x1), 3)


# ---------------------------------------------------------------------- bad files


def test_malformed_files_raise_dataset_error(broken):
  root, ds = broken
  cam = root / "scenes" / "scene_0100" / "kinect"
  cv2.imwrite(str(cam / "depth" / "0001.png"), np.zeros((4, 4), np.uint8))
  with pytest.raises(gn.DatasetError, match=r"depth/0001\.png.*uint16"):
    ds.depth(100, 1)
  (cam / "rgb" / "0002.png").unlink()
  with pytest.raises(gn.DatasetError, match=r"rgb/0002\.png: file does not exist"):
    ds.rgb(100, 2)
  (cam / "rgb" / "0000.png").write_bytes(b"garbage")
  with pytest.raises(gn.DatasetError, match=r"rgb/0000\.png: not a readable image"):
    ds.rgb(100, 0)
  k = np.load(cam / "camK.npy")
  k[0, 0] = np.nan
  np.save(cam / "camK.npy", k)
  with pytest.raises(gn.DatasetError, match=r"camK\.npy.*NaN"):
    ds.camK(100)
  np.save(cam / "camera_poses.npy", np.zeros((256, 3, 4)))
  with pytest.raises(gn.DatasetError, match=r"camera_poses\.npy: shape \(256, 3, 4\)"):
    ds.camera_poses(100)
  (cam / "annotations" / "0003.xml").write_text("<scene><obj><obj_id>1</obj_id></obj>")
  with pytest.raises(gn.DatasetError, match=r"0003\.xml: not valid XML"):
    ds.object_poses(100, 3)
  (cam / "annotations" / "0004.xml").write_text(
    "<scene><obj><obj_id>1</obj_id><pos_in_world>0 0</pos_in_world></obj></scene>")
  with pytest.raises(gn.DatasetError, match=r"0004\.xml: <obj> #0: <pos_in_world>.*3 finite"):
    ds.object_poses(100, 4)
  scipy.io.savemat(cam / "meta" / "0001.mat", {"poses": np.zeros((3, 4, 1))})
  with pytest.raises(gn.DatasetError, match=r"meta/0001\.mat: missing variable 'cls_indexes'"):
    ds.meta(100, 1)
  lab = dict(np.load(root / "grasp_label" / "002_labels.npz"))
  np.savez(root / "grasp_label" / "002_labels.npz", **{**lab, "scores": lab["scores"][:, :5]})
  with pytest.raises(gn.DatasetError, match=r"002_labels\.npz: inconsistent shapes"):
    ds.grasp_label(2)
  np.savez(root / "grasp_label" / "001_labels.npz", points=lab["points"])
  with pytest.raises(gn.DatasetError, match=r"001_labels\.npz: has no array 'offsets'"):
    ds.grasp_label(1)
  (root / "grasp_label" / "000_labels.npz").write_bytes(b"nope")
  with pytest.raises(gn.DatasetError, match=r"000_labels\.npz: not a readable \.npz"):
    ds.grasp_label(0)
  coll = root / "collision_label" / "scene_0100" / "collision_labels.npz"
  with zipfile.ZipFile(coll, "w") as z:
    z.writestr("arr_0.npy", b"")
  with pytest.raises(gn.DatasetError, match=r"collision_labels\.npz"):
    ds.collision_labels(100)
  (root / "scenes" / "scene_0100" / "object_id_list.txt").write_text("0\nx\n")
  with pytest.raises(gn.DatasetError, match=r"object_id_list\.txt: line 2"):
    ds.object_ids(100)
  shutil.rmtree(root / "models" / "001")
  with pytest.raises(gn.DatasetError, match=r"models/001/nontextured\.ply: file does not exist"):
    ds.model_paths(1)


# ------------------------------------------------------------------------ oracle


@pytest.mark.oracle
def test_scene_grasps_and_point_cloud_match_graspnetapi(oracle, ds, root):
  cases = [(100, 0, "kinect", 0.4), (100, 2, "realsense", 0.2), (101, 1, "kinect", 1.2)]
  flags = [dict(), dict(align=True), dict(use_workspace=True), dict(use_mask=False),
           dict(use_workspace=True, align=True, use_mask=False), dict(use_inpainting=True)]
  res = oracle.run(
    """
from graspnetAPI import GraspNet
outputs = {}
for cam in ('kinect', 'realsense'):
  g = GraspNet(inputs['root'], camera=cam, split='custom', sceneIds=inputs['scenes'])
  for scene, frame, c, th in inputs['cases']:
    if c != cam:
      continue
    gg = g.loadGrasp(scene, frame, format='6d', camera=cam, fric_coef_thresh=th,
                     grasp_labels=g.loadGraspLabels(g.getObjIds([scene])),
                     collision_labels=g.loadCollisionLabels(scene))
    outputs[(scene, frame, cam)] = gg.grasp_group_array
  for i, fl in enumerate(inputs['flags']):
    outputs[('pc', cam, i)] = g.loadScenePointCloud(100, cam, 1, format='numpy', **fl)
""",
    root=str(root), scenes=list(SCENES), cases=cases, flags=flags,
  )
  for scene, frame, cam, th in cases:
    d = ds if cam == "kinect" else gn.GraspNetDataset(root, cam)
    ours = d.scene_grasps(scene, frame, fric_coef_thresh=th).to_array()
    theirs = np.asarray(res[(scene, frame, cam)], np.float32)
    assert len(theirs) > 1000
    assert ours.shape == theirs.shape
    np.testing.assert_allclose(ours, theirs, atol=1e-5, rtol=0)  # same rows, same order
  for cam in ("kinect", "realsense"):
    d = ds if cam == "kinect" else gn.GraspNetDataset(root, cam)
    for i, fl in enumerate(flags):
      pts, col = d.scene_point_cloud(100, 1, **fl)
      tp, tc = res[("pc", cam, i)]
      if fl.get("use_inpainting"):
        # cv2.inpaint itself differs between OpenCV 4.7 (oracle env) and 5.x (ours) on the
        # filled pixels; every other pixel must match exactly
        raw = d.depth_raw(100, 1)
        assert pts.shape == tp.shape == (raw.size, 3)
        kept = raw.reshape(-1) >= 200
        pts, tp = pts[kept], tp[kept]
      np.testing.assert_allclose(pts, tp, atol=1e-5, rtol=0, err_msg=str(fl))
      np.testing.assert_allclose(col, tc, atol=1e-6, rtol=0, err_msg=str(fl))


@pytest.mark.oracle
def test_official_evaluator_reads_fixture_and_placeholder_dumps(oracle, ds, root, tmp_path):
  """graspnetAPI's eval_scene runs on the fixture over our dumps: frames written with no
  grasp (the placeholder row) score exactly 0, frame 0 holds real grasps."""
  from graspjax import grasps as G

  dump = tmp_path / "dump"
  g = G.nms(ds.scene_grasps(100, 0).sort_by_score().take(np.arange(2000)))
  for f in range(256):
    G.write_dump(G.dump_path(dump, 100, "kinect", f), g.to_array()[:50] if f == 0 else
                 np.zeros((0, 17), np.float32))
  res = oracle.run(
    """
from graspnetAPI import GraspNet, GraspNetEval
ge = GraspNetEval.__new__(GraspNetEval)  # its __init__ insists on all 90 test scenes
GraspNet.__init__(ge, inputs['root'], 'kinect', split='custom', sceneIds=[100])
outputs = dict(acc=np.asarray(ge.eval_scene(100, inputs['dump'])))
""",
    root=str(root), dump=str(dump),
  )
  acc = res["acc"]
  assert acc.shape == (256, 50, 6)
  assert np.all(acc[1:] == 0)
  assert np.all(np.isfinite(acc[0])) and acc[0].max() <= 1
