"""``actfovea view``: the pure recording plan, the Rerun sink, and the CLI on a sample log."""

from __future__ import annotations

import collections
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pytest
from click.testing import CliRunner

from actfovea_replay.cli import main
from actfovea_replay.settings.foveation import FoveationConfig
from actfovea_replay.viz.recording import (
    LogCommand,
    column_commands,
    default_layout,
    event_commands,
    plan_recording,
    recording_id,
    step_commands,
)
from actfovea_replay.viz.scene import AuditResults, CameraFrame, CameraInfo, SceneStep

SAMPLES = Path(__file__).resolve().parent.parent / "sample_logs"
T0 = 1_760_000_000_000_000_000
PERIOD = 50_000_000


def _steps_table(count: int, *, overlay_from: int | None = None) -> pd.DataFrame:
    steps = np.arange(count)
    risk = np.linspace(0.1, 0.9, count)
    table: dict[str, Any] = {
        "step": steps,
        "t_ns": T0 + steps * PERIOD,
        "risk": risk,
        "raw_risk": risk,
        "risk_ema": risk,
        "state": ["consistent"] * count,
        "lag_frames": [np.nan] * count,
        "cam.consistency": 1.0 - risk,
        "cam.geometric": [np.nan] + [0.5] * (count - 1),
        "cam.observed_x": [10.0] * count,
        "cam.observed_y": [12.0] * count,
        "cam.overlay_x0": [np.nan] * count,
        "cam.overlay_y0": [np.nan] * count,
        "cam.overlay_x1": [np.nan] * count,
        "cam.overlay_y1": [np.nan] * count,
    }
    frame = pd.DataFrame(table)
    if overlay_from is not None:
        frame.loc[overlay_from:, "state"] = "overlay"
        for name, value in (("x0", 2.0), ("y0", 3.0), ("x1", 8.0), ("y1", 9.0)):
            frame.loc[overlay_from:, f"cam.overlay_{name}"] = value
    return frame


def _results(
    count: int = 10, *, findings: list[dict[str, Any]] | None = None, **kwargs: Any
) -> AuditResults:
    report = {
        "log": {"name": "x.mcap", "content_hash": "sha256:abc123"},
        "cameras": [{"view": "cam"}],
        "findings": findings or [],
    }
    return AuditResults(slug="x", report=report, steps=_steps_table(count, **kwargs))


def _finding(start: int, end: int, kind: str = "overlay") -> dict[str, Any]:
    return {
        "type": kind,
        "start_step": start,
        "end_step": end,
        "start_ns": str(T0 + start * PERIOD),
        "end_ns": str(T0 + end * PERIOD),
        "cameras": ["cam"],
        "confidence": 0.8,
    }


def _scene_step(index: int, *, with_image: bool = True) -> SceneStep:
    image = np.zeros((16, 16, 3), np.uint8) if with_image else None
    frame = CameraFrame(
        view="cam",
        image=image,
        image_t_ns=T0 + index * PERIOD,
        frame_id="cam_optical",
        contact_px=np.array([8.0, 8.0]),
        corridor_px=np.array([[8.0, 8.0], [10.0, 9.0], [12.0, 10.0]]),
        world_from_optical=np.eye(4),
    )
    return SceneStep(
        step=index,
        t_ns=T0 + index * PERIOD,
        tcp_world_m=np.array([0.1 * index, 0.0, 0.5]),
        chunk_path_world_m=np.array([[0.0, 0.0, 0.5], [0.01, 0.0, 0.5]]),
        cameras={"cam": frame},
    )


CAMERAS = {
    "cam": CameraInfo(
        view="cam", width=16, height=16, k=((20.0, 0.0, 8.0), (0.0, 20.0, 8.0), (0.0, 0.0, 1.0))
    )
}


def _by_entity(commands: list[LogCommand]) -> dict[str, list[LogCommand]]:
    out: dict[str, list[LogCommand]] = collections.defaultdict(list)
    for command in commands:
        out[command.entity].append(command)
    return out


# -- the pure plan ----------------------------------------------------------------------------


def test_the_recording_id_is_the_logs_content_hash() -> None:
    assert recording_id({"log": {"content_hash": "sha256:deadbeef"}}) == "deadbeef"
    assert recording_id({}) == "unknown-log"


def test_series_hold_one_sample_per_step_and_drop_the_missing_ones() -> None:
    columns = {c.entity: c for c in column_commands(_results(10))}
    assert len(columns["risk/R"].values) == 10
    np.testing.assert_array_equal(columns["risk/R"].steps, np.arange(10))
    np.testing.assert_array_equal(columns["risk/R"].t_ns, T0 + np.arange(10) * PERIOD)
    assert len(columns["consistency/cam/geometric"].values) == 9  # the NaN sample is dropped
    assert "lag/frames" not in columns  # all NaN: no series at all


