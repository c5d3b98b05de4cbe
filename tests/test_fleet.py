"""Batches: the process pool and Ray engines give the serial results; interrupted runs resume."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest
from click.testing import CliRunner
from hypothesis import given
from hypothesis import strategies as st

from actfovea_replay.cli import main
from actfovea_replay.commands import engines as engines_module
from actfovea_replay.commands.audit import audit_logs
from actfovea_replay.commands.engines import (
    AuditTask,
    ProcessPoolEngine,
    RayEngine,
    SerialEngine,
    audit_task,
    largest_first,
    log_bytes,
)
from actfovea_replay.config import ActFoveaConfig
from actfovea_replay.errors import ExitCode
from actfovea_replay.ingest.load import LoadOptions

SAMPLES = Path(__file__).resolve().parent.parent / "sample_logs"
BATCH = [SAMPLES / "sim_overlay.mcap", SAMPLES / "sim_clean.mcap", SAMPLES / "sim_drift.mcap"]


def _outputs(folder: Path) -> dict[str, bytes]:
    return {
        str(path.relative_to(folder)): path.read_bytes()
        for path in sorted(folder.rglob("*"))
        if path.is_file()
    }


@pytest.fixture(scope="module")
def serial(tmp_path_factory: pytest.TempPathFactory) -> Path:
    folder = tmp_path_factory.mktemp("serial")
    audit_logs(BATCH, folder, LoadOptions(), engine=SerialEngine())
    return folder


def test_the_process_pool_writes_what_the_serial_run_writes(serial: Path, tmp_path: Path) -> None:
    audit_logs(BATCH, tmp_path, LoadOptions(), engine=ProcessPoolEngine(jobs=2))
    assert _outputs(tmp_path) == _outputs(serial)


def test_the_ray_engines_summary_equals_the_serial_one(serial: Path, tmp_path: Path) -> None:
    ray = pytest.importorskip("ray", reason="the [ray] extra (installed by make test)")
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False, configure_logging=False)
    try:
        run = audit_logs(BATCH, tmp_path, LoadOptions(), engine=RayEngine())
    finally:
        ray.shutdown()
    assert [result.error for result in run.results] == [None, None, None]
    assert (tmp_path / "summary.json").read_bytes() == (serial / "summary.json").read_bytes()
    assert _outputs(tmp_path) == _outputs(serial)


def test_one_failing_log_is_reported_and_the_others_finish(tmp_path: Path) -> None:
    broken = tmp_path / "broken.mcap"
    broken.write_bytes(b"\x89MCAP0\r\n" + b"\0" * 64)
    out = tmp_path / "out"
    run = audit_logs(
        [BATCH[0], broken, BATCH[1]], out, LoadOptions(), engine=ProcessPoolEngine(jobs=2)
    )
    assert run.exit_code == ExitCode.ERROR
    summary = json.loads((out / "summary.json").read_text())
    rows = {row["slug"]: row for row in summary["logs"]}
    assert rows["broken"]["verdict"] == "failed" and "broken.mcap" in rows["broken"]["error"]
    assert rows["sim_overlay"]["verdict"] == "disturbed" and rows["sim_clean"]["verdict"] == "clean"


def test_an_unexpected_exception_becomes_that_logs_error(monkeypatch: pytest.MonkeyPatch) -> None:
    def explode(*_: Any, **__: Any) -> Any:
        raise RuntimeError("boom")

    monkeypatch.setattr(engines_module, "audit_one", explode)
    result = audit_task(AuditTask(index=0, path=BATCH[0], slug="x"), LoadOptions())
    assert result.outcome is None and result.error is not None
    assert result.error.exit_code == ExitCode.ERROR
    assert "internal error (RuntimeError" in result.error.message and "boom" in result.error.message


class _Interrupted(BaseException):
    """Stands in for the batch being killed after some logs."""


def _counting(monkeypatch: pytest.MonkeyPatch, *, stop_after: int | None = None) -> list[str]:
    audited: list[str] = []
    real = engines_module.audit_one

    def wrapped(path: Path, *args: Any, **kwargs: Any) -> Any:
        if stop_after is not None and len(audited) == stop_after:
            raise _Interrupted
        audited.append(path.name)
        return real(path, *args, **kwargs)

    monkeypatch.setattr(engines_module, "audit_one", wrapped)
    return audited


def test_an_interrupted_batch_redoes_only_the_unfinished_logs(
    serial: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    with monkeypatch.context() as patch:
        _counting(patch, stop_after=1)
        with pytest.raises(_Interrupted):
            audit_logs(BATCH, tmp_path, LoadOptions())
    assert (tmp_path / "sim_overlay" / "report.json").is_file()
    assert not (tmp_path / "summary.json").exists()
    audited = _counting(monkeypatch)
    run = audit_logs(BATCH, tmp_path, LoadOptions())
    assert audited == ["sim_clean.mcap", "sim_drift.mcap"]
    assert [result.reused for result in run.results] == [True, False, False]
    assert _outputs(tmp_path) == _outputs(serial)


def test_force_a_new_config_or_a_damaged_report_audit_again(
    serial: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    audit_logs(BATCH, tmp_path, LoadOptions())
    audited = _counting(monkeypatch)
    audit_logs(BATCH, tmp_path, LoadOptions())
    assert audited == []
    audit_logs(BATCH, tmp_path, LoadOptions(), force=True)
    assert len(audited) == 3
    audited.clear()
    (tmp_path / "sim_clean" / "report.json").write_text("{")  # a damaged report
    audit_logs(BATCH, tmp_path, LoadOptions())
    assert audited == ["sim_clean.mcap"]
    audited.clear()
    other = ActFoveaConfig.from_dict({"risk": {"beta": 0.5}}, file="x.yaml")
    audit_logs(BATCH, tmp_path, LoadOptions(config=other))
    assert len(audited) == 3
    assert _outputs(tmp_path) != _outputs(serial)


def test_a_killed_audit_process_resumes_where_it_stopped(tmp_path: Path) -> None:
    out = tmp_path / "out"
    logs = [SAMPLES / "sim_overlay.mcap", SAMPLES / "sim_freeze.bag", SAMPLES / "sim_delay_honest"]
    script = shutil.which("actfovea", path=str(Path(sys.executable).parent)) or "actfovea"
    command = [script, "audit", *map(str, logs), "-o", str(out)]
    process = subprocess.Popen(
        [*command, "--jobs", "1", "--no-progress"],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        start_new_session=True,
    )
    deadline = time.monotonic() + 120
    while not (out / "sim_overlay" / "report.json").exists() and time.monotonic() < deadline:
        if process.poll() is not None:
            break
        time.sleep(0.02)
    os.killpg(process.pid, signal.SIGKILL)
    process.wait()
    if (out / "summary.json").exists():
        pytest.skip("the batch finished before it could be killed")
    result = CliRunner().invoke(main, ["audit", *map(str, logs), "-o", str(out), "--jobs", "1"])
    assert result.exit_code == 0, result.output
    assert (
        "note: sim_overlay: its report has the same content and config hashes; reused"
        in result.output
    )
    assert "note: sim_delay_honest" not in result.output  # not finished before the kill: redone


def _fleet_folder(root: Path) -> Path:
    """A fleet's day of logs: nested folders, sidecars beside the logs, a rosbag2 bag."""
    (root / "robot_a").mkdir(parents=True)
    (root / "robot_b" / "morning").mkdir(parents=True)
    (root / ".cache").mkdir()
    shutil.copy(SAMPLES / "sim_overlay.mcap", root / "robot_a" / "sim_overlay.mcap")
    shutil.copy(SAMPLES / "sim_overlay.truth.json", root / "robot_a" / "sim_overlay.truth.json")
    shutil.copy(SAMPLES / "sim_clean.mcap", root / "robot_b" / "morning" / "sim_clean.mcap")
    shutil.copytree(SAMPLES / "sim_delay_honest", root / "robot_b" / "sim_delay_honest")
    shutil.copy(SAMPLES / "sim_clean.mcap", root / ".cache" / "hidden.mcap")
    (root / "robot_a" / "notes.txt").write_text("not a log")
    return root


