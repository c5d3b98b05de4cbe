"""The ``report.json`` document of one audited log (``schemas/report.schema.json``)."""

from __future__ import annotations

import os
from collections.abc import Sequence
from enum import Enum
from pathlib import Path
from typing import Any

from actfovea_replay import __version__
from actfovea_replay.config import ActFoveaConfig
from actfovea_replay.ingest.load import EpisodeSource
from actfovea_replay.ingest.problems import Problem, lost_message_count
from actfovea_replay.jsonready import json_ready
from actfovea_replay.model.policy import POLICY_KEYS
from actfovea_replay.model.robot_geometry import Capsule, geometry_dict
from actfovea_replay.model.roles import Role
from actfovea_replay.monitor.context import MonitorContext
from actfovea_replay.monitor.results import Finding, MonitorNote
from actfovea_replay.report.files import REPORT_SCHEMA_VERSION, TOOL_NAME, validate_document
from actfovea_replay.report.identity import absolute_path, log_identity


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


def _scrub_paths(document: Any, path: Path) -> Any:
    """Replace any absolute path of the log or its folder that crept into a string."""
    absolute = absolute_path(path)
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


def audit_report(
    path: Path,
    source: EpisodeSource,
    context: MonitorContext,
    config: ActFoveaConfig,
    *,
    steps: int,
    invalid: int,
    first_ns: int,
    last_ns: int,
    findings: Sequence[Finding],
    notes: Sequence[MonitorNote],
    capsules: Sequence[Capsule],
) -> dict[str, Any]:
    """The JSON-ready report of the log at ``path``, validated against its schema
    (``capsules``: the robot silhouette the monitor used, summarized per source)."""
    problems = tuple(source.problems)
    report = {
        "schema_version": REPORT_SCHEMA_VERSION,
        "tool": {"name": TOOL_NAME, "version": __version__},
        "log": log_identity(path, log_format=source.reader.format.value),
        "config": config.to_dict(),
        "config_hash": config.config_hash(),
        "policy": {
            "source": source.policy.source,
            **{key: _plain(getattr(source.policy, key)) for key in POLICY_KEYS},
        },
        "robot": {
            "name": None if source.robot is None else source.robot.name,
            "urdf_source": source.calibration.urdf_source,
            "tcp_link": context.tcp_link,
            "geometry": geometry_dict(tuple(capsules), source.calibration.meshes),
        },
        "steps": {
            "count": steps,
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
    document: dict[str, Any] = _scrub_paths(json_ready(report, keep_exact=("config",)), path)
    validate_document(document, "report", file=source.name)
    return document
