"""Per-camera evidence on synthetic inputs: temporal evidence, lag search, overlay, drift.

Inputs are synthetic with known ground truth (a frozen stream, a static pause, a history jump of k
frames, a lag of k steps, a pasted square, a bent chunk) and wide margins; every threshold comes
from the config objects, so re-tuning them does not break these tests.
"""

from __future__ import annotations

import dataclasses
import itertools
import math

import cv2
import numpy as np
import pytest
from hypothesis import assume, example, given
from hypothesis import strategies as st
from numpy.typing import NDArray

from actfovea_replay.config import ActFoveaConfig
from actfovea_replay.model.episode import ChunkInForce
from actfovea_replay.model.messages import ActionChunkMessage, ImageEncoding, ImageMessage, Stamps
from actfovea_replay.monitor.drift import DriftState, DriftTracker, outlier_bound
from actfovea_replay.monitor.evidence import (
    NO_REPEAT_TEST,
    LagEstimate,
    LagEstimator,
    RepeatTest,
    ViewObservation,
    ViewTracker,
    _median,
    _nanargmax,
    _std,
    displacement_agreement,
    mean_abs_difference,
    pearson_many,
    working_gray,
)
from actfovea_replay.monitor.overlay import (
    FrameHistory,
    OverlayTracker,
    SilhouetteMemo,
    _changed_pixels,
    box_iou,
    densest_box,
    fit_line,
    grow_box,
    moving_silhouette,
    photometric_match,
    propose_dense_region,
    propose_region,
    silhouette_mask,
)
from actfovea_replay.monitor.reference import ReferenceSource, ViewReference
from actfovea_replay.monitor.results import Box
from actfovea_replay.settings.monitor import (
    DriftEvidenceConfig,
    OverlayEvidenceConfig,
    TemporalConfig,
)

CONFIG = ActFoveaConfig()
TEMPORAL = CONFIG.temporal
OVERLAY = CONFIG.overlay
DRIFT = CONFIG.drift
T0 = 1_760_000_000_000_000_000
PERIOD = 50_000_000
SIZE = 128  # full-resolution side of the synthetic frames

U8 = NDArray[np.uint8]
F32 = NDArray[np.float32]


def _texture(seed: int, size: int = 3 * SIZE, low: float = 40.0, high: float = 170.0) -> U8:
    """A smooth grey texture (blurred noise) in [low, high], as RGB."""
    rng = np.random.default_rng(seed)
    noise = cv2.GaussianBlur(rng.normal(size=(size, size)).astype(np.float32), (0, 0), 2.0)
    noise = (noise - noise.min()) / max(float(noise.max() - noise.min()), 1e-6)
    grey = (low + (high - low) * noise).astype(np.uint8)
    return np.repeat(grey[:, :, None], 3, axis=2)


def _crop(texture: U8, dx: float) -> U8:
    """The SIZE x SIZE window of ``texture`` shifted right by ``dx`` px (a moving camera)."""
    x = round(SIZE + dx) % (texture.shape[1] - SIZE)
    return np.ascontiguousarray(texture[SIZE : 2 * SIZE, x : x + SIZE])


def _image(index: int, header_ns: int | None = None) -> ImageMessage:
    t_ns = T0 + index * PERIOD
    return ImageMessage(
        stamps=Stamps(log_ns=t_ns + 8_000_000, header_ns=t_ns if header_ns is None else header_ns),
        frame_id="cam_optical_frame",
        encoding=ImageEncoding.RGB8,
        data=b"",
        width=SIZE,
        height=SIZE,
        step=3 * SIZE,
    )


def _reference(expected_motion_px: float) -> ViewReference:
    """A reference with no projectable contact (only the temporal evidence is exercised)."""
    nan2 = np.full(2, np.nan)
    return ViewReference(
        view="cam",
        contact_px=nan2,
        corridor_px=np.zeros((0, 2)),
        predicted_shift_px=nan2,
        expected_motion_px=expected_motion_px,
        depth_m=math.nan,
        in_view=False,
        source=ReferenceSource.NONE,
    )


def _tracker() -> ViewTracker:
    return ViewTracker("cam", TEMPORAL, CONFIG.foveation, PERIOD)


#: The "informative" motion floor in full-resolution px of the SIZE px synthetic frames.
MIN_MOTION_PX = TEMPORAL.min_expected_motion_work_px * SIZE / TEMPORAL.work_size
#: Image motion (px) of a robot clearly moving: far above the "informative" floor.
MOVING_PX = max(20.0, 10 * MIN_MOTION_PX)
SHIFT_PX = 6.0  # the moving camera's image shift per frame


def _observe_moving(tracker: ViewTracker, texture: U8, frames: int) -> list[ViewObservation]:
    return [
        tracker.observe(_image(i), _crop(texture, SHIFT_PX * i), _reference(MOVING_PX), None)
        for i in range(frames)
    ]


# -- ViewTracker: frozen, paused, jumping back ----------------------------------------------


def test_moving_frames_are_fresh() -> None:
    observations = _observe_moving(_tracker(), _texture(1), 8)
    assert not observations[0].fresh and not observations[0].stale  # nothing to compare with
    for observation in observations[1:]:
        assert observation.fresh and not observation.stale
        assert observation.history_lag is None
        assert observation.replay_similarity < 0.5


def test_a_frozen_stream_while_the_robot_moves_scores_as_replay() -> None:
    texture = _texture(2)
    tracker = _tracker()
    _observe_moving(tracker, texture, 8)
    frozen = _crop(texture, SHIFT_PX * 7)
    for index in range(8, 16):
        observation = tracker.observe(_image(index), frozen.copy(), _reference(MOVING_PX), None)
        assert observation.new_frame and observation.informative
        assert observation.stale and not observation.fresh
        assert observation.replay_similarity == pytest.approx(1.0, abs=1e-6)
        assert observation.history_lag is None


def test_a_frozen_stream_from_the_first_frame_scores_as_replay() -> None:
    frame = _crop(_texture(3), 0.0)
    tracker = _tracker()
    tracker.observe(_image(0), frame, _reference(MOVING_PX), None)
    for index in range(1, 8):
        observation = tracker.observe(_image(index), frame.copy(), _reference(MOVING_PX), None)
        assert observation.stale
        assert observation.replay_similarity == pytest.approx(1.0, abs=1e-6)


def test_a_static_pause_is_neither_stale_nor_flagged() -> None:
    """The same identical frames with no expected motion: the robot rests, the scene too."""
    texture = _texture(2)
    tracker = _tracker()
    _observe_moving(tracker, texture, 8)  # the camera first moved (the change ratio is learnt)
    still = _crop(texture, SHIFT_PX * 7)
    for index in range(8, 20):
        observation = tracker.observe(_image(index), still.copy(), _reference(0.0), None)
        assert observation.new_frame
        assert not observation.informative
        assert not observation.stale and not observation.fresh
        assert observation.history_lag is None
        assert math.isnan(observation.dynamic) and math.isnan(observation.relevance)


@given(
    motion_in_floors=st.floats(min_value=0.1, max_value=4.0).filter(lambda f: abs(f - 1.0) > 0.05),
    seed=st.integers(min_value=0, max_value=2**16),
)
@example(motion_in_floors=0.6, seed=0)  # 1.2 px at 256 px: above a 1 px floor in camera px
def test_the_stale_test_does_not_depend_on_the_camera_resolution(
    motion_in_floors: float, seed: int
) -> None:
    """The same slowly moving scene at 128, 256 and 384 px (each pixel repeated): the motion
    floor is measured where the change is (work_size), so every camera judges it alike."""
    texture = _texture(seed % 7)
    rng = np.random.default_rng(seed)
    base = _crop(texture, 0.0).astype(np.int16)
    # A sparse one-level flicker: a live frame that changes too little to count as fresh.
    flickers = [rng.uniform(size=base.shape[:2]) < TEMPORAL.stale_abs_tau / 4 for _ in range(8)]
    verdicts = []
    for scale in (1, 2, 3):
        tracker = _tracker()
        seen = []
        for index, flicker in enumerate(flickers):
            frame = np.clip(base + flicker[:, :, None], 0, 255).astype(np.uint8)
            frame = np.repeat(np.repeat(frame, scale, axis=0), scale, axis=1)
            expected = motion_in_floors * MIN_MOTION_PX * scale
            observation = tracker.observe(_image(index), frame, _reference(expected), None, index)
            seen.append((observation.informative, observation.stale, observation.fresh))
        verdicts.append(seen)
    assert verdicts[1] == verdicts[0]
    assert verdicts[2] == verdicts[0]
    assert all(informative == (motion_in_floors > 1.0) for informative, _, _ in verdicts[0])


def _decelerate_then_resend(
    config: TemporalConfig, *, honest_stamps: bool = True
) -> list[ViewObservation]:
    """Moving frames 0-7; frames 8-10 new captures (new stamps) of a robot slowing to a near stop
    (the image changes too little to count as fresh); from 11 on frame 10 is re-sent, with its
    own stamp (``honest_stamps``) or a fresh one, while the robot moves again."""
    texture = _texture(4)
    tracker = ViewTracker("cam", config, CONFIG.foveation, PERIOD)
    _observe_moving(tracker, texture, 8)
    observations = []
    rng = np.random.default_rng(0)
    for index in range(8, 11):
        # A sparse one-level flicker: a change above "identical", below the stale threshold.
        still = _crop(texture, SHIFT_PX * 7).astype(np.int16)
        still += (rng.uniform(size=still.shape) < config.stale_abs_tau / 2).astype(np.int16)
        still = np.clip(still, 0, 255).astype(np.uint8)
        observation = tracker.observe(_image(index), still, _reference(0.5), None, index)
        observations.append(observation)
    resent = still  # frame 10, as captured
    stamp = T0 + 10 * PERIOD
    for index in range(11, 16):
        image = _image(index, header_ns=stamp if honest_stamps else None)
        observation = tracker.observe(image, resent.copy(), _reference(MOVING_PX), None, index)
        observations.append(observation)
    return observations


def test_a_run_of_repeats_is_dated_from_its_first_repeated_header_stamp() -> None:
    # The stamps alone date it (the exact-copy rule off).
    stamps_only = dataclasses.replace(TEMPORAL, identical_dates_repeats=False)
    observations = _decelerate_then_resend(stamps_only)
    first_stale = next(o for o in observations if o.stale)
    assert first_stale.stamp_repeat
    assert first_stale.repeat_since == 11
    undated = _decelerate_then_resend(dataclasses.replace(stamps_only, stamp_dates_repeats=False))
    assert next(o for o in undated if o.stale).repeat_since == 8


def test_a_run_of_repeats_is_dated_from_its_first_exact_copy() -> None:
    """Restamped: the stamps say nothing, but the settling frames still changed a little."""
    observations = _decelerate_then_resend(TEMPORAL, honest_stamps=False)
    first_stale = next(o for o in observations if o.stale)
    assert not first_stale.stamp_repeat
    assert first_stale.repeat_since == 11
    off = dataclasses.replace(TEMPORAL, identical_dates_repeats=False)
    undated = _decelerate_then_resend(off, honest_stamps=False)
    assert next(o for o in undated if o.stale).repeat_since == 8


def test_a_replay_that_began_while_the_robot_rested_is_dated_from_its_first_exact_copy() -> None:
    """Frames 8-10 settle (a little flicker); from 11 the stream repeats frame 10 exactly while
    the robot rests (11-15) and then moves (16-19): the run is stale once the robot moves, and
    dated from the first exact copy, not from the motion."""
    texture = _texture(7)
    tracker = _tracker()
    _observe_moving(tracker, texture, 8)
    rng = np.random.default_rng(1)
    frame = _crop(texture, SHIFT_PX * 7)
    for index in range(8, 11):
        flicker = rng.uniform(size=frame.shape) < TEMPORAL.stale_abs_tau / 2
        frame = np.clip(_crop(texture, SHIFT_PX * 7).astype(np.int16) + flicker, 0, 255)
        frame = frame.astype(np.uint8)
        tracker.observe(_image(index), frame, _reference(0.0), None, index)
    observations = [
        tracker.observe(_image(i), frame.copy(), _reference(0.0 if i < 16 else MOVING_PX), None, i)
        for i in range(11, 20)
    ]
    assert not any(o.stale for o in observations[:5])
    first_stale = next(o for o in observations if o.stale)
    assert first_stale.repeat_since == 11


