"""A sidecar MCAP of one log's audit for Foxglove: image annotations, a risk topic, findings.

:func:`export_annotated_mcap` reads one log (through :func:`~actfovea_replay.viz.scene.open_scene`)
and its audit folder (:class:`~actfovea_replay.viz.scene.AuditResults`) and writes an MCAP that
holds no sensor data of its own: open it in Foxglove next to the source log (two data sources)
and its topics overlay the log's images and timeline. Every channel is JSON (message encoding
``json``, schema encoding ``jsonschema``):

``/actfovea/<view>/annotations`` (``foxglove.ImageAnnotations``)
    One message per camera frame that reached a step: the contact centre c_t (circle), the motion
    corridor Gamma_t (line strips), the observed centre (circle), the detected overlay box (line
    loop) and a label with the router state and risk R_t.
``/actfovea/risk`` (``actfovea.Risk``)
    One message per step: ``risk``, ``raw_risk``, ``state``, ``state_code``, ``lag_frames`` and
    ``consistency.<view>``, for the Plot panel (message paths ``/actfovea/risk.risk`` ...).
``/actfovea/events`` (``actfovea.Event``)
    One message per finding at its start time: ``start``/``end`` as Foxglove times, ``type`` and
    a ``metadata`` map of strings.

Metadata records: ``actfovea.audit`` (the audited log's name, content hash, config hash and
verdict) and one ``actfovea.event.<index>`` per finding, for MCAP tools that read no schemas.

Timestamps. Foxglove's Image panel pairs an annotation message with an image by the image's own
stamp (the header stamp of a ROS image, the ``timestamp`` field of a Foxglove one) when "Sync
annotations" is on. :class:`~actfovea_replay.viz.scene.CameraFrame` carries each frame's header
stamp beside its log time (the scene is read without decoding images). Annotation messages
carry that stamp (the log time when the image has no header) and are logged at the step's time.
``ImageAnnotations`` has no ``frame_id``: the camera's frame id, view and image topic go into the
channel metadata and the message's ``metadata`` key-value pairs.

Pixel coordinates: the monitor's points (c_t, Gamma_t, the observed centre) put pixel centres at
integers (OpenCV); Foxglove puts the top-left corner of the top-left pixel at 0, so points are
shifted by half a pixel. Overlay boxes are end-exclusive pixel index ranges, i.e. already corner
coordinates.

Determinism: fixed channel, record and message order, no wall-clock time, a fixed writer
``library`` string and JSON without any set iteration, so the same inputs (and the same mcap and
zstandard versions) give the same bytes.
"""

from __future__ import annotations

import contextlib
import json
from collections import deque
from collections.abc import Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from types import MappingProxyType
from typing import IO, Any, Final

import numpy as np
from mcap.writer import CompressionType, Writer
from numpy.typing import NDArray

from actfovea_replay import __version__
from actfovea_replay.atomic import check_output_file, replace_into, temporary_sibling
from actfovea_replay.errors import InputError, UsageError
from actfovea_replay.ingest.load import LoadOptions
from actfovea_replay.report.identity import content_hash, display_name
from actfovea_replay.viz.scene import (
    AuditResults,
    CameraInfo,
    SceneStep,
    finite_number,
    open_scene,
    row_box,
    row_point,
)

F64 = NDArray[np.float64]
JsonObject = dict[str, Any]
"""A JSON object as built here (string keys, JSON-ready values, insertion-ordered)."""
Rgba = tuple[float, float, float, float]
"""A colour: red, green, blue, alpha, each in [0, 1]."""
Box = tuple[float, float, float, float]
"""An axis-aligned box (x0, y0, x1, y1) in image corner coordinates."""

# -- file layout -----------------------------------------------------------------------------

MESSAGE_ENCODING: Final = "json"
"""The message encoding of every channel (MCAP well-known encoding)."""
SCHEMA_ENCODING: Final = "jsonschema"
"""The schema encoding of every schema (MCAP well-known encoding)."""
TOPIC_PREFIX: Final = "/actfovea"
"""The namespace of every topic, so the sidecar's topics never collide with the log's."""
RISK_TOPIC: Final = f"{TOPIC_PREFIX}/risk"
"""Per-step risk, router state and camera consistencies (``actfovea.Risk``)."""
EVENTS_TOPIC: Final = f"{TOPIC_PREFIX}/events"
"""One message per finding, logged at its start (``actfovea.Event``)."""
ANNOTATIONS_SCHEMA_NAME: Final = "foxglove.ImageAnnotations"
"""Foxglove's well-known name; the Image panel lists topics of this schema as annotations."""
RISK_SCHEMA_NAME: Final = "actfovea.Risk"
"""The schema name of :data:`RISK_TOPIC`."""
EVENT_SCHEMA_NAME: Final = "actfovea.Event"
"""The schema name of :data:`EVENTS_TOPIC`."""
AUDIT_METADATA_NAME: Final = "actfovea.audit"
"""The metadata record naming the audited log, its hashes and the verdict."""
EVENT_METADATA_PREFIX: Final = "actfovea.event."
"""Prefix of the per-finding metadata records (followed by the finding's index in the report)."""
WRITER_PROFILE: Final = ""
"""The MCAP profile: none, the channels are JSON (``ros1``/``ros2`` name ROS encodings)."""
WRITER_LIBRARY: Final = f"actfovea-replay/{__version__}"
"""The header's library field; fixed (the mcap default names the mcap version instead)."""
CHUNK_SIZE_BYTES: Final = 1 << 20
"""Uncompressed bytes per chunk before it is compressed and written."""
COMPRESSION: Final = CompressionType.ZSTD
"""Chunk compression (zstd is deterministic for given bytes and level)."""

