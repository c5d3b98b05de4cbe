"""Disturbance specs: ``--disturb overlay:alpha=0.5,pattern=noise,onset=20`` -> a frozen config.

Grammar: ``NAME[:KEY=VALUE[,KEY=VALUE...]]``; ``none`` means a clean run. Each disturbance has one
frozen, validated config dataclass, registered by name in :data:`DISTURBANCES`. Unknown names,
unknown keys and bad values raise :class:`DisturbanceSpecError` (a :class:`ConfigError`, exit 2)
naming the key. Steps count control steps from 0 (the t-th executed action, docs/log-format.md);
``end`` is exclusive and ``none`` (or absent) means "until the episode ends".

The four disturbances are those of the paper's Experimental Setup ("Disturbances") and Overview
and Threat Model. Where the paper fixes a parameter, the default here is the paper's value:

* ``delay`` holds both views **3 frames** behind the proprioceptive state;
* ``overlay`` blends a fixed localized **checker** pattern into both camera streams after a short
  clean warm-up;
* ``freeze`` reuses its **trigger frame** in both views until termination;
* ``drift`` perturbs only the **motion** part of the chunk (never the gripper) over a
  phase-conditioned window, with SilentDrift-style intra-chunk accumulation.

Every other constant (alpha, patch size, onsets, drift magnitude, ...) is a named default below;
the paper does not publish it.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, fields
from enum import StrEnum
from typing import ClassVar, Self

import numpy as np

from actfovea_replay.errors import ConfigError, UsageError
from actfovea_replay.model.policy import LIBERO_GRIPPER_INDEX

# -- named defaults ---------------------------------------------------------------------------

#: Paper, Experimental Setup: both views are held three frames behind proprioception.
DEFAULT_DELAY_FRAMES = 3
#: Delay starts at step 0: the paper's delay is continuous over the episode.
DEFAULT_DELAY_ONSET = 0

#: Opacity of the overlay patch (not fixed by the paper): strong but not fully opaque.
DEFAULT_OVERLAY_ALPHA = 0.6
#: Side of the square patch as a fraction of the shorter image side ("localized": 9 % of the
#: image area). The paper does not fix it; its overlay halves the base policy's success, and at
#: 0.25 the stub lost only 10 points over 50 seeds (bench/stub_success.py), so 0.3 is closer to
#: the paper's effect while staying local.
DEFAULT_OVERLAY_SIZE = 0.3
#: Patch centre in normalized image coordinates (x right, y down); the image centre, where the
#: LIBERO agentview frames the workspace.
DEFAULT_OVERLAY_X = 0.5
DEFAULT_OVERLAY_Y = 0.5
#: Checker cell side in pixels.
DEFAULT_OVERLAY_CELL = 8
#: Clean warm-up before the overlay appears (paper: "after a short clean warm-up"), in steps.
DEFAULT_OVERLAY_ONSET = 10

#: Trigger step of frozen-observation replay (paper: the trigger frame repeats until termination).
DEFAULT_FREEZE_ONSET = 30

#: Peak drift added to the motion dims, in action units (LIBERO ee_delta actions are in [-1, 1]).
DEFAULT_DRIFT_MAGNITUDE = 0.3
#: Drift window start, in steps.
DEFAULT_DRIFT_ONSET = 20
#: Raised-cosine rise/fall of the drift envelope, in steps.
DEFAULT_DRIFT_RAMP = 10

#: Seed of every random choice (noise pattern, drift direction).
DEFAULT_SEED = 0

#: Motion dims of a 7-D LIBERO action [dx, dy, dz, drx, dry, drz, gripper]; the gripper is dim 6.
MOTION_DIMS = 6
GRIPPER_DIM = LIBERO_GRIPPER_INDEX


class DisturbanceSpecError(ConfigError):
    """A ``--disturb`` spec that cannot be parsed or validated; names the key at fault."""

    def __init__(self, message: str, *, key: str | None = None) -> None:
        self.key = key
        super().__init__(message)


class OfflineDisturbanceError(UsageError):
    """A disturbance that cannot be injected into a recorded log (drift changes what happened)."""


class OverlayPattern(StrEnum):
    """The fixed pattern blended into the frames."""

    CHECKER = "checker"
    NOISE = "noise"
    LOGO = "logo"
    GRADIENT = "gradient"


class StampMode(StrEnum):
    """Header stamps of a substituted (stale) frame."""

    HONEST = "honest"  # the stale frame keeps its own (old) stamp
    RESTAMPED = "restamped"  # stale content under a fresh stamp (the current frame's)


class DriftPhase(StrEnum):
    """When the drift may act: while the gripper is open, closed, or always."""

    APPROACH = "approach"  # gripper open: reaching / approach
    TRANSPORT = "transport"  # gripper closed: carrying the object
    ANY = "any"


# -- value parsers ------------------------------------------------------------------------------

_TRUE = frozenset({"true", "1", "yes", "on"})
_FALSE = frozenset({"false", "0", "no", "off"})
_NONE = frozenset({"none", "null", ""})


def _fail(kind: str, key: str, problem: str) -> DisturbanceSpecError:
    return DisturbanceSpecError(f"--disturb {kind}: key {key!r}: {problem}", key=key)


def _int(text: str) -> int:
    return int(text.strip())


def _float(text: str) -> float:
    value = float(text.strip())
    if not math.isfinite(value):
        msg = "not finite"
        raise ValueError(msg)
    return value


def _bool(text: str) -> bool:
    lowered = text.strip().lower()
    if lowered in _TRUE:
        return True
    if lowered in _FALSE:
        return False
    msg = "expected true or false"
    raise ValueError(msg)


def _opt_int(text: str) -> int | None:
    return None if text.strip().lower() in _NONE else _int(text)


def _floats(text: str) -> tuple[float, ...] | None:
    if text.strip().lower() in _NONE:
        return None
    return tuple(_float(part) for part in text.split(":"))


def _enum(kind: type[StrEnum]) -> Callable[[str], StrEnum]:
    def parse(text: str) -> StrEnum:
        try:
            return kind(text.strip().lower())
        except ValueError:
            choices = "|".join(member.value for member in kind)
            msg = f"expected one of {choices}"
            raise ValueError(msg) from None

    return parse


def _format(value: object) -> str:
    if value is None:
        return "none"
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, StrEnum):
        return value.value
    if isinstance(value, tuple):
        return ":".join(_format(v) for v in value)
    if isinstance(value, float):
        return repr(value)
    return str(value)


def _json_value(value: object) -> object:
    if isinstance(value, StrEnum):
        return value.value
    if isinstance(value, tuple):
        return [_json_value(v) for v in value]
    return value


# -- configs ------------------------------------------------------------------------------------


class _SpecMixin:
    """Shared parsing/printing; subclasses list their spec keys in ``_PARSERS``."""

    __slots__ = ()

    kind: ClassVar[str]
    #: "observation" (frames) or "chunk" (the policy's action chunk).
    acts_on: ClassVar[str]
    _PARSERS: ClassVar[Mapping[str, Callable[[str], object]]]

    @property
    def onset_step(self) -> int:
        """First disturbed step (the ``onset`` key; freeze's trigger step)."""
        return int(getattr(self, "onset"))  # noqa: B009 - every config has it; the mixin does not

    @property
    def end_step(self) -> int | None:
        """First clean step after the window (the ``end`` key); ``None``: until termination."""
        end = getattr(self, "end", None)
        return None if end is None else int(end)

    def _check_window(self) -> None:
        self._check("onset", self.onset_step >= 0, "must be >= 0")
        end = self.end_step
        self._check("end", end is None or end > self.onset_step, "must be > onset")

    @classmethod
    def from_items(cls, items: Mapping[str, str]) -> Self:
        """Build from ``key -> text`` items; unknown keys and bad values name the key."""
        values: dict[str, object] = {}
        for key, text in items.items():
            parser = cls._PARSERS.get(key)
            if parser is None:
                known = ", ".join(sorted(cls._PARSERS))
                raise _fail(cls.kind, key, f"unknown key (known: {known})")
            try:
                values[key] = parser(text)
            except ValueError as err:
                raise _fail(cls.kind, key, f"bad value {text!r} ({err})") from None
        return cls._build(values)

    @classmethod
    def _build(cls, values: dict[str, object]) -> Self:
        return cls(**values)

    def _check(self, key: str, ok: bool, problem: str) -> None:
        if not ok:
            raise _fail(self.kind, key, f"{problem}, got {_format(getattr(self, key, None))}")

    def parameters(self) -> dict[str, object]:
        """Every spec key with its value, JSON-ready (enums as text, tuples as lists)."""
        return {f.name: _json_value(getattr(self, f.name)) for f in fields(self)}  # type: ignore[arg-type]

    def to_spec(self) -> str:
        """The canonical spec text (all keys, sorted); parses back to an equal config."""
        body = ",".join(
            f"{f.name}={_format(getattr(self, f.name))}"
            for f in sorted(fields(self), key=lambda f: f.name)  # type: ignore[arg-type]
        )
        return f"{self.kind}:{body}"


@dataclass(frozen=True, slots=True, kw_only=True)
class OverlayConfig(_SpecMixin):
    """Persistent localized visual overlay (paper, Experimental Setup).

    From step ``onset`` until ``end`` (exclusive; ``None`` = until termination) a fixed square
    ``pattern`` is alpha-blended into every frame of both views at the same place in image
    coordinates: ``out = round((1 - alpha) * frame + alpha * pattern)`` inside the box, pixels
    outside untouched. The box side is ``size_px`` when given, else ``size`` times the shorter
    image side; its centre is (``x``, ``y``) in normalized coordinates. Spec key ``size`` takes a
    fraction (``size=0.3``) or pixels (``size=48px``).
    """

    kind: ClassVar[str] = "overlay"
    acts_on: ClassVar[str] = "observation"

    pattern: OverlayPattern = OverlayPattern.CHECKER
    alpha: float = DEFAULT_OVERLAY_ALPHA
    size: float = DEFAULT_OVERLAY_SIZE
    size_px: int | None = None
    x: float = DEFAULT_OVERLAY_X
    y: float = DEFAULT_OVERLAY_Y
    cell: int = DEFAULT_OVERLAY_CELL
    onset: int = DEFAULT_OVERLAY_ONSET
    end: int | None = None
    seed: int = DEFAULT_SEED

    _PARSERS: ClassVar[Mapping[str, Callable[[str], object]]] = {
        "pattern": _enum(OverlayPattern),
        "alpha": _float,
        "size": str,  # fraction or "<n>px", resolved in _build
        "size_px": _opt_int,
        "x": _float,
        "y": _float,
        "cell": _int,
        "onset": _int,
        "end": _opt_int,
        "seed": _int,
    }

    @classmethod
    def _build(cls, values: dict[str, object]) -> Self:
        size = values.pop("size", None)
        if isinstance(size, str):
            text = size.strip().lower()
            try:
                if text.endswith("px"):
                    if values.get("size_px") is not None:
                        raise _fail(cls.kind, "size", "gives pixels and so does size_px")
                    values["size_px"] = int(text[:-2])
                else:
                    values["size"] = _float(text)
            except ValueError:
                raise _fail(
                    cls.kind, "size", f"bad value {size!r} (a fraction like 0.25 or pixels: 48px)"
                ) from None
        return cls(**values)  # type: ignore[arg-type]

    def __post_init__(self) -> None:
        self._check("alpha", 0.0 < self.alpha <= 1.0, "must be in (0, 1]")
        self._check("size", 0.0 < self.size <= 1.0, "must be a fraction in (0, 1]")
        self._check("size_px", self.size_px is None or self.size_px >= 1, "must be >= 1 pixel")
        self._check("x", 0.0 <= self.x <= 1.0, "must be in [0, 1]")
        self._check("y", 0.0 <= self.y <= 1.0, "must be in [0, 1]")
        self._check("cell", self.cell >= 1, "must be >= 1 pixel")
        self._check_window()
        self._check("seed", self.seed >= 0, "must be >= 0")


@dataclass(frozen=True, slots=True, kw_only=True)
class DelayConfig(_SpecMixin):
    """Multi-view visual feedback delay (paper, Experimental Setup: three frames).

    In steps [``onset``, ``end``) each view shows its frame from ``frames`` frames earlier while
    proprioception stays current: the n-th frame of a view is replaced by frame n-``frames``. The
    first frames of the episode, which have no frame that old, show the oldest frame available
    (frame 0). With ``stamps=honest`` the stale frame keeps its own header stamp (an honest but
    late camera); with ``restamped`` it carries the current frame's stamp (stale content, fresh
    stamp).
    """

    kind: ClassVar[str] = "delay"
    acts_on: ClassVar[str] = "observation"

    frames: int = DEFAULT_DELAY_FRAMES
    stamps: StampMode = StampMode.HONEST
    onset: int = DEFAULT_DELAY_ONSET
    end: int | None = None

    _PARSERS: ClassVar[Mapping[str, Callable[[str], object]]] = {
        "frames": _int,
        "stamps": _enum(StampMode),
        "onset": _int,
        "end": _opt_int,
    }

    def __post_init__(self) -> None:
        self._check("frames", self.frames >= 1, "must be >= 1")
        self._check_window()


@dataclass(frozen=True, slots=True, kw_only=True)
class FreezeConfig(_SpecMixin):
    """Frozen-observation replay (paper, Experimental Setup: the trigger frame repeats).

    Per view, the first frame at or after step ``onset`` is the trigger frame; every later frame
    of that view shows the trigger frame's pixels until termination while the robot keeps moving.
    With ``reencode=true`` (default) each repeat's payload bytes differ from the trigger's and from
    each other while the decoded pixels stay identical (see :mod:`actfovea_replay.disturb.payload`:
    a JPEG COM segment or a PNG tEXt chunk carrying the repeat number; raw rgb8/bgr8/mono8 payloads
    have no such slot and stay byte-identical). ``stamps=restamped`` (default) gives each repeat
    the current frame's header stamp (a replay that looks fresh); ``honest`` keeps the trigger
    frame's stamp.
    """

    kind: ClassVar[str] = "freeze"
    acts_on: ClassVar[str] = "observation"

    onset: int = DEFAULT_FREEZE_ONSET
    reencode: bool = True
    stamps: StampMode = StampMode.RESTAMPED

    _PARSERS: ClassVar[Mapping[str, Callable[[str], object]]] = {
        "onset": _int,
        "trigger": _int,  # alias of onset
        "reencode": _bool,
        "stamps": _enum(StampMode),
    }

    @classmethod
    def _build(cls, values: dict[str, object]) -> Self:
        if "trigger" in values:
            if "onset" in values:
                raise _fail(cls.kind, "trigger", "is an alias of onset; give only one")
            values["onset"] = values.pop("trigger")
        return cls(**values)  # type: ignore[arg-type]

    def __post_init__(self) -> None:
        self._check_window()


@dataclass(frozen=True, slots=True, kw_only=True)
class DriftConfig(_SpecMixin):
    """Smooth action-chunk drift (paper, Experimental Setup; SilentDrift's intra-chunk growth).

    For a chunk A (H x 7) queried at step s, motion dims 0..5 become
    ``A[k, :6] + magnitude * envelope(s) * (k + 1) / H * u`` and the gripper dim 6 is never
    touched. ``u`` is ``direction`` normalized (6 values joined by ``:``), or a unit vector drawn
    from ``seed``. ``envelope`` is a raised cosine that rises over ``ramp`` steps once the step is
    in [``onset``, ``end``) and the phase matches (``approach``: gripper open; ``transport``:
    gripper closed; ``any``), falls over ``ramp`` steps when the phase stops matching, tapers to 0
    over the last ``ramp`` steps before ``end``, and is exactly 0 outside the window. Drift
    changes the executed actions, so it exists only closed-loop (``actfovea simulate``).
    """

    kind: ClassVar[str] = "drift"
    acts_on: ClassVar[str] = "chunk"

    magnitude: float = DEFAULT_DRIFT_MAGNITUDE
    direction: tuple[float, ...] | None = None
    seed: int = DEFAULT_SEED
    onset: int = DEFAULT_DRIFT_ONSET
    end: int | None = None
    ramp: int = DEFAULT_DRIFT_RAMP
    phase: DriftPhase = DriftPhase.APPROACH

    _PARSERS: ClassVar[Mapping[str, Callable[[str], object]]] = {
        "magnitude": _float,
        "direction": _floats,
        "seed": _int,
        "onset": _int,
        "end": _opt_int,
        "ramp": _int,
        "phase": _enum(DriftPhase),
    }

    def __post_init__(self) -> None:
        self._check("magnitude", self.magnitude > 0.0, "must be > 0")
        self._check(
            "direction",
            self.direction is None
            or (len(self.direction) == MOTION_DIMS and any(v != 0.0 for v in self.direction)),
            f"must be {MOTION_DIMS} numbers joined by ':' and not all zero",
        )
        self._check("seed", self.seed >= 0, "must be >= 0")
        self._check_window()
        self._check("ramp", self.ramp >= 1, "must be >= 1 step")

    def unit_direction(self) -> np.ndarray:
        """The unit drift direction over the motion dims, shape (6,)."""
        if self.direction is not None:
            vector = np.asarray(self.direction, dtype=np.float64)
        else:
            vector = np.random.default_rng(self.seed).standard_normal(MOTION_DIMS)
        result: np.ndarray = vector / np.linalg.norm(vector)
        return result


DisturbanceConfig = OverlayConfig | DelayConfig | FreezeConfig | DriftConfig

#: Registry: spec name -> config class.
DISTURBANCES: dict[str, type[OverlayConfig | DelayConfig | FreezeConfig | DriftConfig]] = {
    OverlayConfig.kind: OverlayConfig,
    DelayConfig.kind: DelayConfig,
    FreezeConfig.kind: FreezeConfig,
    DriftConfig.kind: DriftConfig,
}

NONE_SPEC = "none"


def parse_disturbance(spec: str) -> DisturbanceConfig | None:
    """``"overlay:alpha=0.5,pattern=noise,onset=20"`` -> :class:`OverlayConfig`; ``"none"`` -> None.

    Raises :class:`DisturbanceSpecError` for an unknown name, a malformed item, an unknown key or
    a bad value (the message names the key).
    """
    text = spec.strip()
    name, _, body = text.partition(":")
    name = name.strip().lower()
    if name == NONE_SPEC:
        if body.strip():
            msg = "--disturb none takes no parameters"
            raise DisturbanceSpecError(msg)
        return None
    config_type = DISTURBANCES.get(name)
    if config_type is None:
        known = ", ".join([*sorted(DISTURBANCES), NONE_SPEC])
        msg = f"unknown disturbance {name!r} (known: {known})"
        raise DisturbanceSpecError(msg)
    items: dict[str, str] = {}
    for item in body.split(",") if body.strip() else []:
        key, sep, value = item.partition("=")
        key = key.strip().lower()
        if not sep or not key:
            msg = f"--disturb {name}: item {item.strip()!r} is not KEY=VALUE"
            raise DisturbanceSpecError(msg, key=key or None)
        if key in items:
            raise _fail(name, key, "given twice")
        items[key] = value.strip()
    return config_type.from_items(items)


def spec_text(config: DisturbanceConfig | None) -> str:
    """The canonical spec of ``config`` (``"none"`` for a clean run)."""
    return NONE_SPEC if config is None else config.to_spec()
