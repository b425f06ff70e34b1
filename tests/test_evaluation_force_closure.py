"""Force closure (contact search, normals, mu ladder) and gripper collision.

Three checks: (1) a slow, per-grasp, per-sample Python twin of dex-net's algorithm
(written from graspnetAPI's source, independent of the vectorised code); (2) the
official dex-net code itself in the graspnetAPI environment (``oracle``); (3) the
metric's collision boxes against graspnetAPI's ``collision_detection`` formulas,
written out point by point.
"""

from __future__ import annotations

import numpy as np
import pytest

import jax

from graspjax.evaluation import collision as col
from graspjax.evaluation import force_closure as fc

RES = 0.002
HALF = 0.046


def _grid():
  x = np.arange(int(round(2 * HALF / RES)) + 1) * RES - HALF
  return np.meshgrid(x, x, x, indexing="ij")


def sphere_sdf():
  X, Y, Z = _grid()
  return np.sqrt(X**2 + Y**2 + Z**2) - 0.03


def box_sdf():
  # exact box SDF plus a smooth bowl (real SDFs are never exactly planar: an exactly
  # linear SDF makes dex-net's quadratic fit fail on |a| < 1e-10 everywhere)
  X, Y, Z = _grid()
  q = np.abs(np.stack([X, Y, Z], -1)) - np.array([0.03, 0.02, 0.015])
  outside = np.linalg.norm(np.maximum(q, 0), axis=-1)
  inside = np.minimum(q.max(-1), 0)
  return outside + inside + 1e-4 * (X**2 + Y**2 + Z**2) / 0.03**2


def cylinder_sdf():
  X, Y, Z = _grid()
  d = np.stack([np.sqrt(X**2 + Y**2) - 0.02, np.abs(Z) - 0.035], -1)
  return np.minimum(d.max(-1), 0) + np.linalg.norm(np.maximum(d, 0), axis=-1)


SHAPES = {"sphere": sphere_sdf, "box": box_sdf, "cylinder": cylinder_sdf}


def make_sdf(name) -> fc.SDF:
  return fc.SDF(SHAPES[name](), np.full(3, -HALF), np.asarray(RES))


def random_grasps(rng, n):
  centers = rng.uniform(-0.015, 0.015, (n, 3))
  closing = rng.normal(size=(n, 3))
  # half of them near a principal axis, so that boxes and cylinders see antipodal pairs
  near_axis = rng.uniform(size=n) < 0.5
  axes = np.eye(3)[rng.integers(0, 3, n)] + 0.15 * closing
  closing = np.where(near_axis[:, None], axes, closing)
  closing /= np.linalg.norm(closing, axis=-1, keepdims=True)
  widths = np.where(
    rng.uniform(size=n) < 0.5, rng.integers(1, 11, n) * 0.01, rng.uniform(0.005, 0.1, n)
  )
  return centers, closing, widths


# ------------------------------------------------------------------ slow loop twin


def _slow_value(grid, origin, res, c):
  dims = np.array(grid.shape)
  if np.any(c < 0) or np.any(c >= dims):
    cc = np.clip(c, 0, dims - 1)
    return _slow_value(grid, origin, res, cc) + np.linalg.norm(c - cc) * res
  cc = np.clip(c, 0, dims - 1)
  lo = np.floor(cc)
  v = 0.0
  for dx in (0, 1):
    for dy in (0, 1):
      for dz in (0, 1):
        p = lo + [dx, dy, dz]
        if np.any(p >= dims):
          continue
        v += np.prod(1 - np.abs(p - cc)) * grid[int(p[0]), int(p[1]), int(p[2])]
  return v