# -- drawing ---------------------------------------------------------------------------------

POINTS_LINE_LOOP: Final = 2
"""``foxglove.PointsAnnotationType.LINE_LOOP``: a closed polygon."""
POINTS_LINE_STRIP: Final = 3
"""``foxglove.PointsAnnotationType.LINE_STRIP``: connected segments."""
PIXEL_CENTRE_OFFSET: Final = 0.5
"""Added to the monitor's points: its pixel centres sit at integers, Foxglove's at +0.5."""
COORDINATE_DECIMALS: Final = 3
"""Decimals kept in pixel coordinates (a thousandth of a pixel; keeps messages short)."""

CONTACT_COLOUR: Final[Rgba] = (1.0, 0.55, 0.0, 1.0)
"""Outline of the contact centre c_t (orange)."""
CORRIDOR_COLOUR: Final[Rgba] = (0.0, 0.8, 1.0, 1.0)
"""Stroke of the motion corridor Gamma_t (cyan)."""
OBSERVED_COLOUR: Final[Rgba] = (1.0, 0.0, 1.0, 1.0)
"""Outline of the observed centre (magenta), so it stands apart from c_t."""
OVERLAY_COLOUR: Final[Rgba] = (1.0, 0.1, 0.1, 1.0)
"""Stroke of a detected overlay box (red)."""
TEXT_COLOUR: Final[Rgba] = (1.0, 1.0, 1.0, 1.0)
"""The status label's text (white)."""
TRANSPARENT: Final[Rgba] = (0.0, 0.0, 0.0, 0.0)
"""No fill."""
STATE_BACKGROUNDS: Final[Mapping[str, Rgba]] = MappingProxyType(
    {
        "consistent": (0.05, 0.45, 0.1, 0.75),
        "unknown": (0.4, 0.4, 0.4, 0.75),
    }
)
"""The status label's background per router state (others use :data:`THREAT_BACKGROUND`)."""
THREAT_BACKGROUND: Final[Rgba] = (0.75, 0.05, 0.05, 0.75)
"""The status label's background in a threat state (overlay, delay, drift, freeze)."""

CONTACT_DIAMETER: Final = 0.08
"""Diameter of the c_t circle, as a fraction of the image's shorter side."""
OBSERVED_DIAMETER: Final = 0.05
"""Diameter of the observed-centre circle, as a fraction of the image's shorter side."""
LINE_THICKNESS: Final = 0.012
"""Stroke thickness, as a fraction of the image's shorter side."""
FONT_SIZE: Final = 0.06
"""Label font size, as a fraction of the image's shorter side."""
TEXT_MARGIN: Final = 0.02
"""Label offset from the image's top-left corner, as a fraction of the shorter side."""
MIN_THICKNESS_PX: Final = 1.0
"""Thinnest stroke drawn, in pixels (small images)."""
MIN_FONT_SIZE_PX: Final = 6.0
"""Smallest font drawn, in pixels (small images)."""
FALLBACK_SIDE_PX: Final = 480
"""The shorter side assumed when the camera's size is unknown (no intrinsics)."""

_NANOS_PER_SECOND: Final = 1_000_000_000
_MAX_NSEC: Final = _NANOS_PER_SECOND - 1


def annotations_topic(view: str) -> str:
    """The annotation topic of camera ``view``."""
    return f"{TOPIC_PREFIX}/{view}/annotations"


# -- JSON schemas (transcribed from foxglove/foxglove-sdk schemas/jsonschema) -----------------


def _time_schema(description: str) -> JsonObject:
    return {
        "type": "object",
        "title": "time",
        "properties": {
            "sec": {"type": "integer", "minimum": 0},
            "nsec": {"type": "integer", "minimum": 0, "maximum": _MAX_NSEC},
        },
        "description": description,
    }


def _point2_schema(description: str) -> JsonObject:
    return {
        "title": "foxglove.Point2",
        "description": description,
        "type": "object",
        "properties": {
            "x": {"type": "number", "description": "x coordinate position"},
            "y": {"type": "number", "description": "y coordinate position"},
        },
        "required": ["x", "y"],
    }


def _color_schema(description: str) -> JsonObject:
    return {
        "title": "foxglove.Color",
        "description": description,
        "type": "object",
        "properties": {
            "r": {"type": "number", "description": "Red value between 0 and 1"},
            "g": {"type": "number", "description": "Green value between 0 and 1"},
            "b": {"type": "number", "description": "Blue value between 0 and 1"},
            "a": {"type": "number", "description": "Alpha value between 0 and 1"},
        },
        "required": ["r", "g", "b", "a"],
    }


