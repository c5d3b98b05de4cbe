"""A dataset episode as a log: the role-keyed message stream the ROS readers produce.

Each row becomes, at log time ``DATASET_EPOCH_NS + timestamp``, one frame per camera
(``sensor_msgs/msg/Image`` rgb8), the joint state (``sensor_msgs/msg/JointState``), the
end-effector pose (``geometry_msgs/msg/PoseStamped``), the action chunk when one arrives
(``std_msgs/msg/Float64MultiArray`` [horizon, action]) and the executed action
(``std_msgs/msg/Float64MultiArray``). Calibration (a sidecar) and the URDF become
``camera_info``, ``tf_static`` and ``robot_description`` before the first row. The topics are
the feature names, with their roles given (:attr:`DatasetEpisodeReader.role_hints`), so the
episode model, the monitor and the reports need no special case.
"""

from __future__ import annotations

import json
import struct
from collections.abc import Callable, Collection, Iterator
from pathlib import Path
from typing import Any

import numpy as np

from actfovea_replay.ingest.datasets.calibration_file import CalibrationFile
from actfovea_replay.ingest.datasets.episode_data import (
    DATASET_EPOCH_NS,
    EpisodeData,
)
from actfovea_replay.ingest.datasets.roles import Columns, ResolvedRoles
from actfovea_replay.ingest.problems import Problem, ProblemKind
from actfovea_replay.ingest.readers.base import (
    ChannelInfo,
    Decoder,
    LogReader,
    MessageEncoding,
    RawMessage,
    UnsupportedEncoding,
)
from actfovea_replay.model.calibration import matrix_to_quaternion_xyzw
from actfovea_replay.model.messages import FloatArray, UInt8Array
from actfovea_replay.model.roles import Role, RoleKey

IMAGE = "sensor_msgs/msg/Image"
JOINT_STATE = "sensor_msgs/msg/JointState"
POSE = "geometry_msgs/msg/PoseStamped"
FLOATS = "std_msgs/msg/Float64MultiArray"
CAMERA_INFO = "sensor_msgs/msg/CameraInfo"
TF = "tf2_msgs/msg/TFMessage"
STRING = "std_msgs/msg/String"
TF_TOPIC = "/tf_static"
URDF_TOPIC = "/robot_description"
_SIZE = struct.Struct("<IIq")


