"""``actfovea replay``: the safeguard re-run counterfactually over recorded logs (open loop).

Per log, every step goes through one :class:`~actfovea_replay.safeguard.core.Safeguard` around
the chosen policy (``recorded``: the log's own chunks, counterfactual candidates unanswerable;
``stub``: the simulator's vision-servo policy answers every candidate). The robot's recorded
motion is what it is; the replay says what the safeguard would have executed instead, and when.

Outputs, written atomically, per log: ``DIR/<slug>/decisions.parquet`` (one row per query or
guard decision) and ``DIR/<slug>/replay.json`` (per query: threat, candidates, scores, mode,
executed horizon; per log: whether and when safe failure would have fired, the actions and
cumulative motion norm after detection with and without the safeguard, the share of queries held).
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa

from actfovea_replay import __version__
from actfovea_replay.arrow_columns import arrow_array
from actfovea_replay.atomic import (
    prepare_output_folder,
    write_bytes_atomically,
    write_text_atomically,
)
from actfovea_replay.commands.audit import check_outputs_apart_from_inputs, distinct_logs
from actfovea_replay.commands.audit_log import check_joint_names, source_context
from actfovea_replay.config import ActFoveaConfig, config_hash
from actfovea_replay.errors import ActFoveaError, ExitCode, UsageError, combine_exit_codes
from actfovea_replay.ingest.load import EpisodeSource, LoadOptions, no_steps_error
from actfovea_replay.jsonready import json_ready
from actfovea_replay.model.policy import REST_ACTION_NORM
from actfovea_replay.monitor.results import THREAT_STATES, RouterState
from actfovea_replay.report.files import TOOL_NAME, json_text, parquet_bytes
from actfovea_replay.report.identity import log_identity
from actfovea_replay.report.slugs import slug_for
from actfovea_replay.safeguard.bank import CandidateKind
from actfovea_replay.safeguard.core import Decision, Safeguard
from actfovea_replay.safeguard.executor import MonitorMode
from actfovea_replay.safeguard.policies import CandidatePolicy, LivePolicy, RecordedPolicy
from actfovea_replay.safeguard.verifier import VerifierMode

REPLAY_FILE = "replay.json"
DECISIONS_FILE = "decisions.parquet"
REPLAY_SCHEMA_VERSION = 1
#: An action whose motion norm (action units) is below this counts as no motion.
MOTION_EPS = REST_ACTION_NORM

PolicyFactory = Callable[[EpisodeSource, ActFoveaConfig], CandidatePolicy]


def policy_factory(spec: str) -> PolicyFactory:
    """``recorded``, ``stub`` or ``openpi://HOST:PORT`` -> a factory of one policy per log (one
    server connection, made at the first log, serves them all)."""
    if spec == "recorded":
        return lambda source, config: RecordedPolicy()
    if spec == "stub":
        return _stub_policy
    if spec.startswith("openpi://"):
        from actfovea_replay.policy.openpi import OpenPiClient, parse_openpi_address

        try:
            host, port = parse_openpi_address(spec)
        except ValueError as err:
            raise UsageError(str(err)) from err
        clients: list[OpenPiClient] = []

        def openpi(source: EpisodeSource, config: ActFoveaConfig) -> CandidatePolicy:
            if not clients:
                clients.append(OpenPiClient(host, port, config.openpi))
            return LivePolicy(clients[0], spec)

        return openpi
    msg = f"unknown --policy {spec!r}: expected recorded, stub or openpi://HOST:PORT"
    raise UsageError(msg)


def _stub_policy(source: EpisodeSource, config: ActFoveaConfig) -> CandidatePolicy:
    from actfovea_replay.policy.stub import VisionServoPolicy, WristCamera

    robot = source.robot.name if source.robot is not None else "panda"
    robot = robot if robot in ("panda", "ur5e") else "panda"
    sizes = [
        camera.intrinsics.width
        for camera in source.calibration.cameras.values()
        if camera.intrinsics is not None
    ]
    policy = source.policy
    stub = VisionServoPolicy(
        horizon=policy.chunk_horizon or 10,
        replan_steps=policy.replan_steps or 5,
        camera=WristCamera.from_sim(robot, sizes[0] if sizes else 128),
    )
    return LivePolicy(stub, "stub")


@dataclass(frozen=True, slots=True, kw_only=True, eq=False)
class ReplayOutcome:
    """One log's replay: its document and decision table."""

    log_name: str
    document: dict[str, Any]
    decisions: pa.Table


