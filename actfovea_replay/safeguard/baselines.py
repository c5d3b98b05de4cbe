"""The paper's training-free runtime baselines (pure): what ActFovea is compared against.

* **Action Clip/Smoothing** (:class:`ClipSmoothing`): a fixed exponential smoothing of the
  motion dims across executed actions, then a clip to a fixed bound;
* **Fixed Short Horizon** (:func:`short_horizon`): only the first few actions of every chunk
  are executed before the policy is queried again;
* **Timestamp-Only Hold** (:func:`timestamp_hold`): hold whenever a camera's newest frame is
  too old or repeats the previous one exactly, as a frame-age watchdog would.

Their parameters (:class:`~actfovea_replay.settings.safeguard.BaselineConfig`) are fixed before
ActFovea is tuned, so the comparison does not favour the method.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
from numpy.typing import NDArray

from actfovea_replay.settings.safeguard import BaselineConfig

FloatArray = NDArray[np.float64]


class ClipSmoothing:
    """Exponential smoothing then clipping of every action's motion dims (the gripper is left
    as the policy gave it)."""

    def __init__(self, config: BaselineConfig, gripper_dim: int) -> None:
        self.config = config
        self.gripper_dim = gripper_dim
        self._state: FloatArray | None = None

    def reset(self) -> None:
        """A new episode."""
        self._state = None

    def __call__(self, action: FloatArray) -> FloatArray:
        """The smoothed, clipped action to execute instead of ``action``."""
        array = np.asarray(action, dtype=np.float64)
        width = array.shape[0]
        motion = [d for d in range(width) if d != self.gripper_dim % width]
        weight = self.config.smoothing_weight
        state = (
            array[motion]
            if self._state is None
            else (weight * array[motion] + (1.0 - weight) * self._state)
        )
        self._state = state
        out = array.copy()
        out[motion] = np.clip(state, -self.config.clip_limit, self.config.clip_limit)
        return out


def short_horizon(chunk: FloatArray, config: BaselineConfig) -> FloatArray:
    """The prefix of ``chunk`` the fixed short horizon executes before re-querying."""
    return np.asarray(chunk, dtype=np.float64)[: config.short_horizon_steps].copy()


def timestamp_hold(
    *,
    t_ns: int,
    image_stamps_ns: Mapping[str, int],
    repeated: Mapping[str, bool],
    config: BaselineConfig,
) -> bool:
    """Whether the timestamp-only rule holds at control time ``t_ns``: some camera's newest frame
    is older than ``max_frame_age_ms`` (by its header stamp), or repeats the previous frame's
    pixels exactly (``hold_on_repeated_image``)."""
    limit_ns = config.max_frame_age_ms * 1e6
    if any(t_ns - stamp > limit_ns for stamp in image_stamps_ns.values()):
        return True
    return config.hold_on_repeated_image and any(repeated.values())


def hold_action(previous: FloatArray | None, width: int, gripper_dim: int) -> FloatArray:
    """Zero motion with the previous gripper command (zero without one)."""
    action = np.zeros(width, dtype=np.float64)
    if previous is not None and previous.shape == (width,):
        action[gripper_dim % width] = previous[gripper_dim % width]
    return action
