"""Decoded messages -> model messages, for every encoding the readers meet.

A decoded message is whatever a decoder produced: a rosbags dataclass (ROS 1 / ROS 2 bags), an
mcap-ros2 dynamic object (ROS 2 MCAP), a dict (JSON-encoded MCAP) or a protobuf message (Foxglove
schemas). They agree on field names up to case and the time layout, which :func:`attr` and
:func:`time_ns` absorb, so each converter is written once per message type.
"""

from __future__ import annotations

import base64
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from actfovea_replay.model.messages import (
    ActionChunkMessage,
    ActionMessage,
    CameraInfoMessage,
    FloatArray,
    ImageEncoding,
    ImageMessage,
    JointStateMessage,
    Message,
    PoseMessage,
    Stamps,
    TextMessage,
    TransformMessage,
    frozen_array,
)
from actfovea_replay.model.roles import Role


class DropMessage(ValueError):  # noqa: N818 - it is a signal to drop, not a failure
    """Raised by a converter when one message is unusable; the reader drops it and counts it."""


class UnsupportedType(ValueError):  # noqa: N818
    """Raised when no converter turns this message type into the role asked for."""


_MISSING = object()


def attr(message: object, *names: str, default: Any = _MISSING) -> Any:
    """The first of ``names`` present on ``message`` (attribute or mapping key)."""
    if isinstance(message, dict):
        for name in names:
            if name in message:
                return message[name]
    else:
        for name in names:
            # One lookup, not hasattr then getattr: both catch AttributeError alone.
            value = getattr(message, name, _MISSING)
            if value is not _MISSING:
                return value
    if default is _MISSING:
        msg = f"message has none of the fields {list(names)}"
        raise DropMessage(msg)
    return default


def time_ns(value: object) -> int:
    """ROS Time/Duration (sec, nanosec), Foxglove JSON (sec, nsec) or protobuf (seconds, nanos)."""
    seconds = attr(value, "sec", "seconds", "secs", default=0)
    nanos = attr(value, "nanosec", "nsec", "nanos", "nsecs", default=0)
    return int(seconds) * 1_000_000_000 + int(nanos)


def as_bytes(value: object) -> bytes:
    """uint8[] as bytes: numpy (rosbags), bytes (mcap-ros2, protobuf) or base64 text (JSON)."""
    if isinstance(value, bytes | bytearray | memoryview):
        return bytes(value)
    if isinstance(value, str):
        return base64.b64decode(value)
    if isinstance(value, np.ndarray):
        return value.astype(np.uint8, copy=False).tobytes()
    return bytes(list(value))  # type: ignore[call-overload]  # a list of ints (JSON arrays)


def as_floats(value: object) -> FloatArray:
    """A float64 copy of a numeric sequence."""
    return np.asarray(value, dtype=np.float64).reshape(-1)


def header_fields(message: object) -> tuple[int | None, str]:
    """(header stamp ns, frame id) of a ROS header or a Foxglove timestamp/frame_id pair."""
    header = attr(message, "header", default=None)
    if header is not None:
        return time_ns(attr(header, "stamp")), str(attr(header, "frame_id", default=""))
    stamp = attr(message, "timestamp", default=None)
    frame = str(attr(message, "frame_id", default=""))
    return (None if stamp is None else time_ns(stamp)), frame


def normalize_type_name(name: str) -> str:
    """``sensor_msgs/Image`` and ``sensor_msgs/msg/Image`` -> ``sensor_msgs/msg/Image``."""
    parts = name.split("/")
    if len(parts) == 2:
        return f"{parts[0]}/msg/{parts[1]}"
    return name


@dataclass(frozen=True, slots=True)
class ClockSource:
    """The recorder clocks of one message; the header stamp comes from the payload."""

    log_ns: int
    publish_ns: int | None


def _stamps(clock: ClockSource, header_ns: int | None) -> Stamps:
    return Stamps(log_ns=clock.log_ns, publish_ns=clock.publish_ns, header_ns=header_ns)


