"""The guarded closed loop (sim/guarded.py): the Step a safeguard sees is what a log would hold.

With a pass-through controller (query the policy every replan period, execute its chunk) the
guarded loop must reproduce the plain closed loop action for action: the assembled steps, the
observation rebuilt from them and the drift applied at each query lose nothing the policy uses.
"""

from __future__ import annotations

import numpy as np
import pytest

from actfovea_replay.commands.simulate import load_base_frame
from actfovea_replay.config import ActFoveaConfig
from actfovea_replay.disturb import Disturber
from actfovea_replay.disturb.spec import parse_disturbance
from actfovea_replay.model.episode import Step
from actfovea_replay.monitor.context import build_context
from actfovea_replay.policy.stub import VisionServoPolicy, WristCamera
from actfovea_replay.safeguard.core import Safeguard
from actfovea_replay.safeguard.policies import LivePolicy, observation_from_step
from actfovea_replay.sim import SimConfig, TabletopEnv
from actfovea_replay.sim.guarded import (
    DriftedPolicy,
    run_guarded_loop,
    sim_calibration,
    sim_policy_metadata,
)
from actfovea_replay.sim.loop import run_closed_loop

STEPS = 60
REPLAN = 5


def _env() -> TabletopEnv:
    return TabletopEnv(
        SimConfig(task="pick_place", robot="panda", seed=1, image_size=128, max_steps=STEPS)
    )


def _stub() -> VisionServoPolicy:
    return VisionServoPolicy(camera=WristCamera.from_sim("panda", 128))


@pytest.mark.parametrize("spec", ["none", "drift:onset=10", "freeze:onset=20"])
def test_a_pass_through_guard_reproduces_the_plain_loop(spec: str) -> None:
    plain: list[np.ndarray] = []
    with _env() as env:
        outcome = run_closed_loop(
            env,
            _stub(),
            Disturber(parse_disturbance(spec)),
            replan_steps=REPLAN,
            on_tick=lambda tick: plain.append(tick.action),
        )
    with _env() as env:
        env.reset()
        disturber = Disturber(parse_disturbance(spec))
        policy = DriftedPolicy(_stub(), disturber.chunk)
        state: dict[str, object] = {"chunk": None, "query": 0}

        def act(step: Step) -> tuple[np.ndarray, np.ndarray | None, int]:
            chunk = state["chunk"]
            query = int(str(state["query"]))
            if chunk is None or step.index - query >= REPLAN:
                images = {view: image.rgb() for view, image in step.images.items() if image}
                chunk = policy.infer(observation_from_step(step, images, env.instruction))
                state["chunk"], state["query"] = chunk, step.index
                query = step.index
            assert isinstance(chunk, np.ndarray)
            return chunk[step.index - query], chunk, query

        guarded = run_guarded_loop(env, act, disturber, base_frame=load_base_frame(env.urdf_xml))
    assert guarded.outcome.steps == outcome.steps
    assert guarded.outcome.success == outcome.success
    assert all(np.array_equal(a, b) for a, b in zip(plain, guarded.actions, strict=True))
    if spec.startswith("drift"):
        assert policy.chunk_disturber.ground_truth().chunk_steps == outcome.ground_truth.chunk_steps


def test_the_safeguard_runs_in_the_closed_loop_and_holds_a_freeze() -> None:
    config = ActFoveaConfig()
    with _env() as env:
        env.reset()
        disturber = Disturber(parse_disturbance("freeze:onset=20"))
        base_frame = load_base_frame(env.urdf_xml)
        context = build_context(
            views=env.views,
            calibration=sim_calibration(env, base_frame),
            policy=sim_policy_metadata(env, horizon=10, replan_steps=REPLAN),
            config=config,
        )
        safeguard = Safeguard(
            context, LivePolicy(DriftedPolicy(_stub(), disturber.chunk), "stub"), config
        )
        states: list[str] = []

        def act(step: Step) -> tuple[np.ndarray, np.ndarray | None, int]:
            out = safeguard.step(step)
            safeguard.monitor.record_executed(out.action)
            states.append(out.monitor.state.value)
            chunk, query = safeguard.chunk_in_force
            return out.action, chunk, query

        guarded = run_guarded_loop(env, act, disturber, base_frame=base_frame)
    assert len(guarded.actions) == guarded.outcome.steps == STEPS
    latched = [i for i, state in enumerate(states) if state == "freeze"]
    assert latched and latched[0] <= 20 + config.router.freeze_streak + 2
    for i in latched:
        assert np.linalg.norm(guarded.actions[i][:6]) <= config.executor.reverse_max_norm + 1e-9
    assert all(np.all(guarded.actions[i][:6] == 0.0) for i in latched[1:])
