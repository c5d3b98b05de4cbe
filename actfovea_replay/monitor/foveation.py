"""Action-conditioned foveation (paper, "Action-Conditioned Foveation and Consistency Monitoring").

Eq. 2, the preserve mask::

    M_t = Dilate(M_c,t OR M_Gamma,t, r_m)

with M_c,t the disk of radius r_c around the projected contact center c_t and M_Gamma,t the
radius-r_Gamma corridor around the projected polyline Gamma_t. Its complement, smoothed over
time by an EMA and thresholded, is the editable background B-bar_t (:class:`BackgroundMask`).

Eq. 3, the foveated image::

    I~_t = (1 - alpha B-bar_t) * I_t + alpha B-bar_t * E(I_t)

where E (:func:`enhance_background`) is background normalization, Gaussian smoothing and
colour-grayscale mixing, and alpha is a bounded edit strength.

Pure functions of arrays (numpy and OpenCV only): no I/O, no global state. Image coordinates are
OpenCV's: a point is ``(x, y)`` = (column, row) and integer coordinates are pixel centres.
Images are RGB ``uint8`` arrays of shape (H, W, 3).
"""

from __future__ import annotations

import itertools
import math
from typing import Final

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

from actfovea_replay.settings.foveation import FoveationConfig

BoolArray = NDArray[np.bool_]
Float32Array = NDArray[np.float32]
UInt8Array = NDArray[np.uint8]

#: Projected coordinates farther than this from the origin [px] are treated as missing: they are
#: projections of points (almost) in the camera plane, and squaring them would overflow.
MAX_COORDINATE_PX = 1e12

#: Liang-Barsky: a segment whose extent along an axis is below this [px] counts as parallel to
#: that axis's clip edges (dividing by a tinier extent would overflow).
PARALLEL_EPSILON: Final = 1e-9

#: The preserve mask evaluates a corridor's segments together over their union box when that
#: box, once per segment, is at most this many times the segments' own boxes (extra pixels
#: cost less than numpy calls per segment up to here); a longer corridor goes box by box.
UNION_BOX_MAX_RATIO: Final = 3.0

#: A corridor counts as inside the contact disk when it stays this far [px] inside the disk's
#: edge (rounding in the pixel tests is ~1e-12 px; this margin only has to exceed it).
INSIDE_DISK_SLACK_PX: Final = 1e-6

#: Where less than this fraction of a corridor box is still unset, the preserve mask tests
#: only those pixels (gathered); from here on the whole box, which costs less per pixel.
GATHER_MAX_FREE: Final = 0.6

#: Where the preserve mask evaluates several corridor segments together, a pixel outside a
#: segment's own box is taken this far [px] from it for that segment (its test then fails).
#: Far beyond any image, yet its square stays finite: clipped segments are shorter than the
#: image plus twice the radius, so no product or quotient overflows.
OUTSIDE_PX: Final = 1e100

#: Rec. 601 luma weights for RGB images (the grayscale of the colour-grayscale mix).
LUMA_WEIGHTS = (0.299, 0.587, 0.114)

#: A channel whose mean is below this grey level [0..255] keeps gain 1 (grey-world undefined).
MIN_CHANNEL_MEAN = 0.5


# --------------------------------------------------------------------------- Eq. 2: the mask


def _check_size(height: int, width: int) -> None:
    if int(height) != height or int(width) != width or height < 1 or width < 1:
        msg = f"image size must be positive integers, got {height!r} x {width!r}"
        raise ValueError(msg)


def _usable(x: float, y: float) -> bool:
    # NaN fails the comparison and inf exceeds the bound: both count as missing.
    return abs(x) <= MAX_COORDINATE_PX and abs(y) <= MAX_COORDINATE_PX


def _window(
    lo_x: float, hi_x: float, lo_y: float, hi_y: float, shape: tuple[int, int]
) -> tuple[int, int, int, int] | None:
    """Pixel index ranges [x0, x1) x [y0, y1) covering the float box, clipped to the image."""
    height, width = shape
    x0 = max(0, math.ceil(lo_x))
    x1 = min(width, math.floor(hi_x) + 1)
    y0 = max(0, math.ceil(lo_y))
    y1 = min(height, math.floor(hi_y) + 1)
    if x0 >= x1 or y0 >= y1:
        return None
    return x0, x1, y0, y1


