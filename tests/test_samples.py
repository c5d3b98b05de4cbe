"""The scripted sample log: reproducible, readable with plain mcap, physically consistent."""

from __future__ import annotations

from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from log_meaning import assert_same_meaning, log_differences
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

from actfovea_replay.ingest.readers import LogFormat, open_log
from actfovea_replay.kinematics import make_kinematics
from actfovea_replay.model.calibration import transform_matrix
from actfovea_replay.samples import ScriptedTruth, scripted, write_scripted_log

COMMITTED = Path(__file__).resolve().parents[1] / "sample_logs" / "scripted_reach.mcap"
NS_PER_S = 1_000_000_000
IMAGE_TOPICS = tuple(f"/camera/{view}/image_raw/compressed" for view in scripted.VIEWS)
EXPECTED_COUNTS = {
    "/robot_description": 1,
    "/tf_static": 1,
    "/camera/agentview/image_raw/compressed": 60,
    "/camera/agentview/camera_info": 60,
    "/camera/wrist/image_raw/compressed": 60,
    "/camera/wrist/camera_info": 60,
    "/joint_states": 121,
    "/ee_pose": 121,
    "/policy/action_chunk": 12,
    "/policy/action": 60,
}


@pytest.fixture(scope="module")
def default_run(tmp_path_factory: pytest.TempPathFactory) -> ScriptedTruth:
    """The default sample, regenerated into a temporary folder."""
    return write_scripted_log(tmp_path_factory.mktemp("scripted") / "scripted_reach.mcap")


@pytest.fixture(scope="module")
def decoded(default_run: ScriptedTruth) -> dict[str, list[tuple[int, int, Any]]]:
    """topic -> [(log_ns, publish_ns, decoded ROS message)] in log order, via plain mcap."""
    out: dict[str, list[tuple[int, int, Any]]] = defaultdict(list)
    with default_run.path.open("rb") as stream:
        reader = make_reader(stream, decoder_factories=[DecoderFactory()])
        for _, channel, message, ros in reader.iter_decoded_messages(log_time_order=True):
            out[channel.topic].append((message.log_time, message.publish_time, ros))
    return dict(out)


def _stamp_ns(header: Any) -> int:
    return int(header.stamp.sec) * NS_PER_S + int(header.stamp.nanosec)


def _transforms(decoded: dict[str, list[tuple[int, int, Any]]]) -> dict[str, Any]:
    (_, _, tf_static) = decoded["/tf_static"][0]
    return {item.child_frame_id: item for item in tf_static.transforms}


def _matrix(item: Any) -> np.ndarray:
    t, r = item.transform.translation, item.transform.rotation
    return transform_matrix(np.array([t.x, t.y, t.z]), np.array([r.x, r.y, r.z, r.w]))


def test_regeneration_means_what_the_committed_sample_means(
    default_run: ScriptedTruth,
) -> None:
    """The committed sample was written on another machine: its bytes depend on the BLAS
    kernel's last bits (IK, JPEG, zstd), so it is compared by meaning (tests/log_meaning.py);
    byte identity is checked between two runs here."""
    assert COMMITTED.is_file(), "run `python -m actfovea_replay.samples.scripted`"
    assert_same_meaning(default_run.path, COMMITTED)
    assert COMMITTED.stat().st_size < 2_000_000


def test_same_seed_is_identical_and_other_seeds_differ(
    default_run: ScriptedTruth, tmp_path: Path
) -> None:
    again = write_scripted_log(tmp_path / "again.mcap")
    other = write_scripted_log(tmp_path / "other.mcap", seed=1)
    assert again.path.read_bytes() == default_run.path.read_bytes()
    assert other.path.read_bytes() != default_run.path.read_bytes()
    assert not np.array_equal(other.cube_center_world, default_run.cube_center_world)
    # The comparison by meaning sees another scene: it is no test that cannot fail.
    assert log_differences(other.path, default_run.path)


def test_topics_counts_and_metadata_with_plain_mcap(
    default_run: ScriptedTruth, decoded: dict[str, list[tuple[int, int, Any]]]
) -> None:
    assert {topic: len(items) for topic, items in decoded.items()} == EXPECTED_COUNTS
    assert dict(default_run.message_counts) == EXPECTED_COUNTS
    with default_run.path.open("rb") as stream:
        reader = make_reader(stream)
        summary = reader.get_summary()
        assert summary is not None
        types = {
            channel.topic: summary.schemas[channel.schema_id].name
            for channel in summary.channels.values()
        }
        metadata = {record.name: record.metadata for record in reader.iter_metadata()}
    assert types == dict(default_run.topics)
    assert metadata["actfovea.policy"] == {
        "control_hz": "20.0",
        "action_space": "ee_delta",
        "position_scale_m": "0.05",
        "rotation_scale_rad": "0.5",
        "gripper_index": "6",
        "ee_link": "tcp",
        "chunk_horizon": "10",
        "replan_steps": "5",
        "instruction": "reach the red cube",
    }
    (_, _, description) = decoded["/robot_description"][0]
    assert '<robot name="panda">' in description.data
    log_times = [log_ns for items in decoded.values() for log_ns, _, _ in items]
    assert min(log_times) == scripted.T0_NS


