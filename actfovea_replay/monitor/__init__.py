"""The ActFovea monitor (paper, "Action-Conditioned Foveation and Consistency Monitoring").

A pure core: :class:`Monitor` consumes one :class:`~actfovea_replay.model.episode.Step` at a time
and returns a :class:`StepResult`; offline use pushes every step of a log through the same
object, so online and offline runs give identical outputs.
"""

from actfovea_replay.monitor.results import (
    COMPONENTS,
    STATE_CODES,
    THREAT_STATES,
    CameraEvidence,
    Finding,
    MonitorNote,
    RouterState,
    StepResult,
)

__all__ = [
    "COMPONENTS",
    "STATE_CODES",
    "THREAT_STATES",
    "CameraEvidence",
    "Finding",
    "MonitorNote",
    "RouterState",
    "StepResult",
]
