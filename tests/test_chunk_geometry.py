"""Chunk geometry: drift evidence (issue 4) and the verifier's chunk terms (paper Eq. 6)."""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np
import pytest
from hypothesis import assume, given
from hypothesis import strategies as st
from numpy.typing import NDArray

from actfovea_replay.errors import ConfigError
from actfovea_replay.monitor.chunk_geometry import (
    NO_OVERLAP,
    chunk_features,
    chunk_path,
    curvature,
    direction_disagreement,
    endpoint_direction,
    first_direction,
    lateral_ratio,
    overlap_disagreement,
    overlap_metrics,
    path_length,
    roughness,
)
from actfovea_replay.settings.chunk_geometry import ChunkGeometryConfig

H = 8


def _chunk(
    motion: NDArray[np.float64] | list[list[float]], gripper: float = -1.0
) -> NDArray[np.float64]:
    """An (H, 7) chunk from (H, k <= 6) motion rows, padded with zeros and a gripper column."""
    rows = np.asarray(motion, dtype=np.float64)
    out = np.zeros((rows.shape[0], 7))
    out[:, : rows.shape[1]] = rows
    out[:, 6] = gripper
    return out


def _plan(t: NDArray[np.float64]) -> NDArray[np.float64]:
    """A smooth underlying plan in absolute time (what a consistent policy re-queries)."""
    return _chunk(
        np.stack(
            [
                0.4 * np.cos(0.15 * t),
                0.4 * np.sin(0.15 * t),
                0.1 + 0.0 * t,
                0.05 * np.sin(0.1 * t),
                0.0 * t,
                0.02 + 0.0 * t,
            ],
            axis=1,
        )
    )


def _silent_drift(
    chunk: NDArray[np.float64], magnitude: float, direction: NDArray[np.float64]
) -> NDArray[np.float64]:
    """The simulator's SilentDrift form: A[k, :6] + magnitude * envelope * (k + 1) / H * u."""
    horizon = chunk.shape[0]
    unit = direction / np.linalg.norm(direction)
    out = chunk.copy()
    out[:, :6] += magnitude * 1.0 * (np.arange(horizon) + 1.0)[:, None] / horizon * unit
    return out


# ---------------------------------------------------------------------------- config


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"motion_dims": ()}, "motion_dims"),
        ({"motion_dims": (0, 0, 1)}, "motion_dims"),
        ({"motion_dims": (0, 1, 6), "gripper_dim": 6}, "motion_dims"),
        ({"overlap_dims": (0, 6), "gripper_dim": 6}, "overlap_dims"),
        ({"min_path_length": -1.0}, "min_path_length"),
        ({"min_step_length": float("nan")}, "min_step_length"),
        ({"first_steps": 0}, "first_steps"),
        ({"min_overlap_steps": 0}, "min_overlap_steps"),
        ({"drift_curvature_weight": -1.0}, "drift_curvature_weight"),
        (
            {
                "drift_lateral_weight": 0.0,
                "drift_endpoint_weight": 0.0,
                "drift_curvature_weight": 0.0,
            },
            "drift_",
        ),
    ],
)
def test_config_rejects_bad_values_naming_the_field(kwargs: dict[str, Any], field: str) -> None:
    with pytest.raises(ConfigError, match=f"chunk_geometry.{field}"):
        ChunkGeometryConfig(**kwargs)


def test_config_is_frozen_and_gripper_refused_at_call_time() -> None:
    config = ChunkGeometryConfig(motion_dims=(0, 1, 6))  # gripper_dim -1: known only with D
    with pytest.raises(dataclasses.FrozenInstanceError):
        config.first_steps = 2  # type: ignore[misc]
    with pytest.raises(ValueError, match="gripper"):
        chunk_features(_chunk(np.ones((H, 3))), config=config)
    with pytest.raises(ValueError, match="gripper"):
        roughness(_chunk(np.ones((H, 3))), motion_dims=(0, 6))


# ------------------------------------------------------------------------------ path


