"""``actfovea audit LOG... -o DIR``: output folders, summary, determinism, exit codes.

Detection results are never asserted (the monitor's internals are still changing); a fake
finding is injected where an exit code depends on one.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path
from typing import Any

import jsonschema
import pandas as pd
import pytest
from builders import LogSpec, write_log
from cli_helpers import Run, run_cli

from actfovea_replay.errors import ExitCode
from actfovea_replay.ingest.readers.base import LogFormat
from actfovea_replay.monitor.core import Monitor
from actfovea_replay.monitor.results import Finding
from actfovea_replay.report.identity import content_hash
from actfovea_replay.schemas import load_schema

ROOT = Path(__file__).parent.parent
SAMPLES = ROOT / "sample_logs"
SCRIPTED = SAMPLES / "scripted_reach.mcap"
SIM_CLEAN = SAMPLES / "sim_clean.mcap"
GOLDEN = Path(__file__).parent / "golden" / "scripted_reach.audit.json"
OUTPUT_FILES = ("report.json", "steps.parquet")


def _audit(*args: object) -> Run:
    """``actfovea audit ARGS`` in-process (paths may be given as Path)."""
    return run_cli("audit", *(str(arg) for arg in args))


def _errors(stderr: str) -> list[str]:
    return [line for line in stderr.splitlines() if line.startswith("ERROR:")]


def _validate(document: object, schema: str) -> None:
    jsonschema.Draft202012Validator(load_schema(schema)).validate(document)


def _json(path: Path) -> Any:
    return json.loads(path.read_text())


@pytest.fixture(scope="module")
def samples_audit(tmp_path_factory: pytest.TempPathFactory) -> tuple[Run, Path]:
    """One audit of the scripted sample and a simulated one (shared by the tests below)."""
    out = tmp_path_factory.mktemp("audit") / "out"
    run = _audit(SCRIPTED, SIM_CLEAN, "-o", out)
    return run, out


@pytest.fixture(scope="module")
def small_log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A short synthetic log (6 steps, 32 px cameras): quick to audit."""
    return write_log(
        tmp_path_factory.mktemp("small") / "small.mcap", LogFormat.MCAP, LogSpec(steps=6)
    )


def _fake_finding(self: Monitor) -> list[Finding]:
    del self
    return [
        Finding(
            type="overlay",
            start_step=1,
            end_step=3,
            start_ns=1_760_000_000_050_000_000,
            end_ns=1_760_000_000_150_000_000,
            confirmed_step=2,
            confidence=0.875,
            recoverable=True,
            cameras=("agentview",),
            evidence={"regions": {"agentview": [2, 3, 10, 12]}},
        )
    ]


# -- outputs ---------------------------------------------------------------------------------


def test_audit_writes_a_folder_per_log_and_a_summary(samples_audit: tuple[Run, Path]) -> None:
    run, out = samples_audit
    assert run.code == ExitCode.OK, run.stderr
    assert run.stderr == ""  # no progress bar when stderr is not a terminal
    for slug in ("scripted_reach", "sim_clean"):
        for name in OUTPUT_FILES:
            assert (out / slug / name).is_file()
    assert sorted(p.name for p in out.iterdir()) == [
        "scripted_reach",
        "sim_clean",
        "summary.json",
        "summary.parquet",
    ]
    assert not list(out.rglob(".*"))  # no temporary files left behind
    lines = run.stdout.splitlines()
    assert lines[0].split() == ["log", "verdict", "findings"]
    assert [line.split()[0] for line in lines[1:]] == ["scripted_reach", "sim_clean"]
    assert all(line.split()[1] in ("clean", "disturbed") for line in lines[1:])


def test_reports_and_summary_validate_against_their_schemas(
    samples_audit: tuple[Run, Path],
) -> None:
    _, out = samples_audit
    for slug, name, steps in (
        ("scripted_reach", "scripted_reach.mcap", 60),
        ("sim_clean", "sim_clean.mcap", 82),
    ):
        report = _json(out / slug / "report.json")
        _validate(report, "report")
        assert report["log"]["name"] == name
        assert report["steps"]["count"] == steps
        assert report["log"]["content_hash"] == content_hash(SAMPLES / name)[1]
    summary = _json(out / "summary.json")
    _validate(summary, "summary")
    rows = summary["logs"]
    assert [row["slug"] for row in rows] == ["scripted_reach", "sim_clean"]
    assert [row["steps"] for row in rows] == [60, 82]
    assert all(row["error"] is None and row["format"] == "mcap" for row in rows)
    frame = pd.read_parquet(out / "summary.parquet")
    assert list(frame["slug"]) == ["scripted_reach", "sim_clean"]
    assert list(frame["steps"]) == [60, 82]


