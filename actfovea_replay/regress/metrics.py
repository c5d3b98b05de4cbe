"""Detection metrics of detectors over a labelled corpus (pure: no file is read here).

A *detector* gives, per log, a set of findings (:class:`Span`: type, first and last step,
confidence) and optionally a per-step score (ActFovea's risk :math:`R_t`, paper Eq.
``eq:risk-score``). A *case* is one log with its ground truth reduced to a :class:`TruthWindow`.
:func:`evaluate` scores every detector on every case and aggregates per disturbance type and
overall; :func:`format_metrics` renders the result as Markdown tables.

Definitions (steps are 0-based control steps, intervals inclusive on both ends):

* **Truth window** (:func:`truth_window`): overlay, delay and freeze cover ``onset_step`` to
  ``end_step - 1`` (the truth's ``end_step`` is exclusive: the first clean step again) or to the
  log's last step; drift covers the steps executed from a drifted chunk, ``min(chunk_steps)`` to
  ``max(chunk_steps) + replan_steps - 1`` (``bench/detection.py``'s ``drift_window``). Both are
  clipped to the log. A disturbed log whose window is empty (the onset past the log's end, or a
  drift that changed no chunk) is *unobservable*: it is counted apart and is no positive.
* **Hit**: a finding of the log's true type whose steps overlap the truth window
  (``start <= w1`` and ``end >= w0``), as ``bench/detection.py`` scores drift; a finding that starts
  and ends before the onset (``end < w0``), or after the window, is a false alarm, not a hit.
* **Episode level**, per type T: positives are the observable logs of type T; ``TPR`` = positives
  with a hit / positives; ``exclusive TPR`` also requires no finding of another type in the log
  (the detection rate of ``bench/detection.py``, with the overlap added); ``FPR`` = clean logs
  (truth type ``none``) with a finding of type T / clean logs; ``precision`` = logs with a hit /
  logs with any finding of type T (of any truth: clean, other types, a T log whose T findings all
  miss the window); ``F1`` = 2PR / (P + R). Overall (``all``): positives are all observable
  disturbed logs, a hit must be of the log's own type, ``FPR`` counts clean logs with any finding
  and ``precision`` = logs with a hit / logs with any finding.
* **Step level**: predicted steps of T = the union of the T findings' steps, in every log; truth
  steps = the window's steps in T logs; ``step precision`` = predicted steps inside the window of
  a T log / predicted steps, ``step recall`` = the same count / truth steps. Overall: the union of
  all findings, and a truth step counts as found only under a finding of the log's true type.
* **Latency** of a detected log: the start of its earliest hitting finding minus the window start
  (the onset; for drift the first drifted step), in steps and in ms (the difference of the two
  steps' ``t_ns``). It is negative when the hitting finding starts before the onset and reaches
  into the window (allowed: it overlaps the disturbance). Mean, median and p95 (numpy
  ``percentile``, linear) over the detected logs.
* **AUROC** of the per-step score: positive steps = the window steps of disturbed logs (of type T
  for a type's row), negative steps = every step of every clean log; steps of disturbed logs
  outside their window and NaN scores are left out. The Mann-Whitney statistic with ties counted
  1/2 (:func:`auroc`).
* **Confusion matrix** (per detector, episode level): rows the true type (``none`` included),
  columns the predicted type: the type of the log's highest-confidence finding (ties: the longer,
  then the earlier, then the first in :data:`FINDING_TYPES`), ``none`` without a finding. It
  ignores the window: a false alarm before the onset predicts its type.

Every rate whose denominator is 0 is ``None`` (printed ``-``), never a 0/0 error: no positives
give TPR ``None``, no detection gives precision ``None``, an empty corpus gives all ``None``.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Final

import numpy as np
from numpy.typing import NDArray

from actfovea_replay.jsonready import json_ready as plain_json
from actfovea_replay.jsonready import round_float as rounded

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]
BoolArray = NDArray[np.bool_]
ArrayLikeFloat = Sequence[float] | FloatArray

FINDING_TYPES: Final[tuple[str, ...]] = ("overlay", "delay", "freeze", "drift")
"""The finding types (the monitor router's threat states, ``actfovea audit --fail-on``)."""
CLEAN: Final = "none"
"""The truth type of a clean log (``GroundTruth.type``) and the predicted type without finding."""
TRUE_TYPES: Final[tuple[str, ...]] = (*FINDING_TYPES, CLEAN)
"""Rows and columns of the confusion matrix."""
OVERALL: Final = "all"
"""The row that aggregates every disturbance type."""
ROW_TYPES: Final[tuple[str, ...]] = (*FINDING_TYPES, OVERALL)
"""The rows of every detector's table, in order."""
LATENCY_PERCENTILE: Final = 95.0
"""The tail percentile of the detection latency (numpy ``percentile``, linear interpolation)."""
SIGNIFICANT_DIGITS: Final = 6
"""Significant digits of every float in :meth:`MetricsReport.to_dict`."""
NS_PER_MS: Final = 1_000_000
"""Nanoseconds per millisecond."""
METRICS_VERSION: Final = 1
"""Version of the :meth:`MetricsReport.to_dict` layout."""


# -- inputs ------------------------------------------------------------------------------------


@dataclass(frozen=True, slots=True, kw_only=True)
class Span:
    """One finding as it is scored: its type, its first and last step (inclusive), confidence."""

    type: str
    start_step: int
    end_step: int
    confidence: float = 1.0
    cameras: tuple[str, ...] = ()

    @property
    def steps(self) -> int:
        """How many steps the finding covers."""
        return max(0, self.end_step - self.start_step + 1)


@dataclass(frozen=True, slots=True, kw_only=True)
class TruthWindow:
    """A log's ground truth as it is scored: its type, onset and window (inclusive steps)."""

    type: str
    onset_step: int
    window: tuple[int, int] | None

    @property
    def disturbed(self) -> bool:
        """True unless the log is clean."""
        return self.type != CLEAN


@dataclass(frozen=True, slots=True, kw_only=True, eq=False)
class Detection:
    """What one detector gave on one log: findings and, when it has one, a per-step score.

    ``score`` is (steps,) float64 (NaN: no score at that step), or ``None``.
    """

    findings: tuple[Span, ...]
    score: FloatArray | None = None


@dataclass(frozen=True, slots=True, kw_only=True, eq=False)
class EvaluatedCase:
    """One labelled log: id, truth, step times ((steps,) int64 ns), each detector's output."""

    case_id: str
    log_name: str
    truth: TruthWindow
    t_ns: IntArray
    detections: Mapping[str, Detection]

    @property
    def steps(self) -> int:
        """The log's step count."""
        return int(self.t_ns.shape[0])


def drift_window(
    chunk_steps: Sequence[int], steps: int, replan_steps: int
) -> tuple[int, int] | None:
    """First and last step (inclusive) executed from a drifted chunk; None without any.

    The definition of ``bench/detection.py``: a chunk queried at step s is in force for
    ``replan_steps`` steps (paper Eq. 1 chunks, replanned every ``replan_steps``).
    """
    if not chunk_steps:
        return None
    return min(chunk_steps), min(max(chunk_steps) + replan_steps - 1, steps - 1)


def truth_window(
    truth_type: str,
    *,
    onset_step: int,
    end_step: int | None,
    chunk_steps: Sequence[int],
    steps: int,
    replan_steps: int,
) -> tuple[int, int] | None:
    """The steps (inclusive) a truth disturbs in a log of ``steps`` steps; None: none of them.

    ``end_step`` is exclusive (``GroundTruth.end_step``: the first clean step again).
    """
    if truth_type == CLEAN or steps <= 0:
        return None
    if truth_type == "drift":
        window = drift_window(chunk_steps, steps, replan_steps)
        if window is None:
            return None
        first, last = window
    else:
        first = onset_step
        last = steps - 1 if end_step is None else min(end_step - 1, steps - 1)
    first = max(first, 0)
    return (first, last) if first <= last else None


# -- pure primitives ---------------------------------------------------------------------------


def overlaps(span: Span, window: tuple[int, int] | None) -> bool:
    """Whether ``span`` shares a step with ``window``."""
    return window is not None and span.start_step <= window[1] and span.end_step >= window[0]


def step_mask(spans: Sequence[Span], steps: int) -> BoolArray:
    """(steps,) bool: the steps inside any of ``spans`` (clipped to the log)."""
    mask = np.zeros(steps, dtype=np.bool_)
    for span in spans:
        first, last = max(span.start_step, 0), min(span.end_step, steps - 1)
        if first <= last:
            mask[first : last + 1] = True
    return mask


def window_mask(window: tuple[int, int] | None, steps: int) -> BoolArray:
    """(steps,) bool: the steps of ``window``."""
    mask = np.zeros(steps, dtype=np.bool_)
    if window is not None:
        mask[max(window[0], 0) : max(window[1] + 1, 0)] = True
    return mask


def auroc(positive: ArrayLikeFloat, negative: ArrayLikeFloat) -> float | None:
    """Area under the ROC curve of scores: P(positive > negative) + P(tie) / 2 (Mann-Whitney U).

    Computed from mid-ranks (ties share the average rank) as ``(R_pos - n_pos (n_pos + 1) / 2) /
    (n_pos n_neg)``; NaN scores are dropped; ``None`` when either class is empty.
    """
    pos = np.asarray(positive, dtype=np.float64).ravel()
    neg = np.asarray(negative, dtype=np.float64).ravel()
    pos, neg = pos[~np.isnan(pos)], neg[~np.isnan(neg)]
    if pos.size == 0 or neg.size == 0:
        return None
    values = np.concatenate([pos, neg])
    _, inverse, counts = np.unique(values, return_inverse=True, return_counts=True)
    last_rank = np.cumsum(counts).astype(np.float64)  # 1-based rank of each tie group's last
    mid_rank = last_rank - (counts - 1) / 2.0
    ranks = mid_rank[inverse.ravel()]
    u = float(ranks[: pos.size].sum()) - pos.size * (pos.size + 1) / 2.0
    return u / (pos.size * neg.size)


def rate(numerator: int, denominator: int) -> float | None:
    """``numerator / denominator``; ``None`` when the denominator is 0."""
    return numerator / denominator if denominator else None


def f1_score(precision: float | None, recall: float | None) -> float | None:
    """2PR / (P + R); ``None`` when either is undefined, 0 when both are 0."""
    if precision is None or recall is None:
        return None
    total = precision + recall
    return 2.0 * precision * recall / total if total > 0.0 else 0.0


@dataclass(frozen=True, slots=True, kw_only=True)
class Stats:
    """Mean, median and p95 of some values; all ``None`` without values."""

    count: int
    mean: float | None
    median: float | None
    p95: float | None

    @classmethod
    def of(cls, values: Sequence[float]) -> Stats:
        """The statistics of ``values`` (p95: numpy ``percentile``, method ``linear``)."""
        if not values:
            return cls(count=0, mean=None, median=None, p95=None)
        array = np.asarray(values, dtype=np.float64)
        return cls(
            count=int(array.size),
            mean=float(np.mean(array)),
            median=float(np.median(array)),
            p95=float(np.percentile(array, LATENCY_PERCENTILE, method="linear")),
        )

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready, rounded."""
        return {
            "count": self.count,
            "mean": round_float(self.mean),
            "median": round_float(self.median),
            "p95": round_float(self.p95),
        }


def predicted_type(findings: Sequence[Span]) -> str:
    """The type of the highest-confidence finding (ties: longer, earlier, type order); or none."""
    if not findings:
        return CLEAN

    def key(span: Span) -> tuple[float, int, int, int]:
        order = FINDING_TYPES.index(span.type) if span.type in FINDING_TYPES else len(FINDING_TYPES)
        return (-span.confidence, -span.steps, span.start_step, order)

    return min(findings, key=key).type


# -- per case ----------------------------------------------------------------------------------


@dataclass(frozen=True, slots=True, kw_only=True)
class CaseOutcome:
    """How one detector fared on one log.

    ``hit`` is ``None`` for a clean or unobservable log; ``false_alarms`` counts the findings that
    hit nothing (every finding of a clean log, a wrong type, or outside the window).
    """

    detector: str
    case_id: str
    log_name: str
    true_type: str
    window: tuple[int, int] | None
    predicted_type: str
    finding_types: tuple[str, ...]
    hit: bool | None
    first_hit_step: int | None
    latency_steps: int | None
    latency_ms: float | None
    false_alarms: int

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready, rounded."""
        return {
            "detector": self.detector,
            "case_id": self.case_id,
            "log": self.log_name,
            "true_type": self.true_type,
            "window": None if self.window is None else list(self.window),
            "predicted_type": self.predicted_type,
            "finding_types": list(self.finding_types),
            "hit": self.hit,
            "first_hit_step": self.first_hit_step,
            "latency_steps": self.latency_steps,
            "latency_ms": round_float(self.latency_ms),
            "false_alarms": self.false_alarms,
        }


def score_case(detector: str, case: EvaluatedCase) -> CaseOutcome:
    """The :class:`CaseOutcome` of ``detector`` on ``case``."""
    detection = case.detections.get(detector, Detection(findings=()))
    findings = detection.findings
    truth = case.truth
    window = truth.window
    hits = [f for f in findings if truth.disturbed and f.type == truth.type and overlaps(f, window)]
    hit: bool | None = None
    if truth.disturbed and window is not None:
        hit = bool(hits)
    first: int | None = None
    latency_steps: int | None = None
    latency_ms: float | None = None
    if hits and window is not None:
        first = min(f.start_step for f in hits)
        latency_steps = first - window[0]
        at = min(max(first, 0), case.steps - 1)
        latency_ms = float(int(case.t_ns[at]) - int(case.t_ns[window[0]])) / NS_PER_MS
    return CaseOutcome(
        detector=detector,
        case_id=case.case_id,
        log_name=case.log_name,
        true_type=truth.type,
        window=window,
        predicted_type=predicted_type(findings),
        finding_types=tuple(sorted({f.type for f in findings})),
        hit=hit,
        first_hit_step=first,
        latency_steps=latency_steps,
        latency_ms=latency_ms,
        false_alarms=len(findings) - len(hits),
    )


# -- aggregation -------------------------------------------------------------------------------


@dataclass(frozen=True, slots=True, kw_only=True)
class TypeMetrics:
    """One detector's figures for one disturbance type (or :data:`OVERALL`); see the module doc."""

    detector: str
    type: str
    positives: int
    unobservable: int
    clean_logs: int
    detected: int
    exclusive: int
    clean_flagged: int
    predicted: int
    tpr: float | None
    exclusive_tpr: float | None
    fpr: float | None
    precision: float | None
    f1: float | None
    step_true_positive: int
    step_predicted: int
    step_truth: int
    step_precision: float | None
    step_recall: float | None
    latency_steps: Stats
    latency_ms: Stats
    auroc: float | None
    auroc_positive_steps: int
    auroc_negative_steps: int

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready, rounded."""
        return {
            "detector": self.detector,
            "type": self.type,
            "logs": {
                "positives": self.positives,
                "unobservable": self.unobservable,
                "clean": self.clean_logs,
                "detected": self.detected,
                "exclusive": self.exclusive,
                "clean_flagged": self.clean_flagged,
                "predicted": self.predicted,
            },
            "tpr": round_float(self.tpr),
            "exclusive_tpr": round_float(self.exclusive_tpr),
            "fpr": round_float(self.fpr),
            "precision": round_float(self.precision),
            "f1": round_float(self.f1),
            "steps": {
                "true_positive": self.step_true_positive,
                "predicted": self.step_predicted,
                "truth": self.step_truth,
                "precision": round_float(self.step_precision),
                "recall": round_float(self.step_recall),
            },
            "latency_steps": self.latency_steps.to_dict(),
            "latency_ms": self.latency_ms.to_dict(),
            "auroc": round_float(self.auroc),
            "auroc_steps": {
                "positive": self.auroc_positive_steps,
                "negative": self.auroc_negative_steps,
            },
        }


@dataclass(frozen=True, slots=True, kw_only=True)
class ConfusionMatrix:
    """Episode-level predicted vs true type: ``counts[row][column]``, labels :data:`TRUE_TYPES`."""

    detector: str
    labels: tuple[str, ...]
    counts: tuple[tuple[int, ...], ...]

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready: rows are true types, columns predicted types."""
        return {
            "labels": list(self.labels),
            "counts": {
                row: dict(zip(self.labels, values, strict=True))
                for row, values in zip(self.labels, self.counts, strict=True)
            },
        }


@dataclass(frozen=True, slots=True, kw_only=True)
class MetricsReport:
    """Every detector's metrics over a corpus: rows, confusion matrices and per-case outcomes."""

    detectors: tuple[str, ...]
    rows: tuple[TypeMetrics, ...]
    confusion: tuple[ConfusionMatrix, ...]
    cases: tuple[CaseOutcome, ...]
    case_count: int
    parameters: Mapping[str, Any] = field(default_factory=dict)

    def row(self, detector: str, type_: str) -> TypeMetrics:
        """The row of ``detector`` and ``type_`` (a finding type or :data:`OVERALL`)."""
        for row in self.rows:
            if row.detector == detector and row.type == type_:
                return row
        msg = f"no row for detector {detector!r} and type {type_!r}"
        raise KeyError(msg)

    def matrix(self, detector: str) -> ConfusionMatrix:
        """The confusion matrix of ``detector``."""
        for matrix in self.confusion:
            if matrix.detector == detector:
                return matrix
        msg = f"no confusion matrix for detector {detector!r}"
        raise KeyError(msg)

    def outcome(self, detector: str, case_id: str) -> CaseOutcome:
        """The outcome of ``detector`` on the case ``case_id``."""
        for outcome in self.cases:
            if outcome.detector == detector and outcome.case_id == case_id:
                return outcome
        msg = f"no outcome for detector {detector!r} on case {case_id!r}"
        raise KeyError(msg)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready and deterministic: sorted cases, rounded floats, no paths."""
        return {
            "version": METRICS_VERSION,
            "cases": self.case_count,
            "detectors": list(self.detectors),
            "types": list(ROW_TYPES),
            "rows": [row.to_dict() for row in self.rows],
            "confusion": {matrix.detector: matrix.to_dict() for matrix in self.confusion},
            "outcomes": [outcome.to_dict() for outcome in self.cases],
            "parameters": json_ready(self.parameters),
        }


def _type_row(
    detector: str, type_: str, cases: Sequence[EvaluatedCase], outcomes: Sequence[CaseOutcome]
) -> TypeMetrics:
    overall = type_ == OVERALL

    def of_type(case: EvaluatedCase) -> bool:
        return case.truth.disturbed if overall else case.truth.type == type_

    def flagged(spans: Sequence[Span]) -> list[Span]:
        return list(spans) if overall else [s for s in spans if s.type == type_]

    positives = unobservable = detected = exclusive = clean_logs = clean_flagged = predicted = 0
    step_tp = step_pred = step_truth = 0
    latency_steps: list[float] = []
    latency_ms: list[float] = []
    positive_scores: list[FloatArray] = []
    negative_scores: list[FloatArray] = []
    scored = False
    for case, outcome in zip(cases, outcomes, strict=True):
        detection = case.detections.get(detector, Detection(findings=()))
        own = flagged(detection.findings)
        truth = case.truth
        if detection.score is not None:
            scored = True
        if own:
            predicted += 1
        pred_mask = step_mask(own, case.steps)
        step_pred += int(pred_mask.sum())
        if not truth.disturbed:
            clean_logs += 1
            clean_flagged += bool(own)
            if detection.score is not None:
                negative_scores.append(np.asarray(detection.score, dtype=np.float64))
            continue
        if not of_type(case):
            continue
        if truth.window is None:
            unobservable += 1
            continue
        positives += 1
        truth_mask = window_mask(truth.window, case.steps)
        step_truth += int(truth_mask.sum())
        right = [s for s in detection.findings if s.type == truth.type]
        step_tp += int((truth_mask & step_mask(right, case.steps)).sum())
        if detection.score is not None:
            positive_scores.append(np.asarray(detection.score, dtype=np.float64)[truth_mask])
        if outcome.hit:
            detected += 1
            exclusive += set(outcome.finding_types) <= {truth.type}
            assert outcome.latency_steps is not None and outcome.latency_ms is not None
            latency_steps.append(float(outcome.latency_steps))
            latency_ms.append(outcome.latency_ms)
    tpr = rate(detected, positives)
    precision = rate(detected, predicted)
    area: float | None = None
    n_pos = int(sum(int(np.count_nonzero(~np.isnan(s))) for s in positive_scores))
    n_neg = int(sum(int(np.count_nonzero(~np.isnan(s))) for s in negative_scores))
    if scored:
        area = auroc(_concat(positive_scores), _concat(negative_scores))
    return TypeMetrics(
        detector=detector,
        type=type_,
        positives=positives,
        unobservable=unobservable,
        clean_logs=clean_logs,
        detected=detected,
        exclusive=exclusive,
        clean_flagged=clean_flagged,
        predicted=predicted,
        tpr=tpr,
        exclusive_tpr=rate(exclusive, positives),
        fpr=rate(clean_flagged, clean_logs),
        precision=precision,
        f1=f1_score(precision, tpr),
        step_true_positive=step_tp,
        step_predicted=step_pred,
        step_truth=step_truth,
        step_precision=rate(step_tp, step_pred),
        step_recall=rate(step_tp, step_truth),
        latency_steps=Stats.of(latency_steps),
        latency_ms=Stats.of(latency_ms),
        auroc=area,
        auroc_positive_steps=n_pos if scored else 0,
        auroc_negative_steps=n_neg if scored else 0,
    )


def _concat(arrays: Sequence[FloatArray]) -> FloatArray:
    if not arrays:
        return np.zeros(0, dtype=np.float64)
    return np.concatenate([a.ravel() for a in arrays])


def confusion_matrix(detector: str, outcomes: Sequence[CaseOutcome]) -> ConfusionMatrix:
    """Counts of (true type, predicted type) over ``outcomes`` of ``detector``."""
    counts = np.zeros((len(TRUE_TYPES), len(TRUE_TYPES)), dtype=np.int64)
    for outcome in outcomes:
        if outcome.detector != detector:
            continue
        row = TRUE_TYPES.index(outcome.true_type) if outcome.true_type in TRUE_TYPES else None
        column = TRUE_TYPES.index(outcome.predicted_type)
        if row is not None:
            counts[row, column] += 1
    return ConfusionMatrix(
        detector=detector,
        labels=TRUE_TYPES,
        counts=tuple(tuple(int(v) for v in row) for row in counts),
    )


def evaluate(
    cases: Sequence[EvaluatedCase],
    detectors: Sequence[str],
    *,
    parameters: Mapping[str, Any] | None = None,
) -> MetricsReport:
    """Score every detector on every case (sorted by ``case_id``) and aggregate (module doc)."""
    ordered = sorted(cases, key=lambda c: c.case_id)
    rows: list[TypeMetrics] = []
    confusion: list[ConfusionMatrix] = []
    outcomes: list[CaseOutcome] = []
    for detector in detectors:
        mine = [score_case(detector, case) for case in ordered]
        outcomes.extend(mine)
        rows.extend(_type_row(detector, t, ordered, mine) for t in ROW_TYPES)
        confusion.append(confusion_matrix(detector, mine))
    return MetricsReport(
        detectors=tuple(detectors),
        rows=tuple(rows),
        confusion=tuple(confusion),
        cases=tuple(outcomes),
        case_count=len(ordered),
        parameters=dict(parameters or {}),
    )


# -- JSON and Markdown ---------------------------------------------------------------------------


def round_float(value: float | None) -> float | None:
    """``value`` to :data:`SIGNIFICANT_DIGITS` significant digits; None for None, NaN and inf."""
    return rounded(value, SIGNIFICANT_DIGITS)


def json_ready(value: Any) -> Any:
    """A copy of ``value`` with plain JSON types and floats rounded to :data:`SIGNIFICANT_DIGITS`
    (keys are sorted when the document is written)."""
    return plain_json(value, digits=SIGNIFICANT_DIGITS)


def _cell(value: float | None, digits: int = 3) -> str:
    return "-" if value is None else f"{value:.{digits}f}"


def _stats(stats: Stats, digits: int) -> str:
    if stats.count == 0:
        return "-"
    return " / ".join(_cell(v, digits) for v in (stats.mean, stats.median, stats.p95))


def format_metrics(report: MetricsReport) -> str:
    """Markdown: one row per detector x type, then one confusion matrix per detector."""
    header = (
        "| detector | type | pos | clean | TPR | FPR | precision | F1 | step P | step R "
        "| latency steps mean / median / p95 | latency ms mean / median / p95 | AUROC |"
    )
    lines = [
        f"Detection metrics over {report.case_count} labelled log(s).",
        "",
        header,
        "|" + "|".join(["---"] * (header.count("|") - 1)) + "|",
    ]
    for row in report.rows:
        lines.append(
            f"| {row.detector} | {row.type} | {row.positives} | {row.clean_logs} "
            f"| {_cell(row.tpr)} | {_cell(row.fpr)} | {_cell(row.precision)} | {_cell(row.f1)} "
            f"| {_cell(row.step_precision)} | {_cell(row.step_recall)} "
            f"| {_stats(row.latency_steps, 1)} | {_stats(row.latency_ms, 0)} "
            f"| {_cell(row.auroc)} |"
        )
    lines += [
        "",
        "pos: observable disturbed logs of the type; clean: logs with truth none. TPR: a finding "
        "of the type overlaps the truth window; FPR: clean logs with such a finding; latency: "
        "first hitting finding's start minus the onset (drift: the first drifted step); AUROC: "
        "per-step score, window steps vs clean steps (only ActFovea has a score). '-': undefined "
        "(no denominator).",
    ]
    for matrix in report.confusion:
        lines += [
            "",
            f"Confusion matrix, {matrix.detector} (rows: true type, columns: predicted type = the "
            "highest-confidence finding's, none without a finding):",
            "",
            "| true \\ predicted | " + " | ".join(matrix.labels) + " |",
            "|" + "|".join(["---"] * (len(matrix.labels) + 1)) + "|",
        ]
        for label, counts in zip(matrix.labels, matrix.counts, strict=True):
            lines.append(f"| {label} | " + " | ".join(str(c) for c in counts) + " |")
    return "\n".join(lines) + "\n"


__all__ = [
    "CLEAN",
    "FINDING_TYPES",
    "OVERALL",
    "ROW_TYPES",
    "TRUE_TYPES",
    "CaseOutcome",
    "ConfusionMatrix",
    "Detection",
    "EvaluatedCase",
    "MetricsReport",
    "Span",
    "Stats",
    "TruthWindow",
    "TypeMetrics",
    "auroc",
    "confusion_matrix",
    "drift_window",
    "evaluate",
    "f1_score",
    "format_metrics",
    "predicted_type",
    "score_case",
    "truth_window",
]
