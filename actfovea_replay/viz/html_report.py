"""A self-contained static HTML page per audited log, and an index page linking them.

:func:`render_log_page` is pure: from one log's :class:`~actfovea_replay.viz.scene.AuditResults`
and the PNG thumbnails of its findings it returns the page's HTML text, with the verdict, a
findings table, the risk timeline R_t (and each camera's consistency) as inline SVG with every
finding's step span shaded, and the thumbnails under each finding. Nothing on the page reaches
the network: the CSS is inline, there is no script, images are base64 ``data:`` URIs, and a
Content-Security-Policy forbids anything else. The output is byte-identical for the same inputs
(fixed float formatting, no wall-clock time, no absolute path).

:func:`render_thumbnails` is the adapter that reads the log: it streams it once with
:func:`~actfovea_replay.viz.scene.open_scene` and draws, on the first frame of each finding, the
preserve mask M_t (Eq. 2), the contact centre c_t, the corridor Gamma_t, the observed centre
c-hat_t and the overlay box. :func:`write_html_reports` writes ``<slug>/report.html`` per log and
``index.html`` into an audit folder.
"""

from __future__ import annotations

import base64
import html
import json
import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Final
from urllib.parse import quote

import cv2
import numpy as np
from numpy.typing import NDArray

from actfovea_replay.atomic import write_bytes_atomically
from actfovea_replay.ingest.load import LoadOptions
from actfovea_replay.monitor.foveation import preserve_mask
from actfovea_replay.settings.foveation import FoveationConfig
from actfovea_replay.viz.scene import REPORT_FILE, AuditResults, CameraFrame, open_scene

F64 = NDArray[np.float64]
U8 = NDArray[np.uint8]
RGB = tuple[int, int, int]

PAGE_FILE: Final = "report.html"
"""The page written into each log's audit folder."""
INDEX_FILE: Final = "index.html"
"""The page written into the audit folder, linking every log's page."""
SUMMARY_FILE: Final = "summary.json"
"""The audit run's summary (read for the logs whose audit failed)."""

# ----------------------------------------------------------------------------- thumbnails

THUMBNAIL_MIN_WIDTH_PX: Final = 256
"""Thumbnails are upscaled (nearest neighbour, by a whole factor) to at least this width [px]."""
PNG_COMPRESSION: Final = 6
"""zlib level of the thumbnail PNGs (fixed, so the bytes are reproducible)."""
MASK_TINT_RGB: Final[RGB] = (64, 200, 255)
"""Colour of the preserve-mask tint M_t."""
MASK_TINT_ALPHA: Final = 0.35
"""Opacity of the preserve-mask tint (0 = invisible, 1 = opaque)."""
CONTACT_RGB: Final[RGB] = (255, 215, 0)
"""Colour of the contact centre c_t (a circle)."""
CORRIDOR_RGB: Final[RGB] = (0, 255, 128)
"""Colour of the corridor polyline Gamma_t."""
OBSERVED_RGB: Final[RGB] = (255, 64, 255)
"""Colour of the observed centre c-hat_t (a cross)."""
OVERLAY_BOX_RGB: Final[RGB] = (255, 40, 40)
"""Colour of the overlay box."""
MARKER_RADIUS_PX: Final = 6
"""Radius of the contact circle and half-size of the observed cross, in thumbnail pixels."""
LINE_THICKNESS_PX: Final = 2
"""Thickness of every line drawn on a thumbnail, in thumbnail pixels."""
_SHIFT_BITS: Final = 4
"""Fractional bits of OpenCV's sub-pixel drawing coordinates (1/16 px)."""
_DRAW_LIMIT_PX: Final = 1e5
"""Thumbnail coordinates are clipped to +/- this before drawing, so the fixed-point ints fit."""

# ----------------------------------------------------------------------------- the timeline

PLOT_WIDTH_PX: Final = 960
"""Width of the risk timeline's SVG [px]."""
PLOT_HEIGHT_PX: Final = 320
"""Height of the risk timeline's SVG [px]."""
PLOT_MARGINS_PX: Final = (40, 16, 40, 56)
"""Plot-area margins inside the SVG (top, right, bottom, left) [px]; the top holds the labels."""
PLOT_MAX_POINTS: Final = 2000
"""A series with more steps than this is reduced to the min and max of each of this many bins."""
PLOT_X_TICKS: Final = 10
"""At most this many step ticks on the x axis."""
PLOT_Y_TICKS: Final = (0.0, 0.25, 0.5, 0.75, 1.0)
"""The y ticks (fractions of the y range)."""
RISK_RGB: Final[RGB] = (20, 20, 20)
"""Colour of the risk line R_t."""
CONSISTENCY_RGB: Final[tuple[RGB, ...]] = (
    (31, 119, 180),
    (44, 160, 44),
    (148, 103, 189),
    (140, 86, 75),
    (23, 190, 207),
    (188, 189, 34),
)
"""Colours of the cameras' consistency lines, in view order (cycled)."""
FINDING_RGB: Final[Mapping[str, RGB]] = {
    "overlay": (214, 39, 40),
    "delay": (255, 127, 14),
    "freeze": (31, 119, 180),
    "drift": (148, 103, 189),
}
"""Shading colour of each finding type on the timeline (and its table badge)."""
FINDING_DEFAULT_RGB: Final[RGB] = (127, 127, 127)
"""Shading colour of a finding type missing from :data:`FINDING_RGB`."""
FINDING_SHADE_OPACITY: Final = 0.18
"""Opacity of a finding's shaded step span."""
FINDING_LABEL_ROWS: Final = 3
"""Finding labels take turns over this many rows above the plot, so neighbours do not collide."""
FINDING_MIN_SPAN_PX: Final = 2.0
"""A finding spanning a single step is still shaded this wide [px]."""

