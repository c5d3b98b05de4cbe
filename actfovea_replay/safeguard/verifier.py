"""The action verifier (paper Eq. 6) and candidate selection: pure functions on action chunks.

For each candidate chunk the verifier leaves out the gripper and scores six terms u_k, each in
[0, 1] (1 = supported):

* first-action direction: agreement with the last executed action, ``(1 + cos) / 2`` (a policy
  replans smoothly from where the robot is going; a corrupted observation makes it jump), its
  disagreement counted in proportion to the robot's speed (a slow robot may turn freely);
* endpoint direction: agreement of the chunk's displacement with the plan in force (the rest of
  the previously executed chunk);
* motion magnitude: ``exp(-|ln((m + f) / (m_ref + f))| / magnitude_tolerance)``, m the first
  step's norm and m_ref the last executed one's (by default only a faster start counts: slowing
  down, stopping included, is the conservative change), times ``envelope / max step`` when a
  step leaves the policy's action envelope;
* smoothness: 1 - roughness; horizon: the share of the expected horizon the chunk covers;
* chunk drift: 1 - the chunk drift score (lateral-to-total ratio, endpoint-direction
  disagreement, curvature; :func:`actfovea_replay.monitor.chunk_geometry.chunk_features`).

V_k = clip(w . u_k + b_k, 0, 1) with w the fixed weights renormalized over the terms that are
defined (a chunk at rest has no direction) and b_k the threat-conditioned bonus of the candidate
matched to the threat. V_k sets the verifier's execution mode and caps; selection maximizes
V_k + mode utility + candidate priority + threat preference. The overlay rule and the action
envelope of Sec. "Consistency-Guided Recovery" are :func:`overlay_choice` and
:func:`apply_envelope`.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from enum import StrEnum
from types import MappingProxyType

import numpy as np
from numpy.typing import NDArray

from actfovea_replay.monitor.chunk_geometry import chunk_features
from actfovea_replay.monitor.results import RouterState
from actfovea_replay.safeguard.bank import CandidateKind
from actfovea_replay.settings.chunk_geometry import ChunkGeometryConfig
from actfovea_replay.settings.safeguard import VerifierConfig

FloatArray = NDArray[np.float64]

#: The terms of u_k, in the order of the weights.
TERMS = ("first_direction", "endpoint_direction", "magnitude", "smoothness", "horizon", "drift")


class VerifierMode(StrEnum):
    """The verifier's execution modes (paper Sec. "Risk-Adaptive Execution")."""

    NORMAL = "normal"
    SHORT_HORIZON = "short_horizon"
    SERVO_RECOVERY = "servo_recovery"
    SAFE_FAILURE = "safe_failure"


#: The candidate matched to each threat (it earns the threat-conditioned bonus b_k).
MATCHED_CANDIDATE: Mapping[RouterState, CandidateKind] = MappingProxyType(
    {
        RouterState.OVERLAY: CandidateKind.DEBLENDED,
        RouterState.DELAY: CandidateKind.STABILIZED,
        RouterState.UNKNOWN: CandidateKind.FOVEATED,
    }
)


@dataclass(frozen=True, slots=True, kw_only=True)
class Verification:
    """V_k of one candidate chunk, its terms u_k (NaN: undefined), mode and caps."""

    candidate: CandidateKind
    score: float
    terms: Mapping[str, float]
    bonus: float
    mode: VerifierMode
    scale_cap: float
    horizon_cap: int | None  # None: the full chunk


def _weights(config: VerifierConfig) -> tuple[float, ...]:
    return (
        config.weight_first_direction,
        config.weight_endpoint_direction,
        config.weight_magnitude,
        config.weight_smoothness,
        config.weight_horizon,
        config.weight_drift,
    )


def _agreement(a: FloatArray, b: FloatArray, min_norm: float = 1e-12) -> float:
    """(1 + cos) / 2 of two direction vectors; NaN when either is undefined (NaN, or shorter
    than ``min_norm``: the direction of a step at rest is noise)."""
    if not (np.isfinite(a).all() and np.isfinite(b).all()):
        return math.nan
    na, nb = float(np.linalg.norm(a)), float(np.linalg.norm(b))
    if na < max(min_norm, 1e-12) or nb < max(min_norm, 1e-12):
        return math.nan
    cosine = float(np.dot(a, b)) / (na * nb)
    return (1.0 + min(max(cosine, -1.0), 1.0)) / 2.0


