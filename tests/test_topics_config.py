"""Role detection, topic maps, the config tree and its schema."""

from __future__ import annotations

import json

import pytest
from hypothesis import given
from hypothesis import strategies as st

from actfovea_replay.config import ActFoveaConfig, IngestConfig, KinematicsConfig
from actfovea_replay.errors import ConfigError, UsageError
from actfovea_replay.ingest.readers.base import ChannelInfo, MessageEncoding
from actfovea_replay.ingest.topics import TopicMap, assign_roles, view_name
from actfovea_replay.model.roles import Role, RoleKey


def _channels(**types: str) -> dict[str, ChannelInfo]:
    return {
        topic: ChannelInfo(topic=topic, type_name=t, encoding=MessageEncoding.CDR, message_count=1)
        for topic, t in types.items()
    }


@pytest.mark.parametrize(
    ("topic", "view"),
    [
        ("/camera/agentview/image_raw", "agentview"),
        ("/camera/agentview/image_raw/compressed", "agentview"),
        ("/camera/wrist/camera_info", "wrist"),
        ("/cams/front/color/compressed", "front"),
        ("/robot0_eye_in_hand/image", "robot0_eye_in_hand"),
        ("/image_raw", "camera"),
    ],
)
def test_view_names(topic, view):
    assert view_name(topic) == view


@given(st.lists(st.text("abcdefgh_", min_size=1, max_size=6), min_size=1, max_size=4))
def test_view_name_ignores_image_suffixes(segments):
    base = "/" + "/".join(segments)
    if view_name(base) != segments[-1]:
        return  # the base itself ends in a suffix word; nothing to compare
    for suffix in ("/image_raw", "/image_raw/compressed", "/color/compressed", "/camera_info"):
        assert view_name(base + suffix) == segments[-1]


def test_detection_by_name_then_unambiguous_type():
    channels = _channels(
        **{
            "/arm/joint_states": "sensor_msgs/msg/JointState",
            "/vla/chunk": "trajectory_msgs/msg/JointTrajectory",
            "/vla/cmd": "std_msgs/msg/Float32MultiArray",
            "/cams/front/color/compressed": "sensor_msgs/msg/CompressedImage",
            "/cams/front/color/image_raw": "sensor_msgs/msg/Image",
            "/cams/front/camera_info": "sensor_msgs/msg/CameraInfo",
            "/tf_static": "tf2_msgs/msg/TFMessage",
            "/tf": "tf2_msgs/msg/TFMessage",
        }
    )
    roles = assign_roles(channels)
    assert roles.topic_of(Role.JOINT_STATES) == "/arm/joint_states"
    assert roles.topic_of(Role.ACTION_CHUNK) == "/vla/chunk"
    assert roles.topic_of(Role.ACTION) == "/vla/cmd"
    assert roles.topic_of(Role.TF_STATIC) == "/tf_static"
    assert roles.topic_of(Role.CAMERA_IMAGE, "front") == "/cams/front/color/image_raw"  # raw wins
    assert roles.topic_of(Role.CAMERA_INFO, "front") == "/cams/front/camera_info"
    assert any("ignoring /cams/front/color/compressed" in note for note in roles.notes)
    compressed_first = assign_roles(channels, prefer_raw_images=False)
    assert compressed_first.topic_of(Role.CAMERA_IMAGE, "front") == "/cams/front/color/compressed"


def test_ambiguous_roles_are_left_unassigned_with_a_hint():
    channels = _channels(
        **{
            "/left/joint_states": "sensor_msgs/msg/JointState",
            "/right/joint_states": "sensor_msgs/msg/JointState",
        }
    )
    roles = assign_roles(channels)
    assert roles.topic_of(Role.JOINT_STATES) is None
    assert any("key 'joint_states'" in note for note in roles.notes)


