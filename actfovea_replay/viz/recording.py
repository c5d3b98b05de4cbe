"""The Rerun recording of an audit as plain log commands (pure: no Rerun, no files).

:func:`plan_recording` turns one log's audit (and replay) results plus its scene (camera frames,
foveae, tcp and chunk paths, camera poses) into a :class:`RecordingPlan`: static commands
(camera intrinsics, series styles, the mask's annotation context), bulk time series (one
:class:`ColumnCommand` per scalar series, sent with ``send_columns``), per-step commands (images,
preserve masks, contact centres, corridors, overlay boxes, camera poses, the tcp and the chunk's
predicted path) and events (router state changes, findings as labelled ranges, a text log of
findings and decisions). :mod:`actfovea_replay.viz.rerun_sink` sends a plan to a Rerun
``RecordingStream``; tests inspect a plan directly.

Entity layout (``<view>`` per camera)::

    world                                  right-handed, z up (the robot's world frame)
    world/cameras/<view>                   Transform3D (T_world_optical) + Pinhole (frustum)
    world/cameras/<view>/image             Image / EncodedImage (the camera's frames)
    world/cameras/<view>/image/preserve    SegmentationImage: the preserve mask M_t (Eq. 2)
    world/cameras/<view>/image/contact     Points2D: c_t, the projected contact centre
    world/cameras/<view>/image/corridor    LineStrips2D: Gamma_t, the projected motion corridor
    world/cameras/<view>/image/observed    Points2D: the observed centre
    world/cameras/<view>/image/overlay     Boxes2D: detected overlay region
    world/tcp, world/tcp/path              Points3D (the tcp), LineStrips3D (its whole path)
    world/chunk                            LineStrips3D: the chunk's predicted tcp path
    risk/R, risk/raw, risk/ema             Scalars: R_t, r_t and its EMA (Eq. 4)
    consistency/<view>/<component>         Scalars: each camera's consistency and components
    lag/frames                             Scalars: the estimated visual lag
    verifier/<candidate>                   Scalars: V_k of each candidate (replay results)
    router/state, findings/<type>          StateChange: router state; findings as ranges
    log/findings, log/decisions            TextLog
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any, Final

import numpy as np
import pandas as pd
from numpy.typing import NDArray

from actfovea_replay.monitor.foveation import preserve_mask
from actfovea_replay.settings.foveation import FoveationConfig
from actfovea_replay.viz.scene import AuditResults, CameraInfo, SceneStep, row_box, row_point

APPLICATION_ID: Final = "actfovea"
"""The Rerun application id of every recording this tool writes."""
STEP_TIMELINE: Final = "step"
"""Sequence timeline: the control step index."""
LOG_TIME_TIMELINE: Final = "log_time"
"""Timestamp timeline: the log's own time of each step (ns since the Unix epoch)."""
MCAP_LOG_TIME_TIMELINE: Final = "message_log_time"
"""The same times under the name Rerun's MCAP importer (``rerun mcap convert``) gives a message's
log time, so a converted source log and this recording scroll together on one timeline."""

CONSISTENCY_COMPONENTS: Final = (
    "consistency",
    "geometric",
    "corridor",
    "dynamic",
    "temporal",
    "proprio",
)
"""Per-camera columns of ``steps.parquet`` plotted as consistency series (Eq. 3)."""
CANDIDATES: Final = ("raw", "foveated", "stabilized", "deblended")
"""Candidate observations whose verifier score V_k (Eq. 6) ``decisions.parquet`` carries."""

MASK_OPACITY: Final = 0.35
"""Opacity of the preserve-mask overlay on the camera image."""
MASK_COLOR: Final = (80, 200, 255, 255)
"""RGBA of preserved pixels (the annotation context's class 1)."""
CONTACT_COLOR: Final = (255, 64, 64, 255)
"""RGBA of the projected contact centre c_t."""
CORRIDOR_COLOR: Final = (255, 200, 0, 255)
"""RGBA of the projected corridor Gamma_t."""
OBSERVED_COLOR: Final = (64, 255, 64, 255)
"""RGBA of the observed centre."""
OVERLAY_COLOR: Final = (255, 0, 255, 255)
"""RGBA of a detected overlay box."""
TCP_COLOR: Final = (220, 220, 220, 255)
"""RGBA of the tcp and its path in 3D."""
CHUNK_COLOR: Final = (255, 140, 0, 255)
"""RGBA of the predicted chunk path in 3D."""
POINT_RADIUS_PX: Final = 2.5
"""Radius of the 2D centre markers [ui points]."""
FRUSTUM_DEPTH_M: Final = 0.15
"""Drawn depth of a camera frustum in 3D [m]."""

