"""Every bad-input case: one stderr line naming file/topic/time, and the shared exit code."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from builders import TOPIC_TYPES, LogSpec, write_log
from cli_helpers import run_cli
from mcap.reader import make_reader

from actfovea_replay.errors import ExitCode, combine_exit_codes
from actfovea_replay.ingest.readers.base import LogFormat
from actfovea_replay.model import ImageMessage, JointStateMessage
from actfovea_replay.model.messages import frozen_array


def _errors(stderr: str) -> list[str]:
    return [line for line in stderr.splitlines() if line.startswith("ERROR:")]


def _warnings(stderr: str) -> list[str]:
    return [line for line in stderr.splitlines() if line.startswith("WARNING:")]


def _assert_no_traceback(stderr: str) -> None:
    assert "Traceback" not in stderr


def test_missing_file(tmp_path):
    run = run_cli("info", tmp_path / "nope.mcap")
    assert run.code == ExitCode.ERROR
    assert _errors(run.stderr) == ["ERROR: nope.mcap: no such file or directory"]


def test_file_that_is_not_a_log(tmp_path):
    path = tmp_path / "notes.mcap"
    path.write_text("just some text, not a log\n")
    run = run_cli("info", path)
    assert run.code == ExitCode.ERROR
    (line,) = _errors(run.stderr)
    assert line.startswith("ERROR: notes.mcap: not a log this tool reads")
    _assert_no_traceback(run.stderr)


@pytest.fixture(scope="module")
def chunked_log(tmp_path_factory):
    """An MCAP of many small chunks, so truncation and corruption hit the middle of the log."""
    spec = LogSpec(steps=30, mcap_chunk_size=8 * 1024)
    return write_log(tmp_path_factory.mktemp("chunked") / "run.mcap", LogFormat.MCAP, spec)


def _middle_chunk(path):
    with path.open("rb") as stream:
        summary = make_reader(stream).get_summary()
    assert summary is not None and len(summary.chunk_indexes) > 4
    return summary.chunk_indexes[len(summary.chunk_indexes) // 2]


def test_truncated_mcap_with_readable_steps_is_degraded(chunked_log, tmp_path):
    victim = _middle_chunk(chunked_log)
    cut = tmp_path / "cut.mcap"
    # Cut inside a chunk, as a recorder killed mid-write leaves it.
    cut.write_bytes(
        chunked_log.read_bytes()[: victim.chunk_start_offset + victim.chunk_length // 2]
    )
    run = run_cli("info", "--json", cut)
    assert run.code == ExitCode.DEGRADED, run.stderr
    log = run.json()["logs"][0]
    assert 0 < log["steps"] < 30
    # What the cut chunk held beyond the salvaged messages is lost; the rest cannot be counted.
    assert log["lost_messages"]["count"] >= 1 and log["lost_messages"]["lower_bound"] is True
    (warning,) = [w for w in _warnings(run.stderr) if "truncated" in w]
    assert warning.startswith("WARNING: cut.mcap, log time ")
    assert "message(s) salvaged from the cut chunk, at least" in warning
    _assert_no_traceback(run.stderr)


def test_truncated_mcap_with_no_readable_step_fails(chunked_log, tmp_path):
    cut = tmp_path / "stub.mcap"
    cut.write_bytes(chunked_log.read_bytes()[:600])
    run = run_cli("info", cut)
    assert run.code == ExitCode.ERROR
    (line,) = _errors(run.stderr)
    assert line.startswith(
        "ERROR: stub.mcap: nothing usable could be read: file truncated at byte 600"
    )
    _assert_no_traceback(run.stderr)


def test_corrupt_chunk_is_skipped_and_counted(chunked_log, tmp_path):
    data = bytearray(chunked_log.read_bytes())
    victim = _middle_chunk(chunked_log)
    middle = victim.chunk_start_offset + victim.chunk_length // 2
    data[middle : middle + 64] = bytes(64)
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(bytes(data))
    run = run_cli("info", "--json", bad)
    assert run.code == ExitCode.DEGRADED, run.stderr
    log = run.json()["logs"][0]
    (problem,) = [p for p in log["problems"] if p["kind"] == "corrupt_chunk"]
    assert problem["lost_messages"] == _messages_in_chunk(chunked_log, victim)
    assert problem["log_ns"] == str(victim.message_start_time)
    assert 0 < log["steps"] <= 30
    assert any(w.startswith("WARNING: bad.mcap, log time ") for w in _warnings(run.stderr))


def _messages_in_chunk(path, chunk_index):
    from mcap.records import Chunk, Message
    from mcap.stream_reader import StreamReader, breakup_chunk

    with path.open("rb") as stream:
        stream.seek(chunk_index.chunk_start_offset)
        reader = StreamReader(stream, skip_magic=True, emit_chunks=True)
        chunk = next(iter(reader.records))
    assert isinstance(chunk, Chunk)
    return sum(isinstance(r, Message) for r in breakup_chunk(chunk))


def test_unknown_type_on_a_needed_topic_fails(tmp_path):
    topics = dict(TOPIC_TYPES)
    topics["/policy/action"] = "std_msgs/msg/String"
    spec = LogSpec(topics=topics, override=_as_text_on("/policy/action"))
    path = write_log(tmp_path / "typed.mcap", LogFormat.MCAP, spec)
    run = run_cli("info", path)
    assert run.code == ExitCode.ERROR
    (line,) = _errors(run.stderr)
    assert line.startswith(
        "ERROR: typed.mcap, topic /policy/action: message type 'std_msgs/msg/String' cannot "
        "serve as action"
    )


def test_unknown_type_on_an_unused_topic_is_a_warning(tmp_path):
    topics = dict(TOPIC_TYPES)
    topics["/diagnostics/heartbeat"] = "std_msgs/msg/String"
    spec = LogSpec(topics=topics, override=_as_text_on("/diagnostics/heartbeat"))
    path = write_log(tmp_path / "extra.mcap", LogFormat.MCAP, spec)
    run = run_cli("info", path)
    assert run.code == ExitCode.OK, run.stderr
    assert (
        "WARNING: extra.mcap, topic /diagnostics/heartbeat: no role for std_msgs/msg/String; "
        "ignored" in _warnings(run.stderr)
    )


def _as_text_on(topic):
    from actfovea_replay.model import TextMessage

    def override(name, step, message):
        if name == topic:
            return TextMessage(stamps=message.stamps, text=f"step {step}")
        return message

    return override


def test_image_whose_size_does_not_match_its_encoding_is_dropped(tmp_path):
    def short_image(topic, step, message):
        if (
            topic == "/camera/agentview/image_raw"
            and step == 4
            and isinstance(message, ImageMessage)
        ):
            return dataclasses.replace(message, data=message.data[:100])
        return message

    path = write_log(tmp_path / "img.mcap", LogFormat.MCAP, LogSpec(override=short_image))
    run = run_cli("info", "--json", path)
    assert run.code == ExitCode.DEGRADED
    log = run.json()["logs"][0]
    (topic,) = [t for t in log["topics"] if t["topic"] == "/camera/agentview/image_raw"]
    assert topic["dropped"] == 1 and topic["count"] == 11
    (warning,) = [w for w in _warnings(run.stderr) if "dropped" in w]
    assert warning.startswith("WARNING: img.mcap, topic /camera/agentview/image_raw, log time ")
    assert "image 32x32 rgb8 (step 96) needs at least 3072 bytes, payload has 100" in warning


@pytest.mark.parametrize(
    ("change", "reason"),
    [
        (
            lambda m: dataclasses.replace(m, positions=frozen_array(np.full(9, np.nan))),
            "non-finite",
        ),
        (lambda m: dataclasses.replace(m, names=m.names[:7]), "7 joint names but 9 positions"),
    ],
)
def test_bad_joint_state_marks_its_steps_invalid(tmp_path, change, reason):
    def bad_joints(topic, step, message):
        if step == 6 and isinstance(message, JointStateMessage):
            return change(message)
        return message

    path = write_log(tmp_path / "joints.mcap", LogFormat.MCAP, LogSpec(override=bad_joints))
    run = run_cli("info", "--json", "--steps", path)
    assert run.code == ExitCode.DEGRADED
    log = run.json()["logs"][0]
    assert log["invalid_steps"] == 1
    assert [row["valid"] for row in log["step_table"]].index(False) == 6
    (warning,) = [w for w in _warnings(run.stderr) if "joint state unusable" in w]
    assert warning.startswith("WARNING: joints.mcap, topic /joint_states, log time ")
    assert reason in warning


def test_non_monotonic_header_stamps_warn_and_degrade(tmp_path):
    spec = LogSpec(header_stamp_offset=lambda step: -200_000_000 if step == 5 else 0)
    path = write_log(tmp_path / "clock.mcap", LogFormat.MCAP, spec)
    run = run_cli("info", path)
    assert run.code == ExitCode.DEGRADED
    warnings = [w for w in _warnings(run.stderr) if "header stamp went backwards" in w]
    assert warnings and warnings[0].startswith("WARNING: clock.mcap, topic /")


def test_log_without_an_action_topic_fails_with_a_mapping_hint(tmp_path):
    topics = {k: v for k, v in TOPIC_TYPES.items() if k != "/policy/action"}
    path = write_log(tmp_path / "noaction.mcap", LogFormat.MCAP, LogSpec(topics=topics))
    run = run_cli("info", path)
    assert run.code == ExitCode.ERROR
    (line,) = _errors(run.stderr)
    assert line.startswith("ERROR: noaction.mcap: the log has no executed-action topic")
    assert "--topics FILE" in line and "action: /your/topic" in line


def test_topic_map_naming_a_missing_topic_is_a_usage_error(tmp_path):
    path = write_log(tmp_path / "run.mcap", LogFormat.MCAP, LogSpec(steps=6))
    topic_map = tmp_path / "map.yaml"
    topic_map.write_text("action: /vla/cmd\n")
    run = run_cli("info", "--topics", topic_map, path)
    assert run.code == ExitCode.USAGE
    (line,) = _errors(run.stderr)
    assert line.startswith(
        "ERROR: run.mcap, topic /vla/cmd: topic map map.yaml names topic(s) ['/vla/cmd'] that "
        "the log lacks"
    )


def test_invalid_topic_map_is_a_usage_error(tmp_path):
    path = write_log(tmp_path / "run.mcap", LogFormat.MCAP, LogSpec(steps=6))
    topic_map = tmp_path / "map.yaml"
    topic_map.write_text("actions: /policy/action\n")
    run = run_cli("info", "--topics", topic_map, path)
    assert run.code == ExitCode.USAGE
    (line,) = _errors(run.stderr)
    assert line.startswith("ERROR: map.yaml: invalid topic map at (top level)")


def test_batch_reports_the_failed_log_and_keeps_the_others(tmp_path):
    good = write_log(tmp_path / "good.mcap", LogFormat.MCAP, LogSpec(steps=6))
    run = run_cli("info", "--json", good, tmp_path / "gone.mcap")
    assert run.code == ExitCode.ERROR
    document = run.json()
    assert [log["file"] for log in document["logs"]] == ["good.mcap"]
    assert document["failed"] == [
        {"file": "gone.mcap", "error": "gone.mcap: no such file or directory"}
    ]


def test_exit_code_precedence():
    codes = [ExitCode.DEGRADED, ExitCode.CHECK_FAILED, ExitCode.ERROR, ExitCode.USAGE]
    assert combine_exit_codes(codes) is ExitCode.USAGE
    assert combine_exit_codes(codes[:3]) is ExitCode.ERROR
    assert combine_exit_codes(codes[:2]) is ExitCode.CHECK_FAILED
    assert combine_exit_codes(codes[:1]) is ExitCode.DEGRADED
    assert combine_exit_codes([]) is ExitCode.OK


def test_damage_between_chunks_resumes_at_the_next_chunk_with_an_exact_count(chunked_log, tmp_path):
    data = bytearray(chunked_log.read_bytes())
    victim = _middle_chunk(chunked_log)
    # Overwrite the chunk record's opcode and length: the record itself becomes unreadable.
    data[victim.chunk_start_offset : victim.chunk_start_offset + 9] = b"\x0f" + b"\xff" * 8
    bad = tmp_path / "resync.mcap"
    bad.write_bytes(bytes(data))
    run = run_cli("info", "--json", bad)
    assert run.code == ExitCode.DEGRADED, run.stderr
    log = run.json()["logs"][0]
    (problem,) = [p for p in log["problems"] if p["kind"] == "corrupt_chunk"]
    assert "resumed at the next indexed chunk" in problem["detail"]
    assert problem["lost_messages"] == _messages_in_chunk(chunked_log, victim)
    assert log["lost_messages"] == {"count": problem["lost_messages"], "lower_bound": False}
    assert log["steps"] >= 25  # only the damaged chunk's steps are missing


def test_action_topic_without_messages_fails(tmp_path):
    from mcap.writer import Writer
    from rosbags.typesys import Stores, get_typestore

    empty = tmp_path / "empty_actions.mcap"
    text, _ = get_typestore(Stores.ROS2_HUMBLE).generate_msgdef(
        "std_msgs/msg/Float32MultiArray", ros_version=2
    )
    with empty.open("wb") as stream:
        writer = Writer(stream)
        writer.start(profile="ros2")
        schema = writer.register_schema("std_msgs/msg/Float32MultiArray", "ros2msg", text.encode())
        writer.register_channel("/policy/action", "cdr", schema)
        writer.finish()
    run = run_cli("info", empty)
    assert run.code == ExitCode.ERROR
    (line,) = _errors(run.stderr)
    assert line == (
        "ERROR: empty_actions.mcap, topic /policy/action: no control step could be read: the "
        "action topic has no usable message"
    )


def test_malformed_policy_record_in_the_log_is_bad_input(tmp_path):
    def add_bad_record(writer, step, t_ns):
        if step == 0:
            writer.set_metadata("actfovea.policy", {"control_hz": "fast"})

    path = write_log(
        tmp_path / "bad_policy.mcap",
        LogFormat.MCAP,
        LogSpec(steps=6, policy=None, extra=add_bad_record),
    )
    run = run_cli("info", path)
    assert run.code == ExitCode.ERROR
    (line,) = _errors(run.stderr)
    assert line == (
        "ERROR: bad_policy.mcap: actfovea.policy record: policy metadata control_hz='fast' "
        "is not a valid float"
    )


def test_steps_flag_prints_the_step_table_in_text_mode(tmp_path):
    path = write_log(tmp_path / "run.mcap", LogFormat.MCAP, LogSpec(steps=6))
    run = run_cli("info", "--steps", path)
    assert run.code == ExitCode.OK
    lines = run.stdout.splitlines()
    start = next(i for i, line in enumerate(lines) if line.startswith("  steps (ages"))
    assert lines[start + 1].split() == [
        "step",
        "t_ns",
        "valid",
        "query",
        "joints_ms",
        "agentview_ms",
        "wrist_ms",
    ]
    assert len([line for line in lines[start + 2 :] if line.startswith("    ")]) == 6


def test_empty_transform_message_is_dropped_not_a_crash(tmp_path):
    def empty_tf(writer, step, t_ns):
        if step == 0:
            tf = writer.typestore.types["tf2_msgs/msg/TFMessage"](transforms=[])
            writer.write_ros("/tf_static", tf, log_ns=t_ns)

    path = write_log(tmp_path / "emptytf.mcap", LogFormat.MCAP, LogSpec(steps=6, extra=empty_tf))
    run = run_cli("info", path)
    assert run.code == ExitCode.DEGRADED, run.stderr
    _assert_no_traceback(run.stderr)
    assert any("transform message without transforms" in w for w in _warnings(run.stderr))


def test_missing_roles_are_named_with_a_mapping_hint(tmp_path):
    topics = {"/policy/action": TOPIC_TYPES["/policy/action"]}
    path = write_log(tmp_path / "only.mcap", LogFormat.MCAP, LogSpec(steps=6, topics=topics))
    run = run_cli("info", path)
    assert run.code == ExitCode.OK  # warnings: info itself can still describe the log
    warnings = _warnings(run.stderr)
    assert (
        "WARNING: only.mcap: no joint_states topic (default /joint_states); later commands need "
        "it: map it with --topics FILE containing 'joint_states: /your/topic'" in warnings
    )
    assert any("no camera_image topic" in w for w in warnings)


def test_wrong_typed_optional_ee_pose_is_ignored_with_a_warning(tmp_path):
    topics = dict(TOPIC_TYPES)
    topics["/ee_pose"] = "std_msgs/msg/String"
    spec = LogSpec(steps=6, topics=topics, override=_as_text_on("/ee_pose"))
    path = write_log(tmp_path / "pose.mcap", LogFormat.MCAP, spec)
    run = run_cli("info", path)
    assert run.code == ExitCode.OK, run.stderr
    assert any(
        w.startswith("WARNING: pose.mcap, topic /ee_pose: message type 'std_msgs/msg/String'")
        and "the optional ee_pose is ignored" in w
        for w in _warnings(run.stderr)
    )


def test_a_frame_logged_at_the_action_time_belongs_to_that_step(tmp_path):
    """Ties in log time: a step holds messages with log time <= its action's, in any format.

    The extra frame is written after the action in file order but at the action's log time.
    """
    from builders import LATENCY_NS, image

    from actfovea_replay.ingest.load import load_episode

    def tie_frame(writer, step, t_ns):
        action_log_ns = t_ns + LATENCY_NS + 2_000_000
        frame = image("agentview", step, 32, t_ns + 1, compressed=False)
        writer.write("/camera/agentview/image_raw", frame, log_ns=action_log_ns)

    tables = {}
    for log_format in (LogFormat.MCAP, LogFormat.ROS1, LogFormat.ROS2_SQLITE3):
        spec = LogSpec(steps=5, extra=tie_frame)
        path = write_log(tmp_path / f"tie_{log_format.name.lower()}", log_format, spec)
        episode, _ = load_episode(path)
        tables[log_format] = [
            (step.t_ns, step.images["agentview"].stamps.log_ns) for step in episode.steps
        ]
    for table in tables.values():
        assert all(action_ns == frame_ns for action_ns, frame_ns in table)
    assert len({tuple(t) for t in tables.values()}) == 1


def test_audit_without_joint_states_fails_with_a_mapping_hint(tmp_path):
    topics = {k: v for k, v in TOPIC_TYPES.items() if k != "/joint_states"}
    path = write_log(tmp_path / "nojoints.mcap", LogFormat.MCAP, LogSpec(steps=6, topics=topics))
    run = run_cli("audit", path, "-o", tmp_path / "audit")
    assert run.code == ExitCode.ERROR
    (line,) = _errors(run.stderr)
    assert line.startswith(
        "ERROR: nojoints.mcap: no joint_states topic (default /joint_states), which the audit "
        "needs: map it with --topics FILE containing 'joint_states: /your/topic'"
    )
    _assert_no_traceback(run.stderr)


def test_another_robots_urdf_is_refused_naming_the_joints(tmp_path):
    from actfovea_replay.assets import robot_urdf_path

    path = write_log(tmp_path / "panda.mcap", LogFormat.MCAP, LogSpec(steps=6))
    ur5e = robot_urdf_path("ur5e")
    for command in ("audit", "replay"):
        run = run_cli(command, path, "--urdf", ur5e, "-o", tmp_path / command)
        assert run.code == ExitCode.ERROR, command
        (line,) = _errors(run.stderr)
        assert line.startswith("ERROR: panda.mcap, topic /joint_states, log time "), line
        assert "lack the URDF's joint(s) shoulder_pan_joint" in line
        assert "they name panda_joint1" in line and "--urdf" in line
        _assert_no_traceback(run.stderr)


def test_reader_errors_name_no_folder_above_the_log(tmp_path):
    from actfovea_replay.ingest.readers.rosbag_reader import error_reason

    bag = tmp_path / "deep" / "run_bag"
    err = RuntimeError(f"Cannot open database {bag.absolute()}/run_0.db3: malformed")
    assert error_reason(err, bag) == "Cannot open database run_bag/run_0.db3: malformed"
    wrapped = RuntimeError("Bag index looks damaged: ('Header could not be read from file.',)")
    cause = "Header could not be read from file."
    assert error_reason(wrapped, bag) == f"Bag index looks damaged: {cause}"


def test_a_truncated_rosbag2_is_reported_without_absolute_paths(tmp_path):
    bag = write_log(tmp_path / "run_bag", LogFormat.ROS2_SQLITE3, LogSpec(steps=6))
    (database,) = bag.glob("*.db3")
    database.write_bytes(database.read_bytes()[:4096])
    run = run_cli("audit", bag, "-o", tmp_path / "audit")
    assert run.code == ExitCode.ERROR
    summary = (tmp_path / "audit" / "summary.json").read_text()
    assert str(tmp_path) not in summary and str(tmp_path) not in run.stderr


def test_a_truncated_ros1_bag_fails_in_one_line_naming_the_repair(tmp_path):
    bag = write_log(tmp_path / "run.bag", LogFormat.ROS1, LogSpec(steps=6))
    cut = tmp_path / "cut.bag"
    cut.write_bytes(bag.read_bytes()[: bag.stat().st_size // 2])
    run = run_cli("info", cut)
    assert run.code == ExitCode.ERROR
    (line,) = _errors(run.stderr)
    assert line.startswith("ERROR: cut.bag: not a readable ros1-bag: ")
    assert "rosbag reindex" in line and "('" not in line
    _assert_no_traceback(run.stderr)
