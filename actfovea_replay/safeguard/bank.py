"""The candidate bank (paper Sec. "Consistency-Guided Recovery"; Eq. 5): pure image operators.

Every candidate is a full observation (one RGB image per camera) that rejoins the same
policy-verifier path. Raw and foveated (Eq. 3, :func:`actfovea_replay.monitor.foveation.foveate`)
candidates are always built; this module adds the two disturbance-specific ones:

* :func:`stabilize` — finite visual delay: the image translated toward the kinematic reference
  by the observed-to-predicted centre bias, with a gain rising with the estimated lag and
  falling with freshness, attenuated on a wrist camera;
* :func:`estimate_overlay` and :func:`deblend` — a confirmed localized overlay: the last clean
  reference aligned to the first overlaid frame by the median dense optical flow outside the
  box, the pattern Q-hat and blend alpha-hat estimated from the pair, and the clean region
  reconstructed as clip((P - alpha Q) / (1 - alpha), 0, 255) (Eq. 5), feathered at its
  boundary, with a quality (clipping ratio, boundary continuity) for the admission gate
  (:func:`admit_repair`).

Nothing here reads files, keeps state or knows about policies.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from enum import StrEnum

import cv2
import numpy as np
from numpy.typing import NDArray

from actfovea_replay.monitor.results import Box
from actfovea_replay.settings.safeguard import RecoveryConfig

UInt8Image = NDArray[np.uint8]
F32 = NDArray[np.float32]


class CandidateKind(StrEnum):
    """The candidate observations of the bank, in their default priority order."""

    RAW = "raw"
    FOVEATED = "foveated"
    STABILIZED = "stabilized"
    DEBLENDED = "deblended"


def _check_image(image: UInt8Image) -> None:
    if image.ndim != 3 or image.shape[2] != 3 or image.dtype != np.uint8:
        msg = f"expected an (H, W, 3) uint8 image, got {image.dtype} {image.shape}"
        raise ValueError(msg)


def _clip_box(box: Box, height: int, width: int) -> Box:
    x0, y0, x1, y1 = box
    x0, x1 = max(0, min(x0, width)), max(0, min(x1, width))
    y0, y1 = max(0, min(y0, height)), max(0, min(y1, height))
    return (x0, y0, max(x0, x1), max(y0, y1))


def _translate(image: UInt8Image, dx: float, dy: float) -> UInt8Image:
    """``image`` moved by (dx, dy) px, borders replicated (no black bands for the policy)."""
    height, width = image.shape[:2]
    matrix = np.array([[1.0, 0.0, dx], [0.0, 1.0, dy]], dtype=np.float64)
    moved = cv2.warpAffine(
        image, matrix, (width, height), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE
    )
    return np.asarray(moved, dtype=np.uint8)


# -- temporally stabilized candidate -----------------------------------------------------------


def stabilization_gain(
    lag_frames: float, freshness: float, *, wrist: bool, config: RecoveryConfig
) -> float:
    """The gain of the stabilizing translation: min(max_gain, per_frame x lag) x (1 - freshness)
    (freshness in [0, 1]; NaN counts as stale), times the wrist factor on an arm camera."""
    if not math.isfinite(lag_frames) or lag_frames <= 0.0:
        return 0.0
    gain = min(config.stabilize_max_gain, config.stabilize_gain_per_frame * lag_frames)
    if config.stabilize_uses_freshness:
        fresh = 0.0 if not math.isfinite(freshness) else min(max(freshness, 0.0), 1.0)
        gain *= 1.0 - fresh
    if wrist:
        gain *= config.stabilize_wrist_factor
    return gain


@dataclass(frozen=True, slots=True, kw_only=True)
class Stabilization:
    """The translation applied to one camera's image (px) and the gain behind it."""

    dx: float
    dy: float
    gain: float


