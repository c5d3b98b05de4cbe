"""Findings: maximal episodes of one threat state, built from the per-step router output.

A finding starts at the onset of the evidence that put the router into its state (the router
confirms with temporal persistence, so ``confirmed_step`` may come later) and ends at the last
step in that state. Episodes of the same type separated by short gaps are merged.
"""

from __future__ import annotations

import statistics
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from actfovea_replay.monitor.results import THREAT_STATES, Box, Finding, RouterState, StepResult
from actfovea_replay.settings.monitor import RouterConfig


@dataclass(frozen=True, slots=True, kw_only=True)
class StepRecord:
    """The few per-step values findings need (kept for every step: a few dozen bytes each)."""

    step: int
    t_ns: int
    state: RouterState
    onset_step: int
    risk: float
    recoverable: bool
    lag_frames: int | None
    overlay_boxes: tuple[tuple[str, Box], ...]
    cameras: tuple[str, ...]

    @classmethod
    def from_result(cls, result: StepResult) -> StepRecord:
        """The record of one step's result."""
        boxes = tuple(
            (view, evidence.overlay_box)
            for view, evidence in sorted(result.cameras.items())
            if evidence.overlay_box is not None
        )
        return cls(
            step=result.step,
            t_ns=result.t_ns,
            state=result.state,
            onset_step=result.state_onset_step,
            risk=result.risk,
            recoverable=result.recoverable,
            lag_frames=result.lag_frames,
            overlay_boxes=boxes,
            cameras=tuple(sorted(view for view, e in result.cameras.items() if e.available)),
        )


def _runs(records: Sequence[StepRecord]) -> list[tuple[RouterState, int, int]]:
    """(state, first index, last index) of maximal runs of one threat state."""
    runs: list[tuple[RouterState, int, int]] = []
    start = 0
    for index in range(1, len(records) + 1):
        if index == len(records) or records[index].state is not records[start].state:
            state = records[start].state
            if state in THREAT_STATES:
                runs.append((state, start, index - 1))
            start = index
    return runs


def extract_findings(records: Sequence[StepRecord], config: RouterConfig) -> list[Finding]:
    """Findings of a run, in step order."""
    merged: list[tuple[RouterState, int, int]] = []
    for state, first, last in _runs(records):
        if merged and merged[-1][0] is state:
            previous_last = merged[-1][2]
            between = records[previous_last + 1 : first]
            other_threat = any(r.state in THREAT_STATES and r.state is not state for r in between)
            start = min(records[first].onset_step, records[first].step)
            gap = start - records[previous_last].step - 1
            if gap <= config.merge_gap_steps and not other_threat:
                merged[-1] = (state, merged[-1][1], last)
                continue
        merged.append((state, first, last))
    index_of = {record.step: i for i, record in enumerate(records)}
    findings: list[Finding] = []
    for state, first, last in merged:
        run = records[first : last + 1]
        onset_index = index_of.get(min(run[0].onset_step, run[0].step), first)
        onset_index = min(onset_index, first)
        in_state = [r for r in run if r.state is state]
        # A run the end of the stream cut short is not a short one: the log ended, the evidence
        # did not.
        open_at_end = last == len(records) - 1
        exempt = state in (RouterState.FREEZE, RouterState.OVERLAY) or open_at_end
        if len(in_state) < config.min_finding_steps and not exempt:
            continue
        evidence: dict[str, Any] = {"steps_in_state": len(in_state)}
        if state is RouterState.DELAY:
            lags = [r.lag_frames for r in in_state if r.lag_frames is not None]
            evidence["lag_frames"] = round(statistics.median(lags)) if lags else None
        if state is RouterState.OVERLAY:
            regions: dict[str, list[int]] = {}
            for record in in_state:
                for view, box in record.overlay_boxes:
                    regions.setdefault(view, list(box))
            evidence["regions"] = dict(sorted(regions.items()))
        cameras = sorted({view for r in in_state for view in r.cameras})
        if state is RouterState.OVERLAY:
            cameras = sorted(evidence["regions"])
        risks = [r.risk for r in in_state]
        findings.append(
            Finding(
                type=state.value,
                start_step=records[onset_index].step,
                end_step=records[last].step,
                start_ns=records[onset_index].t_ns,
                end_ns=records[last].t_ns,
                confirmed_step=records[first].step,
                confidence=float(statistics.fmean(risks)) if risks else 0.0,
                recoverable=all(r.recoverable for r in in_state),
                cameras=tuple(cameras),
                evidence=evidence,
            )
        )
    return findings
