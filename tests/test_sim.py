"""The MuJoCo tabletop simulator: determinism, control, grasp physics, frames, rendering."""

from __future__ import annotations

import numpy as np
import pytest

from actfovea_replay.kinematics import make_kinematics
from actfovea_replay.model.observation import Observation
from actfovea_replay.sim import TASKS, SimConfig, TabletopEnv, renderer_info
from actfovea_replay.sim.controller import matrix_to_rotvec

ROBOTS = ("panda", "ur5e")
HOLD = np.array([0, 0, 0, 0, 0, 0, -1.0])  # no motion, gripper open


def scripted_episode(env: TabletopEnv, *, place: bool) -> tuple[bool, float]:
    """Privileged (test-only) pick and optional place from ground-truth object/plate poses.

    Returns (task success seen, largest lift of the task object above its rest height [m]).
    """
    obs = env.reset()
    world = env.world_from_base
    base_from_world = np.linalg.inv(world)
    obj = env.object_pose_world(0)
    yaw = 0.0
    if env.task_objects.object_shape == "cube":  # align the fingers with the cube faces
        yaw = (np.arctan2(obj[1, 0], obj[0, 0]) + np.pi / 4) % (np.pi / 2) - np.pi / 4
    rz = np.array([[np.cos(yaw), -np.sin(yaw), 0], [np.sin(yaw), np.cos(yaw), 0], [0, 0, 1]])
    r_goal = (world[:3, :3].T @ rz @ world[:3, :3]) @ obs.tcp_pose_base[:3, :3]
    half = env.layout.objects[0].half_height
    centre = obj[:3, 3]
    plate = env.target_position_world()
    up = np.array([0, 0, 1.0])
    phases = [  # (tcp goal in world, gripper, max steps)
        (centre + 0.12 * up, -1.0, 30),
        (centre, -1.0, 25),
        (centre, 1.0, 10),
        (centre + 0.15 * up, 1.0, 25),
    ]
    if place:
        phases += [
            (plate + (half + 0.15) * up, 1.0, 35),
            (plate + (half + 0.015) * up, 1.0, 25),
            (plate + (half + 0.015) * up, -1.0, 8),
            (plate + (half + 0.15) * up, -1.0, 15),
        ]
    lift, success = 0.0, False
    for goal, grip, n in phases:
        for i in range(n):
            tcp = base_from_world @ env.tcp_pose_world()
            goal_base = base_from_world[:3, :3] @ goal + base_from_world[:3, 3]
            dp = (goal_base - tcp[:3, 3]) / env.config.position_scale_m
            dr = matrix_to_rotvec(r_goal @ tcp[:3, :3].T) / env.config.rotation_scale_rad
            action = np.concatenate([np.clip(dp, -0.6, 0.6), np.clip(dr, -0.6, 0.6), [grip]])
            result = env.step(action)
            lift = max(lift, float(env.object_pose_world(0)[2, 3] - centre[2]))
            success |= result.success
            if result.done:
                return success, lift
            settled = np.linalg.norm(dp) * 0.05 < 0.005 and np.linalg.norm(dr) * 0.5 < 0.03
            if settled and (grip < 0 or i > 6) and n != 8:  # closing/opening: wait it out
                break
    return success, lift


@pytest.mark.parametrize("robot", ROBOTS)
def test_reset_and_step_produce_observations(robot: str) -> None:
    with TabletopEnv(SimConfig(robot=robot, task="pick_place", seed=3)) as env:
        obs = env.reset()
        assert isinstance(obs, Observation)
        assert obs.step == 0
        assert obs.t_ns == 0
        assert env.views == ("agentview", "wrist")
        for view in env.views:
            image = obs.images[view]
            assert image.shape == (128, 128, 3)
            assert image.dtype == np.uint8
            assert image.std() > 5  # a real picture, not a blank
            assert obs.image_stamps_ns[view] == 0
        assert obs.joint_names == env.joint_names
        assert obs.joint_positions.shape == (len(env.joint_names),)
        assert obs.gripper_opening_m == pytest.approx(0.08, abs=2e-3)
        assert obs.instruction == env.instruction
        objects = env.task_objects
        assert objects.object_label in env.instruction
        assert objects.target_label in env.instruction
        assert "<robot" in env.urdf_xml
        result = env.step(np.array([0.2, 0, 0, 0, 0, 0, -1]))
        assert result.observation.step == 1
        assert result.observation.t_ns == env.time_ns == 50_000_000
        assert not result.done
        assert not np.array_equal(result.observation.images["wrist"], obs.images["wrist"])


