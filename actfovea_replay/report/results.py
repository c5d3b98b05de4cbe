"""The audit's result types and the files that hold them (``report.json``, ``steps.parquet``,
``summary.*``), written and read back."""

from __future__ import annotations

import json
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

import pyarrow as pa
import pyarrow.parquet as pq

from actfovea_replay import __version__
from actfovea_replay.arrow_columns import arrow_array
from actfovea_replay.atomic import (
    prepare_output_folder,
    write_bytes_atomically,
    write_text_atomically,
)
from actfovea_replay.config import config_hash
from actfovea_replay.errors import (
    ActFoveaError,
    ExitCode,
    combine_exit_codes,
)
from actfovea_replay.ingest.problems import Problem, ProblemKind
from actfovea_replay.jsonready import json_ready
from actfovea_replay.monitor.results import Finding, MonitorNote
from actfovea_replay.report.files import (
    REPORT_FILE,
    REPORT_SCHEMA_VERSION,
    STEPS_FILE,
    SUMMARY_JSON,
    SUMMARY_PARQUET,
    TOOL_NAME,
    json_text,
    parquet_bytes,
    validate_document,
)
from actfovea_replay.report.identity import content_hash, display_name

#: The finding types ``--fail-on`` accepts (the router's threat states).
FINDING_TYPES = ("overlay", "delay", "freeze", "drift")


class AuditProgress(Protocol):
    """Receives progress while a log streams (the CLI draws a bar on stderr with it)."""

    def begin(self, log_name: str, expected_steps: int | None) -> None:
        """A log starts; ``expected_steps`` is the action topic's message count when known."""

    def advance(self) -> None:
        """One more step went through the monitor."""

    def end(self) -> None:
        """The log is done (also called when it failed)."""


@dataclass(frozen=True, slots=True, kw_only=True, eq=False)
class AuditOutcome:
    """The audit of one log: its report document, its step table, and what it found.

    ``report`` is JSON-ready and valid against ``schemas/report.schema.json``; ``steps`` is a
    ``pyarrow.Table`` with one row per step (:mod:`actfovea_replay.monitor.tables`).
    """

    log_name: str
    log_format: str
    report: dict[str, Any]
    steps: Any
    findings: tuple[Finding, ...]
    notes: tuple[MonitorNote, ...]
    problems: tuple[Problem, ...]

    @property
    def verdict(self) -> str:
        """``disturbed`` when the monitor reported any finding, else ``clean``."""
        return "disturbed" if self.findings else "clean"

    @property
    def exit_code(self) -> ExitCode:
        """DEGRADED when a problem degraded the read, else OK (``--fail-on`` is applied later)."""
        return ExitCode.DEGRADED if any(p.kind.degrades for p in self.problems) else ExitCode.OK

    def finding_types(self) -> list[str]:
        """The distinct finding types, sorted."""
        return sorted({finding.type for finding in self.findings})


def write_log_outputs(outcome: AuditOutcome, folder: Path) -> None:
    """Write ``steps.parquet`` then ``report.json`` into ``folder`` (each atomically).

    Other files in ``folder`` (written by later commands) are left alone. The report goes last,
    so a report on disk always has its step table beside it.
    """
    prepare_output_folder(folder)
    write_bytes_atomically(folder / STEPS_FILE, parquet_bytes(outcome.steps))
    write_text_atomically(folder / REPORT_FILE, json_text(outcome.report))


def remove_log_outputs(folder: Path) -> None:
    """Remove this command's files from an earlier run (the log failed this time)."""
    for name in (REPORT_FILE, STEPS_FILE):
        (folder / name).unlink(missing_ok=True)


@dataclass(frozen=True, slots=True, kw_only=True, eq=False)
class LogResult:
    """One log of a batch: its slug, and its outcome or the error that stopped it."""

    slug: str
    path: Path
    outcome: AuditOutcome | None
    error: ActFoveaError | None
    exit_code: ExitCode
    fail_on_matched: bool = False
    reused: bool = False
    """The outcome was read back from an earlier run's outputs (same content and config)."""

    def summary_row(self) -> dict[str, Any]:
        """The log's row of ``summary.json`` / ``summary.parquet``."""
        outcome = self.outcome
        if outcome is not None:
            identity = outcome.report["log"]
            return {
                "slug": self.slug,
                "log": outcome.log_name,
                "format": outcome.log_format,
                "content_hash": identity["content_hash"],
                "verdict": outcome.verdict,
                "findings": len(outcome.findings),
                "finding_types": outcome.finding_types(),
                "steps": outcome.report["steps"]["count"],
                "exit_code": int(self.exit_code),
                "error": None,
            }
        try:
            _, digest = content_hash(self.path)
        except OSError:
            digest = None
        return {
            "slug": self.slug,
            "log": display_name(self.path),
            "format": None,
            "content_hash": digest,
            "verdict": "failed",
            "findings": 0,
            "finding_types": [],
            "steps": None,
            "exit_code": int(self.exit_code),
            "error": None if self.error is None else self.error.one_line(),
        }


