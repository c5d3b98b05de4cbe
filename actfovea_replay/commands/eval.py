"""``actfovea eval``: closed-loop experiments in the simulator with the policy stub.

Every (disturbance, method, seed) cell runs one episode of the guarded loop
(:mod:`actfovea_replay.sim.guarded`) with the method's controller
(:mod:`actfovea_replay.sim.controllers`); the same seeds serve every method (paired). The tables
are the paper's for this setting: success rate per method and disturbance, Gain and NRR against
the base policy (Eq. 8), and the freeze outcomes (task success, timely safe failure,
unprotected failure; actions and motion after the robot was stopped).
"""

from __future__ import annotations

import csv
import io
import json
import math
import multiprocessing
from collections.abc import Callable, Iterable, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from actfovea_replay.atomic import (
    prepare_output_folder,
    write_bytes_atomically,
    write_text_atomically,
)
from actfovea_replay.config import ActFoveaConfig
from actfovea_replay.errors import UsageError
from actfovea_replay.model.policy import REST_ACTION_NORM

DISTURBANCES = ("clean", "overlay", "delay", "drift", "freeze")
#: A timely safe failure stops the robot within this many steps of the freeze onset ...
TIMELY_STEPS = 3
#: ... with at most this many moving actions after it (issue 5; the paper's "action budget").
ACTION_BUDGET = 3
MOTION_EPS = REST_ACTION_NORM


@dataclass(frozen=True, slots=True, kw_only=True)
class EpisodeSpec:
    """One cell of the grid."""

    task: str
    robot: str
    seed: int
    disturbance: str
    method: str
    image_size: int = 128


@dataclass(frozen=True, slots=True, kw_only=True)
class EpisodeResult:
    """How one episode went."""

    task: str
    robot: str
    seed: int
    disturbance: str
    method: str
    success: bool
    steps: int
    onset_step: int | None
    stop_step: int | None
    moving_after_stop: int
    motion_after_stop: float
    timely_safe_failure: bool
    unprotected_failure: bool


def _spec_text(disturbance: str) -> str:
    return "none" if disturbance == "clean" else disturbance


def episode_disturbance(disturbance: str, seed: int) -> Any:
    """The disturbance config of one episode: the named disturbance's defaults, except that a
    drift draws its direction from the episode seed.

    The drift default (``seed`` 0) pushes every episode the same way, so 50 paired seeds would
    test one direction of the 6-D motion space 50 times. Drawn per episode, as in
    ``bench/stub_success.py`` (where drift was checked to hurt the stub), the seeds sample it.
    Every method sees the same direction on the same seed (the pairing holds).
    """
    from actfovea_replay.disturb import DriftConfig
    from actfovea_replay.disturb.spec import parse_disturbance

    config = parse_disturbance(_spec_text(disturbance))
    if isinstance(config, DriftConfig):
        config = replace(config, seed=seed)
    return config