def _motion_norm(action: np.ndarray, gripper: int) -> float:
    dims = [d for d in range(action.shape[0]) if d != gripper % action.shape[0]]
    return float(np.linalg.norm(action[dims]))


def _decision_dict(decision: Decision) -> dict[str, Any]:
    return {
        "step": decision.step,
        "t_ns": str(decision.t_ns),
        "state": decision.state.value,
        "risk": decision.risk,
        "monitor_mode": decision.monitor_mode.value,
        "queried": decision.queried,
        "candidates": [
            {
                "kind": trial.kind.value,
                "answered": trial.answered,
                "score": trial.score if trial.answered else None,
                "mode": None if trial.mode is None else trial.mode.value,
                "note": trial.note,
            }
            for trial in decision.trials
        ],
        "chosen": None if decision.chosen is None else decision.chosen.value,
        "verifier_mode": None if decision.verifier_mode is None else decision.verifier_mode.value,
        "scale": decision.scale,
        "horizon": decision.horizon,
        "holding": decision.holding,
        "reversed": decision.reversed,
        "repair_admitted": decision.repair_admitted,
        "repair_quality": decision.repair_quality,
        "reason": decision.reason,
    }


def decisions_table(decisions: Sequence[Decision]) -> pa.Table:
    """One row per decision, flat columns (PlotJuggler / pandas load it directly)."""
    kinds = list(CandidateKind)
    columns: dict[str, list[Any]] = {
        "step": [d.step for d in decisions],
        "t_ns": [d.t_ns for d in decisions],
        "state": [d.state.value for d in decisions],
        "risk": [d.risk for d in decisions],
        "monitor_mode": [d.monitor_mode.value for d in decisions],
        "queried": [d.queried for d in decisions],
        "chosen": [None if d.chosen is None else d.chosen.value for d in decisions],
        "verifier_mode": [
            None if d.verifier_mode is None else d.verifier_mode.value for d in decisions
        ],
        "scale": [d.scale for d in decisions],
        "horizon": [d.horizon for d in decisions],
        "holding": [d.holding for d in decisions],
        "reversed": [d.reversed for d in decisions],
        "repair_quality": [d.repair_quality for d in decisions],
    }
    for kind in kinds:
        scores: list[float] = []
        for decision in decisions:
            trial = next((t for t in decision.trials if t.kind is kind and t.answered), None)
            scores.append(math.nan if trial is None else trial.score)
        columns[f"{kind.value}.score"] = scores
    schema = pa.schema(
        [
            ("step", pa.int64()),
            ("t_ns", pa.int64()),
            ("state", pa.string()),
            ("risk", pa.float64()),
            ("monitor_mode", pa.string()),
            ("queried", pa.bool_()),
            ("chosen", pa.string()),
            ("verifier_mode", pa.string()),
            ("scale", pa.float64()),
            ("horizon", pa.int64()),
            ("holding", pa.bool_()),
            ("reversed", pa.bool_()),
            ("repair_quality", pa.float64()),
            *[(f"{kind.value}.score", pa.float64()) for kind in kinds],
        ]
    )
    arrays = [arrow_array(columns[field.name], field.type) for field in schema]
    return pa.Table.from_arrays(arrays, schema=schema)