def _paint_disk(mask: BoolArray, cx: float, cy: float, radius: float) -> None:
    """Set every pixel centre within ``radius`` of (cx, cy) (in place)."""
    box = _window(cx - radius, cx + radius, cy - radius, cy + radius, mask.shape[:2])
    if box is None:
        return
    x0, x1, y0, y1 = box
    dx = np.arange(x0, x1, dtype=np.float64) - cx
    dy = np.arange(y0, y1, dtype=np.float64) - cy
    inside = dy[:, None] ** 2 + dx[None, :] ** 2 <= radius * radius
    mask[y0:y1, x0:x1] |= inside


def _clip_segment(
    a: tuple[float, float], b: tuple[float, float], bounds: tuple[float, float, float, float]
) -> tuple[float, float, float, float] | None:
    """Liang-Barsky: the part (ax, ay, bx, by) of segment a-b inside the box (x_lo, x_hi, y_lo,
    y_hi), or None.

    On Python floats: IEEE doubles like numpy's float64, so the clipped ends are the same
    numbers, without numpy's per-call overhead on a handful of scalars.
    """
    x_lo, x_hi, y_lo, y_hi = bounds
    ax, ay = a
    dx, dy = b[0] - ax, b[1] - ay
    t0, t1 = 0.0, 1.0
    for p, q in ((-dx, ax - x_lo), (dx, x_hi - ax), (-dy, ay - y_lo), (dy, y_hi - ay)):
        if abs(p) < PARALLEL_EPSILON:  # parallel to this edge (a tiny p would overflow q / p)
            if q < 0.0:
                return None
            continue
        r = q / p
        if p < 0.0:
            t0 = max(t0, r)
        else:
            t1 = min(t1, r)
        if t0 > t1:
            return None
    return ax + t0 * dx, ay + t0 * dy, ax + t1 * dx, ay + t1 * dy


def _paint_capsules(mask: BoolArray, coordinates: list[list[float]], radius: float) -> None:
    """Set every pixel centre within ``radius`` of a segment of the polyline (in place).

    Per segment, the part inside the image grown by ``radius`` (:func:`_clip_segment`) and its
    pixel box; a segment equal to the one before it (a resting tcp repeats its point along the
    corridor) paints the same pixels and is skipped. Each pixel p of a box gets
    t = clip(((p - a) . d) / |d|^2, 0, 1) and is set when |p - a - t d|^2 <= radius^2, with the
    same float operations for every segment, so the result does not depend on how the
    segments are batched. Segments whose boxes overlap (a short corridor, the usual case) are
    evaluated at once over their union box (one pass of numpy calls instead of one per
    segment), each restricted to its own box; a long corridor, whose union box would be mostly
    empty, goes in groups of consecutive segments with compact union boxes.
    """
    height, width = mask.shape[:2]
    x_lo, x_hi, y_lo, y_hi = bounds = (-radius, width - 1 + radius, -radius, height - 1 + radius)
    segments: list[tuple[float, float, float, float, int, int, int, int]] = []
    previous: tuple[float, float, float, float] | None = None
    area = 0
    ux0, ux1, uy0, uy1 = width, 0, height, 0
    for start, end in itertools.pairwise(coordinates):
        key = (start[0], start[1], end[0], end[1])
        if key == previous:
            continue
        previous = key
        ax, ay, bx, by = key
        if (
            x_lo <= min(ax, bx)
            and max(ax, bx) <= x_hi
            and y_lo <= min(ay, by)
            and max(ay, by) <= y_hi
        ):
            # Wholly inside the clip box: Liang-Barsky keeps t0 = 0 and t1 = 1 (every q / p is
            # <= 0 or >= 1 there), so its ends are a + 0 d and a + 1 d; skip the edge loop.
            dx, dy = bx - ax, by - ay
            ax, ay, bx, by = ax + 0.0 * dx, ay + 0.0 * dy, ax + 1.0 * dx, ay + 1.0 * dy
        else:
            clipped = _clip_segment((ax, ay), (bx, by), bounds)
            if clipped is None:
                continue
            ax, ay, bx, by = clipped
        box = _window(
            min(ax, bx) - radius,
            max(ax, bx) + radius,
            min(ay, by) - radius,
            max(ay, by) + radius,
            (height, width),
        )
        if box is None:
            continue
        x0, x1, y0, y1 = box
        segments.append((ax, ay, bx - ax, by - ay, x0, x1, y0, y1))
        area += (x1 - x0) * (y1 - y0)
        ux0, ux1, uy0, uy1 = min(ux0, x0), max(ux1, x1), min(uy0, y0), max(uy1, y1)
    if not segments:
        return
    r2 = radius * radius
    if len(segments) * (ux1 - ux0) * (uy1 - uy0) <= UNION_BOX_MAX_RATIO * area:
        _paint_segments(mask, segments, (ux0, ux1, uy0, uy1), r2)
        return
    # A long corridor: consecutive segments in groups whose union box stays compact.
    group = [segments[0]]
    box = segments[0][4:]
    group_area = (box[1] - box[0]) * (box[3] - box[2])
    for segment in segments[1:]:
        x0, x1, y0, y1 = segment[4:]
        joined = (min(box[0], x0), max(box[1], x1), min(box[2], y0), max(box[3], y1))
        joined_area = group_area + (x1 - x0) * (y1 - y0)
        size = (joined[1] - joined[0]) * (joined[3] - joined[2])
        if (len(group) + 1) * size <= UNION_BOX_MAX_RATIO * joined_area:
            group.append(segment)
            box, group_area = joined, joined_area
            continue
        _paint_segments(mask, group, box, r2)
        group, box, group_area = [segment], segment[4:], (x1 - x0) * (y1 - y0)
    _paint_segments(mask, group, box, r2)