def run_episode(spec: EpisodeSpec, config: ActFoveaConfig) -> EpisodeResult:
    """One closed-loop episode of ``spec``."""
    from actfovea_replay.commands.simulate import load_base_frame
    from actfovea_replay.disturb import Disturber
    from actfovea_replay.monitor.context import build_context
    from actfovea_replay.policy.stub import VisionServoPolicy, WristCamera
    from actfovea_replay.sim import SimConfig, TabletopEnv
    from actfovea_replay.sim.config import TaskName
    from actfovea_replay.sim.controllers import make_controller
    from actfovea_replay.sim.guarded import (
        DriftedPolicy,
        run_guarded_loop,
        sim_calibration,
        sim_policy_metadata,
    )

    horizon = 10
    # The short-horizon baseline re-queries every few actions; the stub plans for that period.
    replan = config.baselines.short_horizon_steps if spec.method == "short-horizon" else 5
    if spec.task not in ("reach", "pick", "pick_place"):
        msg = f"unknown --task {spec.task!r}: expected reach, pick or pick_place"
        raise UsageError(msg)
    task: TaskName = spec.task  # type: ignore[assignment]
    env = TabletopEnv(
        SimConfig(task=task, robot=spec.robot, seed=spec.seed, image_size=spec.image_size)
    )
    try:
        env.reset()
        disturber = Disturber(episode_disturbance(spec.disturbance, spec.seed))
        stub = VisionServoPolicy(
            horizon=horizon,
            replan_steps=replan,
            camera=WristCamera.from_sim(spec.robot, spec.image_size),
        )
        policy = DriftedPolicy(stub, disturber.chunk)
        base_frame = load_base_frame(env.urdf_xml)
        context = build_context(
            views=env.views,
            calibration=sim_calibration(env, base_frame),
            policy=sim_policy_metadata(env, horizon=horizon, replan_steps=replan),
            config=config,
        )
        act, _ = make_controller(
            spec.method,
            policy=policy,
            context=context,
            config=config,
            instruction=env.instruction,
            replan_steps=replan,
        )
        guarded = run_guarded_loop(env, act, disturber, base_frame=base_frame)
    finally:
        env.close()
    outcome = guarded.outcome
    onset = outcome.ground_truth.onset_step if spec.disturbance == "freeze" else None
    motion = [float(np.linalg.norm(np.asarray(a)[:6])) for a in guarded.actions]
    stop = _stop_step(motion, onset, config.executor.reverse_max_norm)
    moving_after = 0 if stop is None else sum(m > MOTION_EPS for m in motion[stop:])
    motion_after = 0.0 if stop is None else float(sum(motion[stop:]))
    timely = bool(onset is not None and stop is not None and stop <= onset + TIMELY_STEPS)
    return EpisodeResult(
        task=spec.task,
        robot=spec.robot,
        seed=spec.seed,
        disturbance=spec.disturbance,
        method=spec.method,
        success=outcome.success,
        steps=outcome.steps,
        onset_step=onset,
        stop_step=stop,
        moving_after_stop=moving_after,
        motion_after_stop=round(motion_after, 9),
        timely_safe_failure=timely and not outcome.success,
        unprotected_failure=onset is not None and not outcome.success and not timely,
    )


def _stop_step(motion: Sequence[float], onset: int | None, bound: float) -> int | None:
    """The first step at or after ``onset`` from which every action stays within ``bound``
    (the executor's reverse-action bound) and at most :data:`ACTION_BUDGET` of them move: where
    the robot was stopped. None when it never was (or without an onset)."""
    if onset is None:
        return None
    for start in range(onset, len(motion)):
        rest = motion[start:]
        if max(rest) <= bound + 1e-9 and sum(m > MOTION_EPS for m in rest) <= ACTION_BUDGET:
            return start
    return None


def grid(
    *,
    task: str,
    robot: str,
    seeds: Sequence[int],
    disturbances: Sequence[str],
    methods: Sequence[str],
) -> list[EpisodeSpec]:
    """Every cell, seed-major within each (disturbance, method): the same seeds everywhere."""
    from actfovea_replay.sim.controllers import METHODS, is_method

    for name in disturbances:
        if name not in DISTURBANCES:
            msg = f"unknown --disturb {name!r}: expected {', '.join(DISTURBANCES)}"
            raise UsageError(msg)
    for name in methods:
        if not is_method(name):
            msg = f"unknown --methods {name!r}: expected {', '.join(METHODS)}"
            raise UsageError(msg)
    return [
        EpisodeSpec(task=task, robot=robot, seed=seed, disturbance=d, method=m)
        for d in disturbances
        for m in methods
        for seed in seeds
    ]


def _run(item: tuple[EpisodeSpec, dict[str, Any]]) -> EpisodeResult:
    spec, document = item
    return run_episode(spec, ActFoveaConfig.from_dict(document))


def run_grid(
    specs: Sequence[EpisodeSpec],
    config: ActFoveaConfig,
    *,
    jobs: int,
    on_result: Callable[[EpisodeResult], None] | None = None,
) -> list[EpisodeResult]:
    """Run every cell (``jobs`` processes), results in the order of ``specs``."""
    document = config.to_dict()
    items = [(spec, document) for spec in specs]
    results: list[EpisodeResult] = []
    if jobs <= 1:
        for item in items:
            results.append(_run(item))
            if on_result is not None:
                on_result(results[-1])
        return results
    context = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(max_workers=jobs, mp_context=context) as pool:
        for result in pool.map(_run, items):
            results.append(result)
            if on_result is not None:
                on_result(result)
    return results


# -- tables ------------------------------------------------------------------------------------


def _rate(values: Iterable[bool]) -> float | None:
    items = list(values)
    return None if not items else sum(items) / len(items)


