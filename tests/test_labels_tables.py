"""Per-scene grasp tables: build / save / load round trip, and AVHs from them match the
loop oracle run on every grasp of the scene (all depths), here and via graspnetAPI."""

import dataclasses
from pathlib import Path

import jax
import numpy as np
import pytest
from test_labels_loop import loop_avh

from graspjax import geometry as geo
from graspjax.avn import labels as L
from graspjax.data import tables as T

CAMERA = "kinect"
SCENE = 3
FRAME = 5
IMAGE_HW = (72, 96)
K = geo.intrinsics_matrix(90.0, 90.0, 47.5, 35.5)
CONFIG = L.LabelConfig(grid=(18, 24), friction_threshold=0.6, visibility=False)


def _look_at(eye, target):
  z = target - eye
  z /= np.linalg.norm(z)
  x = np.cross(z, [0.0, -1.0, 0.0])
  x /= np.linalg.norm(x)
  y = np.cross(z, x)
  pose = np.eye(4)
  pose[:3, :3] = np.stack([x, y, z], 1)
  pose[:3, 3] = eye
  return pose


def make_scene(rng, num_objects=3, num_points=6):
  """Object labels, scene collisions and poses of a small scene (GraspNet label layout)."""
  ids = np.asarray(rng.choice(20, num_objects, replace=False))
  labels, collisions, poses = [], [], []
  angles = np.arange(12, dtype=np.float32) * np.float32(np.pi / 12)
  depths = np.asarray([0.01, 0.02, 0.03, 0.04], np.float32)
  for o in range(num_objects):
    pts = rng.normal(size=(num_points, 3))
    pts = (0.03 * pts / np.linalg.norm(pts, axis=1, keepdims=True)).astype(np.float32)
    offsets = np.zeros((num_points, 300, 12, 4, 3), np.float32)
    offsets[..., 0] = angles[None, None, :, None]
    offsets[..., 1] = depths
    offsets[..., 2] = rng.uniform(0.01, 0.1, (num_points, 300, 12, 4)).astype(np.float32)
    scores = rng.choice(np.asarray([-1, 0.2, 0.4, 0.6, 0.8, 1.0, 1.2], np.float32),
                        (num_points, 300, 12, 4), p=[0.7, 0.05, 0.05, 0.05, 0.05, 0.05, 0.05])
    self_coll = rng.random((num_points, 300, 12, 4)) < 0.2
    labels.append((pts, offsets, scores.astype(np.float32), self_coll))
    collisions.append(rng.random((num_points, 300, 12, 4)) < 0.2)
    pose = np.eye(4)
    pose[:3, :3] = geo.quaternion_to_matrix(rng.normal(size=4).astype(np.float32))
    pose[:3, 3] = [rng.uniform(-0.1, 0.1), rng.uniform(-0.08, 0.08), rng.uniform(0.5, 0.6)]
    poses.append(pose.astype(np.float32))
  cams = [np.eye(4)]
  for f in range(1, 8):  # cameras circling the scene, in frame-0 camera coordinates
    a = 0.12 * f
    eye = np.asarray([0.25 * np.sin(a), -0.05 * f / 8, 0.55 - 0.55 * np.cos(a)])
    cams.append(_look_at(eye, np.asarray([0.0, 0.0, 0.55])))
  return ids, np.asarray(poses), labels, collisions, np.asarray(cams, np.float32)


def reference_grasps(labels, collisions, poses, camera_pose, thresh, self_collision):
  """Every positive grasp (all depths) in the frame's camera: graspnetAPI's loadGrasp rule."""
  views = geo.generate_views(300)
  out = []
  inv = np.linalg.inv(camera_pose)
  for (pts, offsets, scores, self_coll), coll, pose in zip(labels, collisions, poses):
    m = (scores <= thresh) & (scores > 0) & ~coll
    if self_collision:
      m &= ~self_coll
    p, v, a, d = np.nonzero(m)
    r = np.asarray(geo.viewpoint_to_matrix(-views[v], offsets[p, v, a, d, 0]), np.float64)
    r = inv[:3, :3] @ pose[:3, :3] @ r
    t = (pts[p] @ pose[:3, :3].T + pose[:3, 3]) @ inv[:3, :3].T + inv[:3, 3]
    out.append(dict(R=r, t=t, mu=scores[p, v, a, d], width=offsets[p, v, a, d, 2]))
  return {k: np.concatenate([o[k] for o in out]) for k in out[0]}


