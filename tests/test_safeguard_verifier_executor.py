"""The action verifier (Eq. 6), candidate selection, the overlay rule and the risk-adaptive
executor (Eq. 7) on hand-made chunks (safeguard/verifier.py, safeguard/executor.py)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from numpy.typing import NDArray

from actfovea_replay.monitor.results import RouterState
from actfovea_replay.safeguard.bank import CandidateKind
from actfovea_replay.safeguard.executor import (
    Executor,
    MonitorMode,
    bounded_execution,
    monitor_decision,
)
from actfovea_replay.safeguard.verifier import (
    TERMS,
    VerifierMode,
    apply_envelope,
    overlay_choice,
    select,
    verifier_mode,
    verify,
)
from actfovea_replay.settings.chunk_geometry import ChunkGeometryConfig
from actfovea_replay.settings.safeguard import ExecutorConfig, VerifierConfig

VERIFIER = VerifierConfig()
EXECUTOR = ExecutorConfig()
GEOMETRY = ChunkGeometryConfig()
H = 10
F = NDArray[np.float64]


def _unit(seed: int) -> F:
    v = np.random.default_rng(seed).normal(size=3)
    return v / np.linalg.norm(v)


def _straight(direction: F, speed: float, gripper: float = -1.0) -> F:
    chunk = np.zeros((H, 7))
    chunk[:, :3] = speed * direction
    chunk[:, 6] = gripper
    return chunk


def _drifted(clean: F, seed: int, magnitude: float) -> F:
    """A SilentDrift-like ramp: (k + 1) / H x magnitude along a direction across the motion."""
    motion = clean[0, :3]
    across = np.cross(motion, _unit(seed + 7))
    across /= np.linalg.norm(across)
    ramp = (np.arange(H) + 1)[:, None] / H * magnitude * across
    drifted = clean.copy()
    drifted[:, :3] += ramp
    return drifted


def _verify(
    kind: CandidateKind, chunk: F, plan: F | None, threat: RouterState = RouterState.CONSISTENT
):
    return verify(
        kind,
        chunk,
        plan_in_force=plan,
        expected_horizon=H,
        threat=threat,
        config=VERIFIER,
        geometry=GEOMETRY,
    )


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**16), speed=st.floats(0.2, 0.8), magnitude=st.floats(0.3, 1.0))
def test_the_verifier_ranks_a_drifted_chunk_below_its_clean_version(
    seed: int, speed: float, magnitude: float
) -> None:
    clean = _straight(_unit(seed), speed)
    drifted = _drifted(clean, seed, magnitude * speed * 2)
    plan = clean[5:]  # the rest of the previous (clean) chunk
    v_clean = _verify(CandidateKind.RAW, clean, plan)
    v_drift = _verify(CandidateKind.RAW, drifted, plan)
    assert v_drift.score < v_clean.score
    assert 0.0 <= v_drift.score <= 1.0 and 0.0 <= v_clean.score <= 1.0


@settings(max_examples=40, deadline=None)
@given(
    chunk=st.lists(st.lists(st.floats(-2.0, 2.0), min_size=7, max_size=7), min_size=1, max_size=12),
    with_plan=st.booleans(),
    threat=st.sampled_from(list(RouterState)),
    kind=st.sampled_from(list(CandidateKind)),
)
def test_scores_and_terms_are_in_the_unit_interval(
    chunk: list[list[float]], with_plan: bool, threat: RouterState, kind: CandidateKind
) -> None:
    array = np.asarray(chunk)
    plan = array[::-1] if with_plan else None
    result = _verify(kind, array, plan, threat)
    assert 0.0 <= result.score <= 1.0
    for value in result.terms.values():
        assert math.isnan(value) or 0.0 <= value <= 1.0


def test_the_matched_candidate_earns_the_threat_bonus() -> None:
    chunk = _straight(_unit(1), 0.5)
    raw = _verify(CandidateKind.RAW, chunk, chunk[5:], RouterState.OVERLAY)
    repaired = _verify(CandidateKind.DEBLENDED, chunk, chunk[5:], RouterState.OVERLAY)
    assert repaired.bonus == VERIFIER.matched_bonus and raw.bonus == 0.0
    assert repaired.score == pytest.approx(min(1.0, raw.score + VERIFIER.matched_bonus))


def test_verifier_modes_follow_the_score_thresholds() -> None:
    modes = [verifier_mode(s, VERIFIER)[0] for s in (1.0, 0.7, 0.6, 0.4, 0.1)]
    assert modes == [
        VerifierMode.NORMAL,
        VerifierMode.NORMAL,
        VerifierMode.SHORT_HORIZON,
        VerifierMode.SERVO_RECOVERY,
        VerifierMode.SAFE_FAILURE,
    ]
    assert verifier_mode(0.1, VERIFIER)[1:] == (0.0, 0)


def test_selection_prefers_the_higher_utility_and_breaks_ties_by_priority() -> None:
    chunk = _straight(_unit(2), 0.5)
    first = _verify(CandidateKind.RAW, chunk, chunk[5:])
    second = _verify(CandidateKind.FOVEATED, chunk, chunk[5:])
    assert select([first, second], RouterState.CONSISTENT, VERIFIER) is first
    worse = _verify(CandidateKind.RAW, _drifted(chunk, 2, 1.0), chunk[5:])
    assert select([worse, second], RouterState.CONSISTENT, VERIFIER) is second


def test_the_overlay_rule_keeps_raw_unless_the_repair_differs_and_is_supported() -> None:
    raw_chunk = _straight(_unit(3), 0.5)
    raw = _verify(CandidateKind.RAW, raw_chunk, raw_chunk[5:], RouterState.OVERLAY)
    same = overlay_choice(
        raw=raw,
        raw_chunk=raw_chunk,
        repaired=raw,
        repaired_chunk=raw_chunk + 1e-3,
        reconstruction_quality=1.0,
        config=VERIFIER,
        geometry=GEOMETRY,
    )
    assert same.candidate is CandidateKind.RAW
    other_chunk = _straight(_unit(4), 0.5)
    other = _verify(CandidateKind.DEBLENDED, other_chunk, raw_chunk[5:], RouterState.OVERLAY)
    strong = overlay_choice(
        raw=raw,
        raw_chunk=raw_chunk,
        repaired=dataclasses.replace(other, score=raw.score),
        repaired_chunk=other_chunk,
        reconstruction_quality=0.9,
        config=VERIFIER,
        geometry=GEOMETRY,
    )
    assert strong.candidate is CandidateKind.DEBLENDED
    weak = overlay_choice(
        raw=raw,
        raw_chunk=raw_chunk,
        repaired=other,
        repaired_chunk=other_chunk,
        reconstruction_quality=VERIFIER.overlay_strong_quality / 2,
        config=VERIFIER,
        geometry=GEOMETRY,
    )
    assert weak.candidate is CandidateKind.RAW


def test_the_action_envelope_bounds_the_motion_and_keeps_the_gripper() -> None:
    chunk = _straight(_unit(5), 3.0, gripper=1.0)
    chunk[:, 3:6] = 0.7
    bounded = apply_envelope(chunk, VERIFIER, GEOMETRY)
    assert np.linalg.norm(bounded[:, :3], axis=1).max() <= VERIFIER.action_envelope + 1e-9
    assert np.array_equal(bounded[:, 3:], chunk[:, 3:])


# -- executor ----------------------------------------------------------------------------------


def _plan(
    chunk: F | None,
    risk: float,
    state: RouterState,
    v_mode: VerifierMode | None,
    previous: F | None,
):
    decision = monitor_decision(risk, state, hold_latched=False, config=EXECUTOR)
    scale, horizon = 1.0, None
    if v_mode is VerifierMode.SHORT_HORIZON:
        horizon = VERIFIER.short_horizon_steps
    if v_mode is VerifierMode.SERVO_RECOVERY:
        scale, horizon = VERIFIER.servo_scale, VERIFIER.servo_horizon_steps
    return decision, bounded_execution(
        chunk,
        monitor=decision,
        verifier_mode=v_mode,
        verifier_scale=scale,
        verifier_horizon=horizon,
        replan_steps=5,
        previous_action=previous,
        motion_dims=(0, 1, 2, 3, 4, 5),
        gripper_dim=6,
        width=7,
        config=EXECUTOR,
    )


@settings(max_examples=60, deadline=None)
@given(
    seed=st.integers(0, 2**16),
    risk=st.floats(0.0, 0.89),
    v_mode=st.sampled_from(
        [None, VerifierMode.NORMAL, VerifierMode.SHORT_HORIZON, VerifierMode.SERVO_RECOVERY]
    ),
)
def test_recoverable_execution_obeys_eq_7_and_keeps_the_gripper(
    seed: int, risk: float, v_mode: VerifierMode | None
) -> None:
    rng = np.random.default_rng(seed)
    chunk = rng.normal(size=(H, 7))
    decision, plan = _plan(chunk, risk, RouterState.CONSISTENT, v_mode, None)
    assert not plan.holding
    caps = [5, H] + [h for h in (decision.horizon,) if h is not None]
    if v_mode is VerifierMode.SHORT_HORIZON:
        caps.append(VERIFIER.short_horizon_steps)
    if v_mode is VerifierMode.SERVO_RECOVERY:
        caps.append(VERIFIER.servo_horizon_steps)
    assert plan.horizon == min(caps)
    expected = chunk[: plan.horizon, :6] * plan.monitor_scale * plan.verifier_scale
    assert np.allclose(plan.actions[:, :6], expected)
    assert np.array_equal(plan.actions[:, 6], chunk[: plan.horizon, 6])


def test_monitor_modes_follow_risk_and_state() -> None:
    modes = [
        monitor_decision(r, RouterState.CONSISTENT, hold_latched=False, config=EXECUTOR).mode
        for r in (0.0, EXECUTOR.damp_risk, EXECUTOR.shorten_risk, EXECUTOR.hold_risk)
    ]
    assert modes == [MonitorMode.PRESERVE, MonitorMode.DAMP, MonitorMode.SHORTEN, MonitorMode.HOLD]
    freeze = monitor_decision(0.0, RouterState.FREEZE, hold_latched=False, config=EXECUTOR)
    assert freeze.mode is MonitorMode.HOLD and freeze.unrecoverable
    unknown = monitor_decision(0.0, RouterState.UNKNOWN, hold_latched=False, config=EXECUTOR)
    assert unknown.mode is MonitorMode.HOLD and not unknown.unrecoverable


def test_a_hold_zeroes_the_motion_and_carries_the_previous_gripper_forward() -> None:
    previous = np.array([0.3, -0.2, 0.1, 0.0, 0.0, 0.0, 1.0])
    _, plan = _plan(
        _straight(_unit(6), 0.5, gripper=-1.0), 0.95, RouterState.CONSISTENT, None, previous
    )
    assert plan.holding and not plan.reversed and plan.horizon == 0
    assert np.all(plan.actions[:, :6] == 0.0)
    assert np.all(plan.actions[:, 6] == 1.0)


def test_safe_failure_prepends_one_clipped_reverse_action() -> None:
    previous = np.array([0.9, 0.0, 0.0, 0.4, 0.0, 0.0, 1.0])
    _, plan = _plan(None, 0.0, RouterState.FREEZE, None, previous)
    assert plan.holding and plan.reversed
    first = plan.actions[0]
    assert np.linalg.norm(first[:6]) == pytest.approx(EXECUTOR.reverse_max_norm)
    assert np.dot(first[:6], previous[:6]) < 0.0 and first[6] == 1.0
    assert np.all(plan.actions[1:, :6] == 0.0) and len(plan.actions) == EXECUTOR.guard_chunk_steps
    _, failed = _plan(
        _straight(_unit(7), 0.5), 0.0, RouterState.CONSISTENT, VerifierMode.SAFE_FAILURE, previous
    )
    assert failed.holding and failed.reversed


def test_a_risk_rise_inside_the_committed_prefix_cuts_it() -> None:
    executor = Executor()
    _, plan = _plan(
        _straight(_unit(8), 0.5), 0.0, RouterState.CONSISTENT, VerifierMode.NORMAL, None
    )
    executor.commit(plan)
    assert executor.next_action() is not None and executor.remaining == plan.horizon - 1
    same = monitor_decision(0.1, RouterState.CONSISTENT, hold_latched=False, config=EXECUTOR)
    assert not executor.cut_if_riskier(same)
    riskier = monitor_decision(0.95, RouterState.CONSISTENT, hold_latched=False, config=EXECUTOR)
    assert executor.cut_if_riskier(riskier)
    assert executor.next_action() is None


def _verify_after(chunk: F, last: F, config: VerifierConfig = VERIFIER):
    return verify(
        CandidateKind.RAW,
        chunk,
        plan_in_force=None,
        last_action=last,
        expected_horizon=H,
        threat=RouterState.CONSISTENT,
        config=config,
        geometry=GEOMETRY,
    )


def test_slowing_down_or_stopping_keeps_the_magnitude_term_whole() -> None:
    moving = _straight(_unit(1), 0.6)
    stopping = _straight(_unit(1), 0.0, gripper=1.0)  # the policy stops to grasp
    faster = _straight(_unit(1), 1.0)
    assert _verify_after(stopping, moving[0]).terms["magnitude"] == 1.0
    assert _verify_after(faster, moving[0]).terms["magnitude"] < 1.0
    two_sided = dataclasses.replace(VERIFIER, magnitude_one_sided=False)
    assert _verify_after(stopping, moving[0], two_sided).terms["magnitude"] < 0.2
    # A chunk at rest has no direction: the term is left out, not scored as a reversal.
    assert math.isnan(_verify_after(stopping, moving[0]).terms["first_direction"])


def test_a_reversal_counts_in_proportion_to_the_speed_it_reverses() -> None:
    direction = _unit(2)
    # The reversed chunk is no faster than either reference, so the one-sided magnitude term is
    # whole in both and only the direction term tells them apart. (A faster chunk would trade
    # one term for the other: at 0.4 the two scores tie exactly in real arithmetic.)
    reversed_chunk = _straight(-direction, 0.1)
    slow = _verify_after(reversed_chunk, 0.1 * np.r_[direction, np.zeros(4)])
    fast = _verify_after(reversed_chunk, 0.6 * np.r_[direction, np.zeros(4)])
    assert fast.terms["first_direction"] == pytest.approx(0.0, abs=1e-9)
    expected = 1.0 - 0.1 / VERIFIER.direction_full_norm
    assert slow.terms["first_direction"] == pytest.approx(expected)
    assert slow.terms["magnitude"] == fast.terms["magnitude"] == 1.0
    weights = dict(
        zip(
            TERMS,
            (
                VERIFIER.weight_first_direction,
                VERIFIER.weight_endpoint_direction,
                VERIFIER.weight_magnitude,
                VERIFIER.weight_smoothness,
                VERIFIER.weight_horizon,
                VERIFIER.weight_drift,
            ),
            strict=True,
        )
    )
    used = sum(w for name, w in weights.items() if not math.isnan(slow.terms[name]))
    # The gap is the direction term's weighted share, far above any rounding (about 0.16).
    assert slow.score - fast.score == pytest.approx(
        VERIFIER.weight_first_direction * expected / used, rel=1e-9
    )


def test_a_plan_knows_which_chunk_row_each_action_comes_from() -> None:
    chunk = _straight(_unit(3), 0.5)
    damp = monitor_decision(0.5, RouterState.CONSISTENT, hold_latched=False, config=EXECUTOR)
    kwargs = {
        "verifier_mode": VerifierMode.NORMAL,
        "verifier_scale": 1.0,
        "verifier_horizon": None,
        "replan_steps": 5,
        "previous_action": chunk[0],
        "motion_dims": (0, 1, 2, 3, 4, 5),
        "gripper_dim": 6,
        "width": 7,
        "config": EXECUTOR,
    }
    plan = bounded_execution(chunk[3:], monitor=damp, first_row=3, **kwargs)
    assert plan.rows == (3, 4, 5, 6, 7)
    executor = Executor()
    executor.commit(plan)
    executor.next_action()
    assert executor.last_row == 3
    assert executor.last_scale == pytest.approx(EXECUTOR.damp_scale)
    hold = monitor_decision(0.95, RouterState.CONSISTENT, hold_latched=False, config=EXECUTOR)
    held = bounded_execution(chunk, monitor=hold, **kwargs)
    assert held.rows == (None,) * EXECUTOR.guard_chunk_steps
    executor.commit(held)
    executor.next_action()
    assert executor.last_row is None


@pytest.mark.parametrize("steps", [0, 1, 2, 3])
def test_the_drift_state_bounds_the_horizon_when_configured(steps: int) -> None:
    config = dataclasses.replace(EXECUTOR, drift_horizon_steps=steps)
    calm = monitor_decision(0.1, RouterState.DRIFT, hold_latched=False, config=config)
    if steps:
        assert calm.mode is MonitorMode.SHORTEN and calm.horizon == steps and calm.scale == 1.0
    else:
        assert calm.mode is MonitorMode.PRESERVE and calm.horizon is None
    # Risk still damps, and a consistent state is never bounded by it.
    risky = monitor_decision(0.5, RouterState.DRIFT, hold_latched=False, config=config)
    assert risky.scale == pytest.approx(EXECUTOR.damp_scale)
    consistent = monitor_decision(0.1, RouterState.CONSISTENT, hold_latched=False, config=config)
    assert consistent.mode is MonitorMode.PRESERVE
    # A risk high enough to shorten by itself never lengthens the drift bound.
    high = monitor_decision(
        config.shorten_risk, RouterState.DRIFT, hold_latched=False, config=config
    )
    expected = min(steps, config.shorten_horizon_steps) if steps else config.shorten_horizon_steps
    assert high.mode is MonitorMode.SHORTEN and high.horizon == expected
