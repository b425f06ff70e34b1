"""The simulated parallel-jaw gripper: the metric's boxes, free-floating, force-limited fingers.

Its geoms are exactly the boxes of :mod:`graspjax.gripper` (graspnetAPI's collision
model) for the grasp being executed: in the gripper frame (columns of ``R``: approach
``x``, closing ``y``, height ``z``; origin at the grasp point ``t``), with grasp width
``w`` and depth ``d``,

* fingers: ``-b < x < d``, ``w/2 < |y| < w/2 + f``, ``|z| < h/2``;
* palm: ``-(b + f) < x < -b``, ``|y| < w/2 + f``, ``|z| < h/2``;

``h = HEIGHT``, ``f = FINGER_WIDTH``, ``b = DEPTH_BASE``. The finger length and the palm
width depend on the grasp, so :func:`place` rewrites the geoms' sizes and positions
before each attempt, with every bound collision detection reads (the geom's bounding
sphere and box and its body's bounding-volume node; a stale node silently drops
contacts with multi-geom objects such as a mug's pieces).

Kinematics: ``gripper_lift`` (world-aligned, at ``t``) slides along world ``z`` (lift
servo); its child ``gripper_hand`` has orientation ``R`` and holds the palm; the two
finger bodies slide toward each other along the closing axis (joint value = distance
moved in from the open pose, ``0 <= q <= w/2``), coupled by an equality constraint
(a parallel mechanism) and each driven by a position servo whose force is limited to
``SimConfig.grip_force``: commanded to close past contact, each finger presses with
exactly that force. The joint limits are stiff (``solreflimit`` 4 ms), so fingers that
close on nothing stop where they meet. Every gripper body has gravity compensation, so
the hand stays where
its servo holds it, like an arm-mounted gripper.
"""

from __future__ import annotations

import dataclasses

import mujoco
import numpy as np

from graspjax.gripper import DEPTH_BASE, FINGER_WIDTH, HEIGHT


def matrix_to_quat(R) -> np.ndarray:
  """Rotation matrix ``(3, 3)`` -> unit quaternion ``(w, x, y, z)`` (w >= 0)."""
  q = np.zeros(4)
  mujoco.mju_mat2Quat(q, np.asarray(R, np.float64).reshape(9))
  return q / np.linalg.norm(q)

LIFT_KP = 20000.0  # N/m, lift servo stiffness
LIFT_DAMPING = 400.0  # N s/m, lift joint damping
FINGER_KP = 2000.0  # N/m, finger servo stiffness (saturates at the force limit)
FINGER_DAMPING = 100.0  # N s/m: closing speed ~ grip_force / FINGER_DAMPING
FINGER_MASS = 0.05  # kg
HAND_MASS = 0.5  # kg
PARK_HEIGHT = 5.0  # m: where the gripper waits (far above everything)
OPEN_WIDTH = 0.1  # m: the widest opening (the metric clips widths here), the open approach's


def gripper_xml(cfg) -> str:
  """MJCF bodies of the gripper (placed by :func:`place`; parked far above the table)."""
  inertia = "1e-4 1e-4 1e-4"
  return f"""
    <body name="gripper_lift" pos="0 0 {PARK_HEIGHT}" gravcomp="1">
      <joint name="gripper_lift" type="slide" axis="0 0 1" damping="{LIFT_DAMPING}"/>
      <inertial pos="0 0 0" mass="{HAND_MASS}" diaginertia="{inertia}"/>
      <body name="gripper_hand" gravcomp="1">
        <inertial pos="0 0 0" mass="{HAND_MASS}" diaginertia="{inertia}"/>
        <geom name="gripper_palm" type="box" size="{FINGER_WIDTH / 2} 0.06 {HEIGHT / 2}"
              pos="{-(DEPTH_BASE + FINGER_WIDTH / 2)} 0 0"/>
        <body name="gripper_left" gravcomp="1">
          <joint name="gripper_left" type="slide" axis="0 1 0" range="0 0.05"
                 damping="{FINGER_DAMPING}" solreflimit="0.004 1"/>
          <inertial pos="0 0 0" mass="{FINGER_MASS}" diaginertia="{inertia}"/>
          <geom name="gripper_left" type="box" size="0.02 {FINGER_WIDTH / 2} {HEIGHT / 2}"
                pos="0 -0.055 0"/>
        </body>
        <body name="gripper_right" gravcomp="1">
          <joint name="gripper_right" type="slide" axis="0 -1 0" range="0 0.05"
                 damping="{FINGER_DAMPING}" solreflimit="0.004 1"/>
          <inertial pos="0 0 0" mass="{FINGER_MASS}" diaginertia="{inertia}"/>
          <geom name="gripper_right" type="box" size="0.02 {FINGER_WIDTH / 2} {HEIGHT / 2}"
                pos="0 0.055 0"/>
        </body>
      </body>
    </body>"""