# ----------------------------------------------------------------------------- text

SECONDS_DECIMALS: Final = 3
"""Decimals of the times (seconds since the first step) in the findings table."""
CONFIDENCE_DECIMALS: Final = 3
"""Decimals of a finding's confidence."""
EVIDENCE_SIGNIFICANT: Final = 4
"""Significant digits of the float values in the evidence summary."""
SVG_DECIMALS: Final = 1
"""Decimals of every SVG coordinate."""

_CSP: Final = "default-src 'none'; img-src data:; style-src 'unsafe-inline'"
"""The pages' Content-Security-Policy: inline styles and data-URI images only, no network."""

_CSS: Final = """
body { font-family: system-ui, -apple-system, "Segoe UI", sans-serif; margin: 24px;
  color: #1a1a1a; background: #fff; max-width: 1100px; }
h1 { font-size: 1.5em; margin: 0 0 8px; }
h2 { font-size: 1.15em; margin: 24px 0 8px; }
.verdict { display: inline-block; padding: 2px 10px; border-radius: 10px; font-size: 0.8em;
  vertical-align: middle; color: #fff; background: #555; }
.verdict-clean { background: #2e7d32; }
.verdict-disturbed { background: #c62828; }
.verdict-failed { background: #6d4c41; }
dl.meta { display: grid; grid-template-columns: max-content auto; gap: 2px 16px; margin: 0; }
dl.meta dt { font-weight: 600; }
dl.meta dd { margin: 0; overflow-wrap: anywhere; }
table { border-collapse: collapse; font-size: 0.9em; }
th, td { border: 1px solid #ccc; padding: 4px 8px; text-align: left; vertical-align: top; }
th { background: #f2f2f2; }
td.num { text-align: right; font-variant-numeric: tabular-nums; }
.type { display: inline-block; padding: 0 6px; border-radius: 4px; color: #fff; }
tr.finding-thumbs td { border-top: none; background: #fafafa; }
figure { display: inline-block; margin: 4px 12px 4px 0; vertical-align: top; }
figure img { image-rendering: pixelated; border: 1px solid #999; display: block; }
figcaption { font-size: 0.85em; color: #444; }
.swatch { display: inline-block; width: 12px; height: 12px; border: 1px solid #666;
  vertical-align: middle; margin: 0 4px 0 12px; }
.legend { font-size: 0.85em; color: #333; margin: 4px 0; }
svg text { font-family: system-ui, sans-serif; }
.none { color: #666; font-style: italic; }
"""
"""The pages' inline stylesheet."""


# ============================================================================ the log page


def render_log_page(
    results: AuditResults,
    thumbnails: Mapping[int, Mapping[str, bytes]],
    *,
    index_href: str | None = None,
) -> str:
    """The HTML text of one log's page (pure: the same inputs give the same text).

    ``thumbnails`` maps a finding's index in ``results.findings`` to ``{view: PNG bytes}``
    (:func:`render_thumbnails`); a finding without an entry shows no frame. ``index_href``,
    when given, is a (relative) link back to the index page.
    """
    report = results.report
    log_name = str(report.get("log", {}).get("name", results.slug))
    verdict = str(report.get("verdict", "unknown"))
    findings = results.findings
    first_ns = _first_ns(results)
    back = (
        f'<p><a href="{_attr(index_href)}">&larr; all logs</a></p>'
        if index_href is not None
        else ""
    )
    parts = [
        _head(f"{log_name} \u2014 {verdict}"),
        "<body>",
        back,
        f"<h1>{_text(log_name)} {_verdict_badge(verdict)}</h1>",
        _meta_list(results, first_ns),
        f"<h2>Findings ({len(findings)})</h2>",
        _findings_table(results, thumbnails, first_ns),
        "<h2>Risk timeline</h2>",
        _timeline_svg(results),
        _timeline_legend(results),
        _messages_section("Monitor notes", report.get("notes", [])),
        _messages_section("Log problems", report.get("problems", [])),
        "</body>\n</html>\n",
    ]
    return "\n".join(part for part in parts if part)


def _head(title: str) -> str:
    return (
        "<!DOCTYPE html>\n"
        '<html lang="en">\n<head>\n<meta charset="utf-8">\n'
        f'<meta http-equiv="Content-Security-Policy" content="{_attr(_CSP)}">\n'
        '<meta name="viewport" content="width=device-width, initial-scale=1">\n'
        f"<title>{_text(title)}</title>\n<style>{_CSS}</style>\n</head>"
    )


def _first_ns(results: AuditResults) -> int | None:
    """The log time of the first step: the report's, else the steps table's."""
    first = results.report.get("steps", {}).get("first_ns")
    if first is not None:
        return int(first)
    if "t_ns" in results.steps.columns and len(results.steps):
        return int(results.steps["t_ns"].min())
    return None


