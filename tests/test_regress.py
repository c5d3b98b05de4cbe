"""``actfovea regress`` / ``actfovea expectations``: expectations, checks, golden files, JUnit."""

from __future__ import annotations

import json
import shutil
from pathlib import Path
from typing import Any
from xml.etree import ElementTree as ET

import numpy as np
import pandas as pd
import pytest
import yaml
from click.testing import CliRunner
from hypothesis import given
from hypothesis import strategies as st

from actfovea_replay.cli import main
from actfovea_replay.commands.regress import (
    FAIL,
    PASS,
    LogVerdict,
    RegressRun,
    junit_xml,
    resolve_logs,
)
from actfovea_replay.errors import ConfigError, ExitCode
from actfovea_replay.regress.check import (
    Failure,
    check_findings,
    json_differences,
    matches,
    steps_differences,
)
from actfovea_replay.regress.expectations import (
    Expectation,
    Golden,
    RequiredFinding,
    expectation_from_truth,
    load_expectations,
    parse_expectations,
)

SAMPLES = Path(__file__).resolve().parent.parent / "sample_logs"
T0 = 1_760_000_000_000_000_000


def _finding(
    kind: str, start: int, end: int, confidence: float = 0.5, **extra: Any
) -> dict[str, Any]:
    return {
        "type": kind,
        "start_step": start,
        "end_step": end,
        "start_ns": str(T0 + start * 50_000_000),
        "end_ns": str(T0 + end * 50_000_000),
        "confidence": confidence,
        "cameras": extra.get("cameras", ["agentview"]),
    }


def _report(*findings: dict[str, Any]) -> dict[str, Any]:
    return {"steps": {"first_ns": str(T0), "count": 100}, "findings": list(findings)}


# -- expectations files ------------------------------------------------------------------------


def test_an_expectations_file_round_trips_through_yaml(tmp_path: Path) -> None:
    expectations = parse_expectations(
        {
            "version": 1,
            "logs": [
                {
                    "log": "runs/*.mcap",
                    "findings": [
                        {"type": "overlay", "onset_steps": [10, 20], "min_confidence": 0.3}
                    ],
                    "forbidden": ["freeze"],
                    "max_false_alarm_steps": 2,
                },
                {"log": "clean.mcap", "clean": True},
            ],
        },
        file="x.yaml",
        base_dir=tmp_path,
    )
    path = tmp_path / "expectations.yaml"
    path.write_text(expectations.to_yaml())
    again = load_expectations(path)
    assert again.entries == expectations.entries
    assert again.entries[0].findings[0] == RequiredFinding(
        type="overlay", onset_steps=(10.0, 20.0), min_confidence=0.3
    )


@pytest.mark.parametrize(
    ("document", "where"),
    [
        ({"version": 2, "logs": [{"log": "a"}]}, "version"),
        ({"version": 1, "logs": [{"log": "a", "findings": [{"type": "smoke"}]}]}, "logs/0"),
        ({"version": 1, "logs": [{"log": "a", "colour": "red"}]}, "logs/0"),
        ({"version": 1, "logs": []}, "logs"),
        (
            {
                "version": 1,
                "logs": [{"log": "a", "findings": [{"type": "drift", "onset_steps": [9, 3]}]}],
            },
            "window",
        ),
        ({"version": 1, "logs": [{"log": "a", "clean": True, "forbidden": ["drift"]}]}, "clean"),
    ],
)
def test_invalid_expectations_are_usage_errors_naming_the_place(document: Any, where: str) -> None:
    with pytest.raises(ConfigError) as raised:
        parse_expectations(document, file="bad.yaml", base_dir=Path())
    assert raised.value.exit_code == ExitCode.USAGE
    assert "bad.yaml" in raised.value.one_line()
    assert where in raised.value.one_line()