def _slow_zero_crossing(x1, y1, x2, y2, x3, y3):
  v = (x2 - x1) / np.linalg.norm(x2 - x1)
  t2 = ((x2 - x1)[v != 0] / v[v != 0])[0]
  t3 = ((x3 - x1)[v != 0] / v[v != 0])[0]
  X = np.array([[0.0, 0.0, 1.0], [t2**2, t2, 1.0], [t3**2, t3, 1.0]])
  w = np.linalg.solve(X, np.array([y1, y2, y3]))
  t_zc = None
  for r in np.roots(w):
    if not np.iscomplex(r) and 0 <= r.real <= 10:
      t_zc = r.real
  if abs(w[0]) < 1e-10:
    return None
  if t_zc is None:
    t_zc = -w[1] / (2 * w[0])
  if t_zc < -1 or t_zc > 1:
    return None
  return x1 + t_zc * v


def _slow_contact(grid, origin, res, start, direction, width):
  thresh = res * np.sqrt(2) / 2
  n = max(int(2 * ((1.0 / res) * width) / 2), 3)
  # dex-net rounds model-frame points to float32 before each frame transform
  f32 = lambda x: np.asarray(x, np.float32).astype(np.float64)
  line = [(f32(start + t * direction) - origin) / res for t in np.linspace(0, width / 2, n)]
  val = [_slow_value(grid, origin, res, p) for p in line]
  for i in range(n):
    if abs(val[i]) >= thresh:
      continue
    if i == 0:
      zc = _slow_zero_crossing(line[0], val[0], line[1], val[1], line[2], val[2])
      if zc is None or abs(val[1]) < abs(val[0]):
        continue
    elif i == n - 1:
      zc = _slow_zero_crossing(line[i - 2], val[i - 2], line[i - 1], val[i - 1], line[i], val[i])
      if zc is None:
        continue
    else:
      zc = _slow_zero_crossing(line[i - 1], val[i - 1], line[i], val[i], line[i + 1], val[i + 1])
      if zc is None or abs(val[i + 1]) < abs(val[i]):
        continue
    break
  else:
    return None
  point = origin + res * f32(zc)
  zc = (f32(point) - origin) / res
  if abs(_slow_value(grid, origin, res, zc)) >= thresh:
    return None
  pts = []
  for dx in (-1.5, 0.0, 1.5):
    for dy in (-1.5, 0.0, 1.5):
      for dz in (-1.5, 0.0, 1.5):
        d = np.array([dx, dy, dz])
        if np.any(d != 0):
          d = 1.5 * d / np.linalg.norm(d)
        if abs(_slow_value(grid, origin, res, zc + d)) < thresh:
          pts.append(zc + d)
  A = np.array(pts) - np.mean(pts, axis=0)
  normal = np.linalg.svd(A.T)[0][:, 2]
  return point, normal


def slow_mu(sdf, center, closing, width):
  grid, origin, res = np.asarray(sdf.grid), np.asarray(sdf.origin), float(sdf.resolution)
  if width <= 0:
    return -1.0, None
  c1 = _slow_contact(grid, origin, res, center - width / 2 * closing, closing, width)
  c2 = _slow_contact(grid, origin, res, center + width / 2 * closing, -closing, width)
  if c1 is None or c2 is None:
    return -1.0, (c1, c2)
  best = -1.0
  for mu in fc.MU_LADDER:
    ok = not np.all(c1[0] == c2[0])
    for (p, n), (q, _) in ((c1, c2), (c2, c1)):
      diff = q - p
      alpha = np.arccos(abs(n @ diff) / np.linalg.norm(n) / np.linalg.norm(diff))
      ok = ok and not alpha > np.arctan(mu)
    if not ok:
      break
    best = mu
  return best, (c1, c2)


# --------------------------------------------------------------------------- tests


