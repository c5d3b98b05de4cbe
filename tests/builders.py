"""Build small logs in tmp_path for tests: the same content in every format we read.

The content follows the log contract (docs/log-format.md) with a simple scripted motion; it does
not need to be physically exact, only deterministic and identical across formats.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from actfovea_replay.assets import robot_urdf_path
from actfovea_replay.ingest.readers.base import LogFormat
from actfovea_replay.ingest.writers import LogWriter, McapLogWriter, open_writer
from actfovea_replay.model import (
    ActionChunkMessage,
    ActionMessage,
    CameraInfoMessage,
    ImageEncoding,
    ImageMessage,
    JointStateMessage,
    Message,
    PolicyMetadata,
    PoseMessage,
    Stamps,
    TextMessage,
    TransformMessage,
)
from actfovea_replay.model.messages import frozen_array
from actfovea_replay.model.policy import ActionSpace

T0_NS = 1_760_000_000_000_000_000
PERIOD_NS = 50_000_000  # 20 Hz control
LATENCY_NS = 8_000_000
PANDA_JOINTS = (
    *tuple(f"panda_joint{i}" for i in range(1, 8)),
    "panda_finger_joint1",
    "panda_finger_joint2",
)

SUFFIX = {
    LogFormat.MCAP: ".mcap",
    LogFormat.ROS1: ".bag",
    LogFormat.ROS2_SQLITE3: "",
    LogFormat.ROS2_MCAP: "",
}

TOPIC_TYPES = {
    "/robot_description": "std_msgs/msg/String",
    "/tf_static": "tf2_msgs/msg/TFMessage",
    "/camera/agentview/image_raw": "sensor_msgs/msg/Image",
    "/camera/agentview/camera_info": "sensor_msgs/msg/CameraInfo",
    "/camera/wrist/image_raw/compressed": "sensor_msgs/msg/CompressedImage",
    "/camera/wrist/camera_info": "sensor_msgs/msg/CameraInfo",
    "/joint_states": "sensor_msgs/msg/JointState",
    "/ee_pose": "geometry_msgs/msg/PoseStamped",
    "/policy/action_chunk": "trajectory_msgs/msg/JointTrajectory",
    "/policy/action": "std_msgs/msg/Float32MultiArray",
}

POLICY = PolicyMetadata(
    control_hz=20.0,
    action_space=ActionSpace.EE_DELTA,
    position_scale_m=0.05,
    rotation_scale_rad=0.5,
    gripper_index=6,
    ee_link="tcp",
    chunk_horizon=10,
    replan_steps=5,
    instruction="reach the red cube",
)


def _stamps(t_ns: int, latency_ns: int = LATENCY_NS) -> tuple[Stamps, int, int]:
    log_ns = t_ns + latency_ns
    publish_ns = t_ns + latency_ns // 4
    return Stamps(log_ns=log_ns, publish_ns=publish_ns, header_ns=t_ns), log_ns, publish_ns


def camera_info(view: str, size: int, t_ns: int) -> CameraInfoMessage:
    focal = size / (2 * np.tan(np.deg2rad(35)))
    k = np.array([[focal, 0, size / 2], [0, focal, size / 2], [0, 0, 1]])
    stamps, _, _ = _stamps(t_ns)
    return CameraInfoMessage(
        stamps=stamps,
        frame_id=f"{view}_optical_frame",
        width=size,
        height=size,
        k=frozen_array(k),
        distortion_model="plumb_bob",
        distortion=frozen_array(np.zeros(5)),
    )


def image(view: str, step: int, size: int, t_ns: int, *, compressed: bool) -> ImageMessage:
    rgb = np.zeros((size, size, 3), np.uint8)
    rgb[:, :, 1] = 60
    center = (int(20 + step * 1.5) % size, size // 2)
    cv2.circle(rgb, center, 6, (220, 30, 30), -1)
    stamps, _, _ = _stamps(t_ns)
    if compressed:
        ok, png = cv2.imencode(".png", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
        assert ok
        return ImageMessage(
            stamps=stamps,
            frame_id=f"{view}_optical_frame",
            encoding=ImageEncoding.PNG,
            data=png.tobytes(),
        )
    return ImageMessage(
        stamps=stamps,
        frame_id=f"{view}_optical_frame",
        encoding=ImageEncoding.RGB8,
        data=rgb.tobytes(),
        width=size,
        height=size,
        step=size * 3,
    )


@dataclass
class LogSpec:
    """What to write; tests tweak fields to build bad inputs."""

    steps: int = 12
    size: int = 32
    horizon: int = 10
    replan: int = 5
    topics: dict[str, str] = field(default_factory=lambda: dict(TOPIC_TYPES))
    policy: PolicyMetadata | None = POLICY
    # Hook to write extra or malformed messages: called with (writer, step, t_ns).
    extra: Callable[[LogWriter, int, int], None] | None = None
    # Hook to replace any per-step message before it is written: (topic, step, message) -> message.
    override: Callable[[str, int, Message], Message] | None = None
    header_stamp_offset: Callable[[int], int] | None = None
    mcap_chunk_size: int | None = None


def write_log(path: Path, log_format: LogFormat, spec: LogSpec | None = None) -> Path:
    """Write the synthetic log; returns its path (suffix added per format)."""
    spec = spec or LogSpec()
    target = path.with_name(path.name + SUFFIX[log_format]) if not path.suffix else path
    urdf = robot_urdf_path("panda").read_text()
    if log_format is LogFormat.MCAP and spec.mcap_chunk_size is not None:
        opened: LogWriter = McapLogWriter(target, chunk_size=spec.mcap_chunk_size)
    else:
        opened = open_writer(target, log_format)
    with opened as writer:

        def emit(
            topic: str, step: int, message: Message, log_ns: int, publish_ns: int | None = None
        ) -> None:
            if topic not in spec.topics:
                return
            if spec.override is not None:
                message = spec.override(topic, step, message)
            writer.write(topic, message, log_ns=log_ns, publish_ns=publish_ns)

        for topic, type_name in spec.topics.items():
            writer.add_topic(topic, type_name)
        if spec.policy is not None:
            writer.set_metadata("actfovea.policy", spec.policy.to_record())
        t0_stamps, _, _ = _stamps(T0_NS, 0)
        if "/robot_description" in spec.topics:
            writer.write(
                "/robot_description", TextMessage(stamps=t0_stamps, text=urdf), log_ns=T0_NS
            )
        if "/tf_static" in spec.topics:
            transforms = (
                TransformMessage(
                    stamps=t0_stamps,
                    parent_frame="world",
                    child_frame="panda_link0",
                    translation=frozen_array([0.0, 0.0, 0.0]),
                    rotation_xyzw=frozen_array([0.0, 0.0, 0.0, 1.0]),
                ),
                TransformMessage(
                    stamps=t0_stamps,
                    parent_frame="world",
                    child_frame="agentview_optical_frame",
                    translation=frozen_array([1.0, 0.0, 1.0]),
                    rotation_xyzw=frozen_array([0.653, -0.653, 0.271, -0.271]),
                ),
                TransformMessage(
                    stamps=t0_stamps,
                    parent_frame="panda_hand",
                    child_frame="wrist_optical_frame",
                    translation=frozen_array([0.05, 0.0, 0.04]),
                    rotation_xyzw=frozen_array([0.0, 0.0, 0.0, 1.0]),
                ),
            )
            writer.write("/tf_static", transforms, log_ns=T0_NS)
        chunk: np.ndarray | None = None
        query = 0
        for step in range(spec.steps):
            t_ns = T0_NS + (step + 1) * PERIOD_NS
            header_t = t_ns + (spec.header_stamp_offset(step) if spec.header_stamp_offset else 0)
            for view, topic in (
                ("agentview", "/camera/agentview/image_raw"),
                ("wrist", "/camera/wrist/image_raw/compressed"),
            ):
                compressed = topic.endswith("compressed")
                frame = image(view, step, spec.size, header_t, compressed=compressed)
                emit(topic, step, frame, t_ns + LATENCY_NS, t_ns + 2_000_000)
                info = camera_info(view, spec.size, header_t)
                info_topic = f"/camera/{view}/camera_info"
                emit(info_topic, step, info, t_ns + LATENCY_NS, t_ns + 2_000_000)
            q = np.array([0.0, -0.3, 0.0, -2.2, 0.0, 2.0, 0.8, 0.02, 0.02]) + 0.01 * step
            joints = JointStateMessage(
                stamps=Stamps(
                    log_ns=t_ns + 1_000_000, publish_ns=t_ns + 500_000, header_ns=header_t
                ),
                names=PANDA_JOINTS,
                positions=frozen_array(q),
                velocities=frozen_array(np.full(9, 0.2)),
            )
            emit("/joint_states", step, joints, t_ns + 1_000_000, t_ns + 500_000)
            pose = PoseMessage(
                stamps=Stamps(log_ns=t_ns + 1_000_000, header_ns=header_t),
                frame_id="panda_link0",
                position=frozen_array([0.4 + 0.005 * step, 0.0, 0.3]),
                orientation_xyzw=frozen_array([1.0, 0.0, 0.0, 0.0]),
            )
            emit("/ee_pose", step, pose, t_ns + 1_000_000)
            log_action = t_ns + LATENCY_NS + 2_000_000
            if step % spec.replan == 0:
                chunk = np.zeros((spec.horizon, 7))
                chunk[:, 0] = 0.1 + 0.01 * np.arange(spec.horizon)
                chunk[:, 6] = -1.0 if step < spec.steps // 2 else 1.0
                query = step
                chunk_message = ActionChunkMessage(
                    stamps=Stamps(log_ns=log_action - 1_000_000),
                    actions=frozen_array(chunk),
                    conditioning_stamp_ns=header_t,
                    time_from_start_ns=tuple(k * PERIOD_NS for k in range(spec.horizon)),
                )
                emit("/policy/action_chunk", step, chunk_message, log_action - 1_000_000)
            if chunk is not None:
                action = ActionMessage(
                    stamps=Stamps(log_ns=log_action), action=frozen_array(chunk[step - query])
                )
                emit("/policy/action", step, action, log_action)
            if spec.extra is not None:
                spec.extra(writer, step, t_ns)
    return target
