"""The one typed configuration tree. Defaults are ours: the paper fixes almost no numbers.

Loaded from YAML or JSON, validated against ``schemas/config.schema.json`` (generated from these
dataclasses by :mod:`actfovea_replay.config_schema`), and written into every report (``to_dict``
and ``config_hash``) so a run can be reproduced. Every section is a frozen dataclass; a section's
fields, their types and the comments above them are the single source of the schema and of the
config table in ``docs/method.md``.
"""

from __future__ import annotations

import difflib
import hashlib
import json
import math
import re
import types
from collections.abc import Mapping
from dataclasses import asdict, dataclass, field, fields
from enum import Enum
from functools import cache
from pathlib import Path
from typing import Any, Literal, Union, get_args, get_origin, get_type_hints

import jsonschema

from actfovea_replay.bounds import check_ceilings
from actfovea_replay.errors import ConfigError
from actfovea_replay.jsonready import canonical_json
from actfovea_replay.model.messages import DEFAULT_MAX_IMAGE_PIXELS
from actfovea_replay.schemas import load_schema
from actfovea_replay.settings.chunk_geometry import ChunkGeometryConfig
from actfovea_replay.settings.foveation import FoveationConfig
from actfovea_replay.settings.monitor import (
    DriftEvidenceConfig,
    OverlayEvidenceConfig,
    ReferenceConfig,
    RiskConfig,
    RouterConfig,
    TemporalConfig,
)
from actfovea_replay.settings.safeguard import (
    BaselineConfig,
    ExecutorConfig,
    OpenPiConfig,
    RecoveryConfig,
    VerifierConfig,
)
from actfovea_replay.textfiles import TextFileError, load_document

#: Upper bound of ``ingest.max_image_pixels`` (16384 x 16384: 800 MB of RGB for one frame).
MAX_IMAGE_PIXELS_LIMIT = 16384 * 16384


@dataclass(frozen=True, slots=True, kw_only=True)
class IngestConfig:
    """How logs are read."""

    # Frame that fixed cameras and the robot base hang from in /tf_static (REP-105 "world"/"map").
    world_frame: str = "world"
    # `info` flags a topic whose median header-stamp age at recording exceeds this (ms); ROS
    # time-sync diagnostics use the same kind of stamp-age check.
    header_lag_warn_ms: float = 50.0
    # When a camera has both raw and compressed topics, read the raw (lossless) one.
    prefer_raw_images: bool = True
    # Largest image (width x height pixels) a frame may declare; larger frames, and JPEG/PNG
    # frames whose header declares no size, are dropped before decoding (a decompression bomb
    # of a few KB can declare 20000 x 20000). Default 8192 x 8192.
    max_image_pixels: int = DEFAULT_MAX_IMAGE_PIXELS

    def __post_init__(self) -> None:
        if self.header_lag_warn_ms < 0:
            msg = f"ingest.header_lag_warn_ms must be >= 0, got {self.header_lag_warn_ms!r}"
            raise ConfigError(msg)
        if not 1 <= self.max_image_pixels <= MAX_IMAGE_PIXELS_LIMIT:
            msg = (
                f"ingest.max_image_pixels must be in [1, {MAX_IMAGE_PIXELS_LIMIT}], "
                f"got {self.max_image_pixels!r}"
            )
            raise ConfigError(msg)
        check_ceilings(self, "ingest", checked=("max_image_pixels",))


@dataclass(frozen=True, slots=True, kw_only=True)
class KinematicsConfig:
    """Forward kinematics of the logged robot."""

    # "mujoco" (core) or "torch" (pytorch-kinematics, the [torch] extra).
    backend: str = "mujoco"
    # Links tried, in order, as the gripper pinch center when the policy names no ee_link.
    tcp_link_candidates: tuple[str, ...] = ("tcp", "panda_tcp", "tool0", "ee_link")

    def __post_init__(self) -> None:
        if self.backend not in ("mujoco", "torch"):
            msg = f"kinematics.backend must be 'mujoco' or 'torch', got {self.backend!r}"
            raise ConfigError(msg)


