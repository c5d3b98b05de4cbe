"""Risk-adaptive execution and safe failure (paper Eq. 7): two-stage arbitration of a chunk.

The monitor stage maps the risk R_t and the router state to a mode (preserve, damp, shorten,
hold) with a scale lambda_mon and horizon h_mon; the verifier stage (Eq. 6,
:mod:`actfovea_replay.safeguard.verifier`) adds its caps lambda_ver and h_ver. Then

    a-hat_{t,i}^mot = lambda_mon * lambda_ver * a*_{t,i}^mot,  i < h_t,
    h_t = min(h_mon, h_ver),

an absent cap meaning unit scale and the full horizon (here the policy's replanning period).
Monitor hold and verifier safe failure override the rest and zero the motion. Recoverable
execution keeps the chunk's gripper command; a hold carries the previous gripper command
forward; safe failure (and a hold the freeze latch triggers) may prepend one clipped reverse
action. :class:`Executor` applies a committed plan one control step at a time and cuts it when
the risk rises inside the prefix.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass
from enum import StrEnum

import numpy as np
from numpy.typing import NDArray

from actfovea_replay.monitor.results import RouterState
from actfovea_replay.safeguard.verifier import VerifierMode
from actfovea_replay.settings.safeguard import ExecutorConfig

FloatArray = NDArray[np.float64]


class MonitorMode(StrEnum):
    """The monitor stage's modes, from least to most restrictive."""

    PRESERVE = "preserve"
    DAMP = "damp"
    SHORTEN = "shorten"
    HOLD = "hold"


_RESTRICTION = {mode: rank for rank, mode in enumerate(MonitorMode)}


@dataclass(frozen=True, slots=True, kw_only=True)
class MonitorDecision:
    """The monitor stage at one step: its mode, lambda_mon and h_mon (None: full horizon)."""

    mode: MonitorMode
    scale: float
    horizon: int | None
    # The freeze latch (unrecoverable evidence) caused the hold: safe failure may reverse.
    unrecoverable: bool = False


def monitor_decision(
    risk: float, state: RouterState, *, hold_latched: bool, config: ExecutorConfig
) -> MonitorDecision:
    """The monitor stage of Eq. 7 from R_t, the router state and the hold latch."""
    if state is RouterState.FREEZE or hold_latched:
        return MonitorDecision(mode=MonitorMode.HOLD, scale=0.0, horizon=0, unrecoverable=True)
    if (state is RouterState.UNKNOWN and config.hold_while_unknown) or risk >= config.hold_risk:
        return MonitorDecision(mode=MonitorMode.HOLD, scale=0.0, horizon=0)
    drift_bound = state is RouterState.DRIFT and config.drift_horizon_steps > 0
    if risk >= config.shorten_risk:
        horizon = config.shorten_horizon_steps
        if drift_bound:
            horizon = min(horizon, config.drift_horizon_steps)
        return MonitorDecision(mode=MonitorMode.SHORTEN, scale=config.damp_scale, horizon=horizon)
    scale = config.damp_scale if risk >= config.damp_risk else 1.0
    if drift_bound:
        # Drift grows along a chunk: only its first actions run before the policy replans.
        return MonitorDecision(
            mode=MonitorMode.SHORTEN, scale=scale, horizon=config.drift_horizon_steps
        )
    if risk >= config.damp_risk:
        return MonitorDecision(mode=MonitorMode.DAMP, scale=scale, horizon=None)
    return MonitorDecision(mode=MonitorMode.PRESERVE, scale=1.0, horizon=None)


@dataclass(frozen=True, slots=True, kw_only=True, eq=False)
class ExecutionPlan:
    """What the executor commits to after a query (or a guard chunk without one).

    ``actions`` (n, D) are executed one per control step, then the policy is queried again;
    ``horizon`` is h_t of Eq. 7 (actions taken from the chunk), ``reversed`` tells whether one
    reverse action was prepended. ``first_row`` is the chunk row the first action comes from
    (a plan may go on with the rest of a chunk); a holding plan executes no rows.
    """

    actions: FloatArray
    horizon: int
    monitor_scale: float
    verifier_scale: float
    monitor_mode: MonitorMode
    verifier_mode: VerifierMode | None
    holding: bool
    reversed: bool
    first_row: int = 0

    @property
    def rows(self) -> tuple[int | None, ...]:
        """The chunk row of each action (None: a hold or reverse action, not from the chunk)."""
        if self.holding:
            return (None,) * len(self.actions)
        return tuple(range(self.first_row, self.first_row + len(self.actions)))

    @property
    def scale(self) -> float:
        """lambda_mon x lambda_ver."""
        return self.monitor_scale * self.verifier_scale


def _hold_action(previous: FloatArray | None, width: int, gripper_dim: int) -> FloatArray:
    action = np.zeros(width, dtype=np.float64)
    if previous is not None and previous.shape == (width,):
        action[gripper_dim] = previous[gripper_dim]
    return action


