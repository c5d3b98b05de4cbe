"""Expectations: what must hold for each stored log (``schemas/expectations.schema.json``).

An expectations file lists entries; each names a log or a glob and what must hold for every log
it matches: required findings (type, onset window in steps or seconds, minimum confidence,
cameras), forbidden types, ``clean: true``, the most false-alarm steps allowed, and golden files
to compare ``report.json`` / ``steps.parquet`` with. :func:`expectations_from_truth` writes them
from the simulator's ground truth (``<log>.truth.json`` or the MCAP record
``actfovea.ground_truth``).
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Final

import yaml

from actfovea_replay.errors import ConfigError
from actfovea_replay.schemas import validate

EXPECTATIONS_VERSION: Final = 1
FINDING_TYPES: Final = ("overlay", "delay", "freeze", "drift")
"""Every finding type the monitor reports."""
DEFAULT_ONSET_EARLY_STEPS: Final = 3
"""Generated windows open this many steps before the true onset: a finding starts at its
evidence's onset, which the monitor may place a step or two early (a frame published late)."""
DEFAULT_ONSET_LATE_STEPS: Final = 10
"""... and close this many after it: evidence needs motion to show (a drift shows in the chunks
after its ramp starts, a freeze only once the robot should have moved)."""
DEFAULT_ABS_TOLERANCE: Final = 1e-9
"""Golden comparison: numbers within this absolute difference are equal ..."""
DEFAULT_REL_TOLERANCE: Final = 1e-6
"""... or within this relative difference."""
DEFAULT_GOLDEN_IGNORE: Final = ("tool.version",)
"""Report keys a golden comparison skips unless told otherwise (the tool's version changes
with every release without changing what was detected)."""


@dataclass(frozen=True, slots=True, kw_only=True)
class RequiredFinding:
    """A finding that must be present: a finding of ``type`` starting inside the window(s)."""

    type: str
    onset_steps: tuple[float, float] | None = None
    onset_seconds: tuple[float, float] | None = None
    min_confidence: float = 0.0
    cameras: tuple[str, ...] = ()

    def describe(self) -> str:
        """``overlay starting in steps 12-25 (confidence >= 0.20)`` for failure messages."""
        parts = [self.type]
        if self.onset_steps is not None:
            parts.append(
                f"starting in steps {_num(self.onset_steps[0])}-{_num(self.onset_steps[1])}"
            )
        if self.onset_seconds is not None:
            a, b = self.onset_seconds
            parts.append(f"starting at {_num(a)}-{_num(b)} s")
        if self.min_confidence > 0:
            parts.append(f"(confidence >= {self.min_confidence:.2f})")
        if self.cameras:
            parts.append(f"on {','.join(self.cameras)}")
        return " ".join(parts)


def _num(value: float) -> str:
    return str(int(value)) if float(value).is_integer() else f"{value:g}"


@dataclass(frozen=True, slots=True, kw_only=True)
class Golden:
    """Golden files (paths relative to the expectations file) and numeric tolerances."""

    report: str | None = None
    steps: str | None = None
    abs_tolerance: float = DEFAULT_ABS_TOLERANCE
    rel_tolerance: float = DEFAULT_REL_TOLERANCE
    ignore: tuple[str, ...] = DEFAULT_GOLDEN_IGNORE


@dataclass(frozen=True, slots=True, kw_only=True)
class Expectation:
    """One entry: the log pattern and what must hold for every log it matches."""

    log: str
    description: str = ""
    clean: bool | None = None
    findings: tuple[RequiredFinding, ...] = ()
    forbidden: tuple[str, ...] = ()
    max_false_alarm_steps: int | None = None
    golden: Golden | None = None

    def to_dict(self) -> dict[str, Any]:
        """The entry as it is written to a file (defaults left out)."""
        out: dict[str, Any] = {"log": self.log}
        if self.description:
            out["description"] = self.description
        if self.clean is not None:
            out["clean"] = self.clean
        if self.findings:
            out["findings"] = [_finding_dict(f) for f in self.findings]
        if self.forbidden:
            out["forbidden"] = list(self.forbidden)
        if self.max_false_alarm_steps is not None:
            out["max_false_alarm_steps"] = self.max_false_alarm_steps
        if self.golden is not None:
            golden: dict[str, Any] = {}
            if self.golden.report is not None:
                golden["report"] = self.golden.report
            if self.golden.steps is not None:
                golden["steps"] = self.golden.steps
            golden["abs_tolerance"] = self.golden.abs_tolerance
            golden["rel_tolerance"] = self.golden.rel_tolerance
            golden["ignore"] = list(self.golden.ignore)
            out["golden"] = golden
        return out


def _finding_dict(finding: RequiredFinding) -> dict[str, Any]:
    out: dict[str, Any] = {"type": finding.type}
    if finding.onset_steps is not None:
        out["onset_steps"] = [_plain_number(v) for v in finding.onset_steps]
    if finding.onset_seconds is not None:
        out["onset_seconds"] = [_plain_number(v) for v in finding.onset_seconds]
    if finding.min_confidence:
        out["min_confidence"] = finding.min_confidence
    if finding.cameras:
        out["cameras"] = list(finding.cameras)
    return out


def _plain_number(value: float) -> int | float:
    return int(value) if float(value).is_integer() else float(value)