def _key_value_pairs_schema(description: str) -> JsonObject:
    return {
        "type": "array",
        "items": {
            "title": "foxglove.KeyValuePair",
            "description": "A key with its associated value",
            "type": "object",
            "properties": {
                "key": {"type": "string", "description": "Key"},
                "value": {"type": "string", "description": "Value"},
            },
            "required": ["key", "value"],
        },
        "description": description,
    }


_ORIGIN_NOTE: Final = (
    "The coordinate uses the top-left corner of the top-left pixel of the image as the origin."
)
_ANNOTATION_METADATA: Final = (
    "Additional user-provided metadata associated with this annotation. Keys must be unique."
)


def _image_annotations_schema() -> JsonObject:
    circle = {
        "title": "foxglove.CircleAnnotation",
        "description": "A circle annotation on a 2D image",
        "type": "object",
        "properties": {
            "timestamp": _time_schema("Timestamp of circle"),
            "position": _point2_schema(
                f"Center of the circle in 2D image coordinates (pixels).\n{_ORIGIN_NOTE}"
            ),
            "diameter": {"type": "number", "description": "Circle diameter in pixels"},
            "thickness": {"type": "number", "description": "Line thickness in pixels"},
            "fill_color": _color_schema("Fill color"),
            "outline_color": _color_schema("Outline color"),
            "metadata": _key_value_pairs_schema(_ANNOTATION_METADATA),
        },
        "required": [
            "timestamp",
            "position",
            "diameter",
            "thickness",
            "fill_color",
            "outline_color",
        ],
    }
    kinds = [
        ("UNKNOWN", 0, "Unknown points annotation type"),
        ("POINTS", 1, "Individual points: 0, 1, 2, ..."),
        ("LINE_LOOP", 2, "Closed polygon: 0-1, 1-2, ..., (n-1)-n, n-0"),
        ("LINE_STRIP", 3, "Connected line segments: 0-1, 1-2, ..., (n-1)-n"),
        ("LINE_LIST", 4, "Individual line segments: 0-1, 2-3, 4-5, ..."),
    ]
    points = {
        "title": "foxglove.PointsAnnotation",
        "description": "An array of points on a 2D image",
        "type": "object",
        "properties": {
            "timestamp": _time_schema("Timestamp of annotation"),
            "type": {
                "title": "foxglove.PointsAnnotationType",
                "description": "Type of points annotation to draw",
                "oneOf": [
                    {"title": title, "const": value, "description": text}
                    for title, value, text in kinds
                ],
            },
            "points": {
                "type": "array",
                "items": _point2_schema("A point representing a position in 2D space"),
                "description": (
                    "Points in 2D image coordinates (pixels).\nThese coordinates use the top-left "
                    "corner of the top-left pixel of the image as the origin."
                ),
            },
            "outline_color": _color_schema("Outline color"),
            "outline_colors": {
                "type": "array",
                "items": _color_schema("A color in RGBA format"),
                "description": (
                    "Per-point colors, if `type` is `POINTS`, or per-segment stroke colors, if "
                    "`type` is `LINE_LIST`, `LINE_STRIP` or `LINE_LOOP`."
                ),
            },
            "fill_color": _color_schema("Fill color"),
            "thickness": {"type": "number", "description": "Stroke thickness in pixels"},
            "metadata": _key_value_pairs_schema(_ANNOTATION_METADATA),
        },
        "required": [
            "timestamp",
            "type",
            "points",
            "outline_color",
            "outline_colors",
            "fill_color",
            "thickness",
        ],
    }
    text = {
        "title": "foxglove.TextAnnotation",
        "description": "A text label on a 2D image",
        "type": "object",
        "properties": {
            "timestamp": _time_schema("Timestamp of annotation"),
            "position": _point2_schema(
                "Bottom-left origin of the text label in 2D image coordinates (pixels).\n"
                + _ORIGIN_NOTE
            ),
            "text": {"type": "string", "description": "Text to display"},
            "font_size": {"type": "number", "description": "Font size in pixels"},
            "text_color": _color_schema("Text color"),
            "background_color": _color_schema("Background fill color"),
            "metadata": _key_value_pairs_schema(_ANNOTATION_METADATA),
        },
        "required": [
            "timestamp",
            "position",
            "text",
            "font_size",
            "text_color",
            "background_color",
        ],
    }
    return {
        "title": ANNOTATIONS_SCHEMA_NAME,
        "description": "Array of annotations for a 2D image",
        "$comment": (
            "Transcribed from https://github.com/foxglove/foxglove-sdk "
            "schemas/jsonschema/ImageAnnotations.json"
        ),
        "type": "object",
        "properties": {
            "timestamp": _time_schema(
                "Timestamp of the image annotations. When set, individual annotation timestamps "
                "will be ignored."
            ),
            "circles": {"type": "array", "items": circle, "description": "Circle annotations"},
            "points": {"type": "array", "items": points, "description": "Points annotations"},
            "texts": {"type": "array", "items": text, "description": "Text annotations"},
            "metadata": _key_value_pairs_schema(
                "Additional user-provided metadata associated with the image annotations. Keys "
                "must be unique within this object. Per-annotation metadata takes precedence over "
                "these values."
            ),
        },
        "required": ["circles", "points", "texts"],
    }


