"""The kinematic reference (monitor/reference.py): c_t and Gamma_t against synthetic ground truth.

Everything is checked against geometry computed here by hand (pinhole K, camera poses) or
against what the scripted sample generator says it drew (``ScriptedTruth``); thresholds are read
from the config objects, never restated.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from numpy.typing import ArrayLike, NDArray

from actfovea_replay.assets import robot_urdf_path
from actfovea_replay.config import ActFoveaConfig
from actfovea_replay.ingest.load import EpisodeSource
from actfovea_replay.kinematics import make_kinematics
from actfovea_replay.model.episode import ChunkInForce, Step
from actfovea_replay.model.messages import (
    ActionChunkMessage,
    ActionMessage,
    JointStateMessage,
    PoseMessage,
    Stamps,
    frozen_array,
)
from actfovea_replay.model.policy import ActionSpace, PolicyMetadata
from actfovea_replay.monitor.context import CameraModel, MonitorContext, build_context
from actfovea_replay.monitor.core import Monitor
from actfovea_replay.monitor.reference import (
    KinematicReference,
    ReferenceSource,
    ReferenceState,
    _largest_visible_motion,
    project_points,
)
from actfovea_replay.monitor.silhouette import (
    Capsule,
    capsule_endpoints_world,
    capsule_table,
    table_endpoints_world,
)
from actfovea_replay.samples import ScriptedTruth, write_scripted_log
from actfovea_replay.settings.monitor import ReferenceConfig

F64 = NDArray[np.float64]
CONFIG = ActFoveaConfig()
REFERENCE = ReferenceConfig()
T0 = 1_760_000_000_000_000_000
PERIOD = 50_000_000

# A hand-made pinhole camera: fx = 100, fy = 120, principal point (64, 48), 128 x 96 px.
K = np.array([[100.0, 0.0, 64.0], [0.0, 120.0, 48.0], [0.0, 0.0, 1.0]])
# Rotation of 90 degrees about world z: the optical x axis is world +y, optical y is world -x.
ROT_Z90 = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])


def _pose(rotation: F64, translation: Sequence[float]) -> F64:
    pose = np.eye(4)
    pose[:3, :3] = rotation
    pose[:3, 3] = translation
    return pose


def _camera(
    *,
    distortion: Sequence[float] = (),
    world_from_optical: F64 | None = None,
    parent_frame: str = "world",
    on_robot_link: bool = False,
    view: str = "cam",
) -> CameraModel:
    return CameraModel(
        view=view,
        width=128,
        height=96,
        k=frozen_array(K),
        distortion=frozen_array(np.asarray(distortion, dtype=np.float64)),
        parent_frame=parent_frame,
        on_robot_link=on_robot_link,
        parent_from_optical=frozen_array(
            np.eye(4) if world_from_optical is None else world_from_optical
        ),
    )


def _pinhole(k: F64, world_from_optical: F64, points: F64) -> F64:
    """Reference projection: K @ p / z of the points in the optical frame."""
    optical_from_world = np.linalg.inv(world_from_optical)
    camera = points @ optical_from_world[:3, :3].T + optical_from_world[:3, 3]
    homogeneous = camera @ k.T
    return np.asarray(homogeneous[:, :2] / homogeneous[:, 2:3], dtype=np.float64)


# -- project_points --------------------------------------------------------------------------


def test_a_point_on_the_optical_axis_lands_on_the_principal_point() -> None:
    pixels = project_points(_camera(), np.eye(4), np.array([[0.0, 0.0, 2.5]]))
    np.testing.assert_allclose(pixels, [[64.0, 48.0]], atol=1e-9)


def test_hand_computed_projection_with_identity_pose() -> None:
    # (x, y, z) = (0.1, -0.2, 2.0): u = 64 + 100 * 0.05 = 69, v = 48 + 120 * -0.1 = 36.
    pixels = project_points(_camera(), np.eye(4), np.array([[0.1, -0.2, 2.0]]))
    np.testing.assert_allclose(pixels, [[69.0, 36.0]], atol=1e-9)


def test_hand_computed_projection_with_a_rotated_translated_camera() -> None:
    pose = _pose(ROT_Z90, (1.0, 2.0, 3.0))
    # The optical-frame point (0.1, -0.2, 2.0) expressed in the world by hand:
    # R @ p = (0.2, 0.1, 2.0), plus the camera position.
    world = np.array([[1.0 + 0.2, 2.0 + 0.1, 3.0 + 2.0]])
    pixels = project_points(_camera(world_from_optical=pose), pose, world)
    np.testing.assert_allclose(pixels, [[69.0, 36.0]], atol=1e-9)


def test_points_behind_or_on_the_camera_plane_are_nan() -> None:
    points = np.array([[0.1, 0.1, -1.0], [0.0, 0.0, 0.0], [0.2, 0.0, 1.0]])
    pixels = project_points(_camera(), np.eye(4), points)
    assert np.isnan(pixels[0]).all() and np.isnan(pixels[1]).all()
    np.testing.assert_allclose(pixels[2], [64.0 + 100 * 0.2, 48.0], atol=1e-9)
    behind = project_points(_camera(), np.eye(4), np.array([[0.0, 0.0, -3.0]]))
    assert behind.shape == (1, 2) and np.isnan(behind).all()


def test_radial_distortion_matches_the_brown_conrady_formula() -> None:
    k1 = 0.1
    camera = _camera(distortion=(k1, 0.0, 0.0, 0.0, 0.0))
    x, y, z = 0.3, -0.2, 1.0
    r2 = (x / z) ** 2 + (y / z) ** 2
    expected = [64.0 + 100 * (x / z) * (1 + k1 * r2), 48.0 + 120 * (y / z) * (1 + k1 * r2)]
    pixels = project_points(camera, np.eye(4), np.array([[x, y, z], [0.0, 0.0, 2.0]]))
    np.testing.assert_allclose(pixels[0], expected, atol=1e-6)
    np.testing.assert_allclose(pixels[1], [64.0, 48.0], atol=1e-6)  # no distortion on the axis


_coordinate = st.floats(-1.0, 1.0, allow_nan=False)


@given(
    angles=st.tuples(*(st.floats(-math.pi, math.pi) for _ in range(3))),
    position=st.tuples(_coordinate, _coordinate, _coordinate),
    local=st.lists(
        st.tuples(st.floats(-0.5, 0.5), st.floats(-0.5, 0.5), st.floats(0.05, 5.0)),
        min_size=1,
        max_size=8,
    ),
    zeros=st.sampled_from([(), (0.0,) * 5]),
)
def test_zero_distortion_projection_is_k_p_over_z(
    angles: tuple[float, float, float],
    position: tuple[float, float, float],
    local: list[tuple[float, float, float]],
    zeros: tuple[float, ...],
) -> None:
    a, b, c = angles
    rx = np.array([[1, 0, 0], [0, math.cos(a), -math.sin(a)], [0, math.sin(a), math.cos(a)]])
    ry = np.array([[math.cos(b), 0, math.sin(b)], [0, 1, 0], [-math.sin(b), 0, math.cos(b)]])
    rz = np.array([[math.cos(c), -math.sin(c), 0], [math.sin(c), math.cos(c), 0], [0, 0, 1]])
    pose = _pose(rz @ ry @ rx, position)
    optical = np.asarray(local, dtype=np.float64)
    world = optical @ pose[:3, :3].T + pose[:3, 3]
    pixels = project_points(_camera(distortion=zeros), pose, world)
    expected = (optical @ K.T)[:, :2] / optical[:, 2:3]
    np.testing.assert_allclose(pixels, expected, rtol=1e-9, atol=1e-7)


# -- KinematicReference on hand-made steps (no URDF: tcp from /ee_pose) ---------------------

# A fixed camera 1 m above the base origin looking straight down (optical z = world -z).
DOWN = np.array([[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]])
CAMERA_POSE = _pose(DOWN, (0.4, 0.0, 1.0))


def _context(policy: PolicyMetadata) -> MonitorContext:
    return MonitorContext(
        views=("cam",),
        cameras={"cam": _camera(world_from_optical=CAMERA_POSE)},
        kinematics=None,
        tcp_link=None,
        world_from_base=frozen_array(np.eye(4)),
        policy=policy,
        control_period_ns=PERIOD,
    )


def _policy(scale: float | None) -> PolicyMetadata:
    return PolicyMetadata(
        control_hz=20.0, action_space=ActionSpace.EE_DELTA, position_scale_m=scale, gripper_index=6
    )


def _step(
    index: int,
    action: ArrayLike,
    tcp: ArrayLike | None,
    chunk: ChunkInForce | None = None,
    joint_state: JointStateMessage | None = None,
) -> Step:
    t_ns = T0 + index * PERIOD
    pose = None
    if tcp is not None:
        pose = PoseMessage(
            stamps=Stamps(log_ns=t_ns - 1, header_ns=t_ns - 1),
            frame_id="base",
            position=frozen_array(tcp),
            orientation_xyzw=frozen_array([1.0, 0.0, 0.0, 0.0]),
        )
    return Step(
        index=index,
        t_ns=t_ns,
        action=ActionMessage(stamps=Stamps(log_ns=t_ns), action=frozen_array(action)),
        chunk=chunk,
        joint_state=joint_state,
        ee_pose=pose,
        images={"cam": None},
    )


def _contact(state: ReferenceState) -> F64:
    return state.views["cam"].contact_px


def test_ee_pose_contact_is_the_pinhole_projection_of_the_tcp() -> None:
    reference = KinematicReference(_context(_policy(0.05)), REFERENCE)
    tcp = np.array([0.45, 0.05, 0.2])
    state = reference.update(_step(0, [0.0] * 7, tcp))
    view = state.views["cam"]
    assert view.source is ReferenceSource.EE_POSE
    np.testing.assert_allclose(view.contact_px, _pinhole(K, CAMERA_POSE, tcp[None])[0], atol=1e-9)
    # By hand: optical (0.05, -0.05, 0.8) -> (64 + 100 * 0.0625, 48 - 120 * 0.0625).
    np.testing.assert_allclose(view.contact_px, [70.25, 40.5], atol=1e-9)
    assert view.in_view
    assert view.depth_m == pytest.approx(0.8)
    np.testing.assert_array_equal(view.corridor_px[0], view.contact_px)


def test_corridor_integrates_the_chunk_in_force_from_c_t() -> None:
    gain = 0.04
    actions = np.zeros((8, 7))
    actions[:, 0] = np.linspace(0.2, 0.5, 8)
    actions[:, 1] = -0.3
    chunk = ChunkInForce(
        query_step=0,
        message=ActionChunkMessage(stamps=Stamps(log_ns=T0 - 2), actions=frozen_array(actions)),
    )
    reference = KinematicReference(_context(_policy(gain)), REFERENCE)
    tcp = np.array([0.4, 0.0, 0.3])
    reference.update(_step(0, actions[0], tcp, chunk))
    tcp_next = tcp + gain * actions[0, :3]
    view = reference.update(_step(1, actions[1], tcp_next, chunk)).views["cam"]
    remaining = actions[1 : 1 + REFERENCE.corridor_steps, :3]
    path = np.vstack([tcp_next, tcp_next + np.cumsum(remaining * gain, axis=0)])
    expected = _pinhole(K, CAMERA_POSE, path)
    np.testing.assert_array_equal(view.corridor_px[0], view.contact_px)
    np.testing.assert_allclose(view.corridor_px, expected, atol=1e-9)
    np.testing.assert_allclose(
        view.predicted_shift_px, expected[0] - _pinhole(K, CAMERA_POSE, tcp[None])[0]
    )


def test_missing_tcp_falls_back_to_constant_velocity_extrapolation() -> None:
    reference = KinematicReference(_context(_policy(0.05)), REFERENCE)
    start = np.array([0.35, -0.05, 0.25])
    velocity = np.array([0.01, 0.004, -0.002])
    for index in range(4):
        reference.update(_step(index, [0.2, 0.08, -0.04, 0, 0, 0, -1], start + index * velocity))
    for index in (4, 5):
        state = reference.update(_step(index, [0.2, 0.08, -0.04, 0, 0, 0, -1], None))
        view = state.views["cam"]
        assert view.source is ReferenceSource.EXTRAPOLATED
        truth = start + index * velocity
        np.testing.assert_allclose(
            view.contact_px, _pinhole(K, CAMERA_POSE, truth[None])[0], atol=1e-6
        )


def test_a_tcp_behind_the_camera_is_not_in_view() -> None:
    reference = KinematicReference(_context(_policy(0.05)), REFERENCE)
    view = reference.update(_step(0, [0.0] * 7, [0.4, 0.0, 1.5])).views["cam"]  # above the camera
    assert np.isnan(view.contact_px).all()
    assert not view.in_view


@pytest.mark.parametrize("gain", [0.012, 0.05, 0.11])
def test_gain_is_estimated_when_the_policy_lacks_position_scale_m(gain: float) -> None:
    """The tcp moves gain x the previous action: the regression recovers the gain within 10%."""
    reference = KinematicReference(_context(_policy(None)), REFERENCE)
    rng = np.random.default_rng(7)
    tcp = np.array([0.4, 0.0, 0.3])
    state: ReferenceState | None = None
    # Actions well above gain_min_action, so every step carries gain information.
    floor = 2 * REFERENCE.gain_min_action
    steps = REFERENCE.gain_samples + 5
    for index in range(steps):
        action = np.zeros(7)
        action[:3] = rng.uniform(floor, 1.0, 3) * rng.choice([-1.0, 1.0], 3)
        state = reference.update(_step(index, action, tcp))
        tcp = tcp + gain * action[:3] + rng.normal(0.0, 0.02 * gain, 3)
    assert state is not None
    assert state.gain_estimated
    assert state.gain_m is not None
    assert state.gain_m == pytest.approx(gain, rel=0.1)
    assert state.executed_motion_m is not None


def test_a_known_gain_is_used_as_is() -> None:
    reference = KinematicReference(_context(_policy(0.05)), REFERENCE)
    state = reference.update(_step(0, [0.5, 0, 0, 0, 0, 0, -1], [0.4, 0.0, 0.3]))
    state = reference.update(_step(1, [0.5, 0, 0, 0, 0, 0, -1], [0.41, 0.0, 0.3]))
    assert state.gain_m == 0.05 and not state.gain_estimated
    assert state.executed_motion_m is not None
    np.testing.assert_allclose(state.executed_motion_m, [0.025, 0.0, 0.0])
    assert state.tcp_motion_m is not None
    np.testing.assert_allclose(state.tcp_motion_m, [0.01, 0.0, 0.0], atol=1e-12)


# -- KinematicReference with URDF kinematics on the scripted sample --------------------------


@pytest.fixture(scope="module")
def scripted(
    tmp_path_factory: pytest.TempPathFactory,
) -> tuple[ScriptedTruth, list[Step], EpisodeSource]:
    path = tmp_path_factory.mktemp("scripted") / "reach.mcap"
    truth = write_scripted_log(path)
    source = EpisodeSource(path)
    steps = list(source.steps(keep_images=False))
    source.close()
    return truth, steps, source


def _run(context: MonitorContext, steps: list[Step]) -> list[ReferenceState]:
    reference = KinematicReference(context, CONFIG.reference)
    return [reference.update(step) for step in steps]


def test_scripted_contact_center_lands_on_the_true_tcp_pixel(
    scripted: tuple[ScriptedTruth, list[Step], EpisodeSource],
) -> None:
    truth, steps, source = scripted
    context = build_context(
        views=source.views, calibration=source.calibration, policy=source.policy, config=CONFIG
    )
    assert context.kinematics is not None and context.tcp_link == truth.policy.ee_link
    states = _run(context, steps)
    assert len(states) == truth.steps
    for step, state in zip(steps, states, strict=True):
        view = state.views["agentview"]
        assert view.source is ReferenceSource.FORWARD_KINEMATICS
        error = float(np.linalg.norm(view.contact_px - truth.agentview_tcp_px[step.index]))
        assert error < 1.0, f"step {step.index}: c_t is {error:.3f} px off the truth"
        for name in truth.views:
            corridor = state.views[name].corridor_px
            assert corridor.shape[0] >= 1
            np.testing.assert_array_equal(corridor[0], state.views[name].contact_px)


def test_scripted_wrist_contact_follows_the_hand(
    scripted: tuple[ScriptedTruth, list[Step], EpisodeSource],
) -> None:
    """The wrist camera moves with panda_hand: c_t is the tcp seen from hand @ hand_from_wrist."""
    truth, steps, source = scripted
    context = build_context(
        views=source.views, calibration=source.calibration, policy=source.policy, config=CONFIG
    )
    kinematics = make_kinematics(robot_urdf_path("panda").read_text(), source="panda.urdf")
    names = list(truth.joint_names)
    q = np.zeros((truth.steps, len(kinematics.joint_names)))
    for column, joint in enumerate(kinematics.joint_names):
        if joint in names:
            q[:, column] = truth.joint_positions[: truth.steps, names.index(joint)]
    hands = kinematics.link_poses(q, "panda_hand")
    states = _run(context, steps)
    world_from_base = np.asarray(truth.world_from_base)
    for step, state in zip(steps, states, strict=True):
        camera = world_from_base @ hands[step.index] @ np.asarray(truth.hand_from_wrist)
        tcp_world = (
            world_from_base[:3, :3] @ truth.tcp_positions[step.index] + world_from_base[:3, 3]
        )
        expected = _pinhole(np.asarray(truth.camera_k), camera, tcp_world[None])[0]
        view = state.views["wrist"]
        assert np.linalg.norm(view.contact_px - expected) < 1.0, step.index
    # The wrist camera moves with the arm: it expects image motion while the robot moves.
    moving = [s.views["wrist"].expected_motion_px for s in states[5:-5] if s.robot_moving]
    assert moving and min(moving) > 0.0


def test_scripted_gain_is_recovered_without_position_scale_m(
    scripted: tuple[ScriptedTruth, list[Step], EpisodeSource],
) -> None:
    truth, steps, source = scripted
    known = truth.policy.position_scale_m
    assert known is not None
    policy = dataclasses.replace(source.policy, position_scale_m=None)
    context = build_context(
        views=source.views, calibration=source.calibration, policy=policy, config=CONFIG
    )
    final = _run(context, steps)[-1]
    assert final.gain_estimated
    assert final.gain_m is not None
    assert final.gain_m == pytest.approx(known, rel=0.1)
    with_gain = _run(
        build_context(
            views=source.views, calibration=source.calibration, policy=source.policy, config=CONFIG
        ),
        steps,
    )[-1]
    assert with_gain.gain_m == known and not with_gain.gain_estimated


def test_hand_built_context_with_urdf_kinematics_matches_the_log_context(
    scripted: tuple[ScriptedTruth, list[Step], EpisodeSource],
) -> None:
    """A MonitorContext built by hand from the truth's K and poses gives the same c_t."""
    truth, steps, source = scripted
    kinematics = make_kinematics(robot_urdf_path("panda").read_text(), source="panda.urdf")
    k = frozen_array(truth.camera_k)
    size = truth.image_size
    cameras: dict[str, CameraModel | None] = {
        "agentview": CameraModel(
            view="agentview",
            width=size,
            height=size,
            k=k,
            distortion=frozen_array(np.zeros(5)),
            parent_frame="world",
            on_robot_link=False,
            parent_from_optical=frozen_array(truth.world_from_agentview),
        ),
        "wrist": CameraModel(
            view="wrist",
            width=size,
            height=size,
            k=k,
            distortion=frozen_array(np.zeros(0)),
            parent_frame="panda_hand",
            on_robot_link=True,
            parent_from_optical=frozen_array(truth.hand_from_wrist),
        ),
    }
    context = MonitorContext(
        views=truth.views,
        cameras=cameras,
        kinematics=kinematics,
        tcp_link=truth.policy.ee_link,
        world_from_base=frozen_array(truth.world_from_base),
        policy=truth.policy,
        control_period_ns=truth.control_period_ns,
    )
    logged = build_context(
        views=source.views, calibration=source.calibration, policy=source.policy, config=CONFIG
    )
    for by_hand, from_log in zip(_run(context, steps), _run(logged, steps), strict=True):
        for view in truth.views:
            np.testing.assert_allclose(
                by_hand.views[view].contact_px, from_log.views[view].contact_px, atol=1e-6
            )

    unknown = build_context(
        views=source.views,
        calibration=source.calibration,
        policy=dataclasses.replace(source.policy, position_scale_m=None),
        config=CONFIG,
    )
    checked = 0
    for truth, guess in zip(_run(logged, steps), _run(unknown, steps), strict=True):
        if guess.gain_m is not None:
            break
        checked += 1
        for view in ("agentview", "wrist"):
            true_path = truth.views[view].corridor_px - truth.views[view].contact_px
            guessed = guess.views[view].corridor_px - guess.views[view].contact_px
            extent = float(np.max(np.linalg.norm(true_path, axis=1)))
            assert float(np.max(np.linalg.norm(guessed, axis=1))) <= 2 * extent + 2.0, view
    assert checked >= 2


