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


class CheckedSection:
    """Validation shared by every section: numbers must be finite and within their bounds."""

    _positive: tuple[str, ...] = ()
    _unit: tuple[str, ...] = ()
    #: (field, maximum) of fields bounded tighter than :func:`~actfovea_replay.bounds.ceiling_for`.
    _maximum: tuple[tuple[str, float], ...] = ()

    @classmethod
    def maximum_of(cls, name: str, value: int | float) -> float:
        """The largest value field ``name`` accepts (1 for a unit field)."""
        if name in cls._unit:
            return 1.0
        return dict(cls._maximum).get(name, ceiling_for(value))

    def __post_init__(self) -> None:
        section = type(self).__name__
        for spec in fields(self):  # type: ignore[arg-type]
            value = getattr(self, spec.name)
            if isinstance(value, bool) or not isinstance(value, int | float):
                continue
            if math.isnan(value):
                raise ConfigError(f"{section}.{spec.name} must be a number, got NaN")
            if spec.name in self._positive and not value > 0:
                raise ConfigError(f"{section}.{spec.name} must be > 0, got {value!r}")
            if spec.name in self._unit and not 0.0 <= value <= 1.0:
                raise ConfigError(f"{section}.{spec.name} must be in [0, 1], got {value!r}")
            if value < 0:
                raise ConfigError(f"{section}.{spec.name} must be >= 0, got {value!r}")
            maximum = self.maximum_of(spec.name, value)
            if value > maximum:
                raise ConfigError(f"{section}.{spec.name} must be <= {maximum:g}, got {value!r}")
