"""Ground truth of an injected disturbance: what was done, when, and exactly which frames.

Written as the MCAP metadata record :data:`GROUND_TRUTH_RECORD` (string values, see
:meth:`GroundTruth.to_record`) and as the sidecar ``<stem>.truth.json`` beside the log
(:func:`truth_sidecar_path`, :meth:`GroundTruth.to_json`). ActFovea itself never reads it (the
paper: "disturbance labels and generator parameters are not provided"); evaluation does.

``frames`` maps a stream to the 0-based indices of its changed frames, counted over that stream's
frames. Online (:class:`~actfovea_replay.disturb.online.ObservationDisturber`) a stream is the view
name passed to ``process``; offline (``inject``) it is the image topic, ``views`` maps it to the
camera view and ``frame_log_ns`` gives the changed frames' log times.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from actfovea_replay.atomic import write_text_atomically

GROUND_TRUTH_RECORD = "actfovea.ground_truth"
TRUTH_SUFFIX = ".truth.json"
TRUTH_VERSION = 1


@dataclass(frozen=True, slots=True, kw_only=True)
class GroundTruth:
    """One run's disturbance; ``type`` is ``"none"`` for a clean run."""

    type: str
    onset_step: int
    end_step: int | None
    parameters: dict[str, Any]
    spec: str = ""
    frames: dict[str, tuple[int, ...]] = field(default_factory=dict)
    frame_log_ns: dict[str, tuple[int, ...]] = field(default_factory=dict)
    views: dict[str, str] = field(default_factory=dict)
    chunk_steps: tuple[int, ...] = ()

    @property
    def changed_frame_count(self) -> int:
        """How many frames were changed, over all streams."""
        return sum(len(indices) for indices in self.frames.values())

    def to_dict(self) -> dict[str, Any]:
        """A JSON-ready dict (log times as integers)."""
        return {
            "version": TRUTH_VERSION,
            "type": self.type,
            "spec": self.spec,
            "onset_step": self.onset_step,
            "end_step": self.end_step,
            "parameters": dict(sorted(self.parameters.items())),
            "frames": {k: list(v) for k, v in sorted(self.frames.items())},
            "frame_log_ns": {k: list(v) for k, v in sorted(self.frame_log_ns.items())},
            "views": dict(sorted(self.views.items())),
            "chunk_steps": list(self.chunk_steps),
        }

    def to_json(self) -> str:
        """The sidecar text (sorted keys, one trailing newline)."""
        return json.dumps(self.to_dict(), indent=2, sort_keys=True) + "\n"

    def to_record(self) -> dict[str, str]:
        """The MCAP metadata record: scalars as text, structured fields as compact JSON."""
        document = self.to_dict()
        record: dict[str, str] = {}
        for key, value in document.items():
            if value is None:
                record[key] = ""
            elif isinstance(value, dict | list):
                record[key] = json.dumps(value, sort_keys=True, separators=(",", ":"))
            else:
                record[key] = str(value)
        return record

    @classmethod
    def from_dict(cls, document: Mapping[str, Any]) -> GroundTruth:
        """Inverse of :meth:`to_dict`."""
        end = document.get("end_step")
        return cls(
            type=str(document["type"]),
            onset_step=int(document["onset_step"]),
            end_step=None if end is None else int(end),
            parameters=dict(document.get("parameters", {})),
            spec=str(document.get("spec", "")),
            frames={k: tuple(int(i) for i in v) for k, v in document.get("frames", {}).items()},
            frame_log_ns={
                k: tuple(int(i) for i in v) for k, v in document.get("frame_log_ns", {}).items()
            },
            views={str(k): str(v) for k, v in document.get("views", {}).items()},
            chunk_steps=tuple(int(s) for s in document.get("chunk_steps", [])),
        )

    @classmethod
    def from_json(cls, text: str) -> GroundTruth:
        """Inverse of :meth:`to_json`."""
        return cls.from_dict(json.loads(text))

    @classmethod
    def from_record(cls, record: Mapping[str, str]) -> GroundTruth:
        """Inverse of :meth:`to_record`."""
        document: dict[str, Any] = {}
        for key in ("parameters", "frames", "frame_log_ns", "views", "chunk_steps"):
            if record.get(key):
                document[key] = json.loads(record[key])
        end = record.get("end_step", "")
        document.update(
            type=record["type"],
            spec=record.get("spec", ""),
            onset_step=int(record["onset_step"]),
            end_step=int(end) if end else None,
        )
        return cls.from_dict(document)


def truth_sidecar_path(log_path: Path) -> Path:
    """``run.mcap`` -> ``run.truth.json`` beside it (the sidecar convention, docs/log-format.md)."""
    stem = log_path.name if log_path.is_dir() else log_path.stem
    return log_path.parent / f"{stem}{TRUTH_SUFFIX}"


def write_truth_sidecar(log_path: Path, truth: GroundTruth) -> Path:
    """Write ``<stem>.truth.json`` beside ``log_path`` atomically; returns its path."""
    target = truth_sidecar_path(log_path)
    write_text_atomically(target, truth.to_json())
    return target
