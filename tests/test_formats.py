"""The same episode read from MCAP, rosbag2 (sqlite3 and mcap storage) and ROS 1 agrees."""

from __future__ import annotations

import pytest
from builders import LogSpec, write_log
from cli_helpers import run_cli

from actfovea_replay.ingest.load import load_episode
from actfovea_replay.ingest.readers.base import LogFormat


@pytest.fixture(scope="module")
def logs(tmp_path_factory: pytest.TempPathFactory) -> dict[LogFormat, object]:
    root = tmp_path_factory.mktemp("formats")
    return {
        fmt: write_log(root / f"run_{fmt.name.lower()}", fmt, LogSpec(steps=14))
        for fmt in LogFormat
    }


def _summary(document: dict) -> tuple:
    log = document["logs"][0]
    roles = [(t["topic"], t["role"], t["type"], t["count"]) for t in log["topics"]]
    return roles, log["steps"], log["step_table"], log["cameras"], log["robot"]


def test_info_reports_identical_roles_counts_and_step_tables(logs):
    runs = {fmt: run_cli("info", "--json", "--steps", path) for fmt, path in logs.items()}
    for fmt, run in runs.items():
        assert run.code == 0, (fmt, run.stderr)
    reference = _summary(runs[LogFormat.MCAP].json())
    assert reference[1] == 14
    for fmt, run in runs.items():
        assert _summary(run.json()) == reference, fmt


def test_formats_report_their_real_clocks(logs):
    clocks = {}
    for fmt, path in logs.items():
        topics = run_cli("info", "--json", path).json()["logs"][0]["topics"]
        clocks[fmt] = {t["topic"]: t["clocks"]["publish_time"] for t in topics}
    # MCAP files keep a distinct publish time; ROS 1 bags and sqlite3 storage have none.
    assert clocks[LogFormat.MCAP]["/camera/agentview/image_raw"] == "distinct"
    assert clocks[LogFormat.ROS2_MCAP]["/camera/agentview/image_raw"] == "equals_log_time"
    assert clocks[LogFormat.ROS2_SQLITE3]["/camera/agentview/image_raw"] == "absent"
    assert clocks[LogFormat.ROS1]["/camera/agentview/image_raw"] == "absent"


def test_policy_metadata_travels_with_every_format(logs):
    sources = {}
    for fmt, path in logs.items():
        policy = run_cli("info", "--json", path).json()["logs"][0]["policy"]
        assert policy["control_hz"] == 20.0
        assert policy["action_space"] == "ee_delta"
        assert policy["chunk_horizon"] == 10
        sources[fmt] = policy["source"]
    assert sources[LogFormat.MCAP] == "log metadata actfovea.policy"
    assert sources[LogFormat.ROS1].startswith("sidecar ")  # ROS 1 bags hold no metadata records


def test_steps_carry_latest_messages_and_chunk_in_force(logs):
    episode, problems = load_episode(logs[LogFormat.MCAP], keep_images=True)
    assert not [p for p in problems if p.kind.degrades]
    for step in episode.steps:
        assert step.chunk is not None
        offset = step.index - step.chunk.query_step
        assert 0 <= offset < step.chunk.message.horizon
        # The executed action is the chunk's action at the offset (float32 on the wire).
        assert step.action.action == pytest.approx(step.chunk.message.actions[offset], abs=1e-6)
        for view in episode.views:
            image = step.images[view]
            assert image is not None and image.stamps.log_ns <= step.t_ns
        assert step.joint_state is not None and step.joint_state.stamps.log_ns <= step.t_ns
    frame = episode.steps[3].images["agentview"].rgb()
    assert frame.shape == (32, 32, 3) and frame.dtype.name == "uint8"
    wrist = episode.steps[3].images["wrist"].rgb()
    assert (wrist == frame).all()  # same drawing, PNG is lossless


def test_input_logs_are_not_modified(logs):
    import hashlib

    path = logs[LogFormat.MCAP]
    before = hashlib.sha256(path.read_bytes()).hexdigest()
    run_cli("info", "--json", "--steps", path)
    assert hashlib.sha256(path.read_bytes()).hexdigest() == before