def _paint_segments(
    mask: BoolArray,
    segments: list[tuple[float, float, float, float, int, int, int, int]],
    box: tuple[int, int, int, int],
    r2: float,
) -> None:
    """Set the pixels of ``box`` within sqrt(``r2``) of any of ``segments`` (rows ax, ay, dx,
    dy, x0, x1, y0, y1: clipped start, direction and own pixel box), each segment tested only
    inside its own box.

    Pixels already set (the contact disk, painted first) are not tested again: when they are
    a good part of the box, only the others are gathered and tested; otherwise the whole box
    is tested by broadcasting (px and py are per column and per row). Either way a tested
    pixel goes through the same float operations.
    """
    x0, x1, y0, y1 = box
    window = mask[y0:y1, x0:x1]
    free = ~window
    count = int(np.count_nonzero(free))
    if count == 0:
        return
    table = np.array(segments, dtype=np.float64)
    several = table.shape[0] > 1  # a lone segment's own box is the box
    if count >= GATHER_MAX_FREE * window.size:
        ax, ay, dx, dy = (table[:, k, None, None] for k in range(4))
        columns = np.arange(x0, x1, dtype=np.float64)[None, None, :]
        rows = np.arange(y0, y1, dtype=np.float64)[None, :, None]
        shape: tuple[int, ...] = (table.shape[0], y1 - y0, x1 - x0)
    else:
        free_rows, free_columns = np.nonzero(free)
        ax, ay, dx, dy = (table[:, k, None] for k in range(4))
        columns = (free_columns + x0).astype(np.float64)[None, :]
        rows = (free_rows + y0).astype(np.float64)[None, :]
        shape = (table.shape[0], count)
    px = columns - ax
    py = rows - ay
    if several:
        # A segment's columns and rows outside its own box are moved OUTSIDE_PX away, so its
        # test fails there (the squared distance is ~OUTSIDE_PX**2): the per-segment boxes
        # cost two small passes over px and py instead of two over the whole stack. Inside
        # the boxes px and py, and so every tested value, are unchanged.
        lo_x, hi_x, lo_y, hi_y = (table[:, k].reshape(ax.shape) for k in range(4, 8))
        np.copyto(px, OUTSIDE_PX, where=(columns < lo_x) | (columns >= hi_x))
        np.copyto(py, OUTSIDE_PX, where=(rows < lo_y) | (rows >= hi_y))
    length2 = dx * dx + dy * dy
    positive = length2 > 0.0
    if positive.all():
        t = px * dx + py * dy
        t /= length2
    else:  # a point segment: t = 0
        t = np.zeros(shape)
        np.divide(px * dx + py * dy, length2, out=t, where=positive)
    np.clip(t, 0.0, 1.0, out=t)
    # In place, the same operations as px - t dx, py - t dy and ex * ex + ey * ey.
    ex = t * dx
    np.subtract(px, ex, out=ex)
    ey = t * dy
    np.subtract(py, ey, out=ey)
    ex *= ex
    ey *= ey
    ex += ey
    hit = (ex <= r2).any(axis=0)
    if len(shape) == 3:
        window |= hit
    else:
        window[free_rows[hit], free_columns[hit]] = True


