"""Non-ROS MCAP: JSON-schema channels and Foxglove protobuf channels, written with plain ``mcap``.

Two files carry the same episode (the log contract's topics, docs/log-format.md):

* a JSON MCAP (message encoding ``json``, schema encoding ``jsonschema``, real JSON Schema texts):
  Foxglove ``RawImage`` / ``CompressedImage`` / ``CameraCalibration`` / ``FrameTransforms`` in
  Foxglove's JSON convention (bytes as base64, times as ``{sec, nsec}``) and ROS-shaped JSON for
  ``JointState``, ``Float32MultiArray`` and ``String`` (ROS times as ``{sec, nanosec}``);
* a mixed MCAP: the Foxglove messages as protobuf (``foxglove_schemas_protobuf`` classes, schema =
  the FileDescriptorSet of the message's file and its dependencies), the rest as JSON channels.

Both are read through ``actfovea info --json --steps`` and :func:`load_episode`, and must yield the
written steps, intrinsics, extrinsics, pixels and header stamps exactly.
"""

from __future__ import annotations

import base64
import json
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import jsonschema
import numpy as np
import pytest
from click.testing import CliRunner
from foxglove_schemas_protobuf.CameraCalibration_pb2 import CameraCalibration
from foxglove_schemas_protobuf.CompressedImage_pb2 import CompressedImage
from foxglove_schemas_protobuf.FrameTransform_pb2 import FrameTransform
from foxglove_schemas_protobuf.FrameTransforms_pb2 import FrameTransforms
from foxglove_schemas_protobuf.RawImage_pb2 import RawImage
from google.protobuf.message import Message as ProtoMessage
from google.protobuf.timestamp_pb2 import Timestamp
from mcap.writer import CompressionType, Writer
from mcap_protobuf.schema import build_file_descriptor_set

from actfovea_replay.assets import robot_urdf_path
from actfovea_replay.cli import main
from actfovea_replay.ingest.load import load_episode
from actfovea_replay.model.policy import ActionSpace, PolicyMetadata

# -- the episode ------------------------------------------------------------------------------

T0_NS = 1_760_000_000_000_000_000
PERIOD_NS = 50_000_000
STEPS = 7
HORIZON = 4
REPLAN = 3
ACTION_DIM = 7
WIDTH, HEIGHT = 16, 12  # not square, so a swapped H/W cannot pass
RAW_PADDING = 4  # agentview rows are padded: step > width * 3 (legal in foxglove.RawImage)
HEADER_OFFSET_NS = 1_234  # header stamps sit off the log clock, nanoseconds included
JOINTS = (*(f"panda_joint{i}" for i in range(1, 8)), "panda_finger_joint1", "panda_finger_joint2")
VIEWS = ("agentview", "wrist")
IMAGE_TOPIC = {view: f"/camera/{view}/image" for view in VIEWS}
CALIBRATION_TOPIC = {view: f"/camera/{view}/calibration" for view in VIEWS}
POLICY = PolicyMetadata(
    control_hz=20.0,
    action_space=ActionSpace.EE_DELTA,
    position_scale_m=0.05,
    rotation_scale_rad=0.5,
    gripper_index=6,
    ee_link="panda_hand",
    chunk_horizon=HORIZON,
    replan_steps=REPLAN,
    instruction="reach the red cube",
)
# (parent, child, translation, rotation xyzw); the quaternions are unit length.
TRANSFORMS = (
    ("world", "panda_link0", (0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0)),
    ("world", "agentview_optical_frame", (1.0, 0.2, 1.1), (0.5, -0.5, 0.5, -0.5)),
    ("panda_hand", "wrist_optical_frame", (0.05, 0.0, 0.04), (0.0, 0.0, 0.70710678, 0.70710678)),
)


def step_time(step: int) -> int:
    """Log time of the step's sensor data (its action follows 10 ms later)."""
    return T0_NS + (step + 1) * PERIOD_NS


def header_time(step: int) -> int:
    return step_time(step) + HEADER_OFFSET_NS


def action_time(step: int) -> int:
    return step_time(step) + 10_000_000


