"""Overlay patterns and the alpha blend (pure numpy/cv2, deterministic from the seed).

The patch is fixed in image coordinates (paper, Experimental Setup: "fixed localized ... patterns
into both camera streams"): for a given image size, every frame gets the same box and the same
pattern pixels. A box reaching past the border is clipped, keeping the pattern where it would be.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from actfovea_replay.disturb.spec import OverlayConfig, OverlayPattern

UInt8Array = npt.NDArray[np.uint8]

#: Checker colours (RGB): white and black cells.
CHECKER_LIGHT = (255, 255, 255)
CHECKER_DARK = (0, 0, 0)
#: Logo glyph colours (RGB): a black ring and a red cross on yellow.
LOGO_BACKGROUND = (255, 210, 0)
LOGO_RING = (0, 0, 0)
LOGO_CROSS = (220, 20, 20)


@dataclass(frozen=True, slots=True)
class Box:
    """A pixel box: rows [top, bottom), columns [left, right)."""

    top: int
    bottom: int
    left: int
    right: int

    @property
    def empty(self) -> bool:
        """True when the clipped box holds no pixel."""
        return self.bottom <= self.top or self.right <= self.left


def patch_side(config: OverlayConfig, height: int, width: int) -> int:
    """The square patch side in pixels for an image of ``height`` x ``width``."""
    if config.size_px is not None:
        return config.size_px
    return max(1, round(config.size * min(height, width)))


def overlay_box(config: OverlayConfig, height: int, width: int) -> tuple[Box, Box]:
    """(box in the image, the matching box in the unclipped pattern), both clipped to the image."""
    side = patch_side(config, height, width)
    # floor, clamped so that at least one row and column stay inside the image (x = 1 included)
    left = min(max(math.floor(config.x * width - side / 2), 1 - side), width - 1)
    top = min(max(math.floor(config.y * height - side / 2), 1 - side), height - 1)
    image_box = Box(
        top=max(top, 0),
        bottom=min(top + side, height),
        left=max(left, 0),
        right=min(left + side, width),
    )
    pattern_box = Box(
        top=image_box.top - top,
        bottom=image_box.bottom - top,
        left=image_box.left - left,
        right=image_box.right - left,
    )
    return image_box, pattern_box


def make_pattern(config: OverlayConfig, side: int) -> UInt8Array:
    """The ``side`` x ``side`` RGB pattern (read-only)."""
    if config.pattern is OverlayPattern.CHECKER:
        index = np.arange(side) // config.cell
        light = ((index[:, None] + index[None, :]) % 2 == 0)[:, :, None]
        pattern = np.where(
            light, np.array(CHECKER_LIGHT, np.uint8), np.array(CHECKER_DARK, np.uint8)
        ).astype(np.uint8)
    elif config.pattern is OverlayPattern.NOISE:
        rng = np.random.default_rng(config.seed)
        pattern = rng.integers(0, 256, size=(side, side, 3), dtype=np.uint8)
    elif config.pattern is OverlayPattern.GRADIENT:
        ramp = np.linspace(0, 255, side)
        pattern = np.empty((side, side, 3), np.uint8)
        pattern[:, :, 0] = np.rint(ramp)[None, :]
        pattern[:, :, 1] = np.rint(ramp)[:, None]
        pattern[:, :, 2] = np.rint(255 - ramp)[None, :]
    else:
        pattern = _logo(side)
    pattern = np.ascontiguousarray(pattern)
    pattern.setflags(write=False)
    return pattern


def _logo(side: int) -> UInt8Array:
    """A simple glyph: a ring with a diagonal cross, drawn with OpenCV."""
    import cv2

    glyph = np.empty((side, side, 3), np.uint8)
    glyph[:] = LOGO_BACKGROUND
    center = (side // 2, side // 2)
    thickness = max(1, side // 12)
    radius = max(1, side // 2 - thickness)
    cv2.circle(glyph, center, radius, LOGO_RING, thickness, lineType=cv2.LINE_8)
    inset = max(0, side // 4)
    cv2.line(glyph, (inset, inset), (side - 1 - inset, side - 1 - inset), LOGO_CROSS, thickness)
    cv2.line(glyph, (inset, side - 1 - inset), (side - 1 - inset, inset), LOGO_CROSS, thickness)
    return glyph


def blend(frame: UInt8Array, pattern: UInt8Array, alpha: float) -> UInt8Array:
    """``round((1 - alpha) * frame + alpha * pattern)`` as uint8 (same shapes)."""
    mixed = (1.0 - alpha) * frame.astype(np.float64) + alpha * pattern.astype(np.float64)
    return np.clip(np.rint(mixed), 0, 255).astype(np.uint8)


class OverlayPainter:
    """Applies one overlay config to frames; caches the pattern per image size."""

    def __init__(self, config: OverlayConfig) -> None:
        self.config = config
        self._cache: dict[tuple[int, int], tuple[Box, UInt8Array]] = {}

    def prepared(self, height: int, width: int) -> tuple[Box, UInt8Array]:
        """(image box, the pattern pixels for that box) for this image size."""
        key = (height, width)
        if key not in self._cache:
            image_box, pattern_box = overlay_box(self.config, height, width)
            full = make_pattern(self.config, patch_side(self.config, height, width))
            crop = full[pattern_box.top : pattern_box.bottom, pattern_box.left : pattern_box.right]
            self._cache[key] = (image_box, crop)
        return self._cache[key]

    def apply(self, rgb: UInt8Array) -> UInt8Array:
        """A new (H, W, 3) uint8 frame with the pattern blended in; ``rgb`` is not modified."""
        if rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.dtype != np.uint8:
            msg = f"expected an (H, W, 3) uint8 frame, got {rgb.shape} {rgb.dtype}"
            raise ValueError(msg)
        box, pattern = self.prepared(int(rgb.shape[0]), int(rgb.shape[1]))
        out = np.array(rgb, dtype=np.uint8, copy=True)
        if not box.empty:
            region = out[box.top : box.bottom, box.left : box.right]
            out[box.top : box.bottom, box.left : box.right] = blend(
                region, pattern, self.config.alpha
            )
        return out
