"""The comparison by meaning of tests/log_meaning.py fails where the meaning changes."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
from log_meaning import (
    PIXEL_MEAN_LEVELS,
    PIXEL_OUTLIER_FRACTION,
    PIXEL_OUTLIER_LEVELS,
    field_differences,
    pixel_difference,
)


def _frame(seed: int = 0) -> np.ndarray:
    return np.random.default_rng(seed).integers(0, 256, size=(64, 64, 3), dtype=np.uint8)


def test_last_bit_pixel_noise_and_a_few_edge_pixels_pass() -> None:
    frame = _frame()
    assert pixel_difference(frame, frame.copy()) is None
    noisy = frame.astype(np.int16)
    noisy[::3] += 1  # a third of the rows one level up: mean 0.33
    noisy[0, : int(64 * 3 * PIXEL_OUTLIER_FRACTION)] += 40  # under 1 % far off (an edge moved)
    assert pixel_difference(np.clip(noisy, 0, 255).astype(np.uint8), frame) is None


def test_a_brighter_moved_or_resized_frame_fails() -> None:
    frame = np.full((64, 64, 3), 100, dtype=np.uint8)
    brighter = frame + np.uint8(int(PIXEL_MEAN_LEVELS) + 1)
    assert pixel_difference(brighter, frame) is not None
    textured = _frame()
    assert pixel_difference(np.roll(textured, 2, axis=1), textured) is not None
    spot = frame.copy()
    spot[:14, :14] = 100 + PIXEL_OUTLIER_LEVELS  # 4.8 % of the values far off, mean 0.4
    assert pixel_difference(spot, frame) is not None
    assert pixel_difference(frame[:32], frame) is not None


class Quaternion(SimpleNamespace):
    """Named like the decoded ROS type the comparison recognises."""


def test_quaternions_compare_up_to_sign_and_solved_floats_within_their_tolerance() -> None:
    schema = "geometry_msgs/msg/PoseStamped"
    q = Quaternion(x=0.9999, y=0.01, z=0.0, w=-0.01)
    flipped = Quaternion(x=-0.9999, y=-0.01, z=-0.0, w=0.01)
    assert field_differences(flipped, q, schema, "pose.orientation") == []
    turned = Quaternion(x=0.9999, y=0.015, z=0.0, w=-0.01)
    assert field_differences(turned, q, schema, "pose.orientation")
    # Joint positions within 1e-3 rad pass; a constant (calibration) needs 1e-9 relative.
    joints = "sensor_msgs/msg/JointState"
    assert field_differences([0.5 + 5e-4], [0.5], joints, "position") == []
    assert field_differences([0.5 + 5e-3], [0.5], joints, "position")
    assert field_differences([500.0 + 1e-5], [500.0], "sensor_msgs/msg/CameraInfo", "k")
    assert field_differences([3], [3], joints, "header.stamp.sec") == []
    assert field_differences(3, 4, joints, "header.stamp.sec")
