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
import hashlib
import json
import os
from collections import defaultdict
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from enum import Enum
from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol

import pyarrow as pa
import pyarrow.parquet as pq

from actfovea_replay import __version__
from actfovea_replay.arrow_columns import arrow_array
from actfovea_replay.atomic import (
    OutputError,
    prepare_output_folder,
    write_bytes_atomically,
    write_text_atomically,
)
from actfovea_replay.config import ActFoveaConfig
from actfovea_replay.errors import (
    ActFoveaError,
    ConfigError,
    ExitCode,
    InputError,
    UsageError,
    combine_exit_codes,
    printable,
)
from actfovea_replay.ingest.load import MONITOR_ROLES, EpisodeSource, LoadOptions, no_steps_error
from actfovea_replay.ingest.problems import Problem, ProblemKind, lost_message_count
from actfovea_replay.jsonready import REPORT_DIGITS, json_ready
from actfovea_replay.model.policy import POLICY_KEYS
from actfovea_replay.model.robot_geometry import geometry_dict
from actfovea_replay.model.roles import Role
from actfovea_replay.monitor.context import MonitorContext, build_context, missing_joints
from actfovea_replay.monitor.core import Monitor
from actfovea_replay.monitor.results import Finding, MonitorNote
from actfovea_replay.monitor.tables import StepTableBuilder
from actfovea_replay.schemas import validate

if TYPE_CHECKING:
    from actfovea_replay.commands.engines import Engine
    from actfovea_replay.model.episode import Step

TOOL_NAME = "actfovea-replay"
#: Version of the ``report.json`` / ``summary.json`` layout (``schemas/*.schema.json``).
REPORT_SCHEMA_VERSION = 1
REPORT_FILE = "report.json"
STEPS_FILE = "steps.parquet"
SUMMARY_JSON = "summary.json"
SUMMARY_PARQUET = "summary.parquet"
#: The finding types ``--fail-on`` accepts (the router's threat states).
FINDING_TYPES = ("overlay", "delay", "freeze", "drift")
#: Significant digits kept for every float in the JSON outputs (config values excepted).
FLOAT_DIGITS = REPORT_DIGITS
#: Fixed Parquet writer settings, so two runs write the same bytes.
PARQUET_OPTIONS: Mapping[str, Any] = {
    "compression": "zstd",
    "compression_level": 3,
    "use_dictionary": False,
    "write_statistics": True,
    "version": "2.6",
    "data_page_version": "1.0",
}
_HASH_BLOCK = 1 << 20
_SLUG_JOINER = "-"


class AuditProgress(Protocol):
    """Receives progress while a log streams (the CLI draws a bar on stderr with it)."""

    def begin(self, log_name: str, expected_steps: int | None) -> None:
        """A log starts; ``expected_steps`` is the action topic's message count when known."""

    def advance(self) -> None:
        """One more step went through the monitor."""

    def end(self) -> None:
        """The log is done (also called when it failed)."""


# -- one log ---------------------------------------------------------------------------------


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


def source_context(source: EpisodeSource, config: ActFoveaConfig) -> MonitorContext:
    """The monitor context of an open log (its views, calibration and policy metadata)."""
    return build_context(
        views=source.views, calibration=source.calibration, policy=source.policy, config=config
    )


#: Joint names an error message lists before it says how many more there are.
LISTED_JOINTS = 6


def _names(names: Sequence[str]) -> str:
    more = len(names) - LISTED_JOINTS
    shown = ", ".join(names[:LISTED_JOINTS])
    return f"{shown}, ... ({more} more)" if more > 0 else shown


def check_joint_names(source: EpisodeSource, context: MonitorContext, step: Step) -> None:
    """Refuse a log whose joint states lack joints of its URDF (another robot's URDF, say):
    with any of them missing there is no kinematic reference, and every verdict would rest
    on nothing."""
    joint_state = step.joint_state
    if joint_state is None:
        return
    missing = missing_joints(context, joint_state.names)
    if missing:
        msg = (
            f"the joint states lack the URDF's joint(s) {_names(missing)} (they name "
            f"{_names(joint_state.names) or 'none'}): give this robot's URDF with --urdf"
        )
        raise InputError(
            msg,
            file=source.name,
            topic=source.roles.topic_of(Role.JOINT_STATES),
            stamp_ns=joint_state.stamps.log_ns,
        )


