"""Datasets as logs (issue 25): LeRobot v3.0 / v2.1 and robomimic HDF5, built by the tests.

Every dataset here is made from the shipped sample logs with ``actfovea convert`` (or with
the writer directly, for the layouts other tools write: openpi's LIBERO conversion, LIBERO's
own HDF5), in a temporary folder: nothing is downloaded.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import h5py
import numpy as np
import pytest
from cli_helpers import Run, run_cli

from actfovea_replay.errors import ExitCode
from actfovea_replay.ingest.datasets import parse_episodes, split_member
from actfovea_replay.ingest.datasets.reader import quaternion_xyzw_to_axis_angle
from actfovea_replay.ingest.load import EpisodeSource, LoadOptions
from actfovea_replay.ingest.readers import expand_log_paths
from actfovea_replay.ingest.writers.datasets import EpisodeArrays, write_hdf5, write_lerobot
from actfovea_replay.report.identity import content_hash
from actfovea_replay.report.slugs import slug_for

SAMPLES = Path(__file__).resolve().parent.parent / "sample_logs"
GOLDEN = SAMPLES / "golden"


def _golden_types(name: str) -> set[str]:
    report = json.loads((GOLDEN / f"{name}.report.json").read_text())
    return {finding["type"] for finding in report["findings"]}


def _report(out: Path, slug: str) -> dict:
    return json.loads((out / slug / "report.json").read_text())


def _one_line_error(run: Run) -> str:
    errors = [line for line in run.stderr.splitlines() if line.startswith("ERROR:")]
    assert errors, run.stderr
    assert "Traceback" not in run.stderr + run.stdout
    return errors[0]


@pytest.fixture(scope="module")
def v3(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """sim_overlay and sim_freeze as one LeRobot v3.0 dataset (H.264, one video per camera
    holding both episodes), calibration included."""
    root = tmp_path_factory.mktemp("v3") / "sims"
    run = run_cli("convert", SAMPLES / "sim_overlay.mcap", SAMPLES / "sim_freeze.bag", "-o", root)
    assert run.code == 0, run.stderr
    assert "2 episode(s)" in run.stdout
    return root


@pytest.fixture(scope="module")
def v3_audit(v3: Path, tmp_path_factory: pytest.TempPathFactory) -> tuple[Run, Path]:
    out = tmp_path_factory.mktemp("v3-audit") / "audit"
    return run_cli("audit", v3, "-o", out, "--jobs", "1", "--no-progress"), out


def test_lerobot_v3_layout(v3: Path) -> None:
    info = json.loads((v3 / "meta" / "info.json").read_text())
    assert info["codebase_version"] == "v3.0"
    assert info["total_episodes"] == 2
    assert info["features"]["observation.images.agentview"]["dtype"] == "video"
    assert (v3 / "videos" / "observation.images.agentview" / "chunk-000" / "file-000.mp4").is_file()
    assert (v3 / "data" / "chunk-000" / "file-000.parquet").is_file()
    import pyarrow.parquet as pq

    episodes = pq.read_table(v3 / "meta" / "episodes" / "chunk-000" / "file-000.parquet")
    rows = episodes.to_pylist()
    assert [r["episode_index"] for r in rows] == [0, 1]
    key = "videos/observation.images.agentview"
    assert rows[0][f"{key}/from_timestamp"] == 0.0
    assert rows[1][f"{key}/from_timestamp"] == pytest.approx(rows[0][f"{key}/to_timestamp"])
    assert rows[1]["dataset_from_index"] == rows[0]["dataset_to_index"]
    for name in ("roles.yaml", "calibration.yaml", "robot.urdf"):
        assert (v3 / name).is_file()


def test_each_episode_keeps_its_own_camera_pose(v3: Path) -> None:
    """The simulator moves its cameras a little per episode: the calibration sidecar then
    holds one calibration per episode, and each episode reads back its log's."""
    for member, log in (("ep0", "sim_overlay.mcap"), ("ep1", "sim_freeze.bag")):
        with EpisodeSource(SAMPLES / log) as original, EpisodeSource(v3 / member) as converted:
            for view in ("agentview", "wrist"):
                a = original.calibration.cameras[view].extrinsics
                b = converted.calibration.cameras[view].extrinsics
                assert a is not None and b is not None
                assert a.parent_frame == b.parent_frame
                np.testing.assert_allclose(a.parent_from_optical, b.parent_from_optical, atol=1e-9)


