"""The MuJoCo tabletop environment: :class:`TabletopEnv` (reset/step -> Observation).

Usage::

    from actfovea_replay.sim import SimConfig, TabletopEnv
    env = TabletopEnv(SimConfig(robot="panda", task="pick_place", seed=3, image_size=128))
    obs = env.reset()                  # Observation at step 0
    result = env.step(action)          # (7,) action -> StepResult(observation, success, done)
    env.close()

Frames: *world* (floor z = 0, +z up), the robot *base* frame (URDF root link; its pose in the
world is :attr:`TabletopEnv.world_from_base`), camera *optical* frames (REP-103: +z forward, +x
right, +y down). Time: :attr:`TabletopEnv.time_ns` is simulated time since the episode started
(step k is at ``k * control_period_ns``); the reset settling period is not counted. Nothing
reads the wall clock, and MuJoCo runs single threaded, so a config fixes every observation bit
for bit.

Grasping is physical: fingers are position-controlled prismatic joints whose pads hold objects
by contact and friction (no welds, no teleporting).
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from typing import Any, Final

os.environ.setdefault("MUJOCO_GL", "egl")  # before mujoco is imported here (if not yet)

import mujoco
import numpy as np
import numpy.typing as npt

from actfovea_replay.kinematics import load_urdf
from actfovea_replay.model.observation import Observation
from actfovea_replay.sim import config as cfgc
from actfovea_replay.sim.config import TASKS, SimConfig
from actfovea_replay.sim.controller import DlsIk, clamp_rotation_lead
from actfovea_replay.sim.render import OffscreenRenderer
from actfovea_replay.sim.robots import TABLE_TOP_Z_M, RobotSpec, get_robot, robot_urdf
from actfovea_replay.sim.scene import (
    MARKER_GROUP,
    SceneLayout,
    build_spec,
    joint_velocity_limits,
    rotvec_to_matrix,
    sample_layout,
)

__all__ = ["VIEWS", "StepResult", "TabletopEnv", "TaskObjects"]

FloatArray = npt.NDArray[np.float64]
UInt8Array = npt.NDArray[np.uint8]

VIEWS: Final = ("agentview", "wrist")
"""Camera views, in observation order."""
OPTICAL_FROM_MUJOCO_CAMERA: Final = np.diag([1.0, -1.0, -1.0])
"""Rotation from a MuJoCo camera frame (-z forward, +y up) to the REP-103 optical frame."""
ACTION_DIM: Final = 7
"""[dx, dy, dz, drx, dry, drz, gripper]."""


@dataclass(frozen=True, slots=True, kw_only=True, eq=False)
class StepResult:
    """Result of one control step: the new observation, task success and episode end."""

    observation: Observation
    success: bool
    done: bool
    """``success`` or the step limit reached."""


@dataclass(frozen=True, slots=True, kw_only=True)
class TaskObjects:
    """Ground truth of what the instruction refers to (for tests and benchmarks only).

    ``object_*``: the object to manipulate (body ``object_body``); ``target_*``: the target
    plate (body ``target_body``; present in every task, referred to only by ``pick_place``);
    ``distractors``: labels of the other objects and plates. RGB in 0..1.
    """

    object_label: str
    object_color: str
    object_shape: str
    object_rgb: tuple[float, float, float]
    object_body: str
    target_label: str
    target_color: str
    target_rgb: tuple[float, float, float]
    target_body: str
    distractors: tuple[str, ...]


def _pose(rot: FloatArray, pos: FloatArray) -> FloatArray:
    out = np.eye(4)
    out[:3, :3] = rot
    out[:3, 3] = pos
    return out


def _inverse(pose: FloatArray) -> FloatArray:
    out = np.eye(4)
    out[:3, :3] = pose[:3, :3].T
    out[:3, 3] = -pose[:3, :3].T @ pose[:3, 3]
    return out


class TabletopEnv:
    """A randomized MuJoCo tabletop with a URDF robot, two cameras and a LIBERO controller.

    Args:
        config: the :class:`SimConfig` (robot, task, seed, image size, ...).

    Episode ``k`` (the k-th :meth:`reset`, from 0) is drawn from
    ``numpy.random.default_rng([config.seed, k])``; the scene of episode 0 is built at
    construction, so :attr:`instruction` etc. are available before the first reset.
    """

    def __init__(self, config: SimConfig | None = None) -> None:
        self._config = config if config is not None else SimConfig()
        self._robot: RobotSpec = get_robot(self._config.robot)
        self._urdf = robot_urdf(self._robot)
        description = load_urdf(self._urdf, source=self._robot.urdf_file)
        self._joint_names = tuple(j.name for j in description.joints if j.is_moving)
        self._actuated_names = description.joint_names
        self._renderer: OffscreenRenderer | None = None
        self._episode = -1
        self._built_for: int | None = None
        self._step = 0
        self._build(0)

    # ------------------------------------------------------------------ construction

    def _build(self, episode: int, seed: int | None = None) -> None:
        cfg, robot = self._config, self._robot
        rng = np.random.default_rng([cfg.seed if seed is None else seed, episode])
        self._layout: SceneLayout = sample_layout(rng, robot, randomize=cfg.randomize)
        spec = build_spec(
            robot,
            self._urdf,
            self._layout,
            image_size=cfg.image_size,
            timestep_s=cfg.physics_timestep_s,
            msaa_samples=cfg.msaa_samples,
        )
        self._model: Any = spec.compile()
        self._data: Any = mujoco.MjData(self._model)
        model = self._model
        self._qadr = {n: int(model.joint(n).qposadr[0]) for n in self._joint_names}
        self._arm_qadr = np.array([self._qadr[n] for n in robot.arm_joints], dtype=np.intp)
        self._arm_act = np.array(
            [int(model.actuator(f"act_{n}").id) for n in robot.arm_joints], dtype=np.intp
        )
        self._grip_act = int(model.actuator("act_gripper").id)
        self._tcp_body = int(model.body(robot.tcp_link).id)
        self._hand_body = int(model.body(robot.hand_link).id)
        self._base_body = int(model.body(load_urdf(self._urdf, source="").root_link).id)
        self._finger_bodies = frozenset(int(model.joint(n).bodyid[0]) for n in robot.finger_joints)
        self._cam_ids = {v: int(model.camera(v).id) for v in VIEWS}
        self._object_bodies = [
            int(model.body(f"object{i}").id) for i in range(len(self._layout.objects))
        ]
        self._object_geoms = [
            int(model.geom(f"object{i}_geom").id) for i in range(len(self._layout.objects))
        ]
        self._object_qadr = [
            int(model.joint(f"object{i}_joint").qposadr[0])
            for i in range(len(self._layout.objects))
        ]
        self._home = np.asarray(robot.home_q, dtype=np.float64)
        speeds = joint_velocity_limits(self._urdf)
        self._max_joint_step = np.array(
            [speeds.get(n, math.inf) for n in robot.arm_joints], dtype=np.float64
        ) * (cfgc.JOINT_SPEED_FRACTION * cfg.control_period_ns * 1e-9)
        self._ik = DlsIk(model, robot.arm_joints, robot.tcp_link, self._home, robot.nullspace_gain)
        self._rgb_option: Any = mujoco.MjvOption()
        self._rgb_option.geomgroup[MARKER_GROUP] = 0
        self._marker_option: Any = mujoco.MjvOption()
        for group in range(len(self._marker_option.geomgroup)):
            self._marker_option.geomgroup[group] = int(group == MARKER_GROUP)
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
        if cfg.render:
            self._renderer = OffscreenRenderer(
                model,
                cfg.image_size,
                cfg.image_size,
                shadows=cfg.shadows,
                reflections=cfg.reflections,
            )
        self._built_for = episode
        self._initialize_state()

    def _initialize_state(self) -> None:
        """Home pose, objects at their layout poses, then settle with the gripper open."""
        model, data, robot = self._model, self._data, self._robot
        mujoco.mj_resetData(model, data)
        data.qpos[self._arm_qadr] = self._home
        for name in robot.finger_joints:
            data.qpos[self._qadr[name]] = robot.finger_open_m
        for i, obj in enumerate(self._layout.objects):
            adr = self._object_qadr[i]
            data.qpos[adr : adr + 3] = [obj.xy[0], obj.xy[1], TABLE_TOP_Z_M + obj.half_height]
            data.qpos[adr + 3 : adr + 7] = [math.cos(obj.yaw / 2), 0.0, 0.0, math.sin(obj.yaw / 2)]
        data.ctrl[self._arm_act] = self._home
        data.ctrl[self._grip_act] = robot.finger_open_m
        mujoco.mj_forward(model, data)
        for _ in range(round(cfgc.SETTLE_TIME_S / self._config.physics_timestep_s)):
            mujoco.mj_step(model, data)
        mujoco.mj_forward(model, data)
        self._q_cmd = self._home.copy()
        tcp = self._tcp_base()
        self._target_pos = tcp[:3, 3].copy()
        self._target_rot = tcp[:3, :3].copy()
        self._rest_z = [float(data.xpos[b][2]) for b in self._object_bodies]
        self._step = 0

    # ------------------------------------------------------------------ properties

    @property
    def config(self) -> SimConfig:
        """The configuration."""
        return self._config

    @property
    def robot(self) -> RobotSpec:
        """The :class:`RobotSpec` of the simulated robot."""
        return self._robot

    @property
    def model(self) -> Any:
        """The compiled ``mujoco.MjModel`` of the current episode (read only)."""
        return self._model

    @property
    def data(self) -> Any:
        """The ``mujoco.MjData`` (read it; writing it voids determinism guarantees)."""
        return self._data

    @property
    def instruction(self) -> str:
        """The language instruction, e.g. "pick the red cube and place it on the green plate"."""
        objects, plates = self._layout.objects, self._layout.plates
        return TASKS[self._config.task].instruction.format(
            object=objects[0].label, target=plates[0].label
        )

    @property
    def task_objects(self) -> TaskObjects:
        """Ground truth: which object and plate the instruction means (tests/bench only)."""
        obj, plate = self._layout.objects[0], self._layout.plates[0]
        return TaskObjects(
            object_label=obj.label,
            object_color=obj.color,
            object_shape=obj.shape,
            object_rgb=cfgc.COLOR_PALETTE[obj.color],
            object_body="object0",
            target_label=plate.label,
            target_color=plate.color,
            target_rgb=cfgc.COLOR_PALETTE[plate.color],
            target_body="plate0",
            distractors=tuple(
                [o.label for o in self._layout.objects[1:]]
                + [p.label for p in self._layout.plates[1:]]
            ),
        )

    @property
    def layout(self) -> SceneLayout:
        """The episode's randomized :class:`~actfovea_replay.sim.scene.SceneLayout`."""
        return self._layout

    @property
    def urdf_xml(self) -> str:
        """The robot's URDF text (log it on /robot_description)."""
        return self._urdf

    @property
    def joint_names(self) -> tuple[str, ...]:
        """Every moving URDF joint (arm, then both fingers), URDF order: JointState names."""
        return self._joint_names

    @property
    def actuated_joint_names(self) -> tuple[str, ...]:
        """The URDF's independent joints (mimic finger excluded): kinematics ``q`` columns."""
        return self._actuated_names

    @property
    def views(self) -> tuple[str, ...]:
        """Camera view names: ``("agentview", "wrist")``."""
        return VIEWS

    @property
    def step_count(self) -> int:
        """Control steps taken in this episode."""
        return self._step

    @property
    def time_ns(self) -> int:
        """Simulated time since the episode start [ns] (``step * control_period_ns``)."""
        return self._step * self._config.control_period_ns

    @property
    def world_from_base(self) -> FloatArray:
        """(4, 4) pose of the robot base frame (URDF root link) in the world [m]."""
        return self._body_pose(self._base_body)

    # ------------------------------------------------------------------ geometry

    def _body_pose(self, body: int) -> FloatArray:
        data = self._data
        return _pose(
            np.array(data.xmat[body], dtype=np.float64).reshape(3, 3),
            np.array(data.xpos[body], dtype=np.float64),
        )

    def tcp_pose_world(self) -> FloatArray:
        """(4, 4) simulated tcp pose in the world [m]."""
        return self._body_pose(self._tcp_body)

    def _tcp_base(self) -> FloatArray:
        return _inverse(self.world_from_base) @ self.tcp_pose_world()

    def camera_intrinsics(self, view: str) -> FloatArray:
        """(3, 3) pinhole K [px] of ``view`` (OpenCV convention: pixel (0, 0)'s centre is at
        (0, 0); square pixels, principal point at the image centre, no distortion)."""
        cam = self._cam_ids[self._check_view(view)]
        size = self._config.image_size
        fovy = math.radians(float(self._model.cam_fovy[cam]))
        focal = 0.5 * size / math.tan(0.5 * fovy)
        centre = 0.5 * (size - 1)
        return np.array([[focal, 0.0, centre], [0.0, focal, centre], [0.0, 0.0, 1.0]])

    def camera_extrinsics(self, view: str) -> tuple[str, FloatArray]:
        """(parent frame, (4, 4) T_parent_optical): the REP-103 optical frame of ``view``.

        ``agentview`` is parented to ``"world"``; ``wrist`` to the hand link (e.g.
        ``panda_hand``), in which it is fixed.
        """
        cam = self._cam_ids[self._check_view(view)]
        data = self._data
        world_cam = _pose(
            np.array(data.cam_xmat[cam], dtype=np.float64).reshape(3, 3)
            @ OPTICAL_FROM_MUJOCO_CAMERA,
            np.array(data.cam_xpos[cam], dtype=np.float64),
        )
        if view == "agentview":
            return "world", world_cam
        return self._robot.hand_link, _inverse(self._body_pose(self._hand_body)) @ world_cam

    def camera_pose_world(self, view: str) -> FloatArray:
        """(4, 4) pose of ``view``'s optical frame in the world [m] at the current state."""
        parent, pose = self.camera_extrinsics(view)
        return pose if parent == "world" else self._body_pose(self._hand_body) @ pose

    def project(self, view: str, points_world: npt.ArrayLike) -> FloatArray:
        """(N, 2) pixel coordinates (u right, v down; OpenCV convention) of (N, 3) world points
        through :meth:`camera_intrinsics` and :meth:`camera_extrinsics`."""
        pts = np.atleast_2d(np.asarray(points_world, dtype=np.float64))
        optical = _inverse(self.camera_pose_world(view))
        cam = pts @ optical[:3, :3].T + optical[:3, 3]
        uvw = cam @ self.camera_intrinsics(view).T
        out: FloatArray = uvw[:, :2] / uvw[:, 2:3]
        return out

    def tcp_pixel(self, view: str) -> FloatArray:
        """(2,) projected pixel (u, v) of the simulated tcp in ``view``."""
        out: FloatArray = self.project(view, self.tcp_pose_world()[:3, 3])[0]
        return out

    def _check_view(self, view: str) -> str:
        if view not in self._cam_ids:
            msg = f"unknown view '{view}'; views: {', '.join(VIEWS)}"
            raise KeyError(msg)
        return view

    # ------------------------------------------------------------------ rendering

    def render(self, view: str) -> UInt8Array:
        """(H, W, 3) uint8 RGB image of ``view`` at the current state."""
        if self._renderer is None:
            msg = "rendering is disabled (SimConfig.render=False)"
            raise RuntimeError(msg)
        return self._renderer.render(
            self._data, self._cam_ids[self._check_view(view)], self._rgb_option
        )

    def render_segmentation(
        self, view: str, *, tcp_marker_only: bool = False
    ) -> npt.NDArray[np.int32]:
        """(H, W, 2) int32 MuJoCo segmentation ``[object id, mjtObj type]`` of ``view``
        (``[-1, -1]`` = background). ``tcp_marker_only`` renders only the tcp marker sphere
        (geom ``tcp_marker``), unoccluded, for projection checks."""
        if self._renderer is None:
            msg = "rendering is disabled (SimConfig.render=False)"
            raise RuntimeError(msg)
        option = self._marker_option if tcp_marker_only else self._rgb_option
        return self._renderer.render_segmentation(
            self._data, self._cam_ids[self._check_view(view)], option
        )

    def tcp_marker_centroid(self, view: str) -> FloatArray:
        """(2,) centroid (u, v) [px] of the tcp marker's pixels in the segmentation render of
        ``view``; NaN if the marker is outside the image."""
        seg = self.render_segmentation(view, tcp_marker_only=True)
        marker = int(self._model.geom("tcp_marker").id)
        rows, cols = np.nonzero(
            (seg[..., 0] == marker) & (seg[..., 1] == int(mujoco.mjtObj.mjOBJ_GEOM))
        )
        if rows.size == 0:
            return np.array([np.nan, np.nan])
        return np.array([float(cols.mean()), float(rows.mean())])

    @property
    def shadows_enabled(self) -> bool:
        """Whether the renderer draws shadows (off unless ``SimConfig.shadows``)."""
        return self._renderer is not None and self._renderer.shadows

    # ------------------------------------------------------------------ ground truth

    def object_pose_world(self, index: int = 0) -> FloatArray:
        """(4, 4) world pose of object ``index`` (0 = the task object) [m]. Privileged."""
        return self._body_pose(self._object_bodies[index])

    def target_position_world(self) -> FloatArray:
        """(3,) world position of the target plate's centre (its top surface) [m]. Privileged."""
        plate = self._layout.plates[0]
        return np.array([plate.xy[0], plate.xy[1], TABLE_TOP_Z_M + 2 * cfgc.PLATE_HALF_THICKNESS_M])

    def finger_contacts(self, index: int = 0) -> int:
        """Number of distinct finger bodies touching object ``index``."""
        geom = self._object_geoms[index]
        bodies: set[int] = set()
        data, model = self._data, self._model
        for i in range(int(data.ncon)):
            contact = data.contact[i]
            g1, g2 = int(contact.geom1), int(contact.geom2)
            if geom in (g1, g2):
                other = int(model.geom_bodyid[g2 if g1 == geom else g1])
                if other in self._finger_bodies:
                    bodies.add(other)
        return len(bodies)

    def success(self) -> bool:
        """The task's success predicate at the current state (see :data:`TASKS`)."""
        task = self._config.task
        obj = self.object_pose_world(0)[:3, 3]
        if task == "reach":
            return bool(np.linalg.norm(self.tcp_pose_world()[:3, 3] - obj) < cfgc.REACH_TOLERANCE_M)
        if task == "pick":
            lifted = obj[2] - self._rest_z[0] > cfgc.PICK_LIFT_M
            return bool(lifted and self.finger_contacts(0) >= cfgc.PICK_MIN_FINGER_CONTACTS)
        plate = self.target_position_world()
        inside = float(np.linalg.norm(obj[:2] - plate[:2])) < (
            cfgc.PLATE_RADIUS_M - cfgc.PLACE_INSIDE_MARGIN_M
        )
        resting = abs(obj[2] - (plate[2] + self._layout.objects[0].half_height)) < (
            cfgc.PLACE_REST_TOLERANCE_M
        )
        velocity = np.zeros(6)
        mujoco.mj_objectVelocity(
            self._model,
            self._data,
            int(mujoco.mjtObj.mjOBJ_BODY),
            self._object_bodies[0],
            velocity,
            0,
        )
        slow = float(np.linalg.norm(velocity[3:])) < cfgc.PLACE_MAX_SPEED_M_S
        return bool(inside and resting and slow and self.finger_contacts(0) == 0)

    # ------------------------------------------------------------------ episode

    def reset(self, *, seed: int | None = None) -> Observation:
        """Start the next episode (rebuilding the randomized scene) and observe step 0.

        ``seed`` overrides ``config.seed`` for this and later episodes' draws.
        """
        self._episode += 1
        if seed is not None:
            self._config = _replace_seed(self._config, seed)
        if self._episode != self._built_for or seed is not None:
            self._build(self._episode)
        else:
            self._initialize_state()
        return self.observe()

    def step(self, action: npt.ArrayLike) -> StepResult:
        """Apply one LIBERO 7-D action for one control period and observe the result.

        Args:
            action: (7,) ``[dx, dy, dz, drx, dry, drz, gripper]``, clipped to [-1, 1]; position
                in units of ``position_scale_m`` and rotation (axis-angle) in units of
                ``rotation_scale_rad``, both in the robot base frame; gripper -1 open, +1 closed.
        """
        a = np.asarray(action, dtype=np.float64).reshape(-1)
        if a.shape != (ACTION_DIM,):
            msg = f"action must have shape ({ACTION_DIM},), got {np.shape(action)}"
            raise ValueError(msg)
        a = np.clip(np.nan_to_num(a, nan=0.0), -1.0, 1.0)
        cfg, robot, model, data = self._config, self._robot, self._model, self._data
        measured = self._tcp_base()
        world = self.world_from_base
        target = self._target_pos + a[:3] * cfg.position_scale_m
        target_world = np.clip(
            world[:3, :3] @ target + world[:3, 3],
            cfgc.WORKSPACE_MIN_WORLD_M,
            cfgc.WORKSPACE_MAX_WORLD_M,
        )
        target = world[:3, :3].T @ (target_world - world[:3, 3])
        lead = target - measured[:3, 3]
        dist = float(np.linalg.norm(lead))
        if dist > cfgc.MAX_TARGET_LEAD_M:
            target = measured[:3, 3] + lead * (cfgc.MAX_TARGET_LEAD_M / dist)
        self._target_pos = target
        rot = rotvec_to_matrix(a[3:6] * cfg.rotation_scale_rad) @ self._target_rot
        self._target_rot = clamp_rotation_lead(rot, measured[:3, :3], cfgc.MAX_TARGET_LEAD_RAD)

        goal = self._ik.solve(
            np.array(data.qpos),
            self._q_cmd,
            world[:3, :3] @ self._target_pos + world[:3, 3],
            world[:3, :3] @ self._target_rot,
        )
        delta = goal - self._q_cmd
        overshoot = float(np.max(np.abs(delta) / self._max_joint_step))
        if overshoot > 1.0:  # scale uniformly: keep the joint-space direction of the move
            goal = self._q_cmd + delta / overshoot
        grip = robot.finger_open_m + (robot.finger_closed_m - robot.finger_open_m) * 0.5 * (
            a[6] + 1.0
        )
        data.ctrl[self._grip_act] = grip
        start = self._q_cmd
        n = cfg.substeps
        for k in range(n):
            data.ctrl[self._arm_act] = start + (goal - start) * ((k + 1) / n)
            mujoco.mj_step(model, data)
        mujoco.mj_forward(model, data)  # poses, contacts and cameras of the new qpos
        self._q_cmd = goal
        self._step += 1
        success = self.success()
        done = success or self._step >= cfg.step_limit
        return StepResult(observation=self.observe(), success=success, done=done)

    def observe(self) -> Observation:
        """The :class:`Observation` of the current state (images rendered now)."""
        stamp = self.time_ns
        images: dict[str, UInt8Array] = {}
        if self._renderer is not None:
            images = {view: self.render(view) for view in VIEWS}
        qpos = self._data.qpos
        q = np.array([qpos[self._qadr[n]] for n in self._joint_names], dtype=np.float64)
        fingers = self._robot.finger_joints
        opening = float(qpos[self._qadr[fingers[0]]] + qpos[self._qadr[fingers[1]]])
        return Observation(
            step=self._step,
            t_ns=stamp,
            images=images,
            image_stamps_ns=dict.fromkeys(images, stamp),
            joint_names=self._joint_names,
            joint_positions=q,
            gripper_opening_m=opening,
            tcp_pose_base=self._tcp_base(),
            instruction=self.instruction,
        )

    def close(self) -> None:
        """Free the renderer (idempotent)."""
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    def __enter__(self) -> TabletopEnv:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _replace_seed(config: SimConfig, seed: int) -> SimConfig:
    from dataclasses import replace

    return replace(config, seed=seed)
