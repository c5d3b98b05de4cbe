"""A scripted, physically consistent Panda reach log: the sample ``make demo`` inspects.

Beside the simulated sample logs (:mod:`actfovea_replay.samples.sim_logs`, recorded in the MuJoCo
tabletop), this module writes a small log that follows the log contract (docs/log-format.md, all
default topic names) from one script, without the simulator, byte for byte reproducibly on
the same machine (another CPU's BLAS kernel changes the IK's last bits: see
docs/regression-testing.md):

* the tcp follows a minimum-jerk Cartesian path from the Panda "ready" pose to a point
  ``PREGRASP_HEIGHT_M`` above a red cube, descends to the cube centre, and the gripper closes;
* joint angles come from damped-least-squares IK on the shipped ``panda.urdf`` (MuJoCo forward
  kinematics and Jacobians), so ``/joint_states``, ``/ee_pose`` and ``/policy/action`` agree:
  the executed action at step k is ``(tcp[k+1] - tcp[k]) / POSITION_SCALE_M`` of the *achieved*
  tcp positions (float32-exact), rotation deltas ~0 and the gripper -1 (open) / +1 (close);
* ``/policy/action_chunk`` is published every ``REPLAN_STEPS`` steps with horizon
  ``CHUNK_HORIZON``; the executed action equals ``chunk.actions[t - query_step]`` exactly, the
  never-executed tail (``k >= REPLAN_STEPS``) carries a small seeded prediction error;
* two cameras are rendered with OpenCV by projecting the 3D scene through the logged camera
  model: an exterior ``agentview`` camera and a ``wrist`` camera on ``panda_hand``.

Timing (all integer nanoseconds; control tick k has capture time ``t_k = T0_NS + k *
CONTROL_PERIOD_NS``): images and camera info are stamped ``t_k``, published ``+2 ms`` and logged
``+8 ms``; joint states and ee poses are sampled at ``JOINT_STATE_PER_CONTROL`` x the control
rate; the chunk conditioned on tick k's images is logged right after them and the executed action
of tick k right after that. Nothing reads the wall clock; every random draw comes from one
``numpy.random.Generator`` seeded by ``seed``.

Run ``python -m actfovea_replay.samples.scripted`` to regenerate ``sample_logs/
scripted_reach.mcap``.
"""

from __future__ import annotations

import argparse
import itertools
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from types import MappingProxyType
from typing import Final

import cv2
import numpy as np
import numpy.typing as npt

from actfovea_replay.ingest.readers.base import LogFormat
from actfovea_replay.ingest.writers import open_writer
from actfovea_replay.kinematics import MujocoKinematics, make_kinematics
from actfovea_replay.model.calibration import matrix_to_quaternion_xyzw
from actfovea_replay.model.messages import (
    ActionChunkMessage,
    ActionMessage,
    CameraInfoMessage,
    FloatArray,
    ImageMessage,
    JointStateMessage,
    Message,
    PoseMessage,
    Stamps,
    TextMessage,
    TransformMessage,
    UInt8Array,
    frozen_array,
)
from actfovea_replay.model.policy import ActionSpace, PolicyMetadata

__all__ = [
    "CONTROL_HZ",
    "DEFAULT_OUT",
    "ScriptedTruth",
    "main",
    "write_scripted_log",
]

# ----------------------------------------------------------------------------- clocks [ns]

NS_PER_S: Final = 1_000_000_000
T0_NS: Final = 1_760_000_000 * NS_PER_S
"""Capture time of control tick 0 (a fixed, realistic epoch time: 2025-10-09T08:53:20Z)."""
CONTROL_HZ: Final = 20.0
"""Policy control rate [Hz]."""
CONTROL_PERIOD_NS: Final = 50_000_000
"""Control period [ns] (1 / CONTROL_HZ)."""
JOINT_STATE_PER_CONTROL: Final = 2
"""Joint states and ee poses are sampled this many times per control period (40 Hz)."""
CAMERA_PUBLISH_LATENCY_NS: Final = 2_000_000
"""Image / camera-info publish time minus capture stamp [ns]."""
CAMERA_LOG_LATENCY_NS: Final = 8_000_000
"""Image / camera-info log time minus capture stamp [ns] (transport latency)."""
JOINT_STATE_PUBLISH_LATENCY_NS: Final = 500_000
"""Joint-state publish time minus its stamp [ns]."""
JOINT_STATE_LOG_LATENCY_NS: Final = 1_500_000
"""Joint-state log time minus its stamp [ns]."""
EE_POSE_PUBLISH_LATENCY_NS: Final = 1_000_000
"""ee-pose (FK node) publish time minus the stamp of the joint state it was computed from [ns]."""
EE_POSE_LOG_LATENCY_NS: Final = 2_000_000
"""ee-pose log time minus its stamp [ns]."""
CHUNK_PUBLISH_DELAY_NS: Final = 8_500_000
"""Action-chunk publish time minus the conditioning image's stamp [ns] (idealized inference)."""
CHUNK_LOG_DELAY_NS: Final = 9_000_000
"""Action-chunk log time minus the conditioning image's stamp [ns] (after the images' 8 ms)."""
ACTION_PUBLISH_DELAY_NS: Final = 9_500_000
"""Executed-action publish time minus the tick's capture time [ns]."""
ACTION_LOG_DELAY_NS: Final = 10_000_000
"""Executed-action log time minus the tick's capture time [ns] (after the tick's images/chunk)."""

# ----------------------------------------------------------------------------- policy

CHUNK_HORIZON: Final = 10
"""H: actions per chunk."""
REPLAN_STEPS: Final = 5
"""A new chunk is queried every this many control steps."""
POSITION_SCALE_M: Final = 0.05
"""Metres of tcp motion per step for a unit position action (LIBERO)."""
ROTATION_SCALE_RAD: Final = 0.5
"""Radians of tcp rotation per step for a unit rotation action (LIBERO)."""
GRIPPER_INDEX: Final = 6
"""Index of the gripper dimension of the 7-D action."""
ACTION_DIM: Final = 7
"""[dx, dy, dz, drx, dry, drz, gripper], unitless in [-1, 1]."""
GRIPPER_OPEN: Final = -1.0
"""Gripper action value commanding open."""
GRIPPER_CLOSE: Final = 1.0
"""Gripper action value commanding close."""
EE_LINK: Final = "tcp"
"""URDF link the ee_delta actions and /ee_pose refer to."""
INSTRUCTION: Final = "reach the red cube"
"""Language instruction stored in the policy metadata."""
CHUNK_TAIL_NOISE_STD: Final = 0.02
"""Std of the seeded prediction error on a chunk's never-executed tail (normalized action)."""

# ----------------------------------------------------------------------------- topics

ROBOT_DESCRIPTION_TOPIC: Final = "/robot_description"
TF_STATIC_TOPIC: Final = "/tf_static"
JOINT_STATES_TOPIC: Final = "/joint_states"
EE_POSE_TOPIC: Final = "/ee_pose"
ACTION_CHUNK_TOPIC: Final = "/policy/action_chunk"
ACTION_TOPIC: Final = "/policy/action"
VIEWS: Final = ("agentview", "wrist")
"""Camera views, in the order their messages are written within one tick."""
WORLD_FRAME: Final = "world"
BASE_FRAME: Final = "panda_link0"
HAND_LINK: Final = "panda_hand"
POLICY_METADATA_NAME: Final = "actfovea.policy"

