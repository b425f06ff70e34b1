"""Scenes, renderer, sensors, collision-label kernel and file writers of the synthetic
benchmark (no generated dataset needed; small shapes)."""

from __future__ import annotations

import io
import xml.etree.ElementTree as ET

import numpy as np
import pytest
import trimesh

from data_tools import collision_labels as cl
from data_tools import make_dataset as md
from data_tools import render, scenes, sensors
from graspjax import geometry


def _meshes():
  return {
    0: trimesh.creation.box((0.06, 0.04, 0.1)),
    1: trimesh.creation.cylinder(0.03, 0.08),
    2: trimesh.creation.icosphere(2, 0.035),
    3: trimesh.creation.capsule(0.06, 0.02),
    4: trimesh.creation.box((0.12, 0.03, 0.03)),
  }


@pytest.fixture(scope="module")
def scene():
  return scenes.make_scene(0, [0, 1, 2, 3, 4], _meshes(), np.random.default_rng(3),
                           scenes.SceneConfig(num_objects=(5, 5)))


def test_split_ids():
  assert scenes.split_of_scene(0) == "train" and scenes.split_of_scene(89) == "train"
  assert scenes.split_of_scene(90) == "val" and scenes.split_of_scene(99) == "val"
  assert scenes.split_of_scene(100) == "test_seen" and scenes.split_of_scene(130) == "test_similar"
  assert scenes.split_of_scene(189) == "test_novel"
  with pytest.raises(ValueError, match="190"):
    scenes.split_of_scene(190)


def test_objects_rest_on_table_without_interpenetration(scene):
  meshes = _meshes()
  posed = [meshes[i].copy().apply_transform(p) for i, p in zip(scene.object_ids, scene.object_poses)]
  assert len(posed) >= 3
  for m in posed:
    assert abs(m.bounds[0, 2]) < 1e-6  # touches z = 0 from above
    # resting: the centre of mass projects inside the support polygon's bounding box
    support = m.vertices[m.vertices[:, 2] < 1e-4]
    com = m.center_mass
    assert support[:, 0].min() - 1e-6 <= com[0] <= support[:, 0].max() + 1e-6
    assert support[:, 1].min() - 1e-6 <= com[1] <= support[:, 1].max() + 1e-6
  for i, a in enumerate(posed):
    samples = a.sample(800, seed=i) if hasattr(a, "sample") else a.vertices
    for j, b in enumerate(posed):
      if i != j:
        assert not np.any(b.contains(samples)), f"objects {i} and {j} interpenetrate"


def test_footprint_overlap_test():
  sq = np.array([[0, 0], [1, 0], [1, 1], [0, 1]], float)
  assert scenes.footprints_overlap(sq, sq + [0.5, 0.5], 0.0)
  assert not scenes.footprints_overlap(sq, sq + [1.5, 0], 0.1)
  assert scenes.footprints_overlap(sq, sq + [1.05, 0], 0.1)  # closer than the margin


@pytest.mark.parametrize("mesh_id", [0, 1, 2, 3])
def test_hull_candidates_give_the_full_hull(mesh_id):
  """The footprint hull from the candidate vertices equals the hull of all vertices
  (the slow twin) under random stable pose, yaw and shift, exactly."""
  mesh = {**_meshes(), 3: trimesh.creation.icosphere(3, 0.04).apply_scale((1.0, 0.6, 1.3))}[mesh_id]
  transforms, _ = scenes.stable_poses(mesh)
  rng = np.random.default_rng(mesh_id)
  for t0 in transforms:
    cand = scenes.hull_candidates(mesh.vertices, t0[:3, :3])
    assert 3 <= len(cand) <= len(mesh.vertices)
    if mesh_id >= 2:  # round meshes: most vertices are inside the footprint
      assert len(cand) < len(mesh.vertices) / 2
    for _ in range(5):
      yaw = np.eye(4)
      yaw[:3, :3] = scenes.rotation_z(rng.uniform(0.0, 2.0 * np.pi))
      t = yaw @ t0
      verts = mesh.vertices @ t[:3, :3].T + t[:3, 3]
      shift = rng.uniform(-0.2, 0.2, 2)
      full = scenes._convex_hull_2d(verts[:, :2] + shift)
      np.testing.assert_array_equal(scenes._convex_hull_2d(verts[cand, :2] + shift), full)


