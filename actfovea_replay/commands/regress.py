"""``actfovea regress``: audit every log an expectations file names and check what must hold.

:func:`resolve_logs` expands the entries' paths and globs (relative to ``--logs``, else to the
expectations file's folder; only real logs are kept, not the sidecars beside them).
:func:`run_regress` audits each matched log once (into ``-o DIR`` when given, else a temporary
folder), checks it against every entry that matched it, rewrites golden files on request, and
returns a :class:`RegressRun` with one :class:`LogVerdict` per log. The exit code follows the
shared table: 0 all pass, 4 an expectation failed, 1 a log could not be audited, 2 a usage error.
"""

from __future__ import annotations

import glob
import tempfile
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Final

import pandas as pd

from actfovea_replay.atomic import (
    prepare_output_folder,
    write_bytes_atomically,
    write_text_atomically,
)
from actfovea_replay.commands.audit import audit_logs
from actfovea_replay.errors import ExitCode, UsageError, combine_exit_codes
from actfovea_replay.ingest.load import LoadOptions
from actfovea_replay.ingest.readers import looks_like_log
from actfovea_replay.regress.check import (
    Failure,
    check_log,
    json_differences,
    steps_differences,
)
from actfovea_replay.regress.expectations import (
    DEFAULT_ONSET_EARLY_STEPS,
    DEFAULT_ONSET_LATE_STEPS,
    Expectation,
    Expectations,
    Golden,
    expectation_from_truth,
)
from actfovea_replay.report.files import json_text, parquet_bytes
from actfovea_replay.report.results import AuditProgress, LogResult

PASS: Final = "pass"
FAIL: Final = "fail"
ERROR: Final = "error"


@dataclass(frozen=True, slots=True, kw_only=True)
class LogVerdict:
    """One log of a regression run: pass, fail (with reasons) or error (not audited)."""

    slug: str
    log: str
    patterns: tuple[str, ...]
    status: str
    failures: tuple[Failure, ...] = ()
    error: str | None = None

    @property
    def reasons(self) -> list[str]:
        """Why it did not pass, one line each."""
        if self.error is not None:
            return [self.error]
        return [f"{failure.rule}: {failure.reason}" for failure in self.failures]


@dataclass(frozen=True, slots=True, kw_only=True)
class RegressRun:
    """A whole run: verdicts in log order, entries that matched nothing, golden updates."""

    name: str
    verdicts: tuple[LogVerdict, ...]
    unmatched: tuple[str, ...] = ()
    golden_updates: tuple[str, ...] = ()
    config_hash: str = ""

    @property
    def exit_code(self) -> ExitCode:
        """0 all pass; 4 a check failed (or an entry matched no log); 1 a log failed to audit."""
        codes = [ExitCode.OK]
        for verdict in self.verdicts:
            if verdict.status == ERROR:
                codes.append(ExitCode.ERROR)
            elif verdict.status == FAIL:
                codes.append(ExitCode.CHECK_FAILED)
        if self.unmatched:
            codes.append(ExitCode.CHECK_FAILED)
        return combine_exit_codes(codes)

    def to_dict(self) -> dict[str, Any]:
        """The run as ``regress.json`` (no paths, no wall-clock times)."""
        return {
            "schema_version": 1,
            "expectations": self.name,
            "config_hash": self.config_hash,
            "exit_code": int(self.exit_code),
            "passed": sum(v.status == PASS for v in self.verdicts),
            "failed": sum(v.status == FAIL for v in self.verdicts),
            "errors": sum(v.status == ERROR for v in self.verdicts),
            "unmatched": list(self.unmatched),
            "logs": [
                {
                    "slug": v.slug,
                    "log": v.log,
                    "patterns": list(v.patterns),
                    "status": v.status,
                    "reasons": v.reasons,
                }
                for v in self.verdicts
            ],
        }


def _matches(base: Path, pattern: str) -> list[Path]:
    direct = base / pattern
    if direct.exists() and not glob.has_magic(pattern):
        return [direct] if looks_like_log(direct) else []
    found = sorted(base.glob(pattern))
    return [p for p in found if looks_like_log(p)]