SERIES_COLORS: Final[Mapping[str, tuple[int, int, int]]] = MappingProxyType(
    {
        "risk/R": (230, 60, 60),
        "risk/raw": (240, 150, 150),
        "risk/ema": (150, 60, 60),
        "lag/frames": (60, 120, 230),
    }
)
"""Colours of the main series; the others use the viewer's palette."""


@dataclass(frozen=True, slots=True, kw_only=True, eq=False)
class LogCommand:
    """Log ``archetype(**fields)`` at ``entity``, at ``step``/``t_ns`` (both None: static).

    ``archetype`` names a ``rerun`` archetype class (``"Points2D"``); ``fields`` are its keyword
    arguments as numpy arrays and Python scalars.
    """

    entity: str
    archetype: str
    fields: Mapping[str, Any]
    step: int | None = None
    t_ns: int | None = None

    @property
    def static(self) -> bool:
        """Whether the command is timeless (logged once, valid at every time)."""
        return self.step is None


@dataclass(frozen=True, slots=True, kw_only=True, eq=False)
class ColumnCommand:
    """A scalar series sent in bulk: ``values[i]`` at ``steps[i]`` / ``t_ns[i]``."""

    entity: str
    steps: NDArray[np.int64]
    t_ns: NDArray[np.int64]
    values: NDArray[np.float64]


@dataclass(frozen=True, slots=True, kw_only=True)
class ViewSpec:
    """One view of the default blueprint: its kind (a ``rerun.blueprint`` class), name, origin."""

    kind: str
    name: str
    origin: str
    contents: tuple[str, ...] = ()


@dataclass(frozen=True, slots=True, kw_only=True)
class LayoutSpec:
    """The default blueprint: camera views in a grid, plots stacked, and the 3D view."""

    cameras: tuple[ViewSpec, ...]
    plots: tuple[ViewSpec, ...]
    spatial: ViewSpec

    def views(self) -> tuple[ViewSpec, ...]:
        """Every view, cameras first."""
        return (*self.cameras, *self.plots, self.spatial)


@dataclass(frozen=True, slots=True, kw_only=True, eq=False)
class RecordingPlan:
    """Everything to send for one log."""

    application_id: str
    recording_id: str
    recording_name: str
    static: tuple[LogCommand, ...]
    columns: tuple[ColumnCommand, ...]
    events: tuple[LogCommand, ...]
    layout: LayoutSpec
    steps: Iterator[LogCommand] = field(default_factory=lambda: iter(()))
    start_ns: int | None = None
    """The log time of the first step (the recording's start time)."""


def recording_id(report: Mapping[str, Any]) -> str:
    """The recording id: the log's content hash, so every tool that derives it agrees."""
    content = str(report.get("log", {}).get("content_hash", ""))
    return content.removeprefix("sha256:") or "unknown-log"


def camera_entity(view: str) -> str:
    """The entity of a camera (its pose and pinhole)."""
    return f"world/cameras/{view}"


def image_entity(view: str) -> str:
    """The entity of a camera's image (the origin of its 2D view)."""
    return f"{camera_entity(view)}/image"


def default_layout(views: Sequence[str], *, with_verifier: bool) -> LayoutSpec:
    """The blueprint a recording opens with (pure description; the sink builds it)."""
    cameras = tuple(
        ViewSpec(kind="Spatial2DView", name=view, origin=camera_entity(view)) for view in views
    )
    plots = [
        ViewSpec(kind="TimeSeriesView", name="Risk R_t", origin="risk"),
        ViewSpec(kind="TimeSeriesView", name="Consistency per camera", origin="consistency"),
        ViewSpec(kind="TimeSeriesView", name="Estimated lag [frames]", origin="lag"),
    ]
    if with_verifier:
        plots.append(ViewSpec(kind="TimeSeriesView", name="Verifier V_k", origin="verifier"))
    plots.extend(
        [
            ViewSpec(
                kind="StateTimelineView",
                name="Router state and findings",
                origin="/",
                contents=("router/**", "findings/**"),
            ),
            ViewSpec(kind="TextLogView", name="Findings and decisions", origin="log"),
        ]
    )
    return LayoutSpec(
        cameras=cameras,
        plots=tuple(plots),
        spatial=ViewSpec(kind="Spatial3DView", name="Robot and cameras", origin="world"),
    )