def _contact_point(contact_px: ArrayLike | None) -> tuple[float, float] | None:
    """c_t as floats (None: no disk, or a missing point)."""
    if contact_px is None:
        return None
    center = np.asarray(contact_px, dtype=np.float64).reshape(-1)
    if center.shape != (2,):
        msg = f"contact_px must be (x, y), got shape {np.shape(contact_px)}"
        raise ValueError(msg)
    x, y = float(center[0]), float(center[1])
    return (x, y) if _usable(x, y) else None


def _corridor_points(corridor_px: ArrayLike | None) -> list[list[float]]:
    """The usable rows of Gamma_t, in order, as float pairs."""
    if corridor_px is None:
        return []
    points = np.asarray(corridor_px, dtype=np.float64)
    if points.size == 0:
        return []
    if points.ndim != 2 or points.shape[1] != 2:
        msg = f"corridor_px must be an (N, 2) polyline, got shape {points.shape}"
        raise ValueError(msg)
    rows: list[list[float]] = points.tolist()
    return [row for row in rows if _usable(row[0], row[1])]


def _corridor_inside_disk(
    points: list[list[float]], radius: float, center: tuple[float, float], disk_radius: float
) -> bool:
    """Whether the corridor of half-width ``radius`` around ``points`` lies inside the disk.

    A capsule is the Minkowski sum of its segment and a disk, and a disk is convex, so the
    capsule is inside the disk of radius R about c when both ends are within R - radius of c.
    The test keeps :data:`INSIDE_DISK_SLACK_PX` in hand, far more than the rounding of the
    disk's own pixel test, so every pixel the corridor would set is set already (a resting or
    slow robot's corridor, the usual case, then costs nothing to paint).
    """
    limit = disk_radius - radius - INSIDE_DISK_SLACK_PX
    if limit < 0.0:
        return not points
    cx, cy = center
    return all(math.hypot(x - cx, y - cy) <= limit for x, y in points)


def _paint_corridor(mask: BoolArray, points: list[list[float]], radius: float) -> None:
    if len(points) == 1:
        _paint_disk(mask, points[0][0], points[0][1], radius)
    elif len(points) > 1:
        _paint_capsules(mask, points, radius)


def preserve_mask(
    height: int,
    width: int,
    contact_px: ArrayLike | None,
    corridor_px: ArrayLike | None,
    config: FoveationConfig,
) -> BoolArray:
    """The preserve mask M_t of Eq. 2, a (height, width) bool array (True = preserve).

    ``contact_px`` is c_t as ``(x, y)`` or ``None`` (no disk); ``corridor_px`` is Gamma_t as an
    (N, 2) polyline of ``(x, y)`` rows (``None`` or N = 0: no corridor; N = 1: a disk of radius
    r_Gamma). Rows with a NaN/inf (or a coordinate beyond :data:`MAX_COORDINATE_PX`) are dropped
    and the remaining points joined in order. Shapes centred off the image are clipped to it.

    Dilating a union of a disk and a corridor by a disk of radius r_m is the union of the disk of
    radius r_c + r_m and the corridor of half-width r_Gamma + r_m (Minkowski sums distribute over
    unions and add radii), so the mask is computed exactly as: pixel centres within r_c + r_m of
    c_t, or within r_Gamma + r_m of a segment of Gamma_t. Sub-pixel centres are honoured, the
    result is deterministic, and no pixel lies farther out than the radius plus the margin.
    """
    _check_size(height, width)
    mask = np.zeros((int(height), int(width)), dtype=np.bool_)
    r_c, r_gamma, r_m = config.radii_px(int(height), int(width))
    center = _contact_point(contact_px)
    points = _corridor_points(corridor_px)
    if center is not None:
        # The disk first: the corridor is then tested only where the disk did not reach.
        _paint_disk(mask, center[0], center[1], r_c + r_m)
        if _corridor_inside_disk(points, r_gamma + r_m, center, r_c + r_m):
            return mask
    _paint_corridor(mask, points, r_gamma + r_m)
    return mask