def _speed_weighted(agreement: float, speed: float, config: VerifierConfig) -> float:
    """A direction agreement whose disagreement counts in proportion to the reference speed, up
    to ``direction_full_norm``: a robot creeping along may turn freely, a fast one may not."""
    if math.isnan(agreement) or config.direction_full_norm <= 0.0:
        return agreement
    weight = min(1.0, speed / config.direction_full_norm)
    return 1.0 - (1.0 - agreement) * weight


def _motion(chunk: FloatArray, geometry: ChunkGeometryConfig) -> FloatArray:
    return np.asarray(chunk[:, list(geometry.motion_dims)], dtype=np.float64)


def verify(
    candidate: CandidateKind,
    chunk: FloatArray,
    *,
    plan_in_force: FloatArray | None,
    last_action: FloatArray | None = None,
    expected_horizon: int,
    threat: RouterState,
    config: VerifierConfig,
    geometry: ChunkGeometryConfig,
) -> Verification:
    """Eq. 6 for one candidate ``chunk`` (H, D); ``plan_in_force`` is the rest of the chunk being
    executed (its actions not yet run) and ``last_action`` the action executed last, None at the
    first query."""
    array = np.asarray(chunk, dtype=np.float64)
    if array.ndim != 2 or array.shape[0] == 0:
        msg = f"a chunk must be a non-empty (H, D) array, got shape {array.shape}"
        raise ValueError(msg)
    features = chunk_features(array, config=geometry)
    terms: dict[str, float] = dict.fromkeys(TERMS, math.nan)
    motion = _motion(array, geometry)
    steps = np.linalg.norm(motion, axis=1)
    if last_action is not None:
        last = _motion(np.asarray(last_action, dtype=np.float64)[None, :], geometry)[0]
        floor = config.magnitude_floor
        terms["first_direction"] = _speed_weighted(
            _agreement(motion[0], last, config.direction_min_norm),
            float(np.linalg.norm(last)),
            config,
        )
        ratio = (float(steps[0]) + floor) / (float(np.linalg.norm(last)) + floor)
        if config.magnitude_one_sided:
            ratio = max(ratio, 1.0)
        terms["magnitude"] = math.exp(-abs(math.log(ratio)) / config.magnitude_tolerance)
    if plan_in_force is not None and len(plan_in_force) > 0:
        plan_motion = _motion(np.asarray(plan_in_force, dtype=np.float64), geometry)
        planned = plan_motion.sum(axis=0)
        terms["endpoint_direction"] = _speed_weighted(
            _agreement(motion.sum(axis=0), planned, config.direction_min_norm),
            float(np.linalg.norm(planned)) / len(plan_motion),
            config,
        )
    largest = float(steps.max())
    if largest > config.action_envelope:
        envelope_fit = config.action_envelope / largest
        current = terms["magnitude"]
        terms["magnitude"] = envelope_fit * (1.0 if math.isnan(current) else current)
    if not math.isnan(features.roughness):
        terms["smoothness"] = 1.0 - min(max(features.roughness, 0.0), 1.0)
    terms["horizon"] = min(1.0, array.shape[0] / max(expected_horizon, 1))
    if not math.isnan(features.drift):
        terms["drift"] = 1.0 - features.drift
    used = [(w, terms[name]) for w, name in zip(_weights(config), TERMS, strict=True)]
    used = [(w, value) for w, value in used if w > 0.0 and not math.isnan(value)]
    total = sum(w for w, _ in used)
    base = sum(w * value for w, value in used) / total if total > 0.0 else 0.0
    bonus = config.matched_bonus if MATCHED_CANDIDATE.get(threat) is candidate else 0.0
    score = min(max(base + bonus, 0.0), 1.0)
    mode, scale, horizon = verifier_mode(score, config)
    return Verification(
        candidate=candidate,
        score=score,
        terms=MappingProxyType(terms),
        bonus=bonus,
        mode=mode,
        scale_cap=scale,
        horizon_cap=horizon,
    )


def verifier_mode(score: float, config: VerifierConfig) -> tuple[VerifierMode, float, int | None]:
    """The execution mode a score V allows and its caps (lambda_ver, h_ver)."""
    if score >= config.normal_min_score:
        return VerifierMode.NORMAL, 1.0, None
    if score >= config.short_min_score:
        return VerifierMode.SHORT_HORIZON, 1.0, config.short_horizon_steps
    if score >= config.servo_min_score:
        return VerifierMode.SERVO_RECOVERY, config.servo_scale, config.servo_horizon_steps
    return VerifierMode.SAFE_FAILURE, 0.0, 0


