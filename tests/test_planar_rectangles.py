"""Rectangle <-> 6-DoF conversions against graspnetAPI's own functions, and the planar class mask."""

import jax
import numpy as np
import pytest

from graspjax import geometry as geo
from graspjax.avn import labels as L
from graspjax.planar import rectangles as R

K = np.array([[231.79, 0.0, 162.46], [0.0, 231.84, 87.03], [0.0, 0.0, 1.0]])
H, W = 180, 320

# graspnetAPI looks intrinsics up by camera name; the oracle patches that lookup to ours
PATCH_K = """
import graspnetAPI.utils.utils as U
from graspnetAPI import GraspGroup, RectGraspGroup
K = inputs['K']
U.get_camera_intrinsic = lambda camera: K
"""


def rotation_about(axis, angle):
  axis = np.asarray(axis, float) / np.linalg.norm(axis)
  k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
  return np.eye(3) + np.sin(angle) * k + (1 - np.cos(angle)) * k @ k


def random_grasps(rng, n):
  """(n, 17) grasps in front of the camera; about half approach within ~10 deg of the axis."""
  out = np.zeros((n, 17))
  tilt = np.where(rng.random(n) < 0.6, rng.uniform(0, 0.18, n), rng.uniform(0, 1.5, n))
  for i in range(n):
    a = rotation_about(rng.normal(size=3), tilt[i]) @ np.array([0.0, 0.0, 1.0])
    rot = np.asarray(geo.viewpoint_to_matrix(a[None], np.array([rng.uniform(0, np.pi)])))[0]
    out[i, 4:13] = rot.reshape(9)
  z = rng.uniform(0.3, 1.0, n)
  uv = np.stack([rng.uniform(0, W, n), rng.uniform(0, H, n)], -1)
  out[:, 13:16] = np.asarray(geo.back_project(uv, z, K))
  out[:, 0] = rng.uniform(0.1, 1.0, n)
  out[:, 1] = rng.uniform(0.0, 0.1, n)
  out[:, 2] = 0.02
  out[:, 3] = rng.choice([0.01, 0.02, 0.03, 0.04], n)
  out[:, 16] = rng.integers(0, 9, n)
  return out


def edge_grasps():
  g = random_grasps(np.random.default_rng(0), 300)
  # edge cases: approach z just above / below the 0.99 cut, exactly along the axis, width 0
  for row, ang in ((0, np.arccos(0.9902)), (1, np.arccos(0.9898)), (2, 0.0), (3, 0.0)):
    a = rotation_about([1.0, 0.3, 0.0], ang) @ np.array([0.0, 0.0, 1.0])
    g[row, 4:13] = np.asarray(geo.viewpoint_to_matrix(a[None], np.array([0.7])))[0].reshape(9)
  g[3, 1] = 0.0
  return g


def outside_cone_grasps():
  g = random_grasps(np.random.default_rng(1), 5)
  g[:, 4:13] = np.eye(3)[[1, 0, 2]].reshape(9)  # approach along +y: outside the cone
  return g


def random_rects(rng, n):
  c = np.stack([rng.uniform(0, W - 1, n), rng.uniform(0, H - 1, n)], -1)
  ang = rng.uniform(0, 2 * np.pi, n)
  half = rng.uniform(1, 40, n)
  o = c + half[:, None] * np.stack([np.cos(ang), np.sin(ang)], -1)
  rects = np.concatenate([c, o, rng.uniform(1, 20, (n, 1)), rng.uniform(0, 1, (n, 1)),
                          rng.integers(0, 9, (n, 1))], 1)
  # edge cases: .5 centres (round half to even), zero-length open vector, zero height
  rects[0, :2] = (10.5, 20.5)
  rects[1, :2] = (11.5, 21.5)
  rects[2, 2:4] = rects[2, :2]
  rects[3, 4] = 0.0
  rects[4, :2] = (0.4, H - 1.4)
  return rects.astype(np.float32)


