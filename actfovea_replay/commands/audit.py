"""``actfovea audit``: run the monitor over whole logs and write one report folder per log.

The unit of work is :func:`audit_one`: it opens a log, builds the monitor context, streams every
step through :class:`~actfovea_replay.monitor.core.Monitor` (images kept, decoded by the monitor)
and returns an :class:`AuditOutcome` holding the ``report.json`` document (already validated
against ``schemas/report.schema.json``) and the ``steps.parquet`` table. :func:`audit_logs`
audits a batch: a slug per log (:func:`slug_for`), ``DIR/<slug>/report.json`` and
``DIR/<slug>/steps.parquet`` per log, ``DIR/summary.json`` and ``DIR/summary.parquet`` for the
run. One bad log does not stop the others; its error is recorded in the summary.

Every output is deterministic: no absolute paths, no wall-clock times, JSON with sorted keys and
rounded floats, Parquet with fixed writer settings. Nothing here touches argv or the terminal.
"""

from __future__ import annotations

import contextlib
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

from actfovea_replay.atomic import (
    OutputError,
)
from actfovea_replay.commands.engines import AuditTask, Engine, SerialEngine, TaskResult
from actfovea_replay.errors import (
    ActFoveaError,
    ExitCode,
    UsageError,
    combine_exit_codes,
)
from actfovea_replay.ingest.datasets import log_root
from actfovea_replay.ingest.load import LoadOptions
from actfovea_replay.report.files import REPORT_FILE, SUMMARY_JSON
from actfovea_replay.report.identity import display_name
from actfovea_replay.report.results import (
    FINDING_TYPES,
    AuditOutcome,
    AuditProgress,
    AuditRun,
    LogResult,
    remove_log_outputs,
    stored_outcome,
    summary_document,
    write_log_outputs,
    write_summary,
)
from actfovea_replay.report.slugs import slug_folder, slug_for

# -- one log ---------------------------------------------------------------------------------


# -- identity and canonical JSON -------------------------------------------------------------


# -- slugs -----------------------------------------------------------------------------------


# -- writing ---------------------------------------------------------------------------------


# -- batches and the summary -----------------------------------------------------------------


def parse_fail_on(text: str) -> frozenset[str]:
    """The finding types of ``--fail-on``: a comma list of :data:`FINDING_TYPES`, or ``any``."""
    names = [part.strip().lower() for part in text.split(",") if part.strip()]
    if not names:
        msg = f"--fail-on: expected a comma list of {', '.join(FINDING_TYPES)} or 'any'"
        raise UsageError(msg)
    if "any" in names:
        return frozenset(FINDING_TYPES)
    unknown = sorted(set(names) - set(FINDING_TYPES))
    if unknown:
        msg = (
            f"--fail-on: unknown finding type(s) {', '.join(unknown)}; "
            f"expected {', '.join(FINDING_TYPES)} or 'any'"
        )
        raise UsageError(msg)
    return frozenset(names)


def check_outputs_apart_from_inputs(
    output_dir: Path, slugs: Sequence[str], logs: Sequence[Path]
) -> None:
    """Refuse an output folder that would write into (or over) an input log."""
    if output_dir.exists() and not output_dir.is_dir():
        msg = "the output must be a directory, but a file of that name exists"
        raise UsageError(msg, file=display_name(output_dir))
    out = output_dir.resolve()
    targets = [out, *(out / slug for slug in slugs)]
    for path in logs:
        log = log_root(path)
        if not log.exists():
            continue
        source = log.resolve()
        for target in targets:
            if target == source or (source.is_dir() and target.is_relative_to(source)):
                msg = (
                    f"the output {target.relative_to(out.parent)} would be written into the "
                    "input log; choose another -o/--output"
                )
                raise UsageError(msg, file=display_name(log))


def distinct_logs(paths: Sequence[Path]) -> tuple[list[Path], list[Path]]:
    """(the logs to audit, in input order, the repeated ones), comparing resolved paths."""
    seen: set[Path] = set()
    kept: list[Path] = []
    repeated: list[Path] = []
    for path in paths:
        key = path.resolve()
        if key in seen:
            repeated.append(path)
            continue
        seen.add(key)
        kept.append(path)
    return kept, repeated


