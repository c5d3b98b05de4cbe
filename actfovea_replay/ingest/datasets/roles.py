"""Which dataset feature plays which role: a sidecar ``<dataset>.roles.yaml``, a preset
(``--preset``), or detection from the feature names (and ``info`` says what was assumed).

A roles document (YAML, or a preset's dict)::

    cameras: {agentview: image, wrist: wrist_image}    # view -> feature (or a list: first present)
    joint_state: observation.state                     # feature, "feature[a:b]", or a list of
                                                       #   {feature, columns: [a, b], names: [...]}
    ee_pose: {position: "state[0:3]", rotation: "state[3:6]", rotation_format: axis_angle}
    action: actions
    action_chunk: {feature: actfovea.action_chunk, step: actfovea.chunk_step}
    rotate_180: false                                  # turn every frame by 180 degrees
    control_hz: 20                                     # when the data does not say (HDF5)
    robot: panda                                       # or urdf: robot.urdf (beside the sidecar)
    policy: {action_space: ee_delta, position_scale_m: 0.05, gripper_index: 6}
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from actfovea_replay.errors import ConfigError, UsageError
from actfovea_replay.ingest.datasets.episode_data import DatasetError, EpisodeData
from actfovea_replay.model.policy import LIBERO_CONTROL_HZ, PolicyMetadata, PolicyMetadataError
from actfovea_replay.textfiles import TextFileError, parse_yaml, read_text

ROTATION_FORMATS = ("auto", "axis_angle", "quaternion_xyzw", "quaternion_wxyz")
_KEYS = frozenset(
    {
        "cameras",
        "joint_state",
        "ee_pose",
        "action",
        "action_chunk",
        "rotate_180",
        "control_hz",
        "robot",
        "urdf",
        "policy",
    }
)
_VIEW = re.compile(r"^[A-Za-z0-9_-]{1,64}$")
_COLUMNS = re.compile(r"^(?P<feature>.+?)(\[(?P<start>\d*):(?P<stop>\d*)\])?$")

PANDA_ARM_JOINTS = tuple(f"panda_joint{i}" for i in range(1, 8))
_LIBERO_POLICY = {
    "action_space": "ee_delta",
    "position_scale_m": 0.05,
    "rotation_scale_rad": 0.5,
    "gripper_index": 6,
}

#: The shipped presets (``--preset NAME``), in the roles-document form above.
PRESETS: dict[str, dict[str, Any]] = {
    # openpi's LIBERO conversion (physical-intelligence/libero): 256x256 `image` and
    # `wrist_image` (already upright), 8-D `state` = tcp position, axis-angle, two finger
    # values, 7-D end-effector-delta `actions` at 20 Hz. No joints: the pose is the reference.
    "libero": {
        "cameras": {"agentview": "image", "wrist": "wrist_image"},
        "ee_pose": {
            "position": "state[0:3]",
            "rotation": "state[3:6]",
            "rotation_format": "axis_angle",
        },
        "action": "actions",
        "policy": _LIBERO_POLICY,
    },
    # LIBERO's own robomimic-style HDF5 demos: images upside down, Panda joints and tcp pose.
    "libero-hdf5": {
        "cameras": {
            "agentview": ["obs/agentview_rgb", "obs/agentview_image"],
            "wrist": ["obs/eye_in_hand_rgb", "obs/robot0_eye_in_hand_image"],
        },
        "joint_state": [
            {"feature": "obs/joint_states", "names": list(PANDA_ARM_JOINTS)},
            {"feature": "obs/gripper_states", "columns": [0, 1], "names": ["panda_finger_joint1"]},
        ],
        "ee_pose": {"position": "obs/ee_pos", "rotation": "obs/ee_ori", "rotation_format": "auto"},
        "action": "actions",
        "rotate_180": True,
        "control_hz": 20,
        "robot": "panda",
        "policy": _LIBERO_POLICY,
    },
    # Any dataset whose `observation.state` holds joint positions and `action` joint targets.
    "joint-position": {
        "joint_state": "observation.state",
        "action": "action",
        "policy": {"action_space": "joint_position"},
    },
}


@dataclass(frozen=True, slots=True, kw_only=True)
class Columns:
    """Columns ``start:stop`` of a feature (all when ``stop`` is None)."""

    feature: str
    start: int = 0
    stop: int | None = None
    names: tuple[str, ...] = ()

    def text(self) -> str:
        """``feature[a:b]``."""
        if self.start == 0 and self.stop is None:
            return self.feature
        return f"{self.feature}[{self.start}:{'' if self.stop is None else self.stop}]"


@dataclass(frozen=True, slots=True, kw_only=True)
class EePoseSpec:
    """Where the end-effector pose is: position columns, rotation columns and their format."""

    position: Columns
    rotation: Columns
    rotation_format: str = "auto"


@dataclass(frozen=True, slots=True, kw_only=True)
class DatasetRoles:
    """A roles document, parsed (features are checked against an episode by :func:`resolve`)."""

    source: str
    cameras: Mapping[str, tuple[str, ...]] | None = None  # None: every image feature
    joint_state: tuple[Columns, ...] | None = None
    ee_pose: EePoseSpec | None = None
    action: tuple[str, ...] | None = None
    action_chunk: tuple[str, str] | None = None
    rotate_180: bool = False
    control_hz: float | None = None
    robot: str | None = None
    urdf: Path | None = None
    policy: Mapping[str, Any] = field(default_factory=dict)
    detect: bool = False
    """True for detection (no sidecar, no preset): the assumptions are listed."""


@dataclass(frozen=True, slots=True, kw_only=True)
class ResolvedRoles:
    """Roles checked against one episode's features."""

    source: str
    cameras: Mapping[str, str]
    joints: tuple[Columns, ...]
    ee_pose: EePoseSpec | None
    action: str
    action_chunk: tuple[str, str] | None
    rotate_180: bool
    control_hz: float
    robot: str | None
    urdf: Path | None
    policy: Mapping[str, Any]
    assumptions: tuple[str, ...] = ()


