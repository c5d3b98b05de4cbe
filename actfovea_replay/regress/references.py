"""Reference detectors scored beside ActFovea: what a log's stamps or pixels alone reveal.

Each works on :class:`StepFrames`, the camera frames as the control steps saw them (at step k,
each camera's newest frame; every distinct frame decoded once), and returns findings
(:class:`~actfovea_replay.regress.metrics.Span`) as maximal runs of flagged steps
(:func:`flag_runs`). None of them has a per-step score, so none has an AUROC.

1. **Header-stamp age** (:func:`stamp_age_findings`), as ROS time-sync diagnostics do:
   ``diagnostic_updater``'s ``TimeStampStatus`` reports "Timestamps too far in past seen" when
   ``now - header.stamp`` exceeds ``max_acceptable`` (5 s by default, a threshold for slow
   topics). Here "now" is the control step's time ``t_ns`` and the threshold
   :data:`STAMP_AGE_THRESHOLD_MS` is 100 ms, two control periods at 20 Hz (the value of the
   paper's Timestamp-Only Hold, ``BaselineConfig.max_frame_age_ms``). A step is flagged when any
   camera's newest frame is older than that. A run is labelled ``freeze`` when some flagged
   camera's header stamp does not advance over the whole run (no new frame: the age grows by a
   control period every step), else ``delay`` (the stamps advance but stay old: a constant lag).
2. **Frame-difference freeze** (:func:`freezedetect_findings`), as ffmpeg's ``freezedetect``
   filter does (``libavfilter/vf_freezedetect.c``): the mean absolute difference of all samples
   of a frame against the *reference frame* (the first frame of a candidate freeze), normalised by
   ``1 << bitdepth`` = 256, is compared with the noise tolerance ``n``; the reference moves to every
   frame that differs by more than ``n``; a freeze is reported once a frame at least ``d`` after
   the reference (frozen or the one that ends it) is seen, and spans the reference frame to the
   last frame within tolerance. The video is the per-step observation stream of each camera (what
   the policy saw, one frame per control step, presentation time = the step's ``t_ns``), on the
   decoded RGB (ffmpeg's ``rgb24``). Run with ffmpeg's defaults (:data:`FREEZEDETECT_NOISE`
   = -60 dB = 0.001, :data:`FREEZEDETECT_DURATION_S` = 2 s) and tuned
   (:data:`FREEZEDETECT_TUNED_NOISE`, :data:`FREEZEDETECT_TUNED_DURATION_S`). Findings are of
   type ``freeze``.
3. **Timestamp-only hold** (:func:`timestamp_hold_findings`), the paper's baseline ("suspends
   execution using frame-age and repeated-image evidence", section Training-Free Runtime
   Comparisons): :func:`actfovea_replay.safeguard.baselines.timestamp_hold` evaluated at every
   step exactly as the ``timestamp-hold`` controller of ``actfovea_replay/sim/controllers.py``
   calls it (stamps = header stamp, else log time; ``repeated`` = the camera's frame at this step
   equals its frame at the previous step). "Equals" compares decoded pixels, as the baseline's
   docstring says ("repeats the previous frame's pixels exactly"); the controller compares payload
   bytes, which is the same online (frames encoded once) but would miss the re-encoded repeats an
   offline freeze writes. A run of held steps is labelled ``freeze`` when at least half of its
   steps hold on a repeated image, else ``delay`` (held by frame age only). The alternative,
   "freeze unless the hold releases", is not used: a continuous delay keeps the rule active to the
   end of the episode (the paper: "continuous visual delay keeps its timestamp rule active"), so it
   would call every continuous delay a freeze.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Final

import numpy as np
from numpy.typing import NDArray

from actfovea_replay.regress.metrics import BoolArray, IntArray, Span
from actfovea_replay.safeguard.baselines import timestamp_hold
from actfovea_replay.settings.safeguard import BaselineConfig

if TYPE_CHECKING:
    from actfovea_replay.ingest.load import LoadOptions

UInt8Array = NDArray[np.uint8]

STAMP_AGE: Final = "stamp-age"
"""Name of the header-stamp age detector."""
FREEZEDETECT_DEFAULT: Final = "freezedetect-default"
"""Name of ffmpeg's freezedetect with its default noise and duration."""
FREEZEDETECT_TUNED: Final = "freezedetect-tuned"
"""Name of ffmpeg's freezedetect with the tuned noise and duration."""
TIMESTAMP_HOLD: Final = "timestamp-hold"
"""Name of the paper's Timestamp-Only Hold as a detector."""
REFERENCE_DETECTORS: Final[tuple[str, ...]] = (
    STAMP_AGE,
    FREEZEDETECT_DEFAULT,
    FREEZEDETECT_TUNED,
    TIMESTAMP_HOLD,
)
"""Every reference detector, in table order."""