def pixels(view: str, step: int) -> np.ndarray:
    """A distinct HxWx3 RGB frame per view and step (channels differ, so RGB/BGR swaps show)."""
    rows, cols = np.mgrid[0:HEIGHT, 0:WIDTH]
    rgb = np.zeros((HEIGHT, WIDTH, 3), np.uint8)
    rgb[..., 0] = (rows * 20 + step) % 256
    rgb[..., 1] = (cols * 15 + (7 if view == "wrist" else 0)) % 256
    rgb[..., 2] = 200 - step
    return rgb


def raw_payload(view: str, step: int) -> bytes:
    rgb = pixels(view, step)
    padded = np.full((HEIGHT, WIDTH * 3 + RAW_PADDING), 0xEE, np.uint8)
    padded[:, : WIDTH * 3] = rgb.reshape(HEIGHT, WIDTH * 3)
    return padded.tobytes()


def png_payload(view: str, step: int) -> bytes:
    ok, png = cv2.imencode(".png", cv2.cvtColor(pixels(view, step), cv2.COLOR_RGB2BGR))
    assert ok
    return png.tobytes()


def intrinsics(view: str) -> list[float]:
    focal = 20.0 if view == "agentview" else 14.5
    return [focal, 0.0, WIDTH / 2 - 0.5, 0.0, focal + 1.0, HEIGHT / 2 + 0.25, 0.0, 0.0, 1.0]


DISTORTION = [0.01, -0.02, 0.0, 0.0, 0.003]


def joint_positions(step: int) -> list[float]:
    return [0.0 + 0.01 * step, -0.3, 0.0, -2.2, 0.0, 2.0, 0.8, 0.02, 0.02]


def chunk_at(step: int) -> np.ndarray:
    """The chunk queried at ``step`` (a replan step): H x D, float32-exact values."""
    chunk = np.zeros((HORIZON, ACTION_DIM), np.float32)
    chunk[:, 0] = 0.125 + 0.0625 * np.arange(HORIZON) + step
    chunk[:, 6] = -1.0 if step < STEPS // 2 else 1.0
    return chunk


def executed_actions() -> list[np.ndarray]:
    actions = []
    for step in range(STEPS):
        query = step - step % REPLAN
        actions.append(chunk_at(query)[step - query])
    return actions


# -- JSON encodings ---------------------------------------------------------------------------


def foxglove_time(ns: int) -> dict[str, int]:
    return {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000}


