"""``actfovea info``: what a log holds, as the method will see it.

:func:`info_one` returns a :class:`LogInfo`; :func:`info_to_dict` gives its JSON form (integer
nanoseconds as strings, as ``mcap cat --format ndjson`` prints them) and :func:`format_info` the
human one. Neither touches argv or the terminal.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

from actfovea_replay.errors import ExitCode, printable
from actfovea_replay.ingest.load import EpisodeSource, LoadOptions, TopicStats, no_steps_error
from actfovea_replay.ingest.problems import Problem, lost_message_count
from actfovea_replay.model.calibration import CameraCalibration
from actfovea_replay.model.policy import POLICY_KEYS, PolicyMetadata
from actfovea_replay.model.robot_geometry import (
    Capsule,
    MeshGeometry,
    geometry_dict,
    geometry_summary,
)
from actfovea_replay.model.roles import Role, RoleKey
from actfovea_replay.model.tables import step_rows
from actfovea_replay.monitor.silhouette import JointSegment, chain_capsules, robot_capsules

NS_PER_S = 1e9


@dataclass(frozen=True, slots=True, kw_only=True)
class TopicInfo:
    """One topic: its role, type, count, rate range and clocks."""

    topic: str
    role: str | None
    type_name: str
    encoding: str
    count: int
    rate_min_hz: float | None
    rate_max_hz: float | None
    publish_clock: str | None
    header_stamps: bool | None
    header_lag_median_ns: int | None
    header_lag_max_ns: int | None
    header_lags_log_time: bool | None
    dropped: int


@dataclass(frozen=True, slots=True, kw_only=True)
class LogInfo:
    """Everything ``info`` reports about one log."""

    file: str
    format: str
    start_ns: int | None
    end_ns: int | None
    steps: int
    invalid_steps: int
    topics: tuple[TopicInfo, ...]
    roles_source: str
    cameras: tuple[CameraCalibration, ...]
    camera_topics: dict[str, tuple[str | None, str | None]]
    urdf_source: str
    robot_name: str | None
    joints: tuple[str, ...]
    ee_link: str | None
    ee_link_source: str
    base_frame: str | None
    # The silhouette's capsules (what the audit would draw) and the URDF's meshes.
    capsules: tuple[Capsule, ...]
    meshes: MeshGeometry
    policy: PolicyMetadata
    problems: tuple[Problem, ...]
    step_table: tuple[dict[str, int | float | bool | None], ...] | None
    # What a dataset reader assumed (roles detected from feature names, a default rate, ...).
    assumptions: tuple[str, ...] = ()

    @property
    def exit_code(self) -> ExitCode:
        """DEGRADED when any problem degrades the read, else OK."""
        return ExitCode.DEGRADED if any(p.kind.degrades for p in self.problems) else ExitCode.OK

    @property
    def duration_ns(self) -> int:
        """Log time from the first to the last message of the topics with a role."""
        if self.start_ns is None or self.end_ns is None:
            return 0
        return self.end_ns - self.start_ns


def _rate(stats: TopicStats) -> tuple[float | None, float | None]:
    """(min, max) instantaneous rate in Hz from the longest and shortest gaps between messages."""
    if stats.min_period_ns is None or stats.max_period_ns is None:
        return None, None
    return NS_PER_S / stats.max_period_ns, NS_PER_S / stats.min_period_ns


def info_one(
    path: Path, options: LoadOptions | None = None, *, with_steps: bool = False
) -> LogInfo:
    """Read ``path`` once (images are not decoded) and describe it."""
    options = options or LoadOptions()
    lag_warn_ns = int(options.config.ingest.header_lag_warn_ms * 1e6)
    with EpisodeSource(path, options) as source:
        steps = list(source.steps(keep_images=False))
        if not steps:
            raise no_steps_error(source)
        reports = source.clock_reports()
        topics = []
        for topic, channel in source.channels.items():
            key: RoleKey | None = source.roles.topic_roles.get(topic)
            stats = source.stats.get(topic)
            report = reports.get(key) if key is not None else None
            rate_min, rate_max = _rate(stats) if stats is not None else (None, None)
            median = report.header_lag_median_ns if report else None
            topics.append(
                TopicInfo(
                    topic=topic,
                    role=None if key is None else str(key),
                    type_name=channel.type_name,
                    encoding=channel.encoding.value,
                    count=stats.count if stats is not None else channel.message_count,
                    rate_min_hz=rate_min,
                    rate_max_hz=rate_max,
                    publish_clock=None if report is None else report.publish.value,
                    header_stamps=None if report is None else report.header,
                    header_lag_median_ns=median,
                    header_lag_max_ns=report.header_lag_max_ns if report else None,
                    header_lags_log_time=None if median is None else median > lag_warn_ns,
                    dropped=stats.dropped if stats is not None else 0,
                )
            )
        firsts = [s.first_log_ns for s in source.stats.values() if s.first_log_ns is not None]
        lasts = [s.last_log_ns for s in source.stats.values() if s.last_log_ns is not None]
        robot = source.robot
        ee_link, ee_source = _ee_link(source)
        camera_topics = {
            view: (
                source.roles.topic_of(Role.CAMERA_IMAGE, view),
                source.roles.topic_of(Role.CAMERA_INFO, view),
            )
            for view in source.views
        }
        return LogInfo(
            file=source.name,
            format=source.reader.format.value,
            start_ns=min(firsts) if firsts else None,
            end_ns=max(lasts) if lasts else None,
            steps=len(steps),
            invalid_steps=sum(not s.valid for s in steps),
            topics=tuple(topics),
            roles_source=source.roles.source,
            cameras=tuple(source.calibration.cameras[v] for v in source.views),
            camera_topics=camera_topics,
            urdf_source=source.calibration.urdf_source,
            robot_name=None if robot is None else robot.name,
            joints=() if robot is None else robot.joint_names,
            ee_link=ee_link,
            ee_link_source=ee_source,
            base_frame=source.calibration.base_frame,
            capsules=_capsules(source),
            meshes=source.calibration.meshes,
            policy=source.policy,
            problems=tuple(source.problems),
            assumptions=source.reader.assumptions,
            step_table=tuple(step_rows(steps, source.views)) if with_steps else None,
        )


def _capsules(source: EpisodeSource) -> tuple[Capsule, ...]:
    """The silhouette's capsules as the audit composes them (``monitor/reference.py``): the
    chain's (radius aside, which the audit scales by the arm's reach), the URDF's primitives
    and the fitted meshes; none without a URDF."""
    robot = source.robot
    if robot is None or source.calibration.urdf_xml is None:
        return ()
    segments = tuple(
        JointSegment(parent=joint.parent, child=joint.child, offset_m=joint.origin[:3, 3])
        for joint in robot.joints
    )
    chain = chain_capsules(segments, robot.links, (), radius_m=1.0)
    return robot_capsules(
        source.calibration.urdf_xml, robot.links, chain, source.calibration.meshes.capsules
    )


def _ee_link(source: EpisodeSource) -> tuple[str | None, str]:
    """The end-effector link: the policy's ``ee_link`` if the URDF has it, else a config guess."""
    robot = source.robot
    if robot is None:
        return source.policy.ee_link, "policy metadata (no URDF to check it against)"
    if source.policy.ee_link is not None and source.policy.ee_link in robot.links:
        return source.policy.ee_link, "policy metadata"
    for candidate in source.options.config.kinematics.tcp_link_candidates:
        if candidate in robot.links:
            return candidate, "kinematics.tcp_link_candidates"
    return robot.ee_link, "URDF guess: a tcp-named link, else the deepest leaf link"


