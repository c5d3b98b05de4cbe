"""The observation-action interface every policy in this project shares (paper Eq. 1).

A policy maps an observation o_t (camera images, proprioception, instruction) to an action chunk
A_t = [a_{t,0}, ..., a_{t,H-1}] of LIBERO-style 7-D actions [dx, dy, dz, drx, dry, drz, gripper]:
position deltas in units of ``position_scale_m`` per step in the robot base frame, rotation deltas
(axis-angle) in units of ``rotation_scale_rad``, gripper -1 open / +1 closed.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

from actfovea_replay.model.messages import FloatArray, UInt8Array


@dataclass(frozen=True, slots=True, kw_only=True, eq=False)
class Observation:
    """What a policy sees at a query: o_t of the paper.

    ``images`` maps a camera view to an (H, W, 3) uint8 RGB frame; ``image_stamps_ns`` to that
    frame's header stamp. ``joint_positions`` follow ``joint_names`` (rad, or m for fingers).
    ``gripper_opening_m`` is the measured distance between the fingers. ``tcp_pose_base`` is the
    measured (4, 4) tcp pose in the robot base frame: proprioception, which a vision policy may use
    for the gripper state and safety limits but should not need to locate the gripper.
    ``executed_rows`` tells how the caller executed the policy's previous chunk, as the motion
    scale applied to each row executed, in order from row 0 (a safeguard may damp rows, stop
    early or hold in between). None: not told, so a policy assumes every step since its last
    query executed the next row unchanged, as a plain replanning client does.
    """

    step: int
    t_ns: int
    images: Mapping[str, UInt8Array]
    image_stamps_ns: Mapping[str, int]
    joint_names: tuple[str, ...]
    joint_positions: FloatArray
    gripper_opening_m: float
    tcp_pose_base: FloatArray
    instruction: str
    executed_rows: tuple[float, ...] | None = None


@runtime_checkable
class Policy(Protocol):
    """A policy queried at its observation-action interface."""

    @property
    def horizon(self) -> int:
        """H, the number of actions in each predicted chunk."""
        ...

    def reset(self) -> None:
        """Forget the previous episode."""
        ...

    def infer(self, observation: Observation) -> FloatArray:
        """The action chunk A_t of shape (H, 7) for ``observation``."""
        ...