def test_camera_cap(scene):
  for cam in scenes.CAMERAS:
    t = scene.camera_poses[cam]
    assert t.shape == (256, 4, 4)
    np.testing.assert_allclose(t[:, :3, :3] @ np.swapaxes(t[:, :3, :3], 1, 2),
                               np.broadcast_to(np.eye(3), (256, 3, 3)), atol=1e-9)
    assert np.all(t[:, 2, 3] > 0.25)  # above the table
    # the optical axis meets the table near the scene centre
    z = t[:, :3, 2]
    s = -t[:, 2, 3] / z[:, 2]
    hit = t[:, :3, 3] + s[:, None] * z
    assert np.all(s > 0) and np.all(np.linalg.norm(hit[:, :2], axis=1) < 0.15)
    rel = scene.relative_camera_poses(cam)
    np.testing.assert_allclose(rel[0], np.eye(4), atol=1e-12)
    np.testing.assert_allclose(scene.cam0_wrt_table(cam) @ rel[17], t[17], atol=1e-12)
  np.testing.assert_allclose(scene.camera_poses["kinect"] @ scene.rs_wrt_kn,
                             scene.camera_poses["realsense"], atol=1e-12)
  # neighbouring frames are neighbours on the cap (serpentine sweep)
  step = np.linalg.norm(np.diff(scene.camera_poses["kinect"][:, :3, 3], axis=0), axis=1)
  assert step.max() < 0.2


def _plane_renderer(albedo=(0.5, 0.5, 0.5), meshes=(), poses=np.zeros((0, 4, 4)), fns=()):
  return render.SceneRenderer(list(meshes), poses, list(fns), np.random.default_rng(0),
                              render.RenderConfig(pixel_noise=0.0))


def _down_camera(height, x=0.0, y=0.0):
  return scenes.look_at((x, y, height), (x, y, 0.0), up=(0.0, 1.0, 0.0))


def test_render_depth_label_and_projection():
  box = trimesh.creation.box((0.1, 0.06, 0.04))
  pose = np.eye(4)
  pose[:3, 3] = (0.03, -0.02, 0.02)
  r = render.SceneRenderer([box], pose[None], [lambda p: np.full((len(p), 3), 0.8)],
                           np.random.default_rng(0), render.RenderConfig(pixel_noise=0.0))
  K = sensors.camera_intrinsics("kinect", (320, 180)).astype(np.float64)
  cam = _down_camera(0.5)
  fr = r.render(cam, K, (180, 320), "kinect", np.random.default_rng(0))
  assert fr.depth.dtype == np.float32 and fr.label.dtype == np.uint8
  obj = fr.label == 1
  np.testing.assert_allclose(fr.depth[obj], 0.5 - 0.04, atol=1e-5)  # box top
  table_px = (fr.label == 0) & (fr.depth > 0)
  np.testing.assert_allclose(fr.depth[table_px][:10], 0.5, atol=1e-5)  # flat table, z-depth
  # the box top centre projects to the centroid of the label mask
  centre_cam = np.linalg.inv(cam) @ np.array([0.03, -0.02, 0.04, 1.0])
  uv = np.asarray(geometry.project(centre_cam[:3], K))
  vv, uu = np.nonzero(obj)
  np.testing.assert_allclose([uu.mean(), vv.mean()], uv, atol=0.6)
  # box top faces the camera: cos incidence = 1 / |ray| for rays with camera z = 1
  rays = render.pixel_rays(K, (180, 320)).reshape(180, 320, 3)
  np.testing.assert_allclose(fr.cos_incidence[obj], 1 / np.linalg.norm(rays, axis=-1)[obj], atol=1e-5)
  assert fr.rgb[obj].mean() > fr.rgb[table_px].mean() * 0.5