def audit_logs(
    paths: Sequence[Path],
    output_dir: Path,
    load_options: LoadOptions | None = None,
    *,
    fail_on: frozenset[str] = frozenset(),
    progress: AuditProgress | None = None,
    on_result: Callable[[LogResult], None] | None = None,
    engine: Engine | None = None,
    force: bool = False,
) -> AuditRun:
    """Audit every log into ``output_dir`` and write the run's summary.

    Raises :class:`UsageError` before anything is written when the output would land in an
    input log; a log that cannot be audited becomes a failed :class:`LogResult` and the others
    go on. ``engine`` runs the audits (default: serially in this process, with ``progress``);
    each log's outputs are written as it finishes, so an interrupted batch keeps them, and a
    rerun reuses every log whose report has the same content and config hashes (``force``:
    audit them all again). ``on_result`` is called after each log, in completion order.
    """
    options = load_options or LoadOptions()
    logs, repeated = distinct_logs(paths)
    slugs = slug_for(logs)
    check_outputs_apart_from_inputs(output_dir, slugs, logs)
    config = options.config.to_dict()
    results: dict[int, LogResult] = {}

    def finish(index: int, result: LogResult) -> None:
        results[index] = result
        if on_result is not None:
            on_result(result)

    def outcome_result(path: Path, slug: str, outcome: AuditOutcome, *, reused: bool) -> LogResult:
        matched = any(finding.type in fail_on for finding in outcome.findings)
        code = combine_exit_codes(
            [outcome.exit_code, *([ExitCode.CHECK_FAILED] if matched else [])]
        )
        return LogResult(
            slug=slug,
            path=path,
            outcome=outcome,
            error=None,
            exit_code=code,
            fail_on_matched=matched,
            reused=reused,
        )

    tasks: list[AuditTask] = []
    for index, (path, slug) in enumerate(zip(logs, slugs, strict=True)):
        stored = None if force else stored_outcome(slug_folder(output_dir, slug), path, config)
        if stored is not None:
            finish(index, outcome_result(path, slug, stored, reused=True))
        else:
            tasks.append(AuditTask(index=index, path=path, slug=slug))

    def done(task_result: TaskResult) -> None:
        task = task_result.task
        folder = slug_folder(output_dir, task.slug)
        if task_result.outcome is not None:
            try:
                write_log_outputs(task_result.outcome, folder)
            except (OSError, OutputError) as err:
                raise _write_error(err, output_dir, f"{task.slug}/{REPORT_FILE}") from err
            finish(
                task.index, outcome_result(task.path, task.slug, task_result.outcome, reused=False)
            )
            return
        error = (
            task_result.error.to_error()
            if task_result.error is not None
            else ActFoveaError("not audited", file=task.path.name)
        )
        with contextlib.suppress(OSError):  # the failure is recorded; a stale file stays
            remove_log_outputs(folder)
        finish(
            task.index,
            LogResult(
                slug=task.slug, path=task.path, outcome=None, error=error, exit_code=error.exit_code
            ),
        )

    (engine or SerialEngine(progress=progress)).run(tasks, options, done)
    ordered = tuple(results[index] for index in sorted(results))
    run = AuditRun(results=ordered, duplicates=tuple(repeated))
    summary = summary_document(run, config=config, fail_on=fail_on)
    try:
        write_summary(summary, output_dir)
    except (OSError, OutputError) as err:
        raise _write_error(err, output_dir, SUMMARY_JSON) from err
    return AuditRun(results=run.results, duplicates=run.duplicates, summary=summary)


def _write_error(err: OSError | OutputError, output_dir: Path, relative: str) -> ActFoveaError:
    """The error for an output that could not be written, named relative to the output folder."""
    where = f"{display_name(output_dir)}/{relative}"
    reason = err.message if isinstance(err, OutputError) else err.strerror
    return ActFoveaError(f"cannot write {where}: {reason or type(err).__name__}")


# -- the human table ---------------------------------------------------------------------------


def _finding_text(finding: Mapping[str, Any]) -> str:
    steps = f"{finding['start_step']}-{finding['end_step']}"
    return f"{finding['type']} steps {steps} ({finding['confidence']:.2f})"


def format_run(run: AuditRun) -> str:
    """One line per log (sorted by slug): slug, verdict and findings, or the error."""
    by_slug = sorted(run.results, key=lambda r: r.slug)
    rows = [("log", "verdict", "findings")]
    for result in by_slug:
        if result.outcome is None:
            error = "" if result.error is None else result.error.one_line()
            rows.append((result.slug, "failed", error))
            continue
        findings = result.outcome.report["findings"]
        text = ", ".join(_finding_text(f) for f in findings) if findings else "-"
        if result.fail_on_matched:
            text += "  [--fail-on]"
        rows.append((result.slug, result.outcome.verdict, text))
    widths = [max(len(row[i]) for row in rows) for i in range(2)]
    return "\n".join(
        f"{row[0].ljust(widths[0])}  {row[1].ljust(widths[1])}  {row[2]}".rstrip() for row in rows
    )
