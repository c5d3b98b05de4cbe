"""Robots the tabletop simulator can load: a :class:`RobotSpec` per shipped URDF.

Each spec names the URDF's arm joints, finger joints, tcp link and hand link, and gives a home
configuration, gripper commands, gains and where the robot base stands on the table. Joint
names and the ``tcp`` link are exactly the URDF's (the simulator never renames anything).

Frames: the robot *base frame* is the URDF root link frame (``panda_link0``, UR5e
``base_link``), the frame :mod:`actfovea_replay.kinematics` poses are expressed in. Its pose in
the simulator world is ``base_xyz_world`` + a yaw ``base_yaw_rad`` about world +z.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from importlib import resources
from types import MappingProxyType
from typing import Final

from actfovea_replay.errors import UsageError

__all__ = ["ROBOTS", "RobotSpec", "get_robot", "robot_urdf"]


@dataclass(frozen=True, slots=True, kw_only=True)
class RobotSpec:
    """How the simulator drives one URDF robot.

    Attributes:
        name: registry key (``--robot``).
        urdf_file: file name in :mod:`actfovea_replay.assets.robots`.
        arm_joints: revolute arm joints, base to tip (URDF order).
        finger_joints: (driven finger, mimic finger); the second follows the first through the
            joint equality MuJoCo makes from the URDF ``<mimic>``.
        hand_link: link the wrist camera is mounted on (parent frame of its extrinsics).
        tcp_link: the pinch-centre link.
        home_q: arm joint angles at episode start [rad]; tcp pointing down.
        finger_open_m, finger_closed_m: per-finger joint targets for gripper -1 (open) and
            +1 (closed) [m]; ``closed`` is beyond the joint's lower limit, so a grasped object
            is squeezed with ``finger_kp * (q - closed)`` (clipped to ``finger_force_n``).
        finger_kp: finger position-actuator stiffness [N/m].
        finger_kv: finger damping [N s/m].
        finger_force_n: finger actuator force limit [N].
        arm_kp: per-joint position stiffness [N m/rad].
        arm_kv: per-joint damping [N m s/rad].
        arm_armature: per-joint reflected rotor inertia [kg m^2] (stabilises stiff PD).
        base_xyz_world: base frame origin in the world [m] (z = table top).
        base_yaw_rad: base frame yaw about world +z [rad].
        wrist_camera_pos_hand: wrist camera position in the hand link frame [m].
        wrist_camera_tilt_rad: tilt of the wrist camera's view axis from hand +z toward hand
            +x, i.e. toward the pinch point from a mount on the hand's -x side [rad].
        nullspace_gain: pull of the redundant joints toward ``home_q`` in the IK (0 = none).
        link_rgba: colour of arm links (visual only).
        finger_rgba: colour of finger links (visual only).
    """

    name: str
    urdf_file: str
    arm_joints: tuple[str, ...]
    finger_joints: tuple[str, str]
    hand_link: str
    tcp_link: str
    home_q: tuple[float, ...]
    finger_open_m: float
    finger_closed_m: float
    finger_kp: float
    finger_kv: float
    finger_force_n: float
    arm_kp: tuple[float, ...]
    arm_kv: tuple[float, ...]
    arm_armature: tuple[float, ...]
    base_xyz_world: tuple[float, float, float]
    base_yaw_rad: float
    wrist_camera_pos_hand: tuple[float, float, float]
    wrist_camera_tilt_rad: float
    nullspace_gain: float
    link_rgba: tuple[float, float, float, float]
    finger_rgba: tuple[float, float, float, float]


TABLE_TOP_Z_M: Final = 0.80
"""Height of the table top above the floor [m]; robot bases stand on it."""

PANDA: Final = RobotSpec(
    name="panda",
    urdf_file="panda.urdf",
    arm_joints=tuple(f"panda_joint{i}" for i in range(1, 8)),
    finger_joints=("panda_finger_joint1", "panda_finger_joint2"),
    hand_link="panda_hand",
    tcp_link="tcp",
    # Near Franka's "ready" pose: tcp 0.40 m in front of the base and 0.47 m above the table,
    # pointing down, fingers closing along world y.
    home_q=(0.0, -0.5, 0.0, -2.2, 0.0, 1.7, math.pi / 4),
    finger_open_m=0.04,
    finger_closed_m=-0.01,
    finger_kp=400.0,
    finger_kv=8.0,
    finger_force_n=70.0,
    arm_kp=(4000.0, 4000.0, 3000.0, 3000.0, 1500.0, 1000.0, 600.0),
    arm_kv=(160.0, 160.0, 120.0, 120.0, 60.0, 40.0, 24.0),
    arm_armature=(0.3, 0.3, 0.3, 0.3, 0.1, 0.1, 0.1),
    base_xyz_world=(-0.60, 0.0, TABLE_TOP_Z_M),
    base_yaw_rad=0.0,
    wrist_camera_pos_hand=(-0.05, 0.0, 0.04),
    wrist_camera_tilt_rad=math.radians(30.0),
    nullspace_gain=0.2,
    link_rgba=(0.93, 0.93, 0.93, 1.0),
    finger_rgba=(0.22, 0.22, 0.22, 1.0),
)
"""Franka Emika Panda with the Franka Hand (7 arm joints, 8 cm stroke)."""

UR5E: Final = RobotSpec(
    name="ur5e",
    urdf_file="ur5e.urdf",
    arm_joints=(
        "shoulder_pan_joint",
        "shoulder_lift_joint",
        "elbow_joint",
        "wrist_1_joint",
        "wrist_2_joint",
        "wrist_3_joint",
    ),
    finger_joints=("gripper_left_finger_joint", "gripper_right_finger_joint"),
    hand_link="gripper_base",
    tcp_link="tcp",
    # IK solution for the tcp 0.35 m above the table, 0.4 m in front of the base, pointing
    # down with the fingers closing along world y (as the Panda's home).
    home_q=(-0.3397, -1.8409, 1.9239, -1.6537, -1.5708, -1.9105),
    finger_open_m=0.04,
    finger_closed_m=-0.01,
    finger_kp=400.0,
    finger_kv=8.0,
    finger_force_n=40.0,
    arm_kp=(5000.0, 5000.0, 4000.0, 1500.0, 1000.0, 600.0),
    arm_kv=(200.0, 200.0, 160.0, 60.0, 40.0, 24.0),
    arm_armature=(0.3, 0.3, 0.3, 0.1, 0.1, 0.1),
    base_xyz_world=(-0.60, 0.0, TABLE_TOP_Z_M),
    base_yaw_rad=math.pi,
    # 9 cm off axis so the line of sight to the pinch point clears the 6 cm gripper body.
    wrist_camera_pos_hand=(-0.09, 0.0, 0.02),
    wrist_camera_tilt_rad=math.radians(45.0),
    nullspace_gain=0.0,
    link_rgba=(0.55, 0.68, 0.82, 1.0),
    finger_rgba=(0.22, 0.22, 0.22, 1.0),
)
"""Universal Robots UR5e with the URDF's generic two-finger gripper (6 arm joints)."""

ROBOTS: Final = MappingProxyType({spec.name: spec for spec in (PANDA, UR5E)})
"""Registry: robot name -> :class:`RobotSpec`."""


def get_robot(name: str) -> RobotSpec:
    """The :class:`RobotSpec` called ``name``; raises :class:`UsageError` if unknown."""
    spec = ROBOTS.get(name)
    if spec is None:
        msg = f"unknown robot '{name}'; choose one of {', '.join(ROBOTS)}"
        raise UsageError(msg)
    return spec


def robot_urdf(spec: RobotSpec) -> str:
    """The URDF text shipped for ``spec`` (what a log carries on /robot_description)."""
    return (resources.files("actfovea_replay.assets.robots") / spec.urdf_file).read_text(
        encoding="utf-8"
    )