# -- static ---------------------------------------------------------------------------------


def series_name(entity: str) -> str:
    """A series' legend name: its path below the plot's origin (``wrist/dynamic``, ``R``)."""
    return entity.split("/", 1)[-1]


def static_commands(cameras: Mapping[str, CameraInfo], series: Iterable[str]) -> list[LogCommand]:
    """Coordinates, pinholes, the mask's annotation context and the series' styles."""
    commands = [
        LogCommand(entity="world", archetype="ViewCoordinates", fields={"xyz": "RIGHT_HAND_Z_UP"})
    ]
    for view, camera in cameras.items():
        if camera.k is None or camera.width <= 0:
            continue
        commands.append(
            LogCommand(
                entity=camera_entity(view),
                archetype="Pinhole",
                fields={
                    "image_from_camera": np.asarray(camera.k, dtype=np.float64),
                    "resolution": [camera.width, camera.height],
                    "camera_xyz": "RDF",
                    "image_plane_distance": FRUSTUM_DEPTH_M,
                },
            )
        )
        commands.append(
            LogCommand(
                entity=f"{image_entity(view)}/preserve",
                archetype="AnnotationContext",
                fields={"context": [(0, "background", (0, 0, 0, 0)), (1, "preserve", MASK_COLOR)]},
            )
        )
    for entity in series:
        style: dict[str, Any] = {"names": series_name(entity), "widths": 1.5}
        color = SERIES_COLORS.get(entity)
        if color is not None:
            style["colors"] = [color]
        commands.append(LogCommand(entity=entity, archetype="SeriesLines", fields=style))
    return commands


# -- series ---------------------------------------------------------------------------------


def _column(steps: pd.DataFrame, name: str) -> NDArray[np.float64] | None:
    if name not in steps.columns:
        return None
    return np.asarray(pd.to_numeric(steps[name], errors="coerce"), dtype=np.float64)


def _series(
    entity: str, step: NDArray[np.int64], t_ns: NDArray[np.int64], values: Any
) -> ColumnCommand | None:
    values = np.asarray(values, dtype=np.float64)
    keep = np.isfinite(values)
    if not keep.any():
        return None
    return ColumnCommand(entity=entity, steps=step[keep], t_ns=t_ns[keep], values=values[keep])


def column_commands(results: AuditResults) -> list[ColumnCommand]:
    """The scalar series of ``steps.parquet`` (and ``decisions.parquet``), NaN samples dropped."""
    steps = results.steps
    step = np.asarray(steps["step"], dtype=np.int64)
    t_ns = np.asarray(steps["t_ns"], dtype=np.int64)
    wanted: list[tuple[str, str]] = [
        ("risk/R", "risk"),
        ("risk/raw", "raw_risk"),
        ("risk/ema", "risk_ema"),
        ("lag/frames", "lag_frames"),
    ]
    for view in results.views:
        wanted.extend(
            (f"consistency/{view}/{name}", f"{view}.{name}") for name in CONSISTENCY_COMPONENTS
        )
    out: list[ColumnCommand] = []
    for entity, name in wanted:
        values = _column(steps, name)
        command = None if values is None else _series(entity, step, t_ns, values)
        if command is not None:
            out.append(command)
    decisions = results.decisions
    if decisions is not None and len(decisions):
        d_step = np.asarray(decisions["step"], dtype=np.int64)
        d_t = np.asarray(decisions["t_ns"], dtype=np.int64)
        for candidate in CANDIDATES:
            values = _column(decisions, f"{candidate}.score")
            command = (
                None if values is None else _series(f"verifier/{candidate}", d_step, d_t, values)
            )
            if command is not None:
                out.append(command)
        scale = _column(decisions, "scale")
        if scale is not None:
            command = _series("verifier/executed_scale", d_step, d_t, scale)
            if command is not None:
                out.append(command)
    return out


# -- events ---------------------------------------------------------------------------------


def _finding_label(finding: Mapping[str, Any]) -> str:
    cameras = ",".join(finding.get("cameras") or []) or "-"
    return (
        f"{finding['type']} steps {finding['start_step']}-{finding['end_step']} "
        f"(cameras {cameras}, confidence {float(finding.get('confidence', 0.0)):.2f})"
    )


