"""``actfovea audit`` as a library: step rows, slugs, hashes, canonical JSON, one log's outcome.

Nothing here depends on what the monitor detects (its internals are still changing): reports are
checked for structure, schema validity and determinism only.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path
from typing import Any

import jsonschema
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from actfovea_replay.commands.audit import parse_fail_on
from actfovea_replay.commands.audit_log import audit_one
from actfovea_replay.config import ActFoveaConfig, config_hash
from actfovea_replay.errors import UsageError
from actfovea_replay.jsonready import json_ready, round_float
from actfovea_replay.monitor.results import (
    COMPONENTS,
    CameraEvidence,
    RouterState,
    StepResult,
)
from actfovea_replay.monitor.tables import HEAD_COLUMNS, StepTableBuilder, step_row
from actfovea_replay.report.files import parquet_bytes
from actfovea_replay.report.identity import content_hash
from actfovea_replay.report.results import FINDING_TYPES, AuditOutcome
from actfovea_replay.report.slugs import base_slug, slug_for
from actfovea_replay.schemas import load_schema

ROOT = Path(__file__).parent.parent
SCRIPTED = ROOT / "sample_logs" / "scripted_reach.mcap"
#: A folder that does not exist, so slug tests never depend on the file system.
FAKE_ROOT = Path("/nonexistent-actfovea-slug-root")


def _camera(view: str, **overrides: Any) -> CameraEvidence:
    camera = CameraEvidence(
        view=view,
        available=True,
        consistency=0.75,
        confidence=0.5,
        health_weight=1.0,
        components={"geometric": 0.9, "temporal": 0.25},
    )
    return dataclasses.replace(camera, **overrides)


def _result(step: int = 3, **overrides: Any) -> StepResult:
    result = StepResult(
        step=step,
        t_ns=1_760_000_000_000_000_000 + step,
        risk=0.4,
        raw_risk=0.3,
        risk_ema=0.35,
        penalties={"cam": 0.0, "lag": 0.1, "cal": 0.0},
        state=RouterState.DELAY,
        state_onset_step=1,
        recoverable=True,
        hold=False,
        lag_frames=2,
        cameras={"wrist": _camera("wrist"), "agentview": _camera("agentview")},
        signals={"replay_similarity": 0.5, "chunk_lateral": 0.1},
    )
    return dataclasses.replace(result, **overrides)


def _isnan(value: object) -> bool:
    return isinstance(value, float) and math.isnan(value)


# -- step rows -------------------------------------------------------------------------------


def test_step_row_is_flat_and_typed() -> None:
    row = step_row(_result())
    assert list(row)[: len(HEAD_COLUMNS)] == list(HEAD_COLUMNS)
    assert row["state"] == "delay" and row["state_code"] == 3
    assert row["t_ns"] == 1_760_000_000_000_000_003 and isinstance(row["t_ns"], int)
    assert row["lag_frames"] == 2.0 and isinstance(row["lag_frames"], float)
    assert row["hold"] is False and row["recoverable"] is True
    assert row["p_lag"] == 0.1
    assert row["signal.chunk_lateral"] == 0.1 and row["signal.replay_similarity"] == 0.5
    for view in ("agentview", "wrist"):
        assert row[f"{view}.available"] is True
        assert row[f"{view}.geometric"] == 0.9
        assert _isnan(row[f"{view}.dynamic"])  # a component the camera did not report
        assert _isnan(row[f"{view}.contact_x"]) and _isnan(row[f"{view}.overlay_x0"])
        for component in COMPONENTS:
            assert f"{view}.{component}" in row
    strings = [name for name, value in row.items() if isinstance(value, str)]
    assert strings == ["state"]


def test_step_row_points_boxes_extras_and_missing_lag() -> None:
    camera = _camera(
        "agentview",
        contact_px=(10.5, 20.25),
        observed_px=(11.0, 19.0),
        overlay_box=(1, 2, 30, 40),
        extras={"flow_px": 1.5, "lag_score": 0.2},
    )
    row = step_row(_result(lag_frames=None, cameras={"agentview": camera}))
    assert _isnan(row["lag_frames"])
    assert (row["agentview.contact_x"], row["agentview.contact_y"]) == (10.5, 20.25)
    assert (row["agentview.observed_x"], row["agentview.observed_y"]) == (11.0, 19.0)
    assert [row[f"agentview.overlay_{c}"] for c in ("x0", "y0", "x1", "y1")] == [1, 2, 30, 40]
    assert row["agentview.flow_px"] == 1.5 and row["agentview.lag_score"] == 0.2


def test_an_extra_named_like_a_fixed_column_is_refused() -> None:
    camera = _camera("agentview", extras={"consistency": 1.0})
    with pytest.raises(ValueError, match="clashes"):
        step_row(_result(cameras={"agentview": camera}))


def test_table_builder_orders_columns_and_backfills_late_columns() -> None:
    builder = StepTableBuilder()
    builder.append(_result(step=0, signals={}))
    builder.append(_result(step=1, signals={"zeta": 1.0, "alpha": 2.0}))
    table = builder.to_arrow()
    names = table.column_names
    assert names[: len(HEAD_COLUMNS)] == list(HEAD_COLUMNS)
    assert (
        names.index("signal.alpha")
        < names.index("signal.zeta")
        < names.index("agentview.available")
    )
    assert names.index("agentview.overlay_y1") < names.index("wrist.available")
    columns = table.to_pydict()
    assert _isnan(columns["signal.alpha"][0]) and columns["signal.alpha"][1] == 2.0
    assert str(table.schema.field("t_ns").type) == "int64"
    assert str(table.schema.field("hold").type) == "bool"
    assert str(table.schema.field("state").type) == "string"
    assert parquet_bytes(table) == parquet_bytes(builder.to_arrow())


def test_table_builder_marks_a_camera_missing_at_some_steps_unavailable() -> None:
    builder = StepTableBuilder()
    builder.append(_result(step=0))
    builder.append(_result(step=1, cameras={"wrist": _camera("wrist")}))
    columns = builder.to_arrow().to_pydict()
    assert columns["agentview.available"] == [True, False]
    assert _isnan(columns["agentview.consistency"][1])


# -- slugs -----------------------------------------------------------------------------------


def test_slug_is_the_name_without_extension() -> None:
    paths = [FAKE_ROOT / "a" / "run.mcap", FAKE_ROOT / "b" / "other.bag"]
    assert slug_for(paths) == ["run", "other"]


def test_logs_sharing_a_name_get_their_parent_folders() -> None:
    paths = [FAKE_ROOT / "day1" / "run.mcap", FAKE_ROOT / "day2" / "run.bag"]
    assert slug_for(paths) == ["day1-run", "day2-run"]
    nested = [FAKE_ROOT / "x" / "a" / "run.mcap", FAKE_ROOT / "y" / "a" / "run.mcap"]
    assert slug_for(nested) == ["x-a-run", "y-a-run"]


def test_siblings_with_one_stem_are_numbered_in_path_order() -> None:
    paths = [FAKE_ROOT / "r" / "run.mcap", FAKE_ROOT / "r" / "run.bag"]
    assert slug_for(paths) == ["run-2", "run"]
    assert slug_for(list(reversed(paths))) == ["run", "run-2"]


def test_slugs_differ_case_insensitively() -> None:
    paths = [FAKE_ROOT / "a" / "Run.mcap", FAKE_ROOT / "b" / "run.mcap"]
    assert slug_for(paths) == ["a-Run", "b-run"]


def test_rosbag2_directory_keeps_its_whole_name(tmp_path: Path) -> None:
    bag = tmp_path / "run.v2"
    bag.mkdir()
    (bag / "metadata.yaml").write_text("{}\n")
    assert base_slug(bag) == "run.v2"
    assert base_slug(tmp_path / "run.v2.mcap") == "run.v2"
    assert base_slug(Path(str(bag) + "/")) == "run.v2"


_segments = st.sampled_from(["a", "b", "A", "run", "day1", "run.v2"])
_paths = st.builds(
    lambda folders, stem, suffix: FAKE_ROOT.joinpath(*folders, stem + suffix),
    st.lists(_segments, max_size=3),
    st.sampled_from(["run", "Run", "a", "day1"]),
    st.sampled_from([".mcap", ".bag", ""]),
)


@given(st.lists(_paths, min_size=1, max_size=8))
def test_slugs_are_unique_deterministic_and_order_independent(paths: list[Path]) -> None:
    slugs = slug_for(paths)
    assert len(slugs) == len(paths)
    assert len({slug.casefold() for slug in slugs}) == len(slugs)
    for path, slug in zip(paths, slugs, strict=True):
        assert "/" not in slug and slug
        assert base_slug(path) in slug
    assert slug_for(paths) == slugs
    reordered = list(reversed(paths))
    assert sorted(zip(reordered, slug_for(reordered), strict=True)) == sorted(
        zip(paths, slugs, strict=True)
    )


# -- hashes and JSON -------------------------------------------------------------------------


def test_content_hash_of_a_file_and_of_a_directory(tmp_path: Path) -> None:
    file = tmp_path / "log.bin"
    file.write_bytes(b"abc")
    size, digest = content_hash(file)
    assert size == 3
    assert digest == "sha256:ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad"
    bag = tmp_path / "bag"
    (bag / "sub").mkdir(parents=True)
    (bag / "metadata.yaml").write_text("x")
    (bag / "sub" / "data.db3").write_bytes(b"12345")
    size, first = content_hash(bag)
    assert size == 6 and first.startswith("sha256:")
    assert content_hash(bag) == (6, first)
    (bag / "sub" / "data.db3").rename(bag / "data.db3")
    assert content_hash(bag)[1] != first  # the relative paths are part of the hash


def test_config_hash_is_over_canonical_json() -> None:
    config = ActFoveaConfig().to_dict()
    reordered = dict(reversed(list(config.items())))
    assert config_hash(config) == config_hash(reordered)
    assert config_hash(config).startswith("sha256:") and len(config_hash(config)) == 71


def test_json_ready_rounds_floats_and_plain_types() -> None:
    document = {
        "a": 0.1 + 0.2,
        "nan": math.nan,
        "inf": -math.inf,
        "numpy": np.float32(0.5),
        "ints": np.arange(3),
        "tuple": (1, np.bool_(True)),
        "state": RouterState.FREEZE,
        "neg_zero": -0.0,
    }
    assert json_ready(document) == {
        "a": 0.3,
        "nan": None,
        "inf": None,
        "numpy": 0.5,
        "ints": [0, 1, 2],
        "tuple": [1, True],
        "state": "freeze",
        "neg_zero": 0.0,
    }
    assert round_float(1.23456789012345e-12) == 1.234567890e-12
    kept = json_ready({"config": {"x": 0.1 + 0.2}, "y": 0.1 + 0.2}, keep_exact=("config",))
    assert kept == {"config": {"x": 0.1 + 0.2}, "y": 0.3}


def test_parse_fail_on() -> None:
    assert parse_fail_on("any") == frozenset(FINDING_TYPES)
    assert parse_fail_on("Overlay, delay") == frozenset({"overlay", "delay"})
    with pytest.raises(UsageError, match="unknown finding type"):
        parse_fail_on("overlay,smoke")
    with pytest.raises(UsageError):
        parse_fail_on(" , ")


# -- one log ---------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def scripted_outcome() -> AuditOutcome:
    return audit_one(SCRIPTED)


def test_audit_one_report_is_valid_and_complete(scripted_outcome: AuditOutcome) -> None:
    report = scripted_outcome.report
    jsonschema.Draft202012Validator(load_schema("report")).validate(report)
    assert report["log"]["name"] == "scripted_reach.mcap"
    assert report["log"]["format"] == "mcap"
    assert report["log"]["size_bytes"] == SCRIPTED.stat().st_size
    assert report["log"]["content_hash"] == content_hash(SCRIPTED)[1]
    assert report["config"] == ActFoveaConfig().to_dict()
    assert report["config_hash"] == config_hash(ActFoveaConfig().to_dict())
    assert report["steps"]["count"] == 60
    assert int(report["steps"]["first_ns"]) < int(report["steps"]["last_ns"])
    assert [camera["view"] for camera in report["cameras"]] == ["agentview", "wrist"]
    assert report["policy"]["source"] == "log metadata actfovea.policy"
    assert report["verdict"] == ("disturbed" if report["findings"] else "clean")
    assert str(ROOT) not in repr(report)


def test_audit_one_table_has_a_row_per_step(scripted_outcome: AuditOutcome) -> None:
    table = scripted_outcome.steps
    assert table.num_rows == 60
    columns = table.to_pydict()
    assert columns["step"] == list(range(60))
    assert columns["t_ns"][0] == int(scripted_outcome.report["steps"]["first_ns"])
    assert {"agentview.consistency", "wrist.consistency"} <= set(table.column_names)


def test_audit_one_does_not_modify_the_log(tmp_path: Path) -> None:
    copy = tmp_path / "reach.mcap"
    copy.write_bytes(SCRIPTED.read_bytes())
    before = content_hash(copy)
    mtime = copy.stat().st_mtime_ns
    outcome = audit_one(copy)
    assert outcome.report["log"]["name"] == "reach.mcap"
    assert content_hash(copy) == before and copy.stat().st_mtime_ns == mtime
    assert str(tmp_path) not in repr(outcome.report)