@dataclass(frozen=True, slots=True, kw_only=True)
class ActFoveaConfig:
    """Every tunable value of every command."""

    ingest: IngestConfig = field(default_factory=IngestConfig)
    kinematics: KinematicsConfig = field(default_factory=KinematicsConfig)
    reference: ReferenceConfig = field(default_factory=ReferenceConfig)
    foveation: FoveationConfig = field(default_factory=FoveationConfig)
    temporal: TemporalConfig = field(default_factory=TemporalConfig)
    overlay: OverlayEvidenceConfig = field(default_factory=OverlayEvidenceConfig)
    chunk_geometry: ChunkGeometryConfig = field(default_factory=ChunkGeometryConfig)
    drift: DriftEvidenceConfig = field(default_factory=DriftEvidenceConfig)
    risk: RiskConfig = field(default_factory=RiskConfig)
    router: RouterConfig = field(default_factory=RouterConfig)
    recovery: RecoveryConfig = field(default_factory=RecoveryConfig)
    verifier: VerifierConfig = field(default_factory=VerifierConfig)
    executor: ExecutorConfig = field(default_factory=ExecutorConfig)
    openpi: OpenPiConfig = field(default_factory=OpenPiConfig)
    baselines: BaselineConfig = field(default_factory=BaselineConfig)

    def to_dict(self) -> dict[str, Any]:
        """A JSON-ready dict (tuples as lists), as embedded in reports."""
        result: dict[str, Any] = json.loads(json.dumps(asdict(self)))
        return result

    def config_hash(self) -> str:
        """``sha256:<hex>`` of the canonical JSON of :meth:`to_dict` (sorted keys, no spaces)."""
        return config_hash(self.to_dict())

    @classmethod
    def from_dict(cls, document: Mapping[str, Any], *, file: str = "<config>") -> ActFoveaConfig:
        """Validate ``document`` against the schema and build the config; absent keys: defaults.

        Raises :class:`ConfigError` (exit code 2) with a one-line message naming
        ``section.key`` for an unknown key, a value of the wrong type or one out of bounds.
        """
        _validate_against_schema(document, file=file)
        sections = config_sections()
        unknown = sorted(str(key) for key in document if key not in sections)
        if unknown:  # the schema already refuses these; kept in case it is stale
            raise _unknown_key_error(unknown[0], sections, file=file)
        built: dict[str, Any] = {}
        for name, section in sections.items():
            values = document.get(name, {})
            if not isinstance(values, Mapping):
                msg = f"invalid config at {name}: expected a mapping, got {_short(values)}"
                raise ConfigError(msg, file=file)
            built[name] = _build_section(name, section, values, file=file)
        return cls(**built)

    @classmethod
    def load(cls, path: Path) -> ActFoveaConfig:
        """Read a YAML or JSON config file."""
        try:
            document = load_document(path)
        except TextFileError as err:
            msg = f"cannot read config: {err}"
            raise ConfigError(msg, file=path.name) from err
        if document is None:
            document = {}
        if not isinstance(document, dict):
            msg = "config must be a mapping"
            raise ConfigError(msg, file=path.name)
        return cls.from_dict(document, file=path.name)


# ------------------------------------------------------------------ introspection of sections


@cache
def config_sections() -> dict[str, type]:
    """Section name -> its dataclass, in :class:`ActFoveaConfig` field order."""
    hints = get_type_hints(ActFoveaConfig)
    return {spec.name: hints[spec.name] for spec in fields(ActFoveaConfig)}


@cache
def field_types(section: type) -> dict[str, Any]:
    """Field name -> resolved type annotation of one section dataclass, in field order."""
    hints = get_type_hints(section)
    return {spec.name: hints[spec.name] for spec in fields(section) if spec.init}


# ----------------------------------------------------------------------------- validation


def _short(value: object) -> str:
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def _unknown_key_error(
    key: str, known: Mapping[str, Any], *, prefix: str = "", file: str
) -> ConfigError:
    where = f"{prefix}{key}"
    close = difflib.get_close_matches(key, [str(k) for k in known], n=1)
    hint = f"; did you mean {close[0]!r}?" if close else f"; known keys: {', '.join(known)}"
    kind = "key" if prefix else "section"
    return ConfigError(f"invalid config at {where}: unknown {kind}{hint}", file=file)


def _validate_against_schema(document: Mapping[str, Any], *, file: str) -> None:
    """Raise a one-line :class:`ConfigError` for the first schema violation (by path)."""
    validator = jsonschema.Draft202012Validator(load_schema("config"))
    errors = sorted(
        validator.iter_errors(document),
        key=lambda e: ([str(part) for part in e.absolute_path], e.message),
    )
    if not errors:
        return
    error = errors[0]
    path = [str(part) for part in error.absolute_path]
    hint = ""
    if error.validator == "additionalProperties" and isinstance(error.instance, Mapping):
        allowed = error.schema.get("properties", {})
        unexpected = sorted(str(key) for key in error.instance if key not in allowed)
        if unexpected:
            path.append(unexpected[0])
            close = difflib.get_close_matches(unexpected[0], list(allowed), n=1)
            if close:
                hint = f"; did you mean {close[0]!r}?"
    elif error.validator == "type" and isinstance(error.instance, str):
        try:
            float(error.instance)
        except ValueError:
            pass
        else:
            hint = " (YAML 1.1 reads a number like 1e-3 as a string: write 1.0e-3)"
    where = ".".join(path) or "(top level)"
    more = f" (and {len(errors) - 1} more)" if len(errors) > 1 else ""
    message = " ".join(error.message.split())
    raise ConfigError(f"invalid config at {where}: {message}{hint}{more}", file=file)