def test_intrinsics_scaling():
  K = sensors.camera_intrinsics("realsense", (320, 180))
  np.testing.assert_allclose(K[0, 0], 927.17 / 4, rtol=1e-6)
  np.testing.assert_allclose(K[0, 2], (651.32 + 0.5) / 4 - 0.5, rtol=1e-6)
  with pytest.raises(ValueError, match="16:9"):
    sensors.camera_intrinsics("kinect", (320, 240))


# -------------------------------------------------------------- sensor statistics


def _plane_frame(height, albedo=0.5, hw=(90, 160)):
  r = render.SceneRenderer([], np.zeros((0, 4, 4)), [], np.random.default_rng(0),
                           render.RenderConfig(pixel_noise=0.0))
  r.table_params = np.array([albedo] * 6 + [100.0, 0.0])
  K = sensors.camera_intrinsics("kinect", (hw[1], hw[0])).astype(np.float64)
  return r.render(_down_camera(height), K, hw, "kinect", np.random.default_rng(1)), K


@pytest.mark.parametrize("height", [0.4, 0.8])
def test_sensor_noise_follows_configured_model(height):
  """Rendered flat table at two depths: noise std matches each sensor's sigma(z)."""
  fr, K = _plane_frame(height)
  seen = fr.depth > 0
  assert seen.mean() > 0.5
  rng = np.random.default_rng(7)
  kin = sensors.KinectConfig(flying_prob=0.0, random_prob=0.0)
  d = sensors.simulate_kinect(fr.depth, fr.cos_incidence, fr.albedo, rng, kin)
  ok = (d > 0) & seen
  assert ok.sum() > 0.9 * seen.sum()
  err = (d - fr.depth)[ok]
  assert abs(err.mean()) < 3 * kin.sigma(height) / np.sqrt(ok.sum()) + 1e-4
  np.testing.assert_allclose(err.std(), kin.sigma(height), rtol=0.08)
  rs = sensors.RealSenseConfig(random_prob=0.0, left_band=False)
  d = sensors.simulate_realsense(fr.depth, K[0, 0], fr.depth.shape[1], rng, rs)
  ok = (d > 0) & seen
  err = (d - fr.depth)[ok]
  f_native = K[0, 0] * 1280 / fr.depth.shape[1]
  quant = height**2 / (f_native * rs.baseline) / rs.subpixel
  expected = np.sqrt(rs.sigma(height) ** 2 + quant**2 / 12)
  np.testing.assert_allclose(err.std(), expected, rtol=0.08)
  # the z^2 law: compare the two sensors' growth between depths
  assert rs.sigma(0.8) / rs.sigma(0.4) == pytest.approx(4.0)


def test_kinect_hole_fractions():
  """Dropout fractions on dark, grazing and ordinary surfaces match the config."""
  kin = sensors.KinectConfig()
  rng = np.random.default_rng(11)
  n = (200, 200)
  depth = np.full(n, 0.6)
  bright = np.full(n + (3,), 0.6)
  facing = np.ones(n)
  d = sensors.simulate_kinect(depth, facing, bright, rng, kin)
  np.testing.assert_allclose((d == 0).mean(), kin.random_prob, atol=0.002)
  d = sensors.simulate_kinect(depth, facing, np.full(n + (3,), 0.03), rng, kin)
  expected = 1 - (1 - kin.dark_prob) * (1 - kin.random_prob)
  np.testing.assert_allclose((d == 0).mean(), expected, atol=0.015)
  d = sensors.simulate_kinect(depth, np.full(n, 0.1), bright, rng, kin)
  expected = 1 - (1 - kin.grazing_prob) * (1 - kin.random_prob)
  np.testing.assert_allclose((d == 0).mean(), expected, atol=0.015)
  # rendered: a plane seen at a grazing angle loses about grazing_prob of its pixels
  r = render.SceneRenderer([], np.zeros((0, 4, 4)), [], np.random.default_rng(0),
                           render.RenderConfig(pixel_noise=0.0))
  K = sensors.camera_intrinsics("kinect", (160, 90)).astype(np.float64)
  fr = r.render(scenes.look_at((0, -0.9, 0.08), (0, 0, 0)), K, (90, 160), "kinect", rng)
  graze = (fr.depth > 0) & (fr.cos_incidence < kin.grazing_cos) & (sensors._luminance(fr.albedo) > 0.1)
  assert graze.sum() > 500
  d = sensors.simulate_kinect(fr.depth, fr.cos_incidence, fr.albedo, rng,
                              sensors.KinectConfig(flying_prob=0.0, random_prob=0.0))
  np.testing.assert_allclose((d[graze] == 0).mean(), kin.grazing_prob, atol=0.04)


