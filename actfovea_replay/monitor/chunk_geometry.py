"""Geometry of action chunks: drift evidence (monitor) and the chunk terms of the verifier (Eq. 6).

Paper, "Consistency-Guided Recovery and Action Verification": the verifier "excludes the final
gripper dimension and measures first-action direction, endpoint direction, motion magnitude,
smoothness, horizon, and chunk drift", and "Chunk drift combines the lateral-to-total
displacement ratio, endpoint-direction disagreement, and path curvature". The router's drift
evidence (Sec. "Action-Conditioned Foveation and Consistency Monitoring") uses the same chunk
geometry plus the disagreement between overlapping consecutive chunks at the same absolute times.

A chunk A_t = [a_t,0 .. a_t,H-1] (Eq. 1) of delta actions is integrated into a path of H + 1
points over its motion dims (:func:`chunk_path`); the scores below are functions of that path or
of the actions. Every score is NaN, not noise, when the motion is too small to define it (a robot
at rest), and NaN for non-finite input; none raises or warns on zero chunks.

Definitions (all invariant to rotations of the motion dims; ratios and angles also to uniform
scaling, as long as the motion stays above the minimum lengths):

* ``lateral_ratio``: max distance of a path point from the start-end chord *segment*, divided by
  the path length. 0 for a straight chunk, at most 0.5 (a point at distance d needs a path of
  length >= 2 d), and defined when the chunk returns to its start.
* ``curvature``: mean turning angle [rad, 0..pi] between consecutive steps, over the steps whose
  length is at least ``min_step_length`` (shorter steps are dropped, so a pause mid-chunk does not
  hide the turn around it).
* ``direction_disagreement``: (1 - cos) / 2 in [0, 1] (0 same direction, 0.5 orthogonal,
  1 opposite).
* ``roughness`` (the smoothness penalty): ||second difference of the actions|| / (4 ||actions||)
  in [0, 1] (0 for constant or linearly ramping actions; 4 bounds the second-difference
  operator's norm).
* ``overlap_disagreement``: between two consecutive chunks over the absolute steps both cover, the
  mean of their normalized RMS difference and the direction disagreement of their summed
  displacement (both in [0, 1]).

Pure numpy: no I/O, no state.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from actfovea_replay.settings.chunk_geometry import (
    DEFAULT_MIN_PATH_LENGTH,
    DEFAULT_MIN_STEP_LENGTH,
    DEFAULT_MOTION_DIMS,
    ChunkGeometryConfig,
)

FloatArray = NDArray[np.float64]

MotionDims = slice | Sequence[int]


# ------------------------------------------------------------------------------ the path


def _as_actions(actions: ArrayLike) -> FloatArray:
    array = np.asarray(actions, dtype=np.float64)
    if array.ndim != 2:
        msg = f"expected an (H, D) action chunk, got shape {array.shape}"
        raise ValueError(msg)
    return array


def _dims(motion_dims: MotionDims, width: int, gripper_dim: int | None) -> list[int]:
    """Resolve ``motion_dims`` against D = ``width``; refuse the gripper dim."""
    if isinstance(motion_dims, slice):
        dims = list(range(width))[motion_dims]
    else:
        dims = [int(d) for d in motion_dims]
    if not dims:
        msg = "no motion dims selected"
        raise ValueError(msg)
    resolved = []
    for d in dims:
        if not -width <= d < width:
            msg = f"motion dim {d} out of range for {width}-D actions"
            raise ValueError(msg)
        resolved.append(d % width)
    if gripper_dim is not None and -width <= gripper_dim < width:
        gripper = gripper_dim % width
        if gripper in resolved:
            msg = f"motion dims {dims} include the gripper dim {gripper_dim}"
            raise ValueError(msg)
    return resolved


def _motion(actions: FloatArray, dims: MotionDims | None, gripper_dim: int | None) -> FloatArray:
    width = int(actions.shape[1])
    if dims is None:
        if gripper_dim is None or not -width <= gripper_dim < width:
            return actions
        gripper = gripper_dim % width
        return actions[:, [d for d in range(width) if d != gripper]]
    return actions[:, _dims(dims, width, gripper_dim)]


def chunk_path(
    actions: ArrayLike,
    *,
    motion_dims: MotionDims = DEFAULT_MOTION_DIMS,
    scale: float = 1.0,
    start: ArrayLike | None = None,
) -> FloatArray:
    """The (H + 1, k) path of an (H, D) chunk of delta actions over its k motion dims.

    ``path[0]`` is ``start`` (origin by default) and ``path[i + 1] = path[i] + scale *
    actions[i, motion_dims]``. ``motion_dims`` is a slice or a sequence of indices.
    """
    array = _as_actions(actions)
    steps = array[:, _dims(motion_dims, int(array.shape[1]), None)] * float(scale)
    origin = np.zeros(steps.shape[1]) if start is None else np.asarray(start, dtype=np.float64)
    if origin.shape != (steps.shape[1],):
        msg = f"start must have {steps.shape[1]} values, got shape {origin.shape}"
        raise ValueError(msg)
    path: FloatArray = np.vstack([origin[None, :], origin[None, :] + np.cumsum(steps, axis=0)])
    return path


def _as_path(path: ArrayLike) -> FloatArray:
    array = np.asarray(path, dtype=np.float64)
    if array.ndim != 2 or array.shape[0] < 1 or array.shape[1] < 1:
        msg = f"expected an (N >= 1, k >= 1) path, got shape {array.shape}"
        raise ValueError(msg)
    return array


def path_length(path: ArrayLike) -> float:
    """Total length of the polyline (NaN for non-finite input)."""
    points = _as_path(path)
    if not np.all(np.isfinite(points)):
        return math.nan
    return float(np.linalg.norm(np.diff(points, axis=0), axis=1).sum())


def lateral_ratio(path: ArrayLike, *, min_path_length: float = DEFAULT_MIN_PATH_LENGTH) -> float:
    """Max distance of a path point from the start-end chord segment / path length, in [0, 0.5].

    The paper's "lateral-to-total displacement ratio": 0 for a straight chunk, larger the more
    the chunk bends away from its chord. NaN when the path is shorter than ``min_path_length``.
    """
    points = _as_path(path)
    total = path_length(points)
    if not total >= max(min_path_length, 1e-300):
        return math.nan
    start, end = points[0], points[-1]
    chord = end - start
    chord2 = float(chord @ chord)
    rel = points - start
    if chord2 > 0.0:
        t = np.clip(rel @ chord / chord2, 0.0, 1.0)
        rel = rel - t[:, None] * chord[None, :]
    lateral = float(np.linalg.norm(rel, axis=1).max())
    return min(lateral / total, 0.5)


def _unit_rows(vectors: FloatArray) -> FloatArray:
    norms = np.linalg.norm(vectors, axis=1, keepdims=True)
    units: FloatArray = vectors / norms
    return units


def _angle_between_units(u: FloatArray, v: FloatArray) -> FloatArray:
    """Row-wise angle between unit vectors, 2 atan2(|u - v|, |u + v|) (exact near 0 and pi)."""
    angle: FloatArray = 2.0 * np.arctan2(
        np.linalg.norm(u - v, axis=-1), np.linalg.norm(u + v, axis=-1)
    )
    return angle


def curvature(path: ArrayLike, *, min_step_length: float = DEFAULT_MIN_STEP_LENGTH) -> float:
    """Mean turning angle per step [rad], in [0, pi]; NaN when fewer than two steps qualify.

    Steps shorter than ``min_step_length`` are dropped first; the angle is taken between each
    remaining step and the next remaining one. 0 for a straight chunk, pi / 2 for a right angle.
    """
    points = _as_path(path)
    if not np.all(np.isfinite(points)):
        return math.nan
    steps = np.diff(points, axis=0)
    lengths = np.linalg.norm(steps, axis=1)
    steps = steps[lengths >= max(min_step_length, 1e-300)]
    if len(steps) < 2:
        return math.nan
    units = _unit_rows(steps)
    return float(_angle_between_units(units[:-1], units[1:]).mean())


def _direction(vector: FloatArray, min_norm: float) -> FloatArray:
    norm = float(np.linalg.norm(vector))
    if not (math.isfinite(norm) and norm >= max(min_norm, 1e-300)):
        return np.full(vector.shape, math.nan)
    unit: FloatArray = vector / norm
    return unit


def endpoint_direction(path: ArrayLike, *, min_norm: float = DEFAULT_MIN_PATH_LENGTH) -> FloatArray:
    """Unit vector from the path's start to its end; all NaN when shorter than ``min_norm``."""
    points = _as_path(path)
    return _direction(points[-1] - points[0], min_norm)