IMAGE_ANNOTATIONS_SCHEMA: Final[Mapping[str, Any]] = MappingProxyType(_image_annotations_schema())
"""JSON Schema of ``foxglove.ImageAnnotations`` (with the optional top-level ``timestamp`` and
``metadata`` of the current Foxglove SDK, which also foxglove-schemas-protobuf 0.4 carries)."""

EVENT_METADATA_KEYS: Final = (
    "index",
    "confidence",
    "cameras",
    "start_step",
    "end_step",
    "confirmed_step",
    "recoverable",
    "evidence",
)
"""The keys of an event's ``metadata`` (``confirmed_step`` only when the finding has one)."""


def _event_schema() -> JsonObject:
    # Foxglove turns a JSON Schema into message datatypes and gives up on an "object" without
    # "properties" or on a list of types, so the map declares its keys and every type is single.
    return {
        "title": EVENT_SCHEMA_NAME,
        "description": "One ActFovea finding: a threat the monitor reported over a time range.",
        "type": "object",
        "properties": {
            "start": _time_schema("Log time of the finding's first step"),
            "end": _time_schema("Log time of the finding's last step"),
            "type": {
                "type": "string",
                "description": "The finding type (overlay, delay, freeze or drift)",
            },
            "metadata": {
                "type": "object",
                "description": (
                    "The finding's other fields as strings: index (in report.json), confidence, "
                    "cameras (comma-separated views), start_step, end_step, confirmed_step, "
                    "recoverable (true/false) and evidence (JSON)"
                ),
                "properties": {key: {"type": "string"} for key in EVENT_METADATA_KEYS},
                "additionalProperties": {"type": "string"},
            },
        },
        "required": ["start", "end", "type", "metadata"],
    }


EVENT_SCHEMA: Final[Mapping[str, Any]] = MappingProxyType(_event_schema())
"""JSON Schema of ``actfovea.Event`` (one finding)."""


def risk_schema(views: Sequence[str]) -> JsonObject:
    """JSON Schema of ``actfovea.Risk`` for a log with cameras ``views``.

    Numbers that are NaN in ``steps.parquet`` are left out of the message (Foxglove's JSON
    Schema reader accepts no nullable types, so "absent" is how a gap is written).
    """
    return {
        "title": RISK_SCHEMA_NAME,
        "description": "ActFovea monitor output at one control step (from steps.parquet).",
        "type": "object",
        "properties": {
            "step": {"type": "integer", "minimum": 0, "description": "Control step index"},
            "risk": {"type": "number", "description": "Risk R_t in [0, 1]"},
            "raw_risk": {"type": "number", "description": "Raw risk r_t before smoothing"},
            "state": {"type": "string", "description": "Router state"},
            "state_code": {"type": "integer", "description": "Router state as an integer"},
            "lag_frames": {"type": "number", "description": "Estimated visual lag, in frames"},
            "consistency": {
                "type": "object",
                "description": "Each camera's consistency score",
                "properties": {view: {"type": "number"} for view in views},
                "additionalProperties": False,
            },
        },
        "required": ["step", "state", "consistency"],
        "additionalProperties": False,
    }


def schema_bytes(schema: Mapping[str, Any]) -> bytes:
    """A schema's MCAP ``data``: compact JSON, keys in definition order."""
    return json.dumps(dict(schema), separators=(",", ":"), allow_nan=False).encode()


def message_bytes(message: Mapping[str, Any]) -> bytes:
    """A message's MCAP ``data``: compact JSON (NaN refused: it is not JSON)."""
    return json.dumps(dict(message), separators=(",", ":"), allow_nan=False).encode()


# -- pure message building -------------------------------------------------------------------


def foxglove_time(ns: int) -> dict[str, int]:
    """``{sec, nsec}`` of a non-negative nanosecond stamp (a Foxglove ``Time``)."""
    if ns < 0:
        msg = f"a Foxglove time cannot be negative ({ns} ns)"
        raise ValueError(msg)
    sec, nsec = divmod(int(ns), _NANOS_PER_SECOND)
    return {"sec": sec, "nsec": nsec}


def colour(rgba: Rgba) -> dict[str, float]:
    """A ``foxglove.Color``."""
    r, g, b, a = rgba
    return {"r": r, "g": g, "b": b, "a": a}


def _coordinate(value: float) -> float:
    rounded = round(float(value), COORDINATE_DECIMALS)
    return 0.0 if rounded == 0 else rounded  # no "-0.0" in the JSON


def point2(x: float, y: float) -> dict[str, float]:
    """A ``foxglove.Point2`` (coordinates already in Foxglove's corner convention)."""
    return {"x": _coordinate(x), "y": _coordinate(y)}


def _monitor_point(xy: Sequence[float] | F64) -> dict[str, float]:
    return point2(float(xy[0]) + PIXEL_CENTRE_OFFSET, float(xy[1]) + PIXEL_CENTRE_OFFSET)


def key_value_pairs(pairs: Mapping[str, str]) -> list[dict[str, str]]:
    """``foxglove.KeyValuePair`` items, in ``pairs`` order."""
    return [{"key": key, "value": value} for key, value in pairs.items()]