def test_flying_pixels_and_stereo_shadow():
  depth = np.full((40, 80), 0.8)
  depth[:, 40:] = 0.5  # a foreground slab on the right half
  cos = np.ones_like(depth)
  alb = np.full(depth.shape + (3,), 0.6)
  rng = np.random.default_rng(0)
  kin = sensors.KinectConfig(noise_base=0.0, noise_slope=0.0, random_prob=0.0, flying_prob=1.0)
  d = sensors.simulate_kinect(depth, cos, alb, rng, kin)
  edge = d[:, 39:41]
  assert np.all((edge > 0.5 - 1e-9) & (edge < 0.8 + 1e-9))
  assert np.mean((edge > 0.51) & (edge < 0.79)) > 0.9  # mixed returns between the surfaces
  np.testing.assert_allclose(d[:, :38], 0.8, rtol=1e-6)
  # stereo: the second imager (at +b) cannot see a band left of the foreground edge
  fx, b = 200.0, 0.055
  shadow = sensors.stereo_shadow(depth, fx, b, left_band=False)
  width = fx * b * (1 / 0.5 - 1 / 0.8)  # disparity difference in pixels
  band = shadow[0]
  assert not band[40:].any()
  assert band[:40].sum() == pytest.approx(width, abs=1.0)
  assert band[40 - int(width) + 1 : 40].all()


# ---------------------------------------------------------------- collision labels


def _official_collision(points, rotation, t, width, depth):
  """Slow twin: graspnetAPI collision_detection's masks, one grasp at a time."""
  height, depth_base, finger_width = 0.02, 0.02, 0.01
  target = (points - t) @ rotation
  mask1 = (target[:, 2] > -height / 2) & (target[:, 2] < height / 2)
  mask2 = (target[:, 0] > -depth_base) & (target[:, 0] < depth)
  mask3 = target[:, 1] > -(width / 2 + finger_width)
  mask4 = target[:, 1] < -width / 2
  mask5 = target[:, 1] < (width / 2 + finger_width)
  mask6 = target[:, 1] > width / 2
  mask7 = (target[:, 0] > -(depth_base + finger_width)) & (target[:, 0] < -depth_base)
  left = mask1 & mask2 & mask3 & mask4
  right = mask1 & mask2 & mask5 & mask6
  bottom = mask1 & mask3 & mask5 & mask7
  return bool(np.any(left | right | bottom))