DEFAULT_OUT: Final = Path("sample_logs/scripted_reach.mcap")
"""Where ``main`` writes the MCAP sample (relative to the working directory)."""
_DEFAULT_OUT_NAMES: Final = {
    LogFormat.MCAP: "scripted_reach.mcap",
    LogFormat.ROS2_SQLITE3: "scripted_reach_ros2_sqlite3",
    LogFormat.ROS2_MCAP: "scripted_reach_ros2_mcap",
    LogFormat.ROS1: "scripted_reach.bag",
}

# ----------------------------------------------------------------------------- robot and scene [m]

URDF_RESOURCE: Final = ("assets", "robots", "panda.urdf")
"""Path of the Panda URDF inside the ``actfovea_replay`` package."""
READY_Q: Final = (0.0, -math.pi / 4, 0.0, -3 * math.pi / 4, 0.0, math.pi / 2, math.pi / 4)
"""Panda "ready" arm configuration [rad]: the start pose (hand pointing down)."""
N_ARM_JOINTS: Final = 7
FINGER_OPEN_M: Final = 0.04
"""Finger joint position when open [m] (each finger; 8 cm total opening)."""
FINGER_SPEED_M_S: Final = 0.04
"""Finger closing speed [m/s]; below the URDF's 0.05 m/s limit with margin for the spline."""
FINGER_LENGTH_M: Final = 0.045
"""Finger frame origin to fingertip along the hand's +z [m] (tips at the tcp)."""
FINGER_BODY_OFFSET_M: Final = 0.01
"""Finger body centre outward of its frame origin along the hand y [m] (URDF visual origin)."""
WORLD_FROM_BASE_XYZ: Final = (-0.45, 0.0, 0.0)
"""Robot base position in the world frame [m]; the base is not rotated. World z = 0 is the table."""
CUBE_SIZE_M: Final = 0.05
"""Edge of the red target cube [m]."""
CUBE_XY_WORLD: Final = (0.10, 0.05)
"""Nominal cube centre on the table, world frame [m]; jittered by +-CUBE_JITTER_M."""
CUBE_JITTER_M: Final = 0.02
CUBE_YAW_JITTER_RAD: Final = 0.05
"""Cube yaw jitter [rad]: the cube stays roughly aligned with the fingers (hand yaw 0)."""
DISTRACTOR_XY_WORLD: Final = (0.03, -0.17)
"""Nominal distractor (blue box) centre on the table, world frame [m]."""
DISTRACTOR_HALF_EXTENTS_M: Final = (0.035, 0.025, 0.04)
"""Half extents of the distractor box [m] (before yaw)."""
PREGRASP_HEIGHT_M: Final = 0.10
"""Height of the pre-grasp tcp point above the cube centre [m]."""
REACH_END_FRACTION: Final = 0.5
"""The tcp reaches the pre-grasp point at step round(REACH_END_FRACTION * steps)."""
DESCEND_END_FRACTION: Final = 0.8
"""The tcp reaches the cube centre (and the gripper starts closing) at this fraction of steps."""
MIN_STEPS: Final = 10
"""Fewest control steps a script can have (each phase needs a few steps)."""
MIN_IMAGE_SIZE: Final = 16
"""Smallest image edge [px]."""
IK_ITERATIONS: Final = 6
"""Damped-least-squares iterations per control step (warm-started from the previous step)."""
IK_DAMPING: Final = 1e-2
"""DLS damping lambda [m, rad]."""
TABLE_X_RANGE_M: Final = (-0.75, 0.55)
"""Table extent along world x [m]."""
TABLE_Y_RANGE_M: Final = (-0.6, 0.6)
"""Table extent along world y [m]."""

# ----------------------------------------------------------------------------- cameras and images

CAMERA_FOV_DEG: Final = 65.0
"""Horizontal (= vertical: square images) field of view of both pinhole cameras [deg]."""
AGENTVIEW_EYE_WORLD: Final = (0.6, -0.55, 0.62)
"""Exterior camera position, world frame [m]: in front of, right of and above the workspace."""
AGENTVIEW_TARGET_WORLD: Final = (-0.15, 0.0, 0.27)
"""Point the exterior camera looks at, world frame [m]."""
WRIST_EYE_HAND: Final = (0.07, 0.0, 0.0)
"""Wrist camera position in the panda_hand frame [m] (beside the hand, 7 cm off its axis)."""
WRIST_TARGET_HAND: Final = (0.0, 0.0, 0.22)
"""Point the wrist camera looks at, panda_hand frame [m] (along +z, past the fingertips)."""
WRIST_UP_HAND: Final = (1.0, 0.0, 0.0)
"""Look-at up hint of the wrist camera, panda_hand frame."""
NEAR_PLANE_M: Final = 0.01
"""Geometry closer than this to a camera is clipped [m]."""
JPEG_QUALITY: Final = 90
"""cv2.imencode JPEG quality."""
SENSOR_NOISE_STD: Final = 1.5
"""Std of the seeded per-pixel sensor noise [8-bit levels]."""
TEXTURE_PX_PER_M: Final = 200.0
"""Table texture resolution [px/m]."""
CHECKER_CELL_M: Final = 0.1
"""Edge of one table checker cell [m]."""
ARM_RADIUS_M: Final = 0.045
"""Drawn radius of the arm links [m]."""
HAND_HALF_WIDTH_M: Final = 0.1
"""Half width of the drawn hand bar along the hand's y [m]."""
HAND_RADIUS_M: Final = 0.025
FINGER_RADIUS_M: Final = 0.009
LIGHT_DIRECTION_WORLD: Final = (0.3, 0.2, 1.0)
"""Direction towards the (directional) light, world frame."""
AMBIENT: Final = 0.55
DIFFUSE: Final = 0.45
WALL_RGB: Final = (196, 202, 210)
FLOOR_RGB: Final = (92, 88, 84)
CUBE_RGB: Final = (205, 28, 30)
DISTRACTOR_RGB: Final = (40, 90, 200)
ARM_RGB: Final = (232, 232, 232)
HAND_RGB: Final = (70, 70, 74)
CHECKER_RGB: Final = ((178, 146, 104), (150, 118, 82))
_SHIFT: Final = 4  # cv2 fixed-point fractional bits
_ARM_CHAIN: Final = (
    "panda_link0",
    "panda_link1",
    "panda_link2",
    "panda_link3",
    "panda_link4",
    "panda_link5",
    "panda_link6",
    "panda_link7",
    "panda_link8",
    "panda_hand",
)
_FINGER_LINKS: Final = ("panda_leftfinger", "panda_rightfinger")

IntArray = npt.NDArray[np.int32]


