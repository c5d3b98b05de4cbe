"""Generated broken logs (hypothesis): any mutation of a valid log is read or refused cleanly.

A small synthetic log in each file format is mutated (bit flips, truncation, a record's length
field, a huge declared length, a zeroed block) and audited in-process. The audit either
finishes or raises an :class:`~actfovea_replay.errors.ActFoveaError` with a one-line message;
no other exception escapes, the mutated file is left unchanged, and the error names the file.
The longer, time-boxed version over the sample logs is ``bench/fuzz.py``.
"""

from __future__ import annotations

import hashlib
import struct
from pathlib import Path

import pytest
from builders import LogSpec, write_log
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from actfovea_replay.commands.audit_log import audit_one
from actfovea_replay.errors import ActFoveaError
from actfovea_replay.ingest.readers.base import LogFormat

FORMATS = [LogFormat.MCAP, LogFormat.ROS1]
HUGE = [2**31 - 1, 2**32 - 1]


@pytest.fixture(scope="module")
def originals(tmp_path_factory: pytest.TempPathFactory) -> dict[LogFormat, Path]:
    folder = tmp_path_factory.mktemp("fuzz-originals")
    spec = LogSpec(steps=6, size=16, mcap_chunk_size=2048)
    return {fmt: write_log(folder / f"log-{fmt.value}", fmt, spec) for fmt in FORMATS}


#: 1-4 edits of a file: (kind, position as a fraction of the file's length, value). Positions
#: are fractions so the strategy does not depend on the file (hypothesis replays examples).
MUTATIONS = st.lists(
    st.tuples(
        st.sampled_from(["flip", "truncate", "length32", "length64", "zero"]),
        st.floats(0.0, 1.0, exclude_max=True),
        st.integers(0, 2**64 - 1),
    ),
    min_size=1,
    max_size=4,
)


def _apply(data: bytes, edits: list[tuple[str, float, int]]) -> bytes:
    out = bytearray(data)
    for kind, fraction, value in edits:
        position = min(int(fraction * len(out)), max(0, len(out) - 9))
        if kind == "flip":
            out[position] ^= 1 << (value % 8)
        elif kind == "truncate":
            del out[position:]
        elif kind == "length32":
            struct.pack_into("<I", out, position, HUGE[value % 2] if value % 3 else value % 2**32)
        elif kind == "length64":
            struct.pack_into("<Q", out, position, value)
        else:
            out[position : position + 64] = bytes(len(out[position : position + 64]))
        if not out:
            break
    return bytes(out)


@pytest.mark.parametrize("log_format", FORMATS, ids=[f.value for f in FORMATS])
@given(edits=MUTATIONS)
@settings(
    max_examples=40,
    deadline=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)
def test_a_mutated_log_is_audited_or_refused_with_one_line(
    tmp_path: Path,
    originals: dict[LogFormat, Path],
    log_format: LogFormat,
    edits: list[tuple[str, float, int]],
) -> None:
    mutant = _apply(originals[log_format].read_bytes(), edits)
    path = tmp_path / f"mutant{'.bag' if log_format is LogFormat.ROS1 else '.mcap'}"
    path.write_bytes(mutant)
    digest = hashlib.sha256(mutant).hexdigest()
    try:
        outcome = audit_one(path)
    except ActFoveaError as err:
        line = err.one_line()
        assert "\n" not in line
        assert "internal error" not in line
        assert path.name in line or err.file is None or err.file == path.name
    else:
        assert outcome.report["steps"]["count"] > 0
    assert hashlib.sha256(path.read_bytes()).hexdigest() == digest  # the input is unchanged
    assert sorted(p.name for p in tmp_path.iterdir()) == [path.name]  # nothing written beside