def stabilize(
    image: UInt8Image,
    *,
    predicted_px: tuple[float, float] | None,
    observed_px: tuple[float, float] | None,
    lag_frames: float,
    freshness: float,
    wrist: bool,
    config: RecoveryConfig,
) -> tuple[UInt8Image, Stabilization]:
    """The temporally stabilized image: translated by gain x (c_t - c-hat_t), the bias from the
    observed centre c-hat_t to the projected contact centre c_t, so the gripper appears where the
    robot's state puts it; the shift is capped at ``stabilize_max_shift`` x the shorter side.
    Without both centres (or at zero gain) the image is returned unchanged (a copy)."""
    _check_image(image)
    gain = stabilization_gain(lag_frames, freshness, wrist=wrist, config=config)
    if predicted_px is None or observed_px is None or gain == 0.0:
        return image.copy(), Stabilization(dx=0.0, dy=0.0, gain=0.0)
    bias = np.array(predicted_px, dtype=np.float64) - np.array(observed_px, dtype=np.float64)
    if not np.isfinite(bias).all():
        return image.copy(), Stabilization(dx=0.0, dy=0.0, gain=0.0)
    shift = gain * bias
    limit = config.stabilize_max_shift * float(min(image.shape[:2]))
    norm = float(np.linalg.norm(shift))
    if norm > limit > 0.0:
        shift *= limit / norm
    dx, dy = float(shift[0]), float(shift[1])
    return _translate(image, dx, dy), Stabilization(dx=dx, dy=dy, gain=gain)


# -- overlay repair (Eq. 5) --------------------------------------------------------------------


def _grey(image: UInt8Image) -> NDArray[np.uint8]:
    return np.asarray(cv2.cvtColor(np.ascontiguousarray(image), cv2.COLOR_RGB2GRAY), np.uint8)


def _outside(box: Box, height: int, width: int, margin: float) -> NDArray[np.bool_]:
    x0, y0, x1, y1 = box
    grow = round(margin * max(x1 - x0, y1 - y0))
    mask = np.ones((height, width), bool)
    mask[max(0, y0 - grow) : min(height, y1 + grow), max(0, x0 - grow) : min(width, x1 + grow)] = (
        False
    )
    return mask


def align_reference(
    reference: UInt8Image, current: UInt8Image, box: Box, config: RecoveryConfig
) -> UInt8Image:
    """``reference`` moved onto ``current`` by the median dense optical flow (Farneback, grey)
    over the pixels outside ``box`` (dilated by ``align_exclusion_margin``): the background
    alignment of Sec. "Consistency-Guided Recovery". A fixed camera's reference barely moves; an
    arm camera's follows the camera."""
    _check_image(reference)
    _check_image(current)
    if reference.shape != current.shape:
        msg = f"reference {reference.shape} and current {current.shape} differ in size"
        raise ValueError(msg)
    height, width = current.shape[:2]
    outside = _outside(_clip_box(box, height, width), height, width, config.align_exclusion_margin)
    if not outside.any():
        return reference.copy()
    flow = cv2.calcOpticalFlowFarneback(
        _grey(current), _grey(reference), None, 0.5, 3, 15, 3, 5, 1.2, 0
    )
    # flow maps current pixels to where they were in the reference: sample the reference there.
    dx = float(np.median(flow[..., 0][outside]))
    dy = float(np.median(flow[..., 1][outside]))
    return _translate(reference, -dx, -dy)


@dataclass(frozen=True, slots=True, kw_only=True, eq=False)
class OverlayEstimate:
    """Q-hat (the pattern inside the box, float32 (h, w, 3)) and alpha-hat of one camera."""

    box: Box
    alpha: float
    pattern: F32


def _bound_peak(bounds: F32 | NDArray[np.float64], config: RecoveryConfig) -> float | None:
    """The sharp peak of the alpha bounds, if one holds ``alpha_peak_share`` of them: a pattern
    whose cells sit at 0 or 255 (a checker) gives every changed pixel the bound alpha itself,
    and whatever else moved in the box only spreads bounds above it."""
    width = config.alpha_peak_width
    if config.alpha_peak_share <= 0.0 or width <= 0.0 or bounds.size == 0:
        return None
    values = np.asarray(bounds, dtype=np.float64)
    counts, edges = np.histogram(values, bins=np.arange(0.0, 1.0 + width, width))
    best = int(np.argmax(counts))
    low, high = edges[max(best - 1, 0)], edges[min(best + 2, len(edges) - 1)]
    near = (values >= low) & (values < high)
    if near.mean() < config.alpha_peak_share:
        return None
    return float(np.median(values[near]))