def test_table_roundtrip_and_avh_equals_loop_oracle_on_all_grasps(tmp_path):
  rng = np.random.default_rng(0)
  ids, poses, labels, collisions, cams = make_scene(rng)
  cfg = T.TableConfig(friction_threshold=0.6)
  arrays = T.build_table_arrays(ids, poses, labels, collisions, cfg)
  path = T.table_path(tmp_path, SCENE, CAMERA)
  nbytes = T.save_table(path, arrays)
  assert nbytes == path.stat().st_size and not list(tmp_path.glob("*.tmp*"))
  assert arrays["friction"].dtype == np.float16 or arrays["friction"].dtype == np.float32
  table = T.load_table(path, size=arrays["point_index"].shape[0] + 37)
  assert table.mask.sum() == arrays["point_index"].shape[0] and not table.mask[-37:].any()

  # un-merged, all depths: exactly the grasps graspnetAPI would list for frame 0
  full = T.expand_table(T.build_table_arrays(ids, poses, labels, collisions,
                                             dataclasses.replace(cfg, merge_depths=False)))
  ref = reference_grasps(labels, collisions, poses, np.eye(4), 0.6, True)
  assert len(full.mask) == len(ref["mu"]) > 300
  # both list grasps in (object, point, view, angle, depth) order
  np.testing.assert_allclose(full.point, ref["t"], atol=2e-6)
  np.testing.assert_allclose(full.approach, ref["R"][:, :, 0], atol=2e-6)
  np.testing.assert_allclose(full.closing, ref["R"][:, :, 1], atol=2e-6)
  np.testing.assert_array_equal(full.friction, ref["mu"])
  np.testing.assert_allclose(full.width, ref["width"], atol=3.1e-5)  # half a float16 step below 0.125 m
  assert len(table.mask) - 37 < len(full.mask)  # merging depths shrinks the table

  # the AVH of another frame: jit on the merged table == loop oracle on every grasp
  ref_f = reference_grasps(labels, collisions, poses, cams[FRAME], 0.6, True)
  for config in (CONFIG, dataclasses.replace(CONFIG, value="friction", friction_threshold=0.4)):
    ours = np.asarray(L.rasterize_avh(table, cams[FRAME], K, IMAGE_HW, config))
    oracle = loop_avh(ref_f["t"], ref_f["R"][:, :, 0], ref_f["R"][:, :, 1], ref_f["mu"], np.eye(4),
                      K, IMAGE_HW, config)
    assert oracle.sum() > 30
    np.testing.assert_array_equal(ours, oracle)

  rep = T.table_bytes_report(path)
  assert rep["bytes_per_frame"] == nbytes / 256


def test_table_errors_name_file_and_field(tmp_path):
  rng = np.random.default_rng(1)
  ids, poses, labels, collisions, _ = make_scene(rng, num_objects=1, num_points=2)
  bad = [(labels[0][0], labels[0][1][:, :, :, :3], labels[0][2], labels[0][3])]
  with pytest.raises(T.TableError, match="offsets"):
    T.build_table_arrays(ids, poses, bad, collisions, T.TableConfig())
  path = tmp_path / "broken.npz"
  np.savez(path, version=np.int32(1), view=np.zeros(3))
  with pytest.raises(T.TableError, match="broken.npz.*missing field"):
    T.load_table(path)
  with pytest.raises(FileNotFoundError, match="labels build"):
    T.load_table(tmp_path / "none.npz")
  arrays = T.build_table_arrays(ids, poses, labels, collisions, T.TableConfig())
  T.save_table(tmp_path / "ok.npz", arrays)
  with pytest.raises(T.TableError, match="static size"):
    T.load_table(tmp_path / "ok.npz", size=1)