def test_report_json_is_canonical(samples_audit: tuple[Run, Path]) -> None:
    _, out = samples_audit
    text = (out / "scripted_reach" / "report.json").read_text()
    assert text.endswith("}\n")
    assert text == json.dumps(json.loads(text), sort_keys=True, indent=2) + "\n"


def test_steps_parquet_is_numeric_apart_from_state(samples_audit: tuple[Run, Path]) -> None:
    _, out = samples_audit
    frame = pd.read_parquet(out / "sim_clean" / "steps.parquet")
    assert len(frame) == 82
    assert list(frame["step"]) == list(range(82))
    assert frame["t_ns"].dtype == "int64"
    non_numeric = [
        name
        for name, dtype in frame.dtypes.items()
        if not (pd.api.types.is_numeric_dtype(dtype) or pd.api.types.is_bool_dtype(dtype))
    ]
    assert non_numeric == ["state"]
    assert {"risk", "state_code", "agentview.consistency", "wrist.consistency"} <= set(frame)


def test_audit_is_byte_identical_across_runs(
    samples_audit: tuple[Run, Path], tmp_path: Path
) -> None:
    _, first = samples_audit
    second = tmp_path / "again"
    run = _audit(SIM_CLEAN, SCRIPTED, "-o", second)  # other order, same outputs
    assert run.code == ExitCode.OK, run.stderr
    for slug in ("scripted_reach", "sim_clean"):
        for name in OUTPUT_FILES:
            assert (first / slug / name).read_bytes() == (second / slug / name).read_bytes()
    for name in ("summary.json", "summary.parquet"):
        assert (first / name).read_bytes() == (second / name).read_bytes()


def _console_script() -> str:
    candidate = Path(sys.executable).with_name("actfovea")
    found = str(candidate) if candidate.exists() else shutil.which("actfovea")
    assert found, "the actfovea console script is not installed"
    return found


def test_audit_is_byte_identical_across_processes(tmp_path: Path, small_log: Path) -> None:
    """Two interpreters with different hash seeds (set order) write the same bytes."""
    outputs = []
    for seed in ("1", "2"):
        out = tmp_path / f"out{seed}"
        completed = subprocess.run(
            [_console_script(), "audit", str(small_log), "-o", str(out)],
            capture_output=True,
            text=True,
            check=False,
            env={**os.environ, "PYTHONHASHSEED": seed},
        )
        assert completed.returncode == 0, completed.stderr
        outputs.append(out)
    for name in ("small/report.json", "small/steps.parquet", "summary.json", "summary.parquet"):
        assert (outputs[0] / name).read_bytes() == (outputs[1] / name).read_bytes(), name


def test_outputs_hold_no_absolute_path(tmp_path: Path, small_log: Path) -> None:
    logs = tmp_path / "logs"
    logs.mkdir()
    copy = logs / "reach.mcap"
    copy.write_bytes(small_log.read_bytes())
    out = tmp_path / "out"
    run = _audit(copy, tmp_path / "missing.mcap", "-o", out)
    assert run.code == ExitCode.ERROR
    for file in out.rglob("*"):
        if file.is_file():
            assert str(tmp_path).encode() not in file.read_bytes(), file.name
    assert str(tmp_path) not in run.stdout


def test_scripted_report_structure_matches_golden(
    samples_audit: tuple[Run, Path], request: pytest.FixtureRequest
) -> None:
    """The report of the scripted sample, with monitor-dependent values normalised.

    The config, the detections and the camera calibration flags belong to the monitor and are
    replaced by placeholders; regenerate with ``pytest tests/test_audit_cli.py --update-golden``.
    """
    _, out = samples_audit
    report = _json(out / "scripted_reach" / "report.json")
    report["config"] = "<config>"
    report["config_hash"] = "<sha256>"
    report["verdict"] = "<verdict>"
    report["findings"] = "<findings>"
    report["notes"] = "<notes>"
    report["tool"]["version"] = "<version>"
    for camera in report["cameras"]:
        camera["calibrated"] = "<bool>"
    text = json.dumps(report, indent=2, sort_keys=True) + "\n"
    if request.config.getoption("--update-golden"):
        GOLDEN.write_text(text)
    assert GOLDEN.exists(), f"missing {GOLDEN.name}: run pytest with --update-golden"
    assert text == GOLDEN.read_text()


