"""Per-step monitor output as flat columns (``steps.parquet``): pure, no I/O.

:func:`step_row` turns one :class:`~actfovea_replay.monitor.results.StepResult` into a flat row
of numbers (and the one ``state`` string), so PlotJuggler and pandas load the table directly;
:class:`StepTableBuilder` accumulates rows column-wise in compact arrays (memory stays a few
bytes per cell, whatever the log length) and :meth:`StepTableBuilder.to_arrow` returns the
table with its columns in a deterministic order.

Columns, in order:

* ``step``, ``t_ns`` (int64), ``risk`` (R_t), ``raw_risk`` (r_t), ``risk_ema``, ``state``
  (string), ``state_code`` (int, :data:`~actfovea_replay.monitor.results.STATE_CODES`),
  ``recoverable``, ``hold`` (bool), ``lag_frames`` (float, NaN when not estimated), ``p_cam``,
  ``p_lag``, ``p_cal`` and any other penalty as ``p_<name>`` (sorted);
* ``signal.<name>`` for every router signal (sorted);
* per camera view (sorted): ``<view>.available`` (bool), ``<view>.consistency``,
  ``<view>.confidence``, ``<view>.health_weight``, ``<view>.<component>`` for every name of
  :data:`~actfovea_replay.monitor.results.COMPONENTS` (NaN when unavailable) then any other
  component (sorted), ``<view>.<extra>`` for the raw measurements (sorted), and the points
  ``<view>.contact_x/_y`` (c_t), ``<view>.observed_x/_y`` (c-hat_t) and the overlay box
  ``<view>.overlay_x0/_y0/_x1/_y1`` (NaN when absent).

A cell missing from a row (a signal or extra that appears only at some steps) is NaN; a camera
missing from a step's results is ``available = False`` with NaN scores.
"""

from __future__ import annotations

import math
from array import array
from collections.abc import Iterable, Mapping
from typing import Any

import numpy as np
import pyarrow as pa

from actfovea_replay.arrow_columns import arrow_array, numpy_array
from actfovea_replay.monitor.results import COMPONENTS, CameraEvidence, StepResult

Cell = float | int | str
"""One value of a flat row (``bool`` is an ``int``; only ``state`` is a string)."""

NAN = math.nan

#: The leading columns, in this order.
HEAD_COLUMNS = (
    "step",
    "t_ns",
    "risk",
    "raw_risk",
    "risk_ema",
    "state",
    "state_code",
    "recoverable",
    "hold",
    "lag_frames",
    "p_cam",
    "p_lag",
    "p_cal",
)
#: Penalty keys of :attr:`StepResult.penalties` that have a fixed head column.
HEAD_PENALTIES = ("cam", "lag", "cal")
SIGNAL_PREFIX = "signal."
PENALTY_PREFIX = "p_"
#: Per-camera columns before the components.
CAMERA_HEAD = ("available", "consistency", "confidence", "health_weight")
#: Per-camera point and box columns, after the extras.
CAMERA_TAIL = (
    "contact_x",
    "contact_y",
    "observed_x",
    "observed_y",
    "overlay_x0",
    "overlay_y0",
    "overlay_x1",
    "overlay_y1",
)
_CAMERA_FIXED = frozenset((*CAMERA_HEAD, *COMPONENTS, *CAMERA_TAIL))


def _number(value: float | None) -> float:
    return NAN if value is None else float(value)


def _put(row: dict[str, Cell], name: str, value: Cell) -> None:
    """Add one cell; two sources producing the same column name is a programming error."""
    if name in row:
        msg = f"steps table: column {name!r} produced twice (rename the extra or signal)"
        raise ValueError(msg)
    row[name] = value


def _camera_cells(row: dict[str, Cell], view: str, camera: CameraEvidence) -> None:
    prefix = f"{view}."
    _put(row, prefix + "available", bool(camera.available))
    _put(row, prefix + "consistency", float(camera.consistency))
    _put(row, prefix + "confidence", float(camera.confidence))
    _put(row, prefix + "health_weight", float(camera.health_weight))
    for name in COMPONENTS:
        _put(row, prefix + name, _number(camera.components.get(name)))
    for name in sorted(set(camera.components) - set(COMPONENTS)):
        _put(row, prefix + name, float(camera.components[name]))
    for name in sorted(camera.extras):
        if name in _CAMERA_FIXED:
            msg = f"steps table: camera extra {name!r} clashes with a fixed column of {view}"
            raise ValueError(msg)
        _put(row, prefix + name, float(camera.extras[name]))
    contact = camera.contact_px
    observed = camera.observed_px
    box = camera.overlay_box
    _put(row, prefix + "contact_x", NAN if contact is None else float(contact[0]))
    _put(row, prefix + "contact_y", NAN if contact is None else float(contact[1]))
    _put(row, prefix + "observed_x", NAN if observed is None else float(observed[0]))
    _put(row, prefix + "observed_y", NAN if observed is None else float(observed[1]))
    for index, corner in enumerate(("overlay_x0", "overlay_y0", "overlay_x1", "overlay_y1")):
        _put(row, prefix + corner, NAN if box is None else float(box[index]))


