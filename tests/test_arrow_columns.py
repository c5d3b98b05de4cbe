"""Arrow arrays built from buffers equal what ``pyarrow.array`` builds (and keep pandas away)."""

from __future__ import annotations

import math
import subprocess
import sys

import numpy as np
import pyarrow as pa
import pytest
from hypothesis import given
from hypothesis import strategies as st

from actfovea_replay.arrow_columns import arrow_array, numpy_array


def _plain(values: list[object]) -> list[object]:
    """NaN as a marker, so two lists compare exactly (NaN != NaN)."""
    return ["nan" if isinstance(v, float) and math.isnan(v) else v for v in values]


def _same(built: pa.Array, expected: pa.Array) -> None:
    assert built.type == expected.type
    assert built.null_count == expected.null_count
    assert _plain(built.to_pylist()) == _plain(expected.to_pylist())


@given(st.lists(st.one_of(st.none(), st.text())))
def test_strings_match_pyarrow(values: list[str | None]) -> None:
    _same(arrow_array(values, pa.string()), pa.array(values, pa.string()))


@given(st.lists(st.one_of(st.none(), st.integers(-(2**63), 2**63 - 1))))
def test_int64_matches_pyarrow(values: list[int | None]) -> None:
    _same(arrow_array(values, pa.int64()), pa.array(values, pa.int64()))


@given(st.lists(st.one_of(st.none(), st.floats())))
def test_float64_matches_pyarrow(values: list[float | None]) -> None:
    _same(arrow_array(values, pa.float64()), pa.array(values, pa.float64()))


@given(st.lists(st.one_of(st.none(), st.booleans())))
def test_bool_matches_pyarrow(values: list[bool | None]) -> None:
    _same(arrow_array(values, pa.bool_()), pa.array(values, pa.bool_()))


@given(st.lists(st.floats(), max_size=40), st.sampled_from(["bool", "int64", "double"]))
def test_numpy_arrays_match_pyarrow(values: list[float], kind: str) -> None:
    arrow_type = {"bool": pa.bool_(), "int64": pa.int64(), "double": pa.float64()}[kind]
    finite = [0.0 if not math.isfinite(v) or abs(v) > 2**62 else v for v in values]
    array = {
        "bool": np.asarray([v > 0 for v in finite], dtype=bool),
        "int64": np.asarray(finite, dtype=np.int64),
        "double": np.asarray(values, dtype=np.float64),
    }[kind]
    _same(numpy_array(array, arrow_type), pa.array(array, arrow_type))


def test_nan_is_a_value_not_a_null() -> None:
    built = arrow_array([1.0, math.nan, None], pa.float64())
    assert built.null_count == 1
    assert math.isnan(built[1].as_py())


def test_an_unsupported_type_is_refused() -> None:
    with pytest.raises(TypeError, match="unsupported"):
        arrow_array([1], pa.int32())
    with pytest.raises(TypeError, match="unsupported"):
        numpy_array(np.zeros(2, np.int32), pa.int32())


def test_an_audit_does_not_import_pandas() -> None:
    # pandas' import is half a second: more than a short log's whole audit.
    code = (
        "import sys, tempfile\n"
        "from pathlib import Path\n"
        "from actfovea_replay.commands.audit import audit_logs\n"
        "from actfovea_replay.commands.engines import SerialEngine\n"
        "logs = [Path('sample_logs/sim_overlay.mcap')]\n"
        "audit_logs(logs, Path(tempfile.mkdtemp()), engine=SerialEngine())\n"
        "print('pandas' in sys.modules)\n"
    )
    from pathlib import Path

    repo = Path(__file__).resolve().parent.parent
    done = subprocess.run(
        [sys.executable, "-c", code], cwd=repo, capture_output=True, text=True, check=True
    )
    assert done.stdout.strip() == "False"
