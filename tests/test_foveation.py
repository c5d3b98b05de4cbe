"""Foveation (paper Eqs. 2-3): preserve mask, background mask, E and the foveated image."""

from __future__ import annotations

import dataclasses
import itertools
import math
from typing import Any

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from numpy.typing import ArrayLike, NDArray

from actfovea_replay.errors import ConfigError
from actfovea_replay.monitor.foveation import (
    BackgroundMask,
    enhance_background,
    foveate,
    mask_fraction,
    mask_iou,
    preserve_mask,
    preserve_masks,
)
from actfovea_replay.settings.foveation import FoveationConfig

CONFIG = FoveationConfig()


def _grid(height: int, width: int) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    ys, xs = np.mgrid[0:height, 0:width]
    return xs.astype(np.float64), ys.astype(np.float64)


def _dist_to_point(height: int, width: int, point: tuple[float, float]) -> NDArray[np.float64]:
    xs, ys = _grid(height, width)
    return np.hypot(xs - point[0], ys - point[1])


def _dist_to_polyline(height: int, width: int, points: NDArray[np.float64]) -> NDArray[np.float64]:
    """Brute-force distance of every pixel centre to a polyline (reference implementation)."""
    xs, ys = _grid(height, width)
    best = np.full((height, width), np.inf)
    for a, b in itertools.pairwise(points):
        d = b - a
        denom = float(d @ d)
        t = np.zeros_like(xs) if denom == 0 else ((xs - a[0]) * d[0] + (ys - a[1]) * d[1]) / denom
        t = np.clip(t, 0.0, 1.0)
        best = np.minimum(best, np.hypot(xs - a[0] - t * d[0], ys - a[1] - t * d[1]))
    return best


def _textured(height: int, width: int, seed: int = 0) -> NDArray[np.uint8]:
    return np.random.default_rng(seed).integers(0, 256, (height, width, 3), dtype=np.uint8)


# ---------------------------------------------------------------------------- config


@pytest.mark.parametrize(
    ("name", "value"),
    [
        ("contact_radius", -0.1),
        ("corridor_radius", 1.5),
        ("margin", float("nan")),
        ("background_ema_rate", 0.0),
        ("background_ema_rate", 1.1),
        ("background_threshold", 1.0),
        ("alpha", 1.2),
        ("alpha", -0.01),
        ("blur_sigma", -1.0),
        ("gray_mix", 2.0),
        ("normalization_strength", -0.5),
        ("max_gain", 0.5),
        ("max_gain", float("inf")),
    ],
)
def test_config_rejects_bad_values_naming_the_field(name: str, value: float) -> None:
    with pytest.raises(ConfigError, match=f"foveation.{name}"):
        kwargs: dict[str, Any] = {name: value}
        FoveationConfig(**kwargs)


def test_config_defaults_are_valid_and_frozen() -> None:
    config = FoveationConfig()
    with pytest.raises(dataclasses.FrozenInstanceError):
        config.alpha = 0.9  # type: ignore[misc]
    assert config.radii_px(128, 128) == pytest.approx((15.36, 7.68, 5.12))
    assert config.radii_px(256, 512) == pytest.approx((30.72, 15.36, 10.24))


# ------------------------------------------------------------------------ Eq. 2: mask


@pytest.mark.parametrize(("height", "width"), [(128, 128), (256, 256), (96, 160)])
def test_contact_disk_covers_radius_and_stays_within_radius_plus_margin(
    height: int, width: int
) -> None:
    center = (width * 0.4 + 0.3, height * 0.55 - 0.2)
    mask = preserve_mask(height, width, center, None, CONFIG)
    r_c, _, r_m = CONFIG.radii_px(height, width)
    dist = _dist_to_point(height, width, center)
    assert mask[dist <= r_c].all()
    assert not mask[dist > r_c + r_m + 1.0].any()
    # Exactly the pixel centres within r_c + r_m (the dilated disk).
    np.testing.assert_array_equal(mask, dist <= r_c + r_m)


