"""Detection metrics of a labelled corpus: find truths, logs and audits, run the references, score.

:func:`collect_cases` turns the ``--truth`` paths into :class:`LabelledCase` (a log, its ground
truth and its ``actfovea audit`` folder); :func:`corpus_metrics` reads each case's audit
(``report.json`` findings, ``steps.parquet`` risk :math:`R_t`, paper Eq. ``eq:risk-score``), runs
the reference detectors (:mod:`actfovea_replay.regress.references`) on the log and scores them
all with :func:`actfovea_replay.regress.metrics.evaluate`; :func:`format_metrics` prints the
Markdown tables. The metric definitions are in :mod:`actfovea_replay.regress.metrics`.

:func:`tune_freezedetect` is how the tuned freezedetect values were chosen: a grid over the noise
tolerance and the duration on a calibration corpus, scored by the freeze F1 at episode level.
"""

from __future__ import annotations

import json
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Final

import numpy as np

from actfovea_replay.disturb.truth import GROUND_TRUTH_RECORD, TRUTH_SUFFIX, GroundTruth
from actfovea_replay.errors import InputError, UsageError
from actfovea_replay.ingest.load import LoadOptions
from actfovea_replay.regress.metrics import (
    TRUE_TYPES,
    Detection,
    EvaluatedCase,
    MetricsReport,
    Span,
    Stats,
    TruthWindow,
    evaluate,
    format_metrics,
    json_ready,
    truth_window,
)
from actfovea_replay.regress.references import (
    FREEZEDETECT_NOISE,
    REFERENCE_DETECTORS,
    StepFrames,
    flag_runs,
    freeze_mask,
    freeze_segments,
    read_step_frames,
    reference_findings,
    reference_parameters,
)
from actfovea_replay.report.files import REPORT_FILE, STEPS_FILE
from actfovea_replay.report.identity import content_hash, display_name

ACTFOVEA: Final = "actfovea"
"""Name of the method's own detector: the findings of ``actfovea audit`` and its risk R_t."""
DETECTORS: Final[tuple[str, ...]] = (ACTFOVEA, *REFERENCE_DETECTORS)
"""Every detector, in table order."""
DEFAULT_REPLAN_STEPS: Final = 5
"""Replanning period assumed when a report's policy metadata has none (``bench/corpus.py``)."""
SIDECAR_SUFFIXES: Final = frozenset({".json", ".yaml", ".yml"})
"""Suffixes of the files beside a log that are never the log itself (truth, policy, metadata)."""
ROSBAG2_METADATA: Final = "metadata.yaml"
"""The file that makes a directory a rosbag2 log."""
TUNING_NOISES: Final[tuple[float, ...]] = (
    0.000125,
    0.00025,
    0.0005,
    0.001,
    0.002,
    0.004,
    0.008,
    0.016,
)
"""The freezedetect noise tolerances tried: about -78 dB to -36 dB in 6 dB steps (ffmpeg's
0.001 = -60 dB among them)."""
TUNING_DURATIONS_S: Final[tuple[float, ...]] = (0.1, 0.2, 0.3, 0.5, 0.75, 1.0, 1.5, 2.0)
"""The freezedetect minimum durations tried [s] (2 to 40 steps at 20 Hz; ffmpeg's 2 s among
them)."""


# -- cases -------------------------------------------------------------------------------------


