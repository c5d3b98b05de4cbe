"""Closed-loop success of the vision-servo policy stub, clean and under each disturbance.

Runs the simulator and :class:`~actfovea_replay.policy.stub.VisionServoPolicy` in closed loop
(execute ``replan_steps`` actions of each chunk, then re-query) over seeds, for the clean case and
each disturbance of the paper (overlay, delay, freeze through the disturb package's
:class:`~actfovea_replay.disturb.ObservationDisturber`; drift through its
:class:`~actfovea_replay.disturb.ChunkDisturber`), in a process pool, and prints one table row per
condition: success %, drop vs clean (points), mean steps (over all episodes; a failure counts its
full step limit).

    .venv/bin/python bench/stub_success.py [--seeds 50] [--task pick_place] [--robot panda]
        [--jobs 2] [--horizon 10] [--replan 5] [--conditions clean overlay delay freeze drift]

Episode ``i`` uses simulator seed ``i`` (episode 0 of that seed); drift draws its direction from
seed ``i`` too (the disturb default would push every episode the same way).
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from typing import Any

import numpy as np

CONDITIONS = {
    "clean": "none",
    "overlay": "overlay",
    "delay": "delay",
    "freeze": "freeze",
    "drift": "drift",
}
"""Condition name -> disturbance spec (paper defaults of actfovea_replay.disturb)."""


@dataclass(frozen=True)
class Episode:
    condition: str
    seed: int
    success: bool
    steps: int
    phases: str


def _disturbance(spec: str, seed: int) -> Any:
    """The parsed disturbance config; drift draws a per-episode direction (as `actfovea eval`)."""
    from actfovea_replay.commands.eval import episode_disturbance

    return episode_disturbance(spec, seed)


def run_episode(
    *,
    seed: int,
    condition: str = "clean",
    task: str = "pick_place",
    robot: str = "panda",
    horizon: int = 10,
    replan: int = 5,
    image_size: int = 128,
) -> Episode:
    """One closed-loop episode through the same loop ``actfovea simulate`` records."""
    from actfovea_replay.commands.simulate import SimulateOptions, make_policy
    from actfovea_replay.disturb import Disturber
    from actfovea_replay.sim import SimConfig, TabletopEnv
    from actfovea_replay.sim.loop import run_closed_loop

    config = _disturbance(CONDITIONS.get(condition, condition), seed)
    options = SimulateOptions(
        task=task,
        robot=robot,
        seed=seed,
        image_size=image_size,
        horizon=horizon,
        replan_steps=replan,
        disturbance=config,
    )
    policy = make_policy(options)
    env = TabletopEnv(SimConfig(robot=robot, task=task, seed=seed, image_size=image_size))  # type: ignore[arg-type]
    try:
        outcome = run_closed_loop(env, policy, Disturber(config), replan_steps=replan)
        history = getattr(policy, "history", ())
        phases = " ".join(f"{step}:{phase.value}" for step, phase in history)
        return Episode(
            condition=condition,
            seed=seed,
            success=outcome.success,
            steps=outcome.steps,
            phases=phases,
        )
    finally:
        env.close()


def _job(args: tuple[str, int, str, str, int, int]) -> Episode:
    condition, seed, task, robot, horizon, replan = args
    return run_episode(
        seed=seed, condition=condition, task=task, robot=robot, horizon=horizon, replan=replan
    )


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=50)
    parser.add_argument("--task", default="pick_place")
    parser.add_argument("--robot", default="panda")
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--horizon", type=int, default=10)
    parser.add_argument("--replan", type=int, default=5)
    parser.add_argument("--conditions", nargs="+", default=list(CONDITIONS))
    parser.add_argument("--verbose", action="store_true", help="print every episode")
    args = parser.parse_args(argv)
    os.environ.setdefault("MUJOCO_GL", "egl")
    jobs = [
        (condition, seed, args.task, args.robot, args.horizon, args.replan)
        for condition in args.conditions
        for seed in range(args.seeds)
    ]
    start = time.perf_counter()
    with ProcessPoolExecutor(max_workers=args.jobs) as pool:
        episodes = list(pool.map(_job, jobs, chunksize=1))
    seconds = time.perf_counter() - start
    if args.verbose:
        for ep in episodes:
            print(
                f"{ep.condition:8s} seed {ep.seed:3d} {'ok  ' if ep.success else 'FAIL'} "
                f"{ep.steps:4d} {ep.phases}"
            )
    print(
        f"task={args.task} robot={args.robot} seeds={args.seeds} horizon={args.horizon} "
        f"replan={args.replan} ({seconds:.0f} s, {args.jobs} jobs)"
    )
    print(f"{'condition':<10} {'success %':>9} {'drop (pts)':>10} {'mean steps':>10}")
    clean_rate: float | None = None
    for condition in args.conditions:
        group = [ep for ep in episodes if ep.condition == condition]
        rate = 100.0 * float(np.mean([ep.success for ep in group]))
        if condition == "clean":
            clean_rate = rate
        drop = "" if clean_rate is None or condition == "clean" else f"{clean_rate - rate:+.1f}"
        mean_steps = float(np.mean([ep.steps for ep in group]))
        print(f"{condition:<10} {rate:>9.1f} {drop:>10} {mean_steps:>10.1f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