def test_corridor_covers_polyline_and_stays_within_radius_plus_margin() -> None:
    height, width = 128, 128
    polyline = np.array([[20.0, 100.0], [50.5, 80.25], [90.0, 85.0], [110.0, 30.0]])
    mask = preserve_mask(height, width, None, polyline, CONFIG)
    _, r_g, r_m = CONFIG.radii_px(height, width)
    dist = _dist_to_polyline(height, width, polyline)
    assert mask[dist <= r_g].all()
    assert not mask[dist > r_g + r_m + 1.0].any()
    np.testing.assert_array_equal(mask, dist <= r_g + r_m + 1e-9)


def test_mask_is_union_of_disk_and_corridor() -> None:
    polyline = np.array([[10.0, 10.0], [60.0, 40.0]])
    both = preserve_mask(128, 128, (100.0, 100.0), polyline, CONFIG)
    disk = preserve_mask(128, 128, (100.0, 100.0), None, CONFIG)
    corridor = preserve_mask(128, 128, None, polyline, CONFIG)
    np.testing.assert_array_equal(both, disk | corridor)
    assert mask_iou(both, disk | corridor) == 1.0
    assert 0.0 < mask_fraction(disk) < mask_fraction(both) < 1.0


def test_none_and_empty_inputs_give_empty_mask() -> None:
    corridors: tuple[ArrayLike | None, ...] = (None, np.zeros((0, 2)), np.full((3, 2), np.nan), [])
    for corridor in corridors:
        mask = preserve_mask(64, 48, None, corridor, CONFIG)
        assert mask.shape == (64, 48)
        assert mask.dtype == np.bool_
        assert not mask.any()
    assert not preserve_mask(64, 48, (np.nan, 3.0), None, CONFIG).any()


def test_single_point_corridor_is_a_disk_of_corridor_radius() -> None:
    mask = preserve_mask(128, 128, None, np.array([[40.0, 70.0]]), CONFIG)
    _, r_g, r_m = CONFIG.radii_px(128, 128)
    np.testing.assert_array_equal(mask, _dist_to_point(128, 128, (40.0, 70.0)) <= r_g + r_m)


def test_nan_rows_are_dropped_and_the_rest_joined() -> None:
    with_nan = np.array([[10.0, 10.0], [np.nan, 5.0], [60.0, 20.0], [np.inf, np.inf], [90, 90]])
    clean = with_nan[[0, 2, 4]]
    np.testing.assert_array_equal(
        preserve_mask(128, 128, None, with_nan, CONFIG),
        preserve_mask(128, 128, None, clean, CONFIG),
    )


def test_off_image_shapes_are_clipped() -> None:
    r_c, _, r_m = CONFIG.radii_px(128, 128)
    # A disk centred left of the image still reaches into it.
    mask = preserve_mask(128, 128, (-10.0, 64.0), None, CONFIG)
    assert mask[64, 0]
    assert mask.any()
    np.testing.assert_array_equal(mask, _dist_to_point(128, 128, (-10.0, 64.0)) <= r_c + r_m)
    # Far away: nothing, and no overflow warning (pytest turns warnings into errors).
    assert not preserve_mask(128, 128, (1e9, -1e9), None, CONFIG).any()
    assert not preserve_mask(128, 128, (1e200, 0.0), None, CONFIG).any()
    # A segment from inside the image to a far point crosses it as a straight band.
    far = np.array([[64.0, 64.0], [1e11, 64.0]])
    band = preserve_mask(128, 128, None, far, CONFIG)
    assert band[64, 64:].all()
    assert not band[0].any()
    # A segment entirely outside, passing the image at a distance, leaves it untouched.
    outside = np.array([[-100.0, -50.0], [300.0, -50.0]])
    assert not preserve_mask(128, 128, None, outside, CONFIG).any()