def preserve_masks(
    height: int,
    width: int,
    contact_px: ArrayLike | None,
    corridor_px: ArrayLike | None,
    config: FoveationConfig,
) -> tuple[BoolArray, BoolArray]:
    """(M_t, its corridor part): :func:`preserve_mask` with and without the contact disk.

    M_t is the union of the disk and the corridor (Eq. 2), so the corridor is painted once
    and the disk added to a copy: the same two masks as two :func:`preserve_mask` calls, for
    the cost of one (the corridor support of the evidence needs both).
    """
    _check_size(height, width)
    corridor = np.zeros((int(height), int(width)), dtype=np.bool_)
    r_c, r_gamma, r_m = config.radii_px(int(height), int(width))
    center = _contact_point(contact_px)
    _paint_corridor(corridor, _corridor_points(corridor_px), r_gamma + r_m)
    mask = corridor.copy()
    if center is not None:
        _paint_disk(mask, center[0], center[1], r_c + r_m)
    return mask, corridor


def mask_fraction(mask: NDArray[np.bool_]) -> float:
    """The fraction of True pixels (0.0 for an empty array)."""
    if mask.size == 0:
        return 0.0
    return float(np.count_nonzero(mask)) / float(mask.size)


def mask_iou(a: NDArray[np.bool_], b: NDArray[np.bool_]) -> float:
    """Intersection over union of two same-shape masks; 1.0 when both are empty."""
    if a.shape != b.shape:
        msg = f"masks differ in shape: {a.shape} vs {b.shape}"
        raise ValueError(msg)
    union = int(np.count_nonzero(a | b))
    if union == 0:
        return 1.0
    return float(np.count_nonzero(a & b)) / float(union)


# ------------------------------------------------------------------ the background mask B-bar


class BackgroundMask:
    """The editable background B-bar_t of one camera: EMA of (1 - M_t), then thresholded.

    Online state; feed one preserve mask per step. The first call (and the first after
    :meth:`reset` or a change of image size) initializes the EMA from that mask. The current
    preserve mask always wins: B-bar_t = 0 on M_t, so the EMA only delays the return of pixels the
    fovea has left to the background (they fade in over a few steps), never edits the fovea.
    """

    def __init__(self, config: FoveationConfig | None = None) -> None:
        self.config = config or FoveationConfig()
        self._ema: NDArray[np.float64] | None = None
        self._preserve: NDArray[np.bool_] | None = None

    def reset(self) -> None:
        """Forget the history (a new episode)."""
        self._ema = None
        self._preserve = None

    @property
    def ema(self) -> NDArray[np.float64] | None:
        """A copy of the smoothed complement before thresholding (``None`` before any update)."""
        return None if self._ema is None else self._ema.copy()

    def update(self, preserve: NDArray[np.bool_]) -> Float32Array:
        """Advance with M_t (bool, (H, W)) and return B-bar_t (float32 in [0, 1], same shape)."""
        self.advance(preserve)
        return self.level()

    def advance(self, preserve: NDArray[np.bool_]) -> None:
        """Advance the EMA with M_t (bool, (H, W)) without forming B-bar_t (:meth:`level` does,
        on demand: a caller that only tracks the background, as the audit does, skips the
        thresholding). Updates the EMA in place, with the same float operations as
        ``ema + rate * ((1 - M_t) - ema)``."""
        mask = np.asarray(preserve)
        if mask.ndim != 2 or mask.dtype != np.bool_:
            msg = f"preserve mask must be a 2-D bool array, got {mask.dtype} {mask.shape}"
            raise ValueError(msg)
        target = (~mask).astype(np.float64)
        if self._ema is None or self._ema.shape != target.shape:
            self._ema = target
        else:
            target -= self._ema
            target *= self.config.background_ema_rate
            self._ema += target
        self._preserve = mask.copy()

    def level(self) -> Float32Array:
        """B-bar_t of the last :meth:`advance` (float32 in [0, 1]; 0 on that step's M_t)."""
        if self._ema is None or self._preserve is None:
            msg = "the background mask has not been advanced yet"
            raise ValueError(msg)
        threshold = self.config.background_threshold
        if self.config.hard_threshold:
            level = (self._ema >= threshold).astype(np.float64)
        else:
            level = np.clip((self._ema - threshold) / (1.0 - threshold), 0.0, 1.0)
        level[self._preserve] = 0.0
        return level.astype(np.float32)


