"""graspjax.gripper (the one gripper predicate of the metric and FAS) against a per-point
Python loop of graspnetAPI's ``eval_utils.collision_detection``, points on faces included."""

import jax
import jax.numpy as jnp
import numpy as np

from graspjax import gripper

F32 = np.float32
N_GRASPS = 24
N_POINTS = 400


def _loop_boxes(target, width, depth, height=0.02, finger_width=0.01, depth_base=0.02):
  """graspnetAPI's masks, one point at a time (float32 scalars, as the metric computes
  them on float32 grasp arrays). Returns bool (4, P): left, right, bottom, inner."""
  out = np.zeros((4, len(target)), bool)
  w, d = F32(width), F32(depth)
  for i, (x, y, z) in enumerate(target):
    mask1 = (z > F32(-height / 2)) and (z < F32(height / 2))
    mask2 = (x > F32(-depth_base)) and (x < d)
    mask3 = y > -(w / F32(2) + F32(finger_width))
    mask4 = y < -w / F32(2)
    mask5 = y < (w / F32(2) + F32(finger_width))
    mask6 = y > w / F32(2)
    mask7 = (x > F32(-(depth_base + finger_width))) and (x < F32(-depth_base))
    out[0, i] = mask1 and mask2 and mask3 and mask4
    out[1, i] = mask1 and mask2 and mask5 and mask6
    out[2, i] = mask1 and mask3 and mask5 and mask7
    out[3, i] = mask1 and mask2 and (not mask4) and (not mask6)
  return out


def _neighbour(v, direction):
  """The next float32 after ``v`` towards ``direction`` (for 0: +-1e-7, since XLA on CPU
  flushes subnormals to zero)."""
  n = np.nextafter(v, F32(direction))
  return np.where(v == 0, F32(direction * 1e-7), n).astype(F32)


def _scene():
  """Random grasps (width, depth, R, t) and float32 gripper-frame points: scene points
  transformed as graspnetAPI does, plus points with coordinates exactly on every face of
  every box of their grasp (and the float32 neighbours just inside / outside)."""
  rng = np.random.default_rng(0)
  width = rng.uniform(0.0, 0.1, N_GRASPS).astype(F32)
  width[:3] = [0.0, 0.04, 0.1]
  depth = rng.choice([0.01, 0.02, 0.03, 0.04], N_GRASPS).astype(F32)
  q = rng.normal(size=(N_GRASPS, 3, 3))
  R = np.linalg.qr(q)[0]
  R = (R * np.sign(np.linalg.det(R))[:, None, None]).astype(F32)
  t = rng.uniform(-0.03, 0.03, (N_GRASPS, 3)).astype(F32)
  scene = rng.uniform(-0.08, 0.08, (N_POINTS, 3)).astype(F32)
  local = np.matmul(scene[None] - t[:, None], R)  # (G, P, 3): graspnetAPI's transform
  faces = np.empty((N_GRASPS, N_POINTS, 3), F32)
  for k in range(N_GRASPS):
    half, f = width[k] / F32(2), F32(0.01)
    xs = np.array([-0.02, depth[k], -0.03, 0.0, 0.005], F32)
    ys = np.array([half, -half, half + f, -(half + f), 0.0, half / 2], F32)
    zs = np.array([0.01, -0.01, 0.0, 0.004], F32)
    xs, ys, zs = (np.concatenate([v, _neighbour(v, 1), _neighbour(v, -1)]) for v in (xs, ys, zs))
    faces[k] = np.stack([rng.choice(xs, N_POINTS), rng.choice(ys, N_POINTS), rng.choice(zs, N_POINTS)], -1)
  return np.concatenate([local, faces], 1), width, depth