def test_mask_scales_with_the_image() -> None:
    small = preserve_mask(128, 128, (50.0, 60.0), np.array([[50.0, 60.0], [90.0, 30.0]]), CONFIG)
    large = preserve_mask(
        256, 256, (100.5, 120.5), np.array([[100.5, 120.5], [180.5, 60.5]]), CONFIG
    )
    assert mask_fraction(small) == pytest.approx(mask_fraction(large), rel=0.05)


def test_bad_mask_inputs_raise() -> None:
    with pytest.raises(ValueError, match="image size"):
        preserve_mask(0, 10, None, None, CONFIG)
    with pytest.raises(ValueError, match="contact_px"):
        preserve_mask(10, 10, (1.0, 2.0, 3.0), None, CONFIG)
    with pytest.raises(ValueError, match="polyline"):
        preserve_mask(10, 10, None, np.zeros((4, 3)), CONFIG)
    with pytest.raises(ValueError, match="shape"):
        mask_iou(np.zeros((2, 2), bool), np.zeros((3, 2), bool))


def test_mask_helpers() -> None:
    a = np.zeros((4, 4), bool)
    b = np.zeros((4, 4), bool)
    assert mask_iou(a, b) == 1.0
    assert mask_fraction(a) == 0.0
    assert mask_fraction(np.zeros((0, 3), bool)) == 0.0
    a[:2] = True
    b[1:3] = True
    assert mask_iou(a, b) == pytest.approx(4 / 12)
    assert mask_fraction(a) == 0.5


# ------------------------------------------------------------------- background mask


def test_background_first_update_is_the_complement() -> None:
    preserve = preserve_mask(64, 64, (20.0, 20.0), None, CONFIG)
    background = BackgroundMask(CONFIG).update(preserve)
    assert background.dtype == np.float32
    np.testing.assert_array_equal(background, (~preserve).astype(np.float32))


def test_background_converges_to_the_complement_after_the_fovea_moves() -> None:
    tracker = BackgroundMask(CONFIG)
    old = preserve_mask(64, 64, (16.0, 16.0), None, CONFIG)
    new = preserve_mask(64, 64, (48.0, 48.0), None, CONFIG)
    tracker.update(old)
    first = tracker.update(new)
    left = old & ~new
    # The current mask always wins; pixels the fovea just left are not yet full background.
    assert (first[new] == 0.0).all()
    assert (first[left] < 1.0).all()
    previous = first
    for _ in range(40):
        current = tracker.update(new)
        assert (current[left] >= previous[left]).all()  # monotone fade-in
        previous = current
    np.testing.assert_allclose(previous, (~new).astype(np.float32), atol=1e-6)
    tracker.reset()
    assert tracker.ema is None
    np.testing.assert_array_equal(tracker.update(old), (~old).astype(np.float32))


def test_background_hard_threshold_and_resize() -> None:
    config = FoveationConfig(hard_threshold=True, background_ema_rate=0.25)
    tracker = BackgroundMask(config)
    old = preserve_mask(32, 32, (8.0, 8.0), None, config)
    new = preserve_mask(32, 32, (24.0, 24.0), None, config)
    tracker.update(old)
    values = tracker.update(new)
    assert set(np.unique(values)) <= {0.0, 1.0}
    assert (values[old & ~new] == 0.0).all()  # ema 0.25 < threshold 0.5
    tracker.update(new)
    assert (tracker.update(new)[old & ~new] == 1.0).all()  # ema 0.578 >= 0.5
    # A new image size starts a new history.
    other = preserve_mask(16, 20, None, None, config)
    np.testing.assert_array_equal(tracker.update(other), np.ones((16, 20), np.float32))
    with pytest.raises(ValueError, match="bool"):
        tracker.update(np.zeros((4, 4), np.uint8))


# ----------------------------------------------------------------- Eq. 3: E and edit


