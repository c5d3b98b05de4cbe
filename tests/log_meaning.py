"""Compare two MCAP logs by meaning, for tests against committed logs made on another machine.

Byte identity is a same-machine property: BLAS kernels, SIMD paths and the rasteriser change
the last bits of a float from one CPU to the next, and a JPEG or zstd stream turns one changed
bit into different bytes. A regenerated sample is therefore compared with the committed one
field by field (docs/regression-testing.md, "Exact or within a tolerance"):

* exactly: the header, schemas, topics, message counts and order, log / publish times, every
  integer, string and bool field (header stamps, frame ids, names, encodings, sizes) and every
  metadata record but the renderer's;
* decoded pixels: per frame, a mean absolute difference of at most ``PIXEL_MEAN_LEVELS`` and at
  most ``PIXEL_OUTLIER_FRACTION`` of the values more than ``PIXEL_OUTLIER_LEVELS`` apart;
* floats: the solved or simulated quantities within ``SOLVED_TOLERANCES`` (an absolute bound in
  the quantity's unit, chosen from its scale), every other float (constants through a few
  operations) within ``CONSTANT_REL_TOLERANCE``; unit quaternions up to their sign.
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any, Final

import cv2
import numpy as np
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

PIXEL_MEAN_LEVELS: Final = 1.0
"""Largest mean absolute difference of a decoded frame [8-bit levels]. Seen here: 0.07 across
BLAS kernels and EGL / OSMesa, 0.36 with llvmpipe's 128-bit vectors (a CPU without AVX), where
the vision stub and the physics carry the rasteriser's sub-pixel differences along the episode.
Frames of one camera a control step apart differ by a median 2.2-8.3 levels in the samples."""
PIXEL_OUTLIER_LEVELS: Final = 8
"""A value this many levels or more from the committed one is an outlier (an edge pixel that a
sub-pixel shift of a rasterised edge moved to the other side)."""
PIXEL_OUTLIER_FRACTION: Final = 0.02
"""Largest share of outlier values in a frame (seen: 0.2 %, 0.7 % with 128-bit llvmpipe, on
object edges). With both pixel bounds, 85 % or more of the frames of a log one control step off
fail."""
CONSTANT_REL_TOLERANCE: Final = 1e-9
"""Floats computed from constants in a few operations (calibration, static transforms): a
last-bit difference is ~1e-16 relative; 1e-9 leaves room for a short chain of them."""
CONSTANT_ABS_TOLERANCE: Final = 1e-12
"""Floats near zero compared with the relative tolerance would need exact equality."""
SOLVED_TOLERANCES: Final[Mapping[tuple[str, str], float]] = {
    # 1e-3 of each quantity's scale. Joint angles [rad] and finger positions [m] come from an
    # iterative IK (scripted) or from the closed loop of renderer, vision stub and physics
    # (simulated), which carry a last-bit difference along the episode. Seen: 9e-8 scripted;
    # 5e-6 simulated across BLAS kernels and EGL / OSMesa, 8e-5 with 128-bit llvmpipe. 1e-3 rad
    # is 0.06 degrees, 1e-3 m a millimetre.
    ("sensor_msgs/msg/JointState", "position"): 1e-3,
    # Joint velocities [rad/s]: the positions' tolerance over the 25 ms joint-state period
    # (seen: 3e-4).
    ("sensor_msgs/msg/JointState", "velocity"): 1e-3 / 0.025,
    # The tcp pose: forward kinematics of those joints [m] (seen: 3e-5), a unit quaternion (up to
    # sign; seen: 4e-6).
    ("geometry_msgs/msg/PoseStamped", "pose.position"): 1e-3,
    ("geometry_msgs/msg/PoseStamped", "pose.orientation"): 1e-3,
    # Actions and chunks are normalised to [-1, 1] (seen: 4e-7; 1.4e-4 with 128-bit llvmpipe,
    # 7 um of the 5 cm position scale).
    ("std_msgs/msg/Float32MultiArray", "data"): 1e-3,
    ("trajectory_msgs/msg/JointTrajectory", "points.positions"): 1e-3,
}
EIGHT_BIT_ENCODINGS: Final = frozenset({"rgb8", "bgr8", "rgba8", "bgra8", "mono8"})
"""Raw images compared with the pixel tolerance; others (depth, floats) value for value."""
MACHINE_METADATA: Final = frozenset({"actfovea.renderer"})
"""Metadata records that describe the machine that wrote the log, not the log's content."""
MAX_LISTED: Final = 10


