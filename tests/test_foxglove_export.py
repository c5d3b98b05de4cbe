"""The Foxglove sidecar MCAP (``actfovea export``): pure message builders, then whole files.

The sample logs are audited once (``audit_logs``) into a temporary folder, exported, and read
back with ``mcap.reader.make_reader``: schemas and encodings, one annotation message per camera
frame (stamped with the image's header stamp), one risk message per step, the findings as event
messages and metadata records, every message valid against the schema stored beside it, the
schemas' field names those of Foxglove's protobuf definitions, byte-identical re-exports and an
untouched input log.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import jsonschema
import numpy as np
import pandas as pd
import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

from actfovea_replay.commands.audit import audit_logs
from actfovea_replay.config import ActFoveaConfig
from actfovea_replay.errors import UsageError
from actfovea_replay.ingest.load import LoadOptions
from actfovea_replay.viz.foxglove_export import (
    ANNOTATIONS_SCHEMA_NAME,
    AUDIT_METADATA_NAME,
    EVENT_METADATA_PREFIX,
    EVENT_SCHEMA,
    EVENT_SCHEMA_NAME,
    EVENTS_TOPIC,
    IMAGE_ANNOTATIONS_SCHEMA,
    PIXEL_CENTRE_OFFSET,
    POINTS_LINE_LOOP,
    POINTS_LINE_STRIP,
    RISK_SCHEMA_NAME,
    RISK_TOPIC,
    WRITER_LIBRARY,
    AnnotationStyle,
    ExportSummary,
    annotation_stamp,
    annotations_topic,
    event_message,
    event_metadata,
    event_record,
    export_annotated_mcap,
    exported_topics,
    finite_runs,
    foxglove_time,
    image_annotations,
    risk_message,
    risk_schema,
    schema_bytes,
)
from actfovea_replay.viz.scene import AuditResults

SAMPLES = Path(__file__).resolve().parent.parent / "sample_logs"
LOGS = ("sim_overlay", "sim_clean")
NAN = float("nan")


# -- pure builders ---------------------------------------------------------------------------


def test_foxglove_time_splits_seconds_and_refuses_negative() -> None:
    assert foxglove_time(1_760_000_000_760_000_001) == {"sec": 1_760_000_000, "nsec": 760_000_001}
    assert foxglove_time(0) == {"sec": 0, "nsec": 0}
    with pytest.raises(ValueError, match="negative"):
        foxglove_time(-1)


def test_finite_runs_break_the_corridor_at_unprojectable_points() -> None:
    corridor = np.array([[0, 0], [1, 1], [NAN, 2], [3, 3], [4, 4], [5, 5], [6, NAN], [7, 7]])
    runs = finite_runs(corridor)
    assert [run.tolist() for run in runs] == [[[0, 0], [1, 1]], [[3, 3], [4, 4], [5, 5]]]
    assert finite_runs(np.zeros((0, 2))) == []


def _annotations(**overrides: Any) -> dict[str, Any]:
    arguments: dict[str, Any] = {
        "stamp_ns": 2_000_000_123,
        "contact_px": np.array([10.0, 20.0]),
        "corridor_px": np.array([[10.0, 20.0], [12.0, 22.0], [14.0, 25.0]]),
        "observed_px": (11.0, 19.0),
        "overlay_box": (4.0, 5.0, 30.0, 40.0),
        "state": "overlay",
        "risk": 0.4321,
        "style": AnnotationStyle.for_image(128, 96),
        "metadata": {"view": "agentview", "frame_id": "cam", "step": "3"},
    }
    arguments.update(overrides)
    return image_annotations(**arguments)


def test_image_annotations_draw_every_item_in_foxglove_coordinates() -> None:
    message = _annotations()
    jsonschema.validate(message, dict(IMAGE_ANNOTATIONS_SCHEMA))
    stamp = {"sec": 2, "nsec": 123}
    assert message["timestamp"] == stamp
    items = [*message["circles"], *message["points"], *message["texts"]]
    assert all(item["timestamp"] == stamp for item in items)
    contact, observed = message["circles"]
    # Pixel centres at integers (the monitor) -> at +0.5 (Foxglove's corner origin).
    assert contact["position"] == {"x": 10.0 + PIXEL_CENTRE_OFFSET, "y": 20.0 + PIXEL_CENTRE_OFFSET}
    assert observed["position"] == {"x": 11.5, "y": 19.5}
    assert contact["outline_color"] != observed["outline_color"]
    corridor, box = message["points"]
    assert corridor["type"] == POINTS_LINE_STRIP
    assert [(p["x"], p["y"]) for p in corridor["points"]] == [
        (10.5, 20.5),
        (12.5, 22.5),
        (14.5, 25.5),
    ]
    # The box is end-exclusive pixel bounds, i.e. corner coordinates already.
    assert box["type"] == POINTS_LINE_LOOP
    assert [(p["x"], p["y"]) for p in box["points"]] == [(4, 5), (30, 5), (30, 40), (4, 40)]
    (label,) = message["texts"]
    assert "overlay" in label["text"]
    assert "0.432" in label["text"]
    assert {"key": "frame_id", "value": "cam"} in message["metadata"]


def test_image_annotations_leave_out_what_is_missing() -> None:
    message = _annotations(
        contact_px=np.array([NAN, NAN]),
        corridor_px=np.array([[1.0, 1.0]]),
        observed_px=None,
        overlay_box=None,
        state=None,
    )
    jsonschema.validate(message, dict(IMAGE_ANNOTATIONS_SCHEMA))
    assert message["circles"] == []
    assert message["points"] == []
    assert message["texts"] == []


def test_risk_message_leaves_out_nan_and_validates() -> None:
    row = {
        "step": 7,
        "risk": 0.25,
        "raw_risk": NAN,
        "state": "unknown",
        "state_code": 1,
        "lag_frames": NAN,
        "agentview.consistency": 0.9,
        "wrist.consistency": NAN,
    }
    message = risk_message(row, ["agentview", "wrist"])
    assert message == {
        "step": 7,
        "risk": 0.25,
        "state": "unknown",
        "state_code": 1,
        "consistency": {"agentview": 0.9},
    }
    jsonschema.validate(message, risk_schema(["agentview", "wrist"]))
    with pytest.raises(jsonschema.ValidationError):
        jsonschema.validate({**message, "risk": None}, risk_schema(["agentview", "wrist"]))


FINDING: dict[str, Any] = {
    "cameras": ["agentview", "wrist"],
    "confidence": 0.25296,
    "confirmed_step": 17,
    "end_ns": "1760000003510000000",
    "end_step": 70,
    "evidence": {"regions": {"agentview": [44, 44, 88, 88]}, "steps_in_state": 54},
    "recoverable": True,
    "start_ns": "1760000000760000000",
    "start_step": 15,
    "type": "overlay",
}


def test_event_message_and_record_carry_the_finding() -> None:
    message = event_message(FINDING, 3)
    jsonschema.validate(message, dict(EVENT_SCHEMA))
    assert message["type"] == "overlay"
    assert message["start"] == {"sec": 1_760_000_000, "nsec": 760_000_000}
    assert message["end"] == {"sec": 1_760_000_003, "nsec": 510_000_000}
    metadata = message["metadata"]
    assert metadata == event_metadata(FINDING, 3)
    assert metadata["index"] == "3"
    assert metadata["cameras"] == "agentview,wrist"
    assert metadata["recoverable"] == "true"
    assert json.loads(metadata["evidence"]) == FINDING["evidence"]
    assert float(metadata["confidence"]) == FINDING["confidence"]
    record = event_record(FINDING, 3)
    assert record["start_ns"] == FINDING["start_ns"]
    assert record["end_ns"] == FINDING["end_ns"]
    assert record["type"] == "overlay"
    assert all(isinstance(value, str) for value in record.values())


def test_annotation_stamp_prefers_the_header_of_the_same_frame() -> None:
    assert annotation_stamp(100, (100, 92)) == 92
    assert annotation_stamp(100, (100, None)) == 100
    assert annotation_stamp(100, (108, 92)) == 100  # another frame: keep the log time
    assert annotation_stamp(100, None) == 100


def test_schemas_are_valid_json_schemas() -> None:
    for schema in (IMAGE_ANNOTATIONS_SCHEMA, EVENT_SCHEMA, risk_schema(["a", "b"])):
        jsonschema.Draft202012Validator.check_schema(dict(schema))
        assert json.loads(schema_bytes(schema)) == json.loads(json.dumps(dict(schema)))


def _foxglove_readable(schema: dict[str, Any], path: str = "") -> None:
    """What Foxglove's JSON Schema reader accepts: one type per field, objects with properties
    (packages/mcap-support/src/parseJsonSchema.ts); an enum is a oneOf of numeric consts."""
    assert schema["type"] == "object", path
    assert isinstance(schema.get("properties"), dict), path
    for name, field in schema["properties"].items():
        where = f"{path}.{name}"
        if "oneOf" in field:
            assert all(isinstance(option["const"], int) for option in field["oneOf"]), where
            continue
        assert isinstance(field.get("type"), str), where
        if field["type"] == "object":
            _foxglove_readable(field, where)
        elif field["type"] == "array" and field["items"]["type"] == "object":
            _foxglove_readable(field["items"], where)


def test_schemas_are_readable_by_foxglove() -> None:
    for schema in (IMAGE_ANNOTATIONS_SCHEMA, EVENT_SCHEMA, risk_schema(["agentview", "wrist"])):
        _foxglove_readable(dict(schema))


def _protobuf_fields(descriptor: Any) -> dict[str, Any]:
    return {field.name: field for field in descriptor.fields}


def _check_against_protobuf(schema: dict[str, Any], descriptor: Any, path: str) -> None:
    fields = _protobuf_fields(descriptor)
    assert set(schema["properties"]) == set(fields), path
    for name, field in fields.items():
        sub = schema["properties"][name]
        message = field.message_type
        if message is None or message.full_name == "google.protobuf.Timestamp":
            continue
        nested = sub["items"] if sub.get("type") == "array" else sub
        assert nested.get("title") == message.full_name, f"{path}.{name}"
        _check_against_protobuf(nested, message, f"{path}.{name}")


def test_annotation_schema_matches_foxglove_protobuf_definitions() -> None:
    # Cross-check the transcribed JSON Schema with Foxglove's own definitions (a dev extra).
    module = pytest.importorskip("foxglove_schemas_protobuf.ImageAnnotations_pb2")
    schema = dict(IMAGE_ANNOTATIONS_SCHEMA)
    descriptor = module.ImageAnnotations.DESCRIPTOR
    assert schema["title"] == descriptor.full_name == ANNOTATIONS_SCHEMA_NAME
    _check_against_protobuf(schema, descriptor, "ImageAnnotations")
    points = _protobuf_fields(descriptor)["points"].message_type
    kinds = {value.name: value.number for value in points.enum_types_by_name["Type"].values}
    options = schema["properties"]["points"]["items"]["properties"]["type"]["oneOf"]
    assert {option["title"]: option["const"] for option in options} == kinds
    assert kinds["LINE_LOOP"] == POINTS_LINE_LOOP
    assert kinds["LINE_STRIP"] == POINTS_LINE_STRIP


# -- whole files -----------------------------------------------------------------------------


@pytest.fixture(scope="module")
def audit_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    folder = tmp_path_factory.mktemp("audit")
    run = audit_logs([SAMPLES / f"{name}.mcap" for name in LOGS], folder)
    assert [result.error for result in run.results] == [None] * len(LOGS)
    return folder


@dataclass
class Exported:
    log: Path
    results: AuditResults
    output: Path
    summary: ExportSummary
    log_sha256: str


def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


@pytest.fixture(scope="module", params=LOGS)
def exported(
    request: pytest.FixtureRequest, audit_dir: Path, tmp_path_factory: pytest.TempPathFactory
) -> Exported:
    name = request.param
    log = SAMPLES / f"{name}.mcap"
    before = _sha256(log)
    results = AuditResults.load(audit_dir / name)
    output = tmp_path_factory.mktemp("export") / f"{name}.annotated.mcap"
    summary = export_annotated_mcap(results, log, LoadOptions(), output)
    return Exported(log=log, results=results, output=output, summary=summary, log_sha256=before)


@dataclass
class Record:
    topic: str
    log_time: int
    publish_time: int
    data: dict[str, Any]


def _read(path: Path) -> tuple[Any, list[Record], dict[str, dict[str, str]]]:
    with path.open("rb") as stream:
        reader = make_reader(stream)
        summary = reader.get_summary()
        header = reader.get_header()
        records = [
            Record(
                topic=channel.topic,
                log_time=message.log_time,
                publish_time=message.publish_time,
                data=json.loads(message.data),
            )
            for _, channel, message in reader.iter_messages(log_time_order=False)
        ]
        metadata = {record.name: dict(record.metadata) for record in reader.iter_metadata()}
    return (header, summary), records, metadata


def _on(records: list[Record], topic: str) -> list[Record]:
    return [record for record in records if record.topic == topic]


def _image_header_stamps(log: Path, topic: str) -> Iterator[tuple[int, int]]:
    """(log time, header stamp) of every message on a ROS 2 image topic of ``log``."""
    with log.open("rb") as stream:
        reader = make_reader(stream, decoder_factories=[DecoderFactory()])
        for _, _, message, decoded in reader.iter_decoded_messages(topics=[topic]):
            stamp = decoded.header.stamp
            yield message.log_time, stamp.sec * 1_000_000_000 + stamp.nanosec


def test_schemas_encodings_and_header(exported: Exported) -> None:
    (header, summary), _, _ = _read(exported.output)
    assert header.profile == ""
    assert header.library == WRITER_LIBRARY
    views = exported.results.views
    assert views == ["agentview", "wrist"]
    topics = {channel.topic: channel for channel in summary.channels.values()}
    assert list(topics) == exported_topics(views)
    expected_schema = {
        **{annotations_topic(view): ANNOTATIONS_SCHEMA_NAME for view in views},
        RISK_TOPIC: RISK_SCHEMA_NAME,
        EVENTS_TOPIC: EVENT_SCHEMA_NAME,
    }
    for topic, channel in topics.items():
        schema = summary.schemas[channel.schema_id]
        assert channel.message_encoding == "json"
        assert schema.encoding == "jsonschema"
        assert schema.name == expected_schema[topic]
    assert summary.statistics.chunk_count >= 1
    assert {index.compression for index in summary.chunk_indexes} == {"zstd"}
    cameras = {camera["view"]: camera for camera in exported.results.report["cameras"]}
    for view in views:
        metadata = topics[annotations_topic(view)].metadata
        assert metadata["frame_id"] == cameras[view]["optical_frame"]
        assert metadata["image_topic"] == cameras[view]["image_topic"]


def test_messages_validate_against_the_stored_schemas(exported: Exported) -> None:
    (_, summary), records, _ = _read(exported.output)
    schemas: dict[str, dict[str, Any]] = {
        channel.topic: json.loads(summary.schemas[channel.schema_id].data)
        for channel in summary.channels.values()
    }
    for schema in schemas.values():
        jsonschema.Draft202012Validator.check_schema(schema)
        _foxglove_readable(schema)
    validators = {
        topic: jsonschema.Draft202012Validator(schema) for topic, schema in schemas.items()
    }
    for record in records:
        validators[record.topic].validate(record.data)
    log_times = [record.log_time for record in records]
    assert log_times == sorted(log_times)  # written in log-time order
    assert all(record.publish_time == record.log_time for record in records)


def test_one_annotation_message_per_camera_frame(exported: Exported) -> None:
    _, records, _ = _read(exported.output)
    steps = exported.results.steps
    step_times = set(steps["t_ns"].tolist())
    last = int(steps["t_ns"].max())
    for camera in exported.results.report["cameras"]:
        messages = _on(records, annotations_topic(camera["view"]))
        # The sims log one frame per step: every frame up to the last step is annotated, and
        # stamped with its own header stamp (8 ms before its log time), not the log time.
        frames = [
            header
            for log_time, header in _image_header_stamps(exported.log, camera["image_topic"])
            if log_time <= last
        ]
        stamps = [
            record.data["timestamp"]["sec"] * 1_000_000_000 + record.data["timestamp"]["nsec"]
            for record in messages
        ]
        assert stamps == frames
        assert len(messages) == exported.summary.messages[annotations_topic(camera["view"])]
        assert all(record.log_time in step_times for record in messages)
        contacts = [record.data["circles"] for record in messages]
        assert all(circles for circles in contacts)  # c_t projects in every frame of the sims


def test_annotations_follow_steps_parquet(exported: Exported) -> None:
    _, records, _ = _read(exported.output)
    steps = exported.results.steps
    rows = {int(row["t_ns"]): row for row in steps.to_dict(orient="records")}
    for view in exported.results.views:
        boxes = 0
        for record in _on(records, annotations_topic(view)):
            row = rows[record.log_time]
            box = [row[f"{view}.overlay_{key}"] for key in ("x0", "y0", "x1", "y1")]
            loops = [item for item in record.data["points"] if item["type"] == POINTS_LINE_LOOP]
            if any(math.isnan(value) for value in box):
                assert loops == []
            else:
                boxes += 1
                (loop,) = loops
                x0, y0, x1, y1 = box
                assert [(p["x"], p["y"]) for p in loop["points"]] == [
                    (x0, y0),
                    (x1, y0),
                    (x1, y1),
                    (x0, y1),
                ]
            (text,) = record.data["texts"]
            assert row["state"] in text["text"]
            labels = [circle["metadata"][0]["value"] for circle in record.data["circles"]]
            assert ("observed centre" in labels) == (not math.isnan(row[f"{view}.observed_x"]))
        assert (boxes > 0) == bool(steps[f"{view}.overlay_x0"].notna().any())


def test_one_risk_message_per_step(exported: Exported) -> None:
    _, records, _ = _read(exported.output)
    steps: pd.DataFrame = exported.results.steps
    messages = _on(records, RISK_TOPIC)
    assert len(messages) == len(steps) == exported.summary.steps
    for record, row in zip(messages, steps.to_dict(orient="records"), strict=True):
        assert record.log_time == row["t_ns"]
        assert record.data["step"] == row["step"]
        assert record.data["state"] == row["state"]
        for key in ("risk", "raw_risk", "lag_frames"):
            if math.isnan(row[key]):
                assert key not in record.data  # NaN is left out
            else:
                assert record.data[key] == row[key]
        for view in exported.results.views:
            value = row[f"{view}.consistency"]
            if math.isnan(value):
                assert view not in record.data["consistency"]
            else:
                assert record.data["consistency"][view] == value


def test_events_and_metadata_cover_exactly_the_findings(exported: Exported) -> None:
    _, records, metadata = _read(exported.output)
    findings = exported.results.findings
    if exported.log.stem == "sim_overlay":
        assert findings, "the overlay sample should have a finding"
    events = _on(records, EVENTS_TOPIC)
    assert exported.summary.events == len(events) == len(findings)

    def ns(time: dict[str, int]) -> int:
        return time["sec"] * 1_000_000_000 + time["nsec"]

    got = sorted((e.data["type"], ns(e.data["start"]), ns(e.data["end"])) for e in events)
    want = sorted((f["type"], int(f["start_ns"]), int(f["end_ns"])) for f in findings)
    assert got == want
    assert all(event.log_time == ns(event.data["start"]) for event in events)

    event_records = {name: data for name, data in metadata.items() if name != AUDIT_METADATA_NAME}
    assert set(event_records) == {f"{EVENT_METADATA_PREFIX}{i}" for i in range(len(findings))}
    for index, finding in enumerate(findings):
        record = event_records[f"{EVENT_METADATA_PREFIX}{index}"]
        assert record["type"] == finding["type"]
        assert record["start_ns"] == finding["start_ns"]
        assert record["end_ns"] == finding["end_ns"]
        assert record["start_step"] == str(finding["start_step"])
        assert record["cameras"] == ",".join(finding["cameras"])
    assert exported.summary.metadata_records == len(metadata)

    report = exported.results.report
    audit = metadata[AUDIT_METADATA_NAME]
    assert audit["log"] == report["log"]["name"] == exported.log.name
    assert audit["content_hash"] == report["log"]["content_hash"]
    assert audit["config_hash"] == report["config_hash"]
    assert audit["verdict"] == report["verdict"]


def test_export_is_deterministic_and_leaves_the_log_alone(
    exported: Exported, tmp_path: Path
) -> None:
    again = tmp_path / "again.mcap"
    summary = export_annotated_mcap(exported.results, exported.log, LoadOptions(), again)
    assert again.read_bytes() == exported.output.read_bytes()
    assert summary.messages == exported.summary.messages
    assert summary.warnings == ()
    assert _sha256(exported.log) == exported.log_sha256
    assert [p.name for p in tmp_path.iterdir()] == ["again.mcap"]  # no temporary left


def test_export_replaces_an_older_output(exported: Exported, tmp_path: Path) -> None:
    output = tmp_path / "out.mcap"
    output.write_bytes(b"stale")
    export_annotated_mcap(exported.results, exported.log, LoadOptions(), output)
    assert output.read_bytes() == exported.output.read_bytes()


def test_refuses_to_write_over_the_input_log(audit_dir: Path, tmp_path: Path) -> None:
    log = tmp_path / "sim_overlay.mcap"
    log.write_bytes((SAMPLES / "sim_overlay.mcap").read_bytes())
    before = _sha256(log)
    link = tmp_path / "link.mcap"
    link.symlink_to(log)
    results = AuditResults.load(audit_dir / "sim_overlay")
    for output in (log, tmp_path / "." / "sim_overlay.mcap", link):
        with pytest.raises(UsageError, match="input log"):
            export_annotated_mcap(results, log, LoadOptions(), output)
    assert _sha256(log) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["link.mcap", "sim_overlay.mcap"]


def test_refuses_an_audit_of_another_log(audit_dir: Path, tmp_path: Path) -> None:
    results = AuditResults.load(audit_dir / "sim_clean")
    output = tmp_path / "out.mcap"
    with pytest.raises(UsageError, match="another log"):
        export_annotated_mcap(results, SAMPLES / "sim_overlay.mcap", LoadOptions(), output)
    assert list(tmp_path.iterdir()) == []


def test_warns_when_the_audit_used_another_config(audit_dir: Path, tmp_path: Path) -> None:
    config = ActFoveaConfig()
    shorter = dataclasses.replace(config.reference, corridor_steps=3)
    options = LoadOptions(config=dataclasses.replace(config, reference=shorter))
    results = AuditResults.load(audit_dir / "sim_overlay")
    output = tmp_path / "out.mcap"
    summary = export_annotated_mcap(results, SAMPLES / "sim_overlay.mcap", options, output)
    (warning,) = summary.warnings
    assert "another config" in warning
    _, records, _ = _read(output)
    strips = [
        item
        for record in _on(records, annotations_topic("agentview"))
        for item in record.data["points"]
        if item["type"] == POINTS_LINE_STRIP
    ]
    assert strips
    assert max(len(strip["points"]) for strip in strips) <= 4  # drawn with the given config


def test_export_command_finds_the_logs_folder_in_the_audit_run(
    audit_dir: Path, tmp_path: Path
) -> None:
    from click.testing import CliRunner

    from actfovea_replay.cli import main

    out = tmp_path / "annotated.mcap"
    log = SAMPLES / "sim_overlay.mcap"
    result = CliRunner().invoke(
        main, ["export", str(log), "--audit", str(audit_dir), "-o", str(out)]
    )
    assert result.exit_code == 0, result.output
    assert "1 finding event(s)" in result.output
    _, records, _ = _read(out)
    assert any(record.topic == EVENTS_TOPIC for record in records)
    missing = CliRunner().invoke(
        main,
        ["export", str(log), "--audit", str(tmp_path / "none"), "-o", str(tmp_path / "x.mcap")],
    )
    assert missing.exit_code == 1
    assert not (tmp_path / "x.mcap").exists()
