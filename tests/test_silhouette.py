"""The robot's silhouette along its kinematic chain and its radius fitted to the log (pure)."""

from __future__ import annotations

import math
from xml.sax.saxutils import quoteattr

import cv2
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from numpy.typing import NDArray

from actfovea_replay.config import ActFoveaConfig
from actfovea_replay.monitor.overlay import (
    FIT_SAMPLE_PIXELS,
    SilhouetteFit,
    covered_by_scales,
    localized,
    shown_motion,
    silhouette_mask,
)
from actfovea_replay.monitor.silhouette import (
    DEFAULT_LINK_RADIUS_M,
    JointSegment,
    capsule_endpoints_world,
    chain_capsules,
    chain_reach_m,
    robot_capsules,
)

OVERLAY = ActFoveaConfig().overlay

#: A URDF whose links carry nothing but 2 cm placeholder boxes, as many logged ones do.
PLACEHOLDER_URDF = """<robot name="arm">
  <link name="base"><visual><geometry><box size="0.02 0.02 0.02"/></geometry></visual></link>
  <link name="upper"><visual><geometry><box size="0.02 0.02 0.02"/></geometry></visual></link>
  <link name="fore"/>
  <link name="tcp"/>
</robot>"""


def _segments(offsets: list[tuple[float, float, float]]) -> tuple[JointSegment, ...]:
    names = [f"l{i}" for i in range(len(offsets) + 1)]
    return tuple(
        JointSegment(parent=names[i], child=names[i + 1], offset_m=np.array(offset))
        for i, offset in enumerate(offsets)
    )


def test_each_joint_becomes_a_capsule_from_its_parent_origin_to_its_child() -> None:
    segments = _segments([(0.0, 0.0, 0.3), (0.4, 0.0, 0.0), (0.0, 0.0, 0.0)])
    links = ("l0", "l1", "l2", "l3")
    capsules = chain_capsules(segments, links, links, 0.05)
    # The zero offset (a flange at its parent's origin) adds nothing.
    assert [c.link for c in capsules] == ["l0", "l1"]
    assert np.allclose(capsules[0].a, 0.0) and np.allclose(capsules[0].b, [0.0, 0.0, 0.3])
    assert all(c.radius == 0.05 for c in capsules)
    assert chain_reach_m(segments, links) == pytest.approx(0.7)


def test_a_joint_off_the_tcp_chain_is_at_most_half_as_thick_as_it_is_long() -> None:
    finger = JointSegment(parent="hand", child="finger", offset_m=np.array([0.0, 0.04, 0.0]))
    arm = JointSegment(parent="base", child="hand", offset_m=np.array([0.0, 0.0, 0.5]))
    links = ("base", "hand", "finger")
    capsules = chain_capsules((arm, finger), links, ("base", "hand"), 0.06)
    radii = {c.link: c.radius for c in capsules}
    assert radii == {"base": 0.06, "hand": pytest.approx(0.02)}
    # Links the kinematics do not pose have no capsule.
    assert chain_capsules((arm, finger), ("base",), ("base",), 0.06) == ()


def test_placeholder_geometry_does_not_replace_the_chain() -> None:
    links = ("base", "upper", "fore", "tcp")
    joints = (
        JointSegment(parent="base", child="upper", offset_m=np.array([0.0, 0.0, 0.3])),
        JointSegment(parent="upper", child="fore", offset_m=np.array([0.3, 0.0, 0.0])),
        JointSegment(parent="fore", child="tcp", offset_m=np.array([0.1, 0.0, 0.0])),
    )
    chain = chain_capsules(joints, links, links, 0.03)
    capsules = robot_capsules(PLACEHOLDER_URDF, links, chain)
    radii = sorted(round(c.radius, 4) for c in capsules)
    # The two boxes and the chain's three capsules; no guessed sphere for the links without
    # geometry of their own.
    assert radii == [0.0141, 0.0141, 0.03, 0.03, 0.03]
    # Without a chain (a URDF without joints) a link without geometry gets the default sphere.
    alone = robot_capsules(PLACEHOLDER_URDF, ("base", "fore"))
    assert [round(c.radius, 4) for c in alone] == [0.0141, DEFAULT_LINK_RADIUS_M]
    # Unparsable XML: spheres, never an error.
    assert all(c.radius == DEFAULT_LINK_RADIUS_M for c in robot_capsules("<robot", ("base",)))


offsets = st.lists(
    st.tuples(*(st.floats(-0.5, 0.5, allow_nan=False) for _ in range(3))), min_size=1, max_size=6
)


