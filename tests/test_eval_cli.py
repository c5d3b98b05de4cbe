"""``actfovea eval``: the closed-loop grid, its tables and Eq. 8 (a few seeds; the full grid is
bench/eval_tables.sh)."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import pytest
from cli_helpers import run_cli

from actfovea_replay.commands.eval import ACTION_BUDGET, _stop_step, gain_nrr
from actfovea_replay.errors import ExitCode


def test_eval_runs_paired_seeds_and_writes_its_tables(tmp_path: Path) -> None:
    run = run_cli(
        "eval",
        "--episodes",
        "1",
        "--seed",
        "2",
        "--methods",
        "base,actfovea,timestamp-hold",
        "--disturb",
        "clean,freeze",
        "-o",
        str(tmp_path),
    )
    assert run.code == ExitCode.OK, run.stderr
    assert "| base |" in run.stdout and "Frozen-observation replay" in run.stdout
    with (tmp_path / "episodes.csv").open() as handle:
        rows = list(csv.DictReader(handle))
    assert len(rows) == 6
    assert {row["seed"] for row in rows} == {"2"}
    document = json.loads((tmp_path / "eval.json").read_text())
    assert set(document["success"]) == {"base", "actfovea", "timestamp-hold"}
    assert set(document["freeze"]["actfovea"]) >= {"timely_safe_failure", "unprotected_failure"}
    for row in rows:
        if row["disturbance"] == "freeze":
            outcomes = [row["success"], row["timely_safe_failure"], row["unprotected_failure"]]
            assert outcomes.count("True") == 1  # exactly one outcome per freeze episode
    assert (tmp_path / "tables.md").read_text() == run.stdout
    from PIL import Image

    with Image.open(tmp_path / "success.png") as chart:
        assert chart.format == "PNG" and chart.width > 300 and chart.height > 200


def test_an_unknown_method_or_ablation_is_a_usage_error(tmp_path: Path) -> None:
    run = run_cli("eval", "--methods", "magic", "-o", str(tmp_path))
    assert run.code == ExitCode.USAGE
    assert "unknown --methods" in run.stderr
    run = run_cli("eval", "--ablate", "brains", "-o", str(tmp_path))
    assert run.code == ExitCode.USAGE
    assert "unknown --ablate" in run.stderr
    run = run_cli("eval", "--fovea", "peripheral", "-o", str(tmp_path))
    assert run.code == ExitCode.USAGE
    assert "unknown --fovea" in run.stderr


def test_gain_and_nrr_follow_eq_8() -> None:
    table = {
        "base": {"clean": 0.9, "overlay": 0.5, "delay": 0.9},
        "actfovea": {"clean": 0.9, "overlay": 0.8, "delay": 0.9},
    }
    cells = gain_nrr(table)["actfovea"]
    assert cells["overlay"]["gain"] == pytest.approx(0.3)
    assert cells["overlay"]["nrr"] == pytest.approx(0.75)
    assert cells["delay"]["nrr"] is None  # no loss to recover


def test_the_stop_step_allows_a_small_action_budget_within_bounds() -> None:
    moving = [0.2] * 10 + [0.0] * 10
    assert _stop_step(moving, onset=5, bound=0.5) == 10 - ACTION_BUDGET
    assert _stop_step([0.9] * 20, onset=5, bound=0.5) is None
    assert _stop_step([0.0] * 20, onset=5, bound=0.5) == 5
    assert _stop_step(moving, onset=None, bound=0.5) is None


def test_settling_corrections_below_the_rest_norm_do_not_count_as_moving() -> None:
    from actfovea_replay.model.policy import REST_ACTION_NORM

    # Onset during a pause whose actions level the hand by hundredths of a degree, then the
    # robot is stopped after at most the budget of moving actions.
    settling = [0.5] * 5 + [REST_ACTION_NORM / 10] * 6 + [0.2] * ACTION_BUDGET + [0.0] * 10
    assert _stop_step(settling, onset=5, bound=0.5) == 5
    moving = [0.5] * 5 + [REST_ACTION_NORM * 10] * 6 + [0.2] * ACTION_BUDGET + [0.0] * 10
    assert _stop_step(moving, onset=5, bound=0.5) == 11


def test_each_episode_drifts_its_own_way_and_every_method_the_same_way() -> None:
    from actfovea_replay.commands.eval import episode_disturbance
    from actfovea_replay.disturb import DriftConfig

    first, second = episode_disturbance("drift", 7), episode_disturbance("drift", 8)
    assert isinstance(first, DriftConfig)
    assert (first.seed, second.seed) == (7, 8)
    assert first == episode_disturbance("drift", 7)  # paired: the seed alone decides
    defaults = DriftConfig()
    assert (first.magnitude, first.onset, first.phase) == (
        defaults.magnitude,
        defaults.onset,
        defaults.phase,
    )
    assert episode_disturbance("overlay", 7) == episode_disturbance("overlay", 8)
    assert episode_disturbance("clean", 7) == episode_disturbance("clean", 8)