def test_a_folder_stands_for_every_log_below_it(tmp_path: Path) -> None:
    from actfovea_replay.ingest.readers import expand_log_paths

    fleet = _fleet_folder(tmp_path / "fleet")
    single = SAMPLES / "sim_freeze.bag"
    found = expand_log_paths([fleet, single])
    assert [path.relative_to(tmp_path) for path in found[:3]] == [
        Path("fleet/robot_a/sim_overlay.mcap"),
        Path("fleet/robot_b/morning/sim_clean.mcap"),
        Path("fleet/robot_b/sim_delay_honest"),
    ]
    assert found[3] == single
    bag = fleet / "robot_b" / "sim_delay_honest"
    assert expand_log_paths([bag]) == [bag]  # a rosbag2 directory is one log
    missing = tmp_path / "missing.mcap"
    assert expand_log_paths([missing]) == [missing]  # reported by that log's audit


def test_a_folder_without_logs_is_a_one_line_error(tmp_path: Path) -> None:
    (tmp_path / "empty" / "sub").mkdir(parents=True)
    (tmp_path / "empty" / "sub" / "readme.md").write_text("no logs here")
    result = CliRunner().invoke(main, ["audit", str(tmp_path / "empty"), "-o", str(tmp_path / "o")])
    assert result.exit_code == int(ExitCode.ERROR)
    assert "a folder with no log below it" in result.output
    assert str(tmp_path / "empty") in result.output