@dataclass(frozen=True, slots=True, kw_only=True)
class LabelledCase:
    """One log of the corpus: where it is, its ground truth, and its audit folder.

    ``case_id`` is the audit folder's name (the log's audit slug, unique within an audit run);
    ``truth_source`` names the sidecar file or the MCAP record the truth came from.
    """

    case_id: str
    log_name: str
    log_path: Path
    truth: GroundTruth
    truth_source: str
    audit_folder: Path
    content_hash: str

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready, without absolute paths."""
        return {
            "case_id": self.case_id,
            "log": self.log_name,
            "truth_type": self.truth.type,
            "truth_source": self.truth_source,
            "audit_folder": self.audit_folder.name,
            "content_hash": self.content_hash,
        }


@dataclass(frozen=True, slots=True, kw_only=True)
class _Located:
    log: Path
    truth: GroundTruth
    source: str


def _truth_from_file(path: Path) -> GroundTruth:
    try:
        truth = GroundTruth.from_json(path.read_text(encoding="utf-8"))
    except OSError as err:
        msg = f"cannot read the ground truth: {err.strerror or type(err).__name__}"
        raise InputError(msg, file=path.name) from err
    except (ValueError, KeyError, TypeError) as err:
        msg = f"not a ground-truth file (disturb/truth.py GroundTruth): {err}"
        raise InputError(msg, file=path.name) from err
    return _checked(truth, path.name)


def _checked(truth: GroundTruth, name: str) -> GroundTruth:
    if truth.type not in TRUE_TYPES:
        msg = f"unknown ground-truth type {truth.type!r} (expected one of {', '.join(TRUE_TYPES)})"
        raise InputError(msg, file=name)
    return truth


def _is_rosbag2(path: Path) -> bool:
    return path.is_dir() and (path / ROSBAG2_METADATA).is_file()


def log_of_truth(truth_file: Path) -> Path:
    """The log a ``<stem>.truth.json`` describes: the sibling file ``<stem>.<any suffix>`` (or
    ``<stem>`` itself) that is no sidecar, or the rosbag2 directory ``<stem>/``."""
    stem = truth_file.name[: -len(TRUTH_SUFFIX)]
    folder = truth_file.parent
    candidates = sorted(
        p
        for p in folder.iterdir()
        if p.name != truth_file.name
        and (
            (p.is_dir() and p.name == stem)
            or (p.is_file() and Path(p.name).stem == stem and p.suffix not in SIDECAR_SUFFIXES)
        )
    )
    if not candidates:
        msg = (
            f"no log beside this truth file: expected a file {stem}.<suffix> or a rosbag2 "
            f"directory {stem}/ in the same folder"
        )
        raise InputError(msg, file=truth_file.name)
    if len(candidates) > 1:
        names = ", ".join(p.name for p in candidates)
        msg = f"several logs share this truth file's stem ({names}); pass the log itself"
        raise InputError(msg, file=truth_file.name)
    return candidates[0]


def truth_of_log(log: Path) -> tuple[GroundTruth, str]:
    """A log's ground truth and where it came from: the ``<stem>.truth.json`` beside it, else its
    ``actfovea.ground_truth`` metadata record."""
    from actfovea_replay.disturb.truth import truth_sidecar_path
    from actfovea_replay.ingest.readers import open_log

    sidecar = truth_sidecar_path(log)
    if sidecar.is_file():
        return _truth_from_file(sidecar), sidecar.name
    name = display_name(log)
    with open_log(log, display_name=name) as reader:
        record = reader.metadata().get(GROUND_TRUTH_RECORD)
    if not record:
        msg = (
            f"no ground truth: neither a sidecar {sidecar.name} beside it nor a "
            f"{GROUND_TRUTH_RECORD} metadata record in it"
        )
        raise InputError(msg, file=name)
    try:
        truth = GroundTruth.from_record(record)
    except (ValueError, KeyError, TypeError) as err:
        msg = f"bad {GROUND_TRUTH_RECORD} metadata record: {err}"
        raise InputError(msg, file=name) from err
    return _checked(truth, name), f"record {GROUND_TRUTH_RECORD}"


def _located_truth(truth_file: Path) -> _Located:
    truth = _truth_from_file(truth_file)  # a bad truth is reported before a missing log
    return _Located(log=log_of_truth(truth_file), truth=truth, source=truth_file.name)


def locate_truths(paths: Sequence[Path]) -> list[tuple[Path, GroundTruth, str]]:
    """(log, truth, truth source) for every ``--truth`` path, each log once (resolved path).

    A path is a ``<stem>.truth.json`` (its log is :func:`log_of_truth`), a log (a file or a
    rosbag2 directory; :func:`truth_of_log`), or any other directory (every ``*.truth.json``
    below it, in sorted order).
    """
    located: list[_Located] = []
    for path in paths:
        if not path.exists():
            # A named file that does not exist is a usage error (exit 2), as for every option.
            raise UsageError("no such file or directory", file=display_name(path))
        if path.is_file() and path.name.endswith(TRUTH_SUFFIX):
            located.append(_located_truth(path))
        elif path.is_file() or _is_rosbag2(path):
            truth, source = truth_of_log(path)
            located.append(_Located(log=path, truth=truth, source=source))
        else:
            files = sorted(path.rglob(f"*{TRUTH_SUFFIX}"))
            if not files:
                msg = f"no *{TRUTH_SUFFIX} below this directory"
                raise InputError(msg, file=display_name(path))
            located.extend(_located_truth(f) for f in files)
    seen: set[Path] = set()
    unique: list[tuple[Path, GroundTruth, str]] = []
    for item in located:
        key = item.log.resolve()
        if key not in seen:
            seen.add(key)
            unique.append((item.log, item.truth, item.source))
    return unique


def audit_index(audit_dir: Path) -> dict[str, Path]:
    """Content hash -> audit folder, from every readable ``report.json`` below ``audit_dir``
    (the first folder in sorted order wins when a hash appears twice)."""
    index: dict[str, Path] = {}
    for report in sorted(audit_dir.rglob(REPORT_FILE)):
        try:
            document = json.loads(report.read_text(encoding="utf-8"))
            digest = document["log"]["content_hash"]
        except (OSError, ValueError, KeyError, TypeError):
            continue
        if isinstance(digest, str):
            index.setdefault(digest, report.parent)
    return index


def collect_cases(
    truth_paths: Sequence[Path], audit_dir: Path, options: LoadOptions
) -> list[LabelledCase]:
    """The labelled cases of ``truth_paths`` (see :func:`locate_truths`), sorted by case id.

    The audit folder of a log is found in ``audit_dir`` by its content hash (``report.json``
    ``log.content_hash``), so renamed or moved logs still match. ``options`` is accepted for
    symmetry with :func:`corpus_metrics` (locating opens a log only to read an MCAP record).
    Raises :class:`InputError` naming the file when a path, a log, a truth, an audit folder or a
    step table is missing, or when two different log files have the same content.
    """
    del options  # locating needs no topic map or policy
    if not audit_dir.is_dir():
        msg = "no such audit folder: run `actfovea audit LOG... -o DIR` first"
        raise InputError(msg, file=display_name(audit_dir))
    located = locate_truths(truth_paths)
    index = audit_index(audit_dir)
    cases: dict[str, LabelledCase] = {}
    for log, truth, source in located:
        name = display_name(log)
        try:
            _, digest = content_hash(log)
        except OSError as err:
            msg = f"cannot read the log: {err.strerror or type(err).__name__}"
            raise InputError(msg, file=name) from err
        folder = index.get(digest)
        if folder is None:
            msg = (
                f"no audit report of this log in {display_name(audit_dir)} (no {REPORT_FILE} with "
                f"its content hash {digest}); audit it with `actfovea audit {name} -o "
                f"{display_name(audit_dir)}`"
            )
            raise InputError(msg, file=name)
        if not (folder / STEPS_FILE).is_file():
            msg = f"the audit folder {folder.name} has a {REPORT_FILE} but no {STEPS_FILE}"
            raise InputError(msg, file=name)
        case_id = folder.name
        if case_id in cases:
            other = cases[case_id].log_name
            msg = f"has the same content as {other} (one audit folder, {case_id}); pass one"
            raise InputError(msg, file=name)
        cases[case_id] = LabelledCase(
            case_id=case_id,
            log_name=name,
            log_path=log,
            truth=truth,
            truth_source=source,
            audit_folder=folder,
            content_hash=digest,
        )
    return [cases[key] for key in sorted(cases)]


# -- metrics -----------------------------------------------------------------------------------


@dataclass(frozen=True, slots=True, kw_only=True, eq=False)
class AuditedSteps:
    """What one audit folder says: findings, step times, risk, the policy's replanning period."""

    findings: tuple[Span, ...]
    t_ns: np.ndarray[Any, np.dtype[np.int64]]
    risk: np.ndarray[Any, np.dtype[np.float64]]
    replan_steps: int
    config_hash: str | None


