"""What every view draws, read from a log and its audit folder (an adapter: it reads files).

:class:`AuditResults` is one log's audit output (``report.json``, ``steps.parquet``) and, when a
replay wrote them into the same folder, its ``decisions.parquet`` and ``replay.json``.
:func:`open_scene` streams the log's steps as :class:`SceneStep` records: the decoded camera
frames (only when a new frame arrived), the foveated region of each camera as the monitor built
it (contact centre c_t and corridor Gamma_t, Eq. 2; its preserve mask M_t follows from them with
:func:`~actfovea_replay.monitor.foveation.preserve_mask`), the tcp and the chunk's predicted path
in the world frame, and each camera's pose. The geometry comes from the same
:class:`~actfovea_replay.monitor.reference.KinematicReference` the monitor runs, so an audit
folder written earlier needs no second audit; the monitor's own per-step results (risk,
observed centre, overlay boxes, router state) come from ``steps.parquet``.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterator, Mapping
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType
from typing import Any, Final

import numpy as np
import pandas as pd
from numpy.typing import NDArray

from actfovea_replay.errors import InputError
from actfovea_replay.ingest.load import EpisodeSource, LoadOptions
from actfovea_replay.model.messages import ImageDecodeError, ImageEncoding, ImageMessage
from actfovea_replay.monitor.context import CameraModel, build_context
from actfovea_replay.monitor.reference import KinematicReference, ViewReference

F64 = NDArray[np.float64]
U8 = NDArray[np.uint8]

REPORT_FILE = "report.json"
STEPS_FILE = "steps.parquet"
DECISIONS_FILE = "decisions.parquet"
REPLAY_FILE = "replay.json"
MEDIA_TYPES: Final = MappingProxyType(
    {ImageEncoding.JPEG: "image/jpeg", ImageEncoding.PNG: "image/png"}
)
"""Compressed encodings a viewer decodes itself, by their MIME type."""


@dataclass(frozen=True, slots=True, kw_only=True, eq=False)
class AuditResults:
    """One log's audit folder: the report, the steps table, and the replay's when present."""

    slug: str
    report: Mapping[str, Any]
    steps: pd.DataFrame
    decisions: pd.DataFrame | None = None
    replay: Mapping[str, Any] | None = None
    folder: Path | None = None
    """The audit folder the results were read from (``None``: audited just now)."""

    @property
    def findings(self) -> list[Mapping[str, Any]]:
        """The report's findings, in report order."""
        return list(self.report.get("findings", []))

    @property
    def views(self) -> list[str]:
        """The audited cameras, in report order."""
        return [str(camera["view"]) for camera in self.report.get("cameras", [])]

    def input_files(self) -> list[Path]:
        """The files these results were read from (none when the log was audited just now)."""
        if self.folder is None:
            return []
        names = (REPORT_FILE, STEPS_FILE, DECISIONS_FILE, REPLAY_FILE)
        return [self.folder / name for name in names if (self.folder / name).exists()]

    @classmethod
    def load(cls, folder: Path) -> AuditResults:
        """Read ``folder`` (one ``DIR/<slug>`` of an audit); a missing report is an input error."""
        report_path = folder / REPORT_FILE
        steps_path = folder / STEPS_FILE
        for path in (report_path, steps_path):
            if not path.is_file():
                msg = f"no {path.name} in the audit folder {folder.name}/ (run actfovea audit)"
                raise InputError(msg, file=folder.name)
        try:
            report = json.loads(report_path.read_text(encoding="utf-8"))
        except (OSError, ValueError) as err:
            raise InputError(f"unreadable report: {err}", file=report_path.name) from err
        steps = pd.read_parquet(steps_path)
        decisions_path = folder / DECISIONS_FILE
        replay_path = folder / REPLAY_FILE
        decisions = pd.read_parquet(decisions_path) if decisions_path.is_file() else None
        replay = (
            json.loads(replay_path.read_text(encoding="utf-8")) if replay_path.is_file() else None
        )
        return cls(
            slug=folder.name,
            report=report,
            steps=steps,
            decisions=decisions,
            replay=replay,
            folder=folder,
        )


# -- rows of steps.parquet ------------------------------------------------------------------


def finite_number(value: object) -> float | None:
    """``value`` as a float, or ``None`` when it is not a number, or is NaN or infinite."""
    if not isinstance(value, int | float | np.integer | np.floating):
        return None  # None, pandas' NA, strings
    number = float(value)
    return number if math.isfinite(number) else None


def row_point(row: Mapping[str, Any], view: str, name: str) -> tuple[float, float] | None:
    """``(<view>.<name>_x, <view>.<name>_y)`` of a steps row, or ``None`` when either is NaN."""
    x = finite_number(row.get(f"{view}.{name}_x"))
    y = finite_number(row.get(f"{view}.{name}_y"))
    return None if x is None or y is None else (x, y)


def row_box(row: Mapping[str, Any], view: str) -> tuple[float, float, float, float] | None:
    """The overlay box ``<view>.overlay_x0/y0/x1/y1`` of a steps row, or ``None`` (NaN)."""
    x0, y0, x1, y1 = (
        finite_number(row.get(f"{view}.overlay_{key}")) for key in ("x0", "y0", "x1", "y1")
    )
    if x0 is None or y0 is None or x1 is None or y1 is None:
        return None
    return (x0, y0, x1, y1)


