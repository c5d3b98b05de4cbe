"""Hostile and broken input, one class of defect at a time (issue 22).

Each section builds the bad input (by hand or with hypothesis) and checks what the tools do:
outputs stay inside their folder, nothing is "clean" without evidence, no frame decodes past
its pixel limit, numbers are finite and in range, no output replaces an input, pool workers
die with their parent, boundary errors are one line naming the file, config values are
bounded, widths do not change, and names print escaped.
"""

from __future__ import annotations

import dataclasses
import json
import os
import shutil
import signal
import subprocess
import sys
import time
import unicodedata
from pathlib import Path

import cv2
import numpy as np
import pytest
from builders import TOPIC_TYPES, LogSpec, write_log
from cli_helpers import Run, run_cli
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from actfovea_replay.config import ActFoveaConfig
from actfovea_replay.errors import ConfigError, printable
from actfovea_replay.ingest.readers.base import LogFormat
from actfovea_replay.ingest.writers import LogWriter
from actfovea_replay.model import ActionMessage, ImageEncoding, ImageMessage, Stamps, TextMessage
from actfovea_replay.model.image_header import declared_size
from actfovea_replay.model.messages import (
    ActionChunkMessage,
    ImageDecodeError,
    JointStateMessage,
    frozen_array,
)
from actfovea_replay.model.policy import POLICY_RANGES, PolicyMetadata, PolicyMetadataError
from actfovea_replay.report.slugs import is_safe_slug, safe_slug_part, slug_for
from actfovea_replay.schemas import load_schema

ROOT = Path(__file__).resolve().parent.parent
SAMPLE = ROOT / "sample_logs" / "scripted_reach.mcap"
SAMPLE_BAG2 = ROOT / "sample_logs" / "sim_delay_honest"
WRIST = "/camera/wrist/image_raw/compressed"
AGENT = "/camera/agentview/image_raw"


def _one_line_error(run: Run, file_name: str) -> None:
    """stderr has exactly one ERROR line, naming ``file_name``, and no traceback."""
    errors = [line for line in run.stderr.splitlines() if line.startswith("ERROR:")]
    assert len(errors) == 1, run.stderr
    assert file_name in errors[0], errors[0]
    assert "Traceback" not in run.stderr
    assert "internal error" not in run.stderr + run.stdout


def _files_below(folder: Path) -> dict[str, bytes]:
    return {
        str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()
    }


def _log(tmp_path: Path, name: str = "run", spec: LogSpec | None = None) -> Path:
    return write_log(tmp_path / name, LogFormat.MCAP, spec or LogSpec())


# -- 1. slugs: nothing escapes the output folder -------------------------------------------

NAME_CHARS = st.sampled_from(["a", "B", "ä", ".", "/", "\\", "\n", "\x1b", "\u202e", " ", "-"])


@given(names=st.lists(st.text(NAME_CHARS, min_size=0, max_size=12), min_size=1, max_size=6))
@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
def test_slugs_are_safe_unique_and_stable_for_any_name(names: list[str]) -> None:
    folders = [f"{name.replace('/', '_')}{index % 2}" for index, name in enumerate(names)]
    candidates = [
        Path("/data/in") / folder / f"{name}.mcap"
        for folder, name in zip(folders, names, strict=True)
    ]
    paths = list(dict.fromkeys(Path(os.path.normpath(path)) for path in candidates))
    slugs = slug_for(paths)
    assert all(is_safe_slug(slug) for slug in slugs), slugs
    assert all(slug not in (".", "..") and "/" not in slug for slug in slugs)
    assert len({slug.casefold() for slug in slugs}) == len(paths)
    # Stable: the same set of paths in another order gives each path the same slug.
    again = dict(zip(reversed(paths), slug_for(list(reversed(paths))), strict=True))
    assert [again[path] for path in paths] == slugs