def test_verifier_scores_come_from_the_replay_decisions() -> None:
    base = _results(10)
    decisions = pd.DataFrame(
        {
            "step": [0, 5],
            "t_ns": [T0, T0 + 5 * PERIOD],
            "state": ["consistent", "overlay"],
            "monitor_mode": ["preserve", "damp"],
            "chosen": ["raw", "deblended"],
            "verifier_mode": ["normal", "short_horizon"],
            "scale": [1.0, 0.6],
            "horizon": [5, 2],
            "holding": [False, False],
            "raw.score": [0.9, 0.4],
            "deblended.score": [np.nan, 0.8],
        }
    )
    results = AuditResults(slug="x", report=base.report, steps=base.steps, decisions=decisions)
    columns = {c.entity: c for c in column_commands(results)}
    np.testing.assert_allclose(columns["verifier/raw"].values, [0.9, 0.4])
    np.testing.assert_array_equal(columns["verifier/deblended"].steps, [5])
    texts = [c for c in event_commands(results) if c.entity == "log/decisions"]
    assert [c.step for c in texts] == [0, 5]
    assert "deblended" in str(texts[1].fields["text"])


def test_findings_are_labelled_ranges_and_router_changes_are_states() -> None:
    results = _results(10, findings=[_finding(4, 7)], overlay_from=4)
    events = _by_entity(event_commands(results))
    states = [(c.step, c.fields["state"]) for c in events["router/state"]]
    assert states == [(0, "consistent"), (4, "overlay")]
    ranges = events["findings/overlay"]
    assert [c.step for c in ranges] == [4, 8]  # opens at the start, closes after the end
    assert str(ranges[0].fields["state"]).startswith("overlay steps 4-7")
    assert ranges[1].fields["state"] == "-"
    assert [c.step for c in events["log/findings"]] == [4]


def test_a_finding_that_lasts_to_the_last_step_is_left_open() -> None:
    events = _by_entity(event_commands(_results(10, findings=[_finding(6, 9)])))
    assert [c.step for c in events["findings/overlay"]] == [6]


def test_each_new_frame_logs_its_image_and_annotations() -> None:
    row = {str(k): v for k, v in _steps_table(10, overlay_from=0).iloc[3].to_dict().items()}
    commands = _by_entity(step_commands(_scene_step(3), row, CAMERAS, FoveationConfig()))
    image = "world/cameras/cam/image"
    for entity in ("", "/preserve", "/contact", "/corridor", "/observed", "/overlay"):
        assert len(commands[image + entity]) == 1, entity
    mask = commands[image + "/preserve"][0].fields["image"]
    assert mask.shape == (16, 16) and mask.dtype == np.uint8 and mask[8, 8] == 1
    box = commands[image + "/overlay"][0].fields["array"]
    np.testing.assert_array_equal(box, [[2.0, 3.0, 8.0, 9.0]])
    assert commands["world/cameras/cam"][0].archetype == "Transform3D"
    assert commands["world/tcp"][0].fields["positions"].shape == (1, 3)
    assert all(c.step == 3 and c.t_ns == T0 + 3 * PERIOD for c in commands["world/chunk"])


def test_a_step_without_a_new_frame_logs_no_image() -> None:
    commands = _by_entity(
        step_commands(_scene_step(3, with_image=False), None, CAMERAS, FoveationConfig())
    )
    assert not any(entity.startswith("world/cameras/cam/image") for entity in commands)
    assert "world/cameras/cam" in commands  # the camera pose still follows the arm


def test_the_plan_streams_every_step_and_ends_with_the_tcp_path() -> None:
    results = _results(5, findings=[_finding(1, 2)])
    plan = plan_recording(results, CAMERAS, [_scene_step(i) for i in range(5)], FoveationConfig())
    steps = list(plan.steps)
    assert steps[-1].entity == "world/tcp/path" and steps[-1].static
    assert len(steps[-1].fields["strips"][0]) == 5
    images = [c for c in steps if c.entity == "world/cameras/cam/image"]
    assert len(images) == 5
    static = _by_entity(list(plan.static))
    assert static["world/cameras/cam"][0].archetype == "Pinhole"
    assert static["risk/R"][0].archetype == "SeriesLines"
    kinds = [v.kind for v in plan.layout.views()]
    assert kinds.count("Spatial2DView") == 1
    assert {"TimeSeriesView", "StateTimelineView", "TextLogView", "Spatial3DView"} <= set(kinds)


def test_the_layout_shows_the_verifier_only_with_replay_data() -> None:
    names = [v.name for v in default_layout(["a", "b"], with_verifier=False).views()]
    assert "Verifier V_k" not in names
    names = [v.name for v in default_layout(["a", "b"], with_verifier=True).views()]
    assert "Verifier V_k" in names