@dataclass(frozen=True, slots=True, kw_only=True)
class CameraInfo:
    """A camera as the views draw it: its size, pinhole K and mount."""

    view: str
    width: int
    height: int
    k: tuple[tuple[float, ...], ...] | None
    """Pinhole K (3x3, px) as rows; None when the camera is not calibrated."""
    frame_id: str | None = None
    on_robot_link: bool = False


@dataclass(frozen=True, slots=True, kw_only=True, eq=False)
class CameraFrame:
    """One camera at one step.

    ``image`` is the decoded RGB frame when a new frame arrived at this step (``None`` when the
    step reuses the previous one or the frame is unreadable); ``contact_px`` is c_t (NaN when
    unprojectable), ``corridor_px`` Gamma_t (N, 2); ``world_from_optical`` the camera pose.
    """

    view: str
    image: U8 | None
    image_t_ns: int | None
    frame_id: str | None
    contact_px: F64
    corridor_px: F64
    world_from_optical: F64 | None = None
    # The frame as logged when it is a JPEG/PNG stream (viewers decode it themselves), with the
    # image's header stamp (ns; None when the message has none).
    encoded: bytes | None = None
    media_type: str | None = None
    image_stamp_ns: int | None = None


@dataclass(frozen=True, slots=True, kw_only=True, eq=False)
class SceneStep:
    """One control step: its index, log time, tcp, predicted chunk path and cameras."""

    step: int
    t_ns: int
    tcp_world_m: F64
    chunk_path_world_m: F64
    cameras: Mapping[str, CameraFrame] = field(default_factory=dict)


@dataclass(frozen=True, slots=True, kw_only=True, eq=False)
class Scene:
    """An open log: its name, cameras, and a one-pass iterator over its steps."""

    log_name: str
    cameras: Mapping[str, CameraInfo]
    steps: Iterator[SceneStep]


def _camera_info(view: str, model: CameraModel | None, frame_id: str | None) -> CameraInfo:
    if model is None:
        return CameraInfo(view=view, width=0, height=0, k=None, frame_id=frame_id)
    k = np.asarray(model.k, dtype=np.float64)
    return CameraInfo(
        view=view,
        width=int(model.width),
        height=int(model.height),
        k=tuple(tuple(float(v) for v in row) for row in k),
        frame_id=frame_id,
        on_robot_link=bool(model.on_robot_link),
    )


def _decode(message: ImageMessage | None) -> U8 | None:
    if message is None or not message.data:
        return None
    try:
        return message.rgb()
    except ImageDecodeError:
        return None


def _camera_frame(
    view: str, view_ref: ViewReference | None, message: ImageMessage | None, *, decode: bool
) -> CameraFrame:
    """One camera at one step; the frame is decoded only when ``decode`` (a new frame)."""
    image = _decode(message) if decode else None
    media_type = MEDIA_TYPES.get(message.encoding) if message is not None else None
    return CameraFrame(
        view=view,
        image=image,
        image_t_ns=None if message is None else message.stamps.log_ns,
        frame_id=(message.frame_id or None) if message is not None else None,
        contact_px=(
            np.asarray(view_ref.contact_px, dtype=np.float64)
            if view_ref is not None
            else np.full(2, np.nan)
        ),
        corridor_px=(
            np.asarray(view_ref.corridor_px, dtype=np.float64)
            if view_ref is not None
            else np.zeros((0, 2))
        ),
        world_from_optical=None if view_ref is None else view_ref.world_from_optical,
        encoded=(
            bytes(message.data)
            if message is not None and image is not None and media_type is not None
            else None
        ),
        media_type=media_type if image is not None else None,
        image_stamp_ns=None if message is None else message.stamps.header_ns,
    )


@contextmanager
def open_scene(
    path: Path, options: LoadOptions | None = None, *, with_images: bool = True
) -> Iterator[Scene]:
    """Open ``path`` and stream its steps (a context manager: the log closes on exit).

    ``with_images=False`` skips decoding (the geometry alone, e.g. for annotations).
    """
    options = options or LoadOptions()
    config = options.config
    with EpisodeSource(path, options) as source:
        context = build_context(
            views=source.views,
            calibration=source.calibration,
            policy=source.policy,
            config=config,
        )
        frame_ids = {
            view: (camera.optical_frame if camera is not None else None)
            for view, camera in source.calibration.cameras.items()
        }
        cameras = {
            view: _camera_info(view, context.cameras.get(view), frame_ids.get(view))
            for view in context.views
        }

        def steps() -> Iterator[SceneStep]:
            reference = KinematicReference(context, config.reference)
            last_image: dict[str, int | None] = dict.fromkeys(context.views)
            for step in source.steps(keep_images=with_images):
                state = reference.update(step)
                frames: dict[str, CameraFrame] = {}
                tcp = np.full(3, np.nan)
                path_world = np.zeros((0, 3))
                for view in context.views:
                    view_ref = state.views.get(view)
                    message = step.images.get(view)
                    fresh = message is not None and message.stamps.log_ns != last_image[view]
                    if message is not None:
                        last_image[view] = message.stamps.log_ns
                    frames[view] = _camera_frame(
                        view, view_ref, message, decode=with_images and fresh
                    )
                    if view_ref is not None and np.isfinite(view_ref.tcp_world_m).all():
                        tcp = view_ref.tcp_world_m
                        path_world = view_ref.corridor_world_m
                yield SceneStep(
                    step=step.index,
                    t_ns=step.t_ns,
                    tcp_world_m=np.asarray(tcp, dtype=np.float64),
                    chunk_path_world_m=np.asarray(path_world, dtype=np.float64),
                    cameras=frames,
                )

        yield Scene(log_name=source.name, cameras=cameras, steps=steps())
