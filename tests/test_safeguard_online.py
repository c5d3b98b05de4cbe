"""The Safeguard object used online, one step at a time (safeguard/core.py), on sample logs."""

from __future__ import annotations

import dataclasses
import itertools
from pathlib import Path

import numpy as np
import pytest

from actfovea_replay.config import ActFoveaConfig
from actfovea_replay.ingest.load import EpisodeSource, LoadOptions
from actfovea_replay.model.episode import Step
from actfovea_replay.model.observation import Observation
from actfovea_replay.monitor.context import MonitorContext, build_context
from actfovea_replay.monitor.results import RouterState
from actfovea_replay.safeguard.bank import CandidateKind
from actfovea_replay.safeguard.core import (
    ABLATIONS,
    FOVEA_VARIANTS,
    Ablation,
    Safeguard,
    SafeguardStep,
)
from actfovea_replay.safeguard.policies import RecordedPolicy

SAMPLES = Path(__file__).parent.parent / "sample_logs"


class CountingPolicy(RecordedPolicy):
    """The recorded policy, counting the candidates it was asked about."""

    def __init__(self) -> None:
        self.asked: list[CandidateKind] = []

    def answer(self, kind: CandidateKind, observation: Observation, step: Step) -> np.ndarray:
        self.asked.append(kind)
        return super().answer(kind, observation, step)

    def fork(self) -> CountingPolicy:
        return self


def _run(
    log: str,
    ablation: Ablation | None = None,
    *,
    config: ActFoveaConfig | None = None,
    policy: CountingPolicy | None = None,
) -> tuple[list[SafeguardStep], CountingPolicy]:
    config = config or ActFoveaConfig()
    policy = policy or CountingPolicy()
    with EpisodeSource(SAMPLES / log, LoadOptions()) as source:
        context = build_context(
            views=source.views, calibration=source.calibration, policy=source.policy, config=config
        )
        safeguard = Safeguard(context, policy, config, ablation=ablation)
        outputs = [safeguard.step(step) for step in source.steps(keep_images=True)]
    return outputs, policy


def test_behind_the_freeze_latch_no_action_moves_and_the_gripper_is_kept() -> None:
    outputs, policy = _run("sim_freeze.bag")
    assert all(out.action.shape == (7,) for out in outputs)
    latched = [i for i, out in enumerate(outputs) if out.monitor.state is RouterState.FREEZE]
    assert latched, "the freeze sample never latched"
    for i in latched:
        action = outputs[i].action
        previous = outputs[i - 1].action
        reverse = outputs[i].decision is not None and outputs[i].decision.reversed
        if not reverse:
            assert np.all(action[:6] == 0.0)
        assert action[6] == previous[6]
    # Under the latch the policy is never asked: guard chunks only.
    queried = {out.step for out in outputs if out.decision is not None and out.decision.queried}
    assert not queried & {outputs[i].step for i in latched}
    assert policy.asked


def test_the_safeguard_is_deterministic_step_by_step() -> None:
    first, _ = _run("sim_overlay.mcap")
    second, _ = _run("sim_overlay.mcap")
    assert len(first) == len(second)
    for a, b in zip(first, second, strict=True):
        assert np.array_equal(a.action, b.action)
        assert a.decision == b.decision


def test_without_the_recovery_bank_only_the_raw_candidate_is_asked() -> None:
    _, full = _run("sim_delay_honest")
    assert CandidateKind.STABILIZED in full.asked
    _, ablated = _run("sim_delay_honest", Ablation.without(["recovery-bank"]))
    assert set(ablated.asked) == {CandidateKind.RAW}


def test_without_hold_and_safe_failure_a_freeze_is_never_held() -> None:
    outputs, _ = _run("sim_freeze.bag", Ablation.without(["hold-safe-fail"]))
    holds = [out.decision for out in outputs if out.decision is not None and out.decision.holding]
    # Only a step the recorded policy cannot answer (no chunk in the log) still stands still.
    assert all(d.reason.startswith("no candidate answered") for d in holds)
    assert any(out.monitor.state is RouterState.FREEZE for out in outputs)


def test_without_threat_typing_no_threat_but_freeze_is_named() -> None:
    outputs, _ = _run("sim_delay_honest", Ablation.without(["threat-typing"]))
    states = {out.decision.state for out in outputs if out.decision is not None}
    assert states <= {RouterState.CONSISTENT, RouterState.UNKNOWN, RouterState.FREEZE}