# -- rendering ------------------------------------------------------------------------------


def _ns(value: int | None) -> str | None:
    return None if value is None else str(value)


def info_to_dict(info: LogInfo) -> dict[str, Any]:
    """JSON form of :class:`LogInfo`: integer nanoseconds as strings, keys stable."""
    lost, lower_bound = lost_message_count([p for p in info.problems if p.kind.degrades])
    return {
        "file": info.file,
        "format": info.format,
        "start_ns": _ns(info.start_ns),
        "end_ns": _ns(info.end_ns),
        "duration_ns": str(info.duration_ns),
        "steps": info.steps,
        "invalid_steps": info.invalid_steps,
        "roles_source": info.roles_source,
        "assumptions": list(info.assumptions),
        "topics": [
            {
                "topic": t.topic,
                "role": t.role,
                "type": t.type_name,
                "encoding": t.encoding,
                "count": t.count,
                "rate_hz": None
                if t.rate_min_hz is None
                else {"min": round(t.rate_min_hz, 3), "max": round(t.rate_max_hz or 0.0, 3)},
                "clocks": None
                if t.publish_clock is None
                else {
                    "log_time": True,
                    "publish_time": t.publish_clock,
                    "header_stamp": t.header_stamps,
                },
                "header_lag_ns": None
                if t.header_lag_median_ns is None
                else {"median": _ns(t.header_lag_median_ns), "max": _ns(t.header_lag_max_ns)},
                "header_lags_log_time": t.header_lags_log_time,
                "dropped": t.dropped,
            }
            for t in info.topics
        ],
        "cameras": [_camera_dict(c, info.camera_topics[c.view]) for c in info.cameras],
        "robot": {
            "urdf_source": info.urdf_source,
            "name": info.robot_name,
            "joints": list(info.joints),
            "ee_link": info.ee_link,
            "ee_link_source": info.ee_link_source,
            "base_frame": info.base_frame,
            "geometry": geometry_dict(info.capsules, info.meshes),
        },
        "policy": {
            "source": info.policy.source,
            **{key: _plain(getattr(info.policy, key)) for key in POLICY_KEYS},
        },
        "problems": [
            {
                "kind": p.kind.value,
                "degrades": p.kind.degrades,
                "topic": p.topic,
                "log_ns": _ns(p.log_ns),
                "detail": p.detail,
                "lost_messages": p.lost_messages,
            }
            for p in info.problems
        ],
        "lost_messages": {"count": lost, "lower_bound": lower_bound},
        "exit_code": int(info.exit_code),
        **(
            {"step_table": [_json_row(row) for row in info.step_table]}
            if info.step_table is not None
            else {}
        ),
    }