@pytest.mark.parametrize("name", ["...", "..", ".", ".hidden", "a\nb", "a\\b", "\x1b[2J"])
def test_safe_slug_part_never_names_a_parent_hidden_or_control(name: str) -> None:
    part = safe_slug_part(name)
    assert part and not part.startswith(".") and part.isprintable()
    assert "/" not in part and "\\" not in part


@pytest.mark.parametrize("name", ["...mcap", "..mcap"])
def test_an_audit_of_a_dotted_log_name_writes_only_inside_its_folder(
    tmp_path: Path, name: str
) -> None:
    logs = tmp_path / "in"
    logs.mkdir()
    shutil.copyfile(SAMPLE, logs / name)
    broken = logs / f"x{name}"  # a second, unreadable log with the same kind of name
    broken.write_bytes(b"\x89MCAP0\r\n not really")
    root = tmp_path / "o"
    root.mkdir()
    keep = {"report.json": b"{}", "steps.parquet": b"keep", "summary.json": b"keep"}
    for file, data in keep.items():
        (root / file).write_bytes(data)
    run = run_cli("audit", "--jobs", "1", "--no-progress", logs / name, broken, "-o", root / "sub")
    assert run.code == 1, run.stderr  # the broken one fails
    assert {f: (root / f).read_bytes() for f in keep} == keep  # nothing above -o touched
    assert sorted(p.name for p in root.iterdir()) == sorted([*keep, "sub"])
    written = _files_below(root / "sub")
    reports = [f for f in written if f.endswith("report.json")]
    assert len(reports) == 1 and reports[0].count("/") == 1, written
    assert not reports[0].startswith(".")


# -- 2. minimum evidence: no "clean" without joint states or images --------------------------


def _declare_only(*topics: str) -> LogSpec:
    """A log whose ``topics`` exist as channels but carry no message."""
    present = {t: k for t, k in TOPIC_TYPES.items() if t not in topics}

    def declare(writer: LogWriter, step: int, _t_ns: int) -> None:
        if step == 0:
            for topic in topics:
                writer.add_topic(topic, TOPIC_TYPES[topic])

    return LogSpec(topics=present, extra=declare)


@pytest.mark.parametrize(
    ("topics", "role"),
    [(("/joint_states",), "joint_states"), ((AGENT, WRIST), "camera_image")],
    ids=["no-joint-state-message", "no-camera-message"],
)
def test_a_role_with_no_message_fails_the_audit(tmp_path: Path, topics, role: str) -> None:
    log = _log(tmp_path, spec=_declare_only(*topics))
    run = run_cli("audit", "--jobs", "1", "--no-progress", log, "-o", tmp_path / "out")
    assert run.code == 1, run.stdout + run.stderr
    assert "clean" not in run.stdout
    assert f"no usable {role} message" in run.stdout
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert summary["logs"][0]["verdict"] == "failed"


def test_one_empty_camera_beside_a_live_one_is_a_degrading_problem(tmp_path: Path) -> None:
    log = _log(tmp_path, spec=_declare_only(WRIST))
    run = run_cli("audit", "--jobs", "1", "--no-progress", log, "-o", tmp_path / "out")
    assert run.code == 3, run.stdout + run.stderr
    report = json.loads((tmp_path / "out" / "run" / "report.json").read_text())
    kinds = {(p["kind"], p["topic"]) for p in report["problems"]}
    assert ("no_evidence", WRIST) in kinds


def test_images_all_refused_by_the_pixel_limit_are_no_evidence(tmp_path: Path) -> None:
    log = _log(tmp_path)
    config = tmp_path / "tiny.yaml"
    config.write_text("ingest:\n  max_image_pixels: 100\n")
    run = run_cli("audit", "--jobs", "1", "--no-progress", log, "--config", config, "-o", tmp_path)
    assert run.code == 1
    assert "no usable camera_image message" in run.stdout


# -- 3. decompression bombs ------------------------------------------------------------------


