"""``actfovea simulate``: closed-loop recording in the log contract, deterministic, with truth."""

from __future__ import annotations

import pytest
from cli_helpers import run_cli
from mcap.reader import make_reader

from actfovea_replay.commands.simulate import SimulateOptions, simulate_episode
from actfovea_replay.disturb import GroundTruth, parse_disturbance
from actfovea_replay.errors import ExitCode
from actfovea_replay.ingest.load import load_episode
from actfovea_replay.ingest.readers.base import LogFormat

SHORT = ["--task", "reach", "--seed", "1"]


def _metadata(path):
    with path.open("rb") as stream:
        reader = make_reader(stream)
        return {record.name: dict(record.metadata) for record in reader.iter_metadata()}


def test_same_seed_twice_gives_byte_identical_logs(tmp_path):
    first, second = tmp_path / "a.mcap", tmp_path / "b.mcap"
    assert run_cli("simulate", *SHORT, "--disturb", "freeze:onset=5", "-o", first).code == 0
    assert run_cli("simulate", *SHORT, "--disturb", "freeze:onset=5", "-o", second).code == 0
    assert first.read_bytes() == second.read_bytes()
    assert (tmp_path / "a.truth.json").read_text() == (tmp_path / "b.truth.json").read_text()


def test_recorded_log_follows_the_contract_and_carries_its_truth(tmp_path):
    path = tmp_path / "run.mcap"
    run = run_cli("simulate", *SHORT, "--disturb", "overlay:onset=4", "-o", path)
    assert run.code == ExitCode.OK, run.stderr
    assert run.stdout.startswith("run.mcap: reach panda seed 1 [overlay:")
    info = run_cli("info", "--json", path)
    assert info.code == ExitCode.OK, info.stderr
    log = info.json()["logs"][0]
    roles = {t["role"] for t in log["topics"]}
    assert {
        "robot_description",
        "tf_static",
        "joint_states",
        "ee_pose",
        "action_chunk",
        "action",
        "camera_image[agentview]",
        "camera_image[wrist]",
        "camera_info[agentview]",
        "camera_info[wrist]",
    } <= roles
    cameras = {c["view"]: c["extrinsics"] for c in log["cameras"]}
    assert cameras["agentview"]["mount"] == "fixed"
    assert cameras["wrist"]["mount"] == "robot link"
    metadata = _metadata(path)
    truth = GroundTruth.from_record(metadata["actfovea.ground_truth"])
    sidecar = GroundTruth.from_json((tmp_path / "run.truth.json").read_text())
    assert truth == sidecar
    assert truth.type == "overlay" and truth.onset_step == 4
    assert set(truth.frames) == {"agentview", "wrist"}
    assert metadata["actfovea.renderer"]["backend"] in ("egl", "osmesa")
    assert metadata["actfovea.simulation"]["task"] == "reach"


def test_executed_actions_are_the_logged_chunk_in_force(tmp_path):
    path = tmp_path / "drift.mcap"
    config = parse_disturbance("drift:onset=2")
    outcome = simulate_episode(path, SimulateOptions(task="reach", seed=2, disturbance=config))
    episode, problems = load_episode(path)
    assert not [p for p in problems if p.kind.degrades]
    assert len(episode.steps) == outcome.steps
    for step in episode.steps:
        assert step.chunk is not None
        offset = step.index - step.chunk.query_step
        assert (step.action.action == step.chunk.message.actions[offset]).all()
    # Drift changed what was executed: the truth names the chunks it touched.
    assert outcome.ground_truth.type == "drift" and outcome.ground_truth.chunk_steps


def test_pause_holds_the_robot_still(tmp_path):
    path = tmp_path / "pause.mcap"
    run = run_cli("simulate", *SHORT, "--pause", "5:10", "-o", path)
    assert run.code == ExitCode.OK, run.stderr
    episode, _ = load_episode(path)
    for step in episode.steps[5:15]:
        assert (step.action.action[:6] == 0).all()
    assert _metadata(path)["actfovea.simulation"]["pause"] == "5:10"


@pytest.mark.parametrize(
    ("name", "log_format"),
    [("run.bag", "ros1-bag"), ("run_bag", "ros2-bag-sqlite3")],
)
def test_output_format_follows_the_name(tmp_path, name, log_format):
    path = tmp_path / name
    assert run_cli("simulate", *SHORT, "-o", path).code == ExitCode.OK
    info = run_cli("info", "--json", path).json()["logs"][0]
    assert info["format"] == log_format
    assert info["policy"]["control_hz"] == 20.0


def test_ur5e_runs(tmp_path):
    path = tmp_path / "ur.mcap"
    run = run_cli("simulate", "--robot", "ur5e", *SHORT, "-o", path)
    assert run.code == ExitCode.OK, run.stderr
    info = run_cli("info", "--json", path).json()["logs"][0]
    assert info["robot"]["name"].startswith("ur5e")


def test_bad_disturbance_spec_is_a_usage_error(tmp_path):
    run = run_cli("simulate", *SHORT, "--disturb", "overlay:alpah=0.5", "-o", tmp_path / "x.mcap")
    assert run.code == ExitCode.USAGE
    assert run.stderr.startswith("ERROR: ")
    assert "alpah" in run.stderr
    assert not (tmp_path / "x.mcap").exists()


def test_formats_enum_is_complete():
    assert {f.value for f in LogFormat} == {"mcap", "ros2-bag-sqlite3", "ros2-bag-mcap", "ros1-bag"}


def test_output_never_replaces_a_folder_that_is_not_a_bag(tmp_path):
    folder = tmp_path / "userdir"
    folder.mkdir()
    (folder / "notes.txt").write_text("precious")
    run = run_cli("simulate", *SHORT, "-o", folder)
    assert run.code == ExitCode.USAGE
    assert "refusing to replace userdir: it exists and is not a rosbag2 directory" in run.stderr
    assert (folder / "notes.txt").read_text() == "precious"


def test_inject_refuses_an_output_that_shares_the_input_sidecars(tmp_path):
    source = tmp_path / "run.bag"
    assert run_cli("simulate", *SHORT, "--disturb", "freeze:onset=5", "-o", source).code == 0
    truth = (tmp_path / "run.truth.json").read_text()
    run = run_cli("inject", source, "--disturb", "overlay", "-o", tmp_path / "run.mcap")
    assert run.code == ExitCode.USAGE
    assert "would overwrite the input's sidecar files" in run.stderr
    assert (tmp_path / "run.truth.json").read_text() == truth