def test_audit_of_converted_dataset_finds_what_the_log_audit_found(
    v3: Path, v3_audit: tuple[Run, Path]
) -> None:
    run, out = v3_audit
    assert run.code == 0, run.stderr
    assert "sims/ep0" in run.stdout and "sims/ep1" in run.stdout
    overlay, freeze = _report(out, "sims/ep0"), _report(out, "sims/ep1")
    assert {f["type"] for f in overlay["findings"]} == _golden_types("sim_overlay")
    assert {f["type"] for f in freeze["findings"]} == _golden_types("sim_freeze")
    assert overlay["log"]["name"] == "sims/ep0"
    assert overlay["log"]["format"] == "lerobot-v3.0"
    summary = json.loads((out / "summary.json").read_text())
    assert [row["slug"] for row in summary["logs"]] == ["sims/ep0", "sims/ep1"]
    evidence = next(n for n in overlay["notes"] if n["code"] == "evidence")
    assert evidence["values"]["projected_cameras"] == ["agentview", "wrist"]
    assert evidence["values"]["kinematic_reference"].startswith("forward kinematics")


def test_rerun_reuses_and_episodes_select(v3: Path, v3_audit: tuple[Run, Path]) -> None:
    _, out = v3_audit
    before = content_hash(v3)
    again = run_cli("audit", v3, "-o", out, "--episodes", "1", "--no-progress")
    assert again.code == 0, again.stderr
    assert "reused" in again.stderr
    assert "sims/ep1" in again.stdout and "sims/ep0" not in again.stdout
    assert content_hash(v3) == before  # the input is never modified


def test_episode_selection_and_slugs(v3: Path) -> None:
    assert parse_episodes("3,7-9") == frozenset({3, 7, 8, 9})
    members = expand_log_paths([v3], episodes=frozenset({1}))
    assert members == [v3 / "ep1"]
    assert split_member(v3 / "ep1") is not None
    assert slug_for(expand_log_paths([v3])) == ["sims/ep0", "sims/ep1"]
    with pytest.raises(Exception, match="no episode selected"):
        expand_log_paths([v3], episodes=frozenset({7}))
    bad = run_cli("audit", v3, "-o", v3.parent / "x", "--episodes", "3-1")
    assert bad.code == ExitCode.USAGE


def test_no_calibration_audit_runs_and_says_what_evidence_it_had(tmp_path: Path) -> None:
    dataset = tmp_path / "nocal"
    assert (
        run_cli("convert", SAMPLES / "sim_clean.mcap", "-o", dataset, "--no-calibration").code == 0
    )
    assert not (dataset / "calibration.yaml").exists()
    out = tmp_path / "audit"
    run = run_cli("audit", dataset, "-o", out, "--no-progress")
    assert run.code == 0, run.stderr
    report = _report(out, "nocal/ep0")
    # The same evidence as the log audited without its calibration: the same finding types
    # (an onset may move by a step: H.264 frames, and no recorder clocks).
    strip = tmp_path / "strip.topics.yaml"
    strip.write_text(
        "tf_static: null\ncameras:\n"
        "  agentview: {image: /camera/agentview/image_raw/compressed}\n"
        "  wrist: {image: /camera/wrist/image_raw/compressed}\n"
    )
    log_out = tmp_path / "log-audit"
    log_run = run_cli(
        "audit", SAMPLES / "sim_clean.mcap", "-o", log_out, "--topics", strip, "--no-progress"
    )
    assert log_run.code == 0, log_run.stderr
    expected = _report(log_out, "sim_clean")["findings"]
    assert sorted(f["type"] for f in report["findings"]) == sorted(f["type"] for f in expected)
    evidence = next(n for n in report["notes"] if n["code"] == "evidence")
    assert evidence["values"]["projected_cameras"] == []
    assert evidence["values"]["image_plane_only_cameras"] == ["agentview", "wrist"]
    messages = " ".join(n["message"] for n in report["notes"])
    assert "projection unavailable" in messages


def test_lerobot_v21_with_images_in_the_table(tmp_path: Path) -> None:
    dataset = tmp_path / "v21"
    run = run_cli(
        "convert",
        SAMPLES / "scripted_reach.mcap",
        "-o",
        dataset,
        "--lerobot-version",
        "2.1",
        "--images",
        "parquet",
    )
    assert run.code == 0, run.stderr
    assert (dataset / "meta" / "episodes.jsonl").is_file()
    assert (dataset / "data" / "chunk-000" / "episode_000000.parquet").is_file()
    info = run_cli("info", dataset, "--json")
    assert info.code == 0, info.stderr
    document = info.json()["logs"][0]
    assert document["format"] == "lerobot-v2.1"
    assert document["file"] == "v21/ep0"
    assert document["steps"] == 60
    with (
        EpisodeSource(SAMPLES / "scripted_reach.mcap") as log,
        EpisodeSource(dataset / "ep0") as ds,
    ):
        for original, converted in zip(log.steps(), ds.steps(), strict=True):
            for view in ("agentview", "wrist"):
                a, b = original.images[view], converted.images[view]
                assert a is not None and b is not None
                assert np.array_equal(a.rgb(), b.rgb())  # PNG in the table: lossless
            np.testing.assert_allclose(
                original.action.action, converted.action.action, rtol=1e-6, atol=1e-7
            )