def test_image_size_256() -> None:
    with TabletopEnv(SimConfig(image_size=256, task="reach")) as env:
        obs = env.reset()
        assert obs.images["agentview"].shape == (256, 256, 3)
        assert env.camera_intrinsics("agentview")[0, 2] == pytest.approx(127.5)


def _rollout(seed: int, robot: str = "panda") -> list[Observation]:
    actions = np.random.default_rng(0).uniform(-0.5, 0.5, (5, 7))
    with TabletopEnv(SimConfig(robot=robot, task="pick", seed=seed)) as env:
        out = [env.reset()]
        out += [env.step(a).observation for a in actions]
    return out


def test_same_seed_is_bit_identical_and_seeds_differ() -> None:
    first, second, other = _rollout(5), _rollout(5), _rollout(6)
    for a, b in zip(first, second, strict=True):
        assert a.t_ns == b.t_ns
        assert np.array_equal(a.joint_positions, b.joint_positions)
        assert np.array_equal(a.tcp_pose_base, b.tcp_pose_base)
        for view in a.images:
            assert np.array_equal(a.images[view], b.images[view])
    assert not np.array_equal(first[0].images["agentview"], other[0].images["agentview"])


def test_episodes_are_reproducible_across_resets() -> None:
    with TabletopEnv(SimConfig(task="reach", seed=2)) as env:
        e0 = env.reset()
        instruction0 = env.instruction
        e1 = env.reset()
        assert not np.array_equal(e0.images["agentview"], e1.images["agentview"])
    with TabletopEnv(SimConfig(task="reach", seed=2)) as env:
        assert env.instruction == instruction0
        assert np.array_equal(env.reset().images["agentview"], e0.images["agentview"])


@pytest.mark.parametrize("robot", ROBOTS)
def test_controller_tracks_deltas_in_base_frame(robot: str) -> None:
    with TabletopEnv(SimConfig(robot=robot, task="reach", render=False)) as env:
        for axis, value in ((0, 0.5), (1, 0.5), (2, -0.5), (3, 0.2), (4, 0.2), (5, 0.2)):
            start = env.reset().tcp_pose_base
            action = HOLD.copy()
            action[axis] = value
            for _ in range(10):
                env.step(action)
            for _ in range(3):  # let the arm settle on the final target
                end = env.step(HOLD).observation.tcp_pose_base
            moved = end[:3, 3] - start[:3, 3]
            turned = matrix_to_rotvec(end[:3, :3] @ start[:3, :3].T)
            expected_p = np.zeros(3)
            expected_r = np.zeros(3)
            if axis < 3:
                expected_p[axis] = 10 * value * env.config.position_scale_m  # 0.25 m
            else:
                expected_r[axis - 3] = 10 * value * env.config.rotation_scale_rad  # 1.0 rad
            np.testing.assert_allclose(moved, expected_p, atol=0.01)
            np.testing.assert_allclose(turned, expected_r, atol=0.03)


@pytest.mark.parametrize("robot", ROBOTS)
def test_scripted_grasp_lifts_object_through_contact(robot: str) -> None:
    for seed in (0, 1, 2):
        with TabletopEnv(SimConfig(robot=robot, task="pick", seed=seed, render=False)) as env:
            success, lift = scripted_episode(env, place=False)
            assert success, (robot, seed, lift)
            assert lift > 0.05
            assert env.finger_contacts(0) == 2  # held by both finger pads, not welded
            assert not any(int(t) == 1 for t in env.model.eq_type)  # no weld equality


@pytest.mark.parametrize("robot", ROBOTS)
def test_scripted_pick_place_succeeds(robot: str) -> None:
    with TabletopEnv(SimConfig(robot=robot, task="pick_place", seed=0, render=False)) as env:
        success, lift = scripted_episode(env, place=True)
        assert success
        assert lift > 0.05
        assert env.finger_contacts(0) == 0


def test_no_motion_no_success() -> None:
    with TabletopEnv(SimConfig(task="pick", seed=1, render=False, max_steps=5)) as env:
        env.reset()
        results = [env.step(HOLD) for _ in range(5)]
        assert not any(r.success for r in results)
        assert results[-1].done
        assert TASKS["pick"].max_steps == 220


