"""Auditing one log: every step through a fresh monitor, and its report.

Apart from :mod:`~actfovea_replay.commands.audit` (batches) so that the engines that run audits
in worker processes import it without importing the batch code that uses them.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

from actfovea_replay.config import ActFoveaConfig
from actfovea_replay.errors import (
    InputError,
)
from actfovea_replay.ingest.load import EpisodeSource, LoadOptions, no_steps_error
from actfovea_replay.model.roles import Role
from actfovea_replay.monitor.context import MonitorContext, build_context, missing_joints
from actfovea_replay.monitor.core import Monitor
from actfovea_replay.monitor.results import MonitorNote
from actfovea_replay.monitor.tables import StepTableBuilder
from actfovea_replay.report.audit_report import audit_report
from actfovea_replay.report.results import AuditOutcome, AuditProgress

if TYPE_CHECKING:
    from actfovea_replay.model.episode import Step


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


def evidence_note(source: EpisodeSource, context: MonitorContext) -> MonitorNote:
    """Which evidence the log allowed: the kinematic reference (forward kinematics from
    joint states and a URDF, or a logged end-effector pose used directly), the cameras that
    could be projected, and the clocks the images carry."""
    roles = {key.role for key in source.roles.topic_roles.values()}
    if context.kinematics is not None and Role.JOINT_STATES in roles:
        reference = "forward kinematics (joint states and URDF)"
    elif Role.EE_POSE in roles:
        reference = "end-effector pose used directly (no forward kinematics, no arm silhouette)"
    else:
        reference = "none"
    projected = sorted(view for view, camera in context.cameras.items() if camera is not None)
    unprojected = sorted(view for view, camera in context.cameras.items() if camera is None)
    clocks = {
        str(key): report.header
        for key, report in source.clock_reports().items()
        if key.role is Role.CAMERA_IMAGE
    }
    dataset = source.reader.format.value.startswith(("lerobot", "robomimic"))
    stamps = (
        "the dataset's row times (frames carry their row's timestamp; no recorder clocks)"
        if dataset
        else "log time and header stamps where logged"
    )
    message = (
        f"kinematic reference: {reference}; projected cameras: {', '.join(projected) or 'none'}"
        + (f"; image-plane evidence only: {', '.join(unprojected)}" if unprojected else "")
        + f"; clocks: {stamps}"
    )
    return MonitorNote(
        code="evidence",
        message=message,
        values={
            "kinematic_reference": reference,
            "projected_cameras": projected,
            "image_plane_only_cameras": unprojected,
            "image_header_stamps": clocks,
        },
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
        source.require_roles(source.monitor_roles(), "the audit")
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
        source.require_evidence(source.monitor_roles(), "the audit")
        findings = tuple(monitor.findings())
        notes = tuple(monitor.notes())
        if source.reader.role_hints is not None:
            # A dataset: say which evidence it allowed (no calibration, no joints, no clocks
            # are the rule there); a log's report keeps its notes (and its golden).
            notes = (*notes, evidence_note(source, context))
        problems = tuple(source.problems)
        document = audit_report(
            path,
            source,
            context,
            config,
            steps=len(table),
            invalid=invalid,
            first_ns=first_ns,
            last_ns=last_ns,
            findings=findings,
            notes=notes,
            capsules=monitor.reference.capsules,
        )
        return AuditOutcome(
            log_name=source.name,
            log_format=source.reader.format.value,
            report=document,
            steps=table.to_arrow(),
            findings=findings,
            notes=notes,
            problems=problems,
        )