@dataclass(frozen=True, slots=True, kw_only=True)
class Expectations:
    """A whole expectations file; ``base_dir`` is its folder (golden paths are relative to it)."""

    entries: tuple[Expectation, ...]
    base_dir: Path = field(default_factory=Path)
    description: str = ""
    name: str = "expectations"

    def to_dict(self) -> dict[str, Any]:
        """The file's document."""
        out: dict[str, Any] = {"version": EXPECTATIONS_VERSION}
        if self.description:
            out["description"] = self.description
        out["logs"] = [entry.to_dict() for entry in self.entries]
        return out

    def to_yaml(self) -> str:
        """The document as YAML (keys in schema order, short lists of scalars inline)."""
        text: str = yaml.dump(
            self.to_dict(), Dumper=_Dumper, sort_keys=False, default_flow_style=False, width=100
        )
        return text


class _Dumper(yaml.SafeDumper):
    """Block style, except windows and type lists, which read better inline: [12, 25]."""


def _represent_list(dumper: yaml.SafeDumper, data: list[Any]) -> yaml.Node:
    inline = len(data) <= len(FINDING_TYPES) and all(
        isinstance(item, str | int | float) for item in data
    )
    return dumper.represent_sequence("tag:yaml.org,2002:seq", data, flow_style=inline)


_Dumper.add_representer(list, _represent_list)


def _window(value: Sequence[Any] | None) -> tuple[float, float] | None:
    if value is None:
        return None
    first, last = float(value[0]), float(value[1])
    return (first, last)


def parse_expectations(document: object, *, file: str, base_dir: Path) -> Expectations:
    """Validate ``document`` (the parsed file) and build :class:`Expectations`."""
    validate(document, "expectations", file=file)
    assert isinstance(document, Mapping)
    entries: list[Expectation] = []
    for index, raw in enumerate(document["logs"]):
        findings = []
        for required in raw.get("findings", []):
            finding = RequiredFinding(
                type=str(required["type"]),
                onset_steps=_window(required.get("onset_steps")),
                onset_seconds=_window(required.get("onset_seconds")),
                min_confidence=float(required.get("min_confidence", 0.0)),
                cameras=tuple(required.get("cameras", ())),
            )
            for window in (finding.onset_steps, finding.onset_seconds):
                if window is not None and window[0] > window[1]:
                    where = f"logs/{index}/findings"
                    msg = f"invalid expectations at {where}: window {list(window)} is empty"
                    raise ConfigError(msg, file=file)
            findings.append(finding)
        clean = raw.get("clean")
        if clean and (findings or raw.get("forbidden")):
            msg = f"invalid expectations at logs/{index}: clean: true with findings or forbidden"
            raise ConfigError(msg, file=file)
        golden_raw = raw.get("golden")
        golden = None
        if golden_raw is not None:
            golden = Golden(
                report=golden_raw.get("report"),
                steps=golden_raw.get("steps"),
                abs_tolerance=float(golden_raw.get("abs_tolerance", DEFAULT_ABS_TOLERANCE)),
                rel_tolerance=float(golden_raw.get("rel_tolerance", DEFAULT_REL_TOLERANCE)),
                ignore=tuple(golden_raw.get("ignore", DEFAULT_GOLDEN_IGNORE)),
            )
        entries.append(
            Expectation(
                log=str(raw["log"]),
                description=str(raw.get("description", "")),
                clean=None if clean is None else bool(clean),
                findings=tuple(findings),
                forbidden=tuple(raw.get("forbidden", ())),
                max_false_alarm_steps=raw.get("max_false_alarm_steps"),
                golden=golden,
            )
        )
    return Expectations(
        entries=tuple(entries),
        base_dir=base_dir,
        description=str(document.get("description", "")),
        name=Path(file).stem,
    )


def load_expectations(path: Path) -> Expectations:
    """Read and validate an expectations file (YAML, or JSON by its ``.json`` suffix)."""
    try:
        text = path.read_text(encoding="utf-8")
        document = json.loads(text) if path.suffix == ".json" else yaml.safe_load(text)
    except (OSError, UnicodeDecodeError, json.JSONDecodeError, yaml.YAMLError) as err:
        raise ConfigError(f"cannot read expectations: {err}", file=path.name) from err
    return parse_expectations(document, file=path.name, base_dir=path.parent)


# -- from ground truth -----------------------------------------------------------------------


def expectation_from_truth(
    log: str,
    truth: Mapping[str, Any],
    *,
    early_steps: int = DEFAULT_ONSET_EARLY_STEPS,
    late_steps: int = DEFAULT_ONSET_LATE_STEPS,
    golden: Golden | None = None,
) -> Expectation:
    """The expectation a ground truth implies for ``log``.

    A clean run (type ``none``) must stay clean. A disturbed one must have a finding of its type
    starting within ``[onset - early_steps, onset + late_steps]`` and no finding of another
    type; a drift's onset is its first drifted chunk (``chunk_steps``), where the safeguard can
    first see it. Every step of a finding of the right type counts as a detection, so no false
    alarm steps are allowed.
    """
    kind = str(truth.get("type", "none"))
    if kind == "none":
        return Expectation(
            log=log,
            description="clean run (ground truth: none)",
            clean=True,
            max_false_alarm_steps=0,
            golden=golden,
        )
    if kind not in FINDING_TYPES:
        msg = f"unknown ground-truth type {kind!r} (expected none or {', '.join(FINDING_TYPES)})"
        raise ConfigError(msg, file=log)
    onset = int(truth.get("onset_step", 0))
    chunk_steps = [int(s) for s in truth.get("chunk_steps") or []]
    if kind == "drift" and chunk_steps:
        onset = min(chunk_steps)
    spec = str(truth.get("spec", "")) or kind
    return Expectation(
        log=log,
        description=f"ground truth: {spec}",
        findings=(
            RequiredFinding(
                type=kind,
                onset_steps=(float(max(onset - early_steps, 0)), float(onset + late_steps)),
            ),
        ),
        forbidden=tuple(t for t in FINDING_TYPES if t != kind),
        max_false_alarm_steps=0,
        golden=golden,
    )