def test_av1_video_when_ffmpeg_has_it(tmp_path: Path) -> None:
    import av

    try:
        av.codec.Codec("libsvtav1", "w")
        av.codec.Codec("libdav1d", "r")
    except Exception:
        pytest.skip("this FFmpeg has no AV1 encoder or decoder")
    dataset = tmp_path / "av1"
    assert (
        run_cli("convert", SAMPLES / "scripted_reach.mcap", "-o", dataset, "--codec", "av1").code
        == 0
    )
    info = json.loads((dataset / "meta" / "info.json").read_text())
    assert info["features"]["observation.images.agentview"]["info"]["video.codec"] == "libsvtav1"
    with av.open(str(dataset / "videos/observation.images.agentview/chunk-000/file-000.mp4")) as c:
        assert c.streams.video[0].codec_context.name in ("libdav1d", "av1")
    out = tmp_path / "audit"
    run = run_cli("audit", dataset, "-o", out, "--no-progress")
    assert run.code == 0, run.stderr
    assert _report(out, "av1/ep0")["verdict"] == "clean"


def test_hdf5_round_trip(tmp_path: Path) -> None:
    path = tmp_path / "demos.hdf5"
    run = run_cli("convert", SAMPLES / "sim_drift.mcap", "-o", path, "--to", "hdf5")
    assert run.code == 0, run.stderr
    with h5py.File(path, "r") as handle:
        demo = handle["data/demo_0"]
        assert "actions" in demo and "obs/agentview_rgb" in demo and "obs/joint_states" in demo
    assert (tmp_path / "demos.roles.yaml").is_file()
    out = tmp_path / "audit"
    audit = run_cli("audit", path, "-o", out, "--no-progress")
    assert audit.code == 0, audit.stderr
    report = _report(out, "demos/demo_0")
    assert report["log"]["format"] == "robomimic-hdf5"
    assert {f["type"] for f in report["findings"]} == _golden_types("sim_drift")


def _libero_episode(source_log: Path, *, upside_down: bool) -> tuple[EpisodeArrays, list]:
    """An episode in openpi's LIBERO layout from a sample log with /ee_pose: `image`,
    `wrist_image`, 8-D `state` (position, axis-angle, two fingers), 7-D `actions`."""
    with EpisodeSource(source_log) as source:
        steps = list(source.steps())
    rows = []
    frames: dict[str, list] = {"agentview": [], "wrist": []}
    for step in steps:
        assert step.ee_pose is not None and step.joint_state is not None
        rotvec = quaternion_xyzw_to_axis_angle(step.ee_pose.orientation_xyzw)
        finger = float(step.joint_state.positions[-1])
        rows.append([*step.ee_pose.position, *rotvec, finger, -finger])
        for view, kept in frames.items():
            image = step.images[view]
            assert image is not None
            rgb = image.rgb()
            kept.append(np.ascontiguousarray(rgb[::-1, ::-1]) if upside_down else rgb)
    t0 = steps[0].t_ns
    episode = EpisodeArrays(
        times_s=np.array([(s.t_ns - t0) / 1e9 for s in steps]),
        columns={
            "state": np.array(rows),
            "actions": np.stack([s.action.action for s in steps]),
        },
        frames=frames,
        instruction="pick the cylinder",
    )
    return episode, steps


def test_libero_preset_pose_only_state(tmp_path: Path) -> None:
    episode, _ = _libero_episode(SAMPLES / "sim_overlay.mcap", upside_down=False)
    dataset = tmp_path / "libero"
    write_lerobot(
        dataset,
        [episode],
        fps=20.0,
        images="parquet",
        image_keys={"agentview": "image", "wrist": "wrist_image"},
    )
    info = run_cli("info", dataset, "--preset", "libero")
    assert info.code == 0, info.stderr
    assert "roles:     dataset roles: preset libero" in info.stdout
    assert "the end-effector pose is the kinematic reference" in info.stdout
    assert "ee_pose" in info.stdout and "joint_states" not in info.stdout
    out = tmp_path / "audit"
    audit = run_cli("audit", dataset, "-o", out, "--preset", "libero", "--no-progress")
    assert audit.code == 0, audit.stderr
    report = _report(out, "libero/ep0")
    evidence = next(n for n in report["notes"] if n["code"] == "evidence")
    assert evidence["values"]["kinematic_reference"].startswith("end-effector pose used directly")
    assert report["policy"]["action_space"] == "ee_delta"
    # Without the preset: detection reads the 8-D state as openpi's pose and says so.
    detected = run_cli("info", dataset)
    assert detected.code == 0, detected.stderr
    assert "assumed:   end-effector pose = state[0:3] + state[3:6] (axis_angle)" in detected.stdout
    assert "assumed:   executed action = actions" in detected.stdout


