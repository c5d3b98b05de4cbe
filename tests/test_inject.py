"""Offline injection: exactly the frames the ground truth names change, nothing else does."""

from __future__ import annotations

import dataclasses
import hashlib
import json
from pathlib import Path

import cv2
import numpy as np
import pytest
from builders import LogSpec, write_log

from actfovea_replay.commands.info import info_one, info_to_dict
from actfovea_replay.commands.inject import inject_log
from actfovea_replay.disturb import (
    GROUND_TRUTH_RECORD,
    GroundTruth,
    OfflineDisturbanceError,
    OverlayConfig,
    OverlayPainter,
    parse_disturbance,
    truth_sidecar_path,
)
from actfovea_replay.errors import ExitCode, UsageError
from actfovea_replay.ingest.convert import ClockSource, convert_compressed_image, convert_raw_image
from actfovea_replay.ingest.load import load_episode
from actfovea_replay.ingest.readers import LogFormat, open_log
from actfovea_replay.model.messages import ImageEncoding, ImageMessage

RAW = "/camera/agentview/image_raw"
PNG = "/camera/wrist/image_raw/compressed"
IMAGES = (RAW, PNG)
STEPS = 20


@pytest.fixture(scope="module")
def clean(tmp_path_factory: pytest.TempPathFactory) -> dict[LogFormat, Path]:
    return {  # one folder each: a ROS 1 bag leaves a policy sidecar beside it
        fmt: write_log(tmp_path_factory.mktemp(fmt.name) / "run", fmt, LogSpec(steps=STEPS))
        for fmt in (LogFormat.MCAP, LogFormat.ROS1)
    }


def _digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _read(path: Path) -> tuple[dict[str, list[tuple[int, int | None, bytes]]], dict]:
    """Per topic: (log time, publish time, payload) in order; and the metadata records."""
    with open_log(path) as reader:
        channels = reader.channels()
        result: dict[str, list[tuple[int, int | None, bytes]]] = {t: [] for t in channels}
        for raw in reader.messages(list(channels)):
            result[raw.topic].append((raw.log_ns, raw.publish_ns, raw.data))
        return result, reader.metadata()


def _frames(path: Path, topic: str) -> list[ImageMessage]:
    with open_log(path) as reader:
        decode = reader.decoder(topic)
        convert = convert_raw_image if topic == RAW else convert_compressed_image
        return [
            convert(decode(raw.data), ClockSource(raw.log_ns, raw.publish_ns))
            for raw in reader.messages([topic])
        ]


def _info(path: Path) -> dict:
    """What `info --json` reports, without the file name."""
    return {**info_to_dict(info_one(path)), "file": ""}


def _inject(clean_log: Path, tmp_path: Path, spec: str) -> tuple[Path, GroundTruth]:
    out = tmp_path / "disturbed.mcap"
    before = _digest(clean_log)
    truth = inject_log(clean_log, out, spec)
    assert _digest(clean_log) == before  # the input is never modified
    return out, truth


def _check_truth_artifacts(out: Path, truth: GroundTruth) -> None:
    _, metadata = _read(out)
    assert GroundTruth.from_record(metadata[GROUND_TRUTH_RECORD]) == truth
    sidecar = truth_sidecar_path(out)
    assert sidecar.name == "disturbed.truth.json"
    assert GroundTruth.from_json(sidecar.read_text()) == truth
    assert metadata["actfovea.policy"]  # the input's policy record is carried over


def _check_untouched(clean_log: Path, out: Path, truth: GroundTruth) -> None:
    """Same topics, counts and clocks; every message byte-identical except the named frames."""
    before, _ = _read(clean_log)
    after, _ = _read(out)
    assert before.keys() == after.keys()
    for topic, messages in before.items():
        assert len(after[topic]) == len(messages), topic
        assert [m[:2] for m in after[topic]] == [m[:2] for m in messages], topic
        changed = set(truth.frames.get(topic, ()))
        if topic not in IMAGES:
            assert not changed
        for index, (old, new) in enumerate(zip(messages, after[topic], strict=True)):
            assert (old[2] != new[2]) == (index in changed), (topic, index)
        assert truth.frame_log_ns.get(topic, ()) == tuple(messages[i][0] for i in sorted(changed))


def _frame_steps(clean_log: Path, topic: str) -> list[int]:
    """The step of each frame, from the episode model: the first step whose observation it is.

    Independent of inject's own mapping, so the two must agree on which step a frame is in.
    """
    from actfovea_replay.ingest.load import load_episode
    from actfovea_replay.ingest.topics import view_name

    episode, _ = load_episode(clean_log)
    view = view_name(topic)
    first_step: dict[int, int] = {}
    for step in episode.steps:
        image = step.images[view]
        if image is not None:
            first_step.setdefault(image.stamps.log_ns, step.index)
    data, _ = _read(clean_log)
    return [first_step[m[0]] for m in data[topic]]