def test_collision_kernel_matches_official_masks_and_evaluator():
  import jax.numpy as jnp

  from graspjax.evaluation.collision import gripper_collision

  rng = np.random.default_rng(0)
  rot = cl.label_rotations()
  b, k = 2, 64
  rel = rng.uniform(-0.06, 0.06, (b, k, 3)).astype(np.float32)
  valid = rng.random((b, k)) < 0.8
  widths = rng.uniform(0.01, 0.1, (b, 300, 12, 4)).astype(np.float32)
  got = np.asarray(cl.collide_points(jnp.asarray(rel), jnp.asarray(valid), jnp.asarray(rot),
                                     jnp.asarray(widths), jnp.asarray(cl.LABEL_DEPTHS, jnp.float32)))
  assert 0.05 < got.mean() < 0.95
  picks = [(i, rng.integers(300), rng.integers(12), rng.integers(4)) for i in range(b) for _ in range(40)]
  for i, v, a, d in picks:
    want = _official_collision(rel[i][valid[i]].astype(np.float64), rot[v, a].astype(np.float64),
                               np.zeros(3), float(widths[i, v, a, d]), cl.LABEL_DEPTHS[d])
    assert got[i, v, a, d] == want, (i, v, a, d)
  i = 1
  n = 300 * 12 * 4
  col, _ = gripper_collision(jnp.asarray(rel[i]), jnp.asarray(np.repeat(rot[:, :, None], 4, 2).reshape(n, 3, 3)),
                             jnp.zeros((n, 3)), jnp.asarray(widths[i].reshape(n)),
                             jnp.asarray(np.tile(cl.LABEL_DEPTHS, 3600), jnp.float32),
                             point_mask=jnp.asarray(valid[i]), chunk=1200)
  np.testing.assert_array_equal(np.asarray(col).reshape(300, 12, 4), got[i])


def test_table_collision_exact_against_dense_slab():
  import jax.numpy as jnp

  rng = np.random.default_rng(1)
  rot = cl.label_rotations()
  pose = np.eye(4)
  pose[:3, :3] = scenes.euler_xyz((20.0, -10.0, 35.0))
  pose[:3, 3] = (0.01, 0.02, 0.03)
  pts_model = rng.uniform(-0.04, 0.04, (3, 3))
  widths = rng.uniform(0.01, 0.1, (3, 300, 12, 4)).astype(np.float32)
  got = np.asarray(cl.collide_table(jnp.asarray(pts_model, jnp.float32), jnp.asarray(pose[2, :3], jnp.float32),
                                    jnp.asarray(pose[2, 3], jnp.float32), jnp.asarray(rot),
                                    jnp.asarray(widths), jnp.asarray(cl.LABEL_DEPTHS, jnp.float32)))
  assert 0.02 < got.mean() < 0.98
  # slow twin: sample each gripper box (closed, 1 mm grid) and look for a sample strictly
  # inside the slab; the two may only disagree when the box grazes the slab by < 1 mm
  def box_samples(x0, x1, y0, y1):
    xs, ys, zs = (np.linspace(lo, hi, max(2, int((hi - lo) / 0.001) + 1))
                  for lo, hi in ((x0, x1), (y0, y1), (-0.01, 0.01)))
    return np.stack(np.meshgrid(xs, ys, zs, indexing="ij"), -1).reshape(-1, 3)

  mismatches = 0
  picks = [(p, rng.integers(300), rng.integers(12), rng.integers(4)) for p in range(3) for _ in range(40)]
  for p, v, a, d in picks:
    w, dep = float(widths[p, v, a, d]), cl.LABEL_DEPTHS[d]
    local = np.concatenate([
      box_samples(-0.02, dep, -w / 2 - 0.01, -w / 2),
      box_samples(-0.02, dep, w / 2, w / 2 + 0.01),
      box_samples(-0.03, -0.02, -w / 2 - 0.01, w / 2 + 0.01),
    ])
    z_table = (pts_model[p] + local @ rot[v, a].T.astype(np.float64)) @ pose[2, :3] + pose[2, 3]
    want = bool(np.any((z_table < 0) & (z_table > -0.05)))
    if got[p, v, a, d] != want:
      mismatches += 1
      grazing = min(abs(z_table.min()), abs(z_table.max() + 0.05))
      assert grazing < 0.0015, (p, v, a, d, z_table.min(), z_table.max())
  assert mismatches <= 3