@dataclass(frozen=True, slots=True, kw_only=True)
class AnnotationStyle:
    """Sizes in pixels for one camera (they scale with the image)."""

    contact_diameter: float
    observed_diameter: float
    thickness: float
    font_size: float
    margin: float

    @classmethod
    def for_image(cls, width: int, height: int) -> AnnotationStyle:
        """The style of a ``width`` x ``height`` image (:data:`FALLBACK_SIDE_PX` if unknown)."""
        side = float(min(width, height)) if width > 0 and height > 0 else float(FALLBACK_SIDE_PX)
        return cls(
            contact_diameter=_coordinate(CONTACT_DIAMETER * side),
            observed_diameter=_coordinate(OBSERVED_DIAMETER * side),
            thickness=_coordinate(max(MIN_THICKNESS_PX, LINE_THICKNESS * side)),
            font_size=_coordinate(max(MIN_FONT_SIZE_PX, FONT_SIZE * side)),
            margin=_coordinate(TEXT_MARGIN * side),
        )


def circle_annotation(
    stamp: Mapping[str, int],
    centre: Mapping[str, float],
    *,
    diameter: float,
    thickness: float,
    outline: Rgba,
    label: str,
) -> JsonObject:
    """A ``foxglove.CircleAnnotation`` (outline only), labelled in its metadata."""
    return {
        "timestamp": dict(stamp),
        "position": dict(centre),
        "diameter": diameter,
        "thickness": thickness,
        "fill_color": colour(TRANSPARENT),
        "outline_color": colour(outline),
        "metadata": key_value_pairs({"label": label}),
    }


def points_annotation(
    stamp: Mapping[str, int],
    points: Sequence[Mapping[str, float]],
    *,
    kind: int,
    thickness: float,
    outline: Rgba,
    label: str,
) -> JsonObject:
    """A ``foxglove.PointsAnnotation`` of ``kind`` (e.g. :data:`POINTS_LINE_STRIP`)."""
    return {
        "timestamp": dict(stamp),
        "type": kind,
        "points": [dict(point) for point in points],
        "outline_color": colour(outline),
        "outline_colors": [],
        "fill_color": colour(TRANSPARENT),
        "thickness": thickness,
        "metadata": key_value_pairs({"label": label}),
    }


def text_annotation(
    stamp: Mapping[str, int],
    position: Mapping[str, float],
    text: str,
    *,
    font_size: float,
    background: Rgba,
) -> JsonObject:
    """A ``foxglove.TextAnnotation`` (white text on ``background``)."""
    return {
        "timestamp": dict(stamp),
        "position": dict(position),
        "text": text,
        "font_size": font_size,
        "text_color": colour(TEXT_COLOUR),
        "background_color": colour(background),
    }


def finite_runs(points: F64) -> list[F64]:
    """The maximal runs of consecutive finite rows of an (N, 2) array with two or more rows.

    A corridor point that cannot be projected is NaN; the strip is broken there instead of
    joining its neighbours across the gap.
    """
    array = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    rows_ok = np.asarray(np.isfinite(array).all(axis=1), dtype=np.bool_)
    finite = [bool(ok) for ok in rows_ok]
    runs: list[F64] = []
    start: int | None = None
    for index in range(len(finite) + 1):
        ok = index < len(finite) and finite[index]  # the index past the end closes the last run
        if ok and start is None:
            start = index
        elif not ok and start is not None:
            if index - start >= 2:
                runs.append(array[start:index])
            start = None
    return runs


def status_text(state: str, risk: float | None) -> str:
    """The label drawn on each image: the router state and R_t."""
    return f"{state}  R={risk:.3f}" if risk is not None else f"{state}  R=n/a"


def image_annotations(
    *,
    stamp_ns: int,
    contact_px: F64,
    corridor_px: F64,
    observed_px: tuple[float, float] | None,
    overlay_box: Box | None,
    state: str | None,
    risk: float | None,
    style: AnnotationStyle,
    metadata: Mapping[str, str],
) -> JsonObject:
    """One camera frame's ``foxglove.ImageAnnotations``.

    ``contact_px`` (c_t), ``corridor_px`` (Gamma_t, (N, 2)) and ``observed_px`` are in the
    monitor's pixel convention; ``overlay_box`` is end-exclusive pixel bounds. A missing or
    non-finite item is left out; ``state is None`` leaves out the label.
    """
    stamp = foxglove_time(stamp_ns)
    circles: list[JsonObject] = []
    points: list[JsonObject] = []
    texts: list[JsonObject] = []
    contact = np.asarray(contact_px, dtype=np.float64).reshape(-1)
    if contact.size == 2 and np.isfinite(contact).all():
        circles.append(
            circle_annotation(
                stamp,
                _monitor_point(contact),
                diameter=style.contact_diameter,
                thickness=style.thickness,
                outline=CONTACT_COLOUR,
                label="contact centre c_t",
            )
        )
    if observed_px is not None:
        circles.append(
            circle_annotation(
                stamp,
                _monitor_point(observed_px),
                diameter=style.observed_diameter,
                thickness=style.thickness,
                outline=OBSERVED_COLOUR,
                label="observed centre",
            )
        )
    for run in finite_runs(corridor_px):
        points.append(
            points_annotation(
                stamp,
                [_monitor_point(xy) for xy in run],
                kind=POINTS_LINE_STRIP,
                thickness=style.thickness,
                outline=CORRIDOR_COLOUR,
                label="motion corridor Gamma_t",
            )
        )
    if overlay_box is not None:
        x0, y0, x1, y1 = overlay_box
        corners = [point2(x0, y0), point2(x1, y0), point2(x1, y1), point2(x0, y1)]
        points.append(
            points_annotation(
                stamp,
                corners,
                kind=POINTS_LINE_LOOP,
                thickness=style.thickness,
                outline=OVERLAY_COLOUR,
                label="overlay region",
            )
        )
    if state is not None:
        texts.append(
            text_annotation(
                stamp,
                point2(style.margin, style.margin + style.font_size),
                status_text(state, risk),
                font_size=style.font_size,
                background=STATE_BACKGROUNDS.get(state, THREAT_BACKGROUND),
            )
        )
    return {
        "timestamp": stamp,
        "circles": circles,
        "points": points,
        "texts": texts,
        "metadata": key_value_pairs(metadata),
    }


