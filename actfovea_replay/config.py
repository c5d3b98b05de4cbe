"""The one typed configuration tree. Defaults are the paper's constants where it fixes one.

Loaded from YAML or JSON, validated against ``schemas/config.schema.json``, and written into every
report (``to_dict``) so a run can be reproduced. Later components (foveation, monitor, router,
verifier, executor) add their own sections here.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import yaml

from actfovea_replay.errors import ConfigError
from actfovea_replay.schemas import validate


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

    def __post_init__(self) -> None:
        if self.header_lag_warn_ms < 0:
            msg = f"ingest.header_lag_warn_ms must be >= 0, got {self.header_lag_warn_ms!r}"
            raise ConfigError(msg)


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

    def to_dict(self) -> dict[str, Any]:
        """A JSON-ready dict (tuples as lists), as embedded in reports."""
        result: dict[str, Any] = json.loads(json.dumps(asdict(self)))
        return result

    @classmethod
    def from_dict(cls, document: dict[str, Any], *, file: str = "<config>") -> ActFoveaConfig:
        """Validate ``document`` against the schema and build the config; absent keys: defaults."""
        validate(document, "config", file=file)
        ingest = document.get("ingest", {})
        kinematics = dict(document.get("kinematics", {}))
        if "tcp_link_candidates" in kinematics:
            kinematics["tcp_link_candidates"] = tuple(kinematics["tcp_link_candidates"])
        return cls(ingest=IngestConfig(**ingest), kinematics=KinematicsConfig(**kinematics))

    @classmethod
    def load(cls, path: Path) -> ActFoveaConfig:
        """Read a YAML or JSON config file."""
        try:
            text = path.read_text(encoding="utf-8")
            document = json.loads(text) if path.suffix == ".json" else yaml.safe_load(text)
        except (OSError, json.JSONDecodeError, yaml.YAMLError) as err:
            msg = f"cannot read config: {err}"
            raise ConfigError(msg, file=path.name) from err
        if document is None:
            document = {}
        if not isinstance(document, dict):
            msg = "config must be a mapping"
            raise ConfigError(msg, file=path.name)
        return cls.from_dict(document, file=path.name)
