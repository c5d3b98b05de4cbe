"""The three training-free runtime baselines (safeguard/baselines.py)."""

from __future__ import annotations

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from actfovea_replay.safeguard.baselines import (
    ClipSmoothing,
    hold_action,
    short_horizon,
    timestamp_hold,
)
from actfovea_replay.settings.safeguard import BaselineConfig

CONFIG = BaselineConfig()


@given(
    actions=st.lists(
        st.lists(st.floats(-3.0, 3.0), min_size=7, max_size=7), min_size=1, max_size=20
    )
)
def test_clip_smoothing_bounds_the_motion_and_keeps_the_gripper(
    actions: list[list[float]],
) -> None:
    smoother = ClipSmoothing(CONFIG, gripper_dim=6)
    for action in actions:
        out = smoother(np.asarray(action))
        assert np.all(np.abs(out[:6]) <= CONFIG.clip_limit + 1e-12)
        assert out[6] == action[6]


def test_clip_smoothing_is_an_exponential_moving_average() -> None:
    smoother = ClipSmoothing(BaselineConfig(smoothing_weight=0.5, clip_limit=10.0), gripper_dim=6)
    first = smoother(np.array([0.4, 0, 0, 0, 0, 0, 1.0]))
    second = smoother(np.array([0.0, 0, 0, 0, 0, 0, 1.0]))
    assert first[0] == 0.4 and second[0] == 0.2
    smoother.reset()
    assert smoother(np.array([0.0, 0, 0, 0, 0, 0, 1.0]))[0] == 0.0


def test_the_short_horizon_keeps_a_fixed_prefix() -> None:
    chunk = np.arange(70, dtype=float).reshape(10, 7)
    assert np.array_equal(short_horizon(chunk, CONFIG), chunk[: CONFIG.short_horizon_steps])


def test_the_timestamp_rule_holds_on_old_or_repeated_frames_only() -> None:
    now = 1_000_000_000
    fresh = {"agentview": now - 20_000_000, "wrist": now - 30_000_000}
    old = {"agentview": now - 20_000_000, "wrist": now - 300_000_000}
    none = {"agentview": False, "wrist": False}
    assert not timestamp_hold(t_ns=now, image_stamps_ns=fresh, repeated=none, config=CONFIG)
    assert timestamp_hold(t_ns=now, image_stamps_ns=old, repeated=none, config=CONFIG)
    repeated = {"agentview": True, "wrist": False}
    assert timestamp_hold(t_ns=now, image_stamps_ns=fresh, repeated=repeated, config=CONFIG)
    off = BaselineConfig(hold_on_repeated_image=False)
    assert not timestamp_hold(t_ns=now, image_stamps_ns=fresh, repeated=repeated, config=off)


def test_a_hold_keeps_the_previous_gripper_command() -> None:
    held = hold_action(np.array([0.3, 0, 0, 0, 0, 0, 1.0]), 7, 6)
    assert held.tolist() == [0, 0, 0, 0, 0, 0, 1.0]
    assert hold_action(None, 7, 6).tolist() == [0.0] * 7