def test_sdf_file_round_trip_and_layout(tmp_path):
  grid = np.arange(2 * 3 * 4, dtype=np.float64).reshape(2, 3, 4) / 100 - 0.1
  sdf = fc.SDF(grid, np.array([0.1, -0.2, 0.3]), np.asarray(0.0025))
  path = tmp_path / "a.sdf"
  fc.write_sdf(path, sdf)
  lines = path.read_text().splitlines()
  assert lines[0] == "2 3 4"
  # x fastest: the 2nd value is grid[1, 0, 0], the 3rd grid[0, 1, 0]
  assert float(lines[4]) == pytest.approx(grid[1, 0, 0])
  assert float(lines[5]) == pytest.approx(grid[0, 1, 0])
  back = fc.load_sdf(path)
  np.testing.assert_allclose(back.grid, grid, atol=1e-9)
  np.testing.assert_allclose(back.origin, sdf.origin)
  assert float(back.resolution) == 0.0025
  bad = tmp_path / "bad.sdf"
  bad.write_text("2 3 4\n0 0 0\n0.01\n1\n2\n")
  with pytest.raises(ValueError, match="bad.sdf.*expected nx\\*ny\\*nz = 24"):
    fc.load_sdf(bad)


def test_lookup_is_trilinear_and_exact_on_linear_fields():
  with jax.enable_x64(True):
    X, Y, Z = _grid()
    lin = 0.3 * X - 0.2 * Y + 0.1 * Z + 0.004
    sdf = fc.SDF(lin, np.full(3, -HALF), np.asarray(RES))
    rng = np.random.default_rng(1)
    coords = rng.uniform(0, lin.shape[0] - 1, (50, 3))
    p = fc.to_model(sdf, coords)
    want = 0.3 * p[:, 0] - 0.2 * p[:, 1] + 0.1 * p[:, 2] + 0.004
    np.testing.assert_allclose(np.asarray(fc.sdf_lookup(sdf, coords)), want, atol=1e-12)


@pytest.mark.parametrize("shape", sorted(SHAPES))
def test_matches_slow_twin(shape):
  rng = np.random.default_rng({"sphere": 0, "box": 1, "cylinder": 2}[shape])
  centers, closing, widths = random_grasps(rng, 40)
  with jax.enable_x64(True):
    sdf = make_sdf(shape)
    contacts = fc.find_contacts(sdf, centers, closing, widths)
    mu = np.asarray(fc.antipodal_mu(contacts))
  agree = 0
  for k in range(len(widths)):
    want, cs = slow_mu(sdf, centers[k], closing[k], widths[k])
    agree += want == mu[k]
    if cs is not None:
      for jaw in range(2):
        assert bool(contacts.found[k, jaw]) == (cs[jaw] is not None), (k, jaw)
        if cs[jaw] is not None:
          np.testing.assert_allclose(contacts.points[k, jaw], cs[jaw][0], atol=1e-9)
          assert abs(np.dot(contacts.normals[k, jaw], cs[jaw][1])) > 1 - 1e-6
  assert agree == len(widths)
  assert np.sum(mu > 0) >= 5  # the test exercises passing grasps too


def test_mu_ladder_first_failure_stop():
  # contacts on the x axis with normals tilted by known angles
  def contacts(tilt0, tilt1):
    p = np.array([[[-0.01, 0, 0], [0.01, 0, 0]]])
    n = np.array([[[np.cos(tilt0), np.sin(tilt0), 0], [np.cos(tilt1), 0, np.sin(tilt1)]]])
    return fc.Contacts(p, n, np.array([[True, True]]))

  def mu(t0, t1):
    return float(fc.antipodal_mu(contacts(t0, t1))[0])

  assert mu(0.0, 0.0) == pytest.approx(0.2)
  assert mu(np.arctan(0.5), 0.0) == pytest.approx(0.6)  # passes 1.2..0.6, fails 0.4
  assert mu(0.0, np.arctan(1.1)) == pytest.approx(1.2)
  assert mu(np.arctan(1.3), 0.0) == -1.0
  assert mu(np.pi - np.arctan(0.5), 0.0) == pytest.approx(0.6)  # normal sign ignored
  missing = contacts(0.0, 0.0)._replace(found=np.array([[True, False]]))
  assert float(fc.antipodal_mu(missing)[0]) == -1.0
  same = fc.Contacts(np.zeros((1, 2, 3)), np.ones((1, 2, 3)), np.ones((1, 2), bool))
  assert float(fc.antipodal_mu(same)[0]) == -1.0