def test_executed_actions_equal_the_chunk_in_force(
    decoded: dict[str, list[tuple[int, int, Any]]],
) -> None:
    stream = sorted(
        [(log_ns, 0, "chunk", ros) for log_ns, _, ros in decoded["/policy/action_chunk"]]
        + [(log_ns, 1, "action", ros) for log_ns, _, ros in decoded["/policy/action"]],
        key=lambda item: (item[0], item[1]),
    )
    image_stamps = {_stamp_ns(ros.header) for _, _, ros in decoded[IMAGE_TOPICS[0]]}
    steps = 0
    query_steps: list[int] = []
    chunk: Any = None
    for _, _, kind, ros in stream:
        if kind == "chunk":
            chunk, query = ros, steps
            query_steps.append(steps)
            assert len(chunk.points) == scripted.CHUNK_HORIZON
            assert _stamp_ns(chunk.header) in image_stamps  # conditioned on a logged frame
            offsets = [
                p.time_from_start.sec * NS_PER_S + p.time_from_start.nanosec for p in chunk.points
            ]
            assert offsets == [k * scripted.CONTROL_PERIOD_NS for k in range(len(offsets))]
            continue
        assert chunk is not None, "an action before any chunk"
        executed = np.asarray(ros.data, dtype=np.float32)
        predicted = np.asarray(chunk.points[steps - query].positions, dtype=np.float32)
        assert executed.shape == (7,)
        assert np.array_equal(executed, predicted), f"step {steps}"
        assert steps - query < scripted.REPLAN_STEPS
        steps += 1
    assert steps == 60
    assert query_steps == list(range(0, 60, scripted.REPLAN_STEPS))


def test_tcp_projects_inside_both_images(
    decoded: dict[str, list[tuple[int, int, Any]]],
) -> None:
    transforms = _transforms(decoded)
    assert transforms["panda_link0"].header.frame_id == "world"
    assert transforms["agentview_optical_frame"].header.frame_id == "world"
    assert transforms["wrist_optical_frame"].header.frame_id == "panda_hand"
    world_from_base = _matrix(transforms["panda_link0"])
    agentview_from_world = np.linalg.inv(_matrix(transforms["agentview_optical_frame"]))
    wrist_from_hand = np.linalg.inv(_matrix(transforms["wrist_optical_frame"]))
    (_, _, description) = decoded["/robot_description"][0]
    kinematics = make_kinematics(description.data)
    q0 = np.asarray(decoded["/joint_states"][0][2].position)[:8]
    hand_from_tcp = np.linalg.inv(kinematics.link_pose(q0, "panda_hand")) @ kinematics.link_pose(
        q0, "tcp"
    )
    tcp_by_stamp = {}
    for _, _, pose in decoded["/ee_pose"]:
        assert pose.header.frame_id == "panda_link0"
        p = pose.pose.position
        tcp_by_stamp[_stamp_ns(pose.header)] = np.array([p.x, p.y, p.z, 1.0])
    for view in scripted.VIEWS:
        infos = decoded[f"/camera/{view}/camera_info"]
        assert len(infos) == 60
        for _, _, info in infos:
            assert info.distortion_model == "plumb_bob"
            k = np.asarray(info.k).reshape(3, 3)
            stamp = _stamp_ns(info.header)
            if view == "agentview":  # an ee pose is sampled at every capture time
                point = agentview_from_world @ world_from_base @ tcp_by_stamp[stamp]
            else:  # the tcp is fixed in the hand frame the wrist camera is mounted on
                point = wrist_from_hand @ hand_from_tcp[:, 3]
            assert point[2] > 0.0, f"{view}: tcp behind the camera at {stamp}"
            u, v, w = k @ point[:3]
            assert 0.0 <= u / w < info.width, (view, stamp, u / w)
            assert 0.0 <= v / w < info.height, (view, stamp, v / w)


