"""The canonical episode: a time-ordered sequence of control steps (pure: no I/O).

Step t is the t-th executed action (the ``action`` role); its time ``t_ns`` is that message's log
time. For each step the model holds the latest message of every other role whose log time is <=
``t_ns``: per camera the frame, the joint state, the end-effector pose and the action chunk in
force (paper Eq. 1: the chunk A_t whose prefix is being executed).

:class:`EpisodeBuilder` does this one message at a time, so the same code serves an online
monitor (push messages as they arrive) and an offline reader (push a whole log).
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field, replace
from enum import StrEnum
from types import MappingProxyType

from actfovea_replay.model.calibration import Calibration
from actfovea_replay.model.messages import (
    ActionChunkMessage,
    ActionMessage,
    ImageMessage,
    JointStateMessage,
    Message,
    PoseMessage,
)
from actfovea_replay.model.policy import PolicyMetadata
from actfovea_replay.model.roles import Role, RoleKey


@dataclass(frozen=True, slots=True, kw_only=True, eq=False)
class ChunkInForce:
    """The action chunk being executed at a step, and the step at which it was received.

    ``query_step`` is the index of the first step executed after the chunk arrived, so the action
    executed at step t should be ``actions[t - query_step]`` while ``t - query_step < H``.
    """

    query_step: int
    message: ActionChunkMessage


@dataclass(frozen=True, slots=True, kw_only=True, eq=False)
class Step:
    """One control step: the executed action and the latest message of every other role."""

    index: int
    t_ns: int
    action: ActionMessage
    chunk: ChunkInForce | None
    joint_state: JointStateMessage | None
    ee_pose: PoseMessage | None
    images: Mapping[str, ImageMessage | None]
    invalid_reasons: tuple[str, ...] = ()

    @property
    def valid(self) -> bool:
        """False when the step's proprioception must not be trusted (see ``invalid_reasons``)."""
        return not self.invalid_reasons


class PublishClock(StrEnum):
    """What the publish-time clock of a topic really holds."""

    ABSENT = "absent"  # the format has none (ROS 1 bag, rosbag2 sqlite3)
    EQUALS_LOG = "equals_log_time"  # present but a copy of log time (recorder did not know it)
    DISTINCT = "distinct"  # a real send time


@dataclass(frozen=True, slots=True, kw_only=True)
class ClockReport:
    """Which of the three clocks a topic really carries, and how header stamps relate to log time.

    ``header_lag_*_ns`` are statistics of log time minus header stamp (positive: the stamp is older
    than the recording time), ``None`` without header stamps.
    """

    publish: PublishClock
    header: bool
    header_lag_median_ns: int | None = None
    header_lag_max_ns: int | None = None
    header_non_monotonic: int = 0


@dataclass(frozen=True, slots=True, kw_only=True, eq=False)
class Episode:
    """A whole log as control steps, plus its calibration and policy metadata."""

    name: str
    steps: tuple[Step, ...]
    views: tuple[str, ...]
    calibration: Calibration
    policy: PolicyMetadata
    clocks: Mapping[RoleKey, ClockReport] = field(default_factory=dict)

    @property
    def duration_ns(self) -> int:
        """Log time from the first to the last executed action."""
        return self.steps[-1].t_ns - self.steps[0].t_ns if self.steps else 0


class EpisodeBuilder:
    """Turns a log-time-ordered stream of (role, message) into steps, one message at a time."""

    def __init__(self, views: Iterable[str], *, keep_images: bool = True) -> None:
        """``keep_images=False`` keeps each frame's stamps and size but not its payload."""
        self._views = tuple(views)
        self._keep_images = keep_images
        self._latest_images: dict[str, ImageMessage | None] = dict.fromkeys(self._views)
        self._joint_state: JointStateMessage | None = None
        self._ee_pose: PoseMessage | None = None
        self._chunk: ChunkInForce | None = None
        self._step_count = 0

    @property
    def step_count(self) -> int:
        """Steps emitted so far."""
        return self._step_count

    def push(self, key: RoleKey, message: Message) -> Step | None:
        """Consume one message; returns the new step when ``message`` is an executed action."""
        if key.role is Role.CAMERA_IMAGE and isinstance(message, ImageMessage):
            if key.view in self._latest_images and key.view is not None:
                self._latest_images[key.view] = message
        elif key.role is Role.JOINT_STATES and isinstance(message, JointStateMessage):
            self._joint_state = message
        elif key.role is Role.EE_POSE and isinstance(message, PoseMessage):
            self._ee_pose = message
        elif key.role is Role.ACTION_CHUNK and isinstance(message, ActionChunkMessage):
            self._chunk = ChunkInForce(query_step=self._step_count, message=message)
        elif key.role is Role.ACTION and isinstance(message, ActionMessage):
            return self._emit(message)
        return None

    def _emit(self, action: ActionMessage) -> Step:
        reasons: list[str] = []
        if self._joint_state is not None and self._joint_state.invalid_reason is not None:
            reasons.append(f"joint state: {self._joint_state.invalid_reason}")
        images = dict(self._latest_images)
        if not self._keep_images:
            # Keep stamps and sizes for step tables; drop payloads so a whole episode stays small.
            images = {
                view: None if image is None else replace(image, data=b"")
                for view, image in images.items()
            }
        step = Step(
            index=self._step_count,
            t_ns=action.stamps.log_ns,
            action=action,
            chunk=self._chunk,
            joint_state=self._joint_state,
            ee_pose=self._ee_pose,
            images=MappingProxyType(images),
            invalid_reasons=tuple(reasons),
        )
        self._step_count += 1
        return step