def read_audit(case: LabelledCase) -> AuditedSteps:
    """The findings of ``report.json`` and the ``step``, ``t_ns``, ``risk`` of ``steps.parquet``."""
    import pyarrow.parquet as pq

    report_path = case.audit_folder / REPORT_FILE
    try:
        report = json.loads(report_path.read_text(encoding="utf-8"))
        findings = tuple(
            Span(
                type=str(f["type"]),
                start_step=int(f["start_step"]),
                end_step=int(f["end_step"]),
                confidence=float(f.get("confidence") or 0.0),
                cameras=tuple(str(c) for c in f.get("cameras") or ()),
            )
            for f in report.get("findings", [])
        )
        table = pq.read_table(case.audit_folder / STEPS_FILE, columns=["step", "t_ns", "risk"])
    except (OSError, ValueError, KeyError, TypeError) as err:
        msg = f"cannot read the audit folder {case.audit_folder.name}: {err}"
        raise InputError(msg, file=case.log_name) from err
    steps = np.asarray(table.column("step").to_numpy(), dtype=np.int64)
    if not np.array_equal(steps, np.arange(steps.size)):
        msg = f"{case.audit_folder.name}/{STEPS_FILE}: steps are not 0..n-1"
        raise InputError(msg, file=case.log_name)
    risk = np.asarray(table.column("risk").to_numpy(zero_copy_only=False), dtype=np.float64)
    policy = report.get("policy") or {}
    replan = policy.get("replan_steps")
    return AuditedSteps(
        findings=findings,
        t_ns=np.asarray(table.column("t_ns").to_numpy(), dtype=np.int64),
        risk=risk,
        replan_steps=int(replan)
        if isinstance(replan, int) and replan > 0
        else DEFAULT_REPLAN_STEPS,
        config_hash=report.get("config_hash"),
    )