def risk_message(row: Mapping[str, Any], views: Sequence[str]) -> JsonObject:
    """One step's ``actfovea.Risk`` from its ``steps.parquet`` row (NaN numbers left out)."""
    message: JsonObject = {"step": int(row["step"])}
    for key in ("risk", "raw_risk"):
        value = finite_number(row.get(key))
        if value is not None:
            message[key] = value
    message["state"] = str(row.get("state", "unknown"))
    code = finite_number(row.get("state_code"))
    if code is not None:
        message["state_code"] = int(code)
    lag = finite_number(row.get("lag_frames"))
    if lag is not None:
        message["lag_frames"] = lag
    consistency: JsonObject = {}
    for view in views:
        value = finite_number(row.get(f"{view}.consistency"))
        if value is not None:
            consistency[view] = value
    message["consistency"] = consistency
    return message


def _json_compact(value: object) -> str:
    return json.dumps(value, sort_keys=True, separators=(",", ":"), allow_nan=False)


def finding_times(finding: Mapping[str, Any]) -> tuple[int, int]:
    """A finding's ``(start_ns, end_ns)`` (report.json writes them as integer strings)."""
    return int(finding["start_ns"]), int(finding["end_ns"])


def event_metadata(finding: Mapping[str, Any], index: int) -> dict[str, str]:
    """The string map of an event message (:data:`EVENT_METADATA_KEYS`, in that order)."""
    values: dict[str, str] = {
        "index": str(index),
        "confidence": _json_compact(finding.get("confidence")),
        "cameras": ",".join(str(view) for view in finding.get("cameras", [])),
        "start_step": str(int(finding["start_step"])),
        "end_step": str(int(finding["end_step"])),
    }
    if finding.get("confirmed_step") is not None:
        values["confirmed_step"] = str(int(finding["confirmed_step"]))
    values["recoverable"] = "true" if finding.get("recoverable") else "false"
    values["evidence"] = _json_compact(finding.get("evidence", {}))
    return values


def event_message(finding: Mapping[str, Any], index: int) -> JsonObject:
    """One finding's ``actfovea.Event``."""
    start_ns, end_ns = finding_times(finding)
    return {
        "start": foxglove_time(start_ns),
        "end": foxglove_time(end_ns),
        "type": str(finding["type"]),
        "metadata": event_metadata(finding, index),
    }


def event_record(finding: Mapping[str, Any], index: int) -> dict[str, str]:
    """One finding's MCAP metadata record: its type, start/end ns and :func:`event_metadata`."""
    start_ns, end_ns = finding_times(finding)
    return {
        "type": str(finding["type"]),
        "start_ns": str(start_ns),
        "end_ns": str(end_ns),
        **event_metadata(finding, index),
    }


def audit_record(report: Mapping[str, Any], slug: str) -> dict[str, str]:
    """The ``actfovea.audit`` metadata record of a report."""
    log = report.get("log", {})
    tool = report.get("tool", {})
    return {
        "log": str(log.get("name", "")),
        "content_hash": str(log.get("content_hash", "")),
        "config_hash": str(report.get("config_hash", "")),
        "verdict": str(report.get("verdict", "")),
        "findings": str(len(report.get("findings", []))),
        "audit_slug": slug,
        "audit_tool": f"{tool.get('name', '')}/{tool.get('version', '')}",
    }


# -- the file --------------------------------------------------------------------------------


@dataclass(frozen=True, slots=True, kw_only=True)
class ExportSummary:
    """What :func:`export_annotated_mcap` wrote."""

    output: Path
    messages: Mapping[str, int]
    """Messages per topic, in channel order."""
    events: int
    """Findings written (one events message and one metadata record each)."""
    metadata_records: int
    """All metadata records (:data:`AUDIT_METADATA_NAME` and one per finding)."""
    steps: int
    """Steps of the log (one :data:`RISK_TOPIC` message each)."""
    warnings: tuple[str, ...] = ()
    """Things the caller should tell the user (e.g. the audit used another config)."""

    @property
    def total_messages(self) -> int:
        """Messages on all topics."""
        return sum(self.messages.values())