def first_direction(
    path: ArrayLike, *, steps: int = 1, min_norm: float = DEFAULT_MIN_PATH_LENGTH
) -> FloatArray:
    """Unit vector of the first ``steps`` actions' displacement (the first-action direction).

    All NaN when that displacement is shorter than ``min_norm`` or the path has no step.
    """
    points = _as_path(path)
    if steps < 1:
        msg = f"steps must be >= 1, got {steps}"
        raise ValueError(msg)
    if points.shape[0] < 2:
        return np.full(points.shape[1], math.nan)
    last = min(steps, points.shape[0] - 1)
    return _direction(points[last] - points[0], min_norm)


def direction_disagreement(
    u: ArrayLike, v: ArrayLike, *, min_norm: float = DEFAULT_MIN_PATH_LENGTH
) -> float:
    """(1 - cos(u, v)) / 2 in [0, 1]; NaN when either norm is below ``min_norm`` or non-finite.

    For unit vectors (e.g. from :func:`endpoint_direction`) any ``min_norm`` <= 1 only filters
    the NaN of undefined directions.
    """
    a = np.asarray(u, dtype=np.float64).reshape(-1)
    b = np.asarray(v, dtype=np.float64).reshape(-1)
    if a.shape != b.shape:
        msg = f"direction vectors differ in shape: {a.shape} vs {b.shape}"
        raise ValueError(msg)
    ua = _direction(a, min_norm)
    ub = _direction(b, min_norm)
    if not (np.all(np.isfinite(ua)) and np.all(np.isfinite(ub))):
        return math.nan
    angle = float(_angle_between_units(ua, ub))
    return min(max((1.0 - math.cos(angle)) / 2.0, 0.0), 1.0)


