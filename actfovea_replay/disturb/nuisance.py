"""Nuisances: harmless changes a real camera stream has, for testing detectors against them.

A nuisance is *not* a disturbance. It changes every frame (or a span of frames) the way a real
sensor or scene does, and a detector must not flag it:

* ``noise`` -- additive Gaussian sensor noise, ``sigma`` gray levels, drawn fresh for every frame
  from ``default_rng([seed, crc32(view), frame index])`` (:func:`noise_rng`);
* ``lighting`` -- a global lighting change: brightness and contrast ramp (raised cosine) from
  neutral at step ``start`` to ``brightness`` / ``contrast`` at step ``start + ramp`` and stay
  there: ``out = contrast_t * (in - 127.5) + 127.5 + brightness_t`` (:func:`adjust_lighting`);
* ``jpeg`` -- JPEG re-compression of every frame at ``quality`` (:func:`recompress_jpeg`).

Specs follow the ``--disturb`` grammar: ``noise:sigma=3,seed=7``, ``lighting:start=20,ramp=15,
brightness=-30,contrast=0.8``, ``jpeg:quality=30`` (:func:`parse_nuisance`); ``none`` is no
nuisance.

The pure functions take and return (H, W, 3) uint8 RGB frames and never modify their input.
:func:`rewrite_log` applies a nuisance to every camera frame of a recorded log and writes a ROS 2
MCAP with everything else unchanged, using the machinery of ``actfovea inject``.

Order with a disturbance: the nuisance belongs to the camera or the scene, so it comes *before*
the disturbance. When a log already holds a delay or freeze (``simulate --disturb``),
:func:`rewrite_log` reads the ground truth and gives each substituted frame the nuisance of the
frame it shows (:func:`source_index`): a frozen repeat shows the trigger frame's noise and lighting
identically, a delayed frame the noise and lighting of its source frame. The result equals applying
the nuisance first. (An overlay cannot be reordered after the fact: apply the nuisance to the clean
log and inject the overlay afterwards.)
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import re
import sys
import zlib
from bisect import bisect_left
from collections.abc import Sequence
from dataclasses import dataclass, fields
from enum import StrEnum
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
import numpy.typing as npt

from actfovea_replay.disturb.online import raised_cosine
from actfovea_replay.disturb.payload import REPEAT_TAG, vary_payload
from actfovea_replay.disturb.truth import GroundTruth
from actfovea_replay.errors import ConfigError

UInt8Array = npt.NDArray[np.uint8]

#: Mid-gray, the fixed point of a contrast change.
MID_GRAY = 127.5
NONE_SPEC = "none"


class NuisanceSpecError(ConfigError):
    """A nuisance spec that cannot be parsed or validated."""


class NuisanceKind(StrEnum):
    """The three nuisances."""

    NOISE = "noise"
    LIGHTING = "lighting"
    JPEG = "jpeg"


@dataclass(frozen=True, slots=True, kw_only=True)
class SensorNoise:
    """Additive Gaussian sensor noise of ``sigma`` gray levels, fresh per frame, from ``seed``."""

    kind: ClassVar[NuisanceKind] = NuisanceKind.NOISE
    sigma: float
    seed: int = 0

    def __post_init__(self) -> None:
        _require(math.isfinite(self.sigma) and self.sigma >= 0.0, "noise: sigma must be >= 0")
        _require(self.seed >= 0, "noise: seed must be >= 0")


@dataclass(frozen=True, slots=True, kw_only=True)
class LightingChange:
    """Brightness/contrast ramp from neutral at ``start`` to the targets at ``start + ramp``."""

    kind: ClassVar[NuisanceKind] = NuisanceKind.LIGHTING
    start: int
    ramp: int
    brightness: float = 0.0
    contrast: float = 1.0

    def __post_init__(self) -> None:
        _require(self.start >= 0, "lighting: start must be >= 0")
        _require(self.ramp >= 1, "lighting: ramp must be >= 1 step")
        _require(math.isfinite(self.brightness), "lighting: brightness must be finite")
        _require(
            math.isfinite(self.contrast) and self.contrast > 0.0, "lighting: contrast must be > 0"
        )


@dataclass(frozen=True, slots=True, kw_only=True)
class JpegRecompression:
    """Every frame decoded and re-encoded as JPEG at ``quality`` (1..100)."""

    kind: ClassVar[NuisanceKind] = NuisanceKind.JPEG
    quality: int

    def __post_init__(self) -> None:
        _require(1 <= self.quality <= 100, "jpeg: quality must be in 1..100")


Nuisance = SensorNoise | LightingChange | JpegRecompression

_TYPES: dict[str, type[SensorNoise] | type[LightingChange] | type[JpegRecompression]] = {
    NuisanceKind.NOISE.value: SensorNoise,
    NuisanceKind.LIGHTING.value: LightingChange,
    NuisanceKind.JPEG.value: JpegRecompression,
}


def _require(ok: bool, message: str) -> None:
    if not ok:
        raise NuisanceSpecError(message)


# -- specs ---------------------------------------------------------------------------------------


def parse_nuisance(spec: str) -> Nuisance | None:
    """``"noise:sigma=3,seed=1"`` -> :class:`SensorNoise`; ``"none"`` -> None.

    Raises :class:`NuisanceSpecError` for an unknown name, key or a bad value.
    """
    name, _, body = spec.strip().partition(":")
    name = name.strip().lower()
    if name == NONE_SPEC:
        _require(not body.strip(), "nuisance none takes no parameters")
        return None
    kind = _TYPES.get(name)
    if kind is None:
        known = ", ".join([*sorted(_TYPES), NONE_SPEC])
        raise NuisanceSpecError(f"unknown nuisance {name!r} (known: {known})")
    types = {f.name: f.type for f in fields(kind)}
    values: dict[str, Any] = {}
    for item in body.split(",") if body.strip() else []:
        key, sep, text = item.partition("=")
        key = key.strip().lower()
        _require(bool(sep) and key in types, f"{name}: bad item {item.strip()!r}")
        _require(key not in values, f"{name}: key {key!r} given twice")
        try:
            values[key] = int(text) if types[key] == "int" else float(text)
        except ValueError:
            raise NuisanceSpecError(f"{name}: key {key!r}: bad value {text.strip()!r}") from None
    try:
        return kind(**values)
    except TypeError as err:  # a required key is missing
        raise NuisanceSpecError(f"{name}: {err}") from None


def nuisance_spec(nuisance: Nuisance | None) -> str:
    """The canonical spec (all keys, sorted); parses back to an equal config."""
    if nuisance is None:
        return NONE_SPEC
    body = ",".join(
        f"{f.name}={getattr(nuisance, f.name)!r}"
        for f in sorted(fields(nuisance), key=lambda f: f.name)
    )
    return f"{nuisance.kind.value}:{body}"


def nuisance_parameters(nuisance: Nuisance) -> dict[str, object]:
    """Every key with its value, JSON-ready."""
    return {f.name: getattr(nuisance, f.name) for f in fields(nuisance)}


# -- pure frame functions --------------------------------------------------------------------------


def _check_frame(rgb: UInt8Array) -> None:
    if rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.dtype != np.uint8:
        msg = f"expected an (H, W, 3) uint8 frame, got {rgb.shape} {rgb.dtype}"
        raise ValueError(msg)


def noise_rng(seed: int, stream: str, index: int) -> np.random.Generator:
    """The generator of frame ``index`` of camera ``stream`` (a view name): fresh per frame."""
    return np.random.default_rng([seed, zlib.crc32(stream.encode()), index])


def add_sensor_noise(rgb: UInt8Array, sigma: float, rng: np.random.Generator) -> UInt8Array:
    """``round(rgb + N(0, sigma^2))`` per pixel and channel, clipped to 0..255."""
    _check_frame(rgb)
    if sigma == 0.0:
        return np.array(rgb, dtype=np.uint8, copy=True)
    noisy = rgb.astype(np.float64) + rng.normal(0.0, sigma, size=rgb.shape)
    return np.clip(np.rint(noisy), 0, 255).astype(np.uint8)


def lighting_level(step: int, start: int, ramp: int) -> float:
    """0 before ``start``, rising (raised cosine) to 1 at ``start + ramp``, 1 after."""
    return raised_cosine((step - start) / ramp)


def adjust_lighting(rgb: UInt8Array, *, brightness: float, contrast: float) -> UInt8Array:
    """``round(contrast * (rgb - 127.5) + 127.5 + brightness)``, clipped to 0..255."""
    _check_frame(rgb)
    mixed = contrast * (rgb.astype(np.float64) - MID_GRAY) + MID_GRAY + brightness
    return np.clip(np.rint(mixed), 0, 255).astype(np.uint8)


def recompress_jpeg(rgb: UInt8Array, quality: int) -> UInt8Array:
    """``rgb`` after a JPEG encode/decode round trip at ``quality``."""
    import cv2

    _check_frame(rgb)
    ok, buffer = cv2.imencode(
        ".jpg", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_JPEG_QUALITY, quality]
    )
    decoded = cv2.imdecode(buffer, cv2.IMREAD_COLOR) if ok else None
    if decoded is None:  # pragma: no cover - OpenCV encodes and decodes any uint8 image
        msg = "OpenCV could not round-trip a JPEG frame"
        raise ValueError(msg)
    return np.asarray(cv2.cvtColor(decoded, cv2.COLOR_BGR2RGB), dtype=np.uint8)


def changes_frame(nuisance: Nuisance, step: int) -> bool:
    """True when ``nuisance`` changes a frame shown at ``step`` (lighting: from ``start`` on)."""
    if isinstance(nuisance, SensorNoise):
        return nuisance.sigma > 0.0
    if isinstance(nuisance, LightingChange):
        return step > nuisance.start
    return True


def apply_nuisance(
    rgb: UInt8Array, nuisance: Nuisance, *, stream: str, index: int, step: int
) -> UInt8Array:
    """Frame ``index`` of camera ``stream``, shown at control ``step``, with ``nuisance`` applied.

    A new array; ``rgb`` is not modified. Deterministic in all its arguments.
    """
    _check_frame(rgb)
    if isinstance(nuisance, SensorNoise):
        return add_sensor_noise(rgb, nuisance.sigma, noise_rng(nuisance.seed, stream, index))
    if isinstance(nuisance, LightingChange):
        level = lighting_level(step, nuisance.start, nuisance.ramp)
        return adjust_lighting(
            rgb,
            brightness=level * nuisance.brightness,
            contrast=1.0 + level * (nuisance.contrast - 1.0),
        )
    return recompress_jpeg(rgb, nuisance.quality)


# -- ground truth: which frame does a frame show? ----------------------------------------------


def source_index(truth: GroundTruth | None, streams: Sequence[str], index: int) -> int:
    """The frame whose content frame ``index`` shows, per the disturbance in ``truth``.

    ``streams`` are the names the truth may use for this camera (its image topic offline, its view
    name online). A freeze repeat shows the trigger (the frame before the first repeat); a delayed
    frame shows frame ``max(index - frames, 0)``; every other frame shows itself.
    """
    if truth is None or truth.type not in ("delay", "freeze"):
        return index
    changed: tuple[int, ...] = ()
    for name in streams:
        if name in truth.frames:
            changed = truth.frames[name]
            break
    if not changed or index not in changed:
        return index
    if truth.type == "freeze":
        return min(changed) - 1
    return max(index - int(truth.parameters.get("frames", 0)), 0)


def _repeat_number(data: bytes) -> int | None:
    """The freeze repeat number tagged into a payload by :func:`vary_payload`, if any."""
    at = data.find(REPEAT_TAG)
    if at < 0:
        return None
    match = re.match(rb"\d+", data[at + len(REPEAT_TAG) : at + len(REPEAT_TAG) + 12])
    return int(match.group()) if match else None


# -- the log rewriter ----------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class RewriteResult:
    """What :func:`rewrite_log` did."""

    frames: int  # image frames seen
    changed: int  # frames whose payload was rewritten
    truth: GroundTruth | None  # the input's ground truth, copied to the output


def read_truth(path: Path) -> GroundTruth | None:
    """The ground truth of a log: its ``<stem>.truth.json`` sidecar, else its metadata record."""
    from actfovea_replay.disturb.truth import GROUND_TRUTH_RECORD, truth_sidecar_path

    sidecar = truth_sidecar_path(path)
    if sidecar.is_file():
        return GroundTruth.from_json(sidecar.read_text(encoding="utf-8"))
    from actfovea_replay.ingest.readers import open_log

    reader = open_log(path)
    try:
        record = reader.metadata().get(GROUND_TRUTH_RECORD)
    finally:
        reader.close()
    return GroundTruth.from_record(record) if record else None


class _FrameRewriter:
    """Per image topic: counts frames, remembers their steps, rewrites their payloads."""

    def __init__(self, nuisance: Nuisance, truth: GroundTruth | None) -> None:
        self.nuisance = nuisance
        self.truth = truth
        self.steps: dict[str, list[int]] = {}
        self.frames = 0
        self.changed = 0

    def payload(self, channel: Any, data: bytes, log_ns: int, step: int) -> bytes:
        """The output payload of the next frame of ``channel`` (logged at ``step``)."""
        from actfovea_replay.disturb.payload import encode_rgb, estimate_jpeg_quality
        from actfovea_replay.disturb.rewrite import to_image
        from actfovea_replay.ingest.topics import view_name
        from actfovea_replay.model.messages import ImageEncoding

        topic = channel.info.topic
        steps = self.steps.setdefault(topic, [])
        index = len(steps)
        steps.append(step)
        self.frames += 1
        view = view_name(topic)
        source = source_index(self.truth, (topic, view), index)
        source_step = steps[source] if 0 <= source < len(steps) else step
        if not changes_frame(self.nuisance, source_step):
            return bytes(channel.output(data))
        try:
            message = channel.decode(data)
            image = to_image(channel, message, log_ns)
            rgb = image.rgb()
        except Exception:  # an unreadable frame is copied as is (a detector's problem)
            return bytes(channel.output(data))
        out = apply_nuisance(rgb, self.nuisance, stream=view, index=source, step=source_step)
        encoding = image.encoding
        quality: int | None = None
        if encoding is ImageEncoding.JPEG:
            quality = estimate_jpeg_quality(image.data)
        if isinstance(self.nuisance, JpegRecompression) and encoding is ImageEncoding.JPEG:
            out, quality = rgb, self.nuisance.quality  # encoding at the quality is the nuisance
        encoded = encode_rgb(out, encoding, jpeg_quality=quality)
        repeat = _repeat_number(image.data)
        if repeat is not None:  # a re-encoded freeze repeat keeps its distinct bytes
            encoded = vary_payload(encoded, encoding, repeat)
        replaced: dict[str, Any] = {"data": np.frombuffer(encoded, dtype=np.uint8).copy()}
        if not encoding.is_compressed:
            replaced["step"] = int(out.shape[1]) * encoding.channels
        self.changed += 1
        return bytes(channel.encode(dataclasses.replace(message, **replaced)))


def rewrite_log(
    input_path: Path,
    output_path: Path,
    nuisance: Nuisance | str,
    *,
    truth: GroundTruth | None = None,
    options: Any = None,
) -> RewriteResult:
    """Write ``output_path`` (ROS 2 MCAP): ``input_path`` with ``nuisance`` on every camera frame.

    Every other message is copied as ``actfovea inject`` copies it (byte for byte for CDR, ROS 1
    migrated to ROS 2), with the metadata records, the topic-map sidecar and the input's ground
    truth (``truth``, else the input's sidecar or record; written to the output's record and
    sidecar). Frames are re-encoded in their input format (JPEG at the input's estimated quality,
    or at the nuisance's for ``jpeg``). Delayed and frozen frames get their source frame's
    nuisance (:func:`source_index`). ``options`` is a :class:`LoadOptions`.
    """
    from rosbags.typesys import Stores, get_typestore

    from actfovea_replay.disturb.rewrite import (
        IMAGE_TYPES,
        McapOutput,
        action_times,
        check_request,
        copy_metadata,
        copy_topic_map,
        open_channels,
    )
    from actfovea_replay.disturb.truth import GROUND_TRUTH_RECORD, write_truth_sidecar
    from actfovea_replay.ingest.load import EpisodeSource

    config = parse_nuisance(nuisance) if isinstance(nuisance, str) else nuisance
    if config is None:
        msg = "rewrite_log needs a nuisance (got none)"
        raise NuisanceSpecError(msg)
    check_request(input_path, output_path, None)
    if truth is None:
        truth = read_truth(input_path)
    ros2 = get_typestore(Stores.ROS2_HUMBLE)
    rewriter = _FrameRewriter(config, truth)
    with EpisodeSource(input_path, options) as source:
        reader = source.reader
        channels = open_channels(source, input_path, ros2)
        images = {
            topic
            for topic, channel in channels.items()
            if channel.type_name in IMAGE_TYPES and channel.decodable
        }
        steps = action_times(source)
        output = McapOutput(output_path)
        try:
            for topic, channel in channels.items():
                output.add_channel(topic, channel.schema)
            for raw in reader.messages(list(channels)):
                channel = channels[raw.topic]
                if raw.topic in images:
                    step = bisect_left(steps, raw.log_ns)
                    data = rewriter.payload(channel, raw.data, raw.log_ns, step)
                else:
                    data = channel.output(raw.data)
                publish_ns = raw.log_ns if raw.publish_ns is None else raw.publish_ns
                output.write(raw.topic, data, log_ns=raw.log_ns, publish_ns=publish_ns)
            copy_metadata(source, output)
            if truth is not None:
                output.set_metadata(GROUND_TRUTH_RECORD, truth.to_record())
        except BaseException:
            output.abort()
            raise
        output.close()
        copy_topic_map(input_path, output_path, source.options)
    if truth is not None:
        write_truth_sidecar(output_path, truth)
    return RewriteResult(frames=rewriter.frames, changed=rewriter.changed, truth=truth)


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m actfovea_replay.disturb.nuisance LOG --nuisance SPEC -o OUT.mcap``."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0] if __doc__ else None)
    parser.add_argument("log", type=Path)
    parser.add_argument("--nuisance", required=True, help="noise|lighting|jpeg[:key=value,...]")
    parser.add_argument("-o", "--output", type=Path, required=True)
    args = parser.parse_args(argv)
    from actfovea_replay.errors import ActFoveaError

    try:
        result = rewrite_log(args.log, args.output, args.nuisance)
    except ActFoveaError as err:
        print(f"ERROR: {err}", file=sys.stderr)
        return int(err.exit_code)
    spec = nuisance_spec(parse_nuisance(args.nuisance))
    print(f"{args.output.name}: {spec} changed {result.changed} of {result.frames} frame(s)")
    return 0


__all__ = [
    "JpegRecompression",
    "LightingChange",
    "Nuisance",
    "NuisanceKind",
    "NuisanceSpecError",
    "RewriteResult",
    "SensorNoise",
    "add_sensor_noise",
    "adjust_lighting",
    "apply_nuisance",
    "changes_frame",
    "lighting_level",
    "noise_rng",
    "nuisance_parameters",
    "nuisance_spec",
    "parse_nuisance",
    "read_truth",
    "recompress_jpeg",
    "rewrite_log",
    "source_index",
]

if __name__ == "__main__":
    sys.exit(main())