STAMP_AGE_THRESHOLD_MS: Final = 100.0
"""A frame older than this (control time minus header stamp) flags the step [ms]: two control
periods at 20 Hz; ROS ``diagnostic_updater`` ``TimeStampStatusParam.max_acceptable`` plays this
role (default 5 s)."""
FREEZEDETECT_NOISE: Final = 0.001
"""ffmpeg freezedetect's default noise tolerance ``n`` (-60 dB = 10^(-60/20))."""
FREEZEDETECT_DURATION_S: Final = 2.0
"""ffmpeg freezedetect's default minimum freeze duration ``d`` [s]."""
FREEZEDETECT_TUNED_NOISE: Final = 0.001
"""Tuned noise tolerance (-60 dB, ffmpeg's default again): see
:data:`FREEZEDETECT_TUNED_DURATION_S`."""
FREEZEDETECT_TUNED_DURATION_S: Final = 0.75
"""Tuned minimum duration [s] (15 steps at 20 Hz). Chosen with the noise tolerance by
:func:`actfovea_replay.regress.corpus_metrics.tune_freezedetect` over its grid (noise 0.000125 to
0.016 in 6 dB steps x duration 0.1 to 2 s, 64 points) on the 60 logs of the ``tune`` split of
``bench/corpus.py`` (12 per disturbance type, 12 clean; a calibration split, disjoint in seeds
from ``test`` and from the sample logs). Best episode-level freeze F1 there: 0.75 (TPR 12/12,
FPR 3/12 clean logs, precision 0.6), against 0.56 for ffmpeg's defaults (TPR 7/12: a 2 s freeze
outlasts many short episodes, FPR 1/12). Clean episodes hold still for whole seconds (a pause,
fingers closing), which bounds how short ``d`` can get."""
SAMPLE_RANGE: Final = 256.0
"""ffmpeg's normaliser of the mean absolute difference, ``1 << bitdepth`` for 8-bit samples."""
HOLD_FREEZE_REPEAT_SHARE: Final = 0.5
"""A run of Timestamp-Only Hold steps is a freeze when at least this share of its steps hold on a
repeated image (else a delay: held by frame age)."""
REFERENCE_CONFIDENCE: Final = 1.0
"""Confidence of every reference finding (the detectors are binary)."""
NS_PER_S: Final = 1_000_000_000
"""Nanoseconds per second."""
NS_PER_MS: Final = 1_000_000
"""Nanoseconds per millisecond."""


@dataclass(frozen=True, slots=True, kw_only=True, eq=False)
class CameraSteps:
    """One camera as the steps saw it.

    ``frame_of_step`` is (steps,) int64: the index of the camera's newest frame at each step, -1
    before its first one. Frames are numbered in order of first appearance, so a new frame at step
    k is frame ``frame_of_step[k - 1] + 1``. ``header_ns`` and ``log_ns`` are (frames,) int64 (the
    header stamp is the log time where a message has none); ``pixels`` holds each frame once,
    (H, W, 3) uint8 RGB, ``None`` where it could not be decoded.
    """

    view: str
    frame_of_step: IntArray
    header_ns: IntArray
    log_ns: IntArray
    pixels: tuple[UInt8Array | None, ...]

    def stamp_at_steps(self) -> IntArray:
        """(steps,) int64: the newest frame's header stamp at each step (0 before the first)."""
        index = self.frame_of_step
        if self.header_ns.size == 0:
            return np.zeros(index.shape, dtype=np.int64)
        return np.where(index >= 0, self.header_ns[np.maximum(index, 0)], 0).astype(np.int64)


@dataclass(frozen=True, slots=True, kw_only=True, eq=False)
class StepFrames:
    """Every camera of a log as its steps saw it; ``t_ns`` is (steps,) int64 control time."""

    t_ns: IntArray
    cameras: tuple[CameraSteps, ...]

    @property
    def steps(self) -> int:
        """The log's step count."""
        return int(self.t_ns.shape[0])