def ros_time(ns: int) -> dict[str, int]:
    return {"sec": ns // 1_000_000_000, "nanosec": ns % 1_000_000_000}


def b64(data: bytes) -> str:
    return base64.b64encode(data).decode("ascii")


_DRAFT = "https://json-schema.org/draft/2020-12/schema"
_FOXGLOVE_TIME = {
    "type": "object",
    "title": "time",
    "properties": {
        "sec": {"type": "integer", "minimum": 0},
        "nsec": {"type": "integer", "minimum": 0, "maximum": 999_999_999},
    },
    "required": ["sec", "nsec"],
}
_ROS_TIME = {
    "type": "object",
    "properties": {
        "sec": {"type": "integer"},
        "nanosec": {"type": "integer", "minimum": 0, "maximum": 999_999_999},
    },
    "required": ["sec", "nanosec"],
}
_BYTES = {"type": "string", "contentEncoding": "base64"}
_VECTOR3 = {
    "type": "object",
    "properties": {axis: {"type": "number"} for axis in "xyz"},
    "required": list("xyz"),
}
_QUATERNION = {
    "type": "object",
    "properties": {axis: {"type": "number"} for axis in "xyzw"},
    "required": list("xyzw"),
}


def _numbers(count: int | None = None) -> dict[str, Any]:
    schema: dict[str, Any] = {"type": "array", "items": {"type": "number"}}
    if count is not None:
        schema |= {"minItems": count, "maxItems": count}
    return schema


def _object(title: str, properties: dict[str, Any], *, draft: bool = True) -> dict[str, Any]:
    schema: dict[str, Any] = {
        "title": title,
        "type": "object",
        "properties": properties,
        "required": sorted(properties),
    }
    return {"$schema": _DRAFT, **schema} if draft else schema


_MULTIARRAY = {
    "layout": {
        "type": "object",
        "properties": {
            "dim": {
                "type": "array",
                "items": {
                    "type": "object",
                    "properties": {
                        "label": {"type": "string"},
                        "size": {"type": "integer", "minimum": 0},
                        "stride": {"type": "integer", "minimum": 0},
                    },
                    "required": ["label", "size", "stride"],
                },
            },
            "data_offset": {"type": "integer", "minimum": 0},
        },
        "required": ["dim", "data_offset"],
    },
    "data": _numbers(),
}

# Schema name -> JSON Schema (Foxglove's published JSON schemas, trimmed to the fields we write).
JSON_SCHEMAS: dict[str, dict[str, Any]] = {
    "foxglove.RawImage": _object(
        "foxglove.RawImage",
        {
            "timestamp": _FOXGLOVE_TIME,
            "frame_id": {"type": "string"},
            "width": {"type": "integer", "minimum": 0},
            "height": {"type": "integer", "minimum": 0},
            "encoding": {"type": "string"},
            "step": {"type": "integer", "minimum": 0},
            "data": _BYTES,
        },
    ),
    "foxglove.CompressedImage": _object(
        "foxglove.CompressedImage",
        {
            "timestamp": _FOXGLOVE_TIME,
            "frame_id": {"type": "string"},
            "data": _BYTES,
            "format": {"type": "string"},
        },
    ),
    "foxglove.CameraCalibration": _object(
        "foxglove.CameraCalibration",
        {
            "timestamp": _FOXGLOVE_TIME,
            "frame_id": {"type": "string"},
            "width": {"type": "integer", "minimum": 0},
            "height": {"type": "integer", "minimum": 0},
            "distortion_model": {"type": "string"},
            "D": _numbers(),
            "K": _numbers(9),
            "R": _numbers(9),
            "P": _numbers(12),
        },
    ),
    "foxglove.FrameTransforms": _object(
        "foxglove.FrameTransforms",
        {
            "transforms": {
                "type": "array",
                "items": _object(
                    "foxglove.FrameTransform",
                    {
                        "timestamp": _FOXGLOVE_TIME,
                        "parent_frame_id": {"type": "string"},
                        "child_frame_id": {"type": "string"},
                        "translation": _VECTOR3,
                        "rotation": _QUATERNION,
                    },
                    draft=False,
                ),
            }
        },
    ),
    "sensor_msgs/msg/JointState": _object(
        "sensor_msgs/msg/JointState",
        {
            "header": {
                "type": "object",
                "properties": {"stamp": _ROS_TIME, "frame_id": {"type": "string"}},
                "required": ["stamp", "frame_id"],
            },
            "name": {"type": "array", "items": {"type": "string"}},
            "position": _numbers(),
            "velocity": _numbers(),
            "effort": _numbers(),
        },
    ),
    "std_msgs/msg/Float32MultiArray": _object("std_msgs/msg/Float32MultiArray", _MULTIARRAY),
    "std_msgs/msg/String": _object("std_msgs/msg/String", {"data": {"type": "string"}}),
}


def json_raw_image(view: str, step: int) -> dict[str, Any]:
    return {
        "timestamp": foxglove_time(header_time(step)),
        "frame_id": f"{view}_optical_frame",
        "width": WIDTH,
        "height": HEIGHT,
        "encoding": "rgb8",
        "step": WIDTH * 3 + RAW_PADDING,
        "data": b64(raw_payload(view, step)),
    }


def json_compressed_image(view: str, step: int) -> dict[str, Any]:
    return {
        "timestamp": foxglove_time(header_time(step)),
        "frame_id": f"{view}_optical_frame",
        "data": b64(png_payload(view, step)),
        "format": "png",
    }


def json_calibration(view: str, stamp_ns: int) -> dict[str, Any]:
    k = intrinsics(view)
    return {
        "timestamp": foxglove_time(stamp_ns),
        "frame_id": f"{view}_optical_frame",
        "width": WIDTH,
        "height": HEIGHT,
        "distortion_model": "plumb_bob",
        "D": DISTORTION,
        "K": k,
        "R": [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
        "P": [*k[0:3], 0.0, *k[3:6], 0.0, *k[6:9], 0.0],
    }


def json_transforms() -> dict[str, Any]:
    return {
        "transforms": [
            {
                "timestamp": foxglove_time(T0_NS),
                "parent_frame_id": parent,
                "child_frame_id": child,
                "translation": dict(zip("xyz", translation, strict=True)),
                "rotation": dict(zip("xyzw", rotation, strict=True)),
            }
            for parent, child, translation, rotation in TRANSFORMS
        ]
    }


def json_joint_state(step: int) -> dict[str, Any]:
    return {
        "header": {"stamp": ros_time(header_time(step)), "frame_id": ""},
        "name": list(JOINTS),
        "position": joint_positions(step),
        "velocity": [0.2] * len(JOINTS),
        "effort": [],
    }


def json_multiarray(data: np.ndarray, dims: list[tuple[str, int]]) -> dict[str, Any]:
    strides = [int(np.prod([size for _, size in dims[i:]])) for i in range(len(dims))]
    return {
        "layout": {
            "dim": [
                {"label": label, "size": size, "stride": stride}
                for (label, size), stride in zip(dims, strides, strict=True)
            ],
            "data_offset": 0,
        },
        "data": [float(v) for v in data.reshape(-1)],
    }


# -- protobuf encodings -----------------------------------------------------------------------


def proto_time(ns: int) -> Timestamp:
    return Timestamp(seconds=ns // 1_000_000_000, nanos=ns % 1_000_000_000)


def proto_raw_image(view: str, step: int) -> RawImage:
    return RawImage(
        timestamp=proto_time(header_time(step)),
        frame_id=f"{view}_optical_frame",
        width=WIDTH,
        height=HEIGHT,
        encoding="rgb8",
        step=WIDTH * 3 + RAW_PADDING,
        data=raw_payload(view, step),
    )


def proto_compressed_image(view: str, step: int) -> CompressedImage:
    return CompressedImage(
        timestamp=proto_time(header_time(step)),
        frame_id=f"{view}_optical_frame",
        data=png_payload(view, step),
        format="png",
    )


def proto_calibration(view: str, stamp_ns: int) -> CameraCalibration:
    fields = json_calibration(view, stamp_ns)
    del fields["timestamp"]
    return CameraCalibration(timestamp=proto_time(stamp_ns), **fields)


def proto_transforms() -> FrameTransforms:
    message = FrameTransforms()
    for parent, child, translation, rotation in TRANSFORMS:
        item: FrameTransform = message.transforms.add()
        item.timestamp.CopyFrom(proto_time(T0_NS))
        item.parent_frame_id = parent
        item.child_frame_id = child
        item.translation.x, item.translation.y, item.translation.z = translation
        if rotation != (0.0, 0.0, 0.0, 1.0):
            # An identity rotation is left unset, as protobuf writers do: it then decodes as
            # (0, 0, 0, 0) (proto3 has no defaults) and must still read as the identity.
            item.rotation.x, item.rotation.y, item.rotation.z, item.rotation.w = rotation
    return message


# -- writing ----------------------------------------------------------------------------------


@dataclass
class Extra:
    """An extra channel in an unknown encoding; on ``/policy/action`` it replaces the JSON one."""

    topic: str
    message_encoding: str = "cbor"


class McapOut:
    """Thin helper over ``mcap.writer.Writer``: one channel per topic, schemas deduplicated."""

    def __init__(self, writer: Writer) -> None:
        self.writer = writer
        self.channels: dict[str, int] = {}
        self.schemas: dict[tuple[str, str], int] = {}
        self.encodings: dict[str, str] = {}
        self.counts: dict[str, int] = {}

    def _schema(self, name: str, encoding: str, data: bytes) -> int:
        key = (name, encoding)
        if key not in self.schemas:
            self.schemas[key] = self.writer.register_schema(name=name, encoding=encoding, data=data)
        return self.schemas[key]

    def json_channel(self, topic: str, type_name: str, *, message_encoding: str = "json") -> None:
        text = json.dumps(JSON_SCHEMAS[type_name], indent=2).encode()
        schema_id = self._schema(type_name, "jsonschema", text)
        self._channel(topic, schema_id, message_encoding)

    def proto_channel(self, topic: str, message_class: type[ProtoMessage]) -> None:
        descriptor_set = build_file_descriptor_set(message_class)
        schema_id = self._schema(
            message_class.DESCRIPTOR.full_name, "protobuf", descriptor_set.SerializeToString()
        )
        self._channel(topic, schema_id, "protobuf")

    def schemaless_channel(self, topic: str, message_encoding: str) -> None:
        self._channel(topic, 0, message_encoding)

    def _channel(self, topic: str, schema_id: int, message_encoding: str) -> None:
        self.channels[topic] = self.writer.register_channel(
            topic=topic, message_encoding=message_encoding, schema_id=schema_id
        )
        self.encodings[topic] = message_encoding
        self.counts[topic] = 0

    def write(
        self, topic: str, payload: object, log_ns: int, publish_ns: int | None = None
    ) -> None:
        """``payload``: a JSON-able dict (json channels), a protobuf message, or raw bytes."""
        if isinstance(payload, ProtoMessage):
            data = payload.SerializeToString()
        elif isinstance(payload, bytes):
            data = payload
        else:
            data = json.dumps(payload).encode()
        self.writer.add_message(
            channel_id=self.channels[topic],
            log_time=log_ns,
            publish_time=log_ns if publish_ns is None else publish_ns,
            data=data,
            sequence=self.counts[topic],
        )
        self.counts[topic] += 1


def _validated(type_name: str, payload: dict[str, Any]) -> dict[str, Any]:
    """Check a JSON payload against the schema we store for it (keeps the fixture honest)."""
    jsonschema.validate(payload, JSON_SCHEMAS[type_name])
    return payload


def write_episode(path: Path, *, protobuf: bool, extra: Extra | None = None) -> Path:
    """Write the episode; Foxglove messages as protobuf when ``protobuf``, else all JSON."""
    with path.open("wb") as stream:
        writer = Writer(stream, compression=CompressionType.ZSTD, chunk_size=64 * 1024)
        writer.start(profile="", library="actfovea-replay tests")
        out = McapOut(writer)
        image_types: dict[str, tuple[str, type[ProtoMessage]]] = {
            "agentview": ("foxglove.RawImage", RawImage),
            "wrist": ("foxglove.CompressedImage", CompressedImage),
        }
        for view in VIEWS:
            name, message_class = image_types[view]
            if protobuf:
                out.proto_channel(IMAGE_TOPIC[view], message_class)
                out.proto_channel(CALIBRATION_TOPIC[view], CameraCalibration)
            else:
                out.json_channel(IMAGE_TOPIC[view], name)
                out.json_channel(CALIBRATION_TOPIC[view], "foxglove.CameraCalibration")
        if protobuf:
            out.proto_channel("/tf_static", FrameTransforms)
        else:
            out.json_channel("/tf_static", "foxglove.FrameTransforms")
        out.json_channel("/robot_description", "std_msgs/msg/String")
        out.json_channel("/joint_states", "sensor_msgs/msg/JointState")
        out.json_channel("/policy/action_chunk", "std_msgs/msg/Float32MultiArray")
        if extra is not None and extra.topic == "/policy/action":
            out.json_channel(
                "/policy/action",
                "std_msgs/msg/Float32MultiArray",
                message_encoding=extra.message_encoding,
            )
        else:
            out.json_channel("/policy/action", "std_msgs/msg/Float32MultiArray")
        if extra is not None and extra.topic != "/policy/action":
            out.schemaless_channel(extra.topic, extra.message_encoding)
        writer.add_metadata("actfovea.policy", POLICY.to_record())

        def encoded(topic: str, payload: dict[str, Any], type_name: str) -> object:
            if out.encodings[topic] != "json":
                return b"\xa2\x61a\x01\x61b\x02"  # some CBOR: {"a": 1, "b": 2}
            return _validated(type_name, payload)

        urdf = robot_urdf_path("panda").read_text()
        out.write(
            "/robot_description",
            _validated("std_msgs/msg/String", {"data": urdf}),
            T0_NS,
        )
        if protobuf:
            out.write("/tf_static", proto_transforms(), T0_NS)
        else:
            out.write(
                "/tf_static", _validated("foxglove.FrameTransforms", json_transforms()), T0_NS
            )
        actions = executed_actions()
        for step in range(STEPS):
            t_ns = step_time(step)
            for view in VIEWS:
                name, _ = image_types[view]
                image: object
                calibration: object
                if protobuf:
                    image = (
                        proto_raw_image(view, step)
                        if view == "agentview"
                        else proto_compressed_image(view, step)
                    )
                    calibration = proto_calibration(view, header_time(step))
                else:
                    image = _validated(
                        name,
                        json_raw_image(view, step)
                        if view == "agentview"
                        else json_compressed_image(view, step),
                    )
                    calibration = _validated(
                        "foxglove.CameraCalibration", json_calibration(view, header_time(step))
                    )
                out.write(IMAGE_TOPIC[view], image, t_ns + 8_000_000, t_ns + 2_000_000)
                out.write(CALIBRATION_TOPIC[view], calibration, t_ns + 8_000_000)
            out.write(
                "/joint_states",
                _validated("sensor_msgs/msg/JointState", json_joint_state(step)),
                t_ns + 1_000_000,
                t_ns + 500_000,
            )
            if step % REPLAN == 0:
                out.write(
                    "/policy/action_chunk",
                    _validated(
                        "std_msgs/msg/Float32MultiArray",
                        json_multiarray(chunk_at(step), [("horizon", HORIZON), ("action", 7)]),
                    ),
                    action_time(step) - 1_000_000,
                )
            out.write(
                "/policy/action",
                encoded(
                    "/policy/action",
                    json_multiarray(actions[step], [("action", ACTION_DIM)]),
                    "std_msgs/msg/Float32MultiArray",
                ),
                action_time(step),
            )
            if extra is not None and extra.topic != "/policy/action":
                out.write(extra.topic, b"\xa1\x61x\x01", t_ns + 3_000_000)
        writer.finish()
    return path


FORMATS: dict[str, Callable[[Path], Path]] = {
    "json": lambda directory: write_episode(directory / "foxglove_json.mcap", protobuf=False),
    "protobuf": lambda directory: write_episode(directory / "foxglove_proto.mcap", protobuf=True),
}


# -- expectations -----------------------------------------------------------------------------


def quaternion_matrix(xyzw: tuple[float, float, float, float]) -> np.ndarray:
    x, y, z, w = np.asarray(xyzw) / np.linalg.norm(xyzw)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def expected_pose(child: str) -> np.ndarray:
    _, _, translation, rotation = next(t for t in TRANSFORMS if t[1] == child)
    pose = np.eye(4)
    pose[:3, :3] = quaternion_matrix(rotation)
    pose[:3, 3] = translation
    return pose


EXPECTED_ROLES = {
    "/camera/agentview/image": "camera_image[agentview]",
    "/camera/agentview/calibration": "camera_info[agentview]",
    "/camera/wrist/image": "camera_image[wrist]",
    "/camera/wrist/calibration": "camera_info[wrist]",
    "/joint_states": "joint_states",
    "/policy/action": "action",
    "/policy/action_chunk": "action_chunk",
    "/tf_static": "tf_static",
    "/robot_description": "robot_description",
}


def run_info(path: Path) -> tuple[int, dict[str, Any] | None, str]:
    result = CliRunner().invoke(main, ["info", str(path), "--json", "--steps"])
    assert result.exception is None or isinstance(result.exception, SystemExit), result.exception
    document = json.loads(result.stdout) if result.stdout.strip() else None
    return result.exit_code, document, result.stderr


# -- tests ------------------------------------------------------------------------------------


@pytest.fixture(params=sorted(FORMATS))
def foxglove_log(request: pytest.FixtureRequest, tmp_path: Path) -> tuple[str, Path]:
    return request.param, FORMATS[request.param](tmp_path)


def test_info_cli_reads_foxglove_mcap(foxglove_log: tuple[str, Path]) -> None:
    kind, path = foxglove_log
    code, document, stderr = run_info(path)
    assert code == 0, stderr
    assert "ERROR" not in stderr and "WARNING" not in stderr, stderr
    assert document is not None and document["failed"] == []
    (log,) = document["logs"]
    assert log["format"] == "mcap"
    assert log["exit_code"] == 0
    assert log["problems"] == []
    assert log["steps"] == STEPS
    assert log["invalid_steps"] == 0
    topics = {t["topic"]: t for t in log["topics"]}
    assert {topic: t["role"] for topic, t in topics.items()} == EXPECTED_ROLES
    foxglove_encoding = "protobuf" if kind == "protobuf" else "json"
    for topic, t in topics.items():
        is_foxglove = topic.startswith("/camera/") or topic == "/tf_static"
        assert t["encoding"] == (foxglove_encoding if is_foxglove else "json"), topic
        assert t["dropped"] == 0, topic
    assert topics["/camera/agentview/image"]["type"] == "foxglove.RawImage"
    assert topics["/camera/wrist/image"]["type"] == "foxglove.CompressedImage"
    assert topics["/tf_static"]["type"] == "foxglove.FrameTransforms"
    assert topics["/policy/action"]["count"] == STEPS
    for topic in (*IMAGE_TOPIC.values(), "/joint_states"):
        clocks = topics[topic]["clocks"]
        assert clocks["header_stamp"] is True, topic
        assert clocks["publish_time"] == "distinct", topic

    cameras = {c["view"]: c for c in log["cameras"]}
    assert sorted(cameras) == list(VIEWS)
    for view, camera in cameras.items():
        assert camera["image_topic"] == IMAGE_TOPIC[view]
        assert camera["info_topic"] == CALIBRATION_TOPIC[view]
        assert camera["optical_frame"] == f"{view}_optical_frame"
        k = intrinsics(view)
        assert camera["intrinsics"] == {
            "width": WIDTH,
            "height": HEIGHT,
            "fx": k[0],
            "fy": k[4],
            "cx": k[2],
            "cy": k[5],
            "distortion_model": "plumb_bob",
            "distortion": DISTORTION,
        }
    assert cameras["agentview"]["extrinsics"] == {
        "source": "tf_static",
        "parent_frame": "world",
        "mount": "fixed",
        "translation_m": [1.0, 0.2, 1.1],
    }
    assert cameras["wrist"]["extrinsics"] == {
        "source": "tf_static",
        "parent_frame": "panda_hand",
        "mount": "robot link",
        "translation_m": [0.05, 0.0, 0.04],
    }
    assert log["robot"]["urdf_source"] == "topic /robot_description"
    assert log["robot"]["base_frame"] == "panda_link0"
    assert log["robot"]["ee_link"] == "panda_hand"
    assert log["policy"]["source"] == "log metadata actfovea.policy"
    assert log["policy"]["chunk_horizon"] == HORIZON

    rows = log["step_table"]
    assert len(rows) == STEPS
    for step, row in enumerate(rows):
        assert row["t_ns"] == str(action_time(step))
        assert row["joint_state_header_ns"] == str(header_time(step))
        for view in VIEWS:
            assert row[f"{view}_header_ns"] == str(header_time(step))
            assert row[f"{view}_log_ns"] == str(step_time(step) + 8_000_000)
        assert row["chunk_query_step"] == step - step % REPLAN
        assert row["chunk_horizon"] == HORIZON
        assert row["q_panda_joint1"] == pytest.approx(joint_positions(step)[0])


def test_load_episode_reads_foxglove_mcap(foxglove_log: tuple[str, Path]) -> None:
    _, path = foxglove_log
    episode, problems = load_episode(path, keep_images=True)
    assert problems == []
    assert episode.views == VIEWS
    assert len(episode.steps) == STEPS
    assert episode.policy.control_hz == 20.0
    assert episode.policy.action_space is ActionSpace.EE_DELTA

    calibration = episode.calibration
    assert calibration.base_frame == "panda_link0"
    assert calibration.world_from_base is not None
    np.testing.assert_allclose(calibration.world_from_base, np.eye(4), atol=1e-12)
    for view in VIEWS:
        camera = calibration.cameras[view]
        assert camera.intrinsics is not None
        assert (camera.intrinsics.width, camera.intrinsics.height) == (WIDTH, HEIGHT)
        np.testing.assert_array_equal(camera.intrinsics.k, np.reshape(intrinsics(view), (3, 3)))
        np.testing.assert_array_equal(camera.intrinsics.distortion, DISTORTION)
        assert camera.intrinsics.distortion_model == "plumb_bob"
        assert camera.extrinsics is not None
        assert camera.extrinsics.optical_frame == f"{view}_optical_frame"
    fixed = calibration.cameras["agentview"].extrinsics
    wrist = calibration.cameras["wrist"].extrinsics
    assert fixed is not None and wrist is not None
    assert (fixed.parent_frame, fixed.on_robot_link) == ("world", False)
    assert (wrist.parent_frame, wrist.on_robot_link) == ("panda_hand", True)
    np.testing.assert_allclose(
        fixed.parent_from_optical, expected_pose("agentview_optical_frame"), atol=1e-7
    )
    np.testing.assert_allclose(
        wrist.parent_from_optical, expected_pose("wrist_optical_frame"), atol=1e-7
    )

    actions = executed_actions()
    for index, step in enumerate(episode.steps):
        assert step.index == index
        assert step.valid
        assert step.t_ns == action_time(index)
        assert step.action.stamps.log_ns == action_time(index)
        np.testing.assert_array_equal(step.action.action, actions[index])
        assert step.chunk is not None
        query = index - index % REPLAN
        assert step.chunk.query_step == query
        np.testing.assert_array_equal(step.chunk.message.actions, chunk_at(query))
        joints = step.joint_state
        assert joints is not None
        assert joints.names == JOINTS
        np.testing.assert_allclose(joints.positions, joint_positions(index))
        assert joints.stamps.header_ns == header_time(index)
        assert joints.stamps.log_ns == step_time(index) + 1_000_000
        assert joints.stamps.publish_ns == step_time(index) + 500_000
        for view in VIEWS:
            image = step.images[view]
            assert image is not None
            assert image.frame_id == f"{view}_optical_frame"
            assert image.stamps.header_ns == header_time(index)
            assert image.stamps.publish_ns == step_time(index) + 2_000_000
            rgb = image.rgb()
            assert rgb.shape == (HEIGHT, WIDTH, 3)
            assert rgb.dtype == np.uint8
            np.testing.assert_array_equal(rgb, pixels(view, index))


def test_unknown_encoding_on_unused_topic_only_warns(tmp_path: Path) -> None:
    path = write_episode(
        tmp_path / "with_cbor.mcap", protobuf=True, extra=Extra("/diagnostics/cbor_blob")
    )
    code, document, stderr = run_info(path)
    assert code == 0, stderr
    warnings = [line for line in stderr.splitlines() if line.startswith("WARNING:")]
    assert len(warnings) == 1, stderr
    assert "with_cbor.mcap" in warnings[0]
    assert "/diagnostics/cbor_blob" in warnings[0]
    assert "ERROR" not in stderr
    assert document is not None
    (log,) = document["logs"]
    assert log["steps"] == STEPS
    topics = {t["topic"]: t for t in log["topics"]}
    assert topics["/diagnostics/cbor_blob"]["role"] is None
    assert topics["/diagnostics/cbor_blob"]["encoding"] == "other"
    assert [p["kind"] for p in log["problems"]] == ["unused_topic"]

    episode, problems = load_episode(path)
    assert len(episode.steps) == STEPS
    assert [(p.kind.value, p.topic) for p in problems] == [
        ("unused_topic", "/diagnostics/cbor_blob")
    ]


def test_unknown_encoding_on_action_topic_fails(tmp_path: Path) -> None:
    path = write_episode(
        tmp_path / "cbor_action.mcap", protobuf=False, extra=Extra("/policy/action")
    )
    code, document, stderr = run_info(path)
    assert code == 1
    lines = stderr.splitlines()
    assert len(lines) == 1, stderr
    (line,) = lines
    assert line.startswith("ERROR: cbor_action.mcap")
    assert "topic /policy/action" in line
    assert "'cbor'" in line
    assert document is not None
    assert document["logs"] == []
    assert [f["file"] for f in document["failed"]] == ["cbor_action.mcap"]