def roughness(
    actions: ArrayLike,
    *,
    motion_dims: MotionDims | None = DEFAULT_MOTION_DIMS,
    gripper_dim: int | None = -1,
    min_path_length: float = DEFAULT_MIN_PATH_LENGTH,
) -> float:
    """The smoothness penalty ||Delta^2 a|| / (4 ||a||) over the motion dims, in [0, 1].

    Frobenius norms over the chunk; 0 for constant or linearly ramping actions, 1 only for
    alternating ones. NaN for fewer than 3 actions or a path shorter than ``min_path_length``.
    ``motion_dims=None`` takes every dim but the gripper.
    """
    array = _motion(_as_actions(actions), motion_dims, gripper_dim)
    if array.shape[0] < 3 or not np.all(np.isfinite(array)):
        return math.nan
    if float(np.linalg.norm(array, axis=1).sum()) < max(min_path_length, 1e-300):
        return math.nan
    second = array[2:] - 2.0 * array[1:-1] + array[:-2]
    return min(float(np.linalg.norm(second)) / (4.0 * float(np.linalg.norm(array))), 1.0)


# -------------------------------------------------------------------- consecutive chunks


@dataclass(frozen=True, slots=True, kw_only=True)
class OverlapMetrics:
    """Two consecutive chunks compared over the absolute steps both cover.

    ``steps`` is the overlap length (0: none); ``rms`` is ||B - A|| / (2 sqrt((||A||^2 +
    ||B||^2) / 2)) over the overlap rows A (previous chunk) and B (current chunk), in [0, 1];
    ``direction`` the direction disagreement of their summed displacements; ``disagreement`` the
    mean of the two (either alone when the other is NaN). All NaN without overlap or when the
    motion in the overlap is below the minimum length.
    """

    steps: int
    rms: float
    direction: float
    disagreement: float