# -- shared -------------------------------------------------------------------------------------


def flag_runs(flags: BoolArray) -> list[tuple[int, int]]:
    """The maximal runs of True in ``flags`` ((steps,) bool), as inclusive (first, last)."""
    padded = np.concatenate([[0], np.asarray(flags, dtype=np.int8), [0]])
    edges = np.diff(padded)
    starts = np.flatnonzero(edges == 1)
    ends = np.flatnonzero(edges == -1) - 1
    return [(int(a), int(b)) for a, b in zip(starts, ends, strict=True)]


def _spans(
    flags: BoolArray, per_camera: Mapping[str, BoolArray], label: Callable[[int, int], str]
) -> tuple[Span, ...]:
    """Findings from the runs of ``flags``; ``label(first, last)`` gives each run's type."""
    spans = []
    for first, last in flag_runs(flags):
        cameras = tuple(
            sorted(view for view, mask in per_camera.items() if mask[first : last + 1].any())
        )
        spans.append(
            Span(
                type=label(first, last),
                start_step=first,
                end_step=last,
                confidence=REFERENCE_CONFIDENCE,
                cameras=cameras,
            )
        )
    return tuple(spans)


# -- 1. header-stamp age -----------------------------------------------------------------------


def stamp_ages_ms(camera: CameraSteps, t_ns: IntArray) -> NDArray[np.float64]:
    """(steps,) float64: control time minus the newest frame's header stamp [ms]; NaN before
    the camera's first frame. The difference is taken in int64 ns (exact), then converted."""
    age_ns = np.asarray(t_ns, dtype=np.int64) - camera.stamp_at_steps()
    ages = age_ns.astype(np.float64) / NS_PER_MS
    return np.where(camera.frame_of_step >= 0, ages, np.nan)


def stamp_age_findings(
    frames: StepFrames, *, threshold_ms: float = STAMP_AGE_THRESHOLD_MS
) -> tuple[Span, ...]:
    """Runs of steps where some camera's newest frame is older than ``threshold_ms``."""
    per_camera: dict[str, BoolArray] = {}
    stamps: dict[str, IntArray] = {}
    for camera in frames.cameras:
        ages = stamp_ages_ms(camera, frames.t_ns)
        per_camera[camera.view] = np.nan_to_num(ages, nan=-np.inf) > threshold_ms
        stamps[camera.view] = camera.stamp_at_steps()
    flags = _any(per_camera, frames.steps)

    def label(first: int, last: int) -> str:
        if last > first:
            for view, mask in per_camera.items():
                run = stamps[view][first : last + 1]
                if mask[first : last + 1].any() and bool(np.all(run == run[0])):
                    return "freeze"
        return "delay"

    return _spans(flags, per_camera, label)


def _any(per_camera: Mapping[str, BoolArray], steps: int) -> BoolArray:
    flags = np.zeros(steps, dtype=np.bool_)
    for mask in per_camera.values():
        flags |= mask
    return flags


# -- 2. ffmpeg freezedetect --------------------------------------------------------------------


def mafd(reference: UInt8Array | None, frame: UInt8Array | None) -> float:
    """ffmpeg's mean absolute frame difference: sum |a - b| / samples / 256; inf when either
    frame is missing or their shapes differ (never frozen)."""
    if reference is None or frame is None or reference.shape != frame.shape:
        return float("inf")
    if reference.size == 0:
        return 0.0
    difference = np.abs(reference.astype(np.int16) - frame.astype(np.int16))
    return float(difference.mean()) / SAMPLE_RANGE


def freeze_segments(camera: CameraSteps, *, noise: float) -> list[tuple[int, int, int]]:
    """ffmpeg's reference-frame segmentation of a camera's per-step stream at tolerance ``noise``.

    Each segment is (reference step, last step within ``noise`` of it, last step examined while
    it was the reference: the step that ended it, or the log's last step). Steps before the
    camera's first frame are not part of the stream. Segments are in step order.
    """
    index = camera.frame_of_step
    valid = np.flatnonzero(index >= 0)
    if valid.size == 0:
        return []
    segments: list[tuple[int, int, int]] = []
    reference = int(valid[0])
    last_frozen = reference
    for k in range(reference + 1, int(index.shape[0])):
        same_frame = index[k] == index[reference]
        frozen = same_frame or (
            mafd(camera.pixels[int(index[reference])], camera.pixels[int(index[k])]) <= noise
        )
        if frozen:
            last_frozen = k
            continue
        segments.append((reference, last_frozen, k))
        reference = last_frozen = k
    segments.append((reference, last_frozen, int(index.shape[0]) - 1))
    return segments


