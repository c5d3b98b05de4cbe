"""Outputs: atomic writes, output folders with a file in the way, outputs kept off the inputs."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from actfovea_replay.atomic import (
    check_output_file,
    prepare_output_folder,
    write_text_atomically,
)
from actfovea_replay.errors import ExitCode, UsageError

SAMPLES = Path(__file__).resolve().parent.parent / "sample_logs"


def test_check_output_file_refuses_a_directory_log_and_a_directory_output(tmp_path: Path) -> None:
    bag = tmp_path / "episode_bag"  # a rosbag2 log is a directory
    bag.mkdir()
    (bag / "metadata.yaml").write_text("rosbag2_bagfile_information: {}\n")
    with pytest.raises(UsageError, match="input log"):
        check_output_file(bag, bag / "annotated.mcap")
    with pytest.raises(UsageError, match="input log"):
        check_output_file(bag, bag / "deeper" / "annotated.mcap")
    with pytest.raises(UsageError, match="directory"):
        check_output_file(SAMPLES / "sim_overlay.mcap", tmp_path)
    check_output_file(bag, tmp_path / "annotated.mcap")  # beside it is fine


def test_check_output_file_refuses_the_input_and_a_link_to_it(tmp_path: Path) -> None:
    log = tmp_path / "run.mcap"
    log.write_bytes(b"\x89MCAP0\r\n")
    link = tmp_path / "link.mcap"
    link.symlink_to(log)
    with pytest.raises(UsageError, match="input log"):
        check_output_file(log, log)
    with pytest.raises(UsageError, match="input log"):  # resolves to the input itself
        check_output_file(log, link)


@pytest.mark.parametrize("depth", [0, 1, 3])
def test_a_file_in_the_way_of_an_output_folder_is_a_usage_error_naming_it(
    tmp_path: Path, depth: int
) -> None:
    blocking = tmp_path / "afile"
    blocking.write_text("not a folder\n")
    folder = blocking.joinpath(*(["sub"] * depth)) if depth else blocking
    with pytest.raises(UsageError, match="in the way") as caught:
        prepare_output_folder(folder)
    assert caught.value.exit_code is ExitCode.USAGE
    assert caught.value.file == "afile"
    assert blocking.read_text() == "not a folder\n"
    with pytest.raises(UsageError, match="afile"):
        write_text_atomically(blocking / "report.json", "{}")


def test_an_atomic_write_creates_its_folders_and_leaves_no_temporary(tmp_path: Path) -> None:
    target = tmp_path / "a" / "b" / "report.json"
    write_text_atomically(target, "{}\n")
    write_text_atomically(target, "[]\n")
    assert target.read_text() == "[]\n"
    assert sorted(p.name for p in target.parent.iterdir()) == ["report.json"]
    umask = os.umask(0)
    os.umask(umask)
    assert target.stat().st_mode & 0o777 == 0o666 & ~umask


def _actfovea(*args: str, cwd: Path) -> subprocess.CompletedProcess[str]:
    command = [sys.executable, "-c", "from actfovea_replay.cli import main; main()", *args]
    return subprocess.run(command, cwd=cwd, capture_output=True, text=True, check=False)


@pytest.mark.parametrize(
    "args",
    [
        ("inject", str(SAMPLES / "sim_clean.mcap"), "--disturb", "freeze", "-o", "afile/x.mcap"),
        ("expectations", str(SAMPLES / "sim_clean.mcap"), "-o", "afile/e.yaml"),
        ("view", str(SAMPLES / "scripted_reach.mcap"), "-o", "afile/x.rrd"),
        ("audit", str(SAMPLES / "scripted_reach.mcap"), "-o", "afile/sub"),
        # These three fail before their work (episodes, audits), not after it.
        ("eval", "--task", "reach", "--episodes", "1", "--disturb", "clean", "-o", "afile"),
        ("simulate", "--task", "reach", "-o", "afile/x.mcap"),
        ("regress", str(SAMPLES / "expectations.yaml"), "--junit", "afile/j.xml"),
    ],
    ids=lambda args: args[0],
)
def test_an_output_under_a_file_is_one_line_and_exit_2(tmp_path: Path, args: tuple[str]) -> None:
    (tmp_path / "afile").write_text("x\n")
    run = _actfovea(*args, cwd=tmp_path)
    assert run.returncode == ExitCode.USAGE, run.stderr
    errors = [line for line in run.stderr.splitlines() if line.startswith("ERROR")]
    assert len(errors) == 1, run.stderr
    assert "afile" in errors[0]
    assert "Traceback" not in run.stderr
    assert (tmp_path / "afile").read_text() == "x\n"
