"""Overlay evidence: propose a novel bounded region from the runtime images and confirm it.

Paper, "Monitoring": "ActFovea proposes a novel bounded region directly from the runtime images
and accepts it as spatial evidence only when its onset, position, and extent remain stable across
time and, when available, camera views. [...] A temporary hold prevents uncertain observations
from reaching the policy while the evidence is confirmed."

Per camera, :class:`OverlayTracker` looks for a sudden, compact change that settles at once and
that the robot's motion does not explain (the *proposal*; the robot's silhouette from the URDF is
masked out), then re-finds the same region in the next frames while the robot moves: on a fixed
camera as a persistent difference to the last frame before the onset; on an arm camera as a region
that stays fixed in image coordinates while the scene around it moves. A region confirmed this way
becomes the camera's overlay region and is kept until the episode ends (the overlay is persistent
by the threat model).
"""

from __future__ import annotations

import itertools
import math
import warnings
from collections.abc import Callable
from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

from actfovea_replay.monitor.results import Box
from actfovea_replay.settings.monitor import OverlayEvidenceConfig

F32 = NDArray[np.float32]


def box_iou(a: tuple[float, float, float, float], b: tuple[float, float, float, float]) -> float:
    """Intersection over union of two end-exclusive boxes (pixels, or fractions of the image)."""
    x0, y0 = max(a[0], b[0]), max(a[1], b[1])
    x1, y1 = min(a[2], b[2]), min(a[3], b[3])
    inter = max(0, x1 - x0) * max(0, y1 - y0)
    union = (a[2] - a[0]) * (a[3] - a[1]) + (b[2] - b[0]) * (b[3] - b[1]) - inter
    return inter / union if union > 0 else 0.0


def silhouette_mask(
    size: tuple[int, int], capsules_px: NDArray[np.float64], margin: float
) -> NDArray[np.bool_]:
    """Pixels covered by image capsules (rows x0, y0, x1, y1, r) grown by ``margin`` px."""
    height, width = size
    mask = np.zeros((height, width), np.uint8)
    if capsules_px.shape[0] == 0:
        return mask.astype(bool)
    # Rounded once for all capsules: np.rint rounds half to even like round() per value.
    ends: list[list[int]] = np.rint(capsules_px[:, :4]).astype(np.int64).tolist()
    radii: list[int] = (
        np.maximum(np.rint(capsules_px[:, 4] + margin), 1.0).astype(np.int64).tolist()
    )
    # Chain capsules share their joints' end points: each disk is drawn once (the draws only
    # set pixels, so the union does not depend on how often or in which order).
    disks: set[tuple[int, int, int]] = set()
    for (x0, y0, x1, y1), r in zip(ends, radii, strict=True):
        cv2.line(mask, (x0, y0), (x1, y1), 1, thickness=2 * r + 1)
        disks.add((x0, y0, r))
        disks.add((x1, y1, r))
    for x, y, r in sorted(disks):
        cv2.circle(mask, (x, y), r, 1, -1)
    return mask.astype(bool)


def shown_motion(recent: list[float], window: int) -> float:
    """The largest expected image motion of the last ``window`` frames of ``recent`` (NaN when
    none is known): what a frame lagging by up to ``window - 1`` steps can show."""
    known = [motion for motion in recent[-window:] if math.isfinite(motion)] if window > 0 else []
    return max(known) if known else float("nan")


#: Changed pixels :func:`covered_by_scales` measures per frame at most (a subsample beyond).
FIT_SAMPLE_PIXELS = 128


