"""The disturbance core: spec parsing, overlay, delay, freeze, drift, ground truth (pure, fast)."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from actfovea_replay.disturb import (
    ChunkDisturber,
    DelayConfig,
    DisturbanceSpecError,
    Disturber,
    DriftConfig,
    DriftPhase,
    FreezeConfig,
    GroundTruth,
    ObservationDisturber,
    OverlayConfig,
    OverlayPattern,
    StampMode,
    make_pattern,
    overlay_box,
    parse_disturbance,
    spec_text,
    vary_payload,
)
from actfovea_replay.errors import ConfigError, ExitCode
from actfovea_replay.model.messages import ImageEncoding, ImageMessage, Stamps

# -- spec parsing -----------------------------------------------------------------------------


def test_paper_defaults():
    delay = parse_disturbance("delay")
    assert isinstance(delay, DelayConfig)
    assert delay.frames == 3  # paper: three frames behind proprioception
    assert delay.stamps is StampMode.HONEST
    overlay = parse_disturbance("overlay")
    assert isinstance(overlay, OverlayConfig)
    assert overlay.pattern is OverlayPattern.CHECKER
    assert overlay.onset > 0  # a clean warm-up
    freeze = parse_disturbance("freeze")
    assert isinstance(freeze, FreezeConfig)
    assert freeze.reencode
    assert freeze.end_step is None  # until termination
    assert parse_disturbance("none") is None
    assert parse_disturbance(" None ") is None


def test_spec_values_are_parsed():
    config = parse_disturbance("overlay:alpha=0.5,pattern=noise,onset=20,size=48px,x=0.3")
    assert config == OverlayConfig(
        alpha=0.5, pattern=OverlayPattern.NOISE, onset=20, size_px=48, x=0.3
    )
    assert parse_disturbance("freeze:trigger=7,reencode=false") == FreezeConfig(
        onset=7, reencode=False
    )
    drift = parse_disturbance("drift:direction=1:0:0:0:0:0,phase=any,end=none")
    assert isinstance(drift, DriftConfig)
    assert drift.direction == (1.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    assert drift.phase is DriftPhase.ANY


@pytest.mark.parametrize(
    ("spec", "key"),
    [
        ("overlay:alpah=0.5", "alpah"),
        ("overlay:alpha=1.5", "alpha"),
        ("overlay:alpha=nan", "alpha"),
        ("overlay:size=2", "size"),
        ("overlay:size=abc", "size"),
        ("overlay:pattern=stripes", "pattern"),
        ("overlay:onset=5,end=5", "end"),
        ("delay:frames=0", "frames"),
        ("delay:frames=three", "frames"),
        ("delay:stamps=fresh", "stamps"),
        ("freeze:reencode=maybe", "reencode"),
        ("freeze:onset=2,trigger=3", "trigger"),
        ("drift:direction=1:0:0", "direction"),
        ("drift:ramp=0", "ramp"),
        ("drift:phase=grasp", "phase"),
        ("drift:magnitude=-1", "magnitude"),
        ("delay:frames=2,frames=3", "frames"),
        ("delay:frames", "frames"),
    ],
)
def test_spec_errors_name_the_key(spec, key):
    with pytest.raises(DisturbanceSpecError) as caught:
        parse_disturbance(spec)
    assert caught.value.key == key
    assert repr(key) in str(caught.value)
    assert isinstance(caught.value, ConfigError)
    assert caught.value.exit_code is ExitCode.USAGE
    assert "\n" not in str(caught.value)


def test_unknown_disturbance_lists_the_known_ones():
    with pytest.raises(DisturbanceSpecError, match="known: delay, drift, freeze, overlay, none"):
        parse_disturbance("blur:sigma=2")
    with pytest.raises(DisturbanceSpecError):
        parse_disturbance("none:onset=3")


_configs = st.one_of(
    st.builds(
        OverlayConfig,
        pattern=st.sampled_from(OverlayPattern),
        alpha=st.floats(0.01, 1.0),
        size=st.floats(0.01, 1.0),
        size_px=st.none() | st.integers(1, 64),
        x=st.floats(0.0, 1.0),
        y=st.floats(0.0, 1.0),
        cell=st.integers(1, 16),
        onset=st.integers(0, 50),
        seed=st.integers(0, 2**31),
    ),
    st.builds(
        DelayConfig,
        frames=st.integers(1, 10),
        stamps=st.sampled_from(StampMode),
        onset=st.integers(0, 50),
    ),
    st.builds(
        FreezeConfig,
        onset=st.integers(0, 50),
        reencode=st.booleans(),
        stamps=st.sampled_from(StampMode),
    ),
    st.builds(
        DriftConfig,
        magnitude=st.floats(0.001, 2.0),
        seed=st.integers(0, 1000),
        onset=st.integers(0, 50),
        ramp=st.integers(1, 20),
        phase=st.sampled_from(DriftPhase),
        direction=st.none() | st.tuples(*[st.floats(-1, 1) for _ in range(6)]).filter(any),
    ),
)


@given(_configs)
def test_canonical_spec_round_trips(config):
    assert parse_disturbance(spec_text(config)) == config


# -- overlay ----------------------------------------------------------------------------------


@given(
    alpha=st.floats(0.05, 1.0),
    size=st.floats(0.05, 1.0),
    x=st.floats(0.0, 1.0),
    y=st.floats(0.0, 1.0),
    pattern=st.sampled_from(OverlayPattern),
    height=st.integers(8, 48),
    width=st.integers(8, 48),
    seed=st.integers(0, 1000),
)
def test_overlay_blends_alpha_inside_the_box_only(alpha, size, x, y, pattern, height, width, seed):
    config = OverlayConfig(alpha=alpha, size=size, x=x, y=y, pattern=pattern, onset=2, seed=seed)
    frame = np.random.default_rng(seed).integers(0, 256, (height, width, 3), dtype=np.uint8)
    disturber = ObservationDisturber(config)
    before, _, changed = disturber.process(1, "agentview", frame, 10)
    assert not changed
    assert np.array_equal(before, frame)
    out, stamp, changed = disturber.process(2, "agentview", frame, 11)
    assert changed
    assert stamp == 11
    box, pattern_box = overlay_box(config, height, width)
    assert not box.empty
    side = max(1, round(size * min(height, width)))  # the patch side before clipping
    pat = make_pattern(config, side)[
        pattern_box.top : pattern_box.bottom, pattern_box.left : pattern_box.right
    ]
    region = frame[box.top : box.bottom, box.left : box.right].astype(np.float64)
    expected = np.clip(np.rint((1 - alpha) * region + alpha * pat), 0, 255)
    assert np.array_equal(out[box.top : box.bottom, box.left : box.right], expected)
    mask = np.ones((height, width), bool)
    mask[box.top : box.bottom, box.left : box.right] = False
    assert np.array_equal(out[mask], frame[mask])
    assert np.array_equal(frame, disturber.process(1, "x", frame, 0)[0])  # input never modified


def test_overlay_is_fixed_in_image_coordinates_and_covers_both_views():
    config = OverlayConfig(onset=0, alpha=1.0, size_px=10, x=0.25, y=0.75)
    disturber = ObservationDisturber(config)
    black = np.zeros((40, 40, 3), np.uint8)
    grey = np.full((40, 40, 3), 128, np.uint8)
    first, _, _ = disturber.process(0, "agentview", black, 0)
    second, _, _ = disturber.process(1, "agentview", grey, 1)
    wrist, _, _ = disturber.process(0, "wrist", grey, 0)
    box, _ = overlay_box(config, 40, 40)
    assert (box.top, box.bottom, box.left, box.right) == (25, 35, 5, 15)
    for out in (first, second, wrist):  # alpha 1: the pattern itself, the same every time
        assert np.array_equal(out[25:35, 5:15], first[25:35, 5:15])
    checker = first[25:35, 5:15]
    assert checker[0, 0].tolist() == [255, 255, 255]
    assert checker[0, 8].tolist() == [0, 0, 0]  # cell 8


def test_overlay_noise_pattern_is_seeded_and_end_is_exclusive():
    a = make_pattern(OverlayConfig(pattern=OverlayPattern.NOISE, seed=3), 16)
    b = make_pattern(OverlayConfig(pattern=OverlayPattern.NOISE, seed=3), 16)
    c = make_pattern(OverlayConfig(pattern=OverlayPattern.NOISE, seed=4), 16)
    assert np.array_equal(a, b)
    assert not np.array_equal(a, c)
    for pattern in OverlayPattern:
        drawn = make_pattern(OverlayConfig(pattern=pattern), 20)
        assert drawn.shape == (20, 20, 3)
        assert drawn.dtype == np.uint8
        assert len(np.unique(drawn.reshape(-1, 3), axis=0)) > 1
    disturber = ObservationDisturber(OverlayConfig(onset=1, end=3))
    frame = np.zeros((16, 16, 3), np.uint8)
    flags = [disturber.process(step, "v", frame, step)[2] for step in range(5)]
    assert flags == [False, True, True, False, False]
    assert disturber.ground_truth().frames == {"v": (1, 2)}


# -- delay ------------------------------------------------------------------------------------


def _coded(index: int) -> np.ndarray:
    """A frame whose pixels encode its index."""
    return np.full((4, 5, 3), index % 256, np.uint8)


@given(
    frames=st.integers(1, 6),
    onset=st.integers(0, 8),
    length=st.integers(1, 25),
    stamps=st.sampled_from(StampMode),
)
def test_delay_shows_frame_t_minus_k(frames, onset, length, stamps):
    disturber = ObservationDisturber(DelayConfig(frames=frames, onset=onset, stamps=stamps))
    for view in ("agentview", "wrist"):
        changed_steps = []
        for step in range(length):
            header = 1000 + step
            out, stamp, changed = disturber.process(step, view, _coded(step), header)
            source = step if step < onset else max(step - frames, 0)  # oldest available first
            assert np.array_equal(out, _coded(source))
            if stamps is StampMode.HONEST:
                assert stamp == 1000 + source
            else:
                assert stamp == header
            assert changed == (source != step)
            if changed:
                changed_steps.append(step)
        assert disturber.ground_truth().frames.get(view, ()) == tuple(changed_steps)


def test_delay_window_ends_fresh():
    disturber = ObservationDisturber(DelayConfig(frames=2, onset=3, end=6))
    shown = [int(disturber.process(s, "v", _coded(s), s)[0][0, 0, 0]) for s in range(9)]
    assert shown == [0, 1, 2, 1, 2, 3, 6, 7, 8]


# -- freeze -----------------------------------------------------------------------------------


@given(onset=st.integers(0, 6), length=st.integers(1, 15), stamps=st.sampled_from(StampMode))
def test_freeze_repeats_the_trigger_frame(onset, length, stamps):
    disturber = ObservationDisturber(FreezeConfig(onset=onset, stamps=stamps))
    for step in range(length):
        frame = _coded(step)
        out, stamp, changed = disturber.process(step, "agentview", frame, 500 + step)
        if step <= onset:
            assert np.array_equal(out, frame)
            assert not changed
        else:
            assert np.array_equal(out, _coded(onset))
            assert changed
            assert stamp == (500 + onset if stamps is StampMode.HONEST else 500 + step)
    frame[:] = 77  # the caller reusing its buffer does not change the frozen frame
    if length > onset + 1:
        assert np.array_equal(disturber.process(length, "agentview", frame, 0)[0], _coded(onset))


def _image(encoding: ImageEncoding, data: bytes) -> ImageMessage:
    return ImageMessage(stamps=Stamps(log_ns=0), frame_id="", encoding=encoding, data=data)


@pytest.mark.parametrize(("encoding", "suffix"), [("jpeg", ".jpg"), ("png", ".png")])
def test_reencoded_repeats_differ_in_bytes_not_pixels(encoding, suffix):
    rgb = np.random.default_rng(0).integers(0, 256, (24, 32, 3), dtype=np.uint8)
    ok, buffer = cv2.imencode(suffix, rgb)
    assert ok
    trigger = buffer.tobytes()
    kind = ImageEncoding(encoding)
    repeats = [vary_payload(trigger, kind, n) for n in range(1, 5)]
    assert len({trigger, *repeats}) == 5  # every payload is distinct
    pixels = _image(kind, trigger).rgb()
    for data in repeats:
        assert np.array_equal(_image(kind, data).rgb(), pixels)
    assert vary_payload(b"\x01\x02", ImageEncoding.RGB8, 1) == b"\x01\x02"  # raw: documented


# -- drift ------------------------------------------------------------------------------------


def _chunk(horizon: int = 10) -> np.ndarray:
    chunk = np.zeros((horizon, 7))
    chunk[:, 0] = 0.1
    chunk[:, 6] = -1.0
    return chunk


@given(
    onset=st.integers(0, 20),
    width=st.integers(1, 40),
    ramp=st.integers(1, 12),
    magnitude=st.floats(0.01, 1.0),
    seed=st.integers(0, 100),
    horizon=st.integers(1, 16),
)
def test_drift_is_windowed_smooth_and_spares_the_gripper(
    onset, width, ramp, magnitude, seed, horizon
):
    end = onset + width
    config = DriftConfig(
        onset=onset, end=end, ramp=ramp, magnitude=magnitude, seed=seed, phase=DriftPhase.ANY
    )
    disturber = ChunkDisturber(config)
    offsets = []
    for step in range(end + 5):
        chunk = _chunk(horizon)
        out = disturber.process(step, chunk, gripper_open=True)
        assert np.array_equal(out[:, 6], chunk[:, 6])  # gripper untouched
        delta = out - chunk
        if not onset <= step < end:
            assert not np.any(delta)
        norms = np.linalg.norm(delta[:, :6], axis=1)
        assert np.all(np.diff(norms) >= -1e-12)  # grows along the chunk
        if norms[-1] > 0 and horizon > 1:
            assert np.all(np.diff(norms) > 0)
        assert norms[-1] <= magnitude + 1e-12
        offsets.append(delta[-1, :6])
    series = np.array(offsets)
    second = np.abs(np.diff(series, n=2, axis=0)).max(initial=0.0)
    # raised-cosine ramps: |d2| <= magnitude * pi^2 / (2 ramp^2) per ramp, at most two at once
    assert second <= magnitude * np.pi**2 / ramp**2 + 1e-9
    assert disturber.ground_truth().chunk_steps == tuple(
        s for s in range(end + 5) if np.any(offsets[s])
    )


def test_drift_is_deterministic_and_phase_conditioned():
    config = DriftConfig(onset=0, ramp=2, seed=5)
    runs = []
    for _ in range(2):
        disturber = ChunkDisturber(config)
        runs.append([disturber.process(s, _chunk(), gripper_open=True) for s in range(6)])
    assert all(np.array_equal(a, b) for a, b in zip(*runs, strict=True))
    other = ChunkDisturber(DriftConfig(onset=0, ramp=2, seed=6)).process(
        3, _chunk(), gripper_open=True
    )
    assert not np.array_equal(other, runs[0][3])
    # approach: no drift while the gripper is closed; transport: only then
    approach = ChunkDisturber(config)
    assert not np.any(approach.process(4, _chunk(), gripper_open=False) - _chunk())
    transport = ChunkDisturber(DriftConfig(onset=0, ramp=2, phase=DriftPhase.TRANSPORT))
    assert np.any(transport.process(4, _chunk(), gripper_open=False) - _chunk())
    assert not np.any(transport.process(20, _chunk(), gripper_open=True) - _chunk())
    given_direction = ChunkDisturber(DriftConfig(onset=0, ramp=1, direction=(0, 2, 0, 0, 0, 0)))
    delta = given_direction.process(0, _chunk(), gripper_open=True) - _chunk()
    assert np.allclose(delta[:, [0, 2, 3, 4, 5, 6]], 0.0)
    assert delta[-1, 1] == pytest.approx(DriftConfig().magnitude)
    with pytest.raises(ValueError, match="action chunk"):
        ChunkDisturber(config).process(0, np.zeros((4, 3)), gripper_open=True)


def test_frame_disturbers_ignore_chunks_and_vice_versa():
    chunk = _chunk()
    assert np.array_equal(ChunkDisturber(DelayConfig()).process(0, chunk, gripper_open=True), chunk)
    frame = _coded(3)
    out, stamp, changed = ObservationDisturber(DriftConfig(onset=0)).process(0, "v", frame, 9)
    assert (np.array_equal(out, frame), stamp, changed) == (True, 9, False)
    clean = Disturber(None)
    assert clean.ground_truth().type == "none"


# -- ground truth -----------------------------------------------------------------------------


def test_ground_truth_round_trips_through_record_and_json():
    disturber = Disturber(parse_disturbance("freeze:onset=1"))
    for step in range(4):
        disturber.observation.process(step, "agentview", _coded(step), step, log_ns=100 + step)
    truth = disturber.ground_truth()
    assert truth.type == "freeze"
    assert truth.onset_step == 1
    assert truth.end_step is None
    assert truth.frames == {"agentview": (2, 3)}
    assert truth.frame_log_ns == {"agentview": (102, 103)}
    assert truth.parameters["stamps"] == "restamped"
    record = truth.to_record()
    assert all(isinstance(v, str) for v in record.values())
    assert GroundTruth.from_record(record) == truth
    assert GroundTruth.from_json(truth.to_json()) == truth
    assert parse_disturbance(truth.spec) == disturber.config


@pytest.mark.parametrize("quality", [20, 50, 75, 90, 95])
def test_jpeg_quality_is_recovered_from_the_quantization_table(quality):
    import cv2

    from actfovea_replay.disturb.payload import estimate_jpeg_quality

    rgb = np.random.default_rng(quality).integers(0, 256, (32, 32, 3), dtype=np.uint8)
    ok, jpeg = cv2.imencode(".jpg", rgb, [cv2.IMWRITE_JPEG_QUALITY, quality])
    assert ok
    assert estimate_jpeg_quality(jpeg.tobytes()) == quality
    assert estimate_jpeg_quality(b"\x89PNG\r\n\x1a\n") is None