def estimate_overlay(
    first_overlaid: UInt8Image, aligned_reference: UInt8Image, box: Box, config: RecoveryConfig
) -> OverlayEstimate | None:
    """Q-hat and alpha-hat from the first overlaid frame P and the aligned clean reference R.

    Inside the box P = (1 - alpha) R + alpha Q, so D = P - R = alpha (Q - R). For a pattern in
    [0, 255], alpha >= D / (255 - R) where D > 0 and alpha >= -D / R where D < 0; alpha-hat is the
    ``alpha_percentile`` of those bounds over the pixels that changed, or their sharp peak when
    one holds ``alpha_peak_share`` of them (a two-tone checker, whose cells sit at the bounds:
    the peak is alpha, robust to whatever else moved in the box), clipped to
    [alpha_min, alpha_max]; then
    Q-hat = R + D / alpha-hat. None when nothing inside the box changed.
    """
    _check_image(first_overlaid)
    _check_image(aligned_reference)
    height, width = first_overlaid.shape[:2]
    x0, y0, x1, y1 = _clip_box(box, height, width)
    if x1 <= x0 or y1 <= y0:
        return None
    overlaid = first_overlaid[y0:y1, x0:x1].astype(np.float32)
    reference = aligned_reference[y0:y1, x0:x1].astype(np.float32)
    change = overlaid - reference
    changed = np.abs(change) > config.alpha_min_change
    if not changed.any():
        return None
    up = changed & (change > 0)
    down = changed & (change < 0)
    bounds = np.concatenate(
        [
            change[up] / np.maximum(255.0 - reference[up], 1.0),
            -change[down] / np.maximum(reference[down], 1.0),
        ]
    )
    alpha = float(np.percentile(bounds, config.alpha_percentile))
    peak = _bound_peak(bounds, config)
    if peak is not None:
        alpha = peak
    alpha = min(max(alpha, config.alpha_min), config.alpha_max)
    pattern = np.clip(reference + change / alpha, 0.0, 255.0).astype(np.float32)
    return OverlayEstimate(box=(x0, y0, x1, y1), alpha=alpha, pattern=pattern)


def refine_pattern(
    estimate: OverlayEstimate,
    overlaid: list[UInt8Image],
    aligned_references: list[UInt8Image],
) -> OverlayEstimate:
    """Q-hat as the per-pixel median of R + (P - R) / alpha-hat over several overlaid frames P,
    each with the clean reference R aligned to it (alpha-hat kept): what moved through the box in
    one frame (a robot part, the scene under an arm camera) is outvoted by the others."""
    if not overlaid:
        return estimate
    x0, y0, x1, y1 = estimate.box
    alpha = np.float32(estimate.alpha)
    estimates = []
    for frame, reference in zip(overlaid, aligned_references, strict=True):
        inside = frame[y0:y1, x0:x1].astype(np.float32)
        clean = reference[y0:y1, x0:x1].astype(np.float32)
        if inside.shape != estimate.pattern.shape or clean.shape != inside.shape:
            continue
        estimates.append(np.clip(clean + (inside - clean) / alpha, 0.0, 255.0))
    if not estimates:
        return estimate
    pattern = np.median(np.stack(estimates), axis=0).astype(np.float32)
    return OverlayEstimate(box=estimate.box, alpha=estimate.alpha, pattern=pattern)


def grow_repair_box(
    first_overlaid: UInt8Image, aligned_reference: UInt8Image, box: Box, config: RecoveryConfig
) -> Box:
    """``box`` grown a pixel line at a time on each side while the line changed at onset by at
    least ``repair_grow_ratio`` x the box's median change (at most ``repair_grow_max`` x the
    box's side per side)."""
    height, width = first_overlaid.shape[:2]
    x0, y0, x1, y1 = _clip_box(box, height, width)
    if x1 <= x0 or y1 <= y0 or config.repair_grow_max <= 0.0:
        return (x0, y0, x1, y1)
    change = np.abs(_grey(first_overlaid).astype(np.float32) - _grey(aligned_reference))
    floor = config.repair_grow_ratio * float(np.median(change[y0:y1, x0:x1]))
    if floor <= 0.0:
        return (x0, y0, x1, y1)
    reach_x = round(config.repair_grow_max * (x1 - x0))
    reach_y = round(config.repair_grow_max * (y1 - y0))
    left, top, right, bottom = x0, y0, x1, y1
    while left > 0 and x0 - left < reach_x and change[top:bottom, left - 1].mean() >= floor:
        left -= 1
    while right < width and right - x1 < reach_x and change[top:bottom, right].mean() >= floor:
        right += 1
    while top > 0 and y0 - top < reach_y and change[top - 1, left:right].mean() >= floor:
        top -= 1
    while bottom < height and bottom - y1 < reach_y and change[bottom, left:right].mean() >= floor:
        bottom += 1
    return (left, top, right, bottom)


