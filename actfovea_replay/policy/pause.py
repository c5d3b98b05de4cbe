"""A wrapper that makes any policy hold still for a while: a legitimate static period.

Real policies stop to wait (for a grasp to settle, for a person, for a door to open). During such
a pause the robot is still and the camera frames are fresh but nearly identical, which a naive
freeze detector mistakes for frozen-observation replay. :class:`PausingPolicy` produces exactly
that situation on demand, so detectors can be tested against it.
"""

from __future__ import annotations

import numpy as np

from actfovea_replay.errors import UsageError
from actfovea_replay.model.messages import FloatArray
from actfovea_replay.model.observation import Observation, Policy
from actfovea_replay.model.policy import LIBERO_GRIPPER_INDEX

# The gripper command (negative = open) is kept while paused / gates drift's phase.
GRIPPER_INDEX = LIBERO_GRIPPER_INDEX


class PausingPolicy:
    """``policy``, except that queries at steps in [``start_step``, ``start_step + steps``) return
    a zero-motion chunk that keeps the last gripper command (the robot holds still).
    """

    def __init__(self, policy: Policy, *, start_step: int, steps: int) -> None:
        if start_step < 0 or steps < 1:
            msg = f"pause needs start_step >= 0 and steps >= 1, got {start_step} and {steps}"
            raise UsageError(msg)
        self._policy = policy
        self.start_step = start_step
        self.steps = steps
        self._gripper = -1.0

    @property
    def horizon(self) -> int:
        """The wrapped policy's horizon."""
        return self._policy.horizon

    def reset(self) -> None:
        """Reset the wrapped policy."""
        self._policy.reset()
        self._gripper = -1.0

    def paused(self, step: int) -> bool:
        """True while ``step`` is inside the pause."""
        return self.start_step <= step < self.start_step + self.steps

    def infer(self, observation: Observation) -> FloatArray:
        """A hold chunk inside the pause, else the wrapped policy's chunk (H, 7)."""
        if self.paused(observation.step):
            chunk = np.zeros((self.horizon, 7))
            chunk[:, GRIPPER_INDEX] = self._gripper
            return chunk
        chunk = np.asarray(self._policy.infer(observation), dtype=np.float64)
        self._gripper = float(chunk[0, GRIPPER_INDEX])
        return chunk