def test_ablation_names_are_checked() -> None:
    assert Ablation.without(list(ABLATIONS)) == Ablation(
        threat_typing=False,
        recovery_bank=False,
        candidate_expansion=False,
        action_verification=False,
        hold_safe_fail=False,
    )
    try:
        Ablation.without(["everything"])
    except ValueError as err:
        assert "unknown ablation" in str(err)
    else:
        raise AssertionError("an unknown ablation was accepted")


def _steps_and_context(log: str, count: int) -> tuple[list[Step], MonitorContext]:
    with EpisodeSource(SAMPLES / log, LoadOptions()) as source:
        context = build_context(
            views=source.views,
            calibration=source.calibration,
            policy=source.policy,
            config=ActFoveaConfig(),
        )
        steps = [
            step for step, _ in zip(source.steps(keep_images=True), range(count), strict=False)
        ]
    return steps, context


def test_the_fovea_variants_keep_the_contact_disk_dynamic_or_fixed() -> None:
    steps, context = _steps_and_context("sim_clean.mcap", 40)
    regions = {}
    for fovea in FOVEA_VARIANTS:
        safeguard = Safeguard(context, RecordedPolicy(), ActFoveaConfig(), fovea=fovea)
        first = last = None
        for step in steps:
            out = safeguard.step(step)
            background = safeguard._background("agentview", 128, 128, out.monitor)
            if background is not None:
                first = background if first is None else first
                last = background
        assert first is not None and last is not None
        regions[fovea] = (first, last)
    static_first, static_last = regions["static"]
    assert np.array_equal(static_first, static_last)  # never moves
    contact_first, contact_last = regions["contact-only"]
    assert not np.array_equal(contact_first, contact_last)  # follows the gripper
    # The dynamic fovea adds the motion corridor: it preserves at least the contact disk's area.
    assert (regions["dynamic"][1] < 0.5).sum() >= (contact_last < 0.5).sum() * 0.9
    try:
        Safeguard(context, RecordedPolicy(), ActFoveaConfig(), fovea="peripheral")
    except ValueError as err:
        assert "unknown fovea" in str(err)
    else:
        raise AssertionError("an unknown fovea was accepted")


class TellingPolicy(CountingPolicy):
    """Records what the safeguard says, at each query, about how the last chunk ran."""

    def __init__(self) -> None:
        super().__init__()
        self.told: list[tuple[int, tuple[float, ...] | None]] = []

    def answer(self, kind: CandidateKind, observation: Observation, step: Step) -> np.ndarray:
        self.told.append((step.index, observation.executed_rows))
        return super().answer(kind, observation, step)


def test_the_policy_is_told_which_rows_of_its_chunk_ran_and_at_what_scale() -> None:
    policy = TellingPolicy()
    outputs, _ = _run("sim_delay_restamped.mcap", policy=policy)
    decisions = [out.decision for out in outputs if out.decision is not None]
    chosen = [d for d in decisions if d.chosen is not None]
    assert len(chosen) >= 3
    told = dict(policy.told)
    for previous, query in itertools.pairwise(chosen):
        rows = told[query.step]
        assert rows is not None
        # At most the actions committed, and no more than the steps that passed.
        assert len(rows) <= min(previous.horizon, query.step - previous.step)
        assert all(scale == pytest.approx(previous.scale) for scale in rows)
    damped = [d for d in chosen if d.scale < 1.0]
    assert damped, "the delay sample was never damped"


#: The replanning period the sample logs record (their policy metadata: replan_steps 5).
REPLAN_STEPS = 5


def test_with_the_lag_floor_on_no_delay_plan_ends_before_the_lag_is_covered() -> None:
    from actfovea_replay.settings.safeguard import ExecutorConfig

    base = ActFoveaConfig()
    config = dataclasses.replace(
        base, executor=dataclasses.replace(base.executor, delay_horizon_covers_lag=True)
    )
    assert isinstance(config.executor, ExecutorConfig)
    outputs, _ = _run("sim_delay_restamped.mcap", config=config)
    delayed = [
        (out.decision, out.monitor.lag_frames)
        for out in outputs
        if out.decision is not None
        and out.decision.state is RouterState.DELAY
        and not out.decision.holding
        and out.monitor.lag_frames
    ]
    assert delayed, "the delay sample never planned under a delay"
    for decision, lag in delayed:
        assert decision.horizon >= min(lag + 1, REPLAN_STEPS)
