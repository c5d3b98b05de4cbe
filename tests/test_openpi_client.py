"""The openpi policy-server client (policy/openpi.py): wire format, LIBERO element, local server."""

from __future__ import annotations

import json
import socket
from pathlib import Path

import numpy as np
import pytest
from cli_helpers import run_cli
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp
from openpi_server import METADATA, running_server

from actfovea_replay.errors import ExitCode
from actfovea_replay.model.observation import Observation
from actfovea_replay.policy.openpi import (
    OpenPiClient,
    PolicyServerError,
    libero_element,
    libero_state,
    packb,
    parse_openpi_address,
    resize_with_pad,
    unpackb,
)
from actfovea_replay.settings.safeguard import OpenPiConfig

GOLDEN = Path(__file__).parent / "golden" / "openpi_frame.hex"
SAMPLES = Path(__file__).parent.parent / "sample_logs"


def golden_element() -> dict[str, object]:
    """The frame whose bytes docs/openpi.md shows."""
    return {
        "observation/state": np.array([0.5, -1.0], dtype=np.float32),
        "prompt": "pick",
    }


def test_a_frame_packs_to_the_documented_golden_bytes() -> None:
    expected = bytes.fromhex("".join(GOLDEN.read_text().split()))
    assert packb(golden_element()) == expected
    back = unpackb(expected)
    assert back["prompt"] == "pick"
    assert back["observation/state"].dtype == np.float32
    assert back["observation/state"].tolist() == [0.5, -1.0]


@given(
    array=hnp.arrays(
        dtype=st.sampled_from([np.uint8, np.int32, np.int64, np.float32, np.float64, np.bool_]),
        shape=hnp.array_shapes(min_dims=0, max_dims=4, max_side=5),
    )
)
def test_arrays_round_trip_with_dtype_and_shape(array: np.ndarray) -> None:
    back = unpackb(packb({"a": array, "n": np.float32(1.5)}))
    assert back["a"].dtype == array.dtype and back["a"].shape == array.shape
    assert np.array_equal(back["a"], array, equal_nan=True)
    assert back["n"] == np.float32(1.5) and isinstance(back["n"], np.float32)


def test_resize_with_pad_keeps_the_aspect_ratio_on_black() -> None:
    image = np.full((100, 200, 3), 200, np.uint8)
    out = resize_with_pad(image, 224)
    assert out.shape == (224, 224, 3) and out.dtype == np.uint8
    assert out[0].max() == 0 and out[-1].max() == 0  # padded rows above and below
    assert out[112, 112].tolist() == [200, 200, 200]
    square = np.arange(224 * 224 * 3, dtype=np.uint32).reshape(224, 224, 3).astype(np.uint8)
    assert np.array_equal(resize_with_pad(square, 224), square)  # already the size: unchanged


def _observation() -> Observation:
    pose = np.eye(4)
    pose[:3, 3] = [0.4, 0.0, 0.3]
    pose[:3, :3] = [[1, 0, 0], [0, -1, 0], [0, 0, -1]]  # pointing down: 180 deg about x
    rgb = np.zeros((128, 128, 3), np.uint8)
    return Observation(
        step=0,
        t_ns=0,
        images={"agentview": rgb, "wrist": rgb},
        image_stamps_ns={"agentview": 0, "wrist": 0},
        joint_names=("j1", "panda_finger_joint1", "panda_finger_joint2"),
        joint_positions=np.array([0.1, 0.04, 0.04]),
        gripper_opening_m=0.08,
        tcp_pose_base=pose,
        instruction="pick the red cube",
    )


def test_the_element_is_the_libero_examples() -> None:
    element = libero_element(_observation(), OpenPiConfig())
    assert set(element) == {
        "observation/image",
        "observation/wrist_image",
        "observation/state",
        "prompt",
    }
    for key in ("observation/image", "observation/wrist_image"):
        assert element[key].shape == (224, 224, 3) and element[key].dtype == np.uint8
    state = libero_state(_observation())
    assert state.shape == (8,)
    assert state[:3].tolist() == [0.4, 0.0, 0.3]
    assert np.allclose(np.abs(state[3:6]), [np.pi, 0.0, 0.0])
    assert state[6:].tolist() == [0.04, 0.04]
    assert element["prompt"] == "pick the red cube"


def test_the_client_handshakes_and_gets_actions_from_a_local_server() -> None:
    with running_server() as (port, received):
        client = OpenPiClient("127.0.0.1", port)
        assert client.metadata == METADATA
        chunk = client.infer(_observation())
        client.close()
    assert chunk.shape == (10, 7) and chunk.dtype == np.float64
    assert len(received) == 1
    sent = received[0]
    assert sent["observation/image"].shape == (224, 224, 3)
    assert sent["observation/state"].dtype == np.float64
    assert client.horizon == 10


def test_a_server_error_is_reported_in_one_line() -> None:
    def failing(element: dict[str, object]) -> dict[str, object]:
        raise KeyError("observation/wrist_image is the wrong size")

    with running_server(failing) as (port, _):
        client = OpenPiClient("127.0.0.1", port)
        with pytest.raises(PolicyServerError, match="wrong size"):
            client.infer(_observation())


def test_an_unreachable_server_is_a_clear_error() -> None:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    with pytest.raises(PolicyServerError, match="cannot reach"):
        OpenPiClient("127.0.0.1", port, OpenPiConfig(open_timeout_s=2.0))


def test_addresses_parse() -> None:
    assert parse_openpi_address("openpi://gpu-box:8000") == ("gpu-box", 8000)
    assert parse_openpi_address("openpi://localhost") == ("localhost", 8000)
    with pytest.raises(ValueError, match="openpi://HOST:PORT"):
        parse_openpi_address("openpi://host:port")


def test_replay_against_a_local_server(tmp_path: Path) -> None:
    with running_server() as (port, received):
        run = run_cli(
            "replay",
            str(SAMPLES / "sim_clean.mcap"),
            "-o",
            str(tmp_path),
            "--policy",
            f"openpi://127.0.0.1:{port}",
        )
    assert run.code == ExitCode.OK, run.stderr
    document = json.loads((tmp_path / "sim_clean" / "replay.json").read_text())
    assert document["policy"] == f"openpi://127.0.0.1:{port}"
    assert document["summary"]["queries"] == len(received) > 0