def test_rosbag2_without_embedded_definitions_uses_the_typestore(tmp_path):
    """Version-8 rosbag2 bags carry no message definitions: the Humble typestore decodes them."""
    import numpy as np
    from rosbags.rosbag2 import Writer
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_HUMBLE)
    array = store.types["std_msgs/msg/Float32MultiArray"]
    layout = store.types["std_msgs/msg/MultiArrayLayout"]
    dim = store.types["std_msgs/msg/MultiArrayDimension"]
    path = tmp_path / "old_bag"
    with Writer(path, version=8) as writer:
        connection = writer.add_connection(
            "/policy/action", "std_msgs/msg/Float32MultiArray", typestore=store
        )
        for step in range(5):
            message = array(
                layout=layout(dim=[dim(label="action", size=7, stride=7)], data_offset=0),
                data=np.full(7, step, dtype=np.float32),
            )
            writer.write(
                connection,
                1_000 + step * 50_000_000,
                store.serialize_cdr(message, connection.msgtype),
            )
    assert "message_definition" not in (path / "metadata.yaml").read_text().replace(
        "type_description_hash", ""
    )
    run = run_cli("info", "--json", "--steps", path)
    assert run.code == 0, run.stderr
    log = run.json()["logs"][0]
    assert log["format"] == "ros2-bag-sqlite3" and log["steps"] == 5
    assert [row["action_0"] for row in log["step_table"]] == [0.0, 1.0, 2.0, 3.0, 4.0]


def test_ros1_bags_keep_metadata_records_in_a_sidecar(tmp_path):
    from actfovea_replay.ingest.readers import open_log

    def add_records(writer, step, t_ns):
        if step == 0:
            writer.set_metadata("actfovea.renderer", {"backend": "egl"})

    path = write_log(tmp_path / "run.bag", LogFormat.ROS1, LogSpec(steps=4, extra=add_records))
    assert (tmp_path / "run.policy.yaml").is_file()
    assert (tmp_path / "run.metadata.yaml").is_file()
    with open_log(path) as reader:
        assert reader.metadata()["actfovea.renderer"] == {"backend": "egl"}


def test_unchunked_mcap_streams_without_buffering_the_log(tmp_path):
    import numpy as np
    from mcap.writer import Writer
    from rosbags.typesys import Stores, get_typestore

    from actfovea_replay.ingest.readers import open_log

    store = get_typestore(Stores.ROS2_HUMBLE)
    text, _ = store.generate_msgdef("std_msgs/msg/Float32MultiArray", ros_version=2)
    array = store.types["std_msgs/msg/Float32MultiArray"]
    layout = store.types["std_msgs/msg/MultiArrayLayout"]
    path = tmp_path / "loose.mcap"
    with path.open("wb") as stream:
        writer = Writer(stream, use_chunking=False)
        writer.start(profile="ros2")
        schema = writer.register_schema("std_msgs/msg/Float32MultiArray", "ros2msg", text.encode())
        channel = writer.register_channel("/policy/action", "cdr", schema)
        for i in range(500):
            message = array(layout=layout(dim=[], data_offset=0), data=np.full(7, i, np.float32))
            data = bytes(store.serialize_cdr(message, "std_msgs/msg/Float32MultiArray"))
            writer.add_message(channel, log_time=1_000 + i, publish_time=1_000 + i, data=data)
        writer.finish()
    with open_log(path) as reader:
        pulled = 0
        records = reader._records  # type: ignore[attr-defined]

        def counting(scan):
            nonlocal pulled
            for record in records(scan):
                pulled += 1
                yield record

        reader._records = counting  # type: ignore[attr-defined]
        stream = reader.messages(["/policy/action"])
        first = next(stream)
        assert first.log_ns == 1_000
        assert pulled < 10  # the first message is out before the rest of the file is read
        assert len(list(stream)) == 499