def _jpeg_declaring(width: int, height: int) -> bytes:
    """A small valid JPEG whose frame header is patched to declare ``width`` x ``height``."""
    ok, buffer = cv2.imencode(".jpg", np.full((16, 16, 3), 128, np.uint8))
    assert ok
    data = bytearray(buffer.tobytes())
    sof = data.index(b"\xff\xc0")
    data[sof + 5 : sof + 7] = height.to_bytes(2, "big")
    data[sof + 7 : sof + 9] = width.to_bytes(2, "big")
    return bytes(data)


def _png_declaring(width: int, height: int) -> bytes:
    ok, buffer = cv2.imencode(".png", np.zeros((8, 8, 3), np.uint8))
    assert ok
    data = bytearray(buffer.tobytes())
    data[16:20] = width.to_bytes(4, "big")
    data[20:24] = height.to_bytes(4, "big")
    return bytes(data)


@pytest.mark.parametrize(
    ("encoding", "data"),
    [
        (ImageEncoding.JPEG, _jpeg_declaring(9000, 9000)),
        (ImageEncoding.PNG, _png_declaring(20000, 20000)),
        (ImageEncoding.JPEG, b"\xff\xd8\xff\xd9"),  # no frame header at all
    ],
    ids=["jpeg-9000", "png-20000", "jpeg-without-size"],
)
def test_a_frame_beyond_the_pixel_limit_is_refused_before_decoding(
    encoding: ImageEncoding, data: bytes
) -> None:
    frame = ImageMessage(stamps=Stamps(log_ns=0), frame_id="f", encoding=encoding, data=data)
    started = time.monotonic()
    with pytest.raises(ImageDecodeError):
        frame.rgb()
    assert time.monotonic() - started < 5.0


@given(
    data=st.binary(max_size=300), prefix=st.sampled_from([b"", b"\xff\xd8", b"\x89PNG\r\n\x1a\n"])
)
@settings(max_examples=300, deadline=None)
def test_reading_a_declared_size_never_fails(data: bytes, prefix: bytes) -> None:
    size = declared_size(prefix + data)
    assert size is None or (size[0] > 0 and size[1] > 0)


def test_an_audit_drops_bomb_frames_and_goes_on(tmp_path: Path) -> None:
    bomb = _jpeg_declaring(20000, 20000)

    def plant(topic: str, step: int, message):  # type: ignore[no-untyped-def]
        if topic == WRIST and step % 2 == 1:
            return dataclasses.replace(message, encoding=ImageEncoding.JPEG, data=bomb)
        return message

    log = _log(tmp_path, spec=LogSpec(override=plant))
    started = time.monotonic()
    run = run_cli("audit", "--jobs", "1", "--no-progress", log, "-o", tmp_path / "out")
    assert time.monotonic() - started < 60.0
    assert run.code == 3, run.stdout + run.stderr
    report = json.loads((tmp_path / "out" / "run" / "report.json").read_text())
    details = [p["detail"] for p in report["problems"] if p["kind"] == "dropped"]
    assert any("declares 20000x20000 pixels" in detail for detail in details)


@pytest.mark.parametrize("declared", [2**64 - 1, 2**40])
def test_an_mcap_chunk_declaring_a_huge_size_is_a_corrupt_chunk(
    tmp_path: Path, declared: int
) -> None:
    data = bytearray(SAMPLE.read_bytes())
    offset = 8  # after the magic: records of opcode (1), length (8), body
    while data[offset] != 0x06:  # the first Chunk record
        offset += 9 + int.from_bytes(data[offset + 1 : offset + 9], "little")
    # Chunk body: start time (8), end time (8), uncompressed size (8), ...
    data[offset + 25 : offset + 33] = declared.to_bytes(8, "little")
    log = tmp_path / "huge.mcap"
    log.write_bytes(bytes(data))
    run = run_cli("audit", "--jobs", "1", "--no-progress", log, "-o", tmp_path / "out")
    assert run.code in (1, 3), run.stdout + run.stderr
    assert "internal error" not in run.stdout
    assert f"chunk declares {declared} bytes uncompressed" in run.stderr + run.stdout


