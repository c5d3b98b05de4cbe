"""The methods a closed-loop evaluation compares, as controllers of the guarded loop.

A controller turns each assembled :class:`~actfovea_replay.model.episode.Step` into the action
to execute (and reports the chunk in force), from what a log would hold:

* ``base`` — the policy alone: queried every replanning period, its chunk executed as is;
* ``clip-smooth`` — the base loop with Action Clip/Smoothing on every action;
* ``short-horizon`` — the policy queried every ``baselines.short_horizon_steps`` actions;
* ``timestamp-hold`` — the base loop that holds while a frame is too old or repeats exactly;
* ``actfovea`` — the safeguard (:class:`~actfovea_replay.safeguard.core.Safeguard`);
* ``actfovea-without-<component>`` — the safeguard with one component off (``--ablate``);
* ``actfovea-fovea-<variant>`` — the safeguard with a contact-only or static fovea (``--fovea``).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from actfovea_replay.config import ActFoveaConfig
from actfovea_replay.model.episode import Step
from actfovea_replay.model.observation import Policy
from actfovea_replay.monitor.context import MonitorContext
from actfovea_replay.safeguard.baselines import (
    ClipSmoothing,
    hold_action,
    short_horizon,
    timestamp_hold,
)
from actfovea_replay.safeguard.core import ABLATIONS, FOVEA_VARIANTS, Ablation, Safeguard
from actfovea_replay.safeguard.policies import LivePolicy, observation_from_step

FloatArray = NDArray[np.float64]
Act = Callable[[Step], tuple[FloatArray, FloatArray | None, int]]

METHODS = ("base", "actfovea", "clip-smooth", "short-horizon", "timestamp-hold")
#: ``actfovea-without-<component>`` runs the safeguard with one component off (--ablate).
ABLATED_PREFIX = "actfovea-without-"
#: ``actfovea-fovea-<variant>`` runs it with another foveated region (--fovea).
FOVEA_PREFIX = "actfovea-fovea-"


def is_method(name: str) -> bool:
    """A known method, the safeguard without one of :data:`ABLATIONS`, or with one of
    :data:`FOVEA_VARIANTS`."""
    if name in METHODS:
        return True
    if name.startswith(ABLATED_PREFIX):
        return name.removeprefix(ABLATED_PREFIX) in ABLATIONS
    return name.startswith(FOVEA_PREFIX) and name.removeprefix(FOVEA_PREFIX) in FOVEA_VARIANTS


@dataclass(slots=True)
class _Replanner:
    """Queries ``policy`` every ``period`` steps and walks through its chunk."""

    policy: Policy
    period: int
    instruction: str
    chunk: FloatArray | None = None
    query: int = 0

    def next(self, step: Step) -> tuple[FloatArray, FloatArray, int]:
        if self.chunk is None or step.index - self.query >= min(self.period, len(self.chunk)):
            images = {view: image.rgb() for view, image in step.images.items() if image}
            observation = observation_from_step(step, images, self.instruction)
            self.chunk = np.asarray(self.policy.infer(observation), dtype=np.float64)
            self.query = step.index
        return self.chunk[step.index - self.query], self.chunk, self.query


def _images_repeated(step: Step, previous: Mapping[str, bytes]) -> dict[str, bool]:
    return {
        view: image is not None and previous.get(view) == image.data
        for view, image in step.images.items()
    }


def make_controller(
    method: str,
    *,
    policy: Policy,
    context: MonitorContext,
    config: ActFoveaConfig,
    instruction: str,
    replan_steps: int,
) -> tuple[Act, Safeguard | None]:
    """The controller of ``method`` (and the safeguard behind it, for ``actfovea``)."""
    baselines = config.baselines
    gripper = context.policy.gripper_index if context.policy.gripper_index is not None else 6
    if method == "actfovea" or method.startswith((ABLATED_PREFIX, FOVEA_PREFIX)):
        ablation = Ablation()
        if method.startswith(ABLATED_PREFIX):
            ablation = Ablation.without([method.removeprefix(ABLATED_PREFIX)])
        fovea = "dynamic"
        if method.startswith(FOVEA_PREFIX):
            fovea = method.removeprefix(FOVEA_PREFIX)
        safeguard = Safeguard(
            context,
            LivePolicy(policy, "stub"),
            config,
            instruction=instruction,
            ablation=ablation,
            fovea=fovea,
        )

        def guarded(step: Step) -> tuple[FloatArray, FloatArray | None, int]:
            out = safeguard.step(step)
            safeguard.monitor.record_executed(out.action)
            chunk, query = safeguard.chunk_in_force
            return out.action, chunk, query

        return guarded, safeguard
    period = baselines.short_horizon_steps if method == "short-horizon" else replan_steps
    replanner = _Replanner(policy=policy, period=period, instruction=instruction)
    if method in ("base", "short-horizon"):
        if method == "short-horizon":

            def prefix(step: Step) -> tuple[FloatArray, FloatArray | None, int]:
                action, chunk, query = replanner.next(step)
                return action, short_horizon(chunk, baselines), query

            return prefix, None
        return replanner.next, None
    if method == "clip-smooth":
        smoother = ClipSmoothing(baselines, gripper)

        def smooth(step: Step) -> tuple[FloatArray, FloatArray | None, int]:
            action, chunk, query = replanner.next(step)
            return smoother(action), chunk, query

        return smooth, None
    if method == "timestamp-hold":
        previous_frames: dict[str, bytes] = {}
        last: list[FloatArray] = []

        def watchdog(step: Step) -> tuple[FloatArray, FloatArray | None, int]:
            stamps = {
                view: int(image.stamps.header_ns or image.stamps.log_ns)
                for view, image in step.images.items()
                if image is not None
            }
            repeated = _images_repeated(step, previous_frames)
            previous_frames.update(
                {view: image.data for view, image in step.images.items() if image is not None}
            )
            if timestamp_hold(
                t_ns=step.t_ns, image_stamps_ns=stamps, repeated=repeated, config=baselines
            ):
                action = hold_action(last[-1] if last else None, 7, gripper)
                replanner.chunk = None  # re-query once the frames are fresh again
                last.append(action)
                return action, None, step.index
            action, chunk, query = replanner.next(step)
            last.append(action)
            return action, chunk, query

        return watchdog, None
    msg = f"unknown method {method!r}: expected one of {', '.join(METHODS)}"
    raise ValueError(msg)