def check_audit_matches(
    results: AuditResults, log_path: Path, options: LoadOptions
) -> tuple[str, ...]:
    """Refuse an audit folder written for another log; warn when it used another config.

    Another config may project c_t and Gamma_t differently from what the monitor saw, but the
    export still shows the audit's own results, so that is a warning, not an error.
    """
    report = results.report
    expected = report.get("log", {}).get("content_hash")
    if expected is not None:
        _, actual = content_hash(log_path)
        if actual != expected:
            msg = (
                f"the audit folder {results.slug}/ is for another log "
                f"({report.get('log', {}).get('name')}, {expected}); audit this log first"
            )
            raise UsageError(msg, file=display_name(log_path))
    expected_config = report.get("config_hash")
    if expected_config is not None and options.config.config_hash() != expected_config:
        return (
            f"the audit in {results.slug}/ used another config ({expected_config}); the contact "
            "centres and corridors are drawn with this one (pass the audit's config to match)",
        )
    return ()


def _rows_by_step(results: AuditResults) -> dict[int, Mapping[str, Any]]:
    records = results.steps.to_dict(orient="records")
    return {int(row["step"]): {str(key): value for key, value in row.items()} for row in records}


def _frame_metadata(view: str, frame_id: str | None, step: int) -> dict[str, str]:
    return {"view": view, "frame_id": frame_id or "", "step": str(step)}


@dataclass(slots=True)
class _Channels:
    """The open writer's channel ids and message counts, in registration order."""

    writer: Any
    ids: dict[str, int]
    counts: dict[str, int]

    def write(self, topic: str, log_time: int, message: Mapping[str, Any]) -> None:
        self.writer.add_message(
            channel_id=self.ids[topic],
            log_time=log_time,
            publish_time=log_time,
            data=message_bytes(message),
            sequence=self.counts[topic],
        )
        self.counts[topic] += 1


def _register(
    writer: Any, views: Sequence[str], cameras: Mapping[str, CameraInfo], report: Mapping[str, Any]
) -> _Channels:
    image_topics = {
        str(camera.get("view")): str(camera.get("image_topic") or "")
        for camera in report.get("cameras", [])
    }
    annotations_id = writer.register_schema(
        name=ANNOTATIONS_SCHEMA_NAME,
        encoding=SCHEMA_ENCODING,
        data=schema_bytes(IMAGE_ANNOTATIONS_SCHEMA),
    )
    risk_id = writer.register_schema(
        name=RISK_SCHEMA_NAME, encoding=SCHEMA_ENCODING, data=schema_bytes(risk_schema(views))
    )
    event_id = writer.register_schema(
        name=EVENT_SCHEMA_NAME, encoding=SCHEMA_ENCODING, data=schema_bytes(EVENT_SCHEMA)
    )
    ids: dict[str, int] = {}
    for view in views:
        camera = cameras.get(view)
        ids[annotations_topic(view)] = writer.register_channel(
            topic=annotations_topic(view),
            message_encoding=MESSAGE_ENCODING,
            schema_id=annotations_id,
            metadata={
                "view": view,
                "frame_id": (camera.frame_id if camera is not None else None) or "",
                "image_topic": image_topics.get(view, ""),
            },
        )
    ids[RISK_TOPIC] = writer.register_channel(
        topic=RISK_TOPIC, message_encoding=MESSAGE_ENCODING, schema_id=risk_id, metadata={}
    )
    ids[EVENTS_TOPIC] = writer.register_channel(
        topic=EVENTS_TOPIC, message_encoding=MESSAGE_ENCODING, schema_id=event_id, metadata={}
    )
    return _Channels(writer=writer, ids=ids, counts=dict.fromkeys(ids, 0))


def annotation_stamp(image_log_ns: int, stamps: tuple[int, int | None] | None) -> int:
    """The stamp an image's annotations carry: its header stamp, else its log time.

    ``stamps`` is (log time, header stamp) of the camera's frame as the stamp pass read it; a
    log time other than ``image_log_ns`` would be another frame, so the log time is kept then.
    """
    if stamps is None:
        return image_log_ns
    log_ns, header_ns = stamps
    if log_ns != image_log_ns or header_ns is None or header_ns < 0:
        return image_log_ns
    return header_ns