@dataclass(frozen=True, slots=True, kw_only=True)
class AuditRun:
    """A batch: one result per distinct log (input order), and the run's exit code."""

    results: tuple[LogResult, ...]
    duplicates: tuple[Path, ...] = ()
    summary: dict[str, Any] = field(default_factory=dict)

    @property
    def exit_code(self) -> ExitCode:
        """The combined exit code (:func:`~actfovea_replay.errors.combine_exit_codes`)."""
        return combine_exit_codes([result.exit_code for result in self.results])


def finding_from_dict(document: Mapping[str, Any]) -> Finding:
    """Inverse of :meth:`Finding.to_dict` (a finding read back from ``report.json``)."""
    return Finding(
        type=str(document["type"]),
        start_step=int(document["start_step"]),
        end_step=int(document["end_step"]),
        start_ns=int(document["start_ns"]),
        end_ns=int(document["end_ns"]),
        confirmed_step=int(document["confirmed_step"]),
        confidence=float(document["confidence"]),
        recoverable=bool(document["recoverable"]),
        cameras=tuple(document.get("cameras") or ()),
        evidence=dict(document.get("evidence") or {}),
    )


def _problem_from_dict(document: Mapping[str, Any], file: str) -> Problem:
    log_ns = document.get("log_ns")
    return Problem(
        kind=ProblemKind(document["kind"]),
        file=file,
        detail=str(document["detail"]),
        topic=document.get("topic"),
        log_ns=None if log_ns is None else int(log_ns),
        lost_messages=int(document.get("lost_messages", 0)),
    )


def stored_outcome(folder: Path, path: Path, config: Mapping[str, Any]) -> AuditOutcome | None:
    """The outcome an earlier run left in ``folder``, when it is of this log and config.

    Reused only when both files are there, the report's content hash is the log's and its
    config hash is this run's (a topic map, policy file or URDF given on the command line is
    not part of either: after changing those, run with ``--force``).
    """
    report_path, steps_path = folder / REPORT_FILE, folder / STEPS_FILE
    if not (report_path.is_file() and steps_path.is_file()):
        return None
    try:
        report = json.loads(report_path.read_text(encoding="utf-8"))
        if report.get("config_hash") != config_hash(config):
            return None
        if report.get("log", {}).get("content_hash") != content_hash(path)[1]:
            return None
        steps = pq.read_table(steps_path)
        name = str(report["log"]["name"])
        return AuditOutcome(
            log_name=name,
            log_format=str(report["log"]["format"]),
            report=report,
            steps=steps,
            findings=tuple(finding_from_dict(f) for f in report.get("findings", [])),
            notes=tuple(
                MonitorNote(code=n["code"], message=n["message"], values=n.get("values", {}))
                for n in report.get("notes", [])
            ),
            problems=tuple(_problem_from_dict(p, name) for p in report.get("problems", [])),
        )
    except (OSError, ValueError, KeyError, TypeError, pa.ArrowException):
        return None  # unreadable or from an older layout: audit it again


def summary_document(
    run: AuditRun, *, config: Mapping[str, Any], fail_on: frozenset[str]
) -> dict[str, Any]:
    """``summary.json``: one row per log, sorted by slug, with the run's exit code."""
    rows = sorted((result.summary_row() for result in run.results), key=lambda r: r["slug"])
    document = {
        "schema_version": REPORT_SCHEMA_VERSION,
        "tool": {"name": TOOL_NAME, "version": __version__},
        "config_hash": config_hash(config),
        "fail_on": sorted(fail_on),
        "exit_code": int(run.exit_code),
        "logs": rows,
    }
    ready: dict[str, Any] = json_ready(document)
    validate_document(ready, "summary", file=SUMMARY_JSON)
    return ready


def summary_table(summary: Mapping[str, Any]) -> Any:
    """``summary.parquet``: the rows of ``summary.json`` (finding types comma-joined)."""
    rows = summary["logs"]
    return pa.table(
        {
            "slug": arrow_array([r["slug"] for r in rows], pa.string()),
            "log": arrow_array([r["log"] for r in rows], pa.string()),
            "format": arrow_array([r["format"] for r in rows], pa.string()),
            "content_hash": arrow_array([r["content_hash"] for r in rows], pa.string()),
            "verdict": arrow_array([r["verdict"] for r in rows], pa.string()),
            "findings": arrow_array([r["findings"] for r in rows], pa.int64()),
            "finding_types": arrow_array([",".join(r["finding_types"]) for r in rows], pa.string()),
            "steps": arrow_array([r["steps"] for r in rows], pa.int64()),
            "exit_code": arrow_array([r["exit_code"] for r in rows], pa.int64()),
            "error": arrow_array([r["error"] for r in rows], pa.string()),
        }
    )


def write_summary(summary: Mapping[str, Any], output_dir: Path) -> None:
    """Write ``summary.parquet`` and ``summary.json`` into ``output_dir`` (each atomically)."""
    prepare_output_folder(output_dir)
    write_bytes_atomically(output_dir / SUMMARY_PARQUET, parquet_bytes(summary_table(summary)))
    write_text_atomically(output_dir / SUMMARY_JSON, json_text(summary))