def resolve_logs(
    expectations: Expectations, logs_dir: Path | None
) -> tuple[dict[Path, list[Expectation]], list[str]]:
    """Each matched log (in sorted path order) with its entries, and the patterns matching none."""
    base = logs_dir if logs_dir is not None else expectations.base_dir
    if logs_dir is not None and not logs_dir.is_dir():
        raise UsageError("--logs: no such directory", file=logs_dir.name)
    matched: dict[Path, list[Expectation]] = {}
    unmatched: list[str] = []
    for entry in expectations.entries:
        paths = _matches(base, entry.log)
        if not paths:
            unmatched.append(entry.log)
        for path in paths:
            matched.setdefault(path, []).append(entry)
    return dict(sorted(matched.items(), key=lambda item: str(item[0]))), unmatched


def _goldens(entries: Sequence[Expectation]) -> list[Golden]:
    return [entry.golden for entry in entries if entry.golden is not None]


def update_golden(
    report: Mapping[str, Any], steps: pd.DataFrame, entries: Sequence[Expectation], base_dir: Path
) -> list[str]:
    """Rewrite the golden files of ``entries``; one line per file saying what changed."""
    import json

    lines: list[str] = []
    for golden in _goldens(entries):
        if golden.report is not None:
            path = base_dir / golden.report
            before = json.loads(path.read_text(encoding="utf-8")) if path.is_file() else None
            changes = ["new file"] if before is None else json_differences(report, before, golden)
            prepare_output_folder(path.parent)
            write_text_atomically(path, json_text(report))
            lines.append(_change_line(golden.report, changes))
        if golden.steps is not None:
            path = base_dir / golden.steps
            changes = (
                steps_differences(steps, pd.read_parquet(path), golden)
                if path.is_file()
                else ["new file"]
            )
            prepare_output_folder(path.parent)
            import pyarrow as pa

            table = pa.Table.from_pandas(steps, preserve_index=False)
            write_bytes_atomically(path, parquet_bytes(table))
            lines.append(_change_line(golden.steps, changes))
    return lines


def _change_line(name: str, changes: Sequence[str]) -> str:
    if not changes:
        return f"{name}: unchanged"
    if list(changes) == ["new file"]:
        return f"{name}: written (it did not exist)"
    return (
        f"{name}: {len(changes)} change(s): "
        + "; ".join(changes[:5])
        + (f"; and {len(changes) - 5} more" if len(changes) > 5 else "")
    )


@dataclass(frozen=True, slots=True, kw_only=True)
class RegressOptions:
    """How to run: where the logs are, where audits go, golden updates."""

    logs_dir: Path | None = None
    output_dir: Path | None = None
    update_golden: bool = False
    progress: AuditProgress | None = None
    on_result: Callable[[LogResult], None] | None = field(default=None)


def run_regress(
    expectations: Expectations, load_options: LoadOptions, options: RegressOptions
) -> RegressRun:
    """Audit and check every log ``expectations`` names."""
    matched, unmatched = resolve_logs(expectations, options.logs_dir)
    logs = list(matched)
    with tempfile.TemporaryDirectory(prefix="actfovea-regress-") as scratch:
        output = options.output_dir if options.output_dir is not None else Path(scratch)
        run = audit_logs(
            logs, output, load_options, progress=options.progress, on_result=options.on_result
        )
    verdicts: list[LogVerdict] = []
    updates: list[str] = []
    by_path = {result.path: result for result in run.results}
    for path in logs:
        entries = matched[path]
        patterns = tuple(entry.log for entry in entries)
        result = by_path[path]
        if result.outcome is None:
            error = result.error.one_line() if result.error is not None else "not audited"
            verdicts.append(
                LogVerdict(
                    slug=result.slug, log=path.name, patterns=patterns, status=ERROR, error=error
                )
            )
            continue
        report = result.outcome.report
        steps = result.outcome.steps.to_pandas()
        if options.update_golden:
            updates.extend(update_golden(report, steps, entries, expectations.base_dir))
        failures = check_log(report, steps, entries, expectations.base_dir)
        verdicts.append(
            LogVerdict(
                slug=result.slug,
                log=path.name,
                patterns=patterns,
                status=FAIL if failures else PASS,
                failures=tuple(failures),
            )
        )
    return RegressRun(
        name=expectations.name,
        verdicts=tuple(verdicts),
        unmatched=tuple(unmatched),
        golden_updates=tuple(updates),
        config_hash=load_options.config.config_hash(),
    )