def test_a_message_repeated_at_the_same_log_time_is_not_a_new_frame() -> None:
    """A camera slower than the control loop: the step reuses the previous message."""
    tracker = _tracker()
    frame = _crop(_texture(4), 0.0)
    tracker.observe(_image(0), frame, _reference(MOVING_PX), None)
    again = tracker.observe(_image(0), frame, _reference(MOVING_PX), None)
    assert not again.new_frame and not again.stale and not again.fresh


def test_a_missing_image_is_unavailable() -> None:
    observation = _tracker().observe(None, None, _reference(MOVING_PX), None)
    assert not observation.available and not observation.stale
    assert math.isnan(observation.change)


@given(
    lag=st.integers(2, TEMPORAL.max_lag_frames),
    seed=st.integers(0, 2**16),
    extra=st.integers(0, 4),
)
def test_a_frame_repeating_frame_t_minus_k_gives_history_lag_k(
    lag: int, seed: int, extra: int
) -> None:
    texture = _texture(seed)
    tracker = _tracker()
    frames = [_crop(texture, SHIFT_PX * i) for i in range(lag + extra + 1)]
    for index, frame in enumerate(frames):
        observation = tracker.observe(_image(index), frame, _reference(MOVING_PX), None)
        assert observation.history_lag is None
    current = len(frames)
    jumped = frames[current - lag].copy()
    observation = tracker.observe(_image(current), jumped, _reference(MOVING_PX), None)
    assert observation.fresh
    assert observation.history_lag == lag


@pytest.mark.parametrize("back", [True, False])
def test_a_robot_moving_in_a_cycle_shows_the_same_frames_again_without_a_history_jump(
    back: bool,
) -> None:
    """A period-4 cycle of frames; the tcp follows the same cycle (``back``: the robot is where
    it was four frames ago) or keeps drifting 0.5 mm per frame (too little to count as motion,
    too much to be back: an exact old frame then is a replay)."""
    texture = _texture(6)
    tracker = _tracker()
    period = 4
    lags = []
    for index in range(4 * period):
        phase = index % period
        tcp = np.array([0.3 + 0.002 * phase, 0.0, 0.2])
        if not back:
            tcp[1] += 0.0005 * index
        reference = dataclasses.replace(_reference(MOVING_PX), tcp_world_m=tcp)
        frame = _crop(texture, SHIFT_PX * phase)
        lags.append(tracker.observe(_image(index), frame, reference, None).history_lag)
    if back:
        assert all(lag is None for lag in lags)
    else:
        assert period in lags[period:]


def test_a_frame_repeating_the_previous_one_is_a_repeat_not_a_history_jump() -> None:
    texture = _texture(5)
    tracker = _tracker()
    _observe_moving(tracker, texture, 6)
    observation = tracker.observe(
        _image(6), _crop(texture, SHIFT_PX * 5), _reference(MOVING_PX), None
    )
    assert observation.stale and observation.history_lag is None


def test_header_stamp_lag_is_measured_in_control_periods() -> None:
    tracker = _tracker()
    frame = _crop(_texture(6), 0.0)
    proprio = T0 + 10 * PERIOD
    observation = tracker.observe(
        _image(10, header_ns=proprio - 3 * PERIOD), frame, _reference(MOVING_PX), proprio
    )
    assert observation.stamp_lag_frames == pytest.approx(3.0)


# -- ViewTracker: the named steps of observe, one at a time ---------------------------------


def _work(texture: U8, dx: float = 0.0) -> F32:
    """The working grey image of a SIZE px frame, as observe measures it."""
    return working_gray(_crop(texture, dx), TEMPORAL.work_size)


def _in_view(contact: tuple[float, float] = (64.0, 64.0), shift: float = 0.0) -> ViewReference:
    """A reference with c_t in view, a corridor heading right and a predicted shift right."""
    cx, cy = contact
    return ViewReference(
        view="cam",
        contact_px=np.array([cx, cy]),
        corridor_px=np.array([[cx, cy], [cx + 30.0, cy]]),
        predicted_shift_px=np.array([shift, 0.0]),
        expected_motion_px=MOVING_PX,
        depth_m=0.5,
        in_view=True,
        source=ReferenceSource.FORWARD_KINEMATICS,
    )


def test_stamp_health_finds_a_repeated_header_stamp_and_the_lag_in_periods() -> None:
    tracker = _tracker()
    header = T0 + 10 * PERIOD
    tracker._remember(_work(_texture(1)), _reference(MOVING_PX), header + 1, header)
    repeat, lag = tracker._stamp_health(True, header, header + 2 * PERIOD)
    assert repeat
    assert lag == pytest.approx(2.0)
    assert tracker._stamp_health(False, header, None)[0] is False  # a reused message
    assert math.isnan(tracker._stamp_health(True, header + PERIOD, None)[1])


def test_note_motion_shown_looks_back_by_the_lag_and_accumulates_new_frames_only() -> None:
    config = dataclasses.replace(TEMPORAL, stale_test_follows_lag=True)
    tracker = ViewTracker("cam", config, CONFIG.foveation, PERIOD)
    for motion in (1.0, 2.0, 3.0, 4.0):
        tracker.observe(None, None, _reference(motion), None)  # records the expected motion
    assert tracker._note_motion_shown(4.0, new_frame=False, lag_frames=None) == 4.0
    assert tracker._note_motion_shown(4.0, new_frame=True, lag_frames=2) == 2.0
    assert math.isnan(tracker._note_motion_shown(4.0, new_frame=True, lag_frames=9))
    assert list(tracker._recent_motion) == [2.0]
    assert tracker._motion_since_change == pytest.approx(2.0)


def test_repeat_test_types_a_frame_by_its_change_and_the_motion_it_should_show() -> None:
    tracker = _tracker()
    small = TEMPORAL.stale_abs_tau / 2
    moving = tracker._repeat_test(
        small, MOVING_PX, shows_motion=True, stamp_repeat=False, accumulated=False
    )
    assert (moving.stale, moving.fresh, moving.identical) == (True, False, False)
    assert moving.replay_similarity == pytest.approx(math.exp(-0.5))
    resting = tracker._repeat_test(
        small, 0.0, shows_motion=False, stamp_repeat=False, accumulated=False
    )
    assert (resting.stale, resting.fresh, resting.changed_at_rest) == (False, False, True)
    copy = tracker._repeat_test(0.0, 0.0, shows_motion=False, stamp_repeat=False, accumulated=True)
    assert (copy.stale, copy.identical) == (True, True)
    resent = tracker._repeat_test(
        small, 0.0, shows_motion=False, stamp_repeat=True, accumulated=False
    )
    assert resent.stale and not resent.changed_at_rest
    changed = tracker._repeat_test(
        10 * TEMPORAL.stale_cap, MOVING_PX, shows_motion=True, stamp_repeat=False, accumulated=True
    )
    assert changed.fresh and not changed.stale


def _test(*, fresh: bool = False, identical: bool = False) -> RepeatTest:
    return dataclasses.replace(NO_REPEAT_TEST, fresh=fresh, identical=identical, stale=not fresh)


def test_date_repeat_run_dates_a_run_once_the_robot_moved_and_a_fresh_frame_ends_it() -> None:
    tracker = _tracker()
    onset = 1.0
    tracker._date_repeat_run(_test(), stamp_repeat=False, step_index=3, onset_motion_px=onset)
    assert (tracker._repeat_since, tracker._repeat_start) == (None, 3)  # the robot is still
    tracker._motion_since_change = onset
    tracker._date_repeat_run(_test(), stamp_repeat=False, step_index=4, onset_motion_px=onset)
    assert (tracker._repeat_since, tracker._repeat_start) == (4, 3)
    tracker._date_repeat_run(
        _test(fresh=True), stamp_repeat=False, step_index=5, onset_motion_px=onset
    )
    assert (tracker._repeat_since, tracker._repeat_start) == (None, None)
    assert tracker._motion_since_change == 0.0


def test_date_repeat_run_dates_a_run_from_its_first_exact_copy_and_first_resent_stamp() -> None:
    tracker = _tracker()
    onset = 1.0
    tracker._motion_since_change = onset
    tracker._date_repeat_run(_test(), stamp_repeat=False, step_index=2, onset_motion_px=onset)
    tracker._date_repeat_run(
        _test(identical=True), stamp_repeat=False, step_index=3, onset_motion_px=onset
    )
    assert tracker._repeat_since == 3  # the frame before changed a little: it was live
    tracker._date_repeat_run(
        _test(identical=True), stamp_repeat=True, step_index=6, onset_motion_px=onset
    )
    assert (tracker._repeat_since, tracker._repeat_start) == (6, 6)
    tracker._date_repeat_run(
        _test(identical=True), stamp_repeat=True, step_index=7, onset_motion_px=onset
    )
    assert tracker._repeat_since == 6  # only the first re-sent stamp dates the run


def test_learn_change_per_px_learns_from_informative_motion_only() -> None:
    tracker = _tracker()
    for _ in range(3):
        tracker._learn_change_per_px(0.2, 0.5 * MIN_MOTION_PX, MIN_MOTION_PX)
    assert tracker.change_per_px is None
    for _ in range(3):
        tracker._learn_change_per_px(3.0, 2 * MOVING_PX, MIN_MOTION_PX)
    assert tracker.change_per_px == pytest.approx(3.0 / (2 * MOVING_PX))


def _with_history(tracker: ViewTracker, frames: list[F32], tcp: list[NDArray[np.float64]]) -> None:
    for frame, position in zip(frames, tcp, strict=True):
        reference = dataclasses.replace(_reference(MOVING_PX), tcp_world_m=position)
        tracker._remember(frame, reference, 0, None)


@pytest.mark.parametrize("moved", [True, False])
def test_history_jump_finds_the_age_of_the_older_frame_a_fresh_frame_copies(moved: bool) -> None:
    texture = _texture(3)
    frames = [_work(texture, SHIFT_PX * i) for i in range(4)]
    tracker = _tracker()
    tcp = [np.array([0.3 + 0.05 * i, 0.0, 0.2]) for i in range(4)]
    _with_history(tracker, frames, tcp)
    now = tcp[1] + (np.array([0.2, 0.0, 0.0]) if moved else 0.0)
    reference = dataclasses.replace(_reference(MOVING_PX), tcp_world_m=now)
    change = mean_abs_difference(frames[1], frames[-1])
    found = tracker._history_jump(frames[1].copy(), change, reference)
    # An exact copy of an older frame while the robot is back where it was then is no replay.
    assert found == ((3, True) if moved else (None, False))


def test_motion_in_masks_is_high_for_motion_at_the_contact_and_nan_without_motion() -> None:
    tracker = _tracker()
    size = TEMPORAL.work_size
    scale = (size / SIZE, size / SIZE)
    reference = _in_view()
    c_work = reference.contact_px * np.array(scale)
    nothing = np.zeros((size, size), np.float32)
    assert all(math.isnan(v) for v in tracker._motion_in_masks(nothing, c_work, reference, scale))
    at_contact = nothing.copy()
    cx, cy = (round(float(v)) for v in c_work)
    at_contact[cy - 2 : cy + 3, cx - 2 : cx + 3] = 50.0
    far = nothing.copy()
    far[2:7, 2:7] = 50.0
    relevance, corridor = tracker._motion_in_masks(at_contact, c_work, reference, scale)
    far_relevance, far_corridor = tracker._motion_in_masks(far, c_work, reference, scale)
    assert relevance > far_relevance
    assert corridor > far_corridor
    assert 0.0 <= far_relevance <= relevance <= 1.0