def _tie_contacts(rng, n):
  """Contacts whose angle to the jaw line lies within a few ulps of a cone of the ladder."""
  m = rng.choice(fc.MU_LADDER, n)
  theta = np.arctan(m) + rng.integers(-8, 9, n) * 2.0 ** -53
  p0 = rng.uniform(-0.05, 0.05, (n, 3))
  length = rng.uniform(0.01, 0.1, n)
  p1 = p0 + length[:, None] * np.array([0.0, 1.0, 0.0])
  tilt = np.stack([np.sin(theta), np.cos(theta), np.zeros(n)], -1).astype(np.float32)
  straight = np.tile(np.array([0.0, 1.0, 0.0], np.float32), (n, 1))
  normals = np.stack([tilt, straight], 1).astype(np.float64)
  return fc.Contacts(np.stack([p0, p1], 1), normals, np.ones((n, 2), bool))


def test_cone_ties_are_decided_with_the_c_librarys_acos():
  """At a tie the verdict hangs on acos's last bit; settle_cone_ties gives what dex-net
  computes with the C library's acos (its per-grasp transcription, dexnet_mu), and XLA's
  acos alone differs from it on some of these grasps, so the settling is needed."""
  contacts = _tie_contacts(np.random.default_rng(5), 4000)
  with jax.enable_x64(True):
    fast = np.asarray(fc.antipodal_mu(contacts))
  settled = fc.settle_cone_ties(contacts, fast)
  slow = np.array([fc.dexnet_mu(p, n) for p, n in zip(contacts.points, contacts.normals)])
  np.testing.assert_array_equal(settled, slow)
  assert np.sum(fast != slow) > 0  # the ties XLA's acos decides otherwise
  # grasps far from every cone keep their score, whatever it is
  far = contacts._replace(normals=np.tile(np.array([[0.3, 1.0, 0.0], [0.0, 1.0, 0.0]]), (4, 1, 1)),
                          points=contacts.points[:4], found=contacts.found[:4])
  np.testing.assert_array_equal(fc.settle_cone_ties(far, np.full(4, 7.0)), np.full(4, 7.0))


def test_a_box_edge_contact_at_45_degrees_is_a_tie_at_mu_one():
  """The grasp the randomised agreement check found (a box's two edges, normals at 45
  degrees to the jaw line): the angle is pi/4 plus one ulp with the C library's acos (fails
  at mu = 1.0: score 1.2), exactly pi/4 with SVML's, which graspnetAPI's pinned numpy uses on
  AVX-512 CPUs (passes: 1.0)."""
  h = float.fromhex
  points = [[h("0x1.0a69fd8adab9fp-6"), h("0x1.3d545c958232dp-5"), h("0x1.74a7a1732cc88p-7")],
            [h("0x1.0a69fd8adab9fp-6"), h("-0x1.3c886eae134e3p-5"), h("0x1.74a7a1732cc88p-7")]]
  normals = [[h("0x1.6a09e6p-1"), h("0x1.6a09e6p-1"), 0.0],
             [h("0x1.6a09e6p-1"), -h("0x1.6a09e6p-1"), 0.0]]
  assert fc.dexnet_mu(points, normals) == 1.2
  c = fc.Contacts(np.array([points]), np.array([normals]), np.ones((1, 2), bool))
  assert fc.settle_cone_ties(c, np.array([1.0]))[0] == 1.2
  assert h("0x1.921fb54442d18p-1") <= np.arctan(1.0)  # SVML's acos there: inside the cone