def test_scene_collision_labels_touching_objects():
  box = trimesh.creation.box((0.04, 0.04, 0.04))
  poses = np.stack([np.eye(4), np.eye(4)])
  poses[0, :3, 3] = (0.0, 0.0, 0.02)
  poses[1, :3, 3] = (0.2, 0.0, 0.02)  # far away: no object collisions at all
  top = np.array([[0.0, 0.0, 0.02]])  # centre of the top face
  widths = [np.full((1, 300, 12, 4), 0.05, np.float32)] * 2
  cfg = cl.CollisionLabelConfig(table=False)
  far = cl.scene_collision_labels([top, top], widths, poses, [box, box], cfg)
  assert not far[0].any() and not far[1].any()
  poses[1, :3, 3] = (0.0, 0.0, 0.02 + 0.04 + 0.005)  # a box floating 5 mm above the top face
  near = cl.scene_collision_labels([top, top], widths, poses, [box, box], cfg)
  views = geometry.generate_views(300)
  # approaching from straight above (approach -z) at depth 1 cm: the palm sits 1-2 cm
  # above the face, inside the floating box
  v = int(np.argmax(views[:, 2]))
  assert near[0][0, v].all()
  # the table: from the bottom face centre (on the table) approaching upward, the palm
  # sits 2-3 cm below the table top; from the top face approaching downward, the
  # fingertips stay above the table for depths up to 3 cm
  bottom = np.array([[0.0, 0.0, -0.02]])
  full = [cl.scene_collision_labels([p], widths[:1], poses[:1], [box], cl.CollisionLabelConfig())[0]
          for p in (bottom, top)]
  v_up = int(np.argmin(views[:, 2]))  # view z = -1: approach +z
  assert full[0][0, v_up].all()
  assert not full[1][0, v, :, :3].any()


# -------------------------------------------------------------------- file writers


def test_mat_file_is_deterministic_and_readable():
  import scipy.io

  data = {"poses": np.zeros((3, 4, 2), np.float32), "cls_indexes": np.array([[3, 5]], np.int32),
          "intrinsic_matrix": np.eye(3), "factor_depth": np.array([[1000.0]])}
  a = md.mat_bytes(data)
  b = md.mat_bytes(data)
  assert a == b and b"Created on" not in a[:116]
  back = scipy.io.loadmat(io.BytesIO(a))
  assert back["poses"].shape == (3, 4, 2) and back["factor_depth"][0, 0] == 1000.0
  np.testing.assert_array_equal(back["cls_indexes"], [[3, 5]])


def test_annotation_xml_layout_and_pose_round_trip():
  rng = np.random.default_rng(0)
  poses = np.stack([np.eye(4)] * 2)
  for p in poses:
    p[:3, :3] = scenes.euler_xyz(rng.uniform(-180, 180, 3))
    p[:3, 3] = rng.uniform(-0.3, 0.6, 3)
  xml = md.annotation_xml([7, 2], poses)
  top = ET.fromstring(xml)
  assert top.tag == "scene" and len(top) == 2
  for obj, oid, pose in zip(top, [7, 2], poses):
    assert [c.tag for c in obj] == ["obj_id", "obj_name", "obj_path", "pos_in_world", "ori_in_world"]
    assert int(obj[0].text) == oid
    t = np.array(obj[3].text.split(), float)
    q = np.array(obj[4].text.split(), float)
    np.testing.assert_allclose(t, pose[:3, 3], atol=1e-8)
    np.testing.assert_allclose(np.asarray(geometry.quaternion_to_matrix(q)), pose[:3, :3], atol=1e-6)
  assert md.annotation_xml([7, 2], poses) == xml


def test_npz_is_deterministic():
  arrays = {"arr_0": np.ones((2, 3), bool), "arr_1": np.zeros((1, 300, 12, 4), bool)}
  a, b = md.npz_bytes(arrays, compress=False), md.npz_bytes(arrays, compress=False)
  assert a == b
  with np.load(io.BytesIO(a)) as f:
    assert list(f.keys()) == ["arr_0", "arr_1"]
    np.testing.assert_array_equal(f["arr_0"], arrays["arr_0"])
