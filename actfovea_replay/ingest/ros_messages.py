"""Model messages -> ROS message objects (rosbags typestore classes), for the writers."""

from __future__ import annotations

from typing import Any

import numpy as np
from rosbags.typesys.store import Typestore

from actfovea_replay.model.messages import (
    ActionChunkMessage,
    ActionMessage,
    CameraInfoMessage,
    ImageMessage,
    JointStateMessage,
    Message,
    PoseMessage,
    Stamps,
    TextMessage,
    TransformMessage,
)

NS_PER_S = 1_000_000_000


def _time(store: Typestore, ns: int | None) -> Any:
    value = 0 if ns is None else ns
    time_type = store.types["builtin_interfaces/msg/Time"]
    return time_type(sec=value // NS_PER_S, nanosec=value % NS_PER_S)


def _duration(store: Typestore, ns: int) -> Any:
    duration_type = store.types["builtin_interfaces/msg/Duration"]
    return duration_type(sec=ns // NS_PER_S, nanosec=ns % NS_PER_S)


def _header(store: Typestore, stamps: Stamps, frame_id: str) -> Any:
    header_type = store.types["std_msgs/msg/Header"]
    fields: dict[str, Any] = {"stamp": _time(store, stamps.header_ns), "frame_id": frame_id}
    names = [name for name, _ in store.fielddefs["std_msgs/msg/Header"][1]]
    if "seq" in names:
        fields["seq"] = 0
    return header_type(**fields)


def _is_ros1(store: Typestore) -> bool:
    names = [name for name, _ in store.fielddefs["sensor_msgs/msg/CameraInfo"][1]]
    return "K" in names


def _vector3(store: Typestore, xyz: np.ndarray) -> Any:
    return store.types["geometry_msgs/msg/Vector3"](
        x=float(xyz[0]), y=float(xyz[1]), z=float(xyz[2])
    )


def _quaternion(store: Typestore, xyzw: np.ndarray) -> Any:
    return store.types["geometry_msgs/msg/Quaternion"](
        x=float(xyzw[0]), y=float(xyzw[1]), z=float(xyzw[2]), w=float(xyzw[3])
    )


def _multiarray(store: Typestore, data: np.ndarray, labels: tuple[str, ...]) -> Any:
    dim_type = store.types["std_msgs/msg/MultiArrayDimension"]
    layout_type = store.types["std_msgs/msg/MultiArrayLayout"]
    shape = data.shape
    dims = []
    for axis, label in enumerate(labels):
        stride = int(np.prod(shape[axis:]))
        dims.append(dim_type(label=label, size=int(shape[axis]), stride=stride))
    return store.types["std_msgs/msg/Float32MultiArray"](
        layout=layout_type(dim=dims, data_offset=0),
        data=np.asarray(data, dtype=np.float32).reshape(-1),
    )


def to_ros(store: Typestore, type_name: str, message: Message) -> Any:
    """The ROS object of ``type_name`` carrying ``message`` (header stamps from ``header_ns``)."""
    types = store.types
    if type_name == "sensor_msgs/msg/Image" and isinstance(message, ImageMessage):
        return types[type_name](
            header=_header(store, message.stamps, message.frame_id),
            height=int(message.height or 0),
            width=int(message.width or 0),
            encoding=message.encoding.value,
            is_bigendian=0,
            step=int(message.step or 0),
            data=np.frombuffer(message.data, dtype=np.uint8).copy(),
        )
    if type_name == "sensor_msgs/msg/CompressedImage" and isinstance(message, ImageMessage):
        return types[type_name](
            header=_header(store, message.stamps, message.frame_id),
            format=message.encoding.value,
            data=np.frombuffer(message.data, dtype=np.uint8).copy(),
        )
    if type_name == "sensor_msgs/msg/CameraInfo" and isinstance(message, CameraInfoMessage):
        roi_type = types["sensor_msgs/msg/RegionOfInterest"]
        k = np.asarray(message.k, dtype=np.float64).reshape(9)
        projection = np.zeros((3, 4))
        projection[:, :3] = np.asarray(message.k).reshape(3, 3)
        fields: dict[str, Any] = {
            "height": message.height,
            "width": message.width,
            "distortion_model": message.distortion_model,
            "binning_x": 0,
            "binning_y": 0,
            "roi": roi_type(x_offset=0, y_offset=0, height=0, width=0, do_rectify=False),
        }
        arrays = {
            "d": np.asarray(message.distortion, dtype=np.float64),
            "k": k,
            "r": np.eye(3).reshape(9),
            "p": projection.reshape(12),
        }
        if _is_ros1(store):
            arrays = {key.upper(): value for key, value in arrays.items()}
        return types[type_name](
            header=_header(store, message.stamps, message.frame_id), **fields, **arrays
        )
    if type_name == "sensor_msgs/msg/JointState" and isinstance(message, JointStateMessage):
        velocities = message.velocities if message.velocities is not None else np.zeros(0)
        return types[type_name](
            header=_header(store, message.stamps, ""),
            name=list(message.names),
            position=np.asarray(message.positions, dtype=np.float64),
            velocity=np.asarray(velocities, dtype=np.float64),
            effort=np.zeros(0),
        )
    if type_name == "geometry_msgs/msg/PoseStamped" and isinstance(message, PoseMessage):
        point = types["geometry_msgs/msg/Point"]
        position = message.position
        return types[type_name](
            header=_header(store, message.stamps, message.frame_id),
            pose=types["geometry_msgs/msg/Pose"](
                position=point(x=float(position[0]), y=float(position[1]), z=float(position[2])),
                orientation=_quaternion(store, message.orientation_xyzw),
            ),
        )
    if type_name == "tf2_msgs/msg/TFMessage" and isinstance(message, tuple):
        stamped = types["geometry_msgs/msg/TransformStamped"]
        transform_type = types["geometry_msgs/msg/Transform"]
        items = []
        for transform in message:
            assert isinstance(transform, TransformMessage)
            items.append(
                stamped(
                    header=_header(store, transform.stamps, transform.parent_frame),
                    child_frame_id=transform.child_frame,
                    transform=transform_type(
                        translation=_vector3(store, transform.translation),
                        rotation=_quaternion(store, transform.rotation_xyzw),
                    ),
                )
            )
        return types[type_name](transforms=items)
    if type_name == "trajectory_msgs/msg/JointTrajectory" and isinstance(
        message, ActionChunkMessage
    ):
        point_type = types["trajectory_msgs/msg/JointTrajectoryPoint"]
        offsets = message.time_from_start_ns or tuple(0 for _ in range(message.horizon))
        empty = np.zeros(0)
        points = [
            point_type(
                positions=np.asarray(row, dtype=np.float64),
                velocities=empty,
                accelerations=empty,
                effort=empty,
                time_from_start=_duration(store, int(offset)),
            )
            for row, offset in zip(message.actions, offsets, strict=True)
        ]
        header = _header(
            store,
            Stamps(log_ns=message.stamps.log_ns, header_ns=message.conditioning_stamp_ns),
            "",
        )
        return types[type_name](header=header, joint_names=[], points=points)
    if type_name == "std_msgs/msg/Float32MultiArray" and isinstance(message, ActionChunkMessage):
        return _multiarray(store, np.asarray(message.actions), ("horizon", "action"))
    if type_name == "std_msgs/msg/Float32MultiArray" and isinstance(message, ActionMessage):
        return _multiarray(store, np.asarray(message.action), ("action",))
    if type_name == "std_msgs/msg/String" and isinstance(message, TextMessage):
        return types[type_name](data=message.text)
    msg = f"cannot write a {type(message).__name__} as {type_name}"
    raise TypeError(msg)