def test_chunk_path_integrates_delta_actions() -> None:
    actions = _chunk([[1.0, 0.0, 0.5], [0.0, 2.0, 0.0], [-1.0, 0.0, 0.0]])
    path = chunk_path(actions)
    expected = np.array([[0, 0, 0], [1, 0, 0.5], [1, 2, 0.5], [0, 2, 0.5]])
    np.testing.assert_allclose(path, expected)
    scaled = chunk_path(actions, motion_dims=slice(0, 2), scale=0.5, start=[1.0, 1.0])
    np.testing.assert_allclose(scaled, np.array([[1, 1], [1.5, 1], [1.5, 2], [1, 2]]))
    assert chunk_path(np.zeros((0, 7))).shape == (1, 3)
    assert path_length(path) == pytest.approx(math.hypot(1, 0.5) + 2 + 1)
    with pytest.raises(ValueError, match="start"):
        chunk_path(actions, start=[0.0, 0.0])
    with pytest.raises(ValueError, match="out of range"):
        chunk_path(actions, motion_dims=(0, 9))
    with pytest.raises(ValueError, match="action chunk"):
        chunk_path(np.zeros(7))


def test_straight_chunk_scores_zero() -> None:
    actions = _chunk(np.tile([0.3, -0.2, 0.1], (H, 1)))
    features = chunk_features(actions)
    assert features.lateral_ratio == pytest.approx(0.0, abs=1e-12)
    assert features.curvature == pytest.approx(0.0, abs=1e-7)
    assert features.endpoint_disagreement == pytest.approx(0.0, abs=1e-12)
    assert features.roughness == 0.0
    assert features.drift == pytest.approx(0.0, abs=1e-12)
    assert features.horizon == H
    assert features.magnitude == pytest.approx(math.sqrt(0.14))
    assert features.path_length == pytest.approx(H * math.sqrt(0.14))
    assert features.chord_length == pytest.approx(features.path_length)
    assert math.isnan(features.overlap_disagreement)
    # A linear speed ramp along one line is still straight and smooth.
    ramp = _chunk(np.linspace(0.1, 0.8, H)[:, None] * np.array([[1.0, 2.0, -1.0]]))
    ramped = chunk_features(ramp)
    assert ramped.lateral_ratio == pytest.approx(0.0, abs=1e-12)
    assert ramped.curvature == pytest.approx(0.0, abs=1e-7)
    assert ramped.roughness == pytest.approx(0.0, abs=1e-12)


def test_l_shaped_chunk_matches_hand_computed_values() -> None:
    # Path (0,0) -> (1,0) -> (2,0) -> (2,1) -> (2,2).
    actions = _chunk([[1.0, 0.0], [1.0, 0.0], [0.0, 1.0], [0.0, 1.0]])
    features = chunk_features(actions)
    # Farthest point (2,0) lies sqrt(2) from the chord (0,0)-(2,2); path length 4.
    assert features.lateral_ratio == pytest.approx(math.sqrt(2) / 4)
    # Turning angles 0, pi/2, 0.
    assert features.curvature == pytest.approx(math.pi / 6)
    # First direction (1,0,0) vs endpoint direction (1,1,0)/sqrt(2): (1 - cos 45deg) / 2.
    assert features.endpoint_disagreement == pytest.approx((1 - math.sqrt(0.5)) / 2)
    # Second differences e2 - e1 and e1 - e2: ||.|| = 2; ||a|| = 2 -> 2 / (4 * 2).
    assert features.roughness == pytest.approx(0.25)
    expected_drift = (math.sqrt(2) / 4 / 0.5 + (1 - math.sqrt(0.5)) / 2 + 1 / 6) / 3
    assert features.drift == pytest.approx(expected_drift)
    np.testing.assert_allclose(features.first_direction, [1, 0, 0])
    np.testing.assert_allclose(features.endpoint_direction, [math.sqrt(0.5), math.sqrt(0.5), 0])
    # The minimal L: (0,0) -> (1,0) -> (1,1).
    path = chunk_path(_chunk([[1.0, 0.0], [0.0, 1.0]]))
    assert lateral_ratio(path) == pytest.approx(math.sqrt(0.5) / 2)
    assert curvature(path) == pytest.approx(math.pi / 2)