def freezedetect_steps(
    camera: CameraSteps, t_ns: IntArray, *, noise: float, duration_s: float
) -> BoolArray:
    """(steps,) bool: the steps ffmpeg's freezedetect reports frozen for this camera.

    A segment is reported when its last examined step is at least ``duration_s`` after the
    reference (``duration >= d``, as ffmpeg); it covers the reference step to its last step
    within tolerance.
    """
    return freeze_mask(freeze_segments(camera, noise=noise), t_ns, duration_s=duration_s)


def freeze_mask(
    segments: Sequence[tuple[int, int, int]], t_ns: IntArray, *, duration_s: float
) -> BoolArray:
    """(steps,) bool: the steps of the ``segments`` that last at least ``duration_s``."""
    mask = np.zeros(int(t_ns.shape[0]), dtype=np.bool_)
    limit_ns = round(duration_s * NS_PER_S)
    for reference, last_frozen, examined in segments:
        if int(t_ns[examined]) - int(t_ns[reference]) >= limit_ns:
            mask[reference : last_frozen + 1] = True
    return mask


def freezedetect_findings(
    frames: StepFrames,
    *,
    noise: float = FREEZEDETECT_NOISE,
    duration_s: float = FREEZEDETECT_DURATION_S,
) -> tuple[Span, ...]:
    """Freeze findings: runs of steps where some camera is frozen per ffmpeg's freezedetect."""
    per_camera = {
        camera.view: freezedetect_steps(camera, frames.t_ns, noise=noise, duration_s=duration_s)
        for camera in frames.cameras
    }
    return _spans(_any(per_camera, frames.steps), per_camera, lambda _a, _b: "freeze")


# -- 3. timestamp-only hold --------------------------------------------------------------------


def repeated_steps(camera: CameraSteps) -> BoolArray:
    """(steps,) bool: the camera's frame at step k equals (pixels) its frame at step k - 1.

    The same frame seen again (no new message) repeats; a new frame repeats when its decoded
    pixels equal the previous frame's exactly. False at step 0 and before the first frame.
    """
    index = camera.frame_of_step
    steps = int(index.shape[0])
    equal_previous = np.zeros(len(camera.pixels), dtype=np.bool_)
    for f in range(1, len(camera.pixels)):
        a, b = camera.pixels[f - 1], camera.pixels[f]
        equal_previous[f] = a is not None and b is not None and np.array_equal(a, b)
    repeated = np.zeros(steps, dtype=np.bool_)
    if steps > 1:
        now, before = index[1:], index[:-1]
        both = (now >= 0) & (before >= 0)
        repeated[1:] = both & ((now == before) | equal_previous[np.maximum(now, 0)])
    return repeated


def timestamp_hold_findings(frames: StepFrames, config: BaselineConfig) -> tuple[Span, ...]:
    """Runs of steps the paper's Timestamp-Only Hold holds at (module doc for the labels)."""
    stamps = {camera.view: camera.stamp_at_steps() for camera in frames.cameras}
    present = {camera.view: camera.frame_of_step >= 0 for camera in frames.cameras}
    repeated = {camera.view: repeated_steps(camera) for camera in frames.cameras}
    held = np.zeros(frames.steps, dtype=np.bool_)
    for k in range(frames.steps):
        held[k] = timestamp_hold(
            t_ns=int(frames.t_ns[k]),
            image_stamps_ns={v: int(s[k]) for v, s in stamps.items() if present[v][k]},
            repeated={v: bool(r[k]) for v, r in repeated.items() if present[v][k]},
            config=config,
        )
    on_repeat = _any(repeated, frames.steps) & config.hold_on_repeated_image
    limit_ns = config.max_frame_age_ms * NS_PER_MS
    per_camera = {
        view: held
        & present[view]
        & ((frames.t_ns - stamps[view] > limit_ns) | (repeated[view] & on_repeat))
        for view in stamps
    }

    def label(first: int, last: int) -> str:
        repeats = int(on_repeat[first : last + 1].sum())
        return "freeze" if repeats >= HOLD_FREEZE_REPEAT_SHARE * (last - first + 1) else "delay"

    return _spans(held, per_camera, label)