def _columns(value: object, *, where: str) -> Columns:
    if isinstance(value, str):
        match = _COLUMNS.match(value.strip())
        if match is None:
            msg = f"{where}: {value!r} is not 'feature' or 'feature[a:b]'"
            raise ConfigError(msg)
        start = int(match.group("start") or 0)
        stop_text = match.group("stop")
        return Columns(
            feature=match.group("feature"), start=start, stop=int(stop_text) if stop_text else None
        )
    if isinstance(value, Mapping):
        unknown = set(value) - {"feature", "columns", "names"}
        if unknown or not isinstance(value.get("feature"), str):
            msg = f"{where}: expected {{feature, columns: [a, b], names: [...]}}"
            raise ConfigError(msg)
        columns = value.get("columns")
        start, stop = 0, None
        if columns is not None:
            if (
                not isinstance(columns, list)
                or len(columns) != 2
                or not all(
                    isinstance(c, int) and not isinstance(c, bool) and c >= 0 for c in columns
                )
                or columns[1] <= columns[0]
            ):
                msg = f"{where}: columns must be [start, stop] with 0 <= start < stop"
                raise ConfigError(msg)
            start, stop = int(columns[0]), int(columns[1])
        names = value.get("names") or []
        if not isinstance(names, list) or not all(isinstance(n, str) for n in names):
            msg = f"{where}: names must be a list of strings"
            raise ConfigError(msg)
        return Columns(feature=value["feature"], start=start, stop=stop, names=tuple(names))
    msg = f"{where}: expected a feature name or a mapping"
    raise ConfigError(msg)


def _alternatives(value: object, *, where: str) -> tuple[str, ...]:
    if isinstance(value, str):
        return (value,)
    if isinstance(value, list) and value and all(isinstance(v, str) for v in value):
        return tuple(value)
    msg = f"{where}: expected a feature name or a list of them"
    raise ConfigError(msg)