def _messages(path: Path) -> Iterator[tuple[str, str, int, int, Any]]:
    with path.open("rb") as stream:
        reader = make_reader(stream, decoder_factories=[DecoderFactory()])
        for schema, channel, message, ros in reader.iter_decoded_messages(log_time_order=True):
            name = schema.name if schema is not None else ""
            yield channel.topic, name, message.log_time, message.publish_time, ros


def _summary(path: Path) -> dict[str, object]:
    with path.open("rb") as stream:
        reader = make_reader(stream)
        summary = reader.get_summary()
        assert summary is not None, f"{path.name}: no summary section"
        header = reader.get_header()
        channels = {
            channel.topic: (
                summary.schemas[channel.schema_id].name,
                summary.schemas[channel.schema_id].data,
                channel.message_encoding,
                dict(channel.metadata),
            )
            for channel in summary.channels.values()
        }
        metadata = {
            record.name: dict(record.metadata)
            for record in reader.iter_metadata()
            if record.name not in MACHINE_METADATA
        }
        attachments = {item.name: item.data for item in reader.iter_attachments()}
    return {
        "header": (header.profile, header.library),
        "channels": channels,
        "metadata": metadata,
        "attachments": attachments,
    }


def _float_tolerance(schema: str, path: str) -> float | None:
    """The absolute tolerance of a solved quantity, None for a constant."""
    for (kind, prefix), tolerance in SOLVED_TOLERANCES.items():
        if kind == schema and (path == prefix or path.startswith(f"{prefix}.")):
            return tolerance
    return None


def _floats_close(actual: np.ndarray, golden: np.ndarray, tolerance: float | None) -> bool:
    if tolerance is None:
        bound = np.maximum(
            CONSTANT_ABS_TOLERANCE,
            CONSTANT_REL_TOLERANCE * np.maximum(np.abs(actual), np.abs(golden)),
        )
    else:
        bound = np.full(actual.shape, tolerance)
    same = (actual == golden) | (np.isnan(actual) & np.isnan(golden))
    with np.errstate(invalid="ignore"):
        return bool(np.all(same | (np.abs(actual - golden) <= bound)))


def _pixels(message: Any, type_name: str) -> np.ndarray:
    if type_name == "CompressedImage":
        encoded = np.frombuffer(bytes(message.data), dtype=np.uint8)
        decoded = cv2.imdecode(encoded, cv2.IMREAD_UNCHANGED)
        assert decoded is not None, f"an undecodable {message.format} frame"
        return np.asarray(decoded)
    return np.frombuffer(bytes(message.data), dtype=np.uint8)


def pixel_difference(actual: np.ndarray, golden: np.ndarray) -> str | None:
    """Why two decoded frames differ beyond the pixel tolerance, or None."""
    if actual.shape != golden.shape:
        return f"frame shape {actual.shape} != golden {golden.shape}"
    difference = np.abs(actual.astype(np.int16) - golden.astype(np.int16))
    mean = float(difference.mean()) if difference.size else 0.0
    outliers = float((difference >= PIXEL_OUTLIER_LEVELS).mean()) if difference.size else 0.0
    if mean > PIXEL_MEAN_LEVELS or outliers > PIXEL_OUTLIER_FRACTION:
        return (
            f"pixels: mean difference {mean:.3f} levels (at most {PIXEL_MEAN_LEVELS}), "
            f"{outliers:.2%} over {PIXEL_OUTLIER_LEVELS} levels (at most "
            f"{PIXEL_OUTLIER_FRACTION:.0%})"
        )
    return None


def _is_quaternion(value: Any) -> bool:
    return type(value).__name__ == "Quaternion" and hasattr(value, "w")