def _reverse_action(
    previous: FloatArray | None,
    width: int,
    motion_dims: tuple[int, ...],
    gripper_dim: int,
    config: ExecutorConfig,
) -> FloatArray | None:
    if previous is None or previous.shape != (width,):
        return None
    dims = list(motion_dims)
    motion = -np.asarray(previous[dims], dtype=np.float64)
    norm = float(np.linalg.norm(motion))
    if norm < 1e-12:
        return None
    if norm > config.reverse_max_norm:
        motion *= config.reverse_max_norm / norm
    action = _hold_action(previous, width, gripper_dim)
    action[dims] = motion
    return action


def bounded_execution(
    chunk: FloatArray | None,
    *,
    monitor: MonitorDecision,
    verifier_mode: VerifierMode | None,
    verifier_scale: float,
    verifier_horizon: int | None,
    replan_steps: int,
    previous_action: FloatArray | None,
    motion_dims: tuple[int, ...],
    gripper_dim: int,
    width: int,
    config: ExecutorConfig,
    first_row: int = 0,
) -> ExecutionPlan:
    """Eq. 7 on one chunk (None: no query was made, e.g. under an unrecoverable hold).

    Holding (monitor hold, verifier safe failure, or no chunk) zeroes the motion and carries the
    previous gripper command for ``guard_chunk_steps`` steps, after one clipped reverse action
    when the failure is unrecoverable or the verifier chose safe failure
    (``reverse_on_safe_failure``). Otherwise the first h_t = min(h_mon, h_ver, replan_steps,
    len(chunk)) actions are executed with their motion dims scaled by lambda_mon x lambda_ver
    and every other dim (gripper, and any non-motion dim) as the policy gave them.
    """
    gripper = gripper_dim % width
    safe_failure = verifier_mode is VerifierMode.SAFE_FAILURE
    if chunk is None or monitor.mode is MonitorMode.HOLD or safe_failure:
        steps = [_hold_action(previous_action, width, gripper)] * config.guard_chunk_steps
        reverse = None
        if config.reverse_on_safe_failure and (monitor.unrecoverable or safe_failure):
            reverse = _reverse_action(previous_action, width, motion_dims, gripper, config)
        if reverse is not None:
            steps = [reverse, *steps[1:]]
        return ExecutionPlan(
            actions=np.stack(steps),
            horizon=0,
            monitor_scale=0.0 if monitor.mode is MonitorMode.HOLD else monitor.scale,
            verifier_scale=0.0 if safe_failure else verifier_scale,
            monitor_mode=monitor.mode,
            verifier_mode=verifier_mode,
            holding=True,
            reversed=reverse is not None,
        )
    array = np.asarray(chunk, dtype=np.float64)
    limits = [replan_steps, array.shape[0]]
    limits += [h for h in (monitor.horizon, verifier_horizon) if h is not None]
    horizon = max(1, min(limits))
    actions = np.array(array[:horizon], dtype=np.float64, copy=True)
    dims = [d % width for d in motion_dims]
    actions[:, dims] *= monitor.scale * verifier_scale
    return ExecutionPlan(
        actions=actions,
        horizon=horizon,
        monitor_scale=monitor.scale,
        verifier_scale=verifier_scale,
        monitor_mode=monitor.mode,
        verifier_mode=verifier_mode,
        holding=False,
        reversed=False,
        first_row=first_row,
    )


class Executor:
    """Runs committed plans one control step at a time (the executor acts at every step).

    :meth:`next_action` returns the next action of the committed plan, or None when the plan is
    used up and the policy must be queried again. A risk rise inside a committed prefix cuts
    it: a monitor decision more restrictive than the one the plan was made under drops the rest
    (the caller then queries, or holds).
    """

    def __init__(self) -> None:
        self._queue: deque[tuple[FloatArray, int | None]] = deque()
        self._committed_under: MonitorMode = MonitorMode.PRESERVE
        self._scale = 1.0
        self.last_action: FloatArray | None = None
        # The chunk row the last action came from and its motion scale (None: not from a row).
        self.last_row: int | None = None
        self.last_scale = 1.0

    def reset(self) -> None:
        """Forget the committed plan and the last action (a new episode)."""
        self._queue.clear()
        self._committed_under = MonitorMode.PRESERVE
        self._scale = 1.0
        self.last_action = None
        self.last_row = None

    @property
    def remaining(self) -> int:
        """Actions left in the committed plan."""
        return len(self._queue)

    def commit(self, plan: ExecutionPlan) -> None:
        """Replace whatever is left with ``plan``."""
        self._queue = deque(
            (np.asarray(action, dtype=np.float64), row)
            for action, row in zip(plan.actions, plan.rows, strict=True)
        )
        self._committed_under = plan.monitor_mode
        self._scale = plan.scale

    def cut_if_riskier(self, decision: MonitorDecision) -> bool:
        """Drop the rest of the plan when ``decision`` is more restrictive than the plan's own
        monitor mode (a hold plan is never cut by a hold); returns whether it was cut."""
        if not self._queue:
            return False
        if _RESTRICTION[decision.mode] > _RESTRICTION[self._committed_under]:
            self._queue.clear()
            return True
        return False

    def next_action(self) -> FloatArray | None:
        """The next committed action (None: query the policy)."""
        if not self._queue:
            return None
        action, row = self._queue.popleft()
        self.last_action = action
        self.last_row = row
        self.last_scale = self._scale
        return action