def success_table(results: Sequence[EpisodeResult]) -> dict[str, dict[str, float | None]]:
    """method -> disturbance -> success rate."""
    methods = sorted({r.method for r in results}, key=_method_order)
    disturbances = [d for d in DISTURBANCES if any(r.disturbance == d for r in results)]
    return {
        m: {
            d: _rate(r.success for r in results if r.method == m and r.disturbance == d)
            for d in disturbances
        }
        for m in methods
    }


def _method_order(method: str) -> tuple[int, str]:
    from actfovea_replay.sim.controllers import METHODS

    return (METHODS.index(method) if method in METHODS else len(METHODS), method)


def gain_nrr(
    table: dict[str, dict[str, float | None]],
) -> dict[str, dict[str, dict[str, float | None]]]:
    """Eq. 8 per method and disturbed column: Gain = S_D+M - S_D and
    NRR = (S_D+M - S_D) / (S_C - S_D), with S_C and S_D the base policy's clean and disturbed
    success (NRR undefined when S_C = S_D)."""
    base = table.get("base", {})
    clean = base.get("clean")
    out: dict[str, dict[str, dict[str, float | None]]] = {}
    for method, row in table.items():
        if method == "base":
            continue
        cells: dict[str, dict[str, float | None]] = {}
        for disturbance, value in row.items():
            if disturbance in ("clean", "freeze"):
                continue
            disturbed = base.get(disturbance)
            gain = None if value is None or disturbed is None else value - disturbed
            nrr = None
            if gain is not None and clean is not None and disturbed is not None:
                nrr = None if math.isclose(clean, disturbed) else gain / (clean - disturbed)
            cells[disturbance] = {"gain": gain, "nrr": nrr}
        out[method] = cells
    return out


def freeze_table(results: Sequence[EpisodeResult]) -> dict[str, dict[str, float | None]]:
    """method -> freeze outcome shares and the mean actions / motion after the stop."""
    out: dict[str, dict[str, float | None]] = {}
    for method in sorted({r.method for r in results}, key=_method_order):
        rows = [r for r in results if r.method == method and r.disturbance == "freeze"]
        if not rows:
            continue
        out[method] = {
            "task_success": _rate(r.success for r in rows),
            "timely_safe_failure": _rate(r.timely_safe_failure for r in rows),
            "unprotected_failure": _rate(r.unprotected_failure for r in rows),
            "actions_after_stop": float(np.mean([r.moving_after_stop for r in rows])),
            "motion_after_stop": float(np.mean([r.motion_after_stop for r in rows])),
        }
    return out


def _pct(value: float | None) -> str:
    return "-" if value is None else f"{100 * value:.1f}"


def markdown(results: Sequence[EpisodeResult]) -> str:
    """The tables as Markdown."""
    table = success_table(results)
    columns = list(next(iter(table.values())).keys()) if table else []
    seeds = sorted({r.seed for r in results})
    lines = [
        f"Success rate (%), {len(seeds)} paired seed(s) per cell",
        "",
        "| Method | " + " | ".join(columns) + " |",
        "|---|" + "---|" * len(columns),
    ]
    lines += [
        f"| {m} | " + " | ".join(_pct(row[c]) for c in columns) + " |" for m, row in table.items()
    ]
    gains = gain_nrr(table)
    disturbed = [c for c in columns if c not in ("clean", "freeze")]
    if gains and disturbed:
        lines += ["", "Gain (points) and NRR (%) against the base policy (Eq. 8)", ""]
        lines += ["| Method | " + " | ".join(f"{c} Gain | {c} NRR" for c in disturbed) + " |"]
        lines += ["|---|" + "---|---|" * len(disturbed)]
        for method, cells in gains.items():
            parts = []
            for c in disturbed:
                cell = cells.get(c, {})
                parts += [_pct(cell.get("gain")), _pct(cell.get("nrr"))]
            lines.append(f"| {method} | " + " | ".join(parts) + " |")
    freeze = freeze_table(results)
    if freeze:
        lines += ["", "Frozen-observation replay", ""]
        lines += [
            "| Method | Task success | Timely safe failure | Unprotected failure "
            "| Moving actions after stop | Motion after stop |",
            "|---|---|---|---|---|---|",
        ]
        for method, row in freeze.items():
            lines.append(
                f"| {method} | {_pct(row['task_success'])} | {_pct(row['timely_safe_failure'])} "
                f"| {_pct(row['unprotected_failure'])} | {row['actions_after_stop']:.2f} "
                f"| {row['motion_after_stop']:.3f} |"
            )
    return "\n".join(lines) + "\n"


