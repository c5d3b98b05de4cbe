"""Reading the small text files given beside a log (config, topic map, sidecars, metadata.yaml).

Each is read as strict UTF-8 and parsed as YAML or JSON; every way that can fail (an OS error,
bytes that are not UTF-8, a syntax error, nesting deep enough to exhaust the parser's recursion)
becomes one :class:`TextFileError` with a one-line reason, which the caller turns into its own
error naming the file. Documents nested deeper than :data:`MAX_NESTING` are refused too: no
file of this project needs more than a handful of levels, and deeper ones would overflow the
recursion of validation later.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import yaml

#: Deepest nesting of mappings and lists a document may have.
MAX_NESTING = 64


class TextFileError(ValueError):
    """A text file could not be read or parsed; the message is the one-line reason."""


def read_text(path: Path) -> str:
    """The file's text, decoded as strict UTF-8."""
    try:
        data = path.read_bytes()
    except OSError as err:
        raise TextFileError(err.strerror or type(err).__name__) from err
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as err:
        msg = f"not UTF-8 text (byte 0x{data[err.start]:02x} at offset {err.start})"
        raise TextFileError(msg) from err


def parse_yaml(text: str, loader: type[Any] = yaml.SafeLoader) -> Any:
    """``text`` parsed as YAML with ``loader`` (safe by default), nesting checked."""
    try:
        document = yaml.load(text, Loader=loader)
    except yaml.YAMLError as err:
        raise TextFileError(" ".join(str(err).split())) from err
    except RecursionError as err:
        raise TextFileError(f"nested deeper than {MAX_NESTING} levels") from err
    check_nesting(document)
    return document


def parse_json(text: str) -> Any:
    """``text`` parsed as JSON, nesting checked."""
    try:
        document = json.loads(text)
    except json.JSONDecodeError as err:
        raise TextFileError(str(err)) from err
    except RecursionError as err:
        raise TextFileError(f"nested deeper than {MAX_NESTING} levels") from err
    check_nesting(document)
    return document


def load_document(path: Path, *, loader: type[Any] = yaml.SafeLoader) -> Any:
    """Read ``path`` and parse it: JSON for a ``.json`` file, YAML otherwise."""
    text = read_text(path)
    return parse_json(text) if path.suffix == ".json" else parse_yaml(text, loader)


def check_nesting(document: Any, limit: int = MAX_NESTING) -> None:
    """Raise :class:`TextFileError` when ``document`` nests deeper than ``limit`` (iteratively,
    so the check itself cannot overflow)."""
    stack: list[tuple[Any, int]] = [(document, 0)]
    deepest: dict[int, int] = {}
    while stack:
        value, depth = stack.pop()
        if not isinstance(value, dict | list):
            continue
        if depth >= limit:
            raise TextFileError(f"nested deeper than {limit} levels")
        # YAML aliases share objects: each is walked again only when reached deeper.
        if deepest.get(id(value), -1) >= depth:
            continue
        deepest[id(value)] = depth
        children = value.values() if isinstance(value, dict) else value
        stack.extend((child, depth + 1) for child in children)