def replay_one(path: Path, options: LoadOptions, factory: PolicyFactory) -> ReplayOutcome:
    """Replay one log through a fresh safeguard."""
    config = options.config
    with EpisodeSource(path, options) as source:
        source.require_roles(source.monitor_roles(), "the replay")
        context = source_context(source, config)
        policy = factory(source, config)
        safeguard = Safeguard(context, policy, config)
        gripper = safeguard.gripper_index
        decisions: list[Decision] = []
        detection: int | None = None
        safe_failure: int | None = None
        first_hold: int | None = None
        count = 0
        with_guard = {"actions": 0, "motion": 0.0}
        without = {"actions": 0, "motion": 0.0}
        joints_checked = False
        for step in source.steps(keep_images=True):
            if not joints_checked and step.joint_state is not None:
                check_joint_names(source, context, step)
                joints_checked = True
            out = safeguard.step(step)
            count += 1
            if out.decision is not None:
                decisions.append(out.decision)
                if first_hold is None and out.decision.holding:
                    first_hold = step.index

            # Safe failure: the freeze latch holds the robot (the executor zeroes the motion
            # from this step on, whatever plan was running).
            if safe_failure is None and out.monitor.state is RouterState.FREEZE:
                safe_failure = step.index
            if detection is None and out.monitor.state in THREAT_STATES:
                detection = step.index
            if detection is not None and step.index > detection:
                guarded = _motion_norm(np.asarray(out.action), gripper)
                logged = _motion_norm(np.asarray(step.action.action, dtype=np.float64), gripper)
                with_guard["actions"] += guarded > MOTION_EPS
                with_guard["motion"] += guarded
                without["actions"] += logged > MOTION_EPS
                without["motion"] += logged
        if count == 0:
            raise no_steps_error(source)
        source.require_evidence(source.monitor_roles(), "the replay")
        queries = [d for d in decisions if d.queried]
        normal = [
            d
            for d in decisions
            if d.verifier_mode is VerifierMode.NORMAL and d.monitor_mode is MonitorMode.PRESERVE
        ]
        chosen = Counter(d.chosen.value for d in decisions if d.chosen is not None)
        summary = {
            "steps": count,
            "decisions": len(decisions),
            "queries": len(queries),
            "held_fraction": _share(sum(d.holding for d in decisions), len(decisions)),
            "normal_fraction": _share(len(normal), len(decisions)),
            "chosen": dict(sorted(chosen.items())),
            "detection_step": detection,
            "safe_failure_step": safe_failure,
            "first_hold_step": first_hold,
            "after_detection": {"with_safeguard": with_guard, "without_safeguard": without},
            "states": dict(sorted(Counter(d.state.value for d in decisions).items())),
        }
        document = {
            "schema_version": REPLAY_SCHEMA_VERSION,
            "tool": {"name": TOOL_NAME, "version": __version__},
            "log": log_identity(path, log_format=source.reader.format.value),
            "policy": policy.name,
            "config": config.to_dict(),
            "config_hash": config_hash(config.to_dict()),
            "summary": summary,
            "decisions": [_decision_dict(d) for d in decisions],
        }
        return ReplayOutcome(
            log_name=source.name,
            document=json_ready(document, keep_exact=("config",)),
            decisions=decisions_table(decisions),
        )


def _share(part: int, whole: int) -> float | None:
    return None if whole == 0 else part / whole


@dataclass(frozen=True, slots=True, kw_only=True)
class ReplayResult:
    """One log of a replay run: its outcome or its error."""

    slug: str
    outcome: ReplayOutcome | None
    error: ActFoveaError | None


def replay_logs(
    paths: Sequence[Path],
    output_dir: Path,
    options: LoadOptions,
    factory: PolicyFactory,
    *,
    on_result: Callable[[ReplayResult], None] | None = None,
) -> tuple[list[ReplayResult], ExitCode]:
    """Replay every log and write its folder; one log's failure does not stop the others."""
    logs, _ = distinct_logs(paths)
    slugs = slug_for(logs)
    check_outputs_apart_from_inputs(output_dir, slugs, logs)
    results: list[ReplayResult] = []
    for path, slug in zip(logs, slugs, strict=True):
        try:
            outcome = replay_one(path, options, factory)
        except ActFoveaError as err:
            result = ReplayResult(slug=slug, outcome=None, error=err)
        else:
            folder = output_dir / slug
            prepare_output_folder(folder)
            write_bytes_atomically(folder / DECISIONS_FILE, parquet_bytes(outcome.decisions))
            write_text_atomically(folder / REPLAY_FILE, json_text(outcome.document))
            result = ReplayResult(slug=slug, outcome=outcome, error=None)
        results.append(result)
        if on_result is not None:
            on_result(result)
    codes = [r.error.exit_code for r in results if r.error is not None]
    return results, combine_exit_codes(codes) if codes else ExitCode.OK


def format_results(results: Sequence[ReplayResult]) -> str:
    """One line per log: decisions, what was chosen, safe failure."""
    lines = [f"{'log':<22} {'queries':>7} {'held':>6} {'normal':>7}  chosen / safe failure"]
    for result in results:
        if result.outcome is None:
            lines.append(f"{result.slug:<22} error")
            continue
        summary = result.outcome.document["summary"]
        chosen = ", ".join(f"{k} {v}" for k, v in summary["chosen"].items()) or "-"
        fired = summary["safe_failure_step"]
        safe = f"; safe failure at step {fired}" if fired is not None else ""
        held = summary["held_fraction"]
        normal = summary["normal_fraction"]
        lines.append(
            f"{result.slug:<22} {summary['queries']:>7} "
            f"{'-' if held is None else f'{held:.0%}':>6} "
            f"{'-' if normal is None else f'{normal:.0%}':>7}  {chosen}{safe}"
        )
    return "\n".join(lines)