def test_foveate_keeps_preserved_pixels_and_changes_background() -> None:
    image = _textured(128, 128)
    preserve = preserve_mask(128, 128, (64.0, 64.0), np.array([[64, 64], [100, 20]]), CONFIG)
    background = BackgroundMask(CONFIG).update(preserve)
    out = foveate(image, background, CONFIG)
    assert out.dtype == np.uint8
    assert out.shape == image.shape
    np.testing.assert_array_equal(out[preserve], image[preserve])
    changed = np.any(out != image, axis=2)
    assert changed[~preserve].mean() > 0.9
    # The edit desensitizes the background: less high-frequency energy than the input.
    bg = ~preserve
    assert out[bg].astype(float).std() < image[bg].astype(float).std()


def test_foveate_identity_cases() -> None:
    image = _textured(40, 30, seed=3)
    ones = np.ones((40, 30), np.float32)
    np.testing.assert_array_equal(foveate(image, ones, FoveationConfig(alpha=0.0)), image)
    np.testing.assert_array_equal(foveate(image, np.zeros_like(ones), CONFIG), image)
    grey = np.full((40, 30, 3), 117, np.uint8)  # E of a uniform grey image is the image
    np.testing.assert_array_equal(foveate(grey, ones, FoveationConfig(alpha=1.0)), grey)


def test_foveate_is_the_blend_of_eq3() -> None:
    image = _textured(32, 32, seed=5)
    level = np.linspace(0.0, 1.0, 32 * 32, dtype=np.float32).reshape(32, 32)
    config = FoveationConfig(alpha=0.8)
    edited = enhance_background(image, config).astype(np.float64)
    weight = config.alpha * level.astype(np.float64)[:, :, None]
    expected = np.clip(np.rint((1 - weight) * image + weight * edited), 0, 255)
    assert np.abs(foveate(image, level, config).astype(float) - expected).max() <= 1.0


def test_enhance_background_normalizes_smooths_and_mixes() -> None:
    cast = np.zeros((64, 64, 3), np.uint8)
    cast[..., 0] = 180
    cast[..., 1] = 120
    cast[..., 2] = 60
    # Grey-world: a uniform colour cast becomes grey (gains within max_gain).
    edited = enhance_background(cast, FoveationConfig(gray_mix=0.0))
    assert edited.dtype == np.float32
    np.testing.assert_allclose(edited, 120.0, atol=0.01)
    # No normalization, full grayscale: every channel is the luma.
    luma = enhance_background(cast, FoveationConfig(normalization_strength=0.0, gray_mix=1.0))
    np.testing.assert_allclose(luma, 0.299 * 180 + 0.587 * 120 + 0.114 * 60, atol=0.01)
    # Smoothing only: texture variance drops.
    image = _textured(64, 64, seed=9)
    smooth = enhance_background(image, FoveationConfig(normalization_strength=0.0, gray_mix=0.0))
    assert smooth.std() < 0.5 * image.std()
    # A black image does not divide by zero.
    np.testing.assert_array_equal(enhance_background(np.zeros((8, 8, 3), np.uint8), CONFIG), 0.0)


def test_bad_images_raise() -> None:
    with pytest.raises(ValueError, match="uint8"):
        foveate(np.zeros((4, 4), np.uint8), np.zeros((4, 4), np.float32), CONFIG)
    with pytest.raises(ValueError, match="uint8"):
        enhance_background(np.zeros((4, 4, 3), np.float32), CONFIG)
    with pytest.raises(ValueError, match="does not match"):
        foveate(np.zeros((4, 4, 3), np.uint8), np.zeros((4, 5), np.float32), CONFIG)


# ------------------------------------------------------------------------ properties