def onset_contrast(
    first_overlaid: UInt8Image, aligned_reference: UInt8Image, box: Box, config: RecoveryConfig
) -> float:
    """How much more the onset frame changed inside ``box`` than outside it (mean absolute
    grey change against the aligned reference, inside over outside the dilated box); inf when
    nothing changed outside."""
    height, width = first_overlaid.shape[:2]
    x0, y0, x1, y1 = _clip_box(box, height, width)
    if x1 <= x0 or y1 <= y0:
        return 0.0
    change = np.abs(_grey(first_overlaid).astype(np.float32) - _grey(aligned_reference))
    outside = _outside((x0, y0, x1, y1), height, width, config.align_exclusion_margin)
    inside = float(change[y0:y1, x0:x1].mean())
    if not outside.any():
        return 0.0
    around = float(change[outside].mean())
    return inside / around if around > 1e-6 else math.inf


@dataclass(frozen=True, slots=True, kw_only=True, eq=False)
class Repair:
    """One camera's repaired image with the quality terms of the admission gate."""

    image: UInt8Image
    clipping_ratio: float
    continuity: float

    def quality(self, confidence: float) -> float:
        """detection confidence x (1 - clipping ratio) x boundary continuity, in [0, 1]."""
        value = min(max(confidence, 0.0), 1.0) * (1.0 - self.clipping_ratio) * self.continuity
        return float(min(max(value, 0.0), 1.0))


def _seam_step(image: F32, box: Box) -> float:
    """Mean absolute difference between the pixels just inside and just outside the box edges
    (the sides that lie inside the image)."""
    height, width = image.shape[:2]
    x0, y0, x1, y1 = box
    steps: list[NDArray[np.float32]] = []
    if x0 > 0:
        steps.append(np.abs(image[y0:y1, x0] - image[y0:y1, x0 - 1]))
    if x1 < width:
        steps.append(np.abs(image[y0:y1, x1 - 1] - image[y0:y1, x1]))
    if y0 > 0:
        steps.append(np.abs(image[y0, x0:x1] - image[y0 - 1, x0:x1]))
    if y1 < height:
        steps.append(np.abs(image[y1 - 1, x0:x1] - image[y1, x0:x1]))
    if not steps:
        return 0.0
    return float(np.concatenate([s.reshape(-1) for s in steps]).mean())


