"""Policies the safeguard can query for a candidate observation (one protocol, several backends).

* :class:`RecordedPolicy` answers the raw candidate from the chunks in the log and refuses the
  counterfactual ones (:class:`Unanswerable`): what the policy would have said to a repaired
  image is not in the log.
* :class:`LivePolicy` wraps any :class:`~actfovea_replay.model.observation.Policy` (the simulator's
  stub, an openpi server client) and answers every candidate. A stateful policy is queried on a
  copy per candidate (:meth:`LivePolicy.fork`), and the chosen candidate's copy is kept, so trying
  candidates leaves no trace.

:func:`observation_from_step` builds the policy's observation o_t from what a log step holds.
"""

from __future__ import annotations

import copy
from collections.abc import Mapping
from typing import Protocol, runtime_checkable

import numpy as np
from numpy.typing import NDArray

from actfovea_replay.model.episode import Step
from actfovea_replay.model.observation import Observation, Policy
from actfovea_replay.safeguard.bank import CandidateKind

FloatArray = NDArray[np.float64]


class Unanswerable(Exception):  # noqa: N818 - reads as "this candidate is unanswerable"
    """The policy cannot answer this candidate (e.g. a recorded log for a repaired image)."""


@runtime_checkable
class CandidatePolicy(Protocol):
    """``answer(kind, observation, step) -> chunk (H, D)``, with forking for trial queries."""

    @property
    def name(self) -> str:
        """How reports name this policy (``recorded``, ``stub``, ``openpi://host:port``)."""
        ...

    def reset(self) -> None:
        """Forget the previous episode."""
        ...

    def answer(self, kind: CandidateKind, observation: Observation, step: Step) -> FloatArray:
        """The chunk for candidate ``kind``; raises :class:`Unanswerable` when it cannot."""
        ...

    def fork(self) -> CandidatePolicy:
        """A policy to try one candidate on, leaving this one as it is."""
        ...

    def adopt(self, fork: CandidatePolicy) -> None:
        """Continue from ``fork``'s state (the candidate that was chosen)."""
        ...


class RecordedPolicy:
    """Answers the raw candidate with the chunk in force in the log, from the current step on."""

    name = "recorded"

    def reset(self) -> None:
        """Stateless: nothing to forget."""

    def answer(self, kind: CandidateKind, observation: Observation, step: Step) -> FloatArray:
        """The rows of the log's chunk in force from ``step`` on (raw only)."""
        if kind is not CandidateKind.RAW:
            msg = f"the log holds no answer to the {kind.value} candidate"
            raise Unanswerable(msg)
        if step.chunk is None:
            msg = f"step {step.index} has no action chunk in force"
            raise Unanswerable(msg)
        actions = np.asarray(step.chunk.message.actions, dtype=np.float64)
        offset = step.index - step.chunk.query_step
        if not 0 <= offset < actions.shape[0]:
            msg = (
                f"step {step.index} is past the end of the chunk queried at {step.chunk.query_step}"
            )
            raise Unanswerable(msg)
        return np.array(actions[offset:], dtype=np.float64, copy=True)

    def fork(self) -> RecordedPolicy:
        """Stateless: itself."""
        return self

    def adopt(self, fork: CandidatePolicy) -> None:
        """Stateless: nothing to keep."""


class LivePolicy:
    """A :class:`Policy` queried on each candidate observation."""

    def __init__(self, policy: Policy, name: str) -> None:
        self._policy = policy
        self._name = name

    @property
    def name(self) -> str:
        """The name given at construction."""
        return self._name

    @property
    def policy(self) -> Policy:
        """The wrapped policy."""
        return self._policy

    def reset(self) -> None:
        """Reset the wrapped policy."""
        self._policy.reset()

    def answer(self, kind: CandidateKind, observation: Observation, step: Step) -> FloatArray:
        """``policy.infer(observation)`` (every candidate is answerable)."""
        del kind, step
        return np.asarray(self._policy.infer(observation), dtype=np.float64)

    def fork(self) -> LivePolicy:
        """A deep copy (the stub's phase machine and filters included)."""
        return LivePolicy(copy.deepcopy(self._policy), self._name)

    def adopt(self, fork: CandidatePolicy) -> None:
        """Take over ``fork``'s policy state."""
        if isinstance(fork, LivePolicy):
            self._policy = fork._policy


def _pose_matrix(position: FloatArray, orientation_xyzw: FloatArray) -> FloatArray:
    x, y, z, w = (float(v) for v in orientation_xyzw)
    norm = (x * x + y * y + z * z + w * w) ** 0.5 or 1.0
    x, y, z, w = x / norm, y / norm, z / norm, w / norm
    pose = np.eye(4)
    pose[:3, :3] = [
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ]
    pose[:3, 3] = np.asarray(position, dtype=np.float64)
    return pose


def observation_from_step(
    step: Step,
    images: Mapping[str, NDArray[np.uint8]],
    instruction: str,
    *,
    executed_rows: tuple[float, ...] | None = None,
) -> Observation:
    """o_t from a log step and the candidate's images: joint state, the tcp pose of ``ee_pose``
    (the base frame; identity when absent), the gripper opening as the sum of the joints named
    ``*finger*`` (0 without any), each image's header stamp; ``executed_rows`` as the caller
    gives it (:class:`~actfovea_replay.model.observation.Observation`)."""
    names: tuple[str, ...] = ()
    positions = np.zeros(0)
    if step.joint_state is not None:
        names = step.joint_state.names
        positions = np.asarray(step.joint_state.positions, dtype=np.float64)
    opening = float(sum(p for n, p in zip(names, positions, strict=False) if "finger" in n.lower()))
    pose = np.eye(4)
    if step.ee_pose is not None:
        pose = _pose_matrix(step.ee_pose.position, step.ee_pose.orientation_xyzw)
    stamps: dict[str, int] = {}
    for view in images:
        message = step.images.get(view)
        if message is not None:
            header = message.stamps.header_ns
            stamps[view] = int(header if header is not None else message.stamps.log_ns)
    return Observation(
        step=step.index,
        t_ns=step.t_ns,
        images=dict(images),
        image_stamps_ns=stamps,
        joint_names=names,
        joint_positions=positions,
        gripper_opening_m=opening,
        tcp_pose_base=pose,
        instruction=instruction,
        executed_rows=executed_rows,
    )