def _meta_list(results: AuditResults, first_ns: int | None) -> str:
    report = results.report
    log = report.get("log", {})
    steps = report.get("steps", {})
    rows: list[tuple[str, str]] = []
    if log.get("format") is not None:
        rows.append(("format", str(log["format"])))
    if log.get("content_hash") is not None:
        rows.append(("content hash", str(log["content_hash"])))
    count = steps.get("count", len(results.steps))
    rows.append(("steps", str(count)))
    last = steps.get("last_ns")
    if first_ns is not None and last is not None:
        rows.append(("duration", f"{_seconds(int(last) - first_ns)} s"))
    rows.append(("cameras", ", ".join(results.views) or "none"))
    instruction = report.get("policy", {}).get("instruction")
    if instruction:
        rows.append(("instruction", str(instruction)))
    tool = report.get("tool", {})
    if tool.get("name") is not None:
        rows.append(("audited by", f"{tool['name']} {tool.get('version', '')}".strip()))
    if report.get("config_hash") is not None:
        rows.append(("config hash", str(report["config_hash"])))
    items = "".join(f"<dt>{_text(key)}</dt><dd>{_text(value)}</dd>" for key, value in rows)
    return f'<dl class="meta">{items}</dl>'


_TABLE_HEAD: Final = (
    "#",
    "type",
    "start step",
    "end step",
    "start [s]",
    "end [s]",
    "cameras",
    "confidence",
    "recoverable",
    "evidence",
)
"""The findings table's columns."""


def _findings_table(
    results: AuditResults, thumbnails: Mapping[int, Mapping[str, bytes]], first_ns: int | None
) -> str:
    findings = results.findings
    if not findings:
        return '<p class="none">No findings: the monitor saw the log as consistent.</p>'
    head = "".join(f"<th>{_text(name)}</th>" for name in _TABLE_HEAD)
    rows = [f'<table id="findings">\n<thead><tr>{head}</tr></thead>\n<tbody>']
    for index, finding in enumerate(findings):
        kind = str(finding.get("type", "?"))
        cells = [
            _num(str(index + 1)),
            f"<td>{_type_badge(kind)}</td>",
            _num(str(finding.get("start_step", ""))),
            _num(str(finding.get("end_step", ""))),
            _num(_relative_seconds(finding.get("start_ns"), first_ns)),
            _num(_relative_seconds(finding.get("end_ns"), first_ns)),
            f"<td>{_text(', '.join(str(c) for c in finding.get('cameras', [])))}</td>",
            _num(_fixed(finding.get("confidence"), CONFIDENCE_DECIMALS)),
            f"<td>{_text(_yes_no(finding.get('recoverable')))}</td>",
            f"<td>{_text(evidence_summary(finding.get('evidence', {})))}</td>",
        ]
        rows.append(
            f'<tr class="finding" id="finding-{index + 1}" data-type="{_attr(kind)}">'
            + "".join(cells)
            + "</tr>"
        )
        figures = _figures(index, finding, thumbnails.get(index, {}), results.views)
        rows.append(
            f'<tr class="finding-thumbs"><td colspan="{len(_TABLE_HEAD)}">{figures}</td></tr>'
        )
    rows.append("</tbody>\n</table>")
    rows.append(_thumbnail_legend())
    return "\n".join(rows)


def _figures(
    index: int, finding: Mapping[str, Any], images: Mapping[str, bytes], views: Sequence[str]
) -> str:
    if not images:
        return '<span class="none">no camera frame at this finding</span>'
    flagged = {str(camera) for camera in finding.get("cameras", [])}
    ordered = [v for v in views if v in images] + sorted(set(images) - set(views))
    figures = []
    for view in ordered:
        data = base64.b64encode(images[view]).decode("ascii")
        note = " (flagged)" if view in flagged else ""
        alt = f"finding {index + 1}, {view}"
        figures.append(
            f'<figure><img src="data:image/png;base64,{data}" alt="{_attr(alt)}">'
            f"<figcaption>{_text(view + note)}, frame at the finding's start (step "
            f"{_text(str(finding.get('start_step', '?')))})</figcaption></figure>"
        )
    return "".join(figures)


def _thumbnail_legend() -> str:
    entries = (
        (_rgb_hex(MASK_TINT_RGB), "preserve mask M_t"),
        (_rgb_hex(CONTACT_RGB), "contact centre c_t"),
        (_rgb_hex(CORRIDOR_RGB), "corridor \u0393_t"),
        (_rgb_hex(OBSERVED_RGB), "observed centre \u0109_t"),
        (_rgb_hex(OVERLAY_BOX_RGB), "overlay box"),
    )
    return _legend("Frames:", entries)


def _legend(label: str, entries: Iterable[tuple[str, str]]) -> str:
    items = "".join(
        f'<span class="swatch" style="background:{colour}"></span>{_text(name)}'
        for colour, name in entries
    )
    return f'<p class="legend">{_text(label)}{items}</p>'