def test_the_monitor_notes_an_estimated_gain(
    scripted: tuple[ScriptedTruth, list[Step], EpisodeSource],
) -> None:
    truth, steps, source = scripted
    policy = dataclasses.replace(source.policy, position_scale_m=None)
    context = build_context(
        views=source.views, calibration=source.calibration, policy=policy, config=CONFIG
    )
    monitor = Monitor(context, CONFIG)
    for step in steps:  # payload-free steps: only the kinematic side runs
        monitor.step(step)
    notes = [note for note in monitor.notes() if note.code == "gain_estimated"]
    assert len(notes) == 1
    assert notes[0].values["position_scale_m"] == pytest.approx(
        truth.policy.position_scale_m, rel=0.1
    )
    known = Monitor(
        build_context(
            views=source.views, calibration=source.calibration, policy=source.policy, config=CONFIG
        ),
        CONFIG,
    )
    for step in steps:
        known.step(step)
    assert not [note for note in known.notes() if note.code == "gain_estimated"]


# -- fast paths equal the straightforward computations they replace ------------------------


def test_stacked_capsule_transforms_equal_one_capsule_at_a_time() -> None:
    rng = np.random.default_rng(2)
    links = [f"link{i}" for i in range(6)]
    poses = {}
    for link in links:
        pose = np.eye(4)
        pose[:3, :3] = np.linalg.qr(rng.normal(size=(3, 3)))[0]
        pose[:3, 3] = rng.normal(size=3)
        poses[link] = pose
    capsules = tuple(
        Capsule(
            link=str(rng.choice([*links, "unposed"])),
            a=rng.normal(size=3),
            b=rng.normal(size=3),
            radius=float(rng.random()),
        )
        for _ in range(25)
    )
    starts, ends, radii = capsule_endpoints_world(capsules, poses)
    posed = [c for c in capsules if c.link in poses]
    np.testing.assert_array_equal(
        starts, [poses[c.link][:3, :3] @ c.a + poses[c.link][:3, 3] for c in posed]
    )
    np.testing.assert_array_equal(
        ends, [poses[c.link][:3, :3] @ c.b + poses[c.link][:3, 3] for c in posed]
    )
    np.testing.assert_array_equal(radii, [c.radius for c in posed])
    empty = capsule_endpoints_world(capsules, {})
    assert [part.shape for part in empty] == [(0, 3), (0, 3), (0,)]
    # The precomputed table over the stacked link poses gives the same numbers.
    world = np.matmul(np.eye(4), np.stack([poses[link] for link in links]))
    table = capsule_table(capsules, tuple(links))
    for got, want in zip(
        table_endpoints_world(table, world),
        capsule_endpoints_world(capsules, {link: world[i] for i, link in enumerate(links)}),
        strict=True,
    ):
        np.testing.assert_array_equal(got, want)
    no_links = table_endpoints_world(capsule_table(capsules, ()), np.zeros((0, 4, 4)))
    assert [part.shape for part in no_links] == [(0, 3), (0, 3), (0,)]


