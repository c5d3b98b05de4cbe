"""The pure episode model: step building, images, calibration, policy metadata."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from strategies import message_streams, raw_images

from actfovea_replay.model import (
    ActionMessage,
    EpisodeBuilder,
    ImageEncoding,
    ImageMessage,
    PolicyMetadata,
    Role,
    RoleKey,
    Stamps,
    StaticTransformTree,
    TransformMessage,
)
from actfovea_replay.model.calibration import (
    quaternion_xyzw_to_matrix,
    resolve_camera_extrinsics,
    transform_matrix,
)
from actfovea_replay.model.messages import ImageDecodeError, frozen_array
from actfovea_replay.model.policy import ActionSpace, PolicyMetadataError


def _brute_force_steps(stream):
    """The definition, computed the slow way: per action, the latest earlier message per role."""
    steps = []
    for position, (key, message) in enumerate(stream):
        if key.role is not Role.ACTION:
            continue
        before = stream[:position]

        def latest(wanted, before=before):
            found = [m for k, m in before if k == wanted]
            return found[-1] if found else None

        chunks = [(i, m) for i, (k, m) in enumerate(before) if k.role is Role.ACTION_CHUNK]
        query = None
        if chunks:
            chunk_position = chunks[-1][0]
            query = sum(1 for k, _ in stream[:chunk_position] if k.role is Role.ACTION)
        steps.append(
            (
                message,
                latest(RoleKey(Role.JOINT_STATES)),
                latest(RoleKey(Role.CAMERA_IMAGE, "agentview")),
                latest(RoleKey(Role.CAMERA_IMAGE, "wrist")),
                query,
            )
        )
    return steps


@given(message_streams())
def test_builder_matches_the_definition_of_a_step(stream):
    builder = EpisodeBuilder(["agentview", "wrist"])
    steps = [s for key, m in stream if (s := builder.push(key, m)) is not None]
    expected = _brute_force_steps(stream)
    assert len(steps) == len(expected) == builder.step_count
    for index, (step, (action, joints, agent, wrist, query)) in enumerate(
        zip(steps, expected, strict=True)
    ):
        assert step.index == index
        assert step.action is action and step.t_ns == action.stamps.log_ns
        assert step.joint_state is joints
        assert step.images["agentview"] is agent and step.images["wrist"] is wrist
        assert (step.chunk.query_step if step.chunk else None) == query


@given(message_streams())
def test_builder_without_images_keeps_their_stamps(stream):
    full = EpisodeBuilder(["agentview", "wrist"])
    light = EpisodeBuilder(["agentview", "wrist"], keep_images=False)
    for key, message in stream:
        a, b = full.push(key, message), light.push(key, message)
        assert (a is None) == (b is None)
        if a is not None and b is not None:
            for view in ("agentview", "wrist"):
                image_a, image_b = a.images[view], b.images[view]
                assert (image_a is None) == (image_b is None)
                if image_a is not None and image_b is not None:
                    assert image_b.stamps == image_a.stamps and image_b.data == b""


def test_invalid_joint_state_marks_the_step():
    from actfovea_replay.model import JointStateMessage

    builder = EpisodeBuilder([])
    bad = JointStateMessage(
        stamps=Stamps(log_ns=1),
        names=("a",),
        positions=frozen_array([np.nan]),
        invalid_reason="non-finite position for ['a']",
    )
    builder.push(RoleKey(Role.JOINT_STATES), bad)
    step = builder.push(
        RoleKey(Role.ACTION), ActionMessage(stamps=Stamps(log_ns=2), action=frozen_array([0.0]))
    )
    assert step is not None and not step.valid
    assert step.invalid_reasons == ("joint state: non-finite position for ['a']",)


@given(raw_images())
def test_raw_images_decode_to_rgb_with_row_padding(case):
    rgb, encoding, padding = case
    height, width, _ = rgb.shape
    if encoding is ImageEncoding.MONO8:
        pixels = rgb[:, :, :1]
        expected = np.repeat(pixels, 3, axis=2)
    elif encoding is ImageEncoding.BGR8:
        pixels, expected = rgb[:, :, ::-1], rgb
    else:
        pixels, expected = rgb, rgb
    rows = pixels.reshape(height, -1)
    padded = np.concatenate([rows, np.zeros((height, padding), np.uint8)], axis=1)
    message = ImageMessage(
        stamps=Stamps(log_ns=0),
        frame_id="f",
        encoding=encoding,
        data=padded.tobytes(),
        width=width,
        height=height,
        step=padded.shape[1],
    )
    decoded = message.rgb()
    assert decoded.shape == (height, width, 3) and decoded.dtype == np.uint8
    assert np.array_equal(decoded, expected)
    assert not decoded.flags.writeable


def test_png_decodes_losslessly_and_garbage_raises():
    rgb = np.random.default_rng(1).integers(0, 256, (9, 7, 3), dtype=np.uint8)
    ok, png = cv2.imencode(".png", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
    assert ok
    message = ImageMessage(
        stamps=Stamps(log_ns=0), frame_id="f", encoding=ImageEncoding.PNG, data=png.tobytes()
    )
    assert np.array_equal(message.rgb(), rgb)
    broken = ImageMessage(
        stamps=Stamps(log_ns=0), frame_id="f", encoding=ImageEncoding.JPEG, data=b"\xff\xd8nope"
    )
    with pytest.raises(ImageDecodeError, match="cannot decode jpeg image of 6 bytes"):
        broken.rgb()


@pytest.mark.parametrize(
    ("extension", "encoding"), [(".jpg", ImageEncoding.JPEG), (".png", ImageEncoding.PNG)]
)
@pytest.mark.parametrize("seed", range(3))
def test_decoding_straight_to_rgb_gives_the_pixels_of_decoding_to_bgr_and_swapping(
    extension: str, encoding: ImageEncoding, seed: int, monkeypatch: pytest.MonkeyPatch
) -> None:
    rng = np.random.default_rng(seed)
    smooth = cv2.GaussianBlur(rng.integers(0, 256, (48, 64, 3), dtype=np.uint8), (7, 7), 2.0)
    ok, payload = cv2.imencode(extension, smooth)
    assert ok
    message = ImageMessage(
        stamps=Stamps(log_ns=0), frame_id="f", encoding=encoding, data=payload.tobytes()
    )
    swapped = cv2.cvtColor(cv2.imdecode(payload, cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB)
    np.testing.assert_array_equal(message.rgb(), swapped)
    # An OpenCV without the RGB flag (before 4.10) swaps after decoding: the same pixels.
    monkeypatch.delattr(cv2, "IMREAD_COLOR_RGB", raising=False)
    np.testing.assert_array_equal(message.rgb(), swapped)


@given(st.lists(st.floats(-1, 1), min_size=4, max_size=4))
def test_quaternion_matrices_are_rotations(values):
    quaternion = np.array(values)
    if np.linalg.norm(quaternion) < 1e-3:
        return
    rotation = quaternion_xyzw_to_matrix(quaternion)
    assert np.allclose(rotation @ rotation.T, np.eye(3), atol=1e-9)
    assert np.linalg.det(rotation) == pytest.approx(1.0)


def _transform(parent, child, translation, quaternion=(0.0, 0.0, 0.0, 1.0)):
    return TransformMessage(
        stamps=Stamps(log_ns=0),
        parent_frame=parent,
        child_frame=child,
        translation=frozen_array(translation),
        rotation_xyzw=frozen_array(quaternion),
    )


def test_transform_tree_composes_chains_and_classifies_mounts():
    half_turn_z = (0.0, 0.0, 1.0, 0.0)
    tree = StaticTransformTree(
        [
            _transform("world", "base", [1.0, 0.0, 0.0]),
            _transform("world", "cam_link", [0.0, 2.0, 0.0], half_turn_z),
            _transform("cam_link", "front_optical_frame", [1.0, 0.0, 0.0]),
            _transform("hand", "wrist_optical_frame", [0.0, 0.0, 0.1]),
        ]
    )
    world_optical = tree.lookup("world", "front_optical_frame")
    assert world_optical is not None
    assert np.allclose(world_optical[:3, 3], [-1.0, 2.0, 0.0])
    assert tree.lookup("base", "front_optical_frame") is None
    fixed = resolve_camera_extrinsics(
        tree,
        optical_frame="front_optical_frame",
        world_frame="world",
        robot_links=frozenset({"hand"}),
    )
    assert fixed is not None and not fixed.on_robot_link and fixed.parent_frame == "world"
    mounted = resolve_camera_extrinsics(
        tree,
        optical_frame="wrist_optical_frame",
        world_frame="world",
        robot_links=frozenset({"hand"}),
    )
    assert mounted is not None and mounted.on_robot_link and mounted.parent_frame == "hand"
    assert np.allclose(
        mounted.parent_from_optical,
        transform_matrix(np.array([0, 0, 0.1]), np.array([0, 0, 0, 1.0])),
    )
    assert (
        resolve_camera_extrinsics(
            tree, optical_frame="nowhere", world_frame="world", robot_links=frozenset()
        )
        is None
    )


def test_transform_tree_survives_a_cycle():
    tree = StaticTransformTree([_transform("a", "b", [1, 0, 0]), _transform("b", "a", [1, 0, 0])])
    assert len(tree.chain_to_root("a")) == 1


def test_policy_metadata_parses_strings_and_round_trips():
    record = {
        "control_hz": "20",
        "action_space": "ee_delta",
        "position_scale_m": "0.05",
        "rotation_scale_rad": "0.5",
        "gripper_index": "6",
        "ee_link": "tcp",
        "chunk_horizon": "50",
        "replan_steps": "5",
        "instruction": "put the bowl on the plate",
    }
    policy = PolicyMetadata.from_mapping(record, source="test")
    assert policy.control_hz == 20.0 and policy.action_space is ActionSpace.EE_DELTA
    assert policy.gripper_index == 6 and policy.chunk_horizon == 50
    assert PolicyMetadata.from_mapping(policy.to_record(), source="test") == policy


@pytest.mark.parametrize(
    ("record", "message"),
    [
        ({"control_hz": "fast"}, "control_hz='fast' is not a valid float"),
        ({"control_hz": "0"}, "control_hz=0.0 must be positive"),
        ({"action_space": "cartesian"}, "action_space='cartesian' is not one of"),
        ({"gripper_index": "6.5"}, "gripper_index='6.5' is not a valid int"),
        ({"horizon": "5"}, r"unknown policy metadata key\(s\) \['horizon'\]"),
    ],
)
def test_policy_metadata_errors_name_the_key(record, message):
    with pytest.raises(PolicyMetadataError, match=message):
        PolicyMetadata.from_mapping(record, source="test")


def test_short_raw_image_raises_a_decode_error():
    message = ImageMessage(
        stamps=Stamps(log_ns=0),
        frame_id="f",
        encoding=ImageEncoding.RGB8,
        data=b"\x00" * 10,
        width=4,
        height=4,
        step=12,
    )
    with pytest.raises(ImageDecodeError, match="needs 48 bytes, has 10"):
        message.rgb()


@given(st.lists(st.floats(-1, 1), min_size=4, max_size=4))
def test_matrix_to_quaternion_inverts_quaternion_to_matrix(values):
    from actfovea_replay.model.calibration import matrix_to_quaternion_xyzw

    quaternion = np.array(values)
    if np.linalg.norm(quaternion) < 1e-3:
        return
    quaternion = quaternion / np.linalg.norm(quaternion)
    back = matrix_to_quaternion_xyzw(quaternion_xyzw_to_matrix(quaternion))
    assert back[3] >= 0 and np.linalg.norm(back) == pytest.approx(1.0)
    # q and -q are the same rotation: compare as rotations, and as quaternions up to sign.
    assert np.allclose(quaternion_xyzw_to_matrix(back), quaternion_xyzw_to_matrix(quaternion))
    assert min(np.abs(back - quaternion).max(), np.abs(back + quaternion).max()) < 1e-6


def test_image_from_rgb_round_trips():
    rgb = np.random.default_rng(3).integers(0, 256, (6, 5, 3), dtype=np.uint8)
    raw = ImageMessage.from_rgb(rgb, stamps=Stamps(log_ns=1), frame_id="f", jpeg_quality=None)
    assert raw.encoding is ImageEncoding.RGB8 and np.array_equal(raw.rgb(), rgb)
    flat = np.full((16, 16, 3), 120, np.uint8)
    jpeg = ImageMessage.from_rgb(flat, stamps=Stamps(log_ns=1), frame_id="f", jpeg_quality=90)
    assert jpeg.encoding is ImageEncoding.JPEG
    assert np.abs(jpeg.rgb().astype(int) - 120).max() <= 2
