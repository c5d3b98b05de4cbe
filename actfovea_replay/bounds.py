"""Upper bounds every config number has unless its section names a tighter one.

Every config value has a documented range (``schemas/config.schema.json``): a count of steps,
frames or pixels is at most :data:`INT_CEILING`, any other number at most
:data:`FLOAT_CEILING`, so a typo like ``work_size: 100000000`` is refused at load time instead
of asking OpenCV for 10^16 bytes. Sections whose values size buffers name tighter maxima.
"""

from __future__ import annotations

import math
from dataclasses import fields

from actfovea_replay.errors import ConfigError

#: Largest integer config value (steps, frames, pixels, samples): 100,000.
INT_CEILING = 100_000
#: Largest other config value (thresholds, weights, scales, times): 10^6.
FLOAT_CEILING = 1_000_000.0


def ceiling_for(value: int | float) -> float:
    """The generic upper bound of a config number of ``value``'s type."""
    return INT_CEILING if isinstance(value, int) else FLOAT_CEILING


def within(value: float, low: float, high: float) -> bool:
    """``low <= value <= high`` and finite (NaN and infinities are never in range)."""
    return math.isfinite(value) and low <= value <= high


def check_ceilings(section: object, name: str, *, checked: tuple[str, ...] = ()) -> None:
    """Raise :class:`ConfigError` (``<name>.<field> ...``) for a number of ``section`` (a
    config dataclass) beyond its generic ceiling, or not finite; fields in ``checked`` have
    their own bounds."""
    for spec in fields(section):  # type: ignore[arg-type]
        value = getattr(section, spec.name)
        if spec.name in checked or isinstance(value, bool) or not isinstance(value, int | float):
            continue
        ceiling = ceiling_for(value)
        if not within(value, -ceiling, ceiling):
            msg = f"{name}.{spec.name} must be finite and within +/-{ceiling:g}, got {value!r}"
            raise ConfigError(msg)