def parse_roles(  # noqa: PLR0915 - one check per key
    document: object, *, source: str, base: Path | None = None
) -> DatasetRoles:
    """A roles document (a sidecar's YAML or a preset), checked; :class:`ConfigError` names
    the file and the key."""
    if document is None:
        document = {}
    if not isinstance(document, Mapping):
        msg = f"{source}: a roles document is a mapping"
        raise ConfigError(msg)
    unknown = sorted(set(document) - _KEYS)
    if unknown:
        msg = f"{source}: unknown key(s) {unknown}; known: {sorted(_KEYS)}"
        raise ConfigError(msg)
    cameras = None
    if "cameras" in document:
        raw = document["cameras"]
        if not isinstance(raw, Mapping):
            msg = f"{source}: cameras maps a view name to a feature"
            raise ConfigError(msg)
        cameras = {}
        for view, feature in raw.items():
            if not isinstance(view, str) or not _VIEW.match(view):
                msg = f"{source}: camera view {view!r} is not [A-Za-z0-9_-]+"
                raise ConfigError(msg)
            cameras[view] = _alternatives(feature, where=f"{source}: cameras.{view}")
    joints = None
    if document.get("joint_state") is not None:
        raw_joints = document["joint_state"]
        items = raw_joints if isinstance(raw_joints, list) else [raw_joints]
        joints = tuple(_columns(item, where=f"{source}: joint_state") for item in items)
    ee = None
    if document.get("ee_pose") is not None:
        raw_ee = document["ee_pose"]
        if not isinstance(raw_ee, Mapping) or set(raw_ee) - {
            "position",
            "rotation",
            "rotation_format",
        }:
            msg = f"{source}: ee_pose is {{position, rotation, rotation_format}}"
            raise ConfigError(msg)
        fmt = raw_ee.get("rotation_format", "auto")
        if fmt not in ROTATION_FORMATS:
            msg = (
                f"{source}: ee_pose.rotation_format {fmt!r} is not one of {list(ROTATION_FORMATS)}"
            )
            raise ConfigError(msg)
        if "position" not in raw_ee or "rotation" not in raw_ee:
            msg = f"{source}: ee_pose needs position and rotation"
            raise ConfigError(msg)
        ee = EePoseSpec(
            position=_columns(raw_ee["position"], where=f"{source}: ee_pose.position"),
            rotation=_columns(raw_ee["rotation"], where=f"{source}: ee_pose.rotation"),
            rotation_format=str(fmt),
        )
    action = None
    if document.get("action") is not None:
        action = _alternatives(document["action"], where=f"{source}: action")
    chunk = None
    if document.get("action_chunk") is not None:
        raw_chunk = document["action_chunk"]
        if not isinstance(raw_chunk, Mapping) or not all(
            isinstance(raw_chunk.get(k), str) for k in ("feature", "step")
        ):
            msg = f"{source}: action_chunk is {{feature, step}}"
            raise ConfigError(msg)
        chunk = (str(raw_chunk["feature"]), str(raw_chunk["step"]))
    rotate = document.get("rotate_180", False)
    if not isinstance(rotate, bool):
        msg = f"{source}: rotate_180 is true or false"
        raise ConfigError(msg)
    hz = document.get("control_hz")
    if hz is not None and (
        not isinstance(hz, int | float)
        or isinstance(hz, bool)
        or not math.isfinite(hz)
        or not 0.001 <= hz <= 10000
    ):
        msg = f"{source}: control_hz must be a number in [0.001, 10000]"
        raise ConfigError(msg)
    robot = document.get("robot")
    if robot is not None and not isinstance(robot, str):
        msg = f"{source}: robot is a name (panda, ur5e)"
        raise ConfigError(msg)
    urdf = document.get("urdf")
    if urdf is not None and not isinstance(urdf, str):
        msg = f"{source}: urdf is a file name"
        raise ConfigError(msg)
    policy = document.get("policy") or {}
    if not isinstance(policy, Mapping):
        msg = f"{source}: policy is a mapping of policy metadata keys"
        raise ConfigError(msg)
    try:
        PolicyMetadata.from_mapping(policy, source=source)
    except PolicyMetadataError as err:
        msg = f"{source}: policy: {err}"
        raise ConfigError(msg) from err
    return DatasetRoles(
        source=source,
        cameras=cameras,
        joint_state=joints,
        ee_pose=ee,
        action=action,
        action_chunk=chunk,
        rotate_180=rotate,
        control_hz=None if hz is None else float(hz),
        robot=robot,
        urdf=None if urdf is None or base is None else base / urdf,
        policy=dict(policy),
    )


def load_roles_file(path: Path) -> DatasetRoles:
    """A roles sidecar (``<dataset>.roles.yaml``)."""
    try:
        document = parse_yaml(read_text(path))
    except TextFileError as err:
        msg = f"cannot read roles: {err}"
        raise ConfigError(msg, file=path.name) from err
    return parse_roles(document, source=f"sidecar {path.name}", base=path.parent)