@given(offsets=offsets, fraction=st.floats(0.0, 1.0))
def test_the_chain_covers_every_point_between_its_joint_origins(
    offsets: list[tuple[float, float, float]], fraction: float
) -> None:
    # Posed by translations only, each link's origin is the sum of the offsets before it; any
    # point between two consecutive origins lies within the capsule of that joint.
    segments = _segments(offsets)
    links = tuple(f"l{i}" for i in range(len(offsets) + 1))
    radius = 0.04
    capsules = chain_capsules(segments, links, links, radius)
    origins = np.vstack([np.zeros(3), np.cumsum(np.array(offsets), axis=0)])
    poses = {}
    for name, origin in zip(links, origins, strict=True):
        pose = np.eye(4)
        pose[:3, 3] = origin
        poses[name] = pose
    starts, ends, radii = capsule_endpoints_world(capsules, poses)
    for index in range(len(offsets)):
        point = origins[index] + fraction * (origins[index + 1] - origins[index])
        axis = ends - starts
        t = np.clip(
            np.einsum("ij,ij->i", point - starts, axis) / np.maximum((axis * axis).sum(1), 1e-12),
            0.0,
            1.0,
        )
        distance = np.linalg.norm(starts + t[:, None] * axis - point, axis=1)
        assert (
            distance.size == 0
            or bool((distance <= radii + 1e-9).any())
            or np.allclose(origins[index], origins[index + 1], atol=1e-4)
        )


def _band(size: int, capsule: NDArray[np.float64], radius: float) -> NDArray[np.bool_]:
    wide = capsule.copy()
    wide[:, 4] = radius
    return silhouette_mask((size, size), wide, 0.0)


def test_the_fit_widens_the_silhouette_to_the_robot_s_own_change() -> None:
    # The capsule says 3 px; the robot's moving pixels reach 6 px from its axis.
    capsule = np.array([[20.0, 32.0, 44.0, 32.0, 3.0]])
    fit = SilhouetteFit(OVERLAY)
    for _ in range(OVERLAY.silhouette_fit_frames - 1):
        fit.add(_band(64, capsule, 6.0), capsule, 0.0)
    assert fit.scale == 1.0  # not enough frames yet
    fit.add(_band(64, capsule, 6.0), capsule, 0.0)
    # Within a step of the multiplier grid (painted pixels reach past the radius by rounding).
    step = (OVERLAY.silhouette_max_scale - 1.0) / (OVERLAY.silhouette_scale_steps - 1)
    assert 2.0 - step <= fit.scale <= 2.0 + step
    exact = SilhouetteFit(OVERLAY)
    for _ in range(OVERLAY.silhouette_fit_frames):
        exact.add(_band(64, capsule, 3.0), capsule, 0.0)
    assert exact.scale <= 1.0 + step


def test_a_one_frame_event_does_not_widen_the_silhouette() -> None:
    capsule = np.array([[20.0, 32.0, 44.0, 32.0, 3.0]])
    fit = SilhouetteFit(OVERLAY)
    for _ in range(40):
        fit.add(_band(64, capsule, 3.0), capsule, 0.0)
    # A pattern appears next to the arm in one frame.
    event = _band(64, capsule, 3.0)
    before = fit.scale
    event[36:42, 25:40] = True
    fit.add(event, capsule, 0.0)
    assert fit.scale == before


def test_a_large_pattern_appearing_while_the_fit_starts_does_not_widen_the_silhouette() -> None:
    # A pattern of many pixels next to the arm appears among the first moving frames: summed
    # over frames its pixels outweighed the arm's own change; as one frame's vote they do not.
    capsule = np.array([[20.0, 32.0, 44.0, 32.0, 3.0]])
    fit = SilhouetteFit(OVERLAY)
    for index in range(OVERLAY.silhouette_fit_frames):
        changed = _band(64, capsule, 3.0)
        if index == 1:
            changed[36:44, 16:48] = True  # 256 px within the widest silhouette
        fit.add(changed, capsule, 0.0)
    step = (OVERLAY.silhouette_max_scale - 1.0) / (OVERLAY.silhouette_scale_steps - 1)
    assert fit.scale <= 1.0 + step


def test_a_frame_with_no_change_near_the_robot_does_not_vote() -> None:
    capsule = np.array([[20.0, 32.0, 44.0, 32.0, 3.0]])
    fit = SilhouetteFit(OVERLAY)
    far = np.zeros((64, 64), bool)
    far[0:2, 0:2] = True  # outside the widest silhouette
    for _ in range(3 * OVERLAY.silhouette_fit_frames):
        fit.add(far, capsule, 0.0)
    assert fit.scale == 1.0