def test_expectations_from_truth_per_type() -> None:
    clean = expectation_from_truth("a.mcap", {"type": "none", "onset_step": 0})
    assert clean.clean is True and clean.max_false_alarm_steps == 0
    overlay = expectation_from_truth("b.mcap", {"type": "overlay", "onset_step": 15})
    assert overlay.findings == (RequiredFinding(type="overlay", onset_steps=(12.0, 25.0)),)
    assert set(overlay.forbidden) == {"delay", "freeze", "drift"}
    early = expectation_from_truth("c.mcap", {"type": "delay", "onset_step": 1})
    assert early.findings[0].onset_steps == (0.0, 11.0)  # the window never starts before step 0
    drift = expectation_from_truth(
        "d.mcap", {"type": "drift", "onset_step": 3, "chunk_steps": [10, 15]}, late_steps=4
    )
    assert drift.findings[0].onset_steps == (7.0, 14.0)  # the first drifted chunk is the onset
    with pytest.raises(ConfigError):
        expectation_from_truth("e.mcap", {"type": "smoke", "onset_step": 0})


# -- checks ----------------------------------------------------------------------------------


def test_a_required_finding_needs_type_window_confidence_and_cameras() -> None:
    required = RequiredFinding(
        type="overlay", onset_steps=(10, 20), min_confidence=0.4, cameras=("agentview",)
    )
    assert matches(_finding("overlay", 10, 30), required, T0)
    assert matches(_finding("overlay", 20, 30), required, T0)  # inclusive bounds
    assert not matches(_finding("overlay", 21, 30), required, T0)
    assert not matches(_finding("overlay", 9, 30), required, T0)
    assert not matches(_finding("drift", 12, 30), required, T0)
    assert not matches(_finding("overlay", 12, 30, confidence=0.3), required, T0)
    assert not matches(_finding("overlay", 12, 30, cameras=["wrist"]), required, T0)
    seconds = RequiredFinding(type="overlay", onset_seconds=(0.5, 1.0))
    assert matches(_finding("overlay", 10, 30), seconds, T0)  # 10 steps x 50 ms = 0.5 s
    assert not matches(_finding("overlay", 21, 30), seconds, T0)


def _rules(failures: list[Failure]) -> list[str]:
    return [failure.rule for failure in failures]


def test_clean_forbidden_and_missing_findings_each_give_a_reason() -> None:
    assert check_findings(_report(), Expectation(log="x", clean=True)) == []
    failures = check_findings(_report(_finding("freeze", 31, 99)), Expectation(log="x", clean=True))
    assert _rules(failures) == ["clean"]
    assert failures[0].reason == "expected clean, found freeze steps 31-99 (0.50)"
    entry = Expectation(
        log="x",
        findings=(RequiredFinding(type="overlay", onset_steps=(10, 20)),),
        forbidden=("freeze",),
    )
    failures = check_findings(
        _report(_finding("overlay", 40, 50), _finding("freeze", 60, 99)), entry
    )
    assert _rules(failures) == ["required", "forbidden"]
    assert failures[0].reason == (
        "missing overlay starting in steps 10-20: found overlay steps 40-50 (0.50)"
    )
    assert "freeze steps 60-99" in failures[1].reason
    assert _rules(check_findings(_report(), Expectation(log="x", clean=False))) == ["clean"]


def test_false_alarm_steps_count_findings_no_requirement_explains() -> None:
    entry = Expectation(
        log="x",
        findings=(RequiredFinding(type="overlay", onset_steps=(10, 20)),),
        max_false_alarm_steps=5,
    )
    # 10 steps of drift (61-70), two of which the matched overlay also covers: 8 false-alarm steps.
    report = _report(_finding("overlay", 15, 62), _finding("drift", 61, 70))
    failures = check_findings(report, entry)
    assert _rules(failures) == ["false_alarm_steps"]
    assert failures[0].reason.startswith("8 false-alarm step(s), at most 5 allowed")
    small = _report(_finding("overlay", 15, 62), _finding("drift", 61, 66))
    assert check_findings(small, entry) == []  # 4 steps


