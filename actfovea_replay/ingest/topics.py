"""Topic roles: from a topic map (``--topics`` or ``<stem>.topics.yaml``) or detected by type.

Detection takes a contract default name first (docs/log-format.md), then a message type where
exactly one topic carries it. A role that stays ambiguous is left unassigned with a hint, never
guessed.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path

from actfovea_replay.errors import ConfigError, UsageError
from actfovea_replay.ingest.convert import CONVERTERS, normalize_type_name
from actfovea_replay.ingest.readers.base import ChannelInfo
from actfovea_replay.model.roles import Role, RoleKey
from actfovea_replay.schemas import validate
from actfovea_replay.textfiles import TextFileError, parse_yaml, read_text

# The log contract's default topic per single-topic role.
DEFAULT_TOPICS: dict[Role, str] = {
    Role.ROBOT_DESCRIPTION: "/robot_description",
    Role.TF_STATIC: "/tf_static",
    Role.JOINT_STATES: "/joint_states",
    Role.EE_POSE: "/ee_pose",
    Role.ACTION_CHUNK: "/policy/action_chunk",
    Role.ACTION: "/policy/action",
}

# Trailing topic segments that name an image stream rather than the camera.
_IMAGE_SUFFIXES = frozenset(
    {
        "image_raw",
        "image",
        "image_color",
        "image_rect",
        "image_rect_color",
        "compressed",
        "color",
        "rgb",
        "camera_info",
        "calibration",
    }
)
_COMPRESSED_TYPES = frozenset({"sensor_msgs/msg/CompressedImage", "foxglove.CompressedImage"})


@dataclass(frozen=True, slots=True, kw_only=True)
class CameraTopics:
    """The topics of one camera view."""

    image: str
    info: str | None = None


@dataclass(frozen=True, slots=True, kw_only=True)
class TopicMap:
    """A parsed topic map; ``None`` values mean "not in this log", absent keys mean "detect"."""

    roles: Mapping[Role, str | None] = field(default_factory=dict)
    cameras: Mapping[str, CameraTopics] | None = None
    source: str = "detected"

    @classmethod
    def load(cls, path: Path) -> TopicMap:
        """Read and validate a topic map YAML file."""
        try:
            document = parse_yaml(read_text(path))
        except TextFileError as err:
            msg = f"cannot read topic map: {err}"
            raise ConfigError(msg, file=path.name) from err
        document = {} if document is None else document
        validate(document, "topic_map", file=path.name)
        roles = {Role(key): value for key, value in document.items() if key != "cameras"}
        cameras = None
        if "cameras" in document:
            cameras = {
                view: CameraTopics(image=spec["image"], info=spec.get("info"))
                for view, spec in document["cameras"].items()
            }
        return cls(roles=roles, cameras=cameras, source=f"topic map {path.name}")


@dataclass(frozen=True, slots=True, kw_only=True)
class RoleAssignment:
    """Which topic plays which role; ``notes`` explain ambiguities and ignored duplicates."""

    topic_roles: Mapping[str, RoleKey]
    source: str
    notes: tuple[str, ...] = ()

    def topic_of(self, role: Role, view: str | None = None) -> str | None:
        """The topic playing ``role`` (for ``view``), if any."""
        key = RoleKey(role, view)
        return next((topic for topic, k in self.topic_roles.items() if k == key), None)

    @property
    def views(self) -> tuple[str, ...]:
        """Camera views with an image topic, sorted."""
        return tuple(
            sorted(
                {
                    k.view
                    for k in self.topic_roles.values()
                    if k.role is Role.CAMERA_IMAGE and k.view
                }
            )
        )


def view_name(topic: str) -> str:
    """The camera of a topic: ``/camera/agentview/image_raw/compressed`` -> ``agentview``."""
    segments = [s for s in topic.split("/") if s]
    while segments and segments[-1] in _IMAGE_SUFFIXES:
        segments.pop()
    return segments[-1] if segments else "camera"


def _of_types(channels: Mapping[str, ChannelInfo], role: Role) -> list[str]:
    accepted = set(CONVERTERS[role])
    return [t for t, c in channels.items() if normalize_type_name(c.type_name) in accepted]


def assign_roles(
    channels: Mapping[str, ChannelInfo],
    topic_map: TopicMap | None = None,
    *,
    prefer_raw_images: bool = True,
    log_name: str = "",
) -> RoleAssignment:
    """Assign topics to roles; raises :class:`UsageError` if the map names absent topics."""
    topic_map = topic_map or TopicMap()
    _check_map_topics(channels, topic_map, log_name)
    roles: dict[str, RoleKey] = {}
    notes: list[str] = []
    # The map first, then the contract's default names, then types: a topic named for one role
    # (/policy/action) is never claimed by type for another (a Float32MultiArray chunk).
    undecided = []
    for role, default in DEFAULT_TOPICS.items():
        if role in topic_map.roles:
            chosen = topic_map.roles[role]
        elif default in channels:
            # The contract's name wins even with a wrong type, so the type error names it.
            chosen = default
        else:
            undecided.append(role)
            continue
        if chosen is not None:
            roles[chosen] = RoleKey(role)
    for role in undecided:
        chosen = _detect_single(channels, role, DEFAULT_TOPICS[role], roles, notes)
        if chosen is not None:
            roles[chosen] = RoleKey(role)
    if topic_map.cameras is not None:
        for view, spec in sorted(topic_map.cameras.items()):
            roles[spec.image] = RoleKey(Role.CAMERA_IMAGE, view)
            if spec.info is not None:
                roles[spec.info] = RoleKey(Role.CAMERA_INFO, view)
    else:
        _detect_cameras(channels, roles, notes, prefer_raw_images=prefer_raw_images)
    return RoleAssignment(topic_roles=roles, source=topic_map.source, notes=tuple(notes))


def _check_map_topics(channels: Mapping[str, ChannelInfo], topic_map: TopicMap, log: str) -> None:
    named = [t for t in topic_map.roles.values() if t is not None]
    for spec in (topic_map.cameras or {}).values():
        named.extend(t for t in (spec.image, spec.info) if t is not None)
    missing = [t for t in named if t not in channels]
    if missing:
        msg = (
            f"{topic_map.source} names topic(s) {missing} that the log lacks; "
            f"the log has {sorted(channels)}"
        )
        raise UsageError(msg, file=log or None, topic=missing[0])


def _detect_single(
    channels: Mapping[str, ChannelInfo],
    role: Role,
    default: str,
    taken: Mapping[str, RoleKey],
    notes: list[str],
) -> str | None:
    candidates = [t for t in _of_types(channels, role) if t not in taken]
    if role in (Role.ROBOT_DESCRIPTION, Role.TF_STATIC):
        # Strings and transforms are too common to take by type alone: match the name's tail.
        tail = default.rsplit("/", 1)[-1]
        named = [t for t in candidates if t.rsplit("/", 1)[-1] == tail]
        return named[0] if len(named) == 1 else None
    if role is Role.ACTION_CHUNK:
        # A stamped JointTrajectory is unambiguous where several float arrays are not.
        stamped = [
            t
            for t in candidates
            if normalize_type_name(channels[t].type_name) == "trajectory_msgs/msg/JointTrajectory"
        ]
        candidates = stamped if len(stamped) == 1 else candidates
    if len(candidates) == 1:
        return candidates[0]
    if len(candidates) > 1:
        notes.append(
            f"{role.value}: several candidate topics {sorted(candidates)}; "
            f"name one in a topic map (--topics FILE, key '{role.value}')"
        )
    return None


def _detect_cameras(
    channels: Mapping[str, ChannelInfo],
    roles: dict[str, RoleKey],
    notes: list[str],
    *,
    prefer_raw_images: bool,
) -> None:
    images: dict[str, list[str]] = {}
    for topic in _of_types(channels, Role.CAMERA_IMAGE):
        images.setdefault(view_name(topic), []).append(topic)
    infos: dict[str, list[str]] = {}
    for topic in _of_types(channels, Role.CAMERA_INFO):
        infos.setdefault(view_name(topic), []).append(topic)
    for view, topics in sorted(images.items()):

        def rank(topic: str) -> tuple[bool, str]:
            compressed = normalize_type_name(channels[topic].type_name) in _COMPRESSED_TYPES
            return (compressed if prefer_raw_images else not compressed, topic)

        ordered = sorted(topics, key=rank)
        roles[ordered[0]] = RoleKey(Role.CAMERA_IMAGE, view)
        for other in ordered[1:]:
            notes.append(f"camera {view}: using {ordered[0]}, ignoring {other}")
        view_infos = sorted(infos.get(view, []))
        if view_infos:
            roles[view_infos[0]] = RoleKey(Role.CAMERA_INFO, view)