def test_libero_hdf5_preset_turns_the_images_and_names_the_joints(tmp_path: Path) -> None:
    episode, steps = _libero_episode(SAMPLES / "scripted_reach.mcap", upside_down=True)
    joints = np.stack([s.joint_state.positions for s in steps])
    episode.columns = {
        "obs/joint_states": joints[:, :7],
        "obs/gripper_states": np.stack([joints[:, 7], -joints[:, 7]], axis=1),
        "obs/ee_pos": episode.columns["state"][:, :3],
        "obs/ee_ori": episode.columns["state"][:, 3:6],
        "actions": episode.columns["actions"],
    }
    path = tmp_path / "libero_spatial_demo.hdf5"
    write_hdf5(
        path,
        [episode],
        fps=20.0,
        image_keys={"agentview": "obs/agentview_rgb", "wrist": "obs/eye_in_hand_rgb"},
    )
    options = LoadOptions(preset="libero-hdf5")
    with EpisodeSource(path / "demo_0", options) as source:
        assert source.views == ("agentview", "wrist")
        converted = list(source.steps())
        assert source.calibration.urdf_source == "preset libero-hdf5: robot panda"
    first = converted[0]
    assert first.joint_state is not None
    assert first.joint_state.names[:7] == tuple(f"panda_joint{i}" for i in range(1, 8))
    original = steps[0].images["agentview"]
    turned = first.images["agentview"]
    assert original is not None and turned is not None
    assert np.array_equal(original.rgb(), turned.rgb())  # upside down in the file, upright here
    out = tmp_path / "audit"
    audit = run_cli("audit", path, "-o", out, "--preset", "libero-hdf5", "--no-progress")
    assert audit.code in (ExitCode.OK, ExitCode.DEGRADED), audit.stderr
    assert _report(out, "libero_spatial_demo/demo_0")["steps"]["count"] == len(steps)


def test_joint_position_preset_and_robot_option(tmp_path: Path) -> None:
    with EpisodeSource(SAMPLES / "scripted_reach.mcap") as source:
        steps = list(source.steps())
    names = steps[0].joint_state.names
    episode = EpisodeArrays(
        times_s=np.arange(len(steps)) / 20.0,
        columns={
            "observation.state": np.stack([s.joint_state.positions for s in steps]),
            "action": np.stack([s.joint_state.positions for s in steps]),
        },
        names={"observation.state": names},
        frames={
            "front": [s.images["agentview"].rgb() for s in steps],
        },
    )
    dataset = tmp_path / "joints"
    write_lerobot(dataset, [episode], fps=20.0, codec="mpeg4")
    info = run_cli("info", dataset, "--preset", "joint-position", "--robot", "panda", "--json")
    assert info.code == 0, info.stderr
    document = info.json()["logs"][0]
    assert document["policy"]["action_space"] == "joint_position"
    assert "front" in json.dumps(document["cameras"])
    text = run_cli("info", dataset, "--preset", "joint-position", "--robot", "panda")
    assert "robot panda (bundled)" in text.stdout
    assert "cameras from the image features: front = observation.images.front" in text.stdout
    unknown = run_cli("info", dataset, "--robot", "kuka")
    assert unknown.code == ExitCode.USAGE


# -- malformed datasets: one line, never a traceback, the input untouched ----------------


@pytest.fixture
def small(tmp_path: Path) -> Path:
    dataset = tmp_path / "small"
    assert run_cli("convert", SAMPLES / "scripted_reach.mcap", "-o", dataset).code == 0
    return dataset


def test_missing_info_json(small: Path, tmp_path: Path) -> None:
    (small / "meta" / "info.json").unlink()
    before = content_hash(small)
    run = run_cli("audit", small, "-o", tmp_path / "out")
    assert run.code == ExitCode.ERROR
    line = _one_line_error(run)
    assert "small" in line and "meta/info.json" in line
    assert content_hash(small) == before