def covered_by_scales(
    changed: NDArray[np.bool_],
    capsules_px: NDArray[np.float64],
    margin: float,
    scales: NDArray[np.float64],
) -> NDArray[np.int64]:
    """How many ``changed`` pixels the capsules (rows x0, y0, x1, y1, r) cover with their
    radii times each of ``scales`` and ``margin`` px added: a pixel is covered at scale s when
    its distance to some capsule's axis is at most s r + margin + half a pixel (what
    :func:`silhouette_mask` paints: a pixel's centre within the radius, rounded), counted for
    all scales at once, without painting a mask per scale."""
    ys, xs = np.nonzero(changed)
    # A coverage fraction needs no more than a few hundred pixels: every stride-th one, each
    # standing for stride pixels (deterministic, and the cost stays bounded).
    stride = max(1, -(-xs.size // FIT_SAMPLE_PIXELS))
    ys, xs = ys[::stride], xs[::stride]
    points = np.stack([xs, ys], axis=1).astype(np.float64)[:, None, :]  # (N, 1, 2)
    starts = capsules_px[None, :, 0:2]
    axes = capsules_px[None, :, 2:4] - starts  # (1, M, 2)
    lengths = np.maximum((axes * axes).sum(axis=2), 1e-12)
    along = np.clip(((points - starts) * axes).sum(axis=2) / lengths, 0.0, 1.0)
    offset = points - (starts + along[:, :, None] * axes)
    distance = np.sqrt(offset[:, :, 0] * offset[:, :, 0] + offset[:, :, 1] * offset[:, :, 1])
    radii = np.maximum(capsules_px[None, :, 4], 0.5)
    needed = ((distance - margin - 0.5) / radii).min(axis=1)  # the scale each pixel needs
    # The pixels needing at most each scale: a search in the sorted needs, not a comparison
    # of every pixel with every scale.
    found = np.searchsorted(np.sort(needed), scales, side="right")
    counts: NDArray[np.int64] = stride * found.astype(np.int64)
    return counts


class SilhouetteFit:
    """How much wider than its kinematic capsules the robot looks in one fixed camera, learnt
    from the log itself.

    While the robot moves, the pixels that change around it are its own doing: its links, its
    gripper, what it carries, its shadow. Capsules along the kinematic chain have a radius from
    the arm's size, not from its real shape (a wide hand, a link body offset from its joints),
    so the radius in this camera's pixels is fitted. Each moving frame votes for the smallest
    multiplier from 1 to ``overlay.silhouette_max_scale`` whose silhouette covers at least
    ``overlay.silhouette_coverage`` of that frame's changed pixels that the widest one covers;
    the fit is the median vote (the lower one of an even count), 1 until
    ``overlay.silhouette_fit_frames`` moving frames are in. A novel region changes once, at its
    onset: one vote among the robot's many, however many pixels it changed (summed over frames,
    a large pattern's onset alone widened the silhouette to the maximum).
    """

    def __init__(self, config: OverlayEvidenceConfig) -> None:
        self.config = config
        self._scales = np.linspace(
            1.0, max(1.0, config.silhouette_max_scale), config.silhouette_scale_steps
        )
        # Votes per multiplier (a histogram: the median needs no list of frames).
        self._votes = np.zeros(self._scales.shape[0], np.int64)
        self._frames = 0
        self._scale = 1.0

    @property
    def scale(self) -> float:
        """The fitted multiplier of the capsules' radii (1 before the fit)."""
        return self._scale

    def add(
        self, changed: NDArray[np.bool_], capsules_px: NDArray[np.float64], margin: float
    ) -> None:
        """Count the changed pixels of one moving frame that each scaled silhouette covers
        (``capsules_px``: the robot's capsules at this frame and the previous one, work px)."""
        config = self.config
        if capsules_px.shape[0] == 0 or not changed.any():
            return
        covered = covered_by_scales(changed, capsules_px, margin, self._scales)
        widest = int(covered[-1])
        if widest == 0:
            return  # nothing changed near the robot: no vote
        enough = covered >= config.silhouette_coverage * widest
        self._votes[int(np.argmax(enough))] += 1
        self._frames += 1
        if self._frames < config.silhouette_fit_frames:
            return
        lower_median = int(np.searchsorted(np.cumsum(self._votes), (self._frames + 1) // 2))
        self._scale = float(self._scales[lower_median])


#: Per history entry of :func:`moving_silhouette`, its painted masks by (image size, margin,
#: moved capsules): a frame stays in the history for several steps and is painted once.
SilhouetteMemo = dict[tuple[tuple[int, int], float, bytes], NDArray[np.bool_]]


def moving_silhouette(
    size: tuple[int, int],
    history: list[NDArray[np.float64]],
    margin: float,
    still_px: float,
    memo: list[SilhouetteMemo] | None = None,
) -> NDArray[np.bool_]:
    """The silhouettes over ``history`` of the capsules that moved in the image meanwhile
    (``still_px`` = 0: all of them).

    A robot part that did not move in this camera (the arm's base; on a wrist camera, the hand
    and the camera mount) explains no image change, and masking it would hide an overlay lying
    over it. ``history`` holds (M, 5) capsule rows of consecutive frames; a capsule moved when
    an end point or its radius changed by at least ``still_px`` between two of them.

    ``memo`` (one dict per history entry, kept in step with it by the caller) memoises each
    entry's painted mask: the result is the same, painted once per entry and set of moved
    capsules instead of once per call.
    """
    mask = np.zeros(size, bool)
    if not history:
        return mask
    moved = np.zeros(history[-1].shape[0], bool)
    comparable = all(past.shape == history[-1].shape for past in history)
    if not comparable or len(history) == 1 or still_px <= 0.0:
        moved[:] = True
    else:
        for older, newer in itertools.pairwise(history):
            with np.errstate(invalid="ignore"):
                change = np.abs(newer - older).max(axis=1)
            moved |= ~(change < still_px)  # NaN (not projectable) counts as moved
    key_moved = moved.tobytes()
    for index, past in enumerate(history):
        selected = past.shape[0] == moved.shape[0]
        entry = memo[index] if memo is not None and index < len(memo) else None
        key = (size, margin, key_moved if selected else b"")
        painted = None if entry is None else entry.get(key)
        if painted is None:
            painted = silhouette_mask(size, past[moved] if selected else past, margin)
            if entry is not None:
                entry[key] = painted
        mask |= painted
    return mask


def robot_mask(
    size: tuple[int, int], points: NDArray[np.float64], radius: int
) -> NDArray[np.bool_]:
    """Pixels within ``radius`` of the projected robot links (polyline through ``points``)."""
    height, width = size
    mask = np.zeros((height, width), np.uint8)
    finite = points[np.isfinite(points).all(axis=1)]
    finite = finite[(np.abs(finite) < 1e5).all(axis=1)]
    if finite.shape[0] == 0:
        return mask.astype(bool)
    pts = np.round(finite).astype(np.int32)
    cv2.polylines(mask, [pts.reshape(-1, 1, 2)], False, 1, thickness=max(1, 2 * radius))
    for x, y in pts:
        cv2.circle(mask, (int(x), int(y)), radius, 1, -1)
    return mask.astype(bool)


@dataclass(frozen=True, slots=True, kw_only=True)
class RegionProposal:
    """A compact sudden change: its box (work pixels), onset step and jump level."""

    box: Box
    onset_step: int
    jump: float
    contrast: float
    # Clear of the robot's silhouette: no robot part can explain it by pausing.
    off_robot: bool = False


def colour_change(a: NDArray[np.uint8], b: NDArray[np.uint8]) -> F32:
    """Per-pixel RMS change over the colour channels of two equally sized RGB images.

    A pattern of another hue but the same brightness (a colour gradient over a grey wall)
    changes no grey value, and the region found on the grey change ends where the pattern's
    brightness matches the scene's; its colour change goes on to its true edge.
    """
    diff = a.astype(np.float32) - b.astype(np.float32)
    return np.asarray(np.sqrt((diff * diff).mean(axis=2)), dtype=np.float32)


def fit_line(x: NDArray[np.float64], y: NDArray[np.float64]) -> tuple[np.float64, np.float64]:
    """(gain, offset) of ``np.polyfit(x, y, 1)``, operation for operation, at about half its
    cost on long series.

    polyfit scales the columns [x, 1] of its Vandermonde matrix to unit norm and solves by
    ``np.linalg.lstsq``. Its column norms are sums over axis 0 of the (n, 2) matrix of squares,
    which numpy takes down each column in order: that is the last running sum of the column's
    squares (``np.cumsum``), without the cost of reducing across a 2-wide inner axis; the
    scaled matrix, the solve and the unscaling are polyfit's own. The coefficients stay numpy
    float64 scalars, as polyfit's are: with a Python float, ``gain * image`` of a float32 image
    would be computed in float32 (NEP 50).
    """
    x = np.asarray(x, dtype=np.float64) + 0.0
    y = np.asarray(y, dtype=np.float64) + 0.0
    count = x.shape[0]
    norm_x = float(np.sqrt(np.cumsum(x * x)[-1]))
    norm_one = float(np.sqrt(float(count)))
    lhs = np.empty((count, 2))
    np.divide(x, norm_x, out=lhs[:, 0])
    lhs[:, 1] = 1.0 / norm_one
    solution, _, rank, _ = np.linalg.lstsq(lhs, y, count * np.finfo(np.float64).eps)
    if rank != 2:
        warnings.warn("Polyfit may be poorly conditioned", np.exceptions.RankWarning, stacklevel=2)
    return np.float64(solution[0] / norm_x), np.float64(solution[1] / norm_one)


def photometric_match(
    reference: F32,
    current: F32,
    scene: NDArray[np.bool_],
    config: OverlayEvidenceConfig,
) -> F32:
    """``reference`` under the light of ``current``: ``gain * reference + offset`` fitted by
    least squares over the ``scene`` pixels, refitted once without those the first fit leaves
    more than ``overlay.jump_tau`` apart (what moved). ``reference`` itself when fewer than
    ``overlay.photometric_min_pixels`` pixels remain or the gain changes grey levels by more
    than a factor ``overlay.photometric_max_gain_factor`` either way."""
    ref = reference[scene].astype(np.float64)
    cur = current[scene].astype(np.float64)
    for _ in range(2):
        if ref.size < config.photometric_min_pixels or float(ref.std()) < 1e-6:
            return reference
        gain, offset = fit_line(ref, cur)
        keep = np.abs(cur - (gain * ref + offset)) <= config.jump_tau
        ref, cur = ref[keep], cur[keep]
    if gain <= 0.0 or max(gain, 1.0 / gain) > config.photometric_max_gain_factor:
        return reference
    return np.asarray(gain * reference + offset, dtype=np.float32)


def _photometric_match_colour(
    reference: NDArray[np.uint8],
    current: NDArray[np.uint8],
    scene: NDArray[np.bool_],
    config: OverlayEvidenceConfig,
) -> NDArray[np.uint8]:
    """:func:`photometric_match` per colour channel, back to uint8."""
    channels = [
        photometric_match(
            reference[:, :, c].astype(np.float32),
            current[:, :, c].astype(np.float32),
            scene,
            config,
        )
        for c in range(reference.shape[2])
    ]
    return np.clip(np.rint(np.stack(channels, axis=2)), 0, 255).astype(np.uint8)


def densest_box(changed: NDArray[np.bool_], penalty: float) -> Box | None:
    """The axis-aligned box maximizing (changed pixels) - ``penalty`` x (unchanged pixels): the
    maximum-sum subrectangle of the +1 / -penalty score map (Kadane's algorithm over every pair
    of rows, vectorized). Its edges sit where at most penalty / (1 + penalty) of a strip changed.

    Kadane's scan runs over the columns for all row pairs at once: a run restarts where its sum
    so far is <= 0, and the first column reaching a pair's largest run sum ends its best run
    (``np.argmax`` over the kept run sums); the first pair with the largest sum wins. Only the
    winning pair's start is looked up, at its last restart.
    """
    height, width = changed.shape
    if height == 0 or width == 0 or not changed.any():
        return None
    if penalty > 0.0:
        # Rows and columns without a changed pixel only lower a box's sum, so the best box lies
        # within the changed pixels' bounding box; scanning only that keeps the order of the
        # candidates inside it, and with it which of equal boxes wins.
        changed_rows = np.flatnonzero(changed.any(axis=1))
        changed_columns = np.flatnonzero(changed.any(axis=0))
        row0, column0 = int(changed_rows[0]), int(changed_columns[0])
        row1, column1 = int(changed_rows[-1]) + 1, int(changed_columns[-1]) + 1
        if (row0, column0, row1, column1) != (0, 0, height, width):
            inner = densest_box(changed[row0:row1, column0:column1], penalty)
            assert inner is not None  # the crop holds a changed pixel
            x0, y0, x1, y1 = inner
            return (x0 + column0, y0 + row0, x1 + column0, y1 + row0)
    score = np.where(changed, 1.0, -penalty)
    prefix = np.vstack([np.zeros((1, width)), np.cumsum(score, axis=0)])
    top, bottom = np.triu_indices(height)
    # (width, row pairs): column sums of each band, pairs in triu_indices order, built band by
    # band from slices (cheaper than gathering the two prefix rows of every pair).
    columns = np.ascontiguousarray(
        np.concatenate([prefix[row + 1 :] - prefix[row] for row in range(height)]).T
    )
    running = np.empty_like(columns)
    restarts = np.empty(columns.shape, bool)
    running[0] = columns[0]
    restarts[0] = True
    for column in range(1, width):
        # where(restart, column, running + column), in place.
        np.less_equal(running[column - 1], 0.0, out=restarts[column])
        np.add(running[column - 1], columns[column], out=running[column])
        np.copyto(running[column], columns[column], where=restarts[column])
    stops = np.argmax(running, axis=0)
    best = running[stops, np.arange(columns.shape[1])]
    pair = int(np.argmax(best))
    if best[pair] <= 0.0:
        return None
    stop = int(stops[pair])
    start = int(np.flatnonzero(restarts[: stop + 1, pair])[-1])
    return (start, int(top[pair]), stop + 1, int(bottom[pair]) + 1)


def _changed_binary(jump: F32, config: OverlayEvidenceConfig) -> NDArray[np.uint8]:
    """:func:`_changed_pixels` as a 0/1 uint8 image (what the labelling takes)."""
    side = min(jump.shape)
    binary = (jump > config.jump_tau).astype(np.uint8)
    if not binary.any():
        return binary  # closing an empty image leaves it empty
    close = max(1, round(config.close_size * side)) | 1
    kernel = cv2.getStructuringElement(cv2.MORPH_RECT, (close, close))
    return np.asarray(cv2.morphologyEx(binary, cv2.MORPH_CLOSE, kernel), dtype=np.uint8)


def _changed_pixels(jump: F32, config: OverlayEvidenceConfig) -> NDArray[np.bool_]:
    """Pixels of sudden change, closed so that a pattern's cells join into one area."""
    return _changed_binary(jump, config) > 0


def _may_hold_region(changed: NDArray[np.uint8], config: OverlayEvidenceConfig) -> bool:
    """Whether the changed pixels (0/1) are enough for a component of the minimum area."""
    return bool(cv2.countNonZero(changed) >= config.min_area * float(changed.size))


def propose_region(
    jump: F32,
    config: OverlayEvidenceConfig,
    surround: F32 | None = None,
    *,
    changed: NDArray[np.uint8] | None = None,
) -> tuple[Box, float, float] | None:
    """The strongest compact, bounded region of sudden change: (box, mean jump, contrast).

    ``jump`` is |G_t - G_{t-1}| on the working grey image, with the change the robot's motion
    explains already set to 0 by the caller. ``surround`` (default ``jump``) is the change the
    ring around a region is measured on for its contrast. ``changed``: ``jump``'s closed
    changed pixels (``_changed_binary``), when the caller has them already.
    """
    ring_source = jump if surround is None else surround
    height, width = jump.shape
    binary = _changed_binary(jump, config) if changed is None else changed
    area_total = float(height * width)
    if not _may_hold_region(binary, config):
        # No component can reach the minimum area: skip the labelling (most frames).
        return None
    # Labels only (the statistics pass of connectedComponentsWithStats costs more than the
    # labelling): areas by counting the changed pixels' labels, boxes only for the components
    # of an admissible area.
    count, labels = cv2.connectedComponents(binary, connectivity=8)
    changed_rows, changed_cols = np.nonzero(binary)
    changed_labels = labels[changed_rows, changed_cols]
    areas = np.bincount(changed_labels, minlength=count)  # 0 for the background
    admissible = (areas >= config.min_area * area_total) & (areas <= config.max_area * area_total)
    admissible[0] = False  # the background
    best: tuple[Box, float, float] | None = None
    best_score = 0.0
    for label in np.flatnonzero(admissible).tolist():
        own = changed_labels == label
        rows, cols = changed_rows[own], changed_cols[own]
        x, y = int(cols.min()), int(rows.min())
        w, h = int(cols.max()) - x + 1, int(rows.max()) - y + 1
        area = int(areas[label])
        if area < config.min_fill * w * h or min(w, h) < config.min_aspect * max(w, h):
            continue
        component = labels[y : y + h, x : x + w] == label
        inside = float(jump[y : y + h, x : x + w][component].mean())
        margin = max(1, round(config.ring * max(w, h)))
        x0, y0 = max(x - margin, 0), max(y - margin, 0)
        x1, y1 = min(x + w + margin, width), min(y + h + margin, height)
        ring_mask = np.ones((y1 - y0, x1 - x0), bool)
        ring_mask[y - y0 : y - y0 + h, x - x0 : x - x0 + w] = False
        if not ring_mask.any():
            continue
        ring = float(ring_source[y0:y1, x0:x1][ring_mask].mean())
        contrast = inside / max(ring, 1.0)
        if contrast < config.min_contrast:
            continue
        score = inside * area
        if score > best_score:
            best_score = score
            best = ((x, y, x + w, y + h), inside, contrast)
    return best


def localized(box: Box, shape: tuple[int, ...], config: OverlayEvidenceConfig) -> bool:
    """Whether ``box`` still lies within the area bounds of a region (``overlay.max_area`` of an
    image of ``shape``): an overlay is localized, a lighting change covers the image."""
    x0, y0, x1, y1 = box
    return (x1 - x0) * (y1 - y0) <= config.max_area * float(shape[0] * shape[1])


def grow_box(box: Box, jump: F32, config: OverlayEvidenceConfig, level: float) -> Box:
    """``box`` grown side by side while the strip just outside it continues the region's jump.

    The region proposal masks the robot's silhouette, so an overlay lying partly over the arm is
    found cut at the silhouette's edge. The onset jump itself continues over the arm as a dense
    area of the same strength, while the arm's own motion changes thinner bands along its edges,
    by other amounts: a strip joins when at least ``grow_fill`` of it changed and its mean jump
    is at least ``grow_level`` times the region's (``level``). The arm's moving edge crossing the
    region leaves a band that did not settle, so fails the test; the region continues beyond it
    when, within ``grow_bridge`` of the side, a run of ``grow_bridge_run`` strips in a row joins
    again: the band and the run join together.
    """
    changed = _changed_pixels(jump, config)
    height, width = changed.shape
    floor = config.grow_level * level
    side = int(min(height, width))
    bridge = round(config.grow_bridge * side)
    run = max(1, round(config.grow_bridge_run * side))

    def strip(edge: int, offset: int) -> tuple[NDArray[np.bool_], F32] | None:
        """The strip ``offset`` strips beyond ``edge`` (0 left, 1 right, 2 top, 3 bottom)."""
        if edge == 0:
            x = x0 - 1 - offset
            return None if x < 0 else (changed[y0:y1, x], jump[y0:y1, x])
        if edge == 1:
            x = x1 + offset
            return None if x >= width else (changed[y0:y1, x], jump[y0:y1, x])
        if edge == 2:
            y = y0 - 1 - offset
            return None if y < 0 else (changed[y, x0:x1], jump[y, x0:x1])
        y = y1 + offset
        return None if y >= height else (changed[y, x0:x1], jump[y, x0:x1])

    def joins(edge: int, offset: int) -> bool:
        found = strip(edge, offset)
        if found is None:
            return False
        strip_changed, strip_jump = found
        return bool(strip_changed.mean() >= config.grow_fill and float(strip_jump.mean()) >= floor)

    def reach(edge: int) -> int:
        """How many strips the side moves out by (0: it stays)."""
        if joins(edge, 0):
            return 1
        for gap in range(1, bridge + 1):
            if all(joins(edge, gap + k) for k in range(run)):
                return gap + run
        return 0

    x0, y0, x1, y1 = box
    grown = True
    while grown:
        grown = False
        for edge in range(4):
            moved = reach(edge)
            if moved == 0:
                continue
            grown = True
            if edge == 0:
                x0 -= moved
            elif edge == 1:
                x1 += moved
            elif edge == 2:
                y0 -= moved
            else:
                y1 += moved
    return (x0, y0, x1, y1)


def _fit_within(
    found: tuple[Box, float, float], jump: F32, config: OverlayEvidenceConfig
) -> tuple[Box, float, float] | None:
    """``found`` with its box replaced by the densest box of sudden change inside it, when that
    box still passes the region size and shape tests (None otherwise)."""
    (x0, y0, x1, y1), _, contrast = found
    changed = jump[y0:y1, x0:x1] > config.jump_tau
    inner = densest_box(changed, config.fit_penalty)
    if inner is None:
        return None
    ix0, iy0, ix1, iy1 = inner
    box = (x0 + ix0, y0 + iy0, x0 + ix1, y0 + iy1)
    w, h = box[2] - box[0], box[3] - box[1]
    area_total = float(jump.shape[0] * jump.shape[1])
    if w * h < config.min_area * area_total or min(w, h) < config.min_aspect * max(w, h):
        return None
    level = float(jump[box[1] : box[3], box[0] : box[2]].mean())
    return box, level, contrast


def _high_pass(image: F32, box: Box) -> F32:
    """The box's fine texture: the image minus its Gaussian blur (sigma 1 px)."""
    x0, y0, x1, y1 = box
    patch = image[y0:y1, x0:x1]
    return np.asarray(patch - cv2.GaussianBlur(patch, (0, 0), 1.0), dtype=np.float32)


def _correlation(a: F32, b: F32) -> float:
    """Normalized cross-correlation of two equally shaped patches (0 when either is flat)."""
    if a.shape != b.shape:
        return 0.0
    a0, b0 = a - a.mean(), b - b.mean()
    norm = float(np.sqrt((a0 * a0).sum() * (b0 * b0).sum()))
    return float((a0 * b0).sum()) / norm if norm > 1e-9 else 0.0


def propose_dense_region(
    jump: F32, config: OverlayEvidenceConfig
) -> tuple[Box, float, float] | None:
    """A region of *dense* sudden change, wherever the robot is: (box, mean jump, contrast).

    A pattern blended over a moving arm changes nearly every pixel of its area at once, while
    the arm's own motion changes bands along its edges as wide as it moved. Pixels whose
    neighbourhood (the closing kernel's size) changed at least ``dense_density`` are kept, and
    the result goes through the same region tests as :func:`propose_region`.
    """
    side = min(jump.shape)
    window = max(3, round(config.close_size * side)) | 1
    binary = (jump > config.jump_tau).astype(np.float32)
    if not binary.any():
        return None  # no change: no density anywhere
    density = cv2.blur(binary, (window, window), borderType=cv2.BORDER_REPLICATE)
    dense = density >= config.dense_density
    if not dense.any():
        return None
    kept: F32 = np.where(dense, jump, 0.0).astype(np.float32)
    # The contrast is measured against all the change around the region: a dense patch inside a
    # wider change (the whole arm jumping, as at a delay's onset) is not a bounded region.
    return propose_region(kept, config, surround=jump)


@dataclass(frozen=True, slots=True, kw_only=True)
class OverlayState:
    """One camera's overlay evidence at a step (boxes in the camera's full-resolution pixels)."""

    proposed: bool
    confirmed: bool
    onset_step: int | None
    box: Box | None
    confidence: float
    jump: float
    on_robot: bool = False
    """The unconfirmed proposal lies mostly on the robot's moving silhouette (a fixed camera)."""


def _scale_box(box: Box, sx: float, sy: float, width: int, height: int) -> Box:
    # math.floor / math.ceil: the same integers as np.floor / np.ceil, without numpy scalars.
    return (
        max(0, math.floor(box[0] * sx)),
        max(0, math.floor(box[1] * sy)),
        min(width, math.ceil(box[2] * sx)),
        min(height, math.ceil(box[3] * sy)),
    )


@dataclass(frozen=True, slots=True, kw_only=True)
class WorkingFrame:
    """A frame at the overlay evidence's working size."""

    current: F32  # grey
    colour: NDArray[np.uint8]
    scale: tuple[float, float]  # full-resolution px per working px (x, y)
    work: int  # the working side


@dataclass(frozen=True, slots=True, kw_only=True)
class FrameHistory:
    """What a new frame is compared with: the frames before it (working size) and the
    robot's image motion behind them."""

    previous: F32 | None
    previous_step: int
    before: F32 | None
    before_that: F32 | None
    colour_previous: NDArray[np.uint8] | None
    colour_before: NDArray[np.uint8] | None
    # The previous frame repeated older content (a delay starting): its jump is no region.
    jumped_back: bool
    # The largest expected image motion behind the previous frame's jump, and behind this frame.
    motion_then: float
    motion_now: float


@dataclass(frozen=True, slots=True, kw_only=True)
class FoundRegion:
    """A region :meth:`OverlayTracker._find_region` found, before it becomes a proposal."""

    box: Box
    level: float
    contrast: float
    on_arm: bool  # on the moving arm's silhouette: confirmed by its texture
    off_robot: bool
    explained: NDArray[np.bool_] | None  # the robot's pixels of the jump's frame


class OverlayTracker:
    """Online overlay evidence of one camera; :meth:`observe` once per new frame."""

    def __init__(self, view: str, config: OverlayEvidenceConfig, *, moving_camera: bool) -> None:
        self.view = view
        self.config = config
        self.moving_camera = moving_camera
        self._previous: F32 | None = None
        self._pre_onset: F32 | None = None
        # Where the robot was when the pre-onset frame was taken (its pixels there change as it
        # moves away, whatever the region does).
        self._pre_onset_robot: NDArray[np.bool_] | None = None
        self._colour_pre_onset: NDArray[np.uint8] | None = None
        # The high-pass content of a region proposed on the robot's silhouette, at its onset.
        self._texture: F32 | None = None
        # The same for any other proposal, followed only while the robot hides the region.
        self._hidden_texture: F32 | None = None
        self._proposal: RegionProposal | None = None
        self._confirmations = 0
        self._confirmed: RegionProposal | None = None
        self._full_size: tuple[int, int] = (0, 0)
        self._robot_history: list[NDArray[np.float64]] = []
        # Painted silhouettes of each _robot_history entry (see moving_silhouette).
        self._silhouette_memo: list[SilhouetteMemo] = []
        #: Past steps of robot silhouette treated as explained motion (the monitor raises it to
        #: cover an estimated visual lag).
        self.robot_history_steps = 1
        self._before: F32 | None = None
        self._before_that: F32 | None = None
        self._colour_previous: NDArray[np.uint8] | None = None
        self._colour_before: NDArray[np.uint8] | None = None
        self._motion_seen = 0.0
        self._previous_step = 0
        self._previous_replayed = False
        # The expected image motion of the recent frames, newest last (NaN: unknown).
        self._recent_motion: list[float] = []
        # The robot's capsules at the previous frame (work px, unscaled), for the silhouette fit.
        self._previous_capsules: NDArray[np.float64] | None = None
        self._fit = SilhouetteFit(config)
        self._previous_camera_moved = False

    @property
    def proposal(self) -> RegionProposal | None:
        """The region being confirmed, if any."""
        return self._proposal

    def _state(self, scale: tuple[float, float]) -> OverlayState:
        width, height = self._full_size
        region = self._confirmed or self._proposal
        box = None
        if region is not None:
            box = _scale_box(region.box, scale[0], scale[1], width, height)
        confidence = 0.0
        if self._confirmed is not None:
            confidence = float(min(1.0, 0.5 + 0.1 * self._confirmed.contrast))
        elif self._proposal is not None:
            confidence = 0.25
        return OverlayState(
            proposed=self._proposal is not None,
            confirmed=self._confirmed is not None,
            onset_step=None if region is None else region.onset_step,
            box=box,
            confidence=confidence,
            jump=0.0 if region is None else region.jump,
            on_robot=self._confirmed is None
            and not self.moving_camera
            and self._proposal is not None
            and not self._proposal.off_robot,
        )

    @property
    def full_size(self) -> tuple[int, int]:
        """(width, height) of the camera's last frame, full resolution ((0, 0) before one)."""
        return self._full_size

    def current_state(self) -> OverlayState:
        """The evidence as of the last frame, box in full-resolution pixels (one scale for
        both axes: the shorter side over the working size)."""
        width, height = self._full_size
        work = min(self.config.work_size, width, height) or 1
        side = min(width, height) or 1
        return self._state((side / work, side / work))

    @property
    def silhouette_scale(self) -> float:
        """The multiplier of the capsules' radii fitted to this camera (:class:`SilhouetteFit`)."""
        return self._fit.scale

    def _fit_silhouette(
        self, jump: F32, capsules: NDArray[np.float64], *, camera_moved: bool, margin: float
    ) -> None:
        """Feed a frame in which the robot moved to the silhouette fit (no proposal open)."""
        previous, self._previous_capsules = self._previous_capsules, capsules
        if not camera_moved or self._proposal is not None or previous is None:
            return
        changed = np.asarray(jump > self.config.jump_tau)
        self._fit.add(changed, np.vstack([capsules, previous]), margin)

    def observe(
        self,
        step_index: int,
        rgb: NDArray[np.uint8],
        *,
        robot_points_px: NDArray[np.float64] | None,
        camera_moved: bool,
        expected_motion_px: float = 0.0,
        silhouette_px: NDArray[np.float64] | None = None,
        replayed: bool = False,
        gray_full: NDArray[np.uint8] | None = None,
    ) -> OverlayState:
        """Process one new frame (``robot_points_px``: projected robot links, full-res px;
        ``expected_motion_px``: the image motion kinematics predict for this frame;
        ``replayed``: the frame repeats an older one, as the temporal evidence found;
        ``gray_full``: the frame's grey image, when the caller has it already).

        The steps (docs/method.md, "Overlay evidence"): the frame at the working size
        (:meth:`_working_frame`), the frame history moved on (:meth:`_shift_history`), the robot's
        pixels (:meth:`_robot_pixels`), the open proposal followed (:meth:`_follow_proposal`),
        else a new region searched (:meth:`_find_region`) and opened (:meth:`_open_proposal`).
        """
        # Without kinematics the robot's motion is unknown: confirm on stability alone.
        motion_unknown = not np.isfinite(expected_motion_px)
        if motion_unknown:
            expected_motion_px = 0.0
        frame = self._working_frame(rgb, gray_full)
        history = self._shift_history(
            frame,
            step_index,
            replayed=replayed,
            motion=math.nan if motion_unknown else expected_motion_px,
        )
        scale = frame.scale
        previous = history.previous
        if previous is None or previous.shape != frame.current.shape:
            return self._state(scale)
        jump: F32 = np.asarray(cv2.absdiff(frame.current, previous), dtype=np.float32)
        if self._confirmed is not None:
            return self._state(scale)
        margin = self.config.robot_margin * frame.work
        robot = self._robot_pixels(
            frame,
            jump,
            silhouette_px=silhouette_px,
            robot_points_px=robot_points_px,
            camera_moved=camera_moved,
            margin=margin,
        )
        if self._proposal is not None:
            done = self._follow_proposal(
                frame,
                jump,
                robot,
                camera_moved=camera_moved,
                expected_motion_px=expected_motion_px,
                motion_unknown=motion_unknown,
            )
            if done:
                return self._state(scale)
        found = self._find_region(history, jump, robot, camera_moved=camera_moved)
        if found is not None:
            self._open_proposal(found, history, expected_motion_px)
        return self._state(scale)

    def _working_frame(
        self, rgb: NDArray[np.uint8], gray_full: NDArray[np.uint8] | None
    ) -> WorkingFrame:
        """The frame's grey and colour images at ``overlay.work_size`` (its shorter side at
        most that), and the full-resolution pixels per working pixel."""
        config = self.config
        height, width = rgb.shape[:2]
        self._full_size = (width, height)
        side = min(height, width)
        work = min(config.work_size, side)
        colour = np.ascontiguousarray(rgb)
        gray = cv2.cvtColor(colour, cv2.COLOR_RGB2GRAY) if gray_full is None else gray_full
        if side != work:
            size = (round(width * work / side), round(height * work / side))
            gray = cv2.resize(gray, size, interpolation=cv2.INTER_AREA)
            colour = np.asarray(cv2.resize(colour, size, interpolation=cv2.INTER_AREA), np.uint8)
        current = gray.astype(np.float32)
        scale = (width / current.shape[1], height / current.shape[0])
        return WorkingFrame(current=current, colour=colour, scale=scale, work=work)

    def _shift_history(
        self, frame: WorkingFrame, step_index: int, *, replayed: bool, motion: float
    ) -> FrameHistory:
        """Move the frame history on by this frame (``motion``: its expected image motion, NaN
        when unknown) and return what the tests below compare it with."""
        colour_previous, colour_before = self._colour_previous, self._colour_before
        self._colour_previous, self._colour_before = frame.colour, colour_previous
        previous = self._previous
        self._previous = frame.current
        previous_step, self._previous_step = self._previous_step, step_index
        # A frame that repeats older content (a delay starting) jumps back to where the robot
        # was: its change is the robot's past motion, and it carries no novel region.
        jumped_back, self._previous_replayed = self._previous_replayed, replayed
        # With a visual lag the image shows the robot's motion of up to `lag` steps ago (the
        # robot mask below covers those steps for the same reason): the motion behind the jump
        # (previous frame) and behind this frame is the largest over the lag's window.
        window = self.robot_history_steps
        motion_then = shown_motion(self._recent_motion, window)
        self._recent_motion.append(motion)
        del self._recent_motion[: -(window + 1)]
        motion_now = shown_motion(self._recent_motion, window)
        before, self._before = self._before, previous
        before_that, self._before_that = self._before_that, before
        return FrameHistory(
            previous=previous,
            previous_step=previous_step,
            before=before,
            before_that=before_that,
            colour_previous=colour_previous,
            colour_before=colour_before,
            jumped_back=jumped_back,
            motion_then=motion_then,
            motion_now=motion_now,
        )

    def _robot_pixels(
        self,
        frame: WorkingFrame,
        jump: F32,
        *,
        silhouette_px: NDArray[np.float64] | None,
        robot_points_px: NDArray[np.float64] | None,
        camera_moved: bool,
        margin: float,
    ) -> Callable[[], NDArray[np.bool_] | None]:
        """Keep the robot's recent silhouettes (fitting a fixed camera's radius to the log on
        the way) and return the function that paints them: the robot's pixels over the recent
        history, painted once and only when a test needs them (most frames end at the
        minimum-area check first); it returns None when the robot's pixels are unknown."""
        config = self.config
        sx, sy = frame.scale
        shape = frame.current.shape
        explain: Callable[[], NDArray[np.bool_]] | None = None
        if silhouette_px is not None and silhouette_px.size:
            scaled = silhouette_px / np.array([sx, sy, sx, sy, (sx + sy) / 2])
            if not self.moving_camera:
                self._fit_silhouette(jump, scaled, camera_moved=camera_moved, margin=margin)
                scaled = scaled * np.array([1.0, 1.0, 1.0, 1.0, self._fit.scale])
            # The robot where kinematics put it over the last steps: with a visual lag the image
            # shows the arm where it was, not where it is.
            self._remember_robot(scaled)
            # On a fixed camera a link turning about its own axis keeps its capsule's end points
            # but not its rendered shape: there the whole silhouette is masked.
            still_px = config.still_capsule_px if self.moving_camera else 0.0
            history, memo = list(self._robot_history), list(self._silhouette_memo)

            def explain() -> NDArray[np.bool_]:
                return moving_silhouette(shape, history, margin, still_px, memo)

        elif robot_points_px is not None and robot_points_px.size:
            self._remember_robot(robot_points_px / np.array([sx, sy]))
            radius = max(1, round(config.robot_radius * frame.work))
            points_history = list(self._robot_history)

            def explain() -> NDArray[np.bool_]:
                explained = np.zeros(shape, bool)
                for past in points_history:
                    explained |= robot_mask(shape, past, radius)
                return explained

        painted: list[NDArray[np.bool_] | None] = []

        def robot() -> NDArray[np.bool_] | None:
            if explain is None:
                return None
            if not painted:
                painted.append(explain())
            return painted[0]

        return robot

    def _remember_robot(self, robot_px: NDArray[np.float64]) -> None:
        """Add this frame's robot (capsule rows or link points, work px) to the history of
        ``robot_history_steps`` + 1 frames."""
        self._robot_history.append(robot_px)
        self._silhouette_memo.append({})
        while len(self._robot_history) > self.robot_history_steps + 1:
            self._robot_history.pop(0)
            self._silhouette_memo.pop(0)

    def _follow_proposal(
        self,
        frame: WorkingFrame,
        jump: F32,
        robot: Callable[[], NDArray[np.bool_] | None],
        *,
        camera_moved: bool,
        expected_motion_px: float,
        motion_unknown: bool,
    ) -> bool:
        """Count this frame for or against the open proposal; True when the frame is done
        with (still there, or hidden now), False when the proposal was dropped and a new
        region may be searched in the same frame."""
        config = self.config
        proposal = self._proposal
        assert proposal is not None
        # While the robot has not moved since the onset, it explains no change anywhere:
        # the whole region is evidence, even where the robot's silhouette covers it.
        resting = self._motion_seen + expected_motion_px < config.still_robot_px
        there = self._still_there(
            frame.current,
            jump,
            proposal,
            None if resting else robot(),
            camera_moved=camera_moved,
            colour=frame.colour,
        )
        if there is None:
            return True
        if there:
            self._confirmations += 1
            self._motion_seen += expected_motion_px
            # Stable over frames *and* while the robot moved: a robot part that stopped
            # also stays put for a while, an overlay stays put whatever the robot does.
            if self._confirmations >= config.confirm_frames and (
                motion_unknown
                or proposal.off_robot
                or self._motion_seen >= config.confirm_motion_px
            ):
                self._confirmed = proposal
            elif self._confirmations > config.confirm_timeout_frames:
                self._proposal = None
                self._confirmations = 0
            return True
        self._proposal = None
        self._confirmations = 0
        return False

    def _find_region(
        self,
        history: FrameHistory,
        jump: F32,
        robot: Callable[[], NDArray[np.bool_] | None],
        *,
        camera_moved: bool,
    ) -> FoundRegion | None:
        """A novel region in the previous frame's jump that the image then kept: settled,
        not the robot's own motion, bounded, not a thing already moving before, and not the
        last motion of a robot that just stopped (None: no region in this frame)."""
        config = self.config
        previous, before = history.previous, history.before
        assert previous is not None
        if before is None or before.shape != previous.shape or history.jumped_back:
            return None
        moved_then, self._previous_camera_moved = self._previous_camera_moved, camera_moved
        if self.moving_camera and (camera_moved or moved_then):
            # An arm camera in motion, now or in the frame pair the jump is taken from:
            # everything jumps.
            return None
        # The previous frame's jump, kept only where the image then stayed put: a pattern that
        # appears and persists, not the robot (or the camera) moving on (|G_t - G_t-1| is this
        # frame's jump, computed above).
        settled = jump < config.jump_tau / 2
        jump_then: F32 = np.asarray(cv2.absdiff(previous, before), dtype=np.float32)
        jump_then[~settled] = 0.0
        unmasked = jump_then.copy()
        changed = _changed_binary(unmasked, config)
        if not _may_hold_region(changed, config):
            # Closing is increasing and the robot-masked and the dense change are subsets of
            # this change: no proposal below can reach the minimum area either.
            return None
        explained = robot()
        if explained is not None:
            jump_then[explained] = 0.0  # the robot's own motion is explained by kinematics
        found = propose_region(
            jump_then, config, changed=None if explained is not None else changed
        )
        on_arm = False
        if found is None and explained is not None:
            found, on_arm = self._propose_over_robot(unmasked, explained, changed)
        if found is None or self._moving_before(found[0], history, explained):
            return None
        box, level, contrast = found
        if explained is not None and config.grow_fill < 1.0:
            box = grow_box(box, self._growth_change(unmasked, settled, history), config, level)
        # The jump went on across the image as it grew (a lighting change): not a bounded
        # region.
        if not localized(box, unmasked.shape, config):
            return None
        off_robot = explained is None or bool(
            (~explained[box[1] : box[3], box[0] : box[2]]).mean() >= config.off_robot_fraction
        )
        # A robot standing still cannot have made the jump (kinematics say it did not move):
        # the region needs no robot motion to be told from a paused robot part.
        robot_still = bool(history.motion_then < config.still_robot_px)
        # A robot that moved in the jump's frame and is at rest now has stopped: the change
        # it left on its own silhouette is its last motion settling, not a novel region.
        if not robot_still and history.motion_now < config.still_robot_px and not off_robot:
            return None
        return FoundRegion(
            box=box,
            level=level,
            contrast=contrast,
            on_arm=on_arm,
            off_robot=(off_robot and explained is not None and not self.moving_camera)
            or robot_still,
            explained=explained,
        )

    def _moving_before(
        self, box: Box, history: FrameHistory, explained: NDArray[np.bool_] | None
    ) -> bool:
        """Whether the scene was already moving in ``box`` before the jump (an object rolling
        to a stop): an overlay appears at once."""
        config = self.config
        before, before_that = history.before, history.before_that
        if (
            before is None
            or before_that is None
            or before_that.shape != before.shape
            or config.prior_motion_fraction >= 1.0
        ):
            return False
        x0, y0, x1, y1 = box
        prior = cv2.absdiff(before, before_that)[y0:y1, x0:x1] > config.jump_tau
        if explained is not None:
            prior &= ~explained[y0:y1, x0:x1]
        return bool(float(prior.mean()) >= config.prior_motion_fraction)

    def _growth_change(
        self, unmasked: F32, settled: NDArray[np.bool_], history: FrameHistory
    ) -> F32:
        """The change a region cut by the silhouette grows back on: the settled grey jump, or
        with ``overlay.grow_on_colour`` the settled RMS colour change of the same frame pair."""
        colour_previous, colour_before = history.colour_previous, history.colour_before
        if (
            self.config.grow_on_colour
            and colour_previous is not None
            and colour_before is not None
            and colour_before.shape == colour_previous.shape
        ):
            grow_on = colour_change(colour_previous, colour_before)
            grow_on[~settled] = 0.0
            return grow_on
        return unmasked

    def _open_proposal(
        self, found: FoundRegion, history: FrameHistory, expected_motion_px: float
    ) -> None:
        """Open the proposal of ``found`` dated from the previous frame (the jump's), keeping
        the pre-onset frame, the robot then, and the region's texture to follow."""
        config = self.config
        previous = history.previous
        assert previous is not None
        explained = found.explained
        self._proposal = RegionProposal(
            box=found.box,
            onset_step=history.previous_step,
            jump=found.level,
            contrast=found.contrast,
            off_robot=found.off_robot,
        )
        self._pre_onset = history.before
        self._pre_onset_robot = (
            explained.copy() if explained is not None and config.ring_excludes_onset_robot else None
        )
        self._colour_pre_onset = history.colour_before
        self._texture = None
        self._hidden_texture = None
        texture = _high_pass(previous, found.box)
        # A smooth pattern (a gradient) has no texture to follow: it waits to be seen.
        if float(texture.std()) >= config.texture_min_std:
            if found.on_arm:
                self._texture = texture
            elif config.texture_when_hidden:
                self._hidden_texture = texture
        self._confirmations = 1  # the settled test already saw it persist one frame
        self._motion_seen = expected_motion_px

    def _propose_over_robot(
        self,
        unmasked: F32,
        explained: NDArray[np.bool_],
        changed_pixels: NDArray[np.uint8] | None = None,
    ) -> tuple[tuple[Box, float, float] | None, bool]:
        """A region from the change the robot mask did not remove (an overlay lying partly or
        wholly over the robot) and whether it lies on the arm (confirmed by its texture).
        ``changed_pixels``: ``unmasked``'s closed changed pixels, when already computed."""
        config = self.config
        on_arm: tuple[Box, float, float] | None = None
        # The region must reach well beyond the silhouette (a robot part's own change does not).
        found = propose_region(unmasked, config, changed=changed_pixels)
        if found is not None and config.fit_penalty > 0.0:
            # The arm's motion joins the pattern into one region: keep its densest box.
            found = _fit_within(found, unmasked, config)
        if found is not None:
            x0, y0, x1, y1 = found[0]
            # The closing joins a moving arm's thin edge changes (and compression noise around
            # them) into an area too: a pattern changes a real share of its pixels.
            changed = float((unmasked[y0:y1, x0:x1] > config.jump_tau).mean())
            if float((~explained[y0:y1, x0:x1]).mean()) < config.min_outside_robot:
                # Almost wholly on the silhouette: a dense one can be confirmed by its texture.
                dense = config.texture_min_density < 1.0 and changed >= config.texture_min_density
                on_arm = found if dense else None
                found = None
            elif changed < config.min_changed_fraction:
                found = None
        if found is None and config.dense_density < 1.0:
            found = propose_dense_region(unmasked, config)
        if found is None and on_arm is not None:
            return on_arm, True
        return found, False

    def drop(self) -> None:
        """Forget the current region (it was not corroborated by the other views)."""
        self._proposal = None
        self._confirmed = None
        self._confirmations = 0

    def confirm_from_other_view(self) -> None:
        """Accept the pending proposal because another view confirmed an overlay at its onset."""
        if self._proposal is not None and self._confirmed is None:
            self._confirmed = self._proposal

    def _texture_kept(
        self,
        current: F32,
        jump: F32,
        box: Box,
        explained: NDArray[np.bool_],
        onset_texture: F32,
    ) -> bool | None:
        """Whether the box's high-pass content still correlates with its onset's while the arm
        visibly moves behind it (None: the arm did not visibly move, e.g. a frozen stream)."""
        config = self.config
        if not explained.any() or float(jump[explained].mean()) <= config.jump_tau / 4:
            return None
        texture = _high_pass(current, box)
        return _correlation(texture, onset_texture) >= config.texture_correlation

    def _still_there(
        self,
        current: F32,
        jump: F32,
        proposal: RegionProposal,
        explained: NDArray[np.bool_] | None,
        *,
        camera_moved: bool,
        colour: NDArray[np.uint8],
    ) -> bool | None:
        """Whether the proposed region is still there (None: hidden by the robot just now)."""
        config = self.config
        x0, y0, x1, y1 = proposal.box
        height, width = current.shape
        if self.moving_camera and camera_moved:
            # Fixed in image coordinates while the scene moves: little change inside the box.
            margin = max(1, round(config.ring * max(x1 - x0, y1 - y0)))
            ox0, oy0 = max(x0 - margin, 0), max(y0 - margin, 0)
            ox1, oy1 = min(x1 + margin, width), min(y1 + margin, height)
            ring_mask = np.ones((oy1 - oy0, ox1 - ox0), bool)
            ring_mask[y0 - oy0 : y1 - oy0, x0 - ox0 : x1 - ox0] = False
            inside = float(jump[y0:y1, x0:x1].mean())
            ring = float(jump[oy0:oy1, ox0:ox1][ring_mask].mean()) if ring_mask.any() else 0.0
            return ring > config.jump_tau / 4 and inside < config.moving_static_ratio * ring
        reference = self._pre_onset
        if reference is None:
            return False
        # On the moving arm the region is never visible apart from the robot: it is still there
        # while its own texture stays put in the image as the arm moves behind it. A frame in
        # which the arm did not visibly move (a frozen stream) says nothing. While the robot
        # rests (``explained`` None) the whole box is evidence, as below.
        if self._texture is not None and explained is not None:
            return self._texture_kept(current, jump, proposal.box, explained, self._texture)
        free = np.ones(current.shape, bool) if explained is None else ~explained
        visible = free[y0:y1, x0:x1]
        if visible.mean() < config.min_visible:
            # The robot covers the region now: only its texture, if any, can confirm it.
            if self._hidden_texture is None or explained is None:
                return None
            kept = self._texture_kept(current, jump, proposal.box, explained, self._hidden_texture)
            return True if kept else None
        onset_robot = self._pre_onset_robot
        if onset_robot is not None and onset_robot.shape != free.shape:
            onset_robot = None
        colour_reference = self._colour_pre_onset
        if config.persist_photometric:
            # A lighting change since the onset changes the whole scene, the ring around the
            # region too: compare with the pre-onset frame under today's light.
            scene = free.copy()
            scene[y0:y1, x0:x1] = False
            if onset_robot is not None:
                scene &= ~onset_robot
            reference = photometric_match(reference, current, scene, config)
            if colour_reference is not None and colour_reference.shape == colour.shape:
                colour_reference = _photometric_match_colour(
                    colour_reference, colour, scene, config
                )
        novelty: F32 = np.asarray(cv2.absdiff(current, reference), dtype=np.float32)
        if (
            config.persist_on_colour
            and colour_reference is not None
            and colour_reference.shape == colour.shape
        ):
            novelty = np.maximum(novelty, colour_change(colour, colour_reference))
        novel = _changed_pixels(novelty, config)
        margin = max(1, round(0.25 * max(x1 - x0, y1 - y0)))
        ex0, ey0 = max(x0 - margin, 0), max(y0 - margin, 0)
        ex1, ey1 = min(x1 + margin, width), min(y1 + margin, height)
        ring_free = free if explained is None or onset_robot is None else free & ~onset_robot
        around = ring_free[ey0:ey1, ex0:ex1].copy()
        around[y0 - ey0 : y1 - ey0, x0 - ex0 : x1 - ex0] = False
        # The region is still different from the scene before the onset, and the difference
        # stays within it (same position and extent), wherever the robot does not hide it.
        persists = float(novel[y0:y1, x0:x1][visible].mean()) >= config.persist_fraction
        contained = (
            not around.any()
            or float(novel[ey0:ey1, ex0:ex1][around].mean()) <= 1.0 - config.persist_fraction
        )
        return persists and contained