def test_later_files_in_a_log_folder_survive_a_new_audit(tmp_path: Path, small_log: Path) -> None:
    out = tmp_path / "out"
    (out / "small").mkdir(parents=True)
    (out / "small" / "replay.json").write_text("{}\n")
    (out / "unrelated.txt").write_text("keep\n")
    run = _audit(small_log, "-o", out)
    assert run.code == ExitCode.OK, run.stderr
    assert (out / "small" / "replay.json").read_text() == "{}\n"
    assert (out / "unrelated.txt").read_text() == "keep\n"
    assert (out / "small" / "report.json").is_file()


# -- slugs -----------------------------------------------------------------------------------


def test_logs_sharing_a_name_and_every_container_get_distinct_folders(tmp_path: Path) -> None:
    spec = LogSpec(steps=6)
    logs = tmp_path / "logs"
    first = write_log(logs / "day1" / "run.mcap", LogFormat.MCAP, spec)
    second = write_log(logs / "day2" / "run.mcap", LogFormat.MCAP, spec)
    bag = write_log(logs / "bags" / "pick.bag", LogFormat.ROS1, spec)
    rosbag2 = write_log(logs / "bags" / "place_v1", LogFormat.ROS2_SQLITE3, spec)
    assert rosbag2.is_dir()
    out = tmp_path / "out"
    run = _audit(first, second, bag, rosbag2, "-o", out)
    assert run.code == ExitCode.OK, run.stderr
    expected = {
        "day1-run": ("run.mcap", "mcap"),
        "day2-run": ("run.mcap", "mcap"),
        "pick": ("pick.bag", "ros1-bag"),
        "place_v1": ("place_v1", "ros2-bag-sqlite3"),
    }
    rows = _json(out / "summary.json")["logs"]
    assert [row["slug"] for row in rows] == sorted(expected)
    for row in rows:
        assert (row["log"], row["format"]) == expected[row["slug"]]
        report = _json(out / row["slug"] / "report.json")
        assert report["log"]["name"] == row["log"]
        assert report["log"]["content_hash"] == row["content_hash"]
    assert content_hash(rosbag2)[1] == rows[-1]["content_hash"]


def test_a_log_given_twice_is_audited_once(tmp_path: Path, small_log: Path) -> None:
    out = tmp_path / "out"
    run = _audit(small_log, small_log, "-o", out)
    assert run.code == ExitCode.OK
    assert "given more than once" in run.stderr
    assert [row["slug"] for row in _json(out / "summary.json")["logs"]] == ["small"]


def test_output_inside_an_input_bag_is_refused(tmp_path: Path) -> None:
    bag = write_log(tmp_path / "run", LogFormat.ROS2_SQLITE3, LogSpec(steps=6))
    before = sorted(p.name for p in bag.iterdir())
    run = _audit(bag, "-o", tmp_path)  # DIR/run would be the bag itself
    assert run.code == ExitCode.USAGE
    (line,) = _errors(run.stderr)
    assert "would be written into the input log" in line
    run = _audit(bag, "-o", bag / "audit")
    assert run.code == ExitCode.USAGE
    assert sorted(p.name for p in bag.iterdir()) == before


def test_output_that_is_a_file_is_a_usage_error(tmp_path: Path, small_log: Path) -> None:
    target = tmp_path / "out"
    target.write_text("")
    run = _audit(small_log, "-o", target)
    assert run.code == ExitCode.USAGE
    assert _errors(run.stderr) == [
        "ERROR: out: the output must be a directory, but a file of that name exists"
    ]


# -- bad input -------------------------------------------------------------------------------


def test_a_bad_log_fails_alone_and_is_recorded(tmp_path: Path, small_log: Path) -> None:
    broken = tmp_path / "broken.mcap"
    broken.write_bytes(b"\x89MCAP0\r\n" + bytes(100))
    out = tmp_path / "out"
    (out / "broken").mkdir(parents=True)
    (out / "broken" / "report.json").write_text("{}\n")  # stale, from an earlier run
    run = _audit(broken, small_log, "-o", out)
    assert run.code == ExitCode.ERROR
    errors = _errors(run.stderr)
    assert errors[0].startswith("ERROR: broken.mcap: ")
    assert errors[-1] == "ERROR: 1 of 2 log(s) failed: broken"
    assert "Traceback" not in run.stderr
    assert not (out / "broken" / "report.json").exists()
    assert (out / "small" / "report.json").is_file()
    rows = {row["slug"]: row for row in _json(out / "summary.json")["logs"]}
    assert rows["broken"]["verdict"] == "failed"
    assert rows["broken"]["exit_code"] == ExitCode.ERROR
    assert rows["broken"]["error"] == errors[0].removeprefix("ERROR: ")
    assert rows["broken"]["content_hash"] == content_hash(broken)[1]
    assert rows["small"]["error"] is None and rows["small"]["steps"] == 6
    assert _json(out / "summary.json")["exit_code"] == ExitCode.ERROR
    line = next(line for line in run.stdout.splitlines() if line.startswith("broken"))
    assert line.split()[1] == "failed"


