"""One simulated grasp attempt: approach, close, lift, hold.

Per attempt the scene starts afresh (``mj_resetData``: the objects at their annotated
poses, at rest) and the gripper is shaped and placed for the grasp
(:func:`graspjax.sim.gripper.place`): its finger length is the grasp's depth, and its
opening depends on ``SimConfig.approach``:

* ``'open'`` (default): the fingers stand at the full opening
  :data:`graspjax.sim.gripper.OPEN_WIDTH` (0.1 m) on the way in and at the grasp pose, and
  close from there, as a parallel-jaw gripper executes a grasp; the grasp's own width
  only matters through where the fingers meet the object.
* ``'grasp_width'``: the fingers already stand at the grasp's width (the metric's boxes),
  and close from there.

Then:

1. **Approach** (kinematic): the placed hand is swept from ``standoff`` behind the grasp
   along its approach axis to the grasp pose in steps of ``approach_step``; at each
   step MuJoCo's collision detection runs with the objects where they are. Any contact
   of the palm or a finger with an object or the table fails the attempt: at the grasp
   pose itself the reason is ``collision`` (with ``'grasp_width'``, what the metric calls
   a collision), before it ``approach``. The hand moves in free space only, so sweeping
   it kinematically is the same as a stiff arm that stops at the first touch.
2. **Close** (dynamics from here on): the finger servos close for ``close_time``;
   each finger presses with at most ``grip_force``. If no object touches both fingers
   the attempt is ``empty``. The opening the fingers reach is ``Outcome.width``.
3. **Lift**: the hand rises ``lift_height`` in ``lift_time`` (smooth step). If the
   gripped object has not risen ``success_height`` by the end: ``slipped``.
4. **Hold** for ``hold_time``: success (``ok``) when the object is still at least
   ``success_height`` above where it started and touches both fingers; else
   ``dropped``.

Everything is deterministic: MuJoCo's CPU pipeline is, and nothing here is random.
"""

from __future__ import annotations

import dataclasses

import mujoco
import numpy as np

from graspjax.sim import gripper as gripper_lib

REASONS = ("ok", "collision", "approach", "empty", "slipped", "dropped", "skipped")
"""Outcomes of an attempt; ``skipped`` marks dump rows not attempted (``--top-k``)."""


@dataclasses.dataclass(frozen=True)
class Outcome:
  """Result of one attempt.

  Attributes:
    success: the object was lifted and held.
    reason: one of :data:`REASONS`.
    object: index (scene order) of the object gripped between both fingers, -1 if none.
    rise: how far that object rose by the end, m (0 when none).
    width: the fingers' opening when they had closed (before the lift), m; ``nan`` when
      the attempt ended before closing (``collision`` / ``approach``).
  """

  success: bool
  reason: str
  object: int = -1
  rise: float = 0.0
  width: float = float("nan")


def _gripper_contacts(scene) -> tuple[bool, set, set]:
  """After ``mj_collision``: (any gripper contact with a non-gripper geom, objects
  touching the left finger, objects touching the right finger)."""
  d, ids = scene.data, scene.gripper
  grip = set(ids.geoms)
  left, right = set(), set()
  hit = False
  n = d.ncon
  if n == 0:
    return False, left, right
  g1 = np.asarray(d.contact.geom1[:n])
  g2 = np.asarray(d.contact.geom2[:n])
  for a, b in zip(g1.tolist(), g2.tolist()):
    ga, gb = a in grip, b in grip
    if ga == gb:
      continue
    mine, other = (a, b) if ga else (b, a)
    hit = True
    o = int(scene.geom_object[other])
    if o >= 0:
      if mine == ids.finger_geoms[0]:
        left.add(o)
      elif mine == ids.finger_geoms[1]:
        right.add(o)
  return hit, left, right


def _smoothstep(s):
  s = min(max(s, 0.0), 1.0)
  return s * s * (3 - 2 * s)