@given(
    start=st.integers(0, 200),
    low=st.integers(0, 200),
    width=st.integers(0, 50),
)
def test_a_finding_matches_exactly_when_its_start_is_in_the_window(
    start: int, low: int, width: int
) -> None:
    required = RequiredFinding(type="delay", onset_steps=(low, low + width))
    expected = low <= start <= low + width
    assert matches(_finding("delay", start, start + 5), required, T0) is expected
    entry = Expectation(log="x", findings=(required,))
    assert (check_findings(_report(_finding("delay", start, start + 5)), entry) == []) is expected


def test_golden_json_numbers_compare_within_tolerance() -> None:
    golden = Golden(abs_tolerance=1e-6, rel_tolerance=0.0, ignore=("tool.version",))
    base = {"a": 1.0, "b": [1, 2], "tool": {"version": "1"}, "s": "x"}
    assert json_differences({**base, "a": 1.0000005}, base, golden) == []
    assert json_differences({**base, "tool": {"version": "2"}}, base, golden) == []
    assert json_differences({**base, "a": 1.1}, base, golden) == ["a: 1.1 != golden 1.0"]
    assert json_differences({**base, "b": [1]}, base, golden) == ["b: 1 items, golden 2"]
    assert json_differences({**base, "s": "y"}, base, golden) == ["s: 'y' != golden 'x'"]
    assert json_differences({**base, "new": 1}, base, golden) == ["new: new"]


def test_golden_steps_tables_compare_per_column() -> None:
    golden = Golden(abs_tolerance=1e-9, rel_tolerance=1e-6)
    table = pd.DataFrame({"step": [0, 1, 2], "risk": [0.1, np.nan, 0.3], "state": ["a", "b", "c"]})
    assert steps_differences(table.copy(), table, golden) == []
    changed = table.copy()
    changed.loc[2, "risk"] = 0.31
    changed.loc[1, "state"] = "z"
    differences = steps_differences(changed, table, golden)
    assert differences[0].startswith("column risk: 1 step(s) differ, first at step 2")
    assert differences[1].startswith("column state: 1 step(s) differ, first at step 1")
    assert steps_differences(table.iloc[:2], table, golden) == ["2 rows, golden 3"]


def test_golden_integers_compare_exactly_and_floats_within_the_defaults() -> None:
    """Stamps, steps and counts are exact however large: 1e-6 relative of a nanosecond stamp
    would accept half an hour. Floats pass a last-bit difference and fail a real change."""
    golden = Golden()
    stamp = 1_760_000_000_000_000_000
    base = {"first_ns": stamp, "end_step": 70, "confidence": 0.25}
    assert json_differences({**base, "first_ns": stamp + 1}, base, golden) == [
        f"first_ns: {stamp + 1} != golden {stamp}"
    ]
    assert json_differences({**base, "end_step": 71}, base, golden)
    last_bits = {**base, "confidence": float(np.nextafter(0.25, 1.0)) * (1 + 1e-12)}
    assert json_differences(last_bits, base, golden) == []
    assert json_differences({**base, "confidence": 0.2501}, base, golden)
    table = pd.DataFrame({"step": [0, 1], "t_ns": [stamp, stamp + 50_000_000], "risk": [0.1, 0.2]})
    moved = table.copy()
    moved.loc[1, "t_ns"] += 1
    assert steps_differences(moved, table, golden)[0].startswith("column t_ns: 1 step(s) differ")
    nudged = table.copy()
    nudged["risk"] *= 1 + 1e-12
    assert steps_differences(nudged, table, golden) == []


# -- resolving logs and reporting --------------------------------------------------------------


def test_globs_keep_logs_and_skip_the_sidecars_beside_them() -> None:
    expectations = parse_expectations(
        {"version": 1, "logs": [{"log": "sim_*"}, {"log": "nothing_*.mcap"}]},
        file="x.yaml",
        base_dir=SAMPLES,
    )
    matched, unmatched = resolve_logs(expectations, None)
    names = [path.name for path in matched]
    assert "sim_delay_honest" in names and "sim_freeze.bag" in names
    assert not any(name.endswith((".json", ".yaml")) for name in names)
    assert unmatched == ["nothing_*.mcap"]