def test_a_missing_log_is_recorded_without_a_hash(tmp_path: Path, small_log: Path) -> None:
    out = tmp_path / "out"
    run = _audit(tmp_path / "gone.mcap", small_log, "-o", out)
    assert run.code == ExitCode.ERROR
    assert _errors(run.stderr)[0] == "ERROR: gone.mcap: no such file or directory"
    row = _json(out / "summary.json")["logs"][0]
    assert (row["slug"], row["content_hash"], row["format"]) == ("gone", None, None)


def test_a_degraded_log_exits_3_and_reports_its_problems(tmp_path: Path) -> None:
    chunked = write_log(
        tmp_path / "run.mcap", LogFormat.MCAP, LogSpec(steps=30, mcap_chunk_size=8 * 1024)
    )
    cut = tmp_path / "cut.mcap"
    data = chunked.read_bytes()
    cut.write_bytes(data[: len(data) * 2 // 3])
    out = tmp_path / "out"
    run = _audit(cut, "-o", out)
    assert run.code == ExitCode.DEGRADED, run.stderr
    assert any(line.startswith("WARNING: cut.mcap") for line in run.stderr.splitlines())
    report = _json(out / "cut" / "report.json")
    assert any(problem["kind"] == "truncated" for problem in report["problems"])
    assert report["lost_messages"]["count"] >= 1
    assert _json(out / "summary.json")["logs"][0]["exit_code"] == ExitCode.DEGRADED


def test_missing_config_file_is_a_usage_error(tmp_path: Path, small_log: Path) -> None:
    run = _audit(small_log, "-o", tmp_path / "out", "--config", tmp_path / "no.yaml")
    assert run.code == ExitCode.USAGE
    assert not (tmp_path / "out").exists()


# -- --fail-on -------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("fail_on", "code"),
    [
        (None, ExitCode.OK),
        ("overlay", ExitCode.CHECK_FAILED),
        ("any", ExitCode.CHECK_FAILED),
        ("delay,freeze", ExitCode.OK),
    ],
)
def test_fail_on_trips_on_a_matching_finding(
    monkeypatch: pytest.MonkeyPatch,
    tmp_path: Path,
    small_log: Path,
    fail_on: str | None,
    code: ExitCode,
) -> None:
    monkeypatch.setattr(Monitor, "findings", _fake_finding)
    out = tmp_path / "out"
    run = _audit(small_log, "-o", out, *(["--fail-on", fail_on] if fail_on else []))
    assert run.code == code, run.stderr
    report = _json(out / "small" / "report.json")
    assert report["verdict"] == "disturbed"
    (finding,) = report["findings"]
    assert finding["type"] == "overlay" and finding["start_ns"] == "1760000000050000000"
    assert "overlay steps 1-3 (0.88)" in run.stdout
    assert _json(out / "summary.json")["logs"][0]["finding_types"] == ["overlay"]


def test_fail_on_is_combined_with_a_failed_log(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path, small_log: Path
) -> None:
    monkeypatch.setattr(Monitor, "findings", _fake_finding)
    run = _audit(small_log, tmp_path / "gone.mcap", "-o", tmp_path / "o", "--fail-on", "any")
    assert run.code == ExitCode.ERROR  # 1 wins over 4


def test_fail_on_with_an_unknown_type_is_a_usage_error(tmp_path: Path, small_log: Path) -> None:
    run = _audit(small_log, "-o", tmp_path / "out", "--fail-on", "smoke")
    assert run.code == ExitCode.USAGE
    (line,) = _errors(run.stderr)
    assert "unknown finding type(s) smoke" in line
    assert not (tmp_path / "out").exists()


# -- progress ----------------------------------------------------------------------------------


def test_progress_bar_goes_to_stderr_only_when_asked(tmp_path: Path, small_log: Path) -> None:
    run = _audit(small_log, "-o", tmp_path / "a", "--progress")
    assert run.code == ExitCode.OK
    assert "step" in run.stderr
    quiet = _audit(small_log, "-o", tmp_path / "b", "--no-progress")
    assert quiet.stderr == ""
    assert run.stdout == quiet.stdout
