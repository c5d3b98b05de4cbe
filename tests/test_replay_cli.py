"""``actfovea replay LOG... -o DIR``: the safeguard re-run over the sample logs (open loop).

Checks the outputs and their determinism, the recorded policy's refusal of counterfactual
candidates, and the safeguard's behaviour the issue names on the freeze sample under the stub:
the robot held within 3 steps of the onset and no motion after detection.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pandas as pd
import pytest
from cli_helpers import Run, run_cli

from actfovea_replay.errors import ExitCode
from actfovea_replay.ingest.readers import looks_like_log

ROOT = Path(__file__).parent.parent
SAMPLES = ROOT / "sample_logs"
ALL_SAMPLES = sorted(p for p in SAMPLES.iterdir() if looks_like_log(p))


def _replay(*args: object) -> Run:
    return run_cli("replay", *(str(arg) for arg in args))


def _json(path: Path) -> Any:
    return json.loads(path.read_text())


def _truth_onset(name: str) -> int:
    truth = _json(SAMPLES / f"{name}.truth.json")
    return int(truth["onset_step"])


@pytest.fixture(scope="module")
def recorded(tmp_path_factory: pytest.TempPathFactory) -> tuple[Run, Path]:
    out = tmp_path_factory.mktemp("replay") / "recorded"
    return _replay(*ALL_SAMPLES, "-o", out, "--policy", "recorded"), out


def test_replay_runs_on_every_sample_log(recorded: tuple[Run, Path]) -> None:
    run, out = recorded
    assert run.code == ExitCode.OK, run.stderr
    for log in ALL_SAMPLES:
        slug = log.name.split(".")[0]
        document = _json(out / slug / "replay.json")
        table = pd.read_parquet(out / slug / "decisions.parquet")
        assert document["policy"] == "recorded"
        assert len(table) == document["summary"]["decisions"] == len(document["decisions"])
        assert document["summary"]["steps"] > 0
        assert str(ROOT) not in (out / slug / "replay.json").read_text()  # no absolute paths
        assert slug in run.stdout


def test_the_recorded_policy_marks_counterfactual_candidates_unanswerable(
    recorded: tuple[Run, Path],
) -> None:
    _, out = recorded
    decisions = _json(out / "sim_delay_honest" / "replay.json")["decisions"]
    stabilized = [c for d in decisions for c in d["candidates"] if c["kind"] == "stabilized"]
    assert stabilized, "the delay sample never asked for the stabilized candidate"
    assert all(not c["answered"] for c in stabilized)
    assert all("log holds no answer" in c["note"] for c in stabilized)
    chosen = {d["chosen"] for d in decisions if d["chosen"] is not None}
    assert chosen <= {"raw"}


def test_replay_outputs_are_byte_identical_across_runs(
    recorded: tuple[Run, Path], tmp_path: Path
) -> None:
    _, out = recorded
    again = tmp_path / "again"
    log = SAMPLES / "sim_overlay.mcap"
    assert _replay(log, "-o", again).code == ExitCode.OK
    for name in ("replay.json", "decisions.parquet"):
        assert (again / "sim_overlay" / name).read_bytes() == (
            out / "sim_overlay" / name
        ).read_bytes()


def test_under_the_stub_a_freeze_is_held_at_once_and_fails_safe(tmp_path: Path) -> None:
    log = SAMPLES / "sim_freeze.bag"
    run = _replay(log, "-o", tmp_path, "--policy", "stub")
    assert run.code == ExitCode.OK, run.stderr
    summary = _json(tmp_path / "sim_freeze" / "replay.json")["summary"]
    onset = _truth_onset("sim_freeze")
    assert summary["first_hold_step"] is not None
    assert onset <= summary["first_hold_step"] <= onset + 3
    assert summary["safe_failure_step"] is not None
    after = summary["after_detection"]
    assert after["with_safeguard"]["actions"] <= 3
    assert after["with_safeguard"]["motion"] < 0.1 * after["without_safeguard"]["motion"]


def test_under_the_stub_the_overlay_is_repaired_and_a_clean_run_executes_normally(
    tmp_path: Path,
) -> None:
    """The issue's expectations on the samples: the repaired candidate chosen at least once
    under the overlay, normal execution in at least 95% of the clean run's queries."""
    for name in ("sim_overlay", "sim_clean"):
        run = _replay(SAMPLES / f"{name}.mcap", "-o", tmp_path, "--policy", "stub")
        assert run.code == ExitCode.OK, run.stderr
    overlay = _json(tmp_path / "sim_overlay" / "replay.json")["summary"]
    assert overlay["chosen"].get("deblended", 0) >= 1
    clean = _json(tmp_path / "sim_clean" / "replay.json")["summary"]
    assert clean["normal_fraction"] >= 0.95
    assert clean["detection_step"] is None


def test_an_unknown_policy_is_a_usage_error(tmp_path: Path) -> None:
    run = _replay(SAMPLES / "sim_clean.mcap", "-o", tmp_path, "--policy", "gpt")
    assert run.code == ExitCode.USAGE
    assert "unknown --policy" in run.stderr
