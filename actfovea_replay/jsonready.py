"""Plain JSON values for the reports: numpy and enums converted, floats rounded (pure).

Every JSON output rounds its floats to a fixed number of significant digits, so reports are
byte-identical across runs and diffs show real changes rather than the last bits of a float.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterable, Mapping
from enum import Enum
from typing import Any, Final

import numpy as np

REPORT_DIGITS: Final = 10
"""Significant digits of every float in the audit's JSON outputs (config values excepted)."""


def round_float(value: float | None, digits: int = REPORT_DIGITS) -> float | None:
    """``value`` to ``digits`` significant digits; ``None`` for None, NaN and infinities."""
    if value is None or not math.isfinite(value):
        return None
    rounded = float(f"{value:.{digits}g}")
    return 0.0 if rounded == 0 else rounded


def json_ready(value: Any, *, keep_exact: Iterable[str] = (), digits: int = REPORT_DIGITS) -> Any:
    """A copy of ``value`` with plain JSON types only and every float rounded to ``digits``.

    numpy scalars and arrays become numbers and lists, enums their values, tuples lists; the
    top-level keys in ``keep_exact`` (the resolved config) are copied without rounding.
    """
    exact = frozenset(keep_exact)
    if isinstance(value, Mapping) and exact:
        return {
            str(key): item if key in exact else json_ready(item, digits=digits)
            for key, item in value.items()
        }
    if isinstance(value, Enum):
        return json_ready(value.value, digits=digits)
    if isinstance(value, bool | np.bool_):
        return bool(value)
    if isinstance(value, int | np.integer):
        return int(value)
    if isinstance(value, float | np.floating):
        return round_float(float(value), digits)
    if value is None or isinstance(value, str):
        return value
    if isinstance(value, Mapping):
        return {str(key): json_ready(item, digits=digits) for key, item in value.items()}
    if isinstance(value, np.ndarray):
        return json_ready(value.tolist(), digits=digits)
    if isinstance(value, list | tuple):
        return [json_ready(item, digits=digits) for item in value]
    msg = f"cannot write {type(value).__name__} into a JSON report"
    raise TypeError(msg)


def canonical_json(document: object) -> str:
    """Compact JSON with sorted keys (the form that hashes are taken over)."""
    return json.dumps(document, sort_keys=True, separators=(",", ":"), allow_nan=False)