def _stamp(log_ns: int) -> dict[str, int]:
    return {"sec": log_ns // 1_000_000_000, "nanosec": log_ns % 1_000_000_000}


def axis_angle_to_quaternion_xyzw(rotvec: FloatArray) -> FloatArray:
    """The unit quaternion (x, y, z, w) of a rotation vector (axis times angle, radians)."""
    angle = float(np.linalg.norm(rotvec))
    if angle < 1e-12:
        return np.array([0.0, 0.0, 0.0, 1.0])
    axis = rotvec / angle
    half = 0.5 * angle
    return np.array([*(axis * np.sin(half)), np.cos(half)])


def quaternion_xyzw_to_axis_angle(quaternion: FloatArray) -> FloatArray:
    """The rotation vector of a quaternion (x, y, z, w)."""
    q = np.asarray(quaternion, dtype=np.float64)
    q = q / np.linalg.norm(q)
    if q[3] < 0:
        q = -q
    sin_half = float(np.linalg.norm(q[:3]))
    if sin_half < 1e-12:
        return np.zeros(3)
    angle = 2.0 * np.arctan2(sin_half, q[3])
    return np.asarray(q[:3] / sin_half * angle, dtype=np.float64)


def _image_decoder(frame_id: str) -> Decoder:
    def decode(data: bytes) -> object:
        width, height, stamp_ns = _SIZE.unpack_from(data)
        return {
            "header": {"stamp": _stamp(stamp_ns), "frame_id": frame_id},
            "width": width,
            "height": height,
            "encoding": "rgb8",
            "step": width * 3,
            "data": data[_SIZE.size :],
        }

    return decode


def _json_decoder(data: bytes) -> object:
    return json.loads(data)


class DatasetEpisodeReader(LogReader):
    """One episode of a LeRobot dataset or one demo of an HDF5 file, read as a log."""

    has_publish_time = False

    def __init__(
        self,
        episode: EpisodeData,
        roles: ResolvedRoles,
        *,
        calibration: CalibrationFile | None,
        urdf: tuple[str, str] | None,
        sidecar_base: Path,
    ) -> None:
        super().__init__(episode.container / episode.member)
        self.format = episode.format
        self.display_name = episode.display_name
        self.episode = episode
        self.resolved = roles
        self.calibration_file = calibration
        self.sidecar_base = sidecar_base
        self._urdf = urdf
        self.problems.extend(episode.problems)
        self._hints: dict[str, RoleKey] = {}
        self.role_hints = self._hints
        self.assumptions = roles.assumptions
        self.roles_source = f"dataset roles: {roles.source}"
        self.policy_label = f"dataset roles: {roles.source}, fps of the data"
        self._channels: dict[str, ChannelInfo] = {}
        self._decoders: dict[str, Decoder] = {}
        self.steps = self._usable_rows()
        self._build_channels()

    # -- inventory -------------------------------------------------------------------------

    def _usable_rows(self) -> int:
        rows = self.episode.rows
        usable = rows
        for view, feature in self.resolved.cameras.items():
            frames = self.episode.cameras[feature]
            if 0 < frames.count < rows:
                self.problems.append(
                    Problem(
                        kind=ProblemKind.TRUNCATED,
                        file=self.display_name,
                        topic=f"/{feature}",
                        detail=(
                            f"camera {view}: {frames.where} has {frames.count} frames for the "
                            f"episode's {rows} rows (frame_index 0-{rows - 1}): steps "
                            f"{frames.count}-{rows - 1} are not audited"
                        ),
                        lost_messages=rows - frames.count,
                    )
                )
                usable = min(usable, frames.count)
        return usable

    def _add(self, topic: str, type_name: str, count: int, key: RoleKey, decoder: Decoder) -> None:
        self._channels[topic] = ChannelInfo(
            topic=topic, type_name=type_name, encoding=MessageEncoding.OTHER, message_count=count
        )
        self._hints[topic] = key
        self._decoders[topic] = decoder

    def _build_channels(self) -> None:
        steps = self.steps
        resolved = self.resolved
        for view, feature in sorted(resolved.cameras.items()):
            count = steps if self.episode.cameras[feature].count > 0 else 0
            self._add(
                f"/{feature}",
                IMAGE,
                count,
                RoleKey(Role.CAMERA_IMAGE, view),
                _image_decoder(f"{view}_optical_frame"),
            )
        calibration = self.calibration_file
        if calibration is not None:
            for view in sorted(set(calibration.cameras) & set(resolved.cameras)):
                self._add(
                    f"/{view}/camera_info",
                    CAMERA_INFO,
                    1,
                    RoleKey(Role.CAMERA_INFO, view),
                    _json_decoder,
                )
            self._add(TF_TOPIC, TF, 1, RoleKey(Role.TF_STATIC), _json_decoder)
        if self._urdf is not None:
            self._add(URDF_TOPIC, STRING, 1, RoleKey(Role.ROBOT_DESCRIPTION), _json_decoder)
        if resolved.joints:
            self._add(
                self._joint_topic, JOINT_STATE, steps, RoleKey(Role.JOINT_STATES), _json_decoder
            )
        if resolved.ee_pose is not None:
            self._add(self._ee_topic, POSE, steps, RoleKey(Role.EE_POSE), _json_decoder)
        if resolved.action_chunk is not None:
            steps_column = self.episode.columns[resolved.action_chunk[1]][:steps, 0]
            arrivals = int(np.sum(steps_column == np.arange(steps)))
            self._add(
                f"/{resolved.action_chunk[0]}",
                FLOATS,
                arrivals,
                RoleKey(Role.ACTION_CHUNK),
                _json_decoder,
            )
        self._add(f"/{resolved.action}", FLOATS, steps, RoleKey(Role.ACTION), _json_decoder)

    @property
    def _joint_topic(self) -> str:
        return f"/{self.resolved.joints[0].feature}/joints"

    @property
    def _ee_topic(self) -> str:
        ee = self.resolved.ee_pose
        assert ee is not None
        return f"/{ee.position.feature}/ee_pose"

    def channels(self) -> dict[str, ChannelInfo]:
        return dict(self._channels)

    def metadata(self) -> dict[str, dict[str, str]]:
        """The policy record: the roles' policy keys, ``control_hz`` from ``fps`` (or the
        roles), the chunk horizon and the task as the instruction."""
        policy: dict[str, str] = {str(k): str(v) for k, v in self.resolved.policy.items()}
        policy.setdefault("control_hz", repr(self.resolved.control_hz))
        chunk = self.resolved.action_chunk
        if chunk is not None:
            policy.setdefault("chunk_horizon", str(self.episode.features[chunk[0]].shape[0]))
        if self.episode.instruction:
            policy.setdefault("instruction", self.episode.instruction)
        return {"actfovea.policy": policy}

    def decoder(self, topic: str) -> Decoder:
        decoder = self._decoders.get(topic)
        if decoder is None:
            msg = f"no topic {topic}"
            raise UnsupportedEncoding(msg)
        return decoder

    # -- messages ------------------------------------------------------------------------

    def _log_ns(self, row: int) -> int:
        return DATASET_EPOCH_NS + round(float(self.episode.times_s[row]) * 1e9)

    def _static(self, topics: Collection[str], log_ns: int) -> Iterator[RawMessage]:
        calibration = self.calibration_file
        if self._urdf is not None and URDF_TOPIC in topics:
            yield self._raw(URDF_TOPIC, log_ns, {"data": self._urdf[0]})
        if calibration is None:
            return
        if TF_TOPIC in topics:
            transforms = []
            if calibration.base_frame is not None:
                transforms.append(
                    _transform(
                        "world",
                        calibration.base_frame,
                        calibration.base_translation,
                        calibration.base_rotation_xyzw,
                        log_ns,
                    )
                )
            for view, entry in sorted(calibration.cameras.items()):
                if entry.parent is None or entry.translation is None or entry.rotation_xyzw is None:
                    continue
                transforms.append(
                    _transform(
                        entry.parent,
                        f"{view}_optical_frame",
                        entry.translation,
                        entry.rotation_xyzw,
                        log_ns,
                    )
                )
            yield self._raw(TF_TOPIC, log_ns, {"transforms": transforms})
        for view, entry in sorted(calibration.cameras.items()):
            topic = f"/{view}/camera_info"
            if topic in topics and topic in self._channels:
                yield self._raw(
                    topic,
                    log_ns,
                    {
                        "header": {"stamp": _stamp(log_ns), "frame_id": f"{view}_optical_frame"},
                        "width": entry.width,
                        "height": entry.height,
                        "k": list(entry.k),
                        "d": list(entry.d),
                        "distortion_model": entry.distortion_model,
                    },
                )

    @staticmethod
    def _raw(topic: str, log_ns: int, document: object) -> RawMessage:
        return RawMessage(
            topic=topic, log_ns=log_ns, publish_ns=None, data=json.dumps(document).encode()
        )

    def messages(self, topics: Collection[str]) -> Iterator[RawMessage]:
        wanted = set(topics)
        if self.steps == 0:
            return
        first_ns = self._log_ns(0)
        yield from self._static(wanted, first_ns)
        rows = self._row_builders(wanted)
        frame_topics = [
            (topic, view, feature)
            for view, feature in sorted(self.resolved.cameras.items())
            if (topic := f"/{feature}") in wanted and self._channels[topic].message_count > 0
        ]
        streams = {
            topic: self.episode.cameras[feature].open() for topic, _, feature in frame_topics
        }
        sizes: dict[str, tuple[int, int]] = {}
        for row in range(self.steps):
            log_ns = self._log_ns(row)
            frames: list[RawMessage] = []
            for topic, view, _ in frame_topics:
                try:
                    frame = next(streams[topic])
                except StopIteration:
                    frame = None
                    reason = "the video ends"
                except Exception as err:  # PyAV / h5py / OpenCV: a damaged frame
                    frame = None
                    reason = f"{type(err).__name__}: {' '.join(str(err).split())}"
                if frame is not None:
                    size = (int(frame.shape[1]), int(frame.shape[0]))
                    if sizes.setdefault(topic, size) != size:
                        frame = None
                        first = sizes[topic]
                        reason = f"a {size[0]}x{size[1]} frame after {first[0]}x{first[1]} ones"
                if frame is None:
                    self.problems.append(
                        Problem(
                            kind=ProblemKind.TRUNCATED,
                            file=self.display_name,
                            topic=topic,
                            log_ns=log_ns,
                            detail=f"camera {view}: frame {row} cannot be read ({reason}); "
                            f"steps {row}-{self.steps - 1} are not audited",
                            lost_messages=self.steps - row,
                        )
                    )
                    return
                frames.append(_image_raw(topic, log_ns, frame, log_ns))
            yield from frames
            for build in rows:
                message = build(row, log_ns)
                if message is not None:
                    yield message

    def _row_builders(self, wanted: set[str]) -> list[Callable[[int, int], RawMessage | None]]:
        builders: list[Callable[[int, int], RawMessage | None]] = []
        resolved = self.resolved
        columns = self.episode.columns
        if resolved.joints and self._joint_topic in wanted:
            joints = resolved.joints
            names = [n for c in joints for n in c.names]
            values = np.concatenate([_slice(columns, c) for c in joints], axis=1)
            topic = self._joint_topic

            def joint(row: int, log_ns: int) -> RawMessage:
                return self._raw(
                    topic,
                    log_ns,
                    {
                        "header": {"stamp": _stamp(0), "frame_id": ""},
                        "name": names,
                        "position": _json_floats(values[row]),
                        "velocity": [],
                    },
                )

            builders.append(joint)
        if resolved.ee_pose is not None and self._ee_topic in wanted:
            ee = resolved.ee_pose
            positions = _slice(columns, ee.position)
            rotations = _slice(columns, ee.rotation)
            fmt = ee.rotation_format
            topic_ee = self._ee_topic

            def pose(row: int, log_ns: int) -> RawMessage:
                rotation = rotations[row]
                if fmt == "axis_angle":
                    q = (
                        axis_angle_to_quaternion_xyzw(rotation)
                        if np.all(np.isfinite(rotation))
                        else rotation[[0, 1, 2, 0]]
                    )
                elif fmt == "quaternion_wxyz":
                    q = rotation[[1, 2, 3, 0]]
                else:
                    q = rotation
                x, y, z = _json_floats(positions[row])
                qx, qy, qz, qw = _json_floats(q)
                return self._raw(
                    topic_ee,
                    log_ns,
                    {
                        "header": {"stamp": _stamp(0), "frame_id": "base"},
                        "pose": {
                            "position": {"x": x, "y": y, "z": z},
                            "orientation": {"x": qx, "y": qy, "z": qz, "w": qw},
                        },
                    },
                )

            builders.append(pose)
        chunk = resolved.action_chunk
        if chunk is not None and f"/{chunk[0]}" in wanted:
            shape = self.episode.features[chunk[0]].shape
            chunks = columns[chunk[0]]
            arrivals = columns[chunk[1]][:, 0]
            topic_chunk = f"/{chunk[0]}"

            def chunk_message(row: int, log_ns: int) -> RawMessage | None:
                if arrivals[row] != row:
                    return None
                return self._raw(
                    topic_chunk,
                    log_ns,
                    {
                        "layout": {
                            "dim": [
                                {"label": "horizon", "size": shape[0]},
                                {"label": "action", "size": shape[1]},
                            ]
                        },
                        "data": _json_floats(chunks[row]),
                    },
                )

            builders.append(chunk_message)
        if f"/{resolved.action}" in wanted:
            actions = columns[resolved.action]
            topic_action = f"/{resolved.action}"

            def action(row: int, log_ns: int) -> RawMessage:
                return self._raw(
                    topic_action,
                    log_ns,
                    {"layout": {"dim": []}, "data": _json_floats(actions[row])},
                )

            builders.append(action)
        return builders


def _slice(columns: dict[str, FloatArray], spec: Columns) -> FloatArray:
    return columns[spec.feature][:, spec.start : spec.stop]


def _json_floats(values: FloatArray) -> list[float]:
    return [float(v) for v in np.asarray(values, dtype=np.float64).reshape(-1)]


def _image_raw(topic: str, log_ns: int, frame: UInt8Array, stamp_ns: int) -> RawMessage:
    rgb = np.ascontiguousarray(
        frame[:, :, :3] if frame.shape[2] >= 3 else np.repeat(frame, 3, axis=2)
    )
    height, width = int(rgb.shape[0]), int(rgb.shape[1])
    return RawMessage(
        topic=topic,
        log_ns=log_ns,
        publish_ns=None,
        data=_SIZE.pack(width, height, stamp_ns) + rgb.tobytes(),
    )


def _transform(
    parent: str,
    child: str,
    translation: tuple[float, ...],
    rotation_xyzw: tuple[float, ...],
    log_ns: int,
) -> dict[str, Any]:
    x, y, z = translation
    qx, qy, qz, qw = rotation_xyzw
    return {
        "header": {"stamp": _stamp(log_ns), "frame_id": parent},
        "child_frame_id": child,
        "transform": {
            "translation": {"x": x, "y": y, "z": z},
            "rotation": {"x": qx, "y": qy, "z": qz, "w": qw},
        },
    }


__all__ = [
    "DatasetEpisodeReader",
    "axis_angle_to_quaternion_xyzw",
    "matrix_to_quaternion_xyzw",
    "quaternion_xyzw_to_axis_angle",
]