def preset_roles(name: str) -> DatasetRoles:
    """The shipped preset ``name``."""
    if name not in PRESETS:
        msg = f"--preset {name}: unknown preset; known: {', '.join(sorted(PRESETS))}"
        raise UsageError(msg)
    return parse_roles(PRESETS[name], source=f"preset {name}")


DETECTED = DatasetRoles(source="detected from the dataset's features", detect=True)


def _view_of(feature: str) -> str:
    tail = re.split(r"[./]", feature)[-1]
    for suffix in ("_rgb", "_image"):
        if tail.endswith(suffix) and len(tail) > len(suffix):
            tail = tail[: -len(suffix)]
    cleaned = re.sub(r"[^A-Za-z0-9_-]", "_", tail)[:64]
    return cleaned or "camera"


def _first_present(names: Sequence[str], episode: EpisodeData) -> str | None:
    return next((n for n in names if n in episode.features), None)


def _check_columns(columns: Columns, episode: EpisodeData, what: str) -> Columns:
    feature = episode.features.get(columns.feature)
    if feature is None or columns.feature not in episode.columns:
        msg = f"{what}: the dataset has no numeric feature {columns.feature!r}"
        raise DatasetError(msg)
    width = episode.columns[columns.feature].shape[1]
    stop = width if columns.stop is None else columns.stop
    if stop > width or columns.start >= stop:
        msg = f"{what}: {columns.text()} is outside the {width} values of {columns.feature!r}"
        raise DatasetError(msg)
    names = columns.names
    count = stop - columns.start
    if names and len(names) != count:
        msg = f"{what}: {len(names)} names for the {count} values of {columns.text()}"
        raise DatasetError(msg)
    if not names:
        declared = feature.names
        names = (
            declared[columns.start : stop]
            if len(declared) == width
            else tuple(f"{columns.feature}_{i}" for i in range(columns.start, stop))
        )
    return Columns(feature=columns.feature, start=columns.start, stop=stop, names=names)