def test_reversal_and_closed_loop() -> None:
    # Out and back along one line: the chord is ~0, the excursion is half the path.
    there_and_back = chunk_path(_chunk([[1.0, 0.0], [1.0, 0.0], [-1.0, 0.0], [-1.0, 0.0]]))
    assert lateral_ratio(there_and_back) == pytest.approx(0.5)
    assert curvature(there_and_back) == pytest.approx(math.pi / 3)  # 0, pi, 0
    assert np.isnan(endpoint_direction(there_and_back)).all()
    # A unit square loop.
    square = chunk_path(_chunk([[1.0, 0.0], [0.0, 1.0], [-1.0, 0.0], [0.0, -1.0]]))
    assert lateral_ratio(square) == pytest.approx(math.sqrt(2) / 4)
    assert curvature(square) == pytest.approx(math.pi / 2)


def test_short_steps_are_dropped_from_curvature() -> None:
    # A pause (zero step) at the corner does not hide the turn.
    path = chunk_path(_chunk([[1.0, 0.0], [0.0, 0.0], [0.0, 1.0]]))
    assert curvature(path) == pytest.approx(math.pi / 2)
    assert math.isnan(curvature(chunk_path(_chunk([[1.0, 0.0]]))))


def test_direction_helpers() -> None:
    assert direction_disagreement([1, 0, 0], [2, 0, 0]) == 0.0
    assert direction_disagreement([1, 0, 0], [0, 3, 0]) == pytest.approx(0.5)
    assert direction_disagreement([1, 0, 0], [-1, 0, 0]) == 1.0
    assert math.isnan(direction_disagreement([0, 0, 0], [1, 0, 0]))
    assert math.isnan(direction_disagreement([1e-3, 0, 0], [1, 0, 0], min_norm=0.01))
    assert math.isnan(direction_disagreement([np.nan, 0, 0], [1, 0, 0]))
    with pytest.raises(ValueError, match="shape"):
        direction_disagreement([1, 0], [1, 0, 0])
    path = chunk_path(_chunk([[0.0, 1.0], [1.0, 0.0], [1.0, 0.0]]))
    np.testing.assert_allclose(first_direction(path), [0, 1, 0])
    np.testing.assert_allclose(first_direction(path, steps=2), [math.sqrt(0.5), math.sqrt(0.5), 0])
    np.testing.assert_allclose(first_direction(path, steps=99), endpoint_direction(path))
    assert np.isnan(first_direction(np.zeros((1, 3)))).all()
    with pytest.raises(ValueError, match="steps"):
        first_direction(path, steps=0)


def test_zero_and_non_finite_chunks_give_nan_not_errors() -> None:
    for actions in (np.zeros((H, 7)), np.full((H, 7), np.nan), np.zeros((0, 7))):
        features = chunk_features(actions, np.zeros((H, 7)), query_step=2, prev_query_step=0)
        for value in (
            features.lateral_ratio,
            features.curvature,
            features.endpoint_disagreement,
            features.roughness,
            features.drift,
        ):
            assert math.isnan(value)
        assert np.isnan(features.first_direction).all()
        assert np.isnan(features.endpoint_direction).all()
    # Motion below the minimum is undefined too (noise, not geometry).
    tiny = chunk_features(_chunk(np.random.default_rng(0).normal(0, 1e-4, (H, 3))))
    assert math.isnan(tiny.lateral_ratio)
    assert math.isnan(tiny.endpoint_disagreement)