def _plain(value: object) -> object:
    return getattr(value, "value", value)


def _json_row(row: dict[str, int | float | bool | None]) -> dict[str, object]:
    return {k: str(v) if k.endswith("_ns") and v is not None else v for k, v in row.items()}


def _camera_dict(
    camera: CameraCalibration, topics: tuple[str | None, str | None]
) -> dict[str, Any]:
    intrinsics = camera.intrinsics
    extrinsics = camera.extrinsics
    return {
        "view": camera.view,
        "image_topic": topics[0],
        "info_topic": topics[1],
        "optical_frame": camera.optical_frame,
        "intrinsics": None
        if intrinsics is None
        else {
            "width": intrinsics.width,
            "height": intrinsics.height,
            "fx": float(intrinsics.k[0, 0]),
            "fy": float(intrinsics.k[1, 1]),
            "cx": float(intrinsics.k[0, 2]),
            "cy": float(intrinsics.k[1, 2]),
            "distortion_model": intrinsics.distortion_model,
            "distortion": [float(v) for v in intrinsics.distortion],
        },
        "extrinsics": {"source": "missing"}
        if extrinsics is None
        else {
            "source": extrinsics.source.value,
            "parent_frame": extrinsics.parent_frame,
            "mount": "robot link" if extrinsics.on_robot_link else "fixed",
            "translation_m": [round(float(v), 6) for v in extrinsics.parent_from_optical[:3, 3]],
        },
    }


def _fmt_rate(topic: TopicInfo) -> str:
    if topic.rate_min_hz is None or topic.rate_max_hz is None:
        return "-"
    if abs(topic.rate_max_hz - topic.rate_min_hz) < 0.05:
        return f"{topic.rate_min_hz:.1f} Hz"
    return f"{topic.rate_min_hz:.1f}..{topic.rate_max_hz:.1f} Hz"


def _fmt_clocks(topic: TopicInfo) -> str:
    if topic.publish_clock is None:
        return "-"
    parts = ["log"]
    if topic.publish_clock != "absent":
        parts.append("publish" + ("(=log)" if topic.publish_clock == "equals_log_time" else ""))
    if topic.header_stamps:
        lag = (topic.header_lag_median_ns or 0) / 1e6
        parts.append(f"header(lag {lag:.1f} ms{' LAGS' if topic.header_lags_log_time else ''})")
    return "+".join(parts)


def _age_ms(row: dict[str, int | float | bool | None], column: str) -> str:
    """How old a role's latest message is at the step, in ms (log time difference)."""
    value, t_ns = row.get(column), row["t_ns"]
    if not isinstance(value, int) or not isinstance(t_ns, int):
        return "-"
    return f"{(t_ns - value) / 1e6:.1f}"