@st.composite
def scenes(draw: st.DrawFn) -> tuple[NDArray[np.uint8], NDArray[np.bool_], FoveationConfig]:
    height = draw(st.integers(1, 40))
    width = draw(st.integers(1, 40))
    image = _textured(height, width, seed=draw(st.integers(0, 2**32 - 1)))
    coordinate = st.floats(-60.0, 100.0, allow_nan=False)
    contact = draw(st.none() | st.tuples(coordinate, coordinate))
    count = draw(st.integers(0, 5))
    corridor = np.array(
        draw(st.lists(st.tuples(coordinate, coordinate), min_size=count, max_size=count)),
        dtype=np.float64,
    ).reshape(count, 2)
    config = FoveationConfig(
        contact_radius=draw(st.floats(0.0, 0.5)),
        corridor_radius=draw(st.floats(0.0, 0.5)),
        margin=draw(st.floats(0.0, 0.2)),
        alpha=draw(st.floats(0.0, 1.0)),
        blur_sigma=draw(st.floats(0.0, 0.1)),
        gray_mix=draw(st.floats(0.0, 1.0)),
        normalization_strength=draw(st.floats(0.0, 1.0)),
    )
    mask = preserve_mask(height, width, contact, corridor, config)
    return image, mask, config


@given(scenes(), st.integers(1, 4))
def test_foveate_properties(
    scene: tuple[NDArray[np.uint8], NDArray[np.bool_], FoveationConfig], updates: int
) -> None:
    image, mask, config = scene
    tracker = BackgroundMask(config)
    for _ in range(updates):
        background = tracker.update(mask)
    assert background.shape == mask.shape
    assert background.min() >= 0.0
    assert background.max() <= 1.0
    assert (background[mask] == 0.0).all()
    out = foveate(image, background, config)
    assert out.dtype == np.uint8
    assert out.shape == image.shape
    np.testing.assert_array_equal(out[mask], image[mask])  # preserved pixels untouched
    np.testing.assert_array_equal(out, foveate(image, background, config))  # deterministic
    edited = enhance_background(image, config)
    assert edited.shape == image.shape
    assert edited.min() >= 0.0
    assert edited.max() <= 255.0


@given(
    st.integers(4, 64),
    st.integers(4, 64),
    st.floats(-20.0, 80.0),
    st.floats(-20.0, 80.0),
    st.floats(0.0, 0.3),
    st.floats(0.0, 0.2),
)
def test_mask_bounds_property(
    height: int, width: int, x: float, y: float, radius: float, margin: float
) -> None:
    config = FoveationConfig(contact_radius=radius, margin=margin)
    mask = preserve_mask(height, width, (x, y), None, config)
    r_c, _, r_m = config.radii_px(height, width)
    dist = _dist_to_point(height, width, (x, y))
    assert mask[dist <= r_c].all()
    assert not mask[dist > r_c + r_m + 1.0].any()


# ------------------------------------------- the vectorised mask equals the per-segment one


def _reference_window(
    lo_x: float, hi_x: float, lo_y: float, hi_y: float, shape: tuple[int, int]
) -> tuple[int, int, int, int] | None:
    height, width = shape
    x0, x1 = max(0, math.ceil(lo_x)), min(width, math.floor(hi_x) + 1)
    y0, y1 = max(0, math.ceil(lo_y)), min(height, math.floor(hi_y) + 1)
    return None if x0 >= x1 or y0 >= y1 else (x0, x1, y0, y1)


def _reference_disk(mask: NDArray[np.bool_], center: NDArray[np.float64], radius: float) -> None:
    cx, cy = float(center[0]), float(center[1])
    box = _reference_window(cx - radius, cx + radius, cy - radius, cy + radius, mask.shape)
    if box is None:
        return
    x0, x1, y0, y1 = box
    dx = np.arange(x0, x1, dtype=np.float64) - cx
    dy = np.arange(y0, y1, dtype=np.float64) - cy
    mask[y0:y1, x0:x1] |= dy[:, None] ** 2 + dx[None, :] ** 2 <= radius * radius