def test_topic_map_overrides_detection(tmp_path):
    path = tmp_path / "run.topics.yaml"
    path.write_text(
        "joint_states: /right/joint_states\nee_pose: null\naction: /cmd\n"
        "cameras:\n  front: {image: /cam/img, info: /cam/info}\n"
    )
    topic_map = TopicMap.load(path)
    channels = _channels(
        **{
            "/left/joint_states": "sensor_msgs/msg/JointState",
            "/right/joint_states": "sensor_msgs/msg/JointState",
            "/ee_pose": "geometry_msgs/msg/PoseStamped",
            "/cmd": "std_msgs/msg/Float32MultiArray",
            "/cam/img": "sensor_msgs/msg/Image",
            "/cam/info": "sensor_msgs/msg/CameraInfo",
            "/camera/other/image_raw": "sensor_msgs/msg/Image",
        }
    )
    roles = assign_roles(channels, topic_map)
    assert roles.topic_of(Role.JOINT_STATES) == "/right/joint_states"
    assert roles.topic_of(Role.EE_POSE) is None  # null: the map says the log has none
    assert roles.views == ("front",)  # the map's cameras replace detection
    assert roles.topic_roles["/cam/info"] == RoleKey(Role.CAMERA_INFO, "front")
    assert roles.source == "topic map run.topics.yaml"


def test_topic_map_naming_absent_topics_is_a_usage_error(tmp_path):
    path = tmp_path / "map.yaml"
    path.write_text("action: /nope\n")
    with pytest.raises(UsageError, match=r"names topic\(s\) \['/nope'\] that the log lacks"):
        assign_roles(_channels(**{"/cmd": "std_msgs/msg/Float32MultiArray"}), TopicMap.load(path))


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("action: vla/cmd\n", "invalid topic map at action: 'vla/cmd' does not match"),
        (
            "cameras:\n  front: {info: /x}\n",
            "invalid topic map at cameras/front: 'image' is a required",
        ),
        ("- /a\n", "invalid topic map at \\(top level\\)"),
    ],
)
def test_topic_map_schema_errors(tmp_path, text, message):
    path = tmp_path / "map.yaml"
    path.write_text(text)
    with pytest.raises(ConfigError, match=message):
        TopicMap.load(path)


def test_config_defaults_are_pinned():
    defaults = ActFoveaConfig().to_dict()
    assert {key: defaults[key] for key in ("ingest", "kinematics")} == {
        "ingest": {
            "world_frame": "world",
            "header_lag_warn_ms": 50.0,
            "prefer_raw_images": True,
            "max_image_pixels": 8192 * 8192,
        },
        "kinematics": {
            "backend": "mujoco",
            "tcp_link_candidates": ["tcp", "panda_tcp", "tool0", "ee_link"],
        },
    }


def test_config_round_trips_through_yaml_and_json(tmp_path):
    config = ActFoveaConfig(
        ingest=IngestConfig(world_frame="map", header_lag_warn_ms=10.0),
        kinematics=KinematicsConfig(tcp_link_candidates=("gripper_tcp",)),
    )
    json_path = tmp_path / "c.json"
    json_path.write_text(json.dumps(config.to_dict()))
    assert ActFoveaConfig.load(json_path) == config
    yaml_path = tmp_path / "c.yaml"
    yaml_path.write_text(
        "ingest:\n  world_frame: map\n  header_lag_warn_ms: 10\n"
        "kinematics:\n  tcp_link_candidates: [gripper_tcp]\n"
    )
    assert ActFoveaConfig.load(yaml_path) == config


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("ingest:\n  world_fram: map\n", "Additional properties are not allowed"),
        ("kinematics:\n  backend: pinocchio\n", "'pinocchio' is not one of"),
        ("ingest:\n  header_lag_warn_ms: -1\n", "-1 is less than the minimum of 0"),
    ],
)
def test_config_validation_names_file_and_path(tmp_path, text, message):
    path = tmp_path / "bad.yaml"
    path.write_text(text)
    with pytest.raises(ConfigError, match=f"bad.yaml: invalid config at .*{message}"):
        ActFoveaConfig.load(path)


def test_a_default_named_topic_is_not_claimed_by_another_role():
    # The only float array is named /policy/action: it must not be taken as the chunk by type.
    roles = assign_roles(_channels(**{"/policy/action": "std_msgs/msg/Float32MultiArray"}))
    assert roles.topic_of(Role.ACTION) == "/policy/action"
    assert roles.topic_of(Role.ACTION_CHUNK) is None