# -- all of them --------------------------------------------------------------------------------


def reference_findings(frames: StepFrames, config: BaselineConfig) -> dict[str, tuple[Span, ...]]:
    """Every reference detector's findings on ``frames``, by name (:data:`REFERENCE_DETECTORS`)."""
    return {
        STAMP_AGE: stamp_age_findings(frames),
        FREEZEDETECT_DEFAULT: freezedetect_findings(frames),
        FREEZEDETECT_TUNED: freezedetect_findings(
            frames, noise=FREEZEDETECT_TUNED_NOISE, duration_s=FREEZEDETECT_TUNED_DURATION_S
        ),
        TIMESTAMP_HOLD: timestamp_hold_findings(frames, config),
    }


def reference_parameters(config: BaselineConfig) -> dict[str, dict[str, Any]]:
    """The parameters each reference detector ran with (for the metrics report)."""
    return {
        STAMP_AGE: {"threshold_ms": STAMP_AGE_THRESHOLD_MS},
        FREEZEDETECT_DEFAULT: {"noise": FREEZEDETECT_NOISE, "duration_s": FREEZEDETECT_DURATION_S},
        FREEZEDETECT_TUNED: {
            "noise": FREEZEDETECT_TUNED_NOISE,
            "duration_s": FREEZEDETECT_TUNED_DURATION_S,
            "tuned_on": "bench/corpus.py split 'tune' (60 logs)",
        },
        TIMESTAMP_HOLD: {
            "max_frame_age_ms": config.max_frame_age_ms,
            "hold_on_repeated_image": config.hold_on_repeated_image,
        },
    }


# -- adapter: read a log -------------------------------------------------------------------------


def read_step_frames(path: Path, options: LoadOptions) -> StepFrames:
    """The cameras of the log at ``path`` as its steps saw them, each frame decoded once.

    ``options`` is the :class:`~actfovea_replay.ingest.load.LoadOptions` the log is opened with
    (the audit's, so the steps are the audit's steps). An undecodable frame is kept as ``None``.
    """
    from actfovea_replay.ingest.load import EpisodeSource, no_steps_error
    from actfovea_replay.model.messages import ImageDecodeError, ImageMessage

    with EpisodeSource(path, options) as source:
        views = tuple(source.views)
        t_ns: list[int] = []
        index: dict[str, list[int]] = {v: [] for v in views}
        header: dict[str, list[int]] = {v: [] for v in views}
        logged: dict[str, list[int]] = {v: [] for v in views}
        pixels: dict[str, list[UInt8Array | None]] = {v: [] for v in views}
        latest: dict[str, ImageMessage | None] = dict.fromkeys(views)
        for step in source.steps(keep_images=True):
            t_ns.append(int(step.t_ns))
            for view in views:
                image = step.images.get(view)
                if image is None:
                    index[view].append(-1)
                    continue
                if image is not latest[view]:
                    latest[view] = image
                    try:
                        rgb: UInt8Array | None = np.ascontiguousarray(image.rgb())
                    except ImageDecodeError:
                        rgb = None
                    pixels[view].append(rgb)
                    stamps = image.stamps
                    header[view].append(int(stamps.header_ns or stamps.log_ns))
                    logged[view].append(int(stamps.log_ns))
                index[view].append(len(pixels[view]) - 1)
        if not t_ns:
            raise no_steps_error(source)
    return StepFrames(
        t_ns=np.asarray(t_ns, dtype=np.int64),
        cameras=tuple(
            CameraSteps(
                view=view,
                frame_of_step=np.asarray(index[view], dtype=np.int64),
                header_ns=np.asarray(header[view], dtype=np.int64),
                log_ns=np.asarray(logged[view], dtype=np.int64),
                pixels=tuple(pixels[view]),
            )
            for view in views
        ),
    )


__all__ = [
    "FREEZEDETECT_DEFAULT",
    "FREEZEDETECT_TUNED",
    "REFERENCE_DETECTORS",
    "STAMP_AGE",
    "TIMESTAMP_HOLD",
    "CameraSteps",
    "StepFrames",
    "flag_runs",
    "freeze_mask",
    "freeze_segments",
    "freezedetect_findings",
    "freezedetect_steps",
    "mafd",
    "read_step_frames",
    "reference_findings",
    "reference_parameters",
    "repeated_steps",
    "stamp_age_findings",
    "stamp_ages_ms",
    "timestamp_hold_findings",
]
