"""Send a :class:`~actfovea_replay.viz.recording.RecordingPlan` to Rerun (the only Rerun user).

One explicit ``RecordingStream`` per log (never the global one), strict mode on, the plan's
static commands first, then the bulk series with ``send_columns``, the events and the per-step
commands on the ``step`` and ``log_time`` timelines, and the default blueprint.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from actfovea_replay.atomic import temporary_sibling
from actfovea_replay.viz.recording import (
    LOG_TIME_TIMELINE,
    MCAP_LOG_TIME_TIMELINE,
    STEP_TIMELINE,
    ColumnCommand,
    LayoutSpec,
    LogCommand,
    RecordingPlan,
    ViewSpec,
)


def _archetype(command: LogCommand) -> Any:
    import rerun as rr

    factory = getattr(rr, command.archetype)
    fields = {key: value for key, value in command.fields.items() if value is not None}
    if command.archetype == "AnnotationContext":
        return factory(fields["context"])
    if command.archetype == "ViewCoordinates":
        return getattr(rr.ViewCoordinates, fields["xyz"])
    if "camera_xyz" in fields:  # named conventions (RDF) map to the viewer's constants
        fields["camera_xyz"] = getattr(rr.ViewCoordinates, fields["camera_xyz"])
    if "array_format" in fields:
        fields["array_format"] = getattr(rr.Box2DFormat, fields["array_format"])
    return factory(**fields)


def _log(stream: Any, command: LogCommand) -> None:
    if command.static:
        stream.log(command.entity, _archetype(command), static=True)
        return
    stream.set_time(STEP_TIMELINE, sequence=int(command.step or 0))
    if command.t_ns is not None:
        stamp = np.datetime64(int(command.t_ns), "ns")
        stream.set_time(LOG_TIME_TIMELINE, timestamp=stamp)
        stream.set_time(MCAP_LOG_TIME_TIMELINE, timestamp=stamp)
    stream.log(command.entity, _archetype(command))


def _send_column(stream: Any, column: ColumnCommand) -> None:
    import rerun as rr

    stream.send_columns(
        column.entity,
        indexes=[
            rr.TimeColumn(STEP_TIMELINE, sequence=column.steps),
            rr.TimeColumn(LOG_TIME_TIMELINE, timestamp=column.t_ns.astype("datetime64[ns]")),
            rr.TimeColumn(MCAP_LOG_TIME_TIMELINE, timestamp=column.t_ns.astype("datetime64[ns]")),
        ],
        columns=rr.Scalars.columns(scalars=column.values),
    )


def _view(spec: ViewSpec) -> Any:
    import rerun.blueprint as rrb

    factory = getattr(rrb, spec.kind)
    arguments: dict[str, Any] = {"name": spec.name, "origin": spec.origin}
    if spec.contents:
        arguments["contents"] = list(spec.contents)
    return factory(**arguments)


def blueprint(layout: LayoutSpec) -> Any:
    """The ``rerun.blueprint.Blueprint`` of a layout: cameras | plots | 3D, side by side."""
    import rerun.blueprint as rrb

    cameras = [_view(spec) for spec in layout.cameras]
    plots = [_view(spec) for spec in layout.plots]
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(*cameras) if cameras else rrb.Vertical(),
            rrb.Vertical(*plots),
            _view(layout.spatial),
            column_shares=[1.0, 1.4, 1.0],
        ),
        rrb.TimePanel(timeline=STEP_TIMELINE),
        collapse_panels=False,
    )


def new_stream(plan: RecordingPlan) -> Any:
    """An explicit recording stream for ``plan`` (its application and recording ids)."""
    import rerun as rr

    rr.set_strict_mode(True)
    # No automatic properties: they stamp the wall-clock time of this run as the recording's
    # start. The recording starts at the log's first step instead.
    stream = rr.RecordingStream(
        plan.application_id, recording_id=plan.recording_id, send_properties=False
    )
    stream.send_recording_name(plan.recording_name)
    if plan.start_ns is not None:
        stream.send_recording_start_time_nanos(plan.start_ns)
    return stream


def send_plan(stream: Any, plan: RecordingPlan) -> int:
    """Send every command of ``plan`` to ``stream``; returns the number of per-step commands."""
    for command in plan.static:
        _log(stream, command)
    for column in plan.columns:
        _send_column(stream, column)
    for command in plan.events:
        _log(stream, command)
    count = 0
    for command in plan.steps:
        _log(stream, command)
        count += 1
    return count


@dataclass(frozen=True, slots=True, kw_only=True)
class SinkTargets:
    """Where a recording goes: an ``.rrd`` file, a spawned viewer, a served web viewer."""

    rrd: Path | None = None
    spawn: bool = False
    serve_web: bool = False
    web_port: int | None = None


def send_recording(plan: RecordingPlan, targets: SinkTargets) -> tuple[int, str | None]:
    """Send ``plan`` to every target; returns (per-step commands, the web viewer's URL).

    The ``.rrd`` file is written to a temp file beside it and renamed when complete, so an
    interrupted run never leaves a truncated recording under the final name.
    """
    import rerun as rr

    layout = blueprint(plan.layout)
    stream = new_stream(plan)
    temp: Path | None = None
    url: str | None = None
    sinks: list[Any] = []
    if targets.rrd is not None:
        temp = temporary_sibling(targets.rrd, directory=False)
        sinks.append(rr.FileSink(str(temp)))
    if targets.spawn:
        rr.spawn(connect=False)
        sinks.append(rr.GrpcSink())
    if targets.serve_web:
        server = rr.GrpcServerSink()
        sinks.append(server)
        url = str(server.uri)
    try:
        if sinks:
            stream.set_sinks(*sinks, default_blueprint=layout)
        if url is not None:
            rr.serve_web_viewer(web_port=targets.web_port, open_browser=False, connect_to=url)
        count = send_plan(stream, plan)
        stream.flush()
        if temp is not None and targets.rrd is not None:
            stream.disconnect()
            temp.replace(targets.rrd)
            temp = None
    finally:
        if temp is not None:
            temp.unlink(missing_ok=True)
    return count, url