def test_overlay_changes_exactly_the_frames_from_onset(clean, tmp_path):
    log = clean[LogFormat.MCAP]
    out, truth = _inject(log, tmp_path, "overlay:onset=5,alpha=0.5,size=0.5")
    _check_untouched(log, out, truth)
    _check_truth_artifacts(out, truth)
    config = parse_disturbance(truth.spec)
    assert isinstance(config, OverlayConfig)
    painter = OverlayPainter(config)
    for topic in IMAGES:
        steps = _frame_steps(log, topic)
        assert truth.frames[topic] == tuple(i for i, s in enumerate(steps) if s >= 5)
        assert truth.views[topic] == ("agentview" if topic == RAW else "wrist")
        for index, (old, new) in enumerate(
            zip(_frames(log, topic), _frames(out, topic), strict=True)
        ):
            assert new.stamps.header_ns == old.stamps.header_ns
            assert new.encoding is old.encoding  # PNG stays PNG (lossless: exact pixels)
            expected = painter.apply(old.rgb()) if index in truth.frames[topic] else old.rgb()
            assert np.array_equal(new.rgb(), expected)
    # nothing but the disturbed frames differs in what `info` reports
    assert _info(log) == _info(out)


@pytest.mark.parametrize("stamps", ["honest", "restamped"])
def test_delay_shows_frame_t_minus_k_with_the_asked_stamps(clean, tmp_path, stamps):
    log = clean[LogFormat.MCAP]
    out, truth = _inject(log, tmp_path, f"delay:frames=3,onset=4,end=15,stamps={stamps}")
    _check_untouched(log, out, truth)
    _check_truth_artifacts(out, truth)
    before, _ = _read(log)
    after, _ = _read(out)
    for topic in IMAGES:
        steps = _frame_steps(log, topic)
        expected = tuple(i for i, s in enumerate(steps) if 4 <= s < 15)
        assert truth.frames[topic] == expected
        old_frames, new_frames = _frames(log, topic), _frames(out, topic)
        for index in expected:
            source = index - 3
            assert np.array_equal(new_frames[index].rgb(), old_frames[source].rgb())
            assert not np.array_equal(new_frames[index].rgb(), old_frames[index].rgb())
            if stamps == "honest":  # the old frame, verbatim
                assert after[topic][index][2] == before[topic][source][2]
                assert new_frames[index].stamps.header_ns == old_frames[source].stamps.header_ns
            else:
                assert new_frames[index].stamps.header_ns == old_frames[index].stamps.header_ns
    if stamps == "restamped":  # stale content under fresh stamps: `info` cannot tell
        assert _info(log) == _info(out)


def test_freeze_repeats_trigger_pixels_with_new_bytes(clean, tmp_path):
    log = clean[LogFormat.MCAP]
    out, truth = _inject(log, tmp_path, "freeze:onset=6")
    _check_untouched(log, out, truth)
    _check_truth_artifacts(out, truth)
    for topic in IMAGES:
        steps = _frame_steps(log, topic)
        trigger = steps.index(6)
        assert truth.frames[topic] == tuple(range(trigger + 1, len(steps)))
        old_frames, new_frames = _frames(log, topic), _frames(out, topic)
        payloads = {new_frames[i].data for i in truth.frames[topic]}
        for index in truth.frames[topic]:
            assert np.array_equal(new_frames[index].rgb(), old_frames[trigger].rgb())
            assert new_frames[index].stamps.header_ns == old_frames[index].stamps.header_ns
        if topic == PNG:  # re-encoded: every repeat has its own bytes
            assert len(payloads) == len(truth.frames[topic])
            assert old_frames[trigger].data not in payloads
        else:  # raw rgb8 has no slot for a tag: identical bytes (documented)
            assert payloads == {old_frames[trigger].data}


def test_ros1_input_keeps_every_value(clean, tmp_path):
    log = clean[LogFormat.ROS1]
    out, truth = _inject(log, tmp_path, "freeze:onset=6,stamps=honest,reencode=false")
    _check_truth_artifacts(out, truth)
    old_episode, _ = load_episode(log, keep_images=True)
    new_episode, _ = load_episode(out, keep_images=True)
    assert len(old_episode.steps) == len(new_episode.steps) == STEPS
    assert new_episode.policy.to_record() == old_episode.policy.to_record()
    for old, new in zip(old_episode.steps, new_episode.steps, strict=True):
        assert new.t_ns == old.t_ns
        assert np.array_equal(new.action.action, old.action.action)
        assert new.joint_state is not None
        assert old.joint_state is not None
        assert np.array_equal(new.joint_state.positions, old.joint_state.positions)
        assert new.joint_state.stamps.header_ns == old.joint_state.stamps.header_ns
        assert new.chunk is not None
        assert old.chunk is not None
        assert np.array_equal(new.chunk.message.actions, old.chunk.message.actions)
        for view in ("agentview", "wrist"):
            old_image, new_image = old.images[view], new.images[view]
            assert old_image is not None
            assert new_image is not None
            if old.index < 7:
                assert new_image.data == old_image.data
                assert new_image.stamps == old_image.stamps.__class__(
                    log_ns=old_image.stamps.log_ns,
                    publish_ns=old_image.stamps.log_ns,  # ROS 1 has none: MCAP gets log time
                    header_ns=old_image.stamps.header_ns,
                )
            else:  # honest replay of the step-6 frame
                frozen = old_episode.steps[6].images[view]
                assert frozen is not None
                assert new_image.data == frozen.data
                assert new_image.stamps.header_ns == frozen.stamps.header_ns
    counts = {t: len(m) for t, m in _read(out)[0].items()}
    assert counts == {t: len(m) for t, m in _read(log)[0].items()}
    assert truth.frames == {RAW: tuple(range(7, STEPS)), PNG: tuple(range(7, STEPS))}


