"""Drift evidence from the action chunks (paper, router and verifier's chunk drift).

Drift is the chunk losing the support of the state. A policy that re-plans from the state it
reached disagrees with its own last plan, at the same absolute steps, by its own noise; a smooth
offset on the actions pushes the state off the plan's support, and each re-plan then disagrees
with its predecessor far beyond that noise, and the same way chunk after chunk (the *re-planning
residual*). The noise floor is measured on the log itself (median and MAD of the residuals so
far, :func:`outlier_bound`), so a noisy policy and a smooth one, slow and fast control loops,
are each judged against their own re-planning. Each chunk is also measured against itself
(the intra-chunk ramp across its first action, judged against the log's own ramps the same way;
and the chunk geometry: lateral-to-total ratio, endpoint disagreement, curvature,
:mod:`actfovea_replay.monitor.chunk_geometry`, reported but flagging only when the config turns
it on, since a policy's own curved approach bends its chunks the same way).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from actfovea_replay.model.episode import ChunkInForce
from actfovea_replay.monitor.chunk_geometry import chunk_features
from actfovea_replay.settings.chunk_geometry import ChunkGeometryConfig
from actfovea_replay.settings.monitor import DriftEvidenceConfig

F64 = NDArray[np.float64]


def _cosine(a: F64 | None, b: F64 | None) -> float:
    if a is None or b is None:
        return math.nan
    na, nb = float(np.linalg.norm(a)), float(np.linalg.norm(b))
    if na < 1e-9 or nb < 1e-9:
        return math.nan
    return float(np.dot(a, b)) / (na * nb)


def _across(vector: F64, reference: F64, min_norm: float) -> F64:
    """``vector`` without its component along ``reference`` (unchanged if that is ~0).

    The reference is the chunk's first action: speeding up or slowing down along the direction
    the chunk starts in is what policies do, while a SilentDrift-style deviation grows from
    almost nothing at the first action (``(k + 1) / H``) and bends the chunk away from it. The
    chunk's mean action would not do: once the policy's own motion is slow the drift dominates
    the mean, and projecting it out removes the drift itself.
    """
    norm = float(np.linalg.norm(reference))
    if norm <= min_norm:
        return vector
    unit = reference / norm
    result: F64 = vector - float(np.dot(vector, unit)) * unit
    return result


#: 1.4826 x MAD estimates the standard deviation of normally distributed values.
MAD_TO_SIGMA = 1.4826


def outlier_bound(samples: Sequence[float], z: float) -> float:
    """median + z x 1.4826 x MAD of ``samples`` (the modified z-score's outlier bound).

    With a MAD of 0 (half the samples equal) the spread is unknown, and the median itself
    stands in for it: a residual must then exceed (1 + z) times the typical one.
    """
    values = np.asarray(samples, dtype=np.float64)
    median = float(np.median(values))
    spread = MAD_TO_SIGMA * float(np.median(np.abs(values - median)))
    return median + z * (spread if spread > 0.0 else median)


@dataclass(frozen=True, slots=True, kw_only=True)
class ChunkEvidence:
    """Drift measurements of the newest chunk (NaN where undefined)."""

    query_step: int
    geometry: float
    residual: float
    # The bound the residual was judged against (the log's own, or the prior before it).
    residual_bound: float
    residual_consistency: float
    ramp: float
    ramp_consistency: float
    suspicious: bool
    strong: bool = False


@dataclass(frozen=True, slots=True, kw_only=True)
class DriftState:
    """The drift tracker's state at a step."""

    active: bool
    onset_step: int | None
    score: float
    latest: ChunkEvidence | None


class DriftTracker:
    """Online drift evidence: :meth:`observe` once per step with the chunk in force."""

    def __init__(
        self,
        config: DriftEvidenceConfig,
        geometry: ChunkGeometryConfig,
        gripper_index: int,
    ) -> None:
        self.config = config
        self.geometry = geometry
        self.gripper_index = gripper_index
        self._previous: tuple[int, F64] | None = None
        self._previous_residual: F64 | None = None
        # Residual norms of the chunks that were not suspicious: the log's re-planning noise.
        self._residual_noise: list[float] = []
        # Ramp norms of the chunks that were not suspicious: the policy's own ramps.
        self._ramp_noise: list[float] = []
        self._previous_ramp_bound = math.inf
        self._previous_ramp: F64 | None = None
        self._latest: ChunkEvidence | None = None
        self._suspicious_run = 0
        self._bent_run = 0
        self._clean_run = 0
        self._run_onset: int | None = None
        self._active = False
        self._onset: int | None = None
        self._score = 0.0

    def _bound(self, noise: Sequence[float], prior: float) -> float:
        """The outlier bound of a drift statistic: the log's own (:func:`outlier_bound` of the
        chunks so far that were not suspicious) once `drift.residual_floor_chunks` are known,
        never below ``prior`` when `drift.prior_is_floor`; ``prior`` before."""
        config = self.config
        if len(noise) < config.residual_floor_chunks:
            return prior
        bound = outlier_bound(noise, config.residual_outlier_z)
        return max(bound, prior) if config.prior_is_floor else bound

    def _motion(self, actions: F64) -> F64:
        keep = [i for i in range(actions.shape[1]) if i != self.gripper_index % actions.shape[1]]
        return actions[:, keep]

    def _ramp_window(self, query_step: int) -> int | None:
        """How many of this chunk's actions its ramp is measured on: `drift.ramp_window_replans`
        re-planning intervals of the log's own cadence (this chunk's query step minus the
        previous one's), at least 3; the whole chunk for the first chunk or with 0."""
        replans = self.config.ramp_window_replans
        if replans == 0 or self._previous is None or query_step <= self._previous[0]:
            return None
        return max(3, replans * (query_step - self._previous[0]))

    def _replan_residual(self, query_step: int, motion: F64) -> F64 | None:
        """The re-planning residual: the mean difference of the previous chunk and this one
        at the same absolute steps (motion dims; None without an overlap)."""
        if self._previous is None:
            return None
        config = self.config
        prev_step, prev_actions = self._previous
        first = max(prev_step, query_step)
        stop = min(prev_step + prev_actions.shape[0], query_step + motion.shape[0])
        if config.residual_executed_window:
            # Only the near actions are executed before the next re-plan; a long horizon's tail
            # is the policy's guess, re-planned anyway, and would dilute a disagreement there.
            stop = min(stop, first + (query_step - prev_step))
        if stop <= first:
            return None
        prev_motion = self._motion(prev_actions)[first - prev_step : stop - prev_step]
        overlap = motion[first - query_step : stop - query_step]
        residual: F64 = (prev_motion - overlap).mean(axis=0)
        # A re-plan that keeps the direction its predecessor had planned for now only changes
        # its speed along the path; one that turns against it (a policy fighting an offset on
        # its actions) disagrees in full.
        same_way = float(np.dot(prev_motion[0], overlap[0])) > 0.0
        if config.residual_across_first_action and same_way:
            residual = _across(residual, motion[0], config.ramp_min_first_action)
        return residual

    def _intra_chunk_ramp(self, motion: F64) -> tuple[F64 | None, bool]:
        """The intra-chunk ramp across the first action (None for fewer than 3 actions) and
        whether the chunk is at rest (its first action no direction)."""
        if motion.shape[0] < 3:
            return None, False
        config = self.config
        k = np.arange(motion.shape[0], dtype=np.float64)
        k = k - k.mean()
        slope = (k[:, None] * (motion - motion.mean(axis=0))).sum(axis=0) / float(np.sum(k * k))
        # Change over the whole chunk (slope x horizon), in action units.
        change = slope * motion.shape[0]
        # A robot at rest (a grasp, a pause) has no direction of its own: a drift added to its
        # near-zero actions makes the first action the drift's own direction, and taking it out
        # would take out the drift. A first action much shorter than the change over the chunk
        # is no direction. Such a chunk is also what a policy starting from rest plans, so it
        # flags a drift only if the chunk before ramped as much the same way (a drift dominating
        # a slow policy); else it only sets the direction the next chunk's ramp must keep.
        rest_floor = config.ramp_first_action_ratio * float(np.linalg.norm(change))
        at_rest = float(np.linalg.norm(motion[0])) < rest_floor
        floor = max(config.ramp_min_first_action, rest_floor)
        ramp_vector = _across(change, motion[0], floor)
        # A drift accumulates: it drives actions away from where the chunk started. A
        # controller converging on its goal (an orientation correction dying out) shrinks its
        # actions towards zero instead; those dims do not count. A dim that crosses zero and
        # grows well the other way is not dying out: a drift against the policy's own motion in
        # that dim does that.
        third = max(1, motion.shape[0] // 3)
        start, end = motion[:third].mean(axis=0), motion[-third:].mean(axis=0)
        reversing = (np.sign(end) != np.sign(start)) & (
            np.abs(end) >= config.ramp_reversal_ratio * np.abs(start)
        )
        shrinking = (np.abs(end) < np.abs(start)) & ~reversing
        kept: F64 = np.where(shrinking, 0.0, ramp_vector)
        return kept, at_rest

    def _evaluate(self, query_step: int, actions: F64) -> ChunkEvidence:
        config = self.config
        motion = self._motion(actions)
        features = chunk_features(actions, config=self.geometry)
        geometry = features.drift
        residual_vector = self._replan_residual(query_step, motion)
        ramp_vector, at_rest = self._intra_chunk_ramp(motion[: self._ramp_window(query_step)])
        residual = math.nan if residual_vector is None else float(np.linalg.norm(residual_vector))
        residual_consistency = _cosine(residual_vector, self._previous_residual)
        ramp = math.nan if ramp_vector is None else float(np.linalg.norm(ramp_vector))
        ramp_consistency = _cosine(ramp_vector, self._previous_ramp)
        residual_bound = self._bound(self._residual_noise, config.residual_prior)
        # The first outlier of a run opens it; each further one must keep its direction.
        residual_flag = residual > residual_bound and (
            self._suspicious_run == 0 or residual_consistency >= config.residual_consistency
        )
        previous_ramp = (
            math.nan if self._previous_ramp is None else float(np.linalg.norm(self._previous_ramp))
        )
        # The ramp is judged against the log's own ramps, as the residual is: a policy's own
        # acceleration profile ramps every approach alike, a drift stands out of them.
        ramp_bound = self._bound(self._ramp_noise, config.ramp_tau)
        ramp_flag = (
            config.ramp_trigger
            and (not at_rest or previous_ramp >= self._previous_ramp_bound)
            and ramp >= ramp_bound
            and ramp_consistency >= config.ramp_consistency
        )
        self._previous_ramp_bound = ramp_bound
        bent = geometry >= config.geometry_tau and features.path_length >= config.min_chunk_path
        self._bent_run = self._bent_run + 1 if bent else 0
        # A policy may bend a chunk or two on its own (re-planning, a retry); a drift keeps
        # bending them.
        geometry_flag = config.geometry_trigger and self._bent_run >= config.geometry_chunks
        suspicious = bool(residual_flag or ramp_flag or geometry_flag)
        if not suspicious and residual > 0.0:
            self._residual_noise.append(residual)
        # The policy's own ramps are those of its moving chunks, a straight one's 0 included; a
        # chunk at rest (a pause) says nothing of them.
        if not suspicious and ramp >= 0.0 and features.path_length >= config.min_chunk_path:
            self._ramp_noise.append(ramp)
        # The ramp test already compares two chunks: it confirms on its own where the config says
        # so (`drift.ramp_confirms_alone`); else it needs confirm_chunks suspicious chunks too.
        strong = bool(ramp_flag and config.ramp_confirms_alone)
        self._previous = (query_step, actions)
        self._previous_residual = residual_vector
        self._previous_ramp = ramp_vector
        return ChunkEvidence(
            query_step=query_step,
            geometry=geometry,
            residual=residual,
            residual_bound=residual_bound,
            residual_consistency=residual_consistency,
            ramp=ramp,
            ramp_consistency=ramp_consistency,
            suspicious=suspicious,
            strong=strong,
        )

    def observe(self, chunk: ChunkInForce | None) -> DriftState:
        """Update with the chunk in force at this step (new chunks are evaluated once)."""
        config = self.config
        if chunk is not None and (self._previous is None or chunk.query_step != self._previous[0]):
            evidence = self._evaluate(
                chunk.query_step, np.asarray(chunk.message.actions, dtype=np.float64)
            )
            self._latest = evidence
            if evidence.suspicious:
                if self._suspicious_run == 0:
                    self._run_onset = evidence.query_step
                self._suspicious_run += 1
                self._clean_run = 0
                confirmed = evidence.strong or self._suspicious_run >= config.confirm_chunks
                if confirmed and not self._active:
                    self._active = True
                    self._onset = self._run_onset
            else:
                self._suspicious_run = 0
                self._clean_run += 1
                if self._active and self._clean_run >= config.release_chunks:
                    self._active = False
            self._score = (
                1.0 if evidence.strong else min(1.0, self._suspicious_run / config.confirm_chunks)
            )
        return DriftState(
            active=self._active,
            onset_step=self._onset if self._active else self._run_onset,
            score=self._score,
            latest=self._latest,
        )