def rect_inputs():
  rng = np.random.default_rng(2)
  rects = random_rects(rng, 300)
  depth_mm = rng.integers(300, 1000, (H, W)).astype(np.uint16)
  depth_mm[rng.random((H, W)) < 0.2] = 0  # invalid pixels drop their rectangles
  return rects, depth_mm


@pytest.fixture(scope="module")
def official(oracle):
  """graspnetAPI's conversions of every test input, in one oracle run (its import is slow)."""
  rects, depth_mm = rect_inputs()
  return oracle.run(PATCH_K + """
rg = GraspGroup(inputs['g']).to_rect_grasp_group('realsense')
gg = RectGraspGroup()
gg.rect_grasp_group_array = inputs['rects'].astype(np.float64)
out = gg.to_grasp_group('realsense', inputs['depth'])
outputs = {'rect': rg.rect_grasp_group_array, 'grasps': out.grasp_group_array,
           'none': GraspGroup(inputs['g_out']).to_rect_grasp_group('realsense') is None}
""", g=edge_grasps(), g_out=outside_cone_grasps(), rects=rects, depth=depth_mm, K=K)


def test_grasps_to_rects_matches_graspnetapi(official):
  g = edge_grasps()
  got = R.grasps_to_rects(g, K)
  want = official["rect"]
  assert 0.2 * len(g) < len(want) < len(g)
  keep = g[:, 4 + 6] > 0.99  # R[2, 0], row-major
  assert keep[0] and not keep[1]
  assert got.shape == want.shape
  np.testing.assert_allclose(got, want, rtol=1e-5, atol=2e-3)


def test_grasps_to_rects_empty_when_none_in_cone(official):
  assert R.grasps_to_rects(outside_cone_grasps(), K).shape == (0, 7)
  assert official["none"]


def test_rects_to_grasps_matches_graspnetapi(official):
  rects, depth_mm = rect_inputs()
  got = R.rects_to_grasps(rects, depth_mm.astype(np.float32) / 1000.0, K)
  want = official["grasps"]
  assert 0.5 * len(rects) < len(want) < len(rects)
  assert got.shape == want.shape
  # float32 here, float64 there: rotations of 1-px rectangles differ in the 5th digit
  np.testing.assert_allclose(got, want, rtol=1e-5, atol=1e-4)
  np.testing.assert_allclose(got[:, 13:16], want[:, 13:16], rtol=1e-6, atol=1e-6)


def test_rects_to_grasps_drops_centres_outside_the_image():
  rects = np.array([[-3.0, 10.0, 5.0, 10.0, 4.0, 0.5, 1.0], [W + 2.0, 10.0, W - 5.0, 10.0, 4.0, 0.5, 1.0],
                    [5.0, 10.0, 9.0, 10.0, 4.0, 0.5, 1.0]], np.float32)
  got = R.rects_to_grasps(rects, np.full((H, W), 0.5, np.float32), K)
  assert got.shape == (1, 17)
  np.testing.assert_allclose(got[0, 13:16], geo.back_project(np.array([5.0, 10.0]), 0.5, K), atol=1e-6)
  rot = got[0, 4:13].reshape(3, 3)
  np.testing.assert_allclose(rot[:, 0], [0, 0, 1])
  assert abs(np.linalg.det(rot) - 1) < 1e-3