def test_jit_with_static_max_samples():
  rng = np.random.default_rng(3)
  centers, closing, widths = random_grasps(rng, 8)
  sdf = jax.tree.map(lambda a: np.asarray(a, np.float32), make_sdf("sphere"))
  n = fc.num_line_samples(widths, RES)
  f = jax.jit(lambda s, c, a, w, k: fc.antipodal_mu(fc.find_contacts(s, c, a, w, k, 64)))
  got = np.asarray(f(sdf, centers, closing, widths, n))
  want = np.asarray(fc.force_closure_mu(sdf, centers, closing, widths))
  np.testing.assert_array_equal(got, want)
  # a zero-padded grid with its true dims gives the same answers
  padded = fc.pad_sdf(sdf, multiple=64)
  assert padded.grid.shape == (64, 64, 64)
  np.testing.assert_array_equal(np.asarray(f(padded, centers, closing, widths, n)), want)
  assert np.sum(want > 0) >= 1
  assert n.max() <= 64


ORACLE_FC = r"""
import numpy as np, os
from graspnetAPI.utils.eval_utils import load_dexnet_model, get_grasp_score
from graspnetAPI.utils.config import get_config
from graspnetAPI.utils.dexnet.grasping.grasp import ParallelJawPtGrasp3D
from graspnetAPI.utils.dexnet.grasping.grasp_quality_config import GraspQualityConfigFactory
np.random.seed(0)
obj = load_dexnet_model(inputs['model'])
config = get_config()
fc_list = np.array([1.2, 1.0, 0.8, 0.6, 0.4, 0.2])
qc = {}
for v in fc_list:
    v = round(v, 2)
    config['metrics']['force_closure']['friction_coef'] = v
    qc[v] = GraspQualityConfigFactory.create_config(config['metrics']['force_closure'])
mus, found, pts, nrm = [], [], [], []
for c, a, w in zip(inputs['centers'], inputs['closing'], inputs['widths']):
    g = ParallelJawPtGrasp3D(ParallelJawPtGrasp3D.configuration_from_params(c, a, w, 0.0), 0.02)
    ok, cs = g.close_fingers(obj, check_approach=False)
    f, p, n = [], [], []
    for ct in (cs or [None, None]):
        good = ct is not None and ct.normal is not None
        f.append(good)
        p.append(ct.point if good else np.zeros(3))
        n.append(ct.normal if good else np.zeros(3))
    found.append(f); pts.append(p); nrm.append(n)
    mus.append(get_grasp_score(g, obj, fc_list, qc))
outputs = dict(mu=np.array(mus), found=np.array(found), points=np.array(pts), normals=np.array(nrm))
"""

TETRA_OBJ = "v 0 0 0\nv 0.01 0 0\nv 0 0.01 0\nv 0 0 0.01\nf 1 3 2\nf 1 2 4\nf 1 4 3\nf 2 3 4\n"


