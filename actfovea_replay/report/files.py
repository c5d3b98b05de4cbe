"""The files of an output folder and their exact bytes: names, JSON text, Parquet, schemas."""

from __future__ import annotations

import json
from collections.abc import Mapping
from typing import Any

import pyarrow as pa
import pyarrow.parquet as pq

from actfovea_replay.errors import (
    ActFoveaError,
    ConfigError,
)
from actfovea_replay.jsonready import REPORT_DIGITS
from actfovea_replay.schemas import validate

TOOL_NAME = "actfovea-replay"


#: Version of the ``report.json`` / ``summary.json`` layout (``schemas/*.schema.json``).
REPORT_SCHEMA_VERSION = 1


REPORT_FILE = "report.json"


STEPS_FILE = "steps.parquet"


SUMMARY_JSON = "summary.json"


SUMMARY_PARQUET = "summary.parquet"


#: Significant digits kept for every float in the JSON outputs (config values excepted).
FLOAT_DIGITS = REPORT_DIGITS


#: Fixed Parquet writer settings, so two runs write the same bytes.
PARQUET_OPTIONS: Mapping[str, Any] = {
    "compression": "zstd",
    "compression_level": 3,
    "use_dictionary": False,
    "write_statistics": True,
    "version": "2.6",
    "data_page_version": "1.0",
}


def validate_document(document: object, schema: str, *, file: str) -> None:
    """Validate an output against ``schemas/<schema>.schema.json`` before it is written.

    An invalid output is a bug in this tool, so it fails the log with exit 1 (not a usage error).
    """
    try:
        validate(document, schema, file=file)
    except ConfigError as err:
        msg = f"internal error, the {schema} does not match its schema: {err.message}"
        raise ActFoveaError(msg, file=file) from err


def json_text(document: object) -> str:
    """The file form of a JSON output: sorted keys, indent 2, trailing newline."""
    return json.dumps(document, sort_keys=True, indent=2, allow_nan=False) + "\n"


def parquet_bytes(table: Any) -> bytes:
    """``table`` as Parquet bytes with :data:`PARQUET_OPTIONS` (byte-identical across runs)."""
    sink = pa.BufferOutputStream()
    pq.write_table(table, sink, **PARQUET_OPTIONS)
    data: bytes = sink.getvalue().to_pybytes()
    return data