def _reference_capsule(
    mask: NDArray[np.bool_], a: NDArray[np.float64], b: NDArray[np.float64], radius: float
) -> None:
    """The former per-segment painter: Liang-Barsky clip, box, distance to the segment."""
    height, width = mask.shape
    x_lo, x_hi, y_lo, y_hi = (-radius, width - 1 + radius, -radius, height - 1 + radius)
    d = b - a
    t0, t1 = 0.0, 1.0
    for p, q in (
        (-d[0], a[0] - x_lo),
        (d[0], x_hi - a[0]),
        (-d[1], a[1] - y_lo),
        (d[1], y_hi - a[1]),
    ):
        if abs(p) < 1e-9:
            if q < 0.0:
                return
            continue
        r = float(q / p)
        if p < 0.0:
            t0 = max(t0, r)
        else:
            t1 = min(t1, r)
        if t0 > t1:
            return
    a, b = a + t0 * d, a + t1 * d
    lo, hi = np.minimum(a, b) - radius, np.maximum(a, b) + radius
    box = _reference_window(float(lo[0]), float(hi[0]), float(lo[1]), float(hi[1]), (height, width))
    if box is None:
        return
    x0, x1, y0, y1 = box
    px = np.arange(x0, x1, dtype=np.float64)[None, :] - a[0]
    py = np.arange(y0, y1, dtype=np.float64)[:, None] - a[1]
    d = b - a
    length2 = float(d[0] * d[0] + d[1] * d[1])
    if length2 > 0.0:
        t = np.clip((px * d[0] + py * d[1]) / length2, 0.0, 1.0)
    else:
        t = np.zeros((y1 - y0, x1 - x0))
    ex, ey = px - t * d[0], py - t * d[1]
    mask[y0:y1, x0:x1] |= ex * ex + ey * ey <= radius * radius


def _reference_preserve_mask(
    height: int,
    width: int,
    contact: tuple[float, float] | None,
    corridor: NDArray[np.float64],
    config: FoveationConfig,
) -> NDArray[np.bool_]:
    """Eq. 2 as it was computed before vectorisation: one capsule at a time."""
    mask = np.zeros((height, width), dtype=np.bool_)
    r_c, r_gamma, r_m = config.radii_px(height, width)
    if contact is not None:
        center = np.asarray(contact, dtype=np.float64)
        if np.all(np.isfinite(center)) and np.all(np.abs(center) <= 1e12):
            _reference_disk(mask, center, r_c + r_m)
    points = np.asarray(corridor, dtype=np.float64).reshape(-1, 2)
    keep = np.all(np.isfinite(points), axis=1)
    keep[keep] = np.all(np.abs(points[keep]) <= 1e12, axis=1)
    points = points[keep]
    if len(points) == 1:
        _reference_disk(mask, points[0], r_gamma + r_m)
    for a, b in itertools.pairwise(points):
        _reference_capsule(mask, a, b, r_gamma + r_m)
    return mask


_coordinate = st.one_of(
    st.floats(-40.0, 170.0, allow_nan=False),
    st.integers(-40, 170).map(float),  # pixel centres and half pixels: exact ties
    st.integers(-80, 340).map(lambda v: v / 2.0),
    st.sampled_from([math.nan, math.inf, 1e11, -1e11]),
)


@st.composite
def _corridors(draw: st.DrawFn) -> NDArray[np.float64]:
    """Polylines with repeated points (a resting tcp), tiny steps and far or missing points."""
    points: list[tuple[float, float]] = []
    for _ in range(draw(st.integers(0, 12))):
        choice = draw(st.integers(0, 4))
        if points and choice == 0:
            points.append(points[-1])  # the tcp did not move
        elif points and choice == 1:
            x, y = points[-1]
            step = draw(st.floats(-1e-6, 1e-6))
            points.append((x + step, y - step))  # a nearly parallel, nearly empty segment
        else:
            points.append((draw(_coordinate), draw(_coordinate)))
    return np.array(points, dtype=np.float64).reshape(-1, 2)


