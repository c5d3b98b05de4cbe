"""The four runtime disturbances of the paper (Experimental Setup, "Disturbances").

One pure core serves both uses: online, one control step at a time inside a sim loop
(:class:`Disturber`, :class:`ObservationDisturber`, :class:`ChunkDisturber`), and offline over a
recorded log (:func:`actfovea_replay.commands.inject.inject_log`, frame-level disturbances only).
Specs are parsed by :func:`parse_disturbance`; the record of what was done is a
:class:`GroundTruth`.
"""

from __future__ import annotations

from actfovea_replay.disturb.online import (
    ChunkDisturber,
    Disturber,
    FramePlan,
    ObservationDisturber,
    ground_truth_for,
    raised_cosine,
)
from actfovea_replay.disturb.patterns import Box, OverlayPainter, make_pattern, overlay_box
from actfovea_replay.disturb.payload import JPEG_QUALITY, PNG_COMPRESSION, encode_rgb, vary_payload
from actfovea_replay.disturb.spec import (
    DISTURBANCES,
    DelayConfig,
    DisturbanceConfig,
    DisturbanceSpecError,
    DriftConfig,
    DriftPhase,
    FreezeConfig,
    OfflineDisturbanceError,
    OverlayConfig,
    OverlayPattern,
    StampMode,
    parse_disturbance,
    spec_text,
)
from actfovea_replay.disturb.truth import (
    GROUND_TRUTH_RECORD,
    GroundTruth,
    truth_sidecar_path,
    write_truth_sidecar,
)

__all__ = [
    "DISTURBANCES",
    "GROUND_TRUTH_RECORD",
    "JPEG_QUALITY",
    "PNG_COMPRESSION",
    "Box",
    "ChunkDisturber",
    "DelayConfig",
    "DisturbanceConfig",
    "DisturbanceSpecError",
    "Disturber",
    "DriftConfig",
    "DriftPhase",
    "FramePlan",
    "FreezeConfig",
    "GroundTruth",
    "ObservationDisturber",
    "OfflineDisturbanceError",
    "OverlayConfig",
    "OverlayPainter",
    "OverlayPattern",
    "StampMode",
    "encode_rgb",
    "ground_truth_for",
    "make_pattern",
    "overlay_box",
    "parse_disturbance",
    "raised_cosine",
    "spec_text",
    "truth_sidecar_path",
    "vary_payload",
    "write_truth_sidecar",
]