def write_layout(root: Path, ids, poses, labels, collisions, cams, frames, scene=SCENE):
  """The files graspnetAPI's loadGrasp and our table builder read, GraspNet layout."""
  scene_dir = root / "scenes" / f"scene_{scene:04d}"
  cam_dir = scene_dir / CAMERA
  (cam_dir / "annotations").mkdir(parents=True)
  (scene_dir / "object_id_list.txt").write_text("".join(f"{i}\n" for i in ids))
  np.save(cam_dir / "camera_poses.npy", cams)
  np.save(cam_dir / "camK.npy", K)
  for f in frames:
    objs = []
    for i, pose in zip(ids, poses):
      p = np.linalg.inv(cams[f].astype(np.float64)) @ pose  # that frame's camera coordinates
      q = geo.matrix_to_quaternion(p[:3, :3])
      objs.append(f"<obj><obj_id>{i}</obj_id><obj_name>{i:03d}.ply</obj_name><obj_path>x</obj_path>"
                  "<pos_in_world>" + " ".join(repr(float(x)) for x in p[:3, 3]) + "</pos_in_world>"
                  "<ori_in_world>" + " ".join(repr(float(x)) for x in q) + "</ori_in_world></obj>")
    (cam_dir / "annotations" / f"{f:04d}.xml").write_text("<scene>" + "".join(objs) + "</scene>")
  (root / "grasp_label").mkdir(exist_ok=True)
  for i, (pts, offsets, scores, self_coll) in zip(ids, labels):
    np.savez(root / "grasp_label" / f"{i:03d}_labels.npz", points=pts, offsets=offsets,
             scores=scores, collision=self_coll)
  (root / "collision_label" / f"scene_{scene:04d}").mkdir(parents=True)
  np.savez(root / "collision_label" / f"scene_{scene:04d}" / "collision_labels.npz", *collisions)


@pytest.mark.oracle
def test_avh_from_table_matches_graspnetapi_loadGrasp(tmp_path, oracle):
  """Positives from graspnetAPI's loadGrasp(format='6d') of frame F, rasterised by the loop
  oracle, equal our AVH from the frame-0 table built by `build_tables` (files on disk)."""
  rng = np.random.default_rng(2)
  ids, poses, labels, collisions, cams = make_scene(rng)
  write_layout(tmp_path, ids, poses, labels, collisions, cams, frames=(0, FRAME))
  # loadGrasp ignores the label's self-collision flag: compare with self_collision=False
  cfg = T.TableConfig(friction_threshold=0.6, self_collision=False)
  reports = T.build_tables(tmp_path, CAMERA, [SCENE], config=cfg, progress=False)
  assert reports[0]["grasps"] > 300 and reports[0]["bytes_per_scene"] > 0
  table = T.load_table(T.table_path(tmp_path / "grasp_tables", SCENE, CAMERA))
  out = oracle.run(
    """
from graspnetAPI import GraspNet
g = GraspNet(inputs['root'], camera=inputs['camera'], split='custom', sceneIds=[inputs['scene']])
labels = {}
for i in inputs['ids'].tolist():
    f = np.load(f"{inputs['root']}/grasp_label/{i:03d}_labels.npz")
    labels[i] = (f['points'].astype(np.float32), f['offsets'].astype(np.float32), f['scores'].astype(np.float32))
gg = g.loadGrasp(inputs['scene'], annId=inputs['frame'], format='6d', camera=inputs['camera'],
                 grasp_labels=labels, fric_coef_thresh=inputs['thresh'])
outputs = {'array': np.asarray(gg.grasp_group_array, np.float64)}
""",
    root=str(tmp_path), camera=CAMERA, scene=SCENE, frame=FRAME, ids=np.asarray(ids), thresh=0.6,
  )
  g = out["array"]
  assert len(g) > 300
  rot = g[:, 4:13].reshape(-1, 3, 3)
  mu = np.float32(1.1) - g[:, 0].astype(np.float32)  # loadGrasp reports score = 1.1 - mu
  mu = np.round(mu * 10) / 10  # labels are multiples of 0.2: undo the float32 round trip
  for config in (CONFIG, dataclasses.replace(CONFIG, value="friction", friction_threshold=0.4)):
    theirs = loop_avh(g[:, 13:16], rot[:, :, 0], rot[:, :, 1], mu, np.eye(4), K, IMAGE_HW, config)
    ours = np.asarray(L.rasterize_avh(table, cams[FRAME], K, IMAGE_HW, config))
    assert theirs.sum() > 30
    np.testing.assert_array_equal(ours, theirs)