def test_junit_xml_has_a_testcase_per_log_and_the_reasons() -> None:
    run = RegressRun(
        name="suite",
        verdicts=(
            LogVerdict(slug="a", log="a.mcap", patterns=("a.mcap",), status=PASS),
            LogVerdict(
                slug="b",
                log="b.mcap",
                patterns=("b.mcap",),
                status=FAIL,
                failures=(Failure(rule="clean", reason="expected clean, found x"),),
            ),
        ),
        unmatched=("c*.mcap",),
    )
    assert run.exit_code == ExitCode.CHECK_FAILED
    suite = ET.fromstring(junit_xml(run))
    assert suite.get("tests") == "3" and suite.get("failures") == "2"
    cases = {case.get("name"): case for case in suite.iter("testcase")}
    assert cases["a"].find("failure") is None
    failure = cases["b"].find("failure")
    assert failure is not None and failure.get("message") == "clean: expected clean, found x"
    assert cases["c*.mcap"].find("failure") is not None
    assert junit_xml(run) == junit_xml(run)  # no timestamps


# -- the commands on the sample logs -----------------------------------------------------------


def test_regress_passes_on_the_sample_logs(tmp_path: Path) -> None:
    junit = tmp_path / "junit.xml"
    result = CliRunner().invoke(
        main,
        [
            "regress",
            str(SAMPLES / "expectations.yaml"),
            "--junit",
            str(junit),
            "-o",
            str(tmp_path / "out"),
        ],
    )
    assert result.exit_code == 0, result.output
    assert "8 of 8 log(s) passed" in result.output
    suite = ET.fromstring(junit.read_text())
    assert suite.get("tests") == "8" and suite.get("failures") == "0"
    summary = json.loads((tmp_path / "out" / "regress.json").read_text())
    assert summary["passed"] == 8 and summary["exit_code"] == 0
    assert (tmp_path / "out" / "sim_overlay" / "report.json").is_file()


def test_regress_fails_when_a_detector_is_weakened(tmp_path: Path) -> None:
    # Overlay regions need a jump no 8-bit image can show: the overlay detector is blind.
    config = tmp_path / "weak.yaml"
    config.write_text(yaml.safe_dump({"overlay": {"jump_tau": 255.0}}))
    only = tmp_path / "expectations.yaml"
    document = yaml.safe_load((SAMPLES / "expectations.yaml").read_text())
    document["logs"] = [e for e in document["logs"] if e["log"] == "sim_overlay.mcap"]
    for entry in document["logs"]:
        entry.pop("golden", None)
    only.write_text(yaml.safe_dump(document))
    result = CliRunner().invoke(
        main, ["regress", str(only), "--logs", str(SAMPLES), "--config", str(config)]
    )
    assert result.exit_code == int(ExitCode.CHECK_FAILED), result.output
    assert "FAIL" in result.output
    assert "missing overlay starting in steps 12-25: found none" in result.output


def test_regress_fails_when_a_clean_log_is_swapped_for_a_disturbed_one(tmp_path: Path) -> None:
    logs = tmp_path / "logs"
    logs.mkdir()
    shutil.copyfile(SAMPLES / "sim_overlay.mcap", logs / "sim_clean.mcap")  # the swap
    expectations = tmp_path / "expectations.yaml"
    expectations.write_text(
        yaml.safe_dump({"version": 1, "logs": [{"log": "sim_clean.mcap", "clean": True}]})
    )
    result = CliRunner().invoke(main, ["regress", str(expectations), "--logs", str(logs)])
    assert result.exit_code == int(ExitCode.CHECK_FAILED), result.output
    assert "clean: expected clean, found overlay steps 15-70" in result.output


