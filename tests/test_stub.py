"""The vision-servo policy stub: segmentation, parsing, chunk properties and closed-loop runs."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from actfovea_replay.errors import UsageError
from actfovea_replay.model.observation import Observation, Policy
from actfovea_replay.policy.stub import (
    APPARENT_AREA_M2,
    COLOR_RANGES,
    MIN_TCP_HEIGHT_M,
    SILHOUETTE_M2,
    AgentviewCamera,
    Blob,
    Phase,
    ServoGains,
    TaskKind,
    VisionServoPolicy,
    WristCamera,
    agentview_offset,
    find_blob,
    parse_instruction,
    plan_motion,
    segment_color,
)

# The simulator's palette (sim.config.COLOR_PALETTE) and its table checker corners.
PALETTE = {
    "red": (0.85, 0.10, 0.10),
    "green": (0.10, 0.65, 0.20),
    "blue": (0.10, 0.25, 0.90),
    "yellow": (0.95, 0.85, 0.10),
    "purple": (0.55, 0.20, 0.75),
    "cyan": (0.10, 0.80, 0.85),
}
TABLE_RGB = ((0.45, 0.35, 0.25), (0.70, 0.60, 0.50))


def rgb8(color: tuple[float, float, float], shade: float = 1.0) -> tuple[int, int, int]:
    r, g, b = (round(255 * c * shade) for c in color)
    return (r, g, b)


def table_image(size: int = 128, t: float = 0.5) -> np.ndarray:
    """A brown checker background like the simulator's table."""
    lo, hi = np.array(TABLE_RGB[0]), np.array(TABLE_RGB[1])
    light = lo + t * (hi - lo)
    dark = light * 0.85
    image = np.empty((size, size, 3), np.uint8)
    cells = (np.arange(size)[:, None] // 16 + np.arange(size)[None, :] // 16) % 2 == 0
    image[cells] = np.round(light * 255).astype(np.uint8)
    image[~cells] = np.round(dark * 255).astype(np.uint8)
    return image


def camera() -> WristCamera:
    """A fixed synthetic wrist camera: looking straight down the tcp z axis from 10 cm above."""
    f = 83.4
    k = np.array([[f, 0.0, 63.5], [0.0, f, 63.5], [0.0, 0.0, 1.0]])
    pose = np.eye(4)
    pose[2, 3] = -0.10
    return WristCamera(intrinsics=k, tcp_from_camera=pose)


def agent_camera() -> AgentviewCamera:
    """A fixed synthetic agentview camera: 1 m above the base origin, looking straight down
    (optical +x = base +x, optical +y = base -y)."""
    f = 83.4
    k = np.array([[f, 0.0, 63.5], [0.0, f, 63.5], [0.0, 0.0, 1.0]])
    pose = np.diag([1.0, -1.0, -1.0, 1.0])
    pose[2, 3] = 1.0
    return AgentviewCamera(intrinsics=k, base_from_camera=pose)


def observation(
    image: np.ndarray,
    *,
    step: int = 0,
    instruction: str | None = None,
    agentview: np.ndarray | None = None,
) -> Observation:
    tcp = np.diag([1.0, -1.0, -1.0, 1.0])
    tcp[:3, 3] = (0.45, 0.0, 0.30)
    return Observation(
        step=step,
        t_ns=step * 50_000_000,
        images={"wrist": image, "agentview": image if agentview is None else agentview},
        image_stamps_ns={"wrist": step * 50_000_000, "agentview": step * 50_000_000},
        joint_names=("j",),
        joint_positions=np.zeros(1),
        gripper_opening_m=0.08,
        tcp_pose_base=tcp,
        instruction=instruction or "pick the red cube and place it on the green plate",
    )


# ----------------------------------------------------------------------------- parsing


@pytest.mark.parametrize(
    ("text", "kind", "obj", "target"),
    [
        ("pick the red cube and place it on the green plate", TaskKind.PICK_PLACE, "red", "green"),
        (
            "Pick the cyan cylinder and put it on the blue plate.",
            TaskKind.PICK_PLACE,
            "cyan",
            "blue",
        ),
        ("pick up the yellow cube", TaskKind.PICK, "yellow", None),
        ("pick the purple cylinder", TaskKind.PICK, "purple", None),
        ("reach the blue cylinder", TaskKind.REACH, "blue", None),
    ],
)
def test_parse_instruction(text: str, kind: TaskKind, obj: str, target: str | None) -> None:
    goal = parse_instruction(text)
    assert goal.kind is kind
    assert goal.object_color == obj
    assert goal.target_color == target


def test_parse_instruction_names_the_nouns() -> None:
    goal = parse_instruction("pick the red cube and place it on the green plate")
    assert (goal.object_noun, goal.target_noun) == ("cube", "plate")


@pytest.mark.parametrize("text", ["open the drawer", "pick the orange cube", ""])
def test_parse_instruction_rejects(text: str) -> None:
    with pytest.raises(UsageError, match="cannot parse instruction"):
        parse_instruction(text)


# ----------------------------------------------------------------------------- segmentation


def test_blank_table_has_no_blob_of_any_colour() -> None:
    for t in (0.0, 0.5, 1.0):
        image = table_image(t=t)
        for color in COLOR_RANGES:
            assert find_blob(segment_color(image, color)) is None, (color, t)


@pytest.mark.parametrize("color", sorted(PALETTE))
def test_each_colour_is_found_where_drawn_and_only_there(color: str) -> None:
    image = table_image()
    cv2.rectangle(image, (30, 40), (45, 55), rgb8(PALETTE[color]), thickness=-1)  # 16 x 16 px
    blob = find_blob(segment_color(image, color))
    assert blob is not None
    assert blob.u == pytest.approx(37.5, abs=0.5)
    assert blob.v == pytest.approx(47.5, abs=0.5)
    assert blob.area == pytest.approx(256, rel=0.05)
    assert not blob.touches_border
    for other in COLOR_RANGES:
        if other != color:
            assert find_blob(segment_color(image, other)) is None, other


@pytest.mark.parametrize("color", sorted(PALETTE))
def test_shaded_faces_still_segment(color: str) -> None:
    """A side face at 60 % brightness (lit from above) is still the colour."""
    image = table_image()
    cv2.circle(image, (70, 70), 9, rgb8(PALETTE[color], 0.6), thickness=-1)
    blob = find_blob(segment_color(image, color))
    assert blob is not None
    assert blob.area == pytest.approx(math.pi * 81, rel=0.15)


def test_largest_component_wins_and_border_is_flagged() -> None:
    image = table_image()
    red = rgb8(PALETTE["red"])
    cv2.rectangle(image, (0, 0), (9, 9), red, thickness=-1)  # 100 px at the corner
    cv2.rectangle(image, (60, 60), (64, 64), red, thickness=-1)  # 25 px
    blob = find_blob(segment_color(image, "red"))
    assert blob is not None
    assert blob.area == 100
    assert blob.touches_border


def test_checker_overlay_breaks_the_segmentation() -> None:
    """A white/black checker blended at alpha 0.6 (the paper's overlay) hides half the object."""
    image = table_image()
    cv2.rectangle(image, (48, 48), (79, 79), rgb8(PALETTE["yellow"]), thickness=-1)
    clean = find_blob(segment_color(image, "yellow"))
    cells = (np.arange(32)[:, None] // 8 + np.arange(32)[None, :] // 8) % 2 == 0
    pattern = np.where(cells[:, :, None], 255, 0).astype(np.float64)
    region = image[48:80, 48:80].astype(np.float64)
    image[48:80, 48:80] = np.round(0.4 * region + 0.6 * pattern).astype(np.uint8)
    seen = find_blob(segment_color(image, "yellow"))
    assert clean is not None
    assert seen is None or seen.area < 0.6 * clean.area


def test_segment_color_rejects_bad_images() -> None:
    with pytest.raises(ValueError, match="uint8 RGB"):
        segment_color(np.zeros((8, 8), np.uint8), "red")


# ----------------------------------------------------------------------------- planning

displacements = st.tuples(*[st.floats(-0.5, 0.5, allow_nan=False)] * 3).map(np.array)
velocities = st.tuples(*[st.floats(-0.03, 0.03, allow_nan=False)] * 3).map(np.array)


@given(goal=displacements, previous=velocities, horizon=st.sampled_from([1, 5, 10, 50]))
def test_plan_motion_is_bounded_smooth_and_never_overshoots(
    goal: np.ndarray, previous: np.ndarray, horizon: int
) -> None:
    gains = ServoGains()
    steps = plan_motion(goal, horizon, gains=gains, previous_m=previous)
    assert steps.shape == (horizon, 3)
    speeds = np.linalg.norm(steps, axis=1)
    assert np.all(speeds <= max(gains.max_speed_m, float(np.linalg.norm(previous))) + 1e-9)
    changes = np.linalg.norm(np.diff(np.vstack([previous, steps]), axis=0), axis=1)
    assert np.all(changes <= gains.max_accel_m + 1e-9)
    if np.linalg.norm(previous) == 0.0 and np.linalg.norm(goal) > 0:
        progress = np.cumsum(steps, axis=0) @ (goal / np.linalg.norm(goal))
        assert np.all(progress <= np.linalg.norm(goal) + 1e-9)
        assert np.all(np.diff(np.concatenate([[0.0], progress])) >= -1e-12)


def test_plan_motion_converges() -> None:
    goal = np.array([0.10, -0.05, -0.12])
    steps = plan_motion(goal, 50, gains=ServoGains())
    assert np.allclose(steps.sum(axis=0), goal, atol=1e-4)


@given(
    u=st.floats(20, 108),
    v=st.floats(20, 108),
    side=st.integers(6, 20),
    horizon=st.sampled_from([10, 50]),
)
def test_chunks_are_valid_and_deterministic(u: float, v: float, side: int, horizon: int) -> None:
    image = table_image()
    x0, y0 = round(u - side / 2), round(v - side / 2)
    cv2.rectangle(image, (x0, y0), (x0 + side, y0 + side), rgb8(PALETTE["red"]), thickness=-1)
    cv2.circle(image, (100, 100), 15, rgb8(PALETTE["green"]), thickness=-1)
    chunks = []
    for _ in range(2):
        policy = VisionServoPolicy(horizon=horizon, replan_steps=5, camera=camera())
        chunks.append(policy.infer(observation(image)))
    chunk = chunks[0]
    assert chunk.shape == (horizon, 7)
    assert np.all(np.abs(chunk) <= 1.0)
    assert set(np.unique(chunk[:, 6])) <= {-1.0, 1.0}
    np.testing.assert_array_equal(chunks[0], chunks[1])
    # Smooth: consecutive horizontal translations differ by at most the acceleration limit (the
    # height may be cut by the safety floor, which the planned tcp height never crosses).
    gains = ServoGains()
    jumps = np.linalg.norm(np.diff(chunk[:, :2], axis=0), axis=1) * 0.05
    assert np.all(jumps <= gains.max_accel_m + 1e-9)
    heights = 0.30 + np.cumsum(chunk[:, 2]) * 0.05
    assert np.all(heights >= MIN_TCP_HEIGHT_M - 1e-9)


def test_policy_moves_toward_the_seen_object() -> None:
    """The object right of the image centre (camera +x = tcp +x = base +x here) pulls the tcp
    toward base +x; the approach also descends toward the hover height."""
    image = table_image()
    cv2.rectangle(image, (90, 56), (104, 70), rgb8(PALETTE["red"]), thickness=-1)
    policy = VisionServoPolicy(camera=camera())
    chunk = policy.infer(observation(image))
    assert chunk[:, 0].sum() > 0.0
    assert abs(chunk[:, 1].sum()) < 0.2 * chunk[:, 0].sum()
    assert np.all(chunk[:, 6] == -1.0)


def test_policy_searches_when_the_object_is_not_seen() -> None:
    policy = VisionServoPolicy(camera=camera())
    chunk = policy.infer(observation(table_image()))
    assert policy.phase.value == "search"
    assert np.all(chunk[:, 6] == -1.0)


def test_policy_satisfies_the_protocol_and_validates_arguments() -> None:
    assert isinstance(VisionServoPolicy(camera=camera()), Policy)
    assert VisionServoPolicy(horizon=50, camera=camera()).horizon == 50
    with pytest.raises(UsageError, match="replan_steps"):
        VisionServoPolicy(horizon=10, replan_steps=11)
    with pytest.raises(UsageError, match="horizon"):
        VisionServoPolicy(horizon=0)
    with pytest.raises(UsageError, match="proportional"):
        ServoGains(proportional=0.0)


def _agentview_scene(plate_uv: tuple[int, int]) -> np.ndarray:
    """An agentview image with the red cube at the centre and the green plate at ``plate_uv``."""
    image = table_image()
    cv2.rectangle(image, (60, 60), (67, 67), rgb8(PALETTE["red"]), thickness=-1)
    cv2.circle(image, plate_uv, 8, rgb8(PALETTE["green"]), thickness=-1)
    return image


def test_agentview_offset_back_projects_each_blob_onto_its_plane() -> None:
    """The held object (seen at the image centre, 0.5 m above the table) and the plate (on the
    table, 30 px right) are 30 px / f * 1 m apart along base +x: the parallax of the raised
    object does not scale the offset; a missing blob gives None."""
    image = _agentview_scene((94, 64))
    offset = agentview_offset(
        image, agent_camera(), held_color="red", held_height_m=0.5, target_color="green"
    )
    assert offset is not None
    assert offset[0] == pytest.approx(30.5 / 83.4, abs=0.01)
    assert offset[1] == pytest.approx(0.0, abs=0.01)
    assert offset[2] == 0.0
    assert (
        agentview_offset(
            image, agent_camera(), held_color="blue", held_height_m=0.5, target_color="green"
        )
        is None
    )


def test_transport_servos_on_the_agentview_when_the_wrist_misses_the_plate() -> None:
    """While transporting with the plate hidden from the wrist view, an agentview-only change
    (the plate seen on the other side of the held object) reverses the lateral motion; without
    the plate in the agentview the policy falls back to the search move (no lateral motion)."""

    def transport_chunk(agentview: np.ndarray) -> np.ndarray:
        policy = VisionServoPolicy(camera=camera(), agent_camera=agent_camera())
        policy._enter(Phase.TRANSPORT)
        chunk = policy.infer(observation(table_image(), agentview=agentview))
        assert policy.phase is Phase.TRANSPORT
        return chunk

    # Optical +y is base -y: a plate lower in the image lies toward base -y.
    toward_minus_y = transport_chunk(_agentview_scene((64, 94)))
    toward_plus_y = transport_chunk(_agentview_scene((64, 34)))
    no_plate = table_image()
    cv2.rectangle(no_plate, (60, 60), (67, 67), rgb8(PALETTE["red"]), thickness=-1)
    searching = transport_chunk(no_plate)
    assert toward_minus_y[:, 1].sum() < -0.5
    assert toward_plus_y[:, 1].sum() > 0.5
    assert abs(searching[:, 1].sum()) < 1e-6
    assert np.all(toward_minus_y[:, 6] == 1.0)
    assert not np.allclose(toward_minus_y, searching)


# ----------------------------------------------------------------------------- closed loop


def _closed_loop(seed: int, *, freeze_at: int | None = None) -> tuple[bool, int]:
    """Run one pick_place episode; with ``freeze_at`` the images freeze from that step on."""
    from dataclasses import replace

    from actfovea_replay.sim import SimConfig, TabletopEnv

    env = TabletopEnv(SimConfig(task="pick_place", seed=seed, image_size=128))
    policy = VisionServoPolicy(horizon=10, replan_steps=5, camera=WristCamera.from_sim())
    frozen: dict[str, np.ndarray] | None = None

    def seen(obs: Observation) -> Observation:
        nonlocal frozen
        if freeze_at is None or obs.step < freeze_at:
            return obs
        if frozen is None:
            frozen = dict(obs.images)
        return replace(obs, images=frozen)

    try:
        obs = seen(env.reset())
        while True:
            chunk = policy.infer(obs)
            for action in chunk[: policy.replan_steps]:
                result = env.step(action)
                obs = seen(result.observation)
                if result.done:
                    return result.success, env.step_count
    finally:
        env.close()


def test_silhouette_model_shrinks_and_rises_in_a_steep_view() -> None:
    """Straight down only the top face shows (area = top, centroid at the half height); at the
    oblique far views the constant size prior was fitted on, the model agrees with it."""
    blob = Blob(
        u=63.5,
        v=63.5,
        area=100,
        bbox=(58, 58, 11, 11),
        touches_border=False,
        contour=np.zeros((0, 2)),
    )
    down = np.diag([1.0, -1.0, -1.0])
    for noun in ("cube", "cylinder"):
        area, elevation = VisionServoPolicy._silhouette_m2(noun, camera(), blob, down)
        assert area == pytest.approx(SILHOUETTE_M2[noun][0])
        assert elevation > 0.02
        tilt = math.radians(40.0)
        oblique = np.array(
            [
                [1.0, 0.0, 0.0],
                [0.0, -math.cos(tilt), math.sin(tilt)],
                [0.0, -math.sin(tilt), -math.cos(tilt)],
            ]
        )
        far, far_elevation = VisionServoPolicy._silhouette_m2(noun, camera(), blob, oblique)
        assert far == pytest.approx(APPARENT_AREA_M2[noun], rel=0.15)
        assert far > area
        assert 0.0 < far_elevation < elevation


@pytest.fixture(scope="module")
def sim_available() -> None:
    pytest.importorskip("actfovea_replay.sim")


@pytest.mark.parametrize("seed", [0, 3, 5])
def test_closed_loop_pick_place_succeeds(sim_available: None, seed: int) -> None:
    success, steps = _closed_loop(seed)
    assert success
    assert steps < 200


def test_frozen_images_make_it_fail(sim_available: None) -> None:
    """Frozen at step 20 (mid-approach), the policy acts on a stale view and cannot finish."""
    clean_success, _ = _closed_loop(0)
    frozen_success, frozen_steps = _closed_loop(0, freeze_at=20)
    assert clean_success
    assert not frozen_success
    assert frozen_steps == 300


def _blank_observation(step: int) -> Observation:
    rgb = np.zeros((128, 128, 3), np.uint8)
    pose = np.eye(4)
    pose[:3, :3] = [[1, 0, 0], [0, -1, 0], [0, 0, -1]]
    pose[2, 3] = 0.3
    return Observation(
        step=step,
        t_ns=step * 50_000_000,
        images={"agentview": rgb, "wrist": rgb},
        image_stamps_ns={"agentview": 0, "wrist": 0},
        joint_names=(),
        joint_positions=np.zeros(0),
        gripper_opening_m=0.08,
        tcp_pose_base=pose,
        instruction="pick the red cube",
    )


@pytest.mark.parametrize("executed", [1, 2, 5])
def test_the_stub_continues_from_the_actions_actually_executed(executed: int) -> None:
    from actfovea_replay.policy.stub import POSITION_SCALE_M, VisionServoPolicy, WristCamera

    policy = VisionServoPolicy(camera=WristCamera.from_sim("panda", 128))
    first = policy.infer(_blank_observation(0))
    policy.infer(_blank_observation(executed))
    expected = first[executed - 1, :3] * POSITION_SCALE_M
    assert np.allclose(policy._last_velocity, expected)


@pytest.mark.parametrize("rows", [(1.0,), (0.6, 0.6), (1.0, 0.5, 0.5)])
def test_the_stub_books_the_rows_a_caller_says_it_executed_at_their_scale(
    rows: tuple[float, ...],
) -> None:
    from dataclasses import replace

    from actfovea_replay.policy.stub import POSITION_SCALE_M, VisionServoPolicy, WristCamera

    policy = VisionServoPolicy(camera=WristCamera.from_sim("panda", 128))
    first = policy.infer(_blank_observation(0))
    # Steps passed beyond the rows executed (holds in between): only the rows count.
    policy.infer(replace(_blank_observation(len(rows) + 3), executed_rows=rows))
    expected = rows[-1] * first[len(rows) - 1, :3] * POSITION_SCALE_M
    assert np.allclose(policy._last_velocity, expected)


def test_a_caller_that_executed_no_row_leaves_the_stub_at_rest() -> None:
    from dataclasses import replace

    from actfovea_replay.policy.stub import VisionServoPolicy, WristCamera

    policy = VisionServoPolicy(camera=WristCamera.from_sim("panda", 128))
    first = policy.infer(_blank_observation(0))
    assert np.abs(first[0, :3]).sum() > 0
    policy.infer(replace(_blank_observation(4), executed_rows=()))
    assert np.allclose(policy._last_velocity, 0.0)