def _mode_utility(mode: VerifierMode, config: VerifierConfig) -> float:
    return {
        VerifierMode.NORMAL: config.utility_normal,
        VerifierMode.SHORT_HORIZON: config.utility_short,
        VerifierMode.SERVO_RECOVERY: config.utility_servo,
        VerifierMode.SAFE_FAILURE: -config.safe_failure_penalty,
    }[mode]


def utility(
    verification: Verification, rank: int, threat: RouterState, config: VerifierConfig
) -> float:
    """Selection utility: V_k + mode utility + priority (``rank`` 0 = highest) + threat
    preference (the candidate matched to the threat)."""
    preference = (
        config.threat_preference
        if MATCHED_CANDIDATE.get(threat) is (verification.candidate)
        else 0.0
    )
    return (
        verification.score
        + _mode_utility(verification.mode, config)
        - config.priority_step * rank
        + preference
    )


def select(
    verifications: Sequence[Verification], threat: RouterState, config: VerifierConfig
) -> Verification:
    """The candidate of highest utility; ``verifications`` come in priority order, and a tie
    goes to the earlier one."""
    if not verifications:
        msg = "no candidate to select from"
        raise ValueError(msg)
    best = max(
        range(len(verifications)),
        key=lambda rank: (utility(verifications[rank], rank, threat, config), -rank),
    )
    return verifications[best]


def _first_motion(chunk: FloatArray, steps: int, geometry: ChunkGeometryConfig) -> FloatArray:
    return _motion(np.asarray(chunk, dtype=np.float64)[:steps], geometry)


def chunks_agree(
    a: FloatArray, b: FloatArray, config: VerifierConfig, geometry: ChunkGeometryConfig
) -> bool:
    """Whether two chunks' first ``overlay_compare_steps`` motion actions agree: the cosine of
    their summed displacements at least ``overlay_agree_cosine`` (both at rest also agree) and
    their RMS difference at most ``overlay_agree_rms`` (action units)."""
    steps = config.overlay_compare_steps
    first_a, first_b = _first_motion(a, steps, geometry), _first_motion(b, steps, geometry)
    count = min(len(first_a), len(first_b))
    if count == 0:
        return False
    first_a, first_b = first_a[:count], first_b[:count]
    rms = float(np.sqrt(np.mean((first_a - first_b) ** 2)))
    agreement = _agreement(first_a.sum(axis=0), first_b.sum(axis=0))
    if math.isnan(agreement):
        direction_ok = rms <= config.overlay_agree_rms  # one or both at rest
    else:
        direction_ok = 2.0 * agreement - 1.0 >= config.overlay_agree_cosine
    return direction_ok and rms <= config.overlay_agree_rms


@dataclass(frozen=True, slots=True, kw_only=True)
class OverlayChoice:
    """Which of raw and repaired the overlay rule keeps, and why."""

    candidate: CandidateKind
    reason: str


def overlay_choice(
    *,
    raw: Verification,
    raw_chunk: FloatArray,
    repaired: Verification,
    repaired_chunk: FloatArray,
    reconstruction_quality: float,
    config: VerifierConfig,
    geometry: ChunkGeometryConfig,
) -> OverlayChoice:
    """The overlay rule: keep raw when raw and repaired first motion actions agree; otherwise
    take the repaired chunk only with strong reconstruction (quality at least
    ``overlay_strong_quality``) and a score consistent with raw's (at least raw's minus
    ``overlay_score_tolerance``); raw is the conservative fallback."""
    if chunks_agree(raw_chunk, repaired_chunk, config, geometry):
        return OverlayChoice(candidate=CandidateKind.RAW, reason="raw and repaired agree")
    if reconstruction_quality < config.overlay_strong_quality:
        return OverlayChoice(candidate=CandidateKind.RAW, reason="reconstruction not strong")
    if repaired.score < raw.score - config.overlay_score_tolerance:
        return OverlayChoice(candidate=CandidateKind.RAW, reason="repaired scores below raw")
    return OverlayChoice(candidate=CandidateKind.DEBLENDED, reason="repaired differs, supported")


def apply_envelope(
    chunk: FloatArray, config: VerifierConfig, geometry: ChunkGeometryConfig
) -> FloatArray:
    """The per-policy action envelope: each action's motion part scaled down to at most
    ``action_envelope`` (action units, Euclidean over the motion dims); the rest of the action,
    the gripper included, is unchanged."""
    array = np.array(chunk, dtype=np.float64, copy=True)
    dims = list(geometry.motion_dims)
    norms = np.linalg.norm(array[:, dims], axis=1)
    over = norms > config.action_envelope
    if over.any():
        array[np.ix_(over, dims)] *= (config.action_envelope / norms[over])[:, None]
    return array