def resolve(  # noqa: PLR0915 - roles, then detection, in one reading order
    roles: DatasetRoles, episode: EpisodeData
) -> ResolvedRoles:
    """``roles`` checked against ``episode``; detection fills what they leave open and says
    so. :class:`DatasetError` when the action (or anything named) is not in the dataset."""
    assumed: list[str] = []
    detect = roles.detect
    features = episode.features
    # cameras
    cameras: dict[str, str] = {}
    if roles.cameras is not None:
        for view, names in roles.cameras.items():
            found = _first_present(names, episode)
            if found is None or found not in episode.cameras:
                msg = f"camera {view}: the dataset has no image feature {' or '.join(names)}"
                raise DatasetError(msg)
            cameras[view] = found
    else:
        for feature in sorted(episode.cameras):
            view = _view_of(feature)
            while view in cameras:
                view = f"{view}_2"
            cameras[view] = feature
        if cameras:
            listed = ", ".join(f"{v} = {f}" for v, f in cameras.items())
            assumed.append(f"cameras from the image features: {listed}")
    # action
    action_names = roles.action or ("action", "actions")
    action = _first_present(action_names, episode)
    if action is None or action not in episode.columns:
        msg = (
            f"no executed-action feature ({' or '.join(action_names)}; the dataset has "
            f"{sorted(episode.columns)}): name it in a roles sidecar ('action: FEATURE') or "
            "choose a --preset"
        )
        raise DatasetError(msg)
    if roles.action is None:
        assumed.append(f"executed action = {action}")
    # joints and end-effector pose
    joints: tuple[Columns, ...] = ()
    ee = roles.ee_pose
    if roles.joint_state is not None:
        joints = tuple(
            _check_columns(c, episode, "joint_state")
            for c in roles.joint_state
            if c.feature in episode.columns or c is roles.joint_state[0]
        )
    elif detect or roles.ee_pose is None:
        for candidates in (
            ("obs/joint_states", "obs/robot0_joint_pos"),
            ("observation.state", "state"),
        ):
            found = _first_present(candidates, episode)
            if found is not None and found in episode.columns:
                if (
                    found in ("observation.state", "state")
                    and ee is None
                    and _pose_like(episode, found)
                ):
                    continue
                joints = (_check_columns(Columns(feature=found), episode, "joint_state"),)
                gripper = "obs/gripper_states" if found == "obs/joint_states" else None
                if gripper in episode.columns:
                    joints += (_check_columns(Columns(feature=gripper), episode, "joint_state"),)
                listed = ", ".join(n for c in joints for n in c.names)
                assumed.append(
                    f"joint positions = {' + '.join(c.text() for c in joints)} ({listed})"
                )
                break
    if ee is None and (detect or roles.joint_state is None):
        ee = _detect_ee(episode)
        if ee is not None:
            assumed.append(
                f"end-effector pose = {ee.position.text()} + {ee.rotation.text()} "
                f"({ee.rotation_format})"
            )
    if ee is not None:
        position = _check_columns(ee.position, episode, "ee_pose.position")
        rotation = _check_columns(ee.rotation, episode, "ee_pose.rotation")
        if len(position.names) != 3:
            msg = f"ee_pose.position: {position.text()} has {len(position.names)} values, not 3"
            raise DatasetError(msg)
        fmt = ee.rotation_format
        if fmt == "auto":
            fmt = "axis_angle" if len(rotation.names) == 3 else "quaternion_xyzw"
        expected = 3 if fmt == "axis_angle" else 4
        if len(rotation.names) != expected:
            count = len(rotation.names)
            msg = f"ee_pose.rotation: {rotation.text()} has {count} values; {fmt} needs {expected}"
            raise DatasetError(msg)
        ee = EePoseSpec(position=position, rotation=rotation, rotation_format=fmt)
    if not joints and ee is None:
        assumed.append(
            "no joint state and no end-effector pose: nothing to compare the images with"
        )
    elif not joints:
        assumed.append(
            "no joint positions: the end-effector pose is the kinematic reference (no FK)"
        )
    chunk = roles.action_chunk
    if (
        chunk is None
        and "actfovea.action_chunk" in episode.columns
        and "actfovea.chunk_step" in episode.columns
    ):
        chunk = ("actfovea.action_chunk", "actfovea.chunk_step")
    if chunk is not None:
        for name in chunk:
            if name not in episode.columns:
                msg = f"action_chunk: the dataset has no numeric feature {name!r}"
                raise DatasetError(msg)
        shape = features[chunk[0]].shape
        if len(shape) != 2:
            msg = (
                f"action_chunk: feature {chunk[0]!r} has shape {list(shape)}, not [horizon, action]"
            )
            raise DatasetError(msg)
    hz = episode.fps or roles.control_hz
    if hz is None:
        hz = LIBERO_CONTROL_HZ
        assumed.append(f"control rate not in the data: {hz:g} Hz assumed (LIBERO's)")
    return ResolvedRoles(
        source=roles.source,
        cameras=cameras,
        joints=joints,
        ee_pose=ee,
        action=action,
        action_chunk=chunk,
        rotate_180=roles.rotate_180,
        control_hz=float(hz),
        robot=roles.robot,
        urdf=roles.urdf,
        policy=roles.policy,
        assumptions=tuple(assumed),
    )


def _pose_like(episode: EpisodeData, feature: str) -> bool:
    """An 8-D state without joint names: openpi's LIBERO state (position, axis-angle, two
    finger values), not joints."""
    info = episode.features[feature]
    return episode.columns[feature].shape[1] == 8 and not any("joint" in n for n in info.names)


def _detect_ee(episode: EpisodeData) -> EePoseSpec | None:
    columns = episode.columns
    for position, rotation in (
        ("obs/ee_pos", "obs/ee_ori"),
        ("obs/robot0_eef_pos", "obs/robot0_eef_quat"),
    ):
        if position in columns and rotation in columns:
            return EePoseSpec(
                position=Columns(feature=position), rotation=Columns(feature=rotation)
            )
    for name in ("observation.ee_pose", "ee_pose"):
        if name in columns and columns[name].shape[1] == 7:
            return EePoseSpec(
                position=Columns(feature=name, start=0, stop=3),
                rotation=Columns(feature=name, start=3, stop=7),
                rotation_format="quaternion_xyzw",
            )
    for name in ("observation.state", "state"):
        if name in columns and _pose_like(episode, name):
            return EePoseSpec(
                position=Columns(feature=name, start=0, stop=3),
                rotation=Columns(feature=name, start=3, stop=6),
                rotation_format="axis_angle",
            )
    return None