@jax.jit
def _shared(local, width, depth):
  box = gripper.boxes(local, width[:, None], depth[:, None])
  x, ay, z = local[..., 0], jnp.abs(local[..., 1]), local[..., 2]
  w = width[:, None]
  zs = gripper.z_slab(z)
  outer, inner = gripper.outer_y(ay, w), gripper.inner_y(ay, w)
  fingers = zs & gripper.finger_x(x, depth[:, None]) & outer & ~inner
  palm = zs & gripper.palm_x(x) & outer
  grasp_space = zs & gripper.finger_x(x, depth[:, None]) & inner
  return jnp.stack([box.left, box.right, box.bottom, box.inner]), box.occupied, jnp.stack(
    [fingers, palm, grasp_space])


def test_boxes_match_graspnetapi_point_loop_including_faces():
  local, width, depth = _scene()
  got, occupied, _ = jax.tree.map(np.asarray, _shared(jnp.asarray(local), jnp.asarray(width),
                                                      jnp.asarray(depth)))
  want = np.stack([_loop_boxes(local[k], width[k], depth[k]) for k in range(N_GRASPS)], 1)
  np.testing.assert_array_equal(got, want)
  np.testing.assert_array_equal(occupied, want[0] | want[1] | want[2])
  # every box is hit, and points on faces decide both ways (the test is not vacuous)
  on_face = np.zeros(local.shape[:2], bool)
  on_face[:, N_POINTS:] = True
  for b in range(4):
    assert want[b][on_face].sum() > 50 and (~want[b][on_face]).sum() > 50
  # the grasp space is closed in y, the fingers open: y = +-w/2 exactly is inner
  k = 1
  pts = np.array([[0.0, width[k] / F32(2), 0.0], [0.0, -width[k] / F32(2), 0.0]], F32)
  box = gripper.boxes(jnp.asarray(pts), width[k], depth[k])
  assert np.all(np.asarray(box.inner)) and not np.any(np.asarray(box.occupied))


def test_interval_form_equals_the_boxes():
  local, width, depth = _scene()
  boxes, _, intervals = jax.tree.map(np.asarray, _shared(jnp.asarray(local), jnp.asarray(width),
                                                         jnp.asarray(depth)))
  np.testing.assert_array_equal(intervals[0], boxes[0] | boxes[1])
  np.testing.assert_array_equal(intervals[1], boxes[2])
  np.testing.assert_array_equal(intervals[2], boxes[3])
  # the finger and palm x intervals are disjoint (the factored FAS relies on it)
  x = jnp.asarray(local[..., 0])
  assert not np.any(np.asarray(gripper.finger_x(x, jnp.asarray(depth)[:, None]) & gripper.palm_x(x)))


def _loop_approach(target, length, width, height, finger_width=0.01, depth_base=0.02):
  back = F32(-(depth_base + finger_width))
  return np.array([(x > back - F32(length)) and (x < back) and (abs(y) < F32(width / 2))
                   and (abs(z) < F32(height / 2)) for x, y, z in target])


def test_approach_box_and_box_bounds():
  local, width, depth = _scene()
  pts = local[0]
  got = np.asarray(gripper.approach_box(jnp.asarray(pts), 0.05, 0.06, 0.03))
  np.testing.assert_array_equal(got, _loop_approach(pts, 0.05, 0.06, 0.03))
  assert 10 < got.sum() < len(pts) - 10
  # box_bounds: the open interiors of the corner bounds are the boxes (off the faces)
  k = 5
  bounds = gripper.box_bounds(width[k], depth[k], approach_length=0.05, approach_width=0.06,
                              approach_height=0.03)
  box = gripper.boxes(jnp.asarray(local[k]), width[k], depth[k])
  masks = dict(left=box.left, right=box.right, bottom=box.bottom, inner=box.inner,
               approach=gripper.approach_box(jnp.asarray(local[k]), 0.05, 0.06, 0.03))
  off_face = np.arange(local.shape[1]) < N_POINTS  # the transformed random points
  for name, (lo, hi) in bounds.items():
    inside = np.all((local[k] > np.asarray(lo)) & (local[k] < np.asarray(hi)), -1)
    np.testing.assert_array_equal(inside[off_face], np.asarray(masks[name])[off_face], err_msg=name)