NO_OVERLAP = OverlapMetrics(steps=0, rms=math.nan, direction=math.nan, disagreement=math.nan)


def overlap_metrics(
    prev_actions: ArrayLike,
    prev_query_step: int,
    actions: ArrayLike,
    query_step: int,
    *,
    motion_dims: MotionDims | None = None,
    gripper_dim: int | None = -1,
    min_norm: float = DEFAULT_MIN_PATH_LENGTH,
    min_overlap_steps: int = 1,
) -> OverlapMetrics:
    """Compare chunk ``actions`` queried at ``query_step`` with the previous chunk.

    The previous chunk covers absolute steps ``prev_query_step .. prev_query_step + H' - 1``, the
    current one ``query_step .. query_step + H - 1``; rows at the same absolute step are compared
    over ``motion_dims`` (None: every dim but the gripper). A smooth plan re-queried along its
    own execution agrees with itself (0); a drift that grows along the chunk (SilentDrift) shifts
    the re-queried rows against the old ones.
    """
    prev = _as_actions(prev_actions)
    cur = _as_actions(actions)
    if prev.shape[1] != cur.shape[1]:
        msg = f"chunks differ in action size: {prev.shape[1]} vs {cur.shape[1]}"
        raise ValueError(msg)
    first = max(prev_query_step, query_step)
    stop = min(prev_query_step + prev.shape[0], query_step + cur.shape[0])
    count = stop - first
    if count < max(min_overlap_steps, 1):
        return NO_OVERLAP
    a = _motion(prev[first - prev_query_step : stop - prev_query_step], motion_dims, gripper_dim)
    b = _motion(cur[first - query_step : stop - query_step], motion_dims, gripper_dim)
    if not (np.all(np.isfinite(a)) and np.all(np.isfinite(b))):
        return OverlapMetrics(steps=count, rms=math.nan, direction=math.nan, disagreement=math.nan)
    scale = math.sqrt((float(np.sum(a * a)) + float(np.sum(b * b))) / 2.0)
    # Compare the motion of the overlap to the minimum length as a path would: per-row norms.
    motion = max(float(np.linalg.norm(a, axis=1).sum()), float(np.linalg.norm(b, axis=1).sum()))
    if motion >= max(min_norm, 1e-300) and scale > 0.0:
        rms = min(float(np.linalg.norm(b - a)) / (2.0 * scale), 1.0)
    else:
        rms = math.nan
    direction = direction_disagreement(a.sum(axis=0), b.sum(axis=0), min_norm=min_norm)
    parts = [value for value in (rms, direction) if not math.isnan(value)]
    disagreement = sum(parts) / len(parts) if parts else math.nan
    return OverlapMetrics(steps=count, rms=rms, direction=direction, disagreement=disagreement)


def overlap_disagreement(
    prev_actions: ArrayLike,
    prev_query_step: int,
    actions: ArrayLike,
    query_step: int,
    *,
    motion_dims: MotionDims | None = None,
    gripper_dim: int | None = -1,
    min_norm: float = DEFAULT_MIN_PATH_LENGTH,
    min_overlap_steps: int = 1,
) -> float:
    """The ``disagreement`` of :func:`overlap_metrics`, in [0, 1]; NaN without overlap."""
    return overlap_metrics(
        prev_actions,
        prev_query_step,
        actions,
        query_step,
        motion_dims=motion_dims,
        gripper_dim=gripper_dim,
        min_norm=min_norm,
        min_overlap_steps=min_overlap_steps,
    ).disagreement


# ------------------------------------------------------------------------ one chunk's features


