"""Simulated grasp attempts on a box (graspjax.sim.attempt): success, the failure modes,
determinism, and the physics that decides them (friction, grip force)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

pytest.importorskip("mujoco")

from graspjax.sim import attempt as attempt_lib  # noqa: E402
from graspjax.sim import run as run_lib  # noqa: E402
from graspjax.sim import scene as scene_lib  # noqa: E402
from graspjax.sim import shapes  # noqa: E402

BOX = np.array([0.04, 0.08, 0.10])  # m: narrow along x, wide along y, tall along z

# top-down grasp: approach -z, closing along x (the box's narrow side), height along y
TOP_NARROW = np.stack([[0, 0, -1], [1, 0, 0], [0, -1, 0]], 1).astype(float)
# top-down grasp closing along y (the wide side)
TOP_WIDE = np.stack([[0, 0, -1], [0, 1, 0], [1, 0, 0]], 1).astype(float)


def box_info(size, density):
  size = np.asarray(size, float)
  mass = density * float(np.prod(size))
  inertia = np.diag(mass / 12 * np.array([size[1] ** 2 + size[2] ** 2, size[0] ** 2 + size[2] ** 2,
                                          size[0] ** 2 + size[1] ** 2]))
  return scene_lib.ObjectModelInfo([shapes.Piece("box", size=tuple(size / 2))], mass,
                                   np.zeros(3), inertia)


def box_scene(cfg=scene_lib.SimConfig(), extra=()):
  """A box standing on the table at the origin (plus ``extra`` (size, position) boxes)."""
  infos, poses = [box_info(BOX, cfg.density)], []
  pose = np.eye(4)
  pose[2, 3] = BOX[2] / 2
  poses.append(pose)
  for size, pos in extra:
    infos.append(box_info(size, cfg.density))
    p = np.eye(4)
    p[:3, 3] = pos
    poses.append(p)
  return scene_lib.Scene(infos, poses, cfg)


TOP = np.array([0.0, 0.0, BOX[2] - 0.01])  # grasp point 1 cm below the top face


@pytest.fixture(scope="module")
def scene():
  return box_scene()


def test_box_grasped_across_its_narrow_side_is_lifted_and_held(scene):
  out = attempt_lib.execute(scene, TOP_NARROW, TOP, width=0.06, depth=0.03)
  assert out.success and out.reason == "ok"
  assert out.object == 0
  # the servo lifts 0.15 m; the box follows to within a few mm of slip
  assert 0.13 < out.rise < 0.16


def test_grasp_in_mid_air_fails_empty(scene):
  out = attempt_lib.execute(scene, TOP_NARROW, TOP + [0.3, 0.0, 0.0], width=0.06, depth=0.03)
  assert not out.success and out.reason == "empty" and out.object == -1


GRASP_WIDTH = scene_lib.SimConfig(approach="grasp_width")


def test_grasp_through_the_object_fails_as_a_collision_at_the_grasp_width():
  # the fingers 3 cm apart would stand inside the 4 cm box
  out = attempt_lib.execute(box_scene(GRASP_WIDTH), TOP_NARROW, TOP, width=0.03, depth=0.03)
  assert not out.success and out.reason == "collision"
  assert np.isnan(out.width)  # it never closed


def test_open_hand_grasps_what_the_grasp_width_would_collide_with(scene):
  """The same too-narrow grasp with the hand coming in open (the default): the fingers
  pass outside the box, close on it and stop at its width (4 cm), whatever the grasp's."""
  assert scene.cfg.approach == "open"
  for width in (0.03, 0.06):
    out = attempt_lib.execute(scene, TOP_NARROW, TOP, width=width, depth=0.03)
    assert out.success and out.reason == "ok", (width, out)
    assert out.width == pytest.approx(BOX[0], abs=3e-3), (width, out)


def test_open_hand_collides_with_a_neighbour_the_grasp_width_clears():
  """A second box 2.5 cm beside the first along the closing axis: the fingers at the grasp
  width (6 cm, reaching 4 cm from the centre) clear it and lift the first box, ending at
  its width; the open hand (fingers 5-6 cm from the centre) stands inside the neighbour."""
  neighbour = ((0.04, 0.08, 0.10), (BOX[0] / 2 + 0.025 + 0.02, 0.0, 0.05))
  outcomes = {}
  for mode in ("grasp_width", "open"):
    sc = box_scene(scene_lib.SimConfig(approach=mode), extra=[neighbour])
    outcomes[mode] = attempt_lib.execute(sc, TOP_NARROW, TOP, width=0.06, depth=0.03)
  assert outcomes["grasp_width"].success and outcomes["grasp_width"].object == 0, outcomes
  assert outcomes["grasp_width"].width == pytest.approx(BOX[0], abs=3e-3)
  assert outcomes["open"].reason == "collision", outcomes


def test_unknown_approach_mode_is_refused():
  with pytest.raises(ValueError, match="SimConfig.approach: expected open | grasp_width"):
    scene_lib.SimConfig(approach="closed")


def test_grasp_wider_than_the_gripper_fails():
  # the wide side (8 cm) + 2 cm fingers: opening clipped at 10 cm closes fine; a 12 cm
  # box cannot be spanned: the fingers at 10 cm stand inside it
  wide = box_scene(extra=[((0.04, 0.12, 0.05), (0.3, 0.0, 0.025))])
  ok = attempt_lib.execute(wide, TOP_WIDE, TOP, width=0.1, depth=0.03)
  bad = attempt_lib.execute(wide, TOP_WIDE, [0.3, 0.0, 0.04], width=0.2, depth=0.03)
  assert ok.success
  assert not bad.success and bad.reason == "collision"