def test_a_region_grown_over_most_of_the_image_is_not_localized() -> None:
    assert localized((10, 10, 40, 40), (128, 128), OVERLAY)
    assert not localized((0, 0, 128, 128), (128, 128), OVERLAY)


def test_the_motion_a_lagging_frame_shows_is_the_largest_of_the_lag_window() -> None:
    recent = [3.0, float("nan"), 0.0, 0.0]
    assert shown_motion(recent, 1) == 0.0
    assert shown_motion(recent, 4) == 3.0
    assert np.isnan(shown_motion([], 2))
    assert np.isnan(shown_motion([float("nan")], 1))


@given(text=st.text(max_size=12))
def test_geometry_that_is_not_numbers_is_left_out(text: str) -> None:
    # A damaged or hostile URDF attribute never raises: that geometry says nothing.
    urdf = (
        '<robot name="r"><link name="base"><visual><origin xyz="0 0 0" rpy="0 0 0"/>'
        '<geometry><box size="{0}"/></geometry></visual>'
        '<visual><geometry><sphere radius="{0}"/></geometry></visual></link></robot>'
    )
    document = urdf.replace('"{0}"', quoteattr(text))
    capsules = robot_capsules(document, ("base",))
    assert all(np.isfinite(c.radius) and np.isfinite(c.a).all() for c in capsules)


def _covered_reference(
    changed: NDArray[np.bool_],
    capsules: NDArray[np.float64],
    margin: float,
    scales: NDArray[np.float64],
) -> NDArray[np.int64]:
    """covered_by_scales written out: every sampled pixel against every scale."""
    ys, xs = np.nonzero(changed)
    stride = max(1, -(-xs.size // FIT_SAMPLE_PIXELS))
    ys, xs = ys[::stride], xs[::stride]
    counts = np.zeros(scales.shape[0], np.int64)
    for x, y in zip(xs.tolist(), ys.tolist(), strict=True):
        need = math.inf
        for x0, y0, x1, y1, r in capsules.tolist():
            ax, ay = x1 - x0, y1 - y0
            length = max(ax * ax + ay * ay, 1e-12)
            t = min(1.0, max(0.0, ((x - x0) * ax + (y - y0) * ay) / length))
            distance = math.hypot(x - (x0 + t * ax), y - (y0 + t * ay))
            need = min(need, (distance - margin - 0.5) / max(r, 0.5))
        counts += stride * (need <= scales)
    return counts


@given(
    seed=st.integers(0, 2**16),
    capsules=st.integers(1, 4),
    margin=st.floats(0.0, 3.0),
)
def test_the_coverage_per_scale_matches_its_written_out_definition(
    seed: int, capsules: int, margin: float
) -> None:
    rng = np.random.default_rng(seed)
    changed = rng.random((32, 32)) < 0.2
    rows = np.column_stack([rng.uniform(0, 32, (capsules, 4)), rng.uniform(0.5, 4, capsules)])
    scales = np.linspace(1.0, 3.0, 9)
    got = covered_by_scales(changed, rows, margin, scales)
    want = _covered_reference(changed, rows, margin, scales)
    # Distances near a scale's bound may round either way between the two formulas.
    assert np.abs(got - want).max() <= max(1, -(-int(changed.sum()) // FIT_SAMPLE_PIXELS)) * 2


@given(seed=st.integers(0, 2**16), capsules=st.integers(1, 6), margin=st.floats(0.0, 2.0))
def test_the_silhouette_draws_each_shared_disk_once_with_the_same_pixels(
    seed: int, capsules: int, margin: float
) -> None:
    rng = np.random.default_rng(seed)
    # A chain: each capsule starts where the previous one ended.
    joints = rng.uniform(-8, 72, (capsules + 1, 2))
    rows = np.column_stack([joints[:-1], joints[1:], rng.uniform(0.0, 5.0, capsules)])
    reference = np.zeros((64, 64), np.uint8)
    ends = np.rint(rows[:, :4]).astype(np.int64).tolist()
    radii = np.maximum(np.rint(rows[:, 4] + margin), 1.0).astype(np.int64).tolist()
    for (x0, y0, x1, y1), r in zip(ends, radii, strict=True):
        cv2.line(reference, (x0, y0), (x1, y1), 1, thickness=2 * r + 1)
        cv2.circle(reference, (x0, y0), r, 1, -1)
        cv2.circle(reference, (x1, y1), r, 1, -1)
    assert np.array_equal(silhouette_mask((64, 64), rows, margin), reference.astype(bool))