@dataclass(frozen=True, slots=True, kw_only=True, eq=False)
class ChunkFeatures:
    """Geometry of one action chunk, gripper excluded (the verifier's chunk terms, Eq. 6).

    Lengths are in path units (actions x scale). NaN marks a score the motion is too small (or
    the chunk too short) to define. ``drift`` is the paper's chunk drift: the weighted mean of
    ``lateral_ratio / 0.5``, ``endpoint_disagreement`` and ``curvature / pi`` (the available
    ones), in [0, 1].
    """

    horizon: int
    path_length: float
    chord_length: float
    # Motion magnitude: mean step length (path length / horizon).
    magnitude: float
    lateral_ratio: float  # [0, 0.5]
    curvature: float  # [0, pi] rad
    # Disagreement of the first-action direction with the endpoint direction, [0, 1].
    endpoint_disagreement: float
    # The smoothness penalty, [0, 1] (see :func:`roughness`).
    roughness: float
    drift: float  # [0, 1]
    first_direction: FloatArray = field(repr=False)
    endpoint_direction: FloatArray = field(repr=False)
    # Overlap with the previous chunk (NO_OVERLAP when none was given).
    overlap: OverlapMetrics = NO_OVERLAP

    @property
    def overlap_disagreement(self) -> float:
        """The overlap disagreement with the previous chunk, [0, 1]; NaN without one."""
        return self.overlap.disagreement


def chunk_drift(
    lateral: float, endpoint: float, curve: float, config: ChunkGeometryConfig
) -> float:
    """Chunk drift: weighted mean of lateral / 0.5, endpoint disagreement and curvature / pi."""
    terms = (
        (config.drift_lateral_weight, lateral / 0.5),
        (config.drift_endpoint_weight, endpoint),
        (config.drift_curvature_weight, curve / math.pi),
    )
    used = [(w, v) for w, v in terms if w > 0.0 and not math.isnan(v)]
    total = sum(w for w, _ in used)
    if total <= 0.0:
        return math.nan
    return min(max(sum(w * v for w, v in used) / total, 0.0), 1.0)


def chunk_features(
    actions: ArrayLike,
    prev: ArrayLike | None = None,
    *,
    query_step: int = 0,
    prev_query_step: int | None = None,
    scale: float = 1.0,
    config: ChunkGeometryConfig | None = None,
) -> ChunkFeatures:
    """The :class:`ChunkFeatures` of an (H, D) chunk queried at ``query_step``.

    ``prev`` is the previous chunk, queried at ``prev_query_step`` (required with ``prev``), for
    the overlap disagreement; ``scale`` maps actions to path units (e.g. ``position_scale_m``).
    """
    cfg = config or ChunkGeometryConfig()
    array = _as_actions(actions)
    _dims(cfg.motion_dims, int(array.shape[1]), cfg.gripper_dim)
    path = chunk_path(array, motion_dims=cfg.motion_dims, scale=scale)
    length = path_length(path)
    chord = float(np.linalg.norm(path[-1] - path[0]))
    horizon = int(array.shape[0])
    lateral = lateral_ratio(path, min_path_length=cfg.min_path_length)
    curve = curvature(path, min_step_length=cfg.min_step_length)
    first = first_direction(path, steps=cfg.first_steps, min_norm=cfg.min_path_length)
    end = endpoint_direction(path, min_norm=cfg.min_path_length)
    endpoint = direction_disagreement(first, end, min_norm=0.5)
    overlap = NO_OVERLAP
    if prev is not None:
        if prev_query_step is None:
            msg = "prev_query_step is required with prev"
            raise ValueError(msg)
        overlap = overlap_metrics(
            np.asarray(prev, dtype=np.float64) * float(scale),
            prev_query_step,
            array * float(scale),
            query_step,
            motion_dims=cfg.overlap_dims,
            gripper_dim=cfg.gripper_dim,
            min_norm=cfg.min_path_length,
            min_overlap_steps=cfg.min_overlap_steps,
        )
    return ChunkFeatures(
        horizon=horizon,
        path_length=length,
        chord_length=chord if math.isfinite(chord) else math.nan,
        magnitude=length / horizon if horizon > 0 else math.nan,
        lateral_ratio=lateral,
        curvature=curve,
        endpoint_disagreement=endpoint,
        roughness=roughness(
            array * float(scale),
            motion_dims=cfg.motion_dims,
            gripper_dim=cfg.gripper_dim,
            min_path_length=cfg.min_path_length,
        ),
        drift=chunk_drift(lateral, endpoint, curve, cfg),
        first_direction=first,
        endpoint_direction=end,
        overlap=overlap,
    )