def _window(truth: GroundTruth, steps: int, replan_steps: int) -> TruthWindow:
    return TruthWindow(
        type=truth.type,
        onset_step=truth.onset_step,
        window=truth_window(
            truth.type,
            onset_step=truth.onset_step,
            end_step=truth.end_step,
            chunk_steps=truth.chunk_steps,
            steps=steps,
            replan_steps=replan_steps,
        ),
    )


def _frames(case: LabelledCase, options: LoadOptions, steps: int) -> StepFrames:
    frames = read_step_frames(case.log_path, options)
    if frames.steps != steps:
        msg = (
            f"the log has {frames.steps} steps but its audit {case.audit_folder.name} has "
            f"{steps}: audit it again with the same options"
        )
        raise InputError(msg, file=case.log_name)
    return frames


def corpus_metrics(
    cases: Sequence[LabelledCase], options: LoadOptions, *, references: bool = True
) -> MetricsReport:
    """Score ActFovea (its audits) and, with ``references``, the reference detectors (run on
    the logs with ``options``) on ``cases``; the metric definitions are in
    :mod:`actfovea_replay.regress.metrics`."""
    config = options.config.baselines
    evaluated: list[EvaluatedCase] = []
    config_hashes: set[str] = set()
    for case in cases:
        audit = read_audit(case)
        if audit.config_hash:
            config_hashes.add(audit.config_hash)
        steps = int(audit.t_ns.shape[0])
        detections = {ACTFOVEA: Detection(findings=audit.findings, score=audit.risk)}
        if references:
            frames = _frames(case, options, steps)
            detections.update(
                {
                    name: Detection(findings=spans)
                    for name, spans in reference_findings(frames, config).items()
                }
            )
            del frames
        evaluated.append(
            EvaluatedCase(
                case_id=case.case_id,
                log_name=case.log_name,
                truth=_window(case.truth, steps, audit.replan_steps),
                t_ns=audit.t_ns,
                detections=detections,
            )
        )
    parameters: dict[str, Any] = {ACTFOVEA: {"config_hashes": sorted(config_hashes)}}
    if references:
        parameters.update(reference_parameters(config))
    return evaluate(evaluated, DETECTORS if references else (ACTFOVEA,), parameters=parameters)


# -- tuning freezedetect --------------------------------------------------------------------------


