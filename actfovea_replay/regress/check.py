"""Check one log's audit against its expectations (pure, apart from reading golden files).

:func:`check_log` returns every :class:`Failure` of one log against the entries that match it:
missing required findings, forbidden types, findings in a log expected clean, too many
false-alarm steps, and differences from golden ``report.json`` / ``steps.parquet``: integers
(steps, stamps, counts), strings and bools exactly, floats within the numeric tolerances
(docs/regression-testing.md, "Exact or within a tolerance"). Each failure carries a one-line
reason naming what was expected and what was found.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Final

import numpy as np
import pandas as pd

from actfovea_replay.regress.expectations import Expectation, Golden, RequiredFinding

MAX_LISTED_DIFFERENCES: Final = 5
"""A golden failure lists at most this many differences (and how many more there are)."""


@dataclass(frozen=True, slots=True, kw_only=True)
class Failure:
    """One broken expectation: which rule, and why (one line)."""

    rule: str
    reason: str


def finding_text(finding: Mapping[str, Any]) -> str:
    """``overlay steps 15-70 (0.25)``."""
    return (
        f"{finding['type']} steps {finding['start_step']}-{finding['end_step']} "
        f"({float(finding.get('confidence', 0.0)):.2f})"
    )


def _found(findings: Sequence[Mapping[str, Any]]) -> str:
    return ", ".join(finding_text(f) for f in findings) if findings else "none"


def _first_ns(report: Mapping[str, Any]) -> int:
    return int(report.get("steps", {}).get("first_ns", 0))


def matches(finding: Mapping[str, Any], required: RequiredFinding, first_ns: int) -> bool:
    """Whether ``finding`` satisfies ``required`` (type, onset window(s), confidence, cameras)."""
    if finding["type"] != required.type:
        return False
    start = int(finding["start_step"])
    if required.onset_steps is not None and not (
        required.onset_steps[0] <= start <= required.onset_steps[1]
    ):
        return False
    if required.onset_seconds is not None:
        seconds = (int(finding["start_ns"]) - first_ns) / 1e9
        if not required.onset_seconds[0] <= seconds <= required.onset_seconds[1]:
            return False
    if float(finding.get("confidence", 0.0)) < required.min_confidence:
        return False
    return set(required.cameras) <= set(finding.get("cameras") or [])


def _steps_of(findings: Sequence[Mapping[str, Any]]) -> set[int]:
    steps: set[int] = set()
    for finding in findings:
        steps.update(range(int(finding["start_step"]), int(finding["end_step"]) + 1))
    return steps


def check_findings(report: Mapping[str, Any], entry: Expectation) -> list[Failure]:
    """The findings rules of ``entry`` (clean, required, forbidden, false-alarm steps)."""
    findings: list[Mapping[str, Any]] = list(report.get("findings", []))
    first_ns = _first_ns(report)
    failures: list[Failure] = []
    if entry.clean is True and findings:
        failures.append(Failure(rule="clean", reason=f"expected clean, found {_found(findings)}"))
    if entry.clean is False and not findings:
        failures.append(Failure(rule="clean", reason="expected a finding, found none"))
    matched: list[Mapping[str, Any]] = []
    for required in entry.findings:
        hits = [f for f in findings if matches(f, required, first_ns)]
        if hits:
            matched.extend(hits)
            continue
        same_type = [f for f in findings if f["type"] == required.type]
        failures.append(
            Failure(
                rule="required",
                reason=f"missing {required.describe()}: found {_found(same_type or findings)}",
            )
        )
    for kind in entry.forbidden:
        bad = [f for f in findings if f["type"] == kind]
        if bad:
            failures.append(Failure(rule="forbidden", reason=f"forbidden {_found(bad)}"))
    if entry.max_false_alarm_steps is not None:
        unmatched = [f for f in findings if not any(f is m for m in matched)]
        alarm_steps = _steps_of(unmatched) - _steps_of(matched)
        if len(alarm_steps) > entry.max_false_alarm_steps:
            failures.append(
                Failure(
                    rule="false_alarm_steps",
                    reason=(
                        f"{len(alarm_steps)} false-alarm step(s), at most "
                        f"{entry.max_false_alarm_steps} allowed: {_found(unmatched)}"
                    ),
                )
            )
    return failures


# -- golden comparisons ----------------------------------------------------------------------


def _close(a: float, b: float, golden: Golden) -> bool:
    if math.isnan(a) and math.isnan(b):
        return True
    if math.isinf(a) or math.isinf(b):
        return a == b
    return abs(a - b) <= max(golden.abs_tolerance, golden.rel_tolerance * max(abs(a), abs(b)))


def _is_number(value: object) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool)


def _is_integer(value: object) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def json_differences(
    actual: object, golden_value: object, golden: Golden, path: str = ""
) -> list[str]:
    """Differences between two JSON documents, numbers compared within the tolerances."""
    if path and path in golden.ignore:
        return []
    where = path or "(top level)"
    if isinstance(actual, Mapping) and isinstance(golden_value, Mapping):
        out: list[str] = []
        for key in sorted(set(actual) | set(golden_value)):
            child = f"{path}.{key}" if path else str(key)
            if child in golden.ignore:
                continue
            if key not in golden_value:
                out.append(f"{child}: new")
            elif key not in actual:
                out.append(f"{child}: missing")
            else:
                out.extend(json_differences(actual[key], golden_value[key], golden, child))
        return out
    if isinstance(actual, list) and isinstance(golden_value, list):
        if len(actual) != len(golden_value):
            return [f"{where}: {len(actual)} items, golden {len(golden_value)}"]
        out = []
        for index, (a, b) in enumerate(zip(actual, golden_value, strict=True)):
            out.extend(json_differences(a, b, golden, f"{path}.{index}" if path else str(index)))
        return out
    if _is_integer(actual) and _is_integer(golden_value):
        # Stamps, steps and counts: exact (a relative tolerance on a nanosecond stamp near
        # 1.7e18 would accept minutes).
        if actual == golden_value:
            return []
        return [f"{where}: {actual!r} != golden {golden_value!r}"]
    if _is_number(actual) and _is_number(golden_value):
        assert isinstance(actual, int | float) and isinstance(golden_value, int | float)
        if _close(float(actual), float(golden_value), golden):
            return []
        return [f"{where}: {actual!r} != golden {golden_value!r}"]
    if actual != golden_value:
        return [f"{where}: {actual!r} != golden {golden_value!r}"]
    return []


def steps_differences(
    actual: pd.DataFrame, golden_table: pd.DataFrame, golden: Golden
) -> list[str]:
    """Differences between two steps tables: columns, row count, and values per column."""
    out: list[str] = []
    ignored = set(golden.ignore)
    columns_a = [c for c in actual.columns if c not in ignored]
    columns_g = [c for c in golden_table.columns if c not in ignored]
    out.extend(f"column {c}: new" for c in columns_a if c not in golden_table.columns)
    out.extend(f"column {c}: missing" for c in columns_g if c not in actual.columns)
    if len(actual) != len(golden_table):
        out.append(f"{len(actual)} rows, golden {len(golden_table)}")
        return out
    steps = np.asarray(actual["step"]) if "step" in actual.columns else np.arange(len(actual))
    for column in columns_a:
        if column not in golden_table.columns:
            continue
        a, b = actual[column], golden_table[column]
        numeric = pd.api.types.is_numeric_dtype(a) and pd.api.types.is_numeric_dtype(b)
        integers = pd.api.types.is_integer_dtype(a) and pd.api.types.is_integer_dtype(b)
        if integers:  # steps, stamps, counts: exact
            bad = np.asarray(a, dtype=np.int64) != np.asarray(b, dtype=np.int64)
        elif numeric and not pd.api.types.is_bool_dtype(a):
            x = np.asarray(a, dtype=np.float64)
            y = np.asarray(b, dtype=np.float64)
            both_nan = np.isnan(x) & np.isnan(y)
            bound = np.maximum(
                golden.abs_tolerance, golden.rel_tolerance * np.maximum(abs(x), abs(y))
            )
            with np.errstate(invalid="ignore"):
                bad = ~both_nan & ~(np.abs(x - y) <= bound) & ~((x == y) & np.isinf(x))
        else:
            bad = np.asarray(a.astype(str)) != np.asarray(b.astype(str))
        if bad.any():
            first = int(np.argmax(bad))
            out.append(
                f"column {column}: {int(bad.sum())} step(s) differ, first at step "
                f"{int(steps[first])}: {a.iloc[first]!r} != golden {b.iloc[first]!r}"
            )
    return out


def _listed(differences: Sequence[str]) -> str:
    shown = "; ".join(differences[:MAX_LISTED_DIFFERENCES])
    more = len(differences) - MAX_LISTED_DIFFERENCES
    return shown + (f"; and {more} more" if more > 0 else "")


def check_golden(
    report: Mapping[str, Any], steps: pd.DataFrame, golden: Golden, base_dir: Path
) -> list[Failure]:
    """Compare the audit with the golden files (a missing golden file is a failure too)."""
    import json

    failures: list[Failure] = []
    if golden.report is not None:
        path = base_dir / golden.report
        if not path.is_file():
            failures.append(
                Failure(
                    rule="golden_report", reason=f"no golden {golden.report} (run --update-golden)"
                )
            )
        else:
            differences = json_differences(
                report, json.loads(path.read_text(encoding="utf-8")), golden
            )
            if differences:
                failures.append(
                    Failure(rule="golden_report", reason=f"{golden.report}: {_listed(differences)}")
                )
    if golden.steps is not None:
        path = base_dir / golden.steps
        if not path.is_file():
            failures.append(
                Failure(
                    rule="golden_steps", reason=f"no golden {golden.steps} (run --update-golden)"
                )
            )
        else:
            differences = steps_differences(steps, pd.read_parquet(path), golden)
            if differences:
                failures.append(
                    Failure(rule="golden_steps", reason=f"{golden.steps}: {_listed(differences)}")
                )
    return failures


def check_log(
    report: Mapping[str, Any],
    steps: pd.DataFrame,
    entries: Sequence[Expectation],
    base_dir: Path,
) -> list[Failure]:
    """Every failure of one log against every entry that matched it, in entry order."""
    failures: list[Failure] = []
    for entry in entries:
        failures.extend(check_findings(report, entry))
        if entry.golden is not None:
            failures.extend(check_golden(report, steps, entry.golden, base_dir))
    return failures
