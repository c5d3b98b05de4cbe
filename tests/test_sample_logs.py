"""Integration: the console script on the shipped sample logs, and golden ``info`` reports."""

from __future__ import annotations

import json
import math
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from cli_helpers import run_cli

from actfovea_replay.config import ActFoveaConfig

ROOT = Path(__file__).parent.parent


def _sample_logs() -> list[Path]:
    folder = ROOT / "sample_logs"
    files = [p for p in folder.iterdir() if p.suffix in (".mcap", ".bag")]
    bags = [p for p in folder.iterdir() if p.is_dir() and (p / "metadata.yaml").is_file()]
    return sorted(files + bags)


SAMPLES = _sample_logs()
GOLDEN = Path(__file__).parent / "golden"


def _console_script() -> str:
    candidate = Path(sys.executable).with_name("actfovea")
    found = str(candidate) if candidate.exists() else shutil.which("actfovea")
    assert found, "the actfovea console script is not installed"
    return found


def test_samples_exist():
    assert SAMPLES, "sample_logs/ holds no MCAP sample"


@pytest.mark.parametrize("sample", SAMPLES, ids=lambda p: p.name)
def test_console_script_describes_the_sample(sample):
    result = subprocess.run(
        [_console_script(), "info", str(sample)],
        capture_output=True,
        text=True,
        check=False,
        env={**os.environ, "CI": "true"},
    )
    assert result.returncode == 0, result.stderr
    assert result.stderr == ""
    assert result.stdout.startswith(f"{sample.name}\n  format:    ")
    if sample.name == "scripted_reach.mcap":
        assert "steps:     60" in result.stdout


def _close(actual, expected, path="$"):
    """Equal up to float tolerance (1e-9 relative), listing the first difference."""
    if isinstance(expected, float) and isinstance(actual, int | float):
        assert math.isclose(actual, expected, rel_tol=1e-9, abs_tol=1e-12), path
    elif isinstance(expected, dict):
        assert isinstance(actual, dict) and sorted(actual) == sorted(expected), path
        for key in expected:
            _close(actual[key], expected[key], f"{path}.{key}")
    elif isinstance(expected, list):
        assert isinstance(actual, list) and len(actual) == len(expected), path
        for index, (a, e) in enumerate(zip(actual, expected, strict=True)):
            _close(a, e, f"{path}[{index}]")
    else:
        assert actual == expected, f"{path}: {actual!r} != {expected!r}"


@pytest.mark.parametrize("sample", SAMPLES, ids=lambda p: p.name)
def test_info_json_matches_golden(sample, request):
    """Golden ``info --json --steps`` report of each sample log.

    After a deliberate change, regenerate with ``pytest tests/test_sample_logs.py
    --update-golden`` and review ``git diff tests/golden``: roles, counts, clocks and step
    tables must change only as intended.
    """
    run = run_cli("info", "--json", "--steps", sample)
    assert run.code == 0, run.stderr
    report = run.json()
    # The resolved config is the defaults (checked here); the golden pins the log's content,
    # so a new or retuned config value does not invalidate every sample's golden.
    assert report.pop("config") == ActFoveaConfig().to_dict()
    golden = GOLDEN / f"{sample.name.replace('.', '_')}.info.json"
    text = json.dumps(report, indent=2, sort_keys=True) + "\n"
    if request.config.getoption("--update-golden"):
        golden.write_text(text)
    assert golden.exists(), f"missing {golden.name}: run pytest with --update-golden"
    _close(json.loads(text), json.loads(golden.read_text()))


@pytest.mark.parametrize("sample", SAMPLES, ids=lambda p: p.name)
def test_info_json_is_byte_identical_across_runs(sample):
    first = run_cli("info", "--json", "--steps", sample).stdout
    second = run_cli("info", "--json", "--steps", sample).stdout
    assert first == second
    assert str(ROOT) not in first  # no absolute paths in reports