def audit_one(
    path: Path, load_options: LoadOptions | None = None, *, progress: AuditProgress | None = None
) -> AuditOutcome:
    """Audit one log: stream every step through a fresh :class:`Monitor` and build the report.

    Raises :class:`~actfovea_replay.errors.ActFoveaError` (with its exit code) when the log
    cannot be audited at all.
    """
    options = load_options or LoadOptions()
    config = options.config
    with EpisodeSource(path, options) as source:
        source.require_roles(MONITOR_ROLES, "the audit")
        context = source_context(source, config)
        monitor = Monitor(context, config)
        table = StepTableBuilder()
        first_ns: int | None = None
        last_ns: int | None = None
        invalid = 0
        action_topic = source.action_topic
        expected = source.channels[action_topic].message_count if action_topic else 0
        if progress is not None:
            progress.begin(source.name, expected or None)
        joints_checked = False
        try:
            for step in source.steps(keep_images=True):
                if not joints_checked and step.joint_state is not None:
                    check_joint_names(source, context, step)
                    joints_checked = True
                table.append(monitor.step(step))
                first_ns = step.t_ns if first_ns is None else first_ns
                last_ns = step.t_ns
                invalid += not step.valid
                if progress is not None:
                    progress.advance()
        finally:
            if progress is not None:
                progress.end()
        if first_ns is None or last_ns is None:
            raise no_steps_error(source)
        source.require_evidence(MONITOR_ROLES, "the audit")
        findings = tuple(monitor.findings())
        notes = tuple(monitor.notes())
        problems = tuple(source.problems)
        report = {
            "schema_version": REPORT_SCHEMA_VERSION,
            "tool": {"name": TOOL_NAME, "version": __version__},
            "log": log_identity(path, log_format=source.reader.format.value),
            "config": config.to_dict(),
            "config_hash": config_hash(config.to_dict()),
            "policy": {
                "source": source.policy.source,
                **{key: _plain(getattr(source.policy, key)) for key in POLICY_KEYS},
            },
            "robot": {
                "name": None if source.robot is None else source.robot.name,
                "urdf_source": source.calibration.urdf_source,
                "tcp_link": context.tcp_link,
                "geometry": geometry_dict(monitor.reference.capsules, source.calibration.meshes),
            },
            "steps": {
                "count": len(table),
                "invalid": invalid,
                "first_ns": str(first_ns),
                "last_ns": str(last_ns),
            },
            "cameras": _cameras(source, context),
            "verdict": "disturbed" if findings else "clean",
            "findings": [finding.to_dict() for finding in findings],
            "notes": [_note_dict(note) for note in notes],
            "problems": [_problem_dict(problem) for problem in problems],
            "lost_messages": _lost(problems),
        }
        document = json_ready(report, keep_exact=("config",))
        document = _scrub_paths(document, path)
        validate_document(document, "report", file=source.name)
        return AuditOutcome(
            log_name=source.name,
            log_format=source.reader.format.value,
            report=document,
            steps=table.to_arrow(),
            findings=findings,
            notes=notes,
            problems=problems,
        )


def _cameras(source: EpisodeSource, context: MonitorContext) -> list[dict[str, Any]]:
    cameras = []
    for view in source.views:
        calibration = source.calibration.cameras[view]
        intrinsics = calibration.intrinsics
        extrinsics = calibration.extrinsics
        if extrinsics is None:
            mount = "missing"
        else:
            mount = "robot link" if extrinsics.on_robot_link else "fixed"
        cameras.append(
            {
                "view": view,
                "image_topic": source.roles.topic_of(Role.CAMERA_IMAGE, view),
                "info_topic": source.roles.topic_of(Role.CAMERA_INFO, view),
                "optical_frame": calibration.optical_frame,
                "resolution": None
                if intrinsics is None
                else [int(intrinsics.width), int(intrinsics.height)],
                "mount": mount,
                "parent_frame": None if extrinsics is None else extrinsics.parent_frame,
                "calibrated": context.cameras.get(view) is not None,
            }
        )
    return cameras


def _note_dict(note: MonitorNote) -> dict[str, Any]:
    return {"code": note.code, "message": note.message, "values": dict(note.values)}


def _problem_dict(problem: Problem) -> dict[str, Any]:
    """A problem as ``info --json`` reports it (the file is the report's own log)."""
    return {
        "kind": problem.kind.value,
        "degrades": problem.kind.degrades,
        "topic": problem.topic,
        "log_ns": None if problem.log_ns is None else str(problem.log_ns),
        "detail": problem.detail,
        "lost_messages": problem.lost_messages,
    }


def _lost(problems: Sequence[Problem]) -> dict[str, Any]:
    count, lower_bound = lost_message_count([p for p in problems if p.kind.degrades])
    return {"count": count, "lower_bound": lower_bound}


def _plain(value: object) -> object:
    return value.value if isinstance(value, Enum) else value