@pytest.mark.parametrize("distortion", [np.zeros(5), np.array([0.1, -0.05, 0.001, 0.002, 0.0])])
def test_projection_with_a_given_inverse_pose_is_the_same(distortion: F64) -> None:
    rng = np.random.default_rng(4)
    pose = _pose(ROT_Z90, [0.1, -0.2, -1.5])
    camera = _camera(world_from_optical=pose, distortion=distortion)
    points = rng.normal(size=(12, 3))
    points[3] = [0.0, 0.0, -5.0]  # behind the camera
    inverse = np.linalg.inv(pose)
    expected = project_points(camera, pose, points)
    np.testing.assert_array_equal(
        project_points(camera, pose, points, optical_from_world=inverse), expected
    )
    front = points[np.isfinite(expected).all(axis=1)]
    # All points in front: the direct pinhole path gives what selecting them all gives.
    in_camera = front @ inverse[:3, :3].T + inverse[:3, 3]
    selected = np.full((front.shape[0], 2), np.nan)
    if not distortion.any():
        homogeneous = in_camera[in_camera[:, 2] > 1e-3] @ K.T
        selected[:] = homogeneous[:, :2] / homogeneous[:, 2:3]
        np.testing.assert_array_equal(project_points(camera, pose, front), selected)


@pytest.mark.parametrize("seed", range(4))
def test_largest_visible_motion_is_the_norm_of_the_visible_rows(seed: int) -> None:
    rng = np.random.default_rng(seed)
    for _ in range(200):
        count = int(rng.integers(0, 15))
        now = rng.uniform(-20.0, 150.0, (count, 2))
        before = now + rng.normal(0.0, 3.0, (count, 2))
        if count:
            now[rng.integers(0, count)] = np.nan
            before[rng.integers(0, count)] = np.inf
        visible = (
            np.isfinite(now).all(axis=1)
            & np.isfinite(before).all(axis=1)
            & (now[:, 0] >= 0)
            & (now[:, 0] < 128)
            & (now[:, 1] >= 0)
            & (now[:, 1] < 96)
        )
        expected = (
            float(np.max(np.linalg.norm(now[visible] - before[visible], axis=1)))
            if visible.any()
            else None
        )
        assert _largest_visible_motion(now, before, 128, 96) == expected