def _write_steps(
    channels: _Channels,
    *,
    scene_steps: Iterator[SceneStep],
    rows: Mapping[int, Mapping[str, Any]],
    views: Sequence[str],
    styles: Mapping[str, AnnotationStyle],
    events: Sequence[tuple[int, int, Mapping[str, Any]]],
    log_name: str,
) -> int:
    """Write the risk, annotation and event messages in log-time order; return the step count."""
    pending = deque(events)
    last_frame: dict[str, int | None] = dict.fromkeys(views)
    count = 0
    for scene_step in scene_steps:
        row = rows.get(scene_step.step)
        if row is None:
            msg = (
                f"steps.parquet has no row for step {scene_step.step}; "
                "re-run actfovea audit on this log"
            )
            raise InputError(msg, file=log_name)
        # Events first: a finding starts at one of its steps, so its message precedes them.
        while pending and pending[0][0] <= scene_step.t_ns:
            start_ns, index, finding = pending.popleft()
            channels.write(EVENTS_TOPIC, start_ns, event_message(finding, index))
        channels.write(RISK_TOPIC, scene_step.t_ns, risk_message(row, views))
        state = str(row.get("state", "unknown"))
        risk = finite_number(row.get("risk"))
        for view in views:
            frame = scene_step.cameras.get(view)
            image_ns = None if frame is None else frame.image_t_ns
            if frame is None or image_ns is None or image_ns == last_frame[view]:
                continue  # no frame yet, or the step reuses the previous one
            last_frame[view] = image_ns
            message = image_annotations(
                stamp_ns=annotation_stamp(image_ns, (image_ns, frame.image_stamp_ns)),
                contact_px=frame.contact_px,
                corridor_px=frame.corridor_px,
                observed_px=row_point(row, view, "observed"),
                overlay_box=row_box(row, view),
                state=state,
                risk=risk,
                style=styles[view],
                metadata=_frame_metadata(view, frame.frame_id, scene_step.step),
            )
            channels.write(annotations_topic(view), scene_step.t_ns, message)
        count += 1
    for start_ns, index, finding in pending:
        channels.write(EVENTS_TOPIC, start_ns, event_message(finding, index))
    if count != len(rows):
        msg = (
            f"steps.parquet has {len(rows)} steps but the log has {count}; "
            "re-run actfovea audit on this log"
        )
        raise InputError(msg, file=log_name)
    return count


def _write(
    stream: IO[bytes], results: AuditResults, log_path: Path, options: LoadOptions
) -> tuple[dict[str, int], int]:
    """Write the whole MCAP to ``stream``; return the messages per topic and the step count."""
    findings = results.findings
    events = sorted(
        ((finding_times(finding)[0], index, finding) for index, finding in enumerate(findings)),
        key=lambda item: (item[0], item[1]),
    )
    rows = _rows_by_step(results)
    # mcap's Writer is untyped; Any keeps its calls out of mypy's untyped-call check.
    writer: Any = Writer(stream, chunk_size=CHUNK_SIZE_BYTES, compression=COMPRESSION)
    writer.start(profile=WRITER_PROFILE, library=WRITER_LIBRARY)
    with contextlib.ExitStack() as stack:
        scene = stack.enter_context(open_scene(log_path, options, with_images=False))
        views = results.views or list(scene.cameras)
        styles = {
            view: AnnotationStyle.for_image(
                scene.cameras[view].width if view in scene.cameras else 0,
                scene.cameras[view].height if view in scene.cameras else 0,
            )
            for view in views
        }
        channels = _register(writer, views, scene.cameras, results.report)
        writer.add_metadata(AUDIT_METADATA_NAME, audit_record(results.report, results.slug))
        for index, finding in enumerate(findings):
            writer.add_metadata(f"{EVENT_METADATA_PREFIX}{index}", event_record(finding, index))
        steps = _write_steps(
            channels,
            scene_steps=scene.steps,
            rows=rows,
            views=views,
            styles=styles,
            events=events,
            log_name=scene.log_name,
        )
    writer.finish()
    return dict(channels.counts), steps


def export_annotated_mcap(
    results: AuditResults, log_path: Path, options: LoadOptions, output: Path
) -> ExportSummary:
    """Write the Foxglove sidecar MCAP of ``log_path``'s audit ``results`` to ``output``.

    The file is written to a temporary sibling and renamed into place, so ``output`` is either
    the previous file or the complete new one. Raises :class:`UsageError` when ``output`` is (or
    links to, or lies inside) the input log, is a directory, or when the audit was made of
    another log (by content hash); :class:`InputError` when the log cannot be read or its steps
    do not match ``steps.parquet``. An audit made with another config is a warning in the
    returned summary.
    """
    check_output_file(log_path, output, inputs=[*results.input_files(), *options.input_files()])
    warnings = check_audit_matches(results, log_path, options)
    temporary = temporary_sibling(output, directory=False)
    try:
        with temporary.open("wb") as stream:
            counts, steps = _write(stream, results, log_path, options)
        replace_into(temporary, output)
    except BaseException:
        temporary.unlink(missing_ok=True)
        raise
    findings = len(results.findings)
    return ExportSummary(
        output=output,
        messages=MappingProxyType(counts),
        events=findings,
        metadata_records=1 + findings,
        steps=steps,
        warnings=warnings,
    )


def exported_topics(views: Iterable[str]) -> list[str]:
    """The sidecar's topics for cameras ``views``, in channel order."""
    return [*(annotations_topic(view) for view in views), RISK_TOPIC, EVENTS_TOPIC]


__all__ = [
    "ANNOTATIONS_SCHEMA_NAME",
    "AUDIT_METADATA_NAME",
    "EVENTS_TOPIC",
    "EVENT_METADATA_PREFIX",
    "EVENT_SCHEMA",
    "EVENT_SCHEMA_NAME",
    "IMAGE_ANNOTATIONS_SCHEMA",
    "RISK_SCHEMA_NAME",
    "RISK_TOPIC",
    "AnnotationStyle",
    "ExportSummary",
    "annotation_stamp",
    "annotations_topic",
    "audit_record",
    "check_audit_matches",
    "event_message",
    "event_metadata",
    "event_record",
    "export_annotated_mcap",
    "exported_topics",
    "finite_runs",
    "foxglove_time",
    "image_annotations",
    "risk_message",
    "risk_schema",
]