def test_gripper_is_excluded() -> None:
    base = _chunk([[0.2, 0.0, 0.1], [0.2, 0.1, 0.1], [0.1, 0.2, 0.0], [0.0, 0.2, 0.0]])
    flipped = base.copy()
    flipped[:, 6] = np.array([-1.0, 1.0, -1.0, 1.0])
    a, b = chunk_features(base), chunk_features(flipped)
    for name in ("lateral_ratio", "curvature", "endpoint_disagreement", "roughness", "drift"):
        assert getattr(a, name) == getattr(b, name)
    prev = _plan(np.arange(0.0, H))
    assert overlap_disagreement(prev, 0, base, 2) == overlap_disagreement(prev, 0, flipped, 2)


# -------------------------------------------------------------------------- overlap


def test_overlap_of_a_consistent_replan_is_zero() -> None:
    prev = _plan(np.arange(0.0, H))
    cur = _plan(np.arange(4.0, 4.0 + H))
    metrics = overlap_metrics(prev, 0, cur, 4)
    assert metrics.steps == 4
    assert metrics.rms == pytest.approx(0.0, abs=1e-12)
    assert metrics.direction == pytest.approx(0.0, abs=1e-12)
    assert metrics.disagreement == pytest.approx(0.0, abs=1e-12)
    # Order of the two chunks in time does not matter for the window.
    assert overlap_metrics(cur, 4, prev, 0).steps == 4


def test_no_overlap_is_nan() -> None:
    prev = _plan(np.arange(0.0, H))
    assert overlap_metrics(prev, 0, prev, H) == NO_OVERLAP
    assert math.isnan(overlap_disagreement(prev, 0, prev, 100))
    assert math.isnan(overlap_disagreement(prev, 0, prev, 6, min_overlap_steps=3))
    assert overlap_metrics(prev, 0, prev, 6, min_overlap_steps=2).steps == 2
    with pytest.raises(ValueError, match="action size"):
        overlap_metrics(prev, 0, prev[:, :5], 2)


@pytest.mark.parametrize("replan", [1, 2, 4])
def test_silent_drift_increases_overlap_disagreement(replan: int) -> None:
    direction = np.array([0.3, -0.5, 0.2, 0.6, 0.1, -0.4])
    prev = _plan(np.arange(0.0, H))
    cur = _plan(np.arange(replan, replan + H, dtype=np.float64))
    clean = overlap_disagreement(prev, 0, cur, replan)
    assert clean == pytest.approx(0.0, abs=1e-12)
    scores = []
    for magnitude in (0.1, 0.3, 0.6):
        # The new chunk drifted, the previous one not (drift onset between the queries) ...
        onset = overlap_disagreement(prev, 0, _silent_drift(cur, magnitude, direction), replan)
        # ... and both drifted at full envelope: the re-queried rows shift by magnitude*h/H*u.
        both = overlap_disagreement(
            _silent_drift(prev, magnitude, direction),
            0,
            _silent_drift(cur, magnitude, direction),
            replan,
        )
        assert onset > clean + 0.01
        assert both > clean + 0.005
        scores.append(onset)
    assert scores == sorted(scores)
    # The drifted chunk's own geometry bends: endpoint disagreement rises over the clean chunk.
    straight = _chunk(np.tile([0.3, 0.0, 0.1, 0.0, 0.0, 0.0], (H, 1)))
    drifted = _silent_drift(straight, 0.6, direction)
    bent, clean_features = chunk_features(drifted), chunk_features(straight)
    assert bent.endpoint_disagreement > clean_features.endpoint_disagreement + 0.01
    assert bent.lateral_ratio > clean_features.lateral_ratio + 0.005
    assert bent.drift > clean_features.drift + 0.01