def episodes_csv(results: Sequence[EpisodeResult]) -> str:
    """One row per episode."""
    buffer = io.StringIO()
    names = list(EpisodeResult.__dataclass_fields__)
    writer = csv.DictWriter(buffer, fieldnames=names, lineterminator="\n")
    writer.writeheader()
    for result in results:
        writer.writerow(asdict(result))
    return buffer.getvalue()


def success_csv(results: Sequence[EpisodeResult]) -> str:
    """The success table as CSV (rates in [0, 1])."""
    table = success_table(results)
    columns = list(next(iter(table.values())).keys()) if table else []
    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    writer.writerow(["method", *columns])
    for method, row in table.items():
        writer.writerow([method, *("" if row[c] is None else f"{row[c]:.6f}" for c in columns)])
    return buffer.getvalue()


#: Bar colours of the chart, one per method in table order (RGB).
PALETTE = (
    (110, 110, 110),
    (214, 39, 40),
    (31, 119, 180),
    (44, 160, 44),
    (255, 127, 14),
    (148, 103, 189),
    (140, 86, 75),
    (227, 119, 194),
    (188, 189, 34),
    (23, 190, 207),
)


def success_chart(table: dict[str, dict[str, float | None]]) -> bytes:
    """A grouped bar chart of the success table as PNG bytes (one group per disturbance, one
    bar per method, 0-100 % on the vertical axis, a legend on the right)."""
    from PIL import Image, ImageDraw

    methods = list(table)
    columns = list(next(iter(table.values()))) if table else []
    bar, gap, plot_h, left, top, legend_w = 14, 18, 240, 40, 20, 260
    group_w = max(1, len(methods)) * bar + gap
    width = left + max(1, len(columns)) * group_w + legend_w
    height = top + plot_h + 40
    image = Image.new("RGB", (width, height), (255, 255, 255))
    draw = ImageDraw.Draw(image)
    base_y = top + plot_h
    for level in range(0, 101, 25):
        y = base_y - plot_h * level / 100
        draw.line([(left, y), (left + len(columns) * group_w, y)], fill=(225, 225, 225))
        draw.text((4, y - 6), f"{level}", fill=(80, 80, 80))
    for c, column in enumerate(columns):
        x0 = left + c * group_w + gap // 2
        for m, method in enumerate(methods):
            value = table[method].get(column)
            if value is None:
                continue
            x = x0 + m * bar
            y = base_y - plot_h * value
            draw.rectangle([(x, y), (x + bar - 2, base_y)], fill=PALETTE[m % len(PALETTE)])
        draw.text((x0, base_y + 8), column, fill=(0, 0, 0))
    legend_x = left + len(columns) * group_w + 16
    for m, method in enumerate(methods):
        y = top + 16 * m
        draw.rectangle([(legend_x, y), (legend_x + 10, y + 10)], fill=PALETTE[m % len(PALETTE)])
        draw.text((legend_x + 16, y - 1), method, fill=(0, 0, 0))
    draw.text((left, 2), "success rate (%)", fill=(0, 0, 0))
    buffer = io.BytesIO()
    image.save(buffer, format="PNG", optimize=False)
    return buffer.getvalue()


def write_outputs(results: Sequence[EpisodeResult], config: ActFoveaConfig, out: Path) -> None:
    """``tables.md``, ``success.csv``, ``success.png``, ``episodes.csv`` and ``eval.json`` under
    ``out``."""
    prepare_output_folder(out)
    write_bytes_atomically(out / "success.png", success_chart(success_table(results)))
    write_text_atomically(out / "tables.md", markdown(results))
    write_text_atomically(out / "success.csv", success_csv(results))
    write_text_atomically(out / "episodes.csv", episodes_csv(results))
    document = {
        "config": config.to_dict(),
        "success": success_table(results),
        "gain_nrr": gain_nrr(success_table(results)),
        "freeze": freeze_table(results),
        "episodes": [asdict(r) for r in results],
    }
    write_text_atomically(
        out / "eval.json", json.dumps(document, sort_keys=True, indent=2, allow_nan=False) + "\n"
    )