# -- 4. non-finite metadata ------------------------------------------------------------------


@pytest.mark.parametrize(
    "line",
    [
        "position_scale_m: .nan",
        "rotation_scale_rad: .inf",
        "control_hz: 1e400",
        "position_scale_m: 1e400",
    ],
)
def test_a_non_finite_policy_sidecar_value_is_a_usage_error(tmp_path: Path, line: str) -> None:
    log = _log(tmp_path)
    (tmp_path / "run.policy.yaml").write_text(line + "\n")
    run = run_cli("audit", "--jobs", "1", "--no-progress", log, "-o", tmp_path / "out")
    assert run.code == 2, run.stdout + run.stderr
    assert "must be a finite number" in run.stderr + run.stdout


@pytest.mark.parametrize("key", ["position_scale_m", "rotation_scale_rad", "control_hz"])
def test_a_nan_in_the_logs_policy_record_fails_the_log(tmp_path: Path, key: str) -> None:
    policy = dataclasses.replace(LogSpec().policy, **{key: float("nan")})  # type: ignore[arg-type]
    log = _log(tmp_path, spec=LogSpec(policy=policy))
    run = run_cli("audit", "--jobs", "1", "--no-progress", log, "-o", tmp_path / "out")
    assert run.code == 1, run.stdout + run.stderr
    assert "clean" not in run.stdout and "finite" in run.stdout


@given(
    key=st.sampled_from(sorted(POLICY_RANGES)),
    value=st.one_of(
        st.floats(allow_nan=True, allow_infinity=True),
        st.integers(min_value=-(10**30), max_value=10**30),
        st.sampled_from(["nan", "inf", "-inf", "1e400", "0x10", "", "  7 "]),
    ),
)
@settings(max_examples=300, deadline=None)
def test_policy_numbers_are_finite_and_in_range_or_refused(key: str, value: object) -> None:
    try:
        parsed = PolicyMetadata.from_mapping({key: value}, source="test")
    except PolicyMetadataError:
        return
    number = getattr(parsed, key)
    if number is not None:
        low, high = POLICY_RANGES[key]
        assert np.isfinite(number) and low <= number <= high


@pytest.mark.parametrize(
    ("topic", "detail"),
    [("/camera/agentview/camera_info", "camera info K"), ("/policy/action_chunk", "action chunk")],
)
def test_non_finite_numbers_in_log_messages_are_dropped(
    tmp_path: Path, topic: str, detail: str
) -> None:
    def poison(name: str, step: int, message):  # type: ignore[no-untyped-def]
        if name != topic or step % 2:
            return message
        if isinstance(message, ActionChunkMessage):
            return dataclasses.replace(message, actions=frozen_array(np.full((10, 7), np.nan)))
        return dataclasses.replace(message, k=frozen_array(np.full((3, 3), np.inf)))

    log = _log(tmp_path, spec=LogSpec(override=poison, replan=1))
    run = run_cli("audit", "--jobs", "1", "--no-progress", log, "-o", tmp_path / "out")
    assert run.code == 3, run.stdout + run.stderr
    report = json.loads((tmp_path / "out" / "run" / "report.json").read_text())
    dropped = [p["detail"] for p in report["problems"] if p["kind"] == "dropped"]
    assert any(f"{detail} holds non-finite values" in text for text in dropped), dropped


# -- 5. no output over an input ------------------------------------------------------------


@pytest.mark.parametrize("target", ["report.json", "steps.parquet"])
def test_export_refuses_to_overwrite_the_audit_it_reads(tmp_path: Path, target: str) -> None:
    log = _log(tmp_path)
    audit = tmp_path / "audit"
    assert run_cli("audit", "--jobs", "1", "--no-progress", log, "-o", audit).code == 0
    before = _files_below(audit)
    run = run_cli("export", log, "--audit", audit, "-o", audit / "run" / target)
    assert run.code == 2, run.stdout + run.stderr
    assert _files_below(audit) == before