@pytest.mark.parametrize("robot", ROBOTS)
def test_fk_of_urdf_matches_simulated_tcp(robot: str) -> None:
    with TabletopEnv(SimConfig(robot=robot, task="reach", seed=4, render=False)) as env:
        kin = make_kinematics(env.urdf_xml)
        columns = [env.joint_names.index(n) for n in kin.joint_names]
        obs = env.reset()
        rng = np.random.default_rng(1)
        for _ in range(4):
            for _ in range(3):
                obs = env.step(np.append(rng.uniform(-0.6, 0.6, 6), 1.0)).observation
            q = obs.joint_positions[columns][None, :]
            fk = kin.link_poses(q, "tcp")[0]
            np.testing.assert_allclose(env.world_from_base @ fk, env.tcp_pose_world(), atol=1e-6)
            np.testing.assert_allclose(fk, obs.tcp_pose_base, atol=1e-6)


@pytest.mark.parametrize("robot", ROBOTS)
def test_tcp_projects_onto_rendered_tcp_marker(robot: str) -> None:
    with TabletopEnv(SimConfig(robot=robot, task="reach", seed=7)) as env:
        env.reset()
        parent, pose = env.camera_extrinsics("agentview")
        assert parent == "world"
        np.testing.assert_allclose(pose[:3, :3].T @ pose[:3, :3], np.eye(3), atol=1e-9)
        wrist_parent, _ = env.camera_extrinsics("wrist")
        assert wrist_parent == env.robot.hand_link
        moves = [(0.4, 0.3, -0.4), (-0.2, -0.6, 0.0), (0.6, 0.3, 0.3), (-0.5, 0.2, -0.5)]
        for move in moves:
            for _ in range(4):
                env.step(np.array([*move, 0.1, -0.1, 0.3, 0.0]))
            for view in ("agentview", "wrist"):
                projected = env.tcp_pixel(view)
                rendered = env.tcp_marker_centroid(view)
                assert np.all(np.isfinite(rendered)), view
                assert np.linalg.norm(projected - rendered) < 2.0, (view, projected, rendered)


def test_rendering_defaults_and_renderer_info() -> None:
    with TabletopEnv(SimConfig(task="reach")) as env:
        assert not env.shadows_enabled
        seg = env.render_segmentation("agentview")
        assert seg.shape == (128, 128, 2)
        assert (seg[..., 0] >= 0).any()
    with TabletopEnv(SimConfig(task="reach", shadows=True)) as env:
        assert env.shadows_enabled
    info = renderer_info()
    assert info["backend"] in ("egl", "osmesa")
    assert info["gl_version"]
    assert info["gl_renderer"]


# The task cylinder of pick_place seed 14 as the stub left it on its plate at step 100, when
# objects had no rolling friction: tilted 8 degrees and rolling round on its rim (free-joint
# qpos: position, quaternion wxyz; qvel: linear, then angular in the body frame).
_WOBBLING_QPOS = (0.034545, 0.036236, 0.836547, 0.789162, 0.013444, -0.073001, -0.609683)
_WOBBLING_QVEL = (-0.068107, -0.119100, -0.000314, 3.261908, 3.339703, -0.698291)


def _settle(seconds: float) -> tuple[float, float]:
    """Run the physics from the wobbling state; the cylinder's speed [m/s] and tilt [rad]."""
    import mujoco

    with TabletopEnv(SimConfig(task="pick_place", seed=14, render=False)) as env:
        env.reset()
        assert env.layout.objects[0].shape == "cylinder"
        model, data = env.model, env.data
        joint = model.joint("object0_joint")
        address, dof = int(joint.qposadr[0]), int(joint.dofadr[0])
        data.qpos[address : address + 7] = _WOBBLING_QPOS
        data.qvel[dof : dof + 6] = _WOBBLING_QVEL
        mujoco.mj_forward(model, data)
        for _ in range(int(seconds / model.opt.timestep)):
            mujoco.mj_step(model, data)
        velocity = np.zeros(6)
        body = int(model.body("object0").id)
        mujoco.mj_objectVelocity(model, data, int(mujoco.mjtObj.mjOBJ_BODY), body, velocity, 0)
        axis = env.object_pose_world(0)[:3, 2]
    return float(np.linalg.norm(velocity[3:])), float(np.arccos(np.clip(axis[2], -1.0, 1.0)))


def test_a_cylinder_rolling_on_its_rim_comes_to_rest_upright(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    from actfovea_replay.sim import config as sim_config

    speed, tilt = _settle(8.0)
    assert speed < sim_config.PLACE_MAX_SPEED_M_S / 10
    assert tilt < np.deg2rad(1.0)
    # Without rolling friction (condim 4) it was still rolling round 8 s later.
    monkeypatch.setattr(sim_config, "OBJECT_CONTACT_DIMENSIONS", 4)
    speed, tilt = _settle(8.0)
    assert speed > sim_config.PLACE_MAX_SPEED_M_S
    assert tilt > np.deg2rad(3.0)