def gripper_extras_xml(cfg) -> str:
  """MJCF contact exclusions, finger coupling and actuators of the gripper."""
  force = float(cfg.grip_force)
  return f"""
  <contact><exclude body1="gripper_left" body2="gripper_right"/></contact>
  <equality><joint joint1="gripper_left" joint2="gripper_right" solref="0.004 1"/></equality>
  <actuator>
    <position name="gripper_lift" joint="gripper_lift" kp="{LIFT_KP}" ctrlrange="-10 10"/>
    <position name="gripper_left" joint="gripper_left" kp="{FINGER_KP}" ctrlrange="-1 1"
              forcerange="{-force} {force}"/>
    <position name="gripper_right" joint="gripper_right" kp="{FINGER_KP}" ctrlrange="-1 1"
              forcerange="{-force} {force}"/>
  </actuator>"""


@dataclasses.dataclass(frozen=True)
class GripperIds:
  """MuJoCo ids of the gripper's parts."""

  lift_body: int
  hand_body: int
  finger_bodies: tuple  # (left, right)
  palm_geom: int
  finger_geoms: tuple  # (left, right)
  lift_joint: int
  finger_joints: tuple
  lift_qpos: int
  finger_qpos: tuple
  lift_actuator: int
  finger_actuators: tuple

  @property
  def geoms(self) -> tuple:
    return (self.palm_geom, *self.finger_geoms)

  @classmethod
  def find(cls, model) -> "GripperIds":
    def idx(kind, name):
      i = mujoco.mj_name2id(model, kind, name)
      if i < 0:
        raise ValueError(f"gripper part {name!r} missing from the model")
      return int(i)

    B, G, J, A = (mujoco.mjtObj.mjOBJ_BODY, mujoco.mjtObj.mjOBJ_GEOM, mujoco.mjtObj.mjOBJ_JOINT,
                  mujoco.mjtObj.mjOBJ_ACTUATOR)
    joints = (idx(J, "gripper_left"), idx(J, "gripper_right"))
    lift = idx(J, "gripper_lift")
    return cls(
      lift_body=idx(B, "gripper_lift"), hand_body=idx(B, "gripper_hand"),
      finger_bodies=(idx(B, "gripper_left"), idx(B, "gripper_right")),
      palm_geom=idx(G, "gripper_palm"),
      finger_geoms=(idx(G, "gripper_left"), idx(G, "gripper_right")),
      lift_joint=lift, finger_joints=joints,
      lift_qpos=int(model.jnt_qposadr[lift]),
      finger_qpos=tuple(int(model.jnt_qposadr[j]) for j in joints),
      lift_actuator=idx(A, "gripper_lift"),
      finger_actuators=(idx(A, "gripper_left"), idx(A, "gripper_right")),
    )


def _set_box(model, geom: int, pos, half) -> None:
  """Resize and move an axis-aligned box geom, with everything collision detection reads
  about it: its bounding sphere and box, and its body's bounding-volume node (the body
  holds only this geom, so that node is the geom's box in the body frame)."""
  body = int(model.geom_bodyid[geom])
  if model.body_geomnum[body] != 1 or model.body_bvhnum[body] != 1:
    raise ValueError(f"gripper body {body} must hold exactly one geom to be resized")
  model.geom_sameframe[geom] = 0  # else MuJoCo may place the geom at its body's frame
  model.geom_pos[geom] = pos
  model.geom_size[geom] = half
  model.geom_rbound[geom] = float(np.linalg.norm(half))
  model.geom_aabb[geom] = [0.0, 0.0, 0.0, *half]
  model.bvh_aabb[model.body_bvhadr[body]] = [*pos, *half]


def opening(model, data, ids: GripperIds) -> float:
  """Distance between the fingers' inner faces now, m: the placed width minus how far
  each finger has moved in (joint values)."""
  placed = float(model.jnt_range[ids.finger_joints[0]][1]) * 2
  q = sum(float(data.qpos[a]) for a in ids.finger_qpos)
  return placed - q


def place(model, ids: GripperIds, rotation, translation, width: float, depth: float) -> None:
  """Shape the gripper for a grasp and put it there (model parameters; reset data after).

  ``width`` is the opening the hand is placed with (the fingers then close from it): the
  grasp's width for ``SimConfig.approach = 'grasp_width'``, :data:`OPEN_WIDTH` for
  ``'open'``.

  Args:
    model: the scene's ``mujoco.MjModel`` (modified in place).
    ids: :class:`GripperIds`.
    rotation: ``(3, 3)`` gripper -> world rotation (columns approach, closing, height).
    translation: ``(3,)`` grasp point ``t`` in the world frame, m.
    width: opening ``w`` (distance between the fingers' inner faces), m.
    depth: ``d`` (fingertips at ``t + d * approach``), m.
  """

  w, d = float(width), float(depth)
  b, f, h = DEPTH_BASE, FINGER_WIDTH, HEIGHT
  model.body_pos[ids.lift_body] = translation
  model.body_quat[ids.hand_body] = matrix_to_quat(rotation)
  _set_box(model, ids.palm_geom, (-(b + f / 2), 0.0, 0.0), (f / 2, w / 2 + f, h / 2))
  for sign, geom, joint in ((-1.0, ids.finger_geoms[0], ids.finger_joints[0]),
                            (1.0, ids.finger_geoms[1], ids.finger_joints[1])):
    _set_box(model, geom, ((d - b) / 2, sign * (w / 2 + f / 2), 0.0), ((d + b) / 2, f / 2, h / 2))
    model.jnt_range[joint] = (0.0, max(w / 2, 1e-6))