def step_row(result: StepResult) -> dict[str, Cell]:
    """One flat row of ``steps.parquet`` (columns as listed in the module docstring)."""
    row: dict[str, Cell] = {
        "step": int(result.step),
        "t_ns": int(result.t_ns),
        "risk": float(result.risk),
        "raw_risk": float(result.raw_risk),
        "risk_ema": float(result.risk_ema),
        "state": str(result.state.value),
        "state_code": int(result.state_code),
        "recoverable": bool(result.recoverable),
        "hold": bool(result.hold),
        "lag_frames": _number(result.lag_frames),
    }
    for key in HEAD_PENALTIES:
        row[PENALTY_PREFIX + key] = _number(result.penalties.get(key))
    for key in sorted(set(result.penalties) - set(HEAD_PENALTIES)):
        _put(row, PENALTY_PREFIX + key, float(result.penalties[key]))
    for name in sorted(result.signals):
        _put(row, SIGNAL_PREFIX + name, float(result.signals[name]))
    for view in sorted(result.cameras):
        _camera_cells(row, view, result.cameras[view])
    return row


def column_sort_key(name: str) -> tuple[int, str, int, str]:
    """Where ``name`` goes in the table: head, extra penalties, signals, then camera by camera."""
    if name in HEAD_COLUMNS:
        return (0, "", HEAD_COLUMNS.index(name), "")
    if name.startswith(PENALTY_PREFIX):
        return (1, "", 0, name)
    if name.startswith(SIGNAL_PREFIX):
        return (2, "", 0, name)
    view, _, field = name.partition(".")
    if field in CAMERA_HEAD:
        return (3, view, CAMERA_HEAD.index(field), "")
    if field in COMPONENTS:
        return (3, view, len(CAMERA_HEAD) + COMPONENTS.index(field), "")
    if field in CAMERA_TAIL:
        return (3, view, 1000 + CAMERA_TAIL.index(field), "")
    return (3, view, 500, field)  # other components and extras, sorted by name


class _Column:
    """One column's values in a compact array; ``kind`` is fixed by its first value."""

    __slots__ = ("kind", "strings", "values")

    def __init__(self, kind: str) -> None:
        self.kind = kind  # "bool", "int" or "float"; "str" keeps a Python list
        self.values: array[Any] | None = None
        self.strings: list[str] | None = None
        if kind == "str":
            self.strings = []
        else:
            self.values = array({"bool": "b", "int": "q", "float": "d"}[kind])

    @staticmethod
    def kind_of(value: Cell) -> str:
        if isinstance(value, bool):
            return "bool"
        if isinstance(value, int):
            return "int"
        if isinstance(value, float):
            return "float"
        return "str"

    def fill(self, count: int) -> None:
        """Append ``count`` missing cells: NaN for floats, False for bools."""
        if self.kind == "float":
            assert self.values is not None
            self.values.extend([NAN] * count)
        elif self.kind == "bool":
            assert self.values is not None
            self.values.extend([0] * count)
        elif count:
            msg = f"steps table: a {self.kind} column cannot have missing cells"
            raise ValueError(msg)

    def append(self, value: Cell) -> None:
        if self.strings is not None:
            self.strings.append(str(value))
            return
        assert self.values is not None
        if self.kind == "float":
            self.values.append(float(value))
        elif self.kind == "int" and isinstance(value, float):
            msg = "steps table: an int column received a float"
            raise ValueError(msg)
        else:
            self.values.append(int(value))

    def __len__(self) -> int:
        return len(self.strings) if self.strings is not None else len(self.values or ())


class StepTableBuilder:
    """Collects :func:`step_row` rows one step at a time (memory: one array per column)."""

    def __init__(self) -> None:
        self._columns: dict[str, _Column] = {}
        self._rows = 0

    def __len__(self) -> int:
        return self._rows

    def append(self, result: StepResult) -> None:
        """Add the row of ``result``."""
        self.append_row(step_row(result))

    def append_row(self, row: Mapping[str, Cell]) -> None:
        """Add one flat row; new columns are back-filled, absent ones filled (NaN / False)."""
        for name, value in row.items():
            column = self._columns.get(name)
            if column is None:
                column = _Column(_Column.kind_of(value))
                column.fill(self._rows)
                self._columns[name] = column
            column.append(value)
        self._rows += 1
        if len(row) == len(self._columns):
            return  # the row's names are all the columns (the usual case): none to fill
        for column in self._columns.values():
            if len(column) < self._rows:
                column.fill(self._rows - len(column))

    def column_names(self) -> list[str]:
        """The column names in table order (:func:`column_sort_key`)."""
        return sorted(self._columns, key=column_sort_key)

    def to_arrow(self) -> Any:
        """The table as a ``pyarrow.Table`` (int64, float64, bool and one string column)."""
        arrays = [_arrow_array(self._columns[name]) for name in self.column_names()]
        return pa.Table.from_arrays(arrays, names=self.column_names())


def _arrow_array(column: _Column) -> Any:
    """One column as an Arrow array, built from its buffers (see :mod:`..arrow_columns`)."""
    if column.strings is not None:
        return arrow_array(column.strings, pa.string())
    assert column.values is not None
    arrow_type, dtype = {
        "bool": (pa.bool_(), np.int8),
        "int": (pa.int64(), np.int64),
        "float": (pa.float64(), np.float64),
    }[column.kind]
    values = np.frombuffer(column.values, dtype=dtype) if len(column) else np.zeros(0, dtype)
    return numpy_array(values, arrow_type)


def rows_to_arrow(rows: Iterable[Mapping[str, Cell]]) -> Any:
    """A ``pyarrow.Table`` of flat rows (as :class:`StepTableBuilder` would build it)."""
    builder = StepTableBuilder()
    for row in rows:
        builder.append_row(row)
    return builder.to_arrow()