def deblend(
    current: UInt8Image,
    estimate: OverlayEstimate,
    config: RecoveryConfig,
    *,
    aligned_reference: UInt8Image | None = None,
) -> Repair:
    """Eq. 5 on ``current``: X = clip((P - alpha Q) / (1 - alpha), 0, 255) inside the box.

    Feathering: with ``aligned_reference`` R, the correction X - P continues past the box edge
    (edge values replicated) for ``feather_extent_sigmas`` x ``feather_sigma_px``, weighted by a
    Gaussian of the distance to the box, at the pixels that look overlaid rather than clean
    (closer to (1 - alpha) R + alpha Q-edge than to R): a box a pixel short of the pattern leaves
    no seam, an exact one leaves its surroundings alone. Inside the box the repair is exact.
    ``clipping_ratio`` is the share of box pixels Eq. 5 put outside [0, 255] by more than
    ``clip_tolerance``; ``continuity`` is exp(-excess / seam_scale), the excess being the step
    across the box edge beyond the one ``aligned_reference`` (if given) has there.
    """
    _check_image(current)
    height, width = current.shape[:2]
    x0, y0, x1, y1 = estimate.box
    inside = current[y0:y1, x0:x1].astype(np.float32)
    if inside.shape != estimate.pattern.shape:
        msg = f"box {estimate.box} does not fit an image of {current.shape}"
        raise ValueError(msg)
    alpha = estimate.alpha
    unclipped = (inside - np.float32(alpha) * estimate.pattern) / np.float32(1.0 - alpha)
    tolerance = config.clip_tolerance
    clipped = (unclipped < -tolerance) | (unclipped > 255.0 + tolerance)
    clipping_ratio = float(clipped.any(axis=2).mean()) if clipped.size else 0.0
    correction = np.clip(unclipped, 0.0, 255.0) - inside
    result = current.astype(np.float32)
    sigma = config.feather_sigma_px
    extent = round(config.feather_extent_sigmas * sigma) if sigma > 0.0 else 0
    result[y0:y1, x0:x1] += correction
    reference_ok = aligned_reference is not None and aligned_reference.shape == current.shape
    if extent > 0 and reference_ok and aligned_reference is not None:
        top, left = min(extent, y0), min(extent, x0)
        bottom, right = min(extent, height - y1), min(extent, width - x1)
        border = (top, bottom, left, right)
        grown = cv2.copyMakeBorder(correction, *border, cv2.BORDER_REPLICATE)
        pattern = cv2.copyMakeBorder(estimate.pattern, *border, cv2.BORDER_REPLICATE)
        gy0, gx0 = y0 - top, x0 - left
        gh, gw = grown.shape[:2]
        window = (slice(gy0, gy0 + gh), slice(gx0, gx0 + gw))
        rows = np.arange(gy0, gy0 + gh, dtype=np.float32)
        cols = np.arange(gx0, gx0 + gw, dtype=np.float32)
        out_y = np.maximum(np.maximum(y0 - rows, rows - (y1 - 1)), 0.0)
        out_x = np.maximum(np.maximum(x0 - cols, cols - (x1 - 1)), 0.0)
        distance = np.hypot(out_y[:, None], out_x[None, :])
        weight = np.exp(-0.5 * (distance / sigma) ** 2).astype(np.float32)
        weight[distance == 0.0] = 0.0  # the box itself is already repaired
        observed = current[window].astype(np.float32)
        clean = aligned_reference[window].astype(np.float32)
        overlaid = (1.0 - alpha) * clean + alpha * pattern
        looks_overlaid = np.abs(observed - overlaid).mean(axis=2) < np.abs(observed - clean).mean(
            axis=2
        )
        weight *= looks_overlaid
        result[window] += weight[:, :, None] * grown
    repaired = np.clip(np.rint(result), 0.0, 255.0).astype(np.uint8)
    seam = _seam_step(repaired.astype(np.float32), estimate.box)
    baseline = 0.0
    if aligned_reference is not None and aligned_reference.shape == current.shape:
        baseline = _seam_step(aligned_reference.astype(np.float32), estimate.box)
    continuity = math.exp(-max(0.0, seam - baseline) / max(config.seam_scale, 1e-9))
    return Repair(image=repaired, clipping_ratio=clipping_ratio, continuity=continuity)


@dataclass(frozen=True, slots=True, kw_only=True)
class AdmissionDecision:
    """Whether the deblended candidate may be offered, and the quality it was judged by."""

    admitted: bool
    quality: float
    weakest_view: str | None
    reason: str


def admit_repair(
    detected_views: tuple[str, ...],
    repairs: Mapping[str, Repair],
    confidences: Mapping[str, float],
    config: RecoveryConfig,
) -> AdmissionDecision:
    """The admission gate: every detected view reconstructed, and the weakest view's quality
    (:meth:`Repair.quality`) at least ``admit_quality``."""
    if not detected_views:
        return AdmissionDecision(admitted=False, quality=0.0, weakest_view=None, reason="no view")
    missing = [view for view in detected_views if view not in repairs]
    if missing:
        return AdmissionDecision(
            admitted=False,
            quality=0.0,
            weakest_view=missing[0],
            reason=f"{missing[0]} not reconstructed",
        )
    qualities = {view: repairs[view].quality(confidences.get(view, 0.0)) for view in detected_views}
    weakest = min(sorted(qualities), key=lambda view: qualities[view])
    quality = qualities[weakest]
    admitted = quality >= config.admit_quality
    reason = "ok" if admitted else f"{weakest} quality {quality:.2f} < {config.admit_quality}"
    return AdmissionDecision(
        admitted=admitted, quality=quality, weakest_view=weakest, reason=reason
    )
