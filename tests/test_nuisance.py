"""Nuisances: pure frame functions, specs, the truth frame mapping and the log rewriter."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import numpy.typing as npt
import pytest
from builders import LogSpec, write_log
from hypothesis import given
from hypothesis import strategies as st

from actfovea_replay.commands.inject import inject_log
from actfovea_replay.disturb import GroundTruth, truth_sidecar_path
from actfovea_replay.disturb.nuisance import (
    JpegRecompression,
    LightingChange,
    NuisanceSpecError,
    SensorNoise,
    add_sensor_noise,
    adjust_lighting,
    apply_nuisance,
    changes_frame,
    lighting_level,
    noise_rng,
    nuisance_spec,
    parse_nuisance,
    read_truth,
    recompress_jpeg,
    rewrite_log,
    source_index,
)
from actfovea_replay.disturb.payload import REPEAT_TAG, estimate_jpeg_quality
from actfovea_replay.ingest.convert import ClockSource, convert_compressed_image, convert_raw_image
from actfovea_replay.ingest.readers import LogFormat, open_log

UInt8Array = npt.NDArray[np.uint8]
SAMPLES = Path(__file__).resolve().parents[1] / "sample_logs"
RAW = "/camera/agentview/image_raw"
PNG = "/camera/wrist/image_raw/compressed"


def _frame(seed: int = 0, size: int = 24) -> UInt8Array:
    frame: UInt8Array = np.random.default_rng(seed).integers(0, 256, (size, size, 3), np.uint8)
    return frame


def _payloads(path: Path) -> dict[str, list[bytes]]:
    with open_log(path) as reader:
        channels = reader.channels()
        result: dict[str, list[bytes]] = {t: [] for t in channels}
        for raw in reader.messages(list(channels)):
            result[raw.topic].append(bytes(raw.data))
        return result


def _pixels(path: Path, topic: str) -> list[tuple[bytes, UInt8Array]]:
    """(image payload bytes, decoded RGB) of every frame of ``topic``."""
    with open_log(path) as reader:
        decode = reader.decoder(topic)
        out = []
        for raw in reader.messages([topic]):
            clock = ClockSource(raw.log_ns, raw.publish_ns)
            message = decode(raw.data)
            if topic.endswith("/compressed"):
                image = convert_compressed_image(message, clock)
            else:
                image = convert_raw_image(message, clock)
            out.append((image.data, image.rgb()))
        return out


# -- specs ---------------------------------------------------------------------------------------


@given(
    sigma=st.floats(0.0, 20.0, allow_nan=False),
    seed=st.integers(0, 2**31),
    start=st.integers(0, 500),
    ramp=st.integers(1, 100),
    brightness=st.floats(-100.0, 100.0, allow_nan=False),
    contrast=st.floats(0.1, 3.0, allow_nan=False),
    quality=st.integers(1, 100),
)
def test_specs_round_trip(
    sigma: float,
    seed: int,
    start: int,
    ramp: int,
    brightness: float,
    contrast: float,
    quality: int,
) -> None:
    for nuisance in (
        SensorNoise(sigma=sigma, seed=seed),
        LightingChange(start=start, ramp=ramp, brightness=brightness, contrast=contrast),
        JpegRecompression(quality=quality),
    ):
        assert parse_nuisance(nuisance_spec(nuisance)) == nuisance


def test_spec_parsing_and_errors() -> None:
    assert parse_nuisance("none") is None
    assert nuisance_spec(None) == "none"
    assert parse_nuisance("noise:sigma=3") == SensorNoise(sigma=3.0, seed=0)
    assert parse_nuisance("jpeg:quality=30") == JpegRecompression(quality=30)
    for bad in (
        "blur:sigma=1",
        "noise:sigma=-1",
        "noise:sigma=1,sigma=2",
        "noise:gain=1",
        "noise",
        "jpeg:quality=0",
        "jpeg:quality=high",
        "lighting:start=3,ramp=0",
        "lighting:start=3,ramp=5,contrast=0",
        "none:x=1",
    ):
        with pytest.raises(NuisanceSpecError):
            parse_nuisance(bad)


# -- pure functions ------------------------------------------------------------------------------


@given(seed=st.integers(0, 2**32 - 1), index=st.integers(0, 10_000), sigma=st.floats(0.5, 10))
def test_noise_is_deterministic_and_fresh_per_frame(seed: int, index: int, sigma: float) -> None:
    frame = np.full((16, 16, 3), 128, np.uint8)
    before = frame.copy()
    one = add_sensor_noise(frame, sigma, noise_rng(seed, "agentview", index))
    again = add_sensor_noise(frame, sigma, noise_rng(seed, "agentview", index))
    next_frame = add_sensor_noise(frame, sigma, noise_rng(seed, "agentview", index + 1))
    other_view = add_sensor_noise(frame, sigma, noise_rng(seed, "wrist", index))
    assert np.array_equal(frame, before)  # the input is never modified
    assert one.dtype == np.uint8 and one.shape == frame.shape
    assert np.array_equal(one, again)
    assert not np.array_equal(one, next_frame)
    assert not np.array_equal(one, other_view)


def test_noise_has_the_requested_sigma() -> None:
    frame = np.full((96, 96, 3), 128, np.uint8)
    noisy = add_sensor_noise(frame, 4.0, noise_rng(1, "agentview", 0)).astype(np.float64)
    assert abs(float(noisy.mean()) - 128.0) < 0.2
    assert 3.8 < float(noisy.std()) < 4.2
    assert np.array_equal(add_sensor_noise(frame, 0.0, noise_rng(1, "x", 0)), frame)


@given(
    start=st.integers(0, 100),
    ramp=st.integers(1, 50),
    a=st.integers(-10, 200),
    b=st.integers(0, 50),
)
def test_lighting_level_ramps_monotonically(start: int, ramp: int, a: int, b: int) -> None:
    assert lighting_level(start, start, ramp) == 0.0
    assert lighting_level(start + ramp, start, ramp) == 1.0
    low, high = lighting_level(a, start, ramp), lighting_level(a + b, start, ramp)
    assert 0.0 <= low <= high <= 1.0


@given(brightness=st.floats(-60, 60), contrast=st.floats(0.5, 1.5), seed=st.integers(0, 100))
def test_lighting_adjustment(brightness: float, contrast: float, seed: int) -> None:
    frame = _frame(seed)
    assert np.array_equal(adjust_lighting(frame, brightness=0.0, contrast=1.0), frame)
    out = adjust_lighting(frame, brightness=brightness, contrast=contrast)
    expected = np.clip(np.rint(contrast * (frame - 127.5) + 127.5 + brightness), 0, 255)
    assert np.array_equal(out, expected.astype(np.uint8))
    brighter = adjust_lighting(frame, brightness=brightness + 10.0, contrast=contrast)
    assert np.all(brighter >= out)


@given(step=st.integers(0, 80), start=st.integers(0, 40), ramp=st.integers(1, 30))
def test_changes_frame_agrees_with_apply(step: int, start: int, ramp: int) -> None:
    frame = _frame(step)
    lighting = LightingChange(start=start, ramp=ramp, brightness=-30.0, contrast=0.8)
    out = apply_nuisance(frame, lighting, stream="agentview", index=step, step=step)
    if not changes_frame(lighting, step):
        assert np.array_equal(out, frame)
    elif step >= start + ramp:
        full = adjust_lighting(frame, brightness=-30.0, contrast=0.8)
        assert np.array_equal(out, full)


def test_jpeg_recompression() -> None:
    frame: UInt8Array = np.asarray(cv2.GaussianBlur(_frame(3, 64), (7, 7), 2.0), np.uint8)
    rough = recompress_jpeg(frame, 20)
    fine = recompress_jpeg(frame, 95)
    assert rough.shape == frame.shape and rough.dtype == np.uint8
    assert np.array_equal(rough, recompress_jpeg(frame, 20))
    error = [float(np.abs(x.astype(int) - frame).mean()) for x in (fine, rough)]
    assert 0.0 < error[0] < error[1]
    same = apply_nuisance(frame, JpegRecompression(quality=20), stream="w", index=0, step=0)
    assert np.array_equal(same, rough)


def test_bad_frames_are_refused() -> None:
    with pytest.raises(ValueError, match="uint8"):
        add_sensor_noise(np.zeros((4, 4), np.uint8), 1.0, noise_rng(0, "a", 0))
    with pytest.raises(ValueError, match="uint8"):
        adjust_lighting(np.zeros((4, 4, 3), np.float32), brightness=1.0, contrast=1.0)


# -- frame mapping --------------------------------------------------------------------------------


def _truth(
    kind: str, changed: dict[str, tuple[int, ...]], parameters: dict[str, object] | None = None
) -> GroundTruth:
    return GroundTruth(
        type=kind, onset_step=10, end_step=None, parameters=parameters or {}, frames=changed
    )


def test_source_index_follows_the_truth() -> None:
    freeze = _truth("freeze", {"agentview": tuple(range(11, 40))})
    assert source_index(freeze, ("/camera/agentview/image_raw", "agentview"), 25) == 10
    assert source_index(freeze, ("agentview",), 10) == 10  # the trigger shows itself
    assert source_index(freeze, ("agentview",), 5) == 5
    assert source_index(freeze, ("wrist",), 25) == 25  # no record for this stream
    delay = _truth("delay", {"/camera/wrist/image_raw": (1, 2, 3, 4, 5)}, {"frames": 3})
    assert source_index(delay, ("/camera/wrist/image_raw", "wrist"), 5) == 2
    assert source_index(delay, ("/camera/wrist/image_raw", "wrist"), 2) == 0
    assert source_index(delay, ("/camera/wrist/image_raw",), 6) == 6
    assert source_index(None, ("agentview",), 7) == 7
    overlay = _truth("overlay", {"agentview": (3, 4)})
    assert source_index(overlay, ("agentview",), 4) == 4


# -- the rewriter --------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def clean_log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return write_log(tmp_path_factory.mktemp("clean") / "run", LogFormat.MCAP, LogSpec(steps=16))


def test_rewrite_changes_only_the_frames(clean_log: Path, tmp_path: Path) -> None:
    out = tmp_path / "noisy.mcap"
    result = rewrite_log(clean_log, out, "noise:sigma=3,seed=5")
    assert result.frames == result.changed == 32
    assert result.truth is None and not truth_sidecar_path(out).exists()
    before, after = _payloads(clean_log), _payloads(out)
    assert before.keys() == after.keys()
    for topic, messages in before.items():
        if topic in (RAW, PNG):
            assert all(a != b for a, b in zip(messages, after[topic], strict=True)), topic
        else:
            assert messages == after[topic], topic
    for topic in (RAW, PNG):
        old, new = _pixels(clean_log, topic), _pixels(out, topic)
        for (_, a), (_, b) in zip(old, new, strict=True):
            diff = a.astype(np.float64) - b
            assert 1.5 < float(diff.std()) < 4.5
    again = tmp_path / "again.mcap"
    rewrite_log(clean_log, again, "noise:sigma=3,seed=5")
    assert out.read_bytes() == again.read_bytes()


@pytest.mark.parametrize(
    ("disturb", "nuisance"),
    [
        ("delay:frames=3,onset=4,stamps=honest", "noise:sigma=4,seed=2"),
        ("freeze:onset=6", "lighting:start=3,ramp=4,brightness=-40,contrast=0.7"),
        ("freeze:onset=6,reencode=false", "noise:sigma=2,seed=1"),
    ],
)
def test_nuisance_after_a_delay_or_freeze_equals_nuisance_before(
    clean_log: Path, tmp_path: Path, disturb: str, nuisance: str
) -> None:
    first = tmp_path / "first.mcap"
    rewrite_log(clean_log, first, nuisance)
    before = tmp_path / "nuisance_then_disturb.mcap"
    inject_log(first, before, disturb)
    disturbed = tmp_path / "disturbed.mcap"
    truth = inject_log(clean_log, disturbed, disturb)
    after = tmp_path / "disturb_then_nuisance.mcap"
    result = rewrite_log(disturbed, after, nuisance)
    assert result.truth == truth == read_truth(after)
    assert GroundTruth.from_json(truth_sidecar_path(after).read_text()) == truth
    for topic in (RAW, PNG):  # lossless frames: the two orders give the same pixels
        one, two = _pixels(before, topic), _pixels(after, topic)
        assert len(one) == len(two) == 16
        for (_, a), (_, b) in zip(one, two, strict=True):
            assert np.array_equal(a, b), topic


def test_frozen_jpeg_repeats_keep_identical_pixels_and_distinct_bytes(tmp_path: Path) -> None:
    frozen = tmp_path / "frozen.mcap"
    offline = inject_log(SAMPLES / "scripted_reach.mcap", frozen, "freeze:onset=20")
    # as simulate records it: the truth names the views, not the topics
    online = GroundTruth(
        type=offline.type,
        onset_step=offline.onset_step,
        end_step=None,
        parameters=offline.parameters,
        spec=offline.spec,
        frames={offline.views[topic]: indices for topic, indices in offline.frames.items()},
    )
    out = tmp_path / "freeze_noise.mcap"
    rewrite_log(frozen, out, "noise:sigma=3,seed=9", truth=online)
    assert read_truth(out) == online
    frames = _pixels(out, "/camera/agentview/image_raw/compressed")
    trigger = min(online.frames["agentview"]) - 1
    assert trigger == 20
    assert all(np.array_equal(rgb, frames[trigger][1]) for _, rgb in frames[trigger + 1 :])
    assert not np.array_equal(frames[trigger - 1][1], frames[trigger][1])
    repeats = [data for data, _ in frames[trigger + 1 :]]
    assert len(set(repeats)) == len(repeats) and all(REPEAT_TAG in d for d in repeats)


def test_jpeg_quality_of_rewritten_frames(tmp_path: Path) -> None:
    source = SAMPLES / "scripted_reach.mcap"
    topic = "/camera/agentview/image_raw/compressed"
    original = _pixels(source, topic)
    recompressed = tmp_path / "q30.mcap"
    rewrite_log(source, recompressed, "jpeg:quality=30")
    assert {estimate_jpeg_quality(d) for d, _ in _pixels(recompressed, topic)} == {30}
    noisy = tmp_path / "noisy.mcap"
    rewrite_log(source, noisy, "noise:sigma=2")
    assert {estimate_jpeg_quality(d) for d, _ in _pixels(noisy, topic)} == {
        estimate_jpeg_quality(original[0][0])
    }


def test_rewrite_refuses_bad_requests(clean_log: Path, tmp_path: Path) -> None:
    from actfovea_replay.errors import UsageError

    with pytest.raises(NuisanceSpecError):
        rewrite_log(clean_log, tmp_path / "x.mcap", "none")
    with pytest.raises(UsageError):
        rewrite_log(clean_log, tmp_path / "x.bag", "jpeg:quality=30")
