"""The closed loop of one simulated episode, shared by ``actfovea simulate`` and the benchmarks.

Each control tick: render -> disturb the observation (what the policy and the log see) ->
query the policy every ``replan_steps`` -> disturb the chunk (drift) -> execute the chunk's next
action. The executed chunk is rounded to float32 first, because that is what a log's
Float32MultiArray / JointTrajectory records, so a recorded episode replays exactly.

The loop never writes files; a recorder observes it through ``on_tick``.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Mapping
from dataclasses import dataclass

import numpy as np

from actfovea_replay.disturb import Disturber, GroundTruth
from actfovea_replay.model.messages import FloatArray
from actfovea_replay.model.observation import Observation, Policy
from actfovea_replay.model.policy import LIBERO_GRIPPER_INDEX
from actfovea_replay.sim.env import TabletopEnv

# The gripper command (negative = open) is kept while paused / gates drift's phase.
GRIPPER_INDEX = LIBERO_GRIPPER_INDEX


@dataclass(frozen=True, slots=True, kw_only=True, eq=False)
class Tick:
    """One control step as the loop ran it.

    ``raw`` is what the cameras rendered, ``shown`` what the policy (and a log) saw after the
    observation disturbance, with image stamps in absolute ns. ``chunk`` is set on query ticks:
    the executed (drifted, float32-rounded) chunk, whose row ``step - query_step`` is ``action``.
    """

    step: int
    capture_ns: int
    raw: Observation
    shown: Observation
    changed: Mapping[str, bool]
    chunk: FloatArray | None
    query_step: int
    action: FloatArray


@dataclass(frozen=True, slots=True, kw_only=True)
class LoopOutcome:
    """How the episode ended and what was disturbed."""

    success: bool
    steps: int
    ground_truth: GroundTruth


def run_closed_loop(
    env: TabletopEnv,
    policy: Policy,
    disturber: Disturber,
    *,
    replan_steps: int,
    t0_ns: int = 0,
    frame_log_latency_ns: int = 0,
    on_start: Callable[[Observation], None] | None = None,
    on_tick: Callable[[Tick], None] | None = None,
) -> LoopOutcome:
    """Run one episode from ``env.reset()`` until success or the step limit."""
    observation = env.reset()
    policy.reset()
    if on_start is not None:
        on_start(observation)
    chunk: FloatArray | None = None
    query_step = 0
    step = 0
    success = False
    while True:
        capture_ns = t0_ns + env.time_ns
        shown, changed = disturb_observation(
            disturber, step, observation, capture_ns, capture_ns + frame_log_latency_ns
        )
        new_chunk = None
        if chunk is None or step - query_step >= replan_steps:
            predicted = np.asarray(policy.infer(shown), dtype=np.float64)
            gripper_open = bool(predicted[0, GRIPPER_INDEX] < 0)
            drifted = disturber.chunk.process(step, predicted, gripper_open=gripper_open)
            chunk = new_chunk = np.asarray(drifted, dtype=np.float32).astype(np.float64)
            query_step = step
        action: FloatArray = chunk[step - query_step]
        if on_tick is not None:
            on_tick(
                Tick(
                    step=step,
                    capture_ns=capture_ns,
                    raw=observation,
                    shown=shown,
                    changed=changed,
                    chunk=new_chunk,
                    query_step=query_step,
                    action=action,
                )
            )
        result = env.step(action)
        step += 1
        observation, success = result.observation, result.success
        if result.done:
            break
    return LoopOutcome(success=success, steps=step, ground_truth=disturber.ground_truth())


def disturb_observation(
    disturber: Disturber, step: int, observation: Observation, capture_ns: int, log_ns: int
) -> tuple[Observation, dict[str, bool]]:
    """The observation after the frame-level disturbance; ``log_ns`` goes into the truth."""
    images = {}
    stamps = {}
    changed = {}
    for view, rgb in observation.images.items():
        images[view], stamps[view], changed[view] = disturber.observation.process(
            step, view, rgb, capture_ns, log_ns=log_ns
        )
    shown = dataclasses.replace(observation, t_ns=capture_ns, images=images, image_stamps_ns=stamps)
    return shown, changed