def _raw_image_encoding(text: str) -> ImageEncoding:
    try:
        return ImageEncoding(text.strip().lower())
    except ValueError as err:
        supported = [e.value for e in ImageEncoding if not e.is_compressed]
        msg = f"image encoding {text!r} is not supported (expected one of {supported})"
        raise UnsupportedType(msg) from err


#: Largest image side a CameraInfo may declare (a pixel count, not an allocation: frames are
#: bounded by ingest.max_image_pixels before decoding).
MAX_IMAGE_SIDE = 65_535


def require_finite(values: FloatArray, what: str) -> FloatArray:
    """``values``, or :class:`DropMessage` when any is NaN or infinite (a number from the log
    that nothing downstream could use; NaN would also pass every later comparison)."""
    if not np.all(np.isfinite(values)):
        msg = f"{what} holds non-finite values"
        raise DropMessage(msg)
    return values


def convert_raw_image(message: object, clock: ClockSource) -> ImageMessage:
    """sensor_msgs/Image or foxglove.RawImage; drops frames whose size disagrees with encoding."""
    header_ns, frame = header_fields(message)
    encoding = _raw_image_encoding(str(attr(message, "encoding")))
    width = int(attr(message, "width"))
    height = int(attr(message, "height"))
    step = int(attr(message, "step"))
    data = as_bytes(attr(message, "data"))
    needed_step = width * encoding.channels
    if width <= 0 or height <= 0 or step < needed_step or len(data) < height * step:
        msg = (
            f"image {width}x{height} {encoding.value} (step {step}) needs at least "
            f"{height * max(step, needed_step)} bytes, payload has {len(data)}"
        )
        raise DropMessage(msg)
    return ImageMessage(
        stamps=_stamps(clock, header_ns),
        frame_id=frame,
        encoding=encoding,
        data=data,
        width=width,
        height=height,
        step=step,
    )


def convert_compressed_image(message: object, clock: ClockSource) -> ImageMessage:
    """sensor_msgs/CompressedImage or foxglove.CompressedImage (jpeg or png)."""
    header_ns, frame = header_fields(message)
    text = str(attr(message, "format")).lower()
    if "png" in text:
        encoding = ImageEncoding.PNG
    elif "jpeg" in text or "jpg" in text:
        encoding = ImageEncoding.JPEG
    else:
        msg = f"compressed image format {text!r} is not supported (expected jpeg or png)"
        raise UnsupportedType(msg)
    data = as_bytes(attr(message, "data"))
    if not data:
        msg = "compressed image with an empty payload"
        raise DropMessage(msg)
    return ImageMessage(
        stamps=_stamps(clock, header_ns), frame_id=frame, encoding=encoding, data=data
    )


def convert_camera_info(message: object, clock: ClockSource) -> CameraInfoMessage:
    """sensor_msgs/CameraInfo (ROS 2 ``k``/``d``, ROS 1 ``K``/``D``), foxglove.CameraCalibration."""
    header_ns, frame = header_fields(message)
    k = require_finite(as_floats(attr(message, "k", "K")), "camera info K")
    if k.size != 9:
        msg = f"camera info K has {k.size} values, expected 9"
        raise DropMessage(msg)
    width = int(attr(message, "width"))
    height = int(attr(message, "height"))
    if not (0 <= width <= MAX_IMAGE_SIDE and 0 <= height <= MAX_IMAGE_SIDE):
        msg = f"camera info size {width}x{height} is outside [0, {MAX_IMAGE_SIDE}]"
        raise DropMessage(msg)
    distortion = as_floats(attr(message, "d", "D", default=[]))
    return CameraInfoMessage(
        stamps=_stamps(clock, header_ns),
        frame_id=frame,
        width=width,
        height=height,
        k=frozen_array(k.reshape(3, 3)),
        distortion_model=str(attr(message, "distortion_model", default="")),
        distortion=frozen_array(require_finite(distortion, "camera info D")),
    )