@dataclass(frozen=True, slots=True, kw_only=True, eq=False)
class ScriptedTruth:
    """What :func:`write_scripted_log` generated (ground truth for tests and audits).

    Arrays are read-only float64. Positions are in metres, angles in radians, times in ns.

    Attributes:
        path: the written log (a file, or a directory for rosbag2).
        log_format: its container format.
        seed, steps, image_size, compressed: the arguments.
        control_hz: control rate [Hz].
        t0_ns: capture time of tick 0; tick k is at ``t0_ns + k * control_period_ns``.
        control_period_ns: 1 / control_hz [ns].
        views: camera views.
        topics: topic -> ROS type, in declaration order.
        message_counts: topic -> number of messages written.
        chunk_query_steps: the steps at which a chunk was received.
        policy: the ``actfovea.policy`` record written.
        joint_names: the /joint_states names (7 arm joints, 2 finger joints).
        joint_positions: (steps + 1, 9) joint positions at every control tick, incl. the final.
        tcp_positions: (steps + 1, 3) tcp position in panda_link0 at every control tick.
        actions: (steps, 7) executed actions (float32-exact values).
        chunks: (n_chunks, CHUNK_HORIZON, 7) chunk actions (float32-exact values).
        ik_max_error_m: largest tcp position error left by the IK over all ticks [m].
        world_from_base: (4, 4) pose of panda_link0 in the world.
        world_from_agentview: (4, 4) pose of agentview_optical_frame in the world.
        hand_from_wrist: (4, 4) pose of wrist_optical_frame in panda_hand.
        camera_k: (3, 3) pinhole matrix of both cameras [px].
        cube_center_world: (3,) red cube centre in the world.
        agentview_tcp_px: (steps, 2) tcp projected into each agentview frame (u, v) [px].
    """

    path: Path
    log_format: LogFormat
    seed: int
    steps: int
    image_size: int
    compressed: bool
    control_hz: float
    t0_ns: int
    control_period_ns: int
    views: tuple[str, ...]
    topics: Mapping[str, str]
    message_counts: Mapping[str, int]
    chunk_query_steps: tuple[int, ...]
    policy: PolicyMetadata
    joint_names: tuple[str, ...]
    joint_positions: FloatArray
    tcp_positions: FloatArray
    actions: FloatArray
    chunks: FloatArray
    ik_max_error_m: float
    world_from_base: FloatArray
    world_from_agentview: FloatArray
    hand_from_wrist: FloatArray
    camera_k: FloatArray
    cube_center_world: FloatArray
    agentview_tcp_px: FloatArray


# ----------------------------------------------------------------------------- geometry helpers


def _normalize(vector: FloatArray) -> FloatArray:
    """``vector`` scaled to unit length."""
    return np.asarray(vector / np.linalg.norm(vector), dtype=np.float64)


def look_at(eye: Sequence[float], target: Sequence[float], up: Sequence[float]) -> FloatArray:
    """(4, 4) pose of a REP-103 optical frame at ``eye`` looking at ``target`` [m].

    +z points at the target, +x to the image right and +y to the image bottom; ``up`` (any vector
    not parallel to the view direction) is the direction that appears towards the image top.
    """
    eye_v = np.asarray(eye, dtype=np.float64)
    forward = _normalize(np.asarray(target, dtype=np.float64) - eye_v)
    right = _normalize(np.cross(forward, np.asarray(up, dtype=np.float64)))
    down = np.cross(forward, right)
    pose = np.eye(4)
    pose[:3, 0], pose[:3, 1], pose[:3, 2], pose[:3, 3] = right, down, forward, eye_v
    return pose


def rotation_vector(rotation: FloatArray) -> FloatArray:
    """Axis-angle vector (3,) [rad] of a (3, 3) rotation matrix (angles below pi)."""
    m = np.asarray(rotation, dtype=np.float64)
    cos_angle = float(np.clip((np.trace(m) - 1.0) / 2.0, -1.0, 1.0))
    angle = math.acos(cos_angle)
    vee = 0.5 * np.array([m[2, 1] - m[1, 2], m[0, 2] - m[2, 0], m[1, 0] - m[0, 1]])
    if angle < 1e-9:
        return np.asarray(vee, dtype=np.float64)
    return np.asarray(vee * (angle / math.sin(angle)), dtype=np.float64)


def pinhole_k(image_size: int, fov_deg: float = CAMERA_FOV_DEG) -> FloatArray:
    """(3, 3) pinhole matrix [px] of a square image with the given field of view [deg].

    The principal point is the image centre in the pixel-centre convention ((size - 1) / 2).
    """
    focal = (image_size / 2.0) / math.tan(math.radians(fov_deg) / 2.0)
    centre = (image_size - 1) / 2.0
    return np.array([[focal, 0.0, centre], [0.0, focal, centre], [0.0, 0.0, 1.0]])


def project(k: FloatArray, camera_from_world: FloatArray, points: FloatArray) -> FloatArray:
    """Pixels (M, 2) of world points (M, 3) [m]; columns u (right), v (down). Depth must be > 0."""
    camera = points @ camera_from_world[:3, :3].T + camera_from_world[:3, 3]
    pixels = camera @ k.T
    return np.asarray(pixels[:, :2] / pixels[:, 2:3], dtype=np.float64)


def _inverse(transform: FloatArray) -> FloatArray:
    """Inverse of a (4, 4) rigid transform."""
    out = np.eye(4)
    out[:3, :3] = transform[:3, :3].T
    out[:3, 3] = -transform[:3, :3].T @ transform[:3, 3]
    return out


def _min_jerk(fraction: FloatArray) -> FloatArray:
    """Minimum-jerk progress s(tau) = 10 tau^3 - 15 tau^4 + 6 tau^5 for tau in [0, 1]."""
    tau = np.clip(fraction, 0.0, 1.0)
    return np.asarray(tau**3 * (10.0 - 15.0 * tau + 6.0 * tau**2), dtype=np.float64)


def _box_corners(center: FloatArray, half: FloatArray, yaw: float) -> FloatArray:
    """(8, 3) corners of a box [m] with half extents ``half`` rotated by ``yaw`` about world z.

    Corner index bits: bit 0 -> +x, bit 1 -> +y, bit 2 -> +z (in the box frame).
    """
    signs = np.array([[(i >> a) & 1 for a in range(3)] for i in range(8)], dtype=np.float64)
    local = (2.0 * signs - 1.0) * half
    c, s = math.cos(yaw), math.sin(yaw)
    rot = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    return np.asarray(local @ rot.T + center, dtype=np.float64)


# Faces of _box_corners as corner indices (counter-clockwise seen from outside).
_BOX_FACES: Final = (
    (0, 2, 6, 4),  # -x
    (1, 5, 7, 3),  # +x
    (0, 4, 5, 1),  # -y
    (2, 3, 7, 6),  # +y
    (0, 1, 3, 2),  # -z
    (4, 6, 7, 5),  # +z
)


# ----------------------------------------------------------------------------- the script


@dataclass(frozen=True, slots=True, kw_only=True, eq=False)
class _Scene:
    """Static scene: world-frame boxes [m], the table texture and the base pose."""

    world_from_base: FloatArray
    cube_center: FloatArray
    cube_yaw: float
    distractor_center: FloatArray
    distractor_yaw: float
    texture: UInt8Array


@dataclass(frozen=True, slots=True, kw_only=True, eq=False)
class _Motion:
    """The solved trajectory at control ticks 0..steps (positions) and steps 0..steps-1."""

    q: FloatArray  # (steps + 1, 8): 7 arm joints + finger joint 1 [rad, m]
    tcp: FloatArray  # (steps + 1, 4, 4) tcp pose in panda_link0
    actions: FloatArray  # (steps, 7), float32-exact
    ik_max_error_m: float