def _timeline_legend(results: AuditResults) -> str:
    entries = [(_rgb_hex(RISK_RGB), "risk R_t")]
    for view, colour in _consistency_series(results):
        entries.append((_rgb_hex(colour), f"{view} consistency (dashed)"))
    kinds = sorted({str(f.get("type", "?")) for f in results.findings})
    entries.extend((_rgb_hex(_finding_rgb(kind)), f"{kind} finding") for kind in kinds)
    return _legend("Timeline:", entries)


def _messages_section(title: str, messages: Sequence[Mapping[str, Any]]) -> str:
    if not messages:
        return ""
    items = "".join(f"<li>{_text(evidence_summary(message))}</li>" for message in messages)
    return f"<h2>{_text(title)} ({len(messages)})</h2>\n<ul>{items}</ul>"


# ----------------------------------------------------------------------------- the SVG plot


def _consistency_series(results: AuditResults) -> list[tuple[str, RGB]]:
    """The views with a ``<view>.consistency`` column, each with its line colour."""
    columns = results.steps.columns
    views = [view for view in results.views if f"{view}.consistency" in columns]
    return [
        (view, CONSISTENCY_RGB[index % len(CONSISTENCY_RGB)]) for index, view in enumerate(views)
    ]


@dataclass(frozen=True, slots=True, kw_only=True)
class _PlotFrame:
    """The timeline's plot area [px] and the step and value ranges it maps onto it."""

    left: float
    top: float
    width: float
    height: float
    first_step: float
    last_step: float
    y_max: float

    @property
    def right(self) -> float:
        """The plot area's right edge [px]."""
        return self.left + self.width

    @property
    def bottom(self) -> float:
        """The plot area's bottom edge [px]."""
        return self.top + self.height

    def x(self, step: float) -> float:
        """The x coordinate of ``step`` (the middle when the log has one step)."""
        if self.last_step == self.first_step:
            return self.left + self.width / 2.0
        return self.left + (step - self.first_step) / (self.last_step - self.first_step) * (
            self.width
        )

    def y(self, value: float) -> float:
        """The y coordinate of ``value``, clipped to [0, y_max]."""
        clipped = min(max(value, 0.0), self.y_max)
        return self.top + (1.0 - clipped / self.y_max) * self.height


def _timeline_svg(results: AuditResults) -> str:
    top, right, bottom, left = PLOT_MARGINS_PX
    width, height = PLOT_WIDTH_PX, PLOT_HEIGHT_PX
    plot_w = width - left - right
    plot_h = height - top - bottom
    steps = results.steps
    open_tag = (
        f'<svg id="risk-timeline" xmlns="http://www.w3.org/2000/svg" width="{width}" '
        f'height="{height}" viewBox="0 0 {width} {height}" role="img" '
        'aria-label="risk R_t per step, with the findings shaded">'
    )
    parts = [open_tag, "<title>Risk R_t per step</title>"]
    parts.append(
        f'<rect x="{left}" y="{top}" width="{plot_w}" height="{plot_h}" fill="#fcfcfc" '
        'stroke="#999"/>'
    )
    if "step" not in steps.columns or not len(steps):
        parts.append(
            f'<text x="{_svg(left + plot_w / 2)}" y="{_svg(top + plot_h / 2)}" '
            'text-anchor="middle" fill="#666">no steps</text>'
        )
        parts.append("</svg>")
        return "\n".join(parts)
    x_steps = steps["step"].to_numpy(dtype=np.float64)
    series: list[tuple[str, F64, RGB, bool]] = []
    if "risk" in steps.columns:
        series.append(("risk", steps["risk"].to_numpy(dtype=np.float64), RISK_RGB, False))
    for view, colour in _consistency_series(results):
        values = steps[f"{view}.consistency"].to_numpy(dtype=np.float64)
        series.append((f"{view}.consistency", values, colour, True))
    peak = max(
        (float(np.nanmax(values)) for _, values, _, _ in series if np.isfinite(values).any()),
        default=1.0,
    )
    frame = _PlotFrame(
        left=left,
        top=top,
        width=plot_w,
        height=plot_h,
        first_step=float(np.min(x_steps)),
        last_step=float(np.max(x_steps)),
        # R_t and the consistencies live in [0, 1]; widen only if a value ever exceeds it.
        y_max=max(1.0, math.ceil(peak * 10.0) / 10.0),
    )
    parts.extend(_axes(frame))
    parts.extend(
        _finding_span(index, finding, frame) for index, finding in enumerate(results.findings)
    )
    for name, values, colour, dashed in series:
        path = _path_data(x_steps, values, frame)
        if not path:
            continue
        dash = ' stroke-dasharray="5 3"' if dashed else ""
        weight = "1.2" if dashed else "2"
        parts.append(
            f'<path class="series" data-series="{_attr(name)}" d="{path}" fill="none" '
            f'stroke="{_rgb_hex(colour)}" stroke-width="{weight}"{dash}/>'
        )
    parts.append("</svg>")
    return "\n".join(parts)


