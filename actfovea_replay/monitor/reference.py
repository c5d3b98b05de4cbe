"""The kinematic reference: projected contact center c_t and motion corridor Gamma_t (pure).

Paper, "Action-Conditioned Foveation and Consistency Monitoring": "With calibrated joints,
current and action-extrapolated configurations are mapped by forward kinematics to gripper pinch
centers and projected through the camera model. When strict projection is unavailable, the
implementation uses constant-velocity Cartesian extrapolation or the previous tracked center
together with an image-plane direction inferred from joint changes, velocity, and the previous
action."

:class:`KinematicReference` is online state: one :meth:`KinematicReference.update` per control
step. Frames: FK poses are in the URDF root (robot base) frame; ``ee_delta`` actions move the
tcp in that frame (robosuite/LIBERO OSC convention); cameras are posed in the world frame.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Mapping
from dataclasses import dataclass, field
from enum import StrEnum

import cv2
import numpy as np
from numpy.typing import NDArray

from actfovea_replay.model.episode import Step
from actfovea_replay.model.policy import LIBERO_GRIPPER_INDEX, ActionSpace
from actfovea_replay.monitor.context import CameraModel, MonitorContext
from actfovea_replay.monitor.silhouette import (
    Capsule,
    JointSegment,
    capsule_table,
    chain_capsules,
    chain_reach_m,
    robot_capsules,
    table_endpoints_world,
)
from actfovea_replay.settings.monitor import ReferenceConfig

F64 = NDArray[np.float64]


class ReferenceSource(StrEnum):
    """How c_t was obtained at a step (strict projection first, then the paper's fallbacks)."""

    FORWARD_KINEMATICS = "fk"
    EE_POSE = "ee_pose"
    EXTRAPOLATED = "extrapolated"  # constant-velocity Cartesian extrapolation
    TRACKED = "tracked"  # previous tracked center + image-plane direction
    NONE = "none"


#: Integer codes of :class:`ReferenceSource` for the flat step table.
SOURCE_CODES = {source: code for code, source in enumerate(ReferenceSource)}


@dataclass(frozen=True, slots=True, kw_only=True, eq=False)
class ViewReference:
    """One camera's reference at one step.

    ``contact_px`` is c_t (NaN pair when unprojectable), ``corridor_px`` the projected tcp path
    Gamma_t (N, 2) starting at c_t, ``predicted_shift_px`` the image displacement of c_t since the
    previous step, and ``expected_motion_px`` how far image content should move since the previous
    step given the robot's motion (the camera's own motion for arm-mounted cameras, the robot's
    visible keypoints for all cameras). ``depth_m`` is the tcp depth along the optical axis.
    """

    view: str
    contact_px: F64
    corridor_px: F64
    predicted_shift_px: F64
    expected_motion_px: float
    depth_m: float
    in_view: bool
    source: ReferenceSource
    robot_px: F64 = field(default_factory=lambda: np.zeros((0, 2)))
    # The robot's silhouette as image capsules (M, 5): x0, y0, x1, y1, radius (px).
    silhouette_px: F64 = field(default_factory=lambda: np.zeros((0, 5)))
    # The tcp in the world frame (m); NaN when unknown.
    tcp_world_m: F64 = field(default_factory=lambda: np.full(3, np.nan))
    # The predicted tcp path of the chunk in force, (N, 3) world frame (m): what Gamma_t projects.
    corridor_world_m: F64 = field(default_factory=lambda: np.zeros((0, 3)))
    # T_world_optical of the camera at this step (None: not calibrated or not placed).
    world_from_optical: F64 | None = None


@dataclass(frozen=True, slots=True, kw_only=True, eq=False)
class ReferenceState:
    """The robot-level reference at one step (base frame unless named otherwise).

    ``tcp_motion_m`` is the measured tcp displacement since the previous step, ``executed_motion``
    the previous step's executed action mapped to metres with the action-to-motion gain, so
    action-proprioception agreement compares the two.
    """

    tcp_base: F64 | None
    tcp_motion_m: F64 | None
    executed_motion_m: F64 | None
    gain_m: float | None
    gain_estimated: bool
    robot_moving: bool
    views: Mapping[str, ViewReference] = field(default_factory=dict)


def project_points(
    camera: CameraModel,
    world_from_optical: F64,
    points_world: F64,
    *,
    optical_from_world: F64 | None = None,
) -> F64:
    """Pixels (N, 2) of world points through the pinhole + distortion model; NaN behind camera.

    ``optical_from_world``: the inverse of ``world_from_optical`` when the caller has it already
    (it projects several point sets through one pose per step).
    """
    inverse = (
        np.linalg.inv(world_from_optical) if optical_from_world is None else optical_from_world
    )
    return _project(camera_lens(camera), np.asarray(inverse, dtype=np.float64), points_world)


#: A camera's intrinsics as :func:`_project` takes them: K, and the distortion coefficients
#: (None when there are none or all are zero: the pinhole model).
Lens = tuple[F64, F64 | None]


def camera_lens(camera: CameraModel) -> Lens:
    """The :data:`Lens` of ``camera``."""
    distortion = np.asarray(camera.distortion, dtype=np.float64)
    has_distortion = bool(distortion.size and np.any(distortion != 0))
    return np.asarray(camera.k, dtype=np.float64), distortion if has_distortion else None


def _project(lens: Lens, optical_from_world: F64, points_world: F64) -> F64:
    """:func:`project_points` with the camera's lens and the pose's inverse given."""
    k, distortion = lens
    points = np.asarray(points_world, dtype=np.float64).reshape(-1, 3)
    in_camera = points @ optical_from_world[:3, :3].T + optical_from_world[:3, 3]
    front = in_camera[:, 2] > 1e-3
    if distortion is None and front.all():
        # Every point in front (the usual case): the selection below would copy them all.
        homogeneous = in_camera @ k.T
        all_front: F64 = homogeneous[:, :2] / homogeneous[:, 2:3]
        return all_front
    pixels = np.full((points.shape[0], 2), np.nan)
    if not front.any():
        return pixels
    if distortion is not None:
        projected, _ = cv2.projectPoints(
            in_camera[front].reshape(-1, 1, 3), np.zeros(3), np.zeros(3), k, distortion
        )
        pixels[front] = projected.reshape(-1, 2)
    else:
        homogeneous = in_camera[front] @ k.T
        pixels[front] = homogeneous[:, :2] / homogeneous[:, 2:3]
    return pixels


def _largest_visible_motion(now: F64, before: F64, width: int, height: int) -> float | None:
    """The largest image displacement (px) of the links visible now (finite then and now, and
    inside the image now); None when there is none.

    ``np.linalg.norm(now[v] - before[v], axis=1).max()`` on Python floats: numpy's norm of a
    2-wide row is the square root of its two squares added, which is what this computes.
    """
    largest: float | None = None
    for (x, y), (x_then, y_then) in zip(now.tolist(), before.tolist(), strict=True):
        finite = math.isfinite(x) and math.isfinite(y)
        if not (finite and math.isfinite(x_then) and math.isfinite(y_then)):
            continue
        if not (0 <= x < width and 0 <= y < height):
            continue
        dx, dy = x - x_then, y - y_then
        distance = math.sqrt(dx * dx + dy * dy)
        if largest is None or distance > largest:
            largest = distance
    return largest


class KinematicReference:
    """Online kinematic reference: call :meth:`update` once per control step."""

    def __init__(self, context: MonitorContext, config: ReferenceConfig) -> None:
        self.context = context
        self.config = config
        policy = context.policy
        self.gripper_index = (
            policy.gripper_index if policy.gripper_index is not None else LIBERO_GRIPPER_INDEX
        )
        self.action_space = policy.action_space or ActionSpace.EE_DELTA
        self._known_gain = policy.position_scale_m
        self._gain_samples: deque[tuple[F64, F64]] = deque(maxlen=config.gain_samples)
        self._gain_estimate: float | None = None
        self._previous_tcp: F64 | None = None
        self._previous_action: F64 | None = None
        self._previous_keypoints: dict[str, F64] = {}
        self._previous_camera: dict[str, F64] = {}
        self._previous_contact: dict[str, F64] = {}
        self._previous_shift: dict[str, F64] = {}
        self._link_names: tuple[str, ...] = ()
        self._chain_mask = np.zeros(0, dtype=bool)
        self._capsules: tuple[Capsule, ...] = ()
        # Per view: (camera, grid px, grid points in the optical frame) of _ego_motion_px.
        self._ego_grids: dict[str, tuple[CameraModel, F64, F64]] = {}
        # Per view: the last camera pose and its inverse (a fixed camera keeps its pose, so
        # the inverse is computed once instead of once per projection).
        self._inverse_poses: dict[str, tuple[bytes, F64]] = {}
        # Per view: (camera, its lens), built once.
        self._lenses: dict[str, tuple[CameraModel, Lens]] = {}
        kinematics = context.kinematics
        if kinematics is not None:
            self._link_names = tuple(kinematics.link_names)
            self._joint_columns = tuple(kinematics.joint_names)
            chain = set(self._tcp_chain())
            self._chain_mask = np.array([link in chain for link in self._link_names])
            self._capsules = robot_capsules(
                context.urdf_xml or "",
                self._link_names,
                self._chain_capsules(),
                context.mesh_capsules,
            )
        # The capsules as arrays, for link poses in the order of _link_names (FK's order).
        self._capsule_table = capsule_table(self._capsules, self._link_names)

    @property
    def capsules(self) -> tuple[Capsule, ...]:
        """The robot's silhouette capsules (link frames): chain, primitives and meshes."""
        return self._capsules

    def _tcp_chain(self) -> tuple[str, ...]:
        """The links from the root to the tcp (the arm), without the gripper's fingers."""
        kinematics = self.context.kinematics
        assert kinematics is not None
        description = kinematics.description
        joints = {spec.name: spec for spec in description.joints}
        chain: list[str] = []
        link = self.context.tcp_link
        while link is not None:
            chain.append(link)
            joint = description.link_parent_joint.get(link)
            link = joints[joint].parent if joint is not None and joint in joints else None
        queryable = set(self._link_names)
        return tuple(name for name in reversed(chain) if name in queryable)

    def _chain_capsules(self) -> tuple[Capsule, ...]:
        """The arm's body along its kinematic chain (:func:`chain_capsules`), its radius
        ``reference.link_radius_reach_ratio`` times the reach from root to tcp."""
        kinematics = self.context.kinematics
        assert kinematics is not None
        segments = tuple(
            JointSegment(parent=joint.parent, child=joint.child, offset_m=joint.origin[:3, 3])
            for joint in kinematics.description.joints
        )
        chain = self._tcp_chain()
        reach = chain_reach_m(segments, chain)
        if reach <= 0.0:
            return ()
        return chain_capsules(
            segments, self._link_names, chain, self.config.link_radius_reach_ratio * reach
        )

    # -- gain ------------------------------------------------------------------------------------

    @property
    def gain_m(self) -> float | None:
        """Metres of tcp motion per unit ``ee_delta`` action: the log's, else the estimate."""
        return self._known_gain if self._known_gain is not None else self._gain_estimate

    @property
    def gain_estimated(self) -> bool:
        """True when :attr:`gain_m` was regressed from the log (no ``position_scale_m``)."""
        return self._known_gain is None and self._gain_estimate is not None

    def _learn_gain(self, action: F64, motion: F64) -> None:
        """Least-squares gain through the origin over the first moving steps (Eq. 1 actions)."""
        if self._known_gain is not None or len(self._gain_samples) >= self.config.gain_samples:
            return
        if float(np.linalg.norm(action)) < self.config.gain_min_action:
            return
        self._gain_samples.append((action, motion))
        if len(self._gain_samples) >= self.config.gain_min_samples:
            actions = np.stack([a for a, _ in self._gain_samples])
            motions = np.stack([m for _, m in self._gain_samples])
            denominator = float(np.sum(actions * actions))
            if denominator > 0:
                self._gain_estimate = max(float(np.sum(actions * motions)) / denominator, 0.0)

    # -- kinematics ------------------------------------------------------------------------------

    def _joint_vector(self, step: Step) -> F64 | None:
        joint_state = step.joint_state
        if joint_state is None or not joint_state.valid or self.context.kinematics is None:
            return None
        index = {name: i for i, name in enumerate(joint_state.names)}
        q = np.zeros(len(self._joint_columns))
        for column, name in enumerate(self._joint_columns):
            position = index.get(name)
            if position is None:
                kinematics = self.context.kinematics
                spec = kinematics.description.joint(name)
                if spec.mimic is None and spec.is_moving:
                    return None  # an arm joint is missing: FK would be wrong
                continue
            q[column] = float(joint_state.positions[position])
        return q

    def _fk(self, q: F64) -> dict[str, F64]:
        kinematics = self.context.kinematics
        assert kinematics is not None
        links = list(self._link_names)
        poses = kinematics.forward_kinematics(q[None, :], links)
        return {link: pose[0] for link, pose in poses.items()}

    def _tcp_from_pose(self, step: Step) -> F64 | None:
        pose = step.ee_pose
        if pose is None:
            return None
        from actfovea_replay.model.calibration import transform_matrix

        return transform_matrix(pose.position, pose.orientation_xyzw)

    # -- corridor ----------------------------------------------------------------------------

    def _remaining_actions(self, step: Step) -> F64 | None:
        chunk = step.chunk
        if chunk is None:
            return None
        offset = step.index - chunk.query_step
        actions = np.asarray(chunk.message.actions, dtype=np.float64)
        if offset < 0 or offset >= actions.shape[0]:
            return None
        return actions[offset : offset + self.config.corridor_steps]

    def _corridor_base(self, step: Step, tcp: F64, q: F64 | None, velocity: F64 | None) -> F64:
        """The tcp path predicted from the chunk in force, (N, 3) in the base frame."""
        start = tcp[:3, 3]
        remaining = self._remaining_actions(step)
        gain = self.gain_m
        if remaining is not None and self.action_space is ActionSpace.EE_DELTA and gain:
            deltas = remaining[:, :3] * gain
            return np.vstack([start, start + np.cumsum(deltas, axis=0)])
        joint_actions = self.action_space in (ActionSpace.JOINT_DELTA, ActionSpace.JOINT_POSITION)
        if (
            remaining is not None
            and joint_actions
            and q is not None
            and self.context.kinematics is not None
        ):
            kinematics = self.context.kinematics
            count = len(self._joint_columns)
            motion = remaining[:, : min(count, remaining.shape[1])]
            targets = np.repeat(q[None, :], motion.shape[0], axis=0)
            if self.action_space is ActionSpace.JOINT_DELTA:
                targets[:, : motion.shape[1]] = q[: motion.shape[1]] + np.cumsum(motion, axis=0)
            else:
                targets[:, : motion.shape[1]] = motion
            assert self.context.tcp_link is not None
            path = kinematics.link_poses(targets, self.context.tcp_link)[:, :3, 3]
            return np.vstack([start, path])
        if velocity is not None:
            # Constant-velocity Cartesian extrapolation (the paper's first fallback).
            steps = np.arange(1, self.config.corridor_steps + 1, dtype=np.float64)[:, None]
            return np.vstack([start, start + steps * velocity])
        return start[None, :]

    # -- per view ----------------------------------------------------------------------------

    def _camera_pose(self, camera: CameraModel, poses: Mapping[str, F64] | None) -> F64 | None:
        world_from_base = np.asarray(self.context.world_from_base)
        if not camera.on_robot_link:
            return np.asarray(camera.parent_from_optical)
        if poses is None or camera.parent_frame not in poses:
            return None
        return world_from_base @ poses[camera.parent_frame] @ np.asarray(camera.parent_from_optical)

    def _ego_grid(self, camera: CameraModel) -> tuple[F64, F64]:
        """The virtual 3 x 3 grid of :meth:`_ego_motion_px` (pixels, and its points at
        ``reference.ego_depth_m`` in the optical frame); fixed per camera, so built once."""
        cached = self._ego_grids.get(camera.view)
        if cached is not None and cached[0] is camera:
            return cached[1], cached[2]
        depth = self.config.ego_depth_m
        k = np.asarray(camera.k)
        us = np.linspace(0.2, 0.8, 3) * camera.width
        vs = np.linspace(0.2, 0.8, 3) * camera.height
        grid = np.array([[u, v] for v in vs for u in us])
        rays = np.column_stack(
            [(grid[:, 0] - k[0, 2]) / k[0, 0], (grid[:, 1] - k[1, 2]) / k[1, 1], np.ones(9)]
        )
        points_optical = rays * depth
        self._ego_grids[camera.view] = (camera, grid, points_optical)
        return grid, points_optical

    def _ego_motion_px(
        self,
        camera: CameraModel,
        previous: F64,
        current: F64,
        *,
        optical_from_current: F64 | None = None,
    ) -> float:
        """Mean image shift of a virtual fronto-parallel grid seen by a moving camera."""
        grid, points_optical = self._ego_grid(camera)
        points_world = points_optical @ previous[:3, :3].T + previous[:3, 3]
        inverse = np.linalg.inv(current) if optical_from_current is None else optical_from_current
        moved = _project(self._lens(camera), np.asarray(inverse, dtype=np.float64), points_world)
        shift = np.linalg.norm(moved - grid, axis=1)
        if not np.isfinite(shift).any():
            return 0.0
        # Without NaN, np.nanmean is the plain mean (the same sum over the same count).
        return float(shift.mean()) if not np.isnan(shift).any() else float(np.nanmean(shift))

    def update(self, step: Step) -> ReferenceState:
        """The reference at step t (uses the state of steps < t for motions and fallbacks)."""
        config = self.config
        world_from_base = np.asarray(self.context.world_from_base)
        q = self._joint_vector(step)
        poses = self._fk(q) if q is not None else None
        tcp: F64 | None = None
        source = ReferenceSource.NONE
        if poses is not None and self.context.tcp_link in poses:
            tcp = poses[self.context.tcp_link]
            source = ReferenceSource.FORWARD_KINEMATICS
        else:
            tcp = self._tcp_from_pose(step)
            if tcp is not None:
                source = ReferenceSource.EE_POSE
        action = np.asarray(step.action.action, dtype=np.float64)
        tcp_motion: F64 | None = None
        executed: F64 | None = None
        if tcp is not None and self._previous_tcp is not None:
            tcp_motion = tcp[:3, 3] - self._previous_tcp[:3, 3]
            if self._previous_action is not None and self.action_space is ActionSpace.EE_DELTA:
                self._learn_gain(self._previous_action[:3], tcp_motion)
                if self.gain_m is not None:
                    executed = self._previous_action[:3] * self.gain_m
        velocity = tcp_motion
        if tcp is None and self._previous_tcp is not None and self._previous_velocity is not None:
            # Constant-velocity Cartesian extrapolation of the last known tcp.
            tcp = self._previous_tcp.copy()
            tcp[:3, 3] = tcp[:3, 3] + self._previous_velocity
            source = ReferenceSource.EXTRAPOLATED
            velocity = self._previous_velocity
        keypoints: F64 | None = None
        self._capsules_world = None
        if poses is not None:
            # The link poses in the world frame, once for the keypoints and the capsules: one
            # stacked matmul, the same numbers as world_from_base @ pose link by link.
            world_poses = np.matmul(world_from_base, np.stack(list(poses.values())))
            keypoints = world_poses[:, :3, 3]
            self._capsules_world = table_endpoints_world(self._capsule_table, world_poses)
        moving = tcp_motion is not None and bool(np.linalg.norm(tcp_motion) > config.rest_motion_m)
        if q is not None and self._previous_q is not None:
            moving = moving or bool(np.max(np.abs(q - self._previous_q)) > config.rest_joint_rad)
        views: dict[str, ViewReference] = {}
        corridor_world: F64 | None = None
        if tcp is not None:
            corridor_base = self._corridor_base(step, tcp, q, velocity)
            corridor_world = corridor_base @ world_from_base[:3, :3].T + world_from_base[:3, 3]
        for view in self.context.views:
            views[view] = self._view_reference(
                view=view,
                poses=poses,
                corridor_world=corridor_world,
                keypoints_world=keypoints,
                source=source,
                have_tcp=tcp is not None,
            )
        self._previous_velocity = velocity
        self._previous_tcp = tcp
        self._previous_q = q
        self._previous_action = action[: min(3, action.shape[0])]
        return ReferenceState(
            tcp_base=tcp,
            tcp_motion_m=tcp_motion,
            executed_motion_m=executed,
            gain_m=self.gain_m,
            gain_estimated=self.gain_estimated,
            robot_moving=moving,
            views=views,
        )

    def record_executed(self, action: F64) -> None:
        """Replace the last step's executed action (online: it is decided after the step)."""
        array = np.asarray(action, dtype=np.float64)
        self._previous_action = array[: min(3, array.shape[0])]

    _previous_velocity: F64 | None = None
    _previous_q: F64 | None = None

    def _view_reference(
        self,
        *,
        view: str,
        poses: Mapping[str, F64] | None,
        corridor_world: F64 | None,
        keypoints_world: F64 | None,
        source: ReferenceSource,
        have_tcp: bool,
    ) -> ViewReference:
        camera = self.context.cameras.get(view)
        camera_pose = self._camera_pose(camera, poses) if camera is not None else None
        if camera is None or camera_pose is None or corridor_world is None or not have_tcp:
            return self._fallback_view(view)
        optical_from_world = self._inverse_pose(view, camera_pose)
        lens = self._lens(camera)
        pixels = _project(lens, optical_from_world, corridor_world)
        contact = pixels[0]
        depth_vector = optical_from_world[:3, :3] @ corridor_world[0] + optical_from_world[:3, 3]
        depth = float(depth_vector[2])
        corridor = pixels[np.isfinite(pixels).all(axis=1)]
        previous_contact = self._previous_contact.get(view)
        shift = contact - previous_contact if previous_contact is not None else np.full(2, np.nan)
        expected = 0.0
        previous_camera = self._previous_camera.get(view)
        if camera.on_robot_link and previous_camera is not None:
            expected = self._ego_motion_px(
                camera, previous_camera, camera_pose, optical_from_current=optical_from_world
            )
        keypoints = np.zeros((0, 2))
        if keypoints_world is not None:
            keypoints = _project(lens, optical_from_world, keypoints_world)
        moving_links = keypoints
        if (
            keypoints_world is not None
            and not camera.on_robot_link
            and self.config.fixed_cameras_ignore_fingers
            and self._chain_mask.shape[0] == keypoints.shape[0]
            and self._chain_mask.any()
        ):
            moving_links = keypoints[self._chain_mask]
        if keypoints_world is not None:
            previous_keypoints = self._previous_keypoints.get(view)
            if previous_keypoints is not None and previous_keypoints.shape == moving_links.shape:
                moved = _largest_visible_motion(
                    moving_links, previous_keypoints, camera.width, camera.height
                )
                if moved is not None:
                    expected = max(expected, moved)
            self._previous_keypoints[view] = moving_links
        elif np.isfinite(shift).all():
            expected = max(expected, float(np.linalg.norm(shift)))
        self._previous_camera[view] = camera_pose
        if np.isfinite(contact).all():
            self._previous_contact[view] = contact
            self._previous_shift[view] = shift
        in_view = bool(
            np.isfinite(contact).all()
            and 0 <= contact[0] < camera.width
            and 0 <= contact[1] < camera.height
        )
        return ViewReference(
            view=view,
            contact_px=contact,
            corridor_px=corridor,
            predicted_shift_px=shift,
            expected_motion_px=expected,
            depth_m=depth,
            in_view=in_view,
            source=source,
            robot_px=keypoints,
            silhouette_px=self._silhouette(camera, camera_pose, optical_from_world),
            tcp_world_m=np.asarray(corridor_world[0], dtype=np.float64),
            corridor_world_m=np.asarray(corridor_world, dtype=np.float64),
            world_from_optical=np.asarray(camera_pose, dtype=np.float64),
        )

    _capsules_world: tuple[F64, F64, F64] | None = None

    def _lens(self, camera: CameraModel) -> Lens:
        """The camera's :data:`Lens`, built on its first use."""
        cached = self._lenses.get(camera.view)
        if cached is None or cached[0] is not camera:
            cached = self._lenses[camera.view] = (camera, camera_lens(camera))
        return cached[1]

    def _inverse_pose(self, view: str, camera_pose: F64) -> F64:
        """inv(camera_pose), reused while the view's pose stays bit for bit the same."""
        pose = np.asarray(camera_pose, dtype=np.float64)
        key = pose.tobytes()
        cached = self._inverse_poses.get(view)
        if cached is not None and cached[0] == key:
            return cached[1]
        inverse: F64 = np.asarray(np.linalg.inv(pose), dtype=np.float64)
        self._inverse_poses[view] = (key, inverse)
        return inverse

    def _silhouette(self, camera: CameraModel, camera_pose: F64, optical_from_world: F64) -> F64:
        """The robot's capsules in this camera: (M, 5) rows x0, y0, x1, y1, radius px
        (``optical_from_world`` = inv(camera_pose))."""
        if self._capsules_world is None or self._capsules_world[0].shape[0] == 0:
            return np.zeros((0, 5))
        starts, ends, radii = self._capsules_world
        mid = (starts + ends) / 2
        depth = mid @ optical_from_world[2, :3] + optical_from_world[2, 3]
        lens = self._lens(camera)
        a = _project(lens, optical_from_world, starts)
        b = _project(lens, optical_from_world, ends)
        focal = float(np.asarray(camera.k)[0, 0])
        radius_px = np.where(depth > 1e-3, radii * focal / np.maximum(depth, 1e-3), np.nan)
        rows: F64 = np.column_stack([a, b, radius_px])
        keep = np.isfinite(rows).all(axis=1) & (np.abs(rows[:, :4]) < 1e5).all(axis=1)
        kept: F64 = rows[keep]
        return kept

    def _fallback_view(self, view: str) -> ViewReference:
        """Previous tracked center moved by the last image-plane direction (paper's fallback)."""
        previous = self._previous_contact.get(view)
        shift = self._previous_shift.get(view)
        if previous is None:
            nan2 = np.full(2, np.nan)
            return ViewReference(
                view=view,
                contact_px=nan2,
                corridor_px=np.zeros((0, 2)),
                predicted_shift_px=nan2,
                expected_motion_px=float("nan"),
                depth_m=float("nan"),
                in_view=False,
                source=ReferenceSource.NONE,
            )
        step_shift = shift if shift is not None and np.isfinite(shift).all() else np.zeros(2)
        contact = previous + step_shift
        steps = np.arange(0, self.config.corridor_steps + 1, dtype=np.float64)[:, None]
        self._previous_contact[view] = contact
        return ViewReference(
            view=view,
            contact_px=contact,
            corridor_px=contact + steps * step_shift,
            predicted_shift_px=step_shift,
            expected_motion_px=float(np.linalg.norm(step_shift)),
            depth_m=float("nan"),
            in_view=True,
            source=ReferenceSource.TRACKED,
        )