@pytest.mark.oracle
def test_tiny_dataset_avh_matches_graspnetapi_loadGrasp(tiny_dataset, tmp_path, oracle):
  """The synthetic benchmark's own files: loadGrasp positives of a later frame, rasterised
  by the loop oracle, equal our AVH from the frame-0 table and camera_poses."""
  from graspjax.data.graspnet import GraspNetDataset

  camera, scene, frame = "kinect", 0, 7
  ds = GraspNetDataset(tiny_dataset, camera)
  cfg = T.TableConfig(friction_threshold=0.8, self_collision=False)
  T.build_tables(tiny_dataset, camera, [scene], out_dir=tmp_path, config=cfg, progress=False)
  table = T.load_table(T.table_path(tmp_path, scene, camera))
  out = oracle.run(
    """
from graspnetAPI import GraspNet
g = GraspNet(inputs['root'], camera=inputs['camera'], split='custom', sceneIds=[inputs['scene']])
gg = g.loadGrasp(inputs['scene'], annId=inputs['frame'], format='6d', camera=inputs['camera'],
                 grasp_labels=g.loadGraspLabels(g.getObjIds([inputs['scene']])), fric_coef_thresh=0.8)
outputs = {'array': np.asarray(gg.grasp_group_array, np.float64)}
""", root=str(tiny_dataset), camera=camera, scene=scene, frame=frame)
  g = out["array"]
  assert len(g) > 50
  rgb = ds.rgb(scene, frame)
  h, w = rgb.shape[:2]
  K = ds.camK(scene)
  config = L.LabelConfig(grid=(h // 5, w // 5), friction_threshold=0.8, visibility=False)
  rot = g[:, 4:13].reshape(-1, 3, 3)
  mu = np.round((np.float32(1.1) - g[:, 0].astype(np.float32)) * 10) / 10
  theirs = loop_avh(g[:, 13:16], rot[:, :, 0], rot[:, :, 1], mu, np.eye(4), K, (h, w), config)
  ours = np.asarray(L.rasterize_avh(table, ds.camera_poses(scene)[frame], K, (h, w), config))
  assert theirs.sum() > 10
  np.testing.assert_array_equal(ours, theirs)


def test_orientation_set_fast_path_equals_per_row_path_twin_and_loop_oracle():
  """Tables from labels carry their orientation set; classifying each orientation once and
  gathering per row gives the per-row path's labels bit for bit (visibility, friction
  grading, a cropped K), and both equal the loop oracle and the numpy twin."""
  from test_labels import random_depth

  rng = np.random.default_rng(5)
  ids, poses, labels, collisions, cams = make_scene(rng)
  arrays = T.build_table_arrays(ids, poses, labels, collisions, T.TableConfig(friction_threshold=0.6))
  table = T.expand_table(arrays)
  key, obj = T.orientation_keys(arrays)
  n = len(table.mask)
  assert table.has_orientations and table.num_orientations == len(np.unique(key))
  assert table.num_orientations < n <= T.max_orientations(arrays) * 4  # rows share orientations
  # every row's axes are exactly its orientation's; rows with one key share one orientation
  np.testing.assert_array_equal(table.approach, table.orientation_approach[table.orientation])
  np.testing.assert_array_equal(table.closing, table.orientation_closing[table.orientation])
  assert len(np.unique(table.orientation)) == table.num_orientations
  np.testing.assert_array_equal(np.unique(np.stack([key, table.orientation], 1), axis=0)[:, 1],
                                np.arange(table.num_orientations))
  plain = T.expand_table(arrays, orientations=False)
  assert not plain.has_orientations and "table_orientation" not in plain.to_batch()
  np.testing.assert_array_equal(plain.approach, table.approach)

  padded = L.pad_table(table, 1 << int(np.ceil(np.log2(n))))
  u = padded.num_orientations
  assert u & (u - 1) == 0 and u >= table.num_orientations
  assert L.GraspTable.from_batch(padded.to_batch()).num_orientations == u
  per_row = padded.without_orientations()
  k_crop = np.asarray(geo.crop_resize_intrinsics(K, (10, 6, 72, 54), (96, 72)), np.float32)
  depth = random_depth(rng, IMAGE_HW)
  visible = dataclasses.replace(CONFIG, visibility=True, visibility_tolerance=0.01)
  graded = dataclasses.replace(CONFIG, value="friction", friction_threshold=0.4, min_approach_z=0.2)
  checks = 0
  for config in (visible, graded):
    d = depth if config.visibility else None
    for cam, k in ((cams[FRAME], K), (cams[2], k_crop)):
      fast = np.asarray(L.rasterize_avh(padded, cam, k, IMAGE_HW, config, d))
      slow = np.asarray(L.rasterize_avh(per_row, cam, k, IMAGE_HW, config, d))
      np.testing.assert_array_equal(fast, slow)
      oracle = loop_avh(np.asarray(table.point), np.asarray(table.approach), np.asarray(table.closing),
                        np.asarray(table.friction), cam, k, IMAGE_HW, config, d)
      assert oracle.sum() > 20
      np.testing.assert_array_equal(fast, oracle)
      np.testing.assert_array_equal(L.rasterize_avh_numpy(padded, cam, k, IMAGE_HW, config, d), fast)
      checks += 1
  assert checks == 4
  with pytest.raises(ValueError, match="orientations"):
    L.pad_table(table, n, num_orientations=table.num_orientations - 1)
  with pytest.raises(ValueError, match="no orientation set"):
    L.pad_table(plain, n, num_orientations=8)


def test_rasteriser_table_keeps_what_the_rasteriser_reads_and_gives_the_same_avh():
  """A rasteriser table (point, friction, mask, uint16 orientation index and the set) gives
  the full table's AVH bit for bit, on the jit kernel and the numpy twin; what it lacks is
  refused in one clear error."""
  from test_labels import random_depth

  rng = np.random.default_rng(6)
  ids, poses, labels, collisions, cams = make_scene(rng)
  table_config = T.TableConfig(friction_threshold=0.6)
  arrays = T.build_table_arrays(ids, poses, labels, collisions, table_config)
  table = T.expand_table(arrays)
  n = len(table.mask)
  full = L.pad_table(table, 1 << int(np.ceil(np.log2(n))))
  compact = full.for_rasteriser()
  assert compact.is_rasteriser_table and not full.is_rasteriser_table and compact.has_orientations
  assert all(getattr(compact, f) is None for f in L.RASTERISER_DROPPED_FIELDS)
  assert compact.orientation.dtype == np.uint16
  np.testing.assert_array_equal(compact.orientation, full.orientation)
  assert compact.present_field_names() == ("point", "friction", "mask", *L.ORIENTATION_FIELDS)
  assert sorted(compact.to_batch()) == sorted("table_" + f for f in compact.present_field_names())
  row_bytes = sum(getattr(compact, f).nbytes for f in ("point", "friction", "mask", "orientation"))
  assert L.table_row_bytes(compact.num_orientations, rasteriser=True) == 19
  assert row_bytes == compact.size * 19
  full_bytes = sum(getattr(full, f).nbytes for f in (*full.field_names(), "orientation"))
  assert full_bytes == full.size * L.table_row_bytes(full.num_orientations) == full.size * 57
  # padding a rasteriser table keeps it one (same as padding first, then dropping)
  repadded = L.pad_table(table.for_rasteriser(), full.size, full.num_orientations)
  assert repadded.is_rasteriser_table
  for f in repadded.present_field_names():
    np.testing.assert_array_equal(getattr(repadded, f), getattr(compact, f))
  k_crop = np.asarray(geo.crop_resize_intrinsics(K, (10, 6, 72, 54), (96, 72)), np.float32)
  depth = random_depth(rng, IMAGE_HW)
  visible = dataclasses.replace(CONFIG, visibility=True, visibility_tolerance=0.01)
  graded = dataclasses.replace(CONFIG, value="friction", friction_threshold=0.4, min_approach_z=0.2)
  on_device = jax.device_put(compact)
  for config in (visible, graded):
    d = depth if config.visibility else None
    for cam, k in ((cams[FRAME], K), (cams[2], k_crop)):
      ref = np.asarray(L.rasterize_avh(full, cam, k, IMAGE_HW, config, d))
      assert ref.sum() > 0
      ours = np.asarray(L.rasterize_avh(on_device, cam, k, IMAGE_HW, config, d))
      np.testing.assert_array_equal(ours, ref)
      np.testing.assert_array_equal(L.rasterize_avh_numpy(compact, cam, k, IMAGE_HW, config, d),
                                    L.rasterize_avh_numpy(full, cam, k, IMAGE_HW, config, d))
  with pytest.raises(ValueError, match="no orientation set"):
    full.without_orientations().for_rasteriser()
  with pytest.raises(ValueError, match="rasteriser table"):
    compact.without_orientations()
  stripped = dataclasses.replace(compact, **{f: None for f in L.ORIENTATION_FIELDS})
  with pytest.raises(ValueError, match="no per-row approach"):
    L.rasterize_avh(stripped, cams[FRAME], K, IMAGE_HW, CONFIG)
  with pytest.raises(ValueError, match="no per-row approach"):
    L.rasterize_avh_numpy(stripped, cams[FRAME], K, IMAGE_HW, CONFIG)
  with pytest.raises(ValueError, match="all set"):
    dataclasses.replace(full, width=None).is_rasteriser_table  # noqa: B018
  with pytest.raises(ValueError, match="table_row_bytes"):
    L.table_row_bytes(0, rasteriser=True)
  assert L.orientation_index_dtype(1 << 16) == np.uint16
  assert L.orientation_index_dtype((1 << 16) + 1) == np.int32