def test_chunk_features_with_previous_chunk() -> None:
    prev = _plan(np.arange(0.0, H))
    cur = _plan(np.arange(2.0, 2.0 + H))
    features = chunk_features(cur, prev, query_step=2, prev_query_step=0)
    assert features.overlap.steps == H - 2
    assert features.overlap_disagreement == pytest.approx(0.0, abs=1e-12)
    with pytest.raises(ValueError, match="prev_query_step"):
        chunk_features(cur, prev)
    # Translational-only overlap dims ignore a pure rotation drift.
    rotation_drift = _silent_drift(cur, 0.5, np.array([0.0, 0.0, 0.0, 1.0, 0.0, 0.0]))
    all_dims = chunk_features(rotation_drift, prev, query_step=2, prev_query_step=0)
    translation = chunk_features(
        rotation_drift,
        prev,
        query_step=2,
        prev_query_step=0,
        config=ChunkGeometryConfig(overlap_dims=(0, 1, 2)),
    )
    assert all_dims.overlap_disagreement > 0.05
    assert translation.overlap_disagreement == pytest.approx(0.0, abs=1e-12)


# ------------------------------------------------------------------------ properties


def _rotation(seed: int, k: int) -> NDArray[np.float64]:
    q, r = np.linalg.qr(np.random.default_rng(seed).standard_normal((k, k)))
    return q * np.sign(np.diag(r))[None, :]


motions = st.integers(2, 16).flatmap(
    lambda h: st.lists(
        st.lists(st.integers(-100, 100), min_size=3, max_size=3), min_size=h, max_size=h
    )
)


@given(motions, st.integers(0, 2**32 - 1), st.floats(0.05, 20.0))
def test_lateral_and_curvature_invariant_to_rotation_and_scale(
    rows: list[list[int]], seed: int, factor: float
) -> None:
    motion = np.asarray(rows, dtype=np.float64) / 100.0
    assume(np.linalg.norm(motion, axis=1).sum() > 0.0)
    transformed = factor * motion @ _rotation(seed, 3).T
    a, b = chunk_path(_chunk(motion)), chunk_path(_chunk(transformed))
    lat_a = lateral_ratio(a, min_path_length=0.0)
    lat_b = lateral_ratio(b, min_path_length=0.0)
    assert lat_b == pytest.approx(lat_a, rel=1e-7, abs=1e-9)
    curv_a = curvature(a, min_step_length=0.0)
    curv_b = curvature(b, min_step_length=0.0)
    if math.isnan(curv_a):
        assert math.isnan(curv_b)
    else:
        assert curv_b == pytest.approx(curv_a, abs=1e-6)
    dis_a = direction_disagreement(first_direction(a), endpoint_direction(a), min_norm=0.5)
    dis_b = direction_disagreement(first_direction(b), endpoint_direction(b), min_norm=0.5)
    if not (math.isnan(dis_a) or math.isnan(dis_b)):
        assert dis_b == pytest.approx(dis_a, abs=1e-7)


@given(
    st.integers(0, 12),
    st.integers(0, 2**32 - 1),
    st.sampled_from([0.0, 1e-6, 0.05, 1.0, 50.0]),
    st.integers(-6, 10),
)
def test_outputs_stay_in_documented_ranges(
    horizon: int, seed: int, amplitude: float, offset: int
) -> None:
    rng = np.random.default_rng(seed)
    actions = _chunk(amplitude * rng.standard_normal((horizon, 6)))
    prev = _chunk(amplitude * rng.standard_normal((int(rng.integers(0, 12)), 6)))
    features = chunk_features(actions, prev, query_step=offset, prev_query_step=0)
    ranges = {
        "lateral_ratio": (0.0, 0.5),
        "curvature": (0.0, math.pi),
        "endpoint_disagreement": (0.0, 1.0),
        "roughness": (0.0, 1.0),
        "drift": (0.0, 1.0),
        "overlap_disagreement": (0.0, 1.0),
    }
    for name, (lo, hi) in ranges.items():
        value = getattr(features, name)
        assert math.isnan(value) or lo <= value <= hi, (name, value)
    for value in (features.overlap.rms, features.overlap.direction):
        assert math.isnan(value) or 0.0 <= value <= 1.0
    assert features.path_length >= 0.0
    assert features.horizon == horizon
    if amplitude == 0.0:
        assert math.isnan(features.drift)
    again = chunk_features(actions, prev, query_step=offset, prev_query_step=0)
    assert repr(again) == repr(features)  # deterministic