def test_proprioception_and_actions_agree(
    decoded: dict[str, list[tuple[int, int, Any]]],
) -> None:
    names = tuple(decoded["/joint_states"][0][2].name)
    assert names[:7] == tuple(f"panda_joint{i}" for i in range(1, 8))
    assert names[7:] == ("panda_finger_joint1", "panda_finger_joint2")
    (_, _, description) = decoded["/robot_description"][0]
    kinematics = make_kinematics(description.data)
    q = np.array([np.asarray(js.position)[:8] for _, _, js in decoded["/joint_states"]])
    poses = np.array(
        [
            [p.pose.position.x, p.pose.position.y, p.pose.position.z]
            for _, _, p in decoded["/ee_pose"]
        ]
    )
    np.testing.assert_allclose(kinematics.link_poses(q, "tcp")[:, :3, 3], poses, atol=1e-9)

    # Executed position actions are the tcp displacement over the next control period.
    stamps = [_stamp_ns(p.header) for _, _, p in decoded["/ee_pose"]]
    tick = {stamp: i for i, stamp in enumerate(stamps)}
    actions = np.array([np.asarray(a.data) for _, _, a in decoded["/policy/action"]])
    ticks = [tick[scripted.T0_NS + k * scripted.CONTROL_PERIOD_NS] for k in range(61)]
    displacement = np.diff(poses[ticks], axis=0) / scripted.POSITION_SCALE_M
    np.testing.assert_allclose(actions[:, :3], displacement, atol=1e-6)
    assert np.abs(actions[:, 3:6]).max() < 1e-6
    assert set(actions[:, 6].tolist()) == {-1.0, 1.0}
    assert np.abs(actions[:, :6]).max() <= 1.0
    # The reach ends at the cube: the tcp moves down to the table and the fingers close.
    assert poses[-1, 2] < 0.03 < poses[0, 2]
    assert decoded["/joint_states"][-1][2].position[7] < scripted.FINGER_OPEN_M


def test_clocks_follow_the_documented_latencies(
    decoded: dict[str, list[tuple[int, int, Any]]],
) -> None:
    for topic in IMAGE_TOPICS:
        for log_ns, publish_ns, image in decoded[topic]:
            stamp = _stamp_ns(image.header)
            assert log_ns - stamp == scripted.CAMERA_LOG_LATENCY_NS
            assert publish_ns - stamp == scripted.CAMERA_PUBLISH_LATENCY_NS
            assert (stamp - scripted.T0_NS) % scripted.CONTROL_PERIOD_NS == 0
            assert image.format == "jpeg"
    js_stamps = [_stamp_ns(js.header) for _, _, js in decoded["/joint_states"]]
    assert np.all(np.diff(js_stamps) == scripted.CONTROL_PERIOD_NS // 2)
    action_logs = [log_ns for log_ns, _, _ in decoded["/policy/action"]]
    image_logs = [log_ns for log_ns, _, _ in decoded[IMAGE_TOPICS[1]]]
    assert all(a > i for a, i in zip(action_logs, image_logs, strict=True))


@pytest.mark.parametrize(
    "log_format", [LogFormat.ROS2_SQLITE3, LogFormat.ROS2_MCAP, LogFormat.ROS1]
)
def test_writes_the_other_formats(log_format: LogFormat, tmp_path: Path) -> None:
    path = tmp_path / ("run.bag" if log_format is LogFormat.ROS1 else "run")
    truth = write_scripted_log(path, log_format, steps=scripted.MIN_STEPS, image_size=32)
    assert path.exists()
    if log_format is LogFormat.ROS1:
        assert (tmp_path / "run.policy.yaml").is_file()  # ROS 1 bags keep no metadata
    with open_log(path) as reader:
        counts = {topic: info.message_count for topic, info in reader.channels().items()}
    assert counts == dict(truth.message_counts)
    assert counts["/policy/action"] == scripted.MIN_STEPS


def test_raw_images_and_argument_checks(tmp_path: Path) -> None:
    truth = write_scripted_log(tmp_path / "raw.mcap", compressed=False, steps=10, image_size=24)
    assert truth.topics["/camera/wrist/image_raw"] == "sensor_msgs/msg/Image"
    with truth.path.open("rb") as stream:
        reader = make_reader(stream, decoder_factories=[DecoderFactory()])
        images = [
            ros for _, _, _, ros in reader.iter_decoded_messages(topics=["/camera/wrist/image_raw"])
        ]
    assert len(images) == 10
    assert (images[0].width, images[0].height, images[0].encoding) == (24, 24, "rgb8")
    assert len(images[0].data) == 24 * 24 * 3
    with pytest.raises(ValueError, match="steps"):
        write_scripted_log(tmp_path / "short.mcap", steps=3)


def test_main_writes_the_requested_log(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "cli.mcap"
    assert scripted.main(["--out", str(out), "--steps", "10", "--seed", "3"]) == 0
    assert out.is_file()
    assert "10 steps" in capsys.readouterr().out