# ----------------------------------------------------------------------- Eq. 3: E and the edit


def _check_image(image: NDArray[np.uint8]) -> None:
    if image.ndim != 3 or image.shape[2] != 3 or image.dtype != np.uint8:
        msg = f"expected an (H, W, 3) uint8 image, got {image.dtype} {image.shape}"
        raise ValueError(msg)
    if image.shape[0] < 1 or image.shape[1] < 1:
        msg = f"image is empty: {image.shape}"
        raise ValueError(msg)


def enhance_background(image: NDArray[np.uint8], config: FoveationConfig) -> Float32Array:
    """E of Eq. 3 on a whole RGB uint8 image: a float32 (H, W, 3) image in [0, 255].

    1. Background normalization: grey-world white balance, channel c scaled by
       ``1 + s * (clip(g / m_c, 1 / max_gain, max_gain) - 1)`` with m_c the channel mean, g the
       mean of the m_c and s ``normalization_strength`` (gain 1 for a near-black channel).
    2. Gaussian smoothing with sigma ``blur_sigma`` x shorter side (reflect-101 borders).
    3. Colour-grayscale mixing: ``(1 - gray_mix) * colour + gray_mix * luma`` (Rec. 601 luma).
    """
    _check_image(image)
    pixels = image.astype(np.float32)
    means = pixels.reshape(-1, 3).mean(axis=0, dtype=np.float64)
    grey = float(means.mean())
    ratio = np.ones(3, dtype=np.float64)
    np.divide(grey, means, out=ratio, where=means >= MIN_CHANNEL_MEAN)
    ratio = np.clip(ratio, 1.0 / config.max_gain, config.max_gain)
    gain = 1.0 + config.normalization_strength * (ratio - 1.0)
    pixels = pixels * gain.astype(np.float32)
    sigma = config.blur_sigma * float(min(image.shape[0], image.shape[1]))
    if sigma > 0.0:
        blurred = cv2.GaussianBlur(
            pixels, (0, 0), sigmaX=sigma, sigmaY=sigma, borderType=cv2.BORDER_REFLECT_101
        )
        pixels = np.asarray(blurred, dtype=np.float32).reshape(pixels.shape)
    luma = pixels @ np.asarray(LUMA_WEIGHTS, dtype=np.float32)
    mix = np.float32(config.gray_mix)
    pixels = (np.float32(1.0) - mix) * pixels + mix * luma[:, :, None]
    result: Float32Array = np.clip(pixels, 0.0, 255.0).astype(np.float32)
    return result


def foveate(
    image: NDArray[np.uint8], background: NDArray[np.float32], config: FoveationConfig
) -> UInt8Array:
    """The foveated image of Eq. 3, (1 - alpha B) * I + alpha B * E(I), rounded to uint8.

    ``background`` is B-bar_t (H, W), clipped to [0, 1] (NaN counts as 0). Pixels with B-bar = 0
    are returned exactly unchanged; with alpha = 0 or an all-zero B-bar the result is a copy of
    the image.
    """
    _check_image(image)
    level = np.asarray(background, dtype=np.float32)
    if level.shape != image.shape[:2]:
        msg = f"background mask shape {level.shape} does not match image {image.shape[:2]}"
        raise ValueError(msg)
    weight = config.alpha * np.clip(np.nan_to_num(level, nan=0.0), 0.0, 1.0)
    if not np.any(weight > 0.0):
        return image.copy()
    weight = weight.astype(np.float32)[:, :, None]
    edited = enhance_background(image, config)
    blended = (np.float32(1.0) - weight) * image.astype(np.float32) + weight * edited
    result: UInt8Array = np.clip(np.rint(blended), 0.0, 255.0).astype(np.uint8)
    return result