def test_outputs_refuse_the_commands_other_input_files(tmp_path: Path) -> None:
    log = _log(tmp_path)
    topics = tmp_path / "map.mcap"  # any name: it is an input of this command
    topics.write_text("action: /policy/action\n")
    audit = tmp_path / "audit"
    assert run_cli("audit", "--jobs", "1", "--no-progress", log, "-o", audit).code == 0
    run = run_cli("export", log, "--audit", audit, "--topics", topics, "-o", topics)
    assert run.code == 2
    assert topics.read_text() == "action: /policy/action\n"
    run = run_cli("inject", log, "--disturb", "freeze", "--topics", topics, "-o", topics)
    assert run.code == 2
    assert topics.read_text() == "action: /policy/action\n"


# -- 6. pool workers die with their parent ---------------------------------------------------


def _children(pid: int) -> set[int]:
    """Every live descendant of ``pid`` (from /proc)."""
    parents: dict[int, int] = {}
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            fields = (entry / "stat").read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if fields[0] != "Z":
            parents[int(entry.name)] = int(fields[1])
    found: set[int] = set()
    frontier = {pid}
    while frontier:
        frontier = {child for child, parent in parents.items() if parent in frontier} - found
        found |= frontier
    return found


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="needs Linux /proc")
def test_pool_workers_and_the_fork_server_die_with_a_killed_parent(tmp_path: Path) -> None:
    logs = []
    for index in range(4):
        logs.append(tmp_path / f"log{index}.mcap")
        shutil.copyfile(ROOT / "sample_logs" / "sim_clean.mcap", logs[-1])
    command = [str(Path(sys.executable).with_name("actfovea")), "audit", "--jobs", "2"]
    parent = subprocess.Popen(
        [*command, "--no-progress", *map(str, logs), "-o", str(tmp_path / "out")],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        deadline = time.monotonic() + 120
        workers: set[int] = set()
        while time.monotonic() < deadline and len(workers) < 4:
            time.sleep(0.2)
            workers = _children(parent.pid)  # tracker, fork server, two workers
        assert len(workers) >= 4, "the pool never started"
        time.sleep(1.0)  # the workers are auditing now
        workers = _children(parent.pid)
        os.kill(parent.pid, signal.SIGKILL)
        parent.wait()
        deadline = time.monotonic() + 10
        while time.monotonic() < deadline and any(_alive(pid) for pid in workers):
            time.sleep(0.2)
        survivors = [pid for pid in workers if _alive(pid)]
        assert not survivors, f"{len(survivors)} process(es) outlived their parent by 10 s"
    finally:
        for pid in _children(parent.pid) | (workers if "workers" in locals() else set()):
            if _alive(pid):
                os.kill(pid, signal.SIGKILL)


# -- 7. boundary errors are one line naming the file ----------------------------------------


def _deep_urdf(depth: int) -> str:
    return '<robot name="r"><link name="a">' + "<x>" * depth + "</x>" * depth + "</link></robot>"


def test_a_deeply_nested_urdf_file_is_a_one_line_error(tmp_path: Path) -> None:
    log = _log(tmp_path)
    urdf = tmp_path / "deep.urdf"
    urdf.write_text(_deep_urdf(200_000))
    run = run_cli("audit", "--jobs", "1", "--no-progress", log, "--urdf", urdf, "-o", tmp_path)
    assert run.code == 1
    assert "deep.urdf" in run.stdout and "deeper than" in run.stdout
    assert "internal error" not in run.stdout


def test_a_deeply_nested_robot_description_is_a_one_line_error(tmp_path: Path) -> None:
    topics = {t: k for t, k in TOPIC_TYPES.items() if t != "/robot_description"}

    def describe(writer: LogWriter, step: int, t_ns: int) -> None:
        if step == 0:
            writer.add_topic("/robot_description", TOPIC_TYPES["/robot_description"])
            deep = TextMessage(stamps=Stamps(log_ns=t_ns), text=_deep_urdf(200_000))
            writer.write("/robot_description", deep, log_ns=t_ns)

    log = _log(tmp_path, spec=LogSpec(topics=topics, extra=describe))
    run = run_cli("info", log)
    assert run.code == 1
    _one_line_error(run, "run.mcap")
    assert "deeper than" in run.stderr


def test_a_deeply_nested_json_config_is_a_usage_error(tmp_path: Path) -> None:
    config = tmp_path / "deep.json"
    config.write_text('{"temporal": ' + "[" * 100_000 + "]" * 100_000 + "}")
    run = run_cli("info", SAMPLE, "--config", config)
    assert run.code == 2
    _one_line_error(run, "deep.json")


@pytest.mark.parametrize("flag", ["--topics", "--policy-config", "--config"])
def test_a_file_that_is_not_utf8_is_a_usage_error(tmp_path: Path, flag: str) -> None:
    bad = tmp_path / "bad.yaml"
    bad.write_bytes(b"action: /policy/\xff\xfe\n")
    run = run_cli("info", SAMPLE, flag, bad)
    assert run.code == 2
    _one_line_error(run, "bad.yaml")
    assert "not UTF-8" in run.stderr


@pytest.mark.parametrize("kind", ["topics", "policy"])
def test_a_sidecar_that_is_not_utf8_is_a_usage_error(tmp_path: Path, kind: str) -> None:
    log = _log(tmp_path)
    (tmp_path / f"run.{kind}.yaml").write_bytes(b"\xc3\x28: 1\n")
    run = run_cli("info", log)
    assert run.code == 2
    _one_line_error(run, f"run.{kind}.yaml")


def test_a_rosbag2_metadata_yaml_that_is_not_utf8_is_a_one_line_error(tmp_path: Path) -> None:
    bag = tmp_path / "bag"
    shutil.copytree(SAMPLE_BAG2, bag)
    metadata = bag / "metadata.yaml"
    metadata.write_bytes(metadata.read_bytes().replace(b"rosbag2", b"rosbag\xff", 1))
    run = run_cli("info", bag)
    assert run.code == 1
    _one_line_error(run, "bag")
    assert "not UTF-8" in run.stderr


@pytest.mark.parametrize("command", ["inject", "view"])
def test_an_output_into_an_unwritable_folder_is_a_usage_error(tmp_path: Path, command: str) -> None:
    log = _log(tmp_path)
    if command == "inject":
        args = ["inject", log, "--disturb", "freeze", "-o", "/proc/actfovea-test/x.mcap"]
    else:
        args = ["view", log, "-o", "/proc/actfovea-test/x.rrd"]
    run = run_cli(*args)
    assert run.code == 2
    _one_line_error(run, "x.")


# -- 8. every config value has a documented range -------------------------------------------


def _numeric_fields() -> list[tuple[str, dict]]:
    schema = load_schema("config")
    found = []
    for section, body in schema["properties"].items():
        for key, spec in body["properties"].items():
            kinds = spec.get("type")
            kinds = kinds if isinstance(kinds, list) else [kinds]
            if "integer" in kinds or "number" in kinds:
                found.append((f"{section}.{key}", spec))
            if "array" in kinds:
                found.append((f"{section}.{key}[]", {"maxItems": spec.get("maxItems")}))
                items = spec.get("items", {})
                if items.get("type") in ("integer", "number"):
                    found.append((f"{section}.{key}[item]", items))
    return found


@pytest.mark.parametrize(("name", "spec"), _numeric_fields(), ids=[n for n, _ in _numeric_fields()])
def test_every_config_number_has_a_lower_and_an_upper_bound(name: str, spec: dict) -> None:
    if name.endswith("[]"):
        assert spec["maxItems"] is not None, f"{name} has no maxItems"
        return
    assert "minimum" in spec or "exclusiveMinimum" in spec, f"{name} has no lower bound"
    assert "maximum" in spec or "exclusiveMaximum" in spec, f"{name} has no upper bound"


@pytest.mark.parametrize(
    "document",
    [
        {"temporal": {"work_size": 100_000_000}},
        {"overlay": {"work_size": 10**9}},
        {"temporal": {"max_lag_frames": 10**7}},
        {"openpi": {"image_size": 100_000}},
        {"ingest": {"max_image_pixels": 10**12}},
        {"risk": {"lag_penalty_frames": 1e300}},
    ],
)
def test_an_oversized_config_value_is_refused_at_load(tmp_path: Path, document: dict) -> None:
    with pytest.raises(ConfigError):
        ActFoveaConfig.from_dict(document)
    config = tmp_path / "big.json"
    config.write_text(json.dumps(document))
    run = run_cli("info", SAMPLE, "--config", config)
    assert run.code == 2
    _one_line_error(run, "big.json")


# -- 9. widths do not change -------------------------------------------------------------------


def _widen(topic_of_interest: str):  # type: ignore[no-untyped-def]
    def widen(topic: str, step: int, message):  # type: ignore[no-untyped-def]
        if topic != topic_of_interest or step % 4 != 3:
            return message
        if isinstance(message, ActionMessage):
            return dataclasses.replace(message, action=frozen_array(np.zeros(57)))
        if isinstance(message, ActionChunkMessage):
            return dataclasses.replace(message, actions=frozen_array(np.zeros((10, 57))))
        if isinstance(message, JointStateMessage):
            names = (*message.names, "extra_joint")
            positions = frozen_array([*message.positions, 0.0])
            return dataclasses.replace(message, names=names, positions=positions, velocities=None)
        return message

    return widen


@pytest.mark.parametrize("topic", ["/policy/action", "/policy/action_chunk", "/joint_states"])
def test_a_message_of_another_width_is_a_problem(tmp_path: Path, topic: str) -> None:
    spec = LogSpec(steps=16, replan=1, override=_widen(topic))
    log = _log(tmp_path, spec=spec)
    run = run_cli("audit", "--jobs", "1", "--no-progress", log, "-o", tmp_path / "out")
    assert run.code == 3, run.stdout + run.stderr
    report = json.loads((tmp_path / "out" / "run" / "report.json").read_text())
    changed = [p for p in report["problems"] if p["kind"] == "width_changed"]
    assert changed and all(p["topic"] == topic for p in changed)
    assert len(changed) == 4


# -- 10. names are printed escaped -------------------------------------------------------------


@given(st.text(max_size=40))
@settings(max_examples=300, deadline=None)
def test_printable_escapes_every_control_character(text: str) -> None:
    shown = printable(text)
    assert "\n" not in shown and "\r" not in shown and "\x1b" not in shown
    unprintable = {"Cc", "Cf", "Cs", "Co", "Cn", "Zl", "Zp"}
    assert all(unicodedata.category(char) not in unprintable for char in shown)
    assert printable(shown) == shown  # escaping is idempotent on its own output


def test_a_log_name_with_a_newline_prints_on_one_line(tmp_path: Path) -> None:
    good = tmp_path / "a\nb.mcap"
    shutil.copyfile(SAMPLE, good)
    bad = tmp_path / "c\x1b[31m\nd.mcap"
    bad.write_bytes(b"not a log")
    run = run_cli("audit", "--jobs", "1", "--no-progress", good, bad, "-o", tmp_path / "out")
    assert run.code == 1
    lines = run.stdout.splitlines()
    assert len(lines) == 3, run.stdout  # the header and one line per log
    assert "\x1b" not in run.stdout + run.stderr
    assert any("a\\nb.mcap" in line or "a_b" in line for line in lines[1:])
    assert all(line.count("ERROR:") <= 1 for line in run.stderr.splitlines())