def test_a_golden_difference_fails_and_update_golden_rewrites_it(tmp_path: Path) -> None:
    folder = tmp_path / "suite"
    (folder / "golden").mkdir(parents=True)
    shutil.copyfile(SAMPLES / "sim_drift.mcap", folder / "sim_drift.mcap")
    report = json.loads((SAMPLES / "golden" / "sim_drift.report.json").read_text())
    report["findings"][0]["end_step"] += 3  # a stale golden file
    (folder / "golden" / "sim_drift.report.json").write_text(json.dumps(report))
    (folder / "expectations.yaml").write_text(
        yaml.safe_dump(
            {
                "version": 1,
                "logs": [
                    {"log": "sim_drift.mcap", "golden": {"report": "golden/sim_drift.report.json"}}
                ],
            }
        )
    )
    failed = CliRunner().invoke(main, ["regress", str(folder / "expectations.yaml")])
    assert failed.exit_code == int(ExitCode.CHECK_FAILED), failed.output
    assert "findings.0.end_step" in failed.output
    updated = CliRunner().invoke(
        main, ["regress", str(folder / "expectations.yaml"), "--update-golden"]
    )
    assert updated.exit_code == 0, updated.output
    assert "golden/sim_drift.report.json: 1 change(s): findings.0.end_step" in updated.output
    again = CliRunner().invoke(
        main, ["regress", str(folder / "expectations.yaml"), "--update-golden"]
    )
    assert "golden/sim_drift.report.json: unchanged" in again.output


def test_regress_usage_errors_exit_2(tmp_path: Path) -> None:
    missing = CliRunner().invoke(main, ["regress", str(tmp_path / "none.yaml")])
    assert missing.exit_code == int(ExitCode.USAGE)
    bad = tmp_path / "bad.yaml"
    bad.write_text("version: 1\nlogs: [{log: a, clean: maybe}]\n")
    invalid = CliRunner().invoke(main, ["regress", str(bad)])
    assert invalid.exit_code == int(ExitCode.USAGE)
    assert "bad.yaml" in invalid.output


def test_an_unreadable_log_is_an_error_not_a_failure(tmp_path: Path) -> None:
    (tmp_path / "broken.mcap").write_bytes(b"\x89MCAP0\r\n" + b"\0" * 64)
    (tmp_path / "expectations.yaml").write_text(
        "version: 1\nlogs: [{log: broken.mcap, clean: true}]\n"
    )
    result = CliRunner().invoke(main, ["regress", str(tmp_path / "expectations.yaml")])
    assert result.exit_code == int(ExitCode.ERROR), result.output
    assert "ERROR" in result.output


def test_expectations_command_writes_what_the_sample_file_holds(tmp_path: Path) -> None:
    out = tmp_path / "expectations.yaml"
    logs = [
        SAMPLES / n
        for n in ("sim_overlay.mcap", "sim_clean.mcap", "sim_freeze.bag", "scripted_reach.mcap")
    ]
    result = CliRunner().invoke(main, ["expectations", *map(str, logs), "-o", str(out)])
    assert result.exit_code == 0, result.output
    assert "scripted_reach.mcap: no ground truth" in result.output
    written = load_expectations(out)
    assert [Path(e.log).name for e in written.entries] == [
        "sim_clean.mcap",
        "sim_freeze.bag",
        "sim_overlay.mcap",
    ]
    shipped = {
        Path(e.log).name: e for e in load_expectations(SAMPLES / "expectations.yaml").entries
    }
    for entry in written.entries:
        expected = shipped[Path(entry.log).name]
        assert (entry.clean, entry.findings, entry.forbidden) == (
            expected.clean,
            expected.findings,
            expected.forbidden,
        )
    passed = CliRunner().invoke(main, ["regress", str(out)])
    assert passed.exit_code == 0, passed.output


def test_expectations_may_be_json(tmp_path: Path) -> None:
    path = tmp_path / "expectations.json"
    path.write_text(json.dumps({"version": 1, "logs": [{"log": "a.mcap", "clean": True}]}))
    assert load_expectations(path).entries == (Expectation(log="a.mcap", clean=True),)
    path.write_text("{")
    with pytest.raises(ConfigError):
        load_expectations(path)