class _MismatchError(Exception):
    """A value that does not fit a field's type."""


def _describe(annotation: Any) -> str:
    origin = get_origin(annotation)
    args = get_args(annotation)
    if origin in (Union, types.UnionType):
        return " or ".join("null" if a is type(None) else _describe(a) for a in args)
    if origin is tuple:
        return f"a list of {_describe(args[0]).removeprefix('a ').removeprefix('an ')}s"
    if origin is Literal:
        return "one of " + ", ".join(repr(a) for a in args)
    names = {bool: "a boolean", int: "an integer", float: "a number", str: "a string"}
    if annotation in names:
        return names[annotation]
    if isinstance(annotation, type) and issubclass(annotation, Enum):
        return "one of " + ", ".join(repr(member.value) for member in annotation)
    return repr(annotation)


def _convert(value: Any, annotation: Any) -> Any:
    """``value`` (parsed JSON/YAML) as an instance of ``annotation``; lists become tuples."""
    origin = get_origin(annotation)
    args = get_args(annotation)
    if origin in (Union, types.UnionType):
        if value is None and type(None) in args:
            return None
        for option in args:
            if option is type(None):
                continue
            try:
                return _convert(value, option)
            except _MismatchError:
                continue
        raise _MismatchError
    if annotation is Any:
        return value
    if annotation is bool:
        if isinstance(value, bool):
            return value
    elif annotation is int:
        if isinstance(value, int) and not isinstance(value, bool):
            return value
        if isinstance(value, float) and value.is_integer():
            return int(value)
    elif annotation is float:
        if isinstance(value, int | float) and not isinstance(value, bool):
            return float(value)
    elif annotation is str:
        if isinstance(value, str):
            return value
    elif origin is tuple:
        if isinstance(value, list | tuple):
            if len(args) == 2 and args[1] is Ellipsis:
                return tuple(_convert(item, args[0]) for item in value)
            if len(args) == len(value):
                return tuple(_convert(item, kind) for item, kind in zip(value, args, strict=True))
    elif origin is Literal:
        if value in args:
            return value
    elif isinstance(annotation, type) and issubclass(annotation, Enum):
        try:
            return annotation(value)
        except ValueError:
            pass
    raise _MismatchError


def _finite(value: Any) -> bool:
    if isinstance(value, float):
        return math.isfinite(value)
    if isinstance(value, tuple):
        return all(_finite(item) for item in value)
    return True


def _build_section(name: str, section: type, values: Mapping[str, Any], *, file: str) -> Any:
    """One section from its mapping: unknown keys, types and the section's own checks."""
    kinds = field_types(section)
    kwargs: dict[str, Any] = {}
    for key, value in values.items():
        if key not in kinds:  # the schema already refuses these; kept in case it is stale
            raise _unknown_key_error(str(key), kinds, prefix=f"{name}.", file=file)
        try:
            converted = _convert(value, kinds[key])
        except _MismatchError:
            expected = _describe(kinds[key])
            msg = f"invalid config at {name}.{key}: expected {expected}, got {_short(value)}"
            raise ConfigError(msg, file=file) from None
        if not _finite(converted):
            msg = f"invalid config at {name}.{key}: must be finite, got {_short(value)}"
            raise ConfigError(msg, file=file)
        kwargs[key] = converted
    try:
        return section(**kwargs)
    except ConfigError as err:
        # Sections name their keys "<ClassName>.<key> ..." or "<section>.<key> ...".
        pattern = rf"^(?:{re.escape(section.__name__)}|{re.escape(name)})\.(\S+) (.*)$"
        match = re.match(pattern, err.message, flags=re.DOTALL)
        if match is None:
            msg = f"invalid config in {name}: {err.message}"
        else:
            msg = f"invalid config at {name}.{match.group(1)}: {match.group(2)}"
        raise ConfigError(msg, file=file) from None


def config_hash(config: Mapping[str, Any]) -> str:
    """``sha256:<hex>`` of the canonical JSON of a resolved config."""
    return "sha256:" + hashlib.sha256(canonical_json(config).encode()).hexdigest()