@dataclass(frozen=True, slots=True, kw_only=True)
class GridPoint:
    """One freezedetect setting and its freeze figures (episode level) on the calibration set."""

    noise: float
    duration_s: float
    tpr: float | None
    fpr: float | None
    precision: float | None
    f1: float | None
    latency_steps: Stats

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready, rounded."""
        document: dict[str, Any] = json_ready(
            {
                "noise": self.noise,
                "duration_s": self.duration_s,
                "tpr": self.tpr,
                "fpr": self.fpr,
                "precision": self.precision,
                "f1": self.f1,
                "latency_steps": self.latency_steps.to_dict(),
            }
        )
        return document


@dataclass(frozen=True, slots=True, kw_only=True)
class FreezedetectTuning:
    """The chosen setting and the whole grid, with the calibration logs' names and types."""

    noise: float
    duration_s: float
    grid: tuple[GridPoint, ...]
    logs: Mapping[str, str]

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready, rounded."""
        return {
            "chosen": json_ready({"noise": self.noise, "duration_s": self.duration_s}),
            "grid": [point.to_dict() for point in self.grid],
            "logs": dict(sorted(self.logs.items())),
        }


def _grid_key(point: GridPoint) -> tuple[float, float, float, float, float]:
    """Best first: higher F1, lower FPR, lower mean latency, longer duration, the ffmpeg noise
    (closest in dB)."""
    latency = point.latency_steps.mean
    return (
        -(point.f1 if point.f1 is not None else -1.0),
        point.fpr if point.fpr is not None else 1.0,
        latency if latency is not None else float("inf"),
        -point.duration_s,
        abs(float(np.log10(point.noise / FREEZEDETECT_NOISE))),
    )


def tune_freezedetect(
    truth_paths: Sequence[Path],
    options: LoadOptions,
    *,
    noises: Iterable[float] = TUNING_NOISES,
    durations_s: Iterable[float] = TUNING_DURATIONS_S,
) -> FreezedetectTuning:
    """Choose freezedetect's noise and duration on the labelled logs of ``truth_paths``.

    Every (noise, duration) of the grid is scored by the episode-level freeze F1 over all the
    logs (freeze logs are the positives; a freeze finding on any other log is a false detection);
    ties go to the lower freeze FPR, then the lower mean latency, then the longer duration, then
    the noise nearest ffmpeg's. Needs no audit: the logs are read with ``options`` and each frame
    decoded once; drift windows assume :data:`DEFAULT_REPLAN_STEPS` (they do not enter the freeze
    figures). Use a calibration corpus, never the logs the metrics are reported on.
    """
    noise_grid = tuple(noises)
    duration_grid = tuple(durations_s)
    names = {(n, d): f"n={n:g},d={d:g}" for n in noise_grid for d in duration_grid}
    cases: list[EvaluatedCase] = []
    logs: dict[str, str] = {}
    for log, truth, _ in locate_truths(truth_paths):
        frames = read_step_frames(log, options)
        name = display_name(log)
        logs[name] = truth.type
        detections: dict[str, Detection] = {}
        for noise in noise_grid:
            segments = {c.view: freeze_segments(c, noise=noise) for c in frames.cameras}
            for duration in duration_grid:
                flags = np.zeros(frames.steps, dtype=np.bool_)
                for found in segments.values():
                    flags |= freeze_mask(found, frames.t_ns, duration_s=duration)
                spans = tuple(
                    Span(type="freeze", start_step=a, end_step=b) for a, b in flag_runs(flags)
                )
                detections[names[(noise, duration)]] = Detection(findings=spans)
        cases.append(
            EvaluatedCase(
                case_id=name,
                log_name=name,
                truth=_window(truth, frames.steps, DEFAULT_REPLAN_STEPS),
                t_ns=frames.t_ns,
                detections=detections,
            )
        )
        del frames
    report = evaluate(cases, list(names.values()))
    grid = []
    for (noise, duration), name in names.items():
        row = report.row(name, "freeze")
        grid.append(
            GridPoint(
                noise=noise,
                duration_s=duration,
                tpr=row.tpr,
                fpr=row.fpr,
                precision=row.precision,
                f1=row.f1,
                latency_steps=row.latency_steps,
            )
        )
    best = min(grid, key=_grid_key)
    return FreezedetectTuning(
        noise=best.noise, duration_s=best.duration_s, grid=tuple(grid), logs=logs
    )


__all__ = [
    "ACTFOVEA",
    "DETECTORS",
    "FreezedetectTuning",
    "GridPoint",
    "LabelledCase",
    "MetricsReport",
    "audit_index",
    "collect_cases",
    "corpus_metrics",
    "format_metrics",
    "locate_truths",
    "log_of_truth",
    "read_audit",
    "truth_of_log",
    "tune_freezedetect",
]