def event_commands(results: AuditResults) -> list[LogCommand]:
    """Router state changes, findings as labelled ranges, and the text log."""
    steps = results.steps
    commands: list[LogCommand] = []
    times = dict(zip(steps["step"].astype(int), steps["t_ns"].astype(int), strict=True))
    previous: str | None = None
    for index, state in zip(steps["step"].astype(int), steps["state"].astype(str), strict=True):
        if state != previous:
            commands.append(
                LogCommand(
                    entity="router/state",
                    archetype="StateChange",
                    fields={"state": state},
                    step=index,
                    t_ns=times[index],
                )
            )
            previous = state
    last_step = int(steps["step"].max()) if len(steps) else 0
    for number, finding in enumerate(results.findings):
        start, end = int(finding["start_step"]), int(finding["end_step"])
        entity = f"findings/{finding['type']}"
        label = _finding_label(finding)
        commands.append(
            LogCommand(
                entity=entity,
                archetype="StateChange",
                fields={"state": label},
                step=start,
                t_ns=times.get(start, int(finding["start_ns"])),
            )
        )
        if end < last_step:
            commands.append(
                LogCommand(
                    entity=entity,
                    archetype="StateChange",
                    fields={"state": "-"},
                    step=end + 1,
                    t_ns=times.get(end + 1, int(finding["end_ns"])),
                )
            )
        commands.append(
            LogCommand(
                entity="log/findings",
                archetype="TextLog",
                fields={"text": f"finding {number}: {label}", "level": "WARN"},
                step=start,
                t_ns=times.get(start, int(finding["start_ns"])),
            )
        )
    decisions = results.decisions
    if decisions is not None:
        records: list[dict[str, Any]] = decisions.to_dict(orient="records")  # type: ignore[assignment]
        for record in records:
            text = (
                f"{record['state']}: {record['monitor_mode']} -> "
                f"{record.get('chosen') or 'no query'} ({record.get('verifier_mode') or '-'}), "
                f"scale {float(record['scale']):.2f}, horizon {int(record['horizon'])}"
                + (", holding" if bool(record.get("holding")) else "")
            )
            level = "WARN" if bool(record.get("holding")) else "INFO"
            commands.append(
                LogCommand(
                    entity="log/decisions",
                    archetype="TextLog",
                    fields={"text": text, "level": level},
                    step=int(record["step"]),
                    t_ns=int(record["t_ns"]),
                )
            )
    return commands


# -- per step -------------------------------------------------------------------------------


def _finite_point(values: Any) -> bool:
    array = np.asarray(values, dtype=np.float64)
    return bool(array.size) and bool(np.isfinite(array).all())