def _axes(frame: _PlotFrame) -> list[str]:
    """Grid lines, ticks and axis labels."""
    parts = []
    for fraction in PLOT_Y_TICKS:
        value = fraction * frame.y_max
        y = _svg(frame.y(value))
        parts.append(
            f'<line x1="{_svg(frame.left)}" y1="{y}" x2="{_svg(frame.right)}" y2="{y}" '
            'stroke="#e3e3e3"/>'
            f'<text x="{_svg(frame.left - 6)}" y="{_svg(frame.y(value) + 4)}" font-size="11" '
            f'text-anchor="end" fill="#444">{value:.2f}</text>'
        )
    for tick in _step_ticks(frame.first_step, frame.last_step):
        x = _svg(frame.x(tick))
        parts.append(
            f'<line x1="{x}" y1="{_svg(frame.bottom)}" x2="{x}" y2="{_svg(frame.bottom + 4)}" '
            'stroke="#444"/>'
            f'<text x="{x}" y="{_svg(frame.bottom + 16)}" font-size="11" '
            f'text-anchor="middle" fill="#444">{tick}</text>'
        )
    middle_y = _svg(frame.top + frame.height / 2)
    parts.append(
        f'<text x="{_svg(frame.left + frame.width / 2)}" y="{_svg(frame.bottom + 32)}" '
        'font-size="12" text-anchor="middle" fill="#222">step</text>'
        f'<text x="14" y="{middle_y}" font-size="12" text-anchor="middle" '
        f'fill="#222" transform="rotate(-90 14 {middle_y})">R_t, consistency</text>'
    )
    return parts


def _finding_span(index: int, finding: Mapping[str, Any], frame: _PlotFrame) -> str:
    """A finding's shaded [start_step, end_step] span, labelled with its number and type."""
    kind = str(finding.get("type", "?"))
    colour = _rgb_hex(_finding_rgb(kind))
    ends = [
        min(max(frame.x(float(finding.get(key, 0))), frame.left), frame.right)
        for key in ("start_step", "end_step")
    ]
    x0, x1 = min(ends), max(ends)
    if x1 - x0 < FINDING_MIN_SPAN_PX:
        x0 = max(frame.left, min(x0, frame.right - FINDING_MIN_SPAN_PX))
        x1 = x0 + FINDING_MIN_SPAN_PX
    label_y = frame.top - 4 - 11 * (index % FINDING_LABEL_ROWS)
    # A span starting near the right edge carries its label to its left, inside the SVG.
    near_right = x0 > frame.right - 100
    label_x, anchor = (x1 - 2, "end") if near_right else (x0 + 2, "start")
    span = f"steps {finding.get('start_step')}\u2013{finding.get('end_step')}"
    return (
        f'<g class="finding-span-group" data-finding="{index + 1}">'
        f'<rect class="finding-span" data-finding="{index + 1}" data-type="{_attr(kind)}" '
        f'x="{_svg(x0)}" y="{_svg(frame.top)}" width="{_svg(x1 - x0)}" '
        f'height="{_svg(frame.height)}" fill="{colour}" fill-opacity="{FINDING_SHADE_OPACITY}" '
        f'stroke="{colour}" stroke-opacity="0.6"/>'
        f'<text class="finding-label" x="{_svg(label_x)}" y="{_svg(label_y)}" font-size="11" '
        f'text-anchor="{anchor}" fill="{colour}">{index + 1}: {_text(kind)}</text>'
        f"<title>{_text(f'finding {index + 1}: {kind}, {span}')}</title></g>"
    )


def _path_data(x_steps: F64, values: F64, frame: _PlotFrame) -> str:
    """SVG path commands of one series; a NaN breaks the line, long series are binned."""
    xs, ys = _reduce(x_steps, values, max(1, min(PLOT_MAX_POINTS, int(frame.width) * 2)))
    commands: list[str] = []
    pen_down = False
    for x, y in zip(xs.tolist(), ys.tolist(), strict=True):
        if not math.isfinite(y):
            pen_down = False
            continue
        command = "L" if pen_down else "M"
        commands.append(f"{command}{_svg(frame.x(x))} {_svg(frame.y(y))}")
        pen_down = True
    return " ".join(commands)