def _table_texture(rng: np.random.Generator) -> UInt8Array:
    """(rows = y, cols = x, 3) RGB checker texture of the table with seeded tint and grain."""
    width = round((TABLE_X_RANGE_M[1] - TABLE_X_RANGE_M[0]) * TEXTURE_PX_PER_M)
    height = round((TABLE_Y_RANGE_M[1] - TABLE_Y_RANGE_M[0]) * TEXTURE_PX_PER_M)
    cell_px = CHECKER_CELL_M * TEXTURE_PX_PER_M
    cols = (np.arange(width) // cell_px).astype(np.int64)
    rows = (np.arange(height) // cell_px).astype(np.int64)
    parity = (rows[:, None] + cols[None, :]) % 2
    tones = np.asarray(CHECKER_RGB, dtype=np.float64)
    tint = rng.normal(0.0, 9.0, size=(int(rows[-1]) + 1, int(cols[-1]) + 1, 3))
    noise = rng.normal(0.0, 10.0, size=(height, width)).astype(np.float32)
    grain = np.asarray(cv2.GaussianBlur(noise, (0, 0), sigmaX=1.2), dtype=np.float64)
    image = tones[parity] + tint[rows[:, None], cols[None, :]] + grain[:, :, None]
    return np.asarray(np.clip(np.rint(image), 0, 255), dtype=np.uint8)


def _make_scene(rng: np.random.Generator) -> _Scene:
    """The seeded scene: cube and distractor jitter, then the table texture."""
    jitter = rng.uniform(-CUBE_JITTER_M, CUBE_JITTER_M, size=2)
    cube_yaw = float(rng.uniform(-CUBE_YAW_JITTER_RAD, CUBE_YAW_JITTER_RAD))
    distractor_jitter = rng.uniform(-CUBE_JITTER_M, CUBE_JITTER_M, size=2)
    distractor_yaw = float(rng.uniform(0.2, 0.8))
    world_from_base = np.eye(4)
    world_from_base[:3, 3] = WORLD_FROM_BASE_XYZ
    cube = np.array([*(np.asarray(CUBE_XY_WORLD) + jitter), CUBE_SIZE_M / 2])
    distractor = np.array(
        [*(np.asarray(DISTRACTOR_XY_WORLD) + distractor_jitter), DISTRACTOR_HALF_EXTENTS_M[2]]
    )
    return _Scene(
        world_from_base=world_from_base,
        cube_center=cube,
        cube_yaw=cube_yaw,
        distractor_center=distractor,
        distractor_yaw=distractor_yaw,
        texture=_table_texture(rng),
    )


def _solve_ik(
    kinematics: MujocoKinematics, q_start: FloatArray, target: FloatArray
) -> tuple[FloatArray, float]:
    """Damped-least-squares IK of the tcp onto ``target`` (4, 4) over the 7 arm joints.

    Returns the joint vector (8,) (finger column unchanged) and the remaining tcp position
    error [m]. Joint limits are enforced by clipping after every iteration.
    """
    description = kinematics.description
    lower = description.lower_limits[:N_ARM_JOINTS]
    upper = description.upper_limits[:N_ARM_JOINTS]
    q = np.array(q_start, dtype=np.float64)
    damping = IK_DAMPING**2 * np.eye(6)
    for _ in range(IK_ITERATIONS):
        pose = kinematics.link_pose(q, EE_LINK)
        error = np.concatenate(
            [target[:3, 3] - pose[:3, 3], rotation_vector(target[:3, :3] @ pose[:3, :3].T)]
        )
        jac = kinematics.jacobian(q, EE_LINK)[:, :N_ARM_JOINTS]
        step = jac.T @ np.linalg.solve(jac @ jac.T + damping, error)
        q[:N_ARM_JOINTS] = np.clip(q[:N_ARM_JOINTS] + step, lower, upper)
    final = kinematics.link_pose(q, EE_LINK)
    return q, float(np.linalg.norm(target[:3, 3] - final[:3, 3]))


def _phase_steps(steps: int) -> tuple[int, int]:
    """(pre-grasp step, grasp step): where the reach and the descent end."""
    reach_end = max(1, round(REACH_END_FRACTION * steps))
    descend_end = max(reach_end + 1, round(DESCEND_END_FRACTION * steps))
    return reach_end, min(descend_end, steps - 1)


def _solve_motion(kinematics: MujocoKinematics, scene: _Scene, steps: int) -> _Motion:
    """Cartesian reach -> per-tick IK -> executed actions from the achieved tcp poses."""
    q_ready = np.array([*READY_Q, FINGER_OPEN_M])
    start = kinematics.link_pose(q_ready, EE_LINK)
    base_from_world = _inverse(scene.world_from_base)
    cube_base = base_from_world[:3, :3] @ scene.cube_center + base_from_world[:3, 3]
    pregrasp = cube_base + np.array([0.0, 0.0, PREGRASP_HEIGHT_M])
    reach_end, descend_end = _phase_steps(steps)

    ticks = np.arange(steps + 1, dtype=np.float64)
    reach = _min_jerk(ticks / reach_end)[:, None]
    descend = _min_jerk((ticks - reach_end) / (descend_end - reach_end))[:, None]
    positions = np.where(
        ticks[:, None] <= reach_end,
        start[:3, 3] + reach * (pregrasp - start[:3, 3]),
        pregrasp + descend * (cube_base - pregrasp),
    )

    gripper = np.where(np.arange(steps) >= descend_end, GRIPPER_CLOSE, GRIPPER_OPEN)
    finger = np.empty(steps + 1)
    finger[0] = FINGER_OPEN_M
    finger_step = FINGER_SPEED_M_S / CONTROL_HZ
    contact = CUBE_SIZE_M / 2
    for k in range(steps):
        closing = gripper[k] == GRIPPER_CLOSE
        finger[k + 1] = max(contact, finger[k] - finger_step) if closing else FINGER_OPEN_M

    q = np.empty((steps + 1, N_ARM_JOINTS + 1))
    q[0] = q_ready
    worst = 0.0
    for k in range(1, steps + 1):
        target = start.copy()
        target[:3, 3] = positions[k]
        q[k], error = _solve_ik(kinematics, q[k - 1], target)
        worst = max(worst, error)
    q[:, N_ARM_JOINTS] = finger

    tcp = kinematics.link_poses(q, EE_LINK)
    actions = np.empty((steps, ACTION_DIM))
    actions[:, :3] = np.clip((tcp[1:, :3, 3] - tcp[:-1, :3, 3]) / POSITION_SCALE_M, -1.0, 1.0)
    for k in range(steps):
        delta = rotation_vector(tcp[k + 1, :3, :3] @ tcp[k, :3, :3].T)
        actions[k, 3:6] = np.clip(delta / ROTATION_SCALE_RAD, -1.0, 1.0)
    actions[:, GRIPPER_INDEX] = gripper
    return _Motion(q=q, tcp=tcp, actions=_float32_exact(actions), ik_max_error_m=worst)


def _float32_exact(values: FloatArray) -> FloatArray:
    """``values`` rounded to float32 and back, so float32 and float64 fields hold equal values."""
    return np.asarray(values, dtype=np.float32).astype(np.float64)


def _chunks(actions: FloatArray, rng: np.random.Generator) -> tuple[tuple[int, ...], FloatArray]:
    """(query steps, (n_chunks, H, 7) chunk actions) consistent with the executed ``actions``.

    The first REPLAN_STEPS actions of a chunk are exactly the ones executed; the tail holds the
    actions executed later plus a seeded prediction error (gripper dimension unperturbed). Steps
    past the end of the script are predicted as "hold still" with the last gripper command.
    """
    steps = actions.shape[0]
    query_steps = tuple(range(0, steps, REPLAN_STEPS))
    hold = np.zeros(ACTION_DIM)
    hold[GRIPPER_INDEX] = actions[-1, GRIPPER_INDEX]
    padded = np.vstack([actions, np.tile(hold, (CHUNK_HORIZON, 1))])
    chunks = np.stack([padded[q : q + CHUNK_HORIZON] for q in query_steps])
    noise = rng.normal(0.0, CHUNK_TAIL_NOISE_STD, size=(len(query_steps), CHUNK_HORIZON, 6))
    noise[:, :REPLAN_STEPS] = 0.0
    chunks[:, :, :6] = np.clip(chunks[:, :, :6] + noise, -1.0, 1.0)
    for index, query in enumerate(query_steps):
        executed = min(REPLAN_STEPS, steps - query)
        chunks[index, :executed] = actions[query : query + executed]
    return query_steps, _float32_exact(chunks)


def _joint_samples(q: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Joint positions and velocities at JOINT_STATE_PER_CONTROL samples per control period.

    ``q`` (steps + 1, n) holds the ticks. Between ticks the joints follow a monotone cubic
    Hermite spline (Fritsch-Carlson): tick velocities are central differences, zero where the
    motion stops or turns and at both ends (the robot starts and ends at rest), limited so the
    spline never overshoots the ticks (fingers never pass the cube faces). Returns
    ((steps * m + 1, n) positions, same-shape velocities [unit/s]).
    """
    dt = 1.0 / CONTROL_HZ
    m = JOINT_STATE_PER_CONTROL
    delta = np.diff(q, axis=0) / dt  # (steps, n) secant velocities
    tangent = np.zeros_like(q)
    tangent[1:-1] = np.where(delta[:-1] * delta[1:] > 0.0, (delta[:-1] + delta[1:]) / 2.0, 0.0)
    for k in range(delta.shape[0]):
        moving = delta[k] != 0.0
        alpha = np.where(moving, tangent[k] / np.where(moving, delta[k], 1.0), 0.0)
        beta = np.where(moving, tangent[k + 1] / np.where(moving, delta[k], 1.0), 0.0)
        radius = np.hypot(alpha, beta)
        scale = np.where(radius > 3.0, 3.0 / np.maximum(radius, 1e-300), 1.0)
        tangent[k] *= scale
        tangent[k + 1] *= scale
    p0, p1, v0, v1 = q[:-1], q[1:], tangent[:-1], tangent[1:]
    positions, velocities = [], []
    for j in range(m):
        s = j / m
        h00, h10, h01, h11 = (
            2 * s**3 - 3 * s**2 + 1,
            s**3 - 2 * s**2 + s,
            -2 * s**3 + 3 * s**2,
            s**3 - s**2,
        )
        d00, d10, d01, d11 = (
            6 * s**2 - 6 * s,
            3 * s**2 - 4 * s + 1,
            -6 * s**2 + 6 * s,
            3 * s**2 - 2 * s,
        )
        positions.append(h00 * p0 + h10 * dt * v0 + h01 * p1 + h11 * dt * v1)
        velocities.append((d00 * p0 + d01 * p1) / dt + d10 * v0 + d11 * v1)
    # Interleave samples of each interval, then append the final tick.
    pos = np.stack(positions, axis=1).reshape(-1, q.shape[1])
    vel = np.stack(velocities, axis=1).reshape(-1, q.shape[1])
    return np.vstack([pos, q[-1:]]), np.vstack([vel, tangent[-1:]])


# ----------------------------------------------------------------------------- rendering


@dataclass(frozen=True, slots=True)
class _Primitive:
    """One thing to draw: a filled polygon (thickness 0) or a thick polyline, at a depth [m]."""

    depth: float
    points: IntArray  # (M, 2) fixed-point pixels (<< _SHIFT)
    rgb: tuple[int, int, int]
    thickness: int


def _clip_near(points: FloatArray, *, closed: bool) -> FloatArray:
    """Clip a polygon (``closed``) or segment chain in camera coordinates (M, 3) to z >= near."""
    out: list[FloatArray] = []
    count = points.shape[0]
    edges = count if closed else count - 1
    if not closed and points[0, 2] >= NEAR_PLANE_M:
        out.append(points[0])
    for i in range(edges):
        a, b = points[i], points[(i + 1) % count]
        inside_a, inside_b = a[2] >= NEAR_PLANE_M, b[2] >= NEAR_PLANE_M
        if closed and inside_a:
            out.append(a)
        if inside_a != inside_b:
            out.append(a + (NEAR_PLANE_M - a[2]) / (b[2] - a[2]) * (b - a))
        if not closed and inside_b:
            out.append(b)
    return np.asarray(out, dtype=np.float64).reshape(-1, 3)


def _fixed_point(k: FloatArray, camera_points: FloatArray) -> IntArray:
    """Fixed-point pixel coordinates (M, 2) of camera-frame points (M, 3) with z > 0."""
    pixels = camera_points @ k.T
    uv = pixels[:, :2] / pixels[:, 2:3]
    limit = 1 << 20  # keep far-off coordinates in int32 range after the shift
    return np.clip(np.rint(uv * (1 << _SHIFT)), -limit, limit).astype(np.int32)


def _shade(rgb: tuple[int, int, int], normal_world: FloatArray) -> tuple[int, int, int]:
    """Lambertian shading of a base colour for a surface normal (3,) in the world frame."""
    light = _normalize(np.asarray(LIGHT_DIRECTION_WORLD, dtype=np.float64))
    factor = AMBIENT + DIFFUSE * max(0.0, float(normal_world @ light))
    return (
        min(255, round(rgb[0] * factor)),
        min(255, round(rgb[1] * factor)),
        min(255, round(rgb[2] * factor)),
    )


def _box_primitives(
    corners: FloatArray,
    rgb: tuple[int, int, int],
    camera_from_world: FloatArray,
    k: FloatArray,
) -> list[_Primitive]:
    """The camera-facing faces of a box with (8, 3) world corners."""
    world_from_camera = _inverse(camera_from_world)
    eye = world_from_camera[:3, 3]
    centre = corners.mean(axis=0)
    out: list[_Primitive] = []
    for face in _BOX_FACES:
        quad = corners[list(face)]
        face_centre = quad.mean(axis=0)
        normal = _normalize(face_centre - centre)
        if float(normal @ (eye - face_centre)) <= 0.0:
            continue  # back face
        camera = _clip_near(
            quad @ camera_from_world[:3, :3].T + camera_from_world[:3, 3], closed=True
        )
        if camera.shape[0] < 3:
            continue
        out.append(
            _Primitive(
                depth=float(camera[:, 2].mean()),
                points=_fixed_point(k, camera),
                rgb=_shade(rgb, normal),
                thickness=0,
            )
        )
    return out


def _segment_primitive(
    a: FloatArray,
    b: FloatArray,
    *,
    radius_m: float,
    rgb: tuple[int, int, int],
    camera_from_world: FloatArray,
    k: FloatArray,
) -> _Primitive | None:
    """A thick segment between world points ``a`` and ``b`` (None when behind the camera)."""
    camera = _clip_near(
        np.stack([a, b]) @ camera_from_world[:3, :3].T + camera_from_world[:3, 3], closed=False
    )
    if camera.shape[0] < 2:
        return None
    depth = float(camera[:, 2].mean())
    thickness = int(np.clip(round(2.0 * k[0, 0] * radius_m / depth), 1, 64))
    return _Primitive(depth=depth, points=_fixed_point(k, camera), rgb=rgb, thickness=thickness)


def _render_table(
    texture: UInt8Array, world_from_camera: FloatArray, k: FloatArray, size: int
) -> UInt8Array:
    """(size, size, 3) RGB background: ray-cast table plane z = 0, floor beyond it, wall above."""
    u, v = np.meshgrid(np.arange(size, dtype=np.float64), np.arange(size, dtype=np.float64))
    rays = np.stack([(u - k[0, 2]) / k[0, 0], (v - k[1, 2]) / k[1, 1], np.ones_like(u)], axis=-1)
    directions = rays @ world_from_camera[:3, :3].T
    origin = world_from_camera[:3, 3]
    hits = directions[..., 2] < -1e-9
    scale = np.where(hits, -origin[2] / np.where(hits, directions[..., 2], -1.0), 0.0)
    points = origin + scale[..., None] * directions
    map_x = ((points[..., 0] - TABLE_X_RANGE_M[0]) * TEXTURE_PX_PER_M - 0.5).astype(np.float32)
    map_y = ((points[..., 1] - TABLE_Y_RANGE_M[0]) * TEXTURE_PX_PER_M - 0.5).astype(np.float32)
    image = cv2.remap(
        texture,
        map_x,
        map_y,
        interpolation=cv2.INTER_LINEAR,
        borderMode=cv2.BORDER_CONSTANT,
        borderValue=FLOOR_RGB,
    )
    image[~hits] = WALL_RGB
    return np.asarray(image, dtype=np.uint8)


def _render_view(
    scene: _Scene,
    world_from_camera: FloatArray,
    k: FloatArray,
    size: int,
    links_world: Mapping[str, FloatArray],
    *,
    on_hand: bool,
    rng: np.random.Generator,
) -> UInt8Array:
    """One (size, size, 3) RGB frame of the scene seen from ``world_from_camera`` (4, 4).

    ``links_world`` maps link names to their (4, 4) world poses at the frame's capture time.
    Primitives are drawn far to near (painter's algorithm) over the ray-cast table. A camera
    ``on_hand`` sees no arm (it is behind the camera) and the fingers in front of everything.
    """
    image = _render_table(scene.texture, world_from_camera, k, size)
    camera_from_world = _inverse(world_from_camera)
    cube_half = np.full(3, CUBE_SIZE_M / 2)
    primitives = _box_primitives(
        _box_corners(scene.cube_center, cube_half, scene.cube_yaw), CUBE_RGB, camera_from_world, k
    )
    primitives += _box_primitives(
        _box_corners(
            scene.distractor_center, np.asarray(DISTRACTOR_HALF_EXTENTS_M), scene.distractor_yaw
        ),
        DISTRACTOR_RGB,
        camera_from_world,
        k,
    )
    segments: list[_Primitive | None] = []
    if not on_hand:
        chain = [links_world[name][:3, 3] for name in _ARM_CHAIN]
        for a, b in itertools.pairwise(chain):
            if np.linalg.norm(b - a) > 1e-6:
                segments.append(
                    _segment_primitive(
                        a,
                        b,
                        radius_m=ARM_RADIUS_M,
                        rgb=ARM_RGB,
                        camera_from_world=camera_from_world,
                        k=k,
                    )
                )
    hand = links_world[HAND_LINK]
    bar = [
        hand[:3, :3] @ np.array([0.0, s * HAND_HALF_WIDTH_M, 0.03]) + hand[:3, 3] for s in (-1, 1)
    ]
    segments.append(
        _segment_primitive(
            bar[0],
            bar[1],
            radius_m=HAND_RADIUS_M,
            rgb=HAND_RGB,
            camera_from_world=camera_from_world,
            k=k,
        )
    )
    for name, outward in zip(_FINGER_LINKS, (1.0, -1.0), strict=True):
        finger = links_world[name]
        root = finger[:3, :3] @ np.array([0.0, outward * FINGER_BODY_OFFSET_M, 0.0]) + finger[:3, 3]
        tip = root + finger[:3, :3] @ np.array([0.0, 0.0, FINGER_LENGTH_M])
        segments.append(
            _segment_primitive(
                root,
                tip,
                radius_m=FINGER_RADIUS_M,
                rgb=HAND_RGB,
                camera_from_world=camera_from_world,
                k=k,
            )
        )
    scene_count = len(primitives)
    primitives += [segment for segment in segments if segment is not None]

    def paint_order(i: int) -> tuple[bool, float, int]:
        return (on_hand and i >= scene_count, -primitives[i].depth, i)

    order = sorted(range(len(primitives)), key=paint_order)
    for index in order:
        item = primitives[index]
        if item.thickness == 0:
            cv2.fillConvexPoly(image, item.points, item.rgb, lineType=cv2.LINE_AA, shift=_SHIFT)
        else:
            cv2.polylines(
                image,
                [item.points],
                isClosed=False,
                color=item.rgb,
                thickness=item.thickness,
                lineType=cv2.LINE_AA,
                shift=_SHIFT,
            )
    noise = rng.normal(0.0, SENSOR_NOISE_STD, size=image.shape)
    return np.clip(np.rint(image + noise), 0, 255).astype(np.uint8)


def _encode(rgb: UInt8Array, *, compressed: bool, stamps: Stamps, frame_id: str) -> ImageMessage:
    """An ImageMessage holding ``rgb`` (H, W, 3) as JPEG or as raw rgb8 rows."""
    quality = JPEG_QUALITY if compressed else None
    return ImageMessage.from_rgb(rgb, stamps=stamps, frame_id=frame_id, jpeg_quality=quality)


def image_topic(view: str, *, compressed: bool) -> str:
    """Default image topic of a camera view."""
    base = f"/camera/{view}/image_raw"
    return f"{base}/compressed" if compressed else base


def camera_info_topic(view: str) -> str:
    """Default camera-info topic of a camera view."""
    return f"/camera/{view}/camera_info"


def optical_frame(view: str) -> str:
    """Optical frame id of a camera view."""
    return f"{view}_optical_frame"


def policy_metadata() -> PolicyMetadata:
    """The ``actfovea.policy`` record of the scripted log."""
    return PolicyMetadata(
        control_hz=CONTROL_HZ,
        action_space=ActionSpace.EE_DELTA,
        position_scale_m=POSITION_SCALE_M,
        rotation_scale_rad=ROTATION_SCALE_RAD,
        gripper_index=GRIPPER_INDEX,
        ee_link=EE_LINK,
        chunk_horizon=CHUNK_HORIZON,
        replan_steps=REPLAN_STEPS,
        instruction=INSTRUCTION,
        source="scripted",
    )


def _transform(parent: str, child: str, pose: FloatArray) -> TransformMessage:
    return TransformMessage(
        stamps=Stamps(log_ns=T0_NS, publish_ns=T0_NS, header_ns=T0_NS),
        parent_frame=parent,
        child_frame=child,
        translation=frozen_array(pose[:3, 3]),
        rotation_xyzw=frozen_array(matrix_to_quaternion_xyzw(pose[:3, :3])),
    )


def _urdf_text() -> str:
    """The shipped Panda URDF."""
    return resources.files("actfovea_replay").joinpath(*URDF_RESOURCE).read_text(encoding="utf-8")


def _topic_types(*, compressed: bool) -> dict[str, str]:
    """Topic -> ROS type of every topic of the log, in declaration order."""
    topics: dict[str, str] = {
        ROBOT_DESCRIPTION_TOPIC: "std_msgs/msg/String",
        TF_STATIC_TOPIC: "tf2_msgs/msg/TFMessage",
    }
    for view in VIEWS:
        topics[image_topic(view, compressed=compressed)] = (
            "sensor_msgs/msg/CompressedImage" if compressed else "sensor_msgs/msg/Image"
        )
        topics[camera_info_topic(view)] = "sensor_msgs/msg/CameraInfo"
    topics[JOINT_STATES_TOPIC] = "sensor_msgs/msg/JointState"
    topics[EE_POSE_TOPIC] = "geometry_msgs/msg/PoseStamped"
    topics[ACTION_CHUNK_TOPIC] = "trajectory_msgs/msg/JointTrajectory"
    topics[ACTION_TOPIC] = "std_msgs/msg/Float32MultiArray"
    return topics


class _Events:
    """Messages collected out of order and written in (log time, emission order) order."""

    def __init__(self) -> None:
        self._items: list[tuple[int, int, str, Message, int]] = []

    def emit(self, topic: str, message: Message, *, log_ns: int, publish_ns: int) -> None:
        """Queue ``message`` on ``topic`` with its recorder clocks [ns]."""
        self._items.append((log_ns, len(self._items), topic, message, publish_ns))

    def in_log_order(self) -> list[tuple[str, Message, int, int]]:
        """(topic, message, log_ns, publish_ns) sorted by log time, ties in emission order."""
        ordered = sorted(self._items, key=lambda item: (item[0], item[1]))
        return [(topic, message, log_ns, pub) for log_ns, _, topic, message, pub in ordered]


def _emit_proprioception(
    events: _Events,
    kinematics: MujocoKinematics,
    q_ticks: FloatArray,
    joint_names: tuple[str, ...],
) -> None:
    """/joint_states and /ee_pose at JOINT_STATE_PER_CONTROL samples per control period."""
    js_q, js_v = _joint_samples(q_ticks)
    js_tcp = kinematics.link_poses(js_q, EE_LINK)
    sample_period = CONTROL_PERIOD_NS // JOINT_STATE_PER_CONTROL
    for i in range(js_q.shape[0]):
        stamp = T0_NS + i * sample_period
        positions = np.concatenate([js_q[i], js_q[i, N_ARM_JOINTS:]])  # finger 2 mimics finger 1
        velocities = np.concatenate([js_v[i], js_v[i, N_ARM_JOINTS:]])
        js_stamps = Stamps(
            log_ns=stamp + JOINT_STATE_LOG_LATENCY_NS,
            publish_ns=stamp + JOINT_STATE_PUBLISH_LATENCY_NS,
            header_ns=stamp,
        )
        events.emit(
            JOINT_STATES_TOPIC,
            JointStateMessage(
                stamps=js_stamps,
                names=joint_names,
                positions=frozen_array(positions),
                velocities=frozen_array(velocities),
            ),
            log_ns=js_stamps.log_ns,
            publish_ns=stamp + JOINT_STATE_PUBLISH_LATENCY_NS,
        )
        pose_stamps = Stamps(
            log_ns=stamp + EE_POSE_LOG_LATENCY_NS,
            publish_ns=stamp + EE_POSE_PUBLISH_LATENCY_NS,
            header_ns=stamp,
        )
        events.emit(
            EE_POSE_TOPIC,
            PoseMessage(
                stamps=pose_stamps,
                frame_id=BASE_FRAME,
                position=frozen_array(js_tcp[i, :3, 3]),
                orientation_xyzw=frozen_array(matrix_to_quaternion_xyzw(js_tcp[i, :3, :3])),
            ),
            log_ns=pose_stamps.log_ns,
            publish_ns=stamp + EE_POSE_PUBLISH_LATENCY_NS,
        )


def _emit_cameras(
    events: _Events,
    scene: _Scene,
    links_world: Mapping[str, FloatArray],
    *,
    step: int,
    cameras: Mapping[str, FloatArray],
    k: FloatArray,
    image_size: int,
    compressed: bool,
    rng: np.random.Generator,
) -> None:
    """Tick ``step``'s image and camera info of every view (``cameras``: view -> world pose)."""
    stamp = T0_NS + step * CONTROL_PERIOD_NS
    stamps = Stamps(
        log_ns=stamp + CAMERA_LOG_LATENCY_NS,
        publish_ns=stamp + CAMERA_PUBLISH_LATENCY_NS,
        header_ns=stamp,
    )
    publish_ns = stamp + CAMERA_PUBLISH_LATENCY_NS
    for view in VIEWS:
        rgb = _render_view(
            scene, cameras[view], k, image_size, links_world, on_hand=view == "wrist", rng=rng
        )
        frame_id = optical_frame(view)
        events.emit(
            image_topic(view, compressed=compressed),
            _encode(rgb, compressed=compressed, stamps=stamps, frame_id=frame_id),
            log_ns=stamps.log_ns,
            publish_ns=publish_ns,
        )
        info = CameraInfoMessage(
            stamps=stamps,
            frame_id=frame_id,
            width=image_size,
            height=image_size,
            k=frozen_array(k),
            distortion_model="plumb_bob",
            distortion=frozen_array(np.zeros(5)),
        )
        events.emit(camera_info_topic(view), info, log_ns=stamps.log_ns, publish_ns=publish_ns)


def _emit_policy(
    events: _Events, *, step: int, action: FloatArray, chunk: FloatArray | None
) -> None:
    """Tick ``step``'s chunk (when one is queried at this step) and executed action."""
    stamp = T0_NS + step * CONTROL_PERIOD_NS
    if chunk is not None:
        events.emit(
            ACTION_CHUNK_TOPIC,
            ActionChunkMessage(
                stamps=Stamps(
                    log_ns=stamp + CHUNK_LOG_DELAY_NS,
                    publish_ns=stamp + CHUNK_PUBLISH_DELAY_NS,
                    header_ns=stamp,
                ),
                actions=frozen_array(chunk),
                conditioning_stamp_ns=stamp,
                time_from_start_ns=tuple(j * CONTROL_PERIOD_NS for j in range(CHUNK_HORIZON)),
            ),
            log_ns=stamp + CHUNK_LOG_DELAY_NS,
            publish_ns=stamp + CHUNK_PUBLISH_DELAY_NS,
        )
    events.emit(
        ACTION_TOPIC,
        ActionMessage(
            stamps=Stamps(
                log_ns=stamp + ACTION_LOG_DELAY_NS, publish_ns=stamp + ACTION_PUBLISH_DELAY_NS
            ),
            action=frozen_array(action),
        ),
        log_ns=stamp + ACTION_LOG_DELAY_NS,
        publish_ns=stamp + ACTION_PUBLISH_DELAY_NS,
    )


def write_scripted_log(
    path: Path,
    log_format: LogFormat = LogFormat.MCAP,
    *,
    seed: int = 0,
    steps: int = 60,
    image_size: int = 128,
    compressed: bool = True,
) -> ScriptedTruth:
    """Write the scripted reach log to ``path`` and return what was generated.

    Args:
        path: the log to write (a ``.mcap``/``.bag`` file, or a directory for rosbag2); replaced
            if it exists.
        log_format: container format.
        seed: seeds every random draw (scene jitter, table texture, chunk tails, sensor noise).
        steps: control steps (executed actions), at least ``MIN_STEPS``.
        image_size: width = height of both cameras' images [px], at least ``MIN_IMAGE_SIZE``.
        compressed: JPEG ``CompressedImage`` on ``.../image_raw/compressed`` if True, else raw
            rgb8 ``Image`` on ``.../image_raw``.

    Raises:
        ValueError: ``steps`` or ``image_size`` is too small.

    The output depends only on the arguments (and the library versions), never on the clock.
    """
    if steps < MIN_STEPS:
        msg = f"steps must be at least {MIN_STEPS}, got {steps}"
        raise ValueError(msg)
    if image_size < MIN_IMAGE_SIZE:
        msg = f"image_size must be at least {MIN_IMAGE_SIZE} px, got {image_size}"
        raise ValueError(msg)
    rng = np.random.default_rng(seed)
    urdf = _urdf_text()
    kinematics = make_kinematics(urdf, source="panda.urdf")
    if not isinstance(kinematics, MujocoKinematics):  # pragma: no cover - default backend
        msg = "the scripted log needs Jacobians (the mujoco kinematics backend)"
        raise TypeError(msg)
    joint_names = tuple(spec.name for spec in kinematics.description.joints if spec.is_moving)

    scene = _make_scene(rng)
    motion = _solve_motion(kinematics, scene, steps)
    query_steps, chunks = _chunks(motion.actions, rng)
    k = pinhole_k(image_size)
    world_from_agentview = look_at(AGENTVIEW_EYE_WORLD, AGENTVIEW_TARGET_WORLD, (0.0, 0.0, 1.0))
    hand_from_wrist = look_at(WRIST_EYE_HAND, WRIST_TARGET_HAND, WRIST_UP_HAND)
    links = kinematics.forward_kinematics(motion.q[:steps], [*_ARM_CHAIN, *_FINGER_LINKS])
    links_world = {name: scene.world_from_base @ poses for name, poses in links.items()}
    tcp_world = scene.world_from_base @ motion.tcp[:steps]
    agentview_tcp_px = project(k, _inverse(world_from_agentview), tcp_world[:, :3, 3])

    events = _Events()
    urdf_message = TextMessage(stamps=Stamps(log_ns=T0_NS, publish_ns=T0_NS), text=urdf)
    events.emit(ROBOT_DESCRIPTION_TOPIC, urdf_message, log_ns=T0_NS, publish_ns=T0_NS)
    tf_static = (
        _transform(WORLD_FRAME, BASE_FRAME, scene.world_from_base),
        _transform(WORLD_FRAME, optical_frame("agentview"), world_from_agentview),
        _transform(HAND_LINK, optical_frame("wrist"), hand_from_wrist),
    )
    events.emit(TF_STATIC_TOPIC, tf_static, log_ns=T0_NS, publish_ns=T0_NS)
    _emit_proprioception(events, kinematics, motion.q, joint_names)
    chunk_of_step = dict(zip(query_steps, chunks, strict=True))
    for step in range(steps):
        frame_links = {name: poses[step] for name, poses in links_world.items()}
        cameras = {
            "agentview": world_from_agentview,
            "wrist": frame_links[HAND_LINK] @ hand_from_wrist,
        }
        _emit_cameras(
            events,
            scene,
            frame_links,
            step=step,
            cameras=cameras,
            k=k,
            image_size=image_size,
            compressed=compressed,
            rng=rng,
        )
        _emit_policy(events, step=step, action=motion.actions[step], chunk=chunk_of_step.get(step))

    topics = _topic_types(compressed=compressed)
    counts = dict.fromkeys(topics, 0)
    policy = policy_metadata()
    with open_writer(path, log_format) as writer:
        for topic, type_name in topics.items():
            writer.add_topic(topic, type_name)
        writer.set_metadata(POLICY_METADATA_NAME, policy.to_record())
        for topic, message, log_ns, publish_ns in events.in_log_order():
            writer.write(topic, message, log_ns=log_ns, publish_ns=publish_ns)
            counts[topic] += 1

    return ScriptedTruth(
        path=path,
        log_format=log_format,
        seed=seed,
        steps=steps,
        image_size=image_size,
        compressed=compressed,
        control_hz=CONTROL_HZ,
        t0_ns=T0_NS,
        control_period_ns=CONTROL_PERIOD_NS,
        views=VIEWS,
        topics=MappingProxyType(topics),
        message_counts=MappingProxyType(counts),
        chunk_query_steps=query_steps,
        policy=policy,
        joint_names=joint_names,
        joint_positions=frozen_array(
            np.concatenate([motion.q, motion.q[:, N_ARM_JOINTS:]], axis=1)
        ),
        tcp_positions=frozen_array(motion.tcp[:, :3, 3]),
        actions=frozen_array(motion.actions),
        chunks=frozen_array(chunks),
        ik_max_error_m=motion.ik_max_error_m,
        world_from_base=frozen_array(scene.world_from_base),
        world_from_agentview=frozen_array(world_from_agentview),
        hand_from_wrist=frozen_array(hand_from_wrist),
        camera_k=frozen_array(k),
        cube_center_world=frozen_array(scene.cube_center),
        agentview_tcp_px=frozen_array(agentview_tcp_px),
    )


def default_out(log_format: LogFormat) -> Path:
    """The default output path of ``main`` for a format (``sample_logs/...``)."""
    return DEFAULT_OUT.parent / _DEFAULT_OUT_NAMES[log_format]


def main(argv: Sequence[str] | None = None) -> int:
    """Command line: regenerate the sample log (``--help`` lists the options)."""
    parser = argparse.ArgumentParser(
        prog="python -m actfovea_replay.samples.scripted",
        description="Write the scripted Panda reach sample log (deterministic).",
    )
    parser.add_argument(
        "--out", type=Path, default=None, help=f"output path (default {DEFAULT_OUT} for mcap)"
    )
    parser.add_argument(
        "--format",
        dest="log_format",
        choices=[f.value for f in LogFormat],
        default=LogFormat.MCAP.value,
        help="container format (default mcap)",
    )
    parser.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    parser.add_argument("--steps", type=int, default=60, help="control steps (default 60)")
    args = parser.parse_args(argv)
    log_format = LogFormat(args.log_format)
    out: Path = args.out if args.out is not None else default_out(log_format)
    try:
        truth = write_scripted_log(out, log_format, seed=args.seed, steps=args.steps)
    except ValueError as err:
        parser.error(str(err))
    counts = ", ".join(f"{topic}={n}" for topic, n in truth.message_counts.items())
    print(f"wrote {truth.path} ({truth.log_format.value}, {truth.steps} steps): {counts}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
