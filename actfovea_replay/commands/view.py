"""``actfovea view`` and ``actfovea export``: find a log's audit results, or audit it first.

:func:`results_for_log` returns one log's :class:`~actfovea_replay.viz.scene.AuditResults`:
from an audit run's root folder when given (the folder whose ``report.json`` names the log's
content hash, so it is found whatever slug the run gave it, and a report of another log is never
used by mistake), else by auditing the log now. :func:`view_log` builds the Rerun recording.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import pyarrow as pa

from actfovea_replay.atomic import check_output_file
from actfovea_replay.commands.audit_log import audit_one
from actfovea_replay.errors import InputError
from actfovea_replay.ingest.load import LoadOptions
from actfovea_replay.report.identity import content_hash
from actfovea_replay.report.slugs import slug_for
from actfovea_replay.viz.scene import REPORT_FILE, AuditResults


def find_audit_folder(audit_dir: Path, log: Path) -> Path:
    """The ``audit_dir/<slug>`` folder whose report is of ``log`` (by content hash)."""
    if not audit_dir.is_dir():
        raise InputError(
            "no such audit folder (give the -o DIR of an audit run)", file=audit_dir.name
        )
    _, digest = content_hash(log)
    candidates = sorted(p.parent for p in audit_dir.glob(f"*/{REPORT_FILE}"))
    for folder in candidates:
        try:
            report = json.loads((folder / REPORT_FILE).read_text(encoding="utf-8"))
        except (OSError, ValueError):
            continue
        if report.get("log", {}).get("content_hash") == digest:
            return folder
    msg = (
        f"no report of this log in {audit_dir.name}/ ({len(candidates)} report(s) of other logs); "
        "audit it first or drop --audit"
    )
    raise InputError(msg, file=log.name)


def results_for_log(log: Path, options: LoadOptions, audit_dir: Path | None) -> AuditResults:
    """The log's audit results: read from ``audit_dir`` when given, else computed now."""
    if audit_dir is not None:
        return AuditResults.load(find_audit_folder(audit_dir, log))
    outcome = audit_one(log, options)
    table: pa.Table = outcome.steps
    return AuditResults(slug=slug_for([log])[0], report=outcome.report, steps=table.to_pandas())


@dataclass(frozen=True, slots=True, kw_only=True)
class ViewResult:
    """What ``view`` sent: the recording id, the number of per-step commands, the web URL."""

    recording_id: str
    step_commands: int
    steps: int
    findings: int
    url: str | None


def view_log(
    log: Path,
    options: LoadOptions,
    *,
    audit_dir: Path | None,
    rrd: Path | None,
    spawn: bool = False,
    serve_web: bool = False,
    web_port: int | None = None,
) -> ViewResult:
    """Build the Rerun recording of ``log`` and send it to the file / viewer(s) asked for."""
    from actfovea_replay.viz.recording import plan_recording
    from actfovea_replay.viz.rerun_sink import SinkTargets, send_recording
    from actfovea_replay.viz.scene import open_scene

    results = results_for_log(log, options, audit_dir)
    if rrd is not None:
        check_output_file(log, rrd, inputs=[*results.input_files(), *options.input_files()])
    with open_scene(log, options) as scene:
        plan = plan_recording(results, scene.cameras, scene.steps, options.config.foveation)
        count, url = send_recording(
            plan, SinkTargets(rrd=rrd, spawn=spawn, serve_web=serve_web, web_port=web_port)
        )
    return ViewResult(
        recording_id=plan.recording_id,
        step_commands=count,
        steps=len(results.steps),
        findings=len(results.findings),
        url=url,
    )