def test_video_shorter_than_its_parquet(small: Path, tmp_path: Path) -> None:
    from actfovea_replay.ingest.writers.datasets import VideoFile

    video = small / "videos" / "observation.images.wrist" / "chunk-000" / "file-000.mp4"
    with EpisodeSource(SAMPLES / "scripted_reach.mcap") as source:
        frames = [step.images["wrist"].rgb() for step in source.steps()][:40]
    video.unlink()
    short = VideoFile(video, codec="libx264", fps=20.0, width=128, height=128)
    short.append(frames)
    short.close()
    before = content_hash(small)
    out = tmp_path / "out"
    run = run_cli("audit", small, "-o", out, "--no-progress")
    assert run.code == ExitCode.DEGRADED, run.stderr
    assert "Traceback" not in run.stderr
    report = _report(out, "small/ep0")
    assert report["steps"]["count"] == 40
    problem = next(p for p in report["problems"] if p["kind"] == "truncated")
    assert "40 frames for the episode's 60 rows" in problem["detail"]
    assert problem["lost_messages"] == 20
    assert content_hash(small) == before


def test_missing_video_is_a_problem_of_that_camera(small: Path, tmp_path: Path) -> None:
    shutil.rmtree(small / "videos" / "observation.images.wrist")
    out = tmp_path / "out"
    run = run_cli("audit", small, "-o", out, "--no-progress")
    assert run.code == ExitCode.DEGRADED, run.stderr
    kinds = {p["kind"] for p in _report(out, "small/ep0")["problems"]}
    assert "no_evidence" in kinds


def test_mismatched_feature_shape(small: Path, tmp_path: Path) -> None:
    info_path = small / "meta" / "info.json"
    info = json.loads(info_path.read_text())
    info["features"]["observation.state"]["shape"] = [5]
    info_path.write_text(json.dumps(info))
    run = run_cli("audit", small, "-o", tmp_path / "out", "--no-progress")
    assert run.code == ExitCode.ERROR
    line = _one_line_error(run)
    assert "small/ep0" in line and "observation.state" in line and "[5]" in line


def test_hdf5_demo_without_actions(tmp_path: Path) -> None:
    path = tmp_path / "demos.hdf5"
    assert run_cli("convert", SAMPLES / "scripted_reach.mcap", "-o", path, "--to", "hdf5").code == 0
    with h5py.File(path, "a") as handle:
        del handle["data/demo_0/actions"]
    before = content_hash(path)
    run = run_cli("audit", path, "-o", tmp_path / "out", "--no-progress")
    assert run.code == ExitCode.ERROR
    line = _one_line_error(run)
    assert "demos.hdf5/demo_0" in line and "no executed-action feature" in line
    assert content_hash(path) == before


def test_bad_roles_sidecar_is_a_usage_error(small: Path, tmp_path: Path) -> None:
    (small / "roles.yaml").write_text(
        "cameras: {agentview: observation.images.agentview}\nbogus: 1\n"
    )
    run = run_cli("info", small)
    assert run.code == ExitCode.USAGE
    assert "unknown key(s) ['bogus']" in _one_line_error(run)


def test_convert_refuses_an_existing_output(small: Path) -> None:
    run = run_cli("convert", SAMPLES / "scripted_reach.mcap", "-o", small)
    assert run.code == ExitCode.USAGE
    assert "exists" in _one_line_error(run)


def test_a_broken_dataset_in_a_folder_does_not_stop_the_others(small: Path, tmp_path: Path) -> None:
    fleet = tmp_path / "fleet"
    fleet.mkdir()
    shutil.move(small, fleet / "good")
    shutil.copytree(fleet / "good", fleet / "broken")
    (fleet / "broken" / "meta" / "info.json").write_text("{not json")
    out = tmp_path / "out"
    run = run_cli("audit", fleet, "-o", out, "--no-progress")
    assert run.code == ExitCode.ERROR
    assert "good/ep0  clean" in run.stdout
    assert "broken: meta/info.json is not UTF-8 JSON" in _one_line_error(run)
    assert (out / "good" / "ep0" / "report.json").is_file()


def test_convert_is_deterministic(tmp_path: Path) -> None:
    for to, name in (("lerobot", "a"), ("lerobot", "b"), ("hdf5", "a.hdf5"), ("hdf5", "b.hdf5")):
        args = ("convert", SAMPLES / "scripted_reach.mcap", "-o", tmp_path / name, "--to", to)
        assert run_cli(*args).code == 0
    assert content_hash(tmp_path / "a") == content_hash(tmp_path / "b")
    assert content_hash(tmp_path / "a.hdf5") == content_hash(tmp_path / "b.hdf5")