# -- identity and canonical JSON -------------------------------------------------------------


def log_identity(path: Path, *, log_format: str | None) -> dict[str, Any]:
    """``{name, format, size_bytes, content_hash}`` of a log (a file, or a rosbag2 directory)."""
    size, digest = content_hash(path)
    return {
        "name": display_name(path),
        "format": log_format,
        "size_bytes": size,
        "content_hash": digest,
    }


def _absolute(path: Path) -> Path:
    """``path`` made absolute and normalised (``..`` folded), symlinks left as given."""
    return Path(os.path.normpath(path.absolute()))


def display_name(path: Path) -> str:
    """The log's file or directory name (also for ``.`` or a trailing slash)."""
    return path.name or _absolute(path).name or "log"


def content_hash(path: Path) -> tuple[int, str]:
    """(size in bytes, ``sha256:<hex>``) of a file's bytes, or of a directory's files.

    A directory hashes, for each file in sorted relative-path order, the POSIX relative path,
    the size and the bytes, so renaming or moving a file inside it changes the hash.
    """
    digest = hashlib.sha256()
    if path.is_dir():
        files = sorted((p.relative_to(path).as_posix(), p) for p in path.rglob("*") if p.is_file())
        total = 0
        for relative, file in files:
            size = file.stat().st_size
            digest.update(f"{relative}\0{size}\0".encode())
            _hash_into(digest, file)
            total += size
        return total, f"sha256:{digest.hexdigest()}"
    _hash_into(digest, path)
    return path.stat().st_size, f"sha256:{digest.hexdigest()}"


def _hash_into(digest: Any, path: Path) -> None:
    with path.open("rb") as stream:
        while block := stream.read(_HASH_BLOCK):
            digest.update(block)


def canonical_json(document: object) -> str:
    """Compact JSON with sorted keys (the form that hashes are taken over)."""
    return json.dumps(document, sort_keys=True, separators=(",", ":"), allow_nan=False)


def config_hash(config: Mapping[str, Any]) -> str:
    """``sha256:<hex>`` of the canonical JSON of a resolved config."""
    return "sha256:" + hashlib.sha256(canonical_json(config).encode()).hexdigest()


def _scrub_paths(document: Any, path: Path) -> Any:
    """Replace any absolute path of the log or its folder that crept into a string."""
    absolute = _absolute(path)
    needles = sorted(
        {str(absolute), str(absolute.parent) + os.sep, str(path.resolve().parent) + os.sep},
        key=len,
        reverse=True,
    )

    def scrub(value: Any) -> Any:
        if isinstance(value, str):
            for needle in needles:
                if len(needle) > 1:
                    value = value.replace(needle, "" if needle.endswith(os.sep) else absolute.name)
            return value
        if isinstance(value, dict):
            return {key: scrub(item) for key, item in value.items()}
        if isinstance(value, list):
            return [scrub(item) for item in value]
        return value

    return scrub(document)


def validate_document(document: object, schema: str, *, file: str) -> None:
    """Validate an output against ``schemas/<schema>.schema.json`` before it is written.

    An invalid output is a bug in this tool, so it fails the log with exit 1 (not a usage error).
    """
    try:
        validate(document, schema, file=file)
    except ConfigError as err:
        msg = f"internal error, the {schema} does not match its schema: {err.message}"
        raise ActFoveaError(msg, file=file) from err


def json_text(document: object) -> str:
    """The file form of a JSON output: sorted keys, indent 2, trailing newline."""
    return json.dumps(document, sort_keys=True, indent=2, allow_nan=False) + "\n"


def parquet_bytes(table: Any) -> bytes:
    """``table`` as Parquet bytes with :data:`PARQUET_OPTIONS` (byte-identical across runs)."""
    sink = pa.BufferOutputStream()
    pq.write_table(table, sink, **PARQUET_OPTIONS)
    data: bytes = sink.getvalue().to_pybytes()
    return data


# -- slugs -----------------------------------------------------------------------------------


#: Longest slug part in UTF-8 bytes: with parent names, ``-N`` and a temporary file's prefix
#: and suffix, a folder name stays below the 255 bytes most file systems allow.
SLUG_PART_BYTES = 64
_SLUG_HASH_CHARS = 8