def step_commands(
    scene_step: SceneStep,
    row: Mapping[str, Any] | None,
    cameras: Mapping[str, CameraInfo],
    foveation: FoveationConfig,
) -> list[LogCommand]:
    """What one step logs: frames and their annotations, camera poses, the tcp and the chunk.

    ``row`` is the step's row of ``steps.parquet`` (None when the audit has no such step).
    Annotations are logged with every new frame, so they stay aligned with the image shown.
    """
    at = {"step": scene_step.step, "t_ns": scene_step.t_ns}
    out: list[LogCommand] = []
    for view, frame in scene_step.cameras.items():
        if frame.world_from_optical is not None:
            pose = np.asarray(frame.world_from_optical, dtype=np.float64)
            out.append(
                LogCommand(
                    entity=camera_entity(view),
                    archetype="Transform3D",
                    fields={"translation": pose[:3, 3], "mat3x3": pose[:3, :3]},
                    **at,
                )
            )
        if frame.image is None:
            continue
        image = image_entity(view)
        if frame.encoded is not None and frame.media_type is not None:
            out.append(
                LogCommand(
                    entity=image,
                    archetype="EncodedImage",
                    fields={"contents": frame.encoded, "media_type": frame.media_type},
                    **at,
                )
            )
        else:
            out.append(
                LogCommand(entity=image, archetype="Image", fields={"image": frame.image}, **at)
            )
        height, width = frame.image.shape[:2]
        contact = frame.contact_px if _finite_point(frame.contact_px) else None
        corridor = frame.corridor_px if frame.corridor_px.size else None
        mask = preserve_mask(height, width, contact, corridor, foveation).astype(np.uint8)
        out.append(
            LogCommand(
                entity=f"{image}/preserve",
                archetype="SegmentationImage",
                fields={"image": mask, "opacity": MASK_OPACITY, "draw_order": 1.0},
                **at,
            )
        )
        points = [] if contact is None else [contact]
        out.append(
            LogCommand(
                entity=f"{image}/contact",
                archetype="Points2D",
                fields={
                    "positions": np.asarray(points, dtype=np.float64).reshape(-1, 2),
                    "colors": [CONTACT_COLOR],
                    "radii": -POINT_RADIUS_PX,
                    "labels": ["c_t"] if points else None,
                    "draw_order": 3.0,
                },
                **at,
            )
        )
        strips = [] if corridor is None or len(corridor) < 2 else [corridor]
        out.append(
            LogCommand(
                entity=f"{image}/corridor",
                archetype="LineStrips2D",
                fields={"strips": strips, "colors": [CORRIDOR_COLOR], "draw_order": 2.0},
                **at,
            )
        )
        observed = None if row is None else row_point(row, view, "observed")
        out.append(
            LogCommand(
                entity=f"{image}/observed",
                archetype="Points2D",
                fields={
                    "positions": np.asarray([] if observed is None else [observed]).reshape(-1, 2),
                    "colors": [OBSERVED_COLOR],
                    "radii": -POINT_RADIUS_PX,
                    "draw_order": 3.0,
                },
                **at,
            )
        )
        box = None if row is None else row_box(row, view)
        out.append(
            LogCommand(
                entity=f"{image}/overlay",
                archetype="Boxes2D",
                fields={
                    "array": np.asarray([] if box is None else [box]).reshape(-1, 4),
                    "array_format": "XYXY",
                    "colors": [OVERLAY_COLOR],
                    "labels": ["overlay"] if box is not None else None,
                    "draw_order": 4.0,
                },
                **at,
            )
        )
    if _finite_point(scene_step.tcp_world_m):
        out.append(
            LogCommand(
                entity="world/tcp",
                archetype="Points3D",
                fields={
                    "positions": scene_step.tcp_world_m.reshape(1, 3),
                    "colors": [TCP_COLOR],
                    "radii": 0.008,
                },
                **at,
            )
        )
    path = scene_step.chunk_path_world_m
    path = path[np.isfinite(path).all(axis=1)] if path.size else path
    out.append(
        LogCommand(
            entity="world/chunk",
            archetype="LineStrips3D",
            fields={
                "strips": [path] if len(path) >= 2 else [],
                "colors": [CHUNK_COLOR],
                "radii": 0.003,
            },
            **at,
        )
    )
    return out


def tcp_path_command(tcp_points: Sequence[NDArray[np.float64]]) -> LogCommand:
    """The tcp's whole path as one static strip (logged after the steps are read)."""
    points = np.asarray([p for p in tcp_points if _finite_point(p)], dtype=np.float64).reshape(
        -1, 3
    )
    return LogCommand(
        entity="world/tcp/path",
        archetype="LineStrips3D",
        fields={
            "strips": [points] if len(points) >= 2 else [],
            "colors": [TCP_COLOR],
            "radii": 0.002,
        },
    )


def plan_recording(
    results: AuditResults,
    cameras: Mapping[str, CameraInfo],
    scene_steps: Iterable[SceneStep],
    foveation: FoveationConfig,
) -> RecordingPlan:
    """The whole recording of one log; ``steps`` streams the per-step commands lazily."""
    columns = tuple(column_commands(results))
    rows: dict[int, Mapping[str, Any]] = {
        int(record["step"]): {str(k): v for k, v in record.items()}
        for record in results.steps.to_dict(orient="records")
    }
    views = [view for view in results.views if view in cameras] or list(cameras)
    log_name = str(results.report.get("log", {}).get("name", results.slug))

    def steps() -> Iterator[LogCommand]:
        tcp_points: list[NDArray[np.float64]] = []
        for scene_step in scene_steps:
            tcp_points.append(scene_step.tcp_world_m)
            yield from step_commands(scene_step, rows.get(scene_step.step), cameras, foveation)
        yield tcp_path_command(tcp_points)

    return RecordingPlan(
        application_id=APPLICATION_ID,
        recording_id=recording_id(results.report),
        recording_name=log_name,
        static=tuple(static_commands(cameras, [c.entity for c in columns])),
        columns=columns,
        events=tuple(event_commands(results)),
        layout=default_layout(views, with_verifier=results.decisions is not None),
        steps=steps(),
        start_ns=int(results.steps["t_ns"].min()) if len(results.steps) else None,
    )
