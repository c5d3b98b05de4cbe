"""The candidate bank's image operators (safeguard/bank.py): the temporally stabilized candidate
and the overlay repair of Eq. 5, on synthetic scenes with known ground truth."""

from __future__ import annotations

import itertools
import math

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from numpy.typing import NDArray

from actfovea_replay.safeguard.bank import (
    Repair,
    admit_repair,
    align_reference,
    deblend,
    estimate_overlay,
    grow_repair_box,
    onset_contrast,
    refine_pattern,
    stabilization_gain,
    stabilize,
)
from actfovea_replay.settings.safeguard import RecoveryConfig

CONFIG = RecoveryConfig()
SIZE = 128
U8 = NDArray[np.uint8]


def _scene(seed: int, size: int = SIZE) -> U8:
    """A smooth textured RGB scene (blocks, blurred), values well inside [0, 255]."""
    rng = np.random.default_rng(seed)
    blocks = rng.integers(50, 200, (size // 8, size // 8, 3)).astype(np.float32)
    big = np.kron(blocks, np.ones((8, 8, 1), np.float32))
    return np.clip(cv2.GaussianBlur(big, (0, 0), 2.0), 0, 255).astype(np.uint8)


def _checker(side: int, cell: int) -> NDArray[np.float32]:
    rows = (np.arange(side) // cell)[:, None]
    cols = (np.arange(side) // cell)[None, :]
    tone = ((rows + cols) % 2 * 255).astype(np.float32)
    return np.repeat(tone[:, :, None], 3, axis=2)


def _blend(
    image: U8, pattern: NDArray[np.float32], box: tuple[int, int, int, int], alpha: float
) -> U8:
    x0, y0, x1, y1 = box
    out = image.astype(np.float32)
    out[y0:y1, x0:x1] = (1 - alpha) * out[y0:y1, x0:x1] + alpha * pattern
    return np.clip(np.rint(out), 0, 255).astype(np.uint8)


def _psnr(a: NDArray[np.floating], b: NDArray[np.floating]) -> float:
    mse = float(np.mean((a.astype(np.float64) - b.astype(np.float64)) ** 2))
    return math.inf if mse == 0.0 else 10.0 * math.log10(255.0**2 / mse)


@settings(max_examples=25, deadline=None)
@given(
    alpha=st.floats(0.1, 0.6),
    seed=st.integers(0, 2**16),
    x=st.integers(8, SIZE - 48),
    y=st.integers(8, SIZE - 48),
    cell=st.sampled_from([4, 8, 16]),
)
def test_the_deblend_operator_recovers_a_synthetic_overlay(
    alpha: float, seed: int, x: int, y: int, cell: int
) -> None:
    side = 40
    box = (x, y, x + side, y + side)
    pattern = _checker(side, cell)
    reference = _scene(seed)
    first = _blend(reference, pattern, box, alpha)
    # Later, something else lies under the overlay: the scene changed inside the box.
    later_clean = _scene(seed + 1)
    later = _blend(later_clean, pattern, box, alpha)
    estimate = estimate_overlay(first, reference, box, CONFIG)
    assert estimate is not None
    assert estimate.alpha == pytest.approx(alpha, abs=0.02)
    repair = deblend(later, estimate, CONFIG, aligned_reference=later_clean)
    inside = (slice(y, y + side), slice(x, x + side))
    assert _psnr(repair.image[inside], later_clean[inside]) >= 30.0
    assert _psnr(later[inside], later_clean[inside]) < 30.0  # the overlay did hurt
    assert repair.clipping_ratio <= 0.05
    assert repair.quality(1.0) >= CONFIG.admit_quality


def test_the_reference_is_aligned_by_the_median_flow_outside_the_box() -> None:
    reference = _scene(3)
    shifted = np.roll(reference, (2, 3), axis=(0, 1))  # the camera moved by (3, 2) px
    box = (50, 50, 90, 90)
    current = _blend(shifted, _checker(40, 8), box, 0.5)
    aligned = align_reference(reference, current, box, CONFIG)
    core = (slice(10, SIZE - 10), slice(10, SIZE - 10))
    before = np.abs(reference[core].astype(int) - shifted[core]).mean()
    after = np.abs(aligned[core].astype(int) - shifted[core]).mean()
    assert after < 0.25 * before


def test_nothing_changed_in_the_box_gives_no_estimate() -> None:
    scene = _scene(4)
    assert estimate_overlay(scene, scene, (20, 20, 60, 60), CONFIG) is None


def test_the_admission_gate_wants_every_detected_view_and_a_good_weakest_one() -> None:
    good = Repair(image=_scene(5), clipping_ratio=0.0, continuity=1.0)
    poor = Repair(image=_scene(5), clipping_ratio=0.9, continuity=0.5)
    both = ("agentview", "wrist")
    assert admit_repair(
        both, {"agentview": good, "wrist": good}, dict.fromkeys(both, 0.9), CONFIG
    ).admitted
    missing = admit_repair(both, {"agentview": good}, dict.fromkeys(both, 0.9), CONFIG)
    assert not missing.admitted and missing.weakest_view == "wrist"
    weak = admit_repair(both, {"agentview": good, "wrist": poor}, dict.fromkeys(both, 0.9), CONFIG)
    assert not weak.admitted and weak.weakest_view == "wrist"
    assert not admit_repair((), {}, {}, CONFIG).admitted


def test_the_stabilization_gain_rises_with_lag_and_falls_with_freshness() -> None:
    gains = [stabilization_gain(lag, 0.0, wrist=False, config=CONFIG) for lag in range(6)]
    assert gains[0] == 0.0
    assert all(a <= b for a, b in itertools.pairwise(gains))
    assert max(gains) <= CONFIG.stabilize_max_gain
    fresh = [stabilization_gain(3, f, wrist=False, config=CONFIG) for f in (0.0, 0.5, 1.0)]
    assert fresh[0] > fresh[1] > fresh[2] == 0.0
    assert stabilization_gain(3, 0.0, wrist=True, config=CONFIG) == pytest.approx(
        CONFIG.stabilize_wrist_factor * gains[3]
    )


def test_the_stabilized_image_moves_toward_the_kinematic_reference() -> None:
    image = np.zeros((SIZE, SIZE, 3), np.uint8)
    image[60:68, 40:48] = 255  # the gripper, seen where it was 4 frames ago
    moved, shift = stabilize(
        image,
        predicted_px=(64.0, 64.0),
        observed_px=(44.0, 64.0),
        lag_frames=4,
        freshness=0.0,
        wrist=False,
        config=CONFIG,
    )
    assert shift.gain == pytest.approx(1.0)
    assert (shift.dx, shift.dy) == pytest.approx((CONFIG.stabilize_max_shift * SIZE, 0.0), abs=1e-6)
    _, xs = np.nonzero(moved[:, :, 0] > 128)
    assert xs.mean() > 44.0 + 0.9 * shift.dx
    unchanged, none = stabilize(
        image,
        predicted_px=None,
        observed_px=(44.0, 64.0),
        lag_frames=4,
        freshness=0.0,
        wrist=False,
        config=CONFIG,
    )
    assert none.gain == 0.0 and np.array_equal(unchanged, image)


def test_a_checker_gives_alpha_at_its_peak_even_when_something_moved_in_the_box() -> None:
    side, alpha = 40, 0.6
    box = (30, 30, 30 + side, 30 + side)
    reference = _scene(3)
    clean_now = reference.copy()
    # A bright robot part enters a quarter of the box at the onset frame: its change is not
    # the overlay's, and it raises the bounds of those pixels.
    clean_now[30:50, 30:50] = 250
    first = _blend(clean_now, _checker(side, 8), box, alpha)
    peaked = estimate_overlay(first, reference, box, CONFIG)
    assert peaked is not None
    assert peaked.alpha == pytest.approx(alpha, abs=0.01)
    no_peak = RecoveryConfig(alpha_peak_share=0.0)
    percentile = estimate_overlay(first, reference, box, no_peak)
    assert percentile is not None
    assert percentile.alpha > alpha + 0.05


def test_the_pattern_median_over_frames_outvotes_a_part_crossing_the_box() -> None:
    side, alpha = 40, 0.5
    box = (40, 40, 40 + side, 40 + side)
    pattern = _checker(side, 8)
    reference = _scene(5)
    frames = []
    for shift in range(3):
        clean = reference.copy()
        # A part moves across the box, in a different place in each frame.
        clean[40 + 12 * shift : 52 + 12 * shift, 40:80] = 240
        frames.append(_blend(clean, pattern, box, alpha))
    first = estimate_overlay(frames[0], reference, box, CONFIG)
    assert first is not None
    refined = refine_pattern(first, frames, [reference] * 3)
    error_first = np.abs(first.pattern - pattern).mean()
    error_refined = np.abs(refined.pattern - pattern).mean()
    assert error_refined < 0.2 * error_first
    assert refined.alpha == first.alpha


def test_a_repair_box_grows_to_the_whole_pattern_and_no_further() -> None:
    side = 40
    true_box = (40, 40, 40 + side, 40 + side)
    reference = _scene(7)
    first = _blend(reference, _checker(side, 8), true_box, 0.6)
    short = (52, 46, 80, 80)  # a detector's box that stopped short on two sides
    grown = grow_repair_box(first, reference, short, CONFIG)
    assert grown == true_box
    assert grow_repair_box(first, reference, short, RecoveryConfig(repair_grow_max=0.0)) == short
    # Growth is bounded by repair_grow_max x the box's side.
    limited = grow_repair_box(first, reference, short, RecoveryConfig(repair_grow_max=0.25))
    assert limited[0] == short[0] - round(0.25 * (short[2] - short[0]))


def test_the_onset_contrast_tells_an_overlay_from_a_camera_that_only_moved() -> None:
    box = (40, 40, 80, 80)
    reference = _scene(9)
    overlaid = _blend(reference, _checker(40, 8), box, 0.6)
    assert onset_contrast(overlaid, reference, box, CONFIG) > CONFIG.transfer_min_contrast
    noisy = np.clip(
        reference.astype(np.int16) + np.random.default_rng(0).integers(-20, 21, reference.shape),
        0,
        255,
    ).astype(np.uint8)
    assert onset_contrast(noisy, reference, box, CONFIG) < CONFIG.transfer_min_contrast