def _reduce(x_steps: F64, values: F64, max_points: int) -> tuple[F64, F64]:
    """At most ~``max_points`` points: each of ``max_points // 2`` bins keeps its min and max."""
    if len(values) <= max_points:
        return x_steps, values
    bins = max(1, max_points // 2)
    edges = np.linspace(0, len(values), bins + 1).astype(np.int64)
    keep: list[int] = []
    for start, stop in zip(edges[:-1].tolist(), edges[1:].tolist(), strict=True):
        if stop <= start:
            continue
        chunk = values[start:stop]
        finite = np.isfinite(chunk)
        if not finite.any():
            keep.append(start)  # a NaN keeps the gap visible
            continue
        masked_low = np.where(finite, chunk, np.inf)
        masked_high = np.where(finite, chunk, -np.inf)
        low = start + int(np.argmin(masked_low))
        high = start + int(np.argmax(masked_high))
        keep.extend(sorted({low, high}))
    index = np.asarray(keep, dtype=np.int64)
    return x_steps[index], values[index]


def _step_ticks(lo: float, hi: float) -> list[int]:
    """Whole-step ticks at a 1-2-5 spacing, at most :data:`PLOT_X_TICKS` of them."""
    first, last = math.ceil(lo), math.floor(hi)
    if last <= first:
        return [first]
    spacing = _tick_spacing(last - first)
    start = math.ceil(first / spacing) * spacing
    return list(range(start, last + 1, spacing))


def _tick_spacing(span: int) -> int:
    """The smallest of 1, 2, 5, 10, 20, 50, ... giving at most :data:`PLOT_X_TICKS` ticks."""
    magnitude = 1
    while True:
        for factor in (1, 2, 5):
            if span / (factor * magnitude) <= PLOT_X_TICKS:
                return factor * magnitude
        magnitude *= 10


# ============================================================================ thumbnails


def render_thumbnails(
    results: AuditResults, scene_path: Path, options: LoadOptions
) -> dict[int, dict[str, bytes]]:
    """PNG thumbnails of each finding's first frame per camera, with the monitor's overlays.

    Streams ``scene_path`` once (stopping after the last finding's frames). For finding ``i``
    the result's ``[i]`` maps each camera to a PNG of the latest frame at the finding's
    ``start_step`` (or the first later step with a frame), drawn with the preserve mask M_t as a
    tint, the contact centre c_t, the corridor Gamma_t (from the log, as the monitor built them)
    and the observed centre and overlay box of ``steps.parquet`` at that step (an overlay
    finding's reported region when the box is not yet set there). ``options`` must be the ones
    the log was audited with, so the geometry matches.
    """
    findings = results.findings
    out: dict[int, dict[str, bytes]] = {index: {} for index in range(len(findings))}
    if not findings:
        return out
    pending = {index: int(finding["start_step"]) for index, finding in enumerate(findings)}
    rows = _StepRows(results)
    config = options.config.foveation
    latest: dict[str, U8] = {}
    with open_scene(scene_path, options) as scene:
        views = [view for view in results.views if view in scene.cameras]
        views += sorted(set(scene.cameras) - set(views))
        sizes = {view: (info.width, info.height) for view, info in scene.cameras.items()}
        try:
            for step in scene.steps:
                for view, frame in step.cameras.items():
                    if frame.image is not None:
                        latest[view] = frame.image
                for index, start in pending.items():
                    if step.step < start:
                        continue
                    drawn = out[index]
                    for view in views:
                        if view in drawn or view not in latest:
                            continue
                        drawn[view] = _thumbnail(
                            latest[view],
                            step.cameras.get(view),
                            rows.marks(step.step, view, findings[index]),
                            sizes.get(view, (0, 0)),
                            config,
                        )
                pending = {i: s for i, s in pending.items() if len(out[i]) < len(views)}
                if not pending:
                    break
        finally:
            # Stopping early leaves the step generator suspended; close it while the log is
            # still open, not later from the garbage collector.
            close = getattr(scene.steps, "close", None)
            if callable(close):
                close()
    return out


class _StepRows:
    """The observed centre and overlay box of each step and camera, from ``steps.parquet``."""

    def __init__(self, results: AuditResults) -> None:
        steps = results.steps
        self._columns = steps.columns
        self._steps = steps
        column: list[int] = (
            steps["step"].astype("int64").tolist() if "step" in steps.columns else []
        )
        self._rows = {int(value): position for position, value in enumerate(column)}

    def _value(self, position: int | None, column: str) -> float:
        if position is None or column not in self._columns:
            return math.nan
        return float(self._steps[column].iloc[position])

    def marks(
        self, step: int, view: str, finding: Mapping[str, Any]
    ) -> tuple[tuple[float, float], tuple[float, float, float, float]]:
        """(observed (x, y), overlay box (x0, y0, x1, y1)) at ``step``; NaN where absent."""
        position = self._rows.get(step)
        observed = (
            self._value(position, f"{view}.observed_x"),
            self._value(position, f"{view}.observed_y"),
        )
        box = tuple(self._value(position, f"{view}.overlay_{c}") for c in ("x0", "y0", "x1", "y1"))
        if not all(math.isfinite(v) for v in box):
            # The box is set once the overlay is confirmed, a few steps after the finding
            # starts; until then show the region the finding reports for this camera.
            region = finding.get("evidence", {}).get("regions", {}).get(view)
            box = tuple(float(v) for v in region) if region is not None else (math.nan,) * 4
        x0, y0, x1, y1 = box
        return observed, (x0, y0, x1, y1)


def _thumbnail(
    image: U8,
    frame: CameraFrame | None,
    marks: tuple[tuple[float, float], tuple[float, float, float, float]],
    model_size: tuple[int, int],
    config: FoveationConfig,
) -> bytes:
    """One camera frame as a PNG with the mask tinted and the geometry drawn."""
    rgb = _as_rgb(image)
    height, width = rgb.shape[:2]
    # The geometry is in the camera model's pixels; a frame of another size is scaled to it.
    model_w, model_h = model_size
    fx = width / model_w if model_w > 0 else 1.0
    fy = height / model_h if model_h > 0 else 1.0
    ratio = np.array([fx, fy])
    contact = (
        np.asarray(frame.contact_px, dtype=np.float64).reshape(-1)[:2] * ratio
        if frame is not None
        else np.full(2, np.nan)
    )
    corridor = (
        np.asarray(frame.corridor_px, dtype=np.float64).reshape(-1, 2) * ratio
        if frame is not None
        else np.zeros((0, 2))
    )
    mask = preserve_mask(height, width, contact, corridor, config)
    tinted = rgb.astype(np.float64)
    tint = np.asarray(MASK_TINT_RGB, dtype=np.float64)
    tinted[mask] = (1.0 - MASK_TINT_ALPHA) * tinted[mask] + MASK_TINT_ALPHA * tint
    base = np.clip(np.rint(tinted), 0, 255).astype(np.uint8)
    scale = max(1, math.ceil(THUMBNAIL_MIN_WIDTH_PX / width))
    canvas = np.ascontiguousarray(np.repeat(np.repeat(base, scale, axis=0), scale, axis=1))

    def point(x: float, y: float) -> tuple[int, int]:
        # Integer image coordinates are pixel centres; pixel i spans [i*s, (i+1)*s) upscaled.
        ux = min(max((x + 0.5) * scale - 0.5, -_DRAW_LIMIT_PX), _DRAW_LIMIT_PX)
        uy = min(max((y + 0.5) * scale - 0.5, -_DRAW_LIMIT_PX), _DRAW_LIMIT_PX)
        unit = 1 << _SHIFT_BITS
        return round(ux * unit), round(uy * unit)

    finite = corridor[np.all(np.isfinite(corridor), axis=1)]
    if len(finite) >= 2:
        polyline = np.array([point(x, y) for x, y in finite.tolist()], dtype=np.int32)
        cv2.polylines(
            canvas,
            [polyline.reshape(-1, 1, 2)],
            isClosed=False,
            color=CORRIDOR_RGB,
            thickness=LINE_THICKNESS_PX,
            lineType=cv2.LINE_AA,
            shift=_SHIFT_BITS,
        )
    if np.isfinite(contact).all():
        cv2.circle(
            canvas,
            point(float(contact[0]), float(contact[1])),
            MARKER_RADIUS_PX << _SHIFT_BITS,
            CONTACT_RGB,
            LINE_THICKNESS_PX,
            cv2.LINE_AA,
            _SHIFT_BITS,
        )
    (ox, oy), (x0, y0, x1, y1) = marks
    if math.isfinite(ox) and math.isfinite(oy):
        cx, cy = point(ox * fx, oy * fy)
        arm = MARKER_RADIUS_PX << _SHIFT_BITS
        for dx, dy in ((arm, arm), (arm, -arm)):
            cv2.line(
                canvas,
                (cx - dx, cy - dy),
                (cx + dx, cy + dy),
                OBSERVED_RGB,
                LINE_THICKNESS_PX,
                cv2.LINE_AA,
                _SHIFT_BITS,
            )
    if all(math.isfinite(v) for v in (x0, y0, x1, y1)):
        # Boxes are end-exclusive pixel ranges: the outline runs along the boxed pixels' edges.
        top_left = (round(x0 * fx * scale), round(y0 * fy * scale))
        bottom_right = (round(x1 * fx * scale) - 1, round(y1 * fy * scale) - 1)
        cv2.rectangle(canvas, top_left, bottom_right, OVERLAY_BOX_RGB, LINE_THICKNESS_PX)
    bgr = cv2.cvtColor(canvas, cv2.COLOR_RGB2BGR)
    ok, encoded = cv2.imencode(".png", bgr, [cv2.IMWRITE_PNG_COMPRESSION, PNG_COMPRESSION])
    if not ok:
        msg = "OpenCV could not encode a thumbnail as PNG"
        raise RuntimeError(msg)
    return bytes(encoded.tobytes())


def _as_rgb(image: U8) -> U8:
    """An (H, W, 3) uint8 copy of a grey, RGB or RGBA frame."""
    array = np.asarray(image, dtype=np.uint8)
    if array.ndim == 2:
        array = np.stack([array] * 3, axis=-1)
    elif array.shape[2] == 1:
        array = np.repeat(array, 3, axis=2)
    return np.ascontiguousarray(array[:, :, :3]).copy()


# ============================================================================ writing


def write_html_reports(
    audit_dir: Path, entries: Sequence[tuple[Path, str]], options: LoadOptions
) -> None:
    """Write ``audit_dir/<slug>/report.html`` for each ``(log path, slug)`` and ``index.html``.

    A log whose audit failed (no ``report.json`` in its folder) gets no page, and a page left
    from an earlier run is removed; the index lists it with the error from ``summary.json``.
    ``options`` must be the ones the logs were audited with. Every file is written atomically.
    """
    summary_rows = _summary_rows(audit_dir)
    index_rows: list[dict[str, Any]] = []
    for log_path, slug in entries:
        folder = audit_dir / slug
        page = folder / PAGE_FILE
        if not (folder / REPORT_FILE).is_file():
            page.unlink(missing_ok=True)
            row = summary_rows.get(slug, {})
            index_rows.append(
                {
                    "slug": slug,
                    "log": str(row.get("log", log_path.name)),
                    "verdict": str(row.get("verdict", "failed")),
                    "finding_types": [],
                    "findings": 0,
                    "steps": None,
                    "error": row.get("error"),
                    "href": None,
                }
            )
            continue
        results = AuditResults.load(folder)
        thumbnails = render_thumbnails(results, log_path, options)
        text = render_log_page(results, thumbnails, index_href=f"../{INDEX_FILE}")
        write_bytes_atomically(page, text.encode("utf-8"))
        findings = results.findings
        index_rows.append(
            {
                "slug": slug,
                "log": str(results.report.get("log", {}).get("name", slug)),
                "verdict": str(results.report.get("verdict", "unknown")),
                "finding_types": sorted({str(f.get("type", "?")) for f in findings}),
                "findings": len(findings),
                "steps": results.report.get("steps", {}).get("count"),
                "error": None,
                "href": f"{quote(slug)}/{PAGE_FILE}",
            }
        )
    index = render_index_page(index_rows)
    write_bytes_atomically(audit_dir / INDEX_FILE, index.encode("utf-8"))


def _summary_rows(audit_dir: Path) -> dict[str, Mapping[str, Any]]:
    """``summary.json``'s rows by slug (empty when it is missing or unreadable)."""
    try:
        summary = json.loads((audit_dir / SUMMARY_FILE).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return {}
    logs = summary.get("logs", []) if isinstance(summary, dict) else []
    return {str(row["slug"]): row for row in logs if isinstance(row, dict) and "slug" in row}


def render_index_page(rows: Sequence[Mapping[str, Any]]) -> str:
    """The index page's HTML text: one row per log (sorted by slug), linking its page.

    Each row has ``slug``, ``log``, ``verdict``, ``finding_types``, ``findings``, ``steps``,
    ``error`` and ``href`` (a relative link, or ``None`` for a log without a page).
    """
    ordered = sorted(rows, key=lambda row: str(row["slug"]))
    counts: dict[str, int] = {}
    for row in ordered:
        counts[str(row["verdict"])] = counts.get(str(row["verdict"]), 0) + 1
    tally = ", ".join(f"{count} {verdict}" for verdict, count in sorted(counts.items()))
    head = "".join(
        f"<th>{name}</th>" for name in ("log", "verdict", "findings", "types", "steps", "error")
    )
    body = []
    for row in ordered:
        name = _text(str(row["log"]))
        href = row.get("href")
        link = f'<a href="{_attr(str(href))}">{name}</a>' if href else name
        types = ", ".join(_type_badge(str(kind)) for kind in row.get("finding_types", []))
        steps = row.get("steps")
        error = row.get("error")
        body.append(
            f'<tr class="log" data-slug="{_attr(str(row["slug"]))}">'
            f"<td>{link}</td><td>{_verdict_badge(str(row['verdict']))}</td>"
            f"{_num(str(row.get('findings', 0)))}<td>{types or '&ndash;'}</td>"
            f"{_num('' if steps is None else str(steps))}"
            f"<td>{_text('' if error is None else str(error))}</td></tr>"
        )
    table = (
        f'<table id="logs">\n<thead><tr>{head}</tr></thead>\n<tbody>\n'
        + "\n".join(body)
        + "\n</tbody>\n</table>"
    )
    parts = [
        _head("ActFovea audit"),
        "<body>",
        "<h1>ActFovea audit</h1>",
        f"<p>{len(ordered)} log(s){': ' + _text(tally) if tally else ''}.</p>",
        table if ordered else '<p class="none">No logs.</p>',
        "</body>\n</html>\n",
    ]
    return "\n".join(parts)


# ============================================================================ formatting


def evidence_summary(evidence: Mapping[str, Any]) -> str:
    """A finding's evidence (or a note, or a problem) as one line: ``key: value; ...``."""
    return "; ".join(
        f"{key}: {_value_text(evidence[key])}"
        for key in sorted(evidence)
        if evidence[key] is not None
    )


def _value_text(value: Any) -> str:
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        return "nan" if not math.isfinite(value) else f"{value:.{EVIDENCE_SIGNIFICANT}g}"
    if isinstance(value, Mapping):
        return ", ".join(f"{key} {_value_text(value[key])}" for key in sorted(value))
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_value_text(item) for item in value) + "]"
    return str(value)


def _relative_seconds(ns: Any, first_ns: int | None) -> str:
    if ns is None or first_ns is None:
        return "\u2013"
    return _seconds(int(ns) - first_ns)


def _seconds(ns: int) -> str:
    return f"{ns / 1e9:.{SECONDS_DECIMALS}f}"


def _fixed(value: Any, decimals: int) -> str:
    if value is None:
        return "\u2013"
    return f"{float(value):.{decimals}f}"


def _yes_no(value: Any) -> str:
    if value is None:
        return "\u2013"
    return "yes" if bool(value) else "no"


def _svg(value: float) -> str:
    text = f"{value:.{SVG_DECIMALS}f}"
    return "0.0" if text == "-0.0" else text


def _finding_rgb(kind: str) -> RGB:
    return FINDING_RGB.get(kind, FINDING_DEFAULT_RGB)


def _rgb_hex(colour: RGB) -> str:
    red, green, blue = colour
    return f"#{red:02x}{green:02x}{blue:02x}"


def _type_badge(kind: str) -> str:
    colour = _rgb_hex(_finding_rgb(kind))
    return f'<span class="type" style="background:{colour}">{_text(kind)}</span>'


def _verdict_badge(verdict: str) -> str:
    css = "".join(c for c in verdict if c.isalnum() or c == "-")
    return f'<span class="verdict verdict-{css}">{_text(verdict)}</span>'


def _num(text: str) -> str:
    return f'<td class="num">{_text(text)}</td>'


def _text(value: str) -> str:
    return html.escape(value, quote=False)


def _attr(value: str) -> str:
    return html.escape(value, quote=True)