def test_hand_blocked_on_the_way_in_fails_as_approach():
  # a plate 5 cm above the box's top blocks the approach but not the grasp pose
  blocked = box_scene(extra=[((0.2, 0.2, 0.01), (0.0, 0.0, BOX[2] + 0.05))])
  out = attempt_lib.execute(blocked, TOP_NARROW, TOP, width=0.06, depth=0.03)
  assert out.reason == "approach"
  # the same grasp with a shorter standoff starts below the plate and succeeds
  short = dataclasses.replace(blocked.cfg, standoff=0.02)
  blocked.cfg = short
  assert attempt_lib.execute(blocked, TOP_NARROW, TOP, width=0.06, depth=0.03).success


def test_grasp_into_the_table_fails_as_a_collision(scene):
  # a side grasp whose fingers (height axis vertical, 2 cm) reach below the table top
  side = np.stack([[1, 0, 0], [0, 1, 0], [0, 0, 1]], 1).astype(float)
  out = attempt_lib.execute(scene, side, [-0.02, 0.0, 0.005], width=0.09, depth=0.03)
  assert out.reason == "collision"


@pytest.mark.parametrize("mode, expected", [
  ("grasp_width", ["ok", "empty", "collision", "ok"]),
  ("open", ["ok", "empty", "ok", "ok"]),  # the open hand passes outside the box
])
def test_same_inputs_same_outcomes(mode, expected):
  scene = box_scene(scene_lib.SimConfig(approach=mode))
  rows = []
  for t, w in ((TOP, 0.06), (TOP + [0.3, 0, 0], 0.06), (TOP, 0.03), (TOP + [0.004, 0.01, 0], 0.07)):
    r = np.zeros(17)
    r[0], r[1], r[2], r[3] = 1.0, w, 0.02, 0.03
    r[4:13] = TOP_NARROW.reshape(9)
    r[13:16] = t
    rows.append(r)
  rows = np.stack(rows)
  a = run_lib.simulate_rows(scene, np.eye(4), rows)
  b = run_lib.simulate_rows(scene, np.eye(4), rows[::-1])  # other order, same outcomes
  c = run_lib.simulate_rows(box_scene(scene.cfg), np.eye(4), rows)  # a freshly compiled scene
  for x in (b, c):
    y = x if x is c else run_lib.FrameResult(*(f[::-1] for f in dataclasses.astuple(x)))
    np.testing.assert_array_equal(a.success, y.success)
    np.testing.assert_array_equal(a.reason, y.reason)
    np.testing.assert_array_equal(a.rise, y.rise)  # bitwise: deterministic
  assert a.reason.tolist() == expected


def test_friction_and_grip_force_decide_whether_a_heavy_box_is_held():
  # a 2 kg box (density 6250) held by 2 x 20 N: holds at mu 0.8 (capacity 32 N > 19.6 N),
  # slips at mu 0.2 (8 N)
  heavy = dict(density=6250.0, grip_force=20.0)
  high = box_scene(scene_lib.SimConfig(friction=0.8, **heavy))
  low = box_scene(scene_lib.SimConfig(friction=0.2, **heavy))
  assert attempt_lib.execute(high, TOP_NARROW, TOP, width=0.06, depth=0.03).success
  out = attempt_lib.execute(low, TOP_NARROW, TOP, width=0.06, depth=0.03)
  assert not out.success and out.reason in ("slipped", "dropped")


def test_grasp_to_world_moves_rows_with_the_camera_pose():
  rng = np.random.default_rng(0)
  q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
  q *= np.sign(np.linalg.det(q))
  T = np.eye(4)
  T[:3, :3], T[:3, 3] = q, [0.1, -0.2, 0.5]
  row = np.zeros(17)
  row[4:13] = TOP_NARROW.reshape(9)
  row[13:16] = [0.01, 0.02, 0.3]
  R, t = attempt_lib.grasp_to_world(row[None], T)
  np.testing.assert_allclose(R[0], q @ TOP_NARROW, atol=1e-12)
  np.testing.assert_allclose(t[0], q @ row[13:16] + T[:3, 3], atol=1e-12)


def test_mug_rim_grasp_needs_the_convex_decomposition():
  """One finger inside the cup, one outside, closing on the wall: works with the mug's
  pieces; the single convex hull (what MuJoCo would make of the mesh) fills the cavity,
  so the inner finger collides."""
  prm = {"radius": 0.04, "height": 0.1, "wall": 0.005, "bottom": 0.006,
         "handle_major": 0.025, "handle_minor": 0.008}
  pieces = shapes.family_pieces("mug", prm)
  hull = [shapes.Piece("mesh", vertices=shapes.hull_vertices(
    np.concatenate([p.vertices for p in pieces if p.kind == "mesh"])))]
  cfg = scene_lib.SimConfig()
  mass = 0.07
  inertia = np.diag([mass * 0.04 ** 2] * 3)
  pose = np.eye(4)
  pose[2, 3] = 0.05  # the mug's canonical frame is centred: bottom at z = 0
  rim = np.array([-0.0375, 0.0, 0.09])  # on the wall, opposite the handle (+x)
  side = np.stack([[0, 0, -1], [1, 0, 0], [0, -1, 0]], 1).astype(float)
  outcomes = {}
  for name, geom in (("pieces", pieces), ("hull", hull)):
    sc = scene_lib.Scene([scene_lib.ObjectModelInfo(geom, mass, np.zeros(3), inertia)], [pose], cfg)
    outcomes[name] = attempt_lib.execute(sc, side, rim, width=0.025, depth=0.03)
  assert outcomes["pieces"].success, outcomes
  assert outcomes["hull"].reason == "collision", outcomes