def format_run(run: RegressRun) -> str:
    """The pass/fail table, one row per log, each failure's reason on its own line below."""
    rows = [("log", "status", "reason")]
    for verdict in run.verdicts:
        reasons = verdict.reasons or [""]
        rows.append((verdict.slug, verdict.status.upper(), reasons[0]))
        rows.extend(("", "", reason) for reason in reasons[1:])
    rows.extend((pattern, "FAIL", "no log matches this entry") for pattern in run.unmatched)
    width = [max(len(row[i]) for row in rows) for i in range(2)]
    lines = [f"{row[0]:<{width[0]}}  {row[1]:<{width[1]}}  {row[2]}".rstrip() for row in rows]
    passed = sum(v.status == PASS for v in run.verdicts)
    lines.append(
        f"{passed} of {len(run.verdicts)} log(s) passed"
        + (f"; {len(run.unmatched)} entr(ies) matched no log" if run.unmatched else "")
    )
    return "\n".join(lines)


# -- JUnit XML --------------------------------------------------------------------------------


def junit_xml(run: RegressRun) -> str:
    """The run as JUnit XML: one testsuite, one testcase per log (and per unmatched entry).

    No timestamps or durations: the file is the same for the same results, so CI diffs stay
    meaningful. Failures carry every reason; errors the audit's one-line error.
    """
    from xml.etree import ElementTree as ET

    failures = sum(v.status == FAIL for v in run.verdicts) + len(run.unmatched)
    errors = sum(v.status == ERROR for v in run.verdicts)
    suite = ET.Element(
        "testsuite",
        {
            "name": f"actfovea-regress.{run.name}",
            "tests": str(len(run.verdicts) + len(run.unmatched)),
            "failures": str(failures),
            "errors": str(errors),
            "skipped": "0",
        },
    )
    properties = ET.SubElement(suite, "properties")
    ET.SubElement(properties, "property", {"name": "config_hash", "value": run.config_hash})
    for verdict in run.verdicts:
        case = ET.SubElement(suite, "testcase", {"classname": run.name, "name": verdict.slug})
        if verdict.status == FAIL:
            text = "\n".join(verdict.reasons)
            node = ET.SubElement(
                case, "failure", {"message": verdict.reasons[0], "type": "expectation"}
            )
            node.text = text
        elif verdict.status == ERROR:
            node = ET.SubElement(case, "error", {"message": verdict.error or "", "type": "audit"})
            node.text = verdict.error or ""
    for pattern in run.unmatched:
        case = ET.SubElement(suite, "testcase", {"classname": run.name, "name": pattern})
        ET.SubElement(
            case, "failure", {"message": "no log matches this entry", "type": "expectation"}
        )
    ET.indent(suite)
    return (
        '<?xml version="1.0" encoding="utf-8"?>\n' + ET.tostring(suite, encoding="unicode") + "\n"
    )


# -- expectations from ground truth -------------------------------------------------------------


def truth_of(log: Path) -> dict[str, Any] | None:
    """A log's ground truth: the ``<stem>.truth.json`` sidecar, else the MCAP record."""
    from actfovea_replay.disturb.nuisance import read_truth

    truth = read_truth(log)
    return None if truth is None else truth.to_dict()


def expectations_from_logs(
    logs: Sequence[Path],
    *,
    base_dir: Path,
    early_steps: int = DEFAULT_ONSET_EARLY_STEPS,
    late_steps: int = DEFAULT_ONSET_LATE_STEPS,
    golden_dir: str | None = None,
) -> tuple[Expectations, list[Path]]:
    """Expectations for every log with a ground truth (paths relative to ``base_dir``), and the
    logs without one (left out)."""
    entries: list[Expectation] = []
    skipped: list[Path] = []
    for log in sorted(logs, key=str):
        truth = truth_of(log)
        if truth is None:
            skipped.append(log)
            continue
        relative = _relative(log, base_dir)
        golden = None
        if golden_dir is not None:
            stem = log.name.split(".")[0]
            golden = Golden(
                report=f"{golden_dir}/{stem}.report.json",
                steps=f"{golden_dir}/{stem}.steps.parquet",
            )
        entries.append(
            expectation_from_truth(
                relative, truth, early_steps=early_steps, late_steps=late_steps, golden=golden
            )
        )
    return (
        Expectations(
            entries=tuple(entries),
            base_dir=base_dir,
            description="generated from ground truth by `actfovea expectations`",
        ),
        skipped,
    )


def _relative(path: Path, base: Path) -> str:
    import os

    return Path(os.path.relpath(path.absolute(), base.absolute())).as_posix()
