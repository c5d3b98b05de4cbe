"""What the monitor returns: per-step results and findings (frozen, pure data).

A :class:`StepResult` is produced for every control step (paper, "Action-Conditioned Foveation and
Consistency Monitoring": the monitor runs at every step, not only at policy queries). Findings are
maximal episodes of one router state, built from the per-step results by
:func:`actfovea_replay.monitor.findings.extract_findings`.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from enum import StrEnum
from types import MappingProxyType
from typing import Any

import numpy as np
from numpy.typing import NDArray


class RouterState(StrEnum):
    """The router's threat type and recoverability state (paper, router of Sec. "Monitoring")."""

    CONSISTENT = "consistent"
    UNKNOWN = "unknown"  # weak or conflicting evidence; held while it is being confirmed
    OVERLAY = "overlay"
    DELAY = "delay"
    DRIFT = "drift"
    FREEZE = "freeze"  # unrecoverable: stale/replay evidence behind the hold latch


#: Stable integer codes for ``steps.parquet`` (PlotJuggler skips string columns).
STATE_CODES: Mapping[RouterState, int] = MappingProxyType(
    {
        RouterState.CONSISTENT: 0,
        RouterState.UNKNOWN: 1,
        RouterState.OVERLAY: 2,
        RouterState.DELAY: 3,
        RouterState.DRIFT: 4,
        RouterState.FREEZE: 5,
    }
)

#: States that become findings.
THREAT_STATES = (RouterState.OVERLAY, RouterState.DELAY, RouterState.DRIFT, RouterState.FREEZE)

#: Per-camera component names, in the order of the weighted mean of Eq. 4 (``steps.parquet``
#: columns ``<view>.<component>``). NaN marks a component unavailable at that step.
COMPONENTS = (
    "geometric",
    "corridor",
    "dynamic",
    "temporal",
    "relevance",
    "proprio",
)

Box = tuple[int, int, int, int]
"""An image region (x0, y0, x1, y1) in pixels, end-exclusive."""


@dataclass(frozen=True, slots=True, kw_only=True, eq=False)
class CameraEvidence:
    """One camera's evidence at one step.

    ``components`` maps each name of :data:`COMPONENTS` to a consistency score in [0, 1] (1 =
    consistent) or NaN; ``extras`` holds the raw measurements behind them (pixels, frames,
    similarities), also flat floats. ``contact_px`` is the projected contact center c_t,
    ``corridor_px`` the projected motion corridor Gamma_t (N, 2), ``observed_px`` the observed
    center c-hat_t.
    """

    view: str
    available: bool
    consistency: float
    confidence: float
    health_weight: float
    components: Mapping[str, float]
    extras: Mapping[str, float] = field(default_factory=dict)
    contact_px: tuple[float, float] | None = None
    observed_px: tuple[float, float] | None = None
    corridor_px: NDArray[np.float64] | None = None
    overlay_box: Box | None = None


@dataclass(frozen=True, slots=True, kw_only=True, eq=False)
class StepResult:
    """The monitor's output at one control step (Eq. 4 and the router).

    ``risk`` is R_t; ``raw_risk`` r_t and ``risk_ema`` its EMA; ``penalties`` holds p_cam, p_lag
    and p_cal. ``state_onset_step`` is the first step of the evidence that put the router into
    ``state`` (the router confirms with temporal persistence, so a finding starts at the
    evidence's onset, while ``confirmed_step`` of a finding is when the router committed to it).
    ``lag_frames`` is the estimated visual lag (delay), ``None`` when not estimated.
    """

    step: int
    t_ns: int
    risk: float
    raw_risk: float
    risk_ema: float
    penalties: Mapping[str, float]
    state: RouterState
    state_onset_step: int
    recoverable: bool
    hold: bool
    lag_frames: int | None
    cameras: Mapping[str, CameraEvidence]
    signals: Mapping[str, float] = field(default_factory=dict)

    @property
    def state_code(self) -> int:
        """The integer code of ``state`` (:data:`STATE_CODES`)."""
        return STATE_CODES[self.state]


@dataclass(frozen=True, slots=True, kw_only=True)
class Finding:
    """One detected disturbance episode (a ``findings`` entry of ``report.json``).

    Steps are inclusive; ``start_ns``/``end_ns`` are the log times of those steps. ``evidence``
    is JSON-ready (overlay: ``regions`` per camera; delay: ``lag_frames``).
    """

    type: str
    start_step: int
    end_step: int
    start_ns: int
    end_ns: int
    confirmed_step: int
    confidence: float
    recoverable: bool
    cameras: tuple[str, ...]
    evidence: Mapping[str, Any]

    def to_dict(self) -> dict[str, Any]:
        """The JSON form (ns as decimal strings, as the mcap CLI prints them)."""
        return {
            "type": self.type,
            "start_step": self.start_step,
            "end_step": self.end_step,
            "start_ns": str(self.start_ns),
            "end_ns": str(self.end_ns),
            "confirmed_step": self.confirmed_step,
            "confidence": round(float(self.confidence), 6),
            "recoverable": self.recoverable,
            "cameras": list(self.cameras),
            "evidence": dict(self.evidence),
        }


@dataclass(frozen=True, slots=True, kw_only=True)
class MonitorNote:
    """Something the report must say about how the run was made (e.g. an estimated gain)."""

    code: str
    message: str
    values: Mapping[str, Any] = field(default_factory=dict)