def safe_slug_part(name: str) -> str:
    """``name`` made safe as (part of) one folder name, the same for the same name.

    Path separators, control and format characters become ``_``; leading dots too, so no slug
    is ``.``, ``..`` or a hidden folder; an empty name is ``log``. A name longer than
    :data:`SLUG_PART_BYTES` is cut and gets a hash of the whole name, so two long names that
    share a beginning still differ.
    """
    cleaned = "".join(
        "_" if char in "/\\" or not (char.isprintable() or char == " ") else char for char in name
    ).strip(" ")
    stripped = cleaned.lstrip(".")
    cleaned = "_" * (len(cleaned) - len(stripped)) + stripped
    if not cleaned:
        return "log"
    encoded = cleaned.encode("utf-8")
    if len(encoded) <= SLUG_PART_BYTES:
        return cleaned
    digest = hashlib.sha256(name.encode("utf-8", "surrogateescape")).hexdigest()
    keep = SLUG_PART_BYTES - _SLUG_HASH_CHARS - 1
    head = encoded[:keep].decode("utf-8", "ignore")
    return f"{head}-{digest[:_SLUG_HASH_CHARS]}"


def base_slug(path: Path) -> str:
    """A log's name without its extension, made safe (:func:`safe_slug_part`); a (rosbag2)
    directory keeps its whole name."""
    absolute = _absolute(path)
    name = absolute.name or "log"
    if absolute.is_dir():
        return safe_slug_part(name)
    stem = Path(name).stem
    return safe_slug_part(stem or name)


def is_safe_slug(slug: str) -> bool:
    """True when ``slug`` names one folder directly inside the output folder."""
    return (
        bool(slug)
        and not slug.startswith(".")
        and not any(char in "/\\" or not (char.isprintable() or char == " ") for char in slug)
        and len(slug.encode("utf-8")) < 255
    )


def slug_folder(output_dir: Path, slug: str) -> Path:
    """``output_dir/slug``, after checking that it is one folder directly inside ``output_dir``
    (a slug is never ``.``, ``..`` or a path, whatever the log was called)."""
    if not is_safe_slug(slug):
        msg = f"internal error, unsafe output folder name {printable(slug)!r}"
        raise ActFoveaError(msg)
    return output_dir / slug


def _slug_candidates(path: Path) -> list[str]:
    """The slug with 0, 1, 2 ... parent folder names in front, most specific last."""
    absolute = _absolute(path)
    base = base_slug(path)
    parents = [safe_slug_part(parent.name) for parent in absolute.parents if parent.name]
    return [
        _SLUG_JOINER.join([*reversed(parents[:depth]), base]) for depth in range(len(parents) + 1)
    ]


def slug_for(paths: Sequence[Path]) -> list[str]:
    """One output folder name per log in ``paths`` (same order), unique and deterministic.

    The slug is the log's file name without extension (a rosbag2 directory keeps its name).
    Logs whose slugs collide (compared case-insensitively, for case-insensitive file systems)
    get their parent folder names prepended, one level at a time, until they differ. Logs in
    the same folder that still collide (``run.mcap`` beside a bag directory ``run``, or the same
    path twice) are numbered ``-2``, ``-3`` ... in the order of their paths. The result depends
    only on the set of paths (and the working directory for relative ones), not on their order.
    """
    candidates = [_slug_candidates(path) for path in paths]
    folders = [str(_absolute(path).parent) for path in paths]
    depth = [0] * len(paths)
    while True:
        slugs = [candidates[i][depth[i]] for i in range(len(paths))]
        groups: dict[str, list[int]] = defaultdict(list)
        for index, slug in enumerate(slugs):
            groups[slug.casefold()].append(index)
        progressed = False
        for members in groups.values():
            member_folders = {folders[i] for i in members}
            if len(member_folders) < 2:
                continue  # siblings: parent names cannot separate them
            for index in members:
                if depth[index] + 1 < len(candidates[index]):
                    depth[index] += 1
                    progressed = True
        if not progressed:
            break
    return _number_duplicates(slugs, paths)


def _number_duplicates(slugs: list[str], paths: Sequence[Path]) -> list[str]:
    groups: dict[str, list[int]] = defaultdict(list)
    for index, slug in enumerate(slugs):
        groups[slug.casefold()].append(index)
    used = {slug.casefold() for slug in slugs}
    result = list(slugs)
    for key in sorted(groups):
        members = sorted(groups[key], key=lambda i: (str(_absolute(paths[i])), slugs[i]))
        number = 2
        for index in members[1:]:
            while f"{slugs[index]}-{number}".casefold() in used:
                number += 1
            result[index] = f"{slugs[index]}-{number}"
            used.add(result[index].casefold())
    return result


# -- writing ---------------------------------------------------------------------------------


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


# -- batches and the summary -----------------------------------------------------------------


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
    for log in logs:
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
    from actfovea_replay.commands.engines import AuditTask, SerialEngine, TaskResult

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
