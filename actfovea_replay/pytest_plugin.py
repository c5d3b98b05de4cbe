"""pytest plugin: one test per stored log, checked against its expectations.

Registered under the ``pytest11`` entry point ``actfovea``, so installing the package is enough::

    import pytest

    @pytest.mark.actfovea_logs("logs/**/*.mcap", expectations="logs/expectations.yaml")
    def test_detectors(actfovea_check):
        actfovea_check.assert_passed()

The marker's pattern (a glob, relative to pytest's root directory) gives one test per matching
log, named after it. ``expectations`` (default: ``expectations.yaml`` in the pattern's fixed
leading folder) is the regression file of ``actfovea regress``; ``config`` an actfovea config.
Fixtures:

- ``actfovea_log``: the log's path;
- ``actfovea_audit``: its audit (``report`` dict and ``steps`` DataFrame), computed once per
  log and session;
- ``actfovea_expectations``: the entries of the expectations file that match the log;
- ``actfovea_check``: the log checked against those entries; ``assert_passed()`` fails the
  test with every reason, one per line.

A log that no entry matches fails: an unchecked log in a regression folder is a mistake.
"""

from __future__ import annotations

import glob
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Final

import pandas as pd
import pytest

MARKER: Final = "actfovea_logs"
DEFAULT_EXPECTATIONS: Final = "expectations.yaml"
"""The expectations file looked for in the pattern's leading folder when none is named."""


@dataclass(frozen=True, slots=True, kw_only=True)
class _LogParam:
    log: Path
    expectations: Path
    config: Path | None


@dataclass(frozen=True, slots=True, kw_only=True, eq=False)
class AuditOfLog:
    """A log's audit: the report document and the steps table."""

    report: dict[str, Any]
    steps: pd.DataFrame


@dataclass(frozen=True, slots=True, kw_only=True)
class LogRegression:
    """One log checked against its expectations."""

    log: Path
    reasons: tuple[str, ...]

    @property
    def passed(self) -> bool:
        """Whether every expectation held."""
        return not self.reasons

    def assert_passed(self) -> None:
        """Fail the calling test with every reason when an expectation does not hold."""
        if self.reasons:
            lines = "\n".join(f"  - {reason}" for reason in self.reasons)
            pytest.fail(f"{self.log.name}: {len(self.reasons)} expectation(s) failed:\n{lines}")


def pytest_configure(config: pytest.Config) -> None:
    """Register the marker (``--strict-markers`` projects need it declared)."""
    config.addinivalue_line(
        "markers",
        f"{MARKER}(pattern, expectations=None, config=None): one test per log matching the "
        "glob pattern, checked against its actfovea expectations",
    )


def _leading_folder(pattern: str) -> str:
    parts: list[str] = []
    for part in Path(pattern).parts[:-1]:
        if glob.has_magic(part):
            break
        parts.append(part)
    return str(Path(*parts)) if parts else "."


def _params(metafunc: pytest.Metafunc, marker: pytest.Mark) -> list[_LogParam]:
    from actfovea_replay.ingest.readers import looks_like_log

    if not marker.args:
        raise pytest.UsageError(f"@pytest.mark.{MARKER} needs a glob pattern")
    root = metafunc.config.rootpath
    pattern = str(marker.args[0])
    named = marker.kwargs.get("expectations")
    expectations = (
        root / str(named) if named else root / _leading_folder(pattern) / DEFAULT_EXPECTATIONS
    )
    config = marker.kwargs.get("config")
    logs = sorted(path for path in root.glob(pattern) if looks_like_log(path))
    if not logs:
        raise pytest.UsageError(f"@pytest.mark.{MARKER}({pattern!r}): no log matches")
    return [
        _LogParam(log=log, expectations=expectations, config=root / str(config) if config else None)
        for log in logs
    ]


def pytest_generate_tests(metafunc: pytest.Metafunc) -> None:
    """Parametrize a marked test over the logs its pattern matches."""
    marker = metafunc.definition.get_closest_marker(MARKER)
    if marker is None:
        return
    params = _params(metafunc, marker)
    metafunc.parametrize(
        "_actfovea_param", params, ids=[param.log.name for param in params], scope="function"
    )


@pytest.fixture
def _actfovea_param(request: pytest.FixtureRequest) -> _LogParam:
    param = getattr(request, "param", None)
    if not isinstance(param, _LogParam):
        pytest.fail(f"the actfovea fixtures need @pytest.mark.{MARKER}(pattern) on the test")
    return param


@pytest.fixture
def actfovea_log(_actfovea_param: _LogParam) -> Path:
    """The path of the log under test."""
    return _actfovea_param.log


class _AuditCache:
    """Audits per (log, config) for the session: several tests of one log audit it once."""

    def __init__(self) -> None:
        self.audits: dict[tuple[Path, Path | None], AuditOfLog] = {}

    def get(self, log: Path, config: Path | None) -> AuditOfLog:
        key = (log.resolve(), config)
        if key not in self.audits:
            from actfovea_replay.commands.audit_log import audit_one
            from actfovea_replay.config import ActFoveaConfig
            from actfovea_replay.ingest.load import LoadOptions

            loaded = ActFoveaConfig.load(config) if config is not None else ActFoveaConfig()
            outcome = audit_one(log, LoadOptions(config=loaded))
            self.audits[key] = AuditOfLog(
                report=dict(outcome.report), steps=outcome.steps.to_pandas()
            )
        return self.audits[key]


@pytest.fixture(scope="session")
def _actfovea_cache() -> Iterator[_AuditCache]:
    yield _AuditCache()


@pytest.fixture
def actfovea_audit(_actfovea_param: _LogParam, _actfovea_cache: _AuditCache) -> AuditOfLog:
    """The log's audit (report and steps table)."""
    return _actfovea_cache.get(_actfovea_param.log, _actfovea_param.config)


@pytest.fixture
def actfovea_expectations(_actfovea_param: _LogParam) -> list[Any]:
    """The entries of the expectations file that match the log under test."""
    from actfovea_replay.commands.regress import resolve_logs
    from actfovea_replay.regress.expectations import load_expectations

    if not _actfovea_param.expectations.is_file():
        pytest.fail(f"no expectations file {_actfovea_param.expectations}")
    expectations = load_expectations(_actfovea_param.expectations)
    matched, _ = resolve_logs(expectations, None)
    target = _actfovea_param.log.resolve()
    for path, entries in matched.items():
        if path.resolve() == target:
            return list(entries)
    return []


@pytest.fixture
def actfovea_check(
    _actfovea_param: _LogParam, actfovea_audit: AuditOfLog, actfovea_expectations: list[Any]
) -> LogRegression:
    """The log checked against its expectations (``assert_passed()`` to fail on any reason)."""
    from actfovea_replay.regress.check import check_log

    log = _actfovea_param.log
    if not actfovea_expectations:
        name = _actfovea_param.expectations.name
        return LogRegression(log=log, reasons=(f"no entry of {name} matches this log",))
    failures = check_log(
        actfovea_audit.report,
        actfovea_audit.steps,
        actfovea_expectations,
        _actfovea_param.expectations.parent,
    )
    return LogRegression(
        log=log, reasons=tuple(f"{failure.rule}: {failure.reason}" for failure in failures)
    )