def convert_joint_state(message: object, clock: ClockSource) -> JointStateMessage:
    """sensor_msgs/JointState; marks (does not drop) states with NaN or mismatched names."""
    header_ns, _ = header_fields(message)
    names = tuple(str(n) for n in attr(message, "name"))
    positions = as_floats(attr(message, "position"))
    velocities = as_floats(attr(message, "velocity", default=[]))
    reason = None
    if len(names) != positions.size:
        reason = f"{len(names)} joint names but {positions.size} positions"
    elif not np.all(np.isfinite(positions)):
        bad = [names[i] for i in np.flatnonzero(~np.isfinite(positions))]
        reason = f"non-finite position for {bad}"
    elif velocities.size not in (0, len(names)):
        reason = f"{len(names)} joint names but {velocities.size} velocities"
    return JointStateMessage(
        stamps=_stamps(clock, header_ns),
        names=names,
        positions=frozen_array(positions),
        velocities=frozen_array(velocities) if velocities.size else None,
        invalid_reason=reason,
    )


def _xyz(value: object) -> list[float]:
    return [float(attr(value, axis, default=0.0)) for axis in "xyz"]


def _xyzw(value: object) -> list[float]:
    """A quaternion (x, y, z, w); absent or all-zero reads as the identity.

    proto3 has no field defaults: a Foxglove protobuf FrameTransform/Pose whose rotation was
    left unset (the usual way to write "no rotation") decodes as (0, 0, 0, 0), which is no
    rotation at all and would turn every transform composed with it into NaN. It means what an
    absent JSON ``w`` means here, the identity.
    """
    quaternion = [*_xyz(value), float(attr(value, "w", default=1.0))]
    return quaternion if any(quaternion) else [0.0, 0.0, 0.0, 1.0]


def convert_pose(message: object, clock: ClockSource) -> PoseMessage:
    """geometry_msgs/PoseStamped or foxglove.PoseInFrame."""
    header_ns, frame = header_fields(message)
    pose = attr(message, "pose")
    position = require_finite(np.asarray(_xyz(attr(pose, "position"))), "pose position")
    orientation = require_finite(np.asarray(_xyzw(attr(pose, "orientation"))), "pose orientation")
    return PoseMessage(
        stamps=_stamps(clock, header_ns),
        frame_id=frame,
        position=frozen_array(position),
        orientation_xyzw=frozen_array(orientation),
    )


def _one_transform(item: object, clock: ClockSource) -> TransformMessage:
    if attr(item, "transform", default=None) is not None:  # geometry_msgs/TransformStamped
        header_ns, parent = header_fields(item)
        child = str(attr(item, "child_frame_id"))
        transform = attr(item, "transform")
    else:  # foxglove.FrameTransform
        stamp = attr(item, "timestamp", default=None)
        header_ns = None if stamp is None else time_ns(stamp)
        parent = str(attr(item, "parent_frame_id"))
        child = str(attr(item, "child_frame_id"))
        transform = item
    translation = np.asarray(_xyz(attr(transform, "translation")))
    rotation = np.asarray(_xyzw(attr(transform, "rotation")))
    return TransformMessage(
        stamps=_stamps(clock, header_ns),
        parent_frame=parent,
        child_frame=child,
        translation=frozen_array(require_finite(translation, f"transform {parent} -> {child}")),
        rotation_xyzw=frozen_array(require_finite(rotation, f"transform {parent} -> {child}")),
    )


def convert_transforms(message: object, clock: ClockSource) -> tuple[TransformMessage, ...]:
    """tf2_msgs/TFMessage, foxglove.FrameTransforms or a single foxglove.FrameTransform."""
    items = attr(message, "transforms", default=None)
    if items is None:
        return (_one_transform(message, clock),)
    transforms = tuple(_one_transform(item, clock) for item in items)
    if not transforms:
        msg = "transform message without transforms"
        raise DropMessage(msg)
    return transforms


def _multiarray(message: object) -> tuple[FloatArray, list[int]]:
    data = as_floats(attr(message, "data"))
    layout = attr(message, "layout", default=None)
    dims = [] if layout is None else list(attr(layout, "dim", default=[]))
    sizes = [int(attr(dim, "size")) for dim in dims]
    return data, sizes


