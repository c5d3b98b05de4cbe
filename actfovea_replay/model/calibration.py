"""Camera calibration and static transforms (pure).

Extrinsics follow REP-103/REP-105: a camera's optical frame has +z forward, +x right, +y down. A
transform ``parent -> child`` maps points from the child frame into the parent frame.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from enum import StrEnum

import numpy as np

from actfovea_replay.model.messages import (
    CameraInfoMessage,
    FloatArray,
    TransformMessage,
    frozen_array,
)
from actfovea_replay.model.robot_geometry import MeshGeometry


def quaternion_xyzw_to_matrix(quaternion_xyzw: FloatArray) -> FloatArray:
    """Rotation matrix (3, 3) of a unit quaternion given as (x, y, z, w); normalizes first."""
    x, y, z, w = np.asarray(quaternion_xyzw, dtype=np.float64) / np.linalg.norm(quaternion_xyzw)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def matrix_to_quaternion_xyzw(rotation: FloatArray) -> FloatArray:
    """Unit quaternion (x, y, z, w), w >= 0, of a (3, 3) rotation matrix (Shepperd's method)."""
    m = np.asarray(rotation, dtype=np.float64)
    trace = float(m[0, 0] + m[1, 1] + m[2, 2])
    if trace > 0.0:
        s = 2.0 * math.sqrt(trace + 1.0)
        q = [(m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s, s / 4]
    elif m[0, 0] > m[1, 1] and m[0, 0] > m[2, 2]:
        s = 2.0 * math.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2])
        q = [s / 4, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s, (m[2, 1] - m[1, 2]) / s]
    elif m[1, 1] > m[2, 2]:
        s = 2.0 * math.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2])
        q = [(m[0, 1] + m[1, 0]) / s, s / 4, (m[1, 2] + m[2, 1]) / s, (m[0, 2] - m[2, 0]) / s]
    else:
        s = 2.0 * math.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1])
        q = [(m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, s / 4, (m[1, 0] - m[0, 1]) / s]
    quaternion = np.asarray(q, dtype=np.float64)
    quaternion = quaternion / np.linalg.norm(quaternion)
    result: FloatArray = -quaternion if quaternion[3] < 0 else quaternion
    return result


def transform_matrix(translation: FloatArray, rotation_xyzw: FloatArray) -> FloatArray:
    """Homogeneous transform (4, 4) from a translation (3,) in m and a quaternion (x, y, z, w)."""
    matrix = np.eye(4)
    matrix[:3, :3] = quaternion_xyzw_to_matrix(rotation_xyzw)
    matrix[:3, 3] = translation
    return matrix


class ExtrinsicsSource(StrEnum):
    """Where a camera's pose came from."""

    TF_STATIC = "tf_static"
    MISSING = "missing"


@dataclass(frozen=True, slots=True, kw_only=True, eq=False)
class CameraIntrinsics:
    """Pinhole model: K (3, 3) in pixels for an image of ``width`` x ``height``, plus distortion."""

    width: int
    height: int
    k: FloatArray
    distortion_model: str
    distortion: FloatArray

    @classmethod
    def from_camera_info(cls, info: CameraInfoMessage) -> CameraIntrinsics:
        """The intrinsics of a CameraInfo message."""
        return cls(
            width=info.width,
            height=info.height,
            k=info.k,
            distortion_model=info.distortion_model,
            distortion=info.distortion,
        )


@dataclass(frozen=True, slots=True, kw_only=True, eq=False)
class CameraExtrinsics:
    """Pose of a camera's optical frame in ``parent_frame``: T_parent_optical (4, 4).

    ``parent_frame`` is the world frame for fixed cameras and a robot link for cameras mounted on
    the arm (wrist cameras), whose world pose then follows that link's forward kinematics.
    """

    optical_frame: str
    parent_frame: str
    on_robot_link: bool
    parent_from_optical: FloatArray
    source: ExtrinsicsSource


@dataclass(frozen=True, slots=True, kw_only=True, eq=False)
class CameraCalibration:
    """Everything known about one camera view."""

    view: str
    optical_frame: str
    intrinsics: CameraIntrinsics | None
    extrinsics: CameraExtrinsics | None


@dataclass(frozen=True, slots=True, kw_only=True, eq=False)
class Calibration:
    """Cameras, the robot's base pose in the world and its URDF (``None`` where not logged),
    with the capsules fitted to the URDF's meshes that could be loaded (``meshes``)."""

    cameras: Mapping[str, CameraCalibration]
    world_frame: str
    base_frame: str | None
    world_from_base: FloatArray | None
    urdf_xml: str | None
    urdf_source: str
    meshes: MeshGeometry = field(default_factory=MeshGeometry)


class StaticTransformTree:
    """The /tf_static tree: composes chains of static transforms (pure, no ROS dependency)."""

    def __init__(self, transforms: Iterable[TransformMessage]) -> None:
        self._parent_of: dict[str, tuple[str, FloatArray]] = {}
        for transform in transforms:
            self._parent_of[transform.child_frame] = (
                transform.parent_frame,
                transform_matrix(transform.translation, transform.rotation_xyzw),
            )

    @property
    def frames(self) -> frozenset[str]:
        """Every frame named as a parent or a child."""
        parents = {parent for parent, _ in self._parent_of.values()}
        return frozenset(parents | set(self._parent_of))

    def chain_to_root(self, frame: str) -> list[tuple[str, FloatArray]]:
        """[(ancestor, T_ancestor_frame), ...] from the direct parent up to the tree's root."""
        chain: list[tuple[str, FloatArray]] = []
        accumulated = np.eye(4)
        current = frame
        seen = {frame}
        while current in self._parent_of:
            parent, parent_from_current = self._parent_of[current]
            if parent in seen:  # a cycle: a malformed tree; stop rather than loop forever
                break
            accumulated = parent_from_current @ accumulated
            chain.append((parent, accumulated.copy()))
            seen.add(parent)
            current = parent
        return chain

    def lookup(self, parent: str, child: str) -> FloatArray | None:
        """T_parent_child (4, 4) when ``parent`` is an ancestor of ``child`` (or the same)."""
        if parent == child:
            return np.eye(4)
        for ancestor, transform in self.chain_to_root(child):
            if ancestor == parent:
                return transform
        return None


def resolve_camera_extrinsics(
    tree: StaticTransformTree,
    *,
    optical_frame: str,
    world_frame: str,
    robot_links: frozenset[str],
) -> CameraExtrinsics | None:
    """The camera's pose relative to the nearest robot link, else to the world frame.

    Walking up from the optical frame, the first ancestor that is a URDF link makes the camera
    arm-mounted (its pose moves with that link); otherwise the camera is fixed in ``world_frame``.
    """
    for ancestor, transform in tree.chain_to_root(optical_frame):
        if ancestor in robot_links:
            return CameraExtrinsics(
                optical_frame=optical_frame,
                parent_frame=ancestor,
                on_robot_link=True,
                parent_from_optical=frozen_array(transform),
                source=ExtrinsicsSource.TF_STATIC,
            )
        if ancestor == world_frame:
            return CameraExtrinsics(
                optical_frame=optical_frame,
                parent_frame=world_frame,
                on_robot_link=False,
                parent_from_optical=frozen_array(transform),
                source=ExtrinsicsSource.TF_STATIC,
            )
    return None