def field_differences(actual: Any, golden: Any, schema: str, path: str) -> list[str]:
    """Differences of two decoded ROS messages (SimpleNamespaces with __slots__)."""
    type_name = type(golden).__name__
    if type(actual).__name__ != type_name:
        return [f"{path}: type {type(actual).__name__} != golden {type_name}"]
    if type_name == "CompressedImage" or (
        type_name == "Image" and getattr(golden, "encoding", "") in EIGHT_BIT_ENCODINGS
    ):
        out = _fields(actual, golden, schema, path, skip=("data",))
        reason = pixel_difference(_pixels(actual, type_name), _pixels(golden, type_name))
        return out + ([f"{path}.data: {reason}"] if reason else [])
    if _is_quaternion(golden):
        a = np.array([actual.x, actual.y, actual.z, actual.w], dtype=np.float64)
        g = np.array([golden.x, golden.y, golden.z, golden.w], dtype=np.float64)
        tolerance = _float_tolerance(schema, path)
        if _floats_close(a, g, tolerance) or _floats_close(-a, g, tolerance):
            return []
        return [f"{path}: {a.tolist()} != golden {g.tolist()} (up to sign)"]
    if hasattr(golden, "__slots__"):
        return _fields(actual, golden, schema, path)
    if isinstance(golden, float) or (
        isinstance(golden, list | tuple) and golden and isinstance(golden[0], float)
    ):
        a, g = np.asarray(actual, dtype=np.float64), np.asarray(golden, dtype=np.float64)
        if a.shape != g.shape:
            return [f"{path}: shape {a.shape} != golden {g.shape}"]
        if _floats_close(a, g, _float_tolerance(schema, path)):
            return []
        worst = int(np.nanargmax(np.abs(a - g).ravel())) if a.size else 0
        return [f"{path}: {float(a.ravel()[worst])!r} != golden {float(g.ravel()[worst])!r}"]
    if isinstance(golden, list | tuple) and golden and hasattr(golden[0], "__slots__"):
        if len(actual) != len(golden):
            return [f"{path}: {len(actual)} items != golden {len(golden)}"]
        out: list[str] = []
        for a, g in zip(actual, golden, strict=True):
            out.extend(field_differences(a, g, schema, path))
        return out
    if actual != golden:
        return [f"{path}: {str(actual)[:60]!r} != golden {str(golden)[:60]!r}"]
    return []


def _fields(
    actual: Any, golden: Any, schema: str, path: str, skip: tuple[str, ...] = ()
) -> list[str]:
    out: list[str] = []
    for field in golden.__slots__:
        if field in skip:
            continue
        child = f"{path}.{field}" if path else field
        out.extend(field_differences(getattr(actual, field), getattr(golden, field), schema, child))
    return out


def log_differences(actual: Path, golden: Path) -> list[str]:
    """Every difference in meaning of ``actual`` from ``golden`` (at most MAX_LISTED listed)."""
    out: list[str] = []
    summary_a, summary_g = _summary(actual), _summary(golden)
    for key, golden_value in summary_g.items():
        value = summary_a[key]
        if isinstance(value, dict) and isinstance(golden_value, dict):
            for name in sorted(set(value) | set(golden_value)):
                if value.get(name) != golden_value.get(name):
                    out.append(
                        f"{key} {name}: {str(value.get(name))[:120]} "
                        f"!= golden {str(golden_value.get(name))[:120]}"
                    )
        elif value != golden_value:
            out.append(f"{key}: {value} != golden {golden_value}")
    counts: dict[str, int] = {}
    index = -1
    for index, (a, g) in enumerate(_zip_longest(_messages(actual), _messages(golden))):
        if a is None or g is None:
            out.append(f"message {index}: {'missing' if a is None else 'extra'}")
            break
        topic, schema, log_ns, _, ros = g
        if a[:4] != g[:4]:
            out.append(f"message {index}: (topic, schema, log, publish) {a[:4]} != golden {g[:4]}")
            break
        counts[topic] = counts.get(topic, 0) + 1
        where = f"{topic}#{counts[topic] - 1} at {log_ns}"
        out.extend(f"{where}: {d}" for d in field_differences(a[4], ros, schema, ""))
        if len(out) > MAX_LISTED:
            break
    if index < 0:
        out.append("no messages")
    return out[:MAX_LISTED]


def _zip_longest(
    first: Iterator[tuple[str, str, int, int, Any]],
    second: Iterator[tuple[str, str, int, int, Any]],
) -> Iterator[tuple[Any, Any]]:
    sentinel = object()
    while True:
        a, b = next(first, sentinel), next(second, sentinel)
        if a is sentinel and b is sentinel:
            return
        yield (None if a is sentinel else a), (None if b is sentinel else b)


def assert_same_meaning(actual: Path, golden: Path) -> None:
    """Fail with the first differences when ``actual`` does not mean what ``golden`` means."""
    differences = log_differences(actual, golden)
    assert not differences, f"{actual.name} differs from {golden.name}:\n" + "\n".join(differences)