def test_locate_gripper_needs_a_template_then_finds_c_t_in_the_same_frame() -> None:
    tracker = _tracker()
    gray = _work(_texture(4))
    contact = np.array([64.0, 64.0])
    scale = (TEMPORAL.work_size / SIZE, TEMPORAL.work_size / SIZE)
    c_work = contact * np.array(scale)
    assert tracker._locate_gripper(gray, c_work, contact, scale, SIZE) is None  # cuts one
    found = tracker._locate_gripper(gray, c_work, contact, scale, SIZE)
    assert found is not None
    assert found.center_error_px < 1.0
    assert found.geometric > 0.9


def test_displacement_agreement_rewards_direction_and_magnitude() -> None:
    shift = np.array([4.0, 0.0])
    assert displacement_agreement(shift, shift, 1.0) == pytest.approx(1.0)
    assert displacement_agreement(-shift, shift, 1.0) == pytest.approx(0.5)
    assert displacement_agreement(shift / 2, shift, 1.0) == pytest.approx(0.75)
    assert math.isnan(displacement_agreement(shift, shift, 10.0))  # prediction below the floor


def test_change_agreement_compares_the_change_with_the_one_predicted_from_motion() -> None:
    tracker = _tracker()
    assert math.isnan(tracker._change_agreement(1.0, MOVING_PX))  # k not learnt yet
    for _ in range(3):
        tracker._learn_change_per_px(2.0, MOVING_PX, MIN_MOTION_PX)
    assert tracker._change_agreement(2.0, MOVING_PX) == pytest.approx(1.0)
    assert tracker._change_agreement(1.0, MOVING_PX) == pytest.approx(0.5)


def test_image_evidence_of_a_camera_following_its_prediction_is_consistent() -> None:
    """A texture moving right by SHIFT_PX per frame with c_t fixed on it (shifted likewise)."""
    texture = _texture(7)
    tracker = _tracker()
    size = (SIZE, SIZE)
    evidence = []
    for index in range(1, 5):
        evidence.append(
            tracker._image_evidence(
                _work(texture, SHIFT_PX * index),
                _work(texture, SHIFT_PX * (index - 1)),
                _in_view(shift=SHIFT_PX),
                size,
                informative=True,
                min_motion_px=MIN_MOTION_PX,
                change=1.0,
            )
        )
    assert evidence[0].observed_px is None  # no template yet: no center
    last = evidence[-1]
    assert last.observed_px is not None
    assert 0.0 <= last.relevance <= 1.0
    assert 0.0 <= last.geometric <= 1.0
    missing = tracker._image_evidence(
        _work(texture),
        _work(texture),
        _reference(MOVING_PX),
        size,
        informative=False,
        min_motion_px=MIN_MOTION_PX,
        change=0.0,
    )
    assert missing.observed_px is None
    assert all(math.isnan(v) for v in (missing.geometric, missing.corridor, missing.dynamic))


def test_remember_keeps_the_frame_for_the_next_step() -> None:
    tracker = _tracker()
    assert not tracker.has_frames
    tracker._remember(_work(_texture(8)), _reference(MOVING_PX), 5, 4)
    assert tracker.has_frames
    assert (tracker._last_log_ns, tracker._last_header_ns) == (5, 4)


# -- LagEstimator ---------------------------------------------------------------------------


def _observation(change: float, expected: float, *, new_frame: bool = True) -> ViewObservation:
    return dataclasses.replace(
        ViewObservation.missing("cam", expected),
        available=True,
        new_frame=new_frame,
        change=change,
        informative=expected >= MIN_MOTION_PX,
        fresh=True,
    )


MAX_TEST_LAG = min(5, TEMPORAL.max_lag_frames)


def _motion_profile(seed: int, length: int, smoothing: int) -> NDArray[np.float64]:
    """A random smooth non-negative image-motion profile (px per step), 0..30 px."""
    rng = np.random.default_rng(seed)
    raw = rng.normal(size=length + smoothing)
    kernel = np.ones(smoothing) / smoothing
    smooth = np.convolve(raw, kernel, mode="valid")[:length]
    smooth = (smooth - smooth.min()) / max(float(np.ptp(smooth)), 1e-9)
    return np.asarray(30.0 * smooth, dtype=np.float64)


def _windows_vary(motion: NDArray[np.float64], total: int) -> bool:
    """Every candidate window of the final estimate has enough predicted-motion variation."""
    window, max_lag = TEMPORAL.lag_window, TEMPORAL.max_lag_frames
    history = motion[total - (window + max_lag + 1) : total]
    for candidate in range(max_lag + 1):
        end = history.size - candidate
        predicted = np.sqrt(history[end - window : end])
        if predicted.std() < 2 * TEMPORAL.lag_min_motion_std:
            return False
    return True


def _estimate_lag(
    motion: NDArray[np.float64], lag: int, gain: float, views: int = 1
) -> LagEstimate | None:
    estimator = LagEstimator(tuple(f"cam{v}" for v in range(views)), TEMPORAL)
    estimate = None
    # The observed image change at step t follows the motion predicted at t - lag.
    for t in range(lag, motion.size):
        observations = {
            f"cam{v}": dataclasses.replace(
                _observation(gain * motion[t - lag], motion[t]), view=f"cam{v}"
            )
            for v in range(views)
        }
        estimate = estimator.push(observations)
    return estimate


@given(
    lag=st.integers(0, MAX_TEST_LAG),
    seed=st.integers(0, 2**16),
    smoothing=st.integers(1, 3),
    gain=st.floats(0.05, 5.0),
    views=st.integers(1, 2),
)
def test_lag_search_recovers_a_known_shift(
    lag: int, seed: int, smoothing: int, gain: float, views: int
) -> None:
    length = TEMPORAL.lag_window + TEMPORAL.max_lag_frames + 12 + lag
    motion = _motion_profile(seed, length, smoothing)
    assume(_windows_vary(motion, motion.size))
    estimate = _estimate_lag(motion, lag, gain, views)
    assert estimate is not None
    assert estimate.lag == lag
    assert estimate.correlation == pytest.approx(1.0, abs=1e-6)


def test_unshifted_series_give_lag_zero() -> None:
    motion = _motion_profile(11, TEMPORAL.lag_window + TEMPORAL.max_lag_frames + 20, 2)
    assert _windows_vary(motion, motion.size)
    estimator = LagEstimator(("cam",), TEMPORAL)
    estimate = None
    for value in motion:
        estimate = estimator.push({"cam": _observation(0.7 * value, value)})
    assert estimate is not None
    assert estimate.lag == 0
    assert estimate.margin == pytest.approx(0.0, abs=1e-9)
    assert estimate.zero_correlation == pytest.approx(1.0, abs=1e-6)


def test_lag_search_waits_for_a_full_window() -> None:
    estimator = LagEstimator(("cam",), TEMPORAL)
    motion = _motion_profile(3, TEMPORAL.lag_window + TEMPORAL.max_lag_frames - 1, 1)
    for value in motion:
        assert estimator.push({"cam": _observation(value, value)}) is None


# -- overlay: region proposals --------------------------------------------------------------

WORK = OVERLAY.work_size


def _square_side(size: int) -> int:
    """A square whose area is the geometric mean of the allowed region areas: far from both."""
    fraction = math.sqrt(OVERLAY.min_area * OVERLAY.max_area)
    return max(4, round(math.sqrt(fraction) * size))


def _grey(seed: int, size: int = WORK) -> F32:
    return _texture(seed, size)[:, :, 0].astype(np.float32)


def _noise(seed: int, size: int = WORK) -> F32:
    """Sensor noise well below the jump threshold."""
    rng = np.random.default_rng(seed)
    return rng.normal(0.0, OVERLAY.jump_tau / 8, (size, size)).astype(np.float32)


def _absdiff(a: NDArray[np.floating], b: NDArray[np.floating]) -> F32:
    return np.abs(np.asarray(a, np.float32) - np.asarray(b, np.float32))


def _true_box(x: int, y: int, side: int) -> Box:
    return (x, y, x + side, y + side)


def test_box_iou_cases() -> None:
    assert box_iou((0, 0, 10, 10), (0, 0, 10, 10)) == 1.0
    assert box_iou((0, 0, 10, 10), (10, 0, 20, 10)) == 0.0  # touching, end-exclusive
    assert box_iou((0, 0, 10, 10), (20, 20, 30, 30)) == 0.0
    assert box_iou((0, 0, 10, 10), (5, 0, 15, 10)) == pytest.approx(50 / 150)
    assert box_iou((0, 0, 10, 10), (2, 2, 8, 8)) == pytest.approx(36 / 100)
    assert box_iou((0, 0, 0, 0), (0, 0, 0, 0)) == 0.0  # empty boxes
    assert box_iou((3, 4, 9, 12), (1, 2, 7, 10)) == box_iou((1, 2, 7, 10), (3, 4, 9, 12))


@pytest.mark.parametrize(("x", "y"), [(10, 12), (60, 30), (90, 85)])
def test_a_bright_square_pasted_into_a_static_scene_is_proposed(x: int, y: int) -> None:
    assert OVERLAY.jump_tau < 60, "the test's square is ~85 grey levels above the scene"
    side = _square_side(WORK)
    scene = _grey(1)
    before = scene + _noise(2)
    after = scene.copy()
    after[y : y + side, x : x + side] = 255.0
    after += _noise(3)
    jump = _absdiff(np.clip(after, 0, 255), np.clip(before, 0, 255))
    found = propose_region(jump, OVERLAY)
    assert found is not None
    box, level, contrast = found
    assert box_iou(box, _true_box(x, y, side)) >= 0.8
    assert level > OVERLAY.jump_tau and contrast >= OVERLAY.min_contrast


def test_a_square_on_the_robot_is_explained_by_its_motion() -> None:
    side = _square_side(WORK)
    jump = np.zeros((WORK, WORK), np.float32)
    jump[40 : 40 + side, 40 : 40 + side] = 100.0
    explained = np.zeros((WORK, WORK), bool)
    explained[30 : 50 + side, 30 : 50 + side] = True
    assert propose_region(jump, OVERLAY) is not None
    jump[explained] = 0.0  # as the tracker does with the robot's silhouette
    assert propose_region(jump, OVERLAY) is None


def test_a_global_brightness_change_is_not_a_region() -> None:
    scene = _grey(4)
    before = scene + _noise(5)
    after = np.clip(scene * 1.3 + 25.0, 0, 255) + _noise(6)
    jump = _absdiff(after.astype(np.float32), before.astype(np.float32))
    assert float(np.median(jump)) > OVERLAY.jump_tau  # the whole image jumped
    assert propose_region(jump, OVERLAY) is None


@pytest.mark.parametrize("kind", ["sensor", "uniform"])
def test_pure_noise_is_not_a_region(kind: str) -> None:
    if kind == "sensor":
        jump = _absdiff(_noise(7), _noise(8))
    else:
        rng = np.random.default_rng(9)
        jump = _absdiff(
            rng.uniform(0, 255, (WORK, WORK)).astype(np.float32),
            rng.uniform(0, 255, (WORK, WORK)).astype(np.float32),
        )
    assert propose_region(jump, OVERLAY) is None