# -- Rerun itself -----------------------------------------------------------------------------


def _rrd_rows(path: Path) -> tuple[Any, dict[tuple[str, bool], int], list[str]]:
    import rerun.chunk as chunk

    reader = chunk.RrdReader(str(path))
    recordings = reader.recordings()
    assert len(recordings) == 1
    rows: dict[tuple[str, bool], int] = collections.Counter()
    for piece in reader.store().stream():
        rows[(piece.entity_path, piece.is_static)] += piece.num_rows
    classes: list[str] = []
    for blueprint in reader.blueprints():
        for piece in reader.store(store=blueprint).stream():
            batch = piece.to_record_batch()
            if "ViewBlueprint:class_identifier" in batch.schema.names:
                for value in batch.column("ViewBlueprint:class_identifier").to_pylist():
                    classes.extend(value)
    return recordings[0], rows, classes


@pytest.fixture(scope="module")
def overlay_recording(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    folder = tmp_path_factory.mktemp("view")
    audit = CliRunner().invoke(
        main, ["audit", str(SAMPLES / "sim_overlay.mcap"), "-o", str(folder / "audit")]
    )
    assert audit.exit_code == 0, audit.output
    rrd = folder / "overlay.rrd"
    result = CliRunner().invoke(
        main,
        [
            "view",
            str(SAMPLES / "sim_overlay.mcap"),
            "--audit",
            str(folder / "audit"),
            "-o",
            str(rrd),
        ],
    )
    assert result.exit_code == 0, result.output
    return rrd, folder / "audit" / "sim_overlay"


def test_view_writes_a_recording_rerun_reads_back(overlay_recording: tuple[Path, Path]) -> None:
    rrd, audit = overlay_recording
    report = json.loads((audit / "report.json").read_text())
    steps = pd.read_parquet(audit / "steps.parquet")
    store, rows, classes = _rrd_rows(rrd)
    assert store.application_id == "actfovea"
    assert store.recording_id == report["log"]["content_hash"].removeprefix("sha256:")
    count = len(steps)
    for view in ("agentview", "wrist"):
        image = f"/world/cameras/{view}/image"
        assert rows[(image, False)] == count  # one frame per step in this log
        for part in ("preserve", "contact", "corridor", "observed", "overlay"):
            assert rows[(f"{image}/{part}", False)] == count
        assert rows[(f"/world/cameras/{view}", True)] == 1  # the pinhole
    assert rows[("/risk/R", False)] == count
    finite = int(np.isfinite(steps["agentview.geometric"]).sum())
    assert rows[("/consistency/agentview/geometric", False)] == finite
    assert rows[("/router/state", False)] == int((steps["state"] != steps["state"].shift()).sum())
    assert rows[("/findings/overlay", False)] >= 1
    assert rows[("/world/tcp/path", True)] == 1
    assert sorted(set(classes)) == ["2D", "3D", "StateTimeline", "TextLog", "TimeSeries"]
    assert classes.count("2D") == 2


def test_rerun_rrd_verify_accepts_the_recording(overlay_recording: tuple[Path, Path]) -> None:
    rrd, _ = overlay_recording
    rerun = shutil.which("rerun", path=str(Path(sys.executable).parent)) or shutil.which("rerun")
    assert rerun is not None, "the rerun CLI ships with rerun-sdk"
    # CI=true keeps the viewer's analytics off (no network here).
    completed = subprocess.run(
        [rerun, "rrd", "verify", str(rrd)],
        capture_output=True,
        text=True,
        env={**os.environ, "CI": "true"},
        check=False,
        timeout=300,
    )
    assert completed.returncode == 0, completed.stderr


def test_view_audits_the_log_itself_without_audit(tmp_path: Path) -> None:
    rrd = tmp_path / "freeze.rrd"
    result = CliRunner().invoke(main, ["view", str(SAMPLES / "sim_freeze.bag"), "-o", str(rrd)])
    assert result.exit_code == 0, result.output
    _, rows, _ = _rrd_rows(rrd)
    assert rows[("/findings/freeze", False)] >= 1
    assert rows[("/risk/R", False)] > 0


def test_view_refuses_an_audit_of_another_log(
    overlay_recording: tuple[Path, Path], tmp_path: Path
) -> None:
    _, audit = overlay_recording
    result = CliRunner().invoke(
        main,
        [
            "view",
            str(SAMPLES / "sim_clean.mcap"),
            "--audit",
            str(audit.parent),
            "-o",
            str(tmp_path / "x.rrd"),
        ],
    )
    assert result.exit_code == 1
    assert "no report of this log" in result.output
    assert not (tmp_path / "x.rrd").exists()