def test_round_trip_rect_grasp_rect():
  """A grasp made from a rectangle converts back to the same rectangle (up to the 2 cm base)."""
  rng = np.random.default_rng(3)
  rects = random_rects(rng, 50)[5:]
  depth = np.full((H, W), 0.6, np.float32)
  g = R.rects_to_grasps(rects, depth, K)
  # move the grasp 2 cm forward so the key points (2 cm behind t) sit at the rectangle's depth
  g[:, 13:16] += R.DEPTH_BASE * g[:, 4:13].reshape(-1, 3, 3)[:, :, 0]
  back = R.grasps_to_rects(g, K)
  assert back.shape == rects.shape
  np.testing.assert_allclose(back[:, :2], rects[:, :2], atol=2e-2)
  # graspnetAPI's key open point lies at -w/2 along the closing axis, which to_grasp_group
  # points at the rectangle's open point: the same (symmetric) grasp, mirrored open point
  np.testing.assert_allclose(back[:, 2:4], 2 * rects[:, :2] - rects[:, 2:4], atol=2e-2)
  # the key points' height is the fixed 2 cm jaw, not the rectangle's height
  np.testing.assert_allclose(back[:, 4], 0.02 * K[1, 1] / 0.6, rtol=1e-2)


def test_table_rects_equal_grasps_to_rects():
  rng = np.random.default_rng(4)
  g = random_grasps(rng, 200)
  pose = np.eye(4)
  pose[:3, :3] = rotation_about([0.2, 1.0, 0.1], 0.1)
  pose[:3, 3] = [0.01, -0.02, 0.03]
  # the table holds the grasps in the frame-0 camera: p0 = pose @ p
  rot = g[:, 4:13].reshape(-1, 3, 3)
  mu = rng.choice([0.1, 0.2, 0.4, 0.8], len(g))
  table = L.GraspTable(
    point=(g[:, 13:16] @ pose[:3, :3].T + pose[:3, 3]).astype(np.float32),
    approach=(rot[:, :, 0] @ pose[:3, :3].T).astype(np.float32),
    closing=(rot[:, :, 1] @ pose[:3, :3].T).astype(np.float32),
    friction=mu.astype(np.float32), width=g[:, 1].astype(np.float32),
    depth=g[:, 3].astype(np.float32), object_index=g[:, 16].astype(np.int32),
    mask=np.ones(len(g), bool))
  cfg = R.RectLabelConfig(friction_threshold=0.4, visibility=False)
  rects = jax.jit(lambda t, p, k: R.table_rects(t, p, k, cfg))(table, pose.astype(np.float32), K.astype(np.float32))
  rects = jax.device_get(rects).to_array()
  sel = mu <= 0.4
  want_g = g[sel].copy()
  want_g[:, 0] = 1.1 - mu[sel]
  want = R.grasps_to_rects(want_g, K)
  assert len(want) > 10
  np.testing.assert_allclose(rects, want, atol=2e-3)


def test_planar_view_mask():
  v, a = 60, 6
  centre = R.planar_view_mask(v, a, rule="centre")
  cell = R.planar_view_mask(v, a)
  assert centre.shape == cell.shape == (v * a,)
  approaches = geo.avn_approaches(v)
  np.testing.assert_array_equal(centre.reshape(v, a)[:, 0], approaches[:, 2] >= 0.99)
  assert np.all(cell[centre])
  # every approach inside the cone is labelled with a kept view (the labels' nearest view)
  rng = np.random.default_rng(5)
  dirs = np.stack([rotation_about(rng.normal(size=3), t) @ [0, 0, 1.0]
                   for t in rng.uniform(0, np.arccos(0.99) * 0.999, 2000)])
  views = np.asarray(geo.nearest_view(dirs, approaches))
  assert np.all(cell.reshape(v, a)[views, 0])
  # a kept view's every angle is kept; no view far outside the cone is kept
  m = cell.reshape(v, a)
  assert np.all(m.all(1) == m.any(1))
  assert np.all(approaches[m[:, 0], 2] > np.cos(np.radians(30)))
  # V = 20: no view centre inside the cone, but the nearest view's cell is
  assert not R.planar_view_mask(20, 6, rule="centre").any()
  assert R.planar_view_mask(20, 6).reshape(20, 6)[:, 0].sum() >= 1
  with pytest.raises(ValueError, match="rule"):
    R.planar_view_mask(20, 6, rule="x")