def _dexnet_agreement(oracle, tmp_path, n):
  """Agreement with dex-net's own code on ``n`` random grasps around each shape."""
  rates = {}
  for k, shape in enumerate(sorted(SHAPES)):
    rng = np.random.default_rng(10 + k + n)
    centers, closing, widths = random_grasps(rng, n)
    widths = np.maximum(widths, 0.005)
    sdf = make_sdf(shape)
    fc.write_sdf(tmp_path / f"{shape}.sdf", sdf)
    (tmp_path / f"{shape}.obj").write_text(TETRA_OBJ)
    out = oracle.run(ORACLE_FC, model=str(tmp_path / shape), centers=centers, closing=closing,
                     widths=widths)
    with jax.enable_x64(True):
      sdf = fc.load_sdf(tmp_path / f"{shape}.sdf")
      contacts = fc.find_contacts(sdf, centers, closing, widths)
      mu = np.asarray(fc.antipodal_mu(contacts))
    found_agree = np.mean(np.asarray(contacts.found) == out["found"])
    both = np.asarray(contacts.found) & out["found"]
    dist = np.linalg.norm(np.asarray(contacts.points) - out["points"], axis=-1)[both]
    cosn = np.abs(np.sum(np.asarray(contacts.normals) * out["normals"], -1))[both]
    rates[shape] = float(np.mean(mu == out["mu"]))
    print(f"{shape}: mu agreement {rates[shape]:.3f} ({np.sum(mu > 0)} force-closure grasps), "
          f"found agreement {found_agree:.3f}, max contact distance {dist.max():.2e} m, "
          f"min |cos| normals {cosn.min():.6f}")
    assert found_agree >= 0.98
    assert np.quantile(dist, 0.99) < 1e-6
    assert np.quantile(cosn, 0.01) > 0.9999
    assert np.sum(out["mu"] > 0) >= max(1, n // 12)
  assert min(rates.values()) >= 0.98, rates


@pytest.mark.oracle
def test_matches_dexnet(oracle, tmp_path):
  _dexnet_agreement(oracle, tmp_path, 12)


@pytest.mark.oracle
@pytest.mark.slow
def test_matches_dexnet_many(oracle, tmp_path):
  _dexnet_agreement(oracle, tmp_path, 300)


# ------------------------------------------------------------------------ collision


def _slow_collision(points, R, t, w, d):
  height, fw, base = 0.02, 0.01, 0.02
  coll, inner = False, 0
  for p in points:
    x, y, z = R.T @ (p - t)
    if not (-height / 2 < z < height / 2):
      continue
    in_x = -base < x < d
    left = in_x and -w / 2 - fw < y < -w / 2
    right = in_x and w / 2 < y < w / 2 + fw
    palm = -base - fw < x < -base and -w / 2 - fw < y < w / 2 + fw
    coll = coll or left or right or palm
    inner += in_x and -w / 2 <= y <= w / 2
  return coll, inner < 10


def test_collision_matches_point_by_point_boxes():
  rng = np.random.default_rng(5)
  points = rng.normal(size=(800, 3))
  points = 0.025 * points / np.linalg.norm(points, axis=-1, keepdims=True)  # a ball's surface
  n = 70
  q = rng.normal(size=(n, 3, 3))
  R = np.linalg.qr(q)[0]
  R = R * np.sign(np.linalg.det(R))[:, None, None]
  t = rng.uniform(-0.05, 0.05, (n, 3))
  w = rng.uniform(0.0, 0.1, n)
  d = rng.choice([0.01, 0.02, 0.03, 0.04], n)
  collision, empty = col.gripper_collision(points, R, t, w, d, chunk=16)
  want = np.array([_slow_collision(points, R[k], t[k], w[k], d[k]) for k in range(n)])
  np.testing.assert_array_equal(np.asarray(collision), want[:, 0])
  np.testing.assert_array_equal(np.asarray(empty), want[:, 1])
  assert 0 < want[:, 0].sum() < n and 0 < want[:, 1].sum() < n
  # a per-grasp point mask drops points for that grasp only
  mask = np.ones((n, len(points)), bool)
  mask[0] = False
  c2, e2 = col.gripper_collision(points, R, t, w, d, point_mask=mask, chunk=16)
  assert not c2[0] and e2[0]
  np.testing.assert_array_equal(np.asarray(c2[1:]), want[1:, 0])


def test_collision_bounds_are_strict_and_inner_is_closed():
  # points exactly on the finger's inner face y = w/2 count as inner, not collision
  w, d = 0.04, 0.02
  ys = np.full(12, w / 2)
  pts = np.stack([np.linspace(-0.015, 0.015, 12), ys, np.zeros(12)], -1)
  c, e = col.gripper_collision(pts, np.eye(3)[None], np.zeros((1, 3)), np.array([w]),
                               np.array([d]))
  assert not bool(c[0]) and not bool(e[0])
  # one point just inside the left finger collides
  pts2 = np.array([[0.0, -w / 2 - 0.005, 0.0]])
  c, e = col.gripper_collision(pts2, np.eye(3)[None], np.zeros((1, 3)), np.array([w]),
                               np.array([d]))
  assert bool(c[0]) and bool(e[0])
