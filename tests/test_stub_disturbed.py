"""The stub through the real closed loop: each disturbance of the paper makes it do worse.

The 50-seed rates live in ``bench/stub_success.py``; this runs the same loop on a few seeds, so a
change that makes the stub immune to a disturbance (or breaks it on clean episodes) fails CI.
"""

from __future__ import annotations

from dataclasses import replace

import pytest

from actfovea_replay.commands.simulate import SimulateOptions, make_policy
from actfovea_replay.disturb import Disturber, DriftConfig, parse_disturbance
from actfovea_replay.sim import SimConfig, TabletopEnv
from actfovea_replay.sim.loop import run_closed_loop

SEEDS = (0, 1, 2)
DISTURBANCES = ("overlay", "delay", "freeze", "drift")


def _run(seed: int, spec: str) -> tuple[bool, int]:
    config = parse_disturbance(spec)
    if isinstance(config, DriftConfig):
        config = replace(config, seed=seed)  # as the bench: each episode drifts its own way
    options = SimulateOptions(task="pick_place", seed=seed, disturbance=config)
    env = TabletopEnv(SimConfig(task="pick_place", seed=seed))
    try:
        outcome = run_closed_loop(
            env, make_policy(options), Disturber(config), replan_steps=options.replan_steps
        )
    finally:
        env.close()
    return outcome.success, outcome.steps


@pytest.fixture(scope="module")
def clean() -> list[tuple[bool, int]]:
    return [_run(seed, "none") for seed in SEEDS]


def test_clean_episodes_succeed(clean):
    assert all(success for success, _ in clean)


@pytest.mark.parametrize("spec", DISTURBANCES)
def test_each_disturbance_makes_the_stub_worse(clean, spec):
    disturbed = [_run(seed, spec) for seed in SEEDS]
    successes = sum(s for s, _ in disturbed), sum(s for s, _ in clean)
    steps = sum(n for _, n in disturbed), sum(n for _, n in clean)
    # Worse: fewer successes, or as many but slower (a failure counts its full step limit).
    assert successes[0] < successes[1] or steps[0] > steps[1], (spec, disturbed, clean)