def _blended_jump(alpha: float, seed: int, x: int, y: int) -> tuple[F32, Box]:
    """The jump map of a random high-contrast pattern alpha-blended into a static scene."""
    side = _square_side(WORK)
    rng = np.random.default_rng(seed)
    scene = _grey(seed, WORK)
    cells = rng.integers(0, 2, (side // 4 + 1, side // 4 + 1)).astype(np.float32) * 255.0
    pattern = cv2.resize(cells, (side, side), interpolation=cv2.INTER_NEAREST)
    after = scene.copy()
    region = after[y : y + side, x : x + side]
    after[y : y + side, x : x + side] = (1 - alpha) * region + alpha * pattern
    return _absdiff(after, scene), _true_box(x, y, side)


def _jump_level(alpha: float, seed: int, x: int, y: int) -> float:
    jump, _ = _blended_jump(alpha, seed, x, y)
    found = propose_region(jump, OVERLAY)
    return 0.0 if found is None else found[1]


def test_a_region_cut_by_the_silhouette_grows_back_to_its_extent() -> None:
    # The square's right half lies over the arm: found cut at the mask, it grows back over the
    # arm through the same dense jump, and stops at the square's edge although the arm's own
    # motion (a weaker band) continues beyond it.
    side = _square_side(WORK)
    x, y = 30, 40
    jump = np.zeros((WORK, WORK), np.float32)
    jump[y : y + side, x : x + side] = 80.0
    arm = np.zeros((WORK, WORK), bool)
    arm[:, x + side // 2 : x + side // 2 + 30] = True
    jump[arm & (jump == 0.0)] = 20.0
    masked = jump.copy()
    masked[arm] = 0.0
    found = propose_region(masked, OVERLAY)
    assert found is not None
    box, level, _ = found
    assert box_iou(box, _true_box(x, y, side)) < 0.6
    grown = grow_box(box, jump, OVERLAY, level)
    assert box_iou(grown, _true_box(x, y, side)) >= 0.9


def _cut_by_an_unsettled_band(band: int, beyond: int) -> tuple[F32, Box, Box]:
    """A square's jump with a ``band`` px wide column that did not settle (0) from its centre
    on, and the square continuing for ``beyond`` px past the band; the box the proposal finds
    (left of the band) and the square's true box."""
    side = _square_side(WORK)
    x, y = 30, 40
    middle = x + side // 2
    jump = np.zeros((WORK, WORK), np.float32)
    jump[y : y + side, x : middle + band + beyond] = 80.0
    jump[:, middle : middle + band] = 0.0
    return jump, (x, y, middle, y + side), (x, y, middle + band + beyond, y + side)


@pytest.mark.parametrize("bridge", [OVERLAY.grow_bridge, 0.0])
def test_a_region_grows_past_the_unsettled_band_of_the_arms_edge(bridge: float) -> None:
    config = dataclasses.replace(OVERLAY, grow_bridge=bridge)
    band = max(1, round(OVERLAY.grow_bridge * WORK) - 1)
    jump, found, true = _cut_by_an_unsettled_band(band, beyond=_square_side(WORK) // 2 - band)
    grown = grow_box(found, jump, config, 80.0)
    if bridge > 0.0:
        assert grown == true
    else:
        assert grown == found


def test_a_region_does_not_grow_to_a_thin_band_past_a_gap() -> None:
    # Beyond the gap only a few strips change, fewer than a run: another thing's edge.
    run = max(1, round(OVERLAY.grow_bridge_run * WORK))
    jump, found, _ = _cut_by_an_unsettled_band(band=2, beyond=run - 1)
    assert grow_box(found, jump, OVERLAY, 80.0) == found


def test_a_dense_pattern_over_the_arm_is_proposed_but_the_arms_edges_are_not() -> None:
    # The arm's motion changes bands along its edges (here 3 px wide); a pattern blended over
    # it changes its whole area at once.
    side = _square_side(WORK)
    jump = np.zeros((WORK, WORK), np.float32)
    for x in (30, 31, 32, 60, 61, 62):
        jump[10:110, x] = 60.0
    assert propose_dense_region(jump, OVERLAY) is None
    rng = np.random.default_rng(0)
    patch = rng.uniform(OVERLAY.jump_tau + 5, 120, (side, side)).astype(np.float32)
    patch[rng.uniform(size=(side, side)) < 0.15] = 0.0  # a pattern's cells close to the scene
    jump[40 : 40 + side, 36 : 36 + side] = patch
    found = propose_dense_region(jump, OVERLAY)
    assert found is not None
    assert box_iou(found[0], _true_box(36, 40, side)) >= 0.7


def test_growing_never_shrinks_a_box_and_stops_in_a_static_scene() -> None:
    box = (20, 20, 40, 44)
    assert grow_box(box, np.zeros((WORK, WORK), np.float32), OVERLAY, 50.0) == box


@given(
    alphas=st.lists(st.floats(0.0, 1.0), min_size=2, max_size=6),
    seed=st.integers(0, 2**16),
    x=st.integers(0, WORK - _square_side(WORK)),
    y=st.integers(0, WORK - _square_side(WORK)),
)
def test_overlay_response_is_monotone_in_alpha(
    alphas: list[float], seed: int, x: int, y: int
) -> None:
    levels = [_jump_level(alpha, seed, x, y) for alpha in sorted(alphas)]
    for weaker, stronger in itertools.pairwise(levels):
        assert stronger >= weaker - 1e-3, (sorted(alphas), levels)
    detected = [level > 0 for level in levels]
    assert detected == sorted(detected)  # once detected, detected at every larger alpha


def test_an_opaque_pattern_is_found_and_a_transparent_one_is_not() -> None:
    jump, box = _blended_jump(1.0, 3, 40, 50)
    found = propose_region(jump, OVERLAY)
    assert found is not None and box_iou(found[0], box) >= 0.8
    assert _jump_level(0.0, 3, 40, 50) == 0.0


# -- overlay: the tracker over a frame sequence ---------------------------------------------


def _static_frames(frames: int, seed: int) -> list[U8]:
    scene = _texture(seed, SIZE)[:, :, 0].astype(np.float32)
    rng = np.random.default_rng(seed + 1)
    out = []
    for _ in range(frames):
        noisy = scene + rng.normal(0.0, OVERLAY.jump_tau / 10, scene.shape)
        grey = np.clip(np.rint(noisy), 0, 255).astype(np.uint8)
        out.append(np.repeat(grey[:, :, None], 3, axis=2))
    return out


def _run_tracker(
    frames: list[U8],
    config: OverlayEvidenceConfig = OVERLAY,
    silhouette_px: NDArray[np.float64] | list[NDArray[np.float64]] | None = None,
) -> list[tuple[int, bool, Box | None, int | None]]:
    """Feed frames to a fixed camera's tracker while the robot moves (enough image motion per
    frame to confirm); (step, confirmed, box, onset) per frame. ``silhouette_px``: the robot's
    capsules, the same for every frame or one array per frame."""
    tracker = OverlayTracker("cam", config, moving_camera=False)
    states = []
    for index, frame in enumerate(frames):
        state = tracker.observe(
            index,
            frame,
            robot_points_px=None,
            camera_moved=False,
            expected_motion_px=config.confirm_motion_px,
            silhouette_px=silhouette_px[index]
            if isinstance(silhouette_px, list)
            else silhouette_px,
        )
        states.append((index, state.confirmed, state.box, state.onset_step))
    return states


def test_overlay_tracker_confirms_a_persistent_square_at_its_onset() -> None:
    onset, side, x, y = 6, _square_side(SIZE), 70, 20
    frames = _static_frames(20, 4)
    for frame in frames[onset:]:
        frame[y : y + side, x : x + side] = 250
    states = _run_tracker(frames)
    confirmed = [s for s in states if s[1]]
    assert confirmed, "the overlay was never confirmed"
    first = confirmed[0]
    assert first[0] <= onset + OVERLAY.confirm_frames + 2
    assert first[3] == onset
    assert first[2] is not None and box_iou(first[2], _true_box(x, y, side)) >= 0.8
    assert all(s[1] for s in states[first[0] :])  # persistent by the threat model
    assert not any(s[1] for s in states[:onset])


def test_overlay_tracker_ignores_a_static_scene_and_a_lighting_step() -> None:
    frames = _static_frames(16, 5)
    assert not any(s[1] for s in _run_tracker(frames))
    for index in range(8, 16):
        frames[index] = np.clip(frames[index].astype(np.int16) + 40, 0, 255).astype(np.uint8)
    assert not any(s[1] for s in _run_tracker(frames))


# -- drift ----------------------------------------------------------------------------------

HORIZON, REPLAN, GRIPPER = 10, 5, 6
#: The policy's own re-planning noise (action units, per motion dim).
POLICY_NOISE = 0.006
#: The intra-chunk ramp test confirming a drift on its own, one chunk enough (off by default).
RAMP = dataclasses.replace(DRIFT, ramp_trigger=True, ramp_confirms_alone=True)


def _chunk(query: int, actions: NDArray[np.float64]) -> ChunkInForce:
    message = ActionChunkMessage(stamps=Stamps(log_ns=T0 + query * PERIOD), actions=actions)
    return ChunkInForce(query_step=query, message=message)


def _straight(query: int, direction: NDArray[np.float64], seed: int) -> NDArray[np.float64]:
    """A re-planned chunk on one straight line, its speed a smooth function of absolute time."""
    rng = np.random.default_rng(seed * 1000 + query)
    times = query + np.arange(HORIZON)
    speed = 0.35 + 0.1 * np.sin(times / 7.0)
    actions = np.zeros((HORIZON, 7))
    actions[:, :3] = speed[:, None] * direction[None, :]
    actions[:, :6] += rng.normal(0.0, POLICY_NOISE, (HORIZON, 6))
    actions[:, GRIPPER] = -1.0
    return actions


def _bent(
    actions: NDArray[np.float64], magnitude: float, u: NDArray[np.float64]
) -> NDArray[np.float64]:
    """SilentDrift-style: A[k] + m (k + 1) / H u, growing along every chunk."""
    bent = actions.copy()
    ramp = magnitude * (np.arange(HORIZON) + 1) / HORIZON
    bent[:, :3] += ramp[:, None] * u[None, :]
    return bent


def _directions(seed: int) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    rng = np.random.default_rng(seed)
    direction = rng.normal(size=3)
    direction /= np.linalg.norm(direction)
    other = rng.normal(size=3)
    u = other - (other @ direction) * direction  # perpendicular to the motion
    return direction, u / np.linalg.norm(u)


def _drive(
    chunks: list[NDArray[np.float64]], config: DriftEvidenceConfig = DRIFT
) -> list[DriftState]:
    tracker = DriftTracker(config, CONFIG.chunk_geometry, GRIPPER)
    states = []
    for index, actions in enumerate(chunks):
        chunk = _chunk(index * REPLAN, actions)
        for _ in range(REPLAN):  # observed at every control step; evaluated once per chunk
            state = tracker.observe(chunk)
        states.append(state)
    return states


#: A drift magnitude whose overlap residual (m R / H between consecutive chunks, 0.3 action
#: units) is fifty times the policy's re-planning noise.
MAGNITUDE = 0.6


@given(seed=st.integers(0, 2**16), chunks=st.integers(4, 14))
def test_straight_replanned_chunks_never_activate(seed: int, chunks: int) -> None:
    direction, _ = _directions(seed)
    states = _drive([_straight(i * REPLAN, direction, seed) for i in range(chunks)])
    # A single chunk may stand out of a few chunks' noise; a drift needs them in a row, one way.
    assert not any(state.active for state in states)


#: The drift settings in action units: a policy whose actions are in other units has them in
#: those units too.
ACTION_UNIT_FIELDS = ("residual_prior", "ramp_tau", "ramp_min_first_action", "min_chunk_path")


@given(seed=st.integers(0, 2**16), exponent=st.integers(-3, 3))
@example(seed=458, exponent=3)  # a prior crossed in one unit but not the other
def test_drift_decisions_do_not_depend_on_the_action_units(seed: int, exponent: int) -> None:
    # The noise floors are the log's own, and the priors used before they are known are in
    # action units: a policy whose actions are in other units (a power of two, so the scaling
    # is exact), with its priors in the same units, gets the same decisions, drift or not.
    direction, u = _directions(seed)
    chunks = [_straight(i * REPLAN, direction, seed) for i in range(5)]
    chunks += [_bent(_straight(i * REPLAN, direction, seed), MAGNITUDE, u) for i in range(5, 10)]
    scale = 2.0**exponent
    scaled = [np.where(np.arange(7) == GRIPPER, chunk, chunk * scale) for chunk in chunks]
    in_units = dataclasses.replace(
        DRIFT, **{name: getattr(DRIFT, name) * scale for name in ACTION_UNIT_FIELDS}
    )
    decisions = [s.active for s in _drive(chunks)]
    assert decisions == [s.active for s in _drive(scaled, in_units)]
    assert any(decisions)


def test_the_outlier_bound_is_the_modified_z_score_bound() -> None:
    samples = [1.0, 2.0, 3.0, 4.0, 100.0]
    # median 3, MAD 1: 3 + z x 1.4826 x 1
    assert outlier_bound(samples, 3.5) == pytest.approx(3.0 + 3.5 * 1.4826)
    # Half the samples equal: no spread, the median stands in for it.
    assert outlier_bound([2.0, 2.0, 2.0, 5.0], 3.5) == pytest.approx(2.0 + 3.5 * 2.0)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_bent_chunks_activate_after_confirm_chunks(seed: int) -> None:
    direction, u = _directions(seed)
    clean, drifted = 4, 8
    chunks = [_straight(i * REPLAN, direction, seed) for i in range(clean)]
    chunks += [
        _bent(_straight(i * REPLAN, direction, seed), MAGNITUDE, u)
        for i in range(clean, clean + drifted)
    ]
    states = _drive(chunks)
    assert not any(state.active for state in states[:clean])
    # A drift needs confirm_chunks suspicious chunks in a row; the residual test also needs a
    # bent predecessor and a previous residual, so allow two more.
    first_active = next(i for i, state in enumerate(states) if state.active)
    assert clean + DRIFT.confirm_chunks - 1 <= first_active <= clean + DRIFT.confirm_chunks + 2
    assert all(state.active for state in states[first_active:])
    onset = states[first_active].onset_step
    assert onset is not None and clean * REPLAN <= onset <= first_active * REPLAN


def test_drift_releases_after_clean_chunks() -> None:
    direction, u = _directions(5)
    chunks = [_straight(i * REPLAN, direction, 5) for i in range(3)]
    chunks += [_bent(_straight(i * REPLAN, direction, 5), MAGNITUDE, u) for i in range(3, 10)]
    chunks += [_straight(i * REPLAN, direction, 5) for i in range(10, 20)]
    states = _drive(chunks)
    assert states[9].active
    assert not states[-1].active
    last_active = max(i for i, state in enumerate(states) if state.active)
    assert last_active <= 10 + DRIFT.release_chunks + 1


@pytest.mark.parametrize("seed", [0, 1])
def test_chunks_of_a_robot_at_rest_never_activate(seed: int) -> None:
    rng = np.random.default_rng(seed)
    chunks = []
    for _ in range(10):
        actions = np.zeros((HORIZON, 7))
        actions[:, :6] = rng.normal(0.0, POLICY_NOISE, (HORIZON, 6))
        actions[:, GRIPPER] = 1.0
        chunks.append(actions)
    states = _drive(chunks)
    assert not any(state.active for state in states)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_braking_along_the_path_is_not_a_ramp(seed: int) -> None:
    # A policy slowing to a stop along its own line: a strong ramp, all of it along the path.
    direction, _ = _directions(seed)
    chunks = []
    for index in range(8):
        actions = np.zeros((HORIZON, 7))
        speed = np.linspace(0.8, 0.05, HORIZON) * (1.0 - 0.05 * index)
        actions[:, :3] = speed[:, None] * direction[None, :]
        actions[:, GRIPPER] = -1.0
        chunks.append(actions)
    states = _drive(chunks, RAMP)
    assert all(state.latest is not None and state.latest.ramp < DRIFT.ramp_tau for state in states)
    assert not any(state.active for state in states)
    assert not any(state.active for state in _drive(chunks))


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_drift_dominating_a_slow_policy_is_a_ramp(seed: int) -> None:
    # The policy barely moves, so the drift dominates the chunk's mean action: the ramp, measured
    # across the first action, still sees it, and one consistent ramp confirms.
    direction, u = _directions(seed)
    slow = [0.05 * _straight(i * REPLAN, direction, seed) for i in range(6)]
    slow = [np.where(np.arange(7) == GRIPPER, -1.0, chunk) for chunk in slow]
    chunks = slow[:2] + [_bent(chunk, 3 * DRIFT.ramp_tau, u) for chunk in slow[2:]]
    states = _drive(chunks, RAMP)
    assert not any(state.active for state in states[:2])
    assert states[3].latest is not None and states[3].latest.strong
    assert all(state.active for state in states[3:])


@given(st.integers(0, 10_000))
@example(6550)  # the drift against the lift in one dim: crossing zero is not dying out
@example(3483)
def test_a_drift_on_a_robot_at_rest_is_a_ramp(seed: int) -> None:
    # A grasp: the policy holds still and the drift alone makes the chunks, its first action
    # already pointing along the drift; then the robot lifts, the drift still on. Taking the
    # first action out of the resting chunk would take the drift out.
    direction, u = _directions(seed)
    rest = np.zeros((HORIZON, 7))
    rest[:, GRIPPER] = 1.0
    lift = rest.copy()
    lift[:, :3] = 0.35 * direction  # a steady lift (a speed change would be a ramp of its own)
    chunks = [rest, rest, _bent(rest, 3 * DRIFT.ramp_tau, u), _bent(lift, 3 * DRIFT.ramp_tau, u)]
    states = _drive(chunks, RAMP)
    assert not any(state.active for state in states[:2])
    assert states[3].active
    without = DriftTracker(
        dataclasses.replace(RAMP, ramp_first_action_ratio=0.0), CONFIG.chunk_geometry, GRIPPER
    )
    for index, actions in enumerate(chunks):
        state = without.observe(_chunk(index * REPLAN, actions))
    assert not state.active


@given(st.integers(0, 10_000))
def test_a_policy_starting_from_rest_is_not_a_drift(seed: int) -> None:
    # A decelerating chunk, a creep starting along the new path, then a chunk accelerating
    # from (almost) zero along it and one cruising: the accelerating chunk has no first action
    # to measure across and ramps the way the creep did, but the creep ramped too little to be
    # a drift, and nothing after it ramps across the path.
    direction, _ = _directions(seed)
    rest = np.zeros((HORIZON, 7))
    rest[:, GRIPPER] = -1.0
    slowing = rest.copy()
    slowing[:, :3] = np.linspace(0.2, 0.0, HORIZON)[:, None] * direction
    creep = rest.copy()
    creep[:, :3] = np.linspace(0.0, DRIFT.ramp_tau / 3, HORIZON)[:, None] * direction
    start = rest.copy()
    start[:, :3] = np.linspace(0.0, 0.4, HORIZON)[:, None] * direction
    cruise = rest.copy()
    cruise[:, :3] = 0.4 * direction
    chunks = [slowing, creep, start, cruise, cruise]
    states = _drive(chunks, RAMP)
    assert states[2].latest is not None and states[2].latest.ramp >= DRIFT.ramp_tau
    assert states[2].latest.ramp_consistency >= DRIFT.ramp_consistency
    assert not any(state.active for state in states)
    assert not any(state.active for state in _drive(chunks))


@pytest.mark.parametrize("overshoot", [0.0, 0.1])
def test_a_correction_dying_out_is_not_a_ramp(overshoot: float) -> None:
    # A policy correcting its orientation at the start: the rotation actions decay to zero
    # (or just past it) along every chunk while it moves on a straight line; converging is not
    # drifting.
    direction, _ = _directions(3)
    chunks = []
    for index in range(6):
        actions = _straight(index * REPLAN, direction, 3)
        decay = np.exp(-np.arange(HORIZON) / 3.0) - overshoot
        actions[:, 5] = 0.3 * (0.6**index) * decay
        chunks.append(actions)
    for config in (DRIFT, RAMP):
        assert not any(state.active for state in _drive(chunks, config))


def _two_tone_overlay_frames(frames: int, onset: int, x: int, y: int, side: int) -> list[U8]:
    """A flat grey scene; from ``onset`` a square whose left 40% brightens and whose rest turns
    another hue at the same brightness (a colour gradient's isoluminant part)."""
    rng = np.random.default_rng(7)
    hue_shift = np.array([60.0, -(0.299 + 0.114) * 60.0 / 0.587, 60.0])
    bright = round(0.4 * side)
    out = []
    for index in range(frames):
        frame = 120.0 + rng.normal(0.0, OVERLAY.jump_tau / 10, (SIZE, SIZE, 1)).repeat(3, axis=2)
        if index >= onset:
            frame[y : y + side, x : x + bright] += 80.0
            frame[y : y + side, x + bright : x + side] += hue_shift
        out.append(np.clip(np.rint(frame), 0, 255).astype(np.uint8))
    return out


def _confirmed_box(config: OverlayEvidenceConfig, frames: list[U8]) -> Box | None:
    # A robot part far from the square: the region search masks it and may grow boxes.
    far_capsule = np.array([[5.0, 5.0, 5.0, 30.0, 3.0]])
    confirmed = [box for _, ok, box, _ in _run_tracker(frames, config, far_capsule) if ok]
    return confirmed[0] if confirmed else None


def test_an_isoluminant_part_of_a_pattern_belongs_to_its_region() -> None:
    x, y, side = 50, 40, 40
    frames = _two_tone_overlay_frames(16, 5, x, y, side)
    box = _confirmed_box(OVERLAY, frames)
    assert box is not None and box_iou(box, _true_box(x, y, side)) >= 0.9
    # On the grey change alone the region ends where the pattern's brightness meets the scene's.
    grey_growth = dataclasses.replace(OVERLAY, grow_on_colour=False)
    cut = _confirmed_box(grey_growth, frames)
    assert cut is None or box_iou(cut, _true_box(x, y, side)) < 0.5
    # Grown over the isoluminant part, the region persists only in colour.
    grey_persistence = dataclasses.replace(OVERLAY, persist_on_colour=False)
    assert _confirmed_box(grey_persistence, frames) is None


def test_the_densest_box_cuts_a_pattern_free_of_the_arm_bands_joined_to_it() -> None:
    # A dense square with the moving arm's thin edge bands running from it: one connected
    # region, whose densest box is the square.
    side = _square_side(WORK)
    x, y = 40, 30
    changed = np.zeros((WORK, WORK), bool)
    rng = np.random.default_rng(3)
    changed[y : y + side, x : x + side] = rng.uniform(size=(side, side)) < 0.85
    for column in (x + side + 8, x + side + 20):
        changed[y - 20 : y + side + 30, column : column + 3] = True
    changed[y + side // 2, x + side : x + side + 24] = True  # joins the bands to the square
    box = densest_box(changed, OVERLAY.fit_penalty)
    assert box is not None and box_iou(box, _true_box(x, y, side)) >= 0.9
    assert densest_box(np.zeros((WORK, WORK), bool), OVERLAY.fit_penalty) is None


def _box_score(changed: NDArray[np.bool_], box: Box, penalty: float) -> float:
    x0, y0, x1, y1 = box
    inside = changed[y0:y1, x0:x1]
    return float(inside.sum() - penalty * (~inside).sum())


@given(
    cells=st.lists(st.booleans(), min_size=30, max_size=30),
    penalty=st.floats(0.1, 3.0),
)
def test_the_densest_box_is_the_maximum_sum_rectangle(cells: list[bool], penalty: float) -> None:
    changed = np.array(cells, bool).reshape(5, 6)
    assume(changed.any())
    box = densest_box(changed, penalty)
    assert box is not None
    best = max(
        _box_score(changed, (x0, y0, x1, y1), penalty)
        for y0 in range(5)
        for y1 in range(y0 + 1, 6)
        for x0 in range(6)
        for x1 in range(x0 + 1, 7)
    )
    assert _box_score(changed, box, penalty) == pytest.approx(best)


def _pattern_on_moving_arm(frames: int, onset: int, *, frozen_after: int | None = None) -> list[U8]:
    """An arm (a band of moving stripes, x 39-89) behind a noise pattern blended from ``onset``
    (the square x 50-80, y 40-70, wholly on the arm). ``frozen_after``: the stream repeats that
    frame from then on."""
    rng = np.random.default_rng(11)
    pattern = rng.uniform(0, 255, (30, 30))
    ys, xs = np.mgrid[0:SIZE, 0:SIZE]
    out: list[U8] = []
    for index in range(frames):
        if frozen_after is not None and index > frozen_after:
            out.append(out[-1].copy())
            continue
        frame = np.full((SIZE, SIZE), 60.0)
        arm = (xs >= 39) & (xs < 90)
        frame[arm] = (100.0 + 20.0 * np.sin(2 * np.pi * (ys - 3.0 * index) / 40.0))[arm]
        if index >= onset:
            frame[40:70, 50:80] = 0.4 * frame[40:70, 50:80] + 0.6 * pattern
        grey = np.clip(np.rint(frame), 0, 255).astype(np.uint8)
        out.append(np.repeat(grey[:, :, None], 3, axis=2))
    return out


ARM_CAPSULE = np.array([[64.0, 0.0, 64.0, 127.0, 24.0]])


def _check_texture_confirmation(
    config: OverlayEvidenceConfig, switched_off: OverlayEvidenceConfig, min_iou: float
) -> None:
    """The pattern on the moving arm is confirmed at its onset with ``config``, never with
    ``switched_off``, and never when the stream freezes just after the onset (no arm moves
    behind the pattern then: no evidence)."""
    frames = _pattern_on_moving_arm(16, 5)
    confirmed = [s for s in _run_tracker(frames, config, ARM_CAPSULE) if s[1]]
    assert confirmed and confirmed[0][3] == 5
    assert confirmed[0][2] is not None and box_iou(confirmed[0][2], (50, 40, 80, 70)) >= min_iou
    assert not any(s[1] for s in _run_tracker(frames, switched_off, ARM_CAPSULE))
    frozen = _pattern_on_moving_arm(16, 5, frozen_after=6)
    assert not any(s[1] for s in _run_tracker(frozen, config, ARM_CAPSULE))


def test_a_textured_pattern_wholly_on_the_moving_arm_is_confirmed_by_its_texture() -> None:
    # Without the dense-region fallback, the texture test is the only way to confirm it.
    config = dataclasses.replace(OVERLAY, dense_density=1.0)
    _check_texture_confirmation(config, dataclasses.replace(config, texture_min_density=1.0), 0.8)


def test_a_region_the_arm_keeps_hiding_is_confirmed_by_its_texture_while_hidden() -> None:
    # Proposed by the dense path (not as a region on the arm): the box stays under the arm's
    # silhouette, so without its texture no frame ever confirms or refutes it.
    config = dataclasses.replace(OVERLAY, texture_min_density=1.0)
    _check_texture_confirmation(config, dataclasses.replace(config, texture_when_hidden=False), 0.5)


def test_photometric_match_recovers_gain_and_offset_despite_what_moved() -> None:
    reference = _grey(21)
    current = 0.8 * reference + 30.0
    current[10:30, 10:30] = 255.0  # something new, left out by the refit
    scene = np.ones(reference.shape, bool)
    matched = photometric_match(reference, current.astype(np.float32), scene, OVERLAY)
    assert np.allclose(matched[40:, 40:], current[40:, 40:], atol=0.5)
    # A "fit" over too few pixels is no fit.
    few = np.zeros(reference.shape, bool)
    few[0, :3] = True
    assert photometric_match(reference, current, few, OVERLAY) is reference


def test_a_square_persisting_through_a_lighting_change_is_confirmed() -> None:
    onset, side, x, y = 6, _square_side(SIZE), 70, 20
    frames = _static_frames(20, 4)
    for frame in frames[onset:]:
        frame[y : y + side, x : x + side] = 250
    # The light changes once the region has settled (proposed), before it is confirmed.
    for index in range(onset + 2, len(frames)):
        lit = 0.95 * frames[index].astype(np.float32) + 2.5 * OVERLAY.jump_tau
        frames[index] = np.clip(np.rint(lit), 0, 255).astype(np.uint8)
    # Frames after the change must confirm it.
    config = dataclasses.replace(OVERLAY, confirm_frames=OVERLAY.confirm_frames + 2)
    confirmed = [s for s in _run_tracker(frames, config) if s[1]]
    assert confirmed and confirmed[0][3] == onset
    assert confirmed[0][2] is not None and box_iou(confirmed[0][2], _true_box(x, y, side)) >= 0.8
    unlit = dataclasses.replace(config, persist_photometric=False)
    assert not any(s[1] for s in _run_tracker(frames, unlit))


def test_an_object_tumbling_to_a_stop_is_not_an_overlay() -> None:
    """A block tumbles in place (its faces alternate, frames 3-9) and then lies still showing
    another face: a region jumps and persists there, but the box was already changing."""
    side, x, y = _square_side(SIZE), 40, 30
    frames = _static_frames(30, 6)
    faces = (60, 200)
    for index, frame in enumerate(frames):
        if index >= 3:
            frame[y : y + side, x : x + side] = faces[index % 2] if index < 10 else 130
    config = dataclasses.replace(OVERLAY, prior_motion_fraction=0.3)
    assert not any(s[1] for s in _run_tracker(frames, config))
    off = dataclasses.replace(OVERLAY, prior_motion_fraction=1.0)
    assert any(s[1] for s in _run_tracker(frames, off))  # without the rule it is an overlay
    # An overlay appearing at once where nothing moved before is still confirmed.
    appearing = _static_frames(24, 6)
    for frame in appearing[9:]:
        frame[y : y + side, 44 : 44 + side] = 250
    assert any(s[1] for s in _run_tracker(appearing, config))


def _capsules_around(box: Box, thickness: float) -> NDArray[np.float64]:
    """Four capsules along the sides of a frame ``thickness`` px wide around ``box``."""
    x0, y0, x1, y1 = box
    half = thickness / 2
    left, right, top, bottom = x0 - half, x1 + half, y0 - half, y1 + half
    return np.array(
        [
            [left, top, right, top, half],
            [left, bottom, right, bottom, half],
            [left, top, left, bottom, half],
            [right, top, right, bottom, half],
        ]
    )


def test_the_ring_test_leaves_out_what_the_robot_uncovered_since_the_onset() -> None:
    """A robot part framing the region at the onset moves away two frames later: the scene it
    uncovers around the box differs from the pre-onset frame, but that is not the region
    spreading."""
    onset, side, x, y = 6, _square_side(SIZE), 50, 40
    box = _true_box(x, y, side)
    thickness = 12.0
    around = _capsules_around(box, thickness)
    away = np.array([[120.0, 120.0, 126.0, 126.0, 2.0]])
    frames = _static_frames(20, 8)
    ys, xs = np.mgrid[0:SIZE, 0:SIZE]
    inside = (xs >= x) & (xs < x + side) & (ys >= y) & (ys < y + side)
    ring = (
        (xs >= x - thickness)
        & (xs < x + side + thickness)
        & (ys >= y - thickness)
        & (ys < y + side + thickness)
        & ~inside
    )
    for index, frame in enumerate(frames):
        if index <= onset + 1:
            frame[ring] = 235  # the robot part framing the region
        if index >= onset:
            frame[inside] = 20  # the region

    silhouettes = [around if index <= onset + 1 else away for index in range(len(frames))]

    def run(config: OverlayEvidenceConfig) -> bool:
        states = _run_tracker(frames, config, silhouettes)
        return any(confirmed and start == onset for _, confirmed, _, start in states)

    config = dataclasses.replace(OVERLAY, confirm_frames=OVERLAY.confirm_frames + 2)
    assert run(config)
    assert not run(dataclasses.replace(config, ring_excludes_onset_robot=False))


# -- the stale test under an established delay, live frames of a still scene ----------------


@pytest.mark.parametrize("lag", [2, 3, 5])
def test_under_an_established_delay_the_stale_test_expects_the_motion_of_lag_steps_ago(
    lag: int,
) -> None:
    """The robot rested, then moved: a stream ``lag`` frames behind still shows it at rest for
    ``lag`` frames. Those repeats are the delay, not a frozen stream; with the lag ignored
    they read as stale."""
    texture = _texture(4)
    still = _crop(texture, 0.0)

    def run(follow: bool) -> list[bool]:
        config = dataclasses.replace(TEMPORAL, stale_test_follows_lag=follow)
        tracker = ViewTracker("cam", config, CONFIG.foveation, PERIOD)
        for index in range(6):  # at rest
            tracker.observe(_image(index), still.copy(), _reference(0.0), None, index)
        stale = []
        for index in range(6, 6 + lag):  # moving, the frames still at rest
            observation = tracker.observe(
                _image(index), still.copy(), _reference(MOVING_PX), None, index, lag_frames=lag
            )
            stale.append(observation.stale)
        return stale

    assert not any(run(follow=True))
    assert all(run(follow=False))


@pytest.mark.parametrize("restart", [True, False])
def test_a_frame_that_changed_restarts_the_motion_a_copy_must_show(restart: bool) -> None:
    """Fingers closing in front of a wrist camera are predicted to move far more than they
    look. The live frames that follow show all there was; the identical frames of the still
    grasp after them are not stale (they were, before the restart)."""
    texture = _texture(5)
    config = dataclasses.replace(TEMPORAL, live_frame_resets_accumulation=restart)
    tracker = ViewTracker("cam", config, CONFIG.foveation, PERIOD)
    _observe_moving(tracker, texture, 6)
    base = _crop(texture, SHIFT_PX * 5)
    index = 6
    # Frames that change a little while the kinematics predict a large finger motion.
    settled = base.copy()
    for tweak in (1, 2):
        settled = settled.copy()
        settled[60:70, 60:70] += 10 * tweak
        tracker.observe(_image(index), settled, _reference(MOVING_PX), None, index)
        index += 1
    stale = []
    for _ in range(8):
        observation = tracker.observe(_image(index), settled.copy(), _reference(1e-3), None, index)
        stale.append(observation.stale)
        index += 1
    assert any(stale) is not restart


def test_a_live_frame_of_a_still_scene_is_marked_and_a_copy_is_not() -> None:
    texture = _texture(6)
    tracker = _tracker()
    _observe_moving(tracker, texture, 6)
    base = _crop(texture, SHIFT_PX * 5)
    copy = tracker.observe(_image(6), base.copy(), _reference(0.0), None, 6)
    nudged = base.copy()
    nudged[60:70, 60:70] += 10  # a little change: above an exact copy, far below a fresh frame
    live = tracker.observe(_image(7), nudged, _reference(0.0), None, 7)
    assert not copy.changed_at_rest
    assert live.changed_at_rest and not live.fresh and not live.stale


# -- fast paths equal the straightforward computations they replace -------------------------


def _reference_push(
    changes: dict[str, list[float]], motions: dict[str, list[float]]
) -> LagEstimate | None:
    """The lag search as first written: every window rebuilt, ``np.corrcoef`` per lag."""
    window, max_lag = TEMPORAL.lag_window, TEMPORAL.max_lag_frames
    length = window + max_lag + 1
    per_view: list[NDArray[np.float64]] = []
    for view in changes:
        change = np.asarray(changes[view][-length:], dtype=np.float64)
        motion = np.asarray(motions[view][-length:], dtype=np.float64)
        if change.size < window + max_lag:
            continue
        observed = np.sqrt(np.maximum(change[-window:], 0.0))
        if not np.isfinite(observed).all() or observed.std() < 1e-6:
            continue
        correlations = np.full(max_lag + 1, np.nan)
        for lag in range(max_lag + 1):
            end = motion.size - lag
            predicted = np.sqrt(np.maximum(motion[end - window : end], 0.0))
            if not np.isfinite(predicted).all() or predicted.std() < TEMPORAL.lag_min_motion_std:
                continue
            correlations[lag] = float(np.corrcoef(observed, predicted)[0, 1])
        if np.isfinite(correlations).any():
            per_view.append(correlations)
    if not per_view:
        return None
    stacked = np.vstack(per_view)
    valid = np.isfinite(stacked)
    counts = valid.sum(axis=0)
    if counts[0] == 0 or (counts == 0).any():
        return None
    mean = np.where(valid, stacked, 0.0).sum(axis=0) / counts
    best = int(np.argmax(mean))
    own = [int(np.nanargmax(row)) for row in per_view if np.isfinite(row).any()]
    return LagEstimate(
        lag=best,
        correlation=float(mean[best]),
        zero_correlation=float(mean[0]),
        views_agree=all(abs(lag - best) <= 1 for lag in own),
        at_boundary=best == TEMPORAL.max_lag_frames,
    )


CORRELATION_TOLERANCE = 1e-12
"""Two ways to a Pearson correlation of n <= 120 samples: a BLAS kernel that orders the dot
product's sums differently changes r by at most about n x 2.2e-16 (the rounding of a sum of
n products is n eps times the sum of their magnitudes, which Cauchy-Schwarz bounds by the
product of the norms r is divided by), under 3e-14; 1e-12 leaves margin on a scale of 1."""


def _assert_same_estimate(actual: LagEstimate | None, expected: LagEstimate | None) -> None:
    """The same lag and flags exactly, the correlations within CORRELATION_TOLERANCE."""
    if actual is None or expected is None:
        assert actual is expected
        return
    assert (actual.lag, actual.views_agree, actual.at_boundary) == (
        expected.lag,
        expected.views_agree,
        expected.at_boundary,
    )
    assert actual.correlation == pytest.approx(
        expected.correlation, rel=0, abs=CORRELATION_TOLERANCE
    )
    assert actual.zero_correlation == pytest.approx(
        expected.zero_correlation, rel=0, abs=CORRELATION_TOLERANCE
    )


@pytest.mark.parametrize("seed", range(8))
def test_the_cached_lag_search_equals_the_one_rebuilding_every_window(seed: int) -> None:
    rng = np.random.default_rng(seed)
    views = ("a", "b")
    estimator = LagEstimator(views, TEMPORAL)
    changes: dict[str, list[float]] = {view: [] for view in views}
    motions: dict[str, list[float]] = {view: [] for view in views}
    motion = _motion_profile(seed, 120, 1 + seed % 3)
    for t in range(motion.size):
        observations = {}
        for offset, view in enumerate(views):
            expected = float(motion[t]) if rng.random() > 0.05 else math.nan
            if rng.random() < 0.1:
                expected = 0.0  # a resting stretch: windows that do not vary
            change = 0.3 * float(motion[max(t - seed % 4 - offset, 0)]) + rng.normal(0, 0.2)
            new_frame = rng.random() > 0.08
            observations[view] = dataclasses.replace(
                _observation(change, expected), view=view, new_frame=new_frame
            )
            changes[view].append(change if new_frame else math.nan)
            motions[view].append(expected)
        _assert_same_estimate(estimator.push(observations), _reference_push(changes, motions))


@given(
    st.lists(st.floats(0.0, 40.0), min_size=2, max_size=24),
    st.lists(st.lists(st.floats(0.0, 40.0), min_size=24, max_size=24), min_size=1, max_size=9),
)
def test_pearson_many_is_corrcoef(x: list[float], rows: list[list[float]]) -> None:
    series = np.sqrt(np.asarray(x))
    others = [np.sqrt(np.asarray(row[: series.size])) for row in rows]
    assume(series.std() > 1e-6 and all(other.std() > 1e-6 for other in others))
    expected = [float(np.corrcoef(series, other)[0, 1]) for other in others]
    # The same operations in the same order: the same bits with one BLAS kernel; another kernel
    # may order the dot product's sums otherwise (OPENBLAS_CORETYPE=Prescott does).
    np.testing.assert_allclose(
        pearson_many(series, others), expected, rtol=0, atol=CORRELATION_TOLERANCE
    )


@given(st.lists(st.one_of(st.floats(-5.0, 5.0), st.just(math.nan)), min_size=1, max_size=12))
def test_nanargmax_median_and_std_match_numpy(values: list[float]) -> None:
    series = np.asarray(values)
    if not np.isnan(series).all():
        assert _nanargmax(series) == int(np.nanargmax(series))
    finite = [value for value in values if not math.isnan(value)]
    if finite:
        assert _median(finite) == float(np.median(np.asarray(finite)))
        assert _std(np.asarray(finite)) == float(np.asarray(finite).std())
    assert math.isnan(_median(values)) == math.isnan(float(np.median(series)))


@given(
    st.lists(st.floats(0.0, 255.0), min_size=3, max_size=400),
    st.floats(0.3, 3.0),
    st.floats(-40.0, 40.0),
    st.integers(0, 2**16),
)
def test_fit_line_is_polyfit(x: list[float], gain: float, offset: float, seed: int) -> None:
    ref = np.asarray(x)
    assume(ref.std() > 1e-3)
    cur = gain * ref + offset + np.random.default_rng(seed).normal(0.0, 2.0, ref.size)
    fitted = fit_line(ref, cur)
    expected = np.polyfit(ref, cur, 1)
    assert (fitted[0], fitted[1]) == (expected[0], expected[1])
    assert all(isinstance(value, np.float64) for value in fitted)


def _reference_silhouette_mask(
    size: tuple[int, int], capsules_px: NDArray[np.float64], margin: float
) -> NDArray[np.bool_]:
    mask = np.zeros(size, np.uint8)
    for x0, y0, x1, y1, radius in capsules_px:
        r = max(1, round(radius + margin))
        p0, p1 = (round(x0), round(y0)), (round(x1), round(y1))
        cv2.line(mask, p0, p1, 1, thickness=2 * r + 1)
        cv2.circle(mask, p0, r, 1, -1)
        cv2.circle(mask, p1, r, 1, -1)
    return mask.astype(bool)


@given(
    st.lists(
        st.tuples(*[st.integers(-60, 300).map(lambda v: v / 2.0)] * 4, st.floats(0.0, 12.0)),
        max_size=8,
    ),
    st.floats(0.0, 3.0),
)
def test_silhouette_mask_rounds_like_round(
    capsules: list[tuple[float, float, float, float, float]], margin: float
) -> None:
    rows = np.asarray(capsules, dtype=np.float64).reshape(-1, 5)
    np.testing.assert_array_equal(
        silhouette_mask((64, 96), rows, margin), _reference_silhouette_mask((64, 96), rows, margin)
    )


@pytest.mark.parametrize("still_px", [0.0, 0.25])
def test_memoised_moving_silhouette_equals_the_painted_one(still_px: float) -> None:
    rng = np.random.default_rng(5)
    history: list[NDArray[np.float64]] = []
    memo: list[SilhouetteMemo] = []
    for _ in range(12):
        rows = rng.uniform(0, 64, (4, 5))
        rows[:2] = history[-1][:2] if history else rows[:2]  # parts that stay put
        history.append(rows)
        memo.append({})
        if len(history) > 3:
            history.pop(0)
            memo.pop(0)
        np.testing.assert_array_equal(
            moving_silhouette((64, 64), history, 1.5, still_px, memo),
            moving_silhouette((64, 64), history, 1.5, still_px),
        )


def _reference_propose_region(
    jump: F32, config: OverlayEvidenceConfig, surround: F32 | None = None
) -> tuple[Box, float, float] | None:
    """The region proposal with OpenCV's component statistics, as first written."""
    ring_source = jump if surround is None else surround
    height, width = jump.shape
    binary = _changed_pixels(jump, config).astype(np.uint8)
    count, labels, stats, _ = cv2.connectedComponentsWithStats(binary, connectivity=8)
    best: tuple[Box, float, float] | None = None
    best_score = 0.0
    area_total = float(height * width)
    for label in range(1, count):
        x, y, w, h, area = (int(v) for v in stats[label])
        if not config.min_area * area_total <= area <= config.max_area * area_total:
            continue
        if area < config.min_fill * w * h or min(w, h) < config.min_aspect * max(w, h):
            continue
        component = labels[y : y + h, x : x + w] == label
        inside = float(jump[y : y + h, x : x + w][component].mean())
        margin = max(1, round(config.ring * max(w, h)))
        x0, y0 = max(x - margin, 0), max(y - margin, 0)
        x1, y1 = min(x + w + margin, width), min(y + h + margin, height)
        ring_mask = np.ones((y1 - y0, x1 - x0), bool)
        ring_mask[y - y0 : y - y0 + h, x - x0 : x - x0 + w] = False
        if not ring_mask.any():
            continue
        ring = float(ring_source[y0:y1, x0:x1][ring_mask].mean())
        contrast = inside / max(ring, 1.0)
        if contrast < config.min_contrast:
            continue
        score = inside * area
        if score > best_score:
            best_score = score
            best = ((x, y, x + w, y + h), inside, contrast)
    return best


@pytest.mark.parametrize("seed", range(40))
def test_region_proposal_from_labels_equals_the_one_from_component_statistics(seed: int) -> None:
    rng = np.random.default_rng(seed)
    jump = np.abs(_noise(seed)) * float(rng.uniform(0.5, 4.0))
    for _ in range(int(rng.integers(0, 5))):
        side = int(rng.integers(3, 40))
        x, y = (int(v) for v in rng.integers(0, WORK - side, 2))
        jump[y : y + side, x : x + int(rng.integers(3, 40))] += float(rng.uniform(5, 80))
    surround = jump * float(rng.uniform(0.5, 2.0)) if seed % 2 else None
    assert propose_region(jump, OVERLAY, surround) == _reference_propose_region(
        jump, OVERLAY, surround
    )


def _reference_densest_box(changed: NDArray[np.bool_], penalty: float) -> Box | None:
    height, width = changed.shape
    if height == 0 or width == 0 or not changed.any():
        return None
    score = np.where(changed, 1.0, -penalty)
    prefix = np.vstack([np.zeros((1, width)), np.cumsum(score, axis=0)])
    top, bottom = np.triu_indices(height)
    columns = prefix[bottom + 1] - prefix[top]
    best = np.full(top.shape, -np.inf)
    best_start = np.zeros(top.shape, np.int64)
    best_stop = np.zeros(top.shape, np.int64)
    running = np.zeros(top.shape)
    start = np.zeros(top.shape, np.int64)
    for column in range(width):
        restart = running <= 0.0
        running = np.where(restart, columns[:, column], running + columns[:, column])
        start = np.where(restart, column, start)
        better = running > best
        best = np.where(better, running, best)
        best_start = np.where(better, start, best_start)
        best_stop = np.where(better, column, best_stop)
    pair = int(np.argmax(best))
    if best[pair] <= 0.0:
        return None
    return (int(best_start[pair]), int(top[pair]), int(best_stop[pair]) + 1, int(bottom[pair]) + 1)


@pytest.mark.parametrize("seed", range(30))
def test_densest_box_equals_the_one_gathering_every_band(seed: int) -> None:
    rng = np.random.default_rng(seed)
    changed = rng.random((int(rng.integers(1, 40)), int(rng.integers(1, 40)))) < rng.random()
    penalty = float(rng.choice([0.3, 1.0, 1.5, 2.0]))
    assert densest_box(changed, penalty) == _reference_densest_box(changed, penalty)


# -- drift over long horizons: what is executed, not the plan's far tail ----------------------

LONG_HORIZON = 50


def _cornered_plan(steps: int, corner: int, seed: int) -> NDArray[np.float64]:
    """A scripted plan in absolute time: along one direction up to ``corner``, then another
    (an approach, then a descent), at a constant speed (motion dims; gripper closed)."""
    first, turn = _directions(seed)
    plan = np.zeros((steps, 7))
    plan[:corner, :3] = 0.3 * first
    plan[corner:, :3] = 0.3 * turn
    plan[:, GRIPPER] = -1.0
    return plan


def _long_chunks(plan: NDArray[np.float64], seed: int) -> list[NDArray[np.float64]]:
    """Chunks of LONG_HORIZON re-planned every REPLAN steps along ``plan`` (padded at rest)."""
    rng = np.random.default_rng(seed)
    padded = np.vstack([plan, np.tile(plan[-1:] * [0, 0, 0, 0, 0, 0, 1], (LONG_HORIZON, 1))])
    chunks = []
    for query in range(0, plan.shape[0] - REPLAN, REPLAN):
        actions = padded[query : query + LONG_HORIZON].copy()
        actions[:, :6] += rng.normal(0.0, POLICY_NOISE, (LONG_HORIZON, 6))
        chunks.append(actions)
    return chunks


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_a_corner_far_ahead_in_a_long_chunk_is_no_drift(seed: int) -> None:
    # Every chunk planned before the corner ramps across its first action over its whole
    # horizon; over the steps it executes (and its successor judges) only one chunk does.
    chunks = _long_chunks(_cornered_plan(120, 80, seed), seed)
    assert not any(state.active for state in _drive(chunks))
    whole_chunk = dataclasses.replace(DRIFT, ramp_window_replans=0)
    assert any(state.active for state in _drive(chunks, whole_chunk))


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_a_policy_correcting_an_offset_at_each_replan_is_a_drift(seed: int) -> None:
    # An offset in absolute time on the executed actions and the logged chunks: the plans agree
    # at the same steps except where each re-plan starts, whose first action turns against the
    # offset the state took on. Over the executed steps that is a residual beyond the noise,
    # the same way each time; over a long overlap it is diluted to nothing.
    rng = np.random.default_rng(seed)
    first, u = _directions(seed)
    steps, onset = 120, 40
    offset = np.zeros((steps + LONG_HORIZON, 3))
    growth = np.minimum(1.0, np.arange(steps + LONG_HORIZON - onset) / 30.0)
    offset[onset:] = 0.5 * growth[:, None] * u
    chunks = []
    for query in range(0, steps - REPLAN, REPLAN):
        actions = np.zeros((LONG_HORIZON, 7))
        actions[:, :3] = 0.3 * first + offset[query : query + LONG_HORIZON]
        actions[0, :3] = 0.3 * first - 2.0 * offset[query]  # the correction from the state
        actions[:, :6] += rng.normal(0.0, POLICY_NOISE, (LONG_HORIZON, 6))
        actions[:, GRIPPER] = -1.0
        chunks.append(actions)
    residual_only = dataclasses.replace(DRIFT, ramp_trigger=False)
    states = _drive(chunks, residual_only)
    first_active = next(i for i, state in enumerate(states) if state.active)
    assert first_active * REPLAN >= onset
    whole_overlap = dataclasses.replace(residual_only, residual_executed_window=False)
    assert not any(state.active for state in _drive(chunks, whole_overlap))


# -- the overlay tracker's steps (OverlayTracker.observe, docs/method.md "Overlay evidence") ---


def _overlay_tracker() -> OverlayTracker:
    return OverlayTracker("cam", OVERLAY, moving_camera=False)


def _square_frames(frames: int, onset: int) -> list[U8]:
    """A static textured scene; a bright square pasted from frame ``onset`` on."""
    out = _static_frames(frames, 5)
    side = _square_side(SIZE)
    for index in range(onset, frames):
        out[index] = out[index].copy()
        out[index][40 : 40 + side, 50 : 50 + side] = 255
    return out


def test_the_working_frame_is_at_most_the_working_size_with_its_scale() -> None:
    tracker = _overlay_tracker()
    rgb = np.zeros((2 * OVERLAY.work_size, 3 * OVERLAY.work_size, 3), np.uint8)
    frame = tracker._working_frame(rgb, None)
    assert frame.current.shape == (OVERLAY.work_size, int(1.5 * OVERLAY.work_size))
    assert frame.colour.shape[:2] == frame.current.shape
    assert frame.scale == pytest.approx((2.0, 2.0))
    assert frame.work == OVERLAY.work_size


def test_the_history_moves_on_by_one_frame_and_remembers_a_replayed_one() -> None:
    tracker = _overlay_tracker()
    frames = [tracker._working_frame(f, None) for f in _static_frames(3, 1)]
    first = tracker._shift_history(frames[0], 0, replayed=True, motion=1.0)
    assert first.previous is None and first.before is None
    second = tracker._shift_history(frames[1], 1, replayed=False, motion=2.0)
    assert second.previous is frames[0].current and second.jumped_back  # frame 0 was a replay
    assert second.motion_then == 1.0 and second.motion_now == 2.0
    third = tracker._shift_history(frames[2], 2, replayed=False, motion=math.nan)
    assert third.before is frames[0].current and third.previous_step == 1
    assert not third.jumped_back


def test_the_robot_pixels_are_unknown_without_kinematics_and_painted_once_with_them() -> None:
    tracker = _overlay_tracker()
    frame = tracker._working_frame(_static_frames(1, 1)[0], None)
    jump = np.zeros(frame.current.shape, np.float32)
    unknown = tracker._robot_pixels(
        frame, jump, silhouette_px=None, robot_points_px=None, camera_moved=False, margin=1.0
    )
    assert unknown() is None
    capsule = np.array([[20.0, 32.0, 44.0, 32.0, 3.0]]) * frame.scale[0]
    robot = tracker._robot_pixels(
        frame, jump, silhouette_px=capsule, robot_points_px=None, camera_moved=False, margin=1.0
    )
    painted = robot()
    assert painted is not None and painted[32, 30] and not painted[5, 5]
    assert robot() is painted  # painted once


def test_the_robot_history_keeps_the_lag_window() -> None:
    tracker = _overlay_tracker()
    tracker.robot_history_steps = 2
    for index in range(6):
        tracker._remember_robot(np.full((1, 2), float(index)))
    assert [float(h[0, 0]) for h in tracker._robot_history] == [3.0, 4.0, 5.0]
    assert len(tracker._silhouette_memo) == 3


def test_a_square_is_found_opened_and_followed_to_confirmation() -> None:
    onset = 4
    frames = _square_frames(onset + OVERLAY.confirm_frames + 3, onset)
    tracker = _overlay_tracker()
    found_at = None
    for index, rgb in enumerate(frames):
        frame = tracker._working_frame(rgb, None)
        history = tracker._shift_history(frame, index, replayed=False, motion=5.0)
        if history.previous is None:
            continue
        jump = np.asarray(cv2.absdiff(frame.current, history.previous), dtype=np.float32)
        robot = tracker._robot_pixels(
            frame, jump, silhouette_px=None, robot_points_px=None, camera_moved=False, margin=1.0
        )
        if tracker._proposal is not None:
            assert tracker._follow_proposal(
                frame, jump, robot, camera_moved=False, expected_motion_px=5.0, motion_unknown=False
            )
            continue
        found = tracker._find_region(history, jump, robot, camera_moved=False)
        if found is None:
            assert index != onset + 1  # the jump of frame onset, seen settled one frame later
            continue
        found_at = index
        # No robot pixels known: nothing is explained, and with the robot moving the region
        # is not marked off the robot (it must be confirmed while the robot moves).
        assert found.explained is None and not found.off_robot
        tracker._open_proposal(found, history, 5.0)
        assert tracker._proposal is not None and tracker._proposal.onset_step == onset
    assert found_at == onset + 1
    assert tracker._confirmed is not None


def test_a_static_scene_holds_no_region() -> None:
    tracker = _overlay_tracker()
    for index, rgb in enumerate(_static_frames(6, 2)):
        frame = tracker._working_frame(rgb, None)
        history = tracker._shift_history(frame, index, replayed=False, motion=5.0)
        if history.previous is None:
            continue
        jump = np.asarray(cv2.absdiff(frame.current, history.previous), dtype=np.float32)
        robot = tracker._robot_pixels(
            frame, jump, silhouette_px=None, robot_points_px=None, camera_moved=False, margin=1.0
        )
        assert tracker._find_region(history, jump, robot, camera_moved=False) is None


def test_a_region_already_moving_before_its_jump_is_not_novel() -> None:
    tracker = _overlay_tracker()
    frames = [tracker._working_frame(f, None) for f in _static_frames(3, 4)]
    moving = frames[1].current.copy()
    moving[10:30, 10:30] = 255.0  # the thing was already there and moving before the jump
    history = FrameHistory(
        previous=frames[2].current,
        previous_step=2,
        before=moving,
        before_that=frames[0].current,
        colour_previous=None,
        colour_before=None,
        jumped_back=False,
        motion_then=0.0,
        motion_now=0.0,
    )
    assert tracker._moving_before((10, 10, 30, 30), history, None)
    assert not tracker._moving_before((40, 40, 60, 60), history, None)


def test_a_region_grows_on_the_settled_grey_jump_without_colour_frames() -> None:
    tracker = _overlay_tracker()
    unmasked = np.ones((8, 8), np.float32)
    settled = np.ones((8, 8), bool)
    history = FrameHistory(
        previous=None,
        previous_step=0,
        before=None,
        before_that=None,
        colour_previous=None,
        colour_before=None,
        jumped_back=False,
        motion_then=0.0,
        motion_now=0.0,
    )
    assert tracker._growth_change(unmasked, settled, history) is unmasked


@given(
    cells=st.lists(st.booleans(), min_size=30, max_size=30),
    penalty=st.floats(0.1, 3.0),
    pad=st.tuples(*[st.integers(0, 3)] * 4),
)
def test_the_densest_box_does_not_depend_on_empty_rows_and_columns_around(
    cells: list[bool], penalty: float, pad: tuple[int, int, int, int]
) -> None:
    # The scan is cropped to the changed pixels' bounding box: padding the image with
    # unchanged rows and columns only moves the box by the padding.
    changed = np.array(cells, bool).reshape(5, 6)
    top, bottom, left, right = pad
    padded = np.pad(changed, ((top, bottom), (left, right)))
    box = densest_box(changed, penalty)
    moved = densest_box(padded, penalty)
    if box is None:
        assert moved is None
    else:
        assert moved == (box[0] + left, box[1] + top, box[2] + left, box[3] + top)


def test_the_current_state_is_in_full_resolution_pixels_of_the_last_frame() -> None:
    tracker = _overlay_tracker()
    assert tracker.full_size == (0, 0)
    assert tracker.current_state().box is None
    frames = _square_frames(OVERLAY.confirm_frames + 6, 3)
    big = [np.repeat(np.repeat(f, 2, axis=0), 2, axis=1) for f in frames]  # twice the size
    for index, rgb in enumerate(big):
        tracker.observe(
            index, rgb, robot_points_px=None, camera_moved=False, expected_motion_px=5.0
        )
    assert tracker.full_size == (2 * SIZE, 2 * SIZE)
    state = tracker.current_state()
    assert state.confirmed and state.box is not None
    side = _square_side(SIZE)
    assert box_iou(state.box, (100, 80, 100 + 2 * side, 80 + 2 * side)) >= 0.8