@given(
    st.integers(1, 96),
    st.integers(1, 96),
    st.one_of(st.none(), st.tuples(_coordinate, _coordinate)),
    _corridors(),
    st.floats(0.0, 0.3),
    st.floats(0.0, 0.3),
    st.floats(0.0, 0.1),
)
def test_vectorised_preserve_mask_equals_the_per_segment_one(
    height: int,
    width: int,
    contact: tuple[float, float] | None,
    corridor: NDArray[np.float64],
    contact_radius: float,
    corridor_radius: float,
    margin: float,
) -> None:
    config = FoveationConfig(
        contact_radius=contact_radius, corridor_radius=corridor_radius, margin=margin
    )
    expected = _reference_preserve_mask(height, width, contact, corridor, config)
    np.testing.assert_array_equal(preserve_mask(height, width, contact, corridor, config), expected)
    both, corridor_only = preserve_masks(height, width, contact, corridor, config)
    np.testing.assert_array_equal(both, expected)
    np.testing.assert_array_equal(
        corridor_only, _reference_preserve_mask(height, width, None, corridor, config)
    )


@pytest.mark.parametrize("seed", range(6))
def test_vectorised_preserve_mask_equals_the_per_segment_one_on_tcp_paths(seed: int) -> None:
    """Corridors as the reference projects them: c_t then a short, smooth path (every branch:
    union box, box by box, disk pixels skipped or not)."""
    rng = np.random.default_rng(seed)
    for _ in range(40):
        size = int(rng.choice([64, 128]))
        start = rng.uniform(-10, size + 10, 2)
        steps = rng.normal(0.0, float(rng.choice([0.0, 0.5, 3.0, 15.0])), (10, 2))
        corridor = np.vstack([start, start + np.cumsum(steps, axis=0)])
        contact = (float(start[0]), float(start[1]))
        expected = _reference_preserve_mask(size, size, contact, corridor, CONFIG)
        np.testing.assert_array_equal(
            preserve_mask(size, size, contact, corridor, CONFIG), expected
        )


@given(
    st.sampled_from([24, 64, 128]),
    st.tuples(st.integers(-8, 136).map(lambda v: v / 2.0), st.integers(-8, 136).map(float)),
    st.lists(
        st.tuples(
            st.floats(0.0, 2 * math.pi), st.sampled_from([-0.3, -1e-3, -1e-6, 0.0, 1e-6, 1e-3, 0.3])
        ),
        min_size=1,
        max_size=10,
    ),
    st.floats(0.05, 0.3),
    st.floats(0.0, 0.2),
)
def test_a_corridor_at_the_contact_disks_inner_edge_paints_as_the_per_segment_one(
    size: int,
    contact: tuple[float, float],
    polar: list[tuple[float, float]],
    contact_radius: float,
    corridor_radius: float,
) -> None:
    """A corridor whose capsules just fit inside the contact disk is not painted (the disk
    holds every pixel it would set); just outside, or on the edge, it is painted."""
    config = FoveationConfig(
        contact_radius=contact_radius, corridor_radius=corridor_radius, margin=0.04
    )
    r_c, r_gamma, r_m = config.radii_px(size, size)
    reach = (r_c + r_m) - (r_gamma + r_m)
    corridor = np.array(
        [
            (contact[0] + (reach + delta) * math.cos(a), contact[1] + (reach + delta) * math.sin(a))
            for a, delta in polar
        ]
    )
    expected = _reference_preserve_mask(size, size, contact, corridor, config)
    np.testing.assert_array_equal(preserve_mask(size, size, contact, corridor, config), expected)


def test_background_advance_then_level_is_update() -> None:
    rng = np.random.default_rng(3)
    stepped, updated = BackgroundMask(CONFIG), BackgroundMask(CONFIG)
    ema: NDArray[np.float64] | None = None
    for _ in range(6):
        mask = rng.random((24, 32)) < 0.3
        stepped.advance(mask)
        np.testing.assert_array_equal(stepped.level(), updated.update(mask))
        target = (~mask).astype(np.float64)
        ema = target if ema is None else ema + CONFIG.background_ema_rate * (target - ema)
        np.testing.assert_array_equal(stepped.ema, ema)  # the in-place EMA is the formula's
    with pytest.raises(ValueError, match="advanced"):
        BackgroundMask(CONFIG).level()
