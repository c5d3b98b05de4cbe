"""JSON Schemas shipped in ``schemas/`` (inside the wheel as ``actfovea_replay/_schemas``)."""

from __future__ import annotations

import json
from functools import cache
from pathlib import Path
from typing import Any

import jsonschema

from actfovea_replay.errors import ConfigError


def schema_dir() -> Path:
    """The folder holding the schemas, for an installed wheel or a source checkout."""
    packaged = Path(__file__).parent / "_schemas"
    return packaged if packaged.is_dir() else Path(__file__).parent.parent / "schemas"


@cache
def load_schema(name: str) -> dict[str, Any]:
    """The parsed schema ``schemas/<name>.schema.json``."""
    schema: dict[str, Any] = json.loads((schema_dir() / f"{name}.schema.json").read_text())
    return schema


def validate(document: object, name: str, *, file: str) -> None:
    """Raise :class:`ConfigError` naming ``file`` and the failing path when invalid."""
    validator = jsonschema.Draft202012Validator(load_schema(name))
    errors = sorted(validator.iter_errors(document), key=lambda e: list(e.absolute_path))
    if errors:
        error = errors[0]
        where = "/".join(str(part) for part in error.absolute_path) or "(top level)"
        msg = f"invalid {name.replace('_', ' ')} at {where}: {error.message}"
        raise ConfigError(msg, file=file)