def convert_chunk(message: object, clock: ClockSource) -> ActionChunkMessage:
    """trajectory_msgs/JointTrajectory (stamped) or std_msgs/Float32MultiArray (H x D)."""
    points = attr(message, "points", default=None)
    if points is not None:
        header_ns, _ = header_fields(message)
        rows = [as_floats(attr(point, "positions")) for point in points]
        if not rows or len({row.size for row in rows}) != 1 or rows[0].size == 0:
            msg = "action chunk trajectory has no points or points of different lengths"
            raise DropMessage(msg)
        offsets = tuple(time_ns(attr(point, "time_from_start")) for point in points)
        actions = require_finite(np.stack(rows), "action chunk")
        return ActionChunkMessage(
            stamps=_stamps(clock, header_ns if header_ns else None),
            actions=frozen_array(actions),
            conditioning_stamp_ns=header_ns if header_ns else None,
            time_from_start_ns=offsets,
        )
    data, sizes = _multiarray(message)
    if len(sizes) != 2 or sizes[0] * sizes[1] != data.size or data.size == 0:
        msg = (
            f"action chunk array of {data.size} values has dims {sizes}, expected [horizon, action]"
        )
        raise DropMessage(msg)
    require_finite(data, "action chunk")
    return ActionChunkMessage(
        stamps=_stamps(clock, None), actions=frozen_array(data.reshape(sizes[0], sizes[1]))
    )


def convert_action(message: object, clock: ClockSource) -> ActionMessage:
    """std_msgs/Float32MultiArray (or Float64MultiArray) holding one executed action (D,)."""
    data, _ = _multiarray(message)
    if data.size == 0:
        msg = "executed action is empty"
        raise DropMessage(msg)
    if not np.all(np.isfinite(data)):
        msg = "executed action holds non-finite values"
        raise DropMessage(msg)
    return ActionMessage(stamps=_stamps(clock, None), action=frozen_array(data))


def convert_text(message: object, clock: ClockSource) -> TextMessage:
    """std_msgs/String."""
    return TextMessage(stamps=_stamps(clock, None), text=str(attr(message, "data")))


Converter = Callable[[object, ClockSource], Message]

# (role, normalized type name) -> converter. Foxglove schema names appear as in their .proto files.
CONVERTERS: dict[Role, dict[str, Converter]] = {
    Role.CAMERA_IMAGE: {
        "sensor_msgs/msg/Image": convert_raw_image,
        "foxglove.RawImage": convert_raw_image,
        "sensor_msgs/msg/CompressedImage": convert_compressed_image,
        "foxglove.CompressedImage": convert_compressed_image,
    },
    Role.CAMERA_INFO: {
        "sensor_msgs/msg/CameraInfo": convert_camera_info,
        "foxglove.CameraCalibration": convert_camera_info,
    },
    Role.JOINT_STATES: {"sensor_msgs/msg/JointState": convert_joint_state},
    Role.EE_POSE: {
        "geometry_msgs/msg/PoseStamped": convert_pose,
        "foxglove.PoseInFrame": convert_pose,
    },
    Role.TF_STATIC: {
        "tf2_msgs/msg/TFMessage": convert_transforms,
        "foxglove.FrameTransforms": convert_transforms,
        "foxglove.FrameTransform": convert_transforms,
    },
    Role.ACTION_CHUNK: {
        "trajectory_msgs/msg/JointTrajectory": convert_chunk,
        "std_msgs/msg/Float32MultiArray": convert_chunk,
        "std_msgs/msg/Float64MultiArray": convert_chunk,
    },
    Role.ACTION: {
        "std_msgs/msg/Float32MultiArray": convert_action,
        "std_msgs/msg/Float64MultiArray": convert_action,
    },
    Role.ROBOT_DESCRIPTION: {"std_msgs/msg/String": convert_text},
}


def converter_for(role: Role, type_name: str) -> Converter:
    """The converter of ``type_name`` for ``role``; raises :class:`UnsupportedType`."""
    table = CONVERTERS[role]
    converter = table.get(normalize_type_name(type_name))
    if converter is None:
        msg = f"message type {type_name!r} cannot serve as {role.value} (accepted: {sorted(table)})"
        raise UnsupportedType(msg)
    return converter


def types_for(role: Role) -> Sequence[str]:
    """Type names accepted for ``role``."""
    return tuple(CONVERTERS[role])
