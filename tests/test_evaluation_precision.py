"""The evaluator's collision step in graspnetAPI's float64 arithmetic.

graspnetAPI moves the scene points (float64: float32 poses times float64 model points)
into each gripper frame in float64 and compares them with the gripper's boxes. A point a
few nanometres from a finger face, or from the grasp space's boundary when exactly
``empty_thresh`` points are inside, is decided by those float64 bits; float32 (about 30 nm
of rounding at half a metre from the camera) decides some of them the other way. These
tests put single points at such boundaries and compare with graspnetAPI's
``collision_detection``.
"""

from __future__ import annotations

import numpy as np
import pytest

from graspjax.evaluation import evaluator as ev

ORACLE_COLLISION = r"""
import numpy as np
from graspnetAPI.utils.eval_utils import collision_detection
outputs = dict(collision=[], empty=[])
for k in range(len(inputs['grasps'])):
    pts = inputs['points'][k][:inputs['counts'][k]]
    c, e = collision_detection([inputs['grasps'][k].astype(np.float64)], [pts], [None], [None],
                               pts, outlier=0.05)
    outputs['collision'].append(np.asarray(c[0]))
    outputs['empty'].append(np.asarray(e[0]))
"""


def _boundary_cases(n=64, seed=0):
  """``(points (n, P, 3) float64, counts (n,), grasps (n, 1, 17) float32)``: one grasp per
  case half a metre from the camera, 9 points well inside its grasp space and one point
  within +-60 nm of a finger face (even cases) or of the grasp space's far end (odd
  cases: 10 inner points or 9, i.e. empty or not)."""
  rng = np.random.default_rng(seed)
  width, depth = np.float32(0.05), np.float32(0.02)
  rows, points = [], []
  for k in range(n):
    q = np.linalg.qr(rng.normal(size=(3, 3)))[0]
    rot = (q * np.sign(np.linalg.det(q))).astype(np.float32)
    t = (np.array([0.0, 0.0, 0.5]) + rng.uniform(-0.1, 0.1, 3)).astype(np.float32)
    row = np.concatenate([[0.5, width, 0.02, depth], rot.ravel(), t, [-1]]).astype(np.float32)
    local = np.stack([rng.uniform(0.002, 0.018, 9), rng.uniform(-0.02, 0.02, 9),
                      rng.uniform(-0.008, 0.008, 9)], 1)
    off = rng.uniform(-6e-8, 6e-8)
    if k % 2 == 0:  # on the left finger's inner face y = -w/2
      edge = [0.01, -float(width) / 2 + off, 0.0]
    else:  # on the grasp space's far end x = depth
      edge = [float(depth) + off, 0.0, 0.0]
    local = np.concatenate([local, [edge]])
    r64, t64 = rot.astype(np.float64), t.astype(np.float64)
    points.append(local @ r64.T + t64)  # camera frame, float64 like graspnetAPI's scene
    rows.append(row[None])
  return np.stack(points), np.full(n, 10), np.stack(rows)


@pytest.mark.oracle
def test_collision_at_box_faces_matches_graspnetapi(oracle):
  points, counts, grasps = _boundary_cases()
  off = oracle.run(ORACLE_COLLISION, points=points, counts=counts, grasps=grasps)
  mask = np.ones(points.shape[:2], bool)
  coll, empty = ev.batched_collision(points, mask, grasps, ev.EvalConfig())
  want_empty = np.concatenate(off["empty"])
  want_blocked = np.concatenate(off["collision"])  # graspnetAPI ORs empty into collision
  # the cases really sit on the boundaries: both verdicts occur
  assert want_empty[1::2].any() and not want_empty[1::2].all()
  assert want_blocked[0::2].any() and not want_blocked[0::2].all()
  np.testing.assert_array_equal(empty[:, 0], want_empty)
  np.testing.assert_array_equal(coll[:, 0] | empty[:, 0], want_blocked)


def test_collision_is_float64_arithmetic():
  """Slow twin: the gripper-frame test in plain float64 numpy, case by case."""
  points, _, grasps = _boundary_cases(seed=1)
  coll, empty = ev.batched_collision(points, np.ones(points.shape[:2], bool), grasps,
                                     ev.EvalConfig())
  for k in range(len(points)):
    g = grasps[k, 0].astype(np.float64)
    local = (points[k] - g[13:16]) @ g[4:13].reshape(3, 3)
    x, y, z = local.T
    w, d = g[1], g[3]
    slab = np.abs(z) < 0.01  # |z| < height / 2, strict as graspnetAPI
    slab = (z > -0.01) & (z < 0.01)
    finger_x = (x > -0.02) & (x < d)
    left = slab & finger_x & (y > -(w / 2 + 0.01)) & (y < -w / 2)
    right = slab & finger_x & (y < w / 2 + 0.01) & (y > w / 2)
    bottom = slab & (y > -(w / 2 + 0.01)) & (y < w / 2 + 0.01) & (x > -0.03) & (x < -0.02)
    inner = slab & finger_x & ~(y < -w / 2) & ~(y > w / 2)
    assert coll[k, 0] == np.any(left | right | bottom), k
    assert empty[k, 0] == (inner.sum() < 10), k


ORACLE_TRANSFORM = r"""
from graspnetAPI.utils.eval_utils import transform_points
outputs = dict(a=transform_points(inputs['points'], inputs['t32']),
               b=transform_points(inputs['points'], inputs['t64']))
"""


@pytest.mark.oracle
def test_scene_points_are_moved_as_graspnetapi_moves_them(oracle):
  """The collision step's scene points (models by float32 poses, the table by the float64
  camera files) carry graspnetAPI's bits."""
  rng = np.random.default_rng(2)
  q = np.linalg.qr(rng.normal(size=(3, 3)))[0]
  t64 = np.eye(4)
  t64[:3, :3] = q * np.sign(np.linalg.det(q))
  t64[:3, 3] = rng.uniform(-0.5, 0.5, 3)
  t32 = t64.astype(np.float32)
  points = rng.uniform(-0.1, 0.1, (2000, 3))
  off = oracle.run(ORACLE_TRANSFORM, points=points, t32=t32, t64=t64)
  np.testing.assert_array_equal(ev._toolkit_transform(points, t32), off["a"])
  np.testing.assert_array_equal(ev._toolkit_transform(points, t64), off["b"])
  # and it is the rigid transform
  np.testing.assert_allclose(ev._toolkit_transform(points, t64), points @ t64[:3, :3].T + t64[:3, 3],
                             atol=1e-15)