def _format_steps(info: LogInfo) -> list[str]:
    """The step table: per step its log time, validity, chunk bookkeeping and message ages."""
    assert info.step_table is not None
    views = [camera.view for camera in info.cameras]
    header = ["step", "t_ns", "valid", "query", "joints_ms", *[f"{v}_ms" for v in views]]
    rows = [header]
    for row in info.step_table:
        query = row["chunk_query_step"]
        rows.append(
            [
                str(row["step"]),
                str(row["t_ns"]),
                "yes" if row["valid"] else "NO",
                "-" if query is None else str(query),
                _age_ms(row, "joint_state_log_ns"),
                *[_age_ms(row, f"{v}_log_ns") for v in views],
            ]
        )
    widths = [max(len(r[i]) for r in rows) for i in range(len(header))]
    lines = ["  steps (ages: log time of the step minus log time of the message used):"]
    lines.extend(
        "    " + "  ".join(cell.rjust(width) for cell, width in zip(r, widths, strict=True))
        for r in rows
    )
    return lines


def format_info(info: LogInfo) -> str:
    """A human-readable report of one log."""
    lines = [
        f"{info.file}",
        f"  format:    {info.format}",
        f"  duration:  {info.duration_ns / NS_PER_S:.3f} s"
        + (f" (log time {info.start_ns} .. {info.end_ns} ns)" if info.start_ns is not None else ""),
        f"  steps:     {info.steps}"
        + (f" ({info.invalid_steps} invalid)" if info.invalid_steps else ""),
        f"  roles:     {info.roles_source}",
        *(f"  assumed:   {printable(text)}" for text in info.assumptions),
        "  topics:",
    ]
    rows = [("topic", "role", "type", "count", "rate", "clocks")]
    for t in info.topics:
        rows.append(
            (
                printable(t.topic),
                t.role or "-",
                printable(t.type_name),
                str(t.count),
                _fmt_rate(t),
                _fmt_clocks(t),
            )
        )
    widths = [max(len(row[i]) for row in rows) for i in range(len(rows[0]))]
    for row in rows:
        lines.append(
            "    " + "  ".join(cell.ljust(w) for cell, w in zip(row, widths, strict=True)).rstrip()
        )
    lines.append("  cameras:")
    if not info.cameras:
        lines.append("    none")
    for camera in info.cameras:
        image_topic, _ = info.camera_topics[camera.view]
        intr = camera.intrinsics
        intr_text = (
            "no camera_info"
            if intr is None
            else f"{intr.width}x{intr.height} fx={intr.k[0, 0]:.1f} fy={intr.k[1, 1]:.1f} "
            f"cx={intr.k[0, 2]:.1f} cy={intr.k[1, 2]:.1f} "
            f"{intr.distortion_model or 'no distortion model'}"
        )
        extr = camera.extrinsics
        extr_text = (
            f"extrinsics missing (no /tf_static chain from {camera.optical_frame})"
            if extr is None
            else f"{camera.optical_frame} in {extr.parent_frame} "
            f"({'on robot link' if extr.on_robot_link else 'fixed'}, from {extr.source.value})"
        )
        lines.append(f"    {camera.view}: {image_topic}; {intr_text}; {extr_text}")
    lines.append(f"  robot:     {info.robot_name or '-'} (URDF from {info.urdf_source})")
    if info.joints:
        lines.append(f"    joints:  {', '.join(info.joints)}")
    lines.append(f"    ee link: {info.ee_link or '-'} ({info.ee_link_source})")
    if info.robot_name is not None:
        lines.append(f"    geometry: {geometry_summary(info.capsules, info.meshes)}")
    lines.append(f"  policy:    from {info.policy.source}")
    for key in POLICY_KEYS:
        value = getattr(info.policy, key)
        if value is not None:
            lines.append(f"    {key}: {_plain(value)}")
    if info.step_table is not None:
        lines.extend(_format_steps(info))
    degrading = [p for p in info.problems if p.kind.degrades]
    if degrading:
        lost, lower = lost_message_count(degrading)
        lines.append(
            f"  degraded:  {len(degrading)} problem(s), "
            f"{'at least ' if lower else ''}{lost} message(s) lost"
        )
    # Names, topics and text come from the log: escaped, so each stays on its line.
    return "\n".join(printable(line) for line in lines)