def test_a_rerun_over_a_folder_reuses_every_finished_report(tmp_path: Path) -> None:
    fleet = _fleet_folder(tmp_path / "fleet")
    out = tmp_path / "out"
    first = CliRunner().invoke(main, ["audit", str(fleet), "-o", str(out), "--jobs", "1"])
    assert first.exit_code == 0, first.output
    summary = json.loads((out / "summary.json").read_text())
    assert [row["slug"] for row in summary["logs"]] == [
        "sim_clean",
        "sim_delay_honest",
        "sim_overlay",
    ]
    written = _outputs(out)
    (out / "sim_clean" / "report.json").unlink()  # as if killed before this one finished
    second = CliRunner().invoke(main, ["audit", str(fleet), "-o", str(out), "--jobs", "1"])
    assert second.exit_code == 0, second.output
    assert "note: sim_overlay: its report has the same content and config hashes" in second.output
    assert "note: sim_delay_honest: its report has the same" in second.output
    assert "note: sim_clean" not in second.output
    assert _outputs(out) == written


def test_a_symlink_back_up_the_tree_is_searched_once(tmp_path: Path) -> None:
    from actfovea_replay.ingest.readers import expand_log_paths

    fleet = _fleet_folder(tmp_path / "fleet")
    (fleet / "robot_a" / "loop").symlink_to(fleet, target_is_directory=True)
    found = expand_log_paths([fleet])
    assert [path.name for path in found] == [
        "sim_overlay.mcap",
        "sim_clean.mcap",
        "sim_delay_honest",
    ]


def test_a_pool_worker_leaves_ctrl_c_to_the_parent() -> None:
    """A terminal's Ctrl-C reaches the whole process group; the workers ignore it, so only the
    parent's KeyboardInterrupt ends the batch (run in a fresh interpreter: it sets a handler)."""
    code = (
        "import signal\n"
        "from actfovea_replay.commands.engines import init_pool_worker\n"
        "init_pool_worker()\n"
        "print(signal.getsignal(signal.SIGINT) is signal.SIG_IGN)\n"
    )
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert run.stdout.strip() == "True"


def test_log_bytes_of_a_file_a_bag_directory_and_a_missing_path(tmp_path: Path) -> None:
    (tmp_path / "a.mcap").write_bytes(b"x" * 5)
    bag = tmp_path / "bag"
    (bag / "sub").mkdir(parents=True)
    (bag / "metadata.yaml").write_bytes(b"y" * 3)
    (bag / "sub" / "bag_0.db3").write_bytes(b"z" * 7)
    assert log_bytes(tmp_path / "a.mcap") == 5
    assert log_bytes(bag) == 10
    assert log_bytes(tmp_path / "missing.mcap") == 0


@given(st.lists(st.integers(min_value=0, max_value=5), max_size=12))
def test_largest_first_is_a_stable_sort_by_decreasing_size(sizes: list[int]) -> None:
    tasks = [AuditTask(index=i, path=Path(f"{i}.mcap"), slug=str(i)) for i in range(len(sizes))]
    ordered = largest_first(tasks, lambda path: sizes[int(path.stem)])
    # The reference: a stable sort of the batch by decreasing size.
    expected = sorted(tasks, key=lambda task: -sizes[task.index])
    assert [task.index for task in ordered] == [task.index for task in expected]
