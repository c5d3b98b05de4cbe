"""Topic roles: what each logged topic means to the method."""

from __future__ import annotations

from dataclasses import dataclass
from enum import StrEnum


class Role(StrEnum):
    """The role a topic plays (docs/log-format.md lists the default topic of each)."""

    ROBOT_DESCRIPTION = "robot_description"
    TF_STATIC = "tf_static"
    JOINT_STATES = "joint_states"
    EE_POSE = "ee_pose"
    ACTION_CHUNK = "action_chunk"
    ACTION = "action"
    CAMERA_IMAGE = "camera_image"
    CAMERA_INFO = "camera_info"


@dataclass(frozen=True, slots=True, order=True)
class RoleKey:
    """A role, qualified by the camera view for the per-camera roles."""

    role: Role
    view: str | None = None

    def __str__(self) -> str:
        return f"{self.role.value}[{self.view}]" if self.view else self.role.value


PER_CAMERA_ROLES = frozenset({Role.CAMERA_IMAGE, Role.CAMERA_INFO})