def test_clean_copy_is_faithful(clean, tmp_path):
    log = clean[LogFormat.MCAP]
    out, truth = _inject(log, tmp_path, "none")
    assert truth.type == "none"
    assert truth.frames == {}
    _check_untouched(log, out, truth)
    assert json.loads(truth_sidecar_path(out).read_text())["type"] == "none"


def test_drift_is_refused_offline(clean, tmp_path):
    out = tmp_path / "drift.mcap"
    with pytest.raises(OfflineDisturbanceError) as caught:
        inject_log(clean[LogFormat.MCAP], out, "drift:magnitude=0.2")
    error = caught.value
    assert isinstance(error, UsageError)
    assert error.exit_code is ExitCode.USAGE
    text = str(error)
    assert "\n" not in text
    assert "actfovea simulate --disturb drift" in text
    assert "executed actions" in text
    assert not out.exists()
    assert not truth_sidecar_path(out).exists()


def test_bad_output_paths_are_usage_errors(clean, tmp_path):
    with pytest.raises(UsageError, match=r"\.mcap"):
        inject_log(clean[LogFormat.MCAP], tmp_path / "out.bag", "overlay")
    with pytest.raises(UsageError, match="over or into the input log"):
        inject_log(clean[LogFormat.MCAP], clean[LogFormat.MCAP], "overlay")
    # A rosbag2 log is a directory: nothing may be written inside it.
    bag = write_log(tmp_path / "bag", LogFormat.ROS2_SQLITE3, LogSpec(steps=STEPS))
    with pytest.raises(UsageError, match="over or into the input log"):
        inject_log(bag, bag / "injected.mcap", "overlay")
    assert not (bag / "injected.mcap").exists()


def _as_jpeg(topic: str, step: int, message):
    """LogSpec override: the wrist camera as JPEG instead of PNG."""
    if topic != PNG:
        return message
    ok, jpeg = cv2.imencode(".jpg", cv2.cvtColor(message.rgb(), cv2.COLOR_RGB2BGR))
    assert ok
    return dataclasses.replace(message, encoding=ImageEncoding.JPEG, data=jpeg.tobytes())


def test_jpeg_frames_are_reencoded_only_where_changed(tmp_path):
    log = write_log(tmp_path / "jpeg", LogFormat.MCAP, LogSpec(steps=12, override=_as_jpeg))
    frozen, truth = _inject(log, tmp_path, "freeze:onset=4")
    _check_untouched(log, frozen, truth)
    old_frames, new_frames = _frames(log, PNG), _frames(frozen, PNG)
    trigger = _frame_steps(log, PNG).index(4)
    repeats = truth.frames[PNG]
    assert repeats == tuple(range(trigger + 1, 12))
    assert len({new_frames[i].data for i in repeats} | {old_frames[trigger].data}) == 1 + len(
        repeats
    )
    for index in repeats:  # a COM segment, not a lossy re-compression: identical pixels
        assert new_frames[index].encoding is ImageEncoding.JPEG
        assert np.array_equal(new_frames[index].rgb(), old_frames[trigger].rgb())
    overlaid = tmp_path / "overlay.mcap"
    truth = inject_log(log, overlaid, "overlay:onset=6,alpha=1.0,size=0.5")
    _check_untouched(log, overlaid, truth)
    painter = OverlayPainter(OverlayConfig(onset=6, alpha=1.0, size=0.5))
    box, _ = painter.prepared(32, 32)
    changed = set(truth.frames[PNG])
    for index, (old, new) in enumerate(zip(_frames(log, PNG), _frames(overlaid, PNG), strict=True)):
        assert new.encoding is ImageEncoding.JPEG
        if index in changed:  # alpha 1: the box shows the checker, up to JPEG quality 95 loss
            error = np.abs(new.rgb().astype(int) - painter.apply(old.rgb()).astype(int))[
                box.top : box.bottom, box.left : box.right
            ]
            assert error.mean() < 12
        else:
            assert new.data == old.data
