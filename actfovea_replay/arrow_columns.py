"""Arrow columns built from their buffers, without ``pyarrow.array``.

``pyarrow.array`` imports pandas on its first call (to test whether its argument is a pandas
object). That is about half a second, more than a short log's whole audit, and every
``actfovea audit`` process would pay it to write two Parquet files. The arrays built here are
the same arrays (same type, values and validity), so the Parquet bytes do not change.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import pyarrow as pa

_NUMERIC = {"int64": np.int64, "double": np.float64}


def _validity(values: Sequence[object]) -> Any:
    """The validity bitmap of ``values`` (``None`` is null), or ``None`` when none is null."""
    valid = np.fromiter((value is not None for value in values), dtype=bool, count=len(values))
    if bool(valid.all()):
        return None
    return pa.py_buffer(np.packbits(valid, bitorder="little"))


def arrow_array(values: Sequence[Any], arrow_type: Any) -> Any:
    """``values`` (Python scalars, ``None`` for null) as an Arrow array of ``arrow_type``.

    Supported types: ``string``, ``int64``, ``double`` and ``bool``.
    """
    count = len(values)
    validity = _validity(values)
    if arrow_type == pa.string():
        encoded = [b"" if value is None else str(value).encode() for value in values]
        offsets = np.zeros(count + 1, dtype=np.int32)
        np.cumsum([len(item) for item in encoded], out=offsets[1:])
        buffers = [validity, pa.py_buffer(offsets), pa.py_buffer(b"".join(encoded))]
        return pa.Array.from_buffers(pa.string(), count, buffers)
    if arrow_type == pa.bool_():
        flags = np.fromiter((bool(value) for value in values), dtype=bool, count=count)
        bits = np.packbits(flags, bitorder="little")
        return pa.Array.from_buffers(pa.bool_(), count, [validity, pa.py_buffer(bits)])
    dtype = _NUMERIC.get(str(arrow_type))
    if dtype is None:
        msg = f"arrow_array: unsupported type {arrow_type}"
        raise TypeError(msg)
    numbers = np.fromiter(
        (0 if value is None else value for value in values), dtype=dtype, count=count
    )
    return pa.Array.from_buffers(arrow_type, count, [validity, pa.py_buffer(numbers)])


def numpy_array(values: np.ndarray, arrow_type: Any) -> Any:
    """A 1-D NumPy array of bools, int64 or float64 (no nulls) as an Arrow array (copied)."""
    count = int(values.shape[0])
    if arrow_type == pa.bool_():
        bits = np.packbits(values.astype(bool), bitorder="little")
        return pa.Array.from_buffers(pa.bool_(), count, [None, pa.py_buffer(bits)])
    dtype = _NUMERIC.get(str(arrow_type))
    if dtype is None:
        msg = f"numpy_array: unsupported type {arrow_type}"
        raise TypeError(msg)
    numbers = np.ascontiguousarray(values, dtype=dtype).copy()
    return pa.Array.from_buffers(arrow_type, count, [None, pa.py_buffer(numbers)])
