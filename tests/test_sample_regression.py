"""The shipped sample logs against their expectations, through the project's own pytest plugin
(``actfovea_replay.pytest_plugin``: one test per log)."""

from __future__ import annotations

import pytest

from actfovea_replay.pytest_plugin import AuditOfLog, LogRegression


@pytest.mark.actfovea_logs("sample_logs/*", expectations="sample_logs/expectations.yaml")
def test_sample_log_meets_its_expectations(actfovea_check: LogRegression) -> None:
    actfovea_check.assert_passed()


@pytest.mark.actfovea_logs("sample_logs/sim_*.mcap")
def test_the_audit_fixture_holds_the_report_and_steps(actfovea_audit: AuditOfLog) -> None:
    # The default expectations file is the pattern's folder's expectations.yaml.
    assert actfovea_audit.report["steps"]["count"] == len(actfovea_audit.steps)