def approach_clear(scene, rotation, translation) -> str:
  """Sweep the placed, open gripper in from the standoff; ``''`` when clear, else the
  failure reason (``'collision'`` at the grasp pose, ``'approach'`` on the way)."""
  m, d, cfg, ids = scene.model, scene.data, scene.cfg, scene.gripper
  approach = np.asarray(rotation, np.float64)[:, 0]
  t = np.asarray(translation, np.float64)
  steps = max(1, int(np.ceil(cfg.standoff / cfg.approach_step)))
  try:
    for k in [0, *range(steps, 0, -1)]:  # the grasp pose first, then inward from the standoff
      m.body_pos[ids.lift_body] = t - approach * (cfg.standoff * k / steps)
      mujoco.mj_kinematics(m, d)
      mujoco.mj_collision(m, d)
      if _gripper_contacts(scene)[0]:
        return "collision" if k == 0 else "approach"
  finally:
    m.body_pos[ids.lift_body] = t
  return ""


def execute(scene, rotation, translation, width: float, depth: float) -> Outcome:
  """Run one attempt of a grasp given in the world (table) frame.

  Args:
    scene: :class:`graspjax.sim.scene.Scene` (its model is modified: gripper placement).
    rotation: ``(3, 3)`` gripper -> world (columns approach, closing, height).
    translation: ``(3,)`` grasp point, m.
    width: grasp width, m (clipped to ``[0, 0.1]`` like the metric); the hand's opening
      on the way in with ``scene.cfg.approach == 'grasp_width'``, unused with ``'open'``
      (the hand comes in at :data:`graspjax.sim.gripper.OPEN_WIDTH`).
    depth: grasp depth, m.

  Returns: :class:`Outcome`.
  """
  m, d, cfg, ids = scene.model, scene.data, scene.cfg, scene.gripper
  width = float(np.clip(width, 0.0, gripper_lib.OPEN_WIDTH))
  if getattr(cfg, "approach", "open") == "open":
    width = gripper_lib.OPEN_WIDTH
  gripper_lib.place(m, ids, rotation, translation, width, depth)
  mujoco.mj_resetData(m, d)
  reason = approach_clear(scene, rotation, translation)
  if reason:
    return Outcome(False, reason)
  mujoco.mj_resetData(m, d)
  mujoco.mj_forward(m, d)
  z0 = scene.object_heights()
  dt = m.opt.timestep
  # 2. close
  d.ctrl[ids.lift_actuator] = 0.0
  for a in ids.finger_actuators:
    d.ctrl[a] = width / 2 + 0.05  # past the joint limit: the force limit decides
  for _ in range(int(round(cfg.close_time / dt))):
    mujoco.mj_step(m, d)
  _, left, right = _gripper_contacts(scene)
  held = sorted(left & right)
  closed = gripper_lib.opening(m, d, ids)
  if not held:
    return Outcome(False, "empty", width=closed)
  # 3. lift
  n_lift = int(round(cfg.lift_time / dt))
  for i in range(1, n_lift + 1):
    d.ctrl[ids.lift_actuator] = cfg.lift_height * _smoothstep(i / n_lift)
    mujoco.mj_step(m, d)

  def gripped_rise():
    _, left, right = _gripper_contacts(scene)
    both = sorted(left & right)
    rise = scene.object_heights() - z0
    if not both:
      return -1, float(rise[held].max())
    o = max(both, key=lambda i: rise[i])
    return o, float(rise[o])

  o, rise = gripped_rise()
  if rise < cfg.success_height:
    return Outcome(False, "slipped", o, rise, closed)
  # 4. hold
  for _ in range(int(round(cfg.hold_time / dt))):
    mujoco.mj_step(m, d)
  o, rise = gripped_rise()
  if o < 0 or rise < cfg.success_height:
    return Outcome(False, "dropped", o, rise, closed)
  return Outcome(True, "ok", o, rise, closed)


def grasp_to_world(rows, camera_to_world) -> tuple[np.ndarray, np.ndarray]:
  """Camera-frame grasp rows ``(N, 17)`` -> world ``(rotations (N, 3, 3), translations
  (N, 3))`` float64 with ``camera_to_world (4, 4)``."""
  rows = np.asarray(rows, np.float64).reshape(-1, 17)
  T = np.asarray(camera_to_world, np.float64)
  R = T[:3, :3] @ rows[:, 4:13].reshape(-1, 3, 3)
  t = rows[:, 13:16] @ T[:3, :3].T + T[:3, 3]
  return R, t
